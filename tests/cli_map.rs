//! `rodcal map ...` and `rodcal simulate building` on good and hostile files
//! (docs/map.md). Every test works in a temporary directory of its own.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};


mod common;
use common::{ok, run, text, BIN};

fn dir(name: &str) -> PathBuf {
    common::temp_dir("map", name)
}

/// A small simulated survey (5 × 4 m, 4 heights) written to `d/name`.
fn survey(d: &Path, name: &str, extra: &[&str]) -> String {
    let mut args = vec!["simulate", "building", "--width", "5", "--depth", "4", "--heights", "0.2,0.6,1.0,1.4"];
    args.extend_from_slice(extra);
    let csv = ok(&args);
    let p = d.join(name);
    fs::write(&p, csv).expect("write");
    p.to_string_lossy().into_owned()
}

const SMALL: [&str; 4] = ["--basis", "200", "--search-basis", "120"];

fn fit(d: &Path, samples: &str) -> String {
    let m = d.join("map.json").to_string_lossy().into_owned();
    let mut args = vec!["map", "fit", samples, "--out", &m];
    args.extend_from_slice(&SMALL);
    ok(&args);
    m
}

#[test]
fn fit_predict_grid_and_compare_a_simulated_building() {
    let d = dir("flow");
    let s = survey(&d, "s.csv", &[]);
    let m = d.join("map.json").to_string_lossy().into_owned();
    let summary = ok(&["map", "fit", &s, "--out", &m, "--basis", "200", "--search-basis", "120"]);
    assert!(summary.contains("396 samples"), "{summary}");
    assert!(summary.contains("length scale"), "{summary}");
    let doc: serde_json::Value = serde_json::from_str(&fs::read_to_string(&m).expect("map")).expect("json");
    assert_eq!(doc["schema"], "rodcal.map/1");
    assert_eq!(doc["kind"], "vector");
    assert_eq!(doc["basis"]["size"], 200);
    assert_eq!(doc["training"]["samples"], 396);
    assert_eq!(doc["models"][0]["weights"].as_array().map(|a| a.len()), Some(203));
    // Predictions at held-out points with the true field: close, with a small sd.
    let truth = survey(&d, "truth.csv", &["--points", "40"]);
    let pred = ok(&["map", "predict", &m, &truth]);
    let mut lines = pred.lines();
    assert_eq!(lines.next(), Some("x_m,y_m,z_m,bx,by,bz,b_total,sd_bx,sd_by,sd_bz,sd_total"));
    let want: Vec<Vec<f64>> = fs::read_to_string(&truth).expect("truth").lines().skip(1).map(|l| l.split(',').map(|v| v.parse().expect("num")).collect()).collect();
    let got: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().expect("num")).collect()).collect();
    assert_eq!(got.len(), 40);
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(&g[..3], &w[1..4]);
        for c in 0..3 {
            assert!((g[3 + c] - w[4 + c]).abs() < 1.0, "{g:?} vs {w:?}");
            assert!(g[7 + c] > 0.0 && g[7 + c] < 1.0);
        }
    }
    // The grid.
    let grid = ok(&["map", "grid", &m, "--step", "0.5", "--z", "1.0"]);
    assert_eq!(grid.lines().count(), 1 + 11 * 9);
    assert!(grid.lines().nth(1).is_some_and(|l| l.starts_with("0,0,1,")));
    // Compare: an unchanged building, then a moved dipole.
    let again = survey(&d, "again.csv", &["--survey-seed", "7", "--offset", "0.25,0.25"]);
    let same: serde_json::Value = serde_json::from_str(&ok(&["map", "compare", &m, &again, "--json"])).expect("json");
    assert_eq!(same["changed"], false, "{same}");
    for k in ["samples", "beyond_3sigma_fraction", "mean_z2", "changed", "regions"] {
        assert!(same.get(k).is_some(), "{k} missing");
    }
    let moved = survey(&d, "moved.csv", &["--survey-seed", "8", "--offset", "0.25,0.25", "--move-dipole", "1,0"]);
    let o = run(&["map", "compare", &m, &moved]);
    assert!(o.status.success(), "compare exits 0 either way");
    assert!(text(&o.stdout).contains("verdict: CHANGED"), "{}", text(&o.stdout));
    // Fixed hyperparameters from the map: a refit without the search.
    let m2 = d.join("map2.json").to_string_lossy().into_owned();
    let s2 = ok(&["map", "fit", &s, "--out", &m2, "--basis", "200", "--hyper-from", &m]);
    assert!(s2.contains("fixed"), "{s2}");
    fs::remove_dir_all(&d).ok();
}

#[test]
fn heading_free_maps_say_so() {
    let d = dir("hf");
    let s = survey(&d, "s.csv", &["--heading-free"]);
    let m = fit(&d, &s);
    let doc: serde_json::Value = serde_json::from_str(&fs::read_to_string(&m).expect("map")).expect("json");
    assert_eq!(doc["kind"], "heading_free");
    assert!(doc["note"].as_str().is_some_and(|n| n.contains("heading unknown")));
    assert_eq!(doc["models"].as_array().map(|a| a.len()), Some(3));
    let pts = survey(&d, "p.csv", &["--points", "3"]);
    let pred = ok(&["map", "predict", &m, &pts]);
    assert!(pred.starts_with("x_m,y_m,z_m,b_total,b_vertical,b_horizontal,sd_total"));
    // Vector samples can be compared with a heading-free map; the reverse is refused.
    let v = survey(&d, "v.csv", &[]);
    assert!(run(&["map", "compare", &m, &v]).status.success());
    let vm = d.join("vm.json").to_string_lossy().into_owned();
    ok(&["map", "fit", &v, "--out", &vm, "--basis", "100", "--search-basis", "60"]);
    let o = run(&["map", "compare", &vm, &s]);
    assert_eq!(o.status.code(), Some(1));
    fs::remove_dir_all(&d).ok();
}

#[test]
fn hostile_sample_files_get_clear_errors_or_warnings() {
    let d = dir("hostile");
    let m = d.join("m.json").to_string_lossy().into_owned();
    let write = |name: &str, body: &str| -> String {
        let p = d.join(name);
        fs::write(&p, body).expect("write");
        p.to_string_lossy().into_owned()
    };
    let fit_err = |f: &str| -> String {
        let o = run(&["map", "fit", f, "--out", &m, "--basis", "50"]);
        assert_eq!(o.status.code(), Some(1), "{f}: {}", text(&o.stderr));
        let e = text(&o.stderr);
        assert!(e.contains(f), "the error names the file: {e}");
        assert!(!e.contains("panicked") && !e.contains("internal error"), "{e}");
        e
    };
    let empty = write("empty.csv", "");
    assert!(fit_err(&empty).contains("empty"));
    let nopos = write("nopos.csv", "t_s,bx,by,bz\n0,1,2,3\n");
    assert!(fit_err(&nopos).contains("x_m and y_m"));
    let nofield = write("nofield.csv", "x_m,y_m,z_m\n0,1,2\n");
    assert!(fit_err(&nofield).contains("bx,by,bz"));
    let header_only = write("header.csv", "x_m,y_m,bx,by,bz\n");
    assert!(fit_err(&header_only).contains("no data rows"));
    let all_nan = write("nan.csv", "x_m,y_m,bx,by,bz\nnan,1,2,3,4\n1,2,NaN,3,4\n1,2,inf,3,4\n1,2,abc,3,4\n");
    let e = fit_err(&all_nan);
    assert!(e.contains("3 not_finite (first at row 2, column x_m)") && e.contains("1 not_a_number (first at row 5, column bx)"), "{e}");
    // Some bad rows among good ones: counted, reported, not fatal.
    let mixed = write("mixed.csv", "x_m,y_m,z_m,bx,by,bz\n0,0,1,20,0,-40\n1,0,1,nan,0,-40\n1,1,1,20.5,0.2,-40.1\n2,2\n0,1,1,20.1,0.1,-40\n");
    let s = ok(&["map", "fit", &mixed, "--out", &m, "--basis", "50"]);
    assert!(s.contains("skipped 1 missing_field (first at row 5, column z_m), 1 not_finite (first at row 3, column bx)"), "{s}");
    let doc: serde_json::Value = serde_json::from_str(&fs::read_to_string(&m).expect("map")).expect("json");
    assert_eq!(doc["training"]["rejected_rows"]["not_finite"], 1);
    // An empty field (a sensor that sent nothing in that row) is named by its column.
    let gap = write("gap.csv", "x_m,y_m,z_m,sensor,bx,by,bz\n0,0,1,0,20,0,-40\n0,0,1.3,1,,0,-40\n1,1,1,0,20.5,0.2,-40.1\n");
    let s = ok(&["map", "fit", &gap, "--out", &m, "--basis", "50"]);
    assert!(s.contains("skipped 1 not_a_number (first at row 3, column bx)"), "{s}");
    // A single point, and many samples at one position.
    let one = write("one.csv", "x_m,y_m,bx,by,bz\n3,4,20,1,-40\n");
    ok(&["map", "fit", &one, "--out", &m, "--basis", "50"]);
    let p = ok(&["map", "predict", &m, &one]);
    assert_eq!(p.lines().count(), 2);
    let same: String = std::iter::once("x_m,y_m,z_m,bx,by,bz\n".to_string()).chain((0..200).map(|k| format!("1,1,1,{},0,-40\n", 20.0 + 0.01 * (k % 5) as f64))).collect();
    let same = write("same.csv", &same);
    ok(&["map", "fit", &same, "--out", &m, "--basis", "50"]);
    // Points outside the domain: a warning, not a failure.
    let far = write("far.csv", "x_m,y_m,z_m\n1,1,1\n500,1,1\n");
    let o = run(&["map", "predict", &m, &far]);
    assert!(o.status.success());
    assert!(text(&o.stderr).contains("1 point(s) outside the map's domain"), "{}", text(&o.stderr));
    // A damaged map document.
    let bad = write("bad.json", "{\"schema\":\"rodcal.map/1\"}");
    let o = run(&["map", "predict", &bad, &far]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("bad.json"));
    let o = run(&["map", "predict", &empty, &far]);
    assert!(text(&o.stderr).contains("empty"));
    // Usage errors.
    assert_eq!(run(&["map", "fit", &one]).status.code(), Some(2));
    assert_eq!(run(&["map", "fit", "-", "--out", &m]).status.code(), Some(2));
    assert_eq!(run(&["map", "grid", &m]).status.code(), Some(2));
    assert_eq!(run(&["map", "grid", &m, "--step", "0"]).status.code(), Some(2));
    assert_eq!(run(&["map", "frobnicate"]).status.code(), Some(2));
    assert_eq!(run(&["map", "fit", &one, "--out", &m, "--hyper", "1,-1,0.1"]).status.code(), Some(2));
    fs::remove_dir_all(&d).ok();
}

/// A 1 GiB sample file that is mostly a hole (a sparse file: one line of
/// NUL bytes, longer than any line the reader keeps) between good rows: the
/// fit streams it twice with bounded memory and skips the giant line.
#[test]
fn a_1_gib_file_is_streamed_not_loaded() {
    let d = dir("big");
    let p = d.join("big.csv");
    {
        let mut f = fs::File::create(&p).expect("create");
        f.write_all(b"x_m,y_m,z_m,bx,by,bz\n0,0,1,20,0,-40\n1,1,1,20.2,0.1,-40.1\n").expect("write");
        f.set_len(1 << 30).expect("sparse length");
        use std::io::Seek;
        f.seek(std::io::SeekFrom::End(0)).expect("seek");
        f.write_all(b"\n2,1,1,20.3,0.2,-40.2\n").expect("write");
    }
    let m = d.join("m.json").to_string_lossy().into_owned();
    let f = p.to_string_lossy().into_owned();
    let o = run(&["map", "fit", &f, "--out", &m, "--basis", "30"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let s = text(&o.stdout);
    assert!(s.contains("3 samples") && s.contains("1 line_too_long"), "{s}");
    fs::remove_dir_all(&d).ok();
}

/// 1 GiB of good rows through a pipe into `map compare`: run by `make bench`
/// (it takes about a minute in a debug build), ignored by `cargo test`.
#[test]
#[ignore]
fn a_1_gib_stream_of_rows_is_compared_through_a_pipe() {
    let d = dir("pipe");
    let m = d.join("m.json").to_string_lossy().into_owned();
    let seed = d.join("seed.csv");
    // The map covers the rows' area (a 0.5 m grid over 0..3 x 0..2 m), so
    // they are compared, not counted as where the map has no data.
    let mut rows = String::from("x_m,y_m,z_m,bx,by,bz\n");
    for i in 0..=6 {
        for j in 0..=4 {
            let (x, y) = (0.5 * i as f64, 0.5 * j as f64);
            rows += &format!("{x},{y},1,{:.3},{:.3},{:.3}\n", 20.05 + 0.02 * x, 0.1 - 0.01 * y, -40.05 + 0.01 * (x - y));
        }
    }
    fs::write(&seed, rows).expect("write");
    ok(&["map", "fit", &seed.to_string_lossy(), "--out", &m, "--basis", "20"]);
    let mut child = Command::new(BIN).args(["map", "compare", &m, "-", "--json"]).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn");
    let mut stdin = child.stdin.take().expect("stdin");
    let writer = std::thread::spawn(move || {
        let mut block = String::new();
        for k in 0..20_000 {
            block += &format!("{:.3},{:.3},1.0,20.05,0.1,-40.05\n", (k % 300) as f64 / 100.0, (k % 200) as f64 / 100.0);
        }
        stdin.write_all(b"x_m,y_m,z_m,bx,by,bz\n").expect("header");
        let mut sent = 0usize;
        while sent < 1 << 30 {
            stdin.write_all(block.as_bytes()).expect("pipe");
            sent += block.len();
        }
        sent
    });
    let o = child.wait_with_output().expect("wait");
    let sent = writer.join().expect("writer");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    let rows = (sent / 33) as u64; // every row is 33 bytes or so
    assert!(rep["samples"].as_u64().is_some_and(|n| n > rows / 2), "{rep}");
    fs::remove_dir_all(&d).ok();
}

#[test]
fn fields_in_another_unit_are_named_and_converted() {
    // A survey exported in mG (or with a hard-iron offset left in) was
    // mapped as if in µT without a word: a map of an Earth field of 490 µT.
    let d = dir("units");
    let s = survey(&d, "s.csv", &[]);
    let to_mg = |src: &str, dst: &str| -> String {
        let text = fs::read_to_string(src).expect("read");
        let mut out = String::new();
        for (k, l) in text.lines().enumerate() {
            if k == 0 {
                out += l;
            } else {
                let f: Vec<String> = l.split(',').enumerate().map(|(i, v)| if i >= 4 { format!("{:.4}", 10.0 * v.parse::<f64>().expect("num")) } else { v.to_string() }).collect();
                out += &f.join(",");
            }
            out += "\n";
        }
        let p = d.join(dst);
        fs::write(&p, out).expect("write");
        p.to_string_lossy().into_owned()
    };
    let mg = to_mg(&s, "mg.csv");
    let m = d.join("m.json").to_string_lossy().into_owned();
    let plain = ok(&["map", "fit", &s, "--out", &m, "--basis", "100", "--search-basis", "60"]);
    assert!(!plain.contains("warning"), "{plain}");
    let warned = ok(&["map", "fit", &mg, "--out", &m, "--basis", "100", "--search-basis", "60"]);
    assert!(warned.contains("warning:") && warned.contains("columns bx,by,bz") && warned.contains("--units mG"), "{warned}");
    let ok_mg = ok(&["map", "fit", &mg, "--out", &m, "--basis", "100", "--search-basis", "60", "--units", "mG"]);
    assert!(!ok_mg.contains("warning"), "{ok_mg}");
    let doc: serde_json::Value = serde_json::from_str(&fs::read_to_string(&m).expect("map")).expect("json");
    let b0 = &doc["models"][0]["weights"].as_array().expect("weights")[100..103];
    let earth = b0.iter().map(|v| v.as_f64().expect("num").powi(2)).sum::<f64>().sqrt();
    assert!((40.0..60.0).contains(&earth), "the Earth field in µT: {earth}");
    // Compare: mG samples against the µT map are named as a unit, not only a change.
    let o = run(&["map", "compare", &m, &mg]);
    assert!(text(&o.stderr).contains("another unit (--units)"), "{}", text(&o.stderr));
    let o = run(&["map", "compare", &m, &mg, "--units", "mG"]);
    assert!(o.status.success() && !text(&o.stderr).contains("another unit"), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("verdict: unchanged"), "{}", text(&o.stdout));
    assert_eq!(run(&["map", "fit", &mg, "--out", &m, "--units", "furlongs"]).status.code(), Some(2));
    fs::remove_dir_all(&d).ok();
}

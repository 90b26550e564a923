//! `rodcal survey` (docs/map.md): a rod recording, its calibration report and
//! a positions file into survey samples. The recording is made from the true
//! field of `rodcal simulate building` by undoing the calibration report
//! `rodcal solve` gives for a simulated rod (intrinsics, alignment,
//! rotation), so the samples must give the simulator's field back; then the
//! hostile inputs.

use std::fs;
use std::path::{Path, PathBuf};

use serde_json::Value;

const HEIGHTS: [f64; 6] = [0.2, 0.5, 0.8, 1.1, 1.4, 1.7];

mod common;
use common::{ok, run, text};

fn dir(name: &str) -> PathBuf {
    common::temp_dir("survey", name)
}

/// Fails with exit 1 and a message that contains `want`.
fn fails(args: &[&str], want: &str) -> String {
    let o = run(args);
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
    assert!(e.contains(want), "{args:?}: wanted '{want}' in: {e}");
    assert_eq!(e.trim().lines().count(), 1, "one line: {e}");
    e
}

fn path(d: &Path, name: &str) -> String {
    d.join(name).to_string_lossy().into_owned()
}

type M3 = [[f64; 3]; 3];

fn mat(v: &Value) -> M3 {
    let r = |i: usize| [0, 1, 2].map(|j| v[i][j].as_f64().expect("number"));
    [r(0), r(1), r(2)]
}

fn vec3(v: &Value) -> [f64; 3] {
    [0, 1, 2].map(|j| v[j].as_f64().expect("number"))
}

fn mul(a: &M3, v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

fn tr(a: &M3) -> M3 {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| a[j][i]))
}

fn inv(a: &M3) -> M3 {
    let [[a0, b, c], [d, e, f], [g, h, i]] = *a;
    let det = a0 * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g);
    [
        [(e * i - f * h) / det, (c * h - b * i) / det, (b * f - c * e) / det],
        [(f * g - d * i) / det, (a0 * i - c * g) / det, (c * d - a0 * f) / det],
        [(d * h - e * g) / det, (b * g - a0 * h) / det, (a0 * e - b * d) / det],
    ]
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

const I3: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Undoes a report's correction: reference-frame vectors into each sensor's raw ones.
struct Rod {
    sensors: Vec<(usize, M3, [f64; 3], M3, [f64; 3], M3)>,
}

impl Rod {
    fn from_report(r: &Value) -> Rod {
        let reference = r["reference"].as_u64().expect("reference") as usize;
        let mut sensors = Vec::new();
        for i in r["intrinsic"].as_array().expect("intrinsic") {
            let k = i["sensor"].as_u64().expect("sensor") as usize;
            let m = &i["magnetometer"];
            let rot = if k == reference {
                I3
            } else {
                let s = r["sensors"].as_array().expect("sensors").iter().find(|s| s["sensor"] == k as u64).expect("sensor");
                mat(&s["rotation"]["matrix"])
            };
            let align = if m["alignment"]["applied"] == true { mat(&m["alignment"]["matrix"]) } else { I3 };
            let a = &i["accelerometer"];
            sensors.push((k, rot, vec3(&m["offset"]), mat(&m["soft_iron"]), vec3(&a["bias"]), mat(&a["scale"])));
            // The alignment folds into the soft iron's inverse below.
            let last = sensors.last_mut().expect("pushed");
            last.3 = mul3(&align, &last.3);
        }
        Rod { sensors }
    }

    /// Raw `(acc, mag)` of each sensor for a reference-frame specific force and field.
    fn raw(&self, acc: [f64; 3], field: [f64; 3]) -> Vec<(usize, [f64; 3], [f64; 3])> {
        self.sensors
            .iter()
            .map(|(k, rot, off, soft, bias, scale)| {
                let rt = tr(rot);
                (*k, add(*bias, mul(&inv(scale), mul(&rt, acc))), add(*off, mul(&inv(soft), mul(&rt, field))))
            })
            .collect()
    }
}

fn mul3(a: &M3, b: &M3) -> M3 {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

/// Turns a world vector about the vertical into the frame of a rod whose
/// `x` axis is at `heading_deg` from the world's.
fn into_rod(v: [f64; 3], heading_deg: f64) -> [f64; 3] {
    let (s, c) = heading_deg.to_radians().sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
}

struct Noise(u64);

impl Noise {
    fn next(&mut self, sd: f64) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        sd * (2.0 * ((self.0 >> 11) as f64 / (1u64 << 53) as f64) - 1.0)
    }
}

/// One grid point of the simulated building: `(x, y)` and the true field at the six heights.
struct Point {
    xy: [f64; 2],
    field: Vec<[f64; 3]>,
}

fn building(extra: &[&str]) -> Vec<Point> {
    let mut args = vec!["simulate", "building", "--seed", "5", "--width", "3", "--depth", "2", "--spacing", "0.5", "--noise", "0"];
    args.extend_from_slice(extra);
    let csv = ok(&args);
    let rows: Vec<Vec<f64>> = csv.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().expect("number")).collect()).collect();
    rows.chunks(HEIGHTS.len())
        .map(|c| {
            assert!(c.iter().zip(HEIGHTS).all(|(r, z)| (r[3] - z).abs() < 1e-12 && r[1] == c[0][1] && r[2] == c[0][2]));
            Point { xy: [c[0][1], c[0][2]], field: c.iter().map(|r| [r[4], r[5], r[6]]).collect() }
        })
        .collect()
}

/// A recording (long form, 50 cycles a second): the rod upright at each
/// point for 2.2 s, turned to `heading(i)`; with `carried`, 0.6 s of motion
/// between points (a tilting specific force), else a 0.6 s pause in the stream.
fn recording(rod: &Rod, points: &[Point], heading: impl Fn(usize) -> f64, carried: bool) -> (String, Vec<(f64, f64)>) {
    let mut n = Noise(12345);
    let mut lines = vec!["t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz".to_string()];
    let mut t = 0.0;
    let mut spans = Vec::new();
    let f = |v: [f64; 3]| format!("{:.4},{:.4},{:.4}", v[0], v[1], v[2]);
    for (i, p) in points.iter().enumerate() {
        let h = heading(i);
        for c in 0..30 {
            if carried {
                let tilt = [1.5 * (c as f64 / 5.0).sin(), 1.2 * (c as f64 / 7.0).cos(), 9.80665];
                for k in 0..HEIGHTS.len() {
                    let (_, a, m) = rod.raw(tilt, into_rod(p.field[k], h))[k];
                    lines.push(format!("{t},{k},{},40,-30,20,{}", f(a), f(m)));
                }
            }
            t += 20.0;
        }
        let start = t;
        for _ in 0..110 {
            let acc = [n.next(0.01), n.next(0.01), 9.80665 + n.next(0.01)];
            // Each sensor sees the field at its own height.
            let raws: Vec<_> = HEIGHTS.iter().enumerate().map(|(k, _)| rod.raw(acc, into_rod(p.field[k].map(|b| b + n.next(0.02)), h))[k]).collect();
            for (k, a, m) in raws {
                lines.push(format!("{t},{k},{},{:.3},{:.3},{:.3},{}", f(a), n.next(0.05), n.next(0.05), n.next(0.05), f(m)));
            }
            t += 20.0;
        }
        spans.push((start, t - 20.0));
    }
    (lines.join("\n") + "\n", spans)
}

struct Setup {
    d: PathBuf,
    report: String,
    report_json: Value,
    points: Vec<Point>,
}

fn setup(name: &str) -> Setup {
    let d = dir(name);
    let cal = path(&d, "cal.csv");
    fs::write(&cal, ok(&["simulate", "--seed", "3"])).expect("write");
    let report_text = ok(&["solve", &cal, "--json"]);
    let report = path(&d, "report.json");
    fs::write(&report, &report_text).expect("write");
    Setup { report_json: serde_json::from_str(&report_text).expect("json"), report, points: building(&[]), d }
}

/// Rows of a samples file: its header's names and the numbers.
fn samples(file: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let t = fs::read_to_string(file).expect("samples");
    let mut lines = t.lines().filter(|l| !l.starts_with('#'));
    let header = lines.next().expect("header").split(',').map(str::to_string).collect();
    (header, lines.map(|l| l.split(',').map(|v| v.parse().expect("number")).collect()).collect())
}

fn heading_free(b: [f64; 3]) -> [f64; 3] {
    let h = b[0].hypot(b[1]);
    [h.hypot(b[2]), b[2], h]
}

#[test]
fn one_position_per_still_pose_with_a_heading_gives_the_true_field_in_the_world_frame() {
    let s = setup("poses");
    let rod = Rod::from_report(&s.report_json);
    let heading = |i: usize| 37.0 * i as f64 - 100.0;
    let (rec, _) = recording(&rod, &s.points, heading, true);
    let recf = path(&s.d, "rec.csv");
    fs::write(&recf, rec).expect("write");
    let pos: Vec<String> = s.points.iter().enumerate().map(|(i, p)| format!("{},{},{}", p.xy[0], p.xy[1], heading(i))).collect();
    let posf = path(&s.d, "pos.csv");
    fs::write(&posf, format!("x_m,y_m,heading_deg\n{}\n", pos.join("\n"))).expect("write");
    let out = path(&s.d, "samples.csv");
    let summary = ok(&["survey", &recf, "--calibration", &s.report, "--positions", &posf, "--out", &out]);
    assert!(summary.contains(&format!("{} still poses", s.points.len())), "{summary}");
    assert!(summary.contains("heading: from the positions file"), "{summary}");
    let (header, rows) = samples(&out);
    assert_eq!(header, ["t_s", "x_m", "y_m", "z_m", "sensor", "bx", "by", "bz"]);
    assert_eq!(rows.len(), s.points.len() * HEIGHTS.len());
    let mut worst: f64 = 0.0;
    for (i, p) in s.points.iter().enumerate() {
        for k in 0..HEIGHTS.len() {
            let r = &rows[i * HEIGHTS.len() + k];
            assert_eq!((r[1], r[2], r[3], r[4]), (p.xy[0], p.xy[1], HEIGHTS[k], k as f64));
            for c in 0..3 {
                worst = worst.max((r[5 + c] - p.field[k][c]).abs());
            }
        }
    }
    // Noise of 0.02 µT and 0.01 m/s² (0.06° of levelling) averaged over the pose.
    assert!(worst < 0.1, "samples differ from the true field by up to {worst} µT");
    // The map of those samples names where they came from.
    let map = path(&s.d, "map.json");
    ok(&["map", "fit", &out, "--out", &map, "--basis", "150", "--search-basis", "100"]);
    let doc: Value = serde_json::from_str(&fs::read_to_string(&map).expect("map")).expect("json");
    assert_eq!(doc["kind"], "vector");
    assert_eq!(doc["provenance"]["calibration"], Value::String(s.report.clone()));
    assert_eq!(doc["provenance"]["positions"], Value::String(posf.clone()));
    assert_eq!(doc["provenance"]["recordings"][0], Value::String(recf.clone()));
}

#[test]
fn positions_joined_on_time_without_a_heading_give_the_heading_free_field() {
    let s = setup("timed");
    let rod = Rod::from_report(&s.report_json);
    // The rod is turned at every point: a heading-free sample does not care.
    let (rec, spans) = recording(&rod, &s.points, |i| 53.0 * i as f64, false);
    let recf = path(&s.d, "rec.csv");
    fs::write(&recf, rec).expect("write");
    let mut pos = vec!["t_ms,x_m,y_m".to_string()];
    for (p, (a, b)) in s.points.iter().zip(&spans) {
        pos.push(format!("{a},{},{}", p.xy[0], p.xy[1]));
        pos.push(format!("{},{},{}", b + 20.0, p.xy[0], p.xy[1]));
    }
    // Bad rows are counted by reason.
    pos.insert(3, "1e9,abc,1".into());
    pos.insert(4, "2e9,1,nan".into());
    pos.insert(5, "3e9,1".into());
    let posf = path(&s.d, "pos.csv");
    fs::write(&posf, pos.join("\n") + "\n").expect("write");
    let out = path(&s.d, "samples.csv");
    let summary = ok(&["survey", &recf, "--calibration", &s.report, "--positions", &posf, "--out", &out]);
    assert!(summary.contains("joined on time"), "{summary}");
    assert!(summary.contains("heading: not given, not invented"), "{summary}");
    assert!(summary.contains("skipped 1 missing_field (first at row 6), 1 not_a_number (first at row 4), 1 not_finite (first at row 5)"), "{summary}");
    let (header, rows) = samples(&out);
    assert_eq!(header, ["t_s", "x_m", "y_m", "z_m", "sensor", "b_total", "b_vertical", "b_horizontal"]);
    // 2.2 s a point in bins of 100 ms, the bins aligned with the points.
    assert_eq!(rows.len(), s.points.len() * 22 * HEIGHTS.len());
    let mut worst: f64 = 0.0;
    for r in &rows {
        let p = s.points.iter().find(|p| p.xy == [r[1], r[2]]).expect("a sample at a grid point");
        let k = r[4] as usize;
        assert_eq!(r[3], HEIGHTS[k]);
        let want = heading_free(p.field[k]);
        for c in 0..3 {
            worst = worst.max((r[5 + c] - want[c]).abs());
        }
    }
    assert!(worst < 0.1, "heading-free samples differ from the true field by up to {worst} µT");
    // Mapped heading-free; the document says the heading was unknown.
    let map = path(&s.d, "map.json");
    ok(&["map", "fit", &out, "--out", &map, "--basis", "150", "--search-basis", "100"]);
    let doc: Value = serde_json::from_str(&fs::read_to_string(&map).expect("map")).expect("json");
    assert_eq!(doc["kind"], "heading_free");
    assert!(doc["note"].as_str().expect("note").contains("heading unknown"));
}

#[test]
fn hostile_positions_and_calibrations() {
    let s = setup("hostile");
    let rod = Rod::from_report(&s.report_json);
    let (rec, spans) = recording(&rod, &s.points[..4], |_| 0.0, true);
    let recf = path(&s.d, "rec.csv");
    fs::write(&recf, rec).expect("write");
    let out = path(&s.d, "samples.csv");
    let posf = path(&s.d, "pos.csv");
    let go = |pos: &str, report: &str| {
        fs::write(&posf, pos).expect("write");
        vec!["survey".to_string(), recf.clone(), "--calibration".into(), report.to_string(), "--positions".into(), posf.clone(), "--out".into(), out.clone()]
    };
    let args = |v: &Vec<String>| v.clone();
    let call = |v: Vec<String>, want: &str| {
        let a: Vec<&str> = v.iter().map(String::as_str).collect();
        fails(&a, want)
    };
    let good = format!(
        "t_ms,x_m,y_m\n{}",
        (0..=(spans[3].1 / 500.0) as usize).map(|i| format!("{},{},0\n", 500 * i, i as f64 * 0.1)).collect::<String>()
    );
    call(go("", &s.report), "positions: the file is empty");
    call(go("t_ms,x_m,y_m\n", &s.report), "it has a header but no rows");
    call(go("t_ms,x_m,y_m\nx,1,2\n1,nan,2\n", &s.report), "none of its 2 rows could be read (1 not_a_number (first at row 2), 1 not_finite (first at row 3))");
    call(go("time,east,north\n0,0,0\n", &s.report), "the header has no x_m and y_m columns");
    call(go("t_ms,x_m,y_m\n1e9,0,0\n2e9,1,0\n", &s.report), "no overlap in time");
    call(go("t_ms,x_m,y_m\n0,0,0\n1e6,1,0\n", &s.report), "longer than 5000 ms");
    call(go("x_m,y_m\n0,0\n1,0\n", &s.report), "the recording has 4 still pose(s) of at least 1.5 s and the positions file 2 position(s)");
    // A report with no rotations: only the reference sensor is corrected.
    let mut norot = s.report_json.clone();
    for x in norot["sensors"].as_array_mut().expect("sensors") {
        x["rotation"] = Value::Null;
    }
    let norotf = path(&s.d, "norot.json");
    fs::write(&norotf, norot.to_string()).expect("write");
    let v = go(&good, &norotf);
    let a: Vec<&str> = v.iter().map(String::as_str).collect();
    let summary = ok(&a);
    assert!(summary.contains("sensor(s) 1, 2, 3, 4, 5 of the recording are not corrected"), "{summary}");
    let (_, rows) = samples(&out);
    assert!(!rows.is_empty() && rows.iter().all(|r| r[4] == 0.0), "only the reference sensor");
    // No magnetometer calibration either: nothing to correct.
    let mut none = norot.clone();
    for x in none["intrinsic"].as_array_mut().expect("intrinsic") {
        x["magnetometer"] = Value::Null;
    }
    let nonef = path(&s.d, "none.json");
    fs::write(&nonef, none.to_string()).expect("write");
    call(go(&good, &nonef), "calibrates no sensor");
    // Another rod's report: its rotations leave the sensors' gravity apart.
    let other = path(&s.d, "other.csv");
    fs::write(&other, ok(&["simulate", "--seed", "4"])).expect("write");
    let otherf = path(&s.d, "other.json");
    fs::write(&otherf, ok(&["solve", &other, "--json"])).expect("write");
    call(go(&good, &otherf), "does not fit this recording's rod");
    // Not a report at all, or a missing one.
    let notf = path(&s.d, "not.json");
    fs::write(&notf, "{\"schema\":\"rodcal.map/1\"}").expect("write");
    call(go(&good, &notf), "not a rodcal.report/1 document");
    call(go(&good, &path(&s.d, "missing.json")), "no such file");
    let empty = path(&s.d, "empty.csv");
    fs::write(&empty, "").expect("write");
    let mut v = go(&good, &s.report);
    v[1] = empty;
    call(args(&v), "the file is empty");
    // Usage errors exit 2.
    assert_eq!(run(&["survey", &recf]).status.code(), Some(2));
}

//! The `rodcal` binary on bad, hostile and faulty files: each gets one clear
//! line on stderr with the documented exit code, or a report with the right
//! warning; never a panic or a backtrace. One test per case of [`CASES`],
//! which docs/reliability.md states row for row (checked by
//! `the_doc_states_these_cases`).
//!
//! Exit codes (src/bin/rodcal/main.rs): 0 a report, 1 unreadable input or no
//! usable poses, 2 a usage error, 3 output could not be written.

// The CLI is built for native targets only.
#![cfg(not(target_arch = "wasm32"))]

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

const BIN: &str = env!("CARGO_BIN_EXE_rodcal");

/// One file (or command line) tried, what it is, and what it must get.
struct Case {
    name: &'static str,
    /// What the input is, in words (the doc's "Input" column).
    input: &'static str,
    /// Exit code.
    exit: i32,
    /// With exit 0: a warning code the report must carry (or `report` for a
    /// plain report). Otherwise: words the one line on stderr must contain.
    expect: &'static str,
}

const CASES: &[Case] = &[
    Case { name: "empty_file", input: "a file of 0 bytes", exit: 1, expect: "the file is empty" },
    Case { name: "binary_file", input: "64 KiB of pseudo-random bytes", exit: 1, expect: "not_text" },
    Case {
        name: "hundred_megabytes",
        input: "105 MB: a simulated stream repeated 35 times (peak RSS < 64 MB)",
        exit: 0,
        expect: "report",
    },
    Case { name: "ten_megabyte_line", input: "one 10 MB line of digits and commas", exit: 1, expect: "line_too_long" },
    Case { name: "only_a_header", input: "the v1 header line alone", exit: 1, expect: "only comments or headers" },
    Case { name: "only_comments", input: "comment and blank lines", exit: 1, expect: "only comments or headers" },
    Case { name: "directory", input: "a directory", exit: 1, expect: "is a directory" },
    Case { name: "no_such_file", input: "a path that does not exist", exit: 1, expect: "no such file" },
    Case {
        name: "no_read_permission",
        input: "a recording with mode 000 (as root: read all the same, exit 0)",
        exit: 1,
        expect: "permission denied",
    },
    Case {
        name: "missing_sensor",
        input: "a 13-pose table without sensor 3",
        exit: 0,
        expect: "report",
    },
    Case {
        name: "missing_reference",
        input: "the same table, `--reference 3`",
        exit: 1,
        expect: "reference sensor 3 has no data",
    },
    Case { name: "dead_sensor", input: "a stream whose sensor 2 sends only zeros", exit: 0, expect: "sensor_dead" },
    Case {
        name: "saturated_magnetometer",
        input: "a stream whose sensor 4 magnetometer reads 4912 µT on every axis",
        exit: 0,
        expect: "sensor_saturated",
    },
    Case {
        name: "saturated_accelerometer",
        input: "a stream whose sensor 5 accelerometer reads 16 g on every axis",
        exit: 0,
        expect: "sensor_saturated",
    },
    Case { name: "json_schema", input: "a simulated stream, `--json`", exit: 0, expect: "report" },
    Case {
        name: "motioncal_30_hz",
        input: "one IMU's MotionCal `Raw:` lines (no times) at 30 Hz, and with `--rate 30`",
        exit: 0,
        expect: "report",
    },
    Case { name: "stdin", input: "`rodcal simulate` piped into `rodcal solve -`", exit: 0, expect: "report" },
    Case { name: "unknown_flag", input: "`rodcal solve --bogus FILE`", exit: 2, expect: "invalid option '--bogus'" },
    Case { name: "unknown_command", input: "`rodcal --bogus`", exit: 2, expect: "unknown command '--bogus'" },
    Case { name: "bad_reference", input: "`rodcal solve --reference 9 FILE`", exit: 2, expect: "--reference must be a sensor id" },
    Case { name: "bad_format", input: "`rodcal solve --format xml FILE`", exit: 2, expect: "--format must be" },
    Case { name: "bad_rate", input: "`rodcal solve --rate 0 FILE`", exit: 2, expect: "--rate must be the line rate in Hz" },
    Case { name: "simulate_unknown_flag", input: "`rodcal simulate --bogus`", exit: 2, expect: "invalid option '--bogus'" },
];

fn case(name: &str) -> &'static Case {
    CASES.iter().find(|c| c.name == name).unwrap_or_else(|| panic!("{name} is not in CASES"))
}

/// A scratch directory for one test, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("rodcal-cli-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).expect("create a scratch directory");
        Scratch(dir)
    }
    fn file(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let p = self.0.join(name);
        fs::write(&p, bytes).expect("write a scratch file");
        p
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

struct Out {
    code: i32,
    stdout: String,
    stderr: String,
}

fn rodcal(args: &[&str]) -> Out {
    let out = Command::new(BIN)
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .stdin(Stdio::null())
        .output()
        .expect("run rodcal");
    Out {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

fn path(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 temp path")
}

/// The checks every case shares: its exit code, no panic, no backtrace; one
/// line on stderr naming the problem, or a report with the expected warning.
/// Returns the parsed report for exit 0.
fn check(c: &Case, out: &Out) -> Option<serde_json::Value> {
    let err = out.stderr.to_lowercase();
    for bad in ["panicked", "backtrace", "internal error", "stack backtrace"] {
        assert!(!err.contains(bad), "{}: stderr mentions '{bad}':\n{}", c.name, out.stderr);
    }
    assert_ne!(out.code, 101, "{}: exited as a panic does", c.name);
    assert_eq!(out.code, c.exit, "{}: exit code; stderr:\n{}", c.name, out.stderr);
    if c.exit == 0 {
        assert!(out.stderr.is_empty(), "{}: a report with stderr:\n{}", c.name, out.stderr);
        let r: serde_json::Value = serde_json::from_str(&out.stdout).unwrap_or_else(|e| panic!("{}: stdout is not JSON: {e}", c.name));
        assert_eq!(r["schema"], "rodcal.report/1", "{}", c.name);
        if c.expect != "report" {
            let codes: Vec<&str> = r["warnings"].as_array().into_iter().flatten().filter_map(|w| w["code"].as_str()).collect();
            assert!(codes.contains(&c.expect), "{}: no '{}' warning, only {codes:?}", c.name, c.expect);
        }
        println!("{}: exit 0, report with {} poses", c.name, r["poses"]);
        Some(r)
    } else {
        let lines: Vec<&str> = out.stderr.lines().collect();
        let first = lines.first().copied().unwrap_or("");
        assert!(first.starts_with("rodcal: "), "{}: stderr does not start 'rodcal: ': {:?}", c.name, out.stderr);
        assert!(first.contains(c.expect), "{}: stderr {:?} does not say '{}'", c.name, first, c.expect);
        // Input errors: exactly one line. Usage errors add the help hint.
        let allowed = if c.exit == 2 { 2 } else { 1 };
        assert!(lines.len() <= allowed, "{}: {} lines on stderr:\n{}", c.name, lines.len(), out.stderr);
        assert!(out.stdout.is_empty(), "{}: output on stdout with an error", c.name);
        println!("{}: exit {}, {first}", c.name, out.code);
        None
    }
}

/// A simulated stream (12 poses, 6 sensors, 69 s at 100 Hz, about 3 MB),
/// written by the binary itself once.
fn simulated() -> &'static [u8] {
    static S: OnceLock<Vec<u8>> = OnceLock::new();
    S.get_or_init(|| {
        let out = Command::new(BIN).args(["simulate", "--seed", "3"]).output().expect("run rodcal simulate");
        assert!(out.status.success(), "rodcal simulate failed: {}", String::from_utf8_lossy(&out.stderr));
        assert!(out.stdout.len() > 1_000_000);
        out.stdout
    })
}

/// The simulated stream with `edit` applied to the fields of every data line.
fn edited(edit: impl Fn(&mut Vec<String>)) -> Vec<u8> {
    let text = String::from_utf8_lossy(simulated()).into_owned();
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        let mut f: Vec<String> = line.split(',').map(String::from).collect();
        if f.len() == 11 && f[0].starts_with(|c: char| c.is_ascii_digit()) {
            edit(&mut f);
        }
        out += &f.join(",");
        out.push('\n');
    }
    out.into_bytes()
}

/// A pose table of 13 simulated poses, without `skip`.
fn pose_table(skip: usize) -> Vec<u8> {
    let cfg = rodcal::sim::SimConfig { seed: 5, poses: 13, ..Default::default() };
    let (mags, accs, _) = rodcal::sim::pose_vectors(&cfg, true).expect("simulated poses");
    let mut s = String::from("pose,sensor,mx,my,mz,ax,ay,az\n");
    for (p, (m, a)) in mags.iter().zip(&accs).enumerate() {
        for k in (0..m.len()).filter(|&k| k != skip) {
            s += &format!("{},{k},{},{},{},{},{},{}\n", p + 1, m[k][0], m[k][1], m[k][2], a[k][0], a[k][1], a[k][2]);
        }
    }
    s.into_bytes()
}

/// Runs `rodcal args` and reads its peak resident set, KiB, from the
/// kernel's accounting when it ends (`wait4`'s `ru_maxrss`; polling
/// `/proc/<pid>/status` misses a process that ends within the first poll).
fn rodcal_measured(args: &[&str], dir: &Path) -> (Out, Option<u64>) {
    let (o, e) = (dir.join("stdout"), dir.join("stderr"));
    let child = Command::new(BIN)
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .stdin(Stdio::null())
        .stdout(File::create(&o).expect("stdout file"))
        .stderr(File::create(&e).expect("stderr file"))
        .spawn()
        .expect("run rodcal");
    let (code, peak) = wait_with_peak(child);
    let read = |p: &Path| String::from_utf8_lossy(&fs::read(p).unwrap_or_default()).into_owned();
    (Out { code, stdout: read(&o), stderr: read(&e) }, peak)
}

/// The child's exit code (-1 when killed) and its peak RSS, KiB.
#[cfg(target_os = "linux")]
fn wait_with_peak(child: std::process::Child) -> (i32, Option<u64>) {
    let pid = child.id() as libc::pid_t;
    let mut status: libc::c_int = 0;
    // SAFETY: `rusage` is plain data that wait4 fills in; the child is ours
    // and not waited for elsewhere (the handle is dropped unwaited).
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    assert_eq!(r, pid, "wait4 on rodcal failed");
    drop(child);
    let code = if libc::WIFEXITED(status) { libc::WEXITSTATUS(status) } else { -1 };
    (code, u64::try_from(usage.ru_maxrss).ok())
}

#[cfg(not(target_os = "linux"))]
fn wait_with_peak(mut child: std::process::Child) -> (i32, Option<u64>) {
    let status = child.wait().expect("wait for rodcal");
    (status.code().unwrap_or(-1), None)
}


/// Memory bound of `rodcal solve` on a big input, MB.
const MAX_RSS_MB: u64 = 64;

fn assert_bounded(name: &str, peak: Option<u64>) {
    if !cfg!(target_os = "linux") {
        println!("{name}: peak RSS not checked: read on Linux only");
        return;
    }
    let kib = peak.unwrap_or_else(|| panic!("{name}: no peak RSS from wait4"));
    println!("{name}: peak RSS {:.1} MB (bound {MAX_RSS_MB} MB)", kib as f64 / 1024.0);
    assert!(kib < MAX_RSS_MB * 1024, "{name}: peak RSS {kib} KiB ≥ {MAX_RSS_MB} MB: the file is not streamed");
}

// ---------------------------------------------------------------------------
// Files that hold nothing usable.
// ---------------------------------------------------------------------------

mod unusable {
    use super::*;

    #[test]
    fn empty_file() {
        let s = Scratch::new("empty");
        let f = s.file("empty.csv", b"");
        check(case("empty_file"), &rodcal(&["solve", path(&f)]));
    }

    #[test]
    fn binary_file() {
        let s = Scratch::new("binary");
        let mut x: u64 = 0x853c_49e6_748f_ea9b;
        let bytes: Vec<u8> = (0..64 * 1024)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 24) as u8
            })
            .collect();
        let f = s.file("noise.bin", &bytes);
        check(case("binary_file"), &rodcal(&["solve", path(&f)]));
    }

    #[test]
    fn ten_megabyte_line() {
        let s = Scratch::new("long-line");
        let line: Vec<u8> = b"1234567.89,".iter().copied().cycle().take(10 * 1024 * 1024).collect();
        let f = s.file("line.csv", &line);
        let (out, peak) = rodcal_measured(&["solve", path(&f)], &s.0);
        check(case("ten_megabyte_line"), &out);
        assert_bounded("ten_megabyte_line", peak);
    }

    #[test]
    fn only_a_header() {
        let s = Scratch::new("header");
        let f = s.file("header.csv", format!("{}\n", rodcal::protocol::V1_HEADER).as_bytes());
        check(case("only_a_header"), &rodcal(&["solve", path(&f)]));
    }

    #[test]
    fn only_comments() {
        let s = Scratch::new("comments");
        let f = s.file("comments.csv", b"# rodcal recording\n\n# nothing else\n   \n");
        check(case("only_comments"), &rodcal(&["solve", path(&f)]));
    }
}

// ---------------------------------------------------------------------------
// Paths that cannot be read as a recording.
// ---------------------------------------------------------------------------

mod unreadable {
    use super::*;

    #[test]
    fn directory() {
        let s = Scratch::new("dir");
        check(case("directory"), &rodcal(&["solve", path(&s.0)]));
    }

    #[test]
    fn no_such_file() {
        let s = Scratch::new("nofile");
        check(case("no_such_file"), &rodcal(&["solve", path(&s.0.join("absent.csv"))]));
    }

    #[test]
    fn no_read_permission() {
        use std::os::unix::fs::PermissionsExt;
        let s = Scratch::new("noperm");
        let f = s.file("locked.csv", &pose_table(usize::MAX));
        fs::set_permissions(&f, fs::Permissions::from_mode(0o000)).expect("chmod 000");
        // Root (as in CI) and CAP_DAC_OVERRIDE read it anyway: find out by trying.
        let privileged = File::open(&f).is_ok();
        let out = rodcal(&["solve", "--json", path(&f)]);
        let c = case("no_read_permission");
        if privileged {
            println!("no_read_permission: this process reads mode-000 files (root): checking that rodcal reads it too");
            let as_root = Case { name: c.name, input: c.input, exit: 0, expect: "report" };
            let r = check(&as_root, &out).expect("a report");
            assert_eq!(r["poses"], 13);
        } else {
            println!("no_read_permission: not privileged: checking the permission error");
            check(c, &out);
        }
    }
}

// ---------------------------------------------------------------------------
// Device faults: a sensor missing, dead or saturated.
// ---------------------------------------------------------------------------

mod device_faults {
    use super::*;

    #[test]
    fn missing_sensor() {
        let s = Scratch::new("missing");
        let f = s.file("table.csv", &pose_table(3));
        let r = check(case("missing_sensor"), &rodcal(&["solve", "--json", path(&f)])).expect("a report");
        assert_eq!(r["poses"], 13);
        let sensors: Vec<u64> = r["sensors"].as_array().expect("sensors").iter().filter_map(|s| s["sensor"].as_u64()).collect();
        assert_eq!(sensors, [1, 2, 4, 5], "sensor 3 sent nothing: it is not in the report");
        for s in r["sensors"].as_array().expect("sensors") {
            assert!(s["rotation"]["matrix"].is_array(), "sensor {} has no rotation", s["sensor"]);
        }
    }

    #[test]
    fn missing_reference() {
        let s = Scratch::new("missing-ref");
        let f = s.file("table.csv", &pose_table(3));
        let out = rodcal(&["solve", "--reference", "3", path(&f)]);
        check(case("missing_reference"), &out);
        assert!(out.stderr.contains("0, 1, 2, 4, 5"), "names the sensors with data: {}", out.stderr);
    }

    /// The report's warnings of `code` for `sensor`, by quantity.
    fn warned(r: &serde_json::Value, code: &str, sensor: u64) -> Vec<String> {
        r["warnings"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|w| w["code"] == code && w["sensor"] == sensor)
            .filter_map(|w| w["quantity"].as_str().map(String::from))
            .collect()
    }

    #[test]
    fn dead_sensor() {
        let s = Scratch::new("dead");
        let f = s.file(
            "dead.csv",
            &edited(|f| {
                if f[1] == "2" {
                    f[2..].iter_mut().for_each(|v| *v = "0".into());
                }
            }),
        );
        let r = check(case("dead_sensor"), &rodcal(&["solve", "--json", path(&f)])).expect("a report");
        assert_eq!(warned(&r, "sensor_dead", 2), ["magnetometer", "accelerometer", "gyroscope"]);
        let s2 = r["sensors"].as_array().expect("sensors").iter().find(|s| s["sensor"] == 2).expect("sensor 2 listed");
        assert!(s2["rotation"].is_null(), "a dead sensor gets no rotation");
        for k in [1, 3, 4, 5] {
            assert!(warned(&r, "sensor_dead", k).is_empty(), "sensor {k} is not dead");
        }
    }

    #[test]
    fn saturated_magnetometer() {
        let s = Scratch::new("sat-mag");
        let f = s.file(
            "sat.csv",
            &edited(|f| {
                if f[1] == "4" {
                    f[8..11].iter_mut().for_each(|v| *v = "4912".into());
                }
            }),
        );
        let r = check(case("saturated_magnetometer"), &rodcal(&["solve", "--json", path(&f)])).expect("a report");
        assert_eq!(warned(&r, "sensor_saturated", 4), ["magnetometer"]);
        let s4 = r["sensors"].as_array().expect("sensors").iter().find(|s| s["sensor"] == 4).expect("sensor 4 listed");
        assert!(s4["by_quantity"]["magnetometer"].is_null(), "a saturated magnetometer is left out");
        assert!(s4["rotation"]["matrix"].is_array(), "the accelerometer still gives a rotation");
    }

    #[test]
    fn saturated_accelerometer() {
        let s = Scratch::new("sat-acc");
        let g16 = format!("{}", 16.0 * 9.80665);
        let f = s.file(
            "sat.csv",
            &edited(|f| {
                if f[1] == "5" {
                    f[2..5].iter_mut().for_each(|v| *v = g16.clone());
                }
            }),
        );
        let r = check(case("saturated_accelerometer"), &rodcal(&["solve", "--json", path(&f)])).expect("a report");
        assert_eq!(warned(&r, "sensor_saturated", 5), ["accelerometer"]);
    }
}

// ---------------------------------------------------------------------------
// Big inputs: streamed, memory bounded.
// ---------------------------------------------------------------------------

mod big {
    use super::*;

    #[test]
    fn hundred_megabytes() {
        let s = Scratch::new("big");
        let one = simulated();
        let copies = 35;
        let p = s.0.join("big.csv");
        {
            let mut f = std::io::BufWriter::new(File::create(&p).expect("create big.csv"));
            for _ in 0..copies {
                f.write_all(one).expect("write big.csv");
            }
            f.flush().expect("flush big.csv");
        }
        let size = fs::metadata(&p).expect("big.csv").len();
        assert!(size >= 100_000_000, "only {size} bytes");
        let (out, peak) = rodcal_measured(&["solve", "--json", path(&p)], &s.0);
        let r = check(case("hundred_megabytes"), &out).expect("a report");
        // Each copy starts again at t = 0: every hold of every copy is a pose.
        assert_eq!(r["poses"], 12 * copies, "poses of {copies} copies of a 12-pose stream");
        assert_eq!(r["input"]["bytes"], size);
        assert_eq!(r["input"]["rejected_lines"], 0);
        println!("hundred_megabytes: {size} bytes");
        assert_bounded("hundred_megabytes", peak);
    }
}

// ---------------------------------------------------------------------------
// The command line: JSON output, standard input, usage errors.
// ---------------------------------------------------------------------------

mod command_line {
    use super::*;

    #[test]
    fn json_schema() {
        let s = Scratch::new("json");
        let f = s.file("sim.csv", simulated());
        let r = check(case("json_schema"), &rodcal(&["solve", "--json", path(&f)])).expect("a report");
        assert_eq!(r["reference"], 0);
        assert_eq!(r["poses"], 12);
        for key in ["input", "sensors", "intrinsic", "homogeneity", "warnings"] {
            assert!(!r[key].is_null(), "no '{key}'");
        }
        assert_eq!(r["sensors"].as_array().map(Vec::len), Some(5));
    }

    #[test]
    fn stdin() {
        let mut sim = Command::new(BIN).args(["simulate", "--seed", "4"]).stdout(Stdio::piped()).spawn().expect("run simulate");
        let pipe = sim.stdout.take().expect("simulate's stdout");
        let out = Command::new(BIN).args(["solve", "--json", "-"]).stdin(Stdio::from(pipe)).output().expect("run solve -");
        assert!(sim.wait().expect("simulate ends").success());
        let out = Out {
            code: out.status.code().unwrap_or(-1),
            stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
            stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        };
        let r = check(case("stdin"), &out).expect("a report");
        assert_eq!(r["poses"], 12);
    }

    fn with_file(name: &str, args: &[&str]) {
        let s = Scratch::new(name);
        let f = s.file("sim.csv", &pose_table(usize::MAX));
        let mut a: Vec<&str> = args.to_vec();
        a.push(path(&f));
        check(case(name), &rodcal(&a));
    }

    #[test]
    fn unknown_flag() {
        with_file("unknown_flag", &["solve", "--bogus"]);
    }

    #[test]
    fn unknown_command() {
        check(case("unknown_command"), &rodcal(&["--bogus"]));
    }

    #[test]
    fn bad_reference() {
        with_file("bad_reference", &["solve", "--reference", "9"]);
    }

    #[test]
    fn bad_format() {
        with_file("bad_format", &["solve", "--format", "xml"]);
    }

    #[test]
    fn bad_rate() {
        with_file("bad_rate", &["solve", "--rate", "0"]);
    }

    #[test]
    fn motioncal_30_hz() {
        let c = case("motioncal_30_hz");
        let s = Scratch::new("motioncal-30");
        let sim = rodcal(&["simulate", "--sensors", "1", "--format", "motioncal_raw", "--set", "rate_hz=30"]);
        assert_eq!(sim.code, 0, "{}", sim.stderr);
        let f = s.file("raw.txt", sim.stdout.as_bytes());
        // Read at the 100 Hz once assumed, each 2-4 s hold lasted 0.6-1.2 s
        // and no pose was found.
        let r = check(c, &rodcal(&["solve", "--json", path(&f)])).expect("a report");
        assert_eq!(r["poses"], 12, "every held pose");
        let rate = &r["input"]["line_rate"];
        assert_eq!(rate["source"], "magnetometer");
        let (hz, u) = (rate["hz"].as_f64().expect("hz"), rate["uncertainty_hz"].as_f64().expect("uncertainty"));
        assert!((hz - 30.0).abs() <= 3.0 * u && u < 1.0, "estimated {hz} ± {u} Hz");
        let r = check(c, &rodcal(&["solve", "--json", "--rate", "30", path(&f)])).expect("a report");
        assert_eq!(r["poses"], 12);
        assert_eq!(r["input"]["line_rate"], serde_json::json!({"hz": 30.0, "uncertainty_hz": null, "source": "given"}));
        let text = rodcal(&["solve", path(&f)]).stdout;
        assert!(text.contains(&format!("timestamps: none in the input, stamped at {hz:.1} ± {u:.1} Hz (estimated from the gyroscope")), "{text}");
    }

    #[test]
    fn simulate_unknown_flag() {
        check(case("simulate_unknown_flag"), &rodcal(&["simulate", "--bogus"]));
    }
}

// ---------------------------------------------------------------------------
// docs/reliability.md states these cases.
// ---------------------------------------------------------------------------

mod counts {
    use super::*;

    fn doc() -> String {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/reliability.md");
        fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    /// The rows of the table under `## The CLI`, without the header row.
    fn rows(doc: &str) -> Vec<Vec<String>> {
        let mut inside = false;
        let mut rows = Vec::new();
        for line in doc.lines() {
            if line.starts_with('#') {
                inside = line.trim_start_matches('#').trim() == "The CLI";
                continue;
            }
            let l = line.trim();
            if inside && l.starts_with('|') && !l.starts_with("| ---") {
                rows.push(l.trim_matches('|').split(" | ").map(|c| c.trim().to_string()).collect());
            }
        }
        rows.into_iter().skip(1).collect()
    }

    #[test]
    fn the_doc_states_these_cases() {
        let stated = rows(&doc());
        let here: Vec<Vec<String>> = CASES
            .iter()
            .map(|c| vec![format!("`{}`", c.name), c.input.to_string(), c.exit.to_string(), format!("`{}`", c.expect)])
            .collect();
        if stated != here {
            let table: Vec<String> = here.iter().map(|r| format!("| {} |", r.join(" | "))).collect();
            panic!("docs/reliability.md 'The CLI' table differs from CASES in tests/cli.rs; it should read:\n{}", table.join("\n"));
        }
        let claim = format!("{} files and command lines", CASES.len());
        assert!(doc().contains(&claim), "docs/reliability.md should say '{claim}'");
        println!("{} CLI cases, as docs/reliability.md states", CASES.len());
    }

    #[test]
    fn every_case_has_its_test() {
        let src = include_str!("cli.rs");
        for c in CASES {
            assert!(src.contains(&format!("fn {}()", c.name)), "no test fn {}", c.name);
            let uses = src.contains(&format!("case(\"{}\")", c.name)) || src.contains(&format!("with_file(\"{}\"", c.name));
            assert!(uses, "test {} does not use its case", c.name);
        }
    }
}

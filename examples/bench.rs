//! The native half of `make bench` (scripts/bench.sh runs it; see bench/README.md).
//!
//!   cargo run --release --example bench -- accuracy WORKDIR   Monte Carlo against the Cramér–Rao bound
//!   cargo run --release --example bench -- solve WORKDIR      solve speed, N = 13 and 100 000
//!   cargo run --release --example bench -- stream             bytes/s through Engine::feed, report() time
//!   cargo run --release --example bench -- profile-report     report() of 100 poses in a loop, for `perf record`
//!                                          (`profile-report 200x`: 200 reports after a first one, for
//!                                          `valgrind --tool=callgrind`, whose counts repeat exactly)
//!   cargo run --release --example bench -- profile-feed       Engine::feed in a loop, for `perf record`
//!   cargo run --release --example bench -- profile-memory still|moving   live heap bytes over an 8 h stream
//!
//! Each prints one JSON object on stdout and writes the vectors it used into
//! WORKDIR (raw little-endian f64) for the SciPy/NumPy side (bench/peers.py).
//! Timings are medians over repeated samples (the machine is shared).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Instant;

use nalgebra::{Matrix3, Vector3};
use rodcal::engine::{Engine, EngineConfig};
use rodcal::sim::{pose_vectors, SimConfig, Simulator};
use rodcal::solve::{eq7::eq7, from_rows, polar::polar, rotation_angle_deg, wahba::wahba};
use serde_json::{json, Value};

#[path = "../bench/kernel.rs"]
mod kernel;

/// Counts the bytes allocated and not yet freed (for profile-memory).
struct Counting;
static LIVE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
static PEAK: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
unsafe impl std::alloc::GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: std::alloc::Layout) -> *mut u8 {
        use std::sync::atomic::Ordering::Relaxed;
        let now = LIVE.fetch_add(l.size(), Relaxed) + l.size();
        PEAK.fetch_max(now, Relaxed);
        unsafe { std::alloc::System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: std::alloc::Layout) {
        LIVE.fetch_sub(l.size(), std::sync::atomic::Ordering::Relaxed);
        unsafe { std::alloc::System.dealloc(p, l) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let work = args.get(1).map(String::as_str).unwrap_or("bench/work");
    if !args.first().is_some_and(|a| a.starts_with("profile")) {
        std::fs::create_dir_all(work).expect("work dir");
    }
    let out = match args.first().map(String::as_str) {
        Some("accuracy") => accuracy(Path::new(work)),
        Some("solve") => solve_speed(Path::new(work)),
        Some("stream") => stream(),
        // For a profiler (perf record): loops over one thing only.
        Some("profile-report") => match args.get(1).and_then(|s| s.strip_suffix('x')).and_then(|s| s.parse().ok()) {
            Some(count) => profile_report_count(count),
            None => profile_report(args.get(1).and_then(|s| s.parse().ok()).unwrap_or(5.0)),
        },
        Some("profile-feed") => profile_feed(),
        Some("profile-memory") => profile_memory(args.get(1).map(String::as_str).unwrap_or("still")),
        _ => {
            eprintln!("usage: bench accuracy|solve WORKDIR | stream | profile-report [SECONDS | COUNTx] | profile-feed | profile-memory moving|still");
            std::process::exit(2);
        }
    };
    println!("{}", serde_json::to_string_pretty(&out).expect("json"));
}

fn v(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(|a, b| a.total_cmp(b));
    let n = xs.len();
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        (xs[n / 2 - 1] + xs[n / 2]) / 2.0
    }
}

fn write_f64(path: &Path, data: &[f64]) {
    let mut w = BufWriter::new(File::create(path).expect("create"));
    for x in data {
        w.write_all(&x.to_le_bytes()).expect("write");
    }
    w.flush().expect("flush");
}

/// Median seconds per call of `f`: each sample repeats `f` for at least
/// `sample_s`, `samples` samples.
fn time_per_call(mut f: impl FnMut() -> f64, sample_s: f64, samples: usize) -> (f64, usize, f64) {
    let mut sink = 0.0;
    // Calibrate: how many calls fill one sample.
    let mut reps = 1usize;
    loop {
        let t = Instant::now();
        for _ in 0..reps {
            sink += f();
        }
        let dt = t.elapsed().as_secs_f64();
        if dt >= sample_s || reps >= 1 << 24 {
            break;
        }
        reps = (reps * 2).max((reps as f64 * sample_s / dt.max(1e-9) * 1.1) as usize).min(1 << 24);
    }
    let mut ts = Vec::with_capacity(samples);
    for _ in 0..samples {
        let t = Instant::now();
        for _ in 0..reps {
            sink += f();
        }
        ts.push(t.elapsed().as_secs_f64() / reps as f64);
    }
    (median(ts), reps, sink)
}

// ---------------------------------------------------------------- accuracy

/// One noise scenario of the Monte Carlo.
struct Scenario {
    name: &'static str,
    mag_noise_ut: f64,
    acc_noise: f64,
    seed0: u64,
}

fn accuracy(work: &Path) -> Value {
    let scenarios = [
        // The simulator's default noise: errors of a few thousandths of a degree.
        Scenario { name: "rod", mag_noise_ut: 0.3, acc_noise: 0.02, seed0: 10_000 },
        // Very noisy (pose means 12 % of the field, 3.5 % of g): degrees of
        // error, where the estimators' non-linearity would show.
        Scenario { name: "noisy", mag_noise_ut: 100.0, acc_noise: 6.0, seed0: 20_000 },
    ];
    let mut rows = Vec::new();
    for sc in &scenarios {
        let sizes: &[(usize, u64)] = if sc.name == "rod" { &[(13, 2000), (100, 600)] } else { &[(13, 1000), (100, 300)] };
        for &(n, seeds) in sizes {
            rows.push(accuracy_case(work, sc, n, seeds));
        }
    }
    json!({ "cases": rows })
}

/// `seeds` simulated rods of 6 sensors with `n` poses each; 5 estimates per
/// rod (sensors 1..5 against 0). Intrinsic errors are zero (the vectors are
/// "calibrated"), the noise isotropic, per component, on both sensors.
fn accuracy_case(work: &Path, sc: &Scenario, n: usize, seeds: u64) -> Value {
    let mut err_w = Vec::new(); // squared angle errors, rad²
    let mut err_e7 = Vec::new();
    let mut err_engine = Vec::new();
    let mut engine_missing = 0usize;
    let mut bound2 = Vec::new(); // trace F⁻¹, rad²
    let mut dump: Vec<f64> = Vec::new(); // [E][2n][r(3) k(3) w]
    let mut truth_dump: Vec<f64> = Vec::new(); // [E][9] row-major
    let mut ours_dump: Vec<f64> = Vec::new(); // [E][9]
    let t0 = Instant::now();
    let mut sigma_m = 0.0;
    let mut sigma_a = 0.0;
    for seed in 0..seeds {
        let cfg = SimConfig {
            seed: sc.seed0 + seed,
            poses: n,
            hard_iron_ut: 0.0,
            gain_error: 0.0,
            acc_bias: 0.0,
            acc_scale_error: 0.0,
            iron: None,
            mag_noise_ut: sc.mag_noise_ut,
            acc_noise: sc.acc_noise,
            ..SimConfig::default()
        };
        let n_avg = (cfg.hold_s * cfg.rate_hz).floor().max(1.0);
        sigma_m = cfg.mag_noise_ut / n_avg.sqrt();
        sigma_a = cfg.acc_noise / n_avg.sqrt();
        let (w_m, w_a) = (1.0 / (2.0 * sigma_m * sigma_m), 1.0 / (2.0 * sigma_a * sigma_a));
        let (mag, acc, truth) = pose_vectors(&cfg, true).expect("sim");
        let (mag0, acc0, _) = pose_vectors(&cfg, false).expect("sim");

        // The whole engine on the same vectors as a pose table.
        let mut table = String::from("pose,sensor,mx,my,mz,ax,ay,az\n");
        for i in 0..n {
            for s in 0..6 {
                let (m, a) = (mag[i][s], acc[i][s]);
                table.push_str(&format!("{i},{s},{},{},{},{},{},{}\n", m[0], m[1], m[2], a[0], a[1], a[2]));
            }
        }
        let mut engine = Engine::new(EngineConfig::new());
        engine.feed(table.as_bytes());
        engine.finish();
        let report = engine.report(0).ok();

        for k in 1..6 {
            let r_true = truth.rotation(0, k);
            let mr: Vec<_> = (0..n).map(|i| v(mag[i][0])).collect();
            let mk: Vec<_> = (0..n).map(|i| v(mag[i][k])).collect();
            let ar: Vec<_> = (0..n).map(|i| v(acc[i][0])).collect();
            let ak: Vec<_> = (0..n).map(|i| v(acc[i][k])).collect();
            let pairs = mr
                .iter()
                .zip(&mk)
                .map(|(r, q)| (r, q, w_m))
                .chain(ar.iter().zip(&ak).map(|(r, q)| (r, q, w_a)));
            let fit = wahba(pairs).expect("wahba");
            let e = rotation_angle_deg(&(r_true.transpose() * fit.rotation)).to_radians();
            err_w.push(e * e);

            // eq. 7 on the same weighted vectors (scaled by sqrt(w)), made orthogonal by polar decomposition.
            let (sm, sa) = (w_m.sqrt(), w_a.sqrt());
            let xr: Vec<_> = mr.iter().map(|x| x * sm).chain(ar.iter().map(|x| x * sa)).collect();
            let xk: Vec<_> = mk.iter().map(|x| x * sm).chain(ak.iter().map(|x| x * sa)).collect();
            let ls = eq7(&xr, &xk).expect("eq7");
            let q = polar(&ls.matrix).expect("polar").rotation;
            let e = rotation_angle_deg(&(r_true.transpose() * q)).to_radians();
            err_e7.push(e * e);

            // Cramér–Rao bound from the Fisher information of the noise-free vectors.
            let mut f = Matrix3::zeros();
            for i in 0..n {
                let r = v(mag0[i][0]);
                f += (Matrix3::identity() * r.norm_squared() - r * r.transpose()) * w_m;
                let r = v(acc0[i][0]);
                f += (Matrix3::identity() * r.norm_squared() - r * r.transpose()) * w_a;
            }
            bound2.push(f.try_inverse().expect("F invertible").trace());

            match report.as_ref().and_then(|r| r.sensors.iter().find(|s| s.sensor == k)).and_then(|s| s.rotation.as_ref()) {
                Some(rot) => {
                    let e = rotation_angle_deg(&(r_true.transpose() * from_rows(&rot.matrix))).to_radians();
                    err_engine.push(e * e);
                }
                None => engine_missing += 1,
            }

            for (rs, ks, wt) in [(&mr, &mk, w_m), (&ar, &ak, w_a)] {
                for (r, q) in rs.iter().zip(ks.iter()) {
                    dump.extend_from_slice(&[r.x, r.y, r.z, q.x, q.y, q.z, wt]);
                }
            }
            for row in 0..3 {
                for col in 0..3 {
                    truth_dump.push(r_true[(row, col)]);
                    ours_dump.push(fit.rotation[(row, col)]);
                }
            }
        }
    }
    let rms = |xs: &[f64]| (xs.iter().sum::<f64>() / xs.len().max(1) as f64).sqrt();
    // Monte Carlo standard error of an RMS: half the relative SE of the mean square.
    let rel_se = |xs: &[f64]| {
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() as f64 - 1.0);
        0.5 * (var / xs.len() as f64).sqrt() / m
    };
    let e_count = err_w.len();
    let stem = format!("acc_{}_{}", sc.name, n);
    write_f64(&work.join(format!("{stem}_pairs.f64")), &dump);
    write_f64(&work.join(format!("{stem}_truth.f64")), &truth_dump);
    write_f64(&work.join(format!("{stem}_ours.f64")), &ours_dump);
    let crb = rms(&bound2);
    json!({
        "scenario": sc.name,
        "n_poses": n,
        "estimates": e_count,
        "rods": seeds,
        "sigma_mag_ut": sigma_m,
        "sigma_acc": sigma_a,
        "files": stem,
        "crb_rms_deg": crb.to_degrees(),
        "wahba_rms_deg": rms(&err_w).to_degrees(),
        "wahba_ratio": rms(&err_w) / crb,
        "wahba_ratio_se": rel_se(&err_w) * rms(&err_w) / crb,
        "eq7_polar_rms_deg": rms(&err_e7).to_degrees(),
        "eq7_polar_ratio": rms(&err_e7) / crb,
        "engine_rms_deg": rms(&err_engine).to_degrees(),
        "engine_ratio": rms(&err_engine) / crb,
        "engine_missing": engine_missing,
        "seconds": t0.elapsed().as_secs_f64(),
    })
}

// ---------------------------------------------------------------- solve speed

fn solve_speed(work: &Path) -> Value {
    let mut rows = Vec::new();
    for &n in &[13usize, 100_000] {
        let cfg = SimConfig { seed: 7, poses: n, ..SimConfig::default() };
        let n_avg = (cfg.hold_s * cfg.rate_hz).floor().max(1.0);
        let (sm, sa) = (cfg.mag_noise_ut / n_avg.sqrt(), cfg.acc_noise / n_avg.sqrt());
        let (w_m, w_a) = (1.0 / (2.0 * sm * sm), 1.0 / (2.0 * sa * sa));
        let (mag, acc, _) = pose_vectors(&cfg, true).expect("sim");
        // [sensor][pose][mag xyz, acc xyz]
        let mut flat = Vec::with_capacity(6 * n * 6);
        for s in 0..6 {
            for i in 0..n {
                flat.extend_from_slice(&mag[i][s]);
                flat.extend_from_slice(&acc[i][s]);
            }
        }
        write_f64(&work.join(format!("solve_{n}.f64")), &flat);
        let set = kernel::PoseSet::from_flat(&flat, n, w_m, w_a);
        let (sample_s, samples) = if n < 1000 { (0.02, 21) } else { (0.1, 11) };
        let (t, reps, _) = time_per_call(|| kernel::solve_all(&set), sample_s, samples);
        rows.push(json!({
            "n_poses": n,
            "seconds": t,
            "reps_per_sample": reps,
            "samples": samples,
            "checksum": kernel::solve_all(&set),
            "w_mag": w_m,
            "w_acc": w_a,
        }));
    }
    json!({ "cases": rows })
}

// ---------------------------------------------------------------- stream

fn stream() -> Value {
    let chunk = 4096usize;
    let cfg = SimConfig { seed: 3, poses: 40, ..SimConfig::default() };
    let bytes = Simulator::new(cfg).expect("sim").generate_all();
    let mut lines = 0u64;
    let mut times = Vec::new();
    for _ in 0..7 {
        let t = Instant::now();
        let mut e = Engine::new(EngineConfig::new());
        for c in bytes.chunks(chunk) {
            e.feed(c);
        }
        e.finish();
        times.push(t.elapsed().as_secs_f64());
        lines = e.stats().lines;
    }
    let t = median(times);

    // One full report of 6 sensors and 100 poses from a simulated stream.
    let cfg = SimConfig { seed: 5, poses: 100, ..SimConfig::default() };
    let stream100 = Simulator::new(cfg).expect("sim").generate_all();
    let mut e = Engine::new(EngineConfig::new());
    for c in stream100.chunks(chunk) {
        e.feed(c);
    }
    e.finish();
    let poses = e.poses().len();
    let (t_report, _, _) = time_per_call(|| e.report(0).map(|r| r.sensors.len() as f64).unwrap_or(-1.0), 0.05, 15);
    let (t_report_json, _, _) = time_per_call(|| e.report(0).map(|r| r.to_json().len() as f64).unwrap_or(-1.0), 0.05, 15);
    json!({
        "chunk_bytes": chunk,
        "bytes": bytes.len(),
        "lines": lines,
        "seconds": t,
        "bytes_per_s": bytes.len() as f64 / t,
        "report_poses": poses,
        "report_seconds": t_report,
        "report_json_seconds": t_report_json,
    })
}

fn engine_with_poses(poses: usize) -> Engine {
    let cfg = SimConfig { seed: 5, poses, ..SimConfig::default() };
    let stream = Simulator::new(cfg).expect("sim").generate_all();
    let mut e = Engine::new(EngineConfig::new());
    for c in stream.chunks(4096) {
        e.feed(c);
    }
    e.finish();
    e
}

fn profile_report(seconds: f64) -> Value {
    let e = engine_with_poses(100);
    let t = Instant::now();
    let mut n = 0;
    loop {
        e.report_live(0, 0.05).expect("report");
        n += 1;
        if t.elapsed().as_secs_f64() >= seconds {
            break;
        }
    }
    json!({ "reports": n, "seconds": t.elapsed().as_secs_f64() })
}

/// A first report (it makes the fits the later ones reuse), then `count`
/// more: a fixed amount of work for an instruction count.
fn profile_report_count(count: usize) -> Value {
    let e = engine_with_poses(100);
    e.report_live(0, 0.05).expect("report");
    let t = Instant::now();
    for _ in 0..count {
        e.report_live(0, 0.05).expect("report");
    }
    json!({ "reports": count, "seconds": t.elapsed().as_secs_f64() })
}

fn profile_feed() -> Value {
    let cfg = SimConfig { seed: 3, poses: 40, ..SimConfig::default() };
    let bytes = Simulator::new(cfg).expect("sim").generate_all();
    let t = Instant::now();
    let mut runs = 0;
    while t.elapsed().as_secs_f64() < 5.0 {
        let mut e = Engine::new(EngineConfig::new());
        for c in bytes.chunks(4096) {
            e.feed(c);
        }
        e.finish();
        runs += 1;
    }
    json!({ "runs": runs, "bytes_per_s": (runs * bytes.len()) as f64 / t.elapsed().as_secs_f64() })
}

/// The soak of bench/browser.mjs natively, with the live heap counted: what
/// the engine holds (live) and its high-water mark (peak) each simulated hour.
fn profile_memory(which: &str) -> Value {
    use std::sync::atomic::Ordering::Relaxed;
    let cfg = if which == "moving" {
        SimConfig { seed: 11, poses: 4801, ..SimConfig::default() }
    } else {
        SimConfig { seed: 12, poses: 12, hold_s: 2400.0, move_s: 3.0, ..SimConfig::default() }
    };
    let mut sim = Simulator::new(cfg).expect("sim");
    let mut e = Engine::new(EngineConfig::new());
    let mut buf = Vec::new();
    let mut t_s = 0u64;
    let mut rows = Vec::new();
    let base = LIVE.load(Relaxed);
    while !sim.is_done() {
        buf.clear();
        sim.next_chunk(1000.0, &mut buf);
        e.feed(&buf);
        t_s += 1;
        if t_s % 300 == 0 {
            let _ = e.report(0);
        }
        if t_s == 60 || t_s % 1800 == 0 {
            rows.push(json!({ "t_s": t_s, "live_bytes": LIVE.load(Relaxed) - base, "peak_bytes": PEAK.load(Relaxed) - base, "poses": e.poses().len() }));
        }
    }
    json!({ "stream": which, "samples": rows })
}

//! The randomized sweep: simulated rods unlike the fault battery's
//! (tests/faults.rs), each drawn from a seeded generator ([`case`]): 6 to
//! 100 poses, quiet to noisy MEMS, fields of 25–65 µT at dips from the
//! equator to near the poles (either hemisphere), mountings turned up to
//! 180°, hard iron, soft iron and accelerometer errors of real parts,
//! gyroscope offsets, 25–200 Hz, the long, wide and MotionCal forms, one IMU
//! alone, and each fault of the battery on top of that variety. Each rod is
//! streamed into the engine and judged against the simulator's truth: the
//! warning codes it deserves (the fault's, `too_few_poses` under 13 poses,
//! `field_inhomogeneous` where the true field varies far beyond the noise)
//! must be raised, and no other (consequences the messages explain are
//! allowed: see [`run`]); every rotation and alignment must lie within 3
//! (4 under 13 poses) of its own uncertainties (plus 0.05°) of the truth;
//! a one-IMU rod must get no rotation; every held pose must be found.
//!
//! `the_sweep_matches_its_table` runs the first [`SMALL_RODS`] rods on
//! every `cargo test` and checks the tally in docs/reliability.md;
//! `the_long_sweep` (ignored: `cargo test --release --test sweep --
//! --ignored`) runs [`LONG_RODS`] and checks its own table. `UPDATE_DOCS=1`
//! rewrites both. `explore` prints every rod (`SWEEP_FROM`, `SWEEP_RODS`,
//! `SWEEP_VERBOSE=1`, `SWEEP_SET='{"field": value}'` to change one).

#![cfg(not(target_arch = "wasm32"))]

mod common;

use common::warned::At;
use std::collections::{BTreeMap, BTreeSet};

use nalgebra::{Matrix3, Vector3};
use rodcal::engine::{Engine, EngineConfig};
use rodcal::report::Report;
use rodcal::sim::{AccUnits, FaultAt, IronConfig, MagAxes, MagUnits, MagnetPass, Motion, SimConfig, SimFormat, SimQuantity, Simulator, SlipConfig, Truth};
use rodcal::solve::from_rows;

/// SplitMix64.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    /// Log-uniform in `lo..hi`.
    fn log_range(&mut self, lo: f64, hi: f64) -> f64 {
        (lo.ln() + (hi.ln() - lo.ln()) * self.unit()).exp()
    }
    fn pick<T: Copy>(&mut self, v: &[T]) -> T {
        v[(self.next() % v.len() as u64) as usize]
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

#[derive(Debug, Clone)]
struct Case {
    cfg: SimConfig,
    fault: &'static str,
    /// Codes it must raise.
    expect: Vec<(&'static str, At)>,
    /// Codes that are also true of it (consequences of the fault).
    also: Vec<&'static str>,
    /// Codes that may be raised at a sensor (neither verdict is wrong).
    maybe: Vec<(&'static str, usize)>,
    /// Sensors whose rotation is not judged.
    no_rotation: Vec<usize>,
    /// Whether the alignments are judged.
    align_judged: bool,
}

const FAULTS: &[&str] = &[
    "none", "none", "none", "slip", "reference_slip", "magnet", "iron", "dead", "saturated", "mag_units", "acc_units", "gyro_units", "mag_axes",
    "mag_alignment", "gyro_bias_large", "yaw_only",
];

fn field(rng: &mut Rng) -> [f64; 3] {
    let f = rng.range(25.0, 65.0);
    // Dip from near the equator to near the poles, either hemisphere.
    let band = rng.pick(&[(0.0, 20.0), (20.0, 75.0), (75.0, 85.0)]);
    let dip = rng.range(band.0, band.1).to_radians();
    let dip = if rng.unit() < 0.25 { -dip } else { dip };
    let decl = rng.range(-30.0, 30.0f64).to_radians();
    [f * dip.cos() * decl.sin(), f * dip.cos() * decl.cos(), -f * dip.sin()]
}

fn case(seed: u64) -> Case {
    let mut rng = Rng(seed.wrapping_mul(0x2545_f491_4f6c_dd1d) ^ 0x5eed);
    let one = rng.unit() < 0.2;
    let poses = rng.pick(&[6usize, 8, 13, 13, 30, 100]);
    // Quiet to noisy MEMS: LIS3MDL/AK8963 about 0.1–0.6 µT RMS, hobby parts more.
    let noise = rng.unit();
    let mut cfg = SimConfig {
        seed: rng.next() % 1_000_000,
        sensors: if one { 1 } else { 6 },
        heights_m: if one { vec![0.985] } else { rodcal::sim::DEFAULT_HEIGHTS_M.to_vec() },
        poses,
        misalignment_deg: rng.pick(&[3.0, 10.0, 45.0, 180.0]),
        turned_sensor: if !one && rng.unit() < 0.3 { Some(1 + rng.below(5)) } else { None },
        hard_iron_ut: rng.log_range(1.0, 60.0),
        gain_error: rng.range(0.0, 0.08),
        mag_noise_ut: 0.05 + noise * 1.2,
        acc_bias: rng.range(0.0, 0.4),
        acc_scale_error: rng.range(0.0, 0.03),
        acc_noise: 0.004 + noise * 0.05,
        gyro_bias_dps: rng.range(0.0, 5.0),
        gyro_scale_error: rng.range(0.0, 0.02),
        gyro_noise_dps: 0.02 + noise * 0.25,
        field_ut: field(&mut rng),
        rate_hz: rng.pick(&[25.0, 50.0, 100.0, 200.0]),
        hold_s: if poses >= 30 { rng.range(1.6, 2.5) } else { rng.range(1.6, 4.0) },
        move_s: if poses >= 30 { rng.range(1.5, 2.5) } else { rng.range(1.5, 4.0) },
        ..SimConfig::default()
    };
    if rng.unit() < 0.15 && poses <= 30 {
        cfg.motion = Motion::Sweep;
        cfg.sweep_s = 12.0 * poses as f64;
    }
    if one && rng.unit() < 0.5 {
        // MotionCal lines carry no time: the engine times them from the
        // rod's turns (src/engine/timing.rs), at whatever rate the sketch prints.
        cfg.format = SimFormat::MotioncalRaw;
    } else if !one && rng.unit() < 0.3 {
        cfg.format = SimFormat::Wide;
    }
    let n = cfg.sensors;
    let mut c = Case { cfg, fault: "none", expect: vec![], also: vec![], maybe: vec![], no_rotation: vec![], align_judged: true };
    let fault = rng.pick(FAULTS);
    let raw = c.cfg.format == SimFormat::MotioncalRaw;
    if raw {
        // A statement about the reading: the turns did not fix the rate
        // of lines without times (true whenever it is said).
        c.also.push("rate_assumed");
    }
    let cycle_s = |c: &SimConfig| c.hold_s + if c.motion == Motion::Sweep { c.sweep_s / (c.poses as f64 - 1.0) } else { c.move_s };
    match fault {
        "slip" | "reference_slip" if poses >= 8 && (fault == "slip" || n > 2) => {
            let sensor = if fault == "slip" { rng.below(n) } else { 0 };
            let after = 3 + rng.below(poses - 6);
            c.cfg.slip = Some(SlipConfig { sensor, after_pose: after - 1, angle_deg: rng.range(1.5, 5.0) });
            if n > 1 {
                c.expect.push(("sensor_moved", At::Sensor(if fault == "slip" { sensor } else { 0 })));
            }
            c.fault = fault;
        }
        "magnet" => {
            let sensor = rng.below(n);
            let i = 1 + rng.below(poses - 2);
            let cyc = cycle_s(&c.cfg);
            let mv = cyc - c.cfg.hold_s;
            let dir = Vector3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)).normalize() * rng.range(20.0, 40.0);
            c.cfg.magnet_pass = Some(MagnetPass {
                sensor,
                start_s: i as f64 * cyc + c.cfg.hold_s + 0.1 * mv,
                duration_s: 0.8 * mv,
                field_ut: [dir.x, dir.y, dir.z],
            });
            c.expect.push(("outliers", At::Sensor(sensor)));
            c.fault = fault;
        }
        "iron" if n > 1 => {
            c.cfg.iron = Some(IronConfig::default());
            c.fault = fault;
            c.align_judged = false;
        }
        "dead" => {
            let sensor = rng.below(n);
            let quantity = rng.pick(&[SimQuantity::Magnetometer, SimQuantity::Accelerometer, SimQuantity::Gyroscope]);
            c.cfg.dead = Some(FaultAt { sensor, quantity });
            c.expect.push(("sensor_dead", At::Sensor(sensor)));
            c.fault = fault;
        }
        "saturated" => {
            let sensor = rng.below(n);
            let quantity = rng.pick(&[SimQuantity::Magnetometer, SimQuantity::Accelerometer]);
            c.cfg.saturated = Some(FaultAt { sensor, quantity });
            c.expect.push(("sensor_saturated", At::Sensor(sensor)));
            c.fault = fault;
        }
        "mag_units" if !raw => {
            c.cfg.mag_units = rng.pick(&[MagUnits::MilliGauss, MagUnits::NanoTesla, MagUnits::Gauss]);
            c.expect.push(("units_suspect", if n > 1 { At::Rod } else { At::Any }));
            c.fault = fault;
        }
        "acc_units" if !raw => {
            c.cfg.acc_units = rng.pick(&[AccUnits::G, AccUnits::MilliG]);
            c.expect.push(("units_suspect", if n > 1 { At::Rod } else { At::Any }));
            c.fault = fault;
        }
        "gyro_units" if !raw => {
            c.cfg.gyro_units_per_dps = rng.pick(&[std::f64::consts::PI / 180.0, 131.0, 16.4]);
            c.expect.push(("units_suspect", if n > 1 { At::Rod } else { At::Any }));
            c.fault = fault;
        }
        "mag_axes" => {
            c.cfg.mag_axes = rng.pick(&[MagAxes::Mpu9250, MagAxes::MirroredX]);
            c.cfg.mag_alignment_deg = rng.range(0.0, 2.5);
            c.expect.push(("axis_convention", if n > 1 { At::Rod } else { At::Any }));
            c.fault = fault;
        }
        "mag_alignment" => {
            c.cfg.mag_alignment_deg = rng.range(1.0, 3.0);
            c.fault = fault;
        }
        "gyro_bias_large" => {
            c.cfg.gyro_bias_dps = rng.range(5.0, 30.0);
            c.fault = fault;
        }
        "yaw_only" if n > 1 && poses <= 30 => {
            c.cfg.motion = Motion::YawOnly;
            c.expect.push(("poor_excitation", At::Any));
            c.also.extend(["eq7_singular", "intrinsic_unidentified", "intrinsic_partial", "uncalibrated_rotation", "uncertain_rotation"]);
            c.align_judged = false;
            c.fault = fault;
        }
        _ => {}
    }
    if poses < 13 {
        c.expect.push(("too_few_poses", At::Rod));
        // What too few poses leave undetermined, as the messages say.
        c.also.extend(["intrinsic_unidentified", "uncalibrated_rotation", "sensor_disagreement", "uncertain_rotation"]);
    }
    // The data fix only a simpler magnetometer or accelerometer model: the
    // fit's own standard errors say so, whatever the rod.
    c.also.push("intrinsic_partial");
    c
}

/// The smallest eigenvalue of the scatter `mean(u u')` of the poses'
/// gravity directions in the rod frame (1/3 when they cover the sphere, 0
/// when they lie on one great circle).
fn pose_spread(t: &Truth) -> f64 {
    let mut s = Matrix3::zeros();
    for q in &t.pose_rotations {
        let u = Vector3::new(q[2][0], q[2][1], q[2][2]);
        s += u * u.transpose();
    }
    (s / t.pose_rotations.len() as f64).symmetric_eigenvalues().min()
}

/// The true field at each sensor in each pose (Earth's plus the iron's), in
/// the rod frame, and gravity's direction there: the spread of its
/// magnitude (% of the mean) and of its angle to gravity (degrees).
fn true_inhomogeneity(cfg: &SimConfig, t: &Truth) -> Vec<(f64, f64)> {
    (0..cfg.sensors)
        .map(|k| {
            let mut lens = Vec::new();
            let mut dips = Vec::new();
            for q in &t.pose_rotations {
                let q = from_rows(q);
                let p = Vector3::new(0.0, 0.0, 1.0) + q * Vector3::new(0.0, 0.0, cfg.heights_m[k] - cfg.pivot_height_m);
                let mut b = Vector3::from(cfg.field_ut);
                if let Some(iron) = &cfg.iron {
                    let r = p - Vector3::from(iron.position_m);
                    b += Vector3::from(rodcal::sim::dipole_field_ut([r.x, r.y, r.z], iron.moment_am2));
                }
                lens.push(b.norm());
                dips.push(b.angle(&Vector3::z()).to_degrees());
            }
            let sd = |v: &[f64]| {
                let m = v.iter().sum::<f64>() / v.len() as f64;
                ((v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0)).sqrt(), m)
            };
            let (l_sd, l_mean) = sd(&lens);
            (100.0 * l_sd / l_mean, sd(&dips).0)
        })
        .collect()
}

fn angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (((a * b.transpose()).trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

struct Outcome {
    raised: BTreeMap<String, BTreeSet<Option<usize>>>,
    errors: Vec<String>,
    max_rot: f64,
    max_align: f64,
}

fn run(c: &mut Case) -> Outcome {
    let mut sim = Simulator::new(c.cfg.clone()).expect("valid config");
    let truth: Truth = sim.truth().clone();
    // What the poses themselves allow: on (nearly) one great circle of
    // gravity directions no sensor's own calibration is determined.
    if pose_spread(&truth) < 0.02 {
        c.also.extend(["intrinsic_unidentified", "intrinsic_partial", "eq7_singular", "uncalibrated_rotation", "uncertain_rotation"]);
    }
    // The field deserves field_inhomogeneous where it truly varies far beyond
    // what the noise of a pose's mean shows (and the test's floors), and
    // nowhere it is flat to a tenth of them; in between either verdict is right.
    if c.cfg.iron.is_some() {
        let f = Vector3::from(c.cfg.field_ut).norm();
        let n = (c.cfg.hold_s - 0.3) * c.cfg.rate_hz;
        let noise_pct = 100.0 * c.cfg.mag_noise_ut / n.sqrt() / f;
        for (k, (l, d)) in true_inhomogeneity(&c.cfg, &truth).into_iter().enumerate() {
            if std::env::var_os("SWEEP_VERBOSE").is_some() {
                println!("  true inhomogeneity at {k}: {l:.3} % {d:.3}° (noise {noise_pct:.3} %)");
            }
            let strong = l > 2.0 * (5.0 * noise_pct).max(0.2) || d > 2.0 * (5.0 * noise_pct.to_radians().to_degrees()).max(0.2);
            if strong {
                c.expect.push(("field_inhomogeneous", At::Sensor(k)));
            } else if l > 0.02 || d > 0.02 {
                c.maybe.push(("field_inhomogeneous", k));
            }
            // The iron bends the field along the rod's moves too, where it
            // passes nearer the iron than at the holds: points of the motion
            // off the sensor's ellipsoid are then true of the field, and
            // `outliers` says so (a magnet, or iron near the rod's path).
            if l > 0.02 || d > 0.02 {
                c.maybe.push(("outliers", k));
            }
        }
    }
    let bytes = sim.generate_all();
    let mut e = Engine::new(EngineConfig::new());
    e.feed(&bytes);
    e.finish();
    let r: Report = e.report(0).expect("report");
    if std::env::var_os("SWEEP_VERBOSE").is_some() {
        for w in &r.warnings {
            println!("  {} {:?} {:?}: {}", w.code.as_str(), w.sensor, w.quantity, w.message);
        }
        for (p, (t0, t1)) in e.poses().iter().zip(truth.pose_times_ms.iter().chain(std::iter::repeat(&(0.0, 0.0)))) {
            let sp = &p.sensors[0];
            println!(
                "  pose {} {:.0}-{:.0} (held {t0:.0}-{t1:.0}) n={} acc={:?} |acc|={:.3} acc_std={:?} |mag|={:.2}",
                p.id,
                p.t_start_ms,
                p.t_end_ms,
                sp.n,
                sp.acc.map(|a| a.map(|x| (x * 100.0).round() / 100.0)),
                sp.acc.map_or(0.0, |a| Vector3::from(a).norm()),
                sp.acc_std.map(|a| a.map(|x| (x * 1000.0).round() / 1000.0)),
                sp.mag.map_or(0.0, |a| Vector3::from(a).norm())
            );
        }
        for h in &r.homogeneity.sensors {
            println!("  homog {h:?}");
        }
        for i in &r.intrinsic {
            println!("  intrinsic {}", serde_json::to_string(i).unwrap_or_default());
        }
        for s in &r.sensors {
            let b = &s.by_quantity;
            for (q, qr) in [("mag", &b.magnetometer), ("acc", &b.accelerometer), ("gyro", &b.gyroscope)] {
                if let Some(qr) = qr {
                    let err = angle(&from_rows(&qr.matrix), &truth.rotation(0, s.sensor));
                    println!("  sensor {} {q}: {err:.3}° off, ±{:.3}°, {} pairs, {}, residual {:.4}, used {}", s.sensor, qr.uncertainty_deg, qr.pairs, qr.vectors, qr.residual_rms, qr.used);
                }
            }
        }
    }
    let mut raised: BTreeMap<String, BTreeSet<Option<usize>>> = BTreeMap::new();
    for w in &r.warnings {
        raised.entry(w.code.as_str().to_string()).or_default().insert(w.sensor);
    }
    let mut errors = Vec::new();
    if r.poses != c.cfg.poses {
        errors.push(format!("{} poses found of {} held", r.poses, c.cfg.poses));
    }
    // Lines without times are timed from the rod's turns wherever a
    // magnetometer and a gyroscope in plausible units turn together: the
    // rate within 3 of its uncertainties of the simulator's.
    let untimeable = c.fault == "gyro_units" || [c.cfg.dead, c.cfg.saturated].iter().flatten().any(|f| f.quantity != SimQuantity::Accelerometer);
    if c.cfg.format == SimFormat::MotioncalRaw && !untimeable {
        match r.input.line_rate {
            Some(l) if l.source == rodcal::report::RateSource::Magnetometer => {
                let u = l.uncertainty_hz.unwrap_or(0.0);
                if (l.hz - c.cfg.rate_hz).abs() > 3.0 * u {
                    errors.push(format!("line rate {:.1} ± {u:.1} Hz for {} Hz", l.hz, c.cfg.rate_hz));
                }
            }
            other => errors.push(format!("line rate not found: {:?}", other.map(|l| l.source))),
        }
    }
    let mut max_rot: f64 = 0.0;
    let k_sigma = if c.cfg.poses < 13 { 4.0 } else { 3.0 };
    for s in &r.sensors {
        if c.no_rotation.contains(&s.sensor) || c.fault == "yaw_only" {
            continue;
        }
        let Some(rot) = &s.rotation else {
            errors.push(format!("sensor {} has no rotation", s.sensor));
            continue;
        };
        let err = angle(&from_rows(&rot.matrix), &truth.rotation(0, s.sensor));
        max_rot = max_rot.max(err);
        if err > k_sigma * rot.uncertainty_deg + 0.05 {
            errors.push(format!("sensor {}: rotation {err:.3}° off, beyond {k_sigma}× ±{:.3}°", s.sensor, rot.uncertainty_deg));
        }
    }
    let inhomogeneous: Vec<usize> = r.homogeneity.sensors.iter().filter(|h| !h.homogeneous).map(|h| h.sensor).collect();
    let mut max_align: f64 = 0.0;
    for i in &r.intrinsic {
        let Some(al) = i.magnetometer.as_ref().and_then(|m| m.alignment.as_ref()) else { continue };
        let a = from_rows(&al.matrix);
        let t = truth.mag_alignment.as_ref().map_or(Matrix3::identity(), |v| from_rows(&v[i.sensor]));
        let a = if a.determinant() * t.determinant() < 0.0 { -a } else { a };
        let err = angle(&a, &t);
        if c.align_judged && !inhomogeneous.contains(&i.sensor) {
            max_align = max_align.max(err);
            if err > 3.0 * al.uncertainty_deg + 0.05 {
                errors.push(format!("sensor {}: alignment {err:.3}° off, beyond 3× ±{:.3}°", i.sensor, al.uncertainty_deg));
            }
        }
    }
    if c.cfg.sensors == 1 && r.sensors.iter().any(|s| s.rotation.is_some()) {
        errors.push("a rotation against a reference that does not exist".into());
    }
    Outcome { raised, errors, max_rot, max_align }
}

fn judge(c: &Case, o: &Outcome) -> Vec<String> {
    let mut errs = o.errors.clone();
    for (code, at) in &c.expect {
        let got = o.raised.get(*code);
        let ok = at.raised_in(got);
        if !ok {
            errs.push(format!("MISS {code} ({at:?})"));
        }
    }
    for (code, set) in &o.raised {
        if code == "not_orthogonal" || c.also.contains(&code.as_str()) {
            continue;
        }
        let wrong: BTreeSet<Option<usize>> = set
            .iter()
            .copied()
            .filter(|at| {
                !c.expect.iter().any(|(e, a)| {
                    e == code
                        && match (a, at) {
                            (At::Sensor(s), Some(x)) => s == x,
                            (At::Rod, None) | (At::Any, _) => true,
                            _ => false,
                        }
                }) && !at.is_some_and(|x| c.maybe.contains(&(code.as_str(), x)))
            })
            .collect();
        if !wrong.is_empty() {
            errs.push(format!("FALSE {code} {wrong:?}"));
        }
    }
    errs
}

fn describe(c: &Case) -> String {
    let f = Vector3::from(c.cfg.field_ut);
    let dip = (-f.z / f.norm()).asin().to_degrees();
    format!(
        "{} sensors={} poses={} motion={:?} fmt={:?} rate={} hold={:.1} move={:.1} |B|={:.0} dip={:.0} mag_noise={:.2} acc_noise={:.3} gyro_noise={:.2} hard_iron={:.0} gain={:.3} mis={} gbias={:.1} gyro_units={:.4} seed={}",
        c.fault,
        c.cfg.sensors,
        c.cfg.poses,
        c.cfg.motion,
        c.cfg.format,
        c.cfg.rate_hz,
        c.cfg.hold_s,
        c.cfg.move_s,
        f.norm(),
        dip,
        c.cfg.mag_noise_ut,
        c.cfg.acc_noise,
        c.cfg.gyro_noise_dps,
        c.cfg.hard_iron_ut,
        c.cfg.gain_error,
        c.cfg.misalignment_deg,
        c.cfg.gyro_bias_dps,
        c.cfg.gyro_units_per_dps,
        c.cfg.seed
    )
}

/// Rods run by every `cargo test` (about 20 s in the dev profile).
const SMALL_RODS: u64 = 200;
/// Rods of the long sweep.
const LONG_RODS: u64 = 1000;

const DOC: &str = "docs/reliability.md";

/// Judges `count` rods from `from`; prints each when `print`. The tally, and
/// the rods judged wrong.
fn sweep(from: u64, count: u64, print: bool) -> (Tally, Vec<String>) {
    let mut bad = Vec::new();
    let mut tally = Tally::default();
    for i in from..from + count {
        let mut c = case(i);
        if let Ok(set) = std::env::var("SWEEP_SET") {
            let mut v = serde_json::to_value(&c.cfg).expect("config JSON");
            let extra: serde_json::Value = serde_json::from_str(&set).expect("SWEEP_SET is a JSON object");
            for (k, x) in extra.as_object().expect("object") {
                v[k] = x.clone();
            }
            c.cfg = serde_json::from_value(v).expect("config");
        }
        let t = std::time::Instant::now();
        let o = run(&mut c);
        let errs = judge(&c, &o);
        tally.add(&c, &errs);
        let line = format!(
            "rod {i}: {} | {:.1}s rot {:.3}° align {:.3}° | {}",
            describe(&c),
            t.elapsed().as_secs_f64(),
            o.max_rot,
            o.max_align,
            if errs.is_empty() { "ok".to_string() } else { errs.join("; ") }
        );
        if print {
            println!("{line}");
        }
        if !errs.is_empty() {
            bad.push(line);
        }
    }
    (tally, bad)
}

/// What a sweep got: rods, rods judged right, and per kind of error the
/// rods that showed it.
#[derive(Default)]
struct Tally {
    rods: u64,
    one_imu: u64,
    right: u64,
    by_fault: BTreeMap<&'static str, (u64, u64)>,
    errors: BTreeMap<String, u64>,
}

impl Tally {
    fn add(&mut self, c: &Case, errs: &[String]) {
        self.rods += 1;
        self.one_imu += u64::from(c.cfg.sensors == 1);
        self.right += u64::from(errs.is_empty());
        let f = self.by_fault.entry(c.fault).or_default();
        f.0 += 1;
        f.1 += u64::from(errs.is_empty());
        let kinds: BTreeSet<String> = errs.iter().map(|e| kind(e)).collect();
        for k in kinds {
            *self.errors.entry(k).or_default() += 1;
        }
    }

    fn table(&self) -> String {
        let mut s = format!(
            "{} rods ({} of them one IMU alone), {} judged right.\n\n| fault | rods | judged right |\n|---|---|---|\n",
            self.rods, self.one_imu, self.right
        );
        for (f, (n, ok)) in &self.by_fault {
            s.push_str(&format!("| {f} | {n} | {ok} |\n"));
        }
        s.push_str("\n| error | rods |\n|---|---|\n");
        for (e, n) in &self.errors {
            s.push_str(&format!("| {e} | {n} |\n"));
        }
        s
    }
}

/// The kind of one judged error, without its numbers and sensors.
fn kind(e: &str) -> String {
    if let Some(rest) = e.strip_prefix("FALSE ") {
        return format!("false `{}`", rest.split(' ').next().unwrap_or(rest));
    }
    if let Some(rest) = e.strip_prefix("MISS ") {
        return format!("missed `{}`", rest.split(' ').next().unwrap_or(rest));
    }
    if e.contains("rotation") && e.contains("off") {
        return "rotation beyond its uncertainty".into();
    }
    if e.contains("alignment") && e.contains("off") {
        return "alignment beyond its uncertainty".into();
    }
    if e.contains("poses found") {
        return "poses found ≠ poses held".into();
    }
    if e.starts_with("line rate") {
        return if e.contains("not found") { "line rate not found (read at the assumed rate)" } else { "line rate beyond its uncertainty" }.into();
    }
    e.to_string()
}

/// Checks (or with `UPDATE_DOCS` rewrites) the table between `name`'s markers.
fn check_doc(name: &str, table: &str) {
    let begin = format!("<!-- {name}:begin (generated by tests/sweep.rs) -->");
    let end = format!("<!-- {name}:end -->");
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(DOC);
    let doc = std::fs::read_to_string(&path).expect("docs/reliability.md");
    let (Some(b), Some(e)) = (doc.find(&begin), doc.find(&end)) else { panic!("{DOC} lacks the {name} markers") };
    let want = format!("\n{table}");
    if std::env::var_os("UPDATE_DOCS").is_some() {
        std::fs::write(&path, format!("{}{}{}{}", &doc[..b], begin, want, &doc[e..])).expect("write doc");
    } else {
        assert_eq!(&doc[b + begin.len()..e], want, "the {name} table in {DOC} is out of date: run UPDATE_DOCS=1 cargo test --test sweep (--release -- --ignored for the long sweep)");
    }
}

/// `rods` rods swept, the ones judged wrong printed, the tally against the
/// table `name` of the doc.
fn sweep_against_table(name: &str, rods: u64) {
    let (tally, bad) = sweep(0, rods, false);
    for b in &bad {
        println!("{b}");
    }
    check_doc(name, &tally.table());
}

#[test]
fn the_sweep_matches_its_table() {
    sweep_against_table("sweep-small", SMALL_RODS);
}

#[test]
#[ignore]
fn the_long_sweep() {
    sweep_against_table("sweep-long", LONG_RODS);
}

/// Rods that showed a false alarm or a miss before its fix, judged on
/// every run whatever the tables say.
#[test]
fn the_rods_that_showed_a_fault_of_the_diagnosis() {
    // (rod, what was wrong)
    let pinned: &[(u64, &str)] = &[
        // A weak field near the equator, noisy: only a sphere model of the
        // magnetometers; the soft iron it leaves made every sensor's field
        // look inhomogeneous.
        (152, "false field_inhomogeneous"),
        // Eight poses, the accelerometers' cross-axis terms unmodelled: the
        // dip's spread was judged against noise alone.
        (12, "false field_inhomogeneous"),
        // Noisy sensors (0.8–0.9 µT) whose turns leave 40 of 100 regions
        // empty: the full ellipsoid's own uncertainty at the poses'
        // directions turned and stretched their fields by more than the
        // noise of a pose's mean, which was all the test allowed.
        (73, "false field_inhomogeneous"),
        (370, "false field_inhomogeneous"),
        // Magnetometers in gauss, fitted on the 13 pose means: their
        // fit's residual (4 degrees of freedom) understated its
        // uncertainty.
        (492, "false field_inhomogeneous"),
        // Six poses: the alignment's residual has 2 degrees of freedom, and
        // its uncertainty scaled by their scatter claimed ±0.04° for an
        // alignment 0.54° off (Student's t widens it).
        (131, "alignment"),
        (806, "alignment"),
        (149, "alignment"),
        // Iron close to the rod's path, or a magnet carried past, left the
        // motion points of a sensor off every ellipsoid: no fit, and
        // `intrinsic_unidentified` asked for more directions where 30 or
        // 100 poses had them all; the poses' fit now calibrates the sensor,
        // the homogeneity test judges its poses, and the motion points off
        // that fit are the outliers.
        (9, "field_inhomogeneous"),
        (154, "intrinsic_unidentified"),
        (762, "field_inhomogeneous"),
        (972, "outliers"),
        (875, "outliers"),
        // A MotionCal stream at 25 Hz from an MPU-9250 (its AK8963's axes
        // swapped and one reversed): the turns did not fit the period in
        // one frame, the stream was read at the assumed 100 Hz, and its
        // 2 s holds as 0.5 s: no pose.
        (782, "poses found"),
        // One IMU whose gyroscope is far off zero, or sends raw counts: no pose.
        (15, "poses found"),
        (130, "poses found"),
        // Accelerometers of 0.05 m/s² noise: at 200 Hz a sample crossed the
        // fixed 0.25 m/s² (rod 105), at 25 Hz the running mean's drift 0.1
        // (rod 82); a magnetometer's drift against a noise estimate of 200 ms
        // (rods 139 and 56, whose hold of 1.8 s was cut under a pose's 1 s):
        // held poses split in two, or lost.
        (105, "poses found"),
        (82, "poses found"),
        (139, "poses found"),
        (56, "poses found"),
        // Slow sweeps whose holds line up near one great circle: the
        // accelerometers' gains are not calibrated, and the rotation of
        // their centred vectors claimed the residual's uncertainty alone
        // while the unknown gains turned it by a degree.
        (106, "sensor_disagreement"),
        (194, "sensor_disagreement"),
        (395, "sensor_disagreement"),
        (461, "sensor_disagreement"),
        (512, "sensor_disagreement"),
        (810, "sensor_disagreement"),
        (74, "rotation"),
        (689, "rotation"),
        // The same sweeps with magnetometers turned inside their IMU: no
        // alignment without a calibrated accelerometer, and the
        // magnetometer's rotation claimed none of the misalignment it carries.
        (96, "sensor_disagreement"),
        (576, "sensor_disagreement"),
        (850, "sensor_disagreement"),
        (887, "sensor_disagreement"),
        (704, "rotation"),
        // Turning about the vertical only, gyroscopes of differing offsets:
        // before the first pose any rate passed, and the first still run
        // went on into the turn (holds merged or split, or poses lost).
        (104, "poses found"),
        (326, "poses found"),
        (438, "poses found"),
        (803, "poses found"),
        // Slow sweeps with gyroscopes in rad/s: a move's 32 °/s read 0.56,
        // under the 3 of a still sensor, and the slow ends of the moves were
        // taken for holds (holds split in two; rod 568's second hold still is,
        // its unit named only at the third). In raw counts: never named
        // (rods 202, 928), or, one IMU alone, its noise of 4 counts beyond
        // the 3 of a still rate before the first pose (rod 745: no pose).
        (86, "poses found"),
        (379, "poses found"),
        (979, "poses found"),
        (745, "poses found"),
        (202, "units_suspect"),
        (928, "units_suspect"),
        // The reference's mount slipped by 1.5–5°: every sensor's rotation
        // against it turned alike, but only some of the five showed it
        // alone, and those were named as the sensors that moved (the
        // reference only when all five did). One turn of every sensor's
        // data is now tested beside each sensor's own.
        (100, "sensor_moved"),
        (306, "sensor_moved"),
        (595, "sensor_moved"),
        (949, "sensor_moved"),
        (952, "sensor_moved"),
        // After a slip, the latest mounting's magnetometer rotation left out
        // the error of the magnetometers' alignments, which turns every
        // field vector of a sensor alike (the rotation of all poses had
        // it): 0.3–0.9° off against ±0.05–0.19°.
        (51, "rotation"),
        (314, "rotation"),
        (734, "rotation"),
    ];
    let mut errs = Vec::new();
    for &(i, what) in pinned {
        let mut c = case(i);
        let o = run(&mut c);
        for e in judge(&c, &o) {
            if e.to_lowercase().contains(what) {
                errs.push(format!("rod {i} ({}): {e}", describe(&c)));
            }
        }
    }
    assert!(errs.is_empty(), "{}", errs.join("\n"));
}

#[test]
#[ignore]
fn explore() {
    let from: u64 = std::env::var("SWEEP_FROM").ok().and_then(|v| v.parse().ok()).unwrap_or(0);
    let count: u64 = std::env::var("SWEEP_RODS").ok().and_then(|v| v.parse().ok()).unwrap_or(50);
    let (tally, bad) = sweep(from, count, true);
    println!("{} of {count} rods judged wrong\n{}", bad.len(), tally.table());
}

//! Pose detection tests: holds and moves of simulated samples, gyroscope
//! bias, units, and what a pose keeps.

use super::*;
use super::noise::chi3_quantile;

fn sample(t: f64, k: u8, acc: [f64; 3], gyro: [f64; 3]) -> Sample {
    Sample { t_ms: t, sensor: k, acc: Some(acc), gyro: Some(gyro), mag: Some([20.0, 0.0, -44.0]) }
}

/// Holds of `hold` ms separated by `mv` ms of turning at 30 deg/s.
fn run(holds: usize, hold: f64, mv: f64) -> Vec<(Vec<SensorPose>, f64, f64)> {
    let mut d = PoseDetector::new(PoseConfig::default());
    let mut cb = CycleBuilder::new(5.0);
    let mut out = Vec::new();
    let mut t = 0.0;
    for h in 0..holds {
        let acc = [0.1 * h as f64, 0.0, 9.8];
        let end = t + hold;
        while t < end {
            for k in 0..6 {
                if let Some(c) = cb.push(sample(t, k, acc, [0.2, -0.1, 0.0])) {
                    out.extend(d.push(&c));
                }
            }
            t += 10.0;
        }
        let end = t + mv;
        while t < end {
            for k in 0..6 {
                if let Some(c) = cb.push(sample(t, k, [3.0, 1.0, 9.0], [30.0, 0.0, 0.0])) {
                    out.extend(d.push(&c));
                }
            }
            t += 10.0;
        }
    }
    if let Some(c) = cb.flush() {
        out.extend(d.push(&c));
    }
    out.extend(d.end_run());
    out
}

#[test]
fn a_pose_holds_its_sensors_in_a_list_of_their_number() {
    // The poses are kept all session: six sensors take six places, not
    // the eight a collected filter grows to.
    let poses = run(3, 1500.0, 500.0);
    assert_eq!(poses.len(), 3);
    for (sensors, _, _) in &poses {
        assert_eq!(sensors.len(), 6);
        assert_eq!(sensors.capacity(), 6);
    }
    let mut d = PoseDetector::new(PoseConfig::default());
    let mut cb = CycleBuilder::new(5.0);
    for i in 0..200 {
        for k in 0..6 {
            if let Some(c) = cb.push(sample(i as f64 * 10.0, k, [0.0, 0.0, 9.8], [0.2, -0.1, 0.0])) {
                d.push(&c);
            }
        }
    }
    let (held, _, _) = d.provisional().expect("a still run long enough to show");
    let (captured, _, _) = d.capture().expect("recent data to capture");
    assert_eq!((held.len(), held.capacity()), (6, 6));
    assert_eq!((captured.len(), captured.capacity()), (6, 6));
}

/// Holds of 3 s, a move, `turn` for 2 s at a steady rate (deg/s) with
/// the accelerometer and magnetometer as in the hold, another move; all
/// with gyroscope bias `bias`: the poses found.
fn biased(bias: [f64; 3], holds: usize, turn: [f64; 3]) -> usize {
    let mut d = PoseDetector::new(PoseConfig::default());
    let mut cb = CycleBuilder::new(5.0);
    let mut n = 0;
    let mut t = 0.0;
    let add = |g: [f64; 3]| [g[0] + bias[0], g[1] + bias[1], g[2] + bias[2]];
    let feed = |t: f64, acc: [f64; 3], g: [f64; 3], n: &mut usize, d: &mut PoseDetector, cb: &mut CycleBuilder| {
        for k in 0..6 {
            if let Some(c) = cb.push(sample(t, k, acc, g)) {
                *n += d.push(&c).is_some() as usize;
            }
        }
    };
    for h in 0..holds {
        let acc = [0.1 * h as f64, 0.0, 9.8];
        for _ in 0..300 {
            feed(t, acc, add([0.0; 3]), &mut n, &mut d, &mut cb);
            t += 10.0;
        }
        for _ in 0..100 {
            feed(t, [3.0, 1.0, 9.0], add([40.0, 0.0, 0.0]), &mut n, &mut d, &mut cb);
            t += 10.0;
        }
        for _ in 0..200 {
            feed(t, acc, add(turn), &mut n, &mut d, &mut cb);
            t += 10.0;
        }
        for _ in 0..100 {
            feed(t, [3.0, 1.0, 9.0], add([0.0, 40.0, 0.0]), &mut n, &mut d, &mut cb);
            t += 10.0;
        }
    }
    n + d.end_run().is_some() as usize
}

#[test]
fn a_gyroscope_biased_within_its_datasheet_still_finds_poses() {
    // An MPU-9250's zero-rate offset may be 5 °/s: absolute rates would
    // never be still. Each hold is a pose; the steady turns are not
    // (the accelerometer and magnetometer do not show them here: only
    // the rate away from the rest rate does, once a pose has told it).
    let bias = [4.0, -2.5, 1.5];
    assert_eq!(biased(bias, 5, [0.0; 3]), 10, "the holds and the still stretches between the moves");
    assert_eq!(biased(bias, 5, [4.0, 0.0, 0.0]), 5, "a steady 4 °/s turn off the rest rate is motion");
    // Beyond any MEMS offset a rate every gyroscope shares is one turn
    // of the rod: motion, pose or not.
    assert_eq!(biased([25.0, 0.0, 0.0], 5, [0.0; 3]), 0);
}

/// Offsets far beyond any datasheet, different on every sensor (raw
/// counts, a damaged part): the gyroscopes cannot all be measuring one
/// turn, the accelerometers and magnetometers are still, so the holds
/// are poses; the moves (every gyroscope at the same rate) are not.
#[test]
fn gyroscopes_far_off_zero_that_disagree_still_find_poses() {
    let mut d = PoseDetector::new(PoseConfig::default());
    let mut cb = CycleBuilder::new(5.0);
    let mut n = 0;
    let mut t = 0.0;
    let bias = |k: u8| [25.0 + 7.0 * k as f64, -12.0 * k as f64, 40.0 - 5.0 * k as f64];
    for h in 0..4 {
        let acc = [0.1 * h as f64, 0.0, 9.8];
        for _ in 0..300 {
            for k in 0..6u8 {
                if let Some(c) = cb.push(sample(t, k, acc, bias(k))) {
                    n += d.push(&c).is_some() as usize;
                }
            }
            t += 10.0;
        }
        for _ in 0..100 {
            for k in 0..6u8 {
                let b = bias(k);
                if let Some(c) = cb.push(sample(t, k, [3.0, 1.0, 9.0], [b[0] + 300.0, b[1], b[2]])) {
                    n += d.push(&c).is_some() as usize;
                }
            }
            t += 10.0;
        }
    }
    assert_eq!(n, 4);
    let rest = d.rest_rate(3).expect("the pose told the bias");
    assert!((rest[0] - 46.0).abs() < 1e-9 && (rest[1] + 36.0).abs() < 1e-9, "{rest:?}");
}

#[test]
fn one_pose_per_hold_none_from_motion() {
    let poses = run(13, 3000.0, 1500.0);
    assert_eq!(poses.len(), 13);
    for (i, (s, t0, t1)) in poses.iter().enumerate() {
        assert_eq!(s.len(), 6);
        let acc = s[0].acc.expect("acc");
        assert!((acc[0] - 0.1 * i as f64).abs() < 1e-12, "pose {i} mixes in motion: {acc:?}");
        assert!(t1 - t0 > 2000.0 && t1 - t0 < 3000.0);
    }
}

#[test]
fn short_holds_are_not_poses() {
    assert_eq!(run(5, 800.0, 1500.0).len(), 0);
}

#[test]
fn cycles_close_on_repeat_or_time() {
    let mut cb = CycleBuilder::new(5.0);
    assert!(cb.push(sample(0.0, 0, [0.0; 3], [0.0; 3])).is_none());
    assert!(cb.push(sample(0.0, 1, [0.0; 3], [0.0; 3])).is_none());
    let c = cb.push(sample(10.0, 0, [0.0; 3], [0.0; 3])).expect("closed");
    assert!(c.samples[0].is_some() && c.samples[1].is_some() && c.samples[2].is_none());
    let c = cb.push(sample(10.0, 0, [0.0; 3], [0.0; 3])).expect("repeat closes");
    assert_eq!(c.t_ms, 10.0);
}

#[test]
fn capture_averages_recent_data() {
    let mut d = PoseDetector::new(PoseConfig::default());
    assert!(d.capture().is_none());
    let mut cb = CycleBuilder::new(5.0);
    for i in 0..300 {
        if let Some(c) = cb.push(sample(i as f64 * 10.0, 0, [1.0, 2.0, 9.0], [0.0; 3])) {
            d.push(&c);
        }
    }
    let (s, t0, t1) = d.capture().expect("data");
    assert_eq!(s[0].acc, Some([1.0, 2.0, 9.0]));
    assert!(t1 - t0 <= 1000.0);
}

#[test]
fn slow_turning_without_gyroscope_is_not_a_pose() {
    // 5 deg/s about gravity: the accelerometer does not change, the
    // magnetometer turns; the gyroscope sends nothing.
    let mut d = PoseDetector::new(PoseConfig::default());
    let mut cb = CycleBuilder::new(5.0);
    let mut poses = Vec::new();
    for i in 0..2000 {
        let t = i as f64 * 10.0;
        let a = (5.0f64 * t / 1000.0).to_radians();
        let s = Sample { t_ms: t, sensor: 0, acc: Some([0.0, 0.0, 9.8]), gyro: None, mag: Some([20.0 * a.cos(), 20.0 * a.sin(), -44.0]) };
        if let Some(c) = cb.push(s) {
            poses.extend(d.push(&c));
        }
    }
    poses.extend(d.end_run());
    assert!(poses.is_empty(), "{} poses from turning", poses.len());
}

/// Gaussian noise for the tests, from the crate's seeded generator.
struct Gauss(crate::map::building::Rng);

impl Gauss {
    fn vec(&mut self, v: [f64; 3], sd: f64) -> [f64; 3] {
        [v[0] + sd * self.0.normal(), v[1] + sd * self.0.normal(), v[2] + sd * self.0.normal()]
    }
}

/// Six sensors of MEMS noise (accelerometer `acc_sd` m/s², magnetometer
/// 0.5 µT, gyroscope 0.2 °/s per axis) at `rate_hz`: `holds` holds of 3 s,
/// each tilted 30° from the one before, with 2 s of turning at 15 °/s
/// between them. The poses found.
fn noisy_holds(rate_hz: f64, acc_sd: f64, holds: usize) -> usize {
    let mut d = PoseDetector::new(PoseConfig::default());
    let mut cb = CycleBuilder::new(0.5 * 1000.0 / rate_hz);
    let mut g = Gauss(crate::map::building::Rng::new(7));
    let dt = 1000.0 / rate_hz;
    let mut n = 0;
    let mut i = 0u64;
    for h in 0..holds {
        let tilt = (30.0 * h as f64).to_radians();
        let acc = [9.81 * tilt.sin(), 0.0, 9.81 * tilt.cos()];
        for (span, rate) in [(3000.0, 0.0), (2000.0, 15.0)] {
            let end = i as f64 * dt + span;
            while (i as f64) * dt < end {
                let t = i as f64 * dt;
                for k in 0..6 {
                    let s = Sample { t_ms: t, sensor: k, acc: Some(g.vec(acc, acc_sd)), gyro: Some(g.vec([0.0, rate, 0.0], 0.2)), mag: Some(g.vec([20.0, 0.0, -44.0], 0.5)) };
                    if let Some(c) = cb.push(s) {
                        n += d.push(&c).into_iter().count();
                    }
                }
                i += 1;
            }
        }
    }
    if let Some(c) = cb.flush() {
        n += d.push(&c).into_iter().count();
    }
    n + d.end_run().into_iter().count()
}

#[test]
fn a_noisy_mems_accelerometer_does_not_split_a_held_pose() {
    // An MPU-9250 (300 µg/√Hz) read through its default 218 Hz filter has
    // 0.054 m/s² of noise per axis, an ICM-20948 (230 µg/√Hz) 0.04: against
    // the fixed 0.25 m/s² alone, a sample of six such sensors crossed it
    // every second or so at 200 Hz, and at 25 Hz their running mean's drift
    // crossed 0.1 m/s².
    for rate in [25.0, 50.0, 100.0, 200.0] {
        for sd in [0.01, 0.04, 0.054] {
            assert_eq!(noisy_holds(rate, sd, 12), 12, "{rate} Hz, {sd} m/s² of noise");
        }
    }
}

/// The χ(3) quantile by Newton's method is the one the 60-step bisection
/// over 0..40 it replaced found (to 10⁻¹² of itself), at every chance the
/// stillness tests ask for (10⁻⁶ over 1 to 10⁷ cycles) and beyond, and
/// χ²₃'s table values (5 %: 7.814728, 0.1 %: 16.26624).
#[test]
fn the_chi3_quantile_is_the_bisections() {
    let bisect = |p: f64| {
        let tail = |k: f64| libm::erfc(k / std::f64::consts::SQRT_2) + (2.0 / std::f64::consts::PI).sqrt() * k * libm::exp(-k * k / 2.0);
        let (mut lo, mut hi) = (0.0, 40.0);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if tail(mid) > p {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        hi
    };
    let mut p = 0.9;
    while p > 1e-300 {
        let (k, want) = (chi3_quantile(p), bisect(p));
        assert!((k / want - 1.0).abs() < 1e-12, "p {p:e}: {k} against the bisection's {want}");
        p *= 0.37;
    }
    assert!((chi3_quantile(0.05).powi(2) - 7.814728).abs() < 1e-5);
    assert!((chi3_quantile(0.001).powi(2) - 16.26624).abs() < 1e-4);
    assert_eq!(chi3_quantile(0.0), f64::INFINITY);
    assert_eq!(chi3_quantile(1.0), 0.0);
}

/// A rod turning about gravity only: three holds of 3 s, each turned 12°
/// about the vertical from the one before in 2 s (at most 9.4 °/s), six
/// gyroscopes whose offsets differ by up to 2.5 °/s (so before the first
/// pose their rates disagree and any rate is let through), a horizontal
/// field of 3 µT (the turn moves it by 0.6 µT, within what 1 µT of noise
/// allows the magnetometer's drift), the accelerometer unchanged. The
/// poses found, and the first one's span, ms.
fn yaw_holds(rate_hz: f64) -> (usize, f64) {
    let mut d = PoseDetector::new(PoseConfig::default());
    let mut cb = CycleBuilder::new(0.5 * 1000.0 / rate_hz);
    let mut g = Gauss(crate::map::building::Rng::new(11));
    let dt = 1000.0 / rate_hz;
    let mut poses = Vec::new();
    let mut yaw: f64 = 0.0;
    let mut t = 0.0;
    for _ in 0..3 {
        for (span, turn) in [(3000.0, 0.0), (2000.0, 12.0f64)] {
            let end = t + span;
            while t < end {
                let tau = (t - (end - span)) / span;
                // A smooth turn: rate ∝ sin(π τ), integrating to `turn` degrees.
                let rate = turn * std::f64::consts::PI / (2.0 * span / 1000.0) * (std::f64::consts::PI * tau).sin();
                yaw += rate * dt / 1000.0;
                let (s, c) = yaw.to_radians().sin_cos();
                for k in 0..6u8 {
                    let off = [0.5 * k as f64, -0.3 * k as f64, 0.2];
                    let sample = Sample {
                        t_ms: t,
                        sensor: k,
                        acc: Some(g.vec([0.0, 0.0, 9.81], 0.02)),
                        gyro: Some(g.vec([off[0], off[1], off[2] + rate], 0.1)),
                        mag: Some(g.vec([3.0 * c, -3.0 * s, -44.0], 1.0)),
                    };
                    if let Some(cy) = cb.push(sample) {
                        poses.extend(d.push(&cy));
                    }
                }
                t += dt;
            }
        }
    }
    if let Some(cy) = cb.flush() {
        poses.extend(d.push(&cy));
    }
    poses.extend(d.end_run());
    (poses.len(), poses.first().map_or(0.0, |p| p.2 - p.1))
}

#[test]
fn a_turn_about_gravity_before_the_first_pose_ends_it() {
    // Before, the first still run went on into the turn until the rate
    // passed 10 °/s (or never ended): its pose averaged part of the turn,
    // and gave the gyroscopes a rate at rest and a noise that hid the
    // later turns too.
    for rate in [25.0, 50.0, 100.0, 200.0] {
        let (n, first) = yaw_holds(rate);
        assert_eq!(n, 3, "{rate} Hz");
        // The drift shows once the turn has reached a few °/s: at most its
        // first 0.4 s (under 1°) in the pose.
        assert!(first < 3400.0, "{rate} Hz: the first pose spans {first} ms of a 3 s hold");
    }
}

/// A slow sweep of the rod (13 holds, the turn about its own axis at
/// 30 °/s between them), its gyroscopes sending `units_per_dps`.
fn sweep(units_per_dps: f64, sensors: usize, seed: u64) -> crate::sim::SimConfig {
    let one = sensors == 1;
    crate::sim::SimConfig {
        seed,
        sensors,
        heights_m: if one { vec![0.985] } else { crate::sim::DEFAULT_HEIGHTS_M.to_vec() },
        poses: if one { 8 } else { 13 },
        motion: crate::sim::Motion::Sweep,
        sweep_s: if one { 96.0 } else { 156.0 },
        hold_s: 2.2,
        rate_hz: 200.0,
        mag_noise_ut: 0.9,
        acc_noise: 0.04,
        gyro_noise_dps: 0.25,
        gyro_bias_dps: if one { 0.7 } else { 3.8 },
        gyro_units_per_dps: units_per_dps,
        ..crate::sim::SimConfig::default()
    }
}

#[test]
fn a_gyroscope_in_rad_s_does_not_let_a_slow_sweep_look_still() {
    // In rad/s a sweep's 32 °/s read 0.56, under the 3 °/s of a still
    // sensor: the slow ends of each move were taken for holds, and a hold
    // was split in two where the move's end drifted out of the run. The
    // turn of gravity between holds names rad/s, and the thresholds are
    // taken in it.
    for seed in [441_863, 77_790] {
        let cfg = sweep(std::f64::consts::PI / 180.0, 6, seed);
        let held = crate::sim::Simulator::new(cfg.clone()).expect("valid settings").truth().poses_held;
        let (_, e) = crate::engine::tests::simulated(cfg);
        assert_eq!(e.poses().len(), held, "seed {seed}");
    }
}

#[test]
fn a_lone_gyroscope_in_raw_counts_finds_its_first_hold() {
    // One IMU sending 16.4 counts per °/s: its noise (4 counts per axis)
    // was beyond the 3 of a still rate, and its offset about the 10 of a
    // plausible one, before the first pose told either: no pose was found.
    let cfg = sweep(16.4, 1, 679_250);
    let held = crate::sim::Simulator::new(cfg.clone()).expect("valid settings").truth().poses_held;
    let (_, e) = crate::engine::tests::simulated(cfg);
    assert_eq!(e.poses().len(), held);
}

#[test]
fn the_turn_between_holds_names_the_gyroscopes_unit() {
    // Holds at gravity 27° apart, a turn about x between them at 27 °/s
    // read in each unit; rest rates of 2 °/s. (About one axis a unit that
    // turns 4 or 8 times too far can land on gravity again: 27° steps
    // keep every other unit off it at the three checks.)
    let deg = std::f64::consts::PI / 180.0;
    for (units_per_dps, dps_per_unit) in [(1.0, 1.0), (deg, 1.0 / deg), (16.4, 1.0 / 16.4), (131.0, 1.0 / 131.0)] {
        let mut s = scale::GyroScale::new();
        let rest = [2.0 * units_per_dps, -units_per_dps, 0.5 * units_per_dps];
        let mut angle: f64 = 0.0;
        for _ in 0..4 {
            let g = [0.0, 9.8 * angle.to_radians().sin(), 9.8 * angle.to_radians().cos()];
            s.settled(&g, &rest);
            for _ in 0..100 {
                let w = [rest[0] + 27.0 * units_per_dps, rest[1], rest[2]];
                s.turn(Some(&w), 0.01);
            }
            angle += 27.0;
        }
        assert!((s.dps_per_unit() / dps_per_unit - 1.0).abs() < 1e-9, "{units_per_dps}: {}", s.dps_per_unit());
    }
}

#[test]
fn the_unit_factor_is_the_unit_nearest_in_ratio() {
    // Against the nearest in ratio, |ln(len / (u · typical))| least, at
    // lengths across every unit and the boundaries between them.
    for (typical, units) in [(crate::STANDARD_GRAVITY, &ACC_UNITS[..]), (TYPICAL_FIELD_UT, &MAG_UNITS[..])] {
        for i in 0..400 {
            let len = typical * 10f64.powf(-3.0 + 7.0 * i as f64 / 400.0);
            let want = units.iter().copied().fold(f64::NAN, |b: f64, u| {
                let off = |u: f64| (len / (u * typical)).ln().abs();
                if b.is_nan() || off(u) < off(b) { u } else { b }
            });
            let v = [len * 0.6, -len * 0.8, 0.0];
            assert_eq!(unit_factor(&v, typical, units), want, "{len}");
        }
        assert_eq!(unit_factor(&[0.0; 3], typical, units), 1.0);
        assert_eq!(unit_factor(&[f64::NAN, 0.0, 0.0], typical, units), 1.0);
    }
}

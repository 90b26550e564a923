//! The engine against the simulator's truth: the targets of the engine
//! issue, across seeds. Modules by scenario.

mod common;

use common::Chunks;
use nalgebra::Matrix3;
use rodcal::engine::Engine;
use rodcal::report::Report;
use rodcal::sim::{Motion, SimConfig, Truth};
use rodcal::solve::{angle_between_deg, from_rows};

/// The engine issue's scenario: 13 poses held 3 s at 100 Hz, misalignment
/// 2–12° with one sensor turned 90°, hard iron ±15 µT, 5 % gain and soft
/// iron, accelerometer bias 0.08 m/s² and 1 % scale, noise 0.15–0.3 µT and
/// 0.01–0.02 m/s².
fn scenario(seed: u64) -> SimConfig {
    let t = (seed % 5) as f64 / 4.0;
    SimConfig {
        seed,
        poses: 13,
        hold_s: 3.0,
        move_s: 2.0,
        rate_hz: 100.0,
        misalignment_min_deg: 2.0,
        misalignment_deg: 12.0,
        turned_sensor: Some(1 + (seed as usize % 5)),
        hard_iron_ut: 15.0,
        gain_error: 0.05,
        acc_bias: 0.08,
        acc_scale_error: 0.01,
        mag_noise_ut: 0.15 + 0.15 * t,
        acc_noise: 0.01 + 0.01 * t,
        ..SimConfig::default()
    }
}

/// The scenario streamed into a fresh engine (tests/common).
fn run(cfg: SimConfig) -> (Engine, Truth) {
    common::simulate(cfg, Chunks::WebSerial)
}

fn err_deg(r: &Report, truth: &Truth, k: usize) -> f64 {
    let s = r.sensors.iter().find(|s| s.sensor == k).expect("sensor in report");
    let rot = s.rotation.as_ref().expect("a recommended rotation");
    angle_between_deg(&from_rows(&rot.matrix), &truth.rotation(r.reference, k))
}

fn codes(r: &Report) -> Vec<&str> {
    r.warnings.iter().map(|w| w.code.as_str()).collect()
}

mod default_scenario {
    use super::*;

    #[test]
    fn rotations_within_a_tenth_of_a_degree_and_the_papers_effect_explained() {
        for seed in 1..=6 {
            let (e, truth) = run(scenario(seed));
            assert_eq!(e.poses().len(), 13, "seed {seed}: poses found = poses held");
            let r = e.report(0).expect("report");
            let mut worst_det = 0.0f64;
            for s in &r.sensors {
                let err = err_deg(&r, &truth, s.sensor);
                assert!(err < 0.1, "seed {seed} sensor {}: {err:.4}° off", s.sensor);
                let rot = s.rotation.as_ref().expect("rotation");
                assert!((rot.det - 1.0).abs() < 1e-12, "det {}", rot.det);
                let m = from_rows(&rot.matrix);
                assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
                assert!(rot.uncertainty_deg > 0.0 && rot.uncertainty_deg < 0.1);
                let d = s.least_squares.magnetometer.as_ref().and_then(|c| c.det).expect("eq. 7 det");
                worst_det = worst_det.max((d - 1.0).abs());
                // After the intrinsic calibration eq. 7 itself comes out a rotation.
                let cal = s.least_squares.magnetometer.as_ref().and_then(|c| c.calibrated.as_ref()).expect("calibrated eq. 7");
                assert!((cal.det - 1.0).abs() < 0.02, "seed {seed} sensor {}: calibrated det {}", s.sensor, cal.det);
            }
            assert!(worst_det > 0.05, "seed {seed}: eq. 7 on raw magnetometers should be visibly off (worst |det-1| {worst_det})");
            assert_eq!(r.homogeneity.verdict, "sensor_error", "seed {seed}");
            let c = codes(&r);
            assert!(!c.contains(&"field_inhomogeneous"), "seed {seed}: false alarm: {c:?}");
            assert!(c.contains(&"not_orthogonal"));
            let why = r
                .warnings
                .iter()
                .find(|w| w.code == "not_orthogonal" && w.quantity.as_deref() == Some("magnetometer"))
                .expect("a magnetometer not_orthogonal warning");
            assert!(why.message.contains("hard-iron offset") && why.message.contains("sensor error"), "{}", why.message);
        }
    }

    #[test]
    fn another_reference_gives_consistent_rotations() {
        let (e, truth) = run(scenario(11));
        let r = e.report(2).expect("report");
        assert_eq!(r.reference, 2);
        assert!(r.sensors.iter().all(|s| s.sensor != 2));
        for s in &r.sensors {
            assert!(err_deg(&r, &truth, s.sensor) < 0.1);
        }
    }

    #[test]
    fn intrinsic_calibration_recovers_the_offsets() {
        let (e, truth) = run(scenario(7));
        let r = e.report(0).expect("report");
        assert_eq!(r.intrinsic.len(), 6);
        for i in &r.intrinsic {
            let m = i.magnetometer.as_ref().expect("magnetometer calibrated");
            let o = truth.mag_offset_ut[i.sensor];
            for a in 0..3 {
                assert!((m.offset[a] - o[a]).abs() < 0.2, "sensor {} offset {:?} vs {:?}", i.sensor, m.offset, o);
            }
            let a = i.accelerometer.as_ref().expect("accelerometer calibrated");
            for ax in 0..3 {
                assert!((a.bias[ax] - truth.acc_bias[i.sensor][ax]).abs() < 0.02, "acc bias {:?} vs {:?}", a.bias, truth.acc_bias[i.sensor]);
            }
            let g = i.gyroscope.as_ref().expect("gyro bias");
            for ax in 0..3 {
                assert!((g.bias[ax] - truth.gyro_bias_dps[i.sensor][ax]).abs() < 0.05);
            }
        }
    }
}

mod iron_near_the_rod {
    use super::*;

    #[test]
    fn flags_the_field_and_solves_from_the_accelerometer() {
        for seed in 1..=4 {
            let cfg = SimConfig { iron: Some(Default::default()), ..scenario(seed) };
            let (e, truth) = run(cfg);
            let r = e.report(0).expect("report");
            let c = codes(&r);
            assert!(c.contains(&"field_inhomogeneous"), "seed {seed}: {c:?}");
            assert_eq!(r.homogeneity.verdict, "field_inhomogeneous");
            let flagged: Vec<usize> = r.warnings.iter().filter(|w| w.code == "field_inhomogeneous").filter_map(|w| w.sensor).collect();
            for s in &r.sensors {
                let err = err_deg(&r, &truth, s.sensor);
                assert!(err < 0.3, "seed {seed} sensor {}: {err:.4}° (flagged {flagged:?})", s.sensor);
                let q = &s.rotation.as_ref().expect("rotation").quantities;
                if flagged.contains(&0) || flagged.contains(&s.sensor) {
                    assert!(!q.iter().any(|q| q == "magnetometer"), "the disturbed magnetometer must be left out: {q:?}");
                }
            }
            // The bottom sensor sits next to the iron in the upright poses.
            assert!(flagged.contains(&0), "seed {seed}: inhomogeneous at {flagged:?}");
        }
    }
}

mod turned_only_about_the_vertical {
    use super::*;

    #[test]
    fn poor_excitation_for_the_accelerometer_and_the_magnetometer_decides() {
        for seed in 1..=4 {
            // Offsets are removed exactly by centring; gains cannot be
            // calibrated from one axis of turning (see docs/report.md), so
            // this scenario carries offsets and noise but no gain error.
            let cfg = SimConfig { motion: Motion::YawOnly, gain_error: 0.0, ..scenario(seed) };
            let (e, truth) = run(cfg);
            assert_eq!(e.poses().len(), 13);
            let r = e.report(0).expect("report");
            assert!(
                r.warnings.iter().any(|w| w.code == "poor_excitation" && w.quantity.as_deref() == Some("accelerometer")),
                "seed {seed}: {:?}",
                codes(&r)
            );
            for s in &r.sensors {
                let err = err_deg(&r, &truth, s.sensor);
                assert!(err < 0.1, "seed {seed} sensor {}: {err:.4}°", s.sensor);
                assert_eq!(s.rotation.as_ref().expect("rotation").quantities, vec!["magnetometer".to_string()]);
            }
        }
    }

    #[test]
    fn with_gain_errors_the_uncertainty_says_so() {
        let cfg = SimConfig { motion: Motion::YawOnly, ..scenario(2) };
        let (e, truth) = run(cfg);
        let r = e.report(0).expect("report");
        assert!(codes(&r).contains(&"uncalibrated_rotation"));
        assert!(codes(&r).contains(&"intrinsic_unidentified"));
        for s in &r.sensors {
            let err = err_deg(&r, &truth, s.sensor);
            let unc = s.rotation.as_ref().expect("rotation").uncertainty_deg;
            // Honest: the error is within a few reported sigmas, and the sigma is not tiny.
            assert!(unc > 0.2, "sensor {}: ±{unc}° is overconfident", s.sensor);
            assert!(err < 4.0 * unc, "sensor {}: {err:.3}° vs ±{unc:.3}°", s.sensor);
        }
    }
}

mod the_paper {
    #[test]
    fn published_matrices_are_checked_and_their_disagreement_reported() {
        let ex = rodcal::analysis::paper_example(&rodcal::analysis::SolveConfig::default());
        assert!((ex.magnetometer.det.expect("det") - 0.793).abs() < 5e-4);
        assert!((ex.accelerometer.det.expect("det") - 1.037).abs() < 5e-4);
        let pm = ex.magnetometer.polar.as_ref().expect("polar");
        let pa = ex.accelerometer.polar.as_ref().expect("polar");
        assert!((pm.angle_deg - 31.8).abs() < 0.05 && (pa.angle_deg - 8.8).abs() < 0.05);
        assert!(ex.warnings.iter().any(|w| w.code == "sensor_disagreement" && w.message.contains("cannot both be right")));
    }
}

//! What the motion contributes: intrinsic fits from continuous rotation,
//! gyroscope alignment, and the one-IMU (MotionCal) calibration.

mod common;

use common::Chunks;
use nalgebra::Matrix3;
use rodcal::engine::Engine;
use rodcal::analysis::SolveConfig;
use rodcal::report::Report;
use rodcal::sim::{Motion, SimConfig, SimFormat, Simulator, Truth};
use rodcal::solve::{angle_between_deg, from_rows, polar::polar};

/// The scenario streamed into a fresh engine (tests/common).
fn run(cfg: SimConfig) -> (Engine, Truth) {
    common::simulate(cfg, Chunks::SimMs(137.0))
}

/// One IMU turned slowly through all directions, at the centre of the turn.
fn one_imu(seed: u64) -> SimConfig {
    SimConfig {
        seed,
        sensors: 1,
        heights_m: vec![0.985],
        motion: Motion::Sweep,
        sweep_s: 400.0,
        poses: 8,
        hold_s: 2.0,
        hard_iron_ut: 30.0,
        gain_error: 0.10,
        mag_noise_ut: 0.3,
        acc_bias: 0.15,
        acc_scale_error: 0.01,
        ..SimConfig::default()
    }
}

/// `W` up to scale: the shape of a soft-iron matrix (scale and the rotation
/// are not observable; a symmetric `W` fixes the rotation).
fn shape(m: &Matrix3<f64>) -> Matrix3<f64> {
    m / m.determinant().cbrt()
}

mod continuous_rotation {
    use super::*;

    #[test]
    fn offset_and_soft_iron_recovered_from_motion() {
        for seed in 1..=3 {
            let (e, truth) = run(one_imu(seed));
            let r = e.report(0).expect("report");
            let m = r.intrinsic[0].magnetometer.as_ref().expect("magnetometer calibrated");
            assert_eq!(m.source, "motion");
            let o = truth.mag_offset_ut[0];
            for a in 0..3 {
                assert!((m.offset[a] - o[a]).abs() < 0.2, "seed {seed}: offset {:?} vs {o:?}", m.offset);
            }
            let w = from_rows(&m.soft_iron);
            let g_inv = from_rows(&truth.mag_gain[0]).try_inverse().expect("invertible");
            let rel = (shape(&w) - shape(&g_inv)).norm() / shape(&g_inv).norm();
            assert!(rel < 0.005, "seed {seed}: soft iron off by {:.3} %", rel * 100.0);
            // Symmetric, so no rotation hides in it.
            assert!((w - w.transpose()).norm() < 1e-9);
            assert_eq!(m.gaps, 0, "seed {seed}: all directions were covered");
            assert!(m.pass.gaps && m.pass.field_spread && m.pass.wobble && m.pass.fit_error);
            assert!(m.raw_field_spread_pct > 5.0 && m.field_spread_pct < 1.0, "{} → {}", m.raw_field_spread_pct, m.field_spread_pct);
        }
    }

    #[test]
    fn gaps_stay_open_when_directions_are_missing() {
        // A sweep cut short has not been everywhere yet.
        let (e, _) = run(SimConfig { sweep_s: 100.0, ..one_imu(6) });
        let r = e.report(0).expect("report");
        let m = r.intrinsic[0].magnetometer.as_ref().expect("magnetometer");
        assert!(m.gaps > 5, "gaps {} after a partial sweep", m.gaps);
        assert!(!m.pass.gaps);
        // Turning only about the vertical covers a cone, not the sphere.
        let cfg = SimConfig { motion: Motion::YawOnly, poses: 20, ..one_imu(4) };
        let (e, _) = run(cfg);
        let r = e.report(0).expect("report");
        match &r.intrinsic[0].magnetometer {
            Some(m) => assert!(m.gaps > 50, "gaps {}", m.gaps),
            None => assert!(r.warnings.iter().any(|w| w.code == "intrinsic_unidentified")),
        }
    }

    #[test]
    fn a_magnet_waved_past_is_rejected_not_fitted() {
        // A magnet passing the sensor for three seconds while it turns: +40 µT
        // on top of the field in that stretch of the stream.
        let mut sim = Simulator::new(one_imu(5)).expect("valid config");
        let truth = sim.truth().clone();
        let text = String::from_utf8(sim.generate_all()).expect("text");
        let mut out = String::new();
        for line in text.lines() {
            let f: Vec<&str> = line.split(',').collect();
            match f.first().and_then(|t| t.parse::<f64>().ok()) {
                Some(t) if (100_000.0..103_000.0).contains(&t) && f.len() == 11 => {
                    let push = 40.0 * (std::f64::consts::PI * (t - 100_000.0) / 3000.0).sin();
                    let mx: f64 = f[8].parse().expect("mx");
                    out += &format!("{},{:.3},{}\n", f[..8].join(","), mx + push, f[9..].join(","));
                }
                _ => {
                    out += line;
                    out.push('\n');
                }
            }
        }
        let r = common::feed_all(&[out.as_bytes()]).report(0).expect("report");
        let m = r.intrinsic[0].magnetometer.as_ref().expect("still calibrated");
        assert!(m.outliers >= SolveConfig::default().outliers.min_count, "only {} outliers counted", m.outliers);
        assert!(r.warnings.iter().any(|w| w.code == "outliers"));
        // The fit is not dragged by them.
        let o = truth.mag_offset_ut[0];
        for a in 0..3 {
            assert!((m.offset[a] - o[a]).abs() < 0.3, "offset {:?} vs {o:?}", m.offset);
        }
    }
}

mod gyroscope_alignment {
    use super::*;

    fn rod(seed: u64) -> SimConfig {
        SimConfig {
            seed,
            poses: 13,
            hold_s: 3.0,
            move_s: 2.0,
            misalignment_min_deg: 2.0,
            misalignment_deg: 12.0,
            turned_sensor: Some(2),
            iron: Some(Default::default()),
            acc_bias: 0.3,
            acc_scale_error: 0.02,
            gyro_scale_error: 0.01,
            ..SimConfig::default()
        }
    }

    fn err(r: &Report, truth: &Truth, k: usize, which: &str) -> f64 {
        let s = r.sensors.iter().find(|s| s.sensor == k).expect("sensor");
        let m = match which {
            "gyroscope" => s.by_quantity.gyroscope.as_ref().expect("gyro rotation").matrix,
            _ => s.rotation.as_ref().expect("rotation").matrix,
        };
        angle_between_deg(&from_rows(&m), &truth.rotation(0, k))
    }

    #[test]
    fn gyro_alone_within_0_2_and_recommended_within_0_05_degrees() {
        for seed in 1..=3 {
            let (e, truth) = run(rod(seed));
            let r = e.report(0).expect("report");
            for s in &r.sensors {
                let g = err(&r, &truth, s.sensor, "gyroscope");
                assert!(g < 0.2, "seed {seed} sensor {}: gyroscope alone {g:.3}°", s.sensor);
                let rec = err(&r, &truth, s.sensor, "recommended");
                assert!(rec < 0.05, "seed {seed} sensor {}: recommended {rec:.4}°", s.sensor);
                let q = &s.rotation.as_ref().expect("rotation").quantities;
                assert!(q.iter().any(|q| q == "gyroscope"), "{q:?}");
            }
        }
    }

    #[test]
    fn the_polar_factor_ignores_gyro_scale_errors() {
        // Rates related by rotation and per-axis scale: w_ref = S_r R S_k⁻¹ w_k.
        let r = rodcal::solve::axis_angle(&nalgebra::Vector3::new(0.3, -1.0, 0.2), 0.2);
        let sr = Matrix3::from_diagonal(&nalgebra::Vector3::new(1.01, 0.99, 1.0));
        let sk = Matrix3::from_diagonal(&nalgebra::Vector3::new(0.99, 1.0, 1.01));
        let a = sr * r * sk.try_inverse().expect("inv");
        let p = polar(&a).expect("polar");
        assert!(angle_between_deg(&p.rotation, &r) < 0.01);
    }
}

mod one_imu_motioncal {
    use super::*;

    /// A hobby sensor pair printing MotionCal `Raw:` lines, no timestamps and
    /// no gyroscope, with about 32 % raw field spread and 1.6 % |g| spread.
    fn hobby(seed: u64) -> SimConfig {
        SimConfig {
            format: SimFormat::MotioncalRaw,
            no_gyro: true,
            hard_iron_ut: 30.0,
            gain_error: 0.08,
            acc_bias: 0.2,
            acc_scale_error: 0.015,
            poses: 16,
            hold_s: 2.5,
            ..one_imu(seed)
        }
    }

    #[test]
    fn raw_lines_get_a_full_intrinsic_calibration() {
        for seed in 1..=3 {
            let (e, truth) = run(hobby(seed));
            assert!(e.stats().timestamps_synthesized);
            let r = e.report(0).expect("report");
            let i = &r.intrinsic[0];
            let m = i.magnetometer.as_ref().expect("magnetometer");
            assert!(m.raw_field_spread_pct > 10.0, "seed {seed}: raw spread {}", m.raw_field_spread_pct);
            assert!(m.field_spread_pct < 1.5, "seed {seed}: calibrated spread {}", m.field_spread_pct);
            let a = i.accelerometer.as_ref().expect("accelerometer");
            assert!(a.raw_magnitude_spread_pct > 0.5, "seed {seed}: raw |g| spread {}", a.raw_magnitude_spread_pct);
            assert!(a.magnitude_spread_pct < 0.5, "seed {seed}: calibrated |g| spread {}", a.magnitude_spread_pct);
            for ax in 0..3 {
                assert!((a.bias[ax] - truth.acc_bias[0][ax]).abs() < 0.05, "acc bias {:?} vs {:?}", a.bias, truth.acc_bias[0]);
            }
            assert!(i.gyroscope.is_none(), "a gyroscope that sends zeros has no bias to report");
            // No false alarms on clean data from a board without gyroscope.
            for code in ["sensor_dead", "outliers", "field_inhomogeneous"] {
                assert!(!r.warnings.iter().any(|w| w.code == code), "seed {seed}: {code}: {:?}", r.warnings);
            }
            // MotionCal-style numbers and a C header for the firmware.
            let txt = r.to_motioncal_text(0);
            assert!(txt.contains("Magnetic offset (uT)") && txt.contains("Magnetic mapping"));
            let h = r.to_c_header();
            assert!(h.contains("rodcal_mag_soft_iron") && h.contains("rodcal_mag_offset_valid[RODCAL_SENSORS] = {1, 0, 0, 0, 0, 0}"));
        }
    }
}

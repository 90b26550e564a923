//! Tests of the simulator as a whole: truth, measurement model, formats,
//! streams in chunks, config validation.

use super::*;
use nalgebra::{Matrix3, Vector3};

fn m3(m: [[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| m[i][j])
}

fn v3(v: [f64; 3]) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2])
}

fn angle_deg(r: &Matrix3<f64>) -> f64 {
    ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// No noise, no intrinsic errors (the survey walk's tests use it too).
pub(super) fn ideal_cfg() -> SimConfig {
    SimConfig {
        hard_iron_ut: 0.0,
        gain_error: 0.0,
        mag_noise_ut: 0.0,
        acc_bias: 0.0,
        acc_scale_error: 0.0,
        acc_noise: 0.0,
        gyro_bias_dps: 0.0,
        gyro_scale_error: 0.0,
        gyro_noise_dps: 0.0,
        ..SimConfig::default()
    }
}

/// A short stream for the stream tests.
fn short(cfg: SimConfig) -> SimConfig {
    SimConfig { poses: 5, hold_s: 0.5, move_s: 0.5, sweep_s: 6.0, rate_hz: 50.0, ..cfg }
}

fn text(b: &[u8]) -> &str {
    std::str::from_utf8(b).unwrap()
}

#[test]
fn fault_options_change_only_what_they_model() {
    let base = short(SimConfig::default());
    let sim0 = Simulator::new(base.clone()).unwrap();
    let at = |sim: &Simulator, c: u64| sim.samples_at(c);
    let cycles = sim0.cycles();
    // MPU-9250 axes: every magnetometer reading is Cᵀ of the same
    // reading with the same axes, once hard iron, gain and noise are off.
    let clean = SimConfig { hard_iron_ut: 0.0, gain_error: 0.0, mag_noise_ut: 0.0, ..base.clone() };
    let same = Simulator::new(clean.clone()).unwrap();
    let mpu = Simulator::new(SimConfig { mag_axes: MagAxes::Mpu9250, ..clean }).unwrap();
    let c = m3(MagAxes::Mpu9250.to_acc());
    assert!((c.determinant() - 1.0).abs() < 1e-12);
    assert!((m3(MagAxes::MirroredX.to_acc()).determinant() + 1.0).abs() < 1e-12);
    for cyc in [0, cycles / 2, cycles - 1] {
        for (a, b) in at(&same, cyc).iter().zip(at(&mpu, cyc)) {
            let want = c.transpose() * v3(a.mag.unwrap());
            assert!((v3(b.mag.unwrap()) - want).norm() < 1e-9);
            assert_eq!(a.acc, b.acc);
        }
    }
    assert_eq!(mpu.truth().mag_alignment.as_ref().unwrap()[2], MagAxes::Mpu9250.to_acc());
    assert!(sim0.truth().mag_alignment.is_none());
    // Units scale the written values and nothing else.
    let mg = Simulator::new(SimConfig { mag_units: MagUnits::MilliGauss, acc_units: AccUnits::G, ..base.clone() }).unwrap();
    for (a, b) in at(&sim0, cycles / 3).iter().zip(at(&mg, cycles / 3)) {
        assert!((v3(b.mag.unwrap()) - v3(a.mag.unwrap()) * 10.0).norm() < 1e-9);
        assert!((v3(b.acc.unwrap()) - v3(a.acc.unwrap()) / STANDARD_GRAVITY).norm() < 1e-12);
    }
    // Alignment: each sensor's own rotation, of the angle asked for.
    let al = Simulator::new(SimConfig { mag_alignment_deg: 2.0, ..base.clone() }).unwrap();
    for a in al.truth().mag_alignment.as_ref().unwrap() {
        let ang = crate::solve::rotation_angle_deg(&m3(*a));
        assert!((1.0 - 1e-9..=2.0 + 1e-9).contains(&ang), "{ang}");
    }
    // A slip turns sensor 2 by 1.5° after hold 1 and leaves hold 0 alone.
    let sl = Simulator::new(SimConfig { slip: Some(SlipConfig { sensor: 2, after_pose: 1, angle_deg: 1.5 }), ..base.clone() }).unwrap();
    let t = sl.truth();
    let before = t.rotations_before_slip.as_ref().unwrap();
    assert_eq!(before[2], sim0.truth().rotations[2]);
    let ang = crate::solve::angle_between_deg(&m3(before[2]), &m3(t.rotations[2]));
    assert!((ang - 1.5).abs() < 1e-9, "{ang}");
    assert_eq!(t.rotations[1], sim0.truth().rotations[1]);
    assert_eq!(at(&sl, 0), at(&sim0, 0));
    assert_ne!(at(&sl, cycles - 1)[2], at(&sim0, cycles - 1)[2]);
    assert_eq!(at(&sl, cycles - 1)[1], at(&sim0, cycles - 1)[1]);
    // Dead and saturated.
    let bad = Simulator::new(SimConfig {
        dead: Some(FaultAt { sensor: 1, quantity: SimQuantity::Gyroscope }),
        saturated: Some(FaultAt { sensor: 3, quantity: SimQuantity::Magnetometer }),
        ..base.clone()
    })
    .unwrap();
    let s = at(&bad, 7);
    assert_eq!(s[1].gyro, Some([0.0; 3]));
    assert_eq!(s[3].mag, Some([SATURATION[0], -SATURATION[0], SATURATION[0]]));
    assert_eq!(s[2], at(&sim0, 7)[2]);
    // Out of range.
    for c in [
        SimConfig { slip: Some(SlipConfig { sensor: 9, after_pose: 1, angle_deg: 1.0 }), ..base.clone() },
        SimConfig { slip: Some(SlipConfig { sensor: 1, after_pose: 4, angle_deg: 1.0 }), ..base.clone() },
        SimConfig { dead: Some(FaultAt { sensor: 6, quantity: SimQuantity::Gyroscope }), ..base.clone() },
        SimConfig { mag_units: MagUnits::NanoTesla, format: SimFormat::MotioncalRaw, ..base.clone() },
        SimConfig { mag_alignment_deg: -1.0, ..base.clone() },
    ] {
        assert_eq!(c.validate().unwrap_err().kind, ErrorKind::BadConfig);
    }
}

#[test]
fn truth_rotations_are_proper() {
    for seed in 1..6 {
        let cfg = SimConfig { seed, misalignment_deg: 30.0, ..SimConfig::default() };
        let sim = Simulator::new(cfg).unwrap();
        let t = sim.truth();
        assert_eq!(t.rotations.len(), 6);
        for k in 0..6 {
            for m in [m3(t.rotations[k]), m3(t.mounting[k])] {
                assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
                assert!((m.determinant() - 1.0).abs() < 1e-12);
            }
            assert!((t.rotation(0, k) - m3(t.rotations[k])).norm() < 1e-15);
            let r2k = t.rotation(2, k);
            assert!((r2k - m3(t.mounting[2]).transpose() * m3(t.mounting[k])).norm() < 1e-14);
            // Symmetric intrinsic matrices.
            assert!((m3(t.mag_gain[k]) - m3(t.mag_gain[k]).transpose()).norm() == 0.0);
            assert!((m3(t.acc_scale[k]) - m3(t.acc_scale[k]).transpose()).norm() == 0.0);
        }
        assert!((m3(t.rotations[0]) - Matrix3::identity()).norm() < 1e-12);
    }
}

#[test]
fn misalignment_within_range_and_turned_sensor_is_90_deg_away() {
    for seed in 1..20 {
        let cfg = SimConfig { seed, misalignment_min_deg: 2.0, misalignment_deg: 6.0, ..SimConfig::default() };
        let t = Simulator::new(cfg).unwrap().truth().clone();
        for k in 0..6 {
            let a = angle_deg(&m3(t.mounting[k]));
            assert!((2.0 - 1e-6..=6.0 + 1e-6).contains(&a), "seed {seed} sensor {k}: {a}");
        }
        let cfg = SimConfig { seed, misalignment_deg: 3.0, turned_sensor: Some(3), ..SimConfig::default() };
        let t = Simulator::new(cfg).unwrap().truth().clone();
        for k in 0..6 {
            let a = angle_deg(&m3(t.rotations[k]));
            if k == 3 {
                assert!((a - 90.0).abs() <= 6.0 + 1e-6, "turned: {a}");
                // The turn is about the rod axis: the sensor's z stays near the rod's z.
                let z = m3(t.mounting[k]) * Vector3::z();
                assert!(z.z > 6f64.to_radians().cos() - 1e-9);
            } else {
                assert!(a <= 6.0 + 1e-6, "{k}: {a}");
            }
        }
    }
}

#[test]
fn zero_error_still_samples_satisfy_x_ref_equals_r_x_k() {
    for motion in [Motion::Random, Motion::YawOnly, Motion::Sweep] {
        let cfg = short(SimConfig { motion, misalignment_deg: 20.0, seed: 3, ..ideal_cfg() });
        let sim = Simulator::new(cfg).unwrap();
        let t = sim.truth().clone();
        let mut checked = 0;
        for c in (0..sim.cycles()).step_by(3) {
            let s = sim.samples_at(c);
            if sim.rod_state(c).hold.is_none() {
                continue;
            }
            checked += 1;
            for k in 0..6 {
                let r = m3(t.rotations[k]);
                let dm = v3(s[0].mag.unwrap()) - r * v3(s[k].mag.unwrap());
                let da = v3(s[0].acc.unwrap()) - r * v3(s[k].acc.unwrap());
                assert!(dm.norm() < 1e-9 && da.norm() < 1e-9, "{motion:?} c {c} k {k}: {dm} {da}");
                assert!((v3(s[k].acc.unwrap()).norm() - STANDARD_GRAVITY).abs() < 1e-9);
                assert!((v3(s[k].mag.unwrap()).norm() - norm(DEFAULT_FIELD_UT)).abs() < 1e-9);
            }
        }
        assert!(checked > 20);
    }
}

#[test]
fn gyro_reads_bias_plus_noise_during_holds() {
    let cfg = short(SimConfig { gyro_noise_dps: 0.0, ..SimConfig::default() });
    let sim = Simulator::new(cfg).unwrap();
    let t = sim.truth().clone();
    for c in 0..sim.cycles() {
        if sim.rod_state(c).hold.is_some() {
            for s in sim.samples_at(c) {
                assert_eq!(s.gyro.unwrap(), t.gyro_bias_dps[s.sensor as usize]);
            }
        }
    }
    // With noise: the mean over a hold is the bias, the spread the noise.
    let cfg = SimConfig { poses: 2, hold_s: 20.0, ..SimConfig::default() };
    let sim = Simulator::new(cfg.clone()).unwrap();
    let t = sim.truth().clone();
    let (a, b) = t.pose_times_ms[0];
    let cycles: Vec<u64> = (0..sim.cycles()).filter(|&c| (a..b).contains(&(c as f64 * 10.0))).collect();
    let n = cycles.len() as f64;
    let mut sum = [[0.0; 3]; 6];
    let mut sq = [[0.0; 3]; 6];
    for &c in &cycles {
        for s in sim.samples_at(c) {
            let g = s.gyro.unwrap();
            for i in 0..3 {
                sum[s.sensor as usize][i] += g[i];
                sq[s.sensor as usize][i] += g[i] * g[i];
            }
        }
    }
    let sd = cfg.gyro_noise_dps;
    for k in 0..6 {
        for i in 0..3 {
            let mean = sum[k][i] / n;
            let var = sq[k][i] / n - mean * mean;
            assert!((mean - t.gyro_bias_dps[k][i]).abs() < 5.0 * sd / n.sqrt());
            assert!((var.sqrt() - sd).abs() < 0.1 * sd);
        }
    }
}

#[test]
fn iron_near_the_floor_disturbs_the_bottom_sensor_only() {
    // The rod turns about its middle, so in the poses where it is upside
    // down the top sensor comes near the floor too. Over the upright poses
    // the bottom sensor sweeps past the iron while the top one stays >1 m away.
    let cfg = SimConfig { iron: Some(IronConfig::default()), poses: 24, ..ideal_cfg() };
    let (mags, _, truth) = pose_vectors(&cfg, false).unwrap();
    let (homog, _, _) = pose_vectors(&SimConfig { iron: None, ..cfg.clone() }, false).unwrap();
    let mut bottom = vec![];
    let mut top = vec![];
    for (i, q) in truth.pose_rotations.iter().enumerate() {
        if q[2][2] > 0.3 {
            bottom.push(norm(mags[i][0]));
            top.push(norm(mags[i][5]));
        }
        for m in &homog[i] {
            assert!((norm(*m) - norm(DEFAULT_FIELD_UT)).abs() < 1e-9);
        }
    }
    let spread = |v: &[f64]| {
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    assert!(bottom.len() >= 6);
    assert!(spread(&bottom) > 1.0, "bottom spread {}", spread(&bottom));
    assert!(spread(&top) < 1.0, "top spread {}", spread(&top));
    // The dipole formula: on the axis 0.2·m/r³, across it −0.1·m/r³.
    let b = dipole_field_ut([0.0, 0.0, 0.5], [0.0, 0.0, 2.0]);
    assert!((b[2] - 0.2 * 2.0 / 0.125).abs() < 1e-12 && b[0] == 0.0);
    let b = dipole_field_ut([0.5, 0.0, 0.0], [0.0, 0.0, 2.0]);
    assert!((b[2] + 0.1 * 2.0 / 0.125).abs() < 1e-12);
    // `iron: true` is the default iron.
    let c: SimConfig = serde_json::from_str(r#"{"iron": true}"#).unwrap();
    assert_eq!(c.iron, Some(IronConfig::default()));
    assert!((norm(IronConfig::default().moment_am2) - 1.5).abs() < 1e-12);
}

#[test]
fn yaw_only_keeps_gravity_constant_in_the_rod_frame() {
    let cfg = SimConfig { poses: 8, ..short(SimConfig { motion: Motion::YawOnly, ..ideal_cfg() }) };
    let sim = Simulator::new(cfg).unwrap();
    let t = sim.truth().clone();
    let mut headings = vec![];
    for c in 0..sim.cycles() {
        let st = sim.rod_state(c);
        assert!((st.rotation[2][2] - 1.0).abs() < 1e-12);
        for s in sim.samples_at(c) {
            let k = s.sensor as usize;
            let expect = m3(t.mounting[k]).transpose() * Vector3::new(0.0, 0.0, STANDARD_GRAVITY);
            assert!((v3(s.acc.unwrap()) - expect).norm() < 1e-9, "moving or not, gravity is fixed");
        }
        if st.hold.is_some() {
            headings.push(dmath::atan2(st.rotation[1][0], st.rotation[0][0]));
        }
    }
    // Headings spread over the circle: the mean unit vector is short.
    let (sx, sy) = headings.iter().fold((0.0, 0.0), |(x, y), h| (x + h.cos(), y + h.sin()));
    assert!((sx * sx + sy * sy).sqrt() / (headings.len() as f64) < 0.3);
}

#[test]
fn random_poses_span_three_dimensions() {
    for seed in 1..12 {
        for poses in [6, 12, 30] {
            let cfg = SimConfig { seed, poses, ..SimConfig::default() };
            let t = Simulator::new(cfg).unwrap().truth().clone();
            let mut d = nalgebra::DMatrix::<f64>::zeros(3, poses);
            for (i, q) in t.pose_rotations.iter().enumerate() {
                // Gravity direction (up) in the rod frame: Qᵀ ez.
                d.set_column(i, &Vector3::new(q[2][0], q[2][1], q[2][2]));
            }
            let sv = d.singular_values();
            let min = sv.iter().cloned().fold(f64::MAX, f64::min);
            assert!(min / (poses as f64).sqrt() > 0.4, "seed {seed} poses {poses}: {sv}");
            // Pose 0 is the most upright.
            assert!(t.pose_rotations.iter().all(|q| q[2][2] <= t.pose_rotations[0][2][2]));
        }
    }
}

#[test]
fn same_seed_same_bytes_and_chunks_equal_the_whole() {
    for motion in [Motion::Random, Motion::YawOnly, Motion::Sweep] {
        for format in [SimFormat::Long, SimFormat::Wide, SimFormat::MotioncalRaw] {
            let cfg = short(SimConfig { motion, format, sensors: 4, ..SimConfig::default() });
            let all = Simulator::new(cfg.clone()).unwrap().generate_all();
            assert_eq!(all, Simulator::new(cfg.clone()).unwrap().generate_all());
            let other = Simulator::new(SimConfig { seed: 2, ..cfg.clone() }).unwrap().generate_all();
            assert_ne!(all, other);
            let mut sim = Simulator::new(cfg.clone()).unwrap();
            let mut chunked = Vec::new();
            let steps = [0.0, 13.7, 1.0, 250.0, -5.0, f64::NAN, 33.3, 1000.0];
            let mut i = 0;
            while !sim.is_done() {
                sim.next_chunk(steps[i % steps.len()], &mut chunked);
                i += 1;
            }
            assert_eq!(chunked, all, "{motion:?} {format:?}");
            let mut after = Vec::new();
            sim.next_chunk(1000.0, &mut after);
            assert!(after.is_empty());
        }
    }
}

#[test]
fn long_and_wide_layout() {
    let cfg = short(SimConfig { sensors: 3, ..SimConfig::default() });
    let sim0 = Simulator::new(cfg.clone()).unwrap();
    let all = Simulator::new(cfg.clone()).unwrap().generate_all();
    let lines: Vec<&str> = text(&all).lines().collect();
    assert!(lines[0].starts_with("# rodcal simulate seed=1 "));
    assert_eq!(lines[1], V1_HEADER);
    assert_eq!(lines.len() as u64, 2 + 3 * sim0.cycles());
    assert_eq!(sim0.cycles() as f64, sim0.duration_ms() / 20.0);
    let mut last_t = -1.0;
    for (i, l) in lines[2..].iter().enumerate() {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), 11);
        let t: f64 = f[0].parse().unwrap();
        assert_eq!(f[1], (i % 3).to_string());
        if i % 3 == 0 {
            assert!(t > last_t);
            last_t = t;
        } else {
            assert_eq!(t, last_t);
        }
        assert_eq!(f[2].split('.').nth(1).unwrap().len(), 4);
        assert_eq!(f[5].split('.').nth(1).unwrap().len(), 3);
        assert_eq!(f[8].split('.').nth(1).unwrap().len(), 3);
    }
    // The written numbers are the samples, rounded.
    let s = sim0.samples_at(7);
    let f: Vec<f64> = lines[2 + 7 * 3 + 1].split(',').map(|x| x.parse().unwrap()).collect();
    assert_eq!(f[0], 140.0);
    assert!((f[2] - s[1].acc.unwrap()[0]).abs() <= 0.00005 + 1e-12);
    assert!((f[10] - s[1].mag.unwrap()[2]).abs() <= 0.0005 + 1e-12);

    let wide = Simulator::new(SimConfig { format: SimFormat::Wide, ..cfg }).unwrap().generate_all();
    let lines: Vec<&str> = text(&wide).lines().collect();
    assert!(lines[1].starts_with("t_ms,ax0,ay0,az0,gx0,gy0,gz0,mx0,my0,mz0,ax1,"));
    assert!(lines[1].ends_with(",mz2"));
    assert_eq!(lines.len() as u64, 2 + sim0.cycles());
    assert!(lines[2..].iter().all(|l| l.split(',').count() == 28));
    assert!(lines[3].starts_with("20,"));

    let mut buf = Vec::new();
    push_fixed(&mut buf, -0.00001, 3);
    buf.push(b' ');
    push_fixed(&mut buf, -12.34567, 4);
    buf.push(b' ');
    push_fixed(&mut buf, 0.5, 0);
    buf.push(b' ');
    push_fixed(&mut buf, 1e300, 3);
    assert_eq!(text(&buf), format!("0.000 -12.3457 1 {:.3}", 1e300));
}

#[test]
fn motioncal_raw_scales() {
    let cfg = short(SimConfig { format: SimFormat::MotioncalRaw, ..ideal_cfg() });
    let sim = Simulator::new(cfg.clone()).unwrap();
    let all = Simulator::new(cfg.clone()).unwrap().generate_all();
    let lines: Vec<&str> = text(&all).lines().collect();
    assert_eq!(lines.len() as u64, sim.cycles(), "sensor 0 only, no header");
    for (c, l) in lines.iter().enumerate() {
        let v: Vec<i64> = l.strip_prefix("Raw:").unwrap().split(',').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 9);
        let s = sim.samples_at(c as u64)[0];
        let (a, g, m) = (s.acc.unwrap(), s.gyro.unwrap(), s.mag.unwrap());
        for i in 0..3 {
            assert_eq!(v[i], (a[i] / STANDARD_GRAVITY * 8192.0).round() as i64);
            assert_eq!(v[3 + i], (g[i] * 16.0).round() as i64);
            assert_eq!(v[6 + i], (m[i] * 10.0).round() as i64);
        }
        if sim.rod_state(c as u64).hold.is_some() {
            let an = ((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) as f64).sqrt();
            assert!((an - 8192.0).abs() < 3.0);
            let mn = ((v[6] * v[6] + v[7] * v[7] + v[8] * v[8]) as f64).sqrt();
            assert!((mn - 10.0 * norm(DEFAULT_FIELD_UT)).abs() < 3.0);
        }
    }
    let nogyro = Simulator::new(SimConfig { no_gyro: true, ..short(SimConfig { format: SimFormat::MotioncalRaw, ..SimConfig::default() }) })
        .unwrap()
        .generate_all();
    for l in text(&nogyro).lines() {
        let v: Vec<&str> = l[4..].split(',').collect();
        assert_eq!(&v[3..6], &["0", "0", "0"]);
    }
    // The long form leaves the absent gyroscope's fields empty.
    let cfg = short(SimConfig { no_gyro: true, ..SimConfig::default() });
    let long = Simulator::new(cfg.clone()).unwrap().generate_all();
    for l in text(&long).lines().skip(2) {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), 11);
        assert_eq!(&f[5..8], &["", "", ""]);
    }
    assert!(Simulator::new(cfg).unwrap().samples_at(3).iter().all(|s| s.gyro.is_none()));
}

#[test]
fn poses_held_equals_cfg_poses() {
    for motion in [Motion::Random, Motion::YawOnly, Motion::Sweep] {
        for poses in [2, 7] {
            let cfg = SimConfig { poses, ..short(SimConfig { motion, ..ideal_cfg() }) };
            let sim = Simulator::new(cfg.clone()).unwrap();
            assert_eq!(sim.truth().poses_held, poses);
            assert_eq!(sim.truth().pose_times_ms.len(), poses);
            // Count the runs of a gyro reading exactly zero in the stream.
            let mut runs = vec![];
            let mut len = 0;
            for c in 0..sim.cycles() {
                let still = sim.samples_at(c).iter().all(|s| s.gyro.unwrap() == [0.0; 3]);
                if still {
                    len += 1;
                } else if len > 0 {
                    runs.push(len);
                    len = 0;
                }
            }
            if len > 0 {
                runs.push(len);
            }
            assert_eq!(runs.len(), poses, "{motion:?}");
            // Each run is the hold (25 cycles) plus maybe the first cycle of a move.
            assert!(runs.iter().all(|&r| (25..=26).contains(&r)), "{runs:?}");
        }
    }
}

#[test]
fn kinematics_match_finite_differences() {
    for motion in [Motion::Random, Motion::Sweep] {
        let cfg = short(SimConfig { motion, move_s: 2.0, sweep_s: 20.0, ..ideal_cfg() });
        let sim = Simulator::new(cfg).unwrap();
        let h = 1e-4;
        let mut moving = 0;
        let mut peak: f64 = 0.0;
        for c in (0..sim.cycles()).step_by(7) {
            let t = c as f64 / 50.0;
            let k0 = sim.kin_at(t);
            if k0.hold.is_some() {
                continue;
            }
            let (km, kp) = (sim.kin_at(t - h), sim.kin_at(t + h));
            if km.hold.is_some() || kp.hold.is_some() {
                continue;
            }
            moving += 1;
            // ω: Qᵀ dQ/dt = [ω]×.
            let q = m3(k0.q);
            let dq = (m3(kp.q) - m3(km.q)) / (2.0 * h);
            let wx = q.transpose() * dq;
            let w = Vector3::new(wx[(2, 1)], wx[(0, 2)], wx[(1, 0)]);
            assert!((w - v3(k0.w)).norm() < 1e-6 * (1.0 + w.norm()), "{motion:?} ω {w} vs {:?}", k0.w);
            peak = peak.max(w.norm().to_degrees());
            // Kinematic acceleration of each sensor: second difference of its position.
            for s in &sim.sensors {
                let p = |k: &Kin| v3(mv(k.q, s.r_rod));
                let acc_fd = (p(&kp) - 2.0 * p(&k0) + p(&km)) / (h * h);
                let a_kin = add(cross(k0.a, s.r_rod), cross(k0.w, cross(k0.w, s.r_rod)));
                let acc = q * v3(a_kin);
                assert!((acc_fd - acc).norm() < 1e-4 * (1.0 + acc.norm()), "{motion:?} a {acc_fd} vs {acc}");
            }
        }
        assert!(moving > 10);
        assert!(peak > 10.0);
    }
}

#[test]
fn sweep_turns_at_20_to_45_dps_through_all_directions() {
    let cfg = SimConfig { motion: Motion::Sweep, rate_hz: 20.0, ..ideal_cfg() };
    let sim = Simulator::new(cfg.clone()).unwrap();
    assert_eq!(sim.duration_ms(), (12.0 * 3.0 + 180.0) * 1000.0);
    let mut ups = vec![];
    let mut rates = vec![];
    for c in (0..sim.cycles()).step_by(10) {
        let st = sim.rod_state(c);
        if st.hold.is_some() {
            continue;
        }
        let r = norm(st.omega_rod_dps);
        let tau = (st.t_ms / 1000.0) % (cfg.hold_s + 180.0 / 11.0) - cfg.hold_s;
        if tau > SWEEP_RAMP_S && tau < 180.0 / 11.0 - SWEEP_RAMP_S {
            rates.push(r);
        }
        ups.push(Vector3::new(st.rotation[2][0], st.rotation[2][1], st.rotation[2][2]));
    }
    let (lo, hi) = rates.iter().fold((f64::MAX, f64::MIN), |(a, b), &r| (a.min(r), b.max(r)));
    assert!(lo >= 19.0 && hi <= 45.0, "{lo} {hi}");
    let ups = nalgebra::DMatrix::<f64>::from_fn(3, ups.len(), |i, j| ups[j][i]);
    let sv = ups.singular_values();
    let min = sv.iter().cloned().fold(f64::MAX, f64::min);
    assert!(min / (ups.ncols() as f64).sqrt() > 0.4, "{sv}");
}

#[test]
fn pose_vectors_match_the_stream() {
    let cfg = short(SimConfig { mag_noise_ut: 0.0, acc_noise: 0.0, iron: Some(IronConfig::default()), ..SimConfig::default() });
    let (mags, accs, truth) = pose_vectors(&cfg, false).unwrap();
    let sim = Simulator::new(cfg.clone()).unwrap();
    assert_eq!(&truth, sim.truth());
    for (i, &(a, _)) in truth.pose_times_ms.iter().enumerate() {
        let c = (a / 20.0) as u64 + 3;
        for s in sim.samples_at(c) {
            let k = s.sensor as usize;
            assert!((v3(s.mag.unwrap()) - v3(mags[i][k])).norm() < 1e-12);
            assert!((v3(s.acc.unwrap()) - v3(accs[i][k])).norm() < 1e-12);
        }
    }
    let noisy_cfg = SimConfig { mag_noise_ut: 0.3, acc_noise: 0.02, ..cfg };
    let (nm, na, _) = pose_vectors(&noisy_cfg, true).unwrap();
    let dm = v3(nm[1][2]) - v3(mags[1][2]);
    assert!(dm.norm() > 0.0 && dm.norm() < 0.3);
    assert!((v3(na[1][2]) - v3(accs[1][2])).norm() < 0.02);
}

#[test]
fn config_serde_and_validation() {
    let d: SimConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(d, SimConfig::default());
    let c: SimConfig = serde_json::from_str(
        r#"{"seed": 9, "motion": "yaw_only", "format": "motioncal_raw", "iron": {"position_m": [1, 0, 0.2]}, "turned_sensor": 2}"#,
    )
    .unwrap();
    assert_eq!(c.motion, Motion::YawOnly);
    assert_eq!(c.format, SimFormat::MotioncalRaw);
    assert_eq!(c.iron.as_ref().unwrap().position_m, [1.0, 0.0, 0.2]);
    assert_eq!(c.iron.as_ref().unwrap().moment_am2, IronConfig::default().moment_am2);
    for s in [r#"{"iron": false}"#, r#"{"iron": null}"#] {
        assert_eq!(serde_json::from_str::<SimConfig>(s).unwrap().iron, None);
    }
    let back: SimConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
    assert_eq!(back, c);
    assert!(serde_json::from_str::<SimConfig>(r#"{"sedd": 1}"#).is_err());
    assert!(serde_json::from_str::<SimConfig>(r#"{"iron": {"pos": [0,0,0]}}"#).is_err());
    assert!(serde_json::from_str::<SimConfig>(r#"{"iron": 3}"#).is_err());
    assert!(serde_json::from_str::<SimConfig>(r#"{"motion": "spin"}"#).is_err());
    let truth_json = serde_json::to_string(Simulator::new(SimConfig::default()).unwrap().truth()).unwrap();
    assert!(truth_json.contains("\"rotations\":[[[1.0,0.0,0.0]"));

    let bad = |c: SimConfig, field: &str| {
        let e = c.validate().unwrap_err();
        assert_eq!(e.kind, ErrorKind::BadConfig);
        assert!(e.context.contains(field), "{} lacks {field}", e.context);
        assert!(Simulator::new(c).is_err());
    };
    let d = SimConfig::default;
    bad(SimConfig { sensors: 0, ..d() }, "sensors");
    bad(SimConfig { sensors: 7, ..d() }, "sensors");
    bad(SimConfig { heights_m: vec![0.1, 0.2], ..d() }, "heights_m");
    bad(SimConfig { heights_m: vec![0.1, 0.2, 0.3, 0.4, 0.5, 2.5], ..d() }, "heights_m[5]");
    bad(SimConfig { rod_length_m: 2.5, ..d() }, "rod_length_m");
    bad(SimConfig { rod_length_m: 1.0, ..d() }, "heights_m[4]");
    bad(SimConfig { pivot_height_m: -0.1, ..d() }, "pivot_height_m");
    bad(SimConfig { misalignment_min_deg: 6.0, ..d() }, "misalignment_min_deg");
    bad(SimConfig { misalignment_deg: f64::NAN, ..d() }, "misalignment_deg");
    bad(SimConfig { turned_sensor: Some(6), ..d() }, "turned_sensor");
    bad(SimConfig { gain_error: 0.5, ..d() }, "gain_error");
    bad(SimConfig { mag_noise_ut: -1.0, ..d() }, "mag_noise_ut");
    bad(SimConfig { field_ut: [0.0, f64::INFINITY, 0.0], ..d() }, "field_ut[1]");
    bad(SimConfig { iron: Some(IronConfig { position_m: [0.0, 0.0, 0.065], ..IronConfig::default() }), ..d() }, "iron.position_m");
    bad(SimConfig { poses: 0, ..d() }, "poses");
    bad(SimConfig { poses: 1, motion: Motion::Sweep, ..d() }, "poses");
    bad(SimConfig { rate_hz: 0.0, ..d() }, "rate_hz");
    bad(SimConfig { rate_hz: 2000.0, ..d() }, "rate_hz");
    bad(SimConfig { hold_s: 0.001, ..d() }, "hold_s");
    bad(SimConfig { move_s: 0.0, ..d() }, "move_s");
    bad(SimConfig { poses: 100_000, hold_s: 86_400.0, ..d() }, "1e7");
    // Fewer sensors than heights is fine; one sensor alone too.
    let one = Simulator::new(SimConfig { sensors: 1, poses: 1, ..d() }).unwrap();
    assert_eq!(one.truth().rotations.len(), 1);
    assert_eq!(one.duration_ms(), 3000.0);
}

#[test]
fn eight_hours_stream_in_bounded_chunks() {
    let cfg = SimConfig { poses: 2880, hold_s: 5.0, move_s: 5.0, ..SimConfig::default() };
    let mut sim = Simulator::new(cfg).unwrap();
    assert!((sim.duration_ms() - (8.0 * 3600.0 * 1000.0 - 5000.0)).abs() < 1e-6);
    let mut out = Vec::new();
    sim.next_chunk(1000.0, &mut out);
    assert_eq!(text(&out).lines().count(), 2 + 100 * 6);
    out.clear();
    sim.next_chunk(500.0, &mut out);
    assert_eq!(text(&out).lines().count(), 50 * 6);
    assert!(!sim.is_done());
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
    #[test]
    fn any_seed_gives_proper_truth_and_finite_poses(seed in 0u64..u64::MAX, mis in 0.0f64..90.0, poses in 1usize..40, sensors in 1usize..=6) {
        let cfg = SimConfig { seed, misalignment_deg: mis, poses, sensors, ..SimConfig::default() };
        let (mags, accs, truth) = pose_vectors(&cfg, true).unwrap();
        proptest::prop_assert_eq!(mags.len(), poses);
        for k in 0..sensors {
            let r = m3(truth.rotations[k]);
            proptest::prop_assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
            proptest::prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
            proptest::prop_assert!(angle_deg(&m3(truth.mounting[k])) <= mis + 1e-6);
        }
        for row in mags.iter().chain(accs.iter()) {
            proptest::prop_assert!(row.iter().all(|v| v.iter().all(|x| x.is_finite())));
        }
    }
}

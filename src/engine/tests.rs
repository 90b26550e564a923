//! Tests of the engine through its public methods; [`simulated`] is shared
//! by the other modules' tests.

use super::*;
use crate::report::WarningCode;

/// A simulator made from `cfg`, its whole stream fed at once to a new
/// engine, then finished ("simulate, feed, finish"; tests/common does the
/// same for the integration tests): the bytes and the engine.
pub(crate) fn simulated(cfg: crate::sim::SimConfig) -> (Vec<u8>, Engine) {
    let bytes = crate::sim::Simulator::new(cfg).expect("valid simulator settings").generate_all();
    let mut e = Engine::default();
    e.feed(&bytes);
    e.finish();
    (bytes, e)
}

fn line(t: f64, k: usize, acc: [f64; 3], gyro: [f64; 3], mag: [f64; 3]) -> String {
    format!(
        "{t},{k},{},{},{},{},{},{},{},{},{}\n",
        acc[0], acc[1], acc[2], gyro[0], gyro[1], gyro[2], mag[0], mag[1], mag[2]
    )
}

#[test]
fn counts_and_live_view() {
    let mut e = Engine::default();
    let mut s = String::from("t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz\n");
    for i in 0..50 {
        for k in 0..6 {
            s += &line(i as f64 * 10.0, k, [0.0, 0.0, 9.8], [0.1, 0.0, 0.0], [20.0, 0.0, -44.0]);
        }
    }
    s += "garbage\n";
    e.feed(s.as_bytes());
    e.finish();
    let st = e.stats();
    assert_eq!(st.samples_per_sensor, [50; 6]);
    assert_eq!(st.rejected_lines, 1);
    let live = e.live();
    assert!(live.sensors.iter().all(|s| s.seen));
    assert!((live.sensors[0].field_ut.expect("field") - 48.34).abs() < 0.01);
    assert!(live.sensors[0].tilt_deg.expect("tilt") < 1e-9);
    let (t, f) = e.trace();
    assert_eq!(t.len(), 50);
    assert_eq!(f[3].len(), 50);
}

#[test]
fn capture_and_remove() {
    let mut e = Engine::default();
    assert_eq!(e.capture_pose().expect_err("no data yet").kind, ErrorKind::NoRecentData);
    let mut s = String::new();
    for i in 0..20 {
        for k in 0..2 {
            s += &line(i as f64 * 10.0, k, [0.0, 0.0, 9.8], [0.0; 3], [20.0, 0.0, -44.0]);
        }
    }
    e.feed(s.as_bytes());
    let id = e.capture_pose().expect("captured");
    assert_eq!(e.poses().len(), 1);
    assert_eq!(e.poses()[0].source, PoseSource::Manual);
    assert!(e.remove_pose(id));
    assert!(!e.remove_pose(id));
    assert!(e.poses().is_empty());
}

#[test]
fn a_capture_past_the_cap_is_too_many_poses() {
    let mut e = Engine::default();
    let mut s = String::new();
    for i in 0..20 {
        s += &line(i as f64 * 10.0, 0, [0.0, 0.0, 9.8], [0.0; 3], [20.0, 0.0, -44.0]);
    }
    e.feed(s.as_bytes());
    for _ in 0..MAX_POSES {
        e.capture_pose().expect("room for it");
    }
    assert_eq!(e.capture_pose().expect_err("the 501st").kind, ErrorKind::TooManyPoses);
    assert_eq!(e.poses().len(), MAX_POSES);
}

#[test]
fn default_config_is_new() {
    assert_eq!(EngineConfig::default(), EngineConfig::new());
    assert_eq!(EngineConfig::default().cycle_tolerance_ms, 2.0);
    // A config with fields missing takes them from the same defaults.
    let partial: EngineConfig = serde_json::from_str("{}").expect("empty config");
    assert_eq!(partial, EngineConfig::new());
}

#[test]
fn session_round_trip() {
    let mut e = Engine::default();
    let mut s = String::new();
    for i in 0..300 {
        for k in 0..3 {
            s += &line(i as f64 * 10.0, k, [0.0, 0.0, 9.8], [0.0; 3], [20.0, 0.0, -44.0]);
        }
    }
    e.feed(s.as_bytes());
    e.finish();
    assert_eq!(e.poses().len(), 1);
    let j = e.session_json();
    let r = Engine::restore(&j).expect("restores");
    assert_eq!(r.poses(), e.poses());
    assert_eq!(r.stats().samples_per_sensor, e.stats().samples_per_sensor);
    assert!(Engine::restore("{").is_err());
    assert!(Engine::restore("{\"schema\": 3}").is_err());

    // The bytes the page keeps: the same session, and the same bytes again.
    let b = e.session_bytes();
    let r = Engine::restore_bytes(&b, EngineConfig::new()).expect("restores");
    assert_eq!(r.poses(), e.poses());
    assert_eq!(r.session_json(), e.session_json());
    assert_eq!(r.session_bytes(), b);
    for bad in [&b[..b.len() - 1], &[b.as_slice(), &[0]].concat()[..], &[][..], b"rodcal"] {
        let err = Engine::restore_bytes(bad, EngineConfig::new()).err().expect("refused");
        assert_eq!(err.kind, ErrorKind::BadSession);
    }
}

#[test]
fn a_restored_pose_table_is_indexed_and_too_many_poses_are_refused() {
    let mut e = Engine::default();
    e.feed(b"pose,sensor,mx,my,mz,ax,ay,az\n4,0,34.5,14.3,25.9,2.0,-9.0,-2.6\n2,0,18.0,19.6,30.3,6.2,-5.7,-4.7\n");
    let r = Engine::restore(&e.session_json()).expect("restores");
    // More rows of the same poses after the restore (a second file of
    // the table, say) go to those poses.
    let mut r2 = r;
    r2.feed(b"pose,sensor,mx,my,mz,ax,ay,az\n4,1,34.0,14.0,26.0,2.0,-9.0,-2.6\n2,1,18.0,19.0,30.0,6.0,-5.0,-4.0\n");
    r2.finish();
    assert_eq!(r2.poses().len(), 2);
    assert!(r2.poses().iter().all(|p| p.sensors.len() == 2));

    let mut v: serde_json::Value = serde_json::from_str(&e.session_json()).expect("json");
    let pose = v["poses"][0].clone();
    v["poses"] = serde_json::Value::Array(vec![pose; MAX_POSES + 1]);
    let err = Engine::restore(&v.to_string()).err().expect("refused");
    assert_eq!(err.kind, ErrorKind::BadSession);
    assert!(err.to_string().contains("more than 500 poses"), "{err}");
}

#[test]
fn pose_table_rows_make_poses() {
    let mut e = Engine::default();
    e.feed(b"pose,sensor,mx,my,mz,ax,ay,az\n1,0,34.55,14.39,25.91,2.04,-9.03,-2.63\n1,1,34.0,14.0,26.0,2.0,-9.0,-2.6\n2,0,18.06,19.63,30.36,6.29,-5.77,-4.78\n");
    e.finish();
    assert_eq!(e.poses().len(), 2);
    assert_eq!(e.poses()[0].sensors.len(), 2);
    assert_eq!(e.poses()[0].source, PoseSource::Table);
}

#[test]
fn poses_are_capped_and_counted() {
    let mut e = Engine::default();
    let mut t = String::from("pose,sensor,mx,my,mz,ax,ay,az\n");
    for i in 0..(MAX_POSES + 5) {
        let a = i as f64 * 0.7;
        for k in 0..2 {
            t += &format!("{i},{k},{},{},{},{},{},9.0\n", 40.0 * a.cos(), 40.0 * a.sin(), 10.0 + k as f64, a.sin(), a.cos());
        }
    }
    e.feed(t.as_bytes());
    e.finish();
    assert_eq!(e.poses().len(), MAX_POSES);
    // Two rows per pose beyond the cap, none merged into kept poses.
    assert_eq!(e.stats().poses_not_kept, 10);
    assert!(e.poses().iter().all(|p| p.sensors.len() == 2));
    let r = e.report(0).expect("report");
    assert!(r.warnings.iter().any(|w| w.code == "pose_limit"));
}

#[test]
fn noise_says_check_the_baud_rate() {
    let mut e = Engine::default();
    let mut x: u32 = 12345;
    let noise: Vec<u8> = (0..60_000)
        .map(|_| {
            x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            (x >> 16) as u8
        })
        .collect();
    e.feed(&noise);
    let w = e.stats().input_warning.expect("a warning");
    assert!(w.contains("check the baud rate"), "{w}");
    let mut ok = Engine::default();
    ok.feed(b"0,0,0,0,9.8,0,0,0,20,0,-44\n");
    assert!(ok.stats().input_warning.is_none());
    // Noise after a long run of good data (the baud rate changed) is seen too.
    let good: String = (0..6000).map(|i| format!("{},0,0,0,9.8,0,0,0,20,0,-44\n", i * 10)).collect();
    ok.feed(good.as_bytes());
    assert!(ok.stats().input_warning.is_none());
    for chunk in noise.chunks(512) {
        ok.feed(chunk);
    }
    assert!(ok.stats().input_warning.is_some(), "noise after good data");
}

#[test]
fn missing_sensors_are_named() {
    let mut e = Engine::default();
    let mut t = String::from("pose,sensor,mx,my,mz,ax,ay,az\n");
    for i in 0..13 {
        let a = i as f64 * 0.9;
        for k in [0usize, 1, 3] {
            if k == 1 && i == 4 {
                continue; // sensor 1 missing from one pose
            }
            t += &format!("{i},{k},{},{},{},{},{},{}\n", 40.0 * a.cos(), 40.0 * a.sin(), 20.0 * (a * 0.3).sin(), 9.0 * (a * 0.5).cos(), 3.0, 9.0 * (a * 0.5).sin());
        }
    }
    e.feed(t.as_bytes());
    e.finish();
    let r = e.report(0).expect("report");
    let missing: Vec<Option<usize>> = r.warnings.iter().filter(|w| w.code == "sensor_missing").map(|w| w.sensor).collect();
    assert!(missing.contains(&Some(2)), "{missing:?}");
    assert!(missing.contains(&Some(1)), "{missing:?}");
    assert!(!missing.contains(&Some(3)));
}

#[test]
fn live_status_tells_no_gyroscope_and_idle_apart() {
    let mut e = Engine::default();
    let mut s = String::new();
    for i in 0..40 {
        let a = i as f64 * 0.05;
        s += &line(i as f64 * 10.0, 0, [a.sin(), 0.1, 9.8], [0.0; 3], [20.0 + a, 1.0, -44.0]);
        s += &line(i as f64 * 10.0, 1, [a.sin(), 0.1, 9.8], [0.5 + a, 0.1, 0.0], [20.0 + a, 1.0, -44.0]);
    }
    e.feed(s.as_bytes());
    let live = e.live();
    assert_eq!(live.sensors[0].status, LiveStatus::NoGyro);
    assert_eq!(live.sensors[0].quantities, [Status::Ok, Status::Ok, Status::Dead]);
    assert_eq!(live.sensors[1].status, LiveStatus::Ok);
    assert_eq!(live.sensors[2].status, LiveStatus::Missing);
    let restored = Engine::restore(&e.session_json()).expect("restored");
    let live = restored.live();
    assert_eq!(live.sensors[0].status, LiveStatus::Idle);
    assert_eq!(live.sensors[2].status, LiveStatus::Missing);
}

/// Between consecutive poses the engine keeps each gyroscope's turn: one
/// stretch per pair of poses, whose rotation vectors a rigid rod relates by
/// the sensors' true rotation (to the gyroscopes' 1 % scale errors), and
/// whose path is never shorter than the turn of gravity between the poses.
#[test]
fn the_turns_between_poses_are_the_rods() {
    let cfg = crate::sim::SimConfig { poses: 10, ..crate::sim::SimConfig::default() };
    let truth = crate::sim::Simulator::new(cfg.clone()).expect("sim").truth().clone();
    let (_, e) = simulated(cfg);
    let done = &e.between.done;
    assert!(done.len() + 1 >= e.poses.len() && e.poses.len() >= 9, "{} stretches, {} poses", done.len(), e.poses.len());
    let ids: Vec<u32> = e.poses.iter().map(|p| p.id).collect();
    for s in done {
        let i = ids.iter().position(|&id| id == s.to_pose).expect("ends at a pose");
        assert_eq!(ids[i - 1], s.from_pose, "stretches join consecutive poses");
        let r0 = crate::solve::v3(s.sensors[0].expect("sensor 0").rotvec_deg);
        for k in 1..6 {
            let t = s.sensors[k].expect("every sensor has a gyroscope");
            let rk = crate::solve::v3(t.rotvec_deg);
            let rot = crate::solve::from_rows(&truth.rotations[k]);
            assert!((r0 - rot * rk).norm() <= 0.05 * rk.norm() + 0.5, "stretch to {}: {r0} against {}", s.to_pose, rot * rk);
            let g = |id: u32| crate::solve::v3(e.poses.iter().find(|p| p.id == id).and_then(|p| p.sensor(k)).and_then(|sp| sp.acc).expect("acc"));
            let tilt = g(s.from_pose).angle(&g(s.to_pose)).to_degrees();
            assert!(t.path_deg >= 0.97 * tilt, "path {} against gravity's turn {tilt}", t.path_deg);
        }
    }
}

/// One IMU printing MotionCal `Raw:` lines (no time) at `rate_hz`.
fn motioncal(rate_hz: f64, seed: u64) -> crate::sim::SimConfig {
    crate::sim::SimConfig {
        seed,
        sensors: 1,
        format: crate::sim::SimFormat::MotioncalRaw,
        rate_hz,
        ..crate::sim::SimConfig::default()
    }
}

#[test]
fn a_stream_without_times_is_stamped_at_its_own_rate() {
    // Read at the assumed 100 Hz, a sketch printing at 30 Hz or less held
    // every pose for under a second and gave no pose at all.
    for (rate_hz, seed) in [(20.0, 1), (30.0, 2), (50.0, 3), (100.0, 4), (200.0, 5)] {
        let cfg = motioncal(rate_hz, seed);
        let held = crate::sim::Simulator::new(cfg.clone()).expect("valid settings").truth().poses_held;
        let (_, e) = simulated(cfg);
        let r = e.report(0).expect("a report");
        let rate = r.input.line_rate.expect("a line rate");
        assert_eq!(rate.source, RateSource::Magnetometer, "{rate_hz} Hz");
        let u = rate.uncertainty_hz.expect("an uncertainty");
        assert!((rate.hz - rate_hz).abs() <= 3.0 * u, "{rate_hz} Hz estimated {} ± {u}", rate.hz);
        assert!(u <= 0.03 * rate_hz, "{rate_hz} Hz: ± {u}");
        assert_eq!(e.poses().len(), held, "{rate_hz} Hz");
        assert!(!r.warnings.iter().any(|w| w.code == WarningCode::RateAssumed), "{rate_hz} Hz: the rate was found");
    }
}

#[test]
fn a_rate_given_is_kept_and_one_not_found_is_said_to_be_assumed() {
    let bytes = crate::sim::Simulator::new(motioncal(50.0, 3)).expect("valid settings").generate_all();
    let mut cfg = EngineConfig::new();
    cfg.parser.synth_period_ms = 20.0;
    cfg.estimate_line_rate = false;
    let mut e = Engine::new(cfg);
    e.feed(&bytes);
    e.finish();
    let r = e.report(0).expect("a report");
    let rate = r.input.line_rate.expect("a line rate");
    assert_eq!((rate.hz, rate.source), (50.0, RateSource::Given));
    assert!(!r.warnings.iter().any(|w| w.code == WarningCode::RateAssumed), "a rate given is not assumed");
    // A sensor that never turns: nothing fixes the rate.
    let mut e = Engine::default();
    for _ in 0..500 {
        e.feed(b"Raw:0,0,8192,1,-2,0,200,0,-400\n");
    }
    e.finish();
    let r = e.report(0).expect("a report");
    let rate = r.input.line_rate;
    assert!(matches!(rate, Some(LineRate { hz, uncertainty_hz: None, source: RateSource::Assumed }) if hz == 100.0), "{rate:?}");
    // The report says so.
    let said: Vec<&str> = r.warnings.iter().filter(|w| w.code == WarningCode::RateAssumed).map(|w| w.message.as_str()).collect();
    assert!(said.len() == 1 && said[0].contains("100 Hz") && said[0].contains("--rate"), "{said:?}");
    // The held samples went through: a still stream of 5 s is one pose.
    assert_eq!(e.poses().len(), 1);
}

#[test]
fn a_stream_without_a_gyroscope_is_let_through_at_once() {
    // Nothing could tell its rate: its samples are not held for a minute.
    let mut e = Engine::default();
    for _ in 0..timing::NO_GYRO_LINES - 1 {
        e.feed(b"Raw:0,0,8192,0,0,0,200,0,-400\n");
    }
    assert!(e.stats().line_rate_pending);
    e.feed(b"Raw:0,0,8192,0,0,0,200,0,-400\n");
    assert!(!e.stats().line_rate_pending);
    assert_eq!(e.line_rate.map(|r| r.source), Some(RateSource::Assumed));
    assert_eq!(e.n_cycles, timing::NO_GYRO_LINES as u64 - 1, "every held line went through but the one the cycle builder holds");
}

#[test]
fn records_parsed_apart_give_what_the_engines_own_parsing_gives() {
    // A stream without times whose rate is found while later chunks are
    // already parsed (stamped at the assumed period), and a rod stream.
    for cfg in [motioncal(30.0, 2), crate::sim::SimConfig { seed: 4, poses: 12, ..crate::sim::SimConfig::default() }] {
        let bytes = crate::sim::Simulator::new(cfg).expect("valid settings").generate_all();
        let mut own = Engine::default();
        let mut apart = Engine::default();
        let mut parser = apart.parser_now();
        // Every chunk parsed before the engine takes the first: the
        // largest lag a reader thread can have.
        let mut parsed = Vec::new();
        for chunk in bytes.chunks(4093) {
            own.feed(chunk);
            let mut recs = Vec::new();
            parser.feed(chunk, &mut recs);
            parsed.push((recs, parser.clone()));
        }
        let mut recs = Vec::new();
        parser.finish(&mut recs);
        parsed.push((recs, parser.clone()));
        for (recs, p) in &parsed {
            apart.feed_parsed(recs, p);
        }
        own.finish();
        apart.finish();
        assert!(!own.poses().is_empty());
        assert_eq!(own.report(0).expect("a report").to_json(), apart.report(0).expect("a report").to_json());
        assert_eq!(format!("{:?}", own.stats()), format!("{:?}", apart.stats()));
    }
}

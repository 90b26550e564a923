//! Property tests of the core, one commented module per area:
//!
//! - [`parser`]: the same bytes split anywhere give the same records and counters;
//! - [`engine_chunking`]: the same simulated stream fed in any chunks gives the
//!   same poses, counters, session and report;
//! - [`hostile_input`]: arbitrary bytes, rod streams with injected faults and
//!   damaged sessions never panic, and whatever comes out (report, coverage,
//!   live view, session) is finite and restores;
//! - [`solvers`]: Wahba, eq. 7, polar decomposition and the ellipsoid fit give a
//!   proper rotation (or finite numbers) or a named error for any finite input;
//! - [`pose_tables`]: the whole `Engine::report` on pose tables of any finite
//!   vectors gives proper rotations and finite numbers, or a named error;
//! - [`counts`]: the case counts below are the ones docs/reliability.md states.
//!
//! "Finite" is checked on the Rust values: serde_json writes NaN and ±inf as
//! `null`, so a value holding one does not read back equal to itself (see
//! [`check::all_finite`]).

// proptest is a native-only dev-dependency.
#![cfg(not(target_arch = "wasm32"))]

mod common;

use std::fmt::Debug;

use nalgebra::{Matrix3, Rotation3, Vector3};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use serde::de::DeserializeOwned;
use serde::Serialize;

use common::feed_all;
use common::parse::parse_chunks;
use common::split::split_at_points;
use rodcal::engine::Engine;
use rodcal::error::ErrorKind;
use rodcal::protocol::{ParserConfig, Record};
use rodcal::report::Report;
use rodcal::MAX_SENSORS;

/// Every property test of this file and its number of cases. docs/reliability.md
/// states the same table; [`counts`] keeps the two (and the tests) in step.
const CASES: &[(&str, u32)] = &[
    ("parser::same_records_for_any_split", 256),
    ("parser::rod_streams_split_anywhere", 48),
    ("engine_chunking::same_poses_and_report_for_any_chunking", 24),
    ("hostile_input::parser_survives_arbitrary_bytes", 256),
    ("hostile_input::engine_survives_arbitrary_bytes", 128),
    ("hostile_input::engine_survives_faulty_streams", 64),
    ("hostile_input::restore_survives_damaged_sessions", 64),
    ("hostile_input::restore_survives_damaged_session_bytes", 64),
    ("solvers::wahba_proper_or_named_error", 512),
    ("solvers::wahba_recovers_a_known_rotation", 256),
    ("solvers::rotation_from_any_b", 512),
    ("solvers::eq7_finite_or_named_error", 512),
    ("solvers::eq7_recovers_a_known_matrix", 256),
    ("solvers::polar_of_any_finite_matrix", 512),
    ("solvers::ellipsoid_fit_finite_or_named_error", 256),
    ("pose_tables::reports_proper_and_finite", 96),
];

/// The proptest configuration of the test `name` (a row of [`CASES`]).
fn cases(name: &str) -> ProptestConfig {
    let n = CASES
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, c)| *c)
        .unwrap_or_else(|| panic!("{name} is not in CASES"));
    ProptestConfig { cases: n, ..ProptestConfig::default() }
}

// ---------------------------------------------------------------------------
// Checks shared by the modules.
// ---------------------------------------------------------------------------

mod check {
    use super::*;

    /// A proper rotation: finite, `‖R'R − I‖_F < 1e-9` and `|det R − 1| < 1e-9`.
    pub fn proper(m: &Matrix3<f64>, what: &str) -> Result<(), TestCaseError> {
        prop_assert!(m.iter().all(|v| v.is_finite()), "{}: not finite: {}", what, m);
        let orth = (m.transpose() * m - Matrix3::identity()).norm();
        prop_assert!(orth < 1e-9, "{}: ‖R'R − I‖ = {:e}: {}", what, orth, m);
        let det = m.determinant();
        prop_assert!((det - 1.0).abs() < 1e-9, "{}: det {} (not a proper rotation): {}", what, det, m);
        Ok(())
    }

    /// Orthogonal (det ±1), for the polar factor of a matrix with det < 0.
    pub fn orthogonal(m: &Matrix3<f64>, what: &str) -> Result<(), TestCaseError> {
        prop_assert!(m.iter().all(|v| v.is_finite()), "{}: not finite: {}", what, m);
        let orth = (m.transpose() * m - Matrix3::identity()).norm();
        prop_assert!(orth < 1e-9, "{}: ‖Q'Q − I‖ = {:e}", what, orth);
        prop_assert!((m.determinant().abs() - 1.0).abs() < 1e-9, "{}: det {}", what, m.determinant());
        Ok(())
    }

    pub fn rows(r: &[[f64; 3]; 3]) -> Matrix3<f64> {
        rodcal::solve::from_rows(r)
    }

    /// A named error: a kind and a message that says something.
    pub fn named(e: &rodcal::Error) -> Result<(), TestCaseError> {
        prop_assert!(!e.to_string().trim().is_empty(), "error without a message: {:?}", e);
        Ok(())
    }

    /// Every number in `x` is finite. serde_json writes NaN and ±inf as
    /// `null`: a required number then fails to read back and an optional one
    /// reads back as `None`, so `x` round-trips through `serde_json::Value`
    /// unchanged exactly when it holds no NaN or infinity (float values pass
    /// through a `Value` bit for bit).
    pub fn all_finite<T: Serialize + DeserializeOwned + PartialEq + Debug>(x: &T, what: &str) -> Result<(), TestCaseError> {
        let back = serde_json::to_value(x).ok().and_then(|v| serde_json::from_value::<T>(v).ok());
        if back.as_ref() != Some(x) {
            let at = non_finite_lines(&format!("{x:#?}"));
            prop_assert!(false, "{} holds a number that is not finite (or does not round-trip):\n{}", what, at);
        }
        Ok(())
    }

    /// The lines of a pretty `Debug` text with a `NaN` or `inf` outside string literals.
    fn non_finite_lines(debug: &str) -> String {
        let bad: Vec<&str> = debug
            .lines()
            .filter(|l| {
                let mut outside = String::new();
                let (mut in_str, mut esc) = (false, false);
                for c in l.chars() {
                    match (in_str, esc, c) {
                        (true, true, _) => esc = false,
                        (true, false, '\\') => esc = true,
                        (_, false, '"') => in_str = !in_str,
                        (false, _, c) => outside.push(c),
                        _ => {}
                    }
                }
                outside.split(|c: char| !c.is_alphanumeric()).any(|w| w == "NaN" || w == "inf")
            })
            .collect();
        if bad.is_empty() {
            "(no NaN or inf found: a field does not round-trip through serde_json)".into()
        } else {
            bad.join("\n")
        }
    }

    /// Everything a report promises: finite numbers, proper rotations.
    pub fn report(r: &Report) -> Result<(), TestCaseError> {
        all_finite(r, "report")?;
        prop_assert_eq!(r.schema.as_str(), "rodcal.report/1");
        for s in &r.sensors {
            prop_assert!(s.sensor != r.reference && s.sensor < MAX_SENSORS);
            if let Some(rot) = &s.rotation {
                proper(&rows(&rot.matrix), &format!("sensor {} rotation", s.sensor))?;
                prop_assert!((rot.det - 1.0).abs() < 1e-9, "sensor {}: reported det {}", s.sensor, rot.det);
                prop_assert!(rot.uncertainty_deg >= 0.0);
                prop_assert!((0.0..=180.0).contains(&rot.angle_deg));
            }
            let q = &s.by_quantity;
            for (name, qr) in [("magnetometer", &q.magnetometer), ("accelerometer", &q.accelerometer), ("gyroscope", &q.gyroscope)] {
                if let Some(qr) = qr {
                    proper(&rows(&qr.matrix), &format!("sensor {} {name} rotation", s.sensor))?;
                }
            }
            for (name, ls) in [("magnetometer", &s.least_squares.magnetometer), ("accelerometer", &s.least_squares.accelerometer)] {
                let Some(ls) = ls else { continue };
                prop_assert_eq!(ls.matrix.is_some(), ls.det.is_some(), "sensor {} {}: matrix without det", s.sensor, name);
                if let Some(p) = &ls.polar {
                    let what = format!("sensor {} {name} eq. 7 polar factor", s.sensor);
                    if p.proper {
                        proper(&rows(&p.rotation), &what)?;
                    } else {
                        orthogonal(&rows(&p.rotation), &what)?;
                    }
                }
            }
        }
        for w in &r.warnings {
            prop_assert!(!w.message.trim().is_empty(), "empty warning {:?}", w);
        }
        Ok(())
    }

    /// Report, coverage, live view and counters of an engine, for every
    /// reference; then its session must restore to the same poses and report.
    pub fn engine(e: &Engine) -> Result<(), TestCaseError> {
        for k in 0..MAX_SENSORS {
            match e.report(k) {
                Ok(r) => report(&r)?,
                Err(err) => {
                    named(&err)?;
                    prop_assert!(
                        matches!(err.kind, ErrorKind::NoPoses | ErrorKind::NoSuchSensor),
                        "report({}) failed with {:?}",
                        k,
                        err
                    );
                }
            }
            all_finite(&e.coverage(k), "coverage")?;
        }
        let live = e.live();
        all_finite(&live, "live view")?;
        all_finite(&e.stats(), "stats")?;
        session(e)
    }

    /// The session restores (nothing is lost), to the same poses and report.
    pub fn session(e: &Engine) -> Result<(), TestCaseError> {
        let json = e.session_json();
        let back = Engine::restore(&json).map_err(|err| TestCaseError::fail(format!("the session does not restore: {err}")))?;
        prop_assert_eq!(back.poses(), e.poses());
        prop_assert_eq!(back.session_json(), json);
        // The same report, but for `input_rejected`: it judges the lines of
        // the last while, and a restored engine has read none yet.
        let r = |e: &Engine| {
            e.report(0)
                .map(|mut r| {
                    r.warnings.retain(|w| w.code != "input_rejected");
                    r.to_json()
                })
                .map_err(|err| err.kind)
        };
        prop_assert_eq!(r(&back), r(e));
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// Generators of input text shared by the parser and engine modules.
// ---------------------------------------------------------------------------

mod text {
    use super::*;

    /// A numeric field: ordinary, extreme, empty, or not a number at all.
    pub fn number() -> impl Strategy<Value = String> {
        prop_oneof![
            6 => (-100.0f64..100.0).prop_map(|x| format!("{x}")),
            2 => (-1000i64..1000).prop_map(|x| x.to_string()),
            2 => any::<f64>().prop_map(|x| format!("{x:e}")),
            1 => prop_oneof![
                Just("".to_string()),
                Just("nan".to_string()),
                Just("-inf".to_string()),
                Just("1e999".to_string()),
                Just("1e-400".to_string()),
                Just("-0".to_string()),
                Just("1.7976931348623157e308".to_string()),
                Just("5e-324".to_string()),
                Just(" 2.5 ".to_string()),
                Just("+.5".to_string()),
                Just("5.".to_string()),
                Just("0x10".to_string()),
                Just("1,5".to_string()),
                Just("µ".to_string()),
            ],
        ]
    }

    fn fields(n: usize) -> impl Strategy<Value = String> {
        proptest::collection::vec(number(), n).prop_map(|v| v.join(","))
    }

    /// One line of any accepted format, or a broken one, without its ending.
    pub fn line() -> impl Strategy<Value = Vec<u8>> {
        let wide_header = {
            let mut h = String::from("t_ms");
            for k in 0..MAX_SENSORS {
                for q in ["a", "g", "m"] {
                    for a in ["x", "y", "z"] {
                        h += &format!(",{q}{a}{k}");
                    }
                }
            }
            h
        };
        prop_oneof![
            2 => Just(rodcal::protocol::V1_HEADER.to_string()),
            1 => Just("sensor,t_ms,mx,my,mz,ax,ay,az".to_string()),
            1 => Just(wide_header),
            1 => Just("pose,sensor,mx,my,mz,ax,ay,az".to_string()),
            1 => Just("foo,bar,baz".to_string()),
            12 => ((0u32..100_000), (0u8..8), fields(9)).prop_map(|(t, k, f)| format!("{t},{k},{f}")),
            2 => fields(1 + 9 * MAX_SENSORS),
            2 => ((0u32..30), (0u8..7), fields(6)).prop_map(|(p, k, f)| format!("{p},{k},{f}")),
            1 => proptest::collection::vec(-40000i32..40000, 9)
                .prop_map(|v| format!("Raw:{}", v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(","))),
            1 => fields(9).prop_map(|f| format!("Uni:{f}")),
            1 => Just("Cal1:0,0,0,0,0,0,0,0,0,0".to_string()),
            1 => Just("# a comment, µT".to_string()),
            1 => Just("   ".to_string()),
            1 => Just("\u{feff}t_ms,sensor,mx,my,mz".to_string()),
            1 => Just("1\t0\t1\t2\t3\t4\t5\t6\t7\t8\t9".to_string()),
        ]
        .prop_map(String::into_bytes)
    }

    /// Lines with any endings (or none), mixed with raw bytes.
    pub fn stream() -> impl Strategy<Value = Vec<u8>> {
        let piece = prop_oneof![
            8 => line(),
            1 => proptest::collection::vec(any::<u8>(), 0..24),
            1 => proptest::collection::vec(prop_oneof![Just(b'1'), Just(b','), Just(b'.'), Just(b'e')], 50..200),
        ];
        let end = prop_oneof![4 => Just(&b"\n"[..]), 2 => Just(&b"\r\n"[..]), 1 => Just(&b""[..]), 1 => Just(&b"\r"[..])];
        proptest::collection::vec((piece, end), 0..60).prop_map(|parts| {
            let mut v = Vec::new();
            for (p, e) in parts {
                v.extend_from_slice(&p);
                v.extend_from_slice(e);
            }
            v
        })
    }

    pub fn parser_config() -> impl Strategy<Value = ParserConfig> {
        prop_oneof![Just(4096usize), Just(100), Just(16), Just(0)]
            .prop_map(|max| ParserConfig { max_line_bytes: max, ..ParserConfig::default() })
    }
}

// ---------------------------------------------------------------------------
// The parser: any split of the same bytes gives the same records and stats.
// ---------------------------------------------------------------------------

mod parser {
    use super::*;
    use rodcal::protocol::ParseStats;

    /// Counters agree with each other and with the bytes.
    pub fn consistent(bytes: &[u8], recs: &[Record], st: &ParseStats) -> Result<(), TestCaseError> {
        prop_assert_eq!(st.bytes, bytes.len() as u64);
        prop_assert_eq!(st.rejected_lines, st.rejected_by_reason.values().sum::<u64>());
        prop_assert_eq!(st.records, recs.len() as u64);
        let samples = recs.iter().filter(|r| matches!(r, Record::Sample(_))).count() as u64;
        prop_assert_eq!(st.samples_per_sensor.iter().sum::<u64>(), samples);
        let newlines = bytes.iter().filter(|&&b| b == b'\n').count() as u64;
        let tail = u64::from(bytes.last().is_some_and(|&b| b != b'\n'));
        prop_assert_eq!(st.lines, newlines + tail);
        prop_assert!(st.rejected_lines + st.comment_lines + st.header_lines <= st.lines);
        for r in recs {
            let vs: Vec<f64> = match r {
                Record::Sample(s) => {
                    prop_assert!((s.sensor as usize) < MAX_SENSORS);
                    let mut v = vec![s.t_ms];
                    v.extend(s.acc.into_iter().chain(s.gyro).chain(s.mag).flatten());
                    v
                }
                Record::PoseRow(p) => {
                    prop_assert!((p.sensor as usize) < MAX_SENSORS);
                    p.acc.into_iter().chain(p.mag).flatten().collect()
                }
            };
            prop_assert!(vs.iter().all(|v| v.is_finite()), "a record with a non-finite value: {:?}", r);
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(cases("parser::same_records_for_any_split"))]
        /// Generated lines of every format (broken ones too), any endings,
        /// split at up to 16 points, and byte by byte.
        #[test]
        fn same_records_for_any_split(
            bytes in text::stream(),
            points in proptest::collection::vec(any::<usize>(), 0..16),
            cfg in text::parser_config(),
        ) {
            let whole = parse_chunks(cfg, &[&bytes]);
            consistent(&bytes, &whole.0, &whole.1)?;
            prop_assert_eq!(&parse_chunks(cfg, &split_at_points(&bytes, &points)), &whole);
            let singles: Vec<&[u8]> = bytes.chunks(1).collect();
            prop_assert_eq!(&parse_chunks(cfg, &singles), &whole);
        }
    }

    proptest! {
        #![proptest_config(cases("parser::rod_streams_split_anywhere"))]
        /// A real simulated stream (long, wide or MotionCal form) split at up
        /// to 64 points: the same samples, none rejected.
        #[test]
        fn rod_streams_split_anywhere(
            which in 0..super::engine_chunking::STREAMS,
            points in proptest::collection::vec(any::<usize>(), 0..64),
        ) {
            let bytes = super::engine_chunking::stream(which);
            let cfg = ParserConfig::default();
            let whole = parse_chunks(cfg, &[bytes]);
            consistent(bytes, &whole.0, &whole.1)?;
            prop_assert_eq!(whole.1.rejected_lines, 0);
            prop_assert!(whole.1.records >= 400, "only {} records", whole.1.records);
            prop_assert_eq!(&parse_chunks(cfg, &split_at_points(bytes, &points)), &whole);
        }
    }
}

// ---------------------------------------------------------------------------
// The engine: any chunking of a simulated stream gives the same poses, the
// same counters, the same session and the same report.
// ---------------------------------------------------------------------------

mod engine_chunking {
    use super::*;
    use rodcal::sim::{SimConfig, SimFormat, Simulator};
    use std::sync::OnceLock;

    /// Simulated streams: long form, wide form, MotionCal `Raw:` lines.
    pub const STREAMS: usize = 3;

    /// Stream `i`, generated once: 4 poses held 1.5 s at 50 Hz (100 Hz for MotionCal).
    pub fn stream(i: usize) -> &'static [u8] {
        static S: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
        let all = S.get_or_init(|| {
            [SimFormat::Long, SimFormat::Wide, SimFormat::MotioncalRaw]
                .into_iter()
                .enumerate()
                .map(|(i, format)| {
                    let cfg = SimConfig {
                        seed: 11 + i as u64,
                        poses: 4,
                        hold_s: 1.5,
                        move_s: 1.0,
                        // MotionCal lines carry no time: the engine estimates their rate.
                        rate_hz: if format == SimFormat::MotioncalRaw { 100.0 } else { 50.0 },
                        format,
                        ..SimConfig::default()
                    };
                    Simulator::new(cfg).expect("valid simulator settings").generate_all()
                })
                .collect()
        });
        &all[i % STREAMS]
    }

    /// How to cut the stream: at random points, or in pieces of a fixed size.
    #[derive(Debug, Clone)]
    enum Cut {
        Points(Vec<usize>),
        Every(usize),
    }

    fn cut() -> impl Strategy<Value = Cut> {
        prop_oneof![
            3 => proptest::collection::vec(any::<usize>(), 0..200).prop_map(Cut::Points),
            1 => (1usize..8).prop_map(Cut::Every),
        ]
    }

    proptest! {
        #![proptest_config(cases("engine_chunking::same_poses_and_report_for_any_chunking"))]
        #[test]
        fn same_poses_and_report_for_any_chunking(which in 0..STREAMS, how in cut(), reference in 0..MAX_SENSORS) {
            let bytes = stream(which);
            let whole = feed_all(&[bytes]);
            prop_assert!(!whole.poses().is_empty(), "the simulated stream gave no pose");
            let chunks: Vec<&[u8]> = match &how {
                Cut::Points(p) => split_at_points(bytes, p),
                Cut::Every(n) => bytes.chunks(*n).collect(),
            };
            let split = feed_all(&chunks);
            prop_assert_eq!(split.poses(), whole.poses());
            prop_assert_eq!(split.stats(), whole.stats());
            prop_assert_eq!(split.session_json(), whole.session_json());
            let json = |e: &Engine, k: usize| e.report(k).map(|r| r.to_json()).map_err(|err| err.to_string());
            prop_assert_eq!(json(&split, 0), json(&whole, 0));
            prop_assert_eq!(json(&split, reference), json(&whole, reference));
            prop_assert_eq!(split.coverage(reference), whole.coverage(reference));
            if which == 0 {
                check::engine(&whole)?;
            }
        }
    }
}

// ---------------------------------------------------------------------------
// Hostile input: arbitrary bytes, faulty rod streams, damaged sessions.
// ---------------------------------------------------------------------------

mod hostile_input {
    use super::*;

    proptest! {
        #![proptest_config(cases("hostile_input::parser_survives_arbitrary_bytes"))]
        /// Uniformly random bytes (up to 4 KiB), split anywhere.
        #[test]
        fn parser_survives_arbitrary_bytes(
            bytes in proptest::collection::vec(any::<u8>(), 0..4096),
            points in proptest::collection::vec(any::<usize>(), 0..8),
            cfg in text::parser_config(),
        ) {
            let whole = parse_chunks(cfg, &[&bytes]);
            parser::consistent(&bytes, &whole.0, &whole.1)?;
            prop_assert_eq!(&parse_chunks(cfg, &split_at_points(&bytes, &points)), &whole);
        }
    }

    proptest! {
        #![proptest_config(cases("hostile_input::engine_survives_arbitrary_bytes"))]
        /// Random bytes or generated lines of every format into the engine;
        /// then every report, coverage, the live view and the session.
        #[test]
        fn engine_survives_arbitrary_bytes(
            bytes in prop_oneof![proptest::collection::vec(any::<u8>(), 0..4096), text::stream()],
            points in proptest::collection::vec(any::<usize>(), 0..8),
        ) {
            let mut e = feed_all(&split_at_points(&bytes, &points));
            prop_assert_eq!(e.stats().bytes, bytes.len() as u64);
            check::engine(&e)?;
            // A capture on demand and the removal of every pose keep it sound.
            let _ = e.capture_pose();
            check::engine(&e)?;
            let ids: Vec<u32> = e.poses().iter().map(|p| p.id).collect();
            for id in ids {
                prop_assert!(e.remove_pose(id));
            }
            check::engine(&e)?;
        }
    }

    /// One fault injected into a rod stream.
    #[derive(Debug, Clone, Copy)]
    pub enum Fault {
        /// Random bytes in place of a line.
        Garbage,
        /// The line cut short (a disconnect mid-line), then the next line.
        Truncated,
        /// A field replaced by `nan`.
        NotANumber,
        /// A value of 1e300 (finite, absurd).
        Huge,
        /// A value of 1e-300.
        Tiny,
        /// The line sent twice.
        Duplicated,
        /// The line lost.
        Dropped,
        /// The timestamp jumps back 5 s (a new recording).
        TimeBack,
        /// A sensor id out of range.
        BadSensor,
        /// A 300-byte burst of noise without a newline.
        Burst,
    }

    /// Every kind of line fault; the generator picks among these.
    pub const FAULTS: [Fault; 10] = [
        Fault::Garbage,
        Fault::Truncated,
        Fault::NotANumber,
        Fault::Huge,
        Fault::Tiny,
        Fault::Duplicated,
        Fault::Dropped,
        Fault::TimeBack,
        Fault::BadSensor,
        Fault::Burst,
    ];

    fn fault() -> impl Strategy<Value = Fault> {
        proptest::sample::select(&FAULTS[..])
    }

    /// A sensor's own failure over the whole stream.
    #[derive(Debug, Clone, Copy)]
    pub enum SensorFault {
        Healthy,
        /// All zeros.
        Dead,
        /// The magnetometer at its full scale, 4912 µT, on every axis.
        SaturatedMag,
        /// The accelerometer at 16 g on every axis.
        SaturatedAcc,
        /// Never sends.
        Missing,
        /// Every value scaled by 1e30 (or 1e-30).
        Scaled(f64),
    }

    /// The variants of [`SensorFault`], as docs/reliability.md counts them.
    pub const SENSOR_STATES: usize = 6;

    fn sensor_fault() -> impl Strategy<Value = SensorFault> {
        prop_oneof![
            6 => Just(SensorFault::Healthy),
            1 => Just(SensorFault::Dead),
            1 => Just(SensorFault::SaturatedMag),
            1 => Just(SensorFault::SaturatedAcc),
            1 => Just(SensorFault::Missing),
            1 => prop_oneof![Just(1e30), Just(1e-30), Just(1e154), Just(1e300)].prop_map(SensorFault::Scaled),
        ]
    }

    /// A rod stream of `holds` still poses joined by turns, built line by line
    /// so that faults can be injected anywhere.
    #[derive(Debug, Clone)]
    pub struct FaultyStream {
        holds: Vec<[f64; 4]>,
        sensors: [SensorFault; MAX_SENSORS],
        faults: Vec<(usize, Fault)>,
    }

    fn faulty_stream() -> impl Strategy<Value = FaultyStream> {
        (
            proptest::collection::vec(proptest::array::uniform4(-1.0f64..1.0), 1..6),
            proptest::array::uniform6(sensor_fault()),
            proptest::collection::vec((any::<usize>(), fault()), 0..40),
        )
            .prop_map(|(holds, sensors, faults)| FaultyStream { holds, sensors, faults })
    }

    fn rotation(q: [f64; 4]) -> Matrix3<f64> {
        let v = nalgebra::Vector4::new(q[0], q[1], q[2], q[3]);
        let v = if v.norm() < 1e-3 { nalgebra::Vector4::new(1.0, 0.0, 0.0, 0.0) } else { v.normalize() };
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[0], v[1], v[2], v[3]))
            .to_rotation_matrix()
            .into_inner()
    }

    impl FaultyStream {
        /// The stream: 1.3 s holds and 0.6 s turns at 50 Hz, six sensors.
        fn bytes(&self) -> Vec<u8> {
            let field = Vector3::new(20.0, 0.0, -44.0);
            let gravity = Vector3::new(0.0, 0.0, 9.81);
            let mut lines: Vec<Vec<u8>> = vec![rodcal::protocol::V1_HEADER.as_bytes().to_vec()];
            let mut t = 0.0;
            let mut noise = 0x2545_f491_4f6c_dd1du64;
            let mut jitter = move || {
                noise ^= noise << 13;
                noise ^= noise >> 7;
                noise ^= noise << 17;
                (noise >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            for (h, q) in self.holds.iter().enumerate() {
                let r = rotation(*q);
                for step in 0..95 {
                    let turning = step >= 65;
                    for (k, sf) in self.sensors.iter().enumerate() {
                        let mut mag = r.transpose() * field + Vector3::new(jitter(), jitter(), jitter()) * 0.3;
                        let mut acc = r.transpose() * gravity + Vector3::new(jitter(), jitter(), jitter()) * 0.02;
                        let mut gyro = if turning { Vector3::new(40.0, 10.0 * h as f64, 0.0) } else { Vector3::zeros() };
                        gyro += Vector3::new(jitter(), jitter(), jitter()) * 0.05;
                        match *sf {
                            SensorFault::Healthy => {}
                            SensorFault::Dead => (mag, acc, gyro) = (Vector3::zeros(), Vector3::zeros(), Vector3::zeros()),
                            SensorFault::SaturatedMag => mag = Vector3::repeat(4912.0),
                            SensorFault::SaturatedAcc => acc = Vector3::repeat(16.0 * 9.80665),
                            SensorFault::Missing => continue,
                            SensorFault::Scaled(s) => (mag, acc, gyro) = (mag * s, acc * s, gyro * s),
                        }
                        lines.push(
                            format!(
                                "{t},{k},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
                                acc.x, acc.y, acc.z, gyro.x, gyro.y, gyro.z, mag.x, mag.y, mag.z
                            )
                            .into_bytes(),
                        );
                    }
                    t += 20.0;
                }
            }
            let n = lines.len();
            let mut faults = self.faults.clone();
            faults.sort_by_key(|(at, _)| std::cmp::Reverse(at % n));
            for (at, f) in faults {
                let i = 1 + at % (n - 1).max(1);
                if i >= lines.len() {
                    continue;
                }
                let replace_field = |line: &[u8], field: usize, with: &str| -> Vec<u8> {
                    let s = String::from_utf8_lossy(line);
                    let mut parts: Vec<&str> = s.split(',').collect();
                    if let Some(p) = parts.get_mut(field) {
                        *p = with;
                    }
                    parts.join(",").into_bytes()
                };
                match f {
                    Fault::Garbage => lines[i] = (0..40).map(|j| ((at >> (j % 8)) as u8).wrapping_mul(31).wrapping_add(j as u8)).collect(),
                    Fault::Truncated => {
                        let keep = at % lines[i].len().max(1);
                        lines[i].truncate(keep);
                    }
                    Fault::NotANumber => lines[i] = replace_field(&lines[i], 2 + at % 9, "nan"),
                    Fault::Huge => lines[i] = replace_field(&lines[i], 2 + at % 9, "1e300"),
                    Fault::Tiny => lines[i] = replace_field(&lines[i], 2 + at % 9, "1e-300"),
                    Fault::Duplicated => {
                        let l = lines[i].clone();
                        lines.insert(i, l);
                    }
                    Fault::Dropped => {
                        lines.remove(i);
                    }
                    Fault::TimeBack => {
                        let s = String::from_utf8_lossy(&lines[i]).to_string();
                        let t: f64 = s.split(',').next().and_then(|x| x.parse().ok()).unwrap_or(0.0);
                        lines[i] = replace_field(&lines[i], 0, &format!("{}", t - 5000.0));
                    }
                    Fault::BadSensor => lines[i] = replace_field(&lines[i], 1, "9"),
                    Fault::Burst => {
                        let burst: Vec<u8> = (0..300).map(|j| (j as u8).wrapping_mul(151).wrapping_add(at as u8) | 0x80).collect();
                        lines[i].splice(0..0, burst);
                    }
                }
            }
            let mut out = Vec::new();
            for l in lines {
                out.extend_from_slice(&l);
                out.push(b'\n');
            }
            out
        }
    }

    proptest! {
        #![proptest_config(cases("hostile_input::engine_survives_faulty_streams"))]
        /// Rod streams of 1 to 5 poses, each sensor healthy, dead, saturated,
        /// missing or scaled by 1e-30..1e300, with up to 40 line faults.
        #[test]
        fn engine_survives_faulty_streams(stream in faulty_stream(), points in proptest::collection::vec(any::<usize>(), 0..16)) {
            let bytes = stream.bytes();
            let e = feed_all(&split_at_points(&bytes, &points));
            check::engine(&e)?;
            // A clean stream (no line faults, no sensor faults) gives one pose per hold.
            let clean = stream.faults.is_empty() && stream.sensors.iter().all(|s| matches!(s, SensorFault::Healthy));
            if clean {
                prop_assert_eq!(e.poses().len(), stream.holds.len());
            }
            // The right warnings for dead and saturated sensors, once they have poses.
            if let Ok(r) = e.report(0) {
                for (k, sf) in stream.sensors.iter().enumerate() {
                    let has = |code: &str| r.warnings.iter().any(|w| w.code == code && w.sensor == Some(k));
                    let enough = e.stats().samples_per_sensor[k] >= 40;
                    match sf {
                        SensorFault::Dead if enough => prop_assert!(has("sensor_dead"), "sensor {} dead, no sensor_dead", k),
                        SensorFault::SaturatedMag | SensorFault::SaturatedAcc if enough && stream.faults.is_empty() => {
                            prop_assert!(has("sensor_saturated"), "sensor {} saturated, no sensor_saturated: {:?}", k, r.warnings)
                        }
                        _ => {}
                    }
                }
            }
        }
    }

    /// A damage to a session's JSON: a number set to an odd value, or text cut.
    #[derive(Debug, Clone)]
    pub enum Damage {
        Number(usize, serde_json::Value),
        Cut(usize),
        Flip(usize, u8),
    }

    fn damage() -> impl Strategy<Value = Damage> {
        let odd = prop_oneof![
            Just(serde_json::json!(0)),
            Just(serde_json::json!(-1)),
            Just(serde_json::json!(1)),
            Just(serde_json::json!(1e300)),
            Just(serde_json::json!(-1e300)),
            Just(serde_json::json!(1e-300)),
            // The largest integers a session can hold: it is written and read
            // back by the page's JavaScript, whose numbers are exact to 2^53.
            // (A counter at u64::MAX would overflow at its next increment: a
            // panic in debug builds. Only a hand-edited session can hold one.)
            Just(serde_json::json!(9007199254740992u64)),
            Just(serde_json::json!(-9007199254740992i64)),
            Just(serde_json::json!(4294967295u32)),
            Just(serde_json::Value::Null),
            Just(serde_json::json!("x")),
        ];
        prop_oneof![
            6 => (any::<usize>(), odd).prop_map(|(i, v)| Damage::Number(i, v)),
            1 => any::<usize>().prop_map(Damage::Cut),
            1 => (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Damage::Flip(i, b)),
        ]
    }

    /// Replaces the `i`-th number (mod their count) of `v`.
    fn set_number(v: &mut serde_json::Value, i: usize, with: serde_json::Value) {
        fn count(v: &serde_json::Value) -> usize {
            match v {
                serde_json::Value::Number(_) => 1,
                serde_json::Value::Array(a) => a.iter().map(count).sum(),
                serde_json::Value::Object(o) => o.values().map(count).sum(),
                _ => 0,
            }
        }
        fn walk(v: &mut serde_json::Value, i: &mut usize, with: &serde_json::Value) -> bool {
            match v {
                serde_json::Value::Number(_) => {
                    if *i == 0 {
                        *v = with.clone();
                        return true;
                    }
                    *i -= 1;
                    false
                }
                serde_json::Value::Array(a) => a.iter_mut().any(|x| walk(x, i, with)),
                serde_json::Value::Object(o) => o.values_mut().any(|x| walk(x, i, with)),
                _ => false,
            }
        }
        let n = count(v);
        if n > 0 {
            let mut i = i % n;
            walk(v, &mut i, &with);
        }
    }

    proptest! {
        #![proptest_config(cases("hostile_input::restore_survives_damaged_sessions"))]
        /// A session (of a simulated stream) with one to three damages:
        /// restore refuses it with `BadSession` or gives an engine that
        /// still reports soundly and keeps taking data.
        #[test]
        fn restore_survives_damaged_sessions(damages in proptest::collection::vec(damage(), 1..4)) {
            static SESSION: std::sync::OnceLock<String> = std::sync::OnceLock::new();
            let json = SESSION.get_or_init(|| {
                let mut e = Engine::default();
                e.feed(super::engine_chunking::stream(0));
                e.finish();
                e.session_json()
            });
            let mut text = json.clone();
            for d in &damages {
                match d {
                    Damage::Number(i, with) => {
                        if let Ok(mut v) = serde_json::from_str::<serde_json::Value>(&text) {
                            set_number(&mut v, *i, with.clone());
                            text = v.to_string();
                        }
                    }
                    Damage::Cut(i) => {
                        let mut at = i % (text.len() + 1);
                        while !text.is_char_boundary(at) {
                            at -= 1;
                        }
                        text.truncate(at);
                    }
                    Damage::Flip(i, b) => {
                        let mut bytes = text.into_bytes();
                        if !bytes.is_empty() {
                            let at = i % bytes.len();
                            bytes[at] = *b;
                        }
                        text = String::from_utf8_lossy(&bytes).into_owned();
                    }
                }
            }
            match Engine::restore(&text) {
                Err(err) => {
                    check::named(&err)?;
                    prop_assert_eq!(err.kind, ErrorKind::BadSession);
                }
                Ok(mut e) => {
                    check::engine(&e)?;
                    // What the page keeps of it: the bytes give the same session.
                    let bytes = e.session_bytes();
                    let back = Engine::restore_bytes(&bytes, *e.config()).map_err(|err| TestCaseError::fail(format!("its bytes do not restore: {err}")))?;
                    prop_assert_eq!(back.session_json(), e.session_json());
                    e.feed(&super::engine_chunking::stream(0)[..20_000]);
                    e.finish();
                    check::engine(&e)?;
                }
            }
        }
    }

    proptest! {
        #![proptest_config(cases("hostile_input::restore_survives_damaged_session_bytes"))]
        /// The bytes the page keeps (postcard), cut or with one to three
        /// bytes changed: refused with `BadSession`, or an engine that still
        /// reports soundly, keeps taking data and saves bytes that restore.
        #[test]
        fn restore_survives_damaged_session_bytes(damages in proptest::collection::vec((any::<bool>(), any::<usize>(), any::<u8>()), 1..4)) {
            static SESSION: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
            let clean = SESSION.get_or_init(|| {
                let mut e = Engine::default();
                e.feed(super::engine_chunking::stream(0));
                e.finish();
                e.session_bytes()
            });
            let mut bytes = clean.clone();
            for &(cut, i, b) in &damages {
                if cut {
                    bytes.truncate(i % (bytes.len() + 1));
                } else if !bytes.is_empty() {
                    let at = i % bytes.len();
                    bytes[at] = b;
                }
            }
            match Engine::restore_bytes(&bytes, rodcal::engine::EngineConfig::new()) {
                Err(err) => {
                    check::named(&err)?;
                    prop_assert_eq!(err.kind, ErrorKind::BadSession);
                }
                Ok(mut e) => {
                    check::engine(&e)?;
                    e.feed(&super::engine_chunking::stream(0)[..20_000]);
                    e.finish();
                    check::engine(&e)?;
                    let again = e.session_bytes();
                    let back = Engine::restore_bytes(&again, rodcal::engine::EngineConfig::new()).map_err(|err| TestCaseError::fail(format!("the next session does not restore: {err}")))?;
                    prop_assert_eq!(back.session_bytes(), again);
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------
// The solvers on any finite input.
// ---------------------------------------------------------------------------

mod solvers {
    use super::*;
    use rodcal::solve::{eq7, polar, wahba};
    use rodcal::solve::ellipsoid::{self, EllipsoidConfig, Model};

    /// A magnitude: ordinary, tiny, huge, the ends of f64.
    fn scale() -> impl Strategy<Value = f64> {
        prop_oneof![
            4 => Just(1.0),
            2 => Just(50.0),
            1 => Just(0.0),
            1 => Just(1e-30),
            1 => Just(1e30),
            1 => Just(1e-300),
            1 => Just(1e300),
            1 => Just(f64::MIN_POSITIVE),
            1 => Just(5e-324),
            1 => Just(f64::MAX),
        ]
    }

    /// Any finite f64: normal, subnormal or zero, either sign.
    fn finite() -> impl Strategy<Value = f64> {
        use proptest::num::f64::{NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
        POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO
    }

    fn vector() -> impl Strategy<Value = Vector3<f64>> {
        prop_oneof![
            4 => (proptest::array::uniform3(-1.0f64..1.0), scale()).prop_map(|(v, s)| Vector3::from(v) * s),
            1 => proptest::array::uniform3(finite()).prop_map(Vector3::from),
            1 => Just(Vector3::zeros()),
        ]
    }

    fn rotation() -> impl Strategy<Value = Matrix3<f64>> {
        (proptest::array::uniform3(-1.0f64..1.0), 0.0..std::f64::consts::PI)
            .prop_map(|(a, angle)| {
                let a = Vector3::from(a);
                let a = if a.norm() > 1e-6 { a.normalize() } else { Vector3::z() };
                Rotation3::from_scaled_axis(a * angle).into_inner()
            })
    }

    /// How the vectors of a set relate.
    #[derive(Debug, Clone, Copy)]
    pub enum Shape {
        /// Independent.
        Free,
        /// `r = R k` for one rotation.
        Rotated,
        /// All along one direction.
        Collinear,
        /// All in one plane (`r = R k`).
        Coplanar,
        /// The same pair repeated.
        Identical,
        /// All zero.
        Zero,
    }

    fn shape() -> impl Strategy<Value = Shape> {
        prop_oneof![
            Just(Shape::Free),
            Just(Shape::Rotated),
            Just(Shape::Collinear),
            Just(Shape::Coplanar),
            Just(Shape::Identical),
            Just(Shape::Zero),
        ]
    }

    /// `(shape, pairs (r, k))` with 0..=max pairs.
    fn pairs(max: usize) -> impl Strategy<Value = (Shape, Vec<(Vector3<f64>, Vector3<f64>)>)> {
        (0..=max)
            .prop_flat_map(|n| {
                (
                    shape(),
                    proptest::collection::vec(vector(), n),
                    proptest::collection::vec(vector(), n),
                    rotation(),
                )
            })
            .prop_map(|(shape, rs, ks, rot)| {
                let d = ks.first().copied().unwrap_or_else(Vector3::x);
                let e = rs.first().copied().unwrap_or_else(Vector3::y);
                let v = rs.iter().zip(&ks).map(|(r, k)| match shape {
                    Shape::Free => (*r, *k),
                    Shape::Rotated => (rot * k, *k),
                    Shape::Collinear => (e * r.x, d * k.x),
                    Shape::Coplanar => {
                        let k = Vector3::new(k.x, k.y, 0.0);
                        (rot * k, k)
                    }
                    Shape::Identical => (e, d),
                    Shape::Zero => (Vector3::zeros(), Vector3::zeros()),
                });
                (shape, v.collect())
            })
    }

    fn weight() -> impl Strategy<Value = f64> {
        prop_oneof![
            4 => Just(1.0),
            2 => 0.0f64..10.0,
            1 => Just(0.0),
            1 => Just(1e-30),
            1 => Just(1e30),
            1 => finite().prop_map(f64::abs),
        ]
    }

    /// Whether `ks` spread over three directions well enough for an exact
    /// recovery check (condition number of `Σ k k'` below 1e4).
    fn well_spread(ks: &[Vector3<f64>]) -> bool {
        let kk = ks.iter().fold(Matrix3::zeros(), |a, k| a + k * k.transpose());
        let e = kk.symmetric_eigenvalues();
        e.min() > 0.0 && e.max() / e.min() < 1e4 && e.iter().all(|v| v.is_finite())
    }

    fn degenerate(shape: Shape) -> bool {
        matches!(shape, Shape::Collinear | Shape::Identical | Shape::Zero)
    }

    proptest! {
        #![proptest_config(cases("solvers::wahba_proper_or_named_error"))]
        #[test]
        fn wahba_proper_or_named_error(
            (shape, pairs) in pairs(12),
            weights in proptest::collection::vec(weight(), 12),
        ) {
            let res = wahba::wahba(pairs.iter().zip(&weights).map(|((r, k), w)| (r, k, *w)));
            match res {
                Ok(fit) => {
                    check::proper(&fit.rotation, "wahba")?;
                    prop_assert!(fit.singular_values.iter().all(|v| v.is_finite()));
                    prop_assert!(fit.weighted_sse.is_finite() && fit.weighted_sse >= 0.0);
                    prop_assert!(fit.information.iter().all(|v| v.is_finite()));
                    prop_assert_eq!(fit.n, pairs.len());
                    prop_assert!(!degenerate(shape) && pairs.len() >= 2, "{:?} of {} pairs solved", shape, pairs.len());
                }
                Err(e) => check::named(&e)?,
            }
        }
    }

    proptest! {
        #![proptest_config(cases("solvers::wahba_recovers_a_known_rotation"))]
        /// Exact data `r = R k` at any one scale from 1e-30 to 1e30.
        #[test]
        fn wahba_recovers_a_known_rotation(
            ks in proptest::collection::vec(proptest::array::uniform3(-1.0f64..1.0), 3..12),
            rot in rotation(),
            scale in prop_oneof![Just(1.0), Just(50.0), Just(1e-30), Just(1e30)],
        ) {
            let ks: Vec<Vector3<f64>> = ks.into_iter().map(|k| Vector3::from(k) * scale).collect();
            prop_assume!(well_spread(&ks));
            let rs: Vec<Vector3<f64>> = ks.iter().map(|k| rot * k).collect();
            let fit = wahba::wahba(rs.iter().zip(&ks).map(|(r, k)| (r, k, 1.0)));
            prop_assert!(fit.is_ok(), "{:?}", fit);
            let fit = fit.expect("checked");
            check::proper(&fit.rotation, "wahba")?;
            let err = rodcal::solve::angle_between_deg(&fit.rotation, &rot);
            prop_assert!(err < 1e-6, "{}° off", err);
        }
    }

    proptest! {
        #![proptest_config(cases("solvers::rotation_from_any_b"))]
        /// `rotation_from_b` (also used on the gyroscope sums) for any finite `B`.
        #[test]
        fn rotation_from_any_b(rows in proptest::array::uniform3(vector())) {
            let b = Matrix3::from_rows(&[rows[0].transpose(), rows[1].transpose(), rows[2].transpose()]);
            match wahba::rotation_from_b(&b) {
                Ok(r) => check::proper(&r, "rotation_from_b")?,
                Err(e) => check::named(&e)?,
            }
        }
    }

    proptest! {
        #![proptest_config(cases("solvers::eq7_finite_or_named_error"))]
        #[test]
        fn eq7_finite_or_named_error((shape, pairs) in pairs(12)) {
            let (xr, xk): (Vec<_>, Vec<_>) = pairs.iter().copied().unzip();
            match eq7::eq7(&xr, &xk) {
                Ok(ls) => {
                    prop_assert!(ls.matrix.iter().all(|v| v.is_finite()), "matrix {}", ls.matrix);
                    prop_assert!(ls.det.is_finite(), "det {}", ls.det);
                    prop_assert!(ls.orthogonality_error.is_finite(), "R'R − I {}", ls.orthogonality_error);
                    prop_assert!(ls.condition.is_finite() && ls.condition < eq7::MAX_CONDITION);
                    prop_assert!(!degenerate(shape) && !matches!(shape, Shape::Coplanar) && pairs.len() >= 3,
                        "{:?} of {} pairs solved", shape, pairs.len());
                    let det = ls.matrix.determinant();
                    prop_assert!((ls.det - det).abs() <= 1e-9 * det.abs().max(1.0));
                }
                Err(e) => {
                    check::named(&e)?;
                    if degenerate(shape) || matches!(shape, Shape::Coplanar) || pairs.len() < 3 {
                        prop_assert!(matches!(e.kind, ErrorKind::Singular | ErrorKind::TooFewVectors | ErrorKind::NotFinite), "{:?}", e);
                    }
                }
            }
        }
    }

    proptest! {
        #![proptest_config(cases("solvers::eq7_recovers_a_known_matrix"))]
        /// Exact data `r = A k` for a rotation times a gain at one scale: eq. 7
        /// returns `A`, with det and `‖A'A − I‖` to match.
        #[test]
        fn eq7_recovers_a_known_matrix(
            ks in proptest::collection::vec(proptest::array::uniform3(-1.0f64..1.0), 3..14),
            rot in rotation(),
            gain in proptest::array::uniform3(0.8f64..1.2),
            scale in prop_oneof![Just(1.0), Just(50.0), Just(1e-30), Just(1e30)],
        ) {
            let ks: Vec<Vector3<f64>> = ks.into_iter().map(|k| Vector3::from(k) * scale).collect();
            prop_assume!(well_spread(&ks));
            let a = rot * Matrix3::from_diagonal(&Vector3::from(gain));
            let rs: Vec<Vector3<f64>> = ks.iter().map(|k| a * k).collect();
            let ls = eq7::eq7(&rs, &ks);
            prop_assert!(ls.is_ok(), "{:?}", ls);
            let ls = ls.expect("checked");
            prop_assert!((ls.matrix - a).norm() < 1e-8, "{} vs {}", ls.matrix, a);
            prop_assert!((ls.det - gain.iter().product::<f64>()).abs() < 1e-8);
            prop_assert!((ls.orthogonality_error - rodcal::solve::orthogonality_error(&a)).abs() < 1e-8);
        }
    }

    proptest! {
        #![proptest_config(cases("solvers::polar_of_any_finite_matrix"))]
        /// `A = Q P` for any finite `A`: `Q` orthogonal (a rotation when
        /// `proper`), `P` symmetric, both finite, `Q P = A`.
        #[test]
        fn polar_of_any_finite_matrix(rows in proptest::array::uniform3(vector()), rot in rotation()) {
            let a = rot * Matrix3::from_rows(&[rows[0].transpose(), rows[1].transpose(), rows[2].transpose()]);
            prop_assume!(a.iter().all(|v| v.is_finite()));
            match polar::polar(&a) {
                Ok(p) => {
                    if p.proper {
                        check::proper(&p.rotation, "polar rotation")?;
                    } else {
                        check::orthogonal(&p.rotation, "polar orthogonal factor")?;
                    }
                    prop_assert!(p.stretch.iter().all(|v| v.is_finite()), "stretch {}", p.stretch);
                    // Subnormal matrices have no relative precision left: allow one ulp of the normal range.
                    let n = a.amax() + f64::MIN_POSITIVE;
                    prop_assert!((p.stretch - p.stretch.transpose()).amax() <= 1e-9 * n, "stretch not symmetric");
                    // nalgebra's 3×3 SVD goes through A'A, so a near-singular A
                    // is rebuilt only to about 1e-8 of its size.
                    prop_assert!((p.rotation * p.stretch - a).amax() <= 1e-6 * n, "Q P ≠ A: {} vs {}", p.rotation * p.stretch, a);
                }
                Err(e) => {
                    check::named(&e)?;
                    prop_assert!(a.amax() == 0.0 || a.amax() > 1e300 || a.amax() < 1e-300, "{:?} for {}", e, a);
                }
            }
        }
    }

    /// Point sets for the ellipsoid fit.
    fn points() -> impl Strategy<Value = Vec<Vector3<f64>>> {
        (
            0usize..40,
            prop_oneof![Just(0u8), Just(1), Just(2), Just(3), Just(4), Just(5)],
            proptest::collection::vec(vector(), 40),
            proptest::collection::vec(proptest::array::uniform3(-1.0f64..1.0), 40),
            vector(),
            prop_oneof![Just(1.0), Just(50.0), Just(1e-30), Just(1e30), Just(1e300), Just(0.0)],
            proptest::array::uniform3(0.5f64..1.5),
        )
            .prop_map(|(n, kind, free, dirs, offset, radius, gains)| {
                let g = Matrix3::from_diagonal(&Vector3::from(gains));
                let on_surface = |d: &[f64; 3]| {
                    let u = Vector3::from(*d);
                    let u = if u.norm() > 1e-6 { u.normalize() } else { Vector3::x() };
                    g * u * radius + offset
                };
                (0..n)
                    .map(|i| match kind {
                        0 => free[i],
                        1 => on_surface(&dirs[i]),
                        2 => on_surface(&[dirs[i][0], dirs[i][1], 0.0]),
                        3 => free[0] * dirs[i][0],
                        4 => free[0],
                        _ => Vector3::zeros(),
                    })
                    .collect()
            })
    }

    proptest! {
        #![proptest_config(cases("solvers::ellipsoid_fit_finite_or_named_error"))]
        /// Random, ellipsoid-surface, coplanar, collinear, identical and zero
        /// point sets at any scale, any model, with or without weights.
        #[test]
        fn ellipsoid_fit_finite_or_named_error(
            pts in points(),
            model in prop_oneof![Just(Model::Ellipsoid), Just(Model::Diagonal), Just(Model::Sphere)],
            weights in proptest::option::of(proptest::collection::vec(weight(), 40)),
        ) {
            let w = weights.as_ref().map(|w| &w[..pts.len()]);
            match ellipsoid::fit(&pts, w, model, &EllipsoidConfig::default()) {
                Ok(f) => {
                    prop_assert!(f.offset.iter().all(|v| v.is_finite()), "offset {}", f.offset);
                    prop_assert!(f.w.iter().all(|v| v.is_finite()), "W {}", f.w);
                    prop_assert!(f.radius.is_finite() && f.radius > 0.0, "radius {}", f.radius);
                    prop_assert!(f.residual_rms.is_finite(), "residual {}", f.residual_rms);
                    prop_assert!(f.offset_sigma.iter().all(|v| v.is_finite()), "offset sigma {}", f.offset_sigma);
                    prop_assert!(f.shape_sigma.is_finite(), "shape sigma {}", f.shape_sigma);
                    prop_assert_eq!(f.inliers.len(), pts.len());
                    prop_assert!(f.model >= model);
                    prop_assert!((f.w - f.w.transpose()).amax() <= 1e-9 * f.w.amax());
                    let q = ellipsoid::quality(&f, &pts);
                    prop_assert!(
                        [q.spread_pct, q.wobble_pct, q.fit_error_pct, q.raw_spread_pct].iter().all(|v| v.is_finite()),
                        "quality {:?}", q
                    );
                }
                Err(e) => check::named(&e)?,
            }
        }
    }
}

// ---------------------------------------------------------------------------
// The whole report on pose tables of any finite vectors.
// ---------------------------------------------------------------------------

mod pose_tables {
    use super::*;

    /// How the table's vectors relate across sensors.
    #[derive(Debug, Clone, Copy)]
    enum Kind {
        /// A rigid rod: every sensor sees the same field and gravity, turned
        /// by its mounting, with its own offsets, gains and noise.
        Rigid,
        /// Independent vectors.
        Free,
        /// The rod never turned: every pose the same.
        Identical,
        /// All poses turned about one axis only.
        YawOnly,
    }

    #[derive(Debug, Clone)]
    struct Table {
        kind: Kind,
        poses: usize,
        /// Sensors in the table (a missing one has no rows).
        present: [bool; MAX_SENSORS],
        /// Per sensor: a scale of all its values (1, 1e-30, 1e30, 1e300, 0).
        scale: [f64; MAX_SENSORS],
        /// Per pose: a rotation seed.
        turns: Vec<[f64; 4]>,
        /// Per sensor: mounting, offsets and gains seed.
        mount: Vec<[f64; 9]>,
        /// Vectors for `Free`.
        free: Vec<[f64; 6]>,
        /// Rows dropped (pose, sensor) and vectors left empty.
        holes: Vec<(usize, usize, u8)>,
    }

    fn table() -> impl Strategy<Value = Table> {
        (
            prop_oneof![
                4 => Just(Kind::Rigid),
                2 => Just(Kind::Free),
                1 => Just(Kind::Identical),
                1 => Just(Kind::YawOnly),
            ],
            0usize..18,
            proptest::array::uniform6(prop_oneof![5 => Just(true), 1 => Just(false)]),
            proptest::array::uniform6(prop_oneof![
                12 => Just(1.0),
                1 => Just(1e-30),
                1 => Just(1e30),
                1 => Just(1e300),
                1 => Just(0.0),
                1 => Just(f64::MAX),
            ]),
            proptest::collection::vec(proptest::array::uniform4(-1.0f64..1.0), 18),
            proptest::collection::vec(proptest::array::uniform9(-1.0f64..1.0), MAX_SENSORS),
            proptest::collection::vec(proptest::array::uniform6(-60.0f64..60.0), 18 * MAX_SENSORS),
            proptest::collection::vec((0usize..18, 0usize..MAX_SENSORS, 0u8..3), 0..6),
        )
            .prop_map(|(kind, poses, present, scale, turns, mount, free, holes)| Table {
                kind,
                poses,
                present,
                scale,
                turns,
                mount,
                free,
                holes,
            })
    }

    fn quat(q: [f64; 4]) -> Matrix3<f64> {
        let v = nalgebra::Vector4::from(q);
        let v = if v.norm() < 1e-3 { nalgebra::Vector4::new(1.0, 0.0, 0.0, 0.0) } else { v.normalize() };
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[0], v[1], v[2], v[3]))
            .to_rotation_matrix()
            .into_inner()
    }

    impl Table {
        fn text(&self) -> String {
            let field = Vector3::new(20.0, 0.0, -44.0);
            let gravity = Vector3::new(0.0, 0.0, 9.81);
            let mut s = String::from("pose,sensor,mx,my,mz,ax,ay,az\n");
            for p in 0..self.poses {
                let turn = match self.kind {
                    Kind::Identical => quat(self.turns[0]),
                    Kind::YawOnly => Rotation3::from_scaled_axis(Vector3::z() * (self.turns[p][0] * 3.0)).into_inner(),
                    _ => quat(self.turns[p]),
                };
                for k in 0..MAX_SENSORS {
                    if !self.present[k] {
                        continue;
                    }
                    let hole = self.holes.iter().find(|(hp, hk, _)| *hp == p && *hk == k).map(|h| h.2);
                    if hole == Some(0) {
                        continue;
                    }
                    let m = &self.mount[k];
                    let mount = Rotation3::from_scaled_axis(Vector3::new(m[0], m[1], m[2]) * 0.2).into_inner();
                    let gain = Matrix3::from_diagonal(&Vector3::new(1.0 + 0.05 * m[3], 1.0 + 0.05 * m[4], 1.0 + 0.05 * m[5]));
                    let offset = Vector3::new(m[6], m[7], m[8]) * 15.0;
                    let (mag, acc) = match self.kind {
                        Kind::Free => {
                            let f = &self.free[p * MAX_SENSORS + k];
                            (Vector3::new(f[0], f[1], f[2]), Vector3::new(f[3], f[4], f[5]) / 6.0)
                        }
                        _ => {
                            let mag = gain * mount.transpose() * turn.transpose() * field + offset;
                            let acc = mount.transpose() * turn.transpose() * gravity + offset * 0.01;
                            (mag, acc)
                        }
                    };
                    // Scaled from a unit size, so even f64::MAX stays finite.
                    let sc = |x: Vector3<f64>| if self.scale[k] == 1.0 { x } else { x / 100.0 * self.scale[k] };
                    let (mag, acc) = (sc(mag), sc(acc));
                    let v = |x: &Vector3<f64>, empty: bool| {
                        if empty {
                            ",,".to_string()
                        } else {
                            format!("{:e},{:e},{:e}", x.x, x.y, x.z)
                        }
                    };
                    s += &format!("{},{k},{},{}\n", p + 1, v(&mag, hole == Some(1)), v(&acc, hole == Some(2)));
                }
            }
            s
        }
    }

    proptest! {
        #![proptest_config(cases("pose_tables::reports_proper_and_finite"))]
        /// Tables of 0 to 17 poses (none, one, two, identical, yaw-only,
        /// rigid or independent), sensors missing or at scales 1e-30..f64::MAX,
        /// rows and vectors left out: every report, for every reference.
        #[test]
        fn reports_proper_and_finite(t in table()) {
            let text = t.text();
            let mut e = Engine::default();
            e.feed(text.as_bytes());
            e.finish();
            prop_assert_eq!(e.stats().rejected_lines, 0, "{}", text);
            check::engine(&e)?;
            // A rigid rod at ordinary scale with all directions finds a rotation per sensor.
            if matches!(t.kind, Kind::Rigid) && t.poses >= 6 && t.holes.is_empty() && t.scale.iter().all(|&s| s == 1.0) && t.present[0] {
                let r = e.report(0);
                prop_assert!(r.is_ok(), "{:?}", r.as_ref().err());
                let r = r.expect("checked");
                for s in &r.sensors {
                    prop_assert!(s.rotation.is_some(), "sensor {} has no rotation: {:?}", s.sensor, r.warnings);
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------
// The bugs these properties found, each pinned by the input that showed it
// (docs/reliability.md lists them with their fixes).
// ---------------------------------------------------------------------------

mod regressions {
    use super::*;
    use rodcal::solve::{eq7, polar};

    fn ok(r: Result<(), TestCaseError>) {
        if let Err(e) = r {
            panic!("{e}");
        }
    }

    /// Long-form lines of six still sensors for `cycles` cycles at 50 Hz, then
    /// a turn; `edit(cycle, sensor, fields)` may change any line.
    fn still_stream(cycles: usize, edit: impl Fn(usize, usize, &mut [String; 11])) -> Vec<u8> {
        let mut s = format!("{}\n", rodcal::protocol::V1_HEADER);
        for c in 0..cycles {
            for k in 0..MAX_SENSORS {
                let j = ((c * 7 + k * 3) % 11) as f64 * 0.01;
                let mut f: [String; 11] = [
                    format!("{}", c * 20),
                    k.to_string(),
                    format!("{}", 0.1 + j),
                    format!("{}", -0.2 - j),
                    format!("{}", 9.8 + j),
                    format!("{}", 0.1 * j),
                    "0.02".into(),
                    "-0.01".into(),
                    format!("{}", 20.0 + j),
                    format!("{}", 1.0 - j),
                    format!("{}", -44.0 + j),
                ];
                edit(c, k, &mut f);
                s += &f.join(",");
                s.push('\n');
            }
        }
        s.into_bytes()
    }

    fn engine(bytes: &[u8]) -> Engine {
        crate::common::feed_all(&[bytes])
    }

    /// polar.rs: the SVD of a matrix of entries near 1e282 gave NaN factors.
    #[test]
    fn polar_of_a_huge_matrix_is_finite() {
        let a = Matrix3::new(0.0, 0.0, 0.0, 7.848565808811338e281, 0.0, 0.0, 0.0, 0.0, 0.0);
        let p = polar::polar(&a).expect("decomposes");
        ok(check::orthogonal(&p.rotation, "polar"));
        assert!(p.stretch.iter().all(|v| v.is_finite()));
    }

    /// wahba.rs: the singular values of `B` (entries near 1e300, finite)
    /// were computed unscaled and overflowed to ∞.
    #[test]
    fn wahba_of_huge_vectors_is_finite() {
        let (a, b) = (Vector3::new(1e150, 0.0, 0.0), Vector3::new(0.0, 1e150, 0.0));
        let pairs = [(a, a), (b, b)];
        let fit = rodcal::solve::wahba::wahba(pairs.iter().map(|(r, k)| (r, k, 1.0))).expect("solves");
        assert!(fit.singular_values.iter().all(|v| v.is_finite()), "{:?}", fit.singular_values);
        ok(check::proper(&fit.rotation, "wahba"));
    }

    /// wahba.rs: three identical pairs of subnormal vectors gave a "solved"
    /// (arbitrary) rotation: rounding in the subnormal sums looked like spread.
    #[test]
    fn wahba_of_subnormal_identical_pairs_is_an_error() {
        let r = Vector3::new(0.0, -9.64002754279768e-309, 1.6524315609211733e-308);
        let k = Vector3::new(0.0, 6.540980897667847e-301, 7.958328938166947e-301);
        let w = [5.712870309864606e285, 1.0, 1.0];
        let e = rodcal::solve::wahba::wahba(w.iter().map(|w| (&r, &k, *w))).expect_err("identical pairs");
        assert_eq!(e.kind, ErrorKind::Degenerate);
    }

    /// eq7.rs: a finite eq. 7 matrix of huge entries had det = ∞.
    #[test]
    fn eq7_of_huge_vectors_is_finite_or_an_error() {
        let z = Vector3::zeros();
        let xr = [z, z, z, z, Vector3::new(0.0, 0.0, -5.2200305979894186e299)];
        let xk = [z, Vector3::new(0.0, 0.0, -0.8286728542598677), Vector3::new(0.2979554475047183, 0.0, 0.0), z, Vector3::new(0.0, -0.06604007871536405, 0.0)];
        match eq7::eq7(&xr, &xk) {
            Ok(ls) => assert!(ls.det.is_finite() && ls.orthogonality_error.is_finite(), "{ls:?}"),
            Err(e) => assert_eq!(e.kind, ErrorKind::NotFinite),
        }
    }

    /// Cargo.toml (serde_json float_roundtrip): a restored session's poses
    /// differed from the saved ones in the last bit.
    #[test]
    fn a_session_restores_bit_for_bit() {
        let e = engine(super::engine_chunking::stream(0));
        let back = Engine::restore(&e.session_json()).expect("restores");
        assert_eq!(back.poses(), e.poses());
    }

    /// pose.rs: one reading of 1e300 in a still run made the pose's standard
    /// deviation infinite, and the session would not restore (it was lost).
    #[test]
    fn one_absurd_reading_does_not_lose_the_session() {
        let e = engine(&still_stream(80, |c, k, f| {
            if c == 40 && k == 2 {
                f[8] = "1e300".into();
            }
        }));
        assert_eq!(e.poses().len(), 1);
        ok(check::engine(&e));
    }

    /// motion.rs: a gyroscope rate of 1e300 while turning made the pair sums
    /// infinite, with the same loss of the session.
    #[test]
    fn one_absurd_rate_does_not_lose_the_session() {
        let e = engine(&still_stream(80, |c, k, f| {
            if c >= 60 {
                f[5] = if c == 70 && k == 1 { "1e300".into() } else { "40".into() };
            }
        }));
        ok(check::engine(&e));
    }

    /// engine.rs: the live view's |m| of a 1e200 µT reading was ∞.
    #[test]
    fn live_view_of_a_huge_reading_is_finite() {
        let e = engine(&still_stream(3, |_, _, f| f[8] = "1e200".into()));
        let live = e.live();
        assert!(live.sensors[0].field_ut.is_some_and(f64::is_finite), "{:?}", live.sensors[0]);
        ok(check::all_finite(&live, "live"));
    }

    /// analysis.rs: an uninvertible information matrix gave `uncertainty_deg: ∞`
    /// (written as null) for a sensor whose values are scaled by 1e-30.
    #[test]
    fn uncertainty_is_finite_at_extreme_scales() {
        let mut s = String::from("pose,sensor,mx,my,mz,ax,ay,az\n");
        let m = [[20.0, 0.0, -44.0], [-20.0, 30.0, 10.0], [5.0, -40.0, 20.0]];
        let a = [[0.0, 0.0, 9.81], [9.81, 0.0, 0.0], [0.0, 9.81, 0.0]];
        for p in 0..3 {
            for (k, scale) in [1.0, 1e-30, 1.0, 1e30].into_iter().enumerate() {
                let v = |x: &[f64; 3]| format!("{:e},{:e},{:e}", x[0] * scale, x[1] * scale, x[2] * scale);
                s += &format!("{},{k},{},{}\n", p + 1, v(&m[p]), v(&a[p]));
            }
        }
        ok(check::engine(&engine(s.as_bytes())));
    }

    /// motion.rs: a session saying `max_voxels: 0` made the next sample spin
    /// forever (or, with 1, double the voxel to ∞ and lose the session).
    #[test]
    fn a_session_with_no_room_for_voxels_keeps_working() {
        fn set(v: &mut serde_json::Value, n: u64) -> usize {
            match v {
                serde_json::Value::Object(o) => {
                    let here = usize::from(o.get_mut("max_voxels").map(|x| *x = n.into()).is_some());
                    here + o.values_mut().map(|x| set(x, n)).sum::<usize>()
                }
                serde_json::Value::Array(a) => a.iter_mut().map(|x| set(x, n)).sum(),
                _ => 0,
            }
        }
        let json = engine(super::engine_chunking::stream(0)).session_json();
        for n in [0, 1] {
            let mut v: serde_json::Value = serde_json::from_str(&json).expect("session JSON");
            assert!(set(&mut v, n) > 2 * MAX_SENSORS, "the session holds no max_voxels fields");
            let mut e = Engine::restore(&v.to_string()).expect("restores");
            e.feed(&super::engine_chunking::stream(0)[..20_000]);
            e.finish();
            ok(check::engine(&e));
        }
    }
}

// ---------------------------------------------------------------------------
// The counts docs/reliability.md states are the ones run here.
// ---------------------------------------------------------------------------

mod counts {
    use super::*;

    fn doc() -> String {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/reliability.md");
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    /// Rows `| \`name\` | cases | ...` of the table under the heading `heading`.
    pub fn table_rows(doc: &str, heading: &str) -> Vec<Vec<String>> {
        let mut rows = Vec::new();
        let mut inside = false;
        for line in doc.lines() {
            if line.starts_with('#') {
                inside = line.trim_start_matches('#').trim() == heading;
                continue;
            }
            let l = line.trim();
            if inside && l.starts_with('|') && !l.starts_with("| ---") && !l.starts_with("|---") {
                let cells: Vec<String> = l.trim_matches('|').split('|').map(|c| c.trim().trim_matches('`').to_string()).collect();
                rows.push(cells);
            }
        }
        rows
    }

    #[test]
    fn the_doc_states_these_cases() {
        let rows = table_rows(&doc(), "Property tests");
        let stated: Vec<(String, u32)> = rows
            .iter()
            .skip(1) // the header row
            .map(|r| (r[0].clone(), r.get(1).and_then(|c| c.parse().ok()).unwrap_or(u32::MAX)))
            .collect();
        let here: Vec<(String, u32)> = CASES.iter().map(|(n, c)| (n.to_string(), *c)).collect();
        assert_eq!(stated, here, "docs/reliability.md 'Property tests' table differs from CASES in tests/properties.rs");
        let total: u32 = CASES.iter().map(|c| c.1).sum();
        let claim = format!("{total} cases in all");
        assert!(doc().contains(&claim), "docs/reliability.md should say '{claim}'");
        println!("{} property tests, {total} cases in all (as docs/reliability.md states)", CASES.len());
        let flat = doc().split_whitespace().collect::<Vec<_>>().join(" ");
        for claim in [
            format!("{} kinds of line fault", hostile_input::FAULTS.len()),
            format!("The {} sensor states", hostile_input::SENSOR_STATES),
        ] {
            assert!(flat.contains(&claim), "docs/reliability.md should say '{claim}'");
        }
    }

    #[test]
    fn every_row_is_one_test() {
        let src = include_str!("properties.rs");
        for (name, _) in CASES {
            let (module, test) = name.split_once("::").expect("module::test");
            let uses = src.matches(&format!("cases(\"{name}\")")).count();
            assert_eq!(uses, 1, "{name} should configure exactly one proptest");
            assert!(src.contains(&format!("mod {module} {{")), "no module {module}");
            assert!(src.contains(&format!("fn {test}(")), "no test {test}");
        }
        let configured = src.matches("proptest_config(cases(\"").count();
        assert_eq!(configured, CASES.len(), "a proptest is not listed in CASES");
    }
}

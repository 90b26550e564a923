//! Property tests of the parser: any split of the bytes gives the same
//! records; the fast paths agree with `str::parse` and with the general path;
//! written lines read back (proptest is a native-only dev-dependency).

use super::fast::scan_number;
use super::number::parse_f64;
use super::tests::{parse_chunks, split_at_points};
use super::*;
use proptest::prelude::*;

fn piece() -> impl Strategy<Value = Vec<u8>> {
    let text = |s: &'static str| Just(s.as_bytes().to_vec());
    prop_oneof![
        text("1230,2,0.1234,-9.8012,0.0312,0.012,-0.034,0.001,20.123,-3.456,44.010"),
        text(" 1 , 0 ,1,2,3,4,5,6,7,8,9"),
        text("1,3,,,,4,5,6,,,"),
        text("t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz"),
        text("t_ms,sensor,mx,my,mz"),
        text("t_ms,mx0,my0,mz0,mx5,my5,mz5"),
        text("pose,sensor,mx,my,mz,ax,ay,az"),
        text("1,2,3,4,5,6,7"),
        text("3,1,1e3,2,3,4,5,6"),
        text("Raw:8192,0,0,16,0,0,100,200,300"),
        text("Uni:9.81,0,0,0.1,0,0,10,20,30"),
        text("Cal1:1,2,3"),
        text("# comment µT"),
        text("nan,0,1,2,3,4,5,6,7,8,9"),
        text("1,7,1,2,3,4,5,6,7,8,9"),
        text("bogus header"),
        text("1\t0\t1\t2\t3\t4\t5\t6\t7\t8\t9"),
        text("\u{feff}"),
        text(""),
        text("\r"),
        text("\n"),
        text("\r\n"),
        proptest::collection::vec(any::<u8>(), 0..12),
        proptest::collection::vec(prop_oneof![Just(b'1'), Just(b','), Just(b'.'), Just(b'-')], 0..100),
    ]
}

fn stream() -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(
        (piece(), prop_oneof![Just(&b"\n"[..]), Just(&b"\r\n"[..]), Just(&b""[..]), Just(&b"\r"[..])]),
        0..40,
    )
    .prop_map(|parts| {
        let mut v = Vec::new();
        for (p, end) in parts {
            v.extend_from_slice(&p);
            v.extend_from_slice(end);
        }
        v
    })
}

/// The general path alone: every line handed to `State::line`, as the
/// parser did before it had a fast path.
fn run_general(cfg: ParserConfig, bytes: &[u8]) -> (Vec<Record>, ParseStats, Option<Format>) {
    let mut p = Parser::new(cfg);
    let mut out = Vec::new();
    let mut rest = bytes;
    while let Some(nl) = find_newline(rest) {
        p.st.line(&rest[..nl], cfg.max_line_bytes, &mut out);
        rest = &rest[nl + 1..];
    }
    if !rest.is_empty() {
        p.st.line(rest, cfg.max_line_bytes, &mut out);
    }
    p.st.stats.bytes = bytes.len() as u64;
    (out, p.stats().clone(), p.format())
}

/// A field of a data line: mostly numbers of every form, some not.
fn field() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => "-?[0-9]{1,4}(\\.[0-9]{0,4})?",
        2 => "[-+]?[0-9]{0,22}(\\.[0-9]{0,24})?",
        1 => "[-+]?[0-9]{1,3}(\\.[0-9]{0,3})?[eE][-+]?[0-9]{1,3}",
        1 => any::<f64>().prop_map(|x| format!("{x}")),
        1 => (any::<f64>(), 0usize..25).prop_map(|(x, d)| format!("{x:.d$}")),
        1 => prop_oneof![
            Just(String::new()), Just("-".to_string()), Just(".".to_string()), Just("nan".to_string()),
            Just("-inf".to_string()), Just("1e999".to_string()), Just(" 1".to_string()), Just("2 ".to_string()),
            Just("1.2.3".to_string()), Just("--1".to_string()), Just("x".to_string()), Just("\t".to_string()),
            Just("\u{18}".to_string()), Just("#".to_string()), Just("\r".to_string()), Just("0x1".to_string()),
        ],
    ]
}

/// A sensor field: mostly a valid id.
fn sensor_field() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => (0u8..6).prop_map(|k| k.to_string()),
        1 => prop_oneof![Just("6".to_string()), Just("-1".to_string()), Just("2.0".to_string()),
            Just("2.5".to_string()), Just("-0".to_string()), Just("1e0".to_string()), Just(String::new())],
    ]
}

/// A data line of about `n` fields (the second one a sensor id).
fn data_line(n: usize) -> impl Strategy<Value = String> {
    (proptest::collection::vec(field(), n - 2..n + 2), sensor_field(), any::<bool>()).prop_map(
        |(mut fields, sensor, with_sensor)| {
            if with_sensor && fields.len() > 1 {
                fields[1] = sensor;
            }
            fields.join(",")
        },
    )
}

fn data_stream() -> impl Strategy<Value = Vec<u8>> {
    let header = prop_oneof![
        Just(String::new()),
        Just(V1_HEADER.to_string() + "\n"),
        Just("t_ms,sensor,mx,my,mz,extra\n".to_string()),
        Just("t_ms,mx0,my0,mz0,ax3,ay3,az3,mx3,my3,mz3\n".to_string()),
        Just("pose,sensor,mx,my,mz,ax,ay,az\n".to_string()),
    ];
    let line = prop_oneof![8 => data_line(11), 2 => data_line(6), 2 => data_line(10), 1 => data_line(55)];
    let end = prop_oneof![6 => Just("\n"), 2 => Just("\r\n"), 1 => Just("\r"), 1 => Just("")];
    (header, proptest::collection::vec((line, end), 0..30)).prop_map(|(h, lines)| {
        let mut v = h.into_bytes();
        for (l, e) in lines {
            v.extend_from_slice(l.as_bytes());
            v.extend_from_slice(e.as_bytes());
        }
        v
    })
}

fn cfg_strategy() -> impl Strategy<Value = ParserConfig> {
    prop_oneof![Just(4096usize), Just(64), Just(20), Just(0)]
        .prop_map(|max| ParserConfig { max_line_bytes: max, synth_period_ms: 10.0 })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn any_split_gives_the_same_result(
        bytes in stream(),
        points in proptest::collection::vec(any::<usize>(), 0..12),
        cfg in cfg_strategy(),
    ) {
        let whole = parse_chunks(cfg, &[&bytes]);
        let split = parse_chunks(cfg, &split_at_points(&bytes, &points));
        prop_assert_eq!(&whole, &split);
        let singles: Vec<&[u8]> = bytes.chunks(1).collect();
        prop_assert_eq!(&whole, &parse_chunks(cfg, &singles));
        let st = &whole.1;
        prop_assert_eq!(st.rejected_lines, st.rejected_by_reason.values().sum::<u64>());
        prop_assert_eq!(st.bytes, bytes.len() as u64);
        prop_assert_eq!(st.records, whole.0.len() as u64);
        let n_samples = whole.0.iter().filter(|r| matches!(r, Record::Sample(_))).count() as u64;
        prop_assert_eq!(st.samples_per_sensor.iter().sum::<u64>(), n_samples);
        let newlines = bytes.iter().filter(|&&b| b == b'\n').count() as u64;
        let tail = u64::from(!bytes.is_empty() && bytes.last() != Some(&b'\n'));
        prop_assert_eq!(st.lines, newlines + tail);
    }

    #[test]
    fn arbitrary_bytes_never_panic(
        bytes in any::<Vec<u8>>(),
        points in proptest::collection::vec(any::<usize>(), 0..6),
        cfg in cfg_strategy(),
    ) {
        let whole = parse_chunks(cfg, &[&bytes]);
        let split = parse_chunks(cfg, &split_at_points(&bytes, &points));
        prop_assert_eq!(&whole, &split);
        prop_assert_eq!(whole.1.rejected_lines, whole.1.rejected_by_reason.values().sum::<u64>());
    }

    #[test]
    fn fast_path_equals_str_parse(s in "[-+]?[0-9]{0,25}(\\.[0-9]{0,25})?") {
        let want = s.parse::<f64>().ok().map(f64::to_bits);
        prop_assert_eq!(parse_f64(s.as_bytes()).map(f64::to_bits), want);
    }

    #[test]
    fn fast_path_equals_str_parse_on_random_values(x in any::<f64>(), decimals in 0usize..20) {
        let s = format!("{x:.decimals$}");
        let want = s.parse::<f64>().ok().map(f64::to_bits);
        prop_assert_eq!(parse_f64(s.as_bytes()).map(f64::to_bits), want);
    }

    #[test]
    fn fast_path_agrees_with_the_general_path(
        bytes in data_stream(),
        points in proptest::collection::vec(any::<usize>(), 0..6),
        cfg in prop_oneof![Just(4096usize), Just(64), Just(30)]
            .prop_map(|max| ParserConfig { max_line_bytes: max, synth_period_ms: 10.0 }),
    ) {
        let general = run_general(cfg, &bytes);
        let whole = parse_chunks(cfg, &[&bytes]);
        prop_assert_eq!(&whole, &general);
        prop_assert_eq!(&parse_chunks(cfg, &split_at_points(&bytes, &points)), &general);
        // Bit for bit, -0 included (PartialEq on f64 says 0 == -0).
        let bits = |r: &Vec<Record>| -> Vec<u64> {
            r.iter().flat_map(|r| match r {
                Record::Sample(s) => {
                    let mut v = vec![s.t_ms.to_bits()];
                    for x in [s.acc, s.gyro, s.mag].iter().flatten() {
                        v.extend(x.map(f64::to_bits));
                    }
                    v
                }
                Record::PoseRow(p) => [p.mag, p.acc].iter().flatten().flat_map(|x| x.map(f64::to_bits)).collect(),
            }).collect()
        };
        prop_assert_eq!(bits(&whole.0), bits(&general.0));
    }

    #[test]
    fn scan_number_equals_str_parse(s in "-?[0-9]{0,25}(\\.[0-9]{0,25})?") {
        if let (end, Some(x)) = scan_number(s.as_bytes(), 0) {
            prop_assert_eq!(end, s.len());
            prop_assert_eq!(Some(x.to_bits()), s.parse::<f64>().ok().map(f64::to_bits), "{}", s);
        }
    }

    #[test]
    fn scan_number_equals_str_parse_on_random_values(x in any::<f64>(), decimals in 0usize..25) {
        for s in [format!("{x:.decimals$}"), format!("{x}")] {
            let (end, got) = scan_number(s.as_bytes(), 0);
            if let Some(got) = got.filter(|_| end == s.len()) {
                prop_assert_eq!(Some(got.to_bits()), s.parse::<f64>().ok().map(f64::to_bits), "{}", s);
            }
        }
    }

    #[test]
    fn write_sample_line_round_trips(
        t in any::<f64>(), sensor in 0u8..6,
        v in proptest::array::uniform9(any::<f64>()),
        present in proptest::array::uniform3(any::<bool>()),
    ) {
        let fin = |x: f64| if x.is_finite() { x } else { 1.0 };
        let vec3 = |i: usize| present[i].then(|| [fin(v[3 * i]), fin(v[3 * i + 1]), fin(v[3 * i + 2])]);
        let s = Sample { t_ms: fin(t), sensor, acc: vec3(0), gyro: vec3(1), mag: vec3(2) };
        let mut line = String::new();
        write_sample_line(&s, &mut line);
        prop_assert!(line.len() <= ParserConfig::default().max_line_bytes);
        let (recs, st, _) = parse_chunks(ParserConfig::default(), &[line.as_bytes()]);
        prop_assert_eq!(st.rejected_lines, 0, "{}", line);
        prop_assert_eq!(recs, vec![Record::Sample(s)]);
    }
}

#[test]
fn a_recorded_cut_counts_as_cut_off_like_a_live_break() {
    let mut live = Parser::default();
    let mut out = Vec::new();
    live.feed(b"0,0,0,0,9.8,0,0,0,20,0,-44\n1,0,0,0,9.", &mut out);
    assert!(live.break_line());
    live.feed(b"2,0,0,0,9.8,0,0,0,20,0,-44\n", &mut out);
    let mut replay = Parser::default();
    let mut out2 = Vec::new();
    replay.feed(b"0,0,0,0,9.8,0,0,0,20,0,-44\n1,0,0,0,9.\x18\n2,0,0,0,9.8,0,0,0,20,0,-44\n", &mut out2);
    assert_eq!(out, out2);
    assert_eq!(live.stats().rejected_by_reason, replay.stats().rejected_by_reason);
    assert_eq!(live.stats().rejected_by_reason.get(&RejectReason::CutOff), Some(&1));
}

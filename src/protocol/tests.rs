//! The parser as a whole, through its public surface; the helpers here are
//! shared by the tests beside each part.

use super::*;

/// The integration tests' own splitter and chunked parse
/// (tests/common/split.rs, parse.rs), so that the unit tests cut a stream
/// by the same rule and feed it the same way.
#[path = "../../tests/common/split.rs"]
mod split;
pub(crate) use split::split_at_points;
#[path = "../../tests/common/parse.rs"]
mod parse;
pub(crate) use parse::parse_chunks;

pub(crate) fn parse_with(cfg: ParserConfig, bytes: &[u8]) -> (Vec<Record>, ParseStats, Option<Format>) {
    parse_chunks(cfg, &[bytes])
}

pub(crate) fn parse(text: &str) -> (Vec<Record>, ParseStats, Option<Format>) {
    parse_with(ParserConfig::default(), text.as_bytes())
}

pub(crate) fn samples(recs: &[Record]) -> Vec<Sample> {
    recs.iter()
        .filter_map(|r| match r {
            Record::Sample(s) => Some(*s),
            Record::PoseRow(_) => None,
        })
        .collect()
}

pub(crate) fn rejected(st: &ParseStats, r: RejectReason) -> u64 {
    st.rejected_by_reason.get(&r).copied().unwrap_or(0)
}

pub(crate) fn check_invariants(st: &ParseStats) {
    assert_eq!(st.rejected_lines, st.rejected_by_reason.values().sum::<u64>());
    assert!(st.rejected_lines + st.comment_lines + st.header_lines <= st.lines);
}

/// The only reason a one-line input is rejected for.
pub(crate) fn reason_of(text: &str) -> Option<RejectReason> {
    let (_, st, _) = parse(text);
    check_invariants(&st);
    assert!(st.rejected_lines <= 1);
    let first = st.rejected_by_reason.keys().next().copied();
    first
}

pub(crate) const LINE: &str = "1230,2,0.1234,-9.8012,0.0312,0.012,-0.034,0.001,20.123,-3.456,44.010\n";

#[test]
fn long_form_default_order() {
    let (recs, st, fmt) = parse(LINE);
    assert_eq!(fmt, Some(Format::Long));
    assert_eq!(
        recs,
        vec![Record::Sample(Sample {
            t_ms: 1230.0,
            sensor: 2,
            acc: Some([0.1234, -9.8012, 0.0312]),
            gyro: Some([0.012, -0.034, 0.001]),
            mag: Some([20.123, -3.456, 44.010]),
        })]
    );
    assert_eq!(st.lines, 1);
    assert_eq!(st.records, 1);
    assert_eq!(st.samples_per_sensor, [0, 0, 1, 0, 0, 0]);
    assert_eq!(st.bytes, LINE.len() as u64);
    assert!(!st.timestamps_synthesized);
}

#[test]
fn every_reject_reason() {
    use RejectReason::*;
    let cases: &[(&[u8], RejectReason)] = &[
        (b"1,2,3\n", TooFewFields),
        (b"1,2,3,4,5,6,7,8,9,10,11,12\n", TooManyFields),
        (b"1,2,3,4,5,6,7,8,9,10,11,\n", TooManyFields),
        (b"1,2,3,4,5,6,7,8,9,10,\n", NotANumber),
        (b"1,2,x,4,5,6,7,8,9,10,11\n", NotANumber),
        (b"1,2,,4,5,6,7,8,9,10,11\n", NotANumber),
        (b",2,3,4,5,6,7,8,9,10,11\n", NotANumber),
        (b"1,2,1.2.3,4,5,6,7,8,9,10,11\n", NotANumber),
        (b"1,2,0x10,4,5,6,7,8,9,10,11\n", NotANumber),
        (b"1,2,3,nan,5,6,7,8,9,10,11\n", NotFinite),
        (b"1,2,3,4,-inf,6,7,8,9,10,11\n", NotFinite),
        (b"1,2,3,4,5,1e999,7,8,9,10,11\n", NotFinite),
        (b"1e999,2,3,4,5,6,7,8,9,10,11\n", NotFinite),
        (b"1,6,3,4,5,6,7,8,9,10,11\n", SensorOutOfRange),
        (b"1,-1,3,4,5,6,7,8,9,10,11\n", SensorOutOfRange),
        (b"1,2.5,3,4,5,6,7,8,9,10,11\n", SensorOutOfRange),
        (b"1,2,3,4\x005,6,7,8,9,10,11\n", NotText),
        (b"1,2,3,4,5,6,7,8,9,10,\xff11\n", NotText),
        ("1,2,3,4,5,6,7,8,9,10,11 µT\n".as_bytes(), NotText),
        (b"1,2,3,4,5,6\r7,8,9,10,11\n", NotText),
        (b"\x1b[2J\n", NotText),
        (b"hello world\n", BadHeader),
    ];
    for (bytes, want) in cases {
        let (recs, st, _) = parse_with(ParserConfig::default(), bytes);
        assert!(recs.is_empty(), "{:?}", String::from_utf8_lossy(bytes));
        assert_eq!(st.rejected_lines, 1, "{:?}", String::from_utf8_lossy(bytes));
        assert_eq!(rejected(&st, *want), 1, "{:?}: {:?}", String::from_utf8_lossy(bytes), st);
        check_invariants(&st);
    }
    // Sensor "2.0" is the integer 2; "-0" is 0.
    assert_eq!(reason_of("1,2.0,3,4,5,6,7,8,9,10,11\n"), None);
    assert_eq!(reason_of("1,-0,3,4,5,6,7,8,9,10,11\n"), None);
    // LineTooLong and WrongFormat.
    let cfg = ParserConfig { max_line_bytes: 16, ..ParserConfig::default() };
    let (_, st, _) = parse_with(cfg, b"0123456789abcdefg\n");
    assert_eq!(rejected(&st, LineTooLong), 1);
    let (_, st, _) = parse(&(LINE.to_string() + "Raw:1,2,3,4,5,6,7,8,9\n"));
    assert_eq!(rejected(&st, WrongFormat), 1);
}

#[test]
fn a_bad_line_never_stops_the_stream() {
    let mut text = Vec::new();
    text.extend_from_slice(b"\x00\x01\x02garbage\xff\n");
    text.extend_from_slice(LINE.as_bytes());
    text.extend_from_slice(b"1,2,3\n");
    text.extend_from_slice(LINE.as_bytes());
    text.extend_from_slice(b"Raw:1,2,3\n");
    text.extend_from_slice(LINE.trim_end().as_bytes());
    let (recs, st, _) = parse_with(ParserConfig::default(), &text);
    assert_eq!(recs.len(), 3);
    assert_eq!(st.lines, 6);
    assert_eq!(st.rejected_lines, 3);
    check_invariants(&st);
}

#[test]
fn finish_then_feed_again() {
    let mut p = Parser::default();
    let mut out = Vec::new();
    p.feed(b"t_ms,sensor,mx,my,mz\n1,0,1,2", &mut out);
    p.finish(&mut out);
    assert_eq!(rejected(p.stats(), RejectReason::TooFewFields), 1);
    p.feed(b",3\n2,0,1,2,3", &mut out); // a fresh line: ",3" alone
    p.finish(&mut out);
    p.finish(&mut out); // nothing pending
    let st = p.stats();
    assert_eq!(st.lines, 4);
    assert_eq!(rejected(st, RejectReason::TooFewFields), 2);
    assert_eq!(out.len(), 1);
    assert_eq!(samples(&out)[0].t_ms, 2.0);
}

#[test]
fn api_example_of_the_docs() {
    let mut parser = Parser::new(ParserConfig::default());
    let mut records = Vec::new();
    parser.feed(b"1230,2,0.1,0.2,9.8,0,0,0,20,-3,44\n12", &mut records);
    parser.feed(b"40,2,0.1,0.2,9.8,0,0,0,20,-3,44", &mut records);
    parser.finish(&mut records);
    assert_eq!(records.len(), 2);
    assert_eq!(samples(&records)[1].t_ms, 1240.0);
    assert_eq!(parser.format(), Some(Format::Long));
    let st = parser.stats();
    assert_eq!(st.lines, st.comment_lines + st.header_lines + st.rejected_lines + 2);
}

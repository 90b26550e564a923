//! Arbitrary bytes in arbitrary splits into the protocol parser: it never
//! panics, its line buffer stays bounded, and the split changes nothing
//! (the records and counters equal those of the whole input fed at once).
//! Every field is also read by the parser's own number reader
//! (`rodcal::protocol::decimal_parse`), which must agree with `str::parse::<f64>`
//! bit for bit.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rodcal::protocol::{Parser, ParserConfig, Record};

/// A tiny generator of split points from the input's first bytes.
struct Splits(u64);

impl Splits {
    fn next(&mut self, max: usize) -> usize {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        1 + (self.0 % max.max(1) as u64) as usize
    }
}

fn run(cfg: ParserConfig, chunks: &mut dyn Iterator<Item = &[u8]>) -> (Vec<Record>, rodcal::protocol::ParseStats) {
    let mut p = Parser::new(cfg);
    let mut out = Vec::new();
    for c in chunks {
        p.feed(c, &mut out);
        assert!(p.buffer_capacity() <= cfg.max_line_bytes + 1, "line buffer grew past its bound");
    }
    p.finish(&mut out);
    (out, p.stats().clone())
}

fuzz_target!(|data: &[u8]| {
    if data.len() < 9 {
        return;
    }
    let (head, bytes) = data.split_at(9);
    let seed = u64::from_le_bytes([head[0], head[1], head[2], head[3], head[4], head[5], head[6], head[7]]) | 1;
    let max_line_bytes = [4096, 100, 16, 0][usize::from(head[8] % 4)];
    let cfg = ParserConfig { max_line_bytes, ..ParserConfig::default() };

    let whole = run(cfg, &mut std::iter::once(bytes));
    let mut splits = Splits(seed);
    let max_chunk = 1 + usize::from(head[8] / 4) * 8;
    let mut rest = bytes;
    let mut chunks = Vec::new();
    while !rest.is_empty() {
        let n = splits.next(max_chunk).min(rest.len());
        chunks.push(&rest[..n]);
        rest = &rest[n..];
    }
    let split = run(cfg, &mut chunks.into_iter());
    assert!(whole == split, "a split changed the records or counters");
    let st = &whole.1;
    assert_eq!(st.bytes, bytes.len() as u64);
    assert_eq!(st.rejected_lines, st.rejected_by_reason.values().sum::<u64>());
    assert_eq!(st.records, whole.0.len() as u64);

    for field in bytes.split(|&b| matches!(b, b',' | b'\n' | b'\t' | b' ')) {
        let want = std::str::from_utf8(field).ok().and_then(|s| s.parse::<f64>().ok()).map(f64::to_bits);
        assert_eq!(rodcal::protocol::decimal_parse(field).map(f64::to_bits), want, "decimal::parse and str::parse disagree on {field:?}");
    }
});

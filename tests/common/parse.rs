//! Feeding a parser a stream in chunks, for the tests that check the
//! parser's records and its line buffer's bound. The library's unit tests
//! include this same file (src/protocol/tests.rs names it by `#[path]`), as
//! they include split.rs: it names the parser's types through `super`, into
//! which both includers import them (from `rodcal::protocol` here, from the
//! protocol module there).

use super::{Format, ParseStats, Parser, ParserConfig, Record};

/// The chunks fed in order to a new parser, then finished: its records,
/// counters and format. Panics (a failure that proptest shrinks like any
/// other) if the line buffer grows past its bound (`max_line_bytes + 1`
/// bytes) after any chunk or after the finish.
pub fn parse_chunks(cfg: ParserConfig, chunks: &[&[u8]]) -> (Vec<Record>, ParseStats, Option<Format>) {
    let mut p = Parser::new(cfg);
    let mut out = Vec::new();
    for c in chunks {
        p.feed(c, &mut out);
        assert!(p.buffer_capacity() <= cfg.max_line_bytes + 1, "line buffer grew to {}", p.buffer_capacity());
    }
    p.finish(&mut out);
    assert!(p.buffer_capacity() <= cfg.max_line_bytes + 1, "line buffer grew to {}", p.buffer_capacity());
    (out, p.stats().clone(), p.format())
}

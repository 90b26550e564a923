//! One complete line: its end (`\r\n`), the length limit, the cut mark,
//! the byte order mark, blanks and comments, the text check, the field
//! separator, and what kind of line it is ([`LineClass`]), handed on to the
//! header, data or MotionCal reader.

use super::layout::parse_header;
use super::motioncal::McKind;
use super::number::parse_f64;
use super::{Format, Record, RejectReason, State, CUT_MARK};

/// How a (non-comment, text) line is to be read.
pub(super) enum LineClass<'a> {
    /// `Raw:` / `Uni:` and the bytes after the colon.
    MotionCal(McKind, &'a [u8]),
    /// Another `Word:` line (firmware chatter such as `Cal1:`).
    Chatter,
    /// A line whose first non-empty field is a word, not a number.
    Header,
    /// Anything else: a line of numbers.
    Data,
}

/// Position of the first `\n`.
#[inline]
pub(super) fn find_newline(bytes: &[u8]) -> Option<usize> {
    // Look at 16 bytes at a time with a branch-free test the compiler
    // vectorizes, then find the exact position in the block that has one.
    pub(super) const BLOCK: usize = 16;
    let mut base = 0;
    let mut blocks = bytes.chunks_exact(BLOCK);
    for block in &mut blocks {
        if block.iter().fold(false, |acc, &b| acc | (b == b'\n')) {
            return block.iter().position(|&b| b == b'\n').map(|i| base + i);
        }
        base += BLOCK;
    }
    blocks.remainder().iter().position(|&b| b == b'\n').map(|i| base + i)
}

#[inline]
pub(super) fn is_blank(b: u8) -> bool {
    b == b' ' || b == b'\t'
}

#[inline]
pub(super) fn trim(mut s: &[u8]) -> &[u8] {
    while let [first, rest @ ..] = s {
        if is_blank(*first) {
            s = rest;
        } else {
            break;
        }
    }
    while let [rest @ .., last] = s {
        if is_blank(*last) {
            s = rest;
        } else {
            break;
        }
    }
    s
}

/// Printable ASCII or tab.
#[inline]
pub(super) fn is_text(line: &[u8]) -> bool {
    line.iter().fold(true, |acc, &b| acc & ((0x20..0x7f).contains(&b) | (b == b'\t')))
}

/// The field separator of a line: `,`, or tab for a line without any comma
/// that has a tab.
#[inline]
pub(super) fn separator(line: &[u8]) -> u8 {
    if !line.contains(&b',') && line.contains(&b'\t') {
        b'\t'
    } else {
        b','
    }
}

#[inline]
pub(super) fn count_fields(line: &[u8], sep: u8) -> usize {
    1 + line.iter().filter(|&&b| b == sep).count()
}

impl State {
    pub(super) fn reject(&mut self, reason: RejectReason) {
        self.stats.rejected_lines += 1;
        *self.stats.rejected_by_reason.entry(reason).or_insert(0) += 1;
    }

    pub(super) fn too_long_line(&mut self) {
        self.stats.lines += 1;
        self.reject(RejectReason::LineTooLong);
    }

    /// One complete line, without its `\n`.
    pub(super) fn line(&mut self, raw: &[u8], max_line_bytes: usize, out: &mut Vec<Record>) {
        let first = self.stats.lines == 0;
        self.stats.lines += 1;
        let mut line = match raw {
            [rest @ .., b'\r'] => rest,
            _ => raw,
        };
        if line.len() > max_line_bytes {
            self.reject(RejectReason::LineTooLong);
            return;
        }
        // CAN (0x18) at the end marks a line cut off by a break in the stream
        // (the page writes it into its recordings where a port went away).
        if line.last() == Some(&CUT_MARK) {
            self.reject(RejectReason::CutOff);
            return;
        }
        if first {
            if let [0xef, 0xbb, 0xbf, rest @ ..] = line {
                line = rest; // UTF-8 byte order mark of the first line
            }
        }
        let start = line.iter().position(|&b| !is_blank(b));
        let Some(start) = start else {
            self.stats.comment_lines += 1; // blank
            return;
        };
        if line[start] == b'#' {
            self.stats.comment_lines += 1;
            return;
        }
        if !is_text(line) {
            self.reject(RejectReason::NotText);
            return;
        }
        let sep = separator(line);
        match classify(line, start, sep) {
            LineClass::MotionCal(kind, rest) => self.motioncal(kind, rest, out),
            LineClass::Chatter => match self.format {
                None | Some(Format::MotionCal) => self.stats.comment_lines += 1,
                Some(_) => self.reject(RejectReason::WrongFormat),
            },
            LineClass::Header => match parse_header(line, sep) {
                Some(layout) => {
                    self.stats.header_lines += 1;
                    self.format = Some(layout.format);
                    self.layout = Some(layout);
                }
                None => self.reject(RejectReason::BadHeader),
            },
            LineClass::Data => self.data(line, sep, out),
        }
    }
}

/// Tells headers, MotionCal lines, chatter and data apart. `start` is the
/// first non-blank byte.
pub(super) fn classify(line: &[u8], start: usize, sep: u8) -> LineClass<'_> {
    let first = line[start];
    if first.is_ascii_digit() || matches!(first, b'-' | b'+' | b'.') {
        return LineClass::Data; // the common case, decided at once
    }
    if first.is_ascii_alphabetic() {
        // `Word:` prefix (letters, digits, spaces, `_`, `-`) before any separator.
        let body = &line[start..];
        let end = body
            .iter()
            .position(|&b| !(b.is_ascii_alphanumeric() || matches!(b, b' ' | b'_' | b'-')))
            .unwrap_or(body.len());
        if body.get(end) == Some(&b':') {
            return match &body[..end] {
                b"Raw" => LineClass::MotionCal(McKind::Raw, &body[end + 1..]),
                b"Uni" => LineClass::MotionCal(McKind::Uni, &body[end + 1..]),
                _ => LineClass::Chatter,
            };
        }
    }
    // The first non-empty field: a word (that is not a number such as `nan`
    // or `inf`) makes a header.
    let field = line.split(|&b| b == sep).map(trim).find(|f| !f.is_empty());
    match field {
        Some(f) if f[0].is_ascii_alphabetic() && parse_f64(f).is_none() => LineClass::Header,
        _ => LineClass::Data,
    }
}

#[cfg(test)]
mod tests {
    use crate::protocol::tests::*;
    use crate::protocol::*;

    #[test]
    fn crlf_whitespace_decimal_time_and_final_line() {
        let text = " 12.5 , 0 ,1,2,3, 4,5,6 ,7,8,9\r\n13,1,1,2,3,4,5,6,7,8,9";
        let (recs, st, _) = parse(text);
        let s = samples(&recs);
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].t_ms, 12.5);
        assert_eq!(s[0].sensor, 0);
        assert_eq!(s[0].gyro, Some([4.0, 5.0, 6.0]));
        assert_eq!(s[1].sensor, 1);
        assert_eq!(st.lines, 2);
        assert_eq!(st.rejected_lines, 0);
    }

    #[test]
    fn comments_and_blank_lines() {
        let text = "# rod 1, field in µT\n\n   \n\t# indented\r\n".to_string() + LINE;
        let (recs, st, _) = parse(&text);
        assert_eq!(recs.len(), 1);
        assert_eq!(st.comment_lines, 4);
        assert_eq!(st.lines, 5);
        assert_eq!(st.rejected_lines, 0);
    }

    #[test]
    fn line_length_limit_is_exact_at_every_split() {
        let max = 20;
        let cfg = ParserConfig { max_line_bytes: max, ..ParserConfig::default() };
        // 20-byte lines pass with \n and \r\n; 21 bytes do not.
        let ok = "1,0,1,2,3,4,5,6,7,8,"; // 20 bytes, 11 fields (the last empty)
        assert_eq!(ok.len(), max);
        let long = "1,0,1,2,3,4,5,6,7,8,9";
        let text = format!("{ok}\n{ok}\r\n{long}\n{long}\r\n{ok}\r");
        let bytes = text.as_bytes();
        let (_, whole, _) = parse_with(cfg, bytes);
        assert_eq!(whole.lines, 5);
        assert_eq!(rejected(&whole, RejectReason::LineTooLong), 2);
        assert_eq!(rejected(&whole, RejectReason::NotANumber), 3);
        // parse_chunks checks the line buffer's bound after every piece.
        for a in 0..=bytes.len() {
            for b in a..=bytes.len() {
                let (_, st, _) = parse_chunks(cfg, &[&bytes[..a], &bytes[a..b], &bytes[b..]]);
                assert_eq!(st, whole, "split at {a},{b}");
            }
        }
    }

    #[test]
    fn ten_megabyte_line_is_not_stored() {
        let cfg = ParserConfig::default();
        let mut p = Parser::new(cfg);
        let mut out = Vec::new();
        p.feed(b"12,0,1", &mut out); // a line begun in the buffer
        let chunk = vec![b'7'; 64 * 1024];
        for _ in 0..160 {
            p.feed(&chunk, &mut out);
            assert!(p.buffer_capacity() <= cfg.max_line_bytes + 1);
        }
        p.feed(b"\n", &mut out);
        p.feed(&vec![b'x'; 10 << 20], &mut out); // one 10 MB chunk, no newline
        assert!(p.buffer_capacity() <= cfg.max_line_bytes + 1);
        p.finish(&mut out);
        p.feed(LINE.as_bytes(), &mut out);
        assert!(p.buffer_capacity() <= cfg.max_line_bytes + 1);
        let st = p.stats();
        assert_eq!(st.lines, 3);
        assert_eq!(rejected(st, RejectReason::LineTooLong), 2);
        assert_eq!(out.len(), 1);
    }

    #[test]
    fn byte_order_mark_and_tabs() {
        let text = "\u{feff}t_ms\tsensor\tmx\tmy\tmz\n1\t0\t1\t2\t3\n2, 0, 4, 5, 6\n";
        let (recs, st, _) = parse(text);
        assert_eq!(st.header_lines, 1);
        assert_eq!(recs.len(), 2);
        assert_eq!(samples(&recs)[1].mag, Some([4.0, 5.0, 6.0]));
        // A BOM later in the stream is not text.
        let (_, st, _) = parse(&(LINE.to_string() + "\u{feff}" + LINE));
        assert_eq!(rejected(&st, RejectReason::NotText), 1);
    }
}

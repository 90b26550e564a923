//! The common case in one pass: a well-formed data line in the format and
//! columns in force, read straight from the chunk with its numbers scanned
//! as they go; anything else is left, untouched, to the general path.

use super::fields::{emit, pose_number, sensor_id, vectors_whole};
use super::layout::Col;
use super::number::{parse_f64, POW10};
use super::{Format, Record, State};
use crate::MAX_SENSORS;

/// The largest digit string of the exact fast path, 2^53.
pub(super) const FAST_MANTISSA_MAX: u64 = 1 << 53;

/// One number field of [`State::fast_line`], from `bytes[i]` to its end (the
/// first byte that cannot be part of a number): the index of that end and
/// the value, `Some` when the field is a plain decimal the exact fast path
/// of [`parse_f64_fast`] takes, with the very same result. `None` for an
/// empty field or any other form (exponent, sign other than one leading
/// `-`, no integer digit, too many digits, ...), which the caller reads with
/// [`parse_f64`].
#[inline(always)]
pub(super) fn scan_number(bytes: &[u8], mut i: usize) -> (usize, Option<f64>) {
    let neg = bytes.get(i) == Some(&b'-');
    if neg {
        i += 1;
    }
    let mut mantissa: u64 = 0;
    // Integer digits, then fraction digits.
    let int_start = i;
    i = scan_digits(bytes, i, &mut mantissa);
    let int_digits = i - int_start;
    let mut decimals = 0;
    if bytes.get(i) == Some(&b'.') {
        let frac_start = i + 1;
        i = scan_digits(bytes, frac_start, &mut mantissa);
        decimals = i - frac_start;
    }
    // At most 19 digits: the digit string did not wrap around.
    let exact = int_digits > 0 && int_digits + decimals <= 19 && mantissa <= FAST_MANTISSA_MAX;
    match POW10.get(decimals) {
        Some(pow) if exact => {
            let x = mantissa as f64 / pow;
            (i, Some(if neg { -x } else { x }))
        }
        _ => (i, None),
    }
}

/// The decimal digits from `bytes[i]` on, appended to `mantissa` (wrapping:
/// the caller counts the digits); the index of the first byte that is not one.
#[inline(always)]
pub(super) fn scan_digits(bytes: &[u8], mut i: usize, mantissa: &mut u64) -> usize {
    while let Some(&b) = bytes.get(i) {
        let d = b.wrapping_sub(b'0');
        if d >= 10 {
            break;
        }
        *mantissa = mantissa.wrapping_mul(10).wrapping_add(u64::from(d));
        i += 1;
    }
    i
}

/// Whether a byte may be part of a number field of [`State::fast_line`]
/// beyond what [`scan_number`] reads: the rest of an exponent or sign form,
/// handed to [`parse_f64`]. Letters other than `e`/`E` (`nan`, `inf`) and
/// blanks are not: such lines take the general path.
#[inline]
pub(super) fn is_number_byte(b: u8) -> bool {
    b.is_ascii_digit() || matches!(b, b'.' | b'-' | b'+' | b'e' | b'E')
}

impl State {
    /// The common case in one pass: a complete data line at the start of
    /// `bytes` (up to its `\n`) in the format and columns in force, made only
    /// of number fields separated by `,`, that the general path
    /// ([`State::line`]) would accept. Its records are emitted and the bytes
    /// it took (with its `\n`) returned. `None`, having changed nothing, for
    /// any other line (a comment, a header, blanks, a tab, a bad or missing
    /// field, an unfinished line, ...): the general path then reads it, so
    /// the results are the same whichever path takes a line.
    ///
    /// Why it agrees with [`State::line`] on the lines it takes: such a line
    /// is not blank, not a comment, printable ASCII, has no tab (so `,` is the
    /// separator), starts with a digit, `-`, `+` or `.` (so it is data), has
    /// exactly the layout's number of fields, and every field is read by
    /// [`parse_f64`] (or its exact fast path, the same value) and checked as
    /// [`parse_fields`] checks it.
    #[inline]
    pub(super) fn fast_line(&mut self, bytes: &[u8], max_line_bytes: usize, out: &mut Vec<Record>) -> Option<usize> {
        let layout = match (self.format, &self.layout) {
            (Some(Format::MotionCal), _) | (None, _) | (_, None) => return None,
            (Some(_), Some(layout)) => layout,
        };
        // The first line may start with a byte order mark: general path.
        if self.stats.lines == 0 {
            return None;
        }
        let first = *bytes.first()?;
        if !(first.is_ascii_digit() || matches!(first, b'-' | b'+' | b'.')) {
            return None;
        }
        let f = &mut self.scratch;
        f.t_ms = 0.0;
        f.sensor = 0;
        f.pose = 0;
        f.empty = [0; MAX_SENSORS];
        let last = layout.cols.len().checked_sub(1)?;
        let mut i = 0;
        for (c, col) in layout.cols.iter().enumerate() {
            let start = i;
            let (end, fast) = scan_number(bytes, i);
            i = end;
            let mut x = fast;
            if x.is_none() || bytes.get(i).is_some_and(|&b| is_number_byte(b)) {
                // Some other form of number (or not a number): the whole
                // field, read as the general path reads it.
                while bytes.get(i).is_some_and(|&b| is_number_byte(b)) {
                    i += 1;
                }
                let field = &bytes[start..i];
                x = if field.is_empty() { None } else { Some(parse_f64(field)?) };
            }
            // The field's end: `,` before the last field, the end of the line after it.
            match bytes.get(i) {
                Some(b',') if c < last => i += 1,
                Some(b'\n' | b'\r') if c == last => {}
                _ => return None,
            }
            match *col {
                Col::Ignore => {}
                Col::Time => f.t_ms = x.filter(|x| x.is_finite())?,
                Col::Sensor => f.sensor = sensor_id(x?)?,
                Col::Pose => f.pose = pose_number(x?)?,
                Col::Comp { slot, comp } => {
                    let slot = usize::from(slot);
                    match x {
                        None => f.empty[slot] |= 1 << comp,
                        Some(x) if x.is_finite() => f.vals[slot][usize::from(comp)] = x,
                        Some(_) => return None,
                    }
                }
            }
        }
        // The line's end: `\n` or `\r\n`, within the length limit.
        let len = i;
        match bytes.get(i) {
            Some(b'\n') => i += 1,
            Some(b'\r') if bytes.get(i + 1) == Some(&b'\n') => i += 2,
            _ => return None,
        }
        if len > max_line_bytes {
            return None;
        }
        if !vectors_whole(layout, &f.empty) {
            return None;
        }
        self.stats.lines += 1;
        emit(layout, f, out, &mut self.stats);
        Some(i)
    }
}


#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::tests::*;
    use crate::protocol::Parser;

    /// `scan_number` from the start of `s`: its value when it read the
    /// whole string on the fast path.
    fn scanned(s: &str) -> Option<f64> {
        match scan_number(s.as_bytes(), 0) {
            (end, Some(x)) if end == s.len() => Some(x),
            _ => None,
        }
    }

    #[test]
    fn scan_number_matches_str_parse_bit_for_bit() {
        let cases = [
            "0", "-0", "0.0", "-0.000", "1", "5.", "-5.", "0.1", "0.3", "-9.80665", "44.010", "3.14159265358979",
            "9007199254740992", "-9007199254740992", "900719925474099.2", "0.9007199254740992",
            "0.000000000000000001", "-0.000000000000000001", "1.00000000000000",
            "123.4567890123456", "2.225073858507201", "1.797693134862315", "0.3000000000000000",
            "4503599627370497", "0.000000000000000007", "100", "1230", "65535.999",
        ];
        for s in cases {
            let want = s.parse::<f64>().map(f64::to_bits).ok();
            let got = scanned(s).map(f64::to_bits);
            assert_eq!(got, want, "{s}");
            // The general reader agrees as well.
            assert_eq!(parse_f64(s.as_bytes()).map(f64::to_bits), want, "{s}");
        }
        // Forms the fast path leaves to `parse_f64` (it must not take them).
        for s in [
            "", "-", "+", ".", "-.", ".5", "-.5", "+1", "9007199254740993", "12345678901234567890",
            "0.00000000000000000000001", "1.2345678901234567890", "99999999999999999999",
            "1234567890123456789", "123.456789012345678", "2.2250738585072014", "4503599627370497.5",
            "0.0000000000000000000001", "1.000000000000000000000", "0.000000000000000000001",
        ] {
            assert_eq!(scanned(s), None, "{s}");
        }
        // Where it stops: at the first byte that is not part of the plain form.
        assert_eq!(scan_number(b"1e5", 0).0, 1);
        assert_eq!(scan_number(b"1.5e-3", 0).0, 3);
        assert_eq!(scan_number(b"1.2.3", 0).0, 3);
        assert_eq!(scan_number(b"--1", 0), (1, None));
        assert_eq!(scan_number(b"12,3", 0), (2, Some(12.0)));
        assert_eq!(scan_number(b"7,-3.25\n", 2), (7, Some(-3.25)));
    }

    #[test]
    fn fast_line_takes_the_common_line() {
        let mut p = Parser::default();
        let mut out = Vec::new();
        p.feed(LINE.as_bytes(), &mut out); // the first line fixes the format
        assert_eq!(out.len(), 1);
        let mut fast = Vec::new();
        let n = p.st.fast_line(LINE.as_bytes(), 4096, &mut fast);
        assert_eq!(n, Some(LINE.len()));
        assert_eq!(fast, out);
        let crlf = LINE.trim_end().to_string() + "\r\n";
        assert_eq!(p.st.fast_line(crlf.as_bytes(), 4096, &mut fast), Some(crlf.len()));
        // An unfinished line, a comment, blanks: left to the general path, untouched.
        let before = p.stats().clone();
        for other in [LINE.trim_end(), "# c\n", " 1,2,3,4,5,6,7,8,9,10,11\n", "1,2,3,4,5,6,7,8,9,10,11\r"] {
            assert_eq!(p.st.fast_line(other.as_bytes(), 4096, &mut fast), None, "{other:?}");
        }
        assert_eq!(p.stats(), &before);
    }
}

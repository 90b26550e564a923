//! A number field's text to `f64`, exactly as `str::parse::<f64>` reads it:
//! an exact fast path for plain decimals, [`super::decimal`] for the rest.

/// Exact powers of ten up to 10^22, the largest exactly representable.
pub(super) const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// Parses an (already trimmed, ASCII) number exactly as `str::parse::<f64>`
/// does. Plain decimals `[+-]digits[.digits]` with at most 19 digits whose
/// digit string is below 2^53 and with at most 22 decimals take a fast path:
/// both the digit string and the power of ten are exact in an f64, so one
/// IEEE division gives the correctly rounded value, as `str::parse` does.
/// Everything else goes to [`super::decimal::parse`], which agrees with
/// `str::parse` bit for bit.
#[inline]
pub(super) fn parse_f64(s: &[u8]) -> Option<f64> {
    if let Some(x) = parse_f64_fast(s) {
        return Some(x);
    }
    super::decimal::parse(s)
}

#[inline]
pub(super) fn parse_f64_fast(s: &[u8]) -> Option<f64> {
    let (neg, body) = match s {
        [b'-', rest @ ..] => (true, rest),
        [b'+', rest @ ..] => (false, rest),
        _ => (false, s),
    };
    let mut mantissa: u64 = 0;
    let mut digits = 0usize;
    let mut int_digits = 0usize;
    let mut decimals = 0usize;
    let mut seen_point = false;
    for &b in body {
        if b.is_ascii_digit() {
            if digits >= 19 {
                return None;
            }
            mantissa = mantissa * 10 + u64::from(b - b'0');
            digits += 1;
            if seen_point {
                decimals += 1;
            } else {
                int_digits += 1;
            }
        } else if b == b'.' && !seen_point {
            seen_point = true;
        } else {
            return None;
        }
    }
    if int_digits == 0 || mantissa > (1u64 << 53) {
        return None;
    }
    let pow = POW10.get(decimals)?;
    let x = mantissa as f64 / pow;
    Some(if neg { -x } else { x })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_float_path_matches_str_parse() {
        for s in [
            "0", "-0", "+0", "1", "5.", "0.1", "0.3", "-9.80665", "123456789012345678", "9007199254740993",
            "9007199254740992", "0.0000000000000000000001", "1.2345678901234567890", "44.010", "3.14159265358979",
        ] {
            let want: f64 = s.parse().unwrap_or(f64::NAN);
            let got = parse_f64(s.as_bytes()).unwrap_or(f64::NAN);
            assert_eq!(want.to_bits(), got.to_bits(), "{s}");
        }
        for s in ["", "-", "+", ".", "1.2.3", "1e", "--1", "0x1", "1_0"] {
            assert_eq!(parse_f64(s.as_bytes()), None, "{s}");
        }
    }
}

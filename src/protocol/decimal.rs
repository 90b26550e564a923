//! Decimal text to `f64`, correctly rounded, with no tables: the parser's
//! path for the numbers its fast path does not take (more than 19 digits,
//! exponents, `inf` and `nan`).
//!
//! It accepts exactly what `str::parse::<f64>` accepts and returns the same
//! bits (tests below and in `protocol`). It is written here, not taken from
//! core, for the size of the wasm module: core's parser carries an 11 KiB
//! table of powers of five for its fast algorithm (Eisel and Lemire, 2021);
//! with it the module was 15 kB of gzip larger. This one is plain arithmetic
//! on big integers, slower, and the rod's numbers never need it.
//!
//! The method: the digits are an integer `D` and the text's value is
//! `D · 10^E`. With `N = D · 10^max(E,0)` and `P = 10^max(-E,0)`, both
//! exact, one long division `N · 2^s / P` (with `s` chosen so that the
//! quotient has 66 bits) gives the leading bits and whether anything is left
//! over; rounding those to the nearest `f64`, ties to even, is then exact.
//! Digits past the 800th only matter through whether they are all zero
//! (a value halfway between two `f64` has at most 768 significant digits),
//! so they are kept as one sticky digit. Numbers of at most 19 significant
//! digits whose last digit is worth 10^-18 to 10^19 (the `%.17g` text of
//! values from 0.01 to 1e19, say) take the same steps in `u128` arithmetic,
//! with no allocation, in about 0.1 µs; the others take 1 to 15 µs.

/// Significant digits kept exactly.
const MAX_DIGITS: usize = 800;

/// Parses `s` as `str::parse::<f64>` does (`None` where it would fail).
pub fn parse(s: &[u8]) -> Option<f64> {
    let (neg, s) = match s.first() {
        Some(b'-') => (true, &s[1..]),
        Some(b'+') => (false, &s[1..]),
        _ => (false, s),
    };
    let x = if s.eq_ignore_ascii_case(b"inf") || s.eq_ignore_ascii_case(b"infinity") {
        f64::INFINITY
    } else if s.eq_ignore_ascii_case(b"nan") {
        f64::NAN
    } else {
        number(s)?
    };
    Some(if neg { -x } else { x })
}

/// `Digit+ | Digit+ '.' Digit* | Digit* '.' Digit+`, then `[eE] [+-]? Digit+`.
fn number(s: &[u8]) -> Option<f64> {
    let mut buf = [0u8; MAX_DIGITS + 1];
    let mut len = 0;
    let mut sticky = false; // a nonzero digit past MAX_DIGITS
    let mut exp: i64 = 0; // decimal exponent of the last kept digit
    let mut seen_digit = false;
    let mut seen_point = false;
    let mut i = 0;
    while i < s.len() {
        match s[i] {
            c @ b'0'..=b'9' => {
                seen_digit = true;
                if len == 0 && c == b'0' {
                    // A leading zero: not significant.
                } else if len < MAX_DIGITS {
                    buf[len] = c - b'0';
                    len += 1;
                } else {
                    sticky |= c != b'0';
                    exp += 1; // the digit is dropped; the kept ones move up
                }
                if seen_point {
                    exp -= 1;
                }
            }
            b'.' if !seen_point => seen_point = true,
            _ => break,
        }
        i += 1;
    }
    if !seen_digit {
        return None;
    }
    if i < s.len() {
        if !matches!(s[i], b'e' | b'E') {
            return None;
        }
        i += 1;
        let neg = match s.get(i) {
            Some(b'-') => {
                i += 1;
                true
            }
            Some(b'+') => {
                i += 1;
                false
            }
            _ => false,
        };
        if i == s.len() {
            return None;
        }
        let mut e: i64 = 0;
        for &c in &s[i..] {
            if !c.is_ascii_digit() {
                return None;
            }
            // As str::parse: digits past a value of 0x10000 are read but
            // not added, so that the exponent stays small. (A text of over
            // 64 KiB whose digits offset a larger exponent is then read with
            // the wrong exponent; str::parse does the same, and these are
            // its bits.)
            if e < 0x10000 {
                e = e * 10 + i64::from(c - b'0');
            }
        }
        exp += if neg { -e } else { e };
    }
    if sticky {
        buf[len] = 1;
        len += 1;
        exp -= 1;
    }
    let digits = &buf[..len];
    if digits.is_empty() {
        return Some(0.0);
    }
    if len <= 19 && (-18..=19).contains(&exp) {
        // The digits fit a u64 and D · 10^E, or D · 2^s / 10^-E, a u128.
        let m = digits.iter().fold(0u64, |a, &d| a * 10 + u64::from(d));
        let bits = |v: u128| 128 - i64::from(v.leading_zeros());
        if exp >= 0 {
            let n = u128::from(m) * 10u128.pow(exp as u32);
            let shift = (66 - bits(n)).max(0);
            return Some(round(n << shift, false, -shift));
        }
        let p = 10u128.pow((-exp) as u32); // < 2^60
        let shift = 66 + bits(p) - bits(u128::from(m)); // q = m · 2^shift / p has 66 or 67 bits
        let n = u128::from(m) << shift;
        return Some(round(n / p, n % p != 0, -shift));
    }
    // The value is below 10^top and at least 10^(top - 1).
    let top = digits.len() as i64 + exp;
    if top > 310 {
        return Some(f64::INFINITY);
    }
    if top < -324 {
        // Below 1e-325: under half the smallest subnormal (4.94e-324).
        return Some(0.0);
    }
    let mut n = Big::default();
    for chunk in digits.chunks(9) {
        let v = chunk.iter().fold(0u32, |a, &d| a * 10 + u32::from(d));
        n.mul_add(10u32.pow(chunk.len() as u32), v);
    }
    let mut p = Big::from(1);
    let scale = if exp >= 0 { &mut n } else { &mut p };
    let mut k = exp.unsigned_abs();
    while k > 0 {
        let step = k.min(9);
        scale.mul_add(10u32.pow(step as u32), 0);
        k -= step;
    }
    // q = floor(n · 2^shift / p) with 2^65 <= q < 2^67.
    let shift = 66 - (n.bits() as i64 - p.bits() as i64);
    if shift >= 0 {
        n.shl(shift as usize);
    } else {
        p.shl((-shift) as usize);
    }
    let mut q: u128 = 0;
    let mut t = p;
    t.shl(67);
    for bit in (0..=67).rev() {
        if n.cmp(&t).is_ge() {
            n.sub(&t);
            q |= 1 << bit;
        }
        t.shr1();
    }
    Some(round(q, !n.is_zero(), -shift))
}

/// The `f64` nearest to `(q + f) · 2^e` with `0 <= f < 1`, `f > 0` exactly
/// when `rest`; ties to even.
fn round(q: u128, rest: bool, e: i64) -> f64 {
    let len = 128 - i64::from(q.leading_zeros()); // q > 0
    let lead = len - 1 + e; // exponent of q's leading bit
    if lead > 1023 {
        return f64::INFINITY;
    }
    // Bits kept: 53, fewer for a subnormal (the last one is worth 2^-1074).
    let keep = (lead + 1075).min(53);
    let drop = len - keep; // >= 13, since q has at least 66 bits
    let (m, half, below) = if drop > 128 {
        (0, false, true)
    } else {
        let m = if drop == 128 { 0 } else { q >> drop };
        let half = (q >> (drop - 1)) & 1 == 1;
        let below = rest || q & ((1u128 << (drop - 1)) - 1) != 0;
        (m as u64, half, below)
    };
    let m = m + u64::from(half && (below || m & 1 == 1));
    let e = e + drop; // value = m · 2^e
    if m == 0 {
        return 0.0;
    }
    if e == -1074 && m <= 1 << 52 {
        // Subnormal, or rounded up to the smallest normal: the bits are m.
        return f64::from_bits(m);
    }
    // Normal: m has 53 bits, or 54 after rounding up.
    let (m, e) = if m >> 53 != 0 { (m >> 1, e + 1) } else { (m, e) };
    let biased = e + 52 + 1023;
    if biased >= 2047 {
        return f64::INFINITY;
    }
    f64::from_bits(((biased as u64) << 52) | (m & ((1 << 52) - 1)))
}

/// An unsigned big integer, base 2^32, least significant limb first.
#[derive(Debug, Clone, Default)]
struct Big(Vec<u32>);

impl From<u32> for Big {
    fn from(v: u32) -> Big {
        Big(vec![v])
    }
}

impl Big {
    fn mul_add(&mut self, mul: u32, add: u32) {
        let mut carry = u64::from(add);
        for limb in &mut self.0 {
            let v = u64::from(*limb) * u64::from(mul) + carry;
            *limb = v as u32;
            carry = v >> 32;
        }
        if carry != 0 {
            self.0.push(carry as u32);
        }
    }

    fn is_zero(&self) -> bool {
        self.0.iter().all(|&l| l == 0)
    }

    fn bits(&self) -> usize {
        match self.0.iter().rposition(|&l| l != 0) {
            Some(i) => 32 * i + 32 - self.0[i].leading_zeros() as usize,
            None => 0,
        }
    }

    fn shl(&mut self, n: usize) {
        let (limbs, bits) = (n / 32, n % 32);
        if bits != 0 {
            let mut carry = 0;
            for limb in &mut self.0 {
                let v = *limb;
                *limb = (v << bits) | carry;
                carry = v >> (32 - bits);
            }
            if carry != 0 {
                self.0.push(carry);
            }
        }
        self.0.splice(0..0, std::iter::repeat_n(0, limbs));
    }

    fn shr1(&mut self) {
        let mut carry = 0;
        for limb in self.0.iter_mut().rev() {
            let v = *limb;
            *limb = (v >> 1) | carry;
            carry = v << 31;
        }
    }

    fn cmp(&self, o: &Big) -> std::cmp::Ordering {
        let n = self.0.len().max(o.0.len());
        let at = |b: &Big, i: usize| b.0.get(i).copied().unwrap_or(0);
        for i in (0..n).rev() {
            match at(self, i).cmp(&at(o, i)) {
                std::cmp::Ordering::Equal => {}
                other => return other,
            }
        }
        std::cmp::Ordering::Equal
    }

    /// `self -= o`, with `self >= o`.
    fn sub(&mut self, o: &Big) {
        let mut borrow = 0i64;
        for (i, limb) in self.0.iter_mut().enumerate() {
            let v = i64::from(*limb) - i64::from(o.0.get(i).copied().unwrap_or(0)) - borrow;
            borrow = i64::from(v < 0);
            *limb = v.rem_euclid(1 << 32) as u32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn same(s: &str) {
        let want = s.parse::<f64>().ok().map(f64::to_bits);
        assert_eq!(parse(s.as_bytes()).map(f64::to_bits), want, "{s:?}");
    }

    #[test]
    fn agrees_with_str_parse_on_the_hard_cases() {
        for s in [
            // Grammar.
            "", "+", "-", ".", "e5", "1e", "1e+", "1.e5", ".5", "5.", "-.5e-3", "1..2", "1.2.3", "1e5.5", "0x10", " 1", "1 ",
            "1_0", "inf", "-INF", "+Infinity", "infinit", "in", "nan", "-NaN", "nAn", "nana", "inf1", "1ee2", "١",
            // Zeros and signs.
            "0", "-0", "0.000", "-0e999999999999999999999", "000000000000000000000000000001", "0.0000000000000000000000000001e28",
            // Halfway and near-halfway, integers and fractions.
            "9007199254740993", "9007199254740993.0000000000001", "9007199254740995", "18014398509481990",
            "1.00000000000000011102230246251565404236316680908203125",
            "1.00000000000000011102230246251565404236316680908203124",
            "1.00000000000000011102230246251565404236316680908203126",
            "0.1", "0.2", "0.30000000000000004", "123456789012345678901234567890",
            // Limits: the largest finite, the overflow threshold, subnormals, underflow.
            "1.7976931348623157e308", "1.7976931348623158e308", "1.7976931348623159e308", "1e309", "-1e400",
            "179769313486231580793728971405303415079934132710037826936173778980444968292764750946649017977587207096330286416692887910946555547851940402630657488671505820681908902000708383676273854845817711531764475730270069855571366959622842914819860834936475292719074168444365510704342711559699508093042880177904174497791.9999999999",
            "2.2250738585072011e-308", "2.2250738585072012e-308", "2.2250738585072014e-308",
            "4.9406564584124654e-324", "2.4703282292062327e-324", "2.4703282292062328e-324",
            "2.470328229206232720882538e-324", "1e-324", "1e-400", "1e-99999999999999999999",
            "4.9406564584124654417656879286822137236505980e-324",
            "2.4703282292062327208828439643411068618252990130716238221279284125033775363510437593264991818081799618989828234772285886546332835517796989819938739800539093906315035659515570226392290858392449105184435931802849936536152500319370457678249219365623669863658480757001585769269903706311928279558551332927834338409351978015531246597263579574622766465272827220056374006485499977096599470454020828166226237857393450736339007967761930577506740176324673600968951340535537458516661134223766678604162159680461914467291840300530057530849048765391711386591646239524912623653881879636239373280423891018672348497668235089863388587925628302755995657524455507255189313690836254779186948667994968324049705821028513185451396213837722826145437693412532098591327667236328125e-324",
            // More than 800 significant digits, with and without a nonzero tail.
            &format!("1.{}", "0".repeat(900)),
            &format!("1.{}1", "0".repeat(900)),
            &format!("9007199254740993{}", "0".repeat(850)),
            &format!("0.{}9007199254740993e320", "0".repeat(850)),
        ] {
            same(s);
        }
    }

    /// The decimal digits of `m · 5^k`, most significant first.
    fn digits_of(m: u64, k: usize) -> Vec<u8> {
        let mut d: Vec<u8> = m.to_string().bytes().rev().map(|c| c - b'0').collect();
        for _ in 0..k {
            let mut carry = 0;
            for x in &mut d {
                let v = *x * 5 + carry;
                *x = v % 10;
                carry = v / 10;
            }
            if carry != 0 {
                d.push(carry);
            }
        }
        d.reverse();
        d
    }

    #[test]
    fn the_longest_halfway_cases() {
        // (2j + 1) · 2^-1075 is halfway between two subnormals (or, for the
        // last j, between the largest subnormal and the smallest normal), and
        // its decimal expansion is as long as halfway cases get: 768
        // significant digits for 2^53 - 1. Exactly: ties to even. One more
        // digit, or one less in the last place: up and down.
        for odd in [1, 3, 5, 1 << 20 | 1, (1 << 52) - 1, (1 << 53) - 3, (1 << 53) - 1] {
            let d = digits_of(odd, 1075);
            let text = |d: &[u8], tail: &str| {
                let digits: String = d.iter().map(|&x| char::from(b'0' + x)).collect();
                format!("0.{}{digits}{tail}", "0".repeat(1075 - d.len()))
            };
            let exact = text(&d, "");
            let mut less = d.clone();
            *less.last_mut().expect("digits") -= 1; // the last digit of m·5^k is 5
            for s in [exact.clone(), text(&d, "1"), text(&d, "0000001"), text(&less, ""), text(&less, "9999")] {
                same(&s);
            }
            // Also written with an exponent, the digits shifted.
            let digits: String = d.iter().map(|&x| char::from(b'0' + x)).collect();
            same(&format!("{digits}e-1075"));
            same(&format!("{digits}1e-1076"));
            assert!(odd != (1 << 53) - 1 || d.len() == 768, "{}", d.len());
        }
    }

    #[test]
    fn exponents_are_read_as_str_parse_reads_them() {
        // str::parse stops adding exponent digits once the exponent passes
        // 0x10000; a long enough digit string makes that visible.
        let zeros = |n| "0".repeat(n);
        for s in [
            format!("1{}e-6553600000", zeros(65536)),
            format!("1{}e-65536000", zeros(65230)),
            format!("0.{}1e65536000", zeros(65230)),
            format!("0.{}1e700001", zeros(700_000)),
            format!("1{}e-700000", zeros(700_000)),
            "1e99999999999999999999".into(),
            "1e-99999999999999999999".into(),
            "0e99999999999999999999".into(),
        ] {
            same(&s);
        }
    }

    /// `(2a + 1) · 2^-k` for a 53-bit `a`: exactly halfway between two
    /// neighbouring `f64`, written out in full (at most 39 digits), and the
    /// same nudged by one unit in its last digit either way.
    fn halfway(a: u64, k: u32) -> [String; 3] {
        let h = u128::from(2 * (a | 1 << 52) + 1) * 5u128.pow(k);
        let text = |v: u128| {
            let d = format!("{v:0>width$}", width = k as usize + 1);
            let (int, frac) = d.split_at(d.len() - k as usize);
            format!("{int}.{frac}")
        };
        [text(h), text(h - 1), text(h + 1)]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn halfway_cases_round_to_even(a in 0u64..1 << 52, k in 0u32..31) {
            for s in halfway(a, k) {
                prop_assert_eq!(parse(s.as_bytes()).map(f64::to_bits), s.parse::<f64>().ok().map(f64::to_bits), "{}", s);
            }
        }

        #[test]
        fn any_f64_printed_any_way(bits in any::<u64>(), digits in 1usize..40) {
            let x = f64::from_bits(bits);
            for s in [format!("{x:e}"), format!("{x:.*e}", digits), format!("{x}"), format!("{:.*}", digits, x)] {
                prop_assert_eq!(parse(s.as_bytes()).map(f64::to_bits), s.parse::<f64>().ok().map(f64::to_bits), "{}", s);
            }
        }

        #[test]
        fn any_text_of_number_characters(s in "[-+0-9.eEinfatyINFATY]{0,40}", long in proptest::collection::vec(0u8..10, 0..900)) {
            prop_assert_eq!(parse(s.as_bytes()).map(f64::to_bits), s.parse::<f64>().ok().map(f64::to_bits), "{}", s);
            let t: String = long.iter().map(|d| char::from(b'0' + d)).collect();
            for s in [format!("{t}e-{}", long.len() + 300), format!("0.{t}"), format!("{t}.5e-{}", long.len())] {
                prop_assert_eq!(parse(s.as_bytes()).map(f64::to_bits), s.parse::<f64>().ok().map(f64::to_bits), "{}", s);
            }
        }
    }
}

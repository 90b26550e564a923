//! Transcendental functions from IEEE basic operations only (+ − × ÷ √), so
//! that they give the same bits on every platform (the platform libm need not).
//! Accurate to a few ulp over the ranges used here.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, SQRT_2};

// π/2 in three 33-bit parts (fdlibm).
const PIO2_1: f64 = 1.570_796_326_734_125_6;
const PIO2_2: f64 = 6.077_100_506_303_966e-11;
const PIO2_3: f64 = 2.022_266_248_711_166_5e-21;
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;

/// Taylor kernels on [−π/4, π/4].
fn sin_kernel(r: f64) -> f64 {
    const C: [f64; 8] = [
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
        1.0 / 6_227_020_800.0,
        -1.0 / 1_307_674_368_000.0,
        1.0 / 355_687_428_096_000.0,
    ];
    let z = r * r;
    let mut p = C[7];
    for c in C[..7].iter().rev() {
        p = c + z * p;
    }
    r + r * z * p
}

fn cos_kernel(r: f64) -> f64 {
    const C: [f64; 9] = [
        -1.0 / 2.0,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
        -1.0 / 87_178_291_200.0,
        1.0 / 20_922_789_888_000.0,
        -1.0 / 6_402_373_705_728_000.0,
    ];
    let z = r * r;
    let mut p = C[8];
    for c in C[..8].iter().rev() {
        p = c + z * p;
    }
    1.0 + z * p
}

/// `(sin x, cos x)`. Best for |x| below about 1e6.
pub fn sin_cos(x: f64) -> (f64, f64) {
    if !x.is_finite() {
        return (f64::NAN, f64::NAN);
    }
    if x.abs() <= FRAC_PI_4 {
        return (sin_kernel(x), cos_kernel(x));
    }
    let k = (x * (2.0 / PI)).round();
    let r = ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3;
    let (s, c) = (sin_kernel(r), cos_kernel(r));
    match (k as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

pub fn sin(x: f64) -> f64 {
    sin_cos(x).0
}

pub fn cos(x: f64) -> f64 {
    sin_cos(x).1
}

/// Natural logarithm.
pub fn ln(x: f64) -> f64 {
    if x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return f64::NEG_INFINITY;
    }
    if x.is_infinite() {
        return x;
    }
    let (x, e_adj) = if x < f64::MIN_POSITIVE { (x * 18_014_398_509_481_984.0, -54) } else { (x, 0) };
    let bits = x.to_bits();
    let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023 + e_adj;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    if m > SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let z = (m - 1.0) / (m + 1.0);
    let z2 = z * z;
    // 2 atanh z = 2 (z + z³/3 + z⁵/5 + …), |z| ≤ 0.1716.
    let mut p = 2.0 / 27.0;
    for n in (1..=12).rev() {
        p = 2.0 / (2 * n + 1) as f64 + z2 * p;
    }
    let series = 2.0 * z + z * z2 * p;
    let ef = e as f64;
    ef * LN2_HI + (series + ef * LN2_LO)
}

/// Arctangent.
pub fn atan(t: f64) -> f64 {
    if t.is_nan() {
        return t;
    }
    let neg = t < 0.0;
    let a = t.abs();
    let (base, mut u) = if a > 1.0 { (FRAC_PI_2, -1.0 / a) } else { (0.0, a) };
    // Three argument halvings: atan u = 2 atan(u / (1 + √(1 + u²))).
    for _ in 0..3 {
        u /= 1.0 + (1.0 + u * u).sqrt();
    }
    let z = u * u;
    let mut p = -1.0 / 21.0;
    for n in (1..=9).rev() {
        let c = 1.0 / (2 * n + 1) as f64;
        p = if n % 2 == 1 { -c } else { c } + z * p;
    }
    let r = base + 8.0 * (u + u * z * p);
    if neg {
        -r
    } else {
        r
    }
}

/// Angle of the point (x, y), in (−π, π].
pub fn atan2(y: f64, x: f64) -> f64 {
    if x.is_nan() || y.is_nan() {
        return f64::NAN;
    }
    if x == 0.0 {
        return if y > 0.0 {
            FRAC_PI_2
        } else if y < 0.0 {
            -FRAC_PI_2
        } else {
            0.0
        };
    }
    let a = atan(y / x);
    if x > 0.0 {
        a
    } else if y >= 0.0 {
        a + PI
    } else {
        a - PI
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn dmath_matches_std() {
        let mut x = -200.0;
        while x < 200.0 {
            let (s, c) = sin_cos(x);
            assert!((s - x.sin()).abs() < 1e-15 * (1.0 + x.abs()), "sin {x}");
            assert!((c - x.cos()).abs() < 1e-15 * (1.0 + x.abs()), "cos {x}");
            x += 0.01237;
        }
        for &x in &[1e-300, 1e-20, 1e-5, 0.3, 0.7, 1.0, 1.4, 2.0, 3.0, 10.0, 1e10, 1e300, 5e-324] {
            assert!((ln(x) - x.ln()).abs() <= 2e-16 * x.ln().abs().max(1.0), "ln {x}");
        }
        let mut u = 1e-6;
        while u <= 1.0 {
            assert!((ln(u) - u.ln()).abs() < 1e-15 * u.ln().abs().max(1.0), "ln {u}");
            u *= 1.0137;
        }
        for i in 0..400 {
            let a = -3.1 + i as f64 * 0.0155;
            for r in [1e-3, 1.0, 7.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                assert!((atan2(y, x) - y.atan2(x)).abs() < 1e-15, "atan2 {y} {x}");
            }
        }
        assert_eq!(atan2(0.0, -1.0), std::f64::consts::PI);
        assert_eq!(atan2(1.0, 0.0), std::f64::consts::FRAC_PI_2);
        assert!((atan(1e12) - 1e12f64.atan()).abs() < 1e-15);
    }
}

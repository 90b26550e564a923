//! The quantile of a falling tail: the `x` at which a tail probability
//! `P(X > x)`, falling from 1 towards 0, crosses a chance `p`. The stillness
//! tests' χ(3) allowance (`pose`) and the alignment's Student-t widening
//! (`analysis::alignment`) both need one.

/// The `x` in `lo..=hi` with `tail(x) = p`, for a `tail` that falls
/// continuously across the bracket (`tail(lo) > p ≥ tail(hi)`), whose
/// density (`−tail'`) is `density`, starting from `x0` (clamped into the
/// bracket).
///
/// Newton's method on `ln tail(x) − ln p`, whose slope is
/// `−density/tail`: for a log-concave density (a normal's, a χ's) that
/// function is concave, so from any start the iterates after the first lie
/// at or beyond the root and fall to it quadratically, a few steps from a
/// start near it. Each value of `tail` also narrows the bracket, and a step
/// that would leave it (a density that is not log-concave, such as
/// Student's t, far from the root) bisects it instead, so the result is
/// within the bracket whatever the tail. It stops when a step moves `x` by
/// less than `1e-13` of itself (the bisection it replaces, 60 halvings of
/// 0..40, left 4·10⁻¹⁷), or after 200 evaluations.
pub fn falling_tail_quantile(tail: impl Fn(f64) -> f64, density: impl Fn(f64) -> f64, p: f64, lo: f64, hi: f64, x0: f64) -> f64 {
    let (mut lo, mut hi) = (lo, hi);
    let target = p.ln();
    let mut x = x0.clamp(lo, hi);
    for _ in 0..200 {
        let t = tail(x);
        if t > p {
            lo = x;
        } else {
            hi = x;
        }
        let slope = -density(x) / t;
        let step = (target - t.ln()) / slope;
        let next = x + step;
        let next = if step.is_finite() && (lo..=hi).contains(&next) { next } else { 0.5 * (lo + hi) };
        let moved = (next - x).abs();
        x = next;
        if moved <= 1e-13 * x.abs() || hi - lo <= 1e-13 * hi.abs() {
            break;
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::falling_tail_quantile;

    /// The normal's upper tail and density.
    fn normal_tail(x: f64) -> f64 {
        0.5 * libm::erfc(x / std::f64::consts::SQRT_2)
    }
    fn normal_density(x: f64) -> f64 {
        (-x * x / 2.0).exp() / (2.0 * std::f64::consts::PI).sqrt()
    }

    #[test]
    fn the_normal_quantiles_of_the_tables() {
        // Φ⁻¹(1 − p) from the standard tables.
        for (p, z) in [(0.5, 0.0), (0.158_655_253_931_457, 1.0), (0.001_349_898_031_630_1, 3.0), (2.866_515_718_791_9e-7, 5.0), (0.025, 1.959_963_984_540_054)] {
            for x0 in [0.0, 2.0, 9.0] {
                let q = falling_tail_quantile(normal_tail, normal_density, p, -40.0, 40.0, x0);
                assert!((q - z).abs() < 1e-9, "p {p} from {x0}: {q} against {z}");
            }
        }
    }

    #[test]
    fn a_tail_that_is_not_log_concave_stays_in_its_bracket() {
        // Cauchy: P(X > x) = 1/2 − atan(x)/π, whose density is not log-concave.
        let tail = |x: f64| 0.5 - x.atan() / std::f64::consts::PI;
        let density = |x: f64| 1.0 / (std::f64::consts::PI * (1.0 + x * x));
        for p in [0.3, 1e-3, 1e-6] {
            let want = (std::f64::consts::PI * (0.5 - p)).tan();
            let q = falling_tail_quantile(tail, density, p, 0.0, 1e7, 0.0);
            assert!((q / want - 1.0).abs() < 1e-9, "p {p}: {q} against {want}");
        }
    }
}

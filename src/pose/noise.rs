//! The χ(3) quantile that noise allows a 3-vector, and a sensor's noise
//! pooled over still runs (see [`super::PoseConfig::still_false_alarm`]).

use super::Moments3;
use crate::solve::quantile::falling_tail_quantile;

/// The length `k` that a 3-vector of independent standard normal components
/// exceeds with chance `p` (the χ distribution's quantile with 3 degrees of
/// freedom): P(χ₃ > k) = erfc(k/√2) + √(2/π)·k·e^(−k²/2), whose density is
/// √(2/π)·k²·e^(−k²/2), solved by Newton's method
/// ([`falling_tail_quantile`], within 10⁻¹³ of itself) from the
/// asymptote's `k² = 2(ln(1/p) + ln √(2/π) + ln k)` at `k = √(2 ln(1/p))`,
/// a few hundredths from the root at the chances used (10⁻⁶ over a run's
/// cycles): three or four steps, where a bisection over 0..40 took 60.
pub(super) fn chi3_quantile(p: f64) -> f64 {
    if !(p > 0.0) {
        return f64::INFINITY;
    }
    if p >= 1.0 {
        return 0.0;
    }
    let c = (2.0 / std::f64::consts::PI).sqrt();
    let tail = |k: f64| libm::erfc(k / std::f64::consts::SQRT_2) + c * k * libm::exp(-k * k / 2.0);
    let density = |k: f64| c * k * k * libm::exp(-k * k / 2.0);
    let l = -p.ln();
    let k1 = (2.0 * l).sqrt();
    let k0 = (2.0 * (l + c.ln() + k1.ln())).max(0.0).sqrt();
    falling_tail_quantile(tail, density, p, 0.0, 40.0, k0)
}

/// A sensor's noise in one quantity, pooled over still runs: their sums of
/// squared deviations from each run's own mean (all axes) and degrees of
/// freedom, each run weighed down as later ones come (see
/// [`PoseConfig::noise_ms`]).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Noise {
    pub(super) m2: f64,
    pub(super) dof: f64,
}

impl Noise {
    pub(super) fn of(m: &Moments3) -> Noise {
        Noise { m2: m.m2.iter().sum(), dof: 3.0 * m.n.saturating_sub(1) as f64 }
    }
    /// Takes a finished run's samples in, the earlier runs weighing `keep`.
    pub(super) fn fold(&mut self, run: &Moments3, keep: f64) {
        let r = Noise::of(run);
        if r.m2.is_finite() {
            *self = Noise { m2: keep * self.m2 + r.m2, dof: keep * self.dof + r.dof };
        }
    }
    /// The per-axis variance, the current run's samples `run` included.
    pub(super) fn var(&self, run: &Moments3) -> Option<f64> {
        let r = Noise::of(run);
        let v = (self.m2 + r.m2) / (self.dof + r.dof);
        (v.is_finite() && v >= 0.0).then_some(v)
    }
}
/// The χ(3) allowance of a still run of `cycles` cycles at the false-alarm
/// chance `false_alarm` over it, kept while the run's length stays: each
/// sensor's tests of a cycle ask for it, and each is a root of an erfc.
#[derive(Debug, Clone, Default)]
pub(super) struct Chi3Memo(std::cell::Cell<Option<(u64, f64)>>);

impl Chi3Memo {
    pub(super) fn at(&self, cycles: u64, false_alarm: f64) -> f64 {
        match self.0.get() {
            Some((k, q)) if k == cycles => q,
            _ => {
                let q = chi3_quantile(false_alarm / cycles as f64);
                self.0.set(Some((cycles, q)));
                q
            }
        }
    }
}


//! The exact curl-free Gaussian process (full rank, `O(n³)`): the reference
//! the reduced-rank map is checked against on small data sets.
//!
//! Source: Solin et al., "Modeling and interpolation of the ambient magnetic
//! field by Gaussian processes", IEEE T-RO 34(4), 2018, Sec. III: with the
//! potential's covariance `σ² exp(−r²/(2l²))`, `σ = σ_B l`, and the field
//! `B = −∇φ`, the field's covariance is
//!
//! `Cov(B(x), B(x')) = σ_B² exp(−|d|²/(2l²)) (I − d d'/l²) + σ_lin² I`, `d = x − x'`,
//!
//! the second term being the constant (Earth's) field's prior.

use nalgebra::{DMatrix, DVector};

use super::fit::{cholesky, FitConfig, Hyper};
use super::Sample;
use crate::error::{Error, ErrorKind, Result};

/// Most samples the exact GP takes (its matrix is `3n × 3n`).
pub const MAX_EXACT: usize = 3000;

/// The exact GP conditioned on samples.
pub struct ExactGp {
    hyper: Hyper,
    linear_prior_ut: f64,
    positions: Vec<[f64; 3]>,
    alpha: DVector<f64>,
}

fn block(h: &Hyper, lin2: f64, x: &[f64; 3], y: &[f64; 3]) -> [[f64; 3]; 3] {
    let d = [x[0] - y[0], x[1] - y[1], x[2] - y[2]];
    let l2 = h.length_scale_m * h.length_scale_m;
    let e =
        h.magnitude_ut.powi(2) * (-(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / (2.0 * l2)).exp();
    let mut k = [[0.0; 3]; 3];
    for a in 0..3 {
        for b in 0..3 {
            let delta = if a == b { 1.0 } else { 0.0 };
            k[a][b] = e * (delta - d[a] * d[b] / l2) + lin2 * delta;
        }
    }
    k
}

impl ExactGp {
    /// Conditions the exact GP on `samples` (vector samples, µT).
    pub fn fit(samples: &[Sample], hyper: &Hyper, cfg: &FitConfig) -> Result<ExactGp> {
        hyper.check()?;
        let n = samples.len();
        if n == 0 || n > MAX_EXACT {
            return Err(Error::new(
                ErrorKind::BadConfig,
                format!("the exact GP takes 1..={MAX_EXACT} samples, got {n}"),
            ));
        }
        let lin2 = cfg.linear_prior_ut.powi(2);
        let mut k = DMatrix::zeros(3 * n, 3 * n);
        for i in 0..n {
            for j in 0..=i {
                let b = block(hyper, lin2, &samples[i].position_m, &samples[j].position_m);
                for a in 0..3 {
                    for c in 0..3 {
                        k[(3 * i + a, 3 * j + c)] = b[a][c];
                        k[(3 * j + c, 3 * i + a)] = b[a][c];
                    }
                }
            }
        }
        for d in 0..3 * n {
            k[(d, d)] += hyper.noise_ut.powi(2);
        }
        let l = cholesky(k)?;
        let mut alpha = DVector::from_iterator(3 * n, samples.iter().flat_map(|s| s.value_ut));
        l.solve_lower_triangular_mut(&mut alpha);
        l.tr_solve_lower_triangular_mut(&mut alpha);
        Ok(ExactGp {
            hyper: *hyper,
            linear_prior_ut: cfg.linear_prior_ut,
            positions: samples.iter().map(|s| s.position_m).collect(),
            alpha,
        })
    }

    /// The posterior mean of the field at `x` (m), µT.
    pub fn mean(&self, x: &[f64; 3]) -> [f64; 3] {
        let lin2 = self.linear_prior_ut.powi(2);
        let mut out = [0.0; 3];
        for (i, p) in self.positions.iter().enumerate() {
            let b = block(&self.hyper, lin2, x, p);
            for a in 0..3 {
                for c in 0..3 {
                    out[a] += b[a][c] * self.alpha[3 * i + c];
                }
            }
        }
        out
    }
}

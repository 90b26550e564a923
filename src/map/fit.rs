//! The posterior of the basis weights for given hyperparameters: one
//! Cholesky factorisation of an `M × M` matrix.
//!
//! Source: Solin & Särkkä, "Hilbert space methods for reduced-rank Gaussian
//! process regression", Stat. Comput. 30, 2020, Sec. 4 (the weights' posterior
//! and the marginal likelihood of the reduced-rank model), applied to the
//! curl-free model of Solin et al., IEEE T-RO 34(4), 2018, Sec. III.
//!
//! With the prior `θ ~ N(0, Λ)` (`Λ_jj = S(√λ_j)` for the eigenfunctions,
//! `σ_lin²` for the linear part), the posterior is `θ | y ~ N(θ̂, σ_n² Z⁻¹)`,
//! `Z = Φ'Φ + σ_n² Λ⁻¹`, `θ̂ = Z⁻¹ Φ'y`. It is computed in the scaled form
//! `Z̃ = Λ^½ Φ'Φ Λ^½ + σ_n² I = L L'` (no `Λ⁻¹`, which overflows for the
//! high frequencies): `θ̂ = Λ^½ Z̃⁻¹ Λ^½ Φ'y`, and
//!
//! `log p(y) = −½ [ (N − M) log σ_n² + log det Z̃ + (y'y − b'Z̃⁻¹b)/σ_n² + N log 2π ]`,
//! `b = Λ^½ Φ'y`.
//!
//! The vector model's potential has the SE covariance `σ² exp(−r²/(2l²))`
//! with `σ = σ_B l`, so that `σ_B` (the "magnitude", µT) is the prior
//! standard deviation of each field component of the anomaly.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::accumulate::NormalEquations;
use super::basis::{se_spectral_density, Basis};
use super::{MapKind, Quantity};
use crate::error::{Error, ErrorKind, Result};

/// The hyperparameters of one model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hyper {
    /// Prior standard deviation of the field's anomaly (of each component for
    /// a vector map, of the quantity for a heading-free one), µT.
    pub magnitude_ut: f64,
    /// Length scale of the squared-exponential covariance, m.
    pub length_scale_m: f64,
    /// Standard deviation of the measurement noise of each value, µT.
    pub noise_ut: f64,
}

impl Hyper {
    pub fn check(&self) -> Result<()> {
        let ok = |v: f64| v > 0.0 && v.is_finite();
        if ok(self.magnitude_ut) && ok(self.length_scale_m) && ok(self.noise_ut) {
            Ok(())
        } else {
            Err(Error::new(
                ErrorKind::BadConfig,
                "hyperparameters must be positive and finite",
            ))
        }
    }
}

/// Settings of a fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitConfig {
    /// Prior standard deviation of the constant part (the Earth's field for a
    /// vector map, each quantity's mean for a heading-free one), µT.
    pub linear_prior_ut: f64,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            linear_prior_ut: 100.0,
        }
    }
}

/// One fitted model: the posterior of its weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// What it maps: `[Bx, By, Bz]` for the vector model, one quantity otherwise.
    pub quantities: Vec<Quantity>,
    pub hyper: Hyper,
    /// The posterior mean `θ̂` (`M` values: the `m` basis weights, then the
    /// linear part in µT).
    pub weights: DVector<f64>,
    /// `Λ^½`, the prior standard deviation of each weight.
    pub prior_sd: DVector<f64>,
    /// The lower Cholesky factor `L` of `Z̃ = Λ^½ Φ'Φ Λ^½ + σ_n² I`; the
    /// posterior covariance of `θ` is `σ_n² Λ^½ (L L')⁻¹ Λ^½`.
    pub chol: DMatrix<f64>,
    /// The log marginal likelihood of the training data, nats.
    pub log_likelihood: f64,
    /// `κ`, the model's own error as a fraction of the anomaly it draws
    /// (dimensionless), cross-validated on its training survey
    /// ([`super::crossval`]); None when not estimated (change detection then
    /// takes [`super::change::DEFAULT_RELATIVE_MODEL_ERROR`]).
    pub relative_model_error: Option<f64>,
}

/// A fitted map: the basis and one or three models.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    pub kind: MapKind,
    pub basis: Basis,
    pub config: FitConfig,
    /// One model (vector) or three (`b_total, b_vertical, b_horizontal`).
    pub models: Vec<Model>,
}

/// `Λ^½` of a model: prior standard deviations of the weights.
pub fn prior_sd(basis: &Basis, kind: MapKind, hyper: &Hyper, cfg: &FitConfig) -> DVector<f64> {
    let m = basis.len();
    let l = hyper.length_scale_m;
    let sigma2 = match kind {
        MapKind::Vector => (hyper.magnitude_ut * l) * (hyper.magnitude_ut * l),
        MapKind::HeadingFree => hyper.magnitude_ut * hyper.magnitude_ut,
    };
    let lin = if kind == MapKind::Vector { 3 } else { 1 };
    let mut sd = DVector::zeros(m + lin);
    for j in 0..m {
        sd[j] = se_spectral_density(sigma2, l, basis.lambda(j)).sqrt();
    }
    for k in 0..lin {
        sd[m + k] = cfg.linear_prior_ut;
    }
    sd
}

/// Columns per block of [`cholesky`].
const CHOL_BLOCK: usize = 64;

/// Lower Cholesky factor of a symmetric positive definite matrix (the one
/// place the dense factorisation is chosen; docs/map.md says why).
///
/// Blocked, right-looking, as LAPACK's `dpotrf` (E. Anderson et al., "LAPACK
/// Users' Guide", 3rd ed., SIAM 1999, Sec. 3.4.1): for each block column,
/// factor the diagonal block (nalgebra's Cholesky), solve the panel below it
/// (`L21 = A21 L11'⁻¹`, as a product with the inverse of the small
/// triangle) and update the lower triangle of the trailing matrix
/// (`A22 −= L21 L21'`, one product per block column below the diagonal, as
/// `dsyrk` does: half the work of the whole square). Every product is
/// nalgebra's, i.e. matrixmultiply's blocked kernels, at no size cost.
pub fn cholesky(mut a: DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let singular = || Error::new(ErrorKind::Singular, "the map's normal matrix is not positive definite");
    if a.ncols() != n {
        return Err(singular());
    }
    let mut k = 0;
    while k < n {
        let b = CHOL_BLOCK.min(n - k);
        let l11 = nalgebra::Cholesky::new(a.view((k, k), (b, b)).clone_owned()).ok_or_else(singular)?.unpack();
        a.view_mut((k, k), (b, b)).copy_from(&l11);
        let rest = n - k - b;
        if rest > 0 {
            // L21 = A21 L11'⁻¹; L11⁻¹ by b triangular solves.
            let inv = l11.solve_lower_triangular(&DMatrix::identity(b, b)).ok_or_else(singular)?;
            let l21 = a.view((k + b, k), (rest, b)) * inv.transpose();
            a.view_mut((k + b, k), (rest, b)).copy_from(&l21);
            let l21t = l21.transpose();
            // The lower triangle of A22 −= L21 L21', block column by block column.
            let mut j = 0;
            while j < rest {
                let w = b.min(rest - j);
                let mut c = a.view_mut((k + b + j, k + b + j), (rest - j, w));
                c.gemm(-1.0, &l21.rows(j, rest - j), &l21t.columns(j, w), 1.0);
                j += w;
            }
        }
        k += b;
    }
    // Zero the strict upper triangle: only L is returned.
    for j in 1..n {
        for i in 0..j {
            a[(i, j)] = 0.0;
        }
    }
    if !a.iter().all(|v| v.is_finite()) {
        return Err(singular());
    }
    Ok(a)
}

/// The scaled system of one model: `L`, `b = Λ^½ Φ'y` and `Z̃⁻¹ b`.
pub(crate) struct Solved {
    pub chol: DMatrix<f64>,
    pub prior_sd: DVector<f64>,
    pub alpha: DVector<f64>,
    pub log_likelihood: f64,
}

pub(crate) fn solve(
    ne: &NormalEquations,
    basis: &Basis,
    kind: MapKind,
    hyper: &Hyper,
    cfg: &FitConfig,
) -> Result<Solved> {
    hyper.check()?;
    let sd = prior_sd(basis, kind, hyper, cfg);
    let big = sd.len();
    if ne.ata.nrows() != big || ne.aty.len() != big {
        return Err(Error::new(
            ErrorKind::BadConfig,
            "normal equations and basis differ in size",
        ));
    }
    let s2 = hyper.noise_ut * hyper.noise_ut;
    let mut z = DMatrix::zeros(big, big);
    for k in 0..big {
        for j in 0..big {
            z[(j, k)] = sd[j] * ne.ata[(j, k)] * sd[k];
        }
        z[(k, k)] += s2;
    }
    let chol = cholesky(z)?;
    let b = ne.aty.component_mul(&sd);
    let mut v = b.clone();
    // v = L⁻¹ b, alpha = L'⁻¹ v
    chol.solve_lower_triangular_mut(&mut v);
    let quad = v.norm_squared();
    let mut alpha = v;
    chol.tr_solve_lower_triangular_mut(&mut alpha);
    let logdet: f64 = 2.0 * (0..big).map(|k| libm::log(chol[(k, k)])).sum::<f64>();
    let n = ne.n_obs as f64;
    let resid = (ne.yty - quad).max(0.0);
    let ll = -0.5
        * ((n - big as f64) * libm::log(s2)
            + logdet
            + resid / s2
            + n * libm::log(2.0 * std::f64::consts::PI));
    if !ll.is_finite() {
        return Err(Error::new(
            ErrorKind::NotFinite,
            "the marginal likelihood is not finite",
        ));
    }
    Ok(Solved {
        chol,
        prior_sd: sd,
        alpha,
        log_likelihood: ll,
    })
}

/// The log marginal likelihood of the data for these hyperparameters.
pub fn log_likelihood(
    ne: &NormalEquations,
    basis: &Basis,
    kind: MapKind,
    hyper: &Hyper,
    cfg: &FitConfig,
) -> Result<f64> {
    Ok(solve(ne, basis, kind, hyper, cfg)?.log_likelihood)
}

/// The posterior of one model for given hyperparameters.
pub fn fit_model(
    ne: &NormalEquations,
    basis: &Basis,
    kind: MapKind,
    quantities: Vec<Quantity>,
    hyper: &Hyper,
    cfg: &FitConfig,
) -> Result<Model> {
    if ne.n_obs == 0 {
        return Err(Error::new(
            ErrorKind::TooFewVectors,
            "a map needs at least one sample",
        ));
    }
    let s = solve(ne, basis, kind, hyper, cfg)?;
    let weights = s.alpha.component_mul(&s.prior_sd);
    Ok(Model {
        quantities,
        hyper: *hyper,
        weights,
        prior_sd: s.prior_sd,
        chol: s.chol,
        log_likelihood: s.log_likelihood,
        relative_model_error: None,
    })
}

/// A map from the normal equations of every model (as
/// [`super::accumulate::Accumulator::normal_equations`] gives them) and one
/// set of hyperparameters per model.
pub fn fit_map(
    kind: MapKind,
    basis: &Basis,
    normals: &[NormalEquations],
    hyper: &[Hyper],
    cfg: &FitConfig,
) -> Result<Map> {
    let want = if kind == MapKind::Vector { 1 } else { 3 };
    if normals.len() != want || hyper.len() != want {
        return Err(Error::new(
            ErrorKind::BadConfig,
            format!("a {kind:?} map has {want} model(s)"),
        ));
    }
    let q = kind.quantities();
    let models = (0..want)
        .map(|k| {
            let quantities = if kind == MapKind::Vector {
                q.to_vec()
            } else {
                vec![q[k]]
            };
            fit_model(&normals[k], basis, kind, quantities, &hyper[k], cfg)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Map {
        kind,
        basis: basis.clone(),
        config: *cfg,
        models,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::accumulate::{features, Accumulator};
    use crate::map::basis::Domain;
    use crate::map::Sample;

    fn data() -> (Basis, Vec<Sample>) {
        let dom = Domain {
            center_m: [0.0, 0.0, 0.5],
            half_extent_m: [2.0, 1.5, 1.0],
        };
        let pts: Vec<Sample> = (0..40)
            .map(|i| {
                let t = i as f64;
                Sample {
                    position_m: [
                        1.5 * (0.37 * t).sin(),
                        (0.91 * t).cos(),
                        0.5 + 0.4 * (1.3 * t).sin(),
                    ],
                    value_ut: [20.0 + (0.5 * t).sin(), 1.0, -40.0 + 0.1 * t],
                }
            })
            .collect();
        (Basis::new(dom, 30).expect("basis"), pts)
    }

    #[test]
    fn the_scaled_posterior_equals_the_textbook_one_and_the_likelihood_the_dense_one() {
        let (basis, pts) = data();
        let h = Hyper {
            magnitude_ut: 2.0,
            length_scale_m: 0.7,
            noise_ut: 0.3,
        };
        let cfg = FitConfig::default();
        let mut acc = Accumulator::new(basis.clone(), MapKind::Vector);
        pts.iter().for_each(|s| acc.add(s).expect("add"));
        let ne = &acc.normal_equations()[0];
        let model = fit_model(ne, &basis, MapKind::Vector, vec![], &h, &cfg).expect("fit");
        // θ̂ = (Φ'Φ + σ² Λ⁻¹)⁻¹ Φ'y
        let sd = prior_sd(&basis, MapKind::Vector, &h, &cfg);
        let mut z = ne.ata.clone();
        for k in 0..sd.len() {
            z[(k, k)] += h.noise_ut.powi(2) / sd[k].powi(2);
        }
        let theta = z.clone().lu().solve(&ne.aty).expect("solve");
        assert!((&theta - &model.weights).amax() < 1e-8 * theta.amax());
        // log N(y; 0, Φ Λ Φ' + σ² I) densely.
        let rows: Vec<Vec<f64>> = pts
            .iter()
            .flat_map(|s| features(&basis, MapKind::Vector, &s.position_m))
            .collect();
        let n = rows.len();
        let phi = DMatrix::from_fn(n, sd.len(), |i, j| rows[i][j]);
        let lam = DMatrix::from_diagonal(&sd.map(|v| v * v));
        let k = &phi * lam * phi.transpose() + DMatrix::identity(n, n) * h.noise_ut.powi(2);
        let y = DVector::from_iterator(n, pts.iter().flat_map(|s| s.value_ut));
        let ch = nalgebra::Cholesky::new(k).expect("spd");
        let ll = -0.5
            * (y.dot(&ch.solve(&y))
                + 2.0 * ch.l().diagonal().map(f64::ln).sum()
                + n as f64 * (2.0 * std::f64::consts::PI).ln());
        assert!(
            (ll - model.log_likelihood).abs() < 1e-6 * ll.abs(),
            "{ll} vs {}",
            model.log_likelihood
        );
    }

    #[test]
    fn the_blocked_cholesky_equals_the_unblocked_one() {
        for n in [1usize, 5, 64, 65, 150] {
            let a = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
            let spd = &a * a.transpose() + DMatrix::identity(n, n) * n as f64;
            let l = cholesky(spd.clone()).expect("spd");
            let want = nalgebra::Cholesky::new(spd.clone()).expect("spd").unpack();
            assert!((&l - &want).amax() < 1e-10 * want.amax(), "n = {n}");
        }
        let mut bad = DMatrix::identity(70, 70);
        bad[(68, 68)] = -1.0;
        assert!(cholesky(bad).is_err());
    }

    #[test]
    fn bad_hyperparameters_and_empty_data_are_errors() {
        let (basis, _) = data();
        let mut acc = Accumulator::new(basis.clone(), MapKind::Vector);
        let ne = &acc.normal_equations()[0];
        let h = Hyper {
            magnitude_ut: 1.0,
            length_scale_m: 1.0,
            noise_ut: 0.1,
        };
        assert!(fit_model(
            ne,
            &basis,
            MapKind::Vector,
            vec![],
            &h,
            &FitConfig::default()
        )
        .is_err());
        let bad = Hyper {
            noise_ut: f64::NAN,
            ..h
        };
        assert!(bad.check().is_err());
    }
}

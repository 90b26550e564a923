//! Intrinsic calibration by ellipsoid fit: in a homogeneous field (or under
//! gravity at rest) a sensor's true vectors have constant length, so its raw
//! vectors `x = G v + o` lie on an ellipsoid. The fit finds the offset `o`
//! (hard iron / bias) and a symmetric matrix `W` with `‖W (x − o)‖ = 1`.
//!
//! With `G` symmetric positive definite (physically, soft-iron and gain
//! matrices are; see e.g. J. F. Vasconcelos et al., "Geometric approach to
//! strapdown magnetometer calibration in sensor frame", IEEE TAES 2011), the
//! symmetric solution is `W = G⁻¹ / |v|` exactly, so the calibrated vectors
//! keep the sensor's own axes and the rotation between sensors stays
//! identifiable. The fit minimises the geometric-like residual
//! `‖W (x − o)‖ − 1` by Levenberg–Marquardt from an algebraic sphere fit,
//! with three nested models (full ellipsoid, axis-aligned, sphere); the
//! richest model whose parameters the points determine is returned, so data
//! that cannot identify a full soft-iron matrix (too few directions) is not
//! over-fitted. Outliers are rejected by a robust (MAD) residual threshold.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, ErrorKind, Result};

/// The nested models, richest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Model {
    /// Offset and full symmetric matrix (9 parameters).
    Ellipsoid,
    /// Offset and one gain per axis (6 parameters).
    Diagonal,
    /// Offset and one radius (4 parameters).
    Sphere,
}

impl Model {
    fn params(self) -> usize {
        match self {
            Model::Ellipsoid => 9,
            Model::Diagonal => 6,
            Model::Sphere => 4,
        }
    }
    fn simpler(self) -> Option<Model> {
        match self {
            Model::Ellipsoid => Some(Model::Diagonal),
            Model::Diagonal => Some(Model::Sphere),
            Model::Sphere => None,
        }
    }
}

/// Settings of the fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EllipsoidConfig {
    /// Residuals beyond this many robust standard deviations (1.4826 × MAD)
    /// are outliers.
    pub outlier_sigma: f64,
    /// Floor of the outlier threshold, relative to the radius (so clean,
    /// nearly noise-free data loses no points).
    pub outlier_floor_rel: f64,
    /// A model is identified when the standard error of every offset
    /// component is below this fraction of the radius…
    pub max_offset_sigma_rel: f64,
    /// …and the standard error of every element of the normalised matrix
    /// `W · radius` is below this.
    pub max_shape_sigma: f64,
    /// Noise floor used for those standard errors, relative to the radius
    /// (nearly noise-free data must not make an ill-posed fit look certain).
    pub noise_floor_rel: f64,
    /// Levenberg–Marquardt iterations.
    pub max_iterations: usize,
}

impl Default for EllipsoidConfig {
    fn default() -> Self {
        EllipsoidConfig {
            outlier_sigma: 5.0,
            outlier_floor_rel: 2e-3,
            max_offset_sigma_rel: 0.01,
            max_shape_sigma: 0.01,
            noise_floor_rel: 2e-4,
            max_iterations: 50,
        }
    }
}

/// A fitted ellipsoid.
#[derive(Debug, Clone, PartialEq)]
pub struct EllipsoidFit {
    /// Centre `o`, in the input's units (hard-iron offset, accelerometer bias).
    pub offset: Vector3<f64>,
    /// Symmetric `W` with `‖W (x − o)‖ = 1` on the surface (units 1/input).
    pub w: Matrix3<f64>,
    /// Geometric-mean radius `det(W)^(-1/3)`, in the input's units.
    pub radius: f64,
    pub model: Model,
    /// RMS of `(‖W (x − o)‖ − 1) · radius` over the inliers, input units.
    pub residual_rms: f64,
    /// Standard errors of the offset components, input units.
    pub offset_sigma: Vector3<f64>,
    /// Largest standard error of an element of `W · radius` (dimensionless).
    pub shape_sigma: f64,
    /// `true` for the points used, `false` for the outliers.
    pub inliers: Vec<bool>,
    /// Where the fit worked: points were `(x − centre) / scale`.
    pub centre: Vector3<f64>,
    pub scale: f64,
    /// `(J'J)⁻¹` of the parameters in those coordinates (offset, then the
    /// model's matrix slots; unused slots 0), per unit of a point's relative
    /// residual variance: the parameters' covariance is this times it.
    pub param_cov_unit: SMatrix<f64, 9, 9>,
    /// The residual variance per point relative to the radius,
    /// `Σ r² / (points − parameters)`, not floored.
    pub residual_var_rel: f64,
}

impl EllipsoidFit {
    /// Number of points rejected as outliers.
    pub fn outliers(&self) -> usize {
        self.inliers.iter().filter(|&&b| !b).count()
    }

    /// `W · radius`: det 1, calibrated vectors keep the geometric-mean length.
    pub fn unit_det_matrix(&self) -> Matrix3<f64> {
        self.w * self.radius
    }

    /// `‖W (x − o)‖` for a point: 1 on the fitted surface.
    pub fn normalised_length(&self, x: &Vector3<f64>) -> f64 {
        (self.w * (x - self.offset)).norm()
    }

    /// The calibrated vector `W (x − o)` of a point (length 1 on the
    /// surface) and its Jacobian by the fit's parameters (as
    /// [`EllipsoidFit::param_cov_unit`] orders them): with `σ²` a point's
    /// relative residual variance, the calibration's error at `x` has the
    /// covariance `J · param_cov_unit · J' · σ²`.
    pub fn calibrated_jacobian(&self, x: &Vector3<f64>) -> (Vector3<f64>, SMatrix<f64, 3, 9>) {
        let s = self.scale.max(1e-300);
        let wn = self.w * s;
        let d = (x - self.offset) / s;
        let c = wn * d;
        let mut j = SMatrix::<f64, 3, 9>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-wn));
        match self.model {
            Model::Sphere => j.set_column(3, &d),
            Model::Diagonal | Model::Ellipsoid => {
                for a in 0..3 {
                    j[(a, 3 + a)] = d[a];
                }
                if self.model == Model::Ellipsoid {
                    for (k, (a, b)) in [(0usize, 1usize), (0, 2), (1, 2)].into_iter().enumerate() {
                        j[(a, 6 + k)] = d[b];
                        j[(b, 6 + k)] = d[a];
                    }
                }
            }
        }
        (c, j)
    }
}

/// Fits the richest identified model no richer than `max_model`.
///
/// `weights` (same length as `points`, ≥ 0) weigh the residuals; `None`
/// weighs all alike. Fails with [`ErrorKind::TooFewVectors`] when there are
/// fewer points than the sphere needs, [`ErrorKind::NotFinite`] for NaN
/// input and [`ErrorKind::Degenerate`] when even the sphere is not
/// determined (all points in one direction or on one circle).
pub fn fit(
    points: &[Vector3<f64>],
    weights: Option<&[f64]>,
    max_model: Model,
    cfg: &EllipsoidConfig,
) -> Result<EllipsoidFit> {
    if points.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::new(ErrorKind::NotFinite, "a point holds NaN or infinity"));
    }
    if let Some(w) = weights {
        if w.len() != points.len() || w.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(Error::new(ErrorKind::BadConfig, "weights must be finite, ≥ 0, one per point"));
        }
    }
    if points.len() < Model::Sphere.params() + 1 {
        return Err(Error::new(
            ErrorKind::TooFewVectors,
            format!("an ellipsoid fit needs at least 5 points, got {}", points.len()),
        ));
    }
    // Work in normalised coordinates: centred on the mean, unit RMS spread.
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let spread = (points.iter().map(|p| (p - mean).norm_squared()).sum::<f64>() / n).sqrt();
    if !(spread > 0.0) || !spread.is_finite() {
        return Err(Error::new(ErrorKind::Degenerate, "all points are equal"));
    }
    let pts: Vec<Vector3<f64>> = points.iter().map(|p| (p - mean) / spread).collect();
    let base_w: Vec<f64> = match weights {
        Some(w) => w.to_vec(),
        None => vec![1.0; pts.len()],
    };

    let mut model = max_model;
    let mut last_err;
    loop {
        match fit_model(&pts, &base_w, model, cfg) {
            Ok(mut f) => {
                // Back to input units.
                f.offset = f.offset * spread + mean;
                f.w /= spread;
                f.radius *= spread;
                f.residual_rms *= spread;
                f.offset_sigma *= spread;
                f.centre = mean;
                f.scale = spread;
                return Ok(f);
            }
            Err(e) => last_err = e,
        }
        match model.simpler() {
            Some(m) => model = m,
            None => return Err(last_err),
        }
    }
}

/// Inlier mask: residuals (relative to the radius) within
/// `outlier_sigma` robust standard deviations of the current inliers.
fn robust_mask(r: &[f64], mask: &[bool], cfg: &EllipsoidConfig) -> Vec<bool> {
    let mut abs: Vec<f64> = r.iter().zip(mask).filter(|(_, &m)| m).map(|(v, _)| v.abs()).collect();
    if abs.is_empty() {
        return mask.to_vec();
    }
    let k = abs.len() / 2;
    let mad = *abs.select_nth_unstable_by(k, f64::total_cmp).1 * 1.4826;
    let thr = (cfg.outlier_sigma * mad).max(cfg.outlier_floor_rel);
    r.iter().map(|v| v.abs() <= thr).collect()
}

/// Algebraic sphere fit `‖x‖² = 2 o·x + c` (linear), the starting point.
fn sphere_init(pts: &[Vector3<f64>], w: &[f64], mask: &[bool]) -> Option<(Vector3<f64>, f64)> {
    let mut ata = nalgebra::Matrix4::<f64>::zeros();
    let mut atb = nalgebra::Vector4::<f64>::zeros();
    for ((p, &wi), _) in pts.iter().zip(w).zip(mask).filter(|(_, &m)| m) {
        let a = nalgebra::Vector4::new(2.0 * p.x, 2.0 * p.y, 2.0 * p.z, 1.0);
        ata += wi * a * a.transpose();
        atb += wi * a * p.norm_squared();
    }
    let sol = ata.try_inverse()? * atb;
    let o = Vector3::new(sol[0], sol[1], sol[2]);
    let r2 = sol[3] + o.norm_squared();
    if r2 > 0.0 && r2.is_finite() {
        Some((o, r2.sqrt()))
    } else {
        None
    }
}

/// Parameters: offset (3) then the matrix (1, 3 or 6 of the 9 slots used).
type Params = SVector<f64, 9>;
type Normal = SMatrix<f64, 9, 9>;

fn params_to(model: Model, p: &Params) -> (Vector3<f64>, Matrix3<f64>) {
    let o = Vector3::new(p[0], p[1], p[2]);
    let w = match model {
        Model::Sphere => Matrix3::identity() * p[3],
        Model::Diagonal => Matrix3::from_diagonal(&Vector3::new(p[3], p[4], p[5])),
        Model::Ellipsoid => Matrix3::new(p[3], p[6], p[7], p[6], p[4], p[8], p[7], p[8], p[5]),
    };
    (o, w)
}

/// The residual `‖W d‖ − 1` of one point and its gradient (unused slots 0).
fn residual_row(model: Model, o: &Vector3<f64>, wm: &Matrix3<f64>, x: &Vector3<f64>) -> (f64, Params) {
    let d = x - o;
    let u = wm * d;
    let nu = u.norm().max(1e-300);
    let mut j = Params::zeros();
    let dno = -(wm * u) / nu; // W symmetric
    for c in 0..3 {
        j[c] = dno[c];
    }
    match model {
        Model::Sphere => j[3] = u.dot(&d) / nu,
        Model::Diagonal | Model::Ellipsoid => {
            for a in 0..3 {
                j[3 + a] = u[a] * d[a] / nu;
            }
            if model == Model::Ellipsoid {
                for (c, (a, b)) in [(0usize, 1usize), (0, 2), (1, 2)].into_iter().enumerate() {
                    j[6 + c] = (u[a] * d[b] + u[b] * d[a]) / nu;
                }
            }
        }
    }
    (nu - 1.0, j)
}

/// Unweighted residuals of every point (for the outlier masks).
fn residual_values(model: Model, p: &Params, pts: &[Vector3<f64>]) -> Vec<f64> {
    let (o, wm) = params_to(model, p);
    pts.iter().map(|x| (wm * (x - o)).norm() - 1.0).collect()
}

/// Weighted sum of squared residuals over the inliers.
fn cost(model: Model, p: &Params, pts: &[Vector3<f64>], w: &[f64], mask: &[bool]) -> f64 {
    let (o, wm) = params_to(model, p);
    pts.iter()
        .zip(w)
        .zip(mask)
        .filter(|(_, &m)| m)
        .map(|((x, wi), _)| wi * ((wm * (x - o)).norm() - 1.0).powi(2))
        .sum()
}

/// The normal equations `JᵀWJ`, `JᵀWr` and the cost, accumulated point by
/// point (no matrix of all residuals is ever built). Unused parameter slots
/// get a unit diagonal so the 9×9 system stays solvable and leaves them at 0.
fn normal_equations(model: Model, p: &Params, pts: &[Vector3<f64>], w: &[f64], mask: &[bool]) -> (Normal, Params, f64) {
    let (o, wm) = params_to(model, p);
    let np = model.params();
    let mut jtj = Normal::zeros();
    let mut jtr = Params::zeros();
    let mut sse = 0.0;
    for ((x, &wi), _) in pts.iter().zip(w).zip(mask).filter(|(_, &m)| m) {
        let (r, j) = residual_row(model, &o, &wm, x);
        // Upper triangle of the active block only; mirrored below.
        for a in 0..np {
            let ja = j[a] * wi;
            jtr[a] += ja * r;
            for b in a..np {
                jtj[(a, b)] += ja * j[b];
            }
        }
        sse += wi * r * r;
    }
    for a in 0..np {
        for b in 0..a {
            jtj[(a, b)] = jtj[(b, a)];
        }
    }
    let mean_diag = (0..np).map(|c| jtj[(c, c)]).sum::<f64>() / np as f64;
    for c in np..9 {
        jtj[(c, c)] = if mean_diag > 0.0 && mean_diag.is_finite() { mean_diag } else { 1.0 };
    }
    (jtj, jtr, sse)
}

fn fit_model(pts: &[Vector3<f64>], w: &[f64], model: Model, cfg: &EllipsoidConfig) -> Result<EllipsoidFit> {
    let np = model.params();
    let no_sphere = || Error::new(ErrorKind::Degenerate, "points do not determine a sphere");
    // Robust start: algebraic sphere fits, trimming hard (2.5 robust σ)
    // between them; points trimmed wrongly come back in the passes below,
    // whose masks are recomputed over all points.
    let mut mask = vec![true; pts.len()];
    let (mut o0, mut r0) = sphere_init(pts, w, &mask).ok_or_else(no_sphere)?;
    let trim = EllipsoidConfig { outlier_sigma: 2.5, ..*cfg };
    for _ in 0..8 {
        let r: Vec<f64> = pts.iter().map(|p| (p - o0).norm() / r0 - 1.0).collect();
        let new_mask = robust_mask(&r, &mask, &trim);
        if new_mask == mask || new_mask.iter().filter(|&&m| m).count() < np + 1 {
            break;
        }
        mask = new_mask;
        (o0, r0) = sphere_init(pts, w, &mask).ok_or_else(no_sphere)?;
    }
    let mut p = Params::zeros();
    p[0] = o0.x;
    p[1] = o0.y;
    p[2] = o0.z;
    for a in 0..3.min(np - 3) {
        p[3 + a] = 1.0 / r0;
    }
    for pass in 0..4 {
        p = levenberg_marquardt(model, p, pts, w, &mask, cfg.max_iterations)?;
        if pass == 3 {
            break;
        }
        let r = residual_values(model, &p, pts);
        let new_mask = robust_mask(&r, &mask, cfg);
        if new_mask == mask {
            break;
        }
        mask = new_mask;
        if mask.iter().filter(|&&m| m).count() < np + 1 {
            return Err(Error::new(ErrorKind::TooFewVectors, "too few points left after outlier rejection"));
        }
    }
    let m = mask.iter().filter(|&&b| b).count();
    if m <= np {
        return Err(Error::new(
            ErrorKind::TooFewVectors,
            format!("{model:?} model needs more than {np} points, have {m}"),
        ));
    }
    let (jtj, _, sse) = normal_equations(model, &p, pts, w, &mask);
    let (o, wm) = params_to(model, &p);
    let det = wm.determinant();
    if !(det > 0.0) || !det.is_finite() {
        return Err(Error::new(ErrorKind::Degenerate, "fit did not converge to an ellipsoid"));
    }
    let radius = det.powf(-1.0 / 3.0);
    let wsum: f64 = w.iter().zip(&mask).filter(|(_, &k)| k).map(|(v, _)| v).sum();
    let mean_w = wsum / m as f64;
    let residual_rms = (sse / wsum.max(1e-300)).sqrt() * radius;
    // Standard errors from (JᵀJ)⁻¹ with the residual variance, floored.
    let sigma2_resid = sse / (m - np) as f64 / mean_w.max(1e-300);
    let floor = (cfg.noise_floor_rel).powi(2);
    let sigma2 = sigma2_resid.max(floor) * mean_w;
    let eig = jtj.symmetric_eigenvalues();
    let (emin, emax) = (eig.min(), eig.max());
    if !(emin > 1e-12 * emax) {
        return Err(Error::new(
            ErrorKind::Degenerate,
            format!("the points do not determine the {} model", model_name(model)),
        ));
    }
    let cov = jtj
        .try_inverse()
        .ok_or_else(|| Error::new(ErrorKind::Degenerate, "information matrix singular"))?
        * sigma2;
    let offset_sigma = Vector3::new(cov[(0, 0)], cov[(1, 1)], cov[(2, 2)]).map(|v| v.max(0.0).sqrt());
    let shape_sigma = (3..np).map(|c| cov[(c, c)].max(0.0).sqrt() * radius).fold(0.0, f64::max);
    if offset_sigma.max() > cfg.max_offset_sigma_rel * radius || shape_sigma > cfg.max_shape_sigma {
        return Err(Error::new(
            ErrorKind::Degenerate,
            format!(
                "the points do not determine the {} model (offset ±{:.2}% of the radius, shape ±{:.2}%)",
                model_name(model),
                100.0 * offset_sigma.max() / radius,
                100.0 * shape_sigma
            ),
        ));
    }
    let mut param_cov_unit = cov / sigma2 * mean_w;
    for a in 0..9 {
        for b in 0..9 {
            if a >= np || b >= np {
                param_cov_unit[(a, b)] = 0.0;
            }
        }
    }
    Ok(EllipsoidFit {
        offset: o,
        w: wm,
        radius,
        model,
        residual_rms,
        offset_sigma,
        shape_sigma,
        inliers: mask,
        centre: Vector3::zeros(),
        scale: 1.0,
        param_cov_unit,
        residual_var_rel: sigma2_resid,
    })
}

fn model_name(m: Model) -> &'static str {
    match m {
        Model::Ellipsoid => "full ellipsoid",
        Model::Diagonal => "per-axis gain",
        Model::Sphere => "offset-only",
    }
}

fn levenberg_marquardt(
    model: Model,
    mut p: Params,
    pts: &[Vector3<f64>],
    w: &[f64],
    mask: &[bool],
    iters: usize,
) -> Result<Params> {
    let np = model.params();
    let (mut jtj, mut g, mut cost_now) = normal_equations(model, &p, pts, w, mask);
    let mut lambda = 1e-3;
    for _ in 0..iters {
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for c in 0..np {
                a[(c, c)] += lambda * jtj[(c, c)].max(1e-12);
            }
            let Some(delta) = a.cholesky().map(|ch| ch.solve(&(-g))) else {
                lambda *= 10.0;
                continue;
            };
            let cand = p + delta;
            let cc = cost(model, &cand, pts, w, mask);
            if cc.is_finite() && cc <= cost_now {
                let rel = (cost_now - cc) / cost_now.max(1e-300);
                p = cand;
                lambda = (lambda / 10.0).max(1e-12);
                improved = true;
                if rel < 1e-10 || delta.norm() < 1e-10 * p.norm().max(1.0) {
                    return Ok(p);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
        (jtj, g, cost_now) = normal_equations(model, &p, pts, w, mask);
    }
    if p.iter().all(|v| v.is_finite()) {
        Ok(p)
    } else {
        Err(Error::new(ErrorKind::Diverged, "fit diverged"))
    }
}

/// MotionCal-style quality figures of a fit over a set of points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quality {
    /// Of 100 equal-area regions of the sphere (10 bands of equal height ×
    /// 10 sectors), how many hold no calibrated direction.
    pub gaps: u32,
    /// Standard deviation of the calibrated length over its mean, in %.
    pub spread_pct: f64,
    /// Distance of the centroid of the per-region mean directions from the
    /// centre, in % of the radius: 0 for even coverage around the fitted
    /// centre, large when the points cover one side only.
    pub wobble_pct: f64,
    /// RMS fit residual over the radius, in %.
    pub fit_error_pct: f64,
    /// Standard deviation of the raw lengths over their mean, in %.
    pub raw_spread_pct: f64,
}

/// Region index (0..100) of a unit vector.
pub fn region(u: &Vector3<f64>) -> usize {
    let band = (((u.z + 1.0) / 2.0 * 10.0).floor() as isize).clamp(0, 9) as usize;
    let ang = u.y.atan2(u.x) + std::f64::consts::PI;
    let sector = ((ang / (2.0 * std::f64::consts::PI) * 10.0).floor() as isize).clamp(0, 9) as usize;
    band * 10 + sector
}

/// Quality figures of `fit` on any set of points (e.g. all the points when
/// the fit used a subsample), with the outliers among them found by the
/// fit's own rule; returns the figures and the outlier count.
///
/// `counts`: how many samples each point averages (voxel means of many
/// samples scatter less than single samples); residuals are judged against
/// the scatter expected for their count. `None`: all alike.
pub fn quality_on(fit: &EllipsoidFit, points: &[Vector3<f64>], counts: Option<&[u32]>, cfg: &EllipsoidConfig) -> (Quality, usize) {
    let r: Vec<f64> = points.iter().map(|x| fit.normalised_length(x) - 1.0).collect();
    let sigma = single_sample_sigma(&r, counts);
    // A voxel's mean is no closer to the surface than its samples are: its
    // samples were selected by the voxel's faces, not drawn around one
    // point, so a voxel that only the noise tail of a hold reaches has a
    // mean off by up to a few σ however many samples it holds. Every
    // sample lies within the noise band of the surface, and so does any
    // mean of them: a point is an outlier when it lies beyond
    // `outlier_sigma` single-sample σ, whatever its count.
    let limit = (cfg.outlier_sigma * sigma).max(cfg.outlier_floor_rel);
    let mask: Vec<bool> = r.iter().map(|r| r.abs() <= limit).collect();
    let outliers = mask.iter().filter(|m| !**m).count();
    let all = EllipsoidFit { inliers: mask, ..fit.clone() };
    (quality(&all, points), outliers)
}

/// The robust standard deviation (1.4826 × median absolute residual) of
/// one sample's relative residual. Voxels of one or two samples estimate it
/// directly; when there are too few of them, every voxel's residual is
/// scaled by √count, which over-estimates it for voxels cut from a hold (a
/// cautious direction: fewer points are called outliers).
fn single_sample_sigma(r: &[f64], counts: Option<&[u32]>) -> f64 {
    const MIN_SMALL: usize = 50;
    let counts = counts.filter(|c| c.len() == r.len());
    let small: Vec<f64> = match counts {
        Some(c) => r.iter().zip(c).filter(|(_, &n)| n <= 2).map(|(r, &n)| r.abs() * (n.max(1) as f64).sqrt()).collect(),
        None => r.iter().map(|r| r.abs()).collect(),
    };
    let mut v = if small.len() >= MIN_SMALL {
        small
    } else {
        match counts {
            Some(c) => r.iter().zip(c).map(|(r, &n)| r.abs() * (n.max(1) as f64).sqrt()).collect(),
            None => r.iter().map(|r| r.abs()).collect(),
        }
    };
    if v.is_empty() {
        return 0.0;
    }
    let k = v.len() / 2;
    *v.select_nth_unstable_by(k, f64::total_cmp).1 * 1.4826
}

/// Quality figures of `fit` on `points` (inliers only).
pub fn quality(fit: &EllipsoidFit, points: &[Vector3<f64>]) -> Quality {
    let mut sums = [Vector3::<f64>::zeros(); 100];
    let mut counts = [0u32; 100];
    let (mut s, mut s2, mut raw, mut raw2, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (p, &ok) in points.iter().zip(&fit.inliers) {
        if !ok {
            continue;
        }
        let c = fit.w * (p - fit.offset);
        let len = c.norm();
        if len > 0.0 {
            let u = c / len;
            let k = region(&u);
            sums[k] += u;
            counts[k] += 1;
        }
        s += len;
        s2 += len * len;
        let rl = p.norm();
        raw += rl;
        raw2 += rl * rl;
        n += 1.0;
    }
    let std_pct = |s: f64, s2: f64| {
        if n < 2.0 || s <= 0.0 {
            return 0.0;
        }
        let mean = s / n;
        ((s2 / n - mean * mean).max(0.0)).sqrt() / mean * 100.0
    };
    let mut centroid = Vector3::zeros();
    let mut filled = 0.0;
    for k in 0..100 {
        if counts[k] > 0 {
            centroid += sums[k] / counts[k] as f64;
            filled += 1.0;
        }
    }
    let wobble_pct = if filled > 0.0 { (centroid / filled).norm() * 100.0 } else { 100.0 };
    Quality {
        gaps: counts.iter().filter(|&&c| c == 0).count() as u32,
        spread_pct: std_pct(s, s2),
        wobble_pct,
        fit_error_pct: fit.residual_rms / fit.radius * 100.0,
        raw_spread_pct: std_pct(raw, raw2),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic, roughly even directions (Fibonacci sphere).
    fn sphere_dirs(n: usize) -> Vec<Vector3<f64>> {
        let ga = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).sqrt();
                let t = ga * i as f64;
                Vector3::new(r * t.cos(), r * t.sin(), z)
            })
            .collect()
    }

    fn distort(dirs: &[Vector3<f64>], g: &Matrix3<f64>, o: &Vector3<f64>, len: f64) -> Vec<Vector3<f64>> {
        dirs.iter().map(|d| g * d * len + o).collect()
    }

    /// The fit's covariance, propagated to one point through
    /// `calibrated_jacobian`, predicts how much that point's calibrated
    /// length varies from one noisy set of points to the next.
    #[test]
    fn the_propagated_covariance_predicts_the_calibrated_lengths_scatter() {
        let g = Matrix3::new(1.05, 0.02, -0.01, 0.02, 0.97, 0.015, -0.01, 0.015, 1.01);
        let o = Vector3::new(12.0, -7.0, 3.0);
        // Directions on one side only, so the far side is extrapolated.
        let dirs: Vec<Vector3<f64>> = sphere_dirs(160).into_iter().filter(|d| d.z > -0.3).collect();
        let far = g * Vector3::new(0.1, -0.2, -1.0).normalize() * 40.0 + o;
        let (sigma, runs) = (0.4, 300);
        let mut seed = 7u64;
        let mut normal = move || {
            let mut u = || {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            (-2.0 * u().ln()).sqrt() * (2.0 * std::f64::consts::PI * u()).cos()
        };
        let (mut lens, mut predicted) = (Vec::new(), Vec::new());
        for _ in 0..runs {
            let pts: Vec<Vector3<f64>> =
                distort(&dirs, &g, &o, 40.0).into_iter().map(|p| p + Vector3::new(normal(), normal(), normal()) * sigma).collect();
            let f = fit(&pts, None, Model::Ellipsoid, &EllipsoidConfig::default()).expect("a full ellipsoid fits");
            assert_eq!(f.model, Model::Ellipsoid);
            let (c, j) = f.calibrated_jacobian(&far);
            assert!((c.norm() - f.normalised_length(&far)).abs() < 1e-12);
            let gl = c.normalize().transpose() * j;
            predicted.push((gl * f.param_cov_unit * gl.transpose())[(0, 0)] * f.residual_var_rel);
            lens.push(c.norm());
        }
        let mean = lens.iter().sum::<f64>() / runs as f64;
        let var = lens.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / (runs - 1) as f64;
        let pred = predicted.iter().sum::<f64>() / runs as f64;
        // 300 runs estimate a variance to about ±8 % (1σ).
        assert!((var / pred - 1.0).abs() < 0.3, "scatter {:.3e} against predicted {:.3e}", var, pred);
        // And the propagation is no formality: the far point errs far more
        // than the noise of one point over the number of points.
        assert!(pred > 4.0 * (sigma / 40.0).powi(2) / dirs.len() as f64, "{pred:.3e}");
    }

    /// The Jacobian is the derivative of the calibrated vector.
    #[test]
    fn the_calibrated_jacobian_is_the_derivative() {
        let g = Matrix3::new(1.05, 0.02, -0.01, 0.02, 0.97, 0.015, -0.01, 0.015, 1.01);
        let o = Vector3::new(12.0, -7.0, 3.0);
        let pts = distort(&sphere_dirs(80), &g, &o, 40.0);
        let f = fit(&pts, None, Model::Ellipsoid, &EllipsoidConfig::default()).expect("a full ellipsoid fits");
        let x = Vector3::new(30.0, 20.0, -10.0);
        let (c, j) = f.calibrated_jacobian(&x);
        // Parameters in the fit's coordinates: o' = (o − centre)/scale, W' = W·scale.
        let at = |p: &Params| {
            let (on, wn) = params_to(Model::Ellipsoid, p);
            wn * ((x - f.centre) / f.scale - on)
        };
        let mut p0 = Params::zeros();
        let on = (f.offset - f.centre) / f.scale;
        let wn = f.w * f.scale;
        p0.fixed_rows_mut::<3>(0).copy_from(&on);
        for (k, (a, b)) in [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)].into_iter().enumerate() {
            p0[3 + k] = wn[(a, b)];
        }
        assert!((at(&p0) - c).norm() < 1e-12);
        for k in 0..9 {
            let mut p = p0;
            p[k] += 1e-7;
            let num = (at(&p) - c) / 1e-7;
            assert!((num - j.column(k)).norm() < 1e-5, "parameter {k}: {num} against {}", j.column(k));
        }
    }

    #[test]
    fn recovers_symmetric_soft_iron_and_offset_exactly() {
        let g = Matrix3::new(1.05, 0.02, -0.03, 0.02, 0.96, 0.01, -0.03, 0.01, 1.02);
        let o = Vector3::new(12.0, -7.0, 25.0);
        let pts = distort(&sphere_dirs(200), &g, &o, 49.0);
        let f = fit(&pts, None, Model::Ellipsoid, &EllipsoidConfig::default()).expect("fits");
        assert_eq!(f.model, Model::Ellipsoid);
        assert!((f.offset - o).norm() < 1e-6, "{}", f.offset);
        // W = G⁻¹ / 49
        let expect = g.try_inverse().expect("invertible") / 49.0;
        assert!((f.w - expect).norm() / expect.norm() < 1e-7);
        assert_eq!(f.outliers(), 0);
        let q = quality(&f, &pts);
        assert!(q.spread_pct < 1e-6);
        assert!(q.raw_spread_pct > 10.0);
        assert_eq!(q.gaps, 0);
    }

    #[test]
    fn thirteen_poses_are_enough_without_noise() {
        let g = Matrix3::new(1.04, 0.01, 0.02, 0.01, 0.97, -0.02, 0.02, -0.02, 1.01);
        let o = Vector3::new(-14.0, 9.0, 3.0);
        let pts = distort(&sphere_dirs(13), &g, &o, 49.0);
        let f = fit(&pts, None, Model::Ellipsoid, &EllipsoidConfig::default()).expect("fits");
        assert_eq!(f.model, Model::Ellipsoid);
        assert!((f.offset - o).norm() < 1e-5);
    }

    #[test]
    fn a_circle_identifies_no_model() {
        // Field directions turning about one axis only (rod turned about the vertical).
        let pts: Vec<_> = (0..13)
            .map(|i| {
                let t = i as f64 * 0.48;
                Vector3::new(20.0 * t.cos() + 5.0, 20.0 * t.sin() - 3.0, -44.0 + 8.0)
            })
            .collect();
        let e = fit(&pts, None, Model::Ellipsoid, &EllipsoidConfig::default()).expect_err("circle");
        assert_eq!(e.kind, ErrorKind::Degenerate);
    }

    #[test]
    fn half_sphere_falls_back_to_a_simpler_model_or_fails_cleanly() {
        let dirs: Vec<_> = sphere_dirs(400).into_iter().filter(|d| d.z > 0.7).collect();
        let mut pts = distort(&dirs, &Matrix3::identity(), &Vector3::new(3.0, 1.0, -2.0), 49.0);
        // 0.3 µT of deterministic pseudo-noise, as a MEMS magnetometer has.
        for (i, p) in pts.iter_mut().enumerate() {
            let t = i as f64;
            *p += Vector3::new((7.1 * t).sin(), (3.3 * t).cos(), (5.7 * t).sin()) * 0.3;
        }
        match fit(&pts, None, Model::Ellipsoid, &EllipsoidConfig::default()) {
            Ok(f) => assert!(f.model > Model::Ellipsoid, "{:?}", f.model),
            Err(e) => assert_eq!(e.kind, ErrorKind::Degenerate),
        }
    }

    #[test]
    fn rejects_a_magnet_waved_past() {
        let mut pts = distort(&sphere_dirs(300), &Matrix3::identity(), &Vector3::new(5.0, 5.0, 5.0), 49.0);
        for p in pts.iter_mut().take(12) {
            *p *= 3.0;
        }
        let f = fit(&pts, None, Model::Ellipsoid, &EllipsoidConfig::default()).expect("fits");
        assert_eq!(f.outliers(), 12);
        assert!((f.offset - Vector3::new(5.0, 5.0, 5.0)).norm() < 1e-6);
    }

    #[test]
    fn bad_input_is_a_named_error() {
        let cfg = EllipsoidConfig::default();
        assert_eq!(fit(&[Vector3::zeros(); 3], None, Model::Sphere, &cfg).expect_err("few").kind, ErrorKind::TooFewVectors);
        assert_eq!(fit(&[Vector3::new(1.0, 2.0, 3.0); 30], None, Model::Sphere, &cfg).expect_err("same").kind, ErrorKind::Degenerate);
        let mut pts = sphere_dirs(30);
        pts[3].x = f64::NAN;
        assert_eq!(fit(&pts, None, Model::Sphere, &cfg).expect_err("nan").kind, ErrorKind::NotFinite);
    }

    #[test]
    fn regions_are_equal_area() {
        let dirs = sphere_dirs(100_000);
        let mut c = [0usize; 100];
        for d in &dirs {
            c[region(d)] += 1;
        }
        for &k in &c {
            assert!((900..1100).contains(&k), "{k}");
        }
    }
}

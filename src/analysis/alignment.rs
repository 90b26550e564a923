//! Stage 4: each magnetometer's axes against its own accelerometer's.
//!
//! A sensor's frame is its accelerometer/gyroscope frame. Inside one IMU the
//! magnetometer's axes are turned against it by a degree or two (a median of
//! 1.35° measured on a public 30-magnetometer board), or labelled in another
//! convention altogether (an MPU-9250's AK8963: x and y swapped, z
//! reversed). This stage estimates the orthogonal map `A` with
//! `x_acc = A x_mag` from the inclination constraint of Kok & Schön,
//! "Magnetometer calibration using inertial sensors" (IEEE Sensors J., 2016):
//! in a homogeneous field the angle between gravity and the field is the
//! same in every pose, so with unit vectors `uᵢ` (gravity, accelerometer
//! frame) and `vᵢ` (calibrated field, magnetometer frame)
//!
//! ```text
//! uᵢ' A vᵢ = c   for every pose i        (c = cos of the angle, the dip)
//! ```
//!
//! `A` and `c` are found by Gauss–Newton on `A = exp([δ]×) A₀` from each of
//! the 48 signed permutations `A₀` (so an axis convention is found as
//! surely as a small turn), keeping the least-squares best. `(A, c)` and
//! `(−A, −c)` fit equally: the data cannot tell a proper map in one
//! hemisphere from an improper one in the other. Each sensor is given the
//! proper one, unless its `c` then disagrees in sign with the other sensors'
//! (all sensors sit in one field): then its improper map is the consistent
//! one. The rotations between sensors are the same either way.
//!
//! The calibrated field vectors are then put into the accelerometer frame,
//! `A · W (raw − o)`, before the rotation solve, so the magnetometer,
//! accelerometer and gyroscope rotations agree.

use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3, Vector4};

use crate::report::{Alignment, Warning, WarningCode};
use crate::solve::{rotation_angle_deg, to_rows, v3};

use super::config::AlignmentConfig;
use super::health::SensorHealth;
use super::intrinsic::Intrinsics;
use super::{fmt_list, warn, Inputs, Quantity, SolveConfig};

/// An estimated alignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignmentFit {
    /// `A`, `x_acc = A x_mag`, orthogonal.
    pub matrix: Matrix3<f64>,
    /// `c`, the cosine of the angle between gravity (up) and the field.
    pub cos_angle: f64,
    /// RMS residual of that angle over the poses, radians (`n − 4` degrees
    /// of freedom).
    pub residual_rad: f64,
    /// One-sigma RMS angle error of `A`, degrees.
    pub uncertainty_deg: f64,
    /// Poses used.
    pub poses: usize,
    /// Windows of the gyroscope's turn constraint that took part (0 when the
    /// poses alone made the fit).
    pub gyro_windows: u64,
    /// The gyroscope's rate over the rate at which the field turned, at
    /// the fit (1 when their units and sense agree); `None` without turns.
    pub gyro_rate_ratio: Option<f64>,
}

type M9 = nalgebra::SMatrix<f64, 9, 9>;
type V9 = nalgebra::SVector<f64, 9>;

/// The gyroscope's part of the fit: the turn constraint `dm/dt = −ω × m`
/// ([`crate::motion::TurnSums`]) as a cost `vec(A)' G(s) vec(A)` for one
/// magnetometer calibration, `G(s) = G0 + 2s G1 + s² G2`.
#[derive(Debug, Clone, Copy)]
pub struct TurnTerm {
    forms: [M9; 3],
    /// `G(1)`, the form at rate ratio 1, which the fits use most.
    g1: M9,
    /// Windows behind it.
    pub windows: u64,
}

fn vec9(a: &Matrix3<f64>) -> V9 {
    V9::from_column_slice(a.as_slice())
}

impl TurnTerm {
    /// The term for the calibration `m = W (raw − o)`; `None` with fewer
    /// windows than `min_windows`.
    pub fn new(t: &crate::motion::TurnSums, w: &Matrix3<f64>, o: &Vector3<f64>, min_windows: u64) -> Option<TurnTerm> {
        if t.n < min_windows.max(1) {
            return None;
        }
        let forms = t.forms(w, o).map(|f| M9::from_column_slice(&f));
        let g1 = Self::form_at(&forms, 1.0);
        forms.iter().all(|f| f.iter().all(|x| x.is_finite())).then_some(TurnTerm { forms, g1, windows: t.n })
    }

    fn form_at(forms: &[M9; 3], s: f64) -> M9 {
        forms[0] + forms[1] * (2.0 * s) + forms[2] * (s * s)
    }

    fn g(&self, s: f64) -> M9 {
        if s == 1.0 {
            self.g1
        } else {
            Self::form_at(&self.forms, s)
        }
    }

    /// Sum of squares of the constraint at `A` with rate ratio `s`.
    pub fn cost(&self, a: &Matrix3<f64>, s: f64) -> f64 {
        let v = vec9(a);
        v.dot(&(self.g(s) * v)).max(0.0)
    }

    /// The rate ratio that fits `A` best: `s = −a'G1a / a'G2a`.
    pub fn rate_ratio(&self, a: &Matrix3<f64>) -> Option<f64> {
        let v = vec9(a);
        let den = v.dot(&(self.forms[2] * v));
        let s = -v.dot(&(self.forms[1] * v)) / den;
        (den > 0.0 && s.is_finite()).then_some(s)
    }

    /// Gauss–Newton normal equations of the term in the turn `δ` of
    /// `A = exp([δ]×) A`: `(J'GJ, J'Ga)` with `J = ∂vec(A)/∂δ`.
    fn normal(&self, a: &Matrix3<f64>) -> (Matrix3<f64>, Vector3<f64>) {
        let g = self.g(1.0);
        let j = nalgebra::SMatrix::<f64, 9, 3>::from_columns(&[
            vec9(&(Vector3::x().cross_matrix() * a)),
            vec9(&(Vector3::y().cross_matrix() * a)),
            vec9(&(Vector3::z().cross_matrix() * a)),
        ]);
        let gj = g * j;
        (j.transpose() * gj, gj.transpose() * vec9(a))
    }

    /// Degrees of freedom of its residual: three rows a window, three angles.
    fn dof(&self) -> f64 {
        (3 * self.windows).saturating_sub(3).max(1) as f64
    }

    /// The map that fits the turns alone, from `start`, and its covariance
    /// (radians²) with the residual's own scatter.
    fn alone(&self, start: &Matrix3<f64>, iterations: usize) -> Option<(Matrix3<f64>, Matrix3<f64>)> {
        let mut a = *start;
        let mut h = Matrix3::zeros();
        for _ in 0..iterations {
            let (jtj, jtr) = self.normal(&a);
            h = jtj;
            let d = -(jtj.try_inverse()? * jtr);
            if !d.iter().all(|x| x.is_finite()) {
                return None;
            }
            a = Rotation3::new(d).matrix() * a;
            if d.norm() < 1e-10 {
                break;
            }
        }
        let s2 = self.cost(&a, 1.0) / self.dof();
        Some((a, h.try_inverse()? * s2))
    }
}

/// Starts refined by Gauss–Newton (of the 24 proper ones, by residual).
const REFINED_STARTS: usize = 2;

/// The 48 signed permutations of the axes (the 24 proper first).
pub fn signed_permutations() -> &'static [Matrix3<f64>; 48] {
    static ALL: std::sync::OnceLock<[Matrix3<f64>; 48]> = std::sync::OnceLock::new();
    ALL.get_or_init(|| {
        const PERMS: [[usize; 3]; 6] = [[0, 1, 2], [1, 2, 0], [2, 0, 1], [1, 0, 2], [0, 2, 1], [2, 1, 0]];
        let all = PERMS.iter().flat_map(|p| {
            (0..8u32).map(move |signs| {
                let mut m = Matrix3::zeros();
                for i in 0..3 {
                    m[(p[i], i)] = if signs >> i & 1 == 1 { -1.0 } else { 1.0 };
                }
                m
            })
        });
        // The proper ones first, each half in the order made.
        let (proper, improper): (Vec<_>, Vec<_>) = all.partition(|m| m.determinant() > 0.0);
        let mut out = [Matrix3::zeros(); 48];
        out[..24].copy_from_slice(&proper);
        out[24..].copy_from_slice(&improper);
        out
    })
}

/// The signed permutation nearest to `a` (largest `tr(P' A)`).
pub fn nearest_permutation(a: &Matrix3<f64>) -> Matrix3<f64> {
    let mut best = Matrix3::identity();
    let mut score = f64::NEG_INFINITY;
    for p in signed_permutations() {
        let t = (p.transpose() * a).trace();
        if t > score {
            score = t;
            best = *p;
        }
    }
    best
}

/// Fits `A` and `c` to the calibrated field and gravity vectors of the
/// poses (`mags` in the magnetometer frame, `accs` in the accelerometer
/// frame). `None` with fewer than `cfg.min_poses` usable pairs.
pub fn fit(mags: &[Vector3<f64>], accs: &[Vector3<f64>], cfg: &AlignmentConfig) -> Option<AlignmentFit> {
    fit_with_turns(mags, accs, None, cfg)
}

/// [`fit`], then with the gyroscope's turn constraint as well when `turns`
/// is given and agrees with the poses: the two are weighted by the scatter
/// of their own residuals, and a turn constraint whose rate ratio is not
/// near 1 (other units, the other sense), or whose own map differs from the
/// poses' by more than their uncertainties allow, is left out.
pub fn fit_with_turns(mags: &[Vector3<f64>], accs: &[Vector3<f64>], turns: Option<&TurnTerm>, cfg: &AlignmentConfig) -> Option<AlignmentFit> {
    // (gravity, field) as unit vectors.
    let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = crate::diagnose::unit_pairs(mags, accs).into_iter().map(|(m, a)| (a, m)).collect();
    let n = pairs.len();
    if n < cfg.min_poses.max(5) {
        return turns.and_then(|t| turns_only(t, &pairs, cfg));
    }
    let sse_of = |a: &Matrix3<f64>, c: f64| pairs.iter().map(|(u, v)| (u.dot(&(a * v)) - c).powi(2)).sum::<f64>();
    // Rank the 24 proper starts by their residual with the best constant
    // (one pass each), and refine the best few: a small turn away from the
    // right axis labels leaves every other labelling far behind.
    // With xᵢ = uᵢ' P vᵢ = wᵢ · vec(P), wᵢ = vec(uᵢ vᵢ'): Σ x = s1 · vec(P) and
    // Σ x² = vec(P)' S2 vec(P), so every start costs 81 products, not a pass.
    let mut s1 = nalgebra::SVector::<f64, 9>::zeros();
    let mut s2 = nalgebra::SMatrix::<f64, 9, 9>::zeros();
    for (u, v) in &pairs {
        let w = nalgebra::SVector::<f64, 9>::from_fn(|i, _| u[i / 3] * v[i % 3]);
        s1 += w;
        // S2 is symmetric: its upper triangle, mirrored below.
        for j in 0..9 {
            for i in 0..=j {
                s2[(i, j)] += w[i] * w[j];
            }
        }
    }
    for j in 0..9 {
        for i in j + 1..9 {
            s2[(i, j)] = s2[(j, i)];
        }
    }
    let mut starts: Vec<(f64, Matrix3<f64>)> = signed_permutations()
        .iter()
        .take(24)
        .map(|&p| {
            let vp = nalgebra::SVector::<f64, 9>::from_fn(|i, _| p[(i / 3, i % 3)]);
            let (sx, sxx) = (s1.dot(&vp), vp.dot(&(s2 * vp)));
            // Σ (x − x̄)² = Σ x² − (Σ x)² / n.
            ((sxx - sx * sx / n as f64).max(0.0), p)
        })
        .collect();
    crate::sort::sort_by(&mut starts, &|x, y| x.0.total_cmp(&y.0));
    // The runner-up is refined too only when it is anywhere near the best.
    let first = starts[0].0;
    let mut best: Option<(f64, Matrix3<f64>, f64, Matrix4<f64>)> = None;
    for (_, start) in starts.into_iter().take(REFINED_STARTS).filter(|(sse, _)| *sse <= 4.0 * first + 1e-12) {
        let a = start;
        let c = pairs.iter().map(|(u, v)| u.dot(&(a * v))).sum::<f64>() / n as f64;
        let (a, c, jtj, _) = refine(&pairs, a, c, 1.0, None, cfg.iterations);
        let sse = sse_of(&a, c);
        if sse.is_finite() && best.as_ref().is_none_or(|b| sse < b.0) {
            best = Some((sse, a, c, jtj));
        }
    }
    let (sse, a, c, jtj) = best?;
    // Re-orthonormalise (the products of small rotations drift by ~1e-16).
    let a = match crate::solve::polar::polar(&a) {
        Ok(p) if p.proper => p.rotation,
        _ => a,
    };
    let sin = (1.0 - c * c).max(1e-6).sqrt();
    let dof = (n - 4).max(1) as f64;
    // The residual's variance from few degrees of freedom, widened by
    // Student's t (`small_sample_sigma`): the unmodelled soft iron and
    // cross-axis terms of a partial model turn the alignment by more than
    // two or four residuals show.
    let widen = t_widening(dof, cfg.small_sample_sigma);
    let s2 = (sse / dof).max((cfg.residual_floor_rad * sin).powi(2)) * widen * widen;
    let cov = jtj.try_inverse().map(|inv| inv * s2);
    let poses_only = AlignmentFit {
        matrix: a,
        cos_angle: c,
        residual_rad: (sse / dof).sqrt() / sin,
        uncertainty_deg: rms_angle_deg(cov.map(|p| p.fixed_view::<3, 3>(0, 0).into_owned())),
        poses: n,
        gyro_windows: 0,
        gyro_rate_ratio: turns.and_then(|t| t.rate_ratio(&a)),
    };
    let Some(t) = turns else { return Some(poses_only) };
    // A gyroscope in other units or of the other sense fits with its own
    // ratio; the constraint with ratio 1 would then pull the map astray.
    let ratio_ok = poses_only.gyro_rate_ratio.is_some_and(|s| (s - 1.0).abs() <= cfg.max_rate_ratio_error);
    let Some((a_turns, cov_turns)) = t.alone(&a, cfg.iterations).filter(|_| ratio_ok) else { return Some(poses_only) };
    // The turns alone and the poses alone must agree within their errors
    // (3σ of the difference, with a floor for the gyroscope's own scale
    // errors): if not, one of them is not what it claims, and the poses,
    // the model the rotations rest on, are kept.
    let u_raw = rms_angle_deg(Some(cov_turns));
    let u_turns = u_raw.max(cfg.turn_floor_deg);
    let apart = rotation_angle_deg(&(a_turns * a.transpose()));
    if apart > 3.0 * (poses_only.uncertainty_deg.powi(2) + u_turns.powi(2)).sqrt() {
        return Some(poses_only);
    }
    // Both together, each weighted by its residual's scatter (the turns'
    // inflated so that alone they are no surer than the floor).
    let sg2 = (t.cost(&a_turns, 1.0) / t.dof()).max(1e-300) * (u_turns / u_raw.max(1e-12)).powi(2);
    let (a, c, h, converged) = refine(&pairs, a, c, s2, Some((t, sg2)), cfg.iterations);
    if !converged {
        return Some(poses_only);
    }
    let a = match crate::solve::polar::polar(&a) {
        Ok(p) if p.proper => p.rotation,
        _ => a,
    };
    let sse = sse_of(&a, c);
    Some(AlignmentFit {
        matrix: a,
        cos_angle: c,
        residual_rad: (sse / dof).sqrt() / sin,
        uncertainty_deg: rms_angle_deg(h.try_inverse().map(|p| p.fixed_view::<3, 3>(0, 0).into_owned())),
        poses: n,
        gyro_windows: t.windows,
        gyro_rate_ratio: t.rate_ratio(&a),
    })
}

/// Gauss–Newton on `A = exp([δ]×) A` and `c` from `(a, c)`: the dip's rows
/// `uᵢ'Avᵢ − c` with variance `s2`, and the turn term with variance `sg2`
/// when given. The map, the dip, the normal matrix `J'J` (weighted) and
/// whether every step could be taken (a singular or non-finite step stops
/// it where it is).
fn refine(
    pairs: &[(Vector3<f64>, Vector3<f64>)],
    mut a: Matrix3<f64>,
    mut c: f64,
    s2: f64,
    turns: Option<(&TurnTerm, f64)>,
    iterations: usize,
) -> (Matrix3<f64>, f64, Matrix4<f64>, bool) {
    let mut jtj = Matrix4::zeros();
    for _ in 0..iterations {
        jtj = Matrix4::zeros();
        let mut jtr = Vector4::zeros();
        for (u, v) in pairs {
            let w = a * v;
            let g = w.cross(u);
            let row = Vector4::new(g.x, g.y, g.z, -1.0);
            // J'J is symmetric: its upper triangle here, mirrored below.
            for j in 0..4 {
                for i in 0..=j {
                    jtj[(i, j)] += row[i] * row[j] / s2;
                }
            }
            jtr += row * (u.dot(&w) - c) / s2;
        }
        for j in 0..4 {
            for i in j + 1..4 {
                jtj[(i, j)] = jtj[(j, i)];
            }
        }
        if let Some((t, sg2)) = turns {
            let (gjj, gjr) = t.normal(&a);
            let mut top = jtj.fixed_view_mut::<3, 3>(0, 0);
            top += gjj / sg2;
            let mut top = jtr.fixed_rows_mut::<3>(0);
            top += gjr / sg2;
        }
        // A touch of damping keeps a start far from the optimum stable.
        let damped = jtj + Matrix4::identity() * 1e-9 * jtj.trace().max(1e-300);
        let Some(step) = damped.try_inverse().map(|inv| -(inv * jtr)).filter(|s| s.iter().all(|x| x.is_finite())) else {
            return (a, c, jtj, false);
        };
        let d = Vector3::new(step[0], step[1], step[2]);
        a = Rotation3::new(d).matrix() * a;
        c += step[3];
        if d.norm() < 1e-10 {
            break;
        }
    }
    (a, c, jtj, true)
}

/// With too few poses for the dip, the turns alone: the best of the 24
/// proper signed permutations by the cost at rate ratio 1, refined. The dip's
/// cosine comes from the poses there are (0 without any: no vote on the
/// field's sign). `None` when the rate ratio is not near 1 at the result.
fn turns_only(t: &TurnTerm, pairs: &[(Vector3<f64>, Vector3<f64>)], cfg: &AlignmentConfig) -> Option<AlignmentFit> {
    let start = signed_permutations().iter().take(24).min_by(|x, y| t.cost(x, 1.0).total_cmp(&t.cost(y, 1.0)))?;
    let (a, cov) = t.alone(start, cfg.iterations)?;
    let a = match crate::solve::polar::polar(&a) {
        Ok(p) if p.proper => p.rotation,
        _ => a,
    };
    let ratio = t.rate_ratio(&a)?;
    if (ratio - 1.0).abs() > cfg.max_rate_ratio_error {
        return None;
    }
    let n = pairs.len();
    let cos_angle = if n == 0 { 0.0 } else { pairs.iter().map(|(u, v)| u.dot(&(a * v))).sum::<f64>() / n as f64 };
    let residual = if n < 2 { 0.0 } else { pairs.iter().map(|(u, v)| (u.dot(&(a * v)) - cos_angle).powi(2)).sum::<f64>() / (n - 1) as f64 };
    let sin = (1.0 - cos_angle * cos_angle).max(1e-6).sqrt();
    Some(AlignmentFit {
        matrix: a,
        cos_angle,
        residual_rad: residual.sqrt() / sin,
        uncertainty_deg: rms_angle_deg(Some(cov)).max(cfg.turn_floor_deg),
        poses: n,
        gyro_windows: t.windows,
        gyro_rate_ratio: Some(ratio),
    })
}

/// How much wider than a normal's a Student-t variable of `dof` degrees of
/// freedom (a whole number, at least 1) must be taken to pass its `z` σ
/// point as rarely: `t_q / z` with `P(T > t_q) = P(Z > z)`. The t tail in
/// closed form (Abramowitz & Stegun 26.7.3–4: with `θ = atan(t/√ν)`, a sum
/// of `ν/2` powers of `cos θ`), the normal's from `erfc`; the quantile by
/// Newton's method kept in its bracket ([`crate::solve::quantile`]). (Integrating both densities numerically, 2000 points per
/// tail at each of 100 bisection steps, took 270 million instructions a
/// report, 70 times the rest of it.)
pub(crate) fn t_widening(dof: f64, z: f64) -> f64 {
    let nu = dof.round().max(1.0) as u64;
    let normal_tail = 0.5 * libm::erfc(z / std::f64::consts::SQRT_2);
    // P(T > t) = (1 − A(t|ν)) / 2, A the probability of |T| < t.
    let tail = |t: f64| {
        let th = (t / (nu as f64).sqrt()).atan();
        let (s, c) = (th.sin(), th.cos());
        let c2 = c * c;
        let a = if nu % 2 == 1 {
            // θ + sin θ (cos θ + 2/3 cos³θ + … + (2·4⋯(ν−3))/(1·3⋯(ν−2)) cos^(ν−2) θ), times 2/π.
            let (mut term, mut sum) = (c, if nu > 1 { c } else { 0.0 });
            for j in (3..=nu.saturating_sub(2)).step_by(2) {
                term *= c2 * (j - 1) as f64 / j as f64;
                sum += term;
            }
            std::f64::consts::FRAC_2_PI * (th + s * sum)
        } else {
            // sin θ (1 + 1/2 cos²θ + … + (1·3⋯(ν−3))/(2·4⋯(ν−2)) cos^(ν−2) θ).
            let (mut term, mut sum) = (1.0, 1.0);
            for j in (2..=nu - 2).step_by(2) {
                term *= c2 * (j - 1) as f64 / j as f64;
                sum += term;
            }
            s * sum
        };
        0.5 * (1.0 - a)
    };
    // Student's t density, Γ((ν+1)/2) / (√(νπ) Γ(ν/2)) · (1 + t²/ν)^(−(ν+1)/2).
    let nuf = nu as f64;
    let norm = (libm::lgamma((nuf + 1.0) / 2.0) - libm::lgamma(nuf / 2.0)).exp() / (nuf * std::f64::consts::PI).sqrt();
    let density = |t: f64| norm * (1.0 + t * t / nuf).powf(-(nuf + 1.0) / 2.0);
    // The quantile, between z and far beyond it: 10⁴ z holds it for one
    // degree of freedom up to z ≈ 4.2 (Cauchy's tail falls as 1/(πt));
    // beyond, the bracket grows until it holds the chance.
    let mut hi = z * 1e4;
    while tail(hi) > normal_tail && hi < 1e300 {
        hi *= 1e4;
    }
    crate::solve::quantile::falling_tail_quantile(tail, density, normal_tail, z, hi, z) / z
}

/// RMS angle of a turn with covariance `p` (radians²), degrees; 180 when unknown.
fn rms_angle_deg(p: Option<Matrix3<f64>>) -> f64 {
    match p {
        Some(p) if p.trace() >= 0.0 && p.trace().is_finite() => p.trace().sqrt().to_degrees().min(180.0),
        _ => 180.0,
    }
}

/// The map in words: which magnetometer axis is which accelerometer axis.
pub fn describe(p: &Matrix3<f64>) -> String {
    const AX: [&str; 3] = ["x", "y", "z"];
    // Column j of P is the accelerometer axis magnetometer axis j lies on.
    let mut image = [(0usize, 1.0f64); 3];
    for j in 0..3 {
        for i in 0..3 {
            if p[(i, j)].abs() > 0.5 {
                image[j] = (i, p[(i, j)].signum());
            }
        }
    }
    let mut parts = Vec::new();
    let mut in_swap = [false; 3];
    for j in 0..3 {
        let i = image[j].0;
        if i > j && image[i].0 == j {
            parts.push(format!("{} and {} swapped", AX[j], AX[i]));
            in_swap[i] = true;
            in_swap[j] = true;
        }
    }
    if (0..3).all(|j| image[j].0 != j) && !in_swap.iter().any(|&b| b) {
        parts.push("the axes cycled".to_string());
    }
    let reversed: Vec<&str> = (0..3).filter(|&j| image[j].1 < 0.0).map(|j| AX[j]).collect();
    match reversed.len() {
        0 => {}
        1 => parts.push(format!("{} reversed", reversed[0])),
        _ => parts.push(format!("{} reversed", reversed.join(" and "))),
    }
    let exact: Vec<String> =
        (0..3).map(|j| format!("{}{}", if image[j].1 < 0.0 { "−" } else { "" }, AX[image[j].0])).collect();
    format!("{} (the magnetometer's x, y, z are the accelerometer's {})", parts.join(", "), exact.join(", "))
}

/// The AK8963's axes in an MPU-9250: `x_acc = C x_mag`.
fn mpu9250() -> Matrix3<f64> {
    Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
}

pub(crate) fn estimate_all(inp: &Inputs, health: &SensorHealth, intr: &mut Intrinsics, cfg: &SolveConfig, warnings: &mut Vec<Warning>) {
    let mut fits: Vec<(usize, AlignmentFit)> = Vec::new();
    for &s in &health.present {
        let (Some(mf), Some(af)) = (&intr.mag[s], &intr.acc[s]) else { continue };
        let mut mags = Vec::with_capacity(inp.poses.len());
        let mut accs = Vec::with_capacity(inp.poses.len());
        for p in inp.poses {
            let Some(sp) = p.sensor(s) else { continue };
            if let (Some(m), Some(a)) = (sp.mag, sp.acc) {
                mags.push(mf.apply(&v3(m)));
                accs.push(af.apply(&v3(a)));
            }
        }
        let turns = inp.mag_turn.get(s).and_then(|t| TurnTerm::new(t, &mf.m, &mf.fit.offset, cfg.alignment.min_turn_windows));
        if let Some(f) = fit_with_turns(&mags, &accs, turns.as_ref(), &cfg.alignment) {
            fits.push((s, f));
        }
    }
    // One field: the sign of c is the same at every sensor. The majority's
    // sign decides (the reference's on a tie); a sensor against it has the
    // improper map.
    let pos = fits.iter().filter(|(_, f)| f.cos_angle > 0.0).count();
    let neg = fits.iter().filter(|(_, f)| f.cos_angle < 0.0).count();
    let reference_sign = fits.first().map(|(_, f)| f.cos_angle.signum()).unwrap_or(1.0);
    let sign = if pos > neg {
        1.0
    } else if neg > pos {
        -1.0
    } else {
        reference_sign
    };
    for (_, f) in fits.iter_mut() {
        if f.cos_angle != 0.0 && f.cos_angle.signum() != sign {
            f.matrix = -f.matrix;
            f.cos_angle = -f.cos_angle;
        }
    }

    let mut conventions: Vec<(usize, Matrix3<f64>)> = Vec::new();
    for (s, f) in &fits {
        let p = nearest_permutation(&f.matrix);
        let residual_turn = rotation_angle_deg(&(f.matrix * p.transpose()));
        let is_convention = p != Matrix3::identity() && residual_turn <= cfg.alignment.convention_within_deg;
        let proper = f.matrix.determinant() > 0.0;
        let angle_deg = if is_convention || !proper { residual_turn } else { rotation_angle_deg(&f.matrix) };
        let applied = f.uncertainty_deg <= cfg.alignment.max_applied_uncertainty_deg;
        if applied {
            intr.align[*s] = f.matrix;
        }
        if is_convention {
            conventions.push((*s, p));
        }
        intr.align_fit[*s] = Some(*f);
        if let Some(m) = intr.report_mut(*s).and_then(|r| r.magnetometer.as_mut()) {
            m.alignment = Some(Alignment {
                matrix: to_rows(&f.matrix),
                angle_deg,
                uncertainty_deg: f.uncertainty_deg,
                proper,
                convention: is_convention.then(|| describe(&p)),
                applied,
                residual_deg: f.residual_rad.to_degrees(),
                poses: f.poses,
                gyro_windows: f.gyro_windows,
                gyro_rate_ratio: f.gyro_rate_ratio,
            });
        }
    }

    gyro_units(&fits, warnings);

    // One warning for a convention every aligned sensor shares.
    let shared = conventions.len() > 1 && conventions.len() == fits.len() && conventions.iter().all(|c| c.1 == conventions[0].1);
    let groups: Vec<Vec<(usize, Matrix3<f64>)>> =
        if shared { vec![conventions.clone()] } else { conventions.iter().map(|c| vec![*c]).collect() };
    for g in groups {
        let p = g[0].1;
        let sensors: Vec<usize> = g.iter().map(|c| c.0).collect();
        let chip = if p == mpu9250() { ", as in an MPU-9250's AK8963" } else { "" };
        let who = if shared { format!("Every sensor's magnetometer ({})", fmt_list(&sensors)) } else { format!("Sensor {}'s magnetometer", sensors[0]) };
        warnings.push(warn(
            WarningCode::AxisConvention,
            (!shared).then_some(sensors[0]),
            Some(Quantity::Magnetometer),
            format!(
                "{who} labels its axes differently from its accelerometer: {}{chip}. This is the chip's convention, not a fault of the field; the alignment maps the magnetometer into the accelerometer's axes and the rotations use it.",
                describe(&p)
            ),
        ));
    }
}

/// Gyroscope scales firmware sends instead of deg/s, as deg/s per unit
/// received: rad/s, and the raw counts of the InvenSense parts at each
/// full-scale range (MPU-6050/MPU-9250 datasheets: 131, 65.5, 32.8 and
/// 16.4 LSB per °/s at ±250, ±500, ±1000, ±2000 °/s).
const GYRO_UNITS: [(&str, f64); 5] = [
    ("rad/s", super::units::DEG_PER_RAD),
    ("raw counts at ±250 °/s (131 per °/s)", 1.0 / 131.0),
    ("raw counts at ±500 °/s (65.5 per °/s)", 1.0 / 65.5),
    ("raw counts at ±1000 °/s (32.8 per °/s)", 1.0 / 32.8),
    ("raw counts at ±2000 °/s (16.4 per °/s)", 1.0 / 16.4),
];

/// `units_suspect` for gyroscopes whose rates are not the rates at which
/// the field turned in them: the turn constraint's ratio within 10 % of a
/// unit firmware is known to send, on at least half the sensors that have
/// a ratio (one firmware sends every sensor's rates; a field disturbed at
/// one sensor moves its ratio to no unit in particular).
fn gyro_units(fits: &[(usize, AlignmentFit)], warnings: &mut Vec<Warning>) {
    let ratios: Vec<(usize, f64)> = fits.iter().filter_map(|(s, f)| Some((*s, f.gyro_rate_ratio?))).collect();
    for (name, per_dps) in GYRO_UNITS {
        let hits: Vec<(usize, f64)> = ratios.iter().copied().filter(|(_, r)| *r > 0.0 && (r / per_dps).ln().abs() < 1.1f64.ln()).collect();
        let Some(super::units::GyroGroup { sensors, all, who }) = super::units::gyro_group(&hits, ratios.len()) else { continue };
        let mean = hits.iter().map(|h| h.1.ln()).sum::<f64>() / hits.len() as f64;
        let factor = (-mean).exp();
        super::units::push_suspect(
            warnings,
            (!all).then_some(sensors[0]),
            Quantity::Gyroscope,
            1.0 / per_dps,
            format!(
                "The rates of {who} are {factor:.4} times the rate at which the field turned in them, not deg/s: the firmware probably sends {name} (a factor of {:.4}). The rotations do not depend on the gyroscope's scale; the magnetometer's alignment is made from the poses alone. Convert the rates to deg/s for rates in deg/s.",
                1.0 / per_dps
            ),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::t_widening;

    /// Student's t against its closed form at two degrees of freedom,
    /// `t = (2p − 1) / √(2p(1 − p))`, and near 1 with many.
    #[test]
    fn the_small_sample_widening_is_students_t() {
        let p: f64 = 1.0 - 1.349_898e-3; // P(Z < 3)
        let exact = (2.0 * p - 1.0) / (2.0 * p * (1.0 - p)).sqrt() / 3.0;
        assert!((t_widening(2.0, 3.0) / exact - 1.0).abs() < 1e-3, "{} against {exact}", t_widening(2.0, 3.0));
        // ν = 4: F(t) = 1/2 + 3x/4 − x³/4 with x = t / √(t² + 4).
        let t4 = t_widening(4.0, 3.0) * 3.0;
        let x = t4 / (t4 * t4 + 4.0).sqrt();
        assert!((0.5 + 0.75 * x - 0.25 * x.powi(3) - p).abs() < 1e-6, "{t4}");
        assert!((t_widening(1000.0, 3.0) - 1.0).abs() < 0.01);
        // Odd ν: ν = 1 (Cauchy) P(T > t) = 1/2 − atan(t)/π; ν = 3
        // P(|T| < t) = (2/π)(θ + sin θ cos θ), θ = atan(t/√3).
        let t1 = t_widening(1.0, 3.0) * 3.0;
        assert!((0.5 - t1.atan() / std::f64::consts::PI - (1.0 - p)).abs() < 1e-9, "{t1}");
        let th = (t_widening(3.0, 3.0) * 3.0 / 3f64.sqrt()).atan();
        assert!((0.5 * (1.0 - std::f64::consts::FRAC_2_PI * (th + th.sin() * th.cos())) - (1.0 - p)).abs() < 1e-9);
        // Far in the tail at one degree of freedom, where 10⁴ z does not
        // hold the quantile: Cauchy's t = tan(π (1/2 − p)).
        let p5 = 0.5 * libm::erfc(5.0 / std::f64::consts::SQRT_2);
        let c5 = (std::f64::consts::PI * (0.5 - p5)).tan();
        assert!((t_widening(1.0, 5.0) * 5.0 / c5 - 1.0).abs() < 1e-8, "{} against {c5}", t_widening(1.0, 5.0) * 5.0);
        // Monotone: fewer degrees of freedom, wider.
        let w: Vec<f64> = (1..60).map(|k| t_widening(k as f64, 3.0)).collect();
        assert!(w.windows(2).all(|p| p[0] > p[1] && p[1] > 1.0), "{w:?}");
    }
    use super::*;
    use crate::solve::axis_angle;

    /// Gravity and field of `n` poses spread over the sphere, in a sensor
    /// whose magnetometer has the map `a` (`x_acc = a x_mag`).
    fn poses(n: usize, a: &Matrix3<f64>, noise: f64, seed: u64) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let g_world = Vector3::new(0.0, 0.0, 9.81);
        let b_world = Vector3::new(1.5, 20.0, -44.5);
        let mut x = seed;
        let mut rnd = || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut mags = Vec::new();
        let mut accs = Vec::new();
        for i in 0..n {
            let axis = Vector3::new(rnd(), rnd(), rnd()).normalize();
            let q = axis_angle(&axis, 0.3 + 2.8 * (i as f64 / n as f64));
            let acc = q.transpose() * g_world + Vector3::new(rnd(), rnd(), rnd()) * noise * 0.2;
            let b_acc = q.transpose() * b_world;
            let mag = a.transpose() * b_acc + Vector3::new(rnd(), rnd(), rnd()) * noise;
            mags.push(mag);
            accs.push(acc);
        }
        (mags, accs)
    }

    #[test]
    fn recovers_small_turns_and_conventions() {
        let cfg = AlignmentConfig::default();
        let small = axis_angle(&Vector3::new(0.3, -0.8, 0.5).normalize(), 1.8f64.to_radians());
        for (truth, want_proper) in [(small, true), (mpu9250() * small, true), (Matrix3::identity(), true)] {
            let (m, a) = poses(14, &truth, 0.02, 7);
            let f = fit(&m, &a, &cfg).expect("fit");
            // (A, c) and (−A, −c) fit alike; the proper one is returned.
            assert_eq!(f.matrix.determinant() > 0.0, want_proper);
            let err = rotation_angle_deg(&(f.matrix * truth.transpose()));
            assert!(err < 0.1, "error {err}° (uncertainty {})", f.uncertainty_deg);
            assert!(f.uncertainty_deg < 0.2 && f.uncertainty_deg > 0.0, "{}", f.uncertainty_deg);
        }
        // An improper map: found as the proper −A, with the dip's sign flipped.
        let mirror = Matrix3::new(-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0) * small;
        let (m, a) = poses(14, &mirror, 0.02, 8);
        let f = fit(&m, &a, &cfg).expect("fit");
        assert!(rotation_angle_deg(&(-f.matrix * mirror.transpose())) < 0.1);
    }

    #[test]
    fn too_few_or_degenerate_poses_give_none() {
        let cfg = AlignmentConfig::default();
        let (m, a) = poses(5, &Matrix3::identity(), 0.0, 1);
        assert!(fit(&m, &a, &cfg).is_none());
        let zeros = vec![Vector3::zeros(); 10];
        assert!(fit(&zeros, &zeros, &cfg).is_none());
    }

    #[test]
    fn conventions_in_words() {
        assert_eq!(signed_permutations().len(), 48);
        assert_eq!(signed_permutations().iter().filter(|p| p.determinant() > 0.0).count(), 24);
        let d = describe(&mpu9250());
        assert!(d.starts_with("x and y swapped, z reversed"), "{d}");
        assert!(d.contains("are the accelerometer's y, x, −z"), "{d}");
        let nearly = mpu9250() * axis_angle(&Vector3::x(), 0.03);
        assert_eq!(nearly_perm(&nearly), mpu9250());
    }

    /// A sensor turning for `seconds` at 100 Hz about a slowly wandering
    /// axis at about 60 °/s, its magnetometer with the map `a`
    /// (`x_acc = a x_mag`), soft iron `w` and offset `o`: the turn sums, with
    /// the gyroscope's numbers multiplied by `rate_scale`.
    fn turning(a: &Matrix3<f64>, w: &Matrix3<f64>, o: &Vector3<f64>, seconds: f64, noise: f64, rate_scale: f64) -> crate::motion::TurnSums {
        let b_world = Vector3::new(1.5, 20.0, -44.5);
        let mut att = Matrix3::identity(); // body to world
        let mut sums = crate::motion::TurnSums::default();
        let mut x = 99u64;
        let mut rnd = || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let dt = 0.01;
        let w_inv = w.try_inverse().expect("invertible");
        let steps = (seconds / dt) as usize;
        for i in 0..steps {
            let t = i as f64 * dt;
            let axis = Vector3::new((0.3 * t).sin(), (0.21 * t).cos(), 0.5 + 0.4 * (0.13 * t).sin()).normalize();
            let omega = axis * 60f64.to_radians();
            let field_body = att.transpose() * b_world;
            let m_cal = a.transpose() * field_body;
            let raw = w_inv * m_cal + o + Vector3::new(rnd(), rnd(), rnd()) * noise;
            let rate = omega.map(f64::to_degrees) * rate_scale;
            sums.add(t * 1000.0, &[raw.x, raw.y, raw.z], &[rate.x, rate.y, rate.z], None, 15.0);
            att *= *Rotation3::new(omega * dt).matrix();
        }
        sums
    }

    #[test]
    fn the_turns_find_the_map_the_poses_cannot() {
        let cfg = AlignmentConfig::default();
        let w = Matrix3::new(1.05, 0.02, 0.0, 0.02, 0.97, 0.01, 0.0, 0.01, 1.01);
        let o = Vector3::new(12.0, -30.0, 5.0);
        let truth = mpu9250() * axis_angle(&Vector3::new(0.3, -0.8, 0.5).normalize(), 1.8f64.to_radians());
        let sums = turning(&truth, &w, &o, 30.0, 0.3, 1.0);
        assert!(sums.n > 100, "{} windows", sums.n);
        let t = TurnTerm::new(&sums, &w, &o, cfg.min_turn_windows).expect("turn term");
        // At the true map the constraint holds with rate ratio 1; a turn of
        // a degree away costs more.
        let ratio = t.rate_ratio(&truth).expect("ratio");
        assert!((ratio - 1.0).abs() < 0.01, "ratio {ratio}");
        let off = axis_angle(&Vector3::x(), 1f64.to_radians()) * truth;
        assert!(t.cost(&off, 1.0) > t.cost(&truth, 1.0));
        // Three poses are too few for the dip; the turns alone find the
        // MPU-9250's convention and the small turn on top of it.
        let (m, acc) = poses(3, &truth, 0.02, 3);
        assert!(fit(&m, &acc, &cfg).is_none());
        let f = fit_with_turns(&m, &acc, Some(&t), &cfg).expect("fit from the turns");
        assert_eq!(nearest_permutation(&f.matrix), mpu9250());
        let err = rotation_angle_deg(&(f.matrix * truth.transpose()));
        assert!(err < 0.3, "error {err}°");
        assert!(f.uncertainty_deg >= cfg.turn_floor_deg && err < 3.0 * f.uncertainty_deg, "{err}° against {}°", f.uncertainty_deg);
        assert_eq!(f.gyro_windows, sums.n);
    }

    #[test]
    fn a_gyroscope_in_other_units_is_left_out() {
        let cfg = AlignmentConfig::default();
        let w = Matrix3::identity();
        let o = Vector3::new(3.0, 4.0, -2.0);
        let truth = axis_angle(&Vector3::new(0.6, 0.0, 0.8), 2f64.to_radians());
        // Raw counts sent where deg/s belong (16.4 LSB per deg/s at ±2000 °/s):
        // the rates are 16.4 times too large.
        let sums = turning(&truth, &w, &o, 30.0, 0.3, 16.4);
        let t = TurnTerm::new(&sums, &w, &o, 1).expect("turn term");
        let ratio = t.rate_ratio(&truth).expect("ratio");
        assert!((ratio * 16.4 - 1.0).abs() < 0.02, "ratio {ratio}");
        let (m, acc) = poses(3, &truth, 0.02, 3);
        assert!(fit_with_turns(&m, &acc, Some(&t), &cfg).is_none(), "no fit from a gyroscope in the wrong units");
        // With poses enough, the poses alone decide and the ratio is reported.
        let (m, acc) = poses(14, &truth, 0.02, 4);
        let f = fit_with_turns(&m, &acc, Some(&t), &cfg).expect("fit");
        assert_eq!(f.gyro_windows, 0);
        assert!(f.gyro_rate_ratio.is_some_and(|r| r < 0.1));
        assert_eq!(f.matrix, fit(&m, &acc, &cfg).expect("poses alone").matrix);
    }

    #[test]
    fn turns_and_poses_together_beat_the_poses_alone() {
        let cfg = AlignmentConfig::default();
        let w = Matrix3::new(0.98, 0.01, 0.0, 0.01, 1.03, 0.0, 0.0, 0.0, 1.0);
        let o = Vector3::new(-8.0, 2.0, 15.0);
        let truth = axis_angle(&Vector3::new(-0.2, 0.9, 0.4).normalize(), 1.5f64.to_radians());
        let sums = turning(&truth, &w, &o, 60.0, 0.3, 1.0);
        let t = TurnTerm::new(&sums, &w, &o, cfg.min_turn_windows).expect("turn term");
        let (mut sq_alone, mut sq_both) = (0.0, 0.0);
        for seed in 0..12 {
            let (m, acc) = poses(6, &truth, 0.3, 100 + seed);
            let alone = fit(&m, &acc, &cfg).expect("poses alone");
            let both = fit_with_turns(&m, &acc, Some(&t), &cfg).expect("both");
            sq_alone += rotation_angle_deg(&(alone.matrix * truth.transpose())).powi(2);
            sq_both += rotation_angle_deg(&(both.matrix * truth.transpose())).powi(2);
            assert!(both.uncertainty_deg <= alone.uncertainty_deg + 1e-12);
        }
        assert!(sq_both < 0.7 * sq_alone, "RMS {:.3}° with the turns, {:.3}° without", (sq_both / 12.0).sqrt(), (sq_alone / 12.0).sqrt());
    }

    #[test]
    fn gyroscope_units_are_named_only_when_the_sensors_agree_on_one() {
        let fit_with = |ratio: f64| AlignmentFit {
            matrix: Matrix3::identity(),
            cos_angle: -0.8,
            residual_rad: 0.0,
            uncertainty_deg: 0.1,
            poses: 14,
            gyro_windows: 0,
            gyro_rate_ratio: Some(ratio),
        };
        let mut w = Vec::new();
        // A field disturbed at one sensor: its ratio is no unit; the rest are 1.
        let fits: Vec<(usize, AlignmentFit)> = (0..6).map(|s| (s, fit_with(if s == 5 { 0.43 } else { 1.0 + 0.01 * s as f64 }))).collect();
        gyro_units(&fits, &mut w);
        assert!(w.is_empty(), "{w:?}");
        // One sensor near 1/16.4 by chance is not the firmware's unit.
        let fits: Vec<(usize, AlignmentFit)> = (0..6).map(|s| (s, fit_with(if s == 2 { 0.06 } else { 1.0 }))).collect();
        gyro_units(&fits, &mut w);
        assert!(w.is_empty(), "{w:?}");
        // Every sensor in raw counts at ±2000 °/s: one warning for the rod.
        let fits: Vec<(usize, AlignmentFit)> = (0..6).map(|s| (s, fit_with(1.0 / 16.4 * (1.0 + 0.01 * s as f64)))).collect();
        gyro_units(&fits, &mut w);
        assert_eq!(w.len(), 1, "{w:?}");
        assert_eq!(w[0].code, WarningCode::UnitsSuspect);
        assert_eq!(w[0].sensor, None);
        assert!(w[0].message.contains("16.4 per °/s"), "{}", w[0].message);
        assert_eq!(w[0].factor, Some(16.4));
        // One IMU in rad/s.
        let mut w = Vec::new();
        gyro_units(&[(0, fit_with(57.0))], &mut w);
        assert_eq!(w.len(), 1);
        assert!(w[0].message.contains("rad/s"), "{}", w[0].message);
    }

    fn nearly_perm(a: &Matrix3<f64>) -> Matrix3<f64> {
        nearest_permutation(a)
    }
}

//! Stage 5: was the field homogeneous at each sensor? After the sensor's own
//! calibration and alignment, a homogeneous field has the same magnitude and
//! the same angle to gravity (the dip) in every pose; iron near the rod
//! changes both from pose to pose. Each spread is tested against what a
//! homogeneous field gives through the poses' noise and the calibrations'
//! own uncertainty at each pose ([`null_test`]: a χ² of the poses' number of
//! degrees of freedom, at the chance of `homogeneity_sigma` σ), with floors.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use crate::report::{Homogeneity, HomogeneitySensor, Warning, WarningCode};
use crate::solve::v3;

use super::health::SensorHealth;
use super::intrinsic::{Fitted, Intrinsics};
use super::{fmt_list, warn, Inputs, Quantity, SolveConfig};

/// Per sensor tested.
pub(crate) struct HomogeneityResult {
    pub sensors: Vec<HomogeneitySensor>,
    /// Sensors whose field was not homogeneous.
    pub inhomogeneous: Vec<usize>,
    /// Whether any sensor could be tested.
    pub tested: bool,
}

pub(crate) fn test_all(inp: &Inputs, health: &SensorHealth, intr: &Intrinsics, cfg: &SolveConfig, warnings: &mut Vec<Warning>) -> HomogeneityResult {
    let mut homog = Vec::new();
    for &s in &health.present {
        let (Some(mf), Some(af)) = (&intr.mag[s], &intr.acc[s]) else { continue };
        let mut poses = Vec::new();
        for p in inp.poses {
            let Some(sp) = p.sensor(s) else { continue };
            let (Some(m), Some(a)) = (sp.mag, sp.acc) else { continue };
            poses.push(PoseObs { mag: v3(m), acc: v3(a), n: sp.n.max(1) as f64, mag_std: sp.mag_std.map(v3), acc_std: sp.acc_std.map(v3) });
        }
        if poses.len() < 4 {
            continue;
        }
        let mags: Vec<Vector3<f64>> = poses.iter().map(|p| mf.apply(&p.mag)).collect();
        let accs: Vec<Vector3<f64>> = poses.iter().map(|p| af.apply(&p.acc)).collect();
        let lens: Vec<f64> = mags.iter().map(|m| m.norm()).collect();
        let mean = lens.iter().sum::<f64>() / lens.len() as f64;
        let sd = (lens.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / (lens.len() - 1) as f64).sqrt();
        let spread_pct = sd / mean * 100.0;
        // The dip after the alignment (which the alignment stage fitted on
        // these same poses); with too few poses for it, the plain spread of
        // the angle. The accelerometer points up at rest: inclination =
        // angle(B, up) − 90°.
        let align = intr.align_fit[s].as_ref();
        let (dip, dip_sd) = match align {
            Some(f) => (f.cos_angle.clamp(-1.0, 1.0).acos().to_degrees() - 90.0, f.residual_rad.to_degrees()),
            None => {
                let Some((a, sd)) = crate::diagnose::dip_spread(&mags, &accs) else { continue };
                (a - 90.0, sd)
            }
        };
        let mag_rep = intr.reports.iter().find(|i| i.sensor == s).and_then(|i| i.magnetometer.as_ref());
        let on_poses = mag_rep.is_some_and(|m| m.source == "poses");
        let t = null_test(&poses, mf, on_poses, af, align.map(|f| &f.matrix), magnetometer_model_error(intr, s), cfg);
        // With few poses the dip's residual rests on too few degrees of
        // freedom (n − 4 with the alignment) to tell the field from the
        // calibrations' own errors: only the magnitude is judged then.
        // Nor when the accelerometer's model is simpler than the full
        // ellipsoid: the cross-axis terms it leaves out (MEMS datasheets
        // allow ±2 %, MPU-9250) turn gravity by up to a degree without
        // changing its length, which no pose shows. Nor without an
        // alignment, whose turn the residual must not hold.
        let acc_full = intr.reports.iter().find(|i| i.sensor == s).and_then(|i| i.accelerometer.as_ref()).is_some_and(|a| a.model == "ellipsoid");
        let dip_judged = poses.len() >= cfg.homogeneity_min_dip_poses && acc_full && t.dip.is_ok();
        // Each spread against what the noise and the calibrations'
        // uncertainty predict (its χ² beyond the chance of a normal's
        // `homogeneity_sigma` σ), and beyond the floors of real sensors.
        let field_ok = spread_pct <= cfg.homogeneity_field_floor_pct || t.length.within(cfg.homogeneity_sigma);
        let dip_ok = !dip_judged || dip_sd <= cfg.homogeneity_dip_floor_deg || t.dip.is_ok_and(|d| d.within(cfg.homogeneity_sigma));
        homog.push(HomogeneitySensor {
            sensor: s,
            field_ut: mean,
            field_spread_pct: spread_pct,
            expected_field_spread_pct: t.length.expected_sd() * 100.0,
            dip_deg: dip,
            dip_spread_deg: dip_sd,
            expected_dip_spread_deg: (t.dip.unwrap_or_else(|d| d).expected_sd() / t.sin_dip).to_degrees(),
            dip_judged,
            homogeneous: field_ok && dip_ok,
        });
    }
    let inhomogeneous: Vec<usize> = homog.iter().filter(|h| !h.homogeneous).map(|h| h.sensor).collect();
    for h in homog.iter().filter(|h| !h.homogeneous) {
        warnings.push(warn(
            WarningCode::FieldInhomogeneous,
            Some(h.sensor),
            Some(Quantity::Magnetometer),
            format!(
                "The field is not homogeneous at sensor {}: after its own calibration and alignment its field magnitude still varies by {:.2} % between poses and its field-to-gravity angle by {:.2}° (the noise and the calibrations' uncertainty: {:.2} %, {:.2}°). Iron is near the rod (radiator, reinforced concrete, a door frame, tools): move the rod away from it and repeat. Its magnetometer is left out of the rotations.",
                h.sensor, h.field_spread_pct, h.dip_spread_deg, h.expected_field_spread_pct, h.expected_dip_spread_deg
            ),
        ));
    }
    HomogeneityResult { tested: !homog.is_empty(), sensors: homog, inhomogeneous }
}

/// One pose of one sensor: raw means, samples averaged, the samples' spread.
struct PoseObs {
    mag: Vector3<f64>,
    acc: Vector3<f64>,
    n: f64,
    mag_std: Option<Vector3<f64>>,
    acc_std: Option<Vector3<f64>>,
}

/// One spread against its null hypothesis (a homogeneous field).
#[derive(Debug, Clone, Copy)]
struct Judged {
    /// The generalised least-squares residual `r' Σ⁻¹ r`.
    chi2: f64,
    /// Its degrees of freedom.
    dof: f64,
    /// The residual's variance per degree of freedom the null predicts.
    expected_var: f64,
}

impl Judged {
    fn within(&self, sigma: f64) -> bool {
        self.chi2 <= chi2_upper(self.dof, sigma)
    }
    fn expected_sd(&self) -> f64 {
        let v = self.expected_var.max(0.0).sqrt();
        if v.is_finite() {
            v
        } else {
            0.0
        }
    }
}

/// The magnitude's and the dip's tests of one sensor.
struct NullTest {
    length: Judged,
    /// `Err` without an alignment: not judged.
    dip: std::result::Result<Judged, Judged>,
    /// sin of the field-to-gravity angle (the dip's rows are cosines).
    sin_dip: f64,
}

/// What a homogeneous field predicts for the poses' calibrated field
/// lengths and field-to-gravity angles, and how far they are from it.
///
/// Under the null hypothesis a pose's calibrated length `|cᵢ|` (relative to
/// the fitted radius) errs by its mean's noise (the samples' spread over
/// √n, through the calibration) and by the calibration's own error at that
/// pose's direction, `gᵢ · δθ`: one parameter error `δθ` for every pose,
/// with the fit's covariance `(J'J)⁻¹ σ²` propagated to the pose (its
/// Jacobian `gᵢ`). Its `σ²` is a point's noise under the same hypothesis:
/// the fit's residual variance, but no more than a single sample's variance
/// the holds show (in an inhomogeneous field the residual grows with the
/// iron; the null's calibration is as uncertain as its noise makes it, not
/// as the iron). So the lengths have the covariance
/// `Σ = D + G C G'`, and `min_μ (ℓ − μ)' Σ⁻¹ (ℓ − μ)` is χ² with n − 1
/// degrees of freedom: a spread the calibration's error explains (a
/// pattern along `G`) is not taken for iron, and one it cannot (iron bends
/// the field pose by pose) is, however uncertain the fit. The dip's rows
/// `uᵢ' A vᵢ` (alignment.rs) likewise, with the accelerometer's calibration
/// too and the alignment's four parameters (its turn and the dip) fitted
/// out: n − 4 degrees of freedom. A magnetometer model simpler than the
/// full ellipsoid adds its misfit `model_err` to every pose alike.
#[allow(clippy::too_many_arguments)]
fn null_test(poses: &[PoseObs], mf: &Fitted, on_poses: bool, af: &Fitted, align: Option<&Matrix3<f64>>, model_err: f64, cfg: &SolveConfig) -> NullTest {
    let n = poses.len();
    let floor = cfg.ellipsoid.noise_floor_rel.powi(2);
    let per_axis = |sd: &Option<Vector3<f64>>, radius: f64| sd.map(|sd| sd.norm_squared() / 3.0 / radius.max(1e-300).powi(2));
    // A single sample's variance, relative to the radius, over the poses.
    let sample_var = |f: &dyn Fn(&PoseObs) -> Option<f64>| {
        let v: Vec<f64> = poses.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let mag_sample = sample_var(&|p| per_axis(&p.mag_std, mf.fit.radius));
    // A point's variance under the null: fitted on the pose means, theirs
    // (the samples' over √n: the fit's residual, on a few more poses than
    // parameters, is too unsure to tell); fitted on voxels of the motion,
    // the residual's, but no more than a single sample's.
    let mag_var = if on_poses {
        sample_var(&|p| per_axis(&p.mag_std, mf.fit.radius).map(|v| v / p.n)).unwrap_or(mf.fit.residual_var_rel)
    } else {
        mag_sample.map_or(mf.fit.residual_var_rel, |v| mf.fit.residual_var_rel.min(v))
    }
    .max(floor);
    let acc_mean_var = sample_var(&|p| per_axis(&p.acc_std, af.fit.radius).map(|v| v / p.n)).unwrap_or(0.0);
    let acc_var = af.fit.residual_var_rel.max(acc_mean_var).max(floor);
    let lm = factor(&mf.fit.param_cov_unit, mag_var);
    let la = factor(&af.fit.param_cov_unit, acc_var);
    let mu = mf.fit.unit_det_matrix();
    let au = af.fit.unit_det_matrix();
    let a = align.copied().unwrap_or_else(Matrix3::identity);

    let mut len_y = DVector::zeros(n);
    let mut len_d = DVector::zeros(n);
    let mut len_f = DMatrix::zeros(n, 9);
    let mut dip_y = DVector::zeros(n);
    let mut dip_d = DVector::zeros(n);
    let mut dip_f = DMatrix::zeros(n, 18);
    let mut dip_x = DMatrix::zeros(n, 4);
    for (i, p) in poses.iter().enumerate() {
        let (c, jm) = mf.fit.calibrated_jacobian(&p.mag);
        let (g, ja) = af.fit.calibrated_jacobian(&p.acc);
        let (lc, lg) = (c.norm().max(1e-300), g.norm().max(1e-300));
        let (v, u) = (c / lc, g / lg);
        let var_m = per_axis(&p.mag_std, mf.fit.radius).map_or(0.0, |v| v / p.n);
        let var_a = per_axis(&p.acc_std, af.fit.radius).map_or(0.0, |v| v / p.n);
        len_y[i] = lc;
        len_d[i] = (mu.transpose() * v).norm_squared() * var_m + model_err * model_err + floor;
        len_f.row_mut(i).copy_from(&(v.transpose() * jm * lm));
        // x = u' A v: its gradients by the field's and gravity's vectors.
        let w = a * v;
        let dx_dc = (Matrix3::identity() - v * v.transpose()) * a.transpose() * u / lc;
        let dx_dg = (Matrix3::identity() - u * u.transpose()) * w / lg;
        dip_y[i] = u.dot(&w);
        dip_d[i] = (mu.transpose() * dx_dc).norm_squared() * var_m
            + (au.transpose() * dx_dg).norm_squared() * var_a
            + (dx_dc.norm_squared() + dx_dg.norm_squared()) * (model_err * model_err + floor);
        dip_f.view_mut((i, 0), (1, 9)).copy_from(&(dx_dc.transpose() * jm * lm));
        dip_f.view_mut((i, 9), (1, 9)).copy_from(&(dx_dg.transpose() * ja * la));
        let gr = w.cross(&u);
        dip_x.row_mut(i).copy_from(&nalgebra::RowVector4::new(gr.x, gr.y, gr.z, -1.0));
    }
    let ones = DMatrix::from_element(n, 1, 1.0);
    let length = gls(&len_y, &ones, &len_d, &len_f);
    let cos = dip_y.mean().clamp(-1.0, 1.0);
    // Without an alignment (too few poses for it) the dip's spread is
    // only reported, about its mean.
    let dip_cols = if align.is_some() && n > 4 { dip_x } else { dip_x.columns(3, 1).into_owned() };
    let dip = gls(&dip_y, &dip_cols, &dip_d, &dip_f);
    let dip = if align.is_some() && n > 4 { Ok(dip) } else { Err(dip) };
    NullTest { length, dip, sin_dip: (1.0 - cos * cos).max(1e-6).sqrt() }
}

/// `L` with `L L' = cov · var` (cov symmetric, positive semi-definite).
fn factor(cov: &nalgebra::SMatrix<f64, 9, 9>, var: f64) -> nalgebra::SMatrix<f64, 9, 9> {
    let e = nalgebra::SymmetricEigen::new(*cov * var);
    let mut l = e.eigenvectors;
    for (k, lambda) in e.eigenvalues.iter().enumerate() {
        let s = lambda.max(0.0).sqrt();
        l.column_mut(k).scale_mut(s);
    }
    l
}

/// Generalised least squares of `y` on the columns of `x` under the
/// covariance `Σ = diag(d) + F F'` (Woodbury: only `F`'s width is
/// inverted): `min_β (y − Xβ)' Σ⁻¹ (y − Xβ)`, χ² with n − k degrees of
/// freedom when the model holds; and `tr(P Σ) / (n − k)`, the variance per
/// degree of freedom of the ordinary residual `P y` it predicts.
fn gls(y: &DVector<f64>, x: &DMatrix<f64>, d: &DVector<f64>, f: &DMatrix<f64>) -> Judged {
    let (n, k) = (y.len(), x.ncols());
    let dof = n.saturating_sub(k).max(1) as f64;
    let dinv = d.map(|v| 1.0 / v.max(1e-300));
    let mut yx = DMatrix::zeros(n, k + 1);
    yx.column_mut(0).copy_from(y);
    yx.view_mut((0, 1), (n, k)).copy_from(x);
    let dyx = DMatrix::from_fn(n, k + 1, |i, j| yx[(i, j)] * dinv[i]);
    let df = DMatrix::from_fn(n, f.ncols(), |i, j| f[(i, j)] * dinv[i]);
    // `A.tr_mul(B)` is `A' B` without a transposed copy of `A`.
    let kk = DMatrix::identity(f.ncols(), f.ncols()) + f.tr_mul(&df);
    let b = f.tr_mul(&dyx);
    let q = yx.tr_mul(&dyx) - b.tr_mul(&kk.cholesky().map_or_else(|| DMatrix::zeros(f.ncols(), k + 1), |c| c.solve(&b)));
    let qxx = q.view((1, 1), (k, k)).into_owned();
    let qxy = q.view((1, 0), (k, 1)).into_owned();
    let chi2 = match qxx.clone().cholesky() {
        Some(c) => q[(0, 0)] - (qxy.transpose() * c.solve(&qxy))[(0, 0)],
        None => f64::INFINITY,
    };
    // tr(P Σ) = tr Σ − tr((X'X)⁻¹ X'ΣX).
    let xf = x.tr_mul(f);
    let xdx = DMatrix::from_fn(k, k, |i, j| (0..n).map(|r| x[(r, i)] * d[r] * x[(r, j)]).sum::<f64>());
    let xsx = xdx + &xf * xf.transpose();
    let tr_hat = x.tr_mul(x).cholesky().map_or(0.0, |c| c.solve(&xsx).trace());
    let tr = d.sum() + f.norm_squared() - tr_hat;
    Judged { chi2: chi2.max(0.0), dof, expected_var: tr / dof }
}

/// The upper point of χ² with `dof` degrees of freedom that a normal
/// variable passes beyond `z` σ as often (Wilson–Hilferty: χ²/k is nearly
/// normal after a cube root, with mean 1 − 2/(9k) and variance 2/(9k);
/// its tail points err on the high side for a few degrees of freedom).
pub(crate) fn chi2_upper(dof: f64, z: f64) -> f64 {
    let k = dof.max(1.0);
    let h = 2.0 / (9.0 * k);
    k * (1.0 - h + z * h.sqrt()).max(0.0).powi(3)
}

/// What a magnetometer model simpler than the full ellipsoid leaves in its
/// calibrated field, relative to it: the spread of the calibrated lengths
/// of the points it was fitted on (voxel means, whose own noise is below
/// the samples': the spread is the model's misfit, or bounds it). The soft
/// iron such a model leaves out (a few % of gain: a sphere fitted to a
/// weak field's noisy turns) stretches and turns every calibrated vector by
/// that much, so the poses' field magnitudes and dips vary by it in a
/// homogeneous field. 0 for the full ellipsoid.
fn magnetometer_model_error(intr: &Intrinsics, s: usize) -> f64 {
    match intr.reports.iter().find(|i| i.sensor == s).and_then(|i| i.magnetometer.as_ref()) {
        Some(m) if m.model != "ellipsoid" => m.field_spread_pct / 100.0,
        _ => 0.0,
    }
}

/// The report's verdict: the field, the sensors, or not known yet.
pub(crate) fn verdict(h: HomogeneityResult, raw_fail_explained_by_sensor: bool) -> Homogeneity {
    let HomogeneityResult { sensors, inhomogeneous, tested } = h;
    if !inhomogeneous.is_empty() {
        Homogeneity {
            verdict: "field_inhomogeneous".into(),
            message: format!(
                "The field is not homogeneous at sensor{} {}: iron near the rod, not the sensors, bends it there. Those magnetometers were left out of the rotations.",
                if inhomogeneous.len() > 1 { "s" } else { "" },
                fmt_list(&inhomogeneous)
            ),
            sensors,
        }
    } else if !tested {
        Homogeneity {
            verdict: "undetermined".into(),
            message: "The poses do not determine the sensors' own calibrations, so the homogeneity of the field cannot be tested yet.".into(),
            sensors,
        }
    } else if raw_fail_explained_by_sensor {
        Homogeneity {
            verdict: "sensor_error".into(),
            message: "The field is homogeneous; the deformed eq. 7 magnetometer matrices come from the sensors' own offsets and gains, which the intrinsic calibration removes.".into(),
            sensors,
        }
    } else {
        Homogeneity {
            verdict: "homogeneous".into(),
            message: "The field is homogeneous at every sensor tested, within the noise.".into(),
            sensors,
        }
    }
}

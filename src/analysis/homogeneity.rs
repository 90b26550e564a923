//! Stage 5: was the field homogeneous at each sensor? After the sensor's own
//! calibration and alignment, a homogeneous field has the same magnitude and
//! the same angle to gravity (the dip) in every pose; iron near the rod
//! changes both from pose to pose. Each spread is tested against what a
//! homogeneous field gives through the poses' noise and the calibrations'
//! own uncertainty at each pose ([`null_test`]: a χ² of the poses' number of
//! degrees of freedom, at the chance of `homogeneity_sigma` σ), with floors.

use nalgebra::{DMatrix, Matrix3, SMatrix, Vector3};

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

    let use_align = align.is_some() && n > 4;
    // z = [y, x…] of each row: the length's [ℓ, 1]; the dip's
    // [u'Av, the alignment's turn (3), its dip (−1)].
    let mut len = GlsSums::<9, 2>::new();
    let mut dip = GlsSums::<18, 5>::new();
    let mut cos_sum = 0.0;
    for p in poses {
        let (c, jm) = mf.fit.calibrated_jacobian(&p.mag);
        let (g, ja) = af.fit.calibrated_jacobian(&p.acc);
        let (lc, lg) = (c.norm().max(1e-300), g.norm().max(1e-300));
        let (v, u) = (c / lc, g / lg);
        let var_m = per_axis(&p.mag_std, mf.fit.radius).map_or(0.0, |v| v / p.n);
        let var_a = per_axis(&p.acc_std, af.fit.radius).map_or(0.0, |v| v / p.n);
        let d = (mu.transpose() * v).norm_squared() * var_m + model_err * model_err + floor;
        let f = (v.transpose() * jm * lm).transpose();
        len.add(&[lc, 1.0], d, &f.into());
        // x = u' A v: its gradients by the field's and gravity's vectors.
        let w = a * v;
        let dx_dc = (Matrix3::identity() - v * v.transpose()) * a.transpose() * u / lc;
        let dx_dg = (Matrix3::identity() - u * u.transpose()) * w / lg;
        let x = u.dot(&w);
        cos_sum += x;
        let d = (mu.transpose() * dx_dc).norm_squared() * var_m
            + (au.transpose() * dx_dg).norm_squared() * var_a
            + (dx_dc.norm_squared() + dx_dg.norm_squared()) * (model_err * model_err + floor);
        let mut f = [0.0; 18];
        f[..9].copy_from_slice((dx_dc.transpose() * jm * lm).as_slice());
        f[9..].copy_from_slice((dx_dg.transpose() * ja * la).as_slice());
        let gr = w.cross(&u);
        dip.add(&[x, gr.x, gr.y, gr.z, -1.0], d, &f);
    }
    let length = len.judge(&[1]);
    let cos = (cos_sum / n as f64).clamp(-1.0, 1.0);
    // Without an alignment (too few poses for it) the dip's spread is
    // only reported, about its mean.
    let dip = if use_align { Ok(dip.judge(&[1, 2, 3, 4])) } else { Err(dip.judge(&[4])) };
    NullTest { length, dip, sin_dip: (1.0 - cos * cos).max(1e-6).sqrt() }
}

/// `L` with `L L' = cov · var` (cov symmetric, positive semi-definite: the
/// simpler models leave their unused parameters' rows 0). A Cholesky that
/// gives a pivot at rounding level (below 1e-13 of the largest diagonal,
/// where a semi-definite matrix's column is 0 too) a zero column.
fn factor(cov: &SMatrix<f64, 9, 9>, var: f64) -> SMatrix<f64, 9, 9> {
    let c = cov * var;
    let tol = 1e-13 * (0..9).map(|i| c[(i, i)]).fold(0.0, f64::max);
    let mut l = SMatrix::<f64, 9, 9>::zeros();
    for j in 0..9 {
        let pivot = c[(j, j)] - (0..j).map(|k| l[(j, k)] * l[(j, k)]).sum::<f64>();
        if !(pivot > tol) {
            continue;
        }
        let r = pivot.sqrt();
        l[(j, j)] = r;
        for i in j + 1..9 {
            l[(i, j)] = (c[(i, j)] - (0..j).map(|k| l[(i, k)] * l[(j, k)]).sum::<f64>()) / r;
        }
    }
    l
}

/// The sums of a generalised least squares of `y` on the columns of `x`
/// under the covariance `Σ = diag(d) + F F'`, one row at a time (`z` is
/// `[y, x…]`, `K` wide; `F`'s rows are `M` wide): `Z'D⁻¹Z`, `F'D⁻¹F`,
/// `F'D⁻¹Z`, and for the trace `Z'Z`, `Z'DZ`, `Z'F`, `Σd`, `‖F‖²`. Only
/// the upper triangles of the symmetric ones are summed.
struct GlsSums<const M: usize, const K: usize> {
    zdz: [[f64; K]; K],
    fdf: [[f64; M]; M],
    fdz: [[f64; K]; M],
    zz: [[f64; K]; K],
    zsz: [[f64; K]; K],
    zf: [[f64; M]; K],
    d_sum: f64,
    f_sq: f64,
    n: usize,
}

impl<const M: usize, const K: usize> GlsSums<M, K> {
    fn new() -> Self {
        GlsSums { zdz: [[0.0; K]; K], fdf: [[0.0; M]; M], fdz: [[0.0; K]; M], zz: [[0.0; K]; K], zsz: [[0.0; K]; K], zf: [[0.0; M]; K], d_sum: 0.0, f_sq: 0.0, n: 0 }
    }

    fn add(&mut self, z: &[f64; K], d: f64, f: &[f64; M]) {
        let dinv = 1.0 / d.max(1e-300);
        for a in 0..K {
            let (za, zda, zsa) = (z[a], z[a] * dinv, z[a] * d);
            for b in a..K {
                self.zdz[a][b] += zda * z[b];
                self.zz[a][b] += za * z[b];
                self.zsz[a][b] += zsa * z[b];
            }
            let zf = &mut self.zf[a];
            for m in 0..M {
                zf[m] += za * f[m];
            }
        }
        for m in 0..M {
            let fdm = f[m] * dinv;
            let row = &mut self.fdf[m];
            for q in m..M {
                row[q] += fdm * f[q];
            }
            let fdz = &mut self.fdz[m];
            for a in 0..K {
                fdz[a] += fdm * z[a];
            }
            self.f_sq += f[m] * f[m];
        }
        self.d_sum += d;
        self.n += 1;
    }

    /// The GLS of `y` on the columns `cols` of `z` (1-based: `z[0]` is
    /// `y`), `min_β (y − Xβ)' Σ⁻¹ (y − Xβ)` through Woodbury (only `F`'s
    /// width is inverted), χ² with n − k degrees of freedom when the model
    /// holds; and `tr(P Σ) / (n − k)`, the variance per degree of freedom of
    /// the ordinary residual `P y` it predicts.
    fn judge(&self, cols: &[usize]) -> Judged {
        let k = cols.len();
        let dof = self.n.saturating_sub(k).max(1) as f64;
        let sym = |s: &[[f64; K]; K], a: usize, b: usize| if a <= b { s[a][b] } else { s[b][a] };
        // Z'Σ⁻¹Z = Z'D⁻¹Z − (F'D⁻¹Z)' (I + F'D⁻¹F)⁻¹ (F'D⁻¹Z), on [y, cols].
        let pick: Vec<usize> = std::iter::once(0).chain(cols.iter().copied()).collect();
        let kk = DMatrix::from_fn(M, M, |a, b| if a <= b { self.fdf[a][b] } else { self.fdf[b][a] } + if a == b { 1.0 } else { 0.0 });
        let b = DMatrix::from_fn(M, k + 1, |m, j| self.fdz[m][pick[j]]);
        let kb = kk.cholesky().map_or_else(|| DMatrix::zeros(M, k + 1), |c| c.solve(&b));
        let q = DMatrix::from_fn(k + 1, k + 1, |i, j| sym(&self.zdz, pick[i], pick[j])) - b.tr_mul(&kb);
        let qxx = q.view((1, 1), (k, k)).into_owned();
        let qxy = q.view((1, 0), (k, 1)).into_owned();
        let chi2 = match qxx.cholesky() {
            Some(c) => q[(0, 0)] - qxy.dot(&c.solve(&qxy)),
            None => f64::INFINITY,
        };
        // tr(P Σ) = tr Σ − tr((X'X)⁻¹ X'ΣX), X'ΣX = X'DX + (X'F)(X'F)'.
        let xsx = DMatrix::from_fn(k, k, |i, j| {
            let (a, b) = (cols[i], cols[j]);
            sym(&self.zsz, a, b) + (0..M).map(|m| self.zf[a][m] * self.zf[b][m]).sum::<f64>()
        });
        let xx = DMatrix::from_fn(k, k, |i, j| sym(&self.zz, cols[i], cols[j]));
        let tr_hat = xx.cholesky().map_or(0.0, |c| c.solve(&xsx).trace());
        let tr = self.d_sum + self.f_sq - tr_hat;
        Judged { chi2: chi2.max(0.0), dof, expected_var: tr / dof }
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::building::Rng;

    /// The same GLS with `Σ` written out and inverted whole.
    fn dense(y: &DMatrix<f64>, x: &DMatrix<f64>, d: &[f64], f: &DMatrix<f64>) -> (f64, f64) {
        let n = y.nrows();
        let sigma = DMatrix::from_fn(n, n, |i, j| if i == j { d[i] } else { 0.0 }) + f * f.transpose();
        let si = sigma.clone().cholesky().expect("Σ positive definite").inverse();
        let beta = (x.transpose() * &si * x).cholesky().expect("X'Σ⁻¹X").solve(&(x.transpose() * &si * y));
        let r = y - x * beta;
        let chi2 = (r.transpose() * &si * &r)[(0, 0)];
        let p = DMatrix::identity(n, n) - x * (x.transpose() * x).cholesky().expect("X'X").inverse() * x.transpose();
        (chi2, (p * sigma).trace() / (n - x.ncols()) as f64)
    }

    #[test]
    fn the_row_sums_give_the_dense_gls() {
        let mut rng = Rng::new(7);
        for (n, cols) in [(6usize, vec![4usize]), (9, vec![1, 2, 3, 4]), (40, vec![1, 2, 3, 4]), (13, vec![2])] {
            let mut sums = GlsSums::<18, 5>::new();
            let (mut y, mut x, mut f, mut d) = (DMatrix::zeros(n, 1), DMatrix::zeros(n, cols.len()), DMatrix::zeros(n, 18), vec![0.0; n]);
            for i in 0..n {
                let z: [f64; 5] = std::array::from_fn(|_| rng.normal());
                let fi: [f64; 18] = std::array::from_fn(|_| 0.3 * rng.normal());
                d[i] = 0.5 + rng.uniform();
                sums.add(&z, d[i], &fi);
                y[(i, 0)] = z[0];
                for (j, &c) in cols.iter().enumerate() {
                    x[(i, j)] = z[c];
                }
                f.row_mut(i).copy_from_slice(&fi);
            }
            let got = sums.judge(&cols);
            let (chi2, var) = dense(&y, &x, &d, &f);
            assert!((got.chi2 - chi2).abs() <= 1e-9 * chi2, "n {n}: χ² {} against {chi2}", got.chi2);
            assert!((got.expected_var - var).abs() <= 1e-9 * var, "n {n}: variance {} against {var}", got.expected_var);
            assert_eq!(got.dof, (n - cols.len()) as f64);
        }
    }

    #[test]
    fn the_factor_of_a_semidefinite_covariance() {
        let mut rng = Rng::new(3);
        // Full rank, rank 5 (a product of 9×5), and the sphere's 4 slots.
        for rank in [9usize, 5, 4] {
            let g = SMatrix::<f64, 9, 9>::from_fn(|_, j| if j < rank { rng.normal() } else { 0.0 });
            let mut cov = g * g.transpose();
            if rank == 4 {
                cov = SMatrix::from_fn(|i, j| if i < 4 && j < 4 { cov[(i, j)] } else { 0.0 });
            }
            let l = factor(&cov, 2.5);
            let err = (l * l.transpose() - cov * 2.5).abs().max();
            assert!(err <= 1e-12 * cov.abs().max(), "rank {rank}: |LL' − C| = {err}");
            assert!(l.iter().all(|v| v.is_finite()));
        }
    }
}

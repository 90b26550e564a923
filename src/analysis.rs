//! From poses and motion data to the report: every sensor's intrinsic
//! calibration, the paper's checks, the proper rotations, the homogeneity
//! test and the warnings that explain them.

use crate::sorted_map::SortedMap;

use nalgebra::{Matrix3, Vector3};

use crate::diagnose::{dip_spread, excitation, Health, SolveConfig, Status};
use crate::error::{Error, ErrorKind, Result};
use crate::motion::{GyroPairs, Thinned};
use crate::pose::Pose;
use crate::report::*;
use crate::solve::ellipsoid::{self, EllipsoidFit, Model};
use crate::solve::wahba::WahbaSums;
use crate::solve::{
    angle_between_deg, arr, eq7, orthogonality_error, polar, rotation_angle_deg, rotation_axis, to_rows, v3,
};
use crate::MAX_SENSORS;

/// The quantities, in report order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Magnetometer,
    Accelerometer,
    Gyroscope,
}

impl Quantity {
    pub fn name(self) -> &'static str {
        match self {
            Quantity::Magnetometer => "magnetometer",
            Quantity::Accelerometer => "accelerometer",
            Quantity::Gyroscope => "gyroscope",
        }
    }
}

/// Everything the analysis reads.
pub struct Inputs<'a> {
    pub poses: &'a [Pose],
    /// Voxel-thinned magnetometer samples per sensor.
    pub mag_thin: &'a [Thinned],
    /// Voxel-thinned still accelerometer samples per sensor.
    pub acc_thin: &'a [Thinned],
    pub gyro: &'a GyroPairs,
    /// Separate stretches of turning that fed `gyro` (its independent pieces).
    pub gyro_segments: u64,
    /// Per sensor: magnetometer, accelerometer, gyroscope health.
    pub health: &'a [[Health; 3]],
    pub input: InputSummary,
    /// Magnetometer fits of the motion points already made (by sensor);
    /// `None` entries are fitted here.
    pub mag_fits: &'a [Option<Result<MagFit>>],
}

/// A magnetometer's ellipsoid fit and its figures: the costly part of the
/// analysis, which the engine may keep between reports.
#[derive(Debug, Clone, PartialEq)]
pub struct MagFit {
    pub fit: EllipsoidFit,
    pub quality: ellipsoid::Quality,
    /// Outliers among all the points.
    pub outliers: usize,
    /// Points judged (all voxels, or the pose means).
    pub points: usize,
    /// "motion" or "poses".
    pub source: &'static str,
}

/// Voxel-thinned motion points needed before the fit uses them rather than
/// the pose means.
pub const MIN_MOTION_POINTS: usize = 50;

/// Fits a magnetometer's ellipsoid on an even subsample of `pts` (the
/// voxels already spread the directions evenly) and judges coverage and
/// outliers on them all.
pub fn fit_magnetometer(pts: &[Vector3<f64>], counts: Option<&[u32]>, source: &'static str, cfg: &SolveConfig) -> Result<MagFit> {
    let step = pts.len().div_ceil(MAX_FIT_POINTS).max(1);
    let fit_pts: Vec<Vector3<f64>> = pts.iter().step_by(step).copied().collect();
    let fit = ellipsoid::fit(&fit_pts, None, Model::Ellipsoid, &cfg.ellipsoid)?;
    let (quality, outliers) = ellipsoid::quality_on(&fit, pts, counts, &cfg.ellipsoid);
    Ok(MagFit { fit, quality, outliers, points: pts.len(), source })
}

/// Most points an ellipsoid is fitted on; more only cost time (the
/// magnetometer's voxel-thinned motion points are subsampled evenly).
const MAX_FIT_POINTS: usize = 600;

/// Lengths no healthy reading reaches: 200 µT (Earth's field ≤ 66 µT),
/// 4 g at rest, 2000 deg/s.
const LIMITS: [f64; 3] = [200.0, 4.0 * crate::STANDARD_GRAVITY, 2000.0];

struct Fitted {
    fit: EllipsoidFit,
    /// `calibrated = m · (raw − o)`.
    m: Matrix3<f64>,
}

impl Fitted {
    fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.m * (x - self.fit.offset)
    }
}

fn warn(code: &str, sensor: Option<usize>, q: Option<Quantity>, message: String) -> Warning {
    Warning { code: code.into(), sensor, quantity: q.map(|q| q.name().to_string()), message }
}

fn model_name(m: Model) -> &'static str {
    match m {
        Model::Ellipsoid => "ellipsoid",
        Model::Diagonal => "diagonal",
        Model::Sphere => "sphere",
    }
}

/// Largest gain error implied by a det-1 soft-iron matrix `S` (`G ∝ S⁻¹`), %.
fn gain_error_pct(s: &Matrix3<f64>) -> f64 {
    let e = s.symmetric_eigenvalues();
    e.iter().map(|l| (1.0 / l - 1.0).abs()).fold(0.0, f64::max) * 100.0
}

fn fmt_list(v: &[usize]) -> String {
    v.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ")
}

/// One quantity's rotation for one sensor pair.
struct QRot {
    q: Quantity,
    sums: WahbaSums,
    rotation: Matrix3<f64>,
    residual_rms: f64,
    pairs: u64,
    vectors: &'static str,
    excitation: Vector3<f64>,
    /// Fisher information, 1/rad².
    info: Matrix3<f64>,
}

impl QRot {
    fn uncertainty_deg(&self) -> f64 {
        uncertainty_deg(&self.info)
    }
}

/// At most 180°, the largest angle error there is: an information matrix
/// that cannot be inverted (or whose inverse overflows) means "anything".
fn uncertainty_deg(info: &Matrix3<f64>) -> f64 {
    match info.try_inverse() {
        Some(p) if p.trace() >= 0.0 => p.trace().sqrt().to_degrees().min(MAX_UNCERTAINTY_DEG),
        _ => MAX_UNCERTAINTY_DEG,
    }
}

const MAX_UNCERTAINTY_DEG: f64 = 180.0;

/// Rotation from paired vectors with uniform weights; the noise estimated
/// from the residual (floored).
///
/// `directions`: the reference-frame vectors before any centring, whose
/// spread of directions decides the excitation (centred vectors of poses
/// that all point one way are noise, not directions).
fn vector_rotation(
    q: Quantity,
    r: &[Vector3<f64>],
    k: &[Vector3<f64>],
    directions: &[Vector3<f64>],
    vectors: &'static str,
    floor: f64,
) -> Option<QRot> {
    if r.len() < 2 {
        return None;
    }
    let mut s = WahbaSums::default();
    for (a, b) in r.iter().zip(k) {
        s.add(a, b, 1.0);
    }
    let fit = s.solve().ok()?;
    let n = r.len() as f64;
    let dof = (3.0 * n - 3.0).max(1.0);
    let sigma2 = (fit.weighted_sse / dof).max(floor * floor);
    Some(QRot {
        q,
        sums: s.scaled(1.0 / sigma2),
        rotation: fit.rotation,
        residual_rms: (fit.weighted_sse / (3.0 * n)).sqrt(),
        pairs: r.len() as u64,
        vectors,
        excitation: excitation(directions),
        info: fit.information / sigma2,
    })
}

/// Rotation from the gyroscope pair sums. The polar factor of the linear
/// fit `A = Σ r k' (Σ k k')⁻¹` is used when the rates span three directions:
/// it is insensitive to per-axis scale errors (their symmetric part goes into
/// the stretch), unlike the plain Procrustes solution.
fn gyro_rotation(
    rr: &Matrix3<f64>,
    rk: &Matrix3<f64>,
    kk: &Matrix3<f64>,
    n: u64,
    segments: u64,
    floor: f64,
) -> Option<QRot> {
    if n < 10 {
        return None;
    }
    let nf = n as f64;
    let e = kk.symmetric_eigenvalues();
    let cond = e.max() / e.min().max(1e-300);
    let rotation = if cond < 1e4 {
        let a = rk * kk.try_inverse()?;
        let p = polar::polar(&a).ok()?;
        if !p.proper {
            return None;
        }
        p.rotation
    } else {
        crate::solve::wahba::rotation_from_b(rk).ok()?
    };
    let sse = (rr.trace() + kk.trace() - 2.0 * (rotation.transpose() * rk).trace()).max(0.0);
    let sigma2 = (sse / (3.0 * nf - 3.0).max(1.0)).max(floor * floor);
    // Consecutive rate samples are not independent (a scale error repeats
    // in every sample of one turn): count one piece of evidence per turn.
    let eff = (segments.max(1) as f64 / nf).min(1.0);
    let w = eff / sigma2;
    let info_unit = Matrix3::identity() * rr.trace() - rr;
    let sums = WahbaSums { b: rk * w, norms: (rr.trace() + kk.trace()) * w, information: info_unit * w, n: n as usize };
    let ex = {
        crate::solve::desc3((rr / rr.trace().max(1e-300)).symmetric_eigenvalues())
    };
    Some(QRot {
        q: Quantity::Gyroscope,
        sums,
        rotation,
        residual_rms: (sse / (3.0 * nf)).sqrt(),
        pairs: n,
        vectors: "bias_removed",
        excitation: ex,
        info: info_unit * w,
    })
}

/// Runs the whole analysis against `reference`.
pub fn analyse(inp: &Inputs, reference: usize, cfg: &SolveConfig) -> Result<Report> {
    let present: Vec<usize> = (0..MAX_SENSORS)
        .filter(|&s| inp.poses.iter().any(|p| p.sensor(s).is_some()) || inp.mag_thin.get(s).is_some_and(|t| !t.is_empty()))
        .collect();
    if present.is_empty() {
        return Err(Error::new(ErrorKind::NoPoses, "no poses and no usable samples"));
    }
    if !present.contains(&reference) {
        return Err(Error::new(
            ErrorKind::NoSuchSensor,
            format!("reference sensor {reference} has no data; sensors with data: {}", fmt_list(&present)),
        ));
    }
    let mut warnings = Vec::new();
    let n_poses = inp.poses.len();
    if n_poses < cfg.min_poses {
        warnings.push(warn(
            "too_few_poses",
            None,
            None,
            format!(
                "Only {n_poses} static pose{} so far; collect at least {} (as the paper did), in as many different directions as you can.",
                if n_poses == 1 { "" } else { "s" },
                cfg.min_poses
            ),
        ));
    }

    // Sensors that sent nothing between others that did (a rod's sensors
    // are numbered from 0), and sensors missing from some poses.
    if let Some(&top) = present.last() {
        for s in (0..top).filter(|s| !present.contains(s)) {
            warnings.push(warn(
                "sensor_missing",
                Some(s),
                None,
                format!("Sensor {s} sent nothing while sensors {} did: check its wiring, or the firmware's sensor numbering.", fmt_list(&present)),
            ));
        }
    }
    for &s in &present {
        let n = inp.poses.iter().filter(|p| p.sensor(s).is_some()).count();
        if n > 0 && n < n_poses {
            warnings.push(warn(
                "sensor_missing",
                Some(s),
                None,
                format!("Sensor {s} is missing from {} of the {n_poses} poses; those poses are left out for it.", n_poses - n),
            ));
        }
    }

    // Health: quantities of a dead or saturated sensor are left out.
    let mut usable = [[true; 3]; MAX_SENSORS];
    for &s in &present {
        for (qi, q) in [Quantity::Magnetometer, Quantity::Accelerometer, Quantity::Gyroscope].into_iter().enumerate() {
            let Some(h) = inp.health.get(s).map(|h| h[qi]) else { continue };
            // MotionCal sketches print zeros where a board has no gyroscope:
            // that is no gyroscope, not a dead one.
            if q == Quantity::Gyroscope && h.n > 0 && h.zero == h.n && inp.input.format == Some(crate::protocol::Format::MotionCal) {
                usable[s][qi] = false;
                continue;
            }
            match h.status(LIMITS[qi]) {
                Status::Dead => {
                    usable[s][qi] = false;
                    warnings.push(warn(
                        "sensor_dead",
                        Some(s),
                        Some(q),
                        format!(
                            "Sensor {s}'s {} sends only zeros or one constant value: it is dead or not read. It is left out; check its wiring and power.",
                            q.name()
                        ),
                    ));
                }
                Status::Saturated => {
                    usable[s][qi] = false;
                    warnings.push(warn(
                        "sensor_saturated",
                        Some(s),
                        Some(q),
                        format!(
                            "Sensor {s}'s {} sits at its full-scale value ({:.0}): it is saturated (a magnet or motor nearby, or a wrong range setting). It is left out.",
                            q.name(),
                            h.max_len
                        ),
                    ));
                }
                _ => {}
            }
        }
    }

    // Intrinsic calibrations.
    let mut mag_fit: Vec<Option<Fitted>> = (0..MAX_SENSORS).map(|_| None).collect();
    let mut acc_fit: Vec<Option<Fitted>> = (0..MAX_SENSORS).map(|_| None).collect();
    let mut gyro_bias: Vec<Option<(Vector3<f64>, usize)>> = vec![None; MAX_SENSORS];
    let mut intrinsic = Vec::new();
    for &s in &present {
        let pose_mag: Vec<Vector3<f64>> = inp.poses.iter().filter_map(|p| p.sensor(s)?.mag.map(v3)).collect();
        let pose_acc: Vec<Vector3<f64>> = inp.poses.iter().filter_map(|p| p.sensor(s)?.acc.map(v3)).collect();
        let pose_gyr: Vec<Vector3<f64>> = inp.poses.iter().filter_map(|p| p.sensor(s)?.gyro.map(v3)).collect();

        let mag = if usable[s][0] {
            let fitted = match inp.mag_fits.get(s).and_then(|f| f.as_ref()) {
                Some(cached) => cached.clone(),
                None => match inp.mag_thin.get(s).filter(|t| t.len() >= MIN_MOTION_POINTS) {
                    Some(t) => {
                        let (pts, counts) = t.points_with_counts();
                        fit_magnetometer(&pts, Some(&counts), "motion", cfg)
                    }
                    None => fit_magnetometer(&pose_mag, None, "poses", cfg),
                },
            };
            match fitted {
                Ok(MagFit { fit, quality: q, outliers, points, source }) => {
                    let m = fit.unit_det_matrix();
                    let rep = MagIntrinsic {
                        offset: arr(&fit.offset),
                        soft_iron: to_rows(&m),
                        field_ut: fit.radius,
                        model: model_name(fit.model).into(),
                        field_spread_pct: q.spread_pct,
                        raw_field_spread_pct: q.raw_spread_pct,
                        gaps: q.gaps,
                        wobble_pct: q.wobble_pct,
                        fit_error_pct: q.fit_error_pct,
                        outliers,
                        points,
                        source: source.into(),
                        pass: QualityPass {
                            gaps: q.gaps < 15,
                            field_spread: q.spread_pct < 4.5,
                            wobble: q.wobble_pct < 4.0,
                            fit_error: q.fit_error_pct < 5.0,
                        },
                    };
                    // A few points beyond 5 sigma are noise (a voxel of one
                    // sample); a magnet waved past leaves a cluster.
                    if outliers >= 10.max(points / 200) {
                        warnings.push(warn(
                            "outliers",
                            Some(s),
                            Some(Quantity::Magnetometer),
                            format!(
                                "{outliers} of {points} magnetometer points of sensor {s} were far off the fitted ellipsoid (a magnet or tool passing by?) and were left out."
                            ),
                        ));
                    }
                    if fit.model != Model::Ellipsoid {
                        warnings.push(warn(
                            "intrinsic_partial",
                            Some(s),
                            Some(Quantity::Magnetometer),
                            format!(
                                "The data fix only a {} model of sensor {s}'s magnetometer (offsets{}); turn the rod through more directions for the full soft-iron matrix.",
                                model_name(fit.model),
                                if fit.model == Model::Diagonal { " and per-axis gains" } else { " and one gain" }
                            ),
                        ));
                    }
                    mag_fit[s] = Some(Fitted { fit, m });
                    Some(rep)
                }
                Err(e) => {
                    warnings.push(warn(
                        "intrinsic_unidentified",
                        Some(s),
                        Some(Quantity::Magnetometer),
                        format!(
                            "Sensor {s}'s magnetometer offsets and gains are not determined by these poses ({}). Turn the rod through more directions (tilt it, lay it down, turn it upside down), not only about one axis.",
                            e.context
                        ),
                    ));
                    None
                }
            }
        } else {
            None
        };

        let acc = if usable[s][1] {
            let thin = inp.acc_thin.get(s).filter(|t| t.len() >= 30);
            let pts = if pose_acc.len() >= 6 || thin.is_none() {
                pose_acc.clone()
            } else {
                thin.map(|t| t.points()).unwrap_or_default()
            };
            match ellipsoid::fit(&pts, None, Model::Ellipsoid, &cfg.ellipsoid) {
                Ok(fit) => {
                    let q = ellipsoid::quality(&fit, &pts);
                    let m = fit.w * cfg.gravity;
                    let rep = AccIntrinsic {
                        bias: arr(&fit.offset),
                        scale: to_rows(&m),
                        model: model_name(fit.model).into(),
                        magnitude_spread_pct: q.spread_pct,
                        raw_magnitude_spread_pct: q.raw_spread_pct,
                        points: pts.len(),
                        outliers: fit.outliers(),
                    };
                    acc_fit[s] = Some(Fitted { fit, m });
                    Some(rep)
                }
                Err(e) => {
                    warnings.push(warn(
                        "intrinsic_unidentified",
                        Some(s),
                        Some(Quantity::Accelerometer),
                        format!(
                            "Sensor {s}'s accelerometer bias and scale are not determined by these poses ({}). Hold the rod in more orientations (upright, upside down, on each side).",
                            e.context
                        ),
                    ));
                    None
                }
            }
        } else {
            None
        };

        let gyro_alive = inp.health.get(s).is_some_and(|h| h[2].n > h[2].zero);
        let gyro = if usable[s][2] && gyro_alive && !pose_gyr.is_empty() {
            let b = pose_gyr.iter().fold(Vector3::zeros(), |a, g| a + g) / pose_gyr.len() as f64;
            gyro_bias[s] = Some((b, pose_gyr.len()));
            Some(GyroIntrinsic { bias: arr(&b), poses: pose_gyr.len() })
        } else {
            None
        };
        intrinsic.push(Intrinsic { sensor: s, magnetometer: mag, accelerometer: acc, gyroscope: gyro });
    }

    // One field, one magnitude: scale every magnetometer to the common
    // (geometric-mean) field so calibrated vectors of different sensors
    // compare (a magnetometer's absolute gain is not observable).
    let radii: Vec<f64> = mag_fit.iter().flatten().map(|f| f.fit.radius).collect();
    if !radii.is_empty() {
        let common = (radii.iter().map(|r| r.ln()).sum::<f64>() / radii.len() as f64).exp();
        for f in mag_fit.iter_mut().flatten() {
            f.m = f.fit.w * common;
        }
        for i in intrinsic.iter_mut() {
            if let (Some(m), Some(f)) = (i.magnetometer.as_mut(), mag_fit[i.sensor].as_ref()) {
                m.soft_iron = to_rows(&f.m);
                m.field_ut = common;
            }
        }
    }

    // Homogeneity, per sensor, on the calibrated pose vectors.
    let mut homog = Vec::new();
    for &s in &present {
        let (Some(mf), Some(af)) = (&mag_fit[s], &acc_fit[s]) else { continue };
        let mut mags = Vec::new();
        let mut accs = Vec::new();
        let mut var_f = Vec::new();
        let mut var_a = Vec::new();
        for p in inp.poses {
            let Some(sp) = p.sensor(s) else { continue };
            let (Some(m), Some(a)) = (sp.mag, sp.acc) else { continue };
            mags.push(mf.apply(&v3(m)));
            accs.push(af.apply(&v3(a)));
            let n = sp.n.max(1) as f64;
            if let Some(sd) = sp.mag_std {
                var_f.push(v3(sd).norm_squared() / 3.0 / n);
            }
            if let Some(sd) = sp.acc_std {
                var_a.push(v3(sd).norm_squared() / 3.0 / n);
            }
        }
        if mags.len() < 4 {
            continue;
        }
        let lens: Vec<f64> = mags.iter().map(|m| m.norm()).collect();
        let mean = lens.iter().sum::<f64>() / lens.len() as f64;
        let sd = (lens.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / (lens.len() - 1) as f64).sqrt();
        let spread_pct = sd / mean * 100.0;
        let mean_var = |v: &[f64]| if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 };
        let exp_f = mean_var(&var_f).sqrt() / mf.fit.radius.max(1e-300);
        let exp_a = mean_var(&var_a).sqrt() / cfg.gravity;
        let exp_spread_pct = exp_f * 100.0;
        let exp_dip_deg = (exp_f * exp_f + exp_a * exp_a).sqrt().to_degrees();
        // The accelerometer points up at rest: inclination = angle(B, up) − 90°.
        let Some((dip, dip_sd)) = dip_spread(&mags, &accs).map(|(a, sd)| (a - 90.0, sd)) else { continue };
        let ok = spread_pct <= (cfg.homogeneity_sigma * exp_spread_pct).max(cfg.homogeneity_field_floor_pct)
            && dip_sd <= (cfg.homogeneity_sigma * exp_dip_deg).max(cfg.homogeneity_dip_floor_deg);
        homog.push(HomogeneitySensor {
            sensor: s,
            field_ut: mean,
            field_spread_pct: spread_pct,
            expected_field_spread_pct: exp_spread_pct,
            dip_deg: dip,
            dip_spread_deg: dip_sd,
            expected_dip_spread_deg: exp_dip_deg,
            homogeneous: ok,
        });
    }
    let inhomogeneous: Vec<usize> = homog.iter().filter(|h| !h.homogeneous).map(|h| h.sensor).collect();
    for h in homog.iter().filter(|h| !h.homogeneous) {
        warnings.push(warn(
            "field_inhomogeneous",
            Some(h.sensor),
            Some(Quantity::Magnetometer),
            format!(
                "The field is not homogeneous at sensor {}: after its own calibration its field magnitude still varies by {:.2} % between poses and its field-to-gravity angle by {:.2}° (noise alone: {:.2} %, {:.2}°). Iron is near the rod (radiator, reinforced concrete, a door frame, tools): move the rod away from it and repeat. Its magnetometer is left out of the rotations.",
                h.sensor, h.field_spread_pct, h.dip_spread_deg, h.expected_field_spread_pct, h.expected_dip_spread_deg
            ),
        ));
    }

    // Per sensor against the reference.
    let tol = cfg.tolerance;
    let passes = |det: f64, orth: f64| (det - 1.0).abs() <= tol && orth <= tol;
    let mut sensors = Vec::new();
    let mut raw_fail_explained_by_sensor = false;
    for &k in present.iter().filter(|&&k| k != reference) {
        let paired = |get: &dyn Fn(&crate::pose::SensorPose) -> Option<[f64; 3]>, qi: usize| -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
            let mut r = Vec::new();
            let mut kk = Vec::new();
            if !(usable[reference][qi] && usable[k][qi]) {
                return (r, kk);
            }
            for p in inp.poses {
                if let (Some(a), Some(b)) = (p.sensor(reference).and_then(get), p.sensor(k).and_then(get)) {
                    r.push(v3(a));
                    kk.push(v3(b));
                }
            }
            (r, kk)
        };
        let (mr, mk) = paired(&|s| s.mag, 0);
        let (ar, ak) = paired(&|s| s.acc, 1);
        let poses_used = mr.len().max(ar.len());

        let eq7_check = |xr: &[Vector3<f64>], xk: &[Vector3<f64>], fr: &Option<Fitted>, fk: &Option<Fitted>| -> Option<Eq7Check> {
            if xr.is_empty() {
                return None;
            }
            let calibrated = match (fr, fk) {
                (Some(fr), Some(fk)) => {
                    let cr: Vec<_> = xr.iter().map(|x| fr.apply(x)).collect();
                    let ck: Vec<_> = xk.iter().map(|x| fk.apply(x)).collect();
                    eq7::eq7(&cr, &ck).ok().map(|ls| Eq7Calibrated {
                        matrix: to_rows(&ls.matrix),
                        det: ls.det,
                        orthogonality_error: ls.orthogonality_error,
                        pass: passes(ls.det, ls.orthogonality_error),
                        det_pass: (ls.det - 1.0).abs() <= tol,
                        orthogonality_pass: ls.orthogonality_error <= tol,
                    })
                }
                _ => None,
            };
            Some(match eq7::eq7(xr, xk) {
                Ok(ls) => {
                    let pol = polar::polar(&ls.matrix).ok().map(|p| PolarReport {
                        rotation: to_rows(&p.rotation),
                        stretch: to_rows(&p.stretch),
                        angle_deg: rotation_angle_deg(&p.rotation),
                        proper: p.proper,
                    });
                    Eq7Check {
                        matrix: Some(to_rows(&ls.matrix)),
                        det: Some(ls.det),
                        orthogonality_error: Some(ls.orthogonality_error),
                        pass: passes(ls.det, ls.orthogonality_error),
                        det_pass: (ls.det - 1.0).abs() <= tol,
                        orthogonality_pass: ls.orthogonality_error <= tol,
                        singular: false,
                        message: None,
                        polar: pol,
                        calibrated,
                    }
                }
                Err(e) => Eq7Check {
                    matrix: None,
                    det: None,
                    orthogonality_error: None,
                    pass: false,
                    det_pass: false,
                    orthogonality_pass: false,
                    singular: e.kind == ErrorKind::Singular,
                    message: Some(e.to_string()),
                    polar: None,
                    calibrated,
                },
            })
        };
        let ls_mag = eq7_check(&mr, &mk, &mag_fit[reference], &mag_fit[k]);
        let ls_acc = eq7_check(&ar, &ak, &acc_fit[reference], &acc_fit[k]);

        // Per-quantity rotations.
        let prep = |xr: &[Vector3<f64>], xk: &[Vector3<f64>], fr: &Option<Fitted>, fk: &Option<Fitted>| -> Option<(Vec<Vector3<f64>>, Vec<Vector3<f64>>, &'static str)> {
            if xr.len() < 2 {
                return None;
            }
            match (fr, fk) {
                (Some(fr), Some(fk)) => Some((
                    xr.iter().map(|x| fr.apply(x)).collect(),
                    xk.iter().map(|x| fk.apply(x)).collect(),
                    "calibrated",
                )),
                _ if xr.len() >= 3 => {
                    let n = xr.len() as f64;
                    let cr = xr.iter().fold(Vector3::zeros(), |a, x| a + x) / n;
                    let ck = xk.iter().fold(Vector3::zeros(), |a, x| a + x) / n;
                    Some((xr.iter().map(|x| x - cr).collect(), xk.iter().map(|x| x - ck).collect(), "centred"))
                }
                _ => None,
            }
        };
        let mut qrots: Vec<QRot> = Vec::new();
        if let Some((r, kk, how)) = prep(&mr, &mk, &mag_fit[reference], &mag_fit[k]) {
            let dirs = if how == "calibrated" { &r } else { &mr };
            qrots.extend(vector_rotation(Quantity::Magnetometer, &r, &kk, dirs, how, cfg.mag_floor_ut));
        }
        if let Some((r, kk, how)) = prep(&ar, &ak, &acc_fit[reference], &acc_fit[k]) {
            let dirs = if how == "calibrated" { &r } else { &ar };
            qrots.extend(vector_rotation(Quantity::Accelerometer, &r, &kk, dirs, how, cfg.acc_floor));
        }
        if usable[reference][2] && usable[k][2] {
            if let (Some((br, _)), Some((bk, _))) = (gyro_bias[reference], gyro_bias[k]) {
                if let Some((rr, rk, kk, n)) = inp.gyro.for_pair(reference, k, &br, &bk) {
                    qrots.extend(gyro_rotation(&rr, &rk, &kk, n, inp.gyro_segments, cfg.gyro_floor_dps));
                }
            }
        }

        // Which go into the recommended rotation.
        let mut dropped: SortedMap<&'static str, String> = SortedMap::new();
        for qr in &qrots {
            if qr.excitation[1] < cfg.min_excitation {
                warnings.push(warn(
                    "poor_excitation",
                    Some(k),
                    Some(qr.q),
                    format!(
                        "The {} directions of sensor {k} are nearly all the same in these poses, so they cannot fix its rotation. Turn the rod through more directions (tilt it, lay it on its side), not only about the vertical.",
                        qr.q.name()
                    ),
                ));
            }
        }
        let good_exc = |q: &QRot| q.excitation[1] >= cfg.min_excitation;
        let any_good_other = |q: Quantity| qrots.iter().any(|o| o.q != q && good_exc(o));
        for qr in &qrots {
            if qr.q == Quantity::Magnetometer && (inhomogeneous.contains(&reference) || inhomogeneous.contains(&k)) {
                let at: Vec<usize> = [reference, k].into_iter().filter(|s| inhomogeneous.contains(s)).collect();
                dropped.insert(qr.q.name(), format!("the field is not homogeneous at sensor {}", fmt_list(&at)));
            } else if !good_exc(qr) && any_good_other(qr.q) {
                dropped.insert(qr.q.name(), "its directions barely vary in these poses".into());
            }
        }
        // A quantity far off the others beyond its uncertainty is dropped too
        // (the better-fitting sets decide).
        let used: Vec<&QRot> = qrots.iter().filter(|q| !dropped.contains_key(q.q.name())).collect();
        let mut combined = WahbaSums::default();
        let mut info = Matrix3::zeros();
        for q in &used {
            combined.merge(&q.sums);
            info += q.info;
        }
        let rotation = if used.is_empty() {
            None
        } else {
            combined.solve().ok().map(|fit| Rotation {
                matrix: to_rows(&fit.rotation),
                det: fit.rotation.determinant(),
                angle_deg: rotation_angle_deg(&fit.rotation),
                axis: arr(&rotation_axis(&fit.rotation)),
                uncertainty_deg: uncertainty_deg(&info),
                quantities: used.iter().map(|q| q.q.name().to_string()).collect(),
            })
        };
        if let Some(rot) = rotation.as_ref().filter(|r| r.uncertainty_deg > 5.0) {
            warnings.push(warn(
                "uncertain_rotation",
                Some(k),
                None,
                format!(
                    "Sensor {k}'s rotation is poorly determined (±{:.1}°): do not use it yet; collect more poses in different directions.",
                    rot.uncertainty_deg
                ),
            ));
        }
        if let Some(rot) = &rotation {
            let centred: Vec<&str> = used.iter().filter(|q| q.vectors == "centred").map(|q| q.q.name()).collect();
            if !centred.is_empty() && !used.iter().any(|q| q.vectors == "calibrated") {
                warnings.push(warn(
                    "uncalibrated_rotation",
                    Some(k),
                    None,
                    format!(
                        "Sensor {k}'s rotation rests on {} vectors whose gains could not be calibrated from these poses (offsets are removed). Gain errors of a few % can turn it by up to a degree or two; its ±{:.2}° includes what the residuals show. Add poses in other directions to calibrate the gains.",
                        centred.join(" and "),
                        rot.uncertainty_deg
                    ),
                ));
            }
        }
        if rotation.is_none() {
            warnings.push(warn(
                "no_rotation",
                Some(k),
                None,
                format!("No quantity determines sensor {k}'s rotation yet: collect more poses in different directions."),
            ));
        }

        // Disagreement between the per-quantity rotations.
        let mut disagreement = SortedMap::new();
        for i in 0..qrots.len() {
            for j in i + 1..qrots.len() {
                let (a, b) = (&qrots[i], &qrots[j]);
                let ang = angle_between_deg(&a.rotation, &b.rotation);
                disagreement.insert(format!("{}_{}", a.q.name(), b.q.name()), ang);
                let allowed = cfg.disagreement_deg.max(3.0 * (a.uncertainty_deg().powi(2) + b.uncertainty_deg().powi(2)).sqrt());
                if ang > allowed && good_exc(a) && good_exc(b) {
                    let why = [a, b]
                        .iter()
                        .filter_map(|q| dropped.get(q.q.name()).map(|d| format!("the {} was left out: {d}", q.q.name())))
                        .collect::<Vec<_>>();
                    warnings.push(warn(
                        "sensor_disagreement",
                        Some(k),
                        None,
                        format!(
                            "Sensor {k}'s {} and {} give rotations {:.2}° apart, more than their uncertainties allow (±{:.2}°, ±{:.2}°){}.",
                            a.q.name(),
                            b.q.name(),
                            ang,
                            a.uncertainty_deg(),
                            b.uncertainty_deg(),
                            if why.is_empty() {
                                "; one of them is disturbed (iron near the rod, or a sensor fault)".to_string()
                            } else {
                                format!("; {}", why.join("; "))
                            }
                        ),
                    ));
                }
            }
        }

        // The paper's checks, explained.
        for (q, check, fr) in [(Quantity::Magnetometer, &ls_mag, &mag_fit), (Quantity::Accelerometer, &ls_acc, &acc_fit)] {
            let Some(c) = check else { continue };
            let (Some(det), Some(orth)) = (c.det, c.orthogonality_error) else {
                warnings.push(warn(
                    "eq7_singular",
                    Some(k),
                    Some(q),
                    format!(
                        "The paper's eq. 7 cannot be solved for sensor {k}'s {}: {}. Turn the rod through more directions.",
                        q.name(),
                        c.message.clone().unwrap_or_default()
                    ),
                ));
                continue;
            };
            if c.pass {
                continue;
            }
            let mut msg = format!(
                "The paper's eq. 7 matrix of sensor {k}'s {} is not a rotation: det {det:.3}, ‖R'R − I‖ {orth:.3} (tolerance {tol}).",
                q.name()
            );
            let cal_pass = c.calibrated.as_ref().is_some_and(|c| c.pass);
            let inh: Vec<usize> = [reference, k].into_iter().filter(|s| inhomogeneous.contains(s)).collect();
            if q == Quantity::Magnetometer && !inh.is_empty() {
                msg += &format!(
                    " The field is not homogeneous at sensor {}: move the rod away from iron (radiators, reinforcement, door frames) and repeat.",
                    fmt_list(&inh)
                );
            } else if cal_pass {
                raw_fail_explained_by_sensor |= q == Quantity::Magnetometer;
                let cause = |s: usize| -> Option<String> {
                    let f = fr[s].as_ref()?;
                    let off = f.fit.offset.norm();
                    if q == Quantity::Magnetometer {
                        Some(format!(
                            "sensor {s}'s magnetometer carries a {off:.1} µT hard-iron offset and gains off by up to {:.1} %",
                            gain_error_pct(&f.m)
                        ))
                    } else {
                        // m = W g = A⁻¹ for raw = A f + b: the same form as the magnetometer's.
                        Some(format!(
                            "sensor {s}'s accelerometer carries a {off:.2} m/s² bias and scale errors up to {:.1} %",
                            gain_error_pct(&f.m)
                        ))
                    }
                };
                let causes: Vec<String> = [k, reference].into_iter().filter_map(cause).collect();
                let cdet = c.calibrated.as_ref().map(|c| c.det).unwrap_or(f64::NAN);
                msg += &format!(
                    " This is sensor error, not the building: {}, which is why its eq. 7 det is {det:.2}. After the intrinsic calibration eq. 7 gives det {cdet:.3}; the recommended rotation uses the calibrated vectors.",
                    causes.join(" and ")
                );
            } else if c.calibrated.is_none() {
                msg += " The poses do not determine the sensors' own offsets and gains, so the cause cannot be told apart: turn the rod through more directions.";
            } else {
                msg += " It stays off even after the intrinsic calibration: check this sensor and its mounting.";
            }
            warnings.push(warn("not_orthogonal", Some(k), Some(q), msg));
        }

        let mut by = ByQuantity::default();
        for qr in &qrots {
            let rep = QuantityRotation {
                matrix: to_rows(&qr.rotation),
                angle_deg: rotation_angle_deg(&qr.rotation),
                uncertainty_deg: qr.uncertainty_deg(),
                residual_rms: qr.residual_rms,
                pairs: qr.pairs,
                vectors: qr.vectors.into(),
                used: !dropped.contains_key(qr.q.name()),
                dropped_because: dropped.get(qr.q.name()).cloned(),
            };
            match qr.q {
                Quantity::Magnetometer => by.magnetometer = Some(rep),
                Quantity::Accelerometer => by.accelerometer = Some(rep),
                Quantity::Gyroscope => by.gyroscope = Some(rep),
            }
        }
        sensors.push(SensorReport {
            sensor: k,
            poses_used,
            least_squares: LeastSquaresPair { magnetometer: ls_mag, accelerometer: ls_acc },
            rotation,
            by_quantity: by,
            disagreement_deg: disagreement,
        });
    }

    let homogeneity = if !inhomogeneous.is_empty() {
        Homogeneity {
            verdict: "field_inhomogeneous".into(),
            message: format!(
                "The field is not homogeneous at sensor{} {}: iron near the rod, not the sensors, bends it there. Those magnetometers were left out of the rotations.",
                if inhomogeneous.len() > 1 { "s" } else { "" },
                fmt_list(&inhomogeneous)
            ),
            sensors: homog,
        }
    } else if homog.is_empty() {
        Homogeneity {
            verdict: "undetermined".into(),
            message: "The poses do not determine the sensors' own calibrations, so the homogeneity of the field cannot be tested yet.".into(),
            sensors: homog,
        }
    } else if raw_fail_explained_by_sensor {
        Homogeneity {
            verdict: "sensor_error".into(),
            message: "The field is homogeneous; the deformed eq. 7 magnetometer matrices come from the sensors' own offsets and gains, which the intrinsic calibration removes.".into(),
            sensors: homog,
        }
    } else {
        Homogeneity {
            verdict: "homogeneous".into(),
            message: "The field is homogeneous at every sensor tested, within the noise.".into(),
            sensors: homog,
        }
    };

    Ok(Report {
        schema: SCHEMA.into(),
        generator: format!("rodcal {}", crate::VERSION),
        reference,
        poses: n_poses,
        input: inp.input.clone(),
        tolerance: Tolerance { det: tol, orthogonality: tol },
        sensors,
        intrinsic,
        homogeneity,
        warnings,
    })
}

/// The checks of eq. 8 and 9 on a pair of published eq. 7 matrices (the
/// paper's eq. 10), with their polar decompositions and the angle between
/// the two rotations: magnetometer and accelerometer sit in one package, so
/// their rotations should agree.
pub fn check_pair(mag: &Matrix3<f64>, acc: &Matrix3<f64>, sensor: usize, cfg: &SolveConfig) -> (Eq7Check, Eq7Check, Option<f64>, Vec<Warning>) {
    let tol = cfg.tolerance;
    let one = |m: &Matrix3<f64>| {
        let det = m.determinant();
        let orth = orthogonality_error(m);
        let p = polar::polar(m).ok();
        Eq7Check {
            matrix: Some(to_rows(m)),
            det: Some(det),
            orthogonality_error: Some(orth),
            pass: (det - 1.0).abs() <= tol && orth <= tol,
            det_pass: (det - 1.0).abs() <= tol,
            orthogonality_pass: orth <= tol,
            singular: false,
            message: None,
            polar: p.map(|p| PolarReport {
                rotation: to_rows(&p.rotation),
                stretch: to_rows(&p.stretch),
                angle_deg: rotation_angle_deg(&p.rotation),
                proper: p.proper,
            }),
            calibrated: None,
        }
    };
    let (cm, ca) = (one(mag), one(acc));
    let mut w = Vec::new();
    for (q, c) in [(Quantity::Magnetometer, &cm), (Quantity::Accelerometer, &ca)] {
        if !c.pass {
            w.push(warn(
                "not_orthogonal",
                Some(sensor),
                Some(q),
                format!(
                    "The {} matrix is not a rotation: det {:.3}, ‖R'R − I‖ {:.3} (tolerance {tol}).",
                    q.name(),
                    c.det.unwrap_or(f64::NAN),
                    c.orthogonality_error.unwrap_or(f64::NAN)
                ),
            ));
        }
    }
    let between = match (&cm.polar, &ca.polar) {
        (Some(a), Some(b)) if a.proper && b.proper => {
            Some(angle_between_deg(&crate::solve::from_rows(&a.rotation), &crate::solve::from_rows(&b.rotation)))
        }
        _ => None,
    };
    if let (Some(ang), Some(a), Some(b)) = (between, &cm.polar, &ca.polar) {
        if ang > cfg.disagreement_deg {
            w.push(warn(
                "sensor_disagreement",
                Some(sensor),
                None,
                format!(
                    "The rotation parts of the two matrices turn by {:.1}° (magnetometer) and {:.1}° (accelerometer) and are {ang:.1}° apart: they cannot both be right for two sensors in one package. The magnetometer matrix absorbs offsets, gains or a disturbed field; calibrate the magnetometers' own offsets and gains first.",
                    a.angle_deg, b.angle_deg
                ),
            ));
        }
    }
    (cm, ca, between, w)
}

/// The paper's published eq. 10 matrices (magnetometer, accelerometer).
pub fn paper_matrices() -> (Matrix3<f64>, Matrix3<f64>) {
    (
        Matrix3::new(0.6896, 0.274, 0.56, -0.126, 0.781, -0.453, -0.192, 0.195, 1.114),
        Matrix3::new(0.992, 0.161, 0.03, -0.144, 0.98, -0.011, 0.003, -0.009, 1.042),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_matrices() {
        let (m, a) = paper_matrices();
        let (cm, ca, between, w) = check_pair(&m, &a, 1, &SolveConfig::default());
        assert!((cm.det.expect("det") - 0.793).abs() < 0.0005, "{:?}", cm.det);
        assert!((ca.det.expect("det") - 1.037).abs() < 0.0005, "{:?}", ca.det);
        let pm = cm.polar.expect("polar");
        let pa = ca.polar.expect("polar");
        assert!((pm.angle_deg - 31.8).abs() < 0.05, "{}", pm.angle_deg);
        assert!((pa.angle_deg - 8.8).abs() < 0.05, "{}", pa.angle_deg);
        assert!(!cm.pass && !ca.pass);
        assert!(between.expect("angle") > 20.0);
        assert!(w.iter().any(|w| w.code == "sensor_disagreement"));
        assert_eq!(w.iter().filter(|w| w.code == "not_orthogonal").count(), 2);
    }
}

/// The paper's eq. 10 checked, for the page's "Paper example" and `rodcal paper`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PaperExample {
    pub source: String,
    pub magnetometer: Eq7Check,
    pub accelerometer: Eq7Check,
    /// Angle between the two polar rotations, degrees.
    pub angle_between_deg: Option<f64>,
    /// The dets the paper prints (eq. 11), for comparison.
    pub paper_det: [f64; 2],
    pub warnings: Vec<Warning>,
}

pub fn paper_example(cfg: &SolveConfig) -> PaperExample {
    let (m, a) = paper_matrices();
    let (cm, ca, between, warnings) = check_pair(&m, &a, 1, cfg);
    PaperExample {
        source: "Eq. 10 of the rod paper: R_mag and R_acc from 13 poses by eq. 7".into(),
        magnetometer: cm,
        accelerometer: ca,
        angle_between_deg: between,
        paper_det: [0.794, 1.03],
        warnings,
    }
}

//! Stage 2: each sensor's own calibration. The magnetometer's ellipsoid
//! (hard and soft iron) on the voxel-thinned motion samples or the pose
//! means, the accelerometer's bias and scale on the still poses, the
//! gyroscope's bias at rest; then every magnetometer scaled to one common
//! field magnitude (a magnetometer's absolute gain is not observable).

use nalgebra::{Matrix3, Vector3};

use crate::error::Result;
use crate::report::{AccIntrinsic, GyroIntrinsic, Intrinsic, MagIntrinsic, QualityPass, Warning, WarningCode};
use crate::solve::ellipsoid::{self, EllipsoidFit, Model};
use crate::solve::{arr, to_rows, v3};
use crate::MAX_SENSORS;

use super::health::SensorHealth;
use super::{warn, Inputs, Quantity, SolveConfig};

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

/// Most points an ellipsoid is fitted on; more only cost time (the
/// magnetometer's voxel-thinned motion points are subsampled evenly).
const MAX_FIT_POINTS: usize = 600;

/// Voxel-thinned still accelerometer points needed before they replace
/// fewer than six pose means.
const MIN_ACC_POINTS: usize = 30;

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

/// An intrinsic calibration in use: `calibrated = m · (raw − offset)`.
#[derive(Debug, Clone)]
pub(crate) struct Fitted {
    pub fit: EllipsoidFit,
    pub m: Matrix3<f64>,
}

impl Fitted {
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.m * (x - self.fit.offset)
    }
}

/// Every sensor's intrinsic calibration, and the magnetometer alignment the
/// alignment stage adds.
#[derive(Debug, Clone)]
pub(crate) struct Intrinsics {
    pub mag: Vec<Option<Fitted>>,
    pub acc: Vec<Option<Fitted>>,
    /// Mean gyroscope rate at rest and the poses it comes from.
    pub gyro_bias: Vec<Option<(Vector3<f64>, usize)>>,
    /// `A` with `x_acc = A x_mag` as applied (identity until estimated).
    pub align: Vec<Matrix3<f64>>,
    /// The alignment estimates (also those too uncertain to apply).
    pub align_fit: Vec<Option<super::alignment::AlignmentFit>>,
    pub reports: Vec<Intrinsic>,
}

impl Intrinsics {
    /// Variance of the alignment of sensor `s`'s field vectors, rad²: the
    /// applied alignment's RMS angle error squared, or, when none was
    /// applied (not estimated, or too uncertain), `unknown_deg` squared: the
    /// turn the magnetometer has inside its IMU, which the identity then
    /// leaves in every field vector.
    pub fn alignment_variance(&self, s: usize, unknown_deg: f64) -> f64 {
        match (self.align.get(s), self.align_fit.get(s).and_then(|f| f.as_ref())) {
            (Some(a), Some(f)) if *a == f.matrix => f.uncertainty_deg.to_radians().powi(2),
            _ => unknown_deg.to_radians().powi(2),
        }
    }

    /// A raw magnetometer vector of sensor `s`, calibrated and in its
    /// accelerometer's frame.
    pub fn mag_in_acc_frame(&self, s: usize, raw: &Vector3<f64>) -> Option<Vector3<f64>> {
        self.mag[s].as_ref().map(|f| self.align[s] * f.apply(raw))
    }

    /// The relative error of sensor `s`'s calibrated field from its fitted
    /// parameters' standard errors, `√((‖σ_o‖/r)² + 2 σ_W²)` (0 without a
    /// calibration).
    pub fn mag_calibration_error(&self, s: usize) -> f64 {
        let Some(f) = self.mag[s].as_ref() else { return 0.0 };
        ((f.fit.offset_sigma.norm() / f.fit.radius.max(1e-300)).powi(2) + 2.0 * f.fit.shape_sigma.powi(2)).sqrt()
    }

    pub fn report_mut(&mut self, s: usize) -> Option<&mut Intrinsic> {
        self.reports.iter_mut().find(|i| i.sensor == s)
    }
}

/// The `outliers` warnings, for the sensors whose field was homogeneous
/// in the poses (at an inhomogeneous one, the field that varies from place
/// to place is what leaves points off the ellipsoid, and its own warning
/// says so).
pub(crate) fn outlier_warnings(intr: &Intrinsics, inhomogeneous: &[usize], cfg: &SolveConfig, warnings: &mut Vec<Warning>) {
    let rule = cfg.outliers;
    for r in &intr.reports {
        let (s, Some(m)) = (r.sensor, &r.magnetometer) else { continue };
        let (outliers, points) = (m.outliers, m.points);
        if inhomogeneous.contains(&s) || outliers < rule.min_count || (outliers as f64) < rule.min_fraction * points as f64 {
            continue;
        }
        warnings.push(warn(
            WarningCode::Outliers,
            Some(s),
            Some(Quantity::Magnetometer),
            format!(
                "{outliers} of {points} magnetometer points of sensor {s}, taken while the rod moved, were far beyond the noise off the fitted ellipsoid: the field there was not the field of the poses (a magnet or tool passing by, or iron close to the rod's path). They were left out of the fit."
            ),
        ));
    }
}

pub(crate) fn model_name(m: Model) -> &'static str {
    match m {
        Model::Ellipsoid => "ellipsoid",
        Model::Diagonal => "diagonal",
        Model::Sphere => "sphere",
    }
}

pub(crate) fn fit_all(inp: &Inputs, health: &SensorHealth, cfg: &SolveConfig, warnings: &mut Vec<Warning>) -> Intrinsics {
    let mut out = Intrinsics {
        mag: (0..MAX_SENSORS).map(|_| None).collect(),
        acc: (0..MAX_SENSORS).map(|_| None).collect(),
        gyro_bias: vec![None; MAX_SENSORS],
        align: vec![Matrix3::identity(); MAX_SENSORS],
        align_fit: vec![None; MAX_SENSORS],
        reports: Vec::new(),
    };
    for &s in &health.present {
        let pose_mag: Vec<Vector3<f64>> = inp.poses.iter().filter_map(|p| p.sensor(s)?.mag.map(v3)).collect();
        let pose_acc = pose_accelerations(inp.poses, s);
        let pose_gyr: Vec<Vector3<f64>> = inp.poses.iter().filter_map(|p| p.sensor(s)?.gyro.map(v3)).collect();
        let usable = health.usable[s];
        let mag = if usable[0] { magnetometer(inp, s, &pose_mag, cfg, warnings, &mut out.mag[s]) } else { None };
        let acc = if usable[1] { accelerometer(inp, s, &pose_acc, cfg, warnings, &mut out.acc[s]) } else { None };
        let gyro_alive = inp.health.get(s).is_some_and(|h| h[2].n > h[2].zero);
        let gyro = if usable[2] && gyro_alive && !pose_gyr.is_empty() {
            let b = pose_gyr.iter().fold(Vector3::zeros(), |a, g| a + g) / pose_gyr.len() as f64;
            out.gyro_bias[s] = Some((b, pose_gyr.len()));
            Some(GyroIntrinsic { bias: arr(&b), poses: pose_gyr.len() })
        } else {
            None
        };
        out.reports.push(Intrinsic { sensor: s, magnetometer: mag, accelerometer: acc, gyroscope: gyro });
    }

    // One field, one magnitude: scale every magnetometer to the common
    // (geometric-mean) field so calibrated vectors of different sensors
    // compare.
    let radii: Vec<f64> = out.mag.iter().flatten().map(|f| f.fit.radius).collect();
    if !radii.is_empty() {
        let common = (radii.iter().map(|r| r.ln()).sum::<f64>() / radii.len() as f64).exp();
        for f in out.mag.iter_mut().flatten() {
            f.m = f.fit.w * common;
        }
        for i in out.reports.iter_mut() {
            if let (Some(m), Some(f)) = (i.magnetometer.as_mut(), out.mag[i.sensor].as_ref()) {
                m.soft_iron = to_rows(&f.m);
                m.field_ut = common;
            }
        }
    }
    out
}

fn magnetometer(
    inp: &Inputs,
    s: usize,
    pose_mag: &[Vector3<f64>],
    cfg: &SolveConfig,
    warnings: &mut Vec<Warning>,
    slot: &mut Option<Fitted>,
) -> Option<MagIntrinsic> {
    let fitted = match inp.mag_fits.get(s).and_then(|f| f.as_ref()) {
        Some(cached) => cached.clone(),
        None => match inp.mag_thin.get(s).filter(|t| t.len() >= MIN_MOTION_POINTS) {
            Some(t) => {
                let (pts, counts) = t.points_with_counts();
                fit_magnetometer(&pts, Some(&counts), "motion", cfg)
            }
            None => fit_magnetometer(pose_mag, None, "poses", cfg),
        },
    };
    // Motion points that fix no model, though the poses do: what the field
    // did while the rod moved (iron close to its path, a magnet carried past)
    // left them off every ellipsoid. The poses' fit calibrates the sensor;
    // the homogeneity test judges the poses, and the motion points are
    // judged against it (those far off it are `outliers`).
    let fitted = match fitted {
        Err(e) => match inp.mag_thin.get(s).filter(|t| t.len() >= MIN_MOTION_POINTS) {
            Some(t) => match fit_magnetometer(pose_mag, None, "poses", cfg) {
                Ok(on_poses) => {
                    let (pts, counts) = t.points_with_counts();
                    let (quality, outliers) = ellipsoid::quality_on(&on_poses.fit, &pts, Some(&counts), &cfg.ellipsoid);
                    Ok(MagFit { quality, outliers, points: pts.len(), ..on_poses })
                }
                Err(_) => Err(e),
            },
            None => Err(e),
        },
        ok => ok,
    };
    let MagFit { fit, quality: q, outliers, points, source } = match fitted {
        Ok(f) => f,
        Err(e) => {
            warnings.push(warn(
                WarningCode::IntrinsicUnidentified,
                Some(s),
                Some(Quantity::Magnetometer),
                format!(
                    "Sensor {s}'s magnetometer offsets and gains are not determined by these poses ({}). Turn the rod through more directions (tilt it, lay it down, turn it upside down), not only about one axis.",
                    e.context
                ),
            ));
            return None;
        }
    };
    let m = fit.unit_det_matrix();
    let pass = cfg.pass;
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
            gaps: q.gaps < pass.gaps,
            field_spread: q.spread_pct < pass.field_spread_pct,
            wobble: q.wobble_pct < pass.wobble_pct,
            fit_error: q.fit_error_pct < pass.fit_error_pct,
        },
        alignment: None,
    };
    if fit.model != Model::Ellipsoid {
        warnings.push(warn(
            WarningCode::IntrinsicPartial,
            Some(s),
            Some(Quantity::Magnetometer),
            format!(
                "The data fix only a {} model of sensor {s}'s magnetometer (offsets{}); turn the rod through more directions for the full soft-iron matrix.",
                model_name(fit.model),
                if fit.model == Model::Diagonal { " and per-axis gains" } else { " and one gain" }
            ),
        ));
    }
    *slot = Some(Fitted { fit, m });
    Some(rep)
}

/// Sensor `s`'s mean accelerometer in every pose that has one, m/s².
pub fn pose_accelerations(poses: &[crate::pose::Pose], s: usize) -> Vec<Vector3<f64>> {
    poses.iter().filter_map(|p| p.sensor(s)?.acc.map(v3)).collect()
}

/// The points an accelerometer's ellipsoid is fitted on: the pose means
/// (`pose_acc`), or its voxel-thinned still samples when there are fewer
/// than six poses and enough of them.
pub fn accelerometer_points(pose_acc: &[Vector3<f64>], thin: Option<&crate::motion::Thinned>) -> Vec<Vector3<f64>> {
    match thin.filter(|t| t.len() >= MIN_ACC_POINTS) {
        Some(t) if pose_acc.len() < 6 => t.points(),
        _ => pose_acc.to_vec(),
    }
}

/// The accelerometer's ellipsoid fit on [`accelerometer_points`] and its
/// quality on them (what the engine caches between reports while the poses
/// and samples stay the same).
pub fn fit_accelerometer(pts: &[Vector3<f64>], cfg: &SolveConfig) -> Result<(EllipsoidFit, ellipsoid::Quality)> {
    let fit = ellipsoid::fit(pts, None, Model::Ellipsoid, &cfg.ellipsoid)?;
    let q = ellipsoid::quality(&fit, pts);
    Ok((fit, q))
}

fn accelerometer(
    inp: &Inputs,
    s: usize,
    pose_acc: &[Vector3<f64>],
    cfg: &SolveConfig,
    warnings: &mut Vec<Warning>,
    slot: &mut Option<Fitted>,
) -> Option<AccIntrinsic> {
    let pts = accelerometer_points(pose_acc, inp.acc_thin.get(s));
    let fitted = match inp.acc_fits.get(s).and_then(|f| f.as_ref()) {
        Some(f) => f.clone(),
        None => fit_accelerometer(&pts, cfg),
    };
    match fitted {
        Ok((fit, q)) => {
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
            *slot = Some(Fitted { fit, m });
            Some(rep)
        }
        Err(e) => {
            warnings.push(warn(
                WarningCode::IntrinsicUnidentified,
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
}

//! The paper's eq. 7 on the raw pose means, its checks (eqs. 8 and 9), the
//! polar decomposition that separates its turn from its stretch, eq. 7 again
//! on the calibrated vectors, and the `not_orthogonal` / `eq7_singular`
//! warnings that say why a matrix is not a rotation.

use nalgebra::Vector3;

use crate::error::ErrorKind;
use crate::report::{Eq7Calibrated, Eq7Check, PolarReport, Warning, WarningCode};
use crate::solve::{eq7, polar, rotation_angle_deg, to_rows};

use super::intrinsic::Intrinsics;
use super::{fmt_list, warn, Quantity, SolveConfig};

/// Eq. 7 on the raw pairs `(xr, xk)`, and on `(cr, ck)`, the same poses'
/// calibrated vectors when both sensors' calibrations are known.
pub(crate) fn eq7_check(xr: &[Vector3<f64>], xk: &[Vector3<f64>], calibrated: Option<(&[Vector3<f64>], &[Vector3<f64>])>, cfg: &SolveConfig) -> Option<Eq7Check> {
    if xr.is_empty() {
        return None;
    }
    let tol = cfg.tolerance;
    let passes = |det: f64, orth: f64| (det - 1.0).abs() <= tol && orth <= tol;
    let calibrated = calibrated.and_then(|(cr, ck)| {
        eq7::eq7(cr, ck).ok().map(|ls| Eq7Calibrated {
            matrix: to_rows(&ls.matrix),
            det: ls.det,
            orthogonality_error: ls.orthogonality_error,
            pass: passes(ls.det, ls.orthogonality_error),
            det_pass: (ls.det - 1.0).abs() <= tol,
            orthogonality_pass: ls.orthogonality_error <= tol,
        })
    });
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
}

/// Largest gain error implied by a det-1 soft-iron matrix `S` (`G ∝ S⁻¹`), %.
fn gain_error_pct(s: &nalgebra::Matrix3<f64>) -> f64 {
    let e = s.symmetric_eigenvalues();
    e.iter().map(|l| (1.0 / l - 1.0).abs()).fold(0.0, f64::max) * 100.0
}

/// The warnings of a sensor's two eq. 7 checks, with their cause. Returns
/// whether a failed magnetometer matrix was explained by the sensors' own
/// errors (the homogeneity verdict `sensor_error`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn explain(
    k: usize,
    reference: usize,
    ls_mag: &Option<Eq7Check>,
    ls_acc: &Option<Eq7Check>,
    intr: &Intrinsics,
    inhomogeneous: &[usize],
    cfg: &SolveConfig,
    warnings: &mut Vec<Warning>,
) -> bool {
    let tol = cfg.tolerance;
    let mut explained_by_sensor = false;
    for (q, check) in [(Quantity::Magnetometer, ls_mag), (Quantity::Accelerometer, ls_acc)] {
        let Some(c) = check else { continue };
        let (Some(det), Some(orth)) = (c.det, c.orthogonality_error) else {
            warnings.push(warn(
                WarningCode::Eq7Singular,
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
            explained_by_sensor |= q == Quantity::Magnetometer;
            let cause = |s: usize| -> Option<String> {
                let f = if q == Quantity::Magnetometer { intr.mag[s].as_ref()? } else { intr.acc[s].as_ref()? };
                let off = f.fit.offset.norm();
                if q == Quantity::Magnetometer {
                    Some(format!(
                        "sensor {s}'s magnetometer carries a {off:.1} µT hard-iron offset and gains off by up to {:.1} %",
                        gain_error_pct(&f.m)
                    ))
                } else {
                    // m = W g = A⁻¹ for raw = A f + b: the same form as the magnetometer's.
                    Some(format!("sensor {s}'s accelerometer carries a {off:.2} m/s² bias and scale errors up to {:.1} %", gain_error_pct(&f.m)))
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
        warnings.push(warn(WarningCode::NotOrthogonal, Some(k), Some(q), msg));
    }
    explained_by_sensor
}

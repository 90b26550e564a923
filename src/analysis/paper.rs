//! The paper's published eq. 10 matrices checked (eqs. 8 and 9) with their
//! polar decompositions: the page's "Paper example" and `rodcal paper`.

use nalgebra::Matrix3;

use crate::report::{Eq7Check, PolarReport, Warning, WarningCode};
use crate::solve::{angle_between_deg, orthogonality_error, polar, rotation_angle_deg, to_rows};

use super::{warn, Quantity, SolveConfig};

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
                WarningCode::NotOrthogonal,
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
                WarningCode::SensorDisagreement,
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
        assert!(w.iter().any(|w| w.code == WarningCode::SensorDisagreement));
        assert_eq!(w.iter().filter(|w| w.code == WarningCode::NotOrthogonal).count(), 2);
    }
}


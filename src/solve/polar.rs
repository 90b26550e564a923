//! Polar decomposition `A = Q P` of a 3×3 matrix: `Q` orthogonal, `P`
//! symmetric positive semi-definite (Higham, "Computing the polar
//! decomposition — with applications", 1986), computed from the SVD
//! `A = U S V'` as `Q = U V'`, `P = V S V'`.
//!
//! For the eq. 7 matrix it splits the paper's "deformation" into the turn
//! `Q` and the stretch `P` (gains and non-orthogonality).

use nalgebra::Matrix3;

use crate::error::{Error, ErrorKind, Result};

/// `A = rotation · stretch`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Polar {
    /// The orthogonal factor `Q`. A rotation when `proper`, else a reflection.
    pub rotation: Matrix3<f64>,
    /// The symmetric factor `P`.
    pub stretch: Matrix3<f64>,
    /// `det A > 0`: the orthogonal factor is a rotation.
    pub proper: bool,
}

/// Polar decomposition; fails on a non-finite or zero matrix.
pub fn polar(a: &Matrix3<f64>) -> Result<Polar> {
    if !a.iter().all(|v| v.is_finite()) {
        return Err(Error::new(ErrorKind::NotFinite, "matrix holds NaN or infinity"));
    }
    // Scale first: the SVD of a matrix with entries near 1e300 (or 1e-300)
    // overflows (underflows) inside and gives NaN.
    let scale = a.amax();
    if scale == 0.0 {
        return Err(Error::new(ErrorKind::Degenerate, "zero matrix has no polar decomposition"));
    }
    let an = a / scale;
    let svd = an.svd_unordered(true, true); // order does not matter: U·Vᵀ and Vᵀ·S·V sum over the columns
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => (u, vt),
        _ => return Err(Error::new(ErrorKind::Diverged, "SVD did not converge")),
    };
    let s = Matrix3::from_diagonal(&svd.singular_values);
    let rotation = u * vt;
    let stretch = vt.transpose() * s * vt * scale;
    if !rotation.iter().chain(stretch.iter()).all(|v| v.is_finite()) {
        return Err(Error::new(ErrorKind::Diverged, "polar factors not finite"));
    }
    // `det A > 0` decides, unless A is so near singular that the factor the
    // SVD found is a reflection all the same.
    let proper = an.determinant() > 0.0 && rotation.determinant() > 0.0;
    Ok(Polar { rotation, stretch, proper })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::{axis_angle, orthogonality_error, rotation_angle_deg};
    use nalgebra::Vector3;

    #[test]
    fn splits_rotation_and_symmetric_stretch() {
        let q = axis_angle(&Vector3::new(1.0, -2.0, 0.5), 0.4);
        let p = Matrix3::new(1.05, 0.02, -0.01, 0.02, 0.97, 0.03, -0.01, 0.03, 1.01);
        let d = polar(&(q * p)).expect("decomposes");
        assert!((d.rotation - q).norm() < 1e-12);
        assert!((d.stretch - p).norm() < 1e-12);
        assert!(d.proper);
        assert!(orthogonality_error(&d.rotation) < 1e-12);
        assert!((rotation_angle_deg(&d.rotation) - 0.4f64.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn reflection_is_flagged() {
        let a = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        assert!(!polar(&a).expect("decomposes").proper);
        assert!(polar(&Matrix3::zeros()).is_err());
    }
}

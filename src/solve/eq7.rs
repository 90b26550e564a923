//! The paper's method, exactly: `R = Xr Xk' (Xk Xk')^-1` (eq. 7), with the
//! checks of eq. 8 (`R'R = I`) and eq. 9 (`det R = ±1`).
//!
//! This is an unconstrained linear least-squares fit of a general 3×3 matrix:
//! it absorbs gain errors and, with offsets in the data, anything else, so
//! its determinant measures everything that is not a rotation.

use nalgebra::{Matrix3, Vector3};

use super::orthogonality_error;
use crate::error::{Error, ErrorKind, Result};

/// The eq. 7 matrix and its checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeastSquares {
    /// `R` of eq. 7, maps sensor k's vectors into the reference frame.
    pub matrix: Matrix3<f64>,
    /// `det R` (eq. 9): 1 for a proper rotation.
    pub det: f64,
    /// `‖R'R − I‖_F` (eq. 8): 0 for an orthogonal matrix.
    pub orthogonality_error: f64,
    /// Condition number of `Xk Xk'` (ratio of its largest to smallest eigenvalue).
    pub condition: f64,
}

/// Largest condition number of `Xk Xk'` still inverted; beyond it the matrix
/// is reported singular rather than as numbers. At 1e6 the weakest direction
/// carries a thousandth of the strongest one's length: with MEMS noise of
/// 0.1 % that direction is noise, and the "matrix" would be noise too.
pub const MAX_CONDITION: f64 = 1e6;

/// Solves eq. 7 for vectors paired by index (`xr[i]` and `xk[i]` from pose i).
///
/// Fails with [`ErrorKind::TooFewVectors`] for fewer than 3 pairs,
/// [`ErrorKind::NotFinite`] for a NaN or infinite component (or vectors so
/// large that their products overflow) and [`ErrorKind::Singular`] when
/// `Xk Xk'` cannot be inverted (the poses span fewer than three directions).
pub fn eq7(xr: &[Vector3<f64>], xk: &[Vector3<f64>]) -> Result<LeastSquares> {
    if xr.len() != xk.len() {
        return Err(Error::new(ErrorKind::LengthMismatch, "reference and sensor vector counts differ"));
    }
    at_least_three(xr.len())?;
    let mut s = Eq7Sums::default();
    for (r, k) in xr.iter().zip(xk) {
        s.add(r, k);
    }
    // A NaN or an infinity in any vector leaves a sum that is not finite:
    // the vectors are looked at one by one only then, for the message.
    if !s.is_finite() && xr.iter().chain(xk).any(|v| !v.iter().all(|x| x.is_finite())) {
        return Err(Error::new(ErrorKind::NotFinite, "a vector holds NaN or infinity"));
    }
    s.solve()
}

fn at_least_three(n: usize) -> Result<()> {
    if n < 3 {
        return Err(Error::new(ErrorKind::TooFewVectors, format!("eq. 7 needs at least 3 poses, got {n}")));
    }
    Ok(())
}

/// The two sums of eq. 7, `Xr Xk' = Σ r k'` and `Xk Xk' = Σ k k'`, added
/// one pose at a time (so that a caller may fill them in the same pass as
/// other sums of the same vectors).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Eq7Sums {
    /// `Σ rᵢ kᵢ'`.
    pub rk: Matrix3<f64>,
    /// `Σ kᵢ kᵢ'`.
    pub kk: Matrix3<f64>,
    pub n: usize,
}

impl Eq7Sums {
    #[inline]
    pub fn add(&mut self, r: &Vector3<f64>, k: &Vector3<f64>) {
        self.rk += r * k.transpose();
        self.kk += k * k.transpose();
        self.n += 1;
    }

    fn is_finite(&self) -> bool {
        self.rk.iter().chain(self.kk.iter()).all(|v| v.is_finite())
    }

    /// `R = (Σ r k') (Σ k k')⁻¹` and its checks; the errors of [`eq7`].
    pub fn solve(&self) -> Result<LeastSquares> {
        at_least_three(self.n)?;
        if !self.is_finite() {
            return Err(Error::new(
                ErrorKind::NotFinite,
                "the eq. 7 sums are not finite (a vector holds NaN or infinity, or their products overflow)",
            ));
        }
        let (rk, kk) = (self.rk, self.kk);
        let eig = kk.symmetric_eigenvalues();
        let max = eig.max();
        let min = eig.min();
        let condition = if min > 0.0 { max / min } else { f64::INFINITY };
        if !(max > 0.0) || !(condition < MAX_CONDITION) || !condition.is_finite() {
            return Err(Error::new(
                ErrorKind::Singular,
                format!(
                    "Xk Xk' is singular (condition number {}): the poses span fewer than three directions",
                    if condition.is_finite() { format!("{condition:.1e}") } else { "infinite".into() }
                ),
            ));
        }
        let inv = kk
            .try_inverse()
            .ok_or_else(|| Error::new(ErrorKind::Singular, "Xk Xk' is singular"))?;
        let matrix = rk * inv;
        if !matrix.iter().all(|v| v.is_finite()) {
            return Err(Error::new(ErrorKind::Singular, "Xk Xk' is singular (overflow)"));
        }
        let det = matrix.determinant();
        let orthogonality_error = orthogonality_error(&matrix);
        // A finite matrix of huge entries can still overflow its checks.
        if !det.is_finite() || !orthogonality_error.is_finite() {
            return Err(Error::new(ErrorKind::NotFinite, "the eq. 7 matrix is too large for its det and R'R checks"));
        }
        Ok(LeastSquares { matrix, det, orthogonality_error, condition })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::axis_angle;

    fn dirs() -> Vec<Vector3<f64>> {
        (0..13)
            .map(|i| {
                let t = i as f64;
                Vector3::new((1.3 * t).sin(), (0.7 * t).cos(), (0.4 * t + 0.3).sin()) * 40.0
            })
            .collect()
    }

    #[test]
    fn not_finite_vectors_and_overflowing_products_are_errors() {
        let xk = dirs();
        let mut xr = xk.clone();
        xr[4].y = f64::NAN;
        let e = eq7(&xr, &xk).expect_err("NaN");
        assert_eq!(e.kind, ErrorKind::NotFinite);
        assert!(e.to_string().contains("NaN or infinity"), "{e}");
        // Finite vectors whose products overflow: not a matrix, not "singular".
        let huge: Vec<_> = xk.iter().map(|v| v * 1e160).collect();
        let e = eq7(&huge, &huge).expect_err("overflow");
        assert_eq!(e.kind, ErrorKind::NotFinite);
        assert!(e.to_string().contains("overflow"), "{e}");
        // The sums filled by hand give what eq7 gives.
        let mut s = Eq7Sums::default();
        for (r, k) in xk.iter().zip(&xk) {
            s.add(r, k);
        }
        assert_eq!(s.solve().expect("solvable"), eq7(&xk, &xk).expect("solvable"));
        assert_eq!(Eq7Sums::default().solve().expect_err("empty").kind, ErrorKind::TooFewVectors);
    }

    #[test]
    fn recovers_an_exact_rotation() {
        let r = axis_angle(&Vector3::new(0.2, 1.0, -0.4), 0.3);
        let xk = dirs();
        let xr: Vec<_> = xk.iter().map(|k| r * k).collect();
        let ls = eq7(&xr, &xk).expect("solvable");
        assert!((ls.matrix - r).norm() < 1e-12);
        assert!((ls.det - 1.0).abs() < 1e-12);
        assert!(ls.orthogonality_error < 1e-12);
    }

    #[test]
    fn absorbs_gain_into_det() {
        let r = axis_angle(&Vector3::new(0.2, 1.0, -0.4), 0.3);
        let g = Matrix3::from_diagonal(&Vector3::new(1.05, 0.95, 1.0));
        let xk = dirs();
        let xr: Vec<_> = xk.iter().map(|k| r * g * k).collect();
        let ls = eq7(&xr, &xk).expect("solvable");
        assert!((ls.det - 0.9975).abs() < 1e-9);
    }

    #[test]
    fn coplanar_vectors_are_singular_not_numbers() {
        let xk: Vec<_> = (0..13).map(|i| Vector3::new((i as f64).cos(), (i as f64).sin(), 0.0)).collect();
        let err = eq7(&xk, &xk).expect_err("singular");
        assert_eq!(err.kind, ErrorKind::Singular);
        let one = vec![Vector3::new(1.0, 2.0, 3.0); 5];
        assert_eq!(eq7(&one, &one).expect_err("singular").kind, ErrorKind::Singular);
        let zeros = vec![Vector3::zeros(); 5];
        assert_eq!(eq7(&zeros, &zeros).expect_err("singular").kind, ErrorKind::Singular);
        assert_eq!(eq7(&zeros[..2], &zeros[..2]).expect_err("few").kind, ErrorKind::TooFewVectors);
    }
}

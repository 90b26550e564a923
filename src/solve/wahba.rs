//! The proper rotation between two sets of paired vectors: Wahba's problem
//! (G. Wahba, "A least squares estimate of satellite attitude", SIAM Review
//! 1965), solved by SVD as in the orthogonal Procrustes / Kabsch method
//! (W. Kabsch, Acta Cryst. A32, 1976; F. L. Markley, "Attitude determination
//! using vector observations and the singular value decomposition", 1988).
//!
//! Minimises `Σ wᵢ ‖rᵢ − R kᵢ‖²` over rotations `R` (det +1): with
//! `B = Σ wᵢ rᵢ kᵢ'` = `U S V'`, `R = U diag(1, 1, det U · det V) V'`.
//! The result is orthogonal by construction.

use nalgebra::{Matrix3, Vector3};

use crate::error::{Error, ErrorKind, Result};

/// The solved rotation and what is needed to judge it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WahbaFit {
    /// `R`, with `r ≈ R k`.
    pub rotation: Matrix3<f64>,
    /// Singular values of `B`, descending.
    pub singular_values: Vector3<f64>,
    /// `Σ wᵢ ‖rᵢ − R kᵢ‖²` at the solution.
    pub weighted_sse: f64,
    /// Fisher information of the small-angle error `φ` (R_true = exp([φ]×) R),
    /// `Σ wᵢ (‖rᵢ‖² I − rᵢ rᵢ')`, valid when `wᵢ` is the inverse of the
    /// per-component noise variance of `rᵢ − R kᵢ`. Its inverse is the
    /// Cramér–Rao bound on the covariance of `φ` (Markley 1988).
    pub information: Matrix3<f64>,
    /// Number of pairs.
    pub n: usize,
}

/// Smallest ratio of the second singular value of `B` to the first for which
/// the rotation is still defined (below it all vectors are parallel).
pub const MIN_SPAN: f64 = 1e-9;

/// Accumulates the sufficient statistics of Wahba's problem, so many sets of
/// vectors can be combined and the solution re-derived without the vectors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WahbaSums {
    /// `B = Σ wᵢ rᵢ kᵢ'`.
    pub b: Matrix3<f64>,
    /// `Σ wᵢ (‖rᵢ‖² + ‖kᵢ‖²)`.
    pub norms: f64,
    /// `Σ wᵢ (‖rᵢ‖² I − rᵢ rᵢ')`.
    pub information: Matrix3<f64>,
    pub n: usize,
}

impl WahbaSums {
    #[inline]
    pub fn add(&mut self, r: &Vector3<f64>, k: &Vector3<f64>, w: f64) {
        let wr = r * w;
        self.b += wr * k.transpose();
        // w (‖r‖² I − r r') from the 6 distinct products w rᵢ rⱼ: exactly
        // symmetric, and its diagonal w (rⱼ² + rₖ²) without a cancellation.
        let (xx, xy, xz) = (wr.x * r.x, wr.x * r.y, wr.x * r.z);
        let (yy, yz, zz) = (wr.y * r.y, wr.y * r.z, wr.z * r.z);
        self.norms += (xx + yy + zz) + w * k.norm_squared();
        let m = &mut self.information;
        m[(0, 0)] += yy + zz;
        m[(1, 1)] += xx + zz;
        m[(2, 2)] += xx + yy;
        m[(0, 1)] -= xy;
        m[(1, 0)] -= xy;
        m[(0, 2)] -= xz;
        m[(2, 0)] -= xz;
        m[(1, 2)] -= yz;
        m[(2, 1)] -= yz;
        self.n += 1;
    }

    pub fn merge(&mut self, other: &WahbaSums) {
        self.b += other.b;
        self.norms += other.norms;
        self.information += other.information;
        self.n += other.n;
    }

    /// Scales every weight by `s`.
    pub fn scaled(&self, s: f64) -> WahbaSums {
        WahbaSums { b: self.b * s, norms: self.norms * s, information: self.information * s, n: self.n }
    }

    pub fn solve(&self) -> Result<WahbaFit> {
        if self.n < 2 {
            return Err(Error::new(
                ErrorKind::TooFewVectors,
                format!("a rotation needs at least 2 vector pairs, got {}", self.n),
            ));
        }
        if !self.b.iter().all(|v| v.is_finite()) || !self.norms.is_finite() {
            return Err(Error::new(ErrorKind::NotFinite, "vectors too large or not finite"));
        }
        let (rotation, sv) = rotation_and_singular_values(&self.b)?;
        if !sv.iter().all(|v| v.is_finite()) {
            return Err(Error::new(ErrorKind::NotFinite, "vectors too large: their sums overflow"));
        }
        // Σ w ‖r − R k‖² = Σ w (‖r‖² + ‖k‖²) − 2 tr(R' B)
        let sse = (self.norms - 2.0 * (rotation.transpose() * self.b).trace()).max(0.0);
        Ok(WahbaFit { rotation, singular_values: sv, weighted_sse: sse, information: self.information, n: self.n })
    }
}

/// Solves Wahba's problem for pairs `(r, k, w)`.
pub fn wahba<'a>(pairs: impl IntoIterator<Item = (&'a Vector3<f64>, &'a Vector3<f64>, f64)>) -> Result<WahbaFit> {
    let mut s = WahbaSums::default();
    for (r, k, w) in pairs {
        // Branch-free per component (`&`, not `&&`): the common all-finite
        // case in one test.
        let finite = |v: &Vector3<f64>| v.x.is_finite() & v.y.is_finite() & v.z.is_finite();
        if !(finite(r) & finite(k) & w.is_finite() & (w >= 0.0)) {
            return Err(Error::new(ErrorKind::NotFinite, "a vector or weight is NaN or infinite"));
        }
        s.add(r, k, w);
    }
    s.solve()
}

/// The rotation maximising `tr(R' B)` (det +1). Fails when `B` is zero or
/// of rank one (all vectors parallel: the turn about them is undetermined).
pub fn rotation_from_b(b: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    rotation_and_singular_values(b).map(|(r, _)| r)
}

/// [`rotation_from_b`] and the singular values of `B`, largest first, from
/// the one SVD.
fn rotation_and_singular_values(b: &Matrix3<f64>) -> Result<(Matrix3<f64>, Vector3<f64>)> {
    // Scale first so that tiny (1e-30) and huge (1e30) inputs behave alike.
    let scale = b.amax();
    if !(scale > 0.0) || !scale.is_finite() {
        return Err(Error::new(ErrorKind::Degenerate, "all vectors are zero"));
    }
    // Subnormal sums keep too few bits to tell directions apart: rounding
    // alone would make parallel vectors look spread.
    if scale < f64::MIN_POSITIVE / f64::EPSILON {
        return Err(Error::new(ErrorKind::Degenerate, "the vectors are too small (their products underflow)"));
    }
    let bn = b / scale;
    let svd = bn.svd_unordered(true, true); // sorted below where it matters
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => (u, vt),
        _ => return Err(Error::new(ErrorKind::Diverged, "SVD did not converge")),
    };
    let s = super::desc3(svd.singular_values);
    if !(s[1] > MIN_SPAN * s[0]) {
        return Err(Error::new(
            ErrorKind::Degenerate,
            "all vector pairs are parallel: the turn about their common direction is undetermined",
        ));
    }
    let d = (u.determinant() * vt.determinant()).signum();
    // The reflection fix (Kabsch) must act on the smallest singular value;
    // find it rather than rely on the SVD's ordering.
    let idx_min = (0..3)
        .min_by(|&i, &j| svd.singular_values[i].total_cmp(&svd.singular_values[j]))
        .unwrap_or(2);
    let mut dg = Vector3::new(1.0, 1.0, 1.0);
    dg[idx_min] = d;
    let r_sorted = u * Matrix3::from_diagonal(&dg) * vt;
    if !r_sorted.iter().all(|v| v.is_finite()) {
        return Err(Error::new(ErrorKind::Diverged, "rotation not finite"));
    }
    // The SVD was of B scaled to its largest entry (entries near 1e200
    // would overflow it).
    Ok((r_sorted, s * scale))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::{axis_angle, orthogonality_error, rotation_angle_deg};

    #[test]
    fn sums_match_their_definitions() {
        let ks = k_vectors();
        let rs: Vec<_> = ks.iter().map(|k| axis_angle(&Vector3::new(1.0, 0.3, -0.2), 0.7) * k * 3.0).collect();
        let ws: Vec<f64> = (0..ks.len()).map(|i| 0.5 + i as f64 * 0.25).collect();
        let mut s = WahbaSums::default();
        let (mut b, mut norms, mut info) = (Matrix3::zeros(), 0.0, Matrix3::zeros());
        for ((r, k), &w) in rs.iter().zip(&ks).zip(&ws) {
            s.add(r, k, w);
            b += w * r * k.transpose();
            norms += w * (r.norm_squared() + k.norm_squared());
            info += w * (Matrix3::identity() * r.norm_squared() - r * r.transpose());
        }
        assert_eq!(s.n, ks.len());
        assert!((s.b - b).norm() <= 1e-13 * b.norm());
        assert!((s.norms - norms).abs() <= 1e-13 * norms);
        assert!((s.information - info).norm() <= 1e-13 * info.norm());
        assert_eq!(s.information, s.information.transpose(), "symmetric");
    }

    fn k_vectors() -> Vec<Vector3<f64>> {
        (0..20)
            .map(|i| {
                let t = i as f64;
                Vector3::new((1.1 * t).sin(), (0.37 * t).cos(), (2.3 * t + 0.1).sin())
            })
            .collect()
    }

    #[test]
    fn recovers_rotations_of_any_size() {
        for &deg in &[0.0f64, 3.0, 90.0, 179.9] {
            let r = axis_angle(&Vector3::new(0.4, -1.0, 0.2), deg.to_radians());
            let ks = k_vectors();
            let rs: Vec<_> = ks.iter().map(|k| r * k).collect();
            let fit = wahba(rs.iter().zip(&ks).map(|(a, b)| (a, b, 1.0))).expect("solves");
            assert!((fit.rotation - r).norm() < 1e-10, "{deg}");
            assert!((fit.rotation.determinant() - 1.0).abs() < 1e-12);
            assert!(fit.weighted_sse < 1e-18);
        }
    }

    #[test]
    fn reflection_in_data_still_gives_proper_rotation() {
        let m = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        let ks = k_vectors();
        let rs: Vec<_> = ks.iter().map(|k| m * k).collect();
        let fit = wahba(rs.iter().zip(&ks).map(|(a, b)| (a, b, 1.0))).expect("solves");
        assert!((fit.rotation.determinant() - 1.0).abs() < 1e-12);
        assert!(orthogonality_error(&fit.rotation) < 1e-12);
    }

    #[test]
    fn two_directions_suffice_one_does_not() {
        let r = axis_angle(&Vector3::new(1.0, 1.0, 0.0), 0.2);
        let ks = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0)];
        let rs: Vec<_> = ks.iter().map(|k| r * k).collect();
        let fit = wahba(rs.iter().zip(&ks).map(|(a, b)| (a, b, 1.0))).expect("solves");
        assert!(rotation_angle_deg(&(fit.rotation.transpose() * r)) < 1e-9);
        let ks = [Vector3::new(1.0, 2.0, 3.0), Vector3::new(2.0, 4.0, 6.0)];
        let err = wahba(ks.iter().zip(&ks).map(|(a, b)| (a, b, 1.0))).expect_err("parallel");
        assert_eq!(err.kind, ErrorKind::Degenerate);
        let z = [Vector3::zeros(), Vector3::zeros()];
        assert!(wahba(z.iter().zip(&z).map(|(a, b)| (a, b, 1.0))).is_err());
    }

    #[test]
    fn extreme_magnitudes() {
        let r = axis_angle(&Vector3::new(0.0, 0.0, 1.0), 0.5);
        for &s in &[1e-30, 1e30] {
            let ks: Vec<_> = k_vectors().iter().map(|k| k * s).collect();
            let rs: Vec<_> = ks.iter().map(|k| r * k).collect();
            let fit = wahba(rs.iter().zip(&ks).map(|(a, b)| (a, b, 1.0)));
            // 1e30² overflows the sums: that must be an error, never NaN.
            match fit {
                Ok(f) => assert!((f.rotation - r).norm() < 1e-9, "{s}"),
                Err(e) => assert!(s > 1.0, "{s}: {e}"),
            }
        }
    }
}

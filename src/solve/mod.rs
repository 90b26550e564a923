//! The solvers, one algorithm per file.
//!
//! - [`eq7`]: the paper's least-squares matrix `R = Xr Xk' (Xk Xk')^-1` (eq. 7) and its checks (eq. 8, 9).
//! - [`wahba`]: the proper rotation (weighted orthogonal Procrustes / Kabsch, Wahba's problem) with its Fisher information.
//! - [`polar`]: polar decomposition `A = Q P` of a general matrix into rotation and symmetric stretch.
//! - [`ellipsoid`]: hard/soft-iron and accelerometer bias/scale by ellipsoid fit.
//! - [`quantile`]: where a falling tail probability crosses a chance (Newton, kept in its bracket).
//! - [`turn`]: the rotation of a small turn (`exp` of a rotation vector), by its series where small.
//!
//! May import: nalgebra, `error`. Imported by the analysis, the
//! diagnosis, the motion accumulators, the pose detector and the engine.

pub mod ellipsoid;
pub mod eq7;
pub mod polar;
pub mod quantile;
pub mod turn;
pub mod wahba;

use nalgebra::{Matrix3, Vector3};

/// The three values from largest to smallest, by `total_cmp` (as `sort_by(|a, b| b.total_cmp(a))`).
pub fn desc3(v: Vector3<f64>) -> Vector3<f64> {
    let mut a = [v.x, v.y, v.z];
    for i in 1..3 {
        let mut j = i;
        while j > 0 && a[j - 1].total_cmp(&a[j]).is_lt() {
            a.swap(j - 1, j);
            j -= 1;
        }
    }
    Vector3::new(a[0], a[1], a[2])
}

/// Rotation angle of a rotation matrix, in degrees, `0..=180`.
///
/// Uses `atan2(|vee(R - R')|/2, (tr R - 1)/2)`, accurate near 0° and 180° alike.
pub fn rotation_angle_deg(r: &Matrix3<f64>) -> f64 {
    let v = vee_antisym(r);
    let c = (r.trace() - 1.0) / 2.0;
    v.norm().atan2(c).to_degrees()
}

/// Unit rotation axis of a rotation matrix (any unit vector for the identity).
pub fn rotation_axis(r: &Matrix3<f64>) -> Vector3<f64> {
    let v = vee_antisym(r);
    let n = v.norm();
    if n > 1e-12 {
        return v / n;
    }
    // 0° or 180°: the axis is the eigenvector of R + I with the largest column.
    let s = r + Matrix3::identity();
    let mut best = Vector3::z();
    let mut best_n = 0.0;
    for c in 0..3 {
        let col = s.column(c).into_owned();
        if col.norm() > best_n {
            best_n = col.norm();
            best = col;
        }
    }
    if best_n > 1e-12 {
        best / best_n
    } else {
        Vector3::z()
    }
}

/// Angle between two rotations, `angle(A' B)`, in degrees.
pub fn angle_between_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    rotation_angle_deg(&(a.transpose() * b))
}

/// `‖R'R − I‖_F`: the deviation from orthogonality checked by eq. 8.
pub fn orthogonality_error(r: &Matrix3<f64>) -> f64 {
    (r.transpose() * r - Matrix3::identity()).norm()
}

fn vee_antisym(r: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(r[(2, 1)] - r[(1, 2)], r[(0, 2)] - r[(2, 0)], r[(1, 0)] - r[(0, 1)]) / 2.0
}

/// Rotation by `angle` radians about unit `axis` (Rodrigues).
pub fn axis_angle(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(*axis), angle).into_inner()
}

/// Row-major `[[f64; 3]; 3]` for reports.
pub fn to_rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

/// From row-major rows.
pub fn from_rows(r: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2])
}

pub fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

pub fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_and_axis_round_trip() {
        for &deg in &[0.0, 0.001, 1.0, 45.0, 90.0, 179.0, 180.0] {
            let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
            let r = axis_angle(&axis, f64::to_radians(deg));
            assert!((rotation_angle_deg(&r) - deg).abs() < 1e-9, "{deg}");
            if deg > 0.0 {
                let a = rotation_axis(&r);
                assert!((a - axis).norm() < 1e-6 || (deg == 180.0 && (a + axis).norm() < 1e-6), "{deg}: {a}");
            }
        }
    }

    #[test]
    fn orthogonality_error_zero_for_rotation() {
        let r = axis_angle(&Vector3::new(1.0, 2.0, 3.0), 0.7);
        assert!(orthogonality_error(&r) < 1e-14);
        assert!(orthogonality_error(&(r * 1.1)) > 0.3);
    }
}

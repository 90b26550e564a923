//! The rotation of a small turn: `exp` of a rotation vector as a unit
//! quaternion, what `UnitQuaternion::from_scaled_axis` gives, with its
//! sines and cosines by their series where the turn is small (the
//! gyroscopes' integrators turn by one sample's rate on every sample, and
//! the sines and cosines were a sixth of a batch solve's time).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// `exp` of the turn `u·w` (its angle `theta = u·|w|`, radians) as a unit
/// quaternion. Below a half-angle of 0.05 rad the half-angle's cosine and
/// `sin(x)/x` by their series to the 7th power, whose next term is under
/// 1e-15 there.
pub fn turn_by(w: &Vector3<f64>, u: f64, theta: f64) -> UnitQuaternion<f64> {
    let x = 0.5 * theta;
    // (cos x, sin(x)/theta): the axis's part is u·w·sin(x)/theta.
    let (c, k) = if x < 0.05 {
        let x2 = x * x;
        (1.0 - x2 / 2.0 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0)), 0.5 * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0))))
    } else {
        let (s, c) = x.sin_cos();
        (c, s / theta)
    };
    let v = w * (u * k);
    UnitQuaternion::new_unchecked(Quaternion::new(c, v.x, v.y, v.z))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_series_turn_is_the_exponential() {
        for (w, u) in [([0.01, -0.02, 0.005], 1.0), ([1e-9, 0.0, 0.0], 1.0), ([0.003, 0.001, -0.002], 57.29), ([0.02, 0.01, 0.03], 1.0 / 16.4), ([0.0, 0.0, 0.0], 1.0), ([0.3, 0.2, 0.1], 3.0)] {
            let w = Vector3::from(w);
            let want = UnitQuaternion::from_scaled_axis(w * u);
            let got = turn_by(&w, u, w.norm() * u);
            assert!((got.coords - want.coords).norm() < 1e-15, "{w:?} × {u}: {got:?} against {want:?}");
        }
    }
}

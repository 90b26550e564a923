//! A sensor whose mount moved during the session: a step in its rotation
//! against the reference between two poses.
//!
//! Each pose gives pairs of calibrated vectors (gravity, and the field when
//! the magnetometer is used) in the two sensors' frames. One rotation for
//! all poses is compared with one rotation before pose `j` and another from
//! it on, for every `j` with enough poses on each side (a change-point test
//! with an F statistic: the drop of the weighted residual per added
//! parameter against the residual variance of the two-rotation fit). The
//! best split is a move when its F and its angle both pass
//! [`MovedConfig`](super::config::MovedConfig).

use nalgebra::{Matrix3, Vector3};

use crate::solve::angle_between_deg;
use crate::solve::wahba::WahbaSums;

use super::config::MovedConfig;

/// One pose's weighted vector pairs `(reference, sensor, weight)`.
pub(crate) struct PosePairs {
    /// Index of the pose in the session.
    pub pose: usize,
    pub pairs: Vec<(Vector3<f64>, Vector3<f64>, f64)>,
}

/// A step found.
#[derive(Debug, Clone)]
pub(crate) struct Step {
    /// Last pose of the first mounting and first of the latest (session indices).
    pub between: [usize; 2],
    pub angle_deg: f64,
    pub rotation_before: Matrix3<f64>,
}

pub(crate) fn detect(poses: &[PosePairs], cfg: &MovedConfig) -> Option<Step> {
    let n = poses.len();
    let side = cfg.min_poses_each_side.max(2);
    if n < 2 * side {
        return None;
    }
    // Prefix sums of the Wahba sums: every segment's sums by a difference.
    let mut pw = Vec::with_capacity(n + 1);
    pw.push(WahbaSums::default());
    for p in poses {
        let mut s = pw[pw.len() - 1];
        for (r, k, w) in &p.pairs {
            s.add(r, k, *w);
        }
        pw.push(s);
    }
    let segment = |from: usize, to: usize| {
        let (a, b) = (&pw[from], &pw[to]);
        WahbaSums { b: b.b - a.b, norms: b.norms - a.norms, information: b.information - a.information, n: b.n - a.n }
    };
    let all = pw[n].solve().ok()?;
    let r = all.rotation;
    let vectors: usize = poses.iter().map(|p| p.pairs.len()).sum();
    let dof = (3 * vectors).saturating_sub(6).max(1) as f64;
    // Linearised about the one-rotation fit R: a small turn φ of a set of
    // pairs reduces the weighted residual by b' H⁻¹ b, with u = R k,
    // e = r − u, b = Σ w u × e and H = Σ w (‖u‖² I − u u'). Prefix sums of
    // b and H make every split O(1); only the best is solved exactly.
    let mut pb = vec![Vector3::zeros(); n + 1];
    let mut ph = vec![Matrix3::zeros(); n + 1];
    for (i, p) in poses.iter().enumerate() {
        let (mut b, mut h) = (Vector3::zeros(), Matrix3::zeros());
        for (rv, kv, w) in &p.pairs {
            let u = r * kv;
            b += (u.cross(&(rv - u))) * *w;
            h += (Matrix3::identity() * u.norm_squared() - u * u.transpose()) * *w;
        }
        pb[i + 1] = pb[i] + b;
        ph[i + 1] = ph[i] + h;
    }
    let gain_of = |b: Vector3<f64>, h: Matrix3<f64>| h.try_inverse().map_or(0.0, |inv| b.dot(&(inv * b)).max(0.0));
    let mut best: Option<(f64, usize)> = None;
    for j in side..=n - side {
        let gain = gain_of(pb[j], ph[j]) + gain_of(pb[n] - pb[j], ph[n] - ph[j]);
        if gain.is_finite() && best.is_none_or(|x| gain > x.0) {
            best = Some((gain, j));
        }
    }
    let (_, j) = best?;
    let (a, b) = (segment(0, j).solve().ok()?, segment(j, n).solve().ok()?);
    let split_sse = a.weighted_sse + b.weighted_sse;
    let gain = (all.weighted_sse - split_sse).max(0.0);
    let var = (split_sse / dof).max(1e-300);
    let f = gain / 3.0 / var;
    let angle_deg = angle_between_deg(&a.rotation, &b.rotation);
    (f >= cfg.min_f && angle_deg >= cfg.min_angle_deg).then(|| Step {
        between: [poses[j - 1].pose, poses[j].pose],
        angle_deg,
        rotation_before: a.rotation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::axis_angle;

    fn session(n: usize, step_at: Option<usize>, step_deg: f64, noise: f64) -> Vec<PosePairs> {
        let r0 = axis_angle(&Vector3::new(0.2, 0.9, -0.4).normalize(), 0.07);
        let slip = axis_angle(&Vector3::new(-0.6, 0.1, 0.8).normalize(), step_deg.to_radians());
        let mut x = 99u64;
        let mut rnd = || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        (0..n)
            .map(|i| {
                let r = if step_at.is_some_and(|s| i >= s) { r0 * slip } else { r0 };
                let q = axis_angle(&Vector3::new(rnd(), rnd(), rnd()).normalize(), 2.0 * rnd() + 1.0);
                let g = q * Vector3::new(0.0, 0.0, 9.81);
                let b = q * Vector3::new(1.5, 20.0, -44.5);
                let k_of = |v: Vector3<f64>| r.transpose() * v;
                let mut e = || Vector3::new(rnd(), rnd(), rnd()) * noise;
                let pairs = vec![(g + e() * 0.1, k_of(g), 1.0 / (0.1 * noise).powi(2)), (b + e(), k_of(b), 1.0 / noise.powi(2))];
                PosePairs { pose: i, pairs }
            })
            .collect()
    }

    #[test]
    fn a_step_is_found_where_it_is() {
        let cfg = MovedConfig::default();
        let s = detect(&session(14, Some(6), 1.5, 0.02), &cfg).expect("step");
        assert_eq!(s.between, [5, 6]);
        assert!((s.angle_deg - 1.5).abs() < 0.1, "{}", s.angle_deg);
    }

    #[test]
    fn no_step_no_claim() {
        let cfg = MovedConfig::default();
        for noise in [0.0, 0.02, 0.3] {
            assert!(detect(&session(14, None, 0.0, noise), &cfg).is_none(), "noise {noise}");
        }
        // Below the smallest step reported, or too close to an end.
        assert!(detect(&session(14, Some(6), 0.3, 0.02), &cfg).is_none());
        assert!(detect(&session(14, Some(13), 2.0, 0.02), &cfg).is_none());
        assert!(detect(&session(5, Some(2), 2.0, 0.02), &cfg).is_none());
    }
}

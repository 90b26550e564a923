//! Stage 4: each magnetometer's axes against its own accelerometer's.
//!
//! A sensor's frame is its accelerometer/gyroscope frame. Inside one IMU the
//! magnetometer's axes are turned against it by a degree or two (a median of
//! 1.35° measured on a public 30-magnetometer board), or labelled in another
//! convention altogether (an MPU-9250's AK8963: x and y swapped, z
//! reversed). This stage estimates the orthogonal map `A` with
//! `x_acc = A x_mag` from the inclination constraint of Kok & Schön,
//! "Magnetometer calibration using inertial sensors" (IEEE Sensors J., 2016):
//! in a homogeneous field the angle between gravity and the field is the
//! same in every pose, so with unit vectors `uᵢ` (gravity, accelerometer
//! frame) and `vᵢ` (calibrated field, magnetometer frame)
//!
//! ```text
//! uᵢ' A vᵢ = c   for every pose i        (c = cos of the angle, the dip)
//! ```
//!
//! `A` and `c` are found by Gauss–Newton on `A = exp([δ]×) A₀` from each of
//! the 48 signed permutations `A₀` (so an axis convention is found as
//! surely as a small turn), keeping the least-squares best. `(A, c)` and
//! `(−A, −c)` fit equally: the data cannot tell a proper map in one
//! hemisphere from an improper one in the other. Each sensor is given the
//! proper one, unless its `c` then disagrees in sign with the other sensors'
//! (all sensors sit in one field): then its improper map is the consistent
//! one. The rotations between sensors are the same either way.
//!
//! The calibrated field vectors are then put into the accelerometer frame,
//! `A · W (raw − o)`, before the rotation solve, so the magnetometer,
//! accelerometer and gyroscope rotations agree.

use nalgebra::{Matrix3, Matrix4, Rotation3, Vector3, Vector4};

use crate::report::{Alignment, Warning, WarningCode};
use crate::solve::{rotation_angle_deg, to_rows, v3};

use super::config::AlignmentConfig;
use super::health::SensorHealth;
use super::intrinsic::Intrinsics;
use super::{fmt_list, warn, Inputs, Quantity, SolveConfig};

/// An estimated alignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignmentFit {
    /// `A`, `x_acc = A x_mag`, orthogonal.
    pub matrix: Matrix3<f64>,
    /// `c`, the cosine of the angle between gravity (up) and the field.
    pub cos_angle: f64,
    /// RMS residual of that angle over the poses, radians (`n − 4` degrees
    /// of freedom).
    pub residual_rad: f64,
    /// One-sigma RMS angle error of `A`, degrees.
    pub uncertainty_deg: f64,
    /// Poses used.
    pub poses: usize,
}

/// Starts refined by Gauss–Newton (of the 24 proper ones, by residual).
const REFINED_STARTS: usize = 2;

/// The 48 signed permutations of the axes (the 24 proper first).
pub fn signed_permutations() -> &'static [Matrix3<f64>; 48] {
    static ALL: std::sync::OnceLock<[Matrix3<f64>; 48]> = std::sync::OnceLock::new();
    ALL.get_or_init(|| {
        const PERMS: [[usize; 3]; 6] = [[0, 1, 2], [1, 2, 0], [2, 0, 1], [1, 0, 2], [0, 2, 1], [2, 1, 0]];
        let mut all = Vec::with_capacity(48);
        for p in PERMS {
            for signs in 0..8u32 {
                let mut m = Matrix3::zeros();
                for i in 0..3 {
                    m[(p[i], i)] = if signs >> i & 1 == 1 { -1.0 } else { 1.0 };
                }
                all.push(m);
            }
        }
        all.sort_by_key(|m| m.determinant() < 0.0);
        let mut out = [Matrix3::zeros(); 48];
        out.copy_from_slice(&all);
        out
    })
}

/// The signed permutation nearest to `a` (largest `tr(P' A)`).
pub fn nearest_permutation(a: &Matrix3<f64>) -> Matrix3<f64> {
    let mut best = Matrix3::identity();
    let mut score = f64::NEG_INFINITY;
    for p in signed_permutations() {
        let t = (p.transpose() * a).trace();
        if t > score {
            score = t;
            best = *p;
        }
    }
    best
}

/// Fits `A` and `c` to the calibrated field and gravity vectors of the
/// poses (`mags` in the magnetometer frame, `accs` in the accelerometer
/// frame). `None` with fewer than `cfg.min_poses` usable pairs.
pub fn fit(mags: &[Vector3<f64>], accs: &[Vector3<f64>], cfg: &AlignmentConfig) -> Option<AlignmentFit> {
    // (gravity, field) as unit vectors.
    let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = crate::diagnose::unit_pairs(mags, accs).into_iter().map(|(m, a)| (a, m)).collect();
    let n = pairs.len();
    if n < cfg.min_poses.max(5) {
        return None;
    }
    let sse_of = |a: &Matrix3<f64>, c: f64| pairs.iter().map(|(u, v)| (u.dot(&(a * v)) - c).powi(2)).sum::<f64>();
    // Rank the 24 proper starts by their residual with the best constant
    // (one pass each), and refine the best few: a small turn away from the
    // right axis labels leaves every other labelling far behind.
    // With xᵢ = uᵢ' P vᵢ = wᵢ · vec(P), wᵢ = vec(uᵢ vᵢ'): Σ x = s1 · vec(P) and
    // Σ x² = vec(P)' S2 vec(P), so every start costs 81 products, not a pass.
    let mut s1 = nalgebra::SVector::<f64, 9>::zeros();
    let mut s2 = nalgebra::SMatrix::<f64, 9, 9>::zeros();
    for (u, v) in &pairs {
        let w = nalgebra::SVector::<f64, 9>::from_fn(|i, _| u[i / 3] * v[i % 3]);
        s1 += w;
        s2 += w * w.transpose();
    }
    let mut starts: Vec<(f64, Matrix3<f64>)> = signed_permutations()
        .iter()
        .take(24)
        .map(|&p| {
            let vp = nalgebra::SVector::<f64, 9>::from_fn(|i, _| p[(i / 3, i % 3)]);
            let (sx, sxx) = (s1.dot(&vp), vp.dot(&(s2 * vp)));
            // Σ (x − x̄)² = Σ x² − (Σ x)² / n.
            ((sxx - sx * sx / n as f64).max(0.0), p)
        })
        .collect();
    starts.sort_by(|x, y| x.0.total_cmp(&y.0));
    // The runner-up is refined too only when it is anywhere near the best.
    let first = starts[0].0;
    let mut best: Option<(f64, Matrix3<f64>, f64, Matrix4<f64>)> = None;
    for (_, start) in starts.into_iter().take(REFINED_STARTS).filter(|(sse, _)| *sse <= 4.0 * first + 1e-12) {
        let mut a = start;
        let mut c = pairs.iter().map(|(u, v)| u.dot(&(a * v))).sum::<f64>() / n as f64;
        let mut jtj = Matrix4::zeros();
        for _ in 0..cfg.iterations {
            jtj = Matrix4::zeros();
            let mut jtr = Vector4::zeros();
            for (u, v) in &pairs {
                let w = a * v;
                let g = w.cross(u);
                let row = Vector4::new(g.x, g.y, g.z, -1.0);
                let r = u.dot(&w) - c;
                jtj += row * row.transpose();
                jtr += row * r;
            }
            // A touch of damping keeps a start far from the optimum stable.
            let damped = jtj + Matrix4::identity() * 1e-9 * jtj.trace().max(1e-300);
            let Some(step) = damped.try_inverse().map(|inv| -(inv * jtr)) else { break };
            if !step.iter().all(|x| x.is_finite()) {
                break;
            }
            let d = Vector3::new(step[0], step[1], step[2]);
            a = Rotation3::new(d).matrix() * a;
            c += step[3];
            if d.norm() < 1e-10 {
                break;
            }
        }
        let sse = sse_of(&a, c);
        if sse.is_finite() && best.as_ref().is_none_or(|b| sse < b.0) {
            best = Some((sse, a, c, jtj));
        }
    }
    let (sse, a, c, jtj) = best?;
    // Re-orthonormalise (the products of small rotations drift by ~1e-16).
    let a = match crate::solve::polar::polar(&a) {
        Ok(p) if p.proper => p.rotation,
        _ => a,
    };
    let sin = (1.0 - c * c).max(1e-6).sqrt();
    let dof = (n - 4).max(1) as f64;
    let s2 = (sse / dof).max((cfg.residual_floor_rad * sin).powi(2));
    let cov = jtj.try_inverse().map(|inv| inv * s2);
    let uncertainty_deg = match cov {
        Some(p) if p[(0, 0)] + p[(1, 1)] + p[(2, 2)] >= 0.0 => (p[(0, 0)] + p[(1, 1)] + p[(2, 2)]).sqrt().to_degrees().min(180.0),
        _ => 180.0,
    };
    Some(AlignmentFit { matrix: a, cos_angle: c, residual_rad: (sse / dof).sqrt() / sin, uncertainty_deg, poses: n })
}

/// The map in words: which magnetometer axis is which accelerometer axis.
pub fn describe(p: &Matrix3<f64>) -> String {
    const AX: [&str; 3] = ["x", "y", "z"];
    // Column j of P is the accelerometer axis magnetometer axis j lies on.
    let mut image = [(0usize, 1.0f64); 3];
    for j in 0..3 {
        for i in 0..3 {
            if p[(i, j)].abs() > 0.5 {
                image[j] = (i, p[(i, j)].signum());
            }
        }
    }
    let mut parts = Vec::new();
    let mut in_swap = [false; 3];
    for j in 0..3 {
        let i = image[j].0;
        if i > j && image[i].0 == j {
            parts.push(format!("{} and {} swapped", AX[j], AX[i]));
            in_swap[i] = true;
            in_swap[j] = true;
        }
    }
    if (0..3).all(|j| image[j].0 != j) && !in_swap.iter().any(|&b| b) {
        parts.push("the axes cycled".to_string());
    }
    let reversed: Vec<&str> = (0..3).filter(|&j| image[j].1 < 0.0).map(|j| AX[j]).collect();
    match reversed.len() {
        0 => {}
        1 => parts.push(format!("{} reversed", reversed[0])),
        _ => parts.push(format!("{} reversed", reversed.join(" and "))),
    }
    let exact: Vec<String> =
        (0..3).map(|j| format!("{}{}", if image[j].1 < 0.0 { "−" } else { "" }, AX[image[j].0])).collect();
    format!("{} (the magnetometer's x, y, z are the accelerometer's {})", parts.join(", "), exact.join(", "))
}

/// The AK8963's axes in an MPU-9250: `x_acc = C x_mag`.
fn mpu9250() -> Matrix3<f64> {
    Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
}

pub(crate) fn estimate_all(inp: &Inputs, health: &SensorHealth, intr: &mut Intrinsics, cfg: &SolveConfig, warnings: &mut Vec<Warning>) {
    let mut fits: Vec<(usize, AlignmentFit)> = Vec::new();
    for &s in &health.present {
        let (Some(mf), Some(af)) = (&intr.mag[s], &intr.acc[s]) else { continue };
        let mut mags = Vec::new();
        let mut accs = Vec::new();
        for p in inp.poses {
            let Some(sp) = p.sensor(s) else { continue };
            if let (Some(m), Some(a)) = (sp.mag, sp.acc) {
                mags.push(mf.apply(&v3(m)));
                accs.push(af.apply(&v3(a)));
            }
        }
        if let Some(f) = fit(&mags, &accs, &cfg.alignment) {
            fits.push((s, f));
        }
    }
    // One field: the sign of c is the same at every sensor. The majority's
    // sign decides (the reference's on a tie); a sensor against it has the
    // improper map.
    let pos = fits.iter().filter(|(_, f)| f.cos_angle > 0.0).count();
    let neg = fits.len() - pos;
    let reference_sign = fits.first().map(|(_, f)| f.cos_angle.signum()).unwrap_or(1.0);
    let sign = if pos > neg {
        1.0
    } else if neg > pos {
        -1.0
    } else {
        reference_sign
    };
    for (_, f) in fits.iter_mut() {
        if f.cos_angle.signum() != sign {
            f.matrix = -f.matrix;
            f.cos_angle = -f.cos_angle;
        }
    }

    let mut conventions: Vec<(usize, Matrix3<f64>)> = Vec::new();
    for (s, f) in &fits {
        let p = nearest_permutation(&f.matrix);
        let residual_turn = rotation_angle_deg(&(f.matrix * p.transpose()));
        let is_convention = p != Matrix3::identity() && residual_turn <= cfg.alignment.convention_within_deg;
        let proper = f.matrix.determinant() > 0.0;
        let angle_deg = if is_convention || !proper { residual_turn } else { rotation_angle_deg(&f.matrix) };
        let applied = f.uncertainty_deg <= cfg.alignment.max_applied_uncertainty_deg;
        if applied {
            intr.align[*s] = f.matrix;
        }
        if is_convention {
            conventions.push((*s, p));
        }
        intr.align_fit[*s] = Some(*f);
        if let Some(m) = intr.report_mut(*s).and_then(|r| r.magnetometer.as_mut()) {
            m.alignment = Some(Alignment {
                matrix: to_rows(&f.matrix),
                angle_deg,
                uncertainty_deg: f.uncertainty_deg,
                proper,
                convention: is_convention.then(|| describe(&p)),
                applied,
                residual_deg: f.residual_rad.to_degrees(),
                poses: f.poses,
            });
        }
    }

    // One warning for a convention every aligned sensor shares.
    let shared = conventions.len() > 1 && conventions.len() == fits.len() && conventions.iter().all(|c| c.1 == conventions[0].1);
    let groups: Vec<Vec<(usize, Matrix3<f64>)>> =
        if shared { vec![conventions.clone()] } else { conventions.iter().map(|c| vec![*c]).collect() };
    for g in groups {
        let p = g[0].1;
        let sensors: Vec<usize> = g.iter().map(|c| c.0).collect();
        let chip = if p == mpu9250() { ", as in an MPU-9250's AK8963" } else { "" };
        let who = if shared { format!("Every sensor's magnetometer ({})", fmt_list(&sensors)) } else { format!("Sensor {}'s magnetometer", sensors[0]) };
        warnings.push(warn(
            WarningCode::AxisConvention,
            (!shared).then_some(sensors[0]),
            Some(Quantity::Magnetometer),
            format!(
                "{who} labels its axes differently from its accelerometer: {}{chip}. This is the chip's convention, not a fault of the field; the alignment maps the magnetometer into the accelerometer's axes and the rotations use it.",
                describe(&p)
            ),
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::axis_angle;

    /// Gravity and field of `n` poses spread over the sphere, in a sensor
    /// whose magnetometer has the map `a` (`x_acc = a x_mag`).
    fn poses(n: usize, a: &Matrix3<f64>, noise: f64, seed: u64) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let g_world = Vector3::new(0.0, 0.0, 9.81);
        let b_world = Vector3::new(1.5, 20.0, -44.5);
        let mut x = seed;
        let mut rnd = || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut mags = Vec::new();
        let mut accs = Vec::new();
        for i in 0..n {
            let axis = Vector3::new(rnd(), rnd(), rnd()).normalize();
            let q = axis_angle(&axis, 0.3 + 2.8 * (i as f64 / n as f64));
            let acc = q.transpose() * g_world + Vector3::new(rnd(), rnd(), rnd()) * noise * 0.2;
            let b_acc = q.transpose() * b_world;
            let mag = a.transpose() * b_acc + Vector3::new(rnd(), rnd(), rnd()) * noise;
            mags.push(mag);
            accs.push(acc);
        }
        (mags, accs)
    }

    #[test]
    fn recovers_small_turns_and_conventions() {
        let cfg = AlignmentConfig::default();
        let small = axis_angle(&Vector3::new(0.3, -0.8, 0.5).normalize(), 1.8f64.to_radians());
        for (truth, want_proper) in [(small, true), (mpu9250() * small, true), (Matrix3::identity(), true)] {
            let (m, a) = poses(14, &truth, 0.02, 7);
            let f = fit(&m, &a, &cfg).expect("fit");
            // (A, c) and (−A, −c) fit alike; the proper one is returned.
            assert_eq!(f.matrix.determinant() > 0.0, want_proper);
            let err = rotation_angle_deg(&(f.matrix * truth.transpose()));
            assert!(err < 0.1, "error {err}° (uncertainty {})", f.uncertainty_deg);
            assert!(f.uncertainty_deg < 0.2 && f.uncertainty_deg > 0.0, "{}", f.uncertainty_deg);
        }
        // An improper map: found as the proper −A, with the dip's sign flipped.
        let mirror = Matrix3::new(-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0) * small;
        let (m, a) = poses(14, &mirror, 0.02, 8);
        let f = fit(&m, &a, &cfg).expect("fit");
        assert!(rotation_angle_deg(&(-f.matrix * mirror.transpose())) < 0.1);
    }

    #[test]
    fn too_few_or_degenerate_poses_give_none() {
        let cfg = AlignmentConfig::default();
        let (m, a) = poses(5, &Matrix3::identity(), 0.0, 1);
        assert!(fit(&m, &a, &cfg).is_none());
        let zeros = vec![Vector3::zeros(); 10];
        assert!(fit(&zeros, &zeros, &cfg).is_none());
    }

    #[test]
    fn conventions_in_words() {
        assert_eq!(signed_permutations().len(), 48);
        assert_eq!(signed_permutations().iter().filter(|p| p.determinant() > 0.0).count(), 24);
        let d = describe(&mpu9250());
        assert!(d.starts_with("x and y swapped, z reversed"), "{d}");
        assert!(d.contains("are the accelerometer's y, x, −z"), "{d}");
        let nearly = mpu9250() * axis_angle(&Vector3::x(), 0.03);
        assert_eq!(nearly_perm(&nearly), mpu9250());
    }

    fn nearly_perm(a: &Matrix3<f64>) -> Matrix3<f64> {
        nearest_permutation(a)
    }
}

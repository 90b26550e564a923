//! Diagnosis helpers the analysis and the engine share: how well a set of
//! vectors excites a rotation, the plain dip-angle spread, and a sensor's
//! health (dead, saturated) from its samples. The thresholds are in
//! `analysis::config`.
//!
//! May import: `solve` and nalgebra only.

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};
use serde::{Deserialize, Serialize};


/// Eigenvalues (descending) of the scatter `mean(u u')` of the unit
/// directions of `v`: they sum to 1; `(1, 0, 0)` for one direction,
/// `(1/3, 1/3, 1/3)` for an even spread.
pub fn excitation(v: &[Vector3<f64>]) -> Vector3<f64> {
    let mut s = Matrix3::zeros();
    let mut n = 0.0;
    for x in v {
        let l = x.norm();
        if l > 0.0 && l.is_finite() {
            let u = x / l;
            s += u * u.transpose();
            n += 1.0;
        }
    }
    if n == 0.0 {
        return Vector3::zeros();
    }
    crate::solve::desc3((s / n).symmetric_eigenvalues())
}

/// The pose pairs `(m̂, â)` of field and gravity as unit vectors, leaving
/// out a pose where either is zero or not finite.
pub fn unit_pairs(mag: &[Vector3<f64>], acc: &[Vector3<f64>]) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    mag.iter()
        .zip(acc)
        .filter_map(|(m, a)| {
            let (lm, la) = (m.norm(), a.norm());
            (lm > 0.0 && la > 0.0 && lm.is_finite() && la.is_finite()).then(|| (m / lm, a / la))
        })
        .collect()
}

/// The dip-angle test of one sensor: angle between calibrated field and
/// gravity in each pose, with a fixed small misalignment `φ` between the
/// magnetometer and accelerometer axes allowed for (in one package they are
/// aligned only to about a degree). Solves `â·m̂ ≈ c − φ·(m̂ × â)` for `c`
/// and `φ` by least squares and returns `(mean dip in degrees, RMS residual
/// in degrees)`.
pub fn dip_spread(mag: &[Vector3<f64>], acc: &[Vector3<f64>]) -> Option<(f64, f64)> {
    let pairs = unit_pairs(mag, acc);
    if pairs.len() < 2 {
        return None;
    }
    let dips: Vec<f64> = pairs.iter().map(|(m, a)| a.dot(m).clamp(-1.0, 1.0).acos()).collect();
    let mean_dip = dips.iter().sum::<f64>() / dips.len() as f64;
    // With few poses only the constant is fitted (the misalignment needs more).
    let resid: Vec<f64> = if pairs.len() >= 8 {
        let mut ata = Matrix4::zeros();
        let mut atb = Vector4::zeros();
        for (m, a) in &pairs {
            let x = m.cross(a);
            let row = Vector4::new(1.0, -x.x, -x.y, -x.z);
            ata += row * row.transpose();
            atb += row * a.dot(m);
        }
        match ata.try_inverse() {
            Some(inv) => {
                let p = inv * atb;
                pairs
                    .iter()
                    .map(|(m, a)| {
                        let x = m.cross(a);
                        let pred = p[0] - (p[1] * x.x + p[2] * x.y + p[3] * x.z);
                        // Convert the cosine residual to an angle residual.
                        let s = (1.0 - pred.clamp(-1.0, 1.0).powi(2)).sqrt().max(1e-3);
                        (a.dot(m) - pred) / s
                    })
                    .collect()
            }
            None => dips.iter().map(|d| d - mean_dip).collect(),
        }
    } else {
        dips.iter().map(|d| d - mean_dip).collect()
    };
    let dof = if pairs.len() >= 8 { pairs.len() - 4 } else { pairs.len() - 1 };
    let rms = (resid.iter().map(|r| r * r).sum::<f64>() / dof.max(1) as f64).sqrt();
    Some((mean_dip.to_degrees(), rms.to_degrees()))
}

/// What a sensor's samples say about its health.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Health {
    pub n: u64,
    /// Samples that were exactly zero.
    pub zero: u64,
    /// Samples identical to the previous one (a live MEMS sensor always has noise).
    pub stuck: u64,
    /// Samples with an axis at the largest magnitude seen on it so far.
    pub at_max: u64,
    pub max_abs: [f64; 3],
    last: Option<[f64; 3]>,
    /// Largest vector length seen.
    pub max_len: f64,
}

/// What [`Health::status`] finds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Ok,
    Missing,
    Dead,
    Saturated,
}

impl Health {
    pub fn add(&mut self, v: &[f64; 3]) {
        self.n = self.n.saturating_add(1);
        if *v == [0.0; 3] {
            self.zero = self.zero.saturating_add(1);
        }
        if self.last == Some(*v) {
            self.stuck = self.stuck.saturating_add(1);
        }
        self.last = Some(*v);
        let mut hit = false;
        for i in 0..3 {
            let a = v[i].abs();
            if a > self.max_abs[i] {
                self.max_abs[i] = a;
            }
            if a > 0.0 && a >= self.max_abs[i] {
                hit = true;
            }
        }
        if hit {
            self.at_max = self.at_max.saturating_add(1);
        }
        // The root only for a new largest length (three quantities of six
        // sensors ask on every cycle).
        let len2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        if len2.is_finite() && len2 > self.max_len * self.max_len {
            self.max_len = self.max_len.max(len2.sqrt());
        }
    }

    /// `limit`: a length no healthy reading reaches (e.g. 200 µT for a
    /// magnetometer in the Earth's field, 4 g for an accelerometer at rest).
    pub fn status(&self, limit: f64) -> Status {
        if self.n == 0 {
            return Status::Missing;
        }
        if self.n < 20 {
            return Status::Ok;
        }
        let frac = |k: u64| k as f64 / self.n as f64;
        if frac(self.zero) >= 0.9 {
            return Status::Dead;
        }
        if frac(self.stuck) >= 0.9 {
            return if self.max_len >= limit { Status::Saturated } else { Status::Dead };
        }
        if self.max_len >= limit && frac(self.at_max) >= 0.2 {
            return Status::Saturated;
        }
        Status::Ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn excitation_of_one_line_and_of_a_sphere() {
        let one = vec![Vector3::new(1.0, 2.0, 3.0); 10];
        let e = excitation(&one);
        assert!((e[0] - 1.0).abs() < 1e-12 && e[1].abs() < 1e-12);
        let axes = [Vector3::x(), Vector3::y(), Vector3::z(), -Vector3::x()];
        let e = excitation(&axes);
        assert!(e[2] > 0.2);
    }

    #[test]
    fn dip_is_constant_for_a_rigid_pair_even_with_misalignment() {
        let mis = crate::solve::axis_angle(&Vector3::new(1.0, 0.3, 0.0), 1.0f64.to_radians());
        let (f, g) = (Vector3::new(0.0, 20.0, -44.0), Vector3::new(0.0, 0.0, 9.8));
        let mut mags = Vec::new();
        let mut accs = Vec::new();
        for i in 0..13 {
            let q = crate::solve::axis_angle(&Vector3::new((i as f64).sin(), (i as f64 * 0.7).cos(), 0.5), 0.3 * i as f64);
            mags.push(mis * q.transpose() * f);
            accs.push(q.transpose() * g);
        }
        let (dip, spread) = dip_spread(&mags, &accs).expect("enough poses");
        assert!((dip - 155.56).abs() < 1.5, "{dip}");
        assert!(spread < 0.02, "{spread}");
    }

    #[test]
    fn health_flags_dead_and_saturated() {
        let mut h = Health::default();
        for _ in 0..100 {
            h.add(&[0.0; 3]);
        }
        assert_eq!(h.status(200.0), Status::Dead);
        let mut h = Health::default();
        for _ in 0..100 {
            h.add(&[4912.0, 4912.0, -4912.0]);
        }
        assert_eq!(h.status(200.0), Status::Saturated);
        let mut h = Health::default();
        for i in 0..100 {
            let x = i as f64;
            h.add(&[20.0 + x.sin(), x.cos(), -44.0]);
        }
        assert_eq!(h.status(200.0), Status::Ok);
        assert_eq!(Health::default().status(200.0), Status::Missing);
    }
}

//! What each gyroscope saw between two poses: the turn of the rod from one
//! pose's attitude to the next, integrated from the sensor's rates with the
//! bias taken off (the mean rate of the pose the turn starts from).
//!
//! Two uses in the analysis:
//! - The rod is rigid, so one physical turn seen in two sensors' frames is
//!   the same rotation conjugated by their relative rotation: the rotation
//!   vectors satisfy `θ_ref = R θ_k` exactly, whatever path the rod took.
//!   Each stretch between poses is one more vector pair for the
//!   `sensor_moved` test (a mount that slipped breaks it from the stretch
//!   where it slipped on).
//! - The rate integrated over a stretch is the length of the path the
//!   sensor turned through, which can be no shorter than the angle between
//!   gravity's directions in the two poses (a geodesic on the rotation
//!   group projects to at most that arc). A gyroscope whose rates integrate
//!   to far less is not in deg/s (`units_suspect`, rad/s: 57.3 times less).
//!
//! Integration: the sensor's attitude quaternion is advanced by each
//! sample's bias-free rate over the time since its previous sample
//! (trapezoidal in the rate), `q ← q ⊗ exp(½ ω dt)` (body-frame rates; e.g.
//! Sola, "Quaternion kinematics for the error-state Kalman filter", 2017,
//! eq. 214). A gap longer than the pose detector's `max_gap_ms`, a sensor
//! without a known bias when the stretch began, or a corrupt rate leaves
//! that sensor out of the stretch.
//!
//! May import: `pose` (poses, the cycle type), `solve`, the crate's constants.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::Cycle;
use crate::solve::turn::turn_by;
use crate::MAX_SENSORS;

/// One sensor's turn over one stretch between poses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Turned {
    /// Rotation vector of the turn (axis times angle) in the sensor's
    /// gyroscope frame, degrees: the attitude of the stretch's end pose
    /// against its start pose.
    pub rotvec_deg: [f64; 3],
    /// Length of the path turned, `∫|ω − bias| dt`, degrees.
    pub path_deg: f64,
}

/// The turns of every sensor between two consecutive poses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stretch {
    /// Ids of the poses the stretch runs from and to.
    pub from_pose: u32,
    pub to_pose: u32,
    /// Duration, ms.
    pub duration_ms: f64,
    /// By sensor id; `None` where the sensor has no usable gyroscope here.
    pub sensors: Vec<Option<Turned>>,
}

/// Accumulates the stretch in progress.
#[derive(Debug, Clone, Default)]
pub struct Between {
    /// Pose the stretch in progress started from.
    from_pose: Option<u32>,
    t0: Option<f64>,
    t_last: f64,
    /// Per sensor: attitude, path, previous bias-free rate and its time,
    /// bias; `None` once the sensor is out of this stretch.
    state: [Option<SensorState>; MAX_SENSORS],
    /// Stretches done, oldest first.
    pub done: Vec<Stretch>,
}

#[derive(Debug, Clone, Copy)]
struct SensorState {
    q: UnitQuaternion<f64>,
    path_deg: f64,
    last: Option<(f64, Vector3<f64>)>,
    bias: Vector3<f64>,
}

impl Between {
    /// Ends the stretch in progress at the pose `to_pose` (a still run that
    /// just closed) and starts the next one from it, with the rates at rest
    /// `bias` (deg/s, by sensor) taken off. `keep` bounds [`Between::done`].
    pub fn close(&mut self, to_pose: u32, bias: &[Option<[f64; 3]>; MAX_SENSORS], keep: usize) {
        if let (Some(from_pose), Some(t0)) = (self.from_pose, self.t0) {
            let sensors: Vec<Option<Turned>> = self
                .state
                .iter()
                .map(|s| {
                    s.filter(|s| s.last.is_some()).map(|s| {
                        let v = s.q.scaled_axis() * (180.0 / std::f64::consts::PI);
                        Turned { rotvec_deg: [v.x, v.y, v.z], path_deg: s.path_deg }
                    })
                })
                .collect();
            if sensors.iter().any(|s| s.is_some()) && self.done.len() < keep {
                self.done.push(Stretch { from_pose, to_pose, duration_ms: self.t_last - t0, sensors });
            }
        }
        self.from_pose = Some(to_pose);
        self.t0 = None;
        self.state = std::array::from_fn(|k| {
            bias[k].map(|b| SensorState { q: UnitQuaternion::identity(), path_deg: 0.0, last: None, bias: Vector3::from(b) })
        });
    }

    /// Forgets the stretch in progress (a gap, a new recording, a pose that
    /// did not come from a still run): the next starts at the next pose.
    pub fn break_off(&mut self) {
        self.from_pose = None;
        self.t0 = None;
        self.state = [None; MAX_SENSORS];
    }

    /// Adds one cycle's rates, deg/s.
    pub fn add(&mut self, c: &Cycle, max_gap_ms: f64) {
        if self.from_pose.is_none() {
            return;
        }
        self.t0.get_or_insert(c.t_ms);
        self.t_last = c.t_ms;
        for (k, slot) in self.state.iter_mut().enumerate() {
            let Some(st) = slot.as_mut() else { continue };
            let Some(sample) = &c.samples[k] else { continue };
            let Some(g) = sample.gyro else { continue };
            let w = Vector3::from(g) - st.bias;
            if !(w.iter().all(|x| x.is_finite() && x.abs() < 1e5)) {
                *slot = None;
                continue;
            }
            let t = sample.t_ms;
            if let Some((t_prev, w_prev)) = st.last {
                let dt = t - t_prev;
                if !(0.0..=max_gap_ms).contains(&dt) {
                    *slot = None;
                    continue;
                }
                let step_deg = (w + w_prev) * (0.5 * dt / 1000.0);
                let angle_deg = step_deg.norm();
                st.path_deg += angle_deg;
                let rad = std::f64::consts::PI / 180.0;
                st.q *= turn_by(&step_deg, rad, angle_deg * rad);
            }
            st.last = Some((t, w));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Sample;

    fn cycle(t_ms: f64, rates: &[[f64; 3]]) -> Cycle {
        let mut c = Cycle { t_ms, samples: [None; MAX_SENSORS] };
        for (k, r) in rates.iter().enumerate() {
            c.samples[k] = Some(Sample { sensor: k as u8, t_ms, acc: None, mag: None, gyro: Some(*r) });
        }
        c
    }

    /// A turn about a fixed axis at a steady rate integrates to that axis
    /// times the angle; a second sensor turned against the first sees the
    /// same turn conjugated, `θ_0 = R θ_1`; the bias is taken off.
    #[test]
    fn a_turn_is_the_same_rotation_in_every_frame() {
        let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.2, 0.5));
        let axis = Vector3::new(1.0, 2.0, -0.5).normalize();
        let bias = [[0.5, -1.0, 2.0], [-3.0, 0.2, 0.1]];
        let mut b = Between::default();
        b.close(1, &[Some(bias[0]), Some(bias[1]), None, None, None, None], 10);
        // 2 s at 45 °/s: 90°, then 1 s of turning another way and back.
        let mut t = 0.0;
        let feed = |b: &mut Between, w0: Vector3<f64>, secs: f64, t: &mut f64| {
            for _ in 0..(secs * 100.0) as usize {
                *t += 10.0;
                let w1 = r.inverse() * w0;
                b.add(&cycle(*t, &[(w0 + Vector3::from(bias[0])).into(), (w1 + Vector3::from(bias[1])).into()]), 250.0);
            }
        };
        feed(&mut b, axis * 45.0, 2.0, &mut t);
        let other = Vector3::new(0.0, 0.0, 1.0);
        feed(&mut b, other * 30.0, 1.0, &mut t);
        feed(&mut b, other * -30.0, 1.0, &mut t);
        b.close(2, &[None; MAX_SENSORS], 10);
        let s = &b.done[0];
        assert_eq!((s.from_pose, s.to_pose), (1, 2));
        let t0 = s.sensors[0].expect("sensor 0");
        let t1 = s.sensors[1].expect("sensor 1");
        let v0 = Vector3::from(t0.rotvec_deg);
        let v1 = Vector3::from(t1.rotvec_deg);
        assert!((v0 - axis * 90.0).norm() < 0.5, "{v0}");
        assert!((v0 - r * v1).norm() < 1e-6, "{v0} {v1}");
        // The first sample of a stretch only starts it, and the rate changes
        // direction twice: the trapezoid cuts those corners by under 1°.
        assert!((t0.path_deg - 150.0).abs() < 1.0, "{}", t0.path_deg);
        assert!(s.sensors[2].is_none());
    }

    #[test]
    fn a_gap_or_an_unknown_bias_leaves_the_sensor_out() {
        let mut b = Between::default();
        // No stretch before the first pose.
        b.add(&cycle(0.0, &[[10.0; 3]]), 250.0);
        b.close(1, &[Some([0.0; 3]), None, None, None, None, None], 10);
        assert!(b.done.is_empty());
        b.add(&cycle(10.0, &[[10.0; 3], [10.0; 3]]), 250.0);
        b.add(&cycle(20.0, &[[10.0; 3], [10.0; 3]]), 250.0);
        b.close(2, &[Some([0.0; 3]); MAX_SENSORS], 10);
        assert!(b.done[0].sensors[0].is_some() && b.done[0].sensors[1].is_none());
        b.add(&cycle(30.0, &[[10.0; 3]]), 250.0);
        b.add(&cycle(600.0, &[[10.0; 3]]), 250.0);
        b.close(3, &[Some([0.0; 3]); MAX_SENSORS], 10);
        assert_eq!(b.done.len(), 1, "a stretch with no sensor left is not kept");
        b.break_off();
        b.add(&cycle(610.0, &[[10.0; 3]]), 250.0);
        b.close(4, &[Some([0.0; 3]); MAX_SENSORS], 10);
        assert_eq!(b.done.len(), 1);
    }
}

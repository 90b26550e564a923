//! A gyroscope's scale from the turn its accelerometer shows between
//! holds. At rest the accelerometer reads gravity alone, and between two
//! settled still runs the sensor's attitude turned by the integral of its
//! rate: gravity's direction in the second is the first's turned back by
//! that rotation. The rate is integrated (its rate at rest, the running mean
//! when the first run settled, taken off) in each unit firmware is known to
//! send; the one that brings gravity where the accelerometer finds it is
//! the gyroscope's. The stillness thresholds are rates in deg/s: a
//! gyroscope in rad/s reads every move of a slow sweep below them, and one
//! in raw counts has tens of counts of noise. Only directions at rest are
//! compared, so the linear acceleration of the moves (the rod's jerk at
//! the start of a move is ġ of several m/s³) plays no part.

use nalgebra::{UnitQuaternion, Vector3};

use crate::solve::turn::turn_by;

/// deg/s per unit received of the scales firmware sends: deg/s, rad/s, and
/// the raw counts of the InvenSense parts at each full-scale range
/// (MPU-6050/MPU-9250 datasheets: 16.4, 32.8, 65.5 and 131 LSB per °/s).
const DPS_PER_UNIT: [f64; 6] = [1.0, 180.0 / std::f64::consts::PI, 1.0 / 16.4, 1.0 / 32.8, 1.0 / 65.5, 1.0 / 131.0];

/// Smallest turn of gravity between two settled runs that is judged,
/// degrees (a turn about gravity alone says nothing of the scale).
const MIN_TILT_DEG: f64 = 10.0;

/// A unit passes a check when every other unit's gravity misses the
/// measured by more than this many times as far as its own (its own miss
/// is the gyroscope's scale error, a few % of a path that on a slow sweep
/// spins through a turn or more between holds, its rate at rest off by its
/// noise, the running mean's lag)…
const OTHER_MISS_RATIO: f64 = 2.0;
/// …and by more than this fraction of gravity's turn (a scale off by 2
/// turns it half as far or twice: half the turn)…
const MIN_OTHER_MISS: f64 = 0.25;
/// …and is named when it has passed this many checks in a row: a unit
/// that turns the sensor many times too far (rad/s read from a gyroscope
/// in deg/s) puts gravity anywhere, and near where it is at one check in
/// some tens (and where the stream's line rate is not known, as a MotionCal
/// stream's may not be, every unit misses).
const MIN_CHECKS: u32 = 3;

#[derive(Debug, Clone, Copy)]
pub(super) struct GyroScale {
    /// The stretch in progress: gravity and the rate at rest where it
    /// began, and the attitude the rate integrates to in each unit.
    start: Option<(Vector3<f64>, Vector3<f64>)>,
    turned: [UnitQuaternion<f64>; 6],
    /// The unit that passed the latest checks in a row, and how many.
    streak: (usize, u32),
    /// Whether the checks have named a unit (deg/s too).
    named: bool,
    /// The rate at rest where the stretch that named it began.
    named_rest: Option<[f64; 3]>,
    /// deg/s per unit received: 1 until the checks name another unit.
    dps_per_unit: f64,
}

impl GyroScale {
    pub(super) fn new() -> Self {
        GyroScale { start: None, turned: [UnitQuaternion::identity(); 6], streak: (0, 0), named: false, named_rest: None, dps_per_unit: 1.0 }
    }

    /// The rate at rest where the stretch that named the unit began (a
    /// settled run before any the wrong unit could have misjudged).
    pub(super) fn named_rest(&self) -> Option<[f64; 3]> {
        self.named_rest
    }

    /// deg/s per unit the gyroscope sends, as the checks have it (1: deg/s).
    pub(super) fn dps_per_unit(&self) -> f64 {
        self.dps_per_unit
    }

    /// Integrates one sample's rate over `dt_s` seconds; `None` (a gap, a
    /// reading no gyroscope gives) abandons the stretch.
    pub(super) fn turn(&mut self, gyro: Option<&[f64; 3]>, dt_s: f64) {
        let Some((_, rest)) = self.start else { return };
        let Some(g) = gyro.filter(|g| g.iter().all(|x| x.is_finite() && x.abs() < 1e5)) else {
            self.start = None;
            return;
        };
        let w = (Vector3::from(*g) - rest) * (dt_s * std::f64::consts::PI / 180.0);
        let theta = w.norm();
        for (q, u) in self.turned.iter_mut().zip(DPS_PER_UNIT) {
            *q *= turn_by(&w, u, theta * u);
        }
    }

    /// A still run has settled with gravity `acc` and rate `rest` (running
    /// means): where gravity turned far enough since the stretch began, each
    /// unit's prediction is checked. Until a unit is named the stretch goes
    /// on from where it began: a run that settles before then may be the
    /// slow end of a move (a gyroscope in rad/s lets a slow sweep look still
    /// again and again), whose running rate is no rate at rest. Once one is,
    /// the checks end: the unit is the firmware's and does not change
    /// within a stream, and no attitude is integrated any more.
    pub(super) fn settled(&mut self, acc: &[f64; 3], rest: &[f64; 3]) {
        if self.named {
            self.start = None;
            return;
        }
        let g1 = Vector3::from(*acc);
        if !(g1.norm() > 0.0) || !g1.iter().chain(rest.iter()).all(|x| x.is_finite()) {
            self.start = None;
            return;
        }
        if let Some((g0, _)) = self.start {
            let tilt = g0.angle(&g1);
            if tilt < MIN_TILT_DEG.to_radians() {
                return;
            }
            let miss = self.turned.map(|q| q.inverse_transform_vector(&g0).angle(&g1) / tilt);
            self.judge(&miss);
            if self.named {
                self.named_rest = self.start.map(|(_, r)| [r.x, r.y, r.z]);
                self.start = None;
            }
            return;
        }
        self.start = Some((g1, Vector3::from(*rest)));
        self.turned = [UnitQuaternion::identity(); 6];
    }

    /// One check: the unit (if any) whose miss `miss` (fractions of the
    /// turn) every other's exceeds by the margins above; named once it has
    /// passed [`MIN_CHECKS`] checks in a row.
    fn judge(&mut self, miss: &[f64; 6]) {
        let best = (0..6).fold(0, |b, i| if miss[i] < miss[b] { i } else { b });
        let passed = (0..6).all(|i| i == best || (miss[i] > MIN_OTHER_MISS && miss[i] > OTHER_MISS_RATIO * miss[best]));
        self.streak = match (passed, self.streak) {
            (false, _) => (0, 0),
            (true, (b, n)) if b == best => (b, n + 1),
            (true, _) => (best, 1),
        };
        if self.streak.1 >= MIN_CHECKS {
            self.named = true;
            self.dps_per_unit = DPS_PER_UNIT[best];
        }
    }
}

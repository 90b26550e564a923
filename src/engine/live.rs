//! The live view (the latest reading of each sensor, its stillness and
//! status) and the trace of the field magnitudes.

#[allow(unused_imports)]
use super::*;

/// The latest state of one sensor, for the live view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveSensor {
    pub sensor: usize,
    pub seen: bool,
    pub mag: Option<[f64; 3]>,
    pub acc: Option<[f64; 3]>,
    pub gyro: Option<[f64; 3]>,
    /// |mag|, µT.
    pub field_ut: Option<f64>,
    /// Angle between gravity and the sensor's z axis, degrees.
    pub tilt_deg: Option<f64>,
    /// |gyro|, deg/s.
    pub rate_dps: Option<f64>,
    pub still: bool,
    /// What the sensor's card says (see [`LiveStatus`]).
    pub status: LiveStatus,
    /// Each quantity's own status, in the order magnetometer,
    /// accelerometer, gyroscope: which of them a dead or saturated sensor's
    /// status is about.
    pub quantities: [Status; 3],
}

/// A sensor's live status: the worst of its quantities, with the two cases
/// that are not the sensor's fault told apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LiveStatus {
    Ok,
    /// No sample of it yet.
    Missing,
    /// Samples were counted but none arrived since the engine was made (a
    /// restored session, before its source is connected again).
    Idle,
    /// A quantity that reads only zeros, or one stuck value.
    Dead,
    /// A quantity held at its range limit.
    Saturated,
    /// Only the gyroscope is dead: the stream has none (a MotionCal sketch
    /// without one sends zeros); the magnetometer and accelerometer are fine.
    NoGyro,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Live {
    pub t_ms: Option<f64>,
    pub still: bool,
    pub still_for_ms: f64,
    pub sensors: Vec<LiveSensor>,
}

/// Points kept for the live plot per sensor.
pub(super) const TRACE_LEN: usize = 600;

impl Engine {
    pub fn live(&self) -> Live {
        let counted = self.parse_stats().samples_per_sensor;
        let sensors = (0..MAX_SENSORS)
            .map(|k| {
                let s = self.last[k];
                // hypot: no overflow to infinity for huge (still finite) readings.
                let norm = |v: &[f64; 3]| Some(v[0].hypot(v[1]).hypot(v[2])).filter(|n| n.is_finite());
                let h = &self.health[k];
                let lim = self.cfg.solve.limits.as_array();
                let statuses = [h[0].status(lim[0]), h[1].status(lim[1]), h[2].status(lim[2])];
                let counted = counted[k] > 0;
                let status = if s.is_none() {
                    if counted {
                        LiveStatus::Idle
                    } else {
                        LiveStatus::Missing
                    }
                } else if statuses[2] == Status::Dead && !statuses[..2].contains(&Status::Dead) {
                    LiveStatus::NoGyro
                } else if statuses.contains(&Status::Dead) {
                    LiveStatus::Dead
                } else if statuses.contains(&Status::Saturated) {
                    LiveStatus::Saturated
                } else {
                    LiveStatus::Ok
                };
                LiveSensor {
                    sensor: k,
                    seen: s.is_some(),
                    mag: s.and_then(|s| s.mag),
                    acc: s.and_then(|s| s.acc),
                    gyro: s.and_then(|s| s.gyro),
                    field_ut: s.and_then(|s| s.mag).and_then(|m| norm(&m)),
                    tilt_deg: s.and_then(|s| s.acc).and_then(|a| {
                        let n = norm(&a)?;
                        (n > 0.0).then(|| (a[2] / n).clamp(-1.0, 1.0).acos().to_degrees())
                    }),
                    rate_dps: s.and_then(|s| s.gyro).and_then(|g| norm(&g)),
                    still: self.detector.judged_still(k),
                    status,
                    quantities: statuses,
                }
            })
            .collect();
        Live {
            t_ms: self.last_cycle_ms,
            still: self.detector.is_still(),
            still_for_ms: self.detector.still_for_ms(),
            sensors,
        }
    }

    /// The recent field magnitudes per sensor (µT, NaN where absent) and
    /// their timestamps, oldest first.
    pub fn trace(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        (self.trace_t.iter().copied().collect(), self.trace_f.iter().map(|d| d.iter().copied().collect()).collect())
    }
}

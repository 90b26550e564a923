//! Stage 1: which sensors sent data, and which of their quantities are
//! usable (a dead or saturated quantity is left out, with a warning).

use crate::diagnose::Status;
use crate::error::{Error, ErrorKind, Result};
use crate::report::{Warning, WarningCode};
use crate::MAX_SENSORS;

use super::{fmt_list, warn, Inputs, Quantity, SolveConfig};

/// What the later stages may use.
#[derive(Debug, Clone)]
pub(crate) struct SensorHealth {
    /// Sensors with data, ascending.
    pub present: Vec<usize>,
    /// `usable[sensor][quantity]` (magnetometer, accelerometer, gyroscope).
    pub usable: [[bool; 3]; MAX_SENSORS],
}

pub(crate) fn assess(inp: &Inputs, reference: usize, cfg: &SolveConfig, warnings: &mut Vec<Warning>) -> Result<SensorHealth> {
    let present: Vec<usize> = (0..MAX_SENSORS)
        .filter(|&s| inp.poses.iter().any(|p| p.sensor(s).is_some()) || inp.mag_thin.get(s).is_some_and(|t| !t.is_empty()))
        .collect();
    if present.is_empty() {
        return Err(Error::new(ErrorKind::NoPoses, "no poses and no usable samples"));
    }
    if !present.contains(&reference) {
        return Err(Error::new(
            ErrorKind::NoSuchSensor,
            format!("reference sensor {reference} has no data; sensors with data: {}", fmt_list(&present)),
        ));
    }
    let n_poses = inp.poses.len();
    if n_poses < cfg.min_poses {
        warnings.push(warn(
            WarningCode::TooFewPoses,
            None,
            None,
            format!(
                "Only {n_poses} static pose{} so far; collect at least {} (as the paper did), in as many different directions as you can.",
                if n_poses == 1 { "" } else { "s" },
                cfg.min_poses
            ),
        ));
    }

    // Sensors that sent nothing between others that did (a rod's sensors
    // are numbered from 0), and sensors missing from some poses.
    if let Some(&top) = present.last() {
        for s in (0..top).filter(|s| !present.contains(s)) {
            warnings.push(warn(
                WarningCode::SensorMissing,
                Some(s),
                None,
                format!("Sensor {s} sent nothing while sensors {} did: check its wiring, or the firmware's sensor numbering.", fmt_list(&present)),
            ));
        }
    }
    for &s in &present {
        let n = inp.poses.iter().filter(|p| p.sensor(s).is_some()).count();
        if n > 0 && n < n_poses {
            warnings.push(warn(
                WarningCode::SensorMissing,
                Some(s),
                None,
                format!("Sensor {s} is missing from {} of the {n_poses} poses; those poses are left out for it.", n_poses - n),
            ));
        }
    }

    let limits = cfg.limits.as_array();
    let mut usable = [[true; 3]; MAX_SENSORS];
    for &s in &present {
        for (qi, q) in Quantity::ALL.into_iter().enumerate() {
            let Some(h) = inp.health.get(s).map(|h| h[qi]) else { continue };
            // MotionCal sketches print zeros where a board has no gyroscope:
            // that is no gyroscope, not a dead one.
            if q == Quantity::Gyroscope && h.n > 0 && h.zero == h.n && inp.input.format == Some(crate::protocol::Format::MotionCal) {
                usable[s][qi] = false;
                continue;
            }
            match h.status(limits[qi]) {
                Status::Dead => {
                    usable[s][qi] = false;
                    warnings.push(warn(
                        WarningCode::SensorDead,
                        Some(s),
                        Some(q),
                        format!(
                            "Sensor {s}'s {} sends only zeros or one constant value: it is dead or not read. It is left out; check its wiring and power.",
                            q.name()
                        ),
                    ));
                }
                Status::Saturated => {
                    usable[s][qi] = false;
                    warnings.push(warn(
                        WarningCode::SensorSaturated,
                        Some(s),
                        Some(q),
                        format!(
                            "Sensor {s}'s {} sits at its full-scale value ({:.0}): it is saturated (a magnet or motor nearby, or a wrong range setting). It is left out.",
                            q.name(),
                            h.max_len
                        ),
                    ));
                }
                _ => {}
            }
        }
    }
    Ok(SensorHealth { present, usable })
}

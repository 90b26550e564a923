//! Stage 3: units. The protocol's units are µT and m/s²; firmware that sends
//! milligauss, gauss or nanotesla, or the accelerometer in g or mg, gives
//! magnitudes far from any Earth field or gravity that one factor makes
//! plausible. Rotations do not depend on scale, so the sensor is calibrated
//! in the units received, never dropped; the warning says the factor.

use crate::report::{Warning, WarningCode};
use crate::solve::v3;

use super::health::SensorHealth;
use super::intrinsic::Intrinsics;
use super::{fmt_list, Inputs, Quantity, SolveConfig};

/// A unit the values may be in: its name and how many of it make one of
/// the protocol's unit.
struct Unit {
    name: &'static str,
    per_protocol_unit: f64,
}

const MAG_UNITS: [Unit; 3] = [
    Unit { name: "milligauss (mG, 10 per µT)", per_protocol_unit: 10.0 },
    Unit { name: "nanotesla (nT, 1000 per µT)", per_protocol_unit: 1000.0 },
    Unit { name: "gauss (G, 0.01 per µT)", per_protocol_unit: 0.01 },
];

const ACC_UNITS: [Unit; 2] = [
    Unit { name: "g (9.80665 m/s² each)", per_protocol_unit: 1.0 / crate::STANDARD_GRAVITY },
    Unit { name: "mg (1000 per g)", per_protocol_unit: 1000.0 / crate::STANDARD_GRAVITY },
];

/// The unit whose factor brings `magnitude` into `range` when it is not
/// there already.
fn suspect(magnitude: f64, range: [f64; 2], units: &'static [Unit]) -> Option<&'static Unit> {
    let inside = |x: f64| x >= range[0] && x <= range[1];
    if !magnitude.is_finite() || magnitude <= 0.0 || inside(magnitude) {
        return None;
    }
    units.iter().find(|u| inside(magnitude / u.per_protocol_unit))
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let k = v.len() / 2;
    Some(*v.select_nth_unstable_by(k, f64::total_cmp).1)
}

pub(crate) fn check(inp: &Inputs, health: &SensorHealth, intr: &Intrinsics, cfg: &SolveConfig, warnings: &mut Vec<Warning>) {
    // The magnetometer's field magnitude in its raw units: the fitted
    // ellipsoid's radius (offsets removed), else the median pose length.
    let mut mag = Vec::new();
    let mut acc = Vec::new();
    for &s in &health.present {
        if health.usable[s][0] {
            let m = intr.mag[s].as_ref().map(|f| f.fit.radius).or_else(|| {
                median(inp.poses.iter().filter_map(|p| p.sensor(s)?.mag.map(|m| v3(m).norm())).collect())
            });
            if let Some(m) = m {
                mag.push((s, m));
            }
        }
        if health.usable[s][1] {
            // At rest the accelerometer measures gravity: the median length
            // of the still pose means (a bias of a few % does not matter).
            if let Some(a) = median(inp.poses.iter().filter_map(|p| p.sensor(s)?.acc.map(|a| v3(a).norm())).collect()) {
                acc.push((s, a));
            }
        }
    }
    report(Quantity::Magnetometer, &mag, cfg.units.field_ut, &MAG_UNITS, "µT", "an Earth field", warnings);
    report(Quantity::Accelerometer, &acc, cfg.units.gravity, &ACC_UNITS, "m/s²", "gravity", warnings);
}

/// The gyroscopes a units test names, `hits` (sensor, value) of the
/// `judged` that have a value.
pub(crate) struct GyroGroup {
    pub sensors: Vec<usize>,
    /// Every judged sensor, more than one: one warning for the rod.
    pub all: bool,
    /// "every sensor's gyroscope" or "the gyroscope of sensor 2, 4".
    pub who: String,
}

/// A unit is named when at least half the gyroscopes judged show it (one
/// firmware sends every sensor's rates; one sensor's odd value is no unit
/// in particular); `None` otherwise.
pub(crate) fn gyro_group(hits: &[(usize, f64)], judged: usize) -> Option<GyroGroup> {
    if hits.is_empty() || 2 * hits.len() < judged {
        return None;
    }
    let sensors: Vec<usize> = hits.iter().map(|h| h.0).collect();
    let all = hits.len() == judged && judged > 1;
    let who = if all { "every sensor's gyroscope".to_string() } else { format!("the gyroscope of sensor {}", fmt_list(&sensors)) };
    Some(GyroGroup { sensors, all, who })
}

/// Smallest turn of gravity between two poses for a stretch to count, degrees.
const MIN_TILT_DEG: f64 = 20.0;
/// Fewest such stretches, and most judged (the latest).
const MIN_STRETCHES: usize = 3;
const MAX_STRETCHES: usize = 15;
/// A gyroscope in deg/s turns at least as far as gravity on a stretch
/// (less its scale error of a few %): a median ratio below this is not
/// deg/s. Far below 1, so that a gyroscope that clips on the fastest turns
/// (±250 °/s parts) is not taken for one in rad/s, whose ratio is 1/57.3
/// times the path's detour (1 to 5 between held poses, 10 and more in a
/// slow sweep: 0.017–0.2).
const MAX_RAD_PATH_RATIO: f64 = 0.3;
/// …and rad/s must bring it to at least this (a scale error of 20 % at most).
const MIN_PATH_RATIO: f64 = 0.8;
/// deg/s per rad/s.
pub(crate) const DEG_PER_RAD: f64 = 180.0 / std::f64::consts::PI;

/// `units_suspect` for a gyroscope whose rates are too small to be deg/s:
/// between two poses the sensor's path, the integral of its rate, can be
/// no shorter than the angle between gravity's directions in them (the
/// attitude turned at least that far). A gyroscope in rad/s covers 1/57.3
/// of it. The turn windows of the alignment name units from the rate of
/// the field's turn, but they need rates above a threshold in deg/s that a
/// gyroscope in rad/s never reaches; this needs only the poses. Named when
/// the median ratio is what rad/s gives, on at least half the sensors with
/// stretches.
pub(crate) fn check_gyro_path(inp: &Inputs, health: &SensorHealth, warnings: &mut Vec<Warning>) {
    if warnings.iter().any(|w| w.code == WarningCode::UnitsSuspect && w.quantity.as_deref() == Some(Quantity::Gyroscope.name())) {
        return;
    }
    let mut index = std::collections::BTreeMap::new();
    for p in inp.poses {
        index.insert(p.id, p);
    }
    let acc = |id: u32, s: usize| index.get(&id).and_then(|p| p.sensor(s)?.acc).map(v3);
    let mut ratios: Vec<(usize, f64)> = Vec::new();
    for &s in &health.present {
        if !health.usable[s][2] {
            continue;
        }
        // The latest stretches are enough for a median.
        let r: Vec<f64> = inp
            .between
            .iter()
            .rev()
            .filter_map(|st| {
                let t = st.sensors.get(s).copied().flatten()?;
                let tilt = acc(st.from_pose, s)?.angle(&acc(st.to_pose, s)?).to_degrees();
                (tilt >= MIN_TILT_DEG).then(|| t.path_deg / tilt)
            })
            .take(MAX_STRETCHES)
            .collect();
        if r.len() >= MIN_STRETCHES {
            if let Some(m) = median(r) {
                ratios.push((s, m));
            }
        }
    }
    let hits: Vec<(usize, f64)> = ratios.iter().copied().filter(|(_, m)| *m < MAX_RAD_PATH_RATIO && *m * DEG_PER_RAD >= MIN_PATH_RATIO).collect();
    let Some(GyroGroup { sensors, all, who }) = gyro_group(&hits, ratios.len()) else { return };
    let pct = 100.0 * hits.iter().map(|h| h.1).sum::<f64>() / hits.len() as f64;
    push_suspect(
        warnings,
        (!all).then_some(sensors[0]),
        Quantity::Gyroscope,
        1.0 / DEG_PER_RAD,
        format!(
            "Between poses, the rates of {who} add up to only {pct:.1} % of the turn its accelerometer shows (a gyroscope in deg/s turns at least that far): the firmware probably sends rad/s (a factor of {:.5}: one deg/s is that many rad/s). Its rates stay below the rates this tool reads as turning in deg/s, so the gyroscope takes no part in the rotations or the magnetometer's alignment; the rotations come from the other quantities. Convert the rates to deg/s to use it.",
            1.0 / DEG_PER_RAD
        ),
    );
}

/// Pushes a `units_suspect` warning of `q`, for `sensor` (`None`: the
/// rod): the values are off by `factor`, as every `factor` the units
/// received per protocol unit. Every `units_suspect` warning is made here:
/// the magnitude and path tests of this file and the alignment's turn
/// windows.
pub(crate) fn push_suspect(warnings: &mut Vec<Warning>, sensor: Option<usize>, q: Quantity, factor: f64, message: String) {
    let mut w = super::warn(WarningCode::UnitsSuspect, sensor, Some(q), message);
    w.factor = Some(factor);
    warnings.push(w);
}

fn report(
    q: Quantity,
    values: &[(usize, f64)],
    range: [f64; 2],
    units: &'static [Unit],
    unit: &str,
    what: &str,
    warnings: &mut Vec<Warning>,
) {
    let hits: Vec<(usize, f64, &Unit)> = values.iter().filter_map(|&(s, m)| suspect(m, range, units).map(|u| (s, m, u))).collect();
    if hits.is_empty() {
        return;
    }
    let shared = hits.len() == values.len() && hits.iter().all(|h| std::ptr::eq(h.2, hits[0].2));
    let groups: Vec<Vec<&(usize, f64, &Unit)>> = if shared { vec![hits.iter().collect()] } else { hits.iter().map(|h| vec![h]).collect() };
    for g in groups {
        let u = g[0].2;
        let sensors: Vec<usize> = g.iter().map(|h| h.0).collect();
        let mean = g.iter().map(|h| h.1).sum::<f64>() / g.len() as f64;
        let who = if shared && sensors.len() > 1 {
            format!("every sensor's {}", q.name())
        } else {
            format!("sensor {}'s {}", fmt_list(&sensors), q.name())
        };
        push_suspect(
            warnings,
            (!shared || sensors.len() == 1).then_some(sensors[0]),
            q,
            u.per_protocol_unit,
            format!(
                "The {} of {who} reads {mean:.4} in magnitude, far from {what} in {unit} ({:.0}–{:.0}), but {:.3} {unit} if it is in {}: the firmware probably sends that unit (a factor of {}). It is calibrated in the units received (rotations do not depend on scale); convert it, or set the firmware to {unit}, for field values in {unit}.",
                if q == Quantity::Magnetometer { "field" } else { "gravity at rest" },
                range[0],
                range[1],
                mean / u.per_protocol_unit,
                u.name,
                fmt_factor(u.per_protocol_unit),
            ),
        );
    }
}

fn fmt_factor(f: f64) -> String {
    if f >= 1.0 && f.fract() == 0.0 {
        format!("{f:.0}")
    } else {
        format!("{f:.5}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_factor_is_named_only_outside_the_plausible_range() {
        let r = UnitsConfig::default().field_ut;
        assert!(suspect(49.0, r, &MAG_UNITS).is_none());
        assert_eq!(suspect(490.0, r, &MAG_UNITS).map(|u| u.per_protocol_unit), Some(10.0));
        assert_eq!(suspect(49_000.0, r, &MAG_UNITS).map(|u| u.per_protocol_unit), Some(1000.0));
        assert_eq!(suspect(0.49, r, &MAG_UNITS).map(|u| u.per_protocol_unit), Some(0.01));
        // Far from everything: no unit explains it, so no claim is made.
        assert!(suspect(4.0, r, &MAG_UNITS).is_none());
        assert!(suspect(f64::NAN, r, &MAG_UNITS).is_none());
        let g = UnitsConfig::default().gravity;
        assert!(suspect(9.81, g, &ACC_UNITS).is_none());
        assert!(suspect(1.0, g, &ACC_UNITS).is_some_and(|u| (u.per_protocol_unit * crate::STANDARD_GRAVITY - 1.0).abs() < 1e-12));
        assert!(suspect(1000.0, g, &ACC_UNITS).is_some_and(|u| (u.per_protocol_unit * crate::STANDARD_GRAVITY - 1000.0).abs() < 1e-9));
    }

    use super::super::config::UnitsConfig;
}

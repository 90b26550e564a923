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

/// Smallest turn between two poses for a stretch to count, degrees: the
/// larger of gravity's and the calibrated field's turn in the sensor.
const MIN_TILT_DEG: f64 = 20.0;
/// Fewest such stretches, and most judged (the latest).
const MIN_STRETCHES: usize = 3;
const MAX_STRETCHES: usize = 15;
/// A gyroscope in deg/s turns at least as far as gravity or the field on
/// a stretch (less its scale error of a few %): a ratio below this is not
/// deg/s. Far below 1, so that a gyroscope that clips on the fastest turns
/// (±250 °/s parts) is not taken for one in rad/s, whose ratio is 1/57.3
/// times the path's detour (1 to 5 between held poses: 0.017–0.1).
const MAX_RAD_PATH_RATIO: f64 = 0.3;
/// …and a unit must bring it to at least this (a scale error of 20 % at most).
const MIN_PATH_RATIO: f64 = 0.8;
/// deg/s per rad/s.
pub(crate) const DEG_PER_RAD: f64 = 180.0 / std::f64::consts::PI;

/// The lower quartile of `v` (not empty): the stretches of least detour,
/// nearest the gyroscope's own scale, past a broken one or two.
fn lower_quartile(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[(v.len() - 1) / 4]
}

/// The units firmware sends instead of deg/s that the pose detector names
/// (see `pose/scale.rs`), as deg/s per unit received: rad/s, and the raw
/// counts of the InvenSense gyroscopes at each full-scale range
/// (MPU-6050/MPU-9250 datasheets).
const GYRO_UNITS: [(&str, f64); 5] = [
    ("rad/s", DEG_PER_RAD),
    ("raw counts at ±250 °/s (131 per °/s)", 1.0 / 131.0),
    ("raw counts at ±500 °/s (65.5 per °/s)", 1.0 / 65.5),
    ("raw counts at ±1000 °/s (32.8 per °/s)", 1.0 / 32.8),
    ("raw counts at ±2000 °/s (16.4 per °/s)", 1.0 / 16.4),
];

/// `units_suspect` for a gyroscope whose rates are not deg/s, from the
/// turn its accelerometer shows. (1) The pose detector integrates the
/// rate between settled holds in each unit firmware sends, and names the
/// one that turns gravity where the accelerometer finds it (only
/// directions at rest are compared: see `pose/scale.rs`); on a slow sweep
/// that spins the rod through several turns between holds, this alone
/// tells raw counts' range. (2) Without it (a restored session), between
/// two poses the sensor's path, the integral of its rate, can be no
/// shorter than the angle between gravity's directions in them, nor than
/// the angle between the (calibrated) field's: a gyroscope in rad/s covers
/// 1/57.3 of it, named when the lower quartile of the ratios is what rad/s
/// gives. The turn windows of the alignment name units from the rate of the
/// field's turn, but they need a calibrated accelerometer and rates above
/// a threshold in deg/s that a gyroscope in rad/s never reaches. Named on
/// at least half the sensors judged.
pub(crate) fn check_gyro_path(inp: &Inputs, health: &SensorHealth, intr: &Intrinsics, warnings: &mut Vec<Warning>) {
    if warnings.iter().any(|w| w.code == WarningCode::UnitsSuspect && w.quantity.as_deref() == Some(Quantity::Gyroscope.name())) {
        return;
    }
    let gyros: Vec<usize> = health.present.iter().copied().filter(|&s| health.usable[s][2]).collect();
    for (name, dps_per_unit) in GYRO_UNITS {
        let same = |u: f64| (u / dps_per_unit - 1.0).abs() < 1e-6;
        let hits: Vec<(usize, f64)> = gyros.iter().filter(|&&s| inp.gyro_dps_per_unit.get(s).is_some_and(|&u| same(u))).map(|&s| (s, dps_per_unit)).collect();
        let Some(GyroGroup { sensors, all, who }) = gyro_group(&hits, gyros.len()) else { continue };
        push_suspect(
            warnings,
            (!all).then_some(sensors[0]),
            Quantity::Gyroscope,
            1.0 / dps_per_unit,
            format!(
                "Between holds, gravity turned in {who} as far as its rates integrate to in {name}, not in deg/s: the firmware probably sends {name} (a factor of {}). The stillness of its rates was judged in that unit once it showed. {}",
                fmt_factor(1.0 / dps_per_unit),
                if dps_per_unit > 1.0 {
                    "Its rates stay below the rates this tool reads as turning in deg/s, so the gyroscope takes no part in the rotations or the magnetometer's alignment; the rotations come from the other quantities. Convert the rates to deg/s to use it."
                } else {
                    "The rotations do not depend on the gyroscope's scale. Convert the rates to deg/s for rates in deg/s."
                }
            ),
        );
        return;
    }
    let mut index = std::collections::BTreeMap::new();
    for p in inp.poses {
        index.insert(p.id, p);
    }
    let acc = |id: u32, s: usize| index.get(&id).and_then(|p| p.sensor(s)?.acc).map(v3);
    let field = |id: u32, s: usize| {
        let m = index.get(&id).and_then(|p| p.sensor(s)?.mag).map(v3)?;
        intr.mag.get(s)?.as_ref().map(|f| f.apply(&m))
    };
    let angle = |a: Option<nalgebra::Vector3<f64>>, b: Option<nalgebra::Vector3<f64>>| match (a, b) {
        (Some(a), Some(b)) if a.norm() > 0.0 && b.norm() > 0.0 => a.angle(&b).to_degrees(),
        _ => 0.0,
    };
    let mut ratios: Vec<(usize, f64)> = Vec::new();
    for &s in &gyros {
        let use_field = health.usable[s][0];
        // The latest stretches are enough.
        let r: Vec<f64> = inp
            .between
            .iter()
            .rev()
            .filter_map(|st| {
                let t = st.sensors.get(s).copied().flatten()?;
                let tilt = angle(acc(st.from_pose, s), acc(st.to_pose, s));
                let turn = if use_field { angle(field(st.from_pose, s), field(st.to_pose, s)) } else { 0.0 };
                let bound = tilt.max(turn);
                (bound >= MIN_TILT_DEG).then(|| t.path_deg / bound)
            })
            .take(MAX_STRETCHES)
            .collect();
        if r.len() >= MIN_STRETCHES {
            ratios.push((s, lower_quartile(r)));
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
            "Between poses, the rates of {who} add up to only {pct:.1} % of the turn its accelerometer and magnetometer show (a gyroscope in deg/s turns at least that far): the firmware probably sends rad/s (a factor of {:.5}: one deg/s is that many rad/s). Its rates stay below the rates this tool reads as turning in deg/s, so the gyroscope takes no part in the rotations or the magnetometer's alignment; the rotations come from the other quantities. Convert the rates to deg/s to use it.",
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

    /// A slow sweep (13 holds) with gyroscopes sending raw counts (16.4 per
    /// °/s): 15° of tilt between holds, under the 20° a stretch needed of
    /// gravity alone, no calibrated accelerometer for the alignment's turn
    /// windows, and a spin through several turns between holds that no
    /// path's length can tell a range from. The rate integrated between
    /// holds in each unit names the counts.
    #[test]
    fn a_sweep_in_raw_counts_is_named_from_the_path_between_poses() {
        let cfg = crate::sim::SimConfig {
            seed: 705_887,
            poses: 13,
            motion: crate::sim::Motion::Sweep,
            sweep_s: 156.0,
            hold_s: 2.8,
            rate_hz: 50.0,
            gyro_units_per_dps: 16.4,
            ..crate::sim::SimConfig::default()
        };
        let r = crate::engine::tests::simulated(cfg).1.report(0).expect("report");
        let w = r.warnings.iter().find(|w| w.code == WarningCode::UnitsSuspect && w.quantity.as_deref() == Some("gyroscope"));
        assert_eq!(w.and_then(|w| w.factor), Some(16.4), "{:?}", r.warnings.iter().map(|w| w.code.as_str()).collect::<Vec<_>>());
        assert!(w.is_some_and(|w| w.sensor.is_none()));
    }

    use super::super::config::UnitsConfig;
}

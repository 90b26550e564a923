//! Survey: a rod stream corrected with a calibration report, every sample of
//! every sensor, into one levelled frame (the page's survey mode and the
//! survey samples of the field map, docs/map.md).
//!
//! For sensor `k` with a `rodcal.report/1` calibration (docs/report.md):
//! 1. intrinsics: `m = soft_iron · (raw_mag − offset)` (µT) and
//!    `a = scale · (raw_acc − bias)` (m/s²);
//! 2. the magnetometer alignment, when `applied`: `m ← A m`
//!    (`x_acc = A x_mag`, Kok & Schön 2016), so both vectors are in the
//!    accelerometer's axes;
//! 3. the rotation into the reference sensor's frame, `x_ref = R_k x_k`
//!    (eq. 1 of the rod paper; the identity for the reference);
//! 4. levelling by gravity: the accelerometers of a still rod read the
//!    specific force, `+g` upwards, so the unit "up" vector is the mean of
//!    the sensors' calibrated accelerometers in the reference frame,
//!    normalised. The levelled frame has `z` up and `x` the horizontal
//!    projection of the reference sensor's `x` axis (of its `y` axis when `x`
//!    is within 25° of the vertical, i.e. the rod's long axis is `x`);
//!    `y = z × x`. Its heading about the vertical is what the rod alone
//!    cannot know: [`to_world`] turns it into the world frame when a
//!    positions file gives the heading; [`crate::map::heading_free`] gives the
//!    quantities that need none.
//!
//! [`path`] joins the corrected cycles with a positions file into survey
//! samples (`rodcal survey`).
//!
//! May import: `protocol` (the stream's records), `pose` (cycles and the
//! stillness detection), `report` (the calibration's schema), `map` (its
//! samples and the heading-free quantities), `error`, nalgebra. Imported by
//! the CLI and the wasm exports only.

pub mod path;

use crate::pose::{Cycle, CycleBuilder, PoseConfig, PoseDetector};
use crate::protocol::{Parser, ParserConfig, Record};
use serde::Deserialize;

use crate::report::{Mat, Report, Vec3};
use crate::error::Result;
use crate::{Error, ErrorKind, MAX_SENSORS};

/// One sensor's correction, from its calibration.
#[derive(Debug, Clone, PartialEq)]
struct SensorCorrection {
    /// Hard-iron offset, µT (sensor frame).
    mag_offset: Vec3,
    /// Soft-iron matrix (dimensionless).
    soft_iron: Mat,
    /// Magnetometer-to-accelerometer alignment, when applied.
    alignment: Option<Mat>,
    /// Accelerometer bias, m/s², and scale (identity when not calibrated).
    acc_bias: Vec3,
    acc_scale: Mat,
    /// Sensor frame → reference frame.
    rotation: Mat,
}

const IDENTITY: Mat = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

fn mul(a: &Mat, v: &Vec3) -> Vec3 {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

fn sub(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: &Vec3, b: &Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn unit(v: &Vec3) -> Option<Vec3> {
    let n = dot(v, v).sqrt();
    (n > 0.0 && n.is_finite()).then(|| v.map(|x| x / n))
}

/// The corrections of every calibrated sensor of a report.
#[derive(Debug, Clone, PartialEq)]
pub struct Correction {
    sensors: [Option<SensorCorrection>; MAX_SENSORS],
}

/// What a survey needs of a `rodcal.report/1` document, read from it with
/// every other field ignored (the page reads a report through this, so the
/// wasm module carries no reader of the whole report).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Calibration {
    /// The reference sensor (its rotation is the identity).
    pub reference: usize,
    /// `sensors[]`: each sensor's rotation into the reference frame.
    pub sensors: Vec<CalSensor>,
    /// `intrinsic[]`: each sensor's intrinsic calibration.
    pub intrinsic: Vec<CalIntrinsic>,
}

/// `sensors[]` of a report, the part a survey uses.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CalSensor {
    pub sensor: usize,
    /// `rotation.matrix`: sensor k → reference frame, row-major.
    pub rotation: Option<CalMatrix>,
}

/// A report object with a `matrix` field.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CalMatrix {
    pub matrix: Mat,
}

/// `intrinsic[]` of a report, the part a survey uses.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CalIntrinsic {
    pub sensor: usize,
    pub magnetometer: Option<CalMag>,
    pub accelerometer: Option<CalAcc>,
}

/// `calibrated = soft_iron · (raw − offset)`, µT; the alignment `x_acc = A x_mag`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CalMag {
    /// µT, sensor frame.
    pub offset: Vec3,
    pub soft_iron: Mat,
    #[serde(default)]
    pub alignment: Option<CalAlignment>,
}

/// `magnetometer.alignment`: used only when `applied`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CalAlignment {
    pub matrix: Mat,
    pub applied: bool,
}

/// `calibrated = scale · (raw − bias)`, m/s².
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CalAcc {
    /// m/s², sensor frame.
    pub bias: Vec3,
    pub scale: Mat,
}

impl Calibration {
    /// The part of a report a survey uses.
    pub fn from_report(r: &Report) -> Calibration {
        Calibration {
            reference: r.reference,
            sensors: r
                .sensors
                .iter()
                .map(|s| CalSensor { sensor: s.sensor, rotation: s.rotation.as_ref().map(|r| CalMatrix { matrix: r.matrix }) })
                .collect(),
            intrinsic: r
                .intrinsic
                .iter()
                .map(|i| CalIntrinsic {
                    sensor: i.sensor,
                    magnetometer: i.magnetometer.as_ref().map(|m| CalMag {
                        offset: m.offset,
                        soft_iron: m.soft_iron,
                        alignment: m.alignment.as_ref().map(|a| CalAlignment { matrix: a.matrix, applied: a.applied }),
                    }),
                    accelerometer: i.accelerometer.as_ref().map(|a| CalAcc { bias: a.bias, scale: a.scale }),
                })
                .collect(),
        }
    }
}

impl Correction {
    /// From a report (see [`Correction::new`]).
    pub fn from_report(r: &Report) -> Result<Correction> {
        Correction::new(&Calibration::from_report(r))
    }

    /// Every sensor with a magnetometer calibration and a rotation (the
    /// reference has the identity). A calibration of no sensor, or with a
    /// number that is not finite, is an error.
    pub fn new(r: &Calibration) -> Result<Correction> {
        let mut sensors: [Option<SensorCorrection>; MAX_SENSORS] = Default::default();
        for i in &r.intrinsic {
            let Some(m) = &i.magnetometer else { continue };
            if i.sensor >= MAX_SENSORS {
                continue;
            }
            let rotation = if i.sensor == r.reference {
                Some(IDENTITY)
            } else {
                r.sensors.iter().find(|s| s.sensor == i.sensor).and_then(|s| s.rotation.as_ref()).map(|r| r.matrix)
            };
            let Some(rotation) = rotation else { continue };
            let (acc_bias, acc_scale) = match &i.accelerometer {
                Some(a) => (a.bias, a.scale),
                None => ([0.0; 3], IDENTITY),
            };
            let alignment = m.alignment.as_ref().filter(|a| a.applied).map(|a| a.matrix);
            let all = [m.offset.as_slice(), &m.soft_iron.concat(), &acc_bias, &acc_scale.concat(), &rotation.concat()];
            if all.iter().any(|s| s.iter().any(|x| !x.is_finite())) || alignment.is_some_and(|a| a.concat().iter().any(|x| !x.is_finite())) {
                return Err(Error::new(ErrorKind::BadConfig, format!("calibration: sensor {} has a non-finite number", i.sensor)));
            }
            sensors[i.sensor] =
                Some(SensorCorrection { mag_offset: m.offset, soft_iron: m.soft_iron, alignment, acc_bias, acc_scale, rotation });
        }
        if sensors.iter().all(Option::is_none) {
            return Err(Error::new(
                ErrorKind::BadConfig,
                "calibration: the report calibrates no sensor (no magnetometer intrinsics with a rotation)",
            ));
        }
        Ok(Correction { sensors })
    }

    /// Whether sensor `k` is calibrated.
    pub fn has(&self, k: usize) -> bool {
        self.sensors.get(k).is_some_and(Option::is_some)
    }

    /// Sensor `k`'s magnetometer, µT, and accelerometer, m/s², both in the
    /// reference frame (steps 1–3).
    pub fn to_reference(&self, k: usize, mag: &Vec3, acc: Option<&Vec3>) -> Option<(Vec3, Option<Vec3>)> {
        let c = self.sensors.get(k)?.as_ref()?;
        let mut m = mul(&c.soft_iron, &sub(mag, &c.mag_offset));
        if let Some(a) = &c.alignment {
            m = mul(a, &m);
        }
        let a = acc.map(|a| mul(&c.rotation, &mul(&c.acc_scale, &sub(a, &c.acc_bias))));
        Some((mul(&c.rotation, &m), a))
    }

    /// One cycle levelled (step 4): each calibrated sensor's field in the
    /// levelled frame, µT; `None` when no calibrated accelerometer gives "up".
    pub fn level(&self, c: &Cycle) -> Option<[Option<Vec3>; MAX_SENSORS]> {
        self.level_with_tilt(c).map(|(f, _)| f)
    }

    /// As [`Correction::level`], with each calibrated sensor's tilt: the
    /// angle between its own "up" (its calibrated accelerometer in the
    /// reference frame) and the rod's, degrees. On a still rod every sensor
    /// feels the same gravity, so with this rod's rotations the tilts are
    /// the accelerometers' noise (a tenth of a degree); a rotation of another
    /// rod shows as degrees.
    pub fn level_with_tilt(&self, c: &Cycle) -> Option<([Option<Vec3>; MAX_SENSORS], [Option<f64>; MAX_SENSORS])> {
        let mut refs: [Option<Vec3>; MAX_SENSORS] = [None; MAX_SENSORS];
        let mut accs: [Option<Vec3>; MAX_SENSORS] = [None; MAX_SENSORS];
        let mut g = [0.0; 3];
        for (k, s) in c.samples.iter().enumerate() {
            let Some(s) = s else { continue };
            let Some(mag) = &s.mag else { continue };
            let Some((m, a)) = self.to_reference(k, mag, s.acc.as_ref()) else { continue };
            refs[k] = Some(m);
            if let Some(a) = a {
                g = [g[0] + a[0], g[1] + a[1], g[2] + a[2]];
                accs[k] = Some(a);
            }
        }
        let up = unit(&g)?;
        let x = if dot(&[1.0, 0.0, 0.0], &up).abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
        let fwd = unit(&sub(&x, &up.map(|u| u * dot(&x, &up))))?;
        let side = cross(&up, &fwd);
        let tilt = accs.map(|a| a.and_then(|a| unit(&a)).map(|a| dot(&a, &up).clamp(-1.0, 1.0).acos().to_degrees()));
        Some((refs.map(|m| m.map(|m| [dot(&fwd, &m), dot(&side, &m), dot(&up, &m)])), tilt))
    }
}

/// A levelled field turned into the world frame (z up) by the heading,
/// degrees anticlockwise from the world's `x` axis to the levelled `x` axis.
pub fn to_world(levelled: &Vec3, heading_deg: f64) -> Vec3 {
    let (s, c) = heading_deg.to_radians().sin_cos();
    [c * levelled[0] - s * levelled[1], s * levelled[0] + c * levelled[1], levelled[2]]
}

/// Values per row of [`SurveyStream::feed`]: `t_ms, still, still_for_ms`,
/// then `x, y, z` of each of the six sensors' levelled field (µT; NaN when
/// the sensor is absent or not calibrated).
pub const ROW: usize = 3 + 3 * MAX_SENSORS;

/// A rod stream corrected as it arrives: the parser, the cycles and the
/// stillness detection of the calibration engine ([`crate::pose`]), and a
/// [`Correction`].
#[derive(Debug)]
pub struct SurveyStream {
    correction: Correction,
    parser: Parser,
    records: Vec<Record>,
    cycles: CycleBuilder,
    detector: PoseDetector,
    /// Cycles with no "up" (no calibrated accelerometer).
    pub unlevelled: u64,
    /// Each sensor's tilt against the rod's "up" summed over the still
    /// cycles, degrees, and the number of those cycles.
    tilt: [(f64, u64); MAX_SENSORS],
    /// Sensors seen in the stream that the calibration does not correct.
    uncalibrated: [bool; MAX_SENSORS],
}

impl SurveyStream {
    pub fn new(correction: Correction) -> SurveyStream {
        let cfg = crate::EngineConfig::new();
        SurveyStream {
            correction,
            parser: Parser::new(ParserConfig::default()),
            records: Vec::new(),
            cycles: CycleBuilder::new(cfg.cycle_tolerance_ms),
            detector: PoseDetector::new(PoseConfig::default()),
            unlevelled: 0,
            tilt: [(0.0, 0); MAX_SENSORS],
            uncalibrated: [false; MAX_SENSORS],
        }
    }

    /// Feeds bytes; appends one row of [`ROW`] values per complete cycle.
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<f64>) {
        let mut recs = std::mem::take(&mut self.records);
        recs.clear();
        self.parser.feed(bytes, &mut recs);
        self.take(&recs, out);
        self.records = recs;
    }

    /// End of input: the last cycle.
    pub fn finish(&mut self, out: &mut Vec<f64>) {
        let mut recs = std::mem::take(&mut self.records);
        recs.clear();
        self.parser.finish(&mut recs);
        self.take(&recs, out);
        self.records = recs;
        if let Some(c) = self.cycles.flush() {
            self.cycle(&c, out);
        }
    }

    /// The samples of parsed records into cycles, each cycle a row.
    fn take(&mut self, recs: &[Record], out: &mut Vec<f64>) {
        for r in recs {
            if let Record::Sample(s) = r {
                if let Some(c) = self.cycles.push(*s) {
                    self.cycle(&c, out);
                }
            }
        }
    }

    fn cycle(&mut self, c: &Cycle, out: &mut Vec<f64>) {
        // The pose itself is not wanted, only whether the rod is still.
        let _ = self.detector.push(c);
        for (k, s) in c.samples.iter().enumerate() {
            if s.is_some() && !self.correction.has(k) {
                self.uncalibrated[k] = true;
            }
        }
        let Some((fields, tilt)) = self.correction.level_with_tilt(c) else {
            self.unlevelled += 1;
            return;
        };
        let still = self.detector.is_still();
        if still {
            for (acc, t) in self.tilt.iter_mut().zip(tilt) {
                if let Some(t) = t {
                    acc.0 += t;
                    acc.1 += 1;
                }
            }
        }
        out.push(c.t_ms);
        out.push(if still { 1.0 } else { 0.0 });
        out.push(self.detector.still_for_ms());
        for f in fields {
            out.extend(f.unwrap_or([f64::NAN; 3]));
        }
    }

    /// Lines rejected by the parser so far.
    pub fn rejected_lines(&self) -> u64 {
        self.parser.stats().rejected_lines
    }

    /// Each calibrated sensor's mean tilt against the rod's "up" over the
    /// still cycles so far, degrees (see [`Correction::level_with_tilt`]);
    /// `None` for a sensor with no still cycle.
    pub fn mean_tilt_deg(&self) -> [Option<f64>; MAX_SENSORS] {
        self.tilt.map(|(s, n)| (n > 0).then(|| s / n as f64))
    }

    /// Sensors seen in the stream that the calibration does not correct.
    pub fn uncalibrated_sensors(&self) -> Vec<usize> {
        (0..MAX_SENSORS).filter(|&k| self.uncalibrated[k]).collect()
    }

    /// Whether sensor `k` is corrected.
    pub fn calibrated(&self, k: usize) -> bool {
        self.correction.has(k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::tests::simulated;
    use crate::sim::SimConfig;

    /// The simulated rod calibrated by the engine, then its own stream
    /// corrected: in every still cycle all six sensors see one field, whose
    /// magnitude is the calibrated one and whose angle to "up" is the dip.
    #[test]
    fn corrected_sensors_agree_in_the_levelled_frame() {
        let (bytes, e) = simulated(SimConfig::default());
        let report = e.report(0).expect("report");
        let corr = Correction::from_report(&report).expect("correction");
        let mut none = report.clone();
        none.intrinsic.iter_mut().for_each(|i| i.magnetometer = None);
        assert!(Correction::from_report(&none).is_err(), "a report that calibrates no sensor is refused");
        let mut s = SurveyStream::new(corr);
        let mut rows = Vec::new();
        s.feed(&bytes, &mut rows);
        s.finish(&mut rows);
        assert!(rows.len() % ROW == 0 && rows.len() > 100 * ROW);
        let mut still = 0;
        let mut worst: f64 = 0.0;
        for r in rows.chunks_exact(ROW).filter(|r| r[1] == 1.0 && r[2] > 500.0) {
            still += 1;
            let f0 = [r[3], r[4], r[5]];
            for k in 1..MAX_SENSORS {
                let f = [r[3 + 3 * k], r[4 + 3 * k], r[5 + 3 * k]];
                assert!(f.iter().all(|v| v.is_finite()), "sensor {k} missing");
                worst = worst.max(dot(&sub(&f, &f0), &sub(&f, &f0)).sqrt());
            }
        }
        assert!(still > 100, "still cycles: {still}");
        // Noise 0.3 µT per component by default: a few µT at the most.
        assert!(worst < 3.0, "sensors disagree by {worst} µT");
    }

    #[test]
    fn heading_turns_about_the_vertical() {
        let w = to_world(&[1.0, 0.0, 2.0], 90.0);
        assert!((w[0]).abs() < 1e-12 && (w[1] - 1.0).abs() < 1e-12 && w[2] == 2.0);
    }
}

//! The `rodcal.report/1` document (docs/report.md), and its CSV and C
//! header exports. Matrices are row-major and map sensor k's vectors into
//! the reference frame, `x_ref = R x_k` (eq. 1). Units: µT, m/s², deg/s.
//!
//! May import: `protocol` (formats, reject reasons), `solve`.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::protocol::{Format, RejectReason};

/// The schema name and version.
pub const SCHEMA: &str = "rodcal.report/1";

pub type Mat = [[f64; 3]; 3];
pub type Vec3 = [f64; 3];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub schema: String,
    /// "rodcal X.Y.Z".
    pub generator: String,
    pub reference: usize,
    /// Poses used.
    pub poses: usize,
    pub input: InputSummary,
    pub tolerance: Tolerance,
    /// Every sensor except the reference that has data.
    pub sensors: Vec<SensorReport>,
    /// Every sensor with data, the reference included.
    pub intrinsic: Vec<Intrinsic>,
    pub homogeneity: Homogeneity,
    pub warnings: Vec<Warning>,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct InputSummary {
    pub format: Option<Format>,
    pub bytes: u64,
    pub lines: u64,
    pub samples_per_sensor: Vec<u64>,
    pub rejected_lines: u64,
    pub rejected_by_reason: BTreeMap<RejectReason, u64>,
    pub timestamps_synthesized: bool,
    /// When they were: the line rate they were stamped at (`null` while it
    /// is not known yet, and in reports from before it was reported).
    #[serde(default)]
    pub line_rate: Option<LineRate>,
}

/// How the line rate of a stream without times was found (src/engine/timing.rs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RateSource {
    /// From the gyroscope and the magnetometer.
    Magnetometer,
    /// Given by the user (`rodcal solve --rate`).
    Given,
    /// Neither estimate held (too little turning, or an implausible rate):
    /// the parser's default period was kept.
    Assumed,
}

/// The line rate the samples of a stream without times were stamped at.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LineRate {
    pub hz: f64,
    /// Uncertainty of `hz` when estimated: its standard error and a MEMS
    /// gyroscope's scale error (1 %) together.
    pub uncertainty_hz: Option<f64>,
    pub source: RateSource,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tolerance {
    /// Largest accepted `|det R − 1|` (eq. 9).
    pub det: f64,
    /// Largest accepted `‖R'R − I‖_F` (eq. 8).
    pub orthogonality: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorReport {
    pub sensor: usize,
    /// Poses in which both this sensor and the reference have data.
    pub poses_used: usize,
    pub least_squares: LeastSquaresPair,
    /// The recommended rotation, or `null` when no quantity determines it.
    pub rotation: Option<Rotation>,
    pub by_quantity: ByQuantity,
    /// Angles between the per-quantity rotations, degrees, keyed
    /// `"magnetometer_accelerometer"` and the like.
    pub disagreement_deg: BTreeMap<String, f64>,
    /// Set when the sensor's mount moved during the session.
    #[serde(default)]
    pub moved: Option<Moved>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeastSquaresPair {
    pub magnetometer: Option<Eq7Check>,
    pub accelerometer: Option<Eq7Check>,
}

/// The paper's eq. 7 matrix with its checks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Eq7Check {
    /// `null` when `Xk Xk'` is singular (then `singular` is true and `message` says why).
    pub matrix: Option<Mat>,
    pub det: Option<f64>,
    pub orthogonality_error: Option<f64>,
    /// `|det − 1| ≤ tolerance.det` and `orthogonality_error ≤ tolerance.orthogonality`.
    pub pass: bool,
    /// The eq. 9 check alone.
    pub det_pass: bool,
    /// The eq. 8 check alone.
    pub orthogonality_pass: bool,
    pub singular: bool,
    pub message: Option<String>,
    pub polar: Option<PolarReport>,
    /// Eq. 7 again on the intrinsically calibrated vectors.
    pub calibrated: Option<Eq7Calibrated>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Eq7Calibrated {
    pub matrix: Mat,
    pub det: f64,
    pub orthogonality_error: f64,
    pub pass: bool,
    pub det_pass: bool,
    pub orthogonality_pass: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolarReport {
    /// The orthogonal factor (a rotation when `proper`).
    pub rotation: Mat,
    /// The symmetric stretch: gains and non-orthogonality.
    pub stretch: Mat,
    /// Angle of the rotation factor, degrees.
    pub angle_deg: f64,
    pub proper: bool,
}

/// A proper rotation (det +1) with its uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rotation {
    pub matrix: Mat,
    pub det: f64,
    /// Rotation angle, degrees.
    pub angle_deg: f64,
    /// Unit rotation axis, reference frame.
    pub axis: Vec3,
    /// One-sigma RMS angle error, degrees: `√tr P` with `P` the inverse
    /// Fisher information scaled by the residuals.
    pub uncertainty_deg: f64,
    /// Quantities combined into it.
    pub quantities: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ByQuantity {
    pub magnetometer: Option<QuantityRotation>,
    pub accelerometer: Option<QuantityRotation>,
    pub gyroscope: Option<QuantityRotation>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QuantityRotation {
    pub matrix: Mat,
    pub angle_deg: f64,
    pub uncertainty_deg: f64,
    /// RMS residual per component, in the quantity's unit.
    pub residual_rms: f64,
    /// Vector pairs used.
    pub pairs: u64,
    /// How the vectors were prepared: "calibrated", "centred" (offsets
    /// removed by subtracting means; gains not corrected) or "bias_removed".
    pub vectors: String,
    /// Part of the recommended rotation.
    pub used: bool,
    /// Why not, when not used.
    pub dropped_because: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Intrinsic {
    pub sensor: usize,
    pub magnetometer: Option<MagIntrinsic>,
    pub accelerometer: Option<AccIntrinsic>,
    pub gyroscope: Option<GyroIntrinsic>,
}

/// `calibrated = soft_iron · (raw − offset)`, µT.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MagIntrinsic {
    pub offset: Vec3,
    /// Symmetric. A magnetometer's absolute gain is not observable, so every
    /// sensor is scaled to one common field magnitude, `field_ut` (for a
    /// single sensor: det 1, as MotionCal).
    pub soft_iron: Mat,
    /// Field magnitude after calibration: the geometric mean of the sensors'
    /// fitted radii, µT.
    pub field_ut: f64,
    /// "ellipsoid", "diagonal" or "sphere": the richest model the data determine.
    pub model: String,
    pub field_spread_pct: f64,
    pub raw_field_spread_pct: f64,
    pub gaps: u32,
    pub wobble_pct: f64,
    pub fit_error_pct: f64,
    pub outliers: usize,
    /// Points fitted (pose means or voxel-thinned samples).
    pub points: usize,
    /// "motion" when fitted on thinned samples of the whole stream, "poses" otherwise.
    pub source: String,
    pub pass: QualityPass,
    /// The magnetometer's axes against the accelerometer's (`null` when
    /// the poses do not determine it).
    #[serde(default)]
    pub alignment: Option<Alignment>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QualityPass {
    pub gaps: bool,
    pub field_spread: bool,
    pub wobble: bool,
    pub fit_error: bool,
}

/// `calibrated = scale · (raw − bias)`, m/s².
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AccIntrinsic {
    pub bias: Vec3,
    pub scale: Mat,
    pub model: String,
    pub magnitude_spread_pct: f64,
    pub raw_magnitude_spread_pct: f64,
    pub points: usize,
    pub outliers: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GyroIntrinsic {
    /// Mean rate at rest, deg/s.
    pub bias: Vec3,
    pub poses: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Homogeneity {
    /// "homogeneous", "sensor_error", "field_inhomogeneous" or "undetermined".
    pub verdict: String,
    pub message: String,
    pub sensors: Vec<HomogeneitySensor>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HomogeneitySensor {
    pub sensor: usize,
    /// Mean calibrated field magnitude over the poses, µT.
    pub field_ut: f64,
    /// Its spread over the poses (std / mean), %.
    pub field_spread_pct: f64,
    /// The spread a homogeneous field would give through the poses' noise
    /// and the calibration's uncertainty at their directions, %.
    pub expected_field_spread_pct: f64,
    /// Mean inclination of the field (below the horizontal, positive
    /// downwards, as on a geomagnetic chart), degrees.
    pub dip_deg: f64,
    /// Its spread over the poses after allowing for a fixed
    /// magnetometer-to-accelerometer misalignment, degrees.
    pub dip_spread_deg: f64,
    pub expected_dip_spread_deg: f64,
    /// Whether the dip spread was judged (not with fewer poses than
    /// `homogeneity_min_dip_poses`: only the magnitude then).
    #[serde(default = "yes")]
    pub dip_judged: bool,
    pub homogeneous: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Warning {
    /// Stable code (docs/report.md).
    pub code: WarningCode,
    pub sensor: Option<usize>,
    pub quantity: Option<String>,
    /// Plain words: what happened and what to do.
    pub message: String,
    /// `sensor_moved`: the two poses between which the sensor moved.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poses: Option<[usize; 2]>,
    /// `sensor_moved`: by how much, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_deg: Option<f64>,
    /// `units_suspect`: the factor the values are off by (10 for mG, 1000
    /// for nT, 0.01 for G; 1/9.80665 for g, 1000/9.80665 for mg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub factor: Option<f64>,
}

impl Warning {
    /// A warning with only the four common fields.
    pub fn new(code: WarningCode, sensor: Option<usize>, quantity: Option<&str>, message: String) -> Warning {
        Warning { code, sensor, quantity: quantity.map(str::to_string), message, poses: None, angle_deg: None, factor: None }
    }
}

/// Declares [`WarningCode`] with one doc line per code, kept as the
/// code's `doc()` too (docs/report.md's table is checked against it).
macro_rules! warning_codes {
    ($($(#[doc = $doc:literal])* $name:ident = $text:literal,)*) => {
        /// The stable codes of the report's warnings, serialised as their
        /// snake_case names. Each one is a claim about the rod or the data.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "snake_case")]
        pub enum WarningCode {
            $($(#[doc = $doc])* $name,)*
        }

        impl WarningCode {
            /// Every code, in declaration order.
            pub const ALL: &'static [WarningCode] = &[$(WarningCode::$name,)*];

            /// The serialised name.
            pub fn as_str(self) -> &'static str {
                match self {
                    $(WarningCode::$name => $text,)*
                }
            }

            /// The one-line meaning (docs/report.md).
            pub fn doc(self) -> &'static str {
                match self {
                    $(WarningCode::$name => concat!($($doc),*).trim_ascii(),)*
                }
            }
        }
    };
}

warning_codes! {
    /// An eq. 7 matrix's det or R'R deviates beyond the tolerance; the message says why (sensor error with the offset and gain figures, an inhomogeneous field, or too few directions).
    NotOrthogonal = "not_orthogonal",
    /// Xk Xk' of eq. 7 cannot be inverted.
    Eq7Singular = "eq7_singular",
    /// (with `quantity`) That quantity's directions barely vary over the poses; it cannot fix a rotation, and is left out if another quantity can.
    PoorExcitation = "poor_excitation",
    /// (with `quantity`) The poses do not determine that sensor's offsets and gains.
    IntrinsicUnidentified = "intrinsic_unidentified",
    /// Only a simpler model (per-axis gains or offset only) is determined.
    IntrinsicPartial = "intrinsic_partial",
    /// The rotation rests on vectors whose gains could not be calibrated (offsets removed by centring); gain errors can turn it by up to a degree or two, and the uncertainty includes what the residuals show.
    UncalibratedRotation = "uncalibrated_rotation",
    /// (with `sensor`) After its own calibration and alignment, the sensor's field magnitude or its angle to gravity varies between poses beyond the noise: iron near the rod. Its magnetometer is left out of the rotations.
    FieldInhomogeneous = "field_inhomogeneous",
    /// Fewer poses than recommended (13, as in the paper).
    TooFewPoses = "too_few_poses",
    /// The per-quantity rotations of a sensor differ by more than max(1°, 3 × their combined uncertainty); also for a pair of published matrices whose polar rotations differ.
    SensorDisagreement = "sensor_disagreement",
    /// (with `quantity`) A sensor sends only zeros or one constant value.
    SensorDead = "sensor_dead",
    /// A sensor sent nothing while higher-numbered ones did, or is missing from some poses.
    SensorMissing = "sensor_missing",
    /// A recommended rotation's uncertainty exceeds 5°: not yet usable.
    UncertainRotation = "uncertain_rotation",
    /// (with `quantity`) A sensor sits at its full-scale value: saturated. It is left out.
    SensorSaturated = "sensor_saturated",
    /// Magnetometer points of the motion far beyond the noise off the fitted ellipsoid (a magnet or tool passing by, or iron close to the rod's path) were left out.
    Outliers = "outliers",
    /// Nothing determines that sensor's rotation yet.
    NoRotation = "no_rotation",
    /// A magnetometer's axes are labelled in another convention than its accelerometer's (a signed permutation, e.g. an MPU-9250's AK8963); the alignment corrects it. With `sensor`, or without when all sensors share it.
    AxisConvention = "axis_convention",
    /// (with `quantity`, and `sensor` where not all share it) The values are far from any plausible Earth field or gravity in the protocol's units (µT, m/s²) but plausible after the `factor` (mG, G, nT; g, mg); or a gyroscope's rates are not the rates at which the field turned in it, but are after the `factor` of a known unit (raw counts, rad/s), or, integrated between held poses in that unit, turn gravity where the accelerometer finds it (the pose detector's test, which then judges stillness in that unit), or add up between poses to less than the turn its accelerometer and magnetometer show, as rad/s do. Calibrated anyway in the units received.
    UnitsSuspect = "units_suspect",
    /// (with `sensor`, `poses`, `angle_deg`) The sensor's rotation against the reference changed in a step between two poses (in the poses' vectors and in the gyroscopes' turns between poses): its mount moved. When every other sensor's rotation turned alike from one pose on (one turn of all their data fits better than any one sensor's own), the reference moved, and it alone is named. The rotations given are those of the latest mounting.
    SensorMoved = "sensor_moved",
    /// Most lines were rejected: the baud rate or the firmware's format is wrong.
    InputRejected = "input_rejected",
    /// A pose captured on demand was taken while the rod moved.
    PoseNotStill = "pose_not_still",
    /// More than 500 poses were found; the rest were counted, not kept.
    PoseLimit = "pose_limit",
    /// The lines carry no time (MotionCal's) and the rod's turns did not fix the line rate: read at the assumed rate, so holds' and turns' lengths are right only if the sketch prints at that rate.
    RateAssumed = "rate_assumed",
}

/// Compares with the serialised name (`code == "outliers"`).
impl PartialEq<&str> for WarningCode {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

impl PartialEq<str> for WarningCode {
    fn eq(&self, other: &str) -> bool {
        self.as_str() == other
    }
}

impl std::fmt::Display for WarningCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// `intrinsic[].magnetometer.alignment`: the magnetometer's axes against
/// its own accelerometer's, `x_acc = matrix · x_mag` (Kok & Schön 2016,
/// the inclination constraint: the angle between gravity and the field is
/// the same in every pose of a homogeneous field).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    /// Orthogonal, row-major; maps magnetometer axes to accelerometer axes.
    pub matrix: Mat,
    /// Angle of the turn away from the identity (of `matrix · P⁻¹` for the
    /// convention `P` when there is one), degrees.
    pub angle_deg: f64,
    /// One-sigma RMS angle error, degrees.
    pub uncertainty_deg: f64,
    /// false for a reflection (det −1).
    pub proper: bool,
    /// The nearest signed permutation of the axes when it is not the
    /// identity, in words ("x and y swapped, z reversed").
    pub convention: Option<String>,
    /// Whether the magnetometer vectors were put into the accelerometer
    /// frame with it (false when it is too uncertain to improve on the identity).
    pub applied: bool,
    /// RMS residual of the field-to-gravity angle over the poses, degrees.
    pub residual_deg: f64,
    /// Poses it rests on.
    pub poses: usize,
    /// Windows of the gyroscope's turning (200 ms each, `dm/dt = −ω × m`)
    /// that took part beside the poses; 0 when the poses alone made it.
    pub gyro_windows: u64,
    /// The gyroscope's rate over the rate at which the field turned, at
    /// this map (1 when their units and sense agree); absent without turning.
    pub gyro_rate_ratio: Option<f64>,
}

/// `sensors[].moved`: the sensor's mount turned during the session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Moved {
    /// The last pose of the first mounting and the first of the latest (0-based).
    pub between_poses: [usize; 2],
    /// Angle between the two mountings' rotations, degrees.
    pub angle_deg: f64,
    /// The rotation of the first mounting (`rotation` is the latest's).
    pub rotation_before: Mat,
    /// Poses of the latest mounting that `rotation` rests on.
    pub poses_after: usize,
}

fn yes() -> bool {
    true
}

/// Compact JSON text (as `serde_json::to_string` writes it: no whitespace
/// outside strings) re-indented byte for byte as `serde_json::to_string_pretty`
/// would have written the same value: two spaces per level, `": "` after a key,
/// `[]` and `{}` for empty ones. The wasm module then carries one JSON
/// serializer for the report instead of two (the pretty one was 16 KiB).
pub fn pretty_json(compact: &str) -> String {
    let b = compact.as_bytes();
    let mut out = String::with_capacity(compact.len() + compact.len() / 2);
    let mut depth = 0usize;
    let newline = |out: &mut String, depth: usize| {
        out.push('\n');
        for _ in 0..depth {
            out.push_str("  ");
        }
    };
    // Bytes from `run` on are copied as they are; only ASCII structure is
    // rewritten, so every slice boundary is a char boundary.
    let mut run = 0;
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        match c {
            b'"' => {
                // Skip the string, escapes included.
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    i += if b[i] == b'\\' { 2 } else { 1 };
                }
                i += 1;
                continue;
            }
            b'{' | b'[' | b'}' | b']' | b',' | b':' => {}
            _ => {
                i += 1;
                continue;
            }
        }
        out.push_str(&compact[run..i]);
        match c {
            b'{' | b'[' if matches!(b.get(i + 1), Some(b'}' | b']')) => {
                out.push_str(&compact[i..i + 2]);
                i += 1;
            }
            b'{' | b'[' => {
                out.push(c as char);
                depth += 1;
                newline(&mut out, depth);
            }
            b'}' | b']' => {
                depth = depth.saturating_sub(1);
                newline(&mut out, depth);
                out.push(c as char);
            }
            b',' => {
                out.push(',');
                newline(&mut out, depth);
            }
            _ => out.push_str(": "),
        }
        i += 1;
        run = i;
    }
    out.push_str(&compact[run.min(compact.len())..]);
    out
}

impl Report {
    /// Pretty JSON text: what serde_json's pretty printer writes, made by
    /// re-indenting the compact text (see [`pretty_json`]).
    pub fn to_json(&self) -> String {
        match serde_json::to_string(self) {
            Ok(compact) => pretty_json(&compact),
            Err(e) => format!("{{\"error\": \"{e}\"}}"),
        }
    }

    /// The rotations, intrinsic calibrations and checks as CSV, one row per
    /// sensor and item.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("sensor,item,r00,r01,r02,r10,r11,r12,r20,r21,r22,det,angle_deg,uncertainty_deg,pass\n");
        let row = |s: &mut String, sensor: usize, item: &str, m: &Mat, det: f64, ang: Option<f64>, unc: Option<f64>, pass: Option<bool>| {
            let _ = write!(s, "{sensor},{item}");
            for r in m {
                for v in r {
                    let _ = write!(s, ",{v:.9}");
                }
            }
            let opt = |v: Option<f64>| v.map(|v| format!("{v:.6}")).unwrap_or_default();
            let _ = writeln!(s, ",{det:.9},{},{},{}", opt(ang), opt(unc), pass.map(|p| p.to_string()).unwrap_or_default());
        };
        for sr in &self.sensors {
            if let Some(r) = &sr.rotation {
                row(&mut s, sr.sensor, "rotation", &r.matrix, r.det, Some(r.angle_deg), Some(r.uncertainty_deg), None);
            }
            for (name, c) in [("eq7_magnetometer", &sr.least_squares.magnetometer), ("eq7_accelerometer", &sr.least_squares.accelerometer)] {
                if let Some(Eq7Check { matrix: Some(m), det: Some(d), pass, .. }) = c {
                    row(&mut s, sr.sensor, name, m, *d, None, None, Some(*pass));
                }
            }
        }
        for i in &self.intrinsic {
            if let Some(m) = &i.magnetometer {
                let det = crate::solve::from_rows(&m.soft_iron).determinant();
                row(&mut s, i.sensor, "mag_soft_iron", &m.soft_iron, det, None, None, None);
                let _ = writeln!(s, "{},mag_offset_ut,{:.6},{:.6},{:.6},,,,,,,,,,", i.sensor, m.offset[0], m.offset[1], m.offset[2]);
            }
            if let Some(a) = &i.accelerometer {
                let det = crate::solve::from_rows(&a.scale).determinant();
                row(&mut s, i.sensor, "acc_scale", &a.scale, det, None, None, None);
                let _ = writeln!(s, "{},acc_bias,{:.6},{:.6},{:.6},,,,,,,,,,", i.sensor, a.bias[0], a.bias[1], a.bias[2]);
            }
            if let Some(g) = &i.gyroscope {
                let _ = writeln!(s, "{},gyro_bias_dps,{:.6},{:.6},{:.6},,,,,,,,,,", i.sensor, g.bias[0], g.bias[1], g.bias[2]);
            }
        }
        s
    }

    /// A C header for the rod's firmware: per sensor the rotation into the
    /// reference frame and the intrinsic calibration, applied as
    /// `v = R · (S · (raw − o))`. Sensors without a value get the identity / zero
    /// and a `valid` flag of 0.
    pub fn to_c_header(&self) -> String {
        let n = crate::MAX_SENSORS;
        let mut rot = vec![None; n];
        for sr in &self.sensors {
            if let Some(r) = &sr.rotation {
                rot[sr.sensor] = Some(r.matrix);
            }
        }
        if self.reference < n {
            rot[self.reference] = Some([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        }
        let mut mag_o = vec![None; n];
        let mut mag_s = vec![None; n];
        let mut acc_b = vec![None; n];
        let mut acc_s = vec![None; n];
        let mut gyr_b = vec![None; n];
        for i in &self.intrinsic {
            if i.sensor >= n {
                continue;
            }
            if let Some(m) = &i.magnetometer {
                mag_o[i.sensor] = Some(m.offset);
                mag_s[i.sensor] = Some(m.soft_iron);
            }
            if let Some(a) = &i.accelerometer {
                acc_b[i.sensor] = Some(a.bias);
                acc_s[i.sensor] = Some(a.scale);
            }
            if let Some(g) = &i.gyroscope {
                gyr_b[i.sensor] = Some(g.bias);
            }
        }
        let ident = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let mut s = String::new();
        let _ = writeln!(s, "/* Calibration of the measuring rod, written by {}.", self.generator);
        let _ = writeln!(s, " * Reference sensor {}; {} poses. Units: uT, m/s^2, deg/s.", self.reference, self.poses);
        let _ = writeln!(s, " * Apply per sensor k: v_ref = R[k] * (S[k] * (raw - o[k])).");
        let _ = writeln!(s, " * A *_valid entry of 0 means the data did not determine that value (identity / zero given). */");
        let _ = writeln!(s, "#ifndef RODCAL_CALIBRATION_H\n#define RODCAL_CALIBRATION_H\n");
        let _ = writeln!(s, "#define RODCAL_SENSORS {n}");
        let _ = writeln!(s, "#define RODCAL_REFERENCE {}\n", self.reference);
        let mats = |s: &mut String, name: &str, v: &[Option<Mat>], def: &Mat| {
            let _ = writeln!(s, "static const float {name}[RODCAL_SENSORS][3][3] = {{");
            for (k, m) in v.iter().enumerate() {
                let m = m.as_ref().unwrap_or(def);
                let _ = writeln!(
                    s,
                    "    {{{{{:.7}f, {:.7}f, {:.7}f}}, {{{:.7}f, {:.7}f, {:.7}f}}, {{{:.7}f, {:.7}f, {:.7}f}}}}, /* sensor {k} */",
                    m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2]
                );
            }
            let _ = writeln!(s, "}};");
            let flags: Vec<&str> = v.iter().map(|m| if m.is_some() { "1" } else { "0" }).collect();
            let _ = writeln!(s, "static const unsigned char {name}_valid[RODCAL_SENSORS] = {{{}}};\n", flags.join(", "));
        };
        let vecs = |s: &mut String, name: &str, v: &[Option<Vec3>]| {
            let _ = writeln!(s, "static const float {name}[RODCAL_SENSORS][3] = {{");
            for (k, x) in v.iter().enumerate() {
                let x = x.unwrap_or([0.0; 3]);
                let _ = writeln!(s, "    {{{:.6}f, {:.6}f, {:.6}f}}, /* sensor {k} */", x[0], x[1], x[2]);
            }
            let _ = writeln!(s, "}};");
            let flags: Vec<&str> = v.iter().map(|m| if m.is_some() { "1" } else { "0" }).collect();
            let _ = writeln!(s, "static const unsigned char {name}_valid[RODCAL_SENSORS] = {{{}}};\n", flags.join(", "));
        };
        let _ = writeln!(s, "/* x_ref = R x_k (eq. 1 of the rod paper), row-major. */");
        mats(&mut s, "rodcal_rotation", &rot, &ident);
        let _ = writeln!(s, "/* Magnetometer hard-iron offset (uT) and soft-iron matrix (det 1), as MotionCal: cal = S (raw - o). */");
        vecs(&mut s, "rodcal_mag_offset", &mag_o);
        mats(&mut s, "rodcal_mag_soft_iron", &mag_s, &ident);
        let _ = writeln!(s, "/* Accelerometer bias (m/s^2) and scale: cal = S (raw - b). */");
        vecs(&mut s, "rodcal_acc_bias", &acc_b);
        mats(&mut s, "rodcal_acc_scale", &acc_s, &ident);
        let _ = writeln!(s, "/* Gyroscope bias (deg/s): cal = raw - b. */");
        vecs(&mut s, "rodcal_gyro_bias", &gyr_b);
        let _ = writeln!(s, "#endif /* RODCAL_CALIBRATION_H */");
        s
    }

    /// The single-IMU calibration as MotionCal shows it: hard-iron offsets
    /// in µT and the 3×3 soft-iron matrix, plus the accelerometer and
    /// gyroscope figures, as plain text.
    pub fn to_motioncal_text(&self, sensor: usize) -> String {
        let mut s = String::new();
        let Some(i) = self.intrinsic.iter().find(|i| i.sensor == sensor) else {
            return format!("No intrinsic calibration for sensor {sensor}.\n");
        };
        match &i.magnetometer {
            Some(m) => {
                let _ = writeln!(s, "Magnetic offset (uT):  {:.2}  {:.2}  {:.2}", m.offset[0], m.offset[1], m.offset[2]);
                let _ = writeln!(s, "Magnetic mapping (soft iron):");
                for r in &m.soft_iron {
                    let _ = writeln!(s, "  {:+.4}  {:+.4}  {:+.4}", r[0], r[1], r[2]);
                }
                let _ = writeln!(s, "Magnetic field: {:.2} uT", m.field_ut);
                let _ = writeln!(
                    s,
                    "Gaps {:.1}%  Variance {:.2}%  Wobble {:.2}%  Fit error {:.2}%",
                    m.gaps as f64, m.field_spread_pct, m.wobble_pct, m.fit_error_pct
                );
            }
            None => s.push_str("Magnetometer: not determined by the data.\n"),
        }
        match &i.accelerometer {
            Some(a) => {
                let _ = writeln!(s, "Accelerometer bias (m/s^2):  {:.4}  {:.4}  {:.4}", a.bias[0], a.bias[1], a.bias[2]);
                let _ = writeln!(s, "Accelerometer scale:");
                for r in &a.scale {
                    let _ = writeln!(s, "  {:+.5}  {:+.5}  {:+.5}", r[0], r[1], r[2]);
                }
            }
            None => s.push_str("Accelerometer: not determined by the data.\n"),
        }
        if let Some(g) = &i.gyroscope {
            let _ = writeln!(s, "Gyroscope bias (deg/s):  {:.3}  {:.3}  {:.3}", g.bias[0], g.bias[1], g.bias[2]);
        }
        s
    }
}

/// Human-readable rendering for `rodcal solve` (the default output).
#[cfg(test)]
mod tests {
    use super::*;

    /// docs/report.md's table of warning codes is the enum, line for line.
    #[test]
    fn the_warning_table_is_the_enum() {
        let mut t = String::from("\n| code | when |\n| --- | --- |\n");
        for c in WarningCode::ALL {
            t += &format!("| `{}` | {} |\n", c.as_str(), c.doc());
            // The serialised name is the name the table gives.
            assert_eq!(serde_json::to_string(c).expect("json"), format!("\"{}\"", c.as_str()));
            assert!(!c.doc().is_empty());
        }
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/report.md");
        let doc = std::fs::read_to_string(path).expect("docs/report.md");
        let (b, e) = ("<!-- warning-codes:begin -->", "<!-- warning-codes:end -->");
        let (Some(i), Some(j)) = (doc.find(b), doc.find(e)) else { panic!("docs/report.md lacks the markers") };
        if std::env::var_os("UPDATE_DOCS").is_some() {
            std::fs::write(path, format!("{}{b}{t}{}", &doc[..i], &doc[j..])).expect("write");
        } else {
            assert_eq!(&doc[i + b.len()..j], t, "docs/report.md's warning table is out of date: UPDATE_DOCS=1 cargo test --lib the_warning_table");
        }
    }
    use proptest::prelude::*;
    use serde_json::Value;

    fn report_of(cfg: crate::sim::SimConfig) -> Report {
        crate::engine::tests::simulated(cfg).1.report(0).expect("report")
    }

    #[test]
    fn to_json_is_serde_json_pretty() {
        // A rod with iron near it (warnings, µ and ° in the messages), and
        // one sensor: the report's objects, arrays, nulls and empty lists.
        let iron = serde_json::from_str(r#"{"iron": true, "poses": 8, "seed": 7}"#).expect("config");
        let one = serde_json::from_str(r#"{"sensors": 1, "poses": 4, "seed": 3}"#).expect("config");
        for cfg in [iron, one] {
            let r = report_of(cfg);
            let want = serde_json::to_string_pretty(&r).expect("json");
            assert_eq!(r.to_json(), want);
            assert!(want.contains("[]") || want.contains("null"));
        }
    }

    /// Any JSON value: nested, with empty arrays and objects, and strings
    /// full of what the re-indenter must not touch (quotes, backslashes,
    /// structural characters, control characters, non-ASCII).
    fn json_value() -> impl Strategy<Value = Value> {
        let leaf = prop_oneof![
            Just(Value::Null),
            any::<bool>().prop_map(Value::Bool),
            any::<f64>().prop_filter("finite", |f| f.is_finite()).prop_map(|f| serde_json::json!(f)),
            any::<i64>().prop_map(|i| serde_json::json!(i)),
            "[\"\\\\{}\\[\\],: a-zµ°\\x00-\\x1f\u{2028}]{0,12}".prop_map(Value::String),
        ];
        leaf.prop_recursive(5, 64, 6, |inner| {
            prop_oneof![
                proptest::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
                proptest::collection::vec(("[\"\\\\{}:, a-z]{0,6}", inner), 0..6)
                    .prop_map(|kv| Value::Object(kv.into_iter().collect())),
            ]
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        #[test]
        fn pretty_json_matches_serde_json(v in json_value()) {
            let compact = serde_json::to_string(&v).expect("json");
            prop_assert_eq!(pretty_json(&compact), serde_json::to_string_pretty(&v).expect("json"));
        }
    }
}

//! The virtual rod: a seeded simulation of the rod of MEMS sensors, used by
//! the tests (which check that the calibration recovers the truth), by
//! `rodcal simulate`, by the benchmarks and by the page's "demo rod".
//!
//! See docs/simulator.md for the model, the options and the formats. In short:
//!
//! - Frames: world ENU (x east, y north, z up, metres). Rod frame: z along the
//!   rod from its bottom end upward; the rod's pose is `Q` (rod → world), the
//!   home pose (vertical) is `Q = I`. The rod turns about a pivot on its axis at
//!   `pivot_height_m` that stays at [`PIVOT_WORLD_M`].
//! - Sensor `k` sits on the axis at `heights_m[k]`, mounted with `M_k`
//!   (sensor → rod): a rod-frame vector `v` reads `M_kᵀ v` in sensor `k`.
//!   So the truth is `R_k = M_refᵀ M_k` with `x_ref = R_k x_k`.
//! - Magnetometer `G_k M_kᵀ Qᵀ B(p_k) + o_k`, accelerometer
//!   `A_k M_kᵀ Qᵀ f + b_k` (specific force `f = (0,0,g) + kinematic
//!   acceleration`), gyroscope `(1 + s_k) ⊙ M_kᵀ ω_rod + bias_k`, each plus
//!   white Gaussian noise.
//!
//! Everything is a pure function of the seed and the cycle index (a
//! counter-based noise generator), so a stream can be generated in any chunks,
//! in bounded memory, and gives the same bytes on every platform: the PRNG is
//! SplitMix64 and the few transcendental functions are computed here with
//! IEEE basic operations only ([`dmath`]), not with the platform's libm.

use std::fmt;
use std::io::Write as _;

use serde::de::{self, Deserializer, MapAccess, Visitor};
use serde::{Deserialize, Serialize};

use crate::error::{Error, ErrorKind, Result};
use crate::protocol::{Sample, V1_HEADER};
use crate::MAX_SENSORS;

/// Standard gravity, m/s² (the crate's one constant).
pub use crate::STANDARD_GRAVITY;
/// Default sensor heights above the rod's bottom end, m (denser near the floor).
pub const DEFAULT_HEIGHTS_M: [f64; MAX_SENSORS] = [0.05, 0.15, 0.30, 0.55, 1.05, 1.90];
/// Default Earth field, µT ENU: about 49 µT, inclination 66° (central Europe).
pub const DEFAULT_FIELD_UT: [f64; 3] = [1.5, 20.0, -44.5];
/// Where the pivot of the rod stays in the world, m ENU.
pub const PIVOT_WORLD_M: [f64; 3] = [0.0, 0.0, 1.0];
/// The longest rod, m.
pub const MAX_ROD_LENGTH_M: f64 = 1.97;
/// The MotionCal `Raw:` scales the simulator writes with: the parser's own.
pub use crate::protocol::{MOTIONCAL_ACC_LSB_PER_G, MOTIONCAL_GYRO_LSB_PER_DPS, MOTIONCAL_MAG_LSB_PER_UT};
/// Sweep: rate of the turn about the vertical (azimuth of the rod axis), deg/s.
pub const SWEEP_AZIMUTH_RATE_DPS: f64 = 10.0;
/// Sweep: rate of the turn of the rod about its own axis, deg/s.
pub const SWEEP_SPIN_RATE_DPS: f64 = 30.0;
/// Sweep: how long each start and stop of the sweep ramps the speed, s.
pub const SWEEP_RAMP_S: f64 = 1.0;
/// The smallest distance between the iron object and the sphere a sensor can
/// reach, m (closer, the dipole field diverges).
pub const MIN_IRON_DISTANCE_M: f64 = 0.02;

// ---------------------------------------------------------------------------
// Configuration

/// The motion of the virtual rod.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Motion {
    /// Static poses whose gravity directions (in the rod frame) cover the
    /// sphere evenly, each with a random turn about the vertical.
    #[default]
    Random,
    /// The rod stays vertical and only turns about the vertical.
    YawOnly,
    /// A slow continuous rotation through all directions with short holds.
    Sweep,
}

/// The output format of the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimFormat {
    /// Protocol v1 long form: one line per sample of one sensor.
    #[default]
    Long,
    /// Protocol v1 wide form: one line per cycle with all sensors.
    Wide,
    /// PJRC MotionCal `Raw:` lines of sensor 0, integer counts.
    MotioncalRaw,
}

/// How a magnetometer's axes are labelled against its accelerometer's, in
/// one IMU package.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MagAxes {
    /// The same axes (as most 9-axis chips with one die).
    #[default]
    Same,
    /// As the AK8963 in an MPU-9250 (the MPU-9250 product specification's
    /// axis figure): the magnetometer's x is the accelerometer's y, its y the
    /// accelerometer's x, its z the accelerometer's −z. Two sign changes of
    /// orientation cancel: this map is proper (det +1), a 180° turn about
    /// the x = y diagonal.
    Mpu9250,
    /// The magnetometer's x reversed against the accelerometer's: a
    /// left-handed (improper, det −1) magnetometer, to test reflections.
    MirroredX,
}

impl MagAxes {
    /// `C` with `x_acc = C x_mag` (a signed permutation).
    pub fn to_acc(self) -> [[f64; 3]; 3] {
        match self {
            MagAxes::Same => IDENTITY3,
            MagAxes::Mpu9250 => [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]],
            MagAxes::MirroredX => [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        }
    }
}

/// The unit the firmware sends the magnetometer in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum MagUnits {
    /// Microtesla (the protocol's unit).
    #[default]
    #[serde(rename = "uT")]
    MicroTesla,
    /// Milligauss: 10 per µT.
    #[serde(rename = "mG")]
    MilliGauss,
    /// Gauss: 0.01 per µT.
    #[serde(rename = "G")]
    Gauss,
    /// Nanotesla: 1000 per µT.
    #[serde(rename = "nT")]
    NanoTesla,
}

impl MagUnits {
    /// Units per µT.
    pub fn per_ut(self) -> f64 {
        match self {
            MagUnits::MicroTesla => 1.0,
            MagUnits::MilliGauss => 10.0,
            MagUnits::Gauss => 0.01,
            MagUnits::NanoTesla => 1000.0,
        }
    }
}

/// The unit the firmware sends the accelerometer in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum AccUnits {
    /// m/s² (the protocol's unit).
    #[default]
    #[serde(rename = "m/s2")]
    MetresPerSecond2,
    /// Standard gravities.
    #[serde(rename = "g")]
    G,
    /// Thousandths of a standard gravity.
    #[serde(rename = "mg")]
    MilliG,
}

impl AccUnits {
    /// Units per m/s².
    pub fn per_ms2(self) -> f64 {
        match self {
            AccUnits::MetresPerSecond2 => 1.0,
            AccUnits::G => 1.0 / STANDARD_GRAVITY,
            AccUnits::MilliG => 1000.0 / STANDARD_GRAVITY,
        }
    }
}

/// A sensor whose mount turns on the rod during the session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlipConfig {
    /// The sensor that moves.
    pub sensor: usize,
    /// It moves during the move that follows this hold (0-based), so holds
    /// `0..=after_pose` see the first mounting and the later ones the second.
    pub after_pose: usize,
    /// By how much it turns, degrees (about a seeded random axis).
    pub angle_deg: f64,
}

/// A magnet carried past one sensor: a field added at that sensor alone
/// (fixed in the world) for a while.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MagnetPass {
    pub sensor: usize,
    /// When it starts, s of stream time.
    pub start_s: f64,
    /// How long it stays, s.
    pub duration_s: f64,
    /// The field it adds, µT ENU.
    pub field_ut: [f64; 3],
}

/// One quantity of one sensor, for the dead and saturated faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultAt {
    pub sensor: usize,
    /// "magnetometer", "accelerometer" or "gyroscope".
    pub quantity: SimQuantity,
}

/// A quantity of a sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimQuantity {
    Magnetometer,
    Accelerometer,
    Gyroscope,
}

/// Full scale of a saturated reading, per axis: 4912 µT (AK8963), 16 g,
/// 2000 deg/s (MPU-9250 at its widest ranges).
pub const SATURATION: [f64; 3] = [4912.0, 16.0 * STANDARD_GRAVITY, 2000.0];

/// An iron object (a magnetic dipole) fixed in the world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IronConfig {
    /// Position, m ENU.
    pub position_m: [f64; 3],
    /// Magnetic moment, A·m² ENU.
    pub moment_am2: [f64; 3],
}

impl Default for IronConfig {
    /// 1.5 A·m² along the default Earth field (induced magnetisation), near the
    /// rod bottom at (0.25, 0, 0.15) m.
    fn default() -> Self {
        let f = DEFAULT_FIELD_UT;
        let n = norm(f);
        IronConfig { position_m: [0.25, 0.0, 0.15], moment_am2: scale(f, 1.5 / n) }
    }
}

/// The virtual rod's settings. Every field has a default ([`Default`]);
/// unknown fields are rejected when deserializing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Seed of everything random (mounting, intrinsic errors, poses, noise).
    pub seed: u64,
    /// Number of sensors, `1..=MAX_SENSORS`.
    pub sensors: usize,
    /// Height of each sensor above the rod's bottom end, m; the first
    /// `sensors` are used.
    pub heights_m: Vec<f64>,
    /// Largest mounting misalignment, degrees.
    pub misalignment_deg: f64,
    /// Smallest mounting misalignment, degrees.
    pub misalignment_min_deg: f64,
    /// A sensor mounted with an extra 90° turn about the rod axis.
    pub turned_sensor: Option<usize>,
    /// Hard-iron offset, each component uniform in ±this, µT.
    pub hard_iron_ut: f64,
    /// Soft-iron/gain error: symmetric `I + E`, diagonal in ±this,
    /// off-diagonal in ±this/2.
    pub gain_error: f64,
    /// Magnetometer noise, µT per axis (1 σ).
    pub mag_noise_ut: f64,
    /// Accelerometer bias, each component uniform in ±this, m/s².
    pub acc_bias: f64,
    /// Accelerometer scale error: symmetric `I + E` as for `gain_error`.
    pub acc_scale_error: f64,
    /// Accelerometer noise, m/s² per axis (1 σ).
    pub acc_noise: f64,
    /// Gyroscope bias, each component uniform in ±this, deg/s.
    pub gyro_bias_dps: f64,
    /// Gyroscope per-axis scale error, uniform in ±this.
    pub gyro_scale_error: f64,
    /// Gyroscope noise, deg/s per axis (1 σ).
    pub gyro_noise_dps: f64,
    /// Earth field, µT ENU.
    pub field_ut: [f64; 3],
    /// An iron object making the field inhomogeneous. Deserializes from an
    /// object, from `true` (the [`IronConfig::default`] object), `false` or `null`.
    #[serde(deserialize_with = "deserialize_iron")]
    pub iron: Option<IronConfig>,
    /// Number of static poses (holds).
    pub poses: usize,
    /// Duration of each hold, s.
    pub hold_s: f64,
    /// Duration of each move between holds (`random`, `yaw_only`), s.
    pub move_s: f64,
    /// Total duration of the motion of a `sweep`, s.
    pub sweep_s: f64,
    /// Cycles per second; each cycle has one sample of every sensor.
    pub rate_hz: f64,
    /// The motion.
    pub motion: Motion,
    /// The output format.
    pub format: SimFormat,
    /// No gyroscope (hobby sketches without one): the long and wide forms
    /// leave the gyroscope fields empty (absent), MotionCal lines write zeros.
    pub no_gyro: bool,
    /// Height of the pivot above the rod's bottom end, m.
    pub pivot_height_m: f64,
    /// Rod length, m (at most [`MAX_ROD_LENGTH_M`]).
    pub rod_length_m: f64,
    // Faults of real IMUs (docs/simulator.md, "Faults"); each default is no fault.
    /// Each magnetometer's axes are turned against its accelerometer's by a
    /// rotation of its own (seeded axis, angle uniform in 0.5..=1 × this),
    /// degrees; real boards: about 1–2.5°.
    pub mag_alignment_deg: f64,
    /// Every magnetometer's axis convention against its accelerometer's.
    pub mag_axes: MagAxes,
    /// The unit the long and wide formats write the magnetometer in.
    pub mag_units: MagUnits,
    /// The unit the long and wide formats write the accelerometer in.
    pub acc_units: AccUnits,
    /// A sensor whose mount turns during the session.
    pub slip: Option<SlipConfig>,
    /// A quantity of a sensor that sends only zeros.
    pub dead: Option<FaultAt>,
    /// A quantity of a sensor pinned at its full scale ([`SATURATION`]) by a
    /// strong magnet or a wrong range setting.
    pub saturated: Option<FaultAt>,
    /// A magnet carried past one sensor.
    pub magnet_pass: Option<MagnetPass>,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 1,
            sensors: MAX_SENSORS,
            heights_m: DEFAULT_HEIGHTS_M.to_vec(),
            misalignment_deg: 5.0,
            misalignment_min_deg: 0.0,
            turned_sensor: None,
            hard_iron_ut: 15.0,
            gain_error: 0.03,
            mag_noise_ut: 0.3,
            acc_bias: 0.2,
            acc_scale_error: 0.01,
            acc_noise: 0.02,
            gyro_bias_dps: 1.0,
            gyro_scale_error: 0.01,
            gyro_noise_dps: 0.05,
            field_ut: DEFAULT_FIELD_UT,
            iron: None,
            poses: 12,
            hold_s: 3.0,
            move_s: 3.0,
            sweep_s: 180.0,
            rate_hz: 100.0,
            motion: Motion::Random,
            format: SimFormat::Long,
            no_gyro: false,
            pivot_height_m: 0.985,
            rod_length_m: MAX_ROD_LENGTH_M,
            mag_alignment_deg: 0.0,
            mag_axes: MagAxes::Same,
            mag_units: MagUnits::MicroTesla,
            acc_units: AccUnits::MetresPerSecond2,
            slip: None,
            dead: None,
            saturated: None,
            magnet_pass: None,
        }
    }
}

fn deserialize_iron<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Option<IronConfig>, D::Error> {
    struct IronVisitor;
    impl<'de> Visitor<'de> for IronVisitor {
        type Value = Option<IronConfig>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("true, false, null or an object {position_m, moment_am2}")
        }
        fn visit_bool<E: de::Error>(self, v: bool) -> std::result::Result<Self::Value, E> {
            Ok(v.then(IronConfig::default))
        }
        fn visit_unit<E: de::Error>(self) -> std::result::Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_none<E: de::Error>(self) -> std::result::Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_some<D2: Deserializer<'de>>(self, d: D2) -> std::result::Result<Self::Value, D2::Error> {
            d.deserialize_any(IronVisitor)
        }
        fn visit_map<A: MapAccess<'de>>(self, map: A) -> std::result::Result<Self::Value, A::Error> {
            IronConfig::deserialize(de::value::MapAccessDeserializer::new(map)).map(Some)
        }
    }
    d.deserialize_any(IronVisitor)
}

fn bad(msg: String) -> Error {
    Error::new(ErrorKind::BadConfig, msg)
}

fn check_range(name: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<()> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(bad(format!("{name} must be within {lo}..={hi} {unit}, got {v}")))
    }
}

fn check_below(name: &str, v: f64, hi: f64) -> Result<()> {
    if (0.0..hi).contains(&v) {
        Ok(())
    } else {
        Err(bad(format!("{name} must be at least 0 and below {hi}, got {v}")))
    }
}

impl SimConfig {
    /// Checks every value against its documented range.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_SENSORS).contains(&self.sensors) {
            return Err(bad(format!("sensors must be 1..={MAX_SENSORS}, got {}", self.sensors)));
        }
        if !(self.rod_length_m > 0.0 && self.rod_length_m <= MAX_ROD_LENGTH_M) {
            return Err(bad(format!(
                "rod_length_m must be above 0 and at most {MAX_ROD_LENGTH_M} m, got {}",
                self.rod_length_m
            )));
        }
        let len = self.rod_length_m;
        if self.heights_m.len() < self.sensors || self.heights_m.len() > MAX_SENSORS {
            return Err(bad(format!(
                "heights_m must have {}..={MAX_SENSORS} entries (one per sensor), got {}",
                self.sensors,
                self.heights_m.len()
            )));
        }
        for (k, &h) in self.heights_m.iter().enumerate() {
            if !(0.0..=len).contains(&h) {
                return Err(bad(format!(
                    "heights_m[{k}] must be within the rod, 0..={len} m, got {h}"
                )));
            }
        }
        check_range("pivot_height_m", self.pivot_height_m, 0.0, len, "m (within the rod)")?;
        check_range("misalignment_deg", self.misalignment_deg, 0.0, 180.0, "deg")?;
        check_range("misalignment_min_deg", self.misalignment_min_deg, 0.0, self.misalignment_deg, "deg (at most misalignment_deg)")?;
        if let Some(t) = self.turned_sensor {
            if t >= self.sensors {
                return Err(bad(format!("turned_sensor must be below sensors ({}), got {t}", self.sensors)));
            }
        }
        check_range("hard_iron_ut", self.hard_iron_ut, 0.0, 2000.0, "µT")?;
        check_below("gain_error", self.gain_error, 0.5)?;
        check_range("mag_noise_ut", self.mag_noise_ut, 0.0, 100.0, "µT")?;
        check_range("acc_bias", self.acc_bias, 0.0, 50.0, "m/s²")?;
        check_below("acc_scale_error", self.acc_scale_error, 0.5)?;
        check_range("acc_noise", self.acc_noise, 0.0, 50.0, "m/s²")?;
        check_range("gyro_bias_dps", self.gyro_bias_dps, 0.0, 500.0, "deg/s")?;
        check_below("gyro_scale_error", self.gyro_scale_error, 0.5)?;
        check_range("gyro_noise_dps", self.gyro_noise_dps, 0.0, 100.0, "deg/s")?;
        for (i, &c) in self.field_ut.iter().enumerate() {
            check_range(&format!("field_ut[{i}]"), c, -1000.0, 1000.0, "µT")?;
        }
        if let Some(iron) = &self.iron {
            for i in 0..3 {
                check_range(&format!("iron.position_m[{i}]"), iron.position_m[i], -100.0, 100.0, "m")?;
                check_range(&format!("iron.moment_am2[{i}]"), iron.moment_am2[i], -1000.0, 1000.0, "A·m²")?;
            }
            let d = norm(sub(iron.position_m, PIVOT_WORLD_M));
            for (k, &h) in self.heights_m.iter().take(self.sensors).enumerate() {
                let gap = (d - (h - self.pivot_height_m).abs()).abs();
                if gap < MIN_IRON_DISTANCE_M {
                    return Err(bad(format!(
                        "iron.position_m is {gap:.3} m from where sensor {k} can be; keep it at least {MIN_IRON_DISTANCE_M} m away"
                    )));
                }
            }
        }
        if !(1..=100_000).contains(&self.poses) {
            return Err(bad(format!("poses must be 1..=100000, got {}", self.poses)));
        }
        if self.motion == Motion::Sweep && self.poses < 2 {
            return Err(bad(format!("poses must be at least 2 for motion sweep, got {}", self.poses)));
        }
        check_range("rate_hz", self.rate_hz, 1.0, 1000.0, "Hz")?;
        check_range("hold_s", self.hold_s, 0.0, 86_400.0, "s")?;
        if self.hold_s * self.rate_hz < 1.0 {
            return Err(bad(format!(
                "hold_s must hold at least one cycle (1/rate_hz = {} s), got {}",
                1.0 / self.rate_hz,
                self.hold_s
            )));
        }
        check_range("move_s", self.move_s, 0.0, 86_400.0, "s")?;
        if self.move_s * self.rate_hz < 1.0 {
            return Err(bad(format!("move_s must last at least one cycle (1/rate_hz s), got {}", self.move_s)));
        }
        check_range("sweep_s", self.sweep_s, 0.0, 1.0e6, "s")?;
        if self.motion == Motion::Sweep && self.sweep_s * self.rate_hz < (self.poses as f64 - 1.0).max(1.0) {
            return Err(bad(format!(
                "sweep_s must leave at least one cycle per move between the {} holds, got {}",
                self.poses, self.sweep_s
            )));
        }
        check_range("mag_alignment_deg", self.mag_alignment_deg, 0.0, 180.0, "deg")?;
        if self.format == SimFormat::MotioncalRaw
            && (self.mag_units != MagUnits::default() || self.acc_units != AccUnits::default())
        {
            return Err(bad("mag_units and acc_units apply to the long and wide formats; MotionCal Raw: lines have fixed scales".into()));
        }
        if let Some(sl) = &self.slip {
            if sl.sensor >= self.sensors {
                return Err(bad(format!("slip.sensor must be below sensors ({}), got {}", self.sensors, sl.sensor)));
            }
            if sl.after_pose + 1 >= self.poses {
                return Err(bad(format!("slip.after_pose must leave a later hold (poses {}), got {}", self.poses, sl.after_pose)));
            }
            check_range("slip.angle_deg", sl.angle_deg, 0.0, 180.0, "deg")?;
        }
        if let Some(m) = &self.magnet_pass {
            if m.sensor >= self.sensors {
                return Err(bad(format!("magnet_pass.sensor must be below sensors ({}), got {}", self.sensors, m.sensor)));
            }
            check_range("magnet_pass.start_s", m.start_s, 0.0, 1.0e7, "s")?;
            check_range("magnet_pass.duration_s", m.duration_s, 0.0, 1.0e7, "s")?;
            for i in 0..3 {
                check_range(&format!("magnet_pass.field_ut[{i}]"), m.field_ut[i], -1000.0, 1000.0, "µT")?;
            }
        }
        for (name, f) in [("dead", &self.dead), ("saturated", &self.saturated)] {
            if let Some(f) = f {
                if f.sensor >= self.sensors {
                    return Err(bad(format!("{name}.sensor must be below sensors ({}), got {}", self.sensors, f.sensor)));
                }
            }
        }
        let total = self.duration_s();
        if total > 1.0e7 {
            return Err(bad(format!("the stream would last {total} s; at most 1e7 s")));
        }
        Ok(())
    }

    fn move_duration_s(&self) -> f64 {
        match self.motion {
            Motion::Sweep => self.sweep_s / (self.poses.max(2) as f64 - 1.0),
            _ => self.move_s,
        }
    }

    fn duration_s(&self) -> f64 {
        let p = self.poses as f64;
        p * self.hold_s + (p - 1.0).max(0.0) * self.move_duration_s()
    }
}

// ---------------------------------------------------------------------------
// Truth

/// What the simulation really did: the quantities the calibration must recover.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// The reference sensor of `rotations` (0).
    pub reference: usize,
    /// `R_k = M_0ᵀ M_k`, row-major, `x_ref = R_k x_k`; index = sensor.
    pub rotations: Vec<[[f64; 3]; 3]>,
    /// `M_k`, sensor → rod frame, row-major.
    pub mounting: Vec<[[f64; 3]; 3]>,
    /// Hard-iron offset `o_k`, µT, sensor frame.
    pub mag_offset_ut: Vec<[f64; 3]>,
    /// Soft-iron/gain matrix `G_k` (symmetric): `m = G_k b + o_k`.
    pub mag_gain: Vec<[[f64; 3]; 3]>,
    /// Accelerometer bias `b_k`, m/s².
    pub acc_bias: Vec<[f64; 3]>,
    /// Accelerometer scale matrix `A_k` (symmetric): `a = A_k f + b_k`.
    pub acc_scale: Vec<[[f64; 3]; 3]>,
    /// Gyroscope bias, deg/s.
    pub gyro_bias_dps: Vec<[f64; 3]>,
    /// Gyroscope per-axis scale factor `1 + s_k` (about 1).
    pub gyro_scale: Vec<[f64; 3]>,
    /// Number of holds (= `poses`).
    pub poses_held: usize,
    /// Start and end of each hold, ms of stream time (end exclusive).
    pub pose_times_ms: Vec<(f64, f64)>,
    /// The rod's pose `Q` (rod → world, row-major) during each hold.
    pub pose_rotations: Vec<[[f64; 3]; 3]>,
    /// `A_k` with `x_acc = A_k x_mag` (the magnetometer's axes in its
    /// accelerometer's frame); absent when every one is the identity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mag_alignment: Option<Vec<[[f64; 3]; 3]>>,
    /// With a slip: `rotations` and `mounting` are those of the last
    /// mounting, and these of the first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotations_before_slip: Option<Vec<[[f64; 3]; 3]>>,
}

impl Truth {
    /// `M_refᵀ M_k`: the rotation with `x_ref = R x_k` for any reference.
    /// Panics when `reference` or `k` is not a simulated sensor.
    pub fn rotation(&self, reference: usize, k: usize) -> nalgebra::Matrix3<f64> {
        let r = if reference == k { IDENTITY3 } else { mm(transpose(self.mounting[reference]), self.mounting[k]) };
        nalgebra::Matrix3::from_fn(|i, j| r[i][j])
    }
}

/// The state of the rod at one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RodState {
    /// Stream time, ms (the integer `t_ms` of the cycle).
    pub t_ms: f64,
    /// `Q`, rod → world, row-major.
    pub rotation: [[f64; 3]; 3],
    /// Angular velocity of the rod in the rod frame, deg/s.
    pub omega_rod_dps: [f64; 3],
    /// The hold the rod is in, if it is in one.
    pub hold: Option<usize>,
}

// ---------------------------------------------------------------------------
// The simulator

#[derive(Debug, Clone)]
struct SensorModel {
    /// Position relative to the pivot, rod frame.
    r_rod: V3,
    mount: M3,
    /// The mounting after a slip (`None`: no slip).
    slipped_mount: Option<M3>,
    /// `A_kᵀ`: accelerometer frame → magnetometer frame.
    acc_to_mag: M3,
    mag_gain: M3,
    mag_offset: V3,
    acc_scale: M3,
    acc_bias: V3,
    gyro_scale: V3,
    gyro_bias: V3,
}

#[derive(Debug, Clone, Copy)]
struct Seg {
    /// Axis of the move, rod frame at its start (also world-fixed).
    axis: V3,
    /// Angle of the move, rad.
    angle: f64,
}

#[derive(Debug, Clone)]
struct SweepPath {
    /// Path length covered by one move, s of path time.
    seg_path_s: f64,
    ramp_s: f64,
    /// dθ/dσ, rad per s of path time.
    theta_rate: f64,
    phi0_deg: f64,
    psi0_deg: f64,
}

#[derive(Debug, Clone)]
enum Path {
    Slerp(Vec<Seg>),
    Sweep(SweepPath),
}

/// The kinematic state: pose, angular velocity and acceleration in the rod frame.
#[derive(Debug, Clone, Copy)]
struct Kin {
    q: M3,
    /// rad/s, rod frame.
    w: V3,
    /// rad/s², rod frame.
    a: V3,
    hold: Option<usize>,
    /// Past the slip of [`SimConfig::slip`] (if any).
    slipped: bool,
}

#[derive(Debug, Clone, Copy)]
struct Meas {
    acc: V3,
    gyro: V3,
    mag: V3,
}

/// The virtual rod. Generates the stream on the fly from the cycle index.
#[derive(Debug, Clone)]
pub struct Simulator {
    cfg: SimConfig,
    truth: Truth,
    sensors: Vec<SensorModel>,
    hold_mats: Vec<M3>,
    path: Path,
    iron: Option<(V3, V3)>,
    noise_seed: u64,
    move_dur_s: f64,
    n_cycles: u64,
    next_cycle: u64,
    header_done: bool,
    until_ms: f64,
}

const STREAM_MOUNT: u64 = 1;
const STREAM_INTRINSIC: u64 = 2;
const STREAM_POSES: u64 = 3;
const STREAM_NOISE: u64 = 4;
const STREAM_POSE_NOISE: u64 = 5;
const STREAM_MAG_ALIGN: u64 = 6;
const STREAM_SLIP: u64 = 7;

impl Simulator {
    /// Validates `cfg` and draws the rod: mounting, intrinsic errors, poses.
    pub fn new(cfg: SimConfig) -> Result<Simulator> {
        cfg.validate()?;
        let n = cfg.sensors;
        let mut sensors = Vec::with_capacity(n);
        for k in 0..n {
            let mut rng = SplitMix64::new(derive_seed(cfg.seed, STREAM_MOUNT, k as u64));
            let axis = random_unit(&mut rng);
            let u = rng.uniform();
            let angle_deg = cfg.misalignment_min_deg + (cfg.misalignment_deg - cfg.misalignment_min_deg) * u;
            let mut q = Quat::from_axis_angle(axis, angle_deg.to_radians());
            if cfg.turned_sensor == Some(k) {
                q = Quat::from_axis_angle([0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2).mul(q);
            }
            let mut rng = SplitMix64::new(derive_seed(cfg.seed, STREAM_INTRINSIC, k as u64));
            let mag_offset = [0; 3].map(|_| rng.symmetric(cfg.hard_iron_ut));
            let mag_gain = symmetric_error(&mut rng, cfg.gain_error);
            let acc_bias = [0; 3].map(|_| rng.symmetric(cfg.acc_bias));
            let acc_scale = symmetric_error(&mut rng, cfg.acc_scale_error);
            let gyro_scale = [0; 3].map(|_| 1.0 + rng.symmetric(cfg.gyro_scale_error));
            let gyro_bias = [0; 3].map(|_| rng.symmetric(cfg.gyro_bias_dps));
            // Drawn from streams of their own, so the other draws (and the
            // stream without faults) stay the same.
            let mut rng = SplitMix64::new(derive_seed(cfg.seed, STREAM_MAG_ALIGN, k as u64));
            let align_axis = random_unit(&mut rng);
            let align_deg = cfg.mag_alignment_deg * (0.5 + 0.5 * rng.uniform());
            let align = if cfg.mag_alignment_deg > 0.0 {
                Quat::from_axis_angle(align_axis, align_deg.to_radians()).to_m3()
            } else {
                IDENTITY3
            };
            let mag_to_acc = mm(align, cfg.mag_axes.to_acc());
            let mount = q.to_m3();
            let slipped_mount = cfg.slip.as_ref().filter(|sl| sl.sensor == k).map(|sl| {
                let mut rng = SplitMix64::new(derive_seed(cfg.seed, STREAM_SLIP, k as u64));
                let axis = random_unit(&mut rng);
                mm(Quat::from_axis_angle(axis, sl.angle_deg.to_radians()).to_m3(), mount)
            });
            sensors.push(SensorModel {
                r_rod: [0.0, 0.0, cfg.heights_m[k] - cfg.pivot_height_m],
                mount,
                slipped_mount,
                acc_to_mag: transpose(mag_to_acc),
                mag_gain,
                mag_offset,
                acc_scale,
                acc_bias,
                gyro_scale,
                gyro_bias,
            });
        }

        let move_dur_s = cfg.move_duration_s();
        let (hold_mats, path) = build_path(&cfg, move_dur_s);
        let period_ms = (cfg.hold_s + move_dur_s) * 1000.0;
        let pose_times_ms =
            (0..cfg.poses).map(|i| (i as f64 * period_ms, i as f64 * period_ms + cfg.hold_s * 1000.0)).collect();

        let rotations_of = |mounts: &[M3]| -> Vec<M3> {
            mounts.iter().enumerate().map(|(k, m)| if k == 0 { IDENTITY3 } else { mm(transpose(mounts[0]), *m) }).collect()
        };
        let first: Vec<M3> = sensors.iter().map(|s| s.mount).collect();
        let last: Vec<M3> = sensors.iter().map(|s| s.slipped_mount.unwrap_or(s.mount)).collect();
        let mag_alignment: Vec<M3> = sensors.iter().map(|s| transpose(s.acc_to_mag)).collect();
        let truth = Truth {
            reference: 0,
            rotations: rotations_of(&last),
            rotations_before_slip: cfg.slip.is_some().then(|| rotations_of(&first)),
            mag_alignment: mag_alignment.iter().any(|a| *a != IDENTITY3).then_some(mag_alignment),
            mounting: last.clone(),
            mag_offset_ut: sensors.iter().map(|s| s.mag_offset).collect(),
            mag_gain: sensors.iter().map(|s| s.mag_gain).collect(),
            acc_bias: sensors.iter().map(|s| s.acc_bias).collect(),
            acc_scale: sensors.iter().map(|s| s.acc_scale).collect(),
            gyro_bias_dps: sensors.iter().map(|s| s.gyro_bias).collect(),
            gyro_scale: sensors.iter().map(|s| s.gyro_scale).collect(),
            poses_held: cfg.poses,
            pose_times_ms,
            pose_rotations: hold_mats.clone(),
        };
        let n_cycles = ((cfg.duration_s() * cfg.rate_hz) - 1e-6).ceil().max(1.0) as u64;
        Ok(Simulator {
            iron: cfg.iron.as_ref().map(|i| (i.position_m, i.moment_am2)),
            noise_seed: derive_seed(cfg.seed, STREAM_NOISE, 0),
            cfg,
            truth,
            sensors,
            hold_mats,
            path,
            move_dur_s,
            n_cycles,
            next_cycle: 0,
            header_done: false,
            until_ms: 0.0,
        })
    }

    /// The true rotations and intrinsic errors.
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// The (validated) configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Length of the stream, ms: `poses·hold_s + (poses−1)·move` (the move
    /// being `move_s`, or `sweep_s/(poses−1)` for a sweep).
    pub fn duration_ms(&self) -> f64 {
        self.cfg.duration_s() * 1000.0
    }

    /// Number of cycles in the stream (cycle `c` is at `c/rate_hz` s).
    pub fn cycles(&self) -> u64 {
        self.n_cycles
    }

    /// The integer `t_ms` written for cycle `c`: `round(c·1000/rate_hz)`.
    pub fn cycle_t_ms(&self, cycle: u64) -> f64 {
        (cycle as f64 * 1000.0 / self.cfg.rate_hz).round()
    }

    /// True once the whole stream has been emitted.
    pub fn is_done(&self) -> bool {
        self.header_done && self.next_cycle >= self.n_cycles
    }

    /// Appends the bytes for the next `ms` of simulated time (the header first,
    /// on the first call). Appends nothing once done. Negative or NaN `ms`
    /// count as 0.
    pub fn next_chunk(&mut self, ms: f64, out: &mut Vec<u8>) {
        if !self.header_done {
            self.write_header(out);
            self.header_done = true;
        }
        self.until_ms += ms.max(0.0);
        while self.next_cycle < self.n_cycles
            && (self.next_cycle as f64) * 1000.0 / self.cfg.rate_hz < self.until_ms
        {
            self.write_cycle(self.next_cycle, out);
            self.next_cycle += 1;
        }
    }

    /// The whole (remaining) stream at once.
    pub fn generate_all(&mut self) -> Vec<u8> {
        let mut out = Vec::new();
        if !self.header_done {
            self.write_header(&mut out);
            self.header_done = true;
        }
        while self.next_cycle < self.n_cycles {
            self.write_cycle(self.next_cycle, &mut out);
            self.next_cycle += 1;
        }
        self.until_ms = self.until_ms.max(self.duration_ms());
        out
    }

    /// The samples of every sensor at `cycle`, unrounded, as the stream writes
    /// them (noise included; gyroscope `None` with `no_gyro`), whatever the
    /// format. Empty past the end.
    pub fn samples_at(&self, cycle: u64) -> Vec<Sample> {
        if cycle >= self.n_cycles {
            return Vec::new();
        }
        let kin = self.kin_at(cycle as f64 / self.cfg.rate_hz);
        let t_ms = self.cycle_t_ms(cycle);
        (0..self.sensors.len())
            .map(|k| {
                let m = self.measure(cycle, &kin, k);
                let gyro = (!self.cfg.no_gyro).then_some(m.gyro);
                Sample { t_ms, sensor: k as u8, acc: Some(m.acc), gyro, mag: Some(m.mag) }
            })
            .collect()
    }

    /// The rod's pose and rate at `cycle` (also past the end: the last hold).
    pub fn rod_state(&self, cycle: u64) -> RodState {
        let kin = self.kin_at(cycle as f64 / self.cfg.rate_hz);
        RodState {
            t_ms: self.cycle_t_ms(cycle),
            rotation: kin.q,
            omega_rod_dps: scale(kin.w, RAD2DEG),
            hold: kin.hold,
        }
    }

    // --- model ---------------------------------------------------------------

    fn kin_at(&self, t_s: f64) -> Kin {
        let p = self.cfg.poses;
        let hold = self.cfg.hold_s;
        let period = hold + self.move_dur_s;
        let t = t_s.max(0.0);
        let i = if p <= 1 { 0 } else { ((t / period).floor() as usize).min(p - 1) };
        let tau = t - i as f64 * period;
        let slipped = self.cfg.slip.as_ref().is_some_and(|sl| i > sl.after_pose || (i == sl.after_pose && tau >= hold));
        if i + 1 >= p || tau < hold {
            return Kin { q: self.hold_mats[i], w: [0.0; 3], a: [0.0; 3], hold: Some(i), slipped };
        }
        let tm = tau - hold;
        match &self.path {
            Path::Slerp(segs) => {
                let seg = segs[i];
                let big_t = self.move_dur_s;
                let (sx, cx) = dmath::sin_cos(std::f64::consts::PI * tm / big_t);
                let s = (1.0 - cx) / 2.0;
                let sd = std::f64::consts::PI / (2.0 * big_t) * sx;
                let sdd = std::f64::consts::PI * std::f64::consts::PI / (2.0 * big_t * big_t) * cx;
                let rel = Quat::from_axis_angle(seg.axis, s * seg.angle).to_m3();
                Kin {
                    q: mm(self.hold_mats[i], rel),
                    w: scale(seg.axis, seg.angle * sd),
                    a: scale(seg.axis, seg.angle * sdd),
                    hold: None,
                    slipped,
                }
            }
            Path::Sweep(sw) => {
                let (sig, sd, sdd) = sweep_profile(sw, self.move_dur_s, tm);
                let (q, w, a) = sweep_state(sw, i as f64 * sw.seg_path_s + sig, sd, sdd);
                Kin { q, w, a, hold: None, slipped }
            }
        }
    }

    /// The world field at `p`, µT.
    fn field_at(&self, p: V3) -> V3 {
        let mut b = self.cfg.field_ut;
        if let Some((pos, m)) = self.iron {
            b = add(b, dipole_field_ut(sub(p, pos), m));
        }
        b
    }

    /// The noise-free readings (intrinsic errors included).
    fn ideal(&self, kin: &Kin, k: usize) -> Meas {
        let s = &self.sensors[k];
        let p = add(PIVOT_WORLD_M, mv(kin.q, s.r_rod));
        let b_rod = mtv(kin.q, self.field_at(p));
        let a_kin = add(cross(kin.a, s.r_rod), cross(kin.w, cross(kin.w, s.r_rod)));
        let up = [kin.q[2][0], kin.q[2][1], kin.q[2][2]];
        let f_rod = add(scale(up, STANDARD_GRAVITY), a_kin);
        let mount = if kin.slipped { s.slipped_mount.unwrap_or(s.mount) } else { s.mount };
        let b_acc = mtv(mount, b_rod);
        // (Skipped when the identity, so a stream without faults keeps its bytes.)
        let b_mag = if s.acc_to_mag == IDENTITY3 { b_acc } else { mv(s.acc_to_mag, b_acc) };
        let mag = add(mv(s.mag_gain, b_mag), s.mag_offset);
        let acc = add(mv(s.acc_scale, mtv(mount, f_rod)), s.acc_bias);
        let w = mtv(mount, kin.w);
        let gyro = [0, 1, 2].map(|i| s.gyro_scale[i] * w[i] * RAD2DEG + s.gyro_bias[i]);
        Meas { acc, gyro, mag }
    }

    fn measure(&self, cycle: u64, kin: &Kin, k: usize) -> Meas {
        let mut m = self.ideal(kin, k);
        if let Some(mp) = self.cfg.magnet_pass.as_ref().filter(|mp| mp.sensor == k) {
            let t = cycle as f64 / self.cfg.rate_hz;
            if t >= mp.start_s && t < mp.start_s + mp.duration_s {
                // World → rod → sensor (accelerometer) → magnetometer axes, then the gain.
                let s = &self.sensors[k];
                let mount = if kin.slipped { s.slipped_mount.unwrap_or(s.mount) } else { s.mount };
                let d = mv(s.acc_to_mag, mtv(mount, mtv(kin.q, mp.field_ut)));
                m.mag = add(m.mag, mv(s.mag_gain, d));
            }
        }
        self.measure_from(cycle, m, k)
    }

    fn measure_from(&self, cycle: u64, m: Meas, k: usize) -> Meas {
        fn pick(out: &mut Meas, q: SimQuantity) -> &mut V3 {
            match q {
                SimQuantity::Magnetometer => &mut out.mag,
                SimQuantity::Accelerometer => &mut out.acc,
                SimQuantity::Gyroscope => &mut out.gyro,
            }
        }
        let mut rng = SplitMix64::new(derive_seed(self.noise_seed, cycle, k as u64));
        let n = rng.normals9();
        let c = &self.cfg;
        let acc = [0, 1, 2].map(|i| m.acc[i] + c.acc_noise * n[i]);
        let gyro = if c.no_gyro { [0.0; 3] } else { [0, 1, 2].map(|i| m.gyro[i] + c.gyro_noise_dps * n[3 + i]) };
        let mag = [0, 1, 2].map(|i| m.mag[i] + c.mag_noise_ut * n[6 + i]);
        let mut out = Meas { acc, gyro, mag };
        if let Some(f) = c.saturated.filter(|f| f.sensor == k) {
            // A field or motion far beyond the range pins every axis at full scale.
            let fs = SATURATION[f.quantity as usize];
            *pick(&mut out, f.quantity) = [fs, -fs, fs];
        }
        if let Some(f) = c.dead.filter(|f| f.sensor == k) {
            *pick(&mut out, f.quantity) = [0.0; 3];
        }
        if c.mag_units != MagUnits::MicroTesla {
            out.mag = scale(out.mag, c.mag_units.per_ut());
        }
        if c.acc_units != AccUnits::MetresPerSecond2 {
            out.acc = scale(out.acc, c.acc_units.per_ms2());
        }
        out
    }

    // --- output --------------------------------------------------------------

    fn write_header(&self, out: &mut Vec<u8>) {
        let c = &self.cfg;
        let motion = match c.motion {
            Motion::Random => "random",
            Motion::YawOnly => "yaw_only",
            Motion::Sweep => "sweep",
        };
        let comment = |out: &mut Vec<u8>| {
            let _ = writeln!(
                out,
                "# rodcal simulate seed={} motion={} sensors={} poses={} rate_hz={} duration_s={}",
                c.seed,
                motion,
                c.sensors,
                c.poses,
                c.rate_hz,
                self.duration_ms() / 1000.0
            );
        };
        match c.format {
            SimFormat::Long => {
                comment(out);
                out.extend_from_slice(V1_HEADER.as_bytes());
                out.push(b'\n');
            }
            SimFormat::Wide => {
                comment(out);
                out.extend_from_slice(b"t_ms");
                for k in 0..c.sensors {
                    for q in ["ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"] {
                        let _ = write!(out, ",{q}{k}");
                    }
                }
                out.push(b'\n');
            }
            SimFormat::MotioncalRaw => {}
        }
    }

    fn write_cycle(&self, cycle: u64, out: &mut Vec<u8>) {
        let kin = self.kin_at(cycle as f64 / self.cfg.rate_hz);
        let t_ms = self.cycle_t_ms(cycle) as u64;
        match self.cfg.format {
            SimFormat::Long => {
                for k in 0..self.sensors.len() {
                    let m = self.measure(cycle, &kin, k);
                    push_u64(out, t_ms);
                    out.push(b',');
                    push_u64(out, k as u64);
                    push_meas(out, &m, !self.cfg.no_gyro);
                    out.push(b'\n');
                }
            }
            SimFormat::Wide => {
                push_u64(out, t_ms);
                for k in 0..self.sensors.len() {
                    let m = self.measure(cycle, &kin, k);
                    push_meas(out, &m, !self.cfg.no_gyro);
                }
                out.push(b'\n');
            }
            SimFormat::MotioncalRaw => {
                let m = self.measure(cycle, &kin, 0);
                out.extend_from_slice(b"Raw:");
                let acc_k = MOTIONCAL_ACC_LSB_PER_G / STANDARD_GRAVITY;
                let vals = [
                    m.acc[0] * acc_k,
                    m.acc[1] * acc_k,
                    m.acc[2] * acc_k,
                    m.gyro[0] * MOTIONCAL_GYRO_LSB_PER_DPS,
                    m.gyro[1] * MOTIONCAL_GYRO_LSB_PER_DPS,
                    m.gyro[2] * MOTIONCAL_GYRO_LSB_PER_DPS,
                    m.mag[0] * MOTIONCAL_MAG_LSB_PER_UT,
                    m.mag[1] * MOTIONCAL_MAG_LSB_PER_UT,
                    m.mag[2] * MOTIONCAL_MAG_LSB_PER_UT,
                ];
                for (i, v) in vals.iter().enumerate() {
                    if i > 0 {
                        out.push(b',');
                    }
                    push_fixed(out, *v, 0);
                }
                out.push(b'\n');
            }
        }
    }
}

/// For each hold, each sensor's mean magnetometer and accelerometer vectors
/// straight from the model (intrinsic errors included, still rod), without a
/// stream: `(mag[pose][sensor], acc[pose][sensor], truth)`. With `noisy`, each
/// mean carries the noise of the mean of the hold's samples,
/// σ/√(hold_s·rate_hz), from its own seeded stream.
#[allow(clippy::type_complexity)]
pub fn pose_vectors(cfg: &SimConfig, noisy: bool) -> Result<(Vec<Vec<[f64; 3]>>, Vec<Vec<[f64; 3]>>, Truth)> {
    let sim = Simulator::new(cfg.clone())?;
    let n_avg = (cfg.hold_s * cfg.rate_hz).floor().max(1.0);
    let k_sd = 1.0 / n_avg.sqrt();
    let mut mags = Vec::with_capacity(cfg.poses);
    let mut accs = Vec::with_capacity(cfg.poses);
    for (i, q) in sim.hold_mats.iter().enumerate() {
        let slipped = cfg.slip.as_ref().is_some_and(|sl| i > sl.after_pose);
        let kin = Kin { q: *q, w: [0.0; 3], a: [0.0; 3], hold: Some(i), slipped };
        let mut mrow = Vec::with_capacity(cfg.sensors);
        let mut arow = Vec::with_capacity(cfg.sensors);
        for k in 0..cfg.sensors {
            let mut m = sim.ideal(&kin, k);
            if noisy {
                let mut rng = SplitMix64::new(derive_seed(cfg.seed, STREAM_POSE_NOISE, (i * MAX_SENSORS + k) as u64));
                let n = rng.normals9();
                m.acc = [0, 1, 2].map(|j| m.acc[j] + cfg.acc_noise * k_sd * n[j]);
                m.mag = [0, 1, 2].map(|j| m.mag[j] + cfg.mag_noise_ut * k_sd * n[6 + j]);
            }
            mrow.push(m.mag);
            arow.push(m.acc);
        }
        mags.push(mrow);
        accs.push(arow);
    }
    Ok((mags, accs, sim.truth))
}

/// Field of a magnetic dipole `m` (A·m²) at offset `r` (m) from it, µT:
/// `0.1 · (3 r̂(r̂·m) − m)/|r|³` (μ0/4π = 0.1 µT·m/A).
pub fn dipole_field_ut(r: [f64; 3], m: [f64; 3]) -> [f64; 3] {
    let r2 = dot(r, r);
    let d = r2.sqrt();
    if d == 0.0 {
        return [0.0; 3];
    }
    let rh = scale(r, 1.0 / d);
    let k = 0.1 / (r2 * d);
    scale(sub(scale(rh, 3.0 * dot(rh, m)), m), k)
}

const RAD2DEG: f64 = 180.0 / std::f64::consts::PI;

/// The hold poses and the path between them.
fn build_path(cfg: &SimConfig, move_dur_s: f64) -> (Vec<M3>, Path) {
    use std::f64::consts::PI;
    let p = cfg.poses;
    let mut rng = SplitMix64::new(derive_seed(cfg.seed, STREAM_POSES, 0));
    match cfg.motion {
        Motion::Random | Motion::YawOnly => {
            let quats: Vec<Quat> = if cfg.motion == Motion::Random {
                // Fibonacci sphere of gravity directions (rod frame), turned as a
                // whole by the seed, shuffled, the most upright one first.
                let spin = Quat::from_axis_angle(random_unit(&mut rng), 2.0 * PI * rng.uniform()).to_m3();
                let golden = PI * (3.0 - 5.0f64.sqrt());
                let mut dirs: Vec<V3> = (0..p)
                    .map(|i| {
                        let z = 1.0 - (2.0 * i as f64 + 1.0) / p as f64;
                        let r = (1.0 - z * z).max(0.0).sqrt();
                        let (s, c) = dmath::sin_cos((golden * i as f64) % (2.0 * PI));
                        mv(spin, [r * c, r * s, z])
                    })
                    .collect();
                for i in (1..p).rev() {
                    let j = rng.below(i as u64 + 1) as usize;
                    dirs.swap(i, j);
                }
                let top = (0..p).fold(0, |b, i| if dirs[i][2] > dirs[b][2] { i } else { b });
                dirs.swap(0, top);
                dirs.iter()
                    .map(|&d| {
                        let yaw = 2.0 * PI * rng.uniform();
                        Quat::from_axis_angle([0.0, 0.0, 1.0], yaw).mul(quat_to_up(d))
                    })
                    .collect()
            } else {
                let step = 360.0 / p as f64;
                let offset = 360.0 * rng.uniform();
                (0..p)
                    .map(|i| {
                        let yaw = offset + step * i as f64 + rng.symmetric(0.25 * step);
                        Quat::from_axis_angle([0.0, 0.0, 1.0], yaw.rem_euclid(360.0).to_radians())
                    })
                    .collect()
            };
            let segs = quats
                .windows(2)
                .map(|w| {
                    let mut rel = w[0].conj().mul(w[1]);
                    if rel.w < 0.0 {
                        rel = Quat { w: -rel.w, x: -rel.x, y: -rel.y, z: -rel.z };
                    }
                    let v = [rel.x, rel.y, rel.z];
                    let vn = norm(v);
                    if vn < 1e-15 {
                        Seg { axis: [0.0, 0.0, 1.0], angle: 0.0 }
                    } else {
                        Seg { axis: scale(v, 1.0 / vn), angle: 2.0 * dmath::atan2(vn, rel.w) }
                    }
                })
                .collect();
            (quats.iter().map(|q| q.to_m3()).collect(), Path::Slerp(segs))
        }
        Motion::Sweep => {
            let ramp_s = SWEEP_RAMP_S.min(move_dur_s / 2.0);
            let seg_path_s = move_dur_s - ramp_s;
            let total = seg_path_s * (p as f64 - 1.0);
            let sw = SweepPath {
                seg_path_s,
                ramp_s,
                theta_rate: PI / total,
                phi0_deg: 360.0 * rng.uniform(),
                psi0_deg: 360.0 * rng.uniform(),
            };
            let mats = (0..p).map(|i| sweep_state(&sw, i as f64 * seg_path_s, 0.0, 0.0).0).collect();
            (mats, Path::Sweep(sw))
        }
    }
}

/// The rotation taking the rod-frame gravity direction `d` to world up, i.e.
/// `Q` with `Qᵀ ez = d`.
fn quat_to_up(d: V3) -> Quat {
    let d = scale(d, 1.0 / norm(d));
    let axis = [d[1], -d[0], 0.0];
    let s = norm(axis);
    if s < 1e-12 {
        if d[2] > 0.0 {
            Quat::IDENTITY
        } else {
            Quat::from_axis_angle([1.0, 0.0, 0.0], std::f64::consts::PI)
        }
    } else {
        Quat::from_axis_angle(scale(axis, 1.0 / s), dmath::atan2(s, d[2]))
    }
}

/// Path time within a sweep move and its first two derivatives at move time
/// `tm`: speed ramps up over `ramp_s`, stays 1, ramps down.
fn sweep_profile(sw: &SweepPath, move_dur_s: f64, tm: f64) -> (f64, f64, f64) {
    use std::f64::consts::PI;
    let r = sw.ramp_s;
    if tm < r {
        let (s, c) = dmath::sin_cos(PI * tm / r);
        (tm / 2.0 - r / (2.0 * PI) * s, (1.0 - c) / 2.0, PI / (2.0 * r) * s)
    } else if tm > move_dur_s - r {
        let u = (move_dur_s - tm).max(0.0);
        let (s, c) = dmath::sin_cos(PI * u / r);
        (sw.seg_path_s - (u / 2.0 - r / (2.0 * PI) * s), (1.0 - c) / 2.0, -PI / (2.0 * r) * s)
    } else {
        (r / 2.0 + (tm - r), 1.0, 0.0)
    }
}

/// Pose `Q = Rz(φ) Ry(θ) Rz(ψ)` at path time `sigma`, and the angular velocity
/// and acceleration in the rod frame for path speed `sd` and acceleration `sdd`.
fn sweep_state(sw: &SweepPath, sigma: f64, sd: f64, sdd: f64) -> (M3, V3, V3) {
    use std::f64::consts::PI;
    let phi = (sw.phi0_deg + SWEEP_AZIMUTH_RATE_DPS * sigma).rem_euclid(360.0).to_radians();
    let psi = (sw.psi0_deg + SWEEP_SPIN_RATE_DPS * sigma).rem_euclid(360.0).to_radians();
    let theta = (sw.theta_rate * sigma).min(PI);
    let (sf, cf) = dmath::sin_cos(phi);
    let (st, ct) = dmath::sin_cos(theta);
    let (sp, cp) = dmath::sin_cos(psi);
    let rz_f = [[cf, -sf, 0.0], [sf, cf, 0.0], [0.0, 0.0, 1.0]];
    let ry_t = [[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]];
    let rz_p = [[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]];
    let q = mm(mm(rz_f, ry_t), rz_p);
    let ez = [0.0, 0.0, 1.0];
    let e1 = [-sf, cf, 0.0];
    let n = [st * cf, st * sf, ct];
    let fp = SWEEP_AZIMUTH_RATE_DPS.to_radians();
    let pp = SWEEP_SPIN_RATE_DPS.to_radians();
    let tp = sw.theta_rate;
    // ω per unit path time, world frame, and its derivative along the path.
    let w = add(add(scale(ez, fp), scale(e1, tp)), scale(n, pp));
    let wp = add(scale(cross(ez, e1), tp * fp), scale(cross(add(scale(ez, fp), scale(e1, tp)), n), pp));
    let w_world = scale(w, sd);
    let a_world = add(scale(wp, sd * sd), scale(w, sdd));
    (q, mtv(q, w_world), mtv(q, a_world))
}

fn symmetric_error(rng: &mut SplitMix64, e: f64) -> M3 {
    let d = [0; 3].map(|_| rng.symmetric(e));
    let o = [0; 3].map(|_| rng.symmetric(e / 2.0));
    [[1.0 + d[0], o[0], o[1]], [o[0], 1.0 + d[1], o[2]], [o[1], o[2], 1.0 + d[2]]]
}

fn random_unit(rng: &mut SplitMix64) -> V3 {
    let z = 2.0 * rng.uniform() - 1.0;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (s, c) = dmath::sin_cos(2.0 * std::f64::consts::PI * rng.uniform());
    [r * c, r * s, z]
}

// ---------------------------------------------------------------------------
// Number formatting (fast, deterministic)

fn push_u64(out: &mut Vec<u8>, mut v: u64) {
    let mut buf = [0u8; 20];
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    out.extend_from_slice(&buf[i..]);
}

/// `v` with `decimals` (0..=4) fixed decimals, rounded half away from zero on
/// `v·10^decimals`. No "-0".
fn push_fixed(out: &mut Vec<u8>, v: f64, decimals: usize) {
    const POW: [f64; 5] = [1.0, 10.0, 100.0, 1000.0, 10000.0];
    const IPOW: [u64; 5] = [1, 10, 100, 1000, 10000];
    let d = decimals.min(4);
    let s = (v * POW[d]).round();
    if s.is_nan() || s.abs() >= 9.0e15 {
        let _ = write!(out, "{v:.d$}");
        return;
    }
    let mut n = s as i64;
    if n < 0 {
        out.push(b'-');
        n = -n;
    }
    let n = n as u64;
    push_u64(out, n / IPOW[d]);
    if d > 0 {
        out.push(b'.');
        let frac = n % IPOW[d];
        let mut p = IPOW[d] / 10;
        while p > 0 {
            out.push(b'0' + ((frac / p) % 10) as u8);
            p /= 10;
        }
    }
}

fn push_meas(out: &mut Vec<u8>, m: &Meas, gyro: bool) {
    for v in m.acc {
        out.push(b',');
        push_fixed(out, v, 4);
    }
    if gyro {
        for v in m.gyro {
            out.push(b',');
            push_fixed(out, v, 3);
        }
    } else {
        out.extend_from_slice(b",,,");
    }
    for v in m.mag {
        out.push(b',');
        push_fixed(out, v, 3);
    }
}

// ---------------------------------------------------------------------------
// PRNG: SplitMix64, counter-based seeding, Box–Muller normals

fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A seed for stream `stream`, item `index` of the master `seed`.
fn derive_seed(seed: u64, stream: u64, index: u64) -> u64 {
    let a = mix64(seed ^ 0x5851_f42d_4c95_7f2d);
    let b = mix64(a ^ stream.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    mix64(b ^ index.wrapping_mul(0xd1b5_4a32_d192_ed03))
}

/// SplitMix64 (Steele, Lea, Flood 2014).
#[derive(Debug, Clone)]
struct SplitMix64(u64);

impl SplitMix64 {
    fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix64(self.0)
    }
    /// Uniform in [0, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }
    /// Uniform in [−a, a].
    fn symmetric(&mut self, a: f64) -> f64 {
        a * (2.0 * self.uniform() - 1.0)
    }
    /// Uniform in 0..n (n ≥ 1).
    fn below(&mut self, n: u64) -> u64 {
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }
    /// Two independent standard normals (Box–Muller).
    fn normal_pair(&mut self) -> (f64, f64) {
        let u1 = ((self.next_u64() >> 11) + 1) as f64 * (1.0 / 9_007_199_254_740_992.0); // (0, 1]
        let u2 = self.uniform();
        let r = (-2.0 * dmath::ln(u1)).sqrt();
        let (s, c) = dmath::sin_cos(2.0 * std::f64::consts::PI * u2);
        (r * c, r * s)
    }
    /// Nine standard normals: acc, gyro, mag.
    fn normals9(&mut self) -> [f64; 9] {
        let mut n = [0.0; 9];
        for i in 0..5 {
            let (a, b) = self.normal_pair();
            n[2 * i] = a;
            if 2 * i + 1 < 9 {
                n[2 * i + 1] = b;
            }
        }
        n
    }
}

/// Transcendental functions from IEEE basic operations only (+ − × ÷ √), so
/// that they give the same bits on every platform (the platform libm need not).
/// Accurate to a few ulp over the ranges used here.
pub mod dmath {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, SQRT_2};

    // π/2 in three 33-bit parts (fdlibm).
    const PIO2_1: f64 = 1.570_796_326_734_125_6;
    const PIO2_2: f64 = 6.077_100_506_303_966e-11;
    const PIO2_3: f64 = 2.022_266_248_711_166_5e-21;
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;

    /// Taylor kernels on [−π/4, π/4].
    fn sin_kernel(r: f64) -> f64 {
        const C: [f64; 8] = [
            -1.0 / 6.0,
            1.0 / 120.0,
            -1.0 / 5040.0,
            1.0 / 362_880.0,
            -1.0 / 39_916_800.0,
            1.0 / 6_227_020_800.0,
            -1.0 / 1_307_674_368_000.0,
            1.0 / 355_687_428_096_000.0,
        ];
        let z = r * r;
        let mut p = C[7];
        for c in C[..7].iter().rev() {
            p = c + z * p;
        }
        r + r * z * p
    }

    fn cos_kernel(r: f64) -> f64 {
        const C: [f64; 9] = [
            -1.0 / 2.0,
            1.0 / 24.0,
            -1.0 / 720.0,
            1.0 / 40_320.0,
            -1.0 / 3_628_800.0,
            1.0 / 479_001_600.0,
            -1.0 / 87_178_291_200.0,
            1.0 / 20_922_789_888_000.0,
            -1.0 / 6_402_373_705_728_000.0,
        ];
        let z = r * r;
        let mut p = C[8];
        for c in C[..8].iter().rev() {
            p = c + z * p;
        }
        1.0 + z * p
    }

    /// `(sin x, cos x)`. Best for |x| below about 1e6.
    pub fn sin_cos(x: f64) -> (f64, f64) {
        if !x.is_finite() {
            return (f64::NAN, f64::NAN);
        }
        if x.abs() <= FRAC_PI_4 {
            return (sin_kernel(x), cos_kernel(x));
        }
        let k = (x * (2.0 / PI)).round();
        let r = ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3;
        let (s, c) = (sin_kernel(r), cos_kernel(r));
        match (k as i64).rem_euclid(4) {
            0 => (s, c),
            1 => (c, -s),
            2 => (-s, -c),
            _ => (-c, s),
        }
    }

    pub fn sin(x: f64) -> f64 {
        sin_cos(x).0
    }

    pub fn cos(x: f64) -> f64 {
        sin_cos(x).1
    }

    /// Natural logarithm.
    pub fn ln(x: f64) -> f64 {
        if x.is_nan() || x < 0.0 {
            return f64::NAN;
        }
        if x == 0.0 {
            return f64::NEG_INFINITY;
        }
        if x.is_infinite() {
            return x;
        }
        let (x, e_adj) = if x < f64::MIN_POSITIVE { (x * 18_014_398_509_481_984.0, -54) } else { (x, 0) };
        let bits = x.to_bits();
        let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023 + e_adj;
        let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
        if m > SQRT_2 {
            m *= 0.5;
            e += 1;
        }
        let z = (m - 1.0) / (m + 1.0);
        let z2 = z * z;
        // 2 atanh z = 2 (z + z³/3 + z⁵/5 + …), |z| ≤ 0.1716.
        let mut p = 2.0 / 27.0;
        for n in (1..=12).rev() {
            p = 2.0 / (2 * n + 1) as f64 + z2 * p;
        }
        let series = 2.0 * z + z * z2 * p;
        let ef = e as f64;
        ef * LN2_HI + (series + ef * LN2_LO)
    }

    /// Arctangent.
    pub fn atan(t: f64) -> f64 {
        if t.is_nan() {
            return t;
        }
        let neg = t < 0.0;
        let a = t.abs();
        let (base, mut u) = if a > 1.0 { (FRAC_PI_2, -1.0 / a) } else { (0.0, a) };
        // Three argument halvings: atan u = 2 atan(u / (1 + √(1 + u²))).
        for _ in 0..3 {
            u /= 1.0 + (1.0 + u * u).sqrt();
        }
        let z = u * u;
        let mut p = -1.0 / 21.0;
        for n in (1..=9).rev() {
            let c = 1.0 / (2 * n + 1) as f64;
            p = if n % 2 == 1 { -c } else { c } + z * p;
        }
        let r = base + 8.0 * (u + u * z * p);
        if neg {
            -r
        } else {
            r
        }
    }

    /// Angle of the point (x, y), in (−π, π].
    pub fn atan2(y: f64, x: f64) -> f64 {
        if x.is_nan() || y.is_nan() {
            return f64::NAN;
        }
        if x == 0.0 {
            return if y > 0.0 {
                FRAC_PI_2
            } else if y < 0.0 {
                -FRAC_PI_2
            } else {
                0.0
            };
        }
        let a = atan(y / x);
        if x > 0.0 {
            a
        } else if y >= 0.0 {
            a + PI
        } else {
            a - PI
        }
    }
}

// ---------------------------------------------------------------------------
// Small linear algebra on arrays (plain IEEE operations, no FMA)

type V3 = [f64; 3];
type M3 = [[f64; 3]; 3];
const IDENTITY3: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
/// `m v`.
fn mv(m: M3, v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}
/// `mᵀ v`.
fn mtv(m: M3, v: V3) -> V3 {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}
fn transpose(m: M3) -> M3 {
    [[m[0][0], m[1][0], m[2][0]], [m[0][1], m[1][1], m[2][1]], [m[0][2], m[1][2], m[2][2]]]
}
fn mm(a: M3, b: M3) -> M3 {
    let bt = transpose(b);
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| dot(a[i], bt[j])))
}

/// Unit quaternion (w, x, y, z).
#[derive(Debug, Clone, Copy)]
struct Quat {
    w: f64,
    x: f64,
    y: f64,
    z: f64,
}

impl Quat {
    const IDENTITY: Quat = Quat { w: 1.0, x: 0.0, y: 0.0, z: 0.0 };

    /// Rotation by `angle` (rad) about the unit `axis`.
    fn from_axis_angle(axis: V3, angle: f64) -> Quat {
        let (s, c) = dmath::sin_cos(angle / 2.0);
        Quat { w: c, x: axis[0] * s, y: axis[1] * s, z: axis[2] * s }
    }
    /// Hamilton product `self · b` (apply `b` first).
    fn mul(self, b: Quat) -> Quat {
        let a = self;
        Quat {
            w: a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
            x: a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
            y: a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
            z: a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
        }
    }
    fn conj(self) -> Quat {
        Quat { w: self.w, x: -self.x, y: -self.y, z: -self.z }
    }
    fn to_m3(self) -> M3 {
        let n = (self.w * self.w + self.x * self.x + self.y * self.y + self.z * self.z).sqrt();
        let (w, x, y, z) = (self.w / n, self.x / n, self.y / n, self.z / n);
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    }
}

// ---------------------------------------------------------------------------

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    fn m3(m: [[f64; 3]; 3]) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| m[i][j])
    }
    fn v3(v: [f64; 3]) -> Vector3<f64> {
        Vector3::new(v[0], v[1], v[2])
    }
    fn angle_deg(r: &Matrix3<f64>) -> f64 {
        ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
    }
    /// No noise, no intrinsic errors.
    fn ideal_cfg() -> SimConfig {
        SimConfig {
            hard_iron_ut: 0.0,
            gain_error: 0.0,
            mag_noise_ut: 0.0,
            acc_bias: 0.0,
            acc_scale_error: 0.0,
            acc_noise: 0.0,
            gyro_bias_dps: 0.0,
            gyro_scale_error: 0.0,
            gyro_noise_dps: 0.0,
            ..SimConfig::default()
        }
    }
    /// A short stream for the stream tests.
    fn short(cfg: SimConfig) -> SimConfig {
        SimConfig { poses: 5, hold_s: 0.5, move_s: 0.5, sweep_s: 6.0, rate_hz: 50.0, ..cfg }
    }
    fn text(b: &[u8]) -> &str {
        std::str::from_utf8(b).unwrap()
    }

    #[test]
    fn fault_options_change_only_what_they_model() {
        let base = short(SimConfig::default());
        let sim0 = Simulator::new(base.clone()).unwrap();
        let at = |sim: &Simulator, c: u64| sim.samples_at(c);
        let cycles = sim0.cycles();
        // MPU-9250 axes: every magnetometer reading is Cᵀ of the same
        // reading with the same axes, once hard iron, gain and noise are off.
        let clean = SimConfig { hard_iron_ut: 0.0, gain_error: 0.0, mag_noise_ut: 0.0, ..base.clone() };
        let same = Simulator::new(clean.clone()).unwrap();
        let mpu = Simulator::new(SimConfig { mag_axes: MagAxes::Mpu9250, ..clean }).unwrap();
        let c = m3(MagAxes::Mpu9250.to_acc());
        assert!((c.determinant() - 1.0).abs() < 1e-12);
        assert!((m3(MagAxes::MirroredX.to_acc()).determinant() + 1.0).abs() < 1e-12);
        for cyc in [0, cycles / 2, cycles - 1] {
            for (a, b) in at(&same, cyc).iter().zip(at(&mpu, cyc)) {
                let want = c.transpose() * v3(a.mag.unwrap());
                assert!((v3(b.mag.unwrap()) - want).norm() < 1e-9);
                assert_eq!(a.acc, b.acc);
            }
        }
        assert_eq!(mpu.truth().mag_alignment.as_ref().unwrap()[2], MagAxes::Mpu9250.to_acc());
        assert!(sim0.truth().mag_alignment.is_none());
        // Units scale the written values and nothing else.
        let mg = Simulator::new(SimConfig { mag_units: MagUnits::MilliGauss, acc_units: AccUnits::G, ..base.clone() }).unwrap();
        for (a, b) in at(&sim0, cycles / 3).iter().zip(at(&mg, cycles / 3)) {
            assert!((v3(b.mag.unwrap()) - v3(a.mag.unwrap()) * 10.0).norm() < 1e-9);
            assert!((v3(b.acc.unwrap()) - v3(a.acc.unwrap()) / STANDARD_GRAVITY).norm() < 1e-12);
        }
        // Alignment: each sensor's own rotation, of the angle asked for.
        let al = Simulator::new(SimConfig { mag_alignment_deg: 2.0, ..base.clone() }).unwrap();
        for a in al.truth().mag_alignment.as_ref().unwrap() {
            let ang = crate::solve::rotation_angle_deg(&m3(*a));
            assert!((1.0 - 1e-9..=2.0 + 1e-9).contains(&ang), "{ang}");
        }
        // A slip turns sensor 2 by 1.5° after hold 1 and leaves hold 0 alone.
        let sl = Simulator::new(SimConfig { slip: Some(SlipConfig { sensor: 2, after_pose: 1, angle_deg: 1.5 }), ..base.clone() }).unwrap();
        let t = sl.truth();
        let before = t.rotations_before_slip.as_ref().unwrap();
        assert_eq!(before[2], sim0.truth().rotations[2]);
        let ang = crate::solve::angle_between_deg(&m3(before[2]), &m3(t.rotations[2]));
        assert!((ang - 1.5).abs() < 1e-9, "{ang}");
        assert_eq!(t.rotations[1], sim0.truth().rotations[1]);
        assert_eq!(at(&sl, 0), at(&sim0, 0));
        assert_ne!(at(&sl, cycles - 1)[2], at(&sim0, cycles - 1)[2]);
        assert_eq!(at(&sl, cycles - 1)[1], at(&sim0, cycles - 1)[1]);
        // Dead and saturated.
        let bad = Simulator::new(SimConfig {
            dead: Some(FaultAt { sensor: 1, quantity: SimQuantity::Gyroscope }),
            saturated: Some(FaultAt { sensor: 3, quantity: SimQuantity::Magnetometer }),
            ..base.clone()
        })
        .unwrap();
        let s = at(&bad, 7);
        assert_eq!(s[1].gyro, Some([0.0; 3]));
        assert_eq!(s[3].mag, Some([SATURATION[0], -SATURATION[0], SATURATION[0]]));
        assert_eq!(s[2], at(&sim0, 7)[2]);
        // Out of range.
        for c in [
            SimConfig { slip: Some(SlipConfig { sensor: 9, after_pose: 1, angle_deg: 1.0 }), ..base.clone() },
            SimConfig { slip: Some(SlipConfig { sensor: 1, after_pose: 4, angle_deg: 1.0 }), ..base.clone() },
            SimConfig { dead: Some(FaultAt { sensor: 6, quantity: SimQuantity::Gyroscope }), ..base.clone() },
            SimConfig { mag_units: MagUnits::NanoTesla, format: SimFormat::MotioncalRaw, ..base.clone() },
            SimConfig { mag_alignment_deg: -1.0, ..base.clone() },
        ] {
            assert_eq!(c.validate().unwrap_err().kind, ErrorKind::BadConfig);
        }
    }

    #[test]
    fn dmath_matches_std() {
        let mut x = -200.0;
        while x < 200.0 {
            let (s, c) = dmath::sin_cos(x);
            assert!((s - x.sin()).abs() < 1e-15 * (1.0 + x.abs()), "sin {x}");
            assert!((c - x.cos()).abs() < 1e-15 * (1.0 + x.abs()), "cos {x}");
            x += 0.01237;
        }
        for &x in &[1e-300, 1e-20, 1e-5, 0.3, 0.7, 1.0, 1.4, 2.0, 3.0, 10.0, 1e10, 1e300, 5e-324] {
            assert!((dmath::ln(x) - x.ln()).abs() <= 2e-16 * x.ln().abs().max(1.0), "ln {x}");
        }
        let mut u = 1e-6;
        while u <= 1.0 {
            assert!((dmath::ln(u) - u.ln()).abs() < 1e-15 * u.ln().abs().max(1.0), "ln {u}");
            u *= 1.0137;
        }
        for i in 0..400 {
            let a = -3.1 + i as f64 * 0.0155;
            for r in [1e-3, 1.0, 7.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                assert!((dmath::atan2(y, x) - y.atan2(x)).abs() < 1e-15, "atan2 {y} {x}");
            }
        }
        assert_eq!(dmath::atan2(0.0, -1.0), std::f64::consts::PI);
        assert_eq!(dmath::atan2(1.0, 0.0), std::f64::consts::FRAC_PI_2);
        assert!((dmath::atan(1e12) - 1e12f64.atan()).abs() < 1e-15);
    }

    #[test]
    fn prng_is_fixed_and_normals_are_standard() {
        // SplitMix64 reference values for seed 1234567.
        let mut r = SplitMix64::new(1234567);
        assert_eq!(r.next_u64(), 6457827717110365317);
        assert_eq!(r.next_u64(), 3203168211198807973);
        let mut r = SplitMix64::new(7);
        let n = 40_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n / 2 {
            let (a, b) = r.normal_pair();
            s += a + b;
            s2 += a * a + b * b;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!((var - 1.0).abs() < 0.03, "var {var}");
    }

    #[test]
    fn truth_rotations_are_proper() {
        for seed in 1..6 {
            let cfg = SimConfig { seed, misalignment_deg: 30.0, ..SimConfig::default() };
            let sim = Simulator::new(cfg).unwrap();
            let t = sim.truth();
            assert_eq!(t.rotations.len(), 6);
            for k in 0..6 {
                for m in [m3(t.rotations[k]), m3(t.mounting[k])] {
                    assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
                    assert!((m.determinant() - 1.0).abs() < 1e-12);
                }
                assert!((t.rotation(0, k) - m3(t.rotations[k])).norm() < 1e-15);
                let r2k = t.rotation(2, k);
                assert!((r2k - m3(t.mounting[2]).transpose() * m3(t.mounting[k])).norm() < 1e-14);
                // Symmetric intrinsic matrices.
                assert!((m3(t.mag_gain[k]) - m3(t.mag_gain[k]).transpose()).norm() == 0.0);
                assert!((m3(t.acc_scale[k]) - m3(t.acc_scale[k]).transpose()).norm() == 0.0);
            }
            assert!((m3(t.rotations[0]) - Matrix3::identity()).norm() < 1e-12);
        }
    }

    #[test]
    fn misalignment_within_range_and_turned_sensor_is_90_deg_away() {
        for seed in 1..20 {
            let cfg = SimConfig { seed, misalignment_min_deg: 2.0, misalignment_deg: 6.0, ..SimConfig::default() };
            let t = Simulator::new(cfg).unwrap().truth().clone();
            for k in 0..6 {
                let a = angle_deg(&m3(t.mounting[k]));
                assert!((2.0 - 1e-6..=6.0 + 1e-6).contains(&a), "seed {seed} sensor {k}: {a}");
            }
            let cfg = SimConfig { seed, misalignment_deg: 3.0, turned_sensor: Some(3), ..SimConfig::default() };
            let t = Simulator::new(cfg).unwrap().truth().clone();
            for k in 0..6 {
                let a = angle_deg(&m3(t.rotations[k]));
                if k == 3 {
                    assert!((a - 90.0).abs() <= 6.0 + 1e-6, "turned: {a}");
                    // The turn is about the rod axis: the sensor's z stays near the rod's z.
                    let z = m3(t.mounting[k]) * Vector3::z();
                    assert!(z.z > 6f64.to_radians().cos() - 1e-9);
                } else {
                    assert!(a <= 6.0 + 1e-6, "{k}: {a}");
                }
            }
        }
    }

    #[test]
    fn zero_error_still_samples_satisfy_x_ref_equals_r_x_k() {
        for motion in [Motion::Random, Motion::YawOnly, Motion::Sweep] {
            let cfg = short(SimConfig { motion, misalignment_deg: 20.0, seed: 3, ..ideal_cfg() });
            let sim = Simulator::new(cfg).unwrap();
            let t = sim.truth().clone();
            let mut checked = 0;
            for c in (0..sim.cycles()).step_by(3) {
                let s = sim.samples_at(c);
                if sim.rod_state(c).hold.is_none() {
                    continue;
                }
                checked += 1;
                for k in 0..6 {
                    let r = m3(t.rotations[k]);
                    let dm = v3(s[0].mag.unwrap()) - r * v3(s[k].mag.unwrap());
                    let da = v3(s[0].acc.unwrap()) - r * v3(s[k].acc.unwrap());
                    assert!(dm.norm() < 1e-9 && da.norm() < 1e-9, "{motion:?} c {c} k {k}: {dm} {da}");
                    assert!((v3(s[k].acc.unwrap()).norm() - STANDARD_GRAVITY).abs() < 1e-9);
                    assert!((v3(s[k].mag.unwrap()).norm() - norm(DEFAULT_FIELD_UT)).abs() < 1e-9);
                }
            }
            assert!(checked > 20);
        }
    }

    #[test]
    fn gyro_reads_bias_plus_noise_during_holds() {
        let cfg = short(SimConfig { gyro_noise_dps: 0.0, ..SimConfig::default() });
        let sim = Simulator::new(cfg).unwrap();
        let t = sim.truth().clone();
        for c in 0..sim.cycles() {
            if sim.rod_state(c).hold.is_some() {
                for s in sim.samples_at(c) {
                    assert_eq!(s.gyro.unwrap(), t.gyro_bias_dps[s.sensor as usize]);
                }
            }
        }
        // With noise: the mean over a hold is the bias, the spread the noise.
        let cfg = SimConfig { poses: 2, hold_s: 20.0, ..SimConfig::default() };
        let sim = Simulator::new(cfg.clone()).unwrap();
        let t = sim.truth().clone();
        let (a, b) = t.pose_times_ms[0];
        let cycles: Vec<u64> = (0..sim.cycles()).filter(|&c| (a..b).contains(&(c as f64 * 10.0))).collect();
        let n = cycles.len() as f64;
        let mut sum = [[0.0; 3]; 6];
        let mut sq = [[0.0; 3]; 6];
        for &c in &cycles {
            for s in sim.samples_at(c) {
                let g = s.gyro.unwrap();
                for i in 0..3 {
                    sum[s.sensor as usize][i] += g[i];
                    sq[s.sensor as usize][i] += g[i] * g[i];
                }
            }
        }
        let sd = cfg.gyro_noise_dps;
        for k in 0..6 {
            for i in 0..3 {
                let mean = sum[k][i] / n;
                let var = sq[k][i] / n - mean * mean;
                assert!((mean - t.gyro_bias_dps[k][i]).abs() < 5.0 * sd / n.sqrt());
                assert!((var.sqrt() - sd).abs() < 0.1 * sd);
            }
        }
    }

    #[test]
    fn iron_near_the_floor_disturbs_the_bottom_sensor_only() {
        // The rod turns about its middle, so in the poses where it is upside
        // down the top sensor comes near the floor too. Over the upright poses
        // the bottom sensor sweeps past the iron while the top one stays >1 m away.
        let cfg = SimConfig { iron: Some(IronConfig::default()), poses: 24, ..ideal_cfg() };
        let (mags, _, truth) = pose_vectors(&cfg, false).unwrap();
        let (homog, _, _) = pose_vectors(&SimConfig { iron: None, ..cfg.clone() }, false).unwrap();
        let mut bottom = vec![];
        let mut top = vec![];
        for (i, q) in truth.pose_rotations.iter().enumerate() {
            if q[2][2] > 0.3 {
                bottom.push(norm(mags[i][0]));
                top.push(norm(mags[i][5]));
            }
            for m in &homog[i] {
                assert!((norm(*m) - norm(DEFAULT_FIELD_UT)).abs() < 1e-9);
            }
        }
        let spread = |v: &[f64]| {
            v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
        };
        assert!(bottom.len() >= 6);
        assert!(spread(&bottom) > 1.0, "bottom spread {}", spread(&bottom));
        assert!(spread(&top) < 1.0, "top spread {}", spread(&top));
        // The dipole formula: on the axis 0.2·m/r³, across it −0.1·m/r³.
        let b = dipole_field_ut([0.0, 0.0, 0.5], [0.0, 0.0, 2.0]);
        assert!((b[2] - 0.2 * 2.0 / 0.125).abs() < 1e-12 && b[0] == 0.0);
        let b = dipole_field_ut([0.5, 0.0, 0.0], [0.0, 0.0, 2.0]);
        assert!((b[2] + 0.1 * 2.0 / 0.125).abs() < 1e-12);
        // `iron: true` is the default iron.
        let c: SimConfig = serde_json::from_str(r#"{"iron": true}"#).unwrap();
        assert_eq!(c.iron, Some(IronConfig::default()));
        assert!((norm(IronConfig::default().moment_am2) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn yaw_only_keeps_gravity_constant_in_the_rod_frame() {
        let cfg = SimConfig { poses: 8, ..short(SimConfig { motion: Motion::YawOnly, ..ideal_cfg() }) };
        let sim = Simulator::new(cfg).unwrap();
        let t = sim.truth().clone();
        let mut headings = vec![];
        for c in 0..sim.cycles() {
            let st = sim.rod_state(c);
            assert!((st.rotation[2][2] - 1.0).abs() < 1e-12);
            for s in sim.samples_at(c) {
                let k = s.sensor as usize;
                let expect = m3(t.mounting[k]).transpose() * Vector3::new(0.0, 0.0, STANDARD_GRAVITY);
                assert!((v3(s.acc.unwrap()) - expect).norm() < 1e-9, "moving or not, gravity is fixed");
            }
            if st.hold.is_some() {
                headings.push(dmath::atan2(st.rotation[1][0], st.rotation[0][0]));
            }
        }
        // Headings spread over the circle: the mean unit vector is short.
        let (sx, sy) = headings.iter().fold((0.0, 0.0), |(x, y), h| (x + h.cos(), y + h.sin()));
        assert!((sx * sx + sy * sy).sqrt() / (headings.len() as f64) < 0.3);
    }

    #[test]
    fn random_poses_span_three_dimensions() {
        for seed in 1..12 {
            for poses in [6, 12, 30] {
                let cfg = SimConfig { seed, poses, ..SimConfig::default() };
                let t = Simulator::new(cfg).unwrap().truth().clone();
                let mut d = nalgebra::DMatrix::<f64>::zeros(3, poses);
                for (i, q) in t.pose_rotations.iter().enumerate() {
                    // Gravity direction (up) in the rod frame: Qᵀ ez.
                    d.set_column(i, &Vector3::new(q[2][0], q[2][1], q[2][2]));
                }
                let sv = d.singular_values();
                let min = sv.iter().cloned().fold(f64::MAX, f64::min);
                assert!(min / (poses as f64).sqrt() > 0.4, "seed {seed} poses {poses}: {sv}");
                // Pose 0 is the most upright.
                assert!(t.pose_rotations.iter().all(|q| q[2][2] <= t.pose_rotations[0][2][2]));
            }
        }
    }

    #[test]
    fn same_seed_same_bytes_and_chunks_equal_the_whole() {
        for motion in [Motion::Random, Motion::YawOnly, Motion::Sweep] {
            for format in [SimFormat::Long, SimFormat::Wide, SimFormat::MotioncalRaw] {
                let cfg = short(SimConfig { motion, format, sensors: 4, ..SimConfig::default() });
                let all = Simulator::new(cfg.clone()).unwrap().generate_all();
                assert_eq!(all, Simulator::new(cfg.clone()).unwrap().generate_all());
                let other = Simulator::new(SimConfig { seed: 2, ..cfg.clone() }).unwrap().generate_all();
                assert_ne!(all, other);
                let mut sim = Simulator::new(cfg.clone()).unwrap();
                let mut chunked = Vec::new();
                let steps = [0.0, 13.7, 1.0, 250.0, -5.0, f64::NAN, 33.3, 1000.0];
                let mut i = 0;
                while !sim.is_done() {
                    sim.next_chunk(steps[i % steps.len()], &mut chunked);
                    i += 1;
                }
                assert_eq!(chunked, all, "{motion:?} {format:?}");
                let mut after = Vec::new();
                sim.next_chunk(1000.0, &mut after);
                assert!(after.is_empty());
            }
        }
    }

    #[test]
    fn long_and_wide_layout() {
        let cfg = short(SimConfig { sensors: 3, ..SimConfig::default() });
        let sim0 = Simulator::new(cfg.clone()).unwrap();
        let all = Simulator::new(cfg.clone()).unwrap().generate_all();
        let lines: Vec<&str> = text(&all).lines().collect();
        assert!(lines[0].starts_with("# rodcal simulate seed=1 "));
        assert_eq!(lines[1], V1_HEADER);
        assert_eq!(lines.len() as u64, 2 + 3 * sim0.cycles());
        assert_eq!(sim0.cycles() as f64, sim0.duration_ms() / 20.0);
        let mut last_t = -1.0;
        for (i, l) in lines[2..].iter().enumerate() {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 11);
            let t: f64 = f[0].parse().unwrap();
            assert_eq!(f[1], (i % 3).to_string());
            if i % 3 == 0 {
                assert!(t > last_t);
                last_t = t;
            } else {
                assert_eq!(t, last_t);
            }
            assert_eq!(f[2].split('.').nth(1).unwrap().len(), 4);
            assert_eq!(f[5].split('.').nth(1).unwrap().len(), 3);
            assert_eq!(f[8].split('.').nth(1).unwrap().len(), 3);
        }
        // The written numbers are the samples, rounded.
        let s = sim0.samples_at(7);
        let f: Vec<f64> = lines[2 + 7 * 3 + 1].split(',').map(|x| x.parse().unwrap()).collect();
        assert_eq!(f[0], 140.0);
        assert!((f[2] - s[1].acc.unwrap()[0]).abs() <= 0.00005 + 1e-12);
        assert!((f[10] - s[1].mag.unwrap()[2]).abs() <= 0.0005 + 1e-12);

        let wide = Simulator::new(SimConfig { format: SimFormat::Wide, ..cfg }).unwrap().generate_all();
        let lines: Vec<&str> = text(&wide).lines().collect();
        assert!(lines[1].starts_with("t_ms,ax0,ay0,az0,gx0,gy0,gz0,mx0,my0,mz0,ax1,"));
        assert!(lines[1].ends_with(",mz2"));
        assert_eq!(lines.len() as u64, 2 + sim0.cycles());
        assert!(lines[2..].iter().all(|l| l.split(',').count() == 28));
        assert!(lines[3].starts_with("20,"));

        let mut buf = Vec::new();
        push_fixed(&mut buf, -0.00001, 3);
        buf.push(b' ');
        push_fixed(&mut buf, -12.34567, 4);
        buf.push(b' ');
        push_fixed(&mut buf, 0.5, 0);
        buf.push(b' ');
        push_fixed(&mut buf, 1e300, 3);
        assert_eq!(text(&buf), format!("0.000 -12.3457 1 {:.3}", 1e300));
    }

    #[test]
    fn motioncal_raw_scales() {
        let cfg = short(SimConfig { format: SimFormat::MotioncalRaw, ..ideal_cfg() });
        let sim = Simulator::new(cfg.clone()).unwrap();
        let all = Simulator::new(cfg.clone()).unwrap().generate_all();
        let lines: Vec<&str> = text(&all).lines().collect();
        assert_eq!(lines.len() as u64, sim.cycles(), "sensor 0 only, no header");
        for (c, l) in lines.iter().enumerate() {
            let v: Vec<i64> = l.strip_prefix("Raw:").unwrap().split(',').map(|x| x.parse().unwrap()).collect();
            assert_eq!(v.len(), 9);
            let s = sim.samples_at(c as u64)[0];
            let (a, g, m) = (s.acc.unwrap(), s.gyro.unwrap(), s.mag.unwrap());
            for i in 0..3 {
                assert_eq!(v[i], (a[i] / STANDARD_GRAVITY * 8192.0).round() as i64);
                assert_eq!(v[3 + i], (g[i] * 16.0).round() as i64);
                assert_eq!(v[6 + i], (m[i] * 10.0).round() as i64);
            }
            if sim.rod_state(c as u64).hold.is_some() {
                let an = ((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) as f64).sqrt();
                assert!((an - 8192.0).abs() < 3.0);
                let mn = ((v[6] * v[6] + v[7] * v[7] + v[8] * v[8]) as f64).sqrt();
                assert!((mn - 10.0 * norm(DEFAULT_FIELD_UT)).abs() < 3.0);
            }
        }
        let nogyro = Simulator::new(SimConfig { no_gyro: true, ..short(SimConfig { format: SimFormat::MotioncalRaw, ..SimConfig::default() }) })
            .unwrap()
            .generate_all();
        for l in text(&nogyro).lines() {
            let v: Vec<&str> = l[4..].split(',').collect();
            assert_eq!(&v[3..6], &["0", "0", "0"]);
        }
        // The long form leaves the absent gyroscope's fields empty.
        let cfg = short(SimConfig { no_gyro: true, ..SimConfig::default() });
        let long = Simulator::new(cfg.clone()).unwrap().generate_all();
        for l in text(&long).lines().skip(2) {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 11);
            assert_eq!(&f[5..8], &["", "", ""]);
        }
        assert!(Simulator::new(cfg).unwrap().samples_at(3).iter().all(|s| s.gyro.is_none()));
    }

    #[test]
    fn poses_held_equals_cfg_poses() {
        for motion in [Motion::Random, Motion::YawOnly, Motion::Sweep] {
            for poses in [2, 7] {
                let cfg = SimConfig { poses, ..short(SimConfig { motion, ..ideal_cfg() }) };
                let sim = Simulator::new(cfg.clone()).unwrap();
                assert_eq!(sim.truth().poses_held, poses);
                assert_eq!(sim.truth().pose_times_ms.len(), poses);
                // Count the runs of a gyro reading exactly zero in the stream.
                let mut runs = vec![];
                let mut len = 0;
                for c in 0..sim.cycles() {
                    let still = sim.samples_at(c).iter().all(|s| s.gyro.unwrap() == [0.0; 3]);
                    if still {
                        len += 1;
                    } else if len > 0 {
                        runs.push(len);
                        len = 0;
                    }
                }
                if len > 0 {
                    runs.push(len);
                }
                assert_eq!(runs.len(), poses, "{motion:?}");
                // Each run is the hold (25 cycles) plus maybe the first cycle of a move.
                assert!(runs.iter().all(|&r| (25..=26).contains(&r)), "{runs:?}");
            }
        }
    }

    #[test]
    fn kinematics_match_finite_differences() {
        for motion in [Motion::Random, Motion::Sweep] {
            let cfg = short(SimConfig { motion, move_s: 2.0, sweep_s: 20.0, ..ideal_cfg() });
            let sim = Simulator::new(cfg).unwrap();
            let h = 1e-4;
            let mut moving = 0;
            let mut peak: f64 = 0.0;
            for c in (0..sim.cycles()).step_by(7) {
                let t = c as f64 / 50.0;
                let k0 = sim.kin_at(t);
                if k0.hold.is_some() {
                    continue;
                }
                let (km, kp) = (sim.kin_at(t - h), sim.kin_at(t + h));
                if km.hold.is_some() || kp.hold.is_some() {
                    continue;
                }
                moving += 1;
                // ω: Qᵀ dQ/dt = [ω]×.
                let q = m3(k0.q);
                let dq = (m3(kp.q) - m3(km.q)) / (2.0 * h);
                let wx = q.transpose() * dq;
                let w = Vector3::new(wx[(2, 1)], wx[(0, 2)], wx[(1, 0)]);
                assert!((w - v3(k0.w)).norm() < 1e-6 * (1.0 + w.norm()), "{motion:?} ω {w} vs {:?}", k0.w);
                peak = peak.max(w.norm().to_degrees());
                // Kinematic acceleration of each sensor: second difference of its position.
                for s in &sim.sensors {
                    let p = |k: &Kin| v3(mv(k.q, s.r_rod));
                    let acc_fd = (p(&kp) - 2.0 * p(&k0) + p(&km)) / (h * h);
                    let a_kin = add(cross(k0.a, s.r_rod), cross(k0.w, cross(k0.w, s.r_rod)));
                    let acc = q * v3(a_kin);
                    assert!((acc_fd - acc).norm() < 1e-4 * (1.0 + acc.norm()), "{motion:?} a {acc_fd} vs {acc}");
                }
            }
            assert!(moving > 10);
            assert!(peak > 10.0);
        }
    }

    #[test]
    fn sweep_turns_at_20_to_45_dps_through_all_directions() {
        let cfg = SimConfig { motion: Motion::Sweep, rate_hz: 20.0, ..ideal_cfg() };
        let sim = Simulator::new(cfg.clone()).unwrap();
        assert_eq!(sim.duration_ms(), (12.0 * 3.0 + 180.0) * 1000.0);
        let mut ups = vec![];
        let mut rates = vec![];
        for c in (0..sim.cycles()).step_by(10) {
            let st = sim.rod_state(c);
            if st.hold.is_some() {
                continue;
            }
            let r = norm(st.omega_rod_dps);
            let tau = (st.t_ms / 1000.0) % (cfg.hold_s + 180.0 / 11.0) - cfg.hold_s;
            if tau > SWEEP_RAMP_S && tau < 180.0 / 11.0 - SWEEP_RAMP_S {
                rates.push(r);
            }
            ups.push(Vector3::new(st.rotation[2][0], st.rotation[2][1], st.rotation[2][2]));
        }
        let (lo, hi) = rates.iter().fold((f64::MAX, f64::MIN), |(a, b), &r| (a.min(r), b.max(r)));
        assert!(lo >= 19.0 && hi <= 45.0, "{lo} {hi}");
        let ups = nalgebra::DMatrix::<f64>::from_fn(3, ups.len(), |i, j| ups[j][i]);
        let sv = ups.singular_values();
        let min = sv.iter().cloned().fold(f64::MAX, f64::min);
        assert!(min / (ups.ncols() as f64).sqrt() > 0.4, "{sv}");
    }

    #[test]
    fn pose_vectors_match_the_stream() {
        let cfg = short(SimConfig { mag_noise_ut: 0.0, acc_noise: 0.0, iron: Some(IronConfig::default()), ..SimConfig::default() });
        let (mags, accs, truth) = pose_vectors(&cfg, false).unwrap();
        let sim = Simulator::new(cfg.clone()).unwrap();
        assert_eq!(&truth, sim.truth());
        for (i, &(a, _)) in truth.pose_times_ms.iter().enumerate() {
            let c = (a / 20.0) as u64 + 3;
            for s in sim.samples_at(c) {
                let k = s.sensor as usize;
                assert!((v3(s.mag.unwrap()) - v3(mags[i][k])).norm() < 1e-12);
                assert!((v3(s.acc.unwrap()) - v3(accs[i][k])).norm() < 1e-12);
            }
        }
        let noisy_cfg = SimConfig { mag_noise_ut: 0.3, acc_noise: 0.02, ..cfg };
        let (nm, na, _) = pose_vectors(&noisy_cfg, true).unwrap();
        let dm = v3(nm[1][2]) - v3(mags[1][2]);
        assert!(dm.norm() > 0.0 && dm.norm() < 0.3);
        assert!((v3(na[1][2]) - v3(accs[1][2])).norm() < 0.02);
    }

    #[test]
    fn config_serde_and_validation() {
        let d: SimConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(d, SimConfig::default());
        let c: SimConfig = serde_json::from_str(
            r#"{"seed": 9, "motion": "yaw_only", "format": "motioncal_raw", "iron": {"position_m": [1, 0, 0.2]}, "turned_sensor": 2}"#,
        )
        .unwrap();
        assert_eq!(c.motion, Motion::YawOnly);
        assert_eq!(c.format, SimFormat::MotioncalRaw);
        assert_eq!(c.iron.as_ref().unwrap().position_m, [1.0, 0.0, 0.2]);
        assert_eq!(c.iron.as_ref().unwrap().moment_am2, IronConfig::default().moment_am2);
        for s in [r#"{"iron": false}"#, r#"{"iron": null}"#] {
            assert_eq!(serde_json::from_str::<SimConfig>(s).unwrap().iron, None);
        }
        let back: SimConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        assert!(serde_json::from_str::<SimConfig>(r#"{"sedd": 1}"#).is_err());
        assert!(serde_json::from_str::<SimConfig>(r#"{"iron": {"pos": [0,0,0]}}"#).is_err());
        assert!(serde_json::from_str::<SimConfig>(r#"{"iron": 3}"#).is_err());
        assert!(serde_json::from_str::<SimConfig>(r#"{"motion": "spin"}"#).is_err());
        let truth_json = serde_json::to_string(Simulator::new(SimConfig::default()).unwrap().truth()).unwrap();
        assert!(truth_json.contains("\"rotations\":[[[1.0,0.0,0.0]"));

        let bad = |c: SimConfig, field: &str| {
            let e = c.validate().unwrap_err();
            assert_eq!(e.kind, ErrorKind::BadConfig);
            assert!(e.context.contains(field), "{} lacks {field}", e.context);
            assert!(Simulator::new(c).is_err());
        };
        let d = SimConfig::default;
        bad(SimConfig { sensors: 0, ..d() }, "sensors");
        bad(SimConfig { sensors: 7, ..d() }, "sensors");
        bad(SimConfig { heights_m: vec![0.1, 0.2], ..d() }, "heights_m");
        bad(SimConfig { heights_m: vec![0.1, 0.2, 0.3, 0.4, 0.5, 2.5], ..d() }, "heights_m[5]");
        bad(SimConfig { rod_length_m: 2.5, ..d() }, "rod_length_m");
        bad(SimConfig { rod_length_m: 1.0, ..d() }, "heights_m[4]");
        bad(SimConfig { pivot_height_m: -0.1, ..d() }, "pivot_height_m");
        bad(SimConfig { misalignment_min_deg: 6.0, ..d() }, "misalignment_min_deg");
        bad(SimConfig { misalignment_deg: f64::NAN, ..d() }, "misalignment_deg");
        bad(SimConfig { turned_sensor: Some(6), ..d() }, "turned_sensor");
        bad(SimConfig { gain_error: 0.5, ..d() }, "gain_error");
        bad(SimConfig { mag_noise_ut: -1.0, ..d() }, "mag_noise_ut");
        bad(SimConfig { field_ut: [0.0, f64::INFINITY, 0.0], ..d() }, "field_ut[1]");
        bad(SimConfig { iron: Some(IronConfig { position_m: [0.0, 0.0, 0.065], ..IronConfig::default() }), ..d() }, "iron.position_m");
        bad(SimConfig { poses: 0, ..d() }, "poses");
        bad(SimConfig { poses: 1, motion: Motion::Sweep, ..d() }, "poses");
        bad(SimConfig { rate_hz: 0.0, ..d() }, "rate_hz");
        bad(SimConfig { rate_hz: 2000.0, ..d() }, "rate_hz");
        bad(SimConfig { hold_s: 0.001, ..d() }, "hold_s");
        bad(SimConfig { move_s: 0.0, ..d() }, "move_s");
        bad(SimConfig { poses: 100_000, hold_s: 86_400.0, ..d() }, "1e7");
        // Fewer sensors than heights is fine; one sensor alone too.
        let one = Simulator::new(SimConfig { sensors: 1, poses: 1, ..d() }).unwrap();
        assert_eq!(one.truth().rotations.len(), 1);
        assert_eq!(one.duration_ms(), 3000.0);
    }

    #[test]
    fn eight_hours_stream_in_bounded_chunks() {
        let cfg = SimConfig { poses: 2880, hold_s: 5.0, move_s: 5.0, ..SimConfig::default() };
        let mut sim = Simulator::new(cfg).unwrap();
        assert!((sim.duration_ms() - (8.0 * 3600.0 * 1000.0 - 5000.0)).abs() < 1e-6);
        let mut out = Vec::new();
        sim.next_chunk(1000.0, &mut out);
        assert_eq!(text(&out).lines().count(), 2 + 100 * 6);
        out.clear();
        sim.next_chunk(500.0, &mut out);
        assert_eq!(text(&out).lines().count(), 50 * 6);
        assert!(!sim.is_done());
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        #[test]
        fn any_seed_gives_proper_truth_and_finite_poses(seed in 0u64..u64::MAX, mis in 0.0f64..90.0, poses in 1usize..40, sensors in 1usize..=6) {
            let cfg = SimConfig { seed, misalignment_deg: mis, poses, sensors, ..SimConfig::default() };
            let (mags, accs, truth) = pose_vectors(&cfg, true).unwrap();
            proptest::prop_assert_eq!(mags.len(), poses);
            for k in 0..sensors {
                let r = m3(truth.rotations[k]);
                proptest::prop_assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
                proptest::prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
                proptest::prop_assert!(angle_deg(&m3(truth.mounting[k])) <= mis + 1e-6);
            }
            for row in mags.iter().chain(accs.iter()) {
                proptest::prop_assert!(row.iter().all(|v| v.iter().all(|x| x.is_finite())));
            }
        }
    }
}

//! The simulator's settings ([`SimConfig`]): motion, formats, the sensors'
//! errors and noises, the iron object and the fault options; their defaults
//! and their validation.

#[allow(unused_imports)]
use super::*;

/// Default sensor heights above the rod's bottom end, m (denser near the floor).
pub const DEFAULT_HEIGHTS_M: [f64; MAX_SENSORS] = [0.05, 0.15, 0.30, 0.55, 1.05, 1.90];

/// Default Earth field, µT ENU: about 49 µT, inclination 66° (central Europe).
pub const DEFAULT_FIELD_UT: [f64; 3] = [1.5, 20.0, -44.5];

/// The longest rod, m.
pub const MAX_ROD_LENGTH_M: f64 = 1.97;

/// The smallest distance between the iron object and the sphere a sensor can
/// reach, m (closer, the dipole field diverges).
pub const MIN_IRON_DISTANCE_M: f64 = 0.02;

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
    /// Gyroscope units per deg/s in the long and wide formats: 1 for deg/s,
    /// 16.4 for an InvenSense part's raw counts at ±2000 °/s.
    pub gyro_units_per_dps: f64,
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
            gyro_units_per_dps: 1.0,
            slip: None,
            dead: None,
            saturated: None,
            magnet_pass: None,
        }
    }
}

pub(super) fn deserialize_iron<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Option<IronConfig>, D::Error> {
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

pub(super) fn bad(msg: String) -> Error {
    Error::new(ErrorKind::BadConfig, msg)
}

pub(super) fn check_range(name: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<()> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(bad(format!("{name} must be within {lo}..={hi} {unit}, got {v}")))
    }
}

pub(super) fn check_below(name: &str, v: f64, hi: f64) -> Result<()> {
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
        check_range("gyro_units_per_dps", self.gyro_units_per_dps, 1e-3, 1e3, "units per deg/s")?;
        if self.format == SimFormat::MotioncalRaw
            && (self.mag_units != MagUnits::default() || self.acc_units != AccUnits::default() || self.gyro_units_per_dps != 1.0)
        {
            return Err(bad("mag_units, acc_units and gyro_units_per_dps apply to the long and wide formats; MotionCal Raw: lines have fixed scales".into()));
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

    pub(super) fn move_duration_s(&self) -> f64 {
        match self.motion {
            Motion::Sweep => self.sweep_s / (self.poses.max(2) as f64 - 1.0),
            _ => self.move_s,
        }
    }

    pub(super) fn duration_s(&self) -> f64 {
        let p = self.poses as f64;
        p * self.hold_s + (p - 1.0).max(0.0) * self.move_duration_s()
    }
}

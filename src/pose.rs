//! Static poses: stillness detection on the stream's own timestamps and
//! averaging of each still segment into one pose.
//!
//! A cycle (one sample of every sensor, see [`Cycle`]) is *still* when, for
//! every sensor in it, the gyroscope rate is below
//! [`PoseConfig::gyro_still_dps`] (where the sensor has a gyroscope) and the
//! accelerometer stays within [`PoseConfig::acc_still`] of its recent mean
//! (or within what its noise allows, see [`PoseConfig::still_false_alarm`]).
//! A run of still cycles lasting at least [`PoseConfig::min_still_ms`]
//! becomes one pose, averaged over the run less [`PoseConfig::trim_ms`] at
//! both ends (where the rod is settling). Motion never yields a pose; a long
//! still run yields exactly one. Times come from `t_ms`, never from the
//! clock, so a live rod, a recording and an accelerated replay agree.
//! The gyroscope's rates in deg/s are taken in the unit it sends (rad/s, or
//! raw counts) once the turn its accelerometer shows tells it (see
//! `pose/scale.rs`); before its first pose its noise is the one its
//! successive samples show.
//!
//! May import: `protocol` (the sample type), `solve::quantile` and `solve::turn`, nalgebra
//! (the scale's quaternions) and the crate's constants.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::protocol::Sample;
use crate::MAX_SENSORS;
pub use cycles::CycleBuilder;
use noise::{Chi3Memo, Noise};

/// Stillness and pose settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PoseConfig {
    /// Largest gyroscope rate of a still sensor, in deg/s, counted from its
    /// rate at rest (its bias: the mean rate of its latest pose) and from its
    /// own running mean (so a rate that jumps is motion at once).
    pub gyro_still_dps: f64,
    /// Largest rate at rest a gyroscope may have before its first pose
    /// tells its bias, deg/s, in a sensor without a magnetometer (with one,
    /// the drift of the magnetometer's and the accelerometer's running
    /// means tells a slow turn from a bias, and any bias is allowed): MEMS
    /// zero-rate offsets reach ±5 °/s (MPU-9250 datasheet, ZRO initial
    /// tolerance), hence 10.
    pub gyro_max_rest_dps: f64,
    /// Largest deviation of the accelerometer from its running mean, in m/s²,
    /// or what the accelerometer's noise allows if more (see
    /// [`PoseConfig::still_false_alarm`]).
    pub acc_still: f64,
    /// Time constant of that running mean, in ms.
    pub acc_mean_ms: f64,
    /// Shortest still run that makes a pose, in ms.
    pub min_still_ms: f64,
    /// Left out at each end of a still run, in ms.
    pub trim_ms: f64,
    /// A gap in the timestamps longer than this ends a still run, in ms.
    pub max_gap_ms: f64,
    /// Span averaged by an on-demand capture ("Capture pose"), in ms.
    pub capture_ms: f64,
    /// A still run ends when a sensor's running mean accelerometer moves
    /// this far from where the run began, m/s² (slow turning that each
    /// sample alone does not show)…
    pub acc_drift: f64,
    /// …or its running mean magnetometer this far, µT (the only sign of
    /// slow turning about gravity for a sensor without gyroscope). Either
    /// drift must also stand out of what the noise allows (see
    /// [`PoseConfig::still_false_alarm`]).
    pub mag_drift_ut: f64,
    /// Chance that noise alone ends a held still run, per sensor and per
    /// test (the accelerometer's sample against its running mean, and the
    /// drift of the accelerometer's and the magnetometer's running mean
    /// from where the run began). Each test is made on every cycle of the
    /// run: after `n` cycles a deviation of Gaussian noise is allowed up to
    /// the χ(3) quantile at `still_false_alarm / n` (a union bound over the
    /// run's cycles, whatever their correlation) times its per-axis
    /// standard deviation, which for a noisy part is beyond the fixed
    /// thresholds above. MEMS accelerometers have 90–300 µg/√Hz (BMI160
    /// 180, ICM-20948 230, MPU-9250 300 in their datasheets), 0.01–0.06 m/s²
    /// RMS per axis at bandwidths of 10–220 Hz: against the fixed 0.25 m/s²
    /// alone a 0.05 m/s² part at 200 Hz crosses about once in 4000 samples,
    /// and a hold of 3 s of six such sensors has 3600 of them. 10⁻⁶ per
    /// sensor and test leaves about one split in 10⁵ holds of six sensors.
    pub still_false_alarm: f64,
    /// Memory of each sensor's noise estimate, ms: the per-axis variance of
    /// its accelerometer's and magnetometer's samples about their run's mean,
    /// pooled over the still runs' averaged samples (those `trim_ms` inside
    /// a run, so that a cycle of motion that happens to pass the tests is
    /// not taken for noise), a run's weight falling by e⁻¹ over this much
    /// of later runs. A span of a few holds gives the estimate hundreds of
    /// degrees of freedom at 25 Hz (a variance from the 200 ms of one
    /// running mean has 15, and is often half the true one).
    pub noise_ms: f64,
}

impl Default for PoseConfig {
    fn default() -> Self {
        PoseConfig {
            gyro_still_dps: 3.0,
            gyro_max_rest_dps: 10.0,
            acc_still: 0.25,
            acc_mean_ms: 200.0,
            min_still_ms: 1000.0,
            trim_ms: 150.0,
            max_gap_ms: 250.0,
            capture_ms: 1000.0,
            acc_drift: 0.1,
            mag_drift_ut: 0.5,
            still_false_alarm: 1e-6,
            noise_ms: 10000.0,
        }
    }
}

/// One sample of every sensor that sent one, at one time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Cycle {
    /// Timestamp of the cycle (its first sample), in ms.
    pub t_ms: f64,
    pub samples: [Option<Sample>; MAX_SENSORS],
}

/// How a pose came to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// Detected still segment.
    Auto,
    /// "Capture pose" on demand.
    Manual,
    /// A row group of a pose table.
    Table,
}

/// One sensor's averages in one pose. Vectors in the sensor's frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorPose {
    pub sensor: u8,
    /// Samples averaged (1 for a pose table row).
    pub n: u32,
    /// Mean accelerometer, m/s².
    pub acc: Option<[f64; 3]>,
    /// Standard deviation of the accelerometer samples per axis, m/s² (`None` for a table row).
    pub acc_std: Option<[f64; 3]>,
    /// Mean magnetometer, µT.
    pub mag: Option<[f64; 3]>,
    /// Standard deviation per axis, µT.
    pub mag_std: Option<[f64; 3]>,
    /// Mean gyroscope rate, deg/s (the bias, at rest).
    pub gyro: Option<[f64; 3]>,
    /// Standard deviation per axis, deg/s.
    pub gyro_std: Option<[f64; 3]>,
}

/// A static pose of the rod.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Stable id within a session.
    pub id: u32,
    pub source: PoseSource,
    /// First and last timestamp averaged, ms.
    pub t_start_ms: f64,
    pub t_end_ms: f64,
    /// One entry per sensor present, ascending sensor id.
    pub sensors: Vec<SensorPose>,
}

impl Pose {
    pub fn sensor(&self, s: usize) -> Option<&SensorPose> {
        self.sensors.iter().find(|p| p.sensor as usize == s)
    }
}

/// Running mean and variance of a 3-vector (Welford).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Moments3 {
    pub n: u32,
    pub mean: [f64; 3],
    pub m2: [f64; 3],
}

impl Moments3 {
    pub fn add(&mut self, v: &[f64; 3]) {
        self.n += 1;
        let n = self.n as f64;
        for i in 0..3 {
            let d = v[i] - self.mean[i];
            self.mean[i] += d / n;
            self.m2[i] += d * (v[i] - self.mean[i]);
        }
    }
    pub fn std(&self) -> [f64; 3] {
        if self.n < 2 {
            return [0.0; 3];
        }
        let d = (self.n - 1) as f64;
        [(self.m2[0] / d).sqrt(), (self.m2[1] / d).sqrt(), (self.m2[2] / d).sqrt()]
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct SensorSums {
    acc: Moments3,
    mag: Moments3,
    gyro: Moments3,
}

impl SensorSums {
    fn add(&mut self, s: &Sample) {
        if let Some(a) = &s.acc {
            self.acc.add(a);
        }
        if let Some(m) = &s.mag {
            self.mag.add(m);
        }
        if let Some(g) = &s.gyro {
            self.gyro.add(g);
        }
    }
    fn pose(&self, sensor: u8) -> Option<SensorPose> {
        let n = self.acc.n.max(self.mag.n).max(self.gyro.n);
        if n == 0 {
            return None;
        }
        // Huge (finite) readings can overflow the sums: such a vector is
        // left out of the pose rather than carried as NaN or infinity.
        let finite = |v: &[f64; 3]| v.iter().all(|x| x.is_finite());
        let opt = |m: &Moments3| (m.n > 0 && finite(&m.mean)).then_some(m.mean);
        let opt_std = |m: &Moments3| opt(m).map(|_| m.std()).filter(finite);
        Some(SensorPose {
            sensor,
            n,
            acc: opt(&self.acc),
            acc_std: opt_std(&self.acc),
            mag: opt(&self.mag),
            mag_std: opt_std(&self.mag),
            gyro: opt(&self.gyro),
            gyro_std: opt_std(&self.gyro),
        })
    }
}

/// The pose of each sensor with samples in `sums`, ascending sensor id, in a
/// list of exactly that length. A pose is kept for the whole session (up to
/// `MAX_POSES` of them): collected from a filter, the list would start at 4
/// and double to 8 places for 6 sensors, 400 bytes a pose held for nothing
/// (200 kB at the cap).
fn sensor_poses(sums: &[SensorSums; MAX_SENSORS]) -> Vec<SensorPose> {
    let mut sensors: Vec<SensorPose> = (0..MAX_SENSORS).filter_map(|k| sums[k].pose(k as u8)).collect();
    sensors.shrink_to_fit();
    sensors
}

fn average(cycles: impl Iterator<Item = Cycle>) -> (Vec<SensorPose>, f64, f64) {
    let mut sums = [SensorSums::default(); MAX_SENSORS];
    let (mut t0, mut t1) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in cycles {
        t0 = t0.min(c.t_ms);
        t1 = t1.max(c.t_ms);
        for s in c.samples.iter().flatten() {
            sums[s.sensor as usize % MAX_SENSORS].add(s);
        }
    }
    (sensor_poses(&sums), t0, t1)
}

/// The factor of the unit a vector `v` is most plausibly in, against the
/// protocol's unit, among `units` (units per protocol unit, ascending):
/// the one that brings its length nearest (in ratio) to `typical`. The
/// still thresholds are in µT and m/s²; firmware that sends mG or g would
/// otherwise see every hold as moving, or every move as still. Between two
/// neighbouring units the nearer in ratio changes at their geometric mean,
/// so the squared length is compared with the products of neighbours: no
/// root and no division per unit (each accelerometer asks on every cycle).
fn unit_factor(v: &[f64; 3], typical: f64, units: &[f64]) -> f64 {
    let a2 = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) / (typical * typical);
    if !(a2 > 0.0) || !a2.is_finite() {
        return 1.0;
    }
    let mut best = units[0];
    for w in units.windows(2) {
        if a2 > w[0] * w[1] {
            best = w[1];
        } else {
            break;
        }
    }
    best
}

/// Magnetometer units per µT: G, µT, mG, nT.
const MAG_UNITS: [f64; 4] = [0.01, 1.0, 10.0, 1000.0];
/// Accelerometer units per m/s²: g, m/s², mg.
const ACC_UNITS: [f64; 3] = [1.0 / crate::STANDARD_GRAVITY, 1.0, 1000.0 / crate::STANDARD_GRAVITY];
/// A typical raw magnetometer length, µT (Earth's field plus hard iron).
const TYPICAL_FIELD_UT: f64 = 50.0;

fn dist3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn len3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// A sensor's running means (accelerometer, magnetometer, gyroscope) when
/// a still run has settled.
type RunRef = (Option<[f64; 3]>, Option<[f64; 3]>, Option<[f64; 3]>);

/// Finds still segments in a stream of cycles.
#[derive(Debug, Clone)]
pub struct PoseDetector {
    cfg: PoseConfig,
    /// Running mean of each accelerometer.
    acc_mean: [Option<[f64; 3]>; MAX_SENSORS],
    /// Running mean of each magnetometer.
    mag_mean: [Option<[f64; 3]>; MAX_SENSORS],
    /// Each accelerometer's and magnetometer's noise in the still runs
    /// before the current one (input units).
    acc_noise: [Noise; MAX_SENSORS],
    mag_noise: [Noise; MAX_SENSORS],
    /// Weight of the latest sample in the running means (see `push`).
    alpha: f64,
    /// Cycles of the current still run tested so far (0 when moving).
    run_cycles: u64,
    chi3: Chi3Memo,
    /// The running means when the current run passed its settling time.
    /// (accelerometer, magnetometer, gyroscope).
    run_ref: Option<[RunRef; MAX_SENSORS]>,
    last_t: Option<f64>,
    /// Whether each sensor's gyroscope ever read non-zero (hobby streams send zeros).
    gyro_alive: [bool; MAX_SENSORS],
    /// Running mean of each gyroscope, deg/s.
    gyro_mean: [Option<[f64; 3]>; MAX_SENSORS],
    /// Each gyroscope's rate at rest (the mean of its latest pose), deg/s.
    gyro_rest: [Option<[f64; 3]>; MAX_SENSORS],
    /// The noise each gyroscope's latest pose showed (the length of its
    /// per-axis standard deviations), in its own units: its stillness
    /// tolerance is [`GYRO_NOISE_TOL`] times it, or `gyro_still_dps` in its
    /// units if more (see [`PoseDetector::gyro_tol`]).
    gyro_noise: [f64; MAX_SENSORS],
    /// Each gyroscope's scale, from the turn its accelerometer shows.
    gyro_scale: [scale::GyroScale; MAX_SENSORS],
    /// Each gyroscope's noise before its first pose: half the squared
    /// differences of its successive samples in cycles whose accelerometer
    /// is still (a smooth turn changes little from one sample to the next),
    /// a cycle's weight falling by e⁻¹ over `noise_ms`; and its latest sample.
    gyro_diff_noise: [Noise; MAX_SENSORS],
    gyro_prev: [Option<[f64; 3]>; MAX_SENSORS],
    /// Start of the current still run.
    run_start: Option<f64>,
    /// Cycles of the current run not yet older than `trim_ms`.
    pending: VecDeque<Cycle>,
    /// Committed averages of the current run.
    committed: [SensorSums; MAX_SENSORS],
    committed_t: (f64, f64),
    /// The last `capture_ms` of cycles, for on-demand capture.
    recent: VecDeque<Cycle>,
    /// Whether the latest cycle was still, and for how long the run has lasted.
    still_now: bool,
    /// Whether the latest cycle's gyroscopes disagree on how fast they turn
    /// (see [`PoseDetector::push`]).
    rates_disagree: bool,
    /// Whether the latest cycle has one live gyroscope only.
    lone_gyro: bool,
    /// Whether each sensor's sample in the latest cycle was judged still.
    judged: [bool; MAX_SENSORS],
}

/// Two gyroscopes on one rigid rod read the same rate magnitude, to their
/// scale errors (1–3 % in MEMS datasheets); rates further apart than this
/// fraction of the larger are not one turn.
const RIGID_RATE_SPREAD: f64 = 0.1;

/// Stillness tolerance in multiples of a gyroscope's noise at rest (the
/// length of its per-axis standard deviations): 5 leaves a still sample
/// beyond it less than once in 10⁵ for Gaussian noise.
const GYRO_NOISE_TOL: f64 = 5.0;

/// Cap on cycles buffered for trimming and capture (bounds memory whatever the rate).
const MAX_BUFFERED_CYCLES: usize = 4096;

impl PoseDetector {
    pub fn new(cfg: PoseConfig) -> Self {
        PoseDetector {
            cfg,
            acc_mean: [None; MAX_SENSORS],
            mag_mean: [None; MAX_SENSORS],
            acc_noise: [Noise::default(); MAX_SENSORS],
            mag_noise: [Noise::default(); MAX_SENSORS],
            run_cycles: 0,
            chi3: Chi3Memo::default(),
            alpha: 1.0,
            run_ref: None,
            last_t: None,
            gyro_alive: [false; MAX_SENSORS],
            gyro_mean: [None; MAX_SENSORS],
            gyro_rest: [None; MAX_SENSORS],
            gyro_noise: [0.0; MAX_SENSORS],
            gyro_scale: [scale::GyroScale::new(); MAX_SENSORS],
            gyro_diff_noise: [Noise::default(); MAX_SENSORS],
            gyro_prev: [None; MAX_SENSORS],
            run_start: None,
            pending: VecDeque::new(),
            committed: [SensorSums::default(); MAX_SENSORS],
            committed_t: (f64::INFINITY, f64::NEG_INFINITY),
            recent: VecDeque::new(),
            still_now: false,
            rates_disagree: false,
            lone_gyro: false,
            judged: [false; MAX_SENSORS],
        }
    }

    pub fn config(&self) -> &PoseConfig {
        &self.cfg
    }

    /// deg/s per unit sensor `k`'s gyroscope sends, as the turn its
    /// accelerometer shows tells it (1 until it does: deg/s).
    pub fn gyro_dps_per_unit(&self, k: usize) -> f64 {
        self.gyro_scale.get(k).map_or(1.0, |s| s.dps_per_unit())
    }

    /// A rate of `dps` deg/s in sensor `k`'s gyroscope's units.
    fn gyro_units(&self, k: usize, dps: f64) -> f64 {
        dps / self.gyro_dps_per_unit(k)
    }

    /// Sensor `k`'s gyroscope's stillness tolerance in its own units.
    fn gyro_tol(&self, k: usize) -> f64 {
        (GYRO_NOISE_TOL * self.gyro_noise[k]).max(self.gyro_units(k, self.cfg.gyro_still_dps))
    }

    /// True when the latest cycle was still.
    pub fn is_still(&self) -> bool {
        self.still_now
    }

    /// How long the current still run has lasted, ms (0 when moving).
    pub fn still_for_ms(&self) -> f64 {
        match (self.run_start, self.last_t) {
            (Some(s), Some(t)) if self.still_now => t - s,
            _ => 0.0,
        }
    }

    /// Whether sensor `k`'s sample in the latest cycle pushed was judged
    /// still (false without one).
    pub fn judged_still(&self, k: usize) -> bool {
        self.judged.get(k).copied().unwrap_or(false)
    }

    /// Whether sensor `k`'s gyroscope sample is steady and at rest (true
    /// without a gyroscope).
    fn gyro_sample_still(&self, s: &Sample, k: usize) -> bool {
        if let Some(g) = s.gyro.filter(|_| self.gyro_alive[k]) {
            // Steady (near its running mean) and at its rest rate (or, before
            // the first pose, at a plausible one).
            let mean = self.gyro_mean[k].unwrap_or(g);
            // Before the first pose, a rate beyond any MEMS offset is motion,
            // unless the rod's gyroscopes disagree on how fast they turn (they
            // cannot all be measuring one turn: their offsets differ) and the
            // sensor also has a magnetometer and an accelerometer, whose
            // running means a slow steady turn moves (which ends the run, the
            // drift test below). So a rod of gyroscopes far off zero (out of
            // their datasheet, or sending raw counts, whose noise is tens of
            // counts) still finds its first pose, which tells their rate at
            // rest and their noise. A lone gyroscope (one IMU) has no other
            // to disagree with: beyond any MEMS offset its rate is taken for
            // an offset in the same way, the magnetometer's and the
            // accelerometer's drift telling a slow turn.
            let max_rest = self.gyro_units(k, self.cfg.gyro_max_rest_dps);
            let lone_far_off = self.lone_gyro && len3(&g) > max_rest;
            let tol = self.gyro_tol(k);
            // Nor is its noise known before its first pose: a gyroscope
            // sending raw counts has tens of them, beyond the tolerance in
            // deg/s. Its samples are let off their running mean by what the
            // noise of its successive differences allows, and a rate at rest
            // is an offset plus that noise.
            let var = self.gyro_diff_noise[k].var(&Moments3::default());
            let (rest, within, steady) = match self.gyro_rest[k] {
                Some(r) => (r, tol, tol),
                None if (self.rates_disagree || lone_far_off) && s.mag.is_some() && s.acc.is_some() => ([0.0; 3], f64::INFINITY, f64::INFINITY),
                None => ([0.0; 3], max_rest + self.noise_allows(var), tol.max(self.noise_allows(var.map(|v| v * 2.0 / (2.0 - self.alpha))))),
            };
            if dist3(&g, &mean) > steady || dist3(&g, &rest) > within {
                return false;
            }
        }
        true
    }

    /// Whether sensor `k`'s accelerometer sample is near its running mean.
    fn acc_sample_still(&self, s: &Sample, k: usize) -> bool {
        if let (Some(a), Some(m)) = (&s.acc, &self.acc_mean[k]) {
            // A sample of noise σ² per axis deviates from an exponential
            // mean of weight α (before it takes the sample in) by
            // σ²·(1 + α/(2 − α)) = σ²·2/(2 − α).
            let d = dist3(a, m);
            if d > self.cfg.acc_still * unit_factor(m, crate::STANDARD_GRAVITY, &ACC_UNITS)
                && d > self.noise_allows(self.acc_noise[k].var(&self.committed[k].acc).map(|v| v * 2.0 / (2.0 - self.alpha)))
            {
                return false;
            }
        }
        true
    }

    /// How far noise of per-axis variance `var` may take a 3-vector in the
    /// current still run (see [`PoseConfig::still_false_alarm`]); 0 before
    /// the noise is known.
    fn noise_allows(&self, var: Option<f64>) -> f64 {
        var.map_or(0.0, |v| self.chi3.at(self.run_cycles + 1, self.cfg.still_false_alarm) * v.max(0.0).sqrt())
    }

    /// Feeds one cycle; returns the sensors' averages, start and end times
    /// of a still run that just ended long enough to be a pose.
    pub fn push(&mut self, c: &Cycle) -> Option<(Vec<SensorPose>, f64, f64)> {
        let gap = self.last_t.map(|t| c.t_ms - t);
        let dt = gap.filter(|g| *g >= 0.0 && *g <= self.cfg.max_gap_ms).unwrap_or(0.0);
        let alpha = if self.cfg.acc_mean_ms > 0.0 { (dt / self.cfg.acc_mean_ms).min(1.0) } else { 1.0 };
        self.alpha = alpha;
        let mut ended = None;
        // A jump backwards or a long gap ends the run (a new recording, lost data).
        if matches!(gap, Some(g) if !(0.0..=self.cfg.max_gap_ms).contains(&g)) {
            ended = self.end_run();
            self.acc_mean = [None; MAX_SENSORS];
            self.mag_mean = [None; MAX_SENSORS];
            self.gyro_mean = [None; MAX_SENSORS];
        }
        for (k, s) in c.samples.iter().enumerate() {
            if let Some(g) = s.as_ref().and_then(|s| s.gyro) {
                if g != [0.0; 3] {
                    self.gyro_alive[k] = true;
                }
            }
            if let Some(s) = s.as_ref().filter(|s| s.gyro.is_some() && self.gyro_alive[k]) {
                let g = s.gyro.as_ref().filter(|_| gap.is_some_and(|g| (0.0..=self.cfg.max_gap_ms).contains(&g)));
                self.gyro_scale[k].turn(g, dt / 1000.0);
            }
        }
        // Only a gyroscope without a rest rate yet asks whether the rates
        // disagree (sample_still); once every one has its rest rate (after
        // the first pose) the rates' lengths are not needed.
        let gyros = || c.samples.iter().enumerate().filter_map(|(k, s)| s.as_ref()?.gyro.filter(|_| self.gyro_alive[k]).map(|g| (k, g)));
        self.lone_gyro = gyros().count() == 1;
        self.rates_disagree = gyros().any(|(k, _)| self.gyro_rest[k].is_none()) && {
            let (lo, hi) = gyros().map(|(_, g)| len3(&g)).fold((f64::INFINITY, 0.0f64), |(lo, hi), m| (lo.min(m), hi.max(m)));
            lo.is_finite() && hi - lo > RIGID_RATE_SPREAD * hi
        };
        let any = c.samples.iter().any(|s| s.is_some());
        // Each accelerometer judged once: the stillness and the gyroscopes'
        // noise below both ask.
        let acc_still: [bool; MAX_SENSORS] = std::array::from_fn(|k| c.samples[k].as_ref().is_some_and(|s| self.acc_sample_still(s, k)));
        self.judged = std::array::from_fn(|k| acc_still[k] && c.samples[k].as_ref().is_some_and(|s| self.gyro_sample_still(s, k)));
        let still = any && (0..MAX_SENSORS).all(|k| c.samples[k].is_none() || self.judged[k]);
        // The gyroscopes' noise from successive differences, where the
        // accelerometer is still (judged before the running means move).
        let keep = if self.cfg.noise_ms > 0.0 { libm::exp(-dt / self.cfg.noise_ms) } else { 0.0 };
        for (k, s) in c.samples.iter().enumerate() {
            let g = s.as_ref().and_then(|s| s.gyro).filter(|g| self.gyro_alive[k] && g.iter().all(|x| x.abs() < 1e5));
            if let (Some(g), Some(p), Some(_)) = (g, self.gyro_prev[k].filter(|_| dt > 0.0), s.as_ref()) {
                if acc_still[k] {
                    let d = [g[0] - p[0], g[1] - p[1], g[2] - p[2]];
                    let n = &mut self.gyro_diff_noise[k];
                    *n = Noise { m2: keep * n.m2 + (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / 2.0, dof: keep * n.dof + 3.0 };
                }
            }
            self.gyro_prev[k] = g;
        }
        // Update the running means after judging, so a jump is seen.
        let ema = |mean: Option<[f64; 3]>, v: [f64; 3]| -> [f64; 3] {
            // While moving the mean follows quickly, so it has caught up when the rod stops.
            let a = if still { alpha } else { alpha.max(0.3) };
            match mean {
                Some(m) => [m[0] + a * (v[0] - m[0]), m[1] + a * (v[1] - m[1]), m[2] + a * (v[2] - m[2])],
                None => v,
            }
        };
        for (k, s) in c.samples.iter().enumerate() {
            if let Some(a) = s.as_ref().and_then(|s| s.acc) {
                self.acc_mean[k] = Some(ema(self.acc_mean[k], a));
            }
            if let Some(g) = s.as_ref().and_then(|s| s.gyro).filter(|g| g.iter().all(|x| x.abs() < 1e5)) {
                self.gyro_mean[k] = Some(ema(self.gyro_mean[k], g));
            }
            // A reading no magnetometer can give (a glitch) must not drag the
            // running mean away for seconds.
            if let Some(m) = s.as_ref().and_then(|s| s.mag).filter(|m| m.iter().all(|x| x.abs() < 1e5)) {
                self.mag_mean[k] = Some(ema(self.mag_mean[k], m));
            }
        }
        // Slow drift of the running means ends a run too, where it stands out
        // of the running mean's own noise: two values of an exponential mean
        // of weight α, far apart, differ by 2σ²·α/(2 − α) per axis (nearer,
        // by less), whose allowance noise_allows takes (a noisy sensor would
        // otherwise end every hold early).
        let drift_var = |v: f64| 2.0 * v * alpha / (2.0 - alpha);
        let drifted = still
            && self.run_ref.as_ref().is_some_and(|r| {
                (0..MAX_SENSORS).any(|k| {
                    let acc = matches!((&r[k].0, &self.acc_mean[k]), (Some(a), Some(b))
                        if dist3(a, b) > self.cfg.acc_drift * unit_factor(a, crate::STANDARD_GRAVITY, &ACC_UNITS)
                            && dist3(a, b) > self.noise_allows(self.acc_noise[k].var(&self.committed[k].acc).map(drift_var)));
                    let mag = matches!((&r[k].1, &self.mag_mean[k]), (Some(a), Some(b))
                        if dist3(a, b) > self.cfg.mag_drift_ut * unit_factor(a, TYPICAL_FIELD_UT, &MAG_UNITS)
                            && dist3(a, b) > self.noise_allows(self.mag_noise[k].var(&self.committed[k].mag).map(drift_var)));
                    // Before its first pose a gyroscope's rate at rest is
                    // not known, and a rod whose gyroscopes' offsets differ
                    // is let through at any rate (sample_still): a turn
                    // about gravity then shows only in the drift of the
                    // magnetometer's running mean, within a weak horizontal
                    // field's noise. But a turn changes the rate of every
                    // gyroscope from what it read at the run's start, and an
                    // offset does not: that drift ends the run too.
                    let gyro = self.gyro_alive[k]
                        && self.gyro_rest[k].is_none()
                        && matches!((&r[k].2, &self.gyro_mean[k]), (Some(a), Some(b))
                            if dist3(a, b) > self.gyro_units(k, self.cfg.gyro_still_dps)
                                && dist3(a, b) > self.noise_allows(Noise::default().var(&self.committed[k].gyro).map(drift_var)));
                    acc || mag || gyro
                })
            });
        if drifted {
            ended = ended.or_else(|| self.end_run());
        }
        self.last_t = Some(c.t_ms);
        self.recent.push_back(*c);
        while self.recent.len() > MAX_BUFFERED_CYCLES
            || self.recent.front().is_some_and(|f| c.t_ms - f.t_ms > self.cfg.capture_ms)
        {
            self.recent.pop_front();
        }
        if !still {
            self.still_now = false;
            return ended.or_else(|| self.end_run());
        }
        self.still_now = true;
        self.run_cycles += 1;
        let start = *self.run_start.get_or_insert(c.t_ms);
        if c.t_ms - start < self.cfg.trim_ms {
            return ended; // settling
        }
        // The reference is taken once the running means have settled.
        if self.run_ref.is_none() && c.t_ms - start >= self.cfg.trim_ms + 2.0 * self.cfg.acc_mean_ms {
            let mut r = [(None, None, None); MAX_SENSORS];
            for k in 0..MAX_SENSORS {
                r[k] = (self.acc_mean[k], self.mag_mean[k], self.gyro_mean[k]);
                if let (Some(a), Some(g), true) = (&r[k].0, &r[k].2, self.gyro_alive[k]) {
                    let unit = self.gyro_scale[k].dps_per_unit();
                    self.gyro_scale[k].settled(a, g);
                    // A rate at rest and a noise learned while the unit was
                    // taken wrong come from a pose judged with thresholds in
                    // that unit (a move of a gyroscope in rad/s looks still
                    // in deg/s): it may hold part of a move. The rate at
                    // rest where the naming stretch began stands for it
                    // until the next pose tells both.
                    if self.gyro_scale[k].dps_per_unit() != unit {
                        self.gyro_rest[k] = self.gyro_scale[k].named_rest();
                        self.gyro_noise[k] = 0.0;
                    }
                }
            }
            self.run_ref = Some(r);
        }
        self.pending.push_back(*c);
        while self.pending.len() > MAX_BUFFERED_CYCLES
            || self.pending.front().is_some_and(|f| c.t_ms - f.t_ms > self.cfg.trim_ms)
        {
            if let Some(old) = self.pending.pop_front() {
                for s in old.samples.iter().flatten() {
                    self.committed[s.sensor as usize % MAX_SENSORS].add(s);
                }
                self.committed_t.0 = self.committed_t.0.min(old.t_ms);
                self.committed_t.1 = self.committed_t.1.max(old.t_ms);
            }
        }
        ended
    }

    /// Ends the current run (motion, a gap, or the end of the input) and
    /// returns it if it was long enough.
    pub fn end_run(&mut self) -> Option<(Vec<SensorPose>, f64, f64)> {
        self.run_ref = None;
        self.run_cycles = 0;
        let start = self.run_start.take()?;
        self.pending.clear();
        let sums = std::mem::take(&mut self.committed);
        let (t0, t1) = std::mem::replace(&mut self.committed_t, (f64::INFINITY, f64::NEG_INFINITY));
        if t1 >= t0 {
            let keep = if self.cfg.noise_ms > 0.0 { libm::exp(-(t1 - t0) / self.cfg.noise_ms) } else { 0.0 };
            for k in 0..MAX_SENSORS {
                self.acc_noise[k].fold(&sums[k].acc, keep);
                self.mag_noise[k].fold(&sums[k].mag, keep);
            }
        }
        let end = self.last_t.unwrap_or(start);
        if end - start < self.cfg.min_still_ms || !(t1 >= t0) {
            return None;
        }
        let sensors = sensor_poses(&sums);
        if sensors.is_empty() {
            return None;
        }
        self.learn(&sensors);
        Some((sensors, t0, t1))
    }

    /// The current still run's averages so far, once it has lasted long
    /// enough to be a pose: the pose shows while the rod is still held, and
    /// [`PoseDetector::end_run`] later gives its final averages.
    pub fn provisional(&self) -> Option<(Vec<SensorPose>, f64, f64)> {
        let start = self.run_start?;
        let end = self.last_t?;
        if !self.still_now || end - start < self.cfg.min_still_ms || !(self.committed_t.1 >= self.committed_t.0) {
            return None;
        }
        let sensors = sensor_poses(&self.committed);
        (!sensors.is_empty()).then_some((sensors, self.committed_t.0, self.committed_t.1))
    }

    /// Averages the last `capture_ms` of data ("Capture pose"); `None` when
    /// there is none.
    pub fn capture(&self) -> Option<(Vec<SensorPose>, f64, f64)> {
        if self.recent.is_empty() {
            return None;
        }
        let (sensors, t0, t1) = average(self.recent.iter().copied());
        (!sensors.is_empty()).then_some((sensors, t0, t1))
    }

    /// Resets the gyroscope liveness and running state (new session).
    pub fn reset(&mut self) {
        *self = PoseDetector::new(self.cfg);
    }

    /// Sensor `k`'s gyroscope rate at rest (the mean of its latest pose), deg/s.
    pub fn rest_rate(&self, k: usize) -> Option<[f64; 3]> {
        self.gyro_rest.get(k).copied().flatten()
    }

    /// Takes the gyroscope rates at rest from a pose (a restored session's
    /// latest), as a pose found here would set them.
    pub fn learn_rest(&mut self, pose: &Pose) {
        self.learn(&pose.sensors);
    }

    /// Each gyroscope's rate at rest and its noise from a pose's averages.
    fn learn(&mut self, sensors: &[SensorPose]) {
        for sp in sensors {
            let k = sp.sensor as usize;
            if let (Some(g), Some(rest)) = (sp.gyro, self.gyro_rest.get_mut(k)) {
                *rest = Some(g);
                self.gyro_noise[k] = sp.gyro_std.map_or(0.0, |d| len3(&d));
            }
        }
    }
}

mod cycles;
mod noise;
mod scale;
#[cfg(test)]
mod tests;

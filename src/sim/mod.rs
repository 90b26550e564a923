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

//!
//! Where each part lives:
//! - `mod.rs`: [`Simulator`] (its construction: mountings, intrinsic errors,
//!   path) and its accessors.
//! - `config.rs`: [`SimConfig`] and its parts, defaults and validation.
//! - `presets.rs`: the named settings the page's demo form starts from.
//! - `truth.rs`: [`Truth`], [`RodState`], [`pose_vectors`].
//! - `path.rs`: poses, moves and the sweep; kinematics; the field at a point.
//! - `emit.rs`: measurements and the bytes written for them.
//! - `random.rs`: the counter-based random generator.
//! - [`dmath`]: transcendental functions in IEEE basic operations.
//! - `vecmath.rs`: small vector and quaternion helpers.
//! - `walk.rs`: [`SurveyWalk`], the rod carried over a grid through a
//!   simulated building (the page's survey demo).
//!
//! It may import `crate::protocol` (the line format it writes, the MotionCal
//! scales), `crate::error`, `crate::map::building` (the walk's building) and
//! the crate's constants; nothing downstream of
//! the parser imports it but the tests, the CLI and the wasm surface.

use std::fmt;
use std::io::Write as _;

use serde::de::{self, Deserializer, MapAccess, Visitor};
use serde::{Deserialize, Serialize};

use crate::error::{Error, ErrorKind, Result};
use crate::protocol::{Sample, V1_HEADER};
use crate::MAX_SENSORS;

mod config;
pub mod dmath;
mod emit;
mod path;
mod presets;
mod random;
mod truth;
mod vecmath;
mod walk;

pub use config::*;
pub use path::*;
pub use presets::*;
pub use truth::*;
pub use walk::{SurveyWalk, WalkConfig};
#[allow(unused_imports)]
use emit::*;
use random::*;
use vecmath::*;

/// Standard gravity, m/s² (the crate's one constant).
pub use crate::STANDARD_GRAVITY;

/// The MotionCal `Raw:` scales the simulator writes with: the parser's own.
pub use crate::protocol::{MOTIONCAL_ACC_LSB_PER_G, MOTIONCAL_GYRO_LSB_PER_DPS, MOTIONCAL_MAG_LSB_PER_UT};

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
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;

//! What the calibration has to recover ([`Truth`]), the rod's state at a
//! cycle ([`RodState`]) and the noiseless or noisy pose vectors of a config.

#[allow(unused_imports)]
use super::*;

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

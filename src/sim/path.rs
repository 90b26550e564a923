//! The rod's path: the held poses and the moves between them (or the
//! continuous sweep), its kinematics at any time (attitude, angular velocity
//! and acceleration, analytic), and the field at a point (Earth field plus
//! the iron dipole).

#[allow(unused_imports)]
use super::*;

/// Where the pivot of the rod stays in the world, m ENU.
pub const PIVOT_WORLD_M: [f64; 3] = [0.0, 0.0, 1.0];

/// Sweep: rate of the turn about the vertical (azimuth of the rod axis), deg/s.
pub const SWEEP_AZIMUTH_RATE_DPS: f64 = 10.0;

/// Sweep: rate of the turn of the rod about its own axis, deg/s.
pub const SWEEP_SPIN_RATE_DPS: f64 = 30.0;

/// Sweep: how long each start and stop of the sweep ramps the speed, s.
pub const SWEEP_RAMP_S: f64 = 1.0;

#[derive(Debug, Clone, Copy)]
pub(super) struct Seg {
    /// Axis of the move, rod frame at its start (also world-fixed).
    pub(super) axis: V3,
    /// Angle of the move, rad.
    pub(super) angle: f64,
}

#[derive(Debug, Clone)]
pub(super) struct SweepPath {
    /// Path length covered by one move, s of path time.
    pub(super) seg_path_s: f64,
    pub(super) ramp_s: f64,
    /// dθ/dσ, rad per s of path time.
    pub(super) theta_rate: f64,
    pub(super) phi0_deg: f64,
    pub(super) psi0_deg: f64,
}

#[derive(Debug, Clone)]
pub(super) enum Path {
    Slerp(Vec<Seg>),
    Sweep(SweepPath),
}

/// The kinematic state: pose, angular velocity and acceleration in the rod frame.
#[derive(Debug, Clone, Copy)]
pub(super) struct Kin {
    pub(super) q: M3,
    /// rad/s, rod frame.
    pub(super) w: V3,
    /// rad/s², rod frame.
    pub(super) a: V3,
    pub(super) hold: Option<usize>,
    /// Past the slip of [`SimConfig::slip`] (if any).
    pub(super) slipped: bool,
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

/// The hold poses and the path between them.
pub(super) fn build_path(cfg: &SimConfig, move_dur_s: f64) -> (Vec<M3>, Path) {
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
pub(super) fn quat_to_up(d: V3) -> Quat {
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
pub(super) fn sweep_profile(sw: &SweepPath, move_dur_s: f64, tm: f64) -> (f64, f64, f64) {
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
pub(super) fn sweep_state(sw: &SweepPath, sigma: f64, sd: f64, sdd: f64) -> (M3, V3, V3) {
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

impl Simulator {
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

    pub(super) fn kin_at(&self, t_s: f64) -> Kin {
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
    pub(super) fn field_at(&self, p: V3) -> V3 {
        let mut b = self.cfg.field_ut;
        if let Some((pos, m)) = self.iron {
            b = add(b, dipole_field_ut(sub(p, pos), m));
        }
        b
    }
}

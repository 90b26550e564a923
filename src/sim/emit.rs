//! Emission: each sensor's measurement at a cycle (the measurement model of
//! docs/simulator.md) and the protocol bytes written for it (long, wide or
//! MotionCal `Raw:` lines), with fast deterministic number formatting.

#[allow(unused_imports)]
use super::*;

#[derive(Debug, Clone, Copy)]
pub(super) struct Meas {
    pub(super) acc: V3,
    pub(super) gyro: V3,
    pub(super) mag: V3,
}

pub(super) const RAD2DEG: f64 = 180.0 / std::f64::consts::PI;

pub(super) fn push_u64(out: &mut Vec<u8>, mut v: u64) {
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
pub(super) fn push_fixed(out: &mut Vec<u8>, v: f64, decimals: usize) {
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

pub(super) fn push_meas(out: &mut Vec<u8>, m: &Meas, gyro: bool) {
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

impl Simulator {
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

    /// The noise-free readings (intrinsic errors included).
    pub(super) fn ideal(&self, kin: &Kin, k: usize) -> Meas {
        let s = &self.sensors[k];
        let p = add(PIVOT_WORLD_M, mv(kin.q, s.r_rod));
        self.reading(kin, k, self.field_at(p), None)
    }

    /// The noise-free readings of sensor `k` (intrinsic errors included) for
    /// the rod at `kin` in the world field `b_world` (µT, at the sensor);
    /// `carried`: the rod's linear acceleration when it is carried (m/s²,
    /// world frame), `None` when it only turns about its pivot.
    #[inline(never)] // one copy for the simulator and the survey walk
    pub(super) fn reading(&self, kin: &Kin, k: usize, b_world: V3, carried: Option<V3>) -> Meas {
        let s = &self.sensors[k];
        let b_rod = mtv(kin.q, b_world);
        let a_kin = add(cross(kin.a, s.r_rod), cross(kin.w, cross(kin.w, s.r_rod)));
        let up = [kin.q[2][0], kin.q[2][1], kin.q[2][2]];
        let mut f_rod = add(scale(up, STANDARD_GRAVITY), a_kin);
        if let Some(a) = carried {
            f_rod = add(f_rod, mtv(kin.q, a));
        }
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

    pub(super) fn measure(&self, cycle: u64, kin: &Kin, k: usize) -> Meas {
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

    #[inline(never)] // one copy for the simulator and the survey walk
    pub(super) fn measure_from(&self, cycle: u64, m: Meas, k: usize) -> Meas {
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
        if c.gyro_units_per_dps != 1.0 {
            out.gyro = scale(out.gyro, c.gyro_units_per_dps);
        }
        out
    }

    pub(super) fn write_header(&self, out: &mut Vec<u8>) {
        let c = &self.cfg;
        if c.format == SimFormat::MotioncalRaw {
            return;
        }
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
        comment(out);
        self.write_columns(out);
    }

    /// The column header of the long and wide forms (none for MotionCal lines).
    pub(super) fn write_columns(&self, out: &mut Vec<u8>) {
        let c = &self.cfg;
        match c.format {
            SimFormat::Long => {
                out.extend_from_slice(V1_HEADER.as_bytes());
                out.push(b'\n');
            }
            SimFormat::Wide => {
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

    pub(super) fn write_cycle(&self, cycle: u64, out: &mut Vec<u8>) {
        let kin = self.kin_at(cycle as f64 / self.cfg.rate_hz);
        let t_ms = self.cycle_t_ms(cycle) as u64;
        self.write_measured(t_ms, out, &|k| self.measure(cycle, &kin, k));
    }

    /// The line(s) of one cycle at `t_ms` in the configured format, sensor
    /// `k` reading `meas(k)`. (A `dyn` closure: the simulator and the survey
    /// walk share one copy of the writer in the wasm module.)
    pub(super) fn write_measured(&self, t_ms: u64, out: &mut Vec<u8>, meas: &dyn Fn(usize) -> Meas) {
        match self.cfg.format {
            SimFormat::Long => {
                for k in 0..self.sensors.len() {
                    let m = meas(k);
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
                    let m = meas(k);
                    push_meas(out, &m, !self.cfg.no_gyro);
                }
                out.push(b'\n');
            }
            SimFormat::MotioncalRaw => {
                let m = meas(0);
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

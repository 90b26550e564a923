//! The line rate of a stream whose lines carry no time (MotionCal's `Raw:`
//! and `Uni:`), estimated from the stream itself.
//!
//! The parser stamps such lines `index × period`. With a wrong period every
//! duration is read wrong: a sketch printing at 30 Hz read at 100 Hz holds
//! a 2 s pose for 0.6 s, under the second a pose needs, and the stream gives
//! no pose at all. The gyroscope measures the rate at which the sensor
//! turns and the magnetometer and accelerometer the vectors it turns, so
//! the time between two lines is in the data: in the sensor frame a fixed
//! vector `v` (the Earth's field, gravity) obeys `dv/dt = −ω × v` (the
//! relation MAG.I.C.AL. and Kok & Schön 2016 use for the alignment; here it
//! is solved for `dt`). Between consecutive lines, with the measured `v`
//! offset by an unknown `b` (hard iron, an accelerometer bias) and the
//! measured `ω` by an unknown `β` (the gyroscope's offset),
//!
//! `Δv = −dt (ω × v̄) + ω × (dt b) − v̄ × (dt β) + d`,  `d = −dt (β × b)`,
//!
//! linear in `θ = (dt, dt b, dt β, d)`: ten unknowns, least squares over
//! every pair (summed in blocks, [`BLOCK`]). A uniform gain of the vector
//! cancels (both sides scale), a soft-iron error averages out over turns
//! in every direction, and a gyroscope reading `1 + s` of the true rate
//! gives a rate `1 + s` too low: MEMS gyroscopes' scale errors are 1–3 %
//! (the simulator's rods, at 0.3–0.8 %, are estimated 0.2–1 % low).
//!
//! Only the magnetometer's vector is used. The accelerometer's, tried as
//! well, carries the rod's own acceleration as it is turned, whose change
//! is not `−ω × v`: on simulated rods it gave rates 7–25 % too high with a
//! standard error of 1–3 %.
//!
//! Where the magnetometer's axes are not the gyroscope's (an MPU-9250's
//! AK8963, x and y swapped and z reversed; a board that mirrors an axis)
//! that model's residual is as large as its signal and no estimate holds.
//! With `v_g = P v` in the gyroscope's frame (`P` orthogonal, proper or
//! not), `Pᵀ(ω × P v) = Q ω × v` with `Q = det(P) Pᵀ` a rotation either
//! way, so `Δv = −(C ω) × v̄` with `C = dt Q`: linear in the nine entries
//! of `C`. The offsets enter as `D = [b]× C`, `e = C β` and `d = b × e`:
//! 24 unknowns ([`AxesRateSums`]), and `dt = ‖C‖/√3`. It is used when the
//! model in one frame gives no estimate; where neither does, the stream is
//! stamped at the assumed period, as before.
//!
//! Until the rate is known the engine holds the stream's samples back
//! ([`Untimed`]), then stamps them with it and lets them through: the
//! poses come once the rod has turned.

use super::*;
pub use crate::report::{LineRate, RateSource};

/// Pairs of lines whose gyroscope reads at least this rate (deg/s) count as
/// turning: well above MEMS gyroscopes' offsets after their estimate and
/// their noise (0.01–0.3 deg/s at 25–200 Hz).
pub const TURNING_DPS: f64 = 20.0;

/// Turning pairs an estimate needs before it is taken.
pub const MIN_TURNING_PAIRS: u64 = 100;

/// Blocks an estimate needs: the residual's degrees of freedom (three a
/// block, less the ten unknowns) must be many for its standard error to
/// mean anything.
pub const MIN_BLOCKS: u64 = 15;

/// An estimate whose standard error is at most this share of it is taken
/// as soon as it is reached: 1 %, the size of a MEMS gyroscope's own scale
/// error, which bounds what the estimate can know (a pose's one-second
/// hold is then read within 10 ms).
pub const SETTLE_REL_SE: f64 = 0.01;

/// At the end of the stream (or once [`HOLD_CAP`] samples are held), an
/// estimate within this share is still taken; a worse one is not. 10 %: it
/// still reads a pose's one-second hold within a tenth of a second, where
/// the assumed period is off by a factor of 2 to 10 for a sketch printing
/// at 200 or 10 Hz. At 3 % the turns of 20 of the sweep's 96 MotionCal rods
/// fixed no rate, 9 of them with nothing wrong: their estimates were
/// within 2 % of the truth, their standard errors 4–9 % (the residual holds
/// more than the noise, the magnetometer's soft iron among it).
pub const ACCEPT_REL_SE: f64 = 0.10;

/// The gyroscope's scale error allowed in the estimate's stated
/// uncertainty, beside its standard error: 1 %, typical of MEMS parts
/// (datasheets give ±1–3 % before calibration).
pub const GYRO_SCALE_REL: f64 = 0.01;

/// Line rates an estimate may give, Hz: MEMS parts output 1–1000 Hz, and a
/// sketch printing lines over a serial port does not run faster. An
/// estimate outside is a gyroscope in other units (rad/s read as deg/s is
/// a factor of 57).
pub const PLAUSIBLE_HZ: (f64, f64) = (2.0, 1000.0);

/// Lines in a row whose gyroscope reads exactly 0, 0, 0 that say there is
/// no gyroscope (sketches for IMUs without one print zeros; a real one's
/// noise is never exactly zero on three axes for long): nothing can then
/// tell the rate, and the stream goes on at once at the assumed period.
pub const NO_GYRO_LINES: u32 = 50;

/// Samples held back at most while the rate is unknown: 60 s of a 100 Hz
/// stream, about 0.7 MB. Past it the stream goes on at the assumed period.
pub const HOLD_CAP: usize = 6000;

const P: usize = 10;

/// Pairs summed into one row block: the vector's change over a block is
/// the sum of its pairs' (the sums telescope), so its noise is that of two
/// samples while its signal is `BLOCK` pairs' turning. Pair by pair, a
/// MEMS magnetometer's noise (0.3–1 µT) is as large as what it turns in
/// 10 ms (about 0.5 µT at 60 deg/s), and the residual overstated the
/// estimate's error fivefold. 8 lines are 0.04 s at 200 Hz, 0.4 s at 20.
pub const BLOCK: u32 = 32;

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The least-squares sums of one vector's pairs for a model of `P`
/// unknowns, summed in blocks of [`BLOCK`] pairs.
#[derive(Debug, Clone)]
struct PairSums<const P: usize> {
    ata: Vec<[f64; P]>,
    aty: [f64; P],
    yty: f64,
    rows: u64,
    turning: u64,
    prev: Option<([f64; 3], [f64; 3])>,
    /// The block being summed: its rows of `A`, its `Δv`, its pairs.
    block: ([[f64; P]; 3], [f64; 3], u32),
}

impl<const P: usize> PairSums<P> {
    fn new() -> Self {
        PairSums { ata: vec![[0.0; P]; P], aty: [0.0; P], yty: 0.0, rows: 0, turning: 0, prev: None, block: ([[0.0; P]; 3], [0.0; 3], 0) }
    }

    /// The next line's vector `v` and gyroscope rate `g` (deg/s); `None`
    /// for either breaks the chain of pairs. `rows` adds a pair's three
    /// rows of `A` (from the pair's mean vector and rate, rad/s) to the
    /// block's. True when a block was closed.
    fn add(&mut self, v: Option<&[f64; 3]>, g: Option<&[f64; 3]>, rows: impl Fn(&[f64; 3], &[f64; 3], &mut [[f64; P]; 3])) -> bool {
        let (Some(v), Some(g)) = (v, g) else {
            self.prev = None;
            return self.close_block();
        };
        let w_now = g.map(f64::to_radians);
        let Some((v0, w0)) = self.prev.replace((*v, w_now)) else { return false };
        let vm = [0, 1, 2].map(|i| 0.5 * (v0[i] + v[i]));
        let w = [0, 1, 2].map(|i| 0.5 * (w0[i] + w_now[i]));
        let (a, dv, n) = &mut self.block;
        rows(&vm, &w, a);
        for i in 0..3 {
            dv[i] += v[i] - v0[i];
        }
        *n += 1;
        if (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt() >= TURNING_DPS.to_radians() {
            self.turning += 1;
        }
        *n >= BLOCK && self.close_block()
    }

    /// Adds the block being summed to the normal equations; false if it
    /// was empty.
    fn close_block(&mut self) -> bool {
        let (rows, dv, n) = std::mem::replace(&mut self.block, ([[0.0; P]; 3], [0.0; 3], 0));
        if n == 0 {
            return false;
        }
        for (a, y) in rows.iter().zip(dv) {
            for r in 0..P {
                self.aty[r] += a[r] * y;
                for c in r..P {
                    self.ata[r][c] += a[r] * a[c];
                }
            }
            self.yty += y * y;
        }
        self.rows += 3;
        true
    }

    /// The least squares once the rod has turned enough ([`MIN_TURNING_PAIRS`])
    /// over `min_rows` rows: the unknowns, the residual variance per degree
    /// of freedom, and the normal matrix's factor (for its inverse's parts).
    fn solve(&self, min_rows: u64) -> Option<(nalgebra::DVector<f64>, f64, nalgebra::Cholesky<f64, nalgebra::Dyn>)> {
        if self.turning < MIN_TURNING_PAIRS || self.rows < min_rows {
            return None;
        }
        // Dynamic sizes: the map's factorisation, already in the wasm (a
        // 10 × 10 static one and its inverse weighed 3.5 kB of gzip more).
        let n = nalgebra::DMatrix::<f64>::from_fn(P, P, |r, c| if r <= c { self.ata[r][c] } else { self.ata[c][r] });
        let b = nalgebra::DVector::<f64>::from_column_slice(&self.aty);
        let ch = nalgebra::Cholesky::new(n)?;
        let theta = ch.solve(&b);
        let rss = (self.yty - theta.dot(&b)).max(0.0);
        let s2 = rss / (self.rows - P as u64) as f64;
        Some((theta, s2, ch))
    }
}

/// The magnetometer's pairs in the gyroscope's frame: `θ = (dt, dt b, dt β, d)`.
#[derive(Debug, Clone)]
pub(super) struct RateSums(PairSums<P>);

impl RateSums {
    pub(super) fn new() -> Self {
        RateSums(PairSums::new())
    }

    /// As [`PairSums::add`].
    pub(super) fn add(&mut self, v: Option<&[f64; 3]>, g: Option<&[f64; 3]>) -> bool {
        self.0.add(v, g, |vm, w, rows| {
            let wxv = cross(w, vm);
            for i in 0..3 {
                // Row i of A: −(ω × v̄)_i, then the i-th components of
                // ω × e_c, −v̄ × e_c and e_c for the axes c.
                let a = &mut rows[i];
                a[0] -= wxv[i];
                for c in 0..3 {
                    let mut ec = [0.0; 3];
                    ec[c] = 1.0;
                    a[1 + c] += cross(w, &ec)[i];
                    a[4 + c] -= cross(vm, &ec)[i];
                    a[7 + c] += if c == i { 1.0 } else { 0.0 };
                }
            }
        })
    }

    /// `(dt, its standard error)` in seconds, or `None` while the pairs do
    /// not determine it.
    pub(super) fn estimate(&self) -> Option<(f64, f64)> {
        let (theta, s2, ch) = self.0.solve(3 * MIN_BLOCKS)?;
        // (N⁻¹)₀₀ without the whole inverse.
        let inv00 = ch.solve(&nalgebra::DVector::<f64>::from_fn(P, |r, _| if r == 0 { 1.0 } else { 0.0 }))[0];
        let dt = theta[0];
        let se = (s2 * inv00).sqrt();
        (dt.is_finite() && se.is_finite() && dt > 0.0).then_some((dt, se))
    }
}

/// Unknowns of the model with the magnetometer's axes unknown: `vec(C)`,
/// `vec(D)`, `e`, `d`.
const PA: usize = 24;

/// The magnetometer's pairs when its axes may be turned or mirrored
/// against the gyroscope's (the module's doc):
/// `Δm = [m̄]× C ω − [m̄]× e − D ω + d`.
#[derive(Debug, Clone)]
pub(super) struct AxesRateSums(PairSums<PA>);

impl AxesRateSums {
    pub(super) fn new() -> Self {
        AxesRateSums(PairSums::new())
    }

    /// As [`PairSums::add`].
    pub(super) fn add(&mut self, v: Option<&[f64; 3]>, g: Option<&[f64; 3]>) -> bool {
        self.0.add(v, g, |m, w, rows| {
            // [m̄]×, row by row.
            let mx = [[0.0, -m[2], m[1]], [m[2], 0.0, -m[0]], [-m[1], m[0], 0.0]];
            for i in 0..3 {
                let a = &mut rows[i];
                for j in 0..3 {
                    for k in 0..3 {
                        // C_jk (column-major slot j + 3k): ([m̄]×)_ij ω_k.
                        a[j + 3 * k] += mx[i][j] * w[k];
                    }
                    // e_j: −([m̄]×)_ij.
                    a[18 + j] -= mx[i][j];
                }
                for k in 0..3 {
                    // D_ik: −ω_k.
                    a[9 + i + 3 * k] -= w[k];
                }
                a[21 + i] += 1.0;
            }
        })
    }

    /// `(dt, its standard error)` in seconds from `C`, or `None` while the
    /// pairs do not determine it, or `C` is not `dt` times a rotation
    /// within its errors (the vector is not one fixed vector turned by the
    /// gyroscope's rate).
    pub(super) fn estimate(&self) -> Option<(f64, f64)> {
        let (theta, s2, ch) = self.0.solve(3 * MIN_BLOCKS + PA as u64)?;
        let c = nalgebra::Matrix3::from_column_slice(&theta.as_slice()[..9]);
        let dt = c.norm() / 3f64.sqrt();
        // var(dt) = g' Σ g, g = ∂dt/∂vec(C) = vec(C) / (3 dt), Σ = s² N⁻¹.
        let mut g = nalgebra::DVector::<f64>::zeros(PA);
        for i in 0..9 {
            g[i] = theta[i] / (3.0 * dt);
        }
        let se = (s2 * g.dot(&ch.solve(&g))).max(0.0).sqrt();
        // Cᵀ C = dt² I for C = dt Q: what is left of it is the fit's error.
        let off = (c.transpose() * c / (dt * dt) - nalgebra::Matrix3::identity()).norm();
        // 0.25: a magnetometer's own gain errors (a few %) bend `C` a little.
        let rotation = off <= 0.25_f64.max(6.0 * se / dt);
        (dt.is_finite() && se.is_finite() && dt > 0.0 && rotation).then_some((dt, se))
    }
}

/// The samples of a stream without times, held back until its rate is known.
#[derive(Debug, Clone)]
pub(super) struct Untimed {
    pub held: Vec<Sample>,
    mag: RateSums,
    /// The same pairs with the magnetometer's axes unknown.
    mag_axes: AxesRateSums,
    /// Lines in a row with a gyroscope of exactly 0, 0, 0.
    zero_gyro: u32,
}

impl Untimed {
    pub(super) fn new() -> Self {
        Untimed { held: Vec::new(), mag: RateSums::new(), mag_axes: AxesRateSums::new(), zero_gyro: 0 }
    }

    /// Holds the next sample; true when it closed a block of pairs (the
    /// estimate may have changed).
    pub(super) fn add(&mut self, s: &Sample) -> bool {
        self.held.push(*s);
        self.zero_gyro = if s.gyro == Some([0.0; 3]) { self.zero_gyro.saturating_add(1) } else { 0 };
        let axes = self.mag_axes.add(s.mag.as_ref(), s.gyro.as_ref());
        self.mag.add(s.mag.as_ref(), s.gyro.as_ref()) | axes
    }

    /// True when the lines say there is no gyroscope ([`NO_GYRO_LINES`]).
    pub(super) fn no_gyroscope(&self) -> bool {
        self.zero_gyro >= NO_GYRO_LINES
    }

    /// The magnetometer's estimate, if within `max_rel_se` and the
    /// plausible rates, as a rate.
    /// The model in the gyroscope's frame first; the one with the
    /// magnetometer's axes unknown when that gives none.
    pub(super) fn rate(&self, max_rel_se: f64) -> Option<LineRate> {
        let take = |(dt, se): (f64, f64)| {
            (se <= max_rel_se * dt && (PLAUSIBLE_HZ.0..=PLAUSIBLE_HZ.1).contains(&(1.0 / dt)))
                .then(|| LineRate { hz: 1.0 / dt, uncertainty_hz: Some((se / dt).hypot(GYRO_SCALE_REL) / dt), source: RateSource::Magnetometer })
        };
        self.mag.estimate().and_then(take).or_else(|| self.mag_axes.estimate().and_then(take))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sensor turning about a wandering axis at `rate_hz` lines a second,
    /// with hard iron, an accelerometer bias and a gyroscope offset.
    fn turning(rate_hz: f64, seconds: f64, mag_axes: impl Fn([f64; 3]) -> [f64; 3]) -> Untimed {
        let mut u = Untimed::new();
        let dt = 1.0 / rate_hz;
        let field = [20.0, 0.0, -45.0];
        let gravity = [0.0, 0.0, 9.81];
        let (hard, bias, offset) = ([12.0, -30.0, 5.0], [0.2, -0.1, 0.3], [1.5, -2.0, 0.8]);
        // The sensor's attitude as a rotation matrix, turned each line.
        let mut r = nalgebra::Rotation3::<f64>::identity();
        let n = (seconds * rate_hz) as usize;
        let rate = |t: f64| [60.0 * (0.7 * t).sin(), 45.0 * (1.3 * t).cos(), 30.0 + 20.0 * (0.4 * t).sin()];
        for i in 0..n {
            let t = i as f64 * dt;
            let w = rate(t);
            let inv = r.inverse();
            let m = inv * nalgebra::Vector3::from(field);
            let a = inv * nalgebra::Vector3::from(gravity);
            let mag = mag_axes([0, 1, 2].map(|k| m[k] + hard[k]));
            let s = Sample {
                t_ms: i as f64 * 10.0,
                sensor: 0,
                acc: Some([0, 1, 2].map(|k| a[k] + bias[k])),
                gyro: Some([0, 1, 2].map(|k| w[k] + offset[k])),
                mag: Some(mag),
            };
            u.add(&s);
            // Turned through the step by its mean rate (w changes along it).
            let w1 = rate(t + dt);
            let wr = nalgebra::Vector3::from([0, 1, 2].map(|k| (0.5 * (w[k] + w1[k])).to_radians())) * dt;
            r *= nalgebra::Rotation3::new(wr);
        }
        u
    }

    #[test]
    fn the_rate_of_a_turning_sensor_is_found_at_any_rate() {
        for hz in [20.0, 30.0, 50.0, 97.0, 100.0, 200.0] {
            let rate = turning(hz, 40.0, |m| m).rate(SETTLE_REL_SE).unwrap_or_else(|| panic!("no estimate at {hz} Hz"));
            assert!((rate.hz - hz).abs() < 0.005 * hz, "{hz} Hz estimated as {rate:?}");
            assert_eq!(rate.source, RateSource::Magnetometer, "{hz} Hz");
        }
    }

    #[test]
    fn magnetometer_axes_of_another_convention_are_timed_too() {
        // An MPU-9250's AK8963 (x and y swapped, z reversed), a mirrored x,
        // and axes turned 2° about a tilted axis.
        let turn = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(nalgebra::Vector3::new(1.0, 2.0, 0.5)), 2f64.to_radians());
        let maps: [(&str, Box<dyn Fn([f64; 3]) -> [f64; 3]>); 3] = [
            ("AK8963", Box::new(|m| [m[1], m[0], -m[2]])),
            ("mirrored x", Box::new(|m| [-m[0], m[1], m[2]])),
            ("turned 2°", Box::new(move |m| (turn * nalgebra::Vector3::from(m)).into())),
        ];
        for (name, map) in &maps {
            // In one frame: no estimate (the model's residual is its signal).
            let u = turning(40.0, 40.0, map);
            if *name != "turned 2°" {
                assert_eq!(u.mag.estimate().and_then(|(dt, se)| (se <= ACCEPT_REL_SE * dt).then_some(dt)), None, "{name}: in one frame");
            }
            for hz in [25.0, 40.0, 200.0] {
                let rate = turning(hz, 40.0, map).rate(SETTLE_REL_SE).unwrap_or_else(|| panic!("{name}: no estimate at {hz} Hz"));
                assert!((rate.hz - hz).abs() < 0.005 * hz, "{name}: {hz} Hz estimated as {rate:?}");
            }
        }
    }

    #[test]
    fn a_vector_that_is_not_turned_by_the_gyroscope_gives_no_rate() {
        // The field read as a fixed vector plus the gyroscope's own rate
        // (a sketch printing the wrong quantity): no fixed vector turns so.
        let mut u = Untimed::new();
        for s in &turning(100.0, 40.0, |m| m).held {
            let g = s.gyro.expect("a gyroscope");
            u.add(&Sample { mag: Some([20.0 + g[0], g[1], -45.0 + g[2]]), ..*s });
        }
        assert_eq!(u.rate(ACCEPT_REL_SE), None);
    }

    #[test]
    fn a_sensor_at_rest_gives_no_estimate() {
        let mut u = Untimed::new();
        for i in 0..2000 {
            let s = Sample { t_ms: i as f64 * 10.0, sensor: 0, acc: Some([0.0, 0.0, 9.81]), gyro: Some([0.3, -0.2, 0.1]), mag: Some([20.0, 0.0, -45.0]) };
            u.add(&s);
        }
        assert_eq!(u.rate(ACCEPT_REL_SE), None);
    }

    #[test]
    fn a_gyroscope_in_radians_gives_no_rate() {
        // Rates in rad/s read as deg/s: the turns look 57 times slower, so
        // the lines 57 times further apart, 100 Hz read as 1.75 Hz.
        let mut u = Untimed::new();
        let src = turning(100.0, 10.0, |m| m);
        for s in &src.held {
            u.add(&Sample { gyro: s.gyro.map(|g| g.map(f64::to_radians)), ..*s });
        }
        assert_eq!(u.rate(ACCEPT_REL_SE), None);
    }
}

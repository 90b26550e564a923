//! A survey walk: the virtual rod, with the mounting and intrinsic errors of
//! its own calibration stream (the [`Simulator`] made from the same
//! [`SimConfig`]), carried upright over a grid through a simulated building
//! ([`crate::map::building::Building`]) and held still on each grid point, as
//! the page's Survey mode records a grid. It writes the rod's protocol bytes
//! in chunks of simulated time, as [`Simulator::next_chunk`] does.
//!
//! The rod stands on the floor (its bottom end at `z = 0`), upright, turned
//! about the vertical by a heading of its own on each point, so sensor `k`
//! sits at `(x, y, heights_m[k])` in the building's frame (x, y on the floor,
//! z up) and reads the building's field there. Between two points it is
//! carried for `move_s`: position and heading follow the same smooth profile
//! `s(τ) = (1 − cos πτ)/2` as the simulator's moves, so the accelerometers
//! read the carrying acceleration `s''·Δp` and the gyroscopes the turn
//! `s'·Δψ`. The measurement model (gains, offsets, mounting, alignment,
//! noise) is the simulator's (docs/simulator.md); the noise has a seed
//! stream of its own, so the walk's noise is not the calibration stream's.

use serde::{Deserialize, Serialize};

use super::*;
use crate::map::building::{Building, Survey};

/// The walk's settings. Every field has a default ([`Default`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WalkConfig {
    /// The building's floor, m (`x` in `0..width_m`, `y` in `0..depth_m`).
    pub width_m: f64,
    pub depth_m: f64,
    /// Seed of the building ([`Building::random`]).
    pub building_seed: u64,
    /// Spacing of the grid of rod positions, m: serpentine rows along x from
    /// the corner (0, 0), as [`Survey::positions`] orders them.
    pub spacing_m: f64,
    /// Time the rod stands still on each point, s.
    pub hold_s: f64,
    /// Time it is carried from one point to the next, s.
    pub move_s: f64,
    /// Largest change of heading between two points, degrees.
    pub turn_deg: f64,
}

impl Default for WalkConfig {
    fn default() -> Self {
        WalkConfig { width_m: 4.0, depth_m: 3.0, building_seed: 5, spacing_m: 0.5, hold_s: 2.2, move_s: 0.8, turn_deg: 60.0 }
    }
}

/// The rod's place on the walk at one time.
struct WalkState {
    /// Rod → world (the building's frame).
    kin: Kin,
    /// Floor position of the rod's axis, m.
    floor_m: [f64; 2],
    /// Linear acceleration, m/s² (world frame); `None` while still.
    carried: Option<V3>,
}

/// The survey walk. Generates the stream on the fly from the cycle index.
#[derive(Debug, Clone)]
pub struct SurveyWalk {
    /// The rod: its sensor models and output format (noise seed of the walk's own).
    rod: Simulator,
    building: Building,
    cfg: WalkConfig,
    positions: Vec<[f64; 2]>,
    /// Heading on each point, rad (about z).
    headings: Vec<f64>,
    n_cycles: u64,
    next_cycle: u64,
    header_done: bool,
    until_ms: f64,
}

impl SurveyWalk {
    /// The rod of `rod` walked through the building of `walk`. Errors when
    /// either configuration is invalid or the rod is taller than the
    /// building's ceiling sources allow (every sensor must be below 3 m).
    pub fn new(rod: SimConfig, walk: WalkConfig) -> Result<SurveyWalk> {
        let finite = [walk.hold_s, walk.move_s, walk.turn_deg].iter().all(|v| v.is_finite());
        if !finite || walk.hold_s <= 0.0 || walk.move_s <= 0.0 || walk.turn_deg < 0.0 {
            return Err(Error::new(ErrorKind::BadConfig, "the walk's hold_s and move_s must be positive, turn_deg at least 0"));
        }
        let mut sim = Simulator::new(rod)?;
        if sim.cfg.heights_m[..sim.cfg.sensors].iter().any(|&h| h >= 3.0) {
            return Err(Error::new(ErrorKind::BadConfig, "a survey walk needs every sensor below 3 m (the building's ceiling)"));
        }
        let building = Building::random(walk.building_seed, walk.width_m, walk.depth_m)?;
        let survey = Survey { spacing_m: walk.spacing_m, ..Survey::default() };
        let positions = survey.positions(&building)?;
        if positions.len() > 5000 {
            return Err(Error::new(ErrorKind::BadConfig, "the walk's grid has more than 5000 points: a wider spacing, please"));
        }
        sim.noise_seed = derive_seed(sim.cfg.seed, STREAM_WALK_NOISE, 0);
        let mut rng = SplitMix64::new(derive_seed(sim.cfg.seed, STREAM_WALK_HEADING, 0));
        let turn = walk.turn_deg.to_radians();
        let mut heading = 0.0;
        let headings = positions
            .iter()
            .map(|_| {
                heading += rng.symmetric(turn);
                heading
            })
            .collect();
        let duration_s = positions.len() as f64 * walk.hold_s + (positions.len() as f64 - 1.0) * walk.move_s;
        let n_cycles = ((duration_s * sim.cfg.rate_hz) - 1e-6).ceil().max(1.0) as u64;
        Ok(SurveyWalk { rod: sim, building, cfg: walk, positions, headings, n_cycles, next_cycle: 0, header_done: false, until_ms: 0.0 })
    }

    /// The building walked through.
    pub fn building(&self) -> &Building {
        &self.building
    }

    /// The grid's rod positions (x, y), m, in the order walked.
    pub fn positions(&self) -> &[[f64; 2]] {
        &self.positions
    }

    /// Each sensor's height above the floor, m.
    pub fn heights_m(&self) -> &[f64] {
        &self.rod.cfg.heights_m[..self.rod.cfg.sensors]
    }

    /// The walk's settings.
    pub fn config(&self) -> &WalkConfig {
        &self.cfg
    }

    /// The rod whose errors the walk has (its calibration stream is
    /// `Simulator::new(rod.config().clone())`).
    pub fn rod(&self) -> &Simulator {
        &self.rod
    }

    /// Length of the stream, ms.
    pub fn duration_ms(&self) -> f64 {
        self.n_cycles as f64 * 1000.0 / self.rod.cfg.rate_hz
    }

    /// True once the whole stream has been emitted.
    pub fn is_done(&self) -> bool {
        self.header_done && self.next_cycle >= self.n_cycles
    }

    /// Appends the bytes for the next `ms` of simulated time (the header
    /// first). Appends nothing once done; negative or NaN `ms` count as 0.
    pub fn next_chunk(&mut self, ms: f64, out: &mut Vec<u8>) {
        if !self.header_done {
            self.write_header(out);
            self.header_done = true;
        }
        self.until_ms += ms.max(0.0);
        while self.next_cycle < self.n_cycles && (self.next_cycle as f64) * 1000.0 / self.rod.cfg.rate_hz < self.until_ms {
            self.write_cycle(self.next_cycle, out);
            self.next_cycle += 1;
        }
    }

    /// The whole (remaining) stream at once.
    pub fn generate_all(&mut self) -> Vec<u8> {
        let mut out = Vec::new();
        self.next_chunk(f64::INFINITY, &mut out);
        out
    }

    fn write_header(&self, out: &mut Vec<u8>) {
        if self.rod.cfg.format != SimFormat::MotioncalRaw {
            // Written with the stream's own number writers (no float formatting
            // machinery in the wasm module for one comment line).
            let c = &self.cfg;
            out.extend_from_slice(b"# rodcal survey walk seed=");
            push_u64(out, self.rod.cfg.seed);
            out.extend_from_slice(b" building_seed=");
            push_u64(out, c.building_seed);
            for (name, v) in [(" width_m=", c.width_m), (" depth_m=", c.depth_m), (" spacing_m=", c.spacing_m)] {
                out.extend_from_slice(name.as_bytes());
                push_fixed(out, v, 3);
            }
            out.extend_from_slice(b" points=");
            push_u64(out, self.positions.len() as u64);
            out.push(b'\n');
        }
        self.rod.write_columns(out);
    }

    fn write_cycle(&self, cycle: u64, out: &mut Vec<u8>) {
        let st = self.state_at(cycle as f64 / self.rod.cfg.rate_hz);
        let t_ms = self.rod.cycle_t_ms(cycle) as u64;
        self.rod.write_measured(t_ms, out, &|k| {
            let h = self.rod.cfg.heights_m[k];
            let b = self.building.field(&[st.floor_m[0], st.floor_m[1], h]);
            let m = self.rod.reading(&st.kin, k, b, st.carried);
            self.rod.measure_from(cycle, m, k)
        });
    }

    /// Where the rod is at `t_s`: still on a point, or carried to the next one.
    fn state_at(&self, t_s: f64) -> WalkState {
        let n = self.positions.len();
        let period = self.cfg.hold_s + self.cfg.move_s;
        let t = t_s.max(0.0);
        let i = ((t / period).floor() as usize).min(n - 1);
        let tau = t - i as f64 * period;
        let upright = |psi: f64| {
            let (s, c) = dmath::sin_cos(psi);
            [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        };
        if i + 1 >= n || tau < self.cfg.hold_s {
            let kin = Kin { q: upright(self.headings[i]), w: [0.0; 3], a: [0.0; 3], hold: Some(i), slipped: false };
            return WalkState { kin, floor_m: self.positions[i], carried: None };
        }
        // The simulator's move profile (path.rs): s, s' (1/s), s'' (1/s²).
        let big_t = self.cfg.move_s;
        let (sx, cx) = dmath::sin_cos(std::f64::consts::PI * (tau - self.cfg.hold_s) / big_t);
        let s = (1.0 - cx) / 2.0;
        let sd = std::f64::consts::PI / (2.0 * big_t) * sx;
        let sdd = std::f64::consts::PI * std::f64::consts::PI / (2.0 * big_t * big_t) * cx;
        let (p, q) = (self.positions[i], self.positions[i + 1]);
        let dp = [q[0] - p[0], q[1] - p[1]];
        let dpsi = self.headings[i + 1] - self.headings[i];
        let kin = Kin {
            q: upright(self.headings[i] + s * dpsi),
            // About the rod's axis, which is the vertical: the same in both frames.
            w: [0.0, 0.0, sd * dpsi],
            a: [0.0, 0.0, sdd * dpsi],
            hold: None,
            slipped: false,
        };
        WalkState { kin, floor_m: [p[0] + s * dp[0], p[1] + s * dp[1]], carried: Some([sdd * dp[0], sdd * dp[1], 0.0]) }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::protocol::{Parser, ParserConfig, Record};

    fn small() -> WalkConfig {
        WalkConfig { width_m: 1.0, depth_m: 0.5, spacing_m: 0.5, ..WalkConfig::default() }
    }

    #[test]
    fn the_walk_stands_on_each_grid_point_in_order_and_lasts_its_duration() {
        let w = SurveyWalk::new(SimConfig::default(), small()).unwrap();
        assert_eq!(w.positions(), &[[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [1.0, 0.5], [0.5, 0.5], [0.0, 0.5]]);
        let c = w.config();
        assert!((w.duration_ms() - 1000.0 * (6.0 * c.hold_s + 5.0 * c.move_s)).abs() <= 10.0);
        let st = w.state_at(c.hold_s + c.move_s + 0.5);
        assert_eq!(st.floor_m, [0.5, 0.0]);
        assert!(st.carried.is_none());
        let mid = w.state_at(c.hold_s + c.move_s / 2.0);
        assert!((mid.floor_m[0] - 0.25).abs() < 1e-9, "{:?}", mid.floor_m);
        assert!(mid.carried.is_some());
    }

    /// Without errors and noise the magnetometers read the building's true
    /// field at each sensor, turned into the rod frame by the heading.
    #[test]
    fn a_perfect_rod_reads_the_buildings_field_while_it_stands() {
        let rod = SimConfig { misalignment_deg: 0.0, ..crate::sim::tests::ideal_cfg() };
        let mut w = SurveyWalk::new(rod, small()).unwrap();
        let bytes = w.generate_all();
        assert!(w.is_done());
        let mut parser = Parser::new(ParserConfig::default());
        let mut records = Vec::new();
        parser.feed(&bytes, &mut records);
        parser.finish(&mut records);
        let period = w.cfg.hold_s + w.cfg.move_s;
        let mut checked = 0;
        for r in records {
            let Record::Sample(s) = r else { continue };
            let t = s.t_ms / 1000.0;
            let i = (t / period).floor() as usize;
            if i >= w.positions.len() || t - i as f64 * period >= w.cfg.hold_s {
                continue;
            }
            let k = s.sensor as usize;
            let p = w.positions[i];
            let b = w.building.field(&[p[0], p[1], w.heights_m()[k]]);
            let (sn, cs) = dmath::sin_cos(w.headings[i]);
            // World → rod: the transpose of the heading's turn.
            let want = [cs * b[0] + sn * b[1], -sn * b[0] + cs * b[1], b[2]];
            let got = s.mag.unwrap();
            for j in 0..3 {
                assert!((got[j] - want[j]).abs() < 1.5e-3, "sensor {k} at {p:?}: {got:?} vs {want:?}");
            }
            let acc = s.acc.unwrap();
            assert!((acc[2] - STANDARD_GRAVITY).abs() < 1e-3 && acc[0].abs() < 1e-3, "{acc:?}");
            checked += 1;
        }
        assert!(checked > 6 * 6 * 100, "{checked} samples checked");
    }

    #[test]
    fn bad_walks_are_refused_with_a_reason() {
        for bad in [
            WalkConfig { hold_s: 0.0, ..small() },
            WalkConfig { move_s: f64::NAN, ..small() },
            WalkConfig { spacing_m: 0.0, ..small() },
            WalkConfig { width_m: -1.0, ..small() },
            WalkConfig { width_m: 100.0, depth_m: 100.0, spacing_m: 0.1, ..small() },
        ] {
            let e = SurveyWalk::new(SimConfig::default(), bad.clone()).unwrap_err();
            assert_eq!(e.kind, ErrorKind::BadConfig, "{bad:?}: {e}");
        }
    }
}

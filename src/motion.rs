//! What the motion between poses contributes.
//!
//! - [`Thinned`]: every magnetometer sample (and every still accelerometer
//!   sample) reduced to one mean per small voxel of the raw vector space, so
//!   the ellipsoid fit sees an even coverage of directions and a long pause
//!   in one orientation weighs no more than a quick pass through it. Memory
//!   is bounded: past [`MotionConfig::max_voxels`] the voxels grow.
//! - [`GyroPairs`]: for every pair of sensors, the sufficient statistics of
//!   their simultaneous gyroscope rates (`w_a = R w_b`), from which the
//!   rotation is solved after each gyroscope's bias is known.
//!
//! May import: `pose` (cycles), `solve`, the crate's constants.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::Cycle;
use crate::MAX_SENSORS;

/// Settings of the motion accumulators.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotionConfig {
    /// Initial voxel edge for magnetometer samples, µT.
    pub mag_voxel_ut: f64,
    /// Initial voxel edge for still accelerometer samples, m/s².
    pub acc_voxel: f64,
    /// Most magnetometer voxels kept per sensor.
    pub max_voxels: usize,
    /// Most accelerometer voxels kept per sensor (still samples only).
    pub max_acc_voxels: usize,
    /// Smallest rate (both sensors of a pair) for a gyroscope pair to carry
    /// direction, deg/s.
    pub min_rate_dps: f64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig { mag_voxel_ut: 1.5, acc_voxel: 0.15, max_voxels: 2000, max_acc_voxels: 500, min_rate_dps: 15.0 }
    }
}

/// A cheap multiplicative hash for voxel keys (three small integers): the
/// default SipHash cost an eighth of the whole stream pipeline. Keys come
/// from sensor readings, which cannot be chosen to collide on purpose in a
/// way that matters here (the map is capped at `max_voxels`).
#[derive(Debug, Default, Clone, Copy)]
pub struct VoxelHasher(u64);

impl Hasher for VoxelHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u32(b as u32);
        }
    }
    fn write_i32(&mut self, i: i32) {
        self.write_u32(i as u32);
    }
    fn write_u32(&mut self, i: u32) {
        self.0 = (self.0.rotate_left(26) ^ i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
    fn finish(&self) -> u64 {
        self.0 ^ (self.0 >> 29)
    }
}

/// A voxel: its integer coordinates, `floor(x / voxel)` per axis.
type Key = (i32, i32, i32);

/// Voxel → (sum, count), stored as a map from the key to an index into a
/// list of sums, so that the voxel of the previous sample (the next sample
/// usually falls in it again) is updated without a lookup.
///
/// The map is the same as a map from the key to the sums would be: the same
/// hasher, capacity and sequence of insertions (never a removal), hence the
/// same iteration order, which [`Thinned::coarsen`] merges in. Every read
/// goes through the map: an entry of `vals` that no key points at (only a
/// restored list with a repeated key leaves one) is never seen.
#[derive(Debug, Clone)]
struct Cells {
    index: HashMap<Key, u32, BuildHasherDefault<VoxelHasher>>,
    vals: Vec<([f64; 3], u32)>,
    /// The voxel last added to and its index in `vals`.
    last: Option<(Key, u32)>,
}

impl Cells {
    fn with_capacity(n: usize) -> Cells {
        Cells {
            index: HashMap::with_capacity_and_hasher(n, Default::default()),
            vals: Vec::with_capacity(n),
            last: None,
        }
    }

    fn len(&self) -> usize {
        self.index.len()
    }

    /// The sums of voxel `k`, a new (zero) voxel when it has none.
    #[inline(always)]
    fn entry(&mut self, k: Key) -> &mut ([f64; 3], u32) {
        let i = match self.last {
            Some((last, i)) if last == k => i,
            _ => self.find(k),
        };
        &mut self.vals[i as usize]
    }

    /// The index of voxel `k` in `vals`, a new one when it has none; `k`
    /// becomes the last voxel.
    #[inline(never)]
    fn find(&mut self, k: Key) -> u32 {
        let next = self.vals.len() as u32; // at most max_voxels + 1 voxels per map
        let i = *self.index.entry(k).or_insert(next);
        if i == next {
            self.vals.push(([0.0; 3], 0));
        }
        self.last = Some((k, i));
        i
    }

    /// The voxels in the map's iteration order.
    fn iter(&self) -> impl Iterator<Item = (&Key, &([f64; 3], u32))> {
        self.index.iter().map(|(k, &i)| (k, &self.vals[i as usize]))
    }
}

impl PartialEq for Cells {
    /// The same voxels with the same sums (as maps compare: in any order).
    fn eq(&self, other: &Cells) -> bool {
        self.len() == other.len()
            && self.iter().all(|(k, v)| other.index.get(k).is_some_and(|&i| other.vals[i as usize] == *v))
    }
}

/// The voxels in key order (keys are unique, so the order is stable).
fn sorted(c: &Cells) -> Vec<(&Key, &([f64; 3], u32))> {
    let mut v: Vec<_> = c.iter().collect();
    crate::sort::sort_by(&mut v, &|a, b| a.0.cmp(b.0));
    v
}

/// Voxel-thinned raw vectors of one sensor and quantity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Thinned {
    /// Current voxel edge (input units).
    pub voxel: f64,
    max_voxels: usize,
    /// Voxel → (sum, count). Serialized as a list.
    #[serde(with = "voxel_list")]
    cells: Cells,
    /// Samples seen.
    pub samples: u64,
}

mod voxel_list {
    use super::*;
    use serde::{Deserializer, Serializer};
    pub fn serialize<S: Serializer>(c: &Cells, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(sorted(c).into_iter().map(|(k, (sum, n))| (k.0, k.1, k.2, sum, n)))
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Cells, D::Error> {
        let v: Vec<(i32, i32, i32, [f64; 3], u32)> = Vec::deserialize(d)?;
        // Collected as a map of the sums would be (same reservation, same
        // insertions in the same order; a repeated key keeps its first place
        // and takes the last sums).
        let index = v.iter().enumerate().map(|(i, &(a, b, c, _, _))| ((a, b, c), i as u32)).collect();
        let vals = v.into_iter().map(|(_, _, _, sum, n)| (sum, n)).collect();
        Ok(Cells { index, vals, last: None })
    }
}

/// `floor(x / voxel)` as an integer when its magnitude is below 1e9, as
/// `(x / voxel).floor()` checked and converted, without a call to `floor`.
#[inline]
fn voxel_coord(x: f64, voxel: f64) -> Option<i32> {
    let y = x / voxel;
    // Also false for NaN. Beyond 2e9 the floor is beyond 1e9 too.
    if !(y.abs() < 2e9) {
        return None;
    }
    let t = y as i64; // towards zero, exact here
    let f = if (t as f64) > y { t - 1 } else { t };
    (f.abs() < 1_000_000_000).then_some(f as i32)
}

impl Thinned {
    pub fn new(voxel: f64, max_voxels: usize) -> Self {
        let max_voxels = max_voxels.max(16);
        // Reserved up front so memory stays flat as the voxels fill.
        let cells = Cells::with_capacity(max_voxels + 1);
        Thinned { voxel: voxel.max(1e-9), max_voxels, cells, samples: 0 }
    }

    #[inline]
    fn key(&self, v: &[f64; 3]) -> Option<Key> {
        Some((voxel_coord(v[0], self.voxel)?, voxel_coord(v[1], self.voxel)?, voxel_coord(v[2], self.voxel)?))
    }

    pub fn add(&mut self, v: &[f64; 3]) {
        if !v.iter().all(|x| x.is_finite()) {
            return;
        }
        let Some(k) = self.key(v) else { return };
        self.samples += 1;
        let e = self.cells.entry(k);
        for i in 0..3 {
            e.0[i] += v[i];
        }
        // Saturating: a damaged session may hold a count of u32::MAX.
        e.1 = e.1.saturating_add(1);
        // At least 16, as `new` makes it: a restored session may say 0.
        while self.cells.len() > self.max_voxels.max(16) {
            self.coarsen();
        }
    }

    #[cold]
    fn coarsen(&mut self) {
        self.voxel *= 2.0;
        let old = std::mem::replace(&mut self.cells, Cells::with_capacity(self.max_voxels + 1));
        for (_, &(sum, n)) in old.iter() {
            let mean = [sum[0] / n as f64, sum[1] / n as f64, sum[2] / n as f64];
            if let Some(k) = self.key(&mean) {
                let e = self.cells.entry(k);
                for i in 0..3 {
                    e.0[i] += sum[i];
                }
                e.1 = e.1.saturating_add(n);
            }
        }
    }

    /// The voxel means and how many samples each averages, in a stable order.
    pub fn points_with_counts(&self) -> (Vec<Vector3<f64>>, Vec<u32>) {
        sorted(&self.cells).into_iter().map(|(_, (s, n))| (Vector3::new(s[0], s[1], s[2]) / *n as f64, *n)).unzip()
    }

    /// The voxel means, in a stable order.
    pub fn points(&self) -> Vec<Vector3<f64>> {
        sorted(&self.cells)
            .into_iter()
            .map(|(_, (s, n))| Vector3::new(s[0], s[1], s[2]) / *n as f64)
            .collect()
    }

    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.len() == 0
    }
}

/// Sums over simultaneous gyroscope rates of sensors `a` and `b`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PairSums {
    pub n: u64,
    /// `Σ wa`, `Σ wb`, deg/s.
    pub sa: [f64; 3],
    pub sb: [f64; 3],
    /// `Σ wa wa'`, `Σ wa wb'`, `Σ wb wb'` row-major, (deg/s)².
    pub saa: [[f64; 3]; 3],
    pub sab: [[f64; 3]; 3],
    pub sbb: [[f64; 3]; 3],
}

fn m(r: &[[f64; 3]; 3]) -> Matrix3<f64> {
    crate::solve::from_rows(r)
}

impl PairSums {
    fn add(&mut self, a: &[f64; 3], b: &[f64; 3]) {
        self.n += 1;
        for i in 0..3 {
            self.sa[i] += a[i];
            self.sb[i] += b[i];
            for j in 0..3 {
                self.saa[i][j] += a[i] * a[j];
                self.sab[i][j] += a[i] * b[j];
                self.sbb[i][j] += b[i] * b[j];
            }
        }
    }

    /// Bias-corrected second moments: `(Σ a a', Σ a b', Σ b b')` of
    /// `a − bias_a`, `b − bias_b`.
    pub fn centred(&self, bias_a: &Vector3<f64>, bias_b: &Vector3<f64>) -> (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>) {
        let n = self.n as f64;
        let sa = crate::solve::v3(self.sa);
        let sb = crate::solve::v3(self.sb);
        let aa = m(&self.saa) - bias_a * sa.transpose() - sa * bias_a.transpose() + n * bias_a * bias_a.transpose();
        let ab = m(&self.sab) - bias_a * sb.transpose() - sa * bias_b.transpose() + n * bias_a * bias_b.transpose();
        let bb = m(&self.sbb) - bias_b * sb.transpose() - sb * bias_b.transpose() + n * bias_b * bias_b.transpose();
        (aa, ab, bb)
    }
}

/// Gyroscope rate pairs of every sensor pair `a < b`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct GyroPairs {
    /// Indexed by [`GyroPairs::index`].
    pub pairs: Vec<PairSums>,
}

impl GyroPairs {
    pub fn new() -> Self {
        GyroPairs { pairs: vec![PairSums::default(); MAX_SENSORS * (MAX_SENSORS - 1) / 2] }
    }

    /// Index of the unordered pair `{a, b}`, `a != b`.
    pub fn index(a: usize, b: usize) -> usize {
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        // Pairs (0,1)..(0,5), (1,2).. in order.
        a * (2 * MAX_SENSORS - a - 1) / 2 + (b - a - 1)
    }

    /// Adds the rates of one cycle.
    pub fn add_cycle(&mut self, c: &Cycle, min_rate_dps: f64) {
        if self.pairs.len() != MAX_SENSORS * (MAX_SENSORS - 1) / 2 {
            *self = GyroPairs::new();
        }
        let rates: [Option<[f64; 3]>; MAX_SENSORS] = std::array::from_fn(|k| {
            c.samples[k].as_ref().and_then(|s| s.gyro).filter(|g| {
                // Beyond 1e100 deg/s a rate is a corrupt reading whose
                // products would overflow the sums to infinity.
                g.iter().all(|x| x.abs() < 1e100) && (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt() >= min_rate_dps
            })
        });
        for a in 0..MAX_SENSORS {
            let Some(wa) = rates[a] else { continue };
            for b in a + 1..MAX_SENSORS {
                if let Some(wb) = rates[b] {
                    self.pairs[Self::index(a, b)].add(&wa, &wb);
                }
            }
        }
    }

    /// Sums for `w_ref = R w_k`, as `(Σ r r', Σ r k', Σ k k', n)` with biases removed.
    pub fn for_pair(
        &self,
        reference: usize,
        k: usize,
        bias_ref: &Vector3<f64>,
        bias_k: &Vector3<f64>,
    ) -> Option<(Matrix3<f64>, Matrix3<f64>, Matrix3<f64>, u64)> {
        if reference == k || reference >= MAX_SENSORS || k >= MAX_SENSORS {
            return None;
        }
        let p = self.pairs.get(Self::index(reference, k))?;
        if p.n == 0 {
            return None;
        }
        if reference < k {
            let (aa, ab, bb) = p.centred(bias_ref, bias_k);
            Some((aa, ab, bb, p.n))
        } else {
            let (aa, ab, bb) = p.centred(bias_k, bias_ref);
            Some((bb, ab.transpose(), aa, p.n))
        }
    }
}


/// Unknowns of one row of the turn constraint (see [`TurnSums`]).
pub const TURN_DIM: usize = 21;
/// Packed upper triangle of a `TURN_DIM × TURN_DIM` matrix.
pub const TURN_PACKED: usize = TURN_DIM * (TURN_DIM + 1) / 2;
/// Length of one window of the turn constraint, ms: long enough that the
/// field's rate from a straight-line fit over its samples is far above the
/// magnetometer's noise, short enough that the turn in it stays small (the
/// mean-rate form below is exact to `θ²/12` for a steady turn: 0.8 % at
/// 90 °/s, which the rate ratio absorbs).
pub const TURN_WINDOW_MS: f64 = 200.0;
/// A gap between samples beyond this (ms) starts a new window.
const TURN_MAX_GAP_MS: f64 = 100.0;
/// Fewest samples in a window.
const TURN_MIN_SAMPLES: u32 = 5;

/// Index of `(i, j)`, `i <= j`, in a packed upper triangle of side `TURN_DIM`.
pub fn turn_index(i: usize, j: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    i * TURN_DIM - i * (i + 1) / 2 + j
}

/// One window's sums while it fills (times from its first sample, s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct TurnWindow {
    t0_ms: f64,
    t_last_ms: f64,
    n: u32,
    st: f64,
    stt: f64,
    sr: [f64; 3],
    str: [f64; 3],
    sw: [f64; 3],
}

/// Sums for the gyroscope's constraint on a magnetometer's axes (Kok &
/// Schön, "Magnetometer calibration using inertial sensors", IEEE Sensors J.
/// 2016: a constant field seen from a turning sensor obeys
/// `dm/dt = −ω × m` in the gyroscope's frame).
///
/// The calibrated field in the accelerometer/gyroscope frame is
/// `a = A W (r − o) = M r − p` for the raw reading `r`, with the map `A`,
/// the soft-iron matrix `W` and the offset `o` not known while the data
/// arrive, so the constraint is kept in the unknowns
/// `x = [vec M; s·vec M; s·p]` (21, `vec` by columns; `s` the ratio of the
/// gyroscope's rate to the field's, 1 when the units and the sense agree):
/// every window of [`TURN_WINDOW_MS`] gives three rows `L` of
/// `M ṙ + s [ω]× (M r̄ − p) = 0` (ṙ the slope of a least-squares line through
/// the window's raw field samples, `r̄` their mean, `ω` the mean rate in
/// rad/s with the latest still gyroscope reading taken off as its bias), and
/// `Σ L'L` is kept. Given `W`, `o` and `A` the cost is a quadratic form in
/// `vec A`, see [`TurnSums::forms`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TurnSums {
    /// Windows added.
    pub n: u64,
    /// `Σ L'L`, packed upper triangle ([`turn_index`]); raw field units²/s².
    pub s: Vec<f64>,
    #[serde(skip)]
    window: Option<TurnWindow>,
}

impl Default for TurnSums {
    fn default() -> Self {
        TurnSums { n: 0, s: vec![0.0; TURN_PACKED], window: None }
    }
}

impl TurnSums {
    /// Adds one sample: time (ms), raw field, gyroscope rate (deg/s) and the
    /// gyroscope's bias if one is known (deg/s). Windows turning slower than
    /// `min_rate_dps` add nothing (the field barely changes in them).
    pub fn add(&mut self, t_ms: f64, raw: &[f64; 3], rate: &[f64; 3], bias: Option<&[f64; 3]>, min_rate_dps: f64) {
        if self.s.len() != TURN_PACKED {
            *self = TurnSums::default();
        }
        let finite = |v: &[f64; 3]| v.iter().all(|x| x.is_finite() && x.abs() < 1e100);
        if !t_ms.is_finite() || !finite(raw) || !finite(rate) {
            self.window = None;
            return;
        }
        let gap = self.window.as_ref().is_some_and(|w| !(t_ms > w.t_last_ms && t_ms - w.t_last_ms <= TURN_MAX_GAP_MS));
        if gap {
            self.window = None;
        }
        let w = self.window.get_or_insert(TurnWindow { t0_ms: t_ms, ..TurnWindow::default() });
        let t = (t_ms - w.t0_ms) / 1000.0;
        w.t_last_ms = t_ms;
        w.n += 1;
        w.st += t;
        w.stt += t * t;
        for i in 0..3 {
            w.sr[i] += raw[i];
            w.str[i] += t * raw[i];
            w.sw[i] += rate[i];
        }
        if t_ms - w.t0_ms < TURN_WINDOW_MS {
            return;
        }
        let w = *w;
        self.window = None;
        let n = w.n as f64;
        let var_t = w.stt - w.st * w.st / n;
        if w.n < TURN_MIN_SAMPLES || var_t <= 0.0 {
            return;
        }
        let b = bias.copied().unwrap_or([0.0; 3]);
        let omega_dps: [f64; 3] = std::array::from_fn(|i| w.sw[i] / n - b[i]);
        if (omega_dps[0].powi(2) + omega_dps[1].powi(2) + omega_dps[2].powi(2)).sqrt() < min_rate_dps {
            return;
        }
        let om = omega_dps.map(f64::to_radians);
        let rdot: [f64; 3] = std::array::from_fn(|i| (w.str[i] - w.st * w.sr[i] / n) / var_t);
        let rbar: [f64; 3] = std::array::from_fn(|i| w.sr[i] / n);
        let cross = [[0.0, -om[2], om[1]], [om[2], 0.0, -om[0]], [-om[1], om[0], 0.0]];
        for i in 0..3 {
            // Row i: (ṙ' ⊗ I) vec M + [ω]× (r̄' ⊗ I) s·vec M − [ω]× s·p.
            let mut idx = [0usize; 11];
            let mut val = [0.0f64; 11];
            let mut k = 0;
            for j in 0..3 {
                idx[k] = i + 3 * j;
                val[k] = rdot[j];
                k += 1;
            }
            for l in 0..3 {
                if l == i {
                    continue;
                }
                for j in 0..3 {
                    idx[k] = 9 + l + 3 * j;
                    val[k] = cross[i][l] * rbar[j];
                    k += 1;
                }
                idx[k] = 18 + l;
                val[k] = -cross[i][l];
                k += 1;
            }
            for a in 0..k {
                for b in a..k {
                    self.s[turn_index(idx[a], idx[b])] += val[a] * val[b];
                }
            }
        }
        self.n += 1;
    }

    /// `Σ L'L` at `(i, j)` (symmetric).
    fn at(&self, i: usize, j: usize) -> f64 {
        self.s.get(turn_index(i, j)).copied().unwrap_or(0.0)
    }

    /// The cost `vec(A)' (G0 + 2s G1 + s² G2) vec(A)` as its three 9 × 9
    /// forms `(G0, G1, G2)` (column-major), for the magnetometer fit
    /// `m = W (r − o)`: with `x = [P + s Q] vec(A)`, `G0 = P'ΣP`,
    /// `G1 = (P'ΣQ + Q'ΣP)/2`, `G2 = Q'ΣQ`, where `vec(M) = (W' ⊗ I) vec(A)`
    /// and `p = A W o = ((W o)' ⊗ I) vec(A)`.
    pub fn forms(&self, w: &Matrix3<f64>, o: &Vector3<f64>) -> [[f64; 81]; 3] {
        let wo = w * o;
        // P: vec(M) in rows 0..9; Q: vec(M) in rows 9..18 and p in 18..21.
        // (W' ⊗ I)[(i + 3j), (k + 3l)] = W[l, j] δ_ik; ((Wo)' ⊗ I)[i, (k + 3l)] = (Wo)_l δ_ik.
        let mut pm = [[0.0f64; 9]; TURN_DIM];
        let mut qm = [[0.0f64; 9]; TURN_DIM];
        for r in 0..9 {
            let (i, j) = (r % 3, r / 3);
            for l in 0..3 {
                pm[r][i + 3 * l] = w[(l, j)];
                qm[9 + r][i + 3 * l] = w[(l, j)];
            }
        }
        for i in 0..3 {
            for l in 0..3 {
                qm[18 + i][i + 3 * l] = wo[l];
            }
        }
        // Σ·B, then A'(Σ·B).
        let times = |b: &[[f64; 9]; TURN_DIM]| -> Vec<[f64; 9]> {
            (0..TURN_DIM)
                .map(|r| {
                    let mut row = [0.0; 9];
                    for (c, bc) in b.iter().enumerate() {
                        let src = self.at(r, c);
                        if src != 0.0 {
                            for (x, y) in row.iter_mut().zip(bc) {
                                *x += src * y;
                            }
                        }
                    }
                    row
                })
                .collect()
        };
        let congruence = |a: &[[f64; 9]; TURN_DIM], sb: &[[f64; 9]]| -> [f64; 81] {
            let mut g = [0.0; 81];
            for (ar, sr) in a.iter().zip(sb) {
                for i in 0..9 {
                    if ar[i] != 0.0 {
                        for j in 0..9 {
                            g[i + 9 * j] += ar[i] * sr[j];
                        }
                    }
                }
            }
            g
        };
        let (sp, sq) = (times(&pm), times(&qm));
        let g0 = congruence(&pm, &sp);
        let g1 = congruence(&pm, &sq);
        let g2 = congruence(&qm, &sq);
        let mut g1s = [0.0; 81];
        for i in 0..9 {
            for j in 0..9 {
                g1s[i + 9 * j] = 0.5 * (g1[i + 9 * j] + g1[j + 9 * i]);
            }
        }
        [g0, g1s, g2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_pause_weighs_like_one_voxel() {
        let mut t = Thinned::new(1.0, 1000);
        for _ in 0..10_000 {
            t.add(&[20.2, 0.3, -44.1]);
        }
        t.add(&[-20.2, 0.3, -44.1]);
        assert_eq!(t.len(), 2);
        assert_eq!(t.samples, 10_001);
    }

    #[test]
    fn memory_is_bounded() {
        let mut t = Thinned::new(0.01, 100);
        for i in 0..100_000 {
            let x = i as f64 * 0.37;
            t.add(&[x.sin() * 50.0, x.cos() * 50.0, (x * 0.1).sin() * 50.0]);
        }
        assert!(t.len() <= 100);
        assert!(t.voxel > 0.01);
        t.add(&[f64::NAN, 0.0, 0.0]);
        t.add(&[1e300, 0.0, 0.0]);
        assert!(t.len() <= 100);
    }

    /// Thinning as it was done before [`Cells`] (a map of the sums, the key
    /// by `floor`): the reference the faster one must match bit for bit.
    struct Reference {
        voxel: f64,
        max_voxels: usize,
        cells: HashMap<Key, ([f64; 3], u32), BuildHasherDefault<VoxelHasher>>,
    }

    impl Reference {
        fn new(voxel: f64, max_voxels: usize) -> Self {
            let max_voxels = max_voxels.max(16);
            let cells = HashMap::with_capacity_and_hasher(max_voxels + 1, Default::default());
            Reference { voxel: voxel.max(1e-9), max_voxels, cells }
        }
        fn key(&self, v: &[f64; 3]) -> Option<Key> {
            let f = |x: f64| {
                let q = (x / self.voxel).floor();
                (q.abs() < 1e9).then_some(q as i32)
            };
            Some((f(v[0])?, f(v[1])?, f(v[2])?))
        }
        fn add(&mut self, v: &[f64; 3]) {
            if !v.iter().all(|x| x.is_finite()) {
                return;
            }
            let Some(k) = self.key(v) else { return };
            let e = self.cells.entry(k).or_insert(([0.0; 3], 0));
            for i in 0..3 {
                e.0[i] += v[i];
            }
            e.1 += 1;
            while self.cells.len() > self.max_voxels {
                self.voxel *= 2.0;
                let old = std::mem::replace(
                    &mut self.cells,
                    HashMap::with_capacity_and_hasher(self.max_voxels + 1, Default::default()),
                );
                for (_, (sum, n)) in old {
                    let mean = [sum[0] / n as f64, sum[1] / n as f64, sum[2] / n as f64];
                    if let Some(k) = self.key(&mean) {
                        let e = self.cells.entry(k).or_insert(([0.0; 3], 0));
                        for i in 0..3 {
                            e.0[i] += sum[i];
                        }
                        e.1 += n;
                    }
                }
            }
        }
        fn sums(&self) -> Vec<(Key, [u64; 3], u32)> {
            let mut v: Vec<_> = self.cells.iter().map(|(k, (s, n))| (*k, s.map(f64::to_bits), *n)).collect();
            v.sort_unstable_by_key(|e| e.0);
            v
        }
    }

    fn sums(t: &Thinned) -> Vec<(Key, [u64; 3], u32)> {
        sorted(&t.cells).into_iter().map(|(k, (s, n))| (*k, s.map(f64::to_bits), *n)).collect()
    }

    #[test]
    fn a_damaged_count_saturates() {
        let mut t = Thinned::new(1.5, 100);
        t.add(&[10.0, 20.0, 30.0]);
        // A hand-edited or damaged session: the voxel's count at u32::MAX.
        let mut json: serde_json::Value = serde_json::to_value(&t).expect("json");
        json["cells"][0][4] = serde_json::json!(u32::MAX);
        let mut back: Thinned = serde_json::from_value(json).expect("restores");
        back.add(&[10.1, 20.1, 30.1]); // the same voxel
        let (_, counts) = back.points_with_counts();
        assert_eq!(counts, vec![u32::MAX]);
    }

    #[test]
    fn voxel_coord_is_the_checked_floor() {
        let mut xs = vec![0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 1.5, -1.5, 2.999_999_999, -3.000_000_001, 1e-300, -1e-300];
        xs.extend([999_999_999.0, 999_999_999.5, -999_999_999.0, -999_999_999.5, -1e9, 1e9, 2e9, -2e9, 3e9, 1e300]);
        xs.extend([f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MAX, f64::MIN_POSITIVE]);
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..100_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let x = f64::from_bits(state);
            xs.push(x);
            xs.push((state >> 11) as f64 / (1u64 << 53) as f64 * 4e9 - 2e9);
            xs.push(((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 200.0);
        }
        for voxel in [1.5, 0.15, 3.0, 0.01, 1e-9, 7.3] {
            for &x in &xs {
                let q = (x / voxel).floor();
                let want = (q.abs() < 1e9).then_some(q as i32);
                assert_eq!(voxel_coord(x, voxel), want, "{x} / {voxel}");
            }
        }
    }

    #[test]
    fn thinning_matches_the_reference_bit_for_bit() {
        for (voxel, max) in [(1.5, 2000), (0.3, 100), (0.01, 16), (5.0, 50)] {
            let mut t = Thinned::new(voxel, max);
            let mut r = Reference::new(voxel, max);
            // Slow sweeps (many samples in a row in one voxel), jumps, noise, bad values.
            let mut state = 0x9e37_79b9_7f4a_7c15u64;
            for i in 0..60_000 {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let noise = ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.2;
                let a = i as f64 * 0.001;
                let v = match i % 997 {
                    0 => [f64::NAN, 0.0, 0.0],
                    1 => [1e300, 0.0, 0.0],
                    2 => [-0.0, 0.0, -0.0],
                    _ if i % 7 == 0 => [noise * 300.0, -noise * 200.0, 50.0],
                    _ => [50.0 * a.cos() + noise, 50.0 * a.sin() - noise, 20.0 * (0.3 * a).sin() + noise],
                };
                t.add(&v);
                r.add(&v);
            }
            assert_eq!(t.voxel.to_bits(), r.voxel.to_bits());
            assert!(t.voxel > voxel, "coarsened");
            assert_eq!(sums(&t), r.sums(), "voxel {voxel}, max {max}");
            // A restored copy goes on as the original.
            let mut back: Thinned = serde_json::from_str(&serde_json::to_string(&t).expect("json")).expect("back");
            assert_eq!(back, t);
            for i in 0..5_000 {
                let a = i as f64 * 0.01;
                let v = [60.0 * a.sin(), 60.0 * a.cos(), 10.0 * a.sin()];
                back.add(&v);
                t.add(&v);
            }
            assert_eq!(back, t);
            assert_eq!(sums(&back), sums(&t));
        }
    }

    #[test]
    fn pair_index_is_a_bijection() {
        let mut seen = std::collections::HashSet::new();
        for a in 0..MAX_SENSORS {
            for b in a + 1..MAX_SENSORS {
                let i = GyroPairs::index(a, b);
                assert_eq!(i, GyroPairs::index(b, a));
                assert!(i < 15 && seen.insert(i));
            }
        }
    }

    #[test]
    fn bias_removal_matches_direct_sums() {
        let mut p = PairSums::default();
        let ba = Vector3::new(0.5, -0.2, 0.1);
        let bb = Vector3::new(-0.3, 0.4, 0.2);
        let mut direct = Matrix3::zeros();
        for i in 0..50 {
            let x = i as f64;
            let a = [x.sin() * 30.0, x.cos() * 20.0, 5.0];
            let b = [x.cos() * 30.0, 3.0, x.sin() * 20.0];
            p.add(&a, &b);
            direct += (crate::solve::v3(a) - ba) * (crate::solve::v3(b) - bb).transpose();
        }
        let (_, ab, _) = p.centred(&ba, &bb);
        assert!((ab - direct).norm() < 1e-9);
    }
}

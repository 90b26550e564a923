//! One pass over the samples into the normal equations of the reduced-rank
//! model, with memory `O(m²)` whatever the number of samples.
//!
//! The model (Solin et al. 2018, Sec. III; Solin & Särkkä 2020, Sec. 4) is
//! linear in its weights: `y = Φ θ + ε`, and a fit needs only `Φ'Φ`, `Φ'y`
//! and `y'y`. Summed sample by sample `Φ'Φ` costs `O(n m²)`. Because every
//! eigenfunction is a product of sines (see [`super::basis`]), each entry of
//! `Φ'Φ` is a signed sum of eight entries of one table of cosine sums,
//!
//! `T[p, q, r] = Σ_i cos(p θ1_i) cos(q θ2_i) cos(r θ3_i)`, `p, q, r = 0..=2 J_d`,
//!
//! by `sin a sin b = (cos(a−b) − cos(a+b))/2` and
//! `cos a cos b = (cos(a−b) + cos(a+b))/2`; the table costs
//! `O(n J1 J2 J3)` (accumulated in blocks of samples as a matrix product,
//! `(cos q θ2 cos r θ3)_i ⊗ (cos p θ1)_i` summed over the block) and the
//! matrix then `O(m²)`. `Φ'y` and the sums of the features take the same
//! route: `Σ_i y_i u(j1 θ1_i) v(j2 θ2_i) w(j3 θ3_i)` (u, v, w sines or
//! cosines) is a table of `O(J1 J2 J3)` entries. Nothing keeps `Φ`.
//!
//! The two models:
//! - [`MapKind::Vector`]: `θ = (w_1..w_m, B0)`, `B(x) = −Σ_j w_j ∇ϕ_j(x) + B0`
//!   (the potential's gradient plus the Earth's field `B0`, µT); three
//!   observations per sample.
//! - [`MapKind::HeadingFree`]: for each of the three quantities its own
//!   `θ = (w_1..w_m, c0)`, `f(x) = Σ_j w_j ϕ_j(x) + c0`; the three share `Φ'Φ`.

use nalgebra::{DMatrix, DVector};

use super::basis::{harmonics, Basis};
use super::{MapKind, Sample};
use crate::error::{Error, ErrorKind, Result};

/// Columns (vertical lines of samples) per block of the tables' matrix products.
const BLOCK: usize = 128;

/// The normal equations of one model: `Φ'Φ θ = Φ'y` before the prior.
#[derive(Debug, Clone)]
pub struct NormalEquations {
    /// `Φ'Φ`, `M × M`, `M = m + 3` (vector) or `m + 1` (scalar).
    pub ata: DMatrix<f64>,
    /// `Φ'y`, length `M`, µT (times the feature's unit).
    pub aty: DVector<f64>,
    /// `y'y`, µT².
    pub yty: f64,
    /// Number of scalar observations (3 per sample for a vector map), `N`.
    pub n_obs: usize,
}

/// The samples of one vertical line (one rod position: the same `x, y`,
/// one sample per sensor height) summed along `z` before they enter the
/// tables: the `x` and `y` factors are shared, so the line adds one column
/// to each product instead of one per sample.
#[derive(Debug, Clone, Default)]
struct Line {
    /// Its floor position, m (bit-equal for every sample of the line).
    xy: [f64; 2],
    /// Samples in it.
    n: usize,
    /// `Σ_i cos(r θ3_i)`, `r = 0..=2 J3`: the table's `z` factor.
    cz: Vec<f64>,
    /// For each pattern and each of its `K` values `y_k` (or 1), the sum
    /// over the line of `y_k · w(j3 θ3_i)`, `j3 = 0..=J3` (`w` the pattern's
    /// `z` factor): `K` blocks of `J3 + 1`.
    wz: Vec<Vec<f64>>,
}

/// Running sums over the samples of a map.
#[derive(Debug, Clone)]
pub struct Accumulator {
    basis: Basis,
    kind: MapKind,
    dims: [usize; 3],
    /// The cosine table as a `(Q R) × P` matrix (column-major: flat index
    /// `(p Q + q) R + r`).
    table: DMatrix<f64>,
    /// The right-hand sides by the same product structure: for each factor
    /// pattern `t`, `gt[t] = Σ_lines R_t L_t'`, a `(K J2' J3') × J1'` matrix
    /// (`J' = J + 1`; row `(k J2' + j2) J3' + j3`, column `j1`) of sums of
    /// `y_k u(j1) v(j2) w(j3)` (`y_k` a value or 1; see [`Accumulator::g`]).
    gt: Vec<DMatrix<f64>>,
    ysum: [f64; 3],
    yy: [f64; 3],
    n: usize,
    /// Lines that went into the tables.
    lines: usize,
    // Block buffers: one column (or row) per line.
    c1: DMatrix<f64>,
    c23t: DMatrix<f64>,
    lf: Vec<DMatrix<f64>>,
    rf: Vec<DMatrix<f64>>,
    filled: usize,
    /// The line being summed (`n == 0`: none), with the `x`, `y` factors of
    /// its position.
    line: Line,
    s: [Vec<f64>; 3],
    c: [Vec<f64>; 3],
}

impl Accumulator {
    pub fn new(basis: Basis, kind: MapKind) -> Accumulator {
        let dims = basis.max_index.map(|j| 2 * j + 1);
        let jp = basis.max_index.map(|j| j + 1);
        let (patterns, k) = Self::patterns(kind);
        Accumulator {
            table: DMatrix::zeros(dims[1] * dims[2], dims[0]),
            gt: (0..patterns).map(|_| DMatrix::zeros(k * jp[1] * jp[2], jp[0])).collect(),
            ysum: [0.0; 3],
            yy: [0.0; 3],
            n: 0,
            lines: 0,
            c1: DMatrix::zeros(BLOCK, dims[0]),
            c23t: DMatrix::zeros(dims[1] * dims[2], BLOCK),
            lf: (0..patterns).map(|_| DMatrix::zeros(BLOCK, jp[0])).collect(),
            rf: (0..patterns).map(|_| DMatrix::zeros(k * jp[1] * jp[2], BLOCK)).collect(),
            filled: 0,
            line: Line { xy: [0.0; 2], n: 0, cz: vec![0.0; dims[2]], wz: (0..patterns).map(|_| vec![0.0; k * jp[2]]).collect() },
            s: Default::default(),
            c: Default::default(),
            dims,
            basis,
            kind,
        }
    }

    /// Factor patterns and values per pattern: vector: three patterns (one
    /// a component), each `[y_c, 1]` (`K = 2`); heading-free: one,
    /// `[y0, y1, y2, 1]` (`K = 4`).
    fn patterns(kind: MapKind) -> (usize, usize) {
        if kind == MapKind::Vector {
            (3, 2)
        } else {
            (1, 4)
        }
    }

    pub fn basis(&self) -> &Basis {
        &self.basis
    }

    pub fn kind(&self) -> MapKind {
        self.kind
    }

    /// Samples added so far.
    pub fn samples(&self) -> usize {
        self.n
    }

    /// Adds one sample. A position outside the domain (where every
    /// eigenfunction vanishes) or a value that is not finite is refused.
    /// Consecutive samples at the same `x, y` (a rod's sensors) share one
    /// vertical line: the sums are the same, the work a sixth for a rod of six.
    pub fn add(&mut self, sample: &Sample) -> Result<()> {
        let x = sample.position_m;
        let y = sample.value_ut;
        if !x.iter().chain(y.iter()).all(|v| v.is_finite()) {
            return Err(Error::new(
                ErrorKind::NotFinite,
                "a sample's position or field is not finite",
            ));
        }
        if !self.basis.domain.contains(&x) {
            return Err(Error::new(
                ErrorKind::Degenerate,
                format!(
                    "the sample at ({:.3}, {:.3}, {:.3}) m is outside the map's domain",
                    x[0], x[1], x[2]
                ),
            ));
        }
        let same = self.line.n > 0 && self.line.xy[0].to_bits() == x[0].to_bits() && self.line.xy[1].to_bits() == x[1].to_bits();
        if !same {
            self.close_line();
            self.line.xy = [x[0], x[1]];
        }
        // cos(rθ3) for r = 0..=2 J3: the table's z factor; the same
        // recurrence gives sin and cos up to J3 for the features. The x and
        // y factors are the line's (when it is closed).
        let t = self.basis.domain.phase(&x);
        harmonics(t[2], self.dims[2] - 1, &mut self.s[2], &mut self.c[2]);
        let (c, s) = (&self.c, &self.s);
        let line = &mut self.line;
        for (a, b) in line.cz.iter_mut().zip(&c[2]) {
            *a += b;
        }
        let jz = self.basis.max_index[2] + 1;
        let sum = |wz: &mut Vec<f64>, w: &[f64], ys: &[f64]| {
            for (kk, yv) in ys.iter().enumerate() {
                for (a, b) in wz[kk * jz..(kk + 1) * jz].iter_mut().zip(&w[..jz]) {
                    *a += yv * b;
                }
            }
        };
        match self.kind {
            MapKind::Vector => {
                sum(&mut line.wz[0], &s[2], &[y[0], 1.0]);
                sum(&mut line.wz[1], &s[2], &[y[1], 1.0]);
                sum(&mut line.wz[2], &c[2], &[y[2], 1.0]);
            }
            MapKind::HeadingFree => sum(&mut line.wz[0], &s[2], &[y[0], y[1], y[2], 1.0]),
        }
        line.n += 1;
        for q in 0..3 {
            self.ysum[q] += y[q];
            self.yy[q] += y[q] * y[q];
        }
        self.n += 1;
        Ok(())
    }

    /// The line being summed into the block buffers (one column each), then
    /// an empty line.
    fn close_line(&mut self) {
        if self.line.n == 0 {
            return;
        }
        let b = self.filled;
        let dims = self.dims;
        let jp = self.basis.max_index.map(|j| j + 1);
        // The x and y factors of the line (its samples share them): cos(pθ)
        // for p = 0..=2J, and sin, cos up to J.
        let t = self.basis.domain.phase(&[self.line.xy[0], self.line.xy[1], self.basis.domain.center_m[2]]);
        for d in 0..2 {
            harmonics(t[d], dims[d] - 1, &mut self.s[d], &mut self.c[d]);
        }
        let (c, s) = (&self.c, &self.s);
        for p in 0..dims[0] {
            self.c1[(b, p)] = c[0][p];
        }
        {
            let r = dims[2];
            let mut col = self.c23t.column_mut(b);
            for q in 0..dims[1] {
                let cq = c[1][q];
                for k in 0..r {
                    col[q * r + k] = cq * self.line.cz[k];
                }
            }
        }
        let (_, kv) = Self::patterns(self.kind);
        // (first-axis factor, second) of each pattern: cos for the
        // differentiated axis, sin for the others; the third is in `wz`.
        let fill = |lf: &mut DMatrix<f64>, rf: &mut DMatrix<f64>, u: &[f64], v: &[f64], wz: &[f64]| {
            for a in 0..jp[0] {
                lf[(b, a)] = u[a];
            }
            let mut col = rf.column_mut(b);
            for kk in 0..kv {
                for q in 0..jp[1] {
                    for r in 0..jp[2] {
                        col[(kk * jp[1] + q) * jp[2] + r] = v[q] * wz[kk * jp[2] + r];
                    }
                }
            }
        };
        let (lf, rf, wz) = (&mut self.lf, &mut self.rf, &self.line.wz);
        match self.kind {
            MapKind::Vector => {
                fill(&mut lf[0], &mut rf[0], &c[0], &s[1], &wz[0]);
                fill(&mut lf[1], &mut rf[1], &s[0], &c[1], &wz[1]);
                fill(&mut lf[2], &mut rf[2], &s[0], &s[1], &wz[2]);
            }
            MapKind::HeadingFree => fill(&mut lf[0], &mut rf[0], &s[0], &s[1], &wz[0]),
        }
        self.line.n = 0;
        self.line.cz.iter_mut().for_each(|v| *v = 0.0);
        self.line.wz.iter_mut().for_each(|w| w.iter_mut().for_each(|v| *v = 0.0));
        self.lines += 1;
        self.filled += 1;
        if self.filled == BLOCK {
            self.flush();
        }
    }

    /// Adds the block's products to the sums.
    fn flush(&mut self) {
        let b = self.filled;
        if b == 0 {
            return;
        }
        // table (QR × P) += c23t[:, ..b] · c1[..b, :]
        let c23 = self.c23t.columns(0, b);
        let c1 = self.c1.rows(0, b);
        self.table.gemm(1.0, &c23, &c1, 1.0);
        for t in 0..self.gt.len() {
            let r = self.rf[t].columns(0, b);
            let l = self.lf[t].rows(0, b);
            self.gt[t].gemm(1.0, &r, &l, 1.0);
        }
        self.filled = 0;
    }

    /// Everything summed so far into the tables.
    fn settle(&mut self) {
        self.close_line();
        self.flush();
    }

    /// Merges another accumulator of the same basis and kind into this one
    /// (sums of disjoint sample sets add).
    pub fn merge(&mut self, mut other: Accumulator) -> Result<()> {
        if other.basis != self.basis || other.kind != self.kind {
            return Err(Error::new(
                ErrorKind::BadConfig,
                "accumulators of different bases cannot be merged",
            ));
        }
        self.settle();
        other.settle();
        self.table += &other.table;
        for (a, b) in self.gt.iter_mut().zip(&other.gt) {
            *a += b;
        }
        for q in 0..3 {
            self.ysum[q] += other.ysum[q];
            self.yy[q] += other.yy[q];
        }
        self.n += other.n;
        self.lines += other.lines;
        Ok(())
    }

    /// `m × 4`: vector: `[Σ h·y, Σ h_x, Σ h_y, Σ h_z]` with `h_c = −∂ϕ/∂x_c`;
    /// heading-free: `[Σ ϕ y_0, Σ ϕ y_1, Σ ϕ y_2, Σ ϕ]`, each basis function's
    /// entry read from the product tables `gt`.
    fn g(&self) -> DMatrix<f64> {
        let m = self.basis.len();
        let jp = self.basis.max_index.map(|j| j + 1);
        let norm = self.basis.norm();
        let mut g = DMatrix::zeros(m, 4);
        // Rows of one value's block of `gt`.
        let kblock = jp[1] * jp[2];
        for (k, j) in self.basis.indices.iter().enumerate() {
            let (a, row) = (j[0] as usize, j[1] as usize * jp[2] + j[2] as usize);
            match self.kind {
                MapKind::Vector => {
                    for c in 0..3 {
                        let f = -norm * self.basis.omega[k][c];
                        g[(k, 0)] += f * self.gt[c][(row, a)];
                        g[(k, 1 + c)] = f * self.gt[c][(kblock + row, a)];
                    }
                }
                MapKind::HeadingFree => {
                    for q in 0..4 {
                        g[(k, q)] = norm * self.gt[0][(q * kblock + row, a)];
                    }
                }
            }
        }
        g
    }

    /// `T[p, q, r]`.
    fn t(&self, p: usize, q: usize, r: usize) -> f64 {
        self.table[(q * self.dims[2] + r, p)]
    }

    /// `Σ_i ϕ_j(x_i) ϕ_k(x_i)` (`scalar = true`) or
    /// `Σ_i ∇ϕ_j(x_i) · ∇ϕ_k(x_i)` from the table, for every pair.
    fn gram(&self, scalar: bool) -> DMatrix<f64> {
        let m = self.basis.len();
        let norm2 = self.basis.norm() * self.basis.norm() / 8.0;
        let mut out = DMatrix::zeros(m, m);
        for jj in 0..m {
            let j = self.basis.indices[jj];
            let wj = self.basis.omega[jj];
            for kk in 0..=jj {
                let k = self.basis.indices[kk];
                let wk = self.basis.omega[kk];
                let mut t = [0.0; 8];
                let dif = [0, 1, 2].map(|d| (j[d] as i32 - k[d] as i32).unsigned_abs() as usize);
                let sum = [0, 1, 2].map(|d| j[d] as usize + k[d] as usize);
                for (bits, tv) in t.iter_mut().enumerate() {
                    let pick = |d: usize| if bits & (1 << d) != 0 { sum[d] } else { dif[d] };
                    *tv = self.t(pick(0), pick(1), pick(2));
                }
                // sign of term `bits` when the axes in `cos_axes` are cos·cos
                // (their sum term is +) and the others sin·sin (sum term −).
                let signed = |cos_axes: usize| -> f64 {
                    let mut acc = 0.0;
                    for (bits, tv) in t.iter().enumerate() {
                        let neg = (bits & !cos_axes & 7).count_ones() % 2 == 1;
                        acc += if neg { -tv } else { *tv };
                    }
                    acc
                };
                let v = if scalar {
                    norm2 * signed(0)
                } else {
                    norm2
                        * (wj[0] * wk[0] * signed(1)
                            + wj[1] * wk[1] * signed(2)
                            + wj[2] * wk[2] * signed(4))
                };
                out[(jj, kk)] = v;
                out[(kk, jj)] = v;
            }
        }
        out
    }

    /// The normal equations of each model: one for a vector map, three (for
    /// `b_total, b_vertical, b_horizontal`) for a heading-free one.
    pub fn normal_equations(&mut self) -> Vec<NormalEquations> {
        self.settle();
        let m = self.basis.len();
        let n = self.n as f64;
        let g = self.g();
        match self.kind {
            MapKind::Vector => {
                let big = m + 3;
                let mut ata = DMatrix::zeros(big, big);
                ata.view_mut((0, 0), (m, m)).copy_from(&self.gram(false));
                for c in 0..3 {
                    for j in 0..m {
                        ata[(j, m + c)] = g[(j, 1 + c)];
                        ata[(m + c, j)] = g[(j, 1 + c)];
                    }
                    ata[(m + c, m + c)] = n;
                }
                let mut aty = DVector::zeros(big);
                for j in 0..m {
                    aty[j] = g[(j, 0)];
                }
                for c in 0..3 {
                    aty[m + c] = self.ysum[c];
                }
                vec![NormalEquations {
                    ata,
                    aty,
                    yty: self.yy.iter().sum(),
                    n_obs: 3 * self.n,
                }]
            }
            MapKind::HeadingFree => {
                let gram = self.gram(true);
                (0..3)
                    .map(|q| {
                        let mut ata = DMatrix::zeros(m + 1, m + 1);
                        ata.view_mut((0, 0), (m, m)).copy_from(&gram);
                        for j in 0..m {
                            ata[(j, m)] = g[(j, 3)];
                            ata[(m, j)] = g[(j, 3)];
                        }
                        ata[(m, m)] = n;
                        let mut aty = DVector::zeros(m + 1);
                        for j in 0..m {
                            aty[j] = g[(j, q)];
                        }
                        aty[m] = self.ysum[q];
                        NormalEquations {
                            ata,
                            aty,
                            yty: self.yy[q],
                            n_obs: self.n,
                        }
                    })
                    .collect()
            }
        }
    }
}

/// The feature rows of one sample (for tests and the exact reference):
/// `M` values per observation, as the accumulator sums them.
pub fn features(basis: &Basis, kind: MapKind, x: &[f64; 3]) -> Vec<Vec<f64>> {
    let m = basis.len();
    let mut phi = vec![0.0; m];
    let mut g = [vec![0.0; m], vec![0.0; m], vec![0.0; m]];
    {
        let [g0, g1, g2] = &mut g;
        basis.eval(x, &mut phi, &mut [g0, g1, g2]);
    }
    match kind {
        MapKind::Vector => (0..3)
            .map(|c| {
                let mut row: Vec<f64> = g[c].iter().map(|v| -v).collect();
                row.extend((0..3).map(|d| if d == c { 1.0 } else { 0.0 }));
                row
            })
            .collect(),
        MapKind::HeadingFree => {
            let mut row = phi;
            row.push(1.0);
            vec![row]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::basis::Domain;

    fn samples(n: usize) -> Vec<Sample> {
        let mut s = 7u64;
        let mut r = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| Sample {
                position_m: [4.0 * r() - 1.0, 3.0 * r() + 0.5, 1.5 * r()],
                value_ut: [20.0 + r(), -3.0 + r(), -40.0 + 2.0 * r()],
            })
            .collect()
    }

    fn direct(basis: &Basis, kind: MapKind, data: &[Sample]) -> Vec<NormalEquations> {
        let mm = basis.len() + if kind == MapKind::Vector { 3 } else { 1 };
        let models = if kind == MapKind::Vector { 1 } else { 3 };
        (0..models)
            .map(|q| {
                let mut ata = DMatrix::zeros(mm, mm);
                let mut aty = DVector::zeros(mm);
                let mut yty = 0.0;
                let mut n_obs = 0;
                for s in data {
                    for (c, row) in features(basis, kind, &s.position_m).iter().enumerate() {
                        let h = DVector::from_column_slice(row);
                        let y = if kind == MapKind::Vector {
                            s.value_ut[c]
                        } else {
                            s.value_ut[q]
                        };
                        ata += &h * h.transpose();
                        aty += &h * y;
                        yty += y * y;
                        n_obs += 1;
                    }
                }
                NormalEquations {
                    ata,
                    aty,
                    yty,
                    n_obs,
                }
            })
            .collect()
    }

    /// Samples on vertical lines, as a rod gives them: `n` lines of six
    /// heights, and some lines cut short or repeated at the same place after
    /// another (a new line, not a continuation).
    fn rod_samples(n: usize) -> Vec<Sample> {
        let scattered = samples(n);
        let mut out = Vec::new();
        for (i, s) in scattered.iter().enumerate() {
            let heights = if i % 7 == 3 { 2 } else { 6 };
            for k in 0..heights {
                let mut t = *s;
                t.position_m[2] = 0.2 + 0.25 * k as f64;
                t.value_ut[0] += 0.1 * k as f64;
                t.value_ut[2] -= 0.3 * (k * i % 5) as f64;
                out.push(t);
            }
            if i % 11 == 0 {
                out.push(scattered[0]);
            }
        }
        out
    }

    #[test]
    fn vertical_lines_give_the_direct_sums() {
        let data = rod_samples(60);
        let dom = Domain::around(data.iter().map(|s| &s.position_m), &Default::default())
            .expect("domain");
        let basis = Basis::new(dom, 70).expect("basis");
        for kind in [MapKind::Vector, MapKind::HeadingFree] {
            let mut acc = Accumulator::new(basis.clone(), kind);
            for s in &data {
                acc.add(s).expect("add");
            }
            let got = acc.normal_equations();
            assert!(acc.lines < data.len() / 4, "the lines are found: {} for {} samples", acc.lines, data.len());
            for (g, w) in got.iter().zip(&direct(&basis, kind, &data)) {
                assert!((&g.ata - &w.ata).amax() < 1e-9 * w.ata.amax(), "{kind:?}: ata off by {}", (&g.ata - &w.ata).amax());
                assert!((&g.aty - &w.aty).amax() < 1e-9 * w.aty.amax(), "{kind:?}: aty");
                assert!((g.yty - w.yty).abs() < 1e-9 * w.yty);
            }
        }
    }

    #[test]
    fn the_cosine_table_gives_the_direct_sums() {
        let data = samples(300);
        let dom = Domain::around(data.iter().map(|s| &s.position_m), &Default::default())
            .expect("domain");
        let basis = Basis::new(dom, 60).expect("basis");
        for kind in [MapKind::Vector, MapKind::HeadingFree] {
            let mut acc = Accumulator::new(basis.clone(), kind);
            for s in &data {
                acc.add(s).expect("add");
            }
            let got = acc.normal_equations();
            let want = direct(&basis, kind, &data);
            assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(&want) {
                let scale = w.ata.amax();
                assert!(
                    (&g.ata - &w.ata).amax() < 1e-9 * scale,
                    "{kind:?}: ata off by {}",
                    (&g.ata - &w.ata).amax()
                );
                assert!((&g.aty - &w.aty).amax() < 1e-9 * w.aty.amax());
                assert!((g.yty - w.yty).abs() < 1e-9 * w.yty);
                assert_eq!(g.n_obs, w.n_obs);
            }
        }
    }

    #[test]
    fn merged_halves_equal_one_pass() {
        let data = samples(400);
        let dom = Domain::around(data.iter().map(|s| &s.position_m), &Default::default())
            .expect("domain");
        let basis = Basis::new(dom, 40).expect("basis");
        let mut one = Accumulator::new(basis.clone(), MapKind::Vector);
        let mut a = Accumulator::new(basis.clone(), MapKind::Vector);
        let mut b = Accumulator::new(basis, MapKind::Vector);
        for (i, s) in data.iter().enumerate() {
            one.add(s).expect("add");
            if i % 3 == 0 { a.add(s) } else { b.add(s) }.expect("add");
        }
        a.merge(b).expect("merge");
        let (x, y) = (&one.normal_equations()[0], &a.normal_equations()[0]);
        assert!((&x.ata - &y.ata).amax() < 1e-9 * x.ata.amax());
        assert_eq!(a.samples(), 400);
    }

    #[test]
    fn bad_samples_are_refused() {
        let dom = Domain {
            center_m: [0.0; 3],
            half_extent_m: [1.0; 3],
        };
        let mut acc = Accumulator::new(Basis::new(dom, 8).expect("basis"), MapKind::Vector);
        assert!(acc
            .add(&Sample {
                position_m: [0.0, f64::NAN, 0.0],
                value_ut: [1.0; 3]
            })
            .is_err());
        assert!(acc
            .add(&Sample {
                position_m: [0.0; 3],
                value_ut: [1.0, f64::INFINITY, 0.0]
            })
            .is_err());
        assert!(acc
            .add(&Sample {
                position_m: [2.0, 0.0, 0.0],
                value_ut: [1.0; 3]
            })
            .is_err());
        assert_eq!(acc.samples(), 0);
    }
}

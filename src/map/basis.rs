//! The reduced-rank basis: Laplace eigenfunctions of a box around the data.
//!
//! Source: A. Solin, S. Särkkä, "Hilbert space methods for reduced-rank
//! Gaussian process regression", Statistics and Computing 30, 2020. On the
//! box `Ω = [c − L, c + L]` (per axis) with Dirichlet boundary conditions the
//! eigenfunctions and eigenvalues of `−∇²` are (their eqs. for a hypercube)
//!
//! `ϕ_j(x) = Π_d L_d^(−1/2) sin(ω_jd (x_d − c_d + L_d))`, `ω_jd = π j_d / (2 L_d)`,
//! `λ_j = Σ_d ω_jd²`, with `j_d = 1, 2, ...`,
//!
//! and a stationary covariance is approximated by
//! `k(x, x') ≈ Σ_j S(√λ_j) ϕ_j(x) ϕ_j(x')`, `S` its spectral density. The `m`
//! functions kept are those of the `m` smallest eigenvalues.
//!
//! The squared-exponential covariance `k(r) = σ² exp(−r² / (2 l²))` in three
//! dimensions has `S(ω) = σ² (2π l²)^(3/2) exp(−ω² l² / 2)` (Rasmussen &
//! Williams, "Gaussian Processes for Machine Learning", 2006, eq. 4.21).

use serde::{Deserialize, Serialize};

use crate::error::{Error, ErrorKind, Result};

/// The box the eigenfunctions live on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Domain {
    /// Centre of the box in the world frame, m.
    pub center_m: [f64; 3],
    /// Half of the box's extent along each world axis, m (all positive).
    pub half_extent_m: [f64; 3],
}

/// How much room the box leaves around the data.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DomainConfig {
    /// Least margin between the data's bounding box and the domain's walls, m.
    /// The eigenfunctions vanish on the walls, so the margin must be larger
    /// than the length scale for the map near the edges to be unbiased.
    pub min_margin_m: f64,
    /// Margin along each axis as a fraction of the data's extent along it
    /// (the larger of the two margins is used). Of the axis' own extent, not
    /// of the largest: a 60 m corridor 2 m wide got a box 14 m wide and
    /// 13.5 m high with a sixth of its basis across it (docs/map.md).
    pub margin_fraction: f64,
}

impl Default for DomainConfig {
    fn default() -> Self {
        DomainConfig {
            min_margin_m: 1.0,
            margin_fraction: 0.1,
        }
    }
}

impl Domain {
    /// The box around every position, with the configured margin on every
    /// side. Planar data (one height) gets a box of twice the margin in z.
    pub fn around<'a>(
        positions: impl IntoIterator<Item = &'a [f64; 3]>,
        cfg: &DomainConfig,
    ) -> Result<Domain> {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let mut n = 0usize;
        for p in positions {
            for d in 0..3 {
                if !p[d].is_finite() {
                    return Err(Error::new(
                        ErrorKind::NotFinite,
                        "a sample position is not finite",
                    ));
                }
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
            n += 1;
        }
        if n == 0 {
            return Err(Error::new(
                ErrorKind::TooFewVectors,
                "no samples to put a domain around",
            ));
        }
        Domain::from_bounds(lo, hi, cfg)
    }

    /// The box around the bounding box `lo..hi` (m), with each axis' margin.
    pub fn from_bounds(lo: [f64; 3], hi: [f64; 3], cfg: &DomainConfig) -> Result<Domain> {
        if !(cfg.min_margin_m > 0.0)
            || !(cfg.margin_fraction >= 0.0)
            || !cfg.min_margin_m.is_finite()
        {
            return Err(Error::new(
                ErrorKind::BadConfig,
                "the domain margin must be positive",
            ));
        }
        let largest = (0..3).map(|d| hi[d] - lo[d]).fold(0.0, f64::max);
        if !largest.is_finite() {
            return Err(Error::new(
                ErrorKind::NotFinite,
                "the bounds of the positions are not finite",
            ));
        }
        let mut center_m = [0.0; 3];
        let mut half_extent_m = [0.0; 3];
        for d in 0..3 {
            let margin = cfg.min_margin_m.max(cfg.margin_fraction * (hi[d] - lo[d]));
            center_m[d] = 0.5 * (lo[d] + hi[d]);
            half_extent_m[d] = 0.5 * (hi[d] - lo[d]) + margin;
        }
        Ok(Domain {
            center_m,
            half_extent_m,
        })
    }

    /// Whether `x` (m) lies inside the box.
    pub fn contains(&self, x: &[f64; 3]) -> bool {
        (0..3).all(|d| (x[d] - self.center_m[d]).abs() <= self.half_extent_m[d])
    }

    /// The phase `θ_d = π (x_d − c_d + L_d) / (2 L_d)` of `x` (m) along each
    /// axis: `sin(j θ_d)` is the `j`-th eigenfunction factor.
    pub fn phase(&self, x: &[f64; 3]) -> [f64; 3] {
        let mut t = [0.0; 3];
        for d in 0..3 {
            let l = self.half_extent_m[d];
            t[d] = std::f64::consts::FRAC_PI_2 * (x[d] - self.center_m[d] + l) / l;
        }
        t
    }

    fn check(&self) -> Result<()> {
        for d in 0..3 {
            if !(self.half_extent_m[d] > 0.0)
                || !self.half_extent_m[d].is_finite()
                || !self.center_m[d].is_finite()
            {
                return Err(Error::new(
                    ErrorKind::BadConfig,
                    "the domain's half extents must be positive and finite",
                ));
            }
        }
        Ok(())
    }
}

/// The `m` eigenfunctions of the smallest eigenvalues on a [`Domain`].
#[derive(Debug, Clone, PartialEq)]
pub struct Basis {
    pub domain: Domain,
    /// The index triple `(j1, j2, j3)` of each function, by increasing `λ_j`.
    pub indices: Vec<[u16; 3]>,
    /// `ω_jd = π j_d / (2 L_d)` of each function, rad/m.
    pub omega: Vec<[f64; 3]>,
    /// Largest index along each axis.
    pub max_index: [usize; 3],
}

/// Most basis functions a map may have (the normal matrix is `m × m`).
pub const MAX_BASIS: usize = 4096;

impl Basis {
    /// The `m` functions of the smallest eigenvalues (ties broken by index, so
    /// the choice is reproducible).
    pub fn new(domain: Domain, m: usize) -> Result<Basis> {
        domain.check()?;
        if m == 0 || m > MAX_BASIS {
            return Err(Error::new(
                ErrorKind::BadConfig,
                format!("the basis size must be 1..={MAX_BASIS}, got {m}"),
            ));
        }
        let l = domain.half_extent_m;
        let w = |d: usize, j: usize| std::f64::consts::FRAC_PI_2 * j as f64 / l[d];
        // Grow the radius until at least m triples fall inside it.
        let mut radius = w(0, 1).max(w(1, 1)).max(w(2, 1));
        let mut cand: Vec<(f64, [u16; 3])>;
        loop {
            cand = Vec::new();
            let jmax = |d: usize| (radius / w(d, 1)).floor() as usize;
            let (a, b, c) = (jmax(0), jmax(1), jmax(2));
            if a.max(b).max(c) > u16::MAX as usize {
                return Err(Error::new(
                    ErrorKind::BadConfig,
                    "the domain is too elongated for this basis size",
                ));
            }
            for j1 in 1..=a {
                for j2 in 1..=b {
                    for j3 in 1..=c {
                        let (a1, a2, a3) = (w(0, j1), w(1, j2), w(2, j3));
                        let lam = a1 * a1 + a2 * a2 + a3 * a3;
                        if lam <= radius * radius {
                            cand.push((lam, [j1 as u16, j2 as u16, j3 as u16]));
                        }
                    }
                }
            }
            if cand.len() >= m {
                break;
            }
            radius *= 1.25;
        }
        crate::sort::sort_by(&mut cand, &|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        cand.truncate(m);
        let indices: Vec<[u16; 3]> = cand.iter().map(|c| c.1).collect();
        Ok(Basis::from_indices(domain, indices))
    }

    /// A basis of given index triples (as a map document stores them).
    pub fn with_indices(domain: Domain, indices: Vec<[u16; 3]>) -> Result<Basis> {
        domain.check()?;
        if indices.is_empty() || indices.len() > MAX_BASIS || indices.iter().any(|j| j.contains(&0))
        {
            return Err(Error::new(
                ErrorKind::BadConfig,
                "basis indices must be 1 or more, at most 4096 triples",
            ));
        }
        Ok(Basis::from_indices(domain, indices))
    }

    fn from_indices(domain: Domain, indices: Vec<[u16; 3]>) -> Basis {
        let l = domain.half_extent_m;
        let omega = indices
            .iter()
            .map(|j| [0, 1, 2].map(|d| std::f64::consts::FRAC_PI_2 * j[d] as f64 / l[d]))
            .collect();
        let mut max_index = [0usize; 3];
        for j in &indices {
            for d in 0..3 {
                max_index[d] = max_index[d].max(j[d] as usize);
            }
        }
        Basis {
            domain,
            indices,
            omega,
            max_index,
        }
    }

    /// The number of functions, `m`.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// Never true (a basis has at least one function).
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// `λ_j` of function `j`, rad²/m².
    pub fn lambda(&self, j: usize) -> f64 {
        let w = self.omega[j];
        w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    }

    /// The largest `√λ_j` of the basis, rad/m: the finest detail it resolves.
    pub fn omega_max(&self) -> f64 {
        (0..self.len())
            .map(|j| self.lambda(j))
            .fold(0.0, f64::max)
            .sqrt()
    }

    /// `Π_d L_d^(−1/2)`, the normalisation of every eigenfunction.
    pub fn norm(&self) -> f64 {
        let l = self.domain.half_extent_m;
        1.0 / (l[0] * l[1] * l[2]).sqrt()
    }

    /// `sin(jθ_d)` and `cos(jθ_d)` for `j = 0..=max_index[d]` along each
    /// axis at `x`, into `s` and `c` (each resized).
    pub fn trig(&self, x: &[f64; 3], s: &mut [Vec<f64>; 3], c: &mut [Vec<f64>; 3]) {
        let len = self.max_index.map(|j| j + 1);
        self.trig_to(x, &len, s, c);
    }

    /// As [`Basis::trig`], for `j = 0..len[d]` along axis `d`.
    pub fn trig_to(
        &self,
        x: &[f64; 3],
        len: &[usize; 3],
        s: &mut [Vec<f64>; 3],
        c: &mut [Vec<f64>; 3],
    ) {
        let t = self.domain.phase(x);
        for d in 0..3 {
            harmonics(t[d], len[d].saturating_sub(1), &mut s[d], &mut c[d]);
        }
    }

    /// The values `ϕ_j(x)` into `phi` and the gradients `∂ϕ_j/∂x_d` (1/m) into
    /// `grad[d]`, each of length `m`.
    pub fn eval(&self, x: &[f64; 3], phi: &mut [f64], grad: &mut [&mut [f64]; 3]) {
        let mut s: [Vec<f64>; 3] = Default::default();
        let mut c: [Vec<f64>; 3] = Default::default();
        self.trig(x, &mut s, &mut c);
        let n = self.norm();
        for (k, j) in self.indices.iter().enumerate() {
            let (a, b, e) = (j[0] as usize, j[1] as usize, j[2] as usize);
            let w = self.omega[k];
            phi[k] = n * s[0][a] * s[1][b] * s[2][e];
            grad[0][k] = n * w[0] * c[0][a] * s[1][b] * s[2][e];
            grad[1][k] = n * w[1] * s[0][a] * c[1][b] * s[2][e];
            grad[2][k] = n * w[2] * s[0][a] * s[1][b] * c[2][e];
        }
    }
}

/// `sin(jθ)` and `cos(jθ)` for `j = 0..=n` by the angle-addition recurrence
/// (one `sincos` per axis, rounding grows about linearly in `j`). The sine
/// and cosine are the `libm` crate's, natively as in wasm (see [`super`]).
pub fn harmonics(theta: f64, n: usize, s: &mut Vec<f64>, c: &mut Vec<f64>) {
    s.clear();
    c.clear();
    let (s1, c1) = libm::sincos(theta);
    s.push(0.0);
    c.push(1.0);
    for j in 1..=n {
        let (sp, cp) = (s[j - 1], c[j - 1]);
        s.push(sp * c1 + cp * s1);
        c.push(cp * c1 - sp * s1);
    }
}

/// The spectral density of the 3-D squared-exponential covariance
/// `σ² exp(−r²/(2l²))` at `ω² = omega2` (rad²/m²): `σ² (2π l²)^(3/2) exp(−ω² l² / 2)`.
pub fn se_spectral_density(sigma2: f64, length_m: f64, omega2: f64) -> f64 {
    let l2 = length_m * length_m;
    let v = 2.0 * std::f64::consts::PI * l2;
    sigma2 * (v * v.sqrt()) * libm::exp(-0.5 * omega2 * l2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dom() -> Domain {
        Domain {
            center_m: [1.0, 2.0, 0.5],
            half_extent_m: [3.0, 2.0, 1.0],
        }
    }

    #[test]
    fn the_smallest_eigenvalues_are_kept_in_order() {
        let b = Basis::new(dom(), 50).expect("basis");
        assert_eq!(b.len(), 50);
        assert_eq!(b.indices[0], [1, 1, 1]);
        for k in 1..b.len() {
            assert!(b.lambda(k) >= b.lambda(k - 1));
        }
        // No triple left out has a smaller eigenvalue than the largest kept.
        let lmax = b.lambda(49);
        let l = dom().half_extent_m;
        for j1 in 1..20u16 {
            for j2 in 1..20u16 {
                for j3 in 1..20u16 {
                    let js = [j1, j2, j3];
                    let w: f64 = (0..3)
                        .map(|d| (std::f64::consts::FRAC_PI_2 * js[d] as f64 / l[d]).powi(2))
                        .sum();
                    if w < lmax - 1e-9 {
                        assert!(b.indices.contains(&[j1, j2, j3]), "{j1} {j2} {j3} missing");
                    }
                }
            }
        }
    }

    #[test]
    fn eigenfunctions_are_orthonormal_and_vanish_on_the_walls() {
        let b = Basis::new(dom(), 6).expect("basis");
        let mut phi = vec![0.0; 6];
        let mut g = [vec![0.0; 6], vec![0.0; 6], vec![0.0; 6]];
        // Wall x = c - L.
        {
            let [g0, g1, g2] = &mut g;
            b.eval(&[-2.0, 2.3, 0.7], &mut phi, &mut [g0, g1, g2]);
        }
        assert!(phi.iter().all(|v| v.abs() < 1e-12));
        // Midpoint-rule integral of ϕ_i ϕ_k over the box.
        let n = 24;
        let mut gram = [[0.0; 6]; 6];
        let d = dom();
        let cell: f64 = (0..3)
            .map(|k| 2.0 * d.half_extent_m[k] / n as f64)
            .product();
        for a in 0..n {
            for bb in 0..n {
                for c in 0..n {
                    let idx = [a, bb, c];
                    let x: Vec<f64> = (0..3)
                        .map(|k| {
                            d.center_m[k] - d.half_extent_m[k]
                                + (idx[k] as f64 + 0.5) * 2.0 * d.half_extent_m[k] / n as f64
                        })
                        .collect();
                    let [g0, g1, g2] = &mut g;
                    b.eval(&[x[0], x[1], x[2]], &mut phi, &mut [g0, g1, g2]);
                    for i in 0..6 {
                        for k in 0..6 {
                            gram[i][k] += phi[i] * phi[k] * cell;
                        }
                    }
                }
            }
        }
        for i in 0..6 {
            for k in 0..6 {
                let want = if i == k { 1.0 } else { 0.0 };
                assert!(
                    (gram[i][k] - want).abs() < 1e-9,
                    "gram[{i}][{k}] = {}",
                    gram[i][k]
                );
            }
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        let b = Basis::new(dom(), 20).expect("basis");
        let x = [0.3, 1.1, 0.9];
        let mut phi = vec![0.0; 20];
        let mut g = [vec![0.0; 20], vec![0.0; 20], vec![0.0; 20]];
        {
            let [g0, g1, g2] = &mut g;
            b.eval(&x, &mut phi, &mut [g0, g1, g2]);
        }
        let h = 1e-6;
        for d in 0..3 {
            let mut xp = x;
            xp[d] += h;
            let mut xm = x;
            xm[d] -= h;
            let (mut pp, mut pm) = (vec![0.0; 20], vec![0.0; 20]);
            let mut scratch = [vec![0.0; 20], vec![0.0; 20], vec![0.0; 20]];
            {
                let [a, bb, c] = &mut scratch;
                b.eval(&xp, &mut pp, &mut [a, bb, c]);
            }
            {
                let [a, bb, c] = &mut scratch;
                b.eval(&xm, &mut pm, &mut [a, bb, c]);
            }
            for k in 0..20 {
                let fd = (pp[k] - pm[k]) / (2.0 * h);
                assert!(
                    (fd - g[d][k]).abs() < 1e-6,
                    "d {d} k {k}: {fd} vs {}",
                    g[d][k]
                );
            }
        }
    }

    #[test]
    fn bad_domains_and_sizes_are_errors() {
        assert!(Basis::new(dom(), 0).is_err());
        let mut d = dom();
        d.half_extent_m[1] = 0.0;
        assert!(Basis::new(d, 10).is_err());
        assert!(Domain::around(std::iter::empty(), &DomainConfig::default()).is_err());
        assert!(Domain::around([[0.0, f64::NAN, 0.0]].iter(), &DomainConfig::default()).is_err());
        let planar = Domain::around(
            [[0.0, 0.0, 1.0], [4.0, 2.0, 1.0]].iter(),
            &DomainConfig::default(),
        )
        .expect("planar");
        assert_eq!(planar.half_extent_m[2], 1.0);
        assert_eq!(planar.center_m, [2.0, 1.0, 1.0]);
    }
}

//! Hyperparameters by maximising the marginal likelihood, on an even
//! subsample and a smaller basis, then one conditioning on every sample.
//!
//! Source: the reduced-rank marginal likelihood of Solin & Särkkä, Stat.
//! Comput. 30, 2020, Sec. 4 (see [`super::fit`]), maximised over
//! `(log σ_B, log l, log σ_n)` by the Nelder–Mead simplex (J. A. Nelder,
//! R. Mead, "A simplex method for function minimization", The Computer
//! Journal 7(4), 1965) with the standard coefficients (1, 2, ½, ½).
//!
//! The length scale is bounded below by `min_length_factor / ω_max` of the
//! search basis: a shorter one describes detail the basis cannot represent,
//! and the likelihood then keeps shrinking it (on real survey data it ran
//! away to 0.1 m). The search uses an even subsample (every k-th sample):
//! each evaluation is one Cholesky factorisation of the search basis' matrix,
//! independent of the number of samples once the sums are accumulated.

use serde::{Deserialize, Serialize};

use super::accumulate::Accumulator;
use super::basis::{Basis, Domain, DomainConfig};
use super::crossval::{cross_validate, CrossValidation, CrossValidationConfig};
use super::fit::{fit_map, log_likelihood, FitConfig, Hyper, Map};
use super::{MapKind, Sample};
use crate::error::{Error, ErrorKind, Result};

/// Settings of the hyperparameter search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HyperConfig {
    /// Largest number of samples the search uses (an even subsample of them).
    pub subsample: usize,
    /// Basis size of the search (at most the map's).
    pub search_basis: usize,
    /// The length scale's lower bound is this over the search basis' `ω_max`.
    pub min_length_factor: f64,
    /// Most likelihood evaluations per model.
    pub max_evaluations: usize,
    /// The search stops when the simplex' log-likelihoods differ by less than this, nats.
    pub tolerance: f64,
}

impl Default for HyperConfig {
    fn default() -> Self {
        HyperConfig {
            subsample: 5000,
            search_basis: 512,
            min_length_factor: 3.0,
            max_evaluations: 120,
            tolerance: 1e-3,
        }
    }
}

/// What the search found, for each model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SearchReport {
    /// The hyperparameters, one set per model.
    pub hyper: Vec<Hyper>,
    /// Samples the search used.
    pub samples: usize,
    /// Basis size of the search.
    pub basis: usize,
    /// The lower bound of the length scale, m.
    pub min_length_m: f64,
    /// Likelihood evaluations, summed over the models.
    pub evaluations: usize,
    /// Whether a length scale ended on its lower bound (the data may hold
    /// finer detail than the basis resolves: a larger basis would help).
    pub at_length_bound: bool,
}

/// Settings of a whole fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    /// Number of basis functions `m` of the map.
    pub basis: usize,
    pub domain: DomainConfig,
    pub fit: FitConfig,
    pub search: HyperConfig,
    /// The cross-validation of `κ` after a search ([`super::crossval`]).
    #[serde(default)]
    pub cross_validation: CrossValidationConfig,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            basis: 1024,
            domain: DomainConfig::default(),
            fit: FitConfig::default(),
            search: HyperConfig::default(),
            cross_validation: CrossValidationConfig::default(),
        }
    }
}

/// Every k-th sample, so that at most `n_max` remain (order kept).
pub fn even_subsample<T: Clone>(all: &[T], n_max: usize) -> Vec<T> {
    let step = all.len().div_ceil(n_max.max(1)).max(1);
    all.iter().step_by(step).cloned().collect()
}

/// A start for the search: the spread of the values about their mean, a
/// tenth of it as noise, an eighth of the box as length scale.
fn start(samples: &[Sample], q: Option<usize>, domain: &Domain, l_min: f64) -> Hyper {
    let comps: Vec<usize> = match q {
        Some(q) => vec![q],
        None => vec![0, 1, 2],
    };
    let mut var = 0.0;
    for &c in &comps {
        let n = samples.len() as f64;
        let mean = samples.iter().map(|s| s.value_ut[c]).sum::<f64>() / n;
        var += samples
            .iter()
            .map(|s| (s.value_ut[c] - mean) * (s.value_ut[c] - mean))
            .sum::<f64>()
            / n;
    }
    let sd = (var / comps.len() as f64).sqrt().max(0.01);
    let span = domain.half_extent_m.iter().fold(0.0f64, |a, &b| a.max(b));
    Hyper {
        magnitude_ut: sd,
        length_scale_m: (span / 4.0).max(1.5 * l_min),
        noise_ut: (0.1 * sd).max(0.01),
    }
}

/// Nelder–Mead minimisation of `f` from `x0` with initial steps `step`.
fn nelder_mead(
    f: &mut dyn FnMut(&[f64; 3]) -> f64,
    x0: [f64; 3],
    step: f64,
    max_eval: usize,
    tol: f64,
) -> ([f64; 3], usize) {
    let mut pts: Vec<([f64; 3], f64)> = Vec::with_capacity(4);
    let mut evals = 0;
    let mut eval = |x: [f64; 3], evals: &mut usize| {
        *evals += 1;
        (x, f(&x))
    };
    pts.push(eval(x0, &mut evals));
    for d in 0..3 {
        let mut x = x0;
        x[d] += step;
        pts.push(eval(x, &mut evals));
    }
    while evals < max_eval {
        crate::sort::sort_by(&mut pts, &|a, b| a.1.total_cmp(&b.1));
        // Converged when the values agree to `tol` nats or the simplex has
        // shrunk below 0.2 % in every (log) parameter.
        let best = pts[0].0;
        let size = pts[1..].iter().flat_map(|p| (0..3).map(move |d| (p.0[d] - best[d]).abs())).fold(0.0, f64::max);
        if (pts[3].1 - pts[0].1).abs() < tol || size < 2e-3 {
            break;
        }
        let mut c = [0.0; 3];
        for p in &pts[..3] {
            for d in 0..3 {
                c[d] += p.0[d] / 3.0;
            }
        }
        let along = |t: f64| -> [f64; 3] { [0, 1, 2].map(|d| c[d] + t * (pts[3].0[d] - c[d])) };
        let r = eval(along(-1.0), &mut evals);
        if r.1 < pts[0].1 {
            let e = eval(along(-2.0), &mut evals);
            pts[3] = if e.1 < r.1 { e } else { r };
        } else if r.1 < pts[2].1 {
            pts[3] = r;
        } else {
            let k = if r.1 < pts[3].1 {
                eval(along(-0.5), &mut evals)
            } else {
                eval(along(0.5), &mut evals)
            };
            if k.1 < pts[3].1.min(r.1) {
                pts[3] = k;
            } else {
                let best = pts[0].0;
                for p in pts.iter_mut().skip(1) {
                    let x = [0, 1, 2].map(|d| best[d] + 0.5 * (p.0[d] - best[d]));
                    *p = eval(x, &mut evals);
                }
            }
        }
    }
    crate::sort::sort_by(&mut pts, &|a, b| a.1.total_cmp(&b.1));
    (pts[0].0, evals)
}

/// The hyperparameters of every model of a map of `kind` on `domain`.
pub fn search(
    samples: &[Sample],
    kind: MapKind,
    domain: &Domain,
    opt: &FitOptions,
) -> Result<SearchReport> {
    if samples.is_empty() {
        return Err(Error::new(
            ErrorKind::TooFewVectors,
            "no samples to fit hyperparameters on",
        ));
    }
    let sub = even_subsample(samples, opt.search.subsample);
    let basis = Basis::new(*domain, opt.search.search_basis.min(opt.basis).max(1))?;
    let l_min = opt.search.min_length_factor / basis.omega_max();
    let span = domain.half_extent_m.iter().fold(0.0f64, |a, &b| a.max(b));
    let l_max = (4.0 * span).max(2.0 * l_min);
    let mut acc = Accumulator::new(basis.clone(), kind);
    for s in &sub {
        acc.add(s)?;
    }
    let normals = acc.normal_equations();
    let mut hyper = Vec::new();
    let mut evaluations = 0;
    let mut at_bound = false;
    for (k, ne) in normals.iter().enumerate() {
        let q = if kind == MapKind::Vector {
            None
        } else {
            Some(k)
        };
        let h0 = start(&sub, q, domain, l_min);
        let to_hyper = |x: &[f64; 3]| Hyper {
            magnitude_ut: libm::exp(x[0]).clamp(1e-4, 1e5),
            length_scale_m: libm::exp(x[1]).clamp(l_min, l_max),
            noise_ut: libm::exp(x[2]).clamp(1e-4, 1e4),
        };
        let mut objective = |x: &[f64; 3]| -> f64 {
            let h = to_hyper(x);
            // Outside the bounds: the bound's value plus a slope back in.
            let out = (x[1] - libm::log(h.length_scale_m)).abs()
                + (x[0] - libm::log(h.magnitude_ut)).abs()
                + (x[2] - libm::log(h.noise_ut)).abs();
            match log_likelihood(ne, &basis, kind, &h, &opt.fit) {
                Ok(ll) => -ll + 1e3 * out,
                Err(_) => f64::MAX / 4.0,
            }
        };
        let x0 = [
            libm::log(h0.magnitude_ut),
            libm::log(h0.length_scale_m),
            libm::log(h0.noise_ut),
        ];
        let (x, ev) = nelder_mead(
            &mut objective,
            x0,
            0.5,
            opt.search.max_evaluations,
            opt.search.tolerance,
        );
        evaluations += ev;
        let h = to_hyper(&x);
        at_bound |= h.length_scale_m <= l_min * 1.001;
        hyper.push(h);
    }
    Ok(SearchReport {
        hyper,
        samples: sub.len(),
        basis: basis.len(),
        min_length_m: l_min,
        evaluations,
        at_length_bound: at_bound,
    })
}

/// A fitted map with what the document says of its training.
#[derive(Debug, Clone, PartialEq)]
pub struct Fitted {
    pub map: Map,
    /// The hyperparameter search (None when they were given).
    pub search: Option<SearchReport>,
    /// The cross-validation of `κ` (after a search, when the survey has
    /// enough rod positions; the models' `relative_model_error` then holds it).
    pub cross_validation: Option<CrossValidation>,
    /// RMSE of the training residuals of each model, µT.
    pub training_rmse_ut: Vec<f64>,
    /// Samples the map was conditioned on.
    pub samples: usize,
    /// Smallest coordinates of the samples, m.
    pub data_min_m: [f64; 3],
    /// Largest coordinates of the samples, m.
    pub data_max_m: [f64; 3],
    /// What the map cannot tell from these samples, in words
    /// ([`survey_warnings`]); not part of the map document.
    pub warnings: Vec<String>,
}

/// The least noise the search must find for "a few places fit far worse"
/// to be a claim about the room, µT: below it the misfit is within a MEMS
/// magnetometer's own noise (0.04 µT RMS for an MMC5983MA, 0.32 µT for an
/// LIS3MDL in its quietest mode, their datasheets), however large its ratio
/// to a near-perfect fit's residuals (a noiseless simulated survey fits to a
/// nanotesla, and its thousandths of a µT are not steel).
const LOCAL_SOURCE_MIN_NOISE_UT: f64 = 0.1;

/// Warnings about what a map of these samples cannot tell:
/// - samples along one line: a horizontal extent shorter than the length
///   scale and than a fifth of the other, across which the map has no data;
/// - a few places that fit far worse than the rest: the noise the search
///   found over 3 times the typical residual of the subsample (1.4826 ×
///   the median absolute residual, a robust standard deviation), where a
///   strong local source (a steel column) has more detail than one
///   stationary model holds; the largest residual's place is named (only
///   when that noise is over [`LOCAL_SOURCE_MIN_NOISE_UT`]).
pub fn survey_warnings(map: &Map, sub: &[Sample], lo: &[f64; 3], hi: &[f64; 3]) -> Vec<String> {
    let mut out = Vec::new();
    let l = map.models[0].hyper.length_scale_m;
    for (d, axis) in [(0, "x"), (1, "y")] {
        let e = hi[d] - lo[d];
        let other = hi[1 - d] - lo[1 - d];
        if e < l && e < 0.2 * other {
            out.push(format!(
                "the samples span {e:.2} m in {axis} ({:.2}..{:.2} m), less than the length scale {l:.2} m: across {axis} the map has no data; its uncertainty there is its prior's, with a length scale learned along the survey, and may be too small",
                lo[d], hi[d]
            ));
        }
    }
    let mut pred = super::predict::Predictor::new(map);
    let mut resid: Vec<Vec<f64>> = vec![Vec::new(); map.models.len()];
    let mut worst = vec![(0.0f64, [0.0; 3], 0.0f64); map.models.len()];
    for s in sub {
        let Ok(mu) = pred.mean(&s.position_m) else { continue };
        for c in 0..3 {
            let r = (s.value_ut[c] - mu[c]).abs();
            let k = if map.models.len() == 1 { 0 } else { c };
            resid[k].push(r);
            let z = r / map.models[k].hyper.noise_ut;
            if z > worst[k].0 {
                worst[k] = (z, s.position_m, r);
            }
        }
    }
    // One sentence for every model that shows it (a heading-free map's three
    // quantities mostly show the same place): each named with its worst
    // place and its figures, the cause and the remedy said once.
    let mut worse = Vec::new();
    for (k, r) in resid.iter_mut().enumerate() {
        if r.len() < 20 {
            continue;
        }
        crate::sort::sort_by(r, &|a, b| a.total_cmp(b));
        let typical = 1.4826 * r[r.len() / 2];
        let noise = map.models[k].hyper.noise_ut;
        if noise > 3.0 * typical && typical > 0.0 && noise > LOCAL_SOURCE_MIN_NOISE_UT {
            let names: Vec<&str> = map.models[k].quantities.iter().map(|q| q.column()).collect();
            let x = worst[k].1;
            worse.push(format!(
                "{} worst at ({:.2}, {:.2}, {:.2}) m (residual {:.3} µT; the noise {noise:.3} µT is {:.1} times the typical residual, {typical:.3} µT)",
                names.join(","),
                x[0],
                x[1],
                x[2],
                worst[k].2,
                noise / typical,
            ));
        }
    }
    if !worse.is_empty() {
        out.push(format!(
            "a few places fit far worse than the rest: {}; a strong local source (steel?) with more detail than one stationary model holds: the map's uncertainty is too small there and too large elsewhere; survey it more densely, or map that place apart",
            worse.join(", ")
        ));
    }
    out
}

/// One pass of a fit over samples streamed in: the sums for the map's basis
/// and an even subsample (every k-th sample, `k = ⌈n / subsample⌉`, given the
/// total `n` in advance) for the hyperparameter search. Memory: `O(m²)` plus
/// the subsample.
pub struct FitPass {
    kind: MapKind,
    opt: FitOptions,
    domain: Domain,
    acc: Accumulator,
    stride: usize,
    seen: usize,
    sub: Vec<Sample>,
    lo: [f64; 3],
    hi: [f64; 3],
}

impl FitPass {
    /// A pass over `n_total` samples on `domain`.
    pub fn new(domain: Domain, n_total: usize, kind: MapKind, opt: &FitOptions) -> Result<FitPass> {
        let basis = Basis::new(domain, opt.basis)?;
        Ok(FitPass {
            kind,
            opt: *opt,
            domain,
            acc: Accumulator::new(basis, kind),
            stride: n_total.div_ceil(opt.search.subsample.max(1)).max(1),
            seen: 0,
            sub: Vec::new(),
            lo: [f64::INFINITY; 3],
            hi: [f64::NEG_INFINITY; 3],
        })
    }

    /// Adds one sample (refused when not finite or outside the domain).
    pub fn add(&mut self, s: &Sample) -> Result<()> {
        self.acc.add(s)?;
        if self.seen % self.stride == 0 {
            self.sub.push(*s);
        }
        self.seen += 1;
        for d in 0..3 {
            self.lo[d] = self.lo[d].min(s.position_m[d]);
            self.hi[d] = self.hi[d].max(s.position_m[d]);
        }
        Ok(())
    }

    /// The map: hyperparameters searched on the subsample (or the `fixed`
    /// ones, one set per model), then conditioned on every sample.
    pub fn finish(mut self, fixed: Option<&[Hyper]>) -> Result<Fitted> {
        if self.seen == 0 {
            return Err(Error::new(ErrorKind::TooFewVectors, "a map needs at least one sample"));
        }
        let (hyper, search) = match fixed {
            Some(h) => (h.to_vec(), None),
            None => {
                let r = search(&self.sub, self.kind, &self.domain, &self.opt)?;
                (r.hyper.clone(), Some(r))
            }
        };
        let normals = self.acc.normal_equations();
        let basis = self.acc.basis().clone();
        let mut map = fit_map(self.kind, &basis, &normals, &hyper, &self.opt.fit)?;
        let training_rmse_ut = normals.iter().zip(&map.models).map(|(ne, m)| super::document::training_rmse(ne, &m.weights)).collect();
        // κ by cross-validation on the search's subsample and basis, when
        // the hyperparameters were searched (a refit with fixed ones keeps
        // to its time budget and has none).
        let mut cross_validation = None;
        if let Some(r) = &search {
            if let Some((kappa, cv)) = cross_validate(&self.sub, self.kind, &self.domain, r.basis, &hyper, &self.opt.fit, &self.opt.cross_validation)? {
                for (m, k) in map.models.iter_mut().zip(kappa) {
                    m.relative_model_error = Some(k);
                }
                cross_validation = Some(cv);
            }
        }
        let warnings = survey_warnings(&map, &self.sub, &self.lo, &self.hi);
        Ok(Fitted { map, search, cross_validation, training_rmse_ut, samples: self.seen, data_min_m: self.lo, data_max_m: self.hi, warnings })
    }
}

/// The bounding box of positions, m: `(min, max)`.
pub fn bounds<'a>(positions: impl IntoIterator<Item = &'a [f64; 3]>) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in positions {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    (lo, hi)
}

/// A map of samples held in memory: the hyperparameters (searched, or the
/// `fixed` ones), then one pass over all samples. The same arithmetic, in the
/// same order, as a [`FitPass`] over the same samples streamed from a file.
pub fn fit_samples(samples: &[Sample], kind: MapKind, fixed: Option<&[Hyper]>, opt: &FitOptions) -> Result<Fitted> {
    if samples.is_empty() {
        return Err(Error::new(ErrorKind::TooFewVectors, "a map needs at least one sample"));
    }
    let domain = Domain::around(samples.iter().map(|s| &s.position_m), &opt.domain)?;
    fit_on_domain(samples, kind, &domain, fixed, opt)
}

/// As [`fit_samples`], on a given domain (the page's survey area).
pub fn fit_on_domain(samples: &[Sample], kind: MapKind, domain: &Domain, fixed: Option<&[Hyper]>, opt: &FitOptions) -> Result<Fitted> {
    let mut pass = FitPass::new(*domain, samples.len(), kind, opt)?;
    for s in samples {
        pass.add(s)?;
    }
    pass.finish(fixed)
}

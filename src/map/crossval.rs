//! `κ`, the map's own error as a fraction of the anomaly it draws, from the
//! survey itself: K-fold cross-validation of the fitted model's predictive
//! distribution.
//!
//! Change detection ([`super::change`]) standardises a new value by
//! `sqrt(s² + σ_n² + (κ a)²)`: the map's predictive distribution of a
//! measurement (Rasmussen & Williams, "Gaussian Processes for Machine
//! Learning", 2006, eq. 2.24) widened by `κ a`, `a` the map's anomaly there,
//! for the detail next to strong sources that the stationary prior and the
//! survey's spacing cannot hold. How large `κ` must be depends on the
//! building and the survey, so it is estimated from the training survey by
//! cross-validation of the predictive distribution (R&W 2006, Sec. 5.4.2:
//! the predictive log probability of held-out data as the criterion of
//! model selection; there for hyperparameters, here for `κ` alone, the
//! hyperparameters fixed):
//!
//! - The samples of the hyperparameter search (an even subsample) are dealt
//!   into `K` folds by rod position (a vertical line of samples, consecutive
//!   samples with one `x, y`, goes whole into fold `line mod K`, numbered in
//!   order of first appearance; a position surveyed again later, a repeated
//!   pass, goes into the fold of its first visit), so a
//!   held-out fold is a survey between the other folds' points, as a repeat
//!   survey is.
//! - For each fold, the model with the searched hyperparameters is
//!   conditioned on the other `K − 1` folds (their normal equations: the sum
//!   of all folds' less the held-out one's) with the search's basis, and
//!   each held-out value gives its residual `r`, its predictive variance
//!   `v = s² + σ_n²` and the fold map's anomaly `a` there (at most
//!   `max_evaluated` samples in all, evenly spread: each costs an `O(m²)`
//!   solve per value).
//! - `κ` of each model maximises the held-out predictive log likelihood
//!   `Σ −½ [ln(v + κ²a²) + r² / (v + κ²a²)]` on a grid of `κ` (its
//!   stationarity condition is the `a²`-weighted mean of `z² − 1` at zero:
//!   "the held-out `z²` about 1" where `κ` matters), then is raised to at
//!   least `floor`.
//!
//! The fold maps have fewer points than the map (their held-out points are
//! further from the nearest training point than a repeat survey's are), so
//! `κ` errs on the large side.

use serde::{Deserialize, Serialize};

use super::accumulate::{Accumulator, NormalEquations};
use super::basis::{Basis, Domain};
use super::change::Residuals;
use super::fit::{fit_map, FitConfig, Hyper};
use super::{MapKind, Sample};
use crate::error::Result;

/// Settings of the cross-validation of `κ`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CrossValidationConfig {
    /// Number of folds `K` (0 or 1: no cross-validation).
    pub folds: usize,
    /// The fewest rod positions (vertical lines of samples) a survey needs
    /// to be cross-validated. With fewer, a fold's error is that of the one
    /// or two rod positions next to the strongest source: a 3 × 2 m survey
    /// of 35 positions of a simulated building gave `κ` 0.34–1.0 (a
    /// heading-free map) where 0.15 separates its moved dipole from a repeat
    /// survey, so such a survey keeps the default.
    pub min_lines: usize,
    /// Most held-out samples whose residuals are evaluated, over all folds.
    pub max_evaluated: usize,
    /// The least `κ` (dimensionless), whatever the held-out data say.
    pub floor: f64,
    /// The largest `κ` searched (dimensionless).
    pub max_kappa: f64,
    /// Steps of the grid of `κ` between 0 and `max_kappa`.
    pub steps: usize,
}

impl Default for CrossValidationConfig {
    fn default() -> Self {
        CrossValidationConfig { folds: 5, min_lines: 50, max_evaluated: 600, floor: 0.05, max_kappa: 1.0, steps: 200 }
    }
}

/// What the cross-validation found (the map document's `training.cross_validation`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CrossValidation {
    /// Folds `K`.
    pub folds: usize,
    /// Rod positions (vertical lines of samples) dealt into the folds.
    pub lines: usize,
    /// Held-out samples evaluated.
    pub samples: usize,
    /// Basis size of the fold maps (the search's).
    pub basis: usize,
    /// The lower bound of `κ` (dimensionless).
    pub floor: f64,
    /// For each model, the `κ` that maximised the held-out likelihood, before the floor.
    pub kappa_best: Vec<f64>,
    /// For each model, the mean held-out `z²` with its `κ` (about 1, less
    /// where the floor raised `κ`).
    pub mean_z2: Vec<f64>,
    /// For each model, the mean held-out `z²` with `κ = 0` (the plain
    /// predictive distribution).
    pub mean_z2_plain: Vec<f64>,
}

/// One held-out value: residual (µT), predictive variance (µT²), anomaly (µT).
type Held = (f64, f64, f64);

fn log_likelihood(held: &[Held], kappa: f64) -> f64 {
    held.iter()
        .map(|&(r, v, a)| {
            let w = v + kappa * kappa * a * a;
            -0.5 * (libm::log(w) + r * r / w)
        })
        .sum()
}

fn mean_z2(held: &[Held], kappa: f64) -> f64 {
    let n = held.len().max(1) as f64;
    held.iter().map(|&(r, v, a)| r * r / (v + kappa * kappa * a * a)).sum::<f64>() / n
}

fn subtract(total: &NormalEquations, part: &NormalEquations) -> NormalEquations {
    NormalEquations {
        ata: &total.ata - &part.ata,
        aty: &total.aty - &part.aty,
        yty: total.yty - part.yty,
        n_obs: total.n_obs - part.n_obs,
    }
}

fn add(total: &mut NormalEquations, part: &NormalEquations) {
    total.ata += &part.ata;
    total.aty += &part.aty;
    total.yty += part.yty;
    total.n_obs += part.n_obs;
}

/// `κ` of each model of a map of `kind` with hyperparameters `hyper` (one
/// set per model), from `samples` (the search's subsample, in survey order)
/// on `domain` with a basis of `basis_size`; None when the survey has too
/// few rod positions (`min_lines`, and at least two a fold) or
/// cross-validation is off.
pub fn cross_validate(
    samples: &[Sample],
    kind: MapKind,
    domain: &Domain,
    basis_size: usize,
    hyper: &[Hyper],
    fit: &FitConfig,
    cfg: &CrossValidationConfig,
) -> Result<Option<(Vec<f64>, CrossValidation)>> {
    let k = cfg.folds;
    if k < 2 {
        return Ok(None);
    }
    // Rod positions: consecutive samples at one x, y; a position surveyed
    // again later (a repeated pass) is the same rod position, in the same
    // fold, so that no held-out sample has a twin in its fold map.
    let mut line_of = Vec::with_capacity(samples.len());
    let mut lines = 0usize;
    let mut seen: std::collections::BTreeMap<(u64, u64), usize> = std::collections::BTreeMap::new();
    let mut current = 0usize;
    for (i, s) in samples.iter().enumerate() {
        let key = (s.position_m[0].to_bits(), s.position_m[1].to_bits());
        let same = i > 0 && {
            let p = samples[i - 1].position_m;
            p[0].to_bits() == key.0 && p[1].to_bits() == key.1
        };
        if !same {
            current = *seen.entry(key).or_insert_with(|| {
                lines += 1;
                lines - 1
            });
        }
        line_of.push(current);
    }
    if lines < cfg.min_lines.max(2 * k) {
        return Ok(None);
    }
    let basis = Basis::new(*domain, basis_size.max(1))?;
    let mut accs: Vec<Accumulator> = (0..k).map(|_| Accumulator::new(basis.clone(), kind)).collect();
    for (s, &l) in samples.iter().zip(&line_of) {
        accs[l % k].add(s)?;
    }
    let parts: Vec<Vec<NormalEquations>> = accs.iter_mut().map(|a| a.normal_equations()).collect();
    let mut total = parts[0].clone();
    for p in &parts[1..] {
        for (t, q) in total.iter_mut().zip(p) {
            add(t, q);
        }
    }
    // The held-out samples evaluated: every step-th of each fold.
    let per_fold = cfg.max_evaluated.max(k).div_ceil(k);
    let models = if kind == MapKind::Vector { 1 } else { 3 };
    let mut held: Vec<Vec<Held>> = vec![Vec::new(); models];
    let mut evaluated = 0usize;
    for f in 0..k {
        let train: Vec<NormalEquations> = total.iter().zip(&parts[f]).map(|(t, p)| subtract(t, p)).collect();
        let map = fit_map(kind, &basis, &train, hyper, fit)?;
        let mut res = Residuals::new(&map);
        let out: Vec<&Sample> = samples.iter().zip(&line_of).filter(|(_, &l)| l % k == f).map(|(s, _)| s).collect();
        let step = out.len().div_ceil(per_fold).max(1);
        for s in out.into_iter().step_by(step) {
            let Some(r) = res.of(s)? else { continue };
            evaluated += 1;
            for c in 0..3 {
                let m = if models == 1 { 0 } else { c };
                held[m].push((r.residual_ut[c], r.variance_ut2[c], r.anomaly_ut[c]));
            }
        }
    }
    let steps = cfg.steps.max(1);
    let mut kappa = Vec::new();
    let mut best = Vec::new();
    let mut z2 = Vec::new();
    let mut z2_plain = Vec::new();
    for h in &held {
        let mut arg = 0.0;
        let mut top = f64::NEG_INFINITY;
        for j in 0..=steps {
            let kj = cfg.max_kappa * j as f64 / steps as f64;
            let ll = log_likelihood(h, kj);
            if ll > top {
                top = ll;
                arg = kj;
            }
        }
        let kk = arg.max(cfg.floor);
        best.push(arg);
        kappa.push(kk);
        z2.push(mean_z2(h, kk));
        z2_plain.push(mean_z2(h, 0.0));
    }
    Ok(Some((
        kappa,
        CrossValidation { folds: k, lines, samples: evaluated, basis: basis.len(), floor: cfg.floor, kappa_best: best, mean_z2: z2, mean_z2_plain: z2_plain },
    )))
}

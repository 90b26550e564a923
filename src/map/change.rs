//! Change detection: whether new samples agree with a map.
//!
//! Each new value `y` at `x` is standardised by the map's predictive
//! distribution of a measurement there, widened by the map's own error:
//! `z = (y − μ(x)) / sqrt(s(x)² + σ_n² + (κ a(x))²)` (`s` the map's
//! standard deviation, `σ_n` its noise; Rasmussen & Williams, "Gaussian
//! Processes for Machine Learning", 2006, eq. 2.24, the predictive
//! distribution of a noisy target; `a(x) = |μ(x) − c|` the map's anomaly
//! there, `c` its constant part, and `κ` [`ChangeConfig::relative_model_error`]).
//! With an unchanged field `z` is at most about `N(0, 1)`: the mean of `z²`
//! is 1 or less and a sample has some value beyond 3σ with probability at
//! most `1 − 0.9973³ ≈ 0.8 %` (three values a sample).
//!
//! Why the `κ a` term: `s` is the error the map expects under its own prior,
//! one stationary magnitude and length scale for the whole building. Next to
//! a strong source (a dipole or a beam under the floor, seen by the lowest
//! sensor) the field has more detail than that prior allows and than the
//! survey's spacing resolves, and a fresh survey standing between the first
//! one's points finds the map wrong there by far more than `s`: in simulated
//! 10 × 6 m buildings at 0.2 m over a beam 0.4–0.5 µT against `s` ≈ 0.05 µT,
//! next to a dipole 10 µT against 0.1 µT. Those clusters of `|z|` of 3 to 38
//! were the false alarms. The map's error there grows with the anomaly it
//! has to draw, so it is modelled as a fraction of it. `κ` is each model's
//! own, cross-validated on its survey at fit time ([`super::crossval`]), or
//! [`DEFAULT_RELATIVE_MODEL_ERROR`] for a model without one.
//!
//! The samples with a value beyond 3σ are grouped into regions: the floor is
//! cut into square cells of `link_m` and neighbouring occupied cells (8-way)
//! form one region. A region of at least `min_region_samples` (6) such samples,
//! or a fraction beyond 3σ over `max_fraction`, is a change. Memory is
//! `O(occupied cells)`, so any number of samples can be streamed through.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use super::fit::Map;
use super::predict::Predictor;
use super::Sample;
use crate::error::{Error, ErrorKind, Result};

/// `κ` of a model that has none of its own: measured on fresh surveys of
/// simulated buildings between the first survey's points (docs/map.md,
/// "Limits"): at 0.15 none of 17 unchanged buildings (8 of 10 × 6 m, 5 of
/// 5 × 4 m, 4 of 3 × 2 m) is flagged, against 7 of 17 at 0 and 1 at 0.1
/// (clusters of 6 to 11 outliers next to the strongest sources); a dipole
/// moved by 1 m still gives regions of 20 to 84 outliers in the 10 × 6 m
/// buildings and 6 to 40 in the 5 × 4 m ones.
pub const DEFAULT_RELATIVE_MODEL_ERROR: f64 = 0.15;

/// Thresholds of the verdict.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChangeConfig {
    /// A value is an outlier beyond this many standard deviations.
    pub sigma: f64,
    /// Side of the cells that link outliers into regions, m (0: the map's length scale).
    pub link_m: f64,
    /// Outliers a region needs to count as a change.
    pub min_region_samples: usize,
    /// Fraction of samples with an outlier above which the field has changed
    /// everywhere (about 6 times what an unchanged field gives).
    pub max_fraction: f64,
    /// `κ`, the map's own error as a fraction of its anomaly there (`|μ − c|`,
    /// µT, `c` the constant part), dimensionless, added in quadrature to
    /// the predictive standard deviation (see the module); `None` (the
    /// default): each model's own, cross-validated at fit time
    /// ([`super::crossval`], `models[].relative_model_error` of the map
    /// document), or [`DEFAULT_RELATIVE_MODEL_ERROR`] for a model without
    /// one (a map of fixed hyperparameters, or from before).
    pub relative_model_error: Option<f64>,
    /// Whether the report lists every sample beyond `sigma`
    /// ([`ChangeReport::outliers`]; the page marks them on its plan).
    /// Off by default: a report then needs memory by region, not by sample.
    #[serde(default)]
    pub list_outliers: bool,
    /// A sample is compared only where the map knows the field: where its
    /// variance (mean over the three values) is at most this fraction of
    /// its prior variance, or under the noise's (dimensionless).
    #[serde(default = "default_max_prior_fraction")]
    pub max_prior_fraction: f64,
}

fn default_max_prior_fraction() -> f64 {
    0.5
}

impl Default for ChangeConfig {
    fn default() -> Self {
        ChangeConfig {
            sigma: 3.0,
            link_m: 0.0,
            min_region_samples: 6,
            max_fraction: 0.05,
            relative_model_error: None,
            list_outliers: false,
            max_prior_fraction: default_max_prior_fraction(),
        }
    }
}

/// A region where the field differs from the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// Mean position of its outlying samples, m (world frame).
    pub center_m: [f64; 3],
    /// Corner of the bounding box of its outlying samples with the smallest coordinates, m.
    pub min_m: [f64; 3],
    /// Corner with the largest coordinates, m.
    pub max_m: [f64; 3],
    /// Number of its outlying samples.
    pub samples: usize,
    /// Largest `|z|` among them.
    pub max_abs_z: f64,
    /// Mean length of their residual vectors `y − μ`, µT.
    pub mean_residual_ut: f64,
}

/// The verdict on a set of new samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChangeReport {
    /// Samples compared.
    pub samples: usize,
    /// Samples outside the map's domain, not compared.
    pub outside_domain: usize,
    /// Samples inside the domain but where the map has no data near them
    /// (its variance there over [`ChangeConfig::max_prior_fraction`] of its
    /// prior's), not compared: the map claims nothing there to differ from.
    #[serde(default)]
    pub uncovered: usize,
    /// Fraction of the compared samples with a value beyond `sigma` standard deviations.
    pub beyond_3sigma_fraction: f64,
    /// Mean of `z²` over every value (about 1 when nothing changed).
    pub mean_z2: f64,
    /// Whether the field has changed.
    pub changed: bool,
    /// The regions of change, largest first (only those of at least `min_region_samples`).
    pub regions: Vec<Region>,
    /// Every sample beyond `sigma`, in input order, when
    /// [`ChangeConfig::list_outliers`] asks for them: `[x, y, |z|]`, its
    /// floor position (m, world frame) and its largest `|z|` of the three
    /// values. Left out of the JSON when empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub outliers: Vec<[f64; 3]>,
}

#[derive(Default, Clone)]
struct Cell {
    n: usize,
    sum: [f64; 3],
    lo: [f64; 3],
    hi: [f64; 3],
    max_z: f64,
    resid: f64,
}

/// A sample's residuals against a map's predictive distribution, value by
/// value (the three of [`Sample::value_ut`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Residual {
    /// `y − μ`, µT.
    pub residual_ut: [f64; 3],
    /// `s² + σ_n²`: the predictive variance of a measurement there, µT².
    pub variance_ut2: [f64; 3],
    /// `a = |μ − c|`, the map's anomaly there, µT (for a vector map the
    /// length of `μ − B0`, the same for the three components).
    pub anomaly_ut: [f64; 3],
    /// The mean over the three values of the map's variance there over its
    /// prior variance (0: known exactly, about 1: no data near); a value
    /// whose standard deviation is under the noise's counts 0.
    pub prior_fraction: f64,
}

impl Residual {
    /// The standardised residuals `z = r / sqrt(s² + σ_n² + (κ a)²)` for
    /// each value's `κ` (dimensionless).
    pub fn z(&self, kappa: &[f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|c| {
            let e = kappa[c] * self.anomaly_ut[c];
            self.residual_ut[c] / (self.variance_ut2[c] + e * e).sqrt()
        })
    }
}

/// The predictive distribution of measurements from a map, sample by
/// sample: what change detection and the cross-validation of `κ`
/// ([`super::crossval`]) standardise with.
pub struct Residuals<'a> {
    predictor: Predictor<'a>,
    noise: [f64; 3],
    /// The map's constant part of each value, µT (the Earth's field `B0`, or each quantity's `c0`).
    constant: [f64; 3],
    vector: bool,
}

impl<'a> Residuals<'a> {
    pub fn new(map: &'a Map) -> Residuals<'a> {
        let noise = match map.models.len() {
            1 => [map.models[0].hyper.noise_ut; 3],
            _ => [0, 1, 2].map(|k| map.models.get(k).map_or(1.0, |m| m.hyper.noise_ut)),
        };
        let vector = map.kind == super::MapKind::Vector;
        let m = map.basis.len();
        let constant = if vector {
            [0, 1, 2].map(|k| map.models[0].weights.get(m + k).copied().unwrap_or(0.0))
        } else {
            [0, 1, 2].map(|k| map.models.get(k).and_then(|md| md.weights.get(m).copied()).unwrap_or(0.0))
        };
        Residuals { predictor: Predictor::new(map), noise, constant, vector }
    }

    /// The residuals of one sample (None when it lies outside the map's domain).
    pub fn of(&mut self, s: &Sample) -> Result<Option<Residual>> {
        if !s.value_ut.iter().all(|v| v.is_finite()) {
            return Err(Error::new(ErrorKind::NotFinite, "a sample's field is not finite"));
        }
        let p = match self.predictor.predict(&s.position_m) {
            Ok(p) => p,
            Err(e) if e.kind == ErrorKind::Degenerate => return Ok(None),
            Err(e) => return Err(e),
        };
        let mu = p.value_ut;
        let c = &self.constant;
        let anomaly_ut = if self.vector {
            let d = [mu[0] - c[0], mu[1] - c[1], mu[2] - c[2]];
            [(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(); 3]
        } else {
            [0, 1, 2].map(|k| (mu[k] - c[k]).abs())
        };
        // A value the map knows better than a measurement (its sd under
        // the noise's) counts as known, whatever its prior: in a quiet room
        // the prior is itself smaller than the noise.
        let prior_fraction = (0..3)
            .map(|k| if p.prior_sd_ut[k] > 0.0 && p.sd_ut[k] > self.noise[k] { (p.sd_ut[k] / p.prior_sd_ut[k]).powi(2) } else { 0.0 })
            .sum::<f64>()
            / 3.0;
        Ok(Some(Residual {
            residual_ut: [0, 1, 2].map(|k| s.value_ut[k] - mu[k]),
            variance_ut2: [0, 1, 2].map(|k| p.sd_ut[k] * p.sd_ut[k] + self.noise[k] * self.noise[k]),
            anomaly_ut,
            prior_fraction,
        }))
    }
}

/// Streams samples against a map.
pub struct Comparer<'a> {
    residuals: Residuals<'a>,
    /// `κ` of each value (dimensionless).
    kappa: [f64; 3],
    cfg: ChangeConfig,
    link: f64,
    n: usize,
    outside: usize,
    uncovered: usize,
    beyond: usize,
    z2: f64,
    cells: BTreeMap<(i64, i64), Cell>,
    outliers: Vec<[f64; 3]>,
}

impl<'a> Comparer<'a> {
    pub fn new(map: &'a Map, cfg: ChangeConfig) -> Result<Comparer<'a>> {
        let kappa_ok = cfg.relative_model_error.is_none_or(|k| k >= 0.0 && k.is_finite());
        if !(cfg.sigma > 0.0) || !(cfg.link_m >= 0.0) || !(cfg.max_fraction >= 0.0) || !kappa_ok || !(cfg.max_prior_fraction > 0.0) {
            return Err(Error::new(
                ErrorKind::BadConfig,
                "change thresholds must be positive",
            ));
        }
        let link = if cfg.link_m > 0.0 {
            cfg.link_m
        } else {
            map.models[0].hyper.length_scale_m
        };
        Ok(Comparer {
            residuals: Residuals::new(map),
            kappa: kappas(map, &cfg),
            cfg,
            link,
            n: 0,
            outside: 0,
            uncovered: 0,
            beyond: 0,
            z2: 0.0,
            cells: BTreeMap::new(),
            outliers: Vec::new(),
        })
    }

    /// Compares one sample; returns its three standardised residuals (None
    /// when it lies outside the map's domain or where the map has no data).
    pub fn add(&mut self, s: &Sample) -> Result<Option<[f64; 3]>> {
        let Some(res) = self.residuals.of(s)? else {
            self.outside += 1;
            return Ok(None);
        };
        if res.prior_fraction > self.cfg.max_prior_fraction {
            self.uncovered += 1;
            return Ok(None);
        }
        let z = res.z(&self.kappa);
        let r2: f64 = res.residual_ut.iter().map(|r| r * r).sum();
        self.z2 += z.iter().map(|v| v * v).sum::<f64>();
        self.n += 1;
        let max_z = z.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if max_z > self.cfg.sigma {
            self.beyond += 1;
            let x = s.position_m;
            if self.cfg.list_outliers {
                self.outliers.push([x[0], x[1], max_z]);
            }
            let key = (
                (x[0] / self.link).floor() as i64,
                (x[1] / self.link).floor() as i64,
            );
            let c = self.cells.entry(key).or_insert_with(|| Cell {
                lo: x,
                hi: x,
                ..Cell::default()
            });
            c.n += 1;
            for d in 0..3 {
                c.sum[d] += x[d];
                c.lo[d] = c.lo[d].min(x[d]);
                c.hi[d] = c.hi[d].max(x[d]);
            }
            c.max_z = c.max_z.max(max_z);
            c.resid += r2.sqrt();
        }
        Ok(Some(z))
    }

    /// The verdict.
    pub fn finish(self) -> ChangeReport {
        let mut seen = BTreeSet::new();
        let mut regions = Vec::new();
        for &start in self.cells.keys() {
            if !seen.insert(start) {
                continue;
            }
            let mut stack = vec![start];
            let mut acc = Cell {
                lo: [f64::INFINITY; 3],
                hi: [f64::NEG_INFINITY; 3],
                ..Cell::default()
            };
            while let Some(k) = stack.pop() {
                if let Some(c) = self.cells.get(&k) {
                    acc.n += c.n;
                    for d in 0..3 {
                        acc.sum[d] += c.sum[d];
                        acc.lo[d] = acc.lo[d].min(c.lo[d]);
                        acc.hi[d] = acc.hi[d].max(c.hi[d]);
                    }
                    acc.max_z = acc.max_z.max(c.max_z);
                    acc.resid += c.resid;
                }
                for dx in -1..=1 {
                    for dy in -1..=1 {
                        let nb = (k.0 + dx, k.1 + dy);
                        if self.cells.contains_key(&nb) && seen.insert(nb) {
                            stack.push(nb);
                        }
                    }
                }
            }
            if acc.n >= self.cfg.min_region_samples {
                let n = acc.n as f64;
                regions.push(Region {
                    center_m: acc.sum.map(|v| v / n),
                    min_m: acc.lo,
                    max_m: acc.hi,
                    samples: acc.n,
                    max_abs_z: acc.max_z,
                    mean_residual_ut: acc.resid / n,
                });
            }
        }
        // Largest first.
        crate::sort::sort_by(&mut regions, &|a, b| b.samples.cmp(&a.samples).then(b.max_abs_z.total_cmp(&a.max_abs_z)));
        let n = self.n.max(1) as f64;
        let fraction = self.beyond as f64 / n;
        ChangeReport {
            samples: self.n,
            outside_domain: self.outside,
            uncovered: self.uncovered,
            beyond_3sigma_fraction: if self.n == 0 { 0.0 } else { fraction },
            mean_z2: if self.n == 0 {
                0.0
            } else {
                self.z2 / (3.0 * n)
            },
            changed: !regions.is_empty() || (self.n > 0 && fraction > self.cfg.max_fraction),
            regions,
            outliers: self.outliers,
        }
    }
}

/// `κ` of each value of `map`'s samples: the configured one, or each
/// model's own, or [`DEFAULT_RELATIVE_MODEL_ERROR`].
pub fn kappas(map: &Map, cfg: &ChangeConfig) -> [f64; 3] {
    let of = |k: usize| {
        cfg.relative_model_error
            .or_else(|| map.models.get(k).and_then(|m| m.relative_model_error))
            .unwrap_or(DEFAULT_RELATIVE_MODEL_ERROR)
    };
    if map.models.len() == 1 {
        [of(0); 3]
    } else {
        [of(0), of(1), of(2)]
    }
}

/// Compares samples held in memory with a map.
pub fn compare(map: &Map, samples: &[Sample], cfg: ChangeConfig) -> Result<ChangeReport> {
    let mut c = Comparer::new(map, cfg)?;
    for s in samples {
        c.add(s)?;
    }
    Ok(c.finish())
}

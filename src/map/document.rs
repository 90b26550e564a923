//! The `rodcal.map/1` document: everything needed to predict from a map,
//! and where it came from (docs/map.md describes every field).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::basis::{Basis, Domain};
use super::fit::{prior_sd, FitConfig, Hyper, Map, Model};
use super::hyper::{Fitted, SearchReport};
use super::{MapKind, Quantity};
use crate::error::{Error, ErrorKind, Result};

/// The schema name of the document.
pub const SCHEMA: &str = "rodcal.map/1";

/// The map document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapDocument {
    /// Always `"rodcal.map/1"`.
    pub schema: String,
    /// The program that wrote it, e.g. `"rodcal 0.1.0"`.
    pub generator: String,
    /// `"vector"`: the field vector in the world frame (heading known);
    /// `"heading_free"`: heading unknown, only |B|, the vertical component
    /// and the horizontal magnitude are mapped.
    pub kind: MapKind,
    /// What the map can tell, in words (the heading-free maps say so here).
    pub note: String,
    /// The world frame: positions in m with z up, fields in µT.
    pub frame: String,
    /// The box of the eigenfunctions, m.
    pub domain: Domain,
    /// Smallest coordinates of the training samples, m.
    pub data_min_m: [f64; 3],
    /// Largest coordinates of the training samples, m.
    pub data_max_m: [f64; 3],
    pub basis: BasisDoc,
    /// Prior standard deviation of the constant part, µT.
    pub linear_prior_ut: f64,
    /// One model (vector) or three (`b_total`, `b_vertical`, `b_horizontal`).
    pub models: Vec<ModelDoc>,
    pub training: Training,
    pub provenance: Provenance,
}

/// The basis functions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BasisDoc {
    /// Number of eigenfunctions `m`.
    pub size: usize,
    /// Index triples `(j1, j2, j3)` of the eigenfunctions, in weight order.
    pub indices: Vec<[u16; 3]>,
}

/// One model's posterior.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelDoc {
    /// What it maps: `["bx", "by", "bz"]` or one quantity.
    pub quantities: Vec<Quantity>,
    pub hyperparameters: Hyper,
    /// Whether the hyperparameters were fitted (false: given to the fit).
    pub hyperparameters_fitted: bool,
    /// Log marginal likelihood of the training data, nats.
    pub log_likelihood: f64,
    /// Posterior mean of the weights: `m` basis weights (µT·m for the vector
    /// model's potential, µT·m^(3/2) for a scalar model), then the constant
    /// part (µT: 3 values for the vector model, 1 otherwise).
    pub weights: Vec<f64>,
    /// The covariance factor: the lower triangle, row by row, of the Cholesky
    /// factor `L` of `Λ^½ Φ'Φ Λ^½ + σ_n² I`; the weights' posterior covariance
    /// is `σ_n² Λ^½ (L L')⁻¹ Λ^½` (`Λ` from the hyperparameters and basis).
    pub covariance_factor: Vec<f64>,
    /// RMSE of the training residuals, µT.
    pub training_rmse_ut: f64,
    /// `κ`, the model's relative error (dimensionless): change detection
    /// adds `(κ a)²` to the predictive variance, `a` the map's anomaly
    /// there (µT). Cross-validated on the training survey when the
    /// hyperparameters were searched (`training.cross_validation`); absent
    /// otherwise and in maps from before it, which compare with 0.15.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relative_model_error: Option<f64>,
}

/// What the map was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Training {
    /// Samples used.
    pub samples: usize,
    /// Input rows that were not used, by reason.
    pub rejected_rows: std::collections::BTreeMap<String, u64>,
    /// The hyperparameter search, when there was one.
    pub search: Option<SearchReport>,
    /// How `models[].relative_model_error` was found, when it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cross_validation: Option<super::crossval::CrossValidation>,
}

/// Where the map came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Provenance {
    /// The sample files (or recordings) it was fitted on.
    pub inputs: Vec<String>,
    /// The calibration report that turned recordings into samples, if any.
    pub calibration: Option<String>,
    /// The positions file, if any.
    pub positions: Option<String>,
    /// The rod recordings the samples were made from (`rodcal survey`), if any.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub recordings: Vec<String>,
}

/// `Σ(y − Φθ)² = y'y − 2θ'Φ'y + θ'Φ'Φθ`, from the normal equations.
pub fn training_rmse(ne: &super::accumulate::NormalEquations, weights: &DVector<f64>) -> f64 {
    let rss = ne.yty - 2.0 * weights.dot(&ne.aty) + weights.dot(&(&ne.ata * weights));
    (rss.max(0.0) / ne.n_obs.max(1) as f64).sqrt()
}

impl MapDocument {
    /// The document of a fitted map; `rejected_rows` names the input rows
    /// that were not used, by reason.
    pub fn new(fitted: &Fitted, rejected_rows: std::collections::BTreeMap<String, u64>, provenance: Provenance) -> MapDocument {
        let map = &fitted.map;
        let fitted_hyper = fitted.search.is_some();
        let note = match map.kind {
            MapKind::Vector => "the field vector in the world frame".to_string(),
            MapKind::HeadingFree => "heading unknown: only |B|, the vertical component and the horizontal magnitude are mapped, each by a scalar GP (not curl-free); the horizontal direction is not known".to_string(),
        };
        let models = map
            .models
            .iter()
            .enumerate()
            .map(|(k, m)| {
                let n = m.chol.nrows();
                let mut packed = Vec::with_capacity(n * (n + 1) / 2);
                for i in 0..n {
                    for j in 0..=i {
                        packed.push(m.chol[(i, j)]);
                    }
                }
                ModelDoc {
                    quantities: m.quantities.clone(),
                    hyperparameters: m.hyper,
                    hyperparameters_fitted: fitted_hyper,
                    log_likelihood: m.log_likelihood,
                    weights: m.weights.iter().copied().collect(),
                    covariance_factor: packed,
                    training_rmse_ut: fitted.training_rmse_ut.get(k).copied().unwrap_or(0.0),
                    relative_model_error: m.relative_model_error,
                }
            })
            .collect();
        MapDocument {
            schema: SCHEMA.into(),
            generator: format!("rodcal {}", crate::VERSION),
            kind: map.kind,
            note,
            frame: "world: x, y on the floor and z up, in m; fields in µT".into(),
            domain: map.basis.domain,
            data_min_m: fitted.data_min_m,
            data_max_m: fitted.data_max_m,
            basis: BasisDoc { size: map.basis.len(), indices: map.basis.indices.clone() },
            linear_prior_ut: map.config.linear_prior_ut,
            models,
            training: Training { samples: fitted.samples, rejected_rows, search: fitted.search.clone(), cross_validation: fitted.cross_validation.clone() },
            provenance,
        }
    }

    /// The map it describes; a document that does not hold together is an error.
    pub fn to_map(&self) -> Result<Map> {
        let bad = |why: &str| Error::new(ErrorKind::BadSession, format!("map document: {why}"));
        if self.schema != SCHEMA {
            return Err(bad(&format!("schema is '{}', not '{SCHEMA}'", self.schema)));
        }
        if self.basis.size != self.basis.indices.len() {
            return Err(bad("basis.size differs from the number of basis.indices"));
        }
        let basis = Basis::with_indices(self.domain, self.basis.indices.clone())
            .map_err(|e| bad(&e.to_string()))?;
        let want_models = if self.kind == MapKind::Vector { 1 } else { 3 };
        if self.models.len() != want_models {
            return Err(bad(&format!(
                "a {:?} map has {want_models} model(s), this one {}",
                self.kind,
                self.models.len()
            )));
        }
        let cfg = FitConfig {
            linear_prior_ut: self.linear_prior_ut,
        };
        if !(cfg.linear_prior_ut > 0.0) {
            return Err(bad("linear_prior_ut must be positive"));
        }
        let big = basis.len() + if self.kind == MapKind::Vector { 3 } else { 1 };
        let mut models = Vec::new();
        for (k, md) in self.models.iter().enumerate() {
            md.hyperparameters
                .check()
                .map_err(|e| bad(&format!("model {k}: {e}")))?;
            if md.weights.len() != big || md.covariance_factor.len() != big * (big + 1) / 2 {
                return Err(bad(&format!(
                    "model {k}: {big} weights and {} factor values expected",
                    big * (big + 1) / 2
                )));
            }
            if md.relative_model_error.is_some_and(|k| !(k >= 0.0) || !k.is_finite()) {
                return Err(bad(&format!("model {k}: relative_model_error must be finite and not negative")));
            }
            if !md
                .weights
                .iter()
                .chain(&md.covariance_factor)
                .all(|v| v.is_finite())
            {
                return Err(bad(&format!(
                    "model {k}: a weight or factor value is not finite"
                )));
            }
            let mut chol = DMatrix::zeros(big, big);
            let mut it = md.covariance_factor.iter();
            for i in 0..big {
                for j in 0..=i {
                    chol[(i, j)] = it.next().copied().unwrap_or(0.0);
                }
                if !(chol[(i, i)] > 0.0) {
                    return Err(bad(&format!(
                        "model {k}: the covariance factor's diagonal must be positive"
                    )));
                }
            }
            models.push(Model {
                quantities: md.quantities.clone(),
                hyper: md.hyperparameters,
                weights: DVector::from_vec(md.weights.clone()),
                prior_sd: prior_sd(&basis, self.kind, &md.hyperparameters, &cfg),
                chol,
                log_likelihood: md.log_likelihood,
                relative_model_error: md.relative_model_error,
            });
        }
        Ok(Map {
            kind: self.kind,
            basis,
            config: cfg,
            models,
        })
    }

    /// The document as one line of JSON (with a final newline).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self)
            .map(|s| s + "\n")
            .unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}\n"))
    }

    /// Reads a document from JSON text.
    pub fn from_json(text: &str) -> Result<MapDocument> {
        serde_json::from_str(text).map_err(|e| {
            Error::new(
                ErrorKind::BadSession,
                format!("not a rodcal.map/1 document: {e}"),
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::hyper::{fit_samples, FitOptions, HyperConfig};
    use crate::map::Sample;

    #[test]
    fn a_document_round_trips_and_damage_is_refused() {
        let data: Vec<Sample> = (0..30)
            .map(|i| Sample {
                position_m: [0.1 * i as f64, (i % 5) as f64 * 0.3, 0.5],
                value_ut: [20.0 + (i as f64).sin(), 0.0, -40.0],
            })
            .collect();
        let opt = FitOptions {
            basis: 40,
            search: HyperConfig {
                search_basis: 20,
                ..Default::default()
            },
            ..Default::default()
        };
        let fitted = fit_samples(&data, MapKind::Vector, None, &opt).expect("fit");
        let map = fitted.map.clone();
        let doc = MapDocument::new(&fitted, Default::default(), Provenance::default());
        assert_eq!(doc.training.samples, 30);
        assert!(doc.models[0].training_rmse_ut > 0.0 && doc.models[0].training_rmse_ut < 1.0);
        let text = doc.to_json();
        let back = MapDocument::from_json(&text).expect("parse");
        assert_eq!(back, doc);
        let map2 = back.to_map().expect("map");
        assert_eq!(
            map2.predict(&[1.0, 0.5, 0.5]).expect("p"),
            map.predict(&[1.0, 0.5, 0.5]).expect("p")
        );
        let mut bad = doc.clone();
        bad.models[0].weights.pop();
        assert!(bad.to_map().is_err());
        let mut bad = doc.clone();
        bad.schema = "rodcal.report/1".into();
        assert!(bad.to_map().is_err());
        assert!(MapDocument::from_json("{}").is_err());
    }
}

//! Prediction from a fitted map: the mean in `O(m)` per point, the standard
//! deviation in `O(m²)` (one triangular solve per value).
//!
//! Source: Solin & Särkkä, Stat. Comput. 30, 2020, Sec. 4: with the features
//! `h*` of a value at `x*`, its predictive mean is `h*'θ̂` and its variance
//! `σ_n² ‖L⁻¹ (Λ^½ h*)‖²` (the posterior of [`super::fit`]). For the vector
//! model `h*` is `(−∇ϕ_j(x*)·e_c, e_c)` for component `c` (Solin et al.,
//! IEEE T-RO 34(4), 2018, Sec. III); |B| is `|μ|` with the standard deviation
//! of the linearisation `u'Σu`, `u = μ/|μ|`, `Σ` the 3 × 3 covariance.

use nalgebra::DVector;
use serde::Serialize;

use super::fit::{Map, Model};
use super::MapKind;
use crate::error::{Error, ErrorKind, Result};

/// The map's prediction at one point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Prediction {
    /// Position, m (world frame).
    pub position_m: [f64; 3],
    /// The map's three values, µT: `bx, by, bz` (world frame) for a vector
    /// map, `b_total, b_vertical, b_horizontal` for a heading-free one.
    pub value_ut: [f64; 3],
    /// Standard deviation of each of the three values (of the field, not of a
    /// measurement: the noise is not included), µT.
    pub sd_ut: [f64; 3],
    /// |B|, µT.
    pub total_ut: f64,
    /// Standard deviation of |B|, µT.
    pub sd_total_ut: f64,
    /// The prior standard deviation of each of the three values there (what
    /// `sd_ut` would be with no data), µT: `sd_ut` near it means the map
    /// has no data near the point.
    pub prior_sd_ut: [f64; 3],
}

/// Scratch space for predictions (reused between points).
pub struct Predictor<'a> {
    map: &'a Map,
    phi: Vec<f64>,
    grad: [Vec<f64>; 3],
    /// The exact (stationary) prior variance of each value, µT², one a
    /// model: `σ_B²` (see [`Predictor::predict`]).
    prior: Vec<f64>,
}

impl<'a> Predictor<'a> {
    pub fn new(map: &'a Map) -> Predictor<'a> {
        let m = map.basis.len();
        Predictor {
            map,
            phi: vec![0.0; m],
            grad: [vec![0.0; m], vec![0.0; m], vec![0.0; m]],
            prior: map.models.iter().map(|md| md.hyper.magnitude_ut * md.hyper.magnitude_ut).collect(),
        }
    }

    /// The prior variance of value `k` of `model` at the last point that
    /// the basis represents: `Σ_j Λ_jj h_j²` over the eigenfunctions (the
    /// constant part left out), µT².
    fn basis_prior(&self, model: &Model, k: usize) -> f64 {
        let m = self.phi.len();
        let f: &[f64] = match self.map.kind {
            MapKind::Vector => &self.grad[k],
            MapKind::HeadingFree => &self.phi,
        };
        (0..m).map(|j| (model.prior_sd[j] * f[j]) * (model.prior_sd[j] * f[j])).sum()
    }

    /// The prior variance the basis does not hold at the last point, µT²:
    /// `max(0, σ_B² − v(x))`, `σ_B²` the exact prior variance of value `k`
    /// of model `q` and `v` the basis' (the predictive variance of DTC,
    /// not SoR: J. Quiñonero-Candela, C. E. Rasmussen, "A unifying view of
    /// sparse approximate Gaussian process regression", JMLR 6, 2005: its
    /// DTC). `v` falls towards the box' walls (where the eigenfunctions
    /// vanish) and wherever the basis is too coarse for the length scale.
    fn unheld(&self, q: usize, k: usize) -> f64 {
        (self.prior[q] - self.basis_prior(&self.map.models[q], k)).max(0.0)
    }

    fn features(&mut self, x: &[f64; 3]) -> Result<()> {
        if !x.iter().all(|v| v.is_finite()) {
            return Err(Error::new(
                ErrorKind::NotFinite,
                "a prediction point is not finite",
            ));
        }
        if !self.map.basis.domain.contains(x) {
            return Err(Error::new(
                ErrorKind::Degenerate,
                format!(
                    "the point ({:.3}, {:.3}, {:.3}) m is outside the map's domain",
                    x[0], x[1], x[2]
                ),
            ));
        }
        let [g0, g1, g2] = &mut self.grad;
        self.map.basis.eval(x, &mut self.phi, &mut [g0, g1, g2]);
        Ok(())
    }

    /// The feature vector `h` of value `k` of model `model` at the last point.
    fn h(&self, model: &Model, k: usize) -> DVector<f64> {
        let m = self.phi.len();
        let big = model.weights.len();
        let mut h = DVector::zeros(big);
        match self.map.kind {
            MapKind::Vector => {
                for j in 0..m {
                    h[j] = -self.grad[k][j];
                }
                h[m + k] = 1.0;
            }
            MapKind::HeadingFree => {
                h.rows_mut(0, m).copy_from_slice(&self.phi);
                h[m] = 1.0;
            }
        }
        h
    }

    /// `L⁻¹ Λ^½ h`: its dot products times `σ_n²` are the covariances.
    fn whitened(model: &Model, h: &DVector<f64>) -> DVector<f64> {
        let mut v = h.component_mul(&model.prior_sd);
        model.chol.solve_lower_triangular_mut(&mut v);
        v
    }

    /// Mean and standard deviation at `x` (m).
    pub fn predict(&mut self, x: &[f64; 3]) -> Result<Prediction> {
        self.features(x)?;
        let map = self.map;
        let mut value = [0.0; 3];
        let mut sd = [0.0; 3];
        let mut prior = [0.0; 3];
        let (total, sd_total) = match map.kind {
            MapKind::Vector => {
                let model = &map.models[0];
                let s2 = model.hyper.noise_ut * model.hyper.noise_ut;
                let vs: Vec<DVector<f64>> = (0..3)
                    .map(|c| {
                        let h = self.h(model, c);
                        value[c] = h.dot(&model.weights);
                        Self::whitened(model, &h)
                    })
                    .collect();
                let mut cov = [[0.0; 3]; 3];
                for a in 0..3 {
                    for b in 0..3 {
                        cov[a][b] = s2 * vs[a].dot(&vs[b]);
                    }
                }
                for a in 0..3 {
                    cov[a][a] += self.unheld(0, a);
                    sd[a] = cov[a][a].max(0.0).sqrt();
                    prior[a] = self.prior[0].max(self.basis_prior(model, a)).sqrt();
                }
                let t = (value[0] * value[0] + value[1] * value[1] + value[2] * value[2]).sqrt();
                let var_t = if t > 0.0 {
                    let u = value.map(|v| v / t);
                    (0..3)
                        .map(|a| (0..3).map(|b| u[a] * cov[a][b] * u[b]).sum::<f64>())
                        .sum::<f64>()
                } else {
                    cov[0][0] + cov[1][1] + cov[2][2]
                };
                (t, var_t.max(0.0).sqrt())
            }
            MapKind::HeadingFree => {
                for (q, model) in map.models.iter().enumerate() {
                    let h = self.h(model, 0);
                    value[q] = h.dot(&model.weights);
                    let v = Self::whitened(model, &h);
                    let s2 = model.hyper.noise_ut * model.hyper.noise_ut;
                    sd[q] = (s2 * v.norm_squared() + self.unheld(q, 0)).sqrt();
                    prior[q] = self.prior[q].max(self.basis_prior(model, 0)).sqrt();
                }
                (value[0], sd[0])
            }
        };
        Ok(Prediction {
            position_m: *x,
            value_ut: value,
            sd_ut: sd,
            total_ut: total,
            sd_total_ut: sd_total,
            prior_sd_ut: prior,
        })
    }

    /// The mean only at `x` (m), `O(m)`.
    pub fn mean(&mut self, x: &[f64; 3]) -> Result<[f64; 3]> {
        self.features(x)?;
        let map = self.map;
        let mut value = [0.0; 3];
        match map.kind {
            MapKind::Vector => {
                let model = &map.models[0];
                let w = &model.weights;
                let m = self.phi.len();
                for c in 0..3 {
                    value[c] = w[m + c] - (0..m).map(|j| self.grad[c][j] * w[j]).sum::<f64>();
                }
            }
            MapKind::HeadingFree => {
                for (q, model) in map.models.iter().enumerate() {
                    let w = &model.weights;
                    let m = self.phi.len();
                    value[q] = w[m] + (0..m).map(|j| self.phi[j] * w[j]).sum::<f64>();
                }
            }
        }
        Ok(value)
    }
}

impl Map {
    /// The prediction at one point (see [`Predictor`] for many).
    pub fn predict(&self, x: &[f64; 3]) -> Result<Prediction> {
        Predictor::new(self).predict(x)
    }
}

/// The points of a regular grid over the map's data box at height `z` (m),
/// `step` (m) apart, row by row (x fastest); `lo..hi` is the box (m).
pub fn grid_points(lo: [f64; 2], hi: [f64; 2], step_m: f64, z_m: f64) -> Result<Vec<[f64; 3]>> {
    if !(step_m > 0.0) || !step_m.is_finite() || !z_m.is_finite() {
        return Err(Error::new(
            ErrorKind::BadConfig,
            "the grid step must be positive and the height finite",
        ));
    }
    let nx = ((hi[0] - lo[0]) / step_m).floor() as usize + 1;
    let ny = ((hi[1] - lo[1]) / step_m).floor() as usize + 1;
    if !(hi[0] >= lo[0]) || !(hi[1] >= lo[1]) || nx.saturating_mul(ny) > 4_000_000 {
        return Err(Error::new(
            ErrorKind::BadConfig,
            format!("a grid of {nx} × {ny} points is too large (at most 4 000 000)"),
        ));
    }
    let mut pts = Vec::with_capacity(nx * ny);
    for iy in 0..ny {
        for ix in 0..nx {
            pts.push([lo[0] + ix as f64 * step_m, lo[1] + iy as f64 * step_m, z_m]);
        }
    }
    Ok(pts)
}

#[cfg(test)]
mod tests {
    use crate::map::building::{Building, Survey};
    use crate::map::hyper::{fit_samples, FitOptions};
    use crate::map::{heading_free, MapKind, Sample};

    fn opts() -> FitOptions {
        FitOptions {
            basis: 300,
            search: crate::map::hyper::HyperConfig {
                search_basis: 200,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    #[test]
    fn planar_data_heading_free_maps_and_uncertainty_away_from_data() {
        let b = Building::random(4, 4.0, 3.0).expect("building");
        let s = Survey {
            spacing_m: 0.5,
            heights_m: vec![1.0],
            ..Survey::default()
        };
        let data: Vec<Sample> = s
            .run(&b)
            .expect("survey")
            .into_iter()
            .map(|t| t.sample)
            .collect();
        let map = fit_samples(&data, MapKind::Vector, None, &opts()).expect("planar fit").map;
        let near = map.predict(&[2.0, 1.5, 1.0]).expect("near");
        let far = map.predict(&[2.0, 1.5, 1.9]).expect("off the plane");
        // The horizontal components, which the box' top wall pins: off the
        // plane at least twice as uncertain. (bz, the normal component
        // there, the 300 functions of this box hold little of its prior
        // even on the plane, the box 2 m high: about as
        // uncertain on it as off it.)
        for c in 0..2 {
            assert!(far.sd_ut[c] > 2.0 * near.sd_ut[c], "{far:?} vs {near:?}");
        }
        assert!(far.sd_ut[2] > 0.5 * far.prior_sd_ut[0], "{far:?}");
        let truth = heading_free(b.field(&[2.0, 1.5, 1.0]))[0];
        assert!(
            (near.total_ut - truth).abs() < 0.5,
            "{} vs {truth}",
            near.total_ut
        );
        // The mean-only path agrees with the full prediction.
        let mean = super::Predictor::new(&map)
            .mean(&[2.0, 1.5, 1.0])
            .expect("mean");
        assert!((0..3).all(|c| (mean[c] - near.value_ut[c]).abs() < 1e-9));
        // Heading-free: three scalar models.
        let hf: Vec<Sample> = data
            .iter()
            .map(|s| Sample {
                value_ut: heading_free(s.value_ut),
                ..*s
            })
            .collect();
        let m2 = fit_samples(&hf, MapKind::HeadingFree, None, &opts()).expect("heading-free fit").map;
        assert_eq!(m2.models.len(), 3);
        let p = m2.predict(&[2.0, 1.5, 1.0]).expect("predict");
        assert!((p.total_ut - truth).abs() < 0.5);
        assert!(map.predict(&[100.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn one_sample_and_samples_at_one_place_still_give_a_map() {
        let one = [Sample {
            position_m: [1.0, 1.0, 1.0],
            value_ut: [20.0, 0.0, -40.0],
        }];
        let map = fit_samples(&one, MapKind::Vector, None, &opts()).expect("one sample").map;
        let p = map.predict(&[1.0, 1.0, 1.0]).expect("predict");
        assert!(p.value_ut.iter().all(|v| v.is_finite()) && p.sd_total_ut.is_finite());
        let same: Vec<Sample> = (0..50)
            .map(|k| Sample {
                value_ut: [20.0 + 0.01 * (k % 3) as f64, 0.0, -40.0],
                ..one[0]
            })
            .collect();
        let map = fit_samples(&same, MapKind::Vector, None, &opts()).expect("one place").map;
        assert!((map.predict(&[1.0, 1.0, 1.0]).expect("predict").value_ut[0] - 20.01).abs() < 0.1);
    }
}

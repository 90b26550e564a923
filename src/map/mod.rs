//! The field map: the magnetic field of a surveyed space, interpolated with a
//! curl-free Gaussian process, with its uncertainty and a test of change.
//!
//! Sources:
//! - A. Solin, M. Kok, N. Wahlström, T. B. Schön, S. Särkkä, "Modeling and
//!   interpolation of the ambient magnetic field by Gaussian processes",
//!   IEEE Transactions on Robotics 34(4), 2018: the field as the negative
//!   gradient of a scalar potential, `B = −∇φ`, with `φ` a Gaussian process of
//!   squared-exponential covariance plus a linear term (the Earth's field, a
//!   constant over the survey), so that every prediction is curl-free.
//! - A. Solin, S. Särkkä, "Hilbert space methods for reduced-rank Gaussian
//!   process regression", Statistics and Computing 30, 2020: the covariance
//!   approximated by the Laplace eigenfunctions of a box around the data,
//!   `k(x, x') ≈ Σ_j S(√λ_j) ϕ_j(x) ϕ_j(x')`, so a fit is an `m × m` normal
//!   matrix and one Cholesky factorisation.
//!
//! The pieces, one a file:
//! - [`basis`]: the box, the eigenfunctions and the spectral density.
//! - [`accumulate`]: one pass over the samples into the normal equations, through a
//!   table of cosine sums (the product structure of the eigenfunctions).
//! - [`fit`]: the posterior of the basis weights for given hyperparameters.
//! - [`hyper`]: the hyperparameters by maximising the marginal likelihood.
//! - [`predict`]: mean and standard deviation at any point.
//! - [`change`]: whether new samples agree with a map.
//! - [`crossval`]: the map's own relative error `κ` by cross-validation on its survey.
//! - [`document`]: the `rodcal.map/1` JSON document.
//! - [`exact`]: the exact (full-rank) curl-free GP, the reference of the tests and bench.
//! - [`building`]: a simulated building (Earth field, dipoles, steel beams) and survey paths.
//! - [`samples`]: survey samples read from CSV, row by row.
//!
//! Frames and units everywhere in this module: positions in metres in one
//! world frame with `z` up (x, y on the floor, z the height); fields in µT in
//! the same frame.
//!
//! May import: `error`, `sort`, nalgebra and libm only. Imported by `survey` only (the
//! heading-free quantities and the row reader of its positions files).

pub mod accumulate;
pub mod basis;
pub mod building;
pub mod change;
pub mod crossval;
pub mod document;
pub mod exact;
pub mod fit;
pub mod hyper;
pub mod predict;
pub mod samples;

pub use basis::{Basis, Domain};
pub use change::{ChangeConfig, ChangeReport};
pub use document::MapDocument;
pub use fit::{FitConfig, Hyper, Map, Model};

use serde::{Deserialize, Serialize};

/// What the samples of a map hold, and so which model maps them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MapKind {
    /// The field vector `bx, by, bz` in the world frame (heading known): one
    /// curl-free model of the three components.
    Vector,
    /// Heading unknown: only the quantities that do not depend on it, |B|,
    /// the vertical component and the horizontal magnitude, each mapped by a
    /// scalar GP of its own (these are not the gradient of one potential).
    HeadingFree,
}

impl MapKind {
    /// The three values of a sample, in the order of [`Sample::value_ut`].
    pub fn quantities(self) -> [Quantity; 3] {
        match self {
            MapKind::Vector => [Quantity::Bx, Quantity::By, Quantity::Bz],
            MapKind::HeadingFree => [Quantity::Total, Quantity::Vertical, Quantity::Horizontal],
        }
    }
}

/// One mapped quantity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// World x component, µT.
    Bx,
    /// World y component, µT.
    By,
    /// World z (vertical, up) component, µT.
    Bz,
    /// |B|, µT.
    Total,
    /// The vertical component (world z, up), µT; heading-free.
    Vertical,
    /// `sqrt(bx² + by²)`, µT; heading-free.
    Horizontal,
}

impl Quantity {
    /// Its CSV column name.
    pub fn column(self) -> &'static str {
        match self {
            Quantity::Bx => "bx",
            Quantity::By => "by",
            Quantity::Bz => "bz",
            Quantity::Total => "b_total",
            Quantity::Vertical => "b_vertical",
            Quantity::Horizontal => "b_horizontal",
        }
    }
}

/// One survey sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Position in the world frame, m (z up).
    pub position_m: [f64; 3],
    /// The three values of the map's kind, µT: `bx, by, bz` (world frame) for
    /// [`MapKind::Vector`]; `b_total, b_vertical, b_horizontal` for
    /// [`MapKind::HeadingFree`].
    pub value_ut: [f64; 3],
}

/// The heading-free quantities of a field vector in a levelled frame (z up):
/// `[|B|, b_z, sqrt(b_x² + b_y²)]`, µT.
pub fn heading_free(b: [f64; 3]) -> [f64; 3] {
    let h = (b[0] * b[0] + b[1] * b[1]).sqrt();
    [(h * h + b[2] * b[2]).sqrt(), b[2], h]
}

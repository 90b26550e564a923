//! From poses and motion data to the report, as a pipeline of stages, each
//! in its own file:
//!
//! 1. [`health`]: which sensors sent data, which quantities are dead or
//!    saturated and are left out.
//! 2. [`intrinsic`]: each sensor's own calibration (magnetometer ellipsoid,
//!    accelerometer bias and scale, gyroscope bias) and the `outliers` test.
//! 3. [`units`]: magnitudes that fit another unit (mG, nT, G; g, mg) better.
//! 4. [`alignment`]: each magnetometer's axes against its accelerometer's,
//!    and axis conventions.
//! 5. [`homogeneity`]: was the field the same in every pose at each sensor.
//! 6. [`rotations`]: each sensor's rotation against the reference, per
//!    quantity and fused, with what is dropped and why; [`moved`] finds a
//!    sensor whose mount moved; [`checks`] runs the paper's eq. 7 and
//!    explains its failures.
//!
//! Every threshold is in [`config::SolveConfig`]. [`paper`] checks the
//! paper's published matrices.
//!
//! May import: `solve`, `diagnose`, `motion`, `pose`, `report` (the schema
//! it fills), `protocol` (the input format), the crate's constants. Nothing
//! imports it but `engine`, the wasm surface and the CLI.

pub mod alignment;
mod checks;
pub mod config;
mod health;
mod homogeneity;
mod intrinsic;
mod moved;
pub mod paper;
mod rotations;
mod units;

use crate::error::Result;
use crate::motion::{GyroPairs, Thinned};
use crate::pose::Pose;
use crate::solve::ellipsoid::{EllipsoidFit, Quality};
use crate::report::{InputSummary, Report, Tolerance, Warning, WarningCode, SCHEMA};

pub use config::SolveConfig;
pub use intrinsic::{accelerometer_points, fit_accelerometer, fit_magnetometer, pose_accelerations, MagFit, MIN_MOTION_POINTS};
pub use paper::{check_pair, paper_example, paper_matrices, PaperExample};

/// The quantities, in report order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Magnetometer,
    Accelerometer,
    Gyroscope,
}

impl Quantity {
    pub const ALL: [Quantity; 3] = [Quantity::Magnetometer, Quantity::Accelerometer, Quantity::Gyroscope];

    pub fn name(self) -> &'static str {
        match self {
            Quantity::Magnetometer => "magnetometer",
            Quantity::Accelerometer => "accelerometer",
            Quantity::Gyroscope => "gyroscope",
        }
    }
}

/// Everything the analysis reads.
pub struct Inputs<'a> {
    pub poses: &'a [Pose],
    /// Voxel-thinned magnetometer samples per sensor.
    pub mag_thin: &'a [Thinned],
    /// Voxel-thinned still accelerometer samples per sensor.
    pub acc_thin: &'a [Thinned],
    pub gyro: &'a GyroPairs,
    /// Per sensor: the gyroscope's constraint on the magnetometer's axes
    /// (may be empty: then only the poses align them).
    pub mag_turn: &'a [crate::motion::TurnSums],
    /// Separate stretches of turning that fed `gyro` (its independent pieces).
    pub gyro_segments: u64,
    /// What the gyroscopes turned through between consecutive poses (may
    /// be empty: a pose table, or an older session).
    pub between: &'a [crate::between::Stretch],
    /// Per sensor: magnetometer, accelerometer, gyroscope health.
    pub health: &'a [[crate::diagnose::Health; 3]],
    /// Per sensor: deg/s per unit its gyroscope sends, as the turn of
    /// gravity between holds told the pose detector (1: deg/s, or not told).
    pub gyro_dps_per_unit: [f64; crate::MAX_SENSORS],
    pub input: InputSummary,
    /// Magnetometer fits of the motion points already made (by sensor);
    /// `None` entries are fitted here.
    pub mag_fits: &'a [Option<Result<MagFit>>],
    /// Accelerometer fits already made on [`accelerometer_points`] (by
    /// sensor; may be empty); `None` entries are fitted here.
    pub acc_fits: &'a [Option<Result<(EllipsoidFit, Quality)>>],
}

pub(crate) fn warn(code: WarningCode, sensor: Option<usize>, q: Option<Quantity>, message: String) -> Warning {
    Warning::new(code, sensor, q.map(Quantity::name), message)
}

pub(crate) fn fmt_list(v: &[usize]) -> String {
    v.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ")
}

/// Runs the whole analysis against `reference`.
pub fn analyse(inp: &Inputs, reference: usize, cfg: &SolveConfig) -> Result<Report> {
    let mut warnings = Vec::new();
    let health = health::assess(inp, reference, cfg, &mut warnings)?;
    let mut intr = intrinsic::fit_all(inp, &health, cfg, &mut warnings);
    units::check(inp, &health, &intr, cfg, &mut warnings);
    alignment::estimate_all(inp, &health, &mut intr, cfg, &mut warnings);
    units::check_gyro_path(inp, &health, &intr, &mut warnings);
    let homog = homogeneity::test_all(inp, &health, &intr, cfg, &mut warnings);
    intrinsic::outlier_warnings(&intr, &homog.inhomogeneous, cfg, &mut warnings);
    let solved = rotations::solve_all(inp, reference, &health, &intr, &homog, cfg, &mut warnings);
    let homogeneity = homogeneity::verdict(homog, solved.raw_fail_explained_by_sensor);
    Ok(Report {
        schema: SCHEMA.into(),
        generator: format!("rodcal {}", crate::VERSION),
        reference,
        poses: inp.poses.len(),
        input: inp.input.clone(),
        tolerance: Tolerance { det: cfg.tolerance, orthogonality: cfg.tolerance },
        sensors: solved.sensors,
        intrinsic: intr.reports,
        homogeneity,
        warnings,
    })
}

//! rodcal: calibration of a rod of MEMS magnetometer/IMU sensors.
//!
//! From static poses (and the motion between them) in a homogeneous field, it
//! finds each sensor's rotation against a reference sensor, `x_ref = R x_k`
//! (eq. 1 of the rod paper), together with every sensor's intrinsic
//! calibration (hard/soft iron, accelerometer bias and scale, gyroscope bias)
//! and a test of whether the field was homogeneous at all.
//!
//! The core is plain Rust and knows nothing of the browser: the crate in
//! `wasm/` (`rodcal-wasm`) is the JavaScript surface built on it, and the
//! `rodcal` binary owns files and exit codes.
//!
//! Modules, in the order data flows through them:
//! - [`protocol`]: incremental parser of the rod line protocol and the other accepted formats.
//! - [`pose`]: stillness detection and pose averaging.
//! - [`motion`]: what the motion between poses contributes (thinned samples, gyroscope pairs).
//! - [`between`]: each gyroscope's turn from one pose to the next.
//! - [`solve`]: one algorithm per file (eq. 7, Wahba/Kabsch, polar decomposition, ellipsoid fits).
//! - [`diagnose`]: excitation, the plain dip spread and sensor health, shared by the analysis and the engine.
//! - [`analysis`]: from poses to the report, as stages (health, intrinsic fits, units, magnetometer
//!   alignment, homogeneity, rotations with moved sensors and the eq. 7 checks); every threshold in
//!   [`analysis::SolveConfig`].
//! - [`engine`]: ties the above into one incremental object fed with bytes.
//! - [`report`]: the `rodcal.report/1` document and its CSV / C header exports; [`text`]: its text view.
//! - [`sim`]: the virtual rod.
//! - [`survey`]: a rod stream corrected with a calibration report into levelled fields (survey mode).
//! - [`map`]: the field map (curl-free GP, reduced-rank), its `rodcal.map/1` document and change detection.

pub mod analysis;
pub mod between;
pub mod diagnose;
pub mod engine;
pub mod map;
pub mod error;
pub mod motion;
pub mod pose;
pub mod protocol;
pub mod report;
pub mod sim;
pub mod solve;
mod sort;
pub mod survey;
pub mod text;

pub use engine::{Engine, EngineConfig};
pub use error::{Error, ErrorKind};

/// The crate version, shown by the page and by `rodcal --version`.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// Standard gravity, m/s² (CGPM 1901): the `g` of every accelerometer scale in
/// g, of the MotionCal raw scale and of the analysis' limits.
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// Most sensors a rod carries (ids `0..MAX_SENSORS`).
pub const MAX_SENSORS: usize = 6;

//! Every threshold of the analysis, in one place, each with its source.
//!
//! May import: `solve::ellipsoid` (its own config) and the crate's constants.

use serde::{Deserialize, Serialize};

use crate::solve::ellipsoid::EllipsoidConfig;

/// √3: a uniform distribution within ±b has the standard deviation b/√3.
const SQRT_3: f64 = 1.732_050_807_568_877_2;

/// Tolerances and thresholds of the solve and its checks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SolveConfig {
    /// Largest accepted `|det R − 1|` and `‖R'R − I‖_F` of eq. 7 (eqs. 8, 9).
    pub tolerance: f64,
    /// Poses recommended (the paper used 13); fewer raise `too_few_poses`.
    pub min_poses: usize,
    /// Second eigenvalue of the direction scatter `mean(u u')` below which a
    /// quantity's directions are too close to one line to fix a rotation
    /// (`poor_excitation`). 0.01 ≈ all directions within about 6° of a line.
    pub min_excitation: f64,
    /// Smallest eigenvalue of the direction scatter below which a quantity
    /// cannot support an intrinsic (ellipsoid) calibration from poses alone.
    pub min_excitation_3d: f64,
    /// Standard gravity used to scale the accelerometer, m/s².
    pub gravity: f64,
    pub ellipsoid: EllipsoidConfig,
    /// A sensor's field is inhomogeneous when its calibrated field spread or
    /// its dip spread is further from what a homogeneous field gives (the
    /// poses' noise and the calibrations' uncertainty) than a χ² of its
    /// degrees of freedom goes as rarely as a normal goes beyond this many σ
    /// (5: 2.9e-7, once in three million sensors)…
    pub homogeneity_sigma: f64,
    /// …and this floor, % (MEMS magnetometers drift by about this much).
    pub homogeneity_field_floor_pct: f64,
    /// …or this floor for the dip spread, degrees.
    pub homogeneity_dip_floor_deg: f64,
    /// Fewest poses for the dip spread to be judged (the alignment takes
    /// four of their degrees of freedom).
    pub homogeneity_min_dip_poses: usize,
    /// Per-quantity rotations further apart than this (and than their
    /// uncertainties allow) raise `sensor_disagreement`, degrees.
    pub disagreement_deg: f64,
    /// …and further apart than this many combined standard deviations.
    pub disagreement_sigma: f64,
    /// Noise floors on the per-component residual of each quantity's
    /// rotation fit (so a perfect fit does not get infinite weight): µT.
    pub mag_floor_ut: f64,
    /// m/s².
    pub acc_floor: f64,
    /// deg/s.
    pub gyro_floor_dps: f64,
    /// The gain errors left in vectors whose gains are not calibrated
    /// (offsets removed by centring only, when the poses do not fix the
    /// sensor's own calibration): standard deviations of the diagonal and
    /// off-diagonal terms of each sensor's symmetric gain error `I + E`.
    /// MEMS datasheets bound an accelerometer's sensitivity at ±3 % and its
    /// cross-axis sensitivity at ±2 % (MPU-9250 product specification);
    /// taken as uniform within those bounds, σ = 3 %/√3 and 2 %/√3. A
    /// magnetometer's gains are as uncertain at least (the board's soft iron
    /// adds to them). Their turn of the rotation is added to its
    /// uncertainty (rotations.rs, `gain_covariance`).
    pub centred_gain_sd: (f64, f64),
    /// A recommended rotation less certain than this raises
    /// `uncertain_rotation`, degrees.
    pub max_uncertainty_deg: f64,
    /// Condition number of `Σ k k'` of the gyroscope rates below which the
    /// polar factor of the linear fit is used (it ignores per-axis scale
    /// errors); above it the plain Procrustes solution.
    pub gyro_polar_max_cond: f64,
    /// Fewest simultaneous gyroscope rate pairs for a gyroscope rotation.
    pub min_gyro_pairs: u64,
    /// MotionCal's pass marks for a magnetometer calibration.
    pub pass: PassMarks,
    /// Lengths no healthy reading reaches (saturation).
    pub limits: HealthLimits,
    /// The `outliers` warning.
    pub outliers: OutlierRule,
    /// The magnetometer-to-accelerometer alignment.
    pub alignment: AlignmentConfig,
    /// The `sensor_moved` test.
    pub moved: MovedConfig,
    /// The `units_suspect` test.
    pub units: UnitsConfig,
}

impl Default for SolveConfig {
    fn default() -> Self {
        SolveConfig {
            tolerance: 0.02,
            min_poses: 13,
            min_excitation: 0.01,
            min_excitation_3d: 0.02,
            gravity: crate::STANDARD_GRAVITY,
            ellipsoid: EllipsoidConfig::default(),
            homogeneity_sigma: 5.0,
            homogeneity_field_floor_pct: 0.2,
            homogeneity_dip_floor_deg: 0.2,
            homogeneity_min_dip_poses: 8,
            disagreement_deg: 1.0,
            disagreement_sigma: 3.0,
            mag_floor_ut: 0.01,
            acc_floor: 0.001,
            gyro_floor_dps: 0.02,
            centred_gain_sd: (0.03 / SQRT_3, 0.02 / SQRT_3),
            max_uncertainty_deg: 5.0,
            gyro_polar_max_cond: 1e4,
            min_gyro_pairs: 10,
            pass: PassMarks::default(),
            limits: HealthLimits::default(),
            outliers: OutlierRule::default(),
            alignment: AlignmentConfig::default(),
            moved: MovedConfig::default(),
            units: UnitsConfig::default(),
        }
    }
}

/// MotionCal's pass marks (PJRC MotionCal, its calibration quality display):
/// gaps < 15 of 100 regions, field variance < 4.5 %, wobble < 4 %, fit
/// error < 5 %.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PassMarks {
    /// Empty regions of 100, fewer passes.
    pub gaps: u32,
    /// %.
    pub field_spread_pct: f64,
    /// %.
    pub wobble_pct: f64,
    /// %.
    pub fit_error_pct: f64,
}

impl Default for PassMarks {
    fn default() -> Self {
        PassMarks { gaps: 15, field_spread_pct: 4.5, wobble_pct: 4.0, fit_error_pct: 5.0 }
    }
}

/// Lengths no healthy reading reaches: 200 µT (the Earth's field is at most
/// about 66 µT, IGRF), 4 g at rest, 2000 deg/s (the widest MEMS range).
/// The engine's live status and the analysis both use these.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HealthLimits {
    /// µT.
    pub mag_ut: f64,
    /// m/s².
    pub acc: f64,
    /// deg/s.
    pub gyro_dps: f64,
}

impl Default for HealthLimits {
    fn default() -> Self {
        HealthLimits { mag_ut: 200.0, acc: 4.0 * crate::STANDARD_GRAVITY, gyro_dps: 2000.0 }
    }
}

impl HealthLimits {
    /// Magnetometer, accelerometer, gyroscope.
    pub fn as_array(&self) -> [f64; 3] {
        [self.mag_ut, self.acc, self.gyro_dps]
    }
}

/// The `outliers` warning: raised when at least `min_count` points and at
/// least `min_fraction` of them lie beyond
/// [`EllipsoidConfig::outlier_sigma`] single-sample standard deviations.
/// Under Gaussian noise the chance of one point beyond 5σ is 6e-7, so five
/// of them mean a disturbance (a magnet, a tool), not noise; a single
/// glitch sample is left out of the fit without a warning.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OutlierRule {
    pub min_count: usize,
    pub min_fraction: f64,
}

impl Default for OutlierRule {
    fn default() -> Self {
        OutlierRule { min_count: 5, min_fraction: 0.002 }
    }
}

/// The magnetometer-to-accelerometer alignment (alignment.rs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AlignmentConfig {
    /// Fewest poses with both a calibrated field and gravity (4 unknowns:
    /// three angles and the dip).
    pub min_poses: usize,
    /// An alignment less certain than this is reported but not applied
    /// (the identity is then the better guess), degrees.
    pub max_applied_uncertainty_deg: f64,
    /// Within this of a signed permutation other than the identity, the
    /// alignment is an axis convention (`axis_convention`), degrees.
    pub convention_within_deg: f64,
    /// Floor of the residual per pose used for the uncertainty, radians
    /// (noise-free data must not look infinitely certain).
    pub residual_floor_rad: f64,
    /// Gauss–Newton iterations from each starting permutation.
    pub iterations: usize,
    /// The poses' residual has only n − 4 degrees of freedom (2 at six
    /// poses), and an uncertainty scaled by its scatter is then as unsure
    /// as that scatter (Student's t): it is widened so that this many of it
    /// cover the error as often as this many σ of a normal do (3: 99.73 %,
    /// how `sensor_disagreement` and the sweep judge). At six poses that is
    /// a factor of 6.4, at eight 2.2, at thirteen 1.4.
    pub small_sample_sigma: f64,
    /// Fewest windows of the gyroscope's turn constraint that take part
    /// (each 200 ms of turning faster than the motion rate threshold).
    pub min_turn_windows: u64,
    /// The turn constraint takes part only while the gyroscope's rate over
    /// the field's is within this of 1 (a gyroscope in rad/s read as deg/s
    /// is off by a factor of 57).
    pub max_rate_ratio_error: f64,
    /// Smallest uncertainty credited to the turns alone, degrees: the
    /// gyroscope's scale errors, which rodcal does not calibrate, bound what
    /// many windows can average away. In the simulator, per-axis scale
    /// errors of up to 1 % leave 0.17° RMS in the turns-alone map on
    /// noise-free data; MEMS datasheets allow ±3 % (MPU-9250: sensitivity
    /// scale factor tolerance ±3 %), hence 0.5°.
    pub turn_floor_deg: f64,
    /// The RMS turn of a magnetometer inside its IMU when no alignment is
    /// applied (none estimated, or too uncertain), degrees: the median of
    /// 1.35° measured on a public board of 30 magnetometers against its
    /// IMU, whose turns reached 2.5°. The rotations take it as the
    /// alignment's error (rotations.rs).
    pub unknown_deg: f64,
}

impl Default for AlignmentConfig {
    fn default() -> Self {
        AlignmentConfig {
            min_poses: 6,
            max_applied_uncertainty_deg: 2.0,
            convention_within_deg: 5.0,
            residual_floor_rad: 1e-4,
            iterations: 12,
            small_sample_sigma: 3.0,
            min_turn_windows: 20,
            max_rate_ratio_error: 0.1,
            turn_floor_deg: 0.5,
            unknown_deg: 1.5,
        }
    }
}

/// The `sensor_moved` test (moved.rs): a step in a sensor's rotation
/// between two poses, against one rotation for the whole session.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MovedConfig {
    /// Fewest poses on each side of the step.
    pub min_poses_each_side: usize,
    /// Smallest step reported, degrees (below it, intrinsic-calibration
    /// residuals and drifts of real sensors can look like one).
    pub min_angle_deg: f64,
    /// Smallest F statistic of the step (the drop of the weighted residual
    /// per added parameter against the residual variance of the two-mounting
    /// fit). 30 is far beyond the 99.9 % point of F(3, 30) ≈ 7.
    pub min_f: f64,
}

impl Default for MovedConfig {
    fn default() -> Self {
        MovedConfig { min_poses_each_side: 3, min_angle_deg: 0.5, min_f: 30.0 }
    }
}

/// The `units_suspect` test: magnitudes plausible in the protocol's units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UnitsConfig {
    /// Calibrated field magnitudes plausible indoors, µT: the Earth's field
    /// is 22–67 µT (IGRF), and buildings bend it by tens of percent.
    pub field_ut: [f64; 2],
    /// Magnitudes of gravity plausible at rest, m/s² (9.78–9.83 on Earth;
    /// wide for gain errors).
    pub gravity: [f64; 2],
}

impl Default for UnitsConfig {
    fn default() -> Self {
        UnitsConfig { field_ut: [12.0, 150.0], gravity: [7.0, 13.0] }
    }
}

//! The one error type of the core.
//!
//! May import: nothing of the crate.

use std::fmt;

/// What went wrong, with the context that names the bad input.
#[derive(Debug, Clone, PartialEq)]
pub struct Error {
    pub kind: ErrorKind,
    pub context: String,
}

/// The kinds of failure. Each says when it occurs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// Occurs when a matrix that must be inverted is singular or too badly
    /// conditioned to give meaningful numbers (e.g. `Xk Xk'` of eq. 7 when the
    /// poses span fewer than three directions).
    Singular,
    /// Occurs when there are fewer vectors or poses than the method needs.
    TooFewVectors,
    /// Occurs when two lists that must pair up one to one (the reference's
    /// and a sensor's vectors) differ in length.
    LengthMismatch,
    /// Occurs when the vectors do not span enough directions to fix the
    /// quantity asked for (all parallel, all zero, all in one plane for an
    /// ellipsoid fit, ...).
    Degenerate,
    /// Occurs when an input value is NaN or infinite.
    NotFinite,
    /// Occurs when an iterative fit or a decomposition of finite input gives
    /// no finite result (it diverged, or the SVD did not converge).
    Diverged,
    /// Occurs when a configuration value is out of its documented range.
    BadConfig,
    /// Occurs when a sensor id is outside `0..MAX_SENSORS` or has no data.
    NoSuchSensor,
    /// Occurs when a pose id does not exist.
    NoSuchPose,
    /// Occurs when the input holds no usable poses.
    NoPoses,
    /// Occurs when a pose is captured but no sensor sent the still second of
    /// samples a pose averages (nothing connected, or it went quiet).
    NoRecentData,
    /// Occurs when a pose is added to a session that already holds
    /// `engine::MAX_POSES` (500) poses.
    TooManyPoses,
    /// Occurs when a saved session or report cannot be read back.
    BadSession,
}

impl Error {
    pub fn new(kind: ErrorKind, context: impl Into<String>) -> Self {
        Error { kind, context: context.into() }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self.kind {
            ErrorKind::Singular => "singular matrix",
            ErrorKind::TooFewVectors => "too few vectors",
            ErrorKind::LengthMismatch => "vector counts differ",
            ErrorKind::Degenerate => "degenerate vectors",
            ErrorKind::NotFinite => "value not finite",
            ErrorKind::Diverged => "no finite result",
            ErrorKind::BadConfig => "bad configuration",
            ErrorKind::NoSuchSensor => "no such sensor",
            ErrorKind::NoSuchPose => "no such pose",
            ErrorKind::NoPoses => "no usable poses",
            ErrorKind::NoRecentData => "no recent data",
            ErrorKind::TooManyPoses => "too many poses",
            ErrorKind::BadSession => "bad session",
        };
        if self.context.is_empty() {
            write!(f, "{what}")
        } else {
            write!(f, "{what}: {}", self.context)
        }
    }
}

impl std::error::Error for Error {}

pub type Result<T> = std::result::Result<T, Error>;

//! The rod line protocol v1 and the other accepted input formats, parsed
//! incrementally: bytes go in in any chunks, records come out.
//!
//! See docs/protocol.md for the formats. The same bytes split at any points
//! give exactly the same records, memory stays bounded whatever the input,
//! and a bad line is counted by reason and skipped, never fatal.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::MAX_SENSORS;

/// The canonical header of the long form of protocol v1.
pub const V1_HEADER: &str = "t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz";

/// One sample of one sensor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Stream timestamp, in milliseconds. Synthesized (line index times
    /// [`ParserConfig::synth_period_ms`]) for formats that carry none.
    pub t_ms: f64,
    /// Sensor id, `0..MAX_SENSORS`.
    pub sensor: u8,
    /// Accelerometer (specific force), in m/s², sensor frame.
    pub acc: Option<[f64; 3]>,
    /// Gyroscope rate, in deg/s, sensor frame.
    pub gyro: Option<[f64; 3]>,
    /// Magnetometer, in µT, sensor frame.
    pub mag: Option<[f64; 3]>,
}

/// One row of a pose table (already averaged static poses, as the paper's Table I).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseRow {
    /// Pose number as written in the file.
    pub pose: u32,
    /// Sensor id, `0..MAX_SENSORS`.
    pub sensor: u8,
    /// Mean magnetometer vector, in µT.
    pub mag: Option<[f64; 3]>,
    /// Mean accelerometer vector, in m/s².
    pub acc: Option<[f64; 3]>,
}

/// What the parser emits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Record {
    Sample(Sample),
    PoseRow(PoseRow),
}

/// The input formats, detected from the content.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// Protocol v1, one line per sample of one sensor.
    Long,
    /// Protocol v1 wide form, one line per cycle with all sensors.
    Wide,
    /// Averaged poses, one row per pose and sensor.
    PoseTable,
    /// PJRC MotionCal `Raw:` / `Uni:` lines of one IMU (sensor 0).
    MotionCal,
}

/// Why a line was rejected. Serialized as snake_case keys of
/// `input.rejected_by_reason` in the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RejectReason {
    /// Fewer fields than the header (or the format) needs.
    TooFewFields,
    /// More fields than the header (or the format) has.
    TooManyFields,
    /// A field that should be a number is not one.
    NotANumber,
    /// A number that is NaN or infinite.
    NotFinite,
    /// A sensor id outside `0..MAX_SENSORS` or not an integer.
    SensorOutOfRange,
    /// A line with bytes that are not printable ASCII (binary, wrong baud rate).
    NotText,
    /// A line longer than [`ParserConfig::max_line_bytes`]; dropped without being kept.
    LineTooLong,
    /// A header that names no known column set.
    BadHeader,
    /// A line of another format than the one the stream started with.
    WrongFormat,
}

/// Parser settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ParserConfig {
    /// Longest line kept, in bytes; longer lines are counted as
    /// [`RejectReason::LineTooLong`] and skipped without being stored.
    pub max_line_bytes: usize,
    /// Sample period assumed for formats without timestamps (MotionCal), in ms.
    pub synth_period_ms: f64,
}

impl Default for ParserConfig {
    fn default() -> Self {
        ParserConfig { max_line_bytes: 4096, synth_period_ms: 10.0 }
    }
}

/// Counters of what the parser has seen.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ParseStats {
    /// Bytes fed.
    pub bytes: u64,
    /// Complete lines seen (including comments, headers and rejected lines).
    pub lines: u64,
    /// Comment lines (`#`) and blank lines.
    pub comment_lines: u64,
    /// Header lines accepted.
    pub header_lines: u64,
    /// Records emitted.
    pub records: u64,
    /// Samples emitted per sensor id.
    pub samples_per_sensor: [u64; MAX_SENSORS],
    /// Lines rejected, all reasons.
    pub rejected_lines: u64,
    /// Lines rejected, by reason.
    pub rejected_by_reason: BTreeMap<RejectReason, u64>,
    /// True when timestamps were synthesized (MotionCal lines carry none).
    pub timestamps_synthesized: bool,
}

//! The rod line protocol v1 and the other accepted input formats, parsed
//! incrementally: bytes go in in any chunks, records come out.
//!
//! See docs/protocol.md for the formats. The same bytes split at any points
//! give exactly the same records, memory stays bounded whatever the input,
//! and a bad line is counted by reason and skipped, never fatal.
//!
//! Detection, in short: the first line that is a valid header (its format),
//! a `Raw:`/`Uni:` line (MotionCal), or an accepted line of numbers (long
//! form, or wide form when it has 55 fields) fixes the format. Lines of
//! another format are then rejected as [`RejectReason::WrongFormat`], except
//! that a valid header line switches to the format and columns it names.
//!
//! Where each part lives:
//! - `mod.rs`: the types ([`Sample`], [`Record`], [`RejectReason`], ...) and
//!   [`Parser`], which frames the bytes into lines.
//! - `framing.rs`: one complete line: line ends, comments, text checks, and
//!   what kind of line it is.
//! - `layout.rs`: header lines and the column sets they name; format detection.
//! - `fields.rs`: the fields of a data line read under a layout, and the
//!   records they make.
//! - `motioncal.rs`: MotionCal `Raw:`/`Uni:` lines and their scales.
//! - `fast.rs`: the one-pass reader of the common data line.
//! - `number.rs`, `decimal.rs`: number fields read exactly as `str::parse::<f64>`.
//! - `write.rs`: writing a sample as a canonical line.
//!
//! It may import the crate's constants, nothing else
//! of the crate: everything downstream (poses, engine, report) imports it.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::MAX_SENSORS;

mod decimal;
mod fast;
mod fields;
mod framing;
mod layout;
mod motioncal;
mod number;
mod write;

pub use motioncal::{MOTIONCAL_ACC_LSB_PER_G, MOTIONCAL_GYRO_LSB_PER_DPS, MOTIONCAL_MAG_LSB_PER_UT};
pub use write::write_sample_line;

/// `str::parse::<f64>`'s twin that reads the numbers the fast path does not
/// take; public only for the fuzz target that checks it against std.
#[doc(hidden)]
pub use decimal::parse as decimal_parse;

use fields::Fields;
use framing::find_newline;
use layout::Layout;
use motioncal::McKind;

/// The byte (CAN, 0x18) that ends a line cut off by a break in the stream,
/// as the page records it: such a line is counted as
/// [`RejectReason::CutOff`], the same as [`Parser::break_line`] does live.
pub const CUT_MARK: u8 = 0x18;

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
    /// Accelerometer (specific force), in m/s², sensor frame. `None` when
    /// the columns in force do not name it or its three fields are empty.
    pub acc: Option<[f64; 3]>,
    /// Gyroscope rate, in deg/s, sensor frame (`None` as for `acc`). An
    /// all-zero triple is passed on as `Some([0, 0, 0])`.
    pub gyro: Option<[f64; 3]>,
    /// Magnetometer, in µT, sensor frame (`None` as for `acc`).
    pub mag: Option<[f64; 3]>,
}

/// One row of a pose table (already averaged static poses, as the paper's Table I).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseRow {
    /// Pose number as written in the file (a non-negative integer).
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
    /// A field that should be a number is not one (also: an empty field that
    /// must hold a value, a vector with only some of its three fields empty,
    /// a pose number that is not a non-negative integer).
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
    /// A line cut off by a break in the stream (the port was unplugged or
    /// closed mid-line); dropped, since its last field may be truncated.
    CutOff,
}

impl RejectReason {
    /// The reason's name as in reports (`input.rejected_by_reason` keys).
    pub fn as_str(self) -> &'static str {
        match self {
            RejectReason::TooFewFields => "too_few_fields",
            RejectReason::TooManyFields => "too_many_fields",
            RejectReason::NotANumber => "not_a_number",
            RejectReason::NotFinite => "not_finite",
            RejectReason::SensorOutOfRange => "sensor_out_of_range",
            RejectReason::NotText => "not_text",
            RejectReason::LineTooLong => "line_too_long",
            RejectReason::BadHeader => "bad_header",
            RejectReason::WrongFormat => "wrong_format",
            RejectReason::CutOff => "cut_off",
        }
    }
}

/// Parser settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ParserConfig {
    /// Longest line kept, in bytes, not counting its `\n` or `\r\n`; longer
    /// lines are counted as [`RejectReason::LineTooLong`] and skipped without
    /// being stored.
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
    /// Comment lines (`#`), blank lines, and lines ignored on purpose: in a
    /// MotionCal stream (or before any format is fixed) the firmware's other
    /// `Word:` lines (`Cal1:`, `Cal2:`, ...), and the MotionCal lines of the
    /// kind (`Raw:`/`Uni:`) not taken.
    pub comment_lines: u64,
    /// Header lines accepted.
    pub header_lines: u64,
    /// Records emitted (samples and pose rows).
    pub records: u64,
    /// Samples emitted per sensor id (pose rows not included).
    pub samples_per_sensor: [u64; MAX_SENSORS],
    /// Lines rejected, all reasons.
    pub rejected_lines: u64,
    /// Lines rejected, by reason.
    pub rejected_by_reason: BTreeMap<RejectReason, u64>,
    /// True when timestamps were synthesized (MotionCal lines carry none).
    pub timestamps_synthesized: bool,
}


// ---------------------------------------------------------------------------
// The parser.
// ---------------------------------------------------------------------------

/// A small constant the line buffer may hold beyond `max_line_bytes`: the
/// `\r` of a `\r\n` terminator.
const LINE_SLACK: usize = 1;

/// Everything but the line buffer, so that a buffered line can be handed to
/// it while it is mutated.
#[derive(Debug, Clone)]
struct State {
    synth_period_ms: f64,
    stats: ParseStats,
    format: Option<Format>,
    /// Column set in force for numeric lines (None before detection).
    layout: Option<Layout>,
    long_default: Layout,
    wide_default: Layout,
    /// The MotionCal line kind taken (the first seen).
    mc_kind: Option<McKind>,
    /// MotionCal lines of the taken kind seen so far (accepted or not): the
    /// index that synthesizes `t_ms`.
    mc_index: u64,
    /// Scratch values of [`State::fast_line`], reused from line to line
    /// (only the components a line writes are ever read back).
    scratch: Fields,
}

/// The incremental parser. Feed it bytes in chunks of any size; complete
/// records are appended to the caller's vector.
///
/// Memory is bounded: the parser holds at most
/// `cfg.max_line_bytes + 1` bytes of an unfinished line, whatever it is fed.
#[derive(Debug, Clone)]
pub struct Parser {
    max_line_bytes: usize,
    /// The start of the current line when it spans chunks (never more than
    /// `max_line_bytes + LINE_SLACK` bytes, capacity included).
    buf: Vec<u8>,
    /// True while skipping the rest of a line found too long.
    discarding: bool,
    st: State,
}

impl Default for Parser {
    fn default() -> Self {
        Parser::new(ParserConfig::default())
    }
}

impl Parser {
    /// A parser at the start of a stream.
    pub fn new(cfg: ParserConfig) -> Parser {
        Parser {
            max_line_bytes: cfg.max_line_bytes,
            buf: Vec::new(),
            discarding: false,
            st: State {
                synth_period_ms: cfg.synth_period_ms,
                stats: ParseStats::default(),
                format: None,
                layout: None,
                long_default: Layout::long_default(),
                wide_default: Layout::wide_default(),
                mc_kind: None,
                mc_index: 0,
                scratch: Fields::new(),
            },
        }
    }

    /// Feed any chunk of bytes; records of the lines it completes are
    /// appended to `out`.
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<Record>) {
        self.st.stats.bytes = self.st.stats.bytes.saturating_add(bytes.len() as u64);
        let cap = self.max_line_bytes.saturating_add(LINE_SLACK);
        let mut rest = bytes;

        // Finish the line begun in an earlier chunk, if any.
        if self.discarding || !self.buf.is_empty() {
            match find_newline(rest) {
                None => {
                    if !self.discarding {
                        if self.buf.len().saturating_add(rest.len()) > cap {
                            self.start_discarding();
                        } else {
                            self.buffer(rest, cap);
                        }
                    }
                    return;
                }
                Some(nl) => {
                    let head = &rest[..nl];
                    rest = &rest[nl + 1..];
                    if self.discarding {
                        self.discarding = false;
                        self.st.too_long_line();
                    } else if self.buf.len().saturating_add(head.len()) > cap {
                        self.buf.clear();
                        self.st.too_long_line();
                    } else {
                        self.buffer(head, cap);
                        self.st.line(&self.buf, self.max_line_bytes, out);
                        self.buf.clear();
                    }
                }
            }
        }

        // Whole lines straight from the chunk, without copying: the common
        // well-formed data line in one pass, anything else line by line.
        loop {
            if let Some(n) = self.st.fast_line(rest, self.max_line_bytes, out) {
                rest = &rest[n..];
                continue;
            }
            let Some(nl) = find_newline(rest) else { break };
            self.st.line(&rest[..nl], self.max_line_bytes, out);
            rest = &rest[nl + 1..];
        }

        // Keep the unfinished tail.
        if !rest.is_empty() {
            if rest.len() > cap {
                self.start_discarding();
            } else {
                self.buffer(rest, cap);
            }
        }
    }

    /// End of input: a last line without a newline is parsed. The parser may
    /// then be fed again; the next byte starts a new line (format, header and
    /// counters carry over).
    pub fn finish(&mut self, out: &mut Vec<Record>) {
        if self.discarding {
            self.discarding = false;
            self.st.too_long_line();
        } else if !self.buf.is_empty() {
            self.st.line(&self.buf, self.max_line_bytes, out);
            self.buf.clear();
        }
    }

    /// A break in the stream (a port closed or unplugged): a partial line
    /// is dropped and counted as [`RejectReason::CutOff`], never parsed,
    /// since a cut number still looks like a number. Returns whether there
    /// was one.
    pub fn break_line(&mut self) -> bool {
        if self.discarding {
            self.discarding = false;
            self.st.too_long_line();
            return true;
        }
        if self.buf.is_empty() {
            return false;
        }
        self.buf.clear();
        self.st.stats.lines += 1;
        self.st.reject(RejectReason::CutOff);
        true
    }

    /// What the parser has seen so far.
    pub fn stats(&self) -> &ParseStats {
        &self.st.stats
    }

    /// The period of the synthesized timestamps, ms.
    pub fn synth_period_ms(&self) -> f64 {
        self.st.synth_period_ms
    }

    /// Stamps the lines to come without times `index × period_ms` (the
    /// index counts from the stream's first such line, so the lines already
    /// stamped keep theirs: see `engine::timing`).
    pub fn set_synth_period_ms(&mut self, period_ms: f64) {
        self.st.synth_period_ms = period_ms;
    }

    /// The format in force, once detected (see docs/protocol.md).
    pub fn format(&self) -> Option<Format> {
        self.st.format
    }

    /// Capacity of the internal line buffer, in bytes; for tests of the
    /// memory bound (it never exceeds `max_line_bytes + 1`).
    #[doc(hidden)]
    pub fn buffer_capacity(&self) -> usize {
        self.buf.capacity()
    }

    fn start_discarding(&mut self) {
        self.discarding = true;
        self.buf.clear();
    }

    /// Appends to the line buffer, never growing its capacity past `cap`
    /// (the caller checked that the bytes fit).
    fn buffer(&mut self, bytes: &[u8], cap: usize) {
        let need = self.buf.len().saturating_add(bytes.len());
        if need > self.buf.capacity() {
            let grown = self.buf.capacity().saturating_mul(2).max(need).max(64).min(cap);
            self.buf.reserve_exact(grown.saturating_sub(self.buf.len()));
        }
        self.buf.extend_from_slice(bytes);
    }
}


#[cfg(test)]
pub(crate) mod tests;
#[cfg(all(test, not(target_arch = "wasm32")))]
mod proptests;

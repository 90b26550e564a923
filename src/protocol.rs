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

use serde::{Deserialize, Serialize};
use crate::sorted_map::SortedMap;

use crate::MAX_SENSORS;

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
    pub rejected_by_reason: SortedMap<RejectReason, u64>,
    /// True when timestamps were synthesized (MotionCal lines carry none).
    pub timestamps_synthesized: bool,
}

// ---------------------------------------------------------------------------
// The parser.
// ---------------------------------------------------------------------------

/// A small constant the line buffer may hold beyond `max_line_bytes`: the
/// `\r` of a `\r\n` terminator.
const LINE_SLACK: usize = 1;

/// MotionCal `Raw:` accelerometer scale, LSB per g.
const MC_RAW_ACC_LSB_PER_G: f64 = 8192.0;
/// Standard gravity, m/s² per g, used to convert `Raw:` accelerometer counts.
use crate::STANDARD_GRAVITY;
/// MotionCal `Raw:` gyroscope scale, LSB per deg/s.
const MC_RAW_GYRO_LSB_PER_DPS: f64 = 16.0;
/// MotionCal `Raw:` magnetometer scale, LSB per µT.
const MC_RAW_MAG_LSB_PER_UT: f64 = 10.0;

/// Fields of a headerless wide line: `t_ms` and 9 values for each sensor.
const WIDE_DEFAULT_FIELDS: usize = 1 + 9 * MAX_SENSORS;

/// What one column of a layout holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Col {
    /// An unknown column, skipped without being looked at.
    Ignore,
    /// `t_ms`.
    Time,
    /// `sensor`.
    Sensor,
    /// `pose`.
    Pose,
    /// One vector component: `slot` is the sensor id in the wide form and 0
    /// otherwise; `comp` is `3 * kind + axis` with kind 0 acc, 1 gyro, 2 mag.
    Comp { slot: u8, comp: u8 },
}

const KIND_ACC: usize = 0;
const KIND_GYRO: usize = 1;
const KIND_MAG: usize = 2;

/// A column set: what each field of a line is.
#[derive(Debug, Clone, PartialEq)]
struct Layout {
    format: Format,
    cols: Vec<Col>,
    /// Per slot, which of the 9 components the header names (always whole
    /// triples, checked when the header was read).
    slot_mask: [u16; MAX_SENSORS],
}

impl Layout {
    fn long_default() -> Layout {
        let mut cols = vec![Col::Time, Col::Sensor];
        cols.extend((0..9).map(|comp| Col::Comp { slot: 0, comp }));
        let mut slot_mask = [0u16; MAX_SENSORS];
        slot_mask[0] = 0x1ff;
        Layout { format: Format::Long, cols, slot_mask }
    }

    fn wide_default() -> Layout {
        let mut cols = vec![Col::Time];
        let mut slot_mask = [0u16; MAX_SENSORS];
        for (slot, mask) in slot_mask.iter_mut().enumerate() {
            // `slot < MAX_SENSORS = 6`, fits u8.
            let slot = slot as u8;
            cols.extend((0..9).map(|comp| Col::Comp { slot, comp }));
            *mask = 0x1ff;
        }
        Layout { format: Format::Wide, cols, slot_mask }
    }
}

/// The two kinds of MotionCal lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum McKind {
    Raw,
    Uni,
}

/// How a (non-comment, text) line is to be read.
enum LineClass<'a> {
    /// `Raw:` / `Uni:` and the bytes after the colon.
    MotionCal(McKind, &'a [u8]),
    /// Another `Word:` line (firmware chatter such as `Cal1:`).
    Chatter,
    /// A line whose first non-empty field is a word, not a number.
    Header,
    /// Anything else: a line of numbers.
    Data,
}

/// The values of one data line, before they become records.
#[derive(Debug, Clone)]
struct Fields {
    t_ms: f64,
    sensor: u8,
    pose: u32,
    vals: [[f64; 9]; MAX_SENSORS],
    /// Per slot, the components whose field was empty.
    empty: [u16; MAX_SENSORS],
}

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

/// Position of the first `\n`.
#[inline]
fn find_newline(bytes: &[u8]) -> Option<usize> {
    // Look at 16 bytes at a time with a branch-free test the compiler
    // vectorizes, then find the exact position in the block that has one.
    const BLOCK: usize = 16;
    let mut base = 0;
    let mut blocks = bytes.chunks_exact(BLOCK);
    for block in &mut blocks {
        if block.iter().fold(false, |acc, &b| acc | (b == b'\n')) {
            return block.iter().position(|&b| b == b'\n').map(|i| base + i);
        }
        base += BLOCK;
    }
    blocks.remainder().iter().position(|&b| b == b'\n').map(|i| base + i)
}

#[inline]
fn is_blank(b: u8) -> bool {
    b == b' ' || b == b'\t'
}

#[inline]
fn trim(mut s: &[u8]) -> &[u8] {
    while let [first, rest @ ..] = s {
        if is_blank(*first) {
            s = rest;
        } else {
            break;
        }
    }
    while let [rest @ .., last] = s {
        if is_blank(*last) {
            s = rest;
        } else {
            break;
        }
    }
    s
}

/// Printable ASCII or tab.
#[inline]
fn is_text(line: &[u8]) -> bool {
    line.iter().fold(true, |acc, &b| acc & ((0x20..0x7f).contains(&b) | (b == b'\t')))
}

/// The field separator of a line: `,`, or tab for a line without any comma
/// that has a tab.
#[inline]
fn separator(line: &[u8]) -> u8 {
    if !line.contains(&b',') && line.contains(&b'\t') {
        b'\t'
    } else {
        b','
    }
}

#[inline]
fn count_fields(line: &[u8], sep: u8) -> usize {
    1 + line.iter().filter(|&&b| b == sep).count()
}

impl State {
    fn reject(&mut self, reason: RejectReason) {
        self.stats.rejected_lines += 1;
        *self.stats.rejected_by_reason.or_insert(reason, 0) += 1;
    }

    fn too_long_line(&mut self) {
        self.stats.lines += 1;
        self.reject(RejectReason::LineTooLong);
    }

    /// One complete line, without its `\n`.
    fn line(&mut self, raw: &[u8], max_line_bytes: usize, out: &mut Vec<Record>) {
        let first = self.stats.lines == 0;
        self.stats.lines += 1;
        let mut line = match raw {
            [rest @ .., b'\r'] => rest,
            _ => raw,
        };
        if line.len() > max_line_bytes {
            self.reject(RejectReason::LineTooLong);
            return;
        }
        // CAN (0x18) at the end marks a line cut off by a break in the stream
        // (the page writes it into its recordings where a port went away).
        if line.last() == Some(&CUT_MARK) {
            self.reject(RejectReason::CutOff);
            return;
        }
        if first {
            if let [0xef, 0xbb, 0xbf, rest @ ..] = line {
                line = rest; // UTF-8 byte order mark of the first line
            }
        }
        let start = line.iter().position(|&b| !is_blank(b));
        let Some(start) = start else {
            self.stats.comment_lines += 1; // blank
            return;
        };
        if line[start] == b'#' {
            self.stats.comment_lines += 1;
            return;
        }
        if !is_text(line) {
            self.reject(RejectReason::NotText);
            return;
        }
        let sep = separator(line);
        match classify(line, start, sep) {
            LineClass::MotionCal(kind, rest) => self.motioncal(kind, rest, out),
            LineClass::Chatter => match self.format {
                None | Some(Format::MotionCal) => self.stats.comment_lines += 1,
                Some(_) => self.reject(RejectReason::WrongFormat),
            },
            LineClass::Header => match parse_header(line, sep) {
                Some(layout) => {
                    self.stats.header_lines += 1;
                    self.format = Some(layout.format);
                    self.layout = Some(layout);
                }
                None => self.reject(RejectReason::BadHeader),
            },
            LineClass::Data => self.data(line, sep, out),
        }
    }

    fn data(&mut self, line: &[u8], sep: u8, out: &mut Vec<Record>) {
        let nf = count_fields(line, sep);
        let (layout, detecting) = match (self.format, &self.layout) {
            (Some(Format::MotionCal), _) => {
                self.reject(RejectReason::WrongFormat);
                return;
            }
            (Some(_), Some(layout)) => (layout, false),
            _ if nf == WIDE_DEFAULT_FIELDS => (&self.wide_default, true),
            _ => (&self.long_default, true),
        };
        match parse_fields(layout, line, sep, nf) {
            Ok(fields) => {
                emit(layout, &fields, out, &mut self.stats);
                if detecting {
                    self.format = Some(layout.format);
                    self.layout = Some(layout.clone());
                }
            }
            Err(reason) => self.reject(reason),
        }
    }

    fn motioncal(&mut self, kind: McKind, rest: &[u8], out: &mut Vec<Record>) {
        match self.format {
            None | Some(Format::MotionCal) => {}
            Some(_) => {
                self.reject(RejectReason::WrongFormat);
                return;
            }
        }
        self.format = Some(Format::MotionCal);
        let taken = *self.mc_kind.get_or_insert(kind);
        if taken != kind {
            // The same reading in the other kind of line: ignored.
            self.stats.comment_lines += 1;
            return;
        }
        let index = self.mc_index;
        self.mc_index += 1;
        let nf = count_fields(rest, b',');
        if nf < 9 {
            self.reject(RejectReason::TooFewFields);
            return;
        }
        if nf > 9 {
            self.reject(RejectReason::TooManyFields);
            return;
        }
        let mut v = [0.0f64; 9];
        for (slot, field) in v.iter_mut().zip(rest.split(|&b| b == b',')) {
            match number(field) {
                Ok(x) => *slot = x,
                Err(reason) => {
                    self.reject(reason);
                    return;
                }
            }
        }
        let (acc, gyro, mag) = match kind {
            McKind::Raw => (
                [v[0], v[1], v[2]].map(|x| x / MC_RAW_ACC_LSB_PER_G * STANDARD_GRAVITY),
                [v[3], v[4], v[5]].map(|x| x / MC_RAW_GYRO_LSB_PER_DPS),
                [v[6], v[7], v[8]].map(|x| x / MC_RAW_MAG_LSB_PER_UT),
            ),
            // Adafruit unified units: m/s², rad/s, µT.
            McKind::Uni => ([v[0], v[1], v[2]], [v[3], v[4], v[5]].map(f64::to_degrees), [v[6], v[7], v[8]]),
        };
        // A huge raw count converted may still overflow to infinity.
        if !acc.iter().chain(&gyro).chain(&mag).all(|x| x.is_finite()) {
            self.reject(RejectReason::NotFinite);
            return;
        }
        self.stats.timestamps_synthesized = true;
        let sample = Sample {
            t_ms: index as f64 * self.synth_period_ms,
            sensor: 0,
            acc: Some(acc),
            gyro: Some(gyro),
            mag: Some(mag),
        };
        push_sample(sample, out, &mut self.stats);
    }
}

fn push_sample(s: Sample, out: &mut Vec<Record>, stats: &mut ParseStats) {
    if let Some(n) = stats.samples_per_sensor.get_mut(usize::from(s.sensor)) {
        *n += 1;
    }
    stats.records += 1;
    out.push(Record::Sample(s));
}

/// Tells headers, MotionCal lines, chatter and data apart. `start` is the
/// first non-blank byte.
fn classify(line: &[u8], start: usize, sep: u8) -> LineClass<'_> {
    let first = line[start];
    if first.is_ascii_digit() || matches!(first, b'-' | b'+' | b'.') {
        return LineClass::Data; // the common case, decided at once
    }
    if first.is_ascii_alphabetic() {
        // `Word:` prefix (letters, digits, spaces, `_`, `-`) before any separator.
        let body = &line[start..];
        let end = body
            .iter()
            .position(|&b| !(b.is_ascii_alphanumeric() || matches!(b, b' ' | b'_' | b'-')))
            .unwrap_or(body.len());
        if body.get(end) == Some(&b':') {
            return match &body[..end] {
                b"Raw" => LineClass::MotionCal(McKind::Raw, &body[end + 1..]),
                b"Uni" => LineClass::MotionCal(McKind::Uni, &body[end + 1..]),
                _ => LineClass::Chatter,
            };
        }
    }
    // The first non-empty field: a word (that is not a number such as `nan`
    // or `inf`) makes a header.
    let field = line.split(|&b| b == sep).map(trim).find(|f| !f.is_empty());
    match field {
        Some(f) if f[0].is_ascii_alphabetic() && parse_f64(f).is_none() => LineClass::Header,
        _ => LineClass::Data,
    }
}

/// Reads a header line; None when it names no known column set.
fn parse_header(line: &[u8], sep: u8) -> Option<Layout> {
    #[derive(Clone, Copy, PartialEq)]
    enum Name {
        Unknown,
        Time,
        Sensor,
        Pose,
        /// kind * 3 + axis, and the sensor suffix for the wide form.
        Comp(u8, Option<u32>),
    }
    fn name(f: &[u8]) -> Name {
        let lower = |i: usize| f.get(i).map(u8::to_ascii_lowercase);
        if f.eq_ignore_ascii_case(b"t_ms") {
            return Name::Time;
        }
        if f.eq_ignore_ascii_case(b"sensor") {
            return Name::Sensor;
        }
        if f.eq_ignore_ascii_case(b"pose") {
            return Name::Pose;
        }
        let kind = match lower(0) {
            Some(b'a') => 0,
            Some(b'g') => 1,
            Some(b'm') => 2,
            _ => return Name::Unknown,
        };
        let axis = match lower(1) {
            Some(b'x') => 0,
            Some(b'y') => 1,
            Some(b'z') => 2,
            _ => return Name::Unknown,
        };
        let comp = kind * 3 + axis;
        let digits = &f[2..];
        if digits.is_empty() {
            return Name::Comp(comp, None);
        }
        if digits.len() > 3 || !digits.iter().all(u8::is_ascii_digit) {
            return Name::Unknown;
        }
        let n = digits.iter().fold(0u32, |n, &d| n * 10 + u32::from(d - b'0'));
        Name::Comp(comp, Some(n))
    }

    let names: Vec<Name> = line.split(|&b| b == sep).map(|f| name(trim(f))).collect();
    let has = |n: &Name| names.iter().filter(|x| *x == n).count();
    let (n_time, n_sensor, n_pose) = (has(&Name::Time), has(&Name::Sensor), has(&Name::Pose));
    if n_time > 1 || n_sensor > 1 || n_pose > 1 {
        return None;
    }
    let format = if n_pose == 1 {
        if n_sensor != 1 {
            return None;
        }
        Format::PoseTable
    } else if n_sensor == 1 {
        if n_time != 1 {
            return None;
        }
        Format::Long
    } else if n_time == 1 {
        Format::Wide
    } else {
        return None;
    };

    let mut cols = Vec::with_capacity(names.len());
    let mut slot_mask = [0u16; MAX_SENSORS];
    for n in &names {
        let col = match (*n, format) {
            (Name::Time, Format::PoseTable) => Col::Ignore,
            (Name::Time, _) => Col::Time,
            (Name::Sensor, _) => Col::Sensor,
            (Name::Pose, _) => Col::Pose,
            // Pose rows have no gyroscope.
            (Name::Comp(c, None), Format::PoseTable) if usize::from(c) / 3 == KIND_GYRO => Col::Ignore,
            (Name::Comp(c, None), Format::Long | Format::PoseTable) => Col::Comp { slot: 0, comp: c },
            (Name::Comp(c, Some(s)), Format::Wide) => {
                let slot = usize::try_from(s).ok().filter(|&s| s < MAX_SENSORS)?;
                // slot < MAX_SENSORS = 6, fits u8.
                Col::Comp { slot: slot as u8, comp: c }
            }
            _ => Col::Ignore,
        };
        if let Col::Comp { slot, comp } = col {
            let bit = 1u16 << comp;
            let mask = &mut slot_mask[usize::from(slot)];
            if *mask & bit != 0 {
                return None; // the same component twice
            }
            *mask |= bit;
        }
        cols.push(col);
    }
    // Whole triples only, and at least one.
    for mask in slot_mask {
        for kind in [KIND_ACC, KIND_GYRO, KIND_MAG] {
            let bits = (mask >> (3 * kind)) & 7;
            if bits != 0 && bits != 7 {
                return None;
            }
        }
    }
    if slot_mask.iter().all(|&m| m == 0) {
        return None;
    }
    Some(Layout { format, cols, slot_mask })
}

/// Reads the fields of a numeric line under `layout`.
fn parse_fields(layout: &Layout, line: &[u8], sep: u8, nf: usize) -> Result<Fields, RejectReason> {
    if nf < layout.cols.len() {
        return Err(RejectReason::TooFewFields);
    }
    if nf > layout.cols.len() {
        return Err(RejectReason::TooManyFields);
    }
    let mut f = Fields::new();
    for (col, field) in layout.cols.iter().zip(line.split(|&b| b == sep)) {
        match *col {
            Col::Ignore => {}
            Col::Time => f.t_ms = number(field)?,
            Col::Sensor => f.sensor = sensor_id(number(field)?).ok_or(RejectReason::SensorOutOfRange)?,
            Col::Pose => f.pose = pose_number(number(field)?).ok_or(RejectReason::NotANumber)?,
            Col::Comp { slot, comp } => {
                let slot = usize::from(slot);
                let comp = usize::from(comp);
                let t = trim(field);
                if t.is_empty() {
                    f.empty[slot] |= 1 << comp;
                } else {
                    f.vals[slot][comp] = finite(t)?;
                }
            }
        }
    }
    if !vectors_whole(layout, &f.empty) {
        return Err(RejectReason::NotANumber);
    }
    Ok(f)
}

impl Fields {
    fn new() -> Fields {
        Fields { t_ms: 0.0, sensor: 0, pose: 0, vals: [[0.0; 9]; MAX_SENSORS], empty: [0; MAX_SENSORS] }
    }
}

/// The largest digit string of the exact fast path, 2^53.
const FAST_MANTISSA_MAX: u64 = 1 << 53;

/// One number field of [`State::fast_line`], from `bytes[i]` to its end (the
/// first byte that cannot be part of a number): the index of that end and
/// the value, `Some` when the field is a plain decimal the exact fast path
/// of [`parse_f64_fast`] takes, with the very same result. `None` for an
/// empty field or any other form (exponent, sign other than one leading
/// `-`, no integer digit, too many digits, ...), which the caller reads with
/// [`parse_f64`].
#[inline(always)]
fn scan_number(bytes: &[u8], mut i: usize) -> (usize, Option<f64>) {
    let neg = bytes.get(i) == Some(&b'-');
    if neg {
        i += 1;
    }
    let mut mantissa: u64 = 0;
    // Integer digits, then fraction digits.
    let int_start = i;
    i = scan_digits(bytes, i, &mut mantissa);
    let int_digits = i - int_start;
    let mut decimals = 0;
    if bytes.get(i) == Some(&b'.') {
        let frac_start = i + 1;
        i = scan_digits(bytes, frac_start, &mut mantissa);
        decimals = i - frac_start;
    }
    // At most 19 digits: the digit string did not wrap around.
    let exact = int_digits > 0 && int_digits + decimals <= 19 && mantissa <= FAST_MANTISSA_MAX;
    match POW10.get(decimals) {
        Some(pow) if exact => {
            let x = mantissa as f64 / pow;
            (i, Some(if neg { -x } else { x }))
        }
        _ => (i, None),
    }
}

/// The decimal digits from `bytes[i]` on, appended to `mantissa` (wrapping:
/// the caller counts the digits); the index of the first byte that is not one.
#[inline(always)]
fn scan_digits(bytes: &[u8], mut i: usize, mantissa: &mut u64) -> usize {
    while let Some(&b) = bytes.get(i) {
        let d = b.wrapping_sub(b'0');
        if d >= 10 {
            break;
        }
        *mantissa = mantissa.wrapping_mul(10).wrapping_add(u64::from(d));
        i += 1;
    }
    i
}

/// Whether a byte may be part of a number field of [`State::fast_line`]
/// beyond what [`scan_number`] reads: the rest of an exponent or sign form,
/// handed to [`parse_f64`]. Letters other than `e`/`E` (`nan`, `inf`) and
/// blanks are not: such lines take the general path.
#[inline]
fn is_number_byte(b: u8) -> bool {
    b.is_ascii_digit() || matches!(b, b'.' | b'-' | b'+' | b'e' | b'E')
}

impl State {
    /// The common case in one pass: a complete data line at the start of
    /// `bytes` (up to its `\n`) in the format and columns in force, made only
    /// of number fields separated by `,`, that the general path
    /// ([`State::line`]) would accept. Its records are emitted and the bytes
    /// it took (with its `\n`) returned. `None`, having changed nothing, for
    /// any other line (a comment, a header, blanks, a tab, a bad or missing
    /// field, an unfinished line, ...): the general path then reads it, so
    /// the results are the same whichever path takes a line.
    ///
    /// Why it agrees with [`State::line`] on the lines it takes: such a line
    /// is not blank, not a comment, printable ASCII, has no tab (so `,` is the
    /// separator), starts with a digit, `-`, `+` or `.` (so it is data), has
    /// exactly the layout's number of fields, and every field is read by
    /// [`parse_f64`] (or its exact fast path, the same value) and checked as
    /// [`parse_fields`] checks it.
    #[inline]
    fn fast_line(&mut self, bytes: &[u8], max_line_bytes: usize, out: &mut Vec<Record>) -> Option<usize> {
        let layout = match (self.format, &self.layout) {
            (Some(Format::MotionCal), _) | (None, _) | (_, None) => return None,
            (Some(_), Some(layout)) => layout,
        };
        // The first line may start with a byte order mark: general path.
        if self.stats.lines == 0 {
            return None;
        }
        let first = *bytes.first()?;
        if !(first.is_ascii_digit() || matches!(first, b'-' | b'+' | b'.')) {
            return None;
        }
        let f = &mut self.scratch;
        f.t_ms = 0.0;
        f.sensor = 0;
        f.pose = 0;
        f.empty = [0; MAX_SENSORS];
        let last = layout.cols.len().checked_sub(1)?;
        let mut i = 0;
        for (c, col) in layout.cols.iter().enumerate() {
            let start = i;
            let (end, fast) = scan_number(bytes, i);
            i = end;
            let mut x = fast;
            if x.is_none() || bytes.get(i).is_some_and(|&b| is_number_byte(b)) {
                // Some other form of number (or not a number): the whole
                // field, read as the general path reads it.
                while bytes.get(i).is_some_and(|&b| is_number_byte(b)) {
                    i += 1;
                }
                let field = &bytes[start..i];
                x = if field.is_empty() { None } else { Some(parse_f64(field)?) };
            }
            // The field's end: `,` before the last field, the end of the line after it.
            match bytes.get(i) {
                Some(b',') if c < last => i += 1,
                Some(b'\n' | b'\r') if c == last => {}
                _ => return None,
            }
            match *col {
                Col::Ignore => {}
                Col::Time => f.t_ms = x.filter(|x| x.is_finite())?,
                Col::Sensor => f.sensor = sensor_id(x?)?,
                Col::Pose => f.pose = pose_number(x?)?,
                Col::Comp { slot, comp } => {
                    let slot = usize::from(slot);
                    match x {
                        None => f.empty[slot] |= 1 << comp,
                        Some(x) if x.is_finite() => f.vals[slot][usize::from(comp)] = x,
                        Some(_) => return None,
                    }
                }
            }
        }
        // The line's end: `\n` or `\r\n`, within the length limit.
        let len = i;
        match bytes.get(i) {
            Some(b'\n') => i += 1,
            Some(b'\r') if bytes.get(i + 1) == Some(&b'\n') => i += 2,
            _ => return None,
        }
        if len > max_line_bytes {
            return None;
        }
        if !vectors_whole(layout, &f.empty) {
            return None;
        }
        self.stats.lines += 1;
        emit(layout, f, out, &mut self.stats);
        Some(i)
    }
}

/// A sensor id field's value as the id: integral and in `0..MAX_SENSORS`
/// (integral tested without a call to `trunc`).
#[inline]
fn sensor_id(x: f64) -> Option<u8> {
    ((0.0..MAX_SENSORS as f64).contains(&x) && f64::from(x as u8) == x).then_some(x as u8)
}

/// A pose field's value as the pose number: integral and in `0..=u32::MAX`.
#[inline]
fn pose_number(x: f64) -> Option<u32> {
    (x.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&x)).then_some(x as u32)
}

/// Whether each vector of the layout is all there or all empty (`empty`:
/// the empty components of each slot, as [`Fields::empty`]).
#[inline]
fn vectors_whole(layout: &Layout, empty: &[u16; MAX_SENSORS]) -> bool {
    layout.slot_mask.iter().zip(empty).all(|(mask, empty)| {
        [KIND_ACC, KIND_GYRO, KIND_MAG].into_iter().all(|kind| {
            let e = (empty >> (3 * kind)) & 7;
            (mask >> (3 * kind)) & 7 != 7 || e == 0 || e == 7
        })
    })
}

/// The records of a line read by [`parse_fields`].
fn emit(layout: &Layout, f: &Fields, out: &mut Vec<Record>, stats: &mut ParseStats) {
    let vec3 = |slot: usize, kind: usize| -> Option<[f64; 3]> {
        let header = (layout.slot_mask[slot] >> (3 * kind)) & 7;
        let empty = (f.empty[slot] >> (3 * kind)) & 7;
        if header == 7 && empty == 0 {
            let v = &f.vals[slot];
            Some([v[3 * kind], v[3 * kind + 1], v[3 * kind + 2]])
        } else {
            None
        }
    };
    match layout.format {
        Format::Long | Format::MotionCal => push_sample(
            Sample {
                t_ms: f.t_ms,
                sensor: f.sensor,
                acc: vec3(0, KIND_ACC),
                gyro: vec3(0, KIND_GYRO),
                mag: vec3(0, KIND_MAG),
            },
            out,
            stats,
        ),
        Format::Wide => {
            for (slot, &mask) in layout.slot_mask.iter().enumerate() {
                if mask != 0 {
                    let sample = Sample {
                        t_ms: f.t_ms,
                        sensor: slot as u8, // < MAX_SENSORS
                        acc: vec3(slot, KIND_ACC),
                        gyro: vec3(slot, KIND_GYRO),
                        mag: vec3(slot, KIND_MAG),
                    };
                    push_sample(sample, out, stats);
                }
            }
        }
        Format::PoseTable => {
            stats.records += 1;
            out.push(Record::PoseRow(PoseRow {
                pose: f.pose,
                sensor: f.sensor,
                mag: vec3(0, KIND_MAG),
                acc: vec3(0, KIND_ACC),
            }));
        }
    }
}

/// A field that must hold a finite number.
#[inline]
fn number(field: &[u8]) -> Result<f64, RejectReason> {
    finite(trim(field))
}

#[inline]
fn finite(t: &[u8]) -> Result<f64, RejectReason> {
    match parse_f64(t) {
        None => Err(RejectReason::NotANumber),
        Some(x) if !x.is_finite() => Err(RejectReason::NotFinite),
        Some(x) => Ok(x),
    }
}

/// Exact powers of ten up to 10^22, the largest exactly representable.
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// Parses an (already trimmed, ASCII) number exactly as `str::parse::<f64>`
/// does. Plain decimals `[+-]digits[.digits]` with at most 19 digits whose
/// digit string is below 2^53 and with at most 22 decimals take a fast path:
/// both the digit string and the power of ten are exact in an f64, so one
/// IEEE division gives the correctly rounded value, as `str::parse` does.
/// Everything else goes to [`crate::decimal::parse`], which agrees with
/// `str::parse` bit for bit.
#[inline]
fn parse_f64(s: &[u8]) -> Option<f64> {
    if let Some(x) = parse_f64_fast(s) {
        return Some(x);
    }
    crate::decimal::parse(s)
}

#[inline]
fn parse_f64_fast(s: &[u8]) -> Option<f64> {
    let (neg, body) = match s {
        [b'-', rest @ ..] => (true, rest),
        [b'+', rest @ ..] => (false, rest),
        _ => (false, s),
    };
    let mut mantissa: u64 = 0;
    let mut digits = 0usize;
    let mut int_digits = 0usize;
    let mut decimals = 0usize;
    let mut seen_point = false;
    for &b in body {
        if b.is_ascii_digit() {
            if digits >= 19 {
                return None;
            }
            mantissa = mantissa * 10 + u64::from(b - b'0');
            digits += 1;
            if seen_point {
                decimals += 1;
            } else {
                int_digits += 1;
            }
        } else if b == b'.' && !seen_point {
            seen_point = true;
        } else {
            return None;
        }
    }
    if int_digits == 0 || mantissa > (1u64 << 53) {
        return None;
    }
    let pow = POW10.get(decimals)?;
    let x = mantissa as f64 / pow;
    Some(if neg { -x } else { x })
}

/// Writes one sample as a canonical long-form v1 line, with `"\n"`:
/// `t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz`.
///
/// Numbers use Rust's shortest round-trip formatting: `{}` (plain decimals)
/// for 0 and magnitudes in `[1e-5, 1e16)`, `{:e}` (e.g. `1.5e-7`) otherwise,
/// so that the line parses back to the very same f64 values. A vector that is
/// `None` is written as three empty fields (`,,`), which the parser reads back
/// as `None`. Non-finite values are written as Rust prints them (`NaN`,
/// `inf`) and are rejected ([`RejectReason::NotFinite`]) when read.
pub fn write_sample_line(s: &Sample, out: &mut String) {
    use std::fmt::Write;
    fn num(out: &mut String, x: f64) {
        let a = x.abs();
        // Writing to a String cannot fail.
        let _ = if a == 0.0 || (1e-5..1e16).contains(&a) || !a.is_finite() {
            write!(out, "{x}")
        } else {
            write!(out, "{x:e}")
        };
    }
    num(out, s.t_ms);
    let _ = write!(out, ",{}", s.sensor);
    for v in [s.acc, s.gyro, s.mag] {
        match v {
            Some(v) => {
                for x in v {
                    out.push(',');
                    num(out, x);
                }
            }
            None => out.push_str(",,,"),
        }
    }
    out.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_with(cfg: ParserConfig, bytes: &[u8]) -> (Vec<Record>, ParseStats, Option<Format>) {
        let mut p = Parser::new(cfg);
        let mut out = Vec::new();
        p.feed(bytes, &mut out);
        p.finish(&mut out);
        (out, p.stats().clone(), p.format())
    }

    fn parse(text: &str) -> (Vec<Record>, ParseStats, Option<Format>) {
        parse_with(ParserConfig::default(), text.as_bytes())
    }

    fn samples(recs: &[Record]) -> Vec<Sample> {
        recs.iter()
            .filter_map(|r| match r {
                Record::Sample(s) => Some(*s),
                Record::PoseRow(_) => None,
            })
            .collect()
    }

    fn rejected(st: &ParseStats, r: RejectReason) -> u64 {
        st.rejected_by_reason.get(&r).copied().unwrap_or(0)
    }

    fn check_invariants(st: &ParseStats) {
        assert_eq!(st.rejected_lines, st.rejected_by_reason.values().sum::<u64>());
        assert!(st.rejected_lines + st.comment_lines + st.header_lines <= st.lines);
    }

    /// The only reason a one-line input is rejected for.
    fn reason_of(text: &str) -> Option<RejectReason> {
        let (_, st, _) = parse(text);
        check_invariants(&st);
        assert!(st.rejected_lines <= 1);
        let first = st.rejected_by_reason.keys().next().copied();
        first
    }

    const LINE: &str = "1230,2,0.1234,-9.8012,0.0312,0.012,-0.034,0.001,20.123,-3.456,44.010\n";

    #[test]
    fn long_form_default_order() {
        let (recs, st, fmt) = parse(LINE);
        assert_eq!(fmt, Some(Format::Long));
        assert_eq!(
            recs,
            vec![Record::Sample(Sample {
                t_ms: 1230.0,
                sensor: 2,
                acc: Some([0.1234, -9.8012, 0.0312]),
                gyro: Some([0.012, -0.034, 0.001]),
                mag: Some([20.123, -3.456, 44.010]),
            })]
        );
        assert_eq!(st.lines, 1);
        assert_eq!(st.records, 1);
        assert_eq!(st.samples_per_sensor, [0, 0, 1, 0, 0, 0]);
        assert_eq!(st.bytes, LINE.len() as u64);
        assert!(!st.timestamps_synthesized);
    }

    #[test]
    fn crlf_whitespace_decimal_time_and_final_line() {
        let text = " 12.5 , 0 ,1,2,3, 4,5,6 ,7,8,9\r\n13,1,1,2,3,4,5,6,7,8,9";
        let (recs, st, _) = parse(text);
        let s = samples(&recs);
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].t_ms, 12.5);
        assert_eq!(s[0].sensor, 0);
        assert_eq!(s[0].gyro, Some([4.0, 5.0, 6.0]));
        assert_eq!(s[1].sensor, 1);
        assert_eq!(st.lines, 2);
        assert_eq!(st.rejected_lines, 0);
    }

    #[test]
    fn comments_and_blank_lines() {
        let text = "# rod 1, field in µT\n\n   \n\t# indented\r\n".to_string() + LINE;
        let (recs, st, _) = parse(&text);
        assert_eq!(recs.len(), 1);
        assert_eq!(st.comment_lines, 4);
        assert_eq!(st.lines, 5);
        assert_eq!(st.rejected_lines, 0);
    }

    #[test]
    fn header_sets_column_order_and_ignores_unknown_columns() {
        let text = "mz,my,mx,extra,sensor,t_ms\n3,2,1,whatever,5,100\n";
        let (recs, st, fmt) = parse(text);
        assert_eq!(fmt, Some(Format::Long));
        assert_eq!(st.header_lines, 1);
        assert_eq!(
            samples(&recs),
            vec![Sample { t_ms: 100.0, sensor: 5, acc: None, gyro: None, mag: Some([1.0, 2.0, 3.0]) }]
        );
        // Case does not matter; a pandas index column (empty name) is ignored.
        let text = ",T_MS,Sensor,AX,AY,AZ\n0,5,1,1,2,3\n1,6,1,4,5,6\n";
        let (recs, st, _) = parse(text);
        assert_eq!(st.header_lines, 1);
        let s = samples(&recs);
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].acc, Some([4.0, 5.0, 6.0]));
        assert_eq!(s[1].t_ms, 6.0);
    }

    #[test]
    fn bad_headers_are_rejected_and_change_nothing() {
        for h in [
            "foo,bar\n",
            "t_ms,sensor,ax,ay\n",                  // partial triple
            "t_ms,sensor,mx,my,mz,mx\n",            // duplicate
            "t_ms,t_ms,sensor,mx,my,mz\n",          // duplicate
            "sensor,mx,my,mz\n",                    // no t_ms
            "t_ms,sensor\n",                        // no vector
            "t_ms,mx6,my6,mz6\n",                   // sensor 6 in the wide form
            "Adafruit AHRS - IMU Calibration!\n",   // firmware banner
        ] {
            let text = h.to_string() + LINE;
            let (recs, st, fmt) = parse(&text);
            assert_eq!(rejected(&st, RejectReason::BadHeader), 1, "{h}");
            assert_eq!(st.header_lines, 0, "{h}");
            assert_eq!(recs.len(), 1, "{h}: default order stays");
            assert_eq!(fmt, Some(Format::Long));
        }
        // A bad header later keeps the columns in force.
        let (recs, st, _) = parse("t_ms,sensor,mx,my,mz\nbogus\n1,0,1,2,3\n");
        assert_eq!(rejected(&st, RejectReason::BadHeader), 1);
        assert_eq!(samples(&recs)[0].mag, Some([1.0, 2.0, 3.0]));
    }

    #[test]
    fn numbers_that_look_like_words_are_data() {
        assert_eq!(reason_of("nan,0,1,2,3,4,5,6,7,8,9\n"), Some(RejectReason::NotFinite));
        assert_eq!(reason_of("inf,0,1,2,3,4,5,6,7,8,9\n"), Some(RejectReason::NotFinite));
        assert_eq!(reason_of("Infinity,0,1,2,3,4,5,6,7,8,9\n"), Some(RejectReason::NotFinite));
    }

    #[test]
    fn empty_triples_are_none_partial_ones_rejected() {
        let (recs, st, _) = parse("1,3,,,,4,5,6,,,\n2,3,1,,3,4,5,6,7,8,9\n");
        assert_eq!(
            samples(&recs),
            vec![Sample { t_ms: 1.0, sensor: 3, acc: None, gyro: Some([4.0, 5.0, 6.0]), mag: None }]
        );
        assert_eq!(rejected(&st, RejectReason::NotANumber), 1);
    }

    #[test]
    fn wide_form_with_header() {
        let text = "t_ms,mx0,my0,mz0,ax3,ay3,az3,mx3,my3,mz3\n10,1,2,3,4,5,6,7,8,9\n";
        let (recs, st, fmt) = parse(text);
        assert_eq!(fmt, Some(Format::Wide));
        assert_eq!(
            samples(&recs),
            vec![
                Sample { t_ms: 10.0, sensor: 0, acc: None, gyro: None, mag: Some([1.0, 2.0, 3.0]) },
                Sample {
                    t_ms: 10.0,
                    sensor: 3,
                    acc: Some([4.0, 5.0, 6.0]),
                    gyro: None,
                    mag: Some([7.0, 8.0, 9.0])
                },
            ]
        );
        assert_eq!(st.samples_per_sensor, [1, 0, 0, 1, 0, 0]);
        assert_eq!(st.records, 2);
        // A bad field rejects the whole line.
        let (recs, st, _) = parse("t_ms,mx0,my0,mz0,mx1,my1,mz1\n1,1,2,3,4,x,6\n");
        assert!(recs.is_empty());
        assert_eq!(rejected(&st, RejectReason::NotANumber), 1);
    }

    #[test]
    fn wide_form_without_header_has_55_fields() {
        let mut line = String::from("7");
        for s in 0..6 {
            for c in 0..9 {
                line.push_str(&format!(",{}", s * 10 + c));
            }
        }
        line.push('\n');
        let (recs, st, fmt) = parse(&line);
        assert_eq!(fmt, Some(Format::Wide));
        let s = samples(&recs);
        assert_eq!(s.len(), 6);
        assert_eq!(s[4].sensor, 4);
        assert_eq!(s[4].acc, Some([40.0, 41.0, 42.0]));
        assert_eq!(s[4].mag, Some([46.0, 47.0, 48.0]));
        assert_eq!(st.samples_per_sensor, [1; 6]);
        // Once the stream is long form, 55 fields are too many; once wide, 11 too few.
        let (_, st, _) = parse(&(LINE.to_string() + &line));
        assert_eq!(rejected(&st, RejectReason::TooManyFields), 1);
        let (_, st, _) = parse(&(line.clone() + LINE));
        assert_eq!(rejected(&st, RejectReason::TooFewFields), 1);
        // 56 fields: long form, too many.
        let line56 = line.trim_end().to_string() + ",1\n";
        assert_eq!(reason_of(&line56), Some(RejectReason::TooManyFields));
    }

    #[test]
    fn pose_table() {
        let text = "pose,sensor,mx,my,mz,ax,ay,az\n0,1,10,20,30,0,0,9.8\n1,0,,,,1,2,3\n";
        let (recs, st, fmt) = parse(text);
        assert_eq!(fmt, Some(Format::PoseTable));
        assert_eq!(
            recs,
            vec![
                Record::PoseRow(PoseRow {
                    pose: 0,
                    sensor: 1,
                    mag: Some([10.0, 20.0, 30.0]),
                    acc: Some([0.0, 0.0, 9.8])
                }),
                Record::PoseRow(PoseRow { pose: 1, sensor: 0, mag: None, acc: Some([1.0, 2.0, 3.0]) }),
            ]
        );
        assert_eq!(st.records, 2);
        assert_eq!(st.samples_per_sensor, [0; 6]);
        // Columns in any order, acc missing; bad pose id.
        let (recs, st, _) = parse("sensor,mz,pose,mx,my\n2,3,7,1,2\n2,3,-1,1,2\n2,3,1.5,1,2\n");
        assert_eq!(
            recs,
            vec![Record::PoseRow(PoseRow { pose: 7, sensor: 2, mag: Some([1.0, 2.0, 3.0]), acc: None })]
        );
        assert_eq!(rejected(&st, RejectReason::NotANumber), 2);
    }

    #[test]
    fn motioncal_raw() {
        let text = "Raw:8192,-16384,0,16,-32,0,100,-200,455\r\n\
                    Uni:9.81,-19.61,0.00,0.0175,-0.0349,0.0000,10.00,-20.00,45.50\r\n\
                    Cal1:0.000,0.000,0.000,0.000,0.000,0.000,0.000,0.000,0.000,50.000\r\n\
                    Cal2:1.0000,0.0000,0.0000,0.0000,1.0000,0.0000,0.0000,0.0000,1.0000\r\n\
                    Raw:0,0,8192,0,0,0,1,2,3\r\n\
                    Raw:0,0,8192,0,0,0,1,2\r\n\
                    Raw:0,0,8192,0,0,0,1,2,3\r\n";
        let cfg = ParserConfig { synth_period_ms: 20.0, ..ParserConfig::default() };
        let (recs, st, fmt) = parse_with(cfg, text.as_bytes());
        assert_eq!(fmt, Some(Format::MotionCal));
        let s = samples(&recs);
        assert_eq!(s.len(), 3);
        assert_eq!(s[0].t_ms, 0.0);
        assert_eq!(s[0].sensor, 0);
        assert_eq!(s[0].acc, Some([9.80665, -2.0 * 9.80665, 0.0]));
        assert_eq!(s[0].gyro, Some([1.0, -2.0, 0.0]));
        assert_eq!(s[0].mag, Some([10.0, -20.0, 45.5]));
        assert_eq!(s[1].t_ms, 20.0);
        assert_eq!(s[1].gyro, Some([0.0, 0.0, 0.0]), "zero gyro is still Some");
        // The rejected reading still advances the synthesized clock.
        assert_eq!(s[2].t_ms, 60.0);
        assert!(st.timestamps_synthesized);
        assert_eq!(st.comment_lines, 3, "Uni:, Cal1:, Cal2: ignored");
        assert_eq!(rejected(&st, RejectReason::TooFewFields), 1);
        assert_eq!(st.lines, 7);
    }

    #[test]
    fn motioncal_uni_first() {
        let text = "Uni: 9.81,0.00,0.00,1.0000,0.0000,-0.5000,10.00,20.00,30.00\nRaw:1,2,3,4,5,6,7,8,9\n";
        let (recs, st, _) = parse(text);
        let s = samples(&recs);
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].acc, Some([9.81, 0.0, 0.0]));
        assert_eq!(s[0].gyro, Some([1.0f64.to_degrees(), 0.0, (-0.5f64).to_degrees()]));
        assert_eq!(s[0].mag, Some([10.0, 20.0, 30.0]));
        assert_eq!(st.comment_lines, 1);
    }

    #[test]
    fn motioncal_sketch_preamble() {
        // What the Adafruit_AHRS calibration sketch prints before its data.
        let text = "Adafruit AHRS - IMU Calibration!\n\
                    Calibration filesys test\n\
                    Loaded existing calibration\n\
                    ------------------------------------\n\
                    Sensor:       LSM6DS_A\n\
                    Type:         Acceleration (m/s2)\n\
                    Min Value:    -156.91\n\
                    ------------------------------------\n\
                    \n\
                    Raw:1,2,3,4,5,6,7,8,9\n\
                    Uni:1,2,3,4,5,6,7,8,9\n\
                    Raw:1,2,3,4,5,6,7,8,9\n";
        let (recs, st, fmt) = parse(text);
        assert_eq!(fmt, Some(Format::MotionCal));
        assert_eq!(recs.len(), 2);
        assert_eq!(rejected(&st, RejectReason::BadHeader), 3);
        assert_eq!(rejected(&st, RejectReason::TooFewFields), 2);
        assert_eq!(st.comment_lines, 5);
        check_invariants(&st);
    }

    #[test]
    fn wrong_format_and_header_switch() {
        let text = LINE.to_string() + "Raw:1,2,3,4,5,6,7,8,9\nCal1:1,2\n";
        let (recs, st, fmt) = parse(&text);
        assert_eq!(recs.len(), 1);
        assert_eq!(fmt, Some(Format::Long));
        assert_eq!(rejected(&st, RejectReason::WrongFormat), 2);

        let text = "Raw:1,2,3,4,5,6,7,8,9\n".to_string() + LINE;
        let (recs, st, fmt) = parse(&text);
        assert_eq!(recs.len(), 1);
        assert_eq!(fmt, Some(Format::MotionCal));
        assert_eq!(rejected(&st, RejectReason::WrongFormat), 1);

        // A valid header switches the format and columns.
        let text = "Raw:1,2,3,4,5,6,7,8,9\nt_ms,sensor,mx,my,mz\n5,1,1,2,3\npose,sensor,mx,my,mz\n3,1,1,2,3\n";
        let (recs, st, fmt) = parse(text);
        assert_eq!(fmt, Some(Format::PoseTable));
        assert_eq!(st.header_lines, 2);
        assert_eq!(recs.len(), 3);
        assert!(matches!(recs[1], Record::Sample(Sample { sensor: 1, .. })));
        assert!(matches!(recs[2], Record::PoseRow(PoseRow { pose: 3, .. })));
    }

    #[test]
    fn every_reject_reason() {
        use RejectReason::*;
        let cases: &[(&[u8], RejectReason)] = &[
            (b"1,2,3\n", TooFewFields),
            (b"1,2,3,4,5,6,7,8,9,10,11,12\n", TooManyFields),
            (b"1,2,3,4,5,6,7,8,9,10,11,\n", TooManyFields),
            (b"1,2,3,4,5,6,7,8,9,10,\n", NotANumber),
            (b"1,2,x,4,5,6,7,8,9,10,11\n", NotANumber),
            (b"1,2,,4,5,6,7,8,9,10,11\n", NotANumber),
            (b",2,3,4,5,6,7,8,9,10,11\n", NotANumber),
            (b"1,2,1.2.3,4,5,6,7,8,9,10,11\n", NotANumber),
            (b"1,2,0x10,4,5,6,7,8,9,10,11\n", NotANumber),
            (b"1,2,3,nan,5,6,7,8,9,10,11\n", NotFinite),
            (b"1,2,3,4,-inf,6,7,8,9,10,11\n", NotFinite),
            (b"1,2,3,4,5,1e999,7,8,9,10,11\n", NotFinite),
            (b"1e999,2,3,4,5,6,7,8,9,10,11\n", NotFinite),
            (b"1,6,3,4,5,6,7,8,9,10,11\n", SensorOutOfRange),
            (b"1,-1,3,4,5,6,7,8,9,10,11\n", SensorOutOfRange),
            (b"1,2.5,3,4,5,6,7,8,9,10,11\n", SensorOutOfRange),
            (b"1,2,3,4\x005,6,7,8,9,10,11\n", NotText),
            (b"1,2,3,4,5,6,7,8,9,10,\xff11\n", NotText),
            ("1,2,3,4,5,6,7,8,9,10,11 µT\n".as_bytes(), NotText),
            (b"1,2,3,4,5,6\r7,8,9,10,11\n", NotText),
            (b"\x1b[2J\n", NotText),
            (b"hello world\n", BadHeader),
        ];
        for (bytes, want) in cases {
            let (recs, st, _) = parse_with(ParserConfig::default(), bytes);
            assert!(recs.is_empty(), "{:?}", String::from_utf8_lossy(bytes));
            assert_eq!(st.rejected_lines, 1, "{:?}", String::from_utf8_lossy(bytes));
            assert_eq!(rejected(&st, *want), 1, "{:?}: {:?}", String::from_utf8_lossy(bytes), st);
            check_invariants(&st);
        }
        // Sensor "2.0" is the integer 2; "-0" is 0.
        assert_eq!(reason_of("1,2.0,3,4,5,6,7,8,9,10,11\n"), None);
        assert_eq!(reason_of("1,-0,3,4,5,6,7,8,9,10,11\n"), None);
        // LineTooLong and WrongFormat.
        let cfg = ParserConfig { max_line_bytes: 16, ..ParserConfig::default() };
        let (_, st, _) = parse_with(cfg, b"0123456789abcdefg\n");
        assert_eq!(rejected(&st, LineTooLong), 1);
        let (_, st, _) = parse(&(LINE.to_string() + "Raw:1,2,3,4,5,6,7,8,9\n"));
        assert_eq!(rejected(&st, WrongFormat), 1);
    }

    #[test]
    fn a_bad_line_never_stops_the_stream() {
        let mut text = Vec::new();
        text.extend_from_slice(b"\x00\x01\x02garbage\xff\n");
        text.extend_from_slice(LINE.as_bytes());
        text.extend_from_slice(b"1,2,3\n");
        text.extend_from_slice(LINE.as_bytes());
        text.extend_from_slice(b"Raw:1,2,3\n");
        text.extend_from_slice(LINE.trim_end().as_bytes());
        let (recs, st, _) = parse_with(ParserConfig::default(), &text);
        assert_eq!(recs.len(), 3);
        assert_eq!(st.lines, 6);
        assert_eq!(st.rejected_lines, 3);
        check_invariants(&st);
    }

    #[test]
    fn line_length_limit_is_exact_at_every_split() {
        let max = 20;
        let cfg = ParserConfig { max_line_bytes: max, ..ParserConfig::default() };
        // 20-byte lines pass with \n and \r\n; 21 bytes do not.
        let ok = "1,0,1,2,3,4,5,6,7,8,"; // 20 bytes, 11 fields (the last empty)
        assert_eq!(ok.len(), max);
        let long = "1,0,1,2,3,4,5,6,7,8,9";
        let text = format!("{ok}\n{ok}\r\n{long}\n{long}\r\n{ok}\r");
        let bytes = text.as_bytes();
        let (_, whole, _) = parse_with(cfg, bytes);
        assert_eq!(whole.lines, 5);
        assert_eq!(rejected(&whole, RejectReason::LineTooLong), 2);
        assert_eq!(rejected(&whole, RejectReason::NotANumber), 3);
        for a in 0..=bytes.len() {
            for b in a..=bytes.len() {
                let mut p = Parser::new(cfg);
                let mut out = Vec::new();
                p.feed(&bytes[..a], &mut out);
                p.feed(&bytes[a..b], &mut out);
                p.feed(&bytes[b..], &mut out);
                p.finish(&mut out);
                assert_eq!(p.stats(), &whole, "split at {a},{b}");
                assert!(p.buffer_capacity() <= max + 1);
            }
        }
    }

    #[test]
    fn ten_megabyte_line_is_not_stored() {
        let cfg = ParserConfig::default();
        let mut p = Parser::new(cfg);
        let mut out = Vec::new();
        p.feed(b"12,0,1", &mut out); // a line begun in the buffer
        let chunk = vec![b'7'; 64 * 1024];
        for _ in 0..160 {
            p.feed(&chunk, &mut out);
            assert!(p.buffer_capacity() <= cfg.max_line_bytes + 1);
        }
        p.feed(b"\n", &mut out);
        p.feed(&vec![b'x'; 10 << 20], &mut out); // one 10 MB chunk, no newline
        assert!(p.buffer_capacity() <= cfg.max_line_bytes + 1);
        p.finish(&mut out);
        p.feed(LINE.as_bytes(), &mut out);
        assert!(p.buffer_capacity() <= cfg.max_line_bytes + 1);
        let st = p.stats();
        assert_eq!(st.lines, 3);
        assert_eq!(rejected(st, RejectReason::LineTooLong), 2);
        assert_eq!(out.len(), 1);
    }

    #[test]
    fn finish_then_feed_again() {
        let mut p = Parser::default();
        let mut out = Vec::new();
        p.feed(b"t_ms,sensor,mx,my,mz\n1,0,1,2", &mut out);
        p.finish(&mut out);
        assert_eq!(rejected(p.stats(), RejectReason::TooFewFields), 1);
        p.feed(b",3\n2,0,1,2,3", &mut out); // a fresh line: ",3" alone
        p.finish(&mut out);
        p.finish(&mut out); // nothing pending
        let st = p.stats();
        assert_eq!(st.lines, 4);
        assert_eq!(rejected(st, RejectReason::TooFewFields), 2);
        assert_eq!(out.len(), 1);
        assert_eq!(samples(&out)[0].t_ms, 2.0);
    }

    #[test]
    fn byte_order_mark_and_tabs() {
        let text = "\u{feff}t_ms\tsensor\tmx\tmy\tmz\n1\t0\t1\t2\t3\n2, 0, 4, 5, 6\n";
        let (recs, st, _) = parse(text);
        assert_eq!(st.header_lines, 1);
        assert_eq!(recs.len(), 2);
        assert_eq!(samples(&recs)[1].mag, Some([4.0, 5.0, 6.0]));
        // A BOM later in the stream is not text.
        let (_, st, _) = parse(&(LINE.to_string() + "\u{feff}" + LINE));
        assert_eq!(rejected(&st, RejectReason::NotText), 1);
    }

    #[test]
    fn write_sample_line_format() {
        let s = Sample {
            t_ms: 1230.0,
            sensor: 2,
            acc: Some([0.1234, -9.8012, 0.0312]),
            gyro: Some([0.012, -0.034, 0.001]),
            mag: Some([20.123, -3.456, 44.01]),
        };
        let mut line = String::new();
        write_sample_line(&s, &mut line);
        assert_eq!(line, "1230,2,0.1234,-9.8012,0.0312,0.012,-0.034,0.001,20.123,-3.456,44.01\n");
        let s2 = Sample { acc: None, gyro: None, mag: Some([1e-7, 2.5e20, -0.0]), ..s };
        line.clear();
        write_sample_line(&s2, &mut line);
        assert_eq!(line, "1230,2,,,,,,,1e-7,2.5e20,-0\n");
        assert_eq!(samples(&parse(&line).0), vec![s2]);
    }

    #[test]
    fn signed_non_finite_words_are_not_finite() {
        for w in ["nan", "NaN", "-nan", "+nan", "inf", "-inf", "+Infinity", "INF", "1e999", "-1e400"] {
            let line = format!("1,0,1,2,{w},4,5,6,7,8,9\n");
            assert_eq!(reason_of(&line), Some(RejectReason::NotFinite), "{w}");
        }
    }

    #[test]
    fn api_example_of_the_docs() {
        let mut parser = Parser::new(ParserConfig::default());
        let mut records = Vec::new();
        parser.feed(b"1230,2,0.1,0.2,9.8,0,0,0,20,-3,44\n12", &mut records);
        parser.feed(b"40,2,0.1,0.2,9.8,0,0,0,20,-3,44", &mut records);
        parser.finish(&mut records);
        assert_eq!(records.len(), 2);
        assert_eq!(samples(&records)[1].t_ms, 1240.0);
        assert_eq!(parser.format(), Some(Format::Long));
        let st = parser.stats();
        assert_eq!(st.lines, st.comment_lines + st.header_lines + st.rejected_lines + 2);
    }

    #[test]
    fn fast_float_path_matches_str_parse() {
        for s in [
            "0", "-0", "+0", "1", "5.", "0.1", "0.3", "-9.80665", "123456789012345678", "9007199254740993",
            "9007199254740992", "0.0000000000000000000001", "1.2345678901234567890", "44.010", "3.14159265358979",
        ] {
            let want: f64 = s.parse().unwrap_or(f64::NAN);
            let got = parse_f64(s.as_bytes()).unwrap_or(f64::NAN);
            assert_eq!(want.to_bits(), got.to_bits(), "{s}");
        }
        for s in ["", "-", "+", ".", "1.2.3", "1e", "--1", "0x1", "1_0"] {
            assert_eq!(parse_f64(s.as_bytes()), None, "{s}");
        }
    }
    /// `scan_number` from the start of `s`: its value when it read the
    /// whole string on the fast path.
    fn scanned(s: &str) -> Option<f64> {
        match scan_number(s.as_bytes(), 0) {
            (end, Some(x)) if end == s.len() => Some(x),
            _ => None,
        }
    }

    #[test]
    fn scan_number_matches_str_parse_bit_for_bit() {
        let cases = [
            "0", "-0", "0.0", "-0.000", "1", "5.", "-5.", "0.1", "0.3", "-9.80665", "44.010", "3.14159265358979",
            "9007199254740992", "-9007199254740992", "900719925474099.2", "0.9007199254740992",
            "0.000000000000000001", "-0.000000000000000001", "1.00000000000000",
            "123.4567890123456", "2.225073858507201", "1.797693134862315", "0.3000000000000000",
            "4503599627370497", "0.000000000000000007", "100", "1230", "65535.999",
        ];
        for s in cases {
            let want = s.parse::<f64>().map(f64::to_bits).ok();
            let got = scanned(s).map(f64::to_bits);
            assert_eq!(got, want, "{s}");
            // The general reader agrees as well.
            assert_eq!(parse_f64(s.as_bytes()).map(f64::to_bits), want, "{s}");
        }
        // Forms the fast path leaves to `parse_f64` (it must not take them).
        for s in [
            "", "-", "+", ".", "-.", ".5", "-.5", "+1", "9007199254740993", "12345678901234567890",
            "0.00000000000000000000001", "1.2345678901234567890", "99999999999999999999",
            "1234567890123456789", "123.456789012345678", "2.2250738585072014", "4503599627370497.5",
            "0.0000000000000000000001", "1.000000000000000000000", "0.000000000000000000001",
        ] {
            assert_eq!(scanned(s), None, "{s}");
        }
        // Where it stops: at the first byte that is not part of the plain form.
        assert_eq!(scan_number(b"1e5", 0).0, 1);
        assert_eq!(scan_number(b"1.5e-3", 0).0, 3);
        assert_eq!(scan_number(b"1.2.3", 0).0, 3);
        assert_eq!(scan_number(b"--1", 0), (1, None));
        assert_eq!(scan_number(b"12,3", 0), (2, Some(12.0)));
        assert_eq!(scan_number(b"7,-3.25\n", 2), (7, Some(-3.25)));
    }

    #[test]
    fn fast_line_takes_the_common_line() {
        let mut p = Parser::default();
        let mut out = Vec::new();
        p.feed(LINE.as_bytes(), &mut out); // the first line fixes the format
        assert_eq!(out.len(), 1);
        let mut fast = Vec::new();
        let n = p.st.fast_line(LINE.as_bytes(), 4096, &mut fast);
        assert_eq!(n, Some(LINE.len()));
        assert_eq!(fast, out);
        let crlf = LINE.trim_end().to_string() + "\r\n";
        assert_eq!(p.st.fast_line(crlf.as_bytes(), 4096, &mut fast), Some(crlf.len()));
        // An unfinished line, a comment, blanks: left to the general path, untouched.
        let before = p.stats().clone();
        for other in [LINE.trim_end(), "# c\n", " 1,2,3,4,5,6,7,8,9,10,11\n", "1,2,3,4,5,6,7,8,9,10,11\r"] {
            assert_eq!(p.st.fast_line(other.as_bytes(), 4096, &mut fast), None, "{other:?}");
        }
        assert_eq!(p.stats(), &before);
    }
}

/// Property tests (proptest is a native-only dev-dependency of the crate).
#[cfg(all(test, not(target_arch = "wasm32")))]
mod proptests {
    use super::*;
    use proptest::prelude::*;

    fn run(cfg: ParserConfig, chunks: &[&[u8]]) -> (Vec<Record>, ParseStats, Option<Format>) {
        let mut p = Parser::new(cfg);
        let mut out = Vec::new();
        for c in chunks {
            p.feed(c, &mut out);
            assert!(p.buffer_capacity() <= cfg.max_line_bytes + 1);
        }
        p.finish(&mut out);
        (out, p.stats().clone(), p.format())
    }

    /// Splits `bytes` at the given points (taken modulo the length, sorted).
    fn split_at_points<'a>(bytes: &'a [u8], points: &[usize]) -> Vec<&'a [u8]> {
        let mut cuts: Vec<usize> = points.iter().map(|p| p % (bytes.len() + 1)).collect();
        cuts.sort_unstable();
        let mut chunks = Vec::new();
        let mut prev = 0;
        for c in cuts {
            chunks.push(&bytes[prev..c]);
            prev = c;
        }
        chunks.push(&bytes[prev..]);
        chunks
    }

    fn piece() -> impl Strategy<Value = Vec<u8>> {
        let text = |s: &'static str| Just(s.as_bytes().to_vec());
        prop_oneof![
            text("1230,2,0.1234,-9.8012,0.0312,0.012,-0.034,0.001,20.123,-3.456,44.010"),
            text(" 1 , 0 ,1,2,3,4,5,6,7,8,9"),
            text("1,3,,,,4,5,6,,,"),
            text("t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz"),
            text("t_ms,sensor,mx,my,mz"),
            text("t_ms,mx0,my0,mz0,mx5,my5,mz5"),
            text("pose,sensor,mx,my,mz,ax,ay,az"),
            text("1,2,3,4,5,6,7"),
            text("3,1,1e3,2,3,4,5,6"),
            text("Raw:8192,0,0,16,0,0,100,200,300"),
            text("Uni:9.81,0,0,0.1,0,0,10,20,30"),
            text("Cal1:1,2,3"),
            text("# comment µT"),
            text("nan,0,1,2,3,4,5,6,7,8,9"),
            text("1,7,1,2,3,4,5,6,7,8,9"),
            text("bogus header"),
            text("1\t0\t1\t2\t3\t4\t5\t6\t7\t8\t9"),
            text("\u{feff}"),
            text(""),
            text("\r"),
            text("\n"),
            text("\r\n"),
            proptest::collection::vec(any::<u8>(), 0..12),
            proptest::collection::vec(prop_oneof![Just(b'1'), Just(b','), Just(b'.'), Just(b'-')], 0..100),
        ]
    }

    fn stream() -> impl Strategy<Value = Vec<u8>> {
        proptest::collection::vec(
            (piece(), prop_oneof![Just(&b"\n"[..]), Just(&b"\r\n"[..]), Just(&b""[..]), Just(&b"\r"[..])]),
            0..40,
        )
        .prop_map(|parts| {
            let mut v = Vec::new();
            for (p, end) in parts {
                v.extend_from_slice(&p);
                v.extend_from_slice(end);
            }
            v
        })
    }

    /// The general path alone: every line handed to `State::line`, as the
    /// parser did before it had a fast path.
    fn run_general(cfg: ParserConfig, bytes: &[u8]) -> (Vec<Record>, ParseStats, Option<Format>) {
        let mut p = Parser::new(cfg);
        let mut out = Vec::new();
        let mut rest = bytes;
        while let Some(nl) = find_newline(rest) {
            p.st.line(&rest[..nl], cfg.max_line_bytes, &mut out);
            rest = &rest[nl + 1..];
        }
        if !rest.is_empty() {
            p.st.line(rest, cfg.max_line_bytes, &mut out);
        }
        p.st.stats.bytes = bytes.len() as u64;
        (out, p.stats().clone(), p.format())
    }

    /// A field of a data line: mostly numbers of every form, some not.
    fn field() -> impl Strategy<Value = String> {
        prop_oneof![
            6 => "-?[0-9]{1,4}(\\.[0-9]{0,4})?",
            2 => "[-+]?[0-9]{0,22}(\\.[0-9]{0,24})?",
            1 => "[-+]?[0-9]{1,3}(\\.[0-9]{0,3})?[eE][-+]?[0-9]{1,3}",
            1 => any::<f64>().prop_map(|x| format!("{x}")),
            1 => (any::<f64>(), 0usize..25).prop_map(|(x, d)| format!("{x:.d$}")),
            1 => prop_oneof![
                Just(String::new()), Just("-".to_string()), Just(".".to_string()), Just("nan".to_string()),
                Just("-inf".to_string()), Just("1e999".to_string()), Just(" 1".to_string()), Just("2 ".to_string()),
                Just("1.2.3".to_string()), Just("--1".to_string()), Just("x".to_string()), Just("\t".to_string()),
                Just("\u{18}".to_string()), Just("#".to_string()), Just("\r".to_string()), Just("0x1".to_string()),
            ],
        ]
    }

    /// A sensor field: mostly a valid id.
    fn sensor_field() -> impl Strategy<Value = String> {
        prop_oneof![
            4 => (0u8..6).prop_map(|k| k.to_string()),
            1 => prop_oneof![Just("6".to_string()), Just("-1".to_string()), Just("2.0".to_string()),
                Just("2.5".to_string()), Just("-0".to_string()), Just("1e0".to_string()), Just(String::new())],
        ]
    }

    /// A data line of about `n` fields (the second one a sensor id).
    fn data_line(n: usize) -> impl Strategy<Value = String> {
        (proptest::collection::vec(field(), n - 2..n + 2), sensor_field(), any::<bool>()).prop_map(
            |(mut fields, sensor, with_sensor)| {
                if with_sensor && fields.len() > 1 {
                    fields[1] = sensor;
                }
                fields.join(",")
            },
        )
    }

    fn data_stream() -> impl Strategy<Value = Vec<u8>> {
        let header = prop_oneof![
            Just(String::new()),
            Just(V1_HEADER.to_string() + "\n"),
            Just("t_ms,sensor,mx,my,mz,extra\n".to_string()),
            Just("t_ms,mx0,my0,mz0,ax3,ay3,az3,mx3,my3,mz3\n".to_string()),
            Just("pose,sensor,mx,my,mz,ax,ay,az\n".to_string()),
        ];
        let line = prop_oneof![8 => data_line(11), 2 => data_line(6), 2 => data_line(10), 1 => data_line(55)];
        let end = prop_oneof![6 => Just("\n"), 2 => Just("\r\n"), 1 => Just("\r"), 1 => Just("")];
        (header, proptest::collection::vec((line, end), 0..30)).prop_map(|(h, lines)| {
            let mut v = h.into_bytes();
            for (l, e) in lines {
                v.extend_from_slice(l.as_bytes());
                v.extend_from_slice(e.as_bytes());
            }
            v
        })
    }

    fn cfg_strategy() -> impl Strategy<Value = ParserConfig> {
        prop_oneof![Just(4096usize), Just(64), Just(20), Just(0)]
            .prop_map(|max| ParserConfig { max_line_bytes: max, synth_period_ms: 10.0 })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

        #[test]
        fn any_split_gives_the_same_result(
            bytes in stream(),
            points in proptest::collection::vec(any::<usize>(), 0..12),
            cfg in cfg_strategy(),
        ) {
            let whole = run(cfg, &[&bytes]);
            let split = run(cfg, &split_at_points(&bytes, &points));
            prop_assert_eq!(&whole, &split);
            let singles: Vec<&[u8]> = bytes.chunks(1).collect();
            prop_assert_eq!(&whole, &run(cfg, &singles));
            let st = &whole.1;
            prop_assert_eq!(st.rejected_lines, st.rejected_by_reason.values().sum::<u64>());
            prop_assert_eq!(st.bytes, bytes.len() as u64);
            prop_assert_eq!(st.records, whole.0.len() as u64);
            let n_samples = whole.0.iter().filter(|r| matches!(r, Record::Sample(_))).count() as u64;
            prop_assert_eq!(st.samples_per_sensor.iter().sum::<u64>(), n_samples);
            let newlines = bytes.iter().filter(|&&b| b == b'\n').count() as u64;
            let tail = u64::from(!bytes.is_empty() && bytes.last() != Some(&b'\n'));
            prop_assert_eq!(st.lines, newlines + tail);
        }

        #[test]
        fn arbitrary_bytes_never_panic(
            bytes in any::<Vec<u8>>(),
            points in proptest::collection::vec(any::<usize>(), 0..6),
            cfg in cfg_strategy(),
        ) {
            let whole = run(cfg, &[&bytes]);
            let split = run(cfg, &split_at_points(&bytes, &points));
            prop_assert_eq!(&whole, &split);
            prop_assert_eq!(whole.1.rejected_lines, whole.1.rejected_by_reason.values().sum::<u64>());
        }

        #[test]
        fn fast_path_equals_str_parse(s in "[-+]?[0-9]{0,25}(\\.[0-9]{0,25})?") {
            let want = s.parse::<f64>().ok().map(f64::to_bits);
            prop_assert_eq!(parse_f64(s.as_bytes()).map(f64::to_bits), want);
        }

        #[test]
        fn fast_path_equals_str_parse_on_random_values(x in any::<f64>(), decimals in 0usize..20) {
            let s = format!("{x:.decimals$}");
            let want = s.parse::<f64>().ok().map(f64::to_bits);
            prop_assert_eq!(parse_f64(s.as_bytes()).map(f64::to_bits), want);
        }

        #[test]
        fn fast_path_agrees_with_the_general_path(
            bytes in data_stream(),
            points in proptest::collection::vec(any::<usize>(), 0..6),
            cfg in prop_oneof![Just(4096usize), Just(64), Just(30)]
                .prop_map(|max| ParserConfig { max_line_bytes: max, synth_period_ms: 10.0 }),
        ) {
            let general = run_general(cfg, &bytes);
            let whole = run(cfg, &[&bytes]);
            prop_assert_eq!(&whole, &general);
            prop_assert_eq!(&run(cfg, &split_at_points(&bytes, &points)), &general);
            // Bit for bit, -0 included (PartialEq on f64 says 0 == -0).
            let bits = |r: &Vec<Record>| -> Vec<u64> {
                r.iter().flat_map(|r| match r {
                    Record::Sample(s) => {
                        let mut v = vec![s.t_ms.to_bits()];
                        for x in [s.acc, s.gyro, s.mag].iter().flatten() {
                            v.extend(x.map(f64::to_bits));
                        }
                        v
                    }
                    Record::PoseRow(p) => [p.mag, p.acc].iter().flatten().flat_map(|x| x.map(f64::to_bits)).collect(),
                }).collect()
            };
            prop_assert_eq!(bits(&whole.0), bits(&general.0));
        }

        #[test]
        fn scan_number_equals_str_parse(s in "-?[0-9]{0,25}(\\.[0-9]{0,25})?") {
            if let (end, Some(x)) = scan_number(s.as_bytes(), 0) {
                prop_assert_eq!(end, s.len());
                prop_assert_eq!(Some(x.to_bits()), s.parse::<f64>().ok().map(f64::to_bits), "{}", s);
            }
        }

        #[test]
        fn scan_number_equals_str_parse_on_random_values(x in any::<f64>(), decimals in 0usize..25) {
            for s in [format!("{x:.decimals$}"), format!("{x}")] {
                let (end, got) = scan_number(s.as_bytes(), 0);
                if let Some(got) = got.filter(|_| end == s.len()) {
                    prop_assert_eq!(Some(got.to_bits()), s.parse::<f64>().ok().map(f64::to_bits), "{}", s);
                }
            }
        }

        #[test]
        fn write_sample_line_round_trips(
            t in any::<f64>(), sensor in 0u8..6,
            v in proptest::array::uniform9(any::<f64>()),
            present in proptest::array::uniform3(any::<bool>()),
        ) {
            let fin = |x: f64| if x.is_finite() { x } else { 1.0 };
            let vec3 = |i: usize| present[i].then(|| [fin(v[3 * i]), fin(v[3 * i + 1]), fin(v[3 * i + 2])]);
            let s = Sample { t_ms: fin(t), sensor, acc: vec3(0), gyro: vec3(1), mag: vec3(2) };
            let mut line = String::new();
            write_sample_line(&s, &mut line);
            prop_assert!(line.len() <= ParserConfig::default().max_line_bytes);
            let (recs, st, _) = run(ParserConfig::default(), &[line.as_bytes()]);
            prop_assert_eq!(st.rejected_lines, 0, "{}", line);
            prop_assert_eq!(recs, vec![Record::Sample(s)]);
        }
    }

    #[test]
    fn a_recorded_cut_counts_as_cut_off_like_a_live_break() {
        let mut live = Parser::default();
        let mut out = Vec::new();
        live.feed(b"0,0,0,0,9.8,0,0,0,20,0,-44\n1,0,0,0,9.", &mut out);
        assert!(live.break_line());
        live.feed(b"2,0,0,0,9.8,0,0,0,20,0,-44\n", &mut out);
        let mut replay = Parser::default();
        let mut out2 = Vec::new();
        replay.feed(b"0,0,0,0,9.8,0,0,0,20,0,-44\n1,0,0,0,9.\x18\n2,0,0,0,9.8,0,0,0,20,0,-44\n", &mut out2);
        assert_eq!(out, out2);
        assert_eq!(live.stats().rejected_by_reason, replay.stats().rejected_by_reason);
        assert_eq!(live.stats().rejected_by_reason.get(&RejectReason::CutOff), Some(&1));
    }
}

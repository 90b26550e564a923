//! Survey samples from CSV, read row by row (any file size, memory bounded
//! by the longest accepted line).
//!
//! The header, the first line that is neither blank nor a `#` comment, names
//! the columns: `x_m,y_m` and optionally `z_m` (0 when absent: planar data)
//! and `t_s`; then `bx,by,bz` (µT, world frame) for a vector map or
//! `b_total,b_vertical,b_horizontal` (µT) for a heading-free one. Other
//! columns are ignored, in any order. A row that cannot be read is counted by
//! its reason and skipped, never fatal.

use std::collections::BTreeMap;
use std::io::BufRead;

use serde::{Deserialize, Serialize};

use super::{MapKind, Quantity, Sample};

/// Longest line read, bytes; a longer one is skipped as `line_too_long`.
pub const MAX_LINE: usize = 64 * 1024;

/// Why a row was skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RowProblem {
    /// Fewer fields than the header's columns that are needed.
    MissingField,
    /// A needed field is not a number.
    NotANumber,
    /// A needed field is NaN or infinite.
    NotFinite,
    /// The line is longer than [`MAX_LINE`] bytes.
    LineTooLong,
    /// The line is not UTF-8 text.
    NotText,
}

impl RowProblem {
    pub fn name(self) -> &'static str {
        match self {
            RowProblem::MissingField => "missing_field",
            RowProblem::NotANumber => "not_a_number",
            RowProblem::NotFinite => "not_finite",
            RowProblem::LineTooLong => "line_too_long",
            RowProblem::NotText => "not_text",
        }
    }
}

/// A header that does not name the needed columns (the file is not survey samples).
#[derive(Debug, Clone, PartialEq)]
pub enum HeaderError {
    /// No header line at all (empty, or only comments).
    Empty,
    /// The header lacks columns; the text names them.
    Missing(String),
    /// An I/O error while reading.
    Io(String),
}

impl std::fmt::Display for HeaderError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            HeaderError::Empty => write!(f, "the file is empty (no header line)"),
            HeaderError::Missing(s) => write!(f, "{s}"),
            HeaderError::Io(s) => write!(f, "cannot read: {s}"),
        }
    }
}

/// Counts of the rows read and skipped.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RowCounts {
    /// Data rows seen (after the header, blank and comment lines excluded).
    pub rows: u64,
    /// Rows read as samples.
    pub good: u64,
    /// Rows skipped, by reason.
    pub skipped: BTreeMap<RowProblem, u64>,
    /// The first row (1-based line number) skipped for each reason.
    pub first_skipped_row: BTreeMap<RowProblem, u64>,
    /// The header's name of the column that made that first row unreadable
    /// (a field missing, not a number, or not finite), when there was one.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub first_skipped_column: BTreeMap<RowProblem, String>,
}

impl RowCounts {
    /// `"3 not_a_number (first at row 7, column bx), 1 line_too_long (first at row 9)"`.
    pub fn describe_skipped(&self) -> String {
        self.skipped
            .iter()
            .map(|(k, n)| {
                let col = self.first_skipped_column.get(k).map(|c| format!(", column {c}")).unwrap_or_default();
                format!(
                    "{n} {} (first at row {}{col})",
                    k.name(),
                    self.first_skipped_row.get(k).copied().unwrap_or(0)
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The skipped counts with string keys (for the map document).
    pub fn by_name(&self) -> BTreeMap<String, u64> {
        self.skipped
            .iter()
            .map(|(k, n)| (k.name().to_string(), *n))
            .collect()
    }
}

/// What a reader needs from the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Need {
    /// Positions only (points to predict at).
    Positions,
    /// Positions and the values of this kind (`None`: whichever the header names).
    Values(Option<MapKind>),
}

/// A streaming reader of sample rows.
pub struct SampleReader<R: BufRead> {
    input: R,
    cols: [usize; 3],
    z_col: Option<usize>,
    t_col: Option<usize>,
    vals: Option<[usize; 3]>,
    kind: Option<MapKind>,
    line: Vec<u8>,
    line_no: u64,
    /// The header's column names (lower case), to name a bad field.
    names: Vec<String>,
    pub counts: RowCounts,
    /// The text after [`PROVENANCE_PREFIX`] of a comment before the header
    /// (`rodcal survey` writes where its samples came from there, as JSON).
    pub provenance: Option<String>,
}

/// The start of the comment line in which `rodcal survey` names the
/// recording, calibration and positions its samples came from.
pub const PROVENANCE_PREFIX: &str = "# rodcal survey ";

/// Reads one line into `buf` (without its end), at most `MAX_LINE` bytes;
/// `Ok(None)` at the end, `Ok(Some(false))` for a line too long (skipped whole).
pub(crate) fn read_line<R: BufRead>(r: &mut R, buf: &mut Vec<u8>) -> std::io::Result<Option<bool>> {
    buf.clear();
    let mut any = false;
    let mut too_long = false;
    loop {
        let chunk = match r.fill_buf() {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if chunk.is_empty() {
            return Ok(if any { Some(!too_long) } else { None });
        }
        any = true;
        let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
            Some(i) => (i, true),
            None => (chunk.len(), false),
        };
        if !too_long {
            if buf.len() + take > MAX_LINE {
                too_long = true;
                buf.clear();
            } else {
                buf.extend_from_slice(&chunk[..take]);
            }
        }
        r.consume(if done { take + 1 } else { take });
        if done {
            if buf.last() == Some(&b'\r') {
                buf.pop();
            }
            return Ok(Some(!too_long));
        }
    }
}

impl<R: BufRead> SampleReader<R> {
    /// Reads the header.
    pub fn new(mut input: R, need: Need) -> Result<SampleReader<R>, HeaderError> {
        let mut line = Vec::new();
        let mut line_no = 0u64;
        let mut provenance = None;
        let header = loop {
            match read_line(&mut input, &mut line).map_err(|e| HeaderError::Io(e.to_string()))? {
                None => return Err(HeaderError::Empty),
                Some(ok) => {
                    line_no += 1;
                    let text = String::from_utf8_lossy(&line);
                    let t = text.trim().trim_start_matches('\u{feff}');
                    if !ok {
                        return Err(HeaderError::Missing(format!(
                            "row {line_no}: the header line is longer than {MAX_LINE} bytes"
                        )));
                    }
                    if let Some(p) = t.strip_prefix(PROVENANCE_PREFIX) {
                        provenance.get_or_insert_with(|| p.to_string());
                    }
                    if t.is_empty() || t.starts_with('#') {
                        continue;
                    }
                    break t.to_string();
                }
            }
        };
        let names: Vec<String> = header
            .split(',')
            .map(|s| s.trim().trim_matches('"').to_ascii_lowercase())
            .collect();
        let find = |n: &str| names.iter().position(|c| c == n);
        let (x, y) = match (find("x_m"), find("y_m")) {
            (Some(x), Some(y)) => (x, y),
            _ => {
                return Err(HeaderError::Missing(format!(
                    "row {line_no}: the header has no position columns x_m and y_m (it names: {})",
                    names.join(",")
                )))
            }
        };
        let z_col = find("z_m");
        let vec_cols = [Quantity::Bx, Quantity::By, Quantity::Bz].map(|q| find(q.column()));
        let hf_cols = MapKind::HeadingFree.quantities().map(|q| find(q.column()));
        let all = |c: [Option<usize>; 3]| -> Option<[usize; 3]> { Some([c[0]?, c[1]?, c[2]?]) };
        let (vals, kind) = match need {
            Need::Positions => (None, None),
            Need::Values(want) => {
                let pick = match want {
                    Some(MapKind::Vector) => all(vec_cols).map(|c| (c, MapKind::Vector)),
                    Some(MapKind::HeadingFree) => all(hf_cols).map(|c| (c, MapKind::HeadingFree)),
                    None => all(vec_cols)
                        .map(|c| (c, MapKind::Vector))
                        .or_else(|| all(hf_cols).map(|c| (c, MapKind::HeadingFree))),
                };
                match pick {
                    Some((c, k)) => (Some(c), Some(k)),
                    None => {
                        let wanted = match want {
                            Some(MapKind::HeadingFree) => "b_total,b_vertical,b_horizontal",
                            Some(MapKind::Vector) => "bx,by,bz",
                            None => "bx,by,bz (or b_total,b_vertical,b_horizontal)",
                        };
                        return Err(HeaderError::Missing(format!(
                            "row {line_no}: the header has no field columns {wanted} (it names: {})",
                            names.join(",")
                        )));
                    }
                }
            }
        };
        Ok(SampleReader {
            input,
            cols: [x, y, 0],
            z_col,
            t_col: find("t_s"),
            vals,
            kind,
            line,
            line_no,
            names,
            counts: RowCounts::default(),
            provenance,
        })
    }

    /// The kind of values the header names (None for positions only).
    pub fn kind(&self) -> Option<MapKind> {
        self.kind
    }

    /// Whether the file has a `z_m` column.
    pub fn has_z(&self) -> bool {
        self.z_col.is_some()
    }

    /// The line number of the last row read (1-based).
    pub fn line_number(&self) -> u64 {
        self.line_no
    }

    fn skip(&mut self, p: RowProblem, column: Option<usize>) {
        *self.counts.skipped.entry(p).or_insert(0) += 1;
        if !self.counts.first_skipped_row.contains_key(&p) {
            self.counts.first_skipped_row.insert(p, self.line_no);
            if let Some(name) = column.and_then(|c| self.names.get(c)) {
                self.counts.first_skipped_column.insert(p, name.clone());
            }
        }
    }

    /// The next good sample with its time (`t_s`, NaN when absent), skipping
    /// and counting bad rows; `Ok(None)` at the end.
    pub fn next_sample(&mut self) -> std::io::Result<Option<(Sample, f64)>> {
        loop {
            let ok = match read_line(&mut self.input, &mut self.line)? {
                None => return Ok(None),
                Some(ok) => ok,
            };
            self.line_no += 1;
            if !ok {
                self.counts.rows += 1;
                self.skip(RowProblem::LineTooLong, None);
                continue;
            }
            let text = match std::str::from_utf8(&self.line) {
                Ok(t) => t,
                Err(_) => {
                    self.counts.rows += 1;
                    self.skip(RowProblem::NotText, None);
                    continue;
                }
            };
            let t = text.trim();
            if t.is_empty() || t.starts_with('#') {
                continue;
            }
            self.counts.rows += 1;
            let fields: Vec<&str> = t.split(',').map(str::trim).collect();
            let mut wanted = vec![self.cols[0], self.cols[1]];
            wanted.extend(self.z_col);
            if let Some(v) = self.vals {
                wanted.extend(v);
            }
            let parse = |i: usize| -> Result<f64, RowProblem> {
                let f = fields.get(i).ok_or(RowProblem::MissingField)?;
                let v: f64 = f.parse().map_err(|_| RowProblem::NotANumber)?;
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(RowProblem::NotFinite)
                }
            };
            let got: Result<Vec<f64>, (RowProblem, usize)> = wanted.iter().map(|&i| parse(i).map_err(|p| (p, i))).collect();
            match got {
                Err((p, col)) => {
                    self.skip(p, Some(col));
                    continue;
                }
                Ok(v) => {
                    let z = if self.z_col.is_some() { v[2] } else { 0.0 };
                    let off = if self.z_col.is_some() { 3 } else { 2 };
                    let value_ut = if self.vals.is_some() {
                        [v[off], v[off + 1], v[off + 2]]
                    } else {
                        [0.0; 3]
                    };
                    let t_s = self
                        .t_col
                        .and_then(|i| fields.get(i))
                        .and_then(|f| f.parse::<f64>().ok())
                        .unwrap_or(f64::NAN);
                    self.counts.good += 1;
                    return Ok(Some((
                        Sample {
                            position_m: [v[0], v[1], z],
                            value_ut,
                        },
                        t_s,
                    )));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_read_and_bad_ones_counted_by_reason() {
        let text = "# survey\nt_s,x_m,y_m,z_m,bx,by,bz,extra\n0,1,2,0.5,10,20,-40,a\n1,1,2,0.5,x,20,-40\n2,1,nan,0.5,1,2,3\n3,1,2\n\n4,2,2,0.5,11,21,-41\n";
        let mut r = SampleReader::new(text.as_bytes(), Need::Values(None)).expect("header");
        assert_eq!(r.kind(), Some(MapKind::Vector));
        let (a, t) = r.next_sample().expect("io").expect("row");
        assert_eq!(a.position_m, [1.0, 2.0, 0.5]);
        assert_eq!(a.value_ut, [10.0, 20.0, -40.0]);
        assert_eq!(t, 0.0);
        let (b, _) = r.next_sample().expect("io").expect("row");
        assert_eq!(b.value_ut[0], 11.0);
        assert!(r.next_sample().expect("io").is_none());
        assert_eq!(r.counts.rows, 5);
        assert_eq!(r.counts.good, 2);
        assert_eq!(r.counts.skipped[&RowProblem::NotANumber], 1);
        assert_eq!(r.counts.skipped[&RowProblem::NotFinite], 1);
        assert_eq!(r.counts.skipped[&RowProblem::MissingField], 1);
        assert_eq!(r.counts.first_skipped_row[&RowProblem::NotANumber], 4);
        assert_eq!(r.counts.first_skipped_column[&RowProblem::NotANumber], "bx");
        assert_eq!(r.counts.first_skipped_column[&RowProblem::NotFinite], "y_m");
        assert_eq!(r.counts.first_skipped_column[&RowProblem::MissingField], "z_m");
        assert!(r.counts.describe_skipped().contains("1 not_a_number (first at row 4, column bx)"), "{}", r.counts.describe_skipped());
    }

    #[test]
    fn headers_without_the_columns_are_refused() {
        assert_eq!(
            SampleReader::new("".as_bytes(), Need::Positions).err(),
            Some(HeaderError::Empty)
        );
        assert!(matches!(
            SampleReader::new("a,b,bx,by,bz\n".as_bytes(), Need::Positions),
            Err(HeaderError::Missing(_))
        ));
        assert!(matches!(
            SampleReader::new("x_m,y_m\n".as_bytes(), Need::Values(None)),
            Err(HeaderError::Missing(_))
        ));
        let r = SampleReader::new(
            "x_m,y_m,b_total,b_vertical,b_horizontal\n".as_bytes(),
            Need::Values(None),
        )
        .expect("hf");
        assert_eq!(r.kind(), Some(MapKind::HeadingFree));
        assert!(!r.has_z());
    }

    #[test]
    fn a_line_longer_than_the_limit_is_skipped_without_being_kept() {
        let mut text = b"x_m,y_m,bx,by,bz\n".to_vec();
        text.extend(std::iter::repeat_n(b'7', 3 * MAX_LINE));
        text.extend(b"\n1,2,3,4,5\n");
        let mut r = SampleReader::new(&text[..], Need::Values(None)).expect("header");
        let (s, _) = r.next_sample().expect("io").expect("row");
        assert_eq!(s.position_m, [1.0, 2.0, 0.0]);
        assert_eq!(r.counts.skipped[&RowProblem::LineTooLong], 1);
    }
}

//! Survey samples from a corrected rod stream and a positions file: where the
//! rod was, joined with what its sensors measured there (docs/map.md,
//! `rodcal survey`).
//!
//! A positions file is CSV, one of two forms, named by its header:
//! - `t_ms,x_m,y_m[,heading_deg]`: the rod's floor position (m, world frame)
//!   at times on the rod's own clock (ms, the recording's `t_ms`), joined on
//!   time: a cycle between two rows gets the position (and heading) linearly
//!   between them; cycles are averaged in bins of [`JoinConfig::bin_ms`].
//! - `x_m,y_m[,heading_deg]`: one position per still pose (a still run of at
//!   least [`JoinConfig::min_still_ms`]), in the order of the poses; each
//!   pose's cycles are averaged.
//!
//! A file without a header is read as the first form. `heading_deg` is the
//! rod's heading, degrees anticlockwise from the world's `x` axis to the
//! levelled frame's `x` axis (see [`super::to_world`]). Without a heading
//! the horizontal direction of the field is not known, and the samples hold
//! only the heading-free quantities `|B|`, the vertical component and the
//! horizontal magnitude ([`crate::map::heading_free`]); nothing is invented.
//!
//! Each sensor `k` gives one sample at `(x, y, heights_m[k])`: its height on
//! the upright rod above the floor.

use std::collections::BTreeMap;
use std::io::BufRead;

use super::{to_world, ROW};
use crate::error::Result;
use crate::map::samples::{read_line, RowCounts, RowProblem};
use crate::map::{heading_free, MapKind, Sample};
use crate::{Error, ErrorKind, MAX_SENSORS};

/// One row of a positions file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionRow {
    /// Time on the rod's clock, ms (`None` in the one-per-pose form).
    pub t_ms: Option<f64>,
    /// Floor position, m, world frame.
    pub xy_m: [f64; 2],
    /// Heading of the levelled frame's `x` axis, degrees anticlockwise from
    /// the world's `x` axis.
    pub heading_deg: Option<f64>,
}

/// A positions file, read.
#[derive(Debug, Clone, PartialEq)]
pub struct Positions {
    /// Whether the rows carry times (joined on time) or not (one per pose).
    pub timed: bool,
    /// Whether the rows carry a heading.
    pub has_heading: bool,
    /// The good rows; timed rows sorted by time.
    pub rows: Vec<PositionRow>,
    /// Rows read and skipped, by reason.
    pub counts: RowCounts,
}

impl Positions {
    /// Reads a positions file. Bad rows are counted by reason and skipped;
    /// an empty file, a header without `x_m,y_m`, or no good row is an error.
    pub fn read(mut input: impl BufRead) -> Result<Positions> {
        let mut line = Vec::new();
        let mut line_no = 0u64;
        let mut counts = RowCounts::default();
        let skip = |counts: &mut RowCounts, p: RowProblem, row: u64| {
            *counts.skipped.entry(p).or_insert(0) += 1;
            counts.first_skipped_row.entry(p).or_insert(row);
        };
        // Columns: t, x, y, heading.
        let mut cols: Option<(Option<usize>, usize, usize, Option<usize>)> = None;
        let mut rows = Vec::new();
        let io = |e: std::io::Error| Error::new(ErrorKind::BadConfig, format!("positions: cannot read: {e}"));
        while let Some(ok) = read_line(&mut input, &mut line).map_err(io)? {
            line_no += 1;
            let text = match std::str::from_utf8(&line) {
                Ok(t) if ok => t.trim().trim_start_matches('\u{feff}'),
                _ => {
                    counts.rows += 1;
                    skip(&mut counts, if ok { RowProblem::NotText } else { RowProblem::LineTooLong }, line_no);
                    continue;
                }
            };
            if text.is_empty() || text.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = text.split(',').map(|f| f.trim().trim_matches('"')).collect();
            let (t, x, y, h) = match cols {
                Some(c) => c,
                None => {
                    let names: Vec<String> = fields.iter().map(|f| f.to_ascii_lowercase()).collect();
                    let find = |n: &str| names.iter().position(|c| c == n);
                    if names.iter().any(|n| n.parse::<f64>().is_err()) {
                        // A header.
                        let (Some(x), Some(y)) = (find("x_m"), find("y_m")) else {
                            return Err(Error::new(
                                ErrorKind::BadConfig,
                                format!(
                                    "positions: row {line_no}: the header has no x_m and y_m columns (t_ms,x_m,y_m[,heading_deg] or x_m,y_m[,heading_deg]; it names: {})",
                                    names.join(",")
                                ),
                            ));
                        };
                        cols = Some((find("t_ms"), x, y, find("heading_deg")));
                        continue;
                    }
                    // No header: t_ms,x_m,y_m[,heading_deg], as the first row shows.
                    let c = (Some(0), 1, 2, (fields.len() > 3).then_some(3));
                    cols = Some(c);
                    c
                }
            };
            counts.rows += 1;
            let parse = |i: usize| -> std::result::Result<f64, RowProblem> {
                let f = fields.get(i).filter(|f| !f.is_empty()).ok_or(RowProblem::MissingField)?;
                let v: f64 = f.parse().map_err(|_| RowProblem::NotANumber)?;
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(RowProblem::NotFinite)
                }
            };
            let row = (|| {
                Ok(PositionRow {
                    t_ms: t.map(parse).transpose()?,
                    xy_m: [parse(x)?, parse(y)?],
                    heading_deg: h.map(parse).transpose()?,
                })
            })();
            match row {
                Ok(r) => {
                    counts.good += 1;
                    rows.push(r);
                }
                Err(p) => skip(&mut counts, p, line_no),
            }
        }
        let Some((t, _, _, h)) = cols else {
            return Err(Error::new(ErrorKind::TooFewVectors, "positions: the file is empty (t_ms,x_m,y_m[,heading_deg] or x_m,y_m[,heading_deg])"));
        };
        if rows.is_empty() {
            let why = if counts.rows == 0 {
                "it has a header but no rows".to_string()
            } else {
                format!("none of its {} rows could be read ({})", counts.rows, counts.describe_skipped())
            };
            return Err(Error::new(ErrorKind::TooFewVectors, format!("positions: no usable position: {why}")));
        }
        let timed = t.is_some();
        if timed {
            rows.sort_by(|a, b| a.t_ms.unwrap_or(0.0).total_cmp(&b.t_ms.unwrap_or(0.0)));
        }
        Ok(Positions { timed, has_heading: h.is_some(), rows, counts })
    }

    /// Position (and heading) at time `t_ms`, linear between the rows around
    /// it (the heading along the shorter arc); `Err(true)` outside the rows'
    /// times, `Err(false)` inside a gap longer than `max_gap_ms`.
    fn at(&self, t_ms: f64, max_gap_ms: f64) -> std::result::Result<([f64; 2], Option<f64>), bool> {
        let t = |r: &PositionRow| r.t_ms.unwrap_or(f64::NAN);
        let (first, last) = match (self.rows.first(), self.rows.last()) {
            (Some(a), Some(b)) => (t(a), t(b)),
            _ => return Err(true),
        };
        if !(t_ms >= first && t_ms <= last) {
            return Err(true);
        }
        // The first row later than t_ms (or the last).
        let k = self.rows.partition_point(|r| t(r) <= t_ms).min(self.rows.len() - 1).max(1);
        let (p, q) = match (self.rows.get(k.saturating_sub(1)), self.rows.get(k)) {
            (Some(p), Some(q)) => (p, q),
            // One row only: t_ms equals its time.
            _ => return Ok((self.rows[0].xy_m, self.rows[0].heading_deg)),
        };
        let dt = t(q) - t(p);
        if dt > max_gap_ms {
            return Err(false);
        }
        let f = if dt > 0.0 { ((t_ms - t(p)) / dt).clamp(0.0, 1.0) } else { 0.0 };
        let xy = [p.xy_m[0] + f * (q.xy_m[0] - p.xy_m[0]), p.xy_m[1] + f * (q.xy_m[1] - p.xy_m[1])];
        let h = match (p.heading_deg, q.heading_deg) {
            (Some(a), Some(b)) => Some(a + f * ((b - a + 540.0).rem_euclid(360.0) - 180.0)),
            _ => None,
        };
        Ok((xy, h))
    }
}

/// Settings of the join.
#[derive(Debug, Clone, PartialEq)]
pub struct JoinConfig {
    /// Each sensor's height on the upright rod above the floor, m, by sensor
    /// id (the page's default: 0.2 to 1.7 m in steps of 0.3 m).
    pub heights_m: Vec<f64>,
    /// Timed positions: cycles are averaged in bins of this length, ms.
    pub bin_ms: f64,
    /// Timed positions: no position is interpolated between rows further
    /// apart than this, ms (a logger's drop-out is not walked through).
    pub max_gap_ms: f64,
    /// One position per pose: a still run must last this long to be a pose,
    /// ms (as the page records a point).
    pub min_still_ms: f64,
}

impl Default for JoinConfig {
    fn default() -> Self {
        JoinConfig { heights_m: vec![0.2, 0.5, 0.8, 1.1, 1.4, 1.7], bin_ms: 100.0, max_gap_ms: 5000.0, min_still_ms: 1500.0 }
    }
}

/// One survey sample with where it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurveySample {
    /// Mean time of its cycles on the rod's clock, s.
    pub t_s: f64,
    /// The sensor that measured it.
    pub sensor: usize,
    /// Position (m, world frame, z the sensor's height) and values (µT): the
    /// world-frame field `bx, by, bz` when the heading is known, else
    /// `b_total, b_vertical, b_horizontal`.
    pub sample: Sample,
}

/// Sums of the cycles of one bin or pose.
#[derive(Debug, Clone, Default)]
struct Sums {
    n: u64,
    t: f64,
    xy: [f64; 2],
    field: [[f64; 3]; MAX_SENSORS],
    field_n: [u64; MAX_SENSORS],
}

/// What the join did.
#[derive(Debug, Clone, PartialEq)]
pub struct Joined {
    /// Vector samples (heading known) or heading-free ones.
    pub kind: MapKind,
    /// The samples, in time order.
    pub samples: Vec<SurveySample>,
    /// Cycles that went into samples.
    pub cycles_used: u64,
    /// Timed positions: cycles before the first or after the last position.
    pub cycles_outside: u64,
    /// Timed positions: cycles in a gap of the positions longer than `max_gap_ms`.
    pub cycles_in_gap: u64,
    /// Still poses found (one-per-pose positions).
    pub poses: usize,
    /// Calibrated sensors with no height in the configuration (not used).
    pub sensors_without_height: Vec<usize>,
}

/// The join of corrected cycles (rows of [`super::SurveyStream::feed`]) with
/// positions, fed as the stream is read.
#[derive(Debug, Clone)]
pub struct Joiner {
    positions: Positions,
    cfg: JoinConfig,
    bins: BTreeMap<i64, Sums>,
    run: Option<Sums>,
    run_ms: f64,
    poses: Vec<Sums>,
    still_runs: usize,
    cycles_used: u64,
    cycles_outside: u64,
    cycles_in_gap: u64,
    no_height: [bool; MAX_SENSORS],
    first_cycle_ms: f64,
    last_cycle_ms: f64,
}

impl Joiner {
    /// A join with these positions. Heights must be finite.
    pub fn new(positions: Positions, cfg: JoinConfig) -> Result<Joiner> {
        if cfg.heights_m.is_empty() || cfg.heights_m.len() > MAX_SENSORS || !cfg.heights_m.iter().all(|h| h.is_finite()) {
            return Err(Error::new(ErrorKind::BadConfig, format!("sensor heights: 1 to {MAX_SENSORS} finite values, m")));
        }
        if !(cfg.bin_ms > 0.0 && cfg.max_gap_ms > 0.0 && cfg.min_still_ms >= 0.0) {
            return Err(Error::new(ErrorKind::BadConfig, "the bin and the largest gap must be positive, ms"));
        }
        Ok(Joiner {
            positions,
            cfg,
            bins: BTreeMap::new(),
            run: None,
            run_ms: 0.0,
            poses: Vec::new(),
            still_runs: 0,
            cycles_used: 0,
            cycles_outside: 0,
            cycles_in_gap: 0,
            no_height: [false; MAX_SENSORS],
            first_cycle_ms: f64::INFINITY,
            last_cycle_ms: f64::NEG_INFINITY,
        })
    }

    /// The heading-free or world-frame values of one sensor's levelled field.
    fn value(levelled: [f64; 3], heading_deg: Option<f64>) -> [f64; 3] {
        match heading_deg {
            Some(h) => to_world(&levelled, h),
            None => heading_free(levelled),
        }
    }

    fn add(&mut self, sums: &mut Sums, row: &[f64], xy: [f64; 2], heading: Option<f64>) {
        sums.n += 1;
        sums.t += row[0];
        sums.xy[0] += xy[0];
        sums.xy[1] += xy[1];
        for k in 0..MAX_SENSORS {
            let f = [row[3 + 3 * k], row[4 + 3 * k], row[5 + 3 * k]];
            if !f.iter().all(|v| v.is_finite()) {
                continue;
            }
            if k >= self.cfg.heights_m.len() {
                self.no_height[k] = true;
                continue;
            }
            let v = Self::value(f, heading);
            for (s, v) in sums.field[k].iter_mut().zip(v) {
                *s += v;
            }
            sums.field_n[k] += 1;
        }
        self.cycles_used += 1;
    }

    /// Adds rows of [`ROW`] values (`t_ms, still, still_for_ms`, then the
    /// six levelled fields).
    pub fn push(&mut self, rows: &[f64]) {
        for row in rows.chunks_exact(ROW) {
            let t = row[0];
            self.first_cycle_ms = self.first_cycle_ms.min(t);
            self.last_cycle_ms = self.last_cycle_ms.max(t);
            if self.positions.timed {
                match self.positions.at(t, self.cfg.max_gap_ms) {
                    Ok((xy, h)) => {
                        let t0 = self.positions.rows.first().and_then(|r| r.t_ms).unwrap_or(0.0);
                        let key = ((t - t0) / self.cfg.bin_ms).floor() as i64;
                        let mut b = self.bins.remove(&key).unwrap_or_default();
                        self.add(&mut b, row, xy, h);
                        self.bins.insert(key, b);
                    }
                    Err(true) => self.cycles_outside += 1,
                    Err(false) => self.cycles_in_gap += 1,
                }
            } else if row[1] == 1.0 {
                let mut r = self.run.take().unwrap_or_default();
                // Positions are given to the poses in order; the heading of a
                // pose is its position row's.
                let pose = self.positions.rows.get(self.poses.len()).copied();
                let (xy, h) = pose.map_or(([0.0; 2], None), |p| (p.xy_m, p.heading_deg));
                self.add(&mut r, row, xy, h);
                self.run_ms = row[2];
                self.run = Some(r);
            } else {
                self.end_run();
            }
        }
    }

    fn end_run(&mut self) {
        if let Some(r) = self.run.take() {
            self.still_runs += 1;
            if self.run_ms >= self.cfg.min_still_ms {
                self.poses.push(r);
            } else {
                // Too short to be a pose: its cycles are not used.
                self.cycles_used -= r.n;
            }
        }
        self.run_ms = 0.0;
    }

    /// The samples. An error when no cycle had a position: no overlap in
    /// time, or (one position per pose) a number of still poses that is not
    /// the number of positions.
    pub fn finish(mut self) -> Result<Joined> {
        self.end_run();
        let kind = if self.positions.has_heading { MapKind::Vector } else { MapKind::HeadingFree };
        let sums: Vec<Sums> = if self.positions.timed {
            if self.bins.is_empty() {
                let (a, b) = (self.positions.rows.first(), self.positions.rows.last());
                let span = |r: Option<&PositionRow>| r.and_then(|r| r.t_ms).unwrap_or(f64::NAN);
                let why = if self.cycles_used + self.cycles_outside + self.cycles_in_gap == 0 {
                    "the recording has no corrected cycle".to_string()
                } else if self.cycles_in_gap > 0 {
                    format!("every cycle falls in a gap of the positions longer than {} ms", self.cfg.max_gap_ms)
                } else {
                    format!(
                        "no overlap in time: the recording's cycles are at t_ms {} to {}, the positions at {} to {}",
                        self.first_cycle_ms,
                        self.last_cycle_ms,
                        span(a),
                        span(b)
                    )
                };
                return Err(Error::new(ErrorKind::Degenerate, format!("survey: no cycle has a position: {why}")));
            }
            std::mem::take(&mut self.bins).into_values().collect()
        } else {
            let (p, n) = (self.poses.len(), self.positions.rows.len());
            if p != n {
                return Err(Error::new(
                    ErrorKind::BadConfig,
                    format!(
                        "survey: the recording has {p} still pose(s) of at least {} s and the positions file {n} position(s): one position per still pose is needed (or give t_ms and join on time)",
                        self.cfg.min_still_ms / 1000.0
                    ),
                ));
            }
            std::mem::take(&mut self.poses)
        };
        let mut samples = Vec::new();
        for s in &sums {
            let n = s.n.max(1) as f64;
            for k in 0..self.cfg.heights_m.len().min(MAX_SENSORS) {
                if s.field_n[k] == 0 {
                    continue;
                }
                let c = s.field_n[k] as f64;
                samples.push(SurveySample {
                    t_s: s.t / n / 1000.0,
                    sensor: k,
                    sample: Sample {
                        position_m: [s.xy[0] / n, s.xy[1] / n, self.cfg.heights_m[k]],
                        value_ut: s.field[k].map(|v| v / c),
                    },
                });
            }
        }
        Ok(Joined {
            kind,
            samples,
            cycles_used: self.cycles_used,
            cycles_outside: self.cycles_outside,
            cycles_in_gap: self.cycles_in_gap,
            poses: if self.positions.timed { 0 } else { sums.len() },
            sensors_without_height: (0..MAX_SENSORS).filter(|&k| self.no_height[k]).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: f64, still: bool, still_for: f64, f: [f64; 3]) -> Vec<f64> {
        let mut r = vec![t, if still { 1.0 } else { 0.0 }, still_for];
        for _ in 0..MAX_SENSORS {
            r.extend(f);
        }
        r
    }

    #[test]
    fn positions_are_read_with_bad_rows_counted_by_reason() {
        let p = Positions::read("# log\nt_ms,x_m,y_m,heading_deg\n100,0,0,90\n0,1,2,0\nx,1,2,0\n5,nan,1,0\n6,1\n".as_bytes()).expect("read");
        assert!(p.timed && p.has_heading);
        assert_eq!(p.rows.len(), 2);
        assert_eq!(p.rows[0].t_ms, Some(0.0), "sorted by time");
        assert_eq!(p.counts.skipped[&RowProblem::NotANumber], 1);
        assert_eq!(p.counts.skipped[&RowProblem::NotFinite], 1);
        assert_eq!(p.counts.skipped[&RowProblem::MissingField], 1);
        let q = Positions::read("1.5,2,3\n".as_bytes()).expect("no header");
        assert!(q.timed && !q.has_heading);
        let r = Positions::read("x_m,y_m\n1,2\n".as_bytes()).expect("per pose");
        assert!(!r.timed);
        assert!(Positions::read("".as_bytes()).is_err());
        assert!(Positions::read("t_ms,x_m,y_m\n".as_bytes()).is_err());
        assert!(Positions::read("a,b\n1,2\n".as_bytes()).is_err());
    }

    #[test]
    fn cycles_take_the_position_between_rows_and_the_heading_turns_the_field() {
        let p = Positions::read("t_ms,x_m,y_m,heading_deg\n0,0,0,350\n1000,10,0,10\n".as_bytes()).expect("read");
        let mut j = Joiner::new(p, JoinConfig { bin_ms: 1000.0, ..JoinConfig::default() }).expect("join");
        j.push(&row(500.0, false, 0.0, [1.0, 0.0, -2.0]));
        j.push(&row(1500.0, false, 0.0, [1.0, 0.0, -2.0]));
        let out = j.finish().expect("finish");
        assert_eq!(out.kind, MapKind::Vector);
        assert_eq!(out.cycles_outside, 1);
        assert_eq!(out.samples.len(), MAX_SENSORS);
        let s = out.samples[0].sample;
        assert!((s.position_m[0] - 5.0).abs() < 1e-12 && s.position_m[2] == 0.2);
        // Heading 0 at the midpoint (350 → 10 along the shorter arc).
        assert!((s.value_ut[0] - 1.0).abs() < 1e-12 && s.value_ut[1].abs() < 1e-12 && s.value_ut[2] == -2.0);
    }

    #[test]
    fn one_position_per_still_pose() {
        let p = Positions::read("x_m,y_m\n1,1\n2,2\n".as_bytes()).expect("read");
        let mut j = Joiner::new(p.clone(), JoinConfig::default()).expect("join");
        let mut rows = Vec::new();
        for (k, t0) in [0.0, 5000.0].iter().enumerate() {
            for c in 0..100 {
                rows.extend(row(t0 + 20.0 * c as f64, true, 20.0 * c as f64, [3.0, 4.0, 10.0 * k as f64]));
            }
            rows.extend(row(t0 + 2500.0, false, 0.0, [0.0; 3]));
        }
        // A short still run is not a pose.
        rows.extend(row(9000.0, true, 100.0, [0.0; 3]));
        j.push(&rows);
        let out = j.finish().expect("finish");
        assert_eq!((out.poses, out.kind), (2, MapKind::HeadingFree));
        let last = out.samples.last().expect("sample").sample;
        assert_eq!(last.position_m, [2.0, 2.0, 1.7]);
        assert!((last.value_ut[0] - (125.0f64).sqrt()).abs() < 1e-12 && last.value_ut[1] == 10.0 && last.value_ut[2] == 5.0);
        let mut short = Joiner::new(p, JoinConfig::default()).expect("join");
        short.push(&rows[..100 * ROW]);
        assert!(short.finish().is_err(), "one pose, two positions");
    }
}

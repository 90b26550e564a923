//! The incremental engine: bytes in (any chunks), poses and the report out
//! at any moment. The page and `rodcal solve` run this same object.

use std::cell::RefCell;
use std::collections::VecDeque;

use crate::sorted_map::SortedMap;

use serde::{Deserialize, Serialize};

use crate::analysis::{self, Inputs, MagFit, MIN_MOTION_POINTS};
use crate::analysis::SolveConfig;
use crate::diagnose::{Health, Status};
use crate::error::{Error, ErrorKind, Result};
use crate::motion::{GyroPairs, MotionConfig, Thinned};
use crate::pose::{Cycle, CycleBuilder, Pose, PoseConfig, PoseDetector, PoseSource, SensorPose};
use crate::protocol::{Format, ParseStats, Parser, ParserConfig, PoseRow, Record, Sample};
use crate::report::{InputSummary, Report};
use crate::MAX_SENSORS;

/// All settings, each part documented where it is defined. `default()` and
/// `new()` are the same settings (a field missing from a deserialized config
/// takes its value from them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EngineConfig {
    pub parser: ParserConfig,
    pub pose: PoseConfig,
    pub motion: MotionConfig,
    pub solve: SolveConfig,
    /// Samples whose timestamps differ by at most this belong to one cycle, ms.
    pub cycle_tolerance_ms: f64,
}

impl EngineConfig {
    pub fn new() -> Self {
        EngineConfig {
            parser: ParserConfig::default(),
            pose: PoseConfig::default(),
            motion: MotionConfig::default(),
            solve: SolveConfig::default(),
            cycle_tolerance_ms: 2.0,
        }
    }
}

impl Default for EngineConfig {
    fn default() -> Self {
        EngineConfig::new()
    }
}

/// Counters shown live.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EngineStats {
    pub bytes: u64,
    pub lines: u64,
    pub comment_lines: u64,
    pub records: u64,
    pub samples_per_sensor: [u64; MAX_SENSORS],
    pub rejected_lines: u64,
    pub rejected_by_reason: SortedMap<String, u64>,
    pub format: Option<Format>,
    pub poses: usize,
    /// Poses found but not kept because [`MAX_POSES`] were held.
    pub poses_not_kept: u64,
    /// Poses recommended (13, as the paper): the page shows the count against it.
    pub pose_target: usize,
    /// Changes whenever the pose list changes.
    pub pose_revision: u64,
    /// Whether the pose of the still run in progress is in the list already.
    pub pose_open: bool,
    /// One sentence when the input looks wrong as a whole (most lines
    /// rejected: wrong baud rate, wrong firmware), else `null`.
    pub input_warning: Option<String>,
    pub timestamps_synthesized: bool,
    /// Cycles seen.
    pub cycles: u64,
}

/// The latest state of one sensor, for the live view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveSensor {
    pub sensor: usize,
    pub seen: bool,
    pub mag: Option<[f64; 3]>,
    pub acc: Option<[f64; 3]>,
    pub gyro: Option<[f64; 3]>,
    /// |mag|, µT.
    pub field_ut: Option<f64>,
    /// Angle between gravity and the sensor's z axis, degrees.
    pub tilt_deg: Option<f64>,
    /// |gyro|, deg/s.
    pub rate_dps: Option<f64>,
    pub still: bool,
    /// Worst of the three quantities: "ok", "missing", "dead", "saturated".
    pub status: Status,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Live {
    pub t_ms: Option<f64>,
    pub still: bool,
    pub still_for_ms: f64,
    pub sensors: Vec<LiveSensor>,
}

/// Unit directions for the coverage sphere, in the reference sensor's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Coverage {
    pub gravity: Vec<[f64; 3]>,
    pub field: Vec<[f64; 3]>,
    /// Field directions seen while turning (thinned, at most a few hundred).
    pub motion_field: Vec<[f64; 3]>,
    /// Empty regions of 100 equal-area ones, for gravity in the poses.
    pub gravity_gaps: u32,
    /// … and for the field, poses and motion together.
    pub field_gaps: u32,
    /// Which way to turn the rod next.
    pub hint: String,
}

/// Points kept for the live plot per sensor.
const TRACE_LEN: usize = 600;

/// Most poses kept. A calibration needs tens; past this the engine keeps
/// its memory flat on an endless stream and counts what it did not keep.
pub const MAX_POSES: usize = 500;

/// The whole state of a session that survives a reload: what
/// [`Engine::session`] gives and [`Engine::from_session`] takes back.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Session {
    schema: String,
    config: EngineConfig,
    poses: Vec<Pose>,
    next_id: u32,
    mag_thin: Vec<Thinned>,
    acc_thin: Vec<Thinned>,
    gyro: GyroPairs,
    gyro_segments: u64,
    health: Vec<[Health; 3]>,
    stats: ParseStats,
    format: Option<Format>,
    cycles: u64,
}

const SESSION_SCHEMA: &str = "rodcal.session/1";

/// Pose-table pose number → index in `poses` (a later pose wins).
fn table_index(poses: &[Pose]) -> SortedMap<u32, usize> {
    poses.iter().enumerate().filter(|(_, p)| p.source == PoseSource::Table).map(|(i, p)| (p.t_start_ms as u32, i)).collect()
}

/// One calibration session.
pub struct Engine {
    cfg: EngineConfig,
    parser: Parser,
    records: Vec<Record>,
    cycles: CycleBuilder,
    detector: PoseDetector,
    poses: Vec<Pose>,
    next_id: u32,
    /// Rows of a pose table, by pose number, until a pose is complete.
    table: SortedMap<u32, usize>,
    mag_thin: Vec<Thinned>,
    acc_thin: Vec<Thinned>,
    gyro: GyroPairs,
    gyro_segments: u64,
    gyro_turning: bool,
    health: Vec<[Health; 3]>,
    last: [Option<Sample>; MAX_SENSORS],
    last_cycle: Option<Cycle>,
    trace_t: VecDeque<f64>,
    trace_f: Vec<VecDeque<f64>>,
    n_cycles: u64,
    /// Poses found after [`MAX_POSES`] was reached.
    poses_not_kept: u64,
    /// The pose of the still run in progress (shown before the rod moves on),
    /// or 0 when it was removed by the user.
    open_pose: Option<u32>,
    /// Bumped whenever the pose list changes, so the page re-reads only then.
    revision: u64,
    /// Recent (lines, rejected, not_text) counts per fed chunk, covering at
    /// least the last [`INPUT_WINDOW_LINES`] lines: the input warning judges
    /// what arrives now, not the whole session.
    input_window: VecDeque<(u64, u64, u64)>,
    input_seen: (u64, u64, u64),
    /// The magnetometers' motion fits of the last report, with the sample
    /// count they were made at (the ellipsoid fit is the costly part).
    mag_fit_cache: RefCell<Vec<Option<(u64, Result<MagFit>)>>>,
    /// Stats carried over from a restored session (the parser restarts).
    base_stats: ParseStats,
    base_format: Option<Format>,
}

impl Default for Engine {
    fn default() -> Self {
        Engine::new(EngineConfig::new())
    }
}

fn add_stats(a: &ParseStats, b: &ParseStats) -> ParseStats {
    let mut s = a.clone();
    s.bytes += b.bytes;
    s.lines += b.lines;
    s.comment_lines += b.comment_lines;
    s.header_lines += b.header_lines;
    s.records += b.records;
    for i in 0..MAX_SENSORS {
        s.samples_per_sensor[i] += b.samples_per_sensor[i];
    }
    s.rejected_lines += b.rejected_lines;
    for (k, v) in &b.rejected_by_reason {
        *s.rejected_by_reason.or_insert(*k, 0) += v;
    }
    s.timestamps_synthesized |= b.timestamps_synthesized;
    s
}

impl Engine {
    pub fn new(cfg: EngineConfig) -> Self {
        Engine {
            cfg,
            parser: Parser::new(cfg.parser),
            records: Vec::new(),
            cycles: CycleBuilder::new(cfg.cycle_tolerance_ms),
            detector: PoseDetector::new(cfg.pose),
            poses: Vec::with_capacity(MAX_POSES),
            next_id: 1,
            table: SortedMap::new(),
            mag_thin: (0..MAX_SENSORS).map(|_| Thinned::new(cfg.motion.mag_voxel_ut, cfg.motion.max_voxels)).collect(),
            acc_thin: (0..MAX_SENSORS).map(|_| Thinned::new(cfg.motion.acc_voxel, cfg.motion.max_acc_voxels)).collect(),
            gyro: GyroPairs::new(),
            gyro_segments: 0,
            gyro_turning: false,
            health: vec![[Health::default(); 3]; MAX_SENSORS],
            last: [None; MAX_SENSORS],
            last_cycle: None,
            trace_t: VecDeque::new(),
            trace_f: vec![VecDeque::new(); MAX_SENSORS],
            n_cycles: 0,
            poses_not_kept: 0,
            open_pose: None,
            revision: 0,
            mag_fit_cache: RefCell::new(vec![None; MAX_SENSORS]),
            input_window: VecDeque::new(),
            input_seen: (0, 0, 0),
            base_stats: ParseStats::default(),
            base_format: None,
        }
    }

    pub fn config(&self) -> &EngineConfig {
        &self.cfg
    }

    /// Feeds bytes as they arrive. Never fails: bad lines are counted.
    pub fn feed(&mut self, bytes: &[u8]) {
        let mut recs = std::mem::take(&mut self.records);
        recs.clear();
        self.parser.feed(bytes, &mut recs);
        self.consume(&recs);
        self.records = recs;
        self.track_input();
    }

    fn track_input(&mut self) {
        let st = self.parser.stats();
        let not_text = st.rejected_by_reason.get(&crate::protocol::RejectReason::NotText).copied().unwrap_or(0);
        let now = (st.lines, st.rejected_lines, not_text);
        let d = (now.0 - self.input_seen.0, now.1 - self.input_seen.1, now.2 - self.input_seen.2);
        self.input_seen = now;
        if d.0 == 0 {
            return;
        }
        self.input_window.push_back(d);
        let mut total: u64 = self.input_window.iter().map(|w| w.0).sum();
        while let Some(&front) = self.input_window.front() {
            let excess = total.saturating_sub(INPUT_WINDOW_LINES);
            if excess == 0 {
                break;
            }
            if excess >= front.0 {
                total -= front.0;
                self.input_window.pop_front();
            } else {
                // Keep only the newest part of the oldest chunk, in proportion.
                let keep = front.0 - excess;
                let scale = |x: u64| x * keep / front.0;
                self.input_window[0] = (keep, scale(front.1), scale(front.2));
                break;
            }
        }
    }

    fn recent_input(&self) -> (u64, u64, u64) {
        self.input_window.iter().fold((0, 0, 0), |a, w| (a.0 + w.0, a.1 + w.1, a.2 + w.2))
    }

    /// End of input: parses a last unterminated line and closes the open
    /// cycle and still run (a recording that ends in a pose keeps it).
    pub fn finish(&mut self) {
        let mut recs = Vec::new();
        self.parser.finish(&mut recs);
        self.consume(&recs);
        if let Some(c) = self.cycles.flush() {
            self.on_cycle(c);
        }
        if let Some((sensors, t0, t1)) = self.detector.end_run() {
            self.close_run(sensors, t0, t1);
        }
        self.open_pose = None;
    }

    /// A break in the stream (port unplugged or closed): a partial line is
    /// dropped, not parsed. The still run goes on when data comes back.
    pub fn break_line(&mut self) -> bool {
        self.parser.break_line()
    }

    /// A still run ended: its final averages replace the provisional pose.
    fn close_run(&mut self, sensors: Vec<SensorPose>, t0: f64, t1: f64) {
        match self.open_pose.take() {
            Some(0) => {} // removed by the user while it was held
            Some(id) => self.set_pose(id, sensors, t0, t1),
            None => {
                self.add_pose(PoseSource::Auto, sensors, t0, t1);
            }
        }
    }

    /// Replaces a pose's averages (the pose of the still run in progress).
    fn set_pose(&mut self, id: u32, sensors: Vec<SensorPose>, t0: f64, t1: f64) {
        if let Some(p) = self.poses.iter_mut().find(|p| p.id == id) {
            p.sensors = sensors;
            p.t_start_ms = t0;
            p.t_end_ms = t1;
            self.revision += 1;
        }
    }

    /// Shows a still run as a pose once it is long enough, and refreshes it
    /// now and then (every 32 cycles) while the rod stays still.
    fn update_open_pose(&mut self) {
        match self.open_pose {
            Some(0) => {}
            Some(id) => {
                if self.n_cycles % 32 == 0 {
                    if let Some((sensors, t0, t1)) = self.detector.provisional() {
                        self.set_pose(id, sensors, t0, t1);
                    }
                }
            }
            None => {
                if let Some((sensors, t0, t1)) = self.detector.provisional() {
                    let id = self.add_pose(PoseSource::Auto, sensors, t0, t1);
                    self.open_pose = Some(id);
                }
            }
        }
    }

    fn consume(&mut self, recs: &[Record]) {
        for r in recs {
            match r {
                Record::Sample(s) => {
                    if let Some(slot) = self.last.get_mut(s.sensor as usize) {
                        *slot = Some(*s);
                    }
                    if let Some(c) = self.cycles.push(*s) {
                        self.on_cycle(c);
                    }
                }
                Record::PoseRow(row) => self.on_pose_row(row),
            }
        }
    }

    fn on_cycle(&mut self, c: Cycle) {
        self.n_cycles += 1;
        let mut turning = false;
        for (k, s) in c.samples.iter().enumerate() {
            let Some(s) = s else { continue };
            if let Some(m) = &s.mag {
                self.health[k][0].add(m);
                self.mag_thin[k].add(m);
            }
            if let Some(a) = &s.acc {
                self.health[k][1].add(a);
            }
            if let Some(g) = &s.gyro {
                self.health[k][2].add(g);
                turning |= (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt() >= self.cfg.motion.min_rate_dps;
            }
            if let Some(a) = &s.acc {
                if self.detector.sensor_still(&c, k) {
                    self.acc_thin[k].add(a);
                }
            }
        }
        if turning && !self.gyro_turning {
            self.gyro_segments += 1;
        }
        self.gyro_turning = turning;
        self.gyro.add_cycle(&c, self.cfg.motion.min_rate_dps);
        self.trace_t.push_back(c.t_ms);
        for k in 0..MAX_SENSORS {
            let f = c.samples[k].and_then(|s| s.mag).map(|m| (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt());
            self.trace_f[k].push_back(f.unwrap_or(f64::NAN));
            if self.trace_f[k].len() > TRACE_LEN {
                self.trace_f[k].pop_front();
            }
        }
        if self.trace_t.len() > TRACE_LEN {
            self.trace_t.pop_front();
        }
        if let Some((sensors, t0, t1)) = self.detector.push(&c) {
            self.close_run(sensors, t0, t1);
        } else if self.detector.is_still() {
            self.update_open_pose();
        } else {
            self.open_pose = None;
        }
        self.last_cycle = Some(c);
    }

    fn on_pose_row(&mut self, row: &PoseRow) {
        let sp = SensorPose {
            sensor: row.sensor,
            n: 1,
            acc: row.acc,
            acc_std: None,
            mag: row.mag,
            mag_std: None,
            gyro: None,
            gyro_std: None,
        };
        if let Some(m) = &row.mag {
            self.health[row.sensor as usize % MAX_SENSORS][0].add(m);
        }
        if let Some(a) = &row.acc {
            self.health[row.sensor as usize % MAX_SENSORS][1].add(a);
        }
        match self.table.get(&row.pose).and_then(|&i| self.poses.get_mut(i)) {
            Some(p) => {
                p.sensors.retain(|s| s.sensor != row.sensor);
                p.sensors.push(sp);
                // At most six: an insertion step keeps them in sensor order.
                let mut j = p.sensors.len() - 1;
                while j > 0 && p.sensors[j - 1].sensor > p.sensors[j].sensor {
                    p.sensors.swap(j - 1, j);
                    j -= 1;
                }
            }
            None => {
                let t = row.pose as f64;
                if self.add_pose(PoseSource::Table, vec![sp], t, t) != 0 {
                    self.table.insert(row.pose, self.poses.len() - 1);
                }
            }
        }
    }

    fn add_pose(&mut self, source: PoseSource, sensors: Vec<SensorPose>, t0: f64, t1: f64) -> u32 {
        if self.poses.len() >= MAX_POSES {
            self.poses_not_kept += 1;
            return 0;
        }
        let id = self.next_id;
        self.next_id += 1;
        self.poses.push(Pose { id, source, t_start_ms: t0, t_end_ms: t1, sensors });
        self.revision += 1;
        id
    }

    /// Averages the last second of data into a pose ("Capture pose").
    pub fn capture_pose(&mut self) -> Result<u32> {
        let (sensors, t0, t1) = self
            .detector
            .capture()
            .ok_or_else(|| Error::new(ErrorKind::NoRecentData, "connect the rod or start the demo first"))?;
        if self.poses.len() >= MAX_POSES {
            return Err(Error::new(ErrorKind::TooManyPoses, format!("already {MAX_POSES} poses: remove some first")));
        }
        Ok(self.add_pose(PoseSource::Manual, sensors, t0, t1))
    }

    /// Removes a pose; `false` if there is none with that id.
    pub fn remove_pose(&mut self, id: u32) -> bool {
        let before = self.poses.len();
        self.poses.retain(|p| p.id != id);
        if self.open_pose == Some(id) {
            self.open_pose = Some(0);
        }
        self.revision += 1;
        self.table = table_index(&self.poses);
        self.poses.len() != before
    }

    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    fn parse_stats(&self) -> ParseStats {
        add_stats(&self.base_stats, self.parser.stats())
    }

    pub fn stats(&self) -> EngineStats {
        let p = self.parse_stats();
        EngineStats {
            bytes: p.bytes,
            lines: p.lines,
            comment_lines: p.comment_lines,
            records: p.records,
            samples_per_sensor: p.samples_per_sensor,
            rejected_lines: p.rejected_lines,
            rejected_by_reason: p
                .rejected_by_reason
                .iter()
                .map(|(k, v)| (k.as_str().to_string(), *v))
                .collect(),
            format: self.parser.format().or(self.base_format),
            poses: self.poses.len(),
            poses_not_kept: self.poses_not_kept,
            pose_target: self.cfg.solve.min_poses,
            pose_revision: self.revision,
            pose_open: matches!(self.open_pose, Some(id) if id != 0),
            input_warning: input_warning(self.recent_input()).map(String::from),
            timestamps_synthesized: p.timestamps_synthesized,
            cycles: self.n_cycles,
        }
    }

    pub fn live(&self) -> Live {
        let sensors = (0..MAX_SENSORS)
            .map(|k| {
                let s = self.last[k];
                // hypot: no overflow to infinity for huge (still finite) readings.
                let norm = |v: &[f64; 3]| Some(v[0].hypot(v[1]).hypot(v[2])).filter(|n| n.is_finite());
                let h = &self.health[k];
                let lim = self.cfg.solve.limits.as_array();
                let statuses = [h[0].status(lim[0]), h[1].status(lim[1]), h[2].status(lim[2])];
                let status = if s.is_none() {
                    Status::Missing
                } else if statuses.contains(&Status::Dead) {
                    Status::Dead
                } else if statuses.contains(&Status::Saturated) {
                    Status::Saturated
                } else {
                    Status::Ok
                };
                LiveSensor {
                    sensor: k,
                    seen: s.is_some(),
                    mag: s.and_then(|s| s.mag),
                    acc: s.and_then(|s| s.acc),
                    gyro: s.and_then(|s| s.gyro),
                    field_ut: s.and_then(|s| s.mag).and_then(|m| norm(&m)),
                    tilt_deg: s.and_then(|s| s.acc).and_then(|a| {
                        let n = norm(&a)?;
                        (n > 0.0).then(|| (a[2] / n).clamp(-1.0, 1.0).acos().to_degrees())
                    }),
                    rate_dps: s.and_then(|s| s.gyro).and_then(|g| norm(&g)),
                    still: self.last_cycle.as_ref().is_some_and(|c| c.samples[k].is_some() && self.detector.sensor_still(c, k)),
                    status,
                }
            })
            .collect();
        Live {
            t_ms: self.last_cycle.map(|c| c.t_ms),
            still: self.detector.is_still(),
            still_for_ms: self.detector.still_for_ms(),
            sensors,
        }
    }

    /// The recent field magnitudes per sensor (µT, NaN where absent) and
    /// their timestamps, oldest first.
    pub fn trace(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        (self.trace_t.iter().copied().collect(), self.trace_f.iter().map(|d| d.iter().copied().collect()).collect())
    }

    fn input_summary(&self) -> InputSummary {
        let p = self.parse_stats();
        InputSummary {
            format: self.parser.format().or(self.base_format),
            bytes: p.bytes,
            lines: p.lines,
            samples_per_sensor: p.samples_per_sensor.to_vec(),
            rejected_lines: p.rejected_lines,
            rejected_by_reason: p.rejected_by_reason,
            timestamps_synthesized: p.timestamps_synthesized,
        }
    }

    /// The full report against `reference`, every fit on all the data.
    pub fn report(&self, reference: usize) -> Result<Report> {
        self.report_with(reference, 0.0)
    }

    /// The report for a live view: a magnetometer's motion fit is reused
    /// until its sensor's samples have grown by `max_stale` (a fraction,
    /// e.g. 0.05) since it was made, so a re-solve on every new pose stays
    /// cheap. Exports use [`Engine::report`].
    pub fn report_live(&self, reference: usize, max_stale: f64) -> Result<Report> {
        self.report_with(reference, max_stale)
    }

    fn mag_fits(&self, max_stale: f64) -> Vec<Option<Result<MagFit>>> {
        let mut cache = self.mag_fit_cache.borrow_mut();
        (0..MAX_SENSORS)
            .map(|k| {
                let t = &self.mag_thin[k];
                if t.len() < MIN_MOTION_POINTS {
                    return None;
                }
                let fresh = matches!(&cache[k], Some((n, _)) if t.samples >= *n && (t.samples - n) as f64 <= max_stale * *n as f64);
                if !fresh {
                    let (pts, counts) = t.points_with_counts();
                    cache[k] = Some((t.samples, analysis::fit_magnetometer(&pts, Some(&counts), "motion", &self.cfg.solve)));
                }
                cache[k].as_ref().map(|(_, r)| r.clone())
            })
            .collect()
    }

    fn report_with(&self, reference: usize, max_stale: f64) -> Result<Report> {
        if reference >= MAX_SENSORS {
            return Err(Error::new(ErrorKind::NoSuchSensor, format!("reference sensor {reference} is not in 0..{MAX_SENSORS}")));
        }
        let input = self.input_summary();
        // The report judges the whole input (it must not depend on how the
        // bytes were chunked); the live stats judge the recent lines.
        let not_text = input.rejected_by_reason.get(&crate::protocol::RejectReason::NotText).copied().unwrap_or(0);
        let input_warning = input_warning((input.lines, input.rejected_lines, not_text));
        let inputs = Inputs {
            poses: &self.poses,
            mag_thin: &self.mag_thin,
            acc_thin: &self.acc_thin,
            gyro: &self.gyro,
            gyro_segments: self.gyro_segments,
            health: &self.health,
            input,
            mag_fits: &self.mag_fits(max_stale),
        };
        let mut r = analysis::analyse(&inputs, reference, &self.cfg.solve)?;
        if self.poses_not_kept > 0 {
            r.warnings.push(crate::report::Warning::new(
                crate::report::WarningCode::PoseLimit,
                None,
                None,
                format!(
                    "{} more poses were found after the first {MAX_POSES} and not kept; start a new session for a new calibration.",
                    self.poses_not_kept
                ),
            ));
        }
        for p in self.poses.iter().filter(|p| p.source == PoseSource::Manual) {
            let moving = p.sensors.iter().any(|s| {
                let acc = s.acc_std.map(|d| (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()).unwrap_or(0.0);
                let rate = s.gyro.map(|g| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt()).unwrap_or(0.0);
                acc > self.cfg.pose.acc_still || rate > 2.0 * self.cfg.pose.gyro_still_dps
            });
            if moving {
                r.warnings.push(crate::report::Warning::new(
                    crate::report::WarningCode::PoseNotStill,
                    None,
                    None,
                    format!("Pose {} was captured while the rod moved; remove it and capture again with the rod at rest.", p.id),
                ));
            }
        }
        if let Some(msg) = input_warning {
            r.warnings.insert(
                0,
                crate::report::Warning::new(crate::report::WarningCode::InputRejected, None, None, msg.into()),
            );
        }
        Ok(r)
    }

    /// Directions for the coverage sphere and a hint where to turn next.
    pub fn coverage(&self, reference: usize) -> Coverage {
        let unit = |v: [f64; 3]| {
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            (n > 0.0 && n.is_finite()).then(|| [v[0] / n, v[1] / n, v[2] / n])
        };
        let k = reference.min(MAX_SENSORS - 1);
        let gravity: Vec<[f64; 3]> = self.poses.iter().filter_map(|p| p.sensor(k)?.acc.and_then(unit)).collect();
        let field: Vec<[f64; 3]> = self.poses.iter().filter_map(|p| p.sensor(k)?.mag.and_then(unit)).collect();
        // The motion field, centred on the middle of its extent (a rough
        // hard-iron estimate that keeps the sphere readable).
        let pts = self.mag_thin[k].points();
        let mut motion_field = Vec::new();
        if !pts.is_empty() {
            let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for p in &pts {
                for i in 0..3 {
                    lo[i] = lo[i].min(p[i]);
                    hi[i] = hi[i].max(p[i]);
                }
            }
            let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
            let step = (pts.len() / 400).max(1);
            motion_field = pts.iter().step_by(step).filter_map(|p| unit([p.x - c[0], p.y - c[1], p.z - c[2]])).collect();
        }
        let gaps = |v: &[[f64; 3]]| {
            let mut seen = [false; 100];
            for u in v {
                seen[crate::solve::ellipsoid::region(&crate::solve::v3(*u))] = true;
            }
            seen.iter().filter(|s| !**s).count() as u32
        };
        let gravity_gaps = gaps(&gravity);
        let mut all_field = field.clone();
        all_field.extend(motion_field.iter().copied());
        let field_gaps = gaps(&all_field);
        let hint = hint(&gravity, self.cfg.solve.min_poses);
        Coverage { gravity, field, motion_field, gravity_gaps, field_gaps, hint }
    }

    /// The session as JSON text (poses, thinned motion data, counters).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn session_json(&self) -> String {
        serde_json::to_string(&self.session()).unwrap_or_default()
    }

    /// A new engine from [`Engine::session_json`] text.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn restore(json: &str) -> Result<Engine> {
        let s: Session = serde_json::from_str(json).map_err(|e| Error::new(ErrorKind::BadSession, e.to_string()))?;
        Engine::from_session(s)
    }

    /// The session state (poses, thinned motion data, counters).
    pub fn session(&self) -> Session {
        Session {
            schema: SESSION_SCHEMA.into(),
            config: self.cfg,
            poses: self.poses.clone(),
            next_id: self.next_id,
            mag_thin: self.mag_thin.clone(),
            acc_thin: self.acc_thin.clone(),
            gyro: self.gyro.clone(),
            gyro_segments: self.gyro_segments,
            health: self.health.clone(),
            stats: self.parse_stats(),
            format: self.parser.format().or(self.base_format),
            cycles: self.n_cycles,
        }
    }

    /// A new engine from a [`Session`]; fails on a damaged one.
    pub fn from_session(s: Session) -> Result<Engine> {
        if s.schema != SESSION_SCHEMA {
            return Err(Error::new(ErrorKind::BadSession, format!("unknown session schema {:?}", s.schema)));
        }
        if s.mag_thin.len() != MAX_SENSORS || s.acc_thin.len() != MAX_SENSORS || s.health.len() != MAX_SENSORS {
            return Err(Error::new(ErrorKind::BadSession, "session holds the wrong number of sensors"));
        }
        if s.poses.len() > MAX_POSES {
            return Err(Error::new(ErrorKind::BadSession, format!("session holds more than {MAX_POSES} poses")));
        }
        if s.poses.iter().any(|p| p.sensors.iter().any(|sp| sp.sensor as usize >= MAX_SENSORS)) {
            return Err(Error::new(ErrorKind::BadSession, "session holds a sensor id out of range"));
        }
        let mut e = Engine::new(s.config);
        e.poses = s.poses;
        e.next_id = s.next_id.max(e.poses.iter().map(|p| p.id + 1).max().unwrap_or(1));
        e.mag_thin = s.mag_thin;
        e.acc_thin = s.acc_thin;
        e.gyro = s.gyro;
        e.gyro_segments = s.gyro_segments;
        e.health = s.health;
        e.base_stats = s.stats;
        e.base_format = s.format;
        e.n_cycles = s.cycles;
        e.table = table_index(&e.poses);
        Ok(e)
    }
}

/// Lines the input warning looks back over.
const INPUT_WINDOW_LINES: u64 = 200;

/// The input looks wrong: most of (at least 20) recent lines rejected.
/// Lines of noise, as a wrong baud rate gives, are mostly `not_text`; cut
/// into lines at random, they also come out too short or too long.
fn input_warning((lines, rejected, not_text): (u64, u64, u64)) -> Option<&'static str> {
    if lines < 20 || rejected * 2 <= lines {
        return None;
    }
    Some(if not_text * 3 >= rejected {
        "Most lines received are not text: check the baud rate (the rod sends at 115200 by default) and that the right port is open."
    } else {
        "Most lines received were rejected: check the baud rate and that the firmware prints the rod protocol (docs/protocol.md)."
    })
}

/// Which way to turn next: the direction (in the reference sensor's frame)
/// farthest from every gravity direction seen so far.
fn hint(gravity: &[[f64; 3]], target: usize) -> String {
    if gravity.is_empty() {
        return "Hold the rod still in a first pose; poses are captured when it is still for a second.".into();
    }
    // Candidate directions: the six axes and the eight diagonals.
    let mut best: Option<([f64; 3], f64)> = None;
    let names = ["+X", "−X", "+Y", "−Y", "+Z", "−Z"];
    let mut cands: Vec<([f64; 3], String)> = Vec::new();
    for i in 0..3 {
        for (si, sgn) in [1.0, -1.0].into_iter().enumerate() {
            let mut v = [0.0; 3];
            v[i] = sgn;
            cands.push((v, names[2 * i + si].to_string()));
        }
    }
    let mut best_name = String::new();
    for (c, name) in &cands {
        let nearest = gravity
            .iter()
            .map(|g| (g[0] * c[0] + g[1] * c[1] + g[2] * c[2]).clamp(-1.0, 1.0).acos().to_degrees())
            .fold(f64::INFINITY, f64::min);
        if best.is_none_or(|(_, d)| nearest > d) {
            best = Some((*c, nearest));
            best_name = name.clone();
        }
    }
    let n = gravity.len();
    match best {
        Some((_, d)) if d > 45.0 => format!(
            "Next: turn the rod so that gravity points along the reference sensor's {best_name} axis (no pose within {d:.0}° of it yet)."
        ),
        _ if n < target => format!("Good spread of directions. {} more poses to reach {target}: keep turning the rod between them.", target - n),
        _ => "Directions are well covered; more poses only lower the uncertainty.".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(t: f64, k: usize, acc: [f64; 3], gyro: [f64; 3], mag: [f64; 3]) -> String {
        format!(
            "{t},{k},{},{},{},{},{},{},{},{},{}\n",
            acc[0], acc[1], acc[2], gyro[0], gyro[1], gyro[2], mag[0], mag[1], mag[2]
        )
    }

    #[test]
    fn counts_and_live_view() {
        let mut e = Engine::default();
        let mut s = String::from("t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz\n");
        for i in 0..50 {
            for k in 0..6 {
                s += &line(i as f64 * 10.0, k, [0.0, 0.0, 9.8], [0.1, 0.0, 0.0], [20.0, 0.0, -44.0]);
            }
        }
        s += "garbage\n";
        e.feed(s.as_bytes());
        e.finish();
        let st = e.stats();
        assert_eq!(st.samples_per_sensor, [50; 6]);
        assert_eq!(st.rejected_lines, 1);
        let live = e.live();
        assert!(live.sensors.iter().all(|s| s.seen));
        assert!((live.sensors[0].field_ut.expect("field") - 48.34).abs() < 0.01);
        assert!(live.sensors[0].tilt_deg.expect("tilt") < 1e-9);
        let (t, f) = e.trace();
        assert_eq!(t.len(), 50);
        assert_eq!(f[3].len(), 50);
    }

    #[test]
    fn capture_and_remove() {
        let mut e = Engine::default();
        assert_eq!(e.capture_pose().expect_err("no data yet").kind, ErrorKind::NoRecentData);
        let mut s = String::new();
        for i in 0..20 {
            for k in 0..2 {
                s += &line(i as f64 * 10.0, k, [0.0, 0.0, 9.8], [0.0; 3], [20.0, 0.0, -44.0]);
            }
        }
        e.feed(s.as_bytes());
        let id = e.capture_pose().expect("captured");
        assert_eq!(e.poses().len(), 1);
        assert_eq!(e.poses()[0].source, PoseSource::Manual);
        assert!(e.remove_pose(id));
        assert!(!e.remove_pose(id));
        assert!(e.poses().is_empty());
    }

    #[test]
    fn a_capture_past_the_cap_is_too_many_poses() {
        let mut e = Engine::default();
        let mut s = String::new();
        for i in 0..20 {
            s += &line(i as f64 * 10.0, 0, [0.0, 0.0, 9.8], [0.0; 3], [20.0, 0.0, -44.0]);
        }
        e.feed(s.as_bytes());
        for _ in 0..MAX_POSES {
            e.capture_pose().expect("room for it");
        }
        assert_eq!(e.capture_pose().expect_err("the 501st").kind, ErrorKind::TooManyPoses);
        assert_eq!(e.poses().len(), MAX_POSES);
    }

    #[test]
    fn default_config_is_new() {
        assert_eq!(EngineConfig::default(), EngineConfig::new());
        assert_eq!(EngineConfig::default().cycle_tolerance_ms, 2.0);
        // A config with fields missing takes them from the same defaults.
        let partial: EngineConfig = serde_json::from_str("{}").expect("empty config");
        assert_eq!(partial, EngineConfig::new());
    }

    #[test]
    fn session_round_trip() {
        let mut e = Engine::default();
        let mut s = String::new();
        for i in 0..300 {
            for k in 0..3 {
                s += &line(i as f64 * 10.0, k, [0.0, 0.0, 9.8], [0.0; 3], [20.0, 0.0, -44.0]);
            }
        }
        e.feed(s.as_bytes());
        e.finish();
        assert_eq!(e.poses().len(), 1);
        let j = e.session_json();
        let r = Engine::restore(&j).expect("restores");
        assert_eq!(r.poses(), e.poses());
        assert_eq!(r.stats().samples_per_sensor, e.stats().samples_per_sensor);
        assert!(Engine::restore("{").is_err());
        assert!(Engine::restore("{\"schema\": 3}").is_err());
    }

    #[test]
    fn a_restored_pose_table_is_indexed_and_too_many_poses_are_refused() {
        let mut e = Engine::default();
        e.feed(b"pose,sensor,mx,my,mz,ax,ay,az\n4,0,34.5,14.3,25.9,2.0,-9.0,-2.6\n2,0,18.0,19.6,30.3,6.2,-5.7,-4.7\n");
        let r = Engine::restore(&e.session_json()).expect("restores");
        // More rows of the same poses after the restore (a second file of
        // the table, say) go to those poses.
        let mut r2 = r;
        r2.feed(b"pose,sensor,mx,my,mz,ax,ay,az\n4,1,34.0,14.0,26.0,2.0,-9.0,-2.6\n2,1,18.0,19.0,30.0,6.0,-5.0,-4.0\n");
        r2.finish();
        assert_eq!(r2.poses().len(), 2);
        assert!(r2.poses().iter().all(|p| p.sensors.len() == 2));

        let mut v: serde_json::Value = serde_json::from_str(&e.session_json()).expect("json");
        let pose = v["poses"][0].clone();
        v["poses"] = serde_json::Value::Array(vec![pose; MAX_POSES + 1]);
        let err = Engine::restore(&v.to_string()).err().expect("refused");
        assert_eq!(err.kind, ErrorKind::BadSession);
        assert!(err.to_string().contains("more than 500 poses"), "{err}");
    }

    #[test]
    fn pose_table_rows_make_poses() {
        let mut e = Engine::default();
        e.feed(b"pose,sensor,mx,my,mz,ax,ay,az\n1,0,34.55,14.39,25.91,2.04,-9.03,-2.63\n1,1,34.0,14.0,26.0,2.0,-9.0,-2.6\n2,0,18.06,19.63,30.36,6.29,-5.77,-4.78\n");
        e.finish();
        assert_eq!(e.poses().len(), 2);
        assert_eq!(e.poses()[0].sensors.len(), 2);
        assert_eq!(e.poses()[0].source, PoseSource::Table);
    }

    #[test]
    fn poses_are_capped_and_counted() {
        let mut e = Engine::default();
        let mut t = String::from("pose,sensor,mx,my,mz,ax,ay,az\n");
        for i in 0..(MAX_POSES + 5) {
            let a = i as f64 * 0.7;
            for k in 0..2 {
                t += &format!("{i},{k},{},{},{},{},{},9.0\n", 40.0 * a.cos(), 40.0 * a.sin(), 10.0 + k as f64, a.sin(), a.cos());
            }
        }
        e.feed(t.as_bytes());
        e.finish();
        assert_eq!(e.poses().len(), MAX_POSES);
        // Two rows per pose beyond the cap, none merged into kept poses.
        assert_eq!(e.stats().poses_not_kept, 10);
        assert!(e.poses().iter().all(|p| p.sensors.len() == 2));
        let r = e.report(0).expect("report");
        assert!(r.warnings.iter().any(|w| w.code == "pose_limit"));
    }

    #[test]
    fn noise_says_check_the_baud_rate() {
        let mut e = Engine::default();
        let mut x: u32 = 12345;
        let noise: Vec<u8> = (0..60_000)
            .map(|_| {
                x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                (x >> 16) as u8
            })
            .collect();
        e.feed(&noise);
        let w = e.stats().input_warning.expect("a warning");
        assert!(w.contains("check the baud rate"), "{w}");
        let mut ok = Engine::default();
        ok.feed(b"0,0,0,0,9.8,0,0,0,20,0,-44\n");
        assert!(ok.stats().input_warning.is_none());
        // Noise after a long run of good data (the baud rate changed) is seen too.
        let good: String = (0..6000).map(|i| format!("{},0,0,0,9.8,0,0,0,20,0,-44\n", i * 10)).collect();
        ok.feed(good.as_bytes());
        assert!(ok.stats().input_warning.is_none());
        for chunk in noise.chunks(512) {
            ok.feed(chunk);
        }
        assert!(ok.stats().input_warning.is_some(), "noise after good data");
    }

    #[test]
    fn missing_sensors_are_named() {
        let mut e = Engine::default();
        let mut t = String::from("pose,sensor,mx,my,mz,ax,ay,az\n");
        for i in 0..13 {
            let a = i as f64 * 0.9;
            for k in [0usize, 1, 3] {
                if k == 1 && i == 4 {
                    continue; // sensor 1 missing from one pose
                }
                t += &format!("{i},{k},{},{},{},{},{},{}\n", 40.0 * a.cos(), 40.0 * a.sin(), 20.0 * (a * 0.3).sin(), 9.0 * (a * 0.5).cos(), 3.0, 9.0 * (a * 0.5).sin());
            }
        }
        e.feed(t.as_bytes());
        e.finish();
        let r = e.report(0).expect("report");
        let missing: Vec<Option<usize>> = r.warnings.iter().filter(|w| w.code == "sensor_missing").map(|w| w.sensor).collect();
        assert!(missing.contains(&Some(2)), "{missing:?}");
        assert!(missing.contains(&Some(1)), "{missing:?}");
        assert!(!missing.contains(&Some(3)));
    }
}

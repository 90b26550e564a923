//! The incremental engine: bytes in (any chunks), poses and the report out
//! at any moment. The page and `rodcal solve` run this same object.
//!
//! Where each part lives:
//! - `mod.rs`: [`Engine`], [`EngineConfig`], [`EngineStats`].
//! - `feed.rs`: bytes in; cycles, poses and the motion accumulators.
//! - `input.rs`: the live input warning and the report's input summary.
//! - `live.rs`: the live view and the trace.
//! - `coverage.rs`: direction coverage and the next-pose hint.
//! - `report.rs`: the analysis inputs and the report.
//! - `session.rs`: session save and restore.
//!
//! It may import everything upstream of it (protocol, pose, motion, solve,
//! diagnose, analysis, report); nothing in the core imports it.

use std::cell::RefCell;
use std::collections::{BTreeMap, VecDeque};
use serde::{Deserialize, Serialize};
use crate::analysis::{self, Inputs, MagFit, MIN_MOTION_POINTS};
use crate::analysis::SolveConfig;
use crate::between::Between;
use crate::diagnose::{Health, Status};
use crate::error::{Error, ErrorKind, Result};
use crate::motion::{GyroPairs, MotionConfig, Thinned, TurnSums};
use crate::solve::ellipsoid::{EllipsoidFit, Quality};
use crate::pose::{Cycle, CycleBuilder, Pose, PoseConfig, PoseDetector, PoseSource, SensorPose};
use crate::protocol::{Format, ParseStats, Parser, ParserConfig, PoseRow, Record, Sample};
use crate::report::{InputSummary, Report};
use crate::MAX_SENSORS;

mod coverage;
mod feed;
mod input;
mod live;
mod report;
mod session;
mod timing;

pub use coverage::*;
pub use live::*;
pub use session::*;
pub use crate::report::{LineRate, RateSource};
use timing::Untimed;
#[allow(unused_imports)]
use input::*;
#[allow(unused_imports)]
use feed::*;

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
    /// For a stream whose lines carry no time: estimate its line rate from
    /// the stream (`timing`), or take `parser.synth_period_ms` as given.
    pub estimate_line_rate: bool,
}

impl EngineConfig {
    pub fn new() -> Self {
        EngineConfig {
            parser: ParserConfig::default(),
            pose: PoseConfig::default(),
            motion: MotionConfig::default(),
            solve: SolveConfig::default(),
            cycle_tolerance_ms: 2.0,
            estimate_line_rate: true,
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
    pub rejected_by_reason: BTreeMap<String, u64>,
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
    /// True while the samples of a stream without times are held back
    /// until the rod's turns tell its line rate (src/engine/timing.rs).
    pub line_rate_pending: bool,
    /// Cycles seen.
    pub cycles: u64,
}

/// Most poses kept. A calibration needs tens; past this the engine keeps
/// its memory flat on an endless stream and counts what it did not keep.
pub const MAX_POSES: usize = 500;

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
    table: BTreeMap<u32, usize>,
    mag_thin: Vec<Thinned>,
    acc_thin: Vec<Thinned>,
    gyro: GyroPairs,
    /// Per sensor: the gyroscope's constraint on the magnetometer's axes.
    mag_turn: Vec<TurnSums>,
    gyro_segments: u64,
    gyro_turning: bool,
    /// What the gyroscopes turned through between consecutive poses.
    between: Between,
    health: Vec<[Health; 3]>,
    last: [Option<Sample>; MAX_SENSORS],
    /// Timestamp of the latest cycle, ms.
    last_cycle_ms: Option<f64>,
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
    /// The accelerometers' fits of the last report, with what they were
    /// made from: the pose list's revision and count, and the still samples
    /// seen (the fit changes only when one of them does).
    acc_fit_cache: RefCell<Vec<Option<((u64, usize, u64), Result<(EllipsoidFit, Quality)>)>>>,
    /// The samples of a stream without times, held back while its line rate
    /// is estimated (`timing`); `None` before such a stream and once its
    /// rate is known.
    untimed: Option<Untimed>,
    /// The rate the lines without times were stamped at, once known.
    line_rate: Option<LineRate>,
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
        *s.rejected_by_reason.entry(*k).or_insert(0) += v;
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
            table: BTreeMap::new(),
            mag_thin: (0..MAX_SENSORS).map(|_| Thinned::new(cfg.motion.mag_voxel_ut, cfg.motion.max_voxels)).collect(),
            acc_thin: (0..MAX_SENSORS).map(|_| Thinned::new(cfg.motion.acc_voxel, cfg.motion.max_acc_voxels)).collect(),
            gyro: GyroPairs::new(),
            mag_turn: vec![TurnSums::default(); MAX_SENSORS],
            gyro_segments: 0,
            gyro_turning: false,
            between: Between::default(),
            health: vec![[Health::default(); 3]; MAX_SENSORS],
            last: [None; MAX_SENSORS],
            last_cycle_ms: None,
            trace_t: VecDeque::new(),
            trace_f: vec![VecDeque::new(); MAX_SENSORS],
            n_cycles: 0,
            poses_not_kept: 0,
            open_pose: None,
            revision: 0,
            mag_fit_cache: RefCell::new(vec![None; MAX_SENSORS]),
            acc_fit_cache: RefCell::new(vec![None; MAX_SENSORS]),
            input_window: VecDeque::new(),
            input_seen: (0, 0, 0),
            untimed: None,
            line_rate: None,
            base_stats: ParseStats::default(),
            base_format: None,
        }
    }

    pub fn config(&self) -> &EngineConfig {
        &self.cfg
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
            rejected_by_reason: {
                // Inserted one by one: `collect` would sort a copy first, a
                // second copy of the standard sort in the wasm.
                let mut by_name = BTreeMap::new();
                for (k, v) in &p.rejected_by_reason {
                    by_name.insert(k.as_str().to_string(), *v);
                }
                by_name
            },
            format: self.parser.format().or(self.base_format),
            poses: self.poses.len(),
            poses_not_kept: self.poses_not_kept,
            pose_target: self.cfg.solve.min_poses,
            pose_revision: self.revision,
            pose_open: matches!(self.open_pose, Some(id) if id != 0),
            input_warning: input_warning(self.recent_input()).map(String::from),
            timestamps_synthesized: p.timestamps_synthesized,
            line_rate_pending: self.untimed.is_some(),
            cycles: self.n_cycles,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests;

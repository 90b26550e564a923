//! Feeding: bytes to the parser, records to cycles, cycles to the pose
//! detector and the motion accumulators; pose rows to poses; captured and
//! removed poses.

#[allow(unused_imports)]
use super::*;

/// Pose-table pose number → index in `poses` (a later pose wins).
pub(super) fn table_index(poses: &[Pose]) -> BTreeMap<u32, usize> {
    // Inserted one by one (as a row does in `consume`): `collect` would sort a
    // copy first, a second copy of the standard sort in the wasm.
    let mut index = BTreeMap::new();
    for (i, p) in poses.iter().enumerate().filter(|(_, p)| p.source == PoseSource::Table) {
        index.insert(p.t_start_ms as u32, i);
    }
    index
}

impl Engine {
    /// Feeds bytes as they arrive. Never fails: bad lines are counted.
    pub fn feed(&mut self, bytes: &[u8]) {
        let mut recs = std::mem::take(&mut self.records);
        recs.clear();
        self.parser.feed(bytes, &mut recs);
        self.consume(&recs);
        self.records = recs;
        self.track_input();
    }

    /// A parser like the engine's as it stands, to parse the next bytes
    /// elsewhere (the command line's reader thread) for
    /// [`Engine::feed_parsed`].
    pub fn parser_now(&self) -> Parser {
        self.parser.clone()
    }

    /// Takes the records that a parser from [`Engine::parser_now`] made of
    /// the next bytes, with that parser as it stands after them (after its
    /// `finish` at the end of the input): what [`Engine::feed`] of the same
    /// bytes does. That parser is never told the line rate a stream
    /// without times shows; the lines it stamps at the period it began
    /// with are stamped again here.
    pub fn feed_parsed(&mut self, recs: &[Record], parser: &Parser) {
        let own = self.parser.synth_period_ms();
        self.parser.clone_from(parser);
        let stamped = self.parser.synth_period_ms();
        self.parser.set_synth_period_ms(own);
        self.consume_at(recs, stamped);
        self.track_input();
    }

    /// End of input: parses a last unterminated line and closes the open
    /// cycle and still run (a recording that ends in a pose keeps it).
    pub fn finish(&mut self) {
        let mut recs = Vec::new();
        self.parser.finish(&mut recs);
        self.consume(&recs);
        self.settle_rate(true);
        if let Some(c) = self.cycles.flush() {
            self.on_cycle(&c);
        }
        if let Some((sensors, t0, t1)) = self.detector.end_run() {
            let id = self.close_run(sensors, t0, t1);
            self.end_stretch(id);
        }
        self.open_pose = None;
    }

    /// A break in the stream (port unplugged or closed): a partial line is
    /// dropped, not parsed. The still run goes on when data comes back.
    pub fn break_line(&mut self) -> bool {
        self.parser.break_line()
    }

    /// A still run ended: its final averages replace the provisional pose.
    /// Ends the gyroscopes' stretch at the pose `id` of a still run that
    /// just closed (0: none kept) and starts the next from it, with the
    /// rates at rest of that run as the biases.
    fn end_stretch(&mut self, id: u32) {
        if id == 0 {
            self.between.break_off();
        } else {
            let rest = std::array::from_fn(|k| self.detector.rest_rate(k));
            self.between.close(id, &rest, MAX_POSES);
        }
    }

    /// Ends a still run: its pose's id, or 0 when the user removed it or
    /// the pose limit was reached.
    pub(super) fn close_run(&mut self, sensors: Vec<SensorPose>, t0: f64, t1: f64) -> u32 {
        match self.open_pose.take() {
            Some(0) => 0, // removed by the user while it was held
            Some(id) => {
                self.set_pose(id, sensors, t0, t1);
                id
            }
            None => self.add_pose(PoseSource::Auto, sensors, t0, t1),
        }
    }

    /// Replaces a pose's averages (the pose of the still run in progress).
    pub(super) fn set_pose(&mut self, id: u32, sensors: Vec<SensorPose>, t0: f64, t1: f64) {
        if let Some(p) = self.poses.iter_mut().find(|p| p.id == id) {
            p.sensors = sensors;
            p.t_start_ms = t0;
            p.t_end_ms = t1;
            self.revision += 1;
        }
    }

    /// Shows a still run as a pose once it is long enough, and refreshes it
    /// now and then (every 32 cycles) while the rod stays still.
    pub(super) fn update_open_pose(&mut self) {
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

    pub(super) fn consume(&mut self, recs: &[Record]) {
        self.consume_at(recs, self.parser.synth_period_ms());
    }

    /// `consume` of records whose lines without times were stamped at
    /// `parsed_at` ms a line.
    fn consume_at(&mut self, recs: &[Record], parsed_at: f64) {
        for r in recs {
            match r {
                Record::Sample(s) => {
                    if let Some(slot) = self.last.get_mut(s.sensor as usize) {
                        *slot = Some(*s);
                    }
                    if !(self.cfg.estimate_line_rate && self.parser.format() == Some(Format::MotionCal)) {
                        self.on_sample(*s);
                    } else if self.line_rate.is_none() {
                        // Held back until the stream's rate is known (timing.rs),
                        // which is looked at after every block of lines: where
                        // the bytes were cut does not change it.
                        let u = self.untimed.get_or_insert_with(Untimed::new);
                        if u.add(s) || u.held.len() >= timing::HOLD_CAP || u.no_gyroscope() {
                            self.settle_rate(false);
                        }
                    } else {
                        // The lines of this chunk after the rate was settled.
                        let new = self.parser.synth_period_ms();
                        self.on_sample(Sample { t_ms: (s.t_ms / parsed_at).round() * new, ..*s });
                    }
                }
                Record::PoseRow(row) => self.on_pose_row(row),
            }
        }
    }

    fn on_sample(&mut self, s: Sample) {
        if let Some(c) = self.cycles.push(s) {
            self.on_cycle(&c);
        }
    }

    /// Takes the line rate of a stream without times once its samples
    /// held back fix it, or, at the end of the stream (`end`) or past
    /// [`timing::HOLD_CAP`] samples, whatever they fix or else the assumed
    /// period; then stamps the held samples with it and lets them through.
    /// The parser stamps the lines of the next chunks at the new period.
    fn settle_rate(&mut self, end: bool) {
        let Some(u) = &self.untimed else { return };
        let last_call = end || u.held.len() >= timing::HOLD_CAP || u.no_gyroscope();
        let rate = match u.rate(if last_call { timing::ACCEPT_REL_SE } else { timing::SETTLE_REL_SE }) {
            Some(r) => r,
            None if last_call => LineRate { hz: 1000.0 / self.parser.synth_period_ms(), uncertainty_hz: None, source: RateSource::Assumed },
            None => return,
        };
        let Some(u) = self.untimed.take() else { return };
        // Every line held was stamped at the period the stream began with.
        let (old, new) = (self.cfg.parser.synth_period_ms, 1000.0 / rate.hz);
        self.parser.set_synth_period_ms(new);
        self.line_rate = Some(rate);
        for s in u.held {
            // The parser stamped line i at i × old; it stamps the next at (i + 1) × new.
            let line = (s.t_ms / old).round();
            self.on_sample(Sample { t_ms: line * new, ..s });
        }
    }

    pub(super) fn on_cycle(&mut self, c: &Cycle) {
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
            if let (Some(m), Some(g)) = (&s.mag, &s.gyro) {
                // The gyroscope's rate at rest is its bias.
                let bias = self.detector.rest_rate(k);
                if let Some(t) = self.mag_turn.get_mut(k) {
                    t.add(s.t_ms, m, g, bias.as_ref(), self.cfg.motion.min_rate_dps);
                }
            }
            if let Some(g) = &s.gyro {
                self.health[k][2].add(g);
                turning |= (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt() >= self.cfg.motion.min_rate_dps;
            }
        }
        if turning && !self.gyro_turning {
            self.gyro_segments += 1;
        }
        self.gyro_turning = turning;
        self.gyro.add_cycle(c, self.cfg.motion.min_rate_dps);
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
        let ended = self.detector.push(c);
        // The accelerometers' points where the detector judged them still.
        for (k, s) in c.samples.iter().enumerate() {
            if let Some(a) = s.as_ref().and_then(|s| s.acc).filter(|_| self.detector.judged_still(k)) {
                self.acc_thin[k].add(&a);
            }
        }
        if let Some((sensors, t0, t1)) = ended {
            let id = self.close_run(sensors, t0, t1);
            // This cycle, the first that moves, is the next stretch's first.
            self.end_stretch(id);
            self.between.add(c, self.cfg.pose.max_gap_ms);
        } else {
            self.between.add(c, self.cfg.pose.max_gap_ms);
            if self.detector.is_still() {
                self.update_open_pose();
            } else {
                self.open_pose = None;
            }
        }
        self.last_cycle_ms = Some(c.t_ms);
    }

    pub(super) fn on_pose_row(&mut self, row: &PoseRow) {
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
                // Kept in sensor order.
                let at = p.sensors.partition_point(|s| s.sensor < sp.sensor);
                p.sensors.insert(at, sp);
            }
            None => {
                let t = row.pose as f64;
                if self.add_pose(PoseSource::Table, vec![sp], t, t) != 0 {
                    self.table.insert(row.pose, self.poses.len() - 1);
                }
            }
        }
    }

    pub(super) fn add_pose(&mut self, source: PoseSource, sensors: Vec<SensorPose>, t0: f64, t1: f64) -> u32 {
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
}

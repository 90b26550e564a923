//! The report of the poses and the motion: the analysis inputs built from
//! the engine's state, and the engine's own warnings added to it.

#[allow(unused_imports)]
use super::*;

impl Engine {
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

    pub(super) fn mag_fits(&self, max_stale: f64) -> Vec<Option<Result<MagFit>>> {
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

    /// Each accelerometer's ellipsoid fit, from the cache while the poses
    /// and its still samples are those it was made from.
    pub(super) fn acc_fits(&self) -> Vec<Option<Result<(EllipsoidFit, Quality)>>> {
        let mut cache = self.acc_fit_cache.borrow_mut();
        (0..MAX_SENSORS)
            .map(|k| {
                let key = (self.revision, self.poses.len(), self.acc_thin[k].samples);
                if !matches!(&cache[k], Some((at, _)) if *at == key) {
                    let pts = analysis::accelerometer_points(&analysis::pose_accelerations(&self.poses, k), self.acc_thin.get(k));
                    cache[k] = Some((key, analysis::fit_accelerometer(&pts, &self.cfg.solve)));
                }
                cache[k].as_ref().map(|(_, r)| r.clone())
            })
            .collect()
    }

    pub(super) fn report_with(&self, reference: usize, max_stale: f64) -> Result<Report> {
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
            mag_turn: &self.mag_turn,
            gyro_segments: self.gyro_segments,
            between: &self.between.done,
            health: &self.health,
            gyro_dps_per_unit: std::array::from_fn(|k| self.detector.gyro_dps_per_unit(k)),
            input,
            mag_fits: &self.mag_fits(max_stale),
            acc_fits: &self.acc_fits(),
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
        if let Some(rate) = r.input.line_rate.filter(|l| l.source == crate::report::RateSource::Assumed) {
            r.warnings.push(crate::report::Warning::new(
                crate::report::WarningCode::RateAssumed,
                None,
                None,
                format!(
                    "The lines carry no time, and the rod's turns did not fix the line rate (the magnetometer's turning with the gyroscope, within 10 % over the first 6000 lines or the whole stream): it was read at {:.0} Hz. If the sketch prints at another rate, holds and turns are read too short or too long and poses may be lost or merged: give the rate (rodcal solve --rate HZ).",
                    rate.hz
                ),
            ));
        }
        if let Some(msg) = input_warning {
            r.warnings.insert(
                0,
                crate::report::Warning::new(crate::report::WarningCode::InputRejected, None, None, msg.into()),
            );
        }
        Ok(r)
    }
}

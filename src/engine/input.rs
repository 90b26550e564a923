//! The input watch: how many of the latest lines were rejected (the live
//! `input_rejected` warning) and the input summary of the report.

#[allow(unused_imports)]
use super::*;

/// Lines the input warning looks back over.
pub(super) const INPUT_WINDOW_LINES: u64 = 200;

/// The input looks wrong: most of (at least 20) recent lines rejected.
/// Lines of noise, as a wrong baud rate gives, are mostly `not_text`; cut
/// into lines at random, they also come out too short or too long.
pub(super) fn input_warning((lines, rejected, not_text): (u64, u64, u64)) -> Option<&'static str> {
    if lines < 20 || rejected * 2 <= lines {
        return None;
    }
    Some(if not_text * 3 >= rejected {
        "Most lines received are not text: check the baud rate (the rod sends at 115200 by default) and that the right port is open."
    } else {
        "Most lines received were rejected: check the baud rate and that the firmware prints the rod protocol (docs/protocol.md)."
    })
}

impl Engine {
    pub(super) fn track_input(&mut self) {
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

    pub(super) fn recent_input(&self) -> (u64, u64, u64) {
        self.input_window.iter().fold((0, 0, 0), |a, w| (a.0 + w.0, a.1 + w.1, a.2 + w.2))
    }

    pub(super) fn input_summary(&self) -> InputSummary {
        let p = self.parse_stats();
        InputSummary {
            format: self.parser.format().or(self.base_format),
            bytes: p.bytes,
            lines: p.lines,
            samples_per_sensor: p.samples_per_sensor.to_vec(),
            rejected_lines: p.rejected_lines,
            rejected_by_reason: p.rejected_by_reason,
            timestamps_synthesized: p.timestamps_synthesized,
            line_rate: match self.line_rate {
                _ if !p.timestamps_synthesized => None,
                Some(r) => Some(r),
                None if !self.cfg.estimate_line_rate => {
                    // Back from the period to the rate given, to six decimals.
                    let hz = (1e9 / self.cfg.parser.synth_period_ms).round() / 1e6;
                    Some(LineRate { hz, uncertainty_hz: None, source: RateSource::Given })
                }
                None => None,
            },
        }
    }
}

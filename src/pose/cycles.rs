//! Samples to cycles: one sample of every sensor that sent one, at one time.

use super::Cycle;
use crate::protocol::Sample;
use crate::MAX_SENSORS;

/// Groups samples into cycles: a cycle closes when a sensor repeats or the
/// timestamp moves on by more than its tolerance (`EngineConfig::cycle_tolerance_ms`).
#[derive(Debug, Clone, Default)]
pub struct CycleBuilder {
    tolerance_ms: f64,
    current: Option<Cycle>,
}

impl CycleBuilder {
    pub fn new(tolerance_ms: f64) -> Self {
        CycleBuilder { tolerance_ms, current: None }
    }

    /// Adds a sample; returns the cycle it closed, if any.
    pub fn push(&mut self, s: Sample) -> Option<Cycle> {
        let k = s.sensor as usize;
        if k >= MAX_SENSORS {
            return None;
        }
        let closes = match &self.current {
            Some(c) => c.samples[k].is_some() || (s.t_ms - c.t_ms).abs() > self.tolerance_ms,
            None => false,
        };
        let done = if closes { self.current.take() } else { None };
        let c = self.current.get_or_insert(Cycle { t_ms: s.t_ms, samples: [None; MAX_SENSORS] });
        c.samples[k] = Some(s);
        done
    }

    /// Closes the open cycle (end of input).
    pub fn flush(&mut self) -> Option<Cycle> {
        self.current.take()
    }
}

//! Where a warning code is expected in a report, for the fault battery
//! (tests/faults.rs) and the sweep (tests/sweep.rs).

use std::collections::BTreeSet;

/// Where a code is expected: on one sensor, on any, or once for the rod.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum At {
    Sensor(usize),
    Any,
    Rod,
}

impl At {
    /// Whether a code raised for `got` (the sensors it named, `None` for the
    /// rod; `None` when it was not raised at all) is raised here.
    pub fn raised_in(self, got: Option<&BTreeSet<Option<usize>>>) -> bool {
        match (self, got) {
            (_, None) => false,
            (At::Sensor(s), Some(set)) => set.contains(&Some(s)),
            (At::Any, Some(_)) => true,
            (At::Rod, Some(set)) => set.contains(&None),
        }
    }
}

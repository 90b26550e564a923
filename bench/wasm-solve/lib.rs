//! The solve kernel of bench/kernel.rs as a wasm module, so that the page's
//! timer (performance.now() in headless Chromium) measures the same work as
//! the native timing loop and the SciPy peer. Built by scripts/bench.sh from a
//! manifest it writes into bench/work/wasm-solve/ (never shipped).

use wasm_bindgen::prelude::*;

#[path = "../kernel.rs"]
mod kernel;

#[wasm_bindgen]
pub struct SolveBench {
    set: kernel::PoseSet,
}

#[wasm_bindgen]
impl SolveBench {
    /// `data`: `[sensor][pose][mag xyz, acc xyz]` for 6 sensors and `n` poses.
    #[wasm_bindgen(constructor)]
    pub fn new(data: Vec<f64>, n: usize, w_mag: f64, w_acc: f64) -> SolveBench {
        SolveBench { set: kernel::PoseSet::from_flat(&data, n, w_mag, w_acc) }
    }

    /// Solves all five sensors `reps` times; the sum of the checksums.
    pub fn run(&self, reps: u32) -> f64 {
        (0..reps).map(|_| kernel::solve_all(&self.set)).sum()
    }
}

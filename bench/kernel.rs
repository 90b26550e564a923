// The solve kernel timed by `make bench`, shared by the native timing loop
// (examples/bench.rs, `#[path]` module) and the wasm one (bench/wasm-solve).
// It is what "solve all five sensors" means in bench/RESULTS.md: for each
// sensor k = 1..5 against reference 0, the paper's eq. 7 on the magnetometer
// and on the accelerometer vectors, and the proper rotation (Wahba, weights
// = inverse noise variance) from both sets together.

use nalgebra::Vector3;
use rodcal::solve::{eq7::Eq7Sums, wahba::WahbaSums};

/// Vectors of one pose set: `mag[s][i]`, `acc[s][i]` for sensor s, pose i.
pub struct PoseSet {
    pub mag: Vec<Vec<Vector3<f64>>>,
    pub acc: Vec<Vec<Vector3<f64>>>,
    /// Inverse per-component noise variance of `r - R k` (both sensors noisy).
    pub w_mag: f64,
    pub w_acc: f64,
}

impl PoseSet {
    /// From a flat array `[sensor][pose][mag xyz, acc xyz]` of 6 sensors.
    pub fn from_flat(data: &[f64], n: usize, w_mag: f64, w_acc: f64) -> PoseSet {
        let sensors = data.len() / (n * 6);
        let mut mag = vec![Vec::with_capacity(n); sensors];
        let mut acc = vec![Vec::with_capacity(n); sensors];
        for s in 0..sensors {
            for i in 0..n {
                let o = (s * n + i) * 6;
                mag[s].push(Vector3::new(data[o], data[o + 1], data[o + 2]));
                acc[s].push(Vector3::new(data[o + 3], data[o + 4], data[o + 5]));
            }
        }
        PoseSet { mag, acc, w_mag, w_acc }
    }
}

/// Solves sensors 1.. against 0; returns a checksum so nothing is optimised away.
///
/// One pass over each sensor's vectors fills the eq. 7 sums and the Wahba
/// sums together (the same accumulators `eq7()` and `wahba()` use), so that
/// at N = 100 000 the vectors are read from memory once, not twice.
pub fn solve_all(p: &PoseSet) -> f64 {
    let mut sum = 0.0;
    let (mr, ar) = (&p.mag[0], &p.acc[0]);
    for k in 1..p.mag.len() {
        let (mk, ak) = (&p.mag[k], &p.acc[k]);
        let mut wahba = WahbaSums::default();
        let mut mag = Eq7Sums::default();
        for (r, v) in mr.iter().zip(mk) {
            mag.add(r, v);
            wahba.add(r, v, p.w_mag);
        }
        let mut acc = Eq7Sums::default();
        for (r, v) in ar.iter().zip(ak) {
            acc.add(r, v);
            wahba.add(r, v, p.w_acc);
        }
        if let Ok(ls) = mag.solve() {
            sum += ls.det;
        }
        if let Ok(ls) = acc.solve() {
            sum += ls.det;
        }
        // solve() refuses sums that are not finite (a NaN or infinite vector).
        if let Ok(fit) = wahba.solve() {
            sum += fit.rotation.trace();
        }
    }
    sum
}

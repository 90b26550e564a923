//! The random generator: SplitMix64 with counter-based seeding (one stream
//! per purpose, sensor and cycle), uniform and Box–Muller normal draws.

#[allow(unused_imports)]
use super::*;

pub(super) const STREAM_MOUNT: u64 = 1;

pub(super) const STREAM_INTRINSIC: u64 = 2;

pub(super) const STREAM_POSES: u64 = 3;

pub(super) const STREAM_NOISE: u64 = 4;

pub(super) const STREAM_POSE_NOISE: u64 = 5;

pub(super) const STREAM_MAG_ALIGN: u64 = 6;

pub(super) const STREAM_SLIP: u64 = 7;

/// The survey walk's noise (walk.rs), apart from the calibration stream's.
pub(super) const STREAM_WALK_NOISE: u64 = 8;

/// The survey walk's headings on its points.
pub(super) const STREAM_WALK_HEADING: u64 = 9;

pub(super) fn symmetric_error(rng: &mut SplitMix64, e: f64) -> M3 {
    let d = [0; 3].map(|_| rng.symmetric(e));
    let o = [0; 3].map(|_| rng.symmetric(e / 2.0));
    [[1.0 + d[0], o[0], o[1]], [o[0], 1.0 + d[1], o[2]], [o[1], o[2], 1.0 + d[2]]]
}

pub(super) fn random_unit(rng: &mut SplitMix64) -> V3 {
    let z = 2.0 * rng.uniform() - 1.0;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (s, c) = dmath::sin_cos(2.0 * std::f64::consts::PI * rng.uniform());
    [r * c, r * s, z]
}

pub(super) fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A seed for stream `stream`, item `index` of the master `seed`.
pub(super) fn derive_seed(seed: u64, stream: u64, index: u64) -> u64 {
    let a = mix64(seed ^ 0x5851_f42d_4c95_7f2d);
    let b = mix64(a ^ stream.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    mix64(b ^ index.wrapping_mul(0xd1b5_4a32_d192_ed03))
}

/// SplitMix64 (Steele, Lea, Flood 2014).
#[derive(Debug, Clone)]
pub(super) struct SplitMix64(pub(super) u64);

impl SplitMix64 {
    pub(super) fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }
    pub(super) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix64(self.0)
    }
    /// Uniform in [0, 1).
    pub(super) fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }
    /// Uniform in [−a, a].
    pub(super) fn symmetric(&mut self, a: f64) -> f64 {
        a * (2.0 * self.uniform() - 1.0)
    }
    /// Uniform in 0..n (n ≥ 1).
    pub(super) fn below(&mut self, n: u64) -> u64 {
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }
    /// Two independent standard normals (Box–Muller).
    pub(super) fn normal_pair(&mut self) -> (f64, f64) {
        let u1 = ((self.next_u64() >> 11) + 1) as f64 * (1.0 / 9_007_199_254_740_992.0); // (0, 1]
        let u2 = self.uniform();
        let r = (-2.0 * dmath::ln(u1)).sqrt();
        let (s, c) = dmath::sin_cos(2.0 * std::f64::consts::PI * u2);
        (r * c, r * s)
    }
    /// Nine standard normals: acc, gyro, mag.
    pub(super) fn normals9(&mut self) -> [f64; 9] {
        let mut n = [0.0; 9];
        for i in 0..5 {
            let (a, b) = self.normal_pair();
            n[2 * i] = a;
            if 2 * i + 1 < 9 {
                n[2 * i + 1] = b;
            }
        }
        n
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn prng_is_fixed_and_normals_are_standard() {
        // SplitMix64 reference values for seed 1234567.
        let mut r = SplitMix64::new(1234567);
        assert_eq!(r.next_u64(), 6457827717110365317);
        assert_eq!(r.next_u64(), 3203168211198807973);
        let mut r = SplitMix64::new(7);
        let n = 40_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n / 2 {
            let (a, b) = r.normal_pair();
            s += a + b;
            s2 += a * a + b * b;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!((var - 1.0).abs() < 0.03, "var {var}");
    }
}

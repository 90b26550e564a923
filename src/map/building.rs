//! A simulated building: the Earth's field plus the fields of magnetic
//! dipoles and of steel beams (lines of dipoles), and survey paths through it.
//! The tests and the bench check maps against its known field.
//!
//! The field of a dipole of moment `m` (A·m²) at offset `r` (m) is
//! `B = μ0/(4π) (3 (m·r̂) r̂ − m) / |r|³` (J. D. Jackson, "Classical
//! Electrodynamics", 3rd ed., eq. 5.56), `μ0/(4π) = 10⁻⁷ T·m/A = 0.1 µT·m³/(A·m²)`.
//! A beam is a line of dipoles `step_m` apart, each of moment
//! `moment_per_m × step_m`. Every source lies outside the surveyed volume
//! (under the floor, in the ceiling), so the field there is curl-free.

use serde::{Deserialize, Serialize};

use super::Sample;
use crate::error::{Error, ErrorKind, Result};

/// `μ0 / (4π)` in µT·m³/(A·m²).
const MU0_4PI_UT: f64 = 0.1;

/// A point dipole.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Dipole {
    /// Position, m (world frame, z up).
    pub position_m: [f64; 3],
    /// Moment, A·m² (world frame).
    pub moment_am2: [f64; 3],
}

/// A straight steel beam, magnetised along its length and by the Earth's field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Beam {
    /// One end, m (world frame).
    pub start_m: [f64; 3],
    /// The other end, m (world frame).
    pub end_m: [f64; 3],
    /// Moment per length, A·m²/m (world frame).
    pub moment_per_m: [f64; 3],
    /// Spacing of the dipoles that stand for it, m.
    pub step_m: f64,
}

/// The building: a floor area and its field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Building {
    /// The floor area surveyed: `x` in `0..width_m`, `y` in `0..depth_m`, m.
    pub width_m: f64,
    pub depth_m: f64,
    /// The Earth's field, µT (world frame: x, y on the floor, z up).
    pub earth_ut: [f64; 3],
    pub dipoles: Vec<Dipole>,
    pub beams: Vec<Beam>,
}

/// A small random number generator (SplitMix64; S. Vigna), so a seed gives the
/// same building on every platform.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

fn dipole_field(p: &[f64; 3], m: &[f64; 3], x: &[f64; 3]) -> [f64; 3] {
    let r = [x[0] - p[0], x[1] - p[1], x[2] - p[2]];
    let d2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    if d2 < 1e-12 {
        return [0.0; 3];
    }
    let d = d2.sqrt();
    let mr = (m[0] * r[0] + m[1] * r[1] + m[2] * r[2]) / d2;
    let k = MU0_4PI_UT / (d2 * d);
    [0, 1, 2].map(|i| k * (3.0 * mr * r[i] - m[i]))
}

impl Building {
    /// A random building of `width × depth` m: dipoles 0.4–1.0 m under the
    /// floor and in the ceiling (3 m), two beams under the floor along x and
    /// one in the ceiling along y, an Earth field of about 50 µT.
    pub fn random(seed: u64, width_m: f64, depth_m: f64) -> Result<Building> {
        if !(width_m > 0.0 && depth_m > 0.0 && width_m <= 1000.0 && depth_m <= 1000.0) {
            return Err(Error::new(
                ErrorKind::BadConfig,
                "the building's floor must be 0..1000 m on each side",
            ));
        }
        let mut rng = Rng::new(seed);
        let dir = |rng: &mut Rng| {
            let v = [rng.normal(), rng.normal(), rng.normal()];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
            v.map(|c| c / n)
        };
        let area = width_m * depth_m;
        let count = ((area / 12.0).round() as usize).clamp(3, 400);
        let mut dipoles = Vec::new();
        for k in 0..count {
            let ceiling = k % 4 == 3;
            let z = if ceiling {
                3.0 + 0.3 * rng.uniform()
            } else {
                -0.4 - 0.6 * rng.uniform()
            };
            let strength = 5.0 + 25.0 * rng.uniform();
            let d = dir(&mut rng);
            dipoles.push(Dipole {
                position_m: [width_m * rng.uniform(), depth_m * rng.uniform(), z],
                moment_am2: d.map(|c| c * strength),
            });
        }
        let beams = vec![
            Beam {
                start_m: [-1.0, 0.3 * depth_m, -0.5],
                end_m: [width_m + 1.0, 0.3 * depth_m, -0.5],
                moment_per_m: [4.0, 0.0, -3.0],
                step_m: 0.1,
            },
            Beam {
                start_m: [-1.0, 0.75 * depth_m, -0.6],
                end_m: [width_m + 1.0, 0.75 * depth_m, -0.6],
                moment_per_m: [-3.0, 0.5, -4.0],
                step_m: 0.1,
            },
            Beam {
                start_m: [0.5 * width_m, -1.0, 3.1],
                end_m: [0.5 * width_m, depth_m + 1.0, 3.1],
                moment_per_m: [0.0, 6.0, -5.0],
                step_m: 0.1,
            },
        ];
        Ok(Building {
            width_m,
            depth_m,
            earth_ut: [19.5, 1.2, -45.0],
            dipoles,
            beams,
        })
    }

    /// The same building with dipole `k` moved by `offset_m` (m).
    pub fn with_moved_dipole(&self, k: usize, offset_m: [f64; 3]) -> Result<Building> {
        let mut b = self.clone();
        let d = b.dipoles.get_mut(k).ok_or_else(|| {
            Error::new(
                ErrorKind::BadConfig,
                format!("the building has no dipole {k}"),
            )
        })?;
        for i in 0..3 {
            d.position_m[i] += offset_m[i];
        }
        Ok(b)
    }

    /// The index of the strongest dipole under the floor.
    pub fn strongest_floor_dipole(&self) -> Option<usize> {
        let norm = |m: &[f64; 3]| (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
        (0..self.dipoles.len())
            .filter(|&k| self.dipoles[k].position_m[2] < 0.0)
            .max_by(|&a, &b| {
                norm(&self.dipoles[a].moment_am2).total_cmp(&norm(&self.dipoles[b].moment_am2))
            })
    }

    /// The true field at `x` (m), µT (world frame).
    pub fn field(&self, x: &[f64; 3]) -> [f64; 3] {
        let mut b = self.earth_ut;
        for d in &self.dipoles {
            let f = dipole_field(&d.position_m, &d.moment_am2, x);
            for i in 0..3 {
                b[i] += f[i];
            }
        }
        for beam in &self.beams {
            let len = (0..3)
                .map(|i| (beam.end_m[i] - beam.start_m[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            let n = ((len / beam.step_m.max(1e-3)).ceil() as usize).max(1);
            let seg = len / n as f64;
            let m = beam.moment_per_m.map(|c| c * seg);
            for k in 0..n {
                let t = (k as f64 + 0.5) / n as f64;
                let p = [0, 1, 2].map(|i| beam.start_m[i] + t * (beam.end_m[i] - beam.start_m[i]));
                let f = dipole_field(&p, &m, x);
                for i in 0..3 {
                    b[i] += f[i];
                }
            }
        }
        b
    }
}

/// A survey: rod positions on the floor, each with the rod's sensor heights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Survey {
    /// Spacing of the grid of rod positions, m.
    pub spacing_m: f64,
    /// Offset of the grid from the floor's corner, m (a second survey of the
    /// same building can stand between the first one's points).
    pub offset_m: [f64; 2],
    /// Heights of the rod's sensors above the floor, m.
    pub heights_m: Vec<f64>,
    /// Standard deviation of the measurement noise of each component, µT.
    pub noise_ut: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Time the rod spends at each position, s (the samples' `t_s`).
    pub seconds_per_point: f64,
}

impl Default for Survey {
    fn default() -> Self {
        Survey {
            spacing_m: 0.5,
            offset_m: [0.0, 0.0],
            heights_m: vec![0.2, 0.5, 0.8, 1.1, 1.4, 1.7],
            noise_ut: 0.1,
            seed: 1,
            seconds_per_point: 2.0,
        }
    }
}

/// One simulated survey sample with its time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedSample {
    /// Time of the sample, s from the survey's start.
    pub t_s: f64,
    pub sample: Sample,
}

impl Survey {
    /// The rod positions (x, y), m, in serpentine order (rows along x).
    pub fn positions(&self, b: &Building) -> Result<Vec<[f64; 2]>> {
        if !(self.spacing_m > 0.0) || !self.spacing_m.is_finite() {
            return Err(Error::new(
                ErrorKind::BadConfig,
                "the survey spacing must be positive",
            ));
        }
        let nx = ((b.width_m - self.offset_m[0]) / self.spacing_m).floor() as i64 + 1;
        let ny = ((b.depth_m - self.offset_m[1]) / self.spacing_m).floor() as i64 + 1;
        if nx <= 0 || ny <= 0 || nx.saturating_mul(ny) > 10_000_000 {
            return Err(Error::new(
                ErrorKind::BadConfig,
                "the survey grid is empty or too large",
            ));
        }
        let mut out = Vec::new();
        for iy in 0..ny {
            for k in 0..nx {
                let ix = if iy % 2 == 0 { k } else { nx - 1 - k };
                out.push([
                    self.offset_m[0] + ix as f64 * self.spacing_m,
                    self.offset_m[1] + iy as f64 * self.spacing_m,
                ]);
            }
        }
        Ok(out)
    }

    /// The samples of the survey: the true field plus noise at every sensor
    /// of every rod position.
    pub fn run(&self, b: &Building) -> Result<Vec<TimedSample>> {
        let mut rng = Rng::new(self.seed.wrapping_mul(0x2545_F491_4F6C_DD1D));
        let mut out = Vec::new();
        for (k, p) in self.positions(b)?.iter().enumerate() {
            for &z in &self.heights_m {
                let x = [p[0], p[1], z];
                let f = b.field(&x);
                let value_ut = f.map(|v| v + self.noise_ut * rng.normal());
                out.push(TimedSample {
                    t_s: k as f64 * self.seconds_per_point,
                    sample: Sample {
                        position_m: x,
                        value_ut,
                    },
                });
            }
        }
        Ok(out)
    }
}

/// `n` random points inside the surveyed volume (for held-out checks).
pub fn random_points(b: &Building, heights: (f64, f64), n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| {
            [
                b.width_m * rng.uniform(),
                b.depth_m * rng.uniform(),
                heights.0 + (heights.1 - heights.0) * rng.uniform(),
            ]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_field_is_curl_free_and_divergence_free() {
        let b = Building::random(3, 8.0, 6.0).expect("building");
        let h = 1e-4;
        for x in random_points(&b, (0.2, 1.7), 20, 9) {
            let mut j = [[0.0; 3]; 3];
            for d in 0..3 {
                let (mut xp, mut xm) = (x, x);
                xp[d] += h;
                xm[d] -= h;
                let (fp, fm) = (b.field(&xp), b.field(&xm));
                for i in 0..3 {
                    j[i][d] = (fp[i] - fm[i]) / (2.0 * h);
                }
            }
            let scale = j
                .iter()
                .flatten()
                .fold(0.0f64, |a, v| a.max(v.abs()))
                .max(1e-3);
            assert!((j[0][1] - j[1][0]).abs() < 1e-4 * scale + 1e-6);
            assert!((j[0][2] - j[2][0]).abs() < 1e-4 * scale + 1e-6);
            assert!((j[1][2] - j[2][1]).abs() < 1e-4 * scale + 1e-6);
            assert!((j[0][0] + j[1][1] + j[2][2]).abs() < 1e-4 * scale + 1e-6);
        }
    }

    #[test]
    fn a_dipole_field_has_the_textbook_value() {
        // On the axis at 1 m a 10 A·m² dipole gives 2 μ0/(4π) m / r³ = 2 µT.
        let f = dipole_field(&[0.0; 3], &[0.0, 0.0, 10.0], &[0.0, 0.0, 1.0]);
        assert!((f[2] - 2.0).abs() < 1e-12 && f[0].abs() < 1e-12);
        // On the equator, −1 µT.
        let f = dipole_field(&[0.0; 3], &[0.0, 0.0, 10.0], &[1.0, 0.0, 0.0]);
        assert!((f[2] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn surveys_are_reproducible_and_serpentine() {
        let b = Building::random(1, 4.0, 2.0).expect("building");
        let s = Survey {
            spacing_m: 1.0,
            ..Survey::default()
        };
        let p = s.positions(&b).expect("positions");
        assert_eq!(p.len(), 15);
        assert_eq!(p[4], [4.0, 0.0]);
        assert_eq!(p[5], [4.0, 1.0]);
        assert_eq!(s.run(&b).expect("run"), s.run(&b).expect("run"));
        assert_eq!(s.run(&b).expect("run").len(), 90);
        assert!(b.with_moved_dipole(99, [1.0, 0.0, 0.0]).is_err());
    }
}

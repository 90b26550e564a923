//! The demo rod's settings as the page's form offers them: the form's
//! starting values ([`DemoForm::default`]) and the [`SimConfig`] and
//! playback speed a filled-in form stands for ([`DemoForm::config`]). The
//! page shows and sends these; it writes no number of its own.

use serde::{Deserialize, Serialize};

use super::{Motion, SimConfig, SimFormat};

/// Which simulated rod the demo runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DemoRod {
    /// The rod of six sensors, sending protocol v1 long-form lines.
    Six,
    /// One IMU at the pivot, turned slowly through all directions and sending
    /// MotionCal `Raw:` lines, as the PJRC/Adafruit calibration sketches do.
    One,
}

/// The demo form's fields. Missing fields take their [`Default`] values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DemoForm {
    pub rod: DemoRod,
    /// Largest mounting misalignment, degrees.
    pub misalignment_deg: f64,
    /// Magnetometer noise (1 σ), µT.
    pub mag_noise_ut: f64,
    /// Hard-iron offsets up to this, µT per component.
    pub hard_iron_ut: f64,
    /// Soft-iron gain errors up to this, percent.
    pub gain_error_pct: f64,
    /// Poses held (rounded, at least 1).
    pub poses: f64,
    /// The simulator's seed (rounded, at least 0).
    pub seed: f64,
    /// An iron object near the bottom of the rod.
    pub iron: bool,
    /// Only turns about the vertical (the six-sensor rod).
    pub yaw_only: bool,
    /// The class demo: a short fixed sequence at a fixed speed (see [`DemoForm::config`]).
    pub auto: bool,
    /// Playback speed, simulated seconds per second.
    pub speed: f64,
}

impl Default for DemoForm {
    fn default() -> Self {
        DemoForm {
            rod: DemoRod::Six,
            misalignment_deg: 8.0,
            mag_noise_ut: 0.3,
            hard_iron_ut: 15.0,
            gain_error_pct: 5.0,
            poses: 13.0,
            seed: 1.0,
            iron: false,
            yaw_only: false,
            auto: false,
            speed: 1.0,
        }
    }
}

/// Poses of the class demo.
const AUTO_POSES: usize = 13;
/// The six-sensor class demo: each pose held this long, s.
const AUTO_HOLD_S: f64 = 3.0;
/// The six-sensor class demo: each move this long, s.
const AUTO_MOVE_S: f64 = 1.0;
/// The six-sensor class demo's speed (about a minute of real time).
const AUTO_SPEED_SIX: f64 = 2.0;
/// The one-IMU class demo's speed (its slow turn at 4×).
const AUTO_SPEED_ONE: f64 = 4.0;
/// Height of the one IMU: the pivot (the default `pivot_height_m`), m.
const ONE_IMU_HEIGHT_M: f64 = 0.985;

impl DemoForm {
    /// The simulator settings and the playback speed the form stands for.
    /// A value that is not finite falls back to the form's default; the
    /// settings are validated when the simulator is made from them.
    pub fn config(&self) -> (SimConfig, f64) {
        let d = DemoForm::default();
        let finite = |x: f64, dflt: f64| if x.is_finite() { x } else { dflt };
        let mut cfg = SimConfig {
            // Rounded and clamped as the form's number fields allow; `as`
            // saturates (a huge value gives the largest u64/usize).
            seed: finite(self.seed, d.seed).round().max(0.0) as u64,
            poses: finite(self.poses, d.poses).round().max(1.0) as usize,
            misalignment_deg: finite(self.misalignment_deg, d.misalignment_deg),
            mag_noise_ut: finite(self.mag_noise_ut, d.mag_noise_ut),
            hard_iron_ut: finite(self.hard_iron_ut, d.hard_iron_ut),
            gain_error: finite(self.gain_error_pct, d.gain_error_pct) / 100.0,
            motion: if self.yaw_only { Motion::YawOnly } else { Motion::Random },
            ..SimConfig::default()
        };
        if self.iron {
            cfg.iron = Some(Default::default());
        }
        let one = self.rod == DemoRod::One;
        if one {
            cfg.sensors = 1;
            cfg.heights_m = vec![ONE_IMU_HEIGHT_M];
            cfg.motion = Motion::Sweep;
            cfg.format = SimFormat::MotioncalRaw;
        }
        let mut speed = finite(self.speed, d.speed);
        if self.auto {
            cfg.poses = AUTO_POSES;
            if one {
                speed = AUTO_SPEED_ONE;
            } else {
                cfg.hold_s = AUTO_HOLD_S;
                cfg.move_s = AUTO_MOVE_S;
                speed = AUTO_SPEED_SIX;
            }
        }
        (cfg, speed)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::sim::Simulator;

    #[test]
    fn every_form_gives_a_valid_simulator() {
        for rod in [DemoRod::Six, DemoRod::One] {
            for (auto, iron, yaw_only) in [(false, false, false), (true, false, false), (false, true, true), (true, true, false)] {
                let form = DemoForm { rod, auto, iron, yaw_only, ..DemoForm::default() };
                let (cfg, speed) = form.config();
                assert!(speed > 0.0);
                Simulator::new(cfg.clone()).unwrap_or_else(|e| panic!("{form:?}: {e}"));
                // The page sends the options back as JSON: they read back the same.
                let back: SimConfig = serde_json::from_str(&serde_json::to_string(&cfg).unwrap()).unwrap();
                assert_eq!(serde_json::to_value(&back).unwrap(), serde_json::to_value(&cfg).unwrap());
                assert_eq!(cfg.sensors == 1, rod == DemoRod::One);
            }
        }
    }

    #[test]
    fn the_form_sets_what_it_names() {
        let json = r#"{"rod": "six", "misalignment_deg": 2, "gain_error_pct": 10, "poses": 4, "seed": 9, "speed": 10}"#;
        let form: DemoForm = serde_json::from_str(json).unwrap();
        let (cfg, speed) = form.config();
        assert_eq!((cfg.misalignment_deg, cfg.gain_error, cfg.poses, cfg.seed, speed), (2.0, 0.1, 4, 9, 10.0));
        assert_eq!(cfg.mag_noise_ut, DemoForm::default().mag_noise_ut);
        let auto = DemoForm { auto: true, ..form }.config();
        assert_eq!((auto.0.poses, auto.0.hold_s, auto.0.move_s, auto.1), (13, 3.0, 1.0, 2.0));
        let odd = DemoForm { poses: 0.4, seed: -3.0, misalignment_deg: f64::NAN, ..DemoForm::default() }.config().0;
        assert_eq!((odd.poses, odd.seed, odd.misalignment_deg), (1, 0, 8.0));
        let one = DemoForm { rod: DemoRod::One, auto: true, ..DemoForm::default() }.config();
        assert_eq!((one.0.format, one.0.motion, one.0.heights_m.clone(), one.1), (SimFormat::MotioncalRaw, Motion::Sweep, vec![0.985], 4.0));
    }
}

//! MotionCal's `Raw:` (integer counts) and `Uni:` (SI units) lines, and the
//! one set of `Raw:` scales (the simulator writes with the same ones).

use super::fields::{number, push_sample};
use super::framing::count_fields;
use super::{Format, Record, RejectReason, Sample, State};
use crate::STANDARD_GRAVITY;

/// MotionCal `Raw:` accelerometer scale, LSB per g (g = [`STANDARD_GRAVITY`]).
pub const MOTIONCAL_ACC_LSB_PER_G: f64 = 8192.0;
/// MotionCal `Raw:` gyroscope scale, LSB per deg/s.
pub const MOTIONCAL_GYRO_LSB_PER_DPS: f64 = 16.0;
/// MotionCal `Raw:` magnetometer scale, LSB per µT.
pub const MOTIONCAL_MAG_LSB_PER_UT: f64 = 10.0;

/// The two kinds of MotionCal lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum McKind {
    Raw,
    Uni,
}

impl State {
    pub(super) fn motioncal(&mut self, kind: McKind, rest: &[u8], out: &mut Vec<Record>) {
        match self.format {
            None | Some(Format::MotionCal) => {}
            Some(_) => {
                self.reject(RejectReason::WrongFormat);
                return;
            }
        }
        self.format = Some(Format::MotionCal);
        let taken = *self.mc_kind.get_or_insert(kind);
        if taken != kind {
            // The same reading in the other kind of line: ignored.
            self.stats.comment_lines += 1;
            return;
        }
        let index = self.mc_index;
        self.mc_index += 1;
        let nf = count_fields(rest, b',');
        if nf < 9 {
            self.reject(RejectReason::TooFewFields);
            return;
        }
        if nf > 9 {
            self.reject(RejectReason::TooManyFields);
            return;
        }
        let mut v = [0.0f64; 9];
        for (slot, field) in v.iter_mut().zip(rest.split(|&b| b == b',')) {
            match number(field) {
                Ok(x) => *slot = x,
                Err(reason) => {
                    self.reject(reason);
                    return;
                }
            }
        }
        let (acc, gyro, mag) = match kind {
            McKind::Raw => (
                [v[0], v[1], v[2]].map(|x| x / MOTIONCAL_ACC_LSB_PER_G * STANDARD_GRAVITY),
                [v[3], v[4], v[5]].map(|x| x / MOTIONCAL_GYRO_LSB_PER_DPS),
                [v[6], v[7], v[8]].map(|x| x / MOTIONCAL_MAG_LSB_PER_UT),
            ),
            // Adafruit unified units: m/s², rad/s, µT.
            McKind::Uni => ([v[0], v[1], v[2]], [v[3], v[4], v[5]].map(f64::to_degrees), [v[6], v[7], v[8]]),
        };
        // A huge raw count converted may still overflow to infinity.
        if !acc.iter().chain(&gyro).chain(&mag).all(|x| x.is_finite()) {
            self.reject(RejectReason::NotFinite);
            return;
        }
        self.stats.timestamps_synthesized = true;
        let sample = Sample {
            t_ms: index as f64 * self.synth_period_ms,
            sensor: 0,
            acc: Some(acc),
            gyro: Some(gyro),
            mag: Some(mag),
        };
        push_sample(sample, out, &mut self.stats);
    }
}


#[cfg(test)]
mod tests {
    use crate::protocol::tests::*;
    use crate::protocol::*;

    #[test]
    fn motioncal_raw() {
        let text = "Raw:8192,-16384,0,16,-32,0,100,-200,455\r\n\
                    Uni:9.81,-19.61,0.00,0.0175,-0.0349,0.0000,10.00,-20.00,45.50\r\n\
                    Cal1:0.000,0.000,0.000,0.000,0.000,0.000,0.000,0.000,0.000,50.000\r\n\
                    Cal2:1.0000,0.0000,0.0000,0.0000,1.0000,0.0000,0.0000,0.0000,1.0000\r\n\
                    Raw:0,0,8192,0,0,0,1,2,3\r\n\
                    Raw:0,0,8192,0,0,0,1,2\r\n\
                    Raw:0,0,8192,0,0,0,1,2,3\r\n";
        let cfg = ParserConfig { synth_period_ms: 20.0, ..ParserConfig::default() };
        let (recs, st, fmt) = parse_with(cfg, text.as_bytes());
        assert_eq!(fmt, Some(Format::MotionCal));
        let s = samples(&recs);
        assert_eq!(s.len(), 3);
        assert_eq!(s[0].t_ms, 0.0);
        assert_eq!(s[0].sensor, 0);
        assert_eq!(s[0].acc, Some([9.80665, -2.0 * 9.80665, 0.0]));
        assert_eq!(s[0].gyro, Some([1.0, -2.0, 0.0]));
        assert_eq!(s[0].mag, Some([10.0, -20.0, 45.5]));
        assert_eq!(s[1].t_ms, 20.0);
        assert_eq!(s[1].gyro, Some([0.0, 0.0, 0.0]), "zero gyro is still Some");
        // The rejected reading still advances the synthesized clock.
        assert_eq!(s[2].t_ms, 60.0);
        assert!(st.timestamps_synthesized);
        assert_eq!(st.comment_lines, 3, "Uni:, Cal1:, Cal2: ignored");
        assert_eq!(rejected(&st, RejectReason::TooFewFields), 1);
        assert_eq!(st.lines, 7);
    }

    #[test]
    fn motioncal_uni_first() {
        let text = "Uni: 9.81,0.00,0.00,1.0000,0.0000,-0.5000,10.00,20.00,30.00\nRaw:1,2,3,4,5,6,7,8,9\n";
        let (recs, st, _) = parse(text);
        let s = samples(&recs);
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].acc, Some([9.81, 0.0, 0.0]));
        assert_eq!(s[0].gyro, Some([1.0f64.to_degrees(), 0.0, (-0.5f64).to_degrees()]));
        assert_eq!(s[0].mag, Some([10.0, 20.0, 30.0]));
        assert_eq!(st.comment_lines, 1);
    }

    #[test]
    fn motioncal_sketch_preamble() {
        // What the Adafruit_AHRS calibration sketch prints before its data.
        let text = "Adafruit AHRS - IMU Calibration!\n\
                    Calibration filesys test\n\
                    Loaded existing calibration\n\
                    ------------------------------------\n\
                    Sensor:       LSM6DS_A\n\
                    Type:         Acceleration (m/s2)\n\
                    Min Value:    -156.91\n\
                    ------------------------------------\n\
                    \n\
                    Raw:1,2,3,4,5,6,7,8,9\n\
                    Uni:1,2,3,4,5,6,7,8,9\n\
                    Raw:1,2,3,4,5,6,7,8,9\n";
        let (recs, st, fmt) = parse(text);
        assert_eq!(fmt, Some(Format::MotionCal));
        assert_eq!(recs.len(), 2);
        assert_eq!(rejected(&st, RejectReason::BadHeader), 3);
        assert_eq!(rejected(&st, RejectReason::TooFewFields), 2);
        assert_eq!(st.comment_lines, 5);
        check_invariants(&st);
    }
}

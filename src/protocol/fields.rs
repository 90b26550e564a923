//! The fields of a data line read under a [`Layout`], their checks (sensor
//! id, pose number, whole vectors, finite numbers), and the records they
//! make.

use super::framing::trim;
use super::layout::{Col, Layout, KIND_ACC, KIND_GYRO, KIND_MAG};
use super::number::parse_f64;
use super::{Format, ParseStats, PoseRow, Record, RejectReason, Sample};
use crate::MAX_SENSORS;

/// The values of one data line, before they become records.
#[derive(Debug, Clone)]
pub(super) struct Fields {
    pub(super) t_ms: f64,
    pub(super) sensor: u8,
    pub(super) pose: u32,
    pub(super) vals: [[f64; 9]; MAX_SENSORS],
    /// Per slot, the components whose field was empty.
    pub(super) empty: [u16; MAX_SENSORS],
}

pub(super) fn push_sample(s: Sample, out: &mut Vec<Record>, stats: &mut ParseStats) {
    if let Some(n) = stats.samples_per_sensor.get_mut(usize::from(s.sensor)) {
        *n += 1;
    }
    stats.records += 1;
    out.push(Record::Sample(s));
}

/// Reads the fields of a numeric line under `layout`.
pub(super) fn parse_fields(layout: &Layout, line: &[u8], sep: u8, nf: usize) -> Result<Fields, RejectReason> {
    if nf < layout.cols.len() {
        return Err(RejectReason::TooFewFields);
    }
    if nf > layout.cols.len() {
        return Err(RejectReason::TooManyFields);
    }
    let mut f = Fields::new();
    for (col, field) in layout.cols.iter().zip(line.split(|&b| b == sep)) {
        match *col {
            Col::Ignore => {}
            Col::Time => f.t_ms = number(field)?,
            Col::Sensor => f.sensor = sensor_id(number(field)?).ok_or(RejectReason::SensorOutOfRange)?,
            Col::Pose => f.pose = pose_number(number(field)?).ok_or(RejectReason::NotANumber)?,
            Col::Comp { slot, comp } => {
                let slot = usize::from(slot);
                let comp = usize::from(comp);
                let t = trim(field);
                if t.is_empty() {
                    f.empty[slot] |= 1 << comp;
                } else {
                    f.vals[slot][comp] = finite(t)?;
                }
            }
        }
    }
    if !vectors_whole(layout, &f.empty) {
        return Err(RejectReason::NotANumber);
    }
    Ok(f)
}

impl Fields {
    pub(super) fn new() -> Fields {
        Fields { t_ms: 0.0, sensor: 0, pose: 0, vals: [[0.0; 9]; MAX_SENSORS], empty: [0; MAX_SENSORS] }
    }
}


/// A sensor id field's value as the id: integral and in `0..MAX_SENSORS`
/// (integral tested without a call to `trunc`).
#[inline]
pub(super) fn sensor_id(x: f64) -> Option<u8> {
    ((0.0..MAX_SENSORS as f64).contains(&x) && f64::from(x as u8) == x).then_some(x as u8)
}

/// A pose field's value as the pose number: integral and in `0..=u32::MAX`.
#[inline]
pub(super) fn pose_number(x: f64) -> Option<u32> {
    (x.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(&x)).then_some(x as u32)
}

/// Whether each vector of the layout is all there or all empty (`empty`:
/// the empty components of each slot, as [`Fields::empty`]).
#[inline]
pub(super) fn vectors_whole(layout: &Layout, empty: &[u16; MAX_SENSORS]) -> bool {
    layout.slot_mask.iter().zip(empty).all(|(mask, empty)| {
        [KIND_ACC, KIND_GYRO, KIND_MAG].into_iter().all(|kind| {
            let e = (empty >> (3 * kind)) & 7;
            (mask >> (3 * kind)) & 7 != 7 || e == 0 || e == 7
        })
    })
}

/// The records of a line read by [`parse_fields`].
pub(super) fn emit(layout: &Layout, f: &Fields, out: &mut Vec<Record>, stats: &mut ParseStats) {
    let vec3 = |slot: usize, kind: usize| -> Option<[f64; 3]> {
        let header = (layout.slot_mask[slot] >> (3 * kind)) & 7;
        let empty = (f.empty[slot] >> (3 * kind)) & 7;
        if header == 7 && empty == 0 {
            let v = &f.vals[slot];
            Some([v[3 * kind], v[3 * kind + 1], v[3 * kind + 2]])
        } else {
            None
        }
    };
    match layout.format {
        Format::Long | Format::MotionCal => push_sample(
            Sample {
                t_ms: f.t_ms,
                sensor: f.sensor,
                acc: vec3(0, KIND_ACC),
                gyro: vec3(0, KIND_GYRO),
                mag: vec3(0, KIND_MAG),
            },
            out,
            stats,
        ),
        Format::Wide => {
            for (slot, &mask) in layout.slot_mask.iter().enumerate() {
                if mask != 0 {
                    let sample = Sample {
                        t_ms: f.t_ms,
                        sensor: slot as u8, // < MAX_SENSORS
                        acc: vec3(slot, KIND_ACC),
                        gyro: vec3(slot, KIND_GYRO),
                        mag: vec3(slot, KIND_MAG),
                    };
                    push_sample(sample, out, stats);
                }
            }
        }
        Format::PoseTable => {
            stats.records += 1;
            out.push(Record::PoseRow(PoseRow {
                pose: f.pose,
                sensor: f.sensor,
                mag: vec3(0, KIND_MAG),
                acc: vec3(0, KIND_ACC),
            }));
        }
    }
}

/// A field that must hold a finite number.
#[inline]
pub(super) fn number(field: &[u8]) -> Result<f64, RejectReason> {
    finite(trim(field))
}

#[inline]
pub(super) fn finite(t: &[u8]) -> Result<f64, RejectReason> {
    match parse_f64(t) {
        None => Err(RejectReason::NotANumber),
        Some(x) if !x.is_finite() => Err(RejectReason::NotFinite),
        Some(x) => Ok(x),
    }
}

#[cfg(test)]
mod tests {
    use crate::protocol::tests::*;
    use crate::protocol::*;

    #[test]
    fn numbers_that_look_like_words_are_data() {
        assert_eq!(reason_of("nan,0,1,2,3,4,5,6,7,8,9\n"), Some(RejectReason::NotFinite));
        assert_eq!(reason_of("inf,0,1,2,3,4,5,6,7,8,9\n"), Some(RejectReason::NotFinite));
        assert_eq!(reason_of("Infinity,0,1,2,3,4,5,6,7,8,9\n"), Some(RejectReason::NotFinite));
    }

    #[test]
    fn empty_triples_are_none_partial_ones_rejected() {
        let (recs, st, _) = parse("1,3,,,,4,5,6,,,\n2,3,1,,3,4,5,6,7,8,9\n");
        assert_eq!(
            samples(&recs),
            vec![Sample { t_ms: 1.0, sensor: 3, acc: None, gyro: Some([4.0, 5.0, 6.0]), mag: None }]
        );
        assert_eq!(rejected(&st, RejectReason::NotANumber), 1);
    }

    #[test]
    fn signed_non_finite_words_are_not_finite() {
        for w in ["nan", "NaN", "-nan", "+nan", "inf", "-inf", "+Infinity", "INF", "1e999", "-1e400"] {
            let line = format!("1,0,1,2,{w},4,5,6,7,8,9\n");
            assert_eq!(reason_of(&line), Some(RejectReason::NotFinite), "{w}");
        }
    }
}

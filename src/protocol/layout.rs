//! Header lines and the column sets ([`Layout`]) they name: long form, wide
//! form, pose table; and the detection of the format from the first data
//! line when there is no header.

use super::fields::{emit, parse_fields};
use super::framing::{count_fields, trim};
use super::{Format, Record, RejectReason, State};
use crate::MAX_SENSORS;

/// Fields of a headerless wide line: `t_ms` and 9 values for each sensor.
pub(super) const WIDE_DEFAULT_FIELDS: usize = 1 + 9 * MAX_SENSORS;

/// What one column of a layout holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Col {
    /// An unknown column, skipped without being looked at.
    Ignore,
    /// `t_ms`.
    Time,
    /// `sensor`.
    Sensor,
    /// `pose`.
    Pose,
    /// One vector component: `slot` is the sensor id in the wide form and 0
    /// otherwise; `comp` is `3 * kind + axis` with kind 0 acc, 1 gyro, 2 mag.
    Comp { slot: u8, comp: u8 },
}

pub(super) const KIND_ACC: usize = 0;
pub(super) const KIND_GYRO: usize = 1;
pub(super) const KIND_MAG: usize = 2;

/// A column set: what each field of a line is.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Layout {
    pub(super) format: Format,
    pub(super) cols: Vec<Col>,
    /// Per slot, which of the 9 components the header names (always whole
    /// triples, checked when the header was read).
    pub(super) slot_mask: [u16; MAX_SENSORS],
}

impl Layout {
    pub(super) fn long_default() -> Layout {
        let mut cols = vec![Col::Time, Col::Sensor];
        cols.extend((0..9).map(|comp| Col::Comp { slot: 0, comp }));
        let mut slot_mask = [0u16; MAX_SENSORS];
        slot_mask[0] = 0x1ff;
        Layout { format: Format::Long, cols, slot_mask }
    }

    pub(super) fn wide_default() -> Layout {
        let mut cols = vec![Col::Time];
        let mut slot_mask = [0u16; MAX_SENSORS];
        for (slot, mask) in slot_mask.iter_mut().enumerate() {
            // `slot < MAX_SENSORS = 6`, fits u8.
            let slot = slot as u8;
            cols.extend((0..9).map(|comp| Col::Comp { slot, comp }));
            *mask = 0x1ff;
        }
        Layout { format: Format::Wide, cols, slot_mask }
    }
}

impl State {
    pub(super) fn data(&mut self, line: &[u8], sep: u8, out: &mut Vec<Record>) {
        let nf = count_fields(line, sep);
        let (layout, detecting) = match (self.format, &self.layout) {
            (Some(Format::MotionCal), _) => {
                self.reject(RejectReason::WrongFormat);
                return;
            }
            (Some(_), Some(layout)) => (layout, false),
            _ if nf == WIDE_DEFAULT_FIELDS => (&self.wide_default, true),
            _ => (&self.long_default, true),
        };
        match parse_fields(layout, line, sep, nf) {
            Ok(fields) => {
                emit(layout, &fields, out, &mut self.stats);
                if detecting {
                    self.format = Some(layout.format);
                    self.layout = Some(layout.clone());
                }
            }
            Err(reason) => self.reject(reason),
        }
    }
}

/// Reads a header line; None when it names no known column set.
pub(super) fn parse_header(line: &[u8], sep: u8) -> Option<Layout> {
    #[derive(Clone, Copy, PartialEq)]
    pub(super) enum Name {
        Unknown,
        Time,
        Sensor,
        Pose,
        /// kind * 3 + axis, and the sensor suffix for the wide form.
        Comp(u8, Option<u32>),
    }
    pub(super) fn name(f: &[u8]) -> Name {
        let lower = |i: usize| f.get(i).map(u8::to_ascii_lowercase);
        if f.eq_ignore_ascii_case(b"t_ms") {
            return Name::Time;
        }
        if f.eq_ignore_ascii_case(b"sensor") {
            return Name::Sensor;
        }
        if f.eq_ignore_ascii_case(b"pose") {
            return Name::Pose;
        }
        let kind = match lower(0) {
            Some(b'a') => 0,
            Some(b'g') => 1,
            Some(b'm') => 2,
            _ => return Name::Unknown,
        };
        let axis = match lower(1) {
            Some(b'x') => 0,
            Some(b'y') => 1,
            Some(b'z') => 2,
            _ => return Name::Unknown,
        };
        let comp = kind * 3 + axis;
        let digits = &f[2..];
        if digits.is_empty() {
            return Name::Comp(comp, None);
        }
        if digits.len() > 3 || !digits.iter().all(u8::is_ascii_digit) {
            return Name::Unknown;
        }
        let n = digits.iter().fold(0u32, |n, &d| n * 10 + u32::from(d - b'0'));
        Name::Comp(comp, Some(n))
    }

    let names: Vec<Name> = line.split(|&b| b == sep).map(|f| name(trim(f))).collect();
    let has = |n: &Name| names.iter().filter(|x| *x == n).count();
    let (n_time, n_sensor, n_pose) = (has(&Name::Time), has(&Name::Sensor), has(&Name::Pose));
    if n_time > 1 || n_sensor > 1 || n_pose > 1 {
        return None;
    }
    let format = if n_pose == 1 {
        if n_sensor != 1 {
            return None;
        }
        Format::PoseTable
    } else if n_sensor == 1 {
        if n_time != 1 {
            return None;
        }
        Format::Long
    } else if n_time == 1 {
        Format::Wide
    } else {
        return None;
    };

    let mut cols = Vec::with_capacity(names.len());
    let mut slot_mask = [0u16; MAX_SENSORS];
    for n in &names {
        let col = match (*n, format) {
            (Name::Time, Format::PoseTable) => Col::Ignore,
            (Name::Time, _) => Col::Time,
            (Name::Sensor, _) => Col::Sensor,
            (Name::Pose, _) => Col::Pose,
            // Pose rows have no gyroscope.
            (Name::Comp(c, None), Format::PoseTable) if usize::from(c) / 3 == KIND_GYRO => Col::Ignore,
            (Name::Comp(c, None), Format::Long | Format::PoseTable) => Col::Comp { slot: 0, comp: c },
            (Name::Comp(c, Some(s)), Format::Wide) => {
                let slot = usize::try_from(s).ok().filter(|&s| s < MAX_SENSORS)?;
                // slot < MAX_SENSORS = 6, fits u8.
                Col::Comp { slot: slot as u8, comp: c }
            }
            _ => Col::Ignore,
        };
        if let Col::Comp { slot, comp } = col {
            let bit = 1u16 << comp;
            let mask = &mut slot_mask[usize::from(slot)];
            if *mask & bit != 0 {
                return None; // the same component twice
            }
            *mask |= bit;
        }
        cols.push(col);
    }
    // Whole triples only, and at least one.
    for mask in slot_mask {
        for kind in [KIND_ACC, KIND_GYRO, KIND_MAG] {
            let bits = (mask >> (3 * kind)) & 7;
            if bits != 0 && bits != 7 {
                return None;
            }
        }
    }
    if slot_mask.iter().all(|&m| m == 0) {
        return None;
    }
    Some(Layout { format, cols, slot_mask })
}

#[cfg(test)]
mod tests {
    use crate::protocol::tests::*;
    use crate::protocol::*;

    #[test]
    fn header_sets_column_order_and_ignores_unknown_columns() {
        let text = "mz,my,mx,extra,sensor,t_ms\n3,2,1,whatever,5,100\n";
        let (recs, st, fmt) = parse(text);
        assert_eq!(fmt, Some(Format::Long));
        assert_eq!(st.header_lines, 1);
        assert_eq!(
            samples(&recs),
            vec![Sample { t_ms: 100.0, sensor: 5, acc: None, gyro: None, mag: Some([1.0, 2.0, 3.0]) }]
        );
        // Case does not matter; a pandas index column (empty name) is ignored.
        let text = ",T_MS,Sensor,AX,AY,AZ\n0,5,1,1,2,3\n1,6,1,4,5,6\n";
        let (recs, st, _) = parse(text);
        assert_eq!(st.header_lines, 1);
        let s = samples(&recs);
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].acc, Some([4.0, 5.0, 6.0]));
        assert_eq!(s[1].t_ms, 6.0);
    }

    #[test]
    fn bad_headers_are_rejected_and_change_nothing() {
        for h in [
            "foo,bar\n",
            "t_ms,sensor,ax,ay\n",                  // partial triple
            "t_ms,sensor,mx,my,mz,mx\n",            // duplicate
            "t_ms,t_ms,sensor,mx,my,mz\n",          // duplicate
            "sensor,mx,my,mz\n",                    // no t_ms
            "t_ms,sensor\n",                        // no vector
            "t_ms,mx6,my6,mz6\n",                   // sensor 6 in the wide form
            "Adafruit AHRS - IMU Calibration!\n",   // firmware banner
        ] {
            let text = h.to_string() + LINE;
            let (recs, st, fmt) = parse(&text);
            assert_eq!(rejected(&st, RejectReason::BadHeader), 1, "{h}");
            assert_eq!(st.header_lines, 0, "{h}");
            assert_eq!(recs.len(), 1, "{h}: default order stays");
            assert_eq!(fmt, Some(Format::Long));
        }
        // A bad header later keeps the columns in force.
        let (recs, st, _) = parse("t_ms,sensor,mx,my,mz\nbogus\n1,0,1,2,3\n");
        assert_eq!(rejected(&st, RejectReason::BadHeader), 1);
        assert_eq!(samples(&recs)[0].mag, Some([1.0, 2.0, 3.0]));
    }

    #[test]
    fn wide_form_with_header() {
        let text = "t_ms,mx0,my0,mz0,ax3,ay3,az3,mx3,my3,mz3\n10,1,2,3,4,5,6,7,8,9\n";
        let (recs, st, fmt) = parse(text);
        assert_eq!(fmt, Some(Format::Wide));
        assert_eq!(
            samples(&recs),
            vec![
                Sample { t_ms: 10.0, sensor: 0, acc: None, gyro: None, mag: Some([1.0, 2.0, 3.0]) },
                Sample {
                    t_ms: 10.0,
                    sensor: 3,
                    acc: Some([4.0, 5.0, 6.0]),
                    gyro: None,
                    mag: Some([7.0, 8.0, 9.0])
                },
            ]
        );
        assert_eq!(st.samples_per_sensor, [1, 0, 0, 1, 0, 0]);
        assert_eq!(st.records, 2);
        // A bad field rejects the whole line.
        let (recs, st, _) = parse("t_ms,mx0,my0,mz0,mx1,my1,mz1\n1,1,2,3,4,x,6\n");
        assert!(recs.is_empty());
        assert_eq!(rejected(&st, RejectReason::NotANumber), 1);
    }

    #[test]
    fn wide_form_without_header_has_55_fields() {
        let mut line = String::from("7");
        for s in 0..6 {
            for c in 0..9 {
                line.push_str(&format!(",{}", s * 10 + c));
            }
        }
        line.push('\n');
        let (recs, st, fmt) = parse(&line);
        assert_eq!(fmt, Some(Format::Wide));
        let s = samples(&recs);
        assert_eq!(s.len(), 6);
        assert_eq!(s[4].sensor, 4);
        assert_eq!(s[4].acc, Some([40.0, 41.0, 42.0]));
        assert_eq!(s[4].mag, Some([46.0, 47.0, 48.0]));
        assert_eq!(st.samples_per_sensor, [1; 6]);
        // Once the stream is long form, 55 fields are too many; once wide, 11 too few.
        let (_, st, _) = parse(&(LINE.to_string() + &line));
        assert_eq!(rejected(&st, RejectReason::TooManyFields), 1);
        let (_, st, _) = parse(&(line.clone() + LINE));
        assert_eq!(rejected(&st, RejectReason::TooFewFields), 1);
        // 56 fields: long form, too many.
        let line56 = line.trim_end().to_string() + ",1\n";
        assert_eq!(reason_of(&line56), Some(RejectReason::TooManyFields));
    }

    #[test]
    fn pose_table() {
        let text = "pose,sensor,mx,my,mz,ax,ay,az\n0,1,10,20,30,0,0,9.8\n1,0,,,,1,2,3\n";
        let (recs, st, fmt) = parse(text);
        assert_eq!(fmt, Some(Format::PoseTable));
        assert_eq!(
            recs,
            vec![
                Record::PoseRow(PoseRow {
                    pose: 0,
                    sensor: 1,
                    mag: Some([10.0, 20.0, 30.0]),
                    acc: Some([0.0, 0.0, 9.8])
                }),
                Record::PoseRow(PoseRow { pose: 1, sensor: 0, mag: None, acc: Some([1.0, 2.0, 3.0]) }),
            ]
        );
        assert_eq!(st.records, 2);
        assert_eq!(st.samples_per_sensor, [0; 6]);
        // Columns in any order, acc missing; bad pose id.
        let (recs, st, _) = parse("sensor,mz,pose,mx,my\n2,3,7,1,2\n2,3,-1,1,2\n2,3,1.5,1,2\n");
        assert_eq!(
            recs,
            vec![Record::PoseRow(PoseRow { pose: 7, sensor: 2, mag: Some([1.0, 2.0, 3.0]), acc: None })]
        );
        assert_eq!(rejected(&st, RejectReason::NotANumber), 2);
    }

    #[test]
    fn wrong_format_and_header_switch() {
        let text = LINE.to_string() + "Raw:1,2,3,4,5,6,7,8,9\nCal1:1,2\n";
        let (recs, st, fmt) = parse(&text);
        assert_eq!(recs.len(), 1);
        assert_eq!(fmt, Some(Format::Long));
        assert_eq!(rejected(&st, RejectReason::WrongFormat), 2);

        let text = "Raw:1,2,3,4,5,6,7,8,9\n".to_string() + LINE;
        let (recs, st, fmt) = parse(&text);
        assert_eq!(recs.len(), 1);
        assert_eq!(fmt, Some(Format::MotionCal));
        assert_eq!(rejected(&st, RejectReason::WrongFormat), 1);

        // A valid header switches the format and columns.
        let text = "Raw:1,2,3,4,5,6,7,8,9\nt_ms,sensor,mx,my,mz\n5,1,1,2,3\npose,sensor,mx,my,mz\n3,1,1,2,3\n";
        let (recs, st, fmt) = parse(text);
        assert_eq!(fmt, Some(Format::PoseTable));
        assert_eq!(st.header_lines, 2);
        assert_eq!(recs.len(), 3);
        assert!(matches!(recs[1], Record::Sample(Sample { sensor: 1, .. })));
        assert!(matches!(recs[2], Record::PoseRow(PoseRow { pose: 3, .. })));
    }
}

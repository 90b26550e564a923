//! Writing a sample as a canonical long-form v1 line (what the simulator and
//! the page's recordings write).

use super::Sample;

/// Writes one sample as a canonical long-form v1 line, with `"\n"`:
/// `t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz`.
///
/// Numbers use Rust's shortest round-trip formatting: `{}` (plain decimals)
/// for 0 and magnitudes in `[1e-5, 1e16)`, `{:e}` (e.g. `1.5e-7`) otherwise,
/// so that the line parses back to the very same f64 values. A vector that is
/// `None` is written as three empty fields (`,,`), which the parser reads back
/// as `None`. Non-finite values are written as Rust prints them (`NaN`,
/// `inf`) and are rejected ([`RejectReason::NotFinite`]) when read.
pub fn write_sample_line(s: &Sample, out: &mut String) {
    use std::fmt::Write;
    fn num(out: &mut String, x: f64) {
        let a = x.abs();
        // Writing to a String cannot fail.
        let _ = if a == 0.0 || (1e-5..1e16).contains(&a) || !a.is_finite() {
            write!(out, "{x}")
        } else {
            write!(out, "{x:e}")
        };
    }
    num(out, s.t_ms);
    let _ = write!(out, ",{}", s.sensor);
    for v in [s.acc, s.gyro, s.mag] {
        match v {
            Some(v) => {
                for x in v {
                    out.push(',');
                    num(out, x);
                }
            }
            None => out.push_str(",,,"),
        }
    }
    out.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::tests::*;
    use crate::protocol::*;

    #[test]
    fn write_sample_line_format() {
        let s = Sample {
            t_ms: 1230.0,
            sensor: 2,
            acc: Some([0.1234, -9.8012, 0.0312]),
            gyro: Some([0.012, -0.034, 0.001]),
            mag: Some([20.123, -3.456, 44.01]),
        };
        let mut line = String::new();
        write_sample_line(&s, &mut line);
        assert_eq!(line, "1230,2,0.1234,-9.8012,0.0312,0.012,-0.034,0.001,20.123,-3.456,44.01\n");
        let s2 = Sample { acc: None, gyro: None, mag: Some([1e-7, 2.5e20, -0.0]), ..s };
        line.clear();
        write_sample_line(&s2, &mut line);
        assert_eq!(line, "1230,2,,,,,,,1e-7,2.5e20,-0\n");
        assert_eq!(samples(&parse(&line).0), vec![s2]);
    }
}

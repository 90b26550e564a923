//! The text rendering of a report and of the paper example (`rodcal solve`
//! without `--json`, `rodcal paper`): the CLI's view, kept out of the report
//! schema module (and in the library so that the fuzz target renders it).
//!
//! May import: `report`, `analysis` (the paper example's type).

use std::fmt::Write as _;

use crate::report::*;

fn mat(s: &mut String, m: &Mat, indent: &str) {
    for r in m {
        let _ = writeln!(s, "{indent}[ {:>9.5} {:>9.5} {:>9.5} ]", r[0], r[1], r[2]);
    }
}

fn mark(p: bool) -> &'static str {
    if p {
        "pass"
    } else {
        "FAIL"
    }
}

fn eq7(s: &mut String, name: &str, c: &Option<Eq7Check>, tol: &Tolerance) {
    let Some(c) = c else {
        let _ = writeln!(s, "  Paper eq. 7, {name}: no data");
        return;
    };
    match (&c.matrix, c.det, c.orthogonality_error) {
        (Some(m), Some(d), Some(o)) => {
            let _ = writeln!(
                s,
                "  Paper eq. 7, {name:<13}  det {d:.4} (eq. 9)   |R'R - I| {o:.4} (eq. 8)   {}  (tolerance {})",
                mark(c.pass),
                tol.det
            );
            mat(s, m, "      ");
            if let Some(p) = &c.polar {
                let _ = writeln!(s, "      polar decomposition: turns {:.2}°, stretch diagonal {:.4} {:.4} {:.4}", p.angle_deg, p.stretch[0][0], p.stretch[1][1], p.stretch[2][2]);
            }
            if let Some(k) = &c.calibrated {
                let _ = writeln!(s, "      after intrinsic calibration: det {:.4}, |R'R - I| {:.4}  {}", k.det, k.orthogonality_error, mark(k.pass));
            }
        }
        _ => {
            let _ = writeln!(s, "  Paper eq. 7, {name:<13}  SINGULAR: {}", c.message.clone().unwrap_or_default());
        }
    }
}

/// How the lines of an input without times were stamped.
fn line_rate(r: Option<&crate::report::LineRate>) -> String {
    use crate::report::RateSource;
    let Some(r) = r else { return "stamped at a rate not known yet".into() };
    match (r.source, r.uncertainty_hz) {
        (RateSource::Magnetometer, Some(u)) => format!("stamped at {:.1} ± {:.1} Hz (estimated from the gyroscope and magnetometer)", r.hz, u),
        (RateSource::Given, _) => format!("stamped at {} Hz (given with --rate)", r.hz),
        _ => format!(
            "stamped at {} Hz, assumed: the gyroscope did not tell the rate (no gyroscope, or too little turning); if the lines came at another rate, give it with --rate",
            r.hz
        ),
    }
}

pub fn render(r: &Report) -> String {
    let mut s = String::new();
    let fmt = r.input.format.map(|f| format!("{f:?}").to_lowercase()).unwrap_or_else(|| "unknown".into());
    let _ = writeln!(
        s,
        "{} — reference sensor {}, {} poses\ninput: {fmt}, {} lines, {} rejected{}\n",
        r.generator,
        r.reference,
        r.poses,
        r.input.lines,
        r.input.rejected_lines,
        if r.input.rejected_by_reason.is_empty() {
            String::new()
        } else {
            let v: Vec<String> = r
                .input
                .rejected_by_reason
                .iter()
                .map(|(k, n)| format!("{n} {}", k.as_str()))
                .collect();
            format!(" ({})", v.join(", "))
        }
    );
    if r.input.timestamps_synthesized {
        let _ = writeln!(s, "timestamps: none in the input, {}\n", line_rate(r.input.line_rate.as_ref()));
    }
    let _ = writeln!(s, "Field: {} — {}\n", r.homogeneity.verdict, r.homogeneity.message);
    for sr in &r.sensors {
        let _ = writeln!(s, "Sensor {} ({} poses with the reference)", sr.sensor, sr.poses_used);
        eq7(&mut s, "magnetometer", &sr.least_squares.magnetometer, &r.tolerance);
        eq7(&mut s, "accelerometer", &sr.least_squares.accelerometer, &r.tolerance);
        match &sr.rotation {
            Some(rot) => {
                let _ = writeln!(
                    s,
                    "  Recommended rotation ({}): {:.3}° ± {:.3}°, det {:.12}",
                    rot.quantities.join(" + "),
                    rot.angle_deg,
                    rot.uncertainty_deg,
                    rot.det
                );
                mat(&mut s, &rot.matrix, "      ");
            }
            None => {
                let _ = writeln!(s, "  Recommended rotation: not determined");
            }
        }
        for (name, q) in [
            ("magnetometer", &sr.by_quantity.magnetometer),
            ("accelerometer", &sr.by_quantity.accelerometer),
            ("gyroscope", &sr.by_quantity.gyroscope),
        ] {
            if let Some(q) = q {
                let _ = writeln!(
                    s,
                    "    {name:<13} alone: {:.3}° ± {:.3}° ({} vectors, {} pairs){}",
                    q.angle_deg,
                    q.uncertainty_deg,
                    q.vectors,
                    q.pairs,
                    q.dropped_because.as_ref().map(|d| format!(" — left out: {d}")).unwrap_or_default()
                );
            }
        }
        if let Some(m) = &sr.moved {
            let _ = writeln!(
                s,
                "    MOVED by {:.2}° between poses {} and {}: the rotation above is the latest mounting's ({} poses); the first mounting's was",
                m.angle_deg, m.between_poses[0], m.between_poses[1], m.poses_after
            );
            mat(&mut s, &m.rotation_before, "      ");
        }
        for (k, v) in &sr.disagreement_deg {
            let _ = writeln!(s, "    angle {}: {v:.3}°", k.replace('_', " vs "));
        }
        s.push('\n');
    }
    let _ = writeln!(s, "Intrinsic calibration (calibrated = S · (raw − offset))");
    for i in &r.intrinsic {
        let _ = writeln!(s, "  Sensor {}", i.sensor);
        match &i.magnetometer {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "    magnetometer ({} fit on {} {} points): offset [{:.2} {:.2} {:.2}] µT, field {:.2} µT, spread {:.2} % → {:.2} %, gaps {}, wobble {:.2} %, fit error {:.2} %, outliers {}",
                    m.model, m.points, m.source, m.offset[0], m.offset[1], m.offset[2], m.field_ut, m.raw_field_spread_pct, m.field_spread_pct, m.gaps, m.wobble_pct, m.fit_error_pct, m.outliers
                );
                mat(&mut s, &m.soft_iron, "      ");
                if let Some(al) = &m.alignment {
                    let _ = writeln!(
                        s,
                        "    magnetometer → accelerometer axes ({}, {}): turned {:.3}° ± {:.3}°{}, dip residual {:.3}° over {} poses",
                        if al.proper { "proper" } else { "a reflection" },
                        if al.applied { "applied" } else { "too uncertain, not applied" },
                        al.angle_deg,
                        al.uncertainty_deg,
                        al.convention.as_ref().map(|c| format!(" from {c}")).unwrap_or_default(),
                        al.residual_deg,
                        al.poses
                    );
                    mat(&mut s, &al.matrix, "      ");
                }
            }
            None => {
                let _ = writeln!(s, "    magnetometer: not determined");
            }
        }
        match &i.accelerometer {
            Some(a) => {
                let _ = writeln!(
                    s,
                    "    accelerometer ({} fit on {} points): bias [{:.4} {:.4} {:.4}] m/s², |g| spread {:.3} % → {:.3} %",
                    a.model, a.points, a.bias[0], a.bias[1], a.bias[2], a.raw_magnitude_spread_pct, a.magnitude_spread_pct
                );
                mat(&mut s, &a.scale, "      ");
            }
            None => {
                let _ = writeln!(s, "    accelerometer: not determined");
            }
        }
        if let Some(g) = &i.gyroscope {
            let _ = writeln!(s, "    gyroscope bias [{:.3} {:.3} {:.3}] deg/s", g.bias[0], g.bias[1], g.bias[2]);
        }
    }
    if !r.warnings.is_empty() {
        let _ = writeln!(s, "\nWarnings");
        for w in &r.warnings {
            let _ = writeln!(s, "  [{}] {}", w.code, w.message);
        }
    }
    s
}

pub fn render_paper(p: &crate::analysis::PaperExample) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{}\n", p.source);
    let tol = Tolerance { det: 0.02, orthogonality: 0.02 };
    eq7(&mut s, "magnetometer", &Some(p.magnetometer.clone()), &tol);
    eq7(&mut s, "accelerometer", &Some(p.accelerometer.clone()), &tol);
    let _ = writeln!(s, "  (the paper prints det {} and {}, eq. 11)", p.paper_det[0], p.paper_det[1]);
    if let Some(a) = p.angle_between_deg {
        let _ = writeln!(s, "  angle between the two rotations: {a:.2}°");
    }
    for w in &p.warnings {
        let _ = writeln!(s, "  [{}] {}", w.code, w.message);
    }
    s
}

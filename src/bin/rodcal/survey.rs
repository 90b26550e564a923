//! `rodcal survey`: survey samples from a rod recording, its calibration
//! report and a positions file (docs/map.md). The correction is the page's
//! (rodcal::survey::SurveyStream); the join is rodcal::survey::path.

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};

use rodcal::map::samples::PROVENANCE_PREFIX;
use rodcal::map::MapKind;
use rodcal::survey::path::{JoinConfig, Joiner, Positions};
use rodcal::survey::{Calibration, Correction, SurveyStream};

use crate::cli::{io_reason, out, value, Fail};

/// A sensor whose mean tilt against the rod's "up" (still cycles) is larger
/// than this, degrees, is not on the rod the report calibrated: the rod's
/// own rotations leave the accelerometers' noise and the rotations'
/// uncertainty (tenths of a degree), another rod's mountings differ by
/// degrees (2.4° to 4.2° between two simulated rods).
const MAX_TILT_DEG: f64 = 2.0;


fn open(file: &str, what: &str) -> Result<File, Fail> {
    let path = std::path::Path::new(file);
    if path.is_dir() {
        return Err(Fail::Input(format!("{file}: is a directory, not {what}")));
    }
    File::open(path).map_err(|e| Fail::Input(format!("{file}: cannot open: {}", io_reason(&e))))
}

fn read_calibration(file: &str) -> Result<Correction, Fail> {
    let mut text = String::new();
    open(file, "a calibration report")?
        .read_to_string(&mut text)
        .map_err(|e| Fail::Input(format!("{file}: cannot read: {}", io_reason(&e))))?;
    if text.trim().is_empty() {
        return Err(Fail::Input(format!("{file}: the file is empty, not a rodcal.report/1 document")));
    }
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| Fail::Input(format!("{file}: not JSON: {e}")))?;
    let schema = v.get("schema").and_then(|s| s.as_str());
    if schema != Some(rodcal::report::SCHEMA) {
        return Err(Fail::Input(format!("{file}: not a rodcal.report/1 document (schema {})", schema.unwrap_or("missing"))));
    }
    let cal: Calibration = serde_json::from_value(v).map_err(|e| Fail::Input(format!("{file}: not a rodcal.report/1 document: {e}")))?;
    Correction::new(&cal).map_err(|e| Fail::Input(format!("{file}: {e}")))
}

pub(crate) fn run(args: &[String]) -> Result<(), Fail> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args.iter().cloned());
    let mut recording: Option<String> = None;
    let mut calibration: Option<String> = None;
    let mut positions: Option<String> = None;
    let mut out_file: Option<String> = None;
    let mut cfg = JoinConfig::default();
    let num = |flag: &str, v: String| -> Result<f64, Fail> {
        v.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| Fail::Usage(format!("{flag}: not a valid number: '{v}'")))
    };
    while let Some(arg) = p.next().map_err(|e| Fail::Usage(e.to_string()))? {
        match arg {
            Short('c') | Long("calibration") => calibration = Some(value(&mut p, "--calibration")?),
            Short('p') | Long("positions") => positions = Some(value(&mut p, "--positions")?),
            Short('o') | Long("out") => out_file = Some(value(&mut p, "--out")?),
            Long("heights") => {
                let v = value(&mut p, "--heights")?;
                cfg.heights_m = v.split(',').map(|s| num("--heights", s.trim().to_string())).collect::<Result<_, _>>()?;
            }
            Long("bin-ms") => cfg.bin_ms = num("--bin-ms", value(&mut p, "--bin-ms")?)?,
            Long("max-gap-ms") => cfg.max_gap_ms = num("--max-gap-ms", value(&mut p, "--max-gap-ms")?)?,
            Long("min-still-ms") => cfg.min_still_ms = num("--min-still-ms", value(&mut p, "--min-still-ms")?)?,
            Value(v) if recording.is_none() => {
                recording = Some(v.into_string().map_err(|_| Fail::Usage("file name is not valid text".into()))?)
            }
            Value(v) => return Err(Fail::Usage(format!("unexpected argument '{}'", v.to_string_lossy()))),
            _ => return Err(Fail::Usage(arg.unexpected().to_string())),
        }
    }
    let recording = recording.ok_or_else(|| Fail::Usage("survey needs a RECORDING (the rod stream 'rodcal solve' reads)".into()))?;
    let calibration = calibration.ok_or_else(|| Fail::Usage("survey needs --calibration REPORT.json (what 'rodcal solve --json' writes)".into()))?;
    let positions = positions.ok_or_else(|| Fail::Usage("survey needs --positions POSITIONS.csv (t_ms,x_m,y_m[,heading_deg] or x_m,y_m[,heading_deg])".into()))?;
    let out_file = out_file.ok_or_else(|| Fail::Usage("survey needs --out SAMPLES.csv".into()))?;
    let correction = read_calibration(&calibration)?;
    let pos = Positions::read(BufReader::new(open(&positions, "a positions file")?)).map_err(|e| Fail::Input(format!("{positions}: {e}")))?;
    let pos_counts = pos.counts.clone();
    let has_heading = pos.has_heading;
    let mut join = Joiner::new(pos, cfg.clone()).map_err(|e| Fail::Usage(e.to_string()))?;
    let mut stream = SurveyStream::new(correction);
    // The recording, streamed in 64 KiB chunks; the rows of each chunk are joined at once.
    let mut reader: Box<dyn Read> = if recording == "-" { Box::new(io::stdin().lock()) } else { Box::new(open(&recording, "a recording")?) };
    let mut buf = vec![0u8; 64 * 1024];
    let mut rows = Vec::new();
    let mut bytes = 0u64;
    loop {
        match reader.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                bytes += n as u64;
                rows.clear();
                stream.feed(&buf[..n], &mut rows);
                join.push(&rows);
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(Fail::Input(format!("{recording}: cannot read: {}", io_reason(&e)))),
        }
    }
    rows.clear();
    stream.finish(&mut rows);
    join.push(&rows);
    if bytes == 0 {
        return Err(Fail::Input(format!("{recording}: the file is empty")));
    }
    // A rotation of another rod shows as sensors that disagree about gravity.
    let tilts = stream.mean_tilt_deg();
    let bad: Vec<String> = tilts
        .iter()
        .enumerate()
        .filter_map(|(k, t)| t.filter(|t| *t > MAX_TILT_DEG).map(|t| format!("sensor {k} by {t:.1}°")))
        .collect();
    if !bad.is_empty() {
        return Err(Fail::Input(format!(
            "{calibration}: the calibration does not fit this recording's rod: on the still rod its rotations leave the sensors' gravity apart ({}; more than {MAX_TILT_DEG}°, which a calibration of this rod does not leave). Was it made for another rod?",
            bad.join(", ")
        )));
    }
    let joined = join.finish().map_err(|e| Fail::Input(format!("{recording} with {positions}: {e}")))?;
    if joined.samples.is_empty() {
        return Err(Fail::Input(format!("{recording}: no calibrated sensor has a field in the cycles with a position")));
    }
    let mut notes = Vec::new();
    if !pos_counts.skipped.is_empty() {
        notes.push(format!("{positions}: skipped {}", pos_counts.describe_skipped()));
    }
    let uncal = stream.uncalibrated_sensors();
    if !uncal.is_empty() {
        let list: Vec<String> = uncal.iter().map(|k| k.to_string()).collect();
        notes.push(format!(
            "sensor(s) {} of the recording are not corrected by {calibration} (no magnetometer calibration or no rotation) and are left out",
            list.join(", ")
        ));
    }
    if !joined.sensors_without_height.is_empty() {
        let list: Vec<String> = joined.sensors_without_height.iter().map(|k| k.to_string()).collect();
        notes.push(format!("sensor(s) {} have no height in --heights and are left out", list.join(", ")));
    }
    if stream.unlevelled > 0 {
        notes.push(format!("{} cycle(s) had no calibrated accelerometer to level them and are left out", stream.unlevelled));
    }
    if joined.cycles_outside > 0 {
        notes.push(format!("{} cycle(s) before the first or after the last position are left out", joined.cycles_outside));
    }
    if joined.cycles_in_gap > 0 {
        notes.push(format!("{} cycle(s) in gaps of the positions longer than {} ms are left out", joined.cycles_in_gap, cfg.max_gap_ms));
    }
    let hf = joined.kind == MapKind::HeadingFree;
    let provenance = serde_json::json!({
        "recording": recording,
        "calibration": calibration,
        "positions": positions,
        "heading": if hf { "unknown: heading-free samples (|B|, vertical, horizontal magnitude)" } else { "from the positions file" },
    });
    let write = || -> io::Result<()> {
        let mut o = BufWriter::new(File::create(&out_file)?);
        writeln!(o, "{PROVENANCE_PREFIX}{provenance}")?;
        writeln!(o, "t_s,x_m,y_m,z_m,sensor,{}", if hf { "b_total,b_vertical,b_horizontal" } else { "bx,by,bz" })?;
        for s in &joined.samples {
            let (x, v) = (s.sample.position_m, s.sample.value_ut);
            writeln!(o, "{},{},{},{},{},{:.5},{:.5},{:.5}", s.t_s, x[0], x[1], x[2], s.sensor, v[0], v[1], v[2])?;
        }
        o.flush()
    };
    write().map_err(|e| Fail::Output(format!("{out_file}: cannot write: {}", io_reason(&e))))?;
    let mut t = format!(
        "survey: {} samples from {} cycles ({})\n",
        joined.samples.len(),
        joined.cycles_used,
        if joined.poses > 0 { format!("{} still poses, one position each", joined.poses) } else { format!("joined on time, bins of {} ms", cfg.bin_ms) }
    );
    let max_tilt = tilts.iter().flatten().fold(0.0f64, |a, &b| a.max(b));
    t += &format!("calibration: {calibration}; the sensors agree about gravity to {max_tilt:.2}° on the still rod\n");
    t += if has_heading {
        "heading: from the positions file; samples are bx,by,bz in the world frame (µT)\n"
    } else {
        "heading: not given, not invented; samples are heading-free: b_total, b_vertical, b_horizontal (µT); map them with 'rodcal map fit'\n"
    };
    for n in &notes {
        t += &format!("  {n}\n");
    }
    t += &format!("wrote {out_file}\n");
    out(&t)
}

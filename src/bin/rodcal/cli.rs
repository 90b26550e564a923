//! The command line proper: arguments, files, output and exit codes.

use std::fs::File;
use std::io::{self, Read, Write};
use std::path::PathBuf;
use std::sync::mpsc;
use std::process::ExitCode;

use rodcal::engine::{Engine, EngineConfig};
use rodcal::protocol::{Parser, Record};
use rodcal::sim::{SimConfig, Simulator};

const USAGE: &str = "\
rodcal — calibrate a rod of MEMS magnetometer/IMU sensors

Usage:
  rodcal solve FILE [--reference K] [--rate HZ] [--json | --format text|json|csv|c|motioncal]
  rodcal simulate [--seed N] [--poses N] [--motion random|yaw_only|sweep] [--iron]
                  [--turned K] [--sensors N] [--format long|wide|motioncal_raw]
                  [--set FIELD=JSON]... [--truth FILE]  > stream.csv
  rodcal simulate building [--seed N] [--width M] [--depth M] [--spacing M] [--offset X,Y]
                  [--heights Z,Z,...] [--noise UT] [--move-dipole DX,DY] [--heading-free]
                  [--points N]  > samples.csv
  rodcal survey RECORDING --calibration REPORT.json --positions POSITIONS.csv --out SAMPLES.csv
                [--heights Z,Z,...] [--bin-ms MS] [--max-gap-ms MS] [--min-still-ms MS]
  rodcal map fit SAMPLES.csv... --out MAP.json [--basis M] [--heading-free] [--units U]
                 [--hyper MAG,LEN,NOISE | --hyper-from MAP.json] [--subsample N] [--search-basis M]
  rodcal map predict MAP.json POINTS.csv      > predictions.csv
  rodcal map compare MAP.json SAMPLES.csv [--json] [--units U]
  rodcal map grid MAP.json --step M [--z M]   > grid.csv
  rodcal paper [--json]
  rodcal --version | --help

solve     reads a recording (rod protocol v1 long or wide form, a pose table, or
          MotionCal Raw:/Uni: lines; '-' reads standard input) and prints each
          sensor's eq. 7 matrices with their det and R'R - I checks, the proper
          rotation with its uncertainty, the intrinsic calibration and the warnings.
          MotionCal lines carry no time: their line rate is estimated from the
          gyroscope and magnetometer, or given with --rate.
simulate  writes a simulated rod stream; --truth writes the true rotations and
          errors as JSON. --set sets any simulator field (docs/simulator.md).
paper     checks the paper's published eq. 10 matrices.
survey    turns a rod recording into survey samples: each calibrated sensor's field
          (the report's intrinsics and rotation, levelled by gravity) at its height
          on the rod, where the positions file puts the rod (joined on t_ms, or one
          position per still pose); without heading_deg the samples are heading-free.
map       the field map of a survey (docs/map.md): fit a curl-free GP to survey
          samples (CSV with x_m,y_m[,z_m] and bx,by,bz in µT), predict from it,
          compare new samples with it, or write a grid (--units mG|nT|G|mT|T: the
          samples' field unit, µT by default); 'simulate building'
          writes the samples of a simulated survey of a simulated building.

Exit codes: 0 ok, 1 unreadable input or no usable poses, 2 usage error, 3 output error.
";

pub(crate) enum Fail {
    Usage(String),
    Input(String),
    Output(String),
}

pub fn main() -> ExitCode {
    // One line, no backtrace, even if something unforeseen panics.
    std::panic::set_hook(Box::new(|info| {
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown".into());
        eprintln!("rodcal: internal error: {msg} (please report it with the input file)");
    }));
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Fail::Usage(m)) => {
            eprintln!("rodcal: {m}\nTry 'rodcal --help'.");
            ExitCode::from(2)
        }
        Err(Fail::Input(m)) => {
            eprintln!("rodcal: {m}");
            ExitCode::from(1)
        }
        Err(Fail::Output(m)) => {
            eprintln!("rodcal: {m}");
            ExitCode::from(3)
        }
    }
}

fn run(args: &[String]) -> Result<(), Fail> {
    match args.first().map(String::as_str) {
        None | Some("-h") | Some("--help") | Some("help") => out(USAGE),
        Some("-V") | Some("--version") => out(&format!("rodcal {}\n", rodcal::VERSION)),
        Some("solve") => solve(&args[1..]),
        Some("simulate") if args.get(1).map(String::as_str) == Some("building") => crate::map::simulate_building(&args[2..]),
        Some("simulate") => simulate(&args[1..]),
        Some("map") => crate::map::run(&args[1..]),
        Some("survey") => crate::survey::run(&args[1..]),
        Some("paper") => paper(&args[1..]),
        Some(other) => Err(Fail::Usage(format!("unknown command '{other}'"))),
    }
}

pub(crate) fn out(s: &str) -> Result<(), Fail> {
    let mut o = io::stdout().lock();
    o.write_all(s.as_bytes())
        .and_then(|_| o.flush())
        .map_err(|e| Fail::Output(format!("cannot write output: {e}")))
}

pub(crate) fn value(parser: &mut lexopt::Parser, flag: &str) -> Result<String, Fail> {
    parser
        .value()
        .map_err(|_| Fail::Usage(format!("{flag} needs a value")))?
        .into_string()
        .map_err(|_| Fail::Usage(format!("{flag}: value is not valid text")))
}

fn solve(args: &[String]) -> Result<(), Fail> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args.iter().cloned());
    let mut file: Option<String> = None;
    let mut reference = 0usize;
    let mut format = "text".to_string();
    let mut cfg = EngineConfig::new();
    while let Some(arg) = p.next().map_err(|e| Fail::Usage(e.to_string()))? {
        match arg {
            Long("rate") => {
                let v = value(&mut p, "--rate")?;
                let hz = v
                    .parse::<f64>()
                    .ok()
                    .filter(|hz| (0.1..=100_000.0).contains(hz))
                    .ok_or_else(|| Fail::Usage(format!("--rate must be the line rate in Hz (0.1 to 100000), got '{v}'")))?;
                cfg.parser.synth_period_ms = 1000.0 / hz;
                cfg.estimate_line_rate = false;
            }
            Short('r') | Long("reference") => {
                let v = value(&mut p, "--reference")?;
                reference = v
                    .parse()
                    .ok()
                    .filter(|&k| k < rodcal::MAX_SENSORS)
                    .ok_or_else(|| Fail::Usage(format!("--reference must be a sensor id 0..{}, got '{v}'", rodcal::MAX_SENSORS - 1)))?;
            }
            Long("json") => format = "json".into(),
            Long("format") => format = value(&mut p, "--format")?,
            Value(v) if file.is_none() => {
                file = Some(v.into_string().map_err(|_| Fail::Usage("file name is not valid text".into()))?)
            }
            Value(v) => return Err(Fail::Usage(format!("unexpected argument '{}'", v.to_string_lossy()))),
            _ => return Err(Fail::Usage(arg.unexpected().to_string())),
        }
    }
    if !["text", "json", "csv", "c", "motioncal"].contains(&format.as_str()) {
        return Err(Fail::Usage(format!("--format must be text, json, csv, c or motioncal, got '{format}'")));
    }
    let file = file.ok_or_else(|| Fail::Usage("solve needs a FILE (or - for standard input)".into()))?;
    let mut engine = Engine::new(cfg);
    read_into(&file, &mut engine)?;
    let st = engine.stats();
    if st.bytes == 0 {
        return Err(Fail::Input(format!("{file}: the file is empty")));
    }
    if engine.poses().is_empty() && st.samples_per_sensor.iter().all(|&n| n == 0) {
        let why = if st.rejected_lines > 0 {
            let reasons: Vec<String> = st.rejected_by_reason.iter().map(|(k, v)| format!("{v} {k}")).collect();
            format!(
                "none of its {} line{} could be read ({}); see docs/protocol.md",
                st.lines,
                if st.lines == 1 { "" } else { "s" },
                reasons.join(", ")
            )
        } else {
            format!("it holds no samples or poses ({} lines, only comments or headers)", st.lines)
        };
        return Err(Fail::Input(format!("{file}: {why}")));
    }
    let report = engine.report(reference).map_err(|e| Fail::Input(format!("{file}: {e}")))?;
    let text = match format.as_str() {
        "json" => report.to_json() + "\n",
        "csv" => report.to_csv(),
        "c" => report.to_c_header(),
        "motioncal" => report.to_motioncal_text(reference),
        _ => rodcal::text::render(&report),
    };
    out(&text)
}

/// Streams the file into the engine in 64 KiB chunks: memory stays bounded.
/// The bytes are read and parsed in a thread of their own while the engine
/// takes the records of the chunks before (a batch solve's parsing is a
/// third of its work); a few chunks' records are in flight at a time.
fn read_into(file: &str, engine: &mut Engine) -> Result<(), Fail> {
    let mut reader: Box<dyn Read + Send> = if file == "-" {
        Box::new(io::stdin())
    } else {
        let path = PathBuf::from(file);
        if path.is_dir() {
            return Err(Fail::Input(format!("{file}: is a directory, not a recording")));
        }
        Box::new(File::open(&path).map_err(|e| Fail::Input(format!("{file}: cannot open: {}", io_reason(&e))))?)
    };
    let mut parser = engine.parser_now();
    let (chunks, parsed) = mpsc::sync_channel::<(Vec<Record>, Parser)>(4);
    let (spent, reuse) = mpsc::channel::<Vec<Record>>();
    let read = std::thread::scope(|scope| {
        let reading = scope.spawn(move || -> Result<(), Fail> {
            let mut buf = vec![0u8; 64 * 1024];
            loop {
                let mut recs = reuse.try_recv().unwrap_or_default();
                recs.clear();
                let end = match reader.read(&mut buf) {
                    Ok(0) => true,
                    Ok(n) => {
                        parser.feed(&buf[..n], &mut recs);
                        false
                    }
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                    Err(e) => return Err(Fail::Input(format!("{file}: cannot read: {}", io_reason(&e)))),
                };
                if end {
                    parser.finish(&mut recs);
                }
                // The engine gone (it panicked): nothing is left to do.
                if chunks.send((recs, parser.clone())).is_err() || end {
                    return Ok(());
                }
            }
        });
        for (recs, parser) in parsed {
            engine.feed_parsed(&recs, &parser);
            let _ = spent.send(recs);
        }
        reading.join().unwrap_or_else(|_| Err(Fail::Input(format!("{file}: the reader stopped"))))
    });
    read?;
    engine.finish();
    Ok(())
}

pub(crate) fn io_reason(e: &io::Error) -> String {
    match e.kind() {
        io::ErrorKind::NotFound => "no such file".into(),
        io::ErrorKind::PermissionDenied => "permission denied".into(),
        _ => e.to_string(),
    }
}

fn simulate(args: &[String]) -> Result<(), Fail> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args.iter().cloned());
    let mut cfg = serde_json::to_value(SimConfig::default()).map_err(|e| Fail::Usage(e.to_string()))?;
    let mut truth: Option<String> = None;
    let set = |cfg: &mut serde_json::Value, key: &str, raw: &str| -> Result<(), Fail> {
        let v: serde_json::Value = serde_json::from_str(raw).unwrap_or_else(|_| serde_json::Value::String(raw.to_string()));
        match cfg.as_object_mut() {
            Some(o) if o.contains_key(key) => {
                o.insert(key.to_string(), v);
                Ok(())
            }
            _ => Err(Fail::Usage(format!("unknown simulator field '{key}' (see docs/simulator.md)"))),
        }
    };
    while let Some(arg) = p.next().map_err(|e| Fail::Usage(e.to_string()))? {
        match arg {
            Long("seed") => set(&mut cfg, "seed", &value(&mut p, "--seed")?)?,
            Long("poses") => set(&mut cfg, "poses", &value(&mut p, "--poses")?)?,
            Long("motion") => set(&mut cfg, "motion", &format!("\"{}\"", value(&mut p, "--motion")?))?,
            Long("format") => set(&mut cfg, "format", &format!("\"{}\"", value(&mut p, "--format")?))?,
            Long("sensors") => set(&mut cfg, "sensors", &value(&mut p, "--sensors")?)?,
            Long("turned") => set(&mut cfg, "turned_sensor", &value(&mut p, "--turned")?)?,
            Long("iron") => set(&mut cfg, "iron", "true")?,
            Long("set") => {
                let kv = value(&mut p, "--set")?;
                let (k, v) = kv.split_once('=').ok_or_else(|| Fail::Usage(format!("--set wants FIELD=VALUE, got '{kv}'")))?;
                set(&mut cfg, k.trim(), v.trim())?;
            }
            Long("truth") => truth = Some(value(&mut p, "--truth")?),
            _ => return Err(Fail::Usage(arg.unexpected().to_string())),
        }
    }
    let cfg: SimConfig = serde_json::from_value(cfg).map_err(|e| Fail::Usage(format!("simulator settings: {e}")))?;
    let mut sim = Simulator::new(cfg).map_err(|e| Fail::Usage(e.to_string()))?;
    if let Some(t) = &truth {
        let json = serde_json::to_string_pretty(sim.truth()).map_err(|e| Fail::Output(e.to_string()))?;
        std::fs::write(t, json + "\n").map_err(|e| Fail::Output(format!("{t}: {e}")))?;
    }
    let mut o = io::BufWriter::new(io::stdout().lock());
    let mut buf = Vec::new();
    while !sim.is_done() {
        buf.clear();
        sim.next_chunk(1000.0, &mut buf);
        if buf.is_empty() && sim.is_done() {
            break;
        }
        o.write_all(&buf).map_err(|e| Fail::Output(format!("cannot write output: {e}")))?;
    }
    o.flush().map_err(|e| Fail::Output(format!("cannot write output: {e}")))
}

fn paper(args: &[String]) -> Result<(), Fail> {
    let json = match args {
        [] => false,
        [a] if a == "--json" => true,
        _ => return Err(Fail::Usage("paper takes only --json".into())),
    };
    let ex = rodcal::analysis::paper_example(&rodcal::analysis::SolveConfig::default());
    if json {
        return out(&(serde_json::to_string_pretty(&ex).map_err(|e| Fail::Output(e.to_string()))? + "\n"));
    }
    out(&rodcal::text::render_paper(&ex))
}

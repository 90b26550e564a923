//! `rodcal map ...` and `rodcal simulate building`: the field map's commands
//! (docs/map.md). Files are streamed row by row; bad rows are counted by
//! reason and never fatal; errors name the file and the row.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::time::Instant;

use rodcal::map::basis::Domain;
use rodcal::map::building::{random_points, Building, Survey};
use rodcal::map::change::{ChangeConfig, Comparer};
use rodcal::map::document::{MapDocument, Provenance};
use rodcal::map::fit::{Hyper, Map};
use rodcal::map::hyper::{FitOptions, FitPass};
use rodcal::map::predict::{grid_points, Prediction, Predictor};
use rodcal::map::samples::{Need, RowCounts, SampleReader};
use rodcal::map::{heading_free, MapKind, Sample};

use crate::cli::{io_reason, out, value, Fail};

const READ_BUF: usize = 256 * 1024;

pub(crate) fn run(args: &[String]) -> Result<(), Fail> {
    match args.first().map(String::as_str) {
        Some("fit") => fit(&args[1..]),
        Some("predict") => predict(&args[1..]),
        Some("compare") => compare(&args[1..]),
        Some("grid") => grid(&args[1..]),
        Some(other) => Err(Fail::Usage(format!("unknown map command '{other}' (fit, predict, compare or grid)"))),
        None => Err(Fail::Usage("map needs a command: fit, predict, compare or grid".into())),
    }
}

fn open(file: &str) -> Result<Box<dyn BufRead>, Fail> {
    if file == "-" {
        return Ok(Box::new(BufReader::with_capacity(READ_BUF, io::stdin())));
    }
    let path = std::path::Path::new(file);
    if path.is_dir() {
        return Err(Fail::Input(format!("{file}: is a directory, not a CSV file")));
    }
    let f = File::open(path).map_err(|e| Fail::Input(format!("{file}: cannot open: {}", io_reason(&e))))?;
    Ok(Box::new(BufReader::with_capacity(READ_BUF, f)))
}

fn reader(file: &str, need: Need) -> Result<SampleReader<Box<dyn BufRead>>, Fail> {
    SampleReader::new(open(file)?, need).map_err(|e| Fail::Input(format!("{file}: {e}")))
}

fn next(r: &mut SampleReader<Box<dyn BufRead>>, file: &str) -> Result<Option<(Sample, f64)>, Fail> {
    r.next_sample().map_err(|e| Fail::Input(format!("{file}: row {}: cannot read: {}", r.line_number() + 1, io_reason(&e))))
}

fn load_map(file: &str) -> Result<(MapDocument, Map), Fail> {
    let mut text = String::new();
    let mut r = open(file)?;
    r.read_to_string(&mut text).map_err(|e| Fail::Input(format!("{file}: cannot read: {}", io_reason(&e))))?;
    if text.trim().is_empty() {
        return Err(Fail::Input(format!("{file}: the file is empty, not a rodcal.map/1 document")));
    }
    let doc = MapDocument::from_json(&text).map_err(|e| Fail::Input(format!("{file}: {e}")))?;
    let map = doc.to_map().map_err(|e| Fail::Input(format!("{file}: {e}")))?;
    Ok((doc, map))
}

fn parse_list(flag: &str, v: &str, n: Option<usize>) -> Result<Vec<f64>, Fail> {
    let xs: Result<Vec<f64>, _> = v.split(',').map(|s| s.trim().parse::<f64>()).collect();
    match xs {
        Ok(xs) if xs.iter().all(|x| x.is_finite()) && n.is_none_or(|n| xs.len() == n) && !xs.is_empty() => Ok(xs),
        _ => Err(Fail::Usage(format!(
            "{flag} wants {} comma-separated numbers, got '{v}'",
            n.map_or("some".to_string(), |n| n.to_string())
        ))),
    }
}

fn parse_num<T: std::str::FromStr>(flag: &str, v: &str) -> Result<T, Fail> {
    v.parse().map_err(|_| Fail::Usage(format!("{flag}: not a valid number: '{v}'")))
}

fn skipped_text(file: &str, c: &RowCounts) -> Option<String> {
    if c.skipped.is_empty() {
        None
    } else {
        Some(format!("{file}: skipped {}", c.describe_skipped()))
    }
}

/// The sample as the map's kind wants it (vector samples feed a heading-free map).
fn as_kind(s: Sample, file_kind: MapKind, want: MapKind) -> Sample {
    if file_kind == MapKind::Vector && want == MapKind::HeadingFree {
        Sample { value_ut: heading_free(s.value_ut), ..s }
    } else {
        s
    }
}

/// `--units`: the factor that takes the files' field values to µT.
fn parse_units(v: &str) -> Result<f64, Fail> {
    match v.to_ascii_lowercase().as_str() {
        "ut" | "µt" | "microtesla" => Ok(1.0),
        "mg" | "milligauss" => Ok(0.1),
        "nt" | "nanotesla" => Ok(0.001),
        "g" | "gauss" => Ok(100.0),
        "mt" | "millitesla" => Ok(1000.0),
        "t" | "tesla" => Ok(1e6),
        _ => Err(Fail::Usage(format!("--units: '{v}' is not one of uT, mG, nT, G, mT, T"))),
    }
}

/// The sample's values times `scale` (the file's unit to µT).
fn scaled(s: Sample, scale: f64) -> Sample {
    if scale == 1.0 {
        s
    } else {
        Sample { value_ut: s.value_ut.map(|v| v * scale), ..s }
    }
}

/// The median of |B| over samples streamed in, from a histogram of
/// `log10 |B|` in bins of 1 % (memory by bin, not by sample).
#[derive(Default)]
struct Magnitudes {
    bins: BTreeMap<i64, u64>,
    n: u64,
}

impl Magnitudes {
    /// Adds a sample of `kind` (its |B|: the vector's length, or `b_total`).
    fn add(&mut self, s: &Sample, kind: MapKind) {
        let v = s.value_ut;
        let b = match kind {
            MapKind::Vector => (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt(),
            MapKind::HeadingFree => v[0].abs(),
        };
        if b > 0.0 && b.is_finite() {
            *self.bins.entry((b.log10() * 230.0).floor() as i64).or_insert(0) += 1;
            self.n += 1;
        }
    }

    fn median(&self) -> Option<f64> {
        let mut seen = 0;
        for (&k, &c) in &self.bins {
            seen += c;
            if 2 * seen >= self.n {
                return Some(10f64.powf((k as f64 + 0.5) / 230.0));
            }
        }
        None
    }
}

/// The Earth's field at the ground is 22–67 µT (IGRF); indoors, away from
/// iron, within about that. A survey whose median |B| is far outside
/// 10–150 µT is in another unit or kept an offset.
const EARTH_UT: (f64, f64) = (10.0, 150.0);

/// A warning when the median |B| (µT as read) does not look like the
/// Earth's field: the unit it would be in, or an offset left in.
fn magnitude_warning(what: &str, columns: &str, median: f64) -> Option<String> {
    if median >= EARTH_UT.0 && median <= EARTH_UT.1 {
        return None;
    }
    let units = [("mG", 0.1), ("nT", 0.001), ("G", 100.0), ("mT", 1000.0), ("T", 1e6)];
    let guess = units.iter().find(|(_, f)| (22.0..=67.0).contains(&(median * f)));
    let unit = match guess {
        Some((u, f)) => format!("in {u} it would be {:.1} µT, the Earth's field: if the file is in {u}, give --units {u}; otherwise ", median * f),
        None => String::new(),
    };
    Some(format!(
        "warning: {what}: the median |B| of the columns {columns} is {median:.1} (read as µT), where the Earth's field is 22–67 µT; {unit}the calibration may have left an offset (hard iron) in"
    ))
}

fn fit(args: &[String]) -> Result<(), Fail> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args.iter().cloned());
    let mut files: Vec<String> = Vec::new();
    let mut out_file: Option<String> = None;
    let mut opt = FitOptions::default();
    let mut want_hf = false;
    let mut fixed: Option<Vec<Hyper>> = None;
    let mut scale = 1.0;
    let mut units_given = false;
    while let Some(arg) = p.next().map_err(|e| Fail::Usage(e.to_string()))? {
        match arg {
            Short('o') | Long("out") => out_file = Some(value(&mut p, "--out")?),
            Long("units") => {
                scale = parse_units(&value(&mut p, "--units")?)?;
                units_given = true;
            }
            Long("basis") => opt.basis = parse_num("--basis", &value(&mut p, "--basis")?)?,
            Long("search-basis") => opt.search.search_basis = parse_num("--search-basis", &value(&mut p, "--search-basis")?)?,
            Long("subsample") => opt.search.subsample = parse_num("--subsample", &value(&mut p, "--subsample")?)?,
            Long("heading-free") => want_hf = true,
            Long("hyper") => {
                let v = parse_list("--hyper", &value(&mut p, "--hyper")?, Some(3))?;
                let h = Hyper { magnitude_ut: v[0], length_scale_m: v[1], noise_ut: v[2] };
                h.check().map_err(|_| Fail::Usage("--hyper: magnitude (µT), length scale (m) and noise (µT) must be positive".into()))?;
                fixed = Some(vec![h]);
            }
            Long("hyper-from") => {
                let f = value(&mut p, "--hyper-from")?;
                let (doc, _) = load_map(&f)?;
                fixed = Some(doc.models.iter().map(|m| m.hyperparameters).collect());
            }
            Value(v) => files.push(v.into_string().map_err(|_| Fail::Usage("file name is not valid text".into()))?),
            _ => return Err(Fail::Usage(arg.unexpected().to_string())),
        }
    }
    let out_file = out_file.ok_or_else(|| Fail::Usage("map fit needs --out MAP.json".into()))?;
    if files.is_empty() {
        return Err(Fail::Usage("map fit needs one or more SAMPLES.csv files".into()));
    }
    if files.iter().any(|f| f == "-") {
        return Err(Fail::Usage("map fit reads its files twice (bounds, then sums): give file names, not '-'".into()));
    }
    if opt.basis == 0 || opt.basis > rodcal::map::basis::MAX_BASIS || opt.search.search_basis == 0 || opt.search.subsample == 0 {
        return Err(Fail::Usage(format!("--basis and --search-basis must be 1..={}, --subsample at least 1", rodcal::map::basis::MAX_BASIS)));
    }
    let t0 = Instant::now();
    // Pass 1: kinds, bounds and counts.
    let mut file_kind: Option<MapKind> = None;
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut n = 0usize;
    let mut notes = Vec::new();
    let mut rejected: BTreeMap<String, u64> = BTreeMap::new();
    let mut rows = 0u64;
    let mut provenance = Provenance { inputs: files.clone(), ..Provenance::default() };
    let mut magnitudes = Magnitudes::default();
    let mut columns = "bx,by,bz";
    for f in &files {
        let mut r = reader(f, Need::Values(None))?;
        if let Some(p) = &r.provenance {
            survey_provenance(&mut provenance, f, p, &mut notes);
        }
        let k = r.kind().unwrap_or(MapKind::Vector);
        match file_kind {
            Some(prev) if prev != k => {
                return Err(Fail::Input(format!("{f}: its columns are {k:?} samples, the files before it {prev:?}: one map takes one kind")))
            }
            _ => file_kind = Some(k),
        }
        if k == MapKind::HeadingFree {
            columns = "b_total";
        }
        while let Some((s, _)) = next(&mut r, f)? {
            n += 1;
            magnitudes.add(&scaled(s, scale), k);
            for d in 0..3 {
                lo[d] = lo[d].min(s.position_m[d]);
                hi[d] = hi[d].max(s.position_m[d]);
            }
        }
        rows += r.counts.rows;
        for (k, v) in r.counts.by_name() {
            *rejected.entry(k).or_insert(0) += v;
        }
        notes.extend(skipped_text(f, &r.counts));
        if r.counts.good == 0 {
            let why = if r.counts.rows == 0 { "it has a header but no data rows".to_string() } else { format!("none of its {} rows could be read ({})", r.counts.rows, r.counts.describe_skipped()) };
            return Err(Fail::Input(format!("{f}: no usable samples: {why}")));
        }
    }
    let file_kind = file_kind.unwrap_or(MapKind::Vector);
    let kind = if want_hf { MapKind::HeadingFree } else { file_kind };
    if let Some(med) = magnitudes.median() {
        let what = if units_given { format!("{} (with --units)", files.join(", ")) } else { files.join(", ") };
        notes.extend(magnitude_warning(&what, columns, med));
    }
    if want_hf && file_kind == MapKind::HeadingFree {
        notes.push("the samples are heading-free already".into());
    }
    if let Some(h) = &fixed {
        let want = if kind == MapKind::Vector { 1 } else { 3 };
        if h.len() == 1 && want == 3 {
            fixed = Some(vec![h[0]; 3]);
        } else if h.len() != want {
            return Err(Fail::Usage(format!("the fixed hyperparameters are for {} model(s), a {kind:?} map has {want}", h.len())));
        }
    }
    let domain = Domain::from_bounds(lo, hi, &opt.domain).map_err(|e| Fail::Input(format!("{}: {e}", files[0])))?;
    // Pass 2: the sums.
    let mut pass = FitPass::new(domain, n, kind, &opt).map_err(|e| Fail::Usage(e.to_string()))?;
    let mut n2 = 0usize;
    for f in &files {
        let mut r = reader(f, Need::Values(Some(file_kind)))?;
        while let Some((s, _)) = next(&mut r, f)? {
            pass.add(&as_kind(scaled(s, scale), file_kind, kind)).map_err(|e| Fail::Input(format!("{f}: row {}: {e}", r.line_number())))?;
            n2 += 1;
        }
    }
    if n2 != n {
        return Err(Fail::Input(format!("{}: the files changed while being read ({n} samples, then {n2})", files.join(", "))));
    }
    let fitted = pass.finish(fixed.as_deref()).map_err(|e| Fail::Input(format!("{}: {e}", files.join(", "))))?;
    notes.extend(fitted.warnings.iter().map(|w| format!("warning: {w}")));
    let secs = t0.elapsed().as_secs_f64();
    let doc = MapDocument::new(&fitted, rejected, provenance);
    std::fs::write(&out_file, doc.to_json()).map_err(|e| Fail::Output(format!("{out_file}: cannot write: {}", io_reason(&e))))?;
    let mut text = String::new();
    let l = fitted.map.basis.domain.half_extent_m;
    text += &format!("map fit: {} samples of {rows} rows in {} file(s)\n", fitted.samples, files.len());
    for nline in &notes {
        text += &format!("  {nline}\n");
    }
    let what = match kind {
        MapKind::Vector => "vector (bx, by, bz; curl-free)".to_string(),
        MapKind::HeadingFree => "heading-free (b_total, b_vertical, b_horizontal; heading unknown)".to_string(),
    };
    text += &format!("kind: {what}\nbasis: {} functions on a box of {:.2} x {:.2} x {:.2} m\n", fitted.map.basis.len(), 2.0 * l[0], 2.0 * l[1], 2.0 * l[2]);
    for (m, rmse) in fitted.map.models.iter().zip(&fitted.training_rmse_ut) {
        let names: Vec<&str> = m.quantities.iter().map(|q| q.column()).collect();
        text += &format!(
            "{}: magnitude {:.4} µT, length scale {:.4} m, noise {:.4} µT; training RMSE {:.4} µT\n",
            names.join(","),
            m.hyper.magnitude_ut,
            m.hyper.length_scale_m,
            m.hyper.noise_ut,
            rmse
        );
    }
    match &fitted.search {
        Some(s) => {
            text += &format!(
                "hyperparameters: searched on {} samples with {} functions, {} evaluations, length scale at least {:.3} m{}\n",
                s.samples,
                s.basis,
                s.evaluations,
                s.min_length_m,
                if s.at_length_bound { " (reached: the data hold finer detail than the basis resolves; try a larger --basis)" } else { "" }
            )
        }
        None => text += "hyperparameters: fixed (given)\n",
    }
    match &fitted.cross_validation {
        Some(cv) => {
            let k: Vec<String> = fitted.map.models.iter().map(|m| format!("{:.3}", m.relative_model_error.unwrap_or(f64::NAN))).collect();
            text += &format!(
                "model error: kappa {} by {}-fold cross-validation ({} rod positions, {} held-out samples, {} functions; at least {})\n",
                k.join(", "),
                cv.folds,
                cv.lines,
                cv.samples,
                cv.basis,
                cv.floor
            );
        }
        None => text += &format!("model error: not cross-validated; map compare takes kappa {}\n", rodcal::map::change::DEFAULT_RELATIVE_MODEL_ERROR),
    }
    text += &format!("time: {secs:.3} s\nwrote {out_file}\n");
    out(&text)
}

/// The recording, calibration and positions `rodcal survey` names in the
/// first line of its samples file, into the map's provenance.
fn survey_provenance(p: &mut Provenance, file: &str, json: &str, notes: &mut Vec<String>) {
    let Ok(v) = serde_json::from_str::<serde_json::Value>(json) else {
        notes.push(format!("{file}: its '# rodcal survey' line is not JSON and is ignored"));
        return;
    };
    let text = |k: &str| v.get(k).and_then(|s| s.as_str()).map(str::to_string);
    let join = |slot: &mut Option<String>, new: Option<String>| {
        if let Some(n) = new {
            match slot {
                Some(s) if s.split(", ").any(|x| x == n) => {}
                Some(s) => *s = format!("{s}, {n}"),
                None => *slot = Some(n),
            }
        }
    };
    join(&mut p.calibration, text("calibration"));
    join(&mut p.positions, text("positions"));
    p.recordings.extend(text("recording"));
}

fn write_header(o: &mut impl Write, kind: MapKind) -> io::Result<()> {
    match kind {
        MapKind::Vector => writeln!(o, "x_m,y_m,z_m,bx,by,bz,b_total,sd_bx,sd_by,sd_bz,sd_total"),
        MapKind::HeadingFree => writeln!(o, "x_m,y_m,z_m,b_total,b_vertical,b_horizontal,sd_total,sd_vertical,sd_horizontal"),
    }
}

fn write_row(o: &mut impl Write, kind: MapKind, p: &Prediction) -> io::Result<()> {
    let x = p.position_m;
    let (v, s) = (p.value_ut, p.sd_ut);
    match kind {
        MapKind::Vector => writeln!(
            o,
            "{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
            x[0], x[1], x[2], v[0], v[1], v[2], p.total_ut, s[0], s[1], s[2], p.sd_total_ut
        ),
        MapKind::HeadingFree => writeln!(o, "{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}", x[0], x[1], x[2], v[0], v[1], v[2], s[0], s[1], s[2]),
    }
}

fn out_err(e: io::Error) -> Fail {
    Fail::Output(format!("cannot write output: {e}"))
}

/// The two files of `map predict` and `map compare`, `--json`, and the
/// factor of `--units` (compare only).
fn two_files(args: &[String], what: &str) -> Result<(String, String, bool, f64), Fail> {
    let mut files = Vec::new();
    let mut json = false;
    let mut scale = 1.0;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--json" if what == "compare" => json = true,
            "--units" if what == "compare" => scale = parse_units(it.next().ok_or_else(|| Fail::Usage("--units needs a unit (uT, mG, nT, G, mT, T)".into()))?)?,
            s if s.starts_with("--") => return Err(Fail::Usage(format!("map {what}: unknown option '{s}'"))),
            s => files.push(s.to_string()),
        }
    }
    match files.as_slice() {
        [m, s] => Ok((m.clone(), s.clone(), json, scale)),
        _ => Err(Fail::Usage(format!("map {what} needs MAP.json and one CSV file ('-' for standard input)"))),
    }
}

fn mid_height(doc: &MapDocument) -> f64 {
    0.5 * (doc.data_min_m[2] + doc.data_max_m[2])
}

fn predict(args: &[String]) -> Result<(), Fail> {
    let (mfile, pfile, _, _) = two_files(args, "predict")?;
    let (doc, map) = load_map(&mfile)?;
    let mut r = reader(&pfile, Need::Positions)?;
    let z_default = if r.has_z() { None } else { Some(mid_height(&doc)) };
    let mut pred = Predictor::new(&map);
    let mut o = BufWriter::new(io::stdout().lock());
    write_header(&mut o, map.kind).map_err(out_err)?;
    let mut outside = 0u64;
    let mut first_outside = 0u64;
    while let Some((s, _)) = next(&mut r, &pfile)? {
        let mut x = s.position_m;
        if let Some(z) = z_default {
            x[2] = z;
        }
        match pred.predict(&x) {
            Ok(p) => write_row(&mut o, map.kind, &p).map_err(out_err)?,
            Err(_) => {
                outside += 1;
                if first_outside == 0 {
                    first_outside = r.line_number();
                }
            }
        }
    }
    o.flush().map_err(out_err)?;
    if let Some(t) = skipped_text(&pfile, &r.counts) {
        eprintln!("rodcal: warning: {t}");
    }
    if outside > 0 {
        eprintln!("rodcal: warning: {pfile}: {outside} point(s) outside the map's domain were not predicted (first at row {first_outside})");
    }
    if r.counts.good == 0 {
        return Err(Fail::Input(format!("{pfile}: no usable points")));
    }
    Ok(())
}

fn compare(args: &[String]) -> Result<(), Fail> {
    let (mfile, sfile, json, scale) = two_files(args, "compare")?;
    let (_, map) = load_map(&mfile)?;
    let mut r = reader(&sfile, Need::Values(None))?;
    let file_kind = r.kind().unwrap_or(MapKind::Vector);
    if map.kind == MapKind::Vector && file_kind == MapKind::HeadingFree {
        return Err(Fail::Input(format!("{sfile}: heading-free samples cannot be compared with a vector map ({mfile}); fit that map with --heading-free")));
    }
    let mut c = Comparer::new(&map, ChangeConfig::default()).map_err(|e| Fail::Usage(e.to_string()))?;
    let mut magnitudes = Magnitudes::default();
    while let Some((s, _)) = next(&mut r, &sfile)? {
        let s = as_kind(scaled(s, scale), file_kind, map.kind);
        magnitudes.add(&s, map.kind);
        c.add(&s).map_err(|e| Fail::Input(format!("{sfile}: row {}: {e}", r.line_number())))?;
    }
    if r.counts.good == 0 {
        return Err(Fail::Input(format!("{sfile}: no usable samples ({} rows{})", r.counts.rows, skipped_text("", &r.counts).map(|t| format!(";{t}")).unwrap_or_default())));
    }
    let rep = c.finish();
    if let Some(t) = skipped_text(&sfile, &r.counts) {
        eprintln!("rodcal: warning: {t}");
    }
    // The samples' |B| against the map's constant part (its Earth field):
    // a factor of 3 or more is another unit or an offset, not a change.
    let m = map.basis.len();
    let w = &map.models[0].weights;
    let b0 = match map.kind {
        MapKind::Vector => (w[m] * w[m] + w[m + 1] * w[m + 1] + w[m + 2] * w[m + 2]).sqrt(),
        MapKind::HeadingFree => w[m].abs(),
    };
    if let Some(med) = magnitudes.median() {
        if b0 > 0.0 && (med / b0 > 3.0 || b0 / med > 3.0) {
            eprintln!(
                "rodcal: warning: {sfile}: the samples' median |B| is {med:.1} µT as read, the map's ({mfile}) {b0:.1} µT: {:.2} times it; another unit (--units) or an offset, not a change of the building's field",
                med / b0
            );
        }
    }
    if json {
        return out(&(serde_json::to_string_pretty(&rep).map_err(|e| Fail::Output(e.to_string()))? + "\n"));
    }
    let kappa = rodcal::map::change::kappas(&map, &ChangeConfig::default());
    let own = map.models.iter().all(|m| m.relative_model_error.is_some());
    let kappa_text: Vec<String> = if map.models.len() == 1 { vec![format!("{:.3}", kappa[0])] } else { kappa.iter().map(|k| format!("{k:.3}")).collect() };
    let mut t = format!(
        "map compare: {} samples ({} outside the map's domain, {} where the map has no data near: not compared)\nmodel error: kappa {} ({})\nbeyond 3 sigma: {:.2} % of the samples (at most about 0.8 % if nothing changed)\nmean z^2: {:.3} (about 1 or less if nothing changed)\n",
        rep.samples,
        rep.outside_domain,
        rep.uncovered,
        kappa_text.join(", "),
        if own { "cross-validated on the map's survey" } else { "the default: the map has none of its own" },
        100.0 * rep.beyond_3sigma_fraction,
        rep.mean_z2
    );
    for (k, g) in rep.regions.iter().enumerate() {
        t += &format!(
            "region {}: {} samples around ({:.2}, {:.2}, {:.2}) m, x {:.2}..{:.2} m, y {:.2}..{:.2} m, largest |z| {:.1}, mean residual {:.3} µT\n",
            k + 1,
            g.samples,
            g.center_m[0],
            g.center_m[1],
            g.center_m[2],
            g.min_m[0],
            g.max_m[0],
            g.min_m[1],
            g.max_m[1],
            g.max_abs_z,
            g.mean_residual_ut
        );
    }
    t += if rep.changed { "verdict: CHANGED: the field differs from the map\n" } else { "verdict: unchanged: the samples agree with the map\n" };
    out(&t)
}

fn grid(args: &[String]) -> Result<(), Fail> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args.iter().cloned());
    let mut file: Option<String> = None;
    let mut step: Option<f64> = None;
    let mut z: Option<f64> = None;
    while let Some(arg) = p.next().map_err(|e| Fail::Usage(e.to_string()))? {
        match arg {
            Long("step") => step = Some(parse_num("--step", &value(&mut p, "--step")?)?),
            Long("z") => z = Some(parse_num("--z", &value(&mut p, "--z")?)?),
            Value(v) if file.is_none() => file = Some(v.into_string().map_err(|_| Fail::Usage("file name is not valid text".into()))?),
            _ => return Err(Fail::Usage(arg.unexpected().to_string())),
        }
    }
    let file = file.ok_or_else(|| Fail::Usage("map grid needs MAP.json".into()))?;
    let step = step.ok_or_else(|| Fail::Usage("map grid needs --step M".into()))?;
    let (doc, map) = load_map(&file)?;
    let z = z.unwrap_or_else(|| mid_height(&doc));
    let pts = grid_points([doc.data_min_m[0], doc.data_min_m[1]], [doc.data_max_m[0], doc.data_max_m[1]], step, z).map_err(|e| Fail::Usage(e.to_string()))?;
    if !map.basis.domain.contains(&[doc.data_min_m[0], doc.data_min_m[1], z]) {
        return Err(Fail::Usage(format!("--z {z} m is outside the map's domain")));
    }
    let mut pred = Predictor::new(&map);
    let mut o = BufWriter::new(io::stdout().lock());
    write_header(&mut o, map.kind).map_err(out_err)?;
    for x in &pts {
        let p = pred.predict(x).map_err(|e| Fail::Input(format!("{file}: {e}")))?;
        write_row(&mut o, map.kind, &p).map_err(out_err)?;
    }
    o.flush().map_err(out_err)
}

/// `rodcal simulate building`: survey samples of a simulated building.
pub(crate) fn simulate_building(args: &[String]) -> Result<(), Fail> {
    use lexopt::prelude::*;
    let mut p = lexopt::Parser::from_args(args.iter().cloned());
    let (mut seed, mut width, mut depth) = (1u64, 20.0, 10.0);
    let mut survey = Survey::default();
    let mut moved: Option<Vec<f64>> = None;
    let mut hf = false;
    let mut points: Option<usize> = None;
    let mut survey_seed: Option<u64> = None;
    while let Some(arg) = p.next().map_err(|e| Fail::Usage(e.to_string()))? {
        match arg {
            Long("seed") => seed = parse_num("--seed", &value(&mut p, "--seed")?)?,
            Long("survey-seed") => survey_seed = Some(parse_num("--survey-seed", &value(&mut p, "--survey-seed")?)?),
            Long("width") => width = parse_num("--width", &value(&mut p, "--width")?)?,
            Long("depth") => depth = parse_num("--depth", &value(&mut p, "--depth")?)?,
            Long("spacing") => survey.spacing_m = parse_num("--spacing", &value(&mut p, "--spacing")?)?,
            Long("noise") => survey.noise_ut = parse_num("--noise", &value(&mut p, "--noise")?)?,
            Long("offset") => {
                let v = parse_list("--offset", &value(&mut p, "--offset")?, Some(2))?;
                survey.offset_m = [v[0], v[1]];
            }
            Long("heights") => survey.heights_m = parse_list("--heights", &value(&mut p, "--heights")?, None)?,
            Long("move-dipole") => moved = Some(parse_list("--move-dipole", &value(&mut p, "--move-dipole")?, Some(2))?),
            Long("heading-free") => hf = true,
            Long("points") => points = Some(parse_num("--points", &value(&mut p, "--points")?)?),
            _ => return Err(Fail::Usage(arg.unexpected().to_string())),
        }
    }
    if !(survey.noise_ut >= 0.0) || !survey.noise_ut.is_finite() {
        return Err(Fail::Usage("--noise must be 0 or more µT".into()));
    }
    survey.seed = survey_seed.unwrap_or(seed);
    let mut b = Building::random(seed, width, depth).map_err(|e| Fail::Usage(e.to_string()))?;
    if let Some(d) = moved {
        let k = b.strongest_floor_dipole().ok_or_else(|| Fail::Usage("the building has no dipole under the floor".into()))?;
        b = b.with_moved_dipole(k, [d[0], d[1], 0.0]).map_err(|e| Fail::Usage(e.to_string()))?;
    }
    let mut o = BufWriter::new(io::stdout().lock());
    let row = |o: &mut BufWriter<io::StdoutLock>, t: f64, x: [f64; 3], f: [f64; 3]| -> io::Result<()> {
        if hf {
            let h = heading_free(f);
            writeln!(o, "{t},{},{},{},{:.5},{:.5},{:.5}", x[0], x[1], x[2], h[0], h[1], h[2])
        } else {
            writeln!(o, "{t},{},{},{},{:.5},{:.5},{:.5}", x[0], x[1], x[2], f[0], f[1], f[2])
        }
    };
    let header = if hf { "t_s,x_m,y_m,z_m,b_total,b_vertical,b_horizontal" } else { "t_s,x_m,y_m,z_m,bx,by,bz" };
    writeln!(o, "{header}").map_err(out_err)?;
    match points {
        // Random points with the true, noise-free field (held-out checks).
        Some(n) => {
            let lo = survey.heights_m.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = survey.heights_m.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            for (k, x) in random_points(&b, (lo, hi), n, seed.wrapping_add(survey.seed)).iter().enumerate() {
                row(&mut o, k as f64, *x, b.field(x)).map_err(out_err)?;
            }
        }
        None => {
            for s in survey.run(&b).map_err(|e| Fail::Usage(e.to_string()))? {
                row(&mut o, s.t_s, s.sample.position_m, s.sample.value_ut).map_err(out_err)?;
            }
        }
    }
    o.flush().map_err(out_err)
}

//! The JavaScript surface (wasm32 only); docs/js-api.md is its contract.
//!
//! Each export adapts the core to "bytes in, one object out". Errors cross
//! the boundary as `Error` objects with a readable message, never a trap.
//!
//! May import: the `rodcal` library's public API only; it is the one place
//! that names wasm_bindgen, js_sys or web_sys.

use js_sys::{Array, Float64Array, Uint8Array};
use serde::Serialize;
use wasm_bindgen::prelude::*;

use rodcal::engine::{Engine, EngineConfig};
use rodcal::sim::{DemoForm, SimConfig, Simulator};

/// The allocator: talc instead of std's dlmalloc on wasm32 (smaller in the
/// module; the heap grows through `memory.grow` as dlmalloc's does).
#[cfg(all(target_arch = "wasm32", not(target_feature = "atomics")))]
#[global_allocator]
static ALLOC: talc::wasm::WasmDynamicTalc = talc::wasm::new_wasm_dynamic_allocator();

/// Rust value → JS object, built field by field by serde-wasm-bindgen
/// with maps as plain objects and `None` as `null`: the object `JSON.parse`
/// makes of serde_json's text for the same value (tests/web.rs checks it on
/// eight rods of the fault battery), made without the text. Against
/// serde_json's text and `JSON.parse`, on 100 poses of a streamed rod in one
/// Chromium page (bench/ab-page.mjs): report(0) about 0.8 times the time,
/// poses() 0.43, live() 0.49, stats() 0.48, coverage(0) 0.57; the module
/// about 3 kB of gzip larger.
fn to_js<T: Serialize + ?Sized>(v: &T) -> Result<JsValue, JsError> {
    v.serialize(&serde_wasm_bindgen::Serializer::json_compatible()).map_err(|e| JsError::new(&e.to_string()))
}

/// Rust value → compact JSON text: the documents the page saves or
/// exports (the report's text, the map document), as the CLI writes them.
///
/// serde_json fails only on a map key that is not a string or a
/// `Serialize` impl's own error, which these types have not: the message is
/// fixed, so that serde_json's error texts (its parser's, std::io's) stay out
/// of the module.
fn json<T: Serialize + ?Sized>(v: &T) -> Result<String, JsError> {
    serde_json::to_string(v).map_err(|_| JsError::new("cannot write JSON"))
}

fn err(e: rodcal::Error) -> JsError {
    JsError::new(&e.to_string())
}

/// JS options → a `T`: any of its fields, its defaults for `undefined` or
/// `null`; an error names the options (`what`) and says what is wrong.
fn options_or_default<T: serde::de::DeserializeOwned + Default>(options: JsValue, what: &str) -> Result<T, JsError> {
    if options.is_undefined() || options.is_null() {
        Ok(T::default())
    } else {
        serde_wasm_bindgen::from_value(options).map_err(|e| JsError::new(&format!("{what}: {e}")))
    }
}

/// `next`, `done` and `durationMs` of an export that plays a simulated
/// stream (`Simulator`, `SurveyDemo`, so that the page paces both the same
/// way): `$ty`'s `inner` has `next_chunk`, `is_done` and `duration_ms`, and
/// `buf` holds the last chunk's bytes. An impl block of its own, exported
/// to the JavaScript class `$js` with the type's other methods.
macro_rules! stream_exports {
    ($ty:ident, $js:ident) => {
        #[wasm_bindgen(js_class = $js)]
        impl $ty {
            /// The protocol bytes of the next `ms` of simulated time.
            pub fn next(&mut self, ms: f64) -> Uint8Array {
                self.buf.clear();
                self.inner.next_chunk(ms, &mut self.buf);
                Uint8Array::from(self.buf.as_slice())
            }

            pub fn done(&self) -> bool {
                self.inner.is_done()
            }

            #[wasm_bindgen(js_name = durationMs)]
            pub fn duration_ms(&self) -> f64 {
                self.inner.duration_ms()
            }
        }
    };
}

/// How much a magnetometer's data may grow before the live report refits it.
const LIVE_STALE: f64 = 0.05;

/// The crate version.
#[wasm_bindgen]
pub fn version() -> String {
    rodcal::VERSION.to_string()
}

/// One calibration session, exported to JavaScript as `Engine`.
#[wasm_bindgen(js_name = Engine)]
pub struct WasmEngine {
    inner: Engine,
}

/// Public methods, exported to JavaScript.
#[wasm_bindgen(js_class = Engine)]
impl WasmEngine {
    #[wasm_bindgen(constructor)]
    pub fn new() -> WasmEngine {
        WasmEngine { inner: Engine::new(EngineConfig::new()) }
    }

    /// Feeds a chunk of bytes; never throws on bad data.
    pub fn feed(&mut self, bytes: &[u8]) {
        self.inner.feed(bytes);
    }

    /// End of input (a file): flushes the last line, cycle and still run.
    pub fn finish(&mut self) {
        self.inner.finish();
    }

    /// A break in the stream (unplugged, closed): drops a partial line
    /// (counted as `cut_off`) instead of gluing it to the next bytes.
    #[wasm_bindgen(js_name = breakLine)]
    pub fn break_line(&mut self) -> bool {
        self.inner.break_line()
    }

    pub fn stats(&self) -> Result<JsValue, JsError> {
        to_js(&self.inner.stats())
    }

    pub fn live(&self) -> Result<JsValue, JsError> {
        to_js(&self.inner.live())
    }

    /// `{t_ms: Float64Array, field_ut: Float64Array[6]}`.
    pub fn trace(&self) -> Result<JsValue, JsError> {
        let (t, f) = self.inner.trace();
        let obj = js_sys::Object::new();
        let fields = Array::new();
        for s in &f {
            fields.push(&Float64Array::from(s.as_slice()));
        }
        js_sys::Reflect::set(&obj, &"t_ms".into(), &Float64Array::from(t.as_slice()))
            .map_err(|_| JsError::new("trace: cannot build object"))?;
        js_sys::Reflect::set(&obj, &"field_ut".into(), &fields).map_err(|_| JsError::new("trace: cannot build object"))?;
        Ok(obj.into())
    }

    pub fn poses(&self) -> Result<JsValue, JsError> {
        to_js(self.inner.poses())
    }

    #[wasm_bindgen(js_name = capturePose)]
    pub fn capture_pose(&mut self) -> Result<u32, JsError> {
        self.inner.capture_pose().map_err(err)
    }

    #[wasm_bindgen(js_name = removePose)]
    pub fn remove_pose(&mut self, id: u32) -> bool {
        self.inner.remove_pose(id)
    }

    /// The report for the live view: motion fits are refreshed once their
    /// data grew by 5 % (`reportJson` and the exports are always exact).
    pub fn report(&self, reference: usize) -> Result<JsValue, JsError> {
        to_js(&self.inner.report_live(reference, LIVE_STALE).map_err(err)?)
    }

    /// The report as pretty JSON text, the document `rodcal solve
    /// --json` prints for the same data, in the same layout. A number can
    /// differ in its last digits: sines and arctangents come from Rust's
    /// libm here and from the platform's natively, which may round apart.
    #[wasm_bindgen(js_name = reportJson)]
    pub fn report_json(&self, reference: usize) -> Result<String, JsError> {
        // What Report::to_json does (the CLI's text).
        Ok(rodcal::report::pretty_json(&json(&self.inner.report(reference).map_err(err)?)?))
    }

    #[wasm_bindgen(js_name = exportCsv)]
    pub fn export_csv(&self, reference: usize) -> Result<String, JsError> {
        Ok(self.inner.report(reference).map_err(err)?.to_csv())
    }

    #[wasm_bindgen(js_name = exportCHeader)]
    pub fn export_c_header(&self, reference: usize) -> Result<String, JsError> {
        Ok(self.inner.report(reference).map_err(err)?.to_c_header())
    }

    /// MotionCal-style text of one sensor's intrinsic calibration.
    #[wasm_bindgen(js_name = exportMotionCal)]
    pub fn export_motioncal(&self, sensor: usize) -> Result<String, JsError> {
        Ok(self.inner.report(sensor).map_err(err)?.to_motioncal_text(sensor))
    }

    pub fn coverage(&self, reference: usize) -> Result<JsValue, JsError> {
        to_js(&self.inner.coverage(reference))
    }

    /// The session as bytes (a `Uint8Array`), for IndexedDB: the bytes
    /// `Engine::session_bytes` gives natively.
    pub fn session(&self) -> Vec<u8> {
        self.inner.session().into_bytes()
    }

    /// A new engine from `session()` bytes, with the configuration `new()`
    /// gives; throws on damaged bytes.
    pub fn restore(bytes: &[u8]) -> Result<WasmEngine, JsError> {
        let s = rodcal::engine::Session::from_bytes(bytes, EngineConfig::new()).map_err(err)?;
        Ok(WasmEngine { inner: Engine::from_session(s).map_err(err)? })
    }
}

impl Default for WasmEngine {
    fn default() -> Self {
        Self::new()
    }
}

/// The virtual rod, exported as `Simulator`.
#[wasm_bindgen(js_name = Simulator)]
pub struct WasmSimulator {
    inner: Simulator,
    buf: Vec<u8>,
}

#[wasm_bindgen(js_class = Simulator)]
impl WasmSimulator {
    /// `options`: any fields of `SimConfig` (docs/simulator.md).
    #[wasm_bindgen(constructor)]
    pub fn new(options: JsValue) -> Result<WasmSimulator, JsError> {
        let cfg: SimConfig = options_or_default(options, "demo rod options")?;
        Ok(WasmSimulator { inner: Simulator::new(cfg).map_err(err)?, buf: Vec::new() })
    }

    pub fn truth(&self) -> Result<JsValue, JsError> {
        to_js(self.inner.truth())
    }
}

stream_exports!(WasmSimulator, Simulator);

/// The demo form's starting values (`DemoForm`: `rod`, `misalignment_deg`,
/// `mag_noise_ut`, `hard_iron_ut`, `gain_error_pct`, `poses`, `seed`, `iron`,
/// `yaw_only`, `auto`, `speed`).
#[wasm_bindgen(js_name = demoDefaults)]
pub fn demo_defaults() -> Result<JsValue, JsError> {
    to_js(&DemoForm::default())
}

/// What a filled-in demo form stands for: `{ options, speed }`, the
/// `Simulator` options and the playback speed. Missing fields take their
/// `demoDefaults()` values.
#[wasm_bindgen(js_name = demoConfig)]
pub fn demo_config(form: JsValue) -> Result<JsValue, JsError> {
    let form: DemoForm = options_or_default(form, "demo form")?;
    #[derive(Serialize)]
    struct Demo {
        options: SimConfig,
        speed: f64,
    }
    let (options, speed) = form.config();
    to_js(&Demo { options, speed })
}

/// The checks on the paper's published eq. 10 matrices.
#[wasm_bindgen(js_name = paperExample)]
pub fn paper_example() -> Result<JsValue, JsError> {
    to_js(&rodcal::analysis::paper_example(&rodcal::analysis::SolveConfig::default()))
}

// ---------------------------------------------------------------------------
// The field map (docs/map.md): the survey mode's fits, predictions and
// comparisons. Samples cross as one Float64Array of rows
// `x_m, y_m, z_m, v0, v1, v2` (µT; `bx, by, bz` for a vector map,
// `b_total, b_vertical, b_horizontal` for a heading-free one), points as rows
// `x_m, y_m, z_m`.

use rodcal::map::basis::Domain;
use rodcal::map::change::ChangeConfig;
use rodcal::map::document::{MapDocument, Provenance};
use rodcal::map::fit::{Hyper, Map};
use rodcal::map::hyper::{fit_on_domain, fit_samples, FitOptions};
use rodcal::map::predict::Predictor;
use rodcal::map::{MapKind, Sample};

/// Options of a fit, all optional.
#[derive(serde::Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
struct MapFitOptions {
    /// `"vector"` (default) or `"heading_free"`.
    kind: Option<MapKind>,
    /// Basis size `m` (default 1024).
    basis: Option<usize>,
    /// Basis size of the hyperparameter search (default 512).
    search_basis: Option<usize>,
    /// Most samples of the search (default 5000).
    subsample: Option<usize>,
    /// The box of the eigenfunctions (default: around the samples with a margin).
    domain: Option<Domain>,
    /// Provenance written into the document.
    inputs: Vec<String>,
    calibration: Option<String>,
    positions: Option<String>,
    /// Input rows not used, by reason (written into the document).
    rejected_rows: std::collections::BTreeMap<String, u64>,
}

fn samples_from(rows: &[f64]) -> Result<Vec<Sample>, JsError> {
    if rows.len() % 6 != 0 {
        return Err(JsError::new("samples: the array's length must be a multiple of 6 (x_m, y_m, z_m, v0, v1, v2)"));
    }
    Ok(rows.chunks_exact(6).map(|r| Sample { position_m: [r[0], r[1], r[2]], value_ut: [r[3], r[4], r[5]] }).collect())
}

/// A fitted field map, exported to JavaScript as `FieldMap`.
#[wasm_bindgen(js_name = FieldMap)]
pub struct WasmFieldMap {
    doc: MapDocument,
    map: Map,
    /// What the map cannot tell from the samples it was fitted to.
    warnings: Vec<String>,
}

fn fit_js(samples: &[f64], options: JsValue, fixed: Option<Vec<Hyper>>) -> Result<WasmFieldMap, JsError> {
    let o: MapFitOptions = options_or_default(options, "map options")?;
    let s = samples_from(samples)?;
    let kind = o.kind.unwrap_or(MapKind::Vector);
    let mut opt = FitOptions::default();
    opt.basis = o.basis.unwrap_or(opt.basis);
    opt.search.search_basis = o.search_basis.unwrap_or(opt.search.search_basis);
    opt.search.subsample = o.subsample.unwrap_or(opt.search.subsample);
    let fixed = fixed.map(|h| if kind == MapKind::HeadingFree && h.len() == 1 { vec![h[0]; 3] } else { h });
    let fitted = match &o.domain {
        Some(d) => fit_on_domain(&s, kind, d, fixed.as_deref(), &opt),
        None => fit_samples(&s, kind, fixed.as_deref(), &opt),
    }
    .map_err(err)?;
    let prov = Provenance { inputs: o.inputs, calibration: o.calibration, positions: o.positions, ..Default::default() };
    let doc = MapDocument::new(&fitted, o.rejected_rows, prov);
    Ok(WasmFieldMap { doc, map: fitted.map, warnings: fitted.warnings })
}

/// Public methods, exported to JavaScript.
#[wasm_bindgen(js_class = FieldMap)]
impl WasmFieldMap {
    /// Fits a map, hyperparameters included, to `samples` (rows of 6).
    pub fn fit(samples: &[f64], options: JsValue) -> Result<WasmFieldMap, JsError> {
        fit_js(samples, options, None)
    }

    /// Refits with fixed hyperparameters: `hyper` is one
    /// `{magnitude_ut, length_scale_m, noise_ut}` or an array of one per model
    /// (what the page does as points arrive).
    #[wasm_bindgen(js_name = fitFixed)]
    pub fn fit_fixed(samples: &[f64], hyper: JsValue, options: JsValue) -> Result<WasmFieldMap, JsError> {
        let h: Vec<Hyper> = if js_sys::Array::is_array(&hyper) {
            serde_wasm_bindgen::from_value(hyper)
        } else {
            serde_wasm_bindgen::from_value(hyper).map(|h: Hyper| vec![h])
        }
        .map_err(|e| JsError::new(&format!("hyperparameters: {e}")))?;
        fit_js(samples, options, Some(h))
    }

    /// A map from its `rodcal.map/1` text; throws on a damaged document.
    #[wasm_bindgen(js_name = fromJson)]
    pub fn from_json(text: &str) -> Result<WasmFieldMap, JsError> {
        // The browser's JSON.parse, then serde-wasm-bindgen: serde_json's
        // parser stays out of the module (it weighs about 15 kB of gzip).
        let v = js_sys::JSON::parse(text).map_err(|_| JsError::new("not a rodcal.map/1 document: not JSON"))?;
        let doc: MapDocument =
            serde_wasm_bindgen::from_value(v).map_err(|e| JsError::new(&format!("not a rodcal.map/1 document: {e}")))?;
        let map = doc.to_map().map_err(err)?;
        Ok(WasmFieldMap { doc, map, warnings: Vec::new() })
    }

    /// What the map cannot tell from the samples it was fitted to, in words:
    /// the warnings `rodcal map fit` prints (a line survey, places that fit
    /// far worse than the rest). None for a map read from its document.
    pub fn warnings(&self) -> Vec<String> {
        self.warnings.clone()
    }

    /// The `rodcal.map/1` document, the text `rodcal map fit` writes.
    #[wasm_bindgen(js_name = documentJson)]
    pub fn document_json(&self) -> Result<String, JsError> {
        Ok(json(&self.doc)? + "\n")
    }

    /// The document without its weights and covariance factor (for display):
    /// kind, note, domain, data bounds, hyperparameters, training, provenance.
    pub fn summary(&self) -> Result<JsValue, JsError> {
        let mut d = self.doc.clone();
        for m in &mut d.models {
            m.weights.clear();
            m.covariance_factor.clear();
        }
        d.basis.indices.clear();
        // JSON.parse of the text `documentJson` writes: the serde_json
        // serialisation the document already has, not a second one.
        js_sys::JSON::parse(&json(&d)?).map_err(|_| JsError::new("summary: cannot read JSON"))
    }

    /// Mean and standard deviation at `points` (rows of 3): rows of 8,
    /// `v0, v1, v2, b_total, sd0, sd1, sd2, sd_total` (µT); NaN outside the domain.
    pub fn predict(&self, points: &[f64]) -> Result<Float64Array, JsError> {
        if points.len() % 3 != 0 {
            return Err(JsError::new("points: the array's length must be a multiple of 3"));
        }
        let mut p = Predictor::new(&self.map);
        let mut out = Vec::with_capacity(points.len() / 3 * 8);
        for x in points.chunks_exact(3) {
            match p.predict(&[x[0], x[1], x[2]]) {
                Ok(r) => {
                    out.extend(r.value_ut);
                    out.push(r.total_ut);
                    out.extend(r.sd_ut);
                    out.push(r.sd_total_ut);
                }
                Err(_) => out.extend([f64::NAN; 8]),
            }
        }
        Ok(Float64Array::from(out.as_slice()))
    }

    /// The mean only (O(m) a point, for heat maps): rows of 3; NaN outside the domain.
    #[wasm_bindgen(js_name = predictMean)]
    pub fn predict_mean(&self, points: &[f64]) -> Result<Float64Array, JsError> {
        if points.len() % 3 != 0 {
            return Err(JsError::new("points: the array's length must be a multiple of 3"));
        }
        let mut p = Predictor::new(&self.map);
        let mut out = Vec::with_capacity(points.len());
        for x in points.chunks_exact(3) {
            out.extend(p.mean(&[x[0], x[1], x[2]]).unwrap_or([f64::NAN; 3]));
        }
        Ok(Float64Array::from(out.as_slice()))
    }

    /// The points of a grid over the data's floor area, `step` m apart, at
    /// height `z` (m): rows of 3, x fastest, as `rodcal map grid` writes them.
    #[wasm_bindgen(js_name = gridPoints)]
    pub fn grid_points(&self, step: f64, z: f64) -> Result<Float64Array, JsError> {
        let (lo, hi) = (self.doc.data_min_m, self.doc.data_max_m);
        let pts = rodcal::map::predict::grid_points([lo[0], lo[1]], [hi[0], hi[1]], step, z).map_err(err)?;
        Ok(Float64Array::from(pts.concat().as_slice()))
    }

    /// Change detection of `samples` (rows of 6) against this map:
    /// `{samples, outside_domain, beyond_3sigma_fraction, mean_z2, changed,
    /// regions, outliers}` (`outliers`: `[x, y, |z|]` of each sample beyond 3σ).
    pub fn compare(&self, samples: &[f64]) -> Result<JsValue, JsError> {
        let s = samples_from(samples)?;
        let cfg = ChangeConfig { list_outliers: true, ..ChangeConfig::default() };
        to_js(&rodcal::map::change::compare(&self.map, &s, cfg).map_err(err)?)
    }
}

// ---------------------------------------------------------------------------
// Survey (rodcal::survey): the rod's stream corrected with a calibration
// report, every sample of every sensor, in one call per chunk of bytes.

/// A rod stream corrected with a calibration, exported as `SurveyStream`.
#[wasm_bindgen(js_name = SurveyStream)]
pub struct WasmSurveyStream {
    inner: rodcal::survey::SurveyStream,
    rows: Vec<f64>,
}

#[wasm_bindgen(js_class = SurveyStream)]
impl WasmSurveyStream {
    /// From a `rodcal.report/1` document's text; throws when it is not one
    /// or calibrates no sensor.
    #[wasm_bindgen(constructor)]
    pub fn new(report_json: &str) -> Result<WasmSurveyStream, JsError> {
        let v = js_sys::JSON::parse(report_json).map_err(|_| JsError::new("not a calibration report: not JSON"))?;
        // Only the fields a survey uses are read (rodcal::survey::Calibration).
        let schema = js_sys::Reflect::get(&v, &"schema".into()).ok().and_then(|s| s.as_string());
        if schema.as_deref() != Some(rodcal::report::SCHEMA) {
            return Err(JsError::new(&format!("not a rodcal.report/1 document (schema {})", schema.unwrap_or_else(|| "missing".into()))));
        }
        let r: rodcal::survey::Calibration =
            serde_wasm_bindgen::from_value(v).map_err(|e| JsError::new(&format!("not a rodcal.report/1 document: {e}")))?;
        let c = rodcal::survey::Correction::new(&r).map_err(err)?;
        Ok(WasmSurveyStream { inner: rodcal::survey::SurveyStream::new(c), rows: Vec::new() })
    }

    /// Feeds a chunk of bytes; returns its complete cycles as rows of 21:
    /// `t_ms, still (0/1), still_for_ms`, then each of the six sensors'
    /// levelled field `x, y, z` (µT, z up; NaN when absent or uncalibrated).
    pub fn feed(&mut self, bytes: &[u8]) -> Float64Array {
        self.rows.clear();
        self.inner.feed(bytes, &mut self.rows);
        Float64Array::from(self.rows.as_slice())
    }

    /// End of input: the last cycle's row, if any.
    pub fn finish(&mut self) -> Float64Array {
        self.rows.clear();
        self.inner.finish(&mut self.rows);
        Float64Array::from(self.rows.as_slice())
    }
}

// ---------------------------------------------------------------------------
// The survey demo (rodcal::sim::SurveyWalk): the demo rod carried over a grid
// through the simulated building. Its own calibration is the page's to make:
// the calibration stream of a Simulator of the same options through an
// Engine (the exports above), so nothing of either is compiled twice.

/// The survey demo, exported as `SurveyDemo`: `next`, `done` and `free` as
/// `Simulator`'s, so the page paces it the same way.
#[wasm_bindgen(js_name = SurveyDemo)]
pub struct WasmSurveyDemo {
    inner: rodcal::sim::SurveyWalk,
    buf: Vec<u8>,
}

/// Public methods, exported to JavaScript.
#[wasm_bindgen(js_class = SurveyDemo)]
impl WasmSurveyDemo {
    /// `rod`: any fields of `SimConfig` (`demoConfig(form).options`), as
    /// for `Simulator`; the walk is `WalkConfig::default()` (a 4 × 3 m grid
    /// every 0.5 m through the building of seed 5). Throws on bad options.
    #[wasm_bindgen(constructor)]
    pub fn new(rod: JsValue) -> Result<WasmSurveyDemo, JsError> {
        let cfg: SimConfig = options_or_default(rod, "demo rod options")?;
        let walk = rodcal::sim::SurveyWalk::new(cfg, rodcal::sim::WalkConfig::default()).map_err(err)?;
        Ok(WasmSurveyDemo { inner: walk, buf: Vec::new() })
    }

    /// The walk's grid: `{width_m, depth_m, spacing_m, heights_m, points}`
    /// (m; `points`: how many, serpentine rows along x from the corner (0, 0)).
    pub fn plan(&self) -> Result<JsValue, JsError> {
        #[derive(Serialize)]
        struct Plan<'a> {
            width_m: f64,
            depth_m: f64,
            spacing_m: f64,
            heights_m: &'a [f64],
            points: usize,
        }
        let c = self.inner.config();
        to_js(&Plan { width_m: c.width_m, depth_m: c.depth_m, spacing_m: c.spacing_m, heights_m: self.inner.heights_m(), points: self.inner.positions().len() })
    }
}

stream_exports!(WasmSurveyDemo, SurveyDemo);

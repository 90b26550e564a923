//! The JavaScript surface (wasm32 only); docs/js-api.md is its contract.
//!
//! Each export adapts the core to "bytes in, one object out". Errors cross
//! the boundary as `Error` objects with a readable message, never a trap.

use js_sys::{Array, Float64Array, Uint8Array};
use serde::Serialize;
use wasm_bindgen::prelude::*;

use rodcal::engine::{Engine, EngineConfig};
use rodcal::sim::{SimConfig, Simulator};

/// Rust value → JS object. Written as JSON text by serde_json and read by
/// the browser's JSON.parse: smaller and faster than building the object
/// field by field across the boundary.
fn to_js<T: Serialize + ?Sized>(v: &T) -> Result<JsValue, JsError> {
    js_sys::JSON::parse(&json(v)?).map_err(|_| JsError::new("cannot read JSON"))
}

/// Rust value → compact JSON text. Every export serialises through this
/// crate's copy of the serde code (compiled for size; see Cargo.toml), never
/// through the core's helpers, which would bring a second copy of it.
fn json<T: Serialize + ?Sized>(v: &T) -> Result<String, JsError> {
    serde_json::to_string(v).map_err(|e| JsError::new(&e.to_string()))
}

fn err(e: rodcal::Error) -> JsError {
    JsError::new(&e.to_string())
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
        // What Report::to_json does (the CLI's text), from this crate's serialiser.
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

    /// The session as JSON text, for IndexedDB.
    pub fn session(&self) -> Result<String, JsError> {
        json(&self.inner.session())
    }

    /// A new engine from `session()` text; throws on damaged text.
    pub fn restore(json: &str) -> Result<WasmEngine, JsError> {
        let v = js_sys::JSON::parse(json).map_err(|_| JsError::new("bad session: not JSON"))?;
        let s: rodcal::engine::Session =
            serde_wasm_bindgen::from_value(v).map_err(|e| JsError::new(&format!("bad session: {e}")))?;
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
        let cfg: SimConfig = if options.is_undefined() || options.is_null() {
            SimConfig::default()
        } else {
            serde_wasm_bindgen::from_value(options).map_err(|e| JsError::new(&format!("demo rod options: {e}")))?
        };
        Ok(WasmSimulator { inner: Simulator::new(cfg).map_err(err)?, buf: Vec::new() })
    }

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

    pub fn truth(&self) -> Result<JsValue, JsError> {
        to_js(self.inner.truth())
    }
}

/// The checks on the paper's published eq. 10 matrices.
#[wasm_bindgen(js_name = paperExample)]
pub fn paper_example() -> Result<JsValue, JsError> {
    to_js(&rodcal::analysis::paper_example(&rodcal::analysis::SolveConfig::default()))
}

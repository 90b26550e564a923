#![cfg(target_arch = "wasm32")]
//! The JS surface of the wasm module (wasm/src/lib.rs, docs/js-api.md), run in
//! headless Chromium by wasm-bindgen-test (`make test-wasm`): the calls the
//! page makes, on the values the page reads.

use js_sys::{Array, Float64Array, Reflect, Uint8Array};
use rodcal_wasm::{paper_example, version, WasmEngine, WasmSimulator};
use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

fn get(v: &JsValue, key: &str) -> JsValue {
    Reflect::get(v, &JsValue::from_str(key)).expect("property")
}

fn num(v: &JsValue, key: &str) -> f64 {
    get(v, key).as_f64().unwrap_or_else(|| panic!("{key} is not a number"))
}

fn sim(opts: &str) -> WasmSimulator {
    let o = js_sys::JSON::parse(opts).expect("json");
    WasmSimulator::new(o).map_err(JsValue::from).expect("simulator")
}

#[wasm_bindgen_test]
fn version_is_the_crate_version() {
    assert_eq!(version(), env!("CARGO_PKG_VERSION"));
}

#[wasm_bindgen_test]
fn counts_lines_and_rejects_by_reason() {
    let mut e = WasmEngine::new();
    e.feed(b"t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz\n0,0,0,0,9.8,0,0,0,20,0,-44\n0,1,0,0,9.8,0,0,0,20,0,-44\n10,0,0,0,9.8,x,0,0,20,0,-44\n10,7,0,0,9.8,0,0,0,20,0,-44\n");
    let st = e.stats().map_err(JsValue::from).expect("stats");
    assert_eq!(num(&st, "lines"), 5.0);
    assert_eq!(num(&st, "rejected_lines"), 2.0);
    let reasons = get(&st, "rejected_by_reason");
    assert_eq!(num(&reasons, "not_a_number"), 1.0);
    assert_eq!(num(&reasons, "sensor_out_of_range"), 1.0);
    let per = Array::from(&get(&st, "samples_per_sensor"));
    assert_eq!(per.get(0).as_f64(), Some(1.0));
    assert_eq!(get(&st, "format").as_string().as_deref(), Some("long"));
    let live = e.live().map_err(JsValue::from).expect("live");
    let sensors = Array::from(&get(&live, "sensors"));
    assert_eq!(sensors.length(), 6);
    assert_eq!(get(&sensors.get(0), "seen").as_bool(), Some(true));
    assert_eq!(get(&sensors.get(3), "status").as_string().as_deref(), Some("missing"));
    let trace = e.trace().map_err(JsValue::from).expect("trace");
    assert!(get(&trace, "t_ms").dyn_into::<Float64Array>().is_ok());
}

#[wasm_bindgen_test]
fn demo_rod_to_report_through_the_same_path() {
    let mut s = sim(r#"{"seed": 3, "poses": 13, "hold_s": 2.0, "move_s": 1.5, "turned_sensor": 2, "gain_error": 0.05, "hard_iron_ut": 15}"#);
    let truth = s.truth().map_err(JsValue::from).expect("truth");
    let mut e = WasmEngine::new();
    while !s.done() {
        let chunk: Uint8Array = s.next(250.0);
        e.feed(&chunk.to_vec());
    }
    e.finish();
    let poses = Array::from(&e.poses().map_err(JsValue::from).expect("poses"));
    assert_eq!(poses.length(), 13);
    let report = e.report(0).map_err(JsValue::from).expect("report");
    assert_eq!(get(&report, "schema").as_string().as_deref(), Some("rodcal.report/1"));
    let sensors = Array::from(&get(&report, "sensors"));
    assert_eq!(sensors.length(), 5);
    let rotations = Array::from(&get(&truth, "rotations"));
    for s in sensors.iter() {
        let k = num(&s, "sensor") as u32;
        let rot = get(&s, "rotation");
        assert!((num(&rot, "det") - 1.0).abs() < 1e-12);
        let m = Array::from(&get(&rot, "matrix"));
        let t = Array::from(&rotations.get(k));
        // trace(M' T) = 1 + 2 cos(angle)
        let mut tr = 0.0;
        for i in 0..3 {
            let mr = Array::from(&m.get(i));
            let tr_ = Array::from(&t.get(i));
            for j in 0..3 {
                tr += mr.get(j).as_f64().expect("f64") * tr_.get(j).as_f64().expect("f64");
            }
        }
        let ang = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
        assert!(ang < 0.1, "sensor {k}: {ang}°");
    }
    // The JSON text is the same document.
    let text = e.report_json(0).map_err(JsValue::from).expect("json");
    assert!(text.contains("\"schema\": \"rodcal.report/1\""));
    assert!(e.export_c_header(0).map_err(JsValue::from).expect("c").contains("rodcal_rotation"));
    assert!(e.export_csv(0).map_err(JsValue::from).expect("csv").starts_with("sensor,item"));
    let cov = e.coverage(0).map_err(JsValue::from).expect("coverage");
    assert_eq!(Array::from(&get(&cov, "gravity")).length(), 13);
    assert!(get(&cov, "hint").as_string().is_some());
}

#[wasm_bindgen_test]
fn capture_remove_and_restore_a_session() {
    let mut e = WasmEngine::new();
    assert!(e.capture_pose().is_err(), "no data yet: a clear error, not a trap");
    let mut s = sim(r#"{"seed": 1, "poses": 2, "hold_s": 1.5, "move_s": 1.0}"#);
    e.feed(&s.next(1000.0).to_vec());
    let id = e.capture_pose().map_err(JsValue::from).expect("captured");
    assert!(e.remove_pose(id));
    assert!(!e.remove_pose(id));
    while !s.done() {
        e.feed(&s.next(500.0).to_vec());
    }
    e.finish();
    let n = Array::from(&e.poses().map_err(JsValue::from).expect("poses")).length();
    assert_eq!(n, 2);
    let saved = e.session().map_err(JsValue::from).expect("session");
    let back = WasmEngine::restore(&saved).map_err(JsValue::from).expect("restored");
    assert_eq!(Array::from(&back.poses().map_err(JsValue::from).expect("poses")).length(), n);
    assert!(WasmEngine::restore("not json").is_err());
}

#[wasm_bindgen_test]
fn bad_demo_options_are_errors_with_a_message() {
    let o = js_sys::JSON::parse(r#"{"poses": "many"}"#).expect("json");
    let e = WasmSimulator::new(o).err().expect("rejected");
    let msg = Reflect::get(&JsValue::from(e), &"message".into()).expect("message").as_string().expect("text");
    assert!(msg.contains("demo rod options"), "{msg}");
}

#[wasm_bindgen_test]
fn the_paper_example() {
    let ex = paper_example().map_err(JsValue::from).expect("paper");
    let m = get(&ex, "magnetometer");
    assert!((num(&m, "det") - 0.793).abs() < 5e-4);
    let w = Array::from(&get(&ex, "warnings"));
    assert!(w.iter().any(|w| get(&w, "code").as_string().as_deref() == Some("sensor_disagreement")));
}

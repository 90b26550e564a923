#![cfg(target_arch = "wasm32")]
//! The JS surface of the wasm module (wasm/src/lib.rs, docs/js-api.md), run in
//! headless Chromium by wasm-bindgen-test (`make test-wasm`): the calls the
//! page makes, on the values the page reads.

use js_sys::{Array, Float64Array, Reflect, Uint8Array};
use rodcal_wasm::{paper_example, version, WasmEngine, WasmSimulator, WasmSurveyDemo, WasmSurveyStream};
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
    let saved = e.session();
    let back = WasmEngine::restore(&saved).map_err(JsValue::from).expect("restored");
    assert_eq!(Array::from(&back.poses().map_err(JsValue::from).expect("poses")).length(), n);
    assert_eq!(back.session(), saved, "the restored engine saves the same bytes");
    assert!(WasmEngine::restore(b"not a session").is_err());
    assert!(WasmEngine::restore(&saved[..saved.len() - 1]).is_err(), "a cut session is refused");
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

/// The field map's surface: a fit of the simulated building, its document,
/// a fixed-hyperparameter refit, predictions and change detection.
#[wasm_bindgen_test]
fn field_map_fit_predict_compare() {
    use rodcal::map::building::{Building, Survey};
    use rodcal_wasm::WasmFieldMap;
    let b = Building::random(11, 5.0, 4.0).expect("building");
    let survey = Survey { heights_m: vec![0.2, 0.6, 1.0, 1.4], ..Survey::default() };
    let samples: Vec<f64> = survey.run(&b).expect("survey").iter().flat_map(|s| s.sample.position_m.into_iter().chain(s.sample.value_ut)).collect();
    assert_eq!(samples.len(), 396 * 6);
    let fit_opts = js_sys::JSON::parse(r#"{"basis": 200, "search_basis": 120}"#).expect("json");
    let map = WasmFieldMap::fit(&samples, fit_opts.clone()).map_err(JsValue::from).expect("fit");
    let doc = map.document_json().map_err(JsValue::from).expect("doc");
    assert!(doc.starts_with("{\"schema\":\"rodcal.map/1\""));
    let back = WasmFieldMap::from_json(&doc).map_err(JsValue::from).expect("from json");
    assert_eq!(back.document_json().map_err(JsValue::from).expect("doc"), doc);
    let summary = map.summary().map_err(JsValue::from).expect("summary");
    let model = Array::from(&get(&summary, "models")).get(0);
    let hyper = get(&model, "hyperparameters");
    assert!(num(&hyper, "length_scale_m") > 0.0);
    // A refit with those hyperparameters gives the same map.
    let again = WasmFieldMap::fit_fixed(&samples, hyper, fit_opts).map_err(JsValue::from).expect("fixed");
    let pts = [2.0, 1.5, 1.0, 4.0, 3.0, 0.5, 500.0, 0.0, 0.0];
    let p = map.predict(&pts).map_err(JsValue::from).expect("predict").to_vec();
    let q = again.predict(&pts).map_err(JsValue::from).expect("predict").to_vec();
    assert_eq!(p.len(), 24);
    assert!((0..16).all(|k| (p[k] - q[k]).abs() < 1e-9));
    assert!(p[16].is_nan(), "outside the domain");
    let truth = b.field(&[2.0, 1.5, 1.0]);
    for c in 0..3 {
        assert!((p[c] - truth[c]).abs() < 1.0, "{} vs {}", p[c], truth[c]);
    }
    let mean = map.predict_mean(&pts[..3]).map_err(JsValue::from).expect("mean").to_vec();
    assert!((mean[0] - p[0]).abs() < 1e-9);
    assert_eq!(map.grid_points(1.0, 1.0).map_err(JsValue::from).expect("grid").length(), 6 * 5 * 3);
    let rep = map.compare(&samples).map_err(JsValue::from).expect("compare");
    assert_eq!(get(&rep, "changed").as_bool(), Some(false));
    assert!(WasmFieldMap::fit(&samples[..5], JsValue::UNDEFINED).is_err());
    assert!(WasmFieldMap::from_json("{}").is_err());
}

/// The survey demo (SurveyDemo): its walk, corrected with the rod's own
/// calibration (a Simulator of the same options through an Engine, as the
/// page makes it), gives the building's field on still cycles.
#[wasm_bindgen_test]
fn survey_demo_walk_corrected_with_its_own_calibration() {
    let opts = r#"{"seed": 3, "poses": 13, "hold_s": 2.0, "move_s": 1.5, "gain_error": 0.05, "hard_iron_ut": 15}"#;
    let mut s = sim(opts);
    let mut e = WasmEngine::new();
    e.feed(&s.next(s.duration_ms() + 1000.0).to_vec());
    e.finish();
    let report = e.report_json(0).map_err(JsValue::from).expect("report");
    let mut demo = WasmSurveyDemo::new(js_sys::JSON::parse(opts).expect("json")).map_err(JsValue::from).expect("survey demo");
    let plan = demo.plan().map_err(JsValue::from).expect("plan");
    assert_eq!(num(&plan, "points"), 63.0);
    assert_eq!(Array::from(&get(&plan, "heights_m")).length(), 6);
    let mut stream = WasmSurveyStream::new(&report).map_err(JsValue::from).expect("survey stream");
    let (mut still, mut total) = (0, 0);
    for _ in 0..40 {
        let rows = stream.feed(&demo.next(250.0).to_vec()).to_vec();
        for r in rows.chunks_exact(21) {
            total += 1;
            if r[1] != 1.0 {
                continue;
            }
            still += 1;
            // The building's field: about 50 µT, its vertical part down (z up).
            for k in 0..6 {
                let b = &r[3 + 3 * k..6 + 3 * k];
                let m = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
                assert!(m > 30.0 && m < 70.0 && b[2] < 0.0, "sensor {k}: {b:?}");
            }
        }
    }
    assert!(total > 400 && still > 100, "{still} still cycles of {total}");
    assert!(!demo.done());
    let bad = WasmSurveyDemo::new(js_sys::JSON::parse(r#"{"sensors": 0}"#).expect("json"));
    let msg = bad.err().map(JsValue::from).and_then(|e| Reflect::get(&e, &"message".into()).ok()).and_then(|m| m.as_string());
    assert!(msg.is_some_and(|m| !m.is_empty()), "a bad rod is an error with a message");
}

/// `a` and `b` are the same JS value: the same keys, the same arrays, and
/// numbers equal by `Object.is` (a NaN or an infinity where `JSON.parse`
/// gives `null` is a difference). The path of the first difference.
fn same(a: &JsValue, b: &JsValue, path: &str) -> Result<(), String> {
    if Array::is_array(a) || Array::is_array(b) {
        let (x, y) = (Array::from(a), Array::from(b));
        if !(Array::is_array(a) && Array::is_array(b)) || x.length() != y.length() {
            return Err(format!("{path}: arrays differ ({a:?} / {b:?})"));
        }
        return (0..x.length()).try_for_each(|i| same(&x.get(i), &y.get(i), &format!("{path}[{i}]")));
    }
    if a.is_object() && b.is_object() {
        let keys = |v: &JsValue| -> Vec<String> {
            let mut k: Vec<String> = js_sys::Object::keys::<js_sys::Object>(v.unchecked_ref()).iter().filter_map(|k| k.as_string()).collect();
            k.sort();
            k
        };
        let (ka, kb) = (keys(a), keys(b));
        if ka != kb {
            return Err(format!("{path}: keys {ka:?} / {kb:?}"));
        }
        return ka.iter().try_for_each(|k| same(&get(a, k), &get(b, k), &format!("{path}.{k}")));
    }
    if js_sys::Object::is(a, b) {
        Ok(())
    } else {
        Err(format!("{path}: {a:?} / {b:?}"))
    }
}

fn parsed(text: &str) -> JsValue {
    js_sys::JSON::parse(text).expect("json")
}

/// serde_json's compact text of `v`.
fn text<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).expect("json")
}

/// Every object the page reads is what `JSON.parse` makes of serde_json's
/// text for the same value (wasm/src/lib.rs `to_js` builds them without the
/// text), on rods with the battery's faults (tests/faults.rs): the report
/// against its own JSON text, the rest against the core's values written
/// by serde_json.
#[wasm_bindgen_test]
fn objects_are_what_json_parse_makes_of_the_json_text() {
    let rods = [
        r#"{"poses": 14, "dead": {"sensor": 2, "quantity": "magnetometer"}}"#,
        r#"{"poses": 14, "saturated": {"sensor": 4, "quantity": "magnetometer"}}"#,
        r#"{"poses": 6}"#,
        r#"{"poses": 14, "motion": "yaw_only"}"#,
        r#"{"poses": 14, "mag_units": "mG", "acc_units": "g"}"#,
        r#"{"poses": 14, "gyro_units_per_dps": 131}"#,
        r#"{"poses": 14, "slip": {"sensor": 3, "after_pose": 6, "angle_deg": 1.5}}"#,
        r#"{"poses": 14, "iron": true, "mag_axes": "mpu9250"}"#,
    ];
    for opts in rods {
        let mut s = sim(opts);
        let mut bytes = Vec::new();
        while !s.done() {
            bytes.extend(s.next(10_000.0).to_vec());
        }
        let mut e = WasmEngine::new();
        e.feed(&bytes);
        e.finish();
        let mut native = rodcal::engine::Engine::new(rodcal::engine::EngineConfig::new());
        native.feed(&bytes);
        native.finish();
        let checks: [(&str, JsValue, String); 5] = [
            ("report(0)", e.report(0).map_err(JsValue::from).expect("report"), e.report_json(0).map_err(JsValue::from).expect("reportJson")),
            ("stats()", e.stats().map_err(JsValue::from).expect("stats"), text(&native.stats())),
            ("live()", e.live().map_err(JsValue::from).expect("live"), text(&native.live())),
            ("poses()", e.poses().map_err(JsValue::from).expect("poses"), text(&native.poses())),
            ("coverage(0)", e.coverage(0).map_err(JsValue::from).expect("coverage"), text(&native.coverage(0))),
        ];
        for (what, object, json) in checks {
            if let Err(d) = same(&object, &parsed(&json), what) {
                panic!("{opts}: {d}");
            }
        }
    }
}

use rodcal::engine::Engine;
use rodcal::sim::{SimConfig, Simulator};
fn paths(v: &serde_json::Value, p: String, out: &mut Vec<String>) {
    match v { serde_json::Value::Number(_) => out.push(p),
      serde_json::Value::Array(a) => for (i,x) in a.iter().enumerate() { paths(x, format!("{p}/{i}"), out) },
      serde_json::Value::Object(o) => for (k,x) in o { paths(x, format!("{p}/{k}"), out) }, _ => {} }
}
#[test]
fn dbg() {
    let cfg = SimConfig { seed: 11, poses: 4, hold_s: 1.5, move_s: 1.0, rate_hz: 50.0, ..SimConfig::default() };
    let bytes = Simulator::new(cfg).unwrap().generate_all();
    let mut e = Engine::default(); e.feed(&bytes); e.finish();
    let json = e.session_json();
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let mut ps = vec![]; paths(&v, String::new(), &mut ps);
    println!("{} numbers", ps.len());
    let i = 12173617682947906041usize % ps.len();
    println!("path {}", ps[i]);
    let mut seen = std::collections::HashSet::new();
    for (j, p) in ps.iter().enumerate() {
        let pat: String = p.split('/').map(|c| if c.parse::<usize>().is_ok() { "*" } else { c }).collect::<Vec<_>>().join("/");
        if !seen.insert(pat) { continue; }
        for val in [serde_json::json!(1), serde_json::json!(0), serde_json::json!(-1), serde_json::json!(1e300)] {
        let mut w = v.clone();
        *w.pointer_mut(p).unwrap() = val.clone();
        if let Ok(mut r) = Engine::restore(&w.to_string()) {
            r.feed(&bytes[..20000]); r.finish();
            if let Err(err) = Engine::restore(&r.session_json()) { println!("{j} {p} = {val}: {err}"); }
        }
        }
    }
}

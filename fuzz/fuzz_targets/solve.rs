//! Arbitrary bytes into the whole solve path: the engine (parser, poses,
//! motion), then `report(0..6)`, `coverage`, the live view and the session.
//! It never panics; every rotation reported is proper (orthogonal, det 1);
//! no number in a report is NaN or infinite; the session always restores.
#![no_main]

use libfuzzer_sys::fuzz_target;
use nalgebra::Matrix3;
use rodcal::engine::Engine;
use rodcal::report::Report;

fn proper(m: &[[f64; 3]; 3], what: &str) {
    let r = rodcal::solve::from_rows(m);
    assert!(r.iter().all(|v| v.is_finite()), "{what}: not finite");
    assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-9, "{what}: not orthogonal");
    assert!((r.determinant() - 1.0).abs() < 1e-9, "{what}: det {}", r.determinant());
}

/// serde_json writes NaN and ±inf as null, so a report with one does not
/// read back equal to itself.
fn finite(r: &Report) {
    let back: Option<Report> = serde_json::to_value(r).ok().and_then(|v| serde_json::from_value(v).ok());
    assert!(back.as_ref() == Some(r), "a report number is NaN or infinite:\n{r:#?}");
}

fuzz_target!(|data: &[u8]| {
    let mut e = Engine::default();
    // Split at every 0xff byte too, so the input also chooses the chunking.
    for chunk in data.split_inclusive(|&b| b == 0xff) {
        e.feed(chunk);
    }
    e.finish();
    for k in 0..rodcal::MAX_SENSORS {
        if let Ok(r) = e.report(k) {
            finite(&r);
            for s in &r.sensors {
                if let Some(rot) = &s.rotation {
                    proper(&rot.matrix, "recommended rotation");
                }
                for q in [&s.by_quantity.magnetometer, &s.by_quantity.accelerometer, &s.by_quantity.gyroscope].into_iter().flatten() {
                    proper(&q.matrix, "per-quantity rotation");
                }
            }
            let _ = r.to_csv();
            let _ = r.to_c_header();
            let _ = rodcal::text::render(&r);
        }
        let _ = e.coverage(k);
    }
    let _ = e.live();
    let json = e.session_json();
    let back = Engine::restore(&json).expect("the session restores");
    assert!(back.poses() == e.poses(), "the restored session has other poses");
});

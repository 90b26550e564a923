//! The field map's measurements for `make bench` (scripts/bench-map.sh, bench/README.md):
//!
//!   bench_map data WORK            samples of the simulated building (10k, 35k, 100k
//!                                   and a held-out set) as little-endian f64 files
//!   bench_map fit WORK N           full and fixed-hyperparameter fits of N samples, m = 1024
//!   bench_map accuracy WORK        held-out |B| RMSE: the map against the exact GP
//!   bench_map memory WORK N        peak memory of one full fit of N samples
//!
//! Each prints one JSON object on standard output.

use std::time::Instant;

use rodcal::map::building::{random_points, Building, Rng};
use rodcal::map::exact::ExactGp;
use rodcal::map::hyper::{even_subsample, fit_samples, FitOptions};
use rodcal::map::{heading_free, MapKind, Sample};

const SIZES: [usize; 3] = [10_000, 35_000, 100_000];
const HEIGHTS: [f64; 6] = [0.2, 0.5, 0.8, 1.1, 1.4, 1.7];

fn building() -> Building {
    Building::random(7, 20.0, 10.0).expect("building")
}

/// `n` samples: random rod positions on the floor, six sensors each, noise 0.1 µT.
fn survey(b: &Building, n: usize, seed: u64) -> Vec<Sample> {
    let mut rng = Rng::new(seed);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let (x, y) = (b.width_m * rng.uniform(), b.depth_m * rng.uniform());
        for z in HEIGHTS {
            if out.len() == n {
                break;
            }
            let p = [x, y, z];
            let f = b.field(&p);
            out.push(Sample { position_m: p, value_ut: f.map(|v| v + 0.1 * rng.normal()) });
        }
    }
    out
}

fn write(path: &str, s: &[Sample]) {
    let mut bytes = Vec::with_capacity(s.len() * 48);
    for x in s {
        for v in x.position_m.iter().chain(&x.value_ut) {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    std::fs::write(path, bytes).expect("write samples");
}

fn read(path: &str) -> Vec<Sample> {
    let b = std::fs::read(path).expect("read samples (run `bench_map data` first)");
    b.chunks_exact(48)
        .map(|c| {
            let v: Vec<f64> = c.chunks_exact(8).map(|w| f64::from_le_bytes(w.try_into().expect("8 bytes"))).collect();
            Sample { position_m: [v[0], v[1], v[2]], value_ut: [v[3], v[4], v[5]] }
        })
        .collect()
}

fn secs<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let r = f();
    (r, t.elapsed().as_secs_f64())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let work = args.get(1).cloned().unwrap_or_else(|| "bench/work".into());
    match args.first().map(String::as_str) {
        Some("data") => {
            let b = building();
            for n in SIZES {
                write(&format!("{work}/map_{n}.f64"), &survey(&b, n, n as u64));
            }
            let held: Vec<Sample> = random_points(&b, (0.2, 1.7), 2000, 99)
                .into_iter()
                .map(|p| Sample { position_m: p, value_ut: b.field(&p) })
                .collect();
            write(&format!("{work}/map_heldout.f64"), &held);
            println!("{{\"sizes\": {:?}, \"heldout\": {}}}", SIZES, held.len());
        }
        Some("fit") => {
            let n: usize = args.get(2).and_then(|s| s.parse().ok()).expect("N");
            let s = read(&format!("{work}/map_{n}.f64"));
            let opt = FitOptions::default();
            // Best of a few runs each (the machine is shared).
            let runs = if n >= 100_000 { 2 } else { 3 };
            let mut full = f64::MAX;
            let mut fitted = None;
            for _ in 0..runs {
                let (f, t) = secs(|| fit_samples(&s, MapKind::Vector, None, &opt).expect("fit"));
                full = full.min(t);
                fitted = Some(f);
            }
            let f = fitted.expect("a run");
            let hyper: Vec<_> = f.map.models.iter().map(|m| m.hyper).collect();
            let mut fixed = f64::MAX;
            for _ in 0..runs {
                let (_, t) = secs(|| fit_samples(&s, MapKind::Vector, Some(&hyper), &opt).expect("fixed fit"));
                fixed = fixed.min(t);
            }
            let search = f.search.as_ref().expect("searched");
            let d = f.map.basis.domain;
            println!(
                "{{\"n\": {n}, \"basis\": {}, \"full_s\": {full}, \"fixed_s\": {fixed}, \"hyper\": {}, \"evaluations\": {}, \"search_basis\": {}, \"subsample\": {}, \"domain\": {}, \"indices\": {}, \"search_indices\": {}}}",
                f.map.basis.len(),
                serde_json::to_string(&hyper[0]).expect("json"),
                search.evaluations,
                search.basis,
                search.samples,
                serde_json::to_string(&d).expect("json"),
                serde_json::to_string(&f.map.basis.indices).expect("json"),
                serde_json::to_string(&rodcal::map::Basis::new(d, search.basis).expect("basis").indices).expect("json"),
            );
        }
        Some("accuracy") => {
            // A corner of the building sampled densely enough for 2000
            // samples to resolve it (the exact GP's O(n³) limits it to about
            // that many): the samples of the 35k set in x < 6 m, y < 5 m.
            let b = building();
            let inside = |p: &[f64; 3]| p[0] < 6.0 && p[1] < 5.0;
            let all: Vec<Sample> = read(&format!("{work}/map_35000.f64")).into_iter().filter(|s| inside(&s.position_m)).collect();
            let held: Vec<[f64; 3]> = random_points(&b, (0.2, 1.7), 4000, 99).into_iter().filter(|p| p[0] > 0.5 && p[0] < 5.5 && p[1] > 0.5 && p[1] < 4.5).take(1000).collect();
            let truth: Vec<f64> = held.iter().map(|p| heading_free(b.field(p))[0]).collect();
            let rmse = |pred: &[f64]| (pred.iter().zip(&truth).map(|(p, t)| (p - t).powi(2)).sum::<f64>() / truth.len() as f64).sqrt();
            let opt = FitOptions::default();
            let big = fit_samples(&all, MapKind::Vector, None, &opt).expect("fit");
            let sub = even_subsample(&all, 2000);
            let small = fit_samples(&sub, MapKind::Vector, None, &opt).expect("fit");
            let hyper = small.map.models[0].hyper;
            let (exact, t_exact) = secs(|| ExactGp::fit(&sub, &hyper, &small.map.config).expect("exact"));
            let r_exact = rmse(&held.iter().map(|p| heading_free(exact.mean(p))[0]).collect::<Vec<_>>());
            let r_small = rmse(&held.iter().map(|p| small.map.predict(p).expect("p").total_ut).collect::<Vec<_>>());
            let r_big = rmse(&held.iter().map(|p| big.map.predict(p).expect("p").total_ut).collect::<Vec<_>>());
            let mean = truth.iter().sum::<f64>() / truth.len() as f64;
            let spread = rmse(&vec![mean; truth.len()]);
            println!(
                "{{\"area\": \"x 0..6 m, y 0..5 m\", \"samples_in_area\": {}, \"heldout\": {}, \"subsample\": {}, \"rmse_exact_ut\": {r_exact}, \"rmse_map_subsample_ut\": {r_small}, \"rmse_map_all_ut\": {r_big}, \"field_spread_ut\": {spread}, \"exact_fit_s\": {t_exact}, \"hyper\": {}}}",
                all.len(),
                held.len(),
                sub.len(),
                serde_json::to_string(&hyper).expect("json")
            );
        }
        Some("memory") => {
            let n: usize = args.get(2).and_then(|s| s.parse().ok()).expect("N");
            let s = read(&format!("{work}/map_{n}.f64"));
            let samples_bytes = s.len() * std::mem::size_of::<Sample>();
            let before = vm_hwm_kib();
            let f = fit_samples(&s, MapKind::Vector, None, &FitOptions::default()).expect("fit");
            let after = vm_hwm_kib();
            println!(
                "{{\"n\": {n}, \"peak_rss_kib\": {after}, \"rss_before_fit_kib\": {before}, \"samples_bytes\": {samples_bytes}, \"basis\": {}}}",
                f.map.basis.len()
            );
        }
        _ => {
            eprintln!("usage: bench_map data|fit N|accuracy|memory N WORK (see the file's doc)");
            std::process::exit(2);
        }
    }
}

/// Peak resident set size of this process (Linux `VmHWM`), KiB; 0 elsewhere.
fn vm_hwm_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse().ok()))
        .unwrap_or(0)
}

//! The field map against the simulated building: the "done when"
//! checks (accuracy against the exact GP; change detection).

use rodcal::map::building::{random_points, Building, Survey};
use rodcal::map::change::{compare, ChangeConfig};
use rodcal::map::exact::ExactGp;
use rodcal::map::hyper::{fit_samples, FitOptions};
use rodcal::map::{heading_free, MapKind, Sample};

fn survey(b: &Building, seed: u64, offset: [f64; 2]) -> Vec<Sample> {
    let s = Survey {
        spacing_m: 0.5,
        offset_m: offset,
        heights_m: vec![0.2, 0.6, 1.0, 1.4],
        noise_ut: 0.1,
        seed,
        ..Survey::default()
    };
    s.run(b)
        .expect("survey")
        .into_iter()
        .map(|t| t.sample)
        .collect()
}

fn rmse(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
}

#[test]
fn held_out_rmse_of_the_total_field_is_within_10_percent_of_the_exact_gp() {
    let b = Building::random(11, 5.0, 4.0).expect("building");
    let train = survey(&b, 1, [0.0, 0.0]);
    let opt = FitOptions::default();
    let fitted = fit_samples(&train, MapKind::Vector, None, &opt).expect("fit");
    let (map, search) = (fitted.map, fitted.search.expect("searched"));
    let hyper = map.models[0].hyper;
    let exact = ExactGp::fit(&train, &hyper, &map.config).expect("exact");
    let pts = random_points(&b, (0.2, 1.4), 300, 5);
    let truth: Vec<f64> = pts.iter().map(|x| heading_free(b.field(x))[0]).collect();
    let rr: Vec<f64> = pts
        .iter()
        .map(|x| map.predict(x).expect("predict").total_ut)
        .collect();
    let ex: Vec<f64> = pts.iter().map(|x| heading_free(exact.mean(x))[0]).collect();
    let (e_rr, e_ex) = (rmse(&rr, &truth), rmse(&ex, &truth));
    eprintln!(
        "hyper {hyper:?} search {search:?}: |B| RMSE reduced-rank {e_rr:.4} µT, exact {e_ex:.4} µT"
    );
    assert!(
        e_rr <= 1.1 * e_ex,
        "reduced-rank {e_rr} µT against exact {e_ex} µT"
    );
    // And the map is a map: far better than the mean field.
    let mean = truth.iter().sum::<f64>() / truth.len() as f64;
    assert!(e_rr < 0.2 * rmse(&vec![mean; truth.len()], &truth));
}

#[test]
fn change_detection_flags_a_moved_dipole_and_not_a_fresh_survey() {
    // Several buildings, each resurveyed between the first survey's points
    // (where a map is at its weakest): of 5 × 4 m with four heights, and of
    // 10 × 6 m with six, two whose unchanged resurveys were false alarms
    // before the map's own error entered the verdict (docs/map.md, "Limits").
    let four = vec![0.2, 0.6, 1.0, 1.4];
    let six = Survey::default().heights_m;
    let cases = [(11, 5.0, 4.0, &four), (2, 5.0, 4.0, &four), (3, 5.0, 4.0, &four), (4, 5.0, 4.0, &four), (1, 10.0, 6.0, &six), (8, 10.0, 6.0, &six)];
    for (seed, w, d, heights) in cases {
        let b = Building::random(seed, w, d).expect("building");
        let run = |b: &Building, seed: u64, offset: [f64; 2]| -> Vec<Sample> {
            let s = Survey { spacing_m: 0.5, offset_m: offset, heights_m: heights.clone(), noise_ut: 0.1, seed, ..Survey::default() };
            s.run(b).expect("survey").into_iter().map(|t| t.sample).collect()
        };
        let train = run(&b, 1, [0.0, 0.0]);
        let map = fit_samples(&train, MapKind::Vector, None, &FitOptions::default()).expect("fit").map;
        let fresh = run(&b, 2, [0.25, 0.25]);
        let same = compare(&map, &fresh, ChangeConfig::default()).expect("compare");
        eprintln!("building {seed} ({w} x {d} m) unchanged: {same:?}");
        assert!(!same.changed, "building {seed}: a fresh survey of the unchanged building was flagged: {same:?}");
        assert!(same.mean_z2 < 1.5);
        let k = b.strongest_floor_dipole().expect("a floor dipole");
        let moved = b.with_moved_dipole(k, [1.0, 0.0, 0.0]).expect("moved");
        let after = run(&moved, 3, [0.25, 0.25]);
        let diff = compare(&map, &after, ChangeConfig::default()).expect("compare");
        eprintln!("building {seed}, moved dipole {k} at {:?}: {diff:?}", b.dipoles[k].position_m);
        assert!(diff.changed, "building {seed}: the moved dipole was not flagged: {diff:?}");
        // The largest region lies around the dipole's old or new place.
        let r = &diff.regions[0];
        let p = b.dipoles[k].position_m;
        let near = |x: f64, y: f64| (r.center_m[0] - x).hypot(r.center_m[1] - y) < 1.5;
        assert!(near(p[0], p[1]) || near(p[0] + 1.0, p[1]), "building {seed}: region at {:?}, dipole at {p:?}", r.center_m);
        // Listed (as the page asks), the outliers are the samples beyond 3σ
        // the fraction counts, and the verdict is the same.
        let mut listed = compare(&map, &after, ChangeConfig { list_outliers: true, ..ChangeConfig::default() }).expect("compare");
        assert_eq!(listed.outliers.len(), (diff.beyond_3sigma_fraction * diff.samples as f64).round() as usize);
        assert!(listed.outliers.iter().all(|o| o[2] > 3.0));
        assert!(diff.outliers.is_empty());
        listed.outliers.clear();
        assert_eq!(listed, diff);
        // Without the map's own error the verdict is the old one: no weaker
        // on the change, and (for the 10 × 6 m ones) a false alarm.
        let plain = ChangeConfig { relative_model_error: 0.0, ..ChangeConfig::default() };
        assert!(compare(&map, &after, plain).expect("compare").changed);
        if w > 6.0 {
            assert!(compare(&map, &fresh, plain).expect("compare").changed, "building {seed}: the old verdict's false alarm");
        }
    }
}

//! The field map against the simulated building: the "done when"
//! checks (accuracy against the exact GP; change detection).

use rodcal::map::building::{random_points, Building, Survey};
use rodcal::map::change::{compare, kappas, ChangeConfig, DEFAULT_RELATIVE_MODEL_ERROR};
use rodcal::map::document::MapDocument;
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

/// The samples of survey `s` through building `b`.
fn samples_of(s: &Survey, b: &Building) -> Vec<Sample> {
    s.run(b).expect("survey").into_iter().map(|t| t.sample).collect()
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
            samples_of(&s, b)
        };
        let train = run(&b, 1, [0.0, 0.0]);
        let fitted = fit_samples(&train, MapKind::Vector, None, &FitOptions::default()).expect("fit");
        // κ is the survey's own, cross-validated (these surveys have 99 and 273 rod positions).
        let cv = fitted.cross_validation.expect("cross-validated");
        let map = fitted.map;
        let kappa = map.models[0].relative_model_error.expect("κ");
        eprintln!("building {seed}: κ {kappa:.3} ({cv:?})");
        assert!(kappa >= cv.floor && kappa <= 1.0);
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
        // Without the map's own error the verdict is no weaker on the change.
        let plain = ChangeConfig { relative_model_error: Some(0.0), ..ChangeConfig::default() };
        assert!(compare(&map, &after, plain).expect("compare").changed);
    }
}

#[test]
fn a_survey_with_more_model_error_gets_a_larger_cross_validated_kappa_and_no_false_alarm() {
    // Twice the default spacing (1 m): between its points the map is
    // further off near the sources than at 0.5 m, by more than the fixed
    // κ = 0.15 allows. The cross-validated κ is larger: a repeat survey
    // between the points is not flagged, a moved dipole still is.
    let b = Building::random(8, 10.0, 6.0).expect("building");
    let run = |b: &Building, seed: u64, offset: [f64; 2], spacing_m: f64| -> Vec<Sample> {
        let s = Survey { spacing_m, offset_m: offset, noise_ut: 0.1, seed, ..Survey::default() };
        samples_of(&s, b)
    };
    let train = run(&b, 1, [0.0, 0.0], 1.0);
    let fitted = fit_samples(&train, MapKind::Vector, None, &FitOptions::default()).expect("fit");
    let cv = fitted.cross_validation.clone().expect("cross-validated");
    let map = fitted.map;
    let kappa = map.models[0].relative_model_error.expect("κ");
    eprintln!("κ {kappa:.3}: {cv:?}");
    assert!(kappa > DEFAULT_RELATIVE_MODEL_ERROR, "κ {kappa}");
    // The repeat survey at the default 0.5 m, half a metre off the first one's grid.
    let fresh = run(&b, 2, [0.5, 0.5], 0.5);
    let fixed = ChangeConfig { relative_model_error: Some(DEFAULT_RELATIVE_MODEL_ERROR), ..ChangeConfig::default() };
    let with_fixed = compare(&map, &fresh, fixed).expect("compare");
    let with_cv = compare(&map, &fresh, ChangeConfig::default()).expect("compare");
    eprintln!("repeat survey: fixed κ {with_fixed:?}\ncross-validated κ {with_cv:?}");
    // The fixed κ leaves more of the repeat survey beyond 3σ (0.76 % here;
    // it was a false alarm before the predictive variance had the prior
    // the box' walls take away, see docs/map.md).
    assert!(with_fixed.beyond_3sigma_fraction > with_cv.beyond_3sigma_fraction, "{with_fixed:?} vs {with_cv:?}");
    assert!(!with_cv.changed, "the cross-validated κ's verdict on a repeat survey: {with_cv:?}");
    let k = b.strongest_floor_dipole().expect("a floor dipole");
    let moved = b.with_moved_dipole(k, [1.0, 0.0, 0.0]).expect("moved");
    let after = compare(&map, &run(&moved, 3, [0.5, 0.5], 0.5), ChangeConfig::default()).expect("compare");
    eprintln!("moved dipole: {after:?}");
    assert!(after.changed, "the moved dipole with the cross-validated κ: {after:?}");
}

#[test]
fn a_small_survey_and_a_map_without_kappa_compare_with_the_default() {
    // 35 rod positions (3 × 2 m every 0.5 m): too few to cross-validate.
    let b = Building::random(5, 3.0, 2.0).expect("building");
    let train = survey(&b, 1, [0.0, 0.0]);
    let fitted = fit_samples(&train, MapKind::Vector, None, &FitOptions::default()).expect("fit");
    assert!(fitted.cross_validation.is_none());
    assert!(fitted.map.models[0].relative_model_error.is_none());
    assert_eq!(kappas(&fitted.map, &ChangeConfig::default()), [DEFAULT_RELATIVE_MODEL_ERROR; 3]);
    // A document from before the field (none written) reads back the same.
    let doc = MapDocument::new(&fitted, Default::default(), Default::default());
    let text = doc.to_json();
    assert!(!text.contains("relative_model_error") && !text.contains("cross_validation"));
    let back = MapDocument::from_json(&text).expect("read").to_map().expect("map");
    assert_eq!(kappas(&back, &ChangeConfig::default()), [DEFAULT_RELATIVE_MODEL_ERROR; 3]);
}

/// The fraction of each component of the true field at `pts` within two
/// standard deviations of the map's prediction (points outside the
/// domain left out), and how many were predicted.
fn coverage(map: &rodcal::map::Map, b: &Building, pts: &[[f64; 3]]) -> ([f64; 3], usize) {
    let mut inside = [0usize; 3];
    let mut n = 0;
    for x in pts {
        let Ok(p) = map.predict(x) else { continue };
        let t = b.field(x);
        n += 1;
        for c in 0..3 {
            if (p.value_ut[c] - t[c]).abs() <= 2.0 * p.sd_ut[c] {
                inside[c] += 1;
            }
        }
    }
    (inside.map(|k| k as f64 / n.max(1) as f64), n)
}

#[test]
fn a_60_m_corridor_gets_a_box_of_its_own_shape_and_honest_uncertainties() {
    // The box's margin was a tenth of the largest extent on every axis: a
    // 60 × 2 m corridor got a box of 72 × 14 × 13.5 m, the length scale
    // ran onto its bound (2.09 m) and 73–83 % of held-out values were
    // within 2σ. Each axis' margin from its own extent: 72 × 4 × 3.5 m,
    // 95–99 %.
    let b = Building::random(1, 60.0, 2.0).expect("building");
    let s = Survey { spacing_m: 0.5, noise_ut: 0.1, seed: 1, ..Survey::default() };
    let train: Vec<Sample> = samples_of(&s, &b);
    let map = fit_samples(&train, MapKind::Vector, None, &FitOptions::default()).expect("fit").map;
    let l = map.basis.domain.half_extent_m;
    assert!((2.0 * l[1] - 4.0).abs() < 1e-9 && (2.0 * l[2] - 3.5).abs() < 1e-9, "box {l:?}");
    let pts = random_points(&b, (0.2, 1.7), 300, 2);
    let (cov, n) = coverage(&map, &b, &pts);
    eprintln!("corridor: {:?}, coverage {cov:?} of {n}", map.models[0].hyper);
    assert_eq!(n, 300);
    assert!(cov.iter().all(|&c| c >= 0.9), "coverage within 2σ {cov:?}");
}

#[test]
fn off_a_line_survey_the_map_falls_back_to_its_prior_not_to_zero() {
    // A survey along one line (y = 3 m of a 10 × 6 m building). The box is
    // 2 m wide across the line and its eigenfunctions vanish on the walls:
    // the basis' prior of the field components along a wall went to zero
    // there, and 0.5–0.9 m off the line the map was as sure of bx and bz
    // as on it (0.02 µT, 24–69 % of held-out values within 2σ). The prior
    // the basis does not hold is added back: off the line bx and bz are
    // uncertain by the prior's magnitude.
    let b = Building::random(1, 10.0, 6.0).expect("building");
    let s = Survey { spacing_m: 0.5, noise_ut: 0.1, seed: 1, ..Survey::default() };
    let train: Vec<Sample> = s.run(&b).expect("survey").into_iter().map(|t| t.sample).filter(|s| s.position_m[1] == 3.0).collect();
    assert_eq!(train.len(), 21 * 6);
    let map = fit_samples(&train, MapKind::Vector, None, &FitOptions::default()).expect("fit").map;
    let mag = map.models[0].hyper.magnitude_ut;
    let on = map.predict(&[5.0, 3.0, 0.8]).expect("on the line");
    let off = map.predict(&[5.0, 3.9, 0.8]).expect("0.9 m off it");
    eprintln!("magnitude {mag}: on the line {:?}, 0.9 m off {:?}", on.sd_ut, off.sd_ut);
    // Off the line the prior's magnitude; on it less (the box, 2 m wide
    // for a length scale of 1.1 m, holds little of the prior even there).
    for c in [0, 2] {
        assert!(on.sd_ut[c] < 0.8 * off.sd_ut[c], "on the line: {:?}", on.sd_ut);
        assert!(off.sd_ut[c] > 0.9 * mag, "off the line: {:?}", off.sd_ut);
    }
    let pts: Vec<[f64; 3]> = random_points(&b, (0.2, 1.7), 600, 3).into_iter().filter(|x| (x[1] - 3.0).abs() > 0.5).collect();
    let (cov, n) = coverage(&map, &b, &pts);
    eprintln!("off the line: coverage {cov:?} of {n}");
    assert!(n > 50 && cov[0] >= 0.9 && cov[2] >= 0.7, "coverage within 2σ {cov:?} of {n}");
}

#[test]
fn a_repeat_survey_of_a_shifted_area_is_compared_only_where_the_map_has_data() {
    // The first survey covers x 0..10 m of a 20 × 6 m building, the repeat
    // x 5..15 m (a quarter metre off the first grid). The samples just past
    // the first survey's edge (x 10.25 and 10.75 m, inside the map's box)
    // were compared with the map's prior there: a region of 13 samples at
    // x = 10.75 m beyond 3σ, "CHANGED" for an unchanged building. Where the
    // map's variance is over half its prior's they are now counted as where
    // the map has no data, and not compared.
    let b = Building::random(1, 20.0, 6.0).expect("building");
    let run = |b: &Building, seed: u64| -> Vec<Sample> {
        let s = Survey { spacing_m: 0.5, offset_m: [0.25, 0.25], noise_ut: 0.1, seed, ..Survey::default() };
        samples_of(&s, b)
    };
    let first = Survey { spacing_m: 0.5, noise_ut: 0.1, seed: 1, ..Survey::default() };
    let train: Vec<Sample> = first.run(&b).expect("survey").into_iter().map(|t| t.sample).filter(|s| s.position_m[0] <= 10.0).collect();
    let map = fit_samples(&train, MapKind::Vector, None, &FitOptions::default()).expect("fit").map;
    let repeat: Vec<Sample> = run(&b, 2).into_iter().filter(|s| (5.0..=15.0).contains(&s.position_m[0])).collect();
    let same = compare(&map, &repeat, ChangeConfig::default()).expect("compare");
    eprintln!("shifted repeat: {same:?}");
    assert!(!same.changed, "{same:?}");
    // Those 0.75 m past the edge (a length scale: 0.75 m); at 0.25 m the map still knows the field.
    let past_edge = repeat.iter().filter(|s| s.position_m[0] > 10.5 && map.basis.domain.contains(&s.position_m)).count();
    assert_eq!(same.uncovered, past_edge, "{same:?}");
    assert_eq!(same.samples + same.uncovered + same.outside_domain, repeat.len());
    // Inside the overlap a change is still seen: the strongest floor dipole there moved by 1 m.
    let k = (0..b.dipoles.len())
        .filter(|&k| b.dipoles[k].position_m[2] < 0.0 && (5.5..=8.5).contains(&b.dipoles[k].position_m[0]))
        .max_by(|&i, &j| {
            let m = |k: usize| b.dipoles[k].moment_am2.iter().map(|v| v * v).sum::<f64>();
            m(i).total_cmp(&m(j))
        })
        .expect("a floor dipole in the overlap");
    let moved = b.with_moved_dipole(k, [1.0, 0.0, 0.0]).expect("moved");
    let after: Vec<Sample> = run(&moved, 3).into_iter().filter(|s| (5.0..=15.0).contains(&s.position_m[0])).collect();
    let diff = compare(&map, &after, ChangeConfig::default()).expect("compare");
    eprintln!("moved dipole {k} at {:?}: {diff:?}", b.dipoles[k].position_m);
    assert!(diff.changed, "{diff:?}");
}

#[test]
fn in_a_quiet_room_every_sample_is_compared_and_a_new_magnet_is_seen() {
    // A room whose anomalies are a hundredth of the simulated building's
    // (a few nT) under 0.05 µT of noise: the map's prior is smaller than
    // the noise, so its variance is near its prior's everywhere. Counting
    // such samples as "no data near" left nothing to compare; a value the
    // map knows better than a measurement counts as known.
    let mut b = Building::random(2, 5.0, 4.0).expect("building");
    for d in &mut b.dipoles {
        d.moment_am2 = d.moment_am2.map(|m| 0.01 * m);
    }
    for beam in &mut b.beams {
        beam.moment_per_m = beam.moment_per_m.map(|m| 0.01 * m);
    }
    let run = |b: &Building, seed: u64| -> Vec<Sample> {
        let s = Survey { spacing_m: 0.5, offset_m: [0.25, 0.25], noise_ut: 0.05, seed, ..Survey::default() };
        samples_of(&s, b)
    };
    let first = Survey { spacing_m: 0.5, noise_ut: 0.05, seed: 1, ..Survey::default() };
    let train: Vec<Sample> = samples_of(&first, &b);
    let map = fit_samples(&train, MapKind::Vector, None, &FitOptions::default()).expect("fit").map;
    eprintln!("quiet room: {:?}", map.models[0].hyper);
    let same = compare(&map, &run(&b, 2), ChangeConfig::default()).expect("compare");
    eprintln!("repeat: {same:?}");
    assert!(same.uncovered == 0 && same.samples > 0 && !same.changed, "{same:?}");
    let mut magnet = b.clone();
    magnet.dipoles.push(rodcal::map::building::Dipole { position_m: [2.6, 2.1, -0.3], moment_am2: [0.0, 0.3, -0.4] });
    let diff = compare(&map, &run(&magnet, 3), ChangeConfig::default()).expect("compare");
    eprintln!("a magnet under the floor: {diff:?}");
    assert!(diff.changed && diff.uncovered == 0, "{diff:?}");
}

#[test]
fn a_position_surveyed_twice_is_one_rod_position_of_the_cross_validation() {
    // Two passes over the same grid (a repeated pass, other noise): each
    // rod position's second visit was dealt into another fold than its
    // first, so every held-out sample had a twin at its place in the fold
    // map and κ came out smaller (0.07 against 0.12 for one pass).
    let b = Building::random(1, 10.0, 6.0).expect("building");
    let pass = |seed: u64| -> Vec<Sample> {
        let s = Survey { spacing_m: 0.5, noise_ut: 0.1, seed, ..Survey::default() };
        samples_of(&s, &b)
    };
    let one = fit_samples(&pass(1), MapKind::Vector, None, &FitOptions::default()).expect("fit");
    let mut both = pass(1);
    both.extend(pass(2));
    let two = fit_samples(&both, MapKind::Vector, None, &FitOptions::default()).expect("fit");
    let (cv1, cv2) = (one.cross_validation.clone().expect("cv"), two.cross_validation.clone().expect("cv"));
    let k = |f: &rodcal::map::hyper::Fitted| f.map.models[0].relative_model_error.expect("κ");
    eprintln!("one pass κ {} {cv1:?}\ntwo passes κ {} {cv2:?}", k(&one), k(&two));
    assert_eq!(cv1.lines, 273);
    assert_eq!(cv2.lines, 273);
    assert!(k(&two) >= 0.8 * k(&one), "κ {} against {}", k(&two), k(&one));
}

/// "A few places fit far worse" is a claim about the room: a noiseless
/// survey fits to a nanotesla, and its residuals' ratio to that says nothing
/// of steel (the survey page's noiseless e2e line got it, at 0.002 µT).
#[test]
fn a_near_perfect_fit_names_no_local_source() {
    let b = Building::random(1, 10.0, 6.0).expect("building");
    let s = Survey { spacing_m: 0.5, noise_ut: 0.0, seed: 1, ..Survey::default() };
    let all: Vec<Sample> = samples_of(&s, &b);
    for kind in [MapKind::Vector, MapKind::HeadingFree] {
        let samples: Vec<Sample> = if kind == MapKind::HeadingFree { all.iter().map(|x| Sample { value_ut: heading_free(x.value_ut), ..*x }).collect() } else { all.clone() };
        let line: Vec<Sample> = samples.iter().copied().filter(|s| s.position_m[1] == 3.0).collect();
        for (name, set) in [("grid", &samples), ("line", &line)] {
            let w = fit_samples(set, kind, None, &FitOptions::default()).expect("fit").warnings;
            assert!(!w.iter().any(|w| w.contains("fit far worse")), "{kind:?} {name}: {w:?}");
        }
    }
}

#[test]
fn a_line_survey_and_a_steel_column_are_named_in_the_fit_warnings() {
    let b = Building::random(1, 10.0, 6.0).expect("building");
    let s = Survey { spacing_m: 0.5, noise_ut: 0.1, seed: 1, ..Survey::default() };
    let all: Vec<Sample> = samples_of(&s, &b);
    let plain = fit_samples(&all, MapKind::Vector, None, &FitOptions::default()).expect("fit");
    assert!(plain.warnings.is_empty(), "{:?}", plain.warnings);
    let line: Vec<Sample> = all.iter().copied().filter(|s| s.position_m[1] == 3.0).collect();
    let w = fit_samples(&line, MapKind::Vector, None, &FitOptions::default()).expect("fit").warnings;
    assert!(w.len() == 1 && w[0].contains("0.00 m in y"), "{w:?}");
    // A steel column at (5.2, 3.1) m, floor to ceiling (a line of dipoles,
    // up to 170 µT at the nearest rod positions), the rod never within 0.35 m of it.
    let column = |x: &[f64; 3]| -> [f64; 3] {
        let mut f = [0.0; 3];
        for k in 0..100 {
            let p = [5.2, 3.1, -1.0 + 0.05 * k as f64];
            let m = [6.25, 3.75, 75.0];
            let r = [x[0] - p[0], x[1] - p[1], x[2] - p[2]];
            let d2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
            let mr = (m[0] * r[0] + m[1] * r[1] + m[2] * r[2]) / d2;
            let c = 0.1 / (d2 * d2.sqrt());
            for i in 0..3 {
                f[i] += c * (3.0 * mr * r[i] - m[i]);
            }
        }
        f
    };
    let steel: Vec<Sample> = all
        .iter()
        .filter(|s| (s.position_m[0] - 5.2).hypot(s.position_m[1] - 3.1) >= 0.35)
        .map(|s| {
            let c = column(&s.position_m);
            Sample { value_ut: [0, 1, 2].map(|i| s.value_ut[i] + c[i]), ..*s }
        })
        .collect();
    let w = fit_samples(&steel, MapKind::Vector, None, &FitOptions::default()).expect("fit").warnings;
    eprintln!("{w:?}");
    assert!(w.len() == 1 && w[0].contains("(5.50, 3.50,") && w[0].contains("fit far worse"), "{w:?}");
}

#[test]
fn a_40_by_25_m_floor_is_honest_where_the_basis_is_too_coarse() {
    // 1024 functions on a box of 48 × 30 × 3.5 m resolve a length scale of
    // 1.43 m at best, and two of them across the height: the basis held
    // less than half the prior variance of bz, and the predictive variance
    // had only the basis' (0.04 µT against an error of 0.29 µT: 49 % of
    // held-out bz values within 2σ). It now adds the prior variance the
    // basis does not hold.
    let b = Building::random(1, 40.0, 25.0).expect("building");
    let s = Survey { spacing_m: 0.5, noise_ut: 0.1, seed: 1, ..Survey::default() };
    let train: Vec<Sample> = samples_of(&s, &b);
    let map = fit_samples(&train, MapKind::Vector, None, &FitOptions::default()).expect("fit").map;
    let (cov, n) = coverage(&map, &b, &random_points(&b, (0.2, 1.7), 400, 4));
    eprintln!("40 x 25 m: {:?}, coverage {cov:?} of {n}", map.models[0].hyper);
    assert_eq!(n, 400);
    assert!(cov.iter().all(|&c| c >= 0.9), "coverage within 2σ {cov:?}");
}

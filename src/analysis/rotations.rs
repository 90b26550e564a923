//! Stage 6: each sensor's rotation against the reference. One proper
//! rotation per quantity (Wahba's problem on the calibrated, aligned pose
//! vectors; the polar factor of the gyroscope rates' linear fit), the
//! quantities that cannot be trusted dropped with the reason, the rest
//! fused by their Fisher information, and a sensor whose mount moved
//! solved on its latest mounting alone.

use nalgebra::{Matrix3, Vector3};

use crate::report::{ByQuantity, LeastSquaresPair, Moved, QuantityRotation, Rotation, SensorReport, Warning, WarningCode};
use crate::solve::wahba::WahbaSums;
use crate::solve::{angle_between_deg, arr, polar, rotation_angle_deg, rotation_axis, to_rows, v3};
use std::collections::BTreeMap;

use super::health::SensorHealth;
use super::homogeneity::HomogeneityResult;
use super::intrinsic::Intrinsics;
use super::moved;
use super::{checks, fmt_list, warn, Inputs, Quantity, SolveConfig};

/// What the stage returns.
pub(crate) struct Solved {
    pub sensors: Vec<SensorReport>,
    /// A failed eq. 7 magnetometer matrix was explained by the sensors' own errors.
    pub raw_fail_explained_by_sensor: bool,
}

/// One quantity's rotation for one sensor pair.
struct QRot {
    q: Quantity,
    sums: WahbaSums,
    rotation: Matrix3<f64>,
    residual_rms: f64,
    pairs: u64,
    vectors: &'static str,
    excitation: Vector3<f64>,
    /// Fisher information, 1/rad².
    info: Matrix3<f64>,
}

impl QRot {
    fn uncertainty_deg(&self) -> f64 {
        uncertainty_deg(&self.info)
    }

    /// Adds `extra` (rad²) to the rotation's covariance: an error common to
    /// every pair, which no number of pairs averages out. Its weight in the
    /// fusion falls alike.
    fn widen(&mut self, extra: &Matrix3<f64>) {
        if let Some(cov) = self.info.try_inverse() {
            let widened = cov + extra;
            if let Some(info) = widened.try_inverse() {
                self.sums = self.sums.scaled(cov.trace() / widened.trace());
                self.info = info;
            }
        }
    }
}

/// The gyroscopes' turns over each stretch between poses that both sensors
/// saw, `(session index of the pose it ends at, θ_ref, θ_k)`, degrees.
/// `ends`: the session index of the pose each stretch ends at (`None` when
/// that pose is no longer in the session).
fn turns_between<'a>(inp: &'a Inputs, ends: &'a [Option<usize>], reference: usize, k: usize) -> impl Iterator<Item = (usize, Vector3<f64>, Vector3<f64>)> + Clone + 'a {
    inp.between.iter().zip(ends).filter_map(move |(s, i)| {
        let i = (*i)?;
        let r = s.sensors.get(reference).copied().flatten()?;
        let t = s.sensors.get(k).copied().flatten()?;
        Some((i, v3(r.rotvec_deg), v3(t.rotvec_deg)))
    })
}

/// At most 180°, the largest angle error there is: an information matrix
/// that cannot be inverted (or whose inverse overflows) means "anything".
fn uncertainty_deg(info: &Matrix3<f64>) -> f64 {
    match info.try_inverse() {
        Some(p) if p.trace() >= 0.0 => p.trace().sqrt().to_degrees().min(180.0),
        _ => 180.0,
    }
}

/// The calibrated vectors of [`prepare`]'s result, if they are that.
fn calibrated_of<'a>(p: &'a Option<(Vec<Vector3<f64>>, Vec<Vector3<f64>>, &'static str)>) -> Option<(&'a [Vector3<f64>], &'a [Vector3<f64>])> {
    p.as_ref().filter(|p| p.2 == "calibrated").map(|p| (&p.0[..], &p.1[..]))
}

/// Rotation from paired vectors with uniform weights; the noise estimated
/// from the residual (floored).
///
/// `directions`: the reference-frame vectors before any centring, whose
/// spread of directions decides the excitation (centred vectors of poses
/// that all point one way are noise, not directions).
///
/// `gains`: for vectors whose gains are not calibrated ("centred"), the
/// standard deviations of each sensor's unknown gain error (diagonal,
/// off-diagonal; [`SolveConfig::centred_gain_sd`]), whose turn of the fit
/// ([`gain_covariance`]) is added to its covariance.
fn vector_rotation(
    q: Quantity,
    r: &[Vector3<f64>],
    k: &[Vector3<f64>],
    directions: &[Vector3<f64>],
    vectors: &'static str,
    floor: f64,
    gains: Option<(f64, f64)>,
) -> Option<QRot> {
    if r.len() < 2 {
        return None;
    }
    let mut s = WahbaSums::default();
    for (a, b) in r.iter().zip(k) {
        s.add(a, b, 1.0);
    }
    let fit = s.solve().ok()?;
    let n = r.len() as f64;
    let dof = (3.0 * n - 3.0).max(1.0);
    let sigma2 = (fit.weighted_sse / dof).max(floor * floor);
    let mut out = QRot {
        q,
        sums: s.scaled(1.0 / sigma2),
        rotation: fit.rotation,
        residual_rms: (fit.weighted_sse / (3.0 * n)).sqrt(),
        pairs: r.len() as u64,
        vectors,
        excitation: crate::diagnose::excitation(directions),
        info: fit.information / sigma2,
    };
    if let Some(extra) = gains.and_then(|(d, o)| gain_covariance(r, k, &fit.rotation, &fit.information, d, o)) {
        out.widen(&extra);
    }
    Some(out)
}

/// The covariance (rad²) that unknown gains leave in a rotation fitted to
/// vectors whose gains are not calibrated: each sensor's vectors carry its
/// own symmetric gain error `I + E` (diagonal standard deviation `d`,
/// off-diagonal `o`, independent), which the fit cannot tell from a turn
/// unless the poses' directions cover the sphere evenly. To first order
/// the fit's angle error is `H⁻¹ Σᵢ rᵢ × (E_r rᵢ − R E_k kᵢ)`, `H` the fit's
/// unit information `Σ (‖rᵢ‖² I − rᵢ rᵢ')`: nothing for an isotropic
/// scatter `Σ rᵢ rᵢ'` (a symmetric `E` then only stretches), about the
/// gain errors themselves (a degree for 2 %) for poses near one great
/// circle, as in a slow sweep whose holds line up. `None` when `H` is
/// singular.
fn gain_covariance(r: &[Vector3<f64>], k: &[Vector3<f64>], rotation: &Matrix3<f64>, h: &Matrix3<f64>, d: f64, o: f64) -> Option<Matrix3<f64>> {
    let h_inv = h.try_inverse()?;
    let mut c = Matrix3::zeros();
    for a in 0..3 {
        for b in a..3 {
            let mut e = Matrix3::zeros();
            e[(a, b)] = 1.0;
            e[(b, a)] = 1.0;
            let sd = if a == b { d } else { o };
            let turn = |v: &[Vector3<f64>]| v.iter().fold(Vector3::zeros(), |acc, x| acc + x.cross(&(e * x)));
            let (vr, vk) = (turn(r), rotation * turn(k));
            c += (vr * vr.transpose() + vk * vk.transpose()) * (sd * sd);
        }
    }
    Some(h_inv * c * h_inv)
}

/// Rotation from the gyroscope pair sums. The polar factor of the linear
/// fit `A = Σ r k' (Σ k k')⁻¹` is used when the rates span three directions:
/// it is insensitive to per-axis scale errors (their symmetric part goes into
/// the stretch), unlike the plain Procrustes solution.
fn gyro_rotation(rr: &Matrix3<f64>, rk: &Matrix3<f64>, kk: &Matrix3<f64>, n: u64, segments: u64, cfg: &SolveConfig) -> Option<QRot> {
    if n < cfg.min_gyro_pairs {
        return None;
    }
    let nf = n as f64;
    let e = kk.symmetric_eigenvalues();
    let cond = e.max() / e.min().max(1e-300);
    let rotation = if cond < cfg.gyro_polar_max_cond {
        let a = rk * kk.try_inverse()?;
        let p = polar::polar(&a).ok()?;
        if !p.proper {
            return None;
        }
        p.rotation
    } else {
        crate::solve::wahba::rotation_from_b(rk).ok()?
    };
    let floor = cfg.gyro_floor_dps;
    let sse = (rr.trace() + kk.trace() - 2.0 * (rotation.transpose() * rk).trace()).max(0.0);
    let sigma2 = (sse / (3.0 * nf - 3.0).max(1.0)).max(floor * floor);
    // Consecutive rate samples are not independent (a scale error repeats
    // in every sample of one turn): count one piece of evidence per turn.
    let eff = (segments.max(1) as f64 / nf).min(1.0);
    let w = eff / sigma2;
    let info_unit = Matrix3::identity() * rr.trace() - rr;
    let sums = WahbaSums { b: rk * w, norms: (rr.trace() + kk.trace()) * w, information: info_unit * w, n: n as usize };
    let ex = crate::solve::desc3((rr / rr.trace().max(1e-300)).symmetric_eigenvalues());
    Some(QRot {
        q: Quantity::Gyroscope,
        sums,
        rotation,
        residual_rms: (sse / (3.0 * nf)).sqrt(),
        pairs: n,
        vectors: "bias_removed",
        excitation: ex,
        info: info_unit * w,
    })
}

/// The pose vectors of one quantity for the reference and sensor `k`, in
/// the poses where both have it.
#[derive(Default)]
struct Paired {
    /// Session index of each pose.
    pose: Vec<usize>,
    /// The raw vectors of the reference and of sensor `k`.
    r: Vec<Vector3<f64>>,
    k: Vec<Vector3<f64>>,
}

impl Paired {
    fn len(&self) -> usize {
        self.pose.len()
    }

    /// Keeps the pose indices only.
    fn free_vectors(&mut self) {
        (self.r, self.k) = (Vec::new(), Vec::new());
    }
}

fn paired(inp: &Inputs, reference: usize, k: usize, get: impl Fn(&crate::pose::SensorPose) -> Option<[f64; 3]>) -> Paired {
    let n = inp.poses.len();
    let mut out = Paired { pose: Vec::with_capacity(n), r: Vec::with_capacity(n), k: Vec::with_capacity(n) };
    for (i, p) in inp.poses.iter().enumerate() {
        let Some((a, b)) = (|| Some((v3(get(p.sensor(reference)?)?), v3(get(p.sensor(k)?)?))))() else { continue };
        out.pose.push(i);
        out.r.push(a);
        out.k.push(b);
    }
    out
}

/// A quantity's calibrated pairs for the moved test, in pose order (as
/// [`paired`] lists them), weighted by its rotation's residual; `None` when
/// they are not calibrated or the quantity was dropped.
fn moved_group<'a>(
    q: Quantity,
    pairs: &'a Paired,
    prep: &'a Option<(Vec<Vector3<f64>>, Vec<Vector3<f64>>, &'static str)>,
    floor: f64,
    dropped: &BTreeMap<&'static str, String>,
    qrots: &[QRot],
) -> Option<moved::Group<'a>> {
    let Some((r, kk, "calibrated")) = prep else { return None };
    if dropped.contains_key(q.name()) {
        return None;
    }
    let qr = qrots.iter().find(|x| x.q == q)?;
    Some(moved::Group { pose: &pairs.pose, r, k: kk, w: 1.0 / qr.residual_rms.max(floor).powi(2) })
}

/// Calibrated (and, for the magnetometer, aligned) vectors of the pairs, or
/// centred raw ones when a calibration is missing.
fn prepare(
    q: Quantity,
    pairs: &Paired,
    reference: usize,
    k: usize,
    intr: &Intrinsics,
) -> Option<(Vec<Vector3<f64>>, Vec<Vector3<f64>>, &'static str)> {
    if pairs.len() < 2 {
        return None;
    }
    let cal = |s: usize, x: &Vector3<f64>| -> Option<Vector3<f64>> {
        match q {
            Quantity::Magnetometer => intr.mag_in_acc_frame(s, x),
            _ => intr.acc[s].as_ref().map(|f| f.apply(x)),
        }
    };
    let calibrated = (|| {
        let (mut cr, mut ck) = (Vec::with_capacity(pairs.len()), Vec::with_capacity(pairs.len()));
        for (r, kk) in pairs.r.iter().zip(&pairs.k) {
            cr.push(cal(reference, r)?);
            ck.push(cal(k, kk)?);
        }
        Some((cr, ck))
    })();
    match calibrated {
        Some((r, kk)) => Some((r, kk, "calibrated")),
        None if pairs.len() >= 3 => {
            let n = pairs.len() as f64;
            let cr = pairs.r.iter().fold(Vector3::zeros(), |a, x| a + x) / n;
            let ck = pairs.k.iter().fold(Vector3::zeros(), |a, x| a + x) / n;
            Some((pairs.r.iter().map(|x| x - cr).collect(), pairs.k.iter().map(|x| x - ck).collect(), "centred"))
        }
        None => None,
    }
}

/// Every sensor's rotation against the reference. When the reference
/// itself moved during the session (every sensor's rotation against it
/// turned alike from one pose on: [`moved::Common`], or every sensor
/// found to have moved there by about the same angle), all are solved
/// again on its latest mounting and one `sensor_moved` names it.
pub(crate) fn solve_all(
    inp: &Inputs,
    reference: usize,
    health: &SensorHealth,
    intr: &Intrinsics,
    homog: &HomogeneityResult,
    cfg: &SolveConfig,
    warnings: &mut Vec<Warning>,
) -> Solved {
    let mut first = Vec::new();
    let mut common = moved::Common::new(inp.poses.len());
    let ctx = Pass { inp, reference, health, intr, homog, cfg };
    let (solved, steps) = solve_pass(&ctx, Ok(&mut common), &mut first);
    let others = solved.sensors.len();
    let alike = others >= 2 && steps.len() == others && steps.iter().all(|(_, s)| s.between == steps[0].1.between) && {
        let (lo, hi) = steps.iter().fold((f64::INFINITY, 0.0f64), |(l, h), (_, s)| (l.min(s.angle_deg), h.max(s.angle_deg)));
        hi - lo <= 0.5 * hi
    };
    let Some(between) = common.step(&cfg.moved).or_else(|| alike.then(|| steps[0].1.between)) else {
        warnings.extend(first);
        return solved;
    };
    let (solved, steps) = solve_pass(&ctx, Err(between), warnings);
    let angles: Vec<f64> = steps.iter().map(|(_, s)| s.angle_deg).collect();
    let mean = angles.iter().sum::<f64>() / angles.len().max(1) as f64;
    let mut w = warn(
        WarningCode::SensorMoved,
        Some(reference),
        None,
        format!(
            "Sensor {reference}, the reference, moved by about {mean:.2}° between poses {} and {}: every other sensor's rotation against it changed there alike. The rotations given are against its latest mounting; fix its mount, or recalibrate.",
            between[0], between[1]
        ),
    );
    w.poses = Some(between);
    w.angle_deg = Some(mean);
    warnings.push(w);
    solved
}

/// What both passes over the sensors read.
#[derive(Clone, Copy)]
struct Pass<'a> {
    inp: &'a Inputs<'a>,
    reference: usize,
    health: &'a SensorHealth,
    intr: &'a Intrinsics,
    homog: &'a HomogeneityResult,
    cfg: &'a SolveConfig,
}

/// One pass over the sensors: each tested on its own, its splits added to
/// the reference's test (`Ok`); or (`Err`: where the reference moved)
/// every sensor's mounting split there, none tested on its own.
fn solve_pass(
    ctx: &Pass,
    mut pass: std::result::Result<&mut moved::Common, [usize; 2]>,
    warnings: &mut Vec<Warning>,
) -> (Solved, Vec<(usize, moved::Step)>) {
    let Pass { inp, reference, health, intr, homog, cfg } = *ctx;
    let forced = pass.as_ref().err().copied();
    let mut sensors = Vec::new();
    let mut raw_fail_explained_by_sensor = false;
    let inhomogeneous = &homog.inhomogeneous;
    let mut steps: Vec<(usize, moved::Step)> = Vec::new();
    // The session index of the pose each stretch ends at, found once for
    // every sensor. Inserted one by one: `collect` sorts first (another
    // sort in the wasm).
    let mut pose_index = BTreeMap::new();
    for (i, p) in inp.poses.iter().enumerate() {
        pose_index.insert(p.id, i);
    }
    let stretch_ends: Vec<Option<usize>> = inp.between.iter().map(|s| pose_index.get(&s.to_pose).copied()).collect();
    // Vectors whose gains are not calibrated carry the datasheets' gain errors.
    let gains = |how: &str| (how == "centred").then_some(cfg.centred_gain_sd);
    for &k in health.present.iter().filter(|&&k| k != reference) {
        let both = |qi: usize| health.usable[reference][qi] && health.usable[k][qi];
        let mut mp = if both(0) { paired(inp, reference, k, |s| s.mag) } else { Paired::default() };
        let mut ap = if both(1) { paired(inp, reference, k, |s| s.acc) } else { Paired::default() };
        let poses_used = mp.len().max(ap.len());

        // The paper's eq. 7, raw and calibrated.
        let (mr, mk, ar, ak) = (&mp.r, &mp.k, &ap.r, &ap.k);
        let mag_prep = prepare(Quantity::Magnetometer, &mp, reference, k, intr);
        let acc_prep = prepare(Quantity::Accelerometer, &ap, reference, k, intr);
        let ls_mag = checks::eq7_check(mr, mk, calibrated_of(&mag_prep), cfg);
        let ls_acc = checks::eq7_check(ar, ak, calibrated_of(&acc_prep), cfg);

        // Per-quantity rotations.
        let mut qrots: Vec<QRot> = Vec::new();
        // Likewise the magnetometer calibration's own error, from its
        // parameters' standard errors.
        let mag_floor = {
            let field = intr.mag[reference].as_ref().map_or(0.0, |f| f.fit.radius);
            let model = (intr.mag_calibration_error(reference).powi(2) + intr.mag_calibration_error(k).powi(2)).sqrt() * field;
            cfg.mag_floor_ut.max(model)
        };
        // An applied alignment's own error, or without one the
        // magnetometer's unknown turn inside its IMU, turns every field
        // vector of its sensor alike: it does not average out over the
        // poses, so it is added to a calibrated magnetometer rotation's
        // covariance (of all poses, or of a latest mounting's), not to the
        // noise.
        let unknown = cfg.alignment.unknown_deg;
        let align_var = intr.alignment_variance(reference, unknown) + intr.alignment_variance(k, unknown);
        let aligned = |mut qr: Option<QRot>, how: &str| {
            if let Some(x) = qr.as_mut().filter(|x| x.q == Quantity::Magnetometer && how == "calibrated" && align_var > 0.0) {
                x.widen(&(Matrix3::identity() * (align_var / 3.0)));
            }
            qr
        };
        if let Some((r, kk, how)) = &mag_prep {
            let dirs = if *how == "calibrated" { r } else { mr };
            qrots.extend(aligned(vector_rotation(Quantity::Magnetometer, r, kk, dirs, how, mag_floor, gains(how)), how));
        }
        // Gravity is the same in every pose: what the calibrated |g| still
        // varies by is the accelerometer model's own error (a sphere of a
        // few poses leaves the scale errors in), a floor on its per-component
        // error.
        let acc_floor = {
            let spread = |s: usize| intr.reports.iter().find(|i| i.sensor == s).and_then(|i| i.accelerometer.as_ref()).map_or(0.0, |a| a.magnitude_spread_pct / 100.0);
            let model = (spread(reference).powi(2) + spread(k).powi(2)).sqrt() * cfg.gravity;
            cfg.acc_floor.max(model)
        };
        if let Some((r, kk, how)) = &acc_prep {
            let dirs = if *how == "calibrated" { r } else { ar };
            qrots.extend(vector_rotation(Quantity::Accelerometer, r, kk, dirs, how, acc_floor, gains(how)));
        }
        if both(2) {
            if let (Some((br, _)), Some((bk, _))) = (intr.gyro_bias[reference], intr.gyro_bias[k]) {
                if let Some((rr, rk, kk, n)) = inp.gyro.for_pair(reference, k, &br, &bk) {
                    qrots.extend(gyro_rotation(&rr, &rk, &kk, n, inp.gyro_segments, cfg));
                }
            }
        }

        // The raw vectors are not read again: freed before the moved test,
        // the largest transient of the report (48 kB at the 500-pose cap).
        mp.free_vectors();
        ap.free_vectors();

        // Which go into the recommended rotation.
        let mut dropped: BTreeMap<&'static str, String> = BTreeMap::new();
        for qr in &qrots {
            if qr.excitation[1] < cfg.min_excitation {
                warnings.push(warn(
                    WarningCode::PoorExcitation,
                    Some(k),
                    Some(qr.q),
                    format!(
                        "The {} directions of sensor {k} are nearly all the same in these poses, so they cannot fix its rotation. Turn the rod through more directions (tilt it, lay it on its side), not only about the vertical.",
                        qr.q.name()
                    ),
                ));
            }
        }
        let good_exc = |q: &QRot| q.excitation[1] >= cfg.min_excitation;
        let mag_disturbed = inhomogeneous.contains(&reference) || inhomogeneous.contains(&k);
        for qr in &qrots {
            let any_good_other = qrots.iter().any(|o| o.q != qr.q && good_exc(o));
            if qr.q == Quantity::Magnetometer && mag_disturbed {
                let at: Vec<usize> = [reference, k].into_iter().filter(|s| inhomogeneous.contains(s)).collect();
                dropped.insert(qr.q.name(), format!("the field is not homogeneous at sensor {}", fmt_list(&at)));
            } else if !good_exc(qr) && any_good_other {
                dropped.insert(qr.q.name(), "its directions barely vary in these poses".into());
            }
        }

        // A mount that moved: a step in the calibrated pose vectors' rotation.
        let mut moved_rep = None;
        let step = {
            let of = |q, pairs, prep, floor| moved_group(q, pairs, prep, floor, &dropped, &qrots);
            let mut by_pose = moved::by_pose(of(Quantity::Accelerometer, &ap, &acc_prep, acc_floor), of(Quantity::Magnetometer, &mp, &mag_prep, mag_floor));
            if both(2) {
                moved::add_turns(&mut by_pose, turns_between(inp, &stretch_ends, reference, k));
            }
            match &mut pass {
                Err(between) => moved::split_at(&by_pose, *between),
                Ok(common) => moved::detect(&by_pose, &cfg.moved, common),
            }
        };
        if let Some(step) = &step {
            // Solve on the latest mounting alone; the gyroscope pairs span both.
            let first_after = step.between[1];
            let mut after = Vec::new();
            for (q, pairs, prep, floor) in [
                (Quantity::Magnetometer, &mp, &mag_prep, mag_floor),
                (Quantity::Accelerometer, &ap, &acc_prep, acc_floor),
            ] {
                let Some((r, kk, how)) = prep else { continue };
                let (r2, k2): (Vec<_>, Vec<_>) =
                    pairs.pose.iter().zip(r.iter().zip(kk)).filter(|(p, _)| **p >= first_after).map(|(_, (a, b))| (*a, *b)).unzip();
                after.extend(aligned(vector_rotation(q, &r2, &k2, &r2, how, floor, gains(how)), how));
            }
            qrots.retain(|q| q.q == Quantity::Gyroscope);
            dropped.insert(
                Quantity::Gyroscope.name(),
                format!(
                    "the {} moved between poses {} and {}; the gyroscope pairs span both mountings",
                    if forced.is_some() { "reference" } else { "sensor" },
                    step.between[0],
                    step.between[1]
                ),
            );
            qrots.extend(after);
            steps.push((k, step.clone()));
        }

        let used: Vec<&QRot> = qrots.iter().filter(|q| !dropped.contains_key(q.q.name())).collect();
        let mut combined = WahbaSums::default();
        let mut info = Matrix3::zeros();
        for q in &used {
            combined.merge(&q.sums);
            info += q.info;
        }
        let rotation = if used.is_empty() {
            None
        } else {
            combined.solve().ok().map(|fit| Rotation {
                matrix: to_rows(&fit.rotation),
                det: fit.rotation.determinant(),
                angle_deg: rotation_angle_deg(&fit.rotation),
                axis: arr(&rotation_axis(&fit.rotation)),
                uncertainty_deg: uncertainty_deg(&info),
                quantities: used.iter().map(|q| q.q.name().to_string()).collect(),
            })
        };
        if let (Some(step), Some(rot)) = (&step, &rotation) {
            moved_rep = Some(Moved {
                between_poses: step.between,
                angle_deg: step.angle_deg,
                rotation_before: to_rows(&step.rotation_before),
                poses_after: inp.poses.len().saturating_sub(step.between[1]),
            });
            // Where the reference moved, it alone is named (solve_all).
            if forced.is_none() {
                let mut w = warn(
                    WarningCode::SensorMoved,
                    Some(k),
                    None,
                    format!(
                        "Sensor {k}'s mount moved by {:.2}° between poses {} and {} (its rotation against sensor {reference} changed in a step there). The rotation given is that of its latest mounting, from the {} poses after the move (±{:.2}°); fix the mount, or recalibrate if it moved again.",
                        step.angle_deg,
                        step.between[0],
                        step.between[1],
                        inp.poses.len().saturating_sub(step.between[1]),
                        rot.uncertainty_deg
                    ),
                );
                w.poses = Some(step.between);
                w.angle_deg = Some(step.angle_deg);
                warnings.push(w);
            }
        }
        if let Some(rot) = rotation.as_ref().filter(|r| r.uncertainty_deg > cfg.max_uncertainty_deg) {
            warnings.push(warn(
                WarningCode::UncertainRotation,
                Some(k),
                None,
                format!(
                    "Sensor {k}'s rotation is poorly determined (±{:.1}°): do not use it yet; collect more poses in different directions.",
                    rot.uncertainty_deg
                ),
            ));
        }
        if let Some(rot) = &rotation {
            let centred: Vec<&str> = used.iter().filter(|q| q.vectors == "centred").map(|q| q.q.name()).collect();
            if !centred.is_empty() && !used.iter().any(|q| q.vectors == "calibrated") {
                warnings.push(warn(
                    WarningCode::UncalibratedRotation,
                    Some(k),
                    None,
                    format!(
                        "Sensor {k}'s rotation rests on {} vectors whose gains could not be calibrated from these poses (offsets are removed). Gain errors of a few % can turn it by up to a degree or two; its ±{:.2}° includes what the residuals show and what gain errors of the datasheets' size turn it by in these poses. Add poses in other directions to calibrate the gains.",
                        centred.join(" and "),
                        rot.uncertainty_deg
                    ),
                ));
            }
        }
        if rotation.is_none() {
            warnings.push(warn(
                WarningCode::NoRotation,
                Some(k),
                None,
                format!("No quantity determines sensor {k}'s rotation yet: collect more poses in different directions."),
            ));
        }

        // Disagreement between the per-quantity rotations.
        let mut disagreement = BTreeMap::new();
        for i in 0..qrots.len() {
            for j in i + 1..qrots.len() {
                let (a, b) = (&qrots[i], &qrots[j]);
                let ang = angle_between_deg(&a.rotation, &b.rotation);
                disagreement.insert(format!("{}_{}", a.q.name(), b.q.name()), ang);
                let allowed = cfg.disagreement_deg.max(cfg.disagreement_sigma * (a.uncertainty_deg().powi(2) + b.uncertainty_deg().powi(2)).sqrt());
                // A quantity dropped for a reason already warned about (the
                // field, the move) disagrees for that reason.
                let explained = [a, b].iter().any(|q| dropped.contains_key(q.q.name()) && (q.q != Quantity::Gyroscope || step.is_none()) && (q.q != Quantity::Magnetometer || mag_disturbed))
                    || (step.is_some() && [a, b].iter().any(|q| q.q == Quantity::Gyroscope));
                if ang > allowed && good_exc(a) && good_exc(b) && !explained {
                    let why = [a, b]
                        .iter()
                        .filter_map(|q| dropped.get(q.q.name()).map(|d| format!("the {} was left out: {d}", q.q.name())))
                        .collect::<Vec<_>>();
                    warnings.push(warn(
                        WarningCode::SensorDisagreement,
                        Some(k),
                        None,
                        format!(
                            "Sensor {k}'s {} and {} give rotations {:.2}° apart, more than their uncertainties allow (±{:.2}°, ±{:.2}°){}.",
                            a.q.name(),
                            b.q.name(),
                            ang,
                            a.uncertainty_deg(),
                            b.uncertainty_deg(),
                            if why.is_empty() && inp.poses.len() < cfg.min_poses {
                                format!("; with {} poses the sensors' own calibrations are not complete yet: collect more poses in other directions", inp.poses.len())
                            } else if why.is_empty() {
                                "; one of them is disturbed (iron near the rod, or a sensor fault)".to_string()
                            } else {
                                format!("; {}", why.join("; "))
                            }
                        ),
                    ));
                }
            }
        }

        raw_fail_explained_by_sensor |= checks::explain(k, reference, &ls_mag, &ls_acc, intr, inhomogeneous, cfg, warnings);

        let mut by = ByQuantity::default();
        for qr in &qrots {
            let rep = QuantityRotation {
                matrix: to_rows(&qr.rotation),
                angle_deg: rotation_angle_deg(&qr.rotation),
                uncertainty_deg: qr.uncertainty_deg(),
                residual_rms: qr.residual_rms,
                pairs: qr.pairs,
                vectors: qr.vectors.into(),
                used: !dropped.contains_key(qr.q.name()),
                dropped_because: dropped.get(qr.q.name()).cloned(),
            };
            match qr.q {
                Quantity::Magnetometer => by.magnetometer = Some(rep),
                Quantity::Accelerometer => by.accelerometer = Some(rep),
                Quantity::Gyroscope => by.gyroscope = Some(rep),
            }
        }
        sensors.push(SensorReport {
            sensor: k,
            poses_used,
            least_squares: LeastSquaresPair { magnetometer: ls_mag, accelerometer: ls_acc },
            rotation,
            by_quantity: by,
            disagreement_deg: disagreement,
            moved: moved_rep,
        });
    }
    (Solved { sensors, raw_fail_explained_by_sensor }, steps)
}

#[cfg(test)]
mod tests {
    use super::gain_covariance;
    use crate::solve::wahba::WahbaSums;
    use crate::solve::{rotation_angle_deg, rotation_axis};
    use nalgebra::{Matrix3, Rotation3, Vector3};

    /// Standard normals from the crate's seeded generator.
    struct Normal(crate::map::building::Rng);
    impl Normal {
        fn next(&mut self) -> f64 {
            self.0.normal()
        }
        /// `I + E`, E symmetric with diagonal sd `d` and off-diagonal sd `o`.
        fn gain(&mut self, d: f64, o: f64) -> Matrix3<f64> {
            let mut e = Matrix3::identity();
            for a in 0..3 {
                e[(a, a)] += d * self.next();
                for b in a + 1..3 {
                    let x = o * self.next();
                    e[(a, b)] += x;
                    e[(b, a)] += x;
                }
            }
            e
        }
    }

    fn fit(r: &[Vector3<f64>], k: &[Vector3<f64>]) -> (Matrix3<f64>, Matrix3<f64>) {
        let mut s = WahbaSums::default();
        for (a, b) in r.iter().zip(k) {
            s.add(a, b, 1.0);
        }
        let f = s.solve().expect("fit");
        (f.rotation, f.information)
    }

    /// Gravity at 13 holds of a slow sweep: half a great circle, a little
    /// off it, centred as the rotation solve centres uncalibrated vectors.
    fn sweep_holds() -> Vec<Vector3<f64>> {
        let u: Vec<Vector3<f64>> = (0..13)
            .map(|i| {
                let t = std::f64::consts::PI * i as f64 / 12.0;
                Vector3::new(t.sin(), 0.15 * (3.0 * t).sin(), t.cos()).normalize() * 9.8
            })
            .collect();
        let mean = u.iter().sum::<Vector3<f64>>() / u.len() as f64;
        u.iter().map(|x| x - mean).collect()
    }

    /// Vectors of 13 sweep holds, each sensor's with a random symmetric gain
    /// error: the rotation fitted to them errs, over 3000 draws, with the
    /// covariance `gain_covariance` predicts (its trace within 6 %); over
    /// the six axis directions (an isotropic scatter) it predicts nothing.
    #[test]
    fn unknown_gains_turn_the_rotation_as_predicted() {
        let truth = Rotation3::new(Vector3::new(1.0, 2.0, 3.0).normalize() * 0.5).into_inner();
        let u = sweep_holds();
        let (d, o) = (0.017, 0.012);
        let k0: Vec<Vector3<f64>> = u.iter().map(|x| truth.transpose() * x).collect();
        let (_, h) = fit(&u, &k0);
        let predicted = gain_covariance(&u, &k0, &truth, &h, d, o).expect("covariance");
        let mut rng = Normal(crate::map::building::Rng::new(7));
        let mut seen = Matrix3::zeros();
        let trials = 3000;
        for _ in 0..trials {
            let (gr, gk) = (rng.gain(d, o), rng.gain(d, o));
            let r: Vec<Vector3<f64>> = u.iter().map(|x| gr * x).collect();
            let k: Vec<Vector3<f64>> = k0.iter().map(|x| gk * x).collect();
            let (rot, _) = fit(&r, &k);
            let err = rot * truth.transpose();
            let phi = rotation_axis(&err) * rotation_angle_deg(&err).to_radians();
            seen += phi * phi.transpose();
        }
        seen /= trials as f64;
        let ratio = seen.trace() / predicted.trace();
        assert!((ratio - 1.0).abs() < 0.06, "seen {seen} against predicted {predicted} (ratio {ratio})");
        // About a degree for 1.7 % gains on a sweep's holds.
        assert!(predicted.trace().sqrt().to_degrees() > 0.5, "{}", predicted.trace().sqrt().to_degrees());
        let axes: Vec<Vector3<f64>> = [Vector3::x(), Vector3::y(), Vector3::z()].iter().flat_map(|a| [a * 9.8, -a * 9.8]).collect();
        let ka: Vec<Vector3<f64>> = axes.iter().map(|x| truth.transpose() * x).collect();
        let (_, ha) = fit(&axes, &ka);
        let none = gain_covariance(&axes, &ka, &truth, &ha, d, o).expect("covariance");
        assert!(none.norm() < 1e-20, "{none}");
    }
}

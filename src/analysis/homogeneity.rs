//! Stage 5: was the field homogeneous at each sensor? After the sensor's own
//! calibration and alignment, a homogeneous field has the same magnitude and
//! the same angle to gravity (the dip) in every pose; iron near the rod
//! changes both from pose to pose. Each spread is compared with what the
//! sensors' noise alone gives (`homogeneity_sigma` times it, with floors).

use crate::report::{Homogeneity, HomogeneitySensor, Warning, WarningCode};
use crate::solve::v3;

use super::health::SensorHealth;
use super::intrinsic::Intrinsics;
use super::{fmt_list, warn, Inputs, Quantity, SolveConfig};

/// Per sensor tested.
pub(crate) struct HomogeneityResult {
    pub sensors: Vec<HomogeneitySensor>,
    /// Sensors whose field was not homogeneous.
    pub inhomogeneous: Vec<usize>,
    /// Whether any sensor could be tested.
    pub tested: bool,
}

pub(crate) fn test_all(inp: &Inputs, health: &SensorHealth, intr: &Intrinsics, cfg: &SolveConfig, warnings: &mut Vec<Warning>) -> HomogeneityResult {
    let mut homog = Vec::new();
    for &s in &health.present {
        let (Some(mf), Some(af)) = (&intr.mag[s], &intr.acc[s]) else { continue };
        let mut mags = Vec::new();
        let mut accs = Vec::new();
        let mut var_f = Vec::new();
        let mut var_a = Vec::new();
        for p in inp.poses {
            let Some(sp) = p.sensor(s) else { continue };
            let (Some(m), Some(a)) = (sp.mag, sp.acc) else { continue };
            mags.push(mf.apply(&v3(m)));
            accs.push(af.apply(&v3(a)));
            let n = sp.n.max(1) as f64;
            if let Some(sd) = sp.mag_std {
                var_f.push(v3(sd).norm_squared() / 3.0 / n);
            }
            if let Some(sd) = sp.acc_std {
                var_a.push(v3(sd).norm_squared() / 3.0 / n);
            }
        }
        if mags.len() < 4 {
            continue;
        }
        let lens: Vec<f64> = mags.iter().map(|m| m.norm()).collect();
        let mean = lens.iter().sum::<f64>() / lens.len() as f64;
        let sd = (lens.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / (lens.len() - 1) as f64).sqrt();
        let spread_pct = sd / mean * 100.0;
        let mean_var = |v: &[f64]| if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 };
        // What the poses' noise gives, plus what the accelerometer's own
        // calibration error gives: how much its calibrated |g| still varies
        // over the poses (gravity does not; a model the poses cannot fully
        // fix, as the sphere of six poses, leaves direction errors of that
        // order). The magnetometer's calibration error is not added: in an
        // inhomogeneous field it grows with what the test looks for.
        let exp_f = mean_var(&var_f).sqrt() / mf.fit.radius.max(1e-300);
        let exp_a = mean_var(&var_a).sqrt() / cfg.gravity;
        let cal_a = accelerometer_spread(&accs);
        let cal_m = magnetometer_model_error(intr, s);
        let exp_spread_pct = (exp_f * exp_f + cal_m * cal_m).sqrt() * 100.0;
        let exp_dip_deg = (exp_f * exp_f + exp_a * exp_a + cal_a * cal_a + cal_m * cal_m).sqrt().to_degrees();
        // The dip after the alignment (which the alignment stage fitted on
        // these same poses); with too few poses for it, the plain spread of
        // the angle. The accelerometer points up at rest: inclination =
        // angle(B, up) − 90°.
        let (dip, dip_sd) = match &intr.align_fit[s] {
            Some(f) => (f.cos_angle.clamp(-1.0, 1.0).acos().to_degrees() - 90.0, f.residual_rad.to_degrees()),
            None => {
                let Some((a, sd)) = crate::diagnose::dip_spread(&mags, &accs) else { continue };
                (a - 90.0, sd)
            }
        };
        // With few poses the dip's residual rests on too few degrees of
        // freedom (n − 4 with the alignment) to tell the field from the
        // calibrations' own errors: only the magnitude is judged then.
        // Nor when the accelerometer's model is simpler than the full
        // ellipsoid: the cross-axis terms it leaves out (MEMS datasheets
        // allow ±2 %, MPU-9250) turn gravity by up to a degree without
        // changing its length, which no pose shows.
        let acc_full = intr.reports.iter().find(|i| i.sensor == s).and_then(|i| i.accelerometer.as_ref()).is_some_and(|a| a.model == "ellipsoid");
        let dip_judged = mags.len() >= cfg.homogeneity_min_dip_poses && acc_full;
        let ok = spread_pct <= (cfg.homogeneity_sigma * exp_spread_pct).max(cfg.homogeneity_field_floor_pct)
            && (!dip_judged || dip_sd <= (cfg.homogeneity_sigma * exp_dip_deg).max(cfg.homogeneity_dip_floor_deg));
        homog.push(HomogeneitySensor {
            sensor: s,
            field_ut: mean,
            field_spread_pct: spread_pct,
            expected_field_spread_pct: exp_spread_pct,
            dip_deg: dip,
            dip_spread_deg: dip_sd,
            expected_dip_spread_deg: exp_dip_deg,
            dip_judged,
            homogeneous: ok,
        });
    }
    let inhomogeneous: Vec<usize> = homog.iter().filter(|h| !h.homogeneous).map(|h| h.sensor).collect();
    for h in homog.iter().filter(|h| !h.homogeneous) {
        warnings.push(warn(
            WarningCode::FieldInhomogeneous,
            Some(h.sensor),
            Some(Quantity::Magnetometer),
            format!(
                "The field is not homogeneous at sensor {}: after its own calibration and alignment its field magnitude still varies by {:.2} % between poses and its field-to-gravity angle by {:.2}° (noise alone: {:.2} %, {:.2}°). Iron is near the rod (radiator, reinforced concrete, a door frame, tools): move the rod away from it and repeat. Its magnetometer is left out of the rotations.",
                h.sensor, h.field_spread_pct, h.dip_spread_deg, h.expected_field_spread_pct, h.expected_dip_spread_deg
            ),
        ));
    }
    HomogeneityResult { tested: !homog.is_empty(), sensors: homog, inhomogeneous }
}

/// What a magnetometer model simpler than the full ellipsoid leaves in its
/// calibrated field, relative to it: the spread of the calibrated lengths
/// of the points it was fitted on (voxel means, whose own noise is below
/// the samples': the spread is the model's misfit, or bounds it). The soft
/// iron such a model leaves out (a few % of gain: a sphere fitted to a
/// weak field's noisy turns) stretches and turns every calibrated vector by
/// that much, so the poses' field magnitudes and dips vary by it in a
/// homogeneous field. 0 for the full ellipsoid.
fn magnetometer_model_error(intr: &Intrinsics, s: usize) -> f64 {
    match intr.reports.iter().find(|i| i.sensor == s).and_then(|i| i.magnetometer.as_ref()) {
        Some(m) if m.model != "ellipsoid" => m.field_spread_pct / 100.0,
        _ => 0.0,
    }
}

/// Standard deviation / mean of the calibrated accelerometer lengths.
fn accelerometer_spread(accs: &[nalgebra::Vector3<f64>]) -> f64 {
    let lens: Vec<f64> = accs.iter().map(|a| a.norm()).collect();
    if lens.len() < 2 {
        return 0.0;
    }
    let mean = lens.iter().sum::<f64>() / lens.len() as f64;
    let var = lens.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / (lens.len() - 1) as f64;
    if mean > 0.0 {
        var.sqrt() / mean
    } else {
        0.0
    }
}

/// The report's verdict: the field, the sensors, or not known yet.
pub(crate) fn verdict(h: HomogeneityResult, raw_fail_explained_by_sensor: bool) -> Homogeneity {
    let HomogeneityResult { sensors, inhomogeneous, tested } = h;
    if !inhomogeneous.is_empty() {
        Homogeneity {
            verdict: "field_inhomogeneous".into(),
            message: format!(
                "The field is not homogeneous at sensor{} {}: iron near the rod, not the sensors, bends it there. Those magnetometers were left out of the rotations.",
                if inhomogeneous.len() > 1 { "s" } else { "" },
                fmt_list(&inhomogeneous)
            ),
            sensors,
        }
    } else if !tested {
        Homogeneity {
            verdict: "undetermined".into(),
            message: "The poses do not determine the sensors' own calibrations, so the homogeneity of the field cannot be tested yet.".into(),
            sensors,
        }
    } else if raw_fail_explained_by_sensor {
        Homogeneity {
            verdict: "sensor_error".into(),
            message: "The field is homogeneous; the deformed eq. 7 magnetometer matrices come from the sensors' own offsets and gains, which the intrinsic calibration removes.".into(),
            sensors,
        }
    } else {
        Homogeneity {
            verdict: "homogeneous".into(),
            message: "The field is homogeneous at every sensor tested, within the noise.".into(),
            sensors,
        }
    }
}

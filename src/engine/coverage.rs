//! Coverage of the field and gravity directions by the poses, and the hint
//! for the next pose.

#[allow(unused_imports)]
use super::*;

/// Unit directions for the coverage sphere, in the reference sensor's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Coverage {
    pub gravity: Vec<[f64; 3]>,
    pub field: Vec<[f64; 3]>,
    /// Field directions seen while turning (thinned, at most a few hundred).
    pub motion_field: Vec<[f64; 3]>,
    /// Empty regions of 100 equal-area ones, for gravity in the poses.
    pub gravity_gaps: u32,
    /// … and for the field, poses and motion together.
    pub field_gaps: u32,
    /// Which way to turn the rod next.
    pub hint: String,
}

/// Which way to turn next: the direction (in the reference sensor's frame)
/// farthest from every gravity direction seen so far.
pub(super) fn hint(gravity: &[[f64; 3]], target: usize) -> String {
    if gravity.is_empty() {
        return "Hold the rod still in a first pose; poses are captured when it is still for a second.".into();
    }
    // Candidate directions: the six axes and the eight diagonals.
    let mut best: Option<([f64; 3], f64)> = None;
    let names = ["+X", "−X", "+Y", "−Y", "+Z", "−Z"];
    let mut cands: Vec<([f64; 3], String)> = Vec::new();
    for i in 0..3 {
        for (si, sgn) in [1.0, -1.0].into_iter().enumerate() {
            let mut v = [0.0; 3];
            v[i] = sgn;
            cands.push((v, names[2 * i + si].to_string()));
        }
    }
    let mut best_name = String::new();
    for (c, name) in &cands {
        let nearest = gravity
            .iter()
            .map(|g| (g[0] * c[0] + g[1] * c[1] + g[2] * c[2]).clamp(-1.0, 1.0).acos().to_degrees())
            .fold(f64::INFINITY, f64::min);
        if best.is_none_or(|(_, d)| nearest > d) {
            best = Some((*c, nearest));
            best_name = name.clone();
        }
    }
    let n = gravity.len();
    match best {
        Some((_, d)) if d > 45.0 => format!(
            "Next: turn the rod so that gravity points along the reference sensor's {best_name} axis (no pose within {d:.0}° of it yet)."
        ),
        _ if n < target => format!("Good spread of directions. {} more poses to reach {target}: keep turning the rod between them.", target - n),
        _ => "Directions are well covered; more poses only lower the uncertainty.".into(),
    }
}

impl Engine {
    /// Directions for the coverage sphere and a hint where to turn next.
    pub fn coverage(&self, reference: usize) -> Coverage {
        let unit = |v: [f64; 3]| {
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            (n > 0.0 && n.is_finite()).then(|| [v[0] / n, v[1] / n, v[2] / n])
        };
        let k = reference.min(MAX_SENSORS - 1);
        let gravity: Vec<[f64; 3]> = self.poses.iter().filter_map(|p| p.sensor(k)?.acc.and_then(unit)).collect();
        let field: Vec<[f64; 3]> = self.poses.iter().filter_map(|p| p.sensor(k)?.mag.and_then(unit)).collect();
        // The motion field, centred on the middle of its extent (a rough
        // hard-iron estimate that keeps the sphere readable).
        let pts = self.mag_thin[k].points();
        let mut motion_field = Vec::new();
        if !pts.is_empty() {
            let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for p in &pts {
                for i in 0..3 {
                    lo[i] = lo[i].min(p[i]);
                    hi[i] = hi[i].max(p[i]);
                }
            }
            let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
            let step = (pts.len() / 400).max(1);
            motion_field = pts.iter().step_by(step).filter_map(|p| unit([p.x - c[0], p.y - c[1], p.z - c[2]])).collect();
        }
        let gaps = |v: &[[f64; 3]]| {
            let mut seen = [false; 100];
            for u in v {
                seen[crate::solve::ellipsoid::region(&crate::solve::v3(*u))] = true;
            }
            seen.iter().filter(|s| !**s).count() as u32
        };
        let gravity_gaps = gaps(&gravity);
        let mut all_field = field.clone();
        all_field.extend(motion_field.iter().copied());
        let field_gaps = gaps(&all_field);
        let hint = hint(&gravity, self.cfg.solve.min_poses);
        Coverage { gravity, field, motion_field, gravity_gaps, field_gaps, hint }
    }
}

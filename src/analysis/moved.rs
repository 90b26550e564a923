//! A sensor whose mount moved during the session: a step in its rotation
//! against the reference between two poses.
//!
//! Each pose gives pairs of calibrated vectors (gravity, and the field when
//! the magnetometer is used) in the two sensors' frames. One rotation for
//! all poses is compared with one rotation before pose `j` and another from
//! it on, for every `j` with enough poses on each side (a change-point test
//! with an F statistic: the drop of the weighted residual per added
//! parameter against the residual variance of the two-rotation fit). The
//! best split is a move when its F and its angle both pass
//! [`MovedConfig`](super::config::MovedConfig).
//!
//! The gyroscopes add one pair per stretch between poses ([`add_turns`]):
//! the rod's turn over the stretch as two rotation vectors, one per
//! sensor's frame, which a rigid mounting relates by the same rotation
//! (crate::between). Their error grows with the turn (the gyroscopes'
//! scale errors, 1–3 % in MEMS datasheets), so each is weighted by a
//! relative error estimated from their own scatter about the poses'
//! rotation.

use nalgebra::{Matrix3, Vector3};

use crate::solve::angle_between_deg;
use crate::solve::wahba::WahbaSums;

use super::config::MovedConfig;

/// A weighted vector pair `(reference, sensor, weight)`.
type Pair = (Vector3<f64>, Vector3<f64>, f64);

/// Marks a group without a pair at a pose in [`PoseAt::at`].
const NONE: u32 = u32::MAX;

/// One quantity's pose pairs: the session index of each pose (ascending),
/// the reference's and the sensor's vectors (as many as poses), and their
/// one weight.
pub(crate) struct Group<'a> {
    pub pose: &'a [usize],
    pub r: &'a [Vector3<f64>],
    pub k: &'a [Vector3<f64>],
    pub w: f64,
}

/// The pairs of one pose: where gravity's and the field's are in their
/// groups, and the gyroscopes' turn into it.
pub(crate) struct PoseAt {
    /// Index of the pose in the session.
    pub pose: usize,
    /// Index of its pair in each group ([`NONE`] if that group has none).
    at: [u32; 2],
    /// The gyroscopes' turn over the stretch that ends at this pose
    /// ([`add_turns`]): left out of the fits of a step at this pose, since
    /// the stretch spans both mountings.
    pub turn: Option<Pair>,
}

impl PoseAt {
    fn new(pose: usize) -> PoseAt {
        PoseAt { pose, at: [NONE; 2], turn: None }
    }
}

/// The poses' weighted vector pairs, in pose order: indices into the
/// groups' own vectors, not copies of them (at the 500-pose cap a copy was
/// 96 kB of the report's peak memory).
pub(crate) struct Poses<'a> {
    groups: Vec<Group<'a>>,
    pub at: Vec<PoseAt>,
}

impl Poses<'_> {
    /// Calls `f` on gravity's pair and the field's at `p`, in that order.
    #[inline(always)]
    fn each_pair(&self, p: &PoseAt, mut f: impl FnMut(&Vector3<f64>, &Vector3<f64>, f64)) {
        for (g, &i) in self.groups.iter().zip(&p.at) {
            if i != NONE {
                f(&g.r[i as usize], &g.k[i as usize], g.w);
            }
        }
    }

    /// Its pairs, then its turn.
    #[inline(always)]
    fn each(&self, p: &PoseAt, mut f: impl FnMut(&Vector3<f64>, &Vector3<f64>, f64)) {
        self.each_pair(p, &mut f);
        if let Some((r, k, w)) = &p.turn {
            f(r, k, *w);
        }
    }

    pub fn len(&self) -> usize {
        self.at.len()
    }
}

/// The poses' pairs from the accelerometers' and the magnetometers' (each
/// may be absent): one entry per pose that has either, gravity's pair first.
pub(crate) fn by_pose<'a>(acc: Option<Group<'a>>, mag: Option<Group<'a>>) -> Poses<'a> {
    let groups: Vec<Group> = [acc, mag].into_iter().flatten().collect();
    let mut next = [0usize; 2];
    let mut out: Vec<PoseAt> = Vec::with_capacity(groups.iter().map(|g| g.pose.len()).max().unwrap_or(0));
    // The next pose any group has, until all are used up.
    while let Some(i) = groups.iter().zip(&next).filter_map(|(g, &j)| g.pose.get(j).copied()).min() {
        let mut p = PoseAt::new(i);
        for ((g, j), at) in groups.iter().zip(next.iter_mut()).zip(p.at.iter_mut()) {
            if g.pose.get(*j) == Some(&i) {
                *at = *j as u32;
                *j += 1;
            }
        }
        out.push(p);
    }
    Poses { groups, at: out }
}

/// A step found.
#[derive(Debug, Clone)]
pub(crate) struct Step {
    /// Last pose of the first mounting and first of the latest (session indices).
    pub between: [usize; 2],
    pub angle_deg: f64,
    pub rotation_before: Matrix3<f64>,
}

/// Fewest stretches for the gyroscope pairs to take part (their error is
/// estimated from their scatter).
const MIN_TURNS: usize = 4;
/// Smallest turn over a stretch that carries a direction, degrees.
const MIN_TURN_DEG: f64 = 10.0;
/// Floor on the relative error of a stretch's turn (two gyroscopes' scale
/// errors and misalignments are never better than this), and the absolute
/// floor in degrees (noise and bias integrated over a stretch).
const TURN_REL_FLOOR: f64 = 0.003;
const TURN_ABS_FLOOR_DEG: f64 = 0.05;

/// `poses` must be sorted by pose (as [`detect`] takes them).
///
/// Adds the gyroscopes' turns between poses, `(session pose index the
/// stretch ends at, θ_ref, θ_k)` in degrees, to the poses' pairs, weighted
/// by a relative error `c`, `σ² = (c ‖θ‖)² + floor²` per axis, with `c`
/// the root mean square per axis of their misfit to the one-rotation fit
/// of the poses (and the turns), as the poses' pairs carry 1/σ² of their
/// own quantity's misfit per axis: every pair's weighted misfit is about 3
/// (its three axes). Nothing is added with fewer than
/// [`MIN_TURNS`] turns. `turns` is walked three times instead of being
/// collected (a stretch per pose: 28 kB of the report's peak memory at the
/// 500-pose cap).
pub(crate) fn add_turns(poses: &mut Poses, turns: impl Iterator<Item = (usize, Vector3<f64>, Vector3<f64>)> + Clone) {
    let turns = turns.filter(|t| t.2.norm() >= MIN_TURN_DEG && t.1.norm() >= MIN_TURN_DEG);
    let count = turns.clone().count();
    if count < MIN_TURNS {
        return;
    }
    let mut all = WahbaSums::default();
    for p in &poses.at {
        poses.each(p, |r, k, w| all.add(r, k, w));
    }
    let Ok(fit) = all.solve() else { return };
    let rel2 = turns.clone().map(|(_, r, k)| (r - fit.rotation * k).norm_squared() / (3.0 * k.norm_squared())).sum::<f64>() / count as f64;
    let rel2 = rel2.max(TURN_REL_FLOOR * TURN_REL_FLOOR);
    // `poses` is in pose order: found by bisection, and sorted again only
    // when a turn ends at a pose that has no pairs.
    let mut pushed = false;
    for (i, r, k) in turns {
        let w = 1.0 / (rel2 * k.norm_squared() + TURN_ABS_FLOOR_DEG * TURN_ABS_FLOOR_DEG);
        match poses.at.binary_search_by_key(&i, |p| p.pose) {
            Ok(at) => poses.at[at].turn = Some((r, k, w)),
            Err(_) => {
                poses.at.push(PoseAt { turn: Some((r, k, w)), ..PoseAt::new(i) });
                pushed = true;
            }
        }
    }
    if pushed {
        crate::sort::sort_by(&mut poses.at, &|a, b| a.pose.cmp(&b.pose));
    }
}

/// Sums of `poses[from..to]`, the poses' weights times `scale[0]` and the
/// turns' times `scale[1]`, without the turn into pose `skip` (it spans
/// both mountings of a step there).
fn sums(poses: &Poses, from: usize, to: usize, skip: usize, scale: &[f64; 2]) -> WahbaSums {
    let mut s = WahbaSums::default();
    for (i, p) in poses.at.iter().enumerate().take(to).skip(from) {
        poses.each_pair(p, |r, k, w| s.add(r, k, w * scale[0]));
        if let Some((r, k, w)) = p.turn.as_ref().filter(|_| i != skip) {
            s.add(r, k, w * scale[1]);
        }
    }
    s
}

/// `b' H⁻¹ b` for a symmetric 3 × 3 `H`, from its adjugate (`H⁻¹ =
/// adj H / det H`): one division instead of an inverse's nine. 0 when `H`
/// is singular.
fn quadratic_over(h: &Matrix3<f64>, b: &Vector3<f64>) -> f64 {
    let (a, bb, c, d, e, f) = (h[(0, 0)], h[(0, 1)], h[(0, 2)], h[(1, 1)], h[(1, 2)], h[(2, 2)]);
    let (a00, a01, a02) = (d * f - e * e, c * e - bb * f, bb * e - c * d);
    let (a11, a12, a22) = (a * f - c * c, bb * c - a * e, a * d - bb * bb);
    let det = a * a00 + bb * a01 + c * a02;
    if det == 0.0 {
        return 0.0;
    }
    let (x, y, z) = (b.x, b.y, b.z);
    (a00 * x * x + a11 * y * y + a22 * z * z + 2.0 * (a01 * x * y + a02 * x * z + a12 * y * z)) / det
}

/// One pair's `(b, H)` about `R` (see [`detect`]): `w u × (r − u)` and
/// `w (‖u‖² I − u u')` with `u = R k`.
#[inline(always)]
fn linearised(rot: &Matrix3<f64>, rv: &Vector3<f64>, kv: &Vector3<f64>, w: f64) -> (Vector3<f64>, Matrix3<f64>) {
    let u = rot * kv;
    let n2 = u.norm_squared();
    // w (‖u‖² I − u u'), symmetric: its 6 distinct entries.
    let (xy, xz, yz) = (-(u.x * u.y) * w, -(u.x * u.z) * w, -(u.y * u.z) * w);
    let h = Matrix3::new((n2 - u.x * u.x) * w, xy, xz, xy, (n2 - u.y * u.y) * w, yz, xz, yz, (n2 - u.z * u.z) * w);
    ((u.cross(&(rv - u))) * w, h)
}

/// The sums of [`linearised`] over a pose's pairs and turn.
#[inline(always)]
fn of_pose(poses: &Poses, p: &PoseAt, rot: &Matrix3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let (mut b, mut h) = (Vector3::zeros(), Matrix3::zeros());
    poses.each(p, |rv, kv, w| {
        let (db, dh) = linearised(rot, rv, kv, w);
        b += db;
        h += dh;
    });
    (b, h)
}

/// The best split of one sensor's poses, if it is a step; each split is
/// also added to `common` (the reference's test).
pub(crate) fn detect(poses: &Poses, cfg: &MovedConfig, common: &mut Common) -> Option<Step> {
    let n = poses.len();
    let side = cfg.min_poses_each_side.max(2);
    if n < 2 * side {
        return None;
    }
    let all = sums(poses, 0, n, usize::MAX, &[1.0, 1.0]).solve().ok()?;
    let r = all.rotation;
    let vectors: usize = poses.at.iter().map(|p| p.at.iter().filter(|&&i| i != NONE).count() + usize::from(p.turn.is_some())).sum();
    // Linearised about the one-rotation fit R: a small turn φ of a set of
    // pairs reduces the weighted residual by b' H⁻¹ b, with u = R k,
    // e = r − u, b = Σ w u × e and H = Σ w (‖u‖² I − u u'). Prefix sums of
    // b and H make every split O(1); only the best is solved exactly. The
    // totals first, then the prefix sums again pose by pose, the same sums
    // in the same order as an array of them would hold (none is kept: at
    // the 500-pose cap it would be 48 kB of the report's peak memory).
    let (mut total_b, mut total_h) = (Vector3::zeros(), Matrix3::zeros());
    for p in &poses.at {
        let (b, h) = of_pose(poses, p, &r);
        total_b += b;
        total_h += h;
    }
    let gain_of = |b: Vector3<f64>, h: Matrix3<f64>| quadratic_over(&h, &b).max(0.0);
    let mut best: Option<(f64, usize)> = None;
    common.sensors += 1;
    common.sse += all.weighted_sse;
    common.vectors += vectors;
    // The sums of poses[..j].
    let (mut pb, mut ph) = (Vector3::zeros(), Matrix3::zeros());
    for (j, p) in poses.at.iter().enumerate().take(n - side + 1) {
        if j >= side {
            // The stretch into pose j spans both mountings: out of this split.
            let (tb, th) = p.turn.as_ref().map_or((Vector3::zeros(), Matrix3::zeros()), |(rv, kv, w)| linearised(&r, rv, kv, *w));
            let gain = gain_of(pb, ph) + gain_of(total_b - pb - tb, total_h - ph - th);
            if gain.is_finite() && best.is_none_or(|x| gain > x.0) {
                best = Some((gain, j));
            }
            common.add(poses.at[j - 1].pose + 1, p.pose, (total_b - tb, total_h - th), (total_b - pb - tb, total_h - ph - th));
        }
        let (b, h) = of_pose(poses, p, &r);
        pb += b;
        ph += h;
    }
    let (best_gain, j) = best?;
    // With the turns, their weights and the poses' are rescaled once so
    // that each group's misfit to the two-mounting fit is 3 per pair: the
    // poses' own weights come from a one-rotation fit, which a step
    // inflates far more for them (a degree against a tenth) than for the
    // turns, and the F statistic needs weights right relative to each
    // other (a variance-component step, e.g. Koch, "Parameter Estimation
    // and Hypothesis Testing in Linear Models", 1999, § 3.6).
    let turns = poses.at.iter().any(|p| p.turn.is_some());
    // The linearised statistic of the best split: where it is a tenth of
    // the pass mark, no reweighting lifts it there (without a step both
    // groups already fit as their weights say), and the exact fits are
    // spared.
    let dof0 = (3 * vectors).saturating_sub(6).max(1) as f64;
    let f_lin = best_gain / 3.0 / ((all.weighted_sse - best_gain).max(0.0) / dof0).max(1e-300);
    if turns && f_lin < 0.1 * cfg.min_f {
        return None;
    }
    let mut scale = [1.0, 1.0];
    if turns {
        let (a, b) = (sums(poses, 0, j, j, &scale).solve().ok()?, sums(poses, j, n, j, &scale).solve().ok()?);
        let mut sse = [0.0; 2];
        let mut count = [0usize; 2];
        for (i, p) in poses.at.iter().enumerate() {
            let rot = if i < j { &a.rotation } else { &b.rotation };
            poses.each_pair(p, |rv, kv, w| {
                sse[0] += w * (rv - rot * kv).norm_squared();
                count[0] += 1;
            });
            if let Some((rv, kv, w)) = p.turn.as_ref().filter(|_| i != j) {
                sse[1] += w * (rv - rot * kv).norm_squared();
                count[1] += 1;
            }
        }
        for g in 0..2 {
            if count[g] > 0 && sse[g] > 0.0 && sse[g].is_finite() {
                scale[g] = 3.0 * count[g] as f64 / sse[g];
            }
        }
    }
    let (a, b) = (sums(poses, 0, j, j, &scale).solve().ok()?, sums(poses, j, n, j, &scale).solve().ok()?);
    let one = if turns { sums(poses, 0, n, j, &scale).solve().ok()? } else { all };
    let vectors = vectors - usize::from(poses.at[j].turn.is_some());
    let dof = (3 * vectors).saturating_sub(6).max(1) as f64;
    let split_sse = a.weighted_sse + b.weighted_sse;
    let gain = (one.weighted_sse - split_sse).max(0.0);
    let var = (split_sse / dof).max(1e-300);
    let f = gain / 3.0 / var;
    let angle_deg = angle_between_deg(&a.rotation, &b.rotation);
    (f >= cfg.min_f && angle_deg >= cfg.min_angle_deg).then(|| Step {
        between: [poses.at[j - 1].pose, poses.at[j].pose],
        angle_deg,
        rotation_before: a.rotation,
    })
}

/// The two mountings of a sensor split where the reference moved
/// (`between`, session indices): the rotation before, and the angle
/// between the two; `None` without two poses on each side.
pub(crate) fn split_at(poses: &Poses, between: [usize; 2]) -> Option<Step> {
    let n = poses.len();
    let j = poses.at.iter().take_while(|p| p.pose < between[1]).count();
    if j < 2 || n - j < 2 {
        return None;
    }
    let (a, b) = (sums(poses, 0, j, j, &[1.0, 1.0]).solve().ok()?, sums(poses, j, n, j, &[1.0, 1.0]).solve().ok()?);
    Some(Step { between, angle_deg: angle_between_deg(&a.rotation, &b.rotation), rotation_before: a.rotation })
}

/// What each sensor's data say of a split before each session pose, summed
/// over the sensors [`detect`] was given (see [`Common::step`]).
/// Kept in single precision, one per session pose (22 kB at the 500-pose
/// cap, beside each sensor's own vectors at the report's peak memory):
/// ample for a test statistic, whose terms are each computed in double.
#[derive(Debug, Clone, Copy, Default)]
struct Split {
    /// `Σ c_k`, and `Σ M_k` (symmetric: (0,0), (0,1), (0,2), (1,1), (1,2), (2,2)).
    cm: [f32; 9],
    single: f32,
    sensors: u32,
}

/// The test of a reference that moved: one turn `φ` of the reference's
/// frame from some pose on turns every sensor's rotation against it alike
/// (`R_k` to `S R_k`, `φ` the small turn of `S`), while a sensor that
/// moved turns its own alone. Linearised about each sensor's one-rotation
/// fit, with its rotation `δ_k` over all poses free: the misfit drops by
/// `B_k' H_k⁻¹ B_k` for `δ_k` alone (`B_k`, `H_k` the totals of `b`, `H`
/// of [`linearised`]), and by a further `(Σ c_k)' (Σ M_k)⁻¹ (Σ c_k)` for
/// one `φ` of every sensor, with `c_k = A_k − G_k H_k⁻¹ B_k` and
/// `M_k = G_k − G_k H_k⁻¹ G_k` (`A_k`, `G_k`: the sums from that pose on),
/// where a `φ_k` of sensor `k` alone gains `c_k' M_k⁻¹ c_k`. Both are three
/// parameters: the reference moved where the one turn of all gains more
/// than any one sensor's own, and the F statistic of its gain and its
/// angle pass [`MovedConfig`], the marks of one sensor's step (which each
/// sensor alone may miss: a step of a degree in five sensors' data of a
/// few tenths each). With two sensors the two models are one: who moved
/// is not in the data, and nothing is claimed. Each sensor's sums are
/// added as [`detect`] walks its splits; only the splits are kept, one
/// per session pose.
pub(crate) struct Common {
    at: Vec<Split>,
    sensors: u32,
    sse: f64,
    vectors: usize,
}

impl Common {
    pub(crate) fn new(poses: usize) -> Common {
        Common { at: vec![Split::default(); poses], sensors: 0, sse: 0.0, vectors: 0 }
    }

    /// One sensor's split before its pose `pose`, for every session pose
    /// from after its previous one (`from`) on: `t` the totals, `a` the
    /// sums from that pose on (both without the turn into it).
    fn add(&mut self, from: usize, pose: usize, t: (Vector3<f64>, Matrix3<f64>), a: (Vector3<f64>, Matrix3<f64>)) {
        let Some(hi) = t.1.try_inverse() else { return };
        let c = a.0 - a.1 * hi * t.0;
        let m = a.1 - a.1 * hi * a.1;
        let single = quadratic_over(&m, &c).max(0.0) as f32;
        let terms = [c.x, c.y, c.z, m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 1)], m[(1, 2)], m[(2, 2)]];
        for sp in self.at.iter_mut().take(pose + 1).skip(from) {
            for (x, t) in sp.cm.iter_mut().zip(terms) {
                *x += t as f32;
            }
            sp.single = sp.single.max(single);
            sp.sensors += 1;
        }
    }

    /// Where the reference moved, if it did: the last pose of its first
    /// mounting and the first of its latest (session indices).
    pub(crate) fn step(&self, cfg: &MovedConfig) -> Option<[usize; 2]> {
        if self.sensors < 2 {
            return None;
        }
        let mut best: Option<(f64, usize, &Split, f64)> = None;
        for (s, sp) in self.at.iter().enumerate().filter(|(s, sp)| *s > 0 && sp.sensors == self.sensors) {
            let [x, y, z, a, b, c, d, e, f] = sp.cm.map(f64::from);
            let (sc, m) = (Vector3::new(x, y, z), Matrix3::new(a, b, c, b, d, e, c, e, f));
            let Some(phi) = m.try_inverse().map(|mi| mi * sc) else { continue };
            let (gain, angle) = (sc.dot(&phi).max(0.0), phi.norm().to_degrees());
            if gain.is_finite() && best.is_none_or(|x| gain > x.0) {
                best = Some((gain, s, sp, angle));
            }
        }
        let (gain, s, sp, angle_deg) = best?;
        let dof = (3 * self.vectors).saturating_sub(3 * self.sensors as usize + 3).max(1) as f64;
        // The drop of each sensor's own refit (`B_k' H_k⁻¹ B_k`, all but
        // nothing about its one-rotation fit) is left in the residual: a
        // variance a little too large, an F a little too small.
        let var = ((self.sse - gain).max(0.0) / dof).max(1e-300);
        let f = gain / 3.0 / var;
        (f >= cfg.min_f && angle_deg >= cfg.min_angle_deg && gain > f64::from(sp.single)).then_some([s - 1, s])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::axis_angle;

    /// A simulated session's pairs, gravity's and the field's at every pose.
    struct Session {
        pose: Vec<usize>,
        /// (reference, sensor) vectors of gravity and of the field.
        g: (Vec<Vector3<f64>>, Vec<Vector3<f64>>),
        b: (Vec<Vector3<f64>>, Vec<Vector3<f64>>),
        noise: f64,
    }

    impl Session {
        fn poses(&self) -> Poses<'_> {
            let (g, b) = (&self.g, &self.b);
            let acc = Group { pose: &self.pose, r: &g.0, k: &g.1, w: 1.0 / (0.1 * self.noise).powi(2) };
            let mag = Group { pose: &self.pose, r: &b.0, k: &b.1, w: 1.0 / self.noise.powi(2) };
            by_pose(Some(acc), Some(mag))
        }
    }

    fn session(n: usize, step_at: Option<usize>, step_deg: f64, noise: f64) -> Session {
        session_of(n, step_at, step_deg, noise, 0, false)
    }

    /// Sensor `seed` (0: the one of [`session`]) has its own rotation and
    /// noise; the step turns the sensor's own frame, or with `reference` the
    /// reference's (`x_ref = S R x_k` after it).
    fn session_of(n: usize, step_at: Option<usize>, step_deg: f64, noise: f64, seed: u64, reference: bool) -> Session {
        let r0 = axis_angle(&Vector3::new(0.2, 0.9, -0.4).normalize(), 0.07 + 0.5 * seed as f64);
        let slip = axis_angle(&Vector3::new(-0.6, 0.1, 0.8).normalize(), step_deg.to_radians());
        let mut x = 99u64;
        let mut rnd = || {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut s = Session { pose: (0..n).collect(), g: Default::default(), b: Default::default(), noise };
        // Each sensor its own noise; the same poses (the first draws).
        let mut y = seed;
        let mut own = || {
            y = y.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (y >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for i in 0..n {
            let r = match step_at.is_some_and(|s| i >= s) {
                true if reference => slip * r0,
                true => r0 * slip,
                false => r0,
            };
            let q = axis_angle(&Vector3::new(rnd(), rnd(), rnd()).normalize(), 2.0 * rnd() + 1.0);
            let g = q * Vector3::new(0.0, 0.0, 9.81);
            let b = q * Vector3::new(1.5, 20.0, -44.5);
            let k_of = |v: Vector3<f64>| r.transpose() * v;
            let mut draw = || if seed == 0 { rnd() } else { own() };
            let mut e = || Vector3::new(draw(), draw(), draw()) * noise;
            s.g.0.push(g + e() * 0.1);
            s.g.1.push(k_of(g));
            s.b.0.push(b + e());
            s.b.1.push(k_of(b));
        }
        s
    }

    fn detect_alone(poses: &Poses, cfg: &MovedConfig) -> Option<Step> {
        detect(poses, cfg, &mut Common::new(poses.at.last().map_or(0, |p| p.pose + 1)))
    }

    /// The reference's test over the sensors' sessions.
    fn common(sessions: &[Session], cfg: &MovedConfig) -> Option<[usize; 2]> {
        let mut c = Common::new(sessions[0].pose.len());
        for s in sessions {
            detect(&s.poses(), cfg, &mut c);
        }
        c.step(cfg)
    }

    #[test]
    fn the_quadratic_form_is_that_of_the_inverse() {
        let m = Matrix3::new(4.0, 1.0, -0.5, 1.0, 3.0, 0.25, -0.5, 0.25, 2.0);
        let b = Vector3::new(0.3, -1.2, 0.7);
        let want = b.dot(&(m.try_inverse().expect("invertible") * b));
        assert!((quadratic_over(&m, &b) - want).abs() <= 1e-14 * want.abs(), "{} {want}", quadratic_over(&m, &b));
        assert_eq!(quadratic_over(&Matrix3::zeros(), &b), 0.0);
        // Rank one (all turns about one axis): singular.
        let u = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(quadratic_over(&(u * u.transpose()), &b), 0.0);
    }

    #[test]
    fn pairs_are_grouped_by_pose_gravity_first() {
        let v = |x: f64| Vector3::new(x, 0.0, 0.0);
        let (acc_pose, acc_v) = ([0, 2, 5], [v(1.0), v(3.0), v(6.0)]);
        let (mag_pose, mag_v) = ([1, 2, 7], [v(20.0), v(30.0), v(80.0)]);
        let acc = || Some(Group { pose: &acc_pose, r: &acc_v, k: &acc_v, w: 1.0 });
        let mag = || Some(Group { pose: &mag_pose, r: &mag_v, k: &mag_v, w: 2.0 });
        let p = by_pose(acc(), mag());
        assert_eq!(p.at.iter().map(|p| p.pose).collect::<Vec<_>>(), [0, 1, 2, 5, 7]);
        let pairs = |q: &PoseAt| {
            let mut v = Vec::new();
            p.each_pair(q, |r, _, w| v.push((r.x, w)));
            v
        };
        let firsts: Vec<Vec<f64>> = p.at.iter().map(|q| pairs(q).iter().map(|x| x.0).collect()).collect();
        assert_eq!(firsts, [vec![1.0], vec![20.0], vec![3.0, 30.0], vec![6.0], vec![80.0]]);
        let weights: Vec<Vec<f64>> = p.at.iter().map(|q| pairs(q).iter().map(|x| x.1).collect()).collect();
        assert_eq!(weights, [vec![1.0], vec![2.0], vec![1.0, 2.0], vec![1.0], vec![2.0]]);
        assert!(p.at.iter().all(|p| p.turn.is_none()));
        assert_eq!(by_pose(None, None).len(), 0);
        assert_eq!(by_pose(None, mag()).len(), 3);
    }

    #[test]
    fn a_step_is_found_where_it_is() {
        let cfg = MovedConfig::default();
        let s = detect_alone(&session(14, Some(6), 1.5, 0.02).poses(), &cfg).expect("step");
        assert_eq!(s.between, [5, 6]);
        assert!((s.angle_deg - 1.5).abs() < 0.1, "{}", s.angle_deg);
    }

    #[test]
    fn no_step_no_claim() {
        let cfg = MovedConfig::default();
        for noise in [0.0, 0.02, 0.3] {
            assert!(detect_alone(&session(14, None, 0.0, noise).poses(), &cfg).is_none(), "noise {noise}");
        }
        // Below the smallest step reported, or too close to an end.
        assert!(detect_alone(&session(14, Some(6), 0.3, 0.02).poses(), &cfg).is_none());
        assert!(detect_alone(&session(14, Some(13), 2.0, 0.02).poses(), &cfg).is_none());
        assert!(detect_alone(&session(5, Some(2), 2.0, 0.02).poses(), &cfg).is_none());
    }

    #[test]
    fn a_reference_that_moved_is_told_from_a_sensor_that_did() {
        let cfg = MovedConfig::default();
        // The reference turned by 0.8° before pose 6: each of five sensors
        // alone hardly shows it, all five together do.
        let moved: Vec<Session> = (1..=5).map(|k| session_of(14, Some(6), 0.8, 0.8, k, true)).collect();
        let alone = moved.iter().filter(|s| detect_alone(&s.poses(), &cfg).is_some()).count();
        assert!(alone < 5, "{alone} of 5 found alone");
        assert_eq!(common(&moved, &cfg), Some([5, 6]));
        // Sensor 3 alone turned by 2°: found on its own, and not the reference.
        let one: Vec<Session> = (1..=5).map(|k| session_of(14, (k == 3).then_some(6), 2.0, 0.12, k, false)).collect();
        assert!(detect_alone(&one[2].poses(), &cfg).is_some());
        assert_eq!(common(&one, &cfg), None);
        // Nothing moved; and two sensors cannot tell who did.
        let still: Vec<Session> = (1..=5).map(|k| session_of(14, None, 0.0, 0.12, k, true)).collect();
        assert_eq!(common(&still, &cfg), None);
        assert_eq!(common(&moved[..1], &cfg), None);
    }
}

//! The solvers, one algorithm per file.
//!
//! - [`eq7`]: the paper's least-squares matrix `R = Xr Xk' (Xk Xk')^-1` (eq. 7) and its checks (eq. 8, 9).
//! - [`wahba`]: the proper rotation (weighted orthogonal Procrustes / Kabsch, Wahba's problem) with its Fisher information.
//! - [`polar`]: polar decomposition `A = Q P` of a general matrix into rotation and symmetric stretch.
//! - [`ellipsoid`]: hard/soft-iron and accelerometer bias/scale by ellipsoid fit.

pub mod ellipsoid;
pub mod eq7;
pub mod polar;
pub mod wahba;

use nalgebra::{Matrix3, Vector3};

// One sort and one selection for every list in the crate, written here
// rather than taken from core: each distinct `sort_by` closure is its own copy
// of core's sort in the wasm (35 KiB for the eleven call sites before these
// helpers), and core's sort and selection alone were 17 KiB of the module,
// where these two are under 1 KiB.

/// The three values from largest to smallest, by `total_cmp` (as `sort_by(|a, b| b.total_cmp(a))`).
pub fn desc3(v: Vector3<f64>) -> Vector3<f64> {
    let mut a = [v.x, v.y, v.z];
    for i in 1..3 {
        let mut j = i;
        while j > 0 && a[j - 1].total_cmp(&a[j]).is_lt() {
            a.swap(j - 1, j);
            j -= 1;
        }
    }
    Vector3::new(a[0], a[1], a[2])
}

/// Sorts `v` so that no element is `less` than one before it (heapsort:
/// in place, at most about `2 n log2 n` comparisons whatever the input, not stable).
pub fn sort_by_less<T>(v: &mut [T], mut less: impl FnMut(&T, &T) -> bool) {
    fn sift<T>(v: &mut [T], mut root: usize, end: usize, less: &mut impl FnMut(&T, &T) -> bool) {
        loop {
            let mut child = 2 * root + 1;
            if child >= end {
                return;
            }
            if child + 1 < end && less(&v[child], &v[child + 1]) {
                child += 1;
            }
            if !less(&v[root], &v[child]) {
                return;
            }
            v.swap(root, child);
            root = child;
        }
    }
    let n = v.len();
    for i in (0..n / 2).rev() {
        sift(v, i, n, &mut less);
    }
    for end in (1..n).rev() {
        v.swap(0, end);
        sift(v, 0, end, &mut less);
    }
}

/// The `k`-th smallest value of `v` (by `total_cmp`), reordering `v`; `None` when `k` is out of range.
pub fn nth_smallest(v: &mut [f64], k: usize) -> Option<f64> {
    // Quickselect: linear on average; after 2 log2 n rounds that did not
    // shrink the range enough (an adversarial order), the rest is sorted.
    select(v, k, 2 * (usize::BITS - v.len().leading_zeros()))
}

/// Quickselect (Hoare partition around the middle element) with `rounds`
/// partitions allowed before it sorts what is left.
fn select(v: &mut [f64], k: usize, mut rounds: u32) -> Option<f64> {
    if k >= v.len() {
        return None;
    }
    let lt = |a: f64, b: f64| a.total_cmp(&b).is_lt();
    let (mut lo, mut hi) = (0, v.len() - 1); // inclusive; k is in lo..=hi
    while lo < hi {
        if rounds == 0 {
            sort_by_less(&mut v[lo..=hi], |a, b| lt(*a, *b));
            break;
        }
        rounds -= 1;
        // v[lo..=j] <= p <= v[j+1..=hi], with lo <= j < hi.
        let p = v[lo + (hi - lo) / 2];
        let (mut i, mut j) = (lo, hi);
        loop {
            while lt(v[i], p) {
                i += 1;
            }
            while lt(p, v[j]) {
                j -= 1;
            }
            if i >= j {
                break;
            }
            v.swap(i, j);
            i += 1;
            j -= 1;
        }
        if k <= j {
            hi = j;
        } else {
            lo = j + 1;
        }
    }
    Some(v[k])
}

/// Rotation angle of a rotation matrix, in degrees, `0..=180`.
///
/// Uses `atan2(|vee(R - R')|/2, (tr R - 1)/2)`, accurate near 0° and 180° alike.
pub fn rotation_angle_deg(r: &Matrix3<f64>) -> f64 {
    let v = vee_antisym(r);
    let c = (r.trace() - 1.0) / 2.0;
    v.norm().atan2(c).to_degrees()
}

/// Unit rotation axis of a rotation matrix (any unit vector for the identity).
pub fn rotation_axis(r: &Matrix3<f64>) -> Vector3<f64> {
    let v = vee_antisym(r);
    let n = v.norm();
    if n > 1e-12 {
        return v / n;
    }
    // 0° or 180°: the axis is the eigenvector of R + I with the largest column.
    let s = r + Matrix3::identity();
    let mut best = Vector3::z();
    let mut best_n = 0.0;
    for c in 0..3 {
        let col = s.column(c).into_owned();
        if col.norm() > best_n {
            best_n = col.norm();
            best = col;
        }
    }
    if best_n > 1e-12 {
        best / best_n
    } else {
        Vector3::z()
    }
}

/// Angle between two rotations, `angle(A' B)`, in degrees.
pub fn angle_between_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    rotation_angle_deg(&(a.transpose() * b))
}

/// `‖R'R − I‖_F`: the deviation from orthogonality checked by eq. 8.
pub fn orthogonality_error(r: &Matrix3<f64>) -> f64 {
    (r.transpose() * r - Matrix3::identity()).norm()
}

fn vee_antisym(r: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(r[(2, 1)] - r[(1, 2)], r[(0, 2)] - r[(2, 0)], r[(1, 0)] - r[(0, 1)]) / 2.0
}

/// Rotation by `angle` radians about unit `axis` (Rodrigues).
pub fn axis_angle(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(*axis), angle).into_inner()
}

/// Row-major `[[f64; 3]; 3]` for reports.
pub fn to_rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

/// From row-major rows.
pub fn from_rows(r: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2])
}

pub fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

pub fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_and_axis_round_trip() {
        for &deg in &[0.0, 0.001, 1.0, 45.0, 90.0, 179.0, 180.0] {
            let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
            let r = axis_angle(&axis, f64::to_radians(deg));
            assert!((rotation_angle_deg(&r) - deg).abs() < 1e-9, "{deg}");
            if deg > 0.0 {
                let a = rotation_axis(&r);
                assert!((a - axis).norm() < 1e-6 || (deg == 180.0 && (a + axis).norm() < 1e-6), "{deg}: {a}");
            }
        }
    }

    /// What `select` must agree with: the value at rank `k` of a sorted copy.
    fn kth_by_sort(v: &[f64], k: usize) -> u64 {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        s[k].to_bits()
    }

    #[test]
    fn sort_and_select_agree_with_core() {
        // Ties, signed zeros, NaNs, sorted and reversed runs, an organ pipe,
        // lengths 0 to 300; every rank, with the normal round budget and with
        // none or one round (so that the sorting fallback is taken too).
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let specials = [0.0, -0.0, 1.0, -1.0, f64::NAN, -f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e-300];
        for len in (0..40).chain([64, 100, 257, 300]) {
            for shape in 0..6 {
                let v: Vec<f64> = (0..len)
                    .map(|i| match shape {
                        0 => (next() % 1000) as f64 / 7.0 - 50.0,
                        1 => (next() % 3) as f64,
                        2 => specials[(next() % specials.len() as u64) as usize],
                        3 => i as f64,
                        4 => -(i as f64),
                        _ => (i.min(len - i)) as f64,
                    })
                    .collect();
                let mut sorted = v.clone();
                sort_by_less(&mut sorted, |a, b| a.total_cmp(b).is_lt());
                let mut want = v.clone();
                want.sort_by(f64::total_cmp);
                assert_eq!(sorted.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), want.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), "sort, len {len} shape {shape}");
                for k in 0..len {
                    for rounds in [0, 1, 64] {
                        let mut w = v.clone();
                        let got = select(&mut w, k, rounds).expect("in range");
                        assert_eq!(got.to_bits(), kth_by_sort(&v, k), "select len {len} shape {shape} k {k} rounds {rounds}");
                        let mut a = w.clone();
                        let mut b = v.clone();
                        a.sort_by(f64::total_cmp);
                        b.sort_by(f64::total_cmp);
                        assert_eq!(a.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), b.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), "select keeps the values");
                    }
                }
                assert_eq!(nth_smallest(&mut v.clone(), len), None);
            }
        }
    }

    #[test]
    fn sort_by_less_sorts_keys() {
        let mut v: Vec<(i32, i32, i32)> = (0..200).map(|i| ((i * 37) % 11 - 5, (i * 13) % 7, i)).collect();
        let mut want = v.clone();
        want.sort();
        sort_by_less(&mut v, |a, b| a < b);
        assert_eq!(v, want);
    }

    #[test]
    fn orthogonality_error_zero_for_rotation() {
        let r = axis_angle(&Vector3::new(1.0, 2.0, 3.0), 0.7);
        assert!(orthogonality_error(&r) < 1e-14);
        assert!(orthogonality_error(&(r * 1.1)) > 0.3);
    }
}

//! One sort and one selection for every list in the crate: heapsort
//! ([`sort_by_less`]) and quickselect ([`nth_smallest`]). It imports nothing
//! of the crate, so that the parser, the maps and the solvers can all use it.
//!
//! Written here rather than taken from core: each distinct `sort_by` closure
//! is its own copy of core's sort in the wasm (35 KiB for the eleven call
//! sites before these helpers), and core's sort and selection alone were
//! 17 KiB of the module, where these two are under 1 KiB.
//!
//! May import: nothing of the crate.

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

#[cfg(test)]
mod tests {
    use super::*;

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

}

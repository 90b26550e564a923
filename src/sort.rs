//! Stable sorting through one copy of the standard library's sort.
//!
//! `slice::sort_by` is generic over the element type and the comparison, so
//! every call site with its own closure is a copy of the whole driftsort in
//! the wasm module (2–5 kB each). [`sort_by`] sorts the indices `0..n` with a
//! `dyn` comparison instead and then moves the elements into that order: one
//! copy of the sort serves every caller. The order is `slice::sort_by`'s:
//! both sorts are stable, so equal elements keep their relative order.
//!
//! May import: nothing of the crate.

use std::cmp::Ordering;

/// Sorts `v` stably by `cmp`, as `v.sort_by(cmp)` does.
pub(crate) fn sort_by<T>(v: &mut Vec<T>, cmp: &dyn Fn(&T, &T) -> Ordering) {
    let order = stable_order(v.len(), &|a, b| cmp(&v[a], &v[b]));
    let mut slots: Vec<Option<T>> = std::mem::take(v).into_iter().map(Some).collect();
    // `order` is a permutation of 0..n: each slot is taken exactly once.
    *v = order.iter().filter_map(|&i| slots[i].take()).collect();
}

/// The indices `0..n` sorted stably by `cmp` (the one instantiation).
fn stable_order(n: usize, cmp: &dyn Fn(usize, usize) -> Ordering) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| cmp(a, b));
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sorts_as_the_standard_stable_sort() {
        // Pairs with repeated keys: stability decides the order of the second fields.
        let mut seed = 12345u64;
        let v: Vec<(u8, u32)> = (0..500)
            .map(|i| {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((seed >> 59) as u8, i)
            })
            .collect();
        let mut ours = v.clone();
        sort_by(&mut ours, &|a, b| a.0.cmp(&b.0));
        let mut std = v;
        std.sort_by_key(|a| a.0);
        assert_eq!(ours, std);
        let mut empty: Vec<f64> = Vec::new();
        sort_by(&mut empty, &|a, b| a.total_cmp(b));
        assert!(empty.is_empty());
    }
}

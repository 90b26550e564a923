//! Cutting a byte stream at given points, for the tests that feed the same
//! bytes whole and in pieces and expect the same result. It imports nothing,
//! so the library's unit tests include this same file (src/protocol/tests.rs
//! names it by `#[path]`): the unit tests and the integration tests cut
//! streams by one rule.

/// `bytes` cut at `points` (each taken modulo `bytes.len() + 1`, then
/// sorted): `points.len() + 1` chunks, empty ones included, that joined
/// are `bytes` again.
pub fn split_at_points<'a>(bytes: &'a [u8], points: &[usize]) -> Vec<&'a [u8]> {
    let mut cuts: Vec<usize> = points.iter().map(|p| p % (bytes.len() + 1)).collect();
    cuts.sort_unstable();
    let mut out = Vec::with_capacity(cuts.len() + 1);
    let mut prev = 0;
    for c in cuts {
        out.push(&bytes[prev..c]);
        prev = c;
    }
    out.push(&bytes[prev..]);
    out
}

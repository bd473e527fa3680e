//! Deterministic parallel reductions.
//!
//! A floating-point sum depends on its order. rayon splits work by thread count, so its `sum` can
//! differ in the last bits between 1 and 2 threads. Here the split is fixed: blocks of `BLOCK`
//! items are summed in parallel, each sequentially, and the block totals are then added in order.

use rayon::prelude::*;

/// Items per block: large enough to amortise scheduling, small enough to balance two cores.
pub const BLOCK: usize = 2048;

/// Sums `K` quantities over `items`, deterministically. `scratch` keeps its capacity between
/// calls, so a step does not allocate.
pub fn block_sum<T: Sync, const K: usize>(
    items: &[T],
    scratch: &mut Vec<[f64; K]>,
    map: impl Fn(usize, &T) -> [f64; K] + Sync,
) -> [f64; K] {
    let n_blocks = items.len().div_ceil(BLOCK);
    scratch.clear();
    scratch.resize(n_blocks, [0.0; K]);
    scratch.par_iter_mut().enumerate().for_each(|(b, acc)| {
        let lo = b * BLOCK;
        let hi = (lo + BLOCK).min(items.len());
        for (i, item) in items[lo..hi].iter().enumerate() {
            let v = map(lo + i, item);
            for k in 0..K {
                acc[k] += v[k];
            }
        }
    });
    let mut total = [0.0; K];
    for acc in scratch.iter() {
        for k in 0..K {
            total[k] += acc[k];
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_bits_for_one_and_two_threads() {
        let xs: Vec<f64> = (0..100_000).map(|i| ((i as f64) * 0.37).sin() * 1e-3 + 1.0 / (i as f64 + 1.0)).collect();
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| block_sum(&xs, &mut Vec::new(), |_, &x| [x, x * x]))
        };
        let (a, b) = (run(1), run(2));
        assert_eq!(a[0].to_bits(), b[0].to_bits());
        assert_eq!(a[1].to_bits(), b[1].to_bits());
        let naive: f64 = xs.iter().sum();
        // Different summation orders of 1e5 terms of size ≤ 1 agree to ~1e5·ε·|sum|.
        assert!((a[0] - naive).abs() < 1e-9 * naive.abs());
    }
}

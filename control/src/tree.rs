//! Balanced-tree sums over fixed-size arrays, for the per-sample kernels.
//!
//! The compiler keeps floating-point additions in the order they are written, so a
//! plain loop sums `M` terms in `M − 1` dependent adds. These sum them in
//! `⌈log2 M⌉` levels, on SIMD lanes. The result differs from a running sum by
//! rounding only.

/// `Σ p_i` as a balanced tree.
///
/// Each level adds the upper part to the lower part, split at an even index, so the
/// adds pair whole two-lane registers (SSE2); the last pair is added across lanes.
#[inline(always)]
pub(crate) fn tree_sum<const M: usize>(mut p: [f64; M]) -> f64 {
    let mut len = M;
    while len > 2 {
        let upper = 2 * len.div_ceil(2).div_ceil(2);
        for i in 0..len - upper {
            p[i] += p[i + upper];
        }
        len = upper;
    }
    match len {
        0 => 0.0,
        1 => p[0],
        _ => p[0] + p[1],
    }
}

/// `Σ a_i b_i` as a balanced tree.
#[inline(always)]
pub(crate) fn tree_dot<const M: usize>(a: &[f64; M], b: &[f64; M]) -> f64 {
    let mut p = [0.0; M];
    for i in 0..M {
        p[i] = a[i] * b[i];
    }
    tree_sum(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_every_term_once() {
        fn check<const M: usize>() {
            let p: [f64; M] = std::array::from_fn(|i| (1u64 << i) as f64);
            assert_eq!(tree_sum(p), ((1u64 << M) - 1) as f64, "M = {M}");
        }
        check::<1>();
        check::<2>();
        check::<3>();
        check::<4>();
        check::<5>();
        check::<6>();
        check::<7>();
        check::<8>();
        check::<12>();
        check::<16>();
        assert_eq!(tree_sum::<0>([]), 0.0);
    }
}

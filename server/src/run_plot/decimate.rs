//! Decimation for plots: which samples of a long record to draw so that the picture at
//! a given pixel size looks as if every sample had been drawn.
//!
//! - [`min_max_columns`], for a signal against time: per pixel column, the sample with
//!   the smallest and the one with the largest value. A line through them in time order
//!   covers every row the full signal covers in that column, so spikes stay visible.
//! - [`path`], for a curve in the plane traced over time (a hysteresis loop): the
//!   samples in time order, dropping those that move less than a pixel from the last
//!   one kept, then, if more than a budget remain, a uniform stride over those. The
//!   order is kept, so the loop's branches stay separate (binning by the x value would
//!   mix the ascending and descending branches into one envelope); the first stage is
//!   lossless at pixel resolution, the second spreads the budget evenly along the path
//!   length rather than over time, and it does not lock onto a periodic excitation the
//!   way a stride in time can.

/// Indices of the samples to draw of `values` (one sample per time step) on a plot
/// `columns` pixels wide: the samples are split into `columns` equal runs of
/// consecutive indices, run `c` holding the indices `i` with `i * columns / values.len()
/// == c`, and of each run the first smallest and the first largest finite value are
/// kept, in index order (one index when they coincide). Non-finite values are skipped.
///
/// Returns at most `2 * columns` indices, strictly increasing.
pub fn min_max_columns(values: &[f64], columns: usize) -> Vec<usize> {
    let n = values.len();
    let mut kept = Vec::with_capacity(2 * columns.min(n));
    if columns == 0 || n == 0 {
        return kept;
    }
    // Run c starts at ceil(c * n / columns): exactly the i with floor(i * columns / n) == c.
    let start = |c: usize| ((c as u128 * n as u128).div_ceil(columns as u128)) as usize;
    let mut lo = start(0);
    for c in 0..columns {
        let hi = start(c + 1);
        let mut min: Option<(usize, f64)> = None;
        let mut max: Option<(usize, f64)> = None;
        for (i, &v) in values[lo..hi].iter().enumerate() {
            if !v.is_finite() {
                continue;
            }
            if min.is_none_or(|(_, m)| v < m) {
                min = Some((lo + i, v));
            }
            if max.is_none_or(|(_, m)| v > m) {
                max = Some((lo + i, v));
            }
        }
        if let (Some((i_min, _)), Some((i_max, _))) = (min, max) {
            kept.push(i_min.min(i_max));
            if i_min != i_max {
                kept.push(i_min.max(i_max));
            }
        }
        lo = hi;
    }
    kept
}

/// [`min_max_columns`] for values that are a subset of a longer record: `ticks[j]` is
/// the sample number of `values[j]` (increasing) in a record of `total` samples, and
/// value `j` falls in column `ticks[j] * columns / total`. Of each column the first
/// smallest and largest finite value are kept, in order.
pub fn min_max_columns_at(ticks: &[u64], total: u64, values: &[f64], columns: usize) -> Vec<usize> {
    let mut kept = Vec::new();
    if columns == 0 || total == 0 {
        return kept;
    }
    let column = |j: usize| (u128::from(ticks[j]) * columns as u128 / u128::from(total)) as usize;
    let n = ticks.len().min(values.len());
    let mut j = 0;
    while j < n {
        let c = column(j);
        let mut min: Option<(usize, f64)> = None;
        let mut max: Option<(usize, f64)> = None;
        while j < n && column(j) == c {
            let v = values[j];
            if v.is_finite() {
                if min.is_none_or(|(_, m)| v < m) {
                    min = Some((j, v));
                }
                if max.is_none_or(|(_, m)| v > m) {
                    max = Some((j, v));
                }
            }
            j += 1;
        }
        if let (Some((a, _)), Some((b, _))) = (min, max) {
            kept.push(a.min(b));
            if a != b {
                kept.push(a.max(b));
            }
        }
    }
    kept
}

/// A move of at least this many pixels between two kept points of a path is a jump
/// (a spike, a step) that thinning keeps.
const JUMP_PX: f64 = 3.0;

/// Indices of the samples to draw of the planar path `(x[i], y[i])`, drawn with
/// `px_per_x` and `px_per_y` pixels per data unit.
///
/// First the lossless part: the first finite point, then each finite point at least one
/// pixel away (in x or y) from the last one kept, and the last finite point. If more
/// than `max_points` remain, they are thinned: the largest jumps between kept points
/// (up to `max_points / 8` of them, each at least 3 px, with the point before each) stay,
/// so a spike survives, and a uniform stride over the rest fills the remaining budget.
///
/// Points with a non-finite coordinate are skipped; `x` and `y` are read up to the
/// shorter length. Returns strictly increasing indices, at most `max_points` of them
/// for `max_points >= 8`.
pub fn path(x: &[f64], y: &[f64], px_per_x: f64, px_per_y: f64, max_points: usize) -> Vec<usize> {
    let n = x.len().min(y.len());
    let mut kept: Vec<usize> = Vec::new();
    // The move to each kept point from the one before, px (Chebyshev distance).
    let mut steps: Vec<f64> = Vec::new();
    let mut last_finite = None;
    let mut anchor = (f64::NAN, f64::NAN);
    for i in 0..n {
        let (px, py) = (x[i] * px_per_x, y[i] * px_per_y);
        if !(px.is_finite() && py.is_finite()) {
            continue;
        }
        last_finite = Some((i, px, py));
        let step = (px - anchor.0).abs().max((py - anchor.1).abs());
        if kept.is_empty() || step >= 1.0 {
            kept.push(i);
            steps.push(if kept.len() == 1 { 0.0 } else { step });
            anchor = (px, py);
        }
    }
    if let Some((last, px, py)) = last_finite
        && kept.last() != Some(&last)
    {
        kept.push(last);
        steps.push((px - anchor.0).abs().max((py - anchor.1).abs()));
    }
    let m = kept.len();
    if m <= max_points {
        return kept;
    }
    if max_points < 2 {
        kept.truncate(max_points);
        return kept;
    }
    let mut keep = vec![false; m];
    keep[0] = true;
    keep[m - 1] = true;
    let jumps = max_points / 8;
    if jumps > 0 {
        // Steps above the (jumps + 1)-th largest: at most `jumps` of them.
        let mut sorted = steps.clone();
        let (_, &mut threshold, _) = sorted.select_nth_unstable_by(m - 1 - jumps, f64::total_cmp);
        let threshold = threshold.max(JUMP_PX);
        for j in 1..m {
            if steps[j] > threshold {
                keep[j] = true;
                keep[j - 1] = true;
            }
        }
    }
    let marked = keep.iter().filter(|&&k| k).count();
    let stride = m.div_ceil(max_points.saturating_sub(marked).max(1));
    for j in (0..m).step_by(stride) {
        keep[j] = true;
    }
    kept.into_iter()
        .zip(keep)
        .filter_map(|(i, k)| k.then_some(i))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The same selection, written the obvious way: the column of each index by
    /// integer division, the extremes of each column by a scan over all indices.
    fn brute_force(values: &[f64], columns: usize) -> Vec<usize> {
        let n = values.len();
        let mut min: Vec<Option<usize>> = vec![None; columns];
        let mut max: Vec<Option<usize>> = vec![None; columns];
        for (i, &v) in values.iter().enumerate() {
            if !v.is_finite() {
                continue;
            }
            let c = i * columns / n;
            if min[c].is_none_or(|j| v < values[j]) {
                min[c] = Some(i);
            }
            if max[c].is_none_or(|j| v > values[j]) {
                max[c] = Some(i);
            }
        }
        let mut kept: Vec<usize> = min.into_iter().chain(max).flatten().collect();
        kept.sort_unstable();
        kept.dedup();
        kept
    }

    #[test]
    fn min_max_columns_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for &(n, columns) in &[
            (1, 1),
            (5, 3),
            (3, 5),
            (100, 7),
            (1000, 640),
            (1001, 640),
            (1279, 640),
            (1280, 640),
            (10_007, 333),
            (100_000, 1900),
        ] {
            let values: Vec<f64> = (0..n)
                .map(|i| {
                    let r: f64 = rng.random();
                    // Ties (a coarse grid), spikes and the odd NaN.
                    match i % 97 {
                        13 => f64::NAN,
                        41 => 50.0 * (r - 0.5),
                        _ => (4.0 * (i as f64 * 0.01).sin() + r).round(),
                    }
                })
                .collect();
            let got = min_max_columns(&values, columns);
            assert_eq!(
                got,
                brute_force(&values, columns),
                "n = {n}, columns = {columns}"
            );
            // Every sample given with its number: the same columns, the same picks.
            let ticks: Vec<u64> = (0..n as u64).collect();
            assert_eq!(
                min_max_columns_at(&ticks, n as u64, &values, columns),
                got,
                "n = {n}, columns = {columns}, with ticks"
            );
            assert!(got.len() <= 2 * columns);
            assert!(got.windows(2).all(|w| w[0] < w[1]));
        }
    }

    #[test]
    fn min_max_columns_keeps_a_lone_spike_and_skips_non_finite() {
        let mut v = vec![0.0; 1_000_000];
        v[123_457] = 9.0;
        v[900_000] = f64::INFINITY;
        let kept = min_max_columns(&v, 800);
        assert!(kept.contains(&123_457));
        assert!(!kept.contains(&900_000));
        assert!(kept.len() <= 1600);
        assert!(min_max_columns(&[f64::NAN; 10], 4).is_empty());
        assert!(min_max_columns(&[], 4).is_empty());
        assert!(min_max_columns(&[1.0], 0).is_empty());
    }

    #[test]
    fn path_drops_sub_pixel_moves_and_keeps_order() {
        // 10 turns of a circle of radius 100 px, 100 k samples: about 630 px per turn.
        let n = 100_000;
        let (x, y): (Vec<f64>, Vec<f64>) = (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * 10.0 * std::f64::consts::TAU;
                (a.cos(), a.sin())
            })
            .unzip();
        let kept = path(&x, &y, 100.0, 100.0, 20_000);
        assert!(kept.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(kept[0], 0);
        assert_eq!(*kept.last().unwrap(), n - 1);
        // Between ~1 px (diagonal moves) and ~1.4 px apart along 6283 px of path.
        assert!((4000..=6400).contains(&kept.len()), "{}", kept.len());
        // Consecutive kept points never jump more than a couple of pixels.
        for w in kept.windows(2) {
            let d = ((x[w[1]] - x[w[0]]).powi(2) + (y[w[1]] - y[w[0]]).powi(2)).sqrt() * 100.0;
            assert!(d < 2.5, "{d}");
        }
        // A tight budget strides over what is left, still ending at the last point.
        let few = path(&x, &y, 100.0, 100.0, 500);
        assert!((400..=500).contains(&few.len()), "{}", few.len());
        assert_eq!(*few.last().unwrap(), n - 1);
    }

    #[test]
    fn thinning_keeps_the_spikes_of_a_noisy_loop() {
        // 20 noisy turns (noise of a few pixels, so nearly every sample moves a pixel)
        // with three one-sample spikes; the budget forces thinning.
        let n = 200_000;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (x, mut y): (Vec<f64>, Vec<f64>) = (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * 20.0 * std::f64::consts::TAU;
                let noise: f64 = rng.random::<f64>() - 0.5;
                (a.cos(), a.sin() + 0.04 * noise)
            })
            .unzip();
        let spikes = [31_000, 99_999, 150_001];
        for &i in &spikes {
            y[i] += 0.8;
        }
        let stage1 = path(&x, &y, 100.0, 100.0, usize::MAX);
        assert!(stage1.len() > 50_000, "{}", stage1.len());
        let kept = path(&x, &y, 100.0, 100.0, 20_000);
        assert!(
            kept.len() <= 20_000 && kept.len() > 15_000,
            "{}",
            kept.len()
        );
        assert!(kept.windows(2).all(|w| w[0] < w[1]));
        for i in spikes {
            assert!(kept.contains(&i), "spike {i} dropped");
        }
    }

    #[test]
    fn path_keeps_a_spike_and_skips_non_finite() {
        let mut x = vec![0.5; 1000];
        let mut y = vec![0.5; 1000];
        y[500] = 3.0;
        x[700] = f64::NAN;
        let kept = path(&x, &y, 100.0, 100.0, 20_000);
        assert_eq!(kept, vec![0, 500, 501, 999]);
    }
}

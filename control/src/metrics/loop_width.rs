//! Hysteresis loop width: how far a record's rising and falling branches stand apart.

/// Loop width `h/H` of 001 §3.2 (Fig. 10) for one cycle of an `(x, y)` record whose `x`
/// rises then falls: the largest vertical gap between the two branches, % of y's range.
///
/// Only abscissae both branches cover count; with no such abscissa, or a flat `y`,
/// the width is 0. Samples beyond the shorter of `x` and `y` are ignored.
///
/// Each branch is interpolated linearly at the same 200 abscissae, so the gap is not
/// biased by the slope of the branch within a bin.
pub fn loop_width_pct(x: &[f64], y: &[f64]) -> f64 {
    let mut up: Vec<(f64, f64)> = Vec::new();
    let mut down: Vec<(f64, f64)> = Vec::new();
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    for k in 1..n {
        if x[k] > x[k - 1] {
            up.push((x[k], y[k]));
        } else if x[k] < x[k - 1] {
            down.push((x[k], y[k]));
        }
    }
    down.reverse();
    let at = |branch: &[(f64, f64)], xq: f64| -> Option<f64> {
        let i = branch.partition_point(|p| p.0 < xq);
        if i == 0 || i == branch.len() {
            return None;
        }
        let ((x0, y0), (x1, y1)) = (branch[i - 1], branch[i]);
        Some(y0 + (y1 - y0) * (xq - x0) / (x1 - x0))
    };
    let lo = up
        .first()
        .map_or(0.0, |p| p.0)
        .max(down.first().map_or(0.0, |p| p.0));
    let hi = up
        .last()
        .map_or(0.0, |p| p.0)
        .min(down.last().map_or(0.0, |p| p.0));
    let (y_lo, y_hi) = y
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    const POINTS: usize = 200;
    let width = (0..=POINTS)
        .filter_map(|i| {
            let xq = lo + (hi - lo) * i as f64 / POINTS as f64;
            Some((at(&up, xq)? - at(&down, xq)?).abs())
        })
        .fold(0.0, f64::max);
    if y_hi - y_lo > 0.0 {
        100.0 * width / (y_hi - y_lo)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::loop_width_pct;

    #[test]
    fn loop_width_of_a_parallelogram() {
        // Rising branch y = x, falling branch y = x + 0.2 over x in [0, 1]: h = 0.2
        // and H = max y - min y = (1 - 1/n) + 0.2.
        let n = 500;
        let mut x = Vec::new();
        let mut y = Vec::new();
        for k in 0..=n {
            let v = k as f64 / n as f64;
            x.push(v);
            y.push(v);
        }
        for k in (0..n).rev() {
            let v = k as f64 / n as f64;
            x.push(v);
            y.push(v + 0.2);
        }
        let w = loop_width_pct(&x, &y);
        let h_range = 1.0 - 1.0 / n as f64 + 0.2;
        assert!((w - 100.0 * 0.2 / h_range).abs() < 1e-9, "{w}");
    }
}

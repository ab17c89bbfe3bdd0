//! One-dimensional searches for the candidates' nonlinear parameters: golden section
//! on a bracket, a log-spaced grid refined by golden section, and a lightly damped
//! mode's frequency and damping.

/// The minimiser of a unimodal `f` on `[a, b]` after `iterations` golden-section steps.
pub(crate) fn golden(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, iterations: usize) -> f64 {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..iterations {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

/// Minimises `cost(x)` for `x = lo·(hi/lo)^(i/(n−1))`: a log grid of `n` points, then
/// golden section between the best point's neighbours. Returns `x`; a minimum at the
/// grid's end stays at that end (so the bound check sees it).
pub(crate) fn log_search(
    cost: impl Fn(f64) -> f64,
    lo: f64,
    hi: f64,
    n: usize,
    refine: usize,
) -> Option<f64> {
    let step = (hi / lo).powf(1.0 / (n - 1) as f64);
    let grid: Vec<(f64, f64)> = (0..n)
        .map(|i| lo * step.powi(i as i32))
        .map(|x| (cost(x), x))
        .collect();
    let (i, &(c, best)) = grid
        .iter()
        .enumerate()
        .filter(|(_, (c, _))| c.is_finite())
        .min_by(|a, b| a.1.0.total_cmp(&b.1.0))?;
    let (a, b) = ((best / step).max(lo).ln(), (best * step).min(hi).ln());
    let x = golden(|l| cost(l.exp()), a, b, refine).exp();
    // Golden section never reaches the bracket's ends: keep the grid's end point when
    // it is at least as good, so an edge minimum reads as one.
    let at_end = i == 0 || i == n - 1;
    if at_end && cost(x) >= c {
        Some(best)
    } else {
        Some(x)
    }
}

/// Where [`mode_search`] looks for a lightly damped mode.
pub(crate) struct ModeGrid {
    /// Lowest and highest frequency of the grid, Hz.
    pub f_lo: f64,
    pub f_hi: f64,
    /// The refined frequency stays below this, Hz.
    pub f_cap: f64,
    /// Grid intervals between `f_lo` and `f_hi` (log-spaced).
    pub steps: usize,
    /// Dampings tried at each grid frequency.
    pub zetas: &'static [f64],
    /// The damping is refined within this factor of the grid's.
    pub zeta_span: f64,
    /// Golden-section steps of each refinement.
    pub iterations: usize,
}

/// Minimises `cost(freq_hz, zeta)`: the grid of `g`, then the frequency by golden
/// section between the best point's neighbours at its damping, then the damping
/// within `zeta_span` (at most 0.9) at the found frequency.
pub(crate) fn mode_search(cost: impl Fn(f64, f64) -> f64, g: &ModeGrid) -> Option<(f64, f64)> {
    let ratio = g.f_hi / g.f_lo;
    let (_, f0, z0) = (0..=g.steps)
        .flat_map(|i| {
            let f = g.f_lo * ratio.powf(i as f64 / g.steps as f64);
            g.zetas.iter().map(move |&z| (f, z))
        })
        .map(|(f, z)| (cost(f, z), f, z))
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    let step = ratio.powf(1.0 / g.steps as f64);
    let freq_hz = golden(
        |l| cost(l.exp(), z0),
        (f0 / step).ln(),
        (f0 * step).min(g.f_cap).ln(),
        g.iterations,
    )
    .exp();
    let zeta = golden(
        |l| cost(freq_hz, l.exp()),
        (z0 / g.zeta_span).ln(),
        (z0 * g.zeta_span).min(0.9).ln(),
        g.iterations,
    )
    .exp();
    Some((freq_hz, zeta))
}

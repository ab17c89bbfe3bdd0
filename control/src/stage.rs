//! The simulated stage: a [`Model`] with all its extensions, run one sample at a time.
//!
//! [`SimulatedStage`] is the "true stage" of simulations and of the emulator: the
//! model's hysteresis and dynamics plus every extension of its file, in the order of
//! `docs/model-format.md`:
//!
//! ```text
//! u → saturation → slew limit → v → hysteresis (widened by the rate, plus the
//!     asymmetry polynomial) → w → input delay → w_d
//! w_d → [dynamics + Σ modes + Σ creep terms] → y_lin     (parallel branches, one sum)
//! y_lin += Σ cross-coupling paths from the other inputs (0 unless given)
//! y = S_sensor(gain · y_lin) + offset + drift(k) + noise(k)
//! ```
//!
//! Every state starts at zero, or, with `initial_hysteresis_state`, at the steady state
//! of a long rest at `rest_v` (play operators at `rest_v`, linear states at their
//! steady state for the hysteresis output at rest); [`Plant::reset`] returns there.
//!
//! It has two views of one recursion. As a [`Plant`] it follows the closed loop's
//! timing: [`Plant::measure`] reads `y(k)` with `C x(k) + D w_d(k−1)`, before the new
//! command, and [`Plant::apply`] advances one sample; that part of the reading is
//! formed while the state advances (`C A x(k) + (C B + D) w_d(k)`, as
//! [`crate::scenario::HammersteinPlant`] does), so it gives that plant's bits. [`SimulatedStage::respond`] is
//! the model's own convention, `y(k)` with `C x(k) + D w_d(k)` (what
//! [`Model::simulate`] returns); it advances the state exactly as `apply` does. With
//! `D = 0` both views give the same bits. Everything is allocated in
//! [`SimulatedStage::new`]; `apply`, `measure`, `respond` and `reset` never allocate.
//!
//! ```
//! use control::model::Model;
//! use control::scenario::Plant;
//! use control::stage::SimulatedStage;
//! let m = Model::from_json(r#"{"format": "piezolab.model/1", "sample_rate_hz": 1000.0,
//!   "input": {"unit": "V", "min": 0.0, "max": 10.0}, "output": {"unit": "um"},
//!   "dynamics": {"kind": "discrete_state_space", "a": [[0.5]], "b": [0.5], "c": [1.0], "d": 0.0},
//!   "extensions": [{"kind": "output_offset", "value": 0.25}]}"#).unwrap();
//! let mut stage = SimulatedStage::new(&m);
//! assert_eq!(stage.measure(), 0.25); // y(0): the offset alone
//! stage.apply(2.0);
//! assert_eq!(stage.measure(), 0.5 * 2.0 + 0.25);
//! ```

mod chain;
mod frequency;
mod front;

pub use chain::{
    creep_lags, linear_chain_ss, linear_chain_ss_without_delay, linear_chain_ss_without_modes,
    linear_chain_ss_without_modes_or_creep,
};
pub use frequency::linear_chain_response;
pub use front::{Amplifier, Shapes};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::hysteresis::PlayBank;
use crate::linear::{ContinuousSs, DiscreteSs, PaddedSs, SsState, c2d_zoh};
use crate::model::{
    ExtensionSpec, HysteresisModel, LogCreep, Model, Resonance, Shape, StructuralMode,
};
use crate::scenario::Plant;

/// The linear part's state: fixed-size and unrolled up to order 8, general above.
///
/// Kept inline rather than boxed so that a sample does not chase a pointer.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
enum Linear {
    Padded(PaddedSs),
    General(SsState),
}

/// One extra mode, ZOH-discretised: `x(k+1) = A x(k) + B w_d(k)`, output `C x(k)`.
#[derive(Debug, Clone)]
pub(crate) struct Mode {
    a: [[f64; 2]; 2],
    b: [f64; 2],
    c: [f64; 2],
    x: [f64; 2],
    /// `x` at sample 0 (zero, or the steady state of a rest before it).
    x0: [f64; 2],
}

/// The ZOH discretisation `(A, B, C)` of `gain·ω²/(s² + 2ζω s + ω²)` at `ts_s`, or
/// `None` if it is not finite (a gain or rate so large that `A·T_s` overflows).
///
/// The realisation `x1' = ω x2`, `x2' = −ω x1 − 2ζω x2 + gain·ω w`, `y = x1` keeps
/// every entry of `A·T_s` near `ω T_s`, so the matrix exponential is well scaled.
pub(crate) fn mode_zoh(r: &Resonance, ts_s: f64) -> Option<Mode> {
    let w = 2.0 * std::f64::consts::PI * r.freq_hz;
    let a = nalgebra::DMatrix::from_row_slice(2, 2, &[0.0, w, -w, -2.0 * r.zeta * w]);
    let b = nalgebra::DVector::from_column_slice(&[0.0, r.gain * w]);
    let c = nalgebra::DVector::from_column_slice(&[1.0, 0.0]);
    let cont = ContinuousSs::new(a, b, c, 0.0).ok()?;
    let d = c2d_zoh(&cont, ts_s).ok()?;
    let (ad, bd, cd) = (d.a_flat(), d.b_flat(), d.c_flat());
    Some(Mode {
        a: [[ad[0], ad[1]], [ad[2], ad[3]]],
        b: [bd[0], bd[1]],
        c: [cd[0], cd[1]],
        x: [0.0; 2],
        x0: [0.0; 2],
    })
}

/// The response, from the zero state, of one parallel branch of the linear part to
/// its input `w` (the linear part's input [`SimulatedStage::linear_input`]), exactly
/// as the stage computes the branch: an `unmodeled_resonance` mode, a `creep` term or
/// a `log_creep` bank (before `gain_error`). `None` for any other extension or one
/// that does not discretise at `ts_s`. The mismatch finder fits branches with it
/// without running the whole stage for each trial.
pub fn parallel_branch_response(ext: &ExtensionSpec, ts_s: f64, w: &[f64]) -> Option<Vec<f64>> {
    let lags = |terms: &[(f64, f64)]| {
        let mut out = vec![0.0; w.len()];
        for &(tau_s, gain) in terms {
            let a = (-ts_s / tau_s).exp();
            let mut s = 0.0;
            for (o, &wk) in out.iter_mut().zip(w) {
                *o += gain * s;
                s = a * s + (1.0 - a) * wk;
            }
        }
        out
    };
    match ext {
        &ExtensionSpec::UnmodeledResonance {
            freq_hz,
            zeta,
            gain,
        } => {
            let mut m = mode_zoh(
                &Resonance {
                    freq_hz,
                    zeta,
                    gain,
                },
                ts_s,
            )?;
            Some(
                w.iter()
                    .map(|&wk| {
                        let y = m.output();
                        m.advance(wk);
                        y
                    })
                    .collect(),
            )
        }
        &ExtensionSpec::Creep { tau_s, gain } => Some(lags(&[(tau_s, gain)])),
        ExtensionSpec::LogCreep {
            tau_min_s,
            tau_max_s,
            gains,
        } => {
            let bank = LogCreep {
                tau_min_s: *tau_min_s,
                tau_max_s: *tau_max_s,
                gains: gains.clone(),
            };
            let terms: Vec<(f64, f64)> = bank.terms().iter().map(|t| (t.tau_s, t.gain)).collect();
            Some(lags(&terms))
        }
        _ => None,
    }
}

/// The linear part's output `y_lin` (dynamics and every parallel branch, before
/// `gain_error`) for its input `w` (the linear part's input, structural modes
/// applied), from the zero state. With [`SimulatedStage::linear_input`] it lets the
/// mismatch finder try a change that acts on `w` alone (a delay, a structural mode)
/// with a filter pass instead of a run of the whole stage.
pub fn linear_part_response(model: &Model, w: &[f64]) -> Vec<f64> {
    let ts_s = 1.0 / model.sample_rate_hz();
    let x = model.extensions();
    let mut y = model.dynamics().dlsim(w);
    let branches = x
        .resonances
        .iter()
        .map(|r| ExtensionSpec::UnmodeledResonance {
            freq_hz: r.freq_hz,
            zeta: r.zeta,
            gain: r.gain,
        })
        .chain(x.creep.iter().map(|c| ExtensionSpec::Creep {
            tau_s: c.tau_s,
            gain: c.gain,
        }))
        .chain(x.log_creep.iter().map(|l| ExtensionSpec::LogCreep {
            tau_min_s: l.tau_min_s,
            tau_max_s: l.tau_max_s,
            gains: l.gains.clone(),
        }));
    for b in branches {
        if let Some(r) = parallel_branch_response(&b, ts_s, w) {
            y.iter_mut().zip(r).for_each(|(a, b)| *a += b);
        }
    }
    y
}

/// The output of the structural mode `ext` (`M(s)`, unit DC gain) for the input `w`,
/// from the zero state, as the stage applies it; `None` for another extension.
pub fn structural_mode_response(ext: &ExtensionSpec, ts_s: f64, w: &[f64]) -> Option<Vec<f64>> {
    let &ExtensionSpec::StructuralMode {
        freq_hz,
        zeta,
        zero_freq_hz,
        zero_zeta,
    } = ext
    else {
        return None;
    };
    let mut m = structural_zoh(
        &StructuralMode {
            freq_hz,
            zeta,
            zero_freq_hz,
            zero_zeta,
        },
        ts_s,
    )?;
    Some(w.iter().map(|&wk| m.step(wk)).collect())
}

/// One structural mode in series, ZOH-discretised: `x(k+1) = A x(k) + B m(k)`, output
/// `C x(k) + D m(k)`.
#[derive(Debug, Clone)]
pub(crate) struct Series {
    a: [[f64; 2]; 2],
    b: [f64; 2],
    c: [f64; 2],
    d: f64,
    x: [f64; 2],
    /// `x` at sample 0.
    x0: [f64; 2],
}

/// The ZOH discretisation of a structural mode at `ts_s`, or `None` if it is not finite.
///
/// `M(s) = 1 + (c2 s² + c1 s)/D(s) = (1 + c2) + ((c1 − 2ζω c2) s − c2 ω²)/D(s)`, realised
/// on the states of [`mode_zoh`] (`x1' = ω x2`, `x2' = −ω x1 − 2ζω x2 + ω m`, so
/// `X1 = ω²/D·M`, `X2 = ω s/D·M`): `y = −c2 x1 + (c1/ω − 2ζ c2) x2 + (1 + c2) m`.
pub(crate) fn structural_zoh(m: &StructuralMode, ts_s: f64) -> Option<Series> {
    let w = 2.0 * std::f64::consts::PI * m.freq_hz;
    let (c1, c2) = m.coefficients();
    let a = nalgebra::DMatrix::from_row_slice(2, 2, &[0.0, w, -w, -2.0 * m.zeta * w]);
    let b = nalgebra::DVector::from_column_slice(&[0.0, w]);
    let c = nalgebra::DVector::from_column_slice(&[-c2, c1 / w - 2.0 * m.zeta * c2]);
    let cont = ContinuousSs::new(a, b, c, 1.0 + c2).ok()?;
    let d = c2d_zoh(&cont, ts_s).ok()?;
    let (ad, bd, cd) = (d.a_flat(), d.b_flat(), d.c_flat());
    Some(Series {
        a: [[ad[0], ad[1]], [ad[2], ad[3]]],
        b: [bd[0], bd[1]],
        c: [cd[0], cd[1]],
        d: d.d(),
        x: [0.0; 2],
        x0: [0.0; 2],
    })
}

impl Series {
    /// `y(k) = C x(k) + D m(k)`, and the state to `x(k+1)`.
    #[inline]
    fn step(&mut self, m: f64) -> f64 {
        let x = self.x;
        self.x = [
            self.a[0][0] * x[0] + self.a[0][1] * x[1] + self.b[0] * m,
            self.a[1][0] * x[0] + self.a[1][1] * x[1] + self.b[1] * m,
        ];
        self.c[0] * x[0] + self.c[1] * x[1] + self.d * m
    }
}

/// The steady state `x = (I − A)⁻¹ B u` of a 2-state recursion, or `None` if `I − A`
/// is singular.
fn steady_state_2(a: &[[f64; 2]; 2], b: &[f64; 2], u: f64) -> Option<[f64; 2]> {
    let m = nalgebra::Matrix2::new(1.0 - a[0][0], -a[0][1], -a[1][0], 1.0 - a[1][1]);
    let x = m.lu().solve(&nalgebra::Vector2::new(b[0] * u, b[1] * u))?;
    Some([x[0], x[1]])
}

/// The steady state `x = (I − A)⁻¹ B u` of `sys`, or `None` if `I − A` is singular.
fn steady_state(sys: &DiscreteSs, u: f64) -> Option<Vec<f64>> {
    let n = sys.order();
    let m = nalgebra::DMatrix::identity(n, n) - sys.a();
    let x = m.lu().solve(&(sys.b() * u))?;
    x.iter()
        .all(|v| v.is_finite())
        .then(|| x.iter().copied().collect())
}

impl Mode {
    #[inline]
    fn output(&self) -> f64 {
        self.c[0] * self.x[0] + self.c[1] * self.x[1]
    }

    #[inline]
    fn advance(&mut self, w: f64) {
        let x = self.x;
        self.x = [
            self.a[0][0] * x[0] + self.a[0][1] * x[1] + self.b[0] * w,
            self.a[1][0] * x[0] + self.a[1][1] * x[1] + self.b[1] * w,
        ];
    }
}

/// One creep term, ZOH-discretised: `s(k+1) = a s(k) + (1 − a) w_d(k)`, output `g s(k)`.
#[derive(Debug, Clone)]
struct Creep {
    a: f64,
    one_minus_a: f64,
    gain: f64,
    s: f64,
}

/// One cross-coupling path: `x(k+1) = A x(k) + B u_c(k)`, output `C x(k) + D u_c(k)`
/// with `u_c` the other input of its channel.
#[derive(Debug, Clone)]
struct Coupling {
    /// 0-based index into the other inputs.
    index: usize,
    sys: DiscreteSs,
    state: SsState,
    d: f64,
    /// `u_c(k−1)` (0 before the first sample).
    u_last: f64,
}

impl Coupling {
    #[inline]
    fn input(&self, others: &[f64]) -> f64 {
        others.get(self.index).copied().unwrap_or(0.0)
    }
}

/// What sample 0 starts from: rest at 0 with every state zero, or the steady state of
/// a rest at `initial_hysteresis_state`'s `rest_v`. Kept for [`Plant::reset`].
#[derive(Debug, Clone)]
struct Start {
    /// `v(−1)`: the amplifier's output at rest.
    v: f64,
    /// Every play operator's output at rest (`v`), if the rest is not at 0.
    ops: Option<f64>,
    /// The hysteresis output at rest, shapes included: every entry of the delay line.
    w: f64,
    /// The linear part's input at rest (`w` through the structural modes).
    w_lin: f64,
    /// The dynamics' state `x(0)`.
    x: Vec<f64>,
    /// `C x(0) + D w`: the loop's reading of the dynamics at sample 0.
    y_dyn: f64,
}

/// The model's hysteresis as a [`PlayBank`] (fixed-size arrays and a tree sum), with
/// the modified P-I's polynomial `a1 v³ + a2 v` (001 eq 1) if it has one.
#[derive(Debug, Clone)]
struct StageHysteresis {
    ops: PlayBank,
    cubic_linear: Option<(f64, f64)>,
}

impl StageHysteresis {
    fn new(h: &HysteresisModel) -> Self {
        match h {
            HysteresisModel::Classical(h) => Self {
                ops: PlayBank::new(h.thresholds(), h.weights()),
                cubic_linear: None,
            },
            HysteresisModel::Modified(h) => Self {
                ops: PlayBank::new(h.thresholds(), h.weights()),
                cubic_linear: Some((h.a1(), h.a2())),
            },
        }
    }

    /// `w(k)` for `v(k)`: eq 3 of 000, or eq 3 of 001 in the model's order of sums.
    #[inline]
    fn step(&mut self, v: f64) -> f64 {
        match self.cubic_linear {
            None => self.ops.step(v),
            Some((a1, a2)) => a1 * v * v * v + a2 * v + self.ops.step(v),
        }
    }

    /// `w` with every operator at rest at `v` (after [`PlayBank::fill`]), with the
    /// bits of [`Self::step`] at `v`.
    fn output_at_rest(&self, v: f64) -> f64 {
        match self.cubic_linear {
            None => self.ops.output(),
            Some((a1, a2)) => a1 * v * v * v + a2 * v + self.ops.output(),
        }
    }

    /// `w(k)` with every threshold widened by `dr` (rate-dependent hysteresis).
    #[inline]
    fn step_widened(&mut self, v: f64, dr: f64) -> f64 {
        match self.cubic_linear {
            None => self.ops.step_widened(v, dr),
            Some((a1, a2)) => a1 * v * v * v + a2 * v + self.ops.step_widened(v, dr),
        }
    }
}

/// The sensor noise generator and the draw for the current sample's reading.
#[derive(Debug, Clone)]
struct NoiseGen {
    rng: ChaCha8Rng,
    seed: u64,
    rms: f64,
    /// `n(k)`, the noise of the reading at the current sample.
    current: f64,
}

impl NoiseGen {
    fn draw(&mut self) {
        let z: f64 = StandardNormal.sample(&mut self.rng);
        self.current = self.rms * z;
    }
}

/// A [`Model`] with all its extensions as a per-sample stage (see the module docs).
#[derive(Debug, Clone)]
pub struct SimulatedStage {
    ts_s: f64,
    amplifier: Amplifier,
    /// `v(k−1)`, the amplifier's last output (0 before the first sample).
    v_last: f64,
    hysteresis: Option<StageHysteresis>,
    /// Threshold widening per unit of `|v(k) − v(k−1)|`: `rate_s / T_s`.
    widen_per_step: Option<f64>,
    shapes: Shapes,
    /// The last `d` hysteresis outputs, oldest at `pos`.
    ring: Vec<f64>,
    pos: usize,
    /// Structural modes in series between the delay line and the linear part.
    series: Vec<Series>,
    dynamics: DiscreteSs,
    linear: Linear,
    d: f64,
    modes: Vec<Mode>,
    /// The `creep` terms, then the `log_creep` bank's lags.
    creep: Vec<Creep>,
    /// `w_d(k−1)`, the last input of the linear part (0 before the first sample).
    w_last: f64,
    /// `C x(k) + D w_d(k−1)`: the dynamics' part of the loop's reading, formed while
    /// the state advanced (as `HammersteinPlant` does), so the reading waits on one
    /// product with `w_d` rather than on the whole state update.
    y_dyn: f64,
    couplings: Vec<Coupling>,
    gain: f64,
    sensor_shape: Option<Shape>,
    offset: f64,
    /// `(um_per_s, initial_um)`.
    drift: Option<(f64, f64)>,
    noise: Option<NoiseGen>,
    /// The current sample index k.
    k: u64,
    start: Start,
}

impl SimulatedStage {
    /// The stage of `model` (hysteresis, dynamics and every extension) at rest.
    pub fn new(model: &Model) -> Self {
        let ts_s = 1.0 / model.sample_rate_hz();
        let x = model.extensions();
        let dynamics = model.dynamics().clone();
        let linear = match PaddedSs::new(&dynamics) {
            Some(p) => Linear::Padded(p),
            None => Linear::General(dynamics.zero_state()),
        };
        let hysteresis = model.hysteresis().map(StageHysteresis::new);
        let log_terms = x.log_creep.as_ref().map(|l| l.terms()).unwrap_or_default();
        let creep = x
            .creep
            .iter()
            .chain(&log_terms)
            .map(|c| Creep {
                a: (-ts_s / c.tau_s).exp(),
                one_minus_a: -(-ts_s / c.tau_s).exp_m1(),
                gain: c.gain,
                s: 0.0,
            })
            .collect();
        let mut noise = x.noise.map(|n| NoiseGen {
            rng: ChaCha8Rng::seed_from_u64(n.seed),
            seed: n.seed,
            rms: n.rms,
            current: 0.0,
        });
        if let Some(n) = &mut noise {
            n.draw();
        }
        let order = dynamics.order();
        let mut stage = Self {
            ts_s,
            amplifier: Amplifier::of(x, ts_s),
            v_last: 0.0,
            hysteresis,
            widen_per_step: x.rate_s.map(|r| r / ts_s),
            shapes: Shapes::of(x),
            ring: vec![0.0; x.input_delay],
            pos: 0,
            // Model::new checked that every structural mode discretises.
            series: x
                .structural_modes
                .iter()
                .filter_map(|m| structural_zoh(m, ts_s))
                .collect(),
            d: dynamics.d(),
            dynamics,
            linear,
            // Model::new checked that every mode discretises.
            modes: x
                .resonances
                .iter()
                .filter_map(|r| mode_zoh(r, ts_s))
                .collect(),
            creep,
            w_last: 0.0,
            y_dyn: 0.0,
            couplings: x
                .cross_couplings
                .iter()
                .map(|c| Coupling {
                    index: c.channel - 1,
                    state: c.discrete.zero_state(),
                    d: c.discrete.d(),
                    sys: c.discrete.clone(),
                    u_last: 0.0,
                })
                .collect(),
            gain: x.gain,
            sensor_shape: x.sensor_nonlinearity,
            offset: x.output_offset,
            drift: x.drift.map(|d| (d.um_per_s, d.initial_um)),
            noise,
            k: 0,
            start: Start {
                v: 0.0,
                ops: None,
                w: 0.0,
                w_lin: 0.0,
                x: vec![0.0; order],
                y_dyn: 0.0,
            },
        };
        if let Some(rest_v) = x.rest_v {
            stage.start_at_rest(rest_v);
        }
        stage.go_to_start();
        stage
    }

    /// Sets `start` to the steady state of a long rest at `rest_v` (allocates).
    fn start_at_rest(&mut self, rest_v: f64) {
        let v = match self.amplifier.saturation {
            Some((lo, hi)) => rest_v.clamp(lo, hi),
            None => rest_v,
        };
        let w = match &mut self.hysteresis {
            Some(h) => {
                h.ops.fill(v);
                h.output_at_rest(v)
            }
            None => v,
        };
        let w_hyst = self.shapes.apply(v, w);
        // Each structural mode at its steady state passes its rest input on (unit DC
        // gain, to rounding: the next one gets what this one actually gives).
        let mut w = w_hyst;
        for s in &mut self.series {
            s.x0 = steady_state_2(&s.a, &s.b, w).unwrap_or([0.0; 2]);
            w = s.c[0] * s.x0[0] + s.c[1] * s.x0[1] + s.d * w;
        }
        // Model::new checked that I − A is invertible; a zero state is the fallback.
        let x = steady_state(&self.dynamics, w).unwrap_or_else(|| vec![0.0; self.dynamics.order()]);
        let y_dyn = self
            .dynamics
            .c_flat()
            .iter()
            .zip(&x)
            .map(|(c, x)| c * x)
            .sum::<f64>()
            + self.d * w;
        for m in &mut self.modes {
            m.x0 = steady_state_2(&m.a, &m.b, w).unwrap_or([0.0; 2]);
        }
        self.start = Start {
            v,
            ops: Some(v),
            w: w_hyst,
            w_lin: w,
            x,
            y_dyn,
        };
    }

    /// Every state to `start`, sample 0 (no allocation).
    fn go_to_start(&mut self) {
        let st = &self.start;
        self.v_last = st.v;
        if let Some(h) = &mut self.hysteresis {
            match st.ops {
                Some(v) => h.ops.fill(v),
                None => h.ops.reset(),
            }
        }
        self.ring.fill(st.w);
        self.pos = 0;
        for s in &mut self.series {
            s.x = s.x0;
        }
        match &mut self.linear {
            Linear::Padded(p) => p.set_state(&st.x),
            Linear::General(x) => x.x.copy_from_slice(&st.x),
        }
        for m in &mut self.modes {
            m.x = m.x0;
        }
        for c in &mut self.creep {
            c.s = st.w_lin;
        }
        self.w_last = st.w_lin;
        self.y_dyn = st.y_dyn;
        // The other inputs rest at 0.
        for c in &mut self.couplings {
            c.state.x.fill(0.0);
            c.u_last = 0.0;
        }
        self.k = 0;
    }

    /// The sample time, s.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// The current sample index k (the number of samples applied since rest).
    pub fn sample_index(&self) -> u64 {
        self.k
    }

    /// `v(k−1)`: the amplifier's last output after saturation and slew limit.
    pub fn amplifier_output_v(&self) -> f64 {
        self.v_last
    }

    /// Applies `u(k)` as [`SimulatedStage::respond`] does (other inputs at 0) and
    /// returns the linear part's input `w_lin(k)` (amplifier, hysteresis, shapes,
    /// delay and structural modes applied), which every parallel branch sees.
    pub fn linear_input(&mut self, u: f64) -> f64 {
        let w = self.front(u);
        self.advance(w);
        self.advance_couplings(&[]);
        w
    }

    /// The model's convention: returns `y(k)` for the input `u(k)`, with
    /// `C x(k) + D w_d(k)`, and advances to k + 1 as [`Plant::apply`] does.
    ///
    /// A non-finite `u` holds the amplifier's last output.
    #[inline]
    pub fn respond(&mut self, u: f64) -> f64 {
        self.respond_with_inputs(u, &[])
    }

    /// [`SimulatedStage::respond`] with the other actuators' commands at this sample:
    /// `others[c − 1]` drives the `cross_coupling` paths of channel c (a channel past
    /// the end of `others` reads 0). No allocation.
    #[inline]
    pub fn respond_with_inputs(&mut self, u: f64, others: &[f64]) -> f64 {
        let w = self.front(u);
        let mut y_lin = self.linear_output(w);
        // Skipped without paths, so that the output keeps its bits (−0 + 0 is +0).
        if !self.couplings.is_empty() {
            y_lin += self.coupling_output(others);
        }
        let y = self.sensor(y_lin);
        self.advance(w);
        self.advance_couplings(others);
        y
    }

    /// Applies `u(k)` and the other inputs `others` and advances (the loop's view of
    /// [`SimulatedStage::respond_with_inputs`]; [`Plant::apply`] runs them at 0).
    #[inline]
    pub fn apply_with_inputs(&mut self, u: f64, others: &[f64]) {
        let w = self.front(u);
        self.advance(w);
        self.advance_couplings(others);
    }

    /// `Σ C_c x_c(k) + D_c u_c(k)` of the cross-coupling paths.
    #[inline]
    fn coupling_output(&self, others: &[f64]) -> f64 {
        self.couplings
            .iter()
            .map(|c| c.sys.output_strict(&c.state) + c.d * c.input(others))
            .sum()
    }

    /// The loop's reading of the paths: `Σ C_c x_c(k) + D_c u_c(k−1)`.
    #[inline]
    fn coupling_output_loop(&self) -> f64 {
        self.couplings
            .iter()
            .map(|c| c.sys.output_strict(&c.state) + c.d * c.u_last)
            .sum()
    }

    #[inline]
    fn advance_couplings(&mut self, others: &[f64]) {
        for c in &mut self.couplings {
            let u = c.input(others);
            c.sys.advance(&mut c.state, u);
            c.u_last = u;
        }
    }

    /// Amplifier, hysteresis, input delay and structural modes: `u(k) → w_m(k)`, the
    /// linear part's input (`w_d(k)` without structural modes).
    #[inline]
    fn front(&mut self, u: f64) -> f64 {
        let u = if u.is_finite() { u } else { self.v_last };
        let v = self.amplifier.output(u, self.v_last);
        let dv = v - self.v_last;
        self.v_last = v;
        let w = match (&mut self.hysteresis, self.widen_per_step) {
            // The rate is 0 at the first sample (the stage starts from rest at v(0)).
            (Some(h), Some(f)) if self.k > 0 => h.step_widened(v, f * dv.abs()),
            (Some(h), _) => h.step(v),
            (None, _) => v,
        };
        let w = self.shapes.apply(v, w);
        let mut w_d = if self.ring.is_empty() {
            w
        } else {
            let out = std::mem::replace(&mut self.ring[self.pos], w);
            self.pos += 1;
            if self.pos == self.ring.len() {
                self.pos = 0;
            }
            out
        };
        for s in &mut self.series {
            w_d = s.step(w_d);
        }
        w_d
    }

    /// `C x(k) + D w + Σ modes + Σ creep` at the current state.
    #[inline]
    fn linear_output(&self, w: f64) -> f64 {
        let mut y = self.y_dyn;
        // y_dyn holds D w_d(k−1); the model's own view wants D w_d(k). Skipped for
        // D = 0, so that both views have the same bits.
        if self.d != 0.0 {
            y += self.d * (w - self.w_last);
        }
        for m in &self.modes {
            y += m.output();
        }
        for c in &self.creep {
            y += c.gain * c.s;
        }
        y
    }

    /// The loop's reading of the linear part: `C x(k) + D w_d(k−1) + Σ modes + Σ creep`.
    #[inline]
    fn linear_output_loop(&self) -> f64 {
        let mut y = self.y_dyn;
        for m in &self.modes {
            y += m.output();
        }
        for c in &self.creep {
            y += c.gain * c.s;
        }
        y
    }

    /// Gain error, sensor nonlinearity, offset, drift and noise of the reading at the
    /// current sample.
    #[inline]
    fn sensor(&self, y_lin: f64) -> f64 {
        let mut y = self.gain * y_lin;
        if let Some(s) = &self.sensor_shape {
            y = s.apply(y);
        }
        y += self.offset;
        if let Some((rate, initial)) = self.drift {
            y += initial + rate * (self.k as f64 * self.ts_s);
        }
        if let Some(n) = &self.noise {
            y += n.current;
        }
        y
    }

    /// Advances every state by one sample with the linear part's input `w`.
    #[inline]
    fn advance(&mut self, w: f64) {
        self.y_dyn = match &mut self.linear {
            Linear::Padded(p) => p.advance(w),
            Linear::General(x) => {
                self.dynamics.advance(x, w);
                self.dynamics.output_strict(x) + self.d * w
            }
        };
        for m in &mut self.modes {
            m.advance(w);
        }
        for c in &mut self.creep {
            c.s = c.a * c.s + c.one_minus_a * w;
        }
        self.w_last = w;
        self.k += 1;
        if let Some(n) = &mut self.noise {
            n.draw();
        }
    }
}

impl Plant for SimulatedStage {
    /// `y(k)` with `C x(k) + D w_d(k−1)`: the reading before the new command.
    #[inline]
    fn measure(&self) -> f64 {
        let mut y_lin = self.linear_output_loop();
        if !self.couplings.is_empty() {
            y_lin += self.coupling_output_loop();
        }
        self.sensor(y_lin)
    }

    /// Applies `u(k)` (a non-finite `u` holds the amplifier's last output) and advances.
    #[inline]
    fn apply(&mut self, u: f64) {
        self.apply_with_inputs(u, &[]);
    }

    /// Back to sample 0: every state as [`SimulatedStage::new`] left it (zero, or the
    /// rest of `initial_hysteresis_state`), the noise generator re-seeded.
    fn reset(&mut self) {
        self.go_to_start();
        if let Some(n) = &mut self.noise {
            n.rng = ChaCha8Rng::seed_from_u64(n.seed);
            n.draw();
        }
    }
}

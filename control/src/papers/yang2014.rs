//! Paper 001 (Yang, Gu, Zhu, Mechatronics 2014): Tables 1-2 and the bandwidths on
//! the simulator.
//!
//! 001 publishes its nominal plant P_m(s) (eq 19) and its controllers, but not its
//! stage's hysteresis: the simulated stage is a classical P-I of 000's Table 1 shape
//! scaled to 001's actuator (0-150 V, about 75 µm), followed by P_m discretised by ZOH
//! at 20 kHz. The hysteresis compensator is a modified P-I (001 eq 3) fitted by least
//! squares from a multi-amplitude low-frequency run, as in 001 §3.2. Every choice the
//! paper leaves open is listed in [`ASSUMPTIONS`].

use super::{ReproduceError, ctx};
use crate::controller::{
    DelayMode, DirectInverse, Pi, PiConfig, PiLoop, SmithPredictor, ZvShaper, ZvShaperDesign,
};
use crate::hysteresis::{ModifiedPrandtlIshlinskii, PrandtlIshlinskii, uniform_thresholds};
use crate::identify::mpi_least_squares;
use crate::linear::{
    DiscretePiTf, DiscreteSs, FreqGrid, Margins, PiTf, TransferFunction, ZvTf,
    discrete_loop_margins, loop_margins,
};
use crate::metrics::{
    bandwidth_3db, bandwidth_3db_model, delay_shifted_errors, h1_estimate, loop_width_pct,
    step_metrics,
};
use crate::plants;
use crate::reference::{BandLimitedNoise, Reference};
use crate::scenario::{HammersteinPlant, InputRange, Plant, run_closed_loop};
use nalgebra::Complex;

/// Sample time of 001's rig (20 kHz).
pub const TS_S: f64 = 1.0 / 20_000.0;
/// Amplifier output range, V (001 §3.1).
pub const V_MAX: f64 = 150.0;
/// Displacement of the simulated stage at 150 V on the initial loading curve, µm.
pub const STROKE_UM: f64 = 75.0;
/// Number of play operators of the compensator (001 §3.2).
pub const N_OPERATORS: usize = 10;
/// Step of the step test, µm.
pub const STEP_UM: f64 = 10.0;
/// Amplitude of the sine tests, µm (001 §4.2).
pub const SINE_AMP_UM: f64 = 7.5;

/// Every assumption the reproduction makes where 001 is silent.
pub const ASSUMPTIONS: &[&str] = &[
    "Stage hysteresis: 001 does not publish it. The simulated stage uses 000's Table 1 P-I shape (one-sided plays) scaled to 001's actuator: thresholds x 30 (0..135 V) and weights scaled so that 150 V gives 75 um on the initial loading curve; its loop width is in the table (001 reports 13.5 % for its stage).",
    "Stage dynamics: P_m(s) of eq 19 discretised by ZOH at 20 kHz, fed by the hysteresis output, so that the compensated stage is P_m itself, as 001 identifies it.",
    "Hysteresis compensator: the modified P-I of eq 3 with 10 thresholds by eq 18, fitted by linear least squares (not particle swarm) to a multi-amplitude 1 Hz voltage run (150, 112.5, 75, 37.5 V peak to peak); the fit maps y / P_m(0) to v, so the compensator inverts the hysteresis and leaves the linear part to P_m.",
    "PI: discrete C(z) = Kp + Ki Ts z/(z-1) at 20 kHz. Without compensator the PI's output is the amplifier voltage (V), with it the desired displacement (um).",
    "Gains: PI and PI+HC use (Kp, Ki) = (0.7, 1000) in the step, sine and bandwidth tests (001's 102 Hz PI+HC bandwidth is that of this pair); Table 1 also lists PI+HC with (1.2, 3500), and IS and IS+SP use (1.2, 3500).",
    "ZV shaper: designed from P_m's own lightly damped mode (s^2 + 1005 s + 1.393e8: 1878.4 Hz, zeta 0.0426) by eq 5; the 5.33-sample delay is interpolated linearly.",
    "Smith predictor: eq 10 with the discretised P_m as the nominal model.",
    "Loop width h/H (Fig. 10): open loop at 1 Hz, desired 30 (1 - cos 2 pi t) um (0-60 um); without the compensator the voltage is desired x 150 V / 75 um; h is the largest gap between the rising and falling branches, H the output range.",
    "PI without compensator: the loop holds the hysteresis, so it has no linear margins or model bandwidth (n/a); 001's 9.41 dB / 102 deg rest on a linearisation it does not state.",
    "Step test: 0 -> 10 um at t = 0 from rest, 50 ms recorded; metrics against the reference's final value.",
    "Sine tests: r = 7.5 (1 - cos 2 pi f t) um from rest; t_ss after max(5 periods, 20 ms); J_m, J_e by eqs 21-23 with k* searched over [0, T/Ts] for every controller (001 shows unshifted errors for PI and PI+HC in Fig. 15).",
    "Bandwidth: 0.1 s at 10 um, then band-limited white noise (0-3 kHz, 0.5 um rms, seed 1) around 10 um for 4 s; H1 estimate from r to y (Hann, 8192-sample segments, 50 % overlap); -3 dB below the low-frequency gain. The model bandwidth is that of the linear closed loop with a perfect compensator.",
    "Margins: continuous from P_m(s) with C(s) = (Kp s + Ki)/s, L = C IS P_m with the shaper, L = C_m IS P_m with C_m = C/(1 + C P_m (1 - IS)) with the Smith predictor; discrete with the ZOH P_m, the discrete PI and the interpolated shaper.",
];

/// The controllers of 001, in the order of Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// PI alone, (0.7, 1000).
    Pi,
    /// PI + hysteresis compensator, (0.7, 1000).
    PiHc,
    /// PI + hysteresis compensator, (1.2, 3500).
    PiHcHigh,
    /// PI + HC + ZV shaper inside the loop, (1.2, 3500).
    PiHcIs,
    /// PI + HC + ZV shaper + Smith predictor, (1.2, 3500).
    PiHcIsSp,
}

/// Table 1's columns.
pub const VARIANTS: [Variant; 5] = [
    Variant::Pi,
    Variant::PiHc,
    Variant::PiHcHigh,
    Variant::PiHcIs,
    Variant::PiHcIsSp,
];

/// The four controllers of the sine and bandwidth tests (Table 2, §4.3).
pub const TRACKING_VARIANTS: [Variant; 4] = [
    Variant::Pi,
    Variant::PiHc,
    Variant::PiHcIs,
    Variant::PiHcIsSp,
];

impl Variant {
    /// Column header.
    pub fn label(&self) -> &'static str {
        match self {
            Variant::Pi => "PI",
            Variant::PiHc => "PI+HC",
            Variant::PiHcHigh => "PI+HC (1.2, 3500)",
            Variant::PiHcIs => "PI+HC+IS",
            Variant::PiHcIsSp => "PI+HC+IS+SP",
        }
    }

    /// `(Kp, Ki)`.
    pub fn gains(&self) -> (f64, f64) {
        match self {
            Variant::Pi | Variant::PiHc => (0.7, 1000.0),
            _ => (1.2, 3500.0),
        }
    }

    fn hc(&self) -> bool {
        !matches!(self, Variant::Pi)
    }

    fn shaper(&self) -> bool {
        matches!(self, Variant::PiHcIs | Variant::PiHcIsSp)
    }

    fn smith(&self) -> bool {
        matches!(self, Variant::PiHcIsSp)
    }

    /// Table 1 of 001: (GM dB, PM deg, t_r ms, t_s ms, N_v, M_p %).
    pub fn published_table1(&self) -> [f64; 6] {
        match self {
            Variant::Pi => [9.41, 102.0, 3.2384, 5.7508, 0.0, 0.0],
            Variant::PiHc => [7.72, 111.0, 2.8537, 5.1803, 0.0, 0.0],
            Variant::PiHcHigh => [2.37, 98.5, 0.3074, 5.6786, 7.5, 32.91],
            Variant::PiHcIs => [12.7, 77.9, 0.4854, 2.8638, 2.0, 42.73],
            Variant::PiHcIsSp => [14.0, 88.0, 0.6173, 0.8629, 0.5, 4.22],
        }
    }

    /// Table 2 of 001: (J_m, J_e) in µm at 10, 50, 100 Hz; `None` for the (1.2, 3500) PI+HC.
    pub fn published_table2(&self) -> Option<[(f64, f64); 3]> {
        match self {
            Variant::Pi => Some([(0.3406, 0.2301), (1.5371, 1.0674), (2.3667, 1.6599)]),
            Variant::PiHc => Some([(0.2706, 0.1824), (1.2376, 0.8627), (2.0168, 1.4209)]),
            Variant::PiHcHigh => None,
            Variant::PiHcIs => Some([(0.0413, 0.0138), (0.0769, 0.0373), (0.1062, 0.0617)]),
            Variant::PiHcIsSp => Some([(0.0344, 0.0120), (0.0667, 0.0351), (0.0998, 0.0569)]),
        }
    }

    /// §4.3 of 001: −3 dB bandwidth in Hz.
    pub fn published_bandwidth_hz(&self) -> Option<f64> {
        match self {
            Variant::Pi => Some(22.6),
            Variant::PiHc => Some(102.0),
            Variant::PiHcHigh => None,
            Variant::PiHcIs => Some(968.0),
            Variant::PiHcIsSp => Some(510.0),
        }
    }
}

/// Step metrics of one controller.
#[derive(Debug, Clone, Copy)]
pub struct StepRow {
    /// Rise time 10-90 %, ms.
    pub rise_ms: f64,
    /// 2 % settling time, ms.
    pub settling_ms: f64,
    /// N_v of 001.
    pub n_v: f64,
    /// Overshoot, %.
    pub overshoot_pct: f64,
}

/// Everything simulated for one controller.
#[derive(Debug, Clone)]
pub struct VariantResult {
    /// Which controller.
    pub variant: Variant,
    /// Continuous-time margins (`None` for PI without compensator: the loop contains the hysteresis).
    pub margins_continuous: Option<Margins>,
    /// Discrete-time (20 kHz) margins.
    pub margins_discrete: Option<Margins>,
    /// Step metrics.
    pub step: StepRow,
    /// (J_m, J_e) in µm at 10, 50 and 100 Hz, with k*.
    pub sine: [(f64, f64, usize); 3],
    /// −3 dB bandwidth from the white-noise run (H1), Hz.
    pub bandwidth_measured_hz: f64,
    /// −3 dB bandwidth of the linear closed-loop model, Hz (`None` without compensator).
    pub bandwidth_model_hz: Option<f64>,
}

/// The whole reproduction of 001.
#[derive(Debug, Clone)]
pub struct Yang2014 {
    /// The shaper designed from P_m's mode: (A1, A2, t2 s).
    pub shaper: (f64, f64, f64),
    /// Natural frequency (Hz) and damping of the mode it cancels.
    pub mode: (f64, f64),
    /// RMS error of the compensator fit, % of the voltage range.
    pub hc_fit_rmse_pct: f64,
    /// Loop width of the stage without compensation, % of the range.
    pub loop_width_pct_uncompensated: f64,
    /// Loop width with the compensator, % of the range.
    pub loop_width_pct_compensated: f64,
    /// One result per controller, in [`VARIANTS`] order.
    pub variants: Vec<VariantResult>,
}

/// Continuous margins of 001 Table 1 to the precision that P_m(s) reproduces them
/// (GM dB, PM deg): PI+HC (0.7, 1000), PI+HC (1.2, 3500), +IS, +IS+SP. The table
/// rounds them to 7.72, 111, 2.37, 98.5, 12.7, 77.9, 14, 88.
pub const TABLE1_MARGINS: [(Variant, f64, f64); 4] = [
    (Variant::PiHc, 7.72, 110.6),
    (Variant::PiHcHigh, 2.37, 98.5),
    (Variant::PiHcIs, 12.71, 77.9),
    (Variant::PiHcIsSp, 14.37, 88.0),
];

impl Yang2014 {
    /// Whether every continuous margin of [`TABLE1_MARGINS`] is met within 0.1 dB / 0.5°.
    pub fn margins_match_table1(&self) -> bool {
        TABLE1_MARGINS.iter().all(|(v, gm, pm)| {
            self.variants.iter().any(|r| {
                r.variant == *v
                    && r.margins_continuous.is_some_and(|m| {
                        (m.gm_db - gm).abs() <= 0.1 && (m.pm_deg - pm).abs() <= 0.5
                    })
            })
        })
    }
}

impl Yang2014 {
    fn variant(&self, v: Variant) -> Option<&VariantResult> {
        self.variants.iter().find(|r| r.variant == v)
    }

    /// The qualitative results of 001 that the simulator must show, each with its
    /// outcome: `(what, holds)`.
    pub fn checks(&self) -> Vec<(String, bool)> {
        let mut out = vec![(
            "continuous margins of Table 1 within 0.1 dB / 0.5 deg (PI+HC, PI+HC high gain, +IS, +IS+SP)"
                .to_string(),
            self.margins_match_table1(),
        )];
        let (a1, a2, t2) = self.shaper;
        out.push((
            "ZV shaper of eq 20 to 4 digits: A1 = 0.5334, A2 = 0.4666, t2 = 2.664e-4 s".into(),
            (a1 - 0.5334).abs() < 5e-5
                && (a2 - 0.4666).abs() < 5e-5
                && (t2 - 2.6641e-4).abs() < 5e-8,
        ));
        out.push((
            "the compensator cuts the loop width from over 10 % to under 2 % (Fig. 10)".into(),
            self.loop_width_pct_uncompensated > 10.0 && self.loop_width_pct_compensated < 2.0,
        ));
        let (Some(pi), Some(hc), Some(high), Some(is), Some(sp)) = (
            self.variant(Variant::Pi),
            self.variant(Variant::PiHc),
            self.variant(Variant::PiHcHigh),
            self.variant(Variant::PiHcIs),
            self.variant(Variant::PiHcIsSp),
        ) else {
            out.push(("every controller of Table 1 was run".into(), false));
            return out;
        };
        out.push((
            "J_m at 10, 50 and 100 Hz: PI+HC < PI, and PI+HC+IS, PI+HC+IS+SP < PI+HC".into(),
            (0..3).all(|i| {
                hc.sine[i].0 < pi.sine[i].0
                    && is.sine[i].0 < hc.sine[i].0
                    && sp.sine[i].0 < hc.sine[i].0
            }),
        ));
        out.push((
            "bandwidth (white noise): PI < PI+HC < PI+HC+IS+SP < PI+HC+IS, as in section 4.3"
                .into(),
            pi.bandwidth_measured_hz < hc.bandwidth_measured_hz
                && hc.bandwidth_measured_hz < sp.bandwidth_measured_hz
                && sp.bandwidth_measured_hz < is.bandwidth_measured_hz,
        ));
        out.push((
            "step: the high-gain PI+HC overshoots, the shaper and the Smith predictor reduce overshoot and settling time"
                .into(),
            high.step.overshoot_pct > hc.step.overshoot_pct
                && is.step.overshoot_pct < high.step.overshoot_pct
                && sp.step.overshoot_pct < is.step.overshoot_pct
                && sp.step.settling_ms < high.step.settling_ms
                && is.step.settling_ms < high.step.settling_ms,
        ));
        out
    }
}

/// The stage, its model and the designed parts.
struct Setup {
    hysteresis: PrandtlIshlinskii,
    pm: TransferFunction,
    pm_d: DiscreteSs,
    pm_dc: f64,
    hc: ModifiedPrandtlIshlinskii,
    hc_fit_rmse_pct: f64,
    design: ZvShaperDesign,
    mode: (f64, f64),
    range: InputRange,
}

impl Setup {
    fn plant(&self) -> HammersteinPlant {
        HammersteinPlant::new(Some(self.hysteresis.clone()), self.pm_d.clone())
    }

    fn controller(&self, v: Variant) -> Result<PiLoop, ReproduceError> {
        let (kp, ki) = v.gains();
        let pi = Pi::new(ctx("PI", PiConfig::new(kp, ki, TS_S))?);
        let comp = v.hc().then(|| DirectInverse::new(self.hc.clone()).into());
        let shaper = if v.shaper() {
            Some(ctx(
                "shaper",
                ZvShaper::new(self.design, TS_S, DelayMode::Interpolate),
            )?)
        } else {
            None
        };
        let smith = v.smith().then(|| SmithPredictor::new(self.pm_d.clone()));
        ctx("PI loop", PiLoop::new(pi, comp, shaper, smith))
    }

    fn run(&self, v: Variant, r: &[f64]) -> Result<Vec<f64>, ReproduceError> {
        let mut plant = self.plant();
        let mut c = self.controller(v)?;
        let trace = ctx(
            "closed loop",
            run_closed_loop(&mut plant, &mut c, r, self.range, TS_S),
        )?;
        Ok(trace.y)
    }

    /// The continuous loop transfer function of a variant with a compensator.
    fn loop_continuous(&self, v: Variant) -> Option<impl Fn(f64) -> Complex<f64> + '_> {
        if !v.hc() {
            return None;
        }
        let (kp, ki) = v.gains();
        let c = PiTf::new(kp, ki).ok()?;
        let is = ZvTf::new(self.design.a1(), self.design.a2(), self.design.t2_s()).ok()?;
        Some(move |w: f64| {
            let s = Complex::new(0.0, w);
            let (cs, p) = (c.eval(s), self.pm.eval(s));
            if v.smith() {
                let i = is.eval(s);
                cs / (Complex::new(1.0, 0.0) + cs * p * (Complex::new(1.0, 0.0) - i)) * i * p
            } else if v.shaper() {
                cs * is.eval(s) * p
            } else {
                cs * p
            }
        })
    }

    fn margins_discrete(&self, v: Variant, grid: &FreqGrid) -> Option<Margins> {
        if !v.hc() {
            return None;
        }
        let (kp, ki) = v.gains();
        let c = DiscretePiTf::new(kp, ki, TS_S).ok()?;
        let is = ZvTf::new(self.design.a1(), self.design.a2(), self.design.t2_s())
            .ok()?
            .discretise(TS_S)
            .ok()?;
        let pm = &self.pm_d;
        let one = Complex::new(1.0, 0.0);
        discrete_loop_margins(
            |z| {
                let (cz, p) = (c.eval(z), pm.eval_z(z));
                if v.smith() {
                    let i = is.eval(z);
                    cz / (one + cz * p * (one - i)) * i * p
                } else if v.shaper() {
                    cz * is.eval(z) * p
                } else {
                    cz * p
                }
            },
            TS_S,
            grid,
        )
        .ok()
    }

    /// −3 dB bandwidth of the linear closed loop (perfect compensator), Hz.
    fn bandwidth_model(&self, v: Variant) -> Option<f64> {
        let l = self.loop_continuous(v)?;
        let (kp, ki) = v.gains();
        let c = PiTf::new(kp, ki).ok()?;
        let is = ZvTf::new(self.design.a1(), self.design.a2(), self.design.t2_s()).ok()?;
        let one = Complex::new(1.0, 0.0);
        let t = move |f: f64| -> Complex<f64> {
            let w = 2.0 * std::f64::consts::PI * f;
            if v.smith() {
                // Eq 13 with P = P_m: T = C P / (1 + C P) IS.
                let s = Complex::new(0.0, w);
                let cp = c.eval(s) * self.pm.eval(s);
                cp / (one + cp) * is.eval(s)
            } else {
                let lw = l(w);
                lw / (one + lw)
            }
        };
        bandwidth_3db_model(t, 1.0, 10_000.0, 4000).ok().flatten()
    }
}

fn build() -> Result<Setup, ReproduceError> {
    let table1 = PrandtlIshlinskii::ming2018_table1();
    let scale_v = 30.0;
    let loading_at = |u: f64| -> f64 {
        table1
            .thresholds()
            .iter()
            .zip(table1.weights())
            .map(|(r, q)| q * (u - r).max(0.0))
            .sum()
    };
    let w_scale = STROKE_UM / (scale_v * loading_at(V_MAX / scale_v));
    let hysteresis = ctx(
        "stage hysteresis",
        PrandtlIshlinskii::new(
            table1.thresholds().iter().map(|r| r * scale_v).collect(),
            table1
                .weights()
                .iter()
                .map(|q| q * w_scale * scale_v / scale_v)
                .collect(),
        ),
    )?;
    let pm = plants::yang2014_pm();
    let pm_d = plants::yang2014_pm_discrete();
    let pm_dc = ctx("P_m DC gain", pm.dc_gain())?;
    let mode = ctx("P_m modes", pm.modes())?
        .into_iter()
        .min_by(|a, b| a.zeta.total_cmp(&b.zeta))
        .ok_or(ReproduceError {
            stage: "P_m modes",
            message: "no lightly damped mode".into(),
        })?;
    let design = ctx(
        "shaper design",
        ZvShaperDesign::from_mode(mode.freq_hz, mode.zeta),
    )?;
    let range = ctx("input range", InputRange::new(0.0, V_MAX))?;

    // Identification run for the compensator (001 §3.2): multi-amplitude 1 Hz voltages.
    let per_cycle = (1.0 / TS_S).round() as usize;
    let v: Vec<f64> = [150.0, 112.5, 75.0, 37.5]
        .iter()
        .flat_map(|&a| {
            (0..per_cycle).map(move |k| {
                0.5 * a * (1.0 - (2.0 * std::f64::consts::PI * k as f64 / per_cycle as f64).cos())
            })
        })
        .collect();
    let mut stage = HammersteinPlant::new(Some(hysteresis.clone()), pm_d.clone());
    let mut y = Vec::with_capacity(v.len());
    for &vk in &v {
        y.push(stage.measure() / pm_dc);
        stage.apply(vk);
    }
    // Decimate to 1 kHz: the run is quasi-static and the fit needs no 80 000 rows.
    let dec = 20;
    let (yd, vd): (Vec<f64>, Vec<f64>) =
        y.iter().zip(&v).step_by(dec).map(|(a, b)| (*a, *b)).unzip();
    let y_max = yd.iter().copied().fold(0.0, f64::max);
    let thresholds = ctx(
        "compensator thresholds",
        uniform_thresholds(N_OPERATORS, y_max),
    )?;
    let fit = ctx("compensator fit", mpi_least_squares(&yd, &vd, &thresholds))?;
    Ok(Setup {
        hysteresis,
        pm,
        pm_d,
        pm_dc,
        hc_fit_rmse_pct: fit.rmse_pct_of_range,
        hc: fit.model,
        design,
        mode: (mode.freq_hz, mode.zeta),
        range,
    })
}

/// Runs every test of 001 on the simulator.
pub fn reproduce() -> Result<Yang2014, ReproduceError> {
    let setup = build()?;
    let grid = ctx("frequency grid", FreqGrid::new(1.0, 1.0e6, 2000))?;

    // Hysteresis loops with and without the compensator (001 Fig. 10), open loop, 1 Hz.
    let n_cycle = (1.0 / TS_S).round() as usize;
    let desired: Vec<f64> = (0..2 * n_cycle)
        .map(|k| 30.0 * (1.0 - (2.0 * std::f64::consts::PI * k as f64 / n_cycle as f64).cos()))
        .collect();
    let open_loop_y = |with_hc: bool| -> Vec<f64> {
        let mut stage = setup.plant();
        let mut hc = DirectInverse::new(setup.hc.clone());
        let mut y = Vec::with_capacity(desired.len());
        for &d in &desired {
            y.push(stage.measure() / setup.pm_dc);
            let v = if with_hc {
                hc.apply(d)
            } else {
                d / STROKE_UM * V_MAX
            };
            stage.apply(setup.range.clamp(v));
        }
        y
    };
    let (y_raw, y_hc) = (open_loop_y(false), open_loop_y(true));
    let second = n_cycle..2 * n_cycle;
    let width_raw = loop_width_pct(&desired[second.clone()], &y_raw[second.clone()]);
    let width_hc = loop_width_pct(&desired[second.clone()], &y_hc[second]);

    let mut variants = Vec::new();
    for v in VARIANTS {
        // Step.
        let n_step = (0.05 / TS_S).round() as usize;
        let y = setup.run(v, &vec![STEP_UM; n_step])?;
        let m = ctx(
            "step metrics",
            step_metrics(TS_S, &y, 0.0, 0.0, Some(STEP_UM)),
        )?;
        let step = StepRow {
            rise_ms: m.rise_time_s.map_or(f64::NAN, |t| t * 1e3),
            settling_ms: m.settling_time_s.map_or(f64::NAN, |t| t * 1e3),
            n_v: m.n_v,
            overshoot_pct: m.overshoot_pct,
        };
        // Sines.
        let mut sine = [(f64::NAN, f64::NAN, 0usize); 3];
        for (slot, f) in sine.iter_mut().zip([10.0_f64, 50.0, 100.0]) {
            let period = 1.0 / f;
            let t_ss = (5.0_f64 * period).max(0.02);
            let n = ((t_ss + 2.0 * period) / TS_S).round() as usize + 1;
            let r: Vec<f64> = (0..n)
                .map(|k| {
                    SINE_AMP_UM * (1.0 - (2.0 * std::f64::consts::PI * f * k as f64 * TS_S).cos())
                })
                .collect();
            let y = setup.run(v, &r)?;
            let d = ctx("J_m/J_e", delay_shifted_errors(&y, &r, TS_S, period, t_ss))?;
            *slot = (d.j_m, d.j_e, d.k_star);
        }
        // Bandwidth from band-limited white noise.
        let hold = (0.1 / TS_S).round() as usize;
        let n_noise = (4.0 / TS_S).round() as usize;
        let noise = ctx(
            "noise reference",
            BandLimitedNoise::new(3000.0, 0.5, 1, 10.0),
        )?;
        let mut r = vec![10.0; hold];
        r.extend(Reference::Noise(noise).samples(TS_S, n_noise));
        let y = setup.run(v, &r)?;
        let frf = ctx(
            "H1 estimate",
            h1_estimate(&r[hold..], &y[hold..], 1.0 / TS_S, 8192),
        )?;
        let bw =
            ctx("bandwidth", bandwidth_3db(&frf.freqs_hz, &frf.magnitude()))?.unwrap_or(f64::NAN);

        variants.push(VariantResult {
            variant: v,
            margins_continuous: setup.loop_continuous(v).map(|l| loop_margins(l, &grid)),
            margins_discrete: setup.margins_discrete(v, &grid),
            step,
            sine,
            bandwidth_measured_hz: bw,
            bandwidth_model_hz: setup.bandwidth_model(v),
        });
    }
    Ok(Yang2014 {
        shaper: (setup.design.a1(), setup.design.a2(), setup.design.t2_s()),
        mode: setup.mode,
        hc_fit_rmse_pct: setup.hc_fit_rmse_pct,
        loop_width_pct_uncompensated: width_raw,
        loop_width_pct_compensated: width_hc,
        variants,
    })
}

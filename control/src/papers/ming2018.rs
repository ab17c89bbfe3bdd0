//! Paper 000 (Ming, Ling, Feng, Xiao, IJPEM 2018): Tables 2 and 3 on the simulator.
//!
//! The simulated stage is Table 1's classical P-I followed by the repaired eq-4
//! dynamics (5 kHz). The four controllers of the tables (open loop, inverse
//! multiplicative FF, linear MPC, FF + MPC + integral) run on five signals (sine 1,
//! 10, 20 Hz; CS with f_max 0.9 and 9 Hz), unconstrained and, for the MPC family,
//! constrained (eq 25). Every choice the paper leaves open is listed in
//! [`ASSUMPTIONS`].

use super::{ReproduceError, ctx};
use crate::controller::{
    HysteresisCompensator, IntegralCompensator, IntegralConfig, InverseMultiplicativeFf, Mpc,
    MpcConfig, MpcConstraints, MpcLoop, OpenLoop,
};
use crate::hysteresis::PrandtlIshlinskii;
use crate::linear::{DiscreteSs, Finding, RepairSpec, repair_dc_gain_stable, sanity_check};
use crate::plants;
use crate::reference::{ComplexSignal, Sine};
use crate::scenario::{HammersteinPlant, InputRange, Tracking, run_closed_loop};

/// Sample time of 000's rig (5 kHz).
pub const TS_S: f64 = 1.0 / 5000.0;
/// The sensor maps 0-10 V to 0-100 µm (000 §2.2): µm per sensor volt.
pub const UM_PER_V: f64 = 10.0;
/// Eq. (22) weights and horizons of 000 §4.2.
pub const NP: usize = 4;
/// Control horizon of 000 §4.2.
pub const NC: usize = 3;
/// Output weight Q0 of 000 §4.2.
pub const Q0: f64 = 1.0;
/// Move weight R0 of 000 §4.2.
pub const R0: f64 = 0.1;
/// Integral gain Ki of 000 §4.2 (1/s; discrete integral Ki·Ts·Σe).
pub const KI: f64 = 350.0;
/// Input range of the DAQ (000 §2.2), V.
pub const U_MIN_V: f64 = 0.0;
/// Input range of the DAQ (000 §2.2), V.
pub const U_MAX_V: f64 = 10.0;
/// Move bound of the constrained MPC, V per sample (the paper gives none).
pub const DU_MAX_V: f64 = 0.1;

/// Every assumption the reproduction makes where 000 is silent.
pub const ASSUMPTIONS: &[&str] = &[
    "Plant: Table 1's classical P-I (one-sided play operators, thresholds 0..4.5 V) followed by eq 4's dynamics with the least-norm repair of Ad's first row (DC gain 0.84, spectral radius 0.9940); the printed Ad is unstable (eigenvalue 1.00097) and has DC gain -5.04.",
    "Units: the controllers work in the DAQ's units as the dSPACE did (input V, sensor V); the sensor maps 0-10 V to 0-100 um (000 §2.2), so errors in um are 10 x the sensor volts.",
    "Sine references: r = 25 (1 - cos 2 pi f t) um, i.e. 50 um peak to peak starting at rest (000 gives '50 um amplitude' and a positive-displacement stage).",
    "CS references: eq 32 in sensor volts (so 0..50.2 um), f_max = 0.9 Hz and 9 Hz.",
    "Duration and window: three periods of the sine (two of CS, whose period is 9/f_max); RMSE and MAXE over all periods but the first, i.e. after the start-up transient.",
    "Percentages: of the reference's peak-to-peak range over the same window (000 divides by a 'total stroke' of about 50-53 um that varies between rows).",
    "Without controller: u = r / k with k the secant gain of the stage's initial loading curve at the reference's peak (a linear calibration), so the peak is reached and hysteresis and dynamics remain.",
    "FF: v = r / G(1) with G(1) = 0.84 the DC gain of the dynamics, then eq 6 gives u; the FF uses Table 1's P-I, the same as the plant.",
    "MPC: eqs 17-24 on the repaired dynamics with Np = 4, Nc = 3, Q0 = 1, R0 = 0.1; the state difference Delta x comes from the controller's own copy of the model driven by the applied command (an open-loop observer); y(k) is the measurement.",
    "Integral compensation (eqs 28-29): u_i(k) = u_i(k-1) + Ki Ts e(k) with Ki = 350 1/s and e in sensor volts; read as Ki e(k) the loop diverges.",
    "Constrained MPC (eq 25): u in [0, 10] V and Delta u in [-0.1, 0.1] V per sample on the MPC's manipulated variable, solved exactly per sample by the active-set QP; the command is also clamped to [0, 10] V before the plant.",
];

/// Published values of one signal: RMSE (Table 2) and MAXE (Table 3), µm, in the
/// column order Without, FF, MPC, proposed.
#[derive(Debug, Clone, Copy)]
pub struct Published {
    /// Table 2, µm.
    pub rmse_um: [f64; 4],
    /// Table 3, µm.
    pub maxe_um: [f64; 4],
    /// Table 2, % of the motion range as the paper prints it beside the µm.
    pub rmse_pct: [f64; 4],
    /// Table 3, % of the motion range.
    pub maxe_pct: [f64; 4],
}

/// One test signal of Tables 2-3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Signal {
    /// Sine of the given frequency, 50 µm peak to peak.
    Sine {
        /// Frequency in Hz.
        freq_hz: f64,
    },
    /// Complex signal of eq 32.
    Cs {
        /// Its f_max in Hz.
        f_max_hz: f64,
    },
}

impl Signal {
    /// Row label, as in the tables.
    pub fn label(&self) -> String {
        match self {
            Signal::Sine { freq_hz } => format!("Sine {freq_hz} Hz"),
            Signal::Cs { f_max_hz } => format!("CS f_max = {f_max_hz} Hz"),
        }
    }

    /// The signal's period in seconds.
    pub fn period_s(&self) -> f64 {
        match self {
            Signal::Sine { freq_hz } => 1.0 / freq_hz,
            Signal::Cs { f_max_hz } => 9.0 / f_max_hz,
        }
    }

    /// How many periods are run (the first is not measured).
    pub fn periods(&self) -> usize {
        match self {
            Signal::Sine { .. } => 3,
            Signal::Cs { .. } => 2,
        }
    }

    /// The reference in sensor volts, `n` samples at `TS_S`.
    pub fn samples_v(&self, n: usize) -> Result<Vec<f64>, ReproduceError> {
        let f: Box<dyn Fn(f64) -> f64> = match *self {
            Signal::Sine { freq_hz } => {
                let s = ctx(
                    "sine reference",
                    Sine::new(25.0, freq_hz, 25.0, -std::f64::consts::FRAC_PI_2),
                )?;
                Box::new(move |t| s.value_at(t) / UM_PER_V)
            }
            Signal::Cs { f_max_hz } => {
                let s = ctx("CS reference", ComplexSignal::new(f_max_hz, 1.0))?;
                Box::new(move |t| s.value_at(t))
            }
        };
        Ok((0..n).map(|k| f(k as f64 * TS_S)).collect())
    }
}

/// The five signals of Tables 2-3 with their published values.
pub fn signals() -> Vec<(Signal, Published)> {
    vec![
        (
            Signal::Sine { freq_hz: 1.0 },
            Published {
                rmse_um: [3.878, 0.346, 0.123, 0.043],
                maxe_um: [7.173, 0.500, 0.199, 0.085],
                rmse_pct: [7.329, 0.692, 0.245, 0.087],
                maxe_pct: [13.558, 0.999, 0.397, 0.169],
            },
        ),
        (
            Signal::Sine { freq_hz: 10.0 },
            Published {
                rmse_um: [6.588, 3.629, 1.269, 0.407],
                maxe_um: [11.52, 5.151, 1.992, 0.751],
                rmse_pct: [12.78, 7.137, 2.518, 0.819],
                maxe_pct: [22.35, 10.129, 3.952, 1.511],
            },
        ),
        (
            Signal::Sine { freq_hz: 20.0 },
            Published {
                rmse_um: [10.76, 7.846, 2.899, 0.837],
                maxe_um: [18.55, 11.723, 5.423, 1.343],
                rmse_pct: [20.47, 15.03, 5.540, 1.727],
                maxe_pct: [35.31, 22.46, 10.363, 2.771],
            },
        ),
        (
            Signal::Cs { f_max_hz: 0.9 },
            Published {
                rmse_um: [2.839, 0.136, 0.038, 0.021],
                maxe_um: [6.147, 0.279, 0.102, 0.059],
                rmse_pct: [5.404, 0.270, 0.075, 0.042],
                maxe_pct: [11.69, 0.554, 0.203, 0.118],
            },
        ),
        (
            Signal::Cs { f_max_hz: 9.0 },
            Published {
                rmse_um: [3.512, 1.421, 0.380, 0.210],
                maxe_um: [8.063, 2.715, 1.053, 0.526],
                rmse_pct: [6.773, 2.789, 0.754, 0.416],
                maxe_pct: [15.55, 5.329, 2.088, 1.044],
            },
        ),
    ]
}

/// The controllers of Tables 2-3, in column order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Column {
    /// No controller: a linear calibration.
    Without,
    /// Inverse multiplicative FF alone (eq 6).
    Ff,
    /// Linear MPC alone (eq 24).
    Mpc,
    /// FF + MPC + integral compensation (eq 29): "the proposed".
    Proposed,
}

/// All columns in table order.
pub const COLUMNS: [Column; 4] = [Column::Without, Column::Ff, Column::Mpc, Column::Proposed];

impl Column {
    /// Column header.
    pub fn label(&self) -> &'static str {
        match self {
            Column::Without => "Without",
            Column::Ff => "FF",
            Column::Mpc => "MPC",
            Column::Proposed => "FF+MPC+I",
        }
    }
}

/// The simulated result of one signal.
#[derive(Debug, Clone)]
pub struct SignalResult {
    /// The signal.
    pub signal: Signal,
    /// Its published values.
    pub published: Published,
    /// Unconstrained, per column; errors in µm.
    pub unconstrained: [Tracking; 4],
    /// With eq 25's bounds: MPC and proposed columns (Without and FF have no QP).
    pub constrained: [Tracking; 2],
    /// QP fallbacks (iteration limit or failure) over the two constrained runs.
    pub qp_fallbacks: u64,
}

/// The whole reproduction of 000.
#[derive(Debug, Clone)]
pub struct Ming2018 {
    /// The printed model's sanity findings.
    pub printed_findings: Vec<String>,
    /// Spectral radius of the printed Ad.
    pub printed_spectral_radius: f64,
    /// DC gain of the printed model.
    pub printed_dc_gain: f64,
    /// Spectral radius of the repaired Ad.
    pub repaired_spectral_radius: f64,
    /// DC gain of the repaired model.
    pub repaired_dc_gain: f64,
    /// Largest change of an Ad entry made by the repair.
    pub repair_max_change: f64,
    /// One result per signal of Tables 2-3.
    pub signals: Vec<SignalResult>,
}

impl Ming2018 {
    /// Whether RMSE(open loop) > RMSE(FF) > RMSE(MPC) > RMSE(FF+MPC+I) for every signal.
    pub fn ordering_holds(&self) -> bool {
        self.signals.iter().all(|s| {
            let r: Vec<f64> = s.unconstrained.iter().map(|t| t.rmse).collect();
            r.windows(2).all(|w| w[0] > w[1])
        })
    }

    /// The same ordering with the constrained MPC and proposed controllers.
    pub fn constrained_ordering_holds(&self) -> bool {
        self.signals.iter().all(|s| {
            let r = [
                s.unconstrained[0].rmse,
                s.unconstrained[1].rmse,
                s.constrained[0].rmse,
                s.constrained[1].rmse,
            ];
            r.windows(2).all(|w| w[0] > w[1])
        })
    }
}

/// The parts every run shares.
struct Setup {
    hysteresis: PrandtlIshlinskii,
    dynamics: DiscreteSs,
    dc_gain: f64,
    range: InputRange,
}

impl Setup {
    fn plant(&self) -> HammersteinPlant {
        HammersteinPlant::new(Some(self.hysteresis.clone()), self.dynamics.clone())
    }

    fn ff(&self) -> Result<HysteresisCompensator, ReproduceError> {
        Ok(ctx(
            "feedforward",
            InverseMultiplicativeFf::new(self.hysteresis.clone()),
        )?
        .into())
    }

    /// Secant gain of the whole stage at `r_peak_v` on the initial loading curve.
    fn calibration_gain(&self, r_peak_v: f64) -> f64 {
        // Initial loading of one-sided plays from zero: F_r = max(u - r, 0).
        let h = |u: f64| -> f64 {
            self.hysteresis
                .thresholds()
                .iter()
                .zip(self.hysteresis.weights())
                .map(|(r, q)| q * (u - r).max(0.0))
                .sum()
        };
        let (mut lo, mut hi) = (0.0, U_MAX_V);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if self.dc_gain * h(mid) < r_peak_v {
                lo = mid
            } else {
                hi = mid
            }
        }
        let u_star = 0.5 * (lo + hi);
        if u_star > 0.0 {
            r_peak_v / u_star
        } else {
            self.dc_gain
        }
    }

    fn mpc_loop(
        &self,
        constrained: bool,
        integral: bool,
        ff: bool,
    ) -> Result<MpcLoop, ReproduceError> {
        let cfg = ctx("MPC configuration", MpcConfig::new(NP, NC, Q0, R0))?;
        let constraints = if constrained {
            Some(ctx(
                "MPC constraints",
                MpcConstraints::new(U_MIN_V, U_MAX_V, -DU_MAX_V, DU_MAX_V),
            )?)
        } else {
            None
        };
        let mpc = ctx("MPC", Mpc::new(&self.dynamics, cfg, constraints))?;
        let integral = if integral {
            Some(IntegralCompensator::new(ctx(
                "integral",
                IntegralConfig::new(KI, TS_S),
            )?))
        } else {
            None
        };
        let comp = if ff { Some(self.ff()?) } else { None };
        ctx("MPC loop", MpcLoop::new(mpc, integral, comp))
    }
}

fn to_um(t: Tracking) -> Tracking {
    Tracking {
        rmse: t.rmse * UM_PER_V,
        maxe: t.maxe * UM_PER_V,
        reference_range: t.reference_range * UM_PER_V,
    }
}

fn describe(f: &Finding) -> String {
    match f {
        Finding::Unstable {
            eigenvalue,
            magnitude,
        } => {
            format!("unstable: eigenvalue {eigenvalue} with |z| = {magnitude:.5}")
        }
        Finding::DcGainMismatch { stated, actual } => {
            format!("DC gain {actual:.4}, the paper states {stated}")
        }
        Finding::DcGainUndefined => "the DC gain does not exist (pole at z = 1)".into(),
        Finding::EigenvaluesFailed => "the eigenvalues could not be computed".into(),
    }
}

/// Runs every signal and controller of Tables 2-3.
pub fn reproduce() -> Result<Ming2018, ReproduceError> {
    let printed = plants::ming2018_printed();
    let printed_report = sanity_check(&printed, Some(plants::MING2018_STATED_DC_GAIN));
    let spec = ctx(
        "model repair",
        RepairSpec::new(
            plants::MING2018_STATED_DC_GAIN,
            plants::MING2018_REPAIR_MAX_RADIUS,
            0,
        ),
    )?;
    let repaired = ctx("model repair", repair_dc_gain_stable(&printed, &spec))?;
    let (dynamics, repair) = (repaired.model, repaired.report);
    let dc_gain = ctx("DC gain", dynamics.dc_gain())?;
    let setup = Setup {
        hysteresis: PrandtlIshlinskii::ming2018_table1(),
        dynamics,
        dc_gain,
        range: ctx("input range", InputRange::new(U_MIN_V, U_MAX_V))?,
    };

    let mut results = Vec::new();
    for (signal, published) in signals() {
        let per_period = (signal.period_s() / TS_S).round() as usize;
        let n = per_period * signal.periods();
        let r = signal.samples_v(n)?;
        let peak = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let run = |c: &mut dyn FnMut(&mut HammersteinPlant) -> Result<Tracking, ReproduceError>| {
            let mut plant = setup.plant();
            c(&mut plant).map(to_um)
        };
        let measure = |plant: &mut HammersteinPlant,
                       ctrl: &mut dyn crate::controller::Controller|
         -> Result<Tracking, ReproduceError> {
            let trace = ctx(
                "closed loop",
                run_closed_loop(plant, ctrl, &r, setup.range, TS_S),
            )?;
            Ok(trace.tracking(per_period))
        };
        let gain = setup.calibration_gain(peak);
        let without = run(&mut |p| {
            let mut c = ctx("open loop", OpenLoop::new(gain, None))?;
            measure(p, &mut c)
        })?;
        let ff = run(&mut |p| {
            let mut c = ctx("FF", OpenLoop::new(setup.dc_gain, Some(setup.ff()?)))?;
            measure(p, &mut c)
        })?;
        let mpc = run(&mut |p| measure(p, &mut setup.mpc_loop(false, false, false)?))?;
        let proposed = run(&mut |p| measure(p, &mut setup.mpc_loop(false, true, true)?))?;
        let mut fallbacks = 0;
        let mut constrained_run = |integral: bool, ff: bool| -> Result<Tracking, ReproduceError> {
            let mut plant = setup.plant();
            let mut c = setup.mpc_loop(true, integral, ff)?;
            let t = measure(&mut plant, &mut c)?;
            fallbacks += c.mpc().fallbacks();
            Ok(to_um(t))
        };
        let mpc_c = constrained_run(false, false)?;
        let proposed_c = constrained_run(true, true)?;
        results.push(SignalResult {
            signal,
            published,
            unconstrained: [without, ff, mpc, proposed],
            constrained: [mpc_c, proposed_c],
            qp_fallbacks: fallbacks,
        });
    }
    Ok(Ming2018 {
        printed_findings: printed_report.findings.iter().map(describe).collect(),
        printed_spectral_radius: printed_report.spectral_radius.unwrap_or(f64::NAN),
        printed_dc_gain: printed_report.dc_gain.unwrap_or(f64::NAN),
        repaired_spectral_radius: repair.spectral_radius,
        repaired_dc_gain: repair.dc_gain,
        repair_max_change: repair.max_abs_change,
        signals: results,
    })
}

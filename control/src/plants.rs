//! The papers' identified linear plants, exactly as printed, plus the repaired
//! 000 model that is consistent with its stated DC gain and stable.
//!
//! 000 (Ming et al. 2018) eq. (4) prints a 6th-order discrete model at 5 kHz whose
//! `A` has an eigenvalue at 1.00097 (unstable) and whose DC gain is -5.04, while
//! the text states `G(0.2jπ) = 0.84`; [`ming2018_repaired`] is the smallest change
//! of its denominator row that fixes both. 001 (Yang, Gu, Zhu 2014) eq. (19) prints
//! a 5th-order continuous model used at 20 kHz.

use crate::linear::{DiscreteSs, RepairSpec, TransferFunction, c2d_zoh, repair_dc_gain_stable};

pub use crate::linear::{Finding, SanityReport, sanity_check};

/// Sample time of 000's model: 5 kHz.
pub const MING2018_TS_S: f64 = 1.0 / 5000.0;

/// 000 §2.3.2: "the linear dynamics is a constant G(0.2jπ) = 0.84" at 0.1 Hz.
pub const MING2018_STATED_DC_GAIN: f64 = 0.84;

/// The pole radius the repair of 000 may not exceed.
pub const MING2018_REPAIR_MAX_RADIUS: f64 = 0.999;

/// Sample time of 001's experiments: 20 kHz.
pub const YANG2014_TS_S: f64 = 1.0 / 20000.0;

/// Eq. (4) of 000: `A_d` as printed (row-major).
const MING2018_AD: [[f64; 6]; 6] = [
    [3.236, -2.627, 1.401, -0.979, 0.4128, -0.321],
    [2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 2.0, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.25, 0.0],
];

/// Eq. (4) of 000: `B_d`.
const MING2018_BD: [f64; 6] = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0];

/// Eq. (4) of 000: `C_d`.
const MING2018_CD: [f64; 6] = [0.001362, 0.1425, -0.113, 0.06919, -0.002594, -0.09873];

/// 000 eq. (4) exactly as printed (`D_d = 0`, ts = 1/5000 s). Unstable; see the module doc.
pub fn ming2018_printed() -> DiscreteSs {
    DiscreteSs::new(
        MING2018_AD.iter().map(|r| r.to_vec()).collect(),
        MING2018_BD.to_vec(),
        MING2018_CD.to_vec(),
        0.0,
        MING2018_TS_S,
    )
    .expect("the printed constants form a valid 6th-order model")
}

/// 000 eq. (4) with the least-norm change of the first row of `A_d` that gives DC
/// gain [`MING2018_STATED_DC_GAIN`] and poles within [`MING2018_REPAIR_MAX_RADIUS`].
///
/// Every entry moves by at most 1.04e-4 (the printed values have 3-4 significant
/// digits, so this is within their rounding); the spectral radius becomes 0.99401.
pub fn ming2018_repaired() -> DiscreteSs {
    let spec = RepairSpec::new(MING2018_STATED_DC_GAIN, MING2018_REPAIR_MAX_RADIUS, 0)
        .expect("constant repair specification is valid");
    repair_dc_gain_stable(&ming2018_printed(), &spec)
        .expect("the printed model is repairable (covered by tests)")
        .model
}

/// 001 eq. (19), the nominal model `P_m(s)` as printed:
/// `-0.017996 (s - 1.214e5)(s² + 1095 s + 1.568e8)(s² - 2.111e4 s + 1.894e9) /
/// ((s + 6.208e4)(s² + 1.7e4 s + 1.053e8)(s² + 1005 s + 1.393e8))`.
pub fn yang2014_pm() -> TransferFunction {
    TransferFunction::from_factors(
        -0.017996,
        &[
            &[1.0, -1.214e5],
            &[1.0, 1095.0, 1.568e8],
            &[1.0, -2.111e4, 1.894e9],
        ],
        &[
            &[1.0, 6.208e4],
            &[1.0, 1.7e4, 1.053e8],
            &[1.0, 1005.0, 1.393e8],
        ],
    )
    .expect("the printed factors form a valid transfer function")
}

/// [`yang2014_pm`] discretised by ZOH at 20 kHz, from the balanced controllable
/// canonical realisation (the raw one has coefficients spanning 20 decades).
pub fn yang2014_pm_discrete() -> DiscreteSs {
    let ss = yang2014_pm()
        .to_state_space()
        .expect("P_m is biproper")
        .balanced();
    c2d_zoh(&ss, YANG2014_TS_S).expect("a stable 5th-order model discretises at 20 kHz")
}

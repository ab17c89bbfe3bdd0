//! Zero-order-hold discretisation of a continuous state-space model.

use nalgebra::DMatrix;
use thiserror::Error;

use super::continuous::ContinuousSs;
use super::ss::{DiscreteSs, SsError};

/// Why a model could not be discretised.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum C2dError {
    /// The sample time is not a positive finite number.
    #[error("field `ts_s`: {0} is not allowed (allowed: finite and > 0)")]
    SampleTime(f64),
    /// `A·ts_s` or `B·ts_s` overflows.
    #[error("field `ts_s`: {0} overflows A·ts_s (allowed: a sample time that keeps A·ts_s finite)")]
    Overflow(f64),
    /// The matrix exponential overflowed (`A·ts_s` far too large).
    #[error("the discretised model is not finite: {0}")]
    NotFinite(#[from] SsError),
}

/// ZOH discretisation: `exp([[A, B], [0, 0]]·ts_s) = [[Ad, Bd], [0, 1]]`, `Cd = C`, `Dd = D`.
///
/// The exponential of the augmented matrix gives `Bd = ∫₀^Ts e^{Aτ} dτ B` without
/// inverting `A`, so integrators and other poles at the origin are handled.
pub fn c2d_zoh(sys: &ContinuousSs, ts_s: f64) -> Result<DiscreteSs, C2dError> {
    if !(ts_s.is_finite() && ts_s > 0.0) {
        return Err(C2dError::SampleTime(ts_s));
    }
    let n = sys.order();
    let mut m = DMatrix::zeros(n + 1, n + 1);
    m.view_mut((0, 0), (n, n)).copy_from(&(sys.a() * ts_s));
    m.view_mut((0, n), (n, 1)).copy_from(&(sys.b() * ts_s));
    if m.iter().any(|x| !x.is_finite()) {
        return Err(C2dError::Overflow(ts_s));
    }
    let e = m.exp();
    let ad = e.view((0, 0), (n, n)).into_owned();
    let bd = e.view((0, n), (n, 1)).column(0).into_owned();
    Ok(DiscreteSs::from_matrices(&ad, &bd, sys.c(), sys.d(), ts_s)?)
}

//! Linear time-invariant SISO systems: discrete state space, continuous transfer
//! functions, ZOH discretisation, frequency response, poles, stability and margins.

mod ss;

pub use ss::{DiscreteSs, SsError, SsState};

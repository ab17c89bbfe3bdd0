//! Linear time-invariant SISO systems: discrete state space, continuous transfer
//! functions, ZOH discretisation, frequency response, poles, stability, margins,
//! plausibility checks and the minimal repair of published models.

mod continuous;
mod freq;
mod loop_parts;
mod margins;
mod padded;
mod poles;
pub mod poly;
mod repair;
mod sanity;
mod ss;
mod tf;
mod zoh;

pub use continuous::{ContinuousSs, ContinuousSsError};
pub use freq::{BodePoint, FreqResponse, LogSpaceError, bode, log_space};
pub use loop_parts::{DiscretePiTf, DiscreteZvTf, LoopPartError, PiTf, ZvTf, delay};
pub use margins::{
    Crossing, FreqGrid, LoopCrossings, MarginError, Margins, discrete_loop_crossings,
    discrete_loop_margins, loop_crossings, loop_margins,
};
pub use padded::{PADDED_MAX_ORDER, PaddedSs};
pub use poles::{EigError, eigenvalues};
pub use repair::{Repair, RepairError, RepairReport, RepairSpec, repair_dc_gain_stable};
pub use sanity::{DC_GAIN_REL_TOL, Finding, SanityReport, sanity_check};
pub use ss::{DiscreteSs, SsError, SsState};
pub use tf::{Mode, TfError, TransferFunction};
pub use zoh::{C2dError, c2d_zoh};

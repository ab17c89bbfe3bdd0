//! Shared test parts: a wrapper that lets any `control` controller run in the loop,
//! the 000 stage and controllers, and ring draining.

use control::controller::{
    Controller, IntegralCompensator, IntegralConfig, InverseMultiplicativeFf, Mpc, MpcConfig,
    MpcConstraints, MpcLoop,
};
use control::hysteresis::PrandtlIshlinskii;
use control::papers::ming2018::{KI, NC, NP, Q0, R0, TS_S};
use control::scenario::HammersteinPlant;
use realtime::{EngineLinks, LoopController, Sample};

/// Any controller, with a swap that keeps nothing (enough where no swap happens).
pub struct Plain<C>(pub C);

impl<C: Controller> Controller for Plain<C> {
    fn preview(&self) -> usize {
        self.0.preview()
    }
    fn step(&mut self, r: &[f64], y: f64) -> f64 {
        self.0.step(r, y)
    }
    fn reset(&mut self) {
        self.0.reset()
    }
}

impl<C: Controller + Send> LoopController for Plain<C> {
    fn adopt_state(&mut self, _old: &Self) {}
}

/// 000's stage: Table 1's P-I followed by the repaired eq-4 dynamics (5 kHz).
pub fn stage_000() -> HammersteinPlant {
    HammersteinPlant::new(
        Some(PrandtlIshlinskii::ming2018_table1()),
        control::plants::ming2018_repaired(),
    )
}

/// 000's FF + MPC + I with the paper's gains, optionally constrained (eq 25).
pub fn ff_mpc_i(constrained: bool) -> MpcLoop {
    let cfg = MpcConfig::new(NP, NC, Q0, R0).expect("paper gains");
    let constraints =
        constrained.then(|| MpcConstraints::new(0.0, 10.0, -0.1, 0.1).expect("paper bounds"));
    let mpc = Mpc::new(&control::plants::ming2018_repaired(), cfg, constraints).expect("mpc");
    let integral = IntegralCompensator::new(IntegralConfig::new(KI, TS_S).expect("ki"));
    let ff = InverseMultiplicativeFf::new(PrandtlIshlinskii::ming2018_table1()).expect("ff");
    MpcLoop::new(mpc, Some(integral), Some(ff.into())).expect("loop")
}

/// Every sample waiting in the ring.
pub fn drain<C>(links: &mut EngineLinks<C>) -> Vec<Sample> {
    let mut out = Vec::with_capacity(links.samples.slots());
    while let Ok(s) = links.samples.pop() {
        out.push(s);
    }
    out
}

//! One constructor for every backend: the run's code names a [`BackendSpec`] and gets
//! an [`AnyBackend`], the same `Backend` whichever stage is behind it.

use std::net::SocketAddr;

use control::model::Model;
use control::stage::SimulatedStage;

use crate::backend::{Backend, BackendError, Fault, LinkCounters};
use crate::comedi::{ComediBackend, ComediConfig};
use crate::replay::ReplayBackend;
use crate::sim::SimBackend;
use crate::udp::{UdpBackend, UdpOptions};

/// Which stage a run drives, with what each kind needs.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum BackendSpec {
    /// The simulated stage: a model with all its extensions (the "true" stage,
    /// e.g. the controller's model plus extra physics).
    Sim {
        /// The stage to simulate.
        stage: Model,
    },
    /// A device speaking the UDP lockstep protocol (docs/daq-udp.md).
    Udp {
        /// The device's address.
        addr: SocketAddr,
        /// Reply wait and start timeout.
        options: UdpOptions,
    },
    /// Readings from a recording, for dry runs.
    Replay {
        /// The recorded readings, one per tick.
        y: Vec<f64>,
        /// The recorded commands, to compare the loop's with.
        u_v: Option<Vec<f64>>,
    },
    /// A DAQ card through libcomedi.
    Comedi {
        /// The device file, e.g. `/dev/comedi0`.
        device: String,
        /// Channels and the sensor's scale.
        config: ComediConfig,
    },
}

/// Any backend, chosen at run time by [`AnyBackend::open`].
#[allow(clippy::large_enum_variant)]
pub enum AnyBackend {
    /// `sim`.
    Sim(SimBackend<SimulatedStage>),
    /// `udp://HOST:PORT`.
    Udp(UdpBackend),
    /// `replay:FILE`.
    Replay(ReplayBackend),
    /// `comedi:DEVICE`.
    Comedi(ComediBackend),
}

impl AnyBackend {
    /// Opens the backend `spec` names (a socket is connected, a device opened; nothing
    /// moves until the run starts).
    pub fn open(spec: BackendSpec) -> Result<Self, BackendError> {
        Ok(match spec {
            BackendSpec::Sim { stage } => {
                AnyBackend::Sim(SimBackend::new(SimulatedStage::new(&stage)))
            }
            BackendSpec::Udp { addr, options } => {
                AnyBackend::Udp(UdpBackend::connect(addr, options)?)
            }
            BackendSpec::Replay { y, u_v } => AnyBackend::Replay(ReplayBackend::new(y, u_v)?),
            BackendSpec::Comedi { device, config } => {
                AnyBackend::Comedi(ComediBackend::open(&device, config)?)
            }
        })
    }
}

macro_rules! each {
    ($self:ident, $b:ident => $e:expr) => {
        match $self {
            AnyBackend::Sim($b) => $e,
            AnyBackend::Udp($b) => $e,
            AnyBackend::Replay($b) => $e,
            AnyBackend::Comedi($b) => $e,
        }
    };
}

impl Backend for AnyBackend {
    fn describe(&self) -> String {
        each!(self, b => b.describe())
    }

    fn start(&mut self, ts_s: f64) -> Result<(), BackendError> {
        each!(self, b => b.start(ts_s))
    }

    #[inline]
    fn read(&mut self, seq: u64) -> Result<f64, Fault> {
        each!(self, b => b.read(seq))
    }

    #[inline]
    fn write(&mut self, seq: u64, u_v: f64) -> Result<(), Fault> {
        each!(self, b => b.write(seq, u_v))
    }

    fn stop(&mut self, u_safe_v: f64) {
        each!(self, b => b.stop(u_safe_v))
    }

    fn link_counters(&self) -> LinkCounters {
        each!(self, b => b.link_counters())
    }
}

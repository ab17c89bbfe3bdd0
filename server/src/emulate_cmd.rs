//! `piezolab emulate`: a stage over UDP. A model (plus extra physics it lacks) runs as
//! `control::stage::SimulatedStage` and answers the lockstep protocol of
//! `docs/daq-udp.md` as a DAQ box would, so the loop can be tested against a "true
//! stage" in another process, with dead-device and lossy-link modes.

use anyhow::{Context, Result, bail};
use clap::Args;
use control::model::extra::{extra_physics_from_json, format_extra_physics, parse_extra_physics};
use control::model::{ExtensionSpec, Model};
use control::scenario::Plant;
use control::stage::SimulatedStage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use realtime::udp::protocol::{FLAG_CLAMPED, MAX_LEN, Message, decode, encode};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::cli_common::read_model;

/// Largest gap of missing commands the emulator fills by holding the output.
const MAX_GAP: u64 = 1_000_000;

/// Arguments of `piezolab emulate`.
#[derive(Debug, Args)]
pub struct EmulateArgs {
    /// Address to listen on, e.g. 127.0.0.1:9000 (port 0: any free port; the
    /// address is printed as `listening on ADDR` when ready).
    #[arg(long)]
    listen: SocketAddr,
    /// The model file of the stage.
    #[arg(long)]
    model: PathBuf,
    /// Physics the stage has beyond the model: a JSON file holding an array of
    /// extension objects, or the inline form, e.g.
    /// `creep:tau_s=2,gain=0.05;sensor_noise:rms=0.01,seed=1`.
    #[arg(long)]
    extra_physics: Option<String>,
    /// Reply to no command from this sequence number on (a dead device).
    #[arg(long)]
    drop_from_seq: Option<u64>,
    /// Drop each reply with this probability, 0..=1 (a lossy link).
    #[arg(long, default_value_t = 0.0)]
    loss_probability: f64,
    /// Seed of the random reply losses.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Reads `--extra-physics`: a JSON file if `spec` names one, else the inline form.
pub fn read_extra_physics(spec: &str) -> Result<Vec<ExtensionSpec>> {
    let path = Path::new(spec);
    if path.is_file() {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the extra physics file {spec}"))?;
        return extra_physics_from_json(&text)
            .with_context(|| format!("in the extra physics file {spec}"));
    }
    if spec.ends_with(".json") {
        bail!(
            "option `--extra-physics`: no file {spec} (allowed: a JSON file or `kind:key=value,...`)"
        );
    }
    parse_extra_physics(spec).context("option `--extra-physics`")
}

/// What the emulator counts; printed when it stops.
#[derive(Debug, Default)]
struct Counts {
    starts: u64,
    commands: u64,
    replies: u64,
    dropped: u64,
    repeated: u64,
    malformed: u64,
    ignored: u64,
}

/// The device: the stage, the current run and the fault modes.
struct Emulator {
    stage: SimulatedStage,
    u_range: (f64, f64),
    client: Option<SocketAddr>,
    session: u16,
    next_seq: u64,
    last_u: f64,
    last_reply: Option<Message>,
    t0: Instant,
    drop_from_seq: Option<u64>,
    loss_probability: f64,
    rng: ChaCha8Rng,
    counts: Counts,
}

/// What to do after one datagram.
enum Action {
    /// Send this to the sender.
    Send(Message),
    /// Nothing.
    Nothing,
    /// The run is over: exit.
    Stop(f64),
}

impl Emulator {
    fn elapsed_ns(&self) -> u64 {
        u64::try_from(self.t0.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }

    /// True if the reply to command `seq` is to be lost.
    fn drops(&mut self, seq: u64) -> bool {
        let dead = self.drop_from_seq.is_some_and(|d| seq >= d);
        let lost = self.loss_probability > 0.0 && self.rng.random_bool(self.loss_probability);
        dead || lost
    }

    /// Applies one command to the stage and forms its reply.
    fn command(&mut self, seq: u64, u_v: f64) -> Message {
        // Missing commands: the DAC holds its output for their samples.
        for _ in self.next_seq..seq {
            self.stage.apply(self.last_u);
        }
        let u = u_v.clamp(self.u_range.0, self.u_range.1);
        let flags = if u == u_v { 0 } else { FLAG_CLAMPED };
        self.stage.apply(u);
        self.last_u = u;
        self.next_seq = seq + 1;
        self.counts.commands += 1;
        let reply = Message::Reply {
            session: self.session,
            flags,
            seq,
            y: self.stage.measure(),
            device_time_ns: self.elapsed_ns(),
        };
        self.last_reply = Some(reply);
        reply
    }

    fn handle(&mut self, bytes: &[u8], from: SocketAddr) -> Action {
        let msg = match decode(bytes) {
            Ok(m) => m,
            Err(_) => {
                self.counts.malformed += 1;
                return Action::Nothing;
            }
        };
        let (from_client, current) = (self.client == Some(from), self.session);
        let ours = |session: u16| from_client && session == current;
        match msg {
            Message::Start { session, .. } => {
                self.client = Some(from);
                self.session = session;
                self.stage.reset();
                self.next_seq = 0;
                self.last_u = 0.0;
                self.last_reply = None;
                self.t0 = Instant::now();
                self.counts.starts += 1;
                Action::Send(Message::Ready {
                    session,
                    flags: 0,
                    y: self.stage.measure(),
                    device_time_ns: 0,
                })
            }
            Message::Command { session, seq, u_v } if ours(session) => {
                let reply =
                    if seq >= self.next_seq && seq - self.next_seq <= MAX_GAP && seq < u64::MAX {
                        self.command(seq, u_v)
                    } else if seq.checked_add(1) == Some(self.next_seq)
                        && let Some(r) = self.last_reply
                    {
                        self.counts.repeated += 1;
                        r
                    } else {
                        self.counts.ignored += 1;
                        return Action::Nothing;
                    };
                if self.drops(seq) {
                    self.counts.dropped += 1;
                    Action::Nothing
                } else {
                    self.counts.replies += 1;
                    Action::Send(reply)
                }
            }
            Message::Stop {
                session, u_safe_v, ..
            } if ours(session) => Action::Stop(u_safe_v),
            // Commands of another host or run, and device-bound types.
            _ => {
                self.counts.ignored += 1;
                Action::Nothing
            }
        }
    }
}

/// Runs `emulate` until a `STOP` arrives (or the process is killed).
pub fn run(a: &EmulateArgs) -> Result<()> {
    if !(0.0..=1.0).contains(&a.loss_probability) {
        bail!(
            "option `--loss-probability`: {} is not allowed (allowed: 0..=1)",
            a.loss_probability
        );
    }
    let model = read_model(&a.model)?;
    let extra = match &a.extra_physics {
        Some(spec) => read_extra_physics(spec)?,
        None => Vec::new(),
    };
    let stage_model: Model = model
        .with_extra(&extra)
        .context("the model with the extra physics")?;
    let socket =
        UdpSocket::bind(a.listen).with_context(|| format!("binding udp://{}", a.listen))?;
    let local = socket.local_addr().context("the bound address")?;
    let mut emu = Emulator {
        stage: SimulatedStage::new(&stage_model),
        u_range: stage_model.input_range(),
        client: None,
        session: 0,
        next_seq: 0,
        last_u: 0.0,
        last_reply: None,
        t0: Instant::now(),
        drop_from_seq: a.drop_from_seq,
        loss_probability: a.loss_probability,
        rng: ChaCha8Rng::seed_from_u64(a.seed),
        counts: Counts::default(),
    };
    if !extra.is_empty() {
        say!("extra physics: {}", format_extra_physics(&extra));
    }
    say!("listening on {local}");
    let mut rx = [0u8; 2 * MAX_LEN];
    let mut tx = [0u8; MAX_LEN];
    let u_safe = loop {
        let (n, from) = socket.recv_from(&mut rx).context("receiving")?;
        match emu.handle(&rx[..n], from) {
            Action::Send(m) => {
                let len = encode(&m, &mut tx);
                // A host that went away is not the emulator's error.
                let _ = socket.send_to(&tx[..len], from);
            }
            Action::Nothing => {}
            Action::Stop(u) => break u,
        }
    };
    let c = &emu.counts;
    say!(
        "stopped (output to {u_safe} V): {} starts, {} commands, {} replies, {} dropped, {} repeated, {} malformed, {} ignored",
        c.starts,
        c.commands,
        c.replies,
        c.dropped,
        c.repeated,
        c.malformed,
        c.ignored
    );
    Ok(())
}

//! `piezolab emulate`: a stage over UDP. A model (plus extra physics it lacks) runs as
//! `control::stage::SimulatedStage` and answers the lockstep protocol of
//! `docs/daq-udp.md` as a DAQ box would, so the loop can be tested against a "true
//! stage" in another process, with dead-device and lossy-link modes.
//!
//! It keeps the protocol's watchdog: a socket read timeout wakes it when no command
//! has come within the run's `watchdog_ns`, and it then applies the run's safe output
//! to the stage, holds it and waits for a new `START`. `--record FILE` writes what it
//! applied (`t,u_applied,y`), flushed every 10 ms and at once after every safe-output
//! row, so the file shows where the output went even if the host was killed.

use anyhow::{Context, Result, bail};
use clap::Args;
use control::model::extra::{extra_physics_from_json, format_extra_physics, parse_extra_physics};
use control::model::{ExtensionSpec, Model};
use control::scenario::Plant;
use control::stage::SimulatedStage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use realtime::udp::protocol::{FLAG_CLAMPED, MAX_LEN, Message, decode, encode};
use std::fs::File;
use std::io::{BufWriter, ErrorKind, Write as _};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::cli_common::read_model;

/// Largest gap of missing commands the emulator fills by holding the output.
const MAX_GAP: u64 = 1_000_000;

/// How long a recorded row may wait in the buffer before it is written out.
const FLUSH_EVERY: Duration = Duration::from_millis(10);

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
    /// Write what the device applied to this CSV file: `t,u_applied,y` (s since
    /// START on the emulator's clock, V, output unit), one row per applied command
    /// and one when the watchdog or a STOP applies the safe output.
    #[arg(long)]
    record: Option<PathBuf>,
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
    watchdog_trips: u64,
}

/// The `--record` file: rows buffered, written out every [`FLUSH_EVERY`] and at once
/// after a safe-output row.
struct Recorder {
    out: BufWriter<File>,
    /// Rows not yet written out.
    dirty: bool,
    last_flush: Instant,
}

impl Recorder {
    fn create(path: &Path) -> Result<Self> {
        let file = File::create(path)
            .with_context(|| format!("option `--record`: creating {}", path.display()))?;
        let mut r = Self {
            out: BufWriter::new(file),
            dirty: true,
            last_flush: Instant::now(),
        };
        writeln!(r.out, "t,u_applied,y")?;
        r.flush()?;
        Ok(r)
    }

    /// One row; written out if the last flush is [`FLUSH_EVERY`] ago.
    fn row(&mut self, t_s: f64, u_v: f64, y: f64) -> Result<()> {
        writeln!(self.out, "{t_s},{u_v},{y}")?;
        self.dirty = true;
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        self.out.flush().context("writing the --record file")?;
        self.dirty = false;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// How long until buffered rows are due to be written out; `None` if none wait.
    fn due_in(&self) -> Option<Duration> {
        self.dirty
            .then(|| FLUSH_EVERY.saturating_sub(self.last_flush.elapsed()))
    }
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
    /// The run's watchdog and safe output, from its START.
    watchdog: Duration,
    u_safe: f64,
    /// When the last command of the run was accepted: the watchdog is armed. `None`
    /// before the first command, after a trip, and outside a run.
    armed_at: Option<Instant>,
    /// The watchdog ended the run: its later commands are ignored.
    tripped: bool,
    drop_from_seq: Option<u64>,
    loss_probability: f64,
    rng: ChaCha8Rng,
    recorder: Option<Recorder>,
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

    /// Records a row `t,u,y` at the device's time now, if `--record` was given.
    fn record(&mut self, u_v: f64, y: f64, safe: bool) -> Result<()> {
        let t_s = self.t0.elapsed().as_secs_f64();
        if let Some(r) = self.recorder.as_mut() {
            r.row(t_s, u_v, y)?;
            if safe {
                r.flush()?;
            }
        }
        Ok(())
    }

    /// Drives the output to `u_v` (a STOP or the watchdog): one sample of the stage
    /// with it, then held; recorded and written out at once.
    fn apply_safe(&mut self, u_v: f64) -> Result<()> {
        self.stage.apply(u_v);
        self.last_u = u_v;
        self.armed_at = None;
        let y = self.stage.measure();
        self.record(u_v, y, true)
    }

    /// When the watchdog trips if no command comes.
    fn deadline(&self) -> Option<Instant> {
        self.armed_at.map(|t| t + self.watchdog)
    }

    /// The socket's read timeout: until the watchdog's deadline or the recorder's
    /// next flush, whichever is first (at least 1 µs); `None`: wait for ever.
    fn read_timeout(&self) -> Option<Duration> {
        let watchdog = self
            .deadline()
            .map(|d| d.saturating_duration_since(Instant::now()));
        let flush = self.recorder.as_ref().and_then(Recorder::due_in);
        let t = match (watchdog, flush) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        t.map(|t| t.max(Duration::from_micros(1)))
    }

    /// Trips the watchdog if its deadline has passed, and writes out rows that are due.
    fn check_time(&mut self) -> Result<()> {
        if let (Some(deadline), Some(armed_at)) = (self.deadline(), self.armed_at)
            && Instant::now() >= deadline
        {
            self.trip(armed_at)?;
        }
        if let Some(r) = self.recorder.as_mut()
            && r.due_in() == Some(Duration::ZERO)
        {
            r.flush()?;
        }
        Ok(())
    }

    /// No command since `armed_at` for the watchdog's time: the output to the safe
    /// value, the run over.
    fn trip(&mut self, armed_at: Instant) -> Result<()> {
        self.tripped = true;
        self.counts.watchdog_trips += 1;
        let silent = armed_at.elapsed();
        let u_safe = self.u_safe;
        self.apply_safe(u_safe)?;
        say!(
            "watchdog tripped: no command for {:.3} ms after seq {} (watchdog {:.3} ms); output to {u_safe} V",
            silent.as_secs_f64() * 1e3,
            self.next_seq.saturating_sub(1),
            self.watchdog.as_secs_f64() * 1e3
        );
        Ok(())
    }

    /// True if the reply to command `seq` is to be lost.
    fn drops(&mut self, seq: u64) -> bool {
        let dead = self.drop_from_seq.is_some_and(|d| seq >= d);
        let lost = self.loss_probability > 0.0 && self.rng.random_bool(self.loss_probability);
        dead || lost
    }

    /// Applies one command to the stage and forms its reply.
    fn command(&mut self, seq: u64, u_v: f64) -> Result<Message> {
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
        let y = self.stage.measure();
        let reply = Message::Reply {
            session: self.session,
            flags,
            seq,
            y,
            device_time_ns: self.elapsed_ns(),
        };
        self.last_reply = Some(reply);
        self.record(u, y, false)?;
        Ok(reply)
    }

    /// A new run: the stage at rest with the output at the safe value, the watchdog
    /// disarmed until the first command.
    fn start(&mut self, session: u16, from: SocketAddr, watchdog_ns: u64, u_safe_v: f64) {
        self.client = Some(from);
        self.session = session;
        self.stage.reset();
        self.next_seq = 0;
        self.last_u = u_safe_v;
        self.last_reply = None;
        self.t0 = Instant::now();
        self.watchdog = Duration::from_nanos(watchdog_ns);
        self.u_safe = u_safe_v;
        self.armed_at = None;
        self.tripped = false;
        self.counts.starts += 1;
    }

    fn handle(&mut self, bytes: &[u8], from: SocketAddr) -> Result<Action> {
        let msg = match decode(bytes) {
            Ok(m) => m,
            Err(_) => {
                self.counts.malformed += 1;
                return Ok(Action::Nothing);
            }
        };
        let (from_client, current) = (self.client == Some(from), self.session);
        let ours = |session: u16| from_client && session == current;
        Ok(match msg {
            Message::Start {
                session,
                watchdog_ns,
                u_safe_v,
                ..
            } => {
                self.start(session, from, watchdog_ns, u_safe_v);
                Action::Send(Message::Ready {
                    session,
                    flags: 0,
                    y: self.stage.measure(),
                    device_time_ns: 0,
                })
            }
            Message::Command { session, seq, u_v } if ours(session) && !self.tripped => {
                self.on_command(seq, u_v)?
            }
            Message::Stop {
                session, u_safe_v, ..
            } if ours(session) => {
                self.apply_safe(u_safe_v)?;
                Action::Stop(u_safe_v)
            }
            // Commands of another host or run, of a run the watchdog ended, and
            // device-bound types.
            _ => {
                self.counts.ignored += 1;
                Action::Nothing
            }
        })
    }

    /// A command of the current run: applied if new, answered again if repeated (both
    /// re-arm the watchdog), ignored if older.
    fn on_command(&mut self, seq: u64, u_v: f64) -> Result<Action> {
        let reply = if seq >= self.next_seq && seq - self.next_seq <= MAX_GAP && seq < u64::MAX {
            self.command(seq, u_v)?
        } else if seq.checked_add(1) == Some(self.next_seq)
            && let Some(r) = self.last_reply
        {
            self.counts.repeated += 1;
            r
        } else {
            self.counts.ignored += 1;
            return Ok(Action::Nothing);
        };
        self.armed_at = Some(Instant::now());
        Ok(if self.drops(seq) {
            self.counts.dropped += 1;
            Action::Nothing
        } else {
            self.counts.replies += 1;
            Action::Send(reply)
        })
    }
}

/// Runs `emulate` until a `STOP` arrives (or the process is killed); a watchdog trip
/// ends the run but not the emulator.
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
        watchdog: Duration::MAX,
        u_safe: 0.0,
        armed_at: None,
        tripped: false,
        drop_from_seq: a.drop_from_seq,
        loss_probability: a.loss_probability,
        rng: ChaCha8Rng::seed_from_u64(a.seed),
        recorder: a.record.as_deref().map(Recorder::create).transpose()?,
        counts: Counts::default(),
    };
    if !extra.is_empty() {
        say!("extra physics: {}", format_extra_physics(&extra));
    }
    say!("listening on {local}");
    let u_safe = serve(&socket, &mut emu)?;
    let c = &emu.counts;
    say!(
        "stopped (output to {u_safe} V): {} starts, {} commands, {} replies, {} dropped, {} repeated, {} malformed, {} ignored, {} watchdog trips",
        c.starts,
        c.commands,
        c.replies,
        c.dropped,
        c.repeated,
        c.malformed,
        c.ignored,
        c.watchdog_trips
    );
    Ok(())
}

/// Answers datagrams until a `STOP`, waking for the watchdog and the recorder's
/// flushes; returns the `STOP`'s safe output.
fn serve(socket: &UdpSocket, emu: &mut Emulator) -> Result<f64> {
    let mut rx = [0u8; 2 * MAX_LEN];
    let mut tx = [0u8; MAX_LEN];
    loop {
        socket
            .set_read_timeout(emu.read_timeout())
            .context("setting the socket's read timeout")?;
        match socket.recv_from(&mut rx) {
            Ok((n, from)) => match emu.handle(&rx[..n], from)? {
                Action::Send(m) => {
                    let len = encode(&m, &mut tx);
                    // A host that went away is not the emulator's error.
                    let _ = socket.send_to(&tx[..len], from);
                }
                Action::Nothing => {}
                Action::Stop(u) => return Ok(u),
            },
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) => return Err(e).context("receiving"),
        }
        // Also after a datagram: a stream of foreign or malformed ones must not hold
        // the watchdog off.
        emu.check_time()?;
    }
}

//! A stage behind UDP: [`UdpBackend`] speaks the lockstep protocol of
//! `docs/daq-udp.md` ([`protocol`]) to a DAQ box or to `piezolab emulate`.
//!
//! `start` opens a run (`START` with the device's watchdog and the safe output, then
//! `READY` with y(0)) and may block up to its timeout; `read` and `write` are one
//! datagram each, on a non-blocking socket with buffers allocated in `connect`, so a
//! tick never allocates. `read(k)` drains the socket up to the reply to command k − 1,
//! discarding (and counting) stale and malformed datagrams, and polls for at most
//! `reply_wait_us` before it gives up with [`Fault::NoReply`]. A backend dropped in a
//! run (a panic, an early return) sends `STOP` with the safe output; a killed process
//! sends nothing, and the device's watchdog takes the output to the safe value.

pub mod protocol;

use std::io::ErrorKind;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use crate::backend::{Backend, BackendError, Fault, LinkCounters};
use protocol::{MAX_LEN, Message, decode, encode};

/// `EINVAL`: the code [`UdpBackend::write`] reports for a non-finite command.
const EINVAL: i32 = 22;

/// How often `start` re-sends `START` while it waits for `READY`.
const START_RESEND: Duration = Duration::from_millis(50);

/// The device watchdog a run asks for unless told otherwise, in sample periods.
pub const DEFAULT_WATCHDOG_PERIODS: u32 = 20;

/// The allowed device watchdogs, in sample periods.
pub const WATCHDOG_PERIODS: std::ops::RangeInclusive<u32> = 2..=100_000;

/// Settings of a [`UdpBackend`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UdpOptions {
    /// How long `read` waits for the reply of a tick, µs (`1..=1_000_000`).
    pub reply_wait_us: u64,
    /// How long `start` waits for `READY`, ms (`1..=60_000`).
    pub start_timeout_ms: u64,
    /// The device's watchdog, in sample periods ([`WATCHDOG_PERIODS`], normally
    /// [`DEFAULT_WATCHDOG_PERIODS`]): `START` asks the device to go to the safe output
    /// when no command has arrived for this many periods.
    pub watchdog_periods: u32,
    /// The safe output, V (finite): sent in `START` (the output before the first
    /// command and after a watchdog trip) and in the `STOP` of a dropped backend. The
    /// run's `SafetyLimits::safe_output_v`.
    pub safe_output_v: f64,
}

impl UdpOptions {
    /// Every setting in its range, or the first that is not, named.
    fn check(&self) -> Result<(), BackendError> {
        let refuse = |field, value: String, allowed: &str| {
            Err(BackendError::Config {
                field,
                message: format!("{value} is not allowed (allowed: {allowed})"),
            })
        };
        if !(1..=1_000_000).contains(&self.reply_wait_us) {
            return refuse(
                "reply_wait_us",
                self.reply_wait_us.to_string(),
                "1..=1000000",
            );
        }
        if !(1..=60_000).contains(&self.start_timeout_ms) {
            return refuse(
                "start_timeout_ms",
                self.start_timeout_ms.to_string(),
                "1..=60000",
            );
        }
        if !WATCHDOG_PERIODS.contains(&self.watchdog_periods) {
            return refuse(
                "watchdog_periods",
                self.watchdog_periods.to_string(),
                "2..=100000",
            );
        }
        if !self.safe_output_v.is_finite() {
            return refuse("safe_output_v", self.safe_output_v.to_string(), "finite");
        }
        Ok(())
    }
}

/// The host side of the UDP lockstep protocol.
#[derive(Debug)]
pub struct UdpBackend {
    socket: UdpSocket,
    peer: SocketAddr,
    options: UdpOptions,
    reply_wait: Duration,
    session: u16,
    /// y(0) from `READY`; `None` before `start`.
    y0: Option<f64>,
    /// The number of commands sent in this run.
    sent: u64,
    /// The flags of the last accepted reading.
    last_flags: u16,
    /// The last safe output known: the options', then the last `stop`'s.
    safe_v: f64,
    /// A run is open: `START` was sent and `stop` has not run since.
    open: bool,
    counters: LinkCounters,
    rx: [u8; 2 * MAX_LEN],
    tx: [u8; MAX_LEN],
}

fn io_error(context: String) -> impl FnOnce(std::io::Error) -> BackendError {
    move |source| BackendError::Io { context, source }
}

fn fault(e: &std::io::Error) -> Fault {
    Fault::Io(e.raw_os_error().unwrap_or(-1))
}

impl UdpBackend {
    /// A socket connected to the device at `addr`; nothing is sent until `start`.
    pub fn connect(addr: SocketAddr, options: UdpOptions) -> Result<Self, BackendError> {
        options.check()?;
        let local: SocketAddr = match addr {
            SocketAddr::V4(_) => (Ipv4Addr::UNSPECIFIED, 0).into(),
            SocketAddr::V6(_) => (Ipv6Addr::UNSPECIFIED, 0).into(),
        };
        let socket = UdpSocket::bind(local).map_err(io_error(format!("binding {local}")))?;
        socket
            .connect(addr)
            .map_err(io_error(format!("connecting to udp://{addr}")))?;
        socket
            .set_nonblocking(true)
            .map_err(io_error("making the socket non-blocking".into()))?;
        // A different session for every process and run, so that replies of an
        // earlier run (of this or another host) are told apart.
        let seed = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos())
            ^ std::process::id();
        Ok(Self {
            socket,
            peer: addr,
            options,
            reply_wait: Duration::from_micros(options.reply_wait_us),
            session: seed as u16,
            y0: None,
            sent: 0,
            last_flags: 0,
            safe_v: options.safe_output_v,
            open: false,
            counters: LinkCounters::default(),
            rx: [0; 2 * MAX_LEN],
            tx: [0; MAX_LEN],
        })
    }

    /// The device's address.
    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    /// The session of the current run.
    pub fn session(&self) -> u16 {
        self.session
    }

    /// The flags of the last reading (`protocol::FLAG_CLAMPED`: the device clamped the command).
    pub fn last_flags(&self) -> u16 {
        self.last_flags
    }

    /// The device watchdog `START` asks for at sample time `ts_s`, ns: the options'
    /// periods times `ts_s`, at least 1 ns.
    pub fn watchdog_ns(&self, ts_s: f64) -> u64 {
        let ns = (f64::from(self.options.watchdog_periods) * ts_s * 1e9).round();
        // `as` saturates: an absurd sample time gives the longest watchdog.
        (ns as u64).max(1)
    }

    fn send(&mut self, msg: &Message) -> Result<(), std::io::Error> {
        let n = encode(msg, &mut self.tx);
        self.socket.send(&self.tx[..n]).map(|_| ())
    }

    /// One datagram if one is waiting: `Ok(None)` when the socket is empty.
    fn try_recv(&mut self) -> Result<Option<Result<Message, ()>>, std::io::Error> {
        match self.socket.recv(&mut self.rx) {
            Ok(n) => Ok(Some(decode(&self.rx[..n]).map_err(|_| ()))),
            // The device's port was closed (an ICMP error for an earlier send): the
            // same as no reply.
            Err(e)
                if e.kind() == ErrorKind::WouldBlock
                    || e.kind() == ErrorKind::ConnectionRefused =>
            {
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    /// Reads and discards everything waiting (before a run).
    fn drain(&mut self) {
        while let Ok(Some(_)) = self.try_recv() {}
    }

    /// Sends `STOP` at the last safe output known; best effort, as the device's
    /// watchdog covers a lost `STOP`.
    fn send_stop(&mut self) {
        let msg = Message::Stop {
            session: self.session,
            seq: self.sent,
            u_safe_v: self.safe_v,
        };
        let _ = self.send(&msg);
    }
}

impl Drop for UdpBackend {
    /// A run still open (`stop` never ran: a panic, an early return) is stopped at the
    /// last safe output known; after `stop`, nothing more is sent.
    fn drop(&mut self) {
        if self.open {
            self.send_stop();
        }
    }
}

impl Backend for UdpBackend {
    fn describe(&self) -> String {
        format!("udp://{}", self.peer)
    }

    fn start(&mut self, ts_s: f64) -> Result<(), BackendError> {
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(BackendError::Config {
                field: "ts_s",
                message: format!("{ts_s} is not allowed (allowed: finite and > 0)"),
            });
        }
        self.drain();
        self.session = self.session.wrapping_add(1);
        self.y0 = None;
        self.sent = 0;
        self.counters = LinkCounters::default();
        let start = Message::Start {
            session: self.session,
            ts_s,
            watchdog_ns: self.watchdog_ns(ts_s),
            u_safe_v: self.safe_v,
        };
        // From the first START on, the device may hold a run of ours.
        self.open = true;
        let timeout = Duration::from_millis(self.options.start_timeout_ms);
        let t0 = Instant::now();
        let mut last_sent: Option<Instant> = None;
        loop {
            let now = Instant::now();
            if now.duration_since(t0) > timeout {
                return Err(BackendError::Unavailable(format!(
                    "udp://{}: no READY within {} ms (is the device or `piezolab emulate` listening there?)",
                    self.peer, self.options.start_timeout_ms
                )));
            }
            if last_sent.is_none_or(|t| now.duration_since(t) >= START_RESEND) {
                self.send(&start)
                    .map_err(io_error(format!("sending START to udp://{}", self.peer)))?;
                last_sent = Some(now);
            }
            match self
                .try_recv()
                .map_err(io_error(format!("receiving from udp://{}", self.peer)))?
            {
                Some(Ok(Message::Ready {
                    session, flags, y, ..
                })) if session == self.session => {
                    self.y0 = Some(y);
                    self.last_flags = flags;
                    return Ok(());
                }
                Some(Ok(_)) => self.counters.stale += 1,
                Some(Err(())) => self.counters.malformed += 1,
                None => std::thread::sleep(Duration::from_micros(100)),
            }
        }
    }

    fn read(&mut self, seq: u64) -> Result<f64, Fault> {
        if seq == 0 {
            return self.y0.ok_or(Fault::NoReply);
        }
        let want = seq - 1;
        let mut deadline: Option<Instant> = None;
        loop {
            match self.try_recv() {
                Ok(Some(Ok(Message::Reply {
                    session,
                    flags,
                    seq: s,
                    y,
                    ..
                }))) if session == self.session && s == want => {
                    self.last_flags = flags;
                    return Ok(y);
                }
                // Older replies, other sessions, a second READY, host-bound types,
                // and replies to commands not sent yet.
                Ok(Some(Ok(_))) => self.counters.stale += 1,
                Ok(Some(Err(()))) => self.counters.malformed += 1,
                Ok(None) => {
                    let now = Instant::now();
                    let end = *deadline.get_or_insert(now + self.reply_wait);
                    if now >= end {
                        self.counters.lost += 1;
                        return Err(Fault::NoReply);
                    }
                    // Let the device (on a shared core, the emulator) run.
                    std::thread::yield_now();
                }
                Err(e) => return Err(fault(&e)),
            }
        }
    }

    fn write(&mut self, seq: u64, u_v: f64) -> Result<(), Fault> {
        if !u_v.is_finite() {
            return Err(Fault::Io(EINVAL));
        }
        let msg = Message::Command {
            session: self.session,
            seq,
            u_v,
        };
        self.send(&msg).map_err(|e| fault(&e))?;
        self.sent = seq + 1;
        Ok(())
    }

    fn stop(&mut self, u_safe_v: f64) {
        if u_safe_v.is_finite() {
            self.safe_v = u_safe_v;
        }
        self.send_stop();
        self.open = false;
        self.y0 = None;
    }

    fn link_counters(&self) -> LinkCounters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::thread;

    /// What the fake device does with command k.
    #[derive(Clone, Copy)]
    enum Act {
        /// Reply y = 2 u.
        Reply,
        /// Send a stale duplicate of the previous reply, a malformed datagram, a
        /// reply of another session, then the right reply.
        Noise,
        /// Do not reply.
        Drop,
        /// Reply late: hold the reply until the next command, which the host sends only
        /// once it has given up on this reply, and send it just before that command's.
        Late,
    }

    /// A device on a loopback socket that answers START and acts on commands by `plan(k)`.
    fn fake_device(
        plan: fn(u64) -> Act,
        commands: u64,
    ) -> (SocketAddr, thread::JoinHandle<Vec<f64>>) {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = sock.local_addr().unwrap();
        let h = thread::spawn(move || {
            let mut buf = [0u8; 64];
            let mut out = [0u8; MAX_LEN];
            let mut got = Vec::new();
            let mut session = 0;
            let mut previous: Option<Message> = None;
            let mut held: Option<Message> = None;
            loop {
                let (n, from) = sock.recv_from(&mut buf).unwrap();
                match decode(&buf[..n]).unwrap() {
                    Message::Start { session: s, .. } => {
                        session = s;
                        let m = Message::Ready {
                            session,
                            flags: 0,
                            y: -1.0,
                            device_time_ns: 0,
                        };
                        let n = encode(&m, &mut out);
                        sock.send_to(&out[..n], from).unwrap();
                    }
                    Message::Command { seq, u_v, .. } => {
                        got.push(u_v);
                        if let Some(late) = held.take() {
                            let n = encode(&late, &mut out);
                            sock.send_to(&out[..n], from).unwrap();
                        }
                        let reply = Message::Reply {
                            session,
                            flags: 0,
                            seq,
                            y: 2.0 * u_v,
                            device_time_ns: seq,
                        };
                        let send = |m: &Message, out: &mut [u8; MAX_LEN]| {
                            let n = encode(m, out);
                            sock.send_to(&out[..n], from).unwrap();
                        };
                        match plan(seq) {
                            Act::Reply => send(&reply, &mut out),
                            Act::Noise => {
                                if let Some(p) = previous {
                                    send(&p, &mut out);
                                }
                                sock.send_to(&[0x50, 0x5A, 9, 4], from).unwrap();
                                let n = encode(&reply, &mut out);
                                // Same bytes with another session.
                                let mut foreign = out;
                                foreign[6] ^= 0x55;
                                sock.send_to(&foreign[..n], from).unwrap();
                                send(&reply, &mut out);
                            }
                            Act::Drop => {}
                            Act::Late => held = Some(reply),
                        }
                        previous = Some(reply);
                    }
                    Message::Stop { .. } => return got,
                    _ => {}
                }
                if got.len() as u64 > commands {
                    return got;
                }
            }
        });
        (addr, h)
    }

    /// A reply wait far longer than a loaded machine can stall the device's thread: only
    /// the replies the plan withholds count as missing.
    fn options() -> UdpOptions {
        UdpOptions {
            reply_wait_us: 300_000,
            start_timeout_ms: 2000,
            watchdog_periods: DEFAULT_WATCHDOG_PERIODS,
            safe_output_v: 0.0,
        }
    }

    #[test]
    fn lockstep_reads_the_reply_to_the_previous_command() {
        let (addr, dev) = fake_device(
            |k| match k {
                3 => Act::Noise,
                5 => Act::Drop,
                7 => Act::Late,
                _ => Act::Reply,
            },
            1000,
        );
        let mut b = UdpBackend::connect(addr, options()).unwrap();
        assert_eq!(b.describe(), format!("udp://{addr}"));
        b.start(1e-3).unwrap();
        let mut results = Vec::new();
        for k in 0..12u64 {
            results.push(b.read(k));
            b.write(k, k as f64 + 0.5).unwrap();
        }
        b.stop(0.0);
        assert_eq!(dev.join().unwrap().len(), 12);
        assert_eq!(results[0], Ok(-1.0));
        for k in 1..12u64 {
            let expect = match k - 1 {
                5 | 7 => Err(Fault::NoReply),
                j => Ok(2.0 * (j as f64 + 0.5)),
            };
            assert_eq!(results[k as usize], expect, "tick {k}");
        }
        let c = b.link_counters();
        // Lost: the dropped reply 5 and the late reply 7; stale: the duplicate of
        // reply 2, the foreign-session reply 3, and reply 7 when it finally came.
        assert_eq!(c.lost, 2, "{c:?}");
        assert_eq!(c.stale, 3, "{c:?}");
        assert_eq!(c.malformed, 1, "{c:?}");
    }

    #[test]
    fn start_times_out_without_a_device_and_options_are_checked() {
        // A bound socket that never answers.
        let silent = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut b = UdpBackend::connect(
            silent.local_addr().unwrap(),
            UdpOptions {
                reply_wait_us: 100,
                start_timeout_ms: 120,
                ..options()
            },
        )
        .unwrap();
        let e = b.start(1e-3).unwrap_err().to_string();
        assert!(e.contains("no READY within 120 ms"), "{e}");
        // START was re-sent while waiting (every 50 ms: at 0, 50 and 100 ms).
        silent.set_nonblocking(true).unwrap();
        let mut buf = [0u8; 64];
        let mut starts = 0;
        while let Ok(n) = silent.recv(&mut buf) {
            assert!(matches!(decode(&buf[..n]), Ok(Message::Start { .. })));
            starts += 1;
        }
        assert!((2..=4).contains(&starts), "{starts}");
        assert_eq!(b.read(0), Err(Fault::NoReply));
        assert_eq!(
            b.start(0.0).unwrap_err().to_string().split(':').next(),
            Some("field `ts_s`")
        );
        let refused = |o: UdpOptions| {
            UdpBackend::connect(silent.local_addr().unwrap(), o)
                .unwrap_err()
                .to_string()
        };
        for (o, expect) in [
            (
                UdpOptions {
                    reply_wait_us: 0,
                    ..options()
                },
                "field `reply_wait_us`: 0 is not allowed (allowed: 1..=1000000)",
            ),
            (
                UdpOptions {
                    start_timeout_ms: 60_001,
                    ..options()
                },
                "field `start_timeout_ms`: 60001 is not allowed (allowed: 1..=60000)",
            ),
            (
                UdpOptions {
                    watchdog_periods: 1,
                    ..options()
                },
                "field `watchdog_periods`: 1 is not allowed (allowed: 2..=100000)",
            ),
            (
                UdpOptions {
                    watchdog_periods: 100_001,
                    ..options()
                },
                "field `watchdog_periods`: 100001 is not allowed (allowed: 2..=100000)",
            ),
            (
                UdpOptions {
                    safe_output_v: f64::NAN,
                    ..options()
                },
                "field `safe_output_v`: NaN is not allowed (allowed: finite)",
            ),
        ] {
            assert_eq!(refused(o), expect);
        }
        assert_eq!(b.write(0, f64::NAN), Err(Fault::Io(EINVAL)));
    }

    /// Every datagram a bound socket receives within `wait`, decoded.
    fn received(sock: &UdpSocket, wait: Duration) -> Vec<Message> {
        sock.set_read_timeout(Some(wait)).unwrap();
        let mut buf = [0u8; 64];
        let mut out = Vec::new();
        while let Ok(n) = sock.recv(&mut buf) {
            out.push(decode(&buf[..n]).unwrap());
        }
        out
    }

    /// A loopback socket playing the device, and its address.
    fn ready_device() -> (UdpSocket, SocketAddr) {
        let dev = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = dev.local_addr().unwrap();
        (dev, addr)
    }

    fn answer_start(dev: &UdpSocket) -> Message {
        let mut buf = [0u8; 64];
        let (n, from) = dev.recv_from(&mut buf).unwrap();
        let start = decode(&buf[..n]).unwrap();
        let Message::Start { session, .. } = start else {
            panic!("{start:?}");
        };
        let mut out = [0u8; MAX_LEN];
        let ready = Message::Ready {
            session,
            flags: 0,
            y: 0.0,
            device_time_ns: 0,
        };
        let n = encode(&ready, &mut out);
        dev.send_to(&out[..n], from).unwrap();
        start
    }

    #[test]
    fn start_carries_the_watchdog_and_the_safe_output() {
        let (dev, addr) = ready_device();
        let o = UdpOptions {
            watchdog_periods: 25,
            safe_output_v: 1.25,
            ..options()
        };
        let mut b = UdpBackend::connect(addr, o).unwrap();
        let h = thread::spawn(move || (answer_start(&dev), dev));
        b.start(2e-4).unwrap();
        let (start, dev) = h.join().unwrap();
        // 25 periods of 200 µs: 5 ms.
        assert_eq!(
            start,
            Message::Start {
                session: b.session(),
                ts_s: 2e-4,
                watchdog_ns: 5_000_000,
                u_safe_v: 1.25,
            }
        );
        assert_eq!(b.watchdog_ns(1e-15), 1, "never a zero watchdog");
        b.stop(0.5);
        drop(b);
        // `stop` sent one STOP at its value; the drop after it sends nothing.
        let after = received(&dev, Duration::from_millis(200));
        assert_eq!(
            after,
            [Message::Stop {
                session: start_session(&start),
                seq: 0,
                u_safe_v: 0.5,
            }]
        );
    }

    fn start_session(m: &Message) -> u16 {
        match *m {
            Message::Start { session, .. } => session,
            _ => panic!("{m:?}"),
        }
    }

    #[test]
    fn a_backend_dropped_in_a_run_sends_stop_at_the_safe_output() {
        let (dev, addr) = ready_device();
        let o = UdpOptions {
            safe_output_v: 2.5,
            ..options()
        };
        let mut b = UdpBackend::connect(addr, o).unwrap();
        let h = thread::spawn(move || (answer_start(&dev), dev));
        b.start(1e-3).unwrap();
        let (start, dev) = h.join().unwrap();
        for k in 0..3 {
            b.write(k, 7.0).unwrap();
        }
        drop(b);
        let got = received(&dev, Duration::from_millis(200));
        assert_eq!(got.len(), 4, "{got:?}");
        assert_eq!(
            got[3],
            Message::Stop {
                session: start_session(&start),
                seq: 3,
                u_safe_v: 2.5,
            }
        );
        // A backend that never started a run sends nothing when dropped.
        let (dev, addr) = ready_device();
        drop(UdpBackend::connect(addr, options()).unwrap());
        assert!(received(&dev, Duration::from_millis(100)).is_empty());
    }
}

//! One lockstep tick over loopback UDP: `UdpBackend::read` of the reply to the last
//! command, then `write` of the next, against an echo device on another thread.

use criterion::Criterion;
use realtime::Backend;
use realtime::udp::protocol::{MAX_LEN, Message, decode, encode};
use realtime::udp::{UdpBackend, UdpOptions};
use std::hint::black_box;
use std::net::UdpSocket;

/// A device that answers every command with y = u and READY with y = 0.
fn echo_device() -> std::net::SocketAddr {
    let sock = UdpSocket::bind("127.0.0.1:0").expect("a loopback socket");
    let addr = sock.local_addr().expect("its address");
    std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        let mut out = [0u8; MAX_LEN];
        let mut session = 0;
        while let Ok((n, from)) = sock.recv_from(&mut buf) {
            let reply = match decode(&buf[..n]) {
                Ok(Message::Start { session: s, .. }) => {
                    session = s;
                    Message::Ready {
                        session,
                        flags: 0,
                        y: 0.0,
                        device_time_ns: 0,
                    }
                }
                Ok(Message::Command { seq, u_v, .. }) => Message::Reply {
                    session,
                    flags: 0,
                    seq,
                    y: u_v,
                    device_time_ns: 0,
                },
                _ => continue,
            };
            let n = encode(&reply, &mut out);
            let _ = sock.send_to(&out[..n], from);
        }
    });
    addr
}

fn bench(c: &mut Criterion) {
    let mut b = UdpBackend::connect(
        echo_device(),
        UdpOptions {
            reply_wait_us: 100_000,
            start_timeout_ms: 2000,
            watchdog_periods: realtime::udp::DEFAULT_WATCHDOG_PERIODS,
            safe_output_v: 0.0,
        },
    )
    .expect("a socket");
    b.start(1e-4).expect("the echo device answers START");
    let mut k = 0u64;
    b.write(0, 0.0).expect("the first command");
    c.bench_function("udp/tick_loopback", |bench| {
        bench.iter(|| {
            k += 1;
            let y = b.read(k).expect("the echo device replies");
            b.write(k, black_box(y)).expect("send");
        })
    });
    b.stop(0.0);
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}

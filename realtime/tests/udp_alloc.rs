//! Proves that `UdpBackend::read` and `write` never allocate, with a counting global
//! allocator (counting only on the loop's thread; the fake device runs on another).
//!
//! A separate test binary because a `#[global_allocator]` replaces the allocator of
//! the whole binary; `unsafe` is needed only to forward to the system allocator.

#[path = "../../tests/support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::count_allocs;

use realtime::Backend;
use realtime::udp::protocol::{MAX_LEN, Message, decode, encode};
use realtime::udp::{UdpBackend, UdpOptions};
use std::net::UdpSocket;

#[test]
fn read_and_write_do_not_allocate() {
    // A device that answers y = u + 1, drops every 50th reply and sends a malformed
    // datagram before every 70th, so that every path of `read` runs.
    let dev = UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = dev.local_addr().unwrap();
    let device = std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        let mut out = [0u8; MAX_LEN];
        let mut session = 0;
        loop {
            let (n, from) = dev.recv_from(&mut buf).unwrap();
            let reply = match decode(&buf[..n]).unwrap() {
                Message::Start { session: s, .. } => {
                    session = s;
                    Message::Ready {
                        session,
                        flags: 0,
                        y: 1.0,
                        device_time_ns: 0,
                    }
                }
                Message::Command { seq, u_v, .. } => {
                    if seq % 70 == 0 {
                        dev.send_to(b"garbage", from).unwrap();
                    }
                    if seq % 50 == 49 {
                        continue;
                    }
                    Message::Reply {
                        session,
                        flags: 0,
                        seq,
                        y: u_v + 1.0,
                        device_time_ns: seq,
                    }
                }
                _ => return,
            };
            let n = encode(&reply, &mut out);
            dev.send_to(&out[..n], from).unwrap();
        }
    });
    let mut b = UdpBackend::connect(
        addr,
        UdpOptions {
            reply_wait_us: 20_000,
            start_timeout_ms: 2000,
            watchdog_periods: realtime::udp::DEFAULT_WATCHDOG_PERIODS,
            safe_output_v: 0.0,
        },
    )
    .unwrap();
    b.start(1e-4).unwrap();
    let mut ys = Vec::with_capacity(2000);
    let mut missed = 0u64;
    let allocs = count_allocs(|| {
        for k in 0..2000u64 {
            match b.read(k) {
                Ok(y) => ys.push(y),
                Err(_) => missed += 1,
            }
            b.write(k, k as f64).unwrap();
        }
    });
    b.stop(0.0);
    device.join().unwrap();
    assert_eq!(allocs, 0, "read/write allocated {allocs} times");
    // Replies 49, 99, ..., 1949 are dropped (1999's is never read). On a loaded machine
    // a reply can also come later than `reply_wait_us`: it is then counted lost and,
    // when it arrives, stale, so every miss beyond the 39 dropped has its stale reply
    // (but for the last command's, which no read waits for).
    let c = b.link_counters();
    assert_eq!(c.lost, missed, "{c:?}");
    assert!(
        missed >= 39 && missed - 39 <= c.stale + 1,
        "{missed} missed, {c:?}"
    );
    assert_eq!(ys.len() as u64, 2000 - missed);
    assert_eq!(ys[0], 1.0);
    assert_eq!(c.malformed, 29, "{c:?}");
}

//! What the operating system permits the loop thread: real-time priority, CPU
//! affinity and locked memory. Each request is tried and its outcome reported in
//! plain words; a refusal is not an error, the loop runs without it.
#![allow(unsafe_code)]

/// What the loop asks of the OS.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RtRequest {
    /// SCHED_FIFO priority 1..=99, or none.
    pub priority: Option<i32>,
    /// Pin the loop thread to this CPU, or not.
    pub cpu: Option<usize>,
    /// Lock all current and future pages in RAM (no page faults in a tick).
    pub lock_memory: bool,
}

/// What the OS granted, one line per request.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RtReport {
    /// The real-time priority outcome.
    pub priority: String,
    /// The CPU affinity outcome.
    pub affinity: String,
    /// The memory lock outcome.
    pub memory_lock: String,
    /// The timer slack outcome (always requested: 1 ns instead of the default 50 µs).
    pub timer_slack: String,
}

impl std::fmt::Display for RtReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "priority: {}; affinity: {}; memory lock: {}; timer slack: {}",
            self.priority, self.affinity, self.memory_lock, self.timer_slack
        )
    }
}

fn last_os_error() -> std::io::Error {
    std::io::Error::last_os_error()
}

/// Applies `req` to the calling thread and says what happened.
#[cfg(target_os = "linux")]
pub fn apply(req: &RtRequest) -> RtReport {
    let priority = match req.priority {
        None => "not requested (normal scheduling)".to_owned(),
        Some(p) if !(1..=99).contains(&p) => {
            format!("refused: {p} is not allowed (allowed: 1..=99)")
        }
        Some(p) => {
            let param = libc::sched_param { sched_priority: p };
            // SAFETY: `param` is a valid sched_param for the duration of the call;
            // pid 0 means the calling thread.
            let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
            if rc == 0 {
                format!("SCHED_FIFO {p}")
            } else {
                format!(
                    "SCHED_FIFO {p} refused ({}); needs CAP_SYS_NICE or an rtprio limit, running with normal scheduling",
                    last_os_error()
                )
            }
        }
    };
    let affinity = match req.cpu {
        None => "not requested".to_owned(),
        Some(cpu) if cpu >= libc::CPU_SETSIZE as usize => {
            format!(
                "refused: CPU {cpu} is not allowed (allowed: 0..{})",
                libc::CPU_SETSIZE
            )
        }
        Some(cpu) => {
            // SAFETY: cpu_set_t is plain data; zeroed is the empty set.
            let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
            // SAFETY: `cpu` is below CPU_SETSIZE, checked above.
            unsafe { libc::CPU_SET(cpu, &mut set) };
            // SAFETY: `set` lives across the call and its size is passed; pid 0 = this thread.
            let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of_val(&set), &set) };
            if rc == 0 {
                format!("pinned to CPU {cpu}")
            } else {
                format!("CPU {cpu} refused ({})", last_os_error())
            }
        }
    };
    let memory_lock = if req.lock_memory {
        // SAFETY: mlockall takes flags only.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            "all pages locked".to_owned()
        } else {
            format!(
                "refused ({}); needs CAP_IPC_LOCK or a memlock limit, pages may fault",
                last_os_error()
            )
        }
    } else {
        "not requested".to_owned()
    };
    // A normal thread's sleeps end up to 50 µs late (the default timer slack), which
    // is a whole 20 kHz period; 1 ns makes the kernel wake it on time.
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument; the rest are ignored.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
    let timer_slack = if rc == 0 {
        "1 ns".to_owned()
    } else {
        format!(
            "refused ({}); sleeps may end up to 50 µs late",
            last_os_error()
        )
    };
    RtReport {
        priority,
        affinity,
        memory_lock,
        timer_slack,
    }
}

/// Applies `req` to the calling thread and says what happened (not supported here).
#[cfg(not(target_os = "linux"))]
pub fn apply(req: &RtRequest) -> RtReport {
    let say = |asked: bool| {
        if asked {
            "not supported on this OS".to_owned()
        } else {
            "not requested".to_owned()
        }
    };
    RtReport {
        priority: say(req.priority.is_some()),
        affinity: say(req.cpu.is_some()),
        memory_lock: say(req.lock_memory),
        timer_slack: "not supported on this OS".to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_requested_is_reported_as_such() {
        let r = apply(&RtRequest::default());
        assert!(r.priority.starts_with("not requested"), "{r}");
        assert_eq!(r.affinity, "not requested");
    }

    #[test]
    fn out_of_range_priority_is_refused_with_the_range() {
        let r = apply(&RtRequest {
            priority: Some(120),
            ..RtRequest::default()
        });
        assert!(r.priority.contains("allowed: 1..=99"), "{r}");
    }

    #[test]
    fn pinning_to_cpu_0_is_granted_or_explained() {
        let r = apply(&RtRequest {
            cpu: Some(0),
            ..RtRequest::default()
        });
        assert!(
            r.affinity == "pinned to CPU 0" || r.affinity.starts_with("CPU 0 refused"),
            "{r}"
        );
    }
}

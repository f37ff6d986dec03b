//! Real-time set-up: SCHED_FIFO at the configured priority, optional CPU pinning, and where
//! those are not allowed a clear warning and a 1 ns timer slack; and, once every shared-memory
//! segment and the port are open, locked memory ([`lock_memory`]).

/// What the set-up achieved.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtStatus {
    /// SCHED_FIFO is in force.
    pub fifo: bool,
    /// The thread is pinned to this CPU.
    pub pinned_cpu: Option<usize>,
    /// The timer slack was set to 1 ns.
    pub timer_slack_1ns: bool,
    /// What failed, for the log.
    pub warnings: Vec<String>,
}

/// Set up the calling thread for the control loop.
pub fn setup(priority: u8, cpu: Option<usize>) -> RtStatus {
    let mut status = RtStatus::default();
    let fifo = thread_priority::ThreadPriorityValue::try_from(priority)
        .map_err(|e| format!("{e:?}"))
        .and_then(|value| {
            thread_priority::set_thread_priority_and_policy(
                thread_priority::thread_native_id(),
                thread_priority::ThreadPriority::Crossplatform(value),
                thread_priority::ThreadSchedulePolicy::Realtime(
                    thread_priority::RealtimeThreadSchedulePolicy::Fifo,
                ),
            )
            .map_err(|e| format!("{e:?}"))
        });
    match fifo {
        Ok(()) => status.fifo = true,
        Err(e) => status.warnings.push(format!(
            "SCHED_FIFO at priority {priority} was refused ({e}): grant CAP_SYS_NICE (setcap cap_sys_nice+ep rt-controller) or raise RLIMIT_RTPRIO (an '@realtime - rtprio 99' line in /etc/security/limits.conf)"
        )),
    }
    if let Some(cpu) = cpu {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET and sched_setaffinity take
        // it by reference for the calling thread (pid 0).
        let ok = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        };
        if ok {
            status.pinned_cpu = Some(cpu);
        } else {
            status.warnings.push(format!(
                "pinning to CPU {cpu} failed ({})",
                std::io::Error::last_os_error()
            ));
        }
    }
    if !status.fifo {
        // SAFETY: PR_SET_TIMERSLACK takes an integer argument and affects only this thread.
        let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
        status.timer_slack_1ns = rc == 0;
    }
    status
}

/// Lock the process's memory: what is mapped now (call it after the iceoryx2 segments and the
/// port are open, so that they are locked too) and what is mapped later
/// (`MCL_CURRENT | MCL_FUTURE`). Where the lock limit is below what is mapped, the kernel refuses
/// any `MCL_CURRENT` lock (with `MCL_ONFAULT` too: it checks the mapped size, not the touched
/// pages), and a `MCL_FUTURE`-only lock would make every later allocation past the limit fail:
/// then nothing is locked and the refusal names the mapped size, the limit and the fix. Returns
/// what was done, for the log.
pub fn lock_memory() -> Result<String, String> {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes into the rlimit we pass.
    let have_limit = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut limit) } == 0;
    let limit_text = if !have_limit {
        "unknown".to_string()
    } else if limit.rlim_cur == libc::RLIM_INFINITY {
        "unlimited".to_string()
    } else {
        format!("{} KiB", limit.rlim_cur / 1024)
    };
    // SAFETY: mlockall takes flags only; it changes no memory.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
        return Ok(format!(
            "memory locked (current and future; lock limit {limit_text})"
        ));
    }
    Err(refusal(
        &std::io::Error::last_os_error(),
        mapped_kib(),
        &limit_text,
    ))
}

/// Why the memory is not locked, with the figures and the fix.
fn refusal(why: &std::io::Error, mapped_kib: Option<u64>, limit_text: &str) -> String {
    let mapped = mapped_kib.map_or("an unknown size".to_string(), |k| format!("{k} KiB"));
    format!(
        "memory not locked: mlockall failed ({why}): {mapped} is mapped and the lock limit (RLIMIT_MEMLOCK) is {limit_text}; grant CAP_IPC_LOCK (setcap cap_ipc_lock+ep rt-controller) or raise the limit (`ulimit -l unlimited`, or 'memlock unlimited' in /etc/security/limits.conf); page faults may add latency"
    )
}

/// The process's mapped size, KiB (`VmSize` of `/proc/self/status`).
fn mapped_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmSize:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mapped_size_is_read_and_a_refusal_names_the_size_the_limit_and_the_fix() {
        let mapped = mapped_kib();
        assert!(mapped.is_some_and(|k| k > 1024), "{mapped:?}");
        let e = refusal(
            &std::io::Error::from_raw_os_error(libc::ENOMEM),
            Some(812_345),
            "8192 KiB",
        );
        assert!(e.starts_with("memory not locked: mlockall failed ("), "{e}");
        assert!(
            e.contains("812345 KiB is mapped and the lock limit (RLIMIT_MEMLOCK) is 8192 KiB"),
            "{e}"
        );
        assert!(
            e.contains("ulimit -l unlimited") && e.contains("cap_ipc_lock"),
            "{e}"
        );
    }
}

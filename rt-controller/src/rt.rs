//! Real-time set-up: SCHED_FIFO at the configured priority, locked memory, optional CPU
//! pinning, and where those are not allowed a clear warning and a 1 ns timer slack.

/// What the set-up achieved.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtStatus {
    /// SCHED_FIFO is in force.
    pub fifo: bool,
    /// mlockall succeeded.
    pub memory_locked: bool,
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
    // SAFETY: mlockall takes flags only; it changes no memory.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        status.memory_locked = true;
    } else {
        status.warnings.push(format!(
            "mlockall failed ({}): grant CAP_IPC_LOCK or raise RLIMIT_MEMLOCK ('memlock unlimited' in /etc/security/limits.conf); page faults may add latency",
            std::io::Error::last_os_error()
        ));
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

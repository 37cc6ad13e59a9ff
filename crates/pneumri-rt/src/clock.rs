//! The monotonic clock and absolute-deadline sleeps, real-time scheduling and
//! locked memory.

/// Nanoseconds on CLOCK_MONOTONIC.
#[inline]
pub fn now_ns() -> i64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: valid pointer to a timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as i64 * 1_000_000_000 + ts.tv_nsec as i64
}

/// Sleeps until the absolute monotonic time `deadline_ns` (restarting after
/// signals, so an interrupted sleep still ends at the deadline).
#[inline]
pub fn sleep_until_ns(deadline_ns: i64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec; the remaining-time pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut())
        };
        if rc != libc::EINTR {
            break;
        }
    }
}

/// What the system allowed of the real-time setup.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RtSetup {
    /// SCHED_FIFO was granted to the loop thread
    pub fifo: bool,
    /// the process memory is locked
    pub memory_locked: bool,
    /// one line per thing that was not permitted
    pub warnings: Vec<String>,
}

/// Asks for SCHED_FIFO at `priority` for the calling thread (0 = don't ask).
pub fn request_fifo(priority: i32, setup: &mut RtSetup) {
    if priority <= 0 {
        setup.warnings.push("real-time scheduling not requested (hardware.rt_priority = 0): running SCHED_OTHER".into());
        return;
    }
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: valid sched_param; 0 = the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        setup.fifo = true;
    } else {
        let err = std::io::Error::last_os_error();
        setup.warnings.push(format!(
            "SCHED_FIFO priority {priority} not permitted ({err}); running SCHED_OTHER, expect more jitter \
             (grant it with `ulimit -r` / CAP_SYS_NICE)"
        ));
    }
}

/// Locks current and future memory (mlockall), and pre-faults `stack_bytes`
/// of stack, so the loop takes no page faults.
pub fn lock_memory(setup: &mut RtSetup) {
    // SAFETY: plain syscall.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        setup.memory_locked = true;
        prefault_stack();
    } else {
        let err = std::io::Error::last_os_error();
        setup.warnings.push(format!(
            "mlockall not permitted ({err}); memory is not locked, page faults may delay ticks \
             (grant it with `ulimit -l unlimited` / CAP_IPC_LOCK)"
        ));
    }
}

/// Releases the memory lock taken by `lock_memory`.
pub fn unlock_memory(setup: &RtSetup) {
    if setup.memory_locked {
        // SAFETY: plain syscall.
        unsafe { libc::munlockall() };
    }
}

#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; 128 * 1024];
    for i in (0..buf.len()).step_by(4096) {
        // volatile so the touch is not optimised away
        unsafe { std::ptr::write_volatile(&mut buf[i], 1) };
    }
    std::hint::black_box(&buf);
}

/// The scheduling policy of the calling thread, as text.
pub fn current_policy() -> &'static str {
    // SAFETY: plain syscall.
    match unsafe { libc::sched_getscheduler(0) } {
        libc::SCHED_FIFO => "SCHED_FIFO",
        libc::SCHED_RR => "SCHED_RR",
        _ => "SCHED_OTHER",
    }
}

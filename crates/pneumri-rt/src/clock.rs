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

/// The loop's clock, injectable: the monotonic clock on a rig, a simulated
/// clock in lock-step with a virtual rig (and in tests of the overrun and skip
/// logic). Times are nanoseconds on the clock's own axis.
pub trait LoopClock: Send {
    /// The current time [ns].
    fn now_ns(&mut self) -> i64;
    /// Sleeps until the absolute time `deadline_ns` (returns at once if it has passed).
    fn sleep_until_ns(&mut self, deadline_ns: i64);
    /// Seconds from `from_ns` to `to_ns` on this clock.
    fn seconds(&self, from_ns: i64, to_ns: i64) -> f64 {
        (to_ns - from_ns) as f64 * 1e-9
    }
}

/// CLOCK_MONOTONIC with absolute-deadline sleeps: the real-time loop's clock.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl LoopClock for MonotonicClock {
    #[inline]
    fn now_ns(&mut self) -> i64 {
        now_ns()
    }
    #[inline]
    fn sleep_until_ns(&mut self, deadline_ns: i64) {
        sleep_until_ns(deadline_ns)
    }
}

/// A clock that only moves when the loop sleeps: every deadline is met at
/// once and work takes no time. With a lock-step virtual rig the loop then
/// runs on the simulator's time axis: tick k at exactly k·T (the same f64 as
/// `simulate` computes), however long the rig takes to answer.
#[derive(Debug, Clone, Copy)]
pub struct SimulatedClock {
    now_ns: i64,
    period_ns: i64,
    period_s: f64,
}

impl SimulatedClock {
    /// A clock at 0 ns for a loop of period `period_s`.
    pub fn new(period_s: f64) -> Self {
        SimulatedClock { now_ns: 0, period_ns: (period_s * 1e9).round() as i64, period_s }
    }
}

impl LoopClock for SimulatedClock {
    fn now_ns(&mut self) -> i64 {
        self.now_ns
    }
    fn sleep_until_ns(&mut self, deadline_ns: i64) {
        self.now_ns = self.now_ns.max(deadline_ns);
    }
    fn seconds(&self, from_ns: i64, to_ns: i64) -> f64 {
        let span = to_ns - from_ns;
        if self.period_ns > 0 && span % self.period_ns == 0 {
            // k whole periods: k·T as `simulate` computes it, bit for bit
            (span / self.period_ns) as f64 * self.period_s
        } else {
            span as f64 * 1e-9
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

//! The operator stop from the first tick: the SIGINT/SIGTERM handler is
//! installed before anything slow starts (backend, log, real-time setup), and
//! then the two signals are unblocked in the calling thread. A caller that
//! blocked them until here (`pneumri run` does, from the start of the command)
//! thereby has a signal that arrived in between delivered to the handler at
//! once, instead of losing it to a default action or to a handler that is gone
//! by the time the loop runs. Threads started afterwards inherit the unblocked mask.

use crate::signals::StopSignals;

/// Installs the stop-signal handler (see `StopSignals`) and unblocks SIGINT and
/// SIGTERM in this thread. The guard restores the previous handlers on drop.
pub fn install() -> StopSignals {
    let guard = StopSignals::install();
    // SAFETY: plain libc calls on a zero-initialised signal set.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, std::ptr::null_mut());
    }
    guard
}

/// Asks the kernel to send SIGTERM to this process when the thread that
/// started it exits (Linux `PR_SET_PDEATHSIG`), and reports whether the
/// expected parent `parent_pid` is still the parent (false: it already died
/// before the request, and no signal will come).
pub fn die_with_parent(parent_pid: u32) -> bool {
    // SAFETY: prctl with integer arguments; getppid cannot fail.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong, 0, 0, 0);
        libc::getppid() as u32 == parent_pid
    }
}

/// Whether `parent_pid` is still this process's parent.
pub fn parent_alive(parent_pid: u32) -> bool {
    // SAFETY: getppid cannot fail.
    unsafe { libc::getppid() as u32 == parent_pid }
}

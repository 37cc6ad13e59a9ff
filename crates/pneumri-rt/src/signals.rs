//! SIGINT/SIGTERM as an operator stop: a process-wide flag set by a handler
//! that only stores an atomic, installed while a `StopSignals` guard lives.
//! Its own module so that the loop (`runner`) and the virtual rig
//! (`virtual_rig`) both use it without importing each other.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

static SIGNALLED: AtomicBool = AtomicBool::new(false);
static DEPTH: AtomicUsize = AtomicUsize::new(0);
static OLD_ACTIONS: Mutex<Option<(libc::sigaction, libc::sigaction)>> = Mutex::new(None);

extern "C" fn on_stop_signal(_sig: libc::c_int) {
    SIGNALLED.store(true, Ordering::SeqCst);
}

/// SIGINT/SIGTERM → operator stop, while the guard lives (previous handlers restored on drop).
pub struct StopSignals;

impl StopSignals {
    pub fn install() -> StopSignals {
        if DEPTH.fetch_add(1, Ordering::SeqCst) == 0 {
            SIGNALLED.store(false, Ordering::SeqCst);
            // SAFETY: a handler that only stores an atomic is async-signal-safe;
            // the structs are zero-initialised plain data.
            unsafe {
                let mut act: libc::sigaction = std::mem::zeroed();
                act.sa_sigaction = on_stop_signal as extern "C" fn(libc::c_int) as usize;
                libc::sigemptyset(&mut act.sa_mask);
                let mut old_int: libc::sigaction = std::mem::zeroed();
                let mut old_term: libc::sigaction = std::mem::zeroed();
                libc::sigaction(libc::SIGINT, &act, &mut old_int);
                libc::sigaction(libc::SIGTERM, &act, &mut old_term);
                *OLD_ACTIONS.lock().unwrap() = Some((old_int, old_term));
            }
        }
        StopSignals
    }

    /// A stop signal arrived since the outermost guard was installed.
    pub fn requested() -> bool {
        SIGNALLED.load(Ordering::Relaxed)
    }
}

impl Drop for StopSignals {
    fn drop(&mut self) {
        if DEPTH.fetch_sub(1, Ordering::SeqCst) == 1 {
            if let Some((old_int, old_term)) = OLD_ACTIONS.lock().unwrap().take() {
                // SAFETY: restoring the actions saved by `install`.
                unsafe {
                    libc::sigaction(libc::SIGINT, &old_int, std::ptr::null_mut());
                    libc::sigaction(libc::SIGTERM, &old_term, std::ptr::null_mut());
                }
            }
        }
    }
}

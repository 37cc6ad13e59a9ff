//! pneumri-rt: the real-time runner.
//!
//! A periodic loop (absolute-deadline sleeps on the monotonic clock, SCHED_FIFO
//! and locked memory when permitted) reads a `Hardware` backend, runs a core
//! `Controller` through the safety `Supervisor`, writes the valve commands,
//! and hands one `TickRecord` per tick through a lock-free queue to a logger
//! thread that writes MCAP and, with `live`, streams the same messages to the
//! Foxglove app. See docs/rt.md.
//!
//! Backends, chosen by the rig file's `[hardware] backend`: `mock` (commands
//! copied to states), `virtual` (the simulator's plant in a separate process
//! over loopback UDP, `protocol`), `comedi` (the Sensoray 626 through comedilib,
//! loaded at run time).

pub mod clock;
pub mod comedi;
pub mod config;
pub mod hardware;
pub mod live;
pub mod log;
pub mod mock;
pub mod motion_watch;
pub mod protocol;
pub mod rig_owner;
pub mod runner;
pub mod setpoint;
pub mod signals;
pub mod stop_early;
pub mod supervisor;
pub mod virtual_rig;

pub use config::RtSettings;
pub use hardware::{Commands, Hardware, Lifecycle, Readings, Status};
pub use runner::{run, RunOptions, RunReport};
pub use supervisor::{FaultCause, FaultRecord, Supervisor};

/// An error of the real-time runner, before or around the loop (never a
/// supervisor fault, which is a `RunReport::fault`).
#[derive(Debug, Clone, PartialEq)]
pub enum RtError {
    /// a bad setting (field, value, allowed)
    Input(String),
    /// the hardware could not be configured or activated
    Hardware(String),
    /// the log could not be written
    Io(String),
}

impl std::fmt::Display for RtError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RtError::Input(m) => write!(f, "{m}"),
            RtError::Hardware(m) => write!(f, "hardware: {m}"),
            RtError::Io(m) => write!(f, "log: {m}"),
        }
    }
}

impl std::error::Error for RtError {}

impl From<pneumri_core::Error> for RtError {
    fn from(e: pneumri_core::Error) -> Self {
        RtError::Input(e.to_string())
    }
}

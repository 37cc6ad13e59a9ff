//! What the runner takes from a rig: the core's typed `[hardware]` settings
//! (`pneumri_core::hardware`, validated when the rig is loaded: backend
//! choice, backend settings, the force sensor and the supervisor's
//! `[hardware.safety]`; every key has a documented default, docs/rt.md;
//! unknown keys are rejected) and the control period.

use pneumri_core::Rig;
use crate::RtError;

// The typed `[hardware]` settings live in the core, which validates them when
// the rig is loaded; the runner reads them from there.
pub use pneumri_core::hardware::{Backend, ComediSettings, ForceSettings, HardwareSettings, SafetySettings, VirtualSettings};

/// Everything the runner takes from a rig.
#[derive(Debug, Clone, PartialEq)]
pub struct RtSettings {
    pub backend: Backend,
    /// SCHED_FIFO priority of the loop thread, 1–99; 0 = don't ask
    pub rt_priority: i32,
    /// mlockall the process during the run
    pub lock_memory: bool,
    /// capacity of the loop → logger queue [ticks]
    pub log_queue_ticks: usize,
    pub safety: SafetySettings,
    pub force: ForceSettings,
    pub virtual_: VirtualSettings,
    pub comedi: ComediSettings,
    /// control period [s]
    pub period_s: f64,
}

impl RtSettings {
    pub fn from_rig(rig: &Rig) -> Result<RtSettings, RtError> {
        let table = rig.hardware_settings()?;
        let safety = table.safety;
        let s = RtSettings {
            backend: table.backend,
            rt_priority: table.rt_priority,
            lock_memory: table.lock_memory,
            log_queue_ticks: table.log_queue_ticks,
            safety,
            force: table.force,
            virtual_: table.virtual_,
            comedi: table.comedi,
            period_s: 1.0 / rig.control.rate_hz,
        };
        s.validate(rig)?;
        Ok(s)
    }

    /// What the loop itself needs beyond the core's checks of `[hardware]`.
    fn validate(&self, rig: &Rig) -> Result<(), RtError> {
        let _ = self;
        if rig.control.rate_hz > 20_000.0 {
            return Err(RtError::Input(format!("control.rate_hz: got {}; allowed: at most 20000 Hz for the real-time loop", rig.control.rate_hz)));
        }
        Ok(())
    }
}

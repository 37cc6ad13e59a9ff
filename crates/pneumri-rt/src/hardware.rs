//! The hardware contract, after ros2_control's `SystemInterface`: a backend
//! goes through a lifecycle (unconfigured → configure → inactive → activate →
//! active → deactivate → inactive; any failure → error, which puts the
//! actuators in the safe state and needs an explicit `reset`), and while active
//! the loop calls `read` then `write` once per tick with the time and the
//! measured period. Both return a `Status` and never allocate or block beyond
//! the backend's own bounded wait.
//!
//! Named channels (the names shared with logs and plots):
//! states `piston/position` (encoder counts, unwrapped), `force/z` (sensor
//! volts), and, from a simulated plant only, `piston/position_true`,
//! `piston/velocity_true`, `chamber1/pressure`, `chamber2/pressure`,
//! `piston/friction`, and, where the valves' actual-pressure monitors are wired
//! (virtual rig; comedi with `valve_pressure_channels`), `valve1/pressure`,
//! `valve2/pressure` (gauge Pa at the valve outlets, NaN when not measured); commands `valve1/command`, `valve2/command` (gauge Pa as
//! realised by the card) and `valve1/volts`, `valve2/volts`.

/// Lifecycle state of a backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lifecycle {
    Unconfigured,
    Inactive,
    Active,
    /// after a failure or a supervisor fault; left only by `reset`
    Error,
}

/// What a `read` or `write` achieved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// fresh data read / commands written
    Ok,
    /// nothing new arrived within the backend's wait (the readings are the previous ones)
    NoData,
    /// the backend failed: the cause (a short static name) for the fault record
    Error(&'static str),
}

/// Names of the state channels, in the order of `Readings::channel_values`
/// (from the core's signal registry).
pub const STATE_CHANNELS: &[&str] = &pneumri_core::signals::STATE_CHANNELS;

/// Names of the command channels (from the core's signal registry).
pub const COMMAND_CHANNELS: &[&str] = &pneumri_core::signals::COMMAND_CHANNELS;

/// The state channels after a `read`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Readings {
    /// `piston/position`: encoder counts, unwrapped from the hardware counter
    pub counts: i64,
    /// `force/z`: force-sensor voltage [V]
    pub force_volts: f64,
    /// `piston/position_true` [m] (simulated plants; NaN otherwise)
    pub position_true_m: f64,
    /// `piston/velocity_true` [m/s] (simulated plants; NaN otherwise)
    pub velocity_true_m_s: f64,
    /// `chamber1/pressure`, gauge [Pa] (simulated plants; NaN otherwise)
    pub p1_pa: f64,
    /// `chamber2/pressure`, gauge [Pa] (simulated plants; NaN otherwise)
    pub p2_pa: f64,
    /// `piston/friction` [N] (simulated plants; NaN otherwise)
    pub friction_n: f64,
    /// `valve1/pressure`, `valve2/pressure`: valve outlet pressures from the
    /// valves' monitor outputs, gauge [Pa] (NaN: not measured)
    pub valve_pressure_pa: [f64; 2],
}

impl Default for Readings {
    fn default() -> Self {
        Readings {
            counts: 0,
            force_volts: 0.0,
            position_true_m: f64::NAN,
            velocity_true_m_s: f64::NAN,
            p1_pa: f64::NAN,
            p2_pa: f64::NAN,
            friction_n: f64::NAN,
            valve_pressure_pa: [f64::NAN; 2],
        }
    }
}

impl Readings {
    /// A state channel by name.
    pub fn channel(&self, name: &str) -> Option<f64> {
        STATE_CHANNELS.iter().position(|n| *n == name).map(|i| self.channel_values()[i])
    }

    /// The state channels in the order of `STATE_CHANNELS`.
    pub fn channel_values(&self) -> [f64; 9] {
        [
            self.counts as f64,
            self.force_volts,
            self.position_true_m,
            self.velocity_true_m_s,
            self.p1_pa,
            self.p2_pa,
            self.friction_n,
            self.valve_pressure_pa[0],
            self.valve_pressure_pa[1],
        ]
    }
}

/// The command channels for a `write`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Commands {
    /// `valve1/command`, `valve2/command`: gauge pressures as the card realises them [Pa]
    pub valve_pa: [f64; 2],
    /// `valve1/volts`, `valve2/volts`: the card's output voltages [V]
    pub valve_volts: [f64; 2],
}

impl Commands {
    /// A command channel by name.
    pub fn channel(&self, name: &str) -> Option<f64> {
        match name {
            "valve1/command" => Some(self.valve_pa[0]),
            "valve2/command" => Some(self.valve_pa[1]),
            "valve1/volts" => Some(self.valve_volts[0]),
            "valve2/volts" => Some(self.valve_volts[1]),
            _ => None,
        }
    }
}

/// A hardware backend.
pub trait Hardware: Send {
    /// Backend name, as in the rig file.
    fn name(&self) -> &'static str;
    /// Whether the commands drive an actuator that can move the slider. The
    /// supervisor's motion watch (commanded motion the encoder does not show)
    /// only makes sense where they do; the mock backend has no actuator.
    fn actuates(&self) -> bool {
        true
    }
    /// Opens and checks the device (unconfigured → inactive).
    fn configure(&mut self) -> Result<(), String>;
    /// Starts exchanging data (inactive → active). Readings start here.
    fn activate(&mut self) -> Result<(), String>;
    /// Stops exchanging data (active → inactive).
    fn deactivate(&mut self) -> Result<(), String>;
    /// Reads the state channels into `out` (at time `t_s`, `period_s` since the last read).
    fn read(&mut self, t_s: f64, period_s: f64, out: &mut Readings) -> Status;
    /// Writes the command channels.
    fn write(&mut self, t_s: f64, period_s: f64, cmd: &Commands) -> Status;
    /// The error transition: put the actuators in `safe` as far as the device
    /// still answers. Best effort, never fails.
    fn on_error(&mut self, safe: &Commands) {
        let _ = self.write(f64::NAN, f64::NAN, safe);
    }
    /// Back to unconfigured after an error (drop connections, clear state).
    fn reset(&mut self) {}
}

/// A backend with its lifecycle enforced: calls out of order are refused.
pub struct Managed {
    hw: Box<dyn Hardware>,
    state: Lifecycle,
}

impl Managed {
    pub fn new(hw: Box<dyn Hardware>) -> Self {
        Managed { hw, state: Lifecycle::Unconfigured }
    }

    pub fn state(&self) -> Lifecycle {
        self.state
    }

    pub fn name(&self) -> &'static str {
        self.hw.name()
    }

    pub fn actuates(&self) -> bool {
        self.hw.actuates()
    }

    fn transition(&mut self, from: Lifecycle, to: Lifecycle, what: &str, f: impl FnOnce(&mut dyn Hardware) -> Result<(), String>) -> Result<(), String> {
        if self.state != from {
            return Err(format!("{} backend: cannot {what} in state {:?} (needs {:?}{})", self.hw.name(), self.state, from,
                if self.state == Lifecycle::Error { "; call reset first" } else { "" }));
        }
        match f(self.hw.as_mut()) {
            Ok(()) => {
                self.state = to;
                Ok(())
            }
            Err(e) => {
                self.state = Lifecycle::Error;
                Err(format!("{} backend: {what} failed: {e}", self.hw.name()))
            }
        }
    }

    pub fn configure(&mut self) -> Result<(), String> {
        self.transition(Lifecycle::Unconfigured, Lifecycle::Inactive, "configure", |h| h.configure())
    }

    pub fn activate(&mut self) -> Result<(), String> {
        self.transition(Lifecycle::Inactive, Lifecycle::Active, "activate", |h| h.activate())
    }

    pub fn deactivate(&mut self) -> Result<(), String> {
        self.transition(Lifecycle::Active, Lifecycle::Inactive, "deactivate", |h| h.deactivate())
    }

    #[inline]
    pub fn read(&mut self, t_s: f64, period_s: f64, out: &mut Readings) -> Status {
        if self.state != Lifecycle::Active {
            return Status::Error("not_active");
        }
        self.hw.read(t_s, period_s, out)
    }

    #[inline]
    pub fn write(&mut self, t_s: f64, period_s: f64, cmd: &Commands) -> Status {
        if self.state != Lifecycle::Active {
            return Status::Error("not_active");
        }
        self.hw.write(t_s, period_s, cmd)
    }

    /// The error transition (from any state): safe commands, then `Error`.
    pub fn error(&mut self, safe: &Commands) {
        if self.state == Lifecycle::Active {
            self.hw.on_error(safe);
        }
        self.state = Lifecycle::Error;
    }

    /// Writes `cmd` even in the error state (the supervisor's safe-state
    /// sequence after the error transition). Best effort.
    pub fn write_safe(&mut self, cmd: &Commands) -> Status {
        self.hw.write(f64::NAN, f64::NAN, cmd)
    }

    /// Explicit reset out of `Error` (back to unconfigured).
    pub fn reset(&mut self) {
        if self.state == Lifecycle::Error {
            self.hw.reset();
            self.state = Lifecycle::Unconfigured;
        }
    }

    /// Stops without a fault: safe commands, then deactivate.
    pub fn shutdown(&mut self, safe: &Commands) -> Result<(), String> {
        if self.state == Lifecycle::Active {
            let _ = self.hw.write(f64::NAN, f64::NAN, safe);
            self.deactivate()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mock::MockHardware;

    #[test]
    fn lifecycle_refuses_out_of_order_calls_and_error_needs_reset() {
        let mut m = Managed::new(Box::new(MockHardware::new(12.7e-6, 1.0, 0.0)));
        let mut r = Readings::default();
        assert_eq!(m.read(0.0, 0.002, &mut r), Status::Error("not_active"));
        assert!(m.activate().is_err(), "activate before configure");
        m.configure().unwrap();
        m.activate().unwrap();
        assert_eq!(m.read(0.0, 0.002, &mut r), Status::Ok);
        m.error(&Commands::default());
        assert_eq!(m.state(), Lifecycle::Error);
        let e = m.configure().unwrap_err();
        assert!(e.contains("reset"), "{e}");
        m.reset();
        m.configure().unwrap();
        m.activate().unwrap();
        m.deactivate().unwrap();
        assert_eq!(m.state(), Lifecycle::Inactive);
    }

    #[test]
    fn channels_by_name() {
        let r = Readings { counts: 42, force_volts: 1.5, ..Readings::default() };
        assert_eq!(r.channel("piston/position"), Some(42.0));
        assert_eq!(r.channel("force/z"), Some(1.5));
        assert_eq!(r.channel("nope"), None);
        let c = Commands { valve_pa: [1.0, 2.0], valve_volts: [3.0, 4.0] };
        assert_eq!(c.channel("valve2/command"), Some(2.0));
        assert_eq!(c.channel("valve1/volts"), Some(3.0));
    }
}

//! The one signal registry: the name, SI unit, hardware channel path and
//! meaning of every signal a run produces. Simulation traces (`sim::Sample`,
//! `SIGNALS`), the real-time loop's tick fields (`LOOP_FIELDS`, the MCAP log),
//! the backends' channel names (pneumri-rt `hardware::STATE_CHANNELS`,
//! `COMMAND_CHANNELS`) and the Python tables (`_core.SIGNALS`,
//! `_core.SIGNAL_TABLE`, `_core.RT_TICK_FIELDS`) all come from here.

/// One signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Signal {
    /// name in traces, logs and plots
    pub name: &'static str,
    /// SI unit (or the values' meaning for status fields)
    pub unit: &'static str,
    /// the hardware channel it is read from or written to ("" when none)
    pub channel: &'static str,
    /// what it is
    pub description: &'static str,
}

const fn s(name: &'static str, unit: &'static str, channel: &'static str, description: &'static str) -> Signal {
    Signal { name, unit, channel, description }
}

pub const T: Signal = s("t", "s", "", "time of the tick");
pub const SETPOINT: Signal = s("setpoint", "m", "", "setpoint x_d");
pub const POSITION: Signal = s("position", "m", "", "measured (encoder) position, counts x count_m");
pub const POSITION_TRUE: Signal = s("position_true", "m", "piston/position_true", "true position (simulated plants)");
pub const VELOCITY: Signal = s("velocity", "m/s", "", "the controller's velocity estimate");
pub const VELOCITY_TRUE: Signal = s("velocity_true", "m/s", "piston/velocity_true", "true velocity (simulated plants)");
pub const COMMAND: Signal = s("command", "Pa", "", "controller output u (P1 = Pn + u, P2 = Pn - u)");
pub const VALVE1_COMMAND: Signal = s("valve1_command", "Pa", "valve1/command", "valve 1 command as realised by the DAQ, gauge");
pub const VALVE2_COMMAND: Signal = s("valve2_command", "Pa", "valve2/command", "valve 2 command as realised by the DAQ, gauge");
pub const VALVE1_VOLTS: Signal = s("valve1_volts", "V", "valve1/volts", "valve 1 output voltage");
pub const VALVE2_VOLTS: Signal = s("valve2_volts", "V", "valve2/volts", "valve 2 output voltage");
pub const P1: Signal = s("p1", "Pa", "chamber1/pressure", "chamber 1 pressure, gauge");
pub const P2: Signal = s("p2", "Pa", "chamber2/pressure", "chamber 2 pressure, gauge");
pub const FRICTION: Signal = s("friction", "N", "piston/friction", "friction force on the piston (simulated plants)");
/// Valve outlet pressures as read from the valves' actual-pressure monitors (the
/// supervisor's motion watch; NaN where not wired). Read by the backends, not
/// part of a simulated `Sample`; in the loop's tick record.
pub const VALVE1_PRESSURE: Signal = s("valve1_pressure", "Pa", "valve1/pressure", "valve 1 outlet pressure as read, gauge");
pub const VALVE2_PRESSURE: Signal = s("valve2_pressure", "Pa", "valve2/pressure", "valve 2 outlet pressure as read, gauge");
pub const FORCE_EXTERNAL: Signal = s("force_external", "N", "", "external force on the piston");
pub const FORCE_MEASURED: Signal = s("force_measured", "N", "", "external force as measured and given to the controller");
pub const FORCE_RAW: Signal = s("force_raw", "N", "", "the force sensor's reading before any compensation (NaN: no sensor)");

/// The signals of a simulation sample, in `Sample` field order.
pub const SAMPLE_SIGNALS: [Signal; 17] = [
    T, SETPOINT, POSITION, POSITION_TRUE, VELOCITY, VELOCITY_TRUE, COMMAND, VALVE1_COMMAND, VALVE2_COMMAND, VALVE1_VOLTS,
    VALVE2_VOLTS, P1, P2, FRICTION, FORCE_EXTERNAL, FORCE_MEASURED, FORCE_RAW,
];

pub const TICK: Signal = s("tick", "-", "", "tick number k");
pub const PERIOD: Signal = s("period", "s", "", "measured period since the previous tick");
pub const WORK: Signal = s("work", "s", "", "time from wake to the end of the tick's work");
pub const LATENCY: Signal = s("latency", "s", "", "wake time after the deadline");
pub const ENCODER_COUNTS: Signal = s("encoder_counts", "counts", "piston/position", "encoder counts, unwrapped from the hardware counter");
pub const FORCE_VOLTS: Signal = s("force_volts", "V", "force/z", "force-sensor voltage");
pub const OVERRUNS: Signal = s("overruns", "-", "", "overruns so far");
pub const READ_STATUS: Signal = s("read_status", "0 ok, 1 no data, 2 error", "", "status of the tick's read");
pub const SUPERVISOR: Signal = s("supervisor", "ok | safe_hold | vented", "", "supervisor state");

/// The real-time loop's own fields of a tick, besides the sample's signals, in log order.
pub const LOOP_SIGNALS: [Signal; 11] =
    [TICK, PERIOD, WORK, LATENCY, ENCODER_COUNTS, FORCE_VOLTS, OVERRUNS, READ_STATUS, SUPERVISOR, VALVE1_PRESSURE, VALVE2_PRESSURE];

const fn pairs<const N: usize>(signals: [Signal; N]) -> [(&'static str, &'static str); N] {
    let mut out = [("", ""); N];
    let mut i = 0;
    while i < N {
        out[i] = (signals[i].name, signals[i].unit);
        i += 1;
    }
    out
}

const SAMPLE_PAIRS: [(&str, &str); 17] = pairs(SAMPLE_SIGNALS);
const LOOP_PAIRS: [(&str, &str); 11] = pairs(LOOP_SIGNALS);

/// (name, SI unit) of `Sample`'s signals, in field order. Traces, logs and plots share these names.
pub const SIGNALS: &[(&str, &str)] = &SAMPLE_PAIRS;

/// (name, unit) of the loop's own tick fields, in log order.
pub const LOOP_FIELDS: &[(&str, &str)] = &LOOP_PAIRS;

/// The hardware state channels a backend reads, in `Readings` order.
pub const STATE_CHANNELS: [&str; 9] = [
    ENCODER_COUNTS.channel,
    FORCE_VOLTS.channel,
    POSITION_TRUE.channel,
    VELOCITY_TRUE.channel,
    P1.channel,
    P2.channel,
    FRICTION.channel,
    VALVE1_PRESSURE.channel,
    VALVE2_PRESSURE.channel,
];

/// Signals the backends read that are neither in a simulated `Sample` nor in the
/// loop's tick record (none now: the valve outlet pressures are logged, for
/// identification).
pub const HARDWARE_SIGNALS: [Signal; 0] = [];

/// The hardware command channels a backend writes, in `Commands` order.
pub const COMMAND_CHANNELS: [&str; 4] = [VALVE1_COMMAND.channel, VALVE2_COMMAND.channel, VALVE1_VOLTS.channel, VALVE2_VOLTS.channel];

/// Every signal by name (sample signals first, then the loop's).
pub fn by_name(name: &str) -> Option<Signal> {
    SAMPLE_SIGNALS.iter().chain(LOOP_SIGNALS.iter()).chain(HARDWARE_SIGNALS.iter()).find(|s| s.name == name).copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_channels_are_unique() {
        let all: Vec<Signal> = SAMPLE_SIGNALS.iter().chain(LOOP_SIGNALS.iter()).chain(HARDWARE_SIGNALS.iter()).copied().collect();
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(a.name, b.name);
                assert!(a.channel.is_empty() || a.channel != b.channel, "{} and {} share {}", a.name, b.name, a.channel);
            }
        }
        assert_eq!(by_name("p1").unwrap().channel, "chamber1/pressure");
    }
}

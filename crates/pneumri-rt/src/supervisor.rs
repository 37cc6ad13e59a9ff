//! The safety supervisor, between the controller and the hardware.
//!
//! Each tick it checks the reading, the controller's output and the loop's
//! timing; the first violation latches a fault. From then on the supervisor
//! owns the valves: the force-neutral operating point (chamber pressures that
//! balance the rod bias, `Rig::balanced_pressures_pa`) for `safe_hold_s`, then
//! vented (0 Pa gauge). Only `reset` clears the latch. `check` neither
//! allocates nor formats: a `FaultRecord` holds numbers and a static cause;
//! the logger formats the message.

use crate::config::SafetySettings;
use crate::hardware::{Readings, Status};
use crate::motion_watch::{MotionFault, MotionWatch};

/// Why the supervisor stopped a run. `as_str` is the cause string in logs,
/// messages and exit reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultCause {
    /// measured position outside [soft_min_m, soft_max_m]
    SoftLimit,
    /// |measured velocity| (encoder travel over velocity_window_s of measured time) above velocity_limit_m_s
    VelocityLimit,
    /// encoder position changed by more than encoder_jump_m + velocity_limit_m_s × period in one tick
    EncoderJump,
    /// encoder unchanged while motion is demanded: for frozen_time_s with a large error and |u|,
    /// or (motion watch) the modelled force demands motion with the valves following
    EncoderFrozen,
    /// (motion watch) a valve's outlet pressure does not follow its command
    ValveStuck,
    /// (motion watch) the modelled force demands motion, the encoder does not change, and
    /// there are no valve pressure readings to tell a frozen encoder from a stuck valve
    NoMotion,
    /// a reading or the controller's output is NaN or infinite
    NonFiniteReading,
    /// a reading outside its sensor's range (force input outside the AI range)
    ReadingOutOfRange,
    /// max_consecutive_overruns deadlines missed in a row
    Overruns,
    /// no fresh reading for comm_timeout_s
    CommTimeout,
    /// the hardware reported the connection gone (e.g. the virtual rig died)
    CommLost,
    /// the backend reported an error
    HardwareError,
    /// Ctrl-C, SIGTERM or a stop command
    OperatorStop,
}

impl FaultCause {
    pub fn as_str(self) -> &'static str {
        match self {
            FaultCause::SoftLimit => "soft_limit",
            FaultCause::VelocityLimit => "velocity_limit",
            FaultCause::EncoderJump => "encoder_jump",
            FaultCause::EncoderFrozen => "encoder_frozen",
            FaultCause::ValveStuck => "valve_stuck",
            FaultCause::NoMotion => "no_motion",
            FaultCause::NonFiniteReading => "nonfinite_reading",
            FaultCause::ReadingOutOfRange => "reading_out_of_range",
            FaultCause::Overruns => "overruns",
            FaultCause::CommTimeout => "comm_timeout",
            FaultCause::CommLost => "comm_lost",
            FaultCause::HardwareError => "hardware_error",
            FaultCause::OperatorStop => "operator_stop",
        }
    }

    /// What was measured and what was allowed, for the message.
    fn describe(self, value: f64, limit: f64, detail: &str, detail_value: f64) -> String {
        match self {
            FaultCause::EncoderFrozen if detail == MODELLED_FORCE => format!(
                "the modelled piston force {:.2} N exceeded {:.2} N (the demand threshold: motion_force_factor x breakaway there) for {:.3} s with the valves following, and the encoder did not change",
                value, limit, detail_value
            ),
            FaultCause::ValveStuck => format!(
                "{detail} is {:.1} kPa off its command's modelled response (tolerance {:.1} kPa) for {:.3} s",
                value * 1e-3, limit * 1e-3, detail_value
            ),
            FaultCause::NoMotion => format!(
                "the modelled piston force {:.2} N exceeded {:.2} N for {:.3} s and the encoder did not change: frozen encoder or stuck valve (no valve pressure readings to tell which)",
                value, limit, detail_value
            ),
            FaultCause::SoftLimit => format!("position {:.3} mm outside the soft limit {:.3} mm", value * 1e3, limit * 1e3),
            FaultCause::VelocityLimit => format!("velocity {:.1} mm/s beyond the limit {:.1} mm/s", value * 1e3, limit * 1e3),
            FaultCause::EncoderJump => format!("encoder jumped {:.3} mm in one tick (limit {:.3} mm)", value * 1e3, limit * 1e3),
            FaultCause::EncoderFrozen => format!("encoder unchanged for {:.3} s with an error of {:.3} mm and a large command (limit {:.3} s)", value, detail_value * 1e3, limit),
            FaultCause::NonFiniteReading => format!("non-finite value {value} in {detail}"),
            FaultCause::ReadingOutOfRange => format!("{detail} = {value} outside its range (±{limit})"),
            FaultCause::Overruns => format!("{value} consecutive overruns (limit {limit})"),
            FaultCause::CommTimeout => format!("no reading from the hardware for {:.1} ms (limit {:.1} ms)", value * 1e3, limit * 1e3),
            FaultCause::CommLost => format!("connection to the hardware lost ({detail})"),
            FaultCause::HardwareError => format!("hardware error ({detail})"),
            FaultCause::OperatorStop => format!("operator stop ({detail})"),
        }
    }
}

/// `FaultRecord::detail` of the motion watch's force-based faults.
pub const MODELLED_FORCE: &str = "modelled force";

/// A latched fault: what, when, the value and the limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultRecord {
    pub cause: FaultCause,
    /// time since the run started [s]
    pub t_s: f64,
    /// tick index
    pub tick: u64,
    /// the offending value (SI)
    pub value: f64,
    /// the limit it broke (SI)
    pub limit: f64,
    /// static detail: the channel or backend reason
    pub detail: &'static str,
    /// a number for the detail where needed (e.g. the error for a frozen encoder) [SI]
    pub detail_value: f64,
}

impl FaultRecord {
    /// The human-readable message (allocates: never called in the loop).
    pub fn message(&self) -> String {
        format!("{}: {} at t = {:.3} s (tick {})", self.cause.as_str(), self.cause.describe(self.value, self.limit, self.detail, self.detail_value), self.t_s, self.tick)
    }
}

/// Supervisor state, as logged each tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SupervisorState {
    /// running, the controller commands the valves
    Ok,
    /// latched fault: chambers held at the force-neutral operating point
    SafeHold,
    /// latched fault: valves vented
    Vented,
}

impl SupervisorState {
    pub fn as_str(self) -> &'static str {
        match self {
            SupervisorState::Ok => "ok",
            SupervisorState::SafeHold => "safe_hold",
            SupervisorState::Vented => "vented",
        }
    }
    pub fn code(self) -> u8 {
        match self {
            SupervisorState::Ok => 0,
            SupervisorState::SafeHold => 1,
            SupervisorState::Vented => 2,
        }
    }
}

/// Everything the supervisor looks at in one tick.
#[derive(Debug, Clone, Copy)]
pub struct TickInput<'a> {
    pub t_s: f64,
    pub tick: u64,
    pub status: Status,
    pub readings: &'a Readings,
    /// measured position [m]
    pub position_m: f64,
    /// setpoint [m]
    pub setpoint_m: f64,
    /// controller's velocity estimate [m/s] (logged; the limit is checked on the measured velocity)
    pub velocity_m_s: f64,
    /// controller output u [Pa]
    pub command_pa: f64,
    /// consecutive overruns so far
    pub consecutive_overruns: u32,
    /// force-input range (|volts| allowed)
    pub force_range_v: (f64, f64),
    /// measured period since the previous tick [s]
    pub period_s: f64,
    /// measured external force on the piston, when the force sensor is trusted (`force.to_controller`) [N]; NaN otherwise
    pub external_force_n: f64,
}

/// Fresh encoder readings kept for the measured velocity (a fixed ring: no
/// allocation in the loop). At the 20 kHz rate limit 256 samples span 12.8 ms.
const VELOCITY_HISTORY: usize = 256;

/// The safety supervisor.
#[derive(Debug, Clone)]
pub struct Supervisor {
    pub settings: SafetySettings,
    /// travel per count [m]
    count_m: f64,
    fault: Option<FaultRecord>,
    last_counts: Option<i64>,
    last_change_t: f64,
    /// time of the first read of the current run of unanswered reads (NaN: the last read was fresh)
    first_miss_t: f64,
    /// (time [s], counts) of the last fresh readings, oldest overwritten
    history: [(f64, i64); VELOCITY_HISTORY],
    history_len: usize,
    history_next: usize,
    /// the last measured velocity [m/s] (NaN before two fresh readings)
    measured_velocity_m_s: f64,
    /// frozen encoder / stuck valve from the modelled force (None: not watching)
    motion: Option<MotionWatch>,
}

impl Supervisor {
    pub fn new(settings: SafetySettings, count_m: f64) -> Self {
        Supervisor {
            settings,
            count_m,
            fault: None,
            last_counts: None,
            last_change_t: 0.0,
            first_miss_t: f64::NAN,
            history: [(0.0, 0); VELOCITY_HISTORY],
            history_len: 0,
            history_next: 0,
            measured_velocity_m_s: f64::NAN,
            motion: None,
        }
    }

    /// Adds the motion watch (frozen encoder, stuck valve) for `rig` at control period `period_s`.
    pub fn watching(mut self, rig: &pneumri_core::Rig, period_s: f64) -> Self {
        self.motion = Some(MotionWatch::new(rig, &self.settings, period_s));
        self
    }

    /// The motion watch, if any.
    pub fn motion_watch(&self) -> Option<&MotionWatch> {
        self.motion.as_ref()
    }

    /// The valve commands written at `t_s` (gauge Pa as realised): the motion watch's model input.
    pub fn commanded(&mut self, t_s: f64, valve_pa: [f64; 2]) {
        if let Some(m) = self.motion.as_mut() {
            m.commanded(t_s, valve_pa);
        }
    }

    fn trip_motion(&mut self, f: MotionFault, t_s: f64, tick: u64) -> FaultRecord {
        let limits = self.motion.as_ref().map(|m| (m.limits.valve_tolerance_pa, m.force_threshold()));
        let (cause, value, limit, detail, for_s) = match f {
            MotionFault::ValveStuck { index, error_pa, for_s } => (
                FaultCause::ValveStuck,
                error_pa,
                limits.map_or(f64::NAN, |l| l.0),
                if index == 0 { "valve1/pressure" } else { "valve2/pressure" },
                for_s,
            ),
            MotionFault::EncoderFrozen { force_n, for_s } => (FaultCause::EncoderFrozen, force_n, limits.map_or(f64::NAN, |l| l.1), MODELLED_FORCE, for_s),
            MotionFault::NoMotion { force_n, for_s } => (FaultCause::NoMotion, force_n, limits.map_or(f64::NAN, |l| l.1), MODELLED_FORCE, for_s),
        };
        let mut rec = self.trip(cause, t_s, tick, value, limit, detail);
        if rec.cause == cause && rec.t_s == t_s {
            rec.detail_value = for_s;
            self.fault = Some(rec);
        }
        rec
    }

    /// The velocity the limit is checked on: encoder travel over the measured
    /// time since the newest fresh reading at least `velocity_window_s` old
    /// (or the oldest kept) [m/s]. Taken over measured time, a late tick sees
    /// more travel over a longer time, not a spike.
    pub fn measured_velocity(&self) -> f64 {
        self.measured_velocity_m_s
    }

    fn record_fresh(&mut self, t_s: f64, counts: i64) {
        self.history[self.history_next] = (t_s, counts);
        self.history_next = (self.history_next + 1) % VELOCITY_HISTORY;
        self.history_len = (self.history_len + 1).min(VELOCITY_HISTORY);
        let mut base = None;
        for k in 1..self.history_len {
            let (t, c) = self.history[(self.history_next + VELOCITY_HISTORY - 1 - k) % VELOCITY_HISTORY];
            base = Some((t, c));
            if t_s - t >= self.settings.velocity_window_s {
                break;
            }
        }
        self.measured_velocity_m_s = match base {
            Some((t, c)) if t_s > t => (counts - c) as f64 * self.count_m / (t_s - t),
            _ => f64::NAN,
        };
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<&FaultRecord> {
        self.fault.as_ref()
    }

    /// Clears the latch (the explicit reset a restart needs).
    pub fn reset(&mut self) {
        self.fault = None;
        self.last_counts = None;
        self.last_change_t = 0.0;
        self.first_miss_t = f64::NAN;
        self.history_len = 0;
        self.history_next = 0;
        self.measured_velocity_m_s = f64::NAN;
        if let Some(m) = self.motion.as_mut() {
            m.reset();
        }
    }

    /// Starts supervising at time `t_s` (the first tick).
    pub fn start(&mut self, t_s: f64) -> Result<(), FaultRecord> {
        if let Some(f) = self.fault {
            return Err(f);
        }
        self.last_change_t = t_s;
        self.first_miss_t = f64::NAN;
        Ok(())
    }

    /// Latches `cause` unless a fault is already latched. Returns the latched fault.
    pub fn trip(&mut self, cause: FaultCause, t_s: f64, tick: u64, value: f64, limit: f64, detail: &'static str) -> FaultRecord {
        if self.fault.is_none() {
            self.fault = Some(FaultRecord { cause, t_s, tick, value, limit, detail, detail_value: f64::NAN });
        }
        self.fault.unwrap()
    }

    /// Checks the reading before the controller runs (position, timing,
    /// communication). Returns the fault it latched, if any.
    pub fn check_reading(&mut self, i: &TickInput) -> Option<FaultRecord> {
        if self.fault.is_some() {
            return None;
        }
        let s = self.settings.clone();
        match i.status {
            Status::Ok => self.first_miss_t = f64::NAN,
            Status::NoData => {
                // silence counts from the first read that went unanswered: a loop
                // that was itself late did not ask in between
                if self.first_miss_t.is_nan() {
                    self.first_miss_t = i.t_s;
                }
                let age = i.t_s - self.first_miss_t;
                if age > s.comm_timeout_s {
                    return Some(self.trip(FaultCause::CommTimeout, i.t_s, i.tick, age, s.comm_timeout_s, "read"));
                }
            }
            Status::Error(why) => {
                let cause = if why == "comm_lost" { FaultCause::CommLost } else { FaultCause::HardwareError };
                return Some(self.trip(cause, i.t_s, i.tick, f64::NAN, f64::NAN, why));
            }
        }
        if i.consecutive_overruns >= s.max_consecutive_overruns {
            return Some(self.trip(FaultCause::Overruns, i.t_s, i.tick, i.consecutive_overruns as f64, s.max_consecutive_overruns as f64, "loop"));
        }
        let r = i.readings;
        if !i.position_m.is_finite() {
            return Some(self.trip(FaultCause::NonFiniteReading, i.t_s, i.tick, i.position_m, f64::NAN, "piston/position"));
        }
        if !r.force_volts.is_finite() {
            return Some(self.trip(FaultCause::NonFiniteReading, i.t_s, i.tick, r.force_volts, f64::NAN, "force/z"));
        }
        let (lo, hi) = i.force_range_v;
        if r.force_volts < lo || r.force_volts > hi {
            return Some(self.trip(FaultCause::ReadingOutOfRange, i.t_s, i.tick, r.force_volts, hi.max(-lo), "force/z"));
        }
        if let Some(prev) = self.last_counts {
            let jump = (r.counts - prev) as f64 * self.count_m;
            // a late tick legitimately sees more travel: allow the velocity limit over the period
            let period = if i.period_s.is_finite() { i.period_s } else { 0.0 };
            let allowed = s.encoder_jump_m + s.velocity_limit_m_s * period;
            if jump.abs() > allowed {
                return Some(self.trip(FaultCause::EncoderJump, i.t_s, i.tick, jump.abs(), allowed, "piston/position"));
            }
            if r.counts != prev {
                self.last_change_t = i.t_s;
            }
        }
        if i.status == Status::Ok || self.last_counts.is_none() {
            self.last_counts = Some(r.counts);
        }
        if i.status == Status::Ok {
            self.record_fresh(i.t_s, r.counts);
            let (v, limit) = (self.measured_velocity_m_s, self.settings.velocity_limit_m_s);
            if v.abs() > limit {
                return Some(self.trip(FaultCause::VelocityLimit, i.t_s, i.tick, v, limit, "piston/position"));
            }
        }
        if i.position_m < s.soft_min_m {
            return Some(self.trip(FaultCause::SoftLimit, i.t_s, i.tick, i.position_m, s.soft_min_m, "piston/position"));
        }
        if i.position_m > s.soft_max_m {
            return Some(self.trip(FaultCause::SoftLimit, i.t_s, i.tick, i.position_m, s.soft_max_m, "piston/position"));
        }
        if i.status == Status::Ok {
            let found = self.motion.as_mut().and_then(|m| m.observe(i.t_s, r.counts, i.position_m, i.external_force_n, r.valve_pressure_pa));
            if let Some(f) = found {
                return Some(self.trip_motion(f, i.t_s, i.tick));
            }
        }
        None
    }

    /// Checks the controller's output and estimate (after the controller ran).
    pub fn check_command(&mut self, i: &TickInput) -> Option<FaultRecord> {
        if self.fault.is_some() {
            return None;
        }
        let s = &self.settings;
        if !i.command_pa.is_finite() {
            return Some(self.trip(FaultCause::NonFiniteReading, i.t_s, i.tick, i.command_pa, f64::NAN, "controller output"));
        }
        let error = (i.position_m - i.setpoint_m).abs();
        let still = i.t_s - self.last_change_t;
        if error > s.frozen_error_m && i.command_pa.abs() > s.frozen_command_pa {
            if still > s.frozen_time_s {
                // a valve not following its command explains the standstill better than the encoder
                if let Some((k, err)) = self.motion.as_ref().and_then(|m| m.valve_mismatch(i.t_s, 0.0)) {
                    let mut f = self.trip(FaultCause::ValveStuck, i.t_s, i.tick, err, self.motion.as_ref().map_or(f64::NAN, |m| m.limits.valve_tolerance_pa), if k == 0 { "valve1/pressure" } else { "valve2/pressure" });
                    f.detail_value = still;
                    self.fault = Some(f);
                    return Some(f);
                }
                let mut f = self.trip(FaultCause::EncoderFrozen, i.t_s, i.tick, still, s.frozen_time_s, "piston/position");
                f.detail_value = error;
                self.fault = Some(f);
                return Some(f);
            }
        } else {
            // quiet or near the target: standing still is legitimate; the demand must last
            // frozen_time_s from its start (restarting at t − frozen_time_s tripped at the
            // first tick of the next setpoint step after a long hold: fig6 at 42 s)
            self.last_change_t = i.t_s;
        }
        None
    }

    /// Supervisor state at `t_s` (safe-state phase after a fault).
    pub fn state(&self, t_s: f64) -> SupervisorState {
        match self.fault {
            None => SupervisorState::Ok,
            Some(f) if t_s - f.t_s < self.settings.safe_hold_s => SupervisorState::SafeHold,
            Some(_) => SupervisorState::Vented,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sup() -> Supervisor {
        let s = SafetySettings { soft_max_m: 0.15, ..SafetySettings::default() };
        Supervisor::new(s, 12.7e-6)
    }

    fn input<'a>(t: f64, r: &'a Readings, x: f64, xd: f64, u: f64) -> TickInput<'a> {
        TickInput {
            t_s: t,
            tick: (t / 0.002).round() as u64,
            status: Status::Ok,
            readings: r,
            position_m: x,
            setpoint_m: xd,
            velocity_m_s: 0.0,
            command_pa: u,
            consecutive_overruns: 0,
            force_range_v: (-10.0, 10.0),
            period_s: 0.002,
            external_force_n: f64::NAN,
        }
    }

    fn counts(x: f64) -> i64 {
        (x / 12.7e-6).floor() as i64
    }

    #[test]
    fn each_check_trips_with_its_cause() {
        // soft limit: 1 mm beyond the 150 mm soft maximum
        let mut s = sup();
        let x = 0.151;
        let r = Readings { counts: counts(x), ..Readings::default() };
        assert_eq!(s.check_reading(&input(0.0, &r, x, 0.1, 0.0)).unwrap().cause, FaultCause::SoftLimit);

        // encoder jump: 10 mm in one tick is 5 m/s at 500 Hz
        let mut s = sup();
        let r0 = Readings { counts: counts(0.01), ..Readings::default() };
        assert!(s.check_reading(&input(0.0, &r0, 0.01, 0.01, 0.0)).is_none());
        let r1 = Readings { counts: counts(0.02), ..Readings::default() };
        assert_eq!(s.check_reading(&input(0.002, &r1, 0.02, 0.01, 0.0)).unwrap().cause, FaultCause::EncoderJump);

        // non-finite force reading
        let mut s = sup();
        let r = Readings { force_volts: f64::NAN, ..Readings::default() };
        let f = s.check_reading(&input(0.0, &r, 0.0, 0.0, 0.0)).unwrap();
        assert_eq!((f.cause, f.detail), (FaultCause::NonFiniteReading, "force/z"));

        // out-of-range force input
        let mut s = sup();
        let r = Readings { force_volts: 12.0, ..Readings::default() };
        assert_eq!(s.check_reading(&input(0.0, &r, 0.0, 0.0, 0.0)).unwrap().cause, FaultCause::ReadingOutOfRange);

        // velocity limit: the encoder moving at 2 m/s (4 mm a tick, within the jump allowance)
        let mut s = sup();
        let mut tripped = None;
        for k in 0..20 {
            let x = 0.01 + 2.0 * 0.002 * k as f64;
            let r = Readings { counts: counts(x), ..Readings::default() };
            if let Some(f) = s.check_reading(&input(k as f64 * 0.002, &r, x, x, 0.0)) {
                tripped = Some((k, f));
                break;
            }
        }
        let (k, f) = tripped.expect("2 m/s trips the 1.5 m/s limit");
        assert_eq!(f.cause, FaultCause::VelocityLimit);
        assert!(k <= 2 && (f.value - 2.0).abs() < 0.01, "tick {k}: {} m/s", f.value);
        let r = Readings::default();

        // overruns, comm timeout, comm lost
        let mut s = sup();
        let mut i = input(0.0, &r, 0.0, 0.0, 0.0);
        i.consecutive_overruns = 50;
        assert_eq!(s.check_reading(&i).unwrap().cause, FaultCause::Overruns);
        // unanswered reads every tick from 0.1 s: a fault once they span 20 ms,
        // counted from the first unanswered read, not from a late loop's last reading
        let mut s = sup();
        s.start(0.0).unwrap();
        assert!(s.check_reading(&input(0.0, &r, 0.0, 0.0, 0.0)).is_none());
        let mut tripped = None;
        for k in 0..20 {
            let mut i = input(0.1 + 0.002 * k as f64, &r, 0.0, 0.0, 0.0);
            i.status = Status::NoData;
            if let Some(f) = s.check_reading(&i) {
                tripped = Some(f);
                break;
            }
        }
        let f = tripped.expect("comm timeout");
        assert_eq!(f.cause, FaultCause::CommTimeout);
        assert!(f.t_s > 0.1199 && f.t_s < 0.1221, "{}", f.t_s);
        let mut s = sup();
        let mut i = input(0.0, &r, 0.0, 0.0, 0.0);
        i.status = Status::Error("comm_lost");
        assert_eq!(s.check_reading(&i).unwrap().cause, FaultCause::CommLost);
    }

    #[test]
    fn a_late_tick_is_not_a_velocity_spike() {
        // 0.2 m/s, then a 60 ms stall: the reading after it has moved 12 mm in
        // one tick, over 60 ms of measured time, which is still 0.2 m/s
        let mut s = sup();
        let v = 0.2;
        let mut t = 0.0;
        for k in 0..40 {
            t += if k == 30 { 0.060 } else { 0.002 };
            let x = 0.01 + v * t;
            let r = Readings { counts: counts(x), ..Readings::default() };
            let mut i = input(t, &r, x, x, 0.0);
            i.period_s = if k == 30 { 0.060 } else { 0.002 };
            assert!(s.check_reading(&i).is_none(), "tick {k}: {:?}", s.fault());
            if k > 5 {
                assert!((s.measured_velocity() - v).abs() < 0.01, "tick {k}: {} m/s", s.measured_velocity());
            }
        }
    }

    #[test]
    fn frozen_encoder_needs_error_and_command_and_time() {
        let mut s = sup();
        s.start(0.0).unwrap();
        let r = Readings { counts: 0, ..Readings::default() };
        // at the target and quiet: standing still for seconds is fine
        for k in 0..1500 {
            let i = input(k as f64 * 0.002, &r, 0.0, 0.0, 1000.0);
            assert!(s.check_reading(&i).is_none());
            assert!(s.check_command(&i).is_none());
        }
        // 10 mm away with a large command and no count change: trips after frozen_time_s
        let t0 = 3.0;
        let mut tripped = None;
        for k in 0..1000 {
            let t = t0 + k as f64 * 0.002;
            let i = input(t, &r, 0.0, 0.01, 50e3);
            s.check_reading(&i);
            if let Some(f) = s.check_command(&i) {
                tripped = Some(f);
                break;
            }
        }
        let f = tripped.expect("frozen encoder detected");
        assert_eq!(f.cause, FaultCause::EncoderFrozen);
        assert!(f.t_s - t0 <= 0.5 + 0.01, "detected after {} s", f.t_s - t0);
        // ... and not before: the seconds of legitimate standstill before the demand do not count
        assert!(f.t_s - t0 >= 0.5 - 0.002, "detected after {} s", f.t_s - t0);
        assert!(f.message().contains("encoder_frozen"));
    }

    #[test]
    fn fault_latches_until_reset_and_drives_the_safe_sequence() {
        let mut s = sup();
        let r = Readings::default();
        let f = s.trip(FaultCause::OperatorStop, 1.0, 500, f64::NAN, f64::NAN, "SIGINT");
        // a later, different violation does not replace the first cause
        let r2 = Readings { force_volts: f64::NAN, ..r };
        assert!(s.check_reading(&input(1.1, &r2, 0.0, 0.0, 0.0)).is_none());
        assert_eq!(s.fault().unwrap().cause, f.cause);
        assert_eq!(s.state(1.5), SupervisorState::SafeHold);
        assert_eq!(s.state(2.01), SupervisorState::Vented);
        assert!(s.start(3.0).is_err(), "a latched supervisor refuses to start");
        s.reset();
        assert!(s.start(3.0).is_ok());
        assert_eq!(s.state(3.0), SupervisorState::Ok);
    }
}

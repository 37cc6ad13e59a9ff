//! The periodic loop: read → supervise → update → write, at the rig's control
//! rate, on absolute deadlines of the monotonic clock.
//!
//! Per tick k (deadline d_k = t0 + k·T):
//! ```text
//! sleep until d_k (clock_nanosleep TIMER_ABSTIME); t = now − t0; period = now − previous wake
//! read        hardware → counts, force volts      (Status: ok / no data / error)
//! supervise   reading checks (comm, overruns, finite, range, jump, soft limits)
//! update      controller(t, x_d(t), x, F)          only while no fault is latched
//! supervise   output checks (finite, velocity, frozen encoder)
//! write       P1 = Pn + u, P2 = Pn − u through the card's command path, or the safe state
//! log         push one TickRecord to the SPSC queue (never blocks; a full queue drops and counts)
//! ```
//! A tick whose work ends after the next deadline is an overrun; when the loop
//! is more than a whole period late, it skips to the next future deadline and
//! counts the skipped ticks. No allocation, lock or I/O happens inside the
//! loop: the logger thread does the writing.
//!
//! The clock is injectable (`clock::LoopClock`): the monotonic clock on a rig;
//! with `lockstep` (a lock-step virtual rig) the simulated clock, on which
//! tick k is at exactly k·T and the run reproduces `simulate` tick for tick.
//! The actuate stage is the core's `step::actuate` (docs/architecture.md).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use pneumri_core::controller::{ControllerConfig, Measurement};
use pneumri_core::daq::CommandPath;
use pneumri_core::metrics::{run_metrics, RunMetrics};
use pneumri_core::step;
use pneumri_core::{Profile, Rig};

use crate::clock::{self, LoopClock, MonotonicClock, RtSetup, SimulatedClock};
use crate::config::{Backend, RtSettings};
use crate::hardware::{Commands, Hardware, Managed, Readings, Status};
use crate::log::{self, EndRecord, LogItem, McapLog, TickRecord};
use pneumri_core::Sample;
use crate::setpoint::{LiveSetpoint, SettleWatch};
use crate::supervisor::{FaultCause, FaultRecord, Supervisor, SupervisorState, TickInput};
use crate::RtError;

pub use crate::signals::StopSignals;

/// What to run.
pub struct RunOptions {
    pub rig: Rig,
    pub controller: ControllerConfig,
    /// shown in the log
    pub controller_name: String,
    pub profile: Profile,
    /// cut the profile short [s]
    pub duration_s: Option<f64>,
    /// override of `[hardware] backend`
    pub backend: Option<Backend>,
    /// override of `[hardware.virtual] address`
    pub address: Option<String>,
    /// MCAP log path
    pub log_path: Option<PathBuf>,
    /// live status line on stderr
    pub status: bool,
    /// live view: Foxglove WebSocket server at `[HOST:]PORT`
    pub live: Option<String>,
    /// set to stop the run (operator stop)
    pub stop: Arc<AtomicBool>,
    /// a backend instance to use instead of building one from the rig (tests)
    pub hardware: Option<Box<dyn Hardware>>,
    /// run on the simulated clock against a lock-step virtual rig
    /// (`pneumri virtual-rig --lockstep`): one control period per exchange
    pub lockstep: bool,
    /// a clock to use instead of the monotonic one (or the simulated one with `lockstep`): tests
    pub clock: Option<Box<dyn LoopClock>>,
    /// setpoints written at run time by another thread instead of the profile
    /// (`pneumri serve`): the loop runs until a stop or a fault, and publishes
    /// its measurement there (`setpoint`)
    pub live_setpoint: Option<Arc<LiveSetpoint>>,
}

impl RunOptions {
    pub fn new(rig: Rig, controller: ControllerConfig, profile: Profile) -> Self {
        RunOptions {
            rig,
            controller_name: controller.kind().to_string(),
            controller,
            profile,
            duration_s: None,
            backend: None,
            address: None,
            log_path: None,
            status: false,
            live: None,
            stop: Arc::new(AtomicBool::new(false)),
            hardware: None,
            lockstep: false,
            clock: None,
            live_setpoint: None,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub backend: &'static str,
    pub ticks: u64,
    pub expected_ticks: u64,
    pub overruns: u64,
    pub skipped_ticks: u64,
    pub dropped_records: u64,
    pub fault: Option<FaultRecord>,
    pub fault_message: Option<String>,
    pub setup: RtSetup,
    pub metrics: RunMetrics,
    /// period statistics of |period − T| over the run [s]: p50, p99, max
    pub jitter_s: [f64; 3],
    pub periods_s: Vec<f64>,
    pub duration_s: f64,
    /// loop time of each tick up to a fault [s]
    pub t_s: Vec<f64>,
    /// measured (encoder) position of each tick up to a fault [m]
    pub position_m: Vec<f64>,
}

fn build_backend(s: &RtSettings, backend: Backend, address: &str, rig: &Rig, lockstep: bool) -> Result<Box<dyn Hardware>, RtError> {
    Ok(match backend {
        Backend::Mock => Box::new(crate::mock::MockHardware::new(rig.encoder.count_m, s.force.n_per_v, s.force.offset_v)),
        Backend::Virtual => {
            // lock-step: the rig answers when its plant has advanced, however long that takes
            let wait = if lockstep { Duration::from_secs_f64(s.virtual_.connect_timeout_s) } else { Duration::from_secs_f64((0.6 * s.period_s).max(200e-6)) };
            Box::new(crate::virtual_rig::VirtualHardware::new(address, rig.encoder.counter_bits, wait, Duration::from_secs_f64(s.virtual_.connect_timeout_s)))
        }
        Backend::Comedi => Box::new(crate::comedi::ComediHardware::new(s.comedi.clone(), rig)?),
    })
}

fn profile_json(p: &Profile) -> String {
    let steps: Vec<String> = p.steps.iter().map(|(t, x)| format!("[{t:e},{x:e}]")).collect();
    format!("{{\"name\":{},\"initial_m\":{:e},\"steps\":[{}],\"end_s\":{:e}}}", log::json_str(&p.name), p.initial_m, steps.join(","), p.end_s)
}

/// Runs the loop to the end of the profile, a fault or a stop.
pub fn run(mut opts: RunOptions) -> Result<RunReport, RtError> {
    // before anything slow: a stop from now on is honoured at the first tick
    let _signals = crate::stop_early::install();
    let rig = opts.rig.clone();
    let settings = RtSettings::from_rig(&rig)?;
    let backend = opts.backend.unwrap_or(settings.backend);
    if opts.lockstep && backend != Backend::Virtual && opts.hardware.is_none() {
        return Err(RtError::Input(format!(
            "--lockstep: got backend \"{}\"; allowed: only with the virtual backend (a lock-step `pneumri virtual-rig --lockstep`)",
            backend.name()
        )));
    }
    let address = opts.address.clone().unwrap_or_else(|| settings.virtual_.address.clone());
    let mut profile = opts.profile.clone();
    if let Some(d) = opts.duration_s {
        if !(d.is_finite() && d > 0.0) {
            return Err(RtError::Input(format!("--duration-s: got {d}; allowed: a finite number of seconds > 0")));
        }
        profile.end_s = profile.end_s.min(d);
        profile.steps.retain(|(t, _)| *t < profile.end_s);
    }
    profile.check_within(rig.cylinder.stroke_m)?;
    let s = &settings.safety;
    for (t, x) in std::iter::once((0.0, profile.initial_m)).chain(profile.steps.iter().copied()) {
        if x < s.soft_min_m || x > s.soft_max_m {
            return Err(RtError::Input(format!(
                "profile: setpoint {:.3} mm at t = {t} s; allowed: within the soft limits [{:.3}, {:.3}] mm (hardware.safety)",
                x * 1e3, s.soft_min_m * 1e3, s.soft_max_m * 1e3
            )));
        }
    }
    let hw = match opts.hardware.take() {
        Some(h) => h,
        None => build_backend(&settings, backend, &address, &rig, opts.lockstep)?,
    };
    let mut hw = Managed::new(hw);
    let backend_name = hw.name();
    let run_info = format!(
        "{{\"rig\":{},\"controller\":{},\"controller_toml\":{},\"profile\":{},\"rate_hz\":{:e},\"backend\":{},\"address\":{},\"rig_toml\":{}}}",
        log::json_str(&rig.name),
        log::json_str(&opts.controller_name),
        log::json_str(&opts.controller.to_toml_string()),
        profile_json(&profile),
        rig.control.rate_hz,
        log::json_str(backend_name),
        log::json_str(if backend_name == "virtual" { &address } else { "" }),
        log::json_str(&rig.to_toml_string()),
    );
    let log = match &opts.log_path {
        Some(p) => Some(McapLog::create(p)?),
        None => None,
    };
    let live = match &opts.live {
        Some(spec) => {
            let server = crate::live::LiveServer::start(spec, &log::topics(), log::SOFTWARE)?;
            eprintln!("live view: {} (Foxglove: Open connection)", server.url());
            Some(server)
        }
        None => None,
    };
    hw.configure().map_err(crate::rig_owner::classify)?;

    let (tx, rx) = rtrb::RingBuffer::<LogItem>::new(settings.log_queue_ticks);
    let logger = log::spawn_logger(log::Sinks { log, live, messages: log::Messages::new(&run_info) }, rx, opts.status);
    let stop = opts.stop.clone();
    let controller = opts.controller;
    let settings_c = settings.clone();
    let rig_c = rig.clone();
    let profile_c = profile.clone();
    let live_c = opts.live_setpoint.clone();
    let mut loop_clock: Box<dyn LoopClock> = match opts.clock.take() {
        Some(c) => c,
        None if opts.lockstep => Box::new(SimulatedClock::new(settings.period_s)),
        None => Box::new(MonotonicClock),
    };
    let loop_thread = std::thread::Builder::new()
        .name("pneumri-rt".into())
        .spawn(move || {
            let _signals = StopSignals::install();
            let mut setup = RtSetup::default();
            if settings_c.lock_memory {
                clock::lock_memory(&mut setup);
            }
            clock::request_fifo(settings_c.rt_priority, &mut setup);
            // activate after the (slow) real-time setup, so the plant and the loop start together
            let out = match hw.activate() {
                Ok(()) => Ok(run_loop(&rig_c, &settings_c, &controller, &profile_c, &mut hw, tx, &stop, loop_clock.as_mut(), live_c.as_deref())),
                Err(e) => Err(crate::rig_owner::classify(e)),
            };
            if let Some(l) = &live_c {
                l.end();
            }
            clock::unlock_memory(&setup);
            (out, setup, hw)
        })
        .map_err(|e| RtError::Io(format!("cannot start the loop thread: {e}")))?;
    let (out, setup, _hw) = loop_thread.join().map_err(|_| RtError::Io("the loop thread panicked".into()))?;
    let stats = logger.join().map_err(|_| RtError::Io("the logger thread panicked".into()))?;
    let out = out?;
    stats?;
    let metrics = run_metrics(&out.t, &out.x, None, &profile.segments(), rig.encoder.count_m);
    let mut dev: Vec<f64> = out.periods.iter().map(|p| (p - settings.period_s).abs()).collect();
    dev.sort_by(|a, b| a.total_cmp(b));
    let q = |f: f64| if dev.is_empty() { f64::NAN } else { dev[((dev.len() - 1) as f64 * f).round() as usize] };
    Ok(RunReport {
        backend: backend_name,
        ticks: out.end.ticks,
        expected_ticks: out.end.expected_ticks,
        overruns: out.end.overruns,
        skipped_ticks: out.end.skipped_ticks,
        dropped_records: out.end.dropped_records,
        fault_message: out.fault.map(|f| f.message()),
        fault: out.fault,
        setup,
        metrics,
        jitter_s: [q(0.5), q(0.99), q(1.0)],
        periods_s: out.periods,
        duration_s: out.duration_s,
        t_s: out.t,
        position_m: out.x,
    })
}

struct LoopOut {
    end: EndRecord,
    fault: Option<FaultRecord>,
    t: Vec<f64>,
    x: Vec<f64>,
    periods: Vec<f64>,
    duration_s: f64,
}

fn run_loop(
    rig: &Rig,
    settings: &RtSettings,
    cfg: &ControllerConfig,
    profile: &Profile,
    hw: &mut Managed,
    mut tx: rtrb::Producer<LogItem>,
    stop: &AtomicBool,
    clock: &mut dyn LoopClock,
    live: Option<&LiveSetpoint>,
) -> LoopOut {
    let period_s = settings.period_s;
    let period_ns = (period_s * 1e9).round() as i64;
    // live setpoints: no end known; the report's samples are not kept
    let expected = if live.is_some() { 0 } else { (profile.end_s / period_s + 1e-9).floor() as u64 + 1 };
    let cap = expected as usize + 16;
    let mut settle = SettleWatch::new(rig.encoder.count_m);
    let mut fault_published = false;
    // everything the loop needs, allocated before it starts
    let mut t_all: Vec<f64> = Vec::with_capacity(cap);
    let mut x_all: Vec<f64> = Vec::with_capacity(cap);
    let mut periods: Vec<f64> = Vec::with_capacity(cap);
    let mut controller = cfg.build(rig);
    controller.reset();
    let path = CommandPath::from_rig(rig);
    let nominal = rig.nominal_gauge_pa();
    let count_m = rig.encoder.count_m;
    let force = settings.force.clone();
    let force_range = (rig.daq.ai_min_v, rig.daq.ai_max_v);
    let mut sup = Supervisor::new(settings.safety.clone(), count_m);
    if hw.actuates() {
        sup = sup.watching(rig, period_s);
    }
    let mut readings = Readings::default();
    let realise = |p1: f64, p2: f64| {
        let a = step::actuate_pressures(&path, p1, p2);
        Commands { valve_pa: a.valve_pa, valve_volts: a.valve_volts }
    };
    // The safe state holds the operating point with zero net force: the
    // chamber pressures that balance the rod bias (both at Pn would push the
    // slider outwards with Pn·Ar = 5.5 N, more than its breakaway friction).
    let [hold1, hold2] = rig.balanced_pressures_pa();
    let hold_cmd = realise(hold1, hold2);
    let vent_cmd = realise(0.0, 0.0);

    let mut end = EndRecord { expected_ticks: expected, ..EndRecord::default() };
    let mut consecutive = 0u32;
    let mut fault: Option<FaultRecord> = None;
    let t0 = clock.now_ns();
    let mut deadline = t0;
    let mut prev_wake = t0 - period_ns;
    let _ = sup.start(0.0);
    // the wall clock at t0 (a few µs later): the time base of the log
    if tx.push(LogItem::Start { t0_unix_ns: log::unix_now_ns() }).is_err() {
        end.dropped_records += 1;
    }
    let mut tick: u64 = 0;
    let mut vented = false;
    loop {
        clock.sleep_until_ns(deadline);
        let wake = clock.now_ns();
        let t = clock.seconds(t0, wake);
        let measured_period = clock.seconds(prev_wake, wake);
        prev_wake = wake;
        if tick > 0 && periods.len() < periods.capacity() {
            periods.push(measured_period);
        }

        let status = hw.read(t, measured_period, &mut readings);
        let position = readings.counts as f64 * count_m;
        let setpoint = match live {
            Some(l) => l.take(position, settings.safety.soft_min_m, settings.safety.soft_max_m),
            None => profile.setpoint_at(t),
        };
        let force_n = force.newtons(readings.force_volts);
        let mut input = TickInput {
            t_s: t,
            tick,
            status,
            readings: &readings,
            position_m: position,
            setpoint_m: setpoint,
            velocity_m_s: f64::NAN,
            command_pa: 0.0,
            consecutive_overruns: consecutive,
            force_range_v: force_range,
            period_s: measured_period,
            external_force_n: if force.to_controller { force_n } else { f64::NAN },
        };
        let mut new_fault = None;
        if fault.is_none() && (stop.load(Ordering::Relaxed) || StopSignals::requested()) {
            let why = if stop.load(Ordering::Relaxed) { "stop command" } else { "SIGINT/SIGTERM" };
            new_fault = Some(sup.trip(FaultCause::OperatorStop, t, tick, f64::NAN, f64::NAN, why));
        }
        if fault.is_none() && new_fault.is_none() {
            new_fault = sup.check_reading(&input);
        }
        let mut u = f64::NAN;
        let mut velocity = f64::NAN;
        if fault.is_none() && new_fault.is_none() {
            let m = Measurement {
                t_s: t,
                setpoint_m: setpoint,
                position_m: position,
                external_force_n: if force.to_controller { force_n } else { f64::NAN },
            };
            u = controller.update(&m);
            velocity = controller.velocity_estimate();
            input.command_pa = u;
            input.velocity_m_s = velocity;
            new_fault = sup.check_command(&input);
        }
        if let Some(f) = new_fault {
            fault = Some(f);
            // error transition: the safe state first, then the record
            hw.error(&hold_cmd);
            if tx.push(LogItem::Fault(f)).is_err() {
                end.dropped_records += 1;
            }
        }
        let state = sup.state(t);
        let cmd = match state {
            SupervisorState::Ok => {
                let a = step::actuate(&path, nominal, u);
                Commands { valve_pa: a.valve_pa, valve_volts: a.valve_volts }
            }
            SupervisorState::SafeHold => hold_cmd,
            SupervisorState::Vented => vent_cmd,
        };
        let write_status: Status = if state == SupervisorState::Ok { hw.write(t, measured_period, &cmd) } else { hw.write_safe(&cmd) };
        sup.commanded(t, cmd.valve_pa);
        if let (Status::Error(why), None) = (write_status, fault) {
            // the commands did not reach the valves: a fault like a failed read
            let cause = if why == "comm_lost" { FaultCause::CommLost } else { FaultCause::HardwareError };
            let f = sup.trip(cause, t, tick, f64::NAN, f64::NAN, why);
            fault = Some(f);
            hw.error(&hold_cmd);
            if tx.push(LogItem::Fault(f)).is_err() {
                end.dropped_records += 1;
            }
        }
        if state == SupervisorState::Vented {
            vented = true;
        }
        let done = clock.now_ns();
        let rec = TickRecord {
            tick,
            sample: Sample {
                t_s: t,
                setpoint_m: setpoint,
                position_m: position,
                position_true_m: readings.position_true_m,
                velocity_m_s: velocity,
                velocity_true_m_s: readings.velocity_true_m_s,
                command_pa: u,
                valve1_command_pa: cmd.valve_pa[0],
                valve2_command_pa: cmd.valve_pa[1],
                valve1_volts: cmd.valve_volts[0],
                valve2_volts: cmd.valve_volts[1],
                p1_pa: readings.p1_pa,
                p2_pa: readings.p2_pa,
                friction_n: readings.friction_n,
                force_external_n: f64::NAN,
                force_measured_n: force_n,
                ..Sample::nan()
            },
            period_s: if tick == 0 { f64::NAN } else { measured_period },
            work_s: clock.seconds(wake, done),
            latency_s: clock.seconds(deadline, wake),
            encoder_counts: readings.counts,
            force_volts: readings.force_volts,
            overruns: end.overruns,
            read_status: match status {
                Status::Ok => 0,
                Status::NoData => 1,
                Status::Error(_) => 2,
            },
            supervisor: state.code(),
            valve_pressure_pa: readings.valve_pressure_pa,
        };
        if tx.push(LogItem::Tick(rec)).is_err() {
            end.dropped_records += 1;
        }
        if let Some(l) = live {
            let settled = settle.update(t, readings.counts, position, setpoint) && fault.is_none();
            l.publish(t, position, settled);
            if let (Some(f), false) = (fault, fault_published) {
                fault_published = l.publish_fault(f);
            }
        }
        if fault.is_none() && t_all.len() < t_all.capacity() {
            t_all.push(t);
            x_all.push(position);
        }
        end.ticks += 1;
        tick += 1;
        if vented || (fault.is_none() && live.is_none() && t + 0.5 * period_s >= profile.end_s) {
            break;
        }
        deadline += period_ns;
        let after = clock.now_ns();
        if after > deadline {
            end.overruns += 1;
            consecutive += 1;
            if after > deadline + period_ns {
                let skip = (after - deadline) / period_ns;
                deadline += skip * period_ns;
                end.skipped_ticks += skip as u64;
            }
        } else {
            consecutive = 0;
        }
    }
    let duration_s = { let end_ns = clock.now_ns(); clock.seconds(t0, end_ns) };
    if fault.is_none() {
        let _ = hw.shutdown(&vent_cmd);
    } else {
        let _ = hw.write_safe(&vent_cmd);
    }
    end.fault = fault.is_some();
    if live.is_some() {
        // no profile end: the run was to last until it was stopped
        end.expected_ticks = end.ticks;
    }
    let _ = tx.push(LogItem::End(end));
    LoopOut { end, fault, t: t_all, x: x_all, periods, duration_s }
}

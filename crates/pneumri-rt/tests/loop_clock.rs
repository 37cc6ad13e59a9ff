//! The real-time loop's overrun and skip logic on an injected clock (issue 10):
//! a clock that moves only when the loop sleeps or when the backend's `read`
//! "takes time", so each tick's work is scripted exactly.

use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;

use pneumri_core::{ControllerConfig, Profile, Rig};
use pneumri_rt::clock::LoopClock;
use pneumri_rt::mock::MockHardware;
use pneumri_rt::{run, Commands, FaultCause, Hardware, Readings, RunOptions, Status};

const PERIOD_NS: i64 = 2_000_000; // desai2011: 500 Hz

/// Time shared by the clock and the backend [ns].
struct ScriptedClock(Arc<AtomicI64>);

impl LoopClock for ScriptedClock {
    fn now_ns(&mut self) -> i64 {
        self.0.load(Ordering::SeqCst)
    }
    fn sleep_until_ns(&mut self, deadline_ns: i64) {
        self.0.fetch_max(deadline_ns, Ordering::SeqCst);
    }
}

/// The mock backend whose `read` of tick k takes `work(k)` ns of clock time.
struct SlowReads {
    inner: MockHardware,
    now: Arc<AtomicI64>,
    tick: u64,
    work: fn(u64) -> i64,
}

impl Hardware for SlowReads {
    fn name(&self) -> &'static str {
        "mock"
    }
    fn configure(&mut self) -> Result<(), String> {
        self.inner.configure()
    }
    fn activate(&mut self) -> Result<(), String> {
        self.inner.activate()
    }
    fn deactivate(&mut self) -> Result<(), String> {
        self.inner.deactivate()
    }
    fn read(&mut self, t: f64, p: f64, out: &mut Readings) -> Status {
        self.now.fetch_add((self.work)(self.tick), Ordering::SeqCst);
        self.tick += 1;
        self.inner.read(t, p, out)
    }
    fn write(&mut self, t: f64, p: f64, cmd: &Commands) -> Status {
        self.inner.write(t, p, cmd)
    }
}

fn run_with(work: fn(u64) -> i64, duration_s: f64) -> pneumri_rt::RunReport {
    let o = [("hardware.rt_priority", "0"), ("hardware.lock_memory", "false")];
    let o: Vec<(String, String)> = o.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    let rig = Rig::builtin("desai2011", &o).unwrap().unwrap();
    let cfg = ControllerConfig::builtin("smc1").unwrap().unwrap();
    let now = Arc::new(AtomicI64::new(1_000_000_000));
    let mut opts = RunOptions::new(rig.clone(), cfg, Profile::fig6());
    opts.duration_s = Some(duration_s);
    opts.hardware = Some(Box::new(SlowReads { inner: MockHardware::new(rig.encoder.count_m, 1.0, 0.0), now: now.clone(), tick: 0, work }));
    opts.clock = Some(Box::new(ScriptedClock(now)));
    run(opts).unwrap()
}

#[test]
fn on_time_ticks_neither_overrun_nor_skip() {
    let r = run_with(|_| PERIOD_NS / 2, 0.1);
    assert_eq!((r.overruns, r.skipped_ticks, r.fault), (0, 0, None));
    // 0.1 s at 500 Hz: ticks 0..=50, every measured period exactly T
    assert_eq!(r.ticks, 51);
    assert!(r.periods_s.iter().all(|p| (p - 2e-3).abs() < 1e-12), "{:?}", r.periods_s);
}

#[test]
fn a_late_tick_is_an_overrun_and_a_whole_period_late_skips_to_the_next_future_deadline() {
    // tick 3 ends 0.5 T after the next deadline: one overrun, nothing skipped;
    // tick 6 works 3.5 T: it ends 2.5 T after d7, so d7 and d8 are skipped and the loop
    // wakes at once for d9 (late by 0.5 T, itself on time again)
    let r = run_with(|k| match k {
        3 => PERIOD_NS * 3 / 2,
        6 => PERIOD_NS * 7 / 2,
        _ => 0,
    }, 0.1);
    assert_eq!(r.overruns, 2);
    assert_eq!(r.skipped_ticks, 2);
    assert_eq!(r.fault, None);
    // tick 4 wakes at d3 + 1.5 T (a measured period of 1.5 T), the tick after
    // tick 6 at d6 + 3.5 T (3.5 T)
    assert!(r.periods_s.iter().any(|p| (p - 3e-3).abs() < 1e-12), "{:?}", r.periods_s);
    assert!(r.periods_s.iter().any(|p| (p - 7e-3).abs() < 1e-12), "{:?}", r.periods_s);
    // two ticks of the 0.1 s run were skipped
    assert_eq!(r.ticks, 51 - 2);
}

#[test]
fn a_run_ends_on_its_scheduled_last_tick_however_late_the_wake_ups_near_the_end() {
    // 0.1 s: ticks 0..=50. Tick 47 works 4.5 T: d48..d50 have passed when it ends, but the
    // last tick is never skipped (d48, d49 are; d50 runs late). Tick 49 of another run wakes
    // 0.9 T late (tick 48 works 1.9 T): the run does not end early on its late wall time.
    let r = run_with(|k| if k == 47 { PERIOD_NS * 9 / 2 } else { 0 }, 0.1);
    assert_eq!((r.ticks + r.skipped_ticks, r.skipped_ticks, r.fault), (51, 2, None));
    let r = run_with(|k| if k == 48 { PERIOD_NS * 19 / 10 } else { 0 }, 0.1);
    assert_eq!((r.ticks, r.skipped_ticks, r.fault), (51, 0, None));
}

#[test]
fn consecutive_overruns_trip_the_supervisor() {
    // every tick takes 1.5 T: each ends after the next deadline (the loop falls
    // behind and skips, but never catches up)
    let r = run_with(|_| PERIOD_NS * 3 / 2, 1.0);
    let f = r.fault.expect("overruns fault");
    assert_eq!(f.cause, FaultCause::Overruns);
    // the default limit is 50 consecutive overruns
    assert!(r.overruns >= 50, "{}", r.overruns);
}

#[test]
fn the_loops_channels_and_tick_fields_come_from_the_core_registry() {
    use pneumri_core::signals;
    // every hardware channel the backends use is a registered signal's channel, with its unit
    for ch in pneumri_rt::hardware::STATE_CHANNELS.iter().chain(pneumri_rt::hardware::COMMAND_CHANNELS) {
        let s = signals::SAMPLE_SIGNALS.iter().chain(signals::LOOP_SIGNALS.iter()).chain(signals::HARDWARE_SIGNALS.iter()).find(|s| s.channel == *ch);
        assert!(s.is_some(), "{ch} is not in the registry");
    }
    assert_eq!(pneumri_rt::log::TICK_FIELDS, signals::LOOP_FIELDS);
    assert_eq!(signals::by_name("encoder_counts").unwrap().channel, "piston/position");
}

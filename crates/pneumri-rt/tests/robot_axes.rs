//! A robot of three axes in one loop (issue 13): three real `VirtualRig`s (one
//! plant per axis) on loopback sockets in threads, the loop in lock-step on the
//! simulated clock, every axis's backend wrapped to record what reached it. A
//! fault of one axis (an encoder glitch injected on axis 1's rig) must put every
//! axis in the safe state in the same tick, the safe state written before any
//! other command.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use pneumri_core::daq::CommandPath;
use pneumri_core::step;
use pneumri_core::{ControllerConfig, Profile, Rig};
use pneumri_rt::hardware::{Commands, Hardware, Readings, Status};
use pneumri_rt::protocol::fault;
use pneumri_rt::runner::AxisOptions;
use pneumri_rt::supervisor::SupervisorState;
use pneumri_rt::virtual_rig::{FaultPlan, VirtualHardware, VirtualRig};
use pneumri_rt::{run, FaultCause, RunOptions};

/// What reached one axis's backend: a write at loop time t (NaN: the safe-state
/// path, `write_safe`), or the error transition with its safe commands.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Event {
    Write(f64, Commands),
    Error(Commands),
}

/// The real virtual-rig backend, recording what the loop sends it.
struct Recording {
    inner: VirtualHardware,
    events: Arc<Mutex<Vec<Event>>>,
}

impl Hardware for Recording {
    fn name(&self) -> &'static str {
        self.inner.name()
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
    fn read(&mut self, t_s: f64, period_s: f64, out: &mut Readings) -> Status {
        self.inner.read(t_s, period_s, out)
    }
    fn write(&mut self, t_s: f64, period_s: f64, cmd: &Commands) -> Status {
        self.events.lock().unwrap().push(Event::Write(t_s, *cmd));
        self.inner.write(t_s, period_s, cmd)
    }
    fn on_error(&mut self, safe: &Commands) {
        self.events.lock().unwrap().push(Event::Error(*safe));
        self.inner.on_error(safe)
    }
}

fn rig() -> Rig {
    let o: Vec<(String, String)> = [
        // no real-time scheduling in a test on a shared machine
        ("hardware.rt_priority", "0"),
        ("hardware.lock_memory", "false"),
        ("hardware.safety.safe_hold_s", "0.2"),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    Rig::builtin("desai2011", &o).unwrap().unwrap()
}

fn commands(rig: &Rig, p1: f64, p2: f64) -> Commands {
    let a = step::actuate_pressures(&CommandPath::from_rig(rig), p1, p2);
    Commands { valve_pa: a.valve_pa, valve_volts: a.valve_volts }
}

#[test]
fn a_fault_of_one_axis_puts_every_axis_in_the_safe_state_together() {
    let rig = rig();
    let cfg = ControllerConfig::builtin("smc1").unwrap().unwrap();
    // every axis steps to 20 mm; axis 1's encoder jumps 25 mm at t = 0.3 s of its plant
    let profile = Profile { name: "step".into(), initial_m: 0.0, steps: vec![(0.05, 0.020)], end_s: 1.0 };
    let stop = Arc::new(AtomicBool::new(false));
    let mut servers = Vec::new();
    let mut backends = Vec::new();
    let mut logs = Vec::new();
    for axis in 0..3 {
        let mut server = VirtualRig::bind(&rig, "127.0.0.1:0").unwrap();
        server.set_lockstep(true);
        if axis == 1 {
            server.plan_fault(FaultPlan { code: fault::ENCODER_GLITCH, param: f64::NAN, at_s: 0.3 });
        }
        let address = server.local_addr().to_string();
        let stop_server = stop.clone();
        servers.push(std::thread::spawn(move || server.serve(&stop_server)));
        let events = Arc::new(Mutex::new(Vec::new()));
        logs.push(events.clone());
        let inner = VirtualHardware::new(&address, rig.encoder.counter_bits, Duration::from_secs(2), Duration::from_secs(2));
        backends.push(Box::new(Recording { inner, events }) as Box<dyn Hardware>);
    }
    let mut backends = backends.into_iter();
    let mut opts = RunOptions::new(rig.clone(), cfg.clone(), profile);
    opts.hardware = backends.next();
    opts.lockstep = true;
    for hw in backends {
        let mut a = AxisOptions::new(rig.clone(), cfg.clone());
        a.hardware = Some(hw);
        opts.extra_axes.push(a);
    }
    let report = run(opts);
    stop.store(true, Ordering::Relaxed);
    for s in servers {
        s.join().unwrap().unwrap();
    }
    let report = report.unwrap();

    let f = report.fault.expect("the glitch trips the supervisor");
    assert_eq!(f.cause, FaultCause::EncoderJump);
    assert_eq!(report.fault_axis, Some(1), "the fault is axis 1's");
    assert!(report.fault_message.as_deref().unwrap().starts_with("axis 1: encoder_jump"), "{:?}", report.fault_message);
    assert!((f.t_s - 0.3).abs() < 0.01, "tripped at {} s", f.t_s);
    // the run ends when every axis has vented (safe_hold_s = 0.2 s after the fault)
    assert_eq!(report.axis_supervisor, vec![SupervisorState::Vented; 3]);
    let [h1, h2] = rig.balanced_pressures_pa();
    let (hold, vent) = (commands(&rig, h1, h2), commands(&rig, 0.0, 0.0));
    let mut controlled_writes = Vec::new();
    for (axis, events) in logs.iter().enumerate() {
        let events = events.lock().unwrap().clone();
        // the controller's writes all come before the fault's tick ...
        let first_safe = events.iter().position(|e| !matches!(e, Event::Write(t, _) if t.is_finite())).unwrap();
        assert!(events[..first_safe].iter().all(|e| matches!(e, Event::Write(t, _) if *t < f.t_s - 1e-9)), "axis {axis}");
        // ... then the error transition with the hold pressures comes first ...
        assert_eq!(events[first_safe], Event::Error(hold), "axis {axis}: the safe state first");
        // ... and from then on only the safe state: hold, then vented
        let rest: Vec<Commands> = events[first_safe + 1..]
            .iter()
            .map(|e| match e {
                Event::Write(t, c) => {
                    assert!(t.is_nan(), "axis {axis}: a controller write after the fault");
                    *c
                }
                Event::Error(_) => panic!("axis {axis}: a second error transition"),
            })
            .collect();
        assert!(rest.iter().all(|c| *c == hold || *c == vent), "axis {axis}");
        assert_eq!(rest.last(), Some(&vent), "axis {axis} ends vented");
        controlled_writes.push(first_safe);
    }
    // every axis was stopped in the same tick: each had the same number of controller writes
    assert!(controlled_writes.iter().all(|n| *n == controlled_writes[0] && *n > 100), "{controlled_writes:?}");
    // the healthy axes had been moving towards 20 mm: the loop drove all three
    for axis in [0, 2] {
        let x = &report.axis_positions_m[axis];
        assert!(*x.last().unwrap() > 0.005, "axis {axis} at {} mm", x.last().unwrap() * 1e3);
    }
}

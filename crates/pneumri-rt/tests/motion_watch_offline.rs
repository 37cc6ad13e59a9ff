//! The motion watch (frozen encoder / stuck valve) run offline over simulated
//! fig6 traces, tick by tick: no false trip for any built-in controller on the
//! nominal rig, on the distributed-line rig (whose chamber pressures are not
//! the watch's eq. 5 model), on desai2011-stress and on random rigs the watch and the controller do
//! not know (mass, line delay with the line pole scaled 1/delay, friction, each
//! × U(0.6, 1.4)), and none of the whole supervisor's checks either; and, in a
//! closed loop with the fault injected, a frozen encoder and a stuck valve trip
//! within 0.5 s with their named cause.

use pneumri_core::sim::simulate_batch_known;
use pneumri_core::{ControllerConfig, Profile, Rig, Sample};
use pneumri_rt::config::{RtSettings, SafetySettings};
use pneumri_rt::supervisor::{FaultRecord, Supervisor, TickInput};
use pneumri_rt::{Readings, Status};
use pneumri_rt::motion_watch::{MotionFault, MotionWatch, ValveOutletModel};
use pneumri_core::daq::CommandPath;
use pneumri_core::{Measurement, Plant};

/// Every built-in controller (smc1, smc2, smc3, pid, and any added later, e.g. `precision`).
fn controllers() -> Vec<&'static str> {
    pneumri_core::controller::BUILTIN_CONTROLLERS.iter().map(|(n, _)| *n).collect()
}

fn rig(over: &[(&str, String)]) -> Rig {
    let o: Vec<(String, String)> = over.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    Rig::builtin("desai2011", &o).unwrap().unwrap()
}

/// A small deterministic generator (xorshift64*), so the random rigs are the same every run.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * x
    }
}

fn plants() -> Vec<(String, Rig)> {
    let nominal = rig(&[]);
    let mut out = vec![("nominal".to_string(), nominal.clone()), ("distributed line".to_string(), rig(&[("line.model", "\"distributed\"".into())]))];
    // the harder plant (LuGre, breakaway spread, valve dead band and hysteresis, pressure noise), unknown to the watch
    out.push(("desai2011-stress".to_string(), Rig::builtin("desai2011-stress", &[]).unwrap().unwrap()));
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    for k in 0..20 {
        let (m, d, f) = (rng.uniform(0.6, 1.4), rng.uniform(0.6, 1.4), rng.uniform(0.6, 1.4));
        let fr = &nominal.friction;
        let r = rig(&[
            ("piston.mass_kg", (nominal.piston.mass_kg * m).to_string()),
            ("line.delay_s", (nominal.line.delay_s * d).to_string()),
            ("line.pole_rad_s", (nominal.line.pole_rad_s / d).to_string()),
            ("friction.coulomb_n", (fr.coulomb_n * f).to_string()),
            ("friction.stribeck_n", (fr.stribeck_n * f).to_string()),
            ("friction.viscous_n_s_per_m", (fr.viscous_n_s_per_m * f).to_string()),
        ]);
        out.push((format!("random {k} (mass x{m:.2}, delay x{d:.2}, friction x{f:.2})"), r));
    }
    out
}

/// Feeds `samples` to a watch built from the rig the supervisor knows;
/// `frozen_from_s`: the encoder keeps its count from then on.
/// Returns the first fault (time, fault) and the longest demand without a
/// count change as a fraction of the window.
fn replay(known: &Rig, samples: &[Sample], frozen_from_s: f64) -> (Option<(f64, MotionFault)>, f64) {
    let period = 1.0 / known.control.rate_hz;
    let mut w = MotionWatch::new(known, &SafetySettings::default(), period);
    let count_m = known.encoder.count_m;
    let mut frozen: Option<(i64, f64)> = None;
    let mut worst: f64 = 0.0;
    let (mut demand_since, mut last) = (f64::NAN, None);
    for s in samples {
        let (mut counts, mut x) = ((s.position_m / count_m).round() as i64, s.position_m);
        if s.t_s >= frozen_from_s {
            let f = *frozen.get_or_insert((counts, x));
            (counts, x) = f;
        }
        if let Some(f) = w.observe(s.t_s, counts, x, f64::NAN, [f64::NAN; 2]) {
            return (Some((s.t_s, f)), 1.0);
        }
        // the margin: how long the demand has gone without a count change
        let demanding = w.modelled_force().abs() > w.force_threshold();
        if last != Some(counts) || !demanding {
            demand_since = if demanding { s.t_s } else { f64::NAN };
        }
        if demanding && demand_since.is_nan() {
            demand_since = s.t_s;
        }
        last = Some(counts);
        if demand_since.is_finite() {
            worst = worst.max((s.t_s - demand_since) / w.limits.window_s);
        }
        w.commanded(s.t_s, [s.valve1_command_pa, s.valve2_command_pa]);
    }
    (None, worst)
}

/// The whole supervisor (every check, the motion watch included) fed with the
/// samples as the loop would, tick by tick.
fn replay_supervisor(known: &Rig, samples: &[Sample]) -> Option<FaultRecord> {
    let settings = RtSettings::from_rig(known).unwrap();
    let mut sup = Supervisor::new(settings.safety.clone(), known.encoder.count_m).watching(known, settings.period_s);
    sup.start(0.0).unwrap();
    for (k, s) in samples.iter().enumerate() {
        let readings = Readings { counts: (s.position_m / known.encoder.count_m).round() as i64, force_volts: 0.0, ..Readings::default() };
        let mut i = TickInput {
            t_s: s.t_s,
            tick: k as u64,
            status: Status::Ok,
            readings: &readings,
            position_m: s.position_m,
            setpoint_m: s.setpoint_m,
            velocity_m_s: f64::NAN,
            command_pa: 0.0,
            consecutive_overruns: 0,
            force_range_v: (known.daq.ai_min_v, known.daq.ai_max_v),
            period_s: settings.period_s,
            external_force_n: f64::NAN,
        };
        if let Some(f) = sup.check_reading(&i) {
            return Some(f);
        }
        i.command_pa = s.command_pa;
        i.velocity_m_s = s.velocity_m_s;
        if let Some(f) = sup.check_command(&i) {
            return Some(f);
        }
        sup.commanded(s.t_s, [s.valve1_command_pa, s.valve2_command_pa]);
    }
    None
}

#[test]
fn no_false_trip_on_fig6() {
    let known = rig(&[]);
    let profile = Profile::fig6();
    let plants = plants();
    let rigs: Vec<Rig> = plants.iter().map(|(_, r)| r.clone()).collect();
    let mut worst_all: f64 = 0.0;
    for name in controllers() {
        let cfg = ControllerConfig::builtin(name).unwrap().unwrap();
        let runs = simulate_batch_known(&rigs, &known, &cfg, &profile, true);
        for ((label, _), run) in plants.iter().zip(runs) {
            let run = run.unwrap();
            let (fault, worst) = replay(&known, &run.samples, f64::INFINITY);
            assert!(fault.is_none(), "{name} on the {label} rig: false trip {fault:?}");
            let fault = replay_supervisor(&known, &run.samples);
            assert!(fault.is_none(), "{name} on the {label} rig: the supervisor tripped: {}", fault.unwrap().message());
            worst_all = worst_all.max(worst);
        }
    }
    // the longest standstill under demand stays well inside the window
    eprintln!("longest demand without a count change: {:.0} % of the window", worst_all * 100.0);
    assert!(worst_all < 0.8, "{worst_all}");
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Injected {
    EncoderFrozen,
    ValveStuck,
}

/// A closed loop (the simulator's tick: sample, control, command, then the
/// plant's substeps) with a fault from `at_s`, the watch beside it as the loop
/// runs it; the valves' monitors are a valve model driven by what the valves
/// really got (`with_valve_readings`). Returns (time, fault) of the first trip
/// and the true travel at the fault [m].
fn closed_loop(name: &str, fault: Injected, at_s: f64, with_valve_readings: bool, profile: &Profile) -> Option<(f64, MotionFault, f64)> {
    closed_loop_with(name, fault, at_s, with_valve_readings, profile, &SafetySettings::default())
}

fn closed_loop_with(name: &str, fault: Injected, at_s: f64, with_valve_readings: bool, profile: &Profile, settings: &SafetySettings) -> Option<(f64, MotionFault, f64)> {
    let r = rig(&[]);
    let plant = Plant::new(&r).unwrap();
    let mut state = plant.initial_state();
    let mut c = ControllerConfig::builtin(name).unwrap().unwrap().build(&r);
    c.reset();
    let path = CommandPath::from_rig(&r);
    let mut w = MotionWatch::new(&r, settings, plant.period_s);
    let mut monitors = ValveOutletModel::new(&r, r.balanced_pressures_pa(), 0.0);
    let mut frozen = None;
    let ticks = (profile.end_s / plant.period_s) as usize;
    for k in 0..ticks {
        let t = k as f64 * plant.period_s;
        let mut counts = plant.encoder_counts(&state);
        if fault == Injected::EncoderFrozen && t >= at_s {
            counts = *frozen.get_or_insert(counts);
        }
        let x = counts as f64 * plant.count_m;
        monitors.advance_to(t);
        let valves = if with_valve_readings { monitors.outlet() } else { [f64::NAN; 2] };
        if let Some(f) = w.observe(t, counts, x, f64::NAN, valves) {
            return Some((t, f, state.piston.x_m));
        }
        let u = c.update(&Measurement { t_s: t, setpoint_m: profile.setpoint_at(t), position_m: x, external_force_n: f64::NAN });
        let p1 = path.realise(plant.nominal_pa + u).2;
        let p2 = path.realise(plant.nominal_pa - u).2;
        w.commanded(t, [p1, p2]);
        if !(fault == Injected::ValveStuck && t >= at_s) {
            plant.set_commands(&mut state, p1, p2).expect("one command per tick fits the line queue");
            monitors.set(t, [p1, p2]);
        }
        for _ in 0..plant.substeps {
            plant.step(&mut state);
        }
    }
    None
}

#[test]
fn frozen_encoder_and_stuck_valve_trip_within_half_a_second_with_their_cause() {
    // step 0 -> 10 mm at 0.5 s; faults during the move (0.55 s: within 0.5 s of the fault) and at rest
    // (0.3 s: within 0.5 s of the step)
    let profile = Profile::single_step(0.0, 0.010, 0.5, 2.0);
    for name in controllers() {
        for (fault, at_s, from_s) in [(Injected::EncoderFrozen, 0.55, 0.55), (Injected::EncoderFrozen, 0.3, 0.5), (Injected::ValveStuck, 0.55, 0.55), (Injected::ValveStuck, 0.3, 0.5)] {
            for valves in [true, false] {
                if fault == Injected::ValveStuck && at_s > 0.5 && !valves {
                    // a valve stuck mid-move without its pressure reading shows only once the slider
                    // stops against the demand (it may first coast to an end stop): not claimed
                    continue;
                }
                let what = format!("{name}, {fault:?} at {at_s} s, valve readings {valves}");
                let (t, f, _) = closed_loop(name, fault, at_s, valves, &profile).unwrap_or_else(|| panic!("{what}: not detected"));
                assert!(t >= at_s && t - from_s <= 0.5, "{what}: detected at {t:.3} s");
                match (fault, valves, f) {
                    (_, false, MotionFault::NoMotion { .. }) => {}
                    (Injected::EncoderFrozen, true, MotionFault::EncoderFrozen { .. }) => {}
                    (Injected::ValveStuck, true, MotionFault::ValveStuck { .. }) => {}
                    _ => panic!("{what}: wrong cause {f:?}"),
                }
                eprintln!("{what}: {:.0} ms after {from_s} s: {f:?}", (t - from_s) * 1e3);
            }
        }
    }
}

#[test]
fn without_the_valve_check_the_valves_real_force_still_names_the_cause() {
    // valve tolerance out of reach: only the no-motion demand trips, and the force the
    // measured valve outlets make through the lines decides between the two causes
    let settings = SafetySettings { valve_tolerance_pa: 1e9, ..SafetySettings::default() };
    let profile = Profile::single_step(0.0, 0.010, 0.5, 2.0);
    for name in controllers() {
        let (_, f, _) = closed_loop_with(name, Injected::ValveStuck, 0.3, true, &profile, &settings).expect("detected");
        assert!(matches!(f, MotionFault::ValveStuck { index: 0, .. }), "{name}: {f:?}");
        let (_, f, _) = closed_loop_with(name, Injected::EncoderFrozen, 0.3, true, &profile, &settings).expect("detected");
        assert!(matches!(f, MotionFault::EncoderFrozen { .. }), "{name}: {f:?}");
    }
}

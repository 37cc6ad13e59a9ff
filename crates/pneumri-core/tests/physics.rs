//! Physics of the plant against closed forms and first principles.

use pneumri_core::controller::{Controller, Measurement};
use pneumri_core::plant::{piston_step, Plant, PistonState};
use pneumri_core::sim::{step_response, Component};
use pneumri_core::{simulate, ControllerConfig, Profile, Rig};

fn rig(overrides: &[(&str, &str)]) -> Rig {
    let o: Vec<(String, String)> = overrides.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    Rig::builtin("desai2011", &o).unwrap().unwrap()
}

#[test]
fn valve_step_matches_eq1_closed_form() {
    let (t, y) = step_response(&rig(&[]), Component::Valve, 0.2, 1e-4).unwrap();
    for (ti, yi) in t.iter().zip(&y) {
        let expect = 1.0 - 0.2 * (-50.0 * *ti).exp();
        assert!((yi - expect).abs() < 1e-12, "t={ti}: {yi} vs {expect}");
    }
}

#[test]
fn line_step_matches_eq5_closed_form() {
    let (t, y) = step_response(&rig(&[]), Component::Line, 0.3, 1e-4).unwrap();
    let tau = 0.0265;
    for (ti, yi) in t.iter().zip(&y) {
        let expect = if *ti < tau - 1e-12 { 0.0 } else { 1.0 - 0.75 * (-32.0 * (*ti - tau)).exp() };
        assert!((yi - expect).abs() < 1e-9, "t={ti}: {yi} vs {expect}");
    }
}

#[test]
fn delay_is_exact_for_a_delay_that_is_not_a_multiple_of_the_sample() {
    let (t, y) = step_response(&rig(&[("line.delay_s", "0.02653")]), Component::Line, 0.1, 1e-4).unwrap();
    for (ti, yi) in t.iter().zip(&y) {
        let expect = if *ti < 0.02653 { 0.0 } else { 1.0 - 0.75 * (-32.0 * (*ti - 0.02653)).exp() };
        assert!((yi - expect).abs() < 1e-9, "t={ti}");
    }
}

fn frictionless() -> Vec<(&'static str, &'static str)> {
    vec![
        ("friction.coulomb_n", "0.0"),
        ("friction.stribeck_n", "0.0"),
        ("friction.viscous_n_s_per_m", "0.0"),
    ]
}

#[test]
fn without_friction_the_piston_is_a_double_integrator_with_the_area_force() {
    // Constant commands P1 = Pn + u, P2 = Pn − u; after the pressures settle the
    // acceleration is ((A1 + A2) u + Pn Ar) / M (eq. 7 with F_L = 0, F_f = 0).
    let mut o = frictionless();
    o.push(("piston.initial_position_m", "0.05"));
    let r = rig(&o);
    let plant = Plant::new(&r).unwrap();
    let mut s = plant.initial_state();
    let u = 1000.0;
    plant.set_commands(&mut s, plant.nominal_pa + u, plant.nominal_pa - u).unwrap();
    // let the valve and line settle (time constants 20 and 31 ms: e^(−32 t) < 1e-13 after 1 s)
    // while holding the piston
    for _ in 0..10_000 {
        plant.step(&mut s);
        s.piston = PistonState { x_m: 0.05, v_m_s: 0.0, friction_n: 0.0 };
    }
    let (a1, a2, m) = (r.cylinder.cap_area_m2, r.cylinder.rod_side_area_m2, r.piston.mass_kg);
    let accel = ((a1 + a2) * u + plant.nominal_pa * (a1 - a2)) / m;
    let n = 1000; // 0.1 s
    for _ in 0..n {
        plant.step(&mut s);
    }
    let t = n as f64 * plant.dt_s;
    assert!((s.piston.v_m_s - accel * t).abs() < 1e-6 * accel * t + 1e-9, "{} vs {}", s.piston.v_m_s, accel * t);
    assert!((s.piston.x_m - (0.05 + 0.5 * accel * t * t)).abs() < 1e-9, "{} vs {}", s.piston.x_m, 0.05 + 0.5 * accel * t * t);
}

#[test]
fn the_run_starts_at_rest_in_equilibrium() {
    // balanced pressures: P1 A1 − P2 A2 = 0, so nothing moves until a controller asks
    let r = rig(&[("piston.initial_position_m", "0.0762")]);
    let plant = Plant::new(&r).unwrap();
    let mut s = plant.initial_state();
    assert!(plant.applied_force(&s).abs() < 1e-9);
    for _ in 0..10_000 {
        plant.step(&mut s);
    }
    assert_eq!(s.piston.x_m, 0.0762);
}

#[test]
fn piston_sticks_below_static_friction_and_breaks_away_above() {
    let r = rig(&[("piston.initial_position_m", "0.0254")]); // position factor 1.0 → static 1.6 N
    let plant = Plant::new(&r).unwrap();
    for (force, moves) in [(1.55, false), (-1.55, false), (1.65, true), (-1.65, true)] {
        let mut s = PistonState { x_m: 0.0254, v_m_s: 0.0, friction_n: 0.0 };
        for _ in 0..1000 {
            piston_step(&plant, &mut s, force, plant.dt_s);
        }
        assert_eq!(s.x_m != 0.0254, moves, "force {force}: x = {}", s.x_m);
        if moves {
            assert!(s.v_m_s * force > 0.0, "moves along the force");
        } else {
            assert_eq!(s.friction_n, -force, "friction holds the applied force");
        }
    }
    // at 101.6 mm the factor is 1.5: 2.3 N is held, 2.5 N breaks away
    let mut s = PistonState { x_m: 0.1016, v_m_s: 0.0, friction_n: 0.0 };
    for _ in 0..1000 {
        piston_step(&plant, &mut s, 2.3, plant.dt_s);
    }
    assert_eq!(s.x_m, 0.1016);
    for _ in 0..1000 {
        piston_step(&plant, &mut s, 2.5, plant.dt_s);
    }
    assert!(s.x_m > 0.1016);
}

#[test]
fn friction_never_adds_energy() {
    let r = rig(&[]);
    let plant = Plant::new(&r).unwrap();
    for v0 in [0.5, -0.3, 0.05, -0.01, 0.001] {
        let mut s = PistonState { x_m: 0.07, v_m_s: v0, friction_n: 0.0 };
        let mut energy = 0.5 * r.piston.mass_kg * v0 * v0;
        for _ in 0..50_000 {
            piston_step(&plant, &mut s, 0.0, plant.dt_s);
            let e = 0.5 * r.piston.mass_kg * s.v_m_s * s.v_m_s;
            assert!(e <= energy, "energy rose from {energy} to {e}");
            assert!(s.v_m_s * v0 >= 0.0, "friction reversed the motion");
            energy = e;
        }
        assert_eq!(s.v_m_s, 0.0, "comes to rest");
    }
}

#[test]
fn coasting_distance_matches_the_friction_law() {
    // With only Coulomb friction the stopping distance is M v0² / (2 Fc · factor).
    let r = rig(&[("friction.stribeck_n", "0.0"), ("friction.viscous_n_s_per_m", "0.0"), ("friction.position_m", "[0.0]"), ("friction.scale", "[1.0]")]);
    let plant = Plant::new(&r).unwrap();
    let v0 = 0.2;
    let mut s = PistonState { x_m: 0.02, v_m_s: v0, friction_n: 0.0 };
    while s.v_m_s != 0.0 {
        piston_step(&plant, &mut s, 0.0, plant.dt_s);
    }
    let expect = r.piston.mass_kg * v0 * v0 / (2.0 * 1.1);
    assert!(((s.x_m - 0.02) - expect).abs() < 1e-4 * expect + 1e-7, "{} vs {expect}", s.x_m - 0.02);
}

#[test]
fn end_stops_hold_the_piston_in_the_stroke() {
    let r = rig(&frictionless());
    let plant = Plant::new(&r).unwrap();
    let mut s = PistonState { x_m: 0.15, v_m_s: 0.5, friction_n: 0.0 };
    for _ in 0..10_000 {
        piston_step(&plant, &mut s, 5.0, plant.dt_s);
    }
    assert_eq!(s.x_m, r.cylinder.stroke_m);
    let mut s = PistonState { x_m: 0.001, v_m_s: -0.5, friction_n: 0.0 };
    for _ in 0..10_000 {
        piston_step(&plant, &mut s, -5.0, plant.dt_s);
    }
    assert_eq!(s.x_m, 0.0);
}

#[test]
fn encoder_quantizes_to_counts() {
    let r = rig(&[("piston.initial_position_m", "0.0254")]);
    let plant = Plant::new(&r).unwrap();
    let s = plant.initial_state();
    // 25.4 mm = 1 in = 2000 counts of the LIN-500 ×4; floor may give 1999 by round-off
    let c = plant.encoder_counts(&s);
    assert!(c == 2000 || c == 1999, "{c}");
}

#[test]
fn same_inputs_give_bit_identical_traces() {
    let r = rig(&[]);
    let cfg = ControllerConfig::builtin("smc1").unwrap().unwrap();
    let run = || {
        let mut c = cfg.build(&r);
        simulate(&r, c.as_mut(), &Profile::fig6(), None).unwrap()
    };
    let (a, b) = (run(), run());
    assert_eq!(a.samples.len(), b.samples.len());
    for (x, y) in a.samples.iter().zip(&b.samples) {
        for (u, v) in x.values().iter().zip(y.values()) {
            assert_eq!(u.to_bits(), v.to_bits());
        }
    }
}

#[test]
fn batch_equals_single_runs() {
    let cfg = ControllerConfig::builtin("smc2").unwrap().unwrap();
    let rigs: Vec<Rig> = ["0.5", "0.675", "0.9"].iter().map(|m| rig(&[("piston.mass_kg", m)])).collect();
    let cases: Vec<_> = rigs.iter().map(|r| (r.clone(), cfg)).collect();
    let batch = pneumri_core::simulate_batch(&cases, &Profile::fig6(), true);
    for (r, b) in rigs.iter().zip(batch) {
        let mut c = cfg.build(r);
        let single = simulate(r, c.as_mut(), &Profile::fig6(), None).unwrap();
        assert_eq!(single.metrics, b.unwrap().metrics);
    }
}

#[test]
fn each_law_pushes_towards_the_target() {
    // Below the target every controller must command u > u0-compensated zero,
    // i.e. a force towards +x; above it, towards −x (the convention check of
    // docs/conventions.md).
    let r = rig(&[]);
    let bias = r.rod_bias_force_n() / r.control_area_m2();
    for name in ["smc1", "smc2", "smc3", "pid"] {
        let cfg = ControllerConfig::builtin(name).unwrap().unwrap();
        for (x, xd, sign) in [(0.02, 0.03, 1.0), (0.04, 0.03, -1.0)] {
            let mut c: Box<dyn Controller> = cfg.build(&r);
            let m = Measurement { t_s: 0.0, setpoint_m: xd, position_m: x, external_force_n: f64::NAN };
            let u = c.update(&m);
            let force = r.control_area_m2() * (u + bias);
            assert!(force * sign > 0.0, "{name}: x={x} xd={xd} force {force}");
        }
    }
}

#[test]
fn a_command_reaches_the_chamber_after_the_line_delay_and_follows_eqs_1_and_5() {
    let r = rig(&[]);
    let plant = Plant::new(&r).unwrap();
    let mut s = plant.initial_state();
    let pn = plant.nominal_pa;
    let t_cmd = 0.1;
    let n_cmd = (t_cmd / plant.dt_s).round() as u64;
    while s.substep < n_cmd {
        plant.step(&mut s);
    }
    // the run starts with the chambers holding the balanced pressures
    let [b1, b2] = plant.balanced_pressures();
    assert_eq!(plant.chamber_pressures(&s), (b1, b2));
    plant.set_commands(&mut s, pn + 10_000.0, pn - 10_000.0).unwrap();
    // unit-step response of eq. (1) then eq. (5) by partial fractions, delayed by τ
    let h = |x: f64| (0.8 * x + 50.0) * (0.25 * x + 32.0);
    let (a, b, c) = (h(0.0) / 1600.0, h(-50.0) / (-50.0 * -18.0), h(-32.0) / (-32.0 * 18.0));
    for _ in 0..3000 {
        plant.step(&mut s);
        let tau = s.t_s - t_cmd - 0.0265;
        if tau.abs() < 1e-9 {
            continue; // the jump itself: either side is right
        }
        let (p1, p2) = plant.chamber_pressures(&s);
        let expect = if tau < 0.0 { 0.0 } else { a + b * (-50.0 * tau).exp() + c * (-32.0 * tau).exp() };
        assert!((p1 - b1 - (pn + 10_000.0 - b1) * expect).abs() < 1e-6, "t = {}: {}", s.t_s, p1 - b1);
        assert!((p2 - b2 - (pn - 10_000.0 - b2) * expect).abs() < 1e-6);
    }
}

//! The `precision` controller (issue 11) on the Fig. 6 protocol: the nominal
//! rig, thirty random rigs at ±40 % with the controller built for the nominal
//! one, and the distributed line. One encoder count is 12.7 µm.

use pneumri_core::controller::LagModel;
use pneumri_core::plant::Plant;
use pneumri_core::sim::simulate_batch_known;
use pneumri_core::sim::RunResult;
use pneumri_core::{simulate, ControllerConfig, Profile, Rig};

const COUNT_M: f64 = 12.7e-6;

fn rig(overrides: &[(&str, String)]) -> Rig {
    let o: Vec<(String, String)> = overrides.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    Rig::builtin("desai2011", &o).unwrap().unwrap()
}

fn precision() -> ControllerConfig {
    ControllerConfig::builtin("precision").unwrap().unwrap()
}

fn run(r: &Rig) -> RunResult {
    let mut c = precision().build(&rig(&[]));
    simulate(r, c.as_mut(), &Profile::fig6(), None).unwrap()
}

fn describe(r: &RunResult) -> String {
    r.metrics
        .steps
        .iter()
        .map(|s| {
            format!(
                "[{:.1} um, p2p {:.2} mm, fine {:?}, rest {}]",
                s.final_error_m * 1e6,
                s.p2p_oscillation_m * 1e3,
                s.settling_time_fine_s,
                s.settled
            )
        })
        .collect::<Vec<_>>()
        .join(" ")
}

#[test]
fn precision_nominal_rig_ends_every_step_within_one_count() {
    let r = run(&rig(&[]));
    eprintln!("nominal: {}", describe(&r));
    for (i, s) in r.metrics.steps.iter().enumerate() {
        assert!(s.final_error_m <= COUNT_M * 1.001, "step {i}: {}", describe(&r));
        assert!(s.settled, "step {i} not at rest: {}", describe(&r));
        assert!(s.settling_time_fine_s.is_some_and(|t| t <= 2.0), "step {i} not in ±0.1 mm within 2 s: {}", describe(&r));
        assert!(s.p2p_oscillation_m <= 1.5e-3, "step {i}: {}", describe(&r));
    }
}

#[test]
fn the_discrete_valve_line_model_has_the_step_response_of_eqs_1_and_5_and_stable_zeros() {
    // unit step of (0.8 s + 50)/(s + 50) · (0.25 s + 32)/(s + 32) by partial
    // fractions (as in tests/physics.rs), sampled at 2 ms
    let r = rig(&[]);
    let lags = LagModel::new(&pneumri_core::controller::PlantKnowledge::from_rig(&r).cascade, 0.002);
    let h = |x: f64| (0.8 * x + 50.0) * (0.25 * x + 32.0);
    let (b, c) = (h(-50.0) / (-50.0 * -18.0), h(-32.0) / (-32.0 * 18.0));
    let (mut u, mut y) = ([0.0f64; 3], [0.0f64; 3]);
    for k in 0..200 {
        u = [1.0, u[0], u[1]];
        let yk = lags.n[0] * u[0] + lags.n[1] * u[1] + lags.n[2] * u[2] - lags.d[0] * y[0] - lags.d[1] * y[1];
        y = [yk, y[0], y[1]];
        let t = k as f64 * 0.002;
        let expect = 1.0 + b * (-50.0 * t).exp() + c * (-32.0 * t).exp();
        assert!((yk - expect).abs() < 1e-12, "sample {k}: {yk} vs {expect}");
    }
    // the inverse used by the controller is stable: both zeros inside the unit circle
    for (re, im) in lags.zeros() {
        assert!(re.hypot(im) < 1.0, "zero at {re} + {im}i");
    }
}

#[test]
fn a_force_pulse_reaches_the_chamber_one_line_delay_later_as_commanded() {
    // Through the real plant (foptd line, DAQ quantisation), with a delay of a
    // whole number of samples, the held piston's chamber force follows the
    // controller's pulse shape: flat at the pulse force one delay later.
    let r = rig(&[("line.delay_s", "0.026".to_string()), ("piston.initial_position_m", "0.05".to_string())]);
    let plant = Plant::new(&r).unwrap();
    let lags = LagModel::new(&pneumri_core::controller::PlantKnowledge::from_rig(&r).cascade, plant.period_s);
    let area = r.control_area_m2();
    let bias = r.rod_bias_force_n() / area;
    let mut s = plant.initial_state();
    let (mut u, mut y) = ([-bias; 2], [-bias; 2]);
    let force = |k: usize| if (10..20).contains(&k) { 2.0 } else { 0.0 };
    let mut realised = vec![];
    for k in 0..60 {
        let (p1, p2) = plant.chamber_pressures(&s);
        realised.push(p1 * r.cylinder.cap_area_m2 - p2 * r.cylinder.rod_side_area_m2);
        let target = force(k) / area - bias;
        let uk = (target + lags.d[0] * y[0] + lags.d[1] * y[1] - lags.n[1] * u[0] - lags.n[2] * u[1]) / lags.n[0];
        u = [uk, u[0]];
        y = [target, y[0]];
        let (_, _, c1) = plant.command_path.realise(plant.nominal_pa + uk);
        let (_, _, c2) = plant.command_path.realise(plant.nominal_pa - uk);
        plant.set_commands(&mut s, c1, c2).unwrap();
        for _ in 0..plant.substeps {
            plant.step(&mut s);
            s.piston.x_m = 0.05;
            s.piston.v_m_s = 0.0;
        }
    }
    // 26 ms = 13 samples of delay (the sample at 13 T already sees the command
    // sent at 0); the DAQ's 14-bit steps (about 14 mN) bound the error
    for k in 0..60 - 13 {
        let f = realised[k + 13];
        assert!((f - force(k)).abs() < 0.03, "sample {k}: {f} N, wanted {} N", force(k));
    }
}

/// xorshift64*: a few lines instead of a dependency; uniform in [0, 1).
struct Uniform(u64);
impl Uniform {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// The issue's random rig: mass, line delay (with the line pole scaled as
/// 1/delay), Coulomb, Stribeck and viscous friction each × U(1 − s, 1 + s),
/// each friction-map point × U(0.8, 1.2).
fn random_rig(u: &mut Uniform, spread: f64) -> Rig {
    let n = rig(&[]);
    let mut f = || u.between(1.0 - spread, 1.0 + spread);
    let (mass, delay, coulomb, stribeck, viscous) = (f(), f(), f(), f(), f());
    let scale: Vec<String> = n.friction.scale.iter().map(|s| format!("{}", s * u.between(0.8, 1.2))).collect();
    rig(&[
        ("piston.mass_kg", format!("{}", n.piston.mass_kg * mass)),
        ("line.delay_s", format!("{}", n.line.delay_s * delay)),
        ("line.pole_rad_s", format!("{}", n.line.pole_rad_s / delay)),
        ("friction.coulomb_n", format!("{}", n.friction.coulomb_n * coulomb)),
        ("friction.stribeck_n", format!("{}", n.friction.stribeck_n * stribeck)),
        ("friction.viscous_n_s_per_m", format!("{}", n.friction.viscous_n_s_per_m * viscous)),
        ("friction.scale", format!("[{}]", scale.join(", "))),
    ])
}

#[test]
fn precision_on_thirty_random_rigs_built_for_the_nominal_one_meets_issue_11() {
    // seed 2026: the design was iterated on seeds 11, 1001 and 1002
    // (docs/controllers.md); these rigs were not looked at while designing
    let mut u = Uniform(2026);
    let plants: Vec<Rig> = (0..30).map(|_| random_rig(&mut u, 0.4)).collect();
    let results = simulate_batch_known(&plants, &rig(&[]), &precision(), &Profile::fig6(), false);
    let (mut within_two_counts, mut p2p_within_3_mm) = (0, 0);
    for (i, r) in results.iter().enumerate() {
        let r = r.as_ref().unwrap();
        let worst = r.metrics.steps.iter().map(|s| s.final_error_m).fold(0.0, f64::max);
        let p2p = r.metrics.steps.iter().map(|s| s.p2p_oscillation_m).fold(0.0, f64::max);
        within_two_counts += (worst <= 2.0 * COUNT_M * 1.001) as usize;
        p2p_within_3_mm += (p2p <= 3e-3) as usize;
        // every rig: within 50 um, every step at rest, p2p <= 5 mm
        assert!(worst <= 50e-6, "rig {i}: {}", describe(r));
        assert!(r.metrics.steps.iter().all(|s| s.settled), "rig {i} not at rest: {}", describe(r));
        assert!(p2p <= 5e-3, "rig {i}: {}", describe(r));
        if worst > 2.0 * COUNT_M * 1.001 || p2p > 3e-3 {
            eprintln!("rig {i}: {}", describe(r));
        }
    }
    assert!(within_two_counts >= 27, "{within_two_counts} of 30 rigs within 2 counts");
    assert!(p2p_within_3_mm >= 27, "p2p <= 3 mm on {p2p_within_3_mm} of 30 rigs");
}

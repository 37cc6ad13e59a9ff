//! The `precision` controller (issue 11) on the Fig. 6 protocol: the nominal
//! rig, thirty random rigs at ±40 % with the controller built for the nominal
//! one, and the distributed line. One encoder count is 12.7 µm.

use pneumri_core::controller::LagModel;
use pneumri_core::plant::Plant;
use pneumri_core::sim::RunResult;
use pneumri_core::sim::simulate_batch_known;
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

/// The random rig: mass, line delay (with the line pole scaled as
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
fn precision_on_thirty_random_rigs_built_for_the_nominal_one() {
    // seed 11 (the number); tuning used none of these rigs
    let mut u = Uniform(11);
    let plants: Vec<Rig> = (0..30).map(|_| random_rig(&mut u, 0.4)).collect();
    let results = simulate_batch_known(&plants, &rig(&[]), &precision(), &Profile::fig6(), false);
    let (mut within_two_counts, mut p2p_within_3mm) = (0, 0);
    for (i, r) in results.iter().enumerate() {
        let r = r.as_ref().unwrap();
        eprintln!("rig {i}: {}", describe(r));
        let worst = r.metrics.steps.iter().map(|s| s.final_error_m).fold(0.0, f64::max);
        let p2p = r.metrics.steps.iter().map(|s| s.p2p_oscillation_m).fold(0.0, f64::max);
        within_two_counts += (worst <= 2.0 * COUNT_M * 1.001) as usize;
        p2p_within_3mm += (p2p <= 3e-3) as usize;
        assert!(worst <= 50e-6, "rig {i}: {}", describe(r));
        assert!(r.metrics.steps.iter().all(|s| s.settled), "rig {i} not at rest: {}", describe(r));
        assert!(p2p <= 5e-3, "rig {i}: {}", describe(r));
    }
    assert!(within_two_counts >= 27, "{within_two_counts} of 30 rigs within 2 counts");
    assert!(p2p_within_3mm >= 27, "{p2p_within_3mm} of 30 rigs with p2p <= 3 mm");
}

#[test]
fn precision_on_the_distributed_line() {
    let r = run(&rig(&[("line.model", "distributed".to_string())]));
    eprintln!("distributed: {}", describe(&r));
    for (i, s) in r.metrics.steps.iter().enumerate() {
        assert!(s.final_error_m <= 2.0 * COUNT_M * 1.001, "step {i}: {}", describe(&r));
        assert!(s.settled, "step {i} not at rest: {}", describe(&r));
    }
}

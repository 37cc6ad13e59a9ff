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

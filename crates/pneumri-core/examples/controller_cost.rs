//! Cost of `Controller::update` per tick for every built-in controller, on its
//! own closed-loop Fig. 6 trace (replayed, so each controller takes the same
//! decisions as in the loop), against a same-run reference: the plant's advance
//! over one control period (its substeps). Run by bench/bench_controllers.py;
//! `cargo run --release -p pneumri-core --example controller_cost [repeats]`.
//! Prints one line per controller: name, ns per update, ns per plant period.
use std::hint::black_box;
use std::time::Instant;

use pneumri_core::controller::{Measurement, BUILTIN_CONTROLLERS};
use pneumri_core::plant::Plant;
use pneumri_core::{simulate, ControllerConfig, Profile, Rig};

fn main() {
    let repeats: usize = std::env::args().nth(1).map(|a| a.parse().expect("repeats: a whole number")).unwrap_or(5);
    let rig = Rig::builtin("desai2011", &[]).unwrap().unwrap();
    let plant = Plant::new(&rig).unwrap();
    for (name, _) in BUILTIN_CONTROLLERS {
        let cfg = ControllerConfig::builtin(name).unwrap().unwrap();
        let mut c = cfg.build(&rig);
        let run = simulate(&rig, c.as_mut(), &Profile::fig6(), None).unwrap();
        let ms: Vec<Measurement> = run
            .samples
            .iter()
            .map(|s| Measurement { t_s: s.t_s, setpoint_m: s.setpoint_m, position_m: s.position_m, external_force_n: f64::NAN })
            .collect();
        // best of `repeats` (the least disturbed by the other processes)
        let mut best_update = f64::INFINITY;
        let mut best_plant = f64::INFINITY;
        for _ in 0..repeats {
            c.reset();
            let t0 = Instant::now();
            for m in &ms {
                black_box(c.update(black_box(m)));
            }
            best_update = best_update.min(t0.elapsed().as_secs_f64() / ms.len() as f64);
            let mut s = plant.initial_state();
            plant.set_commands(&mut s, plant.nominal_pa + 1000.0, plant.nominal_pa - 1000.0).unwrap();
            let t0 = Instant::now();
            for _ in 0..ms.len() {
                for _ in 0..plant.substeps {
                    plant.step(black_box(&mut s));
                }
            }
            best_plant = best_plant.min(t0.elapsed().as_secs_f64() / ms.len() as f64);
        }
        println!("{name} {:.1} {:.1}", best_update * 1e9, best_plant * 1e9);
    }
}

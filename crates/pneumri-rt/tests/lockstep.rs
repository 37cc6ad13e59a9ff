//! Lock-step virtual rig vs `simulate` (issue 10): a real `VirtualRig` on a
//! loopback socket in a thread, the real-time loop on the simulated clock, and
//! the encoder position of every tick compared with the simulator's, bit for
//! bit (the position is counts · count_m, so equal positions are equal counts).

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use pneumri_core::sim::simulate;
use pneumri_core::{ControllerConfig, Profile, Rig};
use pneumri_rt::config::Backend;
use pneumri_rt::virtual_rig::VirtualRig;
use pneumri_rt::{run, RunOptions};

fn rig(extra: &[(&str, &str)]) -> Rig {
    let mut o: Vec<(String, String)> = vec![
        // no real-time scheduling in a test on a shared machine
        ("hardware.rt_priority".into(), "0".into()),
        ("hardware.lock_memory".into(), "false".into()),
        // The supervisor's frozen-encoder check (not under test here) trips at
        // the fig6 setpoint step at 42 s after a hold longer than frozen_time_s
        // (its quiet-branch clock restart leaves `still` one period over the limit).
        ("hardware.safety.frozen_time_s".into(), "100.0".into()),
    ];
    o.extend(extra.iter().map(|(k, v)| (k.to_string(), v.to_string())));
    Rig::builtin("desai2011", &o).unwrap().unwrap()
}

/// (simulated positions, lock-step run positions, run ticks, run fault)
fn compare(rig: &Rig, controller: &str, profile: &Profile, tissue: bool) -> (Vec<f64>, Vec<f64>, Option<String>) {
    let cfg = ControllerConfig::builtin(controller).unwrap().unwrap();
    let mut c = cfg.build(rig);
    // the virtual rig's sensor reports the raw reading: simulate the same sensor
    let mut needle = if tissue { Some(rig.needle_insertion(false).unwrap()) } else { None };
    let sim = simulate(rig, c.as_mut(), profile, needle.as_mut()).unwrap();

    let mut server = VirtualRig::bind(rig, "127.0.0.1:0").unwrap();
    server.set_lockstep(true);
    if tissue {
        server.with_tissue(rig).unwrap();
    }
    let address = server.local_addr().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_server = stop.clone();
    let handle = std::thread::spawn(move || server.serve(&stop_server));

    let mut opts = RunOptions::new(rig.clone(), cfg, profile.clone());
    opts.backend = Some(Backend::Virtual);
    opts.address = Some(address);
    opts.lockstep = true;
    let report = run(opts);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    handle.join().unwrap().unwrap();
    let report = report.unwrap();
    let sim_x: Vec<f64> = sim.samples.iter().map(|s| s.position_m).collect();
    (sim_x, report.position_m, report.fault_message)
}

fn assert_same_counts(sim_x: &[f64], run_x: &[f64], count_m: f64) {
    assert_eq!(run_x.len(), sim_x.len(), "ticks: run {} vs simulate {}", run_x.len(), sim_x.len());
    for (k, (a, b)) in sim_x.iter().zip(run_x).enumerate() {
        assert!(a.to_bits() == b.to_bits(), "tick {k}: simulate {} counts, lock-step run {} counts", a / count_m, b / count_m);
    }
    // the run really moved (a broken rig that never moves would not match anyway, but say it)
    let travel = sim_x.iter().cloned().fold(f64::MIN, f64::max) - sim_x.iter().cloned().fold(f64::MAX, f64::min);
    assert!(travel > 0.02, "travel {travel} m");
}

#[test]
fn lockstep_run_matches_simulate_count_for_count_on_fig6_with_smc1() {
    let r = rig(&[]);
    let (sim_x, run_x, fault) = compare(&r, "smc1", &Profile::fig6(), false);
    assert_eq!(fault, None);
    assert_same_counts(&sim_x, &run_x, r.encoder.count_m);
}

#[test]
fn lockstep_run_matches_simulate_count_for_count_on_the_needle_insertion() {
    // the measured needle force goes to the controller's feed-forward, as in
    // `simulate`; a volt map other than 1 N/V, 0 V: the one sensor model's volts
    // (virtual rig) and its inverse (loop) give simulate's reading bit for bit
    let r = rig(&[("hardware.force.to_controller", "true"), ("hardware.force.n_per_v", "0.3"), ("hardware.force.offset_v", "0.7")]);
    let (sim_x, run_x, fault) = compare(&r, "smc1", &Profile::insertion(), true);
    assert_eq!(fault, None);
    assert_same_counts(&sim_x, &run_x, r.encoder.count_m);
}

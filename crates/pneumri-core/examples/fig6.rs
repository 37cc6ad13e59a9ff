//! Runs the Fig. 6 protocol with a controller and prints the step metrics:
//! `cargo run --release -p pneumri-core --example fig6 -- smc1 [key=value ...]`
//! (overrides with a `c:` prefix go to the controller, the rest to the rig).
//! `TRACE=1` prints every 25th sample; `DIGEST=1` prints a digest of every
//! recorded sample's bits (FNV-1a over all signals), to check that a change
//! leaves a trace bit-identical.
use pneumri_core::{ControllerConfig, Profile, Rig};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().map(String::as_str).unwrap_or("smc1");
    let (mut rig_o, mut ctl_o) = (vec![], vec![]);
    for a in &args[1..] {
        let (k, v) = a.split_once('=').expect("key=value");
        match k.strip_prefix("c:") {
            Some(k) => ctl_o.push((k.to_string(), v.to_string())),
            None => rig_o.push((k.to_string(), v.to_string())),
        }
    }
    let rig = Rig::builtin("desai2011", &rig_o).unwrap().unwrap();
    let text = pneumri_core::controller::BUILTIN_CONTROLLERS.iter().find(|(n, _)| *n == name).unwrap().1;
    let cfg = ControllerConfig::from_toml_str(text, &ctl_o).unwrap();
    let mut c = cfg.build(&rig);
    let t0 = std::time::Instant::now();
    let r = pneumri_core::simulate(&rig, c.as_mut(), &Profile::fig6(), None).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    if std::env::var("TRACE").is_ok() {
        for s in r.samples.iter().step_by(25).take_while(|s| s.t_s < 8.0) {
            println!("{:6.3} sp {:6.2} x {:7.3} v {:7.2} vt {:7.2} u {:8.0} p1 {:8.0} p2 {:8.0} fr {:6.2}", s.t_s, s.setpoint_m*1e3, s.position_m*1e3, s.velocity_m_s*1e3, s.velocity_true_m_s*1e3, s.command_pa, s.p1_pa, s.p2_pa, s.friction_n);
        }
    }
    if std::env::var("DIGEST").is_ok() {
        let mut h: u64 = 0xcbf29ce484222325;
        for s in &r.samples {
            for v in s.values() {
                for b in v.to_bits().to_le_bytes() {
                    h = (h ^ b as u64).wrapping_mul(0x100000001b3);
                }
            }
        }
        println!("digest {h:016x} over {} samples", r.samples.len());
    }
    for s in &r.metrics.steps {
        println!(
            "t={:5.1} {:6.1}->{:6.1} mm  err {:6.3}  over {:6.3}  p2p {:6.3}  ts {:?}  settled {}",
            s.t_start_s, s.from_m * 1e3, s.to_m * 1e3, s.final_error_m * 1e3, s.overshoot_m * 1e3,
            s.p2p_oscillation_m * 1e3, s.settling_time_s, s.settled
        );
    }
    println!("max err {:.3} mm, max p2p {:.3} mm, wall {:.3} s", r.metrics.max_final_error_m * 1e3, r.metrics.max_p2p_oscillation_m * 1e3, wall);
}

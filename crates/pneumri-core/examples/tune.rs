//! Random search of a controller's parameters on the Fig. 6 protocol, scored on
//! the nominal rig, the ±40 % corners of mass, line delay and friction and 12
//! interior points (weights `W_NOMINAL`, `W_CORNER`, `W_INTERIOR`, default 3, 2, 1).
//! The first candidate is the shipped default.
//! `cargo run --release -p pneumri-core --example tune -- smc1 SECONDS key=lo:hi[:log] ...`
//! Prints the best parameter sets found, best last.
//! `... --example tune -- smc1 eval [c:key=value ...]` instead evaluates one
//! parameter set on the nominal rig, the 8 corners and 12 interior points, and
//! prints for each case the worst final error, worst p2p and whether every step
//! came to rest. The search keeps to `RAYON_NUM_THREADS` threads.
use pneumri_core::{ControllerConfig, Profile, Rig, RunResult};
use rayon::prelude::*;

/// Runs each case. The controller is built on the nominal rig (it knows the
/// nominal mass and line delay while the plant varies) unless `KNOW=rig`, in
/// which case it is built on each case's rig, as `simulate_batch` does.
fn run_cases(cases: &[(Rig, ControllerConfig)], profile: &Profile) -> Vec<pneumri_core::Result<RunResult>> {
    let nominal = Rig::builtin("desai2011", &[]).unwrap().unwrap();
    let know_rig = std::env::var("KNOW").map_or(false, |v| v == "rig");
    cases
        .par_iter()
        .map(|(rig, cfg)| {
            let mut c = cfg.build(if know_rig { rig } else { &nominal });
            pneumri_core::sim::simulate_with(rig, c.as_mut(), profile, None, false)
        })
        .collect()
}

fn corners() -> Vec<Vec<(String, String)>> {
    let mut out = vec![vec![]];
    for m in [0.6, 1.4] {
        for d in [0.6, 1.4] {
            for f in [0.6, 1.4] {
                out.push(scaled(m, d, f));
            }
        }
    }
    out
}

/// Interior points of the ±40 % box (a fixed, spread-out set).
fn interior() -> Vec<(f64, f64, f64)> {
    vec![
        (0.8, 1.0, 1.0), (1.2, 1.0, 1.0), (1.0, 0.8, 1.0), (1.0, 1.2, 1.0), (1.0, 1.0, 0.8), (1.0, 1.0, 1.2),
        (0.7, 1.3, 1.1), (1.3, 0.7, 0.9), (1.1, 1.2, 0.7), (0.9, 0.8, 1.3), (1.2, 1.3, 1.3), (0.8, 0.7, 0.7),
    ]
}

fn scaled(m: f64, d: f64, f: f64) -> Vec<(String, String)> {
    let base = Rig::builtin("desai2011", &[]).unwrap().unwrap();
    vec![
        ("piston.mass_kg".into(), format!("{}", base.piston.mass_kg * m)),
        ("line.delay_s".into(), format!("{}", base.line.delay_s * d)),
        ("friction.coulomb_n".into(), format!("{}", base.friction.coulomb_n * f)),
        ("friction.stribeck_n".into(), format!("{}", base.friction.stribeck_n * f)),
        ("friction.viscous_n_s_per_m".into(), format!("{}", base.friction.viscous_n_s_per_m * f)),
    ]
}

/// The perturbed rig. Should the rig reject a light piston for its tissue
/// model's Karnopp band (the tissue is never met on the Fig. 6 protocol), the
/// band is widened to what the validation asks for.
fn rig_for(o: &[(String, String)]) -> Rig {
    match Rig::builtin("desai2011", o).unwrap() {
        Ok(r) => r,
        Err(e) if format!("{e:?}").contains("tissue.stick_velocity_m_s") => {
            let base = Rig::builtin("desai2011", &[]).unwrap().unwrap();
            let scale: f64 = o.iter().find(|(k, _)| k == "piston.mass_kg").map_or(1.0, |(_, v)| v.parse().unwrap());
            let mut o = o.to_vec();
            o.push(("tissue.stick_velocity_m_s".into(), format!("{}", 1e-3 * base.piston.mass_kg / scale)));
            Rig::builtin("desai2011", &o).unwrap().unwrap()
        }
        Err(e) => panic!("{e}"),
    }
}

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = &args[0];
    let text = pneumri_core::controller::BUILTIN_CONTROLLERS.iter().find(|(n, _)| n == name).unwrap().1;
    if args[1] == "eval" {
        let ctl: Vec<(String, String)> = args[2..]
            .iter()
            .map(|a| {
                let (k, v) = a.split_once('=').unwrap();
                (k.strip_prefix("c:").unwrap_or(k).to_string(), v.to_string())
            })
            .collect();
        let cfg = ControllerConfig::from_toml_str(text, &ctl).unwrap();
        let mut labels = vec![(1.0, 1.0, 1.0)];
        for m in [0.6, 1.4] {
            for d in [0.6, 1.4] {
                for f in [0.6, 1.4] {
                    labels.push((m, d, f));
                }
            }
        }
        labels.extend(interior());
        let cases: Vec<_> = labels
            .iter()
            .map(|&(m, d, f)| (rig_for(&scaled(m, d, f)), cfg))
            .collect();
        let res = run_cases(&cases, &Profile::fig6());
        let limit = if name == "smc1" { 2.5e-3 } else { 5e-3 };
        let (mut pass_c, mut pass_i, mut pass_c_all, mut pass_i_all) = (0, 0, 0, 0);
        for (i, (r, l)) in res.iter().zip(&labels).enumerate() {
            let m = &r.as_ref().unwrap().metrics;
            let within = m.max_final_error_m < 1e-3;
            let all = within && m.all_settled && m.max_p2p_oscillation_m < limit;
            let kind = if i == 0 { "nominal" } else if i <= 8 { "corner" } else { "interior" };
            if (1..=8).contains(&i) {
                pass_c += within as usize;
                pass_c_all += all as usize;
            } else if i > 8 {
                pass_i += within as usize;
                pass_i_all += all as usize;
            }
            println!(
                "{kind:8} mass x{:.1} delay x{:.1} friction x{:.1}: max err {:6.3} mm  max p2p {:6.3} mm  settled {:5}  {}",
                l.0, l.1, l.2, m.max_final_error_m * 1e3, m.max_p2p_oscillation_m * 1e3, m.all_settled,
                if all { "PASS(all claims)" } else if within { "pass(1 mm)" } else { "FAIL" }
            );
        }
        println!("corners within 1 mm: {pass_c}/8 (all claims {pass_c_all}/8); interior within 1 mm: {pass_i}/12 (all claims {pass_i_all}/12)");
        return;
    }
    let seconds: f64 = args[1].parse().unwrap();
    let space: Vec<(String, f64, f64, bool)> = args[2..]
        .iter()
        .map(|a| {
            let (k, r) = a.split_once('=').unwrap();
            let p: Vec<&str> = r.split(':').collect();
            (k.to_string(), p[0].parse().unwrap(), p[1].parse().unwrap(), p.get(2) == Some(&"log"))
        })
        .collect();
    // nominal, the 8 corners, the 12 interior points; weights W_NOMINAL,
    // W_CORNER, W_INTERIOR (env; defaults 3, 2, 1)
    let mut corners: Vec<Rig> = corners().iter().map(|o| rig_for(o)).collect();
    corners.extend(interior().iter().map(|&(m, d, f)| rig_for(&scaled(m, d, f))));
    let weight = |k: &str, d: f64| std::env::var(k).ok().and_then(|v| v.parse().ok()).unwrap_or(d);
    let (w_nom, w_cor, w_int) = (weight("W_NOMINAL", 3.0), weight("W_CORNER", 2.0), weight("W_INTERIOR", 1.0));
    let profile = Profile::fig6();
    let mut rng = Lcg(12345);
    let start = std::time::Instant::now();
    let mut best: Option<(f64, String)> = None;
    let mut n = 0;
    while start.elapsed().as_secs_f64() < seconds {
        // the first candidate is the shipped default, so the best is never worse
        let combo: Vec<(String, String)> = if n == 0 && best.is_none() {
            vec![]
        } else {
            space
                .iter()
                .map(|(k, lo, hi, log)| {
                    let u = rng.next();
                    let v = if *log { (lo.ln() + u * (hi.ln() - lo.ln())).exp() } else { lo + u * (hi - lo) };
                    (k.clone(), format!("{v:.6e}"))
                })
                .collect()
        };
        let cfg = match ControllerConfig::from_toml_str(text, &combo) { Ok(c) => c, Err(_) => continue };
        n += 1;
        let cases: Vec<_> = corners.iter().map(|r| (r.clone(), cfg)).collect();
        let res = run_cases(&cases, &profile);
        let limit = if name == "smc1" { 2.5e-3 } else { 5e-3 };
        let mut score = 0.0;
        for (i, r) in res.iter().enumerate() {
            let w = if i == 0 { w_nom } else if i <= 8 { w_cor } else { w_int };
            for s in &r.as_ref().unwrap().metrics.steps {
                let e = s.final_error_m / 1e-3;
                let p = if s.p2p_oscillation_m.is_nan() { 10.0 } else { s.p2p_oscillation_m / limit };
                score += w * (if e > 1.0 { 10.0 + e } else { e * 0.5 } + if p > 1.0 { 10.0 + p } else { p * 0.2 } + if s.settled { 0.0 } else { 5.0 });
            }
        }
        // the nominal claims are a constraint, not a trade-off
        let nom = &res[0].as_ref().unwrap().metrics;
        if !(nom.max_final_error_m < 1e-3 && nom.all_settled && nom.max_p2p_oscillation_m < limit) {
            score += 1000.0;
        }
        let desc = combo.iter().map(|(k, v)| format!("c:{k}={v}")).collect::<Vec<_>>().join(" ");
        if best.as_ref().map_or(true, |b| score < b.0) {
            let nom = &res[0].as_ref().unwrap().metrics;
            let worst = res.iter().map(|r| r.as_ref().unwrap().metrics.max_final_error_m).fold(0.0, f64::max);
            let ok = |r: &pneumri_core::Result<RunResult>| {
                let m = &r.as_ref().unwrap().metrics;
                (m.max_final_error_m < 1e-3, m.max_final_error_m < 1e-3 && m.all_settled)
            };
            let count = |range: std::ops::Range<usize>, at_rest: bool| {
                res[range].iter().filter(|r| if at_rest { ok(r).1 } else { ok(r).0 }).count()
            };
            println!("#{n} score {score:8.2} nominal err {:.3} p2p {:.3} settled {} worst err {:.3} corners {}/8 ({} at rest) interior {}/12 ({} at rest) | {desc}",
                nom.max_final_error_m * 1e3, nom.max_p2p_oscillation_m * 1e3, nom.all_settled, worst * 1e3,
                count(1..9, false), count(1..9, true), count(9..21, false), count(9..21, true));
            best = Some((score, desc));
        }
    }
    println!("evaluated {n}");
}

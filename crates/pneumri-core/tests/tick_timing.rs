//! A command computed at t_k reaches the chamber at t_k + τ, through
//! `simulate` (issue 10): the stage order of the tick (sense, control,
//! actuate, advance) and the line delay of eq. (5), seen in the trace.

use pneumri_core::controller::{Controller, Measurement};
use pneumri_core::daq::CommandPath;
use pneumri_core::{simulate, Profile, Rig};

/// u = `before` until `t_step_s`, then `after` [Pa].
struct StepCommand {
    t_step_s: f64,
    before: f64,
    after: f64,
}

impl Controller for StepCommand {
    fn update(&mut self, m: &Measurement) -> f64 {
        if m.t_s >= self.t_step_s {
            self.after
        } else {
            self.before
        }
    }
    fn reset(&mut self) {}
}

#[test]
fn a_command_computed_at_t_k_reaches_the_chamber_at_t_k_plus_tau_through_simulate() {
    let rig = Rig::builtin("desai2011", &[]).unwrap().unwrap();
    let tau = rig.line.delay_s; // 26.5 ms, not a multiple of T = 2 ms
    let period = 1.0 / rig.control.rate_hz;
    let k_step = 100;
    let t_step = k_step as f64 * period;
    let profile = Profile::single_step(0.0, 0.0, 0.0, 0.6);
    let (u0, u1) = (0.0, 20_000.0);
    let base = simulate(&rig, &mut StepCommand { t_step_s: f64::INFINITY, before: u0, after: u0 }, &profile, None).unwrap();
    let stepped = simulate(&rig, &mut StepCommand { t_step_s: t_step, before: u0, after: u1 }, &profile, None).unwrap();
    // the foptd chamber pressure is linear in the valve command and independent
    // of the piston: the difference of the two runs is the step response of
    // eqs. (1) and (5) to the realised command step, delayed by τ from t_k
    let path = CommandPath::from_rig(&rig);
    let pn = rig.nominal_gauge_pa();
    let dp = path.realise(pn + u1).2 - path.realise(pn + u0).2;
    assert!(dp > 19_000.0, "{dp}");
    // (0.8 s + 50)/(s + 50) · (0.25 s + 32)/(s + 32), unit step, by partial fractions
    let h = |s: f64| (0.8 * s + 50.0) * (0.25 * s + 32.0);
    let (a, b, c) = (h(0.0) / (50.0 * 32.0), h(-50.0) / (-50.0 * (-50.0 + 32.0)), h(-32.0) / (-32.0 * (-32.0 + 50.0)));
    let mut checked_after = 0;
    for (s0, s1) in base.samples.iter().zip(&stepped.samples) {
        let diff = s1.p1_pa - s0.p1_pa;
        let since = s1.t_s - t_step - tau;
        if since < -1e-9 {
            assert_eq!(diff, 0.0, "t = {}: the command of t_k = {t_step} s reached the chamber before t_k + τ", s1.t_s);
        } else {
            let expect = dp * (a + b * (-50.0 * since).exp() + c * (-32.0 * since).exp());
            assert!((diff - expect).abs() < 1e-6 * dp, "t = {}: {diff} vs {expect}", s1.t_s);
            checked_after += 1;
        }
    }
    assert!(checked_after > 100);
    // and the first tick after t_k + τ already shows the jump of the lead terms (0.8 · 0.25 of the step)
    let first = stepped.samples.iter().zip(&base.samples).find(|(s, _)| s.t_s >= t_step + tau).unwrap();
    assert!(first.0.p1_pa - first.1.p1_pa > 0.19 * dp);
}

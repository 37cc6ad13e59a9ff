//! Step-response metrics of an experiment (simulated or logged), per step of
//! the profile and over the run.
//!
//! For a step from `from` to `to` over the segment [t_start, t_end), on the
//! measured position x(t):
//! - final error: |x − to| at the last sample of the segment, and the same of
//!   the true position (simulated plants; NaN where it is not known);
//! - overshoot: the largest excursion beyond `to` in the direction of travel (≥ 0);
//! - peak-to-peak oscillation before settling: max x − min x from the first
//!   time x reaches `to` (crosses it, or comes within one encoder count of it)
//!   to the end of the segment (the paper's "peak to peak amplitude of the
//!   oscillations before stabilization"). A monotone approach that stops short
//!   of the target scores 0: it never reached it, so it never oscillated
//!   about it (its shortfall is the final error);
//! - settling time into a band: from t_start to the last entry into |x − to| ≤ band,
//!   after which x stays in the band to the end of the segment (None if not);
//! - settled: came to rest, i.e. over the final `REST_WINDOW_S` (or half the
//!   segment if shorter) x varies by at most `REST_TOLERANCE_M`.

/// Band of the coarse settling time and of "arrival" [m].
pub const BAND_COARSE_M: f64 = 1e-3;
/// Band of the fine settling time [m].
pub const BAND_FINE_M: f64 = 0.1e-3;
/// Window at the end of a step that must be at rest [s].
pub const REST_WINDOW_S: f64 = 1.0;
/// Allowed variation of the position over the rest window [m] (four counts of the paper's encoder).
pub const REST_TOLERANCE_M: f64 = 0.05e-3;

/// Metrics of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMetrics {
    /// time the step was commanded [s]
    pub t_start_s: f64,
    /// setpoint before the step [m]
    pub from_m: f64,
    /// setpoint of the step [m]
    pub to_m: f64,
    /// |x − to| at the end of the step [m]
    pub final_error_m: f64,
    /// |x_true − to| at the end of the step, true position (NaN when not known) [m]
    pub final_error_true_m: f64,
    /// excursion beyond the target in the direction of travel [m]
    pub overshoot_m: f64,
    /// peak-to-peak position after the first time x reaches the setpoint (0 if it never does) [m]
    pub p2p_oscillation_m: f64,
    /// time to settle into ±1 mm, from the step [s]
    pub settling_time_s: Option<f64>,
    /// time to settle into ±0.1 mm, from the step [s]
    pub settling_time_fine_s: Option<f64>,
    /// at rest at the end of the step
    pub settled: bool,
}

/// Metrics of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunMetrics {
    pub steps: Vec<StepMetrics>,
    /// largest final error over the steps [m]
    pub max_final_error_m: f64,
    /// largest final error of the true position over the steps (NaN when not known) [m]
    pub max_final_error_true_m: f64,
    /// largest peak-to-peak oscillation over the steps [m]
    pub max_p2p_oscillation_m: f64,
    /// every step came to rest
    pub all_settled: bool,
}

/// Computes the metrics of samples (t, x) against segments (start, end, from,
/// to); `x_true` is the true position at the same times where it is known
/// (simulated plants), `count_m` the encoder count (the "reached the setpoint"
/// band of the p2p oscillation).
pub fn run_metrics(t: &[f64], x: &[f64], x_true: Option<&[f64]>, segments: &[(f64, f64, f64, f64)], count_m: f64) -> RunMetrics {
    let steps: Vec<StepMetrics> = segments
        .iter()
        .filter_map(|&(t0, t1, from, to)| step_metrics(t, x, x_true, t0, t1, from, to, count_m))
        .collect();
    let max_final_error_m = steps.iter().map(|s| s.final_error_m).fold(0.0, f64::max);
    let max_final_error_true_m = steps.iter().map(|s| s.final_error_true_m).fold(0.0f64, |a: f64, b: f64| if b.is_nan() || a.is_nan() { f64::NAN } else { a.max(b) });
    let max_p2p_oscillation_m = steps.iter().map(|s| s.p2p_oscillation_m).fold(0.0f64, |a: f64, b: f64| if b.is_nan() || a.is_nan() { f64::NAN } else { a.max(b) });
    let all_settled = steps.iter().all(|s| s.settled);
    RunMetrics { steps, max_final_error_m, max_final_error_true_m, max_p2p_oscillation_m, all_settled }
}

/// Metrics of the samples within [t0, t1); None if there are none.
#[allow(clippy::too_many_arguments)]
pub fn step_metrics(t: &[f64], x: &[f64], x_true: Option<&[f64]>, t0: f64, t1: f64, from: f64, to: f64, count_m: f64) -> Option<StepMetrics> {
    let lo = t.partition_point(|&ti| ti < t0);
    let hi = t.partition_point(|&ti| ti < t1);
    if hi <= lo {
        return None;
    }
    let (ts, xs) = (&t[lo..hi], &x[lo..hi]);
    let dir = if to >= from { 1.0 } else { -1.0 };
    let final_error_m = (xs[xs.len() - 1] - to).abs();
    let final_error_true_m = match x_true {
        Some(xt) if xt.len() >= hi => (xt[hi - 1] - to).abs(),
        _ => f64::NAN,
    };
    let overshoot_m = xs.iter().map(|&xi| dir * (xi - to)).fold(0.0, f64::max);
    // reached: on or past the target in the direction of travel, or within one count of it
    let reach_band_m = if count_m.is_finite() && count_m > 0.0 { count_m } else { 0.0 };
    let p2p_oscillation_m = match xs.iter().position(|&xi| dir * (xi - to) >= 0.0 || (xi - to).abs() <= reach_band_m) {
        Some(i) => {
            let rest = &xs[i..];
            rest.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - rest.iter().cloned().fold(f64::INFINITY, f64::min)
        }
        None => 0.0,
    };
    let settle = |band: f64| -> Option<f64> {
        match xs.iter().rposition(|&xi| (xi - to).abs() > band) {
            None => Some(0.0),
            Some(i) if i + 1 < xs.len() => Some(ts[i + 1] - t0),
            Some(_) => None,
        }
    };
    let window = REST_WINDOW_S.min(0.5 * (t1 - t0));
    let w0 = ts.partition_point(|&ti| ti < t1 - window);
    let tail = &xs[w0.min(xs.len() - 1)..];
    let spread = tail.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - tail.iter().cloned().fold(f64::INFINITY, f64::min);
    Some(StepMetrics {
        t_start_s: t0,
        from_m: from,
        to_m: to,
        final_error_m,
        final_error_true_m,
        overshoot_m,
        p2p_oscillation_m,
        settling_time_s: settle(BAND_COARSE_M),
        settling_time_fine_s: settle(BAND_FINE_M),
        settled: spread <= REST_TOLERANCE_M,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_of_a_synthetic_underdamped_step() {
        // x(t) = 1 − e^(−t) cos(2π t) in metres·1e-2 towards 10 mm; analytic extremes.
        let n = 20_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
        let x: Vec<f64> = t.iter().map(|&ti| 0.01 * (1.0 - (-2.0 * ti).exp() * (2.0 * std::f64::consts::PI * ti).cos())).collect();
        let m = step_metrics(&t, &x, None, 0.0, 20.0, 0.0, 0.01, 12.7e-6).unwrap();
        // first maximum near t = 0.5 s: overshoot ≈ 0.01·e^(−1) (slightly earlier because of the decay)
        assert!((m.overshoot_m - 0.01 * (-1.0f64).exp()).abs() < 2e-4, "{}", m.overshoot_m);
        assert!(m.final_error_m < 1e-9);
        assert!(m.settled);
        // |x − to| ≤ 1 mm once 0.01 e^(−2t) ≤ 0.001 at a crest: t ≈ ln(10)/2 = 1.15 s
        let ts = m.settling_time_s.unwrap();
        assert!(ts > 0.9 && ts < 1.2, "{ts}");
    }

    #[test]
    fn a_sustained_oscillation_is_not_settled() {
        let t: Vec<f64> = (0..5000).map(|i| i as f64 * 1e-3).collect();
        let x: Vec<f64> = t.iter().map(|&ti| 0.01 + 2e-4 * (10.0 * ti).sin()).collect();
        let m = step_metrics(&t, &x, None, 0.0, 5.0, 0.0, 0.01, 12.7e-6).unwrap();
        assert!(!m.settled);
        assert!((m.p2p_oscillation_m - 4e-4).abs() < 1e-5);
    }

    #[test]
    fn a_monotone_approach_has_no_oscillation() {
        // first-order approach 0 → 10 mm with time constant 0.3 s, stopping 30 µm short
        // (more than one count): it never reaches the target, so p2p is 0, not the 10 mm travelled.
        let t: Vec<f64> = (0..5000).map(|i| i as f64 * 1e-3).collect();
        let x: Vec<f64> = t.iter().map(|&ti| (0.01 - 30e-6) * (1.0 - (-ti / 0.3).exp())).collect();
        let m = step_metrics(&t, &x, None, 0.0, 5.0, 0.0, 0.01, 12.7e-6).unwrap();
        assert_eq!(m.p2p_oscillation_m, 0.0);
        assert!((m.final_error_m - 30e-6).abs() < 1e-9);
        // the same approach coming within one count of the target: reached at the end, still ~0
        let x2: Vec<f64> = t.iter().map(|&ti| (0.01 - 5e-6) * (1.0 - (-ti / 0.3).exp())).collect();
        let m2 = step_metrics(&t, &x2, None, 0.0, 5.0, 0.0, 0.01, 12.7e-6).unwrap();
        assert!(m2.p2p_oscillation_m < 12.7e-6, "{}", m2.p2p_oscillation_m);
        // the same downwards
        let x3: Vec<f64> = x.iter().map(|&xi| 0.01 - xi).collect();
        let m3 = step_metrics(&t, &x3, None, 0.0, 5.0, 0.01, 0.0, 12.7e-6).unwrap();
        assert_eq!(m3.p2p_oscillation_m, 0.0);
    }

    #[test]
    fn an_overshooting_step_counts_from_the_first_crossing() {
        // x = 10 mm (1 − e^(−t/0.2)) + a bump of 2 mm that peaks after the first crossing
        // and returns: p2p is from the crossing (x = 10 mm) to the peak, 10 + 2·bump_peak − 10.
        let t: Vec<f64> = (0..5000).map(|i| i as f64 * 1e-3).collect();
        let x: Vec<f64> = t.iter().map(|&ti| {
            let approach = 0.01 * (1.0 - (-ti / 0.05).exp());
            let bump = 2e-3 * (-((ti - 1.0) / 0.2).powi(2)).exp();
            approach + bump
        }).collect();
        let m = step_metrics(&t, &x, None, 0.0, 5.0, 0.0, 0.01, 12.7e-6).unwrap();
        // the crossing happens on the rising bump, before its peak; after it the min is the
        // target ± a count-sized approach remainder, the max the bump's crest ≈ 10 mm + 2 mm
        assert!((m.p2p_oscillation_m - 2e-3).abs() < 2e-5, "{}", m.p2p_oscillation_m);
        assert!((m.overshoot_m - 2e-3).abs() < 2e-5);
    }

    #[test]
    fn final_error_of_the_true_position_sits_beside_the_measured_one() {
        let t: Vec<f64> = (0..1000).map(|i| i as f64 * 1e-3).collect();
        let x_true: Vec<f64> = vec![0.01 + 7e-6; 1000];
        let x_meas: Vec<f64> = vec![0.01; 1000]; // the count below the true position
        let r = run_metrics(&t, &x_meas, Some(&x_true), &[(0.0, 1.0, 0.0, 0.01)], 12.7e-6);
        assert_eq!(r.steps[0].final_error_m, 0.0);
        assert!((r.steps[0].final_error_true_m - 7e-6).abs() < 1e-12);
        assert!((r.max_final_error_true_m - 7e-6).abs() < 1e-12);
        assert!(run_metrics(&t, &x_meas, None, &[(0.0, 1.0, 0.0, 0.01)], 12.7e-6).max_final_error_true_m.is_nan());
    }
}

//! The distributed line at its own time step (issue 14): with
//! `simulation.stepping = "event"` the line advances at the longest step its
//! stability limit allows that divides the control period, the chamber and the
//! piston at every substep with the line's end flow held (docs/line-model.md,
//! "Time stepping"); "fixed" steps the line at every substep.

use pneumri_core::line::substeps_per_line_step;
use pneumri_core::line_distributed::time_step_limit;
use pneumri_core::{Plant, Rig};

fn rig(cells: usize, stepping: &str) -> Rig {
    rig_at(cells, stepping, 10_000.0)
}

fn rig_at(cells: usize, stepping: &str, substep_hz: f64) -> Rig {
    let o: Vec<(String, String)> = vec![
        ("line.model".into(), "\"distributed\"".into()),
        ("line.cells".into(), cells.to_string()),
        ("simulation.stepping".into(), format!("\"{stepping}\"")),
        ("simulation.substep_hz".into(), format!("{substep_hz:?}")),
        ("piston.initial_position_m".into(), "0.05".into()),
    ];
    Rig::builtin("desai2011", &o).unwrap().unwrap()
}

#[test]
fn the_line_step_is_the_longest_stable_one_that_divides_the_control_period() {
    for cells in [10, 20, 40, 80, 160] {
        let plant = Plant::new(&rig(cells, "event")).unwrap();
        let k = plant.substeps_per_line_step() as usize;
        let limit = time_step_limit(&plant.line_params).unwrap();
        assert!(k >= 1 && plant.substeps % k == 0, "{cells} cells: {k} substeps per line step");
        assert!(k == 1 || k as f64 * plant.dt_s <= limit, "{cells} cells: {k} substeps over the limit {limit} s");
        // no longer divisor of the period is within the limit
        for longer in k + 1..=plant.substeps {
            assert!(plant.substeps % longer != 0 || longer as f64 * plant.dt_s > limit, "{cells} cells: {longer} would do");
        }
        assert_eq!(Plant::new(&rig(cells, "fixed")).unwrap().substeps_per_line_step(), 1);
    }
    // the CFL limit halves with the cell length: 40 cells on the 9 m line take 4 substeps of 0.1 ms
    // (limit 0.41 ms), 10 cells 10 (1.6 ms, capped by the divisors of the 20-substep period)
    let k = |cells| Plant::new(&rig(cells, "event")).unwrap().substeps_per_line_step();
    assert_eq!((k(10), k(40), k(80)), (10, 4, 2));
    assert_eq!(substeps_per_line_step(&Plant::new(&rig(40, "event")).unwrap().line_params, 1e-4, 7), 1);
}

/// Chamber 1 pressure and the slider position per control period after
/// a ±30 kPa valve command step from the balanced rest at 50 mm (the slider
/// breaks away and travels about 30 mm in the 0.12 s).
fn step_run(rig: &Rig) -> Vec<(f64, f64)> {
    let plant = Plant::new(rig).unwrap();
    let mut s = plant.initial_state();
    let [p1, p2] = plant.balanced_pressures();
    plant.set_commands(&mut s, p1 + 30e3, p2 - 30e3).unwrap();
    (0..60)
        .map(|_| {
            let _ = plant.advance_period(&mut s);
            (plant.chamber_pressures(&s).0, s.piston.x_m)
        })
        .collect()
}

fn max_difference(a: &[(f64, f64)], b: &[(f64, f64)]) -> (f64, f64) {
    a.iter().zip(b).fold((0.0, 0.0), |(dp, dx), (u, v)| (f64::max(dp, (u.0 - v.0).abs()), f64::max(dx, (u.1 - v.1).abs())))
}

#[test]
fn the_own_line_step_errs_about_as_much_as_the_grid() {
    // The 40-cell line at its own step (4 substeps of 0.1 ms), against the same line
    // stepped every 5 µs (the time-converged solution): the time-stepping error of the
    // multirate coupling. It is of the size of the model's own spatial error at 40 cells
    // (40 against 160 cells, both every 5 µs) and a small part of the step.
    let reference = step_run(&rig_at(40, "fixed", 200_000.0));
    let own = step_run(&rig(40, "event"));
    let fine_grid = step_run(&rig_at(160, "fixed", 200_000.0));
    let (dp_time, dx_time) = max_difference(&own, &reference);
    let (dp_grid, _) = max_difference(&fine_grid, &reference);
    let travel = reference.last().unwrap().1 - 0.05;
    assert!(travel > 0.02, "the slider moves: {travel} m");
    assert!(dp_time < 0.02 * 30e3, "{dp_time} Pa of a 30 kPa step");
    assert!(dp_time < 1.5 * dp_grid, "time stepping {dp_time} Pa, grid {dp_grid} Pa");
    assert!(dx_time < 0.01 * travel, "time stepping {dx_time} m of a {travel} m travel");
}
#[test]
fn the_chambers_settle_to_the_valve_pressure_at_the_own_line_step() {
    // held commands, slider at an end stop: every chamber ends at its valve's pressure
    let plant = Plant::new(&rig(40, "event")).unwrap();
    let mut s = plant.initial_state();
    let [p1, p2] = plant.balanced_pressures();
    plant.set_commands(&mut s, p1 + 30e3, p2 - 30e3).unwrap();
    for _ in 0..2500 {
        let _ = plant.advance_period(&mut s);
    }
    let (c1, c2) = plant.chamber_pressures(&s);
    assert!((c1 - (p1 + 30e3)).abs() < 1.0 && (c2 - (p2 - 30e3)).abs() < 1.0, "{c1} {c2}");
    assert_eq!(s.piston.x_m, plant.stroke_m);
}

//! The `precision` controller: force pulses issued only while the slider is at
//! rest — coarse moves of at most `coarse_move_m` far from the target, fine
//! pulses near it — sized from the friction law and the rig's mass, realised
//! through the exact discrete inverse of the valve and line lags, with the
//! friction scale of each kind learned from its completed moves.
//! Derivation: docs/controllers.md, "precision".

use super::*;
use crate::friction::Friction;

/// Parameters of the `precision` controller (keys of controllers/precision.toml).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrecisionParams {
    /// length of one force pulse Tp [s]
    pub pulse_duration_s: f64,
    /// breakaway scale assumed before anything is learned (errs low: the first pulse undershoots) [-]
    pub initial_friction_scale: f64,
    /// a pulse that did not break away raises the breakaway bound by this fraction [-]
    pub friction_step: f64,
    /// farther than this from the target a pulse is a coarse move [m]
    pub fine_band_m: f64,
    /// the longest distance one coarse move is sized for [m]
    pub coarse_move_m: f64,
    /// the coarse moves' friction scale assumed before anything is learned [-]
    pub initial_coarse_scale: f64,
}

impl PrecisionParams {
    pub(super) fn validate(&self) -> Result<()> {
        check_range("pulse_duration_s", self.pulse_duration_s, 0.001, 1.0)?;
        check_range("initial_friction_scale", self.initial_friction_scale, 0.1, 10.0)?;
        check_range("friction_step", self.friction_step, 0.001, 1.0)?;
        check_span("fine_band_m", self.fine_band_m, MAX_BOUNDARY_LAYER_M)?;
        check_span("coarse_move_m", self.coarse_move_m, MAX_BOUNDARY_LAYER_M)?;
        check_range("initial_coarse_scale", self.initial_coarse_scale, 0.1, 10.0)?;
        Ok(())
    }
}

/// Exact zero-order-hold discretisation of the valve (eq. 1) and line (eq. 5)
/// lead-lags in series, without the delay: Y(z)/U(z) = (n0 + n1 q + n2 q²) /
/// (1 + d1 q + d2 q²), q = z⁻¹. Y is the chamber pressure deviation one line
/// delay after the command U.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LagModel {
    pub n: [f64; 3],
    pub d: [f64; 2],
}

impl LagModel {
    /// From the unit-step response 1 + c1 e^(−p1 t) + c2 e^(−p2 t) sampled at T:
    /// G(z) = (1 − q) Z{step}. Requires p1 ≠ p2.
    pub fn new(cascade: &Cascade, period_s: f64) -> Self {
        let (b1, p1) = (cascade.valve.hf_gain, cascade.valve.pole_rad_s);
        let (b2, p2) = (cascade.line.hf_gain, cascade.line.pole_rad_s);
        let h = |s: f64| (b1 * s + p1) * (b2 * s + p2);
        let c1 = h(-p1) / (-p1 * (p2 - p1));
        let c2 = h(-p2) / (-p2 * (p1 - p2));
        let (a1, a2) = ((-p1 * period_s).exp(), (-p2 * period_s).exp());
        LagModel {
            n: [1.0 + c1 + c2, -(a1 + a2) - c1 * (1.0 + a2) - c2 * (1.0 + a1), a1 * a2 + c1 * a2 + c2 * a1],
            d: [-(a1 + a2), a1 * a2],
        }
    }

    /// The zeros of G(z) (roots of n0 z² + n1 z + n2), as (re, im) pairs.
    pub fn zeros(&self) -> [(f64, f64); 2] {
        let [a, b, c] = self.n;
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let r = disc.sqrt();
            [((-b + r) / (2.0 * a), 0.0), ((-b - r) / (2.0 * a), 0.0)]
        } else {
            let r = (-disc).sqrt() / (2.0 * a);
            [(-b / (2.0 * a), r), (-b / (2.0 * a), -r)]
        }
    }
}

/// What the controller knows of the rig, with its model of the line from the
/// line model the rig uses. For eq. (5) (`foptd`) that is the rig file's
/// delay, pole and gain. A `distributed` line carries a pressure step as a
/// front (it rings after it, but has no 31 ms first-order rise): its model is a
/// pure delay, the time the distributed line itself takes to deliver half of a
/// step into the cap chamber at mid-stroke at the nominal pressure, computed
/// once when the rig is compiled (`PlantKnowledge::line_front_delay_s`;
/// desai2011: 31.9 ms; 29–35 ms over the stroke). Should that computation fail
/// (it does not for a validated rig) the rig file's eq. (5) values stand.
pub fn line_knowledge(k: PlantKnowledge) -> PlantKnowledge {
    let mut plant = k;
    if let Some(t50) = k.line_front_delay_s {
        plant.line_delay_s = t50;
        plant.cascade.line = crate::line::IDENTITY;
    }
    plant
}

/// Bounds of the learned breakaway scale [-].
pub const MIN_FRICTION_SCALE: f64 = 1.0 / 3.0;
pub const MAX_FRICTION_SCALE: f64 = 3.0;

/// The friction map's point-to-point spread of the random rigs (each
/// point ×U(0.8, 1.2)): a scale learned at one stroke position can be this much
/// off at the next, so a coarse move that could reach the target aims this
/// fraction short of it [-].
pub const MAP_SPREAD: f64 = 0.2;

/// Points of the path average of the friction map: a coarse move of at most
/// 10 mm then samples it every 0.6 mm or closer, well inside the 25.4 mm
/// between the map's points.
const PATH_POINTS: usize = 16;

/// The shortest fine pulse [ticks]: three samples (6 ms at 500 Hz), longer than
/// the distributed line's front rise from 10 % to 50 % of a step (≈ 4 ms,
/// docs/line-model.md), which would smear a shorter pulse; with two samples the
/// 101.6 mm step on the distributed line ended 4 counts off.
const MIN_PULSE_TICKS: u64 = 3;

const HOLD: u8 = 1;
const PULSE: u8 = 2;
/// a held push, released at the first count change (after a pulse that moved nothing)
const PUSH: u8 = 3;

/// The `precision` controller (see the module doc and docs/controllers.md).
#[derive(Debug, Clone)]
pub struct PrecisionController {
    pub params: PrecisionParams,
    pub plant: PlantKnowledge,
    pub velocity: VelocityEstimator,
    pub force_feedforward: bool,
    /// the rig's friction (eq. 9 and its position map), for the breakaway level
    pub friction: Friction,
    /// encoder travel per count [m]
    pub count_m: f64,
    pub lags: LagModel,
    pulse_ticks: u64,
    /// length of the fine pulses, halved after each one that passed the target
    /// by more than it started from [ticks]
    fine_pulse_ticks: u64,
    /// length of the pulse under way [ticks]
    current_pulse_ticks: u64,
    pulse_start_error_counts: i64,
    delay_ticks: u64,
    rest_ticks: u64,
    // state
    ticks: u64,
    last_count: i64,
    last_change_tick: u64,
    setpoint_m: f64,
    phase: u8,
    /// learned breakaway scale over the rig file's map, fine pulses [-]
    pub friction_scale: f64,
    /// learned friction scale of the coarse moves (sliding, at speed) [-]
    pub coarse_scale: f64,
    pulse_coarse: bool,
    pulse_force_n: f64,
    pulse_direction: f64,
    pulse_start_count: i64,
    pulse_end_tick: u64,
    pulse_evaluate_tick: u64,
    /// the last two commands and modelled chamber pressures (one delay later) [Pa]
    u_past: [f64; 2],
    y_past: [f64; 2],
    started: bool,
}

impl PrecisionController {
    pub fn new(params: PrecisionParams, estimator: EstimatorParams, plant: PlantKnowledge, friction: Friction, count_m: f64) -> Self {
        let plant = line_knowledge(plant);
        let t = plant.period_s;
        PrecisionController {
            params,
            velocity: estimator.estimator(&plant),
            force_feedforward: estimator.force_feedforward,
            friction,
            count_m,
            lags: LagModel::new(&plant.cascade, t),
            pulse_ticks: ((params.pulse_duration_s / t).round() as u64).max(1),
            fine_pulse_ticks: ((params.pulse_duration_s / t).round() as u64).max(1),
            current_pulse_ticks: 1,
            pulse_start_error_counts: 0,
            delay_ticks: (plant.line_delay_s / t).ceil() as u64,
            rest_ticks: ((estimator.rest_detect_s / t).round() as u64).max(1),
            plant,
            ticks: 0,
            last_count: 0,
            last_change_tick: 0,
            setpoint_m: f64::NAN,
            phase: HOLD,
            friction_scale: params.initial_friction_scale,
            coarse_scale: params.initial_coarse_scale,
            pulse_coarse: false,
            pulse_force_n: 0.0,
            pulse_direction: 0.0,
            pulse_start_count: 0,
            pulse_end_tick: 0,
            pulse_evaluate_tick: 0,
            u_past: [0.0; 2],
            y_past: [0.0; 2],
            started: false,
        }
    }

    /// The rig file's breakaway force at x, Fc + Fs times the position map [N].
    #[inline]
    fn nominal_breakaway_n(&self, x_m: f64) -> f64 {
        (self.friction.coulomb_n + self.friction.stribeck_n) * self.friction.factor_at(x_m)
    }

    /// The rig file's breakaway force averaged over the path from x0 to x1 [N]:
    /// the friction work of a move is its integral, and a coarse move can cross
    /// map points of very different friction (desai2011: ×1.5 at 101.6 mm,
    /// ×0.6 at 76.2 mm). Midpoint rule, PATH_POINTS points.
    fn path_breakaway_n(&self, x0_m: f64, x1_m: f64) -> f64 {
        let step = (x1_m - x0_m) / PATH_POINTS as f64;
        (0..PATH_POINTS).map(|i| self.nominal_breakaway_n(x0_m + (i as f64 + 0.5) * step)).sum::<f64>() / PATH_POINTS as f64
    }

    /// The pulse force that moves a slider of breakaway Fs by `d`: after
    /// breakaway friction stays near Fs (the Stribeck speed is far above a
    /// pulse's), so the slider accelerates at (F − Fs)/M for Tp and then
    /// decelerates at Fs/M: d = (F − Fs) F Tp² / (2 M Fs).
    #[inline]
    fn pulse_force_n(&self, breakaway_n: f64, d_m: f64, tp: f64) -> f64 {
        let fs = breakaway_n;
        0.5 * (fs + (fs * fs + 8.0 * self.plant.mass_kg * fs * d_m / (tp * tp)).sqrt())
    }

    /// The breakaway force implied by a pulse F that moved the slider by D > 0
    /// (the inverse of `pulse_force_n`): Fs = F / (1 + 2 M D / (F Tp²)).
    #[inline]
    fn breakaway_from_move(&self, force_n: f64, d_m: f64, tp: f64) -> f64 {
        force_n / (1.0 + 2.0 * self.plant.mass_kg * d_m / (force_n * tp * tp))
    }
}

impl Controller for PrecisionController {
    fn update(&mut self, m: &Measurement) -> f64 {
        self.velocity.update_at(m.t_s, m.position_m);
        let u0 = self.plant.feedforward_pa(m.external_force_n, self.force_feedforward);
        if !self.started {
            // the run starts with the chambers balancing the rod force: steady at −u0
            self.started = true;
            self.u_past = [-u0; 2];
            self.y_past = [-u0; 2];
            self.last_count = (m.position_m / self.count_m).round() as i64;
        }
        let count = (m.position_m / self.count_m).round() as i64;
        if count != self.last_count {
            self.last_count = count;
            self.last_change_tick = self.ticks;
        }
        let at_rest = self.ticks - self.last_change_tick >= self.rest_ticks;
        if m.setpoint_m != self.setpoint_m {
            // a new target: hold zero net force until at rest, then move
            self.setpoint_m = m.setpoint_m;
            self.phase = HOLD;
        }
        // the target is the encoder count nearest the setpoint
        let error_counts = count - (m.setpoint_m / self.count_m).round() as i64;
        let error_m = error_counts as f64 * self.count_m;
        let area = self.plant.control_area_m2;
        let p = self.params;

        if self.phase == PULSE && self.ticks >= self.pulse_evaluate_tick && at_rest {
            // the move is complete: learn the friction scale of its kind from it
            let moved_m = (count - self.pulse_start_count) as f64 * self.pulse_direction * self.count_m;
            let start_m = self.pulse_start_count as f64 * self.count_m;
            let nominal = self.path_breakaway_n(start_m, m.position_m);
            let scale = if self.pulse_coarse { self.coarse_scale } else { self.friction_scale };
            let learned = if moved_m > 0.0 {
                self.breakaway_from_move(self.pulse_force_n, moved_m, self.current_pulse_ticks as f64 * self.plant.period_s) / nominal
            } else {
                // no breakaway: Fs > F
                (self.pulse_force_n / nominal).max(scale) * (1.0 + p.friction_step)
            };
            // a scale beyond [1/3, 3] of the rig file's is a wrong rig or an end stop, not friction
            let learned = learned.clamp(MIN_FRICTION_SCALE, MAX_FRICTION_SCALE);
            self.phase = HOLD;
            if moved_m <= 0.0 && (self.pulse_coarse || learned >= MAX_FRICTION_SCALE) {
                // a coarse move, sized for at least a millimetre, or a fine pulse at
                // the bound, that moved not one count: hold the push, a step
                // stronger, until the encoder shows motion. Static friction above
                // the pulse is then passed at once, and an encoder that does not
                // count (or a valve that does not follow) meets a sustained demand,
                // which the runtime's motion watch turns into a fault within its
                // window, instead of ever stronger blind pulses.
                self.pulse_force_n *= 1.0 + p.friction_step;
                self.pulse_start_count = count;
                self.phase = PUSH;
            }
            if self.pulse_coarse {
                self.coarse_scale = learned;
            } else {
                self.friction_scale = learned;
                if error_counts * self.pulse_start_error_counts < 0 && error_counts.abs() >= self.pulse_start_error_counts.abs() {
                    // passed the target by more than it started from: even a pulse
                    // just above breakaway moves too far (static friction well above
                    // sliding friction). The shortest move goes as Tp²: halve Tp.
                    self.fine_pulse_ticks = (self.fine_pulse_ticks / 2).max(MIN_PULSE_TICKS);
                }
            }
        }
        if self.phase == PUSH && count != self.pulse_start_count {
            self.phase = HOLD;
        }
        if self.phase == HOLD && at_rest && error_counts != 0 {
            let e = error_m.abs();
            self.pulse_coarse = e > p.fine_band_m;
            let (scale, d) = if self.pulse_coarse {
                // a coarse move: at most coarse_move_m, and short of the target by
                // the map spread, so that it does not pass the target
                (self.coarse_scale, p.coarse_move_m.min((1.0 - MAP_SPREAD) * e))
            } else {
                (self.friction_scale, e)
            };
            self.pulse_direction = -(error_counts.signum() as f64);
            let breakaway = scale * self.path_breakaway_n(m.position_m, m.position_m + self.pulse_direction * d);
            self.current_pulse_ticks = if self.pulse_coarse { self.pulse_ticks } else { self.fine_pulse_ticks };
            let tp = self.current_pulse_ticks as f64 * self.plant.period_s;
            self.pulse_force_n = self.pulse_force_n(breakaway, d, tp);
            self.pulse_start_error_counts = error_counts;
            self.pulse_start_count = count;
            self.pulse_end_tick = self.ticks + self.current_pulse_ticks;
            // the pulse reaches the piston one line delay after it is sent; a
            // line up to twice the rig file's still has it arrive before the
            // rest check starts (a move judged early would be taken as none)
            self.pulse_evaluate_tick = self.pulse_end_tick + 2 * self.delay_ticks;
            self.phase = PULSE;
        }

        // net force zero between pulses, the pulse force during one; the
        // exact inverse of the lags realises this pressure one delay later
        let force = if self.phase == PUSH || (self.phase == PULSE && self.ticks < self.pulse_end_tick) {
            self.pulse_direction * self.pulse_force_n
        } else {
            0.0
        };
        let r = force / area - u0;
        let (n, d) = (self.lags.n, self.lags.d);
        let u = (r + d[0] * self.y_past[0] + d[1] * self.y_past[1] - n[1] * self.u_past[0] - n[2] * self.u_past[1]) / n[0];
        let (n, d) = (self.lags.n, self.lags.d);
        let y = n[0] * u + n[1] * self.u_past[0] + n[2] * self.u_past[1] - d[0] * self.y_past[0] - d[1] * self.y_past[1];
        self.u_past = [u, self.u_past[0]];
        self.y_past = [y, self.y_past[0]];
        self.velocity.command(u, m.external_force_n);
        self.ticks += 1;
        u
    }

    fn reset(&mut self) {
        self.velocity.reset();
        self.ticks = 0;
        self.last_count = 0;
        self.last_change_tick = 0;
        self.setpoint_m = f64::NAN;
        self.phase = HOLD;
        self.friction_scale = self.params.initial_friction_scale;
        self.coarse_scale = self.params.initial_coarse_scale;
        self.fine_pulse_ticks = self.pulse_ticks;
        self.started = false;
    }

    fn velocity_estimate(&self) -> f64 {
        self.velocity.velocity_m_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::Rig;

    fn rig(overrides: &[(&str, &str)]) -> Rig {
        let o: Vec<(String, String)> = overrides.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Rig::builtin("desai2011", &o).unwrap().unwrap()
    }

    #[test]
    fn the_line_model_is_the_rig_files_for_eq_5_and_a_front_delay_for_the_distributed_line() {
        let foptd = rig(&[]);
        assert_eq!(line_knowledge(PlantKnowledge::from_rig(&foptd)), PlantKnowledge::from_rig(&foptd));
        let distributed = rig(&[("line.model", "\"distributed\"")]);
        let k = line_knowledge(PlantKnowledge::from_rig(&distributed));
        // no first-order rise, and the front cannot arrive before sound crosses
        // the 9 m line (L/c = 26 ms at 293 K); the viscous rise to half the step
        // takes a few ms more (docs/line-model.md: t10 ≈ 28 ms, t50 ≈ 31–33 ms)
        assert_eq!(k.cascade.line, crate::line::IDENTITY);
        let sound_m_s = (distributed.air.gamma * distributed.air.gas_constant_j_kg_k * distributed.air.temperature_k).sqrt();
        let front_s = distributed.line.length_m / sound_m_s;
        assert!(k.line_delay_s > front_s && k.line_delay_s < front_s + 0.01, "{} vs L/c {front_s}", k.line_delay_s);
    }
}

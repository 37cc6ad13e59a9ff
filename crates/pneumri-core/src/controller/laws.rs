//! The control laws (eqs. (14)-(18) and a PID) with their parameters, and `LawController`: a law with its velocity estimate and the feed-forward of eq. (8).

use super::*;

/// SMC I, eq. (14): u′ = −β0 sat((e + a v)/ε).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Smc1Params {
    /// sliding-surface time constant a: on the surface ė = −e/a [s]
    pub surface_time_constant_s: f64,
    /// boundary-layer width ε of the saturation [m]
    pub boundary_layer_m: f64,
    /// saturation amplitude β0 [Pa]
    pub amplitude_pa: f64,
}

/// SMC II, eq. (15): the amplitude switches from β1 at rest to β2 < β1 in motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Smc2Params {
    /// sliding-surface time constant a [s]
    pub surface_time_constant_s: f64,
    /// boundary-layer width ε [m]
    pub boundary_layer_m: f64,
    /// amplitude β1 while |v| ≤ v0 [Pa]
    pub amplitude_slow_pa: f64,
    /// amplitude β2 while |v| > v0 [Pa]
    pub amplitude_fast_pa: f64,
    /// switching speed v0 [m/s]
    pub switch_velocity_m_s: f64,
}

/// SMC III, eqs. (16)–(18): friction and inertia terms in the continuous part,
/// a smaller switching amplitude β0′.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Smc3Params {
    /// sliding-surface time constant a [s]
    pub surface_time_constant_s: f64,
    /// boundary-layer width ε [m]
    pub boundary_layer_m: f64,
    /// switching amplitude β0′ [Pa]
    pub amplitude_pa: f64,
    /// Coulomb friction estimate F_c, below the smallest friction seen [N]
    pub coulomb_estimate_n: f64,
    /// speed over which sgn(v̂) in the friction term is smoothed [m/s]
    pub friction_sign_velocity_m_s: f64,
}

/// PID on the position error, derivative on the velocity estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidParams {
    /// proportional gain [Pa/m]
    pub kp_pa_per_m: f64,
    /// integral gain [Pa/(m s)]
    pub ki_pa_per_m_s: f64,
    /// derivative gain [Pa s/m]
    pub kd_pa_s_per_m: f64,
    /// bound on the integral term's contribution (anti-windup) [Pa]
    pub integral_limit_pa: f64,
    /// bound on u′ [Pa]
    pub output_limit_pa: f64,
}


/// A control law: u′ from the error e = x − x_d and the velocity estimate v̂.
pub trait Law: Send {
    /// u′ of eq. (8) [Pa], for the sample interval `interval_s` [s].
    fn u_prime(&mut self, e: f64, v: f64, interval_s: f64, plant: &PlantKnowledge) -> f64;
    /// Back to the state before the first sample (for laws with state).
    fn reset(&mut self) {}
}

/// SMC I, eq. (14).
impl Law for Smc1Params {
    #[inline]
    fn u_prime(&mut self, e: f64, v: f64, _: f64, _: &PlantKnowledge) -> f64 {
        let s = e + self.surface_time_constant_s * v;
        -self.amplitude_pa * sat(s / self.boundary_layer_m)
    }
}

/// SMC II, eq. (15).
impl Law for Smc2Params {
    #[inline]
    fn u_prime(&mut self, e: f64, v: f64, _: f64, _: &PlantKnowledge) -> f64 {
        let beta = if v.abs() <= self.switch_velocity_m_s { self.amplitude_slow_pa } else { self.amplitude_fast_pa };
        let s = e + self.surface_time_constant_s * v;
        -beta * sat(s / self.boundary_layer_m)
    }
}

/// SMC III, eqs. (16)–(18).
impl Law for Smc3Params {
    #[inline]
    fn u_prime(&mut self, e: f64, v: f64, _: f64, k: &PlantKnowledge) -> f64 {
        let a = self.surface_time_constant_s;
        let s = e + a * v;
        // eq. (16) in the e = x − x_d convention: cancel the estimated Coulomb
        // friction (which opposes v) and the a·v̇ inertia term; eq. (18)'s
        // switching part handles what is left, |F_f − F̂_c| < β0′(A1 + A2).
        let friction_term = self.coulomb_estimate_n * sat(v / self.friction_sign_velocity_m_s) / k.control_area_m2;
        let inertia_term = -k.mass_kg / (a * k.control_area_m2) * v;
        friction_term + inertia_term - self.amplitude_pa * sat(s / self.boundary_layer_m)
    }
}

/// The PID law and its integral.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    pub params: PidParams,
    /// ∫e dt [m s]
    integral_m_s: f64,
}

impl Pid {
    pub fn new(params: PidParams) -> Self {
        Pid { params, integral_m_s: 0.0 }
    }
}

impl Law for Pid {
    #[inline]
    fn u_prime(&mut self, e: f64, v: f64, interval_s: f64, _: &PlantKnowledge) -> f64 {
        let p = &self.params;
        if p.ki_pa_per_m_s > 0.0 {
            let bound = p.integral_limit_pa / p.ki_pa_per_m_s;
            self.integral_m_s = (self.integral_m_s + e * interval_s).clamp(-bound, bound);
        }
        let u_prime = -(p.kp_pa_per_m * e + p.ki_pa_per_m_s * self.integral_m_s + p.kd_pa_s_per_m * v);
        u_prime.clamp(-p.output_limit_pa, p.output_limit_pa)
    }
    fn reset(&mut self) {
        self.integral_m_s = 0.0;
    }
}

/// A law with its velocity estimate and the feed-forward of eq. (8): every
/// controller of the project. Each sample: v̂ from the encoder position (at the
/// measured time), u′ from the law, u = u′ − u0, and the command is told to
/// the estimator (the observer replays it through the valve–line model).
#[derive(Debug, Clone)]
pub struct LawController<L: Law> {
    pub law: L,
    pub plant: PlantKnowledge,
    pub velocity: VelocityEstimator,
    /// add the measured external force to u0
    pub force_feedforward: bool,
}

impl<L: Law> LawController<L> {
    pub fn new(law: L, estimator: EstimatorParams, plant: PlantKnowledge) -> Self {
        LawController { law, velocity: estimator.estimator(&plant), plant, force_feedforward: estimator.force_feedforward }
    }
}

impl<L: Law> Controller for LawController<L> {
    fn update(&mut self, m: &Measurement) -> f64 {
        let v = self.velocity.update_at(m.t_s, m.position_m);
        let e = m.position_m - m.setpoint_m;
        let u_prime = self.law.u_prime(e, v, self.velocity.interval_s, &self.plant);
        let u = u_prime - self.plant.feedforward_pa(m.external_force_n, self.force_feedforward);
        self.velocity.command(u, m.external_force_n);
        u
    }
    fn reset(&mut self) {
        self.velocity.reset();
        self.law.reset();
    }
    fn velocity_estimate(&self) -> f64 {
        self.velocity.velocity_m_s
    }
}

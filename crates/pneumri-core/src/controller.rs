//! Position controllers: the paper's three sliding-mode controllers and a PID
//! baseline, behind one trait, discrete-time at the rig's control rate.
//!
//! Convention (derivation in docs/conventions.md): the error is e = x − x_d (the
//! paper's eqs. (10)–(18) write e = x_d − x but keep the plant in x, which
//! flips the sign of ė; with e = x − x_d the laws as printed drive e to zero).
//! The sliding surface is s = e + a·v̂ with v̂ the estimated velocity. Each
//! law gives u′ (eq. 8); the command is u = u′ − u0 with
//! u0 = (Pn·A_r + F_L)/(A1 + A2), F_L the measured external force when force
//! feed-forward is on. The valves are then commanded P1 = Pn + u, P2 = Pn − u.
//!
//! Velocity estimate (part of each controller): the backward difference of
//! successive encoder positions, (x_k − x_{k−1})/T, through a first-order
//! low-pass filter v̂_k = v̂_{k−1} + α (Δx/T − v̂_{k−1}), α = 1 − e^(−2π f_c T).
//! One encoder count per period is 12.7 µm / 2 ms = 6.35 mm/s at 500 Hz, so
//! the filter is what makes v̂ usable at the slow speeds of a settling step.

use serde::{Deserialize, Serialize};

use crate::error::{check_positive, check_range, Error, Result};
use crate::rig::{deserialize_table, Rig};

/// What a controller gets each tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// time of the sample [s]
    pub t_s: f64,
    /// desired position x_d [m]
    pub setpoint_m: f64,
    /// measured position, encoder counts × travel per count [m]
    pub position_m: f64,
    /// measured external force on the piston along +x, NaN when there is none [N]
    pub external_force_n: f64,
}

/// A position controller, sampled at the control rate.
pub trait Controller: Send {
    /// The pressure deviation u for this sample: P1 = Pn + u, P2 = Pn − u [Pa].
    fn update(&mut self, m: &Measurement) -> f64;
    /// Back to the state before the first sample.
    fn reset(&mut self);
    /// The controller's velocity estimate after the last update [m/s].
    fn velocity_estimate(&self) -> f64 {
        f64::NAN
    }
}

/// What a controller knows of the plant (from the rig).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantKnowledge {
    /// nominal moving mass M [kg]
    pub mass_kg: f64,
    /// A1 + A2 [m²]
    pub control_area_m2: f64,
    /// Pn·A_r, the constant rod force [N]
    pub rod_bias_force_n: f64,
    /// sampling period T [s]
    pub period_s: f64,
}

impl PlantKnowledge {
    pub fn from_rig(rig: &Rig) -> Self {
        PlantKnowledge {
            mass_kg: rig.piston.mass_kg,
            control_area_m2: rig.control_area_m2(),
            rod_bias_force_n: rig.rod_bias_force_n(),
            period_s: 1.0 / rig.control.rate_hz,
        }
    }

    /// u0 of eq. (8) for a measured external force (NaN: none) [Pa].
    #[inline]
    pub fn feedforward_pa(&self, external_force_n: f64, use_force: bool) -> f64 {
        let f_l = if use_force && external_force_n.is_finite() { external_force_n } else { 0.0 };
        (self.rod_bias_force_n + f_l) / self.control_area_m2
    }
}

/// Backward difference of positions through a first-order low-pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityEstimator {
    /// filter coefficient α = 1 − e^(−2π f_c T) [-]
    pub alpha: f64,
    /// sampling period [s]
    pub period_s: f64,
    last_position_m: f64,
    started: bool,
    /// current estimate [m/s]
    pub velocity_m_s: f64,
}

impl VelocityEstimator {
    pub fn new(cutoff_hz: f64, period_s: f64) -> Self {
        VelocityEstimator {
            alpha: 1.0 - (-2.0 * std::f64::consts::PI * cutoff_hz * period_s).exp(),
            period_s,
            last_position_m: 0.0,
            started: false,
            velocity_m_s: 0.0,
        }
    }

    /// Takes a new position sample and returns the updated estimate [m/s].
    #[inline]
    pub fn update(&mut self, position_m: f64) -> f64 {
        if self.started {
            let raw = (position_m - self.last_position_m) / self.period_s;
            self.velocity_m_s += self.alpha * (raw - self.velocity_m_s);
        } else {
            self.started = true;
        }
        self.last_position_m = position_m;
        self.velocity_m_s
    }

    pub fn reset(&mut self) {
        self.started = false;
        self.velocity_m_s = 0.0;
        self.last_position_m = 0.0;
    }
}

/// sat(y): y clipped to [−1, 1].
#[inline]
pub fn sat(y: f64) -> f64 {
    y.clamp(-1.0, 1.0)
}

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
    /// velocity-estimate filter cutoff [Hz]
    pub velocity_filter_hz: f64,
    /// add the measured external force to the feed-forward u0
    #[serde(default = "yes")]
    pub force_feedforward: bool,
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
    /// velocity-estimate filter cutoff [Hz]
    pub velocity_filter_hz: f64,
    #[serde(default = "yes")]
    pub force_feedforward: bool,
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
    /// velocity-estimate filter cutoff [Hz]
    pub velocity_filter_hz: f64,
    #[serde(default = "yes")]
    pub force_feedforward: bool,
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
    /// velocity-estimate filter cutoff [Hz]
    pub velocity_filter_hz: f64,
    #[serde(default = "yes")]
    pub force_feedforward: bool,
}

fn yes() -> bool {
    true
}

/// A controller description, as in a controller TOML file (`kind = "smc1"` …).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerConfig {
    Smc1(Smc1Params),
    Smc2(Smc2Params),
    Smc3(Smc3Params),
    Pid(PidParams),
}

/// The shipped defaults, tuned for the built-in rig.
pub const BUILTIN_CONTROLLERS: &[(&str, &str)] = &[
    ("smc1", include_str!("../../../controllers/smc1.toml")),
    ("smc2", include_str!("../../../controllers/smc2.toml")),
    ("smc3", include_str!("../../../controllers/smc3.toml")),
    ("pid", include_str!("../../../controllers/pid.toml")),
];

impl ControllerConfig {
    /// Parses a controller file (TOML) after `overrides` (dotted keys, no section
    /// needed: `amplitude_pa=20000`).
    pub fn from_toml_str(text: &str, overrides: &[(String, String)]) -> Result<Self> {
        let mut table: toml::Table =
            text.parse().map_err(|e: toml::de::Error| Error::Parse(format!("controller file: {e}")))?;
        for (k, v) in overrides {
            crate::rig::apply_override(&mut table, k, v)?;
        }
        let kind = match table.remove("kind") {
            Some(toml::Value::String(s)) => s,
            Some(other) => return Err(Error::input("kind", other, "one of \"smc1\", \"smc2\", \"smc3\", \"pid\"")),
            None => return Err(Error::input("kind", "(missing)", "one of \"smc1\", \"smc2\", \"smc3\", \"pid\"")),
        };
        table.remove("description");
        let cfg = match kind.as_str() {
            "smc1" => ControllerConfig::Smc1(deserialize_table(table, "controller")?),
            "smc2" => ControllerConfig::Smc2(deserialize_table(table, "controller")?),
            "smc3" => ControllerConfig::Smc3(deserialize_table(table, "controller")?),
            "pid" => ControllerConfig::Pid(deserialize_table(table, "controller")?),
            other => {
                return Err(Error::input("kind", format!("\"{other}\""), "one of \"smc1\", \"smc2\", \"smc3\", \"pid\""))
            }
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// A shipped default by name (`smc1`, `smc2`, `smc3`, `pid`).
    pub fn builtin(name: &str) -> Option<Result<Self>> {
        BUILTIN_CONTROLLERS.iter().find(|(n, _)| *n == name).map(|(_, t)| Self::from_toml_str(t, &[]))
    }

    /// The `kind` of this controller.
    pub fn kind(&self) -> &'static str {
        match self {
            ControllerConfig::Smc1(_) => "smc1",
            ControllerConfig::Smc2(_) => "smc2",
            ControllerConfig::Smc3(_) => "smc3",
            ControllerConfig::Pid(_) => "pid",
        }
    }

    /// Checks every parameter, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        match self {
            ControllerConfig::Smc1(p) => {
                check_positive("surface_time_constant_s", p.surface_time_constant_s)?;
                check_positive("boundary_layer_m", p.boundary_layer_m)?;
                check_positive("amplitude_pa", p.amplitude_pa)?;
                check_positive("velocity_filter_hz", p.velocity_filter_hz)?;
            }
            ControllerConfig::Smc2(p) => {
                check_positive("surface_time_constant_s", p.surface_time_constant_s)?;
                check_positive("boundary_layer_m", p.boundary_layer_m)?;
                check_positive("amplitude_slow_pa", p.amplitude_slow_pa)?;
                check_positive("amplitude_fast_pa", p.amplitude_fast_pa)?;
                if p.amplitude_fast_pa >= p.amplitude_slow_pa {
                    return Err(Error::input(
                        "amplitude_fast_pa",
                        p.amplitude_fast_pa,
                        format!("less than amplitude_slow_pa = {} (eq. 15: β2 < β1)", p.amplitude_slow_pa),
                    ));
                }
                check_positive("switch_velocity_m_s", p.switch_velocity_m_s)?;
                check_positive("velocity_filter_hz", p.velocity_filter_hz)?;
            }
            ControllerConfig::Smc3(p) => {
                check_positive("surface_time_constant_s", p.surface_time_constant_s)?;
                check_positive("boundary_layer_m", p.boundary_layer_m)?;
                check_positive("amplitude_pa", p.amplitude_pa)?;
                check_range("coulomb_estimate_n", p.coulomb_estimate_n, 0.0, 1e6)?;
                check_positive("friction_sign_velocity_m_s", p.friction_sign_velocity_m_s)?;
                check_positive("velocity_filter_hz", p.velocity_filter_hz)?;
            }
            ControllerConfig::Pid(p) => {
                check_range("kp_pa_per_m", p.kp_pa_per_m, 0.0, 1e12)?;
                check_range("ki_pa_per_m_s", p.ki_pa_per_m_s, 0.0, 1e12)?;
                check_range("kd_pa_s_per_m", p.kd_pa_s_per_m, 0.0, 1e12)?;
                check_range("integral_limit_pa", p.integral_limit_pa, 0.0, 1e9)?;
                check_positive("output_limit_pa", p.output_limit_pa)?;
                check_positive("velocity_filter_hz", p.velocity_filter_hz)?;
            }
        }
        Ok(())
    }

    /// The parameters as a TOML file (with `kind`).
    pub fn to_toml_string(&self) -> String {
        let mut table = match self {
            ControllerConfig::Smc1(p) => toml::Table::try_from(p),
            ControllerConfig::Smc2(p) => toml::Table::try_from(p),
            ControllerConfig::Smc3(p) => toml::Table::try_from(p),
            ControllerConfig::Pid(p) => toml::Table::try_from(p),
        }
        .expect("controller parameters serialize");
        table.insert("kind".into(), toml::Value::String(self.kind().into()));
        toml::to_string(&table).expect("serializes")
    }

    /// The controller for a rig.
    pub fn build(&self, rig: &Rig) -> Box<dyn Controller> {
        let k = PlantKnowledge::from_rig(rig);
        match *self {
            ControllerConfig::Smc1(p) => Box::new(Smc1::new(p, k)),
            ControllerConfig::Smc2(p) => Box::new(Smc2::new(p, k)),
            ControllerConfig::Smc3(p) => Box::new(Smc3::new(p, k)),
            ControllerConfig::Pid(p) => Box::new(Pid::new(p, k)),
        }
    }
}

/// SMC I.
#[derive(Debug, Clone)]
pub struct Smc1 {
    pub params: Smc1Params,
    pub plant: PlantKnowledge,
    pub velocity: VelocityEstimator,
}

impl Smc1 {
    pub fn new(params: Smc1Params, plant: PlantKnowledge) -> Self {
        Smc1 { velocity: VelocityEstimator::new(params.velocity_filter_hz, plant.period_s), params, plant }
    }
}

impl Controller for Smc1 {
    fn update(&mut self, m: &Measurement) -> f64 {
        let v = self.velocity.update(m.position_m);
        let p = &self.params;
        let s = (m.position_m - m.setpoint_m) + p.surface_time_constant_s * v;
        let u_prime = -p.amplitude_pa * sat(s / p.boundary_layer_m);
        u_prime - self.plant.feedforward_pa(m.external_force_n, p.force_feedforward)
    }
    fn reset(&mut self) {
        self.velocity.reset();
    }
    fn velocity_estimate(&self) -> f64 {
        self.velocity.velocity_m_s
    }
}

/// SMC II.
#[derive(Debug, Clone)]
pub struct Smc2 {
    pub params: Smc2Params,
    pub plant: PlantKnowledge,
    pub velocity: VelocityEstimator,
}

impl Smc2 {
    pub fn new(params: Smc2Params, plant: PlantKnowledge) -> Self {
        Smc2 { velocity: VelocityEstimator::new(params.velocity_filter_hz, plant.period_s), params, plant }
    }
}

impl Controller for Smc2 {
    fn update(&mut self, m: &Measurement) -> f64 {
        let v = self.velocity.update(m.position_m);
        let p = &self.params;
        let beta = if v.abs() <= p.switch_velocity_m_s { p.amplitude_slow_pa } else { p.amplitude_fast_pa };
        let s = (m.position_m - m.setpoint_m) + p.surface_time_constant_s * v;
        let u_prime = -beta * sat(s / p.boundary_layer_m);
        u_prime - self.plant.feedforward_pa(m.external_force_n, p.force_feedforward)
    }
    fn reset(&mut self) {
        self.velocity.reset();
    }
    fn velocity_estimate(&self) -> f64 {
        self.velocity.velocity_m_s
    }
}

/// SMC III.
#[derive(Debug, Clone)]
pub struct Smc3 {
    pub params: Smc3Params,
    pub plant: PlantKnowledge,
    pub velocity: VelocityEstimator,
}

impl Smc3 {
    pub fn new(params: Smc3Params, plant: PlantKnowledge) -> Self {
        Smc3 { velocity: VelocityEstimator::new(params.velocity_filter_hz, plant.period_s), params, plant }
    }
}

impl Controller for Smc3 {
    fn update(&mut self, m: &Measurement) -> f64 {
        let v = self.velocity.update(m.position_m);
        let p = &self.params;
        let k = &self.plant;
        let a = p.surface_time_constant_s;
        let s = (m.position_m - m.setpoint_m) + a * v;
        // eq. (16) in the e = x − x_d convention: cancel the estimated Coulomb
        // friction (which opposes v) and the a·v̇ inertia term; eq. (18)'s
        // switching part handles what is left, |F_f − F̂_c| < β0′(A1 + A2).
        let friction_term = p.coulomb_estimate_n * sat(v / p.friction_sign_velocity_m_s) / k.control_area_m2;
        let inertia_term = -k.mass_kg / (a * k.control_area_m2) * v;
        let u_prime = friction_term + inertia_term - p.amplitude_pa * sat(s / p.boundary_layer_m);
        u_prime - k.feedforward_pa(m.external_force_n, p.force_feedforward)
    }
    fn reset(&mut self) {
        self.velocity.reset();
    }
    fn velocity_estimate(&self) -> f64 {
        self.velocity.velocity_m_s
    }
}

/// PID baseline.
#[derive(Debug, Clone)]
pub struct Pid {
    pub params: PidParams,
    pub plant: PlantKnowledge,
    pub velocity: VelocityEstimator,
    /// ∫e dt [m s]
    integral_m_s: f64,
}

impl Pid {
    pub fn new(params: PidParams, plant: PlantKnowledge) -> Self {
        Pid {
            velocity: VelocityEstimator::new(params.velocity_filter_hz, plant.period_s),
            params,
            plant,
            integral_m_s: 0.0,
        }
    }
}

impl Controller for Pid {
    fn update(&mut self, m: &Measurement) -> f64 {
        let v = self.velocity.update(m.position_m);
        let p = &self.params;
        let e = m.position_m - m.setpoint_m;
        if p.ki_pa_per_m_s > 0.0 {
            let bound = p.integral_limit_pa / p.ki_pa_per_m_s;
            self.integral_m_s = (self.integral_m_s + e * self.plant.period_s).clamp(-bound, bound);
        }
        let u_prime = -(p.kp_pa_per_m * e + p.ki_pa_per_m_s * self.integral_m_s + p.kd_pa_s_per_m * v);
        u_prime.clamp(-p.output_limit_pa, p.output_limit_pa)
            - self.plant.feedforward_pa(m.external_force_n, p.force_feedforward)
    }
    fn reset(&mut self) {
        self.velocity.reset();
        self.integral_m_s = 0.0;
    }
    fn velocity_estimate(&self) -> f64 {
        self.velocity.velocity_m_s
    }
}

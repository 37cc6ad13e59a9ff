//! Needle–tissue interaction and the needle force sensor, as an external force
//! on the piston (`external::ExternalForce`).
//!
//! **Tissue** (after Okamura, Simone & O'Leary, "Force modeling for needle
//! insertion into soft tissue", IEEE TBME 51(10), 2004): the force on the
//! needle is the sum of three parts, each active in its own phase.
//!
//! ```text
//! d = x − x_s                 tip position past the phantom surface x_s [m]
//! before puncture, d > 0:     F = −(k1 d + k2 d²)              stiffness of the surface (elastic)
//!   puncture when k1 d + k2 d² ≥ F_p; the cut then ends at C = d − δc (the tip is cutting)
//! after puncture, L = clamp(d, 0, thickness):
//!   F = −c L σ − b L v        shaft friction per unit length: Coulomb c with a stick phase, viscous b
//!       − F_c κ               cutting at the tip
//!   σ = clamp(σ + Δx/δf, −1, 1)                 stick → slip over the presliding travel δf
//!   κ = clamp((d − C)/δc, 0, 1); C = max(C, d − δc)  the tip loads the uncut tissue over δc, then
//!                                               cuts it (the cut end C only grows); 0 past thickness
//! ```
//!
//! F is along +x (the insertion direction), so tissue resisting insertion gives
//! F < 0 (docs/conventions.md). The surface springs back at puncture (the
//! stiffness term vanishes), so the force drops from F_p to the cutting plus
//! friction force. On retraction the tip leaves the end of the cut and only
//! friction acts, reversing over 2 δf; the hole stays: advancing again meets
//! friction only until the tip reaches the end of the cut, where cutting
//! resumes (no second puncture).
//!
//! The shaft friction is Okamura's Coulomb-plus-viscous friction per unit
//! length with Karnopp's stick band replaced by its displacement form (Dahl,
//! elasto-plastic): the gel grips the shaft and shears elastically over δf
//! before it slips. At rest the grip keeps its force, so the piston can be held
//! in the tissue against a preload (a velocity band would drop the force to
//! zero whenever the piston stops, which the piston's own stick test makes
//! happen at every step of a staircase). Both σ and κ are play operators of the
//! position: the force is rate-independent apart from b, and every
//! insert–retract cycle dissipates energy.
//!
//! **Sensor** (the paper's Sec. II-B): the ABS frame of the fiber-optic sensor
//! is hysteretic; its reading is a Prandtl–Ishlinskii model of the true force
//! plus Gaussian noise from a seeded SplitMix64 + Box–Muller generator
//! (deterministic), put out as volts (`[hardware.force]`) and sampled by the
//! DAQ's analog input (`[daq]` ai_*); the raw reading is the inverse volt map
//! of that voltage, as the real-time loop computes it (`ForceSensorModel`).
//! Optionally the reading is compensated with the exact PI inverse, started
//! from the state consistent with the frame's (the paper's approach), and that
//! is what the controller's feed-forward receives.
//!
//! Constants and state are apart (`Tissue` / `TissueState`, `ForceSensorModel`
//! / `ForceSensorState`; the states live in `model::Data`). The per-substep
//! path (`Tissue::force`) and the per-tick path (`ForceSensorModel::read`) do
//! not allocate.

use serde::{Deserialize, Serialize};

use crate::error::{check_positive, check_range, Error, Result};
use crate::hysteresis::PlayHysteresis;
use crate::daq::AnalogIn;
use crate::external::ExternalForce;
use crate::hardware::ForceVoltMap;

/// `[tissue]` of a rig file: a phantom (gelatin by default) in front of the needle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TissueParams {
    /// distance from the needle tip at t = 0 (piston.initial_position_m) to the phantom surface [m]
    pub surface_distance_m: f64,
    /// phantom depth along the needle; past it the tip leaves the far side [m]
    pub thickness_m: f64,
    /// linear surface stiffness k1 before puncture [N/m]
    pub stiffness_n_per_m: f64,
    /// quadratic surface stiffness k2 before puncture (Okamura's a2) [N/m²]
    pub stiffness_quadratic_n_per_m2: f64,
    /// force at which the tip punctures the surface, F_p [N]
    pub puncture_force_n: f64,
    /// cutting force at the tip while it advances into uncut tissue, F_c [N]
    pub cutting_force_n: f64,
    /// Coulomb shaft friction per unit inserted length, c [N/m]
    pub friction_n_per_m: f64,
    /// viscous shaft friction per unit inserted length, b [N s/m²]
    pub viscous_friction_n_s_per_m2: f64,
    /// presliding travel δf: the shaft friction goes from stick to full slip over it [m]
    pub friction_presliding_m: f64,
    /// travel δc over which the tip loads uncut tissue up to the cutting force [m]
    pub cutting_presliding_m: f64,
}

/// `[force_sensor]` of a rig file: the needle force sensor's frame hysteresis and noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceSensorParams {
    /// PI play thresholds of the frame, true force → reading, strictly increasing, first 0 [N]
    pub thresholds_n: Vec<f64>,
    /// PI weights, one per threshold, every partial sum > 0 [-]
    pub weights: Vec<f64>,
    /// standard deviation of the Gaussian reading noise [N]
    pub noise_std_n: f64,
    /// seed of the noise generator [-]
    pub seed: u64,
}

/// What the tissue model needs to know of the piston it acts on (the rig
/// builds it: `Rig::piston_context`, `model::Model::piston`), so that this module never sees the rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PistonContext {
    /// `cylinder.stroke_m` [m]
    pub stroke_m: f64,
    /// `piston.initial_position_m` [m]
    pub initial_position_m: f64,
    /// `piston.mass_kg` [kg]
    pub mass_kg: f64,
    /// the plant's substep, 1 / `simulation.substep_hz` [s]
    pub substep_s: f64,
}

impl TissueParams {
    /// Checks every value against the piston it acts on (stroke, start,
    /// mass, substep); names the key.
    pub fn validate(&self, piston: &PistonContext) -> Result<()> {
        let stroke = piston.stroke_m;
        let x0 = piston.initial_position_m;
        check_positive("tissue.surface_distance_m", self.surface_distance_m)?;
        if x0 + self.surface_distance_m >= stroke {
            return Err(Error::input(
                "tissue.surface_distance_m",
                self.surface_distance_m,
                format!(
                    "a distance that puts the surface inside the stroke: below cylinder.stroke_m − piston.initial_position_m = {} m",
                    stroke - x0
                ),
            ));
        }
        check_range("tissue.thickness_m", self.thickness_m, 1e-6, 10.0)?;
        check_range("tissue.stiffness_n_per_m", self.stiffness_n_per_m, 0.0, 1e7)?;
        check_range("tissue.stiffness_quadratic_n_per_m2", self.stiffness_quadratic_n_per_m2, 0.0, 1e10)?;
        if self.stiffness_n_per_m == 0.0 && self.stiffness_quadratic_n_per_m2 == 0.0 {
            return Err(Error::input(
                "tissue.stiffness_n_per_m",
                self.stiffness_n_per_m,
                "a stiffness > 0 (or tissue.stiffness_quadratic_n_per_m2 > 0): the surface must resist the needle",
            ));
        }
        check_range("tissue.puncture_force_n", self.puncture_force_n, 1e-9, 1e4)?;
        check_range("tissue.cutting_force_n", self.cutting_force_n, 0.0, 1e4)?;
        check_range("tissue.friction_n_per_m", self.friction_n_per_m, 0.0, 1e6)?;
        check_range("tissue.viscous_friction_n_s_per_m2", self.viscous_friction_n_s_per_m2, 0.0, 1e8)?;
        check_range("tissue.friction_presliding_m", self.friction_presliding_m, 1e-9, 1.0)?;
        check_range("tissue.cutting_presliding_m", self.cutting_presliding_m, 1e-9, 1.0)?;
        // The force is applied explicitly (from the previous substep's state):
        // keep its stiffness (surface, grip, tip) and its damping well inside
        // the stability limit of the substep h.
        let h = piston.substep_s;
        let m = piston.mass_kg;
        let length = self.thickness_m.min(stroke);
        let k_surface = self.stiffness_n_per_m + 2.0 * self.stiffness_quadratic_n_per_m2 * self.puncture_depth_m();
        let k_grip = self.friction_n_per_m * length / self.friction_presliding_m;
        let k_tip = self.cutting_force_n / self.cutting_presliding_m;
        let limit = 0.04 * m / (h * h); // ω h ≤ 0.2
        if k_surface > limit {
            return Err(Error::input(
                "tissue.stiffness_n_per_m",
                self.stiffness_n_per_m,
                format!("a surface stiffness (up to {k_surface:.3e} N/m at puncture) below {limit:.3e} N/m, sqrt(k/piston.mass_kg) · h ≤ 0.2 for the substep h = {h} s"),
            ));
        }
        if k_grip + k_tip > limit {
            let key = if k_grip >= k_tip { "tissue.friction_presliding_m" } else { "tissue.cutting_presliding_m" };
            let value = if k_grip >= k_tip { self.friction_presliding_m } else { self.cutting_presliding_m };
            return Err(Error::input(
                key,
                value,
                format!(
                    "a travel long enough that the grip stiffness friction_n_per_m · thickness / friction_presliding_m ({k_grip:.3e} N/m) plus cutting_force_n / cutting_presliding_m ({k_tip:.3e} N/m) stays below {limit:.3e} N/m (ω h ≤ 0.2 for the substep h = {h} s)"
                ),
            ));
        }
        if self.viscous_friction_n_s_per_m2 * length * h / m > 0.5 {
            return Err(Error::input(
                "tissue.viscous_friction_n_s_per_m2",
                self.viscous_friction_n_s_per_m2,
                format!("at most {:.3e} N s/m² (b · thickness · h / piston.mass_kg ≤ 0.5)", 0.5 * m / (length * h)),
            ));
        }
        Ok(())
    }

    /// Tip depth at which the surface stiffness reaches the puncture force [m].
    pub fn puncture_depth_m(&self) -> f64 {
        let (k1, k2, f) = (self.stiffness_n_per_m, self.stiffness_quadratic_n_per_m2, self.puncture_force_n);
        if k2 > 0.0 {
            // positive root of k2 d² + k1 d − f = 0, in the cancellation-free form
            2.0 * f / (k1 + (k1 * k1 + 4.0 * k2 * f).sqrt())
        } else {
            f / k1
        }
    }
}

impl ForceSensorParams {
    /// Checks every value; names the key.
    pub fn validate(&self) -> Result<()> {
        self.hysteresis()?;
        check_range("force_sensor.noise_std_n", self.noise_std_n, 0.0, 1e3)?;
        Ok(())
    }

    /// The frame's PI model at rest at zero force, with errors naming the rig keys.
    pub fn hysteresis(&self) -> Result<PlayHysteresis> {
        PlayHysteresis::new(self.thresholds_n.clone(), self.weights.clone()).map_err(|e| match e {
            Error::Input { field, value, allowed } => {
                let field = match field.strip_prefix("thresholds") {
                    Some(rest) => format!("force_sensor.thresholds_n{rest}"),
                    None => format!("force_sensor.{field}"),
                };
                Error::Input { field, value, allowed }
            }
            other => other,
        })
    }
}

/// The phantom's state: everything that changes during a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TissueState {
    /// the surface has been punctured (the hole stays)
    pub punctured: bool,
    /// end of the cut past the surface, C (meaningful once punctured) [m]
    pub cut_end_m: f64,
    /// grip of the gel on the shaft, σ: −1 (slipping outwards) … 1 (slipping inwards) [-]
    pub grip: f64,
    /// tip depth past the surface at the last evaluation (negative: in front of it) [m]
    pub depth_m: f64,
    /// piston position at the last evaluation (NaN before the first) [m]
    pub x_prev_m: f64,
}

impl Default for TissueState {
    fn default() -> Self {
        TissueState { punctured: false, cut_end_m: 0.0, grip: 0.0, depth_m: f64::NAN, x_prev_m: f64::NAN }
    }
}

/// A phantom in front of the needle: its parameters, compiled (the state is a
/// `TissueState`, kept in the run's `model::Data`).
#[derive(Debug, Clone, PartialEq)]
pub struct Tissue {
    /// the parameters
    pub params: TissueParams,
    /// piston position at which the tip touches the surface [m]
    pub surface_m: f64,
}

impl Tissue {
    /// A phantom with its surface at piston position `surface_m`.
    pub fn new(params: TissueParams, surface_m: f64) -> Self {
        Tissue { params, surface_m }
    }

    /// Force on the needle along +x at piston position `x` and velocity `v`;
    /// advances the state `st` (puncture, grip, end of the cut) [N].
    #[inline]
    pub fn force(&self, st: &mut TissueState, x_m: f64, v_m_s: f64) -> f64 {
        let p = &self.params;
        let d = x_m - self.surface_m;
        let dx = if st.x_prev_m.is_nan() { 0.0 } else { x_m - st.x_prev_m };
        st.x_prev_m = x_m;
        st.depth_m = d;
        if !st.punctured {
            if d <= 0.0 {
                return 0.0;
            }
            let elastic = p.stiffness_n_per_m * d + p.stiffness_quadratic_n_per_m2 * d * d;
            if elastic < p.puncture_force_n {
                return -elastic;
            }
            st.punctured = true;
            st.cut_end_m = d - p.cutting_presliding_m;
            st.grip = 0.0;
        } else {
            st.grip = (st.grip + dx / p.friction_presliding_m).clamp(-1.0, 1.0);
        }
        if d <= 0.0 {
            // out of the phantom: the shaft is free, the grip starts afresh
            st.grip = 0.0;
            return 0.0;
        }
        let length = d.min(p.thickness_m);
        let friction = length * (p.friction_n_per_m * st.grip + p.viscous_friction_n_s_per_m2 * v_m_s);
        let mut cutting = 0.0;
        if d < p.thickness_m {
            st.cut_end_m = st.cut_end_m.max(d - p.cutting_presliding_m);
            cutting = p.cutting_force_n * ((d - st.cut_end_m) / p.cutting_presliding_m).clamp(0.0, 1.0);
        }
        -(friction + cutting)
    }
}

/// SplitMix64 with Box–Muller: a small deterministic Gaussian generator.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianNoise {
    state: u64,
    spare: Option<f64>,
}

impl GaussianNoise {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        GaussianNoise { state: seed, spare: None }
    }

    #[inline]
    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1], 53 bits.
    #[inline]
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64)
    }

    /// One standard normal sample.
    #[inline]
    pub fn standard_normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let (u1, u2) = (self.uniform(), self.uniform());
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        self.spare = Some(r * a.sin());
        r * a.cos()
    }
}

/// The needle force sensor, the one model of it (issue 10, item 6), compiled:
///
/// ```text
/// F → frame hysteresis (PI, [force_sensor]) → + noise → volts (volt map, [hardware.force])
///   → AI quantization ([daq] ai_*)   = the voltage the DAQ delivers
///   → force = inverse volt map        = the loop's raw reading (every backend)
///   → exact PI inverse (optional)     = the compensated reading
/// ```
///
/// `simulate` runs the whole chain; the virtual rig runs it up to the voltage
/// it sends, and the real-time loop inverts the volt map of what its backend
/// read (`hardware::ForceVoltMap::newtons`), so a simulated reading equals, bit
/// for bit, what the loop gets from the virtual rig. Without `[force_sensor]`
/// the frame is ideal and noise-free; the volt map and the quantization stay.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceSensorModel {
    /// the frame: true force → reading, at rest at zero force
    frame: PlayHysteresis,
    /// noise standard deviation [N]
    pub noise_std_n: f64,
    /// seed of the noise generator
    pub seed: u64,
    /// `[hardware.force]`: force ↔ sensor volts
    pub volt_map: ForceVoltMap,
    /// the card's analog input the sensor is wired to
    pub ai: AnalogIn,
    /// whether the reading given to the controller is the compensated one (else the raw one)
    pub compensate: bool,
}

/// The force sensor's changing state (in `model::Data`).
#[derive(Debug, Clone, PartialEq)]
pub struct ForceSensorState {
    /// the frame's play operators
    frame: PlayHysteresis,
    /// the exact inverse, consistent with the frame's state: raw reading → force
    compensator: PlayHysteresis,
    noise: GaussianNoise,
    /// the AI voltage at the last reading [V]
    pub last_volts: f64,
    /// reading before compensation at the last reading [N]
    pub last_raw_n: f64,
    /// compensated reading at the last reading [N]
    pub last_compensated_n: f64,
}

impl ForceSensorModel {
    /// The sensor of `[force_sensor]` (`None`: an ideal frame without noise),
    /// read through `volt_map` on the analog input `ai`; `compensate`: the
    /// controller gets the reading compensated with the frame's exact inverse.
    pub fn new(params: Option<&ForceSensorParams>, volt_map: ForceVoltMap, ai: AnalogIn, compensate: bool) -> Result<Self> {
        let (frame, noise_std_n, seed) = match params {
            Some(p) => {
                p.validate()?;
                (p.hysteresis()?, p.noise_std_n, p.seed)
            }
            None => (PlayHysteresis::new(vec![0.0], vec![1.0]).expect("identity model"), 0.0, 0),
        };
        Ok(ForceSensorModel { frame, noise_std_n, seed, volt_map, ai, compensate })
    }

    /// At rest at zero force, the noise generator at its seed.
    pub fn initial_state(&self) -> ForceSensorState {
        ForceSensorState {
            frame: self.frame.clone(),
            compensator: self.frame.inverse(),
            noise: GaussianNoise::new(self.seed),
            last_volts: f64::NAN,
            last_raw_n: f64::NAN,
            last_compensated_n: f64::NAN,
        }
    }

    /// The voltage the DAQ delivers for a sensor output of `reading_n` (volt map, AI quantization) [V].
    #[inline]
    pub fn volts(&self, reading_n: f64) -> f64 {
        self.ai.quantize(self.volt_map.volts(reading_n))
    }

    /// The compensated reading for a raw one: the frame's exact PI inverse,
    /// continued from the state (from rest at zero force at the start) [N].
    #[inline]
    pub fn compensate_reading(&self, st: &mut ForceSensorState, raw_n: f64) -> f64 {
        st.compensator.step(raw_n).expect("finite reading")
    }

    /// One reading of `true_force_n`: the reading the controller gets
    /// (compensated or raw); the volts, the raw and the compensated reading
    /// are kept in the state.
    #[inline]
    pub fn read(&self, st: &mut ForceSensorState, true_force_n: f64) -> f64 {
        if !true_force_n.is_finite() {
            st.last_volts = f64::NAN;
            st.last_raw_n = f64::NAN;
            st.last_compensated_n = f64::NAN;
            return f64::NAN;
        }
        let frame = st.frame.step(true_force_n).expect("finite force");
        let noise = if self.noise_std_n > 0.0 { self.noise_std_n * st.noise.standard_normal() } else { 0.0 };
        st.last_volts = self.volts(frame + noise);
        let raw = self.volt_map.newtons(st.last_volts);
        st.last_raw_n = raw;
        st.last_compensated_n = self.compensate_reading(st, raw);
        if self.compensate {
            st.last_compensated_n
        } else {
            raw
        }
    }
}

/// A needle on the piston, a phantom in front of it and the force sensor
/// between them, compiled (`model::Model::needle`).
#[derive(Debug, Clone, PartialEq)]
pub struct NeedleModel {
    /// the phantom
    pub tissue: Tissue,
    /// the sensor between needle and slider
    pub sensor: ForceSensorModel,
}

/// The needle's changing state: the phantom's and the sensor's (`model::Data::needle`).
#[derive(Debug, Clone, PartialEq)]
pub struct NeedleState {
    pub tissue: TissueState,
    pub sensor: ForceSensorState,
}

impl NeedleModel {
    /// The phantom `tissue` in front of a needle on `piston` (validated
    /// against it), measured by `sensor`.
    pub fn new(tissue: TissueParams, sensor: ForceSensorModel, piston: &PistonContext) -> Result<Self> {
        tissue.validate(piston)?;
        let surface = piston.initial_position_m + tissue.surface_distance_m;
        Ok(NeedleModel { tissue: Tissue::new(tissue, surface), sensor })
    }

    /// An intact phantom, the sensor at rest.
    pub fn initial_state(&self) -> NeedleState {
        NeedleState { tissue: TissueState::default(), sensor: self.sensor.initial_state() }
    }
}

/// A needle model with its own state: a needle insertion to hand to
/// `sim::simulate`, or to drive as an `ExternalForce` on its own.
#[derive(Debug, Clone, PartialEq)]
pub struct NeedleInsertion {
    pub model: NeedleModel,
    pub state: NeedleState,
}

impl NeedleInsertion {
    /// `model` from its initial state.
    pub fn new(model: NeedleModel) -> Self {
        let state = model.initial_state();
        NeedleInsertion { model, state }
    }

    /// Back to an intact phantom and a sensor at rest.
    pub fn reset(&mut self) {
        self.state = self.model.initial_state();
    }
}

impl ExternalForce for NeedleInsertion {
    #[inline]
    fn force(&mut self, _t_s: f64, x_m: f64, v_m_s: f64) -> f64 {
        self.model.tissue.force(&mut self.state.tissue, x_m, v_m_s)
    }

    #[inline]
    fn measure(&mut self, _t_s: f64, true_force_n: f64) -> f64 {
        self.model.sensor.read(&mut self.state.sensor, true_force_n)
    }

    fn raw_reading(&self) -> f64 {
        self.state.sensor.last_raw_n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::ControllerConfig;
    use crate::profile::Profile;
    use crate::rig::Rig;
    use crate::sim::simulate;

    fn rig(overrides: &[(&str, &str)]) -> Rig {
        let o: Vec<(String, String)> = overrides.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Rig::builtin("desai2011", &o).unwrap().unwrap()
    }

    /// The rig's phantom with its own state, driven directly.
    struct Driven {
        params: TissueParams,
        surface_m: f64,
        state: TissueState,
        model: Tissue,
    }

    impl Driven {
        fn force(&mut self, x_m: f64, v_m_s: f64) -> f64 {
            self.model.force(&mut self.state, x_m, v_m_s)
        }
    }

    fn tissue(r: &Rig) -> Driven {
        let p = r.tissue.clone().unwrap();
        let s = r.piston.initial_position_m + p.surface_distance_m;
        Driven { params: p.clone(), surface_m: s, state: TissueState::default(), model: Tissue::new(p, s) }
    }

    /// Drives the tissue kinematically through `path` (positions) at `speed`,
    /// in steps of `dx`; returns (x, v, F) samples.
    fn drive(t: &mut Driven, path: &[f64], dx: f64) -> Vec<(f64, f64, f64)> {
        let speed = 2e-3;
        let mut out = Vec::new();
        let mut x = path[0];
        for w in path.windows(2) {
            let dir = (w[1] - w[0]).signum();
            let n = ((w[1] - w[0]).abs() / dx).round() as usize;
            for _ in 0..n {
                x += dir * dx;
                let v = dir * speed;
                out.push((x, v, t.force(x, v)));
            }
        }
        out
    }

    #[test]
    fn no_force_before_contact_then_stiffness_times_deflection() {
        let r = rig(&[]);
        let mut t = tissue(&r);
        let p = t.params.clone();
        let s = t.surface_m;
        assert!((s - 0.065).abs() < 1e-12, "the phantom sits 65 mm from the needle's start (Fig. 8)");
        for x in [0.0, 0.03, s - 1e-4, s] {
            assert_eq!(t.force(x, 2e-3), 0.0);
        }
        let dp = p.puncture_depth_m();
        for d in [0.1 * dp, 0.5 * dp, 0.9 * dp] {
            let f = t.force(s + d, 2e-3);
            let expect = -(p.stiffness_n_per_m * d + p.stiffness_quadratic_n_per_m2 * d * d);
            assert!((f - expect).abs() < 1e-12, "d = {d}: {f} vs {expect}");
            assert!(!t.state.punctured);
        }
        // elastic before puncture: backing off retraces the same curve, no loss
        let f_back = t.force(s + 0.5 * dp, -2e-3);
        let expect = -(p.stiffness_n_per_m * 0.5 * dp + p.stiffness_quadratic_n_per_m2 * 0.25 * dp * dp);
        assert!((f_back - expect).abs() < 1e-12);
        // with only the linear term it is exactly k · deflection
        let r1 = rig(&[("tissue.stiffness_quadratic_n_per_m2", "0.0")]);
        let mut t1 = tissue(&r1);
        let k = t1.params.stiffness_n_per_m;
        assert!((t1.force(s + 2e-3, 1e-3) + k * 2e-3).abs() < 1e-12);
    }

    #[test]
    fn force_drops_at_puncture_then_friction_grows_with_depth() {
        let r = rig(&[]);
        let mut t = tissue(&r);
        let p = t.params.clone();
        let s = t.surface_m;
        let trace = drive(&mut t, &[s - 1e-3, s + 0.02], 1e-5);
        let ip = trace.iter().enumerate().find(|(k, _)| *k > 0 && trace[*k].2.abs() < trace[*k - 1].2.abs() * 0.9).map(|(k, _)| k).unwrap();
        let (before, after) = (trace[ip - 1].2, trace[ip].2);
        assert!(-before >= 0.99 * p.puncture_force_n - 1e-3, "peak {before} near the puncture force");
        assert!(-after < -before - 0.1, "a drop at puncture: {before} -> {after}");
        assert!((trace[ip].0 - s - p.puncture_depth_m()).abs() < 2e-5);
        // after puncture: friction per unit length grows with depth, plus the cutting force
        let at = |d: f64| trace.iter().find(|(x, _, _)| (*x - (s + d)).abs() < 5e-6).unwrap().2;
        let (f1, f2) = (at(0.012), at(0.018));
        let v = 2e-3;
        let per_m = p.friction_n_per_m + p.viscous_friction_n_s_per_m2 * v;
        assert!((f1 + p.cutting_force_n + per_m * 0.012).abs() < 1e-6, "{f1}");
        assert!(f2 < f1 && ((f1 - f2) - per_m * 0.006).abs() < 1e-6, "friction grows with depth: {f1} -> {f2}");
    }

    #[test]
    fn retraction_is_friction_only_and_the_hole_lets_the_needle_back_in() {
        let r = rig(&[]);
        let mut t = tissue(&r);
        let p = t.params.clone();
        let s = t.surface_m;
        let (df, dc) = (p.friction_presliding_m, p.cutting_presliding_m);
        let per_m = |v: f64| p.friction_n_per_m + p.viscous_friction_n_s_per_m2 * v.abs();
        drive(&mut t, &[s - 1e-3, s + 0.02], 1e-5);
        assert!(t.state.punctured && (t.state.cut_end_m - (0.02 - dc)).abs() < 1e-9);
        let back = drive(&mut t, &[s + 0.02, s + 0.005], 1e-5);
        // the grip reverses over 2 δf, the tip unloads over δc ...
        let mut prev = back[0].2;
        for &(_, _, f) in back.iter().filter(|(x, _, _)| *x > s + 0.02 - 2.0 * df) {
            assert!(f >= prev - 1e-12, "the force rises monotonically through the reversal");
            prev = f;
        }
        // ... then only friction acts, along +x
        for &(x, v, f) in back.iter().filter(|(x, _, _)| *x < s + 0.02 - 2.0 * df - 1e-9) {
            let expect = (x - s) * per_m(v);
            assert!((f - expect).abs() < 1e-9, "retracting: friction only: {f} vs {expect}");
        }
        // fully out, then in again: no stiffness, no puncture peak, no cutting until the end of the cut
        drive(&mut t, &[s + 0.005, s - 0.005], 1e-5);
        let again = drive(&mut t, &[s - 0.005, s + 0.025], 1e-5);
        for &(x, v, f) in &again {
            let d = x - s;
            if d <= 0.0 {
                assert_eq!(f, 0.0);
            } else if d < 0.02 - dc - 1e-9 {
                assert!(f <= 0.0 && -f <= d * per_m(v) + 1e-12, "in the cut hole at {d}: {f} is friction at most");
                if d > df + 1e-9 {
                    assert!((f + d * per_m(v)).abs() < 1e-9, "in the cut hole at {d}: {f}");
                }
            } else if d > 0.02 + 1e-9 {
                let expect = -d * per_m(v) - p.cutting_force_n;
                assert!((f - expect).abs() < 1e-9, "cutting again past the deepest point: {f} vs {expect}");
            }
        }
        assert!((t.state.cut_end_m - (0.025 - dc)).abs() < 1e-9);
    }

    #[test]
    fn an_insert_retract_cycle_dissipates_energy() {
        let r = rig(&[]);
        let mut t = tissue(&r);
        let s = t.surface_m;
        let dx = 1e-5;
        let cycle = drive(&mut t, &[s - 0.005, s + 0.02, s - 0.005], dx);
        // work done by the needle on the tissue: −∮ F dx > 0
        let mut work = 0.0;
        for w in cycle.windows(2) {
            work -= 0.5 * (w[0].2 + w[1].2) * (w[1].0 - w[0].0);
        }
        let p = &t.params;
        // at least the cutting over the depth beyond puncture plus friction both ways
        let cut = p.cutting_force_n * (0.02 - p.puncture_depth_m());
        assert!(work > cut, "work {work} J, cutting alone {cut} J");
        // a second cycle into the same hole: friction only, still dissipative
        let again = drive(&mut t, &[s - 0.005, s + 0.02, s - 0.005], dx);
        let mut w2 = 0.0;
        for w in again.windows(2) {
            w2 -= 0.5 * (w[0].2 + w[1].2) * (w[1].0 - w[0].0);
        }
        assert!(w2 > 0.0 && w2 < work - 0.5 * cut, "{w2} vs {work}");
    }

    #[test]
    fn sensor_hysteresis_is_removed_to_the_ai_resolution_without_noise() {
        let r = rig(&[("force_sensor.noise_std_n", "0.0")]);
        let volt_map = ForceVoltMap { n_per_v: 1.0, offset_v: 0.0 };
        let ai = AnalogIn::new(r.daq.ai_bits, r.daq.ai_min_v, r.daq.ai_max_v);
        let sensor = ForceSensorModel::new(r.force_sensor.as_ref(), volt_map, ai, true).unwrap();
        let mut st = sensor.initial_state();
        // the AI rounds to half an LSB; the inverse PI is a PI with weights
        // 1/w0, −w_i/(S_i S_{i−1}) (S_i the partial sums), so it amplifies a
        // reading error by at most the sum of their magnitudes, 2/w0 − 1/S_n
        let w = &r.force_sensor.as_ref().unwrap().weights;
        let lipschitz = 2.0 / w[0] - 1.0 / w.iter().sum::<f64>();
        let bound = 0.5 * ai.lsb_v * volt_map.n_per_v * lipschitz * (1.0 + 1e-9);
        let (mut max_raw, mut max_comp): (f64, f64) = (0.0, 0.0);
        for k in 0..4000 {
            let f = -0.6 * (k as f64 * 0.003).sin().abs() * (1.0 + 0.3 * (k as f64 * 0.05).sin());
            let c = sensor.read(&mut st, f);
            max_comp = max_comp.max((c - f).abs());
            max_raw = max_raw.max((st.last_raw_n - f).abs());
            // the volts are codes of the card, the raw reading their inverse volt map
            let code = ((st.last_volts - ai.min_v) / ai.lsb_v).round();
            assert_eq!(st.last_volts, ai.volts(code as u32));
            assert_eq!(st.last_raw_n, volt_map.newtons(st.last_volts));
        }
        assert!(max_comp <= bound, "compensated error {max_comp} N, bound {bound} N");
        assert!(max_raw > 0.02, "the frame is hysteretic: raw error up to {max_raw} N");
        // an ideal frame reads the force to the AI resolution
        let ideal = ForceSensorModel::new(None, volt_map, ai, false).unwrap();
        let mut st = ideal.initial_state();
        for f in [-0.3217, 0.0, 1.5, -2.0001] {
            assert!((ideal.read(&mut st, f) - f).abs() <= 0.5 * ai.lsb_v * (1.0 + 1e-9));
        }
        // the AI saturates at its range: the sensor cannot report more
        assert_eq!(ideal.read(&mut st, 50.0), volt_map.newtons(ai.volts(ai.max_code)));
    }

    #[test]
    fn noise_is_deterministic_and_has_the_given_spread() {
        let (mut a, mut b) = (GaussianNoise::new(7), GaussianNoise::new(7));
        let n = 20000;
        let (mut sum, mut sq) = (0.0, 0.0);
        for _ in 0..n {
            let x = a.standard_normal();
            assert_eq!(x.to_bits(), b.standard_normal().to_bits());
            sum += x;
            sq += x * x;
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "mean {mean} var {var}");
    }

    #[test]
    fn bad_parameters_name_the_key() {
        for (key, val) in [
            ("tissue.puncture_force_n", "-1.0"),
            ("tissue.surface_distance_m", "0.2"),
            ("tissue.friction_presliding_m", "1e-12"),
            ("tissue.cutting_presliding_m", "1e-8"),
            ("tissue.viscous_friction_n_s_per_m2", "1e7"),
            ("tissue.stiffness_n_per_m", "nan"),
            ("force_sensor.noise_std_n", "-0.1"),
            ("force_sensor.weights", "[0.5, -0.6, 0.1, 0.0, 0.0]"),
            ("force_sensor.thresholds_n", "[0.1, 0.2, 0.3, 0.4, 0.5]"),
        ] {
            let o = vec![(key.to_string(), val.to_string())];
            let err = Rig::from_toml_str(crate::rig::DESAI2011_TOML, &o).unwrap_err().to_string();
            assert!(err.contains(key), "{key}: {err}");
        }
    }

    fn insertion_rms(ff: bool) -> (f64, f64, f64) {
        let r = rig(&[]);
        let mut cfg = ControllerConfig::builtin("smc1").unwrap().unwrap();
        cfg.estimator.force_feedforward = ff;
        let mut c = cfg.build(&r);
        let mut needle = r.needle_insertion(true).unwrap();
        let run = simulate(&r, c.as_mut(), &Profile::insertion(), Some(&mut needle)).unwrap();
        let inside: Vec<_> = run.samples.iter().filter(|s| s.force_external_n != 0.0).collect();
        let rms = |f: &dyn Fn(&&crate::sim::Sample) -> f64| (inside.iter().map(|s| f(s).powi(2)).sum::<f64>() / inside.len() as f64).sqrt();
        (
            rms(&|s| s.position_m - s.setpoint_m),
            rms(&|s| s.force_raw_n - s.force_external_n),
            rms(&|s| s.force_measured_n - s.force_external_n),
        )
    }

    #[test]
    fn closed_loop_insertion_compensation_and_feedforward_help() {
        let (pos_ff, raw, comp) = insertion_rms(true);
        let (pos_no_ff, _, _) = insertion_rms(false);
        eprintln!("force RMS error raw {raw:.5} N, compensated {comp:.5} N; position RMS error FF {pos_ff:.3e} m, no FF {pos_no_ff:.3e} m");
        assert!(raw > 5.0 * comp, "force RMS error raw {raw} N, compensated {comp} N");
        assert!(pos_ff < pos_no_ff, "position RMS error with FF {pos_ff} m, without {pos_no_ff} m");
    }
}

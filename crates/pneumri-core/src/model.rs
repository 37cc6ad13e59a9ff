//! The compiled model and the run's changing data (MuJoCo's `mjModel` /
//! `mjData`): `Model::compile(&Rig)` is the one place that checks the rig
//! across its sections and builds every component from its own section —
//! the plant (valve, line, chamber, piston, friction), the DAQ's command path,
//! the force sensor, the needle and phantom, the `[hardware]` settings and what
//! a controller knows of the plant. The component modules take only their own
//! parameters; none of them sees the whole rig.
//!
//! `Data` holds everything that changes during a run: the plant's state
//! (time, substep count, piston, channels, friction memory and its
//! random-number draws), the phantom's state and the force sensor's (its
//! play operators and its noise generator). The tick (`step`) reads a
//! `Model` and advances a `Data`; a run starts from `Model::initial_data`.

use crate::controller::{Controller, ControllerConfig, PlantKnowledge};
use crate::daq::{AnalogIn, AnalogOut, CommandPath, ValveMap};
use crate::error::{Error, Result};
use crate::friction::{Bristle, Friction, FrictionLaw};
use crate::hardware::HardwareSettings;
use crate::line::LineConstants;
use crate::needle::{ForceSensorModel, NeedleInsertion, NeedleModel, NeedleState, PistonContext};
use crate::plant::{Plant, PlantState};
use crate::pressure::{Cascade, LeadLag};
use crate::rig::Rig;

/// Everything constant about one run, compiled from a validated rig.
#[derive(Debug, Clone)]
pub struct Model {
    /// the plant's constants (valve, line, chamber, piston, friction, encoder, command path)
    pub plant: Plant,
    /// what a force model acting on the piston needs to know of it
    pub piston: PistonContext,
    /// the force sensor: frame hysteresis, noise, volt map, AI quantization
    /// (the raw reading: `with_needle` chooses compensation)
    pub force_sensor: ForceSensorModel,
    /// the needle and phantom of a needle insertion run (None: no external force)
    pub needle: Option<NeedleModel>,
    /// the typed `[hardware]` section
    pub hardware: HardwareSettings,
    /// what a controller built for this rig knows of its plant
    pub knowledge: PlantKnowledge,
    /// the rig's friction (eq. 9 and its position map), as a controller may know it
    pub friction: Friction,
    /// the rig's `[tissue]`, for `with_needle`
    tissue: Option<crate::needle::TissueParams>,
}

/// Everything that changes during a run.
#[derive(Debug, Clone)]
pub struct Data {
    /// time, substeps, piston, channels, friction memory and its random draws
    pub plant: PlantState,
    /// the phantom's and the force sensor's state (with `Model::needle`)
    pub needle: Option<NeedleState>,
}

impl Data {
    /// Simulated time [s].
    #[inline]
    pub fn t_s(&self) -> f64 {
        self.plant.t_s
    }
}

impl Model {
    /// Checks `rig` (every section, then across sections) and compiles it.
    pub fn compile(rig: &Rig) -> Result<Model> {
        rig.validate()?;
        let hardware = rig.hardware_settings()?;
        let ai = AnalogIn::new(rig.daq.ai_bits, rig.daq.ai_min_v, rig.daq.ai_max_v);
        let force_sensor = ForceSensorModel::new(rig.force_sensor.as_ref(), hardware.force.volt_map(), ai, false)?;
        Ok(Model {
            plant: compile_plant(rig),
            piston: rig.piston_context(),
            force_sensor,
            needle: None,
            hardware,
            knowledge: compile_knowledge(rig),
            friction: rig.friction.clone(),
            tissue: rig.tissue.clone(),
        })
    }

    /// The needle meeting the rig's `[tissue]` phantom, measured by the force
    /// sensor; `compensate_hysteresis`: the controller gets the reading
    /// compensated with the exact inverse of the frame hysteresis. Error if the
    /// rig has no `[tissue]`.
    pub fn needle_model(&self, compensate_hysteresis: bool) -> Result<NeedleModel> {
        let params = self.tissue.clone().ok_or_else(|| {
            Error::input("tissue", "no [tissue] section in the rig", "a rig with a [tissue] section (e.g. desai2011) to simulate needle insertion")
        })?;
        let mut sensor = self.force_sensor.clone();
        sensor.compensate = compensate_hysteresis;
        NeedleModel::new(params, sensor, &self.piston)
    }

    /// This model with the needle and phantom in it (`needle_model`).
    pub fn with_needle(mut self, compensate_hysteresis: bool) -> Result<Model> {
        self.needle = Some(self.needle_model(compensate_hysteresis)?);
        Ok(self)
    }

    /// The controller `cfg` built for this model's plant.
    pub fn build_controller(&self, cfg: &ControllerConfig) -> Box<dyn Controller> {
        cfg.build_for(self.knowledge, &self.friction, self.plant.count_m)
    }

    /// The data at t = 0: the plant at rest at its initial position, an intact
    /// phantom, the sensor at rest.
    pub fn initial_data(&self) -> Data {
        Data { plant: self.plant.initial_state(), needle: self.needle.as_ref().map(NeedleModel::initial_state) }
    }
}

/// The plant's constants from a validated rig.
fn compile_plant(rig: &Rig) -> Plant {
    let cascade = Cascade {
        valve: LeadLag { pole_rad_s: rig.valve.pole_rad_s, hf_gain: rig.valve.hf_gain },
        line: LeadLag { pole_rad_s: rig.line.pole_rad_s, hf_gain: rig.line.hf_gain },
    };
    let substep_decay = cascade.decay(1.0 / rig.simulation.substep_hz);
    let f = &rig.friction;
    Plant {
        lines: LineConstants { cascade, delay_s: rig.line.delay_s, substep_decay, atmospheric_pa: rig.supply.atmospheric_pa },
        substep_decay,
        mass_kg: rig.piston.mass_kg,
        cap_area_m2: rig.cylinder.cap_area_m2,
        rod_side_area_m2: rig.cylinder.rod_side_area_m2,
        stroke_m: rig.cylinder.stroke_m,
        nominal_pa: rig.nominal_gauge_pa(),
        friction: FrictionLaw {
            coulomb_n: f.coulomb_n,
            viscous_n_s_per_m: f.viscous_n_s_per_m,
            stribeck_n: f.stribeck_n,
            stribeck_velocity_m_s: f.stribeck_velocity_m_s,
        },
        friction_position_m: f.position_m.clone(),
        friction_scale: f.scale.clone(),
        stick_velocity_m_s: f.stick_velocity_m_s,
        friction_model: f.model,
        bristle: Bristle { stiffness_n_per_m: f.bristle_stiffness_n_per_m, damping_n_s_per_m: f.bristle_damping_n_s_per_m },
        breakaway_spread: f.breakaway_spread,
        valve_deadband_pa: rig.valve.deadband_pa,
        valve_orifice: rig.valve.orifice().expect("the valve section was validated with the rig"),
        valve_hysteresis_pa: rig.valve.hysteresis_pa,
        pressure_noise_pa: rig.supply.pressure_noise_pa,
        seed: rig.simulation.seed,
        cascade,
        delay_s: rig.line.delay_s,
        dt_s: 1.0 / rig.simulation.substep_hz,
        substeps: rig.substeps_per_tick(),
        period_s: 1.0 / rig.control.rate_hz,
        count_m: rig.encoder.count_m,
        command_path: compile_command_path(rig),
        initial_position_m: rig.piston.initial_position_m,
        balanced_pa: rig.balanced_pressures_pa(),
        line_model: rig.line.model,
        line_params: rig.distributed_line_params(),
        atmospheric_pa: rig.supply.atmospheric_pa,
        cap_dead_volume_m3: rig.cylinder.cap_dead_volume_m3,
        rod_dead_volume_m3: rig.cylinder.rod_dead_volume_m3,
        stepping: rig.simulation.stepping,
    }
}

/// What a controller knows of a rig's plant.
fn compile_knowledge(rig: &Rig) -> PlantKnowledge {
    PlantKnowledge {
        mass_kg: rig.piston.mass_kg,
        control_area_m2: rig.control_area_m2(),
        rod_bias_force_n: rig.rod_bias_force_n(),
        period_s: 1.0 / rig.control.rate_hz,
        cascade: Cascade {
            valve: LeadLag { pole_rad_s: rig.valve.pole_rad_s, hf_gain: rig.valve.hf_gain },
            line: LeadLag { pole_rad_s: rig.line.pole_rad_s, hf_gain: rig.line.hf_gain },
        },
        line_delay_s: rig.line.delay_s,
        line_front_delay_s: if rig.line.model == crate::line::LineModel::Distributed { distributed_half_rise_s(rig) } else { None },
    }
}

/// Pressure step of the half-rise computation [Pa]: small against the 377 kPa
/// operating point, so the response is the linear one.
const HALF_RISE_STEP_PA: f64 = 1000.0;
/// Length of the computed response [s]: the front arrives within L/c ≈ 26 ms
/// (9 m line); 0.2 s also covers a line several times longer.
const HALF_RISE_DURATION_S: f64 = 0.2;

/// The first time the distributed line's chamber pressure (cap side, piston at
/// mid-stroke, nominal pressure) reaches half of a valve command step [s].
fn distributed_half_rise_s(rig: &Rig) -> Option<f64> {
    let params = rig.distributed_line_params();
    let dt = 0.9 * crate::line_distributed::time_step_limit(&params).ok()?;
    let mean_abs_pa = rig.nominal_gauge_pa() + rig.supply.atmospheric_pa;
    let volume_m3 = rig.cylinder.cap_area_m2 * 0.5 * rig.cylinder.stroke_m + rig.cylinder.cap_dead_volume_m3;
    let (t, y) = crate::line::distributed_step_response(
        &params, mean_abs_pa, volume_m3, HALF_RISE_STEP_PA, None, HALF_RISE_DURATION_S, dt, 1e-4,
    )
    .ok()?;
    t.iter().zip(&y).find(|(_, &yk)| yk >= 0.5).map(|(&tk, _)| tk)
}

/// The valve range and the card's analog output of a rig.
fn compile_command_path(rig: &Rig) -> CommandPath {
    CommandPath {
        valve: ValveMap { full_scale_v: rig.valve.full_scale_v, max_pressure_pa: rig.valve.max_pressure_pa },
        ao: AnalogOut::new(rig.daq.ao_bits, rig.daq.ao_min_v, rig.daq.ao_max_v),
    }
}

// ---- The old entry points, kept for their callers: thin wrappers. ----

impl Plant {
    /// Compiles a validated rig into plant constants (`Model::compile(rig)?.plant`).
    pub fn new(rig: &Rig) -> Result<Plant> {
        rig.validate()?;
        Ok(compile_plant(rig))
    }
}

impl CommandPath {
    /// The rig's valve range and DAQ analog output (`Model::plant.command_path`).
    pub fn from_rig(rig: &Rig) -> Self {
        compile_command_path(rig)
    }
}

impl ValveMap {
    /// The rig's valve command map (`valve.full_scale_v`, `valve.max_pressure_pa`).
    pub fn from_rig(rig: &Rig) -> Self {
        compile_command_path(rig).valve
    }
}

impl PlantKnowledge {
    /// What a controller knows of `rig`'s plant (`Model::knowledge`).
    pub fn from_rig(rig: &Rig) -> Self {
        compile_knowledge(rig)
    }
}

impl ControllerConfig {
    /// The controller for a rig (`Model::build_controller`, without checking the rig again).
    pub fn build(&self, rig: &Rig) -> Box<dyn Controller> {
        self.build_for(compile_knowledge(rig), &rig.friction, rig.encoder.count_m)
    }
}

impl Rig {
    /// The needle meeting this rig's `[tissue]` phantom, with its own state
    /// (`Model::needle_model`). Error if the rig has no `[tissue]`.
    pub fn needle_insertion(&self, compensate_hysteresis: bool) -> Result<NeedleInsertion> {
        Ok(NeedleInsertion::new(Model::compile(self)?.needle_model(compensate_hysteresis)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::ControllerConfig;
    use crate::profile::Profile;
    use crate::sim::{simulate, simulate_model};

    fn desai(overrides: &[(&str, &str)]) -> Rig {
        let o: Vec<(String, String)> = overrides.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Rig::builtin("desai2011", &o).unwrap().unwrap()
    }

    #[test]
    fn the_model_holds_no_run_state_all_of_it_is_in_data() {
        // the same compiled model, run twice from fresh data, gives the same
        // trace bit for bit; the data a run leaves behind is not the initial one
        let rig = desai(&[]);
        let model = Model::compile(&rig).unwrap().with_needle(true).unwrap();
        let cfg = ControllerConfig::builtin("smc1").unwrap().unwrap();
        let profile = Profile::insertion();
        let run = |data: &mut Data| {
            let mut c = cfg.build(&rig);
            simulate_model(&model, data, c.as_mut(), &profile, true).unwrap().samples
        };
        let mut first = model.initial_data();
        let a = run(&mut first);
        let b = run(&mut model.initial_data());
        assert!(a.iter().zip(&b).all(|(x, y)| x.values().map(f64::to_bits) == y.values().map(f64::to_bits)));
        let needle = first.needle.as_ref().unwrap();
        assert!(needle.tissue.punctured, "the run punctured the phantom, in its data");
        assert!(first.t_s() > 0.0 && first.plant.substep > 0);
        assert!(!model.initial_data().needle.unwrap().tissue.punctured);
        // and `simulate` of the rig is the compiled model's run
        let mut c = cfg.build(&rig);
        let mut n = rig.needle_insertion(true).unwrap();
        let s = simulate(&rig, c.as_mut(), &profile, Some(&mut n)).unwrap().samples;
        assert!(a.iter().zip(&s).all(|(x, y)| x.values().map(f64::to_bits) == y.values().map(f64::to_bits)));
        assert_eq!(n.state, *needle, "simulate hands the needle's final state back");
    }

    #[test]
    fn compile_checks_across_sections_and_a_needle_needs_a_phantom() {
        let mut rig = desai(&[]);
        rig.simulation.substep_hz = 750.0; // not a multiple of the 500 Hz control rate
        let err = Model::compile(&rig).unwrap_err().to_string();
        assert!(err.contains("simulation.substep_hz") && err.contains("750"), "{err}");
        let mut rig = desai(&[]);
        rig.tissue = None;
        let err = Model::compile(&rig).unwrap().with_needle(true).unwrap_err().to_string();
        assert!(err.contains("tissue"), "{err}");
    }

    #[test]
    fn the_force_sensor_reads_through_the_volt_map_and_the_analog_input() {
        // 14 bits over ±10 V at 0.5 N/V: a code is 0.5 · 20/16384 N = 0.61 mN
        let rig = desai(&[("hardware.force.n_per_v", "0.5"), ("hardware.force.offset_v", "1.0"), ("force_sensor.noise_std_n", "0.0")]);
        let model = Model::compile(&rig).unwrap();
        let s = &model.force_sensor;
        let lsb = 20.0 / 16384.0;
        let mut st = s.initial_state();
        let code_of = |v: f64| (v + 10.0) / lsb;
        let half_code_n = 0.5 * lsb * 0.5;
        // at rest and unloaded the frame reads 0 N: 1 V out, rounded to a code of the card
        let f0 = s.read(&mut st, 0.0);
        assert!((st.last_volts - 1.0).abs() <= 0.5 * lsb && f0.abs() <= half_code_n + 1e-15, "{} V, {f0} N", st.last_volts);
        assert_eq!(code_of(st.last_volts), code_of(st.last_volts).round());
        // −1 N on a frame at rest: each play operator of threshold r gives −1 + r,
        // so the frame reads Σ w_i (r_i − 1)
        let p = rig.force_sensor.as_ref().unwrap();
        let frame: f64 = p.weights.iter().zip(&p.thresholds_n).map(|(w, r)| w * (r - 1.0)).sum();
        let raw = s.read(&mut st, -1.0);
        assert!((raw - frame).abs() <= half_code_n + 1e-12, "{raw} vs {frame}");
        assert_eq!(raw, (st.last_volts - 1.0) * 0.5, "the raw reading is the inverse volt map of the card's volts");
        let code = code_of(st.last_volts);
        assert!((code - code.round()).abs() < 1e-9, "a card code: {code}");
    }
}

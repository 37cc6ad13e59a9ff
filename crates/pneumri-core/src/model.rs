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

use crate::controller::PlantKnowledge;
use crate::daq::{AnalogIn, AnalogOut, CommandPath, ValveMap};
use crate::error::{Error, Result};
use crate::friction::{Bristle, FrictionLaw};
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
            knowledge: PlantKnowledge::from_rig(rig),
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
    }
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

impl Rig {
    /// The needle meeting this rig's `[tissue]` phantom, with its own state
    /// (`Model::needle_model`). Error if the rig has no `[tissue]`.
    pub fn needle_insertion(&self, compensate_hysteresis: bool) -> Result<NeedleInsertion> {
        Ok(NeedleInsertion::new(Model::compile(self)?.needle_model(compensate_hysteresis)?))
    }
}

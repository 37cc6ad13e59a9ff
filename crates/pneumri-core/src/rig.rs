//! The rig description: every physical parameter of one pneumatic robot.
//!
//! A `Rig` is parsed from TOML (SI units, the unit in each key's name), with
//! optional `key=value` overrides, and validated once; after that it is never
//! changed. Unknown keys, wrong types and out-of-range values are rejected with
//! the dotted key, the value and what is allowed.
//!
//! `Rig` is the serde composition of the sections (each section's struct and
//! its own checks live in its component's module) plus the checks across
//! sections (`validate`); `model::Model::compile` builds the components.
//!
//! Optional sections: `[tissue]` (a phantom for needle insertion runs) and
//! `[force_sensor]` (the needle force sensor), see `needle.rs`; a rig file
//! without them still parses, and then has no phantom and an ideal sensor.
//!
//! Pressure convention: `supply.pressure_reference` says whether
//! `supply.nominal_pa` is gauge or absolute. Inside the simulator chamber and
//! valve pressures are gauge (the valve map is gauge); the distributed line
//! model adds `supply.atmospheric_pa` where it needs absolute pressure.

use serde::{Deserialize, Serialize};

pub use crate::error::check_span;
use crate::error::{check_range, Error, Result};
pub use crate::daq::{Daq, Encoder};
pub use crate::friction::{interp_clamped, Friction};
pub use crate::line_distributed::Air;
pub use crate::plant::{Cylinder, Piston, PressureReference, Supply, Valve};
pub use crate::line::LineModel;
pub use crate::parse::{apply_override, deserialize_table};

/// The built-in rig of the paper (Yang, Tan, McMillan, Gullapalli, Desai).
pub const DESAI2011_TOML: &str = include_str!("../../../rigs/desai2011.toml");

/// The paper's rig made harder: LuGre friction with a breakaway spread, valve
/// dead band and hysteresis, pressure noise (docs/rig.md, "desai2011-stress").
pub const DESAI2011_STRESS_TOML: &str = include_str!("../../../rigs/desai2011-stress.toml");

/// Names of the built-in rigs, usable instead of a path.
pub const BUILTIN_RIGS: &[&str] = &["desai2011", "desai2011-stress"];

/// The text of a built-in rig file, by name.
pub fn builtin_rig_toml(name: &str) -> Option<&'static str> {
    match name {
        "desai2011" => Some(DESAI2011_TOML),
        "desai2011-stress" => Some(DESAI2011_STRESS_TOML),
        _ => None,
    }
}

/// One pneumatic robot: all its constant parameters, SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rig {
    /// short name of the rig, used in outputs
    pub name: String,
    /// free-text description
    #[serde(default)]
    pub description: String,
    pub piston: Piston,
    pub cylinder: Cylinder,
    pub supply: Supply,
    pub valve: Valve,
    pub line: Line,
    pub friction: Friction,
    pub encoder: Encoder,
    pub daq: Daq,
    pub control: Control,
    pub simulation: Simulation,
    pub air: Air,
    /// a phantom in front of the needle (needle insertion runs); none: no tissue
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tissue: Option<crate::needle::TissueParams>,
    /// the needle force sensor (frame hysteresis, noise); none: an ideal sensor
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force_sensor: Option<crate::needle::ForceSensorParams>,
    /// backend settings for the real-time runner, as written in the file; the
    /// core validates them at load (`hardware::HardwareSettings`, typed) and
    /// never acts on them
    #[serde(default)]
    pub hardware: toml::Table,
}







/// The two transmission lines (identical).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Line {
    /// line model used by the plant
    pub model: LineModel,
    /// tube length [m]
    pub length_m: f64,
    /// tube inner diameter [m]
    pub inner_diameter_m: f64,
    /// eq. (5) transport delay τ [s]
    pub delay_s: f64,
    /// eq. (5) pole p [rad/s]
    pub pole_rad_s: f64,
    /// eq. (5) high-frequency gain g [-]
    pub hf_gain: f64,
    /// finite-volume cells per line for the distributed model [-]
    pub cells: usize,
    /// polytropic index of the chamber air for the distributed model (1 = isothermal) [-]
    pub polytropic_index: f64,
}




/// The controller's sampling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Control {
    /// control rate [Hz]
    pub rate_hz: f64,
}

/// The simulator's integration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    /// plant integration rate; an integer multiple of `control.rate_hz` [Hz]
    pub substep_hz: f64,
    /// seed of the plant's random effects (pressure noise, breakaway spread):
    /// the same seed gives bit-identical runs
    #[serde(default)]
    pub seed: u64,
    /// "event" (stuck stretches in one exact step, the same trace) or "fixed" (every substep)
    #[serde(default)]
    pub stepping: crate::plant::Stepping,
}



impl Rig {
    /// Parses and validates a rig from TOML text, after applying `overrides`
    /// (`("section.key", "value")`, the value in TOML syntax; a bare word that is
    /// not valid TOML is taken as a string).
    pub fn from_toml_str(text: &str, overrides: &[(String, String)]) -> Result<Rig> {
        let mut table: toml::Table =
            text.parse().map_err(|e: toml::de::Error| Error::Parse(format!("rig file: {e}")))?;
        for (key, value) in overrides {
            apply_override(&mut table, key, value)?;
        }
        let rig: Rig = deserialize_table(table, "rig")?;
        rig.validate()?;
        Ok(rig)
    }

    /// A built-in rig by name, or `None`.
    pub fn builtin(name: &str, overrides: &[(String, String)]) -> Option<Result<Rig>> {
        builtin_rig_toml(name).map(|t| Rig::from_toml_str(t, overrides))
    }

    /// The rig as TOML text (round-trips through `from_toml_str`).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a validated rig serializes")
    }

    /// Checks every value; the first violation is returned, naming its key.
    pub fn validate(&self) -> Result<()> {
        // Each section checks its own values in its module (`Piston::validate`,
        // `Friction::validate`, …; upper bounds in docs/rig.md, Limits); what is
        // left here is the one cross-section check of the rig.
        self.piston.validate()?;
        self.cylinder.validate()?;
        let c = &self.cylinder;
        check_range("piston.initial_position_m", self.piston.initial_position_m, 0.0, c.stroke_m)?;

        self.supply.validate()?;
        let pn = self.nominal_gauge_pa();
        if !(pn > 0.0) {
            return Err(Error::input(
                "supply.nominal_pa",
                self.supply.nominal_pa,
                "above atmospheric pressure when supply.pressure_reference = \"absolute\"",
            ));
        }
        let v = &self.valve;
        v.validate()?;
        if pn >= v.max_pressure_pa {
            return Err(Error::input(
                "supply.nominal_pa",
                self.supply.nominal_pa,
                format!("a nominal pressure inside the valve range (below valve.max_pressure_pa = {} Pa gauge)", v.max_pressure_pa),
            ));
        }
        let l = &self.line;
        check_range("line.length_m", l.length_m, 1e-3, 1e3)?;
        check_range("line.inner_diameter_m", l.inner_diameter_m, 1e-4, 0.1)?;
        check_range("line.delay_s", l.delay_s, 0.0, 10.0)?;
        check_span("line.pole_rad_s", l.pole_rad_s, 1e6)?;
        check_range("line.hf_gain", l.hf_gain, 0.0, 1.0)?;
        if l.cells < 2 || l.cells > crate::line_distributed::MAX_CELLS {
            return Err(Error::input("line.cells", l.cells, format!("an integer from 2 to {}", crate::line_distributed::MAX_CELLS)));
        }
        check_range("line.polytropic_index", l.polytropic_index, 1.0, self.air.gamma.max(1.0))?;

        self.friction.validate()?;
        self.encoder.validate()?;
        self.daq.validate()?;
        let d = &self.daq;
        if v.full_scale_v > d.ao_max_v || d.ao_min_v > 0.0 {
            return Err(Error::input(
                "valve.full_scale_v",
                v.full_scale_v,
                format!("a voltage the DAQ can output: [0, daq.ao_max_v = {}]", d.ao_max_v),
            ));
        }

        let rate = check_range("control.rate_hz", self.control.rate_hz, 1.0, 100_000.0)?;
        let sub = check_range("simulation.substep_hz", self.simulation.substep_hz, 1.0, 10_000_000.0)?;
        if sub < rate {
            return Err(Error::input(
                "control.rate_hz",
                rate,
                format!("at most simulation.substep_hz = {sub} Hz"),
            ));
        }
        let ratio = sub / rate;
        if (ratio - ratio.round()).abs() > 1e-9 * ratio {
            return Err(Error::input(
                "simulation.substep_hz",
                sub,
                format!("an integer multiple of control.rate_hz = {rate} Hz"),
            ));
        }
        self.air.validate()?;
        if self.line.model == LineModel::Distributed {
            let params = self.distributed_line_params();
            params.validate()?;
            crate::line_distributed::check_time_step(&params, 1.0 / sub, self.valve.max_pressure_pa + self.supply.atmospheric_pa)?;
        }
        if let Some(t) = &self.tissue {
            t.validate(&self.piston_context())?;
        }
        if let Some(f) = &self.force_sensor {
            f.validate()?;
        }
        // `[hardware]` too, so that `simulate` rejects what `run` rejects
        self.hardware_settings()?;
        Ok(())
    }

    /// What a force model acting on the piston needs to know of it.
    pub fn piston_context(&self) -> crate::needle::PistonContext {
        crate::needle::PistonContext {
            stroke_m: self.cylinder.stroke_m,
            initial_position_m: self.piston.initial_position_m,
            mass_kg: self.piston.mass_kg,
            substep_s: 1.0 / self.simulation.substep_hz,
        }
    }

    /// The typed, validated `[hardware]` section (defaults for what is not given).
    pub fn hardware_settings(&self) -> Result<crate::hardware::HardwareSettings> {
        crate::hardware::HardwareSettings::from_table(&self.hardware, self.cylinder.stroke_m)
    }

    /// Nominal chamber pressure, gauge [Pa].
    pub fn nominal_gauge_pa(&self) -> f64 {
        match self.supply.pressure_reference {
            PressureReference::Gauge => self.supply.nominal_pa,
            PressureReference::Absolute => self.supply.nominal_pa - self.supply.atmospheric_pa,
        }
    }

    /// Rod area Ar = A1 − A2 [m²].
    pub fn rod_area_m2(&self) -> f64 {
        self.cylinder.cap_area_m2 - self.cylinder.rod_side_area_m2
    }

    /// A1 + A2, the area the pressure deviation u acts on [m²].
    pub fn control_area_m2(&self) -> f64 {
        self.cylinder.cap_area_m2 + self.cylinder.rod_side_area_m2
    }

    /// The constant force of the nominal pressures on the rod, Pn,gauge · Ar [N]
    /// (with gauge pressures the atmosphere cancels on the rod side).
    pub fn rod_bias_force_n(&self) -> f64 {
        self.nominal_gauge_pa() * self.rod_area_m2()
    }

    /// Chamber pressures (P1, P2) that hold the piston with zero net force at
    /// the operating point: P1 = Pn − u_b, P2 = Pn + u_b, u_b = Pn·A_r/(A1 + A2)
    /// (u′ = 0 in eq. 8), gauge [Pa].
    pub fn balanced_pressures_pa(&self) -> [f64; 2] {
        let u_b = self.rod_bias_force_n() / self.control_area_m2();
        let pn = self.nominal_gauge_pa();
        [pn - u_b, pn + u_b]
    }

    /// Plant substeps per control period.
    pub fn substeps_per_tick(&self) -> usize {
        (self.simulation.substep_hz / self.control.rate_hz).round() as usize
    }

    /// Parameters of one distributed line (`line.model = "distributed"`).
    pub fn distributed_line_params(&self) -> crate::line_distributed::LineParams {
        crate::line_distributed::LineParams {
            length_m: self.line.length_m,
            inner_diameter_m: self.line.inner_diameter_m,
            cells: self.line.cells,
            gas_constant_j_kg_k: self.air.gas_constant_j_kg_k,
            temperature_k: self.air.temperature_k,
            viscosity_pa_s: self.air.viscosity_pa_s,
            polytropic_index: self.line.polytropic_index,
            friction: true,
            heat_capacity_ratio: self.air.gamma,
            prandtl_number: self.air.prandtl_number,
        }
    }

    /// Friction scale factor at position `x` (piecewise linear, held beyond the ends).
    pub fn friction_scale(&self, x: f64) -> f64 {
        self.friction.factor_at(x)
    }
}



#[cfg(test)]
mod tests {
    use super::*;

    fn desai() -> Rig {
        Rig::builtin("desai2011", &[]).unwrap().unwrap()
    }

    #[test]
    fn builtin_rig_has_the_papers_values() {
        let rig = desai();
        assert_eq!(rig.piston.mass_kg, 0.675);
        assert_eq!(rig.line.delay_s, 0.0265);
        assert_eq!(rig.valve.pole_rad_s, 50.0);
        assert!((rig.cylinder.stroke_m - 0.1524).abs() < 1e-12);
        // 40 psi gauge on a 16 mm Airpel rod: Pn * Ar = 275.8 kPa * 20 mm² = 5.5 N
        assert!((rig.rod_bias_force_n() - 275.8e3 * 2.0e-5).abs() < 1e-9);
    }

    #[test]
    fn round_trips_through_toml() {
        let rig = desai();
        let again = Rig::from_toml_str(&rig.to_toml_string(), &[]).unwrap();
        assert_eq!(rig, again);
    }

    #[test]
    fn overrides_apply_and_unknown_keys_fail() {
        let o = vec![("piston.mass_kg".to_string(), "0.8".to_string())];
        let rig = Rig::from_toml_str(DESAI2011_TOML, &o).unwrap();
        assert_eq!(rig.piston.mass_kg, 0.8);
        let bad = vec![("piston.mass".to_string(), "0.8".to_string())];
        let err = Rig::from_toml_str(DESAI2011_TOML, &bad).unwrap_err().to_string();
        assert!(err.contains("piston") && err.contains("mass"), "{err}");
    }

    #[test]
    fn out_of_range_values_name_the_key() {
        for (key, val) in [
            ("piston.mass_kg", "-1.0"),
            ("control.rate_hz", "20000.0"),
            ("line.delay_s", "nan"),
            ("friction.scale", "[1.0]"),
            ("cylinder.rod_side_area_m2", "1.0"),
        ] {
            let o = vec![(key.to_string(), val.to_string())];
            let err = Rig::from_toml_str(DESAI2011_TOML, &o).unwrap_err().to_string();
            let stem = key.split('.').next().unwrap();
            assert!(err.contains(stem), "{key}: {err}");
        }
    }

    #[test]
    fn wrong_type_is_reported_with_its_path() {
        let o = vec![("piston.mass_kg".to_string(), "\"heavy\"".to_string())];
        let err = Rig::from_toml_str(DESAI2011_TOML, &o).unwrap_err().to_string();
        assert!(err.contains("piston.mass_kg"), "{err}");
    }

    #[test]
    fn friction_map_interpolates() {
        let rig = desai();
        assert!((rig.friction_scale(0.0381) - 0.85).abs() < 1e-12);
        assert_eq!(rig.friction_scale(1.0), 1.2);
        assert_eq!(rig.friction_scale(-1.0), 1.0);
    }
}

//! The rig file's `[hardware]` section, typed: backend choice, backend
//! settings, the force sensor's volt map and the supervisor's
//! `[hardware.safety]`. The core parses and validates it when the rig is
//! loaded (`Rig::validate`), so `simulate` rejects exactly what `run` rejects;
//! the real-time crate reads these settings (`Rig::hardware_settings`) and the
//! core itself never acts on them. Every key has a documented default
//! (docs/rt.md); unknown keys are rejected.

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::parse::deserialize_table;

/// How much higher than the rig file's the real static friction may be [-]:
/// the ±40 % of the robustness sweeps; the supervisor's motion watch demands
/// motion only above it (docs/rt.md).
pub const FRICTION_UNCERTAINTY: f64 = 1.4;

/// Which hardware backend a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    Mock,
    Virtual,
    Comedi,
}

impl Backend {
    pub fn parse(s: &str) -> Result<Backend> {
        match s {
            "mock" => Ok(Backend::Mock),
            "virtual" => Ok(Backend::Virtual),
            "comedi" => Ok(Backend::Comedi),
            other => Err(Error::input("hardware.backend", format!("\"{other}\""), "\"mock\", \"virtual\", \"comedi\"")),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Backend::Mock => "mock",
            Backend::Virtual => "virtual",
            Backend::Comedi => "comedi",
        }
    }
}

/// `[hardware.safety]`: the supervisor's limits.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetySettings {
    /// lowest allowed measured position [m] (default 0: the retracted stop, where the rig homes)
    pub soft_min_m: f64,
    /// highest allowed measured position [m] (default: stroke − 2 mm); NaN = stroke − 2 mm
    pub soft_max_m: f64,
    /// largest allowed |measured velocity| [m/s]: encoder travel over at least
    /// `velocity_window_s` of measured time (not the controller's estimate,
    /// which assumes the nominal period and spikes after a late tick)
    pub velocity_limit_m_s: f64,
    /// the time span the measured velocity is taken over [s]
    pub velocity_window_s: f64,
    /// largest plausible change of the encoder position in one tick [m]
    pub encoder_jump_m: f64,
    /// the encoder counts as frozen when it does not change for this long ... [s]
    pub frozen_time_s: f64,
    /// ... while the position error exceeds this [m] ...
    pub frozen_error_m: f64,
    /// ... and |u| exceeds this [Pa]
    pub frozen_command_pa: f64,
    /// motion watch: the modelled piston force must exceed this many times the
    /// breakaway force at the measured position to demand motion [-] (> 1.4:
    /// the real static friction may be 1.4× the rig file's; docs/rt.md)
    pub motion_force_factor: f64,
    /// motion watch: the travel the demanded motion must make before an
    /// unchanged encoder is a fault [m] (NaN: 20 encoder counts)
    pub motion_travel_m: f64,
    /// motion watch: a valve outlet pressure reading this far from its modelled
    /// response (eq. 1) is not following [Pa] (NaN: derived from the rig, docs/rt.md)
    pub valve_tolerance_pa: f64,
    /// this many consecutive overruns are a fault [-]
    pub max_consecutive_overruns: u32,
    /// no fresh reading for this long is a fault [s]
    pub comm_timeout_s: f64,
    /// in the safe state the chambers hold the force-neutral operating point (the pressures balancing the rod bias) this long before venting [s]
    pub safe_hold_s: f64,
}

impl Default for SafetySettings {
    fn default() -> Self {
        SafetySettings {
            soft_min_m: 0.0,
            soft_max_m: f64::NAN,
            velocity_limit_m_s: 1.5,
            velocity_window_s: 0.01,
            encoder_jump_m: 0.005,
            frozen_time_s: 0.5,
            frozen_error_m: 0.002,
            frozen_command_pa: 20e3,
            motion_force_factor: 1.5,
            motion_travel_m: f64::NAN,
            valve_tolerance_pa: f64::NAN,
            max_consecutive_overruns: 50,
            comm_timeout_s: 0.02,
            safe_hold_s: 1.0,
        }
    }
}

/// `[hardware.force]`: the force sensor on an analog input. Its volt map is
/// the last stage of the one force-sensor model (`needle::ForceSensorModel`:
/// frame hysteresis → noise → volt map → AI quantization; docs/force.md).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ForceSettings {
    /// sensitivity [N/V] (chosen placeholder: the paper does not give the sensor)
    pub n_per_v: f64,
    /// output at zero force [V]
    pub offset_v: f64,
    /// give the measured force to the controller (feed-forward); off: NaN, as a simulation without load
    pub to_controller: bool,
}

/// The force sensor's linear volt map: volts = offset + force / sensitivity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceVoltMap {
    /// sensitivity [N/V]
    pub n_per_v: f64,
    /// output at zero force [V]
    pub offset_v: f64,
}

impl ForceVoltMap {
    /// The sensor's output voltage for a force [V] (the sensor side: simulation, virtual rig).
    #[inline]
    pub fn volts(&self, force_n: f64) -> f64 {
        self.offset_v + force_n / self.n_per_v
    }

    /// The force for a sensor voltage [N] (the loop side, every backend: mock, virtual, comedi).
    #[inline]
    pub fn newtons(&self, volts: f64) -> f64 {
        (volts - self.offset_v) * self.n_per_v
    }
}

impl ForceSettings {
    /// The volt map of `[hardware.force]`.
    #[inline]
    pub fn volt_map(&self) -> ForceVoltMap {
        ForceVoltMap { n_per_v: self.n_per_v, offset_v: self.offset_v }
    }

    /// The sensor's output voltage for a force [V] (`ForceVoltMap::volts`).
    #[inline]
    pub fn volts(&self, force_n: f64) -> f64 {
        self.volt_map().volts(force_n)
    }

    /// The force for a sensor voltage [N] (`ForceVoltMap::newtons`).
    #[inline]
    pub fn newtons(&self, volts: f64) -> f64 {
        self.volt_map().newtons(volts)
    }
}

impl Default for ForceSettings {
    fn default() -> Self {
        ForceSettings { n_per_v: 1.0, offset_v: 0.0, to_controller: false }
    }
}

/// `[hardware.virtual]`: where the virtual rig listens.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VirtualSettings {
    /// loopback UDP address of the virtual rig, "host:port"
    pub address: String,
    /// how long `configure` waits for the rig to answer [s]
    pub connect_timeout_s: f64,
}

impl Default for VirtualSettings {
    fn default() -> Self {
        VirtualSettings { address: "127.0.0.1:47600".into(), connect_timeout_s: 5.0 }
    }
}

/// `[hardware.comedi]`: the DAQ card through comedilib.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ComediSettings {
    /// comedilib shared library, a name for the dynamic loader or a path
    pub library: String,
    /// device file
    pub device: String,
    /// counter subdevice holding the encoder (s626: 5)
    pub counter_subdevice: u32,
    pub counter_channel: u32,
    /// analog-output subdevice of the valves (s626: 1)
    pub ao_subdevice: u32,
    /// channels of valve 1 and valve 2
    pub valve_channels: [u32; 2],
    pub ao_range: u32,
    /// analog-input subdevice of the force sensor (s626: 0)
    pub ai_subdevice: u32,
    pub force_channel: u32,
    /// analog inputs of the valves' actual-pressure monitors (valve 1, valve 2) on `ai_subdevice`,
    /// read as `valve1/pressure`, `valve2/pressure` with the valves' command scale
    /// (0..valve.full_scale_v ↔ 0..valve.max_pressure_pa); empty: not wired (NaN)
    pub valve_pressure_channels: Vec<u32>,
    pub ai_range: u32,
    /// analog reference (0 = AREF_GROUND)
    pub aref: u32,
}

impl Default for ComediSettings {
    fn default() -> Self {
        ComediSettings {
            library: "libcomedi.so.0".into(),
            device: "/dev/comedi0".into(),
            counter_subdevice: 5,
            counter_channel: 0,
            ao_subdevice: 1,
            valve_channels: [0, 1],
            ao_range: 0,
            ai_subdevice: 0,
            force_channel: 0,
            valve_pressure_channels: Vec::new(),
            ai_range: 0,
            aref: 0,
        }
    }
}

/// The whole `[hardware]` section, typed, with its defaults.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HardwareSettings {
    #[serde(default = "default_backend")]
    pub backend: Backend,
    /// SCHED_FIFO priority of the loop thread, 1–99; 0 = don't ask
    #[serde(default = "default_priority")]
    pub rt_priority: i32,
    /// mlockall the process during the run
    #[serde(default = "default_true")]
    pub lock_memory: bool,
    /// capacity of the loop → logger queue [ticks]
    #[serde(default = "default_queue")]
    pub log_queue_ticks: usize,
    #[serde(default)]
    pub safety: SafetySettings,
    #[serde(default)]
    pub force: ForceSettings,
    #[serde(default, rename = "virtual")]
    pub virtual_: VirtualSettings,
    #[serde(default)]
    pub comedi: ComediSettings,
}

fn default_backend() -> Backend {
    Backend::Mock
}
fn default_priority() -> i32 {
    80
}
fn default_true() -> bool {
    true
}
fn default_queue() -> usize {
    16384
}

/// The longest a backend may wait for its device to answer at configure [s].
pub const MAX_CONNECT_TIMEOUT_S: f64 = 600.0;

impl HardwareSettings {
    /// Parses and validates `[hardware]` of a rig with this stroke [m]. A missing soft upper limit becomes stroke − 2 mm.
    /// Errors name the key (`hardware.safety.soft_max_m`, …).
    pub fn from_table(table: &toml::Table, stroke_m: f64) -> Result<HardwareSettings> {
        let mut s: HardwareSettings = deserialize_table(table.clone(), "hardware")?;
        if s.safety.soft_max_m.is_nan() {
            s.safety.soft_max_m = stroke_m - 0.002;
        }
        s.validate(stroke_m)?;
        Ok(s)
    }

    fn validate(&self, stroke_m: f64) -> Result<()> {
        let bad = |field: &str, v: String, allowed: &str| Err(Error::input(format!("hardware.{field}"), v, allowed));
        let s = &self.safety;
        if !(0..=99).contains(&self.rt_priority) {
            return bad("rt_priority", self.rt_priority.to_string(), "0 (don't ask) to 99");
        }
        if !(s.soft_min_m.is_finite() && s.soft_max_m.is_finite() && s.soft_min_m < s.soft_max_m && s.soft_max_m <= stroke_m) {
            return bad(
                "safety.soft_max_m",
                format!("{} (soft_min_m {})", s.soft_max_m, s.soft_min_m),
                &format!("soft_min_m < soft_max_m <= stroke {stroke_m} m"),
            );
        }
        for (name, v) in [
            ("safety.velocity_limit_m_s", s.velocity_limit_m_s),
            ("safety.velocity_window_s", s.velocity_window_s),
            ("safety.encoder_jump_m", s.encoder_jump_m),
            ("safety.frozen_time_s", s.frozen_time_s),
            ("safety.frozen_error_m", s.frozen_error_m),
            ("safety.frozen_command_pa", s.frozen_command_pa),
            ("safety.comm_timeout_s", s.comm_timeout_s),
            ("force.n_per_v", self.force.n_per_v),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, v.to_string(), "a finite number > 0");
            }
        }
        if !self.force.offset_v.is_finite() {
            return bad("force.offset_v", self.force.offset_v.to_string(), "a finite voltage");
        }
        if !(s.motion_force_factor.is_finite() && s.motion_force_factor > FRICTION_UNCERTAINTY) {
            return bad("safety.motion_force_factor", s.motion_force_factor.to_string(), "a finite number > 1.4 (the real static friction may be 1.4x the rig file's)");
        }
        for (name, v) in [("safety.motion_travel_m", s.motion_travel_m), ("safety.valve_tolerance_pa", s.valve_tolerance_pa)] {
            if !(v.is_nan() || (v.is_finite() && v > 0.0)) {
                return bad(name, v.to_string(), "a finite number > 0, or nan (derived from the rig)");
            }
        }
        if s.motion_travel_m.is_finite() && s.motion_travel_m >= stroke_m {
            return bad("safety.motion_travel_m", s.motion_travel_m.to_string(), &format!("less than the stroke {stroke_m} m"));
        }
        if !(s.safe_hold_s.is_finite() && s.safe_hold_s >= 0.0) {
            return bad("safety.safe_hold_s", s.safe_hold_s.to_string(), "a finite number >= 0");
        }
        let vp = &self.comedi.valve_pressure_channels;
        if !(vp.is_empty() || vp.len() == 2) {
            return bad("comedi.valve_pressure_channels", format!("{vp:?}"), "[] (not wired) or two analog-input channels [valve 1, valve 2]");
        }
        if s.max_consecutive_overruns == 0 {
            return bad("safety.max_consecutive_overruns", "0".into(), "an integer >= 1");
        }
        if self.log_queue_ticks < 64 || self.log_queue_ticks > 1 << 24 {
            return bad("log_queue_ticks", self.log_queue_ticks.to_string(), "an integer from 64 to 16777216");
        }
        let t = self.virtual_.connect_timeout_s;
        if !(t.is_finite() && t > 0.0 && t <= MAX_CONNECT_TIMEOUT_S) {
            return bad("virtual.connect_timeout_s", t.to_string(), &format!("a finite number of seconds in (0, {MAX_CONNECT_TIMEOUT_S}]"));
        }
        if let Err(e) = self.virtual_.address.parse::<std::net::SocketAddr>() {
            return bad("virtual.address", format!("\"{}\"", self.virtual_.address), &format!("an address ip:port, e.g. \"127.0.0.1:47600\" ({e})"));
        }
        if self.comedi.valve_channels[0] == self.comedi.valve_channels[1] {
            return bad(
                "comedi.valve_channels",
                format!("{:?}", self.comedi.valve_channels),
                "two different analog-output channels [valve 1, valve 2]",
            );
        }
        Ok(())
    }
}

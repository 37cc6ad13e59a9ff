//! The line interface: one valve–line–chamber channel's pressure dynamics, as
//! one trait (`Line`) with the two line models as its implementations —
//! `FoptdLine` (the paper's eq. (1) valve and eq. (5) delayed lead-lag line,
//! independent of the piston) and `DistributedLine` behind a valve
//! (`DistributedChannel`: eq. (1), then the finite-volume line of
//! `line_distributed` ending in the chamber). The plant holds one `Channel` per
//! chamber and calls only the trait; `step_response` is the one step response
//! of any line, used by the core, the CLI and Python.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::line_distributed::{DistributedLine, Inlet, LineParams, ValveOrifice};
use crate::pressure::{advance_lead_lag, Cascade, CascadeState, HeldDelay, LeadLag, QueueFull};

/// Which transmission-line model the plant uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LineModel {
    /// the paper's eq. (5): first order plus dead time
    Foptd,
    /// finite-volume compressible flow with the chambers as terminating volumes
    Distributed,
}

/// What every channel's line shares: the valve and line lags, the transport
/// delay, the substep's precomputed decays, the atmosphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineConstants {
    /// valve (eq. 1) and line (eq. 5) lags
    pub cascade: Cascade,
    /// line transport delay τ (foptd) [s]
    pub delay_s: f64,
    /// cascade decays over one plant substep h
    pub substep_decay: (f64, f64),
    /// atmospheric pressure, gauge ↔ absolute [Pa]
    pub atmospheric_pa: f64,
}

/// One channel's line: the pressure dynamics from the valve command (gauge,
/// as the valve sees it) to the chamber pressure.
pub trait Line {
    /// Chamber pressure, gauge [Pa].
    fn chamber_pressure(&self, k: &LineConstants) -> f64;
    /// Valve outlet pressure for the held `command_pa` (foptd: its delayed equivalent), gauge [Pa].
    fn valve_pressure(&self, k: &LineConstants, command_pa: f64) -> f64;
    /// A new valve command at time `t_s`; it reaches the line as the model
    /// says (foptd: τ later). Refused when the pending changes are full.
    fn command(&mut self, k: &LineConstants, t_s: f64, command_pa: f64) -> std::result::Result<(), QueueFull>;
    /// Advances over the substep [t0, t1] of length h under the held
    /// `command_pa`, the chamber at volume V and rate dV/dt (its start values).
    #[allow(clippy::too_many_arguments)]
    fn step(&mut self, k: &LineConstants, command_pa: f64, t0: f64, t1: f64, h: f64, substep: bool, volume_m3: f64, rate_m3_s: f64);
}

/// eq. (1) and eq. (5): the valve command as the delayed input of the cascade.
#[derive(Debug, Clone)]
pub struct FoptdLine {
    /// the valve command at the delay's output, gauge [Pa]
    pub delay: HeldDelay,
    /// valve and line lag states [Pa]
    pub lags: CascadeState,
}

impl FoptdLine {
    /// Settled at `pressure_pa`, with room for `capacity` pending command changes.
    pub fn steady(pressure_pa: f64, capacity: usize) -> Self {
        FoptdLine { delay: HeldDelay::new(capacity, pressure_pa), lags: Cascade::steady(pressure_pa) }
    }
}

impl Line for FoptdLine {
    #[inline]
    fn chamber_pressure(&self, k: &LineConstants) -> f64 {
        k.cascade.output(self.delay.current, &self.lags)
    }

    #[inline]
    fn valve_pressure(&self, k: &LineConstants, _command_pa: f64) -> f64 {
        k.cascade.valve_output(self.delay.current, &self.lags)
    }

    #[inline]
    fn command(&mut self, k: &LineConstants, t_s: f64, command_pa: f64) -> std::result::Result<(), QueueFull> {
        self.delay.push(t_s + k.delay_s, command_pa)
    }

    #[inline]
    fn step(&mut self, k: &LineConstants, _command_pa: f64, t0: f64, t1: f64, h: f64, substep: bool, _volume_m3: f64, _rate_m3_s: f64) {
        // Tolerance so that a change due exactly at t1 is not left for a
        // zero-length interval in the next step.
        let tol = 1e-9 * h;
        if self.delay.next_before(t1 + tol).is_none() {
            // the common case: no command change reaches the lags in this step
            if substep {
                k.cascade.advance_with(self.delay.current, &mut self.lags, h, k.substep_decay);
            } else {
                k.cascade.advance(self.delay.current, &mut self.lags, t1 - t0);
            }
            return;
        }
        let mut t = t0;
        while let Some((te, value)) = self.delay.next_before(t1 + tol) {
            let te = te.max(t);
            k.cascade.advance(self.delay.current, &mut self.lags, te - t);
            t = te;
            self.delay.current = value;
            self.delay.pop();
        }
        k.cascade.advance(self.delay.current, &mut self.lags, t1 - t);
    }
}

/// eq. (1) and a finite-volume line ending in the chamber.
#[derive(Debug, Clone)]
pub struct DistributedChannel {
    /// valve lag state, gauge [Pa]
    pub w_valve: f64,
    /// the line and its chamber (absolute pressures inside)
    pub line: Box<DistributedLine>,
    /// steps (substeps) per line step: the line advances at its own time
    /// step, this many steps long; the chamber and the valve at every step
    pub steps_per_line_step: u32,
    /// steps taken since the last line step
    phase: u32,
    /// the valve's flow capacity (`valve.flow_model = "iso6358"`); none: the
    /// valve outlet is the line's inlet pressure (`"pressure_lag"`)
    pub orifice: Option<ValveOrifice>,
}

impl DistributedChannel {
    /// Settled at `pressure_pa` (gauge) with the chamber at `volume_m3`; the
    /// line steps at every step (`with_line_step` sets its own).
    pub fn steady(params: &LineParams, pressure_pa: f64, atmospheric_pa: f64, volume_m3: f64) -> Result<Self> {
        Ok(DistributedChannel {
            w_valve: pressure_pa,
            line: Box::new(DistributedLine::new(params, pressure_pa + atmospheric_pa, volume_m3)?),
            steps_per_line_step: 1,
            phase: 0,
            orifice: None,
        })
    }

    /// The line stepped once every `steps` steps (at least 1).
    pub fn with_line_step(mut self, steps: u32) -> Self {
        self.steps_per_line_step = steps.max(1);
        self
    }

    /// The valve's outlet flow limited by `orifice` (ISO 6358), or not (`None`).
    pub fn with_orifice(mut self, orifice: Option<ValveOrifice>) -> Self {
        self.orifice = orifice;
        self
    }
}

/// Substeps per line step of the distributed line: the longest line step
/// that is within the line's stability limit (`line_distributed::time_step_limit`,
/// the acoustic CFL bound with margins for compression heating and Mach 0.2,
/// about 0.6 of the bare limit of a line at rest) and a whole number of
/// substeps that divides the control period (so that a line step never
/// straddles a command change). 1 when even one substep is over the limit
/// (the rig's check refuses that case before a run).
pub fn substeps_per_line_step(params: &LineParams, substep_s: f64, substeps_per_tick: usize) -> u32 {
    let Ok(limit) = crate::line_distributed::time_step_limit(params) else { return 1 };
    let most = (limit / substep_s).floor().min(substeps_per_tick as f64);
    let mut k = if most >= 1.0 { most as usize } else { 1 };
    while k > 1 && (substeps_per_tick % k != 0 || k as f64 * substep_s > limit) {
        k -= 1;
    }
    k as u32
}

impl Line for DistributedChannel {
    #[inline]
    fn chamber_pressure(&self, k: &LineConstants) -> f64 {
        self.line.chamber_pressure_abs_pa() - k.atmospheric_pa
    }

    #[inline]
    fn valve_pressure(&self, k: &LineConstants, command_pa: f64) -> f64 {
        k.cascade.valve.output(command_pa, self.w_valve)
    }

    #[inline]
    fn command(&mut self, _k: &LineConstants, _t_s: f64, _command_pa: f64) -> std::result::Result<(), QueueFull> {
        // the valve lag acts on the held command directly: nothing is pending
        Ok(())
    }

    #[inline]
    fn step(&mut self, k: &LineConstants, command_pa: f64, _t0: f64, _t1: f64, h: f64, substep: bool, volume_m3: f64, rate_m3_s: f64) {
        if !(h > 0.0) {
            return;
        }
        if self.phase == 0 {
            // the line's own step: the valve outlet and the chamber volume at its start, held
            // over it (the outlet's mean over the step was tried: no more accurate)
            let line_step = h * self.steps_per_line_step as f64;
            let outlet = k.cascade.valve.output(command_pa, self.w_valve);
            let inlet = match self.orifice {
                None => Inlet::Pressure(outlet + k.atmospheric_pa),
                Some(orifice) => Inlet::Orifice(outlet + k.atmospheric_pa, orifice),
            };
            self.line.step_line(line_step, inlet, volume_m3);
        }
        self.phase = (self.phase + 1) % self.steps_per_line_step;
        // the chamber follows the piston at every step, with the line's end flow held
        self.line.step_chamber(h, volume_m3, rate_m3_s);
        if substep {
            // the plant's substep: its valve decay e^(−p h) is precomputed (the same value)
            self.w_valve = command_pa + (self.w_valve - command_pa) * k.substep_decay.0;
        } else {
            advance_lead_lag(&k.cascade.valve, command_pa, &mut self.w_valve, h);
        }
    }
}

/// A channel's line, by model (`line.model`): the one place the two models are told apart.
#[derive(Debug, Clone)]
pub enum ChannelLine {
    Foptd(FoptdLine),
    Distributed(DistributedChannel),
}

impl Line for ChannelLine {
    #[inline]
    fn chamber_pressure(&self, k: &LineConstants) -> f64 {
        match self {
            ChannelLine::Foptd(l) => l.chamber_pressure(k),
            ChannelLine::Distributed(l) => l.chamber_pressure(k),
        }
    }

    #[inline]
    fn valve_pressure(&self, k: &LineConstants, command_pa: f64) -> f64 {
        match self {
            ChannelLine::Foptd(l) => l.valve_pressure(k, command_pa),
            ChannelLine::Distributed(l) => l.valve_pressure(k, command_pa),
        }
    }

    #[inline]
    fn command(&mut self, k: &LineConstants, t_s: f64, command_pa: f64) -> std::result::Result<(), QueueFull> {
        match self {
            ChannelLine::Foptd(l) => l.command(k, t_s, command_pa),
            ChannelLine::Distributed(l) => l.command(k, t_s, command_pa),
        }
    }

    #[inline]
    fn step(&mut self, k: &LineConstants, command_pa: f64, t0: f64, t1: f64, h: f64, substep: bool, volume_m3: f64, rate_m3_s: f64) {
        match self {
            ChannelLine::Foptd(l) => l.step(k, command_pa, t0, t1, h, substep, volume_m3, rate_m3_s),
            ChannelLine::Distributed(l) => l.step(k, command_pa, t0, t1, h, substep, volume_m3, rate_m3_s),
        }
    }
}

/// Step response of any line: the valve command steps from `from_pa` to
/// `to_pa` at t = 0 (gauge, `k.atmospheric_pa` gives absolute), the chamber
/// held at `volume_m3`; the line advances in steps of `h_s`, and the response
/// (p − p(0)) / (to − from) is sampled every `every` steps up to `duration_s`.
/// Returns (t, response). The caller checks the sizes (`error::check_sample_count`).
pub fn step_response(
    line: &mut dyn Line,
    k: &LineConstants,
    from_pa: f64,
    to_pa: f64,
    volume_m3: f64,
    duration_s: f64,
    h_s: f64,
    every: usize,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let step = to_pa - from_pa;
    if !(step.is_finite() && step != 0.0) {
        return Err(Error::input("step", step, "a finite, non-zero command step"));
    }
    let every = every.max(1);
    let n = (duration_s / h_s).round() as usize;
    let p0 = line.chamber_pressure(k);
    line.command(k, 0.0, to_pa).map_err(|f| Error::Fault(format!("line: {} pending changes at t = 0", f.capacity)))?;
    // what reaches the chamber at once (no delay: the lead terms' jump)
    line.step(k, to_pa, 0.0, 0.0, 0.0, false, volume_m3, 0.0);
    let (mut ts, mut ys) = (Vec::with_capacity(n / every + 1), Vec::with_capacity(n / every + 1));
    ts.push(0.0);
    ys.push((line.chamber_pressure(k) - p0) / step);
    let mut t_prev = 0.0;
    for i in 1..=n {
        let t = i as f64 * h_s;
        line.step(k, to_pa, t_prev, t, h_s, false, volume_m3, 0.0);
        t_prev = t;
        if i % every == 0 {
            ts.push(t);
            ys.push((line.chamber_pressure(k) - p0) / step);
        }
    }
    Ok((ts, ys))
}

/// An identity stage (a lead-lag of gain 1 at all frequencies): a cascade
/// without a valve or without a line lag.
pub const IDENTITY: LeadLag = LeadLag { pole_rad_s: 1.0, hf_gain: 1.0 };

/// End-pressure step response of a distributed line closed by a fixed volume:
/// (t, (p_end − P̄)/Δp), absolute pressures; `valve` (eq. 1) in front of the
/// line, or none. Integrated every `dt_s`, sampled every `sample_dt_s`.
#[allow(clippy::too_many_arguments)]
pub fn distributed_step_response(
    p: &LineParams,
    mean_pressure_abs_pa: f64,
    end_volume_m3: f64,
    step_pa: f64,
    valve: Option<LeadLag>,
    duration_s: f64,
    dt_s: f64,
    sample_dt_s: f64,
) -> Result<(Vec<f64>, Vec<f64>)> {
    distributed_step_response_through(p, mean_pressure_abs_pa, end_volume_m3, step_pa, valve, None, duration_s, dt_s, sample_dt_s)
}

/// [`distributed_step_response`] with the valve's outlet flow limited by
/// `orifice` (ISO 6358), or not (`None`).
#[allow(clippy::too_many_arguments)]
pub fn distributed_step_response_through(
    p: &LineParams,
    mean_pressure_abs_pa: f64,
    end_volume_m3: f64,
    step_pa: f64,
    valve: Option<LeadLag>,
    orifice: Option<ValveOrifice>,
    duration_s: f64,
    dt_s: f64,
    sample_dt_s: f64,
) -> Result<(Vec<f64>, Vec<f64>)> {
    if let Some(o) = &orifice {
        o.validate()?;
    }
    crate::line_distributed::check_step_response(p, mean_pressure_abs_pa, end_volume_m3, step_pa, duration_s, dt_s)?;
    // absolute pressures throughout: no atmosphere to add
    let k = LineConstants { cascade: Cascade { valve: valve.unwrap_or(IDENTITY), line: IDENTITY }, delay_s: 0.0, substep_decay: (0.0, 0.0), atmospheric_pa: 0.0 };
    let mut channel = DistributedChannel::steady(p, mean_pressure_abs_pa, 0.0, end_volume_m3)?.with_orifice(orifice);
    let every = ((sample_dt_s / dt_s).round() as usize).max(1);
    step_response(&mut channel, &k, mean_pressure_abs_pa, mean_pressure_abs_pa + step_pa, end_volume_m3, duration_s, dt_s, every)
}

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
//! Velocity estimate (part of each controller, not of the law). Two kinds:
//!
//! - filtered difference (`velocity_observer_hz = 0`): the backward difference
//!   of successive encoder positions, (x_k − x_{k−1})/T, through a first-order
//!   low-pass v̂_k = v̂_{k−1} + α (Δx/T − v̂_{k−1}), α = 1 − e^(−2π f_c T). One
//!   encoder count per period is 12.7 µm / 2 ms = 6.35 mm/s at 500 Hz, so the
//!   filter (and its lag) is what makes v̂ usable at settling speeds.
//! - model-based observer (`velocity_observer_hz > 0`, [`ModelObserver`]): the
//!   controller knows the rig, so it replays its own commands through the valve
//!   and line model, eqs. (1) and (5) with the line delay, to get the force the
//!   chambers put on the piston, and runs a Luenberger observer of position,
//!   velocity and the remaining force (friction, model error) on the encoder
//!   samples. While the encoder has not moved for `REST_DETECT_S` the piston is
//!   taken as held by friction: v̂ = 0 and the remaining force balances the
//!   modelled one (a zero-velocity update), so a stuck piston sees a constant
//!   command and stays in the stiction dead band |e| < ε·F_s/(β0·(A1 + A2)).
//!   With `velocity_horizon_s` = H > 0 the estimate given to the law is the
//!   velocity predicted H ahead from the commands already in the line (a
//!   Smith-predictor-like use of the model): with H about the line delay the
//!   law's a·v̂ term brakes on the motion its pressure will meet, rather than
//!   on motion a delay old, which is what lets the slider stop inside the dead
//!   band instead of hunting around it in a stick–slip limit cycle.
//!   The model is the rig the controller is built for, its delay and mass
//!   scaled by `observer_delay_factor` and `observer_mass_factor` (a model
//!   delay that errs long is what keeps a slower line from a limit cycle);
//!   where the real plant differs the remaining-force state absorbs the error
//!   at the observer's bandwidth. The rest time is `rest_detect_s`.
//!
//! Both estimators use the measured sample interval from `Measurement.t_s`
//! ([`sample_interval`]: snapped to T within 10⁻⁶ T, T without a usable stamp):
//! a late sample gives the mean slope over the gap, the observer's commands are
//! time-stamped so the replayed line holds each as long as the valve did. The
//! simulator samples at k·T, so its traces are as with a fixed period.
//! Documentation of the laws, estimators and defaults: docs/controllers.md.
//!
use serde::{Deserialize, Serialize};

use crate::error::{check_positive, check_range, Error, Result};
use crate::pressure::{Cascade, CascadeState, LeadLag, TimedQueue};
use crate::parse::deserialize_table;
use crate::rig::Rig;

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
    /// valve (eq. 1) and line (eq. 5) lags, for the model-based observer
    pub cascade: Cascade,
    /// line transport delay of eq. (5) [s]
    pub line_delay_s: f64,
}

impl PlantKnowledge {
    pub fn from_rig(rig: &Rig) -> Self {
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
        }
    }

    /// u0 of eq. (8) for a measured external force (NaN: none) [Pa].
    #[inline]
    pub fn feedforward_pa(&self, external_force_n: f64, use_force: bool) -> f64 {
        let f_l = if use_force && external_force_n.is_finite() { external_force_n } else { 0.0 };
        (self.rod_bias_force_n + f_l) / self.control_area_m2
    }
}

/// Relative tolerance within which a measured sample interval counts as the
/// nominal period T (the interval is then taken as T exactly) [-]. Time stamps
/// k·T subtract to T only to rounding; a loop late by more than this (2 ns at
/// 500 Hz) has its measured interval used.
pub const ON_TIME_TOLERANCE: f64 = 1e-6;

/// The interval since the previous sample as the estimators use it [s]: the
/// measured interval `dt_s` when it is finite and positive, snapped to the
/// nominal `period_s` when within [`ON_TIME_TOLERANCE`] of it; the nominal
/// period when there is no usable time stamp (NaN, repeated or backwards).
#[inline]
pub fn sample_interval(dt_s: f64, period_s: f64) -> f64 {
    if !(dt_s.is_finite() && dt_s > 0.0) || (dt_s - period_s).abs() <= ON_TIME_TOLERANCE * period_s {
        period_s
    } else {
        dt_s
    }
}

/// Options of the model-based observer beyond its bandwidth and horizon (the
/// controller parameters `observer_delay_factor`, `observer_mass_factor`,
/// `rest_detect_s`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverOptions {
    /// the model's line delay is this times the rig's [-]
    pub delay_factor: f64,
    /// the model's moving mass is this times the rig's [-]
    pub mass_factor: f64,
    /// time without an encoder change after which the piston is taken as held [s]
    pub rest_detect_s: f64,
}

impl Default for ObserverOptions {
    fn default() -> Self {
        ObserverOptions { delay_factor: 1.0, mass_factor: 1.0, rest_detect_s: REST_DETECT_S }
    }
}

/// Backward difference of positions through a first-order low-pass, or (when
/// built with [`VelocityEstimator::with_observer`]) the model-based observer of
/// [`ModelObserver`]. Both use the measured sample interval (see
/// [`sample_interval`]).
#[derive(Debug, Clone, PartialEq)]
pub struct VelocityEstimator {
    /// filter coefficient at the nominal period, α = 1 − e^(−2π f_c T) [-]
    pub alpha: f64,
    /// low-pass cutoff f_c [Hz]
    pub cutoff_hz: f64,
    /// nominal sampling period [s]
    pub period_s: f64,
    last_position_m: f64,
    last_t_s: f64,
    started: bool,
    /// the sample interval used by the last update (T at the first) [s]
    pub interval_s: f64,
    /// current estimate [m/s]
    pub velocity_m_s: f64,
    /// the model-based observer, when used instead of the filtered difference
    pub observer: Option<Box<ModelObserver>>,
}

impl VelocityEstimator {
    pub fn new(cutoff_hz: f64, period_s: f64) -> Self {
        VelocityEstimator {
            alpha: 1.0 - (-2.0 * std::f64::consts::PI * cutoff_hz * period_s).exp(),
            cutoff_hz,
            period_s,
            last_position_m: 0.0,
            last_t_s: f64::NAN,
            started: false,
            interval_s: period_s,
            velocity_m_s: 0.0,
            observer: None,
        }
    }

    /// The estimator a controller's parameters ask for: the model-based
    /// observer when `observer_hz > 0`, else the filtered difference.
    pub fn for_params(cutoff_hz: f64, observer_hz: f64, horizon_s: f64, plant: &PlantKnowledge) -> Self {
        Self::for_params_with(cutoff_hz, observer_hz, horizon_s, ObserverOptions::default(), plant)
    }

    /// As `for_params`, with the observer's model options.
    pub fn for_params_with(
        cutoff_hz: f64,
        observer_hz: f64,
        horizon_s: f64,
        options: ObserverOptions,
        plant: &PlantKnowledge,
    ) -> Self {
        let mut e = Self::new(cutoff_hz, plant.period_s);
        if observer_hz > 0.0 {
            e.observer = Some(Box::new(ModelObserver::with_options(plant, observer_hz, horizon_s, options)));
        }
        e
    }

    /// As `new`, with the model-based observer (bandwidth `observer_hz`,
    /// prediction horizon `horizon_s`) in place of the filtered difference.
    pub fn with_observer(plant: &PlantKnowledge, observer_hz: f64, horizon_s: f64) -> Self {
        Self::for_params(1.0, observer_hz, horizon_s, plant)
    }

    /// Takes a new position sample, assuming the nominal period since the
    /// last one, and returns the updated estimate [m/s].
    #[inline]
    pub fn update(&mut self, position_m: f64) -> f64 {
        self.update_at(f64::NAN, position_m)
    }

    /// Takes a new position sample measured at `t_s` (NaN: unknown, the
    /// nominal period is assumed) and returns the updated estimate [m/s].
    /// The difference quotient divides by the measured interval h and the
    /// low-pass uses α(h) = 1 − e^(−2π f_c h), so a late sample gives the mean
    /// slope over the gap, not a spike.
    #[inline]
    pub fn update_at(&mut self, t_s: f64, position_m: f64) -> f64 {
        let h = if self.started { sample_interval(t_s - self.last_t_s, self.period_s) } else { self.period_s };
        self.interval_s = h;
        if t_s.is_finite() && !(t_s <= self.last_t_s) {
            self.last_t_s = t_s;
        } else if self.last_t_s.is_finite() {
            // no usable stamp: the sample is taken as a nominal period later
            self.last_t_s += self.period_s;
        }
        if let Some(o) = self.observer.as_mut() {
            self.started = true;
            self.velocity_m_s = o.update_at(t_s, position_m);
            return self.velocity_m_s;
        }
        if self.started {
            let alpha = if h == self.period_s {
                self.alpha
            } else {
                1.0 - (-2.0 * std::f64::consts::PI * self.cutoff_hz * h).exp()
            };
            let raw = (position_m - self.last_position_m) / h;
            self.velocity_m_s += alpha * (raw - self.velocity_m_s);
        } else {
            self.started = true;
        }
        self.last_position_m = position_m;
        self.velocity_m_s
    }

    /// Tells the estimator the command just sent, u (P1 = Pn + u, P2 = Pn − u)
    /// [Pa], and the measured external force (NaN: none) [N]. The filtered
    /// difference ignores it; the observer feeds it through the valve–line model.
    #[inline]
    pub fn command(&mut self, u_pa: f64, external_force_n: f64) {
        if let Some(o) = self.observer.as_mut() {
            o.command(u_pa, external_force_n);
        }
    }

    pub fn reset(&mut self) {
        self.started = false;
        self.velocity_m_s = 0.0;
        self.last_position_m = 0.0;
        self.last_t_s = f64::NAN;
        self.interval_s = self.period_s;
        if let Some(o) = self.observer.as_mut() {
            o.reset();
        }
    }
}

/// Model-based velocity observer (Luenberger, current-estimator form).
///
/// The controller knows its own commands and the rig's valve and line model,
/// eqs. (1) and (5): it replays each command u_k through the transport delay
/// and the two lead-lags (exactly as the plant's foptd model, held from the
/// sample that computed it to the next) to get the modelled chamber pressure
/// deviation u_c(t), hence the modelled piston force
/// F(t) = (A1 + A2) u_c + Pn·A_r + F_L. The state z = [x, v, d] (d: all other
/// forces, friction and model error, as a random walk) is propagated with the
/// mean of F over each sample interval and corrected with the encoder sample;
/// the gain L puts the three poles of the estimation error at
/// z = e^(−2π f_o h) (Ackermann), h the interval. Between stick–slip events d
/// is the friction, and the encoder's quantization enters v̂ only through the
/// gain, not as one count per period.
///
/// Timing: the observer keeps its own time axis τ = t_s − t_first from the
/// measured sample times (`update_at`); each command is time-stamped with the
/// sample that computed it, so a late sample holds the previous command longer
/// in the replayed line, the propagation spans the measured interval, and the
/// gain is recomputed for it (cached for the nominal period T). Without usable
/// stamps (NaN, repeated) the nominal period is assumed.
///
/// With a prediction horizon H > 0 the estimate returned is the velocity
/// expected at t + H: v̂ + ∫ (F(σ) + d̂)/M dσ over [t, t + H], where F over the
/// horizon is known from commands already sent (they are still inside the
/// line delay) and the last command is held beyond it. With H up to the line
/// delay this is a Smith-predictor-like use of the controller's own model: the
/// law's velocity term acts on the motion its pressure will meet.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelObserver {
    /// moving mass used by the model [kg]
    pub mass_kg: f64,
    /// A1 + A2 [m²]
    pub control_area_m2: f64,
    /// Pn·A_r [N]
    pub rod_bias_force_n: f64,
    /// valve and line lags of the model
    pub cascade: Cascade,
    /// line delay of the model [s]
    pub delay_s: f64,
    /// nominal sampling period T [s]
    pub period_s: f64,
    /// bandwidth f_o of the error poles [Hz]
    pub bandwidth_hz: f64,
    /// observer gains at the nominal period on the position innovation: [x (-), v (1/s), d (N/m)]
    pub gain: [f64; 3],
    /// prediction horizon H [s]
    pub horizon_s: f64,
    /// time without an encoder change after which the piston is taken as held [s]
    pub rest_detect_s: f64,
    /// (τ of the sample that computed it, u) of the commands still needed, oldest
    /// first: the replay of the line's delay, sized for the model's (scaled) delay
    /// plus the horizon at one command per period (the real-time loop's skip
    /// logic keeps it there); a full queue is a fault (`queue_full`), never a dropped command
    commands: TimedQueue,
    /// the command queue overflowed: the estimate is NaN until `reset`, so the
    /// controller's output is NaN and the supervisor takes the safe state
    pub queue_full: bool,
    pressure: CascadeState,
    ticks: u64,
    t_first_s: f64,
    tau_s: f64,
    external_n: f64,
    last_sample_m: f64,
    last_change_tau_s: f64,
    /// the piston is taken as at rest (held by friction)
    pub at_rest: bool,
    /// estimated position [m]
    pub position_m: f64,
    /// estimated velocity at the sample time [m/s]
    pub velocity_now_m_s: f64,
    /// estimated other force (friction and model error) [N]
    pub disturbance_n: f64,
    /// the estimate returned: the velocity predicted H ahead [m/s]
    pub velocity_m_s: f64,
}

/// Default time without an encoder count change after which the observer
/// takes the piston as held by friction (one count in 20 ms is 0.64 mm/s) [s];
/// the controller parameter `rest_detect_s` overrides it.
pub const REST_DETECT_S: f64 = 0.02;

type Mat3 = [[f64; 3]; 3];

fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

fn mat_inv(a: &Mat3) -> Mat3 {
    // adjugate over determinant; cofactor C_ij from the rows and columns other than i, j
    let minor = |i: usize, j: usize| {
        let r: Vec<usize> = (0..3).filter(|&k| k != i).collect();
        let c: Vec<usize> = (0..3).filter(|&k| k != j).collect();
        a[r[0]][c[0]] * a[r[1]][c[1]] - a[r[0]][c[1]] * a[r[1]][c[0]]
    };
    let det = a[0][0] * minor(0, 0) - a[0][1] * minor(0, 1) + a[0][2] * minor(0, 2);
    let mut inv = [[0.0; 3]; 3];
    for (i, row) in inv.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            let sign = if (i + j) % 2 == 0 { 1.0 } else { -1.0 };
            *x = sign * minor(j, i) / det;
        }
    }
    inv
}

/// Ackermann gain of the [x, v, d] model over an interval `t` with mass `m`:
/// all three error poles at e^(−2π f t).
fn observer_gain(m: f64, t: f64, observer_hz: f64) -> [f64; 3] {
    let phi: Mat3 = [[1.0, t, t * t / (2.0 * m)], [0.0, 1.0, t / m], [0.0, 0.0, 1.0]];
    let phi2 = mat_mul(&phi, &phi);
    let phi3 = mat_mul(&phi2, &phi);
    let p = (-2.0 * std::f64::consts::PI * observer_hz * t).exp();
    // φ(Φ) = Φ³ − 3p Φ² + 3p² Φ − p³ I
    let mut poly = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let id = if i == j { 1.0 } else { 0.0 };
            poly[i][j] = phi3[i][j] - 3.0 * p * phi2[i][j] + 3.0 * p * p * phi[i][j] - p * p * p * id;
        }
    }
    // O = [HΦ; HΦ²; HΦ³] with H = [1 0 0]
    let o: Mat3 = [phi[0], phi2[0], phi3[0]];
    let oi = mat_inv(&o);
    let mut gain = [0.0; 3];
    for (i, g) in gain.iter_mut().enumerate() {
        *g = (0..3).map(|k| poly[i][k] * oi[k][2]).sum();
    }
    gain
}

impl ModelObserver {
    /// An observer for `plant` with all three error poles at bandwidth
    /// `observer_hz`, predicting `horizon_s` ahead.
    pub fn new(plant: &PlantKnowledge, observer_hz: f64, horizon_s: f64) -> Self {
        Self::with_options(plant, observer_hz, horizon_s, ObserverOptions::default())
    }

    /// As `new`, the model's delay and mass scaled and the rest detection set
    /// by `options`.
    pub fn with_options(plant: &PlantKnowledge, observer_hz: f64, horizon_s: f64, options: ObserverOptions) -> Self {
        let t = plant.period_s;
        let m = plant.mass_kg * options.mass_factor;
        ModelObserver {
            mass_kg: m,
            control_area_m2: plant.control_area_m2,
            rod_bias_force_n: plant.rod_bias_force_n,
            cascade: plant.cascade,
            delay_s: plant.line_delay_s * options.delay_factor,
            period_s: t,
            bandwidth_hz: observer_hz,
            gain: observer_gain(m, t, observer_hz),
            horizon_s,
            rest_detect_s: options.rest_detect_s,
            // one command per period over the model's delay and the horizon, plus margin
            commands: TimedQueue::new(((plant.line_delay_s * options.delay_factor + horizon_s) / t).ceil() as usize + 4),
            queue_full: false,
            pressure: Cascade::steady(0.0),
            ticks: 0,
            t_first_s: f64::NAN,
            tau_s: 0.0,
            external_n: 0.0,
            last_sample_m: f64::NAN,
            last_change_tau_s: 0.0,
            at_rest: false,
            position_m: 0.0,
            velocity_now_m_s: 0.0,
            disturbance_n: 0.0,
            velocity_m_s: 0.0,
        }
    }

    /// Advances the modelled pressure deviation `s` from τ = t_a to t_b and
    /// returns ∫ u_c dt over the interval [Pa s] (Simpson on each held piece).
    /// The command at the valve inlet at σ is the last one computed at or
    /// before σ − delay (none yet: u = 0; the last one is held beyond). Pieces
    /// end where the delayed command changes and at the delayed grid
    /// delay + j·T, so no piece is longer than T.
    fn integrate(&self, s: &mut CascadeState, t_a: f64, t_b: f64) -> f64 {
        let t = self.period_s;
        let d = self.delay_s;
        let eps = 1e-9 * t;
        let n = self.commands.len();
        // next: index of the first command not yet in force at σ
        let mut next = 0;
        let mut sigma = t_a;
        let mut total = 0.0;
        while sigma < t_b - eps {
            while next < n && self.commands.get(next).0 + d <= sigma + eps {
                next += 1;
            }
            let u = if next == 0 { 0.0 } else { self.commands.get(next - 1).1 };
            let j = ((sigma - d + eps) / t).floor();
            let mut end = (d + (j + 1.0) * t).min(t_b);
            if next < n {
                end = end.min(self.commands.get(next).0 + d);
            }
            let h = end - sigma;
            let y0 = self.cascade.output(u, s);
            self.cascade.advance(u, s, 0.5 * h);
            let y1 = self.cascade.output(u, s);
            self.cascade.advance(u, s, 0.5 * h);
            let y2 = self.cascade.output(u, s);
            total += h / 6.0 * (y0 + 4.0 * y1 + y2);
            sigma = end;
        }
        total
    }

    /// Takes the encoder sample of a tick, assuming the nominal period since
    /// the last one; returns the estimate [m/s].
    pub fn update(&mut self, position_m: f64) -> f64 {
        self.update_at(f64::NAN, position_m)
    }

    /// Takes the encoder sample measured at `t_s` (NaN: unknown, the nominal
    /// period is assumed); returns the estimate [m/s].
    pub fn update_at(&mut self, t_s: f64, position_m: f64) -> f64 {
        let t = self.period_s;
        let tau_prev = self.tau_s;
        if self.ticks == 0 {
            self.t_first_s = t_s;
            self.tau_s = 0.0;
        } else {
            let measured = t_s - self.t_first_s;
            self.tau_s = if measured.is_finite() && measured > tau_prev { measured } else { tau_prev + t };
        }
        if position_m != self.last_sample_m {
            self.last_change_tau_s = self.tau_s;
        }
        self.last_sample_m = position_m;
        if self.ticks == 0 {
            // first sample: taken as at rest, the modelled force (the rod bias at
            // nominal pressures) balanced by the rest (friction, end stop)
            self.position_m = position_m;
            self.velocity_now_m_s = 0.0;
            self.disturbance_n = -self.rod_bias_force_n;
        } else {
            let h = sample_interval(self.tau_s - tau_prev, t);
            let t_a = tau_prev;
            let t_b = if h == t { t_a + t } else { self.tau_s };
            let mut s = self.pressure;
            let impulse = self.integrate(&mut s, t_a, t_b);
            self.pressure = s;
            let force = self.control_area_m2 * impulse / h + self.rod_bias_force_n + self.external_n;
            // at rest once the encoder has not changed for rest_detect_s (at
            // least one period), to within half a period
            let still = self.tau_s - self.last_change_tau_s;
            self.at_rest = still >= self.rest_detect_s.max(t) - 0.5 * t;
            if self.at_rest {
                // zero-velocity update: friction holds the modelled force
                self.position_m = position_m;
                self.velocity_now_m_s = 0.0;
                self.disturbance_n = -force;
            } else {
                let gain = if h == t { self.gain } else { observer_gain(self.mass_kg, h.max(0.05 * t), self.bandwidth_hz) };
                let acc = (force + self.disturbance_n) / self.mass_kg;
                let x_bar = self.position_m + self.velocity_now_m_s * h + 0.5 * acc * h * h;
                let v_bar = self.velocity_now_m_s + acc * h;
                let r = position_m - x_bar;
                self.position_m = x_bar + gain[0] * r;
                self.velocity_now_m_s = v_bar + gain[1] * r;
                self.disturbance_n += gain[2] * r;
            }
        }
        let t_now = self.tau_s;
        self.ticks += 1;
        self.velocity_m_s = self.velocity_now_m_s;
        if self.horizon_s > 0.0 && !self.at_rest {
            let mut s = self.pressure;
            let impulse = self.integrate(&mut s, t_now, t_now + self.horizon_s);
            let other = (self.rod_bias_force_n + self.external_n + self.disturbance_n) * self.horizon_s;
            self.velocity_m_s += (self.control_area_m2 * impulse + other) / self.mass_kg;
        }
        // the next propagation starts at t_now: drop commands superseded by then
        let eps = 1e-9 * t;
        while self.commands.len() >= 2 && self.commands.get(1).0 + self.delay_s <= t_now + eps {
            self.commands.pop_front();
        }
        if self.queue_full {
            self.velocity_m_s = f64::NAN;
        }
        self.velocity_m_s
    }

    /// Records the command u computed from the last sample [Pa] and the
    /// measured external force (NaN: none) [N].
    pub fn command(&mut self, u_pa: f64, external_force_n: f64) {
        if self.commands.push(self.tau_s, u_pa).is_err() {
            self.queue_full = true;
        }
        self.external_n = if external_force_n.is_finite() { external_force_n } else { 0.0 };
    }

    pub fn reset(&mut self) {
        self.commands.clear();
        self.queue_full = false;
        self.pressure = Cascade::steady(0.0);
        self.ticks = 0;
        self.t_first_s = f64::NAN;
        self.tau_s = 0.0;
        self.external_n = 0.0;
        self.last_sample_m = f64::NAN;
        self.last_change_tau_s = 0.0;
        self.at_rest = false;
        self.position_m = 0.0;
        self.velocity_now_m_s = 0.0;
        self.disturbance_n = 0.0;
        self.velocity_m_s = 0.0;
    }
}

/// sat(y): y clipped to [−1, 1].
#[inline]
pub fn sat(y: f64) -> f64 {
    y.clamp(-1.0, 1.0)
}

/// The settings every controller shares: its velocity estimate and whether
/// the measured external force enters the feed-forward. In a controller file
/// they stand beside the law's own keys (`EstimatorParams::KEYS`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorParams {
    /// cutoff of the filtered-difference velocity estimate [Hz]
    pub velocity_filter_hz: f64,
    /// bandwidth of the model-based velocity observer, 0 = filtered difference instead [Hz]
    #[serde(default)]
    pub velocity_observer_hz: f64,
    /// observer only: the velocity estimate is the one predicted this far ahead [s]
    #[serde(default)]
    pub velocity_horizon_s: f64,
    /// observer only: its model's line delay is this times the rig's [-]
    #[serde(default = "one")]
    pub observer_delay_factor: f64,
    /// observer only: its model's moving mass is this times the rig's [-]
    #[serde(default = "one")]
    pub observer_mass_factor: f64,
    /// observer only: time without an encoder change after which the piston is taken as held [s]
    #[serde(default = "rest_default")]
    pub rest_detect_s: f64,
    /// add the measured external force to the feed-forward u0 (eq. 8)
    #[serde(default = "yes")]
    pub force_feedforward: bool,
}

impl EstimatorParams {
    /// The keys of a controller file that belong here rather than to the law.
    pub const KEYS: &'static [&'static str] = &[
        "velocity_filter_hz",
        "velocity_observer_hz",
        "velocity_horizon_s",
        "observer_delay_factor",
        "observer_mass_factor",
        "rest_detect_s",
        "force_feedforward",
    ];

    /// Checks every setting, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        check_span("velocity_filter_hz", self.velocity_filter_hz, 1e4)?;
        check_observer(self.velocity_observer_hz, self.velocity_horizon_s)?;
        check_observer_model(self.observer_delay_factor, self.observer_mass_factor, self.rest_detect_s)
    }

    /// The velocity estimator these settings ask for.
    pub fn estimator(&self, plant: &PlantKnowledge) -> VelocityEstimator {
        VelocityEstimator::for_params_with(
            self.velocity_filter_hz,
            self.velocity_observer_hz,
            self.velocity_horizon_s,
            ObserverOptions {
                delay_factor: self.observer_delay_factor,
                mass_factor: self.observer_mass_factor,
                rest_detect_s: self.rest_detect_s,
            },
            plant,
        )
    }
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

fn yes() -> bool {
    true
}

fn one() -> f64 {
    1.0
}

fn rest_default() -> f64 {
    REST_DETECT_S
}

/// The observer's bandwidth must stay below a quarter of the 500 Hz-class
/// sampling rate for the pole placement to make sense; the horizon is bounded
/// to a second (the commands it replays are kept for the delay plus the horizon).
/// Upper bound of a pressure command or amplitude [Pa]: 10 MPa (100 bar), far
/// above any pneumatic valve's range (desai2011: 0.6 MPa); keeps u finite.
pub const MAX_COMMAND_PA: f64 = 1e7;
/// Upper bound of a sliding-surface time constant [s].
pub const MAX_TIME_CONSTANT_S: f64 = 100.0;
/// Upper bound of a boundary layer [m] (longer than any stroke).
pub const MAX_BOUNDARY_LAYER_M: f64 = 10.0;
/// Upper bound of a velocity parameter [m/s].
pub const MAX_VELOCITY_M_S: f64 = 100.0;

/// A finite number in (0, `max`], naming `field`.
fn check_span(field: &str, value: f64, max: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 && value <= max {
        Ok(value)
    } else {
        Err(Error::input(field, value, format!("a finite number in (0, {max:e}]")))
    }
}

fn check_observer(observer_hz: f64, horizon_s: f64) -> Result<()> {
    check_range("velocity_observer_hz", observer_hz, 0.0, 100.0)?;
    check_range("velocity_horizon_s", horizon_s, 0.0, 1.0)?;
    if horizon_s > 0.0 && observer_hz == 0.0 {
        return Err(Error::input(
            "velocity_horizon_s",
            horizon_s,
            "0 unless velocity_observer_hz > 0 (only the model-based observer predicts)",
        ));
    }
    Ok(())
}

/// The observer's model factors are bounded to [0.25, 4] (a model that far off
/// is a wrong rig file, not a robustness margin); the rest detection to
/// (0, 1] s.
fn check_observer_model(delay_factor: f64, mass_factor: f64, rest_detect_s: f64) -> Result<()> {
    check_range("observer_delay_factor", delay_factor, 0.25, 4.0)?;
    check_range("observer_mass_factor", mass_factor, 0.25, 4.0)?;
    check_positive("rest_detect_s", rest_detect_s)?;
    check_range("rest_detect_s", rest_detect_s, 0.0, 1.0)?;
    Ok(())
}

/// The law of a controller, with its own parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LawParams {
    Smc1(Smc1Params),
    Smc2(Smc2Params),
    Smc3(Smc3Params),
    Pid(PidParams),
}

/// A controller description, as in a controller TOML file (`kind = "smc1"`,
/// the law's keys and the shared estimator keys, all at the top level).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// the law and its parameters
    pub law: LawParams,
    /// velocity estimate and feed-forward settings
    pub estimator: EstimatorParams,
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
        let kinds = "one of \"smc1\", \"smc2\", \"smc3\", \"pid\"";
        let kind = match table.remove("kind") {
            Some(toml::Value::String(s)) => s,
            Some(other) => return Err(Error::input("kind", other, kinds)),
            None => return Err(Error::input("kind", "(missing)", kinds)),
        };
        table.remove("description");
        let (shared, own): (toml::Table, toml::Table) =
            table.into_iter().partition(|(k, _)| EstimatorParams::KEYS.contains(&k.as_str()));
        let law = match kind.as_str() {
            "smc1" => LawParams::Smc1(deserialize_table(own, "controller")?),
            "smc2" => LawParams::Smc2(deserialize_table(own, "controller")?),
            "smc3" => LawParams::Smc3(deserialize_table(own, "controller")?),
            "pid" => LawParams::Pid(deserialize_table(own, "controller")?),
            other => return Err(Error::input("kind", format!("\"{other}\""), kinds)),
        };
        let cfg = ControllerConfig { law, estimator: deserialize_table(shared, "controller")? };
        cfg.validate()?;
        Ok(cfg)
    }

    /// A shipped default by name (`smc1`, `smc2`, `smc3`, `pid`).
    pub fn builtin(name: &str) -> Option<Result<Self>> {
        BUILTIN_CONTROLLERS.iter().find(|(n, _)| *n == name).map(|(_, t)| Self::from_toml_str(t, &[]))
    }

    /// The `kind` of this controller.
    pub fn kind(&self) -> &'static str {
        match self.law {
            LawParams::Smc1(_) => "smc1",
            LawParams::Smc2(_) => "smc2",
            LawParams::Smc3(_) => "smc3",
            LawParams::Pid(_) => "pid",
        }
    }

    /// Checks every parameter, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        match self.law {
            LawParams::Smc1(p) => {
                check_span("surface_time_constant_s", p.surface_time_constant_s, MAX_TIME_CONSTANT_S)?;
                check_span("boundary_layer_m", p.boundary_layer_m, MAX_BOUNDARY_LAYER_M)?;
                check_span("amplitude_pa", p.amplitude_pa, MAX_COMMAND_PA)?;
            }
            LawParams::Smc2(p) => {
                check_span("surface_time_constant_s", p.surface_time_constant_s, MAX_TIME_CONSTANT_S)?;
                check_span("boundary_layer_m", p.boundary_layer_m, MAX_BOUNDARY_LAYER_M)?;
                check_span("amplitude_slow_pa", p.amplitude_slow_pa, MAX_COMMAND_PA)?;
                check_span("amplitude_fast_pa", p.amplitude_fast_pa, MAX_COMMAND_PA)?;
                if p.amplitude_fast_pa >= p.amplitude_slow_pa {
                    return Err(Error::input(
                        "amplitude_fast_pa",
                        p.amplitude_fast_pa,
                        format!("less than amplitude_slow_pa = {} (eq. 15: β2 < β1)", p.amplitude_slow_pa),
                    ));
                }
                check_span("switch_velocity_m_s", p.switch_velocity_m_s, MAX_VELOCITY_M_S)?;
            }
            LawParams::Smc3(p) => {
                check_span("surface_time_constant_s", p.surface_time_constant_s, MAX_TIME_CONSTANT_S)?;
                check_span("boundary_layer_m", p.boundary_layer_m, MAX_BOUNDARY_LAYER_M)?;
                check_span("amplitude_pa", p.amplitude_pa, MAX_COMMAND_PA)?;
                check_range("coulomb_estimate_n", p.coulomb_estimate_n, 0.0, 1e6)?;
                check_span("friction_sign_velocity_m_s", p.friction_sign_velocity_m_s, MAX_VELOCITY_M_S)?;
            }
            LawParams::Pid(p) => {
                check_range("kp_pa_per_m", p.kp_pa_per_m, 0.0, 1e12)?;
                check_range("ki_pa_per_m_s", p.ki_pa_per_m_s, 0.0, 1e12)?;
                check_range("kd_pa_s_per_m", p.kd_pa_s_per_m, 0.0, 1e12)?;
                check_range("integral_limit_pa", p.integral_limit_pa, 0.0, MAX_COMMAND_PA)?;
                check_span("output_limit_pa", p.output_limit_pa, MAX_COMMAND_PA)?;
            }
        }
        self.estimator.validate()
    }

    /// The parameters as a TOML file (with `kind`).
    pub fn to_toml_string(&self) -> String {
        let mut table = match self.law {
            LawParams::Smc1(p) => toml::Table::try_from(p),
            LawParams::Smc2(p) => toml::Table::try_from(p),
            LawParams::Smc3(p) => toml::Table::try_from(p),
            LawParams::Pid(p) => toml::Table::try_from(p),
        }
        .expect("controller parameters serialize");
        table.extend(toml::Table::try_from(self.estimator).expect("estimator parameters serialize"));
        table.insert("kind".into(), toml::Value::String(self.kind().into()));
        toml::to_string(&table).expect("serializes")
    }

    /// The controller for a rig.
    pub fn build(&self, rig: &Rig) -> Box<dyn Controller> {
        let k = PlantKnowledge::from_rig(rig);
        let e = self.estimator;
        match self.law {
            LawParams::Smc1(p) => Box::new(LawController::new(p, e, k)),
            LawParams::Smc2(p) => Box::new(LawController::new(p, e, k)),
            LawParams::Smc3(p) => Box::new(LawController::new(p, e, k)),
            LawParams::Pid(p) => Box::new(LawController::new(Pid::new(p), e, k)),
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::Plant;

    fn rig(overrides: &[(&str, &str)]) -> Rig {
        let o: Vec<(String, String)> = overrides.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Rig::builtin("desai2011", &o).unwrap().unwrap()
    }

    #[test]
    fn filtered_difference_follows_a_ramp() {
        let mut e = VelocityEstimator::new(10.0, 0.002);
        let slope = 0.03;
        let mut v = 0.0;
        for k in 0..500 {
            v = e.update(0.01 + slope * k as f64 * 0.002);
        }
        assert!((v - slope).abs() < 1e-9 * slope.max(1.0), "{v}");
    }

    /// Sample times of a loop at 500 Hz with jitter and one 30 ms gap.
    fn jittered_times(n: usize) -> Vec<f64> {
        let mut t = 12.5; // a wall clock: does not start at 0
        let mut out = vec![];
        for k in 0..n {
            out.push(t);
            t += match k {
                300 => 0.030,                       // the loop is 28 ms late
                _ if k % 7 == 3 => 0.0031,          // late
                _ if k % 7 == 4 => 0.0009,          // catching up
                _ => 0.002,
            };
        }
        out
    }

    #[test]
    fn sample_interval_snaps_to_the_period_and_falls_back_to_it() {
        let t = 0.002;
        assert_eq!(sample_interval(3.0 * t - 2.0 * t, t), t);
        assert_eq!(sample_interval(0.03, t), 0.03);
        assert_eq!(sample_interval(f64::NAN, t), t);
        assert_eq!(sample_interval(0.0, t), t);
        assert_eq!(sample_interval(-0.01, t), t);
    }

    #[test]
    fn filtered_difference_gives_the_slope_of_an_irregularly_sampled_ramp() {
        let mut e = VelocityEstimator::new(10.0, 0.002);
        let slope = 0.03;
        let times = jittered_times(600);
        for (k, &t) in times.iter().enumerate() {
            let v = e.update_at(t, 0.01 + slope * (t - times[0]));
            if k > 200 {
                assert!((v - slope).abs() < 1e-6 * slope, "sample {k} (dt {}): {v}", e.interval_s);
            }
        }
        // without the time stamps the 30 ms gap would look like a 15-fold speed
        let mut naive = VelocityEstimator::new(10.0, 0.002);
        let peak = times
            .iter()
            .map(|&t| naive.update(0.01 + slope * (t - times[0])))
            .skip(200)
            .fold(0.0f64, f64::max);
        assert!(peak > 2.0 * slope, "{peak}");
    }

    #[test]
    fn observer_gives_the_slope_of_an_irregularly_sampled_ramp() {
        let k = PlantKnowledge::from_rig(&rig(&[]));
        for horizon in [0.0, 0.0265] {
            let mut e = VelocityEstimator::with_observer(&k, 40.0, horizon);
            let slope = 0.02;
            let times = jittered_times(800);
            for (i, &t) in times.iter().enumerate() {
                let v = e.update_at(t, 0.01 + slope * (t - times[0]));
                e.command(0.0, f64::NAN);
                if i > 250 {
                    assert!((v - slope).abs() < 1e-4 * slope, "H {horizon}, sample {i} (dt {}): {v}", e.interval_s);
                }
            }
        }
    }

    #[test]
    fn a_full_observer_queue_is_a_fault_not_a_dropped_command() {
        // Samples 1 µs apart (a loop gone wrong): more commands within the
        // model's delay than one per period. The estimate becomes NaN (the
        // output then too: the supervisor's safe state), it never forgets a command.
        let k = PlantKnowledge::from_rig(&rig(&[]));
        let mut o = ModelObserver::new(&k, 40.0, 0.0);
        let capacity = o.commands.capacity();
        let mut v = 0.0;
        for i in 0..=capacity + 1 {
            v = o.update_at(i as f64 * 1e-6, 0.01);
            assert!(i <= capacity || v.is_nan(), "sample {i}: {v}");
            o.command(1000.0, f64::NAN);
        }
        assert!(o.queue_full && v.is_nan());
        o.reset();
        assert!(!o.queue_full && o.update_at(0.0, 0.01).is_finite());
    }

    #[test]
    fn observer_replays_a_late_command_for_as_long_as_it_was_held() {
        // A 5000 Pa command whose next sample came 12 ms late was held 12 ms:
        // the replayed line (unit DC gain) integrates it to 60 Pa s.
        let k = PlantKnowledge::from_rig(&rig(&[]));
        let t = k.period_s;
        let mut fresh = ModelObserver::new(&k, 40.0, 0.0);
        let mut tau = 0.0;
        for i in 0..6 {
            fresh.update_at(tau, 0.01);
            fresh.command(if i == 5 { 5000.0 } else { 0.0 }, f64::NAN);
            tau += t;
        }
        fresh.update_at(5.0 * t + 0.012, 0.01);
        fresh.command(0.0, f64::NAN);
        let mut s = Cascade::steady(0.0);
        let total = fresh.integrate(&mut s, 0.0, 2.0);
        assert!((total - 5000.0 * 0.012).abs() < 1e-3 * 60.0, "{total}");
    }

    #[test]
    fn observer_error_poles_are_where_they_were_placed() {
        let k = PlantKnowledge::from_rig(&rig(&[]));
        let f = 30.0;
        let o = ModelObserver::new(&k, f, 0.0);
        let (t, m) = (k.period_s, k.mass_kg);
        let phi: Mat3 = [[1.0, t, t * t / (2.0 * m)], [0.0, 1.0, t / m], [0.0, 0.0, 1.0]];
        // error dynamics (I − L H) Φ
        let mut a = phi;
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] -= o.gain[i] * phi[0][j];
            }
        }
        let p = (-2.0 * std::f64::consts::PI * f * t).exp();
        let trace = a[0][0] + a[1][1] + a[2][2];
        let minors = a[0][0] * a[1][1] - a[0][1] * a[1][0] + a[0][0] * a[2][2] - a[0][2] * a[2][0] + a[1][1] * a[2][2]
            - a[1][2] * a[2][1];
        let d = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
        // (z − p)³ = z³ − 3p z² + 3p² z − p³
        assert!((trace - 3.0 * p).abs() < 1e-9, "{trace}");
        assert!((minors - 3.0 * p * p).abs() < 1e-9, "{minors}");
        assert!((d - p * p * p).abs() < 1e-9, "{d}");
    }

    #[test]
    fn mat_inv_inverts() {
        let a: Mat3 = [[2.0, 1.0, 0.5], [0.0, 3.0, 1.0], [1.0, 0.0, 4.0]];
        let p = mat_mul(&a, &mat_inv(&a));
        for i in 0..3 {
            for j in 0..3 {
                assert!((p[i][j] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn observer_reports_the_slope_of_a_ramp_after_its_transient() {
        // No command beyond the nominal pressures: the modelled force is the rod
        // bias, which the disturbance state absorbs; the ramp's slope remains.
        let k = PlantKnowledge::from_rig(&rig(&[]));
        let mut e = VelocityEstimator::with_observer(&k, 30.0, 0.0);
        let slope = 0.02;
        let mut v = 0.0;
        for i in 0..1000 {
            let x = 0.01 + slope * i as f64 * k.period_s;
            v = e.update(x);
            e.command(0.0, f64::NAN);
        }
        assert!((v - slope).abs() < 1e-6, "{v}");
        let o = e.observer.as_ref().unwrap();
        assert!((o.disturbance_n + k.rod_bias_force_n).abs() < 1e-3, "{}", o.disturbance_n);
    }

    #[test]
    fn observer_holds_zero_at_rest() {
        let k = PlantKnowledge::from_rig(&rig(&[]));
        let mut e = VelocityEstimator::with_observer(&k, 30.0, 0.0265);
        for i in 0..200 {
            let v = e.update(0.05);
            e.command(if i % 2 == 0 { 3000.0 } else { -3000.0 }, f64::NAN);
            if i as f64 * k.period_s > 1.5 * REST_DETECT_S {
                assert_eq!(v, 0.0);
            }
        }
    }

    /// Drives the frictionless plant with a known command sequence and checks
    /// the observer's velocity now, and its prediction a line delay ahead,
    /// against the plant's true velocity.
    #[test]
    fn observer_tracks_and_predicts_the_frictionless_plant() {
        let r = rig(&[
            ("friction.coulomb_n", "0"),
            ("friction.stribeck_n", "0"),
            ("friction.viscous_n_s_per_m", "0"),
            ("piston.initial_position_m", "0.07"),
        ]);
        let plant = Plant::new(&r).unwrap();
        let k = PlantKnowledge::from_rig(&r);
        let h = r.line.delay_s;
        let mut now = VelocityEstimator::with_observer(&k, 30.0, 0.0);
        let mut ahead = VelocityEstimator::with_observer(&k, 30.0, h);
        let mut s = plant.initial_state();
        let n = 400;
        let (mut v_true, mut v_now, mut v_pred) = (vec![], vec![], vec![]);
        for i in 0..n {
            let t = i as f64 * plant.period_s;
            let x = plant.encoder_counts(&s) as f64 * plant.count_m;
            v_true.push(s.piston.v_m_s);
            v_now.push(now.update(x));
            v_pred.push(ahead.update(x));
            // hold the piston near its start: bias compensation plus a slow sine
            let u = -k.rod_bias_force_n / k.control_area_m2 + 400.0 * (2.0 * std::f64::consts::PI * 2.0 * t).sin();
            now.command(u, f64::NAN);
            ahead.command(u, f64::NAN);
            let (_, _, p1) = plant.command_path.realise(plant.nominal_pa + u);
            let (_, _, p2) = plant.command_path.realise(plant.nominal_pa - u);
            plant.set_commands(&mut s, p1, p2).unwrap();
            for _ in 0..plant.substeps {
                plant.step(&mut s);
            }
        }
        let lead = (h / plant.period_s).round() as usize;
        let peak = v_true.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(peak > 0.02, "{peak}");
        // after the transient (the plant now starts with the chambers balancing
        // the rod bias, the model at nominal pressures: d absorbs the difference)
        for i in 200..n - lead {
            assert!((v_now[i] - v_true[i]).abs() < 0.05 * peak, "now at {i}: {} vs {}", v_now[i], v_true[i]);
            // the prediction within 10 % (3.3 mm/s of 35 mm/s since the plant starts balanced)
            assert!((v_pred[i] - v_true[i + lead]).abs() < 0.1 * peak, "ahead at {i}: {} vs {}", v_pred[i], v_true[i + lead]);
        }
    }

    #[test]
    fn observer_parameters_are_validated() {
        let text = include_str!("../../../controllers/smc1.toml");
        let o = |k: &str, v: &str| vec![(k.to_string(), v.to_string())];
        assert!(ControllerConfig::from_toml_str(text, &o("velocity_observer_hz", "-1")).is_err());
        assert!(ControllerConfig::from_toml_str(text, &o("velocity_horizon_s", "2")).is_err());
        let both = vec![("velocity_observer_hz".to_string(), "0".to_string()), ("velocity_horizon_s".to_string(), "0.02".to_string())];
        assert!(ControllerConfig::from_toml_str(text, &both).is_err());
    }
}

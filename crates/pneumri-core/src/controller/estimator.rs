//! Velocity estimators: the sample interval, the filtered difference, and the choice between it and the model observer (`VelocityEstimator`).

use super::*;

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

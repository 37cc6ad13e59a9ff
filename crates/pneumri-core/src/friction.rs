//! Friction of the slider, eq. (9), opposing motion, with stick–slip.
//!
//! Eq. (9) as printed, F = 1.1 sgn(v) + 0.2 v + 0.5 e^(−(v/0.04)²) sgn(v), is the
//! magnitude of the force resisting a velocity v; the plant applies it with the
//! sign opposite to v (eq. (6) adds it with a + sign, which only holds if the
//! force is understood as already carrying that sign). At v = 0 eq. (9) gives
//! nothing, so the piston would never stick; the Karnopp treatment used here
//! holds the piston at rest while the applied force stays below the static
//! level Fc + Fs (1.6 N times the position factor) and lets it break away
//! above it. The whole of eq. (9) is scaled by the rig's position map.

use serde::{Deserialize, Serialize};

use crate::error::{check_range, check_span, Error, Result};
/// Eq. (9)'s coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionLaw {
    /// Coulomb level [N]
    pub coulomb_n: f64,
    /// viscous coefficient [N s/m]
    pub viscous_n_s_per_m: f64,
    /// Stribeck excess over Coulomb at zero speed [N]
    pub stribeck_n: f64,
    /// Stribeck velocity [m/s]
    pub stribeck_velocity_m_s: f64,
}

impl FrictionLaw {
    /// Magnitude of the sliding friction at speed |v| (eq. 9), unscaled [N].
    #[inline]
    pub fn sliding_magnitude(&self, speed: f64) -> f64 {
        let r = speed / self.stribeck_velocity_m_s;
        self.coulomb_n + self.stribeck_n * (-r * r).exp() + self.viscous_n_s_per_m * speed
    }

    /// Karnopp stick–slip over one substep at velocity `v` under the applied
    /// force `force` (everything but friction) with the position factor
    /// `factor`: None while the piston sticks (inside the stick window and
    /// |force| at most the static level, friction then holds the force);
    /// otherwise the friction force, opposing the motion or, when breaking
    /// away, the force [N].
    #[inline]
    pub fn karnopp(&self, v: f64, force: f64, factor: f64, stick_velocity_m_s: f64) -> Option<f64> {
        if v.abs() < stick_velocity_m_s {
            let static_n = factor * self.static_level();
            if force.abs() <= static_n {
                return None;
            }
            Some(-force.signum() * factor * self.sliding_magnitude(v.abs()))
        } else {
            Some(-v.signum() * factor * self.sliding_magnitude(v.abs()))
        }
    }

    /// Largest force the stuck piston resists, unscaled [N].
    #[inline]
    pub fn static_level(&self) -> f64 {
        self.coulomb_n + self.stribeck_n
    }
}

/// Piecewise-linear interpolation of (xs, ys) at x, constant beyond the ends.
pub fn interp_clamped(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let n = xs.len();
    if x <= xs[0] {
        return ys[0];
    }
    if x >= xs[n - 1] {
        return ys[n - 1];
    }
    // The maps are short (a handful of points): a linear scan is fastest.
    let mut i = 1;
    while xs[i] < x {
        i += 1;
    }
    let (x0, x1, y0, y1) = (xs[i - 1], xs[i], ys[i - 1], ys[i]);
    y0 + (y1 - y0) * (x - x0) / (x1 - x0)
}

/// Friction, eq. (9), scaled along the stroke; opposes motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Friction {
    /// Coulomb level Fc [N]
    pub coulomb_n: f64,
    /// viscous coefficient b [N s/m]
    pub viscous_n_s_per_m: f64,
    /// Stribeck excess Fs: static friction is Fc + Fs [N]
    pub stribeck_n: f64,
    /// Stribeck velocity vs [m/s]
    pub stribeck_velocity_m_s: f64,
    /// Karnopp stick window: below this speed the piston may stick [m/s]
    pub stick_velocity_m_s: f64,
    /// positions of the friction map, increasing [m]
    pub position_m: Vec<f64>,
    /// friction scale factor at each position, piecewise linear, held beyond the ends [-]
    pub scale: Vec<f64>,
}

impl Friction {
    /// The map's scale factor at position `x` (piecewise linear, held beyond the ends).
    #[inline]
    pub fn factor_at(&self, x: f64) -> f64 {
        interp_clamped(&self.position_m, &self.scale, x)
    }

    /// Checks every value of the section; the first violation names its key.
    pub fn validate(&self) -> Result<()> {
        let f = self;
        check_range("friction.coulomb_n", f.coulomb_n, 0.0, 1e6)?;
        check_range("friction.viscous_n_s_per_m", f.viscous_n_s_per_m, 0.0, 1e9)?;
        check_range("friction.stribeck_n", f.stribeck_n, 0.0, 1e6)?;
        check_span("friction.stribeck_velocity_m_s", f.stribeck_velocity_m_s, 100.0)?;
        check_span("friction.stick_velocity_m_s", f.stick_velocity_m_s, 1.0)?;
        if f.position_m.is_empty() || f.position_m.len() != f.scale.len() {
            return Err(Error::input(
                "friction.scale",
                format!("{} values", f.scale.len()),
                format!("one value per entry of friction.position_m ({} entries, at least 1)", f.position_m.len()),
            ));
        }
        for (i, w) in f.position_m.windows(2).enumerate() {
            if !(w[1] > w[0]) {
                return Err(Error::input(
                    format!("friction.position_m[{}]", i + 1),
                    w[1],
                    format!("strictly increasing positions (previous is {})", w[0]),
                ));
            }
        }
        for (i, &p) in f.position_m.iter().enumerate() {
            check_range(&format!("friction.position_m[{i}]"), p, -1.0, 10.0)?;
        }
        for (i, &s) in f.scale.iter().enumerate() {
            check_range(&format!("friction.scale[{i}]"), s, 0.0, 1e3)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq9_values() {
        let f = FrictionLaw { coulomb_n: 1.1, viscous_n_s_per_m: 0.2, stribeck_n: 0.5, stribeck_velocity_m_s: 0.04 };
        assert!((f.sliding_magnitude(0.0) - 1.6).abs() < 1e-15);
        let v: f64 = 0.04;
        assert!((f.sliding_magnitude(v) - (1.1 + 0.2 * v + 0.5 * (-1.0f64).exp())).abs() < 1e-15);
        assert!((f.static_level() - 1.6).abs() < 1e-15);
    }
}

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

use crate::rig::Rig;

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
    pub fn from_rig(rig: &Rig) -> Self {
        let f = &rig.friction;
        FrictionLaw {
            coulomb_n: f.coulomb_n,
            viscous_n_s_per_m: f.viscous_n_s_per_m,
            stribeck_n: f.stribeck_n,
            stribeck_velocity_m_s: f.stribeck_velocity_m_s,
        }
    }

    /// Magnitude of the sliding friction at speed |v| (eq. 9), unscaled [N].
    #[inline]
    pub fn sliding_magnitude(&self, speed: f64) -> f64 {
        let r = speed / self.stribeck_velocity_m_s;
        self.coulomb_n + self.stribeck_n * (-r * r).exp() + self.viscous_n_s_per_m * speed
    }

    /// Largest force the stuck piston resists, unscaled [N].
    #[inline]
    pub fn static_level(&self) -> f64 {
        self.coulomb_n + self.stribeck_n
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

//! An external force on the piston with the sensor that measures it (the
//! needle in tissue, a test load): what the tick senses (`step::sense`) and
//! what the plant feels (`step::advance`). Its own module, below both the tick
//! and the force models, so neither imports the other.

/// An external force acting on the piston, with the sensor that measures it.
pub trait ExternalForce: Send {
    /// Force along +x at the true position and velocity, at time t [N].
    fn force(&mut self, t_s: f64, x_m: f64, v_m_s: f64) -> f64;
    /// The measured force given to the controller (sensor model) [N]; NaN for none.
    fn measure(&mut self, t_s: f64, true_force_n: f64) -> f64 {
        let _ = t_s;
        true_force_n
    }
    /// The sensor's reading before any compensation, at the last `measure` [N];
    /// by default the value `measure` returned.
    fn raw_reading(&self) -> f64 {
        f64::NAN
    }
}

//! Setpoints that change at run time, and the loop's published state.
//!
//! The robot server (`pneumri serve`) runs the loop without a profile: another
//! thread writes the setpoint, the loop reads it at every tick, and the loop
//! publishes the measured position, whether the axis has settled, and a fault.
//! Everything is an atomic: neither side ever waits for the other (the fault
//! record, written once, goes through a `try_lock` on the loop's side).
//!
//! Settled: |setpoint − position| ≤ `SETTLED_BAND_M` (at least 2 encoder
//! counts) and no count change for `SETTLED_STILL_S`.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

use crate::supervisor::FaultRecord;

/// The settled band [m]: 0.1 mm, the needle placement the navigation protocol
/// asks for (issue 13: the final tip within 0.1 mm of the target); 8 counts of
/// the LIN-500. The SMC controllers come to rest (held by friction) anywhere in
/// a band of a few tenths of a mm around the setpoint, so a tighter band would
/// leave most moves unfinished; a move that comes to rest outside it never
/// reports arrival.
pub const SETTLED_BAND_M: f64 = 0.1e-3;
/// The band is never narrower than this many encoder counts (a coarse encoder).
pub const SETTLED_MIN_COUNTS: f64 = 2.0;
/// How long the encoder must not change to call the axis at rest [s]: 0.2 s is
/// some 20 control periods and longer than a stick-slip pause of a slow approach.
pub const SETTLED_STILL_S: f64 = 0.2;

/// One axis's setpoint source and published state (all SI).
#[derive(Debug)]
pub struct LiveSetpoint {
    /// the wanted position [m] as f64 bits; NaN: hold where the axis is (the loop
    /// replaces it by the measured position at its next tick)
    setpoint_bits: AtomicU64,
    position_bits: AtomicU64,
    t_bits: AtomicU64,
    settled: AtomicBool,
    running: AtomicBool,
    ended: AtomicBool,
    fault: Mutex<Option<FaultRecord>>,
}

impl Default for LiveSetpoint {
    fn default() -> Self {
        LiveSetpoint {
            setpoint_bits: AtomicU64::new(f64::NAN.to_bits()),
            position_bits: AtomicU64::new(f64::NAN.to_bits()),
            t_bits: AtomicU64::new(f64::NAN.to_bits()),
            settled: AtomicBool::new(false),
            running: AtomicBool::new(false),
            ended: AtomicBool::new(false),
            fault: Mutex::new(None),
        }
    }
}

/// What the loop has published.
#[derive(Debug, Clone, Copy)]
pub struct Published {
    pub setpoint_m: f64,
    pub position_m: f64,
    pub t_s: f64,
    pub settled: bool,
    /// the loop has run its first tick and not yet ended
    pub running: bool,
    pub ended: bool,
    pub fault: Option<FaultRecord>,
}

impl LiveSetpoint {
    /// A new setpoint [m] (the loop clamps it to the soft limits).
    pub fn set(&self, x_m: f64) {
        self.settled.store(false, Ordering::Release);
        self.setpoint_bits.store(x_m.to_bits(), Ordering::Release);
    }

    /// Hold where the axis is at the loop's next tick.
    pub fn hold(&self) {
        self.set(f64::NAN);
    }

    pub fn read(&self) -> Published {
        let f = |a: &AtomicU64| f64::from_bits(a.load(Ordering::Acquire));
        Published {
            setpoint_m: f(&self.setpoint_bits),
            position_m: f(&self.position_bits),
            t_s: f(&self.t_bits),
            settled: self.settled.load(Ordering::Acquire),
            running: self.running.load(Ordering::Acquire),
            ended: self.ended.load(Ordering::Acquire),
            fault: self.fault.lock().map(|g| *g).unwrap_or(None),
        }
    }

    /// Loop side: the setpoint for this tick, given the measured position; a
    /// hold request becomes the measured position. Clamped to [lo, hi].
    pub fn take(&self, position_m: f64, lo: f64, hi: f64) -> f64 {
        let bits = self.setpoint_bits.load(Ordering::Acquire);
        let x = f64::from_bits(bits);
        if x.is_nan() {
            let held = position_m.clamp(lo, hi);
            // a move_to written meanwhile wins over the hold
            let _ = self.setpoint_bits.compare_exchange(bits, held.to_bits(), Ordering::AcqRel, Ordering::Acquire);
            return f64::from_bits(self.setpoint_bits.load(Ordering::Acquire)).clamp(lo, hi);
        }
        x.clamp(lo, hi)
    }

    /// Loop side: publish this tick's measurement.
    pub fn publish(&self, t_s: f64, position_m: f64, settled: bool) {
        self.position_bits.store(position_m.to_bits(), Ordering::Release);
        self.t_bits.store(t_s.to_bits(), Ordering::Release);
        self.settled.store(settled, Ordering::Release);
        self.running.store(true, Ordering::Release);
    }

    /// Loop side: a latched fault (never blocks: a reader holding the lock for
    /// its copy is retried at the next tick by the caller).
    pub fn publish_fault(&self, f: FaultRecord) -> bool {
        match self.fault.try_lock() {
            Ok(mut g) => {
                *g = Some(f);
                self.settled.store(false, Ordering::Release);
                true
            }
            Err(_) => false,
        }
    }

    /// Loop side: the loop has ended.
    pub fn end(&self) {
        self.running.store(false, Ordering::Release);
        self.ended.store(true, Ordering::Release);
    }
}

/// The settled test of one axis, tick by tick.
#[derive(Debug, Clone)]
pub struct SettleWatch {
    band_m: f64,
    last_counts: i64,
    still_since_s: f64,
}

impl SettleWatch {
    pub fn new(count_m: f64) -> Self {
        SettleWatch { band_m: SETTLED_BAND_M.max(SETTLED_MIN_COUNTS * count_m) * (1.0 + 1e-9), last_counts: i64::MIN, still_since_s: f64::NAN }
    }

    pub fn update(&mut self, t_s: f64, counts: i64, position_m: f64, setpoint_m: f64) -> bool {
        if counts != self.last_counts {
            self.last_counts = counts;
            self.still_since_s = t_s;
        }
        (setpoint_m - position_m).abs() <= self.band_m && t_s - self.still_since_s >= SETTLED_STILL_S - 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hold_becomes_the_measured_position_and_a_later_move_wins() {
        let s = LiveSetpoint::default();
        assert_eq!(s.take(0.01, 0.0, 0.1), 0.01);
        assert_eq!(s.take(0.02, 0.0, 0.1), 0.01, "the held setpoint stays where the axis was");
        s.set(0.05);
        assert_eq!(s.take(0.02, 0.0, 0.1), 0.05);
        s.set(0.5);
        assert_eq!(s.take(0.02, 0.0, 0.1), 0.1, "clamped to the soft limit");
    }

    #[test]
    fn settled_needs_the_band_and_a_still_encoder() {
        let c = 12.7e-6;
        let mut w = SettleWatch::new(c);
        // 0.099 mm off, still: settled after 0.2 s, not before
        let near = 100.0 * c + 0.099e-3;
        assert!(!w.update(0.0, 100, 100.0 * c, near));
        assert!(!w.update(0.19, 100, 100.0 * c, near));
        assert!(w.update(0.2, 100, 100.0 * c, near));
        // a count change restarts the wait
        assert!(!w.update(0.25, 101, 101.0 * c, near));
        // 0.101 mm off is never settled
        let mut w = SettleWatch::new(c);
        w.update(0.0, 100, 100.0 * c, 100.0 * c + 0.101e-3);
        assert!(!w.update(1.0, 100, 100.0 * c, 100.0 * c + 0.101e-3));
        // a coarse encoder: 2 counts at least
        let mut w = SettleWatch::new(1e-3);
        w.update(0.0, 10, 10e-3, 11.9e-3);
        assert!(w.update(0.3, 10, 10e-3, 11.9e-3));
    }
}

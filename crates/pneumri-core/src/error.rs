//! The one error type of the core.
//!
//! Every rejected input names the field, the value given and what is allowed, so
//! that the CLI and the bindings can show it to the user as it is.

use std::fmt;

/// An error of the core.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A value given by the user is not allowed.
    Input {
        /// dotted name of the field, e.g. `piston.mass_kg`
        field: String,
        /// the value as given
        value: String,
        /// what is allowed, e.g. `a finite number > 0`
        allowed: String,
    },
    /// A file could not be parsed at all (syntax), with the parser's message.
    Parse(String),
    /// A fault of the model during a run (not the user's input), e.g. a full
    /// delay queue: the run stops rather than silently losing a command.
    Fault(String),
}

impl Error {
    /// An `Error::Input` from anything printable.
    pub fn input(field: impl Into<String>, value: impl fmt::Display, allowed: impl Into<String>) -> Self {
        Error::Input { field: field.into(), value: value.to_string(), allowed: allowed.into() }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Input { field, value, allowed } => {
                write!(f, "{field}: got {value}; allowed: {allowed}")
            }
            Error::Parse(msg) | Error::Fault(msg) => write!(f, "{msg}"),
        }
    }
}

impl std::error::Error for Error {}

/// The core's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// A number as a person reads it in a message: plain for everyday
/// magnitudes, in exponent form when huge or tiny (1e308, not 309 digits).
pub fn fmt_number(value: f64) -> String {
    let a = value.abs();
    if value.is_finite() && value != 0.0 && !(1e-4..1e15).contains(&a) {
        format!("{value:e}")
    } else {
        format!("{value}")
    }
}

/// Checks that `value` is finite and lies in `[lo, hi]`; names `field` otherwise.
pub fn check_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<f64> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(Error::input(field, fmt_number(value), format!("a finite number in [{lo}, {hi}]")))
    }
}

/// Checks that `value` is finite and strictly positive.
pub fn check_positive(field: &str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::input(field, fmt_number(value), "a finite number > 0"))
    }
}

/// The most samples a step response computes (80 MB per signal): memory and
/// time stay finite for any duration and time step.
pub const MAX_RESPONSE_SAMPLES: f64 = 1e7;

/// Checks that `duration_s / dt_s` samples stay within `MAX_RESPONSE_SAMPLES`.
pub fn check_sample_count(field: &str, duration_s: f64, dt_s: f64) -> Result<()> {
    let n = duration_s / dt_s;
    if !(n <= MAX_RESPONSE_SAMPLES) {
        return Err(Error::input(
            field,
            format!("{} s at dt_s = {} s ({n:.3e} samples)", fmt_number(duration_s), fmt_number(dt_s)),
            format!("at most {MAX_RESPONSE_SAMPLES:e} samples: duration_s / dt_s <= {MAX_RESPONSE_SAMPLES:e}"),
        ));
    }
    Ok(())
}

/// A finite number in (0, `max`], naming `field` (an upper bound keeps memory,
/// time and every derived quantity finite; docs/rig.md, Limits).
pub fn check_span(field: &str, value: f64, max: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 && value <= max {
        Ok(value)
    } else {
        Err(Error::input(field, fmt_number(value), format!("a finite number in (0, {max:e}]")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_and_tiny_values_are_shown_in_exponent_form() {
        assert_eq!(fmt_number(1e308), "1e308");
        assert_eq!(fmt_number(1e-12), "1e-12");
        assert_eq!(fmt_number(0.675), "0.675");
        assert_eq!(fmt_number(f64::NAN), "NaN");
        let e = check_span("piston.mass_kg", 1e308, 1e3).unwrap_err().to_string();
        assert_eq!(e, "piston.mass_kg: got 1e308; allowed: a finite number in (0, 1e3]");
    }
}

//! pneumri-core: the physics of a pneumatic robot with long transmission
//! lines (valve, line, chamber, piston, friction), its controllers and the
//! fixed-step simulator. Pure computation: no I/O, no threads outside
//! `sim::simulate_batch`, no allocation in the plant's step.
//!
//! The shape follows MuJoCo: an immutable description (`Rig`, compiled by
//! `Model::compile` into a `Model`) and the run's mutable `Data`, advanced by
//! one tick (`step`).

pub mod controller;
pub mod daq;
pub mod error;
pub mod external;
pub mod friction;
pub mod hardware;
pub mod hysteresis;
pub mod line;
pub mod line_distributed;
pub mod metrics;
pub mod model;
pub mod needle;
pub mod parse;
pub mod plant;
pub mod pressure;
pub mod profile;
pub mod rng;
pub mod rig;
pub mod signals;
pub mod sim;
pub mod step;
// further physics modules (added by their features):
// -- modules --

pub use controller::{Controller, ControllerConfig, Measurement};
pub use error::{Error, Result};
pub use model::{Data, Model};
pub use plant::{Plant, PlantState};
pub use profile::Profile;
pub use rig::Rig;
pub use sim::{simulate, simulate_batch, RunResult, Sample, SIGNALS};

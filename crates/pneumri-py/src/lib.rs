//! Python bindings of pneumri-core (`pneumri._core`): conversion and error
//! mapping only. The Python package `pneumri` wraps these in its public API.

use pyo3::prelude::*;

mod errors;
mod sim;
mod force;
mod line;
mod rt;
// -- modules --

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    sim::register(m)?;
    force::register(m)?;
    line::register(m)?;
    rt::register(m)?;
    // -- register --
    Ok(())
}

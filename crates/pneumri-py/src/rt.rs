//! Real-time runner bindings: the loop (`rt_run`), the virtual rig
//! (`VirtualRig`, `virtual_rig_request`) and metrics of logged runs. Every
//! long call runs with the GIL released.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

use crate::sim::metrics_dict;
use pyo3::types::PyDict;

use pneumri_core::metrics::run_metrics;
use pneumri_rt::config::Backend;
use pneumri_rt::protocol::{fault, Request};
use pneumri_rt::virtual_rig::{self, FaultPlan};
use pneumri_rt::{RtError, RunOptions};

use crate::errors::input_error;
use crate::sim::{PyControllerConfig, PyProfile, PyRig};

fn rt_err(e: RtError) -> PyErr {
    match e {
        RtError::Input(m) => input_error(m),
        other => PyRuntimeError::new_err(other.to_string()),
    }
}


/// Runs the real-time loop. Returns a dict (ticks, overruns, fault, ...);
/// a supervisor fault is reported in it, not raised.
#[pyfunction]
#[pyo3(signature = (rig, controller, profile, *, backend=None, address=None, log=None, duration_s=None, status=false, controller_name=None, live=None, lockstep=false))]
#[allow(clippy::too_many_arguments)]
fn rt_run<'py>(
    py: Python<'py>,
    rig: &PyRig,
    controller: &PyControllerConfig,
    profile: &PyProfile,
    backend: Option<&str>,
    address: Option<String>,
    log: Option<PathBuf>,
    duration_s: Option<f64>,
    status: bool,
    controller_name: Option<String>,
    live: Option<String>,
    lockstep: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let mut opts = RunOptions::new(rig.inner.clone(), controller.inner, profile.inner.clone());
    if let Some(b) = backend {
        opts.backend = Some(Backend::parse(b).map_err(|e| rt_err(e.into()))?);
    }
    if let Some(n) = controller_name {
        opts.controller_name = n;
    }
    opts.address = address;
    opts.log_path = log;
    opts.duration_s = duration_s;
    opts.status = status;
    opts.live = live;
    opts.lockstep = lockstep;
    opts.stop = Arc::new(AtomicBool::new(false));
    let report = py.detach(|| pneumri_rt::run(opts)).map_err(rt_err)?;
    let d = PyDict::new(py);
    d.set_item("backend", report.backend)?;
    d.set_item("ticks", report.ticks)?;
    d.set_item("expected_ticks", report.expected_ticks)?;
    d.set_item("overruns", report.overruns)?;
    d.set_item("skipped_ticks", report.skipped_ticks)?;
    d.set_item("dropped_records", report.dropped_records)?;
    d.set_item("fault", report.fault.map(|f| f.cause.as_str()))?;
    d.set_item("fault_message", report.fault_message)?;
    d.set_item("fifo", report.setup.fifo)?;
    d.set_item("memory_locked", report.setup.memory_locked)?;
    d.set_item("warnings", report.setup.warnings)?;
    d.set_item("jitter_p50_s", report.jitter_s[0])?;
    d.set_item("jitter_p99_s", report.jitter_s[1])?;
    d.set_item("jitter_max_s", report.jitter_s[2])?;
    d.set_item("duration_s", report.duration_s)?;
    d.set_item("periods_s", report.periods_s)?;
    d.set_item("metrics", metrics_dict(py, &report.metrics)?)?;
    Ok(d)
}

/// The virtual rig server (the simulator's plant behind the UDP protocol).
#[pyclass(name = "VirtualRig", module = "pneumri._core")]
pub struct PyVirtualRig {
    inner: Option<virtual_rig::VirtualRig>,
}

#[pymethods]
impl PyVirtualRig {
    /// `lockstep`: one control period per WRITE instead of the wall clock;
    /// `tissue`: the rig's `[tissue]` phantom in front of the needle.
    #[new]
    #[pyo3(signature = (rig, address, lockstep=false, tissue=false))]
    fn new(py: Python<'_>, rig: &PyRig, address: &str, lockstep: bool, tissue: bool) -> PyResult<Self> {
        let rig = rig.inner.clone();
        let address = address.to_string();
        let mut inner = py.detach(|| virtual_rig::VirtualRig::bind(&rig, &address)).map_err(rt_err)?;
        inner.set_lockstep(lockstep);
        if tissue {
            inner.with_tissue(&rig).map_err(rt_err)?;
        }
        Ok(PyVirtualRig { inner: Some(inner) })
    }

    /// "host:port" the rig listens on.
    #[getter]
    fn address(&self) -> PyResult<String> {
        Ok(self.inner.as_ref().ok_or_else(|| PyRuntimeError::new_err("virtual rig already served"))?.local_addr().to_string())
    }

    /// Plans fault `name` at plant time `at_s` (each run after a RESET).
    #[pyo3(signature = (name, at_s, param=f64::NAN))]
    fn plan_fault(&mut self, name: &str, at_s: f64, param: f64) -> PyResult<()> {
        let code = fault::code(name).ok_or_else(|| {
            let names: Vec<&str> = fault::NAMES.iter().map(|(n, _)| *n).collect();
            input_error(format!("--fault: got \"{name}\"; allowed: {}", names.join(", ")))
        })?;
        self.inner.as_mut().ok_or_else(|| PyRuntimeError::new_err("virtual rig already served"))?.plan_fault(FaultPlan { code, param, at_s });
        Ok(())
    }

    /// Serves until a SHUTDOWN request or SIGINT/SIGTERM (GIL released), or,
    /// with `parent_pid`, until that process is no longer this one's parent.
    /// Returns (requests, plant time [s]).
    #[pyo3(signature = (parent_pid=None))]
    fn serve(&mut self, py: Python<'_>, parent_pid: Option<u32>) -> PyResult<(u64, f64)> {
        let mut rig = self.inner.take().ok_or_else(|| PyRuntimeError::new_err("virtual rig already served"))?;
        if let Some(pid) = parent_pid {
            rig.watch_parent(pid);
        }
        let stop = AtomicBool::new(false);
        let r = py.detach(|| rig.serve(&stop)).map_err(rt_err)?;
        Ok((r.requests, r.plant_time_s))
    }
}

/// Sends one protocol request (kind, arg, a, b) to a rig and returns the reply's
/// (counter, t_s, x_true_m), raising if it does not answer within `timeout_s`.
#[pyfunction]
#[pyo3(signature = (address, kind, arg=0, a=f64::NAN, b=f64::NAN, timeout_s=1.0))]
fn virtual_rig_request(py: Python<'_>, address: &str, kind: u16, arg: u32, a: f64, b: f64, timeout_s: f64) -> PyResult<(u32, f64, f64)> {
    let req = Request { kind, seq: 0x7fff_0001, arg, a, b };
    let r = py.detach(|| virtual_rig::send_request(address, req, Duration::from_secs_f64(timeout_s))).map_err(rt_err)?;
    Ok((r.counter, r.t_s, r.x_true_m))
}

/// Metrics of logged samples (t [s], x [m]) against profile segments; the
/// encoder count `count_m` [m] is the p2p's "reached the setpoint" band, and
/// `x_true` [m] the true position where the log has it.
#[pyfunction]
#[pyo3(signature = (t, x, segments, count_m=0.0, x_true=None))]
fn rt_metrics<'py>(py: Python<'py>, t: Vec<f64>, x: Vec<f64>, segments: Vec<(f64, f64, f64, f64)>, count_m: f64, x_true: Option<Vec<f64>>) -> PyResult<Bound<'py, PyDict>> {
    let m = run_metrics(&t, &x, x_true.as_deref(), &segments, count_m);
    metrics_dict(py, &m)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyVirtualRig>()?;
    m.add_function(wrap_pyfunction!(rt_run, m)?)?;
    m.add_function(wrap_pyfunction!(virtual_rig_request, m)?)?;
    m.add_function(wrap_pyfunction!(rt_metrics, m)?)?;
    m.add("RT_TICK_FIELDS", pneumri_rt::log::TICK_FIELDS.to_vec())?;
    m.add("RT_FAULT_NAMES", fault::NAMES.iter().map(|(n, _)| *n).collect::<Vec<_>>())?;
    Ok(())
}

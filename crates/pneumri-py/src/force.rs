//! Bindings of `pneumri_core::hysteresis`: Prandtl–Ishlinskii models for the
//! fiber-optic force sensor.  Type conversion and error mapping only; the
//! Python layer (`pneumri.force`) builds the user-facing API on top.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use pneumri_core::hysteresis::{self, DeadZones, ModifiedPlayHysteresis, PlayHysteresis};
use pneumri_core::Model;

use crate::errors::{input_error, ToPyResult};
use crate::sim::PyRig;

/// The samples of a 1-D float64 array (copied only if it is not contiguous).
fn samples(x: &PyReadonlyArray1<'_, f64>) -> Vec<f64> {
    match x.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => x.as_array().iter().copied().collect(),
    }
}

/// A Prandtl–Ishlinskii model with state:
/// `y = offset + sum_i weights[i] * play(x; thresholds[i])`.
///
/// `apply` continues from the current state and advances it.
#[pyclass(name = "PlayHysteresis", module = "pneumri._core")]
#[derive(Clone)]
pub struct PyPlayHysteresis {
    inner: PlayHysteresis,
}

#[pymethods]
impl PyPlayHysteresis {
    #[new]
    #[pyo3(signature = (thresholds, weights, initial_state=None, offset=0.0))]
    fn new(thresholds: Vec<f64>, weights: Vec<f64>, initial_state: Option<Vec<f64>>, offset: f64) -> PyResult<Self> {
        let mut inner = PlayHysteresis::new(thresholds, weights).py()?.with_offset(offset).py()?;
        if let Some(s) = initial_state {
            inner.set_state(&s).py()?;
        }
        Ok(Self { inner })
    }

    /// Runs the model over `x` (1-D float64), returns the output, advances the state.
    fn apply<'py>(&mut self, py: Python<'py>, x: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = samples(&x);
        let inner = &mut self.inner;
        let out = py.detach(|| {
            let mut out = vec![0.0; x.len()];
            inner.apply_slice(&x, &mut out).map(|_| out)
        });
        Ok(PyArray1::from_vec(py, out.py()?))
    }

    /// The exact inverse, starting from the state consistent with the current one.
    fn inverse(&self) -> Self {
        Self { inner: self.inner.inverse() }
    }

    /// Sets the operator outputs (must be admissible).
    fn set_state(&mut self, state: Vec<f64>) -> PyResult<()> {
        self.inner.set_state(&state).py()
    }

    /// Puts every operator at rest at input `x`.
    fn relax(&mut self, x: f64) -> PyResult<()> {
        self.inner.relax(x).py()
    }

    #[getter]
    fn thresholds(&self) -> Vec<f64> {
        self.inner.thresholds().to_vec()
    }

    #[getter]
    fn weights(&self) -> Vec<f64> {
        self.inner.weights().to_vec()
    }

    #[getter]
    fn offset(&self) -> f64 {
        self.inner.offset()
    }

    #[getter]
    fn state(&self) -> Vec<f64> {
        self.inner.state().to_vec()
    }

    /// The output that corresponds to the current state.
    #[getter]
    fn output(&self) -> f64 {
        self.inner.output()
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        format!("PlayHysteresis({} operators, offset={})", self.inner.len(), self.inner.offset())
    }
}

/// The modified Prandtl–Ishlinskii model `y = D[PI[x]]` (dead zones after the
/// PI; an inverse applies the inverse dead zones first).
#[pyclass(name = "ModifiedPlayHysteresis", module = "pneumri._core")]
#[derive(Clone)]
pub struct PyModifiedPlayHysteresis {
    inner: ModifiedPlayHysteresis,
}

#[pymethods]
impl PyModifiedPlayHysteresis {
    #[new]
    #[pyo3(signature = (thresholds, weights, deadzone_thresholds, deadzone_weights, initial_state=None, offset=0.0))]
    fn new(
        thresholds: Vec<f64>,
        weights: Vec<f64>,
        deadzone_thresholds: Vec<f64>,
        deadzone_weights: Vec<f64>,
        initial_state: Option<Vec<f64>>,
        offset: f64,
    ) -> PyResult<Self> {
        let mut pi = PlayHysteresis::new(thresholds, weights).py()?.with_offset(offset).py()?;
        if let Some(s) = initial_state {
            pi.set_state(&s).py()?;
        }
        let dz = DeadZones::new(deadzone_thresholds, deadzone_weights).py()?;
        Ok(Self { inner: ModifiedPlayHysteresis::new(pi, dz) })
    }

    /// Runs the model over `x`, returns the output, advances the state.
    fn apply<'py>(&mut self, py: Python<'py>, x: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = samples(&x);
        let inner = &mut self.inner;
        let out = py.detach(|| {
            let mut out = vec![0.0; x.len()];
            inner.apply_slice(&x, &mut out).map(|_| out)
        });
        Ok(PyArray1::from_vec(py, out.py()?))
    }

    /// The exact inverse, starting from the state consistent with the current one.
    fn inverse(&self) -> Self {
        Self { inner: self.inner.inverse() }
    }

    /// Sets the state of the PI part.
    fn set_state(&mut self, state: Vec<f64>) -> PyResult<()> {
        self.inner.pi_mut().set_state(&state).py()
    }

    /// Puts every operator of the PI part at rest at its input `u`.
    fn relax(&mut self, u: f64) -> PyResult<()> {
        self.inner.pi_mut().relax(u).py()
    }

    #[getter]
    fn thresholds(&self) -> Vec<f64> {
        self.inner.pi().thresholds().to_vec()
    }

    #[getter]
    fn weights(&self) -> Vec<f64> {
        self.inner.pi().weights().to_vec()
    }

    #[getter]
    fn offset(&self) -> f64 {
        self.inner.pi().offset()
    }

    #[getter]
    fn state(&self) -> Vec<f64> {
        self.inner.pi().state().to_vec()
    }

    #[getter]
    fn deadzone_thresholds(&self) -> Vec<f64> {
        self.inner.deadzones().thresholds().to_vec()
    }

    #[getter]
    fn deadzone_weights(&self) -> Vec<f64> {
        self.inner.deadzones().weights().to_vec()
    }

    /// True for an inverse model (dead zones applied before the PI part).
    #[getter]
    fn deadzones_first(&self) -> bool {
        self.inner.deadzones_first()
    }
}

/// The outputs of play operators of the given thresholds over `x`, as an
/// array of shape `(len(x), len(thresholds))` (the regressors of identification).
#[pyfunction]
#[pyo3(signature = (x, thresholds, initial_state=None))]
fn play_outputs<'py>(
    py: Python<'py>,
    x: PyReadonlyArray1<'py, f64>,
    thresholds: Vec<f64>,
    initial_state: Option<Vec<f64>>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let x = samples(&x);
    let n = thresholds.len();
    let out = py.detach(|| {
        let mut out = vec![0.0; x.len() * n];
        hysteresis::play_outputs(&thresholds, initial_state.as_deref(), &x, &mut out).map(|_| out)
    });
    PyArray1::from_vec(py, out.py()?).reshape([x.len(), n])
}

/// The rig's force sensor (`[force_sensor]` frame hysteresis and noise,
/// `[hardware.force]` volt map, `[daq]` analog input) over true forces `force`
/// [N], from rest: a dict of arrays `volts` (what the DAQ delivers), `raw` (its
/// inverse volt map, the loop's reading) and `compensated` (the exact PI
/// inverse of the frame applied to `raw`).
#[pyfunction]
fn force_sensor_read<'py>(py: Python<'py>, rig: &PyRig, force: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyDict>> {
    let force = samples(&force);
    if let Some(k) = force.iter().position(|f| !f.is_finite()) {
        return Err(input_error(format!("force[{k}]: got {}; allowed: a finite force in N", force[k])));
    }
    let sensor = Model::compile(&rig.inner).py()?.force_sensor;
    let (volts, raw, compensated) = py.detach(|| {
        let mut st = sensor.initial_state();
        let (mut volts, mut raw, mut compensated) = (Vec::with_capacity(force.len()), Vec::with_capacity(force.len()), Vec::with_capacity(force.len()));
        for &f in &force {
            sensor.read(&mut st, f);
            volts.push(st.last_volts);
            raw.push(st.last_raw_n);
            compensated.push(st.last_compensated_n);
        }
        (volts, raw, compensated)
    });
    let d = PyDict::new(py);
    d.set_item("volts", PyArray1::from_vec(py, volts))?;
    d.set_item("raw", PyArray1::from_vec(py, raw))?;
    d.set_item("compensated", PyArray1::from_vec(py, compensated))?;
    Ok(d)
}

/// Raw readings `raw` [N] of the rig's force sensor, compensated with the exact
/// PI inverse of its frame hysteresis from rest (as the simulation compensates
/// in the loop); without `[force_sensor]` the frame is ideal and `raw` is returned.
#[pyfunction]
fn force_sensor_compensate<'py>(py: Python<'py>, rig: &PyRig, raw: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let raw = samples(&raw);
    if let Some(k) = raw.iter().position(|f| !f.is_finite()) {
        return Err(input_error(format!("raw[{k}]: got {}; allowed: a finite reading in N", raw[k])));
    }
    let sensor = Model::compile(&rig.inner).py()?.force_sensor;
    let out = py.detach(|| {
        let mut st = sensor.initial_state();
        raw.iter().map(|&r| sensor.compensate_reading(&mut st, r)).collect::<Vec<f64>>()
    });
    Ok(PyArray1::from_vec(py, out))
}

/// Adds the force-sensing classes and functions to `pneumri._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPlayHysteresis>()?;
    m.add_class::<PyModifiedPlayHysteresis>()?;
    m.add_function(wrap_pyfunction!(play_outputs, m)?)?;
    m.add_function(wrap_pyfunction!(force_sensor_read, m)?)?;
    m.add_function(wrap_pyfunction!(force_sensor_compensate, m)?)?;
    Ok(())
}

//! `cb._native`: the group's in-process runner as an environment for Python
//! ([`cb_group::env::SectionEnv`]), one call per Poincaré section. `cb.gym` wraps it in
//! Gymnasium's API. This crate holds only the conversion to Python values; what an episode,
//! an action and a reward are is `cb_group::env`'s.

use cb_group::env::{EnvError, SectionEnv};
use cb_learner::LearnTask;
use cb_shm_types::SectionSample;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn err(e: EnvError) -> PyErr {
    match e {
        EnvError::Action(_) => PyValueError::new_err(e.to_string()),
        _ => PyRuntimeError::new_err(e.to_string()),
    }
}

/// The section's fields a caller reads beside the observation.
fn info<'py>(py: Python<'py>, s: &SectionSample) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("tick", s.header.tick)?;
    d.set_item("section_index", s.section_index)?;
    d.set_item("time_s", s.time_s)?;
    d.set_item("psi_roll", s.psi_roll)?;
    d.set_item("psi_pitch", s.psi_pitch)?;
    d.set_item("psi_roll_rate", s.psi_roll_rate)?;
    d.set_item("psi_pitch_rate", s.psi_pitch_rate)?;
    d.set_item("u", s.u)?;
    d.set_item("fallen", s.fallen)?;
    d.set_item("reset_count", s.reset_count)?;
    d.set_item("base_pos", s.base_pos.to_vec())?;
    Ok(d)
}

/// The task as an environment: `reset(seed)` → (x^f, info); `step(u_deg)` →
/// (x^f, reward, terminated, truncated, info). x^f is a list of 26 floats (rad, rad/s).
#[pyclass(name = "SectionEnv", unsendable)]
struct PySectionEnv {
    env: SectionEnv,
}

#[pymethods]
impl PySectionEnv {
    /// An environment of `task` ("stepping" or "walking").
    #[new]
    fn new(task: &str) -> PyResult<Self> {
        let task = match task {
            "stepping" => LearnTask::Stepping,
            "walking" => LearnTask::Walking,
            t => {
                return Err(PyValueError::new_err(format!(
                    "task `{t}`: `stepping` or `walking`"
                )))
            }
        };
        Ok(Self {
            env: SectionEnv::new(task),
        })
    }

    /// The action range, degrees: (low, high).
    fn action_range(&self) -> (f64, f64) {
        let [lo, hi] = self.env.action_range();
        (lo, hi)
    }

    /// Sections per episode at most.
    fn sections_per_trial(&self) -> usize {
        self.env.sections_per_trial()
    }

    /// The amplitude a reset answers the last section with, degrees.
    fn reset_amplitude(&self) -> f64 {
        self.env.reset_amplitude()
    }

    /// The group seed in force.
    fn seed(&self) -> u64 {
        self.env.seed()
    }

    /// Starts an episode (see `cb_group::env::SectionEnv::reset`).
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Vec<f64>, Bound<'py, PyDict>)> {
        let s = self.env.reset(seed).map_err(err)?;
        Ok((s.xf.to_vec(), info(py, &s)?))
    }

    /// One section: the amplitude `u_deg` (clipped to the range) until the next.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        u_deg: f64,
    ) -> PyResult<(Vec<f64>, f64, bool, bool, Bound<'py, PyDict>)> {
        let r = self.env.step(u_deg).map_err(err)?;
        Ok((
            r.section.xf.to_vec(),
            r.reward,
            r.terminated,
            r.truncated,
            info(py, &r.section)?,
        ))
    }
}

/// The contract fingerprint of the Rust side this module was built with.
#[pyfunction]
fn contract() -> String {
    cb_runtime::contract::fingerprint_hex()
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySectionEnv>()?;
    m.add_function(wrap_pyfunction!(contract, m)?)?;
    Ok(())
}

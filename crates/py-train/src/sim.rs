//! `hmmarl.Simulator`: the bare rod simulator (no task, no tracking, no reward) for physics
//! users: commands in physical units, node positions and wall forces as numpy arrays,
//! snapshot/restore.

use numpy::ndarray::Array2;
use numpy::prelude::*;
use numpy::{AllowTypeChange, PyArray1, PyArray2, PyArrayLike2};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use rod_sim::{Action, CArm, DeviceAction, DeviceId, SimParams, SimState, TubeNetwork, V3};

use crate::convert;
use crate::{EnvConfigError, SimulatorError};

fn device_id(name: &str) -> PyResult<DeviceId> {
    match name {
        "guidewire" | "wire" => Ok(DeviceId::Guidewire),
        "catheter" => Ok(DeviceId::Catheter),
        other => Err(EnvConfigError::new_err(format!(
            "unknown device `{other}`: expected `guidewire` or `catheter`"
        ))),
    }
}

fn points_array<'py>(py: Python<'py>, points: &[V3]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = points.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    Array2::from_shape_vec((points.len(), 3), flat)
        .expect("3 values a point")
        .into_pyarray(py)
}

/// A simulator state (`Simulator.snapshot()`); picklable. Restoring it into a simulator of the
/// same anatomy and devices continues bit for bit.
#[pyclass(module = "hmmarl._native", frozen)]
#[derive(Clone)]
pub(crate) struct SimSnapshot {
    state: SimState,
}

impl SimSnapshot {
    pub(crate) fn from_state(state: SimState) -> Self {
        Self { state }
    }
}

#[pymethods]
impl SimSnapshot {
    /// FNV-1a hash of every bit of the state: equal hashes, equal states.
    #[getter]
    fn bit_hash(&self) -> u64 {
        self.state.bit_hash()
    }

    /// Control steps taken when it was taken.
    #[getter]
    fn steps(&self) -> u64 {
        self.state.steps
    }

    /// The state as bytes (JSON; numbers in shortest round-trip form, so exact).
    fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let json = serde_json::to_vec(&self.state)
            .map_err(|err| SimulatorError::new_err(err.to_string()))?;
        Ok(PyBytes::new(py, &json))
    }

    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let f = py
            .import("hmmarl._native")?
            .getattr("snapshot_from_bytes")?;
        Ok((f, (self.to_bytes(py)?,)))
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.state == other.state
    }

    fn __repr__(&self) -> String {
        format!(
            "SimSnapshot(steps={}, nodes={}, bit_hash={:#018x})",
            self.state.steps,
            self.state.nodes.len(),
            self.state.bit_hash()
        )
    }
}

/// A snapshot from `SimSnapshot.to_bytes()`.
#[pyfunction]
pub(crate) fn snapshot_from_bytes(data: &[u8]) -> PyResult<SimSnapshot> {
    let state: SimState = serde_json::from_slice(data)
        .map_err(|err| SimulatorError::new_err(format!("not a simulator snapshot: {err}")))?;
    Ok(SimSnapshot { state })
}

/// The rod simulator of one anatomy with two devices.
#[pyclass(module = "hmmarl._native")]
pub(crate) struct Simulator {
    sim: rod_sim::Simulator<TubeNetwork>,
    carm: CArm,
}

#[pymethods]
impl Simulator {
    /// `anatomy`: preset name or JSON file; `devices`: preset (`realistic`, `paper`) or TOML
    /// file; `friction`: wall friction coefficient; `substeps`: physics substeps per control
    /// step; `mouth_search`: rod-sim's mouth-wide lumen search; `carm`: (LAO, cranial) degrees
    /// of the projection.
    #[new]
    #[pyo3(signature = (anatomy="patient-01", devices="realistic", friction=None, substeps=None, mouth_search=true, carm=(20.0, 5.0)))]
    fn new(
        anatomy: &str,
        devices: &str,
        friction: Option<f64>,
        substeps: Option<u32>,
        mouth_search: bool,
        carm: (f64, f64),
    ) -> PyResult<Self> {
        let tree = convert::anatomy(anatomy)?;
        let devices = convert::devices(devices)?;
        let mut params = SimParams::default();
        if let Some(mu) = friction {
            if !(mu.is_finite() && mu >= 0.0) {
                return Err(EnvConfigError::new_err(format!(
                    "friction = {mu} is invalid: must be >= 0"
                )));
            }
            params.friction_coefficient = mu;
        }
        if let Some(k) = substeps {
            if !(1..=64).contains(&k) {
                return Err(EnvConfigError::new_err(format!(
                    "substeps = {k} is invalid: must be 1-64"
                )));
            }
            params.substeps = k;
        }
        if !(carm.0.is_finite() && carm.1.is_finite()) {
            return Err(EnvConfigError::new_err("carm angles must be finite"));
        }
        let network = TubeNetwork::from_vessel_tree(&tree).with_mouth_search(mouth_search);
        Ok(Self {
            sim: rod_sim::Simulator::new(network, devices, params),
            carm: CArm {
                lao_deg: carm.0,
                cranial_deg: carm.1,
            },
        })
    }

    /// One control step with `action` = [wire mm/s, wire deg/s, catheter mm/s, catheter deg/s]
    /// (clipped to the speed limits). Returns the step report as a dict.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let a = convert::action(action)?;
        if let Some(k) = a.iter().position(|v| !v.is_finite()) {
            return Err(crate::ActionError::new_err(format!(
                "action[{k}] = {} is not finite",
                a[k]
            )));
        }
        let report = self.sim.step(&Action {
            guidewire: DeviceAction {
                translation_mm_s: f64::from(a[0]),
                rotation_deg_s: f64::from(a[1]),
            },
            catheter: DeviceAction {
                translation_mm_s: f64::from(a[2]),
                rotation_deg_s: f64::from(a[3]),
            },
        });
        let d = PyDict::new(py);
        d.set_item(
            "status",
            crate::env::SOLVER_STATUSES[report.status.severity() as usize],
        )?;
        d.set_item("iterations", report.iterations)?;
        d.set_item("max_contact_force_n", report.max_contact_force_n)?;
        d.set_item("proximal_force_n", report.proximal_force_n)?;
        d.set_item("max_penetration_mm", report.max_penetration_mm)?;
        Ok(d)
    }

    /// All nodes of the shared coaxial curve, entry first, `[n, 3]` mm (LPS).
    #[getter]
    fn nodes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        points_array(py, self.sim.nodes())
    }

    /// Arc length of each node from the entry, mm.
    #[getter]
    fn arclength_mm<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.sim.state().arclength_mm)
    }

    /// Wall contact (normal) force per node, N.
    #[getter]
    fn contact_forces_n<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.sim.contact_forces_n())
    }

    /// One device's nodes (`guidewire` or `catheter`), entry first, `[k, 3]` mm.
    fn device_nodes<'py>(
        &self,
        py: Python<'py>,
        device: &str,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(points_array(py, self.sim.device_nodes(device_id(device)?)))
    }

    /// A device's tip position, mm.
    fn tip_position<'py>(
        &self,
        py: Python<'py>,
        device: &str,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let p = self.sim.tip_position(device_id(device)?);
        Ok(PyArray1::from_slice(py, &[p.x, p.y, p.z]))
    }

    /// A device's tip direction (unit vector).
    fn tip_direction<'py>(
        &self,
        py: Python<'py>,
        device: &str,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let p = self.sim.tip_direction(device_id(device)?);
        Ok(PyArray1::from_slice(py, &[p.x, p.y, p.z]))
    }

    /// Inserted length of (guidewire, catheter), mm.
    #[getter]
    fn insertion_mm<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.sim.state().insertion_mm)
    }

    /// Proximal rotation of (guidewire, catheter), degrees (accumulated).
    #[getter]
    fn rotation_deg<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(
            py,
            &[
                self.sim.rotation_deg(DeviceId::Guidewire),
                self.sim.rotation_deg(DeviceId::Catheter),
            ],
        )
    }

    /// The tracked points in 3-D: leading tip, 2 mm and 4 mm behind it, `[3, 3]` mm.
    #[getter]
    fn tracking_points<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        points_array(py, &self.sim.tracking_points())
    }

    /// Image-plane coordinates (u, v) of `points` (`[k, 3]` mm) in the C-arm view, `[k, 2]`.
    fn project<'py>(
        &self,
        py: Python<'py>,
        points: PyArrayLike2<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = points.as_array();
        if p.ncols() != 3 {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "points must have shape [k, 3], got {:?}",
                p.shape()
            )));
        }
        let flat: Vec<f64> = p
            .rows()
            .into_iter()
            .flat_map(|r| self.carm.project(V3::new(r[0], r[1], r[2])))
            .collect();
        Ok(Array2::from_shape_vec((p.nrows(), 2), flat)
            .expect("2 values a point")
            .into_pyarray(py))
    }

    /// Control steps taken.
    #[getter]
    fn steps(&self) -> u64 {
        self.sim.state().steps
    }

    /// The simulator settings (control period, speed limits, friction, ...).
    #[getter]
    fn params(&self) -> PyResult<String> {
        serde_json::to_string(self.sim.params())
            .map_err(|err| SimulatorError::new_err(err.to_string()))
    }

    /// The complete state.
    fn snapshot(&self) -> SimSnapshot {
        SimSnapshot {
            state: self.sim.snapshot(),
        }
    }

    /// Continues from a snapshot (of a simulator of the same anatomy and devices).
    fn restore(&mut self, snapshot: &SimSnapshot) -> PyResult<()> {
        self.sim
            .restore(&snapshot.state)
            .map_err(|err| SimulatorError::new_err(format!("cannot restore the snapshot: {err}")))
    }
}

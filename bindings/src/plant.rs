//! `havis.Plant`: the isolator's physical parameters (`havis_core::params::PlantParams`).
//!
//! # Design
//! An immutable value (frozen pyclass) around `PlantParams`: built from keyword arguments
//! or a dict over the reference plant, validated by `PlantParams::validate` (the error names
//! the field and its range), changed only by `replace(**kw)` into a new value. Field names
//! are the core type's serde names (havis-core's `serde` feature, through `pythonize`):
//! kwargs and dicts are laid over the base plant's serde dict and read back by
//! `PlantParams`' derived `Deserialize`, and `to_dict` is its serde form, so no field list
//! is kept here.

use havis_core::params::PlantParams;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// `p` as a dict in the core's serde form: one key per field, in declaration order.
fn as_dict<'py>(py: Python<'py>, p: &PlantParams) -> PyResult<Bound<'py, PyDict>> {
    let d = pythonize::pythonize(py, p).map_err(|e| PyValueError::new_err(format!("Plant: {e}")))?;
    Ok(d.cast_into::<PyDict>()?)
}

/// Plant(**params): the 1-DOF isolator's parameters, SI units.
///
/// Any field not given keeps its reference value (docs/plant.md: 72 kg on three air
/// springs, K = 88.8 kN/m, 5.59 Hz, damping ratio 0.128). Fields: mass_kg, spring_area_m2,
/// spring_count, pressure_pa, heat_ratio, bellows_stiffness_n_per_m,
/// actuator_stiffness_n_per_m, volume_m3, damping_n_s_per_m, force_constant_n_per_a,
/// resistance_ohm, inductance_h, voltage_limit_v.
///
/// Raises TypeError for an unknown keyword and ValueError (naming the field and its range)
/// for a value PlantParams.validate() refuses. Immutable: use replace(**kw) for a variant.
#[pyclass(frozen, eq, module = "havis", from_py_object)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plant(pub PlantParams);

/// `base` with the `(name, value)` pairs applied, validated.
fn build(base: PlantParams, items: Option<&Bound<'_, PyDict>>, unknown_is_type_error: bool) -> PyResult<PlantParams> {
    let Some(items) = items else {
        base.validate().map_err(|e| PyValueError::new_err(format!("Plant: {e}")))?;
        return Ok(base);
    };
    let fields = as_dict(items.py(), &base)?;
    for (k, v) in items.iter() {
        let name: String = k.extract().map_err(|_| PyTypeError::new_err(format!("Plant field {k}: must be a str")))?;
        if !fields.contains(&name)? {
            let known: Vec<String> = fields.keys().iter().map(|k| k.to_string()).collect();
            let msg = format!("unknown Plant field '{name}': expected one of {}", known.join(", "));
            return Err(if unknown_is_type_error { PyTypeError::new_err(msg) } else { PyValueError::new_err(msg) });
        }
        let value: f64 =
            v.extract().map_err(|_| PyTypeError::new_err(format!("Plant field {name} = {v}: must be a number")))?;
        fields.set_item(name, value)?;
    }
    let p: PlantParams = pythonize::depythonize(&fields).map_err(|e| PyValueError::new_err(format!("Plant: {e}")))?;
    p.validate().map_err(|e| PyValueError::new_err(format!("Plant: {e}")))?;
    Ok(p)
}

#[pymethods]
impl Plant {
    #[new]
    #[pyo3(signature = (**params))]
    fn new(params: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Ok(Self(build(PlantParams::REFERENCE, params, true)?))
    }

    /// Plant.from_dict(d): a plant from a dict of fields (missing ones take the reference
    /// values); ValueError for an unknown key or a value out of range.
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyDict>) -> PyResult<Self> {
        Ok(Self(build(PlantParams::REFERENCE, Some(d), false)?))
    }

    /// Plant.reference(): the reference plant (same as Plant()).
    #[staticmethod]
    fn reference() -> Self {
        Self(PlantParams::REFERENCE)
    }

    /// replace(**params): a copy with the given fields changed (validated like Plant()).
    #[pyo3(signature = (**params))]
    fn replace(&self, params: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Ok(Self(build(self.0, params, true)?))
    }

    /// drifted(): the "drifted" plant of docs/reference-experiment.md (payload +25 %, stiffness
    /// -15 %, damping -30 %), PlantParams::drifted().
    fn drifted(&self) -> Self {
        Self(self.0.drifted())
    }

    /// to_dict(): every field by name (Plant.from_dict(p.to_dict()) == p).
    #[allow(clippy::wrong_self_convention)] // pyo3 methods take &self
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        as_dict(py, &self.0)
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let mut f = Vec::new();
        for (k, v) in as_dict(py, &self.0)?.iter() {
            f.push(format!("{k}={:?}", v.extract::<f64>()?));
        }
        Ok(format!("havis.Plant({})", f.join(", ")))
    }

    /// Total stiffness K = Keq + Ky (eqs. 16, 18), N/m.
    #[getter]
    fn stiffness_n_per_m(&self) -> f64 {
        self.0.stiffness_n_per_m()
    }
    /// Undamped natural frequency sqrt(K/M)/(2 pi), Hz.
    #[getter]
    fn natural_frequency_hz(&self) -> f64 {
        self.0.natural_frequency_hz()
    }
    /// Damping ratio C0 / (2 sqrt(K M)).
    #[getter]
    fn damping_ratio(&self) -> f64 {
        self.0.damping_ratio()
    }
    /// Base-displacement gain cancelling eq. (24)'s numerator constant, K R / KE, V/m.
    #[getter]
    fn cancelling_kpb(&self) -> f64 {
        self.0.cancelling_kpb()
    }

    /// Payload mass M, kg.
    #[getter]
    fn mass_kg(&self) -> f64 {
        self.0.mass_kg
    }
    /// Effective area of one air spring A_R, m^2.
    #[getter]
    fn spring_area_m2(&self) -> f64 {
        self.0.spring_area_m2
    }
    /// Number of air springs in parallel.
    #[getter]
    fn spring_count(&self) -> f64 {
        self.0.spring_count
    }
    /// Reference absolute pressure P_R, Pa.
    #[getter]
    fn pressure_pa(&self) -> f64 {
        self.0.pressure_pa
    }
    /// Ratio of specific heats m.
    #[getter]
    fn heat_ratio(&self) -> f64 {
        self.0.heat_ratio
    }
    /// Bellows stiffness K0, N/m.
    #[getter]
    fn bellows_stiffness_n_per_m(&self) -> f64 {
        self.0.bellows_stiffness_n_per_m
    }
    /// Actuator displacement stiffness Ky, N/m (negative for a permanent magnet).
    #[getter]
    fn actuator_stiffness_n_per_m(&self) -> f64 {
        self.0.actuator_stiffness_n_per_m
    }
    /// Volume V_R of springs plus surge tank, m^3.
    #[getter]
    fn volume_m3(&self) -> f64 {
        self.0.volume_m3
    }
    /// Passive damping C0, N s/m.
    #[getter]
    fn damping_n_s_per_m(&self) -> f64 {
        self.0.damping_n_s_per_m
    }
    /// Actuator current stiffness KE, N/A.
    #[getter]
    fn force_constant_n_per_a(&self) -> f64 {
        self.0.force_constant_n_per_a
    }
    /// Coil resistance R, ohm.
    #[getter]
    fn resistance_ohm(&self) -> f64 {
        self.0.resistance_ohm
    }
    /// Coil inductance L, H.
    #[getter]
    fn inductance_h(&self) -> f64 {
        self.0.inductance_h
    }
    /// Amplifier output limit, V (symmetric).
    #[getter]
    fn voltage_limit_v(&self) -> f64 {
        self.0.voltage_limit_v
    }
}

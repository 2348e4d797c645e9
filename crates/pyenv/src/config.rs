//! `EnvConfig`: the immutable environment configuration (design §1), from/to dicts and
//! TOML/JSON files.

use std::path::Path;

use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyInt, PyTuple, PyType};
use uav_env::{EnvConfig, Fading};

use crate::args::{path_of, real, u32_of};
use crate::convert;
use crate::errors::{IntoPyResult, config_err, new_err};

/// Field names in file order (the error for an unknown field lists them).
pub(crate) const FIELDS: [&str; 18] = [
    "grid",
    "cell_m",
    "devices",
    "uavs",
    "altitude_m",
    "move_cells",
    "episode_len",
    "aoi_max",
    "bandwidth_hz",
    "packet_bits",
    "noise_w",
    "gain_ref",
    "risk_w",
    "risk_h",
    "p_risk",
    "penalty",
    "fading",
    "p_max_w",
];

/// The allowed range of integer field `name` in words, as `EnvConfig::validate` states
/// it: found by probing the field's extremes on a copy of `cfg`.
fn real_range(cfg: &EnvConfig, name: &str, set: impl Fn(&mut EnvConfig, u32)) -> Option<String> {
    [0, u32::MAX].into_iter().find_map(|x| {
        let mut probe = cfg.clone();
        set(&mut probe, x);
        match probe.validate() {
            Err(uav_env::Error::Config { field, allowed, .. }) if field == name => Some(allowed),
            _ => None,
        }
    })
}

/// A `u32` config field; an integer outside `u32` (e.g. `uavs=-1`) is reported with the
/// field's real range, not `u32`'s.
fn u32_field(
    cfg: &EnvConfig,
    name: &str,
    v: &Bound<'_, PyAny>,
    set: impl Fn(&mut EnvConfig, u32),
) -> PyResult<u32> {
    u32_of(name, v).map_err(|e| {
        let is_int = v.is_instance_of::<PyInt>() && !v.is_instance_of::<PyBool>();
        match (is_int, real_range(cfg, name, set)) {
            (true, Some(allowed)) => {
                let shown = v.str().map(|s| s.to_string()).unwrap_or_default();
                config_err(
                    name,
                    format!("invalid config field `{name}` = {shown}: {allowed}"),
                )
            }
            _ => e,
        }
    })
}

/// Sets one field from a Python value; the error names the field.
fn set_field(cfg: &mut EnvConfig, name: &str, v: &Bound<'_, PyAny>) -> PyResult<()> {
    match name {
        "grid" => cfg.grid = u32_field(cfg, name, v, |c, x| c.grid = x)?,
        "cell_m" => cfg.cell_m = real(name, v)?,
        "devices" => cfg.devices = u32_field(cfg, name, v, |c, x| c.devices = x)?,
        "uavs" => cfg.uavs = u32_field(cfg, name, v, |c, x| c.uavs = x)?,
        "altitude_m" => cfg.altitude_m = real(name, v)?,
        "move_cells" => cfg.move_cells = u32_field(cfg, name, v, |c, x| c.move_cells = x)?,
        "episode_len" => cfg.episode_len = u32_field(cfg, name, v, |c, x| c.episode_len = x)?,
        "aoi_max" => cfg.aoi_max = u32_field(cfg, name, v, |c, x| c.aoi_max = x)?,
        "bandwidth_hz" => cfg.bandwidth_hz = real(name, v)?,
        "packet_bits" => cfg.packet_bits = real(name, v)?,
        "noise_w" => cfg.noise_w = real(name, v)?,
        "gain_ref" => cfg.gain_ref = real(name, v)?,
        "risk_w" => cfg.risk_w = u32_field(cfg, name, v, |c, x| c.risk_w = x)?,
        "risk_h" => cfg.risk_h = u32_field(cfg, name, v, |c, x| c.risk_h = x)?,
        "p_risk" => cfg.p_risk = real(name, v)?,
        "penalty" => cfg.penalty = real(name, v)?,
        "p_max_w" => cfg.p_max_w = real(name, v)?,
        "fading" => {
            let s: String = v.extract().map_err(|_| {
                config_err(
                    "fading",
                    "invalid value for `fading`: expected \"none\" or \"rayleigh\"",
                )
            })?;
            cfg.fading = match s.as_str() {
                "none" => Fading::None,
                "rayleigh" => Fading::Rayleigh,
                other => {
                    return Err(config_err(
                        "fading",
                        format!(
                            "invalid value for `fading` = {other:?}: allowed \"none\" or \"rayleigh\""
                        ),
                    ));
                }
            }
        }
        other => {
            return Err(config_err(
                other,
                format!(
                    "unknown config field `{other}`; allowed: {}",
                    FIELDS.join(", ")
                ),
            ));
        }
    }
    Ok(())
}

/// Applies `key=value` pairs of a dict onto `cfg`.
fn apply(cfg: &mut EnvConfig, d: &Bound<'_, PyDict>) -> PyResult<()> {
    for (k, v) in d.iter() {
        let key: String = k
            .extract()
            .map_err(|_| config_err("config", "config keys must be str"))?;
        set_field(cfg, &key, &v)?;
    }
    Ok(())
}

/// Writes `text` to `path` atomically (the project's one atomic write), mapping failures
/// to `FileError`.
pub(crate) fn write_text(path: &Path, text: &str) -> PyResult<()> {
    uav_env::write_atomic(path, text.as_bytes()).map_err(|e| {
        let p = path.display().to_string();
        new_err::<crate::errors::FileError>(format!("{p}: {e}"), Some("path"), Some(&p))
    })
}

pub(crate) fn is_json(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
}

/// Immutable configuration of the UAV network (design §1). Every field defaults to the
/// paper's value; `EnvConfig(uavs=3)` changes only what it names. Values are validated on
/// construction: a bad one raises `ConfigError` naming the field and its allowed range.
#[pyclass(name = "EnvConfig", module = "mcqr_env", frozen, eq, from_py_object)]
#[derive(Clone, PartialEq)]
pub struct PyEnvConfig {
    pub(crate) inner: EnvConfig,
}

impl PyEnvConfig {
    /// The given config, or the paper preset.
    pub(crate) fn or_paper(cfg: Option<PyEnvConfig>) -> EnvConfig {
        cfg.map_or_else(EnvConfig::paper, |c| c.inner)
    }
}

#[pymethods]
impl PyEnvConfig {
    #[new]
    #[pyo3(signature = (**fields))]
    fn new(fields: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut inner = EnvConfig::paper();
        if let Some(d) = fields {
            apply(&mut inner, d)?;
        }
        inner.validate().py()?;
        Ok(PyEnvConfig { inner })
    }

    /// The paper's setting (Eldeeb & Alves §IV).
    #[staticmethod]
    fn paper() -> Self {
        PyEnvConfig {
            inner: EnvConfig::paper(),
        }
    }

    /// A preset by name (`"paper"`).
    #[staticmethod]
    fn preset(name: &str) -> PyResult<Self> {
        Ok(PyEnvConfig {
            inner: EnvConfig::preset(name).py()?,
        })
    }

    /// A config from a dict of fields (missing fields take the paper's values).
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyDict>) -> PyResult<Self> {
        Self::new(Some(d))
    }

    /// Parses TOML text.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        Ok(PyEnvConfig {
            inner: EnvConfig::from_toml_str(text).py()?,
        })
    }

    /// Parses JSON text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        Ok(PyEnvConfig {
            inner: EnvConfig::from_json_str(text).py()?,
        })
    }

    /// Reads a `.toml` or `.json` file (by extension; anything else is read as TOML).
    #[staticmethod]
    fn from_file(path: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyEnvConfig {
            inner: EnvConfig::from_file(path_of("path", path)?).py()?,
        })
    }

    /// A copy with the given fields changed (validated).
    #[pyo3(signature = (**fields))]
    fn replace(&self, fields: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut inner = self.inner.clone();
        if let Some(d) = fields {
            apply(&mut inner, d)?;
        }
        inner.validate().py()?;
        Ok(PyEnvConfig { inner })
    }

    /// Every field as a dict (what `from_dict` reads back).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v =
            serde_json::to_value(&self.inner).map_err(|e| config_err("config", e.to_string()))?;
        convert::to_py(py, &v)
    }

    /// TOML text.
    fn to_toml(&self) -> String {
        self.inner.to_toml_string()
    }

    /// JSON text.
    fn to_json(&self) -> String {
        self.inner.to_json_string()
    }

    /// Writes the config to `path` as JSON (`.json`) or TOML (anything else).
    fn save(&self, path: &Bound<'_, PyAny>) -> PyResult<()> {
        let p = path_of("path", path)?;
        let text = if is_json(&p) {
            self.to_json()
        } else {
            self.to_toml()
        };
        write_text(&p, &text)
    }

    /// Actions per UAV: 5·(devices + 1).
    #[getter]
    fn num_actions(&self) -> usize {
        self.inner.num_actions()
    }
    /// Length of one UAV's observation: 2 + devices.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    /// Length of the global state: 2·uavs + devices.
    #[getter]
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }

    #[getter]
    fn grid(&self) -> u32 {
        self.inner.grid
    }
    #[getter]
    fn cell_m(&self) -> f64 {
        self.inner.cell_m
    }
    #[getter]
    fn devices(&self) -> u32 {
        self.inner.devices
    }
    #[getter]
    fn uavs(&self) -> u32 {
        self.inner.uavs
    }
    #[getter]
    fn altitude_m(&self) -> f64 {
        self.inner.altitude_m
    }
    #[getter]
    fn move_cells(&self) -> u32 {
        self.inner.move_cells
    }
    #[getter]
    fn episode_len(&self) -> u32 {
        self.inner.episode_len
    }
    #[getter]
    fn aoi_max(&self) -> u32 {
        self.inner.aoi_max
    }
    #[getter]
    fn bandwidth_hz(&self) -> f64 {
        self.inner.bandwidth_hz
    }
    #[getter]
    fn packet_bits(&self) -> f64 {
        self.inner.packet_bits
    }
    #[getter]
    fn noise_w(&self) -> f64 {
        self.inner.noise_w
    }
    #[getter]
    fn gain_ref(&self) -> f64 {
        self.inner.gain_ref
    }
    #[getter]
    fn risk_w(&self) -> u32 {
        self.inner.risk_w
    }
    #[getter]
    fn risk_h(&self) -> u32 {
        self.inner.risk_h
    }
    #[getter]
    fn p_risk(&self) -> f64 {
        self.inner.p_risk
    }
    #[getter]
    fn penalty(&self) -> f64 {
        self.inner.penalty
    }
    #[getter]
    fn fading(&self) -> String {
        self.inner.fading.to_string()
    }
    #[getter]
    fn p_max_w(&self) -> f64 {
        self.inner.p_max_w
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        // Only the fields that differ from the paper preset: `EnvConfig(uavs=3)`.
        let here = serde_json::to_value(&self.inner).unwrap_or_default();
        let paper = serde_json::to_value(EnvConfig::paper()).unwrap_or_default();
        let mut parts = Vec::new();
        for f in FIELDS {
            if here.get(f) != paper.get(f) {
                let v = convert::to_py(py, &here[f])?.repr()?.to_string();
                parts.push(format!("{f}={v}"));
            }
        }
        Ok(format!("EnvConfig({})", parts.join(", ")))
    }

    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let ctor = py.get_type::<PyEnvConfig>().getattr("from_json")?;
        Ok((ctor, PyTuple::new(py, [self.to_json()])?))
    }

    /// Field names, in file order.
    #[classmethod]
    fn fields(_cls: &Bound<'_, PyType>) -> Vec<&'static str> {
        FIELDS.to_vec()
    }
}

//! Environment configuration ([`EnvConfig`]) with the paper preset and validation.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Small-scale fading model of the UAV–device links.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Fading {
    /// Free-space path loss only (the authors' code).
    #[default]
    None,
    /// Rayleigh block fading: per link and step |g|² ~ Exp(1) (paper text; design §1.4).
    Rayleigh,
}

impl std::fmt::Display for Fading {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Fading::None => "none",
            Fading::Rayleigh => "rayleigh",
        })
    }
}

/// Immutable configuration of the UAV network (design §1). Every field has the paper's
/// value as default, so a config file need only name what it changes; unknown fields are
/// an error (a typo must not silently fall back to a default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// L: the grid has L×L cells; a position is an integer cell (x, y), 0 ≤ x, y < L. Default 10.
    pub grid: u32,
    /// Distance between neighbouring cell centres, metres. Default 100.
    pub cell_m: f64,
    /// D: number of ground IoT devices. Default 10.
    pub devices: u32,
    /// I: number of UAVs (agents). Default 2.
    pub uavs: u32,
    /// h: UAV altitude, metres. Default 100.
    pub altitude_m: f64,
    /// Cells moved by one move action. Default 2.
    pub move_cells: u32,
    /// T: steps per episode. Default 100.
    pub episode_len: u32,
    /// AoI cap. Default 100.
    pub aoi_max: u32,
    /// B: bandwidth, Hz. Default 1e6.
    pub bandwidth_hz: f64,
    /// S: packet size, bits. Default 5e6.
    pub packet_bits: f64,
    /// σ²: noise power, W. Default 1e-12 (the authors label it −100 dBm but compute
    /// 1e-12 W = −90 dBm; we keep their value so results compare).
    pub noise_w: f64,
    /// β₀: channel gain at 1 m (linear). Default 1e-3 (−30 dB).
    pub gain_ref: f64,
    /// Width (x extent) of the risk region, cells. Default 4.
    pub risk_w: u32,
    /// Height (y extent) of the risk region, cells. Default 5.
    pub risk_h: u32,
    /// Probability of the penalty per UAV-step inside the risk region, in [0, 1]. Default 0.1.
    pub p_risk: f64,
    /// Penalty subtracted from the reward when the risk fires. Default 300.
    pub penalty: f64,
    /// Fading model. Default `none`.
    pub fading: Fading,
    /// Maximum transmit power of a device, W; with Rayleigh fading a packet whose required
    /// power exceeds it is lost. Default 1.0 W (30 dBm). Unused without fading.
    pub p_max_w: f64,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl EnvConfig {
    /// The paper's setting (Eldeeb & Alves §IV; the authors' published code).
    pub fn paper() -> Self {
        EnvConfig {
            grid: 10,
            cell_m: 100.0,
            devices: 10,
            uavs: 2,
            altitude_m: 100.0,
            move_cells: 2,
            episode_len: 100,
            aoi_max: 100,
            bandwidth_hz: 1e6,
            packet_bits: 5e6,
            noise_w: 1e-12,
            gain_ref: 1e-3,
            risk_w: 4,
            risk_h: 5,
            p_risk: 0.1,
            penalty: 300.0,
            fading: Fading::None,
            p_max_w: 1.0,
        }
    }

    /// A preset by name: `paper`.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            other => Err(Error::config("preset", other, "one of: paper")),
        }
    }

    /// Number of discrete actions per UAV: 5·(D + 1) (D devices or none, × 5 moves).
    pub fn num_actions(&self) -> usize {
        5 * (self.devices as usize + 1)
    }

    /// Length of one UAV's observation: (x, y, A_1..A_D).
    pub fn obs_dim(&self) -> usize {
        2 + self.devices as usize
    }

    /// Length of the global state: (x_1, y_1, …, x_I, y_I, A_1..A_D).
    pub fn state_dim(&self) -> usize {
        2 * self.uavs as usize + self.devices as usize
    }

    /// Transmit-power factor (2^(S/B) − 1)·σ²/β₀, in W per m² of squared distance.
    pub fn power_factor(&self) -> f64 {
        ((self.packet_bits / self.bandwidth_hz).exp2() - 1.0) * self.noise_w / self.gain_ref
    }

    /// Checks every field; the error names the field and its allowed range.
    pub fn validate(&self) -> Result<()> {
        fn positive(field: &'static str, v: f64) -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::config(field, v, "must be a finite number > 0"))
            }
        }
        fn non_negative(field: &'static str, v: f64) -> Result<()> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::config(field, v, "must be a finite number ≥ 0"))
            }
        }
        if !(1..=10_000).contains(&self.grid) {
            return Err(Error::config(
                "grid",
                self.grid,
                "must be in 1..=10000 cells",
            ));
        }
        if !(1..=10_000).contains(&self.devices) {
            return Err(Error::config(
                "devices",
                self.devices,
                "must be in 1..=10000",
            ));
        }
        if !(1..=1_000).contains(&self.uavs) {
            return Err(Error::config("uavs", self.uavs, "must be in 1..=1000"));
        }
        if self.risk_w == 0 || self.risk_w > self.grid {
            return Err(Error::config(
                "risk_w",
                self.risk_w,
                format!("must be in 1..={} (the grid)", self.grid),
            ));
        }
        if self.risk_h == 0 || self.risk_h > self.grid {
            return Err(Error::config(
                "risk_h",
                self.risk_h,
                format!("must be in 1..={} (the grid)", self.grid),
            ));
        }
        if self.risk_w as u64 * self.risk_h as u64 >= self.grid as u64 * self.grid as u64 {
            return Err(Error::config(
                "grid",
                self.grid,
                format!(
                    "too small for a {}×{} risk region: UAVs must be able to start outside it",
                    self.risk_w, self.risk_h
                ),
            ));
        }
        if self.move_cells == 0 || self.move_cells > self.grid {
            return Err(Error::config(
                "move_cells",
                self.move_cells,
                format!("must be in 1..={}", self.grid),
            ));
        }
        if self.episode_len == 0 {
            return Err(Error::config("episode_len", 0, "must be ≥ 1"));
        }
        if !(1..=1_000_000).contains(&self.aoi_max) {
            return Err(Error::config(
                "aoi_max",
                self.aoi_max,
                "must be in 1..=1000000",
            ));
        }
        positive("cell_m", self.cell_m)?;
        non_negative("altitude_m", self.altitude_m)?;
        positive("bandwidth_hz", self.bandwidth_hz)?;
        positive("packet_bits", self.packet_bits)?;
        non_negative("noise_w", self.noise_w)?;
        positive("gain_ref", self.gain_ref)?;
        non_negative("penalty", self.penalty)?;
        positive("p_max_w", self.p_max_w)?;
        if !(self.p_risk.is_finite() && (0.0..=1.0).contains(&self.p_risk)) {
            return Err(Error::config(
                "p_risk",
                self.p_risk,
                "must be a probability in [0, 1]",
            ));
        }
        if !self.power_factor().is_finite() {
            return Err(Error::config(
                "packet_bits",
                self.packet_bits,
                "2^(packet_bits / bandwidth_hz) overflows; use a smaller ratio",
            ));
        }
        self.check_worst_case()
    }

    /// The largest transmit power of a step, W without λ: a UAV at the far corner of the
    /// grid from the device it serves (design §1, step 2).
    pub fn max_power_w(&self) -> f64 {
        let d = self.cell_m * f64::from(self.grid - 1) * std::f64::consts::SQRT_2;
        (d * d + self.altitude_m * self.altitude_m) * self.power_factor()
    }

    /// The largest |reward| of a step with transmit cost weight `lambda`: every UAV pays
    /// the penalty and the largest power, and every AoI is at its cap.
    pub fn max_step_cost(&self, lambda: f64) -> f64 {
        let uavs = f64::from(self.uavs);
        uavs * self.penalty + lambda * uavs * self.max_power_w() + f64::from(self.aoi_max)
    }

    /// Refuses values whose worst-case power or reward is not a finite number as stored
    /// (datasets keep rewards and powers as f32), naming the field furthest from the
    /// paper's value among those that set it.
    fn check_worst_case(&self) -> Result<()> {
        let limit = f64::from(f32::MAX);
        let paper = Self::paper();
        // How far a value is from the paper's, in decades.
        let decades = |v: f64, p: f64| (v.max(f64::MIN_POSITIVE) / p).log10().abs();
        let power = self.max_power_w();
        if !(power.is_finite() && power <= limit) {
            let fields = [
                ("cell_m", self.cell_m, decades(self.cell_m, paper.cell_m)),
                (
                    "altitude_m",
                    self.altitude_m,
                    decades(self.altitude_m.max(1.0), paper.altitude_m),
                ),
                (
                    "noise_w",
                    self.noise_w,
                    decades(self.noise_w, paper.noise_w),
                ),
                (
                    "gain_ref",
                    self.gain_ref,
                    decades(self.gain_ref, paper.gain_ref),
                ),
                (
                    "packet_bits",
                    self.packet_bits,
                    decades(self.packet_bits / self.bandwidth_hz, 5.0),
                ),
            ];
            let (field, value, _) = fields
                .iter()
                .copied()
                .fold(fields[0], |a, b| if b.2 > a.2 { b } else { a });
            return Err(Error::config(
                field,
                value,
                format!(
                    "a value for which the largest transmit power ((cell_m·(grid−1)·√2)² + altitude_m²)·(2^(packet_bits/bandwidth_hz) − 1)·noise_w/gain_ref is a finite f32 (it is {power:e} W)"
                ),
            ));
        }
        let cost = f64::from(self.uavs) * self.penalty;
        if !(cost.is_finite() && cost <= limit) {
            return Err(Error::config(
                "penalty",
                self.penalty,
                format!(
                    "a value for which the worst step's penalty uavs·penalty is a finite f32 (it is {cost:e})"
                ),
            ));
        }
        Ok(())
    }

    /// Parses and validates a TOML config.
    pub fn from_toml_str(s: &str) -> Result<Self> {
        let cfg: EnvConfig = toml::from_str(s).map_err(|e| Error::Parse {
            what: "config",
            path: "<string>".into(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parses and validates a JSON config.
    pub fn from_json_str(s: &str) -> Result<Self> {
        let cfg: EnvConfig = crate::textfile::json_object(s).map_err(|message| Error::Parse {
            what: "config",
            path: "<string>".into(),
            message,
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads a `.toml` or `.json` config file (by extension; anything else is read as TOML).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = read_text(path)?;
        let parsed = if is_json(path) {
            crate::textfile::json_object::<EnvConfig>(&text)
        } else {
            toml::from_str::<EnvConfig>(&text).map_err(|e| crate::textfile::short(e.to_string()))
        };
        let cfg = parsed.map_err(|message| Error::Parse {
            what: "config",
            path: path.display().to_string(),
            message,
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// TOML text of this config.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("EnvConfig always serializes to TOML")
    }

    /// JSON text of this config.
    pub fn to_json_string(&self) -> String {
        serde_json::to_string_pretty(self).expect("EnvConfig always serializes to JSON")
    }
}

pub(crate) fn read_text(path: &Path) -> Result<String> {
    crate::textfile::read_bounded(path, "config or task file", crate::textfile::MAX_TEXT_BYTES)
}

pub(crate) fn is_json(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_preset_is_valid_and_sizes() {
        let c = EnvConfig::paper();
        c.validate().unwrap();
        assert_eq!(c.num_actions(), 55);
        assert_eq!(c.obs_dim(), 12);
        assert_eq!(c.state_dim(), 14);
        // (2^5 − 1)·1e-12/1e-3 = 3.1e-8 W/m².
        assert!((c.power_factor() - 3.1e-8).abs() < 1e-20);
    }

    #[test]
    fn toml_and_json_round_trip() {
        let mut c = EnvConfig::paper();
        c.fading = Fading::Rayleigh;
        c.uavs = 3;
        assert_eq!(EnvConfig::from_toml_str(&c.to_toml_string()).unwrap(), c);
        assert_eq!(EnvConfig::from_json_str(&c.to_json_string()).unwrap(), c);
        // Partial files fill in the paper defaults.
        let p = EnvConfig::from_toml_str("uavs = 4\n").unwrap();
        assert_eq!(p.uavs, 4);
        assert_eq!(p.grid, 10);
    }

    fn err_field(c: &EnvConfig) -> String {
        match c.validate().unwrap_err() {
            Error::Config { field, .. } => field.to_string(),
            other => panic!("unexpected {other}"),
        }
    }

    #[test]
    fn every_validation_error_names_its_field() {
        type Mutation = Box<dyn Fn(&mut EnvConfig)>;
        let cases: Vec<(&str, Mutation)> = vec![
            ("grid", Box::new(|c| c.grid = 0)),
            ("devices", Box::new(|c| c.devices = 0)),
            ("uavs", Box::new(|c| c.uavs = 0)),
            ("risk_w", Box::new(|c| c.risk_w = 11)),
            ("risk_h", Box::new(|c| c.risk_h = 0)),
            (
                "grid",
                Box::new(|c| {
                    c.grid = 4;
                    c.risk_w = 4;
                    c.risk_h = 4;
                }),
            ),
            ("move_cells", Box::new(|c| c.move_cells = 0)),
            ("episode_len", Box::new(|c| c.episode_len = 0)),
            ("aoi_max", Box::new(|c| c.aoi_max = 0)),
            ("cell_m", Box::new(|c| c.cell_m = -1.0)),
            ("altitude_m", Box::new(|c| c.altitude_m = f64::NAN)),
            ("bandwidth_hz", Box::new(|c| c.bandwidth_hz = 0.0)),
            ("packet_bits", Box::new(|c| c.packet_bits = -5.0)),
            ("noise_w", Box::new(|c| c.noise_w = -1e-12)),
            ("gain_ref", Box::new(|c| c.gain_ref = 0.0)),
            ("penalty", Box::new(|c| c.penalty = -300.0)),
            ("p_max_w", Box::new(|c| c.p_max_w = 0.0)),
            ("p_risk", Box::new(|c| c.p_risk = 1.5)),
            ("p_risk", Box::new(|c| c.p_risk = -0.1)),
            ("packet_bits", Box::new(|c| c.packet_bits = 1e12)),
        ];
        for (field, mutate) in cases {
            let mut c = EnvConfig::paper();
            mutate(&mut c);
            assert_eq!(err_field(&c), field);
        }
    }

    #[test]
    fn unknown_fields_and_bad_values_in_files_are_errors() {
        assert!(matches!(
            EnvConfig::from_toml_str("gird = 3"),
            Err(Error::Parse { .. })
        ));
        assert!(matches!(
            EnvConfig::from_toml_str("fading = \"rician\""),
            Err(Error::Parse { .. })
        ));
        let e = EnvConfig::from_json_str(r#"{"p_risk": 2.0}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("p_risk") && e.contains("[0, 1]"), "{e}");
    }

    #[test]
    fn presets() {
        assert_eq!(EnvConfig::preset("paper").unwrap(), EnvConfig::paper());
        assert!(
            EnvConfig::preset("huge")
                .unwrap_err()
                .to_string()
                .contains("paper")
        );
    }
}

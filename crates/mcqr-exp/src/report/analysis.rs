//! The analysis plan: everything that turns rows into verdicts and is fixed before any
//! result — the interval rule, the smallest effect of interest δ per metric, the read-out
//! epoch of Table I's claims, Fig. 1's early window and area, and the families over which
//! Holm's procedure controls the claims' error rate. A run keeps it as `analysis.toml`
//! (its SHA-256 names it); `mcqr-cli report DIR --analysis FILE` re-judges a run under
//! another plan and the report says so.

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::refusal;
use crate::setting::{Setting, Voice};
use crate::stats::Rule;

/// The file name of a run's analysis plan.
pub const FILE: &str = "analysis.toml";

/// The smallest effect of interest per metric: "no effect as large as δ" when the 90%
/// interval of a comparison lies inside ±δ (two one-sided tests at 5%).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deltas {
    /// Normalized return (÷1000).
    #[serde(rename = "return")]
    pub ret: f64,
    /// Normalized CVaR (÷1000).
    pub cvar: f64,
    /// Violations, percentage points.
    pub violations: f64,
    /// Age of information.
    pub aoi: f64,
    /// Transmit power, dB.
    pub power: f64,
    /// Fine-tune epochs (time to threshold).
    pub epochs: f64,
    /// Mean normalized return over a window of fine-tune epochs (Fig. 1's areas).
    pub area: f64,
}

/// A family of claims: Holm's procedure runs over all their comparisons together.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Family {
    /// Its name.
    pub name: String,
    /// The claim ids in it.
    pub claims: Vec<String>,
}

/// The analysis plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnalysisPlan {
    /// The plan's name, as the report cites it.
    pub name: String,
    /// The interval rule of every mean and comparison.
    pub rule: Rule,
    /// The fine-tune epoch at which Table I's claims are read (the paper's: 20).
    pub readout_epoch: usize,
    /// Fig. 1's pre-declared early window, first and last fine-tune epoch.
    pub early_window: [usize; 2],
    /// Fig. 1's area, first and last fine-tune epoch.
    pub area_window: [usize; 2],
    /// δ per metric.
    pub delta: Deltas,
    /// The families of claims; a claim in none is a family of its own.
    pub families: Vec<Family>,
}

/// The ids of the claims the report judges, in order.
pub const CLAIM_IDS: [&str; 11] = [
    "meta-adapts-faster",
    "meta-beats-plain",
    "meta-zero-shot",
    "ctde-beats-independent",
    "cqr-fewer-violations",
    "meta-cqr-fewer-violations",
    "meta-lowers-aoi-power",
    "dqn-fails-offline",
    "cqr-beats-cql",
    "m-ctde-cqr-best",
    "cvar-acting-safer",
];

impl Default for AnalysisPlan {
    /// The registered default: rule `banerjee`; δ = 0.05 (return ÷1000), 0.05 (CVaR), 1
    /// point (violations), 0.5 (AoI), 0.5 dB (power), 2 epochs, 0.05 (area); Table I read
    /// at epoch 20; early window 1–5, area 1–20; one family of every claim.
    fn default() -> Self {
        AnalysisPlan {
            name: "default".into(),
            rule: Rule::Banerjee,
            readout_epoch: 20,
            early_window: [1, 5],
            area_window: [1, 20],
            delta: Deltas {
                ret: 0.05,
                cvar: 0.05,
                violations: 1.0,
                aoi: 0.5,
                power: 0.5,
                epochs: 2.0,
                area: 0.05,
            },
            families: vec![Family {
                name: "paper".into(),
                claims: CLAIM_IDS.iter().map(|s| s.to_string()).collect(),
            }],
        }
    }
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

impl AnalysisPlan {
    /// The plan as `analysis.toml` text (what [`AnalysisPlan::sha256`] hashes).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("an analysis plan serialises")
    }

    /// The SHA-256 of [`AnalysisPlan::to_toml`].
    pub fn sha256(&self) -> String {
        sha256_hex(self.to_toml().as_bytes())
    }

    /// Parses and checks a plan.
    pub fn from_toml(text: &str) -> Result<AnalysisPlan> {
        let plan: AnalysisPlan = toml::from_str(text).context("parsing the analysis plan")?;
        plan.check()?;
        Ok(plan)
    }

    /// Rejects a plan no analysis can follow.
    pub fn check(&self) -> Result<()> {
        let d = &self.delta;
        for (name, v) in [
            ("delta.return", d.ret),
            ("delta.cvar", d.cvar),
            ("delta.violations", d.violations),
            ("delta.aoi", d.aoi),
            ("delta.power", d.power),
            ("delta.epochs", d.epochs),
            ("delta.area", d.area),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("{name} = {v}: δ must be a positive number");
            }
        }
        for (name, [a, b]) in [
            ("early_window", self.early_window),
            ("area_window", self.area_window),
        ] {
            if a > b {
                bail!("{name} = [{a}, {b}]: the first epoch is after the last");
            }
        }
        for f in &self.families {
            for c in &f.claims {
                if !CLAIM_IDS.contains(&c.as_str()) {
                    bail!(
                        "families: `{c}` (family `{}`) is not a claim ({})",
                        f.name,
                        CLAIM_IDS.join(", ")
                    );
                }
            }
        }
        Ok(())
    }

    /// The family of claim `id`: the first that lists it, else the claim alone.
    pub fn family_of(&self, id: &str) -> String {
        self.families
            .iter()
            .find(|f| f.claims.iter().any(|c| c == id))
            .map_or_else(|| id.to_string(), |f| f.name.clone())
    }
}

/// Where a plan came from, as a report cites it.
#[derive(Debug, Clone, PartialEq)]
pub struct CitedPlan {
    /// The plan.
    pub plan: AnalysisPlan,
    /// Where it came from: a path, or `the built-in default`.
    pub source: String,
    /// SHA-256 of its text as read (the file's bytes, or the default's `to_toml`).
    pub sha256: String,
}

impl CitedPlan {
    /// The built-in default plan.
    pub fn builtin() -> CitedPlan {
        let plan = AnalysisPlan::default();
        CitedPlan {
            sha256: plan.sha256(),
            plan,
            source: "the built-in default".into(),
        }
    }

    /// The plan in `path`.
    pub fn read(path: &Path) -> Result<CitedPlan> {
        let bytes = crate::io::read_bytes(path, "analysis plan", crate::io::MAX_TEXT_BYTES)
            .with_context(|| format!("reading {}", path.display()))?;
        let text = String::from_utf8(bytes.clone())
            .with_context(|| format!("{}: not UTF-8", path.display()))?;
        let plan = AnalysisPlan::from_toml(&text).with_context(|| format!("{}", path.display()))?;
        Ok(CitedPlan {
            plan,
            source: path.file_name().map_or_else(
                || path.display().to_string(),
                |n| n.to_string_lossy().into(),
            ),
            sha256: sha256_hex(&bytes),
        })
    }

    /// `name` (SHA-256 `abcd…`, from source).
    pub fn cite(&self) -> String {
        format!(
            "`{}` (SHA-256 `{}`, {})",
            self.plan.name, self.sha256, self.source
        )
    }
}

/// The plan a report is judged under, and the one its run registered.
#[derive(Debug, Clone, PartialEq)]
pub struct Judging {
    /// The plan every verdict follows.
    pub used: CitedPlan,
    /// The run's own `analysis.toml`; None for a run that predates it.
    pub registered: Option<CitedPlan>,
}

impl Judging {
    /// The same judging under the interval rule `name` instead of its plan's, cited as the
    /// plan "with rule NAME" (its source names the setting that chose it, said by `say`).
    pub fn with_rule_named(mut self, name: &str, say: &dyn Voice) -> Result<Judging> {
        let rule = crate::stats::Rule::from_name(name).ok_or_else(|| {
            refusal!(
                Setting::Interval,
                format!(": `{name}` is not a rule (banerjee, satterthwaite, quadrature)")
            )
        })?;
        if rule != self.used.plan.rule {
            let used = &mut self.used;
            used.plan.rule = rule;
            used.plan.name = format!("{} with rule {name}", used.plan.name);
            used.sha256 = used.plan.sha256();
            used.source = format!(
                "{} and `{} {name}`",
                used.source,
                say.setting(Setting::Interval)
            );
        }
        Ok(self)
    }

    /// The run in `dir` judged under its registered plan, or, where it has none, under the
    /// built-in default.
    pub fn of_run(dir: &Path) -> Result<Judging> {
        let path = dir.join(FILE);
        let registered = if path.is_file() {
            Some(CitedPlan::read(&path)?)
        } else {
            None
        };
        Ok(Judging {
            used: registered.clone().unwrap_or_else(CitedPlan::builtin),
            registered,
        })
    }

    /// Whether the verdicts follow another plan than the registered one.
    pub fn rejudged(&self) -> bool {
        match &self.registered {
            Some(r) => r.sha256 != self.used.sha256 || r.plan != self.used.plan,
            None => false,
        }
    }

    /// The report's sentence on the plan.
    pub fn statement(&self) -> String {
        match &self.registered {
            Some(r) if self.rejudged() => format!(
                "**Re-judged under plan {}, registered plan {}.** Every verdict here follows the former; the run registered the latter before it ran.",
                self.used.cite(),
                r.cite()
            ),
            Some(r) => format!(
                "Judged under the run's registered analysis plan {} ([`{FILE}`]({FILE})).",
                r.cite()
            ),
            None if self.used.source == CitedPlan::builtin().source => format!(
                "This run predates its analysis plan: it is judged under the default plan {}, written after the run.",
                self.used.cite()
            ),
            None => format!(
                "**Re-judged under plan {}**; the run registered no plan (it predates `{FILE}`).",
                self.used.cite()
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_plan_round_trips_and_is_named_by_its_hash() {
        let p = AnalysisPlan::default();
        let text = p.to_toml();
        assert_eq!(AnalysisPlan::from_toml(&text).unwrap(), p);
        assert_eq!(p.sha256().len(), 64);
        assert_eq!(p.sha256(), sha256_hex(text.as_bytes()));
        assert!(text.contains("rule = \"banerjee\""), "{text}");
        assert_eq!(p.family_of("meta-beats-plain"), "paper");
        // The SHA-256 of the empty input (FIPS 180-2).
        assert_eq!(
            sha256_hex(b""),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
    }

    #[test]
    fn a_bad_plan_is_refused() {
        let mut p = AnalysisPlan::default();
        p.delta.aoi = 0.0;
        assert!(AnalysisPlan::from_toml(&p.to_toml()).is_err());
        let mut p = AnalysisPlan::default();
        p.families[0].claims.push("no-such-claim".into());
        let e = AnalysisPlan::from_toml(&p.to_toml()).unwrap_err();
        assert!(format!("{e:#}").contains("no-such-claim"), "{e:#}");
        assert!(AnalysisPlan::from_toml("rule = \"banerjee\"\nextra = 1\n").is_err());
    }
}

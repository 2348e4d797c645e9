//! The claims `design` sizes: what each compares, how it is read, and the paper's size of it.

use std::collections::BTreeMap;

use anyhow::Result;

use crate::report::analysis::AnalysisPlan;

/// The paper's meta − plain gap in return (÷1000) at Table I's epoch.
pub const PAPER_META_GAP: f64 = 0.6;
/// Power or probability of equivalence at which a design decides a claim.
pub const DECIDES: f64 = 0.8;
/// Simulated intervals per (design, claim).
pub const DRAWS: usize = 4000;

/// What a claim compares per cell, with the epochs of the analysis plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Read {
    /// The normalized return at the plan's read-out epoch.
    Readout,
    /// The mean normalized return over the plan's early window (every epoch evaluated).
    Early,
    /// The mean normalized return over the plan's area window.
    Area,
}

impl Read {
    fn window(self, plan: &AnalysisPlan) -> [usize; 2] {
        match self {
            Read::Readout => [plan.readout_epoch, plan.readout_epoch],
            Read::Early => plan.early_window,
            Read::Area => plan.area_window,
        }
    }

    fn name(self, plan: &AnalysisPlan) -> String {
        match (self, self.window(plan)) {
            (Read::Readout, [e, _]) => format!("return at epoch {e}"),
            (_, [a, b]) => format!("mean return over epochs {a}–{b}"),
        }
    }

    /// The epochs it needs evaluated.
    pub(super) fn epochs(self, plan: &AnalysisPlan) -> Vec<usize> {
        let [a, b] = self.window(plan);
        (a..=b).collect()
    }
}

/// A claim `design` can size: a − b, claimed greater than 0.
#[derive(Debug, Clone, PartialEq)]
pub struct ClaimSpec {
    /// Its name on the command line.
    pub id: &'static str,
    /// Row label of a.
    pub a: &'static str,
    /// Row label of b.
    pub b: &'static str,
    /// What is compared.
    pub read: Read,
    /// The analysis plan's metric of its δ (`return`, `area`).
    pub delta_key: &'static str,
    /// The paper's size of the effect, where the paper states it.
    pub paper: Option<f64>,
}

impl ClaimSpec {
    /// `a − b, what` under the analysis plan `plan`.
    pub fn words(&self, plan: &AnalysisPlan) -> String {
        format!("{} − {}, {}", self.a, self.b, self.read.name(plan))
    }

    /// Whether a and b differ in something made once per seed (needs ≥ 3 seeds).
    pub(super) fn per_seed(&self) -> bool {
        crate::report::claims::per_seed_treatment(self.a, self.b)
    }

    pub(super) fn slugs(&self) -> [String; 2] {
        [slug(self.a), slug(self.b)]
    }
}

/// A row label's file-system name (`M-CTDE-CQR` → `m-ctde-cqr`).
fn slug(label: &str) -> String {
    label.to_ascii_lowercase()
}

/// Every claim `design` sizes.
pub const CLAIMS: [ClaimSpec; 10] = [
    ClaimSpec {
        id: "meta-return-ctde",
        a: "M-CTDE-CQR",
        b: "CTDE-CQR",
        read: Read::Readout,
        delta_key: "return",
        paper: Some(PAPER_META_GAP),
    },
    ClaimSpec {
        id: "meta-return-i",
        a: "M-I-CQR",
        b: "I-CQR",
        read: Read::Readout,
        delta_key: "return",
        paper: Some(PAPER_META_GAP),
    },
    ClaimSpec {
        id: "meta-early-ctde",
        a: "M-CTDE-CQR",
        b: "CTDE-CQR",
        read: Read::Early,
        delta_key: "area",
        paper: None,
    },
    ClaimSpec {
        id: "meta-early-i",
        a: "M-I-CQR",
        b: "I-CQR",
        read: Read::Early,
        delta_key: "area",
        paper: None,
    },
    ClaimSpec {
        id: "meta-area-ctde",
        a: "M-CTDE-CQR",
        b: "CTDE-CQR",
        read: Read::Area,
        delta_key: "area",
        paper: None,
    },
    ClaimSpec {
        id: "meta-area-i",
        a: "M-I-CQR",
        b: "I-CQR",
        read: Read::Area,
        delta_key: "area",
        paper: None,
    },
    ClaimSpec {
        id: "cqr-cql-ctde",
        a: "CTDE-CQR",
        b: "CTDE-CQL",
        read: Read::Readout,
        delta_key: "return",
        paper: None,
    },
    ClaimSpec {
        id: "cqr-cql-i",
        a: "I-CQR",
        b: "I-CQL",
        read: Read::Readout,
        delta_key: "return",
        paper: None,
    },
    ClaimSpec {
        id: "cql-dqn-ctde",
        a: "CTDE-CQL",
        b: "CTDE-DQN",
        read: Read::Readout,
        delta_key: "return",
        paper: None,
    },
    ClaimSpec {
        id: "cql-dqn-i",
        a: "I-CQL",
        b: "I-DQN",
        read: Read::Readout,
        delta_key: "return",
        paper: None,
    },
];

/// The claims sized when none are named: every one but the areas over 1–20.
pub const DEFAULT_CLAIMS: [&str; 8] = [
    "meta-return-ctde",
    "meta-return-i",
    "meta-early-ctde",
    "meta-early-i",
    "cqr-cql-ctde",
    "cqr-cql-i",
    "cql-dqn-ctde",
    "cql-dqn-i",
];

/// The claim named `id`, or an error naming the setting `claims` and the allowed names.
pub fn claim(id: &str) -> Result<&'static ClaimSpec> {
    CLAIMS.iter().find(|c| c.id == id).ok_or_else(|| {
        crate::refusal!(
            crate::setting::Setting::Claims,
            format!(
                " {id:?}: not a claim design sizes; allowed: {}",
                CLAIMS.iter().map(|c| c.id).collect::<Vec<_>>().join(", ")
            )
        )
        .into()
    })
}

/// The analysis plan's δ per metric, by its name in `analysis.toml` (`return`, `area`, …).
pub fn deltas_of(plan: &AnalysisPlan) -> BTreeMap<String, f64> {
    let d = &plan.delta;
    [
        ("return", d.ret),
        ("cvar", d.cvar),
        ("violations", d.violations),
        ("aoi", d.aoi),
        ("power", d.power),
        ("epochs", d.epochs),
        ("area", d.area),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

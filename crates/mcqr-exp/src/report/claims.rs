//! The paper's claims, each judged by the rule of SPEC §5.1 on paired differences over the
//! (test task, seed) units: *supported*, *contradicted* or *inconclusive*, nothing else.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use uav_env::Metric;

use super::figures::{convergence_epoch, curve};
use super::{find, rows_at, units_of};
use crate::pipeline::Results;
use crate::stats::{Claimed, Summary, Verdict, paired};

/// One comparison of a claim: `a − b` of `metric`, paired.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Comparison {
    /// Row label of a.
    pub a: String,
    /// Row label of b.
    pub b: String,
    /// The metric compared.
    pub metric: Metric,
    /// The fine-tune epoch.
    pub epoch: usize,
    /// The direction the claim states for a − b.
    pub claimed: Claimed,
    /// The paired differences a − b.
    pub diff: Summary,
    /// Its verdict.
    pub verdict: Verdict,
}

/// One claim and its verdict.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Claim {
    /// Short id (`meta-beats-plain`, …), stable across runs for the ablation table.
    pub id: String,
    /// The claim as the paper makes it.
    pub text: String,
    /// Its comparisons.
    pub parts: Vec<Comparison>,
    /// The verdict over all parts ([`Verdict::all`]).
    pub verdict: Verdict,
    /// Context that is not part of the verdict (convergence epochs, …).
    pub notes: Vec<String>,
}

fn compare(
    res: &Results,
    a: &str,
    b: &str,
    metric: Metric,
    epoch: usize,
    claimed: Claimed,
) -> Option<Comparison> {
    let (oa, ob) = (find(&res.main, a)?, find(&res.main, b)?);
    let diff = paired(
        &units_of(&rows_at(oa, epoch), metric),
        &units_of(&rows_at(ob, epoch), metric),
    );
    Some(Comparison {
        a: a.into(),
        b: b.into(),
        metric,
        epoch,
        claimed,
        verdict: Verdict::of(&diff, claimed),
        diff,
    })
}

fn claim(id: &str, text: &str, parts: Vec<Comparison>, notes: Vec<String>) -> Claim {
    let verdict = Verdict::all(&parts.iter().map(|c| c.verdict).collect::<Vec<_>>());
    Claim {
        id: id.into(),
        text: text.into(),
        parts,
        verdict,
        notes,
    }
}

/// Judges every claim of the paper on `res`.
pub fn judge(res: &Results) -> Vec<Claim> {
    use Claimed::{Greater, Less};
    use Metric::{Aoi, NormalizedCvar, NormalizedReturn, PowerDbm, ViolationPct};
    let te = res.config.meta_test.table_epoch;
    let cmp = |a: &str, b: &str, m: Metric, e: usize, c: Claimed| compare(res, a, b, m, e, c);
    let mut out = Vec::new();

    // 1. Meta-learning adapts faster.
    let pairs = [("M-I-CQR", "I-CQR"), ("M-CTDE-CQR", "CTDE-CQR")];
    let mut notes = Vec::new();
    for (m, b) in pairs {
        if let (Some(mo), Some(bo)) = (find(&res.main, m), find(&res.main, b)) {
            let (cm, cb) = (curve(mo), curve(bo));
            notes.push(format!(
                "{m} reaches 90% of its curve's range at epoch {}, {b} at epoch {} (point estimates; not part of the verdict)",
                convergence_epoch(&cm.xs, &cm.mean),
                convergence_epoch(&cb.xs, &cb.mean)
            ));
        }
    }
    out.push(claim(
        "meta-beats-plain",
        &format!("Meta-learning adapts faster: after {te} fine-tune epochs the meta-learned initialisation beats a random one (return)"),
        pairs.iter().filter_map(|(a, b)| cmp(a, b, NormalizedReturn, te, Greater)).collect(),
        notes,
    ));
    // 1b. The meta-learned θ is a better starting point (zero-shot).
    out.push(claim(
        "meta-zero-shot",
        "The meta-learned θ is already better than a random init before any fine-tune (epoch 0, return) — implied by MAML, not stated by the paper",
        pairs.iter().filter_map(|(a, b)| cmp(a, b, NormalizedReturn, 0, Greater)).collect(),
        Vec::new(),
    ));
    // 2. CTDE ≥ independent.
    out.push(claim(
        "ctde-beats-independent",
        "CTDE beats independent learning (return)",
        [
            ("M-CTDE-CQR", "M-I-CQR"),
            ("CTDE-CQR", "I-CQR"),
            ("CTDE-CQL", "I-CQL"),
        ]
        .iter()
        .filter_map(|(a, b)| cmp(a, b, NormalizedReturn, te, Greater))
        .collect(),
        Vec::new(),
    ));
    // 3. CQR lowers violations.
    out.push(claim(
        "cqr-fewer-violations",
        "The distributional CQR learners enter the risk region less than the CQL ones (violation %; paper 3.79% for M-CTDE-CQR vs 12.20% for CTDE-CQR)",
        [("I-CQR", "I-CQL"), ("CTDE-CQR", "CTDE-CQL"), ("M-I-CQR", "M-I-CQL"), ("M-CTDE-CQR", "M-CTDE-CQL")]
            .iter()
            .filter_map(|(a, b)| cmp(a, b, ViolationPct, te, Less))
            .collect(),
        Vec::new(),
    ));
    // 3b. Meta-CQR lowers violations against plain CQR (Table I's 3.79 vs 12.20).
    out.push(claim(
        "meta-cqr-fewer-violations",
        "M-CTDE-CQR and M-I-CQR violate less than CTDE-CQR and I-CQR (Table I: 3.79 vs 12.20, 4.24 vs 13.34)",
        pairs.iter().filter_map(|(a, b)| cmp(a, b, ViolationPct, te, Less)).collect(),
        Vec::new(),
    ));
    // 4. DQN fails offline.
    out.push(claim(
        "dqn-fails-offline",
        "Offline DQN fails (distributional shift): the conservative learners beat it (return)",
        [
            ("I-CQR", "I-DQN"),
            ("CTDE-CQR", "CTDE-DQN"),
            ("I-CQL", "I-DQN"),
            ("CTDE-CQL", "CTDE-DQN"),
        ]
        .iter()
        .filter_map(|(a, b)| cmp(a, b, NormalizedReturn, te, Greater))
        .collect(),
        Vec::new(),
    ));
    // 4b. CQL fails where CQR works (the paper's Fig. 1).
    out.push(claim(
        "cqr-beats-cql",
        "The CQR learners beat the CQL ones (return; the paper's Fig. 1)",
        [
            ("I-CQR", "I-CQL"),
            ("CTDE-CQR", "CTDE-CQL"),
            ("M-I-CQR", "M-I-CQL"),
            ("M-CTDE-CQR", "M-CTDE-CQL"),
        ]
        .iter()
        .filter_map(|(a, b)| cmp(a, b, NormalizedReturn, te, Greater))
        .collect(),
        Vec::new(),
    ));
    // 5. M-CTDE-CQR best of Table I.
    let mut parts = Vec::new();
    for other in ["I-CQR", "M-I-CQR", "CTDE-CQR"] {
        for (m, c) in [
            (NormalizedReturn, Greater),
            (NormalizedCvar, Greater),
            (Aoi, Less),
            (PowerDbm, Less),
        ] {
            parts.extend(cmp("M-CTDE-CQR", other, m, te, c));
        }
    }
    out.push(claim(
        "m-ctde-cqr-best",
        "M-CTDE-CQR has the best return, CVaR, AoI and power of Table I's four algorithms",
        parts,
        Vec::new(),
    ));
    // 6. Acting on CVaR (motivated by the paper, never evaluated there).
    if let Some(beta) = res.config.meta_test.cvar_rows_beta {
        let labels = ["I-CQR", "CTDE-CQR", "M-I-CQR", "M-CTDE-CQR"];
        let label = |a: &str| crate::meta_test::risk_label(a, cqr_learn::Risk::Cvar { beta });
        let mut parts: Vec<Comparison> = labels
            .iter()
            .filter_map(|a| cmp(&label(a), a, NormalizedCvar, te, Greater))
            .collect();
        parts.extend(
            labels
                .iter()
                .filter_map(|a| cmp(&label(a), a, ViolationPct, te, Less)),
        );
        out.push(claim(
            "cvar-acting-safer",
            &format!("Acting on CVaR_{beta} of the quantiles (risk-averse) raises the CVaR of the return and lowers violations against acting on their mean (the paper's motivation; its code never evaluates it)"),
            parts,
            Vec::new(),
        ));
    }
    out
}

/// The claims as the report's markdown list.
pub fn markdown(claims: &[Claim]) -> String {
    let mut r = String::new();
    for (k, c) in claims.iter().enumerate() {
        writeln!(r, "{}. *{}* — **{}**.", k + 1, c.text, c.verdict).unwrap();
        if c.parts.is_empty() {
            writeln!(r, "   - no comparison could be made (rows missing)").unwrap();
        }
        for p in &c.parts {
            writeln!(
                r,
                "   - {} − {} ({}, epoch {}): {} over {} paired units, claimed {} 0 → {}",
                p.a,
                p.b,
                p.metric.label(),
                p.epoch,
                p.diff.fmt(3),
                p.diff.n,
                match p.claimed {
                    Claimed::Greater => ">",
                    Claimed::Less => "<",
                },
                p.verdict
            )
            .unwrap();
        }
        for n in &c.notes {
            writeln!(r, "   - note: {n}").unwrap();
        }
        r.push('\n');
    }
    r
}

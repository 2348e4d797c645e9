//! design §2 metrics: return, normalized return, CVaR_α, AoI, power in dBm, violation rate,
//! and [`evaluate`], which runs a policy for n episodes of a task side by side.
//!
//! This is the project's one definition of CVaR and of power in dBm; [`Metric`] names
//! every statistic a report may select, so none is picked by string.
//!
//! # Power, three ways (issue "power defined both ways")
//!
//! design §2 defines **power (dBm)** as the dBm of the *mean watts per transmission*
//! ([`EvalMetrics::power_dbm`]). Two other readings are reported beside it, never instead:
//! - [`EvalMetrics::power_dbm_mean_of_tx`]: the mean over transmissions of each
//!   transmission's dBm (a geometric mean in watts, so never above `power_dbm`);
//! - [`EvalMetrics::power_dbm_all_steps`]: the dBm of the mean power over *all* UAV-steps,
//!   0 W for a step without transmission (`power_dbm` + 10·log10 `tx_per_step`), which
//!   rewards transmitting less.

use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::batch::BatchEnv;
use crate::config::EnvConfig;
use crate::error::{Error, Result};
use crate::policy::Policy;
use crate::task::Task;

/// The paper's plotted scale: normalized return = return / 1000.
pub const RETURN_SCALE: f64 = 1000.0;

/// CVaR_α of returns: the mean of the worst ⌈α·n⌉ of the n returns (ties broken by
/// value only, so which tied episode is taken does not matter). α must be in (0, 1].
pub fn cvar(returns: &[f64], alpha: f64) -> Result<f64> {
    if !(alpha > 0.0 && alpha <= 1.0) {
        return Err(Error::config(
            "cvar_level",
            alpha,
            "CVaR level must be in (0, 1]",
        ));
    }
    if returns.is_empty() {
        return Err(Error::Shape("CVaR of zero returns".into()));
    }
    let mut sorted = returns.to_vec();
    sorted.sort_by(f64::total_cmp);
    // The small slack keeps α·n = 15.000000000000002 from rounding up to 16.
    let k = ((alpha * sorted.len() as f64) - 1e-9).ceil().max(1.0) as usize;
    Ok(sorted[..k].iter().sum::<f64>() / k as f64)
}

/// Power in dBm of a power in W: 10·log10(p / 1 mW).
pub fn dbm(watts: f64) -> f64 {
    10.0 * crate::portable::log10(watts / 1e-3)
}

/// Mean of a slice (0 for an empty one).
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Per-UAV part of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UavMetrics {
    /// dBm of this UAV's mean transmit power per transmission (`None` if it never
    /// transmitted).
    pub power_dbm: Option<f64>,
    /// Mean over this UAV's transmissions of each one's dBm (`None` if it never transmitted).
    #[serde(default)]
    pub power_dbm_mean_of_tx: Option<f64>,
    /// dBm of this UAV's mean power over all its steps, 0 W where it did not transmit
    /// (`None` if that mean is 0 W).
    #[serde(default)]
    pub power_dbm_all_steps: Option<f64>,
    /// Transmissions made.
    pub transmissions: u64,
    /// Transmissions per step of this UAV.
    #[serde(default)]
    pub tx_per_step: f64,
    /// Share of this UAV's steps inside the risk region, %.
    pub violation_pct: f64,
    /// Penalties this UAV triggered.
    pub penalties: u64,
}

/// The scores of one policy on one task over n episodes (design §2): what an evaluation's
/// [`EvalMetrics`] and every row of a table ([`ScoreRow`](crate::protocol::ScoreRow)) hold,
/// under these names in every file, in this order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    /// Mean return.
    pub mean_return: f64,
    /// Mean return / 1000.
    pub normalized_return: f64,
    /// CVaR_α of the episode returns.
    pub cvar: f64,
    /// CVaR_α of the returns / 1000.
    pub normalized_cvar: f64,
    /// Mean AoI over devices, steps and episodes.
    pub aoi: f64,
    /// design §2 power: dBm of the mean transmit power per transmission over all UAVs, in
    /// W without λ (`None` if nothing was transmitted).
    pub power_dbm: Option<f64>,
    /// Share of UAV-steps inside the risk region, %.
    pub violation_pct: f64,
    /// Mean over all transmissions of each transmission's dBm (`None` if none; absent in
    /// files written before it existed).
    #[serde(default)]
    pub power_dbm_mean_of_tx: Option<f64>,
    /// dBm of the mean power over all UAV-steps, 0 W for steps without a transmission
    /// (`None` if that mean is 0 W, or absent).
    #[serde(default)]
    pub power_dbm_all_steps: Option<f64>,
    /// Transmissions per UAV-step, in [0, 1] (0 when absent in an old file).
    #[serde(default)]
    pub tx_per_step: f64,
}

/// A score's file key, and whether it may be undefined (`None`, an empty CSV field).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScoreKey {
    /// The key in every file (`mean_return`): the field's name.
    pub key: &'static str,
    /// Whether the score may be undefined (an `Option` field).
    pub optional: bool,
}

impl Scores {
    /// Every score's key, in the order of the fields: the order of the scores in every file,
    /// JSON and CSV (`metrics.csv` and a report's `rows.csv` end with these columns). A new
    /// score is a field, its entry here and in [`Scores::values`], at the end: files written
    /// before it lack its column, and read with the field's serde default.
    pub const KEYS: [ScoreKey; 10] = [
        ScoreKey::always("mean_return"),
        ScoreKey::always("normalized_return"),
        ScoreKey::always("cvar"),
        ScoreKey::always("normalized_cvar"),
        ScoreKey::always("aoi"),
        ScoreKey::maybe("power_dbm"),
        ScoreKey::always("violation_pct"),
        ScoreKey::maybe("power_dbm_mean_of_tx"),
        ScoreKey::maybe("power_dbm_all_steps"),
        ScoreKey::always("tx_per_step"),
    ];

    /// The scores in the order of [`Scores::KEYS`] (`None`: undefined).
    pub fn values(&self) -> [Option<f64>; 10] {
        [
            Some(self.mean_return),
            Some(self.normalized_return),
            Some(self.cvar),
            Some(self.normalized_cvar),
            Some(self.aoi),
            self.power_dbm,
            Some(self.violation_pct),
            self.power_dbm_mean_of_tx,
            self.power_dbm_all_steps,
            Some(self.tx_per_step),
        ]
    }

    /// The scores from `(key, value)` pairs of [`Scores::KEYS`], as a file holds them: a
    /// score absent from `pairs` takes its serde default (a file written before it
    /// existed); an undefined value of a score that is always defined, or a missing one
    /// without a default, is an error naming it.
    pub fn from_pairs<'a>(
        pairs: impl IntoIterator<Item = (&'a str, Option<f64>)>,
    ) -> std::result::Result<Self, String> {
        use serde::de::value::{Error as DeError, MapDeserializer};
        // The defined values, read by the fields' own serde rules: an undefined optional
        // score is left out, as a missing one (`None`).
        let mut defined: Vec<(&str, Defined)> = Vec::with_capacity(Self::KEYS.len());
        for (key, value) in pairs {
            let Some(k) = Self::KEYS.iter().find(|k| k.key == key) else {
                return Err(format!("`{key}` is no score"));
            };
            match value {
                Some(v) => defined.push((k.key, Defined(v))),
                None if k.optional => {}
                None => return Err(format!("`{key}` is empty: it is always defined")),
            }
        }
        Scores::deserialize(MapDeserializer::<_, DeError>::new(defined.into_iter()))
            .map_err(|e| e.to_string())
    }
}

/// A defined score as serde reads it from [`Scores::from_pairs`]' pairs: a number, for a
/// plain field and for an `Option` one alike.
struct Defined(f64);

impl<'de> serde::de::IntoDeserializer<'de, serde::de::value::Error> for Defined {
    type Deserializer = Self;

    fn into_deserializer(self) -> Self {
        self
    }
}

impl<'de> serde::Deserializer<'de> for Defined {
    type Error = serde::de::value::Error;

    fn deserialize_any<V: serde::de::Visitor<'de>>(
        self,
        v: V,
    ) -> std::result::Result<V::Value, Self::Error> {
        v.visit_f64(self.0)
    }

    fn deserialize_option<V: serde::de::Visitor<'de>>(
        self,
        v: V,
    ) -> std::result::Result<V::Value, Self::Error> {
        v.visit_some(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
        unit unit_struct newtype_struct seq tuple tuple_struct map struct enum identifier
        ignored_any
    }
}

impl ScoreKey {
    const fn always(key: &'static str) -> Self {
        Self {
            key,
            optional: false,
        }
    }

    const fn maybe(key: &'static str) -> Self {
        Self {
            key,
            optional: true,
        }
    }
}

/// Metrics of one policy on one task over n episodes (design §2): its [`Scores`], and what
/// they are computed from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalMetrics {
    /// Episodes run.
    pub episodes: usize,
    /// Σ_t r_t of every episode.
    pub returns: Vec<f64>,
    /// The CVaR level α.
    pub cvar_alpha: f64,
    /// The scores (in files, their fields at this place).
    #[serde(flatten)]
    pub scores: Scores,
    /// Per-UAV breakdown.
    pub per_uav: Vec<UavMetrics>,
}

/// Runs `policy` for `episodes` episodes of `task` side by side (one batched environment
/// per episode, episode k seeded from stream k of `seed`) and returns the design §2 metrics.
pub fn evaluate(
    cfg: &EnvConfig,
    task: &Task,
    policy: &mut dyn Policy,
    episodes: usize,
    seed: u64,
    alpha: f64,
) -> Result<EvalMetrics> {
    if episodes == 0 {
        return Err(Error::config("episodes", 0, "must be ≥ 1"));
    }
    let mut batch = BatchEnv::replicate(cfg, task, episodes, seed)?;
    let agents = batch.num_agents();
    let mut actions = vec![0u32; episodes * agents];
    let mut returns = vec![0.0; episodes];
    let mut aoi_sum = 0.0;
    let mut power_sum = vec![0.0; agents];
    let mut dbm_sum = vec![0.0; agents];
    let mut tx = vec![0u64; agents];
    let mut viol = vec![0u64; agents];
    let mut pens = vec![0u64; agents];
    for _ in 0..cfg.episode_len {
        policy.act(batch.obs(), &mut actions);
        batch.step(&actions)?;
        for (r, x) in returns.iter_mut().zip(batch.rewards()) {
            *r += x;
        }
        aoi_sum += batch.aoi_mean().iter().sum::<f64>();
        for (j, &s) in batch.served().iter().enumerate() {
            let i = j % agents;
            if s >= 0 {
                power_sum[i] += batch.power_w()[j];
                dbm_sum[i] += dbm(batch.power_w()[j]);
                tx[i] += 1;
            }
            viol[i] += batch.in_risk()[j] as u64;
            pens[i] += batch.penalty()[j] as u64;
        }
    }
    let steps = (episodes as u64) * cfg.episode_len as u64;
    let mean_return = mean(&returns);
    let c = cvar(&returns, alpha)?;
    let per_uav = (0..agents)
        .map(|i| {
            let p = PowerStats::of(power_sum[i], dbm_sum[i], tx[i], steps);
            UavMetrics {
                power_dbm: p.power_dbm,
                power_dbm_mean_of_tx: p.power_dbm_mean_of_tx,
                power_dbm_all_steps: p.power_dbm_all_steps,
                transmissions: tx[i],
                tx_per_step: p.tx_per_step,
                violation_pct: 100.0 * viol[i] as f64 / steps as f64,
                penalties: pens[i],
            }
        })
        .collect();
    let all = PowerStats::of(
        power_sum.iter().sum(),
        dbm_sum.iter().sum(),
        tx.iter().sum(),
        steps * agents as u64,
    );
    Ok(EvalMetrics {
        episodes,
        cvar_alpha: alpha,
        scores: Scores {
            mean_return,
            normalized_return: mean_return / RETURN_SCALE,
            cvar: c,
            normalized_cvar: c / RETURN_SCALE,
            aoi: aoi_sum / steps as f64,
            power_dbm: all.power_dbm,
            violation_pct: 100.0 * viol.iter().sum::<u64>() as f64 / (steps * agents as u64) as f64,
            power_dbm_mean_of_tx: all.power_dbm_mean_of_tx,
            power_dbm_all_steps: all.power_dbm_all_steps,
            tx_per_step: all.tx_per_step,
        },
        per_uav,
        returns,
    })
}

/// The three power readings and the transmission rate of `tx` transmissions over `steps`
/// UAV-steps, from the sums of their watts and of their dBm.
struct PowerStats {
    power_dbm: Option<f64>,
    power_dbm_mean_of_tx: Option<f64>,
    power_dbm_all_steps: Option<f64>,
    tx_per_step: f64,
}

impl PowerStats {
    fn of(watts_sum: f64, dbm_sum: f64, tx: u64, steps: u64) -> Self {
        PowerStats {
            power_dbm: (tx > 0).then(|| dbm(watts_sum / tx as f64)),
            power_dbm_mean_of_tx: (tx > 0).then(|| dbm_sum / tx as f64),
            power_dbm_all_steps: (steps > 0 && watts_sum > 0.0)
                .then(|| dbm(watts_sum / steps as f64)),
            tx_per_step: if steps == 0 {
                0.0
            } else {
                tx as f64 / steps as f64
            },
        }
    }
}

/// A statistic of one evaluation, by name: what reports, tables and verdicts select.
///
/// Text form (serde and [`FromStr`]): the kebab-case names of [`Metric::ALL`], e.g.
/// `normalized-cvar`, `power-dbm-all-steps`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Metric {
    /// Mean episode return.
    Return,
    /// Mean episode return / 1000.
    NormalizedReturn,
    /// CVaR_α of the episode returns.
    Cvar,
    /// CVaR_α / 1000.
    NormalizedCvar,
    /// Mean AoI over devices, steps and episodes.
    Aoi,
    /// design §2 power: dBm of the mean watts per transmission.
    PowerDbm,
    /// Mean over transmissions of each transmission's dBm.
    PowerDbmMeanOfTx,
    /// dBm of the mean power over all UAV-steps (0 W without a transmission).
    PowerDbmAllSteps,
    /// Transmissions per UAV-step.
    TxPerStep,
    /// Share of UAV-steps inside the risk region, %.
    ViolationPct,
}

impl Metric {
    /// Every metric, in table order.
    pub const ALL: [Metric; 10] = [
        Metric::Return,
        Metric::NormalizedReturn,
        Metric::Cvar,
        Metric::NormalizedCvar,
        Metric::Aoi,
        Metric::PowerDbm,
        Metric::PowerDbmMeanOfTx,
        Metric::PowerDbmAllSteps,
        Metric::TxPerStep,
        Metric::ViolationPct,
    ];

    /// The text name (`normalized-cvar`), as serde writes it.
    pub fn name(self) -> &'static str {
        match self {
            Metric::Return => "return",
            Metric::NormalizedReturn => "normalized-return",
            Metric::Cvar => "cvar",
            Metric::NormalizedCvar => "normalized-cvar",
            Metric::Aoi => "aoi",
            Metric::PowerDbm => "power-dbm",
            Metric::PowerDbmMeanOfTx => "power-dbm-mean-of-tx",
            Metric::PowerDbmAllSteps => "power-dbm-all-steps",
            Metric::TxPerStep => "tx-per-step",
            Metric::ViolationPct => "violation-pct",
        }
    }

    /// A human label for tables and axes.
    pub fn label(self) -> &'static str {
        match self {
            Metric::Return => "average return",
            Metric::NormalizedReturn => "normalized return (÷1000)",
            Metric::Cvar => "CVaR of returns",
            Metric::NormalizedCvar => "normalized CVaR (÷1000)",
            Metric::Aoi => "AoI",
            Metric::PowerDbm => "power per transmission (dBm)",
            Metric::PowerDbmMeanOfTx => "mean of transmissions' dBm",
            Metric::PowerDbmAllSteps => "power over all UAV-steps (dBm)",
            Metric::TxPerStep => "transmissions per UAV-step",
            Metric::ViolationPct => "violation rate (%)",
        }
    }

    /// This metric of an evaluation (`None` for a power reading without transmissions).
    pub fn of(&self, m: &EvalMetrics) -> Option<f64> {
        self.in_scores(&m.scores)
    }

    /// This metric of a set of scores (an evaluation's, or a row's).
    pub fn in_scores(&self, s: &Scores) -> Option<f64> {
        match self {
            Metric::Return => Some(s.mean_return),
            Metric::NormalizedReturn => Some(s.normalized_return),
            Metric::Cvar => Some(s.cvar),
            Metric::NormalizedCvar => Some(s.normalized_cvar),
            Metric::Aoi => Some(s.aoi),
            Metric::PowerDbm => s.power_dbm,
            Metric::PowerDbmMeanOfTx => s.power_dbm_mean_of_tx,
            Metric::PowerDbmAllSteps => s.power_dbm_all_steps,
            Metric::TxPerStep => Some(s.tx_per_step),
            Metric::ViolationPct => Some(s.violation_pct),
        }
    }
}

impl std::fmt::Display for Metric {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Metric {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Metric::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Metric::ALL.iter().map(|m| m.name()).collect();
                Error::config(
                    "metric",
                    format!("{s:?}"),
                    format!("one of: {}", names.join(", ")),
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cvar_hand_cases() {
        // n = 7, α = 0.15: ⌈1.05⌉ = 2 worst of {-5, -1, -3, -3, 0, 2, 9} → (-5 + -3)/2.
        assert_eq!(
            cvar(&[-5.0, -1.0, -3.0, -3.0, 0.0, 2.0, 9.0], 0.15).unwrap(),
            -4.0
        );
        // Ties: n = 20, α = 0.15 → 3 worst of a list with many equal values.
        let mut v = vec![-1.0; 10];
        v.extend([2.0; 10]);
        assert_eq!(cvar(&v, 0.15).unwrap(), -1.0);
        // 100 episodes at α = 0.15 average exactly the 15 worst.
        let v: Vec<f64> = (0..100).map(|k| k as f64).collect();
        assert_eq!(cvar(&v, 0.15).unwrap(), 7.0);
        assert_eq!(cvar(&[3.0], 0.15).unwrap(), 3.0);
        assert_eq!(cvar(&[1.0, 2.0], 1.0).unwrap(), 1.5);
        assert!(cvar(&[1.0], 0.0).is_err());
        assert!(cvar(&[], 0.5).is_err());
    }

    #[test]
    fn dbm_of_known_powers() {
        assert!((dbm(1e-3) - 0.0).abs() < 1e-12);
        assert!((dbm(1.0) - 30.0).abs() < 1e-12);
        assert!((dbm(9.3e-3) - 9.684_829_485_539_35).abs() < 1e-9);
    }

    /// A hand case: one UAV, 4 steps, transmissions of 1 mW and 100 mW in two of them.
    fn hand_metrics() -> EvalMetrics {
        let p = PowerStats::of(1e-3 + 1e-1, dbm(1e-3) + dbm(1e-1), 2, 4);
        EvalMetrics {
            episodes: 2,
            returns: vec![-1000.0, -3000.0],
            cvar_alpha: 0.5,
            scores: Scores {
                mean_return: -2000.0,
                normalized_return: -2.0,
                cvar: -3000.0,
                normalized_cvar: -3.0,
                aoi: 4.5,
                power_dbm: p.power_dbm,
                violation_pct: 25.0,
                power_dbm_mean_of_tx: p.power_dbm_mean_of_tx,
                power_dbm_all_steps: p.power_dbm_all_steps,
                tx_per_step: p.tx_per_step,
            },
            per_uav: vec![],
        }
    }

    #[test]
    fn power_three_ways_hand_case() {
        let m = hand_metrics();
        // Mean watts per transmission 50.5 mW → 17.03 dBm.
        assert!((m.scores.power_dbm.unwrap() - 10.0 * 50.5f64.log10()).abs() < 1e-12);
        // Mean of 0 dBm and 20 dBm.
        assert!((m.scores.power_dbm_mean_of_tx.unwrap() - 10.0).abs() < 1e-12);
        // 101 mW over 4 steps = 25.25 mW.
        assert!((m.scores.power_dbm_all_steps.unwrap() - 10.0 * 25.25f64.log10()).abs() < 1e-12);
        assert_eq!(m.scores.tx_per_step, 0.5);
        // No transmission: no power reading, rate 0.
        let none = PowerStats::of(0.0, 0.0, 0, 4);
        assert_eq!(
            (
                none.power_dbm,
                none.power_dbm_mean_of_tx,
                none.power_dbm_all_steps
            ),
            (None, None, None)
        );
        assert_eq!(none.tx_per_step, 0.0);
    }

    #[test]
    fn the_score_keys_are_the_fields_in_order_and_read_back() {
        let mut s = hand_metrics().scores;
        let text = serde_json::to_string(&s).unwrap();
        let keys: Vec<&str> = Scores::KEYS.iter().map(|k| k.key).collect();
        let at: Vec<usize> = keys
            .iter()
            .map(|k| text.find(&format!("\"{k}\":")).unwrap_or(usize::MAX))
            .collect();
        assert!(at.windows(2).all(|w| w[0] < w[1]), "{keys:?} vs {text}");
        let map: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&text).unwrap();
        assert_eq!(map.len(), Scores::KEYS.len(), "every field has a key");
        for (k, v) in Scores::KEYS.iter().zip(s.values()) {
            assert_eq!(map[k.key].as_f64(), v, "{}", k.key);
        }
        // Read back from its pairs with every optional score defined, then with none.
        let defined = keys.iter().copied().zip(s.values());
        assert_eq!(Scores::from_pairs(defined).unwrap(), s);
        // An optional score is exactly an Option field: undefined, it is null.
        (s.power_dbm, s.power_dbm_mean_of_tx, s.power_dbm_all_steps) = (None, None, None);
        let map: serde_json::Map<String, serde_json::Value> = serde_json::to_value(s)
            .unwrap()
            .as_object()
            .unwrap()
            .clone();
        for k in Scores::KEYS {
            assert_eq!(map[k.key].is_null(), k.optional, "{}", k.key);
        }
        // Read back from its pairs, and from a file written before the last three existed.
        let pairs = || keys.iter().copied().zip(s.values());
        assert_eq!(Scores::from_pairs(pairs()).unwrap(), s);
        let old = Scores::from_pairs(pairs().take(7)).unwrap();
        assert_eq!((old.power_dbm_all_steps, old.tx_per_step), (None, 0.0));
        let err = Scores::from_pairs(pairs().skip(1)).unwrap_err();
        assert!(err.contains("mean_return"), "{err}");
        // A score left out reads as serde reads a file without its key.
        let full = serde_json::to_value(s).unwrap();
        for k in &keys {
            let mut v = full.clone();
            v.as_object_mut().unwrap().remove(*k);
            let by_serde = serde_json::from_value::<Scores>(v).ok();
            let by_pairs = Scores::from_pairs(pairs().filter(|(key, _)| key != k)).ok();
            assert_eq!(by_pairs, by_serde, "{k} left out");
        }
        let err = Scores::from_pairs([("aoi", None)]).unwrap_err();
        assert!(err.contains("`aoi` is empty"), "{err}");
        let err = Scores::from_pairs([("return", Some(1.0))]).unwrap_err();
        assert!(err.contains("`return` is no score"), "{err}");
    }

    #[test]
    fn metric_of_each_variant_on_a_hand_case() {
        let m = hand_metrics();
        let want = [
            (Metric::Return, Some(-2000.0)),
            (Metric::NormalizedReturn, Some(-2.0)),
            (Metric::Cvar, Some(-3000.0)),
            (Metric::NormalizedCvar, Some(-3.0)),
            (Metric::Aoi, Some(4.5)),
            (Metric::PowerDbm, m.scores.power_dbm),
            (Metric::PowerDbmMeanOfTx, Some(10.0)),
            (Metric::PowerDbmAllSteps, m.scores.power_dbm_all_steps),
            (Metric::TxPerStep, Some(0.5)),
            (Metric::ViolationPct, Some(25.0)),
        ];
        assert_eq!(want.len(), Metric::ALL.len());
        for ((metric, value), listed) in want.into_iter().zip(Metric::ALL) {
            assert_eq!(metric, listed, "Metric::ALL order");
            let got = metric.of(&m);
            match (got, value) {
                (Some(g), Some(v)) => assert!((g - v).abs() < 1e-12, "{metric}: {g} vs {v}"),
                _ => assert_eq!(got, value, "{metric}"),
            }
            // Name, serde and FromStr agree; the label is for people.
            assert_eq!(metric.name().parse::<Metric>().unwrap(), metric);
            assert_eq!(
                serde_json::to_string(&metric).unwrap(),
                format!("\"{}\"", metric.name())
            );
            assert!(!metric.label().is_empty());
        }
        let e = "power".parse::<Metric>().unwrap_err().to_string();
        assert!(
            e.contains("metric") && e.contains("power-dbm-all-steps") && e.contains("\"power\""),
            "{e}"
        );
    }

    #[test]
    fn evaluate_reports_the_three_power_readings_consistently() {
        use crate::{DetPolicy, TaskDistribution};
        let cfg = EnvConfig::paper();
        let task = TaskDistribution::new(&cfg).sample(3);
        let mut p = DetPolicy::new(&cfg, &task).unwrap();
        let m = evaluate(&cfg, &task, &mut p, 4, 1, 0.15).unwrap();
        let (p, g, all) = (
            m.scores.power_dbm.unwrap(),
            m.scores.power_dbm_mean_of_tx.unwrap(),
            m.scores.power_dbm_all_steps.unwrap(),
        );
        // det schedules every step: one transmission per UAV-step.
        assert_eq!(m.scores.tx_per_step, 1.0);
        assert!(g <= p + 1e-9, "mean of dBm {g} ≤ dBm of mean {p}");
        assert!((all - (p + 10.0 * m.scores.tx_per_step.log10())).abs() < 1e-9);
        for u in &m.per_uav {
            assert_eq!(u.tx_per_step, 1.0);
            assert!(u.power_dbm_mean_of_tx.unwrap() <= u.power_dbm.unwrap() + 1e-9);
        }
    }
}

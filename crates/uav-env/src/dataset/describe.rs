//! What `mcqr-cli dataset info` says of a dataset: its metadata, shapes and each split's
//! statistics, as text or as JSON.

use std::fmt::Write as _;

use super::data::Dataset;
use super::metadata::{GenericOrigin, Origin, UavOrigin};
use super::split_stats::SplitStats;
use crate::Behaviour;

/// What the text says of the UAV statistics on generic data.
const UAV_ONLY: &str = "violations, penalties and power: UAV-only statistics (n/a on generic data)";

/// The dataset read from `file` (of `bytes` bytes) as text, one line per fact.
pub fn text(ds: &Dataset, file: &str, bytes: u64) -> String {
    let mut s = String::new();
    let m = &ds.meta;
    let _ = writeln!(s, "{file}  ({:.1} KiB)", bytes as f64 / 1024.0);
    let _ = writeln!(s, "  name            {}", m.name);
    let _ = writeln!(
        s,
        "  format          mcqr-dataset v{} (written by uav-env {})",
        m.format_version, m.crate_version
    );
    match &m.origin {
        Origin::Uav(u) => uav_lines(&mut s, u),
        Origin::Generic(g) => generic_lines(&mut s, g),
    }
    let _ = writeln!(s, "  seed            {}", m.seed);
    let _ = writeln!(
        s,
        "  experience rows support {}.., query {}..",
        m.support_start, m.query_start
    );
    let shape = ds.shape();
    let _ = writeln!(
        s,
        "  shapes          {} agents × obs_dim {}, {}, {} actions per agent",
        shape.agents,
        shape.obs_dim,
        if shape.state_dim == 0 {
            "no global state".to_string()
        } else {
            format!("global state of {}", shape.state_dim)
        },
        shape.num_actions
    );
    let (support, query) = ds.stats();
    for (name, st) in [("support", &support), ("query", &query)] {
        split_lines(&mut s, name, st, ds.is_uav());
    }
    s
}

fn uav_lines(s: &mut String, u: &UavOrigin) {
    let _ = writeln!(s, "  behaviour       {}", u.behaviour);
    if let Behaviour::Dqn { settings } = &u.behaviour
        && !settings.is_null()
    {
        let _ = writeln!(s, "  dqn settings    {settings}");
    }
    let t = &u.task;
    let _ = writeln!(
        s,
        "  task            λ = {}, risk origin ({}, {}), devices {:?}{}",
        t.lambda,
        t.risk_origin[0],
        t.risk_origin[1],
        t.devices,
        if t.weights.is_some() {
            ", weighted"
        } else {
            ""
        }
    );
    let c = &u.config;
    let _ = writeln!(
        s,
        "  env             {}×{} grid, {} devices, {} UAVs, T = {}, p_risk {}, penalty {}, fading {}",
        c.grid, c.grid, c.devices, c.uavs, c.episode_len, c.p_risk, c.penalty, c.fading
    );
}

fn generic_lines(s: &mut String, g: &GenericOrigin) {
    let _ = writeln!(s, "  behaviour       {}", g.behaviour.name);
    if !g.behaviour.settings.is_null() {
        let _ = writeln!(s, "  settings        {}", g.behaviour.settings);
    }
    let _ = writeln!(s, "  task            {}", g.task);
    let _ = writeln!(
        s,
        "  env             {} {} (generic){}",
        g.env,
        g.env_version,
        g.episode_len
            .map_or(String::new(), |t| format!(", T = {t}"))
    );
}

fn split_lines(s: &mut String, name: &str, st: &SplitStats, uav: bool) {
    let _ = writeln!(
        s,
        "  {name:<8} {} transitions, {} complete episodes (+{} rows of partial ones)",
        st.rows, st.episodes, st.partial_rows
    );
    if st.episodes > 0 {
        let _ = writeln!(
            s,
            "           return mean {:.1} ± {:.1} (normalized {:.3}), min {:.1}, max {:.1}, CVaR15% {:.1}",
            st.mean_return,
            st.std_return,
            st.normalized_mean_return(),
            st.min_return,
            st.max_return,
            st.cvar15_return
        );
    }
    if uav {
        let _ = writeln!(
            s,
            "           reward/step {:.3}, violations {:.2}% of UAV-steps, {} penalties, power {}",
            st.mean_reward,
            st.violation_pct,
            st.penalties,
            st.power_dbm
                .map_or("n/a".to_string(), |p| format!("{p:.2} dBm"))
        );
    } else {
        let _ = writeln!(
            s,
            "           reward/step {:.3}; {UAV_ONLY}",
            st.mean_reward
        );
    }
}

/// The dataset read from `file` as JSON: its metadata, shape and each split's statistics
/// (an undefined number is `null`; on generic data the UAV-only statistics are named as
/// such).
pub fn json(ds: &Dataset, file: &str) -> serde_json::Value {
    let (support, query) = ds.stats();
    serde_json::json!({
        "file": file,
        "meta": ds.meta,
        "shape": ds.shape(),
        "support": split_json(&support, ds.is_uav()),
        "query": split_json(&query, ds.is_uav()),
    })
}

fn split_json(s: &SplitStats, uav: bool) -> serde_json::Value {
    let num = |x: f64| {
        if x.is_finite() {
            serde_json::json!(x)
        } else {
            serde_json::Value::Null
        }
    };
    let mut v = serde_json::json!({
        "rows": s.rows,
        "episodes": s.episodes,
        "partial_rows": s.partial_rows,
        "mean_return": num(s.mean_return),
        "std_return": num(s.std_return),
        "min_return": num(s.min_return),
        "max_return": num(s.max_return),
        "cvar15_return": num(s.cvar15_return),
        "mean_reward": num(s.mean_reward),
    });
    let o = v.as_object_mut().expect("an object");
    if uav {
        o.insert("violation_pct".into(), num(s.violation_pct));
        o.insert("penalties".into(), s.penalties.into());
        o.insert("power_dbm".into(), serde_json::json!(s.power_dbm));
    } else {
        o.insert("uav_only".into(), UAV_ONLY.into());
    }
    v
}

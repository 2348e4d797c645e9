//! Rollouts recorded step by step into an MCAP file.

use std::path::Path;

use anyhow::Result;
use uav_env::{BatchEnv, EnvConfig, Task};

use crate::io::write_atomic;

/// Records `episodes` episodes of `policy` on `task` step by step into an MCAP file:
/// topic `/uav/task` (one message: devices, risk region, λ) and `/uav/rollout` (one
/// message per step: UAV cells, AoI, served devices, power, penalty, reward), JSON with a
/// JSON schema, log time 0.1 s per step. Episode k uses the seed `evaluate` gives episode k.
pub fn record_rollouts(
    env_cfg: &EnvConfig,
    task: &Task,
    policy: &mut dyn uav_env::Policy,
    episodes: usize,
    seed: u64,
    path: &Path,
) -> Result<()> {
    use std::collections::BTreeMap;
    let mut env = uav_env::Env::new(env_cfg.clone(), task.clone())?;
    let agents = env.num_agents();
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .profile("")
            .create(&mut buf)?;
        let task_schema =
            w.add_schema("mcqr.rollout.Task", "jsonschema", TASK_SCHEMA.as_bytes())?;
        let step_schema =
            w.add_schema("mcqr.rollout.Step", "jsonschema", STEP_SCHEMA.as_bytes())?;
        let task_ch = w.add_channel(task_schema, "/uav/task", "json", &BTreeMap::new())?;
        let step_ch = w.add_channel(step_schema, "/uav/rollout", "json", &BTreeMap::new())?;
        let [i, j] = task.risk_origin;
        let task_msg = serde_json::json!({
            "grid": env_cfg.grid,
            "devices": task.devices.iter().map(|c| serde_json::json!({"x": c[0], "y": c[1]})).collect::<Vec<_>>(),
            "risk_region": {"x0": i, "y0": j, "x1": i + env_cfg.risk_w - 1, "y1": j + env_cfg.risk_h - 1},
            "lambda": task.lambda,
            "episodes": episodes,
            "episode_len": env_cfg.episode_len,
        });
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: task_ch,
                sequence: 0,
                log_time: 0,
                publish_time: 0,
            },
            serde_json::to_string(&task_msg)?.as_bytes(),
        )?;
        let mut obs = vec![0f32; agents * env_cfg.obs_dim()];
        let mut actions = vec![0u32; agents];
        let mut seq = 0u32;
        for ep in 0..episodes {
            env.reset(BatchEnv::env_seed(seed, ep));
            let mut ret = 0.0;
            let mut t = 0u64;
            loop {
                env.observe_all(&mut obs);
                policy.act(&obs, &mut actions);
                let step = env.step(&actions)?;
                ret += step.reward;
                t += 1;
                let info = env.info();
                let uavs: Vec<serde_json::Value> = (0..agents)
                    .map(|u| {
                        let c = env.uav_cells()[u];
                        serde_json::json!({
                            "x": c[0], "y": c[1],
                            "action": actions[u],
                            "served": info.served[u].map_or(-1, |d| d as i64),
                            "power_w": info.power_w[u],
                            "power_dbm": if info.power_w[u] > 0.0 { Some(uav_env::dbm(info.power_w[u])) } else { None },
                            "in_risk": info.in_risk[u],
                            "penalty": info.penalty[u],
                        })
                    })
                    .collect();
                let msg = serde_json::json!({
                    "episode": ep, "t": t, "reward": step.reward, "return": ret,
                    "aoi": env.aoi(), "aoi_mean": info.aoi_mean, "uavs": uavs,
                });
                let time = ((ep as u64) * (env_cfg.episode_len as u64 + 1) + t)
                    * uav_env::dataset::STEP_NS;
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: step_ch,
                        sequence: seq,
                        log_time: time,
                        publish_time: time,
                    },
                    serde_json::to_string(&msg)?.as_bytes(),
                )?;
                seq += 1;
                if step.done {
                    break;
                }
            }
        }
        w.finish()?;
    }
    write_atomic(path, &buf.into_inner())
}

const TASK_SCHEMA: &str = r#"{"type":"object","title":"mcqr.rollout.Task","properties":{"grid":{"type":"integer"},"devices":{"type":"array","items":{"type":"object","properties":{"x":{"type":"integer"},"y":{"type":"integer"}}}},"risk_region":{"type":"object","properties":{"x0":{"type":"integer"},"y0":{"type":"integer"},"x1":{"type":"integer"},"y1":{"type":"integer"}}},"lambda":{"type":"number"},"episodes":{"type":"integer"},"episode_len":{"type":"integer"}}}"#;

const STEP_SCHEMA: &str = r#"{"type":"object","title":"mcqr.rollout.Step","properties":{"episode":{"type":"integer"},"t":{"type":"integer"},"reward":{"type":"number"},"return":{"type":"number"},"aoi":{"type":"array","items":{"type":"integer"}},"aoi_mean":{"type":"number"},"uavs":{"type":"array","items":{"type":"object","properties":{"x":{"type":"integer"},"y":{"type":"integer"},"action":{"type":"integer"},"served":{"type":"integer","description":"device served, -1 for none"},"power_w":{"type":"number"},"power_dbm":{"type":["number","null"]},"in_risk":{"type":"boolean"},"penalty":{"type":"boolean"}}}}}}"#;

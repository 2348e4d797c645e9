//! Writing a [`Dataset`] as one MCAP file: metadata records first, then the schema, the
//! channel and the transition chunks, zstd-compressed on one thread so the bytes depend
//! only on the data.

use std::collections::BTreeMap;
use std::io::{Cursor, Seek, Write};
use std::path::Path;

use prost::Message as _;

use super::error::{DatasetError, DatasetResult};
use super::metadata::Origin;
use super::metadata::{self, Counts};
use super::schema::{SCHEMA_NAME, Split, TOPIC, TransitionChunk, schema_bytes_of};
use super::{Dataset, STEP_NS};
use crate::transitions::Transitions;

/// Most rows in one message; bounds the message size for very long episodes.
const MAX_ROWS_PER_MESSAGE: usize = 10_000;
/// Uncompressed bytes per MCAP chunk before it is compressed and flushed.
const CHUNK_BYTES: u64 = 4 << 20;
/// zstd level: 1 is ~2× faster than the default 3 at a few % larger files, which keeps a
/// 1 M-transition write within budget on a slow core.
const ZSTD_LEVEL: u32 = 1;
/// Rows per message of a generic dataset without a fixed episode length.
const GENERIC_ROWS_PER_MESSAGE: usize = 1_000;

impl Dataset {
    /// Rows per protobuf message: one episode (`episode_len` rows, capped at 10 000;
    /// 1 000 for a generic dataset without a fixed episode length).
    pub fn rows_per_message(&self) -> usize {
        self.meta
            .episode_len()
            .map_or(GENERIC_ROWS_PER_MESSAGE, |t| {
                t.min(MAX_ROWS_PER_MESSAGE as u64) as usize
            })
            .clamp(1, MAX_ROWS_PER_MESSAGE)
    }

    /// Checks that the dataset is internally consistent before it is written: config,
    /// task and behaviour valid, both splits shaped for the config, actions and served
    /// devices in range.
    pub fn validate(&self) -> DatasetResult<()> {
        self.validate_at("<memory>")
    }

    pub(crate) fn validate_at(&self, path: &str) -> DatasetResult<()> {
        let inv = |m: String| DatasetError::invalid(path, m);
        match &self.meta.origin {
            Origin::Uav(u) => self.validate_uav(u, path)?,
            Origin::Generic(g) => self.validate_generic(g, path)?,
        }
        for (split, t) in [("support", &self.support), ("query", &self.query)] {
            check_finite(split, t).map_err(inv)?;
        }
        Ok(())
    }

    fn validate_uav(&self, u: &super::metadata::UavOrigin, path: &str) -> DatasetResult<()> {
        let inv = |m: String| DatasetError::invalid(path, m);
        let cfg = &u.config;
        cfg.validate().map_err(|e| inv(e.to_string()))?;
        u.task.validate(cfg).map_err(|e| inv(e.to_string()))?;
        u.behaviour.validate().map_err(|e| inv(e.to_string()))?;
        u.validate_penalty().map_err(|e| inv(e.to_string()))?;
        let agents = cfg.uavs as usize;
        let obs_dim = cfg.obs_dim();
        let actions = cfg.num_actions() as u32;
        let devices = cfg.devices as i32;
        for (split, t) in [("support", &self.support), ("query", &self.query)] {
            t.validate()
                .map_err(|e| inv(format!("{split} split: {e}")))?;
            if t.agents != agents || t.obs_dim != obs_dim {
                return Err(inv(format!(
                    "{split} split has {} agents × obs_dim {}, the config needs {agents} × {obs_dim}",
                    t.agents, t.obs_dim
                )));
            }
            if t.state_dim != 0 {
                return Err(inv(format!(
                    "{split} split: `state_dim` = {}, a UAV dataset stores no global state (allowed: 0)",
                    t.state_dim
                )));
            }
            if !t.has_step_info() {
                return Err(inv(format!(
                    "{split} split lacks the UAV step info (`power_w`, `in_risk`, `penalty`, `served`)"
                )));
            }
            if let Some(a) = t.actions.iter().find(|&&a| a >= actions) {
                return Err(inv(format!(
                    "{split} split: action {a} out of range 0..{actions}"
                )));
            }
            if let Some(s) = t.served.iter().find(|&&s| s < -1 || s >= devices) {
                return Err(inv(format!(
                    "{split} split: served device {s} out of range -1..{devices}"
                )));
            }
        }
        Ok(())
    }

    fn validate_generic(
        &self,
        g: &super::metadata::GenericOrigin,
        path: &str,
    ) -> DatasetResult<()> {
        let inv = |m: String| DatasetError::invalid(path, m);
        g.validate().map_err(|e| inv(e.to_string()))?;
        let s = &self.support;
        if s.agents == 0 {
            return Err(inv(
                "`agents` = 0: a dataset needs at least 1 agent".to_string()
            ));
        }
        if s.obs_dim == 0 {
            return Err(inv(
                "`obs_dim` = 0: each agent's observation needs at least 1 value".to_string(),
            ));
        }
        let actions = g.num_actions as u64;
        for (split, t) in [("support", &self.support), ("query", &self.query)] {
            t.validate()
                .map_err(|e| inv(format!("{split} split: {e}")))?;
            if t.is_empty() {
                return Err(inv(format!(
                    "{split} split is empty: each split needs at least 1 transition"
                )));
            }
            if (t.agents, t.obs_dim, t.state_dim) != (s.agents, s.obs_dim, s.state_dim) {
                return Err(inv(format!(
                    "{split} split has {} agents × obs_dim {} (state_dim {}), the support split {} × {} ({})",
                    t.agents, t.obs_dim, t.state_dim, s.agents, s.obs_dim, s.state_dim
                )));
            }
            if let Some((k, a)) = t
                .actions
                .iter()
                .enumerate()
                .find(|&(_, &a)| a as u64 >= actions)
            {
                return Err(inv(format!(
                    "{split} split: `actions` row {} agent {} = {a}, allowed 0..{actions} (`num_actions` = {actions})",
                    k / t.agents,
                    k % t.agents
                )));
            }
        }
        Ok(())
    }

    /// Writes the dataset to `path` atomically ([`crate::write_atomic_with`]): into a
    /// temporary file in the same directory, synced, then renamed over `path`. An
    /// interrupted write leaves at most a `.NAME.tmp-PID` file, never a file that looks
    /// complete.
    pub fn write(&self, path: impl AsRef<Path>) -> DatasetResult<()> {
        let path = path.as_ref();
        self.validate_at(&path.display().to_string())?;
        crate::atomic::write_atomic_with(path, |out| {
            self.write_to(out).map_err(|e| match e {
                DatasetError::Io { source, .. } => source,
                other => std::io::Error::other(other.to_string()),
            })
        })
        .map_err(|e| match e {
            crate::Error::Io { source, .. } => DatasetError::io(path, source),
            other => DatasetError::invalid(&path.display().to_string(), other.to_string()),
        })
    }

    /// The file's bytes, in memory (what [`Dataset::write`] puts on disk).
    pub fn to_bytes(&self) -> DatasetResult<Vec<u8>> {
        self.validate()?;
        let mut cur = Cursor::new(Vec::new());
        self.write_to(&mut cur)?;
        Ok(cur.into_inner())
    }

    /// Writes the MCAP stream to any seekable sink (no validation, no temp file).
    fn write_to<W: Write + Seek>(&self, sink: W) -> DatasetResult<()> {
        let mcap_err = |e: mcap::McapError| DatasetError::Io {
            path: "<sink>".into(),
            source: std::io::Error::other(e),
        };
        let rows_per_message = self.rows_per_message();
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Single-threaded zstd: multithreaded zstd may split work differently and
            // change the bytes; determinism is part of the format's contract.
            .compression_threads(0)
            .compression_level(ZSTD_LEVEL)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("");
        let mut w = opts.create(sink).map_err(mcap_err)?;
        let counts = Counts {
            support: self.support.len(),
            query: self.query.len(),
            agents: self.support.agents,
            obs_dim: self.support.obs_dim,
            state_dim: self.support.state_dim,
            rows_per_message,
        };
        let generic = matches!(self.meta.origin, Origin::Generic(_));
        for rec in metadata::to_records(&self.meta, counts) {
            w.write_metadata(&rec).map_err(mcap_err)?;
        }
        let schema = w
            .add_schema(SCHEMA_NAME, "protobuf", &schema_bytes_of(generic))
            .map_err(mcap_err)?;
        let channel = w
            .add_channel(schema, TOPIC, "protobuf", &BTreeMap::new())
            .map_err(mcap_err)?;
        let mut buf = Vec::new();
        let mut sequence = 0u32;
        let mut global_row = 0u64;
        for (split, t) in [(Split::Support, &self.support), (Split::Query, &self.query)] {
            let mut start = 0;
            while start < t.len() {
                let end = (start + rows_per_message).min(t.len());
                buf.clear();
                chunk_of(split, t, start, end)
                    .encode(&mut buf)
                    .expect("a Vec grows as needed");
                let time = global_row * STEP_NS;
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: channel,
                        sequence,
                        log_time: time,
                        publish_time: time,
                    },
                    &buf,
                )
                .map_err(mcap_err)?;
                sequence += 1;
                global_row += (end - start) as u64;
                start = end;
            }
        }
        w.finish().map_err(mcap_err)?;
        Ok(())
    }
}

/// Rows `start..end` of `t` as one message.
fn chunk_of(split: Split, t: &Transitions, start: usize, end: usize) -> TransitionChunk {
    let a = t.agents;
    let od = t.obs_dim;
    let sd = t.state_dim;
    let flags = |v: &[u8]| v.iter().map(|&x| x != 0).collect::<Vec<bool>>();
    // Optional columns (the UAV step info, the global state) stay empty when they are.
    fn cut<T: Clone>(v: &[T], start: usize, end: usize, per: usize) -> &[T] {
        if v.is_empty() {
            &[]
        } else {
            &v[start * per..end * per]
        }
    }
    TransitionChunk {
        split: split as i32,
        first_row: start as u64,
        rows: (end - start) as u32,
        agents: a as u32,
        obs_dim: od as u32,
        obs: t.obs[start * a * od..end * a * od].to_vec(),
        actions: t.actions[start * a..end * a].to_vec(),
        reward: t.reward[start..end].to_vec(),
        next_obs: t.next_obs[start * a * od..end * a * od].to_vec(),
        done: flags(&t.done[start..end]),
        power_w: cut(&t.power_w, start, end, a).to_vec(),
        in_risk: flags(cut(&t.in_risk, start, end, a)),
        penalty: flags(cut(&t.penalty, start, end, a)),
        served: cut(&t.served, start, end, a).to_vec(),
        state_dim: sd as u32,
        state: cut(&t.state, start, end, sd).to_vec(),
        next_state: cut(&t.next_state, start, end, sd).to_vec(),
    }
}

/// The first non-finite reward, observation or state of a split, named.
fn check_finite(split: &str, t: &Transitions) -> Result<(), String> {
    let row = |k: usize, per: usize| k.checked_div(per).unwrap_or(0);
    let cols: [(&str, &[f32], usize); 5] = [
        ("reward", &t.reward, 1),
        ("obs", &t.obs, t.agents * t.obs_dim),
        ("next_obs", &t.next_obs, t.agents * t.obs_dim),
        ("state", &t.state, t.state_dim),
        ("next_state", &t.next_state, t.state_dim),
    ];
    for (name, col, per) in cols {
        if let Some((k, v)) = col.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(format!(
                "{split} split: `{name}` row {} is {v}; allowed: finite numbers",
                row(k, per)
            ));
        }
    }
    Ok(())
}

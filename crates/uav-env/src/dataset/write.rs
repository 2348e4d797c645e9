//! Writing a [`Dataset`] as one MCAP file: metadata records first, then the schema, the
//! channel and the transition chunks, zstd-compressed on one thread so the bytes depend
//! only on the data.

use std::collections::BTreeMap;
use std::io::{Cursor, Seek, Write};
use std::path::Path;

use prost::Message as _;

use super::error::{DatasetError, DatasetResult};
use super::metadata::{self, Counts};
use super::schema::{SCHEMA_NAME, Split, TOPIC, TransitionChunk, schema_bytes};
use super::{Dataset, STEP_NS};
use crate::transitions::Transitions;

/// Most rows in one message; bounds the message size for very long episodes.
const MAX_ROWS_PER_MESSAGE: usize = 10_000;
/// Uncompressed bytes per MCAP chunk before it is compressed and flushed.
const CHUNK_BYTES: u64 = 4 << 20;
/// zstd level: 1 is ~2× faster than the default 3 at a few % larger files, which keeps a
/// 1 M-transition write within budget on a slow core.
const ZSTD_LEVEL: u32 = 1;

impl Dataset {
    /// Rows per protobuf message: one episode (`episode_len` rows, capped at 10 000).
    pub fn rows_per_message(&self) -> usize {
        (self.meta.config.episode_len as usize).clamp(1, MAX_ROWS_PER_MESSAGE)
    }

    /// Checks that the dataset is internally consistent before it is written: config,
    /// task and behaviour valid, both splits shaped for the config, actions and served
    /// devices in range.
    pub fn validate(&self) -> DatasetResult<()> {
        self.validate_at("<memory>")
    }

    pub(crate) fn validate_at(&self, path: &str) -> DatasetResult<()> {
        let inv = |m: String| DatasetError::invalid(path, m);
        let cfg = &self.meta.config;
        cfg.validate().map_err(|e| inv(e.to_string()))?;
        self.meta
            .task
            .validate(cfg)
            .map_err(|e| inv(e.to_string()))?;
        self.meta
            .behaviour
            .validate()
            .map_err(|e| inv(e.to_string()))?;
        self.meta
            .validate_penalty()
            .map_err(|e| inv(e.to_string()))?;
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
            rows_per_message,
        };
        for rec in metadata::to_records(&self.meta, counts) {
            w.write_metadata(&rec).map_err(mcap_err)?;
        }
        let schema = w
            .add_schema(SCHEMA_NAME, "protobuf", &schema_bytes())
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
    let flags = |v: &[u8]| v.iter().map(|&x| x != 0).collect::<Vec<bool>>();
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
        power_w: t.power_w[start * a..end * a].to_vec(),
        in_risk: flags(&t.in_risk[start * a..end * a]),
        penalty: flags(&t.penalty[start * a..end * a]),
        served: t.served[start * a..end * a].to_vec(),
    }
}

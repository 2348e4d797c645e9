//! Checkpoints: a set of agent networks (optionally their targets) with their config, in one
//! self-describing file.
//!
//! Layout (all integers little-endian):
//!
//! ```text
//! b"MCQRCKPT"  8 bytes magic
//! u32          format version (1)
//! u64          header length H
//! H bytes      JSON header: CheckpointHeader (net config, agents, algorithm, extra, tensor list)
//! u64          FNV-1a 64 checksum of the payload
//! payload      every tensor as f32, in header order
//! ```
//!
//! Values are stored bit for bit, so a round trip is exact. The file is written to a
//! temporary name and renamed, so a crash never leaves a partial file under the real name.

use std::path::Path;

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::algorithm::Algorithm;
use crate::error::{Error, Result};
use crate::qnet::{AgentNets, QNetConfig};

const MAGIC: &[u8; 8] = b"MCQRCKPT";
const VERSION: u32 = 1;
/// The largest checkpoint file read (16 GiB; the paper's networks take ≈ 0.5 MB).
pub const MAX_CHECKPOINT_BYTES: u64 = 16 << 30;

/// Per layer `(weight [fan_in × fan_out] row-major, bias)` of one network.
pub type NetParams = Vec<(Vec<f32>, Vec<f32>)>;

/// The JSON header of a checkpoint file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointHeader {
    /// Shape of every network.
    pub net: QNetConfig,
    /// Number of agents.
    pub agents: usize,
    /// Whether target networks follow the online ones.
    pub has_target: bool,
    /// The algorithm that produced them, if known.
    pub algorithm: Option<Algorithm>,
    /// Free-form metadata (e.g. the resolved learner config, epoch).
    pub extra: serde_json::Value,
    /// Number of f32 values in the payload (a consistency check).
    pub payload_len: u64,
}

/// The contents of a checkpoint, on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// The header.
    pub header: CheckpointHeader,
    /// Online networks, one per agent.
    pub online: Vec<NetParams>,
    /// Target networks, if saved.
    pub target: Option<Vec<NetParams>>,
}

impl Checkpoint {
    /// Snapshot of `online` (and `target`) networks.
    pub fn from_nets(
        online: &AgentNets,
        target: Option<&AgentNets>,
        algorithm: Option<Algorithm>,
        extra: serde_json::Value,
    ) -> Result<Self> {
        let net = online.config();
        if let Some(t) = target
            && (t.config() != net || t.agents() != online.agents())
        {
            return Err(Error::shape(
                "target networks",
                format!("{:?}", t.config()),
                format!("{net:?}"),
            ));
        }
        let grab = |n: &AgentNets| n.nets.iter().map(|q| q.parameters()).collect::<Vec<_>>();
        let online_p = grab(online);
        let target_p = target.map(grab);
        let per_net = net.num_params() as u64;
        let sets = 1 + u64::from(target_p.is_some());
        Ok(Self {
            header: CheckpointHeader {
                net,
                agents: online.agents(),
                has_target: target_p.is_some(),
                algorithm,
                extra,
                payload_len: per_net * online.agents() as u64 * sets,
            },
            online: online_p,
            target: target_p,
        })
    }

    /// Writes the file (atomically: temporary file, then rename).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let buf = self.to_bytes()?;
        // The project's one atomic write: temporary file, fsync, rename.
        uav_env::write_atomic(path.as_ref(), &buf).map_err(Error::from)
    }

    /// The bytes of the file [`save`](Self::save) writes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let header = serde_json::to_vec(&self.header).map_err(|source| Error::Json {
            what: "checkpoint header".into(),
            source,
        })?;
        let mut payload = Vec::with_capacity(self.header.payload_len as usize * 4);
        for set in std::iter::once(&self.online).chain(self.target.as_ref()) {
            for net in set {
                for (w, b) in net {
                    for x in w.iter().chain(b) {
                        payload.extend_from_slice(&x.to_le_bytes());
                    }
                }
            }
        }
        let mut buf = Vec::with_capacity(8 + 4 + 8 + header.len() + 8 + payload.len());
        buf.extend_from_slice(MAGIC);
        buf.extend_from_slice(&VERSION.to_le_bytes());
        buf.extend_from_slice(&(header.len() as u64).to_le_bytes());
        buf.extend_from_slice(&header);
        buf.extend_from_slice(&fnv1a(&payload).to_le_bytes());
        buf.extend_from_slice(&payload);
        Ok(buf)
    }

    /// Reads a file written by [`save`](Self::save); errors clearly on a foreign, truncated,
    /// corrupt or newer file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        // Only a regular file, of bounded size (a FIFO or /dev/zero must not hang or fill
        // the memory).
        let bytes = uav_env::textfile::read_bytes_bounded(path, "checkpoint", MAX_CHECKPOINT_BYTES)
            .map_err(|e| match e {
                // A missing or unreadable file stays an IO error (callers tell it apart).
                uav_env::Error::Io { source, .. } => Error::Io {
                    path: path.to_path_buf(),
                    source,
                },
                e => Error::Checkpoint {
                    path: path.to_path_buf(),
                    reason: e.to_string(),
                },
            })?;
        Self::from_bytes(&bytes, path)
    }

    /// The header of the checkpoint at `path` alone, without reading its payload (e.g. to
    /// size what loading it would allocate). The payload is not checked.
    pub fn read_header(path: impl AsRef<Path>) -> Result<CheckpointHeader> {
        use std::io::Read;
        let path = path.as_ref();
        let bad = |reason: String| Error::Checkpoint {
            path: path.to_path_buf(),
            reason,
        };
        let io = |source| Error::Io {
            path: path.to_path_buf(),
            source,
        };
        let (mut f, _) = uav_env::textfile::open_bounded(path, "checkpoint", MAX_CHECKPOINT_BYTES)
            .map_err(|e| match e {
                // A missing or unreadable file stays an IO error (callers tell it apart).
                uav_env::Error::Io { source, .. } => io(source),
                e => bad(e.to_string()),
            })?;
        let mut head = [0u8; PREFIX];
        f.read_exact(&mut head)
            .map_err(|_| bad("not an M-CQR checkpoint (shorter than its header)".into()))?;
        let hlen = header_len(&head, path)?;
        // A header is a few hundred bytes of JSON; a larger claim is damage.
        if hlen > 1 << 24 {
            return Err(bad(format!("header of {hlen} bytes announced")));
        }
        let mut json = Vec::with_capacity(hlen);
        f.take(hlen as u64).read_to_end(&mut json).map_err(io)?;
        if json.len() != hlen {
            return Err(bad(format!("truncated: header of {hlen} bytes announced")));
        }
        parse_header(&json, path)
    }

    pub(crate) fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::Checkpoint {
            path: path.to_path_buf(),
            reason,
        };
        if bytes.len() < PREFIX {
            return Err(bad(
                "not an M-CQR checkpoint (magic bytes `MCQRCKPT` missing)".into(),
            ));
        }
        let hlen = header_len(&bytes[..PREFIX], path)?;
        let body = &bytes[PREFIX..];
        if body.len() < hlen.saturating_add(8) {
            return Err(bad(format!(
                "truncated: header of {hlen} bytes announced, {} bytes left",
                body.len()
            )));
        }
        let header = parse_header(&body[..hlen], path)?;
        let sum = u64::from_le_bytes(body[hlen..hlen + 8].try_into().expect("8 bytes"));
        let payload = &body[hlen + 8..];
        // Checked arithmetic, compared with what the file holds before anything is
        // allocated: a hostile header must not wrap around or ask for terabytes.
        let per_net = header.net.checked_num_params();
        let sets = 1 + usize::from(header.has_target);
        let Some(want) = per_net
            .and_then(|n| n.checked_mul(header.agents))
            .and_then(|n| n.checked_mul(sets))
            .filter(|n| n.checked_mul(4) == Some(payload.len()))
        else {
            return Err(bad(format!(
                "truncated or damaged: its header ({} agents × {} parameters × {sets}) disagrees with the {} payload bytes the file holds",
                header.agents,
                per_net.map_or("an overflowing number of".into(), |n| n.to_string()),
                payload.len()
            )));
        };
        if header.payload_len != want as u64 {
            return Err(bad(format!(
                "header payload_len {} disagrees with its network shape ({want})",
                header.payload_len
            )));
        }
        if payload.len() != want * 4 {
            return Err(bad(format!(
                "truncated or padded: payload has {} bytes, expected {}",
                payload.len(),
                want * 4
            )));
        }
        if fnv1a(payload) != sum {
            return Err(bad("payload checksum mismatch (corrupt file)".into()));
        }
        let mut vals = payload
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")));
        let widths = header.net.layer_widths();
        let mut read_set = || -> Vec<NetParams> {
            (0..header.agents)
                .map(|_| {
                    widths
                        .windows(2)
                        .map(|w| {
                            let wt: Vec<f32> = vals.by_ref().take(w[0] * w[1]).collect();
                            let b: Vec<f32> = vals.by_ref().take(w[1]).collect();
                            (wt, b)
                        })
                        .collect()
                })
                .collect()
        };
        let online = read_set();
        let target = header.has_target.then(&mut read_set);
        // A diverged network (NaN or ±inf weights) must not be fine-tuned or evaluated as
        // if it were one: every use of a checkpoint comes through here.
        for (which, set) in [("online", Some(&online)), ("target", target.as_ref())] {
            for (agent, layers) in set.into_iter().flatten().enumerate() {
                for (layer, (w, b)) in layers.iter().enumerate() {
                    if let Some(x) = w.iter().chain(b).find(|x| !x.is_finite()) {
                        return Err(bad(format!(
                            "its {which} network of agent {agent} holds a non-finite parameter ({x}) in layer {layer}: the networks of a diverged run cannot be used"
                        )));
                    }
                }
            }
        }
        Ok(Self {
            header,
            online,
            target,
        })
    }

    /// Checks the file holds `agents` networks of shape `expected`, naming the first field
    /// that differs.
    pub fn check_shape(&self, expected: &QNetConfig, agents: usize, path: &Path) -> Result<()> {
        let (h, n) = (&self.header, &self.header.net);
        let fields = [
            ("agents", h.agents, agents),
            ("obs_dim", n.obs_dim, expected.obs_dim),
            ("num_actions", n.num_actions, expected.num_actions),
            ("quantiles", n.quantiles, expected.quantiles),
        ];
        let mismatch = |field: &'static str, found: String, expected: String| {
            Err(Error::CheckpointMismatch {
                path: path.to_path_buf(),
                field,
                found,
                expected,
            })
        };
        if let Some((field, found, want)) = fields.into_iter().find(|(_, f, w)| f != w) {
            return mismatch(field, found.to_string(), want.to_string());
        }
        if n.hidden != expected.hidden {
            return mismatch(
                "hidden",
                format!("{:?}", n.hidden),
                format!("{:?}", expected.hidden),
            );
        }
        Ok(())
    }

    /// The online networks on `device`.
    pub fn online_nets(&self, device: &Device) -> Result<AgentNets> {
        build(&self.header.net, &self.online, device)
    }

    /// The target networks on `device`, if saved.
    pub fn target_nets(&self, device: &Device) -> Result<Option<AgentNets>> {
        self.target
            .as_ref()
            .map(|t| build(&self.header.net, t, device))
            .transpose()
    }
}

fn build(cfg: &QNetConfig, sets: &[NetParams], device: &Device) -> Result<AgentNets> {
    let nets = sets
        .iter()
        .enumerate()
        .map(|(i, p)| cfg.from_parameters(i, p, device))
        .collect::<Result<_>>()?;
    Ok(AgentNets { nets })
}

/// Saves `online` (and `target`) networks to `path`.
pub fn save_nets(
    path: impl AsRef<Path>,
    online: &AgentNets,
    target: Option<&AgentNets>,
    algorithm: Option<Algorithm>,
    extra: serde_json::Value,
) -> Result<()> {
    Checkpoint::from_nets(online, target, algorithm, extra)?.save(path)
}

/// Loads the online networks from `path`, requiring `agents` networks of shape `expected`.
pub fn load_nets(
    path: impl AsRef<Path>,
    expected: &QNetConfig,
    agents: usize,
    device: &Device,
) -> Result<AgentNets> {
    let path = path.as_ref();
    let ck = Checkpoint::load(path)?;
    ck.check_shape(expected, agents, path)?;
    ck.online_nets(device)
}

/// Bytes before a checkpoint's JSON header: magic, format version, header length.
const PREFIX: usize = 20;

/// The header length that the prefix `head` ([`PREFIX`] bytes) announces, after checking
/// its magic bytes and format version.
fn header_len(head: &[u8], path: &Path) -> Result<usize> {
    let bad = |reason: String| Error::Checkpoint {
        path: path.to_path_buf(),
        reason,
    };
    if &head[..8] != MAGIC {
        return Err(bad(
            "not an M-CQR checkpoint (magic bytes `MCQRCKPT` missing)".into(),
        ));
    }
    let version = u32::from_le_bytes(head[8..12].try_into().expect("4 bytes"));
    if version != VERSION {
        return Err(bad(format!(
            "format version {version}, this build reads version {VERSION}"
        )));
    }
    let hlen = u64::from_le_bytes(head[12..PREFIX].try_into().expect("8 bytes"));
    usize::try_from(hlen).map_err(|_| bad(format!("header of {hlen} bytes announced")))
}

/// The JSON header `json` of the checkpoint at `path`, with its network shape and agents
/// checked.
fn parse_header(json: &[u8], path: &Path) -> Result<CheckpointHeader> {
    let header: CheckpointHeader = serde_json::from_slice(json).map_err(|source| Error::Json {
        what: format!("checkpoint header of {}", path.display()),
        source,
    })?;
    header.net.validate()?;
    if header.agents == 0 {
        return Err(Error::Checkpoint {
            path: path.to_path_buf(),
            reason: "header says 0 agents".into(),
        });
    }
    Ok(header)
}

/// FNV-1a, 64 bit: a cheap corruption check (not a cryptographic one).
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    uav_env::fnv1a64(bytes)
}

//! Reading a [`Dataset`] back, checking everything MCAP lets us check: magic bytes at
//! both ends, chunk, data-section and summary CRCs, then our own metadata, format
//! version, schema name and counts.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use mcap::records::{Record, op};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use prost::Message as _;

use super::error::{DatasetError, DatasetResult};
use super::metadata::{self, Counts, DatasetMeta};
use super::schema::{SCHEMA_NAME, Split, TransitionChunk};
use super::{Dataset, FORMAT_VERSION};
use crate::transitions::Transitions;

const MAGIC: &[u8] = mcap::MAGIC;

/// The largest dataset file read (8 GiB). A dataset of the paper's size (3,000 + 3,000
/// transitions, 2 UAVs) is ≈ 0.2 MB; the largest a config lets `collect` write
/// (10⁷ + 10⁷ transitions) is ≈ 0.7 GB compressed and ≈ 4.5 GB even if zstd gained
/// nothing, so every dataset the tools write is read, and a sparse or runaway file of
/// terabytes is refused before a byte is read (a dataset is read whole into memory).
pub const MAX_DATASET_BYTES: u64 = 8 << 30;

/// The bytes of dataset file `path`, read once: only a regular file (a FIFO would block,
/// `/dev/zero` would fill the memory) of at most [`MAX_DATASET_BYTES`].
fn read_dataset_file(path: &Path) -> DatasetResult<Vec<u8>> {
    crate::textfile::read_bytes_bounded(path, "dataset file", MAX_DATASET_BYTES).map_err(|e| {
        match e {
            crate::Error::Io { source, .. } => DatasetError::io(path, source),
            // Not a regular file, or over the limit: the reader's message names both.
            e => DatasetError::io(
                path,
                std::io::Error::new(std::io::ErrorKind::InvalidInput, refusal(&e)),
            ),
        }
    })
}

/// The reason of a refusal of the bounded reader, without its path (the dataset error
/// names it).
fn refusal(e: &crate::Error) -> String {
    match e {
        crate::Error::Parse { message, .. } => message.clone(),
        e => e.to_string(),
    }
}
/// Upper bound on one record or decompressed chunk; far above what the writer makes.
const RECORD_LIMIT: usize = 1 << 30;

impl Dataset {
    /// Reads and checks a dataset file.
    ///
    /// Errors: [`DatasetError::NotMcap`] (not an MCAP file), [`DatasetError::Truncated`]
    /// (ends early), [`DatasetError::Corrupted`] (a CRC or record structure fails),
    /// [`DatasetError::Foreign`] (an MCAP file without our metadata or schema),
    /// [`DatasetError::Version`] (another format version), [`DatasetError::Invalid`]
    /// (inconsistent contents).
    pub fn read(path: impl AsRef<Path>) -> DatasetResult<Dataset> {
        let path = path.as_ref();
        let bytes = read_dataset_file(path)?;
        Self::from_bytes_at(&bytes, &path.display().to_string())
    }

    /// Reads a dataset from its bytes (errors name the file `<memory>`).
    pub fn from_bytes(bytes: &[u8]) -> DatasetResult<Dataset> {
        Self::from_bytes_at(bytes, "<memory>")
    }

    /// Reads only the metadata records (fast: chunks are skipped, not decompressed) and
    /// the split sizes they declare. Checks the magic bytes and the format version but
    /// not the transitions; use [`Dataset::read`] for a full check.
    pub fn read_meta(path: impl AsRef<Path>) -> DatasetResult<(DatasetMeta, usize, usize)> {
        let path = path.as_ref();
        let bytes = read_dataset_file(path)?;
        Self::read_meta_at(&bytes, &path.display().to_string())
    }

    /// [`Dataset::read_meta`] of a file's bytes; errors name `path`.
    pub(crate) fn read_meta_at(
        bytes: &[u8],
        p: &str,
    ) -> DatasetResult<(DatasetMeta, usize, usize)> {
        check_magic(bytes, p)?;
        let mut records = BTreeMap::new();
        let opts = LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(RECORD_LIMIT);
        scan(bytes, p, opts, |opcode, data| {
            if opcode == op::METADATA
                && let Record::Metadata(m) = parse(p, opcode, data)?
            {
                records.insert(m.name, m.metadata);
            }
            Ok(())
        })?;
        let (meta, counts) = parse_meta(p, &records)?;
        Ok((meta, counts.support, counts.query))
    }

    pub(crate) fn from_bytes_at(bytes: &[u8], path: &str) -> DatasetResult<Dataset> {
        check_magic(bytes, path)?;
        let opts = LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(RECORD_LIMIT);
        let mut st = ReadState::default();
        // Content errors wait until the whole file has passed its CRC checks: a flipped
        // byte in a metadata name must read as corruption, not as a foreign file.
        let mut deferred = None;
        scan(bytes, path, opts, |opcode, data| {
            if deferred.is_none()
                && let Err(e) = st.record(path, opcode, data)
            {
                deferred = Some(e);
            }
            Ok(())
        })?;
        if let Some(e) = deferred {
            return Err(e);
        }

        // Our file? Then the right version? (Checked again here for files without messages.)
        let Some(records) = st.checked_meta else {
            return Err(DatasetError::foreign(
                path,
                format!("no `{}` metadata record", metadata::META_DATASET),
            ));
        };
        if !st.has_schema {
            return Err(DatasetError::foreign(
                path,
                format!("no channel with the protobuf schema `{SCHEMA_NAME}`"),
            ));
        }
        let (meta, counts) = metadata::from_records(path, &records)?;
        // The shape of the rows: the config's for UAV data, the declared one otherwise.
        let (agents, obs_dim) = match meta.uav() {
            Some(u) => (u.config.uavs as usize, u.config.obs_dim()),
            None => (counts.agents, counts.obs_dim),
        };
        let state_dim = counts.state_dim;
        let empty = || Transitions::new(agents, obs_dim).with_state_dim(state_dim);
        let support = st.support.unwrap_or_else(empty);
        let query = st.query.unwrap_or_else(empty);
        let held = |t: &Transitions| (t.agents, t.obs_dim, t.state_dim);
        for (split, t) in [("support", &support), ("query", &query)] {
            if !t.is_empty() && held(t) != (agents, obs_dim, state_dim) {
                return Err(DatasetError::invalid(
                    path,
                    format!(
                        "metadata declares {agents} agents × obs_dim {obs_dim} (state_dim {state_dim}), the {split} messages hold {} × {} ({})",
                        t.agents, t.obs_dim, t.state_dim
                    ),
                ));
            }
        }
        let expect = Counts {
            support: support.len(),
            query: query.len(),
            agents,
            obs_dim,
            state_dim,
            rows_per_message: counts.rows_per_message,
        };
        if counts != expect {
            return Err(DatasetError::invalid(
                path,
                format!(
                    "metadata declares support {} + query {} rows of {} agents × obs_dim {}, the file holds {} + {} rows of {} × {}",
                    counts.support,
                    counts.query,
                    counts.agents,
                    counts.obs_dim,
                    expect.support,
                    expect.query,
                    agents,
                    obs_dim
                ),
            ));
        }
        let ds = Dataset {
            meta,
            support,
            query,
        };
        ds.validate_at(path)?;
        Ok(ds)
    }
}

/// Decoding state while the records stream by.
#[derive(Default)]
struct ReadState {
    /// Metadata records by name.
    records: BTreeMap<String, BTreeMap<String, String>>,
    /// `records`, once the dataset record's version has been checked.
    checked_meta: Option<BTreeMap<String, BTreeMap<String, String>>>,
    /// Schema id → is it ours.
    schemas: HashMap<u16, bool>,
    /// Channel id → it carries our schema.
    our_channels: HashMap<u16, bool>,
    has_schema: bool,
    chunk: TransitionChunk,
    support: Option<Transitions>,
    query: Option<Transitions>,
}

impl ReadState {
    fn record(&mut self, path: &str, opcode: u8, data: &[u8]) -> DatasetResult<()> {
        match opcode {
            op::METADATA => {
                if let Record::Metadata(m) = parse(path, opcode, data)? {
                    let is_dataset = m.name == metadata::META_DATASET;
                    self.records.insert(m.name, m.metadata);
                    if is_dataset {
                        check_version(path, &self.records)?;
                        self.checked_meta = Some(self.records.clone());
                    } else if let Some(c) = &mut self.checked_meta {
                        c.clone_from(&self.records);
                    }
                }
            }
            op::SCHEMA => {
                if let Record::Schema { header, .. } = parse(path, opcode, data)? {
                    let ours = header.name == SCHEMA_NAME && header.encoding == "protobuf";
                    self.schemas.insert(header.id, ours);
                }
            }
            op::CHANNEL => {
                if let Record::Channel(c) = parse(path, opcode, data)? {
                    let ours = self.schemas.get(&c.schema_id).copied().unwrap_or(false)
                        && c.message_encoding == "protobuf";
                    self.has_schema |= ours;
                    self.our_channels.insert(c.id, ours);
                }
            }
            op::MESSAGE => {
                if let Record::Message { header, data } = parse(path, opcode, data)?
                    && self.our_channels.get(&header.channel_id).copied() == Some(true)
                {
                    self.message(path, &data)?;
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn message(&mut self, path: &str, data: &[u8]) -> DatasetResult<()> {
        if self.checked_meta.is_none() {
            return Err(DatasetError::foreign(
                path,
                format!(
                    "transitions appear before the `{}` metadata record (not written by uav-env)",
                    metadata::META_DATASET
                ),
            ));
        }
        let c = &mut self.chunk;
        c.clear();
        c.merge(data).map_err(|e| {
            DatasetError::corrupted(path, format!("transition message does not decode: {e}"))
        })?;
        let split = Split::try_from(c.split).unwrap_or(Split::Unspecified);
        let slot = match split {
            Split::Support => &mut self.support,
            Split::Query => &mut self.query,
            Split::Unspecified => {
                return Err(DatasetError::invalid(
                    path,
                    format!(
                        "transition message with split {} (allowed: 1 support, 2 query)",
                        c.split
                    ),
                ));
            }
        };
        let (rows, a, od) = (c.rows as usize, c.agents as usize, c.obs_dim as usize);
        let sd = c.state_dim as usize;
        let t =
            slot.get_or_insert_with(|| Transitions::with_capacity(a, od, 4096).with_state_dim(sd));
        let shape_err = |what: &str| {
            DatasetError::invalid(
                path,
                format!("{} message at row {}: {what}", split.name(), c.first_row),
            )
        };
        if a != t.agents || od != t.obs_dim || sd != t.state_dim {
            return Err(shape_err(&format!(
                "{a} agents × obs_dim {od} (state_dim {sd}), earlier messages had {} × {} ({})",
                t.agents, t.obs_dim, t.state_dim
            )));
        }
        if c.first_row != t.len() as u64 {
            return Err(shape_err(&format!(
                "rows out of order: expected first_row {}",
                t.len()
            )));
        }
        // The UAV step info: in every message of a split, or in none (generic data).
        let with_info = if t.is_empty() {
            !c.power_w.is_empty()
        } else {
            t.has_step_info()
        };
        let info = if with_info { rows * a } else { 0 };
        let lens = [
            ("obs", c.obs.len(), rows * a * od),
            ("next_obs", c.next_obs.len(), rows * a * od),
            ("actions", c.actions.len(), rows * a),
            ("reward", c.reward.len(), rows),
            ("done", c.done.len(), rows),
            ("power_w", c.power_w.len(), info),
            ("in_risk", c.in_risk.len(), info),
            ("penalty", c.penalty.len(), info),
            ("served", c.served.len(), info),
            ("state", c.state.len(), rows * sd),
            ("next_state", c.next_state.len(), rows * sd),
        ];
        for (name, got, want) in lens {
            if got != want {
                return Err(shape_err(&format!(
                    "column `{name}` has {got} values, expected {want}"
                )));
            }
        }
        t.obs.extend_from_slice(&c.obs);
        t.next_obs.extend_from_slice(&c.next_obs);
        t.actions.extend_from_slice(&c.actions);
        t.reward.extend_from_slice(&c.reward);
        t.done.extend(c.done.iter().map(|&b| b as u8));
        t.power_w.extend_from_slice(&c.power_w);
        t.in_risk.extend(c.in_risk.iter().map(|&b| b as u8));
        t.penalty.extend(c.penalty.iter().map(|&b| b as u8));
        t.served.extend_from_slice(&c.served);
        t.state.extend_from_slice(&c.state);
        t.next_state.extend_from_slice(&c.next_state);
        Ok(())
    }
}

/// Parses the metadata and checks the version (for [`Dataset::read_meta`]).
fn parse_meta(
    path: &str,
    records: &BTreeMap<String, BTreeMap<String, String>>,
) -> DatasetResult<(DatasetMeta, Counts)> {
    if !records.contains_key(metadata::META_DATASET) {
        return Err(DatasetError::foreign(
            path,
            format!("no `{}` metadata record", metadata::META_DATASET),
        ));
    }
    check_version(path, records)?;
    metadata::from_records(path, records)
}

fn check_version(
    path: &str,
    records: &BTreeMap<String, BTreeMap<String, String>>,
) -> DatasetResult<()> {
    match metadata::format_version(records) {
        None => Err(DatasetError::foreign(
            path,
            format!(
                "metadata record `{}` does not say format = mcqr-dataset with a format_version",
                metadata::META_DATASET
            ),
        )),
        Some(v) if v == FORMAT_VERSION.to_string() => Ok(()),
        Some(v) => Err(DatasetError::Version {
            path: path.to_string(),
            found: v.to_string(),
            supported: FORMAT_VERSION,
            crate_version: super::CRATE_VERSION,
        }),
    }
}

/// Number of positions where `a` and `b` differ (same length).
fn differing(a: &[u8], b: &[u8]) -> usize {
    a.iter().zip(b).filter(|(x, y)| x != y).count()
}

/// Sorts out non-MCAP, truncated and damaged-magic files before parsing, so that every
/// later parse failure means corruption.
fn check_magic(bytes: &[u8], path: &str) -> DatasetResult<()> {
    let n = MAGIC.len();
    let len = bytes.len() as u64;
    if bytes.len() < n {
        return if MAGIC.starts_with(bytes) {
            Err(DatasetError::Truncated {
                path: path.into(),
                len,
                detail: "shorter than the MCAP magic bytes".into(),
            })
        } else {
            Err(DatasetError::NotMcap { path: path.into() })
        };
    }
    let head = &bytes[..n];
    let tail = &bytes[bytes.len() - n..];
    let head_ok = head == MAGIC;
    let tail_ok = bytes.len() >= 2 * n && tail == MAGIC;
    match (head_ok, tail_ok) {
        (true, true) => Ok(()),
        // One damaged byte in one magic, the other intact: corruption, not another format.
        (false, true) if differing(head, MAGIC) == 1 => Err(DatasetError::corrupted(
            path,
            "damaged MCAP magic bytes at the start",
        )),
        (false, _) => Err(DatasetError::NotMcap { path: path.into() }),
        (true, false) if bytes.len() >= 2 * n && differing(tail, MAGIC) == 1 => Err(
            DatasetError::corrupted(path, "damaged MCAP magic bytes at the end"),
        ),
        (true, false) => Err(DatasetError::Truncated {
            path: path.into(),
            len,
            detail: "the file does not end with the MCAP footer and magic bytes (interrupted write or incomplete copy?)".into(),
        }),
    }
}

fn parse<'a>(path: &str, opcode: u8, data: &'a [u8]) -> DatasetResult<Record<'a>> {
    mcap::parse_record(opcode, data).map_err(|e| {
        DatasetError::corrupted(path, format!("record 0x{opcode:02x} does not parse: {e}"))
    })
}

/// Runs the sans-I/O reader over `bytes`, handing every record to `f`.
fn scan(
    bytes: &[u8],
    path: &str,
    opts: LinearReaderOptions,
    mut f: impl FnMut(u8, &[u8]) -> DatasetResult<()>,
) -> DatasetResult<()> {
    let mut reader = LinearReader::new_with_options(opts);
    let mut pos = 0usize;
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| DatasetError::corrupted(path, e.to_string()))? {
            LinearReadEvent::ReadRequest(need) => {
                // Feed generously: the hint is a minimum.
                let k = need.max(1 << 16).min(bytes.len() - pos);
                reader.insert(k).copy_from_slice(&bytes[pos..pos + k]);
                reader.notify_read(k);
                pos += k;
            }
            LinearReadEvent::Record { opcode, data } => f(opcode, data)?,
        }
    }
    Ok(())
}

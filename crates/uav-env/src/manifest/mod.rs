//! The collection manifest `DIR/tasks.json`: what a collection holds (settings, every
//! task and its dataset file with the file's SHA-256 and size), written last, atomically,
//! with `complete: true`, so that its presence means a finished collection and every
//! reader can check it is reading the files that were collected.
//!
//! # Layout (format `mcqr-tasks`, version 2)
//!
//! ```text
//! DIR/tasks.json          the Manifest (this module), written last
//! DIR/train/train-NNN.mcap  one dataset per train task (design §3)
//! DIR/test/test-NNN.mcap    one dataset per test task
//! ```
//!
//! Version 2 adds, per entry, `sha256` (lower-case hex) and `bytes`, and at the top level
//! `collection_penalty` (when the data's rewards were computed under another penalty than
//! the config's, design §3) and `complete` (last key). Version 1 manifests (no checksums)
//! are refused with a message saying so.
//!
//! Readers go through [`Manifest::read`] and [`Manifest::verify`] (or the loaders
//! [`Manifest::load_train`] / [`Manifest::load_test`], which verify what they load): a
//! file changed, swapped, truncated or replaced since the collection is an error naming
//! the file and what differs.

mod entries;
mod files;
mod test_tasks;

pub use entries::{Manifest, ManifestEntry, TestTask};
pub use files::{
    MANIFEST_FILE, MANIFEST_FORMAT, MANIFEST_VERSION, MAX_HASHED_BYTES, MAX_MANIFEST_BYTES,
    sha256_hex,
};
pub(crate) use files::{check_header, checked_file, load_train_entries};
pub use test_tasks::TestTasks;

#[cfg(test)]
mod tests;

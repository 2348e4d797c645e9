//! The test split of a collection, read at once or one task at a time.

use std::path::{Path, PathBuf};

use super::entries::{Manifest, ManifestEntry, TestTask};
use super::files::manifest_err;
use crate::error::{Error, Result};

impl Manifest {
    /// The manifest of `dir` and its first `max_tasks` test tasks (all if `None`) with
    /// their fine-tune data (support then query, the first `max_rows` rows if given),
    /// verified. `max_tasks` must be in 1..=test tasks and `max_rows` in
    /// 1..=support + query: out of range is an error naming the range.
    pub fn load_test(
        dir: &Path,
        max_tasks: Option<usize>,
        max_rows: Option<usize>,
    ) -> Result<(Manifest, Vec<TestTask>)> {
        let t = TestTasks::open(dir, max_tasks, max_rows)?;
        let tasks = (0..t.len())
            .map(|k| t.load(k))
            .collect::<Result<Vec<_>>>()?;
        Ok((t.manifest, tasks))
    }
}

/// The first test tasks of a collection, read one at a time ([`TestTasks::load`]), so
/// that what an evaluation of many tasks holds in memory is the task at hand, not all of
/// them. [`Manifest::load_test`] is the same tasks loaded at once.
#[derive(Debug, Clone)]
pub struct TestTasks {
    dir: PathBuf,
    manifest: Manifest,
    count: usize,
    max_rows: Option<usize>,
}

impl TestTasks {
    /// The test split of the collection in `dir`: its manifest read and the limits
    /// checked as by [`Manifest::load_test`] (`max_tasks` in 1..=test tasks, `max_rows` in
    /// 1..=support + query); no dataset is read yet (see [`TestTasks::verify`]).
    pub fn open(dir: &Path, max_tasks: Option<usize>, max_rows: Option<usize>) -> Result<Self> {
        let m = Manifest::read(dir)?;
        if m.test.is_empty() {
            return Err(manifest_err(
                &Manifest::path(dir),
                "the collection has no test tasks",
            ));
        }
        let count = m.test_count(max_tasks)?;
        let total = m.sizes.total();
        if let Some(r) = max_rows
            && !(1..=total).contains(&r)
        {
            return Err(Error::config(
                "max_rows",
                r,
                format!(
                    "must be in 1..={total} (support {} + query {} rows per task)",
                    m.sizes.support, m.sizes.query
                ),
            ));
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest: m,
            count,
            max_rows,
        })
    }

    /// Checks every file of the tasks against the manifest ([`Manifest::verify_entry`]:
    /// size, SHA-256, metadata) without keeping their data: a damaged file is found before
    /// hours of work, not when its turn comes.
    pub fn verify(&self) -> Result<()> {
        self.entries()
            .iter()
            .try_for_each(|e| self.manifest.verify_entry(&self.dir, e))
    }

    fn entries(&self) -> &[ManifestEntry] {
        &self.manifest.test[..self.count]
    }

    /// The collection's manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// How many tasks.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether there are none (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The name of task `k` (`test-003`).
    pub fn name(&self, k: usize) -> &str {
        &self.entries()[k].name
    }

    /// Task `k` with its fine-tune data (support then query, the first `max_rows` rows if
    /// limited), read and verified now.
    pub fn load(&self, k: usize) -> Result<TestTask> {
        let e = &self.entries()[k];
        let ds = self.manifest.load_entry(&self.dir, e)?;
        let mut data = ds.support;
        data.extend_from(&ds.query)?;
        if let Some(r) = self.max_rows {
            data = data.slice(0..r);
        }
        Ok(TestTask {
            name: e.name.clone(),
            task: e.task.clone(),
            data,
        })
    }
}

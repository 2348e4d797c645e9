//! `mcqr-cli collect`: offline datasets for a set of train and test tasks.
//!
//! Writes `OUT/train/train-NNN.mcap`, `OUT/test/test-NNN.mcap` (one self-describing MCAP
//! file per task, design §3) and, last, `OUT/tasks.json`: the manifest with the resolved
//! settings, every task and its file, so a collection can be repeated (`--tasks-file
//! OUT/tasks.json`) and a missing manifest means an incomplete collection.

mod job;
mod memory;
mod plan_text;
mod run;
mod settings;

pub use job::{Collection, ManifestJob, TaskJob};
pub use memory::{check_memory, memory_estimate, memory_limit};
pub use plan_text::plan_text;
pub use run::{CollectSummary, Existing, collect, collect_task, finish_manifest, finished_file};
pub use settings::{
    CollectPlan, CollectSettings, DataWindow, MAX_TASKS, TaskEntry, TaskSource,
    existing_collection, plan,
};

#[cfg(test)]
mod window_tests {
    use uav_env::{Behaviour, EnvConfig};

    use super::settings::{CollectSettings, DataWindow, dqn_settings};

    /// The authors' window keeps 22,000–28,000 of 30,000 rows; the final one the last 6,000.
    #[test]
    fn windows_keep_the_authors_or_the_last_rows() {
        let config = EnvConfig::paper();
        let mut s = CollectSettings::new(Behaviour::Dqn {
            settings: serde_json::Value::Null,
        });
        let cfg = dqn_settings(&s, &config, s.sizes).unwrap();
        assert_eq!((cfg.support, cfg.query), (22_000..25_000, 25_000..28_000));
        s.window = DataWindow::Final;
        let cfg = dqn_settings(&s, &config, s.sizes).unwrap();
        assert_eq!((cfg.support, cfg.query), (24_000..27_000, 27_000..30_000));
        // An explicit start wins over the window.
        s.dqn_keep_from = Some(100);
        let cfg = dqn_settings(&s, &config, s.sizes).unwrap();
        assert_eq!(cfg.support.start, 100);
        assert_eq!("final".parse::<DataWindow>(), Ok(DataWindow::Final));
        assert!(
            "last"
                .parse::<DataWindow>()
                .unwrap_err()
                .contains("authors, final")
        );
    }
}

//! The CLI's [`Progress`]: indicatif bars, stage lines printed above them.

use std::ops::ControlFlow;
use std::sync::atomic::{AtomicUsize, Ordering};

use cqr_learn::maml::{EpochMetrics, RunHooks};

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use mcqr_exp::hooks::{Bar, Progress};

/// A progress bar with elapsed time and ETA.
pub fn progress_bar(len: u64, prefix: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix:<24} [{bar:30}] {pos}/{len} {elapsed_precise} (eta {eta}) {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_prefix(prefix.to_string());
    bar
}

/// Bars on the terminal (hidden when stderr is not one), and an overall bar over stages.
pub struct Bars {
    bars: MultiProgress,
    overall: ProgressBar,
    /// Stages that ran.
    pub ran: AtomicUsize,
    /// Stages reused.
    pub reused: AtomicUsize,
}

impl Bars {
    /// An overall bar labelled `label` (its length is set by [`Progress::stages`]).
    pub fn new(label: &str) -> Self {
        let bars = MultiProgress::new();
        let overall = bars.add(progress_bar(0, label));
        Self {
            bars,
            overall,
            ran: AtomicUsize::new(0),
            reused: AtomicUsize::new(0),
        }
    }

    /// Removes the bars.
    pub fn finish(&self) {
        self.overall.finish_and_clear();
    }
}

struct CliBar(ProgressBar);

impl Bar for CliBar {
    fn inc(&self, n: u64) {
        self.0.inc(n);
    }
    fn finish(&self) {
        self.0.finish_and_clear();
    }
}

impl Progress for Bars {
    fn line(&self, text: &str) {
        // Printed through the bars so they are not torn; to stdout when they are hidden.
        if self.bars.is_hidden() {
            // a narration line: a closed stdout must not stop the run
            let _ = crate::out::write_stdout(format_args!("{text}\n"));
        } else {
            let _ = self.bars.println(text);
        }
    }
    fn bar(&self, len: u64, label: &str) -> Box<dyn Bar + '_> {
        Box::new(CliBar(self.bars.add(progress_bar(len, label))))
    }
    fn stage_done(&self, what: &str, reused: bool, seconds: f64) {
        if reused {
            self.reused.fetch_add(1, Ordering::Relaxed);
        } else {
            self.ran.fetch_add(1, Ordering::Relaxed);
        }
        self.overall.inc(1);
        self.line(&format!(
            "[{}/{}] {what}: {}",
            self.overall.position(),
            self.overall.length().unwrap_or(0),
            if reused {
                "reused".to_string()
            } else {
                format!("{seconds:.1} s")
            }
        ));
    }
    fn stages(&self, total: usize) {
        self.overall
            .set_length(self.overall.length().unwrap_or(0) + total as u64);
    }
}

/// A bar over a training run's epochs, showing the latest support and query losses.
pub struct ProgressHooks {
    bar: Option<ProgressBar>,
    label: &'static str,
}

impl ProgressHooks {
    /// A bar labelled `label` (none when `quiet`).
    pub fn new(quiet: bool, label: &'static str) -> Self {
        let bar = (!quiet).then(ProgressBar::hidden);
        Self { bar, label }
    }
}

impl RunHooks for ProgressHooks {
    fn on_start(&mut self, done: usize, total: usize) {
        if let Some(bar) = &mut self.bar {
            *bar = progress_bar(total as u64, self.label);
            bar.set_position(done as u64);
        }
    }

    fn on_epoch(&mut self, m: &EpochMetrics) -> ControlFlow<()> {
        if let Some(bar) = &self.bar {
            bar.set_position(m.epoch as u64);
            let (support, query) = (m.support.total, m.query.total);
            bar.set_message(format!("support {support:.4}  query {query:.4}"));
        }
        ControlFlow::Continue(())
    }
}

impl Drop for ProgressHooks {
    fn drop(&mut self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

//! The worker pools of the experiment: [`parallel_try_map`] over independent items, and
//! [`parallel_dag`] over the jobs of a plan.
//!
//! Items are handed out in order to `jobs` scoped threads (work stealing through one atomic
//! counter), each result lands in its item's slot, so the output is in input order and does
//! not depend on the thread count. The first error stops the hand-out and is returned.
//! [`parallel_dag`] hands out a node once its dependencies are done; what each node
//! computes must not depend on the order (the plan's jobs read only their inputs).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};

use anyhow::Result;

/// Number of cores (the default of every `jobs` setting).
pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The most worker threads the `jobs` setting takes.
pub const MAX_THREADS: usize = 1024;

/// `jobs` worker threads: the one meaning of the `jobs` setting, in every command. Refused,
/// naming the setting, outside 1..=[`MAX_THREADS`].
pub fn checked_threads(jobs: usize) -> anyhow::Result<usize> {
    if (1..=MAX_THREADS).contains(&jobs) {
        Ok(jobs)
    } else {
        Err(crate::refusal!(
            crate::setting::Setting::Jobs,
            format!(" {jobs}: must be in 1..={MAX_THREADS}")
        )
        .into())
    }
}

/// `work` on `workers` scoped threads (on this thread for one), until each returns.
fn run_workers(workers: usize, work: impl Fn() + Sync) {
    if workers <= 1 {
        work();
    } else {
        std::thread::scope(|s| {
            for _ in 0..workers {
                s.spawn(&work);
            }
        });
    }
}

/// `f` over `items` on up to `jobs` threads; results in input order. On error, the first
/// error (in time) is returned and no new item is started.
pub fn parallel_try_map<T, R, F>(items: &[T], jobs: usize, f: F) -> Result<Vec<R>>
where
    T: Sync,
    R: Send,
    F: Fn(usize, &T) -> Result<R> + Sync,
{
    let slots: Vec<Mutex<Option<R>>> = items.iter().map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    let workers = jobs.max(1).min(items.len());
    let work = || {
        while !failed.load(Ordering::Relaxed) {
            let k = next.fetch_add(1, Ordering::Relaxed);
            let Some(item) = items.get(k) else { break };
            match f(k, item) {
                Ok(r) => *slots[k].lock().unwrap_or_else(|p| p.into_inner()) = Some(r),
                Err(e) => {
                    failed.store(true, Ordering::Relaxed);
                    first_error
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .get_or_insert(e);
                    break;
                }
            }
        }
    };
    run_workers(workers, work);
    if let Some(e) = first_error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    Ok(slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .unwrap_or_else(|p| p.into_inner())
                .expect("every item ran: no error was recorded")
        })
        .collect())
}

/// `f` over the nodes of a dependency graph on up to `jobs` threads: node i starts once
/// every node of `deps[i]` is done; among ready nodes the one of highest `priority` first
/// (ties: the lower index). On error, the first error (in time) is returned and no new
/// node is started; a graph whose remaining nodes wait on each other is an error.
pub fn parallel_dag<F>(deps: &[Vec<usize>], priority: &[f64], jobs: usize, f: F) -> Result<()>
where
    F: Fn(usize) -> Result<()> + Sync,
{
    struct State {
        ready: Vec<usize>,
        missing: Vec<usize>,
        done: usize,
        running: usize,
        error: Option<anyhow::Error>,
    }
    let n = deps.len();
    let mut dependents = vec![Vec::new(); n];
    for (i, d) in deps.iter().enumerate() {
        for &k in d {
            dependents[k].push(i);
        }
    }
    let missing: Vec<usize> = deps.iter().map(Vec::len).collect();
    let state = Mutex::new(State {
        ready: (0..n).filter(|&i| missing[i] == 0).collect(),
        missing,
        done: 0,
        running: 0,
        error: None,
    });
    let wake = Condvar::new();
    let lock = || state.lock().unwrap_or_else(|p| p.into_inner());
    let work = || {
        loop {
            let i = {
                let mut s = lock();
                loop {
                    if s.error.is_some() || s.done == n {
                        return;
                    }
                    if !s.ready.is_empty() {
                        break;
                    }
                    if s.running == 0 {
                        s.error = Some(anyhow::anyhow!(
                            "{} job(s) wait on each other: the dependency graph has a cycle",
                            n - s.done
                        ));
                        wake.notify_all();
                        return;
                    }
                    s = wake.wait(s).unwrap_or_else(|p| p.into_inner());
                }
                let (pos, _) = s
                    .ready
                    .iter()
                    .enumerate()
                    .max_by(|(_, a), (_, b)| priority[**a].total_cmp(&priority[**b]).then(b.cmp(a)))
                    .expect("a ready node");
                let i = s.ready.swap_remove(pos);
                s.running += 1;
                i
            };
            let r = f(i);
            let mut s = lock();
            s.running -= 1;
            match r {
                Ok(()) => {
                    s.done += 1;
                    for &k in &dependents[i] {
                        s.missing[k] -= 1;
                        if s.missing[k] == 0 {
                            s.ready.push(k);
                        }
                    }
                }
                Err(e) => {
                    s.error.get_or_insert(e);
                }
            }
            wake.notify_all();
        }
    };
    let workers = jobs.max(1).min(n.max(1));
    run_workers(workers, work);
    match state.into_inner().unwrap_or_else(|p| p.into_inner()).error {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jobs_are_threads_in_one_to_max_and_refused_naming_the_setting_outside() {
        for ok in [1, 2, MAX_THREADS] {
            assert_eq!(checked_threads(ok).unwrap(), ok);
        }
        for bad in [0, MAX_THREADS + 1, usize::MAX] {
            let e = checked_threads(bad).unwrap_err();
            assert!(e.downcast_ref::<crate::setting::SettingError>().is_some());
            assert_eq!(e.to_string(), format!("`jobs` {bad}: must be in 1..=1024"));
        }
    }

    #[test]
    fn order_and_results_do_not_depend_on_jobs() {
        let items: Vec<u64> = (0..37).collect();
        let one = parallel_try_map(&items, 1, |k, &x| Ok((k as u64) * 1000 + x * x)).unwrap();
        for jobs in [2, 3, 8, 100] {
            let many =
                parallel_try_map(&items, jobs, |k, &x| Ok((k as u64) * 1000 + x * x)).unwrap();
            assert_eq!(one, many);
        }
        assert!(
            parallel_try_map(&[] as &[u8], 4, |_, _| Ok(1))
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn first_error_is_returned() {
        let items: Vec<u32> = (0..10).collect();
        let e = parallel_try_map(&items, 2, |_, &x| {
            if x == 3 {
                anyhow::bail!("item 3 failed")
            }
            Ok(x)
        })
        .unwrap_err();
        assert_eq!(e.to_string(), "item 3 failed");
    }

    #[test]
    fn dag_runs_each_node_once_after_its_dependencies_highest_priority_first() {
        // 0 → 2, 1 → 2, 2 → 3; 4 alone with the highest priority.
        let deps = vec![vec![], vec![], vec![0, 1], vec![2], vec![]];
        let priority = [1.0, 2.0, 0.5, 0.1, 9.0];
        for jobs in [1, 2, 4] {
            let order = Mutex::new(Vec::new());
            parallel_dag(&deps, &priority, jobs, |i| {
                order.lock().unwrap().push(i);
                Ok(())
            })
            .unwrap();
            let order = order.into_inner().unwrap();
            let pos = |i: usize| order.iter().position(|&k| k == i).unwrap();
            assert_eq!(order.len(), 5, "{order:?}");
            assert!(
                pos(0) < pos(2) && pos(1) < pos(2) && pos(2) < pos(3),
                "{order:?}"
            );
            if jobs == 1 {
                assert_eq!(order, [4, 1, 0, 2, 3]);
            }
        }
    }

    #[test]
    fn dag_stops_at_the_first_error_and_refuses_cycles() {
        let deps = vec![vec![], vec![0], vec![1]];
        let ran = Mutex::new(Vec::new());
        let e = parallel_dag(&deps, &[0.0; 3], 2, |i| {
            ran.lock().unwrap().push(i);
            if i == 1 {
                anyhow::bail!("node 1 failed")
            }
            Ok(())
        })
        .unwrap_err();
        assert_eq!(e.to_string(), "node 1 failed");
        assert_eq!(ran.into_inner().unwrap(), [0, 1]);
        let e = parallel_dag(&[vec![1], vec![0]], &[0.0; 2], 2, |_| Ok(())).unwrap_err();
        assert!(e.to_string().contains("cycle"), "{e}");
    }
}

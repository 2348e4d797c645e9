//! The one worker pool of the experiment: [`parallel_try_map`].
//!
//! Items are handed out in order to `jobs` scoped threads (work stealing through one atomic
//! counter), each result lands in its item's slot, so the output is in input order and does
//! not depend on the thread count. The first error stops the hand-out and is returned.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::Result;

/// Number of cores (the default of every `jobs` setting).
pub fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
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
    if workers <= 1 {
        work();
    } else {
        std::thread::scope(|s| {
            for _ in 0..workers {
                s.spawn(work);
            }
        });
    }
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

#[cfg(test)]
mod tests {
    use super::*;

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
}

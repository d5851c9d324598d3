//! Running indexed work on a pool of worker threads sized explicitly (never from the
//! environment), each worker keeping its own state (an `Env`, say) between items.

use rayon::prelude::*;

/// The most worker threads per core a caller may ask for.
pub const MAX_THREADS_PER_CORE: usize = 4;

/// The cores this process may use (at least 1).
pub fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// How many workers to run for `requested` threads (0: one per core) and `work` items.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Threads {
    /// Workers to start: at least 1, at most the work and [`MAX_THREADS_PER_CORE`] per core.
    pub count: usize,
    /// What was asked, when it was lowered to `count` (for a message).
    pub clamped_from: Option<usize>,
    /// The cores it was resolved for.
    pub cores: usize,
    /// The items of work it was resolved for.
    pub work: usize,
}

impl Threads {
    /// Resolves `requested` for `work` items on this machine.
    pub fn resolve(requested: usize, work: usize) -> Threads {
        Self::resolve_on(requested, work, available_cores())
    }

    /// [`Threads::resolve`] on a machine of `cores` cores.
    pub fn resolve_on(requested: usize, work: usize, cores: usize) -> Threads {
        let cores = cores.max(1);
        let wanted = if requested == 0 { cores } else { requested };
        let limit = (MAX_THREADS_PER_CORE * cores).min(work.max(1));
        let count = wanted.min(limit).max(1);
        Threads {
            count,
            clamped_from: (requested > count).then_some(requested),
            cores,
            work,
        }
    }

    /// The note to print when `--threads` was lowered (`None`: it was not).
    pub fn lowered_note(&self) -> Option<String> {
        self.clamped_from.map(|asked| {
            format!(
                "note: --threads {asked} lowered to {} ({} cores, {} items of work)",
                self.count, self.cores, self.work
            )
        })
    }
}

/// A worker pool could not be started.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot start {threads} worker threads: {reason}")]
pub struct PoolError {
    /// Threads asked for.
    pub threads: usize,
    /// What the system said.
    pub reason: String,
}

/// `f(state, i)` for every `i < n` on `threads` workers (resolved by [`Threads::resolve`]),
/// each worker's `state` made by `init` when it first needs one; results in index order,
/// or the first error by index.
pub fn map_indexed<S, R, E, I, F>(threads: usize, n: usize, init: I, f: F) -> Result<Vec<R>, E>
where
    R: Send,
    E: Send + From<PoolError>,
    I: Fn() -> S + Sync,
    F: Fn(&mut S, usize) -> Result<R, E> + Sync,
{
    let count = Threads::resolve(threads, n).count;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(count)
        .build()
        .map_err(|e| PoolError {
            threads: count,
            reason: e.to_string(),
        })?;
    pool.install(|| (0..n).into_par_iter().map_init(&init, &f).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thread_counts_are_resolved_and_clamped() {
        assert_eq!(Threads::resolve_on(0, 100, 2).count, 2);
        assert_eq!(Threads::resolve_on(3, 100, 2).count, 3);
        let huge = Threads::resolve_on(99_999, 100, 2);
        assert_eq!(huge.count, 8);
        assert_eq!(huge.clamped_from, Some(99_999));
        let little_work = Threads::resolve_on(6, 2, 8);
        assert_eq!((little_work.count, little_work.clamped_from), (2, Some(6)));
        assert_eq!(
            little_work.lowered_note().as_deref(),
            Some("note: --threads 6 lowered to 2 (8 cores, 2 items of work)")
        );
        assert_eq!(Threads::resolve_on(0, 0, 2).count, 1);
    }

    #[test]
    fn results_come_back_in_index_order_on_every_thread_count() {
        for threads in [1, 2, 5] {
            let out: Result<Vec<usize>, PoolError> = map_indexed(
                threads,
                50,
                || 0usize,
                |calls, i| {
                    *calls += 1;
                    Ok(i * i)
                },
            );
            assert_eq!(out.unwrap(), (0..50).map(|i| i * i).collect::<Vec<_>>());
        }
    }

    #[test]
    fn workers_really_run_in_parallel() {
        if available_cores() < 2 {
            eprintln!("skipped: one core");
            return;
        }
        assert!(tests_support::both_items_run_at_once());
    }
}

/// Checks for tests (here and in other crates) that workers really run at once.
#[doc(hidden)]
pub mod tests_support {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::{Duration, Instant};

    /// Runs two items on a default pool, each waiting up to 10 s for the other to start;
    /// true when both saw the other (they ran at the same time).
    pub fn both_items_run_at_once() -> bool {
        let started = AtomicUsize::new(0);
        let seen: Result<Vec<bool>, super::PoolError> = super::map_indexed(
            0,
            2,
            || (),
            |_, _| {
                started.fetch_add(1, Ordering::SeqCst);
                let t = Instant::now();
                while started.load(Ordering::SeqCst) < 2 && t.elapsed() < Duration::from_secs(10) {
                    std::hint::spin_loop();
                }
                Ok(started.load(Ordering::SeqCst) == 2)
            },
        );
        seen.is_ok_and(|v| v.iter().all(|b| *b))
    }
}

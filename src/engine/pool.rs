//! Where the step loop runs: on a worker thread of a rayon pool.
//!
//! A step makes about ten parallel passes (predictor, beams, contacts, gather, corrector, …).
//! Called from a thread outside the pool, each pass is handed to the pool while the caller sleeps
//! until it is done: two context switches per pass, which cost 15–27 % of a one-thread step and
//! 5–11 % of a two-thread one on the default specimen (docs/performance.md). Called
//! from a worker, a pass runs in place and the other workers steal from it.

/// Runs `f` on a worker of a rayon pool with as many threads as the current pool (the global
/// one, as `--threads` sets it): in place if the calling thread is a worker already (a sweep's
/// job), else on a pool of its own. The pool is private, so nothing else that uses rayon's global
/// pool (a dependency's threads) can wait on a worker that the step loop holds. Should no pool
/// be available, `f` runs here, as before, only slower.
pub fn on_worker<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        return f();
    }
    match rayon::ThreadPoolBuilder::new()
        .num_threads(rayon::current_num_threads())
        .thread_name(|i| format!("sonofrag-engine-{i}"))
        .build()
    {
        Ok(pool) => pool.install(f),
        Err(_) => f(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `f` runs on a worker of a pool of the caller's pool size, and nested calls run in place.
    #[test]
    fn runs_on_a_worker_of_the_same_size() {
        let outside = rayon::current_num_threads();
        assert!(rayon::current_thread_index().is_none());
        let (inside, index, nested) = on_worker(|| {
            let here = std::thread::current().id();
            (
                rayon::current_num_threads(),
                rayon::current_thread_index(),
                on_worker(|| std::thread::current().id() == here),
            )
        });
        assert_eq!(inside, outside);
        assert!(index.is_some());
        assert!(nested, "a nested call ran on another thread");
    }
}

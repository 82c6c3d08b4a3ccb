//! Where the network's CPU work should run: on a worker of rayon's pool.

/// Run `job` on a worker of the current rayon pool (the global one outside any pool), the pool
/// candle's CPU ops and gemm split their work over, and return its result. Already on a
/// worker, `job` just runs.
///
/// Called from a thread outside the pool, every parallel op (each of the thousands of small
/// ones per decoded vertex, each of a training step's) injects its job into the pool, wakes a
/// worker and blocks the caller on a latch: two context switches per op, even with one thread.
/// `perf` of `dagmap eval` put about a quarter of its samples in the kernel's futex wake and
/// wait paths. From a worker the caller runs its own share and only wakes an idle worker to
/// steal the rest. Measured (docs/benchmarks.md): `dagmap eval` on two crops 14.1 -> 9.0 s,
/// a `configs/cpu.toml` training step 0.27 -> 0.22 s, with the same results.
pub fn in_rayon_pool<T: Send>(job: impl FnOnce() -> T + Send) -> T {
    if rayon::current_thread_index().is_some() {
        return job();
    }
    rayon::scope(|_| job())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_job_runs_on_a_worker_and_returns() {
        assert_eq!(rayon::current_thread_index(), None);
        let (on_worker, v) = in_rayon_pool(|| (rayon::current_thread_index().is_some(), 7));
        assert!(on_worker);
        assert_eq!(v, 7);
        // Nested: runs in place, on the same worker.
        let (outer, inner) = in_rayon_pool(|| {
            let outer = rayon::current_thread_index();
            (outer, in_rayon_pool(rayon::current_thread_index))
        });
        assert!(outer.is_some());
        assert_eq!(outer, inner);
    }
}

//! Process-level settings that make small-tensor training several times faster on CPU.

/// Stops glibc's allocator from returning freed memory to the OS after every tensor.
///
/// candle allocates a fresh buffer per op; with glibc's defaults, buffers above the dynamic
/// mmap threshold are mapped and unmapped each time, and page faults then take about a third of
/// a training step (measured with `perf` on the bench). Raising the mmap threshold to 32 MiB
/// (glibc's maximum) and the trim threshold to 1 GiB keeps that memory in the heap (large
/// fine-tuning batches free a few hundred MB per step, which a lower trim threshold would hand
/// back to the OS every time). Call once at program start; it is
/// a no-op on other platforms. Returns true if the settings were applied.
pub fn tune_allocator() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        const M_TRIM_THRESHOLD: i32 = -1;
        const M_MMAP_THRESHOLD: i32 = -3;
        const MMAP: i32 = 32 * 1024 * 1024;
        const TRIM: i32 = 1024 * 1024 * 1024;
        // SAFETY: mallopt only changes allocator tunables; it is safe to call at any time.
        unsafe { mallopt(M_MMAP_THRESHOLD, MMAP) == 1 && mallopt(M_TRIM_THRESHOLD, TRIM) == 1 }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

/// The number of threads candle's CPU matmuls will use (candle reads `RAYON_NUM_THREADS` on
/// every matmul, else uses every core).
///
/// On the project's 2 shared cores, one thread is 2-8x faster for these small networks (measured:
/// the sinusoid MAML step went from 40 ms to 5 ms); binaries should set `RAYON_NUM_THREADS=1` in
/// their environment, or call [`set_single_threaded`] before starting any thread.
pub fn matmul_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        })
}

/// Sets `RAYON_NUM_THREADS=1` unless the user set it. Only call this from `main` before any other
/// thread exists (changing the environment races with threads reading it).
///
/// rayon's global pool reads the same variable, so when this sets it, it also sizes the global
/// pool to every core: the parallel parts of training and learning (segmentation, the
/// MAML meta-batch, the per-action fine-tunings) keep the cores while candle's matmuls run on
/// one thread each. A `RAYON_NUM_THREADS` the user set is left to rule both.
pub fn set_single_threaded() {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // Edition 2021: set_var is safe; the caller guarantees no other thread is running.
        std::env::set_var("RAYON_NUM_THREADS", "1");
        // An explicit size does not read the variable. Fails only if the global pool already
        // exists, which then keeps its size.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(worker_threads(0))
            .build_global();
    }
}

/// The worker threads a `--jobs N` option means: `N`, or every core for 0.
///
/// Binaries that call [`set_single_threaded`] must size their own pools with this: rayon's
/// `num_threads(0)` reads the same `RAYON_NUM_THREADS=1` and would run the whole pool on one
/// core (a default `planguard reproduce` did, before this).
pub fn worker_threads(jobs: usize) -> usize {
    if jobs > 0 {
        return jobs;
    }
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regression_jobs_zero_ran_the_reproduction_on_one_core() {
        // The variable set_single_threaded sets must not shrink "every core".
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert_eq!(worker_threads(0), cores);
        assert_eq!(worker_threads(3), 3);
    }
}

//! What this process has used, for timings that say how much of the machine a stage used.

/// User + system CPU seconds this process has used so far, over all its threads, at the
/// resolution of the OS's process CPU clock (`clock_gettime(CLOCK_PROCESS_CPUTIME_ID)`, in
/// nanoseconds on Linux); `None` where there is none. The difference across a stage divided by
/// its wall time is the cores it kept busy; `planguard bench` also divides it by repeats of
/// sub-millisecond items.
pub fn cpu_seconds() -> Option<f64> {
    #[cfg(unix)]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes one timespec into the valid, exclusive `ts`.
        let r = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
        (r == 0).then_some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
    }
    #[cfg(not(unix))]
    {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(unix)]
    fn cpu_seconds_grow_with_work() {
        let a = cpu_seconds().expect("unix has a process CPU clock");
        let t0 = std::time::Instant::now();
        let mut x = 0u64;
        while t0.elapsed().as_millis() < 150 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        std::hint::black_box(x);
        let b = cpu_seconds().unwrap();
        assert!(b >= a + 0.05, "{a} -> {b}");
    }
}

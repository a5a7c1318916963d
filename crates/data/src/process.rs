//! What this process has used, for timings that say how much of the machine a stage used.

/// User + system CPU seconds this process has used so far, over all its threads (Linux
/// `/proc/self/stat`, in clock ticks of 1/100 s); `None` elsewhere or if the file cannot be
/// read. The difference across a stage divided by its wall time is the cores it kept busy.
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let after = stat.get(stat.rfind(')')? + 2..)?;
    let f: Vec<&str> = after.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(target_os = "linux")]
    fn cpu_seconds_grow_with_work() {
        let a = cpu_seconds().expect("linux has /proc/self/stat");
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

//! Measures dataset I/O: episodes written per second (with parallel writer threads), bytes on
//! disk per 1000 episodes, read and validate speed. Synthetic episodes shaped like D_M.
//!
//! ```sh
//! cargo bench -p planguard-data --bench io -- [EPISODES] [STEPS] [STATE_DIM] [THREADS]
//! ```

use std::time::Instant;

use planguard_data::*;

fn arg(i: usize, default: usize) -> usize {
    std::env::args()
        .nth(i)
        .and_then(|a| a.parse().ok())
        .unwrap_or(default)
}

fn dir_bytes(p: &std::path::Path) -> u64 {
    let mut total = 0;
    for e in std::fs::read_dir(p).unwrap().flatten() {
        let m = e.metadata().unwrap();
        total += if m.is_dir() {
            dir_bytes(&e.path())
        } else {
            m.len()
        };
    }
    total
}

fn main() -> Result<()> {
    let (episodes, steps, dim, threads) = (arg(1, 200), arg(2, 300), arg(3, 32), arg(4, 2));
    let out = std::env::temp_dir().join(format!("planguard-io-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let info = DatasetInfo::new(
        "fetch",
        10.0,
        (0..dim).map(|k| format!("s{k}")).collect(),
        (0..9).map(|k| format!("c{k}")).collect(),
    );
    let make = |i: u64| {
        let mut b = EpisodeBuilder::for_info(&info);
        // Smooth trajectories with a little sensor noise, like simulated joint and pose readings.
        let mut noise = i as f32 * 0.37 + 0.1;
        for t in 0..steps {
            let state: Vec<f32> = (0..dim)
                .map(|k| {
                    noise = (noise * 1.618 + k as f32 * 0.1).fract();
                    let phase = t as f32 / steps as f32 * (1.0 + k as f32 * 0.3) + i as f32;
                    phase.sin() + 1e-3 * (noise - 0.5)
                })
                .collect();
            let cmd: Vec<f32> = state[..9.min(dim)]
                .iter()
                .chain(std::iter::repeat(&0.0))
                .take(9)
                .copied()
                .collect();
            b.push(&state, &cmd, (4 * t / steps) as i32)
                .expect("widths match");
        }
        b.finish(
            EpisodeMeta {
                episode_index: i,
                seed: i,
                ..Default::default()
            },
            10.0,
        )
    };
    let writer = DatasetWriter::open_or_create(&out, info.clone())?;
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for k in 0..threads as u64 {
            let (w, make) = (&writer, &make);
            s.spawn(move || {
                let mut i = k;
                while i < episodes as u64 {
                    w.write_episode(&make(i)).expect("write");
                    i += threads as u64;
                }
            });
        }
    });
    writer.finish()?;
    let write_s = t0.elapsed().as_secs_f64();
    let bytes = dir_bytes(&out);
    let t1 = Instant::now();
    let ds = Dataset::open(&out)?;
    let mut frames = 0;
    for ep in ds.iter() {
        frames += ep?.len();
    }
    let read_s = t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    let report = validate(&out);
    let validate_s = t2.elapsed().as_secs_f64();
    assert!(report.is_valid(), "{:?}", report.problems);
    println!(
        "{episodes} episodes x {steps} steps, state {dim}, 9 commands, {threads} writer threads"
    );
    println!(
        "write    {:8.1} episodes/s ({:.2} s, incl. synthesis)",
        episodes as f64 / write_s,
        write_s
    );
    println!(
        "read     {:8.1} episodes/s ({frames} frames)",
        episodes as f64 / read_s
    );
    println!("validate {:8.1} episodes/s", episodes as f64 / validate_s);
    println!(
        "size     {:.1} MB per 1000 episodes ({:.1} bytes/frame)",
        bytes as f64 / episodes as f64 * 1000.0 / 1e6,
        bytes as f64 / frames as f64
    );
    std::fs::remove_dir_all(&out).map_err(|e| DataError::InvalidArgument(e.to_string()))?;
    Ok(())
}

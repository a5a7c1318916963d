//! `planguard-fuzz [TARGET|all] [EXECUTIONS] [SEED]`: fuzzes the inputs planguard reads and
//! prints, per target, executions, accepted inputs, panics and wall time; exits 1 if anything
//! panicked (the inputs are saved under `fuzz-crashes/`).

use std::time::Instant;

use planguard_fuzz::{fuzz, TARGETS};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "-h" || a == "--help") {
        println!(
            "Usage: planguard-fuzz [TARGET|all] [EXECUTIONS] [SEED]\n\n\
             Mutates valid inputs and checks that no parser panics.\n\n\
             Examples:\n  cargo run --release -p planguard-fuzz -- all 1000000\n  \
             cargo run --release -p planguard-fuzz -- urdf 20000 7\n\nTargets:"
        );
        for t in TARGETS {
            println!("  {:<17} {}", t.name, t.about);
        }
        return;
    }
    let which = args.get(1).map_or("all", |s| s.as_str());
    let parse = |i: usize, default: u64| -> u64 {
        args.get(i)
            .map_or(Ok(default), |s| s.parse())
            .unwrap_or_else(|_| {
                eprintln!("error: `{}` is not a whole number", args[i]);
                std::process::exit(2)
            })
    };
    let n = parse(2, 10_000);
    let seed = parse(3, 0);
    let chosen: Vec<_> = TARGETS
        .iter()
        .filter(|t| which == "all" || t.name == which)
        .collect();
    if chosen.is_empty() {
        let names: Vec<&str> = TARGETS.iter().map(|t| t.name).collect();
        eprintln!("error: no target `{which}` (targets: {})", names.join(", "));
        std::process::exit(2);
    }
    let mut failed = false;
    for t in chosen {
        let t0 = Instant::now();
        match fuzz(t, n, seed, Some(std::path::Path::new("fuzz-crashes"))) {
            Ok(r) => {
                println!(
                    "{:<17} {:>9} executions  {:>9} accepted  {:>3} panics  {:>8.1} s",
                    r.target,
                    r.executions,
                    r.accepted,
                    r.panics.len(),
                    t0.elapsed().as_secs_f64()
                );
                for c in r.panics.iter().take(5) {
                    println!("    panic: {} ({:?})", c.message, c.saved);
                }
                failed |= !r.panics.is_empty();
            }
            Err(e) => {
                eprintln!("error: {}: {e}", t.name);
                failed = true;
            }
        }
    }
    if failed {
        std::process::exit(1);
    }
}

//! `planguard-fuzz [TARGET|all] [EXECUTIONS] [SEED] [--corpus DIR] [--save-corpus DIR]`:
//! fuzzes the inputs planguard reads and prints, per target, executions, accepted inputs,
//! panics and wall time; exits 1 if anything panicked (the inputs are saved under
//! `fuzz-crashes/`). `planguard-fuzz replay TARGET PATH...` runs saved inputs once.

use std::path::{Path, PathBuf};
use std::time::Instant;

use planguard_fuzz::{
    load_corpus, read_inputs, replay, FuzzRun, KeepCorpus, Target, KEEP_MAX_BYTES, TARGETS,
};

const HELP: &str = "\
Usage: planguard-fuzz [TARGET|all] [EXECUTIONS] [SEED] [OPTIONS]
       planguard-fuzz replay TARGET PATH...

Mutates valid inputs and checks that no parser panics. The same seed and starting corpus give
the same inputs, on any machine.

Options:
  --corpus DIR        also start from the kept inputs in DIR/TARGET/ (the repository keeps
                      some in crates/fuzz/corpus)
  --save-corpus DIR   at the end, keep up to --keep accepted inputs per target (the smallest,
                      at most --keep-max-kib each) in DIR/TARGET/, replacing what it held
  --keep N            how many inputs --save-corpus keeps per target (default 32)
  --keep-max-kib K    the largest input --save-corpus keeps, in KiB (default 64)

replay runs each input once, without mutating it: PATH is a file, or a folder whose files
(or whose TARGET/ subfolder's files) are inputs. It exits 1 if any input panics.

Examples:
  cargo run --release -p planguard-fuzz -- all 1000000
  cargo run --release -p planguard-fuzz -- urdf 20000 7
  cargo run --release -p planguard-fuzz -- task 1000000 0 --save-corpus crates/fuzz/corpus
  cargo run --release -p planguard-fuzz -- replay scenario fuzz-crashes/scenario-1f2e.bin
  cargo run --release -p planguard-fuzz -- replay task crates/fuzz/corpus

Targets:";

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "-h" || a == "--help") {
        println!("{HELP}");
        for t in TARGETS {
            println!("  {:<19} {}", t.name, t.about);
        }
        return;
    }
    let code = if args.first().is_some_and(|a| a == "replay") {
        replay_main(&args[1..])
    } else {
        fuzz_main(&args)
    };
    std::process::exit(code);
}

fn fail(msg: String) -> ! {
    eprintln!("error: {msg}");
    std::process::exit(2)
}

fn target_named(name: &str) -> &'static Target {
    TARGETS.iter().find(|t| t.name == name).unwrap_or_else(|| {
        let names: Vec<&str> = TARGETS.iter().map(|t| t.name).collect();
        fail(format!(
            "no target `{name}` (targets: {})",
            names.join(", ")
        ))
    })
}

fn fuzz_main(args: &[String]) -> i32 {
    let mut positional = Vec::new();
    let mut run = FuzzRun {
        executions: 10_000,
        crashes: Some(PathBuf::from("fuzz-crashes")),
        ..FuzzRun::default()
    };
    let mut save = None;
    let mut keep = 32usize;
    let mut keep_max = KEEP_MAX_BYTES;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |flag: &str| {
            it.next()
                .cloned()
                .unwrap_or_else(|| fail(format!("{flag} needs a value")))
        };
        match a.as_str() {
            "--corpus" => run.start_corpus = Some(PathBuf::from(value(a))),
            "--save-corpus" => save = Some(PathBuf::from(value(a))),
            "--keep" => {
                let v = value(a);
                keep = v
                    .parse()
                    .unwrap_or_else(|_| fail(format!("--keep: `{v}` is not a whole number")));
            }
            "--keep-max-kib" => {
                let v = value(a);
                keep_max = v.parse::<usize>().map(|k| k * 1024).unwrap_or_else(|_| {
                    fail(format!("--keep-max-kib: `{v}` is not a whole number"))
                });
            }
            f if f.starts_with("--") => fail(format!("unknown option `{f}` (see --help)")),
            _ => positional.push(a.clone()),
        }
    }
    if positional.len() > 3 {
        fail(format!(
            "unexpected argument `{}` (see --help)",
            positional[3]
        ));
    }
    let number = |i: usize, default: u64| -> u64 {
        positional.get(i).map_or(default, |s| {
            s.parse()
                .unwrap_or_else(|_| fail(format!("`{s}` is not a whole number")))
        })
    };
    run.executions = number(1, 10_000);
    run.seed = number(2, 0);
    run.save_corpus = save.map(|dir| KeepCorpus {
        dir,
        count: keep,
        max_bytes: keep_max,
    });
    let which = positional.first().map_or("all", |s| s.as_str());
    let chosen: Vec<&Target> = if which == "all" {
        TARGETS.iter().collect()
    } else {
        vec![target_named(which)]
    };
    let mut failed = false;
    for t in chosen {
        let t0 = Instant::now();
        match run.run(t) {
            Ok(r) => {
                println!(
                    "{:<19} {:>9} executions  {:>9} accepted  {:>3} panics  {:>8.1} s",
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
    i32::from(failed)
}

fn replay_main(args: &[String]) -> i32 {
    let Some((name, paths)) = args.split_first() else {
        fail("replay needs a TARGET and at least one PATH (see --help)".into())
    };
    let target = target_named(name);
    if paths.is_empty() {
        fail("replay needs at least one PATH (see --help)".into());
    }
    let mut inputs = Vec::new();
    for p in paths.iter().map(Path::new) {
        let read = if p.is_dir() && p.join(target.name).is_dir() {
            load_corpus(p, target)
        } else if p.is_dir() {
            read_inputs(p)
        } else {
            std::fs::read(p).map(|b| vec![b])
        };
        match read {
            Ok(v) => inputs.extend(v),
            Err(e) => fail(format!("{}: {e}", p.display())),
        }
    }
    match replay(target, &inputs) {
        Ok(crashes) => {
            println!(
                "{}: {} inputs, {} panics",
                target.name,
                inputs.len(),
                crashes.len()
            );
            for c in crashes.iter().take(5) {
                println!("    panic: {}", c.message);
            }
            i32::from(!crashes.is_empty())
        }
        Err(e) => fail(format!("{}: {e}", target.name)),
    }
}

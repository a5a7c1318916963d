//! A mutation fuzzer for every input planguard reads. The rule it checks: **no input panics**.
//! Any file a user can hand us (scenario, task, URDF, dataset meta and episode files, CSV logs,
//! DMP model and trajectory files, controllers, plan bundles) gives a value or an error, never a
//! panic.
//!
//! Each [`Target`] starts from valid seed inputs (the shipped assets, or small files it makes),
//! mutates them (bit flips, deletions, duplications, and tokens that break parsers: `NaN`,
//! `1e309`, brackets, quotes), and runs the parser, and for most targets a first use of what it
//! parsed (forward kinematics, a DMP rollout, reading every episode). Inputs that parse join
//! the corpus (at most [`CORPUS_LIMIT`]), so later mutations go deeper. It is not coverage
//! guided (that needs `cargo fuzz` and a nightly toolchain); it is deterministic per seed and
//! runs anywhere, which lets CI run it.
//!
//! `cargo run --release -p planguard-fuzz -- all 1000000` runs every target a million times;
//! docs/reliability.md has the figures. Run it under a memory limit (`ulimit -v 4000000`) with
//! `PLANGUARD_FUZZ_TRACE=last-input.bin`: an input that exhausts the memory aborts the process
//! (it cannot be caught like a panic) and is left in that file.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};

mod targets;

pub use targets::{Target, TARGETS};

/// How many inputs that parsed are kept per target to mutate further.
pub const CORPUS_LIMIT: usize = 256;

/// The result of fuzzing one target.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FuzzReport {
    /// The target's name.
    pub target: &'static str,
    /// Inputs run.
    pub executions: u64,
    /// Inputs accepted (a value, not an error).
    pub accepted: u64,
    /// Inputs that panicked, each saved as a file when a crash folder was given.
    pub panics: Vec<Crash>,
}

/// One input that panicked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Crash {
    /// The panic message.
    pub message: String,
    /// Where the input was saved (when a crash folder was given).
    pub saved: Option<PathBuf>,
}

/// A small deterministic generator (xorshift64*), so a seed reproduces a run.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// A number in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
}

/// Tokens that break parsers: non-finite and huge numbers, structure characters, empties.
const TOKENS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e309",
    "-1e309",
    "1e-320",
    "0",
    "-0",
    "-1",
    "18446744073709551616",
    "9999999999",
    "\"",
    "'",
    "[",
    "]",
    "{",
    "}",
    "=",
    ",",
    ":",
    "\n",
    "<",
    ">",
    "/>",
    "null",
    "true",
    "[[tables]]",
    "\"\"",
    "\u{0}",
    "\u{feff}",
];

/// One to four random mutations of `input`.
pub fn mutate(input: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = input.to_vec();
    for _ in 0..=rng.below(4) {
        let n = b.len();
        match rng.below(6) {
            0 if n > 0 => {
                let i = rng.below(n);
                b[i] ^= 1 << rng.below(8);
            }
            1 if n > 0 => {
                let i = rng.below(n);
                let k = (1 + rng.below(16)).min(n - i);
                b.drain(i..i + k);
            }
            2 if n > 0 => {
                let i = rng.below(n);
                let k = (1 + rng.below(32)).min(n - i);
                let chunk = b[i..i + k].to_vec();
                let at = rng.below(b.len() + 1);
                b.splice(at..at, chunk);
            }
            3 => {
                let t = TOKENS[rng.below(TOKENS.len())].as_bytes();
                let at = rng.below(n + 1);
                b.splice(at..at, t.iter().copied());
            }
            4 if n > 0 => {
                // Replace a run of digits (a number) with a token.
                let start = rng.below(n);
                if let Some(i) = (start..n).find(|&i| b[i].is_ascii_digit()) {
                    let mut j = i;
                    while j < n && (b[j].is_ascii_digit() || b[j] == b'.') {
                        j += 1;
                    }
                    let t = TOKENS[rng.below(11)].as_bytes();
                    b.splice(i..j, t.iter().copied());
                }
            }
            _ if n > 0 => {
                // Truncate.
                b.truncate(rng.below(n));
            }
            _ => {}
        }
    }
    b
}

/// Runs `target` on `executions` mutated inputs from `seed`, saving inputs that panic under
/// `crashes` (when given). A silent panic hook is installed for the run, so caught panics of
/// the libraries below (which planguard turns into errors) do not fill the terminal.
pub fn fuzz(
    target: &Target,
    executions: u64,
    seed: u64,
    crashes: Option<&Path>,
) -> std::io::Result<FuzzReport> {
    let work = std::env::temp_dir().join(format!(
        "planguard-fuzz-{}-{}",
        std::process::id(),
        target.name
    ));
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work)?;
    let mut corpus = (target.seeds)(&work)?;
    if corpus.is_empty() {
        return Err(std::io::Error::other(format!(
            "target {} has no seed inputs",
            target.name
        )));
    }
    let mut rng = Rng::new(seed ^ fnv(target.name.as_bytes()));
    let mut report = FuzzReport {
        target: target.name,
        executions: 0,
        accepted: 0,
        panics: Vec::new(),
    };
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    // An abort (memory exhaustion) cannot be caught: with PLANGUARD_FUZZ_TRACE=FILE each input
    // is written there before it runs, so the one that killed the process is left behind.
    let trace = std::env::var_os("PLANGUARD_FUZZ_TRACE").map(PathBuf::from);
    for _ in 0..executions {
        let parent = &corpus[rng.below(corpus.len())];
        let input = mutate(parent, &mut rng);
        if let Some(t) = &trace {
            std::fs::write(t, &input)?;
        }
        let run = std::panic::catch_unwind(AssertUnwindSafe(|| (target.run)(&input, &work)));
        report.executions += 1;
        match run {
            Ok(true) => {
                report.accepted += 1;
                if corpus.len() < CORPUS_LIMIT {
                    corpus.push(input);
                } else {
                    let i = rng.below(CORPUS_LIMIT);
                    corpus[i] = input;
                }
            }
            Ok(false) => {}
            Err(p) => {
                let message = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "a panic".into());
                let saved = match crashes {
                    Some(dir) => {
                        std::fs::create_dir_all(dir)?;
                        let f = dir.join(format!("{}-{:016x}.bin", target.name, fnv(&input)));
                        std::fs::write(&f, &input)?;
                        Some(f)
                    }
                    None => None,
                };
                report.panics.push(Crash { message, saved });
            }
        }
    }
    std::panic::set_hook(hook);
    let _ = std::fs::remove_dir_all(&work);
    Ok(report)
}

/// The datasets' checksum ([`planguard_data::fnv1a64`]) as a number.
fn fnv(b: &[u8]) -> u64 {
    u64::from_str_radix(&planguard_data::fnv1a64(b), 16).expect("16 hex digits")
}

/// The repository's `assets/` folder.
pub fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutation_is_deterministic_per_seed_and_changes_the_input() {
        let input = b"x = 1.5\ny = [1, 2]\n";
        let a: Vec<Vec<u8>> = {
            let mut r = Rng::new(7);
            (0..20).map(|_| mutate(input, &mut r)).collect()
        };
        let b: Vec<Vec<u8>> = {
            let mut r = Rng::new(7);
            (0..20).map(|_| mutate(input, &mut r)).collect()
        };
        assert_eq!(a, b);
        assert!(a.iter().filter(|m| m.as_slice() != input).count() >= 15);
    }
}

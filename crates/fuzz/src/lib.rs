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
    FuzzRun {
        executions,
        seed,
        crashes: crashes.map(Path::to_path_buf),
        ..FuzzRun::default()
    }
    .run(target)
}

/// The settings of one fuzzing run beyond the target: how many inputs, from which seed, where
/// crashes go, and which kept corpus it starts from and saves to.
#[derive(Debug, Clone, Default)]
pub struct FuzzRun {
    /// Inputs to run.
    pub executions: u64,
    /// The seed of the mutations; the same seed and corpus give the same inputs.
    pub seed: u64,
    /// Where an input that panics is saved (`TARGET-HASH.bin`).
    pub crashes: Option<PathBuf>,
    /// A kept corpus to start from as well as the target's own seeds: the inputs in
    /// `DIR/TARGET/`, in file-name order ([`load_corpus`]).
    pub start_corpus: Option<PathBuf>,
    /// Where to keep the corpus at the end, written as `DIR/TARGET/HASH.bin` ([`keep_corpus`]).
    pub save_corpus: Option<KeepCorpus>,
}

/// Where and how much of a run's corpus to keep.
#[derive(Debug, Clone)]
pub struct KeepCorpus {
    /// The corpora folder (one subfolder per target).
    pub dir: PathBuf,
    /// How many inputs to keep per target.
    pub count: usize,
    /// The largest input to keep, in bytes: the kept corpora live in the repository.
    pub max_bytes: usize,
}

/// The default of [`KeepCorpus::max_bytes`].
pub const KEEP_MAX_BYTES: usize = 64 * 1024;

impl FuzzRun {
    /// Fuzzes `target` with these settings.
    pub fn run(&self, target: &Target) -> std::io::Result<FuzzReport> {
        let work = work_dir(target)?;
        let mut corpus = (target.seeds)(&work)?;
        let own_seeds = corpus.clone();
        if let Some(dir) = &self.start_corpus {
            corpus.extend(load_corpus(dir, target)?);
        }
        if corpus.is_empty() {
            return Err(std::io::Error::other(format!(
                "target {} has no seed inputs",
                target.name
            )));
        }
        let mut rng = Rng::new(self.seed ^ fnv(target.name.as_bytes()));
        let mut report = FuzzReport {
            target: target.name,
            executions: 0,
            accepted: 0,
            panics: Vec::new(),
        };
        // An abort (memory exhaustion) cannot be caught: with PLANGUARD_FUZZ_TRACE=FILE each
        // input is written there before it runs, so the one that killed the process is left.
        let trace = std::env::var_os("PLANGUARD_FUZZ_TRACE").map(PathBuf::from);
        let result = with_silent_panics(|| {
            for _ in 0..self.executions {
                let parent = &corpus[rng.below(corpus.len())];
                let input = mutate(parent, &mut rng);
                if let Some(t) = &trace {
                    std::fs::write(t, &input)?;
                }
                report.executions += 1;
                match run_one(target, &input, &work) {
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
                    Err(message) => {
                        let saved = match &self.crashes {
                            Some(dir) => Some(save_input(dir, target.name, &input)?),
                            None => None,
                        };
                        report.panics.push(Crash { message, saved });
                    }
                }
            }
            Ok::<_, std::io::Error>(())
        });
        let _ = std::fs::remove_dir_all(&work);
        result?;
        if let Some(keep) = &self.save_corpus {
            // The target's own seeds are rebuilt at every run; keep only what the run found.
            let found: Vec<Vec<u8>> = corpus
                .into_iter()
                .filter(|b| !own_seeds.contains(b))
                .collect();
            keep_corpus(keep, target, &found)?;
        }
        Ok(report)
    }
}

/// Runs `f` with a silent panic hook, so caught panics of the libraries below (which planguard
/// turns into errors) do not fill the terminal; the previous hook is back afterwards.
fn with_silent_panics<T>(f: impl FnOnce() -> T) -> T {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let out = f();
    std::panic::set_hook(hook);
    out
}

/// A fresh scratch folder for one target's helper files.
fn work_dir(target: &Target) -> std::io::Result<PathBuf> {
    let work = std::env::temp_dir().join(format!(
        "planguard-fuzz-{}-{}",
        std::process::id(),
        target.name
    ));
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work)?;
    Ok(work)
}

/// Runs one input: `Ok(accepted)`, or `Err(panic message)`.
fn run_one(target: &Target, input: &[u8], work: &Path) -> Result<bool, String> {
    std::panic::catch_unwind(AssertUnwindSafe(|| (target.run)(input, work))).map_err(|p| {
        p.downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "a panic".into())
    })
}

/// Writes `input` as `dir/NAME-HASH.bin` and returns the path.
fn save_input(dir: &Path, name: &str, input: &[u8]) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let f = dir.join(format!("{name}-{:016x}.bin", fnv(input)));
    std::fs::write(&f, input)?;
    Ok(f)
}

/// The kept inputs of `target` under `dir` (`dir/TARGET/*`, in file-name order); none when
/// that folder does not exist.
pub fn load_corpus(dir: &Path, target: &Target) -> std::io::Result<Vec<Vec<u8>>> {
    let sub = dir.join(target.name);
    if !sub.is_dir() {
        return Ok(Vec::new());
    }
    read_inputs(&sub)
}

/// The files directly in `dir` (not in its subfolders), in file-name order: a folder of saved
/// inputs.
pub fn read_inputs(dir: &Path) -> std::io::Result<Vec<Vec<u8>>> {
    let mut names: Vec<PathBuf> = std::fs::read_dir(dir)?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    names.retain(|p| p.is_file());
    names.sort();
    names.iter().map(std::fs::read).collect()
}

/// Keeps up to `keep.count` of `inputs` (at most `keep.max_bytes` each, the smallest first,
/// ties in order) as `DIR/TARGET/HASH.bin`, replacing what the folder held, and returns how
/// many. Small inputs are kept because they are cheap to store and to replay, and the folder is
/// reviewed in the repository.
pub fn keep_corpus(
    keep: &KeepCorpus,
    target: &Target,
    inputs: &[Vec<u8>],
) -> std::io::Result<usize> {
    let mut chosen: Vec<&Vec<u8>> = inputs
        .iter()
        .filter(|b| b.len() <= keep.max_bytes)
        .collect();
    chosen.sort_by_key(|b| b.len());
    chosen.dedup();
    chosen.truncate(keep.count);
    let sub = keep.dir.join(target.name);
    if sub.is_dir() {
        std::fs::remove_dir_all(&sub)?;
    }
    std::fs::create_dir_all(&sub)?;
    for b in &chosen {
        std::fs::write(sub.join(format!("{:016x}.bin", fnv(b))), b)?;
    }
    Ok(chosen.len())
}

/// Runs each of `inputs` through `target` once (no mutation) and returns the ones that
/// panicked: the kept corpus and any saved crash become a regression test this way.
pub fn replay(target: &Target, inputs: &[Vec<u8>]) -> std::io::Result<Vec<Crash>> {
    let work = work_dir(target)?;
    (target.seeds)(&work)?;
    let crashes = with_silent_panics(|| {
        inputs
            .iter()
            .filter_map(|b| run_one(target, b, &work).err())
            .map(|message| Crash {
                message,
                saved: None,
            })
            .collect()
    });
    let _ = std::fs::remove_dir_all(&work);
    Ok(crashes)
}

/// The kept corpora in the repository (`crates/fuzz/corpus/`).
pub fn kept_corpora() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus")
}

/// The datasets' checksum ([`planguard_data::fnv1a64`]) as a number.
pub(crate) fn fnv(b: &[u8]) -> u64 {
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

    #[test]
    fn a_kept_corpus_holds_the_smallest_found_inputs_and_loads_back_in_name_order() {
        let dir = std::env::temp_dir().join(format!("pg-fuzz-keep-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let t = &TARGETS[0];
        let big = vec![b'x'; KEEP_MAX_BYTES + 1];
        let inputs = vec![
            b"ccc".to_vec(),
            b"a".to_vec(),
            big,
            b"bb".to_vec(),
            b"a".to_vec(),
        ];
        let keep = |count| KeepCorpus {
            dir: dir.clone(),
            count,
            max_bytes: KEEP_MAX_BYTES,
        };
        assert_eq!(keep_corpus(&keep(2), t, &inputs).unwrap(), 2);
        let mut back = load_corpus(&dir, t).unwrap();
        back.sort();
        assert_eq!(back, vec![b"a".to_vec(), b"bb".to_vec()]);
        // Saving again replaces the folder rather than adding to it.
        keep_corpus(&keep(8), t, &[b"z".to_vec()]).unwrap();
        assert_eq!(load_corpus(&dir, t).unwrap(), vec![b"z".to_vec()]);
        assert!(load_corpus(&dir, &TARGETS[1]).unwrap().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_saved_corpus_leaves_out_the_targets_own_seeds() {
        let dir = std::env::temp_dir().join(format!("pg-fuzz-save-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let t = TARGETS.iter().find(|t| t.name == "task").unwrap();
        let run = FuzzRun {
            executions: 50,
            save_corpus: Some(KeepCorpus {
                dir: dir.clone(),
                count: 1000,
                max_bytes: KEEP_MAX_BYTES,
            }),
            ..FuzzRun::default()
        };
        let r = run.run(t).unwrap();
        let kept = load_corpus(&dir, t).unwrap();
        let work = std::env::temp_dir();
        let seeds = (t.seeds)(&work).unwrap();
        assert!(r.accepted > 0 && !kept.is_empty());
        assert!(kept.len() as u64 <= r.accepted);
        assert!(kept.iter().all(|k| !seeds.contains(k)));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

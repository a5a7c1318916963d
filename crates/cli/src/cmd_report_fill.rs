//! `planguard report --fill DOC [--check]`: regenerate (or check) the generated blocks of a
//! Markdown document such as RESULTS.md from the results files they name, and say when code
//! that computes results changed since those runs.

use std::path::Path;
use std::process::Command;

use anyhow::Context as _;
use planguard_eval::{fill_document, SourceRun};

/// Fills `doc` in place (atomically), or with `check` only compares; then reports, per results
/// file, the commit it was run at and the files that compute results changed since.
pub fn run(doc: &Path, check: bool) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(doc).with_context(|| format!("reading {}", doc.display()))?;
    let filled = fill_document(&text, doc)?;
    for s in &filled.sources {
        eprintln!("{}", staleness(doc, s));
    }
    if check {
        if let Some(line) = filled.changed_blocks.first() {
            anyhow::bail!(
                "{}: the generated block at line {line} differs from what its results files give \
                 ({} block(s) differ); run `planguard report --fill {}`",
                doc.display(),
                filled.changed_blocks.len(),
                doc.display()
            );
        }
        println!(
            "{}: every generated block matches its results files",
            doc.display()
        );
        return Ok(());
    }
    if filled.text != text {
        planguard_util::write_atomic(doc, filled.text.as_bytes())
            .with_context(|| format!("writing {}", doc.display()))?;
    }
    println!(
        "{}: {} block(s) regenerated",
        doc.display(),
        filled.changed_blocks.len()
    );
    Ok(())
}

/// Paths under which a change can alter a published number (tests, docs, benches, examples, the
/// fuzzer, the debugging tools, the Python bindings and the CLI's own tests cannot).
fn computes_results(path: &str) -> bool {
    let under = |p: &str| path.starts_with(p);
    (under("crates/") || under("assets/") || path == "Cargo.lock")
        && !path.contains("/tests/")
        && !path.contains("/benches/")
        && !path.contains("/examples/")
        && !path.ends_with(".md")
        && !under("crates/fuzz/")
        && !under("crates/tools/")
        && !under("crates/py/")
        && !under("assets/mcap/")
        && !path.contains("third_party")
}

/// One line on whether code changed under a results file since its run.
fn staleness(doc: &Path, s: &SourceRun) -> String {
    let (Some(commit), Some(short)) = (&s.commit, s.short_commit()) else {
        return format!("{}: the run did not record its commit", s.file);
    };
    let dir = doc.parent().filter(|p| !p.as_os_str().is_empty());
    let out = Command::new("git")
        .args(["diff", "--name-only", commit, "HEAD", "--", "."])
        .current_dir(dir.unwrap_or(Path::new(".")))
        .output();
    let changed: Vec<String> = match out {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter(|p| computes_results(p))
            .map(str::to_string)
            .collect(),
        _ => {
            return format!(
                "{}: run at {short} (not compared: no git checkout here)",
                s.file
            )
        }
    };
    if changed.is_empty() {
        return format!(
            "{}: run at {short}; no code that computes results changed since",
            s.file
        );
    }
    let shown: Vec<&str> = changed.iter().take(6).map(String::as_str).collect();
    format!(
        "{}: run at {short}; {} file(s) that compute results changed since (its numbers hold \
         only if those changes are result-neutral; rerun to be sure): {}{}",
        s.file,
        changed.len(),
        shown.join(", "),
        if changed.len() > shown.len() {
            ", ..."
        } else {
            ""
        }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_code_that_computes_results_counts() {
        assert!(computes_results("crates/sim/src/world.rs"));
        assert!(computes_results("assets/scenarios/ser.toml"));
        assert!(computes_results("Cargo.lock"));
        assert!(!computes_results("crates/sim/tests/world.rs"));
        assert!(!computes_results("crates/eval/README.md"));
        assert!(!computes_results("crates/fuzz/src/lib.rs"));
        assert!(!computes_results(
            "crates/tools/src/bin/controllers_drop.rs"
        ));
        assert!(computes_results("crates/learn/src/lib.rs"));
        assert!(!computes_results("docs/plan.md"));
        assert!(!computes_results(
            "assets/robots/third_party/kuka_iiwa/model.urdf"
        ));
    }
}

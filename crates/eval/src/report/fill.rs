//! Generated blocks inside a hand-written Markdown file, so that every number a document such
//! as RESULTS.md publishes comes from a committed `results.json`, not from a copy by hand.
//!
//! A block starts with a comment line naming what to generate and from which results files
//! (paths relative to the document), and ends with [`BLOCK_END`]:
//!
//! ```text
//! <!-- planguard report: accuracy results/seed-0.json results/seed-1.json -->
//! ... replaced by `planguard report --fill RESULTS.md` ...
//! <!-- end of planguard report -->
//! ```
//!
//! Kinds: `runs` (what ran: command, commit, wall time), `accuracy` and `completion` (several
//! runs side by side), `tables` (one run's tables, as in its report.md: Tables 1-3, Figure 3 and
//! the rows beyond the paper) and `grip` (one run's firm-grip rows). The prose around the
//! blocks is left as it is.

use std::path::Path;
#[cfg(test)]
use std::path::PathBuf;

use crate::report::{seeds_accuracy_markdown, seeds_completion_markdown};
use crate::results::{EvalError, Results};

/// How a generated block starts; the kind and the files follow, then ` -->`.
pub const BLOCK_START: &str = "<!-- planguard report:";
/// The line that ends a generated block.
pub const BLOCK_END: &str = "<!-- end of planguard report -->";

/// One results file a document's blocks were generated from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourceRun {
    /// The file, as the block names it (relative to the document).
    pub file: String,
    /// The commit the run recorded (`None` if it was not run from a git checkout).
    pub commit: Option<String>,
}

impl SourceRun {
    /// The recorded commit, shortened to 7 characters as git shows it.
    pub fn short_commit(&self) -> Option<&str> {
        self.commit.as_deref().map(short_commit)
    }
}

/// `commit`'s first 7 characters (the whole of it when shorter, or when a results file holds
/// something that is not a hash and 7 bytes would split a character).
fn short_commit(commit: &str) -> &str {
    commit.get(..7).unwrap_or(commit)
}

/// A document with its blocks generated.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FilledDocument {
    /// The whole text, prose unchanged, blocks regenerated.
    pub text: String,
    /// The results files used, in the order the blocks first name them.
    pub sources: Vec<SourceRun>,
    /// The 1-based line of each block's start whose content changed.
    pub changed_blocks: Vec<usize>,
}

fn doc_err(doc: &Path, line: usize, problem: impl Into<String>) -> EvalError {
    EvalError::Document {
        path: doc.to_path_buf(),
        line,
        problem: problem.into(),
    }
}

/// Regenerates every block of `text` (read from `doc`, whose folder the blocks' file names are
/// relative to). Errors name the document's line: an unknown kind, a missing end, a results
/// file that cannot be read.
pub fn fill_document(text: &str, doc: &Path) -> Result<FilledDocument, EvalError> {
    let base = doc.parent().unwrap_or(Path::new("."));
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    let mut out = String::with_capacity(text.len());
    let mut sources: Vec<SourceRun> = Vec::new();
    let mut loaded: Vec<(String, Results)> = Vec::new();
    let mut changed_blocks = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        out.push_str(line);
        let Some(spec) = line.trim().strip_prefix(BLOCK_START) else {
            i += 1;
            continue;
        };
        let start = i + 1;
        let spec = spec
            .strip_suffix("-->")
            .ok_or_else(|| doc_err(doc, start, "a block's first line must end with `-->`"))?;
        let mut words = spec.split_whitespace();
        let kind = words
            .next()
            .ok_or_else(|| doc_err(doc, start, "a block names no kind"))?;
        let files: Vec<String> = words.map(str::to_string).collect();
        if files.is_empty() {
            return Err(doc_err(doc, start, "a block names no results file"));
        }
        for f in &files {
            if !loaded.iter().any(|(n, _)| n == f) {
                let r = Results::load(&base.join(f))
                    .map_err(|e| doc_err(doc, start, format!("{f}: {e}")))?;
                sources.push(SourceRun {
                    file: f.clone(),
                    commit: r.provenance.git_commit.clone(),
                });
                loaded.push((f.clone(), r));
            }
        }
        let runs: Vec<(String, &Results)> = files
            .iter()
            .map(|f| {
                let r = &loaded.iter().find(|(n, _)| n == f).expect("loaded above").1;
                (column_name(f, r), r)
            })
            .collect();
        let body = generate(kind, &runs).map_err(|p| doc_err(doc, start, p))?;
        let end = (i + 1..lines.len())
            .find(|&j| lines[j].trim() == BLOCK_END)
            .ok_or_else(|| doc_err(doc, start, format!("no `{BLOCK_END}` after this block")))?;
        if let Some(j) = (i + 1..end).find(|&j| lines[j].trim().starts_with(BLOCK_START)) {
            return Err(doc_err(
                doc,
                j + 1,
                format!("a block starts inside the block of line {start}; end that one first"),
            ));
        }
        let old: String = lines[i + 1..end].concat();
        let new = format!("\n{}\n", body.trim_end());
        if old != new {
            changed_blocks.push(start);
        }
        out.push_str(&new);
        out.push_str(lines[end]);
        i = end + 1;
    }
    Ok(FilledDocument {
        text: out,
        sources,
        changed_blocks,
    })
}

/// A run's column name: `seed S` from its provenance, else the file's name.
fn column_name(file: &str, r: &Results) -> String {
    r.provenance
        .seeds
        .first()
        .map_or_else(|| file.to_string(), |s| format!("seed {}", s.seed))
}

fn generate(kind: &str, runs: &[(String, &Results)]) -> Result<String, String> {
    let named: Vec<(&str, &Results)> = runs.iter().map(|(n, r)| (n.as_str(), *r)).collect();
    match kind {
        "runs" => Ok(runs_markdown(runs)),
        "accuracy" => Ok(seeds_accuracy_markdown(&named)),
        "completion" => Ok(seeds_completion_markdown(&named)),
        "tables" | "grip" => match runs {
            [(_, r)] if kind == "tables" => tables_markdown(r).map_err(|e| e.to_string()),
            [(_, r)] => grip_markdown(r).map_err(|e| e.to_string()),
            _ => Err(format!("`{kind}` takes exactly one results file")),
        },
        other => Err(format!(
            "unknown block kind `{other}` (kinds: runs, accuracy, completion, tables, grip)"
        )),
    }
}

/// One line per run: the command, full or quick, the commit and the wall time.
fn runs_markdown(runs: &[(String, &Results)]) -> String {
    let mut md = String::new();
    for (name, r) in runs {
        let p = &r.provenance;
        let mut cmd: Vec<String> = p.command_line.clone();
        if let Some(first) = cmd.first_mut() {
            *first = "planguard".into();
        }
        let commit = p
            .git_commit
            .as_deref()
            .map_or("a commit it did not record".to_string(), |c| {
                format!("commit `{}`", short_commit(c))
            });
        let cached = p.stages.iter().filter(|s| s.cached).count();
        let threads = match p.worker_threads {
            0 => "worker threads not recorded".to_string(),
            n => format!("{n} worker threads"),
        };
        let version = if p.tool_version.is_empty() {
            String::new()
        } else {
            format!(", {}", p.tool_version)
        };
        md.push_str(&format!(
            "- {name}: `{}` ({}), at {commit}{version}; {:.1} min wall ({threads}; {cached} of {} \
             stages from the cache).\n",
            cmd.join(" "),
            if r.quick { "quick" } else { "full" },
            p.total_wall_seconds / 60.0,
            p.stages.len()
        ));
    }
    md
}

/// One run's report.md, without the figures (they live in the run's folder, not beside the
/// document).
fn report_markdown(r: &Results) -> Result<String, EvalError> {
    let mut bare = r.clone();
    bare.traces = Default::default();
    let md = crate::report::render_report(&bare, Path::new("."))?.markdown;
    Ok(md
        .lines()
        .filter(|l| !l.trim_start().starts_with("!["))
        .collect::<Vec<_>>()
        .join("\n"))
}

/// The heading level of a Markdown line (`## x` is 2), 0 if it is not a heading.
fn heading_level(line: &str) -> usize {
    let hashes = line.bytes().take_while(|&b| b == b'#').count();
    if hashes > 0 && line[hashes..].starts_with(' ') {
        hashes
    } else {
        0
    }
}

/// The sections of `md` whose headings (at `level`) start with one of `titles`, each with its
/// subsections, in the document's order.
fn sections(md: &str, level: usize, titles: &[&str]) -> String {
    let mut out = Vec::new();
    let mut keep = false;
    for line in md.lines() {
        let l = heading_level(line);
        if l != 0 && l <= level {
            let title = line[l..].trim();
            keep = l == level && titles.iter().any(|t| title.starts_with(t));
        }
        if keep {
            out.push(line);
        }
    }
    out.join("\n")
}

/// One run's tables: the paper's (Tables 1-3, Figure 3) and the rows beyond the paper, as in
/// its report.md.
fn tables_markdown(r: &Results) -> Result<String, EvalError> {
    let md = report_markdown(r)?;
    Ok(sections(&md, 2, &["Table ", "Figure ", "Beyond the paper"]))
}

/// One run's "Demos that grip firmly" table, as in its report.md, without the heading and the
/// caption (the document says which run it is and what the columns mean).
fn grip_markdown(r: &Results) -> Result<String, EvalError> {
    let md = report_markdown(r)?;
    let section = sections(&md, 3, &["Demos that grip firmly"]);
    Ok(section
        .lines()
        .filter(|l| l.starts_with('|'))
        .collect::<Vec<_>>()
        .join("\n"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::{NamedSeed, Provenance, RequestType, Table1Row};
    use planguard_metrics::{Judgement, TableRow};

    fn doc_with(results: &Results, name: &str, body: &str) -> (PathBuf, String) {
        let dir =
            std::env::temp_dir().join(format!("planguard-fill-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("results")).unwrap();
        results.save(&dir.join("results/seed-3.json")).unwrap();
        (dir.join("RESULTS.md"), body.to_string())
    }

    fn results() -> Results {
        let mut r = Results::new(
            "t",
            Provenance {
                command_line: vec!["/some/where/planguard".into(), "reproduce".into()],
                seeds: vec![NamedSeed {
                    name: "reproduce".into(),
                    seed: 3,
                }],
                git_commit: Some("0123456789abcdef0123456789abcdef01234567".into()),
                ..Default::default()
            },
        );
        let mut row = TableRow::default();
        row.add_execution(&[Judgement::Tp, Judgement::Tn], 4);
        r.table1.push(Table1Row {
            approach: "Ours (5)".into(),
            request: RequestType::SeR,
            row,
            failed_demos: None,
        });
        r
    }

    #[test]
    fn blocks_are_regenerated_and_prose_is_kept() {
        let body = "# Results\n\nProse stays.\n\n\
                    <!-- planguard report: runs results/seed-3.json -->\nstale text\n\
                    <!-- end of planguard report -->\n\n\
                    <!-- planguard report: accuracy results/seed-3.json -->\n\
                    <!-- end of planguard report -->\nMore prose.\n";
        let (doc, text) = doc_with(&results(), "ok", body);
        let f = fill_document(&text, &doc).unwrap();
        assert_eq!(f.changed_blocks, vec![5, 9]);
        assert!(
            f.text.starts_with("# Results\n\nProse stays.\n"),
            "{}",
            f.text
        );
        assert!(f
            .text
            .ends_with("<!-- end of planguard report -->\nMore prose.\n"));
        assert!(!f.text.contains("stale text"));
        assert!(
            f.text
                .contains("- seed 3: `planguard reproduce` (full), at commit `0123456`"),
            "{}",
            f.text
        );
        assert!(
            f.text
                .contains("| Table 1 Ours (5) SeR | 100.0% [34.2, 100.0]"),
            "{}",
            f.text
        );
        assert_eq!(f.sources.len(), 1);
        assert_eq!(
            f.sources[0].commit.as_deref().map(|c| &c[..4]),
            Some("0123")
        );
        // Filling what was filled changes nothing: `--check` passes on it.
        let again = fill_document(&f.text, &doc).unwrap();
        assert!(again.changed_blocks.is_empty());
        assert_eq!(again.text, f.text);
        let _ = std::fs::remove_dir_all(doc.parent().unwrap());
    }

    /// A results file is input: a commit field that is not a hash (here 7 bytes would split a
    /// character) is shown as it is, not a panic.
    #[test]
    fn regression_a_commit_that_is_not_a_hash_panicked_the_runs_line() {
        let mut r = results();
        r.provenance.git_commit = Some("ééééé".into());
        let body = "<!-- planguard report: runs results/seed-3.json -->\n<!-- end of planguard report -->\n";
        let (doc, text) = doc_with(&r, "commit", body);
        let filled = fill_document(&text, &doc).unwrap();
        assert!(filled.text.contains("at commit `ééééé`"), "{}", filled.text);
        assert_eq!(filled.sources[0].short_commit(), Some("ééééé"));
        let _ = std::fs::remove_dir_all(doc.parent().unwrap());
        let full = SourceRun {
            file: "x".into(),
            commit: Some("0123456789abcdef".into()),
        };
        assert_eq!(full.short_commit(), Some("0123456"));
    }

    #[test]
    fn a_bad_block_is_an_error_naming_its_line() {
        let r = results();
        for (name, body, want) in [
            (
                "kind",
                "x\n<!-- planguard report: charts results/seed-3.json -->\n<!-- end of planguard report -->\n",
                "line 2: unknown block kind `charts`",
            ),
            (
                "end",
                "<!-- planguard report: runs results/seed-3.json -->\n",
                "line 1: no `<!-- end of planguard report -->`",
            ),
            (
                "file",
                "\n\n<!-- planguard report: runs results/seed-9.json -->\n<!-- end of planguard report -->\n",
                "line 3: results/seed-9.json: reading",
            ),
            (
                "nested",
                "<!-- planguard report: runs results/seed-3.json -->\n<!-- planguard report: runs results/seed-3.json -->\n<!-- end of planguard report -->\n",
                "line 2: a block starts inside the block of line 1",
            ),
            (
                "none",
                "<!-- planguard report: runs -->\n<!-- end of planguard report -->\n",
                "line 1: a block names no results file",
            ),
        ] {
            let (doc, text) = doc_with(&r, name, body);
            let e = fill_document(&text, &doc).unwrap_err().to_string();
            assert!(e.contains("RESULTS.md") && e.contains(want), "{name}: {e}");
            let _ = std::fs::remove_dir_all(doc.parent().unwrap());
        }
    }
}

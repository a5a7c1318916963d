//! The fuzz smoke CI runs: every target on a few hundred mutated inputs, then every input the
//! repository keeps (`crates/fuzz/corpus/`), with no panic.

use planguard_fuzz::{fuzz, kept_corpora, load_corpus, replay, TARGETS};

#[test]
fn no_input_panics_a_parser() {
    for t in TARGETS {
        let r = fuzz(t, 300, 1, None).unwrap();
        assert_eq!(r.executions, 300);
        assert!(
            r.panics.is_empty(),
            "{}: {} inputs panicked, first: {}",
            t.name,
            r.panics.len(),
            r.panics[0].message
        );
    }
}

/// Targets with no kept corpus, and why.
const NO_CORPUS: &[(&str, &str)] = &[(
    "detector_weights",
    "the config records the weights' checksum: no accepted input differs from the seed",
)];

/// The kept corpora are a regression suite: each input once, unmutated. Every target keeps
/// some (but those in [`NO_CORPUS`]), so a target added without a corpus fails here until one
/// is saved.
#[test]
fn no_kept_corpus_input_panics() {
    let dir = kept_corpora();
    for t in TARGETS {
        let inputs = load_corpus(&dir, t).unwrap();
        if NO_CORPUS.iter().any(|(n, _)| *n == t.name) {
            assert!(
                inputs.is_empty(),
                "{}: listed in NO_CORPUS but has one",
                t.name
            );
            continue;
        }
        assert!(
            !inputs.is_empty(),
            "{}: no kept inputs in {} (save some with --save-corpus)",
            t.name,
            dir.join(t.name).display()
        );
        let crashes = replay(t, &inputs).unwrap();
        assert!(
            crashes.is_empty(),
            "{}: {} kept inputs panicked, first: {}",
            t.name,
            crashes.len(),
            crashes[0].message
        );
    }
}

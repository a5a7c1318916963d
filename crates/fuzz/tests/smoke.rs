//! The fuzz smoke CI runs: every target on a few hundred mutated inputs, no panic.

use planguard_fuzz::{fuzz, TARGETS};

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

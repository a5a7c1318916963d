//! Writes a real report of the whole pipeline with the tiny test settings (a dozen episodes,
//! tiny models, 2 executions per row: about 10 s in release), to look at the layout or to
//! screenshot it in CI. The numbers are real but meaningless (quick mode says so).
//!
//! ```sh
//! cargo run --release -p planguard-experiments --example tiny_report -- /tmp/tiny-report
//! scripts/screenshot_report.sh /tmp/tiny-report /tmp/tiny.png 1200x3000
//! ```

use std::path::{Path, PathBuf};

use planguard_experiments::{reproduce, AssetPaths, ReproduceConfig};

fn main() {
    let out = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| std::env::temp_dir().join("planguard-tiny-report"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cfg = ReproduceConfig::tiny(&out, AssetPaths::under(&root));
    let args: Vec<String> = std::env::args().collect();
    match reproduce(&cfg, args, &mut |l| eprintln!("{l}")) {
        Ok((_, files)) => println!("{}", files.html.display()),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}

//! Writes a report from synthetic results, so the layout can be seen without running the
//! experiments. The report's title and a banner say the numbers are synthetic.
//!
//! ```sh
//! cargo run --release -p planguard-eval --example demo_report -- /tmp/demo_report [--quick]
//! ```

#[path = "../tests/common/synthetic.rs"]
mod synthetic;

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = match args.next() {
        Some(a) if a != "--help" && a != "-h" => PathBuf::from(a),
        _ => {
            eprintln!("usage: demo_report OUT_DIR [--quick]\nexample: cargo run --release -p planguard-eval --example demo_report -- /tmp/demo_report");
            std::process::exit(2);
        }
    };
    let quick = args.any(|a| a == "--quick");
    std::fs::create_dir_all(&out)?;
    let results = synthetic::synthetic_results_with_map(7, quick, &out);
    let files = planguard_eval::write_report(&results, &out)?;
    println!("{}", files.markdown.display());
    println!("{}", files.html.display());
    println!("{}", files.results_json.display());
    for f in &files.figures {
        println!("{}", f.display());
    }
    Ok(())
}

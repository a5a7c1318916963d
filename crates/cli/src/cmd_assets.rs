//! `planguard assets`: the robot description, scenarios and tasks built into the binary.

use clap::{Args, Subcommand};
use std::path::PathBuf;

/// Arguments of `planguard assets`.
#[derive(Args, Debug)]
pub struct AssetsArgs {
    #[command(subcommand)]
    command: AssetsCommand,
}

#[derive(Subcommand, Debug)]
enum AssetsCommand {
    /// List the built-in assets.
    #[command(after_help = "\
Examples:
  planguard assets list

The third-party arms under assets/robots/third_party/ (Panda, iiwa, UR5, xArm6, for
`planguard robot check FILE --tip LINK`) are not built in: the simulator cannot drive them, and
they are read from disk like any other file.")]
    List,
    /// Write the built-in assets under DIR, for editing (an existing file with other content is
    /// left alone, and named).
    #[command(after_help = "\
Examples:
  planguard assets export my-assets
  planguard sim run --scenario my-assets/scenarios/ser.toml   # an edited copy

Every command that takes a scenario, task or robot file reads a relative path under assets/
from the built-in copy when no such file exists where it runs, so an installed planguard works
from any folder. A file that exists always wins.")]
    Export {
        /// Output folder (created).
        dir: PathBuf,
    },
}

/// Runs `planguard assets`.
pub fn run(a: AssetsArgs) -> anyhow::Result<()> {
    match a.command {
        AssetsCommand::List => {
            for (rel, text) in planguard_sim::assets::FILES {
                println!("assets/{rel} ({} bytes)", text.len());
            }
        }
        AssetsCommand::Export { dir } => {
            let files = planguard_sim::assets::export(&dir)
                .map_err(|e| anyhow::anyhow!("exporting the assets into {}: {e}", dir.display()))?;
            println!("wrote {} files under {}", files.len(), dir.display());
        }
    }
    Ok(())
}

//! `deckland-fly`: the flight binary for a companion computer. It flies the onboard application
//! against a MAVLink autopilot, a ground station and a camera, configured by one onboard file
//! (`deckland onboard-config SCENARIO > onboard.toml`), and carries no simulator: it links
//! `deckland-onboard` and `deckland-flight` only. Fault drills (`--faults`) need `deckland fly`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use deckland_onboard::app::fly::{FlyOptions, OnboardFile, fly};

#[derive(Debug, Parser)]
#[command(
    name = "deckland-fly",
    version,
    about = "Flies deckland's onboard application"
)]
struct Args {
    /// The onboard file: the flight setup, `[onboard]` links and `[supervision]` policies
    /// (`deckland onboard-config SCENARIO` writes one).
    #[arg(long)]
    setup: PathBuf,
    #[command(flatten)]
    options: FlyOptions,
}

fn main() -> ExitCode {
    let args = Args::parse();
    tracing_subscriber_init();
    let run = || -> anyhow::Result<()> {
        let f = OnboardFile::read(&args.setup)?;
        fly(&f.setup, f.onboard, f.supervision, &args.options, None)
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Logs to stderr at `info` (`RUST_LOG` overrides), as `deckland` does.
fn tracing_subscriber_init() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

//! Stages one FMU package (see `deckland_fmu::package`); `ci/fmu` zips it.
//!
//! Usage: `deckland-fmu-files [--fmi3] flight|ship|vehicle RESOURCE LIBRARY STAGE_DIR [README]`
//! where RESOURCE is `deckland flight-config` output (flight) or `deckland scenario-config`
//! output (ship, vehicle).

use std::path::Path;

use deckland_fmu::kind::FmuKind;

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let fmi3 = args.iter().any(|a| a == "--fmi3");
    args.retain(|a| a != "--fmi3");
    let usage = "usage: deckland-fmu-files [--fmi3] flight|ship|vehicle RESOURCE LIBRARY STAGE_DIR [README]";
    if !(4..=5).contains(&args.len()) {
        eprintln!("{usage}");
        std::process::exit(2);
    }
    let Some(kind) = FmuKind::from_name(&args[0]) else {
        eprintln!("unknown FMU `{}`\n{usage}", args[0]);
        std::process::exit(2);
    };
    let readme = args.get(4).map(Path::new);
    if let Err(e) = deckland_fmu::package::stage(
        kind,
        fmi3,
        Path::new(&args[1]),
        Path::new(&args[2]),
        readme,
        Path::new(&args[3]),
    ) {
        eprintln!("{e}");
        std::process::exit(1);
    }
}

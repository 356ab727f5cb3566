//! Writes the FMU's `modelDescription.xml` (FMI 2.0, or 3.0 with `--fmi3`) for the flight
//! configuration in `FLIGHT_TOML` (which `ci/fmu` also packs as `resources/flight.toml`).
//!
//! Usage: `deckland-fmu-files [--fmi3] FLIGHT_TOML OUT_XML`

fn main() {
    let mut args: Vec<String> = std::env::args().collect();
    let fmi3 = args.iter().any(|a| a == "--fmi3");
    args.retain(|a| a != "--fmi3");
    if args.len() != 3 {
        eprintln!("usage: deckland-fmu-files [--fmi3] FLIGHT_TOML OUT_XML");
        std::process::exit(2);
    }
    let dir = std::path::Path::new(&args[1])
        .parent()
        .unwrap_or(std::path::Path::new("."));
    let cfg = match deckland_fmu::fmi2::load_config(dir) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    let xml = if fmi3 {
        deckland_fmu::xml::model_description_fmi3(&cfg)
    } else {
        deckland_fmu::xml::model_description(&cfg)
    };
    if let Err(e) = std::fs::write(&args[2], xml) {
        eprintln!("{}: {e}", args[2]);
        std::process::exit(1);
    }
}

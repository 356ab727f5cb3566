//! Writes the FMU's `modelDescription.xml` for the flight configuration in `FLIGHT_TOML`
//! (which `ci/fmu` also packs as `resources/flight.toml`).
//!
//! Usage: `deckland-fmu-files FLIGHT_TOML OUT_XML`

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: deckland-fmu-files FLIGHT_TOML OUT_XML");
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
    if let Err(e) = std::fs::write(&args[2], deckland_fmu::xml::model_description(&cfg)) {
        eprintln!("{}: {e}", args[2]);
        std::process::exit(1);
    }
}

//! The command line: `deckland sim`, `campaign`, `report`, `forecast`, `replay`, `fly`, `sitl`,
//! `detect`, `margins`, the configuration dumps and checks, and `scenarios`
//! (`deckland --help` lists each with its options).

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};

use crate::config::{self, DEFAULT_SCENARIO};
use crate::sim;
use deckland_flight::vision::DetectorConfig;
use deckland_world::scenario::CameraModel;
use deckland_world::vehicle::InnerLoop;

#[derive(Debug, Parser)]
#[command(
    name = "deckland",
    version,
    about = "Vision-based landing of a multirotor on a moving deck"
)]
pub struct Cli {
    /// Log line format (on stderr). The level filter comes from `RUST_LOG` (default `info`).
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LogFormat {
    Text,
    Json,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fly one simulated landing; write summary.json and timeseries.csv.
    Sim(SimArgs),
    /// Fly many landings through the actors, optionally with random faults; write campaign.json.
    Campaign(CampaignArgs),
    /// Draw the figures of a run directory (`sim`) or a campaign directory (`campaign`, with
    /// `--series` for the per-run figures) as PNG, and write report.md embedding them with a
    /// table of the outcomes.
    Report {
        /// A run directory (summary.json, timeseries.csv) or a campaign directory
        /// (campaign.json, series/).
        dir: PathBuf,
        /// Output directory (created if missing) [DIR/report].
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Print the random fault plan a campaign run with this seed gets (TOML, for `sim --faults`).
    FaultPlan {
        /// The run's seed (see `per_run` in campaign.json).
        #[arg(long)]
        seed: u64,
    },
    /// Run the simulated world behind a PX4-like MAVLink autopilot (loopback UDP) with a camera
    /// frame stream (TCP), in real time, for `deckland fly`; writes summary.json at the end.
    Sitl(SitlArgs),
    /// Fly the onboard application in real time against a MAVLink autopilot and ground station.
    Fly(FlyArgs),
    /// Run the light detector on an image or a video; print the detections, optionally write
    /// an annotated image (to tune the thresholds on real frames).
    Detect(DetectArgs),
    /// Print the flight side's configuration of a scenario as TOML (the FMU's
    /// `resources/flight.toml`).
    FlightConfig {
        /// A TOML scenario file or a built-in scenario name.
        #[arg(default_value = DEFAULT_SCENARIO)]
        scenario: String,
    },
    /// Print what the flight binary `deckland-fly` flies with, from a scenario, as one TOML
    /// file: the flight side's setup, `[onboard]` and `[supervision]`.
    OnboardConfig {
        /// A TOML scenario file or a built-in scenario name.
        #[arg(default_value = DEFAULT_SCENARIO)]
        scenario: String,
    },
    /// Print a scenario, resolved (bases merged), as one TOML file (the world FMUs'
    /// `resources/scenario.toml`).
    ScenarioConfig {
        /// A TOML scenario file or a built-in scenario name.
        #[arg(default_value = DEFAULT_SCENARIO)]
        scenario: String,
    },
    /// Re-run the flight stack (estimator, guidance, control) on a flight log's IMU samples,
    /// detections and guidance inputs, and check that it gives the logged estimates and commands
    /// bit for bit. Exits non-zero at the first difference.
    Replay {
        /// A `flight.mcap` written by `deckland sim` or `deckland fly`.
        log: PathBuf,
        /// Replay with this scenario's flight configuration instead of the logged one (to see
        /// what a change would have flown; differences are then expected and not an error).
        #[arg(long)]
        config: Option<String>,
        /// Write the replayed ticks here (CSV: t, phase, command, estimate).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Stability margins of the closed loop on a scenario's vehicle: the flight core and the
    /// simulated vehicle linearised around a hover, the loop broken at each command channel
    /// (gain, phase and delay margins; see models/world/src/margins.rs).
    Margins {
        /// A TOML scenario file or a built-in scenario name.
        #[arg(default_value = DEFAULT_SCENARIO)]
        scenario: String,
        /// Also write the margins and the frequency responses here (JSON).
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// The deck-motion forecast against the simulated truth: hover (autonomy off) per sea state
    /// and seed while the commit decision's predictor runs, and score each channel's forecast
    /// (heave, roll, pitch) at each horizon; writes forecast.json (`deckland report` draws it).
    Forecast(ForecastArgs),
    /// List the built-in scenarios.
    Scenarios,
    /// Load and validate a scenario file (or a built-in name).
    CheckConfig {
        /// A TOML scenario file or a built-in scenario name.
        file: String,
    },
}

#[derive(Debug, clap::Args)]
pub struct ForecastArgs {
    /// A scenario with an irregular-sea deck and `[phases.commit]` (its predictor is checked).
    #[arg(long, default_value = "full-scale-commit")]
    pub scenario: String,
    /// Significant wave heights, m (the scenario's if none).
    #[arg(long, value_delimiter = ',')]
    pub hs: Vec<f64>,
    /// The peak period from each significant height, Tp = 5.0·√Hs s (Pierson–Moskowitz).
    #[arg(long)]
    pub tp_from_hs: bool,
    /// Forecast horizons, s.
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0])]
    pub horizons: Vec<f64>,
    /// Flights per sea (seeds `seed·100000 + k`).
    #[arg(long, default_value_t = 4)]
    pub seeds: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Hover length, s.
    #[arg(long, default_value_t = 300.0)]
    pub duration: f64,
    /// First forecast checked, s (the predictor needs its history first).
    #[arg(long, default_value_t = 100.0)]
    pub start: f64,
    /// Forecasts checked this often, s.
    #[arg(long, default_value_t = 0.5)]
    pub every: f64,
    /// Output directory (created if missing).
    #[arg(long, default_value = "out/forecast")]
    pub out: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// Built-in scenario name or path to a TOML scenario file.
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Seed of every random stream of the run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory (created if missing).
    #[arg(long, default_value = "out/sim")]
    pub out: PathBuf,
    /// Which runner flies: the actor application in virtual time, or the lockstep loop.
    #[arg(long, value_enum, default_value_t = sim::Runner::Actors)]
    pub runner: sim::Runner,
    /// A fault plan (TOML) to inject.
    #[arg(long)]
    pub faults: Option<PathBuf>,
    /// Simulated camera: rendered images through the OpenCV pipeline, or geometric pixel
    /// centroids (fast).
    #[arg(long, default_value = "rendered", value_parser = parse_camera)]
    pub camera: CameraModel,
}

fn parse_camera(s: &str) -> Result<CameraModel, String> {
    s.parse()
}

fn parse_inner_loop(s: &str) -> Result<InnerLoop, String> {
    match s {
        "rate-loop" => Ok(InnerLoop::RateLoop),
        "attitude-lag" => Ok(InnerLoop::AttitudeLag),
        _ => Err(format!("`{s}`: expected rate-loop or attitude-lag")),
    }
}

#[derive(Debug, clap::Args)]
pub struct SitlArgs {
    /// Built-in scenario name or path to a TOML scenario file.
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    pub scenario: String,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// MAVLink endpoint of the simulated autopilot (`udpin:` answers the first peer heard).
    #[arg(long, default_value = "udpin:127.0.0.1:14540")]
    pub mavlink: String,
    /// Where the camera frame stream listens (TCP).
    #[arg(long, default_value = "127.0.0.1:5600")]
    pub camera: String,
    /// Normalised thrust that hovers the vehicle.
    #[arg(long, default_value_t = 0.5)]
    pub hover_thrust: f64,
    #[arg(long, default_value = "out/sitl")]
    pub out: PathBuf,
}

/// `deckland fly`'s options; each overrides the `[onboard]` table of `--config` (whose
/// defaults are in brackets).
#[derive(Debug, clap::Args)]
pub struct FlyArgs {
    #[command(flatten)]
    pub options: deckland_onboard::app::fly::FlyOptions,
    /// The flight configuration: a scenario file or built-in name (its vehicle, markers,
    /// camera, estimator, guidance, control, phases, vision, supervision and onboard tables).
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    pub config: String,
    /// A fault plan (TOML) of actor faults, times in seconds since start: tests the failsafes
    /// against a real (or simulated) autopilot.
    #[arg(long)]
    pub faults: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct DetectArgs {
    /// An image (PNG, PGM, JPEG, …) or a video file (AVI, MP4, …).
    pub input: PathBuf,
    /// OpenCV calibration file (YAML or XML with camera_matrix, distortion_coefficients,
    /// image_width, image_height); without one, an ideal 60° pinhole.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Write the image (for a video, its last frame) with the detections drawn.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Detector settings: a TOML file with a `[vision]` table, or a scenario file or name whose
    /// `[vision]` table is used (default: the built-in defaults).
    #[arg(long)]
    pub config: Option<String>,
    /// Binarisation threshold, DN (overrides the config).
    #[arg(long)]
    pub threshold: Option<u8>,
    /// Smallest blob, px (overrides the config).
    #[arg(long)]
    pub min_area: Option<f64>,
    /// Largest blob, px (overrides the config).
    #[arg(long)]
    pub max_area: Option<f64>,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct CampaignArgs {
    #[command(subcommand)]
    pub command: Option<CampaignCommand>,
    /// Built-in scenario name or path to a TOML scenario file.
    #[arg(long, default_value = DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Number of runs.
    #[arg(long, default_value_t = 100)]
    pub runs: u64,
    /// `random` (a random fault plan per run), `none`, or a fault plan file for every run.
    #[arg(long, default_value = "none")]
    pub faults: String,
    /// Campaign seed: run i flies seed `seed·100000 + i`.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory (created if missing).
    #[arg(long, default_value = "out/campaign")]
    pub out: PathBuf,
    /// Parallel jobs (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Index of the first run (runs `first..first+runs`), to repeat or split a campaign.
    #[arg(long, default_value_t = 0)]
    pub first: u64,
    /// Fly only shard I of N (1-based; a contiguous block of the runs), e.g. a cluster array
    /// job's index; `deckland campaign merge` joins the shards' directories.
    #[arg(long)]
    pub shard: Option<String>,
    /// The actor application in virtual time (fault plans can target actors), or the lockstep
    /// loop (sensor faults only; faster).
    #[arg(long, value_enum, default_value = "actors")]
    pub runner: crate::sim::Runner,
    /// An envelope sweep: the campaign's runs in every cell of deck-motion amplitude × period ×
    /// mean wind; writes sweep.json and sweep.md (a table per cell).
    #[arg(long)]
    pub sweep: bool,
    /// Sweep: deck-motion amplitude factors.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub amplitudes: Vec<f64>,
    /// Sweep: deck-motion period factors.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub periods: Vec<f64>,
    /// Sweep: mean wind speeds, m/s (the air moving north).
    #[arg(long, value_delimiter = ',', default_value = "0")]
    pub winds: Vec<f64>,
    /// Sweep: the vehicle's inner loops (`rate-loop`, `attitude-lag`); the scenario's if none.
    #[arg(long, value_delimiter = ',', value_parser = parse_inner_loop)]
    pub inner_loops: Vec<InnerLoop>,
    /// Sweep: attitude time constants, s; the scenario's if none.
    #[arg(long, value_delimiter = ',')]
    pub tau_attitudes: Vec<f64>,
    /// Sweep: command delays, s; the scenario's if none.
    #[arg(long, value_delimiter = ',')]
    pub delays: Vec<f64>,
    /// Sweep: gyro vibration, rad/s per sample; the scenario's if none.
    #[arg(long, value_delimiter = ',')]
    pub vibrations: Vec<f64>,
    /// Sweep (irregular-sea decks): wave directions, deg from the bow (0 head, 90 beam, 135
    /// quartering); the scenario's if none.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub wave_directions: Vec<f64>,
    /// Sweep (irregular-sea decks): ship speeds, m/s; the scenario's if none.
    #[arg(long, value_delimiter = ',')]
    pub ship_speeds: Vec<f64>,
    /// Sweep (irregular-sea decks): the peak period from each cell's significant height as in a
    /// fully developed sea, Tp = 5.0·√Hs s (Pierson–Moskowitz), which `--periods` then scales.
    #[arg(long)]
    pub tp_from_hs: bool,
    /// Simulated camera: geometric pixel centroids (fast), or rendered images through the
    /// OpenCV pipeline.
    #[arg(long, default_value = "geometric", value_parser = parse_camera)]
    pub camera: CameraModel,
    /// Record every run and write its time series, thinned to 10 Hz (the columns of
    /// timeseries.csv), to OUT/series/run-NNNNNN.csv, for `deckland report`.
    #[arg(long)]
    pub series: bool,
}

/// Installs the tracing subscriber: `RUST_LOG`-style filter, text or JSON lines on stderr.
pub fn init_tracing(format: LogFormat) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let ansi = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(ansi);
    // A second initialisation (tests) is not an error worth reporting.
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}

/// Runs one parsed command line.
#[derive(Debug, clap::Subcommand)]
pub enum CampaignCommand {
    /// Join the outputs (campaign.json, runs.csv) of a campaign's shards into the whole
    /// campaign's.
    Merge {
        /// The shards' output directories.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory (created if missing).
        #[arg(long, default_value = "out/campaign")]
        out: PathBuf,
    },
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Sim(args) => run_sim(&args),
        Command::Detect(args) => run_detect(&args),
        Command::Sitl(args) => run_sitl(&args),
        Command::Fly(args) => run_fly(&args),
        Command::Campaign(args) => {
            if let Some(CampaignCommand::Merge { dirs, out }) = &args.command {
                let c = crate::campaign::merge(dirs)?;
                let path = crate::campaign::write(out, &c)?;
                let copied = crate::campaign::merge_series(dirs, &c, out)?;
                if copied > 0 {
                    println!(
                        "copied {copied} run series to {}",
                        out.join("series").display()
                    );
                }
                println!("{}", crate::campaign::human(&c));
                println!("wrote {}", path.display());
                return Ok(());
            }
            let mut loaded = config::load(&args.scenario)?;
            loaded.scenario.sim.camera = args.camera;
            let faults = crate::campaign::FaultChoice::parse(&args.faults)?;
            let series_dir = args.series.then(|| args.out.join("series"));
            let shard = args
                .shard
                .as_deref()
                .map(crate::campaign::Shard::parse)
                .transpose()?;
            let spec = crate::campaign::CampaignSpec {
                scenario: &loaded.scenario,
                supervision: &loaded.supervision,
                faults: &faults,
                seed: args.seed,
                first: args.first,
                runs: args.runs,
                shard,
                jobs: args.jobs,
                runner: args.runner,
                progress: true,
                series: series_dir.as_deref(),
            };
            if args.sweep {
                let axes = crate::campaign::SweepAxes {
                    amplitudes: args.amplitudes.clone(),
                    periods: args.periods.clone(),
                    winds: args.winds.clone(),
                    inner_loops: args.inner_loops.clone(),
                    tau_attitudes: args.tau_attitudes.clone(),
                    delays: args.delays.clone(),
                    vibrations: args.vibrations.clone(),
                    wave_directions: args.wave_directions.clone(),
                    ship_speeds: args.ship_speeds.clone(),
                    tp_from_hs: args.tp_from_hs,
                };
                let s = crate::campaign::sweep(&spec, &axes)?;
                let path = crate::campaign::write_sweep(&args.out, &s)?;
                print!("{}", crate::campaign::sweep_table(&s));
                println!("wrote {} ({:.1} s)", path.display(), s.wall_s);
                return Ok(());
            }
            let c = crate::campaign::run(&spec)?;
            let path = crate::campaign::write(&args.out, &c)?;
            println!("{}", crate::campaign::human(&c));
            println!("wrote {}", path.display());
            Ok(())
        }
        Command::Report { dir, out } => {
            let out = out.unwrap_or_else(|| dir.join("report"));
            let w = crate::report::report(&dir, &out)?;
            for f in &w.figures {
                println!("wrote {}", f.display());
            }
            println!("wrote {}", w.markdown.display());
            Ok(())
        }
        Command::FaultPlan { seed } => {
            let plan = deckland_world::faults::random_plan(seed, &Default::default());
            print!("{}", toml::to_string(&plan)?);
            Ok(())
        }
        Command::FlightConfig { scenario } => {
            let loaded = config::load(&scenario)?;
            print!("{}", toml::to_string(&loaded.scenario.flight_config())?);
            Ok(())
        }
        Command::OnboardConfig { scenario } => {
            let loaded = config::load(&scenario)?;
            let file = deckland_onboard::app::fly::OnboardFile {
                setup: config::flight_setup(&loaded.scenario),
                onboard: loaded.onboard.clone(),
                supervision: loaded.supervision.clone(),
            };
            print!("{}", toml::to_string(&file)?);
            Ok(())
        }
        Command::ScenarioConfig { scenario } => {
            let loaded = config::load(&scenario)?;
            print!("{}", toml::to_string(&loaded.scenario)?);
            Ok(())
        }
        Command::Replay { log, config, out } => {
            crate::replay::run(&log, config.as_deref(), out.as_deref())
        }
        Command::Forecast(a) => {
            let sc = config::load_scenario(&a.scenario)?;
            let r = crate::forecast::run(&crate::forecast::ForecastSpec {
                scenario: &sc,
                hs: &a.hs,
                tp_from_hs: a.tp_from_hs,
                seeds: a.seeds,
                seed: a.seed,
                plan: deckland_world::forecast_check::CheckPlan {
                    horizons: a.horizons.clone(),
                    start: a.start,
                    duration: a.duration,
                    every: a.every,
                },
            })?;
            let path = crate::forecast::write(&a.out, &r)?;
            println!("RMS forecast error as a share of the channel's RMS (of assuming no motion):");
            print!("{}", crate::forecast::table(&r));
            println!("wrote {}", path.display());
            Ok(())
        }
        Command::Margins { scenario, json } => {
            use deckland_world::margins::{Channel, default_amplitude, loop_margins};
            let sc = config::load_scenario(&scenario)?;
            println!(
                "loop margins of `{}` ({} inner loop, τ {} s, delay {} ms), broken at the \
                 autopilot's input:",
                sc.name,
                sc.vehicle.inner_loop.name(),
                sc.vehicle.tau_attitude,
                1e3 * sc.vehicle.command_delay_s
            );
            let mut all = Vec::new();
            for ch in Channel::ALL {
                let m = loop_margins(&sc, ch, default_amplitude(&sc, ch))
                    .with_context(|| format!("{}: the {} loop", sc.name, ch.name()))?;
                println!(
                    "  {:<6} crossover {:6.2} rad/s  gain margin {:5.1} dB (lower {:5.1} dB)  \
                     phase margin {:5.1}°  delay margin {:5.0} ms",
                    ch.name(),
                    m.crossover_rad_s,
                    m.gain_margin_db,
                    m.lower_gain_margin_db,
                    m.phase_margin_deg,
                    1e3 * m.delay_margin_s
                );
                all.push(m);
            }
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&all)? + "\n")
                    .with_context(|| format!("cannot write {}", p.display()))?;
                println!("wrote {}", p.display());
            }
            Ok(())
        }
        Command::Scenarios => {
            for b in config::builtins() {
                let kind = if b.is_scenario() { "scenario" } else { "base" };
                println!(
                    "{:<18} {:<9} {:<40} {}",
                    b.name,
                    kind,
                    b.path,
                    b.description()
                );
            }
            Ok(())
        }
        Command::CheckConfig { file } => {
            let loaded = config::load(&file)?;
            println!(
                "ok: {} (scenario `{}`; files: {})",
                file,
                loaded.scenario.name,
                loaded.files.join(" <- ")
            );
            for w in config::layout_warnings(&loaded.scenario) {
                println!("warning: {w}");
            }
            Ok(())
        }
    }
}

fn run_sim(args: &SimArgs) -> anyhow::Result<()> {
    let mut loaded = config::load(&args.scenario)?;
    loaded.scenario.sim.camera = args.camera;
    let sc = &loaded.scenario;
    tracing::info!(scenario = %sc.name, seed = args.seed, files = %loaded.files.join(" <- "), "flying");
    for w in config::layout_warnings(sc) {
        tracing::warn!("{w}");
    }
    let started = std::time::Instant::now();
    let faults = match &args.faults {
        Some(p) => sim::load_faults(p)?,
        None => Default::default(),
    };
    let opts = deckland_world::runner::RunOptions {
        seed: args.seed,
        record: true,
        keep_commands: false,
    };
    let flown = sim::fly_runner(sc, opts, args.runner, &faults, &loaded.supervision)?;
    let result = &flown.result;
    tracing::info!(
        wall_s = started.elapsed().as_secs_f64(),
        sim_s = result.summary.sim_time,
        outcome = %deckland_onboard::flightlog::tag(&result.summary.outcome),
        "run finished"
    );
    let header = deckland_onboard::flightlog::LogHeader {
        program: "sim",
        scenario: sc.name.clone(),
        seed: Some(args.seed),
        runner: deckland_onboard::flightlog::tag(&args.runner),
        flight: Some(sc.flight_config()),
    };
    let written = sim::write_outputs(&args.out, result, header, &faults, &flown.supervision)
        .with_context(|| format!("cannot write the outputs into {}", args.out.display()))?;
    print!("{}", sim::human_summary(&result.summary));
    println!(
        "wrote {}, {} ({} rows) and {} ({} messages)",
        written.summary.display(),
        written.timeseries.display(),
        written.rows,
        written.log.display(),
        written.log_messages
    );
    Ok(())
}

fn run_detect(args: &DetectArgs) -> anyhow::Result<()> {
    let mut cfg = match &args.config {
        None => DetectorConfig::default(),
        Some(c) => config::load_vision(c)?,
    };
    if let Some(t) = args.threshold {
        cfg.threshold_dn = t;
    }
    if let Some(a) = args.min_area {
        cfg.min_area_px = a;
    }
    if let Some(a) = args.max_area {
        cfg.max_area_px = a;
    }
    cfg.validate().map_err(anyhow::Error::msg)?;
    let intrinsics = args
        .calibration
        .as_deref()
        .map(deckland_onboard::sensing::calibration::read)
        .transpose()?;
    let detections =
        deckland_onboard::sensing::detect_file(&args.input, intrinsics, cfg, args.out.as_deref())?;
    for d in &detections {
        if args.json {
            println!("{}", serde_json::to_string(d)?);
            continue;
        }
        let status = d.rejected.as_deref().unwrap_or("ok");
        println!(
            "frame {} t={:.3}s {}x{}: {} lights ({} contours, {} rejected by area, {} by shape, \
             {} over the cap) {status}",
            d.frame,
            d.t_capture,
            d.width,
            d.height,
            d.lights.len(),
            d.counts.contours,
            d.counts.rejected_area,
            d.counts.rejected_shape,
            d.counts.dropped_over_cap,
        );
        for (k, l) in d.lights.iter().enumerate() {
            println!(
                "  {k:>2}  px ({:8.3}, {:8.3})  az {:8.3}°  dep {:8.3}°  area {:6.1}  flux {:9.1}",
                l.pixel[0], l.pixel[1], l.bearing_deg[0], l.bearing_deg[1], l.area_px, l.flux
            );
        }
    }
    if let Some(p) = &args.out {
        println!("wrote {}", p.display());
    }
    Ok(())
}

fn run_sitl(args: &SitlArgs) -> anyhow::Result<()> {
    if !(args.hover_thrust > 0.0 && args.hover_thrust < 1.0) {
        anyhow::bail!(
            "--hover-thrust {}: must be a normalised thrust in (0, 1)",
            args.hover_thrust
        );
    }
    let loaded = config::load(&args.scenario)?;
    let o = crate::sitl::SitlOptions {
        mavlink: args.mavlink.parse().map_err(anyhow::Error::msg)?,
        camera: args
            .camera
            .parse()
            .map_err(|e| anyhow::anyhow!("--camera {}: {e}", args.camera))?,
        seed: args.seed,
        hover_thrust: args.hover_thrust,
    };
    let (result, stats) = crate::sitl::run_sitl(&loaded.scenario, &o)?;
    let header = deckland_onboard::flightlog::LogHeader {
        program: "sitl",
        scenario: loaded.scenario.name.clone(),
        seed: Some(args.seed),
        runner: "sitl".into(),
        flight: None,
    };
    let written = sim::write_outputs(&args.out, &result, header, &Default::default(), &[])?;
    print!("{}", sim::human_summary(&result.summary));
    println!(
        "sitl: {} setpoints, {} failsafe holds, {} hold commands, {} frames sent ({} dropped)",
        stats.setpoints,
        stats.failsafe_holds,
        stats.hold_commands,
        stats.frames_sent,
        stats.frames_dropped
    );
    println!("wrote {}", written.summary.display());
    Ok(())
}

fn run_fly(args: &FlyArgs) -> anyhow::Result<()> {
    let loaded = config::load(&args.config)?;
    let injected = match &args.faults {
        Some(p) => {
            let plan = sim::load_faults(p)?;
            if plan.faults.iter().any(|f| !f.target.is_actor()) {
                anyhow::bail!(
                    "{}: fly takes actor faults only (sensor faults need the simulator)",
                    p.display()
                );
            }
            crate::simulated::faults::shared(&plan).map(|faults| {
                deckland_onboard::app::onboard::InjectedFaults {
                    faults,
                    logged: crate::simulated::faults::logged(&plan),
                }
            })
        }
        None => None,
    };
    let setup = config::flight_setup(&loaded.scenario);
    deckland_onboard::app::fly::fly(
        &setup,
        loaded.onboard.clone(),
        loaded.supervision.clone(),
        &args.options,
        injected,
    )
}

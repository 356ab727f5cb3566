//! Flying the onboard application from a configuration and the command line's overrides: what
//! `deckland fly` (configured by a scenario file) and the flight binary `deckland-fly`
//! (configured by an onboard file, `deckland onboard-config` writes one) share.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::{Deserialize, Serialize};

use super::onboard::{FlightSetup, InjectedFaults, OnboardConfig, OnboardOptions, run_onboard};
use super::supervision::SupervisionConfig;
use crate::links::autopilot::AutopilotLinkConfig;

/// The link, camera and log options of a flight, each overriding its configuration.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct FlyOptions {
    /// The autopilot: udpin:/udpout:/udp:HOST:PORT or serial:PATH:BAUD
    /// [udpout:127.0.0.1:14540].
    #[arg(long)]
    pub autopilot: Option<String>,
    /// The ground station's endpoint (`udpin:` waits for it) [udpin:127.0.0.1:14550].
    #[arg(long)]
    pub gcs: Option<String>,
    /// `tcp:HOST:PORT` (the sitl frame stream), a V4L2 device (`/dev/video0`), a video file, or
    /// `none` [tcp:127.0.0.1:5600].
    #[arg(long)]
    pub camera: Option<String>,
    /// Signing key file of the ground-station link (32 bytes, 64 hex digits or a passphrase).
    #[arg(long)]
    pub gcs_key: Option<PathBuf>,
    /// Normalised thrust that hovers the vehicle [0.5].
    #[arg(long)]
    pub hover_thrust: Option<f64>,
    /// Stop after this many seconds (default: once landed).
    #[arg(long)]
    pub duration: Option<f64>,
    /// The flight log (MCAP) to write.
    #[arg(long, default_value = "out/fly/flight.mcap")]
    pub log: PathBuf,
    /// Watchdog: hold when no command has left for this long, s [0.15]. Over a real link the
    /// IMU stream has gaps (loss, latency spikes), so it is looser than in simulation.
    #[arg(long)]
    pub command_timeout: Option<f64>,
    /// Watchdog: hold when a command flew on an estimate older than this, s [0.25].
    #[arg(long)]
    pub estimate_timeout: Option<f64>,
}

/// What the flight binary flies with, in one TOML file: the flight side's setup, the
/// `[onboard]` links and the `[supervision]` policies.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnboardFile {
    pub setup: FlightSetup,
    #[serde(default)]
    pub onboard: OnboardConfig,
    #[serde(default)]
    pub supervision: SupervisionConfig,
}

impl OnboardFile {
    /// Reads `path`; errors name the file, the key and the reason. A relative `gcs_key` is
    /// taken relative to the file.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut f: OnboardFile =
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        if let Some(k) = f.onboard.gcs_key.as_mut()
            && k.is_relative()
        {
            *k = path.parent().unwrap_or(Path::new("")).join(&*k);
        }
        f.supervision
            .validate()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(f)
    }
}

/// Flies `setup` with the links of `on` (overridden by `args`) under `supervision`, until
/// landed or `args.duration`: prints the flight's report, then where the log went.
pub fn fly(
    setup: &FlightSetup,
    mut on: OnboardConfig,
    mut supervision: SupervisionConfig,
    args: &FlyOptions,
    injected: Option<InjectedFaults>,
) -> anyhow::Result<()> {
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        anyhow::bail!("--duration {d}: must be a finite, positive number of seconds");
    }
    if let Some(v) = &args.autopilot {
        on.autopilot = v.clone();
    }
    if let Some(v) = &args.gcs {
        on.gcs = v.clone();
    }
    if let Some(v) = &args.camera {
        on.camera = v.clone();
    }
    if let Some(v) = &args.gcs_key {
        on.gcs_key = Some(v.clone());
    }
    if let Some(v) = args.hover_thrust {
        on.hover_thrust = v;
    }
    if let Some(v) = args.command_timeout {
        on.command_timeout_s = v;
    }
    if let Some(v) = args.estimate_timeout {
        on.estimate_timeout_s = v;
    }
    on.validate().map_err(|e| anyhow::anyhow!("options: {e}"))?;
    // The mass is the setup's (`run_onboard` sets it).
    let link = AutopilotLinkConfig {
        hover_thrust: on.hover_thrust,
        imu_rate_hz: setup.imu_rate_hz,
        ..Default::default()
    };
    let o = OnboardOptions {
        autopilot: on.autopilot.parse().map_err(anyhow::Error::msg)?,
        gcs: on.gcs.parse().map_err(anyhow::Error::msg)?,
        camera: on.camera.parse().map_err(anyhow::Error::msg)?,
        gcs_key: on.gcs_key.clone(),
        link,
        duration: args.duration,
        log: Some(args.log.clone()),
    };
    supervision.command_timeout_s = on.command_timeout_s;
    supervision.estimate_timeout_s = on.estimate_timeout_s;
    // The log's place is checked before flying, not found wanting after the flight.
    if let Some(dir) = args.log.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let flown = run_onboard(setup, &supervision, &o, injected)?;
    // The report first: a failed log must not lose it too.
    println!("{}", serde_json::to_string_pretty(&flown.report)?);
    if let Some(r) = flown.log {
        let n = r.with_context(|| format!("flight log {}", args.log.display()))?;
        eprintln!("wrote {} ({n} messages)", args.log.display());
    }
    Ok(())
}

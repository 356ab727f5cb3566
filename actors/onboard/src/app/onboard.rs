//! The onboard application in real time (`deckland fly`): the flight actors of
//! [`super::start_flight`] wired to a MAVLink autopilot, a MAVLink ground station and a camera
//! instead of the simulated world.
//!
//! ```text
//! autopilot ⇄ UDP ⇄ [rx thread] → autopilot-bridge ─ImuMsg→ imu-source → …
//!                                      ▲ CommandMsg ◄── autopilot-link ◄── control / watchdog
//! ground station ⇄ UDP ⇄ [rx thread] → gcs-bridge ─OperatorMsg→ ground-station-link
//!                                      ▲ TickLogMsg (telemetry) ◄── flight-log
//! camera → [capture thread] ─CameraFrameMsg→ camera-source → vision → estimator
//! ```
//!
//! Each receive thread reads one datagram at a time and hands the decoded messages to its
//! bridge actor; the bridges own the protocol components ([`crate::links::autopilot`],
//! [`crate::links::gcs`]) and send through a second handle on the same socket.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use actix::prelude::*;
use anyhow::Context as _;
use serde::Serialize;

use deckland_flight::camera::{BearingTracker, Intrinsics};
use deckland_flight::phases::{Phase, PhaseEvent};
use deckland_flight::vision::{CameraFrame, DetectorConfig, ImageFrame};
use deckland_flight::{FlightConfig, FlightCore};

use super::child::Clock;
use super::flight::{FlightLogActor, NoRecorder};
use super::messages::*;
use super::supervision::{SupervisionConfig, install_quiet_panic_hook};
use super::{Configure, FlightActors, start_flight};
use crate::faults::SharedFaults;
use crate::flightlog::LoggedFault;
use crate::links::autopilot::{
    AutopilotEvent, AutopilotLink, AutopilotLinkConfig, AutopilotLinkStats,
};
use crate::links::codec::{CodecStats, Encoder, Received, Signing, UnknownCommand};
use crate::links::frames::read_frame;
use crate::links::gcs::{GcsLink, GcsLinkStats};
use crate::links::{AnyDecoder, Link, LinkAddress};

/// Where frames come from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CameraSource {
    /// A V4L2 device or a video file, through OpenCV.
    Video(String),
    /// The TCP frame stream of `deckland sitl`.
    Stream(SocketAddr),
    None,
}

impl std::str::FromStr for CameraSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if let Some(a) = s.strip_prefix("tcp:") {
            return a
                .parse()
                .map(CameraSource::Stream)
                .map_err(|e| format!("{s:?}: {e}"));
        }
        if s == "none" {
            return Ok(CameraSource::None);
        }
        Ok(CameraSource::Video(s.to_string()))
    }
}

/// The `[onboard]` table of a configuration file: how `deckland fly` reaches the autopilot,
/// the ground station and the camera. Command-line options override it.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnboardConfig {
    /// `udpin:`/`udpout:`/`udp:HOST:PORT` or `serial:PATH:BAUD`.
    pub autopilot: String,
    pub gcs: String,
    /// `tcp:HOST:PORT` (the sitl frame stream), `/dev/videoN`, a video file, or `none`.
    pub camera: String,
    /// Signing key file of the ground-station link, relative to the configuration file that
    /// names it; absent: unsigned.
    pub gcs_key: Option<PathBuf>,
    /// Normalised thrust (0–1) that hovers the vehicle.
    pub hover_thrust: f64,
    /// Watchdog timeouts over a real link, s (looser than in simulation: latency spikes).
    pub command_timeout_s: f64,
    pub estimate_timeout_s: f64,
}

impl Default for OnboardConfig {
    fn default() -> Self {
        OnboardConfig {
            autopilot: "udpout:127.0.0.1:14540".into(),
            gcs: "udpin:127.0.0.1:14550".into(),
            camera: "tcp:127.0.0.1:5600".into(),
            gcs_key: None,
            hover_thrust: 0.5,
            command_timeout_s: 0.15,
            estimate_timeout_s: 0.25,
        }
    }
}

impl OnboardConfig {
    /// Errors name the key and the reason.
    pub fn validate(&self) -> Result<(), String> {
        self.autopilot
            .parse::<LinkAddress>()
            .map_err(|e| format!("onboard.autopilot: {e}"))?;
        self.gcs
            .parse::<LinkAddress>()
            .map_err(|e| format!("onboard.gcs: {e}"))?;
        self.camera
            .parse::<CameraSource>()
            .map_err(|e| format!("onboard.camera: {e}"))?;
        if !(self.hover_thrust > 0.0 && self.hover_thrust < 1.0) {
            return Err(format!(
                "onboard.hover_thrust = {}: must be in (0, 1)",
                self.hover_thrust
            ));
        }
        for (k, v) in [
            ("command_timeout_s", self.command_timeout_s),
            ("estimate_timeout_s", self.estimate_timeout_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("onboard.{k} = {v}: must be finite and positive"));
            }
        }
        Ok(())
    }
}

/// What the onboard application flies with; the command line builds it from a scenario file.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightSetup {
    /// The configuration's name, for the log.
    pub name: String,
    pub flight: FlightConfig,
    /// The camera calibration the detector undistorts with.
    pub intrinsics: Intrinsics,
    /// The bearing tracker's gate, rad, and longest gap over which it forms rates, s.
    pub tracker_gate: f64,
    pub tracker_max_dt: f64,
    pub detector: DetectorConfig,
    pub vehicle_mass_kg: f64,
    /// The rate the autopilot is asked to stream its IMU at, Hz.
    pub imu_rate_hz: f64,
    /// From exposure to the frame's arrival, s (a video source's frames are stamped with it).
    pub camera_latency_s: f64,
}

/// Faults injected into the flight actors (times on the application's clock), to drill the
/// failsafes against a real autopilot link.
pub struct InjectedFaults {
    pub faults: SharedFaults,
    /// As the flight log records them.
    pub logged: Vec<LoggedFault>,
}

#[derive(Clone, Debug)]
pub struct OnboardOptions {
    pub autopilot: LinkAddress,
    pub gcs: LinkAddress,
    pub camera: CameraSource,
    /// Key file of the ground-station link's signing; `None`: unsigned.
    pub gcs_key: Option<PathBuf>,
    pub link: AutopilotLinkConfig,
    /// Stop after this long, s (`None`: until landed).
    pub duration: Option<f64>,
    /// The flight log (MCAP), streamed as the flight goes.
    pub log: Option<PathBuf>,
}

/// What a flight did, for the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct OnboardReport {
    pub final_phase: Option<String>,
    pub phases: Vec<(f64, String)>,
    pub autopilot: AutopilotLinkStats,
    pub autopilot_codec: CodecStats,
    pub gcs: GcsLinkStats,
    pub gcs_codec: CodecStats,
    pub frames: u64,
    pub bad_frames: u64,
    pub commands_sent: u64,
    pub estimator: deckland_flight::estimator::EstimatorStats,
    /// HIGHRES_IMU receive (datagram read) to handled (sample sent on), s.
    pub imu_latency_p50_s: Option<f64>,
    pub imu_latency_p99_s: Option<f64>,
}

type Shared<T> = Arc<Mutex<T>>;

#[derive(Message)]
#[rtype(result = "()")]
struct RxMsg {
    messages: Vec<Received>,
    /// COMMAND_LONGs whose command id the common dialect does not define.
    unknown_commands: Vec<UnknownCommand>,
    arrived: std::time::Instant,
}

/// Owns the autopilot protocol; turns its IMU into [`ImuMsg`] and commands into MAVLink.
struct AutopilotBridge {
    link: AutopilotLink,
    enc: Encoder,
    tx: Link,
    peer: Shared<Option<SocketAddr>>,
    buf: Vec<u8>,
    clock: Clock,
    imu: Recipient<ImuMsg>,
    guidance: Recipient<AutopilotStatusMsg>,
    offset: Shared<Option<f64>>,
    report: Shared<OnboardReport>,
    /// Signalled when the flight is over: landed, or the autopilot gone silent after touchdown
    /// (a simulator ends at contact).
    done: Shared<Option<tokio::sync::oneshot::Sender<()>>>,
    /// Seconds from a HIGHRES_IMU datagram's arrival to its sample leaving for the IMU source
    /// (percentiles taken once, when the flight ends).
    imu_latency: Shared<Vec<f64>>,
}

const MAX_LATENCIES: usize = 1 << 20;

impl AutopilotBridge {
    fn send(&mut self, m: &mavlink::dialects::common::MavMessage) {
        if let Some(p) = *self.peer.lock().expect("peer") {
            self.tx.set_peer(p);
        }
        self.enc.encode(m, &mut self.buf);
        if let Err(e) = self.tx.send(&self.buf) {
            tracing::warn!("autopilot link: send failed: {e}");
        }
    }
}

impl Actor for AutopilotBridge {
    type Context = Context<Self>;
    fn started(&mut self, ctx: &mut Context<Self>) {
        ctx.run_interval(Duration::from_millis(10), |a, _| {
            for m in a.link.periodic(a.clock.now()) {
                a.send(&m);
            }
            let mut r = a.report.lock().expect("report");
            r.autopilot = a.link.stats;
            let after_touchdown = matches!(r.final_phase.as_deref(), Some("touchdown" | "landed"));
            if a.link.state.link_lost
                && after_touchdown
                && let Some(d) = a.done.lock().expect("done").take()
            {
                tracing::info!("autopilot silent after touchdown: flight over");
                let _ = d.send(());
            }
        });
    }
}

impl Handler<RxMsg> for AutopilotBridge {
    type Result = ();
    fn handle(&mut self, m: RxMsg, _: &mut Context<Self>) {
        let now = self.clock.now();
        // An autopilot does not command its companion; unknown commands from it are only
        // counted (the codec's `unknown_commands`).
        for r in &m.messages {
            match self.link.on_message(now, r) {
                Some(AutopilotEvent::Imu(s)) => {
                    self.imu.do_send(ImuMsg(s));
                    let mut l = self.imu_latency.lock().expect("latencies");
                    if l.len() < MAX_LATENCIES {
                        l.push(m.arrived.elapsed().as_secs_f64());
                    }
                }
                Some(AutopilotEvent::Status(s)) => self.guidance.do_send(AutopilotStatusMsg(s)),
                None => {}
            }
        }
        *self.offset.lock().expect("offset") = self.link.offset();
    }
}

impl Handler<CommandMsg> for AutopilotBridge {
    type Result = ();
    fn handle(&mut self, m: CommandMsg, _: &mut Context<Self>) {
        for msg in self.link.command_messages(&m.command) {
            self.send(&msg);
        }
        self.report.lock().expect("report").commands_sent += 1;
    }
}

/// Owns the ground-station protocol: commands in, acknowledgements and telemetry out.
struct GcsBridge {
    link: GcsLink,
    enc: Encoder,
    tx: Link,
    peer: Shared<Option<SocketAddr>>,
    buf: Vec<u8>,
    clock: Clock,
    operator: Recipient<OperatorMsg>,
    next_telemetry: f64,
    report: Shared<OnboardReport>,
    last_phase: Option<Phase>,
    /// The reason of the newest phase change, for the ground station's STATUSTEXT.
    /// The newest phase change, for the ground station's STATUSTEXT.
    last_event: Option<PhaseEvent>,
    done: Shared<Option<tokio::sync::oneshot::Sender<()>>>,
    landed_at: Option<f64>,
    /// The ground station last heard from: a new one gets the current phase at once.
    known_peer: Option<SocketAddr>,
}

impl GcsBridge {
    fn send(&mut self, m: &mavlink::dialects::common::MavMessage) {
        self.send_encoded(|enc, buf| enc.encode(m, buf));
    }

    /// Encodes (only once a ground station has been heard, so that no signing timestamp is
    /// spent on nobody) and sends.
    fn send_encoded(&mut self, encode: impl FnOnce(&mut Encoder, &mut Vec<u8>)) {
        let Some(p) = *self.peer.lock().expect("peer") else {
            return; // no ground station heard yet
        };
        self.tx.set_peer(p);
        encode(&mut self.enc, &mut self.buf);
        if let Err(e) = self.tx.send(&self.buf) {
            tracing::warn!("ground-station link: send failed: {e}");
        }
    }
}

impl Actor for GcsBridge {
    type Context = Context<Self>;
}

impl Handler<RxMsg> for GcsBridge {
    type Result = ();
    fn handle(&mut self, m: RxMsg, _: &mut Context<Self>) {
        let peer = *self.peer.lock().expect("peer");
        if peer != self.known_peer {
            self.known_peer = peer;
            self.link.announce_again();
            self.next_telemetry = 0.0;
        }
        for r in &m.messages {
            let (op, ack) = self.link.on_message(r);
            if let Some(command) = op {
                tracing::info!(?command, "ground station");
                self.operator.do_send(OperatorMsg {
                    t: self.clock.now(),
                    command,
                });
            }
            if let Some(a) = ack {
                self.send(&a);
            }
        }
        for c in &m.unknown_commands {
            if let Some(result) = self.link.on_unknown_command(c) {
                tracing::info!(command = c.command, "ground station: unsupported command");
                self.send_encoded(|enc, buf| enc.encode_command_ack(c, result, buf));
            }
        }
        self.report.lock().expect("report").gcs = self.link.stats;
    }
}

impl Handler<TickLogMsg> for GcsBridge {
    type Result = ();
    fn handle(&mut self, m: TickLogMsg, _: &mut Context<Self>) {
        let now = self.clock.now();
        let phase = m.guidance.g.phase;
        if let Some(e) = m.guidance.events.last() {
            self.last_event = Some(*e);
        }
        self.report.lock().expect("report").estimator = m.guidance.est.stats;
        if self.last_phase != Some(phase) {
            self.last_phase = Some(phase);
            let mut r = self.report.lock().expect("report");
            r.phases.push((now, phase.name().to_string()));
            r.final_phase = Some(phase.name().to_string());
            tracing::info!(phase = phase.name(), "phase");
        }
        if phase == Phase::Landed {
            let since = *self.landed_at.get_or_insert(now);
            if now - since > 1.0
                && let Some(d) = self.done.lock().expect("done").take()
            {
                let _ = d.send(());
            }
        }
        if now < self.next_telemetry {
            return;
        }
        self.next_telemetry = now + 0.05;
        let est = m.guidance.est.out.estimate;
        for msg in self
            .link
            .telemetry(now, est.as_ref(), phase, self.last_event.as_ref())
        {
            self.send(&msg);
        }
    }
}

/// Reads datagrams on its own thread and hands each batch of messages to `to`.
fn spawn_rx<A>(
    name: &str,
    mut dec: AnyDecoder,
    mut link: Link,
    peer: Shared<Option<SocketAddr>>,
    to: Addr<A>,
    stop: Arc<AtomicBool>,
    on_stats: impl Fn(&CodecStats) + Send + 'static,
) -> std::io::Result<std::thread::JoinHandle<()>>
where
    A: Actor<Context = Context<A>> + Handler<RxMsg>,
{
    std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            let mut out = Vec::new();
            while !stop.load(Ordering::Relaxed) {
                match link.recv(Duration::from_millis(50)) {
                    Ok(Some(d)) => {
                        let arrived = std::time::Instant::now();
                        out.clear();
                        dec.decode(d, &mut out);
                        let unknown = dec.take_unknown_commands();
                        if let Some(p) = link.peer() {
                            *peer.lock().expect("peer") = Some(p);
                        }
                        if !out.is_empty() || !unknown.is_empty() {
                            to.do_send(RxMsg {
                                messages: std::mem::take(&mut out),
                                unknown_commands: unknown.into_iter().collect(),
                                arrived,
                            });
                        }
                        on_stats(dec.stats());
                    }
                    Ok(None) => {}
                    Err(e) => {
                        tracing::warn!("receive failed: {e}");
                        std::thread::sleep(Duration::from_millis(10));
                    }
                }
            }
        })
}

/// What a flight of the onboard application leaves.
pub struct OnboardFlight {
    pub report: OnboardReport,
    /// The flight log's message count, or why it could not be finished.
    pub log: Option<anyhow::Result<u64>>,
}

/// Flies the onboard application until landed (or `duration`).
pub fn run_onboard(
    setup: &FlightSetup,
    supervision: &SupervisionConfig,
    o: &OnboardOptions,
    injected: Option<InjectedFaults>,
) -> anyhow::Result<OnboardFlight> {
    install_quiet_panic_hook();
    supervision.validate().map_err(anyhow::Error::msg)?;
    let core = FlightCore::new(&setup.flight).context("flight configuration")?;
    // Without a camera no image is detected (a geometric camera's centroids only).
    let detector = (o.camera != CameraSource::None).then_some(setup.detector);
    let tracker = BearingTracker::new(setup.tracker_gate, setup.tracker_max_dt);
    let vision = crate::sensing::vision(setup.intrinsics, tracker, detector)?;
    let (faults, logged_faults) = match injected {
        Some(i) => (Some(i.faults), i.logged),
        None => (None, Vec::new()),
    };
    let gcs_signing = match &o.gcs_key {
        None => None,
        Some(p) => {
            let key = Signing::key_from_file(p).map_err(anyhow::Error::msg)?;
            let clock_file = p.with_extension("clock");
            Some((key, clock_file))
        }
    };
    // The log is created before anything flies: a bad path fails now.
    let stream = o
        .log
        .as_deref()
        .map(|p| {
            let header = crate::flightlog::LogHeader {
                program: "fly",
                scenario: setup.name.clone(),
                seed: None,
                runner: "onboard".into(),
                flight: Some(setup.flight.clone()),
            };
            crate::flightlog::LogStream::start(p, &header, &logged_faults)
        })
        .transpose()?;
    let ap_link = Link::open(&o.autopilot)
        .with_context(|| format!("autopilot endpoint {:?}", o.autopilot))?;
    let gcs_link =
        Link::open(&o.gcs).with_context(|| format!("ground-station endpoint {:?}", o.gcs))?;
    tracing::info!(autopilot = %ap_link.describe(), gcs = %gcs_link.describe(), "links open");
    // A camera that does not open is refused here, before any actor or link thread runs (an
    // error returned from inside the running system tore it down mid-flight, with panics). It
    // is opened again, on the flight's clock, once the actors stand.
    if let CameraSource::Video(spec) = &o.camera {
        crate::sensing::VideoSource::open(spec, 0.0, std::time::Instant::now(), 0.0)
            .with_context(|| format!("camera {spec:?}"))?;
    }
    let o = o.clone();
    let supervision = supervision.clone();
    let system = actix::System::new();
    system.block_on(async move {
        let clock = Clock::start(0.0);
        let FlightActors {
            log,
            autopilot,
            camera,
            imu,
            gcs,
            watchdog,
            guidance,
            supervisor,
            ..
        } = start_flight(
            // No truth to record in flight; traced for the log, which the log actor streams
            // (nothing kept in memory).
            NoRecorder,
            true,
            &supervision,
            core,
            vision,
            faults,
            clock,
        );
        log.do_send(Configure(Box::new(
            move |l: &mut FlightLogActor<NoRecorder>| l.node.stream = stream,
        )));
        let report: Shared<OnboardReport> = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let offset: Shared<Option<f64>> = Arc::default();

        let (done_tx, done_rx) = tokio::sync::oneshot::channel();
        let done = Arc::new(Mutex::new(Some(done_tx)));
        let latencies: Shared<Vec<f64>> = Arc::default();
        let ap_peer: Shared<Option<SocketAddr>> = Arc::new(Mutex::new(ap_link.peer()));
        let mut link_cfg = o.link;
        link_cfg.mass_kg = setup.vehicle_mass_kg;
        let bridge = AutopilotBridge {
            link: AutopilotLink::new(link_cfg, clock.now()),
            enc: Encoder::new(link_cfg.system_id as u32, link_cfg.component_id, None),
            tx: ap_link.try_clone()?,
            peer: ap_peer.clone(),
            buf: Vec::new(),
            clock,
            imu: imu.clone().recipient(),
            guidance: guidance.clone().recipient(),
            offset: offset.clone(),
            report: report.clone(),
            done: done.clone(),
            imu_latency: latencies.clone(),
        }
        .start();
        spawn_rx(
            "autopilot-rx",
            ap_link.decoder(None),
            ap_link,
            ap_peer,
            bridge.clone(),
            stop.clone(),
            {
                let r = report.clone();
                move |s: &CodecStats| r.lock().expect("report").autopilot_codec = *s
            },
        )?;
        {
            let (b, wd) = (bridge.clone().recipient(), watchdog.clone().recipient());
            autopilot.do_send(Configure(Box::new(
                move |a: &mut super::flight::AutopilotLinkActor| {
                    a.node.autopilot = Some(b);
                    a.node.watchdog = Some(wd);
                },
            )));
        }

        let gcs_peer: Shared<Option<SocketAddr>> = Arc::new(Mutex::new(gcs_link.peer()));
        let (send_signing, receive_signing) = match &gcs_signing {
            Some((key, clock_file)) => {
                let (s, r) = Signing::persistent_pair(*key, clock_file);
                (Some(s), Some(r))
            }
            None => (None, None),
        };
        let gcs_bridge = GcsBridge {
            link: GcsLink::new(link_cfg.system_id, link_cfg.component_id, clock.now()),
            enc: Encoder::new(
                link_cfg.system_id as u32,
                link_cfg.component_id,
                send_signing,
            ),
            tx: gcs_link.try_clone()?,
            peer: gcs_peer.clone(),
            buf: Vec::new(),
            clock,
            operator: gcs.clone().recipient(),
            next_telemetry: 0.0,
            report: report.clone(),
            last_phase: None,
            last_event: None,
            done: done.clone(),
            landed_at: None,
            known_peer: None,
        }
        .start();
        spawn_rx(
            "gcs-rx",
            gcs_link.decoder(receive_signing),
            gcs_link,
            gcs_peer,
            gcs_bridge.clone(),
            stop.clone(),
            {
                let r = report.clone();
                move |s: &CodecStats| r.lock().expect("report").gcs_codec = *s
            },
        )?;
        {
            let t = gcs_bridge.clone().recipient();
            log.do_send(Configure(Box::new(
                move |l: &mut FlightLogActor<NoRecorder>| l.node.telemetry = Some(t),
            )));
        }

        // The camera.
        let cam: Recipient<CameraFrameMsg> = camera.clone().recipient();
        match o.camera.clone() {
            CameraSource::None => {}
            CameraSource::Video(spec) => {
                let src = crate::sensing::VideoSource::open(
                    &spec,
                    clock.now(),
                    std::time::Instant::now(),
                    setup.camera_latency_s,
                )?;
                let report = report.clone();
                crate::sensing::video::spawn_capture(src, stop.clone(), 100, move |f| {
                    report.lock().expect("report").frames += 1;
                    cam.try_send(CameraFrameMsg(CameraFrame::Image(f), None))
                        .is_ok()
                });
            }
            CameraSource::Stream(addr) => {
                let (stop, offset, report) = (stop.clone(), offset.clone(), report.clone());
                std::thread::Builder::new()
                    .name("camera-stream".into())
                    .spawn(move || camera_stream(addr, cam, offset, stop, report))?;
            }
        }

        let limit = o.duration.unwrap_or(f64::INFINITY);
        let timeout = actix::clock::sleep(Duration::from_secs_f64(limit.min(1e6)));
        tokio::select! {
            _ = done_rx => tracing::info!("landed"),
            _ = timeout => tracing::info!("duration reached"),
        }
        stop.store(true, Ordering::Relaxed);
        actix::clock::sleep(Duration::from_millis(100)).await;
        let stream = log.send(super::messages::TakeLogStream).await?;
        let (_, _, failures) = supervisor.send(super::TakeSupervisor).await?;
        System::current().stop();
        let mut r = report.lock().expect("report").clone();
        let mut l = std::mem::take(&mut *latencies.lock().expect("latencies"));
        r.imu_latency_p50_s = crate::stats::percentile(&mut l, 0.5);
        r.imu_latency_p99_s = crate::stats::percentile(&mut l, 0.99);
        let log = stream.map(|s| {
            for f in &failures {
                s.send(crate::flightlog::LogItem::Supervision(f.into()));
            }
            let report = serde_json::to_value(&r).unwrap_or_default();
            s.send(crate::flightlog::LogItem::Summary(clock.now(), report));
            s.finish()
        });
        Ok(OnboardFlight { report: r, log })
    })
}

/// Reads the sitl frame stream (reconnecting), stamps each frame on the local clock through
/// the autopilot's time offset, and hands it to the camera source.
fn camera_stream(
    addr: SocketAddr,
    to: Recipient<CameraFrameMsg>,
    offset: Shared<Option<f64>>,
    stop: Arc<AtomicBool>,
    report: Shared<OnboardReport>,
) {
    while !stop.load(Ordering::Relaxed) {
        let Ok(mut s) = std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(500))
        else {
            std::thread::sleep(Duration::from_millis(200));
            continue;
        };
        let _ = s.set_read_timeout(Some(Duration::from_secs(1)));
        tracing::info!(%addr, "camera stream connected");
        loop {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            match read_frame(&mut s) {
                Ok(Some(f)) => {
                    let Some(o) = *offset.lock().expect("offset") else {
                        report.lock().expect("report").bad_frames += 1;
                        continue; // no time mapping yet
                    };
                    report.lock().expect("report").frames += 1;
                    let frame = ImageFrame {
                        t_capture: f.t_capture_us as f64 * 1e-6 + o,
                        seq: f.seq,
                        image: f.image,
                    };
                    let _ = to.try_send(CameraFrameMsg(CameraFrame::Image(frame), None));
                }
                Ok(None) => break,
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => {
                    tracing::warn!("camera stream: {e}");
                    report.lock().expect("report").bad_frames += 1;
                    break;
                }
            }
        }
    }
}

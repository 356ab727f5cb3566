//! Each channel of the flight log as one serde type: its JSON Schema ([`Channel::schema`]), its
//! encoding (`Serialize`) and its decoding (`Deserialize`), with the conversions from and to the
//! flight side's types beside it. Numbers are [`Num`] (`super::values`). A message is encoded
//! through a `serde_json::Value`, so its keys are written sorted.

use anyhow::{anyhow, bail};
use arrayvec::ArrayVec;
use deckland_flight::phases::{ContactPrediction, Decision, Phase, PhaseEvent, Reason, WindowTest};
use deckland_flight::trace::{EstimatorEvent, GuidanceEvent, TickOutput};
use deckland_flight::types::{
    self as flight, AutopilotStatus, BaroSample, CommandMode, Detection, ImuSample,
    OperatorCommand, StateVector,
};
use nalgebra::{Quaternion, UnitQuaternion};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

pub use super::values::{Num, Quat, State, Xyz};
use super::values::{boolean, integer, n, nullable, number, object, state, string, t, xyz};

/// A channel's message type.
pub trait Channel: Serialize + DeserializeOwned {
    /// The schema's name in the log (`deckland.…`).
    const SCHEMA: &'static str;
    /// Its JSON Schema.
    fn schema() -> Value;
}

/// The channels of a flight log: topic and schema name, in the order they are declared.
pub const CHANNELS: [(&str, &str); 16] = [
    ("/flight_config", Header::SCHEMA),
    ("/imu", Imu::SCHEMA),
    ("/detections", Detections::SCHEMA),
    ("/estimator_reset", EstimatorReset::SCHEMA),
    ("/guidance_input", GuidanceInput::SCHEMA),
    ("/estimate", Estimate::SCHEMA),
    ("/command", Command::SCHEMA),
    ("/truth", RelativeState::SCHEMA),
    ("/setpoint", Setpoint::SCHEMA),
    ("/vehicle", Position::SCHEMA),
    ("/deck", Position::SCHEMA),
    ("/phase", PhaseChange::SCHEMA),
    ("/supervision", Supervision::SCHEMA),
    ("/fault", Fault::SCHEMA),
    ("/autopilot_command", Command::SCHEMA),
    ("/summary", Summary::SCHEMA),
];

/// The JSON Schema named `name`, if a channel has it.
pub fn schema(name: &str) -> Option<Value> {
    macro_rules! by_name {
        ($($t:ty),*) => {
            $(if name == <$t>::SCHEMA {
                return Some(<$t>::schema());
            })*
        };
    }
    by_name!(
        Header,
        Imu,
        Detections,
        EstimatorReset,
        GuidanceInput,
        Estimate,
        Command,
        RelativeState,
        Setpoint,
        Position,
        PhaseChange,
        Supervision,
        Fault,
        Summary
    );
    None
}

/// Decodes a message of channel type `C`.
pub fn decode<C: Channel>(v: Value) -> anyhow::Result<C> {
    serde_json::from_value(v).map_err(|e| anyhow!("{}: {e}", C::SCHEMA))
}

// ---------------------------------------------------------------------------------------------
// The channels
// ---------------------------------------------------------------------------------------------

/// `/flight_config`: who wrote the log and what it flew (one message, first).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub t: Num,
    pub program: String,
    pub scenario: String,
    pub seed: Option<u64>,
    pub runner: String,
    /// The flight side's configuration; `null` where no flight stack ran (sitl).
    pub flight: Option<Value>,
}

impl Channel for Header {
    const SCHEMA: &'static str = "deckland.FlightConfig";
    fn schema() -> Value {
        object(&[
            t(),
            ("program", string()),
            ("scenario", string()),
            ("seed", nullable(integer())),
            ("runner", string()),
            ("flight", nullable(json!({"type": "object"}))),
        ])
    }
}

/// `/imu`: an IMU sample the estimator handled, its `n`-th input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    pub t: Num,
    pub n: usize,
    pub specific_force: Xyz,
    pub gyro: Xyz,
    pub attitude: Quat,
}

impl Channel for Imu {
    const SCHEMA: &'static str = "deckland.Imu";
    fn schema() -> Value {
        object(&[
            t(),
            n(),
            ("specific_force", xyz()),
            ("gyro", xyz()),
            (
                "attitude",
                object(&[
                    ("w", number()),
                    ("x", number()),
                    ("y", number()),
                    ("z", number()),
                ]),
            ),
        ])
    }
}

impl Imu {
    pub fn new(n: usize, s: &ImuSample) -> Self {
        let q = s.attitude.quaternion();
        Imu {
            t: Num(s.t),
            n,
            specific_force: (&s.specific_force).into(),
            gyro: (&s.gyro).into(),
            attitude: Quat {
                w: Num(q.w),
                x: Num(q.i),
                y: Num(q.j),
                z: Num(q.k),
            },
        }
    }

    pub fn sample(&self) -> anyhow::Result<ImuSample> {
        let a = self.attitude;
        let q = Quaternion::new(a.w.0, a.x.0, a.y.0, a.z.0);
        // The logged quaternion was unit: taken as it is, bit for bit, unless it is not (an edited
        // log); a non-finite one is the sample's own problem, which the estimator rejects.
        if q.norm().is_finite() && (q.norm() - 1.0).abs() > 1e-9 {
            bail!("`attitude`: |q| = {}, not a unit quaternion", q.norm());
        }
        Ok(ImuSample {
            t: self.t.0,
            specific_force: self.specific_force.into(),
            gyro: self.gyro.into(),
            attitude: UnitQuaternion::new_unchecked(q),
        })
    }
}

/// A bearing rate, rad/s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BearingRate {
    pub azimuth: Num,
    pub depression: Num,
}

/// One light's bearing in a frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bearing {
    pub azimuth: Num,
    pub depression: Num,
    pub rate: Option<BearingRate>,
    /// Logs written before detections carried their size have none.
    #[serde(default)]
    pub size: Option<Num>,
}

/// `/detections`: a frame's bearings the estimator handled, its `n`-th input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detections {
    pub t: Num,
    pub n: usize,
    pub seq: u64,
    pub detections: Vec<Bearing>,
    /// Logs written before frames carried their rate interval have none.
    #[serde(default)]
    pub rate_interval: Option<Num>,
}

impl Channel for Detections {
    const SCHEMA: &'static str = "deckland.Detections";
    fn schema() -> Value {
        object(&[
            t(),
            n(),
            ("seq", integer()),
            (
                "detections",
                json!({"type": "array", "items": object(&[
                    ("azimuth", number()),
                    ("depression", number()),
                    ("rate", nullable(object(&[("azimuth", number()), ("depression", number())]))),
                    ("size", nullable(number())),
                ])}),
            ),
            ("rate_interval", nullable(number())),
        ])
    }
}

impl Detections {
    pub fn new(n: usize, f: &flight::Frame) -> Self {
        Detections {
            t: Num(f.t_capture),
            n,
            seq: f.seq,
            detections: f
                .detections
                .iter()
                .map(|d| Bearing {
                    azimuth: Num(d.azimuth),
                    depression: Num(d.depression),
                    rate: d.rate.map(|r| BearingRate {
                        azimuth: Num(r[0]),
                        depression: Num(r[1]),
                    }),
                    size: d.size_rad.map(Num),
                })
                .collect(),
            rate_interval: f.rate_interval.map(Num),
        }
    }

    pub fn frame(&self) -> anyhow::Result<flight::Frame> {
        let mut detections = ArrayVec::new();
        for d in &self.detections {
            detections
                .try_push(Detection {
                    azimuth: d.azimuth.0,
                    depression: d.depression.0,
                    rate: d.rate.map(|r| [r.azimuth.0, r.depression.0]),
                    size_rad: d.size.map(|s| s.0),
                })
                .map_err(|_| {
                    anyhow!(
                        "{} detections, more than a frame holds",
                        self.detections.len()
                    )
                })?;
        }
        Ok(flight::Frame {
            t_capture: self.t.0,
            seq: self.seq,
            detections,
            rate_interval: self.rate_interval.map(|r| r.0),
        })
    }
}

/// `/estimator_reset`: a reset the estimator handled, its `n`-th input.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimatorReset {
    pub t: Num,
    pub n: usize,
}

impl Channel for EstimatorReset {
    const SCHEMA: &'static str = "deckland.EstimatorReset";
    fn schema() -> Value {
        object(&[t(), n()])
    }
}

/// An estimator input as its channel's message: topic, time and message.
pub fn estimator_message(
    n: usize,
    e: &EstimatorEvent,
) -> anyhow::Result<(&'static str, f64, Value)> {
    Ok(match e {
        EstimatorEvent::Imu(s) => ("/imu", s.t, encode(&Imu::new(n, s))?),
        EstimatorEvent::Frame(f) => ("/detections", f.t_capture, encode(&Detections::new(n, f))?),
        EstimatorEvent::Reset { t } => (
            "/estimator_reset",
            *t,
            encode(&EstimatorReset { t: Num(*t), n })?,
        ),
    })
}

/// The barometer's sample an autopilot status carried.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Baro {
    pub t: Num,
    pub altitude: Num,
}

/// What kind of input guidance handled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GuidanceKind {
    Estimate,
    Autopilot,
    Operator,
    Escalation,
}

/// `/guidance_input`: an input guidance handled, its `n`-th.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GuidanceInput {
    pub t: Num,
    pub n: usize,
    pub kind: GuidanceKind,
    /// An estimate's IMU sample number.
    pub imu: Option<u64>,
    /// An autopilot status's landed flag.
    pub landed: Option<bool>,
    /// An operator's command.
    pub command: Option<String>,
    /// Only on an autopilot status that carried a barometer sample.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baro: Option<Baro>,
}

impl Channel for GuidanceInput {
    const SCHEMA: &'static str = "deckland.GuidanceInput";
    fn schema() -> Value {
        let mut s = object(&[
            t(),
            n(),
            (
                "kind",
                json!({"enum": ["estimate", "autopilot", "operator", "escalation"]}),
            ),
            ("imu", nullable(integer())),
            ("landed", nullable(boolean())),
            ("command", nullable(string())),
        ]);
        // Optional: only on an autopilot status that carried a barometer sample.
        s["properties"]["baro"] = object(&[("t", number()), ("altitude", number())]);
        s
    }
}

/// The operator commands by their names in the log.
const OPERATOR_NAMES: [(OperatorCommand, &str); 5] = [
    (OperatorCommand::EnableAutonomy, "enable-autonomy"),
    (OperatorCommand::DisableAutonomy, "disable-autonomy"),
    (OperatorCommand::ResetEstimator, "reset-estimator"),
    (OperatorCommand::Abort, "abort"),
    (OperatorCommand::WatchdogAbort, "watchdog-abort"),
];

fn operator_name(c: OperatorCommand) -> &'static str {
    OPERATOR_NAMES
        .iter()
        .find(|o| o.0 == c)
        .map(|o| o.1)
        .expect("every operator command is named")
}

impl GuidanceInput {
    pub fn new(n: usize, g: &GuidanceEvent) -> Self {
        let (t, kind, imu, landed, command) = match *g {
            GuidanceEvent::Estimate { t, imu } => {
                (t, GuidanceKind::Estimate, Some(imu), None, None)
            }
            GuidanceEvent::Autopilot(s) => {
                (s.t, GuidanceKind::Autopilot, None, Some(s.landed), None)
            }
            GuidanceEvent::Operator { t, command } => (
                t,
                GuidanceKind::Operator,
                None,
                None,
                Some(operator_name(command).to_owned()),
            ),
            GuidanceEvent::Escalate { t } => (t, GuidanceKind::Escalation, None, None, None),
        };
        let baro = match g {
            GuidanceEvent::Autopilot(AutopilotStatus { baro: Some(b), .. }) => Some(Baro {
                t: Num(b.t),
                altitude: Num(b.altitude),
            }),
            _ => None,
        };
        GuidanceInput {
            t: Num(t),
            n,
            kind,
            imu,
            landed,
            command,
            baro,
        }
    }

    pub fn event(&self) -> anyhow::Result<GuidanceEvent> {
        let t = self.t.0;
        Ok(match self.kind {
            GuidanceKind::Estimate => GuidanceEvent::Estimate {
                t,
                imu: self.imu.ok_or_else(|| anyhow!("`imu` is missing"))?,
            },
            GuidanceKind::Autopilot => GuidanceEvent::Autopilot(AutopilotStatus {
                t,
                landed: self.landed.ok_or_else(|| anyhow!("`landed` is missing"))?,
                baro: self.baro.map(|b| BaroSample {
                    t: b.t.0,
                    altitude: b.altitude.0,
                }),
            }),
            GuidanceKind::Operator => {
                let name = self
                    .command
                    .as_deref()
                    .ok_or_else(|| anyhow!("`command` is missing"))?;
                let command = OPERATOR_NAMES
                    .iter()
                    .find(|o| o.1 == name)
                    .map(|o| o.0)
                    .ok_or_else(|| anyhow!("unknown operator command {name:?}"))?;
                GuidanceEvent::Operator { t, command }
            }
            GuidanceKind::Escalation => GuidanceEvent::Escalate { t },
        })
    }
}

/// `/estimate`: a tick's estimate and its σ (written just before the tick's `/command`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    pub t: Num,
    pub state: State,
    pub sigma: State,
}

impl Channel for Estimate {
    const SCHEMA: &'static str = "deckland.Estimate";
    fn schema() -> Value {
        object(&[t(), ("state", state()), ("sigma", state())])
    }
}

/// `/command` (a tick's) and `/autopilot_command` (what the simulated autopilot received, when
/// no flight stack ran).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Command {
    pub t: Num,
    /// The tick's number (`/command` only).
    pub tick: Option<u64>,
    /// The command's own stamp.
    pub command_t: Num,
    pub phase: Option<Phase>,
    pub mode: CommandMode,
    pub thrust: Num,
    pub roll: Num,
    pub pitch: Num,
    pub yaw: Num,
    /// Whether it flew on an estimate.
    pub estimate: bool,
}

impl Channel for Command {
    const SCHEMA: &'static str = "deckland.Command";
    fn schema() -> Value {
        object(&[
            t(),
            ("tick", nullable(integer())),
            ("command_t", number()),
            ("phase", nullable(string())),
            ("mode", string()),
            ("thrust", number()),
            ("roll", number()),
            ("pitch", number()),
            ("yaw", number()),
            ("estimate", boolean()),
        ])
    }
}

impl Command {
    /// A command at tick number `tick`, time `t`.
    pub fn new(
        tick: Option<u64>,
        t: f64,
        c: &flight::Command,
        phase: Option<Phase>,
        estimate: bool,
    ) -> Self {
        Command {
            t: Num(t),
            tick,
            command_t: Num(c.t),
            phase,
            mode: c.mode,
            thrust: Num(c.thrust),
            roll: Num(c.roll),
            pitch: Num(c.pitch),
            yaw: Num(c.yaw),
            estimate,
        }
    }

    /// The tick it was, with its estimate and σ.
    pub fn tick_output(
        &self,
        estimate: Option<(StateVector, StateVector)>,
    ) -> anyhow::Result<TickOutput> {
        Ok(TickOutput {
            tick: self.tick.ok_or_else(|| anyhow!("`tick` is missing"))?,
            t: self.t.0,
            phase: self.phase.ok_or_else(|| anyhow!("`phase` is missing"))?,
            command: flight::Command {
                t: self.command_t.0,
                mode: self.mode,
                thrust: self.thrust.0,
                roll: self.roll.0,
                pitch: self.pitch.0,
                yaw: self.yaw.0,
            },
            estimate: estimate.map(|e| e.0),
            sigma: estimate.map(|e| e.1),
        })
    }
}

/// `/truth`: the relative state the world had (simulation only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RelativeState {
    pub t: Num,
    pub state: State,
}

impl Channel for RelativeState {
    const SCHEMA: &'static str = "deckland.RelativeState";
    fn schema() -> Value {
        object(&[t(), ("state", state())])
    }
}

/// `/setpoint`: the trajectory's setpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Setpoint {
    pub t: Num,
    pub position: Xyz,
    pub velocity: Xyz,
    pub acceleration: Xyz,
}

impl Channel for Setpoint {
    const SCHEMA: &'static str = "deckland.Setpoint";
    fn schema() -> Value {
        object(&[
            t(),
            ("position", xyz()),
            ("velocity", xyz()),
            ("acceleration", xyz()),
        ])
    }
}

impl Setpoint {
    pub fn new(t: f64, s: &flight::Setpoint) -> Self {
        Setpoint {
            t: Num(t),
            position: (&s.position).into(),
            velocity: (&s.velocity).into(),
            acceleration: (&s.acceleration).into(),
        }
    }
}

/// `/vehicle` and `/deck`: a position in NED (simulation only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Position {
    pub t: Num,
    pub ned: Xyz,
}

impl Channel for Position {
    const SCHEMA: &'static str = "deckland.Position";
    fn schema() -> Value {
        object(&[t(), ("ned", xyz())])
    }
}

/// The numbers a commit, wave-off or contact-check decision saw.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Detail {
    Window {
        t: Num,
        heave_rate_bound: Num,
        tilt_bound_deg: Num,
        pass: bool,
    },
    Contact {
        t_c: Num,
        vertical_speed: Num,
        horizontal_speed: Num,
        miss: Num,
        tilt_deg: Num,
        pass: bool,
    },
}

impl From<&Decision> for Detail {
    fn from(d: &Decision) -> Self {
        match *d {
            Decision::Window(WindowTest {
                t,
                heave_rate_bound,
                tilt_bound_deg,
                pass,
            }) => Detail::Window {
                t: Num(t),
                heave_rate_bound: Num(heave_rate_bound),
                tilt_bound_deg: Num(tilt_bound_deg),
                pass,
            },
            Decision::Contact(ContactPrediction {
                t_c,
                vertical_speed,
                horizontal_speed,
                miss,
                tilt_deg,
                pass,
            }) => Detail::Contact {
                t_c: Num(t_c),
                vertical_speed: Num(vertical_speed),
                horizontal_speed: Num(horizontal_speed),
                miss: Num(miss),
                tilt_deg: Num(tilt_deg),
                pass,
            },
        }
    }
}

/// `/phase`: a change of flight phase, with its reason.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseChange {
    pub t: Num,
    pub from: Phase,
    pub to: Phase,
    pub reason: Reason,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<Detail>,
}

impl Channel for PhaseChange {
    const SCHEMA: &'static str = "deckland.PhaseChange";
    fn schema() -> Value {
        let mut o = object(&[
            t(),
            ("from", string()),
            ("to", string()),
            ("reason", string()),
        ]);
        // Optional: the numbers a commit, wave-off or contact-check decision saw.
        o["properties"]["detail"] = json!({"oneOf": [
            object(&[
                ("kind", json!({"const": "window"})),
                ("t", number()),
                ("heave_rate_bound", number()),
                ("tilt_bound_deg", number()),
                ("pass", boolean()),
            ]),
            object(&[
                ("kind", json!({"const": "contact"})),
                ("t_c", number()),
                ("vertical_speed", number()),
                ("horizontal_speed", number()),
                ("miss", number()),
                ("tilt_deg", number()),
                ("pass", boolean()),
            ]),
        ]});
        o
    }
}

impl From<&PhaseEvent> for PhaseChange {
    fn from(e: &PhaseEvent) -> Self {
        PhaseChange {
            t: Num(e.t),
            from: e.from,
            to: e.to,
            reason: e.reason,
            detail: e.detail.as_ref().map(Detail::from),
        }
    }
}

/// What a supervisor did about a failure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SupervisionAction {
    Restart,
    Escalate,
}

/// `/supervision`: a child failed and was restarted, or its failures escalated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Supervision {
    pub t: Num,
    pub child: String,
    pub action: SupervisionAction,
    pub reason: String,
}

impl Channel for Supervision {
    const SCHEMA: &'static str = "deckland.SupervisionEvent";
    fn schema() -> Value {
        object(&[
            t(),
            ("child", string()),
            ("action", json!({"enum": ["restart", "escalate"]})),
            ("reason", string()),
        ])
    }
}

/// `/fault`: a fault of the plan injected.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    pub t: Num,
    pub end: Num,
    pub target: String,
    pub kind: String,
    /// The fault as its plan gives it.
    pub fault: Value,
}

impl Channel for Fault {
    const SCHEMA: &'static str = "deckland.Fault";
    fn schema() -> Value {
        object(&[
            t(),
            ("end", number()),
            ("target", string()),
            ("kind", string()),
            ("fault", json!({"type": "object"})),
        ])
    }
}

/// `/summary`: the run's summary or the flight's report (last).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub t: Num,
    pub summary: Value,
}

impl Channel for Summary {
    const SCHEMA: &'static str = "deckland.Summary";
    fn schema() -> Value {
        object(&[t(), ("summary", json!({"type": "object"}))])
    }
}

/// A message as the log writes it (its keys sorted).
pub fn encode<C: Channel>(m: &C) -> anyhow::Result<Value> {
    serde_json::to_value(m).map_err(|e| anyhow!("{}: cannot encode: {e}", C::SCHEMA))
}

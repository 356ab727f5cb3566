//! The flight log's actor, and what it hands each tick to besides the log.

use actix::prelude::*;
use deckland_flight::trace::{FlightTrace, TickOutput};

use super::super::child::Child;
use super::super::messages::*;
use super::shell::{Node, Shell};
use crate::flightlog::{LogItem, LogStream};

/// What the flight log hands each tick to besides the log: in simulation, the world's recorder,
/// which pairs the tick with the truth of its instant and scores the run; in flight,
/// [`NoRecorder`].
pub trait RunRecorder: Unpin + 'static {
    /// The world's state at an IMU tick (world → flight log).
    type Truth: Clone + Send + Unpin + 'static;
    /// How the world ended the flight (world → flight log).
    type End: Send + 'static;
    /// What the run produced.
    type Output: 'static;
    /// The truth's time, s.
    fn truth_t(truth: &Self::Truth) -> f64;
    fn on_truth(&mut self, truth: Self::Truth);
    /// One tick of the flight side; true when the run is over (the world is asked to end).
    fn on_tick(&mut self, tick: &TickLogMsg) -> bool;
    fn finish(self, end: &Self::End) -> Self::Output;
}

/// In flight there is no world: no truth to pair, no run to score.
pub struct NoRecorder;

impl RunRecorder for NoRecorder {
    type Truth = ();
    type End = ();
    type Output = ();
    fn truth_t(_: &()) -> f64 {
        0.0
    }
    fn on_truth(&mut self, _: ()) {}
    fn on_tick(&mut self, _: &TickLogMsg) -> bool {
        false
    }
    fn finish(self, _: &()) {}
}

// Inputs are moved through the mailboxes by value anyway; boxing would add an allocation.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum LogInput<T> {
    Truth(T),
    Tick(TickLogMsg),
}

/// The flight log writer: the run's trace, handed over when the run ends (`deckland sim` writes
/// `flight.mcap` from it), or with `stream` set, each item to a [`LogStream`] (`deckland fly`'s
/// log) as it comes; each tick also to the recorder. It keeps no checkpoint: a failed message is
/// handled again, which is exact when the failure came before the recorder appended (as an
/// injected panic does); a failure in the middle of an append could record that tick twice.
pub struct FlightLogNode<R: RunRecorder> {
    /// Until the world ends the flight.
    recorder: Option<R>,
    pub world: Option<Recipient<EndFlightMsg>>,
    /// Each tick is also handed here (the ground-station telemetry of the onboard application).
    pub telemetry: Option<Recipient<TickLogMsg>>,
    pub(crate) result: std::rc::Rc<std::cell::RefCell<Option<R::Output>>>,
    /// Every input and tick output (when recording), kept past the world's end so that the
    /// ticks still in flight then are not cut off.
    trace: FlightTrace,
    record: bool,
    /// In flight: the inputs, ticks and phase changes go to the log as they come instead.
    pub stream: Option<LogStream>,
}

pub type FlightLogActor<R> = Shell<FlightLogNode<R>>;

impl<R: RunRecorder> FlightLogActor<R> {
    /// With `record`, the trace (every input and tick output) is kept or streamed.
    pub fn new(child: Child, recorder: R, record: bool) -> Self {
        Shell::with(
            child,
            FlightLogNode {
                recorder: Some(recorder),
                world: None,
                telemetry: None,
                result: Default::default(),
                trace: FlightTrace::default(),
                record,
                stream: None,
            },
        )
    }
}

impl<R: RunRecorder> Node for FlightLogNode<R> {
    type Input = LogInput<R::Truth>;
    /// Whether the run is over.
    type Output = bool;

    fn t(i: &Self::Input) -> f64 {
        match i {
            LogInput::Truth(s) => R::truth_t(s),
            LogInput::Tick(m) => m.guidance.t,
        }
    }

    fn step(&mut self, i: &Self::Input) -> bool {
        // A tick that arrives after the end of the flight is not part of it.
        let Some(rec) = self.recorder.as_mut() else {
            return false;
        };
        match i {
            LogInput::Truth(s) => {
                rec.on_truth(s.clone());
                false
            }
            LogInput::Tick(m) => rec.on_tick(m),
        }
    }

    fn deliver(&mut self, _: Self::Input, done: bool, _: &mut Child) {
        if done && let Some(w) = &self.world {
            w.do_send(EndFlightMsg);
        }
    }
}

impl<R: RunRecorder> Handler<TruthMsg<R::Truth>> for FlightLogActor<R> {
    type Result = ();
    fn handle(&mut self, m: TruthMsg<R::Truth>, ctx: &mut Context<Self>) {
        self.receive(LogInput::Truth(m.0), ctx)
    }
}

impl<R: RunRecorder> Handler<TickLogMsg> for FlightLogActor<R> {
    type Result = ();
    fn handle(&mut self, m: TickLogMsg, ctx: &mut Context<Self>) {
        let n = &mut self.node;
        if let Some(t) = &n.telemetry {
            t.do_send(m.clone());
        }
        if n.record {
            let tick = TickOutput::new(
                m.guidance.tick,
                m.guidance.t,
                m.guidance.g.phase,
                m.command,
                m.guidance.est.out.estimate.as_ref(),
            );
            match &n.stream {
                Some(s) => {
                    s.send(LogItem::Tick(tick));
                    for e in &m.guidance.events {
                        s.send(LogItem::Phase(*e));
                    }
                }
                None => n.trace.ticks.push(tick),
            }
        }
        self.receive(LogInput::Tick(m), ctx)
    }
}

impl<R: RunRecorder> Handler<WorldEndMsg<R::End>> for FlightLogActor<R> {
    type Result = ();
    fn handle(&mut self, m: WorldEndMsg<R::End>, _: &mut Context<Self>) {
        let n = &mut self.node;
        if let Some(rec) = n.recorder.take() {
            *n.result.borrow_mut() = Some(rec.finish(&m.0));
        }
    }
}

impl<R: RunRecorder> Handler<TraceMsg> for FlightLogActor<R> {
    type Result = ();
    fn handle(&mut self, m: TraceMsg, _: &mut Context<Self>) {
        // Only sent when recording (start_flight wires the tracers then).
        let n = &mut self.node;
        match (&n.stream, m) {
            (Some(s), TraceMsg::Estimator(e)) => s.send(LogItem::Estimator(e)),
            (Some(s), TraceMsg::Guidance(g)) => s.send(LogItem::Guidance(g)),
            (None, TraceMsg::Estimator(e)) => n.trace.estimator.push(e),
            (None, TraceMsg::Guidance(g)) => n.trace.guidance.push(g),
        }
    }
}

impl<R: RunRecorder> Handler<TakeTrace> for FlightLogActor<R> {
    type Result = MessageResult<TakeTrace>;
    fn handle(&mut self, _: TakeTrace, _: &mut Context<Self>) -> Self::Result {
        MessageResult(std::mem::take(&mut self.node.trace))
    }
}

impl<R: RunRecorder> Handler<TakeLogStream> for FlightLogActor<R> {
    type Result = MessageResult<TakeLogStream>;
    fn handle(&mut self, _: TakeLogStream, _: &mut Context<Self>) -> Self::Result {
        MessageResult(self.node.stream.take())
    }
}

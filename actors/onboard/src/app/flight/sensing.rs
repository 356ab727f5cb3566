//! The sensing actors: the IMU and camera sources, and vision.

use actix::prelude::*;
use deckland_flight::vision::{Vision, VisionState, VisionStats};

use super::super::child::Child;
use super::super::messages::*;
use super::shell::{Node, Shell};

/// A message a source forwards: its timestamp, and what the source adds on arrival.
pub trait SourceMessage: Message<Result = ()> + Clone + Send + Unpin + 'static {
    fn t(&self) -> f64;
    /// The message as it leaves the source, given the clock time it arrived.
    fn on_arrival(self, _now: f64) -> Self {
        self
    }
}

impl SourceMessage for ImuMsg {
    fn t(&self) -> f64 {
        self.0.t
    }
}

impl SourceMessage for CameraFrameMsg {
    fn t(&self) -> f64 {
        self.0.t_capture()
    }
    fn on_arrival(self, now: f64) -> Self {
        CameraFrameMsg(self.0, Some(now))
    }
}

/// A sensor source: in simulation it forwards the world's IMU samples or camera frames; in
/// flight, the autopilot's and the camera's, behind the same messages.
pub struct SourceNode<M: SourceMessage> {
    pub out: Option<Recipient<M>>,
}

pub type SourceActor<M> = Shell<SourceNode<M>>;
pub type ImuSourceActor = SourceActor<ImuMsg>;
pub type CameraSourceActor = SourceActor<CameraFrameMsg>;

impl<M: SourceMessage> SourceActor<M> {
    pub fn new(child: Child) -> Self {
        Shell::with(child, SourceNode { out: None })
    }
}

impl<M: SourceMessage> Node for SourceNode<M> {
    type Input = M;
    type Output = ();

    fn t(m: &M) -> f64 {
        m.t()
    }

    fn step(&mut self, _: &M) {}

    fn deliver(&mut self, m: M, _: (), child: &mut Child) {
        if let Some(o) = &self.out {
            o.do_send(m.on_arrival(child.clock.now()));
            child.counters.sent += 1;
        }
    }
}

impl<M: SourceMessage> Handler<M> for SourceActor<M> {
    type Result = ();
    fn handle(&mut self, m: M, ctx: &mut Context<Self>) {
        self.receive(m, ctx)
    }
}

/// Vision: camera frames (pixels or images) to bearings and bearing rates; its tracker and
/// counters are checkpointed before each frame.
pub struct VisionNode {
    vision: Vision,
    checkpoint: VisionState,
    pub estimator: Option<Recipient<FrameMsg>>,
}

pub type VisionActor = Shell<VisionNode>;

impl VisionActor {
    pub fn new(child: Child, vision: Vision) -> Self {
        Shell::with(
            child,
            VisionNode {
                checkpoint: vision.snapshot(),
                vision,
                estimator: None,
            },
        )
    }

    pub fn stats(&self) -> &VisionStats {
        self.node.vision.stats()
    }
}

impl Node for VisionNode {
    type Input = CameraFrameMsg;
    type Output = Option<deckland_flight::types::Frame>;

    fn t(m: &CameraFrameMsg) -> f64 {
        m.0.t_capture()
    }

    fn checkpoint(&mut self, _: &CameraFrameMsg) {
        self.checkpoint = self.vision.snapshot();
    }

    fn step(&mut self, m: &CameraFrameMsg) -> Self::Output {
        self.vision.process(&m.0)
    }

    fn deliver(&mut self, m: CameraFrameMsg, frame: Self::Output, child: &mut Child) {
        match frame {
            Some(frame) => {
                if let Some(e) = &self.estimator {
                    e.do_send(FrameMsg(frame, m.1));
                    child.counters.sent += 1;
                }
            }
            None => {
                let reason = self.vision.last_error().map(|e| e.to_string());
                tracing::debug!(seq = m.0.seq(), reason, "frame rejected");
            }
        }
    }

    fn restore(&mut self, failed: bool, _: &mut Option<CameraFrameMsg>) {
        if failed {
            self.vision.restore(self.checkpoint.clone());
        }
    }
}

impl Handler<TakeVisionStats> for VisionActor {
    type Result = MessageResult<TakeVisionStats>;
    fn handle(&mut self, _: TakeVisionStats, _: &mut Context<Self>) -> Self::Result {
        MessageResult(*self.node.vision.stats())
    }
}

impl Handler<CameraFrameMsg> for VisionActor {
    type Result = ();
    fn handle(&mut self, m: CameraFrameMsg, ctx: &mut Context<Self>) {
        self.receive(m, ctx)
    }
}

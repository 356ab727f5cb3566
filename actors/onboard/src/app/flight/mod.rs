//! The flight actors: each one [`Shell`] over a [`Node`], the component it runs (the estimator,
//! guidance, control, vision, a sensor source, a link, the flight log) with its ports. Every
//! input passes the fault gate and runs behind the panic guard; a caught panic stops the actor,
//! actix's `Supervisor` restarts it on the same address with its queue intact, and the node
//! restores its checkpoint, so that the restarted actor resumes exactly where it was and
//! handles the failed input again.

mod estimator;
mod guidance;
mod links;
mod log;
mod sensing;
mod shell;

pub use estimator::{CHECKPOINT_MAX_INPUTS, EstimatorActor, EstimatorInput, EstimatorNode};
pub use guidance::{ControlActor, ControlNode, GuidanceActor, GuidanceInput, GuidanceNode};
pub use links::{
    AutopilotLinkActor, AutopilotLinkNode, GroundStationLinkActor, GroundStationLinkNode,
    TakePipeline,
};
pub use log::{FlightLogActor, FlightLogNode, LogInput, NoRecorder, RunRecorder};
pub use sensing::{
    CameraSourceActor, ImuSourceActor, SourceActor, SourceMessage, SourceNode, VisionActor,
    VisionNode,
};
pub use shell::{Node, Shell};

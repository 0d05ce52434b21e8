//! One frame through the whole pipeline (SPEC 1-8), generic over the backend trait.
//!
//! [`Estimator::frame`] is the one place that shows the order of the stages:
//! contours (SPEC 1) -> segmentation input (downscale) -> segmentation net (SPEC 2) -> mask and
//! box per object and instance (SPEC 3) -> crop (SPEC 4) -> colour-code net (SPEC 5) -> sparse
//! sampling (SPEC 7) -> decode with every sign convention of the symmetric axes (SPEC 6) ->
//! RANSAC-EPnP (SPEC 8).
//!
//! A caller with several cores runs a frame with [`Estimator::frame_with`] and an
//! [`InstanceRunner`]: the core still runs the stages in their order and crops every instance,
//! and hands each crop to the runner, which may run its stages 6-8 ([`estimate_instance`], a
//! free function over any colour-code net and [`InstanceWorkspace`]) on other threads; the
//! result has the same bits.
//!
//! No allocation: every buffer lives in a caller-owned [`Workspace`] (slices sized by
//! [`WorkspaceLayout`], plus fixed arrays for the N correspondences), and time comes from a
//! caller-passed [`Clock`].
//!
//! Files: `config` (what a package sets), `workspace` (the caller's buffers), `timing` (clock
//! and per-stage times), `observer` (intermediate results), `error`, `frame` (the driver), `runner` (where the
//! per-instance stages run).

mod config;
mod error;
mod frame;
mod observer;
mod runner;
#[cfg(test)]
mod tests;
mod timing;
mod workspace;

pub use config::{ConfigError, EstimatorConfig, ObjectConfig};
pub use error::{EstimatorError, InstanceThreadFault, NetKind};
pub use frame::{
    Detection, Estimator, FoundInstance, FrameInstances, FrameResult, estimate_instance,
};
pub use observer::{CropObservation, NoObserver, StageObserver};
pub use runner::{CroppedInstance, InstanceOutcome, InstanceRunner, SerialInstances};
pub use timing::{Clock, NullClock, Stage, StageTimings};
pub use workspace::{
    FrameBuffers, InstanceWorkspace, PointBuffers, Workspace, WorkspaceError, WorkspaceLayout,
};

/// Most objects one package may hold.
pub const MAX_OBJECTS: usize = 16;
/// Most instances of one object per frame (components of its mask beyond this are dropped and
/// counted).
pub const MAX_INSTANCES: usize = 4;
/// Most detections per frame (objects x instances).
pub const MAX_DETECTIONS: usize = 32;

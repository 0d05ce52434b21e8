//! One frame through the whole pipeline (SPEC 1-8), generic over the backend trait.
//!
//! [`Estimator::frame`] is the one place that shows the order of the stages:
//! contours (SPEC 1) -> segmentation input (downscale) -> segmentation net (SPEC 2) -> mask and
//! box per object and instance (SPEC 3) -> crop (SPEC 4) -> colour-code net (SPEC 5) -> sparse
//! sampling (SPEC 7) -> decode with every sign convention of the symmetric axes (SPEC 6) ->
//! RANSAC-EPnP (SPEC 8).
//!
//! The same frame in parts, for a caller with several cores: [`Estimator::find_instances`]
//! (stages 1-4, once per frame), then per instance [`Estimator::crop_instance`] and
//! [`estimate_instance`] (a free function over any colour-code net and [`InstanceWorkspace`], so
//! that other threads can run the instances of one frame; the result has the same bits).
//!
//! No allocation: every buffer lives in a caller-owned [`Workspace`] (slices sized by
//! [`WorkspaceLayout`], plus fixed arrays for the N correspondences), and time comes from a
//! caller-passed [`Clock`].
//!
//! Files: `config` (what a package sets), `workspace` (the caller's buffers), `timing` (clock
//! and per-stage times), `observer` (intermediate results), `error`, `frame` (the driver).

mod config;
mod error;
mod frame;
mod observer;
#[cfg(test)]
mod tests;
mod timing;
mod workspace;

pub use config::{ConfigError, EstimatorConfig, ObjectConfig};
pub use error::{EstimatorError, NetKind};
pub use frame::{
    Detection, Estimator, FoundInstance, FrameInstances, FrameResult, estimate_instance,
};
pub use observer::{CropObservation, NoObserver, StageObserver};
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

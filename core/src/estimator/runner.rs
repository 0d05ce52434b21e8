//! Where a frame's per-instance stages run: the hook [`InstanceRunner`] through which
//! [`Estimator::frame_with`](super::Estimator::frame_with) hands each cropped instance to a
//! caller's threads, and [`SerialInstances`], the runner of [`Estimator::frame`](super::Estimator::frame)
//! (every instance at once, on the frame's thread, in the frame's own workspace).
//!
//! The core keeps the order of the stages: it finds the instances, crops each one (stage 5, on
//! the frame's thread: the crops read the frame's buffers) into a workspace the runner lends,
//! and hands it over; the runner runs stages 6-8 ([`estimate_instance`]) now or on another
//! thread with a colour-code net of its own, then reports every outcome in slot order. An
//! instance's result depends only on its crop, so it has the same bits on any thread.

use core::convert::Infallible;

use super::frame::{Detection, FoundInstance, estimate_instance};
use super::{
    Clock, EstimatorConfig, EstimatorError, InstanceWorkspace, MAX_DETECTIONS, StageObserver,
    StageTimings,
};
use crate::crop::CropTransform;
use crate::network::Network;
use crate::pnp::CameraIntrinsics;

/// One cropped instance handed to an [`InstanceRunner`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CroppedInstance {
    /// Position in the frame's order (0-based; object order, then instance order).
    pub slot: usize,
    /// The instance.
    pub instance: FoundInstance,
    /// Crop -> image transform of its crop.
    pub transform: CropTransform,
    /// The frame's camera.
    pub camera: CameraIntrinsics,
    /// Time of its crop (stage 5); the runner adds the times of stages 6-8.
    pub timings: StageTimings,
}

/// What became of one handed-over instance.
#[derive(Debug)]
pub struct InstanceOutcome<CE> {
    /// The instance's slot.
    pub slot: usize,
    /// Its detection, or why stages 6-8 failed (the segmentation error type is unused there).
    pub result: Result<Detection, EstimatorError<Infallible, CE>>,
    /// Its stage times (crop and stages 6-8).
    pub timings: StageTimings,
}

/// Runs stages 6-8 of a frame's instances for
/// [`Estimator::frame_with`](super::Estimator::frame_with), in this order per frame:
/// [`begin`](InstanceRunner::begin), then for each instance [`workspace`](InstanceRunner::workspace)
/// (the core crops into it) and [`submit`](InstanceRunner::submit), then one
/// [`collect`](InstanceRunner::collect).
pub trait InstanceRunner<Cc: Network, const N: usize> {
    /// A new frame with `count` instances to hand over (fewer when one fails).
    fn begin(&mut self, count: usize);

    /// The workspace the core crops instance `slot` into.
    fn workspace(&mut self, slot: usize) -> InstanceWorkspace<'_, N>;

    /// Stages 6-8 of the instance just cropped into [`InstanceRunner::workspace`]`(job.slot)`,
    /// now (with `cc`, the estimator's net) or later on another thread. `observer` sees the
    /// instance when it runs now; a runner that runs it elsewhere need not report it. Returns
    /// whether the frame should go on handing over instances (`false` once one has failed:
    /// the frame's error is the first in slot order, so the rest need not run).
    fn submit<C: Clock, O: StageObserver>(
        &mut self,
        cc: &mut Cc,
        config: &EstimatorConfig,
        clock: &mut C,
        observer: &mut O,
        job: CroppedInstance,
    ) -> bool;

    /// Waits for every submitted instance and calls `out` once for each, in slot order.
    fn collect<C: Clock, F: FnMut(InstanceOutcome<Cc::Error>)>(
        &mut self,
        cc: &mut Cc,
        config: &EstimatorConfig,
        clock: &mut C,
        out: F,
    );
}

/// The serial runner: each instance runs at once, on the calling thread, in one workspace.
pub struct SerialInstances<'a, 'w, const N: usize, CE> {
    iws: &'a mut InstanceWorkspace<'w, N>,
    outcomes: heapless::Vec<InstanceOutcome<CE>, MAX_DETECTIONS>,
    failed: bool,
}

impl<'a, 'w, const N: usize, CE> SerialInstances<'a, 'w, N, CE> {
    /// A runner over `iws` (e.g. the second half of [`Workspace::split`](super::Workspace::split)).
    pub fn new(iws: &'a mut InstanceWorkspace<'w, N>) -> Self {
        Self {
            iws,
            outcomes: heapless::Vec::new(),
            failed: false,
        }
    }
}

impl<Cc: Network, const N: usize> InstanceRunner<Cc, N> for SerialInstances<'_, '_, N, Cc::Error> {
    fn begin(&mut self, _count: usize) {
        self.outcomes.clear();
        self.failed = false;
    }

    fn workspace(&mut self, _slot: usize) -> InstanceWorkspace<'_, N> {
        InstanceWorkspace {
            cc_input: self.iws.cc_input,
            crop_contour: self.iws.crop_contour,
            cc_output: self.iws.cc_output,
            points: self.iws.points,
            surfaces: self.iws.surfaces,
        }
    }

    fn submit<C: Clock, O: StageObserver>(
        &mut self,
        cc: &mut Cc,
        config: &EstimatorConfig,
        clock: &mut C,
        observer: &mut O,
        job: CroppedInstance,
    ) -> bool {
        let mut timings = job.timings;
        let result = estimate_instance::<Infallible, _, N, _, _>(
            cc,
            config,
            &job.instance,
            &job.transform,
            self.iws,
            &job.camera,
            clock,
            observer,
            &mut timings,
        );
        self.failed |= result.is_err();
        // Capacity: a frame has at most MAX_DETECTIONS instances.
        let _ = self.outcomes.push(InstanceOutcome {
            slot: job.slot,
            result,
            timings,
        });
        !self.failed
    }

    fn collect<C: Clock, F: FnMut(InstanceOutcome<Cc::Error>)>(
        &mut self,
        _cc: &mut Cc,
        _config: &EstimatorConfig,
        _clock: &mut C,
        mut out: F,
    ) {
        // Submitted in slot order and run at once: already in order.
        for o in core::mem::take(&mut self.outcomes) {
            out(o);
        }
    }
}

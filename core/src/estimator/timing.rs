//! Time per stage: the caller's [`Clock`] (the core has no time source), the [`Stage`]s of a
//! frame and the [`StageTimings`] a frame reports.

/// A monotonic clock the caller provides (the core has no time source).
pub trait Clock {
    /// Monotonic time in nanoseconds (any origin).
    fn now_ns(&mut self) -> u64;
}

/// A clock that always reads 0 (timings all zero), for callers that do not time.
#[derive(Debug, Clone, Copy, Default)]
pub struct NullClock;

impl Clock for NullClock {
    fn now_ns(&mut self) -> u64 {
        0
    }
}

/// The stages of a frame, in pipeline order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Stage {
    /// SPEC 1: contour map of the full image.
    Contours = 0,
    /// Segmentation input tensor (RGB averaged, contour max-pooled at the downscale).
    SegInput,
    /// SPEC 2: the segmentation net.
    Segmentation,
    /// SPEC 3: softmax, mask and boxes of every object.
    Mask,
    /// SPEC 4: crop and the colour-code input tensor.
    Crop,
    /// SPEC 5: the colour-code net.
    ColorCode,
    /// SPEC 7: sparse sampling of 2D-3D correspondences.
    Sampling,
    /// SPEC 6 + 8: decode with every sign convention, RANSAC-EPnP.
    Pose,
}

impl Stage {
    /// Number of stages.
    pub const COUNT: usize = 8;
    /// Every stage, in pipeline order.
    pub const ALL: [Stage; Stage::COUNT] = [
        Stage::Contours,
        Stage::SegInput,
        Stage::Segmentation,
        Stage::Mask,
        Stage::Crop,
        Stage::ColorCode,
        Stage::Sampling,
        Stage::Pose,
    ];

    /// Short name for tables (`contours`, `seg_input`, ...).
    pub const fn name(self) -> &'static str {
        match self {
            Stage::Contours => "contours",
            Stage::SegInput => "seg_input",
            Stage::Segmentation => "seg_net",
            Stage::Mask => "mask",
            Stage::Crop => "crop",
            Stage::ColorCode => "cc_net",
            Stage::Sampling => "sampling",
            Stage::Pose => "pose",
        }
    }
}

/// Time spent per stage in one frame, ns (per-object stages summed over the detections).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StageTimings {
    /// Nanoseconds per stage, indexed by `Stage as usize`.
    pub ns: [u64; Stage::COUNT],
}

impl StageTimings {
    /// Time of one stage, ns.
    pub fn get(&self, stage: Stage) -> u64 {
        self.ns[stage as usize]
    }
    /// Sum over the stages, ns.
    pub fn total_ns(&self) -> u64 {
        self.ns.iter().fold(0u64, |a, b| a.saturating_add(*b))
    }
}

/// Adds the time between marks to the stages of a [`StageTimings`].
pub(super) struct Timer<'c, C: Clock> {
    clock: &'c mut C,
    last: u64,
}

impl<'c, C: Clock> Timer<'c, C> {
    pub(super) fn new(clock: &'c mut C) -> Self {
        let last = clock.now_ns();
        Self { clock, last }
    }
    /// Adds the time since the last mark to `stage`.
    pub(super) fn mark(&mut self, t: &mut StageTimings, stage: Stage) {
        let now = self.clock.now_ns();
        let i = stage as usize;
        t.ns[i] = t.ns[i].saturating_add(now.saturating_sub(self.last));
        self.last = now;
    }
}

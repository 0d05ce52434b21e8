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

use core::fmt;

use crate::colorcode::ColorCodeSpec;
use crate::contour::{ContourError, ContourParams, contour_map};
use crate::crop::{CropError, CropParams, CropSources, CropTransform, crop_for_colorcode};
use crate::image::{GrayViewMut, ImageError, PlanarF32View, PlanarF32ViewMut, Rgb8View};
use crate::mask::{
    CellGeometry, CellGrid, ClassScores, MaskError, MaskParams, ObjectBox, mask_scratch_len,
    object_mask, softmax_probabilities,
};
use crate::network::{Network, NetworkError, NetworkErrorKind, TensorShape};
use crate::pnp::{CameraIntrinsics, PnpError, PoseEstimate, RansacParams};
use crate::posestage::{PoseStageError, PoseStageParams, SurfaceTable, sample_codes, solve_pose};
use crate::sampling::SamplingError;

/// Most objects one package may hold.
pub const MAX_OBJECTS: usize = 16;
/// Most instances of one object per frame (components of its mask beyond this are dropped and
/// counted).
pub const MAX_INSTANCES: usize = 4;
/// Most detections per frame (objects x instances).
pub const MAX_DETECTIONS: usize = 32;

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

struct Timer<'c, C: Clock> {
    clock: &'c mut C,
    last: u64,
}

impl<'c, C: Clock> Timer<'c, C> {
    fn new(clock: &'c mut C) -> Self {
        let last = clock.now_ns();
        Self { clock, last }
    }
    /// Adds the time since the last mark to `stage`.
    fn mark(&mut self, t: &mut StageTimings, stage: Stage) {
        let now = self.clock.now_ns();
        let i = stage as usize;
        t.ns[i] = t.ns[i].saturating_add(now.saturating_sub(self.last));
        self.last = now;
    }
}

/// One object the estimator looks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectConfig {
    /// BOP object id (reported back).
    pub obj_id: u32,
    /// Segmentation channel, 1..=K.
    pub class_index: usize,
    /// Colour-code settings (SPEC 6).
    pub colorcode: ColorCodeSpec,
}

/// What the estimator needs to know about a model package.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorConfig {
    /// Image width, px.
    pub image_width: usize,
    /// Image height, px.
    pub image_height: usize,
    /// Downscale of the segmentation input (1, 2, 4 or 8).
    pub seg_downscale: usize,
    /// Crop side S, px.
    pub crop_size: usize,
    /// Sparse-sampling point budget (SPEC 7); must equal the workspace's capacity N.
    pub point_budget: usize,
    /// Contour threshold (SPEC 1).
    pub contour: ContourParams,
    /// Region-growing thresholds (SPEC 3).
    pub mask: MaskParams,
    /// RANSAC settings (SPEC 8).
    pub ransac: RansacParams,
    /// Point selection, code averaging and threshold of the pose stage ([`PoseStageParams`];
    /// the default is SPEC 7 and 8).
    pub pose: PoseStageParams,
    /// Most instances kept per object and frame, 0 = all (up to [`MAX_INSTANCES`]). The largest
    /// are kept (most cells at the high threshold, then most cells; ties in raster order), the
    /// rest count as dropped. A package whose objects appear at most once per scene (LM-O)
    /// uses 1: every further region is a false detection that would cost a colour-code run.
    pub max_instances_per_object: usize,
    /// The objects, any order; class indices must be 1..=K, each once.
    pub objects: heapless::Vec<ObjectConfig, MAX_OBJECTS>,
}

impl EstimatorConfig {
    /// Number of objects K.
    pub fn num_objects(&self) -> usize {
        self.objects.len()
    }

    /// Segmentation net size (width, height) in net px.
    pub fn seg_size(&self) -> (usize, usize) {
        let d = self.seg_downscale.max(1);
        (self.image_width / d, self.image_height / d)
    }

    /// Channels of the colour-code input: 5, plus K when K > 1.
    pub fn cc_input_channels(&self) -> usize {
        let k = self.num_objects();
        if k > 1 { 5 + k } else { 5 }
    }

    /// Expected shapes (seg input, seg output, cc input, cc output).
    pub fn shapes(&self) -> [TensorShape; 4] {
        let (w, h) = self.seg_size();
        let k = self.num_objects();
        let s = self.crop_size;
        [
            TensorShape::nchw(1, 4, h, w),
            TensorShape::nchw(1, k + 1, h, w),
            TensorShape::nchw(1, self.cc_input_channels(), s, s),
            TensorShape::nchw(1, 6, s, s),
        ]
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let (w, h, d) = (self.image_width, self.image_height, self.seg_downscale);
        if w == 0 || h == 0 {
            return Err(ConfigError::ZeroImage);
        }
        if d == 0 || w % d != 0 || h % d != 0 || CellGeometry::new(w, h, d).is_err() {
            return Err(ConfigError::Downscale(d));
        }
        if self.crop_size < 2 {
            return Err(ConfigError::CropSize(self.crop_size));
        }
        if self.point_budget < 4 {
            return Err(ConfigError::PointBudget(self.point_budget));
        }
        let k = self.objects.len();
        if k == 0 {
            return Err(ConfigError::NoObjects);
        }
        for (i, o) in self.objects.iter().enumerate() {
            if o.class_index == 0 || o.class_index > k {
                return Err(ConfigError::ClassIndex(o.class_index));
            }
            if self.objects[..i]
                .iter()
                .any(|p| p.class_index == o.class_index)
            {
                return Err(ConfigError::ClassIndex(o.class_index));
            }
        }
        self.mask
            .validate()
            .map_err(|_| ConfigError::MaskThresholds)?;
        self.pose.validate().map_err(ConfigError::PoseStage)?;
        Ok(())
    }
}

/// Why a configuration cannot run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ConfigError {
    /// Image width or height is 0.
    ZeroImage,
    /// The downscale does not divide the image size or the 8 px cell.
    Downscale(usize),
    /// Crop side below 2 px.
    CropSize(usize),
    /// Point budget below 4, or not the workspace capacity N.
    PointBudget(usize),
    /// No object.
    NoObjects,
    /// A class index is 0, above K, or repeated.
    ClassIndex(usize),
    /// Mask thresholds are not descending in (0, 1).
    MaskThresholds,
    /// Pose-stage settings out of range.
    PoseStage(PoseStageError),
}

/// Buffer lengths a [`Workspace`] needs for a configuration (elements).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WorkspaceLayout {
    /// Contour map, u8, width x height.
    pub contour: usize,
    /// Segmentation input, f32, 4 x seg w x seg h.
    pub seg_input: usize,
    /// Segmentation output (logits), f32, (K+1) x seg w x seg h.
    pub seg_output: usize,
    /// Softmax probabilities, f32, (K+1) x seg w x seg h.
    pub probabilities: usize,
    /// Mask scratch, u8.
    pub mask_scratch: usize,
    /// Colour-code input, f32, (5[+K]) x S x S.
    pub cc_input: usize,
    /// Contour crop, u8, S x S.
    pub crop_contour: usize,
    /// Colour-code output, f32, 6 x S x S.
    pub cc_output: usize,
}

impl WorkspaceLayout {
    /// Lengths for `config`.
    pub fn for_config(config: &EstimatorConfig) -> Self {
        let (w, h) = (config.image_width, config.image_height);
        let (sw, sh) = config.seg_size();
        let k = config.num_objects();
        let s = config.crop_size;
        let (cols, rows) = CellGeometry::new(w, h, config.seg_downscale.max(1))
            .map(|g| g.grid_size())
            .unwrap_or((0, 0));
        Self {
            contour: w * h,
            seg_input: 4 * sw * sh,
            seg_output: (k + 1) * sw * sh,
            probabilities: (k + 1) * sw * sh,
            mask_scratch: mask_scratch_len(cols, rows),
            cc_input: config.cc_input_channels() * s * s,
            crop_contour: s * s,
            cc_output: 6 * s * s,
        }
    }
}

/// Fixed-capacity correspondence buffers for up to `N` points (the point budget), part of the
/// [`Workspace`]. About 96 x N bytes: allocate it once (e.g. boxed on the host).
#[derive(Clone)]
pub struct PointBuffers<const N: usize> {
    /// Number of valid points.
    pub len: usize,
    /// Image points, px (SPEC conventions: pixel centres at +0.5).
    pub image_px: [[f64; 2]; N],
    /// The same points in crop px (for pictures).
    pub crop_px: [[f64; 2]; N],
    /// Colour code at each point, [0, 1].
    pub code: [[f32; 3]; N],
    /// Symmetry code at each point (the net's tanh channels), [-1, 1].
    pub sym: [[f32; 3]; N],
    /// Whether the point's code is the mean of a window of codes
    /// ([`crate::posestage::PoseStageParams::code_window_radius`]) rather than its own.
    pub averaged: [bool; N],
    /// Decoded model points, mm (of the decoding being scored).
    pub model_mm: [[f64; 3]; N],
}

impl<const N: usize> PointBuffers<N> {
    /// Empty buffers.
    pub const fn new() -> Self {
        Self {
            len: 0,
            image_px: [[0.0; 2]; N],
            crop_px: [[0.0; 2]; N],
            code: [[0.0; 3]; N],
            sym: [[0.0; 3]; N],
            averaged: [false; N],
            model_mm: [[0.0; 3]; N],
        }
    }
}

impl<const N: usize> Default for PointBuffers<N> {
    fn default() -> Self {
        Self::new()
    }
}

/// The caller-owned buffers of one estimator: slices of [`WorkspaceLayout`] lengths (checked
/// at each frame) and the correspondence buffers.
pub struct Workspace<'a, const N: usize> {
    /// Contour map of the frame (0/1), width x height.
    pub contour: &'a mut [u8],
    /// Segmentation input tensor.
    pub seg_input: &'a mut [f32],
    /// Segmentation logits.
    pub seg_output: &'a mut [f32],
    /// Softmax probabilities of the segmentation.
    pub probabilities: &'a mut [f32],
    /// Mask scratch.
    pub mask_scratch: &'a mut [u8],
    /// Colour-code input tensor (of the last crop).
    pub cc_input: &'a mut [f32],
    /// Contour crop (0/1) of the last crop.
    pub crop_contour: &'a mut [u8],
    /// Colour-code output tensor (of the last crop).
    pub cc_output: &'a mut [f32],
    /// Correspondences of the last detection.
    pub points: &'a mut PointBuffers<N>,
    /// The objects' surface tables, indexed as [`EstimatorConfig::objects`] (built by the caller
    /// at load time); may be empty when [`PoseStageParams::surface_grid`] is 0.
    pub surfaces: &'a [Option<SurfaceTable<'a>>],
}

impl<const N: usize> Workspace<'_, N> {
    fn check(&self, l: &WorkspaceLayout) -> Result<(), WorkspaceError> {
        let pairs: [(&'static str, usize, usize); 5] = [
            ("contour", self.contour.len(), l.contour),
            ("seg_input", self.seg_input.len(), l.seg_input),
            ("seg_output", self.seg_output.len(), l.seg_output),
            ("probabilities", self.probabilities.len(), l.probabilities),
            ("mask_scratch", self.mask_scratch.len(), l.mask_scratch),
        ];
        check_lengths(&pairs)?;
        check_instance_lengths(
            [
                self.cc_input.len(),
                self.crop_contour.len(),
                self.cc_output.len(),
            ],
            l,
        )
    }
}

impl<'a, const N: usize> Workspace<'a, N> {
    /// The frame-wide buffers (read by the crops) and the per-instance ones, apart.
    pub fn split(&mut self) -> (FrameBuffers<'_>, InstanceWorkspace<'_, N>) {
        (
            FrameBuffers {
                contour: self.contour,
                probabilities: self.probabilities,
            },
            InstanceWorkspace {
                cc_input: self.cc_input,
                crop_contour: self.crop_contour,
                cc_output: self.cc_output,
                points: self.points,
                surfaces: self.surfaces,
            },
        )
    }
}

/// The frame-wide results the crops read: the contour map and the softmax probabilities that
/// [`Estimator::find_instances`] left in the [`Workspace`].
#[derive(Debug, Clone, Copy)]
pub struct FrameBuffers<'a> {
    /// Contour map (0/1), width x height.
    pub contour: &'a [u8],
    /// Softmax probabilities, (K+1) x seg w x seg h.
    pub probabilities: &'a [f32],
}

/// The buffers of one instance's stages 5-8 (lengths of [`WorkspaceLayout`]'s `cc_input`,
/// `crop_contour`, `cc_output`): part of a [`Workspace`] ([`Workspace::split`]) or owned by a
/// thread that runs instances of the frame in parallel.
pub struct InstanceWorkspace<'a, const N: usize> {
    /// Colour-code input tensor.
    pub cc_input: &'a mut [f32],
    /// Contour crop (0/1).
    pub crop_contour: &'a mut [u8],
    /// Colour-code output tensor.
    pub cc_output: &'a mut [f32],
    /// Correspondences.
    pub points: &'a mut PointBuffers<N>,
    /// The objects' surface tables, as [`Workspace::surfaces`].
    pub surfaces: &'a [Option<SurfaceTable<'a>>],
}

impl<const N: usize> InstanceWorkspace<'_, N> {
    fn check(&self, l: &WorkspaceLayout) -> Result<(), WorkspaceError> {
        check_instance_lengths(
            [
                self.cc_input.len(),
                self.crop_contour.len(),
                self.cc_output.len(),
            ],
            l,
        )
    }
}

/// The per-instance buffers' lengths (`cc_input`, `crop_contour`, `cc_output`) against `l`.
fn check_instance_lengths(lens: [usize; 3], l: &WorkspaceLayout) -> Result<(), WorkspaceError> {
    check_lengths(&[
        ("cc_input", lens[0], l.cc_input),
        ("crop_contour", lens[1], l.crop_contour),
        ("cc_output", lens[2], l.cc_output),
    ])
}

/// The first (buffer, length, needed length) whose lengths differ, as an error.
fn check_lengths(pairs: &[(&'static str, usize, usize)]) -> Result<(), WorkspaceError> {
    for &(buffer, len, needed) in pairs {
        if len != needed {
            return Err(WorkspaceError {
                buffer,
                len,
                needed,
            });
        }
    }
    Ok(())
}

/// A workspace buffer of the wrong length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WorkspaceError {
    /// Which buffer.
    pub buffer: &'static str,
    /// Its length.
    pub len: usize,
    /// The length the layout needs.
    pub needed: usize,
}

/// One detected instance of an object, with its pose or why it has none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// BOP object id.
    pub obj_id: u32,
    /// Segmentation channel of the object.
    pub class_index: usize,
    /// Instance number within the object, 0-based (raster order of the mask components).
    pub instance: usize,
    /// Box of the instance, image px.
    pub bbox: ObjectBox,
    /// Sampled correspondences.
    pub points: usize,
    /// The pose (best of the 2^|A| sign conventions), or the PnP error.
    pub pose: Result<PoseEstimate, PnpError>,
    /// Sign flips of the winning decoding: bit i set = symmetry channel i negated.
    pub sign_flips: u8,
}

impl Detection {
    /// Confidence in [0, 1]: RANSAC inliers / sampled points (0 without a pose).
    pub fn score(&self) -> f64 {
        match &self.pose {
            Ok(p) if self.points > 0 => p.inliers as f64 / self.points as f64,
            _ => 0.0,
        }
    }
}

/// Everything one frame found.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameResult {
    /// Detections, in object (config) order then instance order.
    pub detections: heapless::Vec<Detection, MAX_DETECTIONS>,
    /// Objects asked for but absent (no cell at the seed threshold).
    pub absent: heapless::Vec<u32, MAX_OBJECTS>,
    /// Instances beyond [`EstimatorConfig::max_instances_per_object`] or [`MAX_INSTANCES`] per
    /// object, or beyond [`MAX_DETECTIONS`] per frame, dropped.
    pub dropped_instances: usize,
    /// Contour pixels of the frame.
    pub contour_pixels: usize,
    /// Time per stage.
    pub timings: StageTimings,
}

/// Which net an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum NetKind {
    /// The segmentation net.
    Segmentation,
    /// The colour-code net.
    ColorCode,
}

/// Why a frame (or an estimator) could not run. Absent objects and failed poses are results,
/// not errors.
#[derive(Debug)]
pub enum EstimatorError<SE, CE> {
    /// The configuration is unusable.
    Config(ConfigError),
    /// A net's shape differs from what the configuration needs.
    NetShape {
        /// Which net.
        net: NetKind,
        /// `input` or `output`.
        which: &'static str,
        /// Needed shape.
        expected: TensorShape,
        /// The net's shape.
        actual: TensorShape,
    },
    /// A workspace buffer has the wrong length.
    Workspace(WorkspaceError),
    /// The image is not the configured size.
    ImageSize {
        /// Configured (width, height), px.
        expected: (usize, usize),
        /// Given (width, height), px.
        actual: (usize, usize),
    },
    /// An object id asked for is not configured.
    UnknownObject(u32),
    /// A [`FoundInstance`] names an object index the configuration does not have.
    InstanceObject(usize),
    /// The pose stage needs a surface table ([`PoseStageParams::surface_grid`] > 0) and the
    /// workspace has none for this object, or one of another grid size.
    SurfaceTable {
        /// BOP id of the object.
        obj_id: u32,
        /// The configured cells per axis.
        expected_side: usize,
        /// The table's cells per axis (`None`: no table).
        side: Option<usize>,
    },
    /// The contour stage failed.
    Contour(ContourError),
    /// The mask stage failed.
    Mask(MaskError),
    /// The crop stage failed.
    Crop(CropError),
    /// The sampling stage failed.
    Sampling(SamplingError),
    /// A buffer view could not be made.
    Image(ImageError),
    /// The segmentation net failed.
    Segmentation(SE),
    /// The colour-code net failed.
    ColorCodeNet(CE),
}

impl<SE: NetworkError, CE: NetworkError> EstimatorError<SE, CE> {
    /// The backend error kind when a net failed.
    pub fn network_kind(&self) -> Option<NetworkErrorKind> {
        match self {
            Self::Segmentation(e) => Some(e.kind()),
            Self::ColorCodeNet(e) => Some(e.kind()),
            _ => None,
        }
    }
}

impl<SE: fmt::Display, CE: fmt::Display> fmt::Display for EstimatorError<SE, CE> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config(e) => write!(f, "invalid estimator configuration: {e:?}"),
            Self::NetShape {
                net,
                which,
                expected,
                actual,
            } => write!(
                f,
                "{net:?} net {which} shape is {actual}, the configuration needs {expected}"
            ),
            Self::Workspace(e) => write!(
                f,
                "workspace buffer {} holds {} elements, needs {}",
                e.buffer, e.len, e.needed
            ),
            Self::ImageSize { expected, actual } => write!(
                f,
                "image is {}x{}, the model expects {}x{}",
                actual.0, actual.1, expected.0, expected.1
            ),
            Self::UnknownObject(id) => write!(f, "object {id} is not in the model"),
            Self::InstanceObject(i) => {
                write!(
                    f,
                    "instance of object index {i}, which the model does not have"
                )
            }
            Self::SurfaceTable {
                obj_id,
                expected_side,
                side,
            } => match side {
                Some(g) => write!(
                    f,
                    "object {obj_id}: surface table of {g} cells per axis, the pose stage needs {expected_side}"
                ),
                None => write!(
                    f,
                    "object {obj_id}: no surface table, the pose stage needs one of {expected_side} cells per axis"
                ),
            },
            Self::Contour(e) => write!(f, "contour stage: {e}"),
            Self::Mask(e) => write!(f, "mask stage: {e}"),
            Self::Crop(e) => write!(f, "crop stage: {e}"),
            Self::Sampling(e) => write!(f, "sampling stage: {e}"),
            Self::Image(e) => write!(f, "buffer: {e}"),
            Self::Segmentation(e) => write!(f, "segmentation net: {e}"),
            Self::ColorCodeNet(e) => write!(f, "colour-code net: {e}"),
        }
    }
}

impl<SE: fmt::Debug + fmt::Display, CE: fmt::Debug + fmt::Display> core::error::Error
    for EstimatorError<SE, CE>
{
}

/// What [`StageObserver::crop`] sees of one detection.
#[derive(Debug, Clone, Copy)]
pub struct CropObservation<'a> {
    /// BOP object id.
    pub obj_id: u32,
    /// Instance number.
    pub instance: usize,
    /// Box of the instance, image px.
    pub bbox: ObjectBox,
    /// The colour-code net's input (RGB in [-1, 1], contour, probabilities), S x S.
    pub cc_input: PlanarF32View<'a>,
    /// The colour-code net's output (3 colour code, 3 symmetry code), S x S.
    pub cc_output: PlanarF32View<'a>,
    /// Sampled points in crop px.
    pub points_crop_px: &'a [[f64; 2]],
    /// The same points in image px.
    pub points_image_px: &'a [[f64; 2]],
}

/// Sees the intermediate results of a frame (for stage pictures and debugging); every method
/// does nothing by default.
pub trait StageObserver {
    /// After the segmentation: softmax probabilities, K + 1 planes at the segmentation size.
    fn segmentation(&mut self, _probabilities: &PlanarF32View<'_>) {}
    /// After the mask stage of one object: the cell layers.
    fn mask(&mut self, _obj_id: u32, _grid: &CellGrid<'_>) {}
    /// After the colour-code net and the sampling of one detection.
    fn crop(&mut self, _crop: &CropObservation<'_>) {}
}

/// An observer that looks at nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;

impl StageObserver for NoObserver {}

/// The whole pipeline over two backends (segmentation `Seg`, colour code `Cc`).
pub struct Estimator<Seg: Network, Cc: Network> {
    seg: Seg,
    cc: Cc,
    config: EstimatorConfig,
    layout: WorkspaceLayout,
}

impl<Seg: Network, Cc: Network> Estimator<Seg, Cc> {
    /// Checks the configuration and the nets' shapes against it.
    pub fn new(
        seg: Seg,
        cc: Cc,
        config: EstimatorConfig,
    ) -> Result<Self, EstimatorError<Seg::Error, Cc::Error>> {
        config.validate().map_err(EstimatorError::Config)?;
        let [si, so, ci, co] = config.shapes();
        let checks = [
            (NetKind::Segmentation, "input", si, seg.input_shape()),
            (NetKind::Segmentation, "output", so, seg.output_shape()),
            (NetKind::ColorCode, "input", ci, cc.input_shape()),
            (NetKind::ColorCode, "output", co, cc.output_shape()),
        ];
        for (net, which, expected, actual) in checks {
            if expected != actual {
                return Err(EstimatorError::NetShape {
                    net,
                    which,
                    expected,
                    actual,
                });
            }
        }
        let layout = WorkspaceLayout::for_config(&config);
        Ok(Self {
            seg,
            cc,
            config,
            layout,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// The buffer lengths a [`Workspace`] needs.
    pub fn layout(&self) -> WorkspaceLayout {
        self.layout
    }

    /// The two nets (e.g. to warm them up).
    pub fn networks_mut(&mut self) -> (&mut Seg, &mut Cc) {
        (&mut self.seg, &mut self.cc)
    }

    /// Runs one frame; `objects` selects BOP ids (`None`: all configured objects).
    pub fn frame<const N: usize, C: Clock>(
        &mut self,
        rgb: &Rgb8View<'_>,
        camera: &CameraIntrinsics,
        objects: Option<&[u32]>,
        ws: &mut Workspace<'_, N>,
        clock: &mut C,
    ) -> Result<FrameResult, EstimatorError<Seg::Error, Cc::Error>> {
        self.frame_observed(rgb, camera, objects, ws, clock, &mut NoObserver)
    }

    /// [`Estimator::frame`] with an observer of the intermediate stages. The pipeline, in order:
    /// [`Estimator::find_instances`], then [`Estimator::crop_instance`] and [`estimate_instance`]
    /// for each instance found (a caller with several cores can run the latter on other threads,
    /// each with its own colour-code net and [`InstanceWorkspace`]: same bits).
    pub fn frame_observed<const N: usize, C: Clock, O: StageObserver>(
        &mut self,
        rgb: &Rgb8View<'_>,
        camera: &CameraIntrinsics,
        objects: Option<&[u32]>,
        ws: &mut Workspace<'_, N>,
        clock: &mut C,
        observer: &mut O,
    ) -> Result<FrameResult, EstimatorError<Seg::Error, Cc::Error>> {
        let found = self.find_instances(rgb, objects, ws, clock, observer)?;
        let mut result = found.result;
        let (frame, mut iws) = ws.split();
        for inst in found.instances.iter() {
            let transform =
                self.crop_instance(rgb, &frame, inst, &mut iws, clock, &mut result.timings)?;
            let det = estimate_instance(
                &mut self.cc,
                &self.config,
                inst,
                &transform,
                &mut iws,
                camera,
                clock,
                observer,
                &mut result.timings,
            )?;
            // Capacity: `instances` has at most MAX_DETECTIONS entries.
            let _ = result.detections.push(det);
        }
        Ok(result)
    }

    /// Stages 1-4 of a frame (SPEC 1-3): contours, segmentation input and net, probabilities,
    /// then mask and box of every selected object. The returned result has no detections yet
    /// (its absent objects, dropped instances, contour pixels and timings of these stages are
    /// final); the workspace keeps the contour map and the probabilities for the crops.
    pub fn find_instances<const N: usize, C: Clock, O: StageObserver>(
        &mut self,
        rgb: &Rgb8View<'_>,
        objects: Option<&[u32]>,
        ws: &mut Workspace<'_, N>,
        clock: &mut C,
        observer: &mut O,
    ) -> Result<FrameInstances, EstimatorError<Seg::Error, Cc::Error>> {
        let cfg = &self.config;
        let (w, h) = (cfg.image_width, cfg.image_height);
        if rgb.size() != (w, h) {
            return Err(EstimatorError::ImageSize {
                expected: (w, h),
                actual: rgb.size(),
            });
        }
        // The sampler's budget is the workspace's compile-time N.
        if cfg.point_budget != N {
            return Err(EstimatorError::Config(ConfigError::PointBudget(
                cfg.point_budget,
            )));
        }
        ws.check(&self.layout).map_err(EstimatorError::Workspace)?;
        if let Some(ids) = objects {
            for id in ids {
                if !cfg.objects.iter().any(|o| o.obj_id == *id) {
                    return Err(EstimatorError::UnknownObject(*id));
                }
            }
        }
        let mut t = StageTimings::default();
        let mut timer = Timer::new(clock);
        let mut result = FrameResult {
            detections: heapless::Vec::new(),
            absent: heapless::Vec::new(),
            dropped_instances: 0,
            contour_pixels: 0,
            timings: t,
        };
        let k = cfg.num_objects();
        let (sw, sh) = cfg.seg_size();
        let d = cfg.seg_downscale;

        // 1. Contours of the full-resolution image (SPEC 1).
        let mut contour = GrayViewMut::packed(ws.contour, w, h).map_err(EstimatorError::Image)?;
        result.contour_pixels =
            contour_map(rgb, &cfg.contour, &mut contour).map_err(EstimatorError::Contour)?;
        timer.mark(&mut t, Stage::Contours);

        // 2. Segmentation input: RGB averaged, contour max-pooled over d x d blocks.
        segmentation_input(rgb, &contour.as_view(), d, ws.seg_input)?;
        timer.mark(&mut t, Stage::SegInput);

        // 3. Segmentation net (SPEC 2).
        self.seg
            .run(ws.seg_input, ws.seg_output)
            .map_err(EstimatorError::Segmentation)?;
        timer.mark(&mut t, Stage::Segmentation);

        // 4. Probabilities, then mask and boxes per object (SPEC 3).
        let logits =
            PlanarF32View::packed(ws.seg_output, k + 1, sw, sh).map_err(EstimatorError::Image)?;
        {
            let mut probs = PlanarF32ViewMut::packed(ws.probabilities, k + 1, sw, sh)
                .map_err(EstimatorError::Image)?;
            softmax_probabilities(&logits, &mut probs).map_err(EstimatorError::Mask)?;
        }
        let probs = PlanarF32View::packed(ws.probabilities, k + 1, sw, sh)
            .map_err(EstimatorError::Image)?;
        observer.segmentation(&probs);
        let geometry = CellGeometry::new(w, h, d).map_err(EstimatorError::Mask)?;
        // Boxes of every selected object first (one mask pass each), then the per-detection
        // stages, so the timings of the two phases stay apart.
        let mut found: heapless::Vec<FoundInstance, MAX_DETECTIONS> = heapless::Vec::new();
        for (oi, obj) in cfg.objects.iter().enumerate() {
            if objects.is_some_and(|ids| !ids.contains(&obj.obj_id)) {
                continue;
            }
            // The probabilities are computed once above (the crops need them); thresholding them
            // costs no exponentials, where the logit form costs one or more per pixel and object.
            let scores = ClassScores::Probability {
                planes: probs,
                channel: obj.class_index,
            };
            let mask = object_mask::<MAX_INSTANCES>(&scores, &geometry, &cfg.mask, ws.mask_scratch)
                .map_err(EstimatorError::Mask)?;
            observer.mask(obj.obj_id, &mask.grid);
            result.dropped_instances += mask.dropped_instances;
            if mask.instances.is_empty() {
                // Absent: a result. Capacity equals MAX_OBJECTS >= configured objects.
                let _ = result.absent.push(obj.obj_id);
                continue;
            }
            let keep = kept_instances(&mask.instances, cfg.max_instances_per_object);
            for (ii, inst) in mask.instances.iter().enumerate() {
                let f = FoundInstance {
                    object: oi,
                    instance: ii,
                    bbox: inst.bbox,
                };
                // over the per-object limit, or past the frame's capacity: dropped
                if keep & (1 << ii) == 0 || found.push(f).is_err() {
                    result.dropped_instances += 1;
                }
            }
        }
        timer.mark(&mut t, Stage::Mask);
        result.timings = t;
        Ok(FrameInstances {
            instances: found,
            result,
        })
    }

    /// Stage 5 of one instance (SPEC 4): crops RGB (`rgb`, the image given to
    /// [`Estimator::find_instances`]), contour and probabilities of the frame that it left in
    /// `frame` to S x S, the colour-code net's input, into `iws`. Adds its time to `timings`;
    /// returns the crop -> image transform.
    #[allow(clippy::too_many_arguments)]
    pub fn crop_instance<const N: usize, C: Clock>(
        &self,
        rgb: &Rgb8View<'_>,
        frame: &FrameBuffers<'_>,
        instance: &FoundInstance,
        iws: &mut InstanceWorkspace<'_, N>,
        clock: &mut C,
        timings: &mut StageTimings,
    ) -> Result<CropTransform, EstimatorError<Seg::Error, Cc::Error>> {
        let cfg = &self.config;
        let mut timer = Timer::new(clock);
        iws.check(&self.layout).map_err(EstimatorError::Workspace)?;
        let obj = cfg
            .objects
            .get(instance.object)
            .ok_or(EstimatorError::InstanceObject(instance.object))?;
        let (w, h) = (cfg.image_width, cfg.image_height);
        let (sw, sh) = cfg.seg_size();
        let k = cfg.num_objects();
        let contour =
            crate::image::GrayView::packed(frame.contour, w, h).map_err(EstimatorError::Image)?;
        let probs = PlanarF32View::packed(frame.probabilities, k + 1, sw, sh)
            .map_err(EstimatorError::Image)?;
        let sources = CropSources {
            rgb: *rgb,
            contour,
            probabilities: probs,
            prob_downscale: cfg.seg_downscale,
            target: obj.class_index,
            objects: if k > 1 { &CLASS_PLANES[1..=k] } else { &[] },
        };
        let s = cfg.crop_size;
        let mut tensor = PlanarF32ViewMut::packed(iws.cc_input, cfg.cc_input_channels(), s, s)
            .map_err(EstimatorError::Image)?;
        let mut crop_contour =
            GrayViewMut::packed(iws.crop_contour, s, s).map_err(EstimatorError::Image)?;
        let transform = crop_for_colorcode(
            &sources,
            &instance.bbox,
            &CropParams { size: s },
            &mut tensor,
            Some(&mut crop_contour),
            None,
        )
        .map_err(EstimatorError::Crop)?;
        timer.mark(timings, Stage::Crop);
        Ok(transform)
    }
}

/// One instance the mask stage found (input of the per-detection stages).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FoundInstance {
    /// Index of the object in [`EstimatorConfig::objects`].
    pub object: usize,
    /// Instance number within the object, 0-based (raster order of the mask components).
    pub instance: usize,
    /// Box of the instance, image px.
    pub bbox: ObjectBox,
}

/// What [`Estimator::find_instances`] returns: the instances to estimate, in object (config)
/// order then instance order, and the frame's result so far (no detections yet).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameInstances {
    /// The instances, at most [`MAX_DETECTIONS`].
    pub instances: heapless::Vec<FoundInstance, MAX_DETECTIONS>,
    /// Absent objects, dropped instances, contour pixels and the timings of stages 1-4.
    pub result: FrameResult,
}

/// Stages 6-8 of one instance cropped by [`Estimator::crop_instance`] into `iws`: the
/// colour-code net (SPEC 5), sparse sampling (SPEC 7), decoding with each sign convention
/// (SPEC 6) and RANSAC-EPnP (SPEC 8). A free function over its own net so that several
/// threads, each with a net and an [`InstanceWorkspace`], can run the instances of one frame:
/// the result depends only on the crop, so it has the same bits on any thread. Adds its times
/// to `timings`. `SE` is the caller's segmentation error type (unused here).
#[allow(clippy::too_many_arguments)]
pub fn estimate_instance<SE, Cc: Network, const N: usize, C: Clock, O: StageObserver>(
    cc: &mut Cc,
    config: &EstimatorConfig,
    instance: &FoundInstance,
    transform: &CropTransform,
    iws: &mut InstanceWorkspace<'_, N>,
    camera: &CameraIntrinsics,
    clock: &mut C,
    observer: &mut O,
    timings: &mut StageTimings,
) -> Result<Detection, EstimatorError<SE, Cc::Error>> {
    let mut timer = Timer::new(clock);
    if config.point_budget != N {
        return Err(EstimatorError::Config(ConfigError::PointBudget(
            config.point_budget,
        )));
    }
    iws.check(&WorkspaceLayout::for_config(config))
        .map_err(EstimatorError::Workspace)?;
    let obj = config
        .objects
        .get(instance.object)
        .ok_or(EstimatorError::InstanceObject(instance.object))?;
    let g = config.pose.surface_grid;
    let surface = if g == 0 {
        None
    } else {
        match iws.surfaces.get(instance.object).copied().flatten() {
            Some(t) if t.side() == g => Some(t),
            other => {
                return Err(EstimatorError::SurfaceTable {
                    obj_id: obj.obj_id,
                    expected_side: g,
                    side: other.map(|t| t.side()),
                });
            }
        }
    };
    // 6. Colour-code net (SPEC 5).
    cc.run(iws.cc_input, iws.cc_output)
        .map_err(EstimatorError::ColorCodeNet)?;
    timer.mark(timings, Stage::ColorCode);

    // 7. Sparse sampling of contour AND on-object pixels (SPEC 7), to image px.
    let s = config.crop_size;
    let cc_in = PlanarF32View::packed(iws.cc_input, config.cc_input_channels(), s, s)
        .map_err(EstimatorError::Image)?;
    let cc_out = PlanarF32View::packed(iws.cc_output, 6, s, s).map_err(EstimatorError::Image)?;
    let crop_contour =
        crate::image::GrayView::packed(iws.crop_contour, s, s).map_err(EstimatorError::Image)?;
    let n = sample_codes(
        &cc_out,
        &crop_contour,
        transform,
        &obj.colorcode,
        &config.pose,
        iws.points,
    )
    .map_err(EstimatorError::Sampling)?;
    timer.mark(timings, Stage::Sampling);
    observer.crop(&CropObservation {
        obj_id: obj.obj_id,
        instance: instance.instance,
        bbox: instance.bbox,
        cc_input: cc_in,
        cc_output: cc_out,
        points_crop_px: &iws.points.crop_px[..n],
        points_image_px: &iws.points.image_px[..n],
    });

    // 8. Decode with each sign convention of the symmetric axes (SPEC 6), RANSAC-EPnP on each
    // (SPEC 8), keep the best.
    let (pose, sign_flips) = solve_pose(
        &obj.colorcode,
        &config.pose,
        iws.points,
        n,
        camera,
        &config.ransac,
        transform,
        surface.as_ref(),
    );
    timer.mark(timings, Stage::Pose);
    Ok(Detection {
        obj_id: obj.obj_id,
        class_index: obj.class_index,
        instance: instance.instance,
        bbox: instance.bbox,
        points: n,
        pose,
        sign_flips,
    })
}

/// Bit set of the instances to keep (bit i = instance i): the `max` largest by (high cells,
/// cells), ties to the earlier one in raster order; all of them when `max` is 0 or not less
/// than their number.
fn kept_instances(instances: &[crate::mask::ObjectInstance], max: usize) -> u64 {
    let n = instances.len().min(64);
    let all = if n == 64 { u64::MAX } else { (1u64 << n) - 1 };
    if max == 0 || max >= n {
        return all;
    }
    let mut keep = 0u64;
    for _ in 0..max {
        let mut best: Option<usize> = None;
        for (i, inst) in instances.iter().enumerate().take(n) {
            if keep & (1 << i) != 0 {
                continue;
            }
            let better = match best {
                None => true,
                Some(b) => {
                    (inst.high_cells, inst.cells) > (instances[b].high_cells, instances[b].cells)
                }
            };
            if better {
                best = Some(i);
            }
        }
        if let Some(b) = best {
            keep |= 1 << b;
        }
    }
    keep
}

/// The segmentation net's input (SPEC 2): planes R, G, B as `x / 127.5 - 1` averaged over
/// `d x d` blocks, then the contour map max-pooled over the same blocks; `out` holds
/// `4 x (h / d) x (w / d)` floats.
pub fn segmentation_input<SE, CE>(
    rgb: &Rgb8View<'_>,
    contour: &crate::image::GrayView<'_>,
    d: usize,
    out: &mut [f32],
) -> Result<(), EstimatorError<SE, CE>> {
    let (w, h) = rgb.size();
    crate::image::ensure_same_size((w, h), contour.size()).map_err(EstimatorError::Image)?;
    if d == 0 || w % d != 0 || h % d != 0 {
        return Err(EstimatorError::Config(ConfigError::Downscale(d)));
    }
    let (sw, sh) = (w / d, h / d);
    let mut view = PlanarF32ViewMut::packed(out, 4, sw, sh).map_err(EstimatorError::Image)?;
    // Sum of d x d bytes is exact in u32; one division per value keeps it deterministic.
    let norm = 1.0 / (127.5 * (d * d) as f32);
    for y in 0..sh {
        for x in 0..sw {
            let mut sum = [0u32; 3];
            let mut edge = 0u8;
            for yy in y * d..(y + 1) * d {
                let row = rgb.row(yy);
                let crow = contour.row(yy);
                for xx in x * d..(x + 1) * d {
                    sum[0] += u32::from(row[3 * xx]);
                    sum[1] += u32::from(row[3 * xx + 1]);
                    sum[2] += u32::from(row[3 * xx + 2]);
                    edge = edge.max(crow[xx]);
                }
            }
            for (c, s) in sum.iter().enumerate() {
                view.plane_row_mut(c, y)[x] = *s as f32 * norm - 1.0;
            }
            view.plane_row_mut(3, y)[x] = f32::from(u8::from(edge != 0));
        }
    }
    Ok(())
}

/// Probability planes of the classes 1..=K, in order (the multi-object colour-code input).
const CLASS_PLANES: [usize; MAX_OBJECTS + 1] = {
    let mut a = [0usize; MAX_OBJECTS + 1];
    let mut i = 0;
    while i <= MAX_OBJECTS {
        a[i] = i;
        i += 1;
    }
    a
};

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::colorcode::{ColorCodeMode, IDENTITY};
    use std::boxed::Box;
    use std::vec;
    use std::vec::Vec;

    /// Test scene: 128 x 96 image whose R and G encode the pixel's column and row (so a fake
    /// net can tell, from its input alone, where a pixel came from), B a checkerboard of 8 px
    /// squares (contours), and a textured plane (model z = 0, |x|, |y| <= 60 mm) at a known pose.
    const W: usize = 128;
    const H: usize = 96;
    const CAM: CameraIntrinsics = CameraIntrinsics::new(200.0, 200.0, 64.0, 48.0);

    fn pose_truth() -> ([[f64; 3]; 3], [f64; 3]) {
        // Rotation about x by 20 degrees, then about y by -15 degrees.
        let (a, b) = (20f64.to_radians(), (-15f64).to_radians());
        let rx = [
            [1.0, 0.0, 0.0],
            [0.0, a.cos(), -a.sin()],
            [0.0, a.sin(), a.cos()],
        ];
        let ry = [
            [b.cos(), 0.0, b.sin()],
            [0.0, 1.0, 0.0],
            [-b.sin(), 0.0, b.cos()],
        ];
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = (0..3).map(|k| ry[i][k] * rx[k][j]).sum();
            }
        }
        (r, [5.0, -3.0, 500.0])
    }

    /// Model point (x, y, 0) of the plane seen at image point (u, v), if the ray hits it inside
    /// the plane's extent.
    fn plane_point(u: f64, v: f64) -> Option<[f64; 3]> {
        let (r, t) = pose_truth();
        // Ray d = K^-1 (u, v, 1); plane: n . X = n . t with n = R e_z (camera frame).
        let d = [(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, 1.0];
        let n = [r[0][2], r[1][2], r[2][2]];
        let nd: f64 = (0..3).map(|i| n[i] * d[i]).sum();
        let nt: f64 = (0..3).map(|i| n[i] * t[i]).sum();
        let s = nt / nd;
        let x = [d[0] * s - t[0], d[1] * s - t[1], d[2] * s - t[2]];
        // Model = R^T (X - t).
        let m = [0, 1, 2].map(|j| (0..3).map(|i| r[i][j] * x[i]).sum::<f64>());
        (m[0].abs() <= 60.0 && m[1].abs() <= 60.0).then_some(m)
    }

    fn image() -> Vec<u8> {
        let mut img = vec![0u8; W * H * 3];
        for y in 0..H {
            for x in 0..W {
                let i = (y * W + x) * 3;
                img[i] = x as u8;
                img[i + 1] = y as u8;
                img[i + 2] = if (x / 8 + y / 8) % 2 == 0 { 0 } else { 255 };
            }
        }
        img
    }

    fn spec() -> ColorCodeSpec {
        ColorCodeSpec {
            mode: ColorCodeMode::Anisotropic,
            r_sym: IDENTITY,
            box_min: [-60.0, -60.0, -1.0],
            box_size: [120.0, 120.0, 2.0],
            sym_axes: [false; 3],
        }
    }

    #[derive(Debug, Clone, Copy, PartialEq)]
    struct FakeError(NetworkErrorKind);
    impl fmt::Display for FakeError {
        fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            write!(f, "fake net failed: {:?}", self.0)
        }
    }
    impl NetworkError for FakeError {
        fn kind(&self) -> NetworkErrorKind {
            self.0
        }
    }

    /// Segmentation stand-in: object logit +10 where the pixel (read back from R, G) sees the
    /// plane, -10 elsewhere; extra classes always -10. `fail` makes it report an error.
    struct FakeSeg {
        k: usize,
        fail: Option<NetworkErrorKind>,
        calls: usize,
        /// Also answer class 1 on a small square away from the plane (a false second region).
        blob: bool,
    }
    impl Network for FakeSeg {
        type Error = FakeError;
        fn input_shape(&self) -> TensorShape {
            TensorShape::nchw(1, 4, H / 2, W / 2)
        }
        fn output_shape(&self) -> TensorShape {
            TensorShape::nchw(1, self.k + 1, H / 2, W / 2)
        }
        fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), FakeError> {
            self.calls += 1;
            if let Some(k) = self.fail {
                return Err(FakeError(k));
            }
            let n = (W / 2) * (H / 2);
            for i in 0..n {
                // The 2 x 2 mean of R (= column index) is the block centre's pixel index;
                // + 0.5 gives its continuous coordinate (pixel centres at +0.5).
                let u = (f64::from(input[i]) + 1.0) * 127.5 + 0.5;
                let v = (f64::from(input[n + i]) + 1.0) * 127.5 + 0.5;
                let blob = self.blob && u < 12.0 && v < 12.0;
                let on = plane_point(u, v).is_some() || blob;
                output[i] = 0.0;
                for c in 1..=self.k {
                    output[c * n + i] = if c == 1 && on { 10.0 } else { -10.0 };
                }
            }
            Ok(())
        }
    }

    /// Colour-code stand-in: reads each crop pixel's image position from the cropped R, G and
    /// answers the exact colour code of the plane point seen there (symmetry code 1 on the
    /// plane, 0 off it).
    struct FakeCc {
        s: usize,
        channels: usize,
    }
    impl Network for FakeCc {
        type Error = FakeError;
        fn input_shape(&self) -> TensorShape {
            TensorShape::nchw(1, self.channels, self.s, self.s)
        }
        fn output_shape(&self) -> TensorShape {
            TensorShape::nchw(1, 6, self.s, self.s)
        }
        fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), FakeError> {
            let n = self.s * self.s;
            let sp = spec();
            for i in 0..n {
                let r = f64::from(input[i]);
                let g = f64::from(input[n + i]);
                // Padding is 0 in every channel (RGB 0 = mid grey): treat exact zeros as off.
                let hit = if r == 0.0 && g == 0.0 {
                    None
                } else {
                    plane_point((r + 1.0) * 127.5 + 0.5, (g + 1.0) * 127.5 + 0.5)
                };
                match hit {
                    Some(m) => {
                        let c = sp.encode([m[0] as f32, m[1] as f32, m[2] as f32]);
                        for a in 0..3 {
                            output[a * n + i] = c.code[a];
                            output[(3 + a) * n + i] = 1.0;
                        }
                    }
                    None => {
                        for a in 0..6 {
                            output[a * n + i] = 0.0;
                        }
                    }
                }
            }
            Ok(())
        }
    }

    fn config(k: usize) -> EstimatorConfig {
        let mut objects = heapless::Vec::new();
        for c in 1..=k {
            objects
                .push(ObjectConfig {
                    obj_id: 10 + c as u32,
                    class_index: c,
                    colorcode: spec(),
                })
                .unwrap();
        }
        EstimatorConfig {
            image_width: W,
            image_height: H,
            seg_downscale: 2,
            crop_size: 64,
            point_budget: 512,
            contour: ContourParams::default(),
            mask: MaskParams::default(),
            ransac: RansacParams::default(),
            pose: crate::posestage::PoseStageParams::default(),
            max_instances_per_object: 0,
            objects,
        }
    }

    struct Bufs {
        contour: Vec<u8>,
        seg_input: Vec<f32>,
        seg_output: Vec<f32>,
        probabilities: Vec<f32>,
        mask_scratch: Vec<u8>,
        cc_input: Vec<f32>,
        crop_contour: Vec<u8>,
        cc_output: Vec<f32>,
        points: Box<PointBuffers<512>>,
    }

    impl Bufs {
        fn new(l: &WorkspaceLayout) -> Self {
            Self {
                contour: vec![0; l.contour],
                seg_input: vec![0.0; l.seg_input],
                seg_output: vec![0.0; l.seg_output],
                probabilities: vec![0.0; l.probabilities],
                mask_scratch: vec![0; l.mask_scratch],
                cc_input: vec![0.0; l.cc_input],
                crop_contour: vec![0; l.crop_contour],
                cc_output: vec![0.0; l.cc_output],
                points: Box::new(PointBuffers::new()),
            }
        }
        fn ws(&mut self) -> Workspace<'_, 512> {
            Workspace {
                contour: &mut self.contour,
                seg_input: &mut self.seg_input,
                seg_output: &mut self.seg_output,
                probabilities: &mut self.probabilities,
                mask_scratch: &mut self.mask_scratch,
                cc_input: &mut self.cc_input,
                crop_contour: &mut self.crop_contour,
                cc_output: &mut self.cc_output,
                points: &mut self.points,
                surfaces: &[],
            }
        }
    }

    /// A clock that advances 1000 ns per reading.
    struct TickClock(u64);
    impl Clock for TickClock {
        fn now_ns(&mut self) -> u64 {
            self.0 += 1000;
            self.0
        }
    }

    fn estimator(k: usize) -> Estimator<FakeSeg, FakeCc> {
        let cfg = config(k);
        Estimator::new(
            FakeSeg {
                k,
                fail: None,
                calls: 0,
                blob: false,
            },
            FakeCc {
                s: 64,
                channels: cfg.cc_input_channels(),
            },
            cfg,
        )
        .expect("valid configuration")
    }

    fn rot_err_deg(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
        // angle of A B^T
        let mut tr = 0.0;
        for i in 0..3 {
            for k in 0..3 {
                tr += a[i][k] * b[i][k];
            }
        }
        (((tr - 1.0) / 2.0).clamp(-1.0, 1.0)).acos().to_degrees()
    }

    /// A surface table of the test plane (z = 0, |x|, |y| <= 60 mm) over `spec()`'s box.
    fn plane_table(g: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let mut pts = Vec::new();
        for z in 0..g {
            for y in 0..g {
                for x in 0..g {
                    let _ = z;
                    let c =
                        |v: usize| (-60.0 + (v as f32 + 0.5) * 120.0 / g as f32).clamp(-60.0, 60.0);
                    pts.push([c(x), c(y), 0.0]);
                }
            }
        }
        let normals = vec![[0.0, 0.0, 1.0]; pts.len()];
        (pts, normals)
    }

    #[test]
    fn surface_table_setting_gives_the_pose_stage_functions_pose_and_checks_the_table() {
        use crate::posestage::{PointSelection, SurfaceTable, sample_codes, solve_pose};
        let img = image();
        let rgb = Rgb8View::packed(&img, W, H).unwrap();
        let mut cfg = config(2);
        cfg.pose = PoseStageParams {
            points: PointSelection::ContourAndInterior,
            interior_margin: 2,
            code_window_radius: 2,
            threshold_crop_px: 2.0,
            rescale_codes: true,
            surface_grid: 16,
        };
        let seg = FakeSeg {
            k: 2,
            fail: None,
            calls: 0,
            blob: false,
        };
        let cc = FakeCc {
            s: 64,
            channels: cfg.cc_input_channels(),
        };
        let mut est = Estimator::new(seg, cc, cfg.clone()).expect("valid");
        let (p16, n16) = plane_table(16);
        let t16 = SurfaceTable::new([-60.0, -60.0, -1.0], [120.0, 120.0, 2.0], 16, &p16, &n16)
            .expect("table");
        let tables = [Some(t16), Some(t16)];
        let mut bufs = Bufs::new(&est.layout());
        let mut ws = bufs.ws();
        ws.surfaces = &tables;
        let whole = est
            .frame(&rgb, &CAM, None, &mut ws, &mut NullClock)
            .expect("frame runs");
        assert_eq!(whole.detections.len(), 1, "{:?}", whole.detections);
        let d = whole.detections[0];
        let p = d.pose.expect("a pose");
        let (_, tt) = pose_truth();
        let te = (0..3)
            .map(|i| (p.translation_mm[i] - tt[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(te < 2.0, "translation error {te} mm");

        // The same crop through the pose stage's functions (what pose-bench calls): same bits.
        let found = est
            .find_instances(&rgb, None, &mut ws, &mut NullClock, &mut NoObserver)
            .expect("stages 1-4");
        let (frame, mut iws) = ws.split();
        let mut t = StageTimings::default();
        let inst = found.instances[0];
        let transform = est
            .crop_instance(&rgb, &frame, &inst, &mut iws, &mut NullClock, &mut t)
            .expect("crop");
        let again = estimate_instance::<(), _, 512, _, _>(
            &mut FakeCc {
                s: 64,
                channels: cfg.cc_input_channels(),
            },
            &cfg,
            &inst,
            &transform,
            &mut iws,
            &CAM,
            &mut NullClock,
            &mut NoObserver,
            &mut t,
        )
        .expect("stages 6-8");
        assert_eq!(again, d);
        let s = cfg.crop_size;
        let out = PlanarF32View::packed(iws.cc_output, 6, s, s).unwrap();
        let contour = crate::image::GrayView::packed(iws.crop_contour, s, s).unwrap();
        let mut pts = Box::new(PointBuffers::<512>::new());
        let spec = cfg.objects[0].colorcode;
        let n = sample_codes(&out, &contour, &transform, &spec, &cfg.pose, &mut pts).unwrap();
        assert_eq!(n, d.points);
        let (bench, flips) = solve_pose(
            &spec,
            &cfg.pose,
            &mut pts,
            n,
            &CAM,
            &cfg.ransac,
            &transform,
            Some(&t16),
        );
        let bench = bench.expect("a pose");
        assert_eq!(flips, d.sign_flips);
        for i in 0..3 {
            assert_eq!(
                bench.translation_mm[i].to_bits(),
                p.translation_mm[i].to_bits()
            );
            for j in 0..3 {
                assert_eq!(bench.rotation[i][j].to_bits(), p.rotation[i][j].to_bits());
            }
        }
        // A table of the plane moved by 0.5 mm gives another pose: the table is used.
        let shifted: Vec<[f32; 3]> = p16.iter().map(|q| [q[0], q[1], 0.5]).collect();
        let t_shifted = SurfaceTable::new(
            [-60.0, -60.0, -1.0],
            [120.0, 120.0, 2.0],
            16,
            &shifted,
            &n16,
        )
        .expect("table");
        let n = sample_codes(&out, &contour, &transform, &spec, &cfg.pose, &mut pts).unwrap();
        let (moved, _) = solve_pose(
            &spec,
            &cfg.pose,
            &mut pts,
            n,
            &CAM,
            &cfg.ransac,
            &transform,
            Some(&t_shifted),
        );
        assert_ne!(moved.expect("a pose").translation_mm, p.translation_mm);

        // No table, or one of another size: typed errors before the net runs.
        let (p8, n8) = plane_table(8);
        let t8 = SurfaceTable::new([-60.0, -60.0, -1.0], [120.0, 120.0, 2.0], 8, &p8, &n8)
            .expect("table");
        for (surfaces, side) in [(&[][..], None), (&[Some(t8), Some(t8)][..], Some(8))] {
            iws.surfaces = surfaces;
            let e = estimate_instance::<(), _, 512, _, _>(
                &mut FakeCc {
                    s: 64,
                    channels: cfg.cc_input_channels(),
                },
                &cfg,
                &inst,
                &transform,
                &mut iws,
                &CAM,
                &mut NullClock,
                &mut NoObserver,
                &mut t,
            );
            assert!(
                matches!(
                    e,
                    Err(EstimatorError::SurfaceTable {
                        obj_id: 11,
                        expected_side: 16,
                        side: s
                    }) if s == side
                ),
                "{e:?}"
            );
        }
    }

    #[test]
    fn synthetic_plane_pose_is_recovered() {
        let img = image();
        let rgb = Rgb8View::packed(&img, W, H).unwrap();
        let mut est = estimator(2);
        let mut bufs = Bufs::new(&est.layout());
        let mut clock = TickClock(0);
        let r = est
            .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut clock)
            .expect("frame runs");
        // Object 11 is the plane; object 12 (class 2) never reaches 0.9: absent.
        assert_eq!(r.absent.as_slice(), &[12]);
        assert_eq!(r.detections.len(), 1, "{:?}", r.detections);
        let d = &r.detections[0];
        assert_eq!(d.obj_id, 11);
        assert!(d.points >= 50, "only {} points", d.points);
        let p = d.pose.expect("a pose");
        let (rt, tt) = pose_truth();
        let re = rot_err_deg(&p.rotation, &rt);
        let te = (0..3)
            .map(|i| (p.translation_mm[i] - tt[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(re < 0.2, "rotation error {re} deg");
        assert!(te < 1.0, "translation error {te} mm");
        assert!(p.rms_px < 0.1, "rms {}", p.rms_px);
        assert!(d.score() > 0.9);
        // Every stage was timed by the caller's clock.
        for s in Stage::ALL {
            assert!(r.timings.get(s) > 0, "{:?} not timed", s);
        }
        // Same input, same bits.
        let again = est
            .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut NullClock)
            .expect("frame runs");
        assert_eq!(again.detections[0].pose, d.pose);
        assert_eq!(again.timings, StageTimings::default());
    }

    #[test]
    fn selecting_objects_and_unknown_ids() {
        let img = image();
        let rgb = Rgb8View::packed(&img, W, H).unwrap();
        let mut est = estimator(2);
        let mut bufs = Bufs::new(&est.layout());
        let r = est
            .frame(&rgb, &CAM, Some(&[12]), &mut bufs.ws(), &mut NullClock)
            .expect("runs");
        assert!(r.detections.is_empty());
        assert_eq!(r.absent.as_slice(), &[12]);
        let e = est
            .frame(&rgb, &CAM, Some(&[99]), &mut bufs.ws(), &mut NullClock)
            .expect_err("unknown id");
        assert!(matches!(e, EstimatorError::UnknownObject(99)));
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let img = image();
        let mut est = estimator(1);
        let mut bufs = Bufs::new(&est.layout());
        // Image of another size.
        let small = Rgb8View::packed(&img[..64 * 48 * 3], 64, 48).unwrap();
        let e = est
            .frame(&small, &CAM, None, &mut bufs.ws(), &mut NullClock)
            .expect_err("size");
        assert!(matches!(
            e,
            EstimatorError::ImageSize {
                expected: (128, 96),
                actual: (64, 48)
            }
        ));
        // Workspace buffer too short.
        bufs.cc_output.pop();
        let rgb = Rgb8View::packed(&img, W, H).unwrap();
        let e = est
            .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut NullClock)
            .expect_err("workspace");
        assert!(matches!(
            e,
            EstimatorError::Workspace(WorkspaceError {
                buffer: "cc_output",
                ..
            })
        ));
        // A net of the wrong shape is refused at construction.
        let cfg = config(1);
        let e = Estimator::new(
            FakeSeg {
                k: 2,
                fail: None,
                calls: 0,
                blob: false,
            },
            FakeCc { s: 64, channels: 5 },
            cfg,
        )
        .err()
        .expect("seg output has 3 channels, config needs 2");
        assert!(matches!(
            e,
            EstimatorError::NetShape {
                net: NetKind::Segmentation,
                which: "output",
                ..
            }
        ));
    }

    #[test]
    fn net_errors_keep_their_kind() {
        let img = image();
        let rgb = Rgb8View::packed(&img, W, H).unwrap();
        let cfg = config(1);
        let mut est = Estimator::new(
            FakeSeg {
                k: 1,
                fail: Some(NetworkErrorKind::NonFinite),
                calls: 0,
                blob: false,
            },
            FakeCc { s: 64, channels: 5 },
            cfg,
        )
        .expect("valid");
        let mut bufs = Bufs::new(&est.layout());
        let e = est
            .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut NullClock)
            .expect_err("seg fails");
        assert_eq!(e.network_kind(), Some(NetworkErrorKind::NonFinite));
        assert!(matches!(e, EstimatorError::Segmentation(_)));
    }

    #[test]
    fn segmentation_input_averages_and_max_pools() {
        // 4 x 2 image, d = 2: two blocks.
        let rgb: [u8; 24] = [
            0, 10, 255, 2, 10, 255, 100, 0, 0, 200, 0, 0, //
            4, 10, 255, 6, 10, 255, 50, 0, 0, 150, 0, 0,
        ];
        let contour = [0u8, 0, 0, 1, 0, 0, 0, 0];
        let rgb = Rgb8View::packed(&rgb, 4, 2).unwrap();
        let contour = crate::image::GrayView::packed(&contour, 4, 2).unwrap();
        let mut out = [0f32; 8];
        segmentation_input::<(), ()>(&rgb, &contour, 2, &mut out).expect("valid");
        // Block 0: R mean 3, G 10, B 255; block 1: R mean 125, G 0, B 0, contour 1.
        let f = |m: f32| m / 127.5 - 1.0;
        assert!((out[0] - f(3.0)).abs() < 1e-6);
        assert!((out[1] - f(125.0)).abs() < 1e-6);
        assert!((out[2] - f(10.0)).abs() < 1e-6);
        assert!((out[4] - 1.0).abs() < 1e-6 && (out[5] + 1.0).abs() < 1e-6);
        assert_eq!(&out[6..], &[0.0, 1.0]);
        let mut short = [0f32; 7];
        assert!(segmentation_input::<(), ()>(&rgb, &contour, 2, &mut short).is_err());
    }

    #[test]
    fn instance_limit_drops_the_smaller_region() {
        let img = image();
        let rgb = Rgb8View::packed(&img, W, H).unwrap();
        for (limit, want) in [(0usize, 2usize), (1, 1)] {
            let mut cfg = config(2);
            cfg.max_instances_per_object = limit;
            let cc = FakeCc {
                s: 64,
                channels: cfg.cc_input_channels(),
            };
            let seg = FakeSeg {
                k: 2,
                fail: None,
                calls: 0,
                blob: true,
            };
            let mut est = Estimator::new(seg, cc, cfg).expect("valid");
            let mut bufs = Bufs::new(&est.layout());
            let r = est
                .frame(&rgb, &CAM, Some(&[11]), &mut bufs.ws(), &mut NullClock)
                .expect("runs");
            assert_eq!(
                r.detections.len(),
                want,
                "limit {limit}: {:?}",
                r.detections
            );
            assert_eq!(r.dropped_instances, 2 - want);
            // the plane (the larger region) is always kept, and keeps its pose
            let plane = r
                .detections
                .iter()
                .find(|d| d.bbox.x1 > 40)
                .expect("plane kept");
            assert!(plane.pose.is_ok());
        }
    }

    /// The split API (what a caller with several threads runs): stages 1-4 once, every crop into
    /// its own buffers, then the instances in reverse order on a second net: the same
    /// detections, bit for bit and in the same order, as `frame`.
    #[test]
    fn instances_run_apart_and_out_of_order_match_the_frame() {
        let img = image();
        let rgb = Rgb8View::packed(&img, W, H).unwrap();
        let cfg = config(2);
        let seg = FakeSeg {
            k: 2,
            fail: None,
            calls: 0,
            blob: true,
        };
        let cc = FakeCc {
            s: 64,
            channels: cfg.cc_input_channels(),
        };
        let mut other_cc = FakeCc {
            s: 64,
            channels: cfg.cc_input_channels(),
        };
        let mut est = Estimator::new(seg, cc, cfg.clone()).expect("valid");
        let mut bufs = Bufs::new(&est.layout());
        let whole = est
            .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut NullClock)
            .expect("runs");
        assert_eq!(whole.detections.len(), 2, "{:?}", whole.detections);

        let mut ws = bufs.ws();
        let found = est
            .find_instances(&rgb, None, &mut ws, &mut NullClock, &mut NoObserver)
            .expect("stages 1-4 run");
        assert_eq!(found.instances.len(), 2);
        assert!(found.result.detections.is_empty());
        assert_eq!(found.result.absent, whole.absent);
        let l = est.layout();
        type Owned = (Vec<f32>, Vec<u8>, Vec<f32>, Box<PointBuffers<512>>);
        let mut own: Vec<Owned> = (0..2)
            .map(|_| {
                (
                    vec![0.0; l.cc_input],
                    vec![0; l.crop_contour],
                    vec![0.0; l.cc_output],
                    Box::new(PointBuffers::new()),
                )
            })
            .collect();
        let (frame, _) = ws.split();
        let mut transforms = Vec::new();
        let mut t = StageTimings::default();
        for (inst, b) in found.instances.iter().zip(own.iter_mut()) {
            let mut iws = InstanceWorkspace {
                cc_input: &mut b.0,
                crop_contour: &mut b.1,
                cc_output: &mut b.2,
                points: &mut b.3,
                surfaces: &[],
            };
            transforms.push(
                est.crop_instance(&rgb, &frame, inst, &mut iws, &mut NullClock, &mut t)
                    .expect("crop"),
            );
        }
        let mut dets = [None, None];
        for i in [1, 0] {
            let b = &mut own[i];
            let mut iws = InstanceWorkspace {
                cc_input: &mut b.0,
                crop_contour: &mut b.1,
                cc_output: &mut b.2,
                points: &mut b.3,
                surfaces: &[],
            };
            dets[i] = Some(
                estimate_instance::<(), _, 512, _, _>(
                    &mut other_cc,
                    &cfg,
                    &found.instances[i],
                    &transforms[i],
                    &mut iws,
                    &CAM,
                    &mut NullClock,
                    &mut NoObserver,
                    &mut t,
                )
                .expect("stages 6-8 run"),
            );
        }
        for (a, b) in whole.detections.iter().zip(dets.iter()) {
            assert_eq!(Some(*a), *b);
            // (the blob has too few points for a pose; the plane has one)
            if let (Ok(pa), Some(Ok(pb))) = (a.pose, b.map(|d| d.pose)) {
                for i in 0..3 {
                    assert_eq!(
                        pa.translation_mm[i].to_bits(),
                        pb.translation_mm[i].to_bits()
                    );
                }
            }
        }
        assert_eq!(
            whole.detections.iter().filter(|d| d.pose.is_ok()).count(),
            1,
            "the plane has a pose"
        );

        // An instance of an object the configuration lacks, or buffers of the wrong size: typed
        // errors, no panic.
        let b = &mut own[0];
        let mut iws = InstanceWorkspace {
            cc_input: &mut b.0,
            crop_contour: &mut b.1,
            cc_output: &mut b.2,
            points: &mut b.3,
            surfaces: &[],
        };
        let mut bad = found.instances[0];
        bad.object = 7;
        let e = estimate_instance::<(), _, 512, _, _>(
            &mut other_cc,
            &cfg,
            &bad,
            &transforms[0],
            &mut iws,
            &CAM,
            &mut NullClock,
            &mut NoObserver,
            &mut t,
        );
        assert!(matches!(e, Err(EstimatorError::InstanceObject(7))), "{e:?}");
        let e = est.crop_instance(&rgb, &frame, &bad, &mut iws, &mut NullClock, &mut t);
        assert!(matches!(e, Err(EstimatorError::InstanceObject(7))), "{e:?}");
        let mut short = vec![0.0f32; l.cc_output - 1];
        let mut iws = InstanceWorkspace {
            cc_input: &mut b.0,
            crop_contour: &mut b.1,
            cc_output: &mut short,
            points: &mut b.3,
            surfaces: &[],
        };
        let e = estimate_instance::<(), _, 512, _, _>(
            &mut other_cc,
            &cfg,
            &found.instances[0],
            &transforms[0],
            &mut iws,
            &CAM,
            &mut NullClock,
            &mut NoObserver,
            &mut t,
        );
        assert!(
            matches!(
                e,
                Err(EstimatorError::Workspace(WorkspaceError {
                    buffer: "cc_output",
                    ..
                }))
            ),
            "{e:?}"
        );
    }

    #[test]
    fn instance_limit_keeps_the_largest_in_raster_order_ties() {
        use crate::mask::ObjectInstance;
        let inst = |high, cells| ObjectInstance {
            bbox: ObjectBox {
                x0: 0,
                y0: 0,
                x1: 8,
                y1: 8,
            },
            cells,
            high_cells: high,
        };
        let v = [inst(2, 10), inst(5, 6), inst(5, 9), inst(1, 40)];
        assert_eq!(kept_instances(&v, 0), 0b1111);
        assert_eq!(kept_instances(&v, 4), 0b1111);
        assert_eq!(kept_instances(&v, 9), 0b1111);
        assert_eq!(kept_instances(&v, 1), 0b0100); // (5, 9) beats (5, 6)
        assert_eq!(kept_instances(&v, 2), 0b0110);
        assert_eq!(kept_instances(&v, 3), 0b0111);
        let tie = [inst(3, 3), inst(3, 3)];
        assert_eq!(kept_instances(&tie, 1), 0b01);
        assert_eq!(kept_instances(&[], 1), 0);
    }
}

//! The caller-owned buffers of a frame: their lengths for a configuration ([`WorkspaceLayout`]),
//! the frame-wide and per-instance slices ([`Workspace`], [`InstanceWorkspace`]) and the
//! fixed-capacity correspondence buffers ([`PointBuffers`]).

use super::EstimatorConfig;
use crate::mask::{CellGeometry, mask_scratch_len};
use crate::posestage::SurfaceTable;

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
    /// at load time); may be empty when [`PoseStageParams::surface_grid`](crate::posestage::PoseStageParams::surface_grid) is 0.
    pub surfaces: &'a [Option<SurfaceTable<'a>>],
}

impl<const N: usize> Workspace<'_, N> {
    /// The buffers' lengths against `l`.
    pub(super) fn check(&self, l: &WorkspaceLayout) -> Result<(), WorkspaceError> {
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
/// [`Estimator::find_instances`](super::Estimator::find_instances) left in the [`Workspace`].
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
    /// The buffers' lengths against `l`.
    pub(super) fn check(&self, l: &WorkspaceLayout) -> Result<(), WorkspaceError> {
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

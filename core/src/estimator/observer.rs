//! A caller's view of a frame's intermediate results ([`StageObserver`]), for stage pictures
//! and debugging.

use crate::image::PlanarF32View;
use crate::mask::{CellGrid, ObjectBox};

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
    /// Whether [`StageObserver::crop`] does anything (default: yes). A caller that could run
    /// the detections on other threads, where no observer sees them, keeps them on the frame's
    /// thread for an observer that looks at the crops.
    fn observes_crops(&self) -> bool {
        true
    }
}

/// An observer that looks at nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;

impl StageObserver for NoObserver {
    fn observes_crops(&self) -> bool {
        false
    }
}

//! What the estimator needs to know about a model package ([`EstimatorConfig`]) and why a
//! configuration cannot run ([`ConfigError`]).

use super::MAX_OBJECTS;
use crate::colorcode::ColorCodeSpec;
use crate::contour::ContourParams;
use crate::mask::{CellGeometry, MaskParams};
use crate::network::TensorShape;
use crate::pnp::RansacParams;
use crate::posestage::{PoseStageError, PoseStageParams};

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
    /// Most instances kept per object and frame, 0 = all (up to [`MAX_INSTANCES`](super::MAX_INSTANCES)). The largest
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

    /// Checks the settings the frame relies on.
    pub(super) fn validate(&self) -> Result<(), ConfigError> {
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

//! Why a frame or an estimator could not run ([`EstimatorError`]), and which net an error is
//! about ([`NetKind`]).

use core::convert::Infallible;
use core::fmt;

use super::{ConfigError, WorkspaceError};
use crate::contour::ContourError;
use crate::crop::CropError;
use crate::image::ImageError;
use crate::mask::MaskError;
use crate::network::{NetworkError, NetworkErrorKind, TensorShape};
use crate::sampling::SamplingError;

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
    /// A [`FoundInstance`](super::FoundInstance) names an object index the configuration does not have.
    InstanceObject(usize),
    /// The pose stage needs a surface table ([`PoseStageParams::surface_grid`](crate::posestage::PoseStageParams::surface_grid) > 0) and the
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
    /// The threads of an [`InstanceRunner`](super::InstanceRunner) lost an instance.
    InstanceThread(InstanceThreadFault),
}

/// How the threads of an [`InstanceRunner`](super::InstanceRunner) lost an instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum InstanceThreadFault {
    /// The thread that ran it panicked.
    Panicked,
    /// Every thread stopped before it came back.
    Stopped,
}

impl<CE> EstimatorError<Infallible, CE> {
    /// The same error as a frame's, whose segmentation net has error type `SE` (an
    /// instance's stages never run the segmentation net).
    pub fn into_frame_error<SE>(self) -> EstimatorError<SE, CE> {
        match self {
            Self::Config(e) => EstimatorError::Config(e),
            Self::NetShape {
                net,
                which,
                expected,
                actual,
            } => EstimatorError::NetShape {
                net,
                which,
                expected,
                actual,
            },
            Self::Workspace(e) => EstimatorError::Workspace(e),
            Self::ImageSize { expected, actual } => EstimatorError::ImageSize { expected, actual },
            Self::UnknownObject(id) => EstimatorError::UnknownObject(id),
            Self::InstanceObject(i) => EstimatorError::InstanceObject(i),
            Self::SurfaceTable {
                obj_id,
                expected_side,
                side,
            } => EstimatorError::SurfaceTable {
                obj_id,
                expected_side,
                side,
            },
            Self::Contour(e) => EstimatorError::Contour(e),
            Self::Mask(e) => EstimatorError::Mask(e),
            Self::Crop(e) => EstimatorError::Crop(e),
            Self::Sampling(e) => EstimatorError::Sampling(e),
            Self::Image(e) => EstimatorError::Image(e),
            Self::Segmentation(never) => match never {},
            Self::ColorCodeNet(e) => EstimatorError::ColorCodeNet(e),
            Self::InstanceThread(f) => EstimatorError::InstanceThread(f),
        }
    }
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
            Self::InstanceThread(InstanceThreadFault::Panicked) => {
                write!(f, "an instance thread panicked")
            }
            Self::InstanceThread(InstanceThreadFault::Stopped) => {
                write!(f, "the instance threads stopped")
            }
        }
    }
}

impl<SE: fmt::Debug + fmt::Display, CE: fmt::Debug + fmt::Display> core::error::Error
    for EstimatorError<SE, CE>
{
}

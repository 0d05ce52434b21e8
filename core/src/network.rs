//! The backend trait: a network with fixed input and output shapes that fills a caller-owned
//! output from a caller-owned input (SPEC, "The backend trait").
//!
//! The pipeline is written once, generic over [`Network`]; the host runner implements it with
//! tract, the Jetson runner with ONNX Runtime. A backend only turns an input tensor into an output
//! tensor: it owns no image, no crop and no pose logic.
//!
//! Error model after `embedded-hal`: each backend keeps its own rich error type, and the pipeline
//! sees it through [`NetworkError::kind`].

use core::fmt;

/// Shape of an NCHW f32 tensor (batch, channels, height, width), all >= 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TensorShape {
    /// Batch size (1 for every sccn net).
    pub n: usize,
    /// Channels.
    pub c: usize,
    /// Height in pixels.
    pub h: usize,
    /// Width in pixels.
    pub w: usize,
}

impl TensorShape {
    /// An NCHW shape.
    pub const fn nchw(n: usize, c: usize, h: usize, w: usize) -> Self {
        Self { n, c, h, w }
    }

    /// Number of f32 elements, or `None` on overflow.
    pub const fn len(&self) -> Option<usize> {
        match self.n.checked_mul(self.c) {
            Some(a) => match a.checked_mul(self.h) {
                Some(b) => b.checked_mul(self.w),
                None => None,
            },
            None => None,
        }
    }

    /// True when any dimension is zero.
    pub const fn is_empty(&self) -> bool {
        self.n == 0 || self.c == 0 || self.h == 0 || self.w == 0
    }
}

impl fmt::Display for TensorShape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}x{}x{}", self.n, self.c, self.h, self.w)
    }
}

/// What kind of failure a backend reported, for code that is generic over backends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum NetworkErrorKind {
    /// The input or output slice does not have the length of the declared shape.
    ShapeMismatch,
    /// The network produced NaN or infinity.
    NonFinite,
    /// The backend (runtime, device, driver) failed.
    Backend,
    /// Anything else.
    Other,
}

/// An error of a [`Network`] backend.
pub trait NetworkError: fmt::Debug + fmt::Display {
    /// The kind of failure, for generic code.
    fn kind(&self) -> NetworkErrorKind;
}

/// A neural network with one NCHW f32 input and one NCHW f32 output of fixed shapes.
///
/// sccn's nets: the segmentation net (input RGB in [-1, 1] + contour in {0, 1}, output K+1
/// logits, channel 0 background) and the colour-code net (input RGB, contour, target probability
/// and, for several objects, every object's probability; output 6 channels: colour code in [0, 1]
/// then symmetry code in [-1, 1]).
pub trait Network {
    /// The backend's error type.
    type Error: NetworkError;

    /// Shape of the input tensor.
    fn input_shape(&self) -> TensorShape;

    /// Shape of the output tensor.
    fn output_shape(&self) -> TensorShape;

    /// Runs the network on `input` (length `input_shape().len()`) and writes `output` (length
    /// `output_shape().len()`). Must not keep references to either slice.
    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), Self::Error>;
}

impl<T: Network + ?Sized> Network for &mut T {
    type Error = T::Error;
    fn input_shape(&self) -> TensorShape {
        (**self).input_shape()
    }
    fn output_shape(&self) -> TensorShape {
        (**self).output_shape()
    }
    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), Self::Error> {
        (**self).run(input, output)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_len_and_overflow() {
        assert_eq!(TensorShape::nchw(1, 5, 128, 128).len(), Some(81920));
        assert_eq!(TensorShape::nchw(usize::MAX, 2, 1, 1).len(), None);
        assert!(TensorShape::nchw(1, 0, 4, 4).is_empty());
    }
}

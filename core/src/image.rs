//! Borrowed image views: interleaved RGB8, single-channel u8 (gray, masks, contour maps) and
//! planar f32 (network tensors, NCHW with batch 1).
//!
//! A view never owns its pixels: the caller keeps the buffer, the view checks once, at
//! construction, that the buffer holds `height` rows of `stride` elements (the last row may be
//! short: only `width` pixels are needed there). Every accessor after that is in bounds.

use core::fmt;

/// Why a view could not be made over a buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ImageError {
    /// Width or height (or channel count) is zero.
    ZeroSize,
    /// The row stride (elements) is smaller than one row of pixels.
    StrideTooSmall {
        /// Stride given, in elements (bytes for u8 views).
        stride: usize,
        /// Smallest stride that holds one row, in elements.
        min: usize,
    },
    /// The buffer is shorter than the view needs.
    BufferTooSmall {
        /// Buffer length, in elements.
        len: usize,
        /// Length the view needs, in elements.
        needed: usize,
    },
    /// Two images that must have the same size do not.
    SizeMismatch {
        /// Expected (width, height) in pixels.
        expected: (usize, usize),
        /// Actual (width, height) in pixels.
        actual: (usize, usize),
    },
    /// A size computation overflowed `usize`.
    Overflow,
}

impl fmt::Display for ImageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ZeroSize => write!(f, "image has zero width, height or channels"),
            Self::StrideTooSmall { stride, min } => {
                write!(f, "row stride {stride} is smaller than one row ({min})")
            }
            Self::BufferTooSmall { len, needed } => {
                write!(f, "buffer holds {len} elements, the image needs {needed}")
            }
            Self::SizeMismatch { expected, actual } => write!(
                f,
                "image is {}x{}, expected {}x{}",
                actual.0, actual.1, expected.0, expected.1
            ),
            Self::Overflow => write!(f, "image size overflows"),
        }
    }
}

impl core::error::Error for ImageError {}

/// Checks a (rows of `stride` elements, `row_len` used per row) layout against a buffer length and
/// returns the number of elements the layout needs.
fn check_layout(
    len: usize,
    width: usize,
    height: usize,
    channels: usize,
    stride: usize,
    planes: usize,
) -> Result<usize, ImageError> {
    if width == 0 || height == 0 || channels == 0 || planes == 0 {
        return Err(ImageError::ZeroSize);
    }
    let row_len = width.checked_mul(channels).ok_or(ImageError::Overflow)?;
    if stride < row_len {
        return Err(ImageError::StrideTooSmall {
            stride,
            min: row_len,
        });
    }
    let plane = stride
        .checked_mul(height - 1)
        .and_then(|v| v.checked_add(row_len))
        .ok_or(ImageError::Overflow)?;
    // Planes are `stride * height` apart; the last one may be short.
    let plane_step = stride.checked_mul(height).ok_or(ImageError::Overflow)?;
    let needed = plane_step
        .checked_mul(planes - 1)
        .and_then(|v| v.checked_add(plane))
        .ok_or(ImageError::Overflow)?;
    if len < needed {
        return Err(ImageError::BufferTooSmall { len, needed });
    }
    Ok(needed)
}

/// Returns `Ok(())` when `a` and `b` (width, height) are equal, else [`ImageError::SizeMismatch`].
pub fn ensure_same_size(
    expected: (usize, usize),
    actual: (usize, usize),
) -> Result<(), ImageError> {
    if expected == actual {
        Ok(())
    } else {
        Err(ImageError::SizeMismatch { expected, actual })
    }
}

macro_rules! view_common {
    ($name:ident, $elem:ty, $ch:expr) => {
        impl<'a> $name<'a> {
            /// Width in pixels (>= 1).
            #[inline]
            pub fn width(&self) -> usize {
                self.width
            }
            /// Height in pixels (>= 1).
            #[inline]
            pub fn height(&self) -> usize {
                self.height
            }
            /// Row stride in elements (>= width x channels).
            #[inline]
            pub fn stride(&self) -> usize {
                self.stride
            }
            /// (width, height) in pixels.
            #[inline]
            pub fn size(&self) -> (usize, usize) {
                (self.width, self.height)
            }
            /// Row `y` (0-based, `y < height`): `width x channels` elements. Panics if `y` is out
            /// of range, like slice indexing; iterate `0..height()` to stay in range.
            #[inline]
            pub fn row(&self, y: usize) -> &[$elem] {
                let start = y * self.stride;
                &self.data[start..start + self.width * $ch]
            }
        }
    };
}

/// Borrowed 8-bit RGB image, interleaved (R, G, B per pixel), row-major.
#[derive(Clone, Copy, Debug)]
pub struct Rgb8View<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> Rgb8View<'a> {
    /// A view of `height` rows of `stride` bytes (`stride >= 3 x width`).
    pub fn new(
        data: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        check_layout(data.len(), width, height, 3, stride, 1)?;
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }

    /// A view of a tightly packed buffer (`stride = 3 x width`).
    pub fn packed(data: &'a [u8], width: usize, height: usize) -> Result<Self, ImageError> {
        let stride = width.checked_mul(3).ok_or(ImageError::Overflow)?;
        Self::new(data, width, height, stride)
    }

    /// Pixel (x, y) as [R, G, B], or `None` outside the image.
    #[inline]
    pub fn pixel(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = y * self.stride + 3 * x;
        Some([self.data[i], self.data[i + 1], self.data[i + 2]])
    }
}
view_common!(Rgb8View, u8, 3);

/// Borrowed single-channel 8-bit image (gray image, contour map, mask), row-major.
#[derive(Clone, Copy, Debug)]
pub struct GrayView<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> GrayView<'a> {
    /// A view of `height` rows of `stride` bytes (`stride >= width`).
    pub fn new(
        data: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        check_layout(data.len(), width, height, 1, stride, 1)?;
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }

    /// A view of a tightly packed buffer (`stride = width`).
    pub fn packed(data: &'a [u8], width: usize, height: usize) -> Result<Self, ImageError> {
        Self::new(data, width, height, width)
    }

    /// Value at (x, y), or `None` outside the image.
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> Option<u8> {
        if x >= self.width || y >= self.height {
            return None;
        }
        Some(self.data[y * self.stride + x])
    }
}
view_common!(GrayView, u8, 1);

/// Mutable single-channel 8-bit image, row-major (output of the contour and mask stages).
#[derive(Debug)]
pub struct GrayViewMut<'a> {
    data: &'a mut [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> GrayViewMut<'a> {
    /// A mutable view of `height` rows of `stride` bytes (`stride >= width`).
    pub fn new(
        data: &'a mut [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        check_layout(data.len(), width, height, 1, stride, 1)?;
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }

    /// A mutable view of a tightly packed buffer (`stride = width`).
    pub fn packed(data: &'a mut [u8], width: usize, height: usize) -> Result<Self, ImageError> {
        Self::new(data, width, height, width)
    }

    /// Width in pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }
    /// Row stride in bytes.
    #[inline]
    pub fn stride(&self) -> usize {
        self.stride
    }
    /// (width, height) in pixels.
    #[inline]
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
    /// Row `y` (`y < height`), `width` bytes. Panics if `y` is out of range.
    #[inline]
    pub fn row(&self, y: usize) -> &[u8] {
        let s = y * self.stride;
        &self.data[s..s + self.width]
    }
    /// Mutable row `y` (`y < height`), `width` bytes. Panics if `y` is out of range.
    #[inline]
    pub fn row_mut(&mut self, y: usize) -> &mut [u8] {
        let s = y * self.stride;
        &mut self.data[s..s + self.width]
    }
    /// Sets every pixel to `value`.
    pub fn fill(&mut self, value: u8) {
        for y in 0..self.height {
            self.row_mut(y).fill(value);
        }
    }
    /// A read-only view of the same pixels.
    pub fn as_view(&self) -> GrayView<'_> {
        GrayView {
            data: self.data,
            width: self.width,
            height: self.height,
            stride: self.stride,
        }
    }
}

/// Borrowed planar f32 image: `channels` planes of `height` rows of `stride` floats, planes
/// `stride x height` apart (an NCHW tensor with batch 1 when `stride = width`).
#[derive(Clone, Copy, Debug)]
pub struct PlanarF32View<'a> {
    data: &'a [f32],
    width: usize,
    height: usize,
    stride: usize,
    channels: usize,
}

impl<'a> PlanarF32View<'a> {
    /// A view of `channels` planes of `height` rows of `stride` floats (`stride >= width`).
    pub fn new(
        data: &'a [f32],
        channels: usize,
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        check_layout(data.len(), width, height, 1, stride, channels)?;
        Ok(Self {
            data,
            width,
            height,
            stride,
            channels,
        })
    }

    /// A view of a tightly packed NCHW tensor (batch 1, `stride = width`).
    pub fn packed(
        data: &'a [f32],
        channels: usize,
        width: usize,
        height: usize,
    ) -> Result<Self, ImageError> {
        Self::new(data, channels, width, height, width)
    }

    /// Number of planes (>= 1).
    #[inline]
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Row `y` of plane `c`, `width` floats. Panics if `c` or `y` is out of range.
    #[inline]
    pub fn plane_row(&self, c: usize, y: usize) -> &[f32] {
        let s = (c * self.height + y) * self.stride;
        &self.data[s..s + self.width]
    }

    /// Value of plane `c` at (x, y), or `None` outside.
    #[inline]
    pub fn get(&self, c: usize, x: usize, y: usize) -> Option<f32> {
        if c >= self.channels || x >= self.width || y >= self.height {
            return None;
        }
        Some(self.data[(c * self.height + y) * self.stride + x])
    }
}

impl<'a> PlanarF32View<'a> {
    /// Width in pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }
    /// Row stride in floats.
    #[inline]
    pub fn stride(&self) -> usize {
        self.stride
    }
    /// (width, height) in pixels.
    #[inline]
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
}

/// Mutable planar f32 image (the input tensor a stage writes for a network).
#[derive(Debug)]
pub struct PlanarF32ViewMut<'a> {
    data: &'a mut [f32],
    width: usize,
    height: usize,
    stride: usize,
    channels: usize,
}

impl<'a> PlanarF32ViewMut<'a> {
    /// A mutable view of `channels` planes of `height` rows of `stride` floats.
    pub fn new(
        data: &'a mut [f32],
        channels: usize,
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        check_layout(data.len(), width, height, 1, stride, channels)?;
        Ok(Self {
            data,
            width,
            height,
            stride,
            channels,
        })
    }

    /// A mutable view of a tightly packed NCHW tensor (batch 1).
    pub fn packed(
        data: &'a mut [f32],
        channels: usize,
        width: usize,
        height: usize,
    ) -> Result<Self, ImageError> {
        Self::new(data, channels, width, height, width)
    }

    /// Number of planes.
    #[inline]
    pub fn channels(&self) -> usize {
        self.channels
    }
    /// Width in pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }
    /// (width, height) in pixels.
    #[inline]
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
    /// Mutable row `y` of plane `c`. Panics if `c` or `y` is out of range.
    #[inline]
    pub fn plane_row_mut(&mut self, c: usize, y: usize) -> &mut [f32] {
        let s = (c * self.height + y) * self.stride;
        &mut self.data[s..s + self.width]
    }
    /// Sets every value of every plane to `value`.
    pub fn fill(&mut self, value: f32) {
        for c in 0..self.channels {
            for y in 0..self.height {
                self.plane_row_mut(c, y).fill(value);
            }
        }
    }
    /// A read-only view of the same values.
    pub fn as_view(&self) -> PlanarF32View<'_> {
        PlanarF32View {
            data: self.data,
            width: self.width,
            height: self.height,
            stride: self.stride,
            channels: self.channels,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgb_view_checks_layout() {
        let buf = [0u8; 30];
        assert_eq!(
            Rgb8View::new(&buf, 0, 2, 9).err(),
            Some(ImageError::ZeroSize)
        );
        assert_eq!(
            Rgb8View::new(&buf, 4, 2, 9).err(),
            Some(ImageError::StrideTooSmall { stride: 9, min: 12 })
        );
        assert_eq!(
            Rgb8View::new(&buf, 3, 4, 9).err(),
            Some(ImageError::BufferTooSmall {
                len: 30,
                needed: 36
            })
        );
        // Last row may be short of a full stride.
        let v = Rgb8View::new(&buf, 3, 3, 10).expect("fits: 2 x 10 + 9 = 29");
        assert_eq!(v.row(2).len(), 9);
        assert_eq!(v.pixel(3, 0), None);
    }

    #[test]
    fn rgb_pixel_reads_interleaved() {
        let buf: [u8; 12] = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12];
        let v = Rgb8View::packed(&buf, 2, 2).expect("2x2 packed");
        assert_eq!(v.pixel(1, 1), Some([10, 11, 12]));
        assert_eq!(v.pixel(0, 1), Some([7, 8, 9]));
    }

    #[test]
    fn overflow_is_an_error() {
        let buf = [0u8; 4];
        assert_eq!(
            Rgb8View::new(&buf, usize::MAX, 1, usize::MAX).err(),
            Some(ImageError::Overflow)
        );
        assert_eq!(
            GrayView::new(&buf, 2, usize::MAX, usize::MAX).err(),
            Some(ImageError::Overflow)
        );
    }

    #[test]
    fn planar_view_indexes_planes() {
        let mut buf = [0f32; 2 * 3 * 2];
        let mut m = PlanarF32ViewMut::packed(&mut buf, 2, 3, 2).expect("2x3x2");
        m.plane_row_mut(1, 1)[2] = 5.0;
        let v = m.as_view();
        assert_eq!(v.get(1, 2, 1), Some(5.0));
        assert_eq!(v.get(2, 0, 0), None);
        assert_eq!(buf[11], 5.0);
    }

    #[test]
    fn gray_mut_fill_and_view() {
        let mut buf = [7u8; 10];
        let mut g = GrayViewMut::new(&mut buf, 3, 2, 5).expect("3x2 stride 5");
        g.fill(1);
        assert_eq!(g.as_view().row(1), &[1, 1, 1]);
        // Padding bytes between rows are left alone.
        assert_eq!(buf[3], 7);
        assert_eq!(
            ensure_same_size((3, 2), (2, 3)),
            Err(ImageError::SizeMismatch {
                expected: (3, 2),
                actual: (2, 3)
            })
        );
    }
}

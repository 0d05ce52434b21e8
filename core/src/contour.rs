//! Contour maps (SPEC 1): four Sobel responses per colour channel, a combined integer score and a
//! threshold.
//!
//! Per channel c of the RGB image, with OpenCV's `cv2.Sobel` kernels (correlation, not
//! convolution) and OpenCV's default border `BORDER_REFLECT_101` (`gfedcb|abcdefgh|gfedcba`):
//!
//! | response | vertical taps (ky) | horizontal taps (kx) |
//! |---|---|---|
//! | `g3x` ([`SobelKernel::K3Dx`]) | `[1 2 1]` | `[-1 0 1]` |
//! | `g3y` ([`SobelKernel::K3Dy`]) | `[-1 0 1]` | `[1 2 1]` |
//! | `g5x` ([`SobelKernel::K5Dx`]) | `[1 4 6 4 1]` | `[-1 -2 0 2 1]` |
//! | `g5y` ([`SobelKernel::K5Dy`]) | `[-1 -2 0 2 1]` | `[1 4 6 4 1]` |
//!
//! `score(u, v) = sum over R, G, B of 12 (|g3x| + |g3y|) + (|g5x| + |g5y|)` and
//! `contour(u, v) = score(u, v) > T`. The 12 equalises the step-edge gains of the two kernel sizes
//! (4 and 48). Every response fits `i16` (|g| <= 12240 for 8-bit input), one channel's term fits
//! `u16` (<= 48960) and the score fits `u32` (<= [`MAX_CONTOUR_SCORE`] = 146880).
//!
//! [`contour_map`] computes everything in one fused pass over the image: for each output row it
//! sums the five source rows vertically into four short `i16` rows (one column tile of at most
//! 256 pixels, kept on the stack), then applies the four horizontal taps, the absolute values and
//! the weighted sum, and thresholds the channel sum. The loops are plain element-wise loops over
//! equal-length slices, which the compiler vectorises; no heap and no caller scratch is needed.
//! [`sobel_response`] and [`sobel_response_rgb`] give each response on its own (bit-equal to
//! `cv2.Sobel(img, cv2.CV_16S, dx, dy, ksize)`), and [`contour_scores`] gives the score itself, so
//! that other implementations (the Python training code) can be checked against this one.
//!
//! Length: the stage is 545 lines; the rest of the file is its tests (kept beside the private
//! kernels they check).

use core::fmt;

use crate::image::{GrayView, GrayViewMut, Rgb8View};

/// Default contour threshold T on the combined score (dimensionless, integer).
///
/// 5760 = the paper code's threshold (4 x 3x3-Sobel on [-1, 1] RGB summed over channels > 7.5)
/// carried over to step edges: 96 per grey level of a step, x 60 levels.
pub const DEFAULT_CONTOUR_THRESHOLD: u32 = 5760;

/// Largest possible combined score of an 8-bit RGB pixel: 3 x (12 x (1020 + 1020) + 12240 +
/// 12240). A threshold at or above it gives an empty contour map.
pub const MAX_CONTOUR_SCORE: u32 = 146_880;

/// Parameters of [`contour_map`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ContourParams {
    /// Threshold T: a pixel is a contour pixel where its score is strictly greater than T.
    /// Every value is valid; T >= [`MAX_CONTOUR_SCORE`] gives an empty map. Training and
    /// inference must use the same T (it is stored with the model package).
    pub threshold: u32,
}

impl Default for ContourParams {
    fn default() -> Self {
        Self {
            threshold: DEFAULT_CONTOUR_THRESHOLD,
        }
    }
}

/// Why a contour stage could not run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ContourError {
    /// The output image is not the size of the input image.
    SizeMismatch {
        /// Input (width, height) in pixels.
        expected: (usize, usize),
        /// Output (width, height) in pixels.
        actual: (usize, usize),
    },
    /// An output slice does not have exactly the number of elements the image needs.
    OutputLength {
        /// Length given, in elements.
        len: usize,
        /// Length needed (width x height x channels), in elements.
        needed: usize,
    },
    /// width x height x channels overflows `usize`.
    Overflow,
}

impl fmt::Display for ContourError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SizeMismatch { expected, actual } => write!(
                f,
                "contour output is {}x{}, the image is {}x{}",
                actual.0, actual.1, expected.0, expected.1
            ),
            Self::OutputLength { len, needed } => write!(
                f,
                "output slice holds {len} elements, the image needs exactly {needed}"
            ),
            Self::Overflow => write!(f, "image size overflows"),
        }
    }
}

impl core::error::Error for ContourError {}

/// One of the four Sobel kernels of SPEC 1 (OpenCV `getDerivKernels(dx, dy, ksize)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SobelKernel {
    /// 3x3, d/dx: `ky = [1 2 1]`, `kx = [-1 0 1]` (`cv2.Sobel(.., 1, 0, ksize=3)`).
    K3Dx,
    /// 3x3, d/dy: `ky = [-1 0 1]`, `kx = [1 2 1]` (`cv2.Sobel(.., 0, 1, ksize=3)`).
    K3Dy,
    /// 5x5, d/dx: `ky = [1 4 6 4 1]`, `kx = [-1 -2 0 2 1]` (`cv2.Sobel(.., 1, 0, ksize=5)`).
    K5Dx,
    /// 5x5, d/dy: `ky = [-1 -2 0 2 1]`, `kx = [1 4 6 4 1]` (`cv2.Sobel(.., 0, 1, ksize=5)`).
    K5Dy,
}

impl SobelKernel {
    /// All four kernels, in the order of the SPEC.
    pub const ALL: [SobelKernel; 4] = [Self::K3Dx, Self::K3Dy, Self::K5Dx, Self::K5Dy];

    /// Kernel size (3 or 5 px).
    pub const fn ksize(self) -> usize {
        match self {
            Self::K3Dx | Self::K3Dy => 3,
            Self::K5Dx | Self::K5Dy => 5,
        }
    }

    /// Vertical taps (applied over rows y-r..=y+r, r = ksize/2), zero-padded to 5 for ksize 3
    /// (the 3x3 kernel centred in a 5x5).
    pub const fn ky(self) -> [i16; 5] {
        match self {
            Self::K3Dx => [0, 1, 2, 1, 0],
            Self::K3Dy => [0, -1, 0, 1, 0],
            Self::K5Dx => [1, 4, 6, 4, 1],
            Self::K5Dy => [-1, -2, 0, 2, 1],
        }
    }

    /// Horizontal taps (applied over columns x-r..=x+r), zero-padded to 5 for ksize 3.
    pub const fn kx(self) -> [i16; 5] {
        match self {
            Self::K3Dx => [0, -1, 0, 1, 0],
            Self::K3Dy => [0, 1, 2, 1, 0],
            Self::K5Dx => [-1, -2, 0, 2, 1],
            Self::K5Dy => [1, 4, 6, 4, 1],
        }
    }
}

/// OpenCV's `borderInterpolate(p, n, BORDER_REFLECT_101)`: `gfedcb|abcdefgh|gfedcba`. On an
/// axis of length 1 every index maps to 0. `n` must be >= 1 (views guarantee it).
pub(crate) fn reflect_101(p: isize, n: usize) -> usize {
    if n <= 1 {
        return 0;
    }
    // Views hold at most isize::MAX elements, so n fits isize.
    let n = n as isize;
    let mut p = p;
    // Each step folds p into a range that is closer; for |p| < a few n (our kernels reach at
    // most 2 past the border) this ends after one or two steps.
    while p < 0 || p >= n {
        p = if p < 0 { -p } else { 2 * n - p - 2 };
    }
    p as usize
}

/// Row access shared by the gray and RGB views.
trait RowSource {
    /// Interleaved values per pixel (1 or 3).
    const CHANNELS: usize;
    fn dims(&self) -> (usize, usize);
    fn row_values(&self, y: usize) -> &[u8];
}

impl RowSource for GrayView<'_> {
    const CHANNELS: usize = 1;
    fn dims(&self) -> (usize, usize) {
        self.size()
    }
    fn row_values(&self, y: usize) -> &[u8] {
        self.row(y)
    }
}

impl RowSource for Rgb8View<'_> {
    const CHANNELS: usize = 3;
    fn dims(&self) -> (usize, usize) {
        self.size()
    }
    fn row_values(&self, y: usize) -> &[u8] {
        self.row(y)
    }
}

/// Column tile, in interleaved values: 256 RGB pixels or 768 gray pixels per tile.
const TILE_VALUES: usize = 768;
/// Halo of a tile in pixels on each side (radius of the 5x5 kernel).
const HALO: usize = 2;
/// Length of a vertical-sum row buffer: a tile plus its halo, at 3 channels.
const BUF_LEN: usize = TILE_VALUES + 2 * HALO * 3;

/// The five source rows y-2..=y+2 (reflected) as value slices.
fn rows5<S: RowSource>(src: &S, y: usize, h: usize) -> [&[u8]; 5] {
    let y = y as isize;
    [-2isize, -1, 0, 1, 2].map(|d| src.row_values(reflect_101(y + d, h)))
}

/// The columns of one tile and where its vertical sums go in the row buffers.
#[derive(Clone, Copy)]
struct Tile {
    /// First output column (px).
    x0: usize,
    /// Output columns in the tile (px, >= 1).
    n: usize,
    /// First real image column computed vertically (px).
    a: usize,
    /// One past the last real image column computed vertically (px).
    b: usize,
}

impl Tile {
    fn new(x0: usize, x1: usize, w: usize) -> Self {
        Self {
            x0,
            n: x1 - x0,
            a: x0.saturating_sub(HALO),
            b: (x1 + HALO).min(w),
        }
    }
    /// Buffer column of image column `a` (buffer column j = image column x0 - HALO + j).
    fn ja(&self) -> usize {
        self.a + HALO - self.x0
    }
    /// Buffer columns whose image column lies outside the image, each with the buffer column of
    /// its reflected image column (which lies in [a, b), so it is computed already).
    fn halo_copies(&self, w: usize) -> impl Iterator<Item = (usize, usize)> {
        let ja = self.ja();
        let jb = ja + (self.b - self.a);
        let x0 = self.x0 as isize;
        (0..ja).chain(jb..self.n + 2 * HALO).map(move |j| {
            let col = reflect_101(x0 - HALO as isize + j as isize, w);
            (j, col + HALO - self.x0)
        })
    }
}

/// Copies the halo of a row buffer from the reflected columns (vertical sums are per column, so
/// the sum at a reflected column is the sum at its source column).
#[inline]
fn fill_halo(buf: &mut [i16], tile: &Tile, w: usize, c: usize) {
    for (j, src) in tile.halo_copies(w) {
        for k in 0..c {
            buf[j * c + k] = buf[src * c + k];
        }
    }
}

/// The fused vertical pass: s3 = [1 2 1], d3 = [-1 0 1], s5 = [1 4 6 4 1], d5 = [-1 -2 0 2 1]
/// over five rows, element-wise. All slices have the same length.
#[inline(always)]
fn vertical4(r: [&[u8]; 5], s3: &mut [i16], d3: &mut [i16], s5: &mut [i16], d5: &mut [i16]) {
    let m = s3.len();
    let (r0, r1, r2, r3, r4) = (&r[0][..m], &r[1][..m], &r[2][..m], &r[3][..m], &r[4][..m]);
    let (d3, s5, d5) = (&mut d3[..m], &mut s5[..m], &mut d5[..m]);
    for i in 0..m {
        let (p0, p1, p2, p3, p4) = (
            i16::from(r0[i]),
            i16::from(r1[i]),
            i16::from(r2[i]),
            i16::from(r3[i]),
            i16::from(r4[i]),
        );
        s3[i] = p1 + 2 * p2 + p3;
        d3[i] = p3 - p1;
        s5[i] = (p0 + p4) + 4 * (p1 + p3) + 6 * p2;
        d5[i] = (p4 - p0) + 2 * (p3 - p1);
    }
}

/// The fused horizontal pass on RGB (neighbour columns 3 values apart): per value
/// `12 (|g3x| + |g3y|) + |g5x| + |g5y|` (<= 48960, fits u16). Buffers hold `e.len() + 12`
/// values: value i of `e` is centred at buffer value i + 6.
#[inline(always)]
fn horizontal4(s3: &[i16], d3: &[i16], s5: &[i16], d5: &[i16], e: &mut [u16]) {
    let m = e.len();
    let (s3m, s3p) = (&s3[3..3 + m], &s3[9..9 + m]);
    let (d3m, d3c, d3p) = (&d3[3..3 + m], &d3[6..6 + m], &d3[9..9 + m]);
    let (s5mm, s5m, s5p, s5pp) = (&s5[..m], &s5[3..3 + m], &s5[9..9 + m], &s5[12..12 + m]);
    let (d5mm, d5m, d5c, d5p, d5pp) = (
        &d5[..m],
        &d5[3..3 + m],
        &d5[6..6 + m],
        &d5[9..9 + m],
        &d5[12..12 + m],
    );
    for i in 0..m {
        let g3x = s3p[i] - s3m[i];
        let g3y = d3m[i] + 2 * d3c[i] + d3p[i];
        let g5x = (s5pp[i] - s5mm[i]) + 2 * (s5p[i] - s5m[i]);
        let g5y = (d5mm[i] + d5pp[i]) + 4 * (d5m[i] + d5p[i]) + 6 * d5c[i];
        e[i] = 12 * (g3x.unsigned_abs() + g3y.unsigned_abs())
            + g5x.unsigned_abs()
            + g5y.unsigned_abs();
    }
}

/// Runs the fused kernel over the image and hands each tile's per-value terms (3 per pixel,
/// interleaved) to `sink(y, x0, terms)`.
// Always inlined, as `contour_map` is, so that a caller may compile the whole map for a wider
// instruction set (sccn-synth's AVX2 path).
#[inline(always)]
fn fused_rows(rgb: &Rgb8View<'_>, mut sink: impl FnMut(usize, usize, &[u16])) {
    let (w, h) = rgb.size();
    let mut s3 = [0i16; BUF_LEN];
    let mut d3 = [0i16; BUF_LEN];
    let mut s5 = [0i16; BUF_LEN];
    let mut d5 = [0i16; BUF_LEN];
    let mut e = [0u16; TILE_VALUES];
    let tile_px = TILE_VALUES / 3;
    for y in 0..h {
        let rows = rows5(rgb, y, h);
        let mut x0 = 0;
        while x0 < w {
            let x1 = (x0 + tile_px).min(w);
            let t = Tile::new(x0, x1, w);
            let (lo, hi) = (3 * t.ja(), 3 * (t.ja() + t.b - t.a));
            let src = rows.map(|r| &r[3 * t.a..3 * t.b]);
            vertical4(
                src,
                &mut s3[lo..hi],
                &mut d3[lo..hi],
                &mut s5[lo..hi],
                &mut d5[lo..hi],
            );
            for buf in [&mut s3, &mut d3, &mut s5, &mut d5] {
                fill_halo(buf, &t, w, 3);
            }
            let m = 3 * t.n;
            horizontal4(&s3, &d3, &s5, &d5, &mut e[..m]);
            sink(y, x0, &e[..m]);
            x0 = x1;
        }
    }
}

/// `out[j] = flags[3 j]` for every j < out.len(), where every flag byte is 0 or 1 and
/// `flags.len() >= 3 out.len()`.
///
/// Eight pixels at a time with u64 words: the three words holding flags 0..24 are masked to the
/// wanted bytes (bit 0 of bytes 0, 3, 6 | 1, 4, 7 | 2, 5) and one multiply per word moves those
/// bits to their output bytes. Each multiplier's partial products land on distinct bits (listed
/// per word), so no carry disturbs the result.
#[inline(always)]
fn every_third(flags: &[u8], out: &mut [u8]) {
    fn word(b: &[u8]) -> u64 {
        let mut w = [0u8; 8];
        w.copy_from_slice(&b[..8]);
        u64::from_le_bytes(w)
    }
    let done = out.len() / 8 * 8;
    let mut outs = out.chunks_exact_mut(8);
    let mut ins = flags.chunks_exact(24);
    for (o, f) in (&mut outs).zip(&mut ins) {
        // Bits 0, 24, 48 -> 40, 48, 56 (x 2^40, 2^24, 2^8); partial products at 8, 24, 32.
        let a = word(&f[0..8]) & 0x0001_0000_0100_0001;
        let r0 = (a.wrapping_mul((1 << 40) | (1 << 24) | (1 << 8)) >> 40) & 0x01_01_01;
        // Bits 8, 32, 56 -> 40, 48, 56 (x 2^32, 2^16, 1); partial products at 8, 24, 32.
        let b = word(&f[8..16]) & 0x0100_0001_0000_0100;
        let r1 = ((b.wrapping_mul((1 << 32) | (1 << 16) | 1) >> 40) & 0x01_01_01) << 24;
        // Bits 16, 40 -> 48, 56 (x 2^32, 2^16); partial product at 32.
        let c = word(&f[16..24]) & 0x0000_0100_0001_0000;
        let r2 = c.wrapping_mul((1 << 32) | (1 << 16)) & 0x0101_0000_0000_0000;
        o.copy_from_slice(&(r0 | r1 | r2).to_le_bytes());
    }
    for (j, o) in outs.into_remainder().iter_mut().enumerate() {
        *o = flags[3 * (done + j)];
    }
}

/// The contour map of an RGB image (SPEC 1): `out(u, v) = 1` where the combined score is greater
/// than `params.threshold`, else 0. Returns the number of contour pixels.
///
/// `out` must be the size of `rgb` (any stride; bytes between rows are left alone), else
/// [`ContourError::SizeMismatch`]. One fused pass, no allocation, about 8 KiB of stack.
// Always inlined (a few call sites): a caller can then compile it for a wider instruction set.
#[inline(always)]
pub fn contour_map(
    rgb: &Rgb8View<'_>,
    params: &ContourParams,
    out: &mut GrayViewMut<'_>,
) -> Result<usize, ContourError> {
    if rgb.size() != out.size() {
        return Err(ContourError::SizeMismatch {
            expected: rgb.size(),
            actual: out.size(),
        });
    }
    let t = params.threshold;
    let mut count = 0usize;
    // The three channel terms are u16 each; their sum exceeds u16 only above 65535, so for
    // T < 65535 a saturating u16 sum decides `score > T` exactly and keeps the loop in 16 bits.
    let t16 = u16::try_from(t).ok().filter(|&t| t < u16::MAX);
    fused_rows(rgb, |y, x0, e| {
        let row = &mut out.row_mut(y)[x0..x0 + e.len() / 3];
        let mut c = 0u32;
        match t16 {
            Some(t16) => {
                // Threshold every window of three values with contiguous (vectorisable) loads,
                // then keep the windows that start a pixel: a byte gather is cheaper than a
                // gather of three u16 per pixel.
                let m = e.len();
                let mut flags = [0u8; TILE_VALUES];
                let (e0, e1, e2) = (&e[..m - 2], &e[1..m - 1], &e[2..]);
                for (i, f) in flags[..m - 2].iter_mut().enumerate() {
                    *f = u8::from(e0[i].saturating_add(e1[i]).saturating_add(e2[i]) > t16);
                }
                every_third(&flags[..m], row);
                c = row.iter().map(|&v| u32::from(v)).sum();
            }
            None => {
                for (o, px) in row.iter_mut().zip(e.chunks_exact(3)) {
                    let s = u32::from(px[0]) + u32::from(px[1]) + u32::from(px[2]);
                    let v = u8::from(s > t);
                    *o = v;
                    c += u32::from(v);
                }
            }
        }
        count += c as usize;
    });
    Ok(count)
}

/// The combined contour score of every pixel (SPEC 1, before the threshold), row-major into
/// `out` (exactly width x height values, each in 0..=[`MAX_CONTOUR_SCORE`]), so that other
/// implementations can be checked against this one. `contour_map` is `score > T` of these.
pub fn contour_scores(rgb: &Rgb8View<'_>, out: &mut [u32]) -> Result<(), ContourError> {
    let (w, h) = rgb.size();
    let needed = w.checked_mul(h).ok_or(ContourError::Overflow)?;
    if out.len() != needed {
        return Err(ContourError::OutputLength {
            len: out.len(),
            needed,
        });
    }
    fused_rows(rgb, |y, x0, e| {
        let start = y * w + x0;
        let row = &mut out[start..start + e.len() / 3];
        for (o, px) in row.iter_mut().zip(e.chunks_exact(3)) {
            *o = u32::from(px[0]) + u32::from(px[1]) + u32::from(px[2]);
        }
    });
    Ok(())
}

/// One separable correlation with `ky` over rows and `kx` over columns (5 taps each, zeros
/// where the kernel is 3x3), tiled like the fused kernel, into row-major interleaved `out`.
#[inline(always)]
fn correlate<S: RowSource>(src: &S, ky: [i16; 5], kx: [i16; 5], out: &mut [i16]) {
    let (w, h) = src.dims();
    let c = S::CHANNELS;
    let mut v = [0i16; BUF_LEN];
    let tile_px = TILE_VALUES / c;
    for y in 0..h {
        let rows = rows5(src, y, h);
        let out_row = &mut out[y * w * c..(y + 1) * w * c];
        let mut x0 = 0;
        while x0 < w {
            let x1 = (x0 + tile_px).min(w);
            let t = Tile::new(x0, x1, w);
            let (lo, hi) = (c * t.ja(), c * (t.ja() + t.b - t.a));
            let vb = &mut v[lo..hi];
            vb.fill(0);
            // One pass per non-zero tap: each is a plain widening multiply-add over a row.
            for (row, &k) in rows.iter().zip(ky.iter()) {
                if k != 0 {
                    for (o, &p) in vb.iter_mut().zip(&row[c * t.a..c * t.b]) {
                        *o += k * i16::from(p);
                    }
                }
            }
            fill_halo(&mut v, &t, w, c);
            let m = c * t.n;
            let o = &mut out_row[c * x0..c * x0 + m];
            o.fill(0);
            for (j, &k) in kx.iter().enumerate() {
                if k != 0 {
                    for (o, &s) in o.iter_mut().zip(&v[j * c..j * c + m]) {
                        *o += k * s;
                    }
                }
            }
            x0 = x1;
        }
    }
}

fn response<S: RowSource>(
    src: &S,
    kernel: SobelKernel,
    out: &mut [i16],
) -> Result<(), ContourError> {
    let (w, h) = src.dims();
    let needed = w
        .checked_mul(h)
        .and_then(|v| v.checked_mul(S::CHANNELS))
        .ok_or(ContourError::Overflow)?;
    if out.len() != needed {
        return Err(ContourError::OutputLength {
            len: out.len(),
            needed,
        });
    }
    // Literal taps per arm so that the multiplications are constants after inlining.
    match kernel {
        SobelKernel::K3Dx => correlate(src, SobelKernel::K3Dx.ky(), SobelKernel::K3Dx.kx(), out),
        SobelKernel::K3Dy => correlate(src, SobelKernel::K3Dy.ky(), SobelKernel::K3Dy.kx(), out),
        SobelKernel::K5Dx => correlate(src, SobelKernel::K5Dx.ky(), SobelKernel::K5Dx.kx(), out),
        SobelKernel::K5Dy => correlate(src, SobelKernel::K5Dy.ky(), SobelKernel::K5Dy.kx(), out),
    }
    Ok(())
}

/// One Sobel response of a gray image, bit-equal to
/// `cv2.Sobel(gray, cv2.CV_16S, dx, dy, ksize)` (default border), row-major into `out`
/// (exactly width x height values; |value| <= 12240, so no saturation ever happens).
pub fn sobel_response(
    gray: &GrayView<'_>,
    kernel: SobelKernel,
    out: &mut [i16],
) -> Result<(), ContourError> {
    response(gray, kernel, out)
}

/// One Sobel response of every channel of an RGB image, interleaved like `cv2.Sobel` on a
/// 3-channel image: `out[(y * width + x) * 3 + c]` (exactly width x height x 3 values).
pub fn sobel_response_rgb(
    rgb: &Rgb8View<'_>,
    kernel: SobelKernel,
    out: &mut [i16],
) -> Result<(), ContourError> {
    response(rgb, kernel, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::ImageError;
    use proptest::prelude::*;
    use sha2::{Digest, Sha256};
    use std::format;
    use std::string::String;
    use std::vec;
    use std::vec::Vec;

    const W: usize = 640;
    const H: usize = 480;

    /// `test_image_gray` of `reference/sobel/bench_sobel.py`, integer for integer.
    fn test_image_gray(w: usize, h: usize) -> Vec<u8> {
        let mut img = Vec::with_capacity(w * h);
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let mut v = (x * 77) / 640 + (y * 51) / 480 + 40;
                if (200..420).contains(&x) && (120..330).contains(&y) {
                    v += 80;
                }
                if (x - 480).pow(2) + (y - 300).pow(2) < 70 * 70 {
                    v += 60;
                }
                if (x - 150).abs() + (y - 350).abs() < 60 {
                    v = 230;
                }
                v += ((x * x * 31 + y * y * 17 + x * y * 7) % 23) - 11;
                img.push(v.clamp(0, 255) as u8);
            }
        }
        img
    }

    /// `test_image_rgb` of `bench_sobel.py`: R = v, G = clip((3v + x mod 64) / 4), B = 255 - v.
    fn test_image_rgb(w: usize, h: usize) -> Vec<u8> {
        let g = test_image_gray(w, h);
        let mut img = Vec::with_capacity(w * h * 3);
        for (i, &v) in g.iter().enumerate() {
            let x = (i % w) as i64;
            let v = i64::from(v);
            img.push(v as u8);
            img.push(((v * 3 + x % 64) / 4).clamp(0, 255) as u8);
            img.push((255 - v) as u8);
        }
        img
    }

    fn sha_hex(bytes: &[u8]) -> String {
        let d = Sha256::digest(bytes);
        d.iter().map(|b| format!("{b:02x}")).collect()
    }

    fn sha_i16(v: &[i16]) -> String {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        sha_hex(&bytes)
    }

    /// One line of `sobel_reference.json`'s "outputs" (copied from the file).
    struct RefOut {
        name: &'static str,
        kernel: SobelKernel,
        rgb: bool,
        sha256: &'static str,
        sum: i64,
        min: i16,
        max: i16,
        first_row_16: [i16; 16],
    }

    const IMAGE_GRAY_SHA256: &str =
        "582d98aa3d4972f9cb726b6f1c7b893eb24eb190e0545c0dbc613671866b0928";
    const IMAGE_RGB_SHA256: &str =
        "6b1a82fb892291fc205263269e18dc6ad358881b7133e801407d2868828ac750";

    #[rustfmt::skip]
    const REFERENCE: [RefOut; 8] = [
        RefOut { name: "gray_k3_dx1_dy0", kernel: SobelKernel::K3Dx, rgb: false,
            sha256: "cd72064b68af801c93fdb8b96ce1dc0be007ce6cc937f9d2c0636284445a0458",
            sum: 291884, min: -528, max: 563,
            first_row_16: [0, 18, 8, -2, 34, -22, -32, 4, -2, 34, -26, -36, 46, -10, -20, 16] },
        RefOut { name: "rgb_k3_dx1_dy0", kernel: SobelKernel::K3Dx, rgb: true,
            sha256: "07ca476ee7632604ff4e7b234404da79033028193f0a8d25a6d97fed27a0a5e9",
            sum: 278421, min: -563, max: 563,
            first_row_16: [0, 0, 0, 18, 18, -18, 8, 8, -8, -2, -2, 2, 34, 28, -34, -22] },
        RefOut { name: "gray_k3_dx0_dy1", kernel: SobelKernel::K3Dy, rgb: false,
            sha256: "38f2839ae36c516f8e93e883b34561f89bb2201d28199409ae270c6cd6951e83",
            sum: 263756, min: -538, max: 606,
            first_row_16: [0; 16] },
        RefOut { name: "rgb_k3_dx0_dy1", kernel: SobelKernel::K3Dy, rgb: true,
            sha256: "11ecdc7a416a0f2e231a07c0c1d390d52f0e7cea88bfb5ff0fa846dfc344b5ba",
            sum: 197813, min: -606, max: 606,
            first_row_16: [0; 16] },
        RefOut { name: "gray_k5_dx1_dy0", kernel: SobelKernel::K5Dx, rgb: false,
            sha256: "dc9196047dbe8fd27032643c559a4a937a7cab9de36122df7ef74a5f338c662e",
            sum: 4646850, min: -5866, max: 6383,
            first_row_16: [0, 114, 122, 146, 78, -266, -334, -64, 176, 200, -176, -214, 132, 18, -96, 128] },
        RefOut { name: "rgb_k5_dx1_dy0", kernel: SobelKernel::K5Dx, rgb: true,
            sha256: "039cf5938bac33b42577b9ac0e0a8b1bc7645349d61093bb863749a9f323461e",
            sum: 4429603, min: -6383, max: 6383,
            first_row_16: [0, 0, 0, 114, 130, -114, 122, 128, -122, 146, 126, -146, 78, 84, -78, -266] },
        RefOut { name: "gray_k5_dx0_dy1", kernel: SobelKernel::K5Dy, rgb: false,
            sha256: "35f93bb9a8b2162572b15d2b2f0c3ccb3975b9514dc16fccc833d263d5aa7d97",
            sum: 4147700, min: -5772, max: 6604,
            first_row_16: [0; 16] },
        RefOut { name: "rgb_k5_dx0_dy1", kernel: SobelKernel::K5Dy, rgb: true,
            sha256: "a1187620ea944d0005509f736c560544fdd9dff2b59d897a4f58fab0092b7164",
            sum: 3110881, min: -6604, max: 6604,
            first_row_16: [0; 16] },
    ];

    fn gray_view(img: &[u8]) -> GrayView<'_> {
        GrayView::packed(img, W, H).expect("640x480 gray")
    }
    fn rgb_view(img: &[u8]) -> Rgb8View<'_> {
        Rgb8View::packed(img, W, H).expect("640x480 rgb")
    }

    fn reference_response(r: &RefOut, gray: &[u8], rgb: &[u8]) -> Vec<i16> {
        if r.rgb {
            let mut out = vec![0i16; W * H * 3];
            sobel_response_rgb(&rgb_view(rgb), r.kernel, &mut out).expect("sizes match");
            out
        } else {
            let mut out = vec![0i16; W * H];
            sobel_response(&gray_view(gray), r.kernel, &mut out).expect("sizes match");
            out
        }
    }

    #[test]
    fn every_third_gathers_pixel_flags() {
        for n in 0..40 {
            let flags: Vec<u8> = (0..3 * n + 2)
                .map(|i| u8::from((i * 7 + i / 5) % 3 == 0))
                .collect();
            let mut out = vec![9u8; n];
            every_third(&flags, &mut out);
            let want: Vec<u8> = (0..n).map(|j| flags[3 * j]).collect();
            assert_eq!(out, want, "n = {n}");
        }
        // All ones: every output byte 1, no carry between bytes.
        let mut out = [0u8; 16];
        every_third(&[1u8; 48], &mut out);
        assert_eq!(out, [1u8; 16]);
    }

    #[test]
    fn reflect_101_matches_opencv() {
        // gfedcb|abcdefgh|gfedcba on n = 8.
        let got: Vec<usize> = (-3..11).map(|p| reflect_101(p, 8)).collect();
        assert_eq!(got, [3, 2, 1, 0, 1, 2, 3, 4, 5, 6, 7, 6, 5, 4]);
        assert!((-4..5).all(|p| reflect_101(p, 1) == 0));
        let got2: Vec<usize> = (-2..4).map(|p| reflect_101(p, 2)).collect();
        assert_eq!(got2, [0, 1, 0, 1, 0, 1]);
        let got3: Vec<usize> = (-2..5).map(|p| reflect_101(p, 3)).collect();
        assert_eq!(got3, [2, 1, 0, 1, 2, 1, 0]);
    }

    #[test]
    fn reference_images_are_rebuilt_exactly() {
        assert_eq!(sha_hex(&test_image_gray(W, H)), IMAGE_GRAY_SHA256);
        assert_eq!(sha_hex(&test_image_rgb(W, H)), IMAGE_RGB_SHA256);
    }

    #[test]
    fn responses_match_opencv_reference() {
        let gray = test_image_gray(W, H);
        let rgb = test_image_rgb(W, H);
        for r in &REFERENCE {
            let out = reference_response(r, &gray, &rgb);
            let sum: i64 = out.iter().map(|&v| i64::from(v)).sum();
            let min = out.iter().copied().min().expect("non-empty");
            let max = out.iter().copied().max().expect("non-empty");
            assert_eq!(sha_i16(&out), r.sha256, "{} sha256", r.name);
            assert_eq!(sum, r.sum, "{} sum", r.name);
            assert_eq!((min, max), (r.min, r.max), "{} min/max", r.name);
            assert_eq!(out[..16], r.first_row_16, "{} first row", r.name);
        }
    }

    /// |gx| + |gy| of two responses (the bench's `cv2.add(absdiff, absdiff)`; no saturation).
    fn abs_sum(gx: &[i16], gy: &[i16]) -> Vec<i32> {
        gx.iter()
            .zip(gy)
            .map(|(&a, &b)| i32::from(a).abs() + i32::from(b).abs())
            .collect()
    }

    /// The bench's contour rule: max over channels of (|gx3| + |gy3|) > T3 OR of the 5x5 sum >
    /// T5, as a 0/255 mask.
    fn bench_mask(r: [&[i16]; 4], channels: usize) -> Vec<u8> {
        let (a3, a5) = (abs_sum(r[0], r[1]), abs_sum(r[2], r[3]));
        let max_ch = |a: &[i32]| -> Vec<i32> {
            a.chunks_exact(channels)
                .map(|c| c.iter().copied().max().unwrap_or(0))
                .collect()
        };
        let (m3, m5) = (max_ch(&a3), max_ch(&a5));
        m3.iter()
            .zip(&m5)
            .map(|(&a, &b)| if a > 120 || b > 1200 { 255 } else { 0 })
            .collect()
    }

    fn responses4(gray: Option<&[u8]>, rgb: Option<&[u8]>) -> [Vec<i16>; 4] {
        SobelKernel::ALL.map(|k| match (gray, rgb) {
            (Some(g), _) => {
                let mut o = vec![0i16; W * H];
                sobel_response(&gray_view(g), k, &mut o).expect("sizes match");
                o
            }
            (None, Some(c)) => {
                let mut o = vec![0i16; W * H * 3];
                sobel_response_rgb(&rgb_view(c), k, &mut o).expect("sizes match");
                o
            }
            (None, None) => Vec::new(),
        })
    }

    #[test]
    fn bench_contour_masks_and_subsample_match_reference() {
        let gray = test_image_gray(W, H);
        let rgb = test_image_rgb(W, H);
        let rg = responses4(Some(&gray), None);
        let mg = bench_mask([&rg[0], &rg[1], &rg[2], &rg[3]], 1);
        assert_eq!(mg.iter().filter(|&&v| v != 0).count(), 5767);
        assert_eq!(
            sha_hex(&mg),
            "0f5a72cb879b05fe802f358631b74967e3ea0f455e6216e612540908ddd2bd20"
        );
        let rc = responses4(None, Some(&rgb));
        let mc = bench_mask([&rc[0], &rc[1], &rc[2], &rc[3]], 3);
        assert_eq!(mc.iter().filter(|&&v| v != 0).count(), 5850);
        assert_eq!(
            sha_hex(&mc),
            "aee3eafbc8a04dce1dd6c2158791c7f72bb8af7289ef553f6adb1b6bc1ed15a0"
        );
        // findNonZero (raster order, (x, y) int32) evenly strided to 1000 points.
        let pts: Vec<(i32, i32)> = (0..W * H)
            .filter(|&i| mg[i] != 0)
            .map(|i| ((i % W) as i32, (i / W) as i32))
            .collect();
        let kept: Vec<u8> = (0..1000)
            .map(|i| pts[i * pts.len() / 1000])
            .flat_map(|(x, y)| x.to_le_bytes().into_iter().chain(y.to_le_bytes()))
            .collect();
        assert_eq!(
            sha_hex(&kept),
            "3e512b843d48922e283fa2f564af0d7bdb2839a949442ce5c3f55e65a4c45fdd"
        );
    }

    /// The SPEC 1 score straight from the definition: 5x5 correlation with per-tap reflection,
    /// i64 arithmetic, no tiling. `img` has rows of `stride` bytes.
    fn slow_scores(img: &[u8], w: usize, h: usize, stride: usize) -> Vec<u32> {
        let px = |x: isize, y: isize, c: usize| -> i64 {
            i64::from(img[reflect_101(y, h) * stride + reflect_101(x, w) * 3 + c])
        };
        let resp = |k: SobelKernel, x: usize, y: usize, c: usize| -> i64 {
            let (ky, kx) = (k.ky(), k.kx());
            let mut acc = 0i64;
            for (i, &a) in ky.iter().enumerate() {
                for (j, &b) in kx.iter().enumerate() {
                    let (dx, dy) = (j as isize - 2, i as isize - 2);
                    acc += i64::from(a) * i64::from(b) * px(x as isize + dx, y as isize + dy, c);
                }
            }
            acc
        };
        let mut out = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let mut s = 0i64;
                for c in 0..3 {
                    let g = SobelKernel::ALL.map(|k| resp(k, x, y, c).abs());
                    s += 12 * (g[0] + g[1]) + g[2] + g[3];
                }
                out.push(s as u32);
            }
        }
        out
    }

    /// Runs `contour_map` (into a strided output with guard bytes) and `contour_scores` and
    /// compares both with the slow definition.
    fn check_against_slow(img: &[u8], w: usize, h: usize, stride: usize, t: u32) {
        let rgb = Rgb8View::new(img, w, h, stride).expect("valid layout");
        let slow = slow_scores(img, w, h, stride);
        let mut scores = vec![0u32; w * h];
        contour_scores(&rgb, &mut scores).expect("sizes match");
        assert_eq!(scores, slow, "scores {w}x{h} stride {stride}");
        let out_stride = w + 3;
        let mut buf = vec![7u8; out_stride * h];
        let mut out = GrayViewMut::new(&mut buf, w, h, out_stride).expect("valid layout");
        let n = contour_map(&rgb, &ContourParams { threshold: t }, &mut out).expect("same size");
        let mut expected_n = 0;
        for y in 0..h {
            for x in 0..w {
                let want = u8::from(slow[y * w + x] > t);
                expected_n += usize::from(want);
                assert_eq!(
                    buf[y * out_stride + x],
                    want,
                    "({x}, {y}) of {w}x{h}, T {t}"
                );
            }
            assert_eq!(buf[y * out_stride + w..y * out_stride + out_stride], [7; 3]);
        }
        assert_eq!(n, expected_n);
    }

    fn noise(len: usize, seed: u64) -> Vec<u8> {
        // SplitMix64: a fixed, seeded byte stream.
        let mut s = seed;
        (0..len)
            .map(|_| {
                s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = s;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                (z ^ (z >> 31)) as u8
            })
            .collect()
    }

    #[test]
    fn tiny_and_tile_edge_sizes_match_slow_definition() {
        let sizes = [
            (1, 1),
            (1, 7),
            (7, 1),
            (2, 2),
            (2, 1),
            (1, 2),
            (3, 3),
            (2, 5),
            (5, 2),
            (256, 2),
            (257, 3),
            (258, 2),
            (259, 1),
            (513, 2),
        ];
        for (i, &(w, h)) in sizes.iter().enumerate() {
            let stride = 3 * w + i % 4;
            let img = noise(stride * h, i as u64);
            for t in [0, 100, DEFAULT_CONTOUR_THRESHOLD, 70_000] {
                check_against_slow(&img, w, h, stride, t);
            }
        }
    }

    #[test]
    fn extreme_values_fit_the_integer_ranges() {
        // A vertical 0 -> 255 step: at the column left of the step g3x = 1020 and g5x = 12240 in
        // every channel, so the score there is 3 x (12 x 1020 + 12240) = 73440 > u16::MAX.
        let (w, h) = (9, 8);
        let img: Vec<u8> = (0..w * h * 3)
            .map(|i| if (i / 3) % w >= 5 { 255 } else { 0 })
            .collect();
        check_against_slow(&img, w, h, 3 * w, DEFAULT_CONTOUR_THRESHOLD);
        let mut scores = vec![0u32; w * h];
        let rgb = Rgb8View::packed(&img, w, h).expect("valid");
        contour_scores(&rgb, &mut scores).expect("sizes match");
        assert!(scores.iter().all(|&s| s <= MAX_CONTOUR_SCORE));
        assert!(
            scores.iter().any(|&s| s > 65_535),
            "u32 score path exercised"
        );
    }

    fn image_strategy(
        max_w: usize,
        max_h: usize,
    ) -> impl Strategy<Value = (usize, usize, usize, Vec<u8>)> {
        (1..=max_w, 1..=max_h, 0usize..7).prop_flat_map(|(w, h, pad)| {
            let stride = 3 * w + pad;
            (
                Just(w),
                Just(h),
                Just(stride),
                proptest::collection::vec(any::<u8>(), stride * (h - 1) + 3 * w),
            )
        })
    }

    fn threshold_strategy() -> impl Strategy<Value = u32> {
        prop_oneof![0u32..20_000, 60_000u32..=MAX_CONTOUR_SCORE + 5]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn fused_matches_slow_definition(
            (w, h, stride, img) in image_strategy(24, 12),
            t in threshold_strategy(),
        ) {
            check_against_slow(&img, w, h, stride, t);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(8))]
        #[test]
        fn fused_matches_slow_definition_across_tiles(
            (w, h, stride, img) in image_strategy(600, 3),
            t in threshold_strategy(),
        ) {
            check_against_slow(&img, w, h, stride, t);
        }
    }

    /// SHA-256 of `contour_map` (0/1 bytes, row-major) on the RGB test image at the default T.
    const GOLDEN_CONTOUR_SHA256: &str =
        "c712aa342d4845ece8fd92de4f53337ef5d875c4fc97e4b774d36016b7c8cdb2";
    /// Contour pixel count of the same map.
    const GOLDEN_CONTOUR_COUNT: usize = 4575;

    #[test]
    fn golden_contour_map_of_reference_image() {
        let rgb = test_image_rgb(W, H);
        let mut buf = vec![0u8; W * H];
        let mut out = GrayViewMut::packed(&mut buf, W, H).expect("640x480");
        let n = contour_map(&rgb_view(&rgb), &ContourParams::default(), &mut out).expect("same");
        // Plausibility, independent of the fused kernel: the score from the four separately
        // verified (OpenCV-equal) responses.
        let r = responses4(None, Some(&rgb));
        let mut want = vec![0u8; W * H];
        for (p, o) in want.iter_mut().enumerate() {
            let mut s = 0i32;
            for c in 0..3 {
                let g = [0, 1, 2, 3].map(|k| i32::from(r[k][3 * p + c]).abs());
                s += 12 * (g[0] + g[1]) + g[2] + g[3];
            }
            *o = u8::from(s > DEFAULT_CONTOUR_THRESHOLD as i32);
        }
        assert_eq!(buf, want);
        assert_eq!(n, want.iter().filter(|&&v| v == 1).count());
        assert_eq!(sha_hex(&buf), GOLDEN_CONTOUR_SHA256);
        assert_eq!(n, GOLDEN_CONTOUR_COUNT);
    }

    #[test]
    fn bad_sizes_are_typed_errors() {
        let img = [0u8; 4 * 3 * 3];
        let rgb = Rgb8View::packed(&img, 4, 3).expect("4x3");
        let mut buf = [0u8; 12];
        let mut out = GrayViewMut::packed(&mut buf, 3, 4).expect("3x4");
        assert_eq!(
            contour_map(&rgb, &ContourParams::default(), &mut out),
            Err(ContourError::SizeMismatch {
                expected: (4, 3),
                actual: (3, 4)
            })
        );
        let mut s = [0u32; 11];
        assert_eq!(
            contour_scores(&rgb, &mut s),
            Err(ContourError::OutputLength {
                len: 11,
                needed: 12
            })
        );
        let mut r = [0i16; 12];
        assert_eq!(
            sobel_response_rgb(&rgb, SobelKernel::K5Dx, &mut r),
            Err(ContourError::OutputLength {
                len: 12,
                needed: 36
            })
        );
        let g = GrayView::packed(&img[..12], 4, 3).expect("4x3");
        let mut r13 = [0i16; 13];
        assert_eq!(
            sobel_response(&g, SobelKernel::K3Dy, &mut r13),
            Err(ContourError::OutputLength {
                len: 13,
                needed: 12
            })
        );
        // Zero size never reaches the contour stage: the view refuses it.
        assert_eq!(
            Rgb8View::packed(&img, 0, 3).err(),
            Some(ImageError::ZeroSize)
        );
        // A flat image has no contour at any threshold, and T = MAX gives an empty map.
        let mut ok = [9u8; 12];
        let mut out = GrayViewMut::packed(&mut ok, 4, 3).expect("4x3");
        assert_eq!(
            contour_map(&rgb, &ContourParams { threshold: 0 }, &mut out),
            Ok(0)
        );
        assert_eq!(ok, [0; 12]);
    }
}

//! Mask and box (SPEC 3): region growing on a grid of cells between three probability
//! thresholds, then the bounding box of the grown mask, per object and per instance.
//!
//! Pipeline, on the grid of cells (8 x 8 image px; `8 / downscale` net px when the segmentation
//! net runs at a downscale):
//! 1. `G_t = (max over the cell of P) >= t` for `t = t_high, t_mid, t_low` (0.9, 0.7, 0.5).
//! 2. `M1 = dilate3x3(G_high) AND G_mid`; `M = dilate3x3(M1) AND G_low`.
//! 3. Box = bounding box of `dilate3x3(M)` in cells, times the cell size, clipped to the image.
//!    No cell at `t_high`: the object is [`ObjectMask::Absent`] (a result, not an error).
//! 4. Instances (beyond the paper): the 8-connected components of `M`, each with the box of its
//!    own `dilate3x3`, in raster order of their first cell.
//!
//! Choices the paper's code leaves open, fixed here:
//! - `max over the cell >= t` (the paper code uses `>`; SPEC says `>=`). Since the maximum passes
//!   a threshold exactly when one pixel does, each pixel is tested and the results OR-ed.
//! - Cells at the right and bottom border may be partial (the grid has `ceil(w / cell)` columns);
//!   the maximum is over the pixels that exist. (torch `max_pool2d` would drop them.)
//! - The paper code pools `G_0.9` over 16 px and upsamples; here all three levels use the same
//!   8 px cells, as the paper's text and SPEC describe.
//! - Dilation pads with "off" cells (a 3x3 ones kernel with zero padding).
//! - Boxes are half-open `[x0, x1) x [y0, y1)` in image px and cover whole cells: `x1` is the
//!   end of the last cell (the paper code's `cmax * 8` drops the last cell's 7 pixels).
//! - NaN scores are below every threshold.
//!
//! Memory: the caller passes a scratch byte buffer of [`mask_scratch_len`]`(cols, rows)` bytes;
//! the cell layers are returned as a [`CellGrid`] that borrows it (for stage pictures).
//!
//! Length: the stage is about 730 lines; the rest of the file is its tests (kept beside the
//! private cell passes they check).

use core::fmt;

use crate::image::{ImageError, PlanarF32View};

/// Size of a cell in image px (SPEC 3: 8 x 8 image pixels).
pub const CELL_IMAGE_PX: usize = 8;

/// Bit of a cell's flags: `max P >= t_high` (G_0.9).
pub const CELL_HIGH: u8 = 1 << 0;
/// Bit of a cell's flags: `max P >= t_mid` (G_0.7).
pub const CELL_MID: u8 = 1 << 1;
/// Bit of a cell's flags: `max P >= t_low` (G_0.5).
pub const CELL_LOW: u8 = 1 << 2;
/// Bit of a cell's flags: first growth step, `dilate3x3(G_high) AND G_mid`.
pub const CELL_GROWN_MID: u8 = 1 << 3;
/// Bit of a cell's flags: the mask `M = dilate3x3(M1) AND G_low`.
pub const CELL_MASK: u8 = 1 << 4;
/// Bit of a cell's flags: `dilate3x3(M)`, the cells the box encloses.
pub const CELL_BOXED: u8 = 1 << 5;
/// Bit used while labelling components; always clear in a returned grid.
const CELL_VISITED: u8 = 1 << 7;

/// Cumulative threshold bits per pixel level (0 = below `t_low`, 3 = at or above `t_high`).
const LEVEL_BITS: [u8; 4] = [
    0,
    CELL_LOW,
    CELL_LOW | CELL_MID,
    CELL_LOW | CELL_MID | CELL_HIGH,
];

/// Why the mask stage could not run.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum MaskError {
    /// A threshold is NaN or not in (0, 1), or they are not strictly descending
    /// (`t_high > t_mid > t_low`).
    InvalidThresholds {
        /// t_high given.
        high: f32,
        /// t_mid given.
        mid: f32,
        /// t_low given.
        low: f32,
    },
    /// The cell size or the downscale is zero, or the cell is not a whole number of net px
    /// (`CELL_IMAGE_PX` not a multiple of `downscale`).
    InvalidGeometry {
        /// Cell size in net px.
        cell_px: usize,
        /// Image px per net px.
        downscale: usize,
    },
    /// The class index is not a channel of the score planes.
    ClassOutOfRange {
        /// Class (channel) asked for.
        class: usize,
        /// Channels the planes have.
        channels: usize,
    },
    /// Logits need at least two channels (background and one object).
    TooFewLogitChannels {
        /// Channels the planes have.
        channels: usize,
    },
    /// The score planes do not have the size `ceil(image / downscale)`.
    SizeMismatch {
        /// Expected (width, height) in net px.
        expected: (usize, usize),
        /// Actual (width, height) in net px.
        actual: (usize, usize),
    },
    /// The scratch buffer is shorter than [`mask_scratch_len`].
    ScratchTooSmall {
        /// Scratch length in bytes.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// An image view error (output planes of [`crate::seg::softmax_probabilities`]).
    Image(ImageError),
}

impl fmt::Display for MaskError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidThresholds { high, mid, low } => write!(
                f,
                "mask thresholds ({high}, {mid}, {low}) must lie in (0, 1) and descend"
            ),
            Self::InvalidGeometry { cell_px, downscale } => write!(
                f,
                "cell of {cell_px} net px at downscale {downscale} is not a valid cell grid"
            ),
            Self::ClassOutOfRange { class, channels } => {
                write!(
                    f,
                    "class {class} is not one of the {channels} score channels"
                )
            }
            Self::TooFewLogitChannels { channels } => {
                write!(f, "logits need at least 2 channels, got {channels}")
            }
            Self::SizeMismatch { expected, actual } => write!(
                f,
                "score planes are {}x{}, expected {}x{}",
                actual.0, actual.1, expected.0, expected.1
            ),
            Self::ScratchTooSmall { len, needed } => {
                write!(f, "mask scratch holds {len} bytes, needs {needed}")
            }
            Self::Image(e) => write!(f, "{e}"),
        }
    }
}

impl core::error::Error for MaskError {}

impl From<ImageError> for MaskError {
    fn from(e: ImageError) -> Self {
        Self::Image(e)
    }
}

/// Thresholds of the region growing (probabilities in (0, 1), strictly descending).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct MaskParams {
    /// Seed threshold: a cell at this level makes the object present. Default 0.9.
    pub t_high: f32,
    /// First growth threshold. Default 0.7.
    pub t_mid: f32,
    /// Second growth threshold. Default 0.5.
    pub t_low: f32,
}

impl Default for MaskParams {
    fn default() -> Self {
        Self {
            t_high: 0.9,
            t_mid: 0.7,
            t_low: 0.5,
        }
    }
}

impl MaskParams {
    /// Checks that every threshold is in the open interval (0, 1) and
    /// `t_high > t_mid > t_low` (NaN fails).
    pub fn validate(&self) -> Result<(), MaskError> {
        let ok = |t: f32| t > 0.0 && t < 1.0;
        if ok(self.t_high)
            && ok(self.t_mid)
            && ok(self.t_low)
            && self.t_high > self.t_mid
            && self.t_mid > self.t_low
        {
            Ok(())
        } else {
            Err(MaskError::InvalidThresholds {
                high: self.t_high,
                mid: self.t_mid,
                low: self.t_low,
            })
        }
    }
}

/// The segmentation net's scores for one object class, in net px.
#[derive(Debug, Clone, Copy)]
pub enum ClassScores<'a> {
    /// Probabilities of the class in plane `channel` (values in [0, 1]; others are compared as
    /// they are).
    Probability {
        /// Probability planes (any number of channels).
        planes: PlanarF32View<'a>,
        /// Plane of the class.
        channel: usize,
    },
    /// Raw logits, K + 1 channels (channel 0 background), of which `class` is the object.
    ///
    /// Two channels: `P_k >= t  <=>  l_k - l_other >= ln(t / (1 - t))`, no exponentials.
    /// More channels: `P_k >= t  <=>  sum_j exp(l_j - l_k) <= 1 / t` (the softmax
    /// `P_k = 1 / sum_j exp(l_j - l_k)` without the division; `exp` is `libm::expf`, summed in
    /// channel order; an overflow to +inf correctly fails every threshold).
    Logits {
        /// Logit planes, K + 1 >= 2 channels.
        logits: PlanarF32View<'a>,
        /// Channel of the object class.
        class: usize,
    },
}

impl ClassScores<'_> {
    fn planes(&self) -> &PlanarF32View<'_> {
        match self {
            Self::Probability { planes, .. } => planes,
            Self::Logits { logits, .. } => logits,
        }
    }
}

/// How the net's pixel grid relates to the image and to the cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CellGeometry {
    /// Image width in px (boxes are clipped to it).
    pub image_width: usize,
    /// Image height in px.
    pub image_height: usize,
    /// Image px per net px (1 at full resolution, 2 at half resolution).
    pub downscale: usize,
    /// Cell side in net px (`CELL_IMAGE_PX / downscale`: 8 at full, 4 at half resolution).
    pub cell_px: usize,
}

impl CellGeometry {
    /// The SPEC geometry: 8-image-px cells for a net running at `downscale` (1, 2, 4 or 8).
    pub fn new(
        image_width: usize,
        image_height: usize,
        downscale: usize,
    ) -> Result<Self, MaskError> {
        if downscale == 0 || !CELL_IMAGE_PX.is_multiple_of(downscale) {
            return Err(MaskError::InvalidGeometry {
                cell_px: 0,
                downscale,
            });
        }
        Ok(Self {
            image_width,
            image_height,
            downscale,
            cell_px: CELL_IMAGE_PX / downscale,
        })
    }

    /// Size of the net's planes, `ceil(image / downscale)`, in net px.
    pub fn net_size(&self) -> (usize, usize) {
        let d = self.downscale.max(1);
        (self.image_width.div_ceil(d), self.image_height.div_ceil(d))
    }

    /// Cell grid (columns, rows): `ceil(net / cell_px)`.
    pub fn grid_size(&self) -> (usize, usize) {
        let (w, h) = self.net_size();
        let c = self.cell_px.max(1);
        (w.div_ceil(c), h.div_ceil(c))
    }

    /// Side of a cell in image px.
    pub fn cell_image_px(&self) -> usize {
        self.cell_px * self.downscale
    }

    fn validate(&self) -> Result<(), MaskError> {
        if self.cell_px == 0
            || self.downscale == 0
            || self.image_width == 0
            || self.image_height == 0
        {
            return Err(MaskError::InvalidGeometry {
                cell_px: self.cell_px,
                downscale: self.downscale,
            });
        }
        Ok(())
    }
}

/// Scratch bytes [`object_mask`] needs for a `cols x rows` cell grid: one flag byte per cell plus
/// a 4-byte flood-fill stack entry per cell (80 x 60 cells: 24 000 bytes). Saturates on overflow.
pub const fn mask_scratch_len(cols: usize, rows: usize) -> usize {
    cols.saturating_mul(rows).saturating_mul(5)
}

/// Axis-aligned box in image px, half-open: columns `x0..x1`, rows `y0..y1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ObjectBox {
    /// First column (px, inclusive).
    pub x0: u32,
    /// First row (px, inclusive).
    pub y0: u32,
    /// End column (px, exclusive).
    pub x1: u32,
    /// End row (px, exclusive).
    pub y1: u32,
}

impl ObjectBox {
    /// Width in px (`x1 - x0`, 0 if inverted).
    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }
    /// Height in px (`y1 - y0`, 0 if inverted).
    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }
    /// True when the box holds no pixel.
    pub fn is_empty(&self) -> bool {
        self.width() == 0 || self.height() == 0
    }
}

/// Whether the object is in the image, and its box (SPEC 3 step 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ObjectMask {
    /// No cell reaches `t_high`.
    Absent,
    /// The box of `dilate3x3(M)` over all instances, image px.
    Present(ObjectBox),
}

impl ObjectMask {
    /// The box, or `None` when absent.
    pub fn bbox(&self) -> Option<ObjectBox> {
        match self {
            Self::Absent => None,
            Self::Present(b) => Some(*b),
        }
    }
}

/// One 8-connected component of the mask `M`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ObjectInstance {
    /// Box of the component's `dilate3x3`, image px, clipped to the image.
    pub bbox: ObjectBox,
    /// Cells in the component (of `M`).
    pub cells: u32,
    /// Cells of the component at `t_high` (>= 1).
    pub high_cells: u32,
}

/// Borrowed cell layers of one run of [`object_mask`] (for debugging pictures).
#[derive(Debug, Clone, Copy)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CellGrid<'a> {
    flags: &'a [u8],
    cols: usize,
    rows: usize,
    cell_image_px: usize,
    image_width: usize,
    image_height: usize,
}

impl<'a> CellGrid<'a> {
    /// Columns of cells.
    pub fn cols(&self) -> usize {
        self.cols
    }
    /// Rows of cells.
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Side of a cell in image px.
    pub fn cell_image_px(&self) -> usize {
        self.cell_image_px
    }
    /// Flag bits (`CELL_*`) of cell (col, row), 0 outside the grid.
    pub fn flags(&self, col: usize, row: usize) -> u8 {
        if col >= self.cols || row >= self.rows {
            return 0;
        }
        self.flags[row * self.cols + col]
    }
    /// All flags in raster order (`rows x cols` bytes).
    pub fn as_bytes(&self) -> &'a [u8] {
        self.flags
    }
    /// Cell at `t_high` (G_0.9).
    pub fn high(&self, col: usize, row: usize) -> bool {
        self.flags(col, row) & CELL_HIGH != 0
    }
    /// Cell at `t_mid` (G_0.7).
    pub fn mid(&self, col: usize, row: usize) -> bool {
        self.flags(col, row) & CELL_MID != 0
    }
    /// Cell at `t_low` (G_0.5).
    pub fn low(&self, col: usize, row: usize) -> bool {
        self.flags(col, row) & CELL_LOW != 0
    }
    /// Cell in the final mask `M`.
    pub fn mask(&self, col: usize, row: usize) -> bool {
        self.flags(col, row) & CELL_MASK != 0
    }
    /// Cell in `dilate3x3(M)` (inside a box).
    pub fn boxed(&self, col: usize, row: usize) -> bool {
        self.flags(col, row) & CELL_BOXED != 0
    }
    /// Image-px rectangle of cell (col, row), clipped to the image (empty outside the grid).
    pub fn cell_rect(&self, col: usize, row: usize) -> ObjectBox {
        if col >= self.cols || row >= self.rows {
            return ObjectBox::default();
        }
        self.cells_to_box(col, row, col, row)
    }

    fn cells_to_box(&self, c0: usize, r0: usize, c1: usize, r1: usize) -> ObjectBox {
        let s = self.cell_image_px;
        let to = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
        ObjectBox {
            x0: to((c0 * s).min(self.image_width)),
            y0: to((r0 * s).min(self.image_height)),
            x1: to(((c1 + 1) * s).min(self.image_width)),
            y1: to(((r1 + 1) * s).min(self.image_height)),
        }
    }
}

/// Result of [`object_mask`]: presence and box, instances, and the cell layers.
#[derive(Debug, Clone)]
pub struct MaskResult<'a, const MAX: usize> {
    /// Absent, or the box of the whole grown mask.
    pub object: ObjectMask,
    /// Up to `MAX` instances (components of `M` with a `t_high` cell), raster order of their
    /// first cell.
    pub instances: heapless::Vec<ObjectInstance, MAX>,
    /// Instances found beyond `MAX` (not in `instances`).
    pub dropped_instances: usize,
    /// The cell layers (borrows the scratch).
    pub grid: CellGrid<'a>,
}

/// Runs SPEC 3 for one object class: cell thresholds, region growing, boxes and instances.
///
/// `scratch` must hold [`mask_scratch_len`]`(cols, rows)` bytes for `geometry.grid_size()`; the
/// returned [`CellGrid`] borrows its first `cols x rows` bytes. The score planes must have
/// `geometry.net_size()`.
pub fn object_mask<'s, const MAX: usize>(
    scores: &ClassScores<'_>,
    geometry: &CellGeometry,
    params: &MaskParams,
    scratch: &'s mut [u8],
) -> Result<MaskResult<'s, MAX>, MaskError> {
    params.validate()?;
    geometry.validate()?;
    let planes = scores.planes();
    let expected = geometry.net_size();
    if planes.size() != expected {
        return Err(MaskError::SizeMismatch {
            expected,
            actual: planes.size(),
        });
    }
    let (cols, rows) = geometry.grid_size();
    let n = cols.saturating_mul(rows);
    // The flood-fill stack stores u32 cell indices.
    if u32::try_from(n).is_err() {
        return Err(MaskError::InvalidGeometry {
            cell_px: geometry.cell_px,
            downscale: geometry.downscale,
        });
    }
    let needed = mask_scratch_len(cols, rows);
    if scratch.len() < needed {
        return Err(MaskError::ScratchTooSmall {
            len: scratch.len(),
            needed,
        });
    }
    let (flags, rest) = scratch.split_at_mut(n);
    let stack = &mut rest[..4 * n];
    flags.fill(0);

    threshold_cells(scores, params, geometry.cell_px, cols, flags)?;
    dilate_and(flags, cols, rows, CELL_HIGH, CELL_MID, CELL_GROWN_MID);
    dilate_and(flags, cols, rows, CELL_GROWN_MID, CELL_LOW, CELL_MASK);
    dilate_and(flags, cols, rows, CELL_MASK, 0, CELL_BOXED);

    let mut grid = CellGrid {
        flags: &[],
        cols,
        rows,
        cell_image_px: geometry.cell_image_px(),
        image_width: geometry.image_width,
        image_height: geometry.image_height,
    };

    // Whole-object box: bounding box of dilate3x3(M); present iff a t_high cell exists.
    let mut any_high = false;
    let mut bb: Option<(usize, usize, usize, usize)> = None;
    for r in 0..rows {
        for c in 0..cols {
            let f = flags[r * cols + c];
            any_high |= f & CELL_HIGH != 0;
            if f & CELL_BOXED != 0 {
                bb = Some(match bb {
                    None => (c, r, c, r),
                    Some((c0, r0, c1, r1)) => (c0.min(c), r0.min(r), c1.max(c), r1.max(r)),
                });
            }
        }
    }
    let object = match (any_high, bb) {
        (true, Some((c0, r0, c1, r1))) => ObjectMask::Present(grid.cells_to_box(c0, r0, c1, r1)),
        _ => ObjectMask::Absent,
    };

    let mut instances = heapless::Vec::new();
    let mut dropped_instances = 0;
    for start in 0..n {
        if flags[start] & (CELL_MASK | CELL_VISITED) != CELL_MASK {
            continue;
        }
        let comp = flood_fill(flags, stack, cols, rows, start);
        // With 8-connectivity every component of M holds a t_high cell (each M cell is within
        // one step of an M1 cell, which is within one step of a G_high cell, and both are in M);
        // the test is kept so that the rule stays true if the growth steps change.
        if comp.high_cells == 0 {
            continue;
        }
        let c0 = comp.c0.saturating_sub(1);
        let r0 = comp.r0.saturating_sub(1);
        let c1 = (comp.c1 + 1).min(cols - 1);
        let r1 = (comp.r1 + 1).min(rows - 1);
        let inst = ObjectInstance {
            bbox: grid.cells_to_box(c0, r0, c1, r1),
            cells: comp.cells,
            high_cells: comp.high_cells,
        };
        if instances.push(inst).is_err() {
            dropped_instances += 1;
        }
    }
    for f in flags.iter_mut() {
        *f &= !CELL_VISITED;
    }
    grid.flags = flags;
    Ok(MaskResult {
        object,
        instances,
        dropped_instances,
        grid,
    })
}

/// Per-pixel threshold level, OR-ed into the cell flags.
fn threshold_cells(
    scores: &ClassScores<'_>,
    params: &MaskParams,
    cell_px: usize,
    cols: usize,
    flags: &mut [u8],
) -> Result<(), MaskError> {
    match scores {
        ClassScores::Probability { planes, channel } => {
            if *channel >= planes.channels() {
                return Err(MaskError::ClassOutOfRange {
                    class: *channel,
                    channels: planes.channels(),
                });
            }
            let (hi, mid, lo) = (params.t_high, params.t_mid, params.t_low);
            for y in 0..planes.height() {
                let row = planes.plane_row(*channel, y);
                let frow = &mut flags[(y / cell_px) * cols..];
                for (x, &p) in row.iter().enumerate() {
                    let level = usize::from(p >= lo) + usize::from(p >= mid) + usize::from(p >= hi);
                    frow[x / cell_px] |= LEVEL_BITS[level];
                }
            }
        }
        ClassScores::Logits { logits, class } => {
            let k = logits.channels();
            if k < 2 {
                return Err(MaskError::TooFewLogitChannels { channels: k });
            }
            if *class >= k {
                return Err(MaskError::ClassOutOfRange {
                    class: *class,
                    channels: k,
                });
            }
            if k == 2 {
                let other = 1 - *class;
                let lt = |t: f32| libm::logf(t / (1.0 - t));
                let (hi, mid, lo) = (lt(params.t_high), lt(params.t_mid), lt(params.t_low));
                for y in 0..logits.height() {
                    let rk = logits.plane_row(*class, y);
                    let ro = logits.plane_row(other, y);
                    let frow = &mut flags[(y / cell_px) * cols..];
                    for (x, (&a, &b)) in rk.iter().zip(ro).enumerate() {
                        let d = a - b;
                        let level =
                            usize::from(d >= lo) + usize::from(d >= mid) + usize::from(d >= hi);
                        frow[x / cell_px] |= LEVEL_BITS[level];
                    }
                }
            } else {
                let (hi, mid, lo) = (1.0 / params.t_high, 1.0 / params.t_mid, 1.0 / params.t_low);
                for y in 0..logits.height() {
                    let rk = logits.plane_row(*class, y);
                    let frow = &mut flags[(y / cell_px) * cols..];
                    for (x, &lk) in rk.iter().enumerate() {
                        let mut s = 0.0f32;
                        for j in 0..k {
                            s += libm::expf(logits.plane_row(j, y)[x] - lk);
                            if s > lo || s.is_nan() {
                                // Already below t_low (or NaN): no level.
                                break;
                            }
                        }
                        let level =
                            usize::from(s <= lo) + usize::from(s <= mid) + usize::from(s <= hi);
                        frow[x / cell_px] |= LEVEL_BITS[level];
                    }
                }
            }
        }
    }
    Ok(())
}

/// Sets `dst` on every cell whose 3x3 neighbourhood (zero-padded) has `src`, and that has all
/// bits of `and` (0: no condition).
fn dilate_and(flags: &mut [u8], cols: usize, rows: usize, src: u8, and: u8, dst: u8) {
    for r in 0..rows {
        for c in 0..cols {
            let i = r * cols + c;
            if flags[i] & and != and {
                continue;
            }
            let mut hit = false;
            for rr in r.saturating_sub(1)..(r + 2).min(rows) {
                for cc in c.saturating_sub(1)..(c + 2).min(cols) {
                    hit |= flags[rr * cols + cc] & src != 0;
                }
            }
            if hit {
                flags[i] |= dst;
            }
        }
    }
}

struct Component {
    c0: usize,
    r0: usize,
    c1: usize,
    r1: usize,
    cells: u32,
    high_cells: u32,
}

/// 8-connected flood fill of `CELL_MASK` cells from `start`, marking them visited. The stack holds
/// u32 little-endian cell indices; every cell is pushed at most once, so `4 x cells` bytes suffice.
fn flood_fill(
    flags: &mut [u8],
    stack: &mut [u8],
    cols: usize,
    rows: usize,
    start: usize,
) -> Component {
    let push = |stack: &mut [u8], top: &mut usize, i: usize| {
        let b = (i as u32).to_le_bytes();
        stack[4 * *top..4 * *top + 4].copy_from_slice(&b);
        *top += 1;
    };
    let mut comp = Component {
        c0: start % cols,
        r0: start / cols,
        c1: start % cols,
        r1: start / cols,
        cells: 0,
        high_cells: 0,
    };
    let mut top = 0usize;
    flags[start] |= CELL_VISITED;
    push(stack, &mut top, start);
    while top > 0 {
        top -= 1;
        let mut b = [0u8; 4];
        b.copy_from_slice(&stack[4 * top..4 * top + 4]);
        let i = u32::from_le_bytes(b) as usize;
        let (c, r) = (i % cols, i / cols);
        comp.cells += 1;
        comp.high_cells += u32::from(flags[i] & CELL_HIGH != 0);
        comp.c0 = comp.c0.min(c);
        comp.r0 = comp.r0.min(r);
        comp.c1 = comp.c1.max(c);
        comp.r1 = comp.r1.max(r);
        for rr in r.saturating_sub(1)..(r + 2).min(rows) {
            for cc in c.saturating_sub(1)..(c + 2).min(cols) {
                let j = rr * cols + cc;
                if flags[j] & (CELL_MASK | CELL_VISITED) == CELL_MASK {
                    flags[j] |= CELL_VISITED;
                    push(stack, &mut top, j);
                }
            }
        }
    }
    comp
}

#[cfg(test)]
// Tests may panic on setup failures: that is how a test fails.
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::image::PlanarF32ViewMut;
    use crate::seg::softmax_probabilities;
    use std::vec;
    use std::vec::Vec;

    fn run<const MAX: usize>(
        scores: &ClassScores<'_>,
        geo: &CellGeometry,
        scratch: &mut Vec<u8>,
    ) -> (ObjectMask, Vec<ObjectInstance>, usize, Vec<u8>) {
        let (c, r) = geo.grid_size();
        scratch.resize(mask_scratch_len(c, r), 0xAA);
        let res = object_mask::<MAX>(scores, geo, &MaskParams::default(), scratch).expect("valid");
        (
            res.object,
            res.instances.iter().copied().collect(),
            res.dropped_instances,
            res.grid.as_bytes().to_vec(),
        )
    }

    /// Synthetic probability plane: two blobs of different peak and one isolated 0.6 speck
    /// (a false positive that region growing must not reach), plus a ramp.
    fn synthetic(w: usize, h: usize) -> Vec<f32> {
        let sq = |v: f32| v * v;
        let mut p = vec![0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f32, y as f32);
                let b1 = 0.97
                    * libm::expf(
                        -(sq(fx - 0.3 * w as f32) + sq(fy - 0.4 * h as f32)) / (2.0 * 900.0),
                    );
                let b2 = 0.93
                    * libm::expf(
                        -(sq(fx - 0.75 * w as f32) + sq(fy - 0.7 * h as f32)) / (2.0 * 300.0),
                    );
                let speck = if (x / 8 == 2) && (y / 8 == (h / 8) - 2) {
                    0.6
                } else {
                    0.0
                };
                let ramp = 0.55 * fx / w as f32 * (fy / h as f32);
                p[y * w + x] = b1.max(b2).max(speck).max(ramp);
            }
        }
        p
    }

    #[test]
    fn speck_and_absent() {
        let (w, h) = (64, 48);
        let mut prob = vec![0.2f32; w * h];
        prob[5 * w + 5] = 0.89; // below 0.9 everywhere: absent
        let planes = PlanarF32View::packed(&prob, 1, w, h).expect("plane");
        let geo = CellGeometry::new(w, h, 1).expect("geo");
        let mut s = Vec::new();
        let (obj, inst, _, grid) = run::<4>(
            &ClassScores::Probability { planes, channel: 0 },
            &geo,
            &mut s,
        );
        assert_eq!(obj, ObjectMask::Absent);
        assert!(inst.is_empty());
        assert_eq!(grid[0] & CELL_MID, CELL_MID);
        // A single 0.9 pixel in cell (3, 2): box = cells 2..=4 x 1..=3.
        prob[(2 * 8 + 7) * w + 3 * 8] = 0.9;
        let planes = PlanarF32View::packed(&prob, 1, w, h).expect("plane");
        let (obj, inst, _, _) = run::<4>(
            &ClassScores::Probability { planes, channel: 0 },
            &geo,
            &mut s,
        );
        let want = ObjectBox {
            x0: 16,
            y0: 8,
            x1: 40,
            y1: 32,
        };
        assert_eq!(obj, ObjectMask::Present(want));
        assert_eq!(inst.len(), 1);
        assert_eq!(inst[0].bbox, want);
        assert_eq!((want.width(), want.height()), (24, 24));
    }

    #[test]
    fn instances_in_raster_order_and_dropped() {
        let (w, h) = (80, 40);
        let mut prob = vec![0f32; w * h];
        // Seeds at cells (8,1), (1,3), (5,3): raster order of first cell is (8,1), (1,3), (5,3).
        for (c, r) in [(8usize, 1usize), (1, 3), (5, 3)] {
            prob[(r * 8 + 3) * w + c * 8 + 3] = 0.95;
        }
        let planes = PlanarF32View::packed(&prob, 1, w, h).expect("plane");
        let geo = CellGeometry::new(w, h, 1).expect("geo");
        let mut s = Vec::new();
        let (obj, inst, dropped, _) = run::<2>(
            &ClassScores::Probability { planes, channel: 0 },
            &geo,
            &mut s,
        );
        assert_eq!(dropped, 1);
        assert_eq!(
            inst[0].bbox,
            ObjectBox {
                x0: 56,
                y0: 0,
                x1: 80,
                y1: 24
            }
        );
        assert_eq!(
            inst[1].bbox,
            ObjectBox {
                x0: 0,
                y0: 16,
                x1: 24,
                y1: 40
            }
        );
        assert_eq!(
            obj.bbox(),
            Some(ObjectBox {
                x0: 0,
                y0: 0,
                x1: 80,
                y1: 40
            })
        );
        // Two seeds two cells apart: dilated boxes touch but M does not: 2 components.
        // Diagonal neighbours are one component (8-connectivity).
        let mut prob = vec![0f32; w * h];
        prob[(8 + 1) * w + 8 + 1] = 0.95; // cell (1,1)
        prob[(16 + 1) * w + 16 + 1] = 0.95; // cell (2,2)
        let planes = PlanarF32View::packed(&prob, 1, w, h).expect("plane");
        let (_, inst, _, _) = run::<4>(
            &ClassScores::Probability { planes, channel: 0 },
            &geo,
            &mut s,
        );
        assert_eq!(inst.len(), 1);
        assert_eq!(inst[0].high_cells, 2);
    }

    #[test]
    fn logits_agree_with_probabilities() {
        let (w, h) = (96, 64);
        let prob = synthetic(w, h);
        // Two classes: logit difference d = ln(p / (1 - p)) split as (-d/2, d/2); thresholds are
        // compared in different spaces, so keep values away from the boundaries.
        let nudge = |p: f32| {
            for t in [0.5f32, 0.7, 0.9] {
                if (p - t).abs() < 1e-3 {
                    return t + 2e-3;
                }
            }
            p.clamp(1e-4, 1.0 - 1e-4)
        };
        let prob: Vec<f32> = prob.into_iter().map(nudge).collect();
        let mut two = vec![0f32; 2 * w * h];
        let mut three = vec![0f32; 3 * w * h];
        for i in 0..w * h {
            let p = prob[i];
            let d = libm::logf(p / (1.0 - p));
            two[i] = -d / 2.0;
            two[w * h + i] = d / 2.0;
            // Three classes: background 0, class 2 the object, class 1 a constant logit.
            three[i] = 0.0;
            three[w * h + i] = -2.0;
            // P_2 = e^l / (1 + e^-2 + e^l) = p  =>  e^l = p (1 + e^-2) / (1 - p).
            three[2 * w * h + i] = libm::logf(p * (1.0 + libm::expf(-2.0)) / (1.0 - p));
        }
        let geo = CellGeometry::new(w, h, 1).expect("geo");
        let mut s = Vec::new();
        let pp = PlanarF32View::packed(&prob, 1, w, h).expect("p");
        let want = run::<8>(
            &ClassScores::Probability {
                planes: pp,
                channel: 0,
            },
            &geo,
            &mut s,
        );
        let l2 = PlanarF32View::packed(&two, 2, w, h).expect("l2");
        let got2 = run::<8>(
            &ClassScores::Logits {
                logits: l2,
                class: 1,
            },
            &geo,
            &mut s,
        );
        let l3 = PlanarF32View::packed(&three, 3, w, h).expect("l3");
        let got3 = run::<8>(
            &ClassScores::Logits {
                logits: l3,
                class: 2,
            },
            &geo,
            &mut s,
        );
        assert_eq!(want.3, got2.3);
        assert_eq!(want.3, got3.3);
        assert_eq!(want.0, got2.0);
        assert!(matches!(want.0, ObjectMask::Present(_)));
        // Softmax helper reproduces p on the 3-class logits.
        let mut out = vec![0f32; 3 * w * h];
        let mut ov = PlanarF32ViewMut::packed(&mut out, 3, w, h).expect("o");
        softmax_probabilities(&l3, &mut ov).expect("softmax");
        for i in 0..w * h {
            assert!((out[2 * w * h + i] - prob[i]).abs() < 1e-5);
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let prob = vec![0.5f32; 16 * 16];
        let planes = PlanarF32View::packed(&prob, 1, 16, 16).expect("plane");
        let scores = ClassScores::Probability { planes, channel: 0 };
        let geo = CellGeometry::new(16, 16, 1).expect("geo");
        let mut s = vec![0u8; mask_scratch_len(2, 2)];
        for p in [
            MaskParams {
                t_high: f32::NAN,
                ..MaskParams::default()
            },
            MaskParams {
                t_high: 1.0,
                ..MaskParams::default()
            },
            MaskParams {
                t_low: 0.0,
                ..MaskParams::default()
            },
            MaskParams {
                t_mid: 0.95,
                ..MaskParams::default()
            },
        ] {
            assert!(matches!(
                object_mask::<1>(&scores, &geo, &p, &mut s),
                Err(MaskError::InvalidThresholds { .. })
            ));
        }
        let d = MaskParams::default();
        assert!(matches!(
            object_mask::<1>(&scores, &geo, &d, &mut s[..19]),
            Err(MaskError::ScratchTooSmall {
                len: 19,
                needed: 20
            })
        ));
        let geo2 = CellGeometry::new(32, 16, 1).expect("geo");
        assert!(matches!(
            object_mask::<1>(&scores, &geo2, &d, &mut s),
            Err(MaskError::SizeMismatch { .. })
        ));
        assert!(CellGeometry::new(16, 16, 3).is_err());
        assert!(CellGeometry::new(16, 16, 0).is_err());
        let zero = CellGeometry { cell_px: 0, ..geo };
        assert!(object_mask::<1>(&scores, &zero, &d, &mut s).is_err());
        let bad_class = ClassScores::Probability { planes, channel: 1 };
        assert!(matches!(
            object_mask::<1>(&bad_class, &geo, &d, &mut s),
            Err(MaskError::ClassOutOfRange { .. })
        ));
        let one = ClassScores::Logits {
            logits: planes,
            class: 0,
        };
        assert!(matches!(
            object_mask::<1>(&one, &geo, &d, &mut s),
            Err(MaskError::TooFewLogitChannels { channels: 1 })
        ));
        // NaN scores are below every threshold.
        let nan = vec![f32::NAN; 16 * 16];
        let planes = PlanarF32View::packed(&nan, 1, 16, 16).expect("plane");
        let r = object_mask::<1>(
            &ClassScores::Probability { planes, channel: 0 },
            &geo,
            &d,
            &mut s,
        )
        .expect("runs");
        assert_eq!(r.object, ObjectMask::Absent);
    }
}

//! Sparse sampling (SPEC 7): which crop pixels become 2D-3D correspondences.
//!
//! Candidates are the crop pixels (S x S crop, S = 128 by default) that are contour pixels
//! (contour value != 0) AND on the object. On-object comes either from a mask (value != 0) or
//! from the colour-code net's three symmetry channels: `max_i |s_i| > 0.7`
//! ([`ON_OBJECT_SYMMETRY_THRESHOLD`]; SPEC 5).
//!
//! With a point budget N (a const generic): keep every candidate when there are at most N;
//! else keep the candidates on the densest of the paper's lattices whose kept count is at most N,
//! in the order 1/2, 1/4, 1/8, 1/9 ([`Lattice`], defined on crop coordinates); if even the 1/9
//! lattice keeps more than N, keep exactly N of its candidates, evenly spread in raster order:
//! the i-th kept one (i = 0..N) is the `floor(i * len / N)`-th of the `len` lattice candidates
//! (the same rule as `bench_sobel.py`'s subsample). Raster order = row by row (y), then x; the
//! output is in raster order, and the same input gives the same points on every machine.
//!
//! The output is crop pixel coordinates ([`SamplePixel`]). The crop stage owns the map back to
//! image pixels, the colour-code stage owns the decode to model millimetres; the pipeline then
//! fills a [`Correspondences`] list, which the PnP stage reads as two parallel slices.
//!
//! Length: the stage is about 500 lines; the rest of the file is its tests (kept beside the
//! private lattice code they check).

use core::fmt;

use crate::image::{GrayView, GrayViewMut, PlanarF32View};

/// A pixel is on the object where the largest |symmetry code| of its three channels is above
/// this (the symmetry channels are tanh outputs: 0 on the background, +-1 on the object).
pub const ON_OBJECT_SYMMETRY_THRESHOLD: f32 = 0.7;

/// First symmetry channel of the colour-code net's output (channels 0..3 colour code, 3..6
/// symmetry code; SPEC 5).
pub const CC_SYMMETRY_FIRST_CHANNEL: usize = 3;

/// Crop sizes are limited so that coordinates fit [`SamplePixel`]'s `u16`.
pub const MAX_SAMPLING_SIDE: usize = 1 << 16;

/// Why sampling could not run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum SamplingError {
    /// Contour map and on-object input (or output mask) differ in size.
    SizeMismatch {
        /// Contour map (width, height) in pixels.
        expected: (usize, usize),
        /// Other image's (width, height) in pixels.
        actual: (usize, usize),
    },
    /// Width or height above [`MAX_SAMPLING_SIDE`]: coordinates would not fit u16.
    TooLarge {
        /// (width, height) in pixels.
        size: (usize, usize),
    },
    /// The colour-code output has too few channels for three symmetry planes.
    MissingChannels {
        /// Channels present.
        channels: usize,
        /// Channels needed (first symmetry channel + 3).
        needed: usize,
    },
    /// The symmetry threshold is NaN or infinite.
    InvalidThreshold,
    /// A correspondence list is full.
    Full {
        /// Its capacity N.
        capacity: usize,
    },
    /// A correspondence has a NaN or infinite coordinate.
    NonFinite,
}

impl fmt::Display for SamplingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SizeMismatch { expected, actual } => write!(
                f,
                "on-object input is {}x{}, the contour map is {}x{}",
                actual.0, actual.1, expected.0, expected.1
            ),
            Self::TooLarge { size } => write!(
                f,
                "crop {}x{} is larger than {MAX_SAMPLING_SIDE} px on a side",
                size.0, size.1
            ),
            Self::MissingChannels { channels, needed } => write!(
                f,
                "colour-code output has {channels} channels, the symmetry planes need {needed}"
            ),
            Self::InvalidThreshold => write!(f, "symmetry threshold is not finite"),
            Self::Full { capacity } => write!(f, "correspondence list is full ({capacity})"),
            Self::NonFinite => write!(f, "correspondence coordinate is NaN or infinite"),
        }
    }
}

impl core::error::Error for SamplingError {}

/// The paper's thinning lattices on crop coordinates (x, y >= 0, pixels), plus "keep all".
///
/// | lattice | kept where | density |
/// |---|---|---|
/// | `All` | every pixel | 1 |
/// | `Half` | (x + y) even (checkerboard) | 1/2 |
/// | `Quarter` | x even and y even | 1/4 |
/// | `Eighth` | y even and x mod 4 = 2 ((y / 2) mod 2): every 4th pixel on every other row, shifted by 2 on alternate kept rows | 1/8 |
/// | `Ninth` | x mod 3 = 1 and y mod 3 = 1 (the centre of each 3x3 block) | 1/9 |
///
/// On a 128 x 128 crop `Ninth` keeps 43 x 43 = 1849 pixels (11.3 %, the figure of the paper
/// code's `1_9` mask).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Lattice {
    /// No thinning: every candidate is kept.
    All,
    /// 1/2 checkerboard: (x + y) even.
    Half,
    /// 1/4: x even and y even.
    Quarter,
    /// 1/8 staggered: y even and x mod 4 = 2 ((y / 2) mod 2).
    Eighth,
    /// 1/9: x mod 3 = 1 and y mod 3 = 1.
    Ninth,
}

impl Lattice {
    /// The thinning lattices, densest first (the order in which they are tried).
    pub const THINNING: [Lattice; 4] = [Self::Half, Self::Quarter, Self::Eighth, Self::Ninth];

    /// Whether the lattice keeps crop pixel (x, y).
    #[inline]
    pub const fn keeps(self, x: usize, y: usize) -> bool {
        match self {
            Self::All => true,
            Self::Half => (x + y).is_multiple_of(2),
            Self::Quarter => x.is_multiple_of(2) && y.is_multiple_of(2),
            Self::Eighth => y.is_multiple_of(2) && x % 4 == ((y / 2) % 2) * 2,
            Self::Ninth => x % 3 == 1 && y % 3 == 1,
        }
    }

    /// Nominal fraction of pixels kept, as the denominator d of 1/d (1, 2, 4, 8, 9).
    pub const fn denominator(self) -> u32 {
        match self {
            Self::All => 1,
            Self::Half => 2,
            Self::Quarter => 4,
            Self::Eighth => 8,
            Self::Ninth => 9,
        }
    }
}

/// One sampled crop pixel (integer crop coordinates, px; its centre is (x + 0.5, y + 0.5)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SamplePixel {
    /// Column in the crop, 0..width.
    pub x: u16,
    /// Row in the crop, 0..height.
    pub y: u16,
}

impl SamplePixel {
    /// The pixel centre in crop pixels, (x + 0.5, y + 0.5) (SPEC conventions).
    pub fn centre(self) -> [f64; 2] {
        [f64::from(self.x) + 0.5, f64::from(self.y) + 0.5]
    }
}

/// The result of sampling: at most N crop pixels in raster order, and how they were chosen.
#[derive(Debug, Clone, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SparseSamples<const N: usize> {
    pixels: heapless::Vec<SamplePixel, N>,
    lattice: Lattice,
    candidates: usize,
    on_lattice: usize,
}

impl<const N: usize> SparseSamples<N> {
    /// The sampled pixels, in raster order (y, then x), at most N.
    pub fn pixels(&self) -> &[SamplePixel] {
        &self.pixels
    }
    /// Number of sampled pixels (<= N).
    pub fn len(&self) -> usize {
        self.pixels.len()
    }
    /// True when no pixel was sampled (no candidate, or N = 0).
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }
    /// The lattice that was used ([`Lattice::All`] when every candidate fit the budget).
    pub fn lattice(&self) -> Lattice {
        self.lattice
    }
    /// Candidates (contour AND on-object) before any thinning.
    pub fn candidate_count(&self) -> usize {
        self.candidates
    }
    /// Candidates kept by the lattice, before the even thinning.
    pub fn lattice_count(&self) -> usize {
        self.on_lattice
    }
    /// True when the even raster thinning ran (even the 1/9 lattice kept more than N).
    pub fn thinned(&self) -> bool {
        self.on_lattice > self.pixels.len()
    }
}

/// Parameters of the on-object decision from the colour-code net's symmetry channels.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct OnObjectParams {
    /// On-object where max_i |s_i| > threshold (dimensionless, finite; default 0.7).
    pub threshold: f32,
    /// Plane index of the first of the three symmetry channels (default 3: the net's output).
    pub first_channel: usize,
}

impl Default for OnObjectParams {
    fn default() -> Self {
        Self {
            threshold: ON_OBJECT_SYMMETRY_THRESHOLD,
            first_channel: CC_SYMMETRY_FIRST_CHANNEL,
        }
    }
}

/// On-object test of one pixel's symmetry codes: max_i |s_i| > threshold. A NaN channel never
/// counts (comparisons with NaN are false).
#[inline]
pub fn is_on_object(s: [f32; 3], threshold: f32) -> bool {
    s.iter().any(|&v| libm::fabsf(v) > threshold)
}

/// The three symmetry planes of `cc`, checked against the contour size and the parameters.
fn symmetry_planes(
    cc: &PlanarF32View<'_>,
    size: (usize, usize),
    params: &OnObjectParams,
) -> Result<(), SamplingError> {
    if !params.threshold.is_finite() {
        return Err(SamplingError::InvalidThreshold);
    }
    let needed = params.first_channel.saturating_add(3);
    if cc.channels() < needed {
        return Err(SamplingError::MissingChannels {
            channels: cc.channels(),
            needed,
        });
    }
    if cc.size() != size {
        return Err(SamplingError::SizeMismatch {
            expected: size,
            actual: cc.size(),
        });
    }
    Ok(())
}

/// Writes the on-object mask (1 on, 0 off) of a colour-code output into `out` (same size as
/// `cc`) and returns the number of on-object pixels.
pub fn on_object_mask(
    cc: &PlanarF32View<'_>,
    params: &OnObjectParams,
    out: &mut GrayViewMut<'_>,
) -> Result<usize, SamplingError> {
    symmetry_planes(cc, out.size(), params)?;
    let c0 = params.first_channel;
    let mut count = 0;
    for y in 0..out.height() {
        let (s0, s1, s2) = (
            cc.plane_row(c0, y),
            cc.plane_row(c0 + 1, y),
            cc.plane_row(c0 + 2, y),
        );
        for (((o, &a), &b), &c) in out.row_mut(y).iter_mut().zip(s0).zip(s1).zip(s2) {
            let on = is_on_object([a, b, c], params.threshold);
            *o = u8::from(on);
            count += usize::from(on);
        }
    }
    Ok(count)
}

/// Contour map size, checked against the coordinate range.
fn checked_size(contour: &GrayView<'_>) -> Result<(usize, usize), SamplingError> {
    let size = contour.size();
    if size.0 > MAX_SAMPLING_SIDE || size.1 > MAX_SAMPLING_SIDE {
        return Err(SamplingError::TooLarge { size });
    }
    Ok(size)
}

/// Calls `f(x, y)` for every candidate (`is_candidate(x, y)`) of a `width x height` crop, in
/// raster order.
fn for_each_candidate(
    (width, height): (usize, usize),
    is_candidate: &impl Fn(usize, usize) -> bool,
    mut f: impl FnMut(usize, usize),
) {
    for y in 0..height {
        for x in 0..width {
            if is_candidate(x, y) {
                f(x, y);
            }
        }
    }
}

/// The sampler proper, over a candidate test `on(x, y)` on a `size` crop. The caller
/// has checked that the crop is at most [`MAX_SAMPLING_SIDE`] on a side.
fn sample_with<const N: usize>(
    size: (usize, usize),
    on: impl Fn(usize, usize) -> bool,
) -> SparseSamples<N> {
    // Pass 1: count the candidates, in total and on each thinning lattice.
    let mut total = 0usize;
    let mut per_lattice = [0usize; 4];
    for_each_candidate(size, &on, |x, y| {
        total += 1;
        for (n, l) in per_lattice.iter_mut().zip(Lattice::THINNING) {
            *n += usize::from(l.keeps(x, y));
        }
    });
    let (lattice, on_lattice) = if total <= N {
        (Lattice::All, total)
    } else {
        Lattice::THINNING
            .into_iter()
            .zip(per_lattice)
            .find(|&(_, n)| n <= N)
            .unwrap_or((Lattice::Ninth, per_lattice[3]))
    };
    // Pass 2: collect. When the lattice still keeps more than N, keep the j-th lattice
    // candidate for j = floor(i * len / N), i = 0..N (distinct because len > N). u128 keeps
    // i * len exact for any N and crop size.
    let (len, n) = (on_lattice as u128, N as u128);
    let thin = on_lattice > N && N > 0;
    let target = |i: u128| -> u128 { if thin { i * len / n } else { i } };
    let mut pixels = heapless::Vec::new();
    let (mut i, mut j) = (0u128, 0u128);
    let mut next = target(0);
    for_each_candidate(size, &on, |x, y| {
        if i >= n || !lattice.keeps(x, y) {
            return;
        }
        if j == next {
            // x, y < 2^16 (checked by the callers), so both fit u16; i < N, so the list has room.
            let p = SamplePixel {
                x: x as u16,
                y: y as u16,
            };
            if pixels.push(p).is_ok() {
                i += 1;
                next = target(i);
            }
        }
        j += 1;
    });
    SparseSamples {
        pixels,
        lattice,
        candidates: total,
        on_lattice,
    }
}

/// Samples up to N candidates: contour pixels (`contour != 0`) where `on_object != 0` (same
/// size, crop pixels). No candidate gives an empty result, not an error.
pub fn sample_sparse<const N: usize>(
    contour: &GrayView<'_>,
    on_object: &GrayView<'_>,
) -> Result<SparseSamples<N>, SamplingError> {
    let size = checked_size(contour)?;
    if on_object.size() != size {
        return Err(SamplingError::SizeMismatch {
            expected: size,
            actual: on_object.size(),
        });
    }
    Ok(sample_with::<N>(size, |x, y| {
        contour.get(x, y).is_some_and(|c| c != 0) && on_object.get(x, y).is_some_and(|v| v != 0)
    }))
}

/// Samples up to N candidates: contour pixels where the colour-code output `cc` (same size,
/// planar, symmetry channels from `params.first_channel`) says on-object (max_i |s_i| >
/// `params.threshold`). Same result as [`on_object_mask`] followed by [`sample_sparse`],
/// without the mask buffer.
pub fn sample_sparse_symmetry<const N: usize>(
    contour: &GrayView<'_>,
    cc: &PlanarF32View<'_>,
    params: &OnObjectParams,
) -> Result<SparseSamples<N>, SamplingError> {
    let size = checked_size(contour)?;
    symmetry_planes(cc, size, params)?;
    let c0 = params.first_channel;
    Ok(sample_with::<N>(size, |x, y| {
        contour.get(x, y).is_some_and(|c| c != 0) && {
            let s = [0, 1, 2].map(|k| cc.get(c0 + k, x, y).unwrap_or(0.0));
            is_on_object(s, params.threshold)
        }
    }))
}

/// Samples up to N candidates of a `size` crop where `is_candidate(x, y)` holds, with the same
/// thinning rule as [`sample_sparse`] (a point selection beyond SPEC 7, e.g. every on-object
/// pixel instead of the contour pixels only). Errors: [`SamplingError::TooLarge`].
pub fn sample_sparse_where<const N: usize>(
    size: (usize, usize),
    is_candidate: impl Fn(usize, usize) -> bool,
) -> Result<SparseSamples<N>, SamplingError> {
    if size.0 > MAX_SAMPLING_SIDE || size.1 > MAX_SAMPLING_SIDE {
        return Err(SamplingError::TooLarge { size });
    }
    Ok(sample_with::<N>(size, is_candidate))
}

/// One 2D-3D correspondence: an image pixel position and the model point seen there.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Correspondence {
    /// Position in the full camera image, px (pixel centres at integer + 0.5).
    pub image_px: [f64; 2],
    /// Model-frame point, mm.
    pub model_mm: [f64; 3],
}

/// A fixed-capacity list of at most N correspondences, kept as two parallel lists so that the
/// PnP stage can read `image_points()` and `model_points()` as slices (index i of each belongs
/// together).
#[derive(Debug, Clone, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Correspondences<const N: usize> {
    image: heapless::Vec<[f64; 2], N>,
    model: heapless::Vec<[f64; 3], N>,
}

impl<const N: usize> Correspondences<N> {
    /// An empty list.
    pub const fn new() -> Self {
        Self {
            image: heapless::Vec::new(),
            model: heapless::Vec::new(),
        }
    }
    /// Appends one correspondence. Errors: [`SamplingError::Full`] at N entries,
    /// [`SamplingError::NonFinite`] for a NaN or infinite coordinate (nothing is added).
    pub fn push(&mut self, c: Correspondence) -> Result<(), SamplingError> {
        let finite = c.image_px.iter().chain(&c.model_mm).all(|v| v.is_finite());
        if !finite {
            return Err(SamplingError::NonFinite);
        }
        if self.image.is_full() {
            return Err(SamplingError::Full { capacity: N });
        }
        // Both lists have the same length, so neither push can fail after the check above.
        let full = SamplingError::Full { capacity: N };
        self.image.push(c.image_px).map_err(|_| full)?;
        self.model.push(c.model_mm).map_err(|_| full)?;
        Ok(())
    }
    /// Image positions (px), in insertion order.
    pub fn image_points(&self) -> &[[f64; 2]] {
        &self.image
    }
    /// Model points (mm), in insertion order, index-aligned with [`Self::image_points`].
    pub fn model_points(&self) -> &[[f64; 3]] {
        &self.model
    }
    /// Correspondence `i`, or `None` past the end.
    pub fn get(&self, i: usize) -> Option<Correspondence> {
        Some(Correspondence {
            image_px: *self.image.get(i)?,
            model_mm: *self.model.get(i)?,
        })
    }
    /// All correspondences, in insertion order.
    pub fn iter(&self) -> impl Iterator<Item = Correspondence> + '_ {
        self.image
            .iter()
            .zip(self.model.iter())
            .map(|(&image_px, &model_mm)| Correspondence { image_px, model_mm })
    }
    /// Number of correspondences (<= N).
    pub fn len(&self) -> usize {
        self.image.len()
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.image.is_empty()
    }
    /// The capacity N.
    pub const fn capacity(&self) -> usize {
        N
    }
    /// Removes every correspondence (to reuse the list for the next object or frame).
    pub fn clear(&mut self) {
        self.image.clear();
        self.model.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sha2::{Digest, Sha256};
    use std::format;
    use std::string::String;
    use std::vec;
    use std::vec::Vec;

    const S: usize = 128;

    /// The sampler written the obvious way: collect, filter, pick by index.
    fn slow_sample(cands: &[(usize, usize)], n: usize) -> (Lattice, Vec<(usize, usize)>) {
        if cands.len() <= n {
            return (Lattice::All, cands.to_vec());
        }
        for l in Lattice::THINNING {
            let kept: Vec<_> = cands
                .iter()
                .copied()
                .filter(|&(x, y)| l.keeps(x, y))
                .collect();
            if kept.len() <= n {
                return (l, kept);
            }
            if l == Lattice::Ninth {
                let picked = (0..n).map(|i| kept[i * kept.len() / n]).collect();
                return (l, picked);
            }
        }
        unreachable!("Ninth is last")
    }

    fn candidates_of(contour: &[u8], mask: &[u8], w: usize) -> Vec<(usize, usize)> {
        (0..contour.len())
            .filter(|&i| contour[i] != 0 && mask[i] != 0)
            .map(|i| (i % w, i / w))
            .collect()
    }

    fn coords(s: &[SamplePixel]) -> Vec<(usize, usize)> {
        s.iter()
            .map(|p| (usize::from(p.x), usize::from(p.y)))
            .collect()
    }

    fn run<const N: usize>(contour: &[u8], mask: &[u8], w: usize, h: usize) -> SparseSamples<N> {
        let c = GrayView::packed(contour, w, h).expect("contour view");
        let m = GrayView::packed(mask, w, h).expect("mask view");
        let out = sample_sparse::<N>(&c, &m).expect("same size");
        let (lattice, want) = slow_sample(&candidates_of(contour, mask, w), N);
        assert_eq!(out.lattice(), lattice, "N = {N}");
        assert_eq!(coords(out.pixels()), want, "N = {N}");
        assert!(out.len() <= N);
        out
    }

    fn pattern(l: Lattice, w: usize, h: usize) -> String {
        let mut s = String::new();
        for y in 0..h {
            for x in 0..w {
                s.push(if l.keeps(x, y) { '#' } else { '.' });
            }
            s.push('\n');
        }
        s
    }

    #[test]
    fn lattice_patterns_are_exact() {
        assert_eq!(pattern(Lattice::Half, 6, 3), "#.#.#.\n.#.#.#\n#.#.#.\n");
        assert_eq!(pattern(Lattice::Quarter, 6, 3), "#.#.#.\n......\n#.#.#.\n");
        assert_eq!(
            pattern(Lattice::Eighth, 8, 6),
            "#...#...\n........\n..#...#.\n........\n#...#...\n........\n"
        );
        assert_eq!(
            pattern(Lattice::Ninth, 7, 4),
            ".......\n.#..#..\n.......\n.......\n"
        );
        assert_eq!(pattern(Lattice::All, 2, 1), "##\n");
    }

    #[test]
    fn lattice_densities_on_the_default_crop() {
        let count = |l: Lattice| (0..S * S).filter(|&i| l.keeps(i % S, i / S)).count();
        assert_eq!(count(Lattice::All), 16384);
        assert_eq!(count(Lattice::Half), 8192);
        assert_eq!(count(Lattice::Quarter), 4096);
        assert_eq!(count(Lattice::Eighth), 2048);
        // 43 x 43: the 11.3 % of the paper code's 1_9 mask.
        assert_eq!(count(Lattice::Ninth), 1849);
        for l in Lattice::THINNING {
            let d = l.denominator() as usize;
            // Over any 36 x 36 block (a multiple of 4 and 3) the density is exactly 1/d.
            let n = (0..36 * 36).filter(|&i| l.keeps(i % 36, i / 36)).count();
            assert_eq!(n * d, 36 * 36, "{l:?}");
        }
    }

    #[test]
    fn budget_selects_the_densest_lattice_that_fits() {
        let full = vec![1u8; S * S];
        let on = vec![1u8; S * S];
        let r = run::<16384>(&full, &on, S, S);
        assert_eq!(
            (r.lattice(), r.len(), r.thinned()),
            (Lattice::All, 16384, false)
        );
        let r = run::<16383>(&full, &on, S, S);
        assert_eq!((r.lattice(), r.len()), (Lattice::Half, 8192));
        let r = run::<8192>(&full, &on, S, S);
        assert_eq!((r.lattice(), r.len()), (Lattice::Half, 8192));
        let r = run::<8191>(&full, &on, S, S);
        assert_eq!((r.lattice(), r.len()), (Lattice::Quarter, 4096));
        let r = run::<4096>(&full, &on, S, S);
        assert_eq!((r.lattice(), r.len()), (Lattice::Quarter, 4096));
        let r = run::<4095>(&full, &on, S, S);
        assert_eq!((r.lattice(), r.len()), (Lattice::Eighth, 2048));
        let r = run::<2048>(&full, &on, S, S);
        assert_eq!((r.lattice(), r.len()), (Lattice::Eighth, 2048));
        let r = run::<2047>(&full, &on, S, S);
        assert_eq!(
            (r.lattice(), r.len(), r.thinned()),
            (Lattice::Ninth, 1849, false)
        );
        let r = run::<1849>(&full, &on, S, S);
        assert_eq!(
            (r.lattice(), r.len(), r.thinned()),
            (Lattice::Ninth, 1849, false)
        );
        // Below the 1/9 count: even thinning to exactly N.
        let r = run::<1848>(&full, &on, S, S);
        assert_eq!(
            (r.lattice(), r.len(), r.thinned()),
            (Lattice::Ninth, 1848, true)
        );
        assert_eq!(r.lattice_count(), 1849);
        assert_eq!(r.candidate_count(), 16384);
        let r = run::<1000>(&full, &on, S, S);
        assert_eq!((r.len(), r.thinned()), (1000, true));
        let r = run::<1>(&full, &on, S, S);
        assert_eq!(r.pixels(), &[SamplePixel { x: 1, y: 1 }]);
        let r = run::<0>(&full, &on, S, S);
        assert!(r.is_empty());
    }

    #[test]
    fn thinning_is_even_and_exact() {
        // 1/9 lattice candidates of a full 128 x 128 crop: 1849 = 43 rows of 43 in raster order.
        let full = vec![1u8; S * S];
        let r = run::<100>(&full, &full, S, S);
        let c = coords(r.pixels());
        assert_eq!(c.len(), 100);
        // i-th kept = (i * 1849 / 100)-th lattice point = (1 + 3 (k % 43), 1 + 3 (k / 43)).
        for (i, &(x, y)) in c.iter().enumerate() {
            let k = i * 1849 / 100;
            assert_eq!((x, y), (1 + 3 * (k % 43), 1 + 3 * (k / 43)));
        }
        // Strictly increasing in raster order, gaps of 18 or 19 lattice points.
        assert!(c.windows(2).all(|p| (p[0].1, p[0].0) < (p[1].1, p[1].0)));
    }

    #[test]
    fn empty_candidates_give_an_empty_result() {
        let contour = vec![0u8; 16 * 8];
        let on = vec![1u8; 16 * 8];
        let r = run::<10>(&contour, &on, 16, 8);
        assert!(r.is_empty());
        assert_eq!((r.lattice(), r.candidate_count()), (Lattice::All, 0));
        // Contour everywhere, object nowhere: still empty.
        let r = run::<10>(&on, &contour, 16, 8);
        assert!(r.is_empty());
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let a = [1u8; 12];
        let c = GrayView::packed(&a, 4, 3).expect("4x3");
        let m = GrayView::packed(&a, 3, 4).expect("3x4");
        assert_eq!(
            sample_sparse::<8>(&c, &m),
            Err(SamplingError::SizeMismatch {
                expected: (4, 3),
                actual: (3, 4)
            })
        );
        let cc = [0.9f32; 6 * 12];
        let p5 = PlanarF32View::packed(&cc[..60], 5, 4, 3).expect("5 planes");
        let p = OnObjectParams::default();
        assert_eq!(
            sample_sparse_symmetry::<8>(&c, &p5, &p),
            Err(SamplingError::MissingChannels {
                channels: 5,
                needed: 6
            })
        );
        let p6 = PlanarF32View::packed(&cc, 6, 4, 3).expect("6 planes");
        let nan = OnObjectParams {
            threshold: f32::NAN,
            ..p
        };
        assert_eq!(
            sample_sparse_symmetry::<8>(&c, &p6, &nan),
            Err(SamplingError::InvalidThreshold)
        );
        let p6t = PlanarF32View::packed(&cc, 6, 3, 4).expect("6 planes 3x4");
        assert_eq!(
            sample_sparse_symmetry::<8>(&c, &p6t, &p),
            Err(SamplingError::SizeMismatch {
                expected: (4, 3),
                actual: (3, 4)
            })
        );
        let mut mbuf = [0u8; 12];
        let mut mout = GrayViewMut::packed(&mut mbuf, 3, 4).expect("3x4");
        assert!(matches!(
            on_object_mask(&p6, &p, &mut mout),
            Err(SamplingError::SizeMismatch { .. })
        ));
        let wide = vec![1u8; MAX_SAMPLING_SIDE + 1];
        let cw = GrayView::packed(&wide, MAX_SAMPLING_SIDE + 1, 1).expect("wide");
        assert_eq!(
            sample_sparse::<8>(&cw, &cw),
            Err(SamplingError::TooLarge {
                size: (MAX_SAMPLING_SIDE + 1, 1)
            })
        );
        // The largest allowed side still samples, and its last coordinate fits u16.
        let edge = vec![1u8; MAX_SAMPLING_SIDE];
        let ce = GrayView::packed(&edge, MAX_SAMPLING_SIDE, 1).expect("edge");
        let r = sample_sparse::<65536>(&ce, &ce).expect("fits");
        assert_eq!(r.pixels().last(), Some(&SamplePixel { x: 65535, y: 0 }));
    }

    /// A fixed synthetic crop: a ring and a diagonal as contours, noise specks, an off-centre
    /// disc as the object (as symmetry codes, +-0.9 inside and 0.2 outside).
    fn synthetic_crop() -> (Vec<u8>, Vec<f32>) {
        let mut contour = vec![0u8; S * S];
        let mut cc = vec![0f32; 6 * S * S];
        let mut seed = 12345u32;
        for y in 0..S {
            for x in 0..S {
                let (dx, dy) = (x as i64 - 64, y as i64 - 60);
                let r2 = dx * dx + dy * dy;
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                let speck = (seed >> 24) < 8;
                let ring = (30 * 30..=33 * 33).contains(&r2);
                let diag = x.abs_diff(y + 10) <= 1;
                contour[y * S + x] = u8::from(ring || diag || speck) * 255;
                let (ox, oy) = (x as i64 - 70, y as i64 - 66);
                let inside = ox * ox + oy * oy < 45 * 45;
                let i = y * S + x;
                cc[i] = 0.5; // colour code planes are ignored by the on-object test
                cc[3 * S * S + i] = if inside && x % 2 == 0 { -0.9 } else { 0.2 };
                cc[4 * S * S + i] = if inside && x % 2 == 1 { 0.95 } else { -0.2 };
                cc[5 * S * S + i] = 0.0;
            }
        }
        (contour, cc)
    }

    fn sha_coords(p: &[SamplePixel]) -> String {
        let bytes: Vec<u8> = p
            .iter()
            .flat_map(|p| p.x.to_le_bytes().into_iter().chain(p.y.to_le_bytes()))
            .collect();
        Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }

    fn golden<const N: usize>(contour: &[u8], cc: &[f32]) -> (SparseSamples<N>, String) {
        let c = GrayView::packed(contour, S, S).expect("crop");
        let planes = PlanarF32View::packed(cc, 6, S, S).expect("cc output");
        let p = OnObjectParams::default();
        let direct = sample_sparse_symmetry::<N>(&c, &planes, &p).expect("valid");
        // Same as mask + sampler, and as the slow version.
        let mut mask = vec![9u8; S * S];
        let mut mv = GrayViewMut::packed(&mut mask, S, S).expect("mask");
        let on = on_object_mask(&planes, &p, &mut mv).expect("valid");
        assert_eq!(on, mask.iter().filter(|&&v| v == 1).count());
        assert!(mask.iter().all(|&v| v <= 1));
        let via_mask = run::<N>(contour, &mask, S, S);
        assert_eq!(direct, via_mask);
        // Determinism: a second run gives the same bits.
        assert_eq!(
            direct,
            sample_sparse_symmetry::<N>(&c, &planes, &p).expect("valid")
        );
        let h = sha_coords(direct.pixels());
        (direct, h)
    }

    #[test]
    fn golden_samples_of_a_synthetic_crop() {
        let (contour, cc) = synthetic_crop();
        let (all, h_all) = golden::<1000>(&contour, &cc);
        let (half, h_half) = golden::<300>(&contour, &cc);
        let (eighth, h_eighth) = golden::<150>(&contour, &cc);
        let (thin, h_thin) = golden::<50>(&contour, &cc);
        assert_eq!(all.candidate_count(), 953);
        assert_eq!((all.lattice(), all.len()), (Lattice::All, 953));
        assert_eq!(
            h_all,
            "d0b5e54b03a0e93677e579a02ce0b00f7caa2d77e4f1ce89dd49d11e6cf93bd3"
        );
        assert_eq!((half.lattice(), half.len()), (Lattice::Quarter, 242));
        assert_eq!(
            h_half,
            "ec7e51a5f8fbb79cb93f5d143186b6cbf54e9a91e7609368d082bf02c117c069"
        );
        assert_eq!(
            h_eighth,
            "f1e9a8ceec263e96bc056ce95844f758c697541eebbb4513a4094f5f8c665c01"
        );
        assert_eq!(
            (thin.lattice(), thin.len(), thin.thinned()),
            (Lattice::Ninth, 50, true)
        );
        assert_eq!(thin.lattice_count(), 105);
        assert_eq!((eighth.lattice(), eighth.len()), (Lattice::Eighth, 110));
        assert_eq!(
            h_thin,
            "a958c0d93b32659a6e526f7a228703873bce0733129c34a09c699b5bd0acf77e"
        );
    }

    #[test]
    fn on_object_rule() {
        let t = ON_OBJECT_SYMMETRY_THRESHOLD;
        assert!(is_on_object([0.0, -0.71, 0.0], t));
        assert!(is_on_object([0.71, 0.0, 0.0], t));
        assert!(!is_on_object([0.7, -0.7, 0.7], t), "strictly greater");
        assert!(!is_on_object([f32::NAN, 0.0, 0.1], t));
        assert!(is_on_object([f32::NAN, 1.0, 0.1], t));
    }

    #[test]
    fn correspondences_keep_pairs_aligned() {
        let mut c = Correspondences::<2>::new();
        assert!(c.is_empty());
        let a = Correspondence {
            image_px: [10.5, 20.5],
            model_mm: [1.0, -2.0, 3.0],
        };
        let b = Correspondence {
            image_px: [11.5, 21.5],
            model_mm: [4.0, 5.0, -6.0],
        };
        c.push(a).expect("room");
        let bad = Correspondence {
            image_px: [f64::NAN, 0.0],
            ..b
        };
        assert_eq!(c.push(bad), Err(SamplingError::NonFinite));
        assert_eq!(c.len(), 1, "a rejected push adds nothing");
        c.push(b).expect("room");
        assert_eq!(c.push(a), Err(SamplingError::Full { capacity: 2 }));
        assert_eq!(c.image_points(), &[a.image_px, b.image_px]);
        assert_eq!(c.model_points(), &[a.model_mm, b.model_mm]);
        assert_eq!(c.get(1), Some(b));
        assert_eq!(c.get(2), None);
        assert_eq!(c.iter().collect::<Vec<_>>(), [a, b]);
        assert_eq!(c.capacity(), 2);
        c.clear();
        assert!(c.is_empty() && c.model_points().is_empty());
        assert_eq!(SamplePixel { x: 3, y: 4 }.centre(), [3.5, 4.5]);
    }
}

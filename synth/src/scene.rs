//! One synthetic image: pose sampling, backgrounds, rasterisation, shading, cut-and-paste
//! occluders, camera effects, and the per-instance ground truth (masks, coord image, BOP info,
//! contour map).
//!
//! Everything random comes from one [`Rng`] seeded per image, drawn in a fixed order, so an image
//! depends only on its seed (not on the thread that renders it).

use crate::bop::{GtInfo, calc_2d_bbox};
use crate::boximage::BoxImage;
use crate::mesh::Mesh;
use crate::raster::{Camera, NO_ITEM, Pose, RenderItem, pixel_rays, rasterize};
use crate::rng::Rng;
use crate::table::{ShadowMap, TableAssets, TableParams};

/// Why an image could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// No ground-truth object to place.
    #[error("no objects to render")]
    NoObjects,
    /// More items than the renderer's item index holds.
    #[error("too many objects in one image ({0})")]
    TooManyItems(usize),
    /// The contour stage of the core refused the image.
    #[error("contour map failed: {0}")]
    Contour(String),
}

/// A ground-truth object: a BOP model with its id and the box its coord image spans.
#[derive(Clone, Debug)]
pub struct SceneObject {
    /// BOP object id.
    pub obj_id: u32,
    /// The mesh (model frame, mm).
    pub mesh: Mesh,
    /// models_info min_x, min_y, min_z (mm).
    pub box_min: [f64; 3],
    /// models_info size_x, size_y, size_z (mm, > 0).
    pub box_size: [f64; 3],
    /// Bounding-sphere radius about the model origin (mm), for placement.
    pub radius: f64,
}

/// A distractor: an extra mesh without ground truth.
#[derive(Clone, Debug)]
pub struct Distractor {
    /// Name (folder name).
    pub name: String,
    /// The mesh, already in mm.
    pub mesh: Mesh,
    /// Bounding-sphere radius (mm).
    pub radius: f64,
}

/// An RGB photo used for backgrounds and occluder textures.
#[derive(Clone, Debug)]
pub struct Photo {
    /// Width, px (> 1).
    pub width: usize,
    /// Height, px (> 1).
    pub height: usize,
    /// Interleaved RGB, row-major.
    pub data: Vec<u8>,
}

/// What a scene draws from.
#[derive(Clone, Debug)]
pub struct SceneAssets {
    /// Ground-truth objects (e.g. the 8 LM-O models).
    pub objects: Vec<SceneObject>,
    /// Distractor meshes (may be empty).
    pub distractors: Vec<Distractor>,
    /// Background photos (may be empty: procedural backgrounds only).
    pub photos: Vec<Photo>,
    /// Tables and primitives of the table layout (may be empty when it is not used).
    pub table: TableAssets,
}

/// How the objects of an image are arranged.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum SceneLayout {
    /// Objects float anywhere in view in any orientation, in front of a background photo or
    /// pattern, under one light.
    #[default]
    Free,
    /// Objects rest on a textured table among clutter, seen from above, several lights and
    /// shadows (`table` module).
    Table(TableParams),
}

/// Knobs of the image generator (defaults follow LM-O test statistics and the paper's
/// augmentations).
#[derive(Clone, Debug, PartialEq)]
pub struct SceneParams {
    /// Object distance range from the camera centre, mm.
    pub distance_mm: (f64, f64),
    /// Probability that a view comes from below the horizon (elevation in
    /// [`SceneParams::negative_elevation_deg`, 0)).
    pub p_negative_elevation: f64,
    /// Lowest elevation, degrees (negative).
    pub negative_elevation_deg: f64,
    /// Object centres project into [-m W, (1 + m) W] x [-m H, (1 + m) H]: partly outside allowed.
    pub outside_margin: f64,
    /// Probability of placing the objects in a cluster (more mutual occlusion, as in LM-O).
    pub p_cluster: f64,
    /// Per-axis spread of a cluster, mm.
    pub cluster_sigma_mm: f64,
    /// Probability that each ground-truth object appears in an image (at least one always does).
    pub p_object: f64,
    /// Largest number of distractors per image (uniform in 0..=max).
    pub max_distractors: usize,
    /// Probability of cut-and-paste occluders in an image.
    pub p_occluder: f64,
    /// Largest number of occluder patches in an image.
    pub max_occluders: usize,
    /// Probability of a photo background (else procedural) when photos exist.
    pub p_photo_background: f64,
    /// Probability of a Gaussian blur; sigma range (px).
    pub p_blur: f64,
    /// Blur sigma range, px.
    pub blur_sigma: (f32, f32),
    /// Probability of pixel noise.
    pub p_noise: f64,
    /// Noise standard deviation range (grey levels).
    pub noise_sigma: (f32, f32),
    /// Probability of JPEG artefacts.
    pub p_jpeg: f64,
    /// JPEG quality range (1..=100).
    pub jpeg_quality: (u8, u8),
    /// Contour threshold T (SPEC 1).
    pub contour_threshold: u32,
    /// Object arrangement and lighting.
    pub layout: SceneLayout,
}

impl Default for SceneParams {
    fn default() -> Self {
        Self {
            distance_mm: (400.0, 1500.0),
            p_negative_elevation: 0.1,
            negative_elevation_deg: -15.0,
            outside_margin: 0.1,
            p_cluster: 0.5,
            cluster_sigma_mm: 180.0,
            p_object: 0.85,
            max_distractors: 3,
            p_occluder: 0.5,
            max_occluders: 2,
            p_photo_background: 0.6,
            p_blur: 0.4,
            blur_sigma: (0.4, 1.2),
            p_noise: 0.8,
            noise_sigma: (1.0, 7.0),
            p_jpeg: 0.5,
            jpeg_quality: (35, 95),
            contour_threshold: sccn_core::contour::DEFAULT_CONTOUR_THRESHOLD,
            layout: SceneLayout::Free,
        }
    }
}

/// Ground truth of one object instance.
#[derive(Clone, Debug)]
pub struct InstanceGt {
    /// BOP object id.
    pub obj_id: u32,
    /// Model-to-camera pose.
    pub pose: Pose,
    /// Full silhouette, 0/255, width x height (stored over the silhouette's box).
    pub mask: BoxImage<u8>,
    /// Visible part, 0/255 (same box as `mask`).
    pub mask_visib: BoxImage<u8>,
    /// Coord image, 3 x u16 per pixel (INTERFACES.md), 0 outside mask_visib (same box).
    pub coord: BoxImage<[u16; 3]>,
    /// BOP `scene_gt_info` entry.
    pub info: GtInfo,
}

/// One rendered image with its ground truth.
#[derive(Clone, Debug)]
pub struct RenderedImage {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// Final RGB (after all camera effects), interleaved.
    pub rgb: Vec<u8>,
    /// Contour map of `rgb`, 0/255.
    pub contour: Vec<u8>,
    /// Ground-truth instances, sorted by object id.
    pub instances: Vec<InstanceGt>,
}

// ---------------------------------------------------------------------------------------------
// Small vector helpers (f64 for poses, f32 per pixel).

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm(a: [f64; 3]) -> f64 {
    libm::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
}

fn normalized(a: [f64; 3]) -> [f64; 3] {
    let n = norm(a);
    [a[0] / n, a[1] / n, a[2] / n]
}

/// The rotation of a camera looking at the model origin from azimuth `az`, elevation `el`
/// (radians, model frame, Z up), turned by `inplane` about its optical axis.
pub fn view_rotation(az: f64, el: f64, inplane: f64) -> [[f64; 3]; 3] {
    let d = [
        libm::cos(el) * libm::cos(az),
        libm::cos(el) * libm::sin(az),
        libm::sin(el),
    ];
    let z = [-d[0], -d[1], -d[2]];
    let mut x = cross(z, [0.0, 0.0, 1.0]);
    if norm(x) < 1e-6 {
        x = cross(z, [0.0, 1.0, 0.0]);
    }
    let x = normalized(x);
    let y = cross(z, x);
    let (c, s) = (libm::cos(inplane), libm::sin(inplane));
    let r0 = [x, y, z];
    let mut r = [[0.0; 3]; 3];
    for j in 0..3 {
        r[0][j] = c * r0[0][j] - s * r0[1][j];
        r[1][j] = s * r0[0][j] + c * r0[1][j];
        r[2][j] = r0[2][j];
    }
    r
}

/// Samples a view like the LM/LM-O test data: azimuth uniform, elevation mostly in the upper
/// hemisphere (uniform on the sphere), sometimes slightly below, any in-plane rotation.
pub fn sample_rotation(rng: &mut Rng, params: &SceneParams) -> [[f64; 3]; 3] {
    let az = rng.range(0.0, core::f64::consts::TAU);
    let el = if rng.chance(params.p_negative_elevation) {
        rng.range(params.negative_elevation_deg.to_radians(), 0.0)
    } else {
        libm::asin(rng.range(0.0, libm::sin(89f64.to_radians())))
    };
    let inplane = rng.range(-core::f64::consts::PI, core::f64::consts::PI);
    view_rotation(az, el, inplane)
}

/// A translation whose centre projects to pixel (u, v) at distance `dist` (mm).
fn translation_through(camera: &Camera, u: f64, v: f64, dist: f64) -> [f64; 3] {
    let ray = normalized([
        (u - camera.intrinsics.cx) / camera.intrinsics.fx,
        (v - camera.intrinsics.cy) / camera.intrinsics.fy,
        1.0,
    ]);
    [ray[0] * dist, ray[1] * dist, ray[2] * dist]
}

struct Placer<'a> {
    camera: &'a Camera,
    params: &'a SceneParams,
    placed: Vec<([f64; 3], f64)>,
    cluster: Option<[f64; 3]>,
}

impl Placer<'_> {
    fn in_range(&self, t: [f64; 3]) -> bool {
        let d = norm(t);
        if t[2] <= 0.0 || d < self.params.distance_mm.0 || d > self.params.distance_mm.1 {
            return false;
        }
        let [u, v] = self.camera.project(t);
        let m = self.params.outside_margin;
        let (w, h) = (self.camera.width as f64, self.camera.height as f64);
        u >= -m * w && u <= (1.0 + m) * w && v >= -m * h && v <= (1.0 + m) * h
    }

    fn free(&self, t: [f64; 3], r: f64) -> bool {
        self.placed.iter().all(|(c, rc)| {
            let d = [t[0] - c[0], t[1] - c[1], t[2] - c[2]];
            norm(d) >= r + rc
        })
    }

    /// A translation for a sphere of radius r (mm) that overlaps no placed sphere, or None.
    fn place(&mut self, rng: &mut Rng, r: f64) -> Option<[f64; 3]> {
        let (w, h) = (self.camera.width as f64, self.camera.height as f64);
        let m = self.params.outside_margin;
        for attempt in 0..100 {
            let t = match self.cluster {
                Some(c) if attempt < 60 => {
                    let s = self.params.cluster_sigma_mm;
                    [
                        c[0] + s * rng.gaussian(),
                        c[1] + s * rng.gaussian(),
                        c[2] + s * rng.gaussian(),
                    ]
                }
                _ => {
                    let u = rng.range(-m * w, (1.0 + m) * w);
                    let v = rng.range(-m * h, (1.0 + m) * h);
                    let d = rng.range(self.params.distance_mm.0, self.params.distance_mm.1);
                    translation_through(self.camera, u, v, d)
                }
            };
            if self.in_range(t) && self.free(t, r) {
                self.placed.push((t, r));
                return Some(t);
            }
        }
        None
    }
}

// ---------------------------------------------------------------------------------------------
// Backgrounds (f32 RGB in [0, 255]).

fn random_color(rng: &mut Rng) -> [f32; 3] {
    [
        rng.range_f32(0.0, 255.0),
        rng.range_f32(0.0, 255.0),
        rng.range_f32(0.0, 255.0),
    ]
}

crate::cpu::avx2_or_baseline! {
/// A random crop of a photo (random scale and flip), bilinearly resized to the image and
/// appended to `out` (row by row: the image is written once, never cleared first).
#[inline(never)]
pub(crate) fn photo_background(rng: &mut Rng, photo: &Photo, w: usize, h: usize, out: &mut Vec<f32>) {
    let (iw, ih) = (photo.width as f64, photo.height as f64);
    let full = iw.min(ih * w as f64 / h as f64);
    let cw = full * rng.range(0.35, 1.0);
    let ch = cw * h as f64 / w as f64;
    let x0 = rng.range(0.0, (iw - cw).max(0.0));
    let y0 = rng.range(0.0, (ih - ch).max(0.0));
    let flip = rng.chance(0.5);
    let sx = (cw / w as f64) as f32;
    let sy = (ch / h as f64) as f32;
    let (x0, y0) = (x0 as f32, y0 as f32);
    let maxx = (photo.width - 1) as f32;
    let maxy = (photo.height - 1) as f32;
    // Per output column: the two source columns (pixels) and the weight.
    let cols: Vec<(usize, usize, f32)> = (0..w)
        .map(|u| {
            let uu = if flip { w - 1 - u } else { u };
            let fx = (x0 + (uu as f32 + 0.5) * sx - 0.5).clamp(0.0, maxx);
            let xi = fx as usize;
            let ax = fx - xi as f32;
            let xj = (xi + 1).min(photo.width - 1);
            (xi, xj, ax)
        })
        .collect();
    let stride = 3 * photo.width;
    // Source row y interpolated horizontally at every output column: a + (b - a) * ax. Output
    // rows mostly share source rows with their neighbours, so the last two are kept.
    let horizontal = |y: usize, out: &mut [f32]| {
        let Some(r) = photo.data.get(y * stride..(y + 1) * stride) else {
            return;
        };
        // the row as pixels: one bounds check per source pixel instead of per slice
        let (px, _) = r.as_chunks::<3>();
        for (o, &(xi, xj, ax)) in out.chunks_exact_mut(3).zip(&cols) {
            let (Some(p), Some(q)) = (px.get(xi), px.get(xj)) else {
                continue;
            };
            for c in 0..3 {
                let (a, b) = (f32::from(p[c]), f32::from(q[c]));
                o[c] = a + (b - a) * ax;
            }
        }
    };
    let mut cache: [(usize, Vec<f32>); 2] = [
        (usize::MAX, vec![0.0; 3 * w]),
        (usize::MAX, vec![0.0; 3 * w]),
    ];
    for v in 0..h {
        let fy = (y0 + (v as f32 + 0.5) * sy - 0.5).clamp(0.0, maxy);
        let yi = fy as usize;
        let ay = fy - yi as f32;
        let yj = (yi + 1).min(photo.height - 1);
        let slot = |cache: &[(usize, Vec<f32>); 2], y: usize| cache.iter().position(|c| c.0 == y);
        let ki = slot(&cache, yi).unwrap_or_else(|| {
            let k = usize::from(cache[0].0 == yj);
            horizontal(yi, &mut cache[k].1);
            cache[k].0 = yi;
            k
        });
        let kj = slot(&cache, yj).unwrap_or_else(|| {
            let k = 1 - ki;
            horizontal(yj, &mut cache[k].1);
            cache[k].0 = yj;
            k
        });
        let (top, bot) = (&cache[ki].1, &cache[kj].1);
        out.extend(top.iter().zip(bot).map(|(&t, &b)| t + (b - t) * ay));
    }
}}

/// Smooth value noise: random colours on a coarse grid, bilinearly upsampled, added to `out`
/// with weight `amp` (centred on 0 when `centred`).
#[inline(never)]
fn value_noise(
    rng: &mut Rng,
    cells: usize,
    amp: f32,
    centred: bool,
    w: usize,
    h: usize,
    out: &mut [f32],
) {
    let gw = cells + 2;
    let gh = cells * h / w + 3;
    let grid: Vec<[f32; 3]> = (0..gw * gh).map(|_| random_color(rng)).collect();
    let scale = cells as f32 / w as f32;
    let off = if centred { 127.5 } else { 0.0 };
    // Per column: grid cell and weight (the same for every row).
    let cols: Vec<(usize, f32)> = (0..w)
        .map(|u| {
            let gx = u as f32 * scale;
            let xi = (gx as usize).min(gw - 2);
            (xi, gx - xi as f32)
        })
        .collect();
    // Grid row y interpolated horizontally at every column: a + (b - a) * ax (kept while the
    // output rows stay in one grid cell).
    let horizontal = |y: usize, out: &mut [f32]| {
        let Some(g) = grid.get(y * gw..(y + 1) * gw) else {
            return;
        };
        for (o, &(xi, ax)) in out.chunks_exact_mut(3).zip(&cols) {
            let (a3, b3) = (g[xi], g[xi + 1]);
            for c in 0..3 {
                o[c] = a3[c] + (b3[c] - a3[c]) * ax;
            }
        }
    };
    let (mut top, mut bot) = (vec![0.0f32; 3 * w], vec![0.0f32; 3 * w]);
    let mut cached = usize::MAX;
    for (v, orow) in out.chunks_exact_mut(3 * w).enumerate().take(h) {
        let gy = v as f32 * scale;
        let yi = (gy as usize).min(gh - 2);
        let ay = gy - yi as f32;
        if yi != cached {
            horizontal(yi, &mut top);
            horizontal(yi + 1, &mut bot);
            cached = yi;
        }
        for ((o, &t), &b) in orow.iter_mut().zip(&top).zip(&bot) {
            *o += amp * (t + (b - t) * ay - off);
        }
    }
}

/// `libm::floorf(x) as i64` for every f32 (NaN gives 0, out-of-range values saturate like the
/// cast): the truncating cast, one less for negative non-integers; no call into the software
/// `floorf`.
#[inline]
fn floor_i64(x: f32) -> i64 {
    let t = x as i64;
    if (t as f32) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// A procedural background (value noise, gradient, stripes, checkers or flat colour with noise)
/// over `out`, which must arrive all zero (3 floats per pixel).
#[inline(never)]
pub(crate) fn procedural_background(rng: &mut Rng, w: usize, h: usize, out: &mut [f32]) {
    let kind = rng.below(5);
    let c0 = random_color(rng);
    let c1 = random_color(rng);
    match kind {
        0 => {
            // `out` arrives zeroed (render_image); the two layers are added to it.
            let cells = 2 + rng.below(40);
            value_noise(rng, cells, 0.75, false, w, h, out);
            let fine = (cells * 4).min(w / 2);
            value_noise(rng, fine, 0.25, false, w, h, out);
        }
        1..=3 => {
            let ang = rng.range_f32(0.0, core::f32::consts::TAU);
            let (ca, sa) = (libm::cosf(ang), libm::sinf(ang));
            let period = rng.range_f32(6.0, 90.0);
            let span = (w as f32) * ca.abs() + (h as f32) * sa.abs();
            for v in 0..h {
                for u in 0..w {
                    let p = u as f32 * ca + v as f32 * sa;
                    let q = -(u as f32) * sa + v as f32 * ca;
                    let t = match kind {
                        1 => (p / span + 0.5).clamp(0.0, 1.0),
                        2 => floor_i64(p / period).rem_euclid(2) as f32,
                        _ => ((floor_i64(p / period) + floor_i64(q / period)).rem_euclid(2)) as f32,
                    };
                    let o = 3 * (v * w + u);
                    for c in 0..3 {
                        out[o + c] = c0[c] + (c1[c] - c0[c]) * t;
                    }
                }
            }
            if rng.chance(0.5) {
                let cells = 8 + rng.below(32);
                value_noise(rng, cells, 0.3, true, w, h, out);
            }
        }
        _ => {
            for px in out.chunks_exact_mut(3) {
                px.copy_from_slice(&c0);
            }
            let cells = 2 + rng.below(8);
            value_noise(rng, cells, 0.2, true, w, h, out);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Occluders: random convex polygons filled with photo crops or flat/striped colour.

struct Occluder {
    /// Polygon vertices (px), counter-clockwise in image coordinates.
    poly: Vec<[f32; 2]>,
    /// Photo index and offset, or a colour pair with stripes.
    fill: OccluderFill,
}

enum OccluderFill {
    Photo {
        index: usize,
        dx: f32,
        dy: f32,
    },
    Color {
        c0: [f32; 3],
        c1: [f32; 3],
        period: f32,
    },
}

fn inside_convex(poly: &[[f32; 2]], x: f32, y: f32) -> bool {
    let n = poly.len();
    (0..n).all(|i| {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]) >= 0.0
    })
}

// ---------------------------------------------------------------------------------------------
// Camera effects.

/// White balance and contrast of the camera effects: per channel c, (x g_c - 127.5) contrast +
/// 127.5 + brightness.
#[derive(Clone, Copy, Debug)]
struct WhiteBalance {
    gains: [f32; 3],
    contrast: f32,
    brightness: f32,
}

impl WhiteBalance {
    #[inline(always)]
    fn apply(&self, x: f32, ch: usize) -> f32 {
        (x * self.gains[ch] - 127.5) * self.contrast + 127.5 + self.brightness
    }
}

crate::cpu::avx2_or_baseline! {
/// Separable Gaussian blur of an RGB f32 image (edges replicated), with the white balance `wb`
/// applied to the samples first (as they are read into the row pass: one pass over the image
/// less than balancing it beforehand, same values). Each output sample is `sum_j k_j x_j`
/// accumulated from 0 in tap order j = 0..=2r, rows first, then columns.
#[inline(never)]
fn gaussian_blur(img: &mut [f32], w: usize, h: usize, sigma: f32, wb: &WhiteBalance) {
    let radius = libm::ceilf(2.5 * sigma).max(1.0) as usize;
    let mut k: Vec<f32> = (0..=2 * radius)
        .map(|i| {
            let d = i as f32 - radius as f32;
            libm::expf(-d * d / (2.0 * sigma * sigma))
        })
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= s);
    // Filled row by row (not cleared first); the first tap's `0 + k x` keeps the bits of
    // accumulating from 0.
    let mut tmp: Vec<f32> = Vec::with_capacity(img.len());
    let row_len = 3 * w;
    // Rows: the row padded by `radius` replicated pixels on both sides, then one shifted
    // multiply-add pass per tap over the whole row (vectorisable, same order per sample).
    let mut pad = vec![0.0f32; 3 * (w + 2 * radius)];
    let gain_pattern: [f32; 1536] = core::array::from_fn(|i| wb.gains[i % 3]);
    for src in img.chunks_exact(row_len) {
        let start = tmp.len();
        let (Some(first), Some(last)) = (src.get(..3), src.get(row_len.saturating_sub(3)..)) else {
            tmp.resize(start + row_len, 0.0);
            continue;
        };
        let (first, last) = (
            [wb.apply(first[0], 0), wb.apply(first[1], 1), wb.apply(first[2], 2)],
            [wb.apply(last[0], 0), wb.apply(last[1], 1), wb.apply(last[2], 2)],
        );
        let (left, rest) = pad.split_at_mut(3 * radius);
        let (mid, right) = rest.split_at_mut(row_len);
        left.chunks_exact_mut(3).for_each(|p| p.copy_from_slice(&first));
        right.chunks_exact_mut(3).for_each(|p| p.copy_from_slice(&last));
        // one plain loop over the samples and the gain pattern (it vectorises; chunks hold
        // whole pixels, so the pattern starts at red in each)
        for (d, s) in mid.chunks_mut(gain_pattern.len()).zip(src.chunks(gain_pattern.len())) {
            for ((d, &x), &g) in d.iter_mut().zip(s).zip(&gain_pattern) {
                *d = (x * g - 127.5) * wb.contrast + 127.5 + wb.brightness;
            }
        }
        let k0 = k[0];
        tmp.extend(pad[..row_len].iter().map(|&x| 0.0 + k0 * x));
        let dst = &mut tmp[start..];
        for (j, &kj) in k.iter().enumerate().skip(1) {
            for (d, &x) in dst.iter_mut().zip(&pad[3 * j..3 * j + row_len]) {
                *d += kj * x;
            }
        }
    }
    // Columns: output row v accumulates the clamped rows v - r ..= v + r in tap order.
    let r = radius as isize;
    for (v, dst) in img.chunks_exact_mut(row_len).enumerate() {
        for (j, &kj) in k.iter().enumerate() {
            let vv = (v as isize + j as isize - r).clamp(0, h as isize - 1) as usize;
            let src = &tmp[vv * row_len..(vv + 1) * row_len];
            if j == 0 {
                // `0 + k x`: what accumulating from a zeroed row gives, without the zeroing pass
                for (d, &x) in dst.iter_mut().zip(src) {
                    *d = 0.0 + kj * x;
                }
            } else {
                for (d, &x) in dst.iter_mut().zip(src) {
                    *d += kj * x;
                }
            }
        }
    }
}}

/// `x.clamp(0.0, 255.0) as u8` (truncation; NaN gives 0), exactly, without the saturating
/// float-to-int conversion (which does not vectorise): after the clamp (`max` maps NaN to 0),
/// adding 2^23 puts round(c) into the low mantissa bits; one less where that rounded up is
/// trunc(c).
#[inline(always)]
fn quantize(x: f32) -> u8 {
    const TWO_23: f32 = 8_388_608.0;
    // Not `clamp`: that keeps NaN, and NaN must become 0.
    #[allow(clippy::manual_clamp)]
    let c = x.max(0.0).min(255.0);
    let y = c + TWO_23;
    let rounded_up = u32::from(y - TWO_23 > c);
    ((y.to_bits() & 0x1FF) - rounded_up) as u8
}

/// Unit normal noise by table: the 256 quantiles of N(0, 1) at (k + 0.5) / 256, scaled to unit
/// variance. One 64-bit draw gives eight samples (one byte each), so the sequential generator is
/// no longer the cost of noise: at sigma <= 7 grey levels the table's steps (<= 0.2 levels near
/// 0) vanish in the 8-bit rounding, and the tails stop at +-2.9 sigma. (Also the training
/// sampler's photometric noise.)
pub fn normal_quantiles() -> &'static [f32; 256] {
    static TABLE: std::sync::LazyLock<[f32; 256]> = std::sync::LazyLock::new(|| {
        let mut z = [0.0f64; 256];
        for (k, zk) in z.iter_mut().enumerate() {
            let p = (k as f64 + 0.5) / 256.0;
            // Bisection on Phi(x) = erfc(-x / sqrt 2) / 2 (libm: the same bits everywhere).
            let (mut lo, mut hi) = (-6.0f64, 6.0f64);
            for _ in 0..64 {
                let mid = 0.5 * (lo + hi);
                if 0.5 * libm::erfc(-mid * core::f64::consts::FRAC_1_SQRT_2) < p {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            *zk = 0.5 * (lo + hi);
        }
        let var = z.iter().map(|x| x * x).sum::<f64>() / 256.0;
        let s = 1.0 / var.sqrt();
        z.map(|x| (x * s) as f32)
    });
    &TABLE
}

/// The noise table scaled by `sigma` (the products [`fill_normal`] looks up: one multiply per
/// entry per image instead of one per sample, the same values).
fn scaled_normal_table(sigma: f32) -> [f32; 256] {
    normal_quantiles().map(|t| sigma * t)
}

/// Fills `out` with noise from `table` (a [`scaled_normal_table`]), eight samples per generator
/// draw, in order.
#[inline]
fn fill_normal(rng: &mut Rng, table: &[f32; 256], out: &mut [f32]) {
    for block in out.chunks_mut(8) {
        let bytes = rng.next_u64().to_le_bytes();
        for (z, &b) in block.iter_mut().zip(&bytes) {
            *z = table[usize::from(b)];
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Shading.

#[derive(Clone, Copy, Debug)]
struct Material {
    tint: [f32; 3],
    ambient: f32,
    diffuse: f32,
    specular: f32,
    /// Specular exponent = 2^shininess_log2.
    shininess_log2: u32,
}

fn sample_material(rng: &mut Rng, distractor: bool) -> Material {
    let tint = if distractor {
        // Distractors may take any colour (untextured ones would otherwise all be grey).
        let base = rng.range_f32(0.5, 1.2);
        [
            base * rng.range_f32(0.3, 1.2),
            base * rng.range_f32(0.3, 1.2),
            base * rng.range_f32(0.3, 1.2),
        ]
    } else {
        let b = rng.range_f32(0.85, 1.15);
        [
            b * rng.range_f32(0.95, 1.05),
            b * rng.range_f32(0.95, 1.05),
            b * rng.range_f32(0.95, 1.05),
        ]
    };
    Material {
        tint,
        ambient: rng.range_f32(0.25, 0.6),
        diffuse: rng.range_f32(0.4, 0.9),
        specular: rng.range_f32(0.0, 0.4),
        shininess_log2: 2 + rng.below(5) as u32,
    }
}

#[inline]
fn dot3(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn normalize_f32(a: [f32; 3]) -> [f32; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    if n > 0.0 {
        // One division, three products (three divisions were the costliest part of shading).
        let inv = 1.0 / n;
        [a[0] * inv, a[1] * inv, a[2] * inv]
    } else {
        [0.0, 0.0, -1.0]
    }
}

/// What the shading needs of a visible surface point: albedo (vertex colours times the
/// texture), the unit normal in the camera frame (turned towards the camera on two-sided
/// meshes), the unit direction to the camera and the point itself (camera frame, mm).
struct SurfaceSample {
    albedo: [f32; 3],
    normal: [f32; 3],
    view: [f32; 3],
    point: [f64; 3],
}

#[inline]
fn surface_sample(
    fr: &crate::raster::Fragment,
    it: &RenderItem<'_>,
    cv: &[[f64; 3]],
    r: &[[f32; 3]; 3],
) -> SurfaceSample {
    let mesh = it.mesh;
    let [a, b, c] = fr.face.map(|x| x as usize);
    let [wa, wb, wc] = fr.weights;
    let lerp3 = |p: &[[f32; 3]]| -> [f32; 3] {
        [
            wa * p[a][0] + wb * p[b][0] + wc * p[c][0],
            wa * p[a][1] + wb * p[b][1] + wc * p[c][1],
            wa * p[a][2] + wb * p[b][2] + wc * p[c][2],
        ]
    };
    let mut albedo = lerp3(&mesh.colors);
    if let (Some(tex), false) = (&mesh.texture, mesh.uvs.is_empty()) {
        let uv = [
            wa * mesh.uvs[a][0] + wb * mesh.uvs[b][0] + wc * mesh.uvs[c][0],
            wa * mesh.uvs[a][1] + wb * mesh.uvs[b][1] + wc * mesh.uvs[c][1],
        ];
        let t = tex.sample(uv[0], uv[1]);
        albedo = [albedo[0] * t[0], albedo[1] * t[1], albedo[2] * t[2]];
    }
    let nm = lerp3(&mesh.normals);
    let mut normal = normalize_f32([dot3(r[0], nm), dot3(r[1], nm), dot3(r[2], nm)]);
    let wf = fr.weights_f64;
    let point = [
        wf[0] * cv[a][0] + wf[1] * cv[b][0] + wf[2] * cv[c][0],
        wf[0] * cv[a][1] + wf[1] * cv[b][1] + wf[2] * cv[c][1],
        wf[0] * cv[a][2] + wf[1] * cv[b][2] + wf[2] * cv[c][2],
    ];
    let view = normalize_f32([-point[0] as f32, -point[1] as f32, -point[2] as f32]);
    if !mesh.cull_back_faces && dot3(normal, view) < 0.0 {
        normal = [-normal[0], -normal[1], -normal[2]];
    }
    SurfaceSample {
        albedo,
        normal,
        view,
        point,
    }
}

/// Blinn-Phong specular term of one light (`dir` towards it) at a surface point.
#[inline]
fn specular_term(sp: &SurfaceSample, dir: [f32; 3], m: &Material) -> f32 {
    let half = normalize_f32([
        dir[0] + sp.view[0],
        dir[1] + sp.view[1],
        dir[2] + sp.view[2],
    ]);
    let mut spec = dot3(sp.normal, half).max(0.0);
    for _ in 0..m.shininess_log2 {
        spec *= spec;
    }
    spec
}

/// Shades one visible surface point: ambient + diffuse + Blinn-Phong specular of the material,
/// albedo from the vertex colours (times the texture), written as RGB in [0, 255] (unclamped).
#[allow(clippy::too_many_arguments)]
#[inline]
fn shade_pixel(
    fr: &crate::raster::Fragment,
    it: &RenderItem<'_>,
    cv: &[[f64; 3]],
    r: &[[f32; 3]; 3],
    m: &Material,
    light_dir: [f32; 3],
    light_col: [f32; 3],
    out: &mut [f32],
) {
    let sp = surface_sample(fr, it, cv, r);
    let diff = dot3(sp.normal, light_dir).max(0.0);
    let spec = specular_term(&sp, light_dir, m);
    let shade = m.ambient + m.diffuse * diff;
    for (ch, o) in out.iter_mut().enumerate().take(3) {
        *o = 255.0 * light_col[ch] * (sp.albedo[ch] * m.tint[ch] * shade + m.specular * spec);
    }
}

/// How an image is lit.
enum Lighting {
    /// One light, camera frame (the free layout).
    Single {
        light_dir: [f32; 3],
        light_col: [f32; 3],
    },
    /// Several lights, an ambient colour and maybe a shadow map (the table layout).
    Table(Box<TableLighting>),
}

/// The table layout's lights in the camera frame.
struct TableLighting {
    /// Unit directions towards the lights and their colours; the first is the main light.
    lights: Vec<([f32; 3], [f32; 3])>,
    /// Ambient colour.
    ambient: [f32; 3],
    /// The main light's shadow map, when it casts shadows.
    shadow: Option<ShadowMap>,
}

/// Moves the red plane of an interleaved f32 RGB image by (dx, dy) px and the blue plane by
/// (-dx, -dy) (bilinear, edges clamped), as a lens's lateral chromatic aberration does.
fn chromatic_shift(img: &mut [f32], w: usize, h: usize, dx: f32, dy: f32) {
    if w < 2 || h < 2 || img.len() != 3 * w * h {
        return;
    }
    let src: Vec<f32> = img.to_vec();
    let sample = |c: usize, x: f32, y: f32| -> f32 {
        let x = x.clamp(0.0, (w - 1) as f32);
        let y = y.clamp(0.0, (h - 1) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (ax, ay) = (x - x0 as f32, y - y0 as f32);
        let at = |xx: usize, yy: usize| src[3 * (yy * w + xx) + c];
        let top = at(x0, y0) + (at(x1, y0) - at(x0, y0)) * ax;
        let bot = at(x0, y1) + (at(x1, y1) - at(x0, y1)) * ax;
        top + (bot - top) * ay
    };
    for v in 0..h {
        for u in 0..w {
            let o = 3 * (v * w + u);
            // the plane seen at (u, v) comes from (u - d): the image content moves by +d
            img[o] = sample(0, u as f32 - dx, v as f32 - dy);
            img[o + 2] = sample(2, u as f32 + dx, v as f32 + dy);
        }
    }
}

/// Shades one visible surface point as [`shade_pixel`] does, under several lights, an ambient
/// colour and the main light's shadow.
#[allow(clippy::too_many_arguments)]
#[inline]
fn shade_pixel_lights(
    fr: &crate::raster::Fragment,
    it: &RenderItem<'_>,
    cv: &[[f64; 3]],
    r: &[[f32; 3]; 3],
    m: &Material,
    lit: &TableLighting,
    out: &mut [f32],
) {
    let sp = surface_sample(fr, it, cv, r);
    let mut diffuse = [0.0f32; 3];
    let mut specular = [0.0f32; 3];
    for (k, &(dir, col)) in lit.lights.iter().enumerate() {
        let diff = dot3(sp.normal, dir).max(0.0);
        if diff <= 0.0 {
            continue;
        }
        let vis = match (&lit.shadow, k) {
            (Some(map), 0) => map.visibility(sp.point, fr.item as u16),
            _ => 1.0,
        };
        if vis <= 0.0 {
            continue;
        }
        let spec = specular_term(&sp, dir, m);
        for ch in 0..3 {
            diffuse[ch] += vis * diff * col[ch];
            specular[ch] += vis * spec * col[ch];
        }
    }
    for (ch, o) in out.iter_mut().enumerate().take(3) {
        let shade = m.ambient * lit.ambient[ch] + m.diffuse * diffuse[ch];
        *o = 255.0 * (sp.albedo[ch] * m.tint[ch] * shade + m.specular * specular[ch]);
    }
}

/// Ground-truth items (object index, model-to-camera pose), render items (ground-truth
/// objects first, then the clutter and the table), their materials and the lighting.
type StagedScene<'a> = (
    Vec<(usize, Pose)>,
    Vec<RenderItem<'a>>,
    Vec<Material>,
    Lighting,
);

/// Steps 1-2 of [`render_image`] for the table layout.
fn table_scene<'a>(
    rng: &mut Rng,
    assets: &'a SceneAssets,
    camera: &Camera,
    params: &SceneParams,
    tp: &TableParams,
) -> Result<StagedScene<'a>, SceneError> {
    use crate::table::{compose, sample_layout};
    let objects: Vec<&Mesh> = assets.objects.iter().map(|o| &o.mesh).collect();
    let distractors: Vec<&Mesh> = assets.distractors.iter().map(|d| &d.mesh).collect();
    let layout = sample_layout(
        rng,
        tp,
        params.p_object,
        &objects,
        &distractors,
        &assets.table,
    );
    let cam = &layout.camera;
    // objects behind or too near the camera are left out (their ground truth would be wrong)
    let in_front: Vec<(usize, Pose)> = layout
        .objects
        .iter()
        .filter(|(oi, p)| compose(cam, p).translation_mm[2] > assets.objects[*oi].radius + 50.0)
        .copied()
        .collect();
    let gt_items: Vec<(usize, Pose)> = in_front
        .iter()
        .map(|(oi, p)| (*oi, compose(cam, p)))
        .collect();
    // (mesh, model-to-world pose) of everything drawn, in item order
    let mut world: Vec<(&Mesh, Pose)> = in_front
        .iter()
        .map(|(oi, p)| (&assets.objects[*oi].mesh, *p))
        .collect();
    world.extend(
        layout
            .distractors
            .iter()
            .map(|(di, p)| (&assets.distractors[*di].mesh, *p)),
    );
    world.extend(
        layout
            .primitives
            .iter()
            .map(|(pi, p)| (&assets.table.primitives[*pi], *p)),
    );
    let n_casters = world.len();
    if let Some(t) = assets.table.tables.get(layout.table.0) {
        world.push((t, layout.table.1));
    }
    if let Some((bi, pose)) = layout.board
        && let Some(board) = assets.table.boards.get(bi)
    {
        world.push((board, pose));
    }
    let items: Vec<RenderItem<'a>> = world
        .iter()
        .enumerate()
        .map(|(k, (mesh, p))| RenderItem {
            mesh,
            pose: compose(cam, p),
            silhouette: k < gt_items.len(),
        })
        .collect();
    if items.len() >= NO_ITEM as usize {
        return Err(SceneError::TooManyItems(items.len()));
    }
    let materials: Vec<Material> = (0..items.len())
        .map(|k| {
            let mut m = sample_material(rng, k >= gt_items.len() && k < n_casters);
            if k >= n_casters {
                // the table: matt
                m.specular *= 0.3;
            }
            m
        })
        .collect();
    let to_cam = |d: [f64; 3]| -> [f32; 3] {
        let r = &cam.rotation;
        normalize_f32(core::array::from_fn(|i| {
            (r[i][0] * d[0] + r[i][1] * d[1] + r[i][2] * d[2]) as f32
        }))
    };
    let shadow = match (layout.shadow_step, layout.lights.first()) {
        (Some(step), Some(main)) => {
            let casters: Vec<(&Mesh, Pose, u16)> = world[..n_casters]
                .iter()
                .enumerate()
                .map(|(k, (m, p))| (*m, *p, k as u16))
                .collect();
            Some(ShadowMap::build(
                main,
                layout.extent,
                cam,
                &casters,
                (camera.width, camera.height),
                step,
            ))
        }
        _ => None,
    };
    let lighting = Lighting::Table(Box::new(TableLighting {
        lights: layout
            .lights
            .iter()
            .map(|l| (to_cam(l.dir), l.color))
            .collect(),
        ambient: layout.ambient,
        shadow,
    }));
    Ok((gt_items, items, materials, lighting))
}

crate::cpu::avx2_or_baseline! {
    /// The contour map of an RGB image (core, SPEC 1) as 0 / 255 bytes.
    fn contour_image(rgb: &[u8], w: usize, h: usize, threshold: u32) -> Result<Vec<u8>, SceneError> {
        let mut contour = vec![0u8; w * h];
        let view = sccn_core::image::Rgb8View::packed(rgb, w, h)
            .map_err(|e| SceneError::Contour(e.to_string()))?;
        let mut out = sccn_core::image::GrayViewMut::packed(&mut contour, w, h)
            .map_err(|e| SceneError::Contour(e.to_string()))?;
        let cp = sccn_core::contour::ContourParams { threshold };
        sccn_core::contour::contour_map(&view, &cp, &mut out)
            .map_err(|e| SceneError::Contour(e.to_string()))?;
        contour
            .iter_mut()
            .for_each(|c| *c = if *c != 0 { 255 } else { 0 });
        Ok(contour)
    }
}

// ---------------------------------------------------------------------------------------------

/// Renders one image with its ground truth. Deterministic in `seed`.
pub fn render_image(
    assets: &SceneAssets,
    camera: &Camera,
    params: &SceneParams,
    seed: u64,
) -> Result<RenderedImage, SceneError> {
    if assets.objects.is_empty() {
        return Err(SceneError::NoObjects);
    }
    let mut rng = Rng::new(seed);
    let (w, h) = (camera.width, camera.height);
    let n = w * h;

    // 1-2. Objects, clutter and lights, as the layout arranges them.
    let (gt_items, items, materials, lighting) = match &params.layout {
        SceneLayout::Free => {
            // 1. Which objects, where.
            let mut chosen: Vec<usize> = (0..assets.objects.len())
                .filter(|_| rng.chance(params.p_object))
                .collect();
            if chosen.is_empty() {
                chosen.push(rng.below(assets.objects.len()));
            }
            let mut placer = Placer {
                camera,
                params,
                placed: Vec::new(),
                cluster: None,
            };
            if rng.chance(params.p_cluster) {
                let (w_f, h_f) = (w as f64, h as f64);
                let u = rng.range(0.25 * w_f, 0.75 * w_f);
                let v = rng.range(0.25 * h_f, 0.75 * h_f);
                let d = rng.range(
                    params.distance_mm.0 + 250.0,
                    (params.distance_mm.1 - 250.0).max(params.distance_mm.0 + 250.0),
                );
                placer.cluster = Some(translation_through(camera, u, v, d));
            }
            // (object index or usize::MAX + distractor index, pose)
            let mut gt_items: Vec<(usize, Pose)> = Vec::new();
            for &oi in &chosen {
                let obj = &assets.objects[oi];
                let r = sample_rotation(&mut rng, params);
                if let Some(t) = placer.place(&mut rng, obj.radius) {
                    gt_items.push((
                        oi,
                        Pose {
                            rotation: r,
                            translation_mm: t,
                        },
                    ));
                }
            }
            let mut distractor_items: Vec<(usize, Pose)> = Vec::new();
            if !assets.distractors.is_empty() {
                let nd = rng.below(params.max_distractors + 1);
                for _ in 0..nd {
                    let di = rng.below(assets.distractors.len());
                    let r = sample_rotation(&mut rng, params);
                    if let Some(t) = placer.place(&mut rng, assets.distractors[di].radius) {
                        distractor_items.push((
                            di,
                            Pose {
                                rotation: r,
                                translation_mm: t,
                            },
                        ));
                    }
                }
            }
            let mut items: Vec<RenderItem<'_>> =
                Vec::with_capacity(gt_items.len() + distractor_items.len());
            for (oi, pose) in &gt_items {
                items.push(RenderItem {
                    mesh: &assets.objects[*oi].mesh,
                    pose: *pose,
                    silhouette: true,
                });
            }
            for (di, pose) in &distractor_items {
                items.push(RenderItem {
                    mesh: &assets.distractors[*di].mesh,
                    pose: *pose,
                    silhouette: false,
                });
            }
            if items.len() >= NO_ITEM as usize {
                return Err(SceneError::TooManyItems(items.len()));
            }
            let materials: Vec<Material> = (0..items.len())
                .map(|i| sample_material(&mut rng, i >= gt_items.len()))
                .collect();

            // 2. Light (camera frame, towards the light), colour x intensity.
            let light_dir = normalize_f32([
                rng.range_f32(-1.0, 1.0),
                rng.range_f32(-1.0, 1.0),
                rng.range_f32(-1.5, -0.2),
            ]);
            let intensity = rng.range_f32(0.7, 1.3);
            let light_col = [
                intensity * rng.range_f32(0.85, 1.15),
                intensity * rng.range_f32(0.85, 1.15),
                intensity * rng.range_f32(0.85, 1.15),
            ];

            (
                gt_items,
                items,
                materials,
                Lighting::Single {
                    light_dir,
                    light_col,
                },
            )
        }
        SceneLayout::Table(tp) => table_scene(&mut rng, assets, camera, params, tp)?,
    };

    // 3. Background.
    // Not cleared first: a photo background is appended row by row (clearing 3.7 MB that is
    // overwritten at once was a third of the renderer's cache misses).
    let mut img: Vec<f32> = Vec::with_capacity(3 * n);
    if !assets.photos.is_empty() && rng.chance(params.p_photo_background) {
        let p = &assets.photos[rng.below(assets.photos.len())];
        photo_background(&mut rng, p, w, h, &mut img);
    } else {
        img.resize(3 * n, 0.0);
        procedural_background(&mut rng, w, h, &mut img);
    }
    // Exactly 3 n samples whatever happened above.
    img.resize(3 * n, 0.0);

    // 4. Geometry.
    let mut frame = rasterize(camera, &items);

    // 5. Cut-and-paste occluders over ground-truth objects.
    let mut occluders: Vec<Occluder> = Vec::new();
    if rng.chance(params.p_occluder) && !gt_items.is_empty() {
        let count = 1 + rng.below(params.max_occluders.max(1));
        for _ in 0..count {
            let k = rng.below(gt_items.len());
            let Some(sil) = frame.silhouettes[k].as_ref() else {
                continue;
            };
            let b = sil.bbox_obj;
            if b[2] < 0 {
                continue;
            }
            let size = (b[2].max(b[3]) as f32).max(8.0);
            let cx = b[0] as f32 + rng.range_f32(0.0, b[2] as f32 + 1.0);
            let cy = b[1] as f32 + rng.range_f32(0.0, b[3] as f32 + 1.0);
            let rx = size * rng.range_f32(0.15, 0.45);
            let ry = rx * rng.range_f32(0.4, 1.6);
            let rot = rng.range_f32(0.0, core::f32::consts::TAU);
            let nv = [3usize, 4, 5, 6, 8, 24][rng.below(6)];
            let mut angles: Vec<f32> = if nv == 4 || nv == 24 {
                (0..nv)
                    .map(|i| i as f32 * core::f32::consts::TAU / nv as f32)
                    .collect()
            } else {
                (0..nv)
                    .map(|_| rng.range_f32(0.0, core::f32::consts::TAU))
                    .collect()
            };
            angles.sort_by(|a, b| a.total_cmp(b));
            let (cr, sr) = (libm::cosf(rot), libm::sinf(rot));
            let poly: Vec<[f32; 2]> = angles
                .iter()
                .map(|&a| {
                    let (x, y) = (rx * libm::cosf(a), ry * libm::sinf(a));
                    [cx + cr * x - sr * y, cy + sr * x + cr * y]
                })
                .collect();
            let fill = if !assets.photos.is_empty() && rng.chance(0.6) {
                let index = rng.below(assets.photos.len());
                let ph = &assets.photos[index];
                OccluderFill::Photo {
                    index,
                    dx: rng.range_f32(0.0, ph.width as f32),
                    dy: rng.range_f32(0.0, ph.height as f32),
                }
            } else {
                OccluderFill::Color {
                    c0: random_color(&mut rng),
                    c1: random_color(&mut rng),
                    period: rng.range_f32(3.0, 30.0),
                }
            };
            occluders.push(Occluder { poly, fill });
        }
    }
    // An occluded pixel shows no surface: its item is cleared (the frame's items are read only
    // by the shading below; a separate occlusion map cost a 0.3 MB buffer and a test per pixel).
    for occ in &occluders {
        let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for p in &occ.poly {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        let u0 = (libm::floorf(x0).max(0.0)) as usize;
        let v0 = (libm::floorf(y0).max(0.0)) as usize;
        let u1 = (libm::ceilf(x1).max(0.0) as usize).min(w);
        let v1 = (libm::ceilf(y1).max(0.0) as usize).min(h);
        for v in v0..v1 {
            for u in u0..u1 {
                let (x, y) = (u as f32 + 0.5, v as f32 + 0.5);
                // Polygon winding: angles increase clockwise in image coordinates (y down), so
                // test both orientations by using the absolute convexity check.
                if !(inside_convex(&occ.poly, x, y) || inside_convex_rev(&occ.poly, x, y)) {
                    continue;
                }
                let i = v * w + u;
                frame.item[i] = NO_ITEM;
                let c = match occ.fill {
                    OccluderFill::Photo { index, dx, dy } => {
                        let ph = &assets.photos[index];
                        let px = ((x + dx) as usize) % ph.width;
                        let py = ((y + dy) as usize) % ph.height;
                        let o = 3 * (py * ph.width + px);
                        [
                            f32::from(ph.data[o]),
                            f32::from(ph.data[o + 1]),
                            f32::from(ph.data[o + 2]),
                        ]
                    }
                    OccluderFill::Color { c0, c1, period } => {
                        if (libm::floorf((x + y) / period) as i64).rem_euclid(2) == 0 {
                            c0
                        } else {
                            c1
                        }
                    }
                };
                img[3 * i..3 * i + 3].copy_from_slice(&c);
            }
        }
    }

    // 6. Shading and ground truth of visible pixels.
    // How far ahead the faces and the vertex data are asked for, in pixels (16 / 6 measured
    // 4-7 % faster than none, 32 / 10 no faster; one thread; benches/LOG.md, renderer).
    const FACE_AHEAD: usize = 16;
    const VERTICES_AHEAD: usize = 6;
    let n_gt = gt_items.len();
    let empty = BoxImage::<u8>::empty(w, h);
    let sil_box = |k: usize| frame.silhouettes[k].as_ref().map_or(&empty, |s| &s.mask);
    let mut mask_visib: Vec<BoxImage<u8>> = (0..n_gt)
        .map(|k| BoxImage::zeros_like(sil_box(k)))
        .collect();
    let mut coord: Vec<BoxImage<[u16; 3]>> = (0..n_gt)
        .map(|k| BoxImage::zeros_like(sil_box(k)))
        .collect();
    let mut visib_box: Vec<(i64, i64, i64, i64, u64)> =
        vec![(i64::MAX, i64::MAX, i64::MIN, i64::MIN, 0); n_gt];
    let rot32: Vec<[[f32; 3]; 3]> = items
        .iter()
        .map(|it| {
            let r = it.pose.rotation;
            [
                [r[0][0] as f32, r[0][1] as f32, r[0][2] as f32],
                [r[1][0] as f32, r[1][1] as f32, r[1][2] as f32],
                [r[2][0] as f32, r[2][1] as f32, r[2][2] as f32],
            ]
        })
        .collect();
    // 16-bit coord levels per mm of each ground-truth object's box (a product per pixel, not a
    // division).
    let coord_scale: Vec<[f64; 3]> = gt_items
        .iter()
        .map(|&(oi, _)| assets.objects[oi].box_size.map(|s| 65535.0 / s))
        .collect();
    let (ray_x, ray_y) = pixel_rays(camera);
    // only the box the items were drawn in has surface pixels
    let (cols, rows) = match frame.covered {
        Some([u0, v0, u1, v1]) => (u0..u1 + 1, v0..v1 + 1),
        None => (0..0, 0..0),
    };
    // The shading reads each pixel's face and its vertices' data from meshes of megabytes, at
    // places that jump about from pixel to pixel: the loads missed the caches (about a fifth of
    // `render_image`'s samples; benches/LOG.md, renderer). Faces are asked for a few pixels
    // ahead, then the vertex data of the pixels nearer by (whose faces have arrived); hints only,
    // results unchanged.
    let prefetch_face = |j: usize| {
        if let (Some(&it), Some(&f)) = (frame.item.get(j), frame.face.get(j))
            && let Some(item) = items.get(usize::from(it))
        {
            crate::cpu::prefetch(item.mesh.faces.as_ptr().wrapping_add(f as usize));
        }
    };
    let prefetch_vertices = |j: usize| {
        if let (Some(&it), Some(&f)) = (frame.item.get(j), frame.face.get(j))
            && let (Some(item), Some(cam)) = (
                items.get(usize::from(it)),
                frame.cam_vertices.get(usize::from(it)),
            )
            && let Some(face) = item.mesh.faces.get(f as usize)
        {
            let mesh = item.mesh;
            for &x in face {
                let x = x as usize;
                crate::cpu::prefetch(cam.as_ptr().wrapping_add(x));
                crate::cpu::prefetch(mesh.colors.as_ptr().wrapping_add(x));
                crate::cpu::prefetch(mesh.normals.as_ptr().wrapping_add(x));
                if usize::from(it) < n_gt {
                    crate::cpu::prefetch(mesh.positions.as_ptr().wrapping_add(x));
                }
            }
        }
    };
    for (v, &ry) in rows.clone().zip(&ray_y[rows]) {
        for (u, &rx) in cols.clone().zip(&ray_x[cols.clone()]) {
            let i = v * w + u;
            prefetch_face(i + FACE_AHEAD);
            prefetch_vertices(i + VERTICES_AHEAD);
            if frame.item[i] == NO_ITEM {
                continue;
            }
            let Some(fr) = frame.fragment_on_ray(&items, i, [rx, ry, 1.0]) else {
                continue;
            };
            match &lighting {
                Lighting::Single {
                    light_dir,
                    light_col,
                } => shade_pixel(
                    &fr,
                    &items[fr.item],
                    &frame.cam_vertices[fr.item],
                    &rot32[fr.item],
                    &materials[fr.item],
                    *light_dir,
                    *light_col,
                    &mut img[3 * i..3 * i + 3],
                ),
                Lighting::Table(lit) => shade_pixel_lights(
                    &fr,
                    &items[fr.item],
                    &frame.cam_vertices[fr.item],
                    &rot32[fr.item],
                    &materials[fr.item],
                    lit,
                    &mut img[3 * i..3 * i + 3],
                ),
            }
            if fr.item < n_gt {
                let k = fr.item;
                let Some(bi) = mask_visib[k].index(u, v) else {
                    continue;
                };
                mask_visib[k].data[bi] = 255;
                let obj = &assets.objects[gt_items[k].0];
                let positions = &items[k].mesh.positions;
                let [a, b, c] = fr.face.map(|x| x as usize);
                let wf = fr.weights_f64;
                let mut q3 = [0u16; 3];
                for (ch, q) in q3.iter_mut().enumerate() {
                    let pm = wf[0] * f64::from(positions[a][ch])
                        + wf[1] * f64::from(positions[b][ch])
                        + wf[2] * f64::from(positions[c][ch]);
                    let x = (pm - obj.box_min[ch]) * coord_scale[k][ch];
                    *q = (x.clamp(0.0, 65535.0) + 0.5) as u16;
                }
                coord[k].data[bi] = q3;
                let (u, v) = (u as i64, v as i64);
                let bx = &mut visib_box[k];
                bx.0 = bx.0.min(u);
                bx.1 = bx.1.min(v);
                bx.2 = bx.2.max(u);
                bx.3 = bx.3.max(v);
                bx.4 += 1;
            }
        }
    }

    // 7. Camera effects: white balance and contrast, blur, noise, quantisation, JPEG.
    let gains = [
        rng.range_f32(0.85, 1.15),
        rng.range_f32(0.85, 1.15),
        rng.range_f32(0.85, 1.15),
    ];
    let contrast = rng.range_f32(0.8, 1.2);
    let brightness = rng.range_f32(-20.0, 20.0);
    let blur = rng
        .chance(params.p_blur)
        .then(|| rng.range_f32(params.blur_sigma.0, params.blur_sigma.1));
    let noise = if rng.chance(params.p_noise) {
        rng.range_f32(params.noise_sigma.0, params.noise_sigma.1)
    } else {
        0.0
    };
    // The table layout's sensor model (drawn only there, so free-layout images keep their
    // bits): lateral chromatic aberration and the colour saturation of the camera.
    if let SceneLayout::Table(tp) = &params.layout {
        if rng.chance(tp.p_chromatic) {
            let a = rng.range_f32(0.0, core::f32::consts::TAU);
            let m = rng.range_f32(tp.chromatic_px.0, tp.chromatic_px.1);
            chromatic_shift(&mut img, w, h, m * libm::cosf(a), m * libm::sinf(a));
        }
        let sat = rng.range_f32(tp.saturation.0, tp.saturation.1);
        for px in img.chunks_exact_mut(3) {
            let grey = 0.299 * px[0] + 0.587 * px[1] + 0.114 * px[2];
            for c in px.iter_mut() {
                *c = grey + sat * (*c - grey);
            }
        }
    }
    // Per channel (x g - 127.5) c + 127.5 + b. The gains are laid out as the samples of 512
    // interleaved pixels, so that the pass is one plain loop over two arrays, which vectorises
    // (per pixel with the channel index it did not: 3.3 M instructions per image; a 12-lane
    // channel pattern was vectorised across blocks with strided shuffles, more still). Slices
    // start at a pixel and chunks hold whole pixels, so the pattern starts at red in each.
    let gain_pattern: [f32; 1536] = core::array::from_fn(|i| gains[i % 3]);
    let white_balance = |px: &mut [f32]| {
        for chunk in px.chunks_mut(gain_pattern.len()) {
            for (x, &g) in chunk.iter_mut().zip(&gain_pattern) {
                *x = (*x * g - 127.5) * contrast + 127.5 + brightness;
            }
        }
    };
    let mut rgb = Vec::with_capacity(3 * n);
    if let Some(sigma) = blur {
        // the blur's row pass applies the white balance as it reads the image
        let wb = WhiteBalance {
            gains,
            contrast,
            brightness,
        };
        gaussian_blur(&mut img, w, h, sigma, &wb);
    }
    // Without a blur the white balance is applied on the way to quantisation (one pass less).
    let wb = blur.is_none();
    // Quantisation rounds half up; out-of-range values saturate.
    let mut nz = [0.0f32; 1536];
    let noise_table = scaled_normal_table(noise);
    for src in img.chunks_mut(nz.len()) {
        if wb {
            // Chunks hold whole pixels (1536 = 3 x 512), so the pattern starts at red.
            white_balance(src);
        }
        if noise > 0.0 {
            // One noise sample per channel in pixel order (the generator is sequential), then
            // added and quantised in a separate, vectorisable loop.
            let len = src.len().min(nz.len());
            fill_normal(&mut rng, &noise_table, &mut nz[..len]);
            rgb.extend(src.iter().zip(&nz).map(|(&x, &z)| quantize(x + z + 0.5)));
        } else {
            rgb.extend(src.iter().map(|&x| quantize(x + 0.5)));
        }
    }
    if rng.chance(params.p_jpeg) {
        let (lo, hi) = params.jpeg_quality;
        let q = lo.max(1) + rng.below(usize::from(hi.saturating_sub(lo)) + 1) as u8;
        rgb = crate::jpeg::jpeg_artefacts(&rgb, w, h, q.min(100));
    }

    // 8. Contour map of the final image (core, SPEC 1).
    let contour = contour_image(&rgb, w, h, params.contour_threshold)?;

    // 9. Ground truth per instance, sorted by object id (stable).
    let mut instances = Vec::with_capacity(n_gt);
    let mut silhouettes = std::mem::take(&mut frame.silhouettes);
    for (k, (oi, pose)) in gt_items.iter().enumerate() {
        let Some(sil) = silhouettes.get_mut(k).and_then(Option::take) else {
            continue;
        };
        let bx = visib_box[k];
        let info = GtInfo {
            bbox_obj: sil.bbox_obj,
            bbox_visib: calc_2d_bbox((bx.0, bx.1), (bx.2, bx.3), bx.4 > 0),
            px_count_all: sil.px_count_all,
            px_count_valid: sil.px_count_valid,
            px_count_visib: bx.4,
            visib_fract: if sil.px_count_all > 0 {
                bx.4 as f64 / sil.px_count_all as f64
            } else {
                0.0
            },
        };
        instances.push(InstanceGt {
            obj_id: assets.objects[*oi].obj_id,
            pose: *pose,
            mask: sil.mask,
            mask_visib: std::mem::replace(&mut mask_visib[k], BoxImage::empty(w, h)),
            coord: std::mem::replace(&mut coord[k], BoxImage::empty(w, h)),
            info,
        });
    }
    instances.sort_by_key(|g| g.obj_id);
    frame.recycle();
    Ok(RenderedImage {
        width: w,
        height: h,
        rgb,
        contour,
        instances,
    })
}

fn inside_convex_rev(poly: &[[f32; 2]], x: f32, y: f32) -> bool {
    let n = poly.len();
    (0..n).all(|i| {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]) <= 0.0
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::raster::tests::{cube_hit, cube_hull, hull_distance};

    fn cube_assets() -> SceneAssets {
        let objects = [(1u32, 80.0f32), (2, 120.0)]
            .iter()
            .map(|&(obj_id, side)| {
                let mesh = Mesh::cube(side, [0.8, 0.5, 0.3]);
                let h = f64::from(side) / 2.0;
                SceneObject {
                    obj_id,
                    radius: f64::from(mesh.radius()),
                    mesh,
                    box_min: [-h; 3],
                    box_size: [2.0 * h; 3],
                }
            })
            .collect();
        SceneAssets {
            objects,
            distractors: Vec::new(),
            photos: Vec::new(),
            table: TableAssets::default(),
        }
    }

    #[test]
    fn noise_table_is_a_symmetric_unit_normal_and_fills_in_order() {
        let t = normal_quantiles();
        assert!(t.windows(2).all(|p| p[0] < p[1]), "quantiles increase");
        for k in 0..128 {
            assert!((t[k] + t[255 - k]).abs() < 1e-6, "symmetric at {k}");
        }
        let var: f64 = t.iter().map(|&x| f64::from(x) * f64::from(x)).sum::<f64>() / 256.0;
        assert!((var - 1.0).abs() < 1e-6, "unit variance, got {var}");
        // Quantiles of N(0, 1) at 0.5 / 256 and 0.5 (before the variance rescale of ~1.01).
        assert!(
            (t[0] + 2.88).abs() < 0.05 && t[128] > 0.0 && t[128] < 0.01,
            "{} {}",
            t[0],
            t[128]
        );
        // Eight samples per draw, byte k of the draw (little end first) for sample k.
        let mut a = Rng::new(3);
        let mut b = a.clone();
        let mut z = [0.0f32; 11];
        fill_normal(&mut a, &scaled_normal_table(2.0), &mut z);
        let (d0, d1) = (b.next_u64().to_le_bytes(), b.next_u64().to_le_bytes());
        for (k, &zk) in z.iter().enumerate() {
            let byte = if k < 8 { d0[k] } else { d1[k - 8] };
            assert_eq!(zk, 2.0 * t[usize::from(byte)]);
        }
        assert_eq!(a.next_u64(), b.next_u64(), "two draws for 11 samples");
    }

    #[test]
    fn gt_pose_reprojects_onto_the_mask_and_coord_holds_the_surface_points() {
        let params = SceneParams {
            p_object: 1.0,
            p_occluder: 1.0,
            ..SceneParams::default()
        };
        check_ground_truth(&cube_assets(), &params, 0..6, 0.0);
    }

    #[test]
    fn table_scenes_have_exact_ground_truth_and_the_same_bits_per_seed() {
        let mut assets = cube_assets();
        assets.table = TableAssets::build(&[], 1);
        let params = SceneParams {
            p_object: 1.0,
            p_occluder: 0.5,
            layout: SceneLayout::Table(TableParams::default()),
            ..SceneParams::default()
        };
        // Cubes lying on a side show two faces at grazing angles, where the z-buffer (1/z in
        // f32) may give a pixel just beside an edge to the other face: its coordinate is then
        // on the shared edge, a few micrometres from the exact hit.
        check_ground_truth(&assets, &params, 0..6, 0.02);
        let cam = Camera::lmo();
        let a = render_image(&assets, &cam, &params, 4).unwrap();
        let b = render_image(&assets, &cam, &params, 4).unwrap();
        let c = render_image(&assets, &cam, &params, 5).unwrap();
        assert_eq!(a.rgb, b.rgb);
        assert_eq!(a.instances.len(), b.instances.len());
        for (x, y) in a.instances.iter().zip(&b.instances) {
            assert_eq!(x.coord, y.coord);
            assert_eq!(x.pose, y.pose);
        }
        assert_ne!(a.rgb, c.rgb);
        // the table fills the lower part of the view at least: few pixels keep the background
        let free = render_image(&cube_assets(), &cam, &SceneParams::default(), 4).unwrap();
        assert_ne!(a.rgb, free.rgb);
    }

    #[test]
    fn chromatic_shift_moves_red_and_blue_apart_and_keeps_green() {
        let (w, h) = (32usize, 8usize);
        // a bright vertical line at x = 10 in every channel
        let mut img = vec![0.0f32; 3 * w * h];
        for v in 0..h {
            for c in 0..3 {
                img[3 * (v * w + 10) + c] = 200.0;
            }
        }
        let before = img.clone();
        chromatic_shift(&mut img, w, h, 2.0, 0.0);
        let col = |c: usize| -> Vec<f32> { (0..w).map(|u| img[3 * (3 * w + u) + c]).collect() };
        assert_eq!(col(0)[12], 200.0, "red line moved by +2");
        assert_eq!(col(0)[10], 0.0);
        assert_eq!(col(2)[8], 200.0, "blue line moved by -2");
        for (i, (a, b)) in img.iter().zip(&before).enumerate() {
            if i % 3 == 1 {
                assert_eq!(a, b, "green unchanged");
            }
        }
        // a half-pixel shift splits the line over two columns, keeping its energy
        let mut img2 = before.clone();
        chromatic_shift(&mut img2, w, h, 0.5, 0.0);
        let red: f32 = (0..w).map(|u| img2[3 * (3 * w + u)]).sum();
        assert!((red - 200.0).abs() < 1e-3 && img2[3 * (3 * w + 10)] == 100.0);
    }

    /// Masks, coordinates and counts of every instance against the analytic cube; `edge_mm`
    /// is the slack of a coordinate beyond a quantisation step (mm).
    fn check_ground_truth(
        assets: &SceneAssets,
        params: &SceneParams,
        seeds: core::ops::Range<u64>,
        edge_mm: f64,
    ) {
        let cam = Camera::lmo();
        let mut checked = 0;
        for seed in seeds {
            let img = render_image(assets, &cam, params, seed).unwrap();
            for inst in &img.instances {
                let side = if inst.obj_id == 1 { 80.0 } else { 120.0 };
                let hull = cube_hull(&cam, &inst.pose, side);
                let (mut visib, mut all_in) = (0u64, 0u64);
                for v in 0..cam.height {
                    for u in 0..cam.width {
                        let i = v * cam.width + u;
                        let c = [u as f64 + 0.5, v as f64 + 0.5];
                        let d = hull_distance(&hull, c);
                        let m = inst.mask.at(i) == 255;
                        all_in += u64::from(m);
                        if d > 0.01 {
                            assert!(
                                m,
                                "seed {seed} ({u}, {v}) inside the GT projection, not in mask"
                            );
                        } else if d < -0.01 {
                            assert!(
                                !m,
                                "seed {seed} ({u}, {v}) outside the GT projection, in mask"
                            );
                        }
                        if inst.mask_visib.at(i) == 255 {
                            assert!(m, "mask_visib outside mask");
                            visib += 1;
                            let q = inst.coord.at(i);
                            let p: Vec<f64> = (0..3)
                                .map(|k| f64::from(q[k]) / 65535.0 * side - side / 2.0)
                                .collect();
                            if d > 0.01 {
                                let want = cube_hit(&cam, &inst.pose, side, c[0], c[1]).unwrap();
                                for k in 0..3 {
                                    // Half a quantisation step plus rounding slack.
                                    assert!(
                                        (p[k] - want[k]).abs() <= side / 65535.0 + edge_mm,
                                        "seed {seed} ({u}, {v}): coord {p:?} vs {want:?}"
                                    );
                                }
                            }
                        } else {
                            assert_eq!(inst.coord.at(i), [0, 0, 0]);
                        }
                    }
                }
                assert_eq!(visib, inst.info.px_count_visib);
                assert_eq!(all_in, inst.info.px_count_valid);
                if inst.info.px_count_all > 0 {
                    let f = visib as f64 / inst.info.px_count_all as f64;
                    assert_eq!(f, inst.info.visib_fract);
                }
                checked += 1;
            }
        }
        assert!(checked >= 8, "only {checked} instances checked");
    }

    #[test]
    fn same_seed_same_image_other_seed_other_image() {
        let assets = cube_assets();
        let cam = Camera::lmo();
        let params = SceneParams::default();
        let a = render_image(&assets, &cam, &params, 11).unwrap();
        let b = render_image(&assets, &cam, &params, 11).unwrap();
        let c = render_image(&assets, &cam, &params, 12).unwrap();
        assert_eq!(a.rgb, b.rgb);
        assert_eq!(a.contour, b.contour);
        assert_eq!(a.instances.len(), b.instances.len());
        for (x, y) in a.instances.iter().zip(&b.instances) {
            assert_eq!(x.coord, y.coord);
            assert_eq!(x.mask_visib, y.mask_visib);
            assert_eq!(x.pose, y.pose);
        }
        assert_ne!(a.rgb, c.rgb);
    }

    #[test]
    fn floor_i64_is_floorf_cast() {
        let special = [
            0.0f32,
            -0.0,
            -0.5,
            -1.0,
            -1.000_000_1,
            0.999_999_94,
            2.5,
            -2.5,
            1e10,
            -1e10,
            1e30,
            -1e30,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        for x in special {
            assert_eq!(floor_i64(x), libm::floorf(x) as i64, "{x}");
        }
        for b in (0..u32::MAX).step_by(4099) {
            let x = f32::from_bits(b);
            assert_eq!(floor_i64(x), libm::floorf(x) as i64, "{x}");
        }
    }

    #[test]
    fn quantize_is_the_saturating_cast() {
        let special = [
            -1.0f32,
            -0.0,
            0.0,
            0.499_999_97,
            0.5,
            1.5,
            2.5,
            127.499_99,
            254.5,
            254.999_98,
            255.0,
            255.5,
            1e9,
            -1e9,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        for v in special {
            assert_eq!(quantize(v), v.clamp(0.0, 255.0) as u8, "{v}");
        }
        // Every 97th f32 from -2 to -0 and from 0 to 258 (all binades, all kinds of fractions).
        let negative = (-0.0f32).to_bits()..=(-2.0f32).to_bits();
        let positive = 0..=258.0f32.to_bits();
        for b in negative.step_by(97).chain(positive.step_by(97)) {
            let v = f32::from_bits(b);
            assert_eq!(quantize(v), v.clamp(0.0, 255.0) as u8, "{v}");
        }
    }

    #[test]
    fn sampled_poses_follow_the_lmo_ranges() {
        let cam = Camera::lmo();
        let params = SceneParams::default();
        let mut rng = Rng::new(5);
        let mut below = 0;
        for _ in 0..2000 {
            let r = sample_rotation(&mut rng, &params);
            // Camera position in the model frame = -R^T t; its direction is -R^T z_cam, so the
            // elevation is asin of the model z of -(third row of R).
            let el = libm::asin(-r[2][2]).to_degrees();
            assert!(
                (params.negative_elevation_deg - 1e-9..=89.0 + 1e-9).contains(&el),
                "{el}"
            );
            if el < 0.0 {
                below += 1;
            }
            // Orthonormal.
            for i in 0..3 {
                for j in 0..3 {
                    let d: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
                    assert!((d - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
                }
            }
        }
        assert!(
            (100..350).contains(&below),
            "{below} of 2000 below the horizon"
        );
        let mut placer = Placer {
            camera: &cam,
            params: &params,
            placed: Vec::new(),
            cluster: None,
        };
        for _ in 0..8 {
            let t = placer.place(&mut rng, 60.0).unwrap();
            let d = norm(t);
            assert!((400.0..=1500.0).contains(&d));
        }
        // No two bounding spheres overlap.
        for (i, a) in placer.placed.iter().enumerate() {
            for b in &placer.placed[i + 1..] {
                let d = [a.0[0] - b.0[0], a.0[1] - b.0[1], a.0[2] - b.0[2]];
                assert!(norm(d) >= a.1 + b.1);
            }
        }
    }
}

//! Software rasteriser: pinhole projection with the BOP K, f32 z-buffer (1/z), per-pixel item
//! index, triangle and barycentrics; full silhouettes (as if each object were rendered alone) on
//! a canvas three times the image size, as the BOP toolkit's `calc_gt_info` does, so that
//! truncated objects still get their whole pixel count.
//!
//! Screen positions are fixed point (1/256 px) and the edge functions are evaluated in `i64`, so
//! coverage is exact: a shared edge is covered by both of its triangles (never a crack), and the
//! result is the same on every machine. Pixel (u, v) is sampled at its centre (u + 0.5, v + 0.5).
//!
//! Length: the module is about 680 lines; the rest of the file is its unit tests, kept
//! beside the private items they check.

use sccn_core::pnp::CameraIntrinsics;

use crate::boximage::BoxImage;
use crate::mesh::Mesh;

/// Fixed-point sub-pixel bits of screen positions.
const SUBPIXEL_BITS: u32 = 8;
const SUBPIXEL: f64 = (1u32 << SUBPIXEL_BITS) as f64;
const HALF: i64 = 1 << (SUBPIXEL_BITS - 1);
/// Vertices closer than this to the camera plane (mm) drop their triangles (no near clipping).
pub const NEAR_MM: f64 = 10.0;
/// Projected positions beyond this many px from the origin drop their triangles (overflow guard).
const MAX_SCREEN_PX: f64 = 1.0e6;
/// Marks "no item" in [`Frame::item`].
pub const NO_ITEM: u16 = u16::MAX;

/// The pose type of the renderer: the core's (model -> camera, `x_cam = R x_model + t`, BOP
/// `cam_R_m2c`, `cam_t_m2c`).
pub use sccn_core::pnp::Pose;

/// A pinhole camera (BOP `camera.json`): the image size the renderer draws (px) and the core's
/// intrinsics (px; continuous coordinates: pixel u spans [u, u + 1)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Image width, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    /// Focal lengths and principal point, px.
    pub intrinsics: CameraIntrinsics,
}

impl Camera {
    /// The LM-O (Kinect v1) camera, 640 x 480.
    pub fn lmo() -> Self {
        Self {
            width: 640,
            height: 480,
            intrinsics: CameraIntrinsics::new(572.4114, 573.57043, 325.2611, 242.04899),
        }
    }

    /// K, row-major 3x3 (as `cam_K` in `scene_camera.json`).
    pub fn k(&self) -> [f64; 9] {
        let c = &self.intrinsics;
        [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
    }

    /// Projects a camera-frame point (mm, z > 0) to continuous pixel coordinates. Divides by z
    /// where the core's `CameraIntrinsics::project` multiplies by 1/z: the two can differ in the
    /// last bit, and the renderer's fixed-point screen positions (and so its golden renders)
    /// are made with the division.
    pub fn project(&self, p: [f64; 3]) -> [f64; 2] {
        let c = &self.intrinsics;
        [c.fx * p[0] / p[2] + c.cx, c.fy * p[1] / p[2] + c.cy]
    }
}

/// Rounds half up to an integer, exactly, for |x| < 2^39 (as `floor(x + 0.5)`, without a call
/// into a software `round`): `floor(x + 0.5 + 2^40) - 2^40`, the floor taken without a
/// float-to-int conversion (which does not vectorise): adding and taking away 2^52 rounds to the
/// nearest integer (exact: there one ulp is 1), one less where that rounded up, and the integer
/// is then the low mantissa bits of itself plus 2^52. (Tested against the truncating cast it
/// replaces, `(x + 0.5 + 2^40) as i64 - 2^40`.)
#[inline]
fn fixed_round(x: f64) -> i64 {
    const OFF: f64 = (1u64 << 40) as f64;
    const TWO_52: f64 = (1u64 << 52) as f64;
    let y = x + 0.5 + OFF;
    let r = (y + TWO_52) - TWO_52;
    let f = if r > y { r - 1.0 } else { r };
    ((f + TWO_52).to_bits() & ((1u64 << 52) - 1)) as i64 - (1i64 << 40)
}

/// One mesh at one pose in a render.
#[derive(Clone, Copy, Debug)]
pub struct RenderItem<'a> {
    /// The mesh (model frame, mm).
    pub mesh: &'a Mesh,
    /// Model-to-camera pose.
    pub pose: Pose,
    /// Whether to compute the item's full silhouette (ground-truth objects; not distractors).
    pub silhouette: bool,
}

/// The full silhouette of one item, as if rendered alone.
#[derive(Clone, Debug, PartialEq)]
pub struct Silhouette {
    /// In-image mask (`width x height`, stored over a box that holds every covered pixel),
    /// 255 = covered, 0 = not.
    pub mask: BoxImage<u8>,
    /// Covered pixels on the 3x canvas (includes the part outside the image).
    pub px_count_all: u64,
    /// Covered pixels inside the image.
    pub px_count_valid: u64,
    /// BOP box of the whole silhouette [x, y, w, h] with w = max_x - min_x (as
    /// `misc.calc_2d_bbox`), not clipped to the image; [-1, -1, -1, -1] when empty.
    pub bbox_obj: [i64; 4],
}

/// The rasterised frame: per pixel the nearest item, its triangle and barycentrics.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Image width, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    /// 1/z of the nearest surface (1/mm), 0 where empty.
    pub inv_z: Vec<f32>,
    /// Index into the render items of the nearest surface, [`NO_ITEM`] where empty.
    pub item: Vec<u16>,
    /// Face index (into the item's mesh) of the nearest surface.
    pub face: Vec<u32>,
    /// Camera-frame vertex positions per item (mm).
    pub cam_vertices: Vec<Vec<[f64; 3]>>,
    /// Full silhouettes, for the items that asked for one.
    pub silhouettes: Vec<Option<Silhouette>>,
    /// The image pixels (u0, v0, u1, v1), inclusive, outside which no item was drawn (`None`:
    /// nothing was drawn); the pixels outside hold 0 and [`NO_ITEM`].
    pub covered: Option<[usize; 4]>,
}

/// A visible surface point of a frame, with perspective-correct vertex weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fragment {
    /// Render item index.
    pub item: usize,
    /// The mesh face (vertex indices).
    pub face: [u32; 3],
    /// Perspective-correct weights of the face's vertices (sum 1).
    pub weights: [f32; 3],
    /// The same weights in f64 (for ground truth).
    pub weights_f64: [f64; 3],
}

impl Frame {
    /// The visible surface at pixel index `i = v * width + u`, or `None` for background.
    ///
    /// The weights come from intersecting the ray through the pixel centre with the face's plane
    /// in f64 (so they are perspective-correct and as exact as the camera-frame vertices),
    /// not from the fixed-point screen positions used for coverage.
    #[inline]
    pub fn fragment(
        &self,
        camera: &Camera,
        items: &[RenderItem<'_>],
        i: usize,
    ) -> Option<Fragment> {
        let (u, v) = ((i % self.width) as f64 + 0.5, (i / self.width) as f64 + 0.5);
        let ray = [
            (u - camera.intrinsics.cx) / camera.intrinsics.fx,
            (v - camera.intrinsics.cy) / camera.intrinsics.fy,
            1.0,
        ];
        self.fragment_on_ray(items, i, ray)
    }

    /// [`Frame::fragment`] with the ray direction of the pixel given: `[(u + 0.5 - cx) / fx,
    /// (v + 0.5 - cy) / fy, 1]` (what [`pixel_rays`] computes once per column and row).
    #[inline]
    pub fn fragment_on_ray(
        &self,
        items: &[RenderItem<'_>],
        i: usize,
        d: [f64; 3],
    ) -> Option<Fragment> {
        let it = *self.item.get(i)?;
        if it == NO_ITEM {
            return None;
        }
        let item = it as usize;
        let face = *items
            .get(item)?
            .mesh
            .faces
            .get(*self.face.get(i)? as usize)?;
        let cam = self.cam_vertices.get(item)?;
        let p0 = *cam.get(face[0] as usize)?;
        let p1 = *cam.get(face[1] as usize)?;
        let p2 = *cam.get(face[2] as usize)?;
        let e1 = sub(p1, p0);
        let e2 = sub(p2, p0);
        // Moller-Trumbore with the ray origin at the camera centre.
        let pv = cross(d, e2);
        let det = dot(e1, pv);
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let inv = 1.0 / det;
        let tv = [-p0[0], -p0[1], -p0[2]];
        let b1 = dot(tv, pv) * inv;
        let qv = cross(tv, e1);
        let b2 = dot(d, qv) * inv;
        let b0 = 1.0 - b1 - b2;
        Some(Fragment {
            item,
            face,
            weights: [b0 as f32, b1 as f32, b2 as f32],
            weights_f64: [b0, b1, b2],
        })
    }
}

/// The x and y components of the rays through the pixel centres: `(u + 0.5 - cx) / fx` for
/// every column u and `(v + 0.5 - cy) / fy` for every row v (the ray is `[x, y, 1]`).
pub fn pixel_rays(camera: &Camera) -> (Vec<f64>, Vec<f64>) {
    let xs = (0..camera.width)
        .map(|u| (u as f64 + 0.5 - camera.intrinsics.cx) / camera.intrinsics.fx)
        .collect();
    let ys = (0..camera.height)
        .map(|v| (v as f64 + 0.5 - camera.intrinsics.cy) / camera.intrinsics.fy)
        .collect();
    (xs, ys)
}

#[inline]
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Scratch silhouette canvas of 3W x 3H (offset W, H), reused between items.
struct Canvas {
    w3: usize,
    ox: i64,
    oy: i64,
    data: Vec<u8>,
}

/// A vertex in screen space: fixed-point position (1/256 px; |x|, |y| < 2^31 because projected
/// positions beyond [`MAX_SCREEN_PX`] are dropped). `x == i32::MIN` marks a vertex that is too
/// near the camera or too far off screen (its triangles are dropped). 8 bytes, so that the face
/// pass over a large mesh touches few cache lines; 1/z is kept apart.
#[derive(Clone, Copy, Debug)]
struct ScreenVertex {
    x: i32,
    y: i32,
}

const DROPPED: i32 = i32::MIN;
const DROPPED_VERTEX: ScreenVertex = ScreenVertex {
    x: DROPPED,
    y: DROPPED,
};

/// Rasterises the items in order into one frame (nearest surface wins; ties keep the earlier
/// item). Items drawn later never change earlier silhouettes.
pub fn rasterize(camera: &Camera, items: &[RenderItem<'_>]) -> Frame {
    let (w, h) = (camera.width, camera.height);
    let n = w * h;
    // Buffers of a recycled frame (warm memory, no page faults): 1/z and items are reset, only
    // in the box that frame drew in when the size is the same (outside it they hold the reset
    // values already); faces are read only where an item is set, which writes the face too, so
    // they are not cleared.
    let (mut inv_z, mut item, mut face, drawn) =
        FRAME_BUFFERS.with(|b| std::mem::take(&mut *b.borrow_mut()));
    match drawn {
        Some((dw, dh, covered)) if dw == w && dh == h && inv_z.len() == n && item.len() == n => {
            if let Some([u0, v0, u1, v1]) = covered {
                for v in v0..=v1 {
                    inv_z[v * w + u0..=v * w + u1].fill(0.0);
                    item[v * w + u0..=v * w + u1].fill(NO_ITEM);
                }
            }
        }
        _ => {
            inv_z.clear();
            inv_z.resize(n, 0.0);
            item.clear();
            item.resize(n, NO_ITEM);
        }
    }
    if face.len() != n {
        face.clear();
        face.resize(n, 0);
    }
    let mut frame = Frame {
        width: w,
        height: h,
        inv_z,
        item,
        face,
        cam_vertices: Vec::with_capacity(items.len()),
        silhouettes: Vec::with_capacity(items.len()),
        covered: None,
    };
    let need_canvas = items.iter().any(|it| it.silhouette);
    // The canvas comes back all zero (each silhouette clears what it set), so it is kept per
    // thread and reused; one that is missing (first use, or lost to a panic) or of another size
    // is made afresh.
    let mut data = if need_canvas {
        CANVAS.with(|c| std::mem::take(&mut *c.borrow_mut()))
    } else {
        Vec::new()
    };
    if need_canvas && data.len() != 9 * n {
        data = vec![0u8; 9 * n];
    }
    let mut canvas = Canvas {
        w3: 3 * w,
        ox: w as i64,
        oy: h as i64,
        data,
    };
    let (mut screen, mut inv_z, mut kept) = SCRATCH.with(|s| std::mem::take(&mut *s.borrow_mut()));
    for (index, it) in items.iter().enumerate().take(NO_ITEM as usize) {
        let mesh = it.mesh;
        let mut cam = Vec::with_capacity(mesh.positions.len());
        screen.clear();
        cam.extend(mesh.positions.iter().map(|p| {
            it.pose
                .transform([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
        }));
        // Projection, branch-free (the divisions vectorise): vertices too near the camera or
        // projected too far off screen are dropped afterwards.
        screen.extend(cam.iter().map(|&c| {
            let uv = camera.project(c);
            let usable =
                c[2] >= NEAR_MM && uv[0].abs() < MAX_SCREEN_PX && uv[1].abs() < MAX_SCREEN_PX;
            let sv = ScreenVertex {
                x: fixed_round(uv[0] * SUBPIXEL) as i32,
                y: fixed_round(uv[1] * SUBPIXEL) as i32,
            };
            if usable { sv } else { DROPPED_VERTEX }
        }));
        // The sentinel for vertex indices past the list (a mesh with bad indices drops those
        // faces instead of reading out of bounds).
        screen.push(DROPPED_VERTEX);
        inv_z.clear();
        inv_z.extend(cam.iter().map(|c| (1.0 / c[2]) as f32));
        let raster = if it.silhouette {
            raster_faces::<true>
        } else {
            raster_faces::<false>
        };
        let touched = raster(
            mesh,
            (&screen, &inv_z),
            &mut kept,
            index as u16,
            (w, h),
            &mut frame,
            &mut canvas,
        );
        // the touched box (faces that covered a pixel centre, on the canvas too) clipped to
        // the image bounds every z-buffer write of the item
        let (u0, v0) = (touched.0.max(0), touched.1.max(0));
        let (u1, v1) = (touched.2.min(w as i64 - 1), touched.3.min(h as i64 - 1));
        if u0 <= u1 && v0 <= v1 {
            let b = [u0 as usize, v0 as usize, u1 as usize, v1 as usize];
            frame.covered = Some(match frame.covered {
                None => b,
                Some(c) => [
                    c[0].min(b[0]),
                    c[1].min(b[1]),
                    c[2].max(b[2]),
                    c[3].max(b[3]),
                ],
            });
        }
        let sil = if it.silhouette {
            Some(collect_silhouette(&mut canvas, touched, w, h))
        } else {
            None
        };
        frame.silhouettes.push(sil);
        frame.cam_vertices.push(cam);
    }
    if need_canvas {
        CANVAS.with(|c| *c.borrow_mut() = canvas.data);
    }
    SCRATCH.with(|s| *s.borrow_mut() = (screen, inv_z, kept));
    frame
}

impl Frame {
    /// Hands the frame's per-pixel buffers back to this thread's [`rasterize`], which reuses
    /// them for its next frame (optional: without it the next frame allocates afresh). The next
    /// frame resets `inv_z` and `item` only inside [`Frame::covered`]: a caller that changed them
    /// outside it must have written the reset values (0 and [`NO_ITEM`]) there, as the occluders
    /// of the scene do.
    pub fn recycle(self) {
        let drawn = Some((self.width, self.height, self.covered));
        FRAME_BUFFERS.with(|b| *b.borrow_mut() = (self.inv_z, self.item, self.face, drawn));
    }
}

thread_local! {
    /// Per-pixel buffers of a recycled [`Frame`] (1/z, item, face) and the (width, height,
    /// covered box) they were drawn with, reused per thread.
    #[allow(clippy::type_complexity)]
    static FRAME_BUFFERS: std::cell::RefCell<(
        Vec<f32>,
        Vec<u16>,
        Vec<u32>,
        Option<(usize, usize, Option<[usize; 4]>)>,
    )> = const { std::cell::RefCell::new((Vec::new(), Vec::new(), Vec::new(), None)) };
    /// The all-zero 3x silhouette canvas of [`rasterize`], reused per thread.
    static CANVAS: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
    /// Per-item scratch of [`rasterize`] (screen vertices, their 1/z, kept faces), reused per
    /// thread.
    #[allow(clippy::type_complexity)]
    static SCRATCH: std::cell::RefCell<(Vec<ScreenVertex>, Vec<f32>, Vec<u32>)> =
        const { std::cell::RefCell::new((Vec::new(), Vec::new(), Vec::new())) };
}

/// The pixel box (u0, v0, u1, v1) of the centres u*256+128, v*256+128 that lie in the fixed-point
/// bounding box of a triangle, clipped to the region [rx0, rx1) x [ry0, ry1) (empty when
/// u0 > u1 or v0 > v1).
#[inline(always)]
fn pixel_box(
    [(x0, y0), (x1, y1), (x2, y2)]: [(i64, i64); 3],
    (rx0, ry0, rx1, ry1): (i64, i64, i64, i64),
) -> (i64, i64, i64, i64) {
    let (minx, maxx) = (x0.min(x1).min(x2), x0.max(x1).max(x2));
    let (miny, maxy) = (y0.min(y1).min(y2), y0.max(y1).max(y2));
    let u0 = (minx - HALF + (1 << SUBPIXEL_BITS) - 1) >> SUBPIXEL_BITS;
    let u1 = (maxx - HALF) >> SUBPIXEL_BITS;
    let v0 = (miny - HALF + (1 << SUBPIXEL_BITS) - 1) >> SUBPIXEL_BITS;
    let v1 = (maxy - HALF) >> SUBPIXEL_BITS;
    (u0.max(rx0), v0.max(ry0), u1.min(rx1 - 1), v1.min(ry1 - 1))
}

/// Faces per block of the culling pass.
const CULL_BLOCK: usize = 256;

crate::cpu::avx2_or_baseline! {
    /// Whether each face can cover a pixel centre: its vertices usable, non-degenerate,
    /// front-facing (or two-sided), a non-empty pixel box in `region`. Branch-free, in i32 but
    /// for the area (exact for usable vertices, |x|, |y| < 2^28 in 1/256 px: their differences
    /// fit in i32 and the products in i64; with a dropped vertex the numbers are garbage and the
    /// face is not kept). A vertex index past the screen list reads its last entry, the dropped
    /// sentinel that [`rasterize`] appends.
    fn face_flags(
        faces: &[[u32; 3]],
        screen: &[ScreenVertex],
        cull_back_faces: bool,
        region: (i32, i32, i32, i32),
        out: &mut [bool],
    ) {
        let (rx0, ry0, rx1, ry1) = region;
        let last = screen.len().saturating_sub(1);
        let Some(&sentinel) = screen.get(last) else {
            out.iter_mut().for_each(|o| *o = false);
            return;
        };
        let vertex = |k: u32| *screen.get((k as usize).min(last)).unwrap_or(&sentinel);
        for (f, o) in faces.iter().zip(out.iter_mut()) {
            let (s0, s1, s2) = (vertex(f[0]), vertex(f[1]), vertex(f[2]));
            let usable = (s0.x != DROPPED) & (s1.x != DROPPED) & (s2.x != DROPPED);
            let (dx1, dy1) = (s1.x.wrapping_sub(s0.x), s1.y.wrapping_sub(s0.y));
            let (dx2, dy2) = (s2.x.wrapping_sub(s0.x), s2.y.wrapping_sub(s0.y));
            let area = i64::from(dx1) * i64::from(dy2) - i64::from(dx2) * i64::from(dy1);
            // With y down, a counter-clockwise (outward) face seen from the front has area < 0.
            let facing = (area < 0) | (!cull_back_faces & (area != 0));
            // `pixel_box` in i32: the centres u * 256 + 128 within [min x, max x].
            let (minx, maxx) = (s0.x.min(s1.x).min(s2.x), s0.x.max(s1.x).max(s2.x));
            let (miny, maxy) = (s0.y.min(s1.y).min(s2.y), s0.y.max(s1.y).max(s2.y));
            let half = HALF as i32;
            let step = (1i32 << SUBPIXEL_BITS) - 1;
            let u0 = (minx.wrapping_sub(half).wrapping_add(step) >> SUBPIXEL_BITS).max(rx0);
            let u1 = (maxx.wrapping_sub(half) >> SUBPIXEL_BITS).min(rx1 - 1);
            let v0 = (miny.wrapping_sub(half).wrapping_add(step) >> SUBPIXEL_BITS).max(ry0);
            let v1 = (maxy.wrapping_sub(half) >> SUBPIXEL_BITS).min(ry1 - 1);
            *o = usable & facing & (u0 <= u1) & (v0 <= v1);
        }
    }
}

/// Rasterises the faces of one item into the frame (and, with `SIL`, its silhouette into the
/// 3x canvas). Returns the box (u0, v0, u1, v1) of the triangles that covered a pixel.
///
/// First a branch-free pass lists the faces that can cover a pixel centre (both vertices
/// usable, non-degenerate, front-facing or two-sided, non-empty pixel box): most faces of a
/// detailed mesh are culled or smaller than a pixel, and deciding that without branches avoids
/// a misprediction per face. Then the listed faces are rasterised in order.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn raster_faces<const SIL: bool>(
    mesh: &Mesh,
    (screen, inv_z): (&[ScreenVertex], &[f32]),
    kept: &mut Vec<u32>,
    index: u16,
    (w, h): (usize, usize),
    frame: &mut Frame,
    canvas: &mut Canvas,
) -> (i64, i64, i64, i64) {
    // Region of pixels this item may touch: the 3x canvas for silhouettes, else the image.
    let region = if SIL {
        (-(w as i64), -(h as i64), 2 * w as i64, 2 * h as i64)
    } else {
        (0, 0, w as i64, h as i64)
    };
    let (wi, hi) = (w as i64, h as i64);
    let vertex = |k: u32| *screen.get(k as usize).unwrap_or(&DROPPED_VERTEX);
    // Pass 1 (branch-free). Wrapping arithmetic: with a dropped vertex the numbers are garbage
    // (and the face is not kept); with usable ones nothing overflows (|x|, |y| < 2^28).
    // The list is written at `nk` for every face and kept or not: it only grows (never cleared
    // or shortened, so its memory is not zeroed again per item).
    if kept.len() < mesh.faces.len() {
        kept.resize(mesh.faces.len(), 0);
    }
    let mut nk = 0usize;
    // The flags of a block of faces in one loop without a carried dependency (it vectorises,
    // with AVX2 where the CPU has it), then the block's kept faces appended.
    let region32 = (
        region.0 as i32,
        region.1 as i32,
        region.2 as i32,
        region.3 as i32,
    );
    let mut flags = [false; CULL_BLOCK];
    for (b, block) in mesh.faces.chunks(CULL_BLOCK).enumerate() {
        let flags = &mut flags[..block.len()];
        face_flags(block, screen, mesh.cull_back_faces, region32, flags);
        for (j, &keep) in flags.iter().enumerate() {
            if let Some(slot) = kept.get_mut(nk) {
                *slot = (b * CULL_BLOCK + j) as u32;
            }
            nk += usize::from(keep);
        }
    }
    // Pass 2: the listed faces, in order.
    let mut touched = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
    for &fi in kept.get(..nk).unwrap_or_default() {
        let Some(f) = mesh.faces.get(fi as usize) else {
            continue;
        };
        let (s0, s1, s2) = (vertex(f[0]), vertex(f[1]), vertex(f[2]));
        let (x0, y0) = (i64::from(s0.x), i64::from(s0.y));
        let (x1, y1) = (i64::from(s1.x), i64::from(s1.y));
        let (x2, y2) = (i64::from(s2.x), i64::from(s2.y));
        let area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0);
        let swapped = area < 0;
        let (i1, i2, x1, y1, x2, y2) = if swapped {
            (f[2], f[1], x2, y2, x1, y1)
        } else {
            (f[1], f[2], x1, y1, x2, y2)
        };
        let area = area.abs();
        let (u0, v0, u1, v1) = pixel_box([(x0, y0), (x1, y1), (x2, y2)], region);
        let inv_area = 1.0 / area as f32;
        let z = |k: u32| inv_z.get(k as usize).copied().unwrap_or(0.0);
        let (w0, w1, w2) = (z(f[0]), z(i1), z(i2));
        // Edge functions E_ab(p) = (bx - ax)(py - ay) - (by - ay)(px - ax), at the centre of
        // pixel (u0, v): all >= 0 inside (area > 0 after the swap).
        let px0 = (u0 << SUBPIXEL_BITS) + HALF;
        let step = 1i64 << SUBPIXEL_BITS;
        let e12_dx = -(y2 - y1) * step;
        let e20_dx = -(y0 - y2) * step;
        let e01_dx = -(y1 - y0) * step;
        // Columns of the box inside the image (the z-buffer part).
        let (iu0, iu1) = (u0.max(0), u1.min(wi - 1));
        let mut row_touched = false;
        for v in v0..v1 + 1 {
            let py = (v << SUBPIXEL_BITS) + HALF;
            let mut e12 = (x2 - x1) * (py - y1) - (y2 - y1) * (px0 - x1);
            let mut e20 = (x0 - x2) * (py - y2) - (y0 - y2) * (px0 - x2);
            let mut e01 = (x1 - x0) * (py - y0) - (y1 - y0) * (px0 - x0);
            let in_rows = v >= 0 && v < hi;
            let crow = if SIL {
                (v + canvas.oy) as usize * canvas.w3
            } else {
                0
            };
            let zrow = if in_rows { v as usize * w } else { 0 };
            for u in u0..u1 + 1 {
                if e12 >= 0 && e20 >= 0 && e01 >= 0 {
                    row_touched = true;
                    if SIL && let Some(c) = canvas.data.get_mut(crow + (u + canvas.ox) as usize) {
                        *c = 1;
                    }
                    if in_rows && u >= iu0 && u <= iu1 {
                        let l0 = e12 as f32 * inv_area;
                        let l1 = e20 as f32 * inv_area;
                        let l2 = e01 as f32 * inv_area;
                        let iz = l0 * w0 + l1 * w1 + l2 * w2;
                        let pi = zrow + u as usize;
                        if let Some(z) = frame.inv_z.get_mut(pi)
                            && iz > *z
                        {
                            *z = iz;
                            frame.item[pi] = index;
                            frame.face[pi] = fi;
                        }
                    }
                }
                e12 += e12_dx;
                e20 += e20_dx;
                e01 += e01_dx;
            }
        }
        if row_touched {
            touched.0 = touched.0.min(u0);
            touched.1 = touched.1.min(v0);
            touched.2 = touched.2.max(u1);
            touched.3 = touched.3.max(v1);
        }
    }
    touched
}

/// Counts and clears the canvas region an item touched; returns its silhouette.
fn collect_silhouette(
    canvas: &mut Canvas,
    touched: (i64, i64, i64, i64),
    w: usize,
    h: usize,
) -> Silhouette {
    let mut mask = BoxImage::zeros(w, h, touched.0, touched.1, touched.2, touched.3);
    let mut all = 0u64;
    let mut valid = 0u64;
    let (mut bx0, mut by0, mut bx1, mut by1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
    if touched.0 <= touched.2 {
        for v in touched.1..=touched.3 {
            let row = (v + canvas.oy) as usize * canvas.w3;
            let lo = row + (touched.0 + canvas.ox) as usize;
            let hi = row + (touched.2 + canvas.ox) as usize;
            let Some(cells) = canvas.data.get_mut(lo..=hi) else {
                continue;
            };
            let in_rows = v >= 0 && (v as usize) < h;
            for (u, c) in (touched.0..).zip(cells.iter_mut()) {
                if *c != 0 {
                    *c = 0;
                    all += 1;
                    bx0 = bx0.min(u);
                    by0 = by0.min(v);
                    bx1 = bx1.max(u);
                    by1 = by1.max(v);
                    if in_rows && u >= 0 && (u as usize) < w {
                        valid += 1;
                        if let Some(i) = mask.index(u as usize, v as usize) {
                            mask.data[i] = 255;
                        }
                    }
                }
            }
        }
    }
    let bbox_obj = if all > 0 {
        [bx0, by0, bx1 - bx0, by1 - by0]
    } else {
        [-1, -1, -1, -1]
    };
    Silhouette {
        mask,
        px_count_all: all,
        px_count_valid: valid,
        bbox_obj,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
pub(crate) mod tests {
    use super::*;

    /// `fixed_round` is the truncating cast it replaced, on random screen positions (x 256, up
    /// to the largest usable ones), on the halves and their neighbouring doubles, and on
    /// integers.
    #[test]
    fn fixed_round_is_the_truncating_cast() {
        const OFF: f64 = (1u64 << 40) as f64;
        let cast = |x: f64| (x + 0.5 + OFF) as i64 - (1i64 << 40);
        let mut rng = crate::rng::Rng::new(17);
        let mut xs = std::vec::Vec::new();
        for _ in 0..200_000 {
            xs.push((rng.f64() - 0.5) * 2.0 * MAX_SCREEN_PX * SUBPIXEL);
            xs.push((rng.f64() - 0.5) * 2000.0);
        }
        for i in -3000i64..3000 {
            let h = i as f64 + 0.5;
            xs.extend([
                h,
                h.next_up(),
                h.next_down(),
                i as f64,
                (i as f64).next_down(),
            ]);
        }
        for x in xs {
            assert_eq!(fixed_round(x), cast(x), "{x}");
        }
    }

    /// The culling flags (i32, vectorised, both CPU paths) against the i64 arithmetic of the
    /// drawing pass (`pixel_box` and the edge area) on random faces: sub-pixel, large, off the
    /// region, degenerate, both windings, dropped vertices and indices past the vertex list.
    #[test]
    fn culling_flags_match_the_i64_face_tests() {
        let mut rng = crate::rng::Rng::new(17);
        let mut screen: Vec<ScreenVertex> = (0..600)
            .map(|k| {
                if k % 37 == 0 {
                    return DROPPED_VERTEX;
                }
                // Mostly near the image, some far out (up to 2^27 in 1/256 px).
                let span = if k % 5 == 0 { 1i64 << 27 } else { 800 * 256 };
                let c = |r: &mut crate::rng::Rng| (r.below(2 * span as usize) as i64 - span) as i32;
                ScreenVertex {
                    x: c(&mut rng),
                    y: c(&mut rng),
                }
            })
            .collect();
        // Tiny faces around one vertex (sub-pixel and pixel-sized).
        for k in 0..200 {
            let b = screen[(3 * k) % 599];
            let jitter = |r: &mut crate::rng::Rng| r.below(600) as i32 - 300;
            if b.x != DROPPED {
                screen[(3 * k + 1) % 599] = ScreenVertex {
                    x: b.x + jitter(&mut rng),
                    y: b.y + jitter(&mut rng),
                };
            }
        }
        screen.push(DROPPED_VERTEX);
        let n = screen.len() as u32;
        let faces: Vec<[u32; 3]> = (0..3000u32)
            .map(|f| {
                let v = |r: &mut crate::rng::Rng| r.below(n as usize + 3) as u32;
                if f % 3 == 0 {
                    let a = (3 * (f / 3)) % 599;
                    [a, a + 1, v(&mut rng)]
                } else if f % 50 == 1 {
                    [f % 599, f % 599, (f + 1) % 599]
                } else {
                    [v(&mut rng), v(&mut rng), v(&mut rng)]
                }
            })
            .collect();
        let (w, h) = (640i64, 480i64);
        for region in [(0, 0, w, h), (-w, -h, 2 * w, 2 * h)] {
            for cull in [true, false] {
                let r32 = (
                    region.0 as i32,
                    region.1 as i32,
                    region.2 as i32,
                    region.3 as i32,
                );
                for baseline in [false, true] {
                    crate::cpu::force_baseline(baseline);
                    let mut got = vec![false; faces.len()];
                    face_flags(&faces, &screen, cull, r32, &mut got);
                    crate::cpu::force_baseline(false);
                    let mut kept = 0;
                    for (f, &g) in faces.iter().zip(&got) {
                        let sv = |k: u32| *screen.get(k as usize).unwrap_or(&DROPPED_VERTEX);
                        let s = [sv(f[0]), sv(f[1]), sv(f[2])];
                        let usable = s.iter().all(|v| v.x != DROPPED);
                        let p = s.map(|v| (i64::from(v.x), i64::from(v.y)));
                        let area = (p[1].0 - p[0].0) * (p[2].1 - p[0].1)
                            - (p[2].0 - p[0].0) * (p[1].1 - p[0].1);
                        let facing = area < 0 || (!cull && area != 0);
                        let (u0, v0, u1, v1) = pixel_box(p, region);
                        let want = usable && facing && u0 <= u1 && v0 <= v1;
                        assert_eq!(g, want, "face {f:?} {s:?} region {region:?} cull {cull}");
                        kept += usize::from(want);
                    }
                    assert!(kept > 100, "the faces exercise the kept case ({kept})");
                }
            }
        }
    }

    /// Rotation from Euler angles (radians, Z * Y * X), for test poses.
    pub(crate) fn euler(ax: f64, ay: f64, az: f64) -> [[f64; 3]; 3] {
        let (cx, sx) = (ax.cos(), ax.sin());
        let (cy, sy) = (ay.cos(), ay.sin());
        let (cz, sz) = (az.cos(), az.sin());
        let rx = [[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]];
        let ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]];
        let rz = [[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]];
        let mul = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
            let mut m = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
                }
            }
            m
        };
        mul(rz, mul(ry, rx))
    }

    /// Convex hull (counter-clockwise in x-right / y-down pixel coordinates is irrelevant: the
    /// distance test below uses |cross|) of 2D points, Andrew's monotone chain.
    pub(crate) fn hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
        pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
            (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
        };
        let mut lower: Vec<[f64; 2]> = Vec::new();
        for &p in &pts {
            while lower.len() >= 2
                && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0
            {
                lower.pop();
            }
            lower.push(p);
        }
        let mut upper: Vec<[f64; 2]> = Vec::new();
        for &p in pts.iter().rev() {
            while upper.len() >= 2
                && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0
            {
                upper.pop();
            }
            upper.push(p);
        }
        lower.pop();
        upper.pop();
        lower.extend(upper);
        lower
    }

    /// Signed distance (px) of a point to a counter-clockwise (math orientation) convex polygon:
    /// > 0 inside.
    pub(crate) fn hull_distance(h: &[[f64; 2]], p: [f64; 2]) -> f64 {
        let mut d = f64::INFINITY;
        for i in 0..h.len() {
            let a = h[i];
            let b = h[(i + 1) % h.len()];
            let e = [b[0] - a[0], b[1] - a[1]];
            let len = (e[0] * e[0] + e[1] * e[1]).sqrt();
            let c = (e[0] * (p[1] - a[1]) - e[1] * (p[0] - a[0])) / len;
            d = d.min(c);
        }
        d
    }

    /// The analytic silhouette of a cube: (hull of the projected corners).
    pub(crate) fn cube_hull(cam: &Camera, pose: &Pose, side: f64) -> Vec<[f64; 2]> {
        let h = 0.5 * side;
        let mut pts = Vec::new();
        for x in [-h, h] {
            for y in [-h, h] {
                for z in [-h, h] {
                    pts.push(cam.project(pose.transform([x, y, z])));
                }
            }
        }
        hull(pts)
    }

    /// Ray / cube intersection in the model frame: the first surface point seen at a pixel.
    pub(crate) fn cube_hit(
        cam: &Camera,
        pose: &Pose,
        side: f64,
        u: f64,
        v: f64,
    ) -> Option<[f64; 3]> {
        let d = [
            (u - cam.intrinsics.cx) / cam.intrinsics.fx,
            (v - cam.intrinsics.cy) / cam.intrinsics.fy,
            1.0,
        ];
        let r = pose.rotation;
        // Model frame: o = R^T (-t), dir = R^T d.
        let rt = |x: [f64; 3]| {
            [
                r[0][0] * x[0] + r[1][0] * x[1] + r[2][0] * x[2],
                r[0][1] * x[0] + r[1][1] * x[1] + r[2][1] * x[2],
                r[0][2] * x[0] + r[1][2] * x[1] + r[2][2] * x[2],
            ]
        };
        let o = rt([
            -pose.translation_mm[0],
            -pose.translation_mm[1],
            -pose.translation_mm[2],
        ]);
        let dir = rt(d);
        let h = 0.5 * side;
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..3 {
            let a = (-h - o[i]) / dir[i];
            let b = (h - o[i]) / dir[i];
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        (t0 <= t1 && t0 > 0.0).then(|| [o[0] + t0 * dir[0], o[1] + t0 * dir[1], o[2] + t0 * dir[2]])
    }

    #[test]
    fn cube_mask_box_and_surface_points_match_the_analytic_projection() {
        let cam = Camera::lmo();
        let side = 100.0;
        let mesh = Mesh::cube(side as f32, [0.5; 3]);
        let pose = Pose {
            rotation: euler(0.4, -0.7, 0.3),
            translation_mm: [30.0, -20.0, 700.0],
        };
        let items = [RenderItem {
            mesh: &mesh,
            pose,
            silhouette: true,
        }];
        let frame = rasterize(&cam, &items);
        let sil = frame.silhouettes[0].as_ref().unwrap();
        let h = cube_hull(&cam, &pose, side);
        let (w, hh) = (cam.width, cam.height);
        let mut inside_count = 0u64;
        let mut band = 0u64;
        // Box of the pixel centres inside the analytic silhouette.
        let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for v in 0..hh {
            for u in 0..w {
                let c = [u as f64 + 0.5, v as f64 + 0.5];
                let d = hull_distance(&h, c);
                let m = sil.mask.pixel(u, v) != 0;
                let visible = frame.item[v * w + u] != NO_ITEM;
                assert_eq!(m, visible, "full mask and z-buffer disagree at ({u}, {v})");
                if visible {
                    let [cu0, cv0, cu1, cv1] = frame.covered.unwrap();
                    assert!((cu0..=cu1).contains(&u) && (cv0..=cv1).contains(&v));
                }
                if d > 0.01 {
                    assert!(
                        m,
                        "({u}, {v}) is {d} px inside the hull but not in the mask"
                    );
                } else if d < -0.01 {
                    assert!(
                        !m,
                        "({u}, {v}) is {} px outside the hull but in the mask",
                        -d
                    );
                } else {
                    band += 1;
                }
                if d > 0.0 {
                    inside_count += 1;
                    x0 = x0.min(u as i64);
                    y0 = y0.min(v as i64);
                    x1 = x1.max(u as i64);
                    y1 = y1.max(v as i64);
                }
                // Coord: the ray through the pixel centre hits the cube where the renderer says.
                if m {
                    let fr = frame.fragment(&cam, &items, v * w + u).unwrap();
                    let f = fr.face;
                    let mut p = [0.0f64; 3];
                    for (k, wk) in fr.weights_f64.iter().enumerate() {
                        for (i, pi) in p.iter_mut().enumerate() {
                            *pi += wk * f64::from(mesh.positions[f[k] as usize][i]);
                        }
                    }
                    let want = cube_hit(&cam, &pose, side, c[0], c[1]);
                    if d > 0.01 {
                        let want = want.unwrap();
                        for i in 0..3 {
                            // 16-bit quantisation of a 100 mm box is 0.0015 mm.
                            assert!(
                                (p[i] - want[i]).abs() < 1e-3,
                                "({u}, {v}): surface point {p:?}, analytic {want:?}"
                            );
                        }
                    }
                }
            }
        }
        // The mask area is the analytic count up to the pixels on the outline.
        let diff = (sil.px_count_all as i64 - inside_count as i64).unsigned_abs();
        assert!(
            diff <= band,
            "area {} vs analytic {inside_count}",
            sil.px_count_all
        );
        assert_eq!(sil.px_count_all, sil.px_count_valid);
        // BOP box: [min, min, max - min, max - min] of pixel indices.
        let b = sil.bbox_obj;
        assert!((b[0] - x0).abs() <= 1, "{b:?} vs x0 {x0}");
        assert!((b[1] - y0).abs() <= 1, "{b:?} vs y0 {y0}");
        assert!((b[0] + b[2] - x1).abs() <= 1, "{b:?} vs x1 {x1}");
        assert!((b[1] + b[3] - y1).abs() <= 1, "{b:?} vs y1 {y1}");
    }

    #[test]
    fn truncated_cube_counts_pixels_outside_the_image_and_near_cube_occludes() {
        let cam = Camera::lmo();
        let mesh = Mesh::cube(100.0, [0.5; 3]);
        // Centre near the left border: half of it is outside.
        let far = Pose {
            rotation: euler(0.1, 0.2, 0.3),
            translation_mm: [-(cam.intrinsics.cx / cam.intrinsics.fx) * 800.0, 0.0, 800.0],
        };
        let near = Pose {
            rotation: euler(0.0, 0.0, 0.0),
            translation_mm: [
                -(cam.intrinsics.cx / cam.intrinsics.fx) * 400.0 + 20.0,
                10.0,
                400.0,
            ],
        };
        let items = [
            RenderItem {
                mesh: &mesh,
                pose: far,
                silhouette: true,
            },
            RenderItem {
                mesh: &mesh,
                pose: near,
                silhouette: true,
            },
        ];
        let frame = rasterize(&cam, &items);
        let s0 = frame.silhouettes[0].as_ref().unwrap();
        assert!(s0.px_count_all > s0.px_count_valid + 1000, "{s0:?}");
        assert!(s0.bbox_obj[0] < 0);
        // The far cube alone would cover the whole in-image part of its silhouette; the near one
        // hides some of it.
        let visible0 = frame.item.iter().filter(|&&i| i == 0).count() as u64;
        assert!(visible0 < s0.px_count_valid);
        let hidden = (0..frame.item.len())
            .filter(|&i| s0.mask.at(i) != 0 && frame.item[i] == 1)
            .count() as u64;
        assert_eq!(visible0 + hidden, s0.px_count_valid);
        // a truncated object's drawn pixels lie in the covered box, which stays in the image
        let [cu0, cv0, cu1, cv1] = frame.covered.unwrap();
        assert!(cu1 < cam.width && cv1 < cam.height && cu0 == 0);
        for (i, &it) in frame.item.iter().enumerate() {
            let (u, v) = (i % cam.width, i / cam.width);
            if it != NO_ITEM {
                assert!((cu0..=cu1).contains(&u) && (cv0..=cv1).contains(&v));
            }
        }
    }
}

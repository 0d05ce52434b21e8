//! One training sample of each net, built as `sccn_train/data.py` builds it, with the core's
//! contour ([`sccn_core::contour::contour_map`]), crop ([`sccn_core::crop::crop_for_colorcode`])
//! and colour-code encoder ([`ColorCodeSpec::encode`]).
//!
//! Segmentation frame (net input at 1 / `downscale` of the camera image):
//! a `(h d) x (w d)` window of the frame (augmented: a random homography, RGB bilinear, labels
//! nearest, then the photometric group; else the centred window) -> SPEC 1 contour map of the
//! window's RGB -> RGB averaged over `d x d` blocks as `x / 127.5 - 1`, the contour max-pooled,
//! labels by block majority (ties to the lower class) -> input `(4, h, w)` f32, labels `(h, w)`
//! (0 background, `k` = the k-th object of the list).
//!
//! Colour-code crop: a window around the instance's visible box (`0.3 max(w, h) + 16` px on
//! each side, the origin aligned to the probability downscale `d`) -> augmented: a homography
//! of the window (half of the samples), an occluder over the object (with `occluder_p`; a window
//! of another frame or a flat colour with noise; mask and targets cleared under it), the
//! photometric group -> contour map of the window -> box = visible box (augmented: jittered by
//! -5..15 % + 0..8 px per side; else one 8-px cell of margin) snapped outward to the 8-px grid
//! of the image and clipped to the window -> the core's SPEC 4 crop of the RGB, the contour and
//! the probability planes (`d x d` block means of the visible mask, thresholded and noised when
//! augmenting, at the resolution of the segmentation net) -> targets by SPEC 6 at the crop
//! pixels (nearest): codes clipped to [0, 1] and signs on the visible mask, 0 elsewhere.
//! With several objects, the tensor carries one probability plane per object after the target's
//! (the target's own is its plane again, the others the union of that object's other instances).
//!
//! Length: the module is about 680 lines; the rest of the file is its unit tests, kept
//! beside the private items they check.

use std::sync::Arc;

use sccn_core::colorcode::ColorCodeSpec;
use sccn_core::contour::{ContourParams, contour_map};
use sccn_core::crop::{CROP_BASE_CHANNELS, CropParams, CropSources, crop_for_colorcode};
use sccn_core::image::{GrayView, GrayViewMut, PlanarF32View, PlanarF32ViewMut, Rgb8View};
use sccn_core::mask::ObjectBox;
use sccn_synth::rng::Rng;

use crate::SamplerError;
use crate::augment::{self, HomographyRange, Scratch};
use crate::dataset::{DecodedFrame, ModelBox};

/// What the colour-code samples need besides the frame: the object list, each object's code and
/// model box, the contour threshold and the crop geometry.
#[derive(Debug, Clone)]
pub struct CcSettings {
    /// Object ids in class order.
    pub obj_ids: Vec<u32>,
    /// Colour-code spec per object (same order).
    pub specs: Vec<ColorCodeSpec>,
    /// Model box per object (the coord PNGs' quantisation box).
    pub boxes: Vec<ModelBox>,
    /// Contour threshold T.
    pub contour_threshold: u32,
    /// Crop side S.
    pub crop: usize,
    /// Downscale of the probability planes (the segmentation net's).
    pub prob_downscale: usize,
    /// Augment (training) or not (export calibration, tests).
    pub augment: bool,
    /// Chance of an occluder when augmenting.
    pub occluder_p: f64,
    /// Saturation factor range of the background (pixels outside every object), drawn per
    /// sample when augmenting ([`augment::desaturate_background`]); `(1, 1)` leaves it (and draws
    /// nothing, so the samples keep their bits).
    pub background_saturation: (f64, f64),
    /// Standard deviation range (grey levels) of the grey noise added to the background, drawn
    /// per sample when augmenting ([`augment::add_background_noise`]); `(0, 0)` adds none (and
    /// draws nothing).
    pub background_noise: (f64, f64),
}

impl CcSettings {
    /// Input channels of the colour-code net: 5, plus one per object with several objects.
    pub fn in_channels(&self) -> usize {
        CROP_BASE_CHANNELS
            + if self.obj_ids.len() > 1 {
                self.obj_ids.len()
            } else {
                0
            }
    }
}

/// What the segmentation frames need.
#[derive(Debug, Clone)]
pub struct SegSettings {
    /// Object ids in class order (class k = the k-th, 1-based).
    pub obj_ids: Vec<u32>,
    /// Contour threshold T.
    pub contour_threshold: u32,
    /// Net-resolution height of the training window.
    pub height: usize,
    /// Net-resolution width of the training window.
    pub width: usize,
    /// Image px per net px.
    pub downscale: usize,
    /// Augment (training) or not (the centred window).
    pub augment: bool,
    /// Saturation factor range of the background (pixels outside every object), drawn per
    /// sample when augmenting ([`augment::desaturate_background`]); `(1, 1)` leaves it (and draws
    /// nothing, so the samples keep their bits).
    pub background_saturation: (f64, f64),
    /// Standard deviation range (grey levels) of the grey noise added to the background, drawn
    /// per sample when augmenting ([`augment::add_background_noise`]); `(0, 0)` adds none (and
    /// draws nothing).
    pub background_noise: (f64, f64),
}

/// Output slices of one colour-code sample (planar, row-major).
#[derive(Debug)]
pub struct CcOut<'a> {
    /// Net input, `in_channels x S x S`.
    pub x: &'a mut [f32],
    /// Code targets, `3 x S x S`.
    pub cc: &'a mut [f32],
    /// Sign targets, `3 x S x S`.
    pub sym: &'a mut [f32],
    /// The contour channel again, `S x S` (the contour weighting of the code loss).
    pub contour: &'a mut [f32],
}

/// Per-thread buffers.
#[derive(Debug, Default)]
pub struct Workspace {
    rgb: Vec<u8>,
    rgb2: Vec<u8>,
    contour: Vec<u8>,
    idx: Vec<u32>,
    mask: Vec<u8>,
    others: Vec<Vec<u8>>,
    occ: Vec<u8>,
    planes: Vec<f32>,
    plane: Vec<f32>,
    labels: Vec<u8>,
    labels2: Vec<u8>,
    aug: Scratch,
}

/// Where a sample came from (for tests and pictures).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CcMeta {
    /// Window origin in the frame, px.
    pub window_origin: (usize, usize),
    /// Window size (width, height), px.
    pub window_size: (usize, usize),
    /// Crop box in window px (x0, y0, x1, y1).
    pub crop_box: (u32, u32, u32, u32),
}

/// A background parameter of one augmented sample drawn from `range`, unless the range is the
/// single value `identity` (which leaves the background, so nothing is drawn).
fn background_draw(range: (f64, f64), identity: f64, rng: &mut Rng) -> Option<f32> {
    (range != (identity, identity)).then(|| rng.range(range.0, range.1) as f32)
}

fn bad(what: impl Into<String>) -> SamplerError {
    SamplerError::Sample(what.into())
}

/// Block mean of a 0/1 mask over `d x d` blocks, `floor(w / d) x floor(h / d)` values as f32
/// (data.py's `downscale_rgb` on a float plane), then the last column and row repeated up to
/// `ceil(w / d) x ceil(h / d)`, the plane size the core's crop takes: its clamped bilinear taps
/// then read the same values as data.py's clamped ones on the floor-sized plane.
fn mask_plane(mask: &[u8], (w, h): (usize, usize), d: usize, out: &mut Vec<f32>) -> (usize, usize) {
    let (fw, fh) = (w / d, h / d);
    let (cw, ch) = (w.div_ceil(d), h.div_ceil(d));
    out.clear();
    out.resize(cw * ch, 0.0);
    let dd = (d * d) as f32;
    for by in 0..fh {
        for bx in 0..fw {
            let mut n = 0u32;
            for y in by * d..(by + 1) * d {
                for &v in &mask[y * w + bx * d..y * w + (bx + 1) * d] {
                    n += u32::from(v != 0);
                }
            }
            out[by * cw + bx] = n as f32 / dd;
        }
    }
    pad_plane(out, (fw, fh), (cw, ch));
    (cw, ch)
}

fn pad_plane(p: &mut [f32], (fw, fh): (usize, usize), (cw, ch): (usize, usize)) {
    if fw == 0 || fh == 0 {
        return;
    }
    for y in 0..fh {
        let last = p[y * cw + fw - 1];
        p[y * cw + fw..(y + 1) * cw].fill(last);
    }
    for y in fh..ch {
        p.copy_within((fh - 1) * cw..fh * cw, y * cw);
    }
}

/// The snapped box of data.py: outward to the 8-px cell grid of the image, clipped to it.
fn snap_box(b: (f64, f64, f64, f64), (w, h): (usize, usize)) -> (i64, i64, i64, i64) {
    let c = 8.0;
    let x0 = ((libm::floor(b.0 / c) * c) as i64).max(0);
    let y0 = ((libm::floor(b.1 / c) * c) as i64).max(0);
    let x1 = ((libm::ceil(b.2 / c) * c) as i64).min(w as i64);
    let y1 = ((libm::ceil(b.3 / c) * c) as i64).min(h as i64);
    (x0, y0, x1, y1)
}

/// Sets the window pixels (window origin and size `(x0, y0, w, h)` in frame px) that the
/// instance's visible mask covers.
fn paint_instance(
    out: &mut [u8],
    im: &crate::dataset::InstanceMap,
    (x0, y0, w, h): (usize, usize, usize, usize),
) {
    let (ya, yb) = (im.y0.max(y0), (im.y0 + im.height).min(y0 + h));
    let (xa, xb) = (im.x0.max(x0), (im.x0 + im.width).min(x0 + w));
    if xb <= xa || yb <= ya {
        return;
    }
    for y in ya..yb {
        let src = &im.mask[(y - im.y0) * im.width + (xa - im.x0)..][..xb.saturating_sub(xa)];
        let dst = &mut out[(y - y0) * w + (xa - x0)..][..xb.saturating_sub(xa)];
        for (o, &m) in dst.iter_mut().zip(src) {
            *o |= m;
        }
    }
}

#[inline]
fn nearest(p: f64, len: usize) -> usize {
    let f = libm::floor(p);
    if f <= 0.0 {
        0
    } else if f >= (len - 1) as f64 {
        len - 1
    } else {
        f as usize
    }
}

/// Builds one colour-code sample of instance `gt` (position in the frame's ground truth) of
/// `frame`; `textures` are frames an occluder may take its texture from (the frames in memory).
#[allow(clippy::too_many_arguments)]
pub fn build_cc(
    set: &CcSettings,
    frame: &DecodedFrame,
    gts: &[(u32, [i64; 4])],
    gt: usize,
    textures: &[Arc<DecodedFrame>],
    rng: &mut Rng,
    ws: &mut Workspace,
    out: CcOut<'_>,
) -> Result<CcMeta, SamplerError> {
    let (img_w, img_h) = (frame.width, frame.height);
    let &(obj_id, [bx, by, bw, bh]) = gts.get(gt).ok_or_else(|| bad("no such instance"))?;
    let k_obj = set
        .obj_ids
        .iter()
        .position(|&o| o == obj_id)
        .ok_or_else(|| bad(format!("object {obj_id} is not sampled")))?;
    let target = frame
        .instances
        .get(gt)
        .ok_or_else(|| bad("instance not decoded"))?;
    let d = set.prob_downscale.max(1) as i64;
    let s = set.crop;
    let m = (0.3 * bw.max(bh) as f64) as i64 + 16;
    let wx0 = ((bx - m).max(0) / d * d) as usize;
    let wy0 = ((by - m).max(0) / d * d) as usize;
    let wx1 = ((bx + bw + m).min(img_w as i64)).max(0) as usize;
    let wy1 = ((by + bh + m).min(img_h as i64)).max(0) as usize;
    if wx1 <= wx0 || wy1 <= wy0 {
        return Err(bad(format!(
            "instance box {:?} outside the image",
            [bx, by, bw, bh]
        )));
    }
    let (w, h) = (wx1 - wx0, wy1 - wy0);
    let n = w * h;
    // the window's RGB
    ws.rgb.clear();
    ws.rgb.reserve(n * 3);
    for y in wy0..wy1 {
        ws.rgb
            .extend_from_slice(&frame.rgb[(y * img_w + wx0) * 3..(y * img_w + wx1) * 3]);
    }
    // source pixel (window px) of each window pixel: identity, or the warp's nearest table
    let warped = set.augment && rng.chance(0.5) && w.min(h) >= 16;
    let mut have_idx = false;
    if warped {
        let hm = augment::random_homography(
            (w, h),
            (w, h),
            rng,
            &HomographyRange::WINDOW,
            Some((w as f64 / 2.0, h as f64 / 2.0)),
        );
        ws.rgb2.clear();
        ws.rgb2.resize(n * 3, 0);
        if augment::warp_rgb(
            &ws.rgb,
            (w, h),
            &hm,
            &mut ws.rgb2,
            (w, h),
            Some(&mut ws.idx),
        ) {
            std::mem::swap(&mut ws.rgb, &mut ws.rgb2);
            have_idx = true;
        }
    }
    let src_of = |p: usize, idx: &[u32]| if have_idx { idx[p] as usize } else { p };
    // masks in the window: the target's, and with several objects each other object's union
    ws.mask.clear();
    ws.mask.resize(n, 0);
    if have_idx {
        for p in 0..n {
            let q = ws.idx[p] as usize;
            ws.mask[p] = u8::from(target.covers(wx0 + q % w, wy0 + q / w));
        }
    } else {
        paint_instance(&mut ws.mask, target, (wx0, wy0, w, h));
    }
    let multi = set.obj_ids.len() > 1;
    let n_others = if multi { set.obj_ids.len() } else { 0 };
    ws.others.resize_with(n_others, Vec::new);
    for (k, o) in ws.others.iter_mut().enumerate() {
        o.clear();
        o.resize(n, 0);
        if k == k_obj {
            continue;
        }
        let insts: Vec<_> = gts
            .iter()
            .enumerate()
            .filter(|&(i, g)| i != gt && g.0 == set.obj_ids[k])
            .filter_map(|(i, _)| frame.instances.get(i))
            .filter(|im| im.width > 0)
            .collect();
        if insts.is_empty() {
            continue;
        }
        if have_idx {
            for (v, &q) in o.iter_mut().zip(&ws.idx) {
                let q = q as usize;
                let (x, y) = (wx0 + q % w, wy0 + q / w);
                *v = u8::from(insts.iter().any(|im| im.covers(x, y)));
            }
        } else {
            for im in insts {
                paint_instance(o, im, (wx0, wy0, w, h));
            }
        }
    }
    // occluder over the object
    if set.augment && rng.chance(set.occluder_p) {
        let on: Vec<usize> = (0..n).filter(|&p| ws.mask[p] != 0).collect();
        let shift = if on.is_empty() {
            (0.0, 0.0)
        } else {
            let p = on[rng.below(on.len())];
            let (cx, cy) = ((w as f64) / 2.0, (h as f64) / 2.0);
            // the occluder's random centre moved so that the image centre lands on the pixel
            ((p % w) as f64 - cx, (p / w) as f64 - cy)
        };
        augment::random_occluder((w, h), rng, 0.35, shift, &mut ws.occ);
        if rng.chance(0.7) && !textures.is_empty() {
            let t = &textures[rng.below(textures.len())];
            let oy = rng.below(t.height.saturating_sub(h).max(1));
            let ox = rng.below(t.width.saturating_sub(w).max(1));
            for p in (0..n).filter(|&p| ws.occ[p] != 0) {
                let (x, y) = ((ox + p % w) % t.width, (oy + p / w) % t.height);
                ws.rgb[p * 3..p * 3 + 3].copy_from_slice(&t.rgb[(y * t.width + x) * 3..][..3]);
            }
        } else {
            let base = [
                rng.range(0.0, 255.0),
                rng.range(0.0, 255.0),
                rng.range(0.0, 255.0),
            ];
            for p in (0..n).filter(|&p| ws.occ[p] != 0) {
                for (v, b) in ws.rgb[p * 3..p * 3 + 3].iter_mut().zip(base) {
                    *v = (b + 10.0 * rng.gaussian()).clamp(0.0, 255.0) as u8;
                }
            }
        }
        for p in 0..n {
            if ws.occ[p] != 0 {
                ws.mask[p] = 0;
                for o in ws.others.iter_mut() {
                    o[p] = 0;
                }
            }
        }
    }
    if set.augment {
        let (mask, others) = (&ws.mask, &ws.others);
        let is_object = |p: usize| mask[p] != 0 || others.iter().any(|o| o[p] != 0);
        if let Some(f) = background_draw(set.background_saturation, 1.0, rng) {
            augment::desaturate_background(&mut ws.rgb, is_object, f);
        }
        if let Some(sd) = background_draw(set.background_noise, 0.0, rng) {
            augment::add_background_noise(&mut ws.rgb, is_object, sd, rng);
        }
        augment::photometric(&mut ws.rgb, (w, h), rng, &mut ws.aug.sharp);
    }
    // contour map of the window (the core's)
    ws.contour.clear();
    ws.contour.resize(n, 0);
    if w.min(h) >= 3 {
        let view = Rgb8View::packed(&ws.rgb, w, h)?;
        let mut cview = GrayViewMut::packed(&mut ws.contour, w, h)?;
        contour_map(
            &view,
            &ContourParams {
                threshold: set.contour_threshold,
            },
            &mut cview,
        )?;
    }
    // box of the visible mask, jittered or with one cell of margin, snapped to the image's grid
    let (mut x0, mut y0, mut x1, mut y1) = match crate::dataset::mask_box(&ws.mask, w, h) {
        Some((a, b, c, e)) => (a as f64, b as f64, c as f64, e as f64),
        None => (
            (bx - wx0 as i64) as f64,
            (by - wy0 as i64) as f64,
            (bx - wx0 as i64 + bw) as f64,
            (by - wy0 as i64 + bh) as f64,
        ),
    };
    if set.augment {
        let (bwid, bhei) = (x1 - x0, y1 - y0);
        let mut j = |sz: f64| rng.range(-0.05, 0.15) * sz + rng.range(0.0, 8.0);
        x0 -= j(bwid);
        x1 += j(bwid);
        y0 -= j(bhei);
        y1 += j(bhei);
    } else {
        (x0, y0, x1, y1) = (x0 - 8.0, y0 - 8.0, x1 + 8.0, y1 + 8.0);
    }
    let (ox, oy) = (wx0 as f64, wy0 as f64);
    let (sx0, sy0, sx1, sy1) = snap_box((x0 + ox, y0 + oy, x1 + ox, y1 + oy), (img_w, img_h));
    let cx0 = (sx0.max(wx0 as i64) - wx0 as i64).max(0) as u32;
    let cy0 = (sy0.max(wy0 as i64) - wy0 as i64).max(0) as u32;
    let cx1 = (sx1.min(wx1 as i64) - wx0 as i64).max(0) as u32;
    let cy1 = (sy1.min(wy1 as i64) - wy0 as i64).max(0) as u32;
    let bbox = ObjectBox {
        x0: cx0,
        y0: cy0,
        x1: cx1,
        y1: cy1,
    };
    // probability planes at the segmentation resolution
    let du = d as usize;
    let (pw, ph) = (w.div_ceil(du), h.div_ceil(du));
    let n_planes = 1 + n_others.saturating_sub(1);
    ws.planes.clear();
    ws.planes.resize(n_planes * pw * ph, 0.0);
    let mut objects = Vec::with_capacity(n_others);
    let plane_of = |mask: &[u8], ws_plane: &mut Vec<f32>, aug: &mut Scratch, rng: &mut Rng| {
        mask_plane(mask, (w, h), du, ws_plane);
        if set.augment {
            // the thresholded block mean, noised over the floor-sized plane, then padded again
            let (fw, fh) = (w / du, h / du);
            let mut p: Vec<f32> = Vec::with_capacity(fw * fh);
            for y in 0..fh {
                p.extend(
                    ws_plane[y * pw..y * pw + fw]
                        .iter()
                        .map(|&v| f32::from(u8::from(v > 0.5))),
                );
            }
            augment::noisy_probability(&mut p, (fw, fh), rng, aug);
            for y in 0..fh {
                ws_plane[y * pw..y * pw + fw].copy_from_slice(&p[y * fw..(y + 1) * fw]);
            }
            pad_plane(ws_plane, (fw, fh), (pw, ph));
        }
    };
    plane_of(&ws.mask, &mut ws.plane, &mut ws.aug, rng);
    ws.planes[..pw * ph].copy_from_slice(&ws.plane);
    let mut next = 1;
    for k in 0..n_others {
        if k == k_obj {
            objects.push(0);
        } else {
            plane_of(&ws.others[k], &mut ws.plane, &mut ws.aug, rng);
            ws.planes[next * pw * ph..(next + 1) * pw * ph].copy_from_slice(&ws.plane);
            objects.push(next);
            next += 1;
        }
    }
    let chans = set.in_channels();
    if out.x.len() != chans * s * s || out.cc.len() != 3 * s * s || out.sym.len() != 3 * s * s {
        return Err(bad("output slices do not match the crop size"));
    }
    let src = CropSources {
        rgb: Rgb8View::packed(&ws.rgb, w, h)?,
        contour: GrayView::packed(&ws.contour, w, h)?,
        probabilities: PlanarF32View::new(&ws.planes, n_planes, pw, ph, pw)?,
        prob_downscale: du,
        target: 0,
        objects: &objects,
    };
    let mut tensor = PlanarF32ViewMut::packed(out.x, chans, s, s)?;
    let t = crop_for_colorcode(
        &src,
        &bbox,
        &CropParams { size: s },
        &mut tensor,
        None,
        None,
    )?;
    out.contour.copy_from_slice(&out.x[3 * s * s..4 * s * s]);
    // targets at the crop pixels: nearest window pixel, codes of the visible object
    out.cc.fill(0.0);
    out.sym.fill(0.0);
    let spec = &set.specs[k_obj];
    let mb = set.boxes[k_obj];
    let (offx, offy) = (t.offset[0] as usize, t.offset[1] as usize);
    for j in offy..offy + t.pasted[1] {
        let ny = nearest(t.crop_to_image([0.0, j as f64 + 0.5])[1], h);
        for i in offx..offx + t.pasted[0] {
            let nx = nearest(t.crop_to_image([i as f64 + 0.5, 0.0])[0], w);
            let p = ny * w + nx;
            if ws.mask[p] == 0 {
                continue;
            }
            let q = src_of(p, &ws.idx);
            let (fx, fy) = (wx0 + q % w - target.x0, wy0 + q / w - target.y0);
            let cv = &target.coord[(fy * target.width + fx) * 3..][..3];
            let xyz =
                [0, 1, 2].map(|a| (mb.min[a] + f64::from(cv[a]) / 65535.0 * mb.size[a]) as f32);
            let code = spec.encode(xyz);
            let o = j * s + i;
            for a in 0..3 {
                out.cc[a * s * s + o] = code.code[a].clamp(0.0, 1.0);
                out.sym[a * s * s + o] = code.sign[a];
            }
        }
    }
    Ok(CcMeta {
        window_origin: (wx0, wy0),
        window_size: (w, h),
        crop_box: (cx0, cy0, cx1, cy1),
    })
}

/// Builds one segmentation frame of `frame` (instances in `gts` order, `(obj_id, _)`) into
/// `x` (`4 x h x w`) and `labels` (`h x w`).
pub fn build_seg(
    set: &SegSettings,
    frame: &DecodedFrame,
    gts: &[(u32, [i64; 4])],
    rng: &mut Rng,
    ws: &mut Workspace,
    x: &mut [f32],
    labels: &mut [i64],
) -> Result<(), SamplerError> {
    let (img_w, img_h) = (frame.width, frame.height);
    let d = set.downscale.max(1);
    let (hh, ww) = (set.height * d, set.width * d);
    let n_cls = set.obj_ids.len() + 1;
    if n_cls > 255 {
        return Err(bad("more than 254 objects"));
    }
    if x.len() != 4 * set.height * set.width || labels.len() != set.height * set.width {
        return Err(bad("output slices do not match the window"));
    }
    // class map of the frame (later entries over earlier ones, as data.py)
    ws.labels.clear();
    ws.labels.resize(img_w * img_h, 0);
    for (g, im) in gts.iter().zip(&frame.instances) {
        let Some(k) = set.obj_ids.iter().position(|&o| o == g.0) else {
            continue;
        };
        for y in 0..im.height {
            for xx in 0..im.width {
                if im.mask[y * im.width + xx] != 0 {
                    ws.labels[(im.y0 + y) * img_w + im.x0 + xx] = (k + 1) as u8;
                }
            }
        }
    }
    ws.rgb.clear();
    ws.rgb.resize(hh * ww * 3, 0);
    ws.labels2.clear();
    ws.labels2.resize(hh * ww, 0);
    let mut done = false;
    if set.augment {
        let hm = augment::random_homography(
            (img_w, img_h),
            (ww, hh),
            rng,
            &HomographyRange::FRAME,
            None,
        );
        done = augment::warp_rgb(
            &frame.rgb,
            (img_w, img_h),
            &hm,
            &mut ws.rgb,
            (ww, hh),
            Some(&mut ws.idx),
        );
        if done {
            for (o, &q) in ws.labels2.iter_mut().zip(&ws.idx) {
                *o = ws.labels[q as usize];
            }
        }
    }
    if !done {
        if img_w < ww || img_h < hh {
            return Err(bad(format!(
                "{img_w}x{img_h} frame is smaller than the {ww}x{hh} window"
            )));
        }
        let (y0, x0) = ((img_h - hh) / 2, (img_w - ww) / 2);
        for y in 0..hh {
            let s = ((y0 + y) * img_w + x0) * 3;
            ws.rgb[y * ww * 3..(y + 1) * ww * 3].copy_from_slice(&frame.rgb[s..s + ww * 3]);
            let s = (y0 + y) * img_w + x0;
            ws.labels2[y * ww..(y + 1) * ww].copy_from_slice(&ws.labels[s..s + ww]);
        }
    }
    if set.augment {
        let labels = &ws.labels2;
        if let Some(f) = background_draw(set.background_saturation, 1.0, rng) {
            augment::desaturate_background(&mut ws.rgb, |p| labels[p] != 0, f);
        }
        if let Some(sd) = background_draw(set.background_noise, 0.0, rng) {
            augment::add_background_noise(&mut ws.rgb, |p| labels[p] != 0, sd, rng);
        }
        augment::photometric(&mut ws.rgb, (ww, hh), rng, &mut ws.aug.sharp);
    }
    ws.contour.clear();
    ws.contour.resize(hh * ww, 0);
    {
        let view = Rgb8View::packed(&ws.rgb, ww, hh)?;
        let mut cview = GrayViewMut::packed(&mut ws.contour, ww, hh)?;
        contour_map(
            &view,
            &ContourParams {
                threshold: set.contour_threshold,
            },
            &mut cview,
        )?;
    }
    let (h, w) = (set.height, set.width);
    let dd = (d * d) as f32;
    let mut counts = vec![0u32; n_cls];
    for by in 0..h {
        for bx in 0..w {
            let mut sum = [0u32; 3];
            let mut edge = 0u8;
            counts.fill(0);
            for y in by * d..(by + 1) * d {
                let row = y * ww;
                for xx in bx * d..(bx + 1) * d {
                    let p = row + xx;
                    for (sc, &v) in sum.iter_mut().zip(&ws.rgb[p * 3..p * 3 + 3]) {
                        *sc += u32::from(v);
                    }
                    edge = edge.max(ws.contour[p]);
                    counts[usize::from(ws.labels2[p])] += 1;
                }
            }
            let o = by * w + bx;
            for c in 0..3 {
                // data.py: block sum / d^2 in f32, then x / 127.5 - 1 in f32
                x[c * h * w + o] = sum[c] as f32 / dd / 127.5f32 - 1.0f32;
            }
            x[3 * h * w + o] = f32::from(edge);
            let mut best = 0;
            for (k, &cnt) in counts.iter().enumerate() {
                if cnt > counts[best] {
                    best = k;
                }
            }
            labels[o] = best as i64;
        }
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::dataset::SplitIndex;
    use crate::testdata::{W, tiny_split};

    fn cc_settings(index: &SplitIndex, objs: &[u32], augment: bool) -> CcSettings {
        CcSettings {
            obj_ids: objs.to_vec(),
            specs: objs
                .iter()
                .map(|&o| index.colorcode_spec(o, None).unwrap())
                .collect(),
            boxes: objs.iter().map(|&o| index.model_box(o).unwrap()).collect(),
            contour_threshold: index.contour_threshold,
            crop: 32,
            prob_downscale: 2,
            augment,
            occluder_p: 0.5,
            background_saturation: (1.0, 1.0),
            background_noise: (0.0, 0.0),
        }
    }

    fn gts(index: &SplitIndex, fi: usize) -> Vec<(u32, [i64; 4])> {
        index.frames[fi]
            .gts
            .iter()
            .map(|g| (g.obj_id, g.bbox_visib))
            .collect()
    }

    #[test]
    fn unaugmented_crop_is_the_cores_crop_and_targets_its_codes() {
        let root = tiny_split("crop", 2);
        let index = SplitIndex::open(&root, "train_synth", None).unwrap();
        for obj in [1u32, 2] {
            let set = cc_settings(&index, &[obj], false);
            let frame = index.decode(1, &[obj], true).unwrap();
            let g = gts(&index, 1);
            let gt = g.iter().position(|e| e.0 == obj).unwrap();
            let s = set.crop;
            let (mut x, mut cc, mut sym, mut cont) = (
                vec![0.0; 5 * s * s],
                vec![0.0; 3 * s * s],
                vec![0.0; 3 * s * s],
                vec![0.0; s * s],
            );
            let out = CcOut {
                x: &mut x,
                cc: &mut cc,
                sym: &mut sym,
                contour: &mut cont,
            };
            let meta = build_cc(
                &set,
                &frame,
                &g,
                gt,
                &[],
                &mut Rng::new(1),
                &mut Workspace::default(),
                out,
            )
            .unwrap();
            // the same crop made here from the frame with the core alone
            let ((wx0, wy0), (w, h)) = (meta.window_origin, meta.window_size);
            let rgb: Vec<u8> = (wy0..wy0 + h)
                .flat_map(|y| frame.rgb[(y * W + wx0) * 3..(y * W + wx0 + w) * 3].to_vec())
                .collect();
            let mut contour = vec![0u8; w * h];
            contour_map(
                &Rgb8View::packed(&rgb, w, h).unwrap(),
                &ContourParams { threshold: 5760 },
                &mut GrayViewMut::packed(&mut contour, w, h).unwrap(),
            )
            .unwrap();
            let inst = &frame.instances[gt];
            let (pw, ph) = (w.div_ceil(2), h.div_ceil(2));
            let mut plane = vec![0f32; pw * ph];
            for py in 0..ph {
                for px in 0..pw {
                    // block mean over the floor-sized plane, edge blocks repeated
                    let (bx, by) = (px.min(w / 2 - 1), py.min(h / 2 - 1));
                    let mut n = 0;
                    for yy in 2 * by..2 * by + 2 {
                        for xx in 2 * bx..2 * bx + 2 {
                            n += usize::from(inst.covers(wx0 + xx, wy0 + yy));
                        }
                    }
                    plane[py * pw + px] = n as f32 / 4.0;
                }
            }
            let src = CropSources {
                rgb: Rgb8View::packed(&rgb, w, h).unwrap(),
                contour: GrayView::packed(&contour, w, h).unwrap(),
                probabilities: PlanarF32View::new(&plane, 1, pw, ph, pw).unwrap(),
                prob_downscale: 2,
                target: 0,
                objects: &[],
            };
            let (cx0, cy0, cx1, cy1) = meta.crop_box;
            let bbox = ObjectBox {
                x0: cx0,
                y0: cy0,
                x1: cx1,
                y1: cy1,
            };
            let mut want = vec![0f32; 5 * s * s];
            let t = crop_for_colorcode(
                &src,
                &bbox,
                &CropParams { size: s },
                &mut PlanarF32ViewMut::packed(&mut want, 5, s, s).unwrap(),
                None,
                None,
            )
            .unwrap();
            assert_eq!(x, want, "object {obj}: tensor differs from the core's crop");
            assert_eq!(cont, want[3 * s * s..4 * s * s].to_vec());
            assert!(cont.contains(&1.0), "object {obj}: no contour in the crop");
            // targets: the core's code of the nearest window pixel where it is on the object
            let mb = set.boxes[0];
            let mut on = 0;
            for j in 0..s {
                for i in 0..s {
                    let o = j * s + i;
                    let p = t.pixel_centre_to_image(i, j);
                    let (nx, ny) = (nearest(p[0], w), nearest(p[1], h));
                    let (fx, fy) = (wx0 + nx, wy0 + ny);
                    if !t.is_pasted(i, j) || !inst.covers(fx, fy) {
                        assert!(
                            (0..3).all(|a| cc[a * s * s + o] == 0.0 && sym[a * s * s + o] == 0.0)
                        );
                        continue;
                    }
                    on += 1;
                    let cv = &inst.coord[((fy - inst.y0) * inst.width + fx - inst.x0) * 3..][..3];
                    let xyz = [0, 1, 2]
                        .map(|a| (mb.min[a] + f64::from(cv[a]) / 65535.0 * mb.size[a]) as f32);
                    let code = set.specs[0].encode(xyz);
                    for a in 0..3 {
                        assert_eq!(cc[a * s * s + o], code.code[a].clamp(0.0, 1.0));
                        assert_eq!(sym[a * s * s + o], code.sign[a]);
                    }
                }
            }
            assert!(on > 50, "object {obj}: only {on} object pixels in the crop");
            if obj == 2 {
                // the symmetric axis carries both signs
                let signs: Vec<f32> = sym[..s * s].iter().copied().filter(|&v| v != 0.0).collect();
                assert!(signs.contains(&1.0) && signs.contains(&-1.0));
            }
        }
    }

    #[test]
    fn augmented_samples_keep_their_ranges() {
        let root = tiny_split("ranges", 3);
        let index = SplitIndex::open(&root, "train_synth", None).unwrap();
        let set = cc_settings(&index, &[1, 2], true);
        let frames: Vec<Arc<DecodedFrame>> = (0..3)
            .map(|f| Arc::new(index.decode(f, &[1, 2], true).unwrap()))
            .collect();
        let s = set.crop;
        let c = set.in_channels();
        assert_eq!(c, 7);
        let mut ws = Workspace::default();
        let mut differs = 0;
        for k in 0..40u64 {
            let fi = (k % 3) as usize;
            let (mut x, mut cc, mut sym, mut cont) = (
                vec![0.0; c * s * s],
                vec![0.0; 3 * s * s],
                vec![0.0; 3 * s * s],
                vec![0.0; s * s],
            );
            let mut rng = Rng::new(k);
            let out = CcOut {
                x: &mut x,
                cc: &mut cc,
                sym: &mut sym,
                contour: &mut cont,
            };
            build_cc(
                &set,
                &frames[fi],
                &gts(&index, fi),
                (k % 2) as usize,
                &frames,
                &mut rng,
                &mut ws,
                out,
            )
            .unwrap();
            assert!(x[..3 * s * s].iter().all(|v| (-1.0..=1.0).contains(v)));
            assert!(
                x[3 * s * s..4 * s * s]
                    .iter()
                    .all(|&v| v == 0.0 || v == 1.0)
            );
            assert!(x[4 * s * s..].iter().all(|v| (0.0..=1.0).contains(v)));
            assert!(cc.iter().all(|v| (0.0..=1.0).contains(v)));
            assert!(sym.iter().all(|&v| v == 0.0 || v == 1.0 || v == -1.0));
            // the target's own plane is channel 4 again at its class position
            let own = 5 + (k % 2) as usize;
            assert_eq!(x[4 * s * s..5 * s * s], x[own * s * s..(own + 1) * s * s]);
            differs += usize::from(
                x[4 * s * s..5 * s * s]
                    .iter()
                    .any(|&v| v != 0.0 && v != 1.0),
            );
        }
        assert!(
            differs > 30,
            "probability planes look unnoised ({differs} of 40)"
        );
    }

    #[test]
    fn unaugmented_seg_frame_is_the_block_reduction_of_the_core_contour() {
        let root = tiny_split("seg", 2);
        let index = SplitIndex::open(&root, "train_synth", None).unwrap();
        let set = SegSettings {
            obj_ids: vec![1, 2],
            contour_threshold: 5760,
            height: 40,
            width: 56,
            downscale: 2,
            augment: false,
            background_saturation: (1.0, 1.0),
            background_noise: (0.0, 0.0),
        };
        let frame = index.decode(0, &[1, 2], false).unwrap();
        let (h, w) = (40, 56);
        let mut x = vec![0.0; 4 * h * w];
        let mut labels = vec![0i64; h * w];
        build_seg(
            &set,
            &frame,
            &gts(&index, 0),
            &mut Rng::new(0),
            &mut Workspace::default(),
            &mut x,
            &mut labels,
        )
        .unwrap();
        let (ww, hh) = (w * 2, h * 2);
        let (x0, y0) = ((W - ww) / 2, (crate::testdata::H - hh) / 2);
        let rgb: Vec<u8> = (y0..y0 + hh)
            .flat_map(|y| frame.rgb[(y * W + x0) * 3..(y * W + x0 + ww) * 3].to_vec())
            .collect();
        let mut contour = vec![0u8; ww * hh];
        contour_map(
            &Rgb8View::packed(&rgb, ww, hh).unwrap(),
            &ContourParams { threshold: 5760 },
            &mut GrayViewMut::packed(&mut contour, ww, hh).unwrap(),
        )
        .unwrap();
        for by in 0..h {
            for bx in 0..w {
                let px = [(0, 0), (1, 0), (0, 1), (1, 1)]
                    .map(|(dx, dy)| (2 * by + dy) * ww + 2 * bx + dx);
                let edge = px.iter().map(|&p| contour[p]).max().unwrap_or(0);
                assert_eq!(x[3 * h * w + by * w + bx], f32::from(edge));
                let sum: u32 = px.iter().map(|&p| u32::from(rgb[p * 3])).sum();
                assert_eq!(x[by * w + bx], sum as f32 / 4.0 / 127.5 - 1.0);
                assert!((0..=2).contains(&labels[by * w + bx]));
            }
        }
        assert!(labels.contains(&1) && labels.contains(&2));
    }
}

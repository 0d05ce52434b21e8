//! Augmentation, the groups of `sccn_train/augment.py` with the same distributions (not the same
//! bits: the random streams differ, and OpenCV's fixed-point interpolation is not copied):
//! - geometric: a random homography (crop, scale, in-plane rotation, perspective jitter of the
//!   corners) applied to every map alike, RGB bilinear, masks / labels / coordinates nearest,
//!   `BORDER_REFLECT_101` outside the source (as `cv2.warpPerspective` there);
//! - photometric, RGB only: colour jitter (brightness, contrast about the mean grey, saturation,
//!   hue rotation in YIQ, per-channel gains, composed into one affine map), sharpness (PIL's
//!   3 x 3 smoothing blend), posterize, Gaussian noise;
//! - occluders: a random ellipse or star-shaped polygon;
//! - noisy probability planes: missing parts, a false-positive blob, Gaussian blur, gain and
//!   noise on a ground-truth mask, so that the colour-code net does not over-trust its
//!   probability input.
//!
//! Every random number comes from the [`Rng`] passed in.
//!
//! Length: the module is about 660 lines; the rest of the file is its unit tests, kept
//! beside the private items they check.

use sccn_synth::rng::Rng;

/// 3 x 3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];

/// Matrix product `a b`.
pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    r
}

/// Inverse, or `None` when singular.
pub fn mat_inv(m: &Mat3) -> Option<Mat3> {
    let c = |i: usize, j: usize| {
        let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
        let (j1, j2) = ((j + 1) % 3, (j + 2) % 3);
        m[i1][j1] * m[i2][j2] - m[i1][j2] * m[i2][j1]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    if det.abs() < 1e-300 || !det.is_finite() {
        return None;
    }
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = c(j, i) / det;
        }
    }
    Some(r)
}

/// The homography taking the four points `src` to `dst` (as `cv2.getPerspectiveTransform`),
/// or `None` for a degenerate quadrilateral.
pub fn perspective_transform(src: &[[f64; 2]; 4], dst: &[[f64; 2]; 4]) -> Option<Mat3> {
    // 8 x 9 augmented system for h = (h00 h01 h02 h10 h11 h12 h20 h21), h22 = 1.
    let mut a = [[0.0f64; 9]; 8];
    for k in 0..4 {
        let ([x, y], [u, v]) = (src[k], dst[k]);
        a[2 * k] = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, u];
        a[2 * k + 1] = [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, v];
    }
    for col in 0..8 {
        let piv = (col..8).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, piv);
        for r in 0..8 {
            if r != col {
                let f = a[r][col] / a[col][col];
                if f != 0.0 {
                    let pivot = a[col];
                    for (v, p) in a[r][col..].iter_mut().zip(&pivot[col..]) {
                        *v -= f * p;
                    }
                }
            }
        }
    }
    let h: Vec<f64> = (0..8).map(|i| a[i][8] / a[i][i]).collect();
    Some([[h[0], h[1], h[2]], [h[3], h[4], h[5]], [h[6], h[7], 1.0]])
}

/// Ranges of [`random_homography`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomographyRange {
    /// Scale range (destination px per source px).
    pub scale: (f64, f64),
    /// In-plane rotation, +- degrees.
    pub rot_deg: f64,
    /// Corner jitter, +- this fraction of the destination size.
    pub persp: f64,
}

impl HomographyRange {
    /// The segmentation frames' ranges (augment.py's defaults).
    pub const FRAME: Self = Self {
        scale: (0.8, 1.25),
        rot_deg: 15.0,
        persp: 0.06,
    };
    /// The colour-code windows' ranges (data.py).
    pub const WINDOW: Self = Self {
        scale: (0.9, 1.1),
        rot_deg: 10.0,
        persp: 0.04,
    };
}

/// A random homography (source px -> destination px): a `dst_w x dst_h` crop at a random scale,
/// rotation and perspective, centred on `centre` (source px) or anywhere in the source.
pub fn random_homography(
    src: (usize, usize),
    dst: (usize, usize),
    rng: &mut Rng,
    range: &HomographyRange,
    centre: Option<(f64, f64)>,
) -> Mat3 {
    let (sw, sh) = (src.0 as f64, src.1 as f64);
    let (dw, dh) = (dst.0 as f64, dst.1 as f64);
    let s = rng.range(range.scale.0, range.scale.1);
    let a = rng.range(-range.rot_deg, range.rot_deg).to_radians();
    let (cx, cy) = match centre {
        Some(c) => c,
        None => {
            let (lx, ly) = (dw / (2.0 * s), dh / (2.0 * s));
            (
                rng.range(lx, lx.max(sw - lx)),
                rng.range(ly, ly.max(sh - ly)),
            )
        }
    };
    let t1 = [[1.0, 0.0, -cx], [0.0, 1.0, -cy], [0.0, 0.0, 1.0]];
    let (sa, ca) = (libm::sin(a), libm::cos(a));
    let r = [
        [s * ca, -s * sa, 0.0],
        [s * sa, s * ca, 0.0],
        [0.0, 0.0, 1.0],
    ];
    let t2 = [[1.0, 0.0, dw / 2.0], [0.0, 1.0, dh / 2.0], [0.0, 0.0, 1.0]];
    let mut h = mat_mul(&t2, &mat_mul(&r, &t1));
    if range.persp > 0.0 {
        let corners = [[0.0, 0.0], [dw, 0.0], [dw, dh], [0.0, dh]];
        let mut jit = corners;
        for c in jit.iter_mut() {
            c[0] += rng.range(-range.persp, range.persp) * dw;
            c[1] += rng.range(-range.persp, range.persp) * dh;
        }
        if let Some(p) = perspective_transform(&corners, &jit) {
            h = mat_mul(&p, &h);
        }
    }
    h
}

/// `BORDER_REFLECT_101` index into `0..n` (`gfedcb|abcdefgh|gfedcba`).
#[inline]
pub fn reflect101(i: i64, n: usize) -> usize {
    if n <= 1 {
        return 0;
    }
    let n = n as i64;
    let period = 2 * n - 2;
    let mut k = i.rem_euclid(period);
    if k >= n {
        k = period - k;
    }
    k as usize
}

/// `floor(u)` as an integer (saturating far outside the i64 range).
#[inline(always)]
fn floor_i(u: f64) -> i64 {
    let t = u as i64;
    t - i64::from(u < t as f64)
}

/// Calls `f(x, u, v)` with the source point `inv (x, y)` of every destination pixel of row `y`
/// (integer pixel coordinates, as OpenCV), the projective numerators stepped along the row.
#[inline(always)]
fn for_each_source(inv: &Mat3, y: usize, dw: usize, mut f: impl FnMut(usize, f64, f64)) {
    let yf = y as f64;
    let mut nx = inv[0][1] * yf + inv[0][2];
    let mut ny = inv[1][1] * yf + inv[1][2];
    let mut nw = inv[2][1] * yf + inv[2][2];
    for x in 0..dw {
        let w = if nw.abs() < 1e-12 { 1e-12 } else { nw };
        let r = 1.0 / w;
        f(x, nx * r, ny * r);
        nx += inv[0][0];
        ny += inv[1][0];
        nw += inv[2][0];
    }
}

/// Warps an interleaved RGB image bilinearly: `dst(x, y) = src(H^-1 (x, y))`, `h` the source ->
/// destination homography, `BORDER_REFLECT_101` outside the source; with `nearest`, also the
/// source pixel `ys * sw + xs` of the rounded point of every destination pixel (one table for
/// all the nearest-sampled maps of the same warp). Returns `false` (and leaves the outputs)
/// when `h` is singular.
pub fn warp_rgb(
    src: &[u8],
    (sw, sh): (usize, usize),
    h: &Mat3,
    dst: &mut [u8],
    (dw, dh): (usize, usize),
    mut nearest: Option<&mut Vec<u32>>,
) -> bool {
    let Some(inv) = mat_inv(h) else { return false };
    if let Some(t) = nearest.as_deref_mut() {
        t.clear();
        t.resize(dw * dh, 0);
    }
    let (swi, shi) = (sw as i64, sh as i64);
    for y in 0..dh {
        let row = &mut dst[y * dw * 3..(y + 1) * dw * 3];
        let mut trow = nearest.as_deref_mut().map(|t| &mut t[y * dw..(y + 1) * dw]);
        for_each_source(&inv, y, dw, |x, u, v| {
            let (iu, iv) = (floor_i(u), floor_i(v));
            // 10-bit fixed-point weights (as OpenCV's fixed-point bilinear, finer): integer
            // arithmetic, exact rounding of the 20-bit product sum
            let ax = ((u - iu as f64) * 1024.0) as i32;
            let ay = ((v - iv as f64) * 1024.0) as i32;
            let (x0, x1, y0, y1) = if iu >= 0 && iv >= 0 && iu + 1 < swi && iv + 1 < shi {
                (iu as usize, iu as usize + 1, iv as usize, iv as usize + 1)
            } else {
                (
                    reflect101(iu, sw),
                    reflect101(iu + 1, sw),
                    reflect101(iv, sh),
                    reflect101(iv + 1, sh),
                )
            };
            let (r0, r1) = (y0 * sw * 3, y1 * sw * 3);
            let p00 = &src[r0 + x0 * 3..r0 + x0 * 3 + 3];
            let p10 = &src[r0 + x1 * 3..r0 + x1 * 3 + 3];
            let p01 = &src[r1 + x0 * 3..r1 + x0 * 3 + 3];
            let p11 = &src[r1 + x1 * 3..r1 + x1 * 3 + 3];
            let o = &mut row[x * 3..x * 3 + 3];
            for k in 0..3 {
                let top = i32::from(p00[k]) * (1024 - ax) + i32::from(p10[k]) * ax;
                let bot = i32::from(p01[k]) * (1024 - ax) + i32::from(p11[k]) * ax;
                o[k] = ((top * (1024 - ay) + bot * ay + (1 << 19)) >> 20) as u8;
            }
            if let Some(t) = trow.as_deref_mut() {
                let (xs, ys) = (floor_i(u + 0.5), floor_i(v + 0.5));
                let (xs, ys) = if xs >= 0 && ys >= 0 && xs < swi && ys < shi {
                    (xs as usize, ys as usize)
                } else {
                    (reflect101(xs, sw), reflect101(ys, sh))
                };
                t[x] = (ys * sw + xs) as u32;
            }
        });
    }
    true
}

/// Unit normal noise by table: sccn-synth's 256 quantiles of N(0, 1) (one 64-bit draw gives
/// eight samples). At the sigmas used here (<= 6 grey levels) the table's steps vanish in the
/// 8-bit rounding.
fn normal_quantiles() -> &'static [f32; 256] {
    sccn_synth::scene::normal_quantiles()
}

/// Adds N(0, sigma^2) noise to every value of `buf` (clipped to 0..255, truncated to u8 as
/// augment.py's `astype(np.uint8)`).
pub fn add_noise_u8(buf: &mut [u8], sigma: f32, rng: &mut Rng) {
    let t = normal_quantiles().map(|v| v * sigma);
    for chunk in buf.chunks_mut(8) {
        let bits = rng.next_u64().to_le_bytes();
        for (v, b) in chunk.iter_mut().zip(bits) {
            *v = (f32::from(*v) + t[b as usize]).clamp(0.0, 255.0) as u8;
        }
    }
}

/// Adds N(0, sigma^2) noise to every value of a float plane.
pub fn add_noise_f32(buf: &mut [f32], sigma: f32, rng: &mut Rng) {
    let t = normal_quantiles().map(|v| v * sigma);
    for chunk in buf.chunks_mut(8) {
        let bits = rng.next_u64().to_le_bytes();
        for (v, b) in chunk.iter_mut().zip(bits) {
            *v += t[b as usize];
        }
    }
}

/// Colour jitter (augment.py's `color_jitter`): one affine map of each pixel, rounded and
/// saturated.
pub fn color_jitter(rgb: &mut [u8], rng: &mut Rng, strength: f64) {
    let (bri, con, sat, hue) = (
        0.35 * strength,
        0.35 * strength,
        0.4 * strength,
        0.04 * strength,
    );
    let w = [0.299f64, 0.587, 0.114];
    let b = rng.range(1.0 - bri, 1.0 + bri);
    let c = rng.range(1.0 - con, 1.0 + con);
    let s = rng.range(1.0 - sat, 1.0 + sat);
    let a = rng.range(-hue, hue) * 2.0 * core::f64::consts::PI;
    let gains = [
        rng.range(0.9, 1.1),
        rng.range(0.9, 1.1),
        rng.range(0.9, 1.1),
    ];
    let n = (rgb.len() / 3).max(1) as f64;
    let mut sum = [0u64; 3];
    for px in rgb.chunks_exact(3) {
        for k in 0..3 {
            sum[k] += u64::from(px[k]);
        }
    }
    let mean_grey = b * (0..3).map(|k| w[k] * sum[k] as f64 / n).sum::<f64>();
    // sat = s I + (1 - s) 1 w^T; post = diag(gains) yiq^-1 rot yiq sat
    let mut satm = [[0.0; 3]; 3];
    for (i, row) in satm.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = if i == j { s } else { 0.0 } + (1.0 - s) * w[j];
        }
    }
    let yiq = [
        [0.299, 0.587, 0.114],
        [0.596, -0.274, -0.322],
        [0.211, -0.523, 0.312],
    ];
    let (sa, ca) = (libm::sin(a), libm::cos(a));
    let rot = [[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]];
    let Some(yiq_inv) = mat_inv(&yiq) else { return };
    let g = [
        [gains[0], 0.0, 0.0],
        [0.0, gains[1], 0.0],
        [0.0, 0.0, gains[2]],
    ];
    let post = mat_mul(
        &g,
        &mat_mul(&yiq_inv, &mat_mul(&rot, &mat_mul(&yiq, &satm))),
    );
    let mut m = [[0f32; 4]; 3];
    for i in 0..3 {
        let rowsum: f64 = post[i].iter().sum();
        for j in 0..3 {
            m[i][j] = (post[i][j] * c * b) as f32;
        }
        m[i][3] = (rowsum * (1.0 - c) * mean_grey) as f32 + 0.5;
    }
    for px in rgb.chunks_exact_mut(3) {
        let (r, g, bl) = (f32::from(px[0]), f32::from(px[1]), f32::from(px[2]));
        for k in 0..3 {
            let v = m[k][0] * r + m[k][1] * g + m[k][2] * bl + m[k][3];
            px[k] = v.clamp(0.0, 255.0) as u8;
        }
    }
}

/// PIL's `ImageEnhance.Sharpness`: blend with the 3 x 3 smoothing `[[1,1,1],[1,5,1],[1,1,1]] / 13`
/// (`BORDER_REFLECT_101`), `out = blur + factor (x - blur)`, rounded and clipped.
pub fn sharpness(rgb: &mut [u8], (w, h): (usize, usize), factor: f32, scratch: &mut Vec<u16>) {
    if w < 2 || h < 2 {
        return;
    }
    // horizontal 3-sums per channel
    scratch.clear();
    scratch.resize(w * h * 3, 0);
    for y in 0..h {
        let row = &rgb[y * w * 3..(y + 1) * w * 3];
        let out = &mut scratch[y * w * 3..(y + 1) * w * 3];
        for x in 0..w {
            let (xl, xr) = if x > 0 && x + 1 < w {
                (x - 1, x + 1)
            } else {
                (reflect101(x as i64 - 1, w), reflect101(x as i64 + 1, w))
            };
            for c in 0..3 {
                out[x * 3 + c] = u16::from(row[xl * 3 + c])
                    + u16::from(row[x * 3 + c])
                    + u16::from(row[xr * 3 + c]);
            }
        }
    }
    let inv13 = 1.0f32 / 13.0;
    for y in 0..h {
        let (yu, yd) = (reflect101(y as i64 - 1, h), reflect101(y as i64 + 1, h));
        let cur: Vec<u8> = rgb[y * w * 3..(y + 1) * w * 3].to_vec();
        for i in 0..w * 3 {
            let s = u32::from(scratch[yu * w * 3 + i])
                + u32::from(scratch[y * w * 3 + i])
                + u32::from(scratch[yd * w * 3 + i])
                + 4 * u32::from(cur[i]);
            let blur = s as f32 * inv13;
            let x = f32::from(cur[i]);
            rgb[y * w * 3 + i] = (blur + factor * (x - blur) + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
}

/// The photometric group (augment.py's `photometric`) on an interleaved RGB image.
pub fn photometric(rgb: &mut [u8], size: (usize, usize), rng: &mut Rng, scratch: &mut Vec<u16>) {
    color_jitter(rgb, rng, 1.0);
    if rng.chance(0.5) {
        let f = rng.range(0.0, 2.0) as f32;
        sharpness(rgb, size, f, scratch);
    }
    if rng.chance(0.25) {
        let bits = 4 + rng.below(4) as u32;
        let mask = ((0xFFu32 << (8 - bits)) & 0xFF) as u8;
        for v in rgb.iter_mut() {
            *v &= mask;
        }
    }
    if rng.chance(0.5) {
        let sd = rng.range(1.0, 6.0) as f32;
        add_noise_u8(rgb, sd, rng);
    }
}

/// Scales the saturation of every pixel that `is_object` rejects by `s` about its grey
/// (`0.299 r + 0.587 g + 0.114 b`; rounded, saturated): 0 gives grey, 1 leaves the pixel.
/// Rendered backgrounds (photos, wallpapers) are 2-3x as saturated as the desks of real LM-O
/// frames, where the objects' own colours match; this narrows that gap for the background only.
pub fn desaturate_background(rgb: &mut [u8], is_object: impl Fn(usize) -> bool, s: f32) {
    for (p, px) in rgb.chunks_exact_mut(3).enumerate() {
        if is_object(p) {
            continue;
        }
        let [r, g, b] = [f32::from(px[0]), f32::from(px[1]), f32::from(px[2])];
        let grey = 0.299 * r + 0.587 * g + 0.114 * b;
        for (v, c) in px.iter_mut().zip([r, g, b]) {
            *v = (grey + s * (c - grey) + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
}

/// Adds the same N(0, sigma^2) value to the three channels of every pixel that `is_object`
/// rejects (grey noise: the saturation stays; clipped, truncated to u8). Real LM-O desks have as
/// many contour pixels as the objects on them, rendered backgrounds about half as many; noise of
/// a per-sample strength makes contour density no cue for "object".
pub fn add_background_noise(
    rgb: &mut [u8],
    is_object: impl Fn(usize) -> bool,
    sigma: f32,
    rng: &mut Rng,
) {
    let t = normal_quantiles().map(|v| v * sigma);
    for (c, chunk) in rgb.chunks_mut(24).enumerate() {
        let bits = rng.next_u64().to_le_bytes();
        for (i, (px, b)) in chunk.chunks_exact_mut(3).zip(bits).enumerate() {
            if is_object(c * 8 + i) {
                continue;
            }
            let n = t[b as usize];
            for v in px.iter_mut() {
                *v = (f32::from(*v) + n).clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// A random occluder mask over `w x h` (0/1): an ellipse or a star-shaped polygon covering up to
/// about `max_frac` of the area, centred at a random point of the image moved by `shift` px
/// (data.py centres the colour-code occluder on an object pixel this way). Returns the centre.
pub fn random_occluder(
    (w, h): (usize, usize),
    rng: &mut Rng,
    max_frac: f64,
    shift: (f64, f64),
    out: &mut Vec<u8>,
) -> (f64, f64) {
    let (wf, hf) = (w as f64, h as f64);
    let cx = rng.range(0.0, wf) + shift.0;
    let cy = rng.range(0.0, hf) + shift.1;
    let r = (max_frac * hf * wf / core::f64::consts::PI).sqrt() * rng.range(0.3, 1.0);
    out.clear();
    out.resize(w * h, 0);
    let shape = if rng.chance(0.5) {
        let ax = (r * rng.range(0.5, 1.5)).max(1.0);
        let ay = (r * rng.range(0.3, 1.0)).max(1.0);
        let ang = rng.range(0.0, 180.0).to_radians();
        Shape::Ellipse { ax, ay, ang }
    } else {
        let n = 3 + rng.below(5);
        let mut angs: Vec<f64> = (0..n)
            .map(|_| rng.range(0.0, core::f64::consts::TAU))
            .collect();
        angs.sort_by(f64::total_cmp);
        let pts = angs
            .iter()
            .map(|&a| {
                let rad = r * rng.range(0.4, 1.3);
                (rad * libm::cos(a), rad * libm::sin(a))
            })
            .collect();
        Shape::Polygon(pts)
    };
    (cx, cy, shape).draw(out, (w, h));
    (cx, cy)
}

enum Shape {
    Ellipse { ax: f64, ay: f64, ang: f64 },
    Polygon(Vec<(f64, f64)>),
}

trait Draw {
    fn draw(&self, out: &mut [u8], size: (usize, usize));
}

impl Draw for (f64, f64, Shape) {
    fn draw(&self, out: &mut [u8], (w, h): (usize, usize)) {
        let (cx, cy, shape) = (self.0, self.1, &self.2);
        match shape {
            Shape::Ellipse { ax, ay, ang } => {
                let (sa, ca) = (libm::sin(*ang), libm::cos(*ang));
                let r = ax.max(*ay);
                let ys = ((cy - r).floor().max(0.0) as usize)
                    ..((cy + r).ceil().max(0.0) as usize).min(h);
                let xs = ((cx - r).floor().max(0.0) as usize)
                    ..((cx + r).ceil().max(0.0) as usize).min(w);
                for y in ys {
                    for x in xs.clone() {
                        let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                        let (u, v) = (dx * ca + dy * sa, -dx * sa + dy * ca);
                        if (u / ax) * (u / ax) + (v / ay) * (v / ay) <= 1.0 {
                            out[y * w + x] = 1;
                        }
                    }
                }
            }
            Shape::Polygon(pts) => {
                let n = pts.len();
                let mut xs_cross: Vec<f64> = Vec::with_capacity(n);
                for y in 0..h {
                    let py = y as f64 - cy;
                    xs_cross.clear();
                    for k in 0..n {
                        let (a, b) = (pts[k], pts[(k + 1) % n]);
                        if (a.1 <= py) != (b.1 <= py) {
                            xs_cross.push(a.0 + (py - a.1) * (b.0 - a.0) / (b.1 - a.1) + cx);
                        }
                    }
                    xs_cross.sort_by(f64::total_cmp);
                    for pair in xs_cross.chunks_exact(2) {
                        let x0 = pair[0].ceil().max(0.0) as usize;
                        let x1 = (pair[1].floor() + 1.0).clamp(0.0, w as f64) as usize;
                        for v in out[y * w..(y + 1) * w].iter_mut().take(x1).skip(x0) {
                            *v = 1;
                        }
                    }
                }
            }
        }
    }
}

/// Separable Gaussian blur of a float plane (`BORDER_REFLECT_101`, kernel radius
/// `round(4 sigma)`, as `cv2.GaussianBlur(p, (0, 0), sigma)` for float input).
pub fn gaussian_blur(p: &mut [f32], (w, h): (usize, usize), sigma: f64, scratch: &mut Vec<f32>) {
    if sigma <= 0.0 || w == 0 || h == 0 {
        return;
    }
    let r = (libm::round(sigma * 4.0) as usize).max(1);
    let mut k: Vec<f32> = (0..=2 * r)
        .map(|i| {
            let d = i as f64 - r as f64;
            libm::exp(-d * d / (2.0 * sigma * sigma)) as f32
        })
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    scratch.clear();
    scratch.resize(w * h, 0.0);
    let tap = |i: i64, n: usize| {
        if i >= 0 && (i as usize) < n {
            i as usize
        } else {
            reflect101(i, n)
        }
    };
    let ri = r as i64;
    for y in 0..h {
        let row = &p[y * w..(y + 1) * w];
        for x in 0..w {
            let mut acc = 0.0;
            if x >= r && x + r < w {
                for (kv, &v) in k.iter().zip(&row[x - r..=x + r]) {
                    acc += kv * v;
                }
            } else {
                for (i, &kv) in k.iter().enumerate() {
                    acc += kv * row[tap(x as i64 + i as i64 - ri, w)];
                }
            }
            scratch[y * w + x] = acc;
        }
    }
    p.fill(0.0);
    for (i, &kv) in k.iter().enumerate() {
        for y in 0..h {
            let ys = tap(y as i64 + i as i64 - ri, h);
            let (src, dst) = (&scratch[ys * w..(ys + 1) * w], &mut p[y * w..(y + 1) * w]);
            for (o, &v) in dst.iter_mut().zip(src) {
                *o += kv * v;
            }
        }
    }
}

/// A ground-truth mask plane (0/1 values) -> a plausible segmentation-net probability plane in
/// [0, 1] (data.py's `noisy_probability`, strength 1): missing parts (half of the planes), a
/// false-positive blob (40 %), Gaussian blur (sigma 0.3-1.5 plane px), gain 0.75-1 and noise
/// (sigma 0.03).
pub fn noisy_probability(
    p: &mut [f32],
    size: (usize, usize),
    rng: &mut Rng,
    scratch: &mut Scratch,
) {
    if rng.chance(0.5) {
        random_occluder(size, rng, 0.15, (0.0, 0.0), &mut scratch.occ);
        let f = rng.range(0.0, 0.6) as f32;
        for (v, &o) in p.iter_mut().zip(&scratch.occ) {
            if o != 0 {
                *v *= f;
            }
        }
    }
    if rng.chance(0.4) {
        random_occluder(size, rng, 0.08, (0.0, 0.0), &mut scratch.occ);
        let f = rng.range(0.3, 0.9) as f32;
        for (v, &o) in p.iter_mut().zip(&scratch.occ) {
            if o != 0 {
                *v = v.max(f);
            }
        }
    }
    let sigma = rng.range(0.3, 1.5);
    gaussian_blur(p, size, sigma, &mut scratch.blur);
    let gain = rng.range(0.75, 1.0) as f32;
    p.iter_mut().for_each(|v| *v *= gain);
    add_noise_f32(p, 0.03, rng);
    p.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
}

/// Reusable buffers of the augmentation steps.
#[derive(Debug, Default)]
pub struct Scratch {
    /// Occluder masks.
    pub occ: Vec<u8>,
    /// Blur pass.
    pub blur: Vec<f32>,
    /// Sharpness pass.
    pub sharp: Vec<u16>,
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_matches_opencv() {
        // gfedcb|abcdefgh|gfedcba for n = 8
        let got: Vec<usize> = (-3..11).map(|i| reflect101(i, 8)).collect();
        assert_eq!(got, vec![3, 2, 1, 0, 1, 2, 3, 4, 5, 6, 7, 6, 5, 4]);
        assert_eq!(reflect101(-100, 1), 0);
        for i in -50..50 {
            assert!(reflect101(i, 5) < 5);
        }
    }

    #[test]
    fn perspective_transform_maps_the_corners() {
        let src = [[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]];
        let dst = [[1.0, 0.5], [11.0, -0.3], [9.5, 8.2], [0.2, 7.7]];
        let h = perspective_transform(&src, &dst).unwrap();
        for (s, d) in src.iter().zip(&dst) {
            let w = h[2][0] * s[0] + h[2][1] * s[1] + h[2][2];
            let u = (h[0][0] * s[0] + h[0][1] * s[1] + h[0][2]) / w;
            let v = (h[1][0] * s[0] + h[1][1] * s[1] + h[1][2]) / w;
            assert!(
                (u - d[0]).abs() < 1e-9 && (v - d[1]).abs() < 1e-9,
                "{u} {v} vs {d:?}"
            );
        }
    }

    #[test]
    fn identity_warp_copies() {
        let (w, h) = (7, 5);
        let src: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 256) as u8).collect();
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let mut a = vec![0u8; w * h * 3];
        let mut t = Vec::new();
        assert!(warp_rgb(&src, (w, h), &id, &mut a, (w, h), Some(&mut t)));
        assert_eq!(a, src);
        assert_eq!(t, (0..(w * h) as u32).collect::<Vec<_>>());
    }

    #[test]
    fn translation_warp_shifts_and_reflects() {
        let (w, h) = (6, 2);
        let src: Vec<u8> = (0..w * h * 3).map(|i| (10 * (i / 3)) as u8).collect();
        // dst(x) = src(x + 2): pixels 2, 3, 4, 5, then reflected 4, 3
        let m = [[1.0, 0.0, -2.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let mut d = vec![0u8; w * h * 3];
        let mut t = Vec::new();
        assert!(warp_rgb(&src, (w, h), &m, &mut d, (w, h), Some(&mut t)));
        assert_eq!(&t[..6], &[2, 3, 4, 5, 4, 3]);
        let firsts: Vec<u8> = d[..18].chunks(3).map(|p| p[0]).collect();
        assert_eq!(firsts, vec![20, 30, 40, 50, 40, 30]);
    }

    #[test]
    fn occluders_cover_part_of_the_area() {
        let mut rng = Rng::new(3);
        let mut out = Vec::new();
        let mut covered = 0usize;
        for _ in 0..200 {
            random_occluder((80, 60), &mut rng, 0.35, (0.0, 0.0), &mut out);
            let n = out.iter().filter(|&&v| v != 0).count();
            assert!(n < 80 * 60);
            covered += n;
        }
        let mean = covered as f64 / 200.0 / (80.0 * 60.0);
        assert!(mean > 0.02 && mean < 0.35, "mean cover {mean}");
    }

    #[test]
    fn photometric_keeps_size_and_changes_pixels() {
        let (w, h) = (32, 24);
        let src: Vec<u8> = (0..w * h * 3).map(|i| (i * 13 % 251) as u8).collect();
        let mut rng = Rng::new(11);
        let mut scratch = Vec::new();
        let mut changed = 0;
        for _ in 0..20 {
            let mut img = src.clone();
            photometric(&mut img, (w, h), &mut rng, &mut scratch);
            assert_eq!(img.len(), src.len());
            changed += usize::from(img != src);
        }
        assert!(changed >= 18, "only {changed} of 20 changed");
    }

    #[test]
    fn noise_table_is_unit_normal() {
        let t = normal_quantiles();
        let mean: f64 = t.iter().map(|&v| f64::from(v)).sum::<f64>() / 256.0;
        let var: f64 = t.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>() / 256.0;
        assert!(
            mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5,
            "{mean} {var}"
        );
    }

    #[test]
    fn desaturated_background_is_grey_and_objects_keep_their_colour() {
        let mut rgb = vec![200u8, 40, 10, 10, 200, 40, 90, 90, 90];
        desaturate_background(&mut rgb, |p| p == 1, 0.0);
        let grey = (0.299f32 * 200.0 + 0.587 * 40.0 + 0.114 * 10.0 + 0.5) as u8;
        assert_eq!(&rgb[0..3], &[grey, grey, grey]);
        assert_eq!(&rgb[3..6], &[10, 200, 40]);
        assert_eq!(&rgb[6..9], &[90, 90, 90]);
        let mut half = vec![200u8, 40, 10];
        desaturate_background(&mut half, |_| false, 0.5);
        assert!(half[0] < 200 && half[0] > grey && half[2] > 10 && half[2] < grey);
        let mut same = vec![200u8, 40, 10];
        desaturate_background(&mut same, |_| false, 1.0);
        assert_eq!(same, [200, 40, 10]);
    }

    #[test]
    fn background_noise_is_grey_and_spares_the_objects() {
        let mut rgb = vec![128u8; 3 * 400];
        let mut rng = Rng::new(5);
        add_background_noise(&mut rgb, |p| p % 2 == 0, 10.0, &mut rng);
        let mut sq = 0.0;
        for (p, px) in rgb.chunks_exact(3).enumerate() {
            assert!(
                px[0] == px[1] && px[1] == px[2],
                "pixel {p} is not grey: {px:?}"
            );
            if p % 2 == 0 {
                assert_eq!(px[0], 128);
            } else {
                sq += (f64::from(px[0]) - 128.0).powi(2);
            }
        }
        let sd = (sq / 200.0).sqrt();
        assert!((7.0..13.0).contains(&sd), "noise sd {sd}");
    }

    #[test]
    fn blur_keeps_a_constant_plane() {
        let mut p = vec![0.5f32; 20 * 10];
        let mut s = Vec::new();
        gaussian_blur(&mut p, (20, 10), 1.2, &mut s);
        assert!(p.iter().all(|v| (v - 0.5).abs() < 1e-5));
    }
}

//! Pictures for people: pose overlays (projected model box and axes) and stage pictures (maps,
//! probabilities, codes, points). Lines are drawn here (Bresenham) to keep dependencies small.

use sccn_core::pnp::Pose;

use crate::camera::Camera;
use crate::imageio::RgbImage;

/// Draws a line from `a` to `b` (px, continuous coordinates, pixel centres at +0.5), `width`
/// pixels thick (1..=5), clipped to the image.
pub fn draw_line(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], rgb: [u8; 3], width: u32) {
    if !(a.iter().chain(b.iter()).all(|v| v.is_finite())) {
        return;
    }
    // Far-away endpoints (points near the camera plane) would make huge loops: clip coarsely.
    let lim = 4.0 * (img.width.max(img.height) as f64) + 16.0;
    if a.iter().chain(b.iter()).any(|v| v.abs() > lim) {
        return;
    }
    let (x0, y0) = ((a[0] - 0.5).round() as i64, (a[1] - 0.5).round() as i64);
    let (x1, y1) = ((b[0] - 0.5).round() as i64, (b[1] - 0.5).round() as i64);
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    let half = (width.clamp(1, 5) as i64 - 1) / 2;
    let extra = (width.clamp(1, 5) as i64 - 1) - half;
    loop {
        for oy in -half..=extra {
            for ox in -half..=extra {
                img.put(x + ox, y + oy, rgb);
            }
        }
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// Draws a filled square dot of side `2 r + 1` px centred at `p`.
pub fn draw_dot(img: &mut RgbImage, p: [f64; 2], r: i64, rgb: [u8; 3]) {
    if !(p[0].is_finite() && p[1].is_finite()) {
        return;
    }
    let (x, y) = (p[0].floor() as i64, p[1].floor() as i64);
    for oy in -r..=r {
        for ox in -r..=r {
            img.put(x + ox, y + oy, rgb);
        }
    }
}

/// Draws an axis-aligned rectangle outline, pixel corners `(x0, y0)` inclusive to `(x1, y1)`
/// exclusive.
pub fn draw_rect(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, rgb: [u8; 3]) {
    for x in x0..x1 {
        img.put(x, y0, rgb);
        img.put(x, y1 - 1, rgb);
    }
    for y in y0..y1 {
        img.put(x0, y, rgb);
        img.put(x1 - 1, y, rgb);
    }
}

/// A distinct colour per object index (for boxes and labels).
pub fn object_colour(i: usize) -> [u8; 3] {
    const C: [[u8; 3]; 8] = [
        [255, 220, 0],
        [0, 220, 255],
        [255, 0, 200],
        [120, 255, 0],
        [255, 120, 0],
        [160, 120, 255],
        [0, 255, 160],
        [255, 255, 255],
    ];
    C[i % C.len()]
}

/// Draws the pose's projected model bounding box (12 edges, `colour`) and its axes (x red,
/// y green, z blue; length = half the largest box side) on `img`.
pub fn draw_pose(
    img: &mut RgbImage,
    camera: &Camera,
    pose: &Pose,
    box_min: [f64; 3],
    box_size: [f64; 3],
    colour: [u8; 3],
) {
    let mut corners = [[0f64; 2]; 8];
    let mut ok = [false; 8];
    for (i, c) in corners.iter_mut().enumerate() {
        let p = [
            box_min[0] + if i & 1 != 0 { box_size[0] } else { 0.0 },
            box_min[1] + if i & 2 != 0 { box_size[1] } else { 0.0 },
            box_min[2] + if i & 4 != 0 { box_size[2] } else { 0.0 },
        ];
        if let Some(q) = camera.intrinsics.project(pose.transform(p)) {
            *c = q;
            ok[i] = true;
        }
    }
    for i in 0..8usize {
        for bit in [1usize, 2, 4] {
            let j = i | bit;
            if j != i && ok[i] && ok[j] {
                draw_line(img, corners[i], corners[j], colour, 2);
            }
        }
    }
    let len = 0.5 * box_size.iter().cloned().fold(0.0, f64::max);
    let centre = [
        box_min[0] + 0.5 * box_size[0],
        box_min[1] + 0.5 * box_size[1],
        box_min[2] + 0.5 * box_size[2],
    ];
    let Some(o) = camera.intrinsics.project(pose.transform(centre)) else {
        return;
    };
    for (axis, rgb) in [[255, 0, 0], [0, 255, 0], [0, 0, 255]]
        .into_iter()
        .enumerate()
    {
        let mut e = centre;
        e[axis] += len;
        if let Some(q) = camera.intrinsics.project(pose.transform(e)) {
            draw_line(img, o, q, rgb, 3);
        }
    }
}

/// A grey picture of a 0/1 (or 0/255) map: non-zero is white.
pub fn binary_picture(map: &[u8], width: usize, height: usize) -> RgbImage {
    let mut img = RgbImage::new(width, height);
    for (i, &v) in map.iter().take(width * height).enumerate() {
        if v != 0 {
            img.data[3 * i..3 * i + 3].copy_from_slice(&[255, 255, 255]);
        }
    }
    img
}

/// A heat picture of values in [0, 1] (black -> red -> yellow -> white); NaN is blue.
pub fn heat_picture(values: &[f32], width: usize, height: usize) -> RgbImage {
    let mut img = RgbImage::new(width, height);
    for (i, &v) in values.iter().take(width * height).enumerate() {
        let rgb = if v.is_nan() {
            [0, 0, 255]
        } else {
            let t = v.clamp(0.0, 1.0) * 3.0;
            let c = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
            [c(t), c(t - 1.0), c(t - 2.0)]
        };
        img.data[3 * i..3 * i + 3].copy_from_slice(&rgb);
    }
    img
}

/// An RGB picture of three planes (planar, `width x height` each) mapped from `[lo, hi]` to
/// [0, 255]: the colour code ([0, 1]) or the symmetry code ([-1, 1]).
pub fn planes_picture(planes: &[f32], width: usize, height: usize, lo: f32, hi: f32) -> RgbImage {
    let mut img = RgbImage::new(width, height);
    let n = width * height;
    if planes.len() < 3 * n || hi <= lo {
        return img;
    }
    for i in 0..n {
        for c in 0..3 {
            let v = (planes[c * n + i] - lo) / (hi - lo);
            img.data[3 * i + c] = if v.is_finite() {
                (v.clamp(0.0, 1.0) * 255.0).round() as u8
            } else {
                0
            };
        }
    }
    img
}

/// Scales an image up by an integer factor (nearest), for small maps (cells, crops).
pub fn upscale(img: &RgbImage, factor: usize) -> RgbImage {
    let f = factor.max(1);
    let mut out = RgbImage::new(img.width * f, img.height * f);
    for y in 0..out.height {
        for x in 0..out.width {
            if let Some(p) = img.get(x / f, y / f) {
                out.put(x as i64, y as i64, p);
            }
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn line_endpoints_and_clipping() {
        let mut img = RgbImage::new(10, 10);
        draw_line(&mut img, [0.5, 0.5], [9.5, 9.5], [255, 0, 0], 1);
        assert_eq!(img.get(0, 0), Some([255, 0, 0]));
        assert_eq!(img.get(9, 9), Some([255, 0, 0]));
        assert_eq!(img.get(5, 5), Some([255, 0, 0]));
        assert_eq!(img.get(9, 0), Some([0, 0, 0]));
        // Off-image and non-finite lines do not panic.
        draw_line(&mut img, [-50.0, 3.0], [50.0, 3.0], [0, 255, 0], 3);
        assert_eq!(img.get(4, 3), Some([0, 255, 0]));
        draw_line(&mut img, [f64::NAN, 0.0], [1.0, 1.0], [1, 1, 1], 1);
    }

    #[test]
    fn pose_box_lands_around_projected_centre() {
        let cam = Camera::LMO;
        let mut img = RgbImage::new(640, 480);
        let pose = Pose {
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation_mm: [0.0, 0.0, 1000.0],
        };
        draw_pose(&mut img, &cam, &pose, [-50.0; 3], [100.0; 3], [255, 255, 0]);
        // Front face corner (-50, -50, -50) projects to about (cx - 30.1, cy - 30.2).
        let (u, v) = (
            325.26 - 572.41 * 50.0 / 950.0,
            242.05 - 573.57 * 50.0 / 950.0,
        );
        let near = (-2i64..=2)
            .any(|d| img.get((u as i64 + d) as usize, v as usize) == Some([255, 255, 0]));
        assert!(near);
        // The x axis (red) runs right from the centre.
        assert_eq!(img.get(340, 242), Some([255, 0, 0]));
    }

    #[test]
    fn heat_and_planes_map_ranges() {
        let h = heat_picture(&[0.0, 1.0, f32::NAN], 3, 1);
        assert_eq!(h.get(0, 0), Some([0, 0, 0]));
        assert_eq!(h.get(1, 0), Some([255, 255, 255]));
        assert_eq!(h.get(2, 0), Some([0, 0, 255]));
        let p = planes_picture(&[-1.0, 1.0, 0.0], 1, 1, -1.0, 1.0);
        assert_eq!(p.get(0, 0), Some([0, 255, 128]));
        assert_eq!(upscale(&p, 2).get(1, 1), Some([0, 255, 128]));
    }
}

//! Occluders: random convex polygons filled with photo crops or flat/striped colour, pasted
//! over the ground-truth objects.

pub(super) struct Occluder {
    /// Polygon vertices (px), counter-clockwise in image coordinates.
    pub(super) poly: Vec<[f32; 2]>,
    /// Photo index and offset, or a colour pair with stripes.
    pub(super) fill: OccluderFill,
}

pub(super) enum OccluderFill {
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

pub(super) fn inside_convex(poly: &[[f32; 2]], x: f32, y: f32) -> bool {
    let n = poly.len();
    (0..n).all(|i| {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]) >= 0.0
    })
}

pub(super) fn inside_convex_rev(poly: &[[f32; 2]], x: f32, y: f32) -> bool {
    let n = poly.len();
    (0..n).all(|i| {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]) <= 0.0
    })
}

//! Object placement: view rotations like the LM / LM-O test data and translations that keep
//! each object in view, in range and clear of the others' bounding spheres.

use super::SceneParams;
use crate::raster::Camera;
use crate::rng::Rng;

// Small vector helpers (f64 for poses).

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(super) fn norm(a: [f64; 3]) -> f64 {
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
pub(super) fn translation_through(camera: &Camera, u: f64, v: f64, dist: f64) -> [f64; 3] {
    let ray = normalized([
        (u - camera.intrinsics.cx) / camera.intrinsics.fx,
        (v - camera.intrinsics.cy) / camera.intrinsics.fy,
        1.0,
    ]);
    [ray[0] * dist, ray[1] * dist, ray[2] * dist]
}

pub(super) struct Placer<'a> {
    pub(super) camera: &'a Camera,
    pub(super) params: &'a SceneParams,
    pub(super) placed: Vec<([f64; 3], f64)>,
    pub(super) cluster: Option<[f64; 3]>,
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
    pub(super) fn place(&mut self, rng: &mut Rng, r: f64) -> Option<[f64; 3]> {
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

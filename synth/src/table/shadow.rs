//! The main light's shadow map: the shadow casters rasterised from the light, and the
//! percentage-closer filtered visibility of a camera-frame point.

use sccn_core::pnp::CameraIntrinsics;

use super::{Light, compose, invert, look_at};
use crate::mesh::Mesh;
use crate::raster::{Camera, NO_ITEM, Pose, RenderItem, rasterize};

/// Distance of the shadow map's camera from the scene centre, mm (far: nearly parallel rays).
const LIGHT_DISTANCE_MM: f64 = 6000.0;
/// Height of every caster the shadow map allows for above the table, mm.
const CASTER_HEIGHT_MM: f64 = 300.0;

/// The main light's shadow map: depth and item of the nearest surface seen from the light.
pub struct ShadowMap {
    camera: Camera,
    /// Scene camera frame to light camera frame.
    cam_to_light: Pose,
    inv_z: Vec<f32>,
    item: Vec<u16>,
    step: i64,
}

impl ShadowMap {
    /// Rasterises `casters` (model-to-world poses; their index is the item index of the scene's
    /// render items) from `light`, over the scene's extent, at `size` px.
    pub fn build(
        light: &Light,
        extent: ([f64; 3], f64),
        world_to_cam: &Pose,
        casters: &[(&Mesh, Pose, u16)],
        size: (usize, usize),
        step: i64,
    ) -> Self {
        let (c, radius) = extent;
        let eye = core::array::from_fn(|i| c[i] + LIGHT_DISTANCE_MM * light.dir[i]);
        let world_to_light = look_at(eye, c, 0.0);
        let half = 0.5 * size.0.min(size.1) as f64;
        let f = half * LIGHT_DISTANCE_MM / (radius + CASTER_HEIGHT_MM);
        let camera = Camera {
            width: size.0,
            height: size.1,
            intrinsics: CameraIntrinsics::new(f, f, 0.5 * size.0 as f64, 0.5 * size.1 as f64),
        };
        let items: Vec<RenderItem<'_>> = casters
            .iter()
            .map(|(mesh, pose, _)| RenderItem {
                mesh,
                pose: compose(&world_to_light, pose),
                silhouette: false,
            })
            .collect();
        let frame = rasterize(&camera, &items);
        let inv_z = frame.inv_z.clone();
        let item = frame
            .item
            .iter()
            .map(|&k| {
                casters
                    .get(usize::from(k))
                    .map_or(NO_ITEM, |&(_, _, scene_item)| scene_item)
            })
            .collect();
        frame.recycle();
        Self {
            camera,
            cam_to_light: compose(&world_to_light, &invert(world_to_cam)),
            inv_z,
            item,
            step,
        }
    }

    /// The fraction of a 3 x 3 neighbourhood (`step` px apart) of the shadow map in which the
    /// camera-frame point `pc` of scene item `own` sees the light: 1 fully lit, 0 in shadow.
    /// An item does not shadow itself (the diffuse term darkens its far side already).
    pub fn visibility(&self, pc: [f64; 3], own: u16) -> f32 {
        let p = self.cam_to_light.transform(pc);
        if p[2] <= 0.0 {
            return 1.0;
        }
        let [u, v] = self.camera.project(p);
        let (u, v) = (libm::floor(u) as i64, libm::floor(v) as i64);
        let (w, h) = (self.camera.width as i64, self.camera.height as i64);
        let mut dark = 0u32;
        for dv in -1..=1i64 {
            for du in -1..=1i64 {
                let (x, y) = (u + du * self.step, v + dv * self.step);
                if x < 0 || y < 0 || x >= w || y >= h {
                    continue;
                }
                let i = (y * w + x) as usize;
                let (iz, it) = (self.inv_z[i], self.item[i]);
                if it == NO_ITEM || it == own || iz <= 0.0 {
                    continue;
                }
                // nearer the light than the point by more than a few mm
                if 1.0 / f64::from(iz) < p[2] - 3.0 {
                    dark += 1;
                }
            }
        }
        1.0 - dark as f32 / 9.0
    }
}

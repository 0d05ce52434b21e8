//! The table layout's staged scene: objects, clutter and table as render items, their
//! materials and the lights (with the main light's shadow map).

use super::shading::{Lighting, Material, TableLighting, normalize_f32, sample_material};
use super::{SceneAssets, SceneError, SceneParams};
use crate::mesh::Mesh;
use crate::raster::{Camera, NO_ITEM, Pose, RenderItem};
use crate::rng::Rng;
use crate::table::{ShadowMap, TableParams};

/// Ground-truth items (object index, model-to-camera pose), render items (ground-truth
/// objects first, then the clutter and the table), their materials and the lighting.
type StagedScene<'a> = (
    Vec<(usize, Pose)>,
    Vec<RenderItem<'a>>,
    Vec<Material>,
    Lighting,
);

/// Steps 1-2 of [`render_image`](super::render_image) for the table layout.
pub(super) fn table_scene<'a>(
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

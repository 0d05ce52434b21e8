//! One synthetic image: pose sampling, backgrounds, rasterisation, shading, cut-and-paste
//! occluders, camera effects, and the per-instance ground truth (masks, coord image, BOP info,
//! contour map).
//!
//! Everything random comes from one [`Rng`] seeded per image, drawn in a fixed order, so an image
//! depends only on its seed (not on the thread that renders it).

mod backgrounds;
mod effects;
mod occluders;
mod placement;
mod shading;
mod table_scene;

use crate::bop::{GtInfo, calc_2d_bbox};
use crate::boximage::BoxImage;
use crate::mesh::Mesh;
use crate::raster::{Camera, NO_ITEM, Pose, RenderItem, pixel_rays, rasterize};
use crate::rng::Rng;
use crate::table::{TableAssets, TableParams};

pub(crate) use backgrounds::{photo_background, procedural_background};
pub use effects::normal_quantiles;
pub use placement::{sample_rotation, view_rotation};

use backgrounds::random_color;
use effects::{
    WhiteBalance, chromatic_shift, fill_normal, gaussian_blur, quantize, scaled_normal_table,
};
use occluders::{Occluder, OccluderFill, inside_convex, inside_convex_rev};
use placement::{Placer, translation_through};
use shading::{
    Lighting, Material, normalize_f32, sample_material, shade_pixel, shade_pixel_lights,
};
use table_scene::table_scene;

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

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;

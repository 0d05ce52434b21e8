//! `sccn-synth-masks`: ground-truth masks and coordinate images for an existing BOP scene that
//! has none (the real LM-O dev frames), rendered from its `scene_gt.json` poses with the
//! renderer: `mask/IM_GT.png` (the object alone), `mask_visib/IM_GT.png` (z-buffered among the
//! annotated objects), 0/255, and `coord/IM_GT.png` (the model point seen at each visible pixel,
//! 16-bit RGB over the `models_info.json` box, as sccn-synth writes them), so that the tools that
//! read a rendered split's ground truth (`sccn pose-bench`, `sccn diagnose`) run on real frames.
//!
//! What this misses: occluders that are not annotated (the clutter of a real scene, hands,
//! the table's edge) do not hide anything, so a rendered visible mask can hold pixels the
//! camera saw as something else; and a mesh that differs from the real object's shape moves
//! the outline by that difference. The summary compares the rendered visible pixels with the
//! scene's `px_count_visib` (from real depth) where `scene_gt_info.json` has it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use sccn_core::pnp::CameraIntrinsics;
use sccn_synth::boximage::BoxImage;
use sccn_synth::dataset::{ModelInfo, encode_coord_png, read_models_info};
use sccn_synth::mesh::Mesh;
use sccn_synth::raster::{Camera, Pose, RenderItem, pixel_rays, rasterize};

/// Render ground-truth masks (mask/, mask_visib/) and coordinate images (coord/) of an existing
/// BOP scene from its poses.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// BOP scene directory (DATASET/SPLIT/SCENE, with scene_gt.json and scene_camera.json).
    #[arg(long, value_name = "DIR")]
    scene: PathBuf,
    /// Folder with obj_XXXXXX.ply and models_info.json (default: DATASET/models).
    #[arg(long, value_name = "DIR")]
    models: Option<PathBuf>,
    /// BOP camera.json for the image size (default: DATASET/camera.json); K comes from
    /// scene_camera.json per image.
    #[arg(long, value_name = "FILE")]
    camera: Option<PathBuf>,
    /// Replace masks and coordinate images that exist already (a synthetic split's own are
    /// exact: keep them).
    #[arg(long)]
    force: bool,
}

/// Why the masks could not be written.
#[derive(Debug, thiserror::Error)]
enum MaskError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {what}")]
    Invalid { path: PathBuf, what: String },
    #[error(transparent)]
    Synth(#[from] sccn_synth::dataset::SynthError),
    #[error(transparent)]
    Mesh(#[from] sccn_synth::mesh::MeshError),
    #[error(transparent)]
    Image(#[from] sccn_readers::imageio::ImageIoError),
}

fn read_json(path: &Path) -> Result<serde_json::Value, MaskError> {
    let text = std::fs::read_to_string(path).map_err(|source| MaskError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| MaskError::Invalid {
        path: path.to_path_buf(),
        what: format!("not valid JSON: {e}"),
    })
}

fn numbers<const N: usize>(
    v: &serde_json::Value,
    path: &Path,
    what: &str,
) -> Result<[f64; N], MaskError> {
    let bad = || MaskError::Invalid {
        path: path.to_path_buf(),
        what: format!("'{what}' is not {N} numbers"),
    };
    let a = v.as_array().ok_or_else(bad)?;
    if a.len() != N {
        return Err(bad());
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x.as_f64().filter(|f| f.is_finite()).ok_or_else(bad)?;
    }
    Ok(out)
}

/// One annotated instance.
struct GtEntry {
    obj_id: u32,
    pose: Pose,
}

/// What one image's masks hold: per instance, rendered visible pixels and the scene's count.
struct ImageMasks {
    visible: Vec<u64>,
    annotated: Vec<Option<u64>>,
}

/// Renders and writes the masks of every image of `scene`; returns per image the counts.
fn write_masks(
    scene: &Path,
    models: &Path,
    size: (usize, usize),
    force: bool,
) -> Result<BTreeMap<u32, ImageMasks>, MaskError> {
    let gt_path = scene.join("scene_gt.json");
    let cam_path = scene.join("scene_camera.json");
    let gt = read_json(&gt_path)?;
    let cams = read_json(&cam_path)?;
    let info_path = scene.join("scene_gt_info.json");
    let info = if info_path.is_file() {
        Some(read_json(&info_path)?)
    } else {
        None
    };
    let gt_map = gt.as_object().ok_or_else(|| MaskError::Invalid {
        path: gt_path.clone(),
        what: "not an object of images".into(),
    })?;
    let infos_path = models.join("models_info.json");
    let infos = read_models_info(&infos_path)?;
    for sub in ["mask", "mask_visib", "coord"] {
        let d = scene.join(sub);
        if d.is_dir()
            && !force
            && std::fs::read_dir(&d)
                .map(|mut r| r.next().is_some())
                .unwrap_or(false)
        {
            return Err(MaskError::Invalid {
                path: d,
                what: "holds ground truth already (--force replaces it)".into(),
            });
        }
        std::fs::create_dir_all(&d).map_err(|source| MaskError::Io { path: d, source })?;
    }
    let mut meshes: BTreeMap<u32, Mesh> = BTreeMap::new();
    let mut out = BTreeMap::new();
    for (key, entries) in gt_map {
        let im_id: u32 = key.parse().map_err(|_| MaskError::Invalid {
            path: gt_path.clone(),
            what: format!("key {key:?} is not an image id"),
        })?;
        let list = entries.as_array().ok_or_else(|| MaskError::Invalid {
            path: gt_path.clone(),
            what: format!("image {im_id}: not a list"),
        })?;
        let mut insts = Vec::new();
        for e in list {
            let r: [f64; 9] = numbers(&e["cam_R_m2c"], &gt_path, "cam_R_m2c")?;
            let t: [f64; 3] = numbers(&e["cam_t_m2c"], &gt_path, "cam_t_m2c")?;
            let obj_id = e["obj_id"]
                .as_u64()
                .and_then(|v| u32::try_from(v).ok())
                .ok_or_else(|| MaskError::Invalid {
                    path: gt_path.clone(),
                    what: format!("image {im_id}: bad obj_id"),
                })?;
            insts.push(GtEntry {
                obj_id,
                pose: sccn_readers::bop::pose_from_rt(&r, t),
            });
        }
        for g in &insts {
            if let std::collections::btree_map::Entry::Vacant(e) = meshes.entry(g.obj_id) {
                let p = models.join(format!("obj_{:06}.ply", g.obj_id));
                e.insert(Mesh::load(&p, [1.0; 3])?);
            }
        }
        let k: [f64; 9] = numbers(&cams[key]["cam_K"], &cam_path, &format!("{key}/cam_K"))?;
        let camera = Camera {
            width: size.0,
            height: size.1,
            intrinsics: CameraIntrinsics::new(k[0], k[4], k[2], k[5]),
        };
        let mut items = Vec::with_capacity(insts.len());
        for g in &insts {
            let Some(mesh) = meshes.get(&g.obj_id) else {
                continue;
            };
            items.push(RenderItem {
                mesh,
                pose: g.pose,
                silhouette: true,
            });
        }
        let frame = rasterize(&camera, &items);
        let (w, h) = size;
        let mut boxes = Vec::with_capacity(insts.len());
        for g in &insts {
            let info =
                infos
                    .iter()
                    .find(|m| m.obj_id == g.obj_id)
                    .ok_or_else(|| MaskError::Invalid {
                        path: infos_path.clone(),
                        what: format!("no entry for object {}", g.obj_id),
                    })?;
            boxes.push(info);
        }
        let coords = coord_images(&frame, &items, &camera, &boxes);
        let mut counts = ImageMasks {
            visible: Vec::new(),
            annotated: Vec::new(),
        };
        for (i, _) in insts.iter().enumerate() {
            let visib: Vec<u8> = frame
                .item
                .iter()
                .map(|&it| if usize::from(it) == i { 255 } else { 0 })
                .collect();
            let full = frame.silhouettes[i]
                .as_ref()
                .map_or_else(|| vec![0u8; w * h], |s| s.mask.to_full());
            let name = format!("{im_id:06}_{i:06}.png");
            sccn_readers::imageio::save_png(&scene.join("mask").join(&name), &full, w, h, 1)?;
            sccn_readers::imageio::save_png(
                &scene.join("mask_visib").join(&name),
                &visib,
                w,
                h,
                1,
            )?;
            let coord_path = scene.join("coord").join(&name);
            let png = encode_coord_png(&coords[i]).map_err(|e| MaskError::Invalid {
                path: coord_path.clone(),
                what: e.to_string(),
            })?;
            std::fs::write(&coord_path, png).map_err(|source| MaskError::Io {
                path: coord_path.clone(),
                source,
            })?;
            counts
                .visible
                .push(visib.iter().filter(|&&v| v != 0).count() as u64);
            counts.annotated.push(
                info.as_ref()
                    .and_then(|v| v[key][i]["px_count_visib"].as_u64()),
            );
        }
        frame.recycle();
        out.insert(im_id, counts);
    }
    Ok(out)
}

/// Per render item, the 16-bit coordinate image over its silhouette's box: at each pixel where
/// the item is the nearest surface, `round((p - min) / size * 65535)` per axis of the model point
/// `p` seen there (perspective-correct vertex weights, as the renderer's own `coord/` images).
fn coord_images(
    frame: &sccn_synth::raster::Frame,
    items: &[RenderItem<'_>],
    camera: &Camera,
    boxes: &[&ModelInfo],
) -> Vec<BoxImage<[u16; 3]>> {
    let (w, h) = (frame.width, frame.height);
    let mut coords: Vec<BoxImage<[u16; 3]>> = (0..items.len())
        .map(|k| {
            frame.silhouettes[k]
                .as_ref()
                .map_or_else(|| BoxImage::empty(w, h), |s| BoxImage::zeros_like(&s.mask))
        })
        .collect();
    let Some([u0, v0, u1, v1]) = frame.covered else {
        return coords;
    };
    let (ray_x, ray_y) = pixel_rays(camera);
    for (v, &ry) in (v0..=v1).zip(&ray_y[v0..=v1]) {
        for (u, &rx) in (u0..=u1).zip(&ray_x[u0..=u1]) {
            let Some(fr) = frame.fragment_on_ray(items, v * w + u, [rx, ry, 1.0]) else {
                continue;
            };
            let (Some(info), Some(item)) = (boxes.get(fr.item), items.get(fr.item)) else {
                continue;
            };
            let Some(bi) = coords[fr.item].index(u, v) else {
                continue;
            };
            let positions = &item.mesh.positions;
            let [a, b, c] = fr.face.map(|x| x as usize);
            let wf = fr.weights_f64;
            let mut q = [0u16; 3];
            for (ch, qc) in q.iter_mut().enumerate() {
                let pm = wf[0] * f64::from(positions[a][ch])
                    + wf[1] * f64::from(positions[b][ch])
                    + wf[2] * f64::from(positions[c][ch]);
                let x = (pm - info.min[ch]) * (65535.0 / info.size[ch]);
                *qc = (x.clamp(0.0, 65535.0) + 0.5) as u16;
            }
            coords[fr.item].data[bi] = q;
        }
    }
    coords
}

fn main() -> ExitCode {
    let a = Args::parse();
    let dataset = a
        .scene
        .parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let models = a.models.unwrap_or_else(|| dataset.join("models"));
    let camera = a.camera.unwrap_or_else(|| dataset.join("camera.json"));
    let run = || -> Result<BTreeMap<u32, ImageMasks>, MaskError> {
        let cam = sccn_synth::dataset::read_camera(&camera)?;
        write_masks(&a.scene, &models, (cam.width, cam.height), a.force)
    };
    match run() {
        Ok(images) => {
            let (mut n, mut rendered, mut annotated) = (0usize, 0u64, 0u64);
            for m in images.values() {
                for (v, a) in m.visible.iter().zip(&m.annotated) {
                    n += 1;
                    if let Some(a) = a {
                        rendered += v;
                        annotated += a;
                    }
                }
            }
            println!(
                "{}: masks and coordinates of {} instances in {} images -> mask/, mask_visib/, coord/",
                a.scene.display(),
                n,
                images.len()
            );
            if annotated > 0 {
                println!(
                    "rendered visible pixels / scene_gt_info px_count_visib: {:.3} (above 1: \
                     pixels that unannotated occluders hide in the real frames)",
                    rendered as f64 / annotated as f64
                );
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Two cubes, the second behind the first and partly hidden by it.
    #[test]
    fn visible_masks_are_z_buffered_among_the_annotated_objects() {
        let root = std::env::temp_dir().join(format!("sccn-synth-masks-{}", std::process::id()));
        let scene = root.join("test/000000");
        let models = root.join("models");
        std::fs::create_dir_all(&scene).unwrap();
        std::fs::create_dir_all(&models).unwrap();
        std::fs::write(
            models.join("obj_000001.ply"),
            Mesh::cube(60.0, [1.0, 0.0, 0.0]).to_ascii_ply(),
        )
        .unwrap();
        std::fs::write(
            models.join("models_info.json"),
            r#"{"1": {"diameter": 103.9, "min_x": -30, "min_y": -30, "min_z": -30,
                      "size_x": 60, "size_y": 60, "size_z": 60}}"#,
        )
        .unwrap();
        std::fs::write(
            scene.join("scene_gt.json"),
            r#"{"0": [
              {"cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,600], "obj_id": 1},
              {"cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [40,0,800], "obj_id": 1}]}"#,
        )
        .unwrap();
        std::fs::write(
            scene.join("scene_camera.json"),
            r#"{"0": {"cam_K": [500,0,160,0,500,120,0,0,1], "depth_scale": 1.0}}"#,
        )
        .unwrap();
        let counts = write_masks(&scene, &models, (320, 240), false).unwrap();
        let read = |sub: &str, k: usize| {
            image::open(scene.join(sub).join(format!("000000_{k:06}.png")))
                .unwrap()
                .to_luma8()
                .into_raw()
        };
        let (full0, vis0, full1, vis1) = (
            read("mask", 0),
            read("mask_visib", 0),
            read("mask", 1),
            read("mask_visib", 1),
        );
        let on = |m: &[u8]| m.iter().filter(|&&v| v == 255).count();
        // The front cube is whole; the back one loses the part behind it.
        assert_eq!(full0, vis0);
        assert!(
            on(&vis1) > 0 && on(&vis1) < on(&full1),
            "{} {}",
            on(&vis1),
            on(&full1)
        );
        // Visible masks are disjoint, inside the full ones, and what the summary counted.
        for i in 0..vis0.len() {
            assert!(!(vis0[i] == 255 && vis1[i] == 255));
            assert!(vis1[i] == 0 || full1[i] == 255);
            assert!(full0[i] == 0 || full0[i] == 255);
        }
        // The front cube's silhouette, seen along its axis: its front face, 60 mm at 570 mm
        // with f = 500, 52.6 px wide.
        let side = (on(&full0) as f64).sqrt();
        assert!((side - 60.0 / 570.0 * 500.0).abs() < 1.5, "{side}");
        assert_eq!(counts[&0].visible, vec![on(&vis0) as u64, on(&vis1) as u64]);
        // Coordinates: where each cube is visible and nowhere else; at the image centre the
        // front cube's front face (model z = -30) about its axis.
        let coord = |k: usize| {
            image::open(scene.join("coord").join(format!("000000_{k:06}.png")))
                .unwrap()
                .into_rgb16()
        };
        let (c0, c1) = (coord(0), coord(1));
        for (i, (p0, p1)) in c0.pixels().zip(c1.pixels()).enumerate() {
            assert_eq!(p0.0 != [0; 3], vis0[i] == 255, "pixel {i}");
            assert_eq!(p1.0 != [0; 3], vis1[i] == 255, "pixel {i}");
        }
        let mm = |q: u16| f64::from(q) / 65535.0 * 60.0 - 30.0;
        let centre = c0.get_pixel(160, 120).0.map(mm);
        assert!(centre[0].abs() < 1.5 && centre[1].abs() < 1.5, "{centre:?}");
        assert!((centre[2] + 30.0).abs() < 0.01, "{centre:?}");
        // Existing masks are kept unless forced.
        assert!(matches!(
            write_masks(&scene, &models, (320, 240), false),
            Err(MaskError::Invalid { .. })
        ));
        assert!(write_masks(&scene, &models, (320, 240), true).is_ok());
        // A missing mesh or models_info.json is an error that names the file.
        let info = std::fs::read(models.join("models_info.json")).unwrap();
        std::fs::remove_file(models.join("models_info.json")).unwrap();
        let e = write_masks(&scene, &models, (320, 240), true)
            .err()
            .unwrap();
        assert!(e.to_string().contains("models_info.json"), "{e}");
        std::fs::write(models.join("models_info.json"), info).unwrap();
        std::fs::remove_file(models.join("obj_000001.ply")).unwrap();
        let e = write_masks(&scene, &models, (320, 240), true)
            .err()
            .unwrap();
        assert!(e.to_string().contains("obj_000001.ply"), "{e}");
    }
}

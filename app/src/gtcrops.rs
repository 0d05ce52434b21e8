//! Ground-truth crops of a rendered BOP split (sccn-synth's layout, with `coord/` images): the
//! crop the runner would make from a perfect segmentation, the colour-code net's input for it,
//! and the exact colour-code output (SPEC 5 planes) from the coordinate image.
//!
//! The box is the visible mask's extent, widened by one 8-px cell on each side (SPEC 3's
//! dilation) and snapped outwards to the cell grid, clipped to the image (the training code's
//! `CCSamples` without augmentation does the same). The crop is SPEC 4's (core
//! [`crop_for_colorcode`]): RGB, the core's contour map of the frame, and probability planes at
//! the package's segmentation downscale made from the ground-truth visible masks (block means).
//! Exact codes are the core's [`ColorCodeSpec::encode`] of the model point that the coordinate
//! image holds at each crop pixel's nearest image pixel (as the contour is cropped), 0 off the
//! visible mask.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use sccn_core::colorcode::ColorCodeSpec;
use sccn_core::crop::{CropParams, CropSources, CropTransform, crop_for_colorcode};
use sccn_core::image::{GrayView, GrayViewMut, PlanarF32View, PlanarF32ViewMut};
use sccn_core::mask::ObjectBox;

use crate::bop::{self, BopDataset, GtPose, ModelInfo};
use crate::imageio;

/// Cell size of the mask stage (SPEC 3), px.
pub const CELL_PX: i64 = 8;

/// One ground-truth instance of a split.
#[derive(Debug, Clone, PartialEq)]
pub struct GtInstance {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Index of the instance in the image's `scene_gt.json` list.
    pub gt_index: usize,
    /// The pose.
    pub pose: GtPose,
    /// Visible fraction (`scene_gt_info.json`).
    pub visib_fract: f64,
}

/// The instances of `objects` in every scene of `split` with a visible fraction of at least
/// `min_visib`, in scene, image and list order.
pub fn list_instances(
    ds: &BopDataset,
    split: &str,
    objects: &[u32],
    min_visib: f64,
) -> anyhow::Result<Vec<GtInstance>> {
    let dir = ds.root.join(split);
    let mut scenes: Vec<u32> = std::fs::read_dir(&dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .filter_map(|e| e.file_name().to_str().and_then(|s| s.parse().ok()))
        .collect();
    scenes.sort_unstable();
    if scenes.is_empty() {
        bail!("{}: no scene directories", dir.display());
    }
    let mut out = Vec::new();
    for scene_id in scenes {
        let scene = ds.scene(split, scene_id)?;
        let info = bop::read_scene_gt_info(&scene.dir.join("scene_gt_info.json"))?;
        for (im_id, gts) in &scene.gt {
            let infos = info.get(im_id).map(Vec::as_slice).unwrap_or(&[]);
            if infos.len() != gts.len() {
                bail!(
                    "{}: image {im_id} has {} poses and {} gt_info entries",
                    scene.dir.display(),
                    gts.len(),
                    infos.len()
                );
            }
            for (k, (g, inf)) in gts.iter().zip(infos).enumerate() {
                if objects.contains(&g.obj_id) && inf.visib_fract >= min_visib {
                    out.push(GtInstance {
                        scene_id,
                        im_id: *im_id,
                        gt_index: k,
                        pose: g.clone(),
                        visib_fract: inf.visib_fract,
                    });
                }
            }
        }
    }
    Ok(out)
}

/// `n` indices spread evenly over `0..len` (`floor(i (len - 1) / (n - 1))`, NumPy's
/// `linspace(...).astype(int)`); all of them when `n >= len`.
pub fn spread(len: usize, n: usize) -> Vec<usize> {
    if n >= len {
        return (0..len).collect();
    }
    if n == 1 {
        return vec![0];
    }
    (0..n).map(|i| i * (len - 1) / (n - 1)).collect()
}

/// The box of a visible mask (`width x height`, nonzero = visible): its extent widened by one
/// cell, snapped outwards to the cell grid and clipped to the image. `None` for an empty mask.
pub fn crop_box(mask: &[u8], width: usize, height: usize) -> Option<ObjectBox> {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for y in 0..height {
        for x in 0..width {
            if mask[y * width + x] != 0 {
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x + 1);
                y1 = y1.max(y + 1);
            }
        }
    }
    if x0 == usize::MAX {
        return None;
    }
    let snap_lo = |v: usize| ((v as i64 - CELL_PX).div_euclid(CELL_PX) * CELL_PX).max(0);
    let snap_hi = |v: usize, lim: usize| {
        (((v as i64 + CELL_PX) + CELL_PX - 1).div_euclid(CELL_PX) * CELL_PX).min(lim as i64)
    };
    Some(ObjectBox {
        x0: snap_lo(x0) as u32,
        y0: snap_lo(y0) as u32,
        x1: snap_hi(x1, width) as u32,
        y1: snap_hi(y1, height) as u32,
    })
}

/// A frame of the split with what its crops read.
pub struct GtFrame {
    /// Image size.
    pub width: usize,
    /// Image size.
    pub height: usize,
    /// RGB, packed.
    pub rgb: imageio::RgbImage,
    /// The core's contour map (0/1).
    pub contour: Vec<u8>,
    /// Probability planes (K + 1) at the segmentation downscale: plane k = block mean of the
    /// visible masks of the object with class index k.
    pub probabilities: Vec<f32>,
    /// Visible mask (0/1) of each ground-truth instance, by list index.
    pub masks: BTreeMap<usize, Vec<u8>>,
    /// Camera.
    pub camera: crate::camera::Camera,
    /// Scene directory.
    pub scene_dir: PathBuf,
}

fn read_gray(path: &Path, width: usize, height: usize) -> anyhow::Result<Vec<u8>> {
    let img = image::ImageReader::open(path)
        .with_context(|| format!("cannot open {}", path.display()))?
        .decode()
        .with_context(|| format!("cannot decode {}", path.display()))?
        .into_luma8();
    if img.width() as usize != width || img.height() as usize != height {
        bail!(
            "{}: {}x{}, the image is {width}x{height}",
            path.display(),
            img.width(),
            img.height()
        );
    }
    Ok(img
        .into_raw()
        .into_iter()
        .map(|v| u8::from(v != 0))
        .collect())
}

/// Model points (mm) of a 16-bit coordinate image (`round((x - min) / size * 65535)` per axis,
/// box of `models_info`), row-major.
pub fn read_coord(
    path: &Path,
    info: &ModelInfo,
    width: usize,
    height: usize,
) -> anyhow::Result<Vec<[f32; 3]>> {
    let img = image::ImageReader::open(path)
        .with_context(|| format!("cannot open {}", path.display()))?
        .decode()
        .with_context(|| format!("cannot decode {}", path.display()))?
        .into_rgb16();
    if img.width() as usize != width || img.height() as usize != height {
        bail!("{}: not {width}x{height}", path.display());
    }
    let min = [info.min_x, info.min_y, info.min_z];
    let size = [info.size_x, info.size_y, info.size_z];
    Ok(img
        .pixels()
        .map(|p| [0, 1, 2].map(|i| (f64::from(p.0[i]) / 65535.0 * size[i] + min[i]) as f32))
        .collect())
}

impl GtFrame {
    /// Reads image `im_id` of `scene_dir`: RGB, contour map at `contour_threshold`, the visible
    /// masks of `gts`, and probability planes for `classes` (object id -> class index 1..=K) at
    /// downscale `d`.
    pub fn load(
        scene: &bop::BopScene,
        im_id: u32,
        contour_threshold: u32,
        classes: &BTreeMap<u32, usize>,
        d: usize,
    ) -> anyhow::Result<Self> {
        let rgb = imageio::load_rgb(&scene.rgb_path(im_id))?;
        let (w, h) = (rgb.width, rgb.height);
        let contour = crate::session::contour_buffer(&rgb, contour_threshold)?;
        let gts = scene.gt.get(&im_id).map(Vec::as_slice).unwrap_or(&[]);
        let k = classes.values().copied().max().unwrap_or(0);
        let (pw, ph) = (w.div_ceil(d), h.div_ceil(d));
        let mut probabilities = vec![0f32; (k + 1) * pw * ph];
        let mut masks = BTreeMap::new();
        for (gi, g) in gts.iter().enumerate() {
            let Some(&class) = classes.get(&g.obj_id) else {
                continue;
            };
            let path = scene
                .dir
                .join("mask_visib")
                .join(format!("{im_id:06}_{gi:06}.png"));
            let m = read_gray(&path, w, h)?;
            let plane = &mut probabilities[class * pw * ph..(class + 1) * pw * ph];
            for (y, row) in m.chunks(w).enumerate() {
                for (x, &v) in row.iter().enumerate() {
                    if v != 0 {
                        let (bx, by) = (x / d, y / d);
                        let bw = (w - bx * d).min(d);
                        let bh = (h - by * d).min(d);
                        let p = &mut plane[by * pw + bx];
                        *p = (*p + 1.0 / (bw * bh) as f32).min(1.0);
                    }
                }
            }
            masks.insert(gi, m);
        }
        Ok(Self {
            width: w,
            height: h,
            rgb,
            contour,
            probabilities,
            masks,
            camera: scene.camera(im_id)?,
            scene_dir: scene.dir.clone(),
        })
    }
}

/// One crop: the colour-code net's input, the contour crop, the exact code planes.
pub struct GtCrop {
    /// The box.
    pub bbox: ObjectBox,
    /// Crop -> image.
    pub transform: CropTransform,
    /// Net input, `(5 [+ K]) x S x S`.
    pub cc_input: Vec<f32>,
    /// Contour crop, 0/1, `S x S`.
    pub contour: Vec<u8>,
    /// Exact colour-code output, `6 x S x S` (codes, then symmetry signs; 0 off the object).
    pub exact: Vec<f32>,
}

/// The crop of instance `gt_index` of `frame` (object `obj_id` with class index `class`, `k`
/// objects in the package) at crop size `s`, with exact codes from its coordinate image.
#[allow(clippy::too_many_arguments)]
pub fn make_crop(
    frame: &GtFrame,
    im_id: u32,
    gt_index: usize,
    class: usize,
    k: usize,
    s: usize,
    d: usize,
    spec: &ColorCodeSpec,
    info: &ModelInfo,
) -> anyhow::Result<GtCrop> {
    let (w, h) = (frame.width, frame.height);
    let mask = frame
        .masks
        .get(&gt_index)
        .with_context(|| format!("image {im_id}: no visible mask of instance {gt_index}"))?;
    let bbox = crop_box(mask, w, h)
        .with_context(|| format!("image {im_id}: instance {gt_index} has no visible pixel"))?;
    let planes: Vec<usize> = (0..=k).collect();
    let sources = CropSources {
        rgb: frame.rgb.view().context("image buffer")?,
        contour: GrayView::packed(&frame.contour, w, h).map_err(|e| anyhow::anyhow!("{e}"))?,
        probabilities: PlanarF32View::packed(
            &frame.probabilities,
            k + 1,
            w.div_ceil(d),
            h.div_ceil(d),
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?,
        prob_downscale: d,
        target: class,
        objects: if k > 1 { &planes[1..] } else { &[] },
    };
    let ch = 5 + if k > 1 { k } else { 0 };
    let mut cc_input = vec![0f32; ch * s * s];
    let mut contour = vec![0u8; s * s];
    let transform = {
        let mut tensor = PlanarF32ViewMut::packed(&mut cc_input, ch, s, s)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut cview =
            GrayViewMut::packed(&mut contour, s, s).map_err(|e| anyhow::anyhow!("{e}"))?;
        crop_for_colorcode(
            &sources,
            &bbox,
            &CropParams { size: s },
            &mut tensor,
            Some(&mut cview),
            None,
        )
        .map_err(|e| anyhow::anyhow!("crop of image {im_id}: {e}"))?
    };
    let path = frame
        .scene_dir
        .join("coord")
        .join(format!("{im_id:06}_{gt_index:06}.png"));
    let coord = read_coord(&path, info, w, h)?;
    let n = s * s;
    let mut exact = vec![0f32; 6 * n];
    for j in 0..s {
        for i in 0..s {
            if !transform.is_pasted(i, j) {
                continue;
            }
            let p = transform.pixel_centre_to_image(i, j);
            let x = (p[0].floor().max(0.0) as usize).min(w - 1);
            let y = (p[1].floor().max(0.0) as usize).min(h - 1);
            if mask[y * w + x] == 0 {
                continue;
            }
            let c = spec.encode(coord[y * w + x]);
            for a in 0..3 {
                exact[a * n + j * s + i] = c.code[a];
                exact[(3 + a) * n + j * s + i] = c.sign[a];
            }
        }
    }
    Ok(GtCrop {
        bbox,
        transform,
        cc_input,
        contour,
        exact,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_numpy_linspace_floor() {
        assert_eq!(spread(10, 4), vec![0, 3, 6, 9]);
        assert_eq!(spread(3, 5), vec![0, 1, 2]);
        assert_eq!(spread(7, 1), vec![0]);
        assert_eq!(spread(201, 3), vec![0, 100, 200]);
    }

    #[test]
    fn crop_box_adds_a_cell_and_snaps_outwards() {
        let (w, h) = (64, 48);
        let mut m = vec![0u8; w * h];
        // Visible pixels x 20..=30, y 10..=12.
        for y in 10..=12 {
            for x in 20..=30 {
                m[y * w + x] = 1;
            }
        }
        // Extent [20, 31) x [10, 13) -> [12, 39) x [2, 21) -> snapped [8, 40) x [0, 24).
        let b = crop_box(&m, w, h).unwrap();
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (8, 0, 40, 24));
        // At the image border: clipped.
        let mut m = vec![0u8; w * h];
        m[(h - 1) * w + w - 1] = 1;
        let b = crop_box(&m, w, h).unwrap();
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (48, 32, 64, 48));
        assert!(crop_box(&vec![0u8; w * h], w, h).is_none());
    }
}

//! One split of a BOP dataset as the training code reads it (the layout sccn-synth writes,
//! INTERFACES.md): the frame and instance index, the colour-code settings of each object, and
//! frames decoded into memory.
//!
//! The index follows `sccn_train/bop.py`: scenes in name order (a scene without
//! `scene_gt.json` or `scene_gt_info.json` is skipped, e.g. one still being written), images in
//! id order, ground-truth entries in file order; colour-code instances are the entries of the
//! chosen objects with `visib_fract >= min_visib_fract`, at least 64 visible px and a non-empty
//! visible box.
//!
//! A decoded frame keeps the RGB image and, per instance, its visible mask and 16-bit
//! coordinates over the mask's bounding box only (they matter nowhere else): about 1 MB for a
//! 640 x 480 frame with a few objects.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use sccn_core::colorcode::{ColorCodeMode, ColorCodeSpec};

use crate::SamplerError;

/// One ground-truth entry of a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GtEntry {
    /// BOP object id.
    pub obj_id: u32,
    /// Position in the frame's ground truth (names the mask and coord files).
    pub gt_index: usize,
    /// Visible box (x, y, w, h) px, from `scene_gt_info.json`.
    pub bbox_visib: [i64; 4],
    /// Visible pixels.
    pub px_count_visib: u64,
    /// Visible fraction of the object.
    pub visib_fract: f64,
}

/// One frame of the split.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameEntry {
    /// Scene directory (`DATASET/SPLIT/SCENE`).
    pub scene_dir: PathBuf,
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Ground-truth entries in file order.
    pub gts: Vec<GtEntry>,
}

impl FrameEntry {
    /// `rgb/IM.png`, or `rgb/IM.jpg` when only that exists.
    pub fn rgb_path(&self) -> PathBuf {
        let png = self
            .scene_dir
            .join("rgb")
            .join(format!("{:06}.png", self.im_id));
        if png.is_file() {
            return png;
        }
        let jpg = self
            .scene_dir
            .join("rgb")
            .join(format!("{:06}.jpg", self.im_id));
        if jpg.is_file() { jpg } else { png }
    }

    /// `KIND/IM_GT.png` of one instance (`mask_visib`, `coord`).
    pub fn instance_path(&self, kind: &str, gt_index: usize) -> PathBuf {
        self.scene_dir
            .join(kind)
            .join(format!("{:06}_{:06}.png", self.im_id, gt_index))
    }
}

/// A colour-code instance: frame index and position of the entry in its ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InstanceRef {
    /// Frame index in the split.
    pub frame: usize,
    /// Position in the frame's `gts`.
    pub gt: usize,
}

/// The model box of `models_info.json` (mm), which the coord PNGs are quantised over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelBox {
    /// Minimum x, y, z, mm.
    pub min: [f64; 3],
    /// Size x, y, z, mm.
    pub size: [f64; 3],
}

/// The index of one split.
#[derive(Debug, Clone)]
pub struct SplitIndex {
    /// Dataset root.
    pub root: PathBuf,
    /// Split name.
    pub split: String,
    /// Frames in order.
    pub frames: Vec<FrameEntry>,
    /// Contour threshold of `sccn_objects.json` (5760 when absent).
    pub contour_threshold: u32,
    models: BTreeMap<u32, ModelBox>,
    objects: serde_json::Map<String, serde_json::Value>,
}

fn invalid(path: &Path, what: impl Into<String>) -> SamplerError {
    SamplerError::Invalid {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

fn read_json_value(path: &Path) -> Result<serde_json::Value, SamplerError> {
    let text = std::fs::read_to_string(path).map_err(|source| SamplerError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| invalid(path, format!("not valid json: {e}")))
}

fn f32_list<const N: usize>(
    path: &Path,
    v: Option<&serde_json::Value>,
    what: &str,
) -> Result<[f32; N], SamplerError> {
    let arr = v
        .and_then(|v| v.as_array())
        .ok_or_else(|| invalid(path, format!("{what}: expected a list of {N} numbers")))?;
    if arr.len() != N {
        return Err(invalid(
            path,
            format!("{what}: {} values, expected {N}", arr.len()),
        ));
    }
    let mut out = [0f32; N];
    for (o, x) in out.iter_mut().zip(arr) {
        *o = x
            .as_f64()
            .ok_or_else(|| invalid(path, format!("{what}: not a number: {x}")))?
            as f32;
    }
    Ok(out)
}

/// A colour-code mode name as `sccn_train.colorcode.parse_mode` reads it (case, hyphens and
/// underscores ignored; `symmetric` is short for `symmetric_anisotropic`).
pub fn parse_mode(name: &str) -> Option<ColorCodeMode> {
    let k: String = name
        .chars()
        .filter(|c| c.is_ascii_alphabetic())
        .map(|c| c.to_ascii_lowercase())
        .collect();
    match k.as_str() {
        "standard" => Some(ColorCodeMode::Standard),
        "anisotropic" => Some(ColorCodeMode::Anisotropic),
        "symmetricanisotropic" | "symmetric" => Some(ColorCodeMode::SymmetricAnisotropic),
        _ => None,
    }
}

impl SplitIndex {
    /// Reads the index of `root/split` (at most `max_frames` frames when given).
    pub fn open(root: &Path, split: &str, max_frames: Option<usize>) -> Result<Self, SamplerError> {
        let split_dir = root.join(split);
        if !split_dir.is_dir() {
            return Err(invalid(&split_dir, "BOP split not found"));
        }
        let info_path = root.join("models").join("models_info.json");
        let info = sccn_app::bop::read_models_info(&info_path)?;
        let models = info
            .iter()
            .map(|(&k, m)| {
                (
                    k,
                    ModelBox {
                        min: [m.min_x, m.min_y, m.min_z],
                        size: [m.size_x, m.size_y, m.size_z],
                    },
                )
            })
            .collect();
        let objs_path = root.join("sccn_objects.json");
        let (contour_threshold, objects) = if objs_path.is_file() {
            let v = read_json_value(&objs_path)?;
            let t = match v.get("contour_threshold") {
                None => sccn_core::contour::DEFAULT_CONTOUR_THRESHOLD,
                Some(t) => t
                    .as_u64()
                    .and_then(|t| u32::try_from(t).ok())
                    .ok_or_else(|| invalid(&objs_path, "contour_threshold is not a u32"))?,
            };
            let o = v
                .get("objects")
                .and_then(|o| o.as_object())
                .cloned()
                .unwrap_or_default();
            (t, o)
        } else {
            (
                sccn_core::contour::DEFAULT_CONTOUR_THRESHOLD,
                serde_json::Map::new(),
            )
        };
        let mut scenes: Vec<(String, PathBuf)> = std::fs::read_dir(&split_dir)
            .map_err(|source| SamplerError::Io {
                path: split_dir.clone(),
                source,
            })?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let p = e.path();
                (!name.is_empty() && name.bytes().all(|b| b.is_ascii_digit()) && p.is_dir())
                    .then_some((name, p))
            })
            .collect();
        scenes.sort();
        let mut frames = Vec::new();
        'scenes: for (name, dir) in scenes {
            let (gt_path, info_path) = (dir.join("scene_gt.json"), dir.join("scene_gt_info.json"));
            if !gt_path.is_file() || !info_path.is_file() {
                continue;
            }
            let scene_id: u32 = name
                .parse()
                .map_err(|_| invalid(&dir, "scene name is not a u32"))?;
            let gt = sccn_app::bop::read_scene_gt(&gt_path)?;
            let info = sccn_app::bop::read_scene_gt_info(&info_path)?;
            for (&im_id, poses) in &gt {
                let infos = info.get(&im_id).map(Vec::as_slice).unwrap_or(&[]);
                let gts = poses
                    .iter()
                    .zip(infos)
                    .enumerate()
                    .map(|(gt_index, (p, i))| GtEntry {
                        obj_id: p.obj_id,
                        gt_index,
                        bbox_visib: i.bbox_visib,
                        px_count_visib: i.px_count_visib,
                        visib_fract: i.visib_fract,
                    })
                    .collect();
                frames.push(FrameEntry {
                    scene_dir: dir.clone(),
                    scene_id,
                    im_id,
                    gts,
                });
                if max_frames.is_some_and(|m| m > 0 && frames.len() >= m) {
                    break 'scenes;
                }
            }
        }
        if frames.is_empty() {
            return Err(invalid(&split_dir, "no frames"));
        }
        Ok(Self {
            root: root.to_path_buf(),
            split: split.to_string(),
            frames,
            contour_threshold,
            models,
            objects,
        })
    }

    /// The model box of an object (`models_info.json`).
    pub fn model_box(&self, obj_id: u32) -> Result<ModelBox, SamplerError> {
        self.models.get(&obj_id).copied().ok_or_else(|| {
            invalid(
                &self.root.join("models").join("models_info.json"),
                format!("object {obj_id} is not listed"),
            )
        })
    }

    /// The colour-code spec of an object from `sccn_objects.json` (an anisotropic code over the
    /// model box of `models_info.json` when the object has no entry), with `mode` overriding the
    /// stored mode (the ablation of `--cc-mode`), as `ColorCodeSpec.from_json` in Python.
    pub fn colorcode_spec(
        &self,
        obj_id: u32,
        mode: Option<ColorCodeMode>,
    ) -> Result<ColorCodeSpec, SamplerError> {
        let path = self.root.join("sccn_objects.json");
        let spec = match self.objects.get(&obj_id.to_string()) {
            None => {
                let b = self.model_box(obj_id)?;
                ColorCodeSpec {
                    mode: mode.unwrap_or(ColorCodeMode::Anisotropic),
                    r_sym: sccn_core::colorcode::IDENTITY,
                    box_min: b.min.map(|v| v as f32),
                    box_size: b.size.map(|v| v as f32),
                    sym_axes: [false; 3],
                }
            }
            Some(e) => {
                let stored = e
                    .get("mode")
                    .and_then(|m| m.as_str())
                    .ok_or_else(|| invalid(&path, format!("object {obj_id}: no mode")))?;
                let stored = parse_mode(stored).ok_or_else(|| {
                    invalid(&path, format!("object {obj_id}: unknown mode {stored:?}"))
                })?;
                let r: [f32; 9] = match e.get("r_sym") {
                    None => [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                    v => f32_list(&path, v, "r_sym")?,
                };
                let mut sym_axes = [false; 3];
                for a in e
                    .get("sym_axes")
                    .and_then(|a| a.as_array())
                    .into_iter()
                    .flatten()
                {
                    let axis = match (a.as_str(), a.as_u64()) {
                        (Some("x"), _) | (_, Some(0)) => 0,
                        (Some("y"), _) | (_, Some(1)) => 1,
                        (Some("z"), _) | (_, Some(2)) => 2,
                        _ => {
                            return Err(invalid(
                                &path,
                                format!("object {obj_id}: bad sym axis {a}"),
                            ));
                        }
                    };
                    sym_axes[axis] = true;
                }
                ColorCodeSpec {
                    mode: mode.unwrap_or(stored),
                    r_sym: [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]],
                    box_min: f32_list(&path, e.get("box_min"), "box_min")?,
                    box_size: f32_list(&path, e.get("box_size"), "box_size")?,
                    sym_axes,
                }
            }
        };
        spec.validate()
            .map_err(|e| invalid(&path, format!("object {obj_id}: {e}")))?;
        Ok(spec)
    }

    /// The colour-code instances of `obj_ids` (see the module doc), in frame and file order.
    pub fn instances(
        &self,
        obj_ids: &[u32],
        min_visib_fract: f64,
        min_px: u64,
    ) -> Vec<InstanceRef> {
        let mut out = Vec::new();
        for (fi, fr) in self.frames.iter().enumerate() {
            for (k, g) in fr.gts.iter().enumerate() {
                if obj_ids.contains(&g.obj_id)
                    && g.visib_fract >= min_visib_fract
                    && g.px_count_visib >= min_px
                    && g.bbox_visib[2] > 0
                    && g.bbox_visib[3] > 0
                {
                    out.push(InstanceRef { frame: fi, gt: k });
                }
            }
        }
        out
    }

    /// Decodes frame `fi`: RGB, and each instance's visible mask and (with `coords`) its
    /// coordinates over the mask's box; instances of objects not in `obj_ids` are not read.
    pub fn decode(
        &self,
        fi: usize,
        obj_ids: &[u32],
        coords: bool,
    ) -> Result<DecodedFrame, SamplerError> {
        let fr = self
            .frames
            .get(fi)
            .ok_or_else(|| invalid(&self.root, format!("frame {fi} is not in the split")))?;
        let rgb = sccn_app::imageio::load_rgb(&fr.rgb_path())?;
        let (w, h) = (rgb.width, rgb.height);
        let mut instances = Vec::with_capacity(fr.gts.len());
        for g in &fr.gts {
            if !obj_ids.contains(&g.obj_id) {
                instances.push(InstanceMap::default());
                continue;
            }
            let mpath = fr.instance_path("mask_visib", g.gt_index);
            let (mw, mh, mask) = decode_mask(&mpath)?;
            if (mw, mh) != (w, h) {
                return Err(invalid(
                    &mpath,
                    format!("{mw}x{mh} mask for a {w}x{h} image"),
                ));
            }
            let Some((x0, y0, x1, y1)) = mask_box(&mask, w, h) else {
                instances.push(InstanceMap::default());
                continue;
            };
            let (bw, bh) = (x1 - x0, y1 - y0);
            let mut m = vec![0u8; bw * bh];
            for y in 0..bh {
                m[y * bw..(y + 1) * bw]
                    .copy_from_slice(&mask[(y0 + y) * w + x0..(y0 + y) * w + x1]);
            }
            let coord = if coords {
                decode_coord_box(
                    &fr.instance_path("coord", g.gt_index),
                    (w, h),
                    (x0, y0, x1, y1),
                )?
            } else {
                Vec::new()
            };
            instances.push(InstanceMap {
                x0,
                y0,
                width: bw,
                height: bh,
                mask: m,
                coord,
            });
        }
        Ok(DecodedFrame {
            width: w,
            height: h,
            rgb: rgb.data,
            instances,
        })
    }
}

/// One instance of a decoded frame over the bounding box of its visible mask.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InstanceMap {
    /// Box origin x in the frame, px.
    pub x0: usize,
    /// Box origin y in the frame, px.
    pub y0: usize,
    /// Box width, px (0: no visible pixel, or an object not sampled).
    pub width: usize,
    /// Box height, px.
    pub height: usize,
    /// Visible mask over the box, 0/1, row-major.
    pub mask: Vec<u8>,
    /// Coordinates over the box (3 per px, the coord PNG's 16-bit values).
    pub coord: Vec<u16>,
}

impl InstanceMap {
    /// True when (x, y) (frame px) is a visible pixel of the instance.
    #[inline]
    pub fn covers(&self, x: usize, y: usize) -> bool {
        x >= self.x0
            && y >= self.y0
            && x < self.x0 + self.width
            && y < self.y0 + self.height
            && self.mask[(y - self.y0) * self.width + (x - self.x0)] != 0
    }
}

/// A frame decoded into memory.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedFrame {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// RGB, 3 bytes per px, row-major.
    pub rgb: Vec<u8>,
    /// Per ground-truth entry (same order as the frame's `gts`).
    pub instances: Vec<InstanceMap>,
}

impl DecodedFrame {
    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.rgb.len()
            + self
                .instances
                .iter()
                .map(|i| i.mask.len() + 2 * i.coord.len())
                .sum::<usize>()
    }
}

fn png_reader(path: &Path) -> Result<png::Reader<std::io::BufReader<std::fs::File>>, SamplerError> {
    let f = std::fs::File::open(path).map_err(|source| SamplerError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    png::Decoder::new(std::io::BufReader::new(f))
        .read_info()
        .map_err(|e| invalid(path, format!("PNG: {e}")))
}

/// A mask PNG as 0/1 (`> 127` of an 8-bit gray image, of the first channel otherwise).
fn decode_mask(path: &Path) -> Result<(usize, usize, Vec<u8>), SamplerError> {
    let mut r = png_reader(path)?;
    let info = r.info();
    let (w, h) = (info.width as usize, info.height as usize);
    if info.bit_depth != png::BitDepth::Eight {
        return Err(invalid(path, "mask: expected an 8-bit PNG"));
    }
    let ch = info.color_type.samples();
    let mut out = vec![0u8; w * h];
    let mut y = 0;
    while let Some(row) = r
        .next_row()
        .map_err(|e| invalid(path, format!("PNG: {e}")))?
    {
        let data = row.data();
        if y >= h || data.len() < w * ch {
            return Err(invalid(path, "mask: malformed rows"));
        }
        for (o, px) in out[y * w..(y + 1) * w]
            .iter_mut()
            .zip(data.chunks_exact(ch))
        {
            *o = u8::from(px[0] > 127);
        }
        y += 1;
    }
    Ok((w, h, out))
}

/// The 16-bit RGB coord PNG over the box (x0, y0, x1, y1); rows after the box are not decoded.
fn decode_coord_box(
    path: &Path,
    size: (usize, usize),
    (x0, y0, x1, y1): (usize, usize, usize, usize),
) -> Result<Vec<u16>, SamplerError> {
    let mut r = png_reader(path)?;
    let info = r.info();
    if (info.width as usize, info.height as usize) != size {
        return Err(invalid(path, "coord image size differs from the frame"));
    }
    if info.bit_depth != png::BitDepth::Sixteen || info.color_type != png::ColorType::Rgb {
        return Err(invalid(path, "coord: expected a 16-bit RGB PNG"));
    }
    let bw = x1 - x0;
    let mut out = vec![0u16; bw * (y1 - y0) * 3];
    for y in 0..y1 {
        let row = r
            .next_row()
            .map_err(|e| invalid(path, format!("PNG: {e}")))?
            .ok_or_else(|| invalid(path, "coord: too few rows"))?;
        if y < y0 {
            continue;
        }
        let data = row.data();
        if data.len() < size.0 * 6 {
            return Err(invalid(path, "coord: short row"));
        }
        let o = &mut out[(y - y0) * bw * 3..(y - y0 + 1) * bw * 3];
        for (v, b) in o.iter_mut().zip(data[x0 * 6..x1 * 6].chunks_exact(2)) {
            *v = u16::from_be_bytes([b[0], b[1]]);
        }
    }
    Ok(out)
}

/// Bounding box (x0, y0, x1, y1) of the nonzero pixels, or `None`.
pub fn mask_box(mask: &[u8], w: usize, h: usize) -> Option<(usize, usize, usize, usize)> {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for y in 0..h {
        let row = &mask[y * w..(y + 1) * w];
        if let Some(first) = row.iter().position(|&v| v != 0) {
            let last = w - 1 - row.iter().rev().position(|&v| v != 0).unwrap_or(0);
            x0 = x0.min(first);
            x1 = x1.max(last + 1);
            y0 = y0.min(y);
            y1 = y + 1;
        }
    }
    (x1 > 0).then_some((x0, y0, x1, y1))
}

//! Loading the inputs (BOP models, camera, backgrounds, distractors) and writing a BOP dataset
//! (INTERFACES.md "Dataset on disk").
//!
//! Length: the module is about 720 lines; the rest of the file is its unit tests, kept
//! beside the private items they check.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use sccn_core::pnp::CameraIntrinsics;

use crate::bop::{self, GtPose};
use crate::boximage::BoxImage;
use crate::mesh::{Mesh, MeshError};
use crate::raster::Camera;
use crate::rng::{hash_str, mix_seed};
use crate::scene::{
    Distractor, Photo, RenderedImage, SceneAssets, SceneError, SceneLayout, SceneObject,
    SceneParams, render_image,
};
use crate::sparse_png::{SparseKind, SparsePngError, encode_sparse_png};
use crate::table::TableAssets;

/// Why a dataset could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SynthError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A JSON input is malformed or lacks a field.
    #[error("{path}: {message}")]
    Json {
        /// The JSON file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A mesh could not be loaded.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// An image could not be rendered.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// An image file could not be read or written.
    #[error("{path}: {message}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The arguments do not make a dataset (no objects, unknown id, zero size).
    #[error("{0}")]
    Config(String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// One entry of BOP `models_info.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelInfo {
    /// BOP object id.
    pub obj_id: u32,
    /// Largest vertex distance, mm.
    pub diameter: f64,
    /// min_x, min_y, min_z, mm.
    pub min: [f64; 3],
    /// size_x, size_y, size_z, mm.
    pub size: [f64; 3],
}

/// Reads `models_info.json` (sorted by object id).
pub fn read_models_info(path: &Path) -> Result<Vec<ModelInfo>, SynthError> {
    let text = fs::read_to_string(path).map_err(io_err(path))?;
    let json_err = |message: String| SynthError::Json {
        path: path.to_path_buf(),
        message,
    };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| json_err(e.to_string()))?;
    let obj = v
        .as_object()
        .ok_or_else(|| json_err("top level is not an object".into()))?;
    let mut out = Vec::new();
    for (k, e) in obj {
        let obj_id: u32 = k
            .parse()
            .map_err(|_| json_err(format!("key '{k}' is not an object id")))?;
        let f = |name: &str| -> Result<f64, SynthError> {
            e.get(name)
                .and_then(serde_json::Value::as_f64)
                .filter(|x| x.is_finite())
                .ok_or_else(|| json_err(format!("object {k}: missing or bad '{name}'")))
        };
        let info = ModelInfo {
            obj_id,
            diameter: f("diameter")?,
            min: [f("min_x")?, f("min_y")?, f("min_z")?],
            size: [f("size_x")?, f("size_y")?, f("size_z")?],
        };
        if info.size.iter().any(|s| *s <= 0.0) {
            return Err(json_err(format!("object {k}: sizes must be > 0")));
        }
        out.push(info);
    }
    out.sort_by_key(|m| m.obj_id);
    Ok(out)
}

/// Reads a BOP `camera.json` (width, height, fx, fy, cx, cy).
pub fn read_camera(path: &Path) -> Result<Camera, SynthError> {
    let text = fs::read_to_string(path).map_err(io_err(path))?;
    let json_err = |message: String| SynthError::Json {
        path: path.to_path_buf(),
        message,
    };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| json_err(e.to_string()))?;
    let f = |name: &str| -> Result<f64, SynthError> {
        v.get(name)
            .and_then(serde_json::Value::as_f64)
            .filter(|x| x.is_finite())
            .ok_or_else(|| json_err(format!("missing or bad '{name}'")))
    };
    let (width, height) = (f("width")?, f("height")?);
    if width < 1.0 || height < 1.0 || width > 16384.0 || height > 16384.0 {
        return Err(json_err(format!("bad image size {width} x {height}")));
    }
    let cam = Camera {
        width: width as usize,
        height: height as usize,
        intrinsics: CameraIntrinsics::new(f("fx")?, f("fy")?, f("cx")?, f("cy")?),
    };
    if cam.intrinsics.fx <= 0.0 || cam.intrinsics.fy <= 0.0 {
        return Err(json_err("focal lengths must be > 0".into()));
    }
    Ok(cam)
}

/// The LINEMOD object names by BOP id (others are called `obj_XXXXXX`).
pub fn object_name(obj_id: u32) -> String {
    const NAMES: [&str; 15] = [
        "ape",
        "benchvise",
        "bowl",
        "camera",
        "can",
        "cat",
        "cup",
        "driller",
        "duck",
        "eggbox",
        "glue",
        "holepuncher",
        "iron",
        "lamp",
        "phone",
    ];
    match obj_id {
        1..=15 => NAMES[obj_id as usize - 1].to_string(),
        _ => format!("obj_{obj_id:06}"),
    }
}

/// Loads the BOP object models: `obj_XXXXXX.ply` of every id in `models_info.json` (or of
/// `ids`, in the given order), with their boxes from models_info.
pub fn load_objects(
    models_dir: &Path,
    ids: Option<&[u32]>,
) -> Result<(Vec<ModelInfo>, Vec<SceneObject>), SynthError> {
    let infos = read_models_info(&models_dir.join("models_info.json"))?;
    let wanted: Vec<u32> = match ids {
        Some(ids) => ids.to_vec(),
        None => infos.iter().map(|m| m.obj_id).collect(),
    };
    if wanted.is_empty() {
        return Err(SynthError::Config("no objects selected".into()));
    }
    let mut chosen = Vec::with_capacity(wanted.len());
    for id in wanted {
        let info = infos
            .iter()
            .find(|m| m.obj_id == id)
            .ok_or_else(|| SynthError::Config(format!("object {id} is not in models_info.json")))?;
        chosen.push((id, info));
    }
    // Parsing the (ASCII) PLYs: one mesh per core, in order.
    let loaded: Vec<Result<SceneObject, SynthError>> = chosen
        .par_iter()
        .map(|&(id, info)| {
            let mesh = Mesh::load(&models_dir.join(format!("obj_{id:06}.ply")), [1.0; 3])?;
            let radius = f64::from(mesh.radius());
            Ok(SceneObject {
                obj_id: id,
                mesh,
                box_min: info.min,
                box_size: info.size,
                radius,
            })
        })
        .collect();
    let objects = loaded.into_iter().collect::<Result<Vec<_>, _>>()?;
    Ok((infos, objects))
}

/// Longest side (px) background photos are reduced to on load (memory and speed).
pub const MAX_PHOTO_SIDE: u32 = 1024;

/// Loads every `.png` / `.jpg` / `.jpeg` in a folder (sorted by name).
pub fn load_photos(dir: &Path) -> Result<Vec<Photo>, SynthError> {
    let mut paths: Vec<PathBuf> = fs::read_dir(dir)
        .map_err(io_err(dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .map(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
                .unwrap_or(false)
        })
        .collect();
    paths.sort();
    // Decoding and resizing are the slow part of start-up: one photo per core, kept in name
    // order (and the first error in name order is the one reported).
    let loaded: Vec<Result<Option<Photo>, SynthError>> =
        paths.par_iter().map(|p| load_photo(p)).collect();
    let mut out = Vec::with_capacity(loaded.len());
    for photo in loaded {
        if let Some(photo) = photo? {
            out.push(photo);
        }
    }
    Ok(out)
}

/// One background photo as RGB, reduced to [`MAX_PHOTO_SIDE`]; `None` when smaller than 2 x 2.
fn load_photo(p: &Path) -> Result<Option<Photo>, SynthError> {
    let img = image::open(p).map_err(|e| SynthError::Image {
        path: p.to_path_buf(),
        message: e.to_string(),
    })?;
    let rgb = img.to_rgb8();
    let (w, h) = rgb.dimensions();
    let (mut w, mut h) = (w as usize, h as usize);
    let mut data = rgb.into_raw();
    if w.max(h) > MAX_PHOTO_SIDE as usize {
        let s = f64::from(MAX_PHOTO_SIDE) / w.max(h) as f64;
        let nw = ((w as f64 * s) as usize).max(2);
        let nh = ((h as f64 * s) as usize).max(2);
        data = crate::resize::downscale_rgb8(&data, w, h, nw, nh).ok_or_else(|| {
            SynthError::Image {
                path: p.to_path_buf(),
                message: format!("cannot reduce {w} x {h} px to {nw} x {nh} px"),
            }
        })?;
        (w, h) = (nw, nh);
    }
    if w < 2 || h < 2 {
        return Ok(None);
    }
    Ok(Some(Photo {
        width: w,
        height: h,
        data,
    }))
}

/// Scale (mm per file unit, x y z) of the bundled extra objects, by folder name. The robosuite
/// and pybullet meshes are in metres; the pybullet duck's URDF scales it to about 13 cm and the
/// jenga block is a unit cube scaled to a real block (75 x 25 x 15 mm).
pub fn known_distractor_scale(name: &str) -> Option<[f32; 3]> {
    Some(match name {
        "can" | "milk" | "bread" | "lemon" | "mug" => [1000.0; 3],
        "duck" => [50.0; 3],
        "jenga" => [75.0, 25.0, 15.0],
        _ => return None,
    })
}

/// Loads distractors: the first `.obj` of every sub-folder (sorted). The scale comes from a
/// `scale.txt` in the folder (1 or 3 numbers, mm per unit), else [`known_distractor_scale`],
/// else metres are assumed when the mesh is smaller than 2 units, else mm. Folders without an
/// OBJ are skipped and returned by name.
pub fn load_distractors(dir: &Path) -> Result<(Vec<Distractor>, Vec<String>), SynthError> {
    let mut subdirs: Vec<PathBuf> = fs::read_dir(dir)
        .map_err(io_err(dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    subdirs.sort();
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    for d in subdirs {
        let name = d
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut objs: Vec<PathBuf> = fs::read_dir(&d)
            .map_err(io_err(&d))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension()
                    .and_then(|e| e.to_str())
                    .map(|e| e.eq_ignore_ascii_case("obj"))
                    .unwrap_or(false)
            })
            .collect();
        objs.sort();
        let Some(obj) = objs.first() else {
            skipped.push(name);
            continue;
        };
        let scale_file = d.join("scale.txt");
        let scale = if scale_file.is_file() {
            let text = fs::read_to_string(&scale_file).map_err(io_err(&scale_file))?;
            let nums: Vec<f32> = text
                .split_ascii_whitespace()
                .map(|s| s.parse::<f32>())
                .collect::<Result<_, _>>()
                .map_err(|e| SynthError::Config(format!("{}: {e}", scale_file.display())))?;
            match nums.as_slice() {
                [s] => [*s; 3],
                [x, y, z] => [*x, *y, *z],
                _ => {
                    return Err(SynthError::Config(format!(
                        "{}: want 1 or 3 numbers",
                        scale_file.display()
                    )));
                }
            }
        } else {
            known_distractor_scale(&name).unwrap_or([1.0; 3])
        };
        let mut mesh = Mesh::load(obj, scale)?;
        if !scale_file.is_file() && known_distractor_scale(&name).is_none() {
            let (lo, hi) = mesh.bounds();
            let extent = (0..3).map(|i| hi[i] - lo[i]).fold(0.0f32, f32::max);
            if extent < 2.0 {
                mesh = Mesh::load(obj, [1000.0; 3])?;
            }
        }
        // Centre on the bounding-box centre so that the placement sphere is tight.
        let (lo, hi) = mesh.bounds();
        let c = [
            0.5 * (lo[0] + hi[0]),
            0.5 * (lo[1] + hi[1]),
            0.5 * (lo[2] + hi[2]),
        ];
        for p in &mut mesh.positions {
            for i in 0..3 {
                p[i] -= c[i];
            }
        }
        let radius = f64::from(mesh.radius());
        out.push(Distractor { name, mesh, radius });
    }
    Ok((out, skipped))
}

/// What to generate.
#[derive(Clone, Debug)]
pub struct DatasetConfig {
    /// Folder with `models_info.json` and `obj_XXXXXX.ply`.
    pub models_dir: PathBuf,
    /// Folders of background photos (none: procedural backgrounds only), read in order.
    pub backgrounds_dirs: Vec<PathBuf>,
    /// BOP `camera.json`.
    pub camera_file: PathBuf,
    /// Output dataset root.
    pub out_dir: PathBuf,
    /// Number of scenes (folders).
    pub scenes: usize,
    /// Images per scene.
    pub per_scene: usize,
    /// First scene id (so that more scenes can be added to a split later).
    pub first_scene: usize,
    /// Master seed.
    pub seed: u64,
    /// Object ids to render (None: all of models_info).
    pub objects: Option<Vec<u32>>,
    /// Split folder name (`train_synth`, `test_synth`).
    pub split: String,
    /// Folder of distractor objects (sub-folders with OBJ + MTL), or None.
    pub distractors_dir: Option<PathBuf>,
    /// Scene generator knobs.
    pub params: SceneParams,
}

/// What a run produced.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Images written.
    pub images: u64,
    /// Ground-truth instances written.
    pub instances: u64,
    /// Mean visib_fract over the instances.
    pub mean_visib_fract: f64,
    /// Wall time, s.
    pub seconds: f64,
}

/// Everything loaded for a run.
#[derive(Clone, Debug)]
pub struct LoadedInputs {
    /// Camera.
    pub camera: Camera,
    /// models_info entries (all of them).
    pub infos: Vec<ModelInfo>,
    /// Objects, distractors, photos.
    pub assets: SceneAssets,
    /// Distractor folders without an OBJ (skipped).
    pub skipped_distractors: Vec<String>,
}

/// Loads the inputs of a config.
pub fn load_inputs(config: &DatasetConfig) -> Result<LoadedInputs, SynthError> {
    let camera = read_camera(&config.camera_file)?;
    let (objects, photos) = rayon::join(
        || load_objects(&config.models_dir, config.objects.as_deref()),
        || -> Result<Vec<Photo>, SynthError> {
            let mut photos = Vec::new();
            for d in &config.backgrounds_dirs {
                photos.extend(load_photos(d)?);
            }
            Ok(photos)
        },
    );
    let (infos, objects) = objects?;
    let photos = photos?;
    let (distractors, skipped_distractors) = match &config.distractors_dir {
        Some(d) => load_distractors(d)?,
        None => (Vec::new(), Vec::new()),
    };
    Ok(LoadedInputs {
        camera,
        infos,
        assets: SceneAssets {
            objects,
            distractors,
            table: match config.params.layout {
                SceneLayout::Table(_) => TableAssets::build(&photos, TABLE_ASSETS_SEED),
                SceneLayout::Free => TableAssets::default(),
            },
            photos,
        },
        skipped_distractors,
    })
}

/// The seed of the tables and primitives of the table layout: the same for every dataset, so
/// that an image depends only on its own seed and the input files.
pub const TABLE_ASSETS_SEED: u64 = 0x7AB1E;

/// The seed of one image: the master seed, the split name, scene and image id mixed.
pub fn image_seed(seed: u64, split: &str, scene: usize, im: usize) -> u64 {
    mix_seed(&[seed, hash_str(split), scene as u64, im as u64])
}

/// Pixel layout of a PNG written by [`encode_png`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PngKind {
    /// 8-bit RGB (`rgb/`).
    Rgb8,
    /// 8-bit grey (masks, contours).
    Gray8,
    /// 16-bit RGB from big-endian sample bytes (`coord/`).
    Rgb16BigEndian,
}

/// The png crate's colour type, bit depth and row filter for a kind. The filter is `Up` for
/// every kind: with the fastest deflate it was the fastest and gave the smallest files of
/// `NoFilter`, `Sub`, `Up`, `Paeth` on rendered RGB, mask and coord images (measured).
fn png_format(kind: PngKind) -> (png::ColorType, png::BitDepth, png::Filter) {
    match kind {
        PngKind::Rgb8 => (png::ColorType::Rgb, png::BitDepth::Eight, png::Filter::Up),
        PngKind::Gray8 => (
            png::ColorType::Grayscale,
            png::BitDepth::Eight,
            png::Filter::Up,
        ),
        PngKind::Rgb16BigEndian => (png::ColorType::Rgb, png::BitDepth::Sixteen, png::Filter::Up),
    }
}

fn png_encoder(
    buf: &mut Vec<u8>,
    w: usize,
    h: usize,
    kind: PngKind,
) -> png::Encoder<'_, &mut Vec<u8>> {
    let mut enc = png::Encoder::new(buf, w as u32, h as u32);
    let (color, depth, filter) = png_format(kind);
    enc.set_color(color);
    enc.set_depth(depth);
    // `Fast` and `Fastest` are the same deflate in png 0.18 (fdeflate's ultra-fast mode).
    enc.set_compression(png::Compression::Fastest);
    enc.set_filter(filter);
    enc
}

/// Encodes an image as PNG (the png crate's fastest deflate).
pub fn encode_png(
    data: &[u8],
    w: usize,
    h: usize,
    kind: PngKind,
) -> Result<Vec<u8>, png::EncodingError> {
    let mut buf = Vec::new();
    {
        let mut wr = png_encoder(&mut buf, w, h, kind).write_header()?;
        wr.write_image_data(data)?;
        wr.finish()?;
    }
    Ok(buf)
}

/// Encodes a box image as a full-size PNG with the sparse writer (zeros outside the box cost
/// O(1) per row); `put(pixels, out)` appends the sample bytes of one stored row.
fn encode_box_png<T: Copy + Default + PartialEq>(
    img: &BoxImage<T>,
    kind: SparseKind,
    put: impl Fn(&[T], &mut Vec<u8>),
) -> Result<Vec<u8>, SparsePngError> {
    let bpp = kind.bytes_per_px();
    encode_sparse_png(img.width, img.height, kind, |v, buf| match img.row(v) {
        Some((x0, r)) if !r.is_empty() => {
            put(r, buf);
            bpp * x0
        }
        _ => 0,
    })
}

/// Encodes a 0/255 mask stored over a box as a full-size 8-bit grey PNG.
pub fn encode_mask_png(mask: &BoxImage<u8>) -> Result<Vec<u8>, SparsePngError> {
    encode_box_png(mask, SparseKind::Gray8, |r, out| out.extend_from_slice(r))
}

/// Encodes a coord image stored over a box as a full-size 16-bit RGB PNG (big-endian
/// samples, zeros outside the box).
pub fn encode_coord_png(coord: &BoxImage<[u16; 3]>) -> Result<Vec<u8>, SparsePngError> {
    encode_box_png(coord, SparseKind::Rgb16, |r, out| {
        out.resize(6 * r.len(), 0);
        for (b, px) in out.chunks_exact_mut(6).zip(r) {
            b[0..2].copy_from_slice(&px[0].to_be_bytes());
            b[2..4].copy_from_slice(&px[1].to_be_bytes());
            b[4..6].copy_from_slice(&px[2].to_be_bytes());
        }
    })
}

fn write_file<E: std::fmt::Display>(
    path: &Path,
    bytes: Result<Vec<u8>, E>,
) -> Result<(), SynthError> {
    let bytes = bytes.map_err(|e| SynthError::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    fs::write(path, bytes).map_err(io_err(path))
}

/// Writes the per-image files (rgb, mask, mask_visib, coord, contour) of one image.
pub fn write_image_files(
    scene_dir: &Path,
    im: usize,
    img: &RenderedImage,
) -> Result<(), SynthError> {
    let (w, h) = (img.width, img.height);
    let file = format!("{im:06}.png");
    write_file(
        &scene_dir.join("rgb").join(&file),
        encode_png(&img.rgb, w, h, PngKind::Rgb8),
    )?;
    write_file(
        &scene_dir.join("contour").join(&file),
        encode_png(&img.contour, w, h, PngKind::Gray8),
    )?;
    for (k, inst) in img.instances.iter().enumerate() {
        let name = format!("{im:06}_{k:06}.png");
        write_file(
            &scene_dir.join("mask").join(&name),
            encode_mask_png(&inst.mask),
        )?;
        write_file(
            &scene_dir.join("mask_visib").join(&name),
            encode_mask_png(&inst.mask_visib),
        )?;
        write_file(
            &scene_dir.join("coord").join(&name),
            encode_coord_png(&inst.coord),
        )?;
    }
    Ok(())
}

/// Per-image records kept for the scene json files.
struct ImageRecord {
    gts: Vec<GtPose>,
    infos: Vec<bop::GtInfo>,
}

/// Writes the dataset-level files: camera.json (copied), models/ (models_info.json and the PLYs
/// of the chosen objects, copied) and sccn_objects.json.
pub fn write_dataset_files(
    config: &DatasetConfig,
    inputs: &LoadedInputs,
) -> Result<(), SynthError> {
    let out = &config.out_dir;
    fs::create_dir_all(out.join("models")).map_err(io_err(out))?;
    let cam_dst = out.join("camera.json");
    fs::copy(&config.camera_file, &cam_dst).map_err(io_err(&config.camera_file))?;
    let mi = config.models_dir.join("models_info.json");
    fs::copy(&mi, out.join("models").join("models_info.json")).map_err(io_err(&mi))?;
    for o in &inputs.assets.objects {
        let name = format!("obj_{:06}.ply", o.obj_id);
        let src = config.models_dir.join(&name);
        fs::copy(&src, out.join("models").join(&name)).map_err(io_err(&src))?;
    }
    let text = crate::objects::sccn_objects_json(
        &inputs.infos,
        &inputs.assets.objects,
        config.params.contour_threshold,
    );
    let p = out.join("sccn_objects.json");
    fs::write(&p, text).map_err(io_err(&p))?;
    Ok(())
}

/// Renders and writes a split: scenes `first_scene ..` with `per_scene` images each, in parallel
/// over images (rayon; bits do not depend on the thread count). `progress` is called with the
/// number of images finished so far.
pub fn generate(
    config: &DatasetConfig,
    inputs: &LoadedInputs,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Summary, SynthError> {
    if config.scenes == 0 || config.per_scene == 0 {
        return Err(SynthError::Config(
            "--scenes and --per-scene must be > 0".into(),
        ));
    }
    let start = std::time::Instant::now();
    write_dataset_files(config, inputs)?;
    let done = AtomicU64::new(0);
    let mut instances = 0u64;
    let mut visib_sum = 0.0f64;
    for scene in config.first_scene..config.first_scene + config.scenes {
        let scene_dir = config
            .out_dir
            .join(&config.split)
            .join(format!("{scene:06}"));
        for sub in ["rgb", "mask", "mask_visib", "coord", "contour"] {
            let d = scene_dir.join(sub);
            fs::create_dir_all(&d).map_err(io_err(&d))?;
        }
        let records: Vec<Result<ImageRecord, SynthError>> = (0..config.per_scene)
            .into_par_iter()
            .map(|im| {
                let seed = image_seed(config.seed, &config.split, scene, im);
                let img = render_image(&inputs.assets, &inputs.camera, &config.params, seed)?;
                write_image_files(&scene_dir, im, &img)?;
                let rec = ImageRecord {
                    gts: img
                        .instances
                        .iter()
                        .map(|g| GtPose {
                            obj_id: g.obj_id,
                            r: sccn_readers::bop::rotation_rows(&g.pose),
                            t: g.pose.translation_mm,
                        })
                        .collect(),
                    infos: img.instances.iter().map(|g| g.info.clone()).collect(),
                };
                let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                progress(d);
                Ok(rec)
            })
            .collect();
        let mut gt_entries = Vec::with_capacity(records.len());
        let mut info_entries = Vec::with_capacity(records.len());
        let mut cam_entries = Vec::with_capacity(records.len());
        let k = inputs.camera.k();
        for (im, rec) in records.into_iter().enumerate() {
            let rec = rec?;
            instances += rec.gts.len() as u64;
            visib_sum += rec.infos.iter().map(|i| i.visib_fract).sum::<f64>();
            gt_entries.push((im as u64, bop::scene_gt_value(&rec.gts)));
            info_entries.push((im as u64, bop::scene_gt_info_value(&rec.infos)));
            cam_entries.push((im as u64, bop::scene_camera_value(&k, 1.0)));
        }
        for (name, entries) in [
            ("scene_gt.json", gt_entries),
            ("scene_gt_info.json", info_entries),
            ("scene_camera.json", cam_entries),
        ] {
            let p = scene_dir.join(name);
            fs::write(&p, bop::save_json_text(&entries)).map_err(io_err(&p))?;
        }
    }
    let images = done.load(Ordering::Relaxed);
    Ok(Summary {
        images,
        instances,
        mean_visib_fract: if instances > 0 {
            visib_sum / instances as f64
        } else {
            0.0
        },
        seconds: start.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// A tiny BOP input: a 160 x 120 camera and one cube object (ASCII PLY) with models_info.
    fn tiny_inputs(dir: &Path) -> DatasetConfig {
        let models = dir.join("models");
        fs::create_dir_all(&models).unwrap();
        let cube = Mesh::cube(60.0, [0.6, 0.4, 0.2]);
        fs::write(models.join("obj_000001.ply"), cube.to_ascii_ply()).unwrap();
        fs::write(
            models.join("models_info.json"),
            r#"{"1": {"diameter": 103.923, "min_x": -30.0, "min_y": -30.0, "min_z": -30.0, "size_x": 60.0, "size_y": 60.0, "size_z": 60.0}}"#,
        )
        .unwrap();
        let camera = dir.join("camera.json");
        fs::write(
            &camera,
            r#"{"cx": 80.5, "cy": 60.25, "depth_scale": 1.0, "fx": 143.1, "fy": 143.4, "height": 120, "width": 160}"#,
        )
        .unwrap();
        DatasetConfig {
            models_dir: models,
            backgrounds_dirs: Vec::new(),
            camera_file: camera,
            out_dir: dir.join("out"),
            scenes: 2,
            per_scene: 3,
            first_scene: 0,
            seed: 9,
            objects: None,
            split: "train_synth".into(),
            distractors_dir: None,
            params: SceneParams::default(),
        }
    }

    fn all_files(root: &Path) -> Vec<(PathBuf, Vec<u8>)> {
        let mut out = Vec::new();
        let mut stack = vec![root.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    let rel = p.strip_prefix(root).unwrap().to_path_buf();
                    out.push((rel, fs::read(&p).unwrap()));
                }
            }
        }
        out.sort();
        out
    }

    #[test]
    fn same_seed_gives_byte_identical_files_for_any_thread_count() {
        let base = std::env::temp_dir().join(format!("sccn-synth-ds-{}", std::process::id()));
        let _ = fs::remove_dir_all(&base);
        let mut runs = Vec::new();
        for threads in [1usize, 2] {
            let dir = base.join(format!("t{threads}"));
            let config = tiny_inputs(&dir);
            let inputs = load_inputs(&config).unwrap();
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let s = pool
                .install(|| generate(&config, &inputs, &|_| {}))
                .unwrap();
            assert_eq!(s.images, 6);
            runs.push(all_files(&config.out_dir));
        }
        assert_eq!(runs[0].len(), runs[1].len());
        for (a, b) in runs[0].iter().zip(&runs[1]) {
            assert_eq!(a.0, b.0);
            assert!(
                a.1 == b.1,
                "{} differs between 1 and 2 threads",
                a.0.display()
            );
        }
        // The layout of INTERFACES.md, and json that parses back.
        let names: Vec<String> = runs[0].iter().map(|f| f.0.display().to_string()).collect();
        for want in [
            "camera.json",
            "models/models_info.json",
            "models/obj_000001.ply",
            "sccn_objects.json",
            "train_synth/000000/scene_gt.json",
            "train_synth/000001/scene_gt_info.json",
            "train_synth/000001/scene_camera.json",
            "train_synth/000000/rgb/000002.png",
            "train_synth/000000/contour/000002.png",
        ] {
            assert!(names.iter().any(|n| n == want), "missing {want}");
        }
        let gt_path = base.join("t1/out/train_synth/000000/scene_gt.json");
        let gt: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(&gt_path).unwrap()).unwrap();
        let n0 = gt["0"].as_array().unwrap().len();
        assert!(n0 <= 1);
        if n0 == 1 {
            assert_eq!(gt["0"][0]["obj_id"], 1);
            assert!(
                names
                    .iter()
                    .any(|n| n == "train_synth/000000/coord/000000_000000.png")
            );
            let coord = image::open(base.join("t1/out/train_synth/000000/coord/000000_000000.png"))
                .unwrap();
            assert!(matches!(coord, image::DynamicImage::ImageRgb16(_)));
        }
        // Another seed gives other images.
        let dir = base.join("other");
        let mut config = tiny_inputs(&dir);
        config.seed = 10;
        let inputs = load_inputs(&config).unwrap();
        generate(&config, &inputs, &|_| {}).unwrap();
        let other = all_files(&config.out_dir);
        let rgb = |files: &[(PathBuf, Vec<u8>)]| {
            files
                .iter()
                .find(|f| f.0.ends_with("train_synth/000000/rgb/000000.png"))
                .map(|f| f.1.clone())
        };
        assert_ne!(rgb(&other), rgb(&runs[0]));
        let _ = fs::remove_dir_all(&base);
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let base = std::env::temp_dir().join(format!("sccn-synth-bad-{}", std::process::id()));
        let _ = fs::remove_dir_all(&base);
        let mut config = tiny_inputs(&base);
        config.objects = Some(vec![7]);
        assert!(matches!(load_inputs(&config), Err(SynthError::Config(_))));
        config.objects = None;
        config.camera_file = base.join("nope.json");
        assert!(matches!(load_inputs(&config), Err(SynthError::Io { .. })));
        let _ = fs::remove_dir_all(&base);
    }
}

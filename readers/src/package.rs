//! Model package: `DIR/manifest.json` (format `sccn-package/1`, see INTERFACES.md) read into a
//! typed, validated [`ModelPackage`]: net files resolved and checked to exist, tensor shapes
//! consistent with the image size, downscale, crop size and object count, class indices 1..=K.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use sccn_core::network::TensorShape;
use serde::Deserialize;

use crate::FileError;

/// The only manifest format this reader accepts.
pub const PACKAGE_FORMAT: &str = "sccn-package/1";

/// Why a model package could not be loaded (every variant names the file it is about): the
/// readers' one error type, under this module's old name.
pub type PackageError = FileError;

#[derive(Deserialize)]
struct RawManifest {
    format: String,
    name: String,
    image: RawImage,
    contour_threshold: u32,
    segmentation: RawNet,
    colorcode: RawNet,
    crop_size: usize,
    point_budget: usize,
    #[serde(default)]
    max_instances_per_object: usize,
    ransac: RansacSettings,
    #[serde(default)]
    pose_stage: PoseStageSettings,
    objects: Vec<RawObject>,
}

#[derive(Deserialize)]
struct RawImage {
    width: usize,
    height: usize,
}

#[derive(Deserialize)]
struct RawNet {
    onnx: String,
    #[serde(default)]
    onnx_int8: Option<String>,
    input: Vec<usize>,
    output: Vec<usize>,
    #[serde(default)]
    downscale: Option<usize>,
}

#[derive(Deserialize)]
struct RawObject {
    obj_id: u32,
    name: String,
    class_index: usize,
    diameter: f64,
    model_box_min: [f64; 3],
    model_box_size: [f64; 3],
    colorcode: RawColorCode,
}

#[derive(Deserialize)]
struct RawColorCode {
    mode: String,
    r_sym: [f32; 9],
    #[serde(default)]
    sym_axes: Vec<String>,
    box_min: [f32; 3],
    box_size: [f32; 3],
}

/// RANSAC settings of the pose stage (SPEC 8).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct RansacSettings {
    /// Inlier threshold on the reprojection error, px (> 0).
    pub threshold_px: f64,
    /// Maximum number of hypotheses (>= 1).
    pub max_iterations: u32,
    /// Confidence of the adaptive stop, in (0, 1).
    pub confidence: f64,
    /// PRNG seed of the minimal samples.
    pub seed: u64,
}

/// Which pixels the pose stage samples (manifest `pose_stage.points`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointsName {
    /// SPEC 7: contour pixels on the object.
    #[default]
    Contour,
    /// Every on-object pixel.
    Foreground,
    /// Contour pixels and the pixels `interior_margin` px inside the silhouette.
    ContourAndInterior,
}

/// Pose-stage settings beyond SPEC 7-8 (manifest block `pose_stage`, optional; absent or empty
/// = SPEC): the core's [`sccn_core::posestage::PoseStageParams`] (see its docs and the
/// `pose-bench` table of benches/README.md). With `surface_grid` set, the session builds each
/// object's surface table at load time from the package's meshes, `models/obj_XXXXXX.ply`
/// (BOP's layout and names, with vertex normals) in the package directory.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseStageSettings {
    /// Candidate pixels.
    #[serde(default)]
    pub points: PointsName,
    /// Candidates need every pixel within this many crop px on the object.
    #[serde(default)]
    pub interior_margin: usize,
    /// Radius of the code window mean, crop px (0: each pixel's own code).
    #[serde(default)]
    pub code_window_radius: usize,
    /// RANSAC threshold in crop px (0: `ransac.threshold_px` in image px).
    #[serde(default)]
    pub threshold_crop_px: f64,
    /// Cells per axis of each object's surface table (0: none, SPEC; at most
    /// [`sccn_core::posestage::MAX_SURFACE_GRID`]); needs the package's meshes.
    #[serde(default)]
    pub surface_grid: usize,
    /// Scale the codes about their mean to fit the surface (needs `surface_grid`).
    #[serde(default)]
    pub rescale_codes: bool,
}

impl PoseStageSettings {
    /// The core's settings.
    pub fn params(&self) -> sccn_core::posestage::PoseStageParams {
        use sccn_core::posestage::{PointSelection, PoseStageParams};
        PoseStageParams {
            points: match self.points {
                PointsName::Contour => PointSelection::Contour,
                PointsName::Foreground => PointSelection::Foreground,
                PointsName::ContourAndInterior => PointSelection::ContourAndInterior,
            },
            interior_margin: self.interior_margin,
            code_window_radius: self.code_window_radius,
            threshold_crop_px: self.threshold_crop_px,
            rescale_codes: self.rescale_codes,
            surface_grid: self.surface_grid,
        }
    }
}

/// Colour-code mode of one object (SPEC 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorCodeModeName {
    /// `standard`: centred, scaled by the largest box side.
    Standard,
    /// `anisotropic`: each axis scaled by its own box side.
    Anisotropic,
    /// `symmetric_anisotropic`: anisotropic with folded, signed symmetric axes.
    SymmetricAnisotropic,
}

impl ColorCodeModeName {
    fn parse(s: &str) -> Option<Self> {
        match s {
            "standard" => Some(Self::Standard),
            "anisotropic" => Some(Self::Anisotropic),
            "symmetric_anisotropic" | "symmetric-anisotropic" => Some(Self::SymmetricAnisotropic),
            _ => None,
        }
    }
}

/// Colour-code settings of one object, as the package stores them (symmetry frame, mm).
#[derive(Debug, Clone, PartialEq)]
pub struct ColorCodeSettings {
    /// Encoding mode.
    pub mode: ColorCodeModeName,
    /// Rotation model -> symmetry frame, row-major.
    pub r_sym: [[f32; 3]; 3],
    /// Reflective-symmetry axes (x, y, z) in the symmetry frame.
    pub sym_axes: [bool; 3],
    /// Box minimum in the symmetry frame, mm.
    pub box_min: [f32; 3],
    /// Box size in the symmetry frame, mm (each > 0).
    pub box_size: [f32; 3],
}

/// One object of the package.
#[derive(Debug, Clone, PartialEq)]
pub struct PackageObject {
    /// BOP object id.
    pub obj_id: u32,
    /// Human name (e.g. `ape`).
    pub name: String,
    /// Segmentation channel of this object, 1..=K.
    pub class_index: usize,
    /// Model diameter, mm (> 0).
    pub diameter: f64,
    /// Model bounding-box minimum, model frame, mm.
    pub model_box_min: [f64; 3],
    /// Model bounding-box size, model frame, mm.
    pub model_box_size: [f64; 3],
    /// Colour-code settings.
    pub colorcode: ColorCodeSettings,
}

impl PackageObject {
    /// True when the colour code has at least one reflective-symmetry axis.
    pub fn is_symmetric(&self) -> bool {
        self.colorcode.mode == ColorCodeModeName::SymmetricAnisotropic
            && self.colorcode.sym_axes.iter().any(|&a| a)
    }
}

/// One net of the package.
#[derive(Debug, Clone, PartialEq)]
pub struct NetFiles {
    /// fp32 ONNX, resolved against the package directory (exists).
    pub onnx: PathBuf,
    /// int8 QDQ ONNX, resolved (exists), if the package has one.
    pub onnx_int8: Option<PathBuf>,
    /// Declared input shape (NCHW).
    pub input: TensorShape,
    /// Declared output shape (NCHW).
    pub output: TensorShape,
}

/// A validated model package.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelPackage {
    /// Package directory.
    pub dir: PathBuf,
    /// Package name (e.g. `lmo`).
    pub name: String,
    /// Camera image width the package expects, px.
    pub image_width: usize,
    /// Camera image height the package expects, px.
    pub image_height: usize,
    /// Contour threshold T of SPEC 1 (training and inference share it).
    pub contour_threshold: u32,
    /// Segmentation net (input 1x4xH/dxW/d, output 1x(K+1)xH/dxW/d).
    pub segmentation: NetFiles,
    /// Downscale d of the segmentation input (1 or more; image size divisible by d).
    pub seg_downscale: usize,
    /// Colour-code net (input 1x(5[+K])xSxS, output 1x6xSxS).
    pub colorcode: NetFiles,
    /// Crop side S, px.
    pub crop_size: usize,
    /// Sparse-sampling point budget N.
    pub point_budget: usize,
    /// Most instances estimated per object and frame (the largest regions), 0 = all; optional
    /// in the manifest (default 0).
    pub max_instances_per_object: usize,
    /// RANSAC settings.
    pub ransac: RansacSettings,
    /// Pose-stage settings beyond SPEC (default: SPEC).
    pub pose_stage: PoseStageSettings,
    /// Objects, sorted by class index (objects[k - 1] has class_index k).
    pub objects: Vec<PackageObject>,
}

impl ModelPackage {
    /// Reads and validates `dir/manifest.json`.
    pub fn load(dir: &Path) -> Result<Self, FileError> {
        let path = dir.join("manifest.json");
        let text = crate::error::read_json_text(&path)?;
        Self::from_json(dir, &path, &text)
    }

    /// Parses and validates a manifest text; `dir` resolves file names, `path` names the manifest
    /// in errors.
    pub fn from_json(dir: &Path, path: &Path, text: &str) -> Result<Self, FileError> {
        let raw: RawManifest = crate::error::parse_json(path, text, "a valid sccn manifest")?;
        let invalid = |what: String| FileError::invalid(path, what);
        if raw.format != PACKAGE_FORMAT {
            return Err(invalid(format!(
                "format is {:?}, this reader understands {PACKAGE_FORMAT:?}",
                raw.format
            )));
        }
        let (w, h) = (raw.image.width, raw.image.height);
        if w == 0 || h == 0 {
            return Err(invalid(format!("image size {w}x{h} has a zero side")));
        }
        let k = raw.objects.len();
        if k == 0 {
            return Err(invalid("objects is empty".into()));
        }
        let d = raw.segmentation.downscale.unwrap_or(1);
        if d == 0 || w % d != 0 || h % d != 0 {
            return Err(invalid(format!(
                "segmentation.downscale {d} does not divide the image size {w}x{h}"
            )));
        }
        if raw.colorcode.downscale.is_some_and(|v| v != 1) {
            return Err(invalid("colorcode.downscale must be 1 or absent".into()));
        }
        let s = raw.crop_size;
        if s == 0 {
            return Err(invalid("crop_size is 0".into()));
        }
        let cc_in_c = if k > 1 { 5 + k } else { 5 };
        let seg = resolve_net(
            dir,
            path,
            &raw.segmentation,
            "segmentation",
            [1, 4, h / d, w / d],
            [1, k + 1, h / d, w / d],
        )?;
        let cc = resolve_net(
            dir,
            path,
            &raw.colorcode,
            "colorcode",
            [1, cc_in_c, s, s],
            [1, 6, s, s],
        )?;
        if raw.point_budget < 4 {
            return Err(invalid(format!(
                "point_budget {} is below the 4 points PnP needs",
                raw.point_budget
            )));
        }
        let r = &raw.ransac;
        if !(r.threshold_px.is_finite() && r.threshold_px > 0.0) {
            return Err(invalid(format!(
                "ransac.threshold_px {} must be > 0",
                r.threshold_px
            )));
        }
        if r.max_iterations == 0 {
            return Err(invalid("ransac.max_iterations is 0".into()));
        }
        if !(r.confidence > 0.0 && r.confidence < 1.0) {
            return Err(invalid(format!(
                "ransac.confidence {} must be in (0, 1)",
                r.confidence
            )));
        }
        raw.pose_stage
            .params()
            .validate()
            .map_err(|e| invalid(format!("pose_stage: {e}")))?;
        let mut objects = Vec::with_capacity(k);
        let mut ids = BTreeSet::new();
        let mut classes = BTreeSet::new();
        for (i, o) in raw.objects.iter().enumerate() {
            let at = format!("objects[{i}] (obj_id {})", o.obj_id);
            if !ids.insert(o.obj_id) {
                return Err(invalid(format!("{at}: obj_id appears twice")));
            }
            if o.class_index == 0 || o.class_index > k || !classes.insert(o.class_index) {
                return Err(invalid(format!(
                    "{at}: class_index {} must be unique and in 1..={k}",
                    o.class_index
                )));
            }
            if !(o.diameter.is_finite() && o.diameter > 0.0) {
                return Err(invalid(format!(
                    "{at}: diameter {} must be > 0",
                    o.diameter
                )));
            }
            if o.model_box_min.iter().any(|v| !v.is_finite())
                || o.model_box_size
                    .iter()
                    .any(|v| !(v.is_finite() && *v > 0.0))
            {
                return Err(invalid(format!(
                    "{at}: model_box_min/model_box_size must be finite, sizes > 0"
                )));
            }
            let cc = &o.colorcode;
            let mode = ColorCodeModeName::parse(&cc.mode).ok_or_else(|| {
                invalid(format!(
                    "{at}: colorcode.mode {:?} is not standard, anisotropic or symmetric_anisotropic",
                    cc.mode
                ))
            })?;
            let mut sym_axes = [false; 3];
            for a in &cc.sym_axes {
                let idx = match a.as_str() {
                    "x" => 0,
                    "y" => 1,
                    "z" => 2,
                    _ => {
                        return Err(invalid(format!(
                            "{at}: colorcode.sym_axes entry {a:?} is not x, y or z"
                        )));
                    }
                };
                sym_axes[idx] = true;
            }
            if mode != ColorCodeModeName::SymmetricAnisotropic && sym_axes.iter().any(|&a| a) {
                return Err(invalid(format!(
                    "{at}: colorcode.sym_axes is only allowed with mode symmetric_anisotropic"
                )));
            }
            if cc.box_min.iter().any(|v| !v.is_finite())
                || cc.box_size.iter().any(|v| !(v.is_finite() && *v > 0.0))
            {
                return Err(invalid(format!(
                    "{at}: colorcode.box_min/box_size must be finite, sizes > 0"
                )));
            }
            let m = &cc.r_sym;
            let r_sym = [[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]];
            if !is_rotation(&r_sym) {
                return Err(invalid(format!(
                    "{at}: colorcode.r_sym is not a rotation (R R^T = I, det 1, within 1e-3)"
                )));
            }
            objects.push(PackageObject {
                obj_id: o.obj_id,
                name: o.name.clone(),
                class_index: o.class_index,
                diameter: o.diameter,
                model_box_min: o.model_box_min,
                model_box_size: o.model_box_size,
                colorcode: ColorCodeSettings {
                    mode,
                    r_sym,
                    sym_axes,
                    box_min: cc.box_min,
                    box_size: cc.box_size,
                },
            });
        }
        objects.sort_by_key(|o| o.class_index);
        Ok(Self {
            dir: dir.to_path_buf(),
            name: raw.name,
            image_width: w,
            image_height: h,
            contour_threshold: raw.contour_threshold,
            segmentation: seg,
            seg_downscale: d,
            colorcode: cc,
            crop_size: s,
            point_budget: raw.point_budget,
            max_instances_per_object: raw.max_instances_per_object,
            ransac: raw.ransac,
            pose_stage: raw.pose_stage,
            objects,
        })
    }

    /// The object with BOP id `obj_id`, if the package has it.
    pub fn object(&self, obj_id: u32) -> Option<&PackageObject> {
        self.objects.iter().find(|o| o.obj_id == obj_id)
    }

    /// Number of objects K.
    pub fn num_objects(&self) -> usize {
        self.objects.len()
    }
}

fn is_rotation(r: &[[f32; 3]; 3]) -> bool {
    let mut ok = true;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f32 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            ok &= (dot - want).abs() < 1e-3;
        }
    }
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    ok && (det - 1.0).abs() < 1e-3
}

fn shape4(v: &[usize]) -> Option<TensorShape> {
    match v {
        [n, c, h, w] => Some(TensorShape::nchw(*n, *c, *h, *w)),
        _ => None,
    }
}

fn resolve_net(
    dir: &Path,
    manifest: &Path,
    raw: &RawNet,
    which: &'static str,
    want_in: [usize; 4],
    want_out: [usize; 4],
) -> Result<NetFiles, FileError> {
    let invalid = |what: String| FileError::invalid(manifest, what);
    let want_in = TensorShape::nchw(want_in[0], want_in[1], want_in[2], want_in[3]);
    let want_out = TensorShape::nchw(want_out[0], want_out[1], want_out[2], want_out[3]);
    let input = shape4(&raw.input)
        .ok_or_else(|| invalid(format!("{which}.input {:?} is not NCHW", raw.input)))?;
    let output = shape4(&raw.output)
        .ok_or_else(|| invalid(format!("{which}.output {:?} is not NCHW", raw.output)))?;
    if input != want_in {
        return Err(invalid(format!(
            "{which}.input is {input}, the image size, downscale, crop size and object count need {want_in}"
        )));
    }
    if output != want_out {
        return Err(invalid(format!(
            "{which}.output is {output}, the image size, downscale, crop size and object count need {want_out}"
        )));
    }
    let (f_onnx, f_int8): (&'static str, &'static str) = if which == "segmentation" {
        ("segmentation.onnx", "segmentation.onnx_int8")
    } else {
        ("colorcode.onnx", "colorcode.onnx_int8")
    };
    let onnx = dir.join(&raw.onnx);
    if !onnx.is_file() {
        return Err(FileError::MissingFile {
            manifest: manifest.to_path_buf(),
            field: f_onnx,
            file: onnx,
        });
    }
    let onnx_int8 = match &raw.onnx_int8 {
        Some(name) => {
            let p = dir.join(name);
            if !p.is_file() {
                return Err(FileError::MissingFile {
                    manifest: manifest.to_path_buf(),
                    field: f_int8,
                    file: p,
                });
            }
            Some(p)
        }
        None => None,
    };
    Ok(NetFiles {
        onnx,
        onnx_int8,
        input,
        output,
    })
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    fn manifest(k: usize, seg_out_c: usize, cls: &[usize]) -> String {
        let objs: Vec<String> = cls
            .iter()
            .enumerate()
            .map(|(i, c)| {
                format!(
                    r#"{{"obj_id": {}, "name": "o{i}", "class_index": {c}, "diameter": 100.0,
                "model_box_min": [-1,-1,-1], "model_box_size": [2,2,2],
                "colorcode": {{"mode": "symmetric_anisotropic", "r_sym": [1,0,0,0,1,0,0,0,1],
                  "sym_axes": ["y"], "box_min": [-1,-1,-1], "box_size": [2,2,2]}}}}"#,
                    i + 1
                )
            })
            .collect();
        let cc_c = if k > 1 { 5 + k } else { 5 };
        format!(
            r#"{{"format": "sccn-package/1", "name": "t", "image": {{"width": 640, "height": 480}},
            "contour_threshold": 5760,
            "segmentation": {{"onnx": "seg.onnx", "input": [1,4,240,320], "output": [1,{seg_out_c},240,320], "downscale": 2}},
            "colorcode": {{"onnx": "cc.onnx", "input": [1,{cc_c},128,128], "output": [1,6,128,128]}},
            "crop_size": 128, "point_budget": 1000,
            "ransac": {{"threshold_px": 5.0, "max_iterations": 1000, "confidence": 0.99, "seed": 0}},
            "objects": [{}]}}"#,
            objs.join(",")
        )
    }

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sccn-pkg-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).ok();
        std::fs::write(d.join("seg.onnx"), b"x").ok();
        std::fs::write(d.join("cc.onnx"), b"x").ok();
        d
    }

    #[test]
    fn valid_manifest_loads_sorted_by_class() {
        let d = tmpdir("ok");
        let p = ModelPackage::from_json(&d, &d.join("manifest.json"), &manifest(2, 3, &[2, 1]))
            .expect("valid manifest");
        assert_eq!(p.objects[0].class_index, 1);
        assert_eq!(p.objects[0].obj_id, 2);
        assert_eq!(p.colorcode.input, TensorShape::nchw(1, 7, 128, 128));
        assert_eq!(p.seg_downscale, 2);
        assert!(p.objects[0].is_symmetric());
        assert_eq!(p.object(1).map(|o| o.class_index), Some(2));
        // optional field: absent means no limit; present, it is read
        assert_eq!(p.max_instances_per_object, 0);
        let with = manifest(2, 3, &[2, 1]).replace(
            "\"point_budget\": 1000,",
            "\"point_budget\": 1000, \"max_instances_per_object\": 1,",
        );
        let p = ModelPackage::from_json(&d, &d.join("manifest.json"), &with).expect("valid");
        assert_eq!(p.max_instances_per_object, 1);
    }

    #[test]
    fn pose_stage_block_is_optional_and_checked() {
        let d = tmpdir("pose");
        let p = ModelPackage::from_json(&d, &d.join("manifest.json"), &manifest(1, 2, &[1]))
            .expect("valid");
        assert_eq!(
            p.pose_stage.params(),
            sccn_core::posestage::PoseStageParams::spec()
        );
        let block = |b: &str| {
            manifest(1, 2, &[1]).replace(
                "\"point_budget\": 1000,",
                &format!("\"point_budget\": 1000, \"pose_stage\": {b},"),
            )
        };
        let with = block(
            r#"{"points": "contour_and_interior", "interior_margin": 2, "code_window_radius": 2, "threshold_crop_px": 2.0}"#,
        );
        let p = ModelPackage::from_json(&d, &d.join("manifest.json"), &with).expect("valid");
        let q = p.pose_stage.params();
        assert_eq!(
            q.points,
            sccn_core::posestage::PointSelection::ContourAndInterior
        );
        assert_eq!((q.interior_margin, q.code_window_radius), (2, 2));
        assert_eq!(q.threshold_crop_px, 2.0);
        assert_eq!((q.surface_grid, q.rescale_codes), (0, false));
        let full = block(
            r#"{"points": "contour_and_interior", "interior_margin": 2, "code_window_radius": 2, "threshold_crop_px": 2.0, "surface_grid": 64, "rescale_codes": true}"#,
        );
        let p = ModelPackage::from_json(&d, &d.join("manifest.json"), &full).expect("valid");
        assert_eq!(
            p.pose_stage.params(),
            sccn_core::posestage::PoseStageParams {
                surface_grid: 64,
                rescale_codes: true,
                ..q
            }
        );
        for bad in [
            r#"{"surface_grid": 129}"#,
            r#"{"rescale_codes": true}"#,
            r#"{"surface_grid": -1}"#,
            r#"{"rescale_codes": 1}"#,
            r#"{"points": "contour_and_interior"}"#,
            r#"{"code_window_radius": 99}"#,
            r#"{"threshold_crop_px": -1.0}"#,
            r#"{"points": "everywhere"}"#,
            r#"{"snap": 64}"#,
        ] {
            let e = ModelPackage::from_json(&d, &d.join("manifest.json"), &block(bad));
            assert!(e.is_err(), "{bad}");
        }
    }

    #[test]
    fn wrong_seg_output_channels_is_named() {
        let d = tmpdir("shape");
        let e = ModelPackage::from_json(&d, &d.join("manifest.json"), &manifest(2, 2, &[1, 2]))
            .expect_err("K+1 = 3 channels needed");
        let msg = e.to_string();
        assert!(msg.contains("segmentation.output"), "{msg}");
        assert!(msg.contains("1x3x240x320"), "{msg}");
    }

    #[test]
    fn duplicate_class_index_is_rejected() {
        let d = tmpdir("cls");
        let e = ModelPackage::from_json(&d, &d.join("manifest.json"), &manifest(2, 3, &[1, 1]))
            .expect_err("duplicate class");
        assert!(e.to_string().contains("class_index"), "{e}");
    }

    #[test]
    fn missing_net_file_names_the_file() {
        let d = tmpdir("missing");
        std::fs::remove_file(d.join("cc.onnx")).ok();
        let e = ModelPackage::from_json(&d, &d.join("manifest.json"), &manifest(1, 2, &[1]))
            .expect_err("cc.onnx missing");
        match e {
            FileError::MissingFile { field, file, .. } => {
                assert_eq!(field, "colorcode.onnx");
                assert!(file.ends_with("cc.onnx"));
            }
            other => panic!("unexpected {other}"),
        }
    }

    #[test]
    fn missing_manifest_is_io_error_naming_path() {
        let d = std::env::temp_dir().join("sccn-no-such-package-dir");
        let e = ModelPackage::load(&d).expect_err("no manifest");
        assert!(matches!(e, FileError::Read { .. }));
        assert!(e.to_string().contains("manifest.json"));
    }

    #[test]
    fn an_oversized_manifest_is_refused_naming_the_limit() {
        let d = tmpdir("huge");
        // Sparse: no disk is used for the claimed size.
        let f = std::fs::File::create(d.join("manifest.json")).expect("create");
        f.set_len(crate::limits::JSON_BYTES.value + 1)
            .expect("size");
        let e = ModelPackage::load(&d).expect_err("too large");
        assert!(matches!(e, FileError::TooLarge { .. }), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("manifest.json") && msg.contains("JSON_BYTES"),
            "{msg}"
        );
        std::fs::remove_file(d.join("manifest.json")).expect("remove");
    }

    #[test]
    fn bad_json_reports_json_error() {
        let d = tmpdir("json");
        let e = ModelPackage::from_json(&d, &d.join("manifest.json"), "{\"format\": 3")
            .expect_err("truncated");
        assert!(matches!(e, FileError::Json { .. }));
    }
}

//! `diagnose`: where the pipeline loses each object, stage by stage, on BOP scenes (a real and a
//! synthetic split side by side):
//!
//! - **segmentation** (SPEC 2-3): detection recall and precision of the mask stage's boxes
//!   against the ground-truth visible boxes (`bbox_visib` of `scene_gt_info.json`; a detection
//!   matches a box of its object at IoU >= 0.5, one to one, highest IoU first), and the false
//!   detections (no match) per frame. Every object of the package is run on every frame, so a
//!   detection of an object that is not in the frame is a false one.
//! - **colour-code stage** (SPEC 4-8) on ground-truth boxes: the crop the pipeline makes from the
//!   visible box, then the colour-code net, sampling and pose; ADD(-S) < 0.1 d against that
//!   instance. The crop's probability planes are the segmentation net's ([`Planes::Seg`]) or
//!   made from the ground-truth visible masks ([`Planes::GtMask`], `mask_visib/`).
//! - **full pipeline**: ADD(-S) < 0.1 d as `sccn eval` scores it.
//!
//! Targets (the ADD(-S) denominators and the recall's instances) are a BOP'19 targets file's
//! objects when one is given, else every ground-truth instance of a package object.
//!
//! Length: the module is about 770 lines; the rest of the file is its unit tests, kept
//! beside the private items they check.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use sccn_core::estimator::Detection;
use sccn_core::mask::ObjectBox;
use sccn_core::pnp::Pose;

use crate::backend::BackendProvider;
use crate::bop::{self, BopDataset, BopScene, GtInfo, ModelInfo};
use crate::imageio;
use crate::mesh;
use crate::metrics;
use crate::package::ModelPackage;
use crate::session::Session;

/// A detection matches a ground-truth box at this IoU or more.
pub const MATCH_IOU: f64 = 0.5;

/// Why a scene cannot be diagnosed.
#[derive(Debug, thiserror::Error)]
pub enum DiagnoseError {
    /// The scene argument is not `DATASET/SPLIT/SCENE` with a numeric scene id.
    #[error("{0}: not a BOP scene directory (DATASET/SPLIT/SCENE, SCENE a number)")]
    ScenePath(PathBuf),
    /// `scene_gt_info.json` is missing (the detection metrics need its visible boxes).
    #[error("{0}: missing; the detection metrics need its visible boxes (bbox_visib)")]
    MissingGtInfo(PathBuf),
    /// `scene_gt_info.json` does not describe the poses of `scene_gt.json` one to one.
    #[error("{path}: image {im_id} has {poses} ground-truth poses but {infos} info entries")]
    GtInfoMismatch {
        /// The info file.
        path: PathBuf,
        /// Image id.
        im_id: u32,
        /// Entries in `scene_gt.json`.
        poses: usize,
        /// Entries in `scene_gt_info.json`.
        infos: usize,
    },
    /// A ground-truth visible mask is missing (`--planes gt-mask`).
    #[error(
        "{0}: missing ground-truth visible mask (a split without masks: render them from the \
         ground-truth poses with `sccn-synth-masks --scene SCENE_DIR --models MODELS_DIR`)"
    )]
    MissingMask(PathBuf),
    /// A mask's size differs from the package's image size.
    #[error(
        "{path}: mask is {width}x{height}, the package's images {expected_width}x{expected_height}"
    )]
    MaskSize {
        /// The mask.
        path: PathBuf,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The package's image width.
        expected_width: usize,
        /// The package's image height.
        expected_height: usize,
    },
    /// The scene has no frame to diagnose.
    #[error("{0}: no frame with a target of the package")]
    NoFrames(PathBuf),
}

/// Where the probability planes of the ground-truth-box crops come from.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Planes {
    /// The segmentation net's softmax, as the pipeline crops it.
    #[default]
    Seg,
    /// Ground-truth visible masks (`mask_visib/IM_GT.png`), averaged over the segmentation's
    /// blocks; background = 1 - objects.
    GtMask,
}

impl Planes {
    /// Name in the table.
    pub fn describe(self) -> &'static str {
        match self {
            Planes::Seg => "segmentation net's probability planes",
            Planes::GtMask => "probability planes from the ground-truth visible masks",
        }
    }
}

/// `diagnose` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct DiagnoseArgs {
    /// Model package directory.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// BOP scene directories, `DATASET/SPLIT/SCENE` (DATASET holds models/ and
    /// models/models_info.json), each optionally `=TARGETS.json`, a BOP'19 targets file that
    /// picks its frames and objects; one column group per scene.
    #[arg(long = "scene", value_name = "DIR[=TARGETS]", required = true, num_args = 1..)]
    pub scenes: Vec<String>,
    /// Probability planes of the ground-truth-box crops.
    #[arg(long, value_enum, default_value_t = Planes::Seg)]
    pub planes: Planes,
    /// Frames per scene (0 = all).
    #[arg(long, default_value_t = 0)]
    pub limit: usize,
    /// Visible fraction from which a target counts in the second recall column.
    #[arg(long, default_value_t = 0.3)]
    pub min_visib: f64,
    /// Also write the table (markdown) here.
    #[arg(long, value_name = "OUT.md")]
    pub out: Option<PathBuf>,
}

/// A scene argument: directory and optional targets file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneSpec {
    /// Dataset root (two levels above the scene).
    pub dataset: PathBuf,
    /// Split directory name.
    pub split: String,
    /// Scene id.
    pub scene_id: u32,
    /// BOP'19 targets file.
    pub targets: Option<PathBuf>,
    /// Label of the scene's columns (`DATASET-NAME/SPLIT/SCENE`).
    pub label: String,
}

impl SceneSpec {
    /// Parses `DIR[=TARGETS]`.
    pub fn parse(arg: &str) -> Result<Self, DiagnoseError> {
        let (dir, targets) = match arg.rsplit_once('=') {
            Some((d, t)) => (d, Some(PathBuf::from(t))),
            None => (arg, None),
        };
        let dir = PathBuf::from(dir.trim_end_matches('/'));
        let bad = || DiagnoseError::ScenePath(dir.clone());
        let scene_id = dir
            .file_name()
            .and_then(|s| s.to_str())
            .and_then(|s| s.parse::<u32>().ok())
            .ok_or_else(bad)?;
        let split_dir = dir.parent().ok_or_else(bad)?;
        let split = split_dir
            .file_name()
            .and_then(|s| s.to_str())
            .ok_or_else(bad)?
            .to_string();
        let dataset = split_dir.parent().ok_or_else(bad)?.to_path_buf();
        let name = dataset
            .file_name()
            .and_then(|s| s.to_str())
            .unwrap_or(".")
            .to_string();
        Ok(Self {
            label: format!("{name}/{split}/{scene_id}"),
            dataset,
            split,
            scene_id,
            targets,
        })
    }
}

/// One ground-truth instance of a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GtInstance {
    /// Index of the entry in the frame's `scene_gt.json` list (the `_GT` of mask names).
    pub gt_index: usize,
    /// Object id.
    pub obj_id: u32,
    /// Pose.
    pub pose: Pose,
    /// Visible box, image px (`None`: not visible).
    pub visible_box: Option<ObjectBox>,
    /// Visible fraction.
    pub visib_fract: f64,
    /// Whether the instance is a target (scored).
    pub target: bool,
}

/// A BOP `[x, y, w, h]` box (w = max_x - min_x, inclusive pixels) as an image box with
/// exclusive ends, clipped to the image; `None` when empty ([-1, -1, -1, -1]: not visible).
pub fn box_from_bop(b: [i64; 4], width: usize, height: usize) -> Option<ObjectBox> {
    let [x, y, w, h] = b;
    if w < 0 || h < 0 {
        return None;
    }
    let clip = |v: i64, max: usize| v.clamp(0, max as i64) as u32;
    let bx = ObjectBox {
        x0: clip(x, width),
        y0: clip(y, height),
        x1: clip(x.saturating_add(w).saturating_add(1), width),
        y1: clip(y.saturating_add(h).saturating_add(1), height),
    };
    (!bx.is_empty()).then_some(bx)
}

/// Intersection over union of two boxes (0 when both are empty).
pub fn iou(a: &ObjectBox, b: &ObjectBox) -> f64 {
    let ix = a.x1.min(b.x1).saturating_sub(a.x0.max(b.x0));
    let iy = a.y1.min(b.y1).saturating_sub(a.y0.max(b.y0));
    let inter = f64::from(ix) * f64::from(iy);
    let area = |b: &ObjectBox| f64::from(b.width()) * f64::from(b.height());
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// One-to-one matching of detections to ground-truth boxes: pairs with IoU >= `min_iou`, the
/// highest IoU first (ties: lower detection, then lower box index). Returns for each box the
/// index of its detection.
pub fn match_boxes(
    detections: &[ObjectBox],
    truths: &[ObjectBox],
    min_iou: f64,
) -> Vec<Option<usize>> {
    let mut pairs = Vec::new();
    for (d, db) in detections.iter().enumerate() {
        for (g, gb) in truths.iter().enumerate() {
            let v = iou(db, gb);
            if v >= min_iou {
                pairs.push((v, d, g));
            }
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut out = vec![None; truths.len()];
    let mut used = vec![false; detections.len()];
    for (_, d, g) in pairs {
        if out[g].is_none() && !used[d] {
            out[g] = Some(d);
            used[d] = true;
        }
    }
    out
}

/// Counts of one object over a scene.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ObjectCounts {
    /// Target instances (the ADD(-S) denominators).
    pub targets: usize,
    /// Target instances with a visible box (the recall's denominator).
    pub visible: usize,
    /// Of those, matched by a detection.
    pub found: usize,
    /// Target instances with a visible box and visible fraction >= the command's minimum.
    pub visible_min: usize,
    /// Of those, matched by a detection.
    pub found_min: usize,
    /// Detections of the object (every frame runs every package object).
    pub detections: usize,
    /// Detections matched to a visible ground-truth instance of the object (target or not).
    pub true_detections: usize,
    /// Targets with a correct pose (ADD(-S) < 0.1 d) from the crop of their ground-truth box.
    pub gt_box_correct: usize,
    /// Targets with a correct pose from the full pipeline.
    pub pipeline_correct: usize,
}

/// The diagnostics of one scene.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneDiagnostics {
    /// Column label.
    pub label: String,
    /// Frames run.
    pub frames: usize,
    /// Per object id.
    pub objects: BTreeMap<u32, ObjectCounts>,
}

/// Adds one object's detections in one frame to `counts`: `detections` are the object's boxes,
/// `instances` its ground-truth instances in the frame.
pub fn count_detections(
    counts: &mut ObjectCounts,
    detections: &[ObjectBox],
    instances: &[&GtInstance],
    min_visib: f64,
) {
    let visible: Vec<(&GtInstance, ObjectBox)> = instances
        .iter()
        .filter_map(|g| g.visible_box.map(|b| (*g, b)))
        .collect();
    let boxes: Vec<ObjectBox> = visible.iter().map(|v| v.1).collect();
    let matched = match_boxes(detections, &boxes, MATCH_IOU);
    counts.detections += detections.len();
    counts.true_detections += matched.iter().flatten().count();
    for ((g, _), m) in visible.iter().zip(&matched) {
        if !g.target {
            continue;
        }
        counts.visible += 1;
        counts.found += usize::from(m.is_some());
        if g.visib_fract >= min_visib {
            counts.visible_min += 1;
            counts.found_min += usize::from(m.is_some());
        }
    }
}

/// The probability planes of the segmentation's size ((K+1) x (h / d) x (w / d), class 0 the
/// background) from visible masks: `masks` holds (class index, 0/non-zero mask of w x h).
pub fn planes_from_masks(
    masks: &[(usize, &[u8])],
    classes: usize,
    width: usize,
    height: usize,
    downscale: usize,
) -> Vec<f32> {
    let (sw, sh) = (width / downscale, height / downscale);
    let plane = sw * sh;
    let mut out = vec![0.0f32; (classes + 1) * plane];
    let cell = (downscale * downscale) as f32;
    for (class, mask) in masks {
        if *class == 0 || *class > classes || mask.len() != width * height {
            continue;
        }
        for sy in 0..sh {
            for sx in 0..sw {
                let mut n = 0usize;
                for y in sy * downscale..(sy + 1) * downscale {
                    let row = &mask[y * width + sx * downscale..y * width + (sx + 1) * downscale];
                    n += row.iter().filter(|&&v| v != 0).count();
                }
                let v = &mut out[class * plane + sy * sw + sx];
                *v = (*v + n as f32 / cell).min(1.0);
            }
        }
    }
    for i in 0..plane {
        let objects: f32 = (1..=classes).map(|c| out[c * plane + i]).sum();
        out[i] = (1.0 - objects).max(0.0);
    }
    out
}

/// A scene's ground truth, ready to run.
struct LoadedScene {
    spec: SceneSpec,
    scene: BopScene,
    /// Frames in order, each with its instances (package objects only).
    frames: Vec<(u32, Vec<GtInstance>)>,
}

fn load_scene(
    spec: &SceneSpec,
    package: &ModelPackage,
    limit: usize,
) -> anyhow::Result<LoadedScene> {
    let ds = BopDataset::new(&spec.dataset);
    let scene = ds.scene(&spec.split, spec.scene_id)?;
    let info_path = scene.dir.join("scene_gt_info.json");
    if !info_path.is_file() {
        return Err(DiagnoseError::MissingGtInfo(info_path).into());
    }
    let infos = bop::read_scene_gt_info(&info_path)?;
    // (image -> target objects) from the targets file, else None (every instance).
    let targets: Option<BTreeMap<u32, BTreeSet<u32>>> = match &spec.targets {
        Some(p) => {
            let mut m: BTreeMap<u32, BTreeSet<u32>> = BTreeMap::new();
            for t in bop::read_targets(p)? {
                if t.scene_id == spec.scene_id {
                    m.entry(t.im_id).or_default().insert(t.obj_id);
                }
            }
            Some(m)
        }
        None => None,
    };
    let (w, h) = (package.image_width, package.image_height);
    let mut frames = Vec::new();
    for (im_id, poses) in &scene.gt {
        let wanted = match &targets {
            Some(m) => match m.get(im_id) {
                Some(objs) => Some(objs),
                None => continue,
            },
            None => None,
        };
        let empty = Vec::new();
        let info: &Vec<GtInfo> = infos.get(im_id).unwrap_or(&empty);
        if info.len() != poses.len() {
            return Err(DiagnoseError::GtInfoMismatch {
                path: info_path,
                im_id: *im_id,
                poses: poses.len(),
                infos: info.len(),
            }
            .into());
        }
        let instances: Vec<GtInstance> = poses
            .iter()
            .zip(info)
            .enumerate()
            .filter(|(_, (p, _))| package.object(p.obj_id).is_some())
            .map(|(k, (p, i))| GtInstance {
                gt_index: k,
                obj_id: p.obj_id,
                pose: p.pose(),
                visible_box: if i.px_count_visib > 0 || i.visib_fract > 0.0 {
                    box_from_bop(i.bbox_visib, w, h)
                } else {
                    None
                },
                visib_fract: i.visib_fract,
                target: wanted.is_none_or(|objs| objs.contains(&p.obj_id)),
            })
            .collect();
        if !instances.iter().any(|g| g.target) {
            continue;
        }
        frames.push((*im_id, instances));
        if limit > 0 && frames.len() == limit {
            break;
        }
    }
    if frames.is_empty() {
        return Err(DiagnoseError::NoFrames(scene.dir).into());
    }
    Ok(LoadedScene {
        spec: spec.clone(),
        scene,
        frames,
    })
}

/// Reads a 0/255 mask PNG of the package's size.
fn read_mask(path: &Path, width: usize, height: usize) -> anyhow::Result<Vec<u8>> {
    if !path.is_file() {
        return Err(DiagnoseError::MissingMask(path.to_path_buf()).into());
    }
    let img = image::open(path)
        .with_context(|| format!("cannot read mask {}", path.display()))?
        .to_luma8();
    let (mw, mh) = (img.width() as usize, img.height() as usize);
    if (mw, mh) != (width, height) {
        return Err(DiagnoseError::MaskSize {
            path: path.to_path_buf(),
            width: mw,
            height: mh,
            expected_width: width,
            expected_height: height,
        }
        .into());
    }
    Ok(img.into_raw())
}

/// Model points and infos of the objects a scene scores.
struct Models {
    infos: BTreeMap<u32, ModelInfo>,
    points: BTreeMap<u32, Vec<[f64; 3]>>,
}

impl Models {
    fn load(ds: &BopDataset, ids: &BTreeSet<u32>) -> anyhow::Result<Self> {
        let infos = ds.models_info()?;
        let mut points = BTreeMap::new();
        for id in ids {
            let path = ds.model_path(*id);
            let m = mesh::read_ply_points(&path)?;
            let pts: Vec<[f64; 3]> = m.points.iter().map(|p| p.map(f64::from)).collect();
            if pts.is_empty() {
                anyhow::bail!("{}: the mesh has no vertices", path.display());
            }
            if !infos.contains_key(id) {
                anyhow::bail!(
                    "models_info.json of {} has no object {id}",
                    ds.root.display()
                );
            }
            points.insert(*id, pts);
        }
        Ok(Self { infos, points })
    }

    /// Whether `det`'s pose is correct (ADD(-S) < 0.1 d) for `gt`.
    fn correct(
        &self,
        package: &ModelPackage,
        det: &Detection,
        gt: &GtInstance,
    ) -> anyhow::Result<bool> {
        let Ok(p) = &det.pose else {
            return Ok(false);
        };
        let (Some(info), Some(points), Some(obj)) = (
            self.infos.get(&gt.obj_id),
            self.points.get(&gt.obj_id),
            package.object(gt.obj_id),
        ) else {
            anyhow::bail!("no model for object {}", gt.obj_id);
        };
        let est = p.pose();
        Ok(metrics::score_pose(&est, &gt.pose, points, info, obj)?.correct())
    }
}

/// Runs one scene.
fn run_scene<P: BackendProvider>(
    session: &mut Session<P>,
    loaded: &LoadedScene,
    planes: Planes,
    min_visib: f64,
) -> anyhow::Result<SceneDiagnostics> {
    let package = session.package().clone();
    let ds = BopDataset::new(&loaded.spec.dataset);
    let ids: BTreeSet<u32> = loaded
        .frames
        .iter()
        .flat_map(|(_, g)| g.iter().filter(|g| g.target).map(|g| g.obj_id))
        .collect();
    let models = Models::load(&ds, &ids)?;
    let mut out = SceneDiagnostics {
        label: loaded.spec.label.clone(),
        frames: 0,
        objects: package
            .objects
            .iter()
            .map(|o| (o.obj_id, ObjectCounts::default()))
            .collect(),
    };
    let (w, h) = (package.image_width, package.image_height);
    let bar = indicatif::ProgressBar::new(loaded.frames.len() as u64);
    for (im_id, instances) in &loaded.frames {
        bar.inc(1);
        let path = loaded.scene.rgb_path(*im_id);
        let rgb = imageio::load_rgb(&path)?;
        let camera = loaded.scene.camera(*im_id)?;
        // The full pipeline, every object of the package.
        let result = session
            .run_frame(&rgb, &camera, None)
            .with_context(|| format!("{}: pipeline", path.display()))?;
        // The colour-code stage on the targets' ground-truth boxes.
        let gt_boxes: Vec<(usize, (u32, ObjectBox))> = instances
            .iter()
            .enumerate()
            .filter(|(_, g)| g.target)
            .filter_map(|(i, g)| g.visible_box.map(|b| (i, (g.obj_id, b))))
            .collect();
        let mask_planes = match planes {
            Planes::Seg => None,
            Planes::GtMask => {
                let mut masks = Vec::new();
                for g in instances {
                    let p = loaded
                        .scene
                        .dir
                        .join("mask_visib")
                        .join(format!("{im_id:06}_{:06}.png", g.gt_index));
                    let class = package.object(g.obj_id).map_or(0, |o| o.class_index);
                    masks.push((class, read_mask(&p, w, h)?));
                }
                let refs: Vec<(usize, &[u8])> =
                    masks.iter().map(|(c, m)| (*c, m.as_slice())).collect();
                Some(planes_from_masks(
                    &refs,
                    package.objects.len(),
                    w,
                    h,
                    package.seg_downscale,
                ))
            }
        };
        let boxes: Vec<(u32, ObjectBox)> = gt_boxes.iter().map(|b| b.1).collect();
        let box_dets = session
            .estimate_boxes(&rgb, &camera, &boxes, mask_planes.as_deref())
            .with_context(|| format!("{}: ground-truth boxes", path.display()))?;
        for ((i, _), det) in gt_boxes.iter().zip(&box_dets) {
            let g = &instances[*i];
            let c = out.objects.entry(g.obj_id).or_default();
            c.gt_box_correct += usize::from(models.correct(&package, det, g)?);
        }
        for o in &package.objects {
            let mut dets: Vec<&Detection> = result
                .detections
                .iter()
                .filter(|d| d.obj_id == o.obj_id)
                .collect();
            dets.sort_by(|a, b| b.score().total_cmp(&a.score()));
            let inst: Vec<&GtInstance> =
                instances.iter().filter(|g| g.obj_id == o.obj_id).collect();
            let c = out.objects.entry(o.obj_id).or_default();
            let boxes: Vec<ObjectBox> = dets.iter().map(|d| d.bbox).collect();
            count_detections(c, &boxes, &inst, min_visib);
            // ADD(-S) of the full pipeline, matched as `eval` matches instances.
            let targets: Vec<&GtInstance> = inst.iter().copied().filter(|g| g.target).collect();
            if targets.is_empty() {
                continue;
            }
            c.targets += targets.len();
            let posed: Vec<Pose> = dets
                .iter()
                .filter_map(|d| d.pose.as_ref().ok().map(sccn_core::pnp::PoseEstimate::pose))
                .collect();
            let info = models.infos.get(&o.obj_id);
            let points = models.points.get(&o.obj_id);
            let (Some(info), Some(points)) = (info, points) else {
                anyhow::bail!("no model for object {}", o.obj_id);
            };
            let matched = metrics::match_instances(posed.len(), targets.len(), |e, g| {
                metrics::score_pose(&posed[e], &targets[g].pose, points, info, o)
            })?;
            c.pipeline_correct += matched.iter().flatten().filter(|s| s.correct()).count();
        }
        out.frames += 1;
    }
    bar.finish_and_clear();
    Ok(out)
}

fn pct(n: usize, d: usize) -> String {
    if d == 0 {
        "-".into()
    } else {
        format!("{:.1}", 100.0 * n as f64 / d as f64)
    }
}

/// The columns of one scene, per object (`V`: the visible fraction of the second recall).
const COLUMNS: [&str; 7] = [
    "targets",
    "recall %",
    "recall visib>=V %",
    "precision %",
    "false / frame",
    "GT-box ADD(-S) %",
    "ADD(-S) %",
];

fn cells(c: &ObjectCounts, frames: usize) -> [String; 7] {
    [
        c.targets.to_string(),
        pct(c.found, c.visible),
        pct(c.found_min, c.visible_min),
        pct(c.true_detections, c.detections),
        if frames == 0 {
            "-".into()
        } else {
            format!(
                "{:.2}",
                (c.detections - c.true_detections) as f64 / frames as f64
            )
        },
        pct(c.gt_box_correct, c.targets),
        pct(c.pipeline_correct, c.targets),
    ]
}

/// Writes the markdown table: a row per package object, then all objects pooled; per scene one
/// group of columns.
pub fn write_table(
    w: &mut impl Write,
    package: &ModelPackage,
    scenes: &[SceneDiagnostics],
    min_visib: f64,
    planes: Planes,
) -> std::io::Result<()> {
    // Columns of scene i are headed [i]; the legend under the table names the scenes.
    let mut head = String::from("| obj | name |");
    let mut rule = String::from("|---|---|");
    for i in 1..=scenes.len() {
        for c in COLUMNS {
            let c = c.replace('V', &format!("{min_visib}"));
            head.push_str(&format!(" [{i}] {c} |"));
            rule.push_str("---:|");
        }
    }
    writeln!(w, "{head}")?;
    writeln!(w, "{rule}")?;
    for o in &package.objects {
        let mut row = format!("| {} | {} |", o.obj_id, o.name);
        for s in scenes {
            let c = s.objects.get(&o.obj_id).copied().unwrap_or_default();
            for v in cells(&c, s.frames) {
                row.push_str(&format!(" {v} |"));
            }
        }
        writeln!(w, "{row}")?;
    }
    let mut row = String::from("| all | (pooled) |");
    for s in scenes {
        let mut t = ObjectCounts::default();
        for c in s.objects.values() {
            t.targets += c.targets;
            t.visible += c.visible;
            t.found += c.found;
            t.visible_min += c.visible_min;
            t.found_min += c.found_min;
            t.detections += c.detections;
            t.true_detections += c.true_detections;
            t.gt_box_correct += c.gt_box_correct;
            t.pipeline_correct += c.pipeline_correct;
        }
        for v in cells(&t, s.frames) {
            row.push_str(&format!(" {v} |"));
        }
    }
    writeln!(w, "{row}")?;
    let frames: Vec<String> = scenes
        .iter()
        .enumerate()
        .map(|(i, s)| format!("[{}] {} ({} frames)", i + 1, s.label, s.frames))
        .collect();
    writeln!(
        w,
        "\n{}; detections match ground-truth visible boxes at IoU >= {MATCH_IOU}; GT-box \
         ADD(-S): the colour-code stage on the crop of each target's visible box, with the {}; \
         ADD(-S): the full pipeline (as `sccn eval`); ADD(-S) < 0.1 d, per target.",
        frames.join(", "),
        planes.describe()
    )
}

/// `diagnose`.
pub fn diagnose<P>(provider: &P, a: &DiagnoseArgs) -> anyhow::Result<()>
where
    P: BackendProvider,
    P::Net: Send + 'static,
{
    let specs: Vec<SceneSpec> = a
        .scenes
        .iter()
        .map(|s| SceneSpec::parse(s))
        .collect::<Result<_, _>>()?;
    let mut session = Session::open(provider, &a.model)?;
    let mut loaded = Vec::new();
    for s in &specs {
        loaded.push(load_scene(s, session.package(), a.limit)?);
    }
    let mut results = Vec::new();
    for l in &loaded {
        results.push(
            run_scene(&mut session, l, a.planes, a.min_visib)
                .with_context(|| format!("scene {}", l.scene.dir.display()))?,
        );
    }
    let mut text = Vec::new();
    write_table(
        &mut text,
        session.package(),
        &results,
        a.min_visib,
        a.planes,
    )?;
    std::io::stdout().lock().write_all(&text)?;
    if let Some(out) = &a.out {
        crate::outputs::ensure_parent(out)?;
        std::fs::write(out, &text).with_context(|| format!("cannot write {}", out.display()))?;
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    fn b(x0: u32, y0: u32, x1: u32, y1: u32) -> ObjectBox {
        ObjectBox { x0, y0, x1, y1 }
    }

    #[test]
    fn bop_boxes_are_inclusive_and_clipped() {
        // w = max_x - min_x: pixels 10..=19 -> exclusive end 20.
        assert_eq!(
            box_from_bop([10, 5, 9, 4], 640, 480),
            Some(b(10, 5, 20, 10))
        );
        assert_eq!(box_from_bop([-1, -1, -1, -1], 640, 480), None);
        assert_eq!(
            box_from_bop([-5, 470, 10, 20], 640, 480),
            Some(b(0, 470, 6, 480))
        );
        assert_eq!(box_from_bop([700, 10, 5, 5], 640, 480), None);
    }

    #[test]
    fn iou_by_hand() {
        assert_eq!(iou(&b(0, 0, 10, 10), &b(0, 0, 10, 10)), 1.0);
        assert_eq!(iou(&b(0, 0, 10, 10), &b(10, 0, 20, 10)), 0.0);
        // 5 x 10 overlap of two 10 x 10 boxes: 50 / 150.
        assert!((iou(&b(0, 0, 10, 10), &b(5, 0, 15, 10)) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(iou(&b(0, 0, 0, 0), &b(0, 0, 0, 0)), 0.0);
    }

    #[test]
    fn matching_is_one_to_one_best_first() {
        let truths = [b(0, 0, 10, 10), b(100, 100, 120, 120)];
        // det 0 fits truth 0 loosely, det 1 fits it exactly, det 2 fits nothing.
        let dets = [b(1, 0, 11, 10), b(0, 0, 10, 10), b(300, 300, 310, 310)];
        assert_eq!(match_boxes(&dets, &truths, 0.5), vec![Some(1), None]);
        // Under the IoU threshold: no match.
        assert_eq!(
            match_boxes(&[b(5, 0, 15, 10)], &truths, 0.5),
            vec![None, None]
        );
        assert_eq!(match_boxes(&[], &truths, 0.5), vec![None, None]);
    }

    fn inst(visible: Option<ObjectBox>, visib: f64, target: bool) -> GtInstance {
        GtInstance {
            gt_index: 0,
            obj_id: 1,
            pose: Pose {
                rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                translation_mm: [0.0, 0.0, 500.0],
            },
            visible_box: visible,
            visib_fract: visib,
            target,
        }
    }

    #[test]
    fn detections_are_counted_per_target_and_visibility() {
        let a = inst(Some(b(0, 0, 10, 10)), 0.9, true);
        let low = inst(Some(b(50, 50, 60, 60)), 0.1, true);
        let hidden = inst(None, 0.0, true);
        let other = inst(Some(b(200, 200, 220, 220)), 0.8, false);
        let mut c = ObjectCounts::default();
        // Finds a and the non-target, misses the low-visibility one, one false detection.
        let dets = [
            b(0, 0, 10, 10),
            b(200, 200, 220, 220),
            b(400, 400, 410, 410),
        ];
        count_detections(&mut c, &dets, &[&a, &low, &hidden, &other], 0.3);
        assert_eq!(
            c,
            ObjectCounts {
                visible: 2,
                found: 1,
                visible_min: 1,
                found_min: 1,
                detections: 3,
                true_detections: 2,
                ..ObjectCounts::default()
            }
        );
    }

    #[test]
    fn planes_average_the_masks_over_blocks() {
        let (w, h, d) = (4, 2, 2);
        // Class 1 covers the left 2 x 2 block fully, class 2 one pixel of the right block.
        let m1 = [255, 255, 0, 0, 255, 255, 0, 0];
        let m2 = [0, 0, 0, 255, 0, 0, 0, 0];
        let p = planes_from_masks(&[(1, &m1), (2, &m2)], 2, w, h, d);
        assert_eq!(p.len(), 3 * 2);
        assert_eq!(&p[0..2], &[0.0, 0.75]); // background
        assert_eq!(&p[2..4], &[1.0, 0.0]); // class 1
        assert_eq!(&p[4..6], &[0.0, 0.25]); // class 2
    }

    #[test]
    fn scene_arguments() {
        let s = SceneSpec::parse("/work/shared/data/lmo/test/000002=/x/targets.json").unwrap();
        assert_eq!(s.dataset, PathBuf::from("/work/shared/data/lmo"));
        assert_eq!((s.split.as_str(), s.scene_id), ("test", 2));
        assert_eq!(s.targets, Some(PathBuf::from("/x/targets.json")));
        assert_eq!(s.label, "lmo/test/2");
        let s = SceneSpec::parse("data/synth/test_synth/000001/").unwrap();
        assert_eq!(
            (s.split.as_str(), s.scene_id, s.targets),
            ("test_synth", 1, None)
        );
        assert!(matches!(
            SceneSpec::parse("data/synth/test_synth/scene"),
            Err(DiagnoseError::ScenePath(_))
        ));
    }

    #[test]
    fn missing_files_are_typed_errors() {
        let root = std::env::temp_dir().join(format!("sccn-diag-{}", std::process::id()));
        let scene = root.join("test/000002");
        std::fs::create_dir_all(&scene).unwrap();
        std::fs::write(
            scene.join("scene_gt.json"),
            r#"{"3": [{"cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [0,0,500], "obj_id": 1}]}"#,
        )
        .unwrap();
        std::fs::write(
            scene.join("scene_camera.json"),
            r#"{"3": {"cam_K": [500,0,320,0,500,240,0,0,1]}}"#,
        )
        .unwrap();
        let package = ModelPackage::load(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/test-package"),
        )
        .unwrap();
        let spec = SceneSpec::parse(scene.to_str().unwrap()).unwrap();
        let e = load_scene(&spec, &package, 0).err().unwrap();
        assert!(
            matches!(
                e.downcast_ref::<DiagnoseError>(),
                Some(DiagnoseError::MissingGtInfo(_))
            ),
            "{e}"
        );
        // An info list that does not match the poses.
        std::fs::write(scene.join("scene_gt_info.json"), r#"{"3": []}"#).unwrap();
        let e = load_scene(&spec, &package, 0).err().unwrap();
        assert!(matches!(
            e.downcast_ref::<DiagnoseError>(),
            Some(DiagnoseError::GtInfoMismatch {
                poses: 1,
                infos: 0,
                ..
            })
        ));
        std::fs::write(
            scene.join("scene_gt_info.json"),
            r#"{"3": [{"bbox_obj": [0,0,9,9], "bbox_visib": [0,0,9,9], "px_count_visib": 100, "visib_fract": 1.0}]}"#,
        )
        .unwrap();
        let l = load_scene(&spec, &package, 0).unwrap();
        assert_eq!(l.frames.len(), 1);
        assert_eq!(l.frames[0].1[0].visible_box, Some(b(0, 0, 10, 10)));
        let e = read_mask(&scene.join("mask_visib/000003_000000.png"), 640, 480).unwrap_err();
        assert!(matches!(
            e.downcast_ref::<DiagnoseError>(),
            Some(DiagnoseError::MissingMask(_))
        ));
        // A targets file without this scene: no frame.
        let t = root.join("targets.json");
        std::fs::write(
            &t,
            r#"[{"im_id": 3, "inst_count": 1, "obj_id": 1, "scene_id": 9}]"#,
        )
        .unwrap();
        let spec = SceneSpec::parse(&format!("{}={}", scene.display(), t.display())).unwrap();
        let e = load_scene(&spec, &package, 0).err().unwrap();
        assert!(matches!(
            e.downcast_ref::<DiagnoseError>(),
            Some(DiagnoseError::NoFrames(_))
        ));
    }

    #[test]
    fn table_has_a_column_group_per_scene() {
        let package = ModelPackage::load(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/test-package"),
        )
        .unwrap();
        let mk = |label: &str, c: ObjectCounts| SceneDiagnostics {
            label: label.into(),
            frames: 2,
            objects: [(1, c)].into_iter().collect(),
        };
        let c = ObjectCounts {
            targets: 4,
            visible: 4,
            found: 3,
            visible_min: 2,
            found_min: 2,
            detections: 5,
            true_detections: 3,
            gt_box_correct: 1,
            pipeline_correct: 0,
        };
        let mut out = Vec::new();
        write_table(
            &mut out,
            &package,
            &[
                mk("real/test/2", c),
                mk("synth/test/0", ObjectCounts::default()),
            ],
            0.3,
            Planes::Seg,
        )
        .unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(
            lines[0].contains("| [1] recall visib>=0.3 % |"),
            "{}",
            lines[0]
        );
        assert!(lines[0].ends_with("| [2] ADD(-S) % |"), "{}", lines[0]);
        // ape: 4 targets, 75 % recall, 100 % at visib >= 0.3, 60 % precision, 1 false per
        // frame, 25 % on GT boxes, 0 % full; the empty scene has dashes.
        assert_eq!(
            lines[2],
            "| 1 | ape | 4 | 75.0 | 100.0 | 60.0 | 1.00 | 25.0 | 0.0 | 0 | - | - | - | 0.00 | - | - |"
        );
        assert!(lines[3].starts_with("| all | (pooled) | 4 | 75.0 |"));
        assert!(text.contains("segmentation net's probability planes"));
        assert!(text.contains("[1] real/test/2 (2 frames), [2] synth/test/0 (2 frames)"));
    }
}

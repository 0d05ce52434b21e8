//! `pose-bench`: the core's pose stage (sampling, decoding with the sign conventions, RANSAC-PnP)
//! on ground-truth crops of a rendered BOP split ([`crate::gtcrops`]), with codes that are exact,
//! exact with a named error ([`crate::codeerrors`]), or the package's colour-code net's (run
//! through the backend). One row per (codes, stage settings): ADD(-S) < 0.1 d per object and
//! mean (ADD-S for objects with BOP symmetries: eggbox and glue on LM-O), quartiles of the
//! rotation error (deg, up to the discrete symmetries), translation error (mm) and estimated /
//! true depth over the crops with a pose, and the pose stage's time per crop (p50 / p99).
//! Deterministic: the error models draw from a generator seeded by `--seed`, the crop index and
//! the model's name; RANSAC uses the package's seed.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use sccn_core::estimator::PointBuffers;
use sccn_core::image::{GrayView, PlanarF32View};
use sccn_core::metrics::{Pose, add_mm, adds_mm, rotation_error_deg};
use sccn_core::network::Network;
use sccn_core::pnp::SplitMix64;
use sccn_core::posestage::{PointSelection, PoseStageParams, sample_codes, solve_pose};

use crate::backend::{BackendProvider, NetRequest, NetRole};
use crate::bop::{BopDataset, ModelInfo};
use crate::codeerrors::CodeError;
use crate::gtcrops::{GtFrame, list_instances, make_crop, spread};
use crate::instances::POINT_CAPACITY;
use crate::mesh;
use crate::package::ModelPackage;
use crate::session::estimator_config;
use crate::surface::SurfaceGrid;

/// `pose-bench` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct PoseBenchArgs {
    /// Model package (colour-code settings, crop size, RANSAC settings, the cc net).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Rendered BOP dataset (sccn-synth: coord/ and mask_visib/ images).
    #[arg(long, value_name = "DATASET")]
    pub bop: PathBuf,
    /// Split.
    #[arg(long, default_value = "test_synth")]
    pub split: String,
    /// Crops, spread evenly over the split's instances.
    #[arg(long, default_value_t = 200)]
    pub crops: usize,
    /// Objects (default: the package's).
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    pub objects: Option<Vec<u32>>,
    /// Instances visible less than this are skipped.
    #[arg(long, default_value_t = 0.1)]
    pub min_visib: f64,
    /// Code sources, comma-separated: `net` (the package's cc net) or an error model on the
    /// exact codes: exact, noise:STD, clipped-noise:STD, offset:STD, shrink:F, blur:RADIUS,
    /// random:FRACTION, flip-region:FRACTION.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "exact,noise:0.1,clipped-noise:0.1,offset:0.05,shrink:0.05,blur:1,random:0.2,flip-region:0.3"
    )]
    pub codes: Vec<String>,
    /// Pose-stage settings to compare, each a row per code source (repeat the flag): `spec`, or
    /// comma-separated `key=value` on top of SPEC: points=contour|foreground|both (contour
    /// and interior), margin=PX,
    /// window=PX, thr-crop=PX (threshold in crop px), thr=PX (threshold in image px),
    /// snap=CELLS (surface table of the dataset's mesh, cells per axis), rescale=1 (codes
    /// scaled about their mean to fit the surface; with snap).
    #[arg(long = "stage", default_value = "spec")]
    pub stages: Vec<String>,
    /// Crop side S for exact codes (default: the package's; not with `net`, whose input size is
    /// fixed).
    #[arg(long, value_name = "PX")]
    pub crop_size: Option<usize>,
    /// Seed of the error models.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write the rows as JSON.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
}

/// One pose-stage setting of the bench.
#[derive(Debug, Clone, PartialEq)]
pub struct StageSetting {
    /// As given on the command line.
    pub name: String,
    /// The core's settings.
    pub params: PoseStageParams,
    /// RANSAC threshold in image px instead of the package's.
    pub threshold_px: Option<f64>,
    /// Surface table side (0: no snapping).
    pub snap_cells: usize,
}

impl StageSetting {
    /// Parses `spec` or `key=value,...` (see [`PoseBenchArgs::stages`]).
    pub fn parse(s: &str) -> anyhow::Result<Self> {
        let mut st = Self {
            name: s.to_string(),
            params: PoseStageParams::spec(),
            threshold_px: None,
            snap_cells: 0,
        };
        if s == "spec" {
            return Ok(st);
        }
        for kv in s.split(',') {
            let (k, v) = kv
                .split_once('=')
                .with_context(|| format!("stage setting {kv:?} is not key=value"))?;
            let num = || -> anyhow::Result<f64> {
                v.parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite() && *x >= 0.0)
                    .with_context(|| format!("stage setting {k}: {v:?} is not a number >= 0"))
            };
            match k {
                "points" => {
                    st.params.points = match v {
                        "contour" => PointSelection::Contour,
                        "foreground" => PointSelection::Foreground,
                        "both" => PointSelection::ContourAndInterior,
                        _ => bail!("points={v}: contour, foreground or both"),
                    }
                }
                "margin" => st.params.interior_margin = num()? as usize,
                "window" => st.params.code_window_radius = num()? as usize,
                "thr-crop" => st.params.threshold_crop_px = num()?,
                "thr" => st.threshold_px = Some(num()?).filter(|t| *t > 0.0),
                "snap" => {
                    st.snap_cells = num()? as usize;
                    st.params.surface_grid = st.snap_cells;
                }
                "rescale" => st.params.rescale_codes = num()? != 0.0,
                _ => bail!("unknown stage setting {k:?}"),
            }
        }
        st.params
            .validate()
            .map_err(|e| anyhow::anyhow!("stage {s:?}: {e}"))?;
        Ok(st)
    }
}

/// Where a row's codes come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CodeSource {
    /// The package's colour-code net.
    Net,
    /// Exact codes with an error model.
    Model(CodeError),
}

impl std::fmt::Display for CodeSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Net => write!(f, "net"),
            Self::Model(e) => write!(f, "{e}"),
        }
    }
}

/// The outcome of one crop under one row's codes and stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropOutcome {
    /// Object.
    pub obj_id: u32,
    /// ADD(-S) / diameter (`None`: no pose).
    pub add_over_d: Option<f64>,
    /// Rotation error, deg (up to the discrete symmetries).
    pub rotation_deg: Option<f64>,
    /// Translation error, mm.
    pub translation_mm: Option<f64>,
    /// Estimated / true depth.
    pub depth_ratio: Option<f64>,
    /// Time of sampling + decoding + RANSAC-PnP, ns.
    pub time_ns: u64,
}

/// One row of the table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchRow {
    /// Code source.
    pub codes: String,
    /// Stage setting.
    pub stage: String,
    /// Crops per object.
    pub crops: BTreeMap<u32, usize>,
    /// ADD(-S) < 0.1 d, percent, per object.
    pub add_percent: BTreeMap<u32, f64>,
    /// Mean of the per-object percentages.
    pub mean_percent: f64,
    /// Crops with a pose.
    pub poses: usize,
    /// Rotation error quartiles, deg.
    pub rotation_deg: [f64; 3],
    /// Translation error quartiles, mm.
    pub translation_mm: [f64; 3],
    /// Estimated / true depth quartiles.
    pub depth_ratio: [f64; 3],
    /// Time per crop, p50 and p99, us.
    pub time_us: [f64; 2],
}

/// FNV-1a of `bytes` (a stable seed from a name).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Nearest-rank quantile of sorted values (NaN when empty).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[k - 1]
}

fn quartiles(mut v: Vec<f64>) -> [f64; 3] {
    v.sort_by(f64::total_cmp);
    [0.25, 0.5, 0.75].map(|q| quantile(&v, q))
}

/// The row of `outcomes`.
pub fn summarise(codes: &str, stage: &str, outcomes: &[CropOutcome]) -> BenchRow {
    let mut crops: BTreeMap<u32, usize> = BTreeMap::new();
    let mut hits: BTreeMap<u32, usize> = BTreeMap::new();
    for o in outcomes {
        *crops.entry(o.obj_id).or_default() += 1;
        let ok = o.add_over_d.is_some_and(|a| a < 0.1);
        *hits.entry(o.obj_id).or_default() += usize::from(ok);
    }
    let add_percent: BTreeMap<u32, f64> = crops
        .iter()
        .map(|(id, n)| (*id, 100.0 * hits[id] as f64 / *n as f64))
        .collect();
    let mean_percent = if add_percent.is_empty() {
        0.0
    } else {
        add_percent.values().sum::<f64>() / add_percent.len() as f64
    };
    let mut times: Vec<f64> = outcomes.iter().map(|o| o.time_ns as f64 / 1e3).collect();
    times.sort_by(f64::total_cmp);
    BenchRow {
        codes: codes.to_string(),
        stage: stage.to_string(),
        crops,
        add_percent,
        mean_percent,
        poses: outcomes.iter().filter(|o| o.add_over_d.is_some()).count(),
        rotation_deg: quartiles(outcomes.iter().filter_map(|o| o.rotation_deg).collect()),
        translation_mm: quartiles(outcomes.iter().filter_map(|o| o.translation_mm).collect()),
        depth_ratio: quartiles(outcomes.iter().filter_map(|o| o.depth_ratio).collect()),
        time_us: [quantile(&times, 0.5), quantile(&times, 0.99)],
    }
}

/// The table (markdown) of `rows`, objects as columns.
pub fn table(rows: &[BenchRow]) -> String {
    let mut ids: Vec<u32> = rows.iter().flat_map(|r| r.crops.keys().copied()).collect();
    ids.sort_unstable();
    ids.dedup();
    let mut s = String::from("| codes | stage |");
    for id in &ids {
        s += &format!(" {id} |");
    }
    s += " mean | poses | rot deg q1/q2/q3 | trans mm q1/q2/q3 | depth ratio q1/q2/q3 | us p50/p99 |\n|---|---|";
    for _ in &ids {
        s += "---|";
    }
    s += "---|---|---|---|---|---|\n";
    for r in rows {
        s += &format!("| {} | {} |", r.codes, r.stage);
        for id in &ids {
            match r.add_percent.get(id) {
                Some(p) => s += &format!(" {p:.1} |"),
                None => s += " - |",
            }
        }
        let total: usize = r.crops.values().sum();
        let [a, b, c] = r.rotation_deg;
        let [d, e, f] = r.translation_mm;
        let [g, h, i] = r.depth_ratio;
        s += &format!(
            " **{:.1}** | {}/{} | {a:.1} / {b:.1} / {c:.1} | {d:.1} / {e:.1} / {f:.1} | {g:.3} / {h:.3} / {i:.3} | {:.0} / {:.0} |\n",
            r.mean_percent, r.poses, total, r.time_us[0], r.time_us[1]
        );
    }
    s
}

/// Everything about one object the bench needs.
struct BenchObject {
    class: usize,
    spec: sccn_core::colorcode::ColorCodeSpec,
    info: ModelInfo,
    /// Model points for ADD(-S) (at most 2000 vertices, evenly strided).
    points: Vec<[f64; 3]>,
    symmetric: bool,
    /// Rotation and translation parts of the discrete symmetries (identity first).
    symmetries: Vec<([[f64; 3]; 3], [f64; 3])>,
    /// Surface tables by side.
    surfaces: BTreeMap<usize, SurfaceGrid>,
}

fn symmetries(info: &ModelInfo) -> Vec<([[f64; 3]; 3], [f64; 3])> {
    let mut v = vec![(
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        [0.0; 3],
    )];
    for m in &info.symmetries_discrete {
        if m.len() == 16 {
            let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[4 * i + j]));
            v.push((r, [m[3], m[7], m[11]]));
        }
    }
    v
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

/// Scores a pose against the truth.
fn score(obj: &BenchObject, est: &Pose, truth: &Pose) -> anyhow::Result<(f64, f64, f64, f64)> {
    let add = if obj.symmetric {
        adds_mm(est, truth, &obj.points)
    } else {
        add_mm(est, truth, &obj.points)
    }
    .map_err(|e| anyhow::anyhow!("metric: {e}"))?;
    let mut rot = f64::INFINITY;
    let mut trans = f64::INFINITY;
    for (sr, st) in &obj.symmetries {
        // The truth composed with a symmetry of the model is the same pose.
        let r = mat_mul(&truth.rotation, sr);
        let t = truth.transform(*st);
        rot = rot.min(rotation_error_deg(&est.rotation, &r));
        let d: f64 = (0..3).map(|i| (est.translation_mm[i] - t[i]).powi(2)).sum();
        trans = trans.min(d.sqrt());
    }
    let depth = est.translation_mm[2] / truth.translation_mm[2];
    Ok((add / obj.info.diameter, rot, trans, depth))
}

/// Runs the bench.
pub fn pose_bench<P: BackendProvider>(provider: &P, a: &PoseBenchArgs) -> anyhow::Result<()> {
    let package = ModelPackage::load(&a.model)?;
    let config = estimator_config(&package)?;
    let sources: Vec<CodeSource> = a
        .codes
        .iter()
        .map(|s| {
            if s == "net" {
                Ok(CodeSource::Net)
            } else {
                s.parse()
                    .map(CodeSource::Model)
                    .map_err(anyhow::Error::from)
            }
        })
        .collect::<anyhow::Result<_>>()?;
    let stages: Vec<StageSetting> = a
        .stages
        .iter()
        .map(|s| StageSetting::parse(s))
        .collect::<anyhow::Result<_>>()?;
    if sources.is_empty() || stages.is_empty() {
        bail!("no --codes or no --stage");
    }
    let ds = BopDataset::new(&a.bop);
    let infos = ds.models_info()?;
    let wanted: Vec<u32> = match &a.objects {
        Some(ids) => {
            crate::session::check_objects(&package, Some(ids))?;
            ids.clone()
        }
        None => package.objects.iter().map(|o| o.obj_id).collect(),
    };
    let snap_sides: Vec<usize> = stages
        .iter()
        .map(|s| s.snap_cells)
        .filter(|&c| c > 0)
        .collect();
    let mut objects: BTreeMap<u32, BenchObject> = BTreeMap::new();
    for id in &wanted {
        let Some(oc) = config.objects.iter().find(|o| o.obj_id == *id) else {
            continue;
        };
        let info = infos
            .get(id)
            .with_context(|| format!("object {id} is not in the dataset's models_info.json"))?
            .clone();
        let mesh = mesh::read_ply(&ds.model_path(*id))?;
        let step = mesh.positions.len().div_ceil(2000).max(1);
        let points: Vec<[f64; 3]> = mesh
            .positions
            .iter()
            .step_by(step)
            .map(|p| p.map(f64::from))
            .collect();
        if points.is_empty() {
            bail!("object {id}: the mesh has no vertices");
        }
        let mut surfaces = BTreeMap::new();
        for &side in &snap_sides {
            if let std::collections::btree_map::Entry::Vacant(e) = surfaces.entry(side) {
                let g = SurfaceGrid::from_mesh(&mesh, side)
                    .map_err(|e| anyhow::anyhow!("object {id}: {e}"))?;
                e.insert(g);
            }
        }
        objects.insert(
            *id,
            BenchObject {
                class: oc.class_index,
                spec: oc.colorcode,
                symmetric: info.is_symmetric(),
                symmetries: symmetries(&info),
                info,
                points,
                surfaces,
            },
        );
    }
    let ids: Vec<u32> = objects.keys().copied().collect();
    let all = list_instances(&ds, &a.split, &ids, a.min_visib)?;
    if all.is_empty() {
        bail!(
            "{}/{}: no instance of objects {ids:?} visible >= {}",
            a.bop.display(),
            a.split,
            a.min_visib
        );
    }
    let picked = spread(all.len(), a.crops);
    let mut net = if sources.contains(&CodeSource::Net) {
        let f = &package.colorcode;
        Some(
            provider
                .load(&NetRequest {
                    role: NetRole::ColorCode,
                    onnx: &f.onnx,
                    onnx_int8: f.onnx_int8.as_deref(),
                    input: f.input,
                    output: f.output,
                })
                .context("loading the colour-code net")?,
        )
    } else {
        None
    };
    let classes: BTreeMap<u32, usize> = package
        .objects
        .iter()
        .map(|o| (o.obj_id, o.class_index))
        .collect();
    let k = package.objects.len();
    let s = match a.crop_size {
        Some(c) if sources.contains(&CodeSource::Net) && c != package.crop_size => {
            bail!(
                "--crop-size {c} with net codes: the net takes {} px crops",
                package.crop_size
            )
        }
        Some(c) if !(8..=512).contains(&c) => bail!("--crop-size {c} is outside 8..=512"),
        Some(c) => c,
        None => package.crop_size,
    };
    let d = package.seg_downscale;
    eprintln!(
        "pose-bench: {} crops of {} instances ({}/{}), objects {ids:?}, {} code sources x {} stages",
        picked.len(),
        all.len(),
        a.bop.display(),
        a.split,
        sources.len(),
        stages.len()
    );
    let mut outcomes: Vec<Vec<CropOutcome>> = vec![Vec::new(); sources.len() * stages.len()];
    let mut pts: Box<PointBuffers<POINT_CAPACITY>> = Box::default();
    let mut frame: Option<((u32, u32), GtFrame)> = None;
    let mut net_out = vec![0f32; 6 * s * s];
    let mut scenes = BTreeMap::new();
    for (ci, &idx) in picked.iter().enumerate() {
        let inst = &all[idx];
        let obj = &objects[&inst.pose.obj_id];
        if let std::collections::btree_map::Entry::Vacant(e) = scenes.entry(inst.scene_id) {
            e.insert(ds.scene(&a.split, inst.scene_id)?);
        }
        let scene = &scenes[&inst.scene_id];
        let key = (inst.scene_id, inst.im_id);
        if frame.as_ref().is_none_or(|(k0, _)| *k0 != key) {
            let f = GtFrame::load(scene, inst.im_id, package.contour_threshold, &classes, d)?;
            frame = Some((key, f));
        }
        let Some((_, fr)) = frame.as_ref() else {
            bail!("frame not loaded");
        };
        let crop = make_crop(
            fr,
            inst.im_id,
            inst.gt_index,
            obj.class,
            k,
            s,
            d,
            &obj.spec,
            &obj.info,
        )?;
        if let Some(net) = net.as_mut() {
            net.run(&crop.cc_input, &mut net_out)
                .map_err(|e| anyhow::anyhow!("colour-code net: {e}"))?;
        }
        let cam = fr.camera.intrinsics;
        let g = &inst.pose.r;
        let truth = Pose {
            rotation: [[g[0], g[1], g[2]], [g[3], g[4], g[5]], [g[6], g[7], g[8]]],
            translation_mm: inst.pose.t,
        };
        let contour = GrayView::packed(&crop.contour, s, s).map_err(|e| anyhow::anyhow!("{e}"))?;
        for (si, src) in sources.iter().enumerate() {
            let planes = match src {
                CodeSource::Net => net_out.clone(),
                CodeSource::Model(e) => {
                    let mut p = crop.exact.clone();
                    // The model's name, not its place in the list: the same codes in any run.
                    let seed = a.seed
                        ^ (ci as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                        ^ fnv1a(e.to_string().as_bytes()).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
                    e.apply(
                        &mut p,
                        s,
                        obj.spec.effective_sym_axes(),
                        &mut SplitMix64::new(seed),
                    )
                    .map_err(|m| anyhow::anyhow!("{m}"))?;
                    p
                }
            };
            let view =
                PlanarF32View::packed(&planes, 6, s, s).map_err(|e| anyhow::anyhow!("{e}"))?;
            for (ti, st) in stages.iter().enumerate() {
                let mut ransac = config.ransac;
                if let Some(t) = st.threshold_px {
                    ransac.threshold_px = t;
                }
                let table = match obj.surfaces.get(&st.snap_cells) {
                    Some(g) => Some(g.table().map_err(|e| anyhow::anyhow!("{e}"))?),
                    None => None,
                };
                let t0 = Instant::now();
                let n = sample_codes(
                    &view,
                    &contour,
                    &crop.transform,
                    &obj.spec,
                    &st.params,
                    &mut pts,
                )
                .map_err(|e| anyhow::anyhow!("sampling: {e}"))?;
                // The estimator's stage 8 (`estimate_instance` calls the same function).
                let (pose, _) = solve_pose(
                    &obj.spec,
                    &st.params,
                    &mut pts,
                    n,
                    &cam,
                    &ransac,
                    &crop.transform,
                    table.as_ref(),
                );
                let time_ns = t0.elapsed().as_nanos() as u64;
                let mut o = CropOutcome {
                    obj_id: inst.pose.obj_id,
                    add_over_d: None,
                    rotation_deg: None,
                    translation_mm: None,
                    depth_ratio: None,
                    time_ns,
                };
                if let Ok(p) = pose {
                    let (add, rot, trans, depth) = score(obj, &p.pose(), &truth)?;
                    o.add_over_d = Some(add);
                    o.rotation_deg = Some(rot);
                    o.translation_mm = Some(trans);
                    o.depth_ratio = Some(depth);
                }
                outcomes[si * stages.len() + ti].push(o);
            }
        }
    }
    let mut rows = Vec::new();
    for (si, src) in sources.iter().enumerate() {
        for (ti, st) in stages.iter().enumerate() {
            rows.push(summarise(
                &src.to_string(),
                &st.name,
                &outcomes[si * stages.len() + ti],
            ));
        }
    }
    say!(
        "pose-bench {} / {}: {} crops of {s} px, seed {}, package {} (threshold {} px)\n",
        a.bop.display(),
        a.split,
        picked.len(),
        a.seed,
        package.name,
        package.ransac.threshold_px
    );
    say!("{}", table(&rows));
    if let Some(path) = &a.json {
        crate::outputs::ensure_parent(path)?;
        let text = serde_json::to_string_pretty(&rows)?;
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn stage_settings_parse() {
        let s = StageSetting::parse("spec").unwrap();
        assert_eq!(s.params, PoseStageParams::spec());
        let s =
            StageSetting::parse("points=foreground,margin=2,window=2,thr-crop=1.5,snap=32,thr=4")
                .unwrap();
        assert_eq!(s.params.points, PointSelection::Foreground);
        assert_eq!(s.params.interior_margin, 2);
        assert_eq!(s.params.code_window_radius, 2);
        assert_eq!(s.params.threshold_crop_px, 1.5);
        assert_eq!(s.snap_cells, 32);
        assert_eq!(s.threshold_px, Some(4.0));
        for bad in [
            "points=all",
            "margin=-1",
            "window=99",
            "colour=red",
            "margin",
        ] {
            assert!(StageSetting::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn summary_counts_hits_per_object_and_quartiles() {
        let o = |obj_id, add: Option<f64>| CropOutcome {
            obj_id,
            add_over_d: add,
            rotation_deg: add.map(|a| a * 100.0),
            translation_mm: add,
            depth_ratio: add.map(|a| 1.0 + a),
            time_ns: 1000,
        };
        let v = [
            o(1, Some(0.05)),
            o(1, Some(0.2)),
            o(5, Some(0.01)),
            o(5, None),
            o(5, Some(0.09)),
            o(5, Some(0.5)),
        ];
        let r = summarise("exact", "spec", &v);
        assert_eq!(r.add_percent[&1], 50.0);
        assert_eq!(r.add_percent[&5], 50.0);
        assert_eq!(r.mean_percent, 50.0);
        assert_eq!(r.poses, 5);
        // Rotations 5, 20, 1, 9, 50 sorted 1, 5, 9, 20, 50: nearest-rank quartiles 5 / 9 / 20.
        assert_eq!(r.rotation_deg, [5.0, 9.0, 20.0]);
        assert_eq!(r.time_us, [1.0, 1.0]);
        let t = table(&[r]);
        assert!(
            t.contains("| exact | spec | 50.0 | 50.0 | **50.0** | 5/6 |"),
            "{t}"
        );
    }
}

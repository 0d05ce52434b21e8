//! `eval`: a BOP scene end to end, ADD(-S) per object, the BOP results CSV.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use sccn_core::pnp::Pose;

use crate::backend::BackendProvider;
use crate::bop::{self, BopDataset, ResultRow};
use crate::imageio::{self};
use crate::mesh;
use crate::metrics::{self, ObjectTally};
use crate::outputs::ensure_parent;
use crate::session::{FrameReport, Session};

/// `eval` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// Model package directory.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// BOP dataset root (camera.json, models/, SPLIT/SCENE/...).
    #[arg(long, value_name = "DATASET")]
    pub bop: PathBuf,
    /// Split directory name.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Scene id.
    #[arg(long, value_name = "ID")]
    pub scene: u32,
    /// BOP'19 targets file (default: every ground-truth object of every image of the scene).
    #[arg(long, value_name = "FILE")]
    pub targets: Option<PathBuf>,
    /// Write the BOP results CSV here, frame by frame, with a journal beside it
    /// (OUT.csv.progress, removed when the run ends): a run that is killed leaves a CSV valid up
    /// to its last complete frame, and `--resume` continues it.
    #[arg(long, value_name = "OUT.csv")]
    pub results: Option<PathBuf>,
    /// Continue the interrupted run that writes --results: the frames its journal records are
    /// kept (and re-scored from their rows), the others run. The CSV and the table are those of
    /// an uninterrupted run, bar the measured times. Without a journal or CSV it starts anew.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many images (0 = all).
    #[arg(long, default_value_t = 0)]
    pub limit: usize,
    /// Threads that run the detections of a frame (colour-code net, sampling, PnP), each with
    /// its own colour-code net: several objects per frame on several cores, the same poses bit
    /// for bit. 1 = all on the frame's thread. Use `--threads 1` with it.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub instance_threads: usize,
    /// Thread placement for latency-bounded runs: CPU pinning, real-time priority, locked
    /// memory (`--pin-cpus`, `--fifo-priority`, `--lock-memory`).
    #[command(flatten)]
    pub placement: crate::realtime::ThreadPlacement,
}

/// What scoring an estimate needs: the package's objects, the BOP model infos and points, the
/// scene's ground truth.
struct ScoreInputs<'a> {
    package: &'a crate::package::ModelPackage,
    infos: &'a BTreeMap<u32, bop::ModelInfo>,
    models: &'a BTreeMap<u32, Vec<[f64; 3]>>,
    gt: &'a BTreeMap<u32, Vec<bop::GtPose>>,
}

impl ScoreInputs<'_> {
    /// Scores the estimates of object `obj_id` in image `im_id` (best score first) against every
    /// ground-truth instance of it, as BOP matches several instances of one object, into the
    /// object's tally.
    fn object(
        &self,
        tallies: &mut BTreeMap<u32, ObjectTally>,
        im_id: u32,
        obj_id: u32,
        ests: &[Pose],
    ) -> anyhow::Result<()> {
        let Some(obj) = self.package.object(obj_id) else {
            return Ok(());
        };
        let (Some(info), Some(model)) = (self.infos.get(&obj_id), self.models.get(&obj_id)) else {
            bail!("models_info or model missing for object {obj_id}");
        };
        let gts = self.gt.get(&im_id).map(Vec::as_slice).unwrap_or(&[]);
        let inst: Vec<_> = gts.iter().filter(|g| g.obj_id == obj_id).collect();
        let tally = tallies.entry(obj_id).or_default();
        let matched = metrics::match_instances(ests.len(), inst.len(), |e, g| {
            metrics::score_pose(&ests[e], &inst[g].pose(), model, info, obj)
        })
        .with_context(|| format!("scoring object {obj_id} in image {im_id}"))?;
        for scores in &matched {
            tally.add(scores.as_ref());
        }
        Ok(())
    }
}

/// FNV-1a of the target frames and their objects: a resumed run must have the same targets.
fn targets_digest(targets: &BTreeMap<u32, Vec<u32>>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for (im, objs) in targets {
        for v in std::iter::once(*im)
            .chain(objs.iter().copied())
            .chain(std::iter::once(u32::MAX))
        {
            for b in v.to_le_bytes() {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    h
}

/// `eval`: with `--results`, the BOP CSV is written frame by frame with a journal beside it
/// ([`bop::ResultsFile`]); `--resume` continues a killed run, re-scoring the rows of the frames
/// already done, so the CSV and the table are those of an uninterrupted run (bar the measured
/// times).
pub fn eval<P>(provider: &P, a: &EvalArgs) -> anyhow::Result<()>
where
    P: BackendProvider,
    P::Net: Send + 'static,
{
    let ds = BopDataset::new(&a.bop);
    let scene = ds.scene(&a.split, a.scene)?;
    let mut session = Session::open(provider, &a.model)?;
    session.start_placed(provider, a.instance_threads, &a.placement)?;
    // Targets: image id -> objects.
    let mut targets: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    match &a.targets {
        Some(p) => {
            for t in bop::read_targets(p)? {
                if t.scene_id == a.scene {
                    targets.entry(t.im_id).or_default().push(t.obj_id);
                }
            }
        }
        None => {
            for (im, gts) in &scene.gt {
                let e = targets.entry(*im).or_default();
                for g in gts {
                    if !e.contains(&g.obj_id) {
                        e.push(g.obj_id);
                    }
                }
            }
        }
    }
    // Only the objects the package knows are scored; the others are listed once.
    let mut unknown: Vec<u32> = targets
        .values()
        .flatten()
        .copied()
        .filter(|id| session.package().object(*id).is_none())
        .collect();
    unknown.sort_unstable();
    unknown.dedup();
    if !unknown.is_empty() {
        eprintln!(
            "note: objects {unknown:?} are not in package {}; not scored",
            session.package().name
        );
    }
    for objs in targets.values_mut() {
        objs.retain(|id| session.package().object(*id).is_some());
    }
    targets.retain(|_, v| !v.is_empty());
    if a.limit > 0 {
        let keep: Vec<u32> = targets.keys().copied().take(a.limit).collect();
        targets.retain(|k, _| keep.contains(k));
    }
    if targets.is_empty() {
        bail!(
            "{}: no target frame with an object of package {} in scene {}",
            scene.dir.display(),
            session.package().name,
            a.scene
        );
    }
    // Model points and infos for the metrics.
    let infos = ds.models_info()?;
    let mut models = BTreeMap::new();
    for id in targets.values().flatten() {
        if !models.contains_key(id) {
            let path = ds.model_path(*id);
            let m = mesh::read_ply_points(&path)?;
            let pts: Vec<[f64; 3]> = m
                .points
                .iter()
                .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
                .collect();
            if pts.is_empty() {
                bail!("{}: the mesh has no vertices", path.display());
            }
            models.insert(*id, pts);
        }
    }
    // The results file is made (or its interrupted run read back) before the first frame: an
    // unwritable path or a full disk fails here.
    let run = format!(
        "split {} scene {} package {} frames {} targets {:016x}",
        a.split,
        a.scene,
        session.package().name,
        targets.len(),
        targets_digest(&targets)
    );
    let (mut results, resumed) = match &a.results {
        Some(out) => {
            ensure_parent(out)?;
            let (file, resumed) = if a.resume {
                bop::ResultsFile::resume(out, &run)?
            } else {
                if bop::ResultsFile::journal_path(out).exists() {
                    eprintln!(
                        "note: starting {} over; the journal of its interrupted run is \
                         replaced (--resume continues such a run)",
                        out.display()
                    );
                }
                (
                    bop::ResultsFile::create(out, &run)?,
                    bop::ResumedRun::default(),
                )
            };
            (Some(file), resumed)
        }
        None if a.resume => bail!("--resume continues the run that writes --results: give it"),
        None => (None, bop::ResumedRun::default()),
    };
    let mut tallies: BTreeMap<u32, ObjectTally> = BTreeMap::new();
    let mut rows_written = 0usize;
    let mut bad_frames = Vec::new();
    let mut frames = 0usize;
    let mut busy_s = 0.0f64;
    let package = session.package().clone();
    let score = ScoreInputs {
        package: &package,
        infos: &infos,
        models: &models,
        gt: &scene.gt,
    };
    // The frames the journal records: the first ones of the targets, their rows re-scored in the
    // order they were written (the order the live run scores them in, so the tallies agree).
    if resumed.frames.len() > targets.len() {
        bail!(
            "the journal of {} records {} frames, this run has {}",
            a.results.as_deref().unwrap_or(Path::new("?")).display(),
            resumed.frames.len(),
            targets.len()
        );
    }
    let mut kept = resumed.rows.iter();
    for ((im_id, outcome), (t_im, objs)) in resumed.frames.iter().zip(&targets) {
        if im_id != t_im {
            bail!(
                "the journal of {} records image {im_id} where this run's next frame is \
                 image {t_im}: run without --resume to start over",
                a.results.as_deref().unwrap_or(Path::new("?")).display()
            );
        }
        match *outcome {
            bop::FrameOutcome::Skipped => bad_frames.push(*im_id),
            bop::FrameOutcome::Done { rows: n, secs } => {
                let frame_rows: Vec<&ResultRow> = kept.by_ref().take(n).collect();
                for obj_id in objs {
                    let ests: Vec<Pose> = frame_rows
                        .iter()
                        .filter(|r| r.obj_id == *obj_id)
                        .map(|r| r.pose())
                        .collect();
                    score.object(&mut tallies, *im_id, *obj_id, &ests)?;
                }
                frames += 1;
                busy_s += secs;
                rows_written += n;
            }
        }
    }
    let done = resumed.frames.len();
    if done > 0 {
        eprintln!(
            "resuming: {done} of {} frames done ({} skipped)",
            targets.len(),
            bad_frames.len()
        );
    }
    let bar = indicatif::ProgressBar::new(targets.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} frames  {elapsed_precise} eta {eta}  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position(done as u64);
    for (im_id, objs) in targets.iter().skip(done) {
        bar.inc(1);
        let path = scene.rgb_path(*im_id);
        let frame = (|| -> anyhow::Result<(FrameReport, f64)> {
            let rgb = imageio::load_rgb(&path)?;
            let camera = scene.camera(*im_id)?;
            let t0 = Instant::now();
            let report = session.estimate(&rgb, &camera, Some(objs))?;
            Ok((report, t0.elapsed().as_secs_f64()))
        })();
        let (report, secs) = match frame {
            Ok(v) => v,
            Err(e) => {
                bar.println(format!("skipping image {im_id}: {e:#}"));
                bad_frames.push(*im_id);
                if let Some(r) = results.as_mut() {
                    r.write_frame(*im_id, &[], bop::FrameOutcome::Skipped)?;
                }
                continue;
            }
        };
        frames += 1;
        busy_s += secs;
        let mut rows = Vec::new();
        for obj_id in objs {
            if package.object(*obj_id).is_none() {
                continue;
            }
            // Every estimate of the object, best score first.
            let ests: Vec<_> = report
                .objects
                .iter()
                .filter(|o| o.obj_id == *obj_id)
                .flat_map(|o| o.poses.iter())
                .collect();
            let poses: Vec<Pose> = ests.iter().map(|p| bop::pose_from_rt(&p.r, p.t)).collect();
            score.object(&mut tallies, *im_id, *obj_id, &poses)?;
            for p in &ests {
                rows.push(ResultRow {
                    scene_id: a.scene,
                    im_id: *im_id,
                    obj_id: *obj_id,
                    score: p.score,
                    r: p.r,
                    t: p.t,
                    time_s: secs,
                });
            }
        }
        if let Some(r) = results.as_mut() {
            r.write_frame(
                *im_id,
                &rows,
                bop::FrameOutcome::Done {
                    rows: rows.len(),
                    secs,
                },
            )?;
        }
        rows_written += rows.len();
        bar.set_message(format!("{:.1} FPS", frames as f64 / busy_s.max(1e-9)));
    }
    bar.finish_and_clear();
    let mut stdout = std::io::stdout().lock();
    metrics::write_table(&mut stdout, &package, &infos, &tallies, frames, busy_s)?;
    if !bad_frames.is_empty() {
        writeln!(
            stdout,
            "{} frame(s) skipped (unreadable or failed): {:?}",
            bad_frames.len(),
            bad_frames
        )?;
    }
    // The journal goes last: a run killed before this point can still be resumed.
    if let (Some(out), Some(r)) = (&a.results, results.take()) {
        r.finish()?;
        writeln!(stdout, "results ({rows_written} rows) -> {}", out.display())?;
    }
    if frames == 0 {
        bail!("every frame failed");
    }
    Ok(())
}

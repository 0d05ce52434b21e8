//! The bodies of the shared subcommands (see [`crate::cli`]).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use sccn_core::estimator::{CropObservation, Stage, StageObserver};
use sccn_core::image::PlanarF32View;
use sccn_core::mask::CellGrid;
use sccn_core::pnp::Pose;

use crate::backend::BackendProvider;
use crate::bop::{self, BopDataset, ResultRow};
use crate::camera::Camera;
use crate::cli::{BenchArgs, EstimateArgs, EvalArgs, StagesArgs, ensure_parent};
use crate::cputime::percentile;
use crate::draw;
use crate::imageio::{self, RgbImage};
use crate::mesh;
use crate::metrics::{self, ObjectTally};
use crate::session::{FrameReport, Session};

fn camera_or_default(path: Option<&Path>) -> anyhow::Result<Camera> {
    match path {
        Some(p) => Ok(Camera::from_file(p)?),
        None => Ok(Camera::LMO),
    }
}

/// Draws every pose of a report on a copy of the frame.
pub fn overlay<P: BackendProvider>(
    session: &Session<P>,
    rgb: &RgbImage,
    camera: &Camera,
    report: &FrameReport,
) -> RgbImage {
    let mut img = rgb.clone();
    for (i, o) in report.objects.iter().enumerate() {
        let Some(obj) = session.package().object(o.obj_id) else {
            continue;
        };
        for f in &o.failed {
            let [x, y, w, h] = f.box_xywh.map(i64::from);
            draw::draw_rect(&mut img, x, y, x + w, y + h, [128, 128, 128]);
        }
        for p in &o.poses {
            let pose = bop::pose_from_rt(&p.r, p.t);
            let colour = draw::object_colour(i);
            draw::draw_pose(
                &mut img,
                camera,
                &pose,
                obj.model_box_min,
                obj.model_box_size,
                colour,
            );
        }
    }
    img
}

fn indexed_path(path: &Path, index: usize, count: usize) -> PathBuf {
    if count <= 1 {
        return path.to_path_buf();
    }
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("out");
    let ext = path.extension().and_then(|s| s.to_str()).unwrap_or("png");
    path.with_file_name(format!("{stem}_{index:03}.{ext}"))
}

fn print_report(report: &FrameReport) {
    say!(
        "{}  ({:.1} ms, {})",
        report.image.as_deref().unwrap_or("frame"),
        report.total_ms,
        report.backend
    );
    for o in &report.objects {
        if !o.present {
            say!("  obj {:>3} {:<12} absent", o.obj_id, o.name);
            continue;
        }
        for p in &o.poses {
            say!(
                "  obj {:>3} {:<12} score {:.3}  inliers {:>4}/{:<4}  t [{:8.1} {:8.1} {:8.1}] mm  rms {:.2} px",
                o.obj_id,
                o.name,
                p.score,
                p.inliers,
                p.points,
                p.t[0],
                p.t[1],
                p.t[2],
                p.rms_px
            );
        }
        for f in &o.failed {
            say!(
                "  obj {:>3} {:<12} detected at {:?}, no pose: {} ({} points)",
                o.obj_id,
                o.name,
                f.box_xywh,
                f.reason,
                f.points
            );
        }
    }
}

/// `estimate`.
pub fn estimate<P>(provider: &P, a: &EstimateArgs) -> anyhow::Result<()>
where
    P: BackendProvider,
    P::Net: Send + 'static,
{
    let camera = camera_or_default(a.camera.as_deref())?;
    let mut session = Session::open(provider, &a.model)?;
    session.start_placed(provider, a.instance_threads, &a.placement)?;
    crate::cli::check_objects(session.package(), a.objects.as_deref())?;
    let mut reports = Vec::new();
    for (i, path) in a.image.iter().enumerate() {
        let t0 = Instant::now();
        let rgb = imageio::load_rgb(path)?;
        let load_ms = t0.elapsed().as_secs_f64() * 1e3;
        let mut report = session
            .estimate(&rgb, &camera, a.objects.as_deref())
            .with_context(|| format!("{}", path.display()))?;
        report.image = Some(path.display().to_string());
        report.load_ms = Some(load_ms);
        print_report(&report);
        if let Some(out) = &a.overlay {
            let out = indexed_path(out, i, a.image.len());
            ensure_parent(&out)?;
            overlay(&session, &rgb, &camera, &report).save_png(&out)?;
            say!("  overlay -> {}", out.display());
        }
        reports.push(report);
    }
    if let Some(json) = &a.json {
        let text = serde_json::to_string_pretty(&reports)?;
        if json.as_os_str() == "-" {
            say!("{text}");
        } else {
            ensure_parent(json)?;
            std::fs::write(json, text + "\n")
                .with_context(|| format!("cannot write {}", json.display()))?;
        }
    }
    Ok(())
}

/// Pictures collected by `stages`.
#[derive(Default)]
struct StagePictures {
    probabilities: Option<(Vec<f32>, usize, usize, usize)>,
    grids: Vec<(u32, RgbImage)>,
    crops: Vec<(u32, usize, RgbImage, RgbImage, RgbImage, RgbImage)>,
}

impl StageObserver for StagePictures {
    fn segmentation(&mut self, probabilities: &PlanarF32View<'_>) {
        let (w, h, c) = (
            probabilities.width(),
            probabilities.height(),
            probabilities.channels(),
        );
        let mut v = Vec::with_capacity(w * h * c);
        for ch in 0..c {
            for y in 0..h {
                v.extend_from_slice(probabilities.plane_row(ch, y));
            }
        }
        self.probabilities = Some((v, w, h, c));
    }

    fn mask(&mut self, obj_id: u32, grid: &CellGrid<'_>) {
        // One pixel per cell: grey G_0.5, yellow G_0.7, red G_0.9 seeds, white mask; blue frame
        // = cells inside the box.
        let mut img = RgbImage::new(grid.cols(), grid.rows());
        for r in 0..grid.rows() {
            for c in 0..grid.cols() {
                let rgb = if grid.mask(c, r) {
                    [255, 255, 255]
                } else if grid.high(c, r) {
                    [255, 0, 0]
                } else if grid.mid(c, r) {
                    [200, 200, 0]
                } else if grid.low(c, r) {
                    [110, 110, 110]
                } else if grid.boxed(c, r) {
                    [0, 0, 160]
                } else {
                    [0, 0, 0]
                };
                img.put(c as i64, r as i64, rgb);
            }
        }
        self.grids
            .push((obj_id, draw::upscale(&img, grid.cell_image_px())));
    }

    fn crop(&mut self, c: &CropObservation<'_>) {
        let s = c.cc_input.width();
        let n = s * s;
        let plane = |v: &PlanarF32View<'_>, ch: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(n);
            for y in 0..v.height() {
                out.extend_from_slice(v.plane_row(ch, y));
            }
            out
        };
        // Crop RGB back from [-1, 1].
        let mut rgb = Vec::with_capacity(3 * n);
        for ch in 0..3 {
            rgb.extend(plane(&c.cc_input, ch));
        }
        let crop = draw::planes_picture(&rgb, s, s, -1.0, 1.0);
        let mut code = Vec::with_capacity(3 * n);
        let mut sym = Vec::with_capacity(3 * n);
        for ch in 0..3 {
            code.extend(plane(&c.cc_output, ch));
            sym.extend(plane(&c.cc_output, 3 + ch));
        }
        let code_img = draw::planes_picture(&code, s, s, 0.0, 1.0);
        let sym_img = draw::planes_picture(&sym, s, s, -1.0, 1.0);
        let mut pts = crop.clone();
        for p in c.points_crop_px {
            draw::draw_dot(&mut pts, *p, 0, [255, 0, 255]);
        }
        self.crops
            .push((c.obj_id, c.instance, crop, code_img, sym_img, pts));
    }
}

/// `stages`.
pub fn stages<P: BackendProvider>(provider: &P, a: &StagesArgs) -> anyhow::Result<()> {
    let camera = camera_or_default(a.camera.as_deref())?;
    let mut session = Session::open(provider, &a.model)?;
    crate::cli::check_objects(session.package(), a.objects.as_deref())?;
    let rgb = imageio::load_rgb(&a.image)?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let mut pics = StagePictures::default();
    let start = Instant::now();
    let result = session.run_core(&rgb, &camera, a.objects.as_deref(), &mut pics)?;
    let report = session.report(
        &result,
        a.objects.as_deref(),
        start.elapsed().as_secs_f64() * 1e3,
    );
    let mut written = Vec::new();
    let mut save = |name: String, img: &RgbImage| -> anyhow::Result<()> {
        let p = a.out.join(name);
        img.save_png(&p)?;
        written.push(p);
        Ok(())
    };
    save(
        "01_contours.png".into(),
        &draw::binary_picture(session.last_contours(), rgb.width, rgb.height),
    )?;
    if let Some((probs, w, h, c)) = &pics.probabilities {
        for o in &session.package().objects {
            if a.objects
                .as_ref()
                .is_some_and(|ids| !ids.contains(&o.obj_id))
            {
                continue;
            }
            if o.class_index < *c {
                let plane = &probs[o.class_index * w * h..(o.class_index + 1) * w * h];
                save(
                    format!("02_probability_obj{:02}.png", o.obj_id),
                    &draw::heat_picture(plane, *w, *h),
                )?;
            }
        }
    }
    for (obj, img) in &pics.grids {
        save(format!("03_cells_obj{obj:02}.png"), img)?;
    }
    for (obj, inst, crop, code, sym, pts) in &pics.crops {
        save(format!("04_crop_obj{obj:02}_{inst}.png"), crop)?;
        save(format!("05_colorcode_obj{obj:02}_{inst}.png"), code)?;
        save(format!("06_symmetry_obj{obj:02}_{inst}.png"), sym)?;
        save(format!("07_points_obj{obj:02}_{inst}.png"), pts)?;
    }
    let mut ov = overlay(&session, &rgb, &camera, &report);
    for d in &result.detections {
        let b = d.bbox;
        draw::draw_rect(
            &mut ov,
            i64::from(b.x0),
            i64::from(b.y0),
            i64::from(b.x1),
            i64::from(b.y1),
            [0, 160, 255],
        );
    }
    save("08_overlay.png".into(), &ov)?;
    print_report(&report);
    for p in &written {
        say!("  -> {}", p.display());
    }
    Ok(())
}

/// A timed frame as the bench records it.
#[derive(Clone, Copy, Debug)]
struct FrameRow {
    /// Frame index (release order).
    index: usize,
    /// Wall time from the frame's start to its result, ms.
    ms: f64,
    /// The worker thread's CPU time over the frame, ms.
    cpu_ms: Option<f64>,
    /// With `--rate`: how long after its release the frame started, ms.
    late_ms: Option<f64>,
    /// The kernel's accounting of the worker thread over the frame.
    usage: Option<crate::cputime::ThreadUsage>,
    /// Per-stage times.
    timings: sccn_core::estimator::StageTimings,
    /// With `--probe`: the machine probes run right after the frame.
    probe: Option<crate::probe::ProbeTimes>,
}
/// One bench worker's timed frames.
type WorkerFrames = Vec<FrameRow>;

/// Off-CPU time (wall - thread CPU, ms) from which a bench frame counts as preempted.
const PREEMPTED_MS: f64 = 1.0;
/// A paced frame that starts this long after its release (ms) is counted as late: the frame
/// before it overran (sleep wake-up jitter is well under it).
const LATE_MS: f64 = 1.0;

/// `bench`: per-stage latency over `--frames` frames; with `--workers N`, N sessions (each its
/// own nets and workspace) take frames from one queue, and the stream throughput is reported
/// next to the latencies. Every timed frame must reproduce the warm-up frame's detections bit
/// for bit (same image, same package): a worker that differs fails the run.
pub fn bench<P>(provider: &P, a: &BenchArgs) -> anyhow::Result<()>
where
    P: BackendProvider,
    P::Net: Send + 'static,
{
    use std::sync::atomic::{AtomicUsize, Ordering};

    if a.frames == 0 {
        bail!("--frames must be at least 1");
    }
    if a.workers == 0 {
        bail!("--workers must be at least 1");
    }
    if let Some(hz) = a.rate
        && !(hz.is_finite() && hz > 0.0)
    {
        bail!("--rate must be a positive number of frames per second (got {hz})");
    }
    let camera = camera_or_default(a.camera.as_deref())?;
    a.placement.prepare_process()?;
    let mut sessions = Vec::with_capacity(a.workers);
    for w in 0..a.workers {
        let mut session = Session::open(provider, &a.model)?;
        // Worker w's frame thread is placed as thread w * T, its helpers after it.
        session.start_instance_threads_placed(
            provider,
            a.instance_threads,
            &a.placement,
            w * a.instance_threads + 1,
        )?;
        sessions.push(session);
    }
    crate::cli::check_objects(sessions[0].package(), a.objects.as_deref())?;
    let rgb = imageio::load_rgb(&a.image)?;
    let objects = a.objects.as_deref();
    let noop = &mut sccn_core::estimator::NoObserver;
    let reference = sessions[0].run_core(&rgb, &camera, objects, noop)?;
    let next = AtomicUsize::new(0);
    // The instant frame 0 is released (the first worker past the barrier sets it).
    let released = std::sync::OnceLock::<Instant>::new();
    let released_ref = &released;
    // Each worker warms up on its own thread: a frame's first runs on a new thread are slow
    // (tract's per-thread scratch buffers and the thread's malloc arena are made then; warming
    // up on the main thread left the first timed frame at 1.6x the median, the run's maximum).
    // The clock starts when every worker is warm.
    let ready = std::sync::Barrier::new(a.workers + 1);
    let (rgb_ref, camera_ref, reference_ref, next_ref) = (&rgb, &camera, &reference, &next);
    let ready_ref = &ready;
    let mut t_all = Instant::now();
    let mut steal0 = None;
    let outcomes: Vec<anyhow::Result<WorkerFrames>> = std::thread::scope(|scope| {
        let handles: Vec<_> = sessions
            .iter_mut()
            .enumerate()
            .map(|(w, session)| {
                scope.spawn(move || -> anyhow::Result<WorkerFrames> {
                    // A panic is caught here too, so that the barrier is reached on every path
                    // and no thread waits for ever.
                    let warm = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        a.placement
                            .apply_to_current_thread(w * a.instance_threads)?;
                        // Built on the worker's thread: its pages are first touched there.
                        let probe = a.probe.then(crate::probe::MachineProbe::new);
                        for _ in 0..a.warmup {
                            session.run_frame(rgb_ref, camera_ref, objects)?;
                            if let Some(p) = &probe {
                                p.run();
                            }
                        }
                        anyhow::Ok(probe)
                    }));
                    ready_ref.wait();
                    let probe =
                        warm.unwrap_or_else(|_| Err(anyhow::anyhow!("a bench worker panicked")))?;
                    let mut out = Vec::new();
                    let start = *released_ref.get_or_init(Instant::now);
                    loop {
                        let i = next_ref.fetch_add(1, Ordering::Relaxed);
                        if i >= a.frames {
                            return Ok(out);
                        }
                        let release = a
                            .rate
                            .map(|hz| start + std::time::Duration::from_secs_f64(i as f64 / hz));
                        if let Some(r) = release {
                            let now = Instant::now();
                            if r > now {
                                std::thread::sleep(r - now);
                            }
                        }
                        let u0 = crate::cputime::thread_usage();
                        let c0 = crate::cputime::thread_cpu_ns();
                        let t0 = Instant::now();
                        let r = session.run_frame(rgb_ref, camera_ref, objects)?;
                        let ms = t0.elapsed().as_secs_f64() * 1e3;
                        let cpu = match (c0, crate::cputime::thread_cpu_ns()) {
                            (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 / 1e6),
                            _ => None,
                        };
                        let usage = match (u0, crate::cputime::thread_usage()) {
                            (Some(a), Some(b)) => Some(b.since(&a)),
                            _ => None,
                        };
                        if r.detections != reference_ref.detections {
                            bail!("frame {i}: the detections differ from the warm-up frame's");
                        }
                        let late_ms =
                            release.map(|r| t0.saturating_duration_since(r).as_secs_f64() * 1e3);
                        out.push(FrameRow {
                            index: i,
                            ms,
                            cpu_ms: cpu,
                            late_ms,
                            usage,
                            timings: r.timings,
                            probe: probe.as_ref().map(|p| p.run()),
                        });
                    }
                })
            })
            .collect();
        ready_ref.wait();
        t_all = Instant::now();
        steal0 = crate::cputime::steal_ticks();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a bench worker panicked")))
            })
            .collect()
    });
    let wall_s = t_all.elapsed().as_secs_f64();
    let steal_ms = match (
        steal0,
        crate::cputime::steal_ticks(),
        crate::cputime::ms_per_tick(),
    ) {
        (Some(a), Some(b), Some(ms)) => Some(b.saturating_sub(a) as f64 * ms),
        _ => None,
    };
    let mut per_stage: Vec<Vec<f64>> = (0..Stage::COUNT)
        .map(|_| Vec::with_capacity(a.frames))
        .collect();
    let mut total = Vec::with_capacity(a.frames);
    let mut wall_cpu = Vec::with_capacity(a.frames);
    let mut rows: WorkerFrames = Vec::with_capacity(a.frames);
    for outcome in outcomes {
        for row in outcome? {
            rows.push(row);
            total.push(row.ms);
            if let Some(c) = row.cpu_ms {
                wall_cpu.push((row.ms, c));
            }
            for s in Stage::ALL {
                per_stage[s as usize].push(row.timings.get(s) as f64 / 1e6);
            }
        }
    }
    if let Some(path) = &a.frames_csv {
        rows.sort_by_key(|r| r.index);
        let mut csv = String::from(
            "frame,total_ms,cpu_ms,late_ms,system_ms,minor_faults,major_faults,\
             involuntary_switches",
        );
        for s in Stage::ALL {
            csv.push(',');
            csv.push_str(s.name());
            csv.push_str("_ms");
        }
        if a.probe {
            for name in crate::probe::PROBE_NAMES {
                csv.push_str(&format!(",probe_{name}_us"));
            }
        }
        csv.push('\n');
        for row in &rows {
            csv.push_str(&format!("{},{:.4},", row.index, row.ms));
            if let Some(c) = row.cpu_ms {
                csv.push_str(&format!("{c:.4}"));
            }
            csv.push(',');
            if let Some(l) = row.late_ms {
                csv.push_str(&format!("{l:.4}"));
            }
            match row.usage {
                Some(u) => csv.push_str(&format!(
                    ",{:.3},{},{},{}",
                    u.system_ns as f64 / 1e6,
                    u.minor_faults,
                    u.major_faults,
                    u.involuntary_switches
                )),
                None => csv.push_str(",,,,"),
            }
            for s in Stage::ALL {
                csv.push_str(&format!(",{:.4}", row.timings.get(s) as f64 / 1e6));
            }
            if let Some(p) = row.probe {
                for us in p.us {
                    csv.push_str(&format!(",{us:.2}"));
                }
            }
            csv.push('\n');
        }
        std::fs::write(path, csv).with_context(|| format!("cannot write {}", path.display()))?;
    }
    say!(
        "{} frames of {} ({}x{}), {} detections per frame, {} worker{}, {} instance thread{} \
         per worker, PnP passes {}, {}",
        a.frames,
        a.image.display(),
        rgb.width,
        rgb.height,
        reference.detections.len(),
        a.workers,
        if a.workers == 1 { "" } else { "s" },
        sessions[0].instance_threads(),
        if sessions[0].instance_threads() == 1 {
            ""
        } else {
            "s"
        },
        sccn_core::pnp::cpu::active_passes(),
        sessions[0].backend()
    );
    if let Some(placed) = a.placement.describe() {
        say!("{placed}");
    }
    if let Some((runtime, period)) = a.placement.rt_throttling() {
        say!(
            "note: the kernel may pause real-time threads that run more than {runtime} of \
             every {period} us (/proc/sys/kernel/sched_rt_runtime_us) for other threads: \
             back-to-back frames at SCHED_FIFO can meet such pauses, a camera loop that waits \
             for frames does not"
        );
    }
    say!(
        "{:<12} {:>9} {:>9} {:>9}",
        "stage",
        "p50 ms",
        "p99 ms",
        "max ms"
    );
    let row = |name: &str, v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        say!(
            "{:<12} {:>9.3} {:>9.3} {:>9.3}",
            name,
            percentile(v, 0.5),
            percentile(v, 0.99),
            v.last().copied().unwrap_or(f64::NAN)
        );
    };
    for s in Stage::ALL {
        row(s.name(), &mut per_stage[s as usize]);
    }
    row("total", &mut total);
    let p50 = percentile(&total, 0.5);
    say!(
        "total max / p50: {:.2}, p99 / p50: {:.2}",
        total.last().copied().unwrap_or(f64::NAN) / p50,
        percentile(&total, 0.99) / p50
    );
    if sessions[0].instance_threads() > 1 {
        say!(
            "(per-instance stages summed over the instance threads; no off-CPU split: the \
             frame's thread waits for its helpers)"
        );
    } else if wall_cpu.len() == total.len() {
        // Which frames lost their core for a while (other processes, a VM host): only the worker
        // thread's CPU time is counted, so with net threads (`--threads` > 1) every frame looks
        // preempted.
        let on = crate::cputime::on_cpu_frames(&wall_cpu, PREEMPTED_MS);
        let kept = &on.kept_ms;
        say!(
            "frames off the CPU for >= {PREEMPTED_MS} ms (wall - worker thread CPU): {} of {} \
             (longest {:.3} ms); the other {}: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms, \
             max / p50 {:.2}",
            on.preempted,
            total.len(),
            on.max_off_cpu_ms,
            kept.len(),
            percentile(kept, 0.5),
            percentile(kept, 0.99),
            kept.last().copied().unwrap_or(f64::NAN),
            kept.last().copied().unwrap_or(f64::NAN) / percentile(kept, 0.5)
        );
    }
    if let Some(hz) = a.rate {
        // Latency as a camera sees it: from the frame's release to its result.
        let mut from_release: Vec<f64> = rows
            .iter()
            .map(|r| r.ms + r.late_ms.unwrap_or(0.0))
            .collect();
        from_release.sort_by(f64::total_cmp);
        let late: Vec<f64> = rows
            .iter()
            .filter_map(|r| r.late_ms)
            .filter(|&l| l >= LATE_MS)
            .collect();
        let p50r = percentile(&from_release, 0.5);
        say!(
            "released at {hz} Hz: {} of {} frames started {LATE_MS} ms or more after their \
             release (longest {:.3} ms); latency from release p50 {:.3} ms, p99 {:.3} ms, max \
             {:.3} ms, max / p50 {:.2}",
            late.len(),
            rows.len(),
            late.iter().copied().fold(0.0, f64::max),
            p50r,
            percentile(&from_release, 0.99),
            from_release.last().copied().unwrap_or(f64::NAN),
            from_release.last().copied().unwrap_or(f64::NAN) / p50r
        );
    }
    let usages: Vec<crate::cputime::ThreadUsage> = rows.iter().filter_map(|r| r.usage).collect();
    if usages.len() == rows.len() {
        // A frame that faults or enters the kernel does more work than its neighbours: these
        // counts tell such frames from frames whose core simply ran slower.
        let sum = |f: fn(&crate::cputime::ThreadUsage) -> u64| usages.iter().map(f).sum::<u64>();
        say!(
            "kernel accounting of the timed frames (worker threads): {} minor and {} major page \
             faults, {} involuntary context switches, {:.1} ms system time (sampled at the \
             scheduler tick)",
            sum(|u| u.minor_faults),
            sum(|u| u.major_faults),
            sum(|u| u.involuntary_switches),
            sum(|u| u.system_ns) as f64 / 1e6
        );
    }
    if let Some(ms) = steal_ms {
        // Time a VM's host gave the vCPUs to something else (all vCPUs, counted at the tick):
        // 0 while frames slow down means the vCPU ran, only slower (shared caches, a
        // hyper-thread sibling), which `--probe` looks into.
        say!("steal time over the run (all CPUs, the host ran something else): {ms:.0} ms");
    }
    if a.probe {
        print_probe_split(&rows);
    }
    say!("FPS (1000 / p50 total): {:.1}", 1000.0 / p50);
    say!(
        "throughput ({} frames / {:.2} s wall, {} worker{}): {:.1} FPS",
        a.frames,
        wall_s,
        a.workers,
        if a.workers == 1 { "" } else { "s" },
        a.frames as f64 / wall_s
    );
    Ok(())
}

/// Frames at least this many times the median count as slow in the probe split.
const PROBE_SLOW_RATIO: f64 = 1.3;

/// `bench --probe`'s summary: each machine probe's spread, and how it ran next to the slow
/// frames against the others.
fn print_probe_split(rows: &[FrameRow]) {
    use crate::probe::PROBE_NAMES;
    let frames: Vec<(f64, crate::probe::ProbeTimes)> =
        rows.iter().filter_map(|r| Some((r.ms, r.probe?))).collect();
    let split = crate::probe::split_by_frame_time(&frames, PROBE_SLOW_RATIO);
    let mut spread = String::new();
    for (k, name) in PROBE_NAMES.iter().enumerate() {
        let max = frames.iter().map(|f| f.1.us[k]).fold(f64::NAN, f64::max);
        spread.push_str(&format!(
            " {name} {:.1} us (max / p50 {:.2});",
            split.median_us[k],
            max / split.median_us[k]
        ));
    }
    say!("machine probes after each frame, p50:{spread}");
    let mut side = String::new();
    for (k, name) in PROBE_NAMES.iter().enumerate() {
        side.push_str(&format!(
            " {name} {:.2} ({:.2});",
            split.slow_ratio[k], split.other_ratio[k]
        ));
    }
    say!(
        "next to the {} frames over {PROBE_SLOW_RATIO}x the median (the other {} in brackets), \
         each probe's median / its p50:{side} a probe as slow as the frames means the machine \
         ran slower, not the pipeline",
        split.slow_frames,
        split.other_frames
    );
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

//! `bench`: per-stage latency over repeated runs of one image, with the machine probes that say
//! whether a slow frame was the frame or the machine.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use sccn_core::estimator::Stage;

use crate::backend::BackendProvider;
use crate::cputime::percentile;
use crate::imageio::{self};
use crate::session::Session;

use super::camera_or_default;

/// `bench` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Model package directory.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Input image.
    #[arg(long, value_name = "FILE")]
    pub image: PathBuf,
    /// Timed frames.
    #[arg(long, default_value_t = 100)]
    pub frames: usize,
    /// Untimed warm-up frames, run by each worker on its own thread before the clock starts (a
    /// thread's first frames are slower: tract's scratch buffers, the thread's malloc arena).
    #[arg(long, default_value_t = 10)]
    pub warmup: usize,
    /// Release frames at this rate (Hz), as a camera does, instead of back to back: frame i is
    /// released i / RATE s after the start and waits for it; a frame that starts after its
    /// release (the one before it overran) is counted, and its latency from the release is
    /// reported. Latencies in the table stay from a frame's start to its result.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// Camera (default: LM-O's).
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    /// Objects to run (default: all).
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    pub objects: Option<Vec<u32>>,
    /// Frames in flight at once, each on its own worker thread with its own loaded nets and
    /// workspace (a camera stream on several cores; use `--threads 1` with it). 1 = one frame
    /// at a time.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Threads that run the detections of a frame (colour-code net, sampling, PnP), each with
    /// its own colour-code net: several objects per frame on several cores, the same poses bit
    /// for bit. 1 = all on the frame's thread. Use `--threads 1` with it;
    /// each worker has its own.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub instance_threads: usize,
    /// Also write every timed frame's times here (CSV: frame, total_ms, cpu_ms (the worker
    /// thread's CPU time), late_ms (with --rate: how long after its release the frame started;
    /// else empty), system_ms (its part in the kernel), minor_faults, major_faults,
    /// involuntary_switches, then one column per stage in ms), to see where and when the slow
    /// frames happen and whether they did more work.
    #[arg(long, value_name = "FILE")]
    pub frames_csv: Option<PathBuf>,
    /// Time fixed machine probes after every frame, outside its time (a dependent multiply
    /// chain, vector multiply-adds, pointer chases through L2-, L3- and memory-sized buffers:
    /// about 1 ms and 74 MiB per worker) and report how they ran next to the slow frames: tells
    /// a machine that ran slower (a VM host, a hyper-thread sibling, clock changes) from frames
    /// that did more work. Adds `probe_*_us` columns to `--frames-csv`. With `--rate` the probes
    /// use the gap before the next release (a frame that overran starts ~1 ms later still).
    #[arg(long)]
    pub probe: bool,
    /// Thread placement for latency-bounded runs: CPU pinning, real-time priority, locked
    /// memory (`--pin-cpus`, `--fifo-priority`, `--lock-memory`).
    #[command(flatten)]
    pub placement: crate::realtime::ThreadPlacement,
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
        session.start_instance_threads(
            provider,
            a.instance_threads,
            &a.placement,
            w * a.instance_threads + 1,
        )?;
        sessions.push(session);
    }
    crate::session::check_objects(sessions[0].package(), a.objects.as_deref())?;
    let rgb = imageio::load_rgb(&a.image)?;
    let objects = a.objects.as_deref();
    // The reference on the frame's thread alone: an observer of the crops (the trait's
    // default) keeps a frame's detections there.
    struct OnOneThread;
    impl sccn_core::estimator::StageObserver for OnOneThread {}
    let reference = sessions[0].run_frame_observed(&rgb, &camera, objects, &mut OnOneThread)?;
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

//! The shared subcommands of the sccn runners (estimate, eval, stages, contours, bench), written
//! once and generic over a [`BackendProvider`]. A runner binary adds its backend flags and calls
//! [`run`] (see /work/notes/APP-CLI.md).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use sccn_core::contour::{ContourParams, DEFAULT_CONTOUR_THRESHOLD, contour_map};
use sccn_core::image::GrayViewMut;

use crate::backend::BackendProvider;
use crate::imageio;

/// Examples for the top-level `--help` of a runner binary.
pub const EXAMPLES: &str = "\
Examples:
  # The demo: poses of the LM-O objects in the shipped sample frame, with an overlay picture
  sccn estimate --model models/lmo --image fixtures/lmo-sample/rgb/000038.png \\
       --camera fixtures/lmo-sample/camera.json --overlay overlay.png
  # Poses as JSON, only the ape (1) and the can (5)
  sccn estimate --model models/lmo --image frame.png --objects 1,5 --json poses.json
  # ADD(-S) table and BOP results CSV on a BOP scene
  sccn eval --model models/lmo --bop /data/lmo --split test --scene 2 --results sccn_lmo-test.csv
  # Stage by stage per object, a real and a synthetic scene side by side
  sccn diagnose --model models/lmo --scene /data/lmo/test/000002=/data/lmo/test_targets_dev.json \\
       --scene /data/synth/test_synth/000000
  # The pose stage alone on ground-truth crops of a rendered split: exact, noisy, net codes
  sccn pose-bench --model models/lmo --bop /data/synth --codes exact,noise:0.1,net \\
       --stage spec --stage points=both,margin=2,window=2,thr-crop=2
  # One picture per stage, to debug a new object
  sccn stages --model models/lmo --image frame.png --out stages/
  # The contour map of SPEC 1 (0/255 PNG)
  sccn contours --image frame.png --threshold 5760 --out contours.png
  # Per-stage latency table over 200 frames
  sccn bench --model models/lmo --image frame.png --frames 200
  # Eight objects of one frame on 2 cores (the detections split over 2 threads)
  sccn bench --model models/lmo --image frame.png --frames 200 --instance-threads 2 --threads 1
  # The same as a camera stream on 2 cores: 2 frames in flight, throughput FPS
  sccn bench --model models/lmo --image frame.png --frames 200 --workers 2 --threads 1
  # Latency as a 30 Hz camera sees it, the frame thread pinned to CPU 1 at real-time priority
  sccn bench --model models/lmo --image frame.png --frames 1000 --rate 30 --pin-cpus 1 --fifo-priority 50
  # Stream: one JSON line per image path read from stdin
  ls frames/*.png | sccn stream --model models/lmo --stdin
  # Stream: the newest image of a directory as images arrive (older waiting ones skipped)
  sccn stream --model models/lmo --dir /run/frames --follow --latest";

/// The shared subcommands.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum Command {
    /// Estimate 6D poses in one or more images: table on stdout, optional JSON and overlay.
    Estimate(EstimateArgs),
    /// Run a BOP scene: ADD(-S) per object and mean, ADD-S' for symmetric objects, FPS; write
    /// the BOP results CSV.
    Eval(EvalArgs),
    /// Write one PNG per pipeline stage of one image (contours, probability, cells and box,
    /// crop, colour code, symmetry code, sampled points, overlay).
    Stages(StagesArgs),
    /// Write the contour map (SPEC 1) of an image as a 0/255 PNG.
    Contours(ContoursArgs),
    /// Per-stage latency (p50, p99, max) over repeated runs of one image.
    Bench(BenchArgs),
    /// Frames from a directory or stdin, one JSON line per frame on stdout (warm-up first): the
    /// way a robot process runs sccn.
    Stream(crate::stream::StreamArgs),
    /// Per-object diagnostics of each stage on BOP scenes, side by side: detection recall and
    /// precision against the visible boxes, false detections per frame, the colour-code stage's
    /// ADD(-S) on ground-truth boxes, the full pipeline's ADD(-S).
    Diagnose(crate::diagnose::DiagnoseArgs),
    /// The pose stage alone on ground-truth crops of a rendered split, with exact codes, exact
    /// codes under named error models, or the package's colour-code net's: ADD(-S), rotation,
    /// translation and depth errors, time per pose, for each pose-stage setting.
    PoseBench(crate::posebench::PoseBenchArgs),
}

/// `estimate` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct EstimateArgs {
    /// Model package directory (holds manifest.json).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Input images (PNG or JPEG, the package's image size).
    #[arg(long, value_name = "FILE", num_args = 1.., required = true)]
    pub image: Vec<PathBuf>,
    /// Camera: BOP camera.json or a file with cam_K (default: LM-O's Kinect intrinsics).
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    /// Objects to report, BOP ids, comma-separated (default: every object of the package).
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    pub objects: Option<Vec<u32>>,
    /// Write the poses as JSON (one object per image, in an array; `-` for stdout).
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// Write the overlay picture (projected model box and axes); with several images, the
    /// image's index is added before the extension.
    #[arg(long, value_name = "OUT.png")]
    pub overlay: Option<PathBuf>,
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

/// `stages` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct StagesArgs {
    /// Model package directory.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Input image.
    #[arg(long, value_name = "FILE")]
    pub image: PathBuf,
    /// Output directory (created).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Camera (default: LM-O's).
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    /// Objects to picture (default: all).
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    pub objects: Option<Vec<u32>>,
}

/// `contours` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct ContoursArgs {
    /// Input image.
    #[arg(long, value_name = "FILE")]
    pub image: PathBuf,
    /// Threshold T of SPEC 1 (contour = score > T).
    #[arg(long, default_value_t = DEFAULT_CONTOUR_THRESHOLD)]
    pub threshold: u32,
    /// Output PNG (8-bit, 0 or 255).
    #[arg(long, value_name = "FILE.png")]
    pub out: PathBuf,
}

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

/// Runs one shared subcommand with `provider`'s backend.
pub fn run<P>(provider: &P, command: &Command) -> anyhow::Result<()>
where
    P: BackendProvider,
    P::Net: Send + 'static,
{
    match command {
        Command::Contours(a) => contours(a),
        Command::Estimate(a) => crate::commands::estimate(provider, a),
        Command::Eval(a) => crate::commands::eval(provider, a),
        Command::Stages(a) => crate::commands::stages(provider, a),
        Command::Bench(a) => crate::commands::bench(provider, a),
        Command::Diagnose(a) => crate::diagnose::diagnose(provider, a),
        Command::PoseBench(a) => crate::posebench::pose_bench(provider, a),
        Command::Stream(a) => {
            let stdout = std::io::stdout();
            let frames = crate::stream::run(provider, a, &mut stdout.lock())?;
            eprintln!("stream: {frames} frames");
            Ok(())
        }
    }
}

/// Prints an error and its causes to stderr (`error: ...`, `  caused by: ...`) and returns exit
/// code 1; success is 0.
pub fn report<T>(result: anyhow::Result<T>) -> ExitCode {
    match result {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            let mut lines = error_lines(&e).into_iter();
            if let Some(first) = lines.next() {
                eprintln!("error: {first}");
            }
            for cause in lines {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::from(1)
        }
    }
}

/// The lines [`report`] prints for an error: its message, then each cause that the line before
/// does not already say (many errors put their source in their own message, "cannot read X:
/// {source}"). The language bindings join them with ": ".
pub fn error_lines(e: &anyhow::Error) -> Vec<String> {
    let mut lines = vec![e.to_string()];
    let mut shown = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !shown.contains(&text) {
            lines.push(text.clone());
        }
        shown = text;
    }
    lines
}

/// The contour map of `image` at `threshold` as a 0/1 buffer (width x height).
pub fn contour_buffer(image: &imageio::RgbImage, threshold: u32) -> anyhow::Result<Vec<u8>> {
    let view = image.view().context("image buffer")?;
    let mut map = vec![0u8; image.width * image.height];
    let mut out = GrayViewMut::packed(&mut map, image.width, image.height)
        .map_err(|e| anyhow::anyhow!("contour buffer: {e}"))?;
    contour_map(&view, &ContourParams { threshold }, &mut out)
        .map_err(|e| anyhow::anyhow!("contour stage: {e}"))?;
    Ok(map)
}

fn contours(a: &ContoursArgs) -> anyhow::Result<()> {
    let img = imageio::load_rgb(&a.image)?;
    let mut map = contour_buffer(&img, a.threshold)?;
    let count = map.iter().filter(|&&v| v != 0).count();
    for v in &mut map {
        *v = if *v != 0 { 255 } else { 0 };
    }
    ensure_parent(&a.out)?;
    imageio::save_png(&a.out, &map, img.width, img.height, 1)?;
    say!(
        "{}: {}x{}, threshold {}, {} contour pixels ({:.2} %) -> {}",
        a.image.display(),
        img.width,
        img.height,
        a.threshold,
        count,
        100.0 * count as f64 / (img.width * img.height) as f64,
        a.out.display()
    );
    Ok(())
}

/// Creates the parent directory of `path` when it has one.
pub fn ensure_parent(path: &Path) -> anyhow::Result<()> {
    if let Some(p) = path.parent()
        && !p.as_os_str().is_empty()
    {
        std::fs::create_dir_all(p).with_context(|| format!("cannot create {}", p.display()))?;
    }
    Ok(())
}

/// Parses nothing: checks the `--objects` list against the package (unknown id: error listing
/// the known ones).
pub fn check_objects(
    package: &crate::package::ModelPackage,
    objects: Option<&[u32]>,
) -> anyhow::Result<()> {
    if let Some(ids) = objects {
        if ids.is_empty() {
            bail!("--objects is empty");
        }
        for id in ids {
            if package.object(*id).is_none() {
                let known: Vec<String> = package
                    .objects
                    .iter()
                    .map(|o| format!("{} ({})", o.obj_id, o.name))
                    .collect();
                bail!(
                    "unknown object id {id}: package {} has {}",
                    package.name,
                    known.join(", ")
                );
            }
        }
    }
    Ok(())
}

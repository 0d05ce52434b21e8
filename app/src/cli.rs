//! The shared subcommands of the sccn runners (estimate, eval, stages, contours, bench, stream,
//! diagnose, pose-bench), written once and generic over a [`BackendProvider`]. A runner binary
//! adds its backend flags and calls [`run`]. This module only dispatches: each subcommand's
//! arguments and body live in its own module, and nothing in the crate depends on this one.

use std::path::PathBuf;
use std::process::ExitCode;

use sccn_core::contour::DEFAULT_CONTOUR_THRESHOLD;

use crate::backend::BackendProvider;
#[cfg(feature = "bench")]
use crate::commands::BenchArgs;
use crate::commands::{EstimateArgs, EvalArgs, StagesArgs};
use crate::imageio;
use crate::outputs::ensure_parent;
use crate::session::contour_buffer;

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
    #[cfg(feature = "bench")]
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
        #[cfg(feature = "bench")]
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

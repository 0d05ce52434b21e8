//! `sccn-sampler-bench`: samples per second and CPU time per sample of the Rust sampler, as a
//! table (one row per thread count; the frames are decoded once before the timed batches, and
//! that decoding is reported on its own line).
//!
//!     cargo run --release -p sccn-sampler --bin sccn-sampler-bench -- \
//!         --bop /work/data/sampler_lmo --objects 1,5,6,8,9,10,11,12 --net cc --threads 1,2

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use sccn_sampler::dataset::{SplitIndex, parse_mode};
use sccn_sampler::pipeline::{SampleKind, Sampler, SamplerConfig};
use sccn_sampler::samples::{CcSettings, SegSettings};

#[derive(Parser, Debug)]
#[command(about = "Throughput and CPU time per sample of the Rust training sampler")]
struct Args {
    /// BOP dataset root.
    #[arg(long)]
    bop: PathBuf,
    /// Split.
    #[arg(long, default_value = "train_synth")]
    split: String,
    /// Object ids in class order, comma-separated.
    #[arg(long, value_delimiter = ',')]
    objects: Vec<u32>,
    /// `cc` (colour-code crops) or `seg` (segmentation frames).
    #[arg(long, default_value = "cc")]
    net: String,
    /// Crop side S.
    #[arg(long, default_value_t = 64)]
    crop: usize,
    /// Segmentation downscale (and the probability planes' resolution).
    #[arg(long, default_value_t = 4)]
    downscale: usize,
    /// Segmentation training window HxW at net resolution.
    #[arg(long, default_value = "96x128")]
    seg_size: String,
    /// Override every object's colour-code mode.
    #[arg(long)]
    cc_mode: Option<String>,
    /// Samples per batch.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Thread counts to run, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Timed batches per row.
    #[arg(long, default_value_t = 100)]
    batches: usize,
    /// Most frames in memory (0: all).
    #[arg(long, default_value_t = 0)]
    frames_in_memory: usize,
    /// No augmentation.
    #[arg(long)]
    no_augment: bool,
}

/// CPU seconds (user + system) of the whole process so far.
fn process_cpu_seconds() -> f64 {
    let mut ru = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // An FFI call that only writes the struct it is given.
    #[allow(unsafe_code)]
    // SAFETY: `ru` is a valid, writable rusage; RUSAGE_SELF is a valid `who`.
    let ok = unsafe { libc::getrusage(libc::RUSAGE_SELF, ru.as_mut_ptr()) } == 0;
    if !ok {
        return f64::NAN;
    }
    #[allow(unsafe_code)]
    // SAFETY: getrusage succeeded and filled the struct.
    let ru = unsafe { ru.assume_init() };
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(ru.ru_utime) + t(ru.ru_stime)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a = Args::parse();
    if a.objects.is_empty() {
        return Err("--objects is required".into());
    }
    let index = SplitIndex::open(&a.bop, &a.split, None)?;
    let mode = match &a.cc_mode {
        None => None,
        Some(m) => Some(parse_mode(m).ok_or_else(|| format!("unknown --cc-mode {m}"))?),
    };
    let kind = if a.net == "seg" {
        let (h, w) = a
            .seg_size
            .split_once('x')
            .and_then(|(h, w)| Some((h.parse().ok()?, w.parse().ok()?)))
            .ok_or("--seg-size: expected HxW")?;
        SampleKind::Seg(SegSettings {
            obj_ids: a.objects.clone(),
            contour_threshold: index.contour_threshold,
            height: h,
            width: w,
            downscale: a.downscale,
            augment: !a.no_augment,
            background_saturation: (1.0, 1.0),
            background_noise: (0.0, 0.0),
        })
    } else {
        SampleKind::ColorCode(CcSettings {
            obj_ids: a.objects.clone(),
            specs: a
                .objects
                .iter()
                .map(|&o| index.colorcode_spec(o, mode))
                .collect::<Result<_, _>>()?,
            boxes: a
                .objects
                .iter()
                .map(|&o| index.model_box(o))
                .collect::<Result<_, _>>()?,
            contour_threshold: index.contour_threshold,
            crop: a.crop,
            prob_downscale: a.downscale,
            augment: !a.no_augment,
            occluder_p: 0.5,
            background_saturation: (1.0, 1.0),
            background_noise: (0.0, 0.0),
        })
    };
    println!(
        "sccn-sampler-bench: {} {} frames of {}/{}, batch {}, augment {}",
        a.net,
        index.frames.len(),
        a.bop.display(),
        a.split,
        a.batch,
        !a.no_augment
    );
    println!(
        "| threads | samples | wall s | samples/s | CPU s | CPU ms / sample | cores per 100 samples/s |"
    );
    println!("|---|---|---|---|---|---|---|");
    for &threads in &a.threads {
        let cfg = SamplerConfig {
            seed: 1,
            batch: a.batch,
            threads,
            prefetch: 2 * threads,
            frames_in_memory: a.frames_in_memory,
            uses_per_item: 4.0,
        };
        let sampler = Sampler::new(index.clone(), kind.clone(), cfg, 0.1)?;
        let (c0, t0) = (process_cpu_seconds(), Instant::now());
        sampler.batch(0)?; // decodes the frames (all of them, or the first chunk)
        let (load_wall, load_cpu) = (t0.elapsed().as_secs_f64(), process_cpu_seconds() - c0);
        let (c0, t0) = (process_cpu_seconds(), Instant::now());
        let mut n = 0usize;
        for b in sampler.epoch(1, a.batches) {
            let b = b?;
            n += match &b {
                sccn_sampler::pipeline::Batch::Seg { n, .. } => *n,
                sccn_sampler::pipeline::Batch::ColorCode { n, .. } => *n,
            };
            sampler.recycle(b);
        }
        let (wall, cpu) = (t0.elapsed().as_secs_f64(), process_cpu_seconds() - c0);
        println!(
            "| {threads} | {n} | {wall:.2} | {:.0} | {cpu:.2} | {:.3} | {:.3} |",
            n as f64 / wall,
            1e3 * cpu / n as f64,
            100.0 * cpu / n as f64
        );
        eprintln!(
            "  (decoding before the timed batches: {load_wall:.2} s wall, {load_cpu:.2} s CPU)"
        );
    }
    Ok(())
}

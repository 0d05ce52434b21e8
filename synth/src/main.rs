//! `sccn-synth`: renders a synthetic BOP dataset of the given object models.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use sccn_synth::dataset::{DatasetConfig, generate, load_inputs};
use sccn_synth::scene::{SceneLayout, SceneParams};
use sccn_synth::table::TableParams;

/// Render a synthetic BOP dataset (rgb, masks, coord images, contours, scene_gt*.json).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Folder with models_info.json and obj_XXXXXX.ply.
    #[arg(long)]
    models: PathBuf,
    /// Folder of background photos (png/jpg); procedural backgrounds are always mixed in.
    /// May be given several times (e.g. the shared photos and the wallpapers of
    /// `scripts/setup_textures.sh`): the photos of every folder are used.
    #[arg(long)]
    backgrounds: Vec<PathBuf>,
    /// BOP camera.json.
    #[arg(long)]
    camera: PathBuf,
    /// Output dataset folder.
    #[arg(long)]
    out: PathBuf,
    /// Number of scenes.
    #[arg(long, default_value_t = 1)]
    scenes: usize,
    /// Images per scene.
    #[arg(long, default_value_t = 100)]
    per_scene: usize,
    /// First scene id (to add scenes to an existing split).
    #[arg(long, default_value_t = 0)]
    first_scene: usize,
    /// Master seed (use different seeds for train and test).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Object ids, comma separated (default: all of models_info.json).
    #[arg(long, value_delimiter = ',')]
    objects: Option<Vec<u32>>,
    /// Split folder name.
    #[arg(long, default_value = "train_synth")]
    split: String,
    /// Folder of distractor objects (one sub-folder per object with OBJ + MTL + texture).
    #[arg(long)]
    distractors: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Probability that each object appears in an image.
    #[arg(long, default_value_t = 0.85)]
    p_object: f64,
    /// Object arrangement: `free` (objects anywhere in view in any orientation, one light) or
    /// `table` (objects resting on a textured table among clutter, seen from above, several
    /// lights, shadows).
    #[arg(long, value_enum, default_value_t = Layout::Free)]
    layout: Layout,
    /// Hide the progress bar.
    #[arg(long)]
    quiet: bool,
    /// Run the baseline x86-64 code even where the CPU has AVX2 (same bytes, slower; for
    /// comparing the two).
    #[arg(long)]
    no_avx2: bool,
}

/// `--layout` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Layout {
    Free,
    Table,
}

fn main() -> ExitCode {
    let args = Args::parse();
    sccn_synth::cpu::force_baseline(args.no_avx2);
    if let Some(t) = args.threads
        && let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
    {
        eprintln!("sccn-synth: cannot set {t} threads: {e}");
        return ExitCode::FAILURE;
    }
    let params = SceneParams {
        p_object: args.p_object.clamp(0.0, 1.0),
        layout: match args.layout {
            Layout::Free => SceneLayout::Free,
            Layout::Table => SceneLayout::Table(TableParams::default()),
        },
        ..SceneParams::default()
    };
    let config = DatasetConfig {
        models_dir: args.models,
        backgrounds_dirs: args.backgrounds,
        camera_file: args.camera,
        out_dir: args.out,
        scenes: args.scenes,
        per_scene: args.per_scene,
        first_scene: args.first_scene,
        seed: args.seed,
        objects: args.objects,
        split: args.split,
        distractors_dir: args.distractors,
        params,
    };
    let inputs = match load_inputs(&config) {
        Ok(i) => i,
        Err(e) => {
            eprintln!("sccn-synth: {e}");
            return ExitCode::FAILURE;
        }
    };
    for s in &inputs.skipped_distractors {
        eprintln!("sccn-synth: distractor folder '{s}' has no .obj, skipped");
    }
    eprintln!(
        "sccn-synth: {} objects, {} distractors, {} background photos -> {}",
        inputs.assets.objects.len(),
        inputs.assets.distractors.len(),
        inputs.assets.photos.len(),
        config.out_dir.join(&config.split).display()
    );
    let total = (config.scenes * config.per_scene) as u64;
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(total)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} images  {per_sec}  eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let result = generate(&config, &inputs, &|d| bar.set_position(d));
    bar.finish_and_clear();
    match result {
        Ok(s) => {
            println!(
                "sccn-synth: {} images, {} instances, mean visib_fract {:.3}, {:.1} s, {:.1} images/s",
                s.images,
                s.instances,
                s.mean_visib_fract,
                s.seconds,
                s.images as f64 / s.seconds.max(1e-9)
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("sccn-synth: {e}");
            ExitCode::FAILURE
        }
    }
}

//! Time per image of the two layouts and of the table layout's effects, on one thread, the
//! variants interleaved seed by seed (so a slow phase of the machine hits them alike):
//! `cargo run --release -p sccn-synth --example layout_costs [images]`.
//! Needs the LM-O models, distractors and photos under `../shared/data` (`SCCN_SHARED`).
use std::path::PathBuf;
use std::time::Instant;

use sccn_synth::dataset::{TABLE_ASSETS_SEED, load_distractors, load_objects, load_photos};
use sccn_synth::raster::Camera;
use sccn_synth::scene::{SceneAssets, SceneLayout, SceneParams, render_image};
use sccn_synth::table::{TableAssets, TableParams};

fn main() {
    let shared = std::env::var_os("SCCN_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"));
    let data = shared.join("data");
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(40);
    let Ok((_, objects)) = load_objects(&data.join("lmo/models"), None) else {
        eprintln!("LM-O models not found under {}", data.display());
        return;
    };
    let photos = load_photos(&data.join("backgrounds")).unwrap_or_default();
    let assets = SceneAssets {
        objects,
        distractors: load_distractors(&data.join("extra-objects"))
            .map(|d| d.0)
            .unwrap_or_default(),
        table: TableAssets::build(&photos, TABLE_ASSETS_SEED),
        photos,
    };
    let cam = Camera::lmo();
    let table = |tp: TableParams| SceneParams {
        layout: SceneLayout::Table(tp),
        ..SceneParams::default()
    };
    let variants: [(&str, SceneParams); 7] = [
        ("free layout", SceneParams::default()),
        ("table layout", table(TableParams::default())),
        (
            "table, no shadows",
            table(TableParams {
                p_shadow: 0.0,
                ..TableParams::default()
            }),
        ),
        (
            "table, one light",
            table(TableParams {
                lights: (1, 1),
                ..TableParams::default()
            }),
        ),
        (
            "table, no chromatic aberration",
            table(TableParams {
                p_chromatic: 0.0,
                ..TableParams::default()
            }),
        ),
        (
            "table, no marker board",
            table(TableParams {
                p_marker_board: 0.0,
                ..TableParams::default()
            }),
        ),
        (
            "table, no clutter",
            table(TableParams {
                primitives: (0, 0),
                distractors: (0, 0),
                ..TableParams::default()
            }),
        ),
    ];
    let mut secs = [0.0f64; 7];
    let mut instances = [0usize; 7];
    for seed in 0..n {
        for (k, (_, params)) in variants.iter().enumerate() {
            let t0 = Instant::now();
            if let Ok(im) = render_image(&assets, &cam, params, seed) {
                instances[k] += im.instances.len();
            }
            secs[k] += t0.elapsed().as_secs_f64();
        }
    }
    println!("{n} images per variant, one thread, render_image only (no PNG encoding):");
    println!("| variant | ms per image | instances per image |");
    println!("|---|---|---|");
    for (k, (name, _)) in variants.iter().enumerate() {
        println!(
            "| {name} | {:.1} | {:.2} |",
            1e3 * secs[k] / n as f64,
            instances[k] as f64 / n as f64
        );
    }
}

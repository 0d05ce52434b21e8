//! Golden hashes of whole rendered images and their encoded files: any change in the pixel
//! path (geometry, shading, backgrounds, camera effects, JPEG model, contour map, PNG writers)
//! shows here. `scripts/test-all.sh` also runs this test from a build with AVX2 code
//! generation, which must give the same bytes (Rust neither fuses nor reorders float
//! operations, so vectorised code computes the same IEEE results); re-bless only with a reason
//! (what changed each time: benches/LOG.md, "Golden re-blessings").
#![allow(clippy::expect_used)]

mod common;

use common::{all_effects, cube_assets, lmo_assets, render_hash};

#[test]
fn golden_renders_of_cubes_on_a_generated_photo() {
    assert_eq!(
        render_hash(&cube_assets(), &all_effects(), 6),
        0xe460_b592_c816_9a58
    );
}

#[test]
fn golden_renders_of_the_lmo_objects_with_distractors_and_photos() {
    assert_eq!(
        render_hash(&lmo_assets(), &all_effects(), 4),
        0x28ef_7641_2147_5af5
    );
}

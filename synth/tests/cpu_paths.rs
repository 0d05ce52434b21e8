//! The AVX2 and the baseline code paths (`sccn_synth::cpu`) write the same bytes: whole renders
//! and every encoded file, with every camera effect on. A process of its own, because the
//! switch is process-wide. On a CPU without AVX2 both runs take the baseline path (noted).
#![allow(clippy::expect_used)]

mod common;

use common::{all_effects, cube_assets, lmo_assets, render_hash};
use sccn_synth::cpu;

#[test]
fn avx2_and_baseline_paths_write_the_same_bytes() {
    for (name, assets, n) in [("cubes", cube_assets(), 8), ("lmo", lmo_assets(), 6)] {
        cpu::force_baseline(true);
        assert!(!cpu::avx2());
        let baseline = render_hash(&assets, &all_effects(), n);
        cpu::force_baseline(false);
        if !cpu::avx2() {
            eprintln!("note: this CPU has no AVX2; only the baseline path ran");
        }
        let auto = render_hash(&assets, &all_effects(), n);
        assert_eq!(baseline, auto, "{name}: the paths disagree");
    }
}

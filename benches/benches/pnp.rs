//! Criterion benches of the PnP core (SPEC 8): EPnP alone and RANSAC at N = 50, 200, 1000.
//!
//! Cases come from the reference case file when it is there
//! (`../shared/reference/pnp/cases/pnp_cases.bin`, or `$SCCN_PNP_CASES`): the first case with
//! σ = 1 px at each N, with 0% outliers for EPnP and 40% / 60% for RANSAC. Without the file the
//! bench says so and exits.
//!
//! `cargo bench -p sccn-benches --bench pnp -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use sccn_benches::pnp_cases::{PnpCase, read_cases};
use sccn_core::pnp::{MinimalSolver, RansacParams, solve_epnp, solve_pnp_ransac};

fn cases_path() -> PathBuf {
    if let Ok(p) = std::env::var("SCCN_PNP_CASES") {
        return PathBuf::from(p);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference/pnp/cases/pnp_cases.bin")
}

fn pick(cases: &[PnpCase], n: usize, ratio: f32) -> Option<&PnpCase> {
    cases
        .iter()
        .find(|c| c.n() == n && (c.ratio - ratio).abs() < 1e-3 && (c.sigma - 1.0).abs() < 1e-3)
}

fn bench_pnp(c: &mut Criterion) {
    // SCCN_NO_AVX2=1: the baseline (SSE2) passes on an AVX2 machine, same results
    if std::env::var_os("SCCN_NO_AVX2").is_some_and(|v| v == "1") {
        sccn_core::pnp::cpu::allow_avx2(false);
    }
    eprintln!("pnp passes: {}", sccn_core::pnp::cpu::active_passes());
    let path = cases_path();
    let file = match read_cases(&path) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("pnp bench: cannot read {}: {e}; skipped", path.display());
            return;
        }
    };
    let k = file.camera;
    let mut g = c.benchmark_group("epnp");
    for n in [50usize, 200, 1000] {
        if let Some(case) = pick(&file.cases, n, 0.0) {
            g.bench_with_input(BenchmarkId::from_parameter(n), case, |b, case| {
                b.iter(|| solve_epnp(black_box(&case.model_mm), black_box(&case.image_px), &k))
            });
        }
    }
    g.finish();
    for solver in [MinimalSolver::P3p, MinimalSolver::Epnp] {
        let name = match solver {
            MinimalSolver::P3p => "ransac_p3p",
            MinimalSolver::Epnp => "ransac_epnp",
        };
        let params = RansacParams {
            solver,
            ..RansacParams::default()
        };
        let mut g = c.benchmark_group(name);
        for (n, ratio) in [(50usize, 0.2f32), (200, 0.4), (1000, 0.6)] {
            if let Some(case) = pick(&file.cases, n, ratio) {
                let id = format!("{n}_out{ratio}");
                g.bench_with_input(BenchmarkId::from_parameter(id), case, |b, case| {
                    b.iter(|| {
                        solve_pnp_ransac(
                            black_box(&case.model_mm),
                            black_box(&case.image_px),
                            &k,
                            &params,
                            None,
                        )
                    })
                });
            }
        }
        g.finish();
    }
}

criterion_group!(benches, bench_pnp);
criterion_main!(benches);

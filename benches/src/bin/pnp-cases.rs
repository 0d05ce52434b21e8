//! Runs the core's RANSAC PnP on the reference case file and writes the results CSV of
//! `shared/reference/pnp/README.md` (method `sccn`), plus a per-cell summary on stdout.
//!
//! ```text
//! cargo run --release -p sccn-benches --bin pnp-cases -- <cases.bin> <out.csv>
//!     [--repeats 3] [--solver p3p|epnp] [--threshold 3] [--iterations 1000] [--confidence 0.99]
//!     [--lo 10] [--refine 25] [--no-refit] [--method sccn] [--n 200,1000] [--ratio 0.4,0.6]
//!     [--max-cases-per-group K]
//! ```
//! Times are per call: thread CPU time (`CLOCK_THREAD_CPUTIME_ID`) and wall time, the minimum
//! over the repeats (and the wall median). Poses are written with Rust's shortest round-trip
//! float formatting, so two runs can be compared bit for bit with `cmp` after dropping the
//! timing columns.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use sccn_benches::pnp_cases::{read_cases, thread_cpu_ns};
use sccn_core::pnp::{MinimalSolver, RansacParams, solve_pnp_ransac};

struct Args {
    cases: PathBuf,
    out: PathBuf,
    repeats: usize,
    params: RansacParams,
    method: String,
    n_filter: Vec<usize>,
    ratio_filter: Vec<f32>,
    max_per_group: usize,
    /// Print one line per case (id, sigma, iterations, inliers, CPU us) to stderr.
    trace: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut pos = Vec::new();
    let mut repeats = 3;
    let mut params = RansacParams {
        threshold_px: 3.0,
        confidence: 0.99,
        max_iterations: 1000,
        ..RansacParams::default()
    };
    let mut method = String::from("sccn");
    let mut n_filter = Vec::new();
    let mut ratio_filter = Vec::new();
    let mut max_per_group = usize::MAX;
    let mut trace = false;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut val = |name: &str| it.next().ok_or(format!("{name} needs a value"));
        match a.as_str() {
            "--repeats" => repeats = val("--repeats")?.parse().map_err(|e| format!("{e}"))?,
            "--solver" => {
                params.solver = match val("--solver")?.as_str() {
                    "p3p" => MinimalSolver::P3p,
                    "epnp" => MinimalSolver::Epnp,
                    s => return Err(format!("unknown solver {s}")),
                }
            }
            "--threshold" => {
                params.threshold_px = val("--threshold")?.parse().map_err(|e| format!("{e}"))?
            }
            "--iterations" => {
                params.max_iterations = val("--iterations")?.parse().map_err(|e| format!("{e}"))?
            }
            "--confidence" => {
                params.confidence = val("--confidence")?.parse().map_err(|e| format!("{e}"))?
            }
            "--stop-band" => {
                params.stop_band_factor = val("--stop-band")?.parse().map_err(|e| format!("{e}"))?
            }
            "--lo" => {
                params.local_optimization_iterations =
                    val("--lo")?.parse().map_err(|e| format!("{e}"))?
            }
            "--refine" => {
                params.refine_iterations = val("--refine")?.parse().map_err(|e| format!("{e}"))?
            }
            "--no-refit" => params.epnp_refit = false,
            "--min-iterations" => {
                params.min_iterations = val("--min-iterations")?
                    .parse()
                    .map_err(|e| format!("{e}"))?
            }
            "--refine-max-points" => {
                params.refine_max_points = val("--refine-max-points")?
                    .parse()
                    .map_err(|e| format!("{e}"))?
            }
            "--no-support-lo" => params.support_lo = false,
            "--min-inliers" => {
                params.min_inliers = val("--min-inliers")?.parse().map_err(|e| format!("{e}"))?
            }
            "--trace" => trace = true,
            // the baseline (SSE2) passes on an AVX2 machine: the same results, for timing
            "--no-avx2" => sccn_core::pnp::cpu::allow_avx2(false),
            "--method" => method = val("--method")?,
            "--n" => {
                for s in val("--n")?.split(',') {
                    n_filter.push(s.parse().map_err(|e| format!("{e}"))?);
                }
            }
            "--ratio" => {
                for s in val("--ratio")?.split(',') {
                    ratio_filter.push(s.parse().map_err(|e| format!("{e}"))?);
                }
            }
            "--max-cases-per-group" => {
                max_per_group = val("--max-cases-per-group")?
                    .parse()
                    .map_err(|e| format!("{e}"))?
            }
            s if s.starts_with("--") => return Err(format!("unknown option {s}")),
            _ => pos.push(PathBuf::from(a)),
        }
    }
    if pos.len() != 2 {
        return Err(
            "usage: pnp-cases <cases.bin> <out.csv> [options] (see benches/README.md)".into(),
        );
    }
    let out = pos.pop().unwrap_or_default();
    let cases = pos.pop().unwrap_or_default();
    Ok(Args {
        cases,
        out,
        repeats: repeats.max(1),
        params,
        method,
        n_filter,
        ratio_filter,
        max_per_group,
        trace,
    })
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    // Linear interpolation, as numpy's default.
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

fn run() -> Result<(), String> {
    let args = parse_args()?;
    let file = read_cases(&args.cases).map_err(|e| format!("{}: {e}", args.cases.display()))?;
    let k = file.camera;
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?,
    );
    writeln!(
        out,
        "method,case_id,ok,wall_us,cpu_us,wall_med_us,n_inliers,r00,r01,r02,r10,r11,r12,r20,r21,r22,tx,ty,tz"
    )
    .map_err(|e| e.to_string())?;
    // (n, ratio‰) -> (cpu times, successes, count)
    let mut cells: BTreeMap<(usize, u32), (Vec<f64>, usize, usize)> = BTreeMap::new();
    let mut per_group: BTreeMap<(usize, u32, u32), usize> = BTreeMap::new();
    let mut mask = Vec::new();
    for case in &file.cases {
        let n = case.n();
        if !args.n_filter.is_empty() && !args.n_filter.contains(&n) {
            continue;
        }
        if !args.ratio_filter.is_empty()
            && !args
                .ratio_filter
                .iter()
                .any(|r| (r - case.ratio).abs() < 1e-3)
        {
            continue;
        }
        let rkey = (case.ratio * 1000.0).round() as u32;
        let g = per_group
            .entry((n, (case.sigma * 1000.0).round() as u32, rkey))
            .or_insert(0);
        if *g >= args.max_per_group {
            continue;
        }
        *g += 1;
        mask.resize(n, false);
        let mut cpu_min = f64::INFINITY;
        let mut walls = Vec::with_capacity(args.repeats);
        let mut result = None;
        for _ in 0..args.repeats {
            let c0 = thread_cpu_ns();
            let w0 = Instant::now();
            let r = solve_pnp_ransac(
                &case.model_mm,
                &case.image_px,
                &k,
                &args.params,
                Some(&mut mask),
            );
            let wall = w0.elapsed().as_secs_f64() * 1e6;
            let cpu = (thread_cpu_ns().saturating_sub(c0)) as f64 / 1e3;
            cpu_min = cpu_min.min(cpu);
            walls.push(wall);
            result = Some(r);
        }
        walls.sort_by(|a, b| a.total_cmp(b));
        let wall_min = walls[0];
        let wall_med = percentile(&walls, 0.5);
        let cell = cells.entry((n, rkey)).or_insert((Vec::new(), 0, 0));
        cell.0.push(cpu_min);
        cell.2 += 1;
        match result {
            Some(Ok(est)) => {
                if args.trace {
                    eprintln!(
                        "case {} n {} ratio {} sigma {} iterations {} inliers {} cpu_us {:.1}",
                        case.case_id,
                        n,
                        case.ratio,
                        case.sigma,
                        est.iterations,
                        est.inliers,
                        cpu_min
                    );
                }
                let r = est.rotation;
                let t = est.translation_mm;
                if case.add_corners_mm(&r, &t) < 0.1 * case.diameter_mm() {
                    cell.1 += 1;
                }
                writeln!(
                    out,
                    "{},{},1,{:.3},{:.3},{:.3},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    args.method,
                    case.case_id,
                    wall_min,
                    cpu_min,
                    wall_med,
                    est.inliers,
                    r[0][0],
                    r[0][1],
                    r[0][2],
                    r[1][0],
                    r[1][1],
                    r[1][2],
                    r[2][0],
                    r[2][1],
                    r[2][2],
                    t[0] / 1000.0,
                    t[1] / 1000.0,
                    t[2] / 1000.0
                )
                .map_err(|e| e.to_string())?;
            }
            _ => {
                writeln!(
                    out,
                    "{},{},0,{:.3},{:.3},{:.3},0,,,,,,,,,,,,",
                    args.method, case.case_id, wall_min, cpu_min, wall_med
                )
                .map_err(|e| e.to_string())?;
            }
        }
    }
    out.flush().map_err(|e| e.to_string())?;
    println!("pnp passes: {}", sccn_core::pnp::cpu::active_passes());
    println!("| N | outliers | cases | median CPU us | p99 CPU us | p99/median | ADD-0.1d % |");
    println!("|---|---|---|---|---|---|---|");
    for ((n, r), (mut t, ok, count)) in cells {
        t.sort_by(|a, b| a.total_cmp(b));
        let med = percentile(&t, 0.5);
        let p99 = percentile(&t, 0.99);
        println!(
            "| {n} | {:.1} | {count} | {med:.1} | {p99:.1} | {:.2} | {:.1} |",
            r as f64 / 1000.0,
            p99 / med,
            100.0 * ok as f64 / count as f64
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pnp-cases: {e}");
            ExitCode::FAILURE
        }
    }
}

//! A control for the latency bound (max <= 1.5x the median over 1000 frames): a fixed workload
//! about the size of a frame (f32 matrix products on L2-resident data, as the nets' kernels do,
//! and a 2 MiB in-order sweep, as their weight and activation passes do) run back to back on one
//! thread, reported as `sccn bench` reports frames. The work is the same every time, so its spread
//! is the machine's own: where this control misses 1.5x, no pipeline meets the bound there.
//!
//! ```text
//! cargo run --release -p sccn-benches --example machine_tail -- [--frames 1000] [--ms 25]
//! taskset -c 0 target/release/examples/machine_tail --frames 1000   # pinned, like --pin-cpus 0
//! ```
use sccn_app::cputime::percentile;
use std::hint::black_box;
use std::time::Instant;

/// Side of the square matrices (3 x 16 KiB: well inside a core's L2).
const N: usize = 64;

/// C += A B, i-k-j order (the inner loop vectorises).
fn matmul(a: &[f32], b: &[f32], c: &mut [f32]) {
    for i in 0..N {
        for k in 0..N {
            let aik = a[i * N + k];
            let (row, brow) = (&mut c[i * N..(i + 1) * N], &b[k * N..(k + 1) * N]);
            for (cj, bj) in row.iter_mut().zip(brow) {
                *cj += aik * bj;
            }
        }
    }
}

/// One unit of work: 32 matrix products and one sweep.
fn unit(a: &[f32], b: &[f32], c: &mut [f32], sweep: &[u64]) -> u64 {
    for _ in 0..32 {
        matmul(black_box(a), black_box(b), c);
        // Keep C bounded so that no product runs into denormals or infinities.
        for v in c.iter_mut() {
            *v *= 1e-3;
        }
    }
    sccn_app::probe::sweep(black_box(sweep))
}

fn arg(args: &[String], name: &str, default: f64) -> Result<f64, String> {
    match args.iter().position(|a| a == name) {
        None => Ok(default),
        Some(i) => args
            .get(i + 1)
            .and_then(|v| v.parse().ok())
            .filter(|v: &f64| v.is_finite() && *v > 0.0)
            .ok_or_else(|| format!("{name} wants a positive number")),
    }
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let frames = arg(&args, "--frames", 1000.0)? as usize;
    let target_ms = arg(&args, "--ms", 25.0)?;
    let a: Vec<f32> = (0..N * N).map(|i| ((i * 7 % 13) as f32) * 0.01).collect();
    let b: Vec<f32> = (0..N * N).map(|i| ((i * 5 % 11) as f32) * 0.01).collect();
    let mut c = vec![0.0f32; N * N];
    let sweep: Vec<u64> = (0..(2u64 << 20) / 8).collect();
    // Size a frame: the median of 30 timed units.
    let mut unit_ms: Vec<f64> = (0..30)
        .map(|_| {
            let t = Instant::now();
            black_box(unit(&a, &b, &mut c, &sweep));
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    unit_ms.sort_by(f64::total_cmp);
    let units = ((target_ms / unit_ms[15]).round() as usize).max(1);
    // Warm-up, then the timed frames.
    for _ in 0..10 {
        for _ in 0..units {
            black_box(unit(&a, &b, &mut c, &sweep));
        }
    }
    let mut wall_cpu = Vec::with_capacity(frames);
    for _ in 0..frames {
        let c0 = sccn_app::cputime::thread_cpu_ns();
        let t = Instant::now();
        for _ in 0..units {
            black_box(unit(&a, &b, &mut c, &sweep));
        }
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let cpu = match (c0, sccn_app::cputime::thread_cpu_ns()) {
            (Some(x), Some(y)) => y.saturating_sub(x) as f64 / 1e6,
            _ => ms,
        };
        wall_cpu.push((ms, cpu));
    }
    let mut total: Vec<f64> = wall_cpu.iter().map(|f| f.0).collect();
    total.sort_by(f64::total_cmp);
    let p50 = percentile(&total, 0.5);
    let max = total[total.len() - 1];
    println!(
        "{frames} frames of {units} units ({:.3} ms each): p50 {p50:.3} ms, p99 {:.3} ms, max \
         {max:.3} ms, max / p50 {:.2}",
        unit_ms[15],
        percentile(&total, 0.99),
        max / p50
    );
    let on = sccn_app::cputime::on_cpu_frames(&wall_cpu, 1.0);
    let kept = &on.kept_ms;
    if let Some(&kmax) = kept.last() {
        println!(
            "frames off the CPU for >= 1 ms: {} (longest {:.3} ms); the other {}: max / p50 {:.2}",
            on.preempted,
            on.max_off_cpu_ms,
            kept.len(),
            kmax / percentile(kept, 0.5)
        );
    }
    Ok(())
}

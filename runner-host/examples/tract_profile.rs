//! Where tract spends its time on a net, per op: loads an ONNX file the way `TractBackend`
//! does (input fixed, `into_optimized`, one runnable plan), runs it, and times every node of
//! the optimised plan through tract's `run_plan_with_eval` hook. Prints a table by op kind and
//! the slowest nodes. The ONNX Runtime side of the comparison is `benches/ort_profile.py`.
//!
//! ```text
//! cargo run --release -p sccn-host --example tract_profile -- models/lmo/cc.onnx 1x13x128x128 [runs] [sccn|tract] [sccn|tract] [sccn|tract] [sccn|tract]
//! ```
//!
//! The last four arguments pick the depthwise, the 1x1 convolution, the int8 QuantizeLinear
//! and the small dense (stem) convolution code (default sccn for all); `--depthwise` of the
//! runner sets the first and the last together, `--pointwise` and `--quantize` the others.

use std::collections::BTreeMap;
use std::time::Instant;

use tract_onnx::prelude::*;

fn parse_shape(s: &str) -> Result<Vec<usize>, String> {
    s.split('x')
        .map(|d| d.parse::<usize>().map_err(|e| format!("shape {s:?}: {e}")))
        .collect()
}

/// Short kind of a node's op: the op name without tract's parameter suffixes.
fn kind(node: &TypedNode) -> String {
    let name = node.op().name().to_string();
    name.split(['(', '<', ' '])
        .next()
        .unwrap_or("?")
        .to_string()
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        return Err(
            "usage: tract_profile <net.onnx> <NxCxHxW> [runs] [sccn|tract] [sccn|tract] [sccn|tract]".into(),
        );
    }
    let shape = parse_shape(&args[1])?;
    let runs: usize = args
        .get(2)
        .map(|s| s.parse().map_err(|e| format!("runs: {e}")))
        .transpose()?
        .unwrap_or(20);
    let e = |e: TractError| format!("{e:#}");
    // as the runner does (TractProvider::new); SCCN_MALLOC_DEFAULTS=1 leaves glibc's defaults
    sccn_host::keep_freed_memory();
    let mut model = tract_onnx::onnx().model_for_path(&args[0]).map_err(e)?;
    model
        .set_input_fact(0, InferenceFact::dt_shape(f32::datum_type(), &*shape))
        .map_err(e)?;
    let mut typed = model.into_typed().map_err(e)?;
    let pointwise = match args.get(4).map(String::as_str) {
        None | Some("sccn") => {
            sccn_kernels::pointwise::replace_pointwise_convs(&mut typed).map_err(e)?
        }
        Some("tract") => 0,
        Some(o) => return Err(format!("pointwise: {o:?} is not sccn or tract")),
    };
    let mut typed = typed.into_decluttered().map_err(e)?;
    let replaced = match args.get(3).map(String::as_str) {
        None | Some("sccn") => {
            sccn_kernels::depthwise::replace_depthwise_convs(&mut typed).map_err(e)?
        }
        Some("tract") => 0,
        Some(o) => return Err(format!("depthwise: {o:?} is not sccn or tract")),
    };
    let dense = match args.get(6).map(String::as_str) {
        None | Some("sccn") => sccn_kernels::dense::replace_dense_convs(&mut typed).map_err(e)?,
        Some("tract") => 0,
        Some(o) => return Err(format!("dense: {o:?} is not sccn or tract")),
    };
    let mut typed = typed.into_optimized().map_err(e)?;
    let quantize = match args.get(5).map(String::as_str) {
        None | Some("sccn") => {
            sccn_kernels::quantize::replace_quantize_ops(&mut typed).map_err(e)?
        }
        Some("tract") => 0,
        Some(o) => return Err(format!("quantize: {o:?} is not sccn or tract")),
    };
    let plan = typed.into_runnable().map_err(e)?;
    let mut state = plan.spawn().map_err(e)?;
    let n: usize = shape.iter().product();
    let input: Vec<f32> = (0..n)
        .map(|i| ((i * 7919) % 255) as f32 / 127.5 - 1.0)
        .collect();
    let tensor = Tensor::from_shape(&shape, &input).map_err(e)?;
    // Warm-up (allocations, caches).
    for _ in 0..3 {
        state.run(tvec!(tensor.clone().into())).map_err(e)?;
    }
    let mut per_node: BTreeMap<usize, (String, String, f64)> = BTreeMap::new();
    let mut whole = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t0 = Instant::now();
        state
            .run_plan_with_eval(
                tvec!(tensor.clone().into()),
                |session, op_state, node, inputs| {
                    let t = Instant::now();
                    let r = tract_onnx::tract_core::plan::eval(session, op_state, node, inputs);
                    let dt = t.elapsed().as_secs_f64() * 1e3;
                    let entry = per_node.entry(node.id).or_insert_with(|| {
                        let info = node.op().info().unwrap_or_default().join(", ");
                        let name = if info.is_empty() {
                            node.name.clone()
                        } else {
                            format!("{} ({info})", node.name)
                        };
                        (kind(node), name, 0.0)
                    });
                    entry.2 += dt;
                    r
                },
            )
            .map_err(e)?;
        whole.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    whole.sort_by(|a, b| a.total_cmp(b));
    let median = whole[whole.len() / 2];
    let total: f64 = per_node.values().map(|v| v.2).sum::<f64>() / runs as f64;
    let mut by_kind: BTreeMap<String, (usize, f64)> = BTreeMap::new();
    for (k, _, t) in per_node.values() {
        let s = by_kind.entry(k.clone()).or_insert((0, 0.0));
        s.0 += 1;
        s.1 += t / runs as f64;
    }
    let mut kinds: Vec<_> = by_kind.into_iter().collect();
    kinds.sort_by(|a, b| b.1.1.total_cmp(&a.1.1));
    println!(
        "{}: input {:?}, {} runs, {replaced} depthwise, {dense} dense and {pointwise} 1x1 convs and {quantize} QuantizeLinear on sccn's ops, whole-net median {median:.2} ms (sum of nodes {total:.2} ms)",
        args[0], shape, runs
    );
    println!("\n| op (tract, optimised plan) | nodes | ms per run | share |\n|---|---|---|---|");
    for (k, (count, ms)) in &kinds {
        println!(
            "| {k} | {count} | {ms:.3} | {:.1}% |",
            100.0 * ms / total.max(1e-12)
        );
    }
    let mut nodes: Vec<_> = per_node.values().collect();
    nodes.sort_by(|a, b| b.2.total_cmp(&a.2));
    println!("\n| slowest nodes | op | ms per run |\n|---|---|---|");
    // SCCN_PROFILE_NODES=N lists N nodes (default 12)
    let shown = std::env::var("SCCN_PROFILE_NODES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(12);
    for (k, name, t) in nodes.iter().take(shown) {
        println!("| {name} | {k} | {:.3} |", t / runs as f64);
    }
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("tract_profile: {e}");
        std::process::exit(1);
    }
}

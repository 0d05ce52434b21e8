//! Runs one ONNX net through `TractBackend` as the runner loads it (sccn's depthwise, dense, 1x1
//! and QuantizeLinear ops by default, or tract's own) on an input read from a raw little-endian
//! f32 file, and writes the output the same way: for comparing tract with ONNX Runtime on the
//! same input (`training/sccn_train/tract_check.py` does that for a package's four nets).
//!
//! ```text
//! cargo run --release -p sccn-host --example net_io -- NET.onnx 1x13x64x64 1x6x64x64 IN.f32 OUT.f32 [sccn|tract]
//! ```

use std::path::Path;

use sccn_core::network::{Network, TensorShape};
use sccn_host::{DepthwiseImpl, OpChoice, PointwiseImpl, QuantizeImpl, TractBackend};

fn parse_shape(s: &str) -> Result<TensorShape, String> {
    let d = s
        .split('x')
        .map(|d| d.parse::<usize>().map_err(|e| format!("shape {s:?}: {e}")))
        .collect::<Result<Vec<_>, _>>()?;
    match d[..] {
        [n, c, h, w] => Ok(TensorShape::nchw(n, c, h, w)),
        _ => Err(format!("shape {s:?}: want NxCxHxW")),
    }
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 5 {
        return Err(
            "usage: net_io NET.onnx NxCxHxW(in) NxCxHxW(out) IN.f32 OUT.f32 [sccn|tract]".into(),
        );
    }
    let input_shape = parse_shape(&args[1])?;
    let output_shape = parse_shape(&args[2])?;
    let ops = match args.get(5).map(String::as_str) {
        None | Some("sccn") => OpChoice {
            depthwise: DepthwiseImpl::Sccn,
            pointwise: PointwiseImpl::Sccn,
            quantize: QuantizeImpl::Sccn,
        },
        Some("tract") => OpChoice::default(),
        Some(o) => return Err(format!("ops: {o:?} is not sccn or tract")),
    };
    let bytes = std::fs::read(&args[3]).map_err(|e| format!("{}: {e}", args[3]))?;
    if bytes.len() % 4 != 0 {
        return Err(format!(
            "{}: {} bytes is not a whole number of f32",
            args[3],
            bytes.len()
        ));
    }
    let input: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    sccn_host::keep_freed_memory();
    let mut net = TractBackend::load_with(Path::new(&args[0]), input_shape, output_shape, 1, ops)
        .map_err(|e| e.to_string())?;
    let n_out = output_shape.len().ok_or("output shape overflows")?;
    let mut output = vec![0.0f32; n_out];
    net.run(&input, &mut output).map_err(|e| e.to_string())?;
    let out: Vec<u8> = output.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&args[4], out).map_err(|e| format!("{}: {e}", args[4]))?;
    println!(
        "{}: {} depthwise, {} dense, {} 1x1 convs and {} QuantizeLinear on sccn's ops",
        args[0],
        net.sccn_depthwise_ops(),
        net.sccn_dense_ops(),
        net.sccn_pointwise_ops(),
        net.sccn_quantize_ops()
    );
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

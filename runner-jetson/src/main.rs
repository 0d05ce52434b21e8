//! `sccn-jetson`: the sccn command-line tool on ONNX Runtime (TensorRT, CUDA, CPU).
//!
//! The subcommands are the host tool's (estimate, eval, stages, contours, bench, stream, from
//! `sccn-app`); only the backend flags are Jetson-specific.

use std::process::ExitCode;

use clap::Parser;
use sccn_jetson::cli::{OrtArgs, OrtProvider};

const JETSON_EXAMPLES: &str = "\
Jetson examples:
  # TensorRT fp16 with the engine cached in ~/.cache/sccn/tensorrt; fail if TensorRT is missing
  sccn-jetson --ort-lib /usr/local/lib/libonnxruntime.so --require-provider tensorrt \\
       estimate --model models/lmo --image frame.png --json -
  # int8 (the package's QDQ nets) on DLA core 0
  sccn-jetson --precision int8 --dla-core 0 bench --model models/lmo --image frame.png
  # Stream on TensorRT: every image of a directory, then the new ones as they arrive
  sccn-jetson --require-provider tensorrt stream --model models/lmo --dir /run/frames --follow";

#[derive(clap::Parser)]
#[command(
    name = "sccn-jetson",
    version,
    about = "6D object poses from one RGB image (SCCN) on ONNX Runtime: TensorRT, CUDA or CPU.",
    after_help = format!("{}\n\n{JETSON_EXAMPLES}", sccn_app::cli::EXAMPLES.replace("  sccn ", "  sccn-jetson "))
)]
struct Cli {
    #[command(flatten)]
    backend: OrtArgs,
    #[command(subcommand)]
    command: sccn_app::cli::Command,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    sccn_app::cli::report((|| {
        let provider = OrtProvider::new(&cli.backend)?;
        sccn_app::cli::run(&provider, &cli.command)
    })())
}

//! `sccn-jetson`: the sccn command-line tool on ONNX Runtime (TensorRT, CUDA, CPU).
//!
//! The subcommands are the host tool's (estimate, eval, stages, contours, bench, from
//! `sccn-app`) plus `stream`; only the backend flags are Jetson-specific.

use std::process::ExitCode;

use clap::Parser;
use sccn_jetson::cli::{OrtArgs, OrtProvider};
use sccn_jetson::stream::{self, StreamArgs};

const JETSON_EXAMPLES: &str = "\
Jetson examples:
  # TensorRT fp16 with the engine cached in ~/.cache/sccn/tensorrt; fail if TensorRT is missing
  sccn-jetson --ort-lib /usr/local/lib/libonnxruntime.so --require-provider tensorrt \\
       estimate --model models/lmo --image frame.png --json -
  # int8 (the package's QDQ nets) on DLA core 0
  sccn-jetson --precision int8 --dla-core 0 bench --model models/lmo --image frame.png
  # Stream: one JSON line per image path read from stdin
  ls frames/*.png | sccn-jetson stream --model models/lmo --stdin
  # Stream: every image of a directory, then the new ones as they arrive
  sccn-jetson stream --model models/lmo --dir /run/frames --follow";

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
    command: JetsonCommand,
}

#[derive(clap::Subcommand)]
enum JetsonCommand {
    #[command(flatten)]
    Shared(sccn_app::cli::Command),
    /// Frames from a directory or stdin, one JSON line per frame on stdout (warm-up first).
    Stream(StreamArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    sccn_app::cli::report((|| {
        let provider = OrtProvider::new(&cli.backend)?;
        match &cli.command {
            JetsonCommand::Shared(command) => sccn_app::cli::run(&provider, command),
            JetsonCommand::Stream(args) => {
                let stdout = std::io::stdout();
                let frames = stream::run(&provider, args, &mut stdout.lock())?;
                eprintln!("sccn-jetson stream: {frames} frames");
                Ok(())
            }
        }
    })())
}

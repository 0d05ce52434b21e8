//! `sccn`: the host command-line tool (tract backend over the shared sccn-app CLI).

use std::process::ExitCode;

use clap::Parser;
use sccn_host::{TractOptions, TractProvider};

/// sccn: 6D object pose estimation from one RGB image (Sparse Color-Code Net), on the CPU with
/// tract.
#[derive(Parser, Debug)]
#[command(name = "sccn", version, after_help = sccn_app::cli::EXAMPLES)]
struct Cli {
    #[command(flatten)]
    backend: TractOptions,
    #[command(subcommand)]
    command: sccn_app::cli::Command,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let provider = TractProvider::new(&cli.backend);
    sccn_app::cli::report(sccn_app::cli::run(&provider, &cli.command))
}

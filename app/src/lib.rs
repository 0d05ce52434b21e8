//! `sccn-app`: the std half shared by the sccn runners.
//!
//! Model packages ([`package`]), cameras ([`camera`]), image files ([`imageio`]), BOP datasets
//! and results ([`bop`]; written frame by frame with a journal, so a killed `eval` resumes), the
//! stated input limits of every reader ([`limits`]), PLY meshes ([`mesh`], the workspace's one
//! PLY reader, also used by `sccn-synth`), pictures ([`draw`]), the nearest-point index of the ADD-S metric ([`nearest`]), thread CPU time and machine probes for the bench ([`cputime`], [`probe`]), the backend seam ([`backend`]) and, generic over it, the
//! one-frame session ([`session`]) with its helper threads for the detections of a frame
//! ([`instances`]), the placement of the threads that run frames ([`realtime`]), stream mode
//! ([`stream`], [`dirwatch`]) and the shared CLI subcommands ([`cli`]).
#![deny(missing_docs)]

/// `println!` that ignores write errors (a closed pipe, e.g. `sccn ... | head`, must not panic).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

pub mod backend;
pub mod bop;
pub mod camera;
pub mod cli;
pub mod codeerrors;
pub mod commands;
pub mod cputime;
pub mod diagnose;
pub mod dirwatch;
pub mod draw;
pub mod gtcrops;
pub mod imageio;
pub mod instances;
pub mod limits;
pub mod mesh;
pub mod metrics;
pub mod nearest;
pub mod package;
pub mod posebench;
pub mod probe;
pub mod realtime;
pub mod session;
pub mod stream;
pub mod surface;

//! `sccn-app`: the std half shared by the sccn runners.
//!
//! The file readers (model packages, cameras, images, BOP datasets and results, PLY meshes, the
//! input limits) live in `sccn-readers` and are re-exported here under their old paths
//! ([`package`], [`camera`], [`imageio`], [`bop`], [`mesh`], [`limits`]). This crate adds
//! pictures ([`draw`]), the nearest-point index of the ADD-S metric ([`nearest`]), thread CPU time and machine probes for the bench ([`cputime`], [`probe`]), the backend seam ([`backend`]) and, generic over it, the
//! one-frame session ([`session`]) with its helper threads for the detections of a frame
//! ([`instances`]), the placement of the threads that run frames ([`realtime`]), stream mode
//! ([`stream`], [`dirwatch`]), the bodies of the shared subcommands ([`commands`], [`diagnose`],
//! [`posebench`], with [`outputs`] for their files) and their dispatch ([`cli`], which nothing
//! else in the crate uses).
#![deny(missing_docs)]

/// `println!` that ignores write errors (a closed pipe, e.g. `sccn ... | head`, must not panic).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

pub mod backend;
pub use sccn_readers::{bop, camera, imageio, limits, mesh, package};
pub mod cli;
pub mod codeerrors;
pub mod commands;
#[cfg(feature = "bench")]
pub mod cputime;
pub mod diagnose;
pub mod dirwatch;
pub mod draw;
pub mod gtcrops;
pub mod instances;
pub mod metrics;
pub mod nearest;
pub mod outputs;
pub mod posebench;
#[cfg(feature = "bench")]
pub mod probe;
pub mod realtime;
pub mod session;
pub mod stream;
pub mod surface;

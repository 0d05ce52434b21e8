//! `sccn-readers`: the file readers that the runners, the CLI crate and the renderer share,
//! without the CLI.
//!
//! Model packages ([`package`]), cameras ([`camera`]), image files ([`imageio`]), BOP datasets
//! and results ([`bop`]; written frame by frame with a journal, so a killed `eval` resumes), PLY
//! meshes ([`mesh`], the workspace's one PLY reader) and the stated input limits of every reader
//! ([`limits`]). The JSON readers share one error type, [`FileError`].
#![deny(missing_docs)]

pub mod bop;
pub mod camera;
pub mod error;
pub mod imageio;
pub mod limits;
pub mod mesh;
pub mod package;

pub use error::FileError;

//! Training samples for the sccn nets, built in Rust with the core's own stages.
//!
//! What `sccn_train/data.py` builds per sample in Python (segmentation frames and colour-code
//! crops with every input channel, target and augmentation), built here from a rendered BOP
//! split decoded into memory, with the core's contour map, crop and colour-code encoder, so
//! that training sees exactly what the runtime computes; batches come from worker threads,
//! deterministic per seed. The Python extension (`training/sampler/py`, module
//! `sccn_sampler`) hands them to PyTorch as numpy arrays.
//!
//! - [`dataset`]: the split's index, colour-code settings and decoded frames;
//! - [`augment`]: homographies, photometric group, occluders, noisy probability planes;
//! - [`samples`]: one segmentation frame / colour-code crop;
//! - [`pipeline`]: batches, worker threads, frames in memory.

pub mod augment;
pub mod dataset;
pub mod pipeline;
pub mod samples;
#[cfg(test)]
mod testdata;

use std::path::PathBuf;

/// Why samples could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SamplerError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// A file holds something unusable.
    #[error("{path}: {what}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// A BOP json file could not be read.
    #[error(transparent)]
    Bop(#[from] sccn_app::bop::BopError),
    /// An RGB frame could not be decoded.
    #[error(transparent)]
    Image(#[from] sccn_app::imageio::ImageIoError),
    /// A core image view could not be made.
    #[error("image view: {0}")]
    View(#[from] sccn_core::image::ImageError),
    /// The core's contour stage refused its input.
    #[error("contour: {0}")]
    Contour(#[from] sccn_core::contour::ContourError),
    /// The core's crop refused its input.
    #[error("crop: {0}")]
    Crop(#[from] sccn_core::crop::CropError),
    /// A sample or batch could not be built (settings, indices).
    #[error("{0}")]
    Sample(String),
}

//! Cross-crate and golden tests of sccn, and the reference inputs they share with the benches.
#![deny(missing_docs)]

pub mod reference_images;

//! Cross-crate and golden tests of sccn, and the reference inputs they share with the benches
//! (and the counting allocator of the zero-allocation tests).
#![deny(missing_docs)]

pub mod counting_alloc;
pub mod reference_images;

//! Software renderer writing BOP datasets with colour-code ground truth for sccn training.
//!
//! - [`mesh`]: PLY (ASCII / binary, vertex colours) and OBJ + MTL (UV textures) loading.
//! - [`raster`]: projection with the BOP K, z-buffer, exact fixed-point coverage, silhouettes.
//! - [`scene`]: one image: pose sampling, backgrounds, shading, occluders, camera effects, GT.
//! - [`bop`]: BOP json files byte-compatible with the BOP toolkit's writer.
//! - [`dataset`]: inputs and the on-disk dataset (INTERFACES.md), parallel over images.
//! - [`objects`]: `sccn_objects.json` (colour-code settings per object).
//!
//! Deterministic: every image has its own seed (master seed, split, scene, image), all random
//! numbers come from [`rng::Rng`], and images are rendered independently, so the files are the
//! same bytes whatever the number of threads.

pub mod bop;
pub mod dataset;
pub mod mesh;
pub mod objects;
pub mod raster;
pub mod rng;
pub mod scene;

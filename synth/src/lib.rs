//! Software renderer writing BOP datasets with colour-code ground truth for sccn training.
//!
//! - [`mesh`]: PLY (via `sccn_readers::mesh`, the workspace's PLY reader) and OBJ + MTL (UV textures).
//! - [`boximage`]: full-size masks and coord images stored over the object's box only.
//! - [`cpu`]: AVX2 or baseline code for the vector-friendly stages, chosen at run time.
//! - [`raster`]: projection with the BOP K, z-buffer, exact fixed-point coverage, silhouettes.
//! - [`resize`]: tent-filter down-scaling of background photos on load.
//! - [`scene`]: one image: pose sampling, backgrounds, shading, occluders, camera effects, GT.
//! - [`table`]: the table layout: resting poses, camera above the table, clutter, lights, shadows.
//! - [`jpeg`]: the JPEG artefact model of the camera effects (pure integer / f32 arithmetic).
//! - [`sparse_png`]: PNG writer for images that are zero outside a box (masks, coord images).
//! - [`bop`]: BOP json files byte-compatible with the BOP toolkit's writer.
//! - [`dataset`]: inputs and the on-disk dataset (INTERFACES.md), parallel over images.
//! - [`objects`]: `sccn_objects.json` (colour-code settings per object).
//!
//! Deterministic: every image has its own seed (master seed, split, scene, image), all random
//! numbers come from [`rng::Rng`], and images are rendered independently, so the files are the
//! same bytes whatever the number of threads.

pub mod bop;
pub mod boximage;
pub mod cpu;
pub mod dataset;
pub mod jpeg;
pub mod mesh;
pub mod objects;
pub mod raster;
pub mod resize;
pub mod rng;
pub mod scene;
pub mod sparse_png;
pub mod table;

//! `sccn-core`: the platform-free half of Sparse Color-Code Net 6D pose estimation.
//!
//! `#![no_std]`, no `alloc`: every buffer is borrowed from the caller or has a capacity fixed at
//! compile time (const generics, `heapless`). All maths is pure Rust (integer arithmetic, `libm`
//! for f64), so the same input gives the same bits on every machine.
//!
//! The modules follow the pipeline of `SPEC.md`, in order:
//! [`image`] (borrowed views) → [`contour`] (SPEC 1) → [`seg`] (SPEC 2) → [`mask`] (SPEC 3) → [`crop`] (SPEC 4) →
//! [`colorcode`] (SPEC 6) → [`sampling`] (SPEC 7) → [`pnp`] (SPEC 8) → [`metrics`] (SPEC 9);
//! [`posestage`] runs SPEC 6-8 on one detection's crop; [`estimator`] runs a whole frame.
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]

pub mod colorcode;
pub mod contour;
pub mod crop;
pub mod estimator;
pub mod image;
pub mod mask;
pub mod metrics;
pub mod network;
pub mod pnp;
pub mod posestage;
pub mod sampling;
pub mod seg;

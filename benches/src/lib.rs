//! Criterion benches and bench binaries of sccn.

pub mod pnp_cases;

//! Criterion benches and bench binaries of sccn.

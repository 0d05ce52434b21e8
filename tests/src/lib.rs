//! Cross-crate and golden tests of sccn.

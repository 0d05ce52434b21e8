//! The backend seam of the runners: a [`BackendProvider`] turns a package's net description into
//! a ready [`Network`]; the CLI and [`crate::session::Session`] are generic over it.

use std::path::Path;

use sccn_core::network::{Network, TensorShape};

/// Which net of the package is being loaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NetRole {
    /// The segmentation net (SPEC 2).
    Segmentation,
    /// The colour-code net (SPEC 5).
    ColorCode,
}

impl std::fmt::Display for NetRole {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Segmentation => "segmentation",
            Self::ColorCode => "colour-code",
        })
    }
}

/// Everything a backend needs to load one net of a model package.
#[derive(Debug, Clone, Copy)]
pub struct NetRequest<'a> {
    /// Which net.
    pub role: NetRole,
    /// fp32 ONNX file, resolved against the package directory and checked to exist.
    pub onnx: &'a Path,
    /// int8 QDQ ONNX file, when the package has one.
    pub onnx_int8: Option<&'a Path>,
    /// Input shape the manifest declares; the backend checks the file against it.
    pub input: TensorShape,
    /// Output shape the manifest declares.
    pub output: TensorShape,
}

/// A backend: loads nets (optimised once, at load) that run frames later.
pub trait BackendProvider {
    /// The loaded net; its run error is a std error so the CLI can report it.
    type Net: Network<Error: std::error::Error + Send + Sync + 'static>;
    /// Load error (names the file and, for shape errors, both shapes).
    type LoadError: std::error::Error + Send + Sync + 'static;

    /// Loads one net; the provider chooses the fp32 or int8 file from its own flags.
    fn load(&self, request: &NetRequest<'_>) -> Result<Self::Net, Self::LoadError>;

    /// One line for logs and JSON, e.g. `tract 0.23.10 fp32, 1 thread`.
    fn describe(&self) -> String;

    /// What actually runs a loaded net (e.g. an execution provider after fallback).
    fn describe_net(&self, _net: &Self::Net) -> String {
        self.describe()
    }
}

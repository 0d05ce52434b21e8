//! The Jetson backend flags and [`OrtProvider`], the shared CLI's
//! [`BackendProvider`](sccn_app::backend::BackendProvider) on ONNX Runtime.

use std::path::{Path, PathBuf};

use sccn_app::backend::{BackendProvider, NetRequest, NetRole};
use sccn_core::network::{Network, TensorShape};

use crate::backend::{
    EngineCache, OrtBackend, OrtBackendError, OrtParams, OrtRuntime, TensorRtParams,
    default_engine_cache_dir,
};
use crate::provider::ExecutionProviderKind;

/// Which net file and which TensorRT precision to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Precision {
    /// The fp32 ONNX file; TensorRT may pick fp16 kernels (the default on a Jetson).
    Fp16,
    /// The fp32 ONNX file, fp32 everywhere.
    Fp32,
    /// The int8 QDQ ONNX file (manifest `onnx_int8`); TensorRT int8 from its Q/DQ scales, fp16
    /// for the layers outside Q/DQ pairs.
    Int8,
}

impl Precision {
    /// `fp16`, `fp32` or `int8`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Fp16 => "fp16",
            Self::Fp32 => "fp32",
            Self::Int8 => "int8",
        }
    }
}

/// The backend flags of `sccn-jetson` (global: they may stand before or after the subcommand).
#[derive(clap::Args, Debug, Clone)]
pub struct OrtArgs {
    /// ONNX Runtime library (libonnxruntime.so.1.x; the GPU build on a Jetson). Default: the
    /// ORT_DYLIB_PATH environment variable, else the system loader's libonnxruntime.so.
    #[arg(long, value_name = "PATH", global = true)]
    pub ort_lib: Option<PathBuf>,
    /// Execution providers to try, in order, comma-separated.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "tensorrt,cuda,cpu",
        global = true
    )]
    pub providers: Vec<ExecutionProviderKind>,
    /// Fail, naming the provider, when this provider cannot register or runs no node, instead
    /// of falling back (without it the fallback is reported in the output).
    #[arg(long, value_name = "PROVIDER", global = true)]
    pub require_provider: Option<ExecutionProviderKind>,
    /// Net precision: fp16 (fp32 file, TensorRT fp16), fp32, int8 (the QDQ file).
    #[arg(long, value_enum, default_value_t = Precision::Fp16, global = true)]
    pub precision: Precision,
    /// TensorRT engine and timing cache directory (default: $SCCN_TRT_CACHE, else
    /// ~/.cache/sccn/tensorrt).
    #[arg(long, value_name = "DIR", global = true)]
    pub trt_cache: Option<PathBuf>,
    /// Build the TensorRT engine at every start instead of caching it.
    #[arg(long, global = true)]
    pub no_trt_cache: bool,
    /// TensorRT builder workspace limit, MiB.
    #[arg(long, value_name = "MIB", global = true)]
    pub trt_workspace_mib: Option<usize>,
    /// Run the TensorRT engine on this DLA core (Jetson AGX/NX: 0 or 1).
    #[arg(long, value_name = "N", global = true)]
    pub dla_core: Option<u32>,
    /// TensorRT builder optimisation level, 0..=5.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(0..=5), global = true)]
    pub trt_opt_level: Option<u8>,
    /// GPU device index for TensorRT and CUDA.
    #[arg(long, value_name = "N", default_value_t = 0, global = true)]
    pub device: i32,
    /// CPU threads of ONNX Runtime (default: one per core).
    #[arg(long, value_name = "N", global = true)]
    pub threads: Option<usize>,
    /// Warm-up runs of each net at load (TensorRT builds or loads its engine on the first).
    #[arg(long, value_name = "N", default_value_t = 1, global = true)]
    pub net_warm_up: usize,
    /// Do not print the provider report of each net to stderr at load.
    #[arg(long, global = true)]
    pub quiet_providers: bool,
}

impl OrtArgs {
    /// The backend parameters these flags give.
    pub fn params(&self) -> OrtParams {
        let cache = if self.no_trt_cache {
            EngineCache::Off
        } else {
            match &self.trt_cache {
                Some(dir) => EngineCache::Dir(dir.clone()),
                None => EngineCache::Dir(default_engine_cache_dir()),
            }
        };
        OrtParams {
            providers: self.providers.clone(),
            require: self.require_provider,
            device_id: self.device,
            intra_threads: self.threads,
            tensorrt: TensorRtParams {
                fp16: self.precision != Precision::Fp32,
                int8: self.precision == Precision::Int8,
                cache,
                max_workspace_bytes: self.trt_workspace_mib.map(|m| m.saturating_mul(1 << 20)),
                dla_core: self.dla_core,
                builder_optimization_level: self.trt_opt_level,
            },
            warm_up_runs: self.net_warm_up,
            profile_placement: true,
        }
    }
}

/// An error of [`OrtProvider::load`].
#[derive(Debug, thiserror::Error)]
pub enum OrtLoadError {
    /// The backend failed (library, provider, model).
    #[error(transparent)]
    Backend(#[from] OrtBackendError),
    /// `--precision int8` but the package has no int8 file for this net.
    #[error("--precision int8: the package has no int8 (onnx_int8) file for the {role} net")]
    NoInt8File {
        /// The net.
        role: NetRole,
    },
    /// The file's tensor shape is not the manifest's.
    #[error("`{}`: {which} shape is {file} in the file but {manifest} in the manifest", path.display())]
    ShapeMismatch {
        /// The model file.
        path: PathBuf,
        /// `input` or `output`.
        which: &'static str,
        /// Shape in the file.
        file: TensorShape,
        /// Shape in the manifest.
        manifest: TensorShape,
    },
}

/// The shared CLI's backend on ONNX Runtime.
#[derive(Debug)]
pub struct OrtProvider {
    runtime: OrtRuntime,
    params: OrtParams,
    precision: Precision,
    verbose: bool,
}

impl OrtProvider {
    /// Loads ONNX Runtime as the flags say.
    pub fn new(args: &OrtArgs) -> Result<Self, OrtBackendError> {
        let runtime = OrtRuntime::load(args.ort_lib.as_deref())?;
        Ok(Self {
            runtime,
            params: args.params(),
            precision: args.precision,
            verbose: !args.quiet_providers,
        })
    }

    /// A provider on an already loaded runtime, with explicit parameters.
    pub fn with_params(runtime: OrtRuntime, params: OrtParams, precision: Precision) -> Self {
        Self {
            runtime,
            params,
            precision,
            verbose: false,
        }
    }

    /// The runtime.
    pub fn runtime(&self) -> &OrtRuntime {
        &self.runtime
    }

    /// The backend parameters.
    pub fn params(&self) -> &OrtParams {
        &self.params
    }

    /// The precision the active provider really uses: TensorRT honours fp16/int8; CUDA and CPU
    /// run the file as it is (fp32, or int8 QDQ).
    pub fn effective_precision(&self, active: ExecutionProviderKind) -> &'static str {
        match (active, self.precision) {
            (ExecutionProviderKind::TensorRt, p) => p.name(),
            (_, Precision::Int8) => "int8 (QDQ)",
            (_, _) => "fp32",
        }
    }
}

fn check_shape(
    path: &Path,
    which: &'static str,
    file: TensorShape,
    manifest: TensorShape,
) -> Result<(), OrtLoadError> {
    if file == manifest {
        Ok(())
    } else {
        Err(OrtLoadError::ShapeMismatch {
            path: path.to_path_buf(),
            which,
            file,
            manifest,
        })
    }
}

impl BackendProvider for OrtProvider {
    type Net = OrtBackend;
    type LoadError = OrtLoadError;

    fn load(&self, request: &NetRequest<'_>) -> Result<OrtBackend, OrtLoadError> {
        let path = match self.precision {
            Precision::Int8 => request
                .onnx_int8
                .ok_or(OrtLoadError::NoInt8File { role: request.role })?,
            Precision::Fp16 | Precision::Fp32 => request.onnx,
        };
        let net = OrtBackend::load(&self.runtime, path, &self.params)?;
        check_shape(path, "input", net.input_shape(), request.input)?;
        check_shape(path, "output", net.output_shape(), request.output)?;
        if self.verbose {
            let warm: Vec<String> = net
                .warm_up_times()
                .iter()
                .map(|d| format!("{:.1}", d.as_secs_f64() * 1e3))
                .collect();
            eprintln!(
                "sccn-jetson: {} net {}: {}; warm-up ms [{}]",
                request.role,
                path.display(),
                net.provider_report().summary(),
                warm.join(", ")
            );
        }
        Ok(net)
    }

    fn describe(&self) -> String {
        let order: Vec<&str> = self.params.providers.iter().map(|p| p.name()).collect();
        let library = self
            .runtime
            .library()
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        format!(
            "onnxruntime {library}, providers {}, {}",
            order.join(">"),
            self.precision.name()
        )
    }

    fn describe_net(&self, net: &OrtBackend) -> String {
        let report = net.provider_report();
        let active = report.active();
        let mut line = format!("onnxruntime {active} {}", self.effective_precision(active));
        if report.fell_back() {
            let missing: Vec<&str> = report
                .unavailable
                .iter()
                .map(|f| f.provider.name())
                .collect();
            line.push_str(&format!(" (fallback; unavailable: {})", missing.join(", ")));
        }
        line
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct TestCli {
        #[command(flatten)]
        ort: OrtArgs,
    }

    #[test]
    fn flags_map_to_params() {
        let cli = TestCli::try_parse_from([
            "t",
            "--providers",
            "cuda,cpu",
            "--require-provider",
            "cuda",
            "--precision",
            "int8",
            "--trt-cache",
            "/tmp/x",
            "--trt-workspace-mib",
            "512",
            "--dla-core",
            "1",
            "--threads",
            "2",
        ])
        .unwrap();
        let p = cli.ort.params();
        assert_eq!(
            p.providers,
            vec![ExecutionProviderKind::Cuda, ExecutionProviderKind::Cpu]
        );
        assert_eq!(p.require, Some(ExecutionProviderKind::Cuda));
        assert!(p.tensorrt.fp16 && p.tensorrt.int8);
        assert_eq!(p.tensorrt.cache, EngineCache::Dir("/tmp/x".into()));
        assert_eq!(p.tensorrt.max_workspace_bytes, Some(512 << 20));
        assert_eq!(p.tensorrt.dla_core, Some(1));
        assert_eq!(p.intra_threads, Some(2));
    }

    #[test]
    fn defaults_are_tensorrt_first_fp16_cached() {
        let p = TestCli::try_parse_from(["t"]).unwrap().ort.params();
        assert_eq!(p.providers, ExecutionProviderKind::DEFAULT_ORDER.to_vec());
        assert_eq!(p.require, None);
        assert!(p.tensorrt.fp16 && !p.tensorrt.int8);
        assert!(matches!(p.tensorrt.cache, EngineCache::Dir(_)));
        let p = TestCli::try_parse_from(["t", "--precision", "fp32", "--no-trt-cache"])
            .unwrap()
            .ort
            .params();
        assert!(!p.tensorrt.fp16);
        assert_eq!(p.tensorrt.cache, EngineCache::Off);
    }

    #[test]
    fn bad_provider_names_are_usage_errors() {
        assert!(TestCli::try_parse_from(["t", "--require-provider", "gpu"]).is_err());
        assert!(TestCli::try_parse_from(["t", "--trt-opt-level", "9"]).is_err());
    }
}

//! [`OrtBackend`]: the core's [`Network`] trait on ONNX Runtime, with the TensorRT, CUDA and
//! CPU execution providers.
//!
//! ONNX Runtime is not linked: `ort`'s `load-dynamic` opens the library at run time, from an
//! explicit path, `ORT_DYLIB_PATH`, or the system loader's `libonnxruntime.so`
//! ([`OrtRuntime::load`]). The same binary thus runs on the Jetson's GPU build of ONNX Runtime
//! and on the PyPI CPU wheel.
//!
//! Length: the module is about 800 lines; the rest of the file is its unit tests, kept
//! beside the private items they check.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use ort::environment::Environment;
use ort::ep::{self, ExecutionProvider};
use ort::session::Session;
use ort::session::builder::SessionBuilder;
use ort::value::{TensorElementType, TensorRef, ValueType};
use sccn_core::network::{Network, NetworkError, NetworkErrorKind, TensorShape};

use crate::profile::node_placement;
use crate::provider::{ExecutionProviderKind, ProviderFailure, ProviderReport};

/// Environment variable naming the ONNX Runtime library (`libonnxruntime.so.1.x`), as in `ort`.
pub const ORT_DYLIB_PATH_ENV: &str = "ORT_DYLIB_PATH";

/// Environment variable overriding the default TensorRT engine cache directory.
pub const TRT_CACHE_ENV: &str = "SCCN_TRT_CACHE";

/// Library name handed to the system loader when neither a path nor `ORT_DYLIB_PATH` is given.
const SYSTEM_LIBRARY: &str = "libonnxruntime.so";

/// An error of the ONNX Runtime backend.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OrtBackendError {
    /// The ONNX Runtime library file does not exist.
    #[error(
        "ONNX Runtime library `{}` does not exist (point {ORT_DYLIB_PATH_ENV} or --ort-lib at libonnxruntime.so.1.x)",
        path.display()
    )]
    LibraryNotFound {
        /// The path that was given.
        path: PathBuf,
    },
    /// The ONNX Runtime library could not be opened or is too old.
    #[error(
        "could not load ONNX Runtime from `{}`: {message} (point {ORT_DYLIB_PATH_ENV} or --ort-lib at libonnxruntime.so.1.x, version >= 1.{})",
        path.display(), ort::MINOR_VERSION
    )]
    LibraryLoad {
        /// The library path (or the bare name given to the system loader).
        path: PathBuf,
        /// The loader's message.
        message: String,
    },
    /// A process can hold one ONNX Runtime library; another one was asked for.
    #[error(
        "ONNX Runtime is already loaded from `{}`; cannot switch to `{}` in the same process",
        loaded.display(), requested.display()
    )]
    LibraryAlreadyLoaded {
        /// The library in use.
        loaded: PathBuf,
        /// The library asked for now.
        requested: PathBuf,
    },
    /// ONNX Runtime failed to create its environment or a session builder.
    #[error("ONNX Runtime environment: {0}")]
    Environment(String),
    /// [`OrtParams::providers`] is empty.
    #[error("no execution provider requested")]
    NoProviders,
    /// A required provider is not in the requested list.
    #[error("execution provider {provider} is required but not in the requested list")]
    RequiredNotRequested {
        /// The required provider.
        provider: ExecutionProviderKind,
    },
    /// The required provider could not be registered (e.g. TensorRT on a CPU-only ONNX Runtime).
    #[error(
        "execution provider {provider} is required (--require-provider {provider}) but ONNX Runtime could not register it: {reason}"
    )]
    ProviderUnavailable {
        /// The required provider.
        provider: ExecutionProviderKind,
        /// ONNX Runtime's message.
        reason: String,
    },
    /// The required provider registered but ran no node of the warm-up run.
    #[error(
        "execution provider {provider} is required (--require-provider {provider}) and registered, but ran no node of the net (placement: {placement})"
    )]
    ProviderRanNoNode {
        /// The required provider.
        provider: ExecutionProviderKind,
        /// Nodes per provider, as text.
        placement: String,
    },
    /// The TensorRT engine cache directory could not be created.
    #[error("TensorRT engine cache directory `{}`: {message}", path.display())]
    EngineCacheDir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// The model file does not exist.
    #[error("model file `{}` does not exist", path.display())]
    ModelNotFound {
        /// The path.
        path: PathBuf,
    },
    /// ONNX Runtime could not build a session from the model.
    #[error("ONNX Runtime could not load `{}`: {message}", path.display())]
    Session {
        /// The model path.
        path: PathBuf,
        /// ONNX Runtime's message.
        message: String,
    },
    /// The net is not one f32 NCHW input and one f32 NCHW output of static shape.
    #[error("`{}` is not an sccn net: {message}", path.display())]
    Signature {
        /// The model path.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An input or output slice, or the runtime's output, has the wrong number of elements.
    #[error("{what} has {got} elements, the net's shape needs {expected}")]
    ShapeMismatch {
        /// `input`, `output` or `runtime output`.
        what: &'static str,
        /// Elements the shape needs.
        expected: usize,
        /// Elements given.
        got: usize,
    },
    /// The net produced NaN or infinity.
    #[error("the net produced a non-finite value ({value}) at output element {index}")]
    NonFinite {
        /// Flat NCHW index of the first bad element.
        index: usize,
        /// The value.
        value: f32,
    },
    /// ONNX Runtime failed while running the net.
    #[error("ONNX Runtime run failed: {0}")]
    Run(String),
}

impl NetworkError for OrtBackendError {
    fn kind(&self) -> NetworkErrorKind {
        match self {
            Self::ShapeMismatch { .. } => NetworkErrorKind::ShapeMismatch,
            Self::NonFinite { .. } => NetworkErrorKind::NonFinite,
            Self::LibraryLoad { .. }
            | Self::LibraryAlreadyLoaded { .. }
            | Self::Environment(_)
            | Self::ProviderUnavailable { .. }
            | Self::ProviderRanNoNode { .. }
            | Self::Session { .. }
            | Self::Run(_) => NetworkErrorKind::Backend,
            _ => NetworkErrorKind::Other,
        }
    }
}

/// The runtime of this process (ort keeps one library and one environment per process).
static RUNTIME: Mutex<Option<OrtRuntime>> = Mutex::new(None);

/// A loaded ONNX Runtime library and its environment; shared by every [`OrtBackend`].
#[derive(Clone)]
pub struct OrtRuntime {
    env: Environment,
    library: PathBuf,
}

impl std::fmt::Debug for OrtRuntime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrtRuntime")
            .field("library", &self.library)
            .finish_non_exhaustive()
    }
}

/// Where the ONNX Runtime library comes from: `explicit` (a `--ort-lib` flag), else
/// `ORT_DYLIB_PATH`, else `None` (the system loader's `libonnxruntime.so`).
pub fn configured_library(explicit: Option<&Path>) -> Option<PathBuf> {
    if let Some(path) = explicit {
        return Some(path.to_path_buf());
    }
    match std::env::var_os(ORT_DYLIB_PATH_ENV) {
        Some(v) if !v.is_empty() => Some(PathBuf::from(v)),
        _ => None,
    }
}

impl OrtRuntime {
    /// Loads ONNX Runtime from `library` (see [`configured_library`] for the search order) and
    /// creates its environment. A process holds one library and one environment: loading the
    /// same path again returns the same runtime, a different path is an error.
    pub fn load(library: Option<&Path>) -> Result<Self, OrtBackendError> {
        let path = match configured_library(library) {
            Some(path) => {
                // ort resolves relative paths against the executable's folder; we want the
                // working directory, like every other path on the command line.
                let path = if path.is_relative() {
                    std::env::current_dir()
                        .map(|d| d.join(&path))
                        .unwrap_or(path)
                } else {
                    path
                };
                if !path.exists() {
                    return Err(OrtBackendError::LibraryNotFound { path });
                }
                path
            }
            None => PathBuf::from(SYSTEM_LIBRARY),
        };
        // ort allows one library and one environment per process: the first load is kept and
        // handed out again; a different library afterwards is an error.
        let mut slot = RUNTIME
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(runtime) = slot.as_ref() {
            if runtime.library == path {
                return Ok(runtime.clone());
            }
            return Err(OrtBackendError::LibraryAlreadyLoaded {
                loaded: runtime.library.clone(),
                requested: path,
            });
        }
        let builder = ort::init_from(&path).map_err(|e| OrtBackendError::LibraryLoad {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let env = builder
            .with_name("sccn")
            .build()
            .map_err(|e| OrtBackendError::Environment(e.to_string()))?;
        let runtime = Self { env, library: path };
        *slot = Some(runtime.clone());
        Ok(runtime)
    }

    /// The library file in use (or the bare name the system loader resolved).
    pub fn library(&self) -> &Path {
        &self.library
    }

    /// ONNX Runtime's build string (version, git commit, compile flags).
    pub fn build_info(&self) -> &'static str {
        ort::info()
    }
}

/// Where TensorRT keeps its engines and timing cache.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum EngineCache {
    /// No cache: TensorRT builds the engine at every start (minutes on a Jetson).
    Off,
    /// [`default_engine_cache_dir`].
    #[default]
    Default,
    /// This directory (created if missing).
    Dir(PathBuf),
}

/// The default engine cache directory: `$SCCN_TRT_CACHE`, else `$XDG_CACHE_HOME/sccn/tensorrt`,
/// else `$HOME/.cache/sccn/tensorrt`, else `./.sccn-tensorrt-cache`.
pub fn default_engine_cache_dir() -> PathBuf {
    let var = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty());
    if let Some(dir) = var(TRT_CACHE_ENV) {
        return PathBuf::from(dir);
    }
    if let Some(dir) = var("XDG_CACHE_HOME") {
        return PathBuf::from(dir).join("sccn").join("tensorrt");
    }
    if let Some(home) = var("HOME") {
        return PathBuf::from(home)
            .join(".cache")
            .join("sccn")
            .join("tensorrt");
    }
    PathBuf::from(".sccn-tensorrt-cache")
}

/// TensorRT execution provider settings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorRtParams {
    /// Let TensorRT pick fp16 kernels (default true: Jetson GPUs are fast in fp16).
    pub fp16: bool,
    /// Enable int8: set it when the model is the QDQ int8 file, whose Q/DQ nodes give TensorRT
    /// the scales (explicit quantization, no calibration table). Default false.
    pub int8: bool,
    /// Engine and timing cache.
    pub cache: EngineCache,
    /// Builder workspace limit in bytes (`None`: ONNX Runtime's default).
    pub max_workspace_bytes: Option<usize>,
    /// Run on this DLA core (Jetson AGX/NX have 2: 0 or 1); layers DLA cannot run go to the GPU.
    pub dla_core: Option<u32>,
    /// TensorRT builder optimisation level 0..=5 (`None`: TensorRT's default, 3).
    pub builder_optimization_level: Option<u8>,
}

impl Default for TensorRtParams {
    fn default() -> Self {
        Self {
            fp16: true,
            int8: false,
            cache: EngineCache::Default,
            max_workspace_bytes: None,
            dla_core: None,
            builder_optimization_level: None,
        }
    }
}

/// Settings of an [`OrtBackend`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OrtParams {
    /// Providers to try, in priority order (default TensorRT, CUDA, CPU). A provider that fails
    /// to register is skipped and reported in [`ProviderReport::unavailable`].
    pub providers: Vec<ExecutionProviderKind>,
    /// A provider that must register and run the net; its absence is an error instead of a
    /// fallback (default `None`).
    pub require: Option<ExecutionProviderKind>,
    /// GPU device index for TensorRT and CUDA (default 0).
    pub device_id: i32,
    /// ONNX Runtime intra-op threads for CPU kernels (`None`: ONNX Runtime's default, one per
    /// core).
    pub intra_threads: Option<usize>,
    /// TensorRT settings.
    pub tensorrt: TensorRtParams,
    /// Runs on a zero input made at load, before the first real frame: TensorRT builds its
    /// engine there (default 1; 0 skips warm-up and the placement check).
    pub warm_up_runs: usize,
    /// Profile the first warm-up run to learn which provider ran each node (default true).
    pub profile_placement: bool,
}

impl Default for OrtParams {
    fn default() -> Self {
        Self {
            providers: ExecutionProviderKind::DEFAULT_ORDER.to_vec(),
            require: None,
            device_id: 0,
            intra_threads: None,
            tensorrt: TensorRtParams::default(),
            warm_up_runs: 1,
            profile_placement: true,
        }
    }
}

/// One ONNX model in an ONNX Runtime session: the core's [`Network`] on ONNX Runtime.
pub struct OrtBackend {
    session: Session,
    model: PathBuf,
    input_shape: TensorShape,
    output_shape: TensorShape,
    input_len: usize,
    output_len: usize,
    report: ProviderReport,
    warm_up: Vec<Duration>,
}

impl std::fmt::Debug for OrtBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrtBackend")
            .field("model", &self.model)
            .field("input_shape", &self.input_shape)
            .field("output_shape", &self.output_shape)
            .field("report", &self.report)
            .finish_non_exhaustive()
    }
}

static PROFILE_COUNTER: AtomicUsize = AtomicUsize::new(0);

fn ort_message<R>(e: ort::Error<R>) -> String {
    e.message().to_string()
}

/// The engine cache directory of `cache`, created; `None` when the cache is off.
fn engine_cache_dir(cache: &EngineCache) -> Result<Option<PathBuf>, OrtBackendError> {
    let dir = match cache {
        EngineCache::Off => return Ok(None),
        EngineCache::Default => default_engine_cache_dir(),
        EngineCache::Dir(dir) => dir.clone(),
    };
    std::fs::create_dir_all(&dir).map_err(|e| OrtBackendError::EngineCacheDir {
        path: dir.clone(),
        message: e.to_string(),
    })?;
    Ok(Some(dir))
}

/// Engine file prefix: the model's file stem and every setting that changes the engine, so a
/// change of precision or DLA core never loads a stale engine.
fn engine_prefix(model: &Path, trt: &TensorRtParams) -> String {
    let stem: String = model
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "net".to_string())
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let mut prefix = format!("sccn_{stem}_{}", if trt.fp16 { "fp16" } else { "fp32" });
    if trt.int8 {
        prefix.push_str("_int8");
    }
    if let Some(core) = trt.dla_core {
        prefix.push_str(&format!("_dla{core}"));
    }
    prefix
}

/// The TensorRT provider configured from `params` (cache directory already created).
fn tensorrt_provider(params: &OrtParams, model: &Path, cache: Option<&Path>) -> ep::TensorRT {
    let trt = &params.tensorrt;
    let mut provider = ep::TensorRT::default()
        .with_device_id(params.device_id)
        .with_fp16(trt.fp16)
        .with_int8(trt.int8);
    if let Some(dir) = cache {
        let dir = dir.to_string_lossy().into_owned();
        provider = provider
            .with_engine_cache(true)
            .with_engine_cache_path(&dir)
            .with_engine_cache_prefix(engine_prefix(model, trt))
            .with_timing_cache(true)
            .with_timing_cache_path(&dir);
    }
    if let Some(bytes) = trt.max_workspace_bytes {
        provider = provider.with_max_workspace_size(bytes);
    }
    if let Some(core) = trt.dla_core {
        provider = provider.with_dla(true).with_dla_core(core);
    }
    if let Some(level) = trt.builder_optimization_level {
        provider = provider.with_builder_optimization_level(level);
    }
    provider
}

/// Registers one provider on `builder`; ONNX Runtime's message on failure.
fn register_provider(
    builder: &mut SessionBuilder,
    kind: ExecutionProviderKind,
    params: &OrtParams,
    model: &Path,
    cache: Option<&Path>,
) -> Result<(), String> {
    match kind {
        ExecutionProviderKind::TensorRt => tensorrt_provider(params, model, cache)
            .register(builder)
            .map_err(ort_message),
        ExecutionProviderKind::Cuda => ep::CUDA::default()
            .with_device_id(params.device_id)
            .register(builder)
            .map_err(ort_message),
        ExecutionProviderKind::Cpu => ep::CPU::default()
            .with_arena_allocator(true)
            .register(builder)
            .map_err(ort_message),
    }
}

/// The static NCHW f32 shape of one session input or output.
fn nchw_shape(dtype: &ValueType) -> Result<TensorShape, String> {
    let ValueType::Tensor { ty, shape, .. } = dtype else {
        return Err(format!("{dtype} is not a tensor"));
    };
    if *ty != TensorElementType::Float32 {
        return Err(format!("element type {ty} is not f32"));
    }
    let dims: &[i64] = shape;
    if dims.len() != 4 {
        return Err(format!("shape {dims:?} is not 4-D NCHW"));
    }
    let mut out = [0usize; 4];
    for (o, d) in out.iter_mut().zip(dims) {
        *o = usize::try_from(*d)
            .ok()
            .filter(|d| *d > 0)
            .ok_or_else(|| format!("shape {dims:?} has a dynamic or zero dimension"))?;
    }
    Ok(TensorShape::nchw(out[0], out[1], out[2], out[3]))
}

/// Deletes the temp-directory profiles of `prefix` (ONNX Runtime names them `<prefix>_<time>.json`).
fn remove_profiles(prefix: &str) {
    let prefix = format!("{prefix}_");
    let dir = std::env::temp_dir();
    if let Ok(entries) = std::fs::read_dir(&dir) {
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}

/// Ends the session's profiling and deletes the file (ONNX Runtime would write it when the
/// session is dropped, leaving it in the temp directory).
fn discard_profile(session: &mut Session) {
    if let Ok(file) = session.end_profiling() {
        let _ = std::fs::remove_file(file);
    }
}

/// The input and output shapes and lengths of an sccn net: one static f32 NCHW input, one
/// output.
fn net_shapes(
    session: &Session,
    model: &Path,
) -> Result<(TensorShape, TensorShape, usize, usize), OrtBackendError> {
    let signature = |message: String| OrtBackendError::Signature {
        path: model.to_path_buf(),
        message,
    };
    let (inputs, outputs) = (session.inputs(), session.outputs());
    if inputs.len() != 1 || outputs.len() != 1 {
        return Err(signature(format!(
            "{} inputs and {} outputs, sccn nets have exactly one of each",
            inputs.len(),
            outputs.len()
        )));
    }
    let input_shape = nchw_shape(inputs[0].dtype())
        .map_err(|m| signature(format!("input `{}`: {m}", inputs[0].name())))?;
    let output_shape = nchw_shape(outputs[0].dtype())
        .map_err(|m| signature(format!("output `{}`: {m}", outputs[0].name())))?;
    let too_big = || signature("tensor too large".to_string());
    let input_len = input_shape.len().ok_or_else(too_big)?;
    let output_len = output_shape.len().ok_or_else(too_big)?;
    Ok((input_shape, output_shape, input_len, output_len))
}

impl OrtBackend {
    /// Loads the ONNX model at `model` into a session on `runtime` with `params`' providers,
    /// then runs the warm-up (TensorRT builds or loads its engine there) and, if asked, checks
    /// that the required provider registered and ran the net.
    ///
    /// Errors: missing model, a net that is not one static f32 NCHW input and output, a required
    /// provider that is missing ([`OrtBackendError::ProviderUnavailable`] names it), ONNX
    /// Runtime failures.
    pub fn load(
        runtime: &OrtRuntime,
        model: &Path,
        params: &OrtParams,
    ) -> Result<Self, OrtBackendError> {
        if params.providers.is_empty() {
            return Err(OrtBackendError::NoProviders);
        }
        if let Some(required) = params.require
            && !params.providers.contains(&required)
        {
            return Err(OrtBackendError::RequiredNotRequested { provider: required });
        }
        if !model.is_file() {
            return Err(OrtBackendError::ModelNotFound {
                path: model.to_path_buf(),
            });
        }
        let mut builder = Session::builder(&runtime.env)
            .map_err(|e| OrtBackendError::Environment(ort_message(e)))?;
        if let Some(threads) = params.intra_threads {
            builder = builder
                .with_intra_threads(threads)
                .map_err(|e| OrtBackendError::Environment(ort_message(e)))?;
        }

        let cache = if params.providers.contains(&ExecutionProviderKind::TensorRt) {
            engine_cache_dir(&params.tensorrt.cache)?
        } else {
            None
        };
        let mut requested: Vec<ExecutionProviderKind> = Vec::new();
        for kind in &params.providers {
            if !requested.contains(kind) {
                requested.push(*kind);
            }
        }
        let mut registered = Vec::new();
        let mut unavailable = Vec::new();
        for &kind in &requested {
            match register_provider(&mut builder, kind, params, model, cache.as_deref()) {
                Ok(()) => registered.push(kind),
                Err(reason) if params.require == Some(kind) => {
                    return Err(OrtBackendError::ProviderUnavailable {
                        provider: kind,
                        reason,
                    });
                }
                Err(reason) => unavailable.push(ProviderFailure {
                    provider: kind,
                    reason,
                }),
            }
        }

        let profile = params.profile_placement && params.warm_up_runs > 0;
        let profile_prefix = format!(
            "sccn-ort-profile-{}-{}",
            std::process::id(),
            PROFILE_COUNTER.fetch_add(1, Ordering::Relaxed)
        );
        if profile {
            builder = builder
                .with_profiling(std::env::temp_dir().join(&profile_prefix))
                .map_err(|e| OrtBackendError::Environment(ort_message(e)))?;
        }
        let mut session = match builder.commit_from_file(model) {
            Ok(session) => session,
            Err(e) => {
                // ONNX Runtime has already created the (empty) profile file.
                if profile {
                    remove_profiles(&profile_prefix);
                }
                return Err(OrtBackendError::Session {
                    path: model.to_path_buf(),
                    message: ort_message(e),
                });
            }
        };

        let shapes = net_shapes(&session, model);
        let (input_shape, output_shape, input_len, output_len) = match shapes {
            Ok(shapes) => shapes,
            Err(e) => {
                if profile {
                    discard_profile(&mut session);
                }
                return Err(e);
            }
        };

        let mut backend = Self {
            session,
            model: model.to_path_buf(),
            input_shape,
            output_shape,
            input_len,
            output_len,
            report: ProviderReport {
                requested,
                registered,
                unavailable,
                placement: None,
            },
            warm_up: Vec::new(),
        };
        if let Err(e) = backend.warm_up(params.warm_up_runs, profile) {
            if profile && backend.report.placement.is_none() {
                discard_profile(&mut backend.session);
            }
            return Err(e);
        }
        if let Some(required) = params.require
            && backend.report.nodes_on(required) == Some(0)
        {
            let placement = backend
                .report
                .placement
                .iter()
                .flatten()
                .map(|p| format!("{} {}", p.provider, p.nodes))
                .collect::<Vec<_>>()
                .join(", ");
            return Err(OrtBackendError::ProviderRanNoNode {
                provider: required,
                placement,
            });
        }
        Ok(backend)
    }

    /// Runs the net `runs` times on a zero input; reads the placement from the profile of
    /// the first run when `profiled`. A profile that cannot be read leaves the placement unknown
    /// (it is a report, not a result).
    fn warm_up(&mut self, runs: usize, profiled: bool) -> Result<(), OrtBackendError> {
        let input = vec![0.0f32; self.input_len];
        let mut output = vec![0.0f32; self.output_len];
        for i in 0..runs {
            let start = Instant::now();
            // A zero input may legitimately give non-finite values in a broken net, but the
            // warm-up only builds engines; the first real frame reports such values.
            match self.run(&input, &mut output) {
                Ok(()) | Err(OrtBackendError::NonFinite { .. }) => {}
                Err(e) => return Err(e),
            }
            self.warm_up.push(start.elapsed());
            if i == 0 && profiled {
                self.report.placement = self
                    .session
                    .end_profiling()
                    .ok()
                    .and_then(|file| {
                        let text = std::fs::read_to_string(&file).ok();
                        let _ = std::fs::remove_file(&file);
                        text
                    })
                    .and_then(|text| node_placement(&text).ok());
            }
        }
        Ok(())
    }

    /// Which providers were asked for, registered and ran the net.
    pub fn provider_report(&self) -> &ProviderReport {
        &self.report
    }

    /// The provider that runs the net ([`ProviderReport::active`]).
    pub fn active_provider(&self) -> ExecutionProviderKind {
        self.report.active()
    }

    /// Wall time of each warm-up run (the first includes TensorRT's engine build or load).
    pub fn warm_up_times(&self) -> &[Duration] {
        &self.warm_up
    }

    /// The model file.
    pub fn model_path(&self) -> &Path {
        &self.model
    }
}

impl Network for OrtBackend {
    type Error = OrtBackendError;

    fn input_shape(&self) -> TensorShape {
        self.input_shape
    }

    fn output_shape(&self) -> TensorShape {
        self.output_shape
    }

    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), Self::Error> {
        if input.len() != self.input_len {
            return Err(OrtBackendError::ShapeMismatch {
                what: "input",
                expected: self.input_len,
                got: input.len(),
            });
        }
        if output.len() != self.output_len {
            return Err(OrtBackendError::ShapeMismatch {
                what: "output",
                expected: self.output_len,
                got: output.len(),
            });
        }
        let s = self.input_shape;
        let tensor = TensorRef::from_array_view(([s.n, s.c, s.h, s.w], input))
            .map_err(|e| OrtBackendError::Run(ort_message(e)))?;
        let outputs = self
            .session
            .run(ort::inputs![tensor])
            .map_err(|e| OrtBackendError::Run(ort_message(e)))?;
        let value = outputs
            .values()
            .next()
            .ok_or_else(|| OrtBackendError::Run("the session returned no output".to_string()))?;
        let (_, data) = value
            .try_extract_tensor::<f32>()
            .map_err(|e| OrtBackendError::Run(ort_message(e)))?;
        if data.len() != output.len() {
            return Err(OrtBackendError::ShapeMismatch {
                what: "runtime output",
                expected: output.len(),
                got: data.len(),
            });
        }
        output.copy_from_slice(data);
        if let Some((index, value)) = output
            .iter()
            .copied()
            .enumerate()
            .find(|(_, v)| !v.is_finite())
        {
            return Err(OrtBackendError::NonFinite { index, value });
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn engine_prefix_names_every_engine_setting() {
        let mut trt = TensorRtParams::default();
        let model = Path::new("/models/lmo/seg.int8.onnx");
        assert_eq!(engine_prefix(model, &trt), "sccn_seg_int8_fp16");
        trt.int8 = true;
        trt.fp16 = false;
        trt.dla_core = Some(1);
        assert_eq!(engine_prefix(model, &trt), "sccn_seg_int8_fp32_int8_dla1");
    }

    #[test]
    fn missing_library_is_a_clear_error() {
        let err =
            OrtRuntime::load(Some(Path::new("/nonexistent/libonnxruntime.so.1.32.0"))).unwrap_err();
        assert!(matches!(err, OrtBackendError::LibraryNotFound { .. }));
        let msg = err.to_string();
        assert!(
            msg.contains("ORT_DYLIB_PATH") && msg.contains("--ort-lib"),
            "{msg}"
        );
    }

    #[test]
    fn error_kinds_for_generic_code() {
        let e = OrtBackendError::NonFinite {
            index: 3,
            value: f32::NAN,
        };
        assert_eq!(e.kind(), NetworkErrorKind::NonFinite);
        let e = OrtBackendError::ShapeMismatch {
            what: "input",
            expected: 4,
            got: 3,
        };
        assert_eq!(e.kind(), NetworkErrorKind::ShapeMismatch);
        let e = OrtBackendError::ProviderUnavailable {
            provider: ExecutionProviderKind::TensorRt,
            reason: "x".into(),
        };
        assert_eq!(e.kind(), NetworkErrorKind::Backend);
        assert!(e.to_string().contains("tensorrt"));
    }
}

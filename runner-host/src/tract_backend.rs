//! [`TractBackend`]: the core's [`Network`] trait on tract (pure-Rust ONNX inference).
//!
//! A net is loaded once: the ONNX input fact is fixed to the manifest's shape, the graph is
//! optimised (`into_optimized`) and turned into a runnable plan whose state is kept, so a frame
//! only copies the input in, runs, and copies the output out.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use sccn_app::backend::{BackendProvider, NetRequest, NetRole};
use sccn_core::network::{Network, NetworkError, NetworkErrorKind, TensorShape};
use tract_onnx::prelude::*;

/// tract's version this backend is built against (pinned in the root Cargo.toml).
pub const TRACT_VERSION: &str = "0.23.10";

/// Why a tract net could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum TractBackendError {
    /// The ONNX file could not be read or parsed, or tract could not optimise it.
    #[error("{path}: tract could not load the net: {message}")]
    Load {
        /// ONNX file.
        path: PathBuf,
        /// tract's error chain.
        message: String,
    },
    /// The file's input or output shape differs from the manifest's.
    #[error("{path}: the net's {which} shape is {found}, the package manifest declares {expected}")]
    ModelShape {
        /// ONNX file.
        path: PathBuf,
        /// `input` or `output`.
        which: &'static str,
        /// Shape in the manifest.
        expected: TensorShape,
        /// Shape in the file (as tract sees it).
        found: String,
    },
    /// The file has not exactly one input and one output.
    #[error("{path}: a sccn net has one input and one output, this one has {inputs} and {outputs}")]
    Arity {
        /// ONNX file.
        path: PathBuf,
        /// Number of inputs.
        inputs: usize,
        /// Number of outputs.
        outputs: usize,
    },
    /// int8 was requested but the package has no int8 file for this net.
    #[error("--precision int8: the package has no onnx_int8 file for the {role} net")]
    NoInt8 {
        /// Which net.
        role: NetRole,
    },
    /// The caller's input or output slice has the wrong length.
    #[error("{path}: {which} slice holds {got} floats, the net's shape {shape} needs {needed}")]
    SliceLength {
        /// ONNX file.
        path: PathBuf,
        /// `input` or `output`.
        which: &'static str,
        /// Slice length given.
        got: usize,
        /// Length needed.
        needed: usize,
        /// The shape.
        shape: TensorShape,
    },
    /// tract failed while running the net.
    #[error("{path}: tract failed to run the net: {message}")]
    Run {
        /// ONNX file.
        path: PathBuf,
        /// tract's error chain.
        message: String,
    },
    /// The net produced NaN or infinity.
    #[error("{path}: the net's output has a non-finite value ({value}) at index {index}")]
    NonFinite {
        /// ONNX file.
        path: PathBuf,
        /// First offending flat index (NCHW).
        index: usize,
        /// The value.
        value: f32,
    },
}

impl NetworkError for TractBackendError {
    fn kind(&self) -> NetworkErrorKind {
        match self {
            Self::SliceLength { .. } | Self::ModelShape { .. } | Self::Arity { .. } => {
                NetworkErrorKind::ShapeMismatch
            }
            Self::NonFinite { .. } => NetworkErrorKind::NonFinite,
            Self::Load { .. } | Self::Run { .. } => NetworkErrorKind::Backend,
            Self::NoInt8 { .. } => NetworkErrorKind::Other,
        }
    }
}

/// Numeric precision of the nets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Precision {
    /// The precision measured faster for tract on this kind of CPU: fp32 on x86_64 (tract's
    /// int8 QDQ path ran the shipped nets about 2x slower than fp32 even with AVX-512 VNNI,
    /// benches/LOG.md), int8 on aarch64 with dotprod when the package has int8 files
    /// (not measured yet), else fp32.
    Auto,
    /// The fp32 ONNX files.
    Fp32,
    /// The int8 QDQ ONNX files (error when the package has none).
    Int8,
}

/// tract's kernel set (its SIMD dispatch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum KernelSet {
    /// What the CPU offers (fastest; last bits may differ between CPU generations).
    Native,
    /// x86_64: at most AVX2 + FMA (no AVX-512, VNNI, AMX), so any AVX2 machine gives the same
    /// bits. Elsewhere the same as native.
    Avx2,
    /// x86_64: the portable Rust kernels only (every SIMD feature removed): the same bits on any
    /// x86_64, slowest. aarch64: NEON baseline (no fp16, dotprod, SVE, SME).
    Generic,
}

impl KernelSet {
    /// The `TRACT_CPU_ISA` edit this set stands for (`None`: no edit).
    pub fn isa_edit(self) -> Option<&'static str> {
        let x86 = cfg!(target_arch = "x86_64");
        match self {
            Self::Native => None,
            Self::Avx2 if x86 => {
                Some("-avx512f,-avx512vnni,-avx512fp16,-avxvnni,-amx-int8,-amx-bf16")
            }
            Self::Avx2 => None,
            Self::Generic if x86 => Some(
                "-avx,-avx2,-fma,-f16c,-avx512f,-avx512vnni,-avx512fp16,-avxvnni,-amx-int8,-amx-bf16",
            ),
            Self::Generic if cfg!(target_arch = "aarch64") => {
                Some("-fp16,-dotprod,-sve2,-sme,-sme2,-apple-amx")
            }
            Self::Generic => None,
        }
    }
}

/// Which code runs the nets' depthwise convolutions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum DepthwiseImpl {
    /// tract's own `DepthWiseConv` (generic loops on x86_64 and aarch64).
    #[default]
    Tract,
    /// sccn's op ([`sccn_kernels::depthwise`], the default for f32 nets): phase-split padded planes,
    /// register-blocked rows, AVX2 where the CPU has it, one fixed summation order and no FMA,
    /// so the same bits on every CPU. Measured 1.5-1.7x faster than tract's on the colour-code
    /// net and on par on the segmentation net (benches/LOG.md). In int8 QDQ nets the
    /// depthwise convs are f32 convs on dequantized values after declutter, and run on it too.
    /// Also runs a net's stem of 2-4 input channels ([`sccn_kernels::dense`]).
    Sccn,
}

/// Which code runs the nets' 1x1 (pointwise) convolutions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum PointwiseImpl {
    /// tract's matrix product (`OptMatMul` after packing the input into panels).
    #[default]
    Tract,
    /// sccn's op ([`sccn_kernels::pointwise`], the default for f32 nets): NCHW planes read in place,
    /// 4 output channels x 16 pixels per register block, AVX2 where the CPU has it, one fixed
    /// summation order and no FMA, so the same bits on every CPU (benches/LOG.md has the
    /// measurements). int8 nets keep tract's.
    Sccn,
}

/// Which code runs the int8 nets' f32 -> int8 QuantizeLinear nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum QuantizeImpl {
    /// tract's `QuantizeLinearI8` (element by element, branchy rounding).
    #[default]
    Tract,
    /// sccn's op ([`sccn_kernels::quantize`], the default): the same bytes, branch-free so that it
    /// vectorises (the int8 segmentation net 20.4 -> 11.2 ms, benches/LOG.md). Only zero
    /// point 0; other nodes keep tract's op.
    Sccn,
}

/// Which code runs each kind of op of a net ([`TractBackend::load_with`]); the default is tract's
/// own op for each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OpChoice {
    /// Depthwise convolutions.
    pub depthwise: DepthwiseImpl,
    /// 1x1 (pointwise) convolutions.
    pub pointwise: PointwiseImpl,
    /// int8 nets' QuantizeLinear nodes.
    pub quantize: QuantizeImpl,
}

/// Settings of the tract backend (the host runner's backend flags).
#[derive(Debug, Clone, clap::Args)]
pub struct TractOptions {
    /// Net precision: auto (what measured faster on this CPU kind: fp32 on x86_64), fp32, int8.
    #[arg(long, value_enum, default_value_t = Precision::Auto, global = true)]
    pub precision: Precision,
    /// Threads for tract's matrix products (1 = single-threaded, the default).
    #[arg(long, default_value_t = 1, global = true, value_parser = clap::value_parser!(u16).range(1..=256))]
    pub threads: u16,
    /// tract kernel set: native, avx2 or generic (generic gives the same bits on any x86_64).
    /// The environment variable TRACT_CPU_ISA, when set, takes precedence.
    #[arg(long, value_enum, default_value_t = KernelSet::Native, global = true)]
    pub kernels: KernelSet,
    /// Depthwise convolutions, and a net's stem of 2-4 input channels: sccn (sccn's ops, the
    /// default: faster, same bits on every CPU) or tract (tract's own).
    #[arg(long, value_enum, default_value_t = DepthwiseImpl::Sccn, global = true)]
    pub depthwise: DepthwiseImpl,
    /// 1x1 convolutions: sccn (sccn's op, the default: faster, same bits on every CPU) or
    /// tract (tract's matrix product).
    #[arg(long, value_enum, default_value_t = PointwiseImpl::Sccn, global = true)]
    pub pointwise: PointwiseImpl,
    /// int8 nets' QuantizeLinear: sccn (sccn's op, the default: faster, the same bytes) or
    /// tract (tract's own).
    #[arg(long, value_enum, default_value_t = QuantizeImpl::Sccn, global = true)]
    pub quantize: QuantizeImpl,
}

impl Default for TractOptions {
    fn default() -> Self {
        Self {
            precision: Precision::Auto,
            threads: 1,
            kernels: KernelSet::Native,
            depthwise: DepthwiseImpl::Sccn,
            pointwise: PointwiseImpl::Sccn,
            quantize: QuantizeImpl::Sccn,
        }
    }
}

/// True when this CPU has int8 dot-product instructions tract uses.
pub fn cpu_has_int8_dot() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512vnni")
            || std::arch::is_x86_feature_detected!("avxvnni")
    }
    #[cfg(target_arch = "aarch64")]
    {
        std::arch::is_aarch64_feature_detected!("dotprod")
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        false
    }
}

/// One loaded tract net: fixed input and output shapes, optimised plan, kept state.
pub struct TractBackend {
    path: PathBuf,
    int8: bool,
    depthwise_ops: usize,
    dense_ops: usize,
    pointwise_ops: usize,
    quantize_ops: usize,
    input: TensorShape,
    output: TensorShape,
    state: TypedSimpleState,
}

impl std::fmt::Debug for TractBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TractBackend")
            .field("path", &self.path)
            .field("input", &self.input)
            .field("output", &self.output)
            .finish_non_exhaustive()
    }
}

fn dims(s: TensorShape) -> [usize; 4] {
    [s.n, s.c, s.h, s.w]
}

impl TractBackend {
    /// Loads `path`, fixes its input to `input`, optimises, and checks that the output is
    /// `output`; `threads > 1` uses a private thread pool for the matrix products. Every op runs
    /// on tract's own code ([`OpChoice::default`]).
    pub fn load(
        path: &Path,
        input: TensorShape,
        output: TensorShape,
        threads: usize,
    ) -> Result<Self, TractBackendError> {
        Self::load_with(path, input, output, threads, OpChoice::default())
    }

    /// [`Self::load`] with the choice of code for the depthwise, 1x1 convolution and
    /// QuantizeLinear ops.
    pub fn load_with(
        path: &Path,
        input: TensorShape,
        output: TensorShape,
        threads: usize,
        ops: OpChoice,
    ) -> Result<Self, TractBackendError> {
        let OpChoice {
            depthwise,
            pointwise,
            quantize,
        } = ops;
        let load_err = |e: TractError| TractBackendError::Load {
            path: path.to_path_buf(),
            message: format!("{e:#}"),
        };
        let shape_err = |which, found: String, expected| TractBackendError::ModelShape {
            path: path.to_path_buf(),
            which,
            expected,
            found,
        };
        if input.is_empty() || output.is_empty() {
            return Err(shape_err("input", "an empty shape".into(), input));
        }
        let mut model = tract_onnx::onnx().model_for_path(path).map_err(load_err)?;
        let (ni, no) = (model.inputs.len(), model.outputs.len());
        if ni != 1 || no != 1 {
            return Err(TractBackendError::Arity {
                path: path.to_path_buf(),
                inputs: ni,
                outputs: no,
            });
        }
        // A file with a static input shape must agree with the manifest; dynamic dims are
        // fixed to the manifest's.
        let declared = model.input_fact(0).map_err(load_err)?.shape.clone();
        if let Ok(Some(d)) = declared.as_concrete_finite()
            && d.as_slice() != dims(input)
        {
            return Err(shape_err("input", format!("{d:?}"), input));
        }
        let fact =
            InferenceFact::dt_shape(f32::datum_type(), tvec!(input.n, input.c, input.h, input.w));
        model.set_input_fact(0, fact).map_err(load_err)?;
        // A static shape in the graph that disagrees with the fixed input fails here.
        let mut typed = model.into_typed().map_err(load_err)?;
        // Before declutter, which would turn the 1x1 convolutions into einsums.
        let mut pointwise_ops = 0;
        if pointwise == PointwiseImpl::Sccn {
            pointwise_ops =
                sccn_kernels::pointwise::replace_pointwise_convs(&mut typed).map_err(load_err)?;
        }
        let mut typed = typed.into_decluttered().map_err(load_err)?;
        let (mut depthwise_ops, mut dense_ops) = (0, 0);
        if depthwise == DepthwiseImpl::Sccn {
            depthwise_ops =
                sccn_kernels::depthwise::replace_depthwise_convs(&mut typed).map_err(load_err)?;
            // the stem's dense conv of few channels, on the same kernels
            dense_ops = sccn_kernels::dense::replace_dense_convs(&mut typed).map_err(load_err)?;
        }
        let mut typed = typed.into_optimized().map_err(load_err)?;
        let mut quantize_ops = 0;
        if quantize == QuantizeImpl::Sccn {
            quantize_ops =
                sccn_kernels::quantize::replace_quantize_ops(&mut typed).map_err(load_err)?;
        }
        let out_fact = typed.output_fact(0).map_err(load_err)?;
        match out_fact.shape.as_concrete() {
            Some(d) if d == dims(output) => {}
            Some(d) => return Err(shape_err("output", format!("{d:?}"), output)),
            None => return Err(shape_err("output", format!("{:?}", out_fact.shape), output)),
        }
        if out_fact.datum_type != f32::datum_type() {
            return Err(shape_err(
                "output",
                format!("of type {:?}", out_fact.datum_type),
                output,
            ));
        }
        let mut options = RunOptions::default();
        if threads > 1 {
            options.executor = Some(tract_linalg::multithread::Executor::multithread(threads));
        }
        let plan: Arc<TypedRunnableModel> = typed
            .into_runnable_with_options(&options)
            .map_err(load_err)?;
        let state = plan.spawn().map_err(load_err)?;
        Ok(Self {
            path: path.to_path_buf(),
            int8: false,
            depthwise_ops,
            dense_ops,
            quantize_ops,
            pointwise_ops,
            input,
            output,
            state,
        })
    }

    /// The ONNX file this net came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// True when this net was loaded from the package's int8 file.
    pub fn is_int8(&self) -> bool {
        self.int8
    }

    /// How many of the net's 1x1 convolutions run on sccn's op.
    pub fn sccn_pointwise_ops(&self) -> usize {
        self.pointwise_ops
    }

    /// How many of the net's QuantizeLinear nodes run on sccn's op (int8 nets).
    pub fn sccn_quantize_ops(&self) -> usize {
        self.quantize_ops
    }

    /// How many of the net's depthwise convolutions run on sccn's op.
    pub fn sccn_depthwise_ops(&self) -> usize {
        self.depthwise_ops
    }

    /// How many of the net's dense convolutions of few input channels (a stem) run on sccn's
    /// op ([`sccn_kernels::dense`]).
    pub fn sccn_dense_ops(&self) -> usize {
        self.dense_ops
    }
}

impl Network for TractBackend {
    type Error = TractBackendError;

    fn input_shape(&self) -> TensorShape {
        self.input
    }

    fn output_shape(&self) -> TensorShape {
        self.output
    }

    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), Self::Error> {
        let len_err = |which, got, shape: TensorShape| TractBackendError::SliceLength {
            path: self.path.clone(),
            which,
            got,
            needed: shape.len().unwrap_or(usize::MAX),
            shape,
        };
        if Some(input.len()) != self.input.len() {
            return Err(len_err("input", input.len(), self.input));
        }
        if Some(output.len()) != self.output.len() {
            return Err(len_err("output", output.len(), self.output));
        }
        let run_err = |e: TractError| TractBackendError::Run {
            path: self.path.clone(),
            message: format!("{e:#}"),
        };
        let tensor = Tensor::from_shape(&dims(self.input), input).map_err(run_err)?;
        let result = self.state.run(tvec!(tensor.into())).map_err(run_err)?;
        let out = result.first().ok_or_else(|| TractBackendError::Run {
            path: self.path.clone(),
            message: "the plan returned no output".into(),
        })?;
        if out.shape() != dims(self.output) {
            return Err(TractBackendError::ModelShape {
                path: self.path.clone(),
                which: "output",
                expected: self.output,
                found: format!("{:?} at run time", out.shape()),
            });
        }
        // Read in logical (NCHW) order, whatever the tensor's strides.
        let view = out.to_plain_array_view::<f32>().map_err(run_err)?;
        for (i, (o, v)) in output.iter_mut().zip(view.iter()).enumerate() {
            if !v.is_finite() {
                return Err(TractBackendError::NonFinite {
                    path: self.path.clone(),
                    index: i,
                    value: *v,
                });
            }
            *o = *v;
        }
        Ok(())
    }
}

/// The host runner's [`BackendProvider`]: tract with [`TractOptions`].
#[derive(Debug, Clone)]
pub struct TractProvider {
    options: TractOptions,
    int8: bool,
}

impl TractProvider {
    /// A provider; applies the kernel set (process-wide, before tract first probes the CPU) and
    /// [`crate::keep_freed_memory`].
    pub fn new(options: &TractOptions) -> Self {
        // Per-frame tensors reuse freed memory instead of faulting in fresh pages.
        crate::keep_freed_memory();
        if let Some(edit) = options.kernels.isa_edit()
            && std::env::var_os("TRACT_CPU_ISA").is_none()
        {
            tract_linalg::knobs::TRACT_CPU_ISA.set(Some(edit.to_string()));
        }
        let int8 = match options.precision {
            Precision::Fp32 => false,
            Precision::Int8 => true,
            // Measured on x86_64 (AVX2 and AVX-512 VNNI): tract's int8 is slower than fp32.
            Precision::Auto => cfg!(target_arch = "aarch64") && cpu_has_int8_dot(),
        };
        Self {
            options: options.clone(),
            int8,
        }
    }

    /// True when this provider loads the int8 files.
    pub fn uses_int8(&self) -> bool {
        self.int8
    }
}

impl BackendProvider for TractProvider {
    type Net = TractBackend;
    type LoadError = TractBackendError;

    fn load(&self, request: &NetRequest<'_>) -> Result<TractBackend, TractBackendError> {
        // auto falls back to fp32 when the package has no int8 file; int8 insists.
        let (path, int8) = match (self.int8, request.onnx_int8, self.options.precision) {
            (true, Some(p), _) => (p, true),
            (true, None, Precision::Int8) => {
                return Err(TractBackendError::NoInt8 { role: request.role });
            }
            _ => (request.onnx, false),
        };
        let mut net = TractBackend::load_with(
            path,
            request.input,
            request.output,
            usize::from(self.options.threads),
            OpChoice {
                depthwise: self.options.depthwise,
                pointwise: self.options.pointwise,
                quantize: self.options.quantize,
            },
        )?;
        net.int8 = int8;
        Ok(net)
    }

    fn describe(&self) -> String {
        format!(
            "tract {TRACT_VERSION}, precision {:?}{}, {} thread{}, kernels {:?} ({:?})",
            self.options.precision,
            if self.options.precision == Precision::Auto {
                if self.int8 { " -> int8" } else { " -> fp32" }
            } else {
                ""
            },
            self.options.threads,
            if self.options.threads == 1 { "" } else { "s" },
            self.options.kernels,
            tract_linalg::isa::native()
        )
    }

    fn describe_net(&self, net: &TractBackend) -> String {
        format!(
            "tract {TRACT_VERSION} {} {}, {} thread{}, {} depthwise conv{}, {} dense conv{} and {} 1x1 conv{} on sccn's ops{}",
            if net.int8 { "int8" } else { "fp32" },
            net.path.display(),
            self.options.threads,
            if self.options.threads == 1 { "" } else { "s" },
            net.depthwise_ops,
            if net.depthwise_ops == 1 { "" } else { "s" },
            net.dense_ops,
            if net.dense_ops == 1 { "" } else { "s" },
            net.pointwise_ops,
            if net.pointwise_ops == 1 { "" } else { "s" },
            if net.quantize_ops > 0 {
                format!(", {} QuantizeLinear on sccn's", net.quantize_ops)
            } else {
                String::new()
            },
        )
    }
}

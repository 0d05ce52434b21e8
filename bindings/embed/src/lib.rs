//! `sccn-embed`: the app's [`Session`] on the host runner's tract backend, for programs that call
//! sccn as a library: the C ABI (`bindings/c`) and the Python module (`bindings/python`).
//!
//! An [`Engine`] is what `sccn estimate` builds from its flags (a [`TractProvider`] from the
//! backend options, [`Session::open`], the camera, the `--objects` check, the instance threads),
//! and [`Engine::estimate`] is the CLI's [`Session::estimate`] on a frame in memory: the same
//! pipeline and the same pose bits. What this crate adds is what a binding needs and the CLI
//! does not: the image size checked before a frame is copied in, and every error sorted into an
//! [`ErrorKind`] with the CLI's message ([`sccn_app::cli::error_lines`]).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::OnceLock;

use sccn_app::camera::Camera;
use sccn_app::imageio::RgbImage;
use sccn_app::package::ModelPackage;
use sccn_app::session::{FrameReport, Session};
pub use sccn_core::contour::DEFAULT_CONTOUR_THRESHOLD;
pub use sccn_core::network::TensorShape;
pub use sccn_host::{KernelSet, Precision};
use sccn_host::{TractOptions, TractProvider};

/// What kind of input or failure an [`Error`] is about (the Python exception class, the C status).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// An option out of range or unknown (precision name, thread count).
    Argument,
    /// The model package: manifest, net files, their shapes.
    Package,
    /// The camera: file, `cam_K`, focal lengths.
    Camera,
    /// The image: type, shape, size for the package.
    Image,
    /// An object id the package does not have, or an empty list.
    Objects,
    /// The pipeline failed on a frame (e.g. a net gave non-finite values).
    Estimate,
    /// A panic inside sccn, caught; the engine refuses further frames.
    Internal,
}

/// An error with its kind and the message the CLI prints for it (causes joined with ": ").
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Error {
    /// What it is about.
    pub kind: ErrorKind,
    /// The message.
    pub message: String,
}

impl Error {
    /// An error of `kind` with `message`.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into(),
        }
    }

    fn from_anyhow(kind: ErrorKind, e: &anyhow::Error) -> Self {
        Self::new(kind, sccn_app::cli::error_lines(e).join(": "))
    }
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Error {}

/// The camera of an [`Engine`].
#[derive(Debug, Clone, Copy)]
pub enum CameraSpec<'a> {
    /// LM-O's Kinect intrinsics, the CLI's default when no `--camera` is given.
    Default,
    /// A BOP `camera.json`, or a file with a `cam_K` entry (the CLI's `--camera`).
    File(&'a Path),
    /// A row-major 3x3 K (`[fx 0 cx; 0 fy cy; 0 0 1]`).
    K([f64; 9]),
}

impl CameraSpec<'_> {
    /// The camera, or a [`ErrorKind::Camera`] error with the CLI's message.
    pub fn resolve(&self) -> Result<Camera, Error> {
        match self {
            Self::Default => Ok(Camera::LMO),
            Self::File(p) => {
                Camera::from_file(p).map_err(|e| Error::new(ErrorKind::Camera, e.to_string()))
            }
            Self::K(k) => Camera::from_k(k).map_err(|e| Error::new(ErrorKind::Camera, e)),
        }
    }
}

/// The CLI's backend and `estimate` options that a binding passes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Options {
    /// tract threads for the matrix products (`--threads`, 1-256).
    pub threads: u16,
    /// Net precision (`--precision`).
    pub precision: Precision,
    /// tract kernel set (`--kernels`); process-wide, see [`Engine::open`].
    pub kernels: KernelSet,
    /// Threads that run a frame's detections (`--instance-threads`, >= 1).
    pub instance_threads: usize,
    /// Objects to report (`--objects`; `None`: every object of the package).
    pub objects: Option<Vec<u32>>,
}

impl Default for Options {
    /// The CLI's defaults.
    fn default() -> Self {
        let t = TractOptions::default();
        Self {
            threads: t.threads,
            precision: t.precision,
            kernels: t.kernels,
            instance_threads: 1,
            objects: None,
        }
    }
}

/// `auto`, `fp32` or `int8` (the CLI's `--precision` values).
pub fn parse_precision(name: &str) -> Result<Precision, Error> {
    match name {
        "auto" => Ok(Precision::Auto),
        "fp32" => Ok(Precision::Fp32),
        "int8" => Ok(Precision::Int8),
        _ => Err(Error::new(
            ErrorKind::Argument,
            format!("precision {name:?}: expected auto, fp32 or int8"),
        )),
    }
}

/// `native`, `avx2` or `generic` (the CLI's `--kernels` values).
pub fn parse_kernels(name: &str) -> Result<KernelSet, Error> {
    match name {
        "native" => Ok(KernelSet::Native),
        "avx2" => Ok(KernelSet::Avx2),
        "generic" => Ok(KernelSet::Generic),
        _ => Err(Error::new(
            ErrorKind::Argument,
            format!("kernels {name:?}: expected native, avx2 or generic"),
        )),
    }
}

/// The kernel set of the first engine of the process: tract reads it once, when it first
/// probes the CPU, so a later engine cannot change it.
static KERNELS: OnceLock<KernelSet> = OnceLock::new();

/// A loaded package with its camera and objects, ready to run frames: what `sccn estimate`
/// holds between its images.
pub struct Engine {
    session: Session<TractProvider>,
    camera: Camera,
    objects: Option<Vec<u32>>,
    /// Set when a frame panicked: the session's buffers may be half written.
    poisoned: bool,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("package", &self.session.package().dir)
            .field("backend", &self.session.backend())
            .field("camera", &self.camera)
            .field("objects", &self.objects)
            .finish_non_exhaustive()
    }
}

impl Engine {
    /// Opens `model_dir` as `sccn estimate --model model_dir` does with these options and
    /// camera. The kernel set is the process's: tract fixes it at its first use, so an engine
    /// asking for another kernel set than the process's first engine is an
    /// [`ErrorKind::Argument`] error (the environment variable `TRACT_CPU_ISA`, when set,
    /// takes precedence over both, as in the CLI).
    pub fn open(
        model_dir: &Path,
        camera: CameraSpec<'_>,
        options: &Options,
    ) -> Result<Self, Error> {
        if options.threads == 0 {
            return Err(Error::new(ErrorKind::Argument, "threads must be 1 to 256"));
        }
        if options.instance_threads == 0 {
            return Err(Error::new(
                ErrorKind::Argument,
                "instance threads must be at least 1",
            ));
        }
        let camera = camera.resolve()?;
        let first = *KERNELS.get_or_init(|| options.kernels);
        if first != options.kernels {
            return Err(Error::new(
                ErrorKind::Argument,
                format!(
                    "kernels {:?}: this process's tract kernels are {first:?} (set by its first estimator; tract fixes them once)",
                    options.kernels
                ),
            ));
        }
        let provider = TractProvider::new(&TractOptions {
            precision: options.precision,
            threads: options.threads,
            kernels: options.kernels,
            ..TractOptions::default()
        });
        let mut session = Session::open(&provider, model_dir)
            .map_err(|e| Error::from_anyhow(ErrorKind::Package, &e))?;
        sccn_app::session::check_objects(session.package(), options.objects.as_deref())
            .map_err(|e| Error::from_anyhow(ErrorKind::Objects, &e))?;
        session
            .start_placed(
                &provider,
                options.instance_threads,
                &sccn_app::realtime::ThreadPlacement::default(),
            )
            .map_err(|e| Error::from_anyhow(ErrorKind::Package, &e))?;
        Ok(Self {
            session,
            camera,
            objects: options.objects.clone(),
            poisoned: false,
        })
    }

    /// The package.
    pub fn package(&self) -> &ModelPackage {
        self.session.package()
    }

    /// What runs the nets (the report's `backend`).
    pub fn backend(&self) -> &str {
        self.session.backend()
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The objects reported (`None`: all).
    pub fn objects(&self) -> Option<&[u32]> {
        self.objects.as_deref()
    }

    /// The most entries a report can hold: one per reported object, or one per detection
    /// (pose or failed) when the object has several.
    pub fn max_results(&self) -> usize {
        let p = self.package();
        let objects = self.objects.as_ref().map_or(p.objects.len(), Vec::len);
        objects * p.max_instances_per_object.max(1)
    }

    /// Checks a frame of `width` x `height` against the package's image size (the CLI's
    /// message), before a binding copies it in.
    pub fn check_size(&self, width: usize, height: usize) -> Result<(), Error> {
        // The session's own check reads only the size.
        let probe = RgbImage {
            width,
            height,
            data: Vec::new(),
        };
        self.session
            .check_image(&probe)
            .map_err(|e| Error::from_anyhow(ErrorKind::Image, &e))
    }

    /// A black frame of the package's size, to copy frames into.
    pub fn frame_buffer(&self) -> RgbImage {
        let p = self.package();
        RgbImage::new(p.image_width, p.image_height)
    }

    /// One frame, as `sccn estimate` runs an image: [`Session::estimate`] with the engine's
    /// camera and objects. A panic inside is caught and returned as [`ErrorKind::Internal`];
    /// the engine then refuses further frames.
    pub fn estimate(&mut self, rgb: &RgbImage) -> Result<FrameReport, Error> {
        if self.poisoned {
            return Err(Error::new(
                ErrorKind::Internal,
                "this estimator stopped after an internal error (a panic); open a new one",
            ));
        }
        self.check_size(rgb.width, rgb.height)?;
        let (session, camera, objects) = (&mut self.session, &self.camera, self.objects.as_deref());
        match catch_unwind(AssertUnwindSafe(|| session.estimate(rgb, camera, objects))) {
            Ok(Ok(report)) => Ok(report),
            Ok(Err(e)) => Err(Error::from_anyhow(ErrorKind::Estimate, &e)),
            Err(panic) => {
                self.poisoned = true;
                Err(Error::new(
                    ErrorKind::Internal,
                    format!("internal error (panic): {}", panic_text(&*panic)),
                ))
            }
        }
    }
}

/// The message of a caught panic.
pub fn panic_text(panic: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = panic.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = panic.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".to_string()
    }
}

/// Copies `height` rows of `width` RGB pixels from `src` (row `y` starts at byte
/// `y * row_stride`; `row_stride >= 3 * width`) into `dst`, which must have that size. The
/// C ABI's frames: an OpenCV `Mat` or a camera buffer with padded rows.
pub fn copy_rows(dst: &mut RgbImage, src: &[u8], row_stride: usize) -> Result<(), Error> {
    let (w, h) = (dst.width, dst.height);
    let row = 3 * w;
    if row_stride < row {
        return Err(Error::new(
            ErrorKind::Image,
            format!("row stride {row_stride} bytes is less than 3 x width = {row}"),
        ));
    }
    let needed = if h == 0 {
        0
    } else {
        (h - 1) * row_stride + row
    };
    if src.len() < needed {
        return Err(Error::new(
            ErrorKind::Image,
            format!(
                "image buffer holds {} bytes, {w}x{h} RGB with row stride {row_stride} needs {needed}",
                src.len()
            ),
        ));
    }
    if row_stride == row {
        dst.data.copy_from_slice(&src[..row * h]);
    } else {
        for (d, s) in dst.data.chunks_exact_mut(row).zip(src.chunks(row_stride)) {
            d.copy_from_slice(&s[..row]);
        }
    }
    Ok(())
}

/// The contour map of SPEC 1 at `threshold` (the CLI's `sccn contours`), 0 / 1 per pixel.
pub fn contours(rgb: &RgbImage, threshold: u32) -> Result<Vec<u8>, Error> {
    sccn_app::session::contour_buffer(rgb, threshold)
        .map_err(|e| Error::from_anyhow(ErrorKind::Image, &e))
}

/// Reads a package's manifest without loading its nets ([`ErrorKind::Package`] errors).
pub fn read_package(model_dir: &Path) -> Result<ModelPackage, Error> {
    ModelPackage::load(model_dir)
        .map_err(|e| Error::from_anyhow(ErrorKind::Package, &anyhow::Error::from(e)))
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    fn root() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    #[test]
    fn copy_rows_drops_the_row_padding() {
        let mut dst = RgbImage::new(2, 2);
        let src: Vec<u8> = (0..16).collect();
        copy_rows(&mut dst, &src, 8).unwrap();
        assert_eq!(dst.data, [0, 1, 2, 3, 4, 5, 8, 9, 10, 11, 12, 13]);
        let e = copy_rows(&mut dst, &src[..13], 8).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Image);
        assert!(e.message.contains("needs 14"), "{e}");
        assert_eq!(
            copy_rows(&mut dst, &src, 5).unwrap_err().kind,
            ErrorKind::Image
        );
    }

    #[test]
    fn option_names_are_the_clis() {
        assert_eq!(parse_precision("int8").unwrap(), Precision::Int8);
        assert_eq!(parse_kernels("generic").unwrap(), KernelSet::Generic);
        assert_eq!(
            parse_precision("fp16").unwrap_err().kind,
            ErrorKind::Argument
        );
        assert_eq!(parse_kernels("sse").unwrap_err().kind, ErrorKind::Argument);
    }

    #[test]
    fn inputs_are_sorted_into_kinds_with_the_clis_messages() {
        let pkg = root().join("fixtures/test-package");
        let camera = root().join("fixtures/lmo-sample/camera.json");
        let o = Options::default();
        let e =
            Engine::open(&root().join("fixtures/missing"), CameraSpec::Default, &o).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Package);
        assert!(e.message.contains("manifest.json"), "{e}");
        let e = Engine::open(
            &pkg,
            CameraSpec::K([1.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
            &o,
        )
        .unwrap_err();
        assert_eq!(e.kind, ErrorKind::Camera);
        assert!(
            e.message.contains("is not [fx 0 cx; 0 fy cy; 0 0 1]"),
            "{e}"
        );
        let bad = Options {
            objects: Some(vec![99]),
            ..Options::default()
        };
        let e = Engine::open(&pkg, CameraSpec::File(&camera), &bad).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Objects);
        assert!(e.message.starts_with("unknown object id 99"), "{e}");
        let engine = Engine::open(&pkg, CameraSpec::File(&camera), &o).unwrap();
        let e = engine.check_size(320, 240).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Image);
        assert!(e.message.starts_with("image is 320x240, package"), "{e}");
        assert!(engine.max_results() >= engine.package().objects.len());
    }
}

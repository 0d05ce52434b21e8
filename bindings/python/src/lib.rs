//! Python module `sccn`: the estimator of `sccn estimate` on numpy frames.
//!
//! ```python
//! import numpy as np, sccn
//! from PIL import Image
//! est = sccn.Estimator("models/lmo", camera="fixtures/lmo-sample/camera.json")
//! for r in est.estimate(np.asarray(Image.open("fixtures/lmo-sample/rgb/000038.png").convert("RGB"))):
//!     print(r.obj_id, r.name, r.present, r.R, r.t, r.score)
//! ```
//!
//! An `Estimator` is a `sccn_embed::Engine`: the CLI's session (same pipeline, same pose bits).
//! A frame is copied out of its array while the GIL is held and runs with the GIL released.
//! Errors are `sccn.Error` subclasses carrying the CLI's messages.

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use numpy::ndarray::ArrayViewMut3;
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};
use sccn_app::imageio::RgbImage;
use sccn_app::package::ModelPackage;
use sccn_app::session::FrameReport;
use sccn_embed::{CameraSpec, Engine, ErrorKind, Options};

pyo3::create_exception!(sccn, Error, PyException, "Base class of every sccn error.");
pyo3::create_exception!(
    sccn,
    ArgumentError,
    Error,
    "An option out of range or unknown (precision, kernels, thread counts)."
);
pyo3::create_exception!(
    sccn,
    PackageError,
    Error,
    "The model package: manifest, net files, their shapes."
);
pyo3::create_exception!(
    sccn,
    CameraError,
    Error,
    "The camera: camera.json file, cam_K, a 3x3 K that is not [fx 0 cx; 0 fy cy; 0 0 1]."
);
pyo3::create_exception!(
    sccn,
    ImageError,
    Error,
    "The image: not a numpy array, not uint8, not HxWx3, not the package's size."
);
pyo3::create_exception!(
    sccn,
    ObjectsError,
    Error,
    "An object id the package does not have, or an empty list."
);
pyo3::create_exception!(
    sccn,
    EstimateError,
    Error,
    "The pipeline failed on a frame (e.g. a net gave non-finite values)."
);
pyo3::create_exception!(
    sccn,
    InternalError,
    Error,
    "A panic inside sccn, caught; the estimator refuses further frames."
);

fn py_err(e: sccn_embed::Error) -> PyErr {
    let m = e.message;
    match e.kind {
        ErrorKind::Argument => ArgumentError::new_err(m),
        ErrorKind::Package => PackageError::new_err(m),
        ErrorKind::Camera => CameraError::new_err(m),
        ErrorKind::Image => ImageError::new_err(m),
        ErrorKind::Objects => ObjectsError::new_err(m),
        ErrorKind::Estimate => EstimateError::new_err(m),
        ErrorKind::Internal => InternalError::new_err(m),
    }
}

/// Copies an `HxWx3 uint8` array (any strides) into `dst`, resized to its shape.
fn copy_frame(rgb: &Bound<'_, PyAny>, dst: &mut RgbImage) -> PyResult<()> {
    let py = rgb.py();
    let Ok(arr) = rgb.cast::<PyUntypedArray>() else {
        let t = rgb.get_type().name()?;
        return Err(ImageError::new_err(format!(
            "image must be a numpy array (HxWx3, uint8), got {t}"
        )));
    };
    if !arr.dtype().is_equiv_to(&numpy::dtype::<u8>(py)) {
        return Err(ImageError::new_err(format!(
            "image dtype is {}, expected uint8 (HxWx3 RGB)",
            arr.dtype()
        )));
    }
    let shape = arr.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 {
        return Err(ImageError::new_err(format!(
            "image shape is {shape:?}, expected [H, W, 3] (RGB)"
        )));
    }
    let (h, w) = (shape[0], shape[1]);
    let typed = arr.cast::<PyArray3<u8>>()?;
    let ro = typed
        .try_readonly()
        .map_err(|e| ImageError::new_err(format!("image: {e}")))?;
    if (dst.width, dst.height) != (w, h) {
        *dst = RgbImage::new(w, h);
    }
    match ro.as_slice() {
        Ok(s) => dst.data.copy_from_slice(s),
        Err(_) => {
            let mut out = ArrayViewMut3::from_shape((h, w, 3), &mut dst.data)
                .map_err(|e| ImageError::new_err(format!("image: {e}")))?;
            out.assign(&ro.as_array());
        }
    }
    Ok(())
}

type Shape4 = (usize, usize, usize, usize);

fn shape4(s: &sccn_embed::TensorShape) -> Shape4 {
    (s.n, s.c, s.h, s.w)
}

/// A model package's manifest (nothing is loaded): its objects, net shapes and crop size.
#[pyclass(module = "sccn", name = "Package", frozen)]
struct Package {
    /// The package directory.
    #[pyo3(get)]
    dir: String,
    /// The package name.
    #[pyo3(get)]
    name: String,
    /// Image size the package expects, (width, height) px.
    #[pyo3(get)]
    image_size: (usize, usize),
    /// Contour threshold T of SPEC 1.
    #[pyo3(get)]
    contour_threshold: u32,
    /// Segmentation net input shape (n, c, h, w).
    #[pyo3(get)]
    seg_input: Shape4,
    /// Segmentation net output shape (n, c, h, w).
    #[pyo3(get)]
    seg_output: Shape4,
    /// Colour-code net input shape (n, c, h, w).
    #[pyo3(get)]
    cc_input: Shape4,
    /// Colour-code net output shape (n, c, h, w).
    #[pyo3(get)]
    cc_output: Shape4,
    /// Side of the square crop the colour-code net sees, px.
    #[pyo3(get)]
    crop_size: usize,
    /// Correspondences sampled per detection.
    #[pyo3(get)]
    point_budget: usize,
    /// Detections per object and frame at most.
    #[pyo3(get)]
    max_instances_per_object: usize,
    objects: Vec<(u32, String, f64, bool)>,
}

impl Package {
    fn from_manifest(p: &ModelPackage) -> Self {
        Self {
            dir: p.dir.display().to_string(),
            name: p.name.clone(),
            image_size: (p.image_width, p.image_height),
            contour_threshold: p.contour_threshold,
            seg_input: shape4(&p.segmentation.input),
            seg_output: shape4(&p.segmentation.output),
            cc_input: shape4(&p.colorcode.input),
            cc_output: shape4(&p.colorcode.output),
            crop_size: p.crop_size,
            point_budget: p.point_budget,
            max_instances_per_object: p.max_instances_per_object,
            objects: p
                .objects
                .iter()
                .map(|o| (o.obj_id, o.name.clone(), o.diameter, o.is_symmetric()))
                .collect(),
        }
    }
}

#[pymethods]
impl Package {
    /// Reads `model_dir/manifest.json` (raises `sccn.PackageError`).
    #[new]
    fn new(model_dir: PathBuf) -> PyResult<Self> {
        let p = sccn_embed::read_package(&model_dir).map_err(py_err)?;
        Ok(Self::from_manifest(&p))
    }

    /// The objects, package order: dicts with `obj_id`, `name`, `diameter` (mm), `symmetric`.
    #[getter]
    fn objects<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for (id, name, diameter, symmetric) in &self.objects {
            let d = PyDict::new(py);
            d.set_item("obj_id", id)?;
            d.set_item("name", name)?;
            d.set_item("diameter", diameter)?;
            d.set_item("symmetric", symmetric)?;
            list.append(d)?;
        }
        Ok(list)
    }

    fn __repr__(&self) -> String {
        format!(
            "sccn.Package({:?}: {} objects, {}x{}, crop {})",
            self.dir,
            self.objects.len(),
            self.image_size.0,
            self.image_size.1,
            self.crop_size
        )
    }
}

/// One entry of a frame's results: a pose (`R`, `t` set), a detection without a pose
/// (`reason` set) or an absent object (`present` False). Every reported object has at least
/// one entry, package order, poses best score first: `sccn estimate --json`'s objects, flat.
#[pyclass(module = "sccn", name = "Result", frozen)]
struct Detection {
    /// BOP object id.
    #[pyo3(get)]
    obj_id: u32,
    /// Object name from the package.
    #[pyo3(get)]
    name: String,
    /// False when the segmentation found no cell of the object at the seed threshold.
    #[pyo3(get)]
    present: bool,
    /// Rotation model -> camera, 3x3 float64 (None without a pose).
    #[pyo3(get, name = "R")]
    r: Option<Py<PyArray2<f64>>>,
    /// Translation, mm, (3,) float64 (None without a pose).
    #[pyo3(get)]
    t: Option<Py<PyArray1<f64>>>,
    /// Confidence in [0, 1]: inliers / sampled points (None without a pose).
    #[pyo3(get)]
    score: Option<f64>,
    /// RANSAC inliers (None without a pose).
    #[pyo3(get)]
    inliers: Option<usize>,
    /// Sampled correspondences (None for an absent object).
    #[pyo3(get)]
    points: Option<usize>,
    /// RMS reprojection error over the inliers, px (None without a pose).
    #[pyo3(get)]
    rms_px: Option<f64>,
    /// Box of the detection, (x, y, width, height) px (None for an absent object).
    #[pyo3(get, name = "box")]
    box_xywh: Option<(u32, u32, u32, u32)>,
    /// Why a detection has no pose (None otherwise).
    #[pyo3(get)]
    reason: Option<String>,
    /// The frame's stage times, ms, pipeline order, and `total` (one dict shared by the
    /// frame's results).
    #[pyo3(get)]
    timings: Py<PyDict>,
}

#[pymethods]
impl Detection {
    fn __repr__(&self) -> String {
        match (&self.score, &self.reason, self.present) {
            (_, _, false) => format!("sccn.Result(obj {} {}: absent)", self.obj_id, self.name),
            (Some(s), _, _) => format!(
                "sccn.Result(obj {} {}: pose, score {s:.3}, inliers {})",
                self.obj_id,
                self.name,
                self.inliers.unwrap_or(0)
            ),
            (None, r, _) => format!(
                "sccn.Result(obj {} {}: no pose: {})",
                self.obj_id,
                self.name,
                r.as_deref().unwrap_or("")
            ),
        }
    }
}

fn box4(b: [u32; 4]) -> (u32, u32, u32, u32) {
    (b[0], b[1], b[2], b[3])
}

fn results<'py>(py: Python<'py>, report: &FrameReport) -> PyResult<Bound<'py, PyList>> {
    let timings = PyDict::new(py);
    for (stage, ms) in &report.timings_ms {
        timings.set_item(stage, ms)?;
    }
    timings.set_item("total", report.total_ms)?;
    let timings = timings.unbind();
    let list = PyList::empty(py);
    let entry = |obj_id: u32, name: &str, present: bool| Detection {
        obj_id,
        name: name.to_string(),
        present,
        r: None,
        t: None,
        score: None,
        inliers: None,
        points: None,
        rms_px: None,
        box_xywh: None,
        reason: None,
        timings: timings.clone_ref(py),
    };
    for o in &report.objects {
        if !o.present {
            list.append(entry(o.obj_id, &o.name, false))?;
            continue;
        }
        for p in &o.poses {
            let r = PyArray1::from_slice(py, &p.r).reshape([3, 3])?;
            list.append(Detection {
                r: Some(r.unbind()),
                t: Some(PyArray1::from_slice(py, &p.t).unbind()),
                score: Some(p.score),
                inliers: Some(p.inliers),
                points: Some(p.points),
                rms_px: Some(p.rms_px),
                box_xywh: Some(box4(p.box_xywh)),
                ..entry(o.obj_id, &o.name, true)
            })?;
        }
        for f in &o.failed {
            list.append(Detection {
                points: Some(f.points),
                box_xywh: Some(box4(f.box_xywh)),
                reason: Some(f.reason.clone()),
                ..entry(o.obj_id, &o.name, true)
            })?;
        }
    }
    Ok(list)
}

/// The camera argument: None, a camera.json path, or a 3x3 K.
fn camera_arg(camera: Option<&Bound<'_, PyAny>>) -> PyResult<(Option<PathBuf>, Option<[f64; 9]>)> {
    let Some(c) = camera.filter(|c| !c.is_none()) else {
        return Ok((None, None));
    };
    if c.is_instance_of::<PyString>() || c.hasattr("__fspath__")? {
        return Ok((Some(c.extract::<PathBuf>()?), None));
    }
    let py = c.py();
    let np = py.import("numpy")?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", "float64")?;
    let arr = np
        .call_method("asarray", (c,), Some(&kwargs))
        .map_err(|e| {
            CameraError::new_err(format!("camera must be a 3x3 K or a camera.json path: {e}"))
        })?;
    let arr = arr
        .cast::<PyUntypedArray>()
        .map_err(|e| CameraError::new_err(e.to_string()))?;
    if arr.shape() != [3, 3] {
        return Err(CameraError::new_err(format!(
            "camera K has shape {:?}, expected [3, 3]",
            arr.shape()
        )));
    }
    let k = arr.cast::<PyArray2<f64>>()?.to_vec()?;
    let mut out = [0.0; 9];
    out.copy_from_slice(&k);
    Ok((None, Some(out)))
}

fn count_arg(value: i64, what: &str, max: i64) -> PyResult<usize> {
    if !(1..=max).contains(&value) {
        return Err(ArgumentError::new_err(format!(
            "{what} is {value}, must be 1 to {max}"
        )));
    }
    usize::try_from(value).map_err(|e| ArgumentError::new_err(e.to_string()))
}

/// The pose estimator of `sccn estimate`: a model package with its nets loaded (tract, CPU),
/// a camera and the objects to report.
///
/// `camera`: a BOP camera.json path (or a file with `cam_K`), a 3x3 K, or None for LM-O's
/// Kinect intrinsics (the CLI's default). `threads`: tract threads per net. `precision`:
/// "auto", "fp32" or "int8". `objects`: BOP ids to report (None: all). `kernels`: "native",
/// "avx2" or "generic" (process-wide: fixed by the first estimator). `instance_threads`:
/// threads that run a frame's detections (the same poses bit for bit).
///
/// One estimator runs one frame at a time; calls from several threads queue (the GIL is
/// released while they wait and while a frame runs).
#[pyclass(module = "sccn", name = "Estimator", frozen)]
struct Estimator {
    engine: Mutex<Engine>,
    /// A frame buffer for the next call (taken while a frame runs).
    spare: Mutex<Option<RgbImage>>,
    package: Py<Package>,
    backend: String,
    k: [f64; 9],
    objects: Option<Vec<u32>>,
}

impl Estimator {
    /// Copies the array into a buffer (GIL held), then runs `f` on it with the engine, GIL
    /// released.
    fn with_frame<T: Send>(
        &self,
        rgb: &Bound<'_, PyAny>,
        f: impl FnOnce(&mut Engine, &RgbImage) -> T + Send,
    ) -> PyResult<T> {
        let py = rgb.py();
        let mut frame = self
            .spare
            .lock()
            .ok()
            .and_then(|mut s| s.take())
            .unwrap_or_else(|| RgbImage::new(0, 0));
        copy_frame(rgb, &mut frame)?;
        let out = py.detach(|| match self.engine.lock() {
            Ok(mut engine) => Ok(f(&mut engine, &frame)),
            Err(_) => Err(sccn_embed::Error::new(
                ErrorKind::Internal,
                "this estimator stopped after an internal error (a panic); open a new one",
            )),
        });
        if let Ok(mut s) = self.spare.lock() {
            *s = Some(frame);
        }
        out.map_err(py_err)
    }
}

#[pymethods]
impl Estimator {
    #[new]
    #[pyo3(signature = (model_dir, camera = None, threads = 1, precision = "auto", objects = None,
                        kernels = "native", instance_threads = 1))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model_dir: PathBuf,
        camera: Option<&Bound<'_, PyAny>>,
        threads: i64,
        precision: &str,
        objects: Option<&Bound<'_, PyAny>>,
        kernels: &str,
        instance_threads: i64,
    ) -> PyResult<Self> {
        let objects = match objects.filter(|o| !o.is_none()) {
            None => None,
            Some(o) => {
                let mut ids = Vec::new();
                for item in o.try_iter().map_err(|_| {
                    ObjectsError::new_err("objects must be a list of BOP object ids")
                })? {
                    let item = item?;
                    ids.push(item.extract::<u32>().map_err(|_| {
                        ObjectsError::new_err(format!("object id {item} is not a BOP object id"))
                    })?);
                }
                Some(ids)
            }
        };
        let options = Options {
            threads: u16::try_from(count_arg(threads, "threads", 256)?)
                .map_err(|e| ArgumentError::new_err(e.to_string()))?,
            precision: sccn_embed::parse_precision(precision).map_err(py_err)?,
            kernels: sccn_embed::parse_kernels(kernels).map_err(py_err)?,
            instance_threads: count_arg(instance_threads, "instance_threads", 1024)?,
            objects,
        };
        let (file, k) = camera_arg(camera)?;
        let spec = match (&file, k) {
            (Some(p), _) => CameraSpec::File(p),
            (None, Some(k)) => CameraSpec::K(k),
            (None, None) => CameraSpec::Default,
        };
        let engine = py
            .detach(|| Engine::open(&model_dir, spec, &options))
            .map_err(py_err)?;
        Ok(Self {
            package: Py::new(py, Package::from_manifest(engine.package()))?,
            backend: engine.backend().to_string(),
            k: engine.camera().k(),
            objects: engine.objects().map(<[u32]>::to_vec),
            spare: Mutex::new(Some(engine.frame_buffer())),
            engine: Mutex::new(engine),
        })
    }

    /// Estimates the poses in one RGB frame: `rgb` is an `HxWx3 uint8` numpy array of the
    /// package's image size (C-contiguous or not: it is copied). Returns a list of
    /// `sccn.Result`, as `sccn estimate --json` reports the frame. Raises `sccn.ImageError`
    /// for a wrong type, shape or size, `sccn.EstimateError` when the pipeline fails.
    fn estimate<'py>(&self, rgb: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyList>> {
        let report = self.with_frame(rgb, |engine, frame| engine.estimate(frame))?;
        results(rgb.py(), &report.map_err(py_err)?)
    }

    /// For bindings/python/bench.py: runs `rgb` as `estimate` does and returns the time of the
    /// Rust call alone (`Engine::estimate`, with its report) in ns, and the report's
    /// `total_ms` (the pipeline's own clock): the baseline of the Python overhead. The results
    /// are dropped.
    fn _time_rust_frame(&self, rgb: &Bound<'_, PyAny>) -> PyResult<(u64, f64)> {
        let timed = self.with_frame(rgb, |engine, frame| {
            let t0 = Instant::now();
            let r = engine.estimate(frame);
            let ns = u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX);
            r.map(|report| (ns, std::hint::black_box(report).total_ms))
        })?;
        timed.map_err(py_err)
    }

    /// The package (`sccn.Package`).
    #[getter]
    fn package(&self, py: Python<'_>) -> Py<Package> {
        self.package.clone_ref(py)
    }

    /// What runs the nets (the report's `backend`).
    #[getter]
    fn backend(&self) -> &str {
        &self.backend
    }

    /// The camera's K, 3x3 float64.
    #[getter]
    fn camera<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        PyArray1::from_slice(py, &self.k).reshape([3, 3])
    }

    /// The BOP ids reported (None: every object of the package).
    #[getter]
    fn objects(&self) -> Option<Vec<u32>> {
        self.objects.clone()
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let p = self.package.borrow(py);
        format!(
            "sccn.Estimator({:?}, {} objects; {})",
            p.dir,
            self.objects.as_ref().map_or(p.objects.len(), Vec::len),
            self.backend
        )
    }
}

/// The contour map of SPEC 1 (`sccn contours`): an `HxW uint8` array, 1 where the Sobel score
/// of the `HxWx3 uint8` RGB image exceeds `threshold` (None: the default, 5760), else 0.
#[pyfunction]
#[pyo3(signature = (rgb, threshold = None))]
fn contours<'py>(
    rgb: &Bound<'py, PyAny>,
    threshold: Option<i64>,
) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let py = rgb.py();
    let threshold = threshold.unwrap_or(i64::from(sccn_embed::DEFAULT_CONTOUR_THRESHOLD));
    let threshold = u32::try_from(threshold)
        .map_err(|_| ArgumentError::new_err(format!("threshold {threshold} must be >= 0")))?;
    let mut frame = RgbImage::new(0, 0);
    copy_frame(rgb, &mut frame)?;
    let (w, h) = (frame.width, frame.height);
    let map = py
        .detach(|| sccn_embed::contours(&frame, threshold))
        .map_err(py_err)?;
    PyArray1::from_vec(py, map).reshape([h, w])
}

/// sccn: 6D object poses from one RGB frame (Sparse Color-Code Net), the estimator of the
/// `sccn` CLI on numpy arrays.
#[pymodule(name = "sccn")]
fn sccn_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<Estimator>()?;
    m.add_class::<Package>()?;
    m.add_class::<Detection>()?;
    m.add_function(wrap_pyfunction!(contours, m)?)?;
    m.add("Error", py.get_type::<Error>())?;
    m.add("ArgumentError", py.get_type::<ArgumentError>())?;
    m.add("PackageError", py.get_type::<PackageError>())?;
    m.add("CameraError", py.get_type::<CameraError>())?;
    m.add("ImageError", py.get_type::<ImageError>())?;
    m.add("ObjectsError", py.get_type::<ObjectsError>())?;
    m.add("EstimateError", py.get_type::<EstimateError>())?;
    m.add("InternalError", py.get_type::<InternalError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

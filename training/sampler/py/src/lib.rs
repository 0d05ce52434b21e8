//! Python module `sccn_sampler`: the Rust training sampler (`sccn-sampler`) for PyTorch.
//!
//! ```python
//! import sccn_sampler
//! s = sccn_sampler.Sampler("/work/data/lmo_synth", [1, 5, 6], "cc", crop=64, downscale=4,
//!                          seed=0, batch=16, threads=1)
//! for x, cc, sym, contour in s.epoch(epoch, n_batches):   # numpy arrays, batch first
//!     ...
//! ```
//!
//! Batches are built by Rust worker threads while Python runs (the wait for a batch releases
//! the GIL); `Epoch.next_into(...)` copies the next batch into arrays the caller owns (e.g.
//! the numpy views of preallocated torch tensors) and hands the Rust buffers back for reuse.

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods};
use pyo3::exceptions::{PyIndexError, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyTuple;
use rust_sampler::SamplerError;
use rust_sampler::dataset::{SplitIndex, parse_mode};
use rust_sampler::pipeline::{Batch, EpochBatches, SampleKind, Sampler, SamplerConfig};
use rust_sampler::samples::{CcSettings, SegSettings};

fn py_err(e: SamplerError) -> PyErr {
    match e {
        SamplerError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

fn f32_array<'py>(py: Python<'py>, v: Vec<f32>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, v)
        .reshape(shape.to_vec())?
        .into_any())
}

fn i64_array<'py>(py: Python<'py>, v: Vec<i64>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, v)
        .reshape(shape.to_vec())?
        .into_any())
}

/// A batch as a tuple of numpy arrays: seg `(x, labels)`, cc `(x, cc, sym, contour)`.
fn batch_tuple<'py>(py: Python<'py>, b: Batch) -> PyResult<Bound<'py, PyTuple>> {
    match b {
        Batch::Seg { n, h, w, x, labels } => PyTuple::new(
            py,
            [
                f32_array(py, x, &[n, 4, h, w])?,
                i64_array(py, labels, &[n, h, w])?,
            ],
        ),
        Batch::ColorCode {
            n,
            c,
            s,
            x,
            cc,
            sym,
            contour,
        } => PyTuple::new(
            py,
            [
                f32_array(py, x, &[n, c, s, s])?,
                f32_array(py, cc, &[n, 3, s, s])?,
                f32_array(py, sym, &[n, 3, s, s])?,
                f32_array(py, contour, &[n, 1, s, s])?,
            ],
        ),
    }
}

fn copy_into<T: numpy::Element + Copy>(
    dst: &Bound<'_, PyArrayDyn<T>>,
    src: &[T],
    what: &str,
) -> PyResult<()> {
    let mut rw = dst
        .try_readwrite()
        .map_err(|e| PyValueError::new_err(format!("{what}: {e}")))?;
    let d = rw
        .as_slice_mut()
        .map_err(|e| PyValueError::new_err(format!("{what}: {e} (needs a contiguous array)")))?;
    if d.len() != src.len() {
        return Err(PyValueError::new_err(format!(
            "{what}: array holds {} values, the batch {}",
            d.len(),
            src.len()
        )));
    }
    d.copy_from_slice(src);
    Ok(())
}

/// The sample generator of one net over one split of a BOP dataset (see the crate docs of
/// `sccn-sampler` for what a sample is).
#[pyclass(name = "Sampler", module = "sccn_sampler", frozen)]
struct PySampler {
    inner: Sampler,
    in_channels: usize,
    n_frames: usize,
    contour_threshold: u32,
}

#[pymethods]
impl PySampler {
    #[new]
    #[pyo3(signature = (bop, objects, net, split = "train_synth", crop = 64, downscale = 4,
                        seg_size = (96, 128), cc_mode = None, augment = true, occluder_p = 0.5,
                        min_visib_fract = 0.1, seed = 0, batch = 16, threads = 1, prefetch = 4,
                        frames_in_memory = 0, uses_per_item = 4.0, max_frames = None,
                        background_saturation = (1.0, 1.0), background_noise = (0.0, 0.0)))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        bop: PathBuf,
        objects: Vec<u32>,
        net: &str,
        split: &str,
        crop: usize,
        downscale: usize,
        seg_size: (usize, usize),
        cc_mode: Option<&str>,
        augment: bool,
        occluder_p: f64,
        min_visib_fract: f64,
        seed: u64,
        batch: usize,
        threads: usize,
        prefetch: usize,
        frames_in_memory: usize,
        uses_per_item: f64,
        max_frames: Option<usize>,
        background_saturation: (f64, f64),
        background_noise: (f64, f64),
    ) -> PyResult<Self> {
        if objects.is_empty() {
            return Err(PyValueError::new_err("objects: at least one object id"));
        }
        for (name, (lo, hi)) in [
            ("background_saturation", background_saturation),
            ("background_noise", background_noise),
        ] {
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi) {
                return Err(PyValueError::new_err(format!(
                    "{name}: a range 0 <= lo <= hi, got ({lo}, {hi})"
                )));
            }
        }
        let index = SplitIndex::open(&bop, split, max_frames).map_err(py_err)?;
        let mode = match cc_mode {
            None => None,
            Some(m) => Some(
                parse_mode(m)
                    .ok_or_else(|| PyValueError::new_err(format!("unknown cc_mode {m:?}")))?,
            ),
        };
        let kind = match net {
            "seg" => SampleKind::Seg(SegSettings {
                obj_ids: objects.clone(),
                contour_threshold: index.contour_threshold,
                height: seg_size.0,
                width: seg_size.1,
                downscale,
                augment,
                background_saturation,
                background_noise,
            }),
            "cc" => SampleKind::ColorCode(CcSettings {
                obj_ids: objects.clone(),
                specs: objects
                    .iter()
                    .map(|&o| index.colorcode_spec(o, mode))
                    .collect::<Result<_, _>>()
                    .map_err(py_err)?,
                boxes: objects
                    .iter()
                    .map(|&o| index.model_box(o))
                    .collect::<Result<_, _>>()
                    .map_err(py_err)?,
                contour_threshold: index.contour_threshold,
                crop,
                prob_downscale: downscale,
                augment,
                occluder_p,
                background_saturation,
                background_noise,
            }),
            other => {
                return Err(PyValueError::new_err(format!(
                    "net must be 'seg' or 'cc', got {other:?}"
                )));
            }
        };
        let in_channels = match &kind {
            SampleKind::Seg(_) => 4,
            SampleKind::ColorCode(c) => c.in_channels(),
        };
        let (n_frames, contour_threshold) = (index.frames.len(), index.contour_threshold);
        let cfg = SamplerConfig {
            seed,
            batch,
            threads,
            prefetch,
            frames_in_memory,
            uses_per_item,
        };
        let inner = Sampler::new(index, kind, cfg, min_visib_fract).map_err(py_err)?;
        Ok(Self {
            inner,
            in_channels,
            n_frames,
            contour_threshold,
        })
    }

    /// Sample sources: frames (seg) or colour-code instances (cc), in data.py's order.
    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Channels of the net input.
    #[getter]
    fn in_channels(&self) -> usize {
        self.in_channels
    }

    /// Frames of the split.
    #[getter]
    fn n_frames(&self) -> usize {
        self.n_frames
    }

    /// The dataset's contour threshold.
    #[getter]
    fn contour_threshold(&self) -> u32 {
        self.contour_threshold
    }

    /// Source `i` as a batch of one (decoded from disk), its generator seeded with `seed`.
    #[pyo3(signature = (i, seed = 0))]
    fn sample<'py>(&self, py: Python<'py>, i: usize, seed: u64) -> PyResult<Bound<'py, PyTuple>> {
        if i >= self.inner.len() {
            return Err(PyIndexError::new_err(format!(
                "sample {i} of {}",
                self.inner.len()
            )));
        }
        let b = py.detach(|| self.inner.sample(i, seed)).map_err(py_err)?;
        batch_tuple(py, b)
    }

    /// Batch `g` of the run (`g = epoch x batches_per_epoch + b`), built on this thread.
    fn batch<'py>(&self, py: Python<'py>, g: u64) -> PyResult<Bound<'py, PyTuple>> {
        let b = py.detach(|| self.inner.batch(g)).map_err(py_err)?;
        batch_tuple(py, b)
    }

    /// The `n` batches of epoch `epoch`, built ahead by the worker threads.
    fn epoch(&self, epoch: u64, n: usize) -> PyEpoch {
        PyEpoch {
            inner: Mutex::new(self.inner.epoch(epoch, n)),
            sampler: self.inner.clone(),
            n,
        }
    }
}

/// The batches of one epoch, in order (iterate, or `next_into`).
#[pyclass(name = "Epoch", module = "sccn_sampler", frozen)]
struct PyEpoch {
    inner: Mutex<EpochBatches>,
    sampler: Sampler,
    n: usize,
}

impl PyEpoch {
    fn wait(&self, py: Python<'_>) -> PyResult<Option<Batch>> {
        let r = py.detach(|| {
            self.inner
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .next_batch()
        });
        r.transpose().map_err(py_err)
    }
}

#[pymethods]
impl PyEpoch {
    fn __len__(&self) -> usize {
        self.n
    }

    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyTuple>>> {
        match self.wait(py)? {
            None => Ok(None),
            Some(b) => batch_tuple(py, b).map(Some),
        }
    }

    /// Copies the next colour-code batch into `x`, `cc`, `sym`, `contour` (contiguous float32
    /// arrays of the batch's sizes); False at the end of the epoch.
    fn next_into_cc(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyArrayDyn<f32>>,
        cc: &Bound<'_, PyArrayDyn<f32>>,
        sym: &Bound<'_, PyArrayDyn<f32>>,
        contour: &Bound<'_, PyArrayDyn<f32>>,
    ) -> PyResult<bool> {
        let Some(b) = self.wait(py)? else {
            return Ok(false);
        };
        match &b {
            Batch::ColorCode {
                x: bx,
                cc: bcc,
                sym: bsym,
                contour: bc,
                ..
            } => {
                copy_into(x, bx, "x")?;
                copy_into(cc, bcc, "cc")?;
                copy_into(sym, bsym, "sym")?;
                copy_into(contour, bc, "contour")?;
            }
            Batch::Seg { .. } => {
                return Err(PyValueError::new_err(
                    "a segmentation sampler: use next_into_seg",
                ));
            }
        }
        self.sampler.recycle(b);
        Ok(true)
    }

    /// Copies the next segmentation batch into `x` (float32) and `labels` (int64); False at the
    /// end of the epoch.
    fn next_into_seg(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyArrayDyn<f32>>,
        labels: &Bound<'_, PyArrayDyn<i64>>,
    ) -> PyResult<bool> {
        let Some(b) = self.wait(py)? else {
            return Ok(false);
        };
        match &b {
            Batch::Seg {
                x: bx, labels: bl, ..
            } => {
                copy_into(x, bx, "x")?;
                copy_into(labels, bl, "labels")?;
            }
            Batch::ColorCode { .. } => {
                return Err(PyValueError::new_err(
                    "a colour-code sampler: use next_into_cc",
                ));
            }
        }
        self.sampler.recycle(b);
        Ok(true)
    }
}

/// The Rust training sampler of sccn.
#[pymodule]
fn sccn_sampler(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySampler>()?;
    m.add_class::<PyEpoch>()?;
    Ok(())
}

//! [`Session`]: a model package with its two nets loaded through a backend, ready to run frames.
//! Runner binaries (and stream modes) call [`Session::estimate`] per frame.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, bail};
use sccn_core::colorcode::{ColorCodeMode, ColorCodeSpec};
use sccn_core::contour::{ContourParams, contour_map};
use sccn_core::estimator::{
    Detection, Estimator, EstimatorConfig, FrameResult, MAX_OBJECTS, NoObserver, ObjectConfig,
    Stage, StageObserver, StageTimings, Workspace, WorkspaceLayout,
};
use sccn_core::image::GrayViewMut;
use sccn_core::mask::MaskParams;
use sccn_core::network::Network;
use sccn_core::pnp::{CameraIntrinsics, RansacParams};
use sccn_core::posestage::SurfaceTable;
use serde::Serialize;
use std::sync::Arc;

use crate::backend::{BackendProvider, NetRequest, NetRole};
use crate::camera::Camera;
use crate::imageio::RgbImage;
use crate::instances::{InstanceBuffers, InstancePool, POINT_CAPACITY, PoolInstances};
use crate::package::{ColorCodeModeName, ModelPackage, NetFiles};
use crate::realtime::StdClock;
use crate::realtime::ThreadPlacement;
use crate::surface::{SurfaceGrid, package_surfaces, surface_tables};

/// One pose in a [`FrameReport`].
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PoseReport {
    /// Rotation model -> camera, row-major.
    #[serde(rename = "R")]
    pub r: [f64; 9],
    /// Translation, mm.
    pub t: [f64; 3],
    /// Confidence in [0, 1]: inliers / sampled points.
    pub score: f64,
    /// RANSAC inliers.
    pub inliers: usize,
    /// Sampled correspondences.
    pub points: usize,
    /// RMS reprojection error over the inliers, px.
    pub rms_px: f64,
    /// Box of the instance, px: [x, y, width, height].
    pub box_xywh: [u32; 4],
}

/// A detected instance whose pose could not be computed.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FailedInstance {
    /// Box of the instance, px: [x, y, width, height].
    pub box_xywh: [u32; 4],
    /// Sampled correspondences.
    pub points: usize,
    /// Why no pose (PnP error).
    pub reason: String,
}

/// One object in a [`FrameReport`].
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ObjectReport {
    /// BOP object id.
    pub obj_id: u32,
    /// Name from the package.
    pub name: String,
    /// False when the segmentation found no cell at the seed threshold.
    pub present: bool,
    /// Poses, best score first.
    pub poses: Vec<PoseReport>,
    /// Instances found but without a pose.
    pub failed: Vec<FailedInstance>,
}

/// Everything about one frame: what `estimate --json` writes, one line of a stream.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FrameReport {
    /// Input image, when known.
    pub image: Option<String>,
    /// What ran the nets.
    pub backend: String,
    /// Objects asked for, in package order.
    pub objects: Vec<ObjectReport>,
    /// Milliseconds per stage, pipeline order.
    pub timings_ms: Vec<(String, f64)>,
    /// Wall time of the frame, ms.
    pub total_ms: f64,
    /// Reading and decoding the image file, ms (not part of `total_ms`); set by `estimate`
    /// and `stream`, absent where the frame came from memory.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub load_ms: Option<f64>,
}

fn box_xywh(b: &sccn_core::mask::ObjectBox) -> [u32; 4] {
    [b.x0, b.y0, b.width(), b.height()]
}

/// The owned buffers behind the core's borrowed [`Workspace`].
struct Buffers {
    contour: Vec<u8>,
    seg_input: Vec<f32>,
    seg_output: Vec<f32>,
    probabilities: Vec<f32>,
    mask_scratch: Vec<u8>,
    /// The per-instance ones (the same as an instance thread's).
    instance: InstanceBuffers,
}

impl Buffers {
    fn new(l: &WorkspaceLayout) -> Self {
        Self {
            contour: vec![0; l.contour],
            seg_input: vec![0.0; l.seg_input],
            seg_output: vec![0.0; l.seg_output],
            probabilities: vec![0.0; l.probabilities],
            mask_scratch: vec![0; l.mask_scratch],
            instance: InstanceBuffers::new(l),
        }
    }

    fn workspace<'a>(
        &'a mut self,
        surfaces: &'a [Option<SurfaceTable<'a>>],
    ) -> Workspace<'a, POINT_CAPACITY> {
        let i = &mut self.instance;
        Workspace {
            contour: &mut self.contour,
            seg_input: &mut self.seg_input,
            seg_output: &mut self.seg_output,
            probabilities: &mut self.probabilities,
            mask_scratch: &mut self.mask_scratch,
            cc_input: &mut i.cc_input,
            crop_contour: &mut i.crop_contour,
            cc_output: &mut i.cc_output,
            points: &mut i.points,
            surfaces,
        }
    }
}

/// A loaded package, ready to run frames with backend `P`.
pub struct Session<P: BackendProvider> {
    package: ModelPackage,
    estimator: Estimator<P::Net, P::Net>,
    /// The estimator's configuration, for the per-instance stages run outside it.
    config: EstimatorConfig,
    buffers: Buffers,
    /// The objects' surface grids, package order (empty without `pose_stage.surface_grid`).
    surfaces: Arc<Vec<SurfaceGrid>>,
    backend: String,
    clock: StdClock,
    /// Helper threads for the detections of a frame ([`Session::start_instance_threads`]).
    pool: Option<InstancePool<<P::Net as Network>::Error>>,
}

fn colorcode_spec(o: &crate::package::PackageObject) -> anyhow::Result<ColorCodeSpec> {
    let cc = &o.colorcode;
    let mode = match cc.mode {
        ColorCodeModeName::Standard => ColorCodeMode::Standard,
        ColorCodeModeName::Anisotropic => ColorCodeMode::Anisotropic,
        ColorCodeModeName::SymmetricAnisotropic => ColorCodeMode::SymmetricAnisotropic,
    };
    Ok(ColorCodeSpec {
        mode,
        r_sym: cc.r_sym,
        box_min: cc.box_min,
        box_size: cc.box_size,
        sym_axes: cc.sym_axes,
    })
}

/// The core configuration of a package.
pub fn estimator_config(package: &ModelPackage) -> anyhow::Result<EstimatorConfig> {
    if package.objects.len() > MAX_OBJECTS {
        bail!(
            "package {} has {} objects; the core handles at most {MAX_OBJECTS}",
            package.name,
            package.objects.len()
        );
    }
    if package.point_budget != POINT_CAPACITY {
        bail!(
            "package {}: point_budget {} differs from this runner's compiled budget {POINT_CAPACITY}",
            package.name,
            package.point_budget
        );
    }
    let mut objects = heapless::Vec::new();
    for o in &package.objects {
        let obj = ObjectConfig {
            obj_id: o.obj_id,
            class_index: o.class_index,
            colorcode: colorcode_spec(o)?,
        };
        if objects.push(obj).is_err() {
            bail!("too many objects");
        }
    }
    let r = &package.ransac;
    let ransac = RansacParams {
        threshold_px: r.threshold_px,
        max_iterations: r.max_iterations,
        confidence: r.confidence,
        seed: r.seed,
        ..RansacParams::default()
    };
    Ok(EstimatorConfig {
        image_width: package.image_width,
        image_height: package.image_height,
        seg_downscale: package.seg_downscale,
        crop_size: package.crop_size,
        point_budget: package.point_budget,
        contour: ContourParams {
            threshold: package.contour_threshold,
        },
        mask: MaskParams::default(),
        ransac,
        pose: package.pose_stage.params(),
        max_instances_per_object: package.max_instances_per_object,
        objects,
    })
}

fn load_net<P: BackendProvider>(
    provider: &P,
    role: NetRole,
    files: &NetFiles,
) -> anyhow::Result<P::Net> {
    let req = NetRequest {
        role,
        onnx: &files.onnx,
        onnx_int8: files.onnx_int8.as_deref(),
        input: files.input,
        output: files.output,
    };
    provider
        .load(&req)
        .with_context(|| format!("loading the {role} net"))
}

impl<P: BackendProvider> Session<P> {
    /// Reads `package_dir/manifest.json`, validates it, loads both nets through `provider`.
    pub fn open(provider: &P, package_dir: &Path) -> anyhow::Result<Self> {
        let package = ModelPackage::load(package_dir)?;
        Self::from_package(provider, package)
    }

    /// Loads the nets of an already read package, and builds its surface tables when its
    /// `pose_stage` block sets `surface_grid`.
    pub fn from_package(provider: &P, package: ModelPackage) -> anyhow::Result<Self> {
        let config = estimator_config(&package)?;
        let surfaces = Arc::new(package_surfaces(&package)?);
        let seg = load_net(provider, NetRole::Segmentation, &package.segmentation)?;
        let cc = load_net(provider, NetRole::ColorCode, &package.colorcode)?;
        let backend = format!(
            "{}; seg: {}; cc: {}",
            provider.describe(),
            provider.describe_net(&seg),
            provider.describe_net(&cc)
        );
        let layout = WorkspaceLayout::for_config(&config);
        let estimator = Estimator::new(seg, cc, config.clone())
            .map_err(|e| anyhow::anyhow!("package {}: {e}", package.dir.display()))?;
        Ok(Self {
            package,
            estimator,
            config,
            buffers: Buffers::new(&layout),
            surfaces,
            backend,
            clock: StdClock::default(),
            pool: None,
        })
    }

    /// What a runner does before its first frame when it runs frames on the calling thread:
    /// prepares the process for `placement` (checks its CPUs, locks memory if asked), starts
    /// `threads - 1` instance threads placed after the calling thread
    /// ([`Session::start_instance_threads`]), and places the calling thread as frame thread 0
    /// ([`crate::realtime`]). With the default placement nothing is pinned.
    pub fn start_placed(
        &mut self,
        provider: &P,
        threads: usize,
        placement: &ThreadPlacement,
    ) -> anyhow::Result<()>
    where
        P::Net: Send + 'static,
    {
        placement.prepare_process()?;
        self.start_instance_threads(provider, threads, placement, 1)?;
        placement.apply_to_current_thread(0)?;
        Ok(())
    }

    /// Runs the detections of a frame on `threads` threads in all (the frame's own and
    /// `threads - 1` helpers, each with its own colour-code net loaded through `provider`):
    /// [`Session::run_frame`] and [`Session::estimate`] then use them, with the same bits as one
    /// thread. Each helper runs its net once here (warm-up). 1 stops the helpers. Use
    /// `--threads 1` nets with it (one core per thread). Each helper is placed on its own thread
    /// before its first job as frame thread `first_index`, `first_index + 1`, ... of `placement`
    /// (CPU pinning, real-time priority: [`crate::realtime`]); the frame's thread places itself.
    pub fn start_instance_threads(
        &mut self,
        provider: &P,
        threads: usize,
        placement: &ThreadPlacement,
        first_index: usize,
    ) -> anyhow::Result<()>
    where
        P::Net: Send + 'static,
    {
        if threads == 0 {
            bail!("instance threads must be at least 1");
        }
        // Stop the old helpers first (their nets are freed before new ones load).
        self.pool = None;
        if threads == 1 {
            return Ok(());
        }
        let mut nets = Vec::with_capacity(threads - 1);
        for _ in 1..threads {
            nets.push(load_net(
                provider,
                NetRole::ColorCode,
                &self.package.colorcode,
            )?);
        }
        let mut pool = InstancePool::start_placed(nets, &self.config, placement, first_index)
            .context("cannot start the instance threads")?;
        pool.warm_up().map_err(|e| anyhow::anyhow!("{e}"))?;
        self.pool = Some(pool);
        Ok(())
    }

    /// Threads that run a frame's detections (1: the frame's own only).
    pub fn instance_threads(&self) -> usize {
        1 + self.pool.as_ref().map_or(0, InstancePool::helpers)
    }

    /// The package.
    pub fn package(&self) -> &ModelPackage {
        &self.package
    }

    /// What runs the nets.
    pub fn backend(&self) -> &str {
        &self.backend
    }

    /// Runs the full pipeline `n` times on a grey frame (engine builds, caches, page faults).
    pub fn warm_up(&mut self, n: usize) -> anyhow::Result<()> {
        let mut img = RgbImage::new(self.package.image_width, self.package.image_height);
        img.data.fill(128);
        for _ in 0..n {
            self.run_frame(&img, &Camera::LMO, None)?;
        }
        Ok(())
    }

    /// Checks that the image has the package's size.
    pub fn check_image(&self, rgb: &RgbImage) -> anyhow::Result<()> {
        let (w, h) = (self.package.image_width, self.package.image_height);
        if (rgb.width, rgb.height) != (w, h) {
            bail!(
                "image is {}x{}, package {} expects {w}x{h}",
                rgb.width,
                rgb.height,
                self.package.name
            );
        }
        Ok(())
    }

    /// The checked image view and intrinsics of a frame (the object ids are the core's to check).
    fn frame_inputs<'i>(
        &self,
        rgb: &'i RgbImage,
        camera: &Camera,
    ) -> anyhow::Result<(sccn_core::image::Rgb8View<'i>, CameraIntrinsics)> {
        self.check_image(rgb)?;
        let view = rgb.view().map_err(|e| anyhow::anyhow!("image: {e}"))?;
        Ok((view, camera.intrinsics))
    }

    /// Runs one frame through the core's pipeline ([`Estimator::frame_with`]), its detections on
    /// the instance threads when they are started ([`Session::start_instance_threads`]) and the
    /// frame has more than one, unless `observer` looks at the crops
    /// ([`StageObserver::observes_crops`]: then all on this thread, so that it sees them). The
    /// same result either way, bit for bit. The per-instance stages' timings are summed over
    /// the detections (over threads too: their sum can exceed the frame's wall time).
    ///
    /// For a latency-bound loop, run a few frames first on the thread that will run the stream:
    /// a thread's first frames are slower (the backend's per-thread scratch buffers and the
    /// thread's malloc arena are made then; the first timed frame of `sccn bench` was 1.6x the
    /// median when it warmed up on another thread).
    pub fn run_frame_observed<O: StageObserver>(
        &mut self,
        rgb: &RgbImage,
        camera: &Camera,
        objects: Option<&[u32]>,
        observer: &mut O,
    ) -> anyhow::Result<FrameResult> {
        let (view, k) = self.frame_inputs(rgb, camera)?;
        let tables = surface_tables(&self.surfaces);
        let mut ws = self
            .buffers
            .workspace(&tables[..self.surfaces.len().min(MAX_OBJECTS)]);
        let result = match self.pool.as_mut() {
            Some(pool) if !observer.observes_crops() => {
                let mut runner = PoolInstances::new(pool, &self.surfaces);
                self.estimator.frame_with(
                    &view,
                    &k,
                    objects,
                    &mut ws,
                    &mut self.clock,
                    observer,
                    &mut runner,
                )
            }
            _ => self.estimator.frame_observed(
                &view,
                &k,
                objects,
                &mut ws,
                &mut self.clock,
                observer,
            ),
        };
        result.map_err(|e| anyhow::anyhow!("{e}"))
    }

    /// [`Session::run_frame_observed`] without an observer.
    pub fn run_frame(
        &mut self,
        rgb: &RgbImage,
        camera: &Camera,
        objects: Option<&[u32]>,
    ) -> anyhow::Result<FrameResult> {
        self.run_frame_observed(rgb, camera, objects, &mut NoObserver)
    }

    /// The colour-code stage on given boxes (the diagnostics' ground-truth boxes): stages 1-4 of
    /// the frame for the boxes' objects (contours, segmentation net, probabilities), then, for
    /// each `(obj_id, box)`, the crop the pipeline makes of that box, the colour-code net,
    /// sampling and pose, serially. `planes` ((K+1) planes at the segmentation size, as
    /// [`Session::last_probabilities`]) replaces the net's probabilities in the crops when given.
    /// One detection per box, in order.
    pub fn estimate_boxes(
        &mut self,
        rgb: &RgbImage,
        camera: &Camera,
        boxes: &[(u32, sccn_core::mask::ObjectBox)],
        planes: Option<&[f32]>,
    ) -> anyhow::Result<Vec<Detection>> {
        let mut ids: Vec<u32> = boxes.iter().map(|b| b.0).collect();
        ids.sort_unstable();
        ids.dedup();
        if ids.is_empty() {
            return Ok(Vec::new());
        }
        let (view, k) = self.frame_inputs(rgb, camera)?;
        let tables = surface_tables(&self.surfaces);
        let mut ws = self
            .buffers
            .workspace(&tables[..self.surfaces.len().min(MAX_OBJECTS)]);
        self.estimator
            .find_instances(&view, Some(&ids), &mut ws, &mut self.clock, &mut NoObserver)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        if let Some(p) = planes {
            if p.len() != ws.probabilities.len() {
                bail!(
                    "probability planes hold {} values, the package's segmentation {}",
                    p.len(),
                    ws.probabilities.len()
                );
            }
            ws.probabilities.copy_from_slice(p);
        }
        let (frame, mut iws) = ws.split();
        let mut timings = StageTimings::default();
        let mut out = Vec::with_capacity(boxes.len());
        for (obj_id, bbox) in boxes {
            let object = self
                .config
                .objects
                .iter()
                .position(|o| o.obj_id == *obj_id)
                .ok_or_else(|| anyhow::anyhow!("object {obj_id} is not in the package"))?;
            let inst = sccn_core::estimator::FoundInstance {
                object,
                instance: 0,
                bbox: *bbox,
            };
            let transform = self
                .estimator
                .crop_instance(
                    &view,
                    &frame,
                    &inst,
                    &mut iws,
                    &mut self.clock,
                    &mut timings,
                )
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let (_, cc) = self.estimator.networks_mut();
            let det = sccn_core::estimator::estimate_instance::<
                core::convert::Infallible,
                _,
                POINT_CAPACITY,
                _,
                _,
            >(
                cc,
                &self.config,
                &inst,
                &transform,
                &mut iws,
                &k,
                &mut self.clock,
                &mut NoObserver,
                &mut timings,
            )
            .map_err(|e| anyhow::anyhow!("{e}"))?;
            out.push(det);
        }
        Ok(out)
    }

    /// The contour map of the last frame (0/1, image size).
    pub fn last_contours(&self) -> &[u8] {
        &self.buffers.contour
    }

    /// The segmentation probabilities of the last frame ((K+1) planes at the seg size).
    pub fn last_probabilities(&self) -> &[f32] {
        &self.buffers.probabilities
    }

    /// One frame: runs the pipeline and turns the core's result into a [`FrameReport`].
    pub fn estimate(
        &mut self,
        rgb: &RgbImage,
        camera: &Camera,
        objects: Option<&[u32]>,
    ) -> anyhow::Result<FrameReport> {
        let start = Instant::now();
        let result = self.run_frame(rgb, camera, objects)?;
        let total_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(self.report(&result, objects, total_ms))
    }

    /// Builds the report of a core result.
    pub fn report(
        &self,
        result: &FrameResult,
        objects: Option<&[u32]>,
        total_ms: f64,
    ) -> FrameReport {
        let mut out = Vec::new();
        for o in &self.package.objects {
            if objects.is_some_and(|ids| !ids.contains(&o.obj_id)) {
                continue;
            }
            let dets: Vec<&Detection> = result
                .detections
                .iter()
                .filter(|d| d.obj_id == o.obj_id)
                .collect();
            let mut poses = Vec::new();
            let mut failed = Vec::new();
            for d in &dets {
                match &d.pose {
                    Ok(p) => poses.push(PoseReport {
                        r: [
                            p.rotation[0][0],
                            p.rotation[0][1],
                            p.rotation[0][2],
                            p.rotation[1][0],
                            p.rotation[1][1],
                            p.rotation[1][2],
                            p.rotation[2][0],
                            p.rotation[2][1],
                            p.rotation[2][2],
                        ],
                        t: p.translation_mm,
                        score: d.score(),
                        inliers: p.inliers,
                        points: d.points,
                        rms_px: p.rms_px,
                        box_xywh: box_xywh(&d.bbox),
                    }),
                    Err(e) => failed.push(FailedInstance {
                        box_xywh: box_xywh(&d.bbox),
                        points: d.points,
                        reason: e.to_string(),
                    }),
                }
            }
            poses.sort_by(|a, b| b.score.total_cmp(&a.score));
            out.push(ObjectReport {
                obj_id: o.obj_id,
                name: o.name.clone(),
                present: !dets.is_empty(),
                poses,
                failed,
            });
        }
        FrameReport {
            image: None,
            backend: self.backend.clone(),
            objects: out,
            timings_ms: Stage::ALL
                .iter()
                .map(|s| (s.name().to_string(), result.timings.get(*s) as f64 / 1e6))
                .collect(),
            total_ms,
            load_ms: None,
        }
    }
}

/// Parses nothing: checks the `--objects` list against the package (unknown id: error listing
/// the known ones).
pub fn check_objects(
    package: &crate::package::ModelPackage,
    objects: Option<&[u32]>,
) -> anyhow::Result<()> {
    if let Some(ids) = objects {
        if ids.is_empty() {
            bail!("--objects is empty");
        }
        for id in ids {
            if package.object(*id).is_none() {
                let known: Vec<String> = package
                    .objects
                    .iter()
                    .map(|o| format!("{} ({})", o.obj_id, o.name))
                    .collect();
                bail!(
                    "unknown object id {id}: package {} has {}",
                    package.name,
                    known.join(", ")
                );
            }
        }
    }
    Ok(())
}

/// The contour map of `image` at `threshold` as a 0/1 buffer (width x height).
pub fn contour_buffer(image: &RgbImage, threshold: u32) -> anyhow::Result<Vec<u8>> {
    let view = image.view().context("image buffer")?;
    let mut map = vec![0u8; image.width * image.height];
    let mut out = GrayViewMut::packed(&mut map, image.width, image.height)
        .map_err(|e| anyhow::anyhow!("contour buffer: {e}"))?;
    contour_map(&view, &ContourParams { threshold }, &mut out)
        .map_err(|e| anyhow::anyhow!("contour stage: {e}"))?;
    Ok(map)
}

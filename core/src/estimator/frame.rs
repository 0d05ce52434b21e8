//! The frame driver: [`Estimator`] runs the stages in order ([`Estimator::find_instances`], then
//! per instance [`Estimator::crop_instance`] and [`estimate_instance`], the latter through an
//! [`InstanceRunner`]) and returns a [`FrameResult`] of [`Detection`]s.

use super::timing::Timer;
use super::{
    Clock, ConfigError, CropObservation, CroppedInstance, EstimatorConfig, EstimatorError,
    FrameBuffers, InstanceRunner, InstanceWorkspace, MAX_DETECTIONS, MAX_INSTANCES, MAX_OBJECTS,
    NetKind, NoObserver, SerialInstances, Stage, StageObserver, StageTimings, Workspace,
    WorkspaceLayout,
};
use crate::contour::contour_map;
use crate::crop::{CropParams, CropSources, CropTransform, crop_for_colorcode};
use crate::image::{GrayViewMut, PlanarF32View, PlanarF32ViewMut, Rgb8View};
use crate::mask::{CellGeometry, ClassScores, ObjectBox, ObjectInstance, object_mask};
use crate::network::Network;
use crate::pnp::{CameraIntrinsics, PnpError, PoseEstimate};
use crate::posestage::{sample_codes, solve_pose};
use crate::seg::{SegInputError, segmentation_input, softmax_probabilities};

/// One detected instance of an object, with its pose or why it has none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// BOP object id.
    pub obj_id: u32,
    /// Segmentation channel of the object.
    pub class_index: usize,
    /// Instance number within the object, 0-based (raster order of the mask components).
    pub instance: usize,
    /// Box of the instance, image px.
    pub bbox: ObjectBox,
    /// Sampled correspondences.
    pub points: usize,
    /// The pose (best of the 2^|A| sign conventions), or the PnP error.
    pub pose: Result<PoseEstimate, PnpError>,
    /// Sign flips of the winning decoding: bit i set = symmetry channel i negated.
    pub sign_flips: u8,
}

impl Detection {
    /// Confidence in [0, 1]: RANSAC inliers / sampled points (0 without a pose).
    pub fn score(&self) -> f64 {
        match &self.pose {
            Ok(p) if self.points > 0 => p.inliers as f64 / self.points as f64,
            _ => 0.0,
        }
    }
}

/// Everything one frame found.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameResult {
    /// Detections, in object (config) order then instance order.
    pub detections: heapless::Vec<Detection, MAX_DETECTIONS>,
    /// Objects asked for but absent (no cell at the seed threshold).
    pub absent: heapless::Vec<u32, MAX_OBJECTS>,
    /// Instances beyond [`EstimatorConfig::max_instances_per_object`] or [`MAX_INSTANCES`] per
    /// object, or beyond [`MAX_DETECTIONS`] per frame, dropped.
    pub dropped_instances: usize,
    /// Contour pixels of the frame.
    pub contour_pixels: usize,
    /// Time per stage.
    pub timings: StageTimings,
}

/// The whole pipeline over two backends (segmentation `Seg`, colour code `Cc`).
pub struct Estimator<Seg: Network, Cc: Network> {
    seg: Seg,
    cc: Cc,
    config: EstimatorConfig,
    layout: WorkspaceLayout,
}

impl<Seg: Network, Cc: Network> Estimator<Seg, Cc> {
    /// Checks the configuration and the nets' shapes against it.
    pub fn new(
        seg: Seg,
        cc: Cc,
        config: EstimatorConfig,
    ) -> Result<Self, EstimatorError<Seg::Error, Cc::Error>> {
        config.validate().map_err(EstimatorError::Config)?;
        let [si, so, ci, co] = config.shapes();
        let checks = [
            (NetKind::Segmentation, "input", si, seg.input_shape()),
            (NetKind::Segmentation, "output", so, seg.output_shape()),
            (NetKind::ColorCode, "input", ci, cc.input_shape()),
            (NetKind::ColorCode, "output", co, cc.output_shape()),
        ];
        for (net, which, expected, actual) in checks {
            if expected != actual {
                return Err(EstimatorError::NetShape {
                    net,
                    which,
                    expected,
                    actual,
                });
            }
        }
        let layout = WorkspaceLayout::for_config(&config);
        Ok(Self {
            seg,
            cc,
            config,
            layout,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// The buffer lengths a [`Workspace`] needs.
    pub fn layout(&self) -> WorkspaceLayout {
        self.layout
    }

    /// The two nets (e.g. to warm them up).
    pub fn networks_mut(&mut self) -> (&mut Seg, &mut Cc) {
        (&mut self.seg, &mut self.cc)
    }

    /// Runs one frame; `objects` selects BOP ids (`None`: all configured objects).
    pub fn frame<const N: usize, C: Clock>(
        &mut self,
        rgb: &Rgb8View<'_>,
        camera: &CameraIntrinsics,
        objects: Option<&[u32]>,
        ws: &mut Workspace<'_, N>,
        clock: &mut C,
    ) -> Result<FrameResult, EstimatorError<Seg::Error, Cc::Error>> {
        self.frame_observed(rgb, camera, objects, ws, clock, &mut NoObserver)
    }

    /// [`Estimator::frame`] with an observer of the intermediate stages. The pipeline, in order:
    /// [`Estimator::find_instances`], then [`Estimator::crop_instance`] and [`estimate_instance`]
    /// for each instance found, serially ([`SerialInstances`] over the workspace's own instance
    /// buffers).
    pub fn frame_observed<const N: usize, C: Clock, O: StageObserver>(
        &mut self,
        rgb: &Rgb8View<'_>,
        camera: &CameraIntrinsics,
        objects: Option<&[u32]>,
        ws: &mut Workspace<'_, N>,
        clock: &mut C,
        observer: &mut O,
    ) -> Result<FrameResult, EstimatorError<Seg::Error, Cc::Error>> {
        let found = self.find_instances(rgb, objects, ws, clock, observer)?;
        let (frame, mut iws) = ws.split();
        let mut serial = SerialInstances::new(&mut iws);
        self.run_instances(rgb, camera, found, &frame, clock, observer, &mut serial)
    }

    /// [`Estimator::frame_observed`] with the per-instance stages (6-8) run by `runner`, e.g. on
    /// several threads with colour-code nets of their own: the same stages in the same order,
    /// the same result bit for bit. The instances are cropped into the runner's workspaces (the
    /// workspace's own instance buffers are not used); `observer` sees stages 1-4, and the
    /// instances the runner runs at once.
    #[allow(clippy::too_many_arguments)]
    pub fn frame_with<const N: usize, C: Clock, O: StageObserver, R: InstanceRunner<Cc, N>>(
        &mut self,
        rgb: &Rgb8View<'_>,
        camera: &CameraIntrinsics,
        objects: Option<&[u32]>,
        ws: &mut Workspace<'_, N>,
        clock: &mut C,
        observer: &mut O,
        runner: &mut R,
    ) -> Result<FrameResult, EstimatorError<Seg::Error, Cc::Error>> {
        let found = self.find_instances(rgb, objects, ws, clock, observer)?;
        let (frame, _) = ws.split();
        self.run_instances(rgb, camera, found, &frame, clock, observer, runner)
    }

    /// Stages 5-8 of the instances `find_instances` found: each cropped here (in frame order)
    /// and handed to `runner`, then the detections in frame order. The frame's error is the
    /// first in frame order (a failing crop stops the hand-over; instances handed over before it
    /// still come back first).
    #[allow(clippy::too_many_arguments)]
    fn run_instances<const N: usize, C: Clock, O: StageObserver, R: InstanceRunner<Cc, N>>(
        &mut self,
        rgb: &Rgb8View<'_>,
        camera: &CameraIntrinsics,
        found: FrameInstances,
        frame: &FrameBuffers<'_>,
        clock: &mut C,
        observer: &mut O,
        runner: &mut R,
    ) -> Result<FrameResult, EstimatorError<Seg::Error, Cc::Error>> {
        let mut result = found.result;
        runner.begin(found.instances.len());
        let mut crop_error = None;
        for (slot, inst) in found.instances.iter().enumerate() {
            let mut timings = StageTimings::default();
            let cropped = {
                let mut iws = runner.workspace(slot);
                self.crop_instance(rgb, frame, inst, &mut iws, clock, &mut timings)
            };
            let transform = match cropped {
                Ok(t) => t,
                Err(e) => {
                    crop_error = Some(e);
                    break;
                }
            };
            let job = CroppedInstance {
                slot,
                instance: *inst,
                transform,
                camera: *camera,
                timings,
            };
            if !runner.submit(&mut self.cc, &self.config, clock, observer, job) {
                break;
            }
        }
        let mut first_error = None;
        runner.collect(&mut self.cc, &self.config, clock, |o| {
            for (a, b) in result.timings.ns.iter_mut().zip(o.timings.ns) {
                *a = a.saturating_add(b);
            }
            match o.result {
                // Capacity: at most MAX_DETECTIONS instances.
                Ok(d) => {
                    let _ = result.detections.push(d);
                }
                Err(e) => {
                    if first_error.is_none() {
                        first_error = Some(e.into_frame_error());
                    }
                }
            }
        });
        match first_error.or(crop_error) {
            Some(e) => Err(e),
            None => Ok(result),
        }
    }

    /// Stages 1-4 of a frame (SPEC 1-3): contours, segmentation input and net, probabilities,
    /// then mask and box of every selected object. The returned result has no detections yet
    /// (its absent objects, dropped instances, contour pixels and timings of these stages are
    /// final); the workspace keeps the contour map and the probabilities for the crops.
    pub fn find_instances<const N: usize, C: Clock, O: StageObserver>(
        &mut self,
        rgb: &Rgb8View<'_>,
        objects: Option<&[u32]>,
        ws: &mut Workspace<'_, N>,
        clock: &mut C,
        observer: &mut O,
    ) -> Result<FrameInstances, EstimatorError<Seg::Error, Cc::Error>> {
        let cfg = &self.config;
        let (w, h) = (cfg.image_width, cfg.image_height);
        if rgb.size() != (w, h) {
            return Err(EstimatorError::ImageSize {
                expected: (w, h),
                actual: rgb.size(),
            });
        }
        // The sampler's budget is the workspace's compile-time N.
        if cfg.point_budget != N {
            return Err(EstimatorError::Config(ConfigError::PointBudget(
                cfg.point_budget,
            )));
        }
        ws.check(&self.layout).map_err(EstimatorError::Workspace)?;
        if let Some(ids) = objects {
            for id in ids {
                if !cfg.objects.iter().any(|o| o.obj_id == *id) {
                    return Err(EstimatorError::UnknownObject(*id));
                }
            }
        }
        let mut t = StageTimings::default();
        let mut timer = Timer::new(clock);
        let mut result = FrameResult {
            detections: heapless::Vec::new(),
            absent: heapless::Vec::new(),
            dropped_instances: 0,
            contour_pixels: 0,
            timings: t,
        };
        let k = cfg.num_objects();
        let (sw, sh) = cfg.seg_size();
        let d = cfg.seg_downscale;

        // 1. Contours of the full-resolution image (SPEC 1).
        let mut contour = GrayViewMut::packed(ws.contour, w, h).map_err(EstimatorError::Image)?;
        result.contour_pixels =
            contour_map(rgb, &cfg.contour, &mut contour).map_err(EstimatorError::Contour)?;
        timer.mark(&mut t, Stage::Contours);

        // 2. Segmentation input: RGB averaged, contour max-pooled over d x d blocks.
        segmentation_input(rgb, &contour.as_view(), d, ws.seg_input).map_err(|e| match e {
            SegInputError::Downscale(d) => EstimatorError::Config(ConfigError::Downscale(d)),
            SegInputError::Image(e) => EstimatorError::Image(e),
        })?;
        timer.mark(&mut t, Stage::SegInput);

        // 3. Segmentation net (SPEC 2).
        self.seg
            .run(ws.seg_input, ws.seg_output)
            .map_err(EstimatorError::Segmentation)?;
        timer.mark(&mut t, Stage::Segmentation);

        // 4. Probabilities, then mask and boxes per object (SPEC 3).
        let logits =
            PlanarF32View::packed(ws.seg_output, k + 1, sw, sh).map_err(EstimatorError::Image)?;
        {
            let mut probs = PlanarF32ViewMut::packed(ws.probabilities, k + 1, sw, sh)
                .map_err(EstimatorError::Image)?;
            softmax_probabilities(&logits, &mut probs).map_err(EstimatorError::Mask)?;
        }
        let probs = PlanarF32View::packed(ws.probabilities, k + 1, sw, sh)
            .map_err(EstimatorError::Image)?;
        observer.segmentation(&probs);
        let geometry = CellGeometry::new(w, h, d).map_err(EstimatorError::Mask)?;
        // Boxes of every selected object first (one mask pass each), then the per-detection
        // stages, so the timings of the two phases stay apart.
        let mut found: heapless::Vec<FoundInstance, MAX_DETECTIONS> = heapless::Vec::new();
        for (oi, obj) in cfg.objects.iter().enumerate() {
            if objects.is_some_and(|ids| !ids.contains(&obj.obj_id)) {
                continue;
            }
            // The probabilities are computed once above (the crops need them); thresholding them
            // costs no exponentials, where the logit form costs one or more per pixel and object.
            let scores = ClassScores::Probability {
                planes: probs,
                channel: obj.class_index,
            };
            let mask = object_mask::<MAX_INSTANCES>(&scores, &geometry, &cfg.mask, ws.mask_scratch)
                .map_err(EstimatorError::Mask)?;
            observer.mask(obj.obj_id, &mask.grid);
            result.dropped_instances += mask.dropped_instances;
            if mask.instances.is_empty() {
                // Absent: a result. Capacity equals MAX_OBJECTS >= configured objects.
                let _ = result.absent.push(obj.obj_id);
                continue;
            }
            let keep = kept_instances(&mask.instances, cfg.max_instances_per_object);
            for (ii, inst) in mask.instances.iter().enumerate() {
                let f = FoundInstance {
                    object: oi,
                    instance: ii,
                    bbox: inst.bbox,
                };
                // over the per-object limit, or past the frame's capacity: dropped
                if keep & (1 << ii) == 0 || found.push(f).is_err() {
                    result.dropped_instances += 1;
                }
            }
        }
        timer.mark(&mut t, Stage::Mask);
        result.timings = t;
        Ok(FrameInstances {
            instances: found,
            result,
        })
    }

    /// Stage 5 of one instance (SPEC 4): crops RGB (`rgb`, the image given to
    /// [`Estimator::find_instances`]), contour and probabilities of the frame that it left in
    /// `frame` to S x S, the colour-code net's input, into `iws`. Adds its time to `timings`;
    /// returns the crop -> image transform.
    #[allow(clippy::too_many_arguments)]
    pub fn crop_instance<const N: usize, C: Clock>(
        &self,
        rgb: &Rgb8View<'_>,
        frame: &FrameBuffers<'_>,
        instance: &FoundInstance,
        iws: &mut InstanceWorkspace<'_, N>,
        clock: &mut C,
        timings: &mut StageTimings,
    ) -> Result<CropTransform, EstimatorError<Seg::Error, Cc::Error>> {
        let cfg = &self.config;
        let mut timer = Timer::new(clock);
        iws.check(&self.layout).map_err(EstimatorError::Workspace)?;
        let obj = cfg
            .objects
            .get(instance.object)
            .ok_or(EstimatorError::InstanceObject(instance.object))?;
        let (w, h) = (cfg.image_width, cfg.image_height);
        let (sw, sh) = cfg.seg_size();
        let k = cfg.num_objects();
        let contour =
            crate::image::GrayView::packed(frame.contour, w, h).map_err(EstimatorError::Image)?;
        let probs = PlanarF32View::packed(frame.probabilities, k + 1, sw, sh)
            .map_err(EstimatorError::Image)?;
        let sources = CropSources {
            rgb: *rgb,
            contour,
            probabilities: probs,
            prob_downscale: cfg.seg_downscale,
            target: obj.class_index,
            objects: if k > 1 { &CLASS_PLANES[1..=k] } else { &[] },
        };
        let s = cfg.crop_size;
        let mut tensor = PlanarF32ViewMut::packed(iws.cc_input, cfg.cc_input_channels(), s, s)
            .map_err(EstimatorError::Image)?;
        let mut crop_contour =
            GrayViewMut::packed(iws.crop_contour, s, s).map_err(EstimatorError::Image)?;
        let transform = crop_for_colorcode(
            &sources,
            &instance.bbox,
            &CropParams { size: s },
            &mut tensor,
            Some(&mut crop_contour),
            None,
        )
        .map_err(EstimatorError::Crop)?;
        timer.mark(timings, Stage::Crop);
        Ok(transform)
    }
}

/// One instance the mask stage found (input of the per-detection stages).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FoundInstance {
    /// Index of the object in [`EstimatorConfig::objects`].
    pub object: usize,
    /// Instance number within the object, 0-based (raster order of the mask components).
    pub instance: usize,
    /// Box of the instance, image px.
    pub bbox: ObjectBox,
}

/// What [`Estimator::find_instances`] returns: the instances to estimate, in object (config)
/// order then instance order, and the frame's result so far (no detections yet).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameInstances {
    /// The instances, at most [`MAX_DETECTIONS`].
    pub instances: heapless::Vec<FoundInstance, MAX_DETECTIONS>,
    /// Absent objects, dropped instances, contour pixels and the timings of stages 1-4.
    pub result: FrameResult,
}

/// Stages 6-8 of one instance cropped by [`Estimator::crop_instance`] into `iws`: the
/// colour-code net (SPEC 5), sparse sampling (SPEC 7), decoding with each sign convention
/// (SPEC 6) and RANSAC-EPnP (SPEC 8). A free function over its own net so that several
/// threads, each with a net and an [`InstanceWorkspace`], can run the instances of one frame:
/// the result depends only on the crop, so it has the same bits on any thread. Adds its times
/// to `timings`. `SE` is the caller's segmentation error type (unused here).
#[allow(clippy::too_many_arguments)]
pub fn estimate_instance<SE, Cc: Network, const N: usize, C: Clock, O: StageObserver>(
    cc: &mut Cc,
    config: &EstimatorConfig,
    instance: &FoundInstance,
    transform: &CropTransform,
    iws: &mut InstanceWorkspace<'_, N>,
    camera: &CameraIntrinsics,
    clock: &mut C,
    observer: &mut O,
    timings: &mut StageTimings,
) -> Result<Detection, EstimatorError<SE, Cc::Error>> {
    let mut timer = Timer::new(clock);
    if config.point_budget != N {
        return Err(EstimatorError::Config(ConfigError::PointBudget(
            config.point_budget,
        )));
    }
    iws.check(&WorkspaceLayout::for_config(config))
        .map_err(EstimatorError::Workspace)?;
    let obj = config
        .objects
        .get(instance.object)
        .ok_or(EstimatorError::InstanceObject(instance.object))?;
    let g = config.pose.surface_grid;
    let surface = if g == 0 {
        None
    } else {
        match iws.surfaces.get(instance.object).copied().flatten() {
            Some(t) if t.side() == g => Some(t),
            other => {
                return Err(EstimatorError::SurfaceTable {
                    obj_id: obj.obj_id,
                    expected_side: g,
                    side: other.map(|t| t.side()),
                });
            }
        }
    };
    // 6. Colour-code net (SPEC 5).
    cc.run(iws.cc_input, iws.cc_output)
        .map_err(EstimatorError::ColorCodeNet)?;
    timer.mark(timings, Stage::ColorCode);

    // 7. Sparse sampling of contour AND on-object pixels (SPEC 7), to image px.
    let s = config.crop_size;
    let cc_in = PlanarF32View::packed(iws.cc_input, config.cc_input_channels(), s, s)
        .map_err(EstimatorError::Image)?;
    let cc_out = PlanarF32View::packed(iws.cc_output, 6, s, s).map_err(EstimatorError::Image)?;
    let crop_contour =
        crate::image::GrayView::packed(iws.crop_contour, s, s).map_err(EstimatorError::Image)?;
    let n = sample_codes(
        &cc_out,
        &crop_contour,
        transform,
        &obj.colorcode,
        &config.pose,
        iws.points,
    )
    .map_err(EstimatorError::Sampling)?;
    timer.mark(timings, Stage::Sampling);
    observer.crop(&CropObservation {
        obj_id: obj.obj_id,
        instance: instance.instance,
        bbox: instance.bbox,
        cc_input: cc_in,
        cc_output: cc_out,
        points_crop_px: &iws.points.crop_px[..n],
        points_image_px: &iws.points.image_px[..n],
    });

    // 8. Decode with each sign convention of the symmetric axes (SPEC 6), RANSAC-EPnP on each
    // (SPEC 8), keep the best.
    let (pose, sign_flips) = solve_pose(
        &obj.colorcode,
        &config.pose,
        iws.points,
        n,
        camera,
        &config.ransac,
        transform,
        surface.as_ref(),
    );
    timer.mark(timings, Stage::Pose);
    Ok(Detection {
        obj_id: obj.obj_id,
        class_index: obj.class_index,
        instance: instance.instance,
        bbox: instance.bbox,
        points: n,
        pose,
        sign_flips,
    })
}

/// Bit set of the instances to keep (bit i = instance i): the `max` largest by (high cells,
/// cells), ties to the earlier one in raster order; all of them when `max` is 0 or not less
/// than their number.
fn kept_instances(instances: &[ObjectInstance], max: usize) -> u64 {
    let n = instances.len().min(64);
    let all = if n == 64 { u64::MAX } else { (1u64 << n) - 1 };
    if max == 0 || max >= n {
        return all;
    }
    let mut keep = 0u64;
    for _ in 0..max {
        let mut best: Option<usize> = None;
        for (i, inst) in instances.iter().enumerate().take(n) {
            if keep & (1 << i) != 0 {
                continue;
            }
            let better = match best {
                None => true,
                Some(b) => {
                    (inst.high_cells, inst.cells) > (instances[b].high_cells, instances[b].cells)
                }
            };
            if better {
                best = Some(i);
            }
        }
        if let Some(b) = best {
            keep |= 1 << b;
        }
    }
    keep
}

/// Probability planes of the classes 1..=K, in order (the multi-object colour-code input).
const CLASS_PLANES: [usize; MAX_OBJECTS + 1] = {
    let mut a = [0usize; MAX_OBJECTS + 1];
    let mut i = 0;
    while i <= MAX_OBJECTS {
        a[i] = i;
        i += 1;
    }
    a
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_limit_keeps_the_largest_in_raster_order_ties() {
        let inst = |high, cells| ObjectInstance {
            bbox: ObjectBox {
                x0: 0,
                y0: 0,
                x1: 8,
                y1: 8,
            },
            cells,
            high_cells: high,
        };
        let v = [inst(2, 10), inst(5, 6), inst(5, 9), inst(1, 40)];
        assert_eq!(kept_instances(&v, 0), 0b1111);
        assert_eq!(kept_instances(&v, 4), 0b1111);
        assert_eq!(kept_instances(&v, 9), 0b1111);
        assert_eq!(kept_instances(&v, 1), 0b0100); // (5, 9) beats (5, 6)
        assert_eq!(kept_instances(&v, 2), 0b0110);
        assert_eq!(kept_instances(&v, 3), 0b0111);
        let tie = [inst(3, 3), inst(3, 3)];
        assert_eq!(kept_instances(&tie, 1), 0b01);
        assert_eq!(kept_instances(&[], 1), 0);
    }
}

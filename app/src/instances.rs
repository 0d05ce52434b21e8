//! [`InstancePool`]: the per-instance stages of one frame (colour-code net, sampling, decoding,
//! RANSAC-EPnP) on helper threads, so that a frame with several detections uses several cores.
//!
//! The pool plugs into the core's frame as an [`InstanceRunner`] (`PoolInstances`, through
//! [`sccn_core::estimator::Estimator::frame_with`]): the core runs stages 1-4 on the frame's
//! thread and crops every instance there (cheap: the crops read the frame's buffers), then
//! hands the crops to the pool, which puts them in a queue; each helper thread owns a loaded
//! colour-code net and takes the next crop when it is free, the frame's thread takes crops too
//! with the estimator's own net. A crop's result depends only on the crop
//! ([`sccn_core::estimator::estimate_instance`]), so the detections have the same bits as the
//! serial pipeline whichever thread ran them; they are put back in the serial order.
//!
//! The helpers are persistent (tract keeps per-thread scratch buffers; a thread per frame would
//! make them anew every frame) and stop when the pool is dropped. Job buffers are reused from
//! frame to frame (a job moves by value: its tensors and points are on the heap).

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, mpsc};
use std::thread::JoinHandle;

use core::convert::Infallible;

use sccn_core::crop::CropTransform;
use sccn_core::estimator::{
    Clock, CroppedInstance, Detection, EstimatorConfig, EstimatorError, FoundInstance,
    InstanceOutcome, InstanceRunner, InstanceThreadFault, InstanceWorkspace, NoObserver,
    PointBuffers, StageObserver, StageTimings, WorkspaceLayout, estimate_instance,
};
use sccn_core::network::Network;
use sccn_core::pnp::CameraIntrinsics;
use sccn_core::posestage::SurfaceTable;

use crate::realtime::StdClock;
use crate::realtime::ThreadPlacement;
use crate::surface::{SurfaceGrid, surface_tables};

/// Correspondence capacity of the pipeline (the core's const generic N, the sampler's budget);
/// a package's `point_budget` must equal it.
pub const POINT_CAPACITY: usize = 1000;

/// The owned buffers of one instance's stages.
pub(crate) struct InstanceBuffers {
    pub(crate) cc_input: Vec<f32>,
    pub(crate) crop_contour: Vec<u8>,
    pub(crate) cc_output: Vec<f32>,
    pub(crate) points: Box<PointBuffers<POINT_CAPACITY>>,
}

impl InstanceBuffers {
    pub(crate) fn new(l: &WorkspaceLayout) -> Self {
        Self {
            cc_input: vec![0.0; l.cc_input],
            crop_contour: vec![0; l.crop_contour],
            cc_output: vec![0.0; l.cc_output],
            points: Box::new(PointBuffers::new()),
        }
    }

    /// The core's view, with the objects' surface tables (empty: none).
    pub(crate) fn workspace<'a>(
        &'a mut self,
        surfaces: &'a [Option<SurfaceTable<'a>>],
    ) -> InstanceWorkspace<'a, POINT_CAPACITY> {
        InstanceWorkspace {
            cc_input: &mut self.cc_input,
            crop_contour: &mut self.crop_contour,
            cc_output: &mut self.cc_output,
            points: &mut self.points,
            surfaces,
        }
    }
}

/// What an instance job came back with (`E`: the colour-code net's error type).
pub(crate) type JobOutcome<E> = Result<Detection, EstimatorError<Infallible, E>>;

/// One cropped instance on its way through a thread, and back.
pub(crate) struct InstanceJob<E> {
    /// Position in the frame's (serial) order.
    pub(crate) slot: usize,
    pub(crate) instance: FoundInstance,
    pub(crate) transform: CropTransform,
    pub(crate) camera: CameraIntrinsics,
    pub(crate) buffers: InstanceBuffers,
    /// The objects' surface grids (the session's, shared; empty: none).
    pub(crate) surfaces: Arc<Vec<SurfaceGrid>>,
    /// Times of the stages run on the job (crop on the frame's thread, the rest where it ran).
    pub(crate) timings: StageTimings,
    /// The detection, or why it has none.
    pub(crate) outcome: JobOutcome<E>,
}

impl<E> InstanceJob<E> {
    pub(crate) fn new(l: &WorkspaceLayout) -> Self {
        Self {
            slot: 0,
            instance: FoundInstance {
                object: 0,
                instance: 0,
                bbox: sccn_core::mask::ObjectBox {
                    x0: 0,
                    y0: 0,
                    x1: 0,
                    y1: 0,
                },
            },
            // Overwritten by the crop before the job runs.
            transform: CropTransform {
                origin: [0.0; 2],
                scale: 1.0,
                offset: [0.0; 2],
                size: 0,
                pasted: [0; 2],
            },
            camera: CameraIntrinsics::new(1.0, 1.0, 0.0, 0.0),
            buffers: InstanceBuffers::new(l),
            surfaces: Arc::new(Vec::new()),
            timings: StageTimings::default(),
            outcome: Err(EstimatorError::InstanceThread(InstanceThreadFault::Stopped)),
        }
    }

    /// Stages 6-8 of the job with `cc` (any thread's net: same bits).
    pub(crate) fn run<Cc: Network<Error = E>, C: Clock>(
        &mut self,
        cc: &mut Cc,
        config: &EstimatorConfig,
        clock: &mut C,
    ) {
        let tables = surface_tables(&self.surfaces);
        let n = self.surfaces.len().min(tables.len());
        let mut ws = self.buffers.workspace(&tables[..n]);
        self.outcome = estimate_instance::<core::convert::Infallible, _, POINT_CAPACITY, _, _>(
            cc,
            config,
            &self.instance,
            &self.transform,
            &mut ws,
            &self.camera,
            clock,
            &mut NoObserver,
            &mut self.timings,
        );
    }
}

struct Queue<E> {
    jobs: VecDeque<InstanceJob<E>>,
    closed: bool,
}

struct Shared<E> {
    queue: Mutex<Queue<E>>,
    ready: Condvar,
}

impl<E> Shared<E> {
    /// The next job, or `None` when the queue is closed (helpers) or empty (`wait` false).
    fn take(&self, wait: bool) -> Option<InstanceJob<E>> {
        // A poisoned lock means a thread panicked while holding it; the queue itself is still
        // consistent (push/pop only), so go on with it.
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if let Some(j) = q.jobs.pop_front() {
                return Some(j);
            }
            if q.closed || !wait {
                return None;
            }
            q = self.ready.wait(q).unwrap_or_else(|p| p.into_inner());
        }
    }

    fn put(&self, job: InstanceJob<E>) {
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        q.jobs.push_back(job);
        drop(q);
        self.ready.notify_one();
    }

    fn close(&self) {
        let mut q = self.queue.lock().unwrap_or_else(|p| p.into_inner());
        q.closed = true;
        drop(q);
        self.ready.notify_all();
    }
}

/// Helper threads for the per-instance stages of a frame (see the module docs); `E` is the
/// colour-code nets' error type.
pub struct InstancePool<E> {
    shared: Arc<Shared<E>>,
    done: mpsc::Receiver<InstanceJob<E>>,
    helpers: Vec<JoinHandle<()>>,
    /// Job buffers not in use.
    free: Vec<InstanceJob<E>>,
    layout: WorkspaceLayout,
}

impl<E> std::fmt::Debug for InstancePool<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InstancePool")
            .field("helpers", &self.helpers.len())
            .finish()
    }
}

impl<E: Send + 'static> InstancePool<E> {
    /// Starts one helper thread per net in `nets` (each owns its net and a copy of `config`).
    pub fn start<Cc>(nets: Vec<Cc>, config: &EstimatorConfig) -> std::io::Result<Self>
    where
        Cc: Network<Error = E> + Send + 'static,
    {
        Self::start_placed(nets, config, &ThreadPlacement::default(), 0)
    }

    /// [`InstancePool::start`], with helper `i` placed as frame thread `first_index + i` of
    /// `placement` (pinned, real-time priority) on its own thread before it takes a job. A
    /// helper that cannot be placed stops the start: the error is returned and the helpers
    /// started so far are joined.
    pub fn start_placed<Cc>(
        nets: Vec<Cc>,
        config: &EstimatorConfig,
        placement: &ThreadPlacement,
        first_index: usize,
    ) -> std::io::Result<Self>
    where
        Cc: Network<Error = E> + Send + 'static,
    {
        let shared = Arc::new(Shared {
            queue: Mutex::new(Queue {
                jobs: VecDeque::new(),
                closed: false,
            }),
            ready: Condvar::new(),
        });
        let (tx, done) = mpsc::channel::<InstanceJob<E>>();
        let mut pool = Self {
            shared: Arc::clone(&shared),
            done,
            helpers: Vec::new(),
            free: Vec::new(),
            layout: WorkspaceLayout::for_config(config),
        };
        for (i, mut cc) in nets.into_iter().enumerate() {
            let shared = Arc::clone(&shared);
            let tx = tx.clone();
            let config = config.clone();
            let placement = placement.clone();
            let (placed_tx, placed) = mpsc::sync_channel::<Result<(), String>>(1);
            let handle = std::thread::Builder::new()
                .name(format!("sccn-instances-{i}"))
                .spawn(move || {
                    let outcome = placement
                        .apply_to_current_thread(first_index + i)
                        .map_err(|e| e.to_string());
                    let failed = outcome.is_err();
                    if placed_tx.send(outcome).is_err() || failed {
                        return;
                    }
                    let mut clock = StdClock::default();
                    while let Some(mut job) = shared.take(true) {
                        let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                            job.run(&mut cc, &config, &mut clock)
                        }));
                        if ran.is_err() {
                            job.outcome = Err(EstimatorError::InstanceThread(
                                InstanceThreadFault::Panicked,
                            ));
                        }
                        if tx.send(job).is_err() {
                            return;
                        }
                    }
                });
            match handle {
                Ok(h) => pool.helpers.push(h),
                // Dropping `pool` closes the queue and joins the helpers started so far.
                Err(e) => return Err(e),
            }
            match placed.recv() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => return Err(std::io::Error::other(e)),
                Err(_) => {
                    return Err(std::io::Error::other(
                        "an instance thread stopped before it was placed",
                    ));
                }
            }
        }
        Ok(pool)
    }
}

impl<E> InstancePool<E> {
    /// Runs one job of zeros through the helpers (one each when they take one at a time): a
    /// thread's first net run is slower (tract's per-thread scratch buffers, the thread's malloc
    /// arena), and a warm-up frame with no detection never reaches them. Outcomes are ignored
    /// (a net that fails does so again on the first real frame, where it is reported).
    pub fn warm_up(&mut self) -> Result<(), String> {
        let n = self.helpers.len();
        for slot in 0..n {
            let mut job = self.job();
            job.slot = slot;
            job.buffers.cc_input.fill(0.0);
            self.submit(job);
        }
        let mut back = Vec::with_capacity(n);
        while back.len() < n {
            match self.done.recv() {
                Ok(job) => back.push(job),
                Err(_) => return Err(String::from("the instance threads stopped")),
            }
        }
        self.recycle(back);
        Ok(())
    }

    /// Number of helper threads (the frame's own thread not counted).
    pub fn helpers(&self) -> usize {
        self.helpers.len()
    }

    /// A job buffer for the next crop (made once, then reused).
    pub(crate) fn job(&mut self) -> InstanceJob<E> {
        self.free
            .pop()
            .unwrap_or_else(|| InstanceJob::new(&self.layout))
    }

    /// Hands a cropped job to the helpers.
    pub(crate) fn submit(&self, job: InstanceJob<E>) {
        self.shared.put(job);
    }

    /// Runs queued jobs on the calling thread with `cc` until the queue is empty, then waits for
    /// the helpers' jobs: returns all `n` submitted jobs, in slot order. Every job comes back
    /// before this returns, so no buffer is lost to a later frame.
    pub(crate) fn finish<Cc: Network<Error = E>, C: Clock>(
        &mut self,
        n: usize,
        cc: &mut Cc,
        config: &EstimatorConfig,
        clock: &mut C,
    ) -> Result<Vec<InstanceJob<E>>, InstanceThreadFault> {
        let mut back: Vec<InstanceJob<E>> = Vec::with_capacity(n);
        while let Some(mut job) = self.shared.take(false) {
            job.run(cc, config, clock);
            back.push(job);
        }
        while back.len() < n {
            match self.done.recv() {
                Ok(job) => back.push(job),
                // Every helper is gone (they only stop when the pool is dropped): the jobs they
                // held are lost with them.
                Err(_) => return Err(InstanceThreadFault::Stopped),
            }
        }
        back.sort_by_key(|j| j.slot);
        Ok(back)
    }

    /// Returns job buffers for reuse.
    pub(crate) fn recycle(&mut self, jobs: impl IntoIterator<Item = InstanceJob<E>>) {
        self.free.extend(jobs);
    }
}

impl<E> Drop for InstancePool<E> {
    fn drop(&mut self) {
        self.shared.close();
        for h in self.helpers.drain(..) {
            // A helper that panicked outside a job has nothing left to report.
            let _ = h.join();
        }
    }
}

/// The pool as the core's [`InstanceRunner`] for one frame: each crop goes to the queue (to a
/// helper, or to the frame's thread when it gets there first); a frame with one instance runs it
/// on the frame's thread without a hand-over.
pub(crate) struct PoolInstances<'p, E> {
    pool: &'p mut InstancePool<E>,
    surfaces: &'p Arc<Vec<SurfaceGrid>>,
    /// The job being cropped into (from `workspace` to `submit`).
    cropping: Option<InstanceJob<E>>,
    /// The frame's only instance, run at `collect`.
    local: Option<InstanceJob<E>>,
    share: bool,
    submitted: usize,
}

impl<'p, E> PoolInstances<'p, E> {
    /// A runner over `pool`; the jobs carry the objects' surface grids `surfaces`.
    pub(crate) fn new(pool: &'p mut InstancePool<E>, surfaces: &'p Arc<Vec<SurfaceGrid>>) -> Self {
        Self {
            pool,
            surfaces,
            cropping: None,
            local: None,
            share: false,
            submitted: 0,
        }
    }
}

impl<Cc: Network> InstanceRunner<Cc, POINT_CAPACITY> for PoolInstances<'_, Cc::Error> {
    fn begin(&mut self, count: usize) {
        // One detection has nothing to share: it runs on the frame's thread.
        self.share = count > 1;
        self.submitted = 0;
    }

    fn workspace(&mut self, slot: usize) -> InstanceWorkspace<'_, POINT_CAPACITY> {
        let pool = &mut *self.pool;
        let job = self.cropping.get_or_insert_with(|| pool.job());
        job.slot = slot;
        // The crop reads no surface table.
        job.buffers.workspace(&[])
    }

    fn submit<C: Clock, O: StageObserver>(
        &mut self,
        _cc: &mut Cc,
        _config: &EstimatorConfig,
        _clock: &mut C,
        _observer: &mut O,
        cropped: CroppedInstance,
    ) -> bool {
        let Some(mut job) = self.cropping.take() else {
            // The core crops into `workspace` before each submit: nothing to hand over.
            return true;
        };
        job.slot = cropped.slot;
        job.instance = cropped.instance;
        job.transform = cropped.transform;
        job.camera = cropped.camera;
        job.surfaces = Arc::clone(self.surfaces);
        job.timings = cropped.timings;
        if self.share {
            self.pool.submit(job);
            self.submitted += 1;
        } else if let Some(old) = self.local.replace(job) {
            self.pool.recycle([old]);
        }
        true
    }

    fn collect<C: Clock, F: FnMut(InstanceOutcome<Cc::Error>)>(
        &mut self,
        cc: &mut Cc,
        config: &EstimatorConfig,
        clock: &mut C,
        mut out: F,
    ) {
        // A crop that failed left its job here.
        if let Some(job) = self.cropping.take() {
            self.pool.recycle([job]);
        }
        // Every submitted job comes back before this returns (their buffers are reused).
        let mut jobs = match self.pool.finish(self.submitted, cc, config, clock) {
            Ok(jobs) => jobs,
            Err(fault) => {
                out(InstanceOutcome {
                    slot: 0,
                    result: Err(EstimatorError::InstanceThread(fault)),
                    timings: StageTimings::default(),
                });
                Vec::new()
            }
        };
        if let Some(mut job) = self.local.take() {
            job.run(cc, config, clock);
            jobs.push(job);
        }
        for job in &mut jobs {
            let result = std::mem::replace(
                &mut job.outcome,
                Err(EstimatorError::InstanceThread(InstanceThreadFault::Stopped)),
            );
            out(InstanceOutcome {
                slot: job.slot,
                result,
                timings: job.timings,
            });
        }
        self.pool.recycle(jobs);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use sccn_core::colorcode::{ColorCodeMode, ColorCodeSpec, IDENTITY};
    use sccn_core::contour::ContourParams;
    use sccn_core::estimator::ObjectConfig;
    use sccn_core::mask::MaskParams;
    use sccn_core::network::{NetworkError, NetworkErrorKind, TensorShape};
    use sccn_core::pnp::{PnpError, RansacParams};
    use std::sync::atomic::{AtomicUsize, Ordering};

    const S: usize = 16;

    #[derive(Debug)]
    struct Failed;
    impl std::fmt::Display for Failed {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("the test net failed")
        }
    }
    impl NetworkError for Failed {
        fn kind(&self) -> NetworkErrorKind {
            NetworkErrorKind::Backend
        }
    }

    /// A colour-code net that counts its runs and writes zeros (no point is sampled, so every
    /// detection ends in `TooFewPoints`); `fail_on` makes the run with the input's first value
    /// equal to it fail, `panic_on` panic.
    struct TestCc {
        runs: Arc<AtomicUsize>,
        fail_on: Option<f32>,
        panic_on: Option<f32>,
    }
    impl Network for TestCc {
        type Error = Failed;
        fn input_shape(&self) -> TensorShape {
            TensorShape::nchw(1, 5, S, S)
        }
        fn output_shape(&self) -> TensorShape {
            TensorShape::nchw(1, 6, S, S)
        }
        fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), Failed> {
            self.runs.fetch_add(1, Ordering::SeqCst);
            if self.panic_on == Some(input[0]) {
                panic!("test net panics");
            }
            if self.fail_on == Some(input[0]) {
                return Err(Failed);
            }
            output.fill(0.0);
            Ok(())
        }
    }

    fn config() -> EstimatorConfig {
        let mut objects = heapless::Vec::new();
        let spec = ColorCodeSpec {
            mode: ColorCodeMode::Anisotropic,
            r_sym: IDENTITY,
            box_min: [-50.0; 3],
            box_size: [100.0; 3],
            sym_axes: [false; 3],
        };
        let _ = objects.push(ObjectConfig {
            obj_id: 7,
            class_index: 1,
            colorcode: spec,
        });
        EstimatorConfig {
            image_width: 64,
            image_height: 48,
            seg_downscale: 2,
            crop_size: S,
            point_budget: POINT_CAPACITY,
            contour: ContourParams::default(),
            mask: MaskParams::default(),
            ransac: RansacParams::default(),
            pose: sccn_core::posestage::PoseStageParams::default(),
            max_instances_per_object: 0,
            objects,
        }
    }

    fn net(runs: &Arc<AtomicUsize>, fail_on: Option<f32>, panic_on: Option<f32>) -> TestCc {
        TestCc {
            runs: Arc::clone(runs),
            fail_on,
            panic_on,
        }
    }

    /// `n` jobs, job i's input filled with i (so a test net can tell them apart).
    fn submit(pool: &mut InstancePool<Failed>, n: usize) {
        for slot in 0..n {
            let mut job = pool.job();
            job.slot = slot;
            job.instance.bbox = sccn_core::mask::ObjectBox {
                x0: slot as u32,
                y0: 0,
                x1: slot as u32 + 4,
                y1: 4,
            };
            job.buffers.cc_input.fill(slot as f32);
            pool.submit(job);
        }
    }

    #[test]
    fn every_job_comes_back_in_slot_order_and_buffers_are_reused() {
        let cfg = config();
        let (helper_runs, own_runs) =
            (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
        let mut pool = InstancePool::start(vec![net(&helper_runs, None, None)], &cfg).unwrap();
        assert_eq!(pool.helpers(), 1);
        let mut own = net(&own_runs, None, None);
        let mut clock = StdClock::default();
        for frame in 0..3 {
            submit(&mut pool, 6);
            let jobs = pool.finish(6, &mut own, &cfg, &mut clock).unwrap();
            let slots: Vec<usize> = jobs.iter().map(|j| j.slot).collect();
            assert_eq!(slots, [0, 1, 2, 3, 4, 5]);
            for (i, j) in jobs.iter().enumerate() {
                let d = j.outcome.as_ref().expect("a detection");
                // the instance's own box came back with it
                assert_eq!(d.bbox.x0, i as u32);
                assert_eq!(d.obj_id, 7);
                assert!(matches!(d.pose, Err(PnpError::TooFewPoints { .. })));
            }
            pool.recycle(jobs);
            // 6 job buffers made on the first frame, reused after
            assert_eq!(pool.free.len(), 6, "frame {frame}");
        }
        // Every job ran once, on one of the two threads.
        assert_eq!(
            helper_runs.load(Ordering::SeqCst) + own_runs.load(Ordering::SeqCst),
            18
        );
    }

    #[test]
    fn a_failing_or_panicking_net_is_an_outcome_not_a_hang() {
        let cfg = config();
        let runs = Arc::new(AtomicUsize::new(0));
        // Both threads' nets fail on job 1 and panic on job 3, whichever takes them.
        let mut pool = InstancePool::start(vec![net(&runs, Some(1.0), Some(3.0))], &cfg).unwrap();
        let mut own = net(&runs, Some(1.0), None);
        let mut clock = StdClock::default();
        submit(&mut pool, 5);
        // Job 3 panics if the helper takes it and succeeds if the frame's thread does.
        let jobs = pool.finish(5, &mut own, &cfg, &mut clock).unwrap();
        assert_eq!(jobs.len(), 5);
        let text = |i: usize| jobs[i].outcome.as_ref().err().map(|e| e.to_string());
        assert_eq!(text(0), None);
        assert!(
            text(1)
                .expect("job 1 fails")
                .contains("the test net failed")
        );
        assert_eq!(text(2), None);
        assert!(
            text(3).is_none() || text(3).as_deref() == Some("an instance thread panicked"),
            "{:?}",
            text(3)
        );
        assert_eq!(text(4), None);
        pool.recycle(jobs);
        // The helper lives on after a panic, and the next frame runs.
        assert!(!pool.helpers[0].is_finished());
        submit(&mut pool, 3);
        let jobs = pool.finish(3, &mut own, &cfg, &mut clock).unwrap();
        assert!(jobs[0].outcome.is_ok() && jobs[2].outcome.is_ok());
        assert!(jobs[1].outcome.is_err());
    }

    #[test]
    fn warm_up_runs_a_job_on_the_helper() {
        let cfg = config();
        let runs = Arc::new(AtomicUsize::new(0));
        let mut pool = InstancePool::start(vec![net(&runs, None, None)], &cfg).unwrap();
        pool.warm_up().unwrap();
        assert_eq!(runs.load(Ordering::SeqCst), 1);
        assert_eq!(pool.free.len(), 1);
    }

    #[test]
    fn a_pool_without_helpers_runs_everything_on_the_calling_thread() {
        let cfg = config();
        let runs = Arc::new(AtomicUsize::new(0));
        let mut pool = InstancePool::start(Vec::<TestCc>::new(), &cfg).unwrap();
        assert_eq!(pool.helpers(), 0);
        let mut own = net(&runs, None, None);
        submit(&mut pool, 3);
        let jobs = pool
            .finish(3, &mut own, &cfg, &mut StdClock::default())
            .unwrap();
        assert_eq!(jobs.len(), 3);
        assert_eq!(runs.load(Ordering::SeqCst), 3);
    }

    /// A [`TestCc`] that records the CPUs its thread may run on when it runs.
    struct PlacedCc {
        inner: TestCc,
        seen: Arc<Mutex<Vec<Vec<usize>>>>,
    }
    impl Network for PlacedCc {
        type Error = Failed;
        fn input_shape(&self) -> TensorShape {
            self.inner.input_shape()
        }
        fn output_shape(&self) -> TensorShape {
            self.inner.output_shape()
        }
        fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), Failed> {
            if let Ok((cpus, _)) = crate::realtime::current_thread_schedule() {
                self.seen.lock().unwrap().push(cpus);
            }
            self.inner.run(input, output)
        }
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn helpers_are_placed_before_their_first_job() {
        let cfg = config();
        let runs = Arc::new(AtomicUsize::new(0));
        let seen = Arc::new(Mutex::new(Vec::new()));
        let (allowed, _) = crate::realtime::current_thread_schedule().unwrap();
        let cpu = *allowed.last().unwrap();
        // Frame thread 0 would take the first CPU; the one helper is thread 1.
        let placement = ThreadPlacement {
            pin_cpus: Some(vec![allowed[0], cpu]),
            ..Default::default()
        };
        let nets = vec![PlacedCc {
            inner: net(&runs, None, None),
            seen: Arc::clone(&seen),
        }];
        let mut pool = InstancePool::start_placed(nets, &cfg, &placement, 1).unwrap();
        pool.warm_up().unwrap();
        assert_eq!(*seen.lock().unwrap(), vec![vec![cpu]]);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_helper_that_cannot_be_placed_stops_the_start() {
        let cfg = config();
        let runs = Arc::new(AtomicUsize::new(0));
        // CPU 100000 is past any cpu_set_t: the kernel call is refused on the helper's thread.
        let placement = ThreadPlacement {
            pin_cpus: Some(vec![100_000]),
            ..Default::default()
        };
        let nets = vec![net(&runs, None, None), net(&runs, None, None)];
        let e = InstancePool::start_placed(nets, &cfg, &placement, 1).unwrap_err();
        assert!(e.to_string().contains("CPU 100000"), "{e}");
        assert_eq!(runs.load(Ordering::SeqCst), 0);
    }
}

//! [`InstancePool`]: the per-instance stages of one frame (colour-code net, sampling, decoding,
//! RANSAC-EPnP) on helper threads, so that a frame with several detections uses several cores.
//!
//! The frame's thread runs stages 1-4 and crops every instance (cheap: the crops read the frame's
//! buffers, so they stay on its thread), then hands the crops out through a queue; each helper
//! thread owns a loaded colour-code net and takes the next crop when it is free, the frame's
//! thread takes crops too with the estimator's own net. A crop's result depends only on the crop
//! ([`sccn_core::estimator::estimate_instance`]), so the detections have the same bits as the
//! serial pipeline whichever thread ran them; they are put back in the serial order.
//!
//! The helpers are persistent (tract keeps per-thread scratch buffers; a thread per frame would
//! make them anew every frame) and stop when the pool is dropped. Job buffers are reused from
//! frame to frame (a job moves by value: its tensors and points are on the heap).

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, mpsc};
use std::thread::JoinHandle;

use sccn_core::crop::CropTransform;
use sccn_core::estimator::{
    Detection, EstimatorConfig, FoundInstance, InstanceWorkspace, NoObserver, PointBuffers,
    StageTimings, WorkspaceLayout, estimate_instance,
};
use sccn_core::network::Network;
use sccn_core::pnp::CameraIntrinsics;

use crate::session::{POINT_CAPACITY, StdClock};

/// The owned buffers of one instance's stages.
pub(crate) struct InstanceBuffers {
    cc_input: Vec<f32>,
    crop_contour: Vec<u8>,
    cc_output: Vec<f32>,
    points: Box<PointBuffers<POINT_CAPACITY>>,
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

    pub(crate) fn workspace(&mut self) -> InstanceWorkspace<'_, POINT_CAPACITY> {
        InstanceWorkspace {
            cc_input: &mut self.cc_input,
            crop_contour: &mut self.crop_contour,
            cc_output: &mut self.cc_output,
            points: &mut self.points,
        }
    }
}

/// One cropped instance on its way through a thread, and back.
pub(crate) struct InstanceJob {
    /// Position in the frame's (serial) order.
    pub(crate) slot: usize,
    pub(crate) instance: FoundInstance,
    pub(crate) transform: CropTransform,
    pub(crate) camera: CameraIntrinsics,
    pub(crate) buffers: InstanceBuffers,
    /// Times of the stages run on the job (crop on the frame's thread, the rest where it ran).
    pub(crate) timings: StageTimings,
    /// The detection, or the error's message.
    pub(crate) outcome: Result<Detection, String>,
}

impl InstanceJob {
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
            timings: StageTimings::default(),
            outcome: Err(String::from("not run")),
        }
    }

    /// Stages 6-8 of the job with `cc` (any thread's net: same bits).
    pub(crate) fn run<Cc: Network>(
        &mut self,
        cc: &mut Cc,
        config: &EstimatorConfig,
        clock: &mut StdClock,
    ) where
        Cc::Error: std::fmt::Display,
    {
        let mut ws = self.buffers.workspace();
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
        )
        .map_err(|e| e.to_string());
    }
}

struct Queue {
    jobs: VecDeque<InstanceJob>,
    closed: bool,
}

struct Shared {
    queue: Mutex<Queue>,
    ready: Condvar,
}

impl Shared {
    /// The next job, or `None` when the queue is closed (helpers) or empty (`wait` false).
    fn take(&self, wait: bool) -> Option<InstanceJob> {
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

    fn put(&self, job: InstanceJob) {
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

/// Helper threads for the per-instance stages of a frame (see the module docs).
pub struct InstancePool {
    shared: Arc<Shared>,
    done: mpsc::Receiver<InstanceJob>,
    helpers: Vec<JoinHandle<()>>,
    /// Job buffers not in use.
    free: Vec<InstanceJob>,
    layout: WorkspaceLayout,
}

impl std::fmt::Debug for InstancePool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InstancePool")
            .field("helpers", &self.helpers.len())
            .finish()
    }
}

impl InstancePool {
    /// Starts one helper thread per net in `nets` (each owns its net and a copy of `config`).
    pub fn start<Cc>(nets: Vec<Cc>, config: &EstimatorConfig) -> std::io::Result<Self>
    where
        Cc: Network + Send + 'static,
        Cc::Error: std::fmt::Display,
    {
        let shared = Arc::new(Shared {
            queue: Mutex::new(Queue {
                jobs: VecDeque::new(),
                closed: false,
            }),
            ready: Condvar::new(),
        });
        let (tx, done) = mpsc::channel::<InstanceJob>();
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
            let handle = std::thread::Builder::new()
                .name(format!("sccn-instances-{i}"))
                .spawn(move || {
                    let mut clock = StdClock::default();
                    while let Some(mut job) = shared.take(true) {
                        let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                            job.run(&mut cc, &config, &mut clock)
                        }));
                        if ran.is_err() {
                            job.outcome = Err(String::from("an instance thread panicked"));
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
        }
        Ok(pool)
    }

    /// Number of helper threads (the frame's own thread not counted).
    pub fn helpers(&self) -> usize {
        self.helpers.len()
    }

    /// A job buffer for the next crop (made once, then reused).
    pub(crate) fn job(&mut self) -> InstanceJob {
        self.free
            .pop()
            .unwrap_or_else(|| InstanceJob::new(&self.layout))
    }

    /// Hands a cropped job to the helpers.
    pub(crate) fn submit(&self, job: InstanceJob) {
        self.shared.put(job);
    }

    /// Runs queued jobs on the calling thread with `cc` until the queue is empty, then waits for
    /// the helpers' jobs: returns all `n` submitted jobs, in slot order. Every job comes back
    /// before this returns, so no buffer is lost to a later frame.
    pub(crate) fn finish<Cc: Network>(
        &mut self,
        n: usize,
        cc: &mut Cc,
        config: &EstimatorConfig,
        clock: &mut StdClock,
    ) -> Result<Vec<InstanceJob>, String>
    where
        Cc::Error: std::fmt::Display,
    {
        let mut back: Vec<InstanceJob> = Vec::with_capacity(n);
        while let Some(mut job) = self.shared.take(false) {
            job.run(cc, config, clock);
            back.push(job);
        }
        while back.len() < n {
            match self.done.recv() {
                Ok(job) => back.push(job),
                // Every helper is gone (they only stop when the pool is dropped): the jobs they
                // held are lost with them.
                Err(_) => return Err(String::from("the instance threads stopped")),
            }
        }
        back.sort_by_key(|j| j.slot);
        Ok(back)
    }

    /// Returns job buffers for reuse.
    pub(crate) fn recycle(&mut self, jobs: impl IntoIterator<Item = InstanceJob>) {
        self.free.extend(jobs);
    }
}

impl Drop for InstancePool {
    fn drop(&mut self) {
        self.shared.close();
        for h in self.helpers.drain(..) {
            // A helper that panicked outside a job has nothing left to report.
            let _ = h.join();
        }
    }
}

//! Batches from worker threads, deterministic per seed.
//!
//! Batch `g` of the run (`g = epoch x batches_per_epoch + b`) holds the samples
//! `j = 0..batch`, each built from its own generator seeded with `(seed, net, g, j)`, so its
//! contents depend on nothing but those numbers: not on the thread count, the timing or what
//! was built before (a resumed run sees the batches an uninterrupted one would have). Worker
//! threads build batches ahead of the consumer (at most `prefetch` batches), which gets them
//! in order.
//!
//! Frames in memory: when the split has more frames than `frames_in_memory`, it is served in
//! chunks of that many frames, taken in a seeded random order per pass over the split; chunk
//! `k` serves batches `k x batches_per_chunk ..` (about `uses_per_item` samples per sample
//! source of the chunk), and chunk `k + 1` is decoded by a background thread while `k` serves.
//! At most two chunks are held (the serving one and the next), plus a previous one while its
//! last batches are still being built. With `frames_in_memory = 0` (or a split that fits), every frame is decoded
//! once and kept.
//!
//! Length: the module is about 670 lines; the rest of the file is its unit tests, kept
//! beside the private items they check.

use std::collections::BTreeMap;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use sccn_synth::rng::{Rng, hash_str, mix_seed};

use crate::SamplerError;
use crate::dataset::{DecodedFrame, SplitIndex};
use crate::samples::{CcOut, CcSettings, SegSettings, Workspace, build_cc, build_seg};

/// Which net the samples are for.
#[derive(Debug, Clone)]
pub enum SampleKind {
    /// Segmentation frames.
    Seg(SegSettings),
    /// Colour-code crops.
    ColorCode(CcSettings),
}

/// How batches are drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct SamplerConfig {
    /// Master seed.
    pub seed: u64,
    /// Samples per batch (>= 1).
    pub batch: usize,
    /// Worker threads (>= 1).
    pub threads: usize,
    /// Batches built ahead of the consumer (>= 1).
    pub prefetch: usize,
    /// Most frames decoded in memory at once per chunk (0: all).
    pub frames_in_memory: usize,
    /// Samples drawn per sample source (frame or instance) while its chunk is in memory.
    pub uses_per_item: f64,
}

impl Default for SamplerConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            batch: 16,
            threads: 1,
            prefetch: 4,
            frames_in_memory: 0,
            uses_per_item: 4.0,
        }
    }
}

/// A batch: planar f32 tensors (and int64 labels), row-major.
#[derive(Debug, Clone, PartialEq)]
pub enum Batch {
    /// Segmentation frames.
    Seg {
        /// Samples.
        n: usize,
        /// Net-resolution height.
        h: usize,
        /// Net-resolution width.
        w: usize,
        /// Input, `n x 4 x h x w`.
        x: Vec<f32>,
        /// Labels, `n x h x w`.
        labels: Vec<i64>,
    },
    /// Colour-code crops.
    ColorCode {
        /// Samples.
        n: usize,
        /// Input channels.
        c: usize,
        /// Crop side.
        s: usize,
        /// Input, `n x c x s x s`.
        x: Vec<f32>,
        /// Code targets, `n x 3 x s x s`.
        cc: Vec<f32>,
        /// Sign targets, `n x 3 x s x s`.
        sym: Vec<f32>,
        /// Contour channel, `n x 1 x s x s`.
        contour: Vec<f32>,
    },
}

/// Frames of one chunk, decoded, and the sample sources in it.
#[derive(Debug)]
struct Chunk {
    frames: Vec<usize>,
    decoded: Vec<Arc<DecodedFrame>>,
    /// (position in `frames`, gt position) per sample source (seg: gt position 0).
    items: Vec<(usize, usize)>,
}

#[derive(Debug)]
enum Slot {
    Loading,
    Ready(Arc<Chunk>),
    Failed(String),
}

#[derive(Debug)]
struct Shared {
    index: SplitIndex,
    kind: SampleKind,
    cfg: SamplerConfig,
    /// (obj_id, bbox_visib) per frame and ground-truth entry.
    gts: Vec<Vec<(u32, [i64; 4])>>,
    /// Instances (cc) per frame: gt positions.
    per_frame: Vec<Vec<usize>>,
    chunk_frames: usize,
    n_chunks: usize,
    batches_per_chunk: u64,
    cache: Mutex<BTreeMap<usize, Slot>>,
    cond: Condvar,
    /// The newest chunk requested (`usize::MAX`: none yet), changed under the cache lock.
    newest: std::sync::atomic::AtomicUsize,
    /// Batches handed back for reuse: fresh buffers cost a page fault per 4 KiB (measured:
    /// 15 % of a colour-code batch's CPU time).
    pool: Mutex<Vec<Batch>>,
}

/// The sample generator of one net over one split.
#[derive(Debug, Clone)]
pub struct Sampler {
    shared: Arc<Shared>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A worker that panicked left the data consistent (it only inserts whole entries).
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Sampler {
    /// A sampler over `index` (instances of the colour-code net chosen with
    /// `min_visib_fract` and 64 visible px, as data.py).
    pub fn new(
        index: SplitIndex,
        kind: SampleKind,
        cfg: SamplerConfig,
        min_visib_fract: f64,
    ) -> Result<Self, SamplerError> {
        if cfg.batch == 0 || cfg.threads == 0 || cfg.prefetch == 0 {
            return Err(SamplerError::Sample(
                "batch, threads and prefetch must be >= 1".into(),
            ));
        }
        let obj_ids = match &kind {
            SampleKind::Seg(s) => s.obj_ids.clone(),
            SampleKind::ColorCode(c) => {
                if c.specs.len() != c.obj_ids.len() || c.boxes.len() != c.obj_ids.len() {
                    return Err(SamplerError::Sample("one spec and box per object".into()));
                }
                if c.crop == 0 || c.prob_downscale == 0 {
                    return Err(SamplerError::Sample(
                        "crop and downscale must be >= 1".into(),
                    ));
                }
                c.obj_ids.clone()
            }
        };
        if let SampleKind::Seg(s) = &kind
            && (s.height == 0 || s.width == 0 || s.downscale == 0)
        {
            return Err(SamplerError::Sample(
                "window and downscale must be >= 1".into(),
            ));
        }
        let gts: Vec<Vec<(u32, [i64; 4])>> = index
            .frames
            .iter()
            .map(|f| f.gts.iter().map(|g| (g.obj_id, g.bbox_visib)).collect())
            .collect();
        let mut per_frame = vec![Vec::new(); index.frames.len()];
        let n_items = match &kind {
            SampleKind::Seg(_) => index.frames.len(),
            SampleKind::ColorCode(_) => {
                let inst = index.instances(&obj_ids, min_visib_fract, 64);
                if inst.is_empty() {
                    return Err(SamplerError::Sample(
                        "no usable instances for the colour-code net".into(),
                    ));
                }
                for i in &inst {
                    per_frame[i.frame].push(i.gt);
                }
                inst.len()
            }
        };
        let n_frames = index.frames.len();
        let chunk_frames = if cfg.frames_in_memory == 0 {
            n_frames
        } else {
            cfg.frames_in_memory.min(n_frames)
        };
        let n_chunks = n_frames.div_ceil(chunk_frames);
        let per_chunk = n_items as f64 * chunk_frames as f64 / n_frames as f64;
        let batches_per_chunk = if n_chunks == 1 {
            u64::MAX
        } else {
            ((cfg.uses_per_item * per_chunk / cfg.batch as f64).ceil() as u64).max(1)
        };
        Ok(Self {
            shared: Arc::new(Shared {
                index,
                kind,
                cfg,
                gts,
                per_frame,
                chunk_frames,
                n_chunks,
                batches_per_chunk,
                cache: Mutex::new(BTreeMap::new()),
                cond: Condvar::new(),
                newest: std::sync::atomic::AtomicUsize::new(usize::MAX),
                pool: Mutex::new(Vec::new()),
            }),
        })
    }

    /// Sample sources: frames (seg) or instances (cc) of the split.
    pub fn len(&self) -> usize {
        match &self.shared.kind {
            SampleKind::Seg(_) => self.shared.index.frames.len(),
            SampleKind::ColorCode(_) => self.shared.per_frame.iter().map(Vec::len).sum(),
        }
    }

    /// True when there is no sample source (never: `new` refuses that).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The split index.
    pub fn index(&self) -> &SplitIndex {
        &self.shared.index
    }

    /// Hands a batch back whose data was copied out, so that later batches reuse its buffers.
    pub fn recycle(&self, b: Batch) {
        let mut pool = lock(&self.shared.pool);
        if pool.len() < 2 * self.shared.cfg.prefetch + self.shared.cfg.threads {
            pool.push(b);
        }
    }

    /// Batch `g` of the run, built on the calling thread.
    pub fn batch(&self, g: u64) -> Result<Batch, SamplerError> {
        build_batch(&self.shared, g, &mut Workspace::default())
    }

    /// Source `i` (the i-th frame, or the i-th instance in data.py's order) as a batch of one,
    /// its generator seeded with `seed`; decoded from disk, no chunk involved. Without
    /// augmentation the sample does not depend on the seed (the export's calibration inputs,
    /// the comparison with data.py).
    pub fn sample(&self, i: usize, seed: u64) -> Result<Batch, SamplerError> {
        let sh = &self.shared;
        let (fi, gt) = match &sh.kind {
            SampleKind::Seg(_) => (i, 0),
            SampleKind::ColorCode(_) => sh
                .per_frame
                .iter()
                .enumerate()
                .flat_map(|(f, v)| v.iter().map(move |&g| (f, g)))
                .nth(i)
                .ok_or_else(|| SamplerError::Sample(format!("no instance {i}")))?,
        };
        if fi >= sh.index.frames.len() {
            return Err(SamplerError::Sample(format!("no frame {i}")));
        }
        let frame = Arc::new(
            sh.index
                .decode(fi, obj_ids(&sh.kind), needs_coords(&sh.kind))?,
        );
        let chunk = Chunk {
            frames: vec![fi],
            decoded: vec![frame],
            items: vec![(0, gt)],
        };
        let mut rng = Rng::new(seed);
        let mut ws = Workspace::default();
        let mut b = empty_batch(&sh.kind, 1);
        fill_sample(sh, &chunk, 0, 0, &mut rng, &mut ws, &mut b)?;
        Ok(b)
    }

    /// The batches `epoch x n .. (epoch + 1) x n` of the run, built by the worker threads.
    pub fn epoch(&self, epoch: u64, n: usize) -> EpochBatches {
        EpochBatches::start(self.shared.clone(), epoch.saturating_mul(n as u64), n)
    }
}

fn obj_ids(kind: &SampleKind) -> &[u32] {
    match kind {
        SampleKind::Seg(s) => &s.obj_ids,
        SampleKind::ColorCode(c) => &c.obj_ids,
    }
}

/// Only the colour-code targets read coordinates.
fn needs_coords(kind: &SampleKind) -> bool {
    matches!(kind, SampleKind::ColorCode(_))
}

fn empty_batch(kind: &SampleKind, n: usize) -> Batch {
    match kind {
        SampleKind::Seg(s) => Batch::Seg {
            n,
            h: s.height,
            w: s.width,
            x: vec![0.0; n * 4 * s.height * s.width],
            labels: vec![0; n * s.height * s.width],
        },
        SampleKind::ColorCode(c) => {
            let (ch, s) = (c.in_channels(), c.crop);
            Batch::ColorCode {
                n,
                c: ch,
                s,
                x: vec![0.0; n * ch * s * s],
                cc: vec![0.0; n * 3 * s * s],
                sym: vec![0.0; n * 3 * s * s],
                contour: vec![0.0; n * s * s],
            }
        }
    }
}

/// Builds sample `j` of `b` from chunk item `item`.
fn fill_sample(
    sh: &Shared,
    chunk: &Chunk,
    item: usize,
    j: usize,
    rng: &mut Rng,
    ws: &mut Workspace,
    b: &mut Batch,
) -> Result<(), SamplerError> {
    let (local, gt) = chunk.items[item];
    let fi = chunk.frames[local];
    let frame = &chunk.decoded[local];
    let gts = &sh.gts[fi];
    match (&sh.kind, b) {
        (
            SampleKind::Seg(set),
            Batch::Seg {
                h, w, x, labels, ..
            },
        ) => {
            let (h, w) = (*h, *w);
            build_seg(
                set,
                frame,
                gts,
                rng,
                ws,
                &mut x[j * 4 * h * w..(j + 1) * 4 * h * w],
                &mut labels[j * h * w..(j + 1) * h * w],
            )
        }
        (
            SampleKind::ColorCode(set),
            Batch::ColorCode {
                c,
                s,
                x,
                cc,
                sym,
                contour,
                ..
            },
        ) => {
            let (c, s2) = (*c, *s * *s);
            build_cc(
                set,
                frame,
                gts,
                gt,
                &chunk.decoded,
                rng,
                ws,
                CcOut {
                    x: &mut x[j * c * s2..(j + 1) * c * s2],
                    cc: &mut cc[j * 3 * s2..(j + 1) * 3 * s2],
                    sym: &mut sym[j * 3 * s2..(j + 1) * 3 * s2],
                    contour: &mut contour[j * s2..(j + 1) * s2],
                },
            )
            .map(|_| ())
        }
        _ => Err(SamplerError::Sample(
            "batch kind differs from the sampler's".into(),
        )),
    }
}

fn net_tag(kind: &SampleKind) -> u64 {
    hash_str(match kind {
        SampleKind::Seg(_) => "seg",
        SampleKind::ColorCode(_) => "cc",
    })
}

fn build_batch(sh: &Arc<Shared>, g: u64, ws: &mut Workspace) -> Result<Batch, SamplerError> {
    let k = if sh.n_chunks == 1 {
        0
    } else {
        (g / sh.batches_per_chunk) as usize
    };
    let chunk = get_chunk(sh, k)?;
    if chunk.items.is_empty() {
        return Err(SamplerError::Sample(format!(
            "chunk {k} of {} frames holds no instance: raise frames_in_memory",
            chunk.frames.len()
        )));
    }
    let n = sh.cfg.batch;
    let reused = lock(&sh.pool).pop();
    // every value of a sample is written by its builder, so a reused batch needs no clearing
    let mut b = reused.unwrap_or_else(|| empty_batch(&sh.kind, n));
    let tag = net_tag(&sh.kind);
    for j in 0..n {
        let mut rng = Rng::new(mix_seed(&[sh.cfg.seed, tag, g, j as u64]));
        let item = rng.below(chunk.items.len());
        fill_sample(sh, &chunk, item, j, &mut rng, ws, &mut b)?;
    }
    Ok(b)
}

/// The frames of chunk `k`: pass `k / n_chunks` over a seeded random order of the split.
fn chunk_frames(sh: &Shared, k: usize) -> Vec<usize> {
    let n = sh.index.frames.len();
    if sh.n_chunks == 1 {
        return (0..n).collect();
    }
    let pass = (k / sh.n_chunks) as u64;
    let mut perm: Vec<usize> = (0..n).collect();
    let mut rng = Rng::new(mix_seed(&[sh.cfg.seed, hash_str("pass"), pass]));
    for i in (1..n).rev() {
        perm.swap(i, rng.below(i + 1));
    }
    let pos = k % sh.n_chunks;
    perm[pos * sh.chunk_frames..((pos + 1) * sh.chunk_frames).min(n)].to_vec()
}

fn load_chunk(sh: &Shared, k: usize, threads: usize) -> Result<Chunk, SamplerError> {
    let frames = chunk_frames(sh, k);
    let ids = obj_ids(&sh.kind);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<Result<DecodedFrame, SamplerError>>>> =
        frames.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..threads.max(1).min(frames.len().max(1)) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if i >= frames.len() {
                        break;
                    }
                    *lock(&slots[i]) =
                        Some(sh.index.decode(frames[i], ids, needs_coords(&sh.kind)));
                }
            });
        }
    });
    let mut decoded = Vec::with_capacity(frames.len());
    for s in slots {
        match s.into_inner().unwrap_or_else(|e| e.into_inner()) {
            Some(Ok(f)) => decoded.push(Arc::new(f)),
            Some(Err(e)) => return Err(e),
            None => return Err(SamplerError::Sample("a frame was not decoded".into())),
        }
    }
    let mut items = Vec::new();
    for (local, &fi) in frames.iter().enumerate() {
        match sh.kind {
            SampleKind::Seg(_) => items.push((local, 0)),
            SampleKind::ColorCode(_) => items.extend(sh.per_frame[fi].iter().map(|&g| (local, g))),
        }
    }
    Ok(Chunk {
        frames,
        decoded,
        items,
    })
}

/// Chunk `k`, decoded by this thread (with the configured threads) unless another thread is on
/// it. The first request of a chunk newer than all before drops the older chunks from the cache
/// (batches still being built keep theirs alive) and starts decoding chunk `k + 1` on a
/// background thread, so that at most two chunks are held (one serving, one loading).
fn get_chunk(sh: &Arc<Shared>, k: usize) -> Result<Arc<Chunk>, SamplerError> {
    use std::sync::atomic::Ordering::Relaxed;
    let mut cache = lock(&sh.cache);
    if sh.n_chunks > 1 {
        let newest = sh.newest.load(Relaxed);
        if newest == usize::MAX || k > newest {
            sh.newest.store(k, Relaxed);
            cache.retain(|&key, _| key >= k);
            if let std::collections::btree_map::Entry::Vacant(e) = cache.entry(k + 1) {
                e.insert(Slot::Loading);
                let sh2 = sh.clone();
                std::thread::spawn(move || {
                    let r = load_chunk(&sh2, k + 1, 1);
                    let mut cache = lock(&sh2.cache);
                    if k + 1 >= sh2.newest.load(Relaxed) {
                        cache.insert(
                            k + 1,
                            match r {
                                Ok(c) => Slot::Ready(Arc::new(c)),
                                Err(e) => Slot::Failed(e.to_string()),
                            },
                        );
                    }
                    sh2.cond.notify_all();
                });
            }
        }
    }
    loop {
        match cache.get(&k) {
            Some(Slot::Ready(c)) => return Ok(c.clone()),
            Some(Slot::Failed(e)) => return Err(SamplerError::Sample(e.clone())),
            Some(Slot::Loading) => cache = sh.cond.wait(cache).unwrap_or_else(|e| e.into_inner()),
            None => {
                cache.insert(k, Slot::Loading);
                drop(cache);
                let r = load_chunk(sh, k, sh.cfg.threads);
                cache = lock(&sh.cache);
                cache.insert(
                    k,
                    match r {
                        Ok(c) => Slot::Ready(Arc::new(c)),
                        Err(e) => Slot::Failed(e.to_string()),
                    },
                );
                sh.cond.notify_all();
            }
        }
    }
}

#[derive(Debug, Default)]
struct Pipe {
    next_take: usize,
    next_yield: usize,
    ready: BTreeMap<usize, Result<Batch, SamplerError>>,
    stop: bool,
}

/// Batches of one epoch, in order, built ahead by worker threads (stopped and joined on drop).
#[derive(Debug)]
pub struct EpochBatches {
    state: Arc<(Mutex<Pipe>, Condvar)>,
    workers: Vec<JoinHandle<()>>,
    n: usize,
}

impl EpochBatches {
    fn start(sh: Arc<Shared>, first: u64, n: usize) -> Self {
        let state = Arc::new((Mutex::new(Pipe::default()), Condvar::new()));
        let prefetch = sh.cfg.prefetch;
        let workers = (0..sh.cfg.threads)
            .map(|_| {
                let (sh, state) = (sh.clone(), state.clone());
                std::thread::spawn(move || {
                    let mut ws = Workspace::default();
                    loop {
                        let b = {
                            let (m, cv) = &*state;
                            let mut p = lock(m);
                            while !p.stop
                                && p.next_take < n
                                && p.next_take >= p.next_yield + prefetch
                            {
                                p = cv.wait(p).unwrap_or_else(|e| e.into_inner());
                            }
                            if p.stop || p.next_take >= n {
                                return;
                            }
                            p.next_take += 1;
                            p.next_take - 1
                        };
                        // a panic in a builder (a bug) becomes the batch's error instead of a
                        // consumer waiting forever for the batch
                        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                            build_batch(&sh, first + b as u64, &mut ws)
                        }))
                        .unwrap_or_else(|_| {
                            Err(SamplerError::Sample(format!(
                                "building batch {} panicked",
                                first + b as u64
                            )))
                        });
                        if r.is_err() {
                            ws = Workspace::default();
                        }
                        let (m, cv) = &*state;
                        lock(m).ready.insert(b, r);
                        cv.notify_all();
                    }
                })
            })
            .collect();
        Self { state, workers, n }
    }

    /// Batches in the epoch.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True for an epoch of no batch.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The next batch in order (waiting for it), or `None` at the end of the epoch.
    pub fn next_batch(&mut self) -> Option<Result<Batch, SamplerError>> {
        let (m, cv) = &*self.state;
        let mut p = lock(m);
        if p.next_yield >= self.n {
            return None;
        }
        loop {
            let k = p.next_yield;
            if let Some(b) = p.ready.remove(&k) {
                p.next_yield += 1;
                cv.notify_all();
                return Some(b);
            }
            p = cv.wait(p).unwrap_or_else(|e| e.into_inner());
        }
    }
}

impl Iterator for EpochBatches {
    type Item = Result<Batch, SamplerError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_batch()
    }
}

impl Drop for EpochBatches {
    fn drop(&mut self) {
        {
            let (m, cv) = &*self.state;
            lock(m).stop = true;
            cv.notify_all();
        }
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::testdata::tiny_split;

    fn cc_kind(index: &SplitIndex) -> SampleKind {
        SampleKind::ColorCode(CcSettings {
            obj_ids: vec![1, 2],
            specs: [1, 2]
                .map(|o| index.colorcode_spec(o, None).unwrap())
                .to_vec(),
            boxes: [1, 2].map(|o| index.model_box(o).unwrap()).to_vec(),
            contour_threshold: index.contour_threshold,
            crop: 24,
            prob_downscale: 2,
            augment: true,
            occluder_p: 0.5,
            background_saturation: (1.0, 1.0),
            background_noise: (0.0, 0.0),
        })
    }

    fn seg_kind() -> SampleKind {
        SampleKind::Seg(SegSettings {
            obj_ids: vec![1, 2],
            contour_threshold: 5760,
            height: 24,
            width: 32,
            downscale: 2,
            augment: true,
            background_saturation: (1.0, 1.0),
            background_noise: (0.0, 0.0),
        })
    }

    fn run(
        index: &SplitIndex,
        kind: SampleKind,
        seed: u64,
        threads: usize,
        frames_in_memory: usize,
    ) -> Vec<Batch> {
        let cfg = SamplerConfig {
            seed,
            batch: 3,
            threads,
            prefetch: 2,
            frames_in_memory,
            uses_per_item: 1.0,
        };
        let s = Sampler::new(index.clone(), kind, cfg, 0.1).unwrap();
        let mut out: Vec<Batch> = s.epoch(1, 5).map(|b| b.unwrap()).collect();
        // the batch of the calling thread is the worker's
        assert_eq!(s.batch(5 + 2).unwrap(), out[2]);
        // a recycled buffer gives the same batch
        let b = out.pop().unwrap();
        s.recycle(b);
        out.push(s.batch(5 + 4).unwrap());
        out
    }

    #[test]
    fn batches_depend_on_the_seed_only() {
        let root = tiny_split("determinism", 4);
        let index = SplitIndex::open(&root, "train_synth", None).unwrap();
        for kind in [cc_kind(&index), seg_kind()] {
            let a = run(&index, kind.clone(), 7, 1, 0);
            let b = run(&index, kind.clone(), 7, 3, 0);
            let c = run(&index, kind.clone(), 8, 2, 0);
            assert_eq!(a.len(), 5);
            assert_eq!(a, b, "thread count changed the batches");
            assert_ne!(a, c, "another seed gave the same batches");
            assert_ne!(a[0], a[1]);
        }
    }

    #[test]
    fn chunks_of_frames_are_deterministic_and_cover_the_split() {
        let root = tiny_split("chunks", 6);
        let index = SplitIndex::open(&root, "train_synth", None).unwrap();
        let a = run(&index, seg_kind(), 3, 1, 2);
        let b = run(&index, seg_kind(), 3, 2, 2);
        assert_eq!(a, b);
        let cfg = SamplerConfig {
            seed: 3,
            batch: 3,
            threads: 1,
            prefetch: 2,
            frames_in_memory: 2,
            uses_per_item: 1.0,
        };
        let s = Sampler::new(index.clone(), seg_kind(), cfg, 0.1).unwrap();
        assert_eq!(
            (
                s.shared.chunk_frames,
                s.shared.n_chunks,
                s.shared.batches_per_chunk
            ),
            (2, 3, 1)
        );
        // one pass: chunks 0, 1, 2 hold every frame once
        let mut seen: Vec<usize> = (0..3).flat_map(|k| chunk_frames(&s.shared, k)).collect();
        seen.sort();
        assert_eq!(seen, (0..6).collect::<Vec<_>>());
        assert_ne!(
            chunk_frames(&s.shared, 0),
            chunk_frames(&s.shared, 3),
            "the second pass reorders"
        );
        for g in 0..7 {
            s.batch(g).unwrap();
        }
        assert!(
            lock(&s.shared.cache).len() <= 2,
            "more than two chunks held"
        );
    }

    #[test]
    fn a_sampler_refuses_bad_settings() {
        let root = tiny_split("refuse", 1);
        let index = SplitIndex::open(&root, "train_synth", None).unwrap();
        let cfg = SamplerConfig {
            batch: 0,
            ..SamplerConfig::default()
        };
        assert!(Sampler::new(index.clone(), seg_kind(), cfg, 0.1).is_err());
        let kind = match cc_kind(&index) {
            SampleKind::ColorCode(mut c) => {
                c.crop = 0;
                SampleKind::ColorCode(c)
            }
            k => k,
        };
        assert!(Sampler::new(index.clone(), kind, SamplerConfig::default(), 0.1).is_err());
        assert!(
            Sampler::new(
                index,
                cc_kind(&SplitIndex::open(&root, "train_synth", None).unwrap()),
                SamplerConfig::default(),
                1.1
            )
            .is_err()
        );
        assert!(SplitIndex::open(&root, "no_such_split", None).is_err());
    }
}

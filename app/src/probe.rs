//! Machine probes for `bench --probe`: fixed pieces of work timed next to every frame, to tell a
//! frame that was slow because the pipeline did more from one that was slow because the machine
//! ran slower (a VM host's other tenants, a hyper-thread sibling, clock changes).
//!
//! Each probe exercises one part of the core, so that which of them slows with the frames says
//! where the machine lost speed: a dependent multiply chain (the core's clock: no cache, no
//! execution-port pressure), independent vector multiply-adds (execution ports, shared with a
//! hyper-thread sibling), pointer chases through a buffer the size of the private L2 cache, of a
//! shared L3 slice and far beyond the L3 (memory latency: a chase visits the lines of its buffer
//! in one random cycle, so hardware prefetchers cannot hide it), and an in-order sweep of a
//! buffer larger than the L2 (bandwidth, as the nets' weight and activation passes use it).

use std::hint::black_box;
use std::time::Instant;

/// Bytes per cache line (x86-64 and the Arm cores of edge boards).
const LINE_BYTES: usize = 64;
/// `u32` slots per cache line: a chase buffer holds its next-line index in a line's first slot.
const LINE_SLOTS: usize = LINE_BYTES / 4;

/// The probes, in the order of [`ProbeTimes::us`].
pub const PROBE_NAMES: [&str; 6] = ["alu", "simd", "l2", "l3", "dram", "stream"];

/// One run of every probe, µs each (order: [`PROBE_NAMES`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ProbeTimes {
    /// Wall time of each probe, µs.
    pub us: [f64; PROBE_NAMES.len()],
}

/// The probes' buffers (about 74 MiB in all, allocated once by [`MachineProbe::new`]).
///
/// A run touches about 2.2 MiB of them (the L2 buffer, 1,000 lines of each of the other
/// chases, the 2 MiB sweep): it displaces part of the frame's cached data, so the next frame can
/// run a little slower; the probes diagnose, runs without them measure.
pub struct MachineProbe {
    /// Chase buffers: 128 KiB (within a core's L2), 8 MiB (within an L3 on a quiet machine),
    /// 64 MiB (memory).
    chases: [Vec<u32>; 3],
    /// Steps of each chase per run.
    steps: [usize; 3],
    /// Read in order by the bandwidth probe (2 MiB).
    sweep: Vec<u64>,
}

/// A buffer of `bytes / 64` cache lines whose first slots link the lines into one cycle in a
/// random order (Sattolo's algorithm, fixed seed: the same buffer on every run).
fn chase_buffer(bytes: usize) -> Vec<u32> {
    let lines = (bytes / LINE_BYTES).max(2);
    let mut order: Vec<u32> = (0..lines as u32).collect();
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    for i in (1..lines).rev() {
        // xorshift64*: a deterministic, good-enough shuffle without a dependency.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        let r = state.wrapping_mul(0x2545_f491_4f6c_dd1d);
        let j = (r % i as u64) as usize; // j < i: one cycle through every line
        order.swap(i, j);
    }
    let mut buf = vec![0u32; lines * LINE_SLOTS];
    for k in 0..lines {
        let from = order[k] as usize;
        let to = order[(k + 1) % lines];
        buf[from * LINE_SLOTS] = to;
    }
    buf
}

/// Follows `steps` links of a chase buffer from line 0; returns the line it ends on.
fn chase(buf: &[u32], steps: usize) -> u32 {
    let mut at = 0u32;
    for _ in 0..steps {
        // Every link is a line index below buf.len() / LINE_SLOTS (chase_buffer's invariant).
        at = buf.get(at as usize * LINE_SLOTS).copied().unwrap_or(0);
    }
    at
}

/// A chain of dependent shift-xor-multiplies (about 5 cycles a step): its time follows the core's
/// clock alone. (A plain multiply-add recurrence was folded by the compiler into far fewer
/// steps.)
fn alu(steps: usize) -> u64 {
    let mut x = black_box(0x0123_4567_89ab_cdef_u64);
    for _ in 0..steps {
        x = (x ^ (x >> 29)).wrapping_mul(0x5851_f42d_4c95_7f2d);
    }
    x
}

/// Eight independent chains of 8-lane f32 multiplies and adds: its time follows the execution
/// ports the core can give it.
fn simd(steps: usize) -> f32 {
    let mut acc = [[1.0f32; 8]; 8];
    let m = black_box([0.999_9f32; 8]);
    let c = black_box([1e-4f32; 8]);
    for _ in 0..steps {
        for a in acc.iter_mut() {
            for l in 0..8 {
                a[l] = a[l] * m[l] + c[l];
            }
        }
    }
    acc.iter().flatten().sum()
}

/// Sums a buffer in order with four accumulators (vectorised loads: its time follows the
/// bandwidth the core gets from the caches and memory). Public for the bench's control workload
/// (`benches/examples/machine_tail.rs`).
pub fn sweep(buf: &[u64]) -> u64 {
    let mut acc = [0u64; 4];
    for c in buf.chunks_exact(4) {
        for l in 0..4 {
            acc[l] = acc[l].wrapping_add(c[l]);
        }
    }
    acc.iter().fold(0, |a, &b| a.wrapping_add(b))
}

fn time_us(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64() * 1e6
}

impl MachineProbe {
    /// Allocates and links the chase buffers (a few hundred ms, once).
    pub fn new() -> Self {
        Self {
            chases: [
                chase_buffer(128 << 10),
                chase_buffer(8 << 20),
                chase_buffer(64 << 20),
            ],
            // The L2 buffer's 2,048 lines four times over (the first pass warms it).
            steps: [8_192, 1_000, 1_000],
            // Distinct values, so that the pages are really backed.
            sweep: (0..(2u64 << 20) / 8).collect(),
        }
    }

    /// Runs every probe once (about 1.1 ms on the 2-vCPU EPYC VM where it was written).
    pub fn run(&self) -> ProbeTimes {
        let mut us = [0.0; PROBE_NAMES.len()];
        us[0] = time_us(|| {
            black_box(alu(20_000));
        });
        us[1] = time_us(|| {
            black_box(simd(2_000));
        });
        for (k, (buf, &steps)) in self.chases.iter().zip(&self.steps).enumerate() {
            us[2 + k] = time_us(|| {
                black_box(chase(black_box(buf), steps));
            });
        }
        us[5] = time_us(|| {
            black_box(sweep(black_box(&self.sweep)));
        });
        ProbeTimes { us }
    }
}

impl Default for MachineProbe {
    fn default() -> Self {
        Self::new()
    }
}

/// Median of `v` (NaN when empty); sorts `v`.
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    crate::cputime::percentile(v, 0.5)
}

/// How the probes ran next to the slow frames of a run against next to the others.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProbeSplit {
    /// Frames whose time was at least the threshold times the run's median.
    pub slow_frames: usize,
    /// Frames below it.
    pub other_frames: usize,
    /// Per probe: its median time over the run, µs.
    pub median_us: [f64; PROBE_NAMES.len()],
    /// Per probe: the median of its time over the slow frames, divided by `median_us` (NaN
    /// without slow frames).
    pub slow_ratio: [f64; PROBE_NAMES.len()],
    /// Per probe: the same over the other frames.
    pub other_ratio: [f64; PROBE_NAMES.len()],
}

/// Splits `frames` (frame time ms, its probe run) at `threshold` x the median frame time and
/// compares the probes on both sides: a probe whose ratio is as high next to the slow frames as
/// the frames' own says the machine, not the pipeline, was slower then.
pub fn split_by_frame_time(frames: &[(f64, ProbeTimes)], threshold: f64) -> ProbeSplit {
    let median_ms = median(&mut frames.iter().map(|f| f.0).collect::<Vec<_>>());
    let mut median_us = [f64::NAN; PROBE_NAMES.len()];
    let mut slow_ratio = [f64::NAN; PROBE_NAMES.len()];
    let mut other_ratio = [f64::NAN; PROBE_NAMES.len()];
    let is_slow = |ms: f64| ms >= threshold * median_ms;
    for k in 0..PROBE_NAMES.len() {
        median_us[k] = median(&mut frames.iter().map(|f| f.1.us[k]).collect::<Vec<_>>());
        let side = |slow: bool| {
            let mut v: Vec<f64> = frames
                .iter()
                .filter(|f| is_slow(f.0) == slow)
                .map(|f| f.1.us[k])
                .collect();
            median(&mut v) / median_us[k]
        };
        slow_ratio[k] = side(true);
        other_ratio[k] = side(false);
    }
    let slow_frames = frames.iter().filter(|f| is_slow(f.0)).count();
    ProbeSplit {
        slow_frames,
        other_frames: frames.len() - slow_frames,
        median_us,
        slow_ratio,
        other_ratio,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chase_buffer_is_one_cycle_through_every_line() {
        for bytes in [128, 4096, 256 << 10] {
            let buf = chase_buffer(bytes);
            let lines = bytes / LINE_BYTES;
            assert_eq!(buf.len(), lines * LINE_SLOTS);
            let mut seen = vec![false; lines];
            let mut at = 0usize;
            for _ in 0..lines {
                assert!(!seen[at], "line {at} visited twice in {bytes} bytes");
                seen[at] = true;
                at = buf[at * LINE_SLOTS] as usize;
            }
            assert_eq!(at, 0, "the chase returns to its start after every line");
            assert!(seen.iter().all(|&s| s));
            // The same buffer on every call (fixed seed).
            assert_eq!(buf, chase_buffer(bytes));
        }
    }

    #[test]
    fn chase_follows_the_links() {
        let buf = chase_buffer(4096);
        let one = buf[0];
        assert_eq!(chase(&buf, 1), one);
        assert_eq!(chase(&buf, 2), buf[one as usize * LINE_SLOTS]);
        assert_eq!(chase(&buf, 64), 0, "64 lines: back at line 0");
    }

    #[test]
    fn every_probe_takes_time() {
        let p = MachineProbe::new();
        let t = p.run();
        for (k, us) in t.us.iter().enumerate() {
            assert!(
                us.is_finite() && *us > 0.0,
                "{} took {us} us",
                PROBE_NAMES[k]
            );
        }
    }

    #[test]
    fn the_split_finds_the_probe_that_slowed_with_the_frames() {
        // 90 frames at 10 ms with every probe at 100 us, 10 at 15 ms whose l3 probe took 150 us.
        let mut frames = Vec::new();
        for i in 0..100 {
            let slow = i % 10 == 3;
            let mut us = [100.0; PROBE_NAMES.len()];
            if slow {
                us[3] = 150.0;
            }
            frames.push((if slow { 15.0 } else { 10.0 }, ProbeTimes { us }));
        }
        let s = split_by_frame_time(&frames, 1.3);
        assert_eq!((s.slow_frames, s.other_frames), (10, 90));
        assert_eq!(s.median_us, [100.0; PROBE_NAMES.len()]);
        assert_eq!(s.slow_ratio, [1.0, 1.0, 1.0, 1.5, 1.0, 1.0]);
        assert_eq!(s.other_ratio, [1.0; PROBE_NAMES.len()]);
        // No slow frame: NaN on that side, not a panic.
        let s = split_by_frame_time(&frames[..3], 1.3);
        assert_eq!(s.slow_frames, 0);
        assert!(s.slow_ratio.iter().all(|r| r.is_nan()));
        assert!(split_by_frame_time(&[], 1.3).median_us[0].is_nan());
    }
}

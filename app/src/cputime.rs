//! Thread CPU time, to tell a frame's own latency from time the core was taken away from it
//! (other processes, or a virtual machine's host: the dev machines' 1000-frame maxima were
//! 1.6-2.4x the median with a p99 of 1.2-1.4x).

/// CPU time consumed by the calling thread so far, ns; `None` where the platform has no
/// per-thread CPU clock (non-Linux) or the call fails.
pub fn thread_cpu_ns() -> Option<u64> {
    #[cfg(target_os = "linux")]
    {
        linux_thread_cpu_ns()
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

#[cfg(target_os = "linux")]
// An FFI call into the C library that only writes the timespec it is given.
#[allow(unsafe_code)]
fn linux_thread_cpu_ns() -> Option<u64> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec that outlives the call; clock_gettime writes
    // only it and has no other effect.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if r != 0 {
        return None;
    }
    let s = u64::try_from(ts.tv_sec).ok()?;
    let ns = u64::try_from(ts.tv_nsec).ok()?;
    Some(s.saturating_mul(1_000_000_000).saturating_add(ns))
}

/// What the calling thread's kernel accounting says of it so far (`getrusage(RUSAGE_THREAD)`):
/// the part of a frame spent in the kernel and the page faults it took, to tell a slow frame
/// that did more work (faults, system calls) from one whose core simply ran slower.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ThreadUsage {
    /// CPU time in the kernel, ns (the clock's granularity: 1 µs).
    pub system_ns: u64,
    /// Page faults served without I/O.
    pub minor_faults: u64,
    /// Page faults that needed I/O.
    pub major_faults: u64,
    /// Times the thread was switched out while it could still run.
    pub involuntary_switches: u64,
}

impl ThreadUsage {
    /// What happened between `earlier` and `self` (counters saturate at zero).
    pub fn since(&self, earlier: &ThreadUsage) -> ThreadUsage {
        ThreadUsage {
            system_ns: self.system_ns.saturating_sub(earlier.system_ns),
            minor_faults: self.minor_faults.saturating_sub(earlier.minor_faults),
            major_faults: self.major_faults.saturating_sub(earlier.major_faults),
            involuntary_switches: self
                .involuntary_switches
                .saturating_sub(earlier.involuntary_switches),
        }
    }
}

/// The calling thread's [`ThreadUsage`] so far; `None` where the platform has no per-thread
/// resource usage (non-Linux) or the call fails.
pub fn thread_usage() -> Option<ThreadUsage> {
    #[cfg(target_os = "linux")]
    {
        linux_thread_usage()
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

#[cfg(target_os = "linux")]
// An FFI call into the C library that only writes the rusage it is given.
#[allow(unsafe_code)]
fn linux_thread_usage() -> Option<ThreadUsage> {
    // SAFETY: rusage is plain data (integers and timevals); all zeros is a valid value.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid, writable rusage that outlives the call; getrusage writes only it.
    let r = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut ru) };
    if r != 0 {
        return None;
    }
    let s = u64::try_from(ru.ru_stime.tv_sec).ok()?;
    let us = u64::try_from(ru.ru_stime.tv_usec).ok()?;
    Some(ThreadUsage {
        system_ns: s
            .saturating_mul(1_000_000_000)
            .saturating_add(us.saturating_mul(1000)),
        minor_faults: u64::try_from(ru.ru_minflt).ok()?,
        major_faults: u64::try_from(ru.ru_majflt).ok()?,
        involuntary_switches: u64::try_from(ru.ru_nivcsw).ok()?,
    })
}

/// Steal time of every CPU so far, in clock ticks (`/proc/stat`'s `cpu` line, 8th value): the
/// time a virtual machine's host ran something else while a vCPU had work. `None` off Linux
/// or where the file does not say.
pub fn steal_ticks() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    parse_steal_ticks(&stat)
}

/// The steal ticks of `/proc/stat` text (the summed `cpu` line).
fn parse_steal_ticks(stat: &str) -> Option<u64> {
    let line = stat.lines().find(|l| l.starts_with("cpu "))?;
    // user nice system idle iowait irq softirq steal ...
    line.split_whitespace().nth(8)?.parse().ok()
}

/// Milliseconds per `/proc/stat` tick (`sysconf(_SC_CLK_TCK)`, 100 Hz on every Linux seen).
pub fn ms_per_tick() -> Option<f64> {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: sysconf reads a constant of the C library; it has no side effect.
        #[allow(unsafe_code)]
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
        (hz > 0).then(|| 1000.0 / hz as f64)
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

/// Nearest-rank percentile `q` (0..=1) of ascending `sorted` values; NaN when empty. The
/// bench's one definition (its tables, the probe split, the control workload's report).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// Latency of the frames that kept their core: the frames whose wall time exceeds their thread
/// CPU time by less than `off_cpu_ms`, and how many did not.
#[derive(Clone, Debug, PartialEq)]
pub struct OnCpuFrames {
    /// Wall times (ms) of the frames that stayed on the CPU, sorted ascending.
    pub kept_ms: Vec<f64>,
    /// Frames that were off the CPU for `off_cpu_ms` or longer.
    pub preempted: usize,
    /// Largest off-CPU time of any frame (wall - thread CPU), ms.
    pub max_off_cpu_ms: f64,
}

/// Splits `(wall ms, thread CPU ms)` pairs by their off-CPU time (wall - CPU) at
/// `off_cpu_ms` (ms, >= 0).
pub fn on_cpu_frames(frames: &[(f64, f64)], off_cpu_ms: f64) -> OnCpuFrames {
    let mut kept_ms = Vec::with_capacity(frames.len());
    let mut preempted = 0;
    let mut max_off_cpu_ms = 0.0f64;
    for &(wall, cpu) in frames {
        let off = (wall - cpu).max(0.0);
        max_off_cpu_ms = max_off_cpu_ms.max(off);
        if off < off_cpu_ms {
            kept_ms.push(wall);
        } else {
            preempted += 1;
        }
    }
    kept_ms.sort_by(f64::total_cmp);
    OnCpuFrames {
        kept_ms,
        preempted,
        max_off_cpu_ms,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thread_cpu_time_follows_work_and_not_sleep() {
        let t0 = std::time::Instant::now();
        let c0 = thread_cpu_ns();
        if !cfg!(target_os = "linux") {
            assert_eq!(c0, None);
            return;
        }
        let Some(c0) = c0 else {
            panic!("Linux has a thread CPU clock");
        };
        // Busy for 30 ms of wall time, then asleep for 30 ms.
        let mut x = 0u64;
        while t0.elapsed().as_millis() < 30 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        let c1 = thread_cpu_ns().unwrap_or(0);
        std::thread::sleep(std::time::Duration::from_millis(30));
        let c2 = thread_cpu_ns().unwrap_or(0);
        let busy_ms = (c1 - c0) as f64 / 1e6;
        let sleep_ms = (c2 - c1) as f64 / 1e6;
        // Busy CPU time is at most the wall time, and most of it on any sane machine.
        assert!(
            busy_ms <= t0.elapsed().as_secs_f64() * 1e3 + 1.0,
            "{busy_ms}"
        );
        assert!(busy_ms > 5.0, "busy {busy_ms} ms");
        assert!(sleep_ms < 5.0, "asleep {sleep_ms} ms");
    }

    #[test]
    fn thread_usage_counts_the_faults_of_fresh_pages() {
        let u0 = thread_usage();
        if !cfg!(target_os = "linux") {
            assert_eq!(u0, None);
            return;
        }
        let Some(u0) = u0 else {
            panic!("Linux has RUSAGE_THREAD");
        };
        // 64 MiB: above glibc's largest mmap threshold (32 MiB), so a fresh mapping whatever
        // was freed before; touching one byte per 4 KiB page faults each page in once.
        let mut v: Vec<u8> = Vec::with_capacity(64 << 20);
        let p = v.spare_capacity_mut();
        for i in (0..p.len()).step_by(4096) {
            p[i].write(1);
        }
        std::hint::black_box(&v);
        let Some(u1) = thread_usage() else {
            panic!("the second getrusage failed");
        };
        let d = u1.since(&u0);
        // Transparent huge pages could serve it in 32 faults of 2 MiB; base pages in 16384.
        assert!(d.minor_faults >= 32, "{d:?}");
        assert_eq!(u0.since(&u1).minor_faults, 0, "saturates");
    }

    #[test]
    fn steal_ticks_are_read_from_the_summed_cpu_line() {
        let stat = "cpu  176706 0 8616 66477 448 0 88 4506 0 0\n\
                    cpu0 98305 0 3988 23910 120 0 16 2081 0 0\n\
                    intr 1 2 3\n";
        assert_eq!(parse_steal_ticks(stat), Some(4506));
        // Old kernels without the steal column, or no cpu line: nothing, not a panic.
        assert_eq!(parse_steal_ticks("cpu  1 2 3 4 5 6 7\n"), None);
        assert_eq!(parse_steal_ticks("cpu0 1 2 3 4 5 6 7 8\n"), None);
        assert_eq!(parse_steal_ticks(""), None);
        if cfg!(target_os = "linux") {
            assert!(
                steal_ticks().is_some(),
                "Linux's /proc/stat has a steal column"
            );
            let ms = ms_per_tick().unwrap_or(f64::NAN);
            assert!(ms > 0.0 && ms <= 10.0, "{ms}");
        }
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(percentile(&v, 0.5), 3.0);
        assert_eq!(
            percentile(&v[..4], 0.5),
            2.0,
            "the lower middle of an even count"
        );
        assert_eq!(percentile(&v, 0.99), 5.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert!(percentile(&[], 0.5).is_nan());
    }

    #[test]
    fn frames_are_split_by_their_off_cpu_time() {
        let frames = [
            (10.0, 9.8),
            (30.0, 10.0),
            (11.0, 11.2),
            (12.0, 10.5),
            (9.0, 8.9),
        ];
        let s = on_cpu_frames(&frames, 1.0);
        assert_eq!(s.kept_ms, vec![9.0, 10.0, 11.0]);
        assert_eq!(s.preempted, 2);
        assert!((s.max_off_cpu_ms - 20.0).abs() < 1e-12);
        assert_eq!(on_cpu_frames(&[], 1.0).kept_ms, Vec::<f64>::new());
    }
}

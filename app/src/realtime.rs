//! Scheduling of the threads that run frames, for latency-bounded deployment: pinning to CPUs,
//! a real-time (`SCHED_FIFO`) priority, and memory locked into RAM.
//!
//! A frame's work is fixed (the same nets, no allocation in the core, no page fault in the steady
//! state: `sccn bench` counts them), so what remains of its latency spread is what the operating
//! system does around it: other threads taking its core, the thread moving between cores and
//! warming new caches, pages written out under memory pressure. These options take those away
//! where the system allows it. They never change a result: the same pose bits with and without.
//!
//! Threads are numbered in the order they start running frames: with `--workers N` and
//! `--instance-threads T`, worker `w`'s frame thread is `w * T` and its instance threads follow
//! it; thread `i` is pinned to `cpus[i % cpus.len()]`. Linux only (elsewhere asking for any of
//! these is an error, not a silent no-op).

use std::fmt;
use std::time::Instant;

use sccn_core::estimator::Clock;

/// `std::time::Instant` as the core's [`Clock`].
#[derive(Debug, Clone, Copy)]
pub struct StdClock {
    origin: Instant,
}

impl Default for StdClock {
    fn default() -> Self {
        Self {
            origin: Instant::now(),
        }
    }
}

impl Clock for StdClock {
    fn now_ns(&mut self) -> u64 {
        u64::try_from(self.origin.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

/// Where and how the threads that run frames are scheduled (CLI flags of `estimate`, `eval`,
/// `bench` and `stream`, in both runners). The default changes nothing.
#[derive(clap::Args, Debug, Clone, Default, PartialEq, Eq)]
pub struct ThreadPlacement {
    /// Pin the threads that run frames to these CPUs (comma-separated CPU numbers, as in
    /// `taskset -c`), in the order the threads start: a worker's frame thread, then its
    /// instance threads, then the next worker's; the list repeats when there are more threads.
    /// A backend's own worker threads (tract's `--threads` > 1, ONNX Runtime's `--threads`) are
    /// started with the nets, before placement, and are not placed: use one net thread with it.
    #[arg(long, value_name = "CPUS", value_delimiter = ',', num_args = 1..)]
    pub pin_cpus: Option<Vec<usize>>,
    /// Run those threads under `SCHED_FIFO` at this priority (1-99): no ordinary thread takes
    /// their core while they run a frame. Needs CAP_SYS_NICE or an rtprio limit (`ulimit -r`).
    /// Linux throttles real-time threads that never sleep (by default 50 ms of every second,
    /// `/proc/sys/kernel/sched_rt_runtime_us`); a camera loop that waits for frames is not
    /// affected, a back-to-back bench is.
    #[arg(long, value_name = "PRIORITY", value_parser = clap::value_parser!(u8).range(1..=99))]
    pub fifo_priority: Option<u8>,
    /// Lock the process's memory into RAM, present and future (`mlockall`): no page of the nets
    /// or buffers is written out and faulted back in mid-frame. Needs CAP_IPC_LOCK or a large
    /// enough `ulimit -l`.
    #[arg(long)]
    pub lock_memory: bool,
}

/// Why a [`ThreadPlacement`] could not be applied.
#[derive(Debug)]
pub enum PlacementError {
    /// A CPU in `--pin-cpus` is not one this process may run on.
    NoSuchCpu {
        /// The CPU asked for.
        cpu: usize,
        /// The CPUs this process may run on.
        allowed: Vec<usize>,
    },
    /// `--pin-cpus` was given an empty list.
    NoCpus,
    /// The kernel refused the CPU affinity.
    Affinity {
        /// The CPU asked for.
        cpu: usize,
        /// The error the kernel gave.
        source: std::io::Error,
    },
    /// The kernel refused the real-time priority (most often: no permission).
    Priority {
        /// The priority asked for (1-99).
        priority: u8,
        /// The error the kernel gave.
        source: std::io::Error,
    },
    /// The kernel refused to lock the memory (most often: no permission or `ulimit -l`).
    LockMemory(std::io::Error),
    /// These options exist on Linux only.
    Unsupported,
}

impl fmt::Display for PlacementError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoSuchCpu { cpu, allowed } => write!(
                f,
                "--pin-cpus: CPU {cpu} is not one this process may run on (allowed: {})",
                cpu_list(allowed)
            ),
            Self::NoCpus => write!(f, "--pin-cpus: no CPU given"),
            Self::Affinity { cpu, source } => {
                write!(f, "cannot pin a frame thread to CPU {cpu}: {source}")
            }
            Self::Priority { priority, source } => write!(
                f,
                "cannot give a frame thread SCHED_FIFO priority {priority}: {source} (needs \
                 CAP_SYS_NICE, root, or an rtprio limit of at least {priority}: `ulimit -r`)"
            ),
            Self::LockMemory(source) => write!(
                f,
                "cannot lock the process's memory (--lock-memory): {source} (needs \
                 CAP_IPC_LOCK, root, or a large enough `ulimit -l`)"
            ),
            Self::Unsupported => write!(
                f,
                "--pin-cpus, --fifo-priority and --lock-memory are supported on Linux only"
            ),
        }
    }
}

impl std::error::Error for PlacementError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Affinity { source, .. } | Self::Priority { source, .. } => Some(source),
            Self::LockMemory(source) => Some(source),
            _ => None,
        }
    }
}

fn cpu_list(cpus: &[usize]) -> String {
    let v: Vec<String> = cpus.iter().map(|c| c.to_string()).collect();
    v.join(",")
}

impl ThreadPlacement {
    /// True when nothing is asked for (the calls below then do nothing).
    pub fn is_default(&self) -> bool {
        self.pin_cpus.is_none() && self.fifo_priority.is_none() && !self.lock_memory
    }

    /// One line for a run's header, e.g. "frame threads pinned to CPUs 0,1, SCHED_FIFO
    /// priority 50, memory locked"; `None` for the default.
    pub fn describe(&self) -> Option<String> {
        let mut parts = Vec::new();
        if let Some(cpus) = &self.pin_cpus {
            parts.push(format!("pinned to CPUs {}", cpu_list(cpus)));
        }
        if let Some(p) = self.fifo_priority {
            parts.push(format!("SCHED_FIFO priority {p}"));
        }
        let threads = (!parts.is_empty()).then(|| format!("frame threads {}", parts.join(", ")));
        match (threads, self.lock_memory) {
            (None, false) => None,
            (Some(t), false) => Some(t),
            (None, true) => Some(String::from("memory locked")),
            (Some(t), true) => Some(format!("{t}, memory locked")),
        }
    }

    /// The CPU thread `index` is pinned to, if any.
    pub fn cpu_for(&self, index: usize) -> Option<usize> {
        let cpus = self.pin_cpus.as_deref()?;
        cpus.get(index % cpus.len().max(1)).copied()
    }

    /// Checks the request against this process before any thread starts (every CPU must be one
    /// the process may run on), and locks the memory if asked. Call once, on the main thread.
    pub fn prepare_process(&self) -> Result<(), PlacementError> {
        if self.is_default() {
            return Ok(());
        }
        if !cfg!(target_os = "linux") {
            return Err(PlacementError::Unsupported);
        }
        if let Some(cpus) = &self.pin_cpus {
            if cpus.is_empty() {
                return Err(PlacementError::NoCpus);
            }
            let allowed = os::allowed_cpus().map_err(|source| PlacementError::Affinity {
                cpu: cpus[0],
                source,
            })?;
            if let Some(&cpu) = cpus.iter().find(|c| !allowed.contains(c)) {
                return Err(PlacementError::NoSuchCpu { cpu, allowed });
            }
        }
        if self.lock_memory {
            os::lock_memory().map_err(PlacementError::LockMemory)?;
        }
        Ok(())
    }

    /// Applies the pinning and the priority to the calling thread, the `index`-th thread that
    /// runs frames (see the module docs for the numbering).
    pub fn apply_to_current_thread(&self, index: usize) -> Result<(), PlacementError> {
        if self.pin_cpus.is_none() && self.fifo_priority.is_none() {
            return Ok(());
        }
        if !cfg!(target_os = "linux") {
            return Err(PlacementError::Unsupported);
        }
        if let Some(cpu) = self.cpu_for(index) {
            os::pin_current_thread(cpu)
                .map_err(|source| PlacementError::Affinity { cpu, source })?;
        } else if self.pin_cpus.is_some() {
            return Err(PlacementError::NoCpus);
        }
        if let Some(priority) = self.fifo_priority {
            os::set_fifo_priority(priority)
                .map_err(|source| PlacementError::Priority { priority, source })?;
        }
        Ok(())
    }

    /// The real-time throttling in force, when a FIFO priority is asked for and the kernel
    /// throttles: `(runtime µs, period µs)` from `/proc/sys/kernel/sched_rt_*`.
    pub fn rt_throttling(&self) -> Option<(u64, u64)> {
        self.fifo_priority?;
        let read = |name: &str| -> Option<i64> {
            std::fs::read_to_string(format!("/proc/sys/kernel/{name}"))
                .ok()?
                .trim()
                .parse()
                .ok()
        };
        // -1 (no throttling) does not convert.
        let runtime = u64::try_from(read("sched_rt_runtime_us")?).ok()?;
        let period = u64::try_from(read("sched_rt_period_us")?).ok()?;
        (runtime < period).then_some((runtime, period))
    }
}

/// The calling thread's CPU affinity and scheduling policy, as the kernel reports them: the
/// CPUs it may run on and its `SCHED_FIFO` priority (`None` for another policy). Linux only.
pub fn current_thread_schedule() -> std::io::Result<(Vec<usize>, Option<u8>)> {
    os::current_thread_schedule()
}

#[cfg(target_os = "linux")]
// FFI calls into the C library's scheduling functions on the calling thread; each writes only
// the structures it is given (see the SAFETY notes).
#[allow(unsafe_code)]
mod os {
    use std::io;

    fn empty_set() -> libc::cpu_set_t {
        // SAFETY: cpu_set_t is a plain bit array; all zeros is the empty set.
        unsafe { std::mem::zeroed() }
    }

    fn set_cpus(set: &libc::cpu_set_t) -> Vec<usize> {
        let bits = 8 * std::mem::size_of::<libc::cpu_set_t>();
        // SAFETY: CPU_ISSET reads one bit of `set`, `c` < the set's size in bits.
        (0..bits)
            .filter(|&c| unsafe { libc::CPU_ISSET(c, set) })
            .collect()
    }

    fn affinity_of_current_thread() -> io::Result<Vec<usize>> {
        let mut set = empty_set();
        // SAFETY: pid 0 is the calling thread; the kernel writes at most `size_of` bytes to
        // `set`, which lives across the call.
        let r =
            unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
        if r != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(set_cpus(&set))
    }

    pub fn allowed_cpus() -> io::Result<Vec<usize>> {
        affinity_of_current_thread()
    }

    pub fn pin_current_thread(cpu: usize) -> io::Result<()> {
        let bits = 8 * std::mem::size_of::<libc::cpu_set_t>();
        if cpu >= bits {
            return Err(io::Error::from_raw_os_error(libc::EINVAL));
        }
        let mut set = empty_set();
        // SAFETY: CPU_SET writes one bit of `set`; `cpu` < the set's size in bits (checked).
        unsafe { libc::CPU_SET(cpu, &mut set) };
        // SAFETY: pid 0 is the calling thread; the kernel only reads `set`.
        let r = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
        if r != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(())
    }

    pub fn set_fifo_priority(priority: u8) -> io::Result<()> {
        let param = libc::sched_param {
            sched_priority: i32::from(priority),
        };
        // SAFETY: pthread_self is the calling thread, alive during the call; `param` is only
        // read.
        let r =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if r != 0 {
            return Err(io::Error::from_raw_os_error(r));
        }
        Ok(())
    }

    pub fn lock_memory() -> io::Result<()> {
        // SAFETY: mlockall takes flags only and changes no memory contents.
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if r != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(())
    }

    pub fn current_thread_schedule() -> io::Result<(Vec<usize>, Option<u8>)> {
        let cpus = affinity_of_current_thread()?;
        let mut policy = 0;
        let mut param = libc::sched_param { sched_priority: 0 };
        // SAFETY: pthread_self is the calling thread; both out-parameters live across the call.
        let r =
            unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
        if r != 0 {
            return Err(io::Error::from_raw_os_error(r));
        }
        let fifo = (policy == libc::SCHED_FIFO)
            .then(|| u8::try_from(param.sched_priority).ok())
            .flatten();
        Ok((cpus, fifo))
    }
}

#[cfg(not(target_os = "linux"))]
mod os {
    use std::io;

    fn unsupported<T>() -> io::Result<T> {
        Err(io::Error::new(
            io::ErrorKind::Unsupported,
            "thread placement is supported on Linux only",
        ))
    }

    pub fn allowed_cpus() -> io::Result<Vec<usize>> {
        unsupported()
    }
    pub fn pin_current_thread(_cpu: usize) -> io::Result<()> {
        unsupported()
    }
    pub fn set_fifo_priority(_priority: u8) -> io::Result<()> {
        unsupported()
    }
    pub fn lock_memory() -> io::Result<()> {
        unsupported()
    }
    pub fn current_thread_schedule() -> io::Result<(Vec<usize>, Option<u8>)> {
        unsupported()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threads_cycle_through_the_cpu_list() {
        let p = ThreadPlacement {
            pin_cpus: Some(vec![3, 1]),
            ..Default::default()
        };
        let cpus: Vec<_> = (0..5).map(|i| p.cpu_for(i)).collect();
        assert_eq!(cpus, [Some(3), Some(1), Some(3), Some(1), Some(3)]);
        assert_eq!(ThreadPlacement::default().cpu_for(0), None);
        assert!(ThreadPlacement::default().is_default());
        assert!(!p.is_default());
        assert_eq!(ThreadPlacement::default().describe(), None);
        assert_eq!(
            p.describe().as_deref(),
            Some("frame threads pinned to CPUs 3,1")
        );
        let all = ThreadPlacement {
            pin_cpus: Some(vec![0]),
            fifo_priority: Some(50),
            lock_memory: true,
        };
        assert_eq!(
            all.describe().as_deref(),
            Some("frame threads pinned to CPUs 0, SCHED_FIFO priority 50, memory locked")
        );
    }

    #[test]
    fn the_default_changes_nothing() {
        let before = current_thread_schedule();
        let p = ThreadPlacement::default();
        assert!(p.prepare_process().is_ok());
        assert!(p.apply_to_current_thread(0).is_ok());
        assert_eq!(p.rt_throttling(), None);
        if let (Ok(a), Ok(b)) = (before, current_thread_schedule()) {
            assert_eq!(a, b);
        }
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_thread_is_pinned_to_its_cpu() {
        let Ok((allowed, _)) = current_thread_schedule() else {
            panic!("Linux reports a thread's affinity");
        };
        let cpu = *allowed.last().unwrap_or(&0);
        let p = ThreadPlacement {
            pin_cpus: Some(vec![cpu]),
            ..Default::default()
        };
        assert!(p.prepare_process().is_ok());
        // On a thread of its own, so the test harness's threads keep their affinity.
        let got = std::thread::spawn(move || {
            p.apply_to_current_thread(7).map_err(|e| e.to_string())?;
            current_thread_schedule().map_err(|e| e.to_string())
        })
        .join()
        .unwrap_or_else(|_| Err(String::from("panicked")));
        assert_eq!(got.map(|(cpus, _)| cpus), Ok(vec![cpu]));
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_cpu_the_process_may_not_use_is_refused_before_any_thread_starts() {
        let p = ThreadPlacement {
            pin_cpus: Some(vec![0, 100_000]),
            ..Default::default()
        };
        match p.prepare_process() {
            Err(PlacementError::NoSuchCpu { cpu, allowed }) => {
                assert_eq!(cpu, 100_000);
                assert!(!allowed.is_empty());
            }
            other => panic!("{other:?}"),
        }
        let e = PlacementError::NoSuchCpu {
            cpu: 9,
            allowed: vec![0, 1],
        };
        assert_eq!(
            e.to_string(),
            "--pin-cpus: CPU 9 is not one this process may run on (allowed: 0,1)"
        );
        let empty = ThreadPlacement {
            pin_cpus: Some(vec![]),
            ..Default::default()
        };
        assert!(matches!(
            empty.prepare_process(),
            Err(PlacementError::NoCpus)
        ));
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_fifo_priority_is_set_or_refused_with_the_reason() {
        let p = ThreadPlacement {
            fifo_priority: Some(10),
            ..Default::default()
        };
        let got = std::thread::spawn(move || match p.apply_to_current_thread(0) {
            Ok(()) => current_thread_schedule()
                .map(|(_, fifo)| fifo)
                .map_err(|e| e.to_string()),
            Err(e) => Err(e.to_string()),
        })
        .join()
        .unwrap_or_else(|_| Err(String::from("panicked")));
        match got {
            // Root or CAP_SYS_NICE (the dev VMs run as root): the kernel reports the policy.
            Ok(fifo) => assert_eq!(fifo, Some(10)),
            // Without permission: a typed error that says what is missing.
            Err(e) => assert!(
                e.contains("SCHED_FIFO priority 10") && e.contains("CAP_SYS_NICE"),
                "{e}"
            ),
        }
    }
}

//! Waiting for new files in a directory, for `stream --dir --follow`.
//!
//! Polling the directory every `--poll-ms` adds up to that interval to every frame's latency
//! (half of it on average: 10 ms at the default 20 ms, more than half a frame). On Linux the
//! wait is an inotify watch instead: the stream wakes as soon as a file is renamed into the
//! directory or closed after writing, and the poll interval only bounds how long a wait lasts
//! (a safety net for file systems that do not report events, e.g. some network mounts).
//! Elsewhere, or when inotify cannot be set up, it falls back to sleeping.

use std::path::Path;
use std::time::Duration;

/// How a stream waits for new files.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum WatchMode {
    /// Linux inotify: wake on a file renamed into or written in the directory (at most
    /// `--poll-ms` per wait); sleeping where inotify is not available.
    #[default]
    Notify,
    /// Sleep `--poll-ms` between looks at the directory.
    Poll,
}

/// Why a [`DirWatch::wait`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Woke {
    /// The directory reported a change.
    Event,
    /// The wait's time ran out (or the watch only sleeps).
    Timeout,
}

/// A directory watch (see the module docs).
#[derive(Debug)]
pub struct DirWatch {
    #[cfg(target_os = "linux")]
    fd: Option<linux::Inotify>,
}

impl DirWatch {
    /// Watches `dir`. With [`WatchMode::Notify`] on Linux the watch is set up now, before the
    /// first look at the directory, so no file that arrives later is missed; if that fails the
    /// watch sleeps instead (and [`DirWatch::is_notified`] says so).
    pub fn new(dir: &Path, mode: WatchMode) -> Self {
        #[cfg(target_os = "linux")]
        {
            let fd = match mode {
                WatchMode::Notify => linux::Inotify::watch(dir).ok(),
                WatchMode::Poll => None,
            };
            Self { fd }
        }
        #[cfg(not(target_os = "linux"))]
        {
            let _ = (dir, mode);
            Self {}
        }
    }

    /// True when waits end on the directory's events (inotify), not only on time.
    pub fn is_notified(&self) -> bool {
        #[cfg(target_os = "linux")]
        {
            self.fd.is_some()
        }
        #[cfg(not(target_os = "linux"))]
        {
            false
        }
    }

    /// Waits until the directory reports a change or `timeout` passes; the events are
    /// consumed (the caller lists the directory afterwards).
    pub fn wait(&mut self, timeout: Duration) -> Woke {
        #[cfg(target_os = "linux")]
        if let Some(fd) = &self.fd {
            return match fd.wait(timeout) {
                Ok(true) => Woke::Event,
                Ok(false) => Woke::Timeout,
                // A failing watch degrades to sleeping for the rest of the stream.
                Err(_) => {
                    self.fd = None;
                    std::thread::sleep(timeout);
                    Woke::Timeout
                }
            };
        }
        std::thread::sleep(timeout);
        Woke::Timeout
    }
}

#[cfg(target_os = "linux")]
// FFI calls into the C library's inotify and poll functions on a file descriptor this module
// owns (see the SAFETY notes).
#[allow(unsafe_code)]
mod linux {
    use std::io;
    use std::os::unix::ffi::OsStrExt;
    use std::path::Path;
    use std::time::Duration;

    /// An inotify descriptor watching one directory; closed on drop.
    #[derive(Debug)]
    pub struct Inotify(i32);

    impl Inotify {
        pub fn watch(dir: &Path) -> io::Result<Self> {
            let mut path = dir.as_os_str().as_bytes().to_vec();
            if path.contains(&0) {
                return Err(io::Error::from(io::ErrorKind::InvalidInput));
            }
            path.push(0);
            // SAFETY: takes flags only; returns a new descriptor or -1.
            let fd = unsafe { libc::inotify_init1(libc::IN_CLOEXEC | libc::IN_NONBLOCK) };
            if fd < 0 {
                return Err(io::Error::last_os_error());
            }
            let me = Self(fd);
            let mask = libc::IN_MOVED_TO | libc::IN_CLOSE_WRITE | libc::IN_CREATE;
            // SAFETY: `fd` is our inotify descriptor; `path` is NUL-terminated and outlives the
            // call, which only reads it.
            let wd = unsafe { libc::inotify_add_watch(fd, path.as_ptr().cast(), mask) };
            if wd < 0 {
                return Err(io::Error::last_os_error());
            }
            Ok(me)
        }

        /// True when events arrived within `timeout` (all queued events are read and dropped).
        pub fn wait(&self, timeout: Duration) -> io::Result<bool> {
            let ms = i32::try_from(timeout.as_millis()).unwrap_or(i32::MAX);
            let mut pfd = libc::pollfd {
                fd: self.0,
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd that outlives the call.
            let r = unsafe { libc::poll(&mut pfd, 1, ms) };
            if r < 0 {
                let e = io::Error::last_os_error();
                return if e.kind() == io::ErrorKind::Interrupted {
                    Ok(false)
                } else {
                    Err(e)
                };
            }
            if r == 0 {
                return Ok(false);
            }
            let mut buf = [0u8; 4096];
            loop {
                // SAFETY: reads at most buf.len() bytes into `buf`, which outlives the call.
                let n = unsafe { libc::read(self.0, buf.as_mut_ptr().cast(), buf.len()) };
                if n <= 0 {
                    // Drained (EAGAIN on the non-blocking descriptor), or nothing to read.
                    return Ok(true);
                }
            }
        }
    }

    impl Drop for Inotify {
        fn drop(&mut self) {
            // SAFETY: closes the descriptor this value owns, once.
            unsafe {
                libc::close(self.0);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("sccn-dirwatch-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("{e}"));
        d
    }

    #[test]
    fn a_file_renamed_in_wakes_the_watch_and_a_quiet_directory_does_not() {
        let dir = tmp("rename");
        let mut watch = DirWatch::new(&dir, WatchMode::Notify);
        if !cfg!(target_os = "linux") {
            assert!(!watch.is_notified());
            return;
        }
        assert!(watch.is_notified(), "inotify on a local temp dir");
        assert_eq!(watch.wait(Duration::from_millis(30)), Woke::Timeout);
        // Written elsewhere, then renamed in: what writers are told to do.
        let outside = dir.with_extension("part.png");
        std::fs::write(&outside, b"x").unwrap_or_else(|e| panic!("{e}"));
        let target = dir.join("a.png");
        let writer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            std::fs::rename(&outside, &target)
        });
        // Far longer than the rename takes: the watch ends on the event.
        assert_eq!(watch.wait(Duration::from_secs(30)), Woke::Event);
        assert!(writer.join().map(|r| r.is_ok()).unwrap_or(false));
        // The events were consumed.
        assert_eq!(watch.wait(Duration::from_millis(30)), Woke::Timeout);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn poll_mode_and_a_missing_directory_only_sleep() {
        let dir = tmp("poll");
        let mut watch = DirWatch::new(&dir, WatchMode::Poll);
        assert!(!watch.is_notified());
        std::fs::write(dir.join("a.png"), b"x").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(watch.wait(Duration::from_millis(5)), Woke::Timeout);
        let missing = DirWatch::new(&dir.join("missing"), WatchMode::Notify);
        assert!(!missing.is_notified());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

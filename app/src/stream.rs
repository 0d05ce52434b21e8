//! Stream mode: frames from a directory or from stdin, one JSON line per frame on stdout, for a
//! robot process to consume.
//!
//! Sources:
//! - `--dir DIR`: every `.png`/`.jpg`/`.jpeg`/`.ppm`/`.pgm` in DIR in name order (binary PPM is
//!   the cheapest to read: no decoding); with `--follow` the directory is then watched for new
//!   files ([`crate::dirwatch`]: inotify on Linux, else polling; writers should write elsewhere
//!   and rename into DIR, so that no half-written file is read).
//! - `--stdin`: one image path per line; an empty line or end of input ends the stream.
//! - `--ppm-stdin`: the frames themselves on stdin, binary PPM / PGM one after another
//!   ([`imageio::read_pnm_frame`]), e.g. from `ffmpeg -f image2pipe -vcodec ppm -`.
//!
//! Each line is the shared [`FrameReport`](crate::session::FrameReport) (its `backend` field
//! says which execution provider ran each net), `{"image": ..., "error": ...}` for a frame
//! that could not be run (a bad frame never ends the stream: a file that vanished before it was
//! read, an undecodable one, a path line over [`crate::limits::PATH_LINE_BYTES`]), or, with
//! `--latest`, `{"image": ..., "skipped": ...}` for a frame passed over because a newer one was
//! waiting.
//!
//! When the output is closed (the consumer went away: a closed pipe), the stream ends at the
//! next line it writes, with a note on stderr and exit status 0.

use std::collections::BTreeSet;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::backend::BackendProvider;
use crate::camera::Camera;
use crate::dirwatch::{DirWatch, WatchMode};
use crate::imageio;
use crate::session::Session;
use anyhow::Context;

/// `stream` arguments.
#[derive(clap::Args, Debug, Clone)]
#[command(group(
    clap::ArgGroup::new("source")
        .required(true)
        .args(["dir", "stdin", "ppm_stdin"])
))]
pub struct StreamArgs {
    /// Model package directory (holds manifest.json).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Read the images of this directory, in name order.
    #[arg(long, value_name = "DIR")]
    pub dir: Option<PathBuf>,
    /// With --dir: keep watching the directory for new images (until killed).
    #[arg(long, requires = "dir")]
    pub follow: bool,
    /// With --dir or --ppm-stdin: run only the newest of the frames waiting (the images found
    /// at each look at the directory; the frames read from the pipe while the last one ran) and
    /// report the older ones as skipped (`{"image": ..., "skipped": ...}`), so that a stream
    /// slower than its camera always works on the freshest frame and its latency stays bounded
    /// instead of growing with a queue.
    #[arg(long)]
    pub latest: bool,
    /// How --follow waits for new images: notify (Linux inotify: as soon as an image is renamed
    /// into the directory; the default) or poll (look every --poll-ms).
    #[arg(long, value_enum, default_value_t = WatchMode::Notify)]
    pub watch: WatchMode,
    /// Poll interval of --follow, ms (with --watch notify: the longest wait between looks).
    #[arg(long, value_name = "MS", default_value_t = 20)]
    pub poll_ms: u64,
    /// Read image paths from stdin, one per line.
    #[arg(long)]
    pub stdin: bool,
    /// Read the frames themselves from stdin: binary PPM / PGM images (P6 / P5, 8-bit) one
    /// after another, as `ffmpeg -f image2pipe -vcodec ppm -` or a camera process writes them
    /// (no files, no decoding). Lines name the frames `stdin:0`, `stdin:1`, ...; the end of
    /// input ends the stream; a bad or cut frame is an error line, then the end (the next
    /// frame's start is unknown).
    #[arg(long)]
    pub ppm_stdin: bool,
    /// Camera: BOP camera.json or a file with cam_K (default: LM-O's Kinect intrinsics).
    #[arg(long, value_name = "FILE")]
    pub camera: Option<PathBuf>,
    /// Objects to report, BOP ids, comma-separated (default: all).
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    pub objects: Option<Vec<u32>>,
    /// Whole-pipeline warm-up frames before the first real frame.
    #[arg(long, value_name = "N", default_value_t = 2)]
    pub warm_up: usize,
    /// Threads that run the detections of a frame, each with its own colour-code net (several
    /// objects per frame at once; the same poses bit for bit). 1 = all on the frame's thread.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub instance_threads: usize,
    /// Thread placement for latency-bounded streams: CPU pinning, real-time priority, locked
    /// memory (`--pin-cpus`, `--fifo-priority`, `--lock-memory`).
    #[command(flatten)]
    pub placement: crate::realtime::ThreadPlacement,
}

/// True for the file names stream mode reads.
pub fn is_image_file(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .is_some_and(|e| matches!(e.as_str(), "png" | "jpg" | "jpeg" | "ppm" | "pgm"))
}

/// Image files of `dir` not in `seen`, in name order.
pub fn new_images(dir: &Path, seen: &BTreeSet<PathBuf>) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))? {
        let path = entry
            .with_context(|| format!("cannot read {}", dir.display()))?
            .path();
        if path.is_file() && is_image_file(&path) && !seen.contains(&path) {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

/// The error and its causes on one line, leaving out causes the text already holds (many
/// errors print their source in their own message).
pub fn error_text(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let cause = cause.to_string();
        if text.contains(&cause) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&cause);
    }
    text
}

/// One JSON line for `image`: its frame report, or an error object.
pub fn frame_line<P: BackendProvider>(
    session: &mut Session<P>,
    image: &Path,
    camera: &Camera,
    objects: Option<&[u32]>,
) -> String {
    let t0 = std::time::Instant::now();
    let loaded = imageio::load_rgb(image)
        .map(|rgb| (rgb, t0.elapsed().as_secs_f64() * 1e3))
        .map_err(anyhow::Error::from);
    line_for(
        session,
        image.display().to_string(),
        loaded,
        camera,
        objects,
    )
}

/// One JSON line for a frame named `name` that was read (with its load time, ms) or not.
fn line_for<P: BackendProvider>(
    session: &mut Session<P>,
    name: String,
    loaded: anyhow::Result<(imageio::RgbImage, f64)>,
    camera: &Camera,
    objects: Option<&[u32]>,
) -> String {
    let result = loaded.and_then(|(rgb, load_ms)| {
        session
            .estimate(&rgb, camera, objects)
            .map(|r| (r, load_ms))
    });
    let line = match result {
        Ok((mut report, load_ms)) => {
            report.image = Some(name.clone());
            report.load_ms = Some(load_ms);
            serde_json::to_string(&report).map_err(anyhow::Error::from)
        }
        Err(e) => Err(e),
    };
    match line {
        Ok(line) => line,
        Err(e) => serde_json::json!({ "image": name, "error": error_text(&e) }).to_string(),
    }
}

/// The line of a frame passed over for a newer one (`--latest`).
pub fn skipped_line(image: &str) -> String {
    serde_json::json!({
        "image": image,
        "skipped": "a newer image was waiting",
    })
    .to_string()
}

/// A frame read by a [`PnmMailbox`]'s reader: its index in the stream and the frame with its
/// read time (ms), or why it could not be read (the stream's end then).
type MailedFrame = (
    usize,
    Result<(imageio::RgbImage, f64), imageio::PnmStreamError>,
);

#[derive(Default)]
struct MailState {
    newest: Option<MailedFrame>,
    /// Indices of frames replaced by newer ones before they were taken.
    skipped: Vec<usize>,
    ended: bool,
}

/// The newest frame of a PNM stream, read by a thread of its own (`stream --ppm-stdin
/// --latest`): a frame that arrives while the last one runs replaces the one waiting.
pub struct PnmMailbox {
    state: std::sync::Mutex<MailState>,
    changed: std::sync::Condvar,
}

impl PnmMailbox {
    /// Starts the reader thread on `input`; it stops at the end of the input or at the first
    /// bad frame (which is mailed as an error).
    pub fn spawn<R: BufRead + Send + 'static>(mut input: R) -> std::sync::Arc<Self> {
        let mailbox = std::sync::Arc::new(Self {
            state: std::sync::Mutex::new(MailState::default()),
            changed: std::sync::Condvar::new(),
        });
        let mb = std::sync::Arc::clone(&mailbox);
        std::thread::spawn(move || {
            let mut index = 0;
            loop {
                // The read time starts with the frame's first bytes, not the wait for them.
                let _ = input.fill_buf();
                let t0 = std::time::Instant::now();
                let read = imageio::read_pnm_frame(&mut input);
                let mut st = mb.state.lock().unwrap_or_else(|p| p.into_inner());
                let stop = match read {
                    Ok(None) => true,
                    Ok(Some(rgb)) => {
                        let frame = (index, Ok((rgb, t0.elapsed().as_secs_f64() * 1e3)));
                        if let Some((old, _)) = st.newest.replace(frame) {
                            st.skipped.push(old);
                        }
                        false
                    }
                    Err(e) => {
                        if let Some((old, _)) = st.newest.replace((index, Err(e))) {
                            st.skipped.push(old);
                        }
                        true
                    }
                };
                st.ended = stop;
                drop(st);
                mb.changed.notify_all();
                if stop {
                    return;
                }
                index += 1;
            }
        });
        mailbox
    }

    /// Waits for news: the frames skipped since the last take (in stream order) and the newest
    /// frame, if one is waiting; `None` once the stream has ended and everything was taken.
    pub fn take(&self) -> Option<(Vec<usize>, Option<MailedFrame>)> {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        while st.newest.is_none() && st.skipped.is_empty() && !st.ended {
            st = self.changed.wait(st).unwrap_or_else(|p| p.into_inner());
        }
        if st.newest.is_none() && st.skipped.is_empty() {
            return None;
        }
        Some((std::mem::take(&mut st.skipped), st.newest.take()))
    }
}

/// The stream's output was closed (a write failed with a broken pipe): the consumer is gone.
#[derive(Debug, thiserror::Error)]
#[error("the output was closed")]
pub struct OutputClosed;

/// Writes one line and flushes it; a broken pipe is [`OutputClosed`].
fn put<W: Write>(out: &mut W, line: &str) -> anyhow::Result<()> {
    let closed = |e: std::io::Error| -> anyhow::Error {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            OutputClosed.into()
        } else {
            anyhow::Error::new(e).context("writing to stdout")
        }
    };
    writeln!(out, "{line}").map_err(closed)?;
    out.flush().map_err(closed)
}

/// One line of `stream --stdin`: `None` at the end of input, else the line without its line
/// break, or the [`PATH_LINE_BYTES`](crate::limits::PATH_LINE_BYTES) error of a longer line
/// (which is then read to its end and dropped, so that the next line is read as a line).
pub fn read_path_line<R: BufRead>(
    input: &mut R,
) -> std::io::Result<Option<Result<String, String>>> {
    let limit = crate::limits::PATH_LINE_BYTES;
    let mut buf = Vec::new();
    let n = std::io::Read::take(&mut *input, limit.value + 1).read_until(b'\n', &mut buf)?;
    if n == 0 {
        return Ok(None);
    }
    if buf.last() == Some(&b'\n') {
        buf.pop();
    } else if buf.len() as u64 > limit.value {
        let mut rest = Vec::new();
        loop {
            rest.clear();
            let m = std::io::Read::take(&mut *input, limit.value).read_until(b'\n', &mut rest)?;
            if m == 0 || rest.last() == Some(&b'\n') {
                break;
            }
        }
        let e = crate::limits::LimitError {
            limit,
            found: limit.value + 1,
            at_least: true,
        };
        return Ok(Some(Err(e.to_string())));
    }
    Ok(Some(
        String::from_utf8(buf).map_err(|_| "the path line is not UTF-8".to_string()),
    ))
}

/// Runs the stream: opens the package, warms up, then writes one line per frame to `out`.
/// Returns the number of frames (good, bad and skipped) written; a closed output ends the
/// stream early, which is no error (a note goes to stderr).
pub fn run<P, W: Write>(provider: &P, args: &StreamArgs, out: &mut W) -> anyhow::Result<usize>
where
    P: BackendProvider,
    P::Net: Send + 'static,
{
    // clap's `requires` does not hold these flags to --dir (they default to false), so here.
    if args.dir.is_none() && args.follow {
        anyhow::bail!("--follow watches a directory: use it with --dir");
    }
    if args.dir.is_none() && !args.ppm_stdin && args.latest {
        anyhow::bail!("--latest picks the newest waiting frame: use it with --dir or --ppm-stdin");
    }
    let camera = match &args.camera {
        Some(p) => Camera::from_file(p)?,
        None => Camera::LMO,
    };
    let mut session = Session::open(provider, &args.model)?;
    session.start_placed(provider, args.instance_threads, &args.placement)?;
    crate::session::check_objects(session.package(), args.objects.as_deref())?;
    let start = std::time::Instant::now();
    session.warm_up(args.warm_up).context("warm-up")?;
    eprintln!(
        "stream: ready ({} warm-up frames in {:.1} ms); backend {}",
        args.warm_up,
        start.elapsed().as_secs_f64() * 1e3,
        session.backend()
    );
    let mut frames = 0usize;
    match stream_frames(&mut session, args, &camera, out, &mut frames) {
        Err(e) if e.is::<OutputClosed>() => {
            // stderr may be gone too: nothing to do about that.
            let _ = writeln!(
                std::io::stderr(),
                "stream: the output was closed after {frames} frames: stopping"
            );
            Ok(frames)
        }
        Err(e) => Err(e),
        Ok(()) => Ok(frames),
    }
}

/// The frames of a stream after the warm-up; `frames` counts the lines written.
fn stream_frames<P, W: Write>(
    session: &mut Session<P>,
    args: &StreamArgs,
    camera: &Camera,
    out: &mut W,
    frames: &mut usize,
) -> anyhow::Result<()>
where
    P: BackendProvider,
    P::Net: Send + 'static,
{
    let objects = args.objects.as_deref();
    let emit = |session: &mut Session<P>, image: &Path, out: &mut W| -> anyhow::Result<()> {
        put(out, &frame_line(session, image, camera, objects))
    };
    if let Some(dir) = &args.dir {
        // Set up before the first look, so that no image renamed in after it is missed.
        let mut watch = args.follow.then(|| DirWatch::new(dir, args.watch));
        if let Some(w) = &watch
            && args.watch == WatchMode::Notify
            && !w.is_notified()
        {
            eprintln!("stream: no inotify watch on {}: polling", dir.display());
        }
        let mut seen = BTreeSet::new();
        loop {
            let batch = new_images(dir, &seen)?;
            // With --latest only the newest runs; the directory is looked at again right after
            // it, so the next frame run is again the newest there.
            let first_run = if args.latest {
                batch.len().saturating_sub(1)
            } else {
                0
            };
            for (k, image) in batch.iter().enumerate() {
                if k < first_run {
                    put(out, &skipped_line(&image.display().to_string()))?;
                } else {
                    emit(session, image, out)?;
                }
                *frames += 1;
                seen.insert(image.clone());
            }
            if !args.follow {
                break;
            }
            if batch.is_empty()
                && let Some(w) = watch.as_mut()
            {
                w.wait(Duration::from_millis(args.poll_ms.max(1)));
            }
        }
    } else if args.ppm_stdin && args.latest {
        // A reader thread keeps only the newest frame; this thread runs whatever is newest
        // when it is free. The reader is left running if this loop ends early (stdin cannot be
        // interrupted); it ends with the input.
        let input = std::io::BufReader::with_capacity(1 << 20, std::io::stdin());
        let mailbox = PnmMailbox::spawn(input);
        while let Some((skipped, newest)) = mailbox.take() {
            for i in skipped {
                put(out, &skipped_line(&format!("stdin:{i}")))?;
                *frames += 1;
            }
            if let Some((i, loaded)) = newest {
                let stop = loaded.is_err();
                let loaded = loaded.map_err(anyhow::Error::from);
                let line = line_for(session, format!("stdin:{i}"), loaded, camera, objects);
                put(out, &line)?;
                *frames += 1;
                if stop {
                    break;
                }
            }
        }
    } else if args.ppm_stdin {
        let stdin = std::io::stdin();
        let mut input = stdin.lock();
        loop {
            // The clock starts when the frame's first bytes are there, not while waiting for
            // the camera (an error here is met again, and reported, by the read).
            let _ = input.fill_buf();
            let t0 = std::time::Instant::now();
            let name = format!("stdin:{frames}");
            let loaded = match imageio::read_pnm_frame(&mut input) {
                Ok(None) => break,
                Ok(Some(rgb)) => Ok((rgb, t0.elapsed().as_secs_f64() * 1e3)),
                Err(e) => Err(e),
            };
            let stop = loaded.is_err();
            let loaded = loaded.map_err(anyhow::Error::from);
            put(out, &line_for(session, name, loaded, camera, objects))?;
            *frames += 1;
            if stop {
                break;
            }
        }
    } else {
        let stdin = std::io::stdin();
        let mut input = stdin.lock();
        while let Some(line) = read_path_line(&mut input).context("reading stdin")? {
            match line {
                Ok(line) => {
                    let path = line.trim();
                    if path.is_empty() {
                        break;
                    }
                    emit(session, Path::new(path), out)?;
                }
                Err(e) => {
                    let line = serde_json::json!({ "image": "stdin", "error": e }).to_string();
                    put(out, &line)?;
                }
            }
            *frames += 1;
        }
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn error_text_drops_repeated_causes() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(io).context("cannot read a.png: no such file");
        assert_eq!(error_text(&e), "cannot read a.png: no such file");
        let e = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_text(&e), "outer: inner");
    }

    fn ppm(v: u8) -> Vec<u8> {
        let mut b = b"P6\n2 1\n255\n".to_vec();
        b.extend_from_slice(&[v; 6]);
        b
    }

    #[test]
    fn the_mailbox_keeps_the_newest_frame_and_counts_the_ones_it_replaced() {
        let mut bytes = Vec::new();
        for v in 0..4 {
            bytes.extend_from_slice(&ppm(v));
        }
        let mailbox = PnmMailbox::spawn(std::io::Cursor::new(bytes));
        // Wait until the reader has read everything (the stream ends after frame 3).
        let ended = std::time::Instant::now();
        while !mailbox.state.lock().unwrap().ended {
            assert!(ended.elapsed().as_secs() < 60, "the reader never ended");
            std::thread::yield_now();
        }
        let (skipped, newest) = mailbox.take().expect("news");
        assert_eq!(skipped, vec![0, 1, 2]);
        let (i, frame) = newest.expect("the newest frame");
        assert_eq!(i, 3);
        assert_eq!(frame.expect("read").0.data, vec![3; 6]);
        assert!(mailbox.take().is_none(), "the end");
    }

    #[test]
    fn the_mailbox_mails_a_cut_frame_as_an_error_and_ends() {
        let mut bytes = ppm(7);
        bytes.extend_from_slice(&ppm(8)[..10]);
        let mailbox = PnmMailbox::spawn(std::io::Cursor::new(bytes));
        let mut seen = Vec::new();
        while let Some((skipped, newest)) = mailbox.take() {
            seen.extend(skipped.into_iter().map(|i| (i, "skipped")));
            if let Some((i, f)) = newest {
                seen.push((i, if f.is_ok() { "frame" } else { "error" }));
            }
        }
        // Frame 0 is run or skipped (the reader may be faster than this thread); frame 1, the
        // cut one, is always reported, as an error, last.
        assert_eq!(seen.len(), 2, "{seen:?}");
        assert_eq!(seen[0].0, 0);
        assert_eq!(seen[1], (1, "error"));
    }

    #[test]
    fn a_path_line_over_the_limit_is_an_error_and_the_next_line_is_read() {
        let long = "x".repeat(crate::limits::PATH_LINE_BYTES.value as usize * 3);
        let text = format!("a.png\n{long}\nb.png\nlast");
        let mut r = std::io::Cursor::new(text.into_bytes());
        assert_eq!(read_path_line(&mut r).unwrap(), Some(Ok("a.png".into())));
        let e = read_path_line(&mut r)
            .unwrap()
            .expect("a line")
            .expect_err("too long");
        assert!(e.contains("PATH_LINE_BYTES"), "{e}");
        assert_eq!(read_path_line(&mut r).unwrap(), Some(Ok("b.png".into())));
        assert_eq!(read_path_line(&mut r).unwrap(), Some(Ok("last".into())));
        assert_eq!(read_path_line(&mut r).unwrap(), None);
        let mut r = std::io::Cursor::new(b"\xff\xfe\n".to_vec());
        assert!(read_path_line(&mut r).unwrap().expect("a line").is_err());
    }

    #[test]
    fn a_broken_pipe_is_output_closed_and_other_errors_are_not() {
        struct Failing(std::io::ErrorKind);
        impl Write for Failing {
            fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
                Err(self.0.into())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let e = put(&mut Failing(std::io::ErrorKind::BrokenPipe), "x").expect_err("fails");
        assert!(e.is::<OutputClosed>());
        let e = put(&mut Failing(std::io::ErrorKind::StorageFull), "x").expect_err("fails");
        assert!(!e.is::<OutputClosed>());
        assert!(e.to_string().contains("writing to stdout"), "{e}");
    }

    #[test]
    fn image_files_are_png_and_jpeg() {
        assert!(is_image_file(Path::new("a/000038.png")));
        assert!(is_image_file(Path::new("b.JPG")));
        assert!(is_image_file(Path::new("c.jpeg")));
        assert!(is_image_file(Path::new("e.ppm")) && is_image_file(Path::new("f.PGM")));
        assert!(!is_image_file(Path::new("d.json")));
        assert!(!is_image_file(Path::new("png")));
    }

    #[test]
    fn new_images_are_sorted_and_skip_seen_ones() {
        let dir = std::env::temp_dir().join(format!("sccn-stream-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in ["b.png", "a.png", "c.txt", "d.jpg"] {
            std::fs::write(dir.join(name), b"x").unwrap();
        }
        let mut seen = BTreeSet::new();
        let first = new_images(&dir, &seen).unwrap();
        assert_eq!(
            first,
            vec![dir.join("a.png"), dir.join("b.png"), dir.join("d.jpg")]
        );
        seen.insert(dir.join("a.png"));
        assert_eq!(new_images(&dir, &seen).unwrap().len(), 2);
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(new_images(&dir, &seen).is_err());
    }
}

//! The `sccn` binary under faults: `eval --results` killed (SIGKILL) at pseudo-random points and
//! resumed until done gives the CSV and the table of an uninterrupted run; a write that fails
//! (a file-size limit standing in for a full disk) and an unwritable results path are clear
//! errors; `stream` keeps running when a frame file vanishes before it is read and when the
//! writer of a PNM pipe dies inside a frame, and exits cleanly when its output is closed.
//! Everything runs on the committed fixtures (the test package, the LM-O sample frame).

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{root, text, tmp};

const FRAME: &str = "fixtures/lmo-sample/rgb/000038.png";
const PACKAGE: &str = "fixtures/test-package";

fn sccn() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sccn"));
    c.current_dir(root());
    c
}

/// `sccn --threads 1 stream --model PACKAGE --warm-up 0`, its source flags still to come.
fn stream() -> Command {
    let mut c = sccn();
    c.args([
        "--threads",
        "1",
        "stream",
        "--model",
        PACKAGE,
        "--warm-up",
        "0",
    ]);
    c
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// A small deterministic generator (xorshift64*) for the kill points.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Frame ids of the eval scene; 3 is unreadable (skipped).
const EVAL_FRAMES: [u32; 7] = [1, 2, 3, 4, 5, 6, 7];
const BROKEN: u32 = 3;

/// A BOP dataset (scene 2) of variants of the sample frame (flipped, shifted, darker: each
/// gives other detections and poses) plus one unreadable frame, scored on the ape (the test
/// package's one object) with a box-shaped stand-in mesh. The ground truth of frames 1 and 5 is
/// the pose `sccn estimate` finds there (and frame 5 has a second, far ape), so that the
/// table has correct and missed targets, not only zeros.
fn eval_dataset(tag: &str) -> PathBuf {
    let d = tmp(tag);
    let scene = d.join("test/000002");
    std::fs::create_dir_all(scene.join("rgb")).unwrap();
    std::fs::create_dir_all(d.join("models")).unwrap();
    let s = root().join("fixtures/lmo-sample");
    let base = image::open(root().join(FRAME)).unwrap().into_rgb8();
    let (w, h) = base.dimensions();
    for id in EVAL_FRAMES {
        let path = scene.join(format!("rgb/{id:06}.png"));
        let img = match id {
            1 => base.clone(),
            2 => image::imageops::flip_horizontal(&base),
            4 => image::imageops::flip_vertical(&base),
            5 => image::ImageBuffer::from_fn(w, h, |x, y| *base.get_pixel((x + 40) % w, y)),
            6 => image::imageops::rotate180(&base),
            7 => image::ImageBuffer::from_fn(w, h, |x, y| {
                let p = base.get_pixel(x, y).0;
                image::Rgb(p.map(|c| (u16::from(c) * 4 / 5) as u8))
            }),
            _ => {
                std::fs::write(&path, b"\x89PNG broken").unwrap();
                continue;
            }
        };
        img.save(&path).unwrap();
    }
    let gt38 = json(&s.join("scene_gt.json"))["38"].clone();
    let cam38 = json(&s.join("scene_camera.json"))["38"].clone();
    let ape: Vec<serde_json::Value> = gt38
        .as_array()
        .unwrap()
        .iter()
        .filter(|g| g["obj_id"] == 1)
        .cloned()
        .collect();
    // The poses sccn finds in frames 1 and 5 (same camera as the scene's).
    let camera = d.join("camera.json");
    std::fs::write(
        &camera,
        serde_json::json!({ "cam_K": cam38["cam_K"] }).to_string(),
    )
    .unwrap();
    let poses = d.join("poses.json");
    let o = sccn()
        .args(["estimate", "--model", PACKAGE, "--image"])
        .arg(scene.join("rgb/000001.png"))
        .arg(scene.join("rgb/000005.png"))
        .arg("--camera")
        .arg(&camera)
        .arg("--json")
        .arg(&poses)
        .output()
        .unwrap();
    assert!(o.status.success(), "{:?}", text(&o));
    let found = json(&poses);
    let pose_of = |k: usize| {
        let p = &found[k]["objects"][0]["poses"][0];
        assert!(p.is_object(), "no ape pose in frame {k}: {found}");
        serde_json::json!({ "cam_R_m2c": p["R"], "cam_t_m2c": p["t"], "obj_id": 1 })
    };
    let mut gt = serde_json::Map::new();
    let mut cams = serde_json::Map::new();
    for id in EVAL_FRAMES {
        let entries = match id {
            1 => vec![pose_of(0)],
            5 => {
                let mut far = ape[0].clone();
                far["cam_t_m2c"] = serde_json::json!([0.0, 0.0, 5000.0]);
                vec![far, pose_of(1)]
            }
            _ => ape.clone(),
        };
        gt.insert(id.to_string(), serde_json::Value::Array(entries));
        cams.insert(id.to_string(), cam38.clone());
    }
    std::fs::write(
        scene.join("scene_gt.json"),
        serde_json::Value::Object(gt).to_string(),
    )
    .unwrap();
    std::fs::write(
        scene.join("scene_camera.json"),
        serde_json::Value::Object(cams).to_string(),
    )
    .unwrap();
    std::fs::copy(
        s.join("models_info.json"),
        d.join("models/models_info.json"),
    )
    .unwrap();
    // The ape's model box (models_info) as points on a 5 x 5 x 5 grid.
    let info = &json(&s.join("models_info.json"))["1"];
    let (min, size) = (
        ["min_x", "min_y", "min_z"].map(|k| info[k].as_f64().unwrap()),
        ["size_x", "size_y", "size_z"].map(|k| info[k].as_f64().unwrap()),
    );
    let mut ply = String::from(
        "ply\nformat ascii 1.0\nelement vertex 125\nproperty float x\nproperty float y\n\
         property float z\nend_header\n",
    );
    for i in 0..5 {
        for j in 0..5 {
            for k in 0..5 {
                let c = [i, j, k].map(|v| f64::from(v) / 4.0);
                ply.push_str(&format!(
                    "{} {} {}\n",
                    min[0] + c[0] * size[0],
                    min[1] + c[1] * size[1],
                    min[2] + c[2] * size[2]
                ));
            }
        }
    }
    std::fs::write(d.join("models/obj_000001.ply"), ply).unwrap();
    d
}

fn eval_cmd(data: &Path, csv: &Path, resume: bool) -> Command {
    let mut c = sccn();
    c.args(["eval", "--model", PACKAGE, "--bop"])
        .arg(data)
        .args(["--scene", "2", "--results"])
        .arg(csv);
    if resume {
        c.arg("--resume");
    }
    c
}

/// The journal beside a results CSV.
fn journal(csv: &Path) -> PathBuf {
    PathBuf::from(format!("{}.progress", csv.display()))
}

/// Frames the journal records (complete lines after its header).
fn journal_frames(csv: &Path) -> usize {
    std::fs::read(journal(csv))
        .map(|b| b.iter().filter(|&&c| c == b'\n').count().saturating_sub(1))
        .unwrap_or(0)
}

/// The CSV with its measured column (time) blanked: what must be byte-identical between runs.
fn without_times(csv: &str) -> String {
    csv.lines()
        .map(|l| match l.rsplit_once(',') {
            Some((head, _)) if !l.starts_with("scene_id") => format!("{head},TIME\n"),
            _ => format!("{l}\n"),
        })
        .collect()
}

/// The table with the timing numbers of its FPS line blanked and the CSV path made generic.
fn without_timing(table: &str, csv: &Path) -> String {
    table
        .lines()
        .map(|l| {
            let l = l.replace(&csv.display().to_string(), "OUT.csv");
            match l.split_once(" frames, ") {
                Some((frames, rest)) if rest.contains("FPS") => {
                    let tail = rest.split_once(" FPS").map_or("", |(_, t)| t);
                    format!("{frames} frames, S s in the pipeline, F FPS{tail}\n")
                }
                _ => format!("{l}\n"),
            }
        })
        .collect()
}

/// The seconds in the pipeline the FPS line gives.
fn pipeline_seconds(table: &str) -> f64 {
    let line = table
        .lines()
        .find(|l| l.contains(" s in the pipeline"))
        .unwrap();
    let s = line.split(" frames, ").nth(1).unwrap();
    s.split(' ').next().unwrap().parse().unwrap()
}

/// Every complete line of a CSV left by a kill is a row of 7 fields after the header (the
/// frame that was killed may have left part of a line at the end, no more).
fn assert_valid_prefix(csv: &Path) {
    let Ok(bytes) = std::fs::read(csv) else {
        return; // killed before the CSV was made
    };
    let text = String::from_utf8_lossy(&bytes);
    let complete = text.rfind('\n').map_or("", |i| &text[..i]);
    for (k, line) in complete.lines().enumerate() {
        if k == 0 {
            assert_eq!(line, "scene_id,im_id,obj_id,score,R,t,time");
        } else {
            assert_eq!(line.split(',').count(), 7, "line {k}: {line:?}");
        }
    }
}

/// Waits for `child` for at most `d`; true when it exited by then.
fn wait_for(child: &mut Child, d: Duration) -> bool {
    let t0 = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return true;
        }
        if t0.elapsed() >= d {
            return false;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn eval_killed_at_random_points_and_resumed_gives_the_uninterrupted_results() {
    let data = eval_dataset("eval-kill");
    let frames = EVAL_FRAMES.len();
    // The uninterrupted run.
    let reference = data.join("reference.csv");
    let t0 = Instant::now();
    let o = eval_cmd(&data, &reference, false).output().unwrap();
    let run_time = t0.elapsed();
    let (ref_table, err) = text(&o);
    assert!(o.status.success(), "{ref_table}\n{err}");
    assert!(
        !journal(&reference).exists(),
        "the journal is removed at the end"
    );
    assert!(
        ref_table.contains(&format!(
            "1 frame(s) skipped (unreadable or failed): [{BROKEN}]"
        )),
        "{ref_table}"
    );
    let ref_csv = std::fs::read_to_string(&reference).unwrap();
    // Rows of every frame that ran, the same time on each row of a frame, and the table's
    // pipeline time their sum.
    let mut times = std::collections::BTreeMap::new();
    for line in ref_csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let t: f64 = f[6].parse().unwrap();
        assert_eq!(*times.entry(f[1].to_string()).or_insert(t), t, "{line}");
    }
    assert_eq!(times.len(), frames - 1, "{ref_csv}");
    let sum: f64 = times.values().sum();
    assert!(
        (sum - pipeline_seconds(&ref_table)).abs() <= 0.006,
        "{sum}\n{ref_table}"
    );
    // Frame 1 scores correct, frame 5 has a hit and a miss, the others miss: a percentage
    // strictly between 0 and 100.
    let ape = ref_table.lines().find(|l| l.starts_with("1 ")).unwrap();
    let cols: Vec<&str> = ape.split_whitespace().collect();
    assert_eq!(cols[2], "7", "targets: {ape}");
    let pct: f64 = cols[4].parse().unwrap();
    assert!(pct > 0.0 && pct < 100.0, "{ape}");

    // Killed at pseudo-random points: once the journal has k frames (k from the frames done to
    // 2 more) and a random part of a frame's time later; k = the frames done kills the resumed
    // run as it starts.
    let csv = data.join("killed.csv");
    let per_frame = run_time / frames as u32;
    let mut rng = Rng(0x5eed_0029);
    let (mut kills, mut mid_run, mut states) = (0, 0, Vec::new());
    let mut finished = None;
    for attempt in 0..40 {
        let resume = attempt > 0;
        let mut child = eval_cmd(&data, &csv, resume)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Drained on threads, so that a full pipe never blocks the child.
        let out = child.stdout.take().unwrap();
        let err = child.stderr.take().unwrap();
        let read_all = |mut r: Box<dyn std::io::Read + Send>| {
            std::thread::spawn(move || {
                let mut s = String::new();
                let _ = r.read_to_string(&mut s);
                s
            })
        };
        let (out, err) = (read_all(Box::new(out)), read_all(Box::new(err)));
        let done = journal_frames(&csv);
        let kill = kills < 8;
        let mut exited = false;
        if kill {
            // At most 2 frames further than the last attempt: the kills spread over the run.
            let span = frames.saturating_sub(done).clamp(1, 3) as u64;
            let wait_frames = done + (rng.next() % span) as usize;
            let extra = per_frame.mul_f64(rng.unit());
            let t0 = Instant::now();
            while journal_frames(&csv) < wait_frames && !exited {
                exited = wait_for(&mut child, Duration::from_millis(1));
                assert!(t0.elapsed() < Duration::from_secs(600), "no progress");
            }
            exited = exited || wait_for(&mut child, extra);
            if !exited {
                child.kill().unwrap();
                kills += 1;
            }
        }
        let status = child.wait().unwrap();
        let (out, err) = (out.join().unwrap(), err.join().unwrap());
        assert!(!err.contains("panicked"), "{err}");
        if kill && !exited {
            let left = journal_frames(&csv);
            states.push(left);
            if left > 0 && left < frames {
                mid_run += 1;
            }
            assert_valid_prefix(&csv);
            continue;
        }
        assert!(status.success(), "attempt {attempt}: {out}\n{err}");
        finished = Some(out);
        break;
    }
    let table = finished.expect("the run finished");
    eprintln!("{kills} kills, {mid_run} with part of the frames done, journal states {states:?}");
    assert!(
        kills >= 6 && mid_run >= 3,
        "{kills} kills, {mid_run} mid-run"
    );
    assert!(!journal(&csv).exists(), "the journal is removed at the end");
    let csv_text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(without_times(&csv_text), without_times(&ref_csv));
    assert_eq!(
        without_timing(&table, &csv),
        without_timing(&ref_table, &reference)
    );
    // The resumed run's pipeline time is that of the frames of all its attempts: the sum of
    // its CSV's times.
    let mut times = std::collections::BTreeMap::new();
    for line in csv_text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        times.insert(f[1].to_string(), f[6].parse::<f64>().unwrap());
    }
    let sum: f64 = times.values().sum();
    assert!(
        (sum - pipeline_seconds(&table)).abs() <= 0.006,
        "{sum}\n{table}"
    );
    // A finished run has nothing to resume.
    let o = eval_cmd(&data, &csv, true).output().unwrap();
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("nothing to resume"), "{err}");
}

/// A write that fails (a file-size limit: the kernel's EFBIG, as a full disk's ENOSPC) is an
/// error naming the file, exit code 1, before the first frame when the header cannot be
/// written and mid-run otherwise; the run then resumes to the uninterrupted results.
#[test]
#[cfg_attr(not(unix), ignore = "needs /bin/sh for ulimit -f")]
fn eval_results_that_cannot_be_written_fail_clearly_and_resume() {
    assert!(Path::new("/bin/sh").exists(), "needs /bin/sh for ulimit -f");
    let data = eval_dataset("eval-full");
    let reference = data.join("reference.csv");
    let o = eval_cmd(&data, &reference, false).output().unwrap();
    assert!(o.status.success(), "{:?}", text(&o));
    let ref_csv = std::fs::read_to_string(&reference).unwrap();
    assert!(ref_csv.len() > 2048, "{ref_csv}");
    let limited = |blocks: u32, csv: &Path| {
        // SIGXFSZ ignored (inherited through exec): the write fails with EFBIG instead.
        let mut c = Command::new("/bin/sh");
        c.arg("-c")
            .arg(format!(
                "trap '' XFSZ; ulimit -f {blocks}; exec \"$0\" \"$@\""
            ))
            .arg(env!("CARGO_BIN_EXE_sccn"))
            .args(["eval", "--model", PACKAGE, "--bop"])
            .arg(&data)
            .args(["--scene", "2", "--results"])
            .arg(csv)
            .current_dir(root());
        c.output().unwrap()
    };
    // No byte can be written: the error comes before any frame (no table).
    let csv = data.join("none.csv");
    let o = limited(0, &csv);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    assert!(
        err.contains("none.csv") && !err.contains("panicked"),
        "{err}"
    );
    assert!(!out.contains("ADD(-S)"), "{out}");
    // Room for the first frame's rows and not for all (blocks of 512 or 1024 bytes, as the
    // shell counts them): some frames, then the error in the middle of a frame's rows.
    let first_frame: usize = ref_csv
        .lines()
        .take_while(|l| !l.starts_with("2,2,"))
        .map(|l| l.len() + 1)
        .sum();
    let blocks = first_frame.div_ceil(512) as u32;
    assert!((blocks as usize) * 1024 < ref_csv.len(), "{ref_csv}");
    let csv = data.join("full.csv");
    let o = limited(blocks, &csv);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    assert!(
        err.contains("full.csv") && !err.contains("panicked"),
        "{err}"
    );
    assert!(!out.contains("ADD(-S)"), "{out}");
    assert!(
        journal_frames(&csv) >= 1,
        "the first frame is in the journal"
    );
    assert_valid_prefix(&csv);
    let o = eval_cmd(&data, &csv, true).output().unwrap();
    assert!(o.status.success(), "{:?}", text(&o));
    assert_eq!(
        without_times(&std::fs::read_to_string(&csv).unwrap()),
        without_times(&ref_csv)
    );
    // An unwritable path (its parent is a file): refused before any frame.
    std::fs::write(data.join("a-file"), b"x").unwrap();
    let bad = data.join("a-file/out.csv");
    let o = eval_cmd(&data, &bad, false).output().unwrap();
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    assert!(err.contains("a-file") && !err.contains("panicked"), "{err}");
    assert!(!out.contains("ADD(-S)"), "{out}");
}

/// `stream --dir`: frame files deleted after the stream listed them and before it read them
/// give error lines naming the file; the frames after them run; exit status 0.
#[test]
fn stream_goes_on_when_frame_files_vanish_before_they_are_read() {
    let dir = tmp("vanish").join("frames");
    std::fs::create_dir_all(&dir).unwrap();
    for i in 0..10 {
        std::fs::copy(root().join(FRAME), dir.join(format!("{i:02}.png"))).unwrap();
    }
    let mut child = stream()
        .arg("--dir")
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = child.stderr.take().unwrap();
    let err = std::thread::spawn(move || std::io::read_to_string(err).unwrap_or_default());
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    // The listing was made before frame 00 ran; frames 05 to 08 go now, four frames before
    // the stream reaches them.
    for i in 5..9 {
        std::fs::remove_file(dir.join(format!("{i:02}.png"))).unwrap();
    }
    let mut all = vec![first];
    all.extend(lines.map(Result::unwrap));
    let status = child.wait().unwrap();
    let err = err.join().unwrap();
    assert!(status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(all.len(), 10, "{all:?}");
    for (i, line) in all.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let name = format!("{i:02}.png");
        assert!(v["image"].as_str().unwrap().ends_with(&name), "{line}");
        if (5..9).contains(&i) {
            let e = v["error"].as_str().unwrap_or_else(|| panic!("{line}"));
            assert!(e.contains(&name) && e.contains("cannot read"), "{line}");
        } else {
            assert!(!v["objects"].as_array().unwrap().is_empty(), "{line}");
        }
    }
}

/// `stream --ppm-stdin` fed by a writer process that is killed (SIGKILL) inside its second
/// frame: the first frame's line, then a typed error line for the cut frame, then a clean exit
/// (with and without --latest).
#[test]
fn stream_reports_a_frame_cut_by_a_dying_writer_and_exits_cleanly() {
    let d = tmp("dying-writer");
    let rgb = image::open(root().join(FRAME)).unwrap().into_rgb8();
    let ppm = d.join("frame.ppm");
    let mut bytes = format!("P6\n{} {}\n255\n", rgb.width(), rgb.height()).into_bytes();
    bytes.extend_from_slice(rgb.as_raw());
    std::fs::write(&ppm, &bytes).unwrap();
    for latest in [false, true] {
        let script = format!(
            "cat '{p}'; head -c {half} '{p}'; kill -9 $$",
            p = ppm.display(),
            half = bytes.len() / 2
        );
        let mut writer = Command::new("/bin/sh")
            .args(["-c", &script])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut c = stream();
        c.arg("--ppm-stdin");
        if latest {
            c.arg("--latest");
        }
        let o = c
            .stdin(Stdio::from(writer.stdout.take().unwrap()))
            .output()
            .unwrap();
        let killed = writer.wait().unwrap();
        assert!(!killed.success(), "the writer was killed");
        let (out, err) = text(&o);
        assert!(o.status.success(), "latest {latest}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        let lines: Vec<serde_json::Value> = out
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 2, "latest {latest}: {out}");
        assert_eq!(lines[0]["image"], "stdin:0");
        // With --latest the first frame may have been passed over for the (cut) second.
        assert!(
            lines[0]["objects"].is_array() || (latest && lines[0]["skipped"].is_string()),
            "{}",
            lines[0]
        );
        assert_eq!(lines[1]["image"], "stdin:1");
        let e = lines[1]["error"].as_str().unwrap();
        assert!(e.contains("ended inside a frame"), "{e}");
    }
}

/// `stream --stdin` whose stdout reader goes away: the next line written ends the stream with
/// a note on stderr and exit status 0, no panic.
#[test]
fn stream_exits_cleanly_when_its_output_is_closed() {
    let mut child = stream()
        .arg("--stdin")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = child.stderr.take().unwrap();
    let err = std::thread::spawn(move || std::io::read_to_string(err).unwrap_or_default());
    let mut stdin = child.stdin.take().unwrap();
    writeln!(stdin, "{FRAME}").unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    out.read_line(&mut first).unwrap();
    assert!(first.contains("\"objects\""), "{first}");
    drop(out);
    // Two more frames: the first line written after the close fails.
    let _ = writeln!(stdin, "{FRAME}\n{FRAME}");
    drop(stdin);
    let status = child.wait().unwrap();
    let err = err.join().unwrap();
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.contains("stream: the output was closed after 1 frames"),
        "{err}"
    );
}

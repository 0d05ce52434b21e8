//! BOP datasets (SPEC conventions): `scene_gt.json`, `scene_camera.json`, `scene_gt_info.json`,
//! `test_targets*.json`, `models/models_info.json`, and the results CSV
//! (`scene_id,im_id,obj_id,score,R,t,time`).
//!
//! Length: the module is about 660 lines; the rest of the file is its unit tests, kept
//! beside the private items they check.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use sccn_core::pnp::Pose;
use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::FileError;
use crate::camera::Camera;

/// Why a BOP file could not be read or a results file written: the readers' one error type,
/// under this module's old name.
pub type BopError = FileError;

fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, FileError> {
    parse_json(path, &crate::error::read_json_text(path)?)
}

fn parse_json<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, FileError> {
    crate::error::parse_json(path, text, "valid BOP JSON")
}

/// One ground-truth pose of `scene_gt.json` (model -> camera, mm).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct GtPose {
    /// Rotation, row-major.
    #[serde(rename = "cam_R_m2c")]
    pub r: [f64; 9],
    /// Translation, mm.
    #[serde(rename = "cam_t_m2c")]
    pub t: [f64; 3],
    /// BOP object id.
    pub obj_id: u32,
}

impl GtPose {
    /// The pose (model -> camera, mm).
    pub fn pose(&self) -> Pose {
        pose_from_rt(&self.r, self.t)
    }
}

/// The pose of BOP's row-major `R` (`cam_R_m2c`) and `t` (`cam_t_m2c`, mm).
pub fn pose_from_rt(r: &[f64; 9], t: [f64; 3]) -> Pose {
    Pose {
        rotation: [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]],
        translation_mm: t,
    }
}

/// A pose's rotation as BOP's 9 row-major numbers (`cam_R_m2c`).
pub fn rotation_rows(pose: &Pose) -> [f64; 9] {
    let r = &pose.rotation;
    [
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
    ]
}

/// One entry of `scene_camera.json`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct SceneCamera {
    /// Row-major K.
    #[serde(rename = "cam_K")]
    pub cam_k: [f64; 9],
    /// Depth scale (unused by an RGB method).
    #[serde(default)]
    pub depth_scale: Option<f64>,
}

/// One entry of `scene_gt_info.json` (boxes x, y, w, h in px).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct GtInfo {
    /// Box of the whole projected object.
    pub bbox_obj: [i64; 4],
    /// Box of the visible part.
    pub bbox_visib: [i64; 4],
    /// Pixels of the projected object.
    #[serde(default)]
    pub px_count_all: u64,
    /// Pixels with valid depth.
    #[serde(default)]
    pub px_count_valid: u64,
    /// Visible pixels.
    #[serde(default)]
    pub px_count_visib: u64,
    /// Visible fraction, [0, 1].
    #[serde(default)]
    pub visib_fract: f64,
}

/// One target of a BOP'19 `test_targets*.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, PartialOrd, Ord)]
pub struct Target {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Number of instances of the object in the image.
    pub inst_count: u32,
}

/// One entry of `models_info.json` (mm).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ModelInfo {
    /// Diameter, mm.
    pub diameter: f64,
    /// Box minimum x, mm.
    pub min_x: f64,
    /// Box minimum y, mm.
    pub min_y: f64,
    /// Box minimum z, mm.
    pub min_z: f64,
    /// Box size x, mm.
    pub size_x: f64,
    /// Box size y, mm.
    pub size_y: f64,
    /// Box size z, mm.
    pub size_z: f64,
    /// Discrete symmetries, flattened 4x4 (mm), when the object has them.
    #[serde(default)]
    pub symmetries_discrete: Vec<Vec<f64>>,
    /// Continuous symmetries (axis, offset), when the object has them.
    #[serde(default)]
    pub symmetries_continuous: Vec<serde_json::Value>,
}

impl ModelInfo {
    /// True when BOP lists a symmetry (discrete or continuous).
    pub fn is_symmetric(&self) -> bool {
        !self.symmetries_discrete.is_empty() || !self.symmetries_continuous.is_empty()
    }
}

fn parse_keys<V>(path: &Path, raw: BTreeMap<String, V>) -> Result<BTreeMap<u32, V>, FileError> {
    raw.into_iter()
        .map(|(k, v)| {
            k.parse::<u32>()
                .map(|id| (id, v))
                .map_err(|_| FileError::Invalid {
                    path: path.to_path_buf(),
                    what: format!("key {k:?} is not an integer id"),
                })
        })
        .collect()
}

/// Reads `scene_gt.json`: image id -> poses.
pub fn read_scene_gt(path: &Path) -> Result<BTreeMap<u32, Vec<GtPose>>, FileError> {
    parse_keys(path, read_json(path)?)
}

/// Reads `scene_camera.json`: image id -> camera.
pub fn read_scene_camera(path: &Path) -> Result<BTreeMap<u32, SceneCamera>, FileError> {
    parse_keys(path, read_json(path)?)
}

/// Reads `scene_gt_info.json`: image id -> info per ground-truth entry.
pub fn read_scene_gt_info(path: &Path) -> Result<BTreeMap<u32, Vec<GtInfo>>, FileError> {
    parse_keys(path, read_json(path)?)
}

/// Reads a BOP'19 targets file.
pub fn read_targets(path: &Path) -> Result<Vec<Target>, FileError> {
    read_json(path)
}

/// Reads `models_info.json`: object id -> info.
pub fn read_models_info(path: &Path) -> Result<BTreeMap<u32, ModelInfo>, FileError> {
    parse_keys(path, read_json(path)?)
}

/// Parses the text of a `scene_gt.json` (`path` names it in errors).
pub fn parse_scene_gt(path: &Path, text: &str) -> Result<BTreeMap<u32, Vec<GtPose>>, FileError> {
    parse_keys(path, parse_json(path, text)?)
}

/// Parses the text of a `scene_camera.json`.
pub fn parse_scene_camera(
    path: &Path,
    text: &str,
) -> Result<BTreeMap<u32, SceneCamera>, FileError> {
    parse_keys(path, parse_json(path, text)?)
}

/// Parses the text of a `scene_gt_info.json`.
pub fn parse_scene_gt_info(
    path: &Path,
    text: &str,
) -> Result<BTreeMap<u32, Vec<GtInfo>>, FileError> {
    parse_keys(path, parse_json(path, text)?)
}

/// Parses the text of a BOP'19 targets file.
pub fn parse_targets(path: &Path, text: &str) -> Result<Vec<Target>, FileError> {
    parse_json(path, text)
}

/// Parses the text of a `models_info.json`.
pub fn parse_models_info(path: &Path, text: &str) -> Result<BTreeMap<u32, ModelInfo>, FileError> {
    parse_keys(path, parse_json(path, text)?)
}

/// A BOP dataset directory (`DATASET/{camera.json, models, SPLIT/SCENE/...}`).
#[derive(Debug, Clone)]
pub struct BopDataset {
    /// Dataset root.
    pub root: PathBuf,
}

/// The ground truth of one scene of a split.
#[derive(Debug, Clone)]
pub struct BopScene {
    /// Scene directory (`DATASET/SPLIT/SCENE`).
    pub dir: PathBuf,
    /// Scene id.
    pub scene_id: u32,
    /// image id -> ground-truth poses.
    pub gt: BTreeMap<u32, Vec<GtPose>>,
    /// image id -> camera.
    pub cameras: BTreeMap<u32, SceneCamera>,
}

impl BopDataset {
    /// A dataset at `root` (nothing is read yet).
    pub fn new(root: &Path) -> Self {
        Self {
            root: root.to_path_buf(),
        }
    }

    /// `DATASET/SPLIT/SCENE(6 digits)`.
    pub fn scene_dir(&self, split: &str, scene_id: u32) -> PathBuf {
        self.root.join(split).join(format!("{scene_id:06}"))
    }

    /// Reads `scene_gt.json` and `scene_camera.json` of one scene.
    pub fn scene(&self, split: &str, scene_id: u32) -> Result<BopScene, FileError> {
        let dir = self.scene_dir(split, scene_id);
        if !dir.is_dir() {
            return Err(FileError::invalid(&dir, "scene directory does not exist"));
        }
        let gt = read_scene_gt(&dir.join("scene_gt.json"))?;
        let cameras = read_scene_camera(&dir.join("scene_camera.json"))?;
        Ok(BopScene {
            dir,
            scene_id,
            gt,
            cameras,
        })
    }

    /// Reads `models/models_info.json`.
    pub fn models_info(&self) -> Result<BTreeMap<u32, ModelInfo>, FileError> {
        read_models_info(&self.root.join("models").join("models_info.json"))
    }

    /// The PLY used for metrics: `models_eval/obj_XXXXXX.ply` when present, else `models/`.
    pub fn model_path(&self, obj_id: u32) -> PathBuf {
        let name = format!("obj_{obj_id:06}.ply");
        let eval = self.root.join("models_eval").join(&name);
        if eval.is_file() {
            eval
        } else {
            self.root.join("models").join(name)
        }
    }
}

impl BopScene {
    /// `rgb/IM.png`, or `rgb/IM.jpg` when only that exists.
    pub fn rgb_path(&self, im_id: u32) -> PathBuf {
        let png = self.dir.join("rgb").join(format!("{im_id:06}.png"));
        if png.is_file() {
            return png;
        }
        let jpg = self.dir.join("rgb").join(format!("{im_id:06}.jpg"));
        if jpg.is_file() { jpg } else { png }
    }

    /// Camera of image `im_id`.
    pub fn camera(&self, im_id: u32) -> Result<Camera, FileError> {
        let path = self.dir.join("scene_camera.json");
        let c = self.cameras.get(&im_id).ok_or_else(|| FileError::Invalid {
            path: path.clone(),
            what: format!("no entry for image {im_id}"),
        })?;
        Camera::from_k(&c.cam_k).map_err(|what| FileError::Invalid { path, what })
    }
}

/// One row of a BOP results CSV.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRow {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Confidence (higher is better).
    pub score: f64,
    /// Rotation, row-major.
    pub r: [f64; 9],
    /// Translation, mm.
    pub t: [f64; 3],
    /// Time of the image, s (the same for every row of an image; -1 when unknown).
    pub time_s: f64,
}

impl ResultRow {
    /// The row's pose (model -> camera, mm).
    pub fn pose(&self) -> Pose {
        pose_from_rt(&self.r, self.t)
    }
}

/// Header line of the BOP results CSV.
pub const RESULTS_HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";

/// Formats one row: R and t as space-separated numbers, as the BOP toolkit reads them. Every
/// number is written with the fewest digits that read back as the same f64 (Rust's `{}`), so
/// [`parse_result_row`] gives the row back bit for bit.
pub fn format_result_row(r: &ResultRow) -> String {
    let join = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    format!(
        "{},{},{},{},{},{},{}",
        r.scene_id,
        r.im_id,
        r.obj_id,
        r.score,
        join(&r.r),
        join(&r.t),
        r.time_s
    )
}

/// Writes a results CSV (header, then one line per row).
pub fn write_results(path: &Path, rows: &[ResultRow]) -> Result<(), FileError> {
    let io = |source| FileError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    writeln!(f, "{RESULTS_HEADER}").map_err(io)?;
    for r in rows {
        writeln!(f, "{}", format_result_row(r)).map_err(io)?;
    }
    f.flush().map_err(io)
}

/// Parses one line written by [`format_result_row`] (the same numbers, bit for bit).
pub fn parse_result_row(line: &str) -> Result<ResultRow, String> {
    let fields: Vec<&str> = line.split(',').collect();
    let [scene, im, obj, score, r, t, time] = fields.as_slice() else {
        return Err(format!("{} fields, 7 expected", fields.len()));
    };
    let id = |s: &str, what: &str| {
        s.parse::<u32>()
            .map_err(|_| format!("{what} {s:?} is not an integer id"))
    };
    let num = |s: &str, what: &str| {
        s.parse::<f64>()
            .map_err(|_| format!("{what} {s:?} is not a number"))
    };
    let nums = |s: &str, what: &str, out: &mut [f64]| -> Result<(), String> {
        let parts: Vec<&str> = s.split(' ').collect();
        if parts.len() != out.len() {
            return Err(format!(
                "{what} has {} numbers, {} expected",
                parts.len(),
                out.len()
            ));
        }
        for (o, p) in out.iter_mut().zip(parts) {
            *o = num(p, what)?;
        }
        Ok(())
    };
    let mut row = ResultRow {
        scene_id: id(scene, "scene_id")?,
        im_id: id(im, "im_id")?,
        obj_id: id(obj, "obj_id")?,
        score: num(score, "score")?,
        r: [0.0; 9],
        t: [0.0; 3],
        time_s: num(time, "time")?,
    };
    nums(r, "R", &mut row.r)?;
    nums(t, "t", &mut row.t)?;
    Ok(row)
}

/// Suffix of the journal beside a results CSV written by [`ResultsFile`].
pub const JOURNAL_SUFFIX: &str = ".progress";

/// First word of a journal's header line (with the format version).
const JOURNAL_MAGIC: &str = "sccn-eval-journal 1";

/// How one frame of a run ended, as the journal records it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameOutcome {
    /// Run: its number of CSV rows and its pipeline seconds (the rows' time column).
    Done {
        /// Rows the frame wrote.
        rows: usize,
        /// Pipeline seconds.
        secs: f64,
    },
    /// Unreadable or failed: no rows.
    Skipped,
}

/// A results CSV written frame by frame, with a journal beside it (`OUT.csv.progress`: a header
/// line naming the run, then one line per completed frame, `IM_ID ROWS SECONDS` or
/// `IM_ID skipped`), so that a kill at any moment leaves a CSV that is valid up to the last frame
/// in the journal, and [`ResultsFile::resume`] continues the run. A frame's rows go out in one
/// write, its journal line after them (both unbuffered: in the OS once written, so a killed
/// process loses nothing written; a power cut is not covered until [`ResultsFile::finish`]
/// syncs). The journal is removed when the run finishes.
#[derive(Debug)]
pub struct ResultsFile {
    csv_path: PathBuf,
    journal_path: PathBuf,
    csv: std::fs::File,
    journal: std::fs::File,
}

/// What [`ResultsFile::resume`] found of an interrupted run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ResumedRun {
    /// The frames the journal records as complete, in run order.
    pub frames: Vec<(u32, FrameOutcome)>,
    /// The CSV rows of those frames, in file order.
    pub rows: Vec<ResultRow>,
}

fn read_err(path: &Path) -> impl Fn(std::io::Error) -> FileError + '_ {
    move |source| FileError::Read {
        path: path.to_path_buf(),
        source,
    }
}

fn write_err(path: &Path) -> impl Fn(std::io::Error) -> FileError + '_ {
    move |source| FileError::Write {
        path: path.to_path_buf(),
        source,
    }
}

/// The complete lines of `bytes` (each ended by `\n`) and the byte length they take.
fn complete_lines(bytes: &[u8]) -> (Vec<&[u8]>, usize) {
    let end = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let lines = bytes[..end]
        .split(|&b| b == b'\n')
        .take(bytes[..end].iter().filter(|&&b| b == b'\n').count())
        .collect();
    (lines, end)
}

impl ResultsFile {
    /// The journal of the results CSV `csv` (`csv` + [`JOURNAL_SUFFIX`]).
    pub fn journal_path(csv: &Path) -> PathBuf {
        let mut p = csv.as_os_str().to_owned();
        p.push(JOURNAL_SUFFIX);
        PathBuf::from(p)
    }

    /// Starts a new results file at `csv` (replacing one there) for the run described by `run`
    /// (one line: what a resume must match). The journal is made first, then the CSV with its
    /// header: an unwritable path or a full disk is an error here, before any frame.
    pub fn create(csv: &Path, run: &str) -> Result<Self, FileError> {
        let journal_path = Self::journal_path(csv);
        let mut journal = std::fs::File::create(&journal_path).map_err(write_err(&journal_path))?;
        journal
            .write_all(format!("{JOURNAL_MAGIC} {}\n", one_line(run)).as_bytes())
            .map_err(write_err(&journal_path))?;
        let mut file = std::fs::File::create(csv).map_err(write_err(csv))?;
        file.write_all(format!("{RESULTS_HEADER}\n").as_bytes())
            .map_err(write_err(csv))?;
        Ok(Self {
            csv_path: csv.to_path_buf(),
            journal_path,
            csv: file,
            journal,
        })
    }

    /// Continues the interrupted run of `run` that writes `csv`: reads the journal, keeps the CSV
    /// rows of the frames it records (checking each frame's row count), cuts off the rows of a
    /// frame it does not record (the one killed) and whatever part of a line a kill left, and
    /// opens both files to append. With neither file there, a new results file is started; a
    /// CSV without a journal (a finished run), a journal of another run, or files that do not
    /// agree are errors.
    pub fn resume(csv: &Path, run: &str) -> Result<(Self, ResumedRun), FileError> {
        let journal_path = Self::journal_path(csv);
        let invalid = |path: &Path, what: String| FileError::Invalid {
            path: path.to_path_buf(),
            what,
        };
        let journal_bytes = match std::fs::read(&journal_path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                if csv.exists() {
                    return Err(invalid(
                        csv,
                        format!(
                            "nothing to resume: there is no journal {} (the run that wrote \
                             the file finished); run without --resume to start over",
                            journal_path.display()
                        ),
                    ));
                }
                return Ok((Self::create(csv, run)?, ResumedRun::default()));
            }
            Err(e) => return Err(read_err(&journal_path)(e)),
        };
        let (lines, journal_len) = complete_lines(&journal_bytes);
        let Some((header, entries)) = lines.split_first() else {
            // Killed while the journal was being made: nothing was run.
            return Ok((Self::create(csv, run)?, ResumedRun::default()));
        };
        let want = format!("{JOURNAL_MAGIC} {}", one_line(run));
        if *header != want.as_bytes() {
            return Err(invalid(
                &journal_path,
                format!(
                    "the journal is of another run ({:?}; this run is {want:?}): run without \
                     --resume to start over",
                    String::from_utf8_lossy(header)
                ),
            ));
        }
        let mut frames = Vec::with_capacity(entries.len());
        for (k, line) in entries.iter().enumerate() {
            let bad = || invalid(&journal_path, format!("line {}: not a frame entry", k + 2));
            let text = std::str::from_utf8(line).map_err(|_| bad())?;
            let parts: Vec<&str> = text.split(' ').collect();
            let outcome = match parts.as_slice() {
                [_, "skipped"] => FrameOutcome::Skipped,
                [_, rows, secs] => FrameOutcome::Done {
                    rows: rows.parse().map_err(|_| bad())?,
                    secs: secs.parse().map_err(|_| bad())?,
                },
                _ => return Err(bad()),
            };
            let im_id: u32 = parts.first().and_then(|s| s.parse().ok()).ok_or_else(bad)?;
            frames.push((im_id, outcome));
        }
        if frames.is_empty() {
            return Ok((Self::create(csv, run)?, ResumedRun::default()));
        }
        // The CSV: the header, then the rows of the journal's frames in its order.
        let csv_bytes = std::fs::read(csv).map_err(read_err(csv))?;
        let header_line = format!("{RESULTS_HEADER}\n");
        let Some(body) = csv_bytes.strip_prefix(header_line.as_bytes()) else {
            return Err(invalid(
                csv,
                format!("does not start with the header line {RESULTS_HEADER:?}"),
            ));
        };
        let (csv_lines, _) = complete_lines(body);
        let mut rows = Vec::new();
        let mut kept_len = header_line.len();
        let mut line_iter = csv_lines.iter();
        for (im_id, outcome) in &frames {
            let FrameOutcome::Done { rows: n, .. } = *outcome else {
                continue;
            };
            for k in 0..n {
                let line = line_iter.next().ok_or_else(|| {
                    invalid(
                        csv,
                        format!(
                            "the journal gives image {im_id} {n} rows, the file ends after {k}"
                        ),
                    )
                })?;
                let row = std::str::from_utf8(line)
                    .map_err(|e| e.to_string())
                    .and_then(parse_result_row)
                    .map_err(|e| invalid(csv, format!("a row of image {im_id}: {e}")))?;
                if row.im_id != *im_id {
                    return Err(invalid(
                        csv,
                        format!(
                            "the journal gives image {im_id} {n} rows, row {} is of image {}",
                            k + 1,
                            row.im_id
                        ),
                    ));
                }
                kept_len += line.len() + 1;
                rows.push(row);
            }
        }
        let open = |path: &Path, len: usize| -> Result<std::fs::File, FileError> {
            let f = std::fs::OpenOptions::new()
                .append(true)
                .open(path)
                .map_err(write_err(path))?;
            f.set_len(len as u64).map_err(write_err(path))?;
            Ok(f)
        };
        let file = Self {
            csv: open(csv, kept_len)?,
            journal: open(&journal_path, journal_len)?,
            csv_path: csv.to_path_buf(),
            journal_path,
        };
        Ok((file, ResumedRun { frames, rows }))
    }

    /// Appends one completed frame: its rows (one write), then its journal line.
    pub fn write_frame(
        &mut self,
        im_id: u32,
        rows: &[ResultRow],
        outcome: FrameOutcome,
    ) -> Result<(), FileError> {
        let line = match outcome {
            FrameOutcome::Done { secs, .. } => {
                let mut text = String::new();
                for r in rows {
                    text.push_str(&format_result_row(r));
                    text.push('\n');
                }
                self.csv
                    .write_all(text.as_bytes())
                    .map_err(write_err(&self.csv_path))?;
                format!("{im_id} {} {secs}\n", rows.len())
            }
            FrameOutcome::Skipped => format!("{im_id} skipped\n"),
        };
        self.journal
            .write_all(line.as_bytes())
            .map_err(write_err(&self.journal_path))
    }

    /// Ends the run: syncs the CSV to disk and removes the journal.
    pub fn finish(self) -> Result<(), FileError> {
        self.csv.sync_all().map_err(write_err(&self.csv_path))?;
        drop(self.journal);
        std::fs::remove_file(&self.journal_path).map_err(write_err(&self.journal_path))
    }
}

/// `text` with line breaks replaced by spaces (a journal header is one line).
fn one_line(text: &str) -> String {
    text.replace(['\n', '\r'], " ")
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    fn tmp(name: &str, text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("sccn-bop-{}-{name}", std::process::id()));
        std::fs::write(&p, text).expect("write tmp");
        p
    }

    #[test]
    fn poses_read_bop_rotations_row_major_and_back() {
        let r = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0];
        let p = pose_from_rt(&r, [10.0, 20.0, 30.0]);
        assert_eq!(p.rotation[1], [4.0, 5.0, 6.0]);
        assert_eq!(p.translation_mm, [10.0, 20.0, 30.0]);
        assert_eq!(rotation_rows(&p), r);
        // x_cam = R x + t with R's rows as given
        assert_eq!(p.transform([1.0, 0.0, 0.0]), [11.0, 24.0, 37.0]);
        let gt = GtPose {
            r,
            t: [10.0, 20.0, 30.0],
            obj_id: 1,
        };
        assert_eq!(gt.pose(), p);
    }

    #[test]
    fn reads_scene_gt_and_camera() {
        let p = tmp(
            "gt.json",
            r#"{"38": [{"cam_R_m2c": [1,0,0,0,1,0,0,0,1], "cam_t_m2c": [1,2,3], "obj_id": 5}]}"#,
        );
        let gt = read_scene_gt(&p).expect("valid");
        assert_eq!(gt[&38][0].obj_id, 5);
        assert_eq!(gt[&38][0].t, [1.0, 2.0, 3.0]);
        let p = tmp(
            "cam.json",
            r#"{"7": {"cam_K": [500,0,320,0,500,240,0,0,1], "depth_scale": 1.0}}"#,
        );
        let cams = read_scene_camera(&p).expect("valid");
        assert_eq!(cams[&7].cam_k[2], 320.0);
        let p = tmp("bad.json", r#"{"x": []}"#);
        assert!(matches!(read_scene_gt(&p), Err(FileError::Invalid { .. })));
    }

    #[test]
    fn reads_targets_and_models_info() {
        let p = tmp(
            "t.json",
            r#"[{"im_id": 38, "inst_count": 1, "obj_id": 5, "scene_id": 2}]"#,
        );
        assert_eq!(
            read_targets(&p).expect("valid"),
            vec![Target {
                scene_id: 2,
                im_id: 38,
                obj_id: 5,
                inst_count: 1
            }]
        );
        let p = tmp(
            "mi.json",
            r#"{"10": {"diameter": 164.6, "min_x": -1, "min_y": -2, "min_z": -3, "size_x": 2,
               "size_y": 4, "size_z": 6, "symmetries_discrete": [[1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]]}}"#,
        );
        let mi = read_models_info(&p).expect("valid");
        assert!(mi[&10].is_symmetric());
        assert_eq!(mi[&10].size_z, 6.0);
    }

    #[test]
    fn result_rows_are_bop_csv() {
        let row = ResultRow {
            scene_id: 2,
            im_id: 38,
            obj_id: 1,
            score: 0.5,
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            t: [1.5, -2.0, 1000.0],
            time_s: 0.25,
        };
        assert_eq!(
            format_result_row(&row),
            "2,38,1,0.5,1 0 0 0 1 0 0 0 1,1.5 -2 1000,0.25"
        );
        let p = std::env::temp_dir().join(format!("sccn-res-{}.csv", std::process::id()));
        write_results(&p, &[row.clone(), row]).expect("writes");
        let text = std::fs::read_to_string(&p).expect("reads");
        assert_eq!(text.lines().count(), 3);
        assert_eq!(text.lines().next(), Some(RESULTS_HEADER));
    }

    fn row(im_id: u32, k: u32) -> ResultRow {
        let f = f64::from(k);
        ResultRow {
            scene_id: 2,
            im_id,
            obj_id: 1 + k,
            score: 0.1 * f,
            r: [1.0 / 3.0, -0.0, 2e-300, f.sqrt(), 1.0, 0.0, 0.0, 0.0, 1.0],
            t: [std::f64::consts::PI * f, -2.5e-7, 1000.0 + f / 7.0],
            time_s: 0.012_345_678_9 * f,
        }
    }

    #[test]
    fn rows_read_back_bit_for_bit() {
        // Random bit patterns of every kind (normal, subnormal, huge, negative zero, inf, NaN).
        let mut x: u64 = 0x243f_6a88_85a3_08d3;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            f64::from_bits(x)
        };
        for _ in 0..2000 {
            let mut r = row(7, 3);
            r.score = next();
            r.r = std::array::from_fn(|_| next());
            r.t = std::array::from_fn(|_| next());
            r.time_s = next();
            let back = parse_result_row(&format_result_row(&r)).expect("parses");
            let bits = |v: &ResultRow| {
                let mut b = vec![v.score.to_bits(), v.time_s.to_bits()];
                b.extend(v.r.iter().chain(&v.t).map(|x| x.to_bits()));
                b
            };
            // NaN payloads are not kept by text; every other value is.
            for (a, b) in bits(&r).into_iter().zip(bits(&back)) {
                let (fa, fb) = (f64::from_bits(a), f64::from_bits(b));
                assert!(a == b || (fa.is_nan() && fb.is_nan()), "{fa:e} -> {fb:e}");
            }
            assert_eq!((back.scene_id, back.im_id, back.obj_id), (2, 7, 4));
        }
        for bad in [
            "",
            "1,2,3",
            "1,2,3,0.5,1 0 0,1 2 3,0",
            "x,2,3,0.5,1 0 0 0 1 0 0 0 1,1 2 3,0",
        ] {
            assert!(parse_result_row(bad).is_err(), "{bad}");
        }
    }

    fn run_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sccn-results-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Frames 10 (two rows), 11 (skipped), 12 (one row) written, then the file as it stands.
    fn three_frames(csv: &Path) -> Vec<u8> {
        let mut f = ResultsFile::create(csv, "scene 2").unwrap();
        f.write_frame(
            10,
            &[row(10, 0), row(10, 1)],
            FrameOutcome::Done {
                rows: 2,
                secs: 0.25,
            },
        )
        .unwrap();
        f.write_frame(11, &[], FrameOutcome::Skipped).unwrap();
        f.write_frame(
            12,
            &[row(12, 2)],
            FrameOutcome::Done {
                rows: 1,
                secs: 1.0 / 3.0,
            },
        )
        .unwrap();
        drop(f);
        std::fs::read(csv).unwrap()
    }

    #[test]
    fn a_resumed_file_keeps_the_completed_frames_and_cuts_the_killed_one() {
        let d = run_dir("resume");
        let csv = d.join("out.csv");
        let full = three_frames(&csv);
        let journal = ResultsFile::journal_path(&csv);
        assert_eq!(journal, d.join("out.csv.progress"));
        // A kill in frame 13: half of its row written, no journal line.
        let mut cut = full.clone();
        cut.extend_from_slice(&format_result_row(&row(13, 5)).as_bytes()[..20]);
        std::fs::write(&csv, &cut).unwrap();
        let (mut f, done) = ResultsFile::resume(&csv, "scene 2").unwrap();
        assert_eq!(
            done.frames,
            vec![
                (
                    10,
                    FrameOutcome::Done {
                        rows: 2,
                        secs: 0.25
                    }
                ),
                (11, FrameOutcome::Skipped),
                (
                    12,
                    FrameOutcome::Done {
                        rows: 1,
                        secs: 1.0 / 3.0
                    }
                )
            ]
        );
        assert_eq!(done.rows, vec![row(10, 0), row(10, 1), row(12, 2)]);
        assert_eq!(std::fs::read(&csv).unwrap(), full, "the cut row is gone");
        f.write_frame(13, &[row(13, 5)], FrameOutcome::Done { rows: 1, secs: 2.0 })
            .unwrap();
        f.finish().unwrap();
        assert!(!journal.exists());
        let text = std::fs::read_to_string(&csv).unwrap();
        assert!(text.starts_with(RESULTS_HEADER));
        assert_eq!(text.lines().count(), 5);
        assert_eq!(
            parse_result_row(text.lines().last().unwrap()).unwrap(),
            row(13, 5)
        );
        // Finished: nothing to resume.
        let e = ResultsFile::resume(&csv, "scene 2").expect_err("finished");
        assert!(e.to_string().contains("nothing to resume"), "{e}");
    }

    #[test]
    fn a_kill_inside_a_journal_line_drops_that_frame() {
        let d = run_dir("journal-cut");
        let csv = d.join("out.csv");
        three_frames(&csv);
        let journal = ResultsFile::journal_path(&csv);
        let j = std::fs::read(&journal).unwrap();
        // Frame 12's line cut in half: its row is in the CSV but does not count.
        std::fs::write(&journal, &j[..j.len() - 5]).unwrap();
        let (_f, done) = ResultsFile::resume(&csv, "scene 2").unwrap();
        assert_eq!(done.frames.len(), 2);
        assert_eq!(done.rows.len(), 2);
        assert_eq!(std::fs::read_to_string(&csv).unwrap().lines().count(), 3);
        let j2 = std::fs::read_to_string(&journal).unwrap();
        assert!(j2.ends_with("11 skipped\n"), "{j2:?}");
        // Killed while the journal header was written: a new file.
        std::fs::write(&journal, b"sccn-eval-jou").unwrap();
        let (_f, done) = ResultsFile::resume(&csv, "scene 2").unwrap();
        assert_eq!(done, ResumedRun::default());
        assert_eq!(
            std::fs::read_to_string(&csv).unwrap(),
            format!("{RESULTS_HEADER}\n")
        );
    }

    #[test]
    fn files_that_do_not_agree_are_errors() {
        let d = run_dir("disagree");
        let csv = d.join("out.csv");
        let full = three_frames(&csv);
        let e = ResultsFile::resume(&csv, "scene 3").expect_err("another run");
        assert!(e.to_string().contains("another run"), "{e}");
        // A row of frame 10 lost: the journal's count no longer holds.
        let text = String::from_utf8(full.clone()).unwrap();
        let mut lines: Vec<&str> = text.lines().collect();
        lines.remove(2);
        std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
        let e = ResultsFile::resume(&csv, "scene 2").expect_err("rows lost");
        assert!(e.to_string().contains("row 2 is of image 12"), "{e}");
        std::fs::write(&csv, b"not,a,results,file\n").unwrap();
        let e = ResultsFile::resume(&csv, "scene 2").expect_err("no header");
        assert!(e.to_string().contains("header"), "{e}");
        // Neither file: a new run.
        let fresh = d.join("fresh.csv");
        let (_f, done) = ResultsFile::resume(&fresh, "scene 2").unwrap();
        assert!(done.frames.is_empty() && fresh.exists());
    }

    #[test]
    fn an_unwritable_results_path_fails_at_create() {
        let d = run_dir("unwritable");
        std::fs::write(d.join("file"), b"x").unwrap();
        let e = ResultsFile::create(&d.join("file/out.csv"), "scene 2").expect_err("not a dir");
        assert!(e.to_string().contains("file/out.csv"), "{e}");
    }

    #[test]
    fn an_oversized_json_file_is_refused_naming_the_limit() {
        let p = std::env::temp_dir().join(format!("sccn-bop-{}-huge.json", std::process::id()));
        let f = std::fs::File::create(&p).unwrap();
        // Sparse: no disk is used for the claimed size.
        f.set_len(crate::limits::JSON_BYTES.value + 1).unwrap();
        let e = read_scene_gt(&p).expect_err("too large");
        assert!(matches!(e, FileError::TooLarge { .. }), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("huge.json") && msg.contains("JSON_BYTES"),
            "{msg}"
        );
        std::fs::remove_file(&p).unwrap();
    }
}

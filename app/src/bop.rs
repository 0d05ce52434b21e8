//! BOP datasets (SPEC conventions): `scene_gt.json`, `scene_camera.json`, `scene_gt_info.json`,
//! `test_targets*.json`, `models/models_info.json`, and the results CSV
//! (`scene_id,im_id,obj_id,score,R,t,time`).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::camera::Camera;

/// Why a BOP file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum BopError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// A file is not valid BOP JSON.
    #[error("{path}: not valid BOP JSON: {source}")]
    Json {
        /// File.
        path: PathBuf,
        /// Parser error.
        source: serde_json::Error,
    },
    /// A value is unusable.
    #[error("{path}: {what}")]
    Invalid {
        /// File.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// The dataset has no frame to run.
    #[error("{path}: {what}")]
    Empty {
        /// Dataset or file.
        path: PathBuf,
        /// What is empty.
        what: String,
    },
}

fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, BopError> {
    let text = std::fs::read_to_string(path).map_err(|source| BopError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| BopError::Json {
        path: path.to_path_buf(),
        source,
    })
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

fn parse_keys<V>(path: &Path, raw: BTreeMap<String, V>) -> Result<BTreeMap<u32, V>, BopError> {
    raw.into_iter()
        .map(|(k, v)| {
            k.parse::<u32>()
                .map(|id| (id, v))
                .map_err(|_| BopError::Invalid {
                    path: path.to_path_buf(),
                    what: format!("key {k:?} is not an integer id"),
                })
        })
        .collect()
}

/// Reads `scene_gt.json`: image id -> poses.
pub fn read_scene_gt(path: &Path) -> Result<BTreeMap<u32, Vec<GtPose>>, BopError> {
    parse_keys(path, read_json(path)?)
}

/// Reads `scene_camera.json`: image id -> camera.
pub fn read_scene_camera(path: &Path) -> Result<BTreeMap<u32, SceneCamera>, BopError> {
    parse_keys(path, read_json(path)?)
}

/// Reads `scene_gt_info.json`: image id -> info per ground-truth entry.
pub fn read_scene_gt_info(path: &Path) -> Result<BTreeMap<u32, Vec<GtInfo>>, BopError> {
    parse_keys(path, read_json(path)?)
}

/// Reads a BOP'19 targets file.
pub fn read_targets(path: &Path) -> Result<Vec<Target>, BopError> {
    read_json(path)
}

/// Reads `models_info.json`: object id -> info.
pub fn read_models_info(path: &Path) -> Result<BTreeMap<u32, ModelInfo>, BopError> {
    parse_keys(path, read_json(path)?)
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
    pub fn scene(&self, split: &str, scene_id: u32) -> Result<BopScene, BopError> {
        let dir = self.scene_dir(split, scene_id);
        if !dir.is_dir() {
            return Err(BopError::Empty {
                path: dir,
                what: "scene directory does not exist".into(),
            });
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
    pub fn models_info(&self) -> Result<BTreeMap<u32, ModelInfo>, BopError> {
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
    pub fn camera(&self, im_id: u32) -> Result<Camera, BopError> {
        let path = self.dir.join("scene_camera.json");
        let c = self.cameras.get(&im_id).ok_or_else(|| BopError::Invalid {
            path: path.clone(),
            what: format!("no entry for image {im_id}"),
        })?;
        Camera::from_k(&c.cam_k).map_err(|what| BopError::Invalid { path, what })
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

/// Header line of the BOP results CSV.
pub const RESULTS_HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";

/// Formats one row: R and t as space-separated numbers, as the BOP toolkit reads them.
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
pub fn write_results(path: &Path, rows: &[ResultRow]) -> Result<(), BopError> {
    let io = |source| BopError::Io {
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
        assert!(matches!(read_scene_gt(&p), Err(BopError::Invalid { .. })));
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
}

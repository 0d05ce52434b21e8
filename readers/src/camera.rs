//! Pinhole cameras (SPEC conventions): BOP `camera.json` and `scene_camera.json` `cam_K`.

use std::path::Path;

use sccn_core::pnp::CameraIntrinsics;
use serde::Deserialize;

use crate::FileError;

/// Why a camera could not be read: the readers' one error type, under this module's old name.
pub type CameraError = FileError;

/// A camera file's content: the core's pinhole intrinsics (px; pixel (u, v) has its centre at
/// (u + 0.5, v + 0.5), SPEC conventions) and the image size when the file gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Focal lengths and principal point, px (focal lengths > 0).
    pub intrinsics: CameraIntrinsics,
    /// Image width, px, when the file gives it.
    pub width: Option<usize>,
    /// Image height, px, when the file gives it.
    pub height: Option<usize>,
}

impl Camera {
    /// LM-O's Kinect intrinsics (640 x 480), the default when no camera is given.
    pub const LMO: Camera = Camera {
        intrinsics: CameraIntrinsics::new(572.4114, 573.57043, 325.2611, 242.04899),
        width: Some(640),
        height: Some(480),
    };

    /// From a row-major 3x3 `cam_K`; rejects skew, a non-unit last row and bad focal lengths.
    pub fn from_k(k: &[f64; 9]) -> Result<Self, String> {
        if k.iter().any(|v| !v.is_finite()) {
            return Err("cam_K has a non-finite entry".into());
        }
        if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            return Err(format!("cam_K {k:?} is not [fx 0 cx; 0 fy cy; 0 0 1]"));
        }
        if k[0] <= 0.0 || k[4] <= 0.0 {
            return Err(format!("focal lengths {} and {} must be > 0", k[0], k[4]));
        }
        Ok(Self {
            intrinsics: CameraIntrinsics::new(k[0], k[4], k[2], k[5]),
            width: None,
            height: None,
        })
    }

    /// Row-major 3x3 K.
    pub fn k(&self) -> [f64; 9] {
        let c = &self.intrinsics;
        [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
    }

    /// Reads a BOP `camera.json` (`fx`, `fy`, `cx`, `cy`, `width`, `height`), or a file with a
    /// `cam_K` entry (one entry of `scene_camera.json`).
    pub fn from_file(path: &Path) -> Result<Self, FileError> {
        Self::from_json(path, &crate::error::read_json_text(path)?)
    }

    /// Parses the text of [`Camera::from_file`]; `path` names the file in errors.
    pub fn from_json(path: &Path, text: &str) -> Result<Self, FileError> {
        #[derive(Deserialize)]
        struct Raw {
            fx: Option<f64>,
            fy: Option<f64>,
            cx: Option<f64>,
            cy: Option<f64>,
            width: Option<usize>,
            height: Option<usize>,
            #[serde(rename = "cam_K")]
            cam_k: Option<[f64; 9]>,
        }
        let raw: Raw = crate::error::parse_json(path, text, "a BOP camera file")?;
        let invalid = |what: String| FileError::invalid(path, what);
        let k = match (raw.cam_k, raw.fx, raw.fy, raw.cx, raw.cy) {
            (Some(k), ..) => k,
            (None, Some(fx), Some(fy), Some(cx), Some(cy)) => {
                [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
            }
            _ => return Err(invalid("neither cam_K nor fx, fy, cx, cy are given".into())),
        };
        let mut cam = Self::from_k(&k).map_err(invalid)?;
        cam.width = raw.width;
        cam.height = raw.height;
        Ok(cam)
    }
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn reads_bop_camera_json() {
        let c = Camera::from_json(
            Path::new("camera.json"),
            r#"{"cx": 325.2611, "cy": 242.04899, "depth_scale": 1.0, "fx": 572.4114,
               "fy": 573.57043, "height": 480, "width": 640}"#,
        )
        .expect("valid");
        assert_eq!(c, Camera::LMO);
    }

    #[test]
    fn reads_cam_k_and_rejects_skew() {
        let c = Camera::from_json(
            Path::new("c.json"),
            r#"{"cam_K": [500, 0, 320, 0, 510, 240, 0, 0, 1]}"#,
        )
        .expect("valid");
        assert_eq!(
            c.intrinsics,
            CameraIntrinsics::new(500.0, 510.0, 320.0, 240.0)
        );
        assert_eq!(c.k(), [500.0, 0.0, 320.0, 0.0, 510.0, 240.0, 0.0, 0.0, 1.0]);
        let e = Camera::from_json(
            Path::new("c.json"),
            r#"{"cam_K": [500, 1, 320, 0, 510, 240, 0, 0, 1]}"#,
        )
        .expect_err("skew");
        assert!(e.to_string().contains("c.json"));
    }

    #[test]
    fn an_oversized_camera_file_is_refused_naming_the_limit() {
        let p = std::env::temp_dir().join(format!("sccn-cam-{}-huge.json", std::process::id()));
        // Sparse: no disk is used for the claimed size.
        let f = std::fs::File::create(&p).expect("create");
        f.set_len(crate::limits::JSON_BYTES.value + 1)
            .expect("size");
        let e = Camera::from_file(&p).expect_err("too large");
        assert!(matches!(e, FileError::TooLarge { .. }), "{e}");
        assert!(e.to_string().contains("JSON_BYTES"), "{e}");
        std::fs::remove_file(&p).expect("remove");
    }
}

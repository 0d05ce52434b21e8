//! The one error type of the JSON readers (camera, BOP files and results, package manifest):
//! every variant names the file it is about.

use std::path::{Path, PathBuf};

use crate::limits::{JSON_BYTES, LimitError, ReadError};

/// Why a camera file, a BOP file or a package manifest could not be read (or a results file
/// written).
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// The file could not be created, written, synced or removed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// The file is not JSON of the expected structure.
    #[error("{path}: not {expected}: {source}")]
    Json {
        /// File.
        path: PathBuf,
        /// What the file should be ("a BOP camera file", "valid BOP JSON", ...).
        expected: &'static str,
        /// Parser error (with line and column).
        source: serde_json::Error,
    },
    /// The file is larger than [`JSON_BYTES`].
    #[error("{path}: {source}")]
    TooLarge {
        /// File.
        path: PathBuf,
        /// The limit.
        source: LimitError,
    },
    /// A value is unusable, or what the file describes is not there (naming the field or entry).
    #[error("{path}: {what}")]
    Invalid {
        /// File, or the directory it is about.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// A file a package manifest names does not exist.
    #[error("{manifest}: field {field} names {file}, which does not exist")]
    MissingFile {
        /// Manifest path.
        manifest: PathBuf,
        /// Manifest field, e.g. `segmentation.onnx`.
        field: &'static str,
        /// The missing file (resolved against the package directory).
        file: PathBuf,
    },
}

impl FileError {
    /// A [`FileError::Invalid`] about `path`.
    pub fn invalid(path: &Path, what: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }
}

/// Reads a JSON file as text, held to [`JSON_BYTES`].
pub fn read_json_text(path: &Path) -> Result<String, FileError> {
    crate::limits::read_text(path, JSON_BYTES).map_err(|e| match e {
        ReadError::Io(source) => FileError::Read {
            path: path.to_path_buf(),
            source,
        },
        ReadError::TooLarge(source) => FileError::TooLarge {
            path: path.to_path_buf(),
            source,
        },
    })
}

/// Parses JSON text of the structure `T`; `path` names the file and `expected` what it should be
/// in errors.
pub fn parse_json<T: serde::de::DeserializeOwned>(
    path: &Path,
    text: &str,
    expected: &'static str,
) -> Result<T, FileError> {
    serde_json::from_str(text).map_err(|source| FileError::Json {
        path: path.to_path_buf(),
        expected,
        source,
    })
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn each_reader_names_its_file_and_what_it_expected() {
        let p = Path::new("x.json");
        let cam = crate::camera::Camera::from_json(p, "[").expect_err("not JSON");
        assert!(
            cam.to_string()
                .starts_with("x.json: not a BOP camera file: "),
            "{cam}"
        );
        let pkg =
            crate::package::ModelPackage::from_json(Path::new("."), p, "{").expect_err("not JSON");
        assert!(
            pkg.to_string()
                .starts_with("x.json: not a valid sccn manifest: "),
            "{pkg}"
        );
        let bop = crate::bop::parse_targets(p, "{").expect_err("not JSON");
        assert!(
            bop.to_string().starts_with("x.json: not valid BOP JSON: "),
            "{bop}"
        );
        for e in [cam, pkg, bop] {
            assert!(matches!(e, FileError::Json { .. }), "{e}");
        }
    }

    #[test]
    fn reads_and_writes_are_told_apart() {
        let dir = std::env::temp_dir().join(format!("sccn-fileerror-{}", std::process::id()));
        let missing = dir.join("no-such-dir").join("f.json");
        let e = read_json_text(&missing).expect_err("missing");
        assert!(matches!(e, FileError::Read { .. }), "{e}");
        assert!(e.to_string().starts_with("cannot read "), "{e}");
        let e = crate::bop::write_results(&missing, &[]).expect_err("no directory");
        assert!(matches!(e, FileError::Write { .. }), "{e}");
        assert!(e.to_string().starts_with("cannot write "), "{e}");
        assert!(e.to_string().contains("f.json"), "{e}");
    }
}

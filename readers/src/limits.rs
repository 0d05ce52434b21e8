//! Upper bounds on what one input may make a reader allocate, and the bounded file read the
//! readers share.
//!
//! A corrupt or hostile file must not make sccn try to allocate what its header claims (a PNG of
//! 100000 x 100000 px, a PLY of 4 billion vertices, a 50 GB "JSON" file). Every reader checks its
//! input against the limit here that applies and refuses beyond it with a [`LimitError`] that
//! names the limit, its value and this module's constant. The bounds are far above what the
//! pipeline meets (640 x 480 frames, BOP meshes of a few MB, scene files of a few MB).
//!
//! | limit | value | readers |
//! |---|---|---|
//! | [`JSON_BYTES`] | 64 MiB | package manifest, camera file, BOP `scene_gt` / `scene_camera` / `scene_gt_info` / targets / `models_info` |
//! | [`IMAGE_FILE_BYTES`] | 256 MiB | image files (PNG, JPEG, PPM / PGM) of [`crate::imageio::load_rgb`], textures of the renderer |
//! | [`IMAGE_SIDE`] | 16384 px | every image and every frame of a PNM stream (`stream --ppm-stdin`) |
//! | [`IMAGE_PIXELS`] | 2^25 px (8192 x 4096) | the same |
//! | [`PLY_FILE_BYTES`] | 1 GiB | PLY meshes ([`crate::mesh`]) |
//! | [`PLY_ELEMENT_COUNT`] | 2^24 | entries of one PLY element (vertices, faces, any other) |
//! | [`PLY_LIST_LEN`] | 2^16 | items of one PLY list (vertices of one face) |
//! | [`PLY_TRIANGLES`] | 2^25 | triangles of one PLY after fanning its polygons |
//! | [`OBJ_FILE_BYTES`] | 1 GiB | OBJ meshes of the renderer |
//! | [`MTL_FILE_BYTES`] | 16 MiB | MTL material files of the renderer |
//! | [`PATH_LINE_BYTES`] | 64 KiB | one image path line of `stream --stdin` |

use std::io::Read;
use std::path::Path;

/// One upper bound: its constant's name, value, unit and what it bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limit {
    /// The constant's name in this module.
    pub name: &'static str,
    /// The largest value allowed.
    pub value: u64,
    /// Unit of the value (plural).
    pub unit: &'static str,
    /// What is bounded ("a JSON file").
    pub of: &'static str,
}

/// Bytes of one JSON file.
pub const JSON_BYTES: Limit = Limit {
    name: "JSON_BYTES",
    value: 64 << 20,
    unit: "bytes",
    of: "a JSON file",
};
/// Bytes of one image file.
pub const IMAGE_FILE_BYTES: Limit = Limit {
    name: "IMAGE_FILE_BYTES",
    value: 256 << 20,
    unit: "bytes",
    of: "an image file",
};
/// Width or height of one image.
pub const IMAGE_SIDE: Limit = Limit {
    name: "IMAGE_SIDE",
    value: 16384,
    unit: "px",
    of: "an image side",
};
/// Pixels of one image.
pub const IMAGE_PIXELS: Limit = Limit {
    name: "IMAGE_PIXELS",
    value: 1 << 25,
    unit: "pixels",
    of: "an image",
};
/// Bytes of one PLY file.
pub const PLY_FILE_BYTES: Limit = Limit {
    name: "PLY_FILE_BYTES",
    value: 1 << 30,
    unit: "bytes",
    of: "a PLY file",
};
/// Entries of one PLY element.
pub const PLY_ELEMENT_COUNT: Limit = Limit {
    name: "PLY_ELEMENT_COUNT",
    value: 1 << 24,
    unit: "entries",
    of: "a PLY element",
};
/// Items of one PLY list property.
pub const PLY_LIST_LEN: Limit = Limit {
    name: "PLY_LIST_LEN",
    value: 1 << 16,
    unit: "items",
    of: "a PLY list",
};
/// Triangles of one PLY mesh.
pub const PLY_TRIANGLES: Limit = Limit {
    name: "PLY_TRIANGLES",
    value: 1 << 25,
    unit: "triangles",
    of: "a PLY mesh",
};
/// Bytes of one OBJ file.
pub const OBJ_FILE_BYTES: Limit = Limit {
    name: "OBJ_FILE_BYTES",
    value: 1 << 30,
    unit: "bytes",
    of: "an OBJ file",
};
/// Bytes of one MTL file.
pub const MTL_FILE_BYTES: Limit = Limit {
    name: "MTL_FILE_BYTES",
    value: 16 << 20,
    unit: "bytes",
    of: "an MTL file",
};
/// Bytes of one line of `stream --stdin` (an image path).
pub const PATH_LINE_BYTES: Limit = Limit {
    name: "PATH_LINE_BYTES",
    value: 64 << 10,
    unit: "bytes",
    of: "an image path line",
};

/// An input over a [`Limit`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{} of {}{} {}: over the limit of {} {} (sccn_app::limits::{})",
    limit.of,
    if *at_least { "more than " } else { "" },
    if *at_least { limit.value } else { *found },
    limit.unit,
    limit.value,
    limit.unit,
    limit.name
)]
pub struct LimitError {
    /// The limit.
    pub limit: Limit,
    /// What the input has (or claims).
    pub found: u64,
    /// True when only "more than the limit" is known (a stream read up to the limit).
    pub at_least: bool,
}

impl Limit {
    /// `Ok` when `found` is within the limit.
    pub fn check(self, found: u64) -> Result<(), LimitError> {
        if found <= self.value {
            Ok(())
        } else {
            Err(LimitError {
                limit: self,
                found,
                at_least: false,
            })
        }
    }

    /// [`Limit::check`] for a `usize` count.
    pub fn check_usize(self, found: usize) -> Result<(), LimitError> {
        self.check(u64::try_from(found).unwrap_or(u64::MAX))
    }
}

/// Why [`read_file`] failed.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The OS refused (missing file, no permission, not UTF-8 for [`read_text`]).
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The file is larger than the limit.
    #[error(transparent)]
    TooLarge(#[from] LimitError),
}

/// Reads a whole file of at most `limit` bytes: a regular file's size is checked before
/// anything is read; anything else (a pipe, a device) is read up to the limit and refused past
/// it, so that no more than `limit` + 1 bytes are ever held.
pub fn read_file(path: &Path, limit: Limit) -> Result<Vec<u8>, ReadError> {
    let file = std::fs::File::open(path)?;
    let size = file
        .metadata()
        .ok()
        .filter(std::fs::Metadata::is_file)
        .map(|m| m.len());
    if let Some(n) = size {
        limit.check(n)?;
    }
    let reserve = usize::try_from(size.unwrap_or(0).min(limit.value)).unwrap_or(0);
    let mut bytes = Vec::with_capacity(reserve);
    file.take(limit.value.saturating_add(1))
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit.value {
        return Err(LimitError {
            limit,
            found: bytes.len() as u64,
            at_least: true,
        }
        .into());
    }
    Ok(bytes)
}

/// [`read_file`] of a UTF-8 text file.
pub fn read_text(path: &Path, limit: Limit) -> Result<String, ReadError> {
    String::from_utf8(read_file(path, limit)?).map_err(|_| {
        ReadError::Io(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "stream did not contain valid UTF-8",
        ))
    })
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn the_message_names_the_limit_and_its_constant() {
        let e = JSON_BYTES.check(70_000_000).expect_err("over");
        assert_eq!(
            e.to_string(),
            "a JSON file of 70000000 bytes: over the limit of 67108864 bytes \
             (sccn_app::limits::JSON_BYTES)"
        );
        assert!(JSON_BYTES.check(JSON_BYTES.value).is_ok());
        let e = LimitError {
            limit: PLY_FILE_BYTES,
            found: PLY_FILE_BYTES.value + 1,
            at_least: true,
        };
        assert!(
            e.to_string()
                .starts_with("a PLY file of more than 1073741824 bytes")
        );
    }

    #[test]
    fn a_file_over_the_limit_is_refused_before_and_while_reading() {
        let dir = std::env::temp_dir().join(format!("sccn-limits-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let small = Limit {
            name: "TEST",
            value: 10,
            unit: "bytes",
            of: "a test file",
        };
        let p = dir.join("eleven");
        std::fs::write(&p, b"01234567890").unwrap();
        match read_file(&p, small) {
            Err(ReadError::TooLarge(e)) => assert_eq!((e.found, e.at_least), (11, false)),
            other => panic!("{other:?}"),
        }
        std::fs::write(&p, b"0123456789").unwrap();
        assert_eq!(read_file(&p, small).unwrap().len(), 10);
        // Not a regular file: read up to the limit, then refused.
        if cfg!(unix) {
            match read_file(Path::new("/dev/zero"), small) {
                Err(ReadError::TooLarge(e)) => assert_eq!((e.found, e.at_least), (11, true)),
                other => panic!("{other:?}"),
            }
        }
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        assert!(matches!(read_text(&p, small), Err(ReadError::Io(_))));
        assert!(matches!(
            read_file(&dir.join("missing"), small),
            Err(ReadError::Io(_))
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! PLY meshes (ASCII, binary little- and big-endian): the vertex positions (x, y, z in mm), which
//! is what the metrics (ADD, ADD-S) and the overlay need.

use std::path::{Path, PathBuf};

/// Why a PLY file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// The file is not a PLY this reader understands.
    #[error("{path}: {what}")]
    Format {
        /// File.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    LittleEndian,
    BigEndian,
}

#[derive(Debug, Clone)]
enum Property {
    Scalar { name: String, ty: ScalarType },
    List { count: ScalarType, item: ScalarType },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum ScalarType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl ScalarType {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }
    fn read(self, b: &[u8], enc: Encoding) -> f64 {
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if enc == Encoding::BigEndian {
                    <$t>::from_be_bytes(a) as f64
                } else {
                    <$t>::from_le_bytes(a) as f64
                }
            }};
        }
        match self {
            Self::I8 => b[0] as i8 as f64,
            Self::U8 => b[0] as f64,
            Self::I16 => get!(i16, 2),
            Self::U16 => get!(u16, 2),
            Self::I32 => get!(i32, 4),
            Self::U32 => get!(u32, 4),
            Self::F32 => get!(f32, 4),
            Self::F64 => get!(f64, 8),
        }
    }
}

struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

/// Vertex positions of a mesh, model frame, mm.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshPoints {
    /// The vertices, in file order.
    pub points: Vec<[f32; 3]>,
}

impl MeshPoints {
    /// Axis-aligned bounding box (min, size), mm; `None` when empty.
    pub fn bounding_box(&self) -> Option<([f32; 3], [f32; 3])> {
        let first = *self.points.first()?;
        let (mut lo, mut hi) = (first, first);
        for p in &self.points {
            for i in 0..3 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        Some((lo, [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]]))
    }
}

/// Reads the vertex positions of a PLY file.
pub fn read_ply_points(path: &Path) -> Result<MeshPoints, MeshError> {
    let bytes = std::fs::read(path).map_err(|source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_ply_points(path, &bytes)
}

/// Parses PLY bytes; `path` names the source in errors.
pub fn parse_ply_points(path: &Path, bytes: &[u8]) -> Result<MeshPoints, MeshError> {
    let err = |what: String| MeshError::Format {
        path: path.to_path_buf(),
        what,
    };
    let marker = b"end_header";
    let end = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .ok_or_else(|| err("no end_header".into()))?;
    let mut body = end + marker.len();
    // The header ends with "end_header\n" (or "\r\n").
    if bytes.get(body) == Some(&b'\r') {
        body += 1;
    }
    if bytes.get(body) == Some(&b'\n') {
        body += 1;
    }
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| err("header is not text".into()))?;
    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err(err("does not start with 'ply'".into()));
    }
    let mut enc = None;
    let mut elements: Vec<Element> = Vec::new();
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["format", f, _] => {
                enc = Some(match *f {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::LittleEndian,
                    "binary_big_endian" => Encoding::BigEndian,
                    other => return Err(err(format!("unknown format {other}"))),
                })
            }
            ["element", name, count] => elements.push(Element {
                name: (*name).to_string(),
                count: count
                    .parse()
                    .map_err(|_| err(format!("bad element count {count}")))?,
                props: Vec::new(),
            }),
            ["property", "list", c, i, _] => {
                let (Some(count), Some(item)) = (ScalarType::parse(c), ScalarType::parse(i)) else {
                    return Err(err(format!("bad list property: {line}")));
                };
                elements
                    .last_mut()
                    .ok_or_else(|| err("property before element".into()))?
                    .props
                    .push(Property::List { count, item });
            }
            ["property", t, name] => {
                let ty = ScalarType::parse(t).ok_or_else(|| err(format!("bad type {t}")))?;
                elements
                    .last_mut()
                    .ok_or_else(|| err("property before element".into()))?
                    .props
                    .push(Property::Scalar {
                        name: (*name).to_string(),
                        ty,
                    });
            }
            _ => {}
        }
    }
    let enc = enc.ok_or_else(|| err("no format line".into()))?;
    let vi = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| err("no vertex element".into()))?;
    let find = |n: &str| {
        elements[vi].props.iter().position(|p| match p {
            Property::Scalar { name, .. } => name == n,
            Property::List { .. } => false,
        })
    };
    let (Some(ix), Some(iy), Some(iz)) = (find("x"), find("y"), find("z")) else {
        return Err(err("vertex element lacks x, y or z".into()));
    };
    let n = elements[vi].count;
    let mut points = Vec::with_capacity(n.min(1 << 24));
    let data = &bytes[body..];
    if enc == Encoding::Ascii {
        let text = std::str::from_utf8(data).map_err(|_| err("ASCII body is not text".into()))?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        for e in &elements[..vi] {
            for _ in 0..e.count {
                lines
                    .next()
                    .ok_or_else(|| err("file ends inside an element".into()))?;
            }
        }
        for k in 0..n {
            let line = lines
                .next()
                .ok_or_else(|| err(format!("file ends at vertex {k} of {n}")))?;
            let vals: Vec<&str> = line.split_whitespace().collect();
            let get = |i: usize| -> Result<f32, MeshError> {
                vals.get(i)
                    .and_then(|s| s.parse::<f32>().ok())
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| err(format!("vertex {k}: bad value in {line:?}")))
            };
            points.push([get(ix)?, get(iy)?, get(iz)?]);
        }
    } else {
        let mut pos = 0usize;
        let short = |what: &str| err(format!("binary body ends inside {what}"));
        for e in &elements[..vi] {
            for _ in 0..e.count {
                for p in &e.props {
                    match p {
                        Property::Scalar { ty, .. } => pos += ty.size(),
                        Property::List { count, item } => {
                            let b = data
                                .get(pos..pos + count.size())
                                .ok_or_else(|| short(&e.name))?;
                            let len = count.read(b, enc);
                            if !(0.0..=1e9).contains(&len) {
                                return Err(err(format!("bad list length {len}")));
                            }
                            pos += count.size() + len as usize * item.size();
                        }
                    }
                }
            }
        }
        for k in 0..n {
            let mut xyz = [0f32; 3];
            for (pi, p) in elements[vi].props.iter().enumerate() {
                match p {
                    Property::Scalar { ty, .. } => {
                        let b = data
                            .get(pos..pos + ty.size())
                            .ok_or_else(|| err(format!("file ends at vertex {k} of {n}")))?;
                        let v = ty.read(b, enc) as f32;
                        if pi == ix {
                            xyz[0] = v;
                        } else if pi == iy {
                            xyz[1] = v;
                        } else if pi == iz {
                            xyz[2] = v;
                        }
                        pos += ty.size();
                    }
                    Property::List { count, item } => {
                        let b = data
                            .get(pos..pos + count.size())
                            .ok_or_else(|| short("vertex"))?;
                        pos += count.size() + count.read(b, enc) as usize * item.size();
                    }
                }
            }
            if xyz.iter().any(|v| !v.is_finite()) {
                return Err(err(format!("vertex {k} is not finite")));
            }
            points.push(xyz);
        }
    }
    Ok(MeshPoints { points })
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn ascii_with_extra_properties() {
        let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
                    property float z\nproperty uchar red\nelement face 1\n\
                    property list uchar int vertex_indices\nend_header\n1 2 3 255\n-4 5.5 6 0\n3 0 1 1\n";
        let m = parse_ply_points(Path::new("a.ply"), text.as_bytes()).expect("valid");
        assert_eq!(m.points, vec![[1.0, 2.0, 3.0], [-4.0, 5.5, 6.0]]);
        assert_eq!(m.bounding_box(), Some(([-4.0, 2.0, 3.0], [5.0, 3.5, 3.0])));
    }

    #[test]
    fn binary_little_endian_xyz() {
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\n\
                      property float y\nproperty float z\nend_header\n"
            .to_vec();
        for v in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let m = parse_ply_points(Path::new("b.ply"), &b).expect("valid");
        assert_eq!(m.points[1], [4.0, 5.0, 6.0]);
        // Truncated body is an error naming the file, not a panic.
        let e = parse_ply_points(Path::new("b.ply"), &b[..b.len() - 3]).expect_err("short");
        assert!(e.to_string().contains("b.ply"));
    }

    #[test]
    fn not_a_ply() {
        assert!(parse_ply_points(Path::new("c.ply"), b"hello").is_err());
    }
}

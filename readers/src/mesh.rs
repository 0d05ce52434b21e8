//! PLY meshes (ASCII, binary little- and big-endian): the one PLY reader of the workspace.
//!
//! [`read_ply_points`] gives the vertex positions (x, y, z in mm), which is what the metrics
//! (ADD, ADD-S) and the overlay need; [`read_ply`] gives the whole mesh (positions, normals,
//! colours, triangles), which is what the renderer `sccn-synth` draws.

use std::path::{Path, PathBuf};

/// Why a PLY file could not be read. Every variant names the file.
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
    /// The file is not a PLY this reader understands (bad header, bad number, short data, a
    /// face index out of range).
    #[error("{path}: {what}")]
    Format {
        /// File.
        path: PathBuf,
        /// What is wrong (with the line number for ASCII files).
        what: String,
    },
    /// The file, or what its header claims, is over a limit of [`crate::limits`]
    /// ([`PLY_FILE_BYTES`](crate::limits::PLY_FILE_BYTES),
    /// [`PLY_ELEMENT_COUNT`](crate::limits::PLY_ELEMENT_COUNT),
    /// [`PLY_LIST_LEN`](crate::limits::PLY_LIST_LEN),
    /// [`PLY_TRIANGLES`](crate::limits::PLY_TRIANGLES)).
    #[error("{path}: {source}")]
    TooLarge {
        /// File.
        path: PathBuf,
        /// The limit.
        source: crate::limits::LimitError,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    LittleEndian,
    BigEndian,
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

    fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar {
        name: String,
        ty: ScalarType,
    },
    List {
        name: String,
        count: ScalarType,
        item: ScalarType,
    },
}

#[derive(Debug, Clone)]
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

/// Everything the reader takes from a PLY: the `vertex` element's `x y z` (required),
/// `nx ny nz` and `red green blue` (when all three are present), and the `face` element's
/// `vertex_indices` (or `vertex_index`) lists. Other elements and properties are skipped.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlyMesh {
    /// Vertex positions in file order, file units (mm for BOP models). Not checked: a NaN or
    /// infinite coordinate is returned as read.
    pub positions: Vec<[f32; 3]>,
    /// Vertex normals as stored (not normalised), when the file has `nx`, `ny` and `nz`.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Vertex colours in [0, 1] when the file has `red`, `green` and `blue`: integer types are
    /// divided by 255, float types are taken as stored.
    pub colors: Option<Vec<[f32; 3]>>,
    /// Triangles as vertex indices (each checked against the vertex count); polygons are fanned
    /// from their first vertex: (0, k, k + 1).
    pub faces: Vec<[u32; 3]>,
}

/// Reads the vertex positions of a PLY file; a NaN or infinite coordinate is an error.
pub fn read_ply_points(path: &Path) -> Result<MeshPoints, MeshError> {
    let bytes = read_bytes(path)?;
    parse_ply_points(path, &bytes)
}

/// Parses PLY bytes into vertex positions; `path` names the source in errors.
pub fn parse_ply_points(path: &Path, bytes: &[u8]) -> Result<MeshPoints, MeshError> {
    let mesh = parse_ply(path, bytes)?;
    if let Some(k) = mesh
        .positions
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err(MeshError::Format {
            path: path.to_path_buf(),
            what: format!("vertex {k} is not finite"),
        });
    }
    Ok(MeshPoints {
        points: mesh.positions,
    })
}

/// Reads a whole PLY mesh (see [`PlyMesh`]).
pub fn read_ply(path: &Path) -> Result<PlyMesh, MeshError> {
    let bytes = read_bytes(path)?;
    parse_ply(path, &bytes)
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, MeshError> {
    crate::limits::read_file(path, crate::limits::PLY_FILE_BYTES).map_err(|e| match e {
        crate::limits::ReadError::Io(source) => MeshError::Io {
            path: path.to_path_buf(),
            source,
        },
        crate::limits::ReadError::TooLarge(source) => MeshError::TooLarge {
            path: path.to_path_buf(),
            source,
        },
    })
}

/// Reads the values of the body, in whatever encoding the file has.
struct Body<'a> {
    path: &'a Path,
    enc: Encoding,
    data: &'a [u8],
    pos: usize,
    /// ASCII: the tokens of the current line, the next one to read and the line number.
    tokens: Vec<&'a str>,
    tok: usize,
    line: usize,
}

impl<'a> Body<'a> {
    fn err(&self, what: impl std::fmt::Display) -> MeshError {
        MeshError::Format {
            path: self.path.to_path_buf(),
            what: match self.enc {
                Encoding::Ascii => format!("line {}: {what}", self.line),
                _ => what.to_string(),
            },
        }
    }

    /// ASCII: moves to the next non-empty line (one element per line).
    fn start_row(&mut self) -> Result<(), MeshError> {
        if self.enc != Encoding::Ascii {
            return Ok(());
        }
        loop {
            let Some(rest) = self.data.get(self.pos..).filter(|r| !r.is_empty()) else {
                return Err(self.err("file ends inside an element"));
            };
            let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
            let line = std::str::from_utf8(&rest[..end]).map_err(|_| self.err("not UTF-8"))?;
            self.pos += end + 1;
            self.line += 1;
            let toks: Vec<&'a str> = line.split_ascii_whitespace().collect();
            if !toks.is_empty() {
                self.tokens = toks;
                self.tok = 0;
                return Ok(());
            }
        }
    }

    /// The next value of type `t`, widened to f64 (exactly: an f32 is parsed as f32).
    fn value(&mut self, t: ScalarType) -> Result<f64, MeshError> {
        if self.enc == Encoding::Ascii {
            let Some(&s) = self.tokens.get(self.tok) else {
                return Err(self.err("too few values on the line"));
            };
            self.tok += 1;
            let v = match t {
                ScalarType::F32 => s.parse::<f32>().map(f64::from).ok(),
                ScalarType::F64 => s.parse::<f64>().ok(),
                // Integers; some writers put "255.0".
                _ => s
                    .parse::<i64>()
                    .map(|i| i as f64)
                    .ok()
                    .or_else(|| s.parse::<f64>().ok()),
            };
            return v.ok_or_else(|| self.err(format!("bad number '{s}'")));
        }
        let n = t.size();
        let Some(src) = self.data.get(self.pos..self.pos + n) else {
            return Err(self.err("binary body ends early"));
        };
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(src);
        self.pos += n;
        if self.enc == Encoding::BigEndian {
            b[..n].reverse();
        }
        Ok(match t {
            ScalarType::I8 => f64::from(b[0] as i8),
            ScalarType::U8 => f64::from(b[0]),
            ScalarType::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            ScalarType::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            ScalarType::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            ScalarType::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            ScalarType::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            ScalarType::F64 => f64::from_le_bytes(b),
        })
    }
}

/// The header: encoding, elements, and where the body starts (byte offset, line number).
fn parse_header(
    path: &Path,
    bytes: &[u8],
) -> Result<(Encoding, Vec<Element>, usize, usize), MeshError> {
    let err = |line: usize, what: String| MeshError::Format {
        path: path.to_path_buf(),
        what: format!("line {line}: {what}"),
    };
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut enc = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let Some(rest) = bytes.get(pos..).filter(|r| !r.is_empty()) else {
            return Err(err(line_no, "no end_header".into()));
        };
        let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
        let line = std::str::from_utf8(&rest[..end])
            .map_err(|_| err(line_no + 1, "header is not text".into()))?
            .trim();
        pos += end + 1;
        line_no += 1;
        let toks: Vec<&str> = line.split_ascii_whitespace().collect();
        if line_no == 1 {
            if toks.first() != Some(&"ply") {
                return Err(err(1, "not a PLY file (does not start with 'ply')".into()));
            }
            continue;
        }
        match toks.as_slice() {
            ["format", f, ..] => {
                enc = Some(match *f {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::LittleEndian,
                    "binary_big_endian" => Encoding::BigEndian,
                    other => return Err(err(line_no, format!("unknown format {other}"))),
                })
            }
            ["element", name, count] => {
                let count: u64 = count
                    .parse()
                    .map_err(|_| err(line_no, format!("bad element count '{count}'")))?;
                crate::limits::PLY_ELEMENT_COUNT
                    .check(count)
                    .map_err(|source| MeshError::TooLarge {
                        path: path.to_path_buf(),
                        source,
                    })?;
                elements.push(Element {
                    name: (*name).to_string(),
                    // Within the limit just checked.
                    count: count as usize,
                    props: Vec::new(),
                });
            }
            ["property", rest @ ..] => {
                let prop = match rest {
                    ["list", c, i, name] => {
                        let (Some(count), Some(item)) =
                            (ScalarType::parse(c), ScalarType::parse(i))
                        else {
                            return Err(err(line_no, format!("bad list property '{line}'")));
                        };
                        Property::List {
                            name: (*name).to_string(),
                            count,
                            item,
                        }
                    }
                    [t, name] => Property::Scalar {
                        name: (*name).to_string(),
                        ty: ScalarType::parse(t)
                            .ok_or_else(|| err(line_no, format!("bad property '{line}'")))?,
                    },
                    _ => return Err(err(line_no, format!("bad property '{line}'"))),
                };
                elements
                    .last_mut()
                    .ok_or_else(|| err(line_no, "property before any element".into()))?
                    .props
                    .push(prop);
            }
            ["end_header"] => break,
            ["element", ..] => {
                return Err(err(line_no, format!("bad header line '{line}'")));
            }
            _ => {} // comment, obj_info, empty
        }
    }
    let enc = enc.ok_or_else(|| err(line_no, "no format line".into()))?;
    Ok((enc, elements, pos, line_no))
}

/// Parses PLY bytes into a whole mesh (see [`PlyMesh`]); `path` names the source in errors.
pub fn parse_ply(path: &Path, bytes: &[u8]) -> Result<PlyMesh, MeshError> {
    let (enc, elements, pos, line) = parse_header(path, bytes)?;
    let format_err = |what: String| MeshError::Format {
        path: path.to_path_buf(),
        what,
    };
    let vertex = elements
        .iter()
        .find(|e| e.name == "vertex")
        .ok_or_else(|| format_err("no vertex element".into()))?;
    let n_vertices = vertex.count;
    let names: Vec<&str> = vertex
        .props
        .iter()
        .map(|p| match p {
            Property::Scalar { name, .. } | Property::List { name, .. } => name.as_str(),
        })
        .collect();
    let has = |want: [&str; 3]| want.iter().all(|n| names.contains(n));
    if !has(["x", "y", "z"]) {
        return Err(format_err("vertex element lacks x, y or z".into()));
    }
    let (has_normals, has_colors) = (has(["nx", "ny", "nz"]), has(["red", "green", "blue"]));
    let mut body = Body {
        path,
        enc,
        data: bytes,
        pos,
        tokens: Vec::new(),
        tok: 0,
        line,
    };
    // Reserved for no more vertices than the body can hold (x, y, z take 3 bytes at least), so
    // that a header's count costs no memory the file does not back.
    let cap = n_vertices.min(bytes.len().saturating_sub(pos) / 3);
    let mut out = PlyMesh {
        positions: Vec::with_capacity(cap),
        normals: has_normals.then(|| Vec::with_capacity(cap)),
        colors: has_colors.then(|| Vec::with_capacity(cap)),
        faces: Vec::new(),
    };
    let mut idx: Vec<f64> = Vec::new();
    for el in &elements {
        let is_vertex = el.name == "vertex";
        let is_face = el.name == "face";
        for row in 0..el.count {
            body.start_row()?;
            let mut p = [0.0f32; 3];
            let mut nrm = [0.0f32; 3];
            let mut col = [1.0f32; 3];
            for prop in &el.props {
                match prop {
                    Property::Scalar { name, ty } => {
                        let v = body.value(*ty)?;
                        if !is_vertex {
                            continue;
                        }
                        let color = || {
                            if ty.is_float() {
                                v as f32
                            } else {
                                v as f32 / 255.0
                            }
                        };
                        match name.as_str() {
                            "x" => p[0] = v as f32,
                            "y" => p[1] = v as f32,
                            "z" => p[2] = v as f32,
                            "nx" => nrm[0] = v as f32,
                            "ny" => nrm[1] = v as f32,
                            "nz" => nrm[2] = v as f32,
                            "red" => col[0] = color(),
                            "green" => col[1] = color(),
                            "blue" => col[2] = color(),
                            _ => {}
                        }
                    }
                    Property::List { name, count, item } => {
                        let len = body.value(*count)?;
                        if !(len >= 0.0 && len.fract() == 0.0) {
                            return Err(body.err(format!("bad list length {len}")));
                        }
                        // Whole and >= 0 here; a float count past u64 saturates and is refused.
                        crate::limits::PLY_LIST_LEN
                            .check(len as u64)
                            .map_err(|source| MeshError::TooLarge {
                                path: path.to_path_buf(),
                                source,
                            })?;
                        let len = len as usize;
                        idx.clear();
                        for _ in 0..len {
                            idx.push(body.value(*item)?);
                        }
                        if is_face && (name == "vertex_indices" || name == "vertex_index") {
                            let vertex_index = |v: f64| -> Result<u32, MeshError> {
                                if v < 0.0 || v >= n_vertices as f64 {
                                    return Err(format_err(format!(
                                        "face {row} refers to vertex {v}, but there are \
                                         {n_vertices} vertices"
                                    )));
                                }
                                Ok(v as u32)
                            };
                            crate::limits::PLY_TRIANGLES
                                .check_usize(out.faces.len() + len.saturating_sub(2))
                                .map_err(|source| MeshError::TooLarge {
                                    path: path.to_path_buf(),
                                    source,
                                })?;
                            for k in 1..len.saturating_sub(1) {
                                out.faces.push([
                                    vertex_index(idx[0])?,
                                    vertex_index(idx[k])?,
                                    vertex_index(idx[k + 1])?,
                                ]);
                            }
                        }
                    }
                }
            }
            if is_vertex {
                out.positions.push(p);
                if let Some(n) = out.normals.as_mut() {
                    n.push(nrm);
                }
                if let Some(c) = out.colors.as_mut() {
                    c.push(col);
                }
            }
        }
    }
    Ok(out)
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
        // Only red: no colours.
        let full = parse_ply(Path::new("a.ply"), text.as_bytes()).expect("valid");
        assert_eq!(full.colors, None);
        assert_eq!(full.faces, vec![[0, 1, 1]]);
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
    fn counts_over_the_limits_are_refused_naming_the_limit() {
        let head = "ply\nformat binary_little_endian 1.0\n";
        let xyz = "property float x\nproperty float y\nproperty float z\n";
        // A header that claims 4 billion vertices, with no body.
        let huge = format!("{head}element vertex 4294967295\n{xyz}end_header\n");
        let e = parse_ply(Path::new("h.ply"), huge.as_bytes()).expect_err("too many");
        assert!(matches!(e, MeshError::TooLarge { .. }), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("h.ply") && msg.contains("PLY_ELEMENT_COUNT"),
            "{msg}"
        );
        // Within the limit but not backed by the file: a short-body error, no huge reservation.
        let claimed = format!("{head}element vertex 16777216\n{xyz}end_header\n");
        let e = parse_ply(Path::new("c.ply"), claimed.as_bytes()).expect_err("short");
        assert!(e.to_string().contains("ends early"), "{e}");
        // One face of 70000 vertices (count type uint).
        let mut face = format!(
            "{head}element vertex 3\n{xyz}element face 1\n\
             property list uint int vertex_indices\nend_header\n"
        )
        .into_bytes();
        face.extend_from_slice(&[0; 36]);
        face.extend_from_slice(&70_000u32.to_le_bytes());
        let e = parse_ply(Path::new("f.ply"), &face).expect_err("long list");
        assert!(e.to_string().contains("PLY_LIST_LEN"), "{e}");
        // A file over the byte limit is not read (sparse: no disk used).
        let p = std::env::temp_dir().join(format!("sccn-mesh-{}-big.ply", std::process::id()));
        std::fs::File::create(&p)
            .unwrap()
            .set_len(crate::limits::PLY_FILE_BYTES.value + 1)
            .unwrap();
        let e = read_ply(&p).expect_err("file too large");
        assert!(e.to_string().contains("PLY_FILE_BYTES"), "{e}");
        std::fs::remove_file(&p).unwrap();
    }

    #[test]
    fn not_a_ply() {
        assert!(parse_ply_points(Path::new("c.ply"), b"hello").is_err());
        let e =
            parse_ply_points(Path::new("c.ply"), b"ply\nformat ascii 1.0\n").expect_err("no end");
        assert!(e.to_string().contains("c.ply"), "{e}");
    }

    #[test]
    fn normals_colours_and_fanned_polygons_ascii_and_big_endian() {
        let header = |fmt: &str| {
            format!(
                "ply\nformat {fmt} 1.0\ncomment x\nelement vertex 4\nproperty float x\nproperty float y\n\
                 property float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
                 property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n\
                 element face 1\nproperty list uchar int vertex_indices\nend_header\n"
            )
        };
        let verts = [
            ([0.0f32, 0.0, 0.0], [0.0f32, 0.0, 1.0], [255u8, 0, 0]),
            ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0, 255, 0]),
            ([1.0, 1.0, 0.0], [0.0, 0.0, 2.0], [0, 0, 255]),
            ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [51, 102, 153]),
        ];
        let mut ascii = header("ascii");
        let mut be = header("binary_big_endian").into_bytes();
        for (p, n, c) in verts {
            ascii += &format!(
                "{} {} {} {} {} {} {} {} {} 255\n",
                p[0], p[1], p[2], n[0], n[1], n[2], c[0], c[1], c[2]
            );
            for v in p.iter().chain(&n) {
                be.extend_from_slice(&v.to_be_bytes());
            }
            be.extend_from_slice(&[c[0], c[1], c[2], 255]);
        }
        ascii += "4 0 1 2 3\n";
        be.push(4);
        for i in [0i32, 1, 2, 3] {
            be.extend_from_slice(&i.to_be_bytes());
        }
        let a = parse_ply(Path::new("q.ply"), ascii.as_bytes()).expect("ascii");
        let b = parse_ply(Path::new("q.ply"), &be).expect("big endian");
        assert_eq!(a, b);
        assert_eq!(a.faces, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(a.normals.as_ref().map(|n| n[2]), Some([0.0, 0.0, 2.0]));
        assert_eq!(
            a.colors.as_ref().map(|c| c[3]),
            Some([51.0 / 255.0, 102.0 / 255.0, 153.0 / 255.0])
        );
    }

    #[test]
    fn bad_face_index_and_bad_number_name_the_file() {
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                    property float z\nelement face 1\nproperty list uchar int vertex_indices\n\
                    end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n";
        let e = parse_ply(Path::new("f.ply"), text.as_bytes()).expect_err("index 3");
        let msg = e.to_string();
        assert!(msg.contains("f.ply") && msg.contains("vertex 3"), "{msg}");
        let text = text.replace("1 0 0\n", "1 zero 0\n");
        let e = parse_ply(Path::new("g.ply"), text.as_bytes()).expect_err("bad number");
        let msg = e.to_string();
        assert!(msg.contains("g.ply") && msg.contains("line 11"), "{msg}");
    }
}

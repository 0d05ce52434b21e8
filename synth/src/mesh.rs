//! Triangle meshes: PLY (ASCII and binary, vertex colours, the BOP object models; read with
//! `sccn_readers::mesh`, the workspace's one PLY reader) and OBJ + MTL (UV textures, the extra
//! distractor objects).
//!
//! Every mesh is checked on load: finite vertices, at least one face, face indices in range,
//! textures present. Non-manifold meshes are accepted (the renderer does not need manifoldness).
//!
//! Length: the module is about 690 lines; the rest of the file is its unit tests, kept
//! beside the private items they check.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a mesh could not be loaded. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The mesh (or material) file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a mesh this loader understands (bad number, bad face, unknown extension).
    #[error("{path}: parse error at line {line}: {message}")]
    Parse {
        /// The mesh (or material) file.
        path: PathBuf,
        /// 1-based line (OBJ, MTL), 0 where no line applies.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A PLY file could not be read or parsed (`sccn_readers::mesh`, the workspace's PLY reader).
    #[error(transparent)]
    Ply(#[from] sccn_readers::mesh::MeshError),
    /// A vertex coordinate (or normal, or scale) is NaN or infinite.
    #[error("{path}: vertex {index} is not finite (NaN or infinity)")]
    NonFiniteVertex {
        /// The mesh file.
        path: PathBuf,
        /// 0-based vertex index.
        index: usize,
    },
    /// The mesh has no (non-degenerate-index) triangle.
    #[error("{path}: mesh has zero faces")]
    NoFaces {
        /// The mesh file.
        path: PathBuf,
    },
    /// A face refers to a vertex that does not exist.
    #[error("{path}: face {face} refers to vertex {index}, but there are {count} vertices")]
    IndexOutOfRange {
        /// The mesh file.
        path: PathBuf,
        /// 0-based face index.
        face: usize,
        /// The bad vertex index.
        index: i64,
        /// Number of vertices.
        count: usize,
    },
    /// The file is over a limit of `sccn_readers::limits` (`OBJ_FILE_BYTES`, `MTL_FILE_BYTES`).
    #[error("{path}: {source}")]
    TooLarge {
        /// The mesh (or material) file.
        path: PathBuf,
        /// The limit.
        source: sccn_readers::limits::LimitError,
    },
    /// A material names a texture image that is missing or unreadable (or over the image limits
    /// of `sccn_readers::limits`).
    #[error("{path}: texture {texture} is missing or unreadable: {message}")]
    MissingTexture {
        /// The mesh file.
        path: PathBuf,
        /// The texture path the material names.
        texture: PathBuf,
        /// Why it could not be used.
        message: String,
    },
}

/// An RGB texture (8 bit, row-major, interleaved), sampled with wrap-around.
#[derive(Clone, Debug)]
pub struct Texture {
    /// Width in px (> 0).
    pub width: usize,
    /// Height in px (> 0).
    pub height: usize,
    /// `3 * width * height` bytes.
    pub data: Vec<u8>,
}

impl Texture {
    /// Bilinear sample at OBJ texture coordinates (u right, v up; repeats outside [0, 1]),
    /// RGB in [0, 1].
    pub fn sample(&self, u: f32, v: f32) -> [f32; 3] {
        let w = self.width as f32;
        let h = self.height as f32;
        let fu = u - floor_f32(u);
        let fv = v - floor_f32(v);
        let x = fu * w - 0.5;
        let y = (1.0 - fv) * h - 0.5;
        let x0f = floor_f32(x);
        let y0f = floor_f32(y);
        let ax = x - x0f;
        let ay = y - y0f;
        // Euclidean remainder; for a power-of-two side (the table layout's textures) it is the
        // low bits, the same value without two divisions.
        let wrap = |i: f32, n: usize| -> usize {
            let n_i = n as i64;
            if n.is_power_of_two() {
                ((i as i64) & (n_i - 1)) as usize
            } else {
                (((i as i64) % n_i + n_i) % n_i) as usize
            }
        };
        let x0 = wrap(x0f, self.width);
        let x1 = wrap(x0f + 1.0, self.width);
        let y0 = wrap(y0f, self.height);
        let y1 = wrap(y0f + 1.0, self.height);
        let px =
            |xx: usize, yy: usize, c: usize| f32::from(self.data[3 * (yy * self.width + xx) + c]);
        let mut out = [0.0; 3];
        for (c, o) in out.iter_mut().enumerate() {
            let top = px(x0, y0, c) * (1.0 - ax) + px(x1, y0, c) * ax;
            let bot = px(x0, y1, c) * (1.0 - ax) + px(x1, y1, c) * ax;
            *o = (top * (1.0 - ay) + bot * ay) * (1.0 / 255.0);
        }
        out
    }
}

#[inline]
fn floor_f32(x: f32) -> f32 {
    // Exact floor for |x| < 2^23 (texture coordinates): truncation after an integer offset.
    const OFF: f32 = 4_194_304.0;
    if x.abs() < OFF {
        ((x + OFF) as i64 - OFF as i64) as f32
    } else {
        x
    }
}

/// A triangle mesh in its model frame (mm).
#[derive(Clone, Debug)]
pub struct Mesh {
    /// Where it was loaded from (for messages).
    pub path: PathBuf,
    /// Vertex positions, model frame, mm.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals, model frame (computed from the faces where the file has none).
    pub normals: Vec<[f32; 3]>,
    /// Vertex colours in [0, 1] (white where a texture gives the colour).
    pub colors: Vec<[f32; 3]>,
    /// Texture coordinates per vertex (empty without a texture).
    pub uvs: Vec<[f32; 2]>,
    /// Triangles (vertex indices, counter-clockwise seen from outside where the file says so).
    pub faces: Vec<[u32; 3]>,
    /// The diffuse texture, if any.
    pub texture: Option<Texture>,
    /// Whether back faces may be skipped: true for closed, consistently wound meshes (PLY
    /// object models); false renders both sides (OBJ distractors may be open).
    pub cull_back_faces: bool,
}

impl Mesh {
    /// Largest distance of a vertex from the model origin, mm (bounding-sphere radius).
    pub fn radius(&self) -> f32 {
        let mut r2 = 0.0f32;
        for p in &self.positions {
            r2 = r2.max(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
        }
        r2.sqrt()
    }

    /// Axis-aligned bounding box (min, max), mm.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &self.positions {
            for i in 0..3 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        (lo, hi)
    }

    /// Loads a PLY or OBJ mesh, chosen by the file extension (`.ply`, `.obj`). `scale` multiplies
    /// the positions (e.g. 1000 for a mesh in metres); a non-positive or non-finite scale or
    /// (x, y, z) scale component is an error.
    pub fn load(path: &Path, scale: [f32; 3]) -> Result<Self, MeshError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        let mut mesh = match ext.as_str() {
            "ply" => load_ply(path)?,
            "obj" => load_obj(path)?,
            _ => {
                return Err(MeshError::Parse {
                    path: path.to_path_buf(),
                    line: 0,
                    message: format!("unknown mesh extension '{ext}' (want .ply or .obj)"),
                });
            }
        };
        if scale.iter().any(|s| !s.is_finite() || *s <= 0.0) {
            return Err(MeshError::NonFiniteVertex {
                path: path.to_path_buf(),
                index: 0,
            });
        }
        if scale != [1.0; 3] {
            for p in &mut mesh.positions {
                for i in 0..3 {
                    p[i] *= scale[i];
                }
            }
            // Anisotropic scaling changes normal directions: recompute them.
            if scale[0] != scale[1] || scale[1] != scale[2] {
                mesh.normals = vertex_normals(&mesh.positions, &mesh.faces);
            }
        }
        Ok(mesh)
    }

    /// The mesh as an ASCII PLY with positions (mm), normals, vertex colours (0-255) and
    /// triangles: the layout of the LM-O models, which [`Mesh::load`] reads back (texture and UVs
    /// are not written). For test inputs and for users who build meshes in code.
    pub fn to_ascii_ply(&self) -> String {
        let mut ply = format!(
            "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
            self.positions.len(),
            self.faces.len()
        );
        let byte = |c: f32| (c * 255.0).round().clamp(0.0, 255.0) as u8;
        for (k, p) in self.positions.iter().enumerate() {
            let n = self.normals.get(k).copied().unwrap_or([0.0; 3]);
            let c = self.colors.get(k).copied().unwrap_or([1.0; 3]);
            ply += &format!(
                "{} {} {} {} {} {} {} {} {} 255\n",
                p[0],
                p[1],
                p[2],
                n[0],
                n[1],
                n[2],
                byte(c[0]),
                byte(c[1]),
                byte(c[2])
            );
        }
        for f in &self.faces {
            ply += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
        }
        ply
    }

    /// An axis-aligned cube of side `side_mm` centred on the origin, 12 outward
    /// counter-clockwise triangles, one colour (for tests and benchmarks).
    pub fn cube(side_mm: f32, color: [f32; 3]) -> Self {
        let h = 0.5 * side_mm;
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        let mut faces = Vec::new();
        // For each axis and sign: four corners counter-clockwise seen from outside.
        for axis in 0..3 {
            for sign in [-1.0f32, 1.0] {
                let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
                let base = positions.len() as u32;
                let quad = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
                for (qa, qb) in quad {
                    let mut p = [0.0f32; 3];
                    p[axis] = sign * h;
                    p[a] = qa * h;
                    // Mirror one in-plane axis on the negative side to keep the winding outward.
                    p[b] = qb * h * sign;
                    positions.push(p);
                    let mut n = [0.0f32; 3];
                    n[axis] = sign;
                    normals.push(n);
                }
                faces.push([base, base + 1, base + 2]);
                faces.push([base, base + 2, base + 3]);
            }
        }
        let n = positions.len();
        Self {
            path: PathBuf::from("<cube>"),
            positions,
            normals,
            colors: vec![color; n],
            uvs: Vec::new(),
            faces,
            texture: None,
            cull_back_faces: true,
        }
    }

    /// Builds a mesh from parts, checking what `load` checks (finite vertices, faces, indices).
    /// Missing normals (empty) are computed; missing colours (empty) become white.
    pub fn from_parts(
        path: &Path,
        positions: Vec<[f32; 3]>,
        normals: Vec<[f32; 3]>,
        colors: Vec<[f32; 3]>,
        faces: Vec<[u32; 3]>,
        cull_back_faces: bool,
    ) -> Result<Self, MeshError> {
        let n = positions.len();
        validate(path, &positions, &faces)?;
        let normals =
            if normals.len() == n && normals.iter().all(|v| v.iter().all(|c| c.is_finite())) {
                normals.into_iter().map(normalize3).collect()
            } else {
                vertex_normals(&positions, &faces)
            };
        let colors = if colors.len() == n {
            colors
        } else {
            vec![[1.0; 3]; n]
        };
        Ok(Self {
            path: path.to_path_buf(),
            positions,
            normals,
            colors,
            uvs: Vec::new(),
            faces,
            texture: None,
            cull_back_faces,
        })
    }
}

fn validate(path: &Path, positions: &[[f32; 3]], faces: &[[u32; 3]]) -> Result<(), MeshError> {
    if let Some(index) = positions
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err(MeshError::NonFiniteVertex {
            path: path.to_path_buf(),
            index,
        });
    }
    if faces.is_empty() {
        return Err(MeshError::NoFaces {
            path: path.to_path_buf(),
        });
    }
    for (fi, f) in faces.iter().enumerate() {
        for &i in f {
            if i as usize >= positions.len() {
                return Err(MeshError::IndexOutOfRange {
                    path: path.to_path_buf(),
                    face: fi,
                    index: i64::from(i),
                    count: positions.len(),
                });
            }
        }
    }
    Ok(())
}

fn normalize3(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n > 0.0 {
        [v[0] / n, v[1] / n, v[2] / n]
    } else {
        [0.0, 0.0, 1.0]
    }
}

fn face_normal(p: &[[f32; 3]], f: [u32; 3]) -> [f32; 3] {
    let a = p[f[0] as usize];
    let b = p[f[1] as usize];
    let c = p[f[2] as usize];
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

/// Area-weighted vertex normals from counter-clockwise faces.
pub fn vertex_normals(positions: &[[f32; 3]], faces: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut acc = vec![[0.0f32; 3]; positions.len()];
    for &f in faces {
        let n = face_normal(positions, f);
        for &i in &f {
            let a = &mut acc[i as usize];
            a[0] += n[0];
            a[1] += n[1];
            a[2] += n[2];
        }
    }
    acc.into_iter().map(normalize3).collect()
}

/// Flips the winding of every face when most faces disagree with the file's vertex normals, so
/// that back-face culling keeps the outside of the object.
fn orient_faces_to_normals(positions: &[[f32; 3]], normals: &[[f32; 3]], faces: &mut [[u32; 3]]) {
    let mut agree = 0usize;
    let mut disagree = 0usize;
    for &f in faces.iter() {
        let n = face_normal(positions, f);
        let mut vn = [0.0f32; 3];
        for &i in &f {
            let m = normals[i as usize];
            vn[0] += m[0];
            vn[1] += m[1];
            vn[2] += m[2];
        }
        let d = n[0] * vn[0] + n[1] * vn[1] + n[2] * vn[2];
        if d > 0.0 {
            agree += 1;
        } else if d < 0.0 {
            disagree += 1;
        }
    }
    if disagree > agree {
        for f in faces.iter_mut() {
            f.swap(1, 2);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// PLY (the workspace's one PLY reader, `sccn_readers::mesh`)

fn load_ply(path: &Path) -> Result<Mesh, MeshError> {
    let ply = sccn_readers::mesh::read_ply(path)?;
    let (positions, mut faces) = (ply.positions, ply.faces);
    validate(path, &positions, &faces)?;
    if let Some(normals) = &ply.normals {
        if let Some(index) = normals
            .iter()
            .position(|n| !n.iter().all(|c| c.is_finite()))
        {
            return Err(MeshError::NonFiniteVertex {
                path: path.to_path_buf(),
                index,
            });
        }
        orient_faces_to_normals(&positions, normals, &mut faces);
    }
    let has_colors = ply.colors.is_some();
    let mut mesh = Mesh::from_parts(
        path,
        positions,
        ply.normals.unwrap_or_default(),
        ply.colors.unwrap_or_default(),
        faces,
        true,
    )?;
    if !has_colors {
        mesh.colors.iter_mut().for_each(|c| *c = [0.7; 3]);
    }
    Ok(mesh)
}

// ---------------------------------------------------------------------------------------------
// OBJ + MTL

#[derive(Clone, Debug, Default)]
struct Material {
    kd: Option<[f32; 3]>,
    map_kd: Option<PathBuf>,
}

/// Reads a text file of at most `limit` bytes.
fn read_text(path: &Path, limit: sccn_readers::limits::Limit) -> Result<String, MeshError> {
    sccn_readers::limits::read_text(path, limit).map_err(|e| match e {
        sccn_readers::limits::ReadError::Io(source) => MeshError::Io {
            path: path.to_path_buf(),
            source,
        },
        sccn_readers::limits::ReadError::TooLarge(source) => MeshError::TooLarge {
            path: path.to_path_buf(),
            source,
        },
    })
}

fn parse_mtl(obj_path: &Path, mtl_path: &Path) -> Result<BTreeMap<String, Material>, MeshError> {
    let text = read_text(mtl_path, sccn_readers::limits::MTL_FILE_BYTES)?;
    let dir = mtl_path.parent().unwrap_or(Path::new("."));
    let mut out = BTreeMap::new();
    let mut current: Option<String> = None;
    for (ln, line) in text.lines().enumerate() {
        let toks: Vec<&str> = line.split_ascii_whitespace().collect();
        match toks.first().copied() {
            Some("newmtl") => {
                let name = toks.get(1).copied().unwrap_or("").to_string();
                out.insert(name.clone(), Material::default());
                current = Some(name);
            }
            Some("Kd") => {
                if let Some(m) = current.as_ref().and_then(|c| out.get_mut(c)) {
                    let mut kd = [0.0f32; 3];
                    for (i, k) in kd.iter_mut().enumerate() {
                        *k = toks
                            .get(i + 1)
                            .and_then(|s| s.parse().ok())
                            .ok_or_else(|| MeshError::Parse {
                                path: mtl_path.to_path_buf(),
                                line: ln + 1,
                                message: "bad Kd".into(),
                            })?;
                    }
                    m.kd = Some(kd);
                }
            }
            Some("map_Kd") => {
                if let (Some(m), Some(file)) =
                    (current.as_ref().and_then(|c| out.get_mut(c)), toks.last())
                {
                    m.map_kd = Some(dir.join(file));
                }
            }
            _ => {}
        }
    }
    let _ = obj_path;
    Ok(out)
}

/// A texture through the app's image loader (its size limits, its RGB8 conversion).
fn load_texture(obj_path: &Path, tex: &Path) -> Result<Texture, MeshError> {
    let rgb = sccn_readers::imageio::load_rgb(tex).map_err(|e| MeshError::MissingTexture {
        path: obj_path.to_path_buf(),
        texture: tex.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(Texture {
        width: rgb.width,
        height: rgb.height,
        data: rgb.data,
    })
}

fn load_obj(path: &Path) -> Result<Mesh, MeshError> {
    let text = read_text(path, sccn_readers::limits::OBJ_FILE_BYTES)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let perr = |line: usize, message: String| MeshError::Parse {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut v: Vec<[f32; 3]> = Vec::new();
    let mut vt: Vec<[f32; 2]> = Vec::new();
    let mut vn: Vec<[f32; 3]> = Vec::new();
    let mut materials: BTreeMap<String, Material> = BTreeMap::new();
    let mut current_kd = [0.8f32; 3];
    let mut texture: Option<Texture> = None;
    // Unique (v, vt, vn, material colour index) corners -> output vertex.
    let mut corner_map: BTreeMap<(usize, usize, usize, usize), u32> = BTreeMap::new();
    let mut kd_list: Vec<[f32; 3]> = vec![current_kd];
    let mut kd_index = 0usize;
    let mut out_pos = Vec::new();
    let mut out_nrm = Vec::new();
    let mut out_uv = Vec::new();
    let mut out_col = Vec::new();
    let mut has_vn = true;
    let mut faces: Vec<[u32; 3]> = Vec::new();
    let parse_f = |s: Option<&&str>, ln: usize| -> Result<f32, MeshError> {
        s.and_then(|x| x.parse::<f32>().ok())
            .ok_or_else(|| perr(ln, "bad number".into()))
    };
    for (i, line) in text.lines().enumerate() {
        let ln = i + 1;
        let toks: Vec<&str> = line.split_ascii_whitespace().collect();
        match toks.first().copied() {
            Some("v") => v.push([
                parse_f(toks.get(1), ln)?,
                parse_f(toks.get(2), ln)?,
                parse_f(toks.get(3), ln)?,
            ]),
            Some("vt") => vt.push([parse_f(toks.get(1), ln)?, parse_f(toks.get(2), ln)?]),
            Some("vn") => vn.push([
                parse_f(toks.get(1), ln)?,
                parse_f(toks.get(2), ln)?,
                parse_f(toks.get(3), ln)?,
            ]),
            Some("mtllib") => {
                if let Some(f) = toks.get(1) {
                    let m = parse_mtl(path, &dir.join(f))?;
                    materials.extend(m);
                }
            }
            Some("usemtl") => {
                let name = toks.get(1).copied().unwrap_or("");
                if let Some(m) = materials.get(name) {
                    current_kd = m.kd.unwrap_or([0.8; 3]);
                    if let Some(tex) = &m.map_kd {
                        if texture.is_none() {
                            texture = Some(load_texture(path, tex)?);
                        }
                        // The texture carries the colour.
                        current_kd = [1.0; 3];
                    }
                    kd_list.push(current_kd);
                    kd_index = kd_list.len() - 1;
                }
            }
            Some("f") => {
                let mut corners = Vec::with_capacity(toks.len() - 1);
                for c in &toks[1..] {
                    let mut parts = c.split('/');
                    let resolve = |s: Option<&str>, n: usize| -> Result<Option<usize>, MeshError> {
                        match s {
                            None | Some("") => Ok(None),
                            Some(s) => {
                                let k: i64 = s
                                    .parse()
                                    .map_err(|_| perr(ln, format!("bad face index '{s}'")))?;
                                let idx = if k < 0 { n as i64 + k } else { k - 1 };
                                if idx < 0 || idx as usize >= n {
                                    return Err(MeshError::IndexOutOfRange {
                                        path: path.to_path_buf(),
                                        face: faces.len(),
                                        index: k,
                                        count: n,
                                    });
                                }
                                Ok(Some(idx as usize))
                            }
                        }
                    };
                    let iv = resolve(parts.next(), v.len())?
                        .ok_or_else(|| perr(ln, "face corner without vertex".into()))?;
                    let it = resolve(parts.next(), vt.len())?;
                    let inn = resolve(parts.next(), vn.len())?;
                    if inn.is_none() {
                        has_vn = false;
                    }
                    let key = (
                        iv,
                        it.map_or(usize::MAX, |x| x),
                        inn.map_or(usize::MAX, |x| x),
                        kd_index,
                    );
                    let next = out_pos.len() as u32;
                    let id = *corner_map.entry(key).or_insert_with(|| {
                        out_pos.push(v[iv]);
                        out_nrm.push(inn.map_or([0.0; 3], |k| vn[k]));
                        out_uv.push(it.map_or([0.0; 2], |k| vt[k]));
                        out_col.push(kd_list[kd_index]);
                        next
                    });
                    corners.push(id);
                }
                for k in 1..corners.len().saturating_sub(1) {
                    faces.push([corners[0], corners[k], corners[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if let Some(index) = v.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(MeshError::NonFiniteVertex {
            path: path.to_path_buf(),
            index,
        });
    }
    let mut mesh = Mesh::from_parts(
        path,
        out_pos,
        if has_vn { out_nrm } else { Vec::new() },
        out_col,
        faces,
        false,
    )?;
    if texture.is_some() {
        mesh.uvs = out_uv;
    }
    mesh.texture = texture;
    Ok(mesh)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use std::fs;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sccn-synth-mesh-{}", std::process::id()));
        let _ = fs::create_dir_all(&d);
        d.join(name)
    }

    const CUBE_PLY_HEADER: &str = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";

    #[test]
    fn ascii_ply_of_a_mesh_loads_back() {
        let cube = Mesh::cube(60.0, [0.6, 0.4, 0.2]);
        let p = tmp("cube_out.ply");
        fs::write(&p, cube.to_ascii_ply()).unwrap();
        let m = Mesh::load(&p, [1.0; 3]).unwrap();
        assert_eq!(m.positions, cube.positions);
        assert_eq!(m.faces, cube.faces);
        assert_eq!(m.normals, cube.normals);
        assert_eq!(m.colors[0], [153.0 / 255.0, 102.0 / 255.0, 51.0 / 255.0]);
    }

    #[test]
    fn ascii_ply_triangle_loads_with_colours() {
        let p = tmp("tri.ply");
        fs::write(
            &p,
            format!("{CUBE_PLY_HEADER}0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n3 0 1 2\n"),
        )
        .unwrap();
        let m = Mesh::load(&p, [2.0; 3]);
        let m = match m {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(m.faces, vec![[0, 1, 2]]);
        assert_eq!(m.positions[1], [2.0, 0.0, 0.0]);
        assert_eq!(m.colors[0], [1.0, 0.0, 0.0]);
        assert!((m.normals[0][2] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn binary_ply_matches_ascii() {
        let p = tmp("tri_bin.ply");
        let mut bytes = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
        for v in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5]] {
            for c in v {
                bytes.extend_from_slice(&c.to_le_bytes());
            }
        }
        bytes.push(3);
        for i in [0i32, 1, 2] {
            bytes.extend_from_slice(&i.to_le_bytes());
        }
        fs::write(&p, bytes).unwrap();
        let m = Mesh::load(&p, [1.0; 3]).map_err(|e| e.to_string());
        let m = m.unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.positions[2], [0.0, 1.0, 0.5]);
        assert_eq!(m.faces.len(), 1);
    }

    #[test]
    fn nan_vertex_zero_faces_missing_texture_are_errors_naming_the_file() {
        let p = tmp("nan.ply");
        fs::write(
            &p,
            format!("{CUBE_PLY_HEADER}0 0 0 1 1 1\nnan 0 0 1 1 1\n0 1 0 1 1 1\n3 0 1 2\n"),
        )
        .unwrap();
        let e = Mesh::load(&p, [1.0; 3]).err();
        assert!(
            matches!(e, Some(MeshError::NonFiniteVertex { index: 1, .. })),
            "{e:?}"
        );
        assert!(
            e.map(|e| e.to_string())
                .unwrap_or_default()
                .contains("nan.ply")
        );

        let p = tmp("nofaces.obj");
        fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap();
        let e = Mesh::load(&p, [1.0; 3]).err();
        assert!(matches!(e, Some(MeshError::NoFaces { .. })), "{e:?}");
        assert!(
            e.map(|e| e.to_string())
                .unwrap_or_default()
                .contains("nofaces.obj")
        );

        let p = tmp("notex.obj");
        let mtl = tmp("notex.mtl");
        fs::write(&mtl, "newmtl m\nKd 1 1 1\nmap_Kd does_not_exist.png\n").unwrap();
        fs::write(
            &p,
            "mtllib notex.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nusemtl m\nf 1/1 2/1 3/1\n",
        )
        .unwrap();
        let e = Mesh::load(&p, [1.0; 3]).err();
        assert!(matches!(e, Some(MeshError::MissingTexture { .. })), "{e:?}");
        let msg = e.map(|e| e.to_string()).unwrap();
        assert!(
            msg.contains("notex.obj") && msg.contains("does_not_exist.png"),
            "{msg}"
        );

        let p = tmp("badidx.obj");
        fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n").unwrap();
        let e = Mesh::load(&p, [1.0; 3]).err();
        assert!(
            matches!(e, Some(MeshError::IndexOutOfRange { .. })),
            "{e:?}"
        );
    }

    #[test]
    fn obj_mtl_and_texture_over_the_limits_are_refused_naming_the_limit() {
        // Sparse files: no disk is used for the claimed sizes.
        let big = |name: &str, limit: sccn_readers::limits::Limit| {
            let p = tmp(name);
            fs::File::create(&p)
                .unwrap()
                .set_len(limit.value + 1)
                .unwrap();
            p
        };
        let obj = big("huge.obj", sccn_readers::limits::OBJ_FILE_BYTES);
        let e = Mesh::load(&obj, [1.0; 3]).err().unwrap();
        assert!(matches!(e, MeshError::TooLarge { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(
            msg.contains("huge.obj") && msg.contains("OBJ_FILE_BYTES"),
            "{msg}"
        );
        fs::remove_file(&obj).unwrap();
        let mtl = big("huge.mtl", sccn_readers::limits::MTL_FILE_BYTES);
        let p = tmp("hugemtl.obj");
        fs::write(&p, "mtllib huge.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        let e = Mesh::load(&p, [1.0; 3]).err().unwrap();
        assert!(e.to_string().contains("MTL_FILE_BYTES"), "{e}");
        fs::remove_file(&mtl).unwrap();
        // A texture whose header claims 8192 x 8192 px (and holds no pixel).
        fs::write(tmp("hugetex.ppm"), b"P6\n8192 8192\n255\n").unwrap();
        fs::write(tmp("hugetex.mtl"), "newmtl m\nmap_Kd hugetex.ppm\n").unwrap();
        let p = tmp("hugetex.obj");
        fs::write(
            &p,
            "mtllib hugetex.mtl\nusemtl m\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\n",
        )
        .unwrap();
        let e = Mesh::load(&p, [1.0; 3]).err().unwrap();
        assert!(matches!(e, MeshError::MissingTexture { .. }), "{e:?}");
        assert!(e.to_string().contains("IMAGE_PIXELS"), "{e}");
    }

    #[test]
    fn obj_quads_are_fanned_and_uvs_kept() {
        let p = tmp("quad.obj");
        let png = tmp("quad.png");
        let img = image::RgbImage::from_pixel(2, 2, image::Rgb([10, 20, 30]));
        img.save(&png).unwrap();
        fs::write(tmp("quad.mtl"), "newmtl m\nmap_Kd quad.png\n").unwrap();
        fs::write(
            &p,
            "mtllib quad.mtl\nusemtl m\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3 4/4\n",
        )
        .unwrap();
        let m = Mesh::load(&p, [1000.0; 3]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.faces.len(), 2);
        assert_eq!(m.uvs.len(), 4);
        assert_eq!(m.positions[2], [1000.0, 1000.0, 0.0]);
        let t = m.texture.as_ref().map(|t| t.sample(0.3, 0.7));
        let t = t.unwrap_or([0.0; 3]);
        assert!((t[0] - 10.0 / 255.0).abs() < 1e-5);
    }
}

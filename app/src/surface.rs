//! The model-surface lookup of the pose stage ([`sccn_core::posestage::SurfaceTable`]), built
//! from a mesh's vertices and normals: for each cell of a `side^3` grid over the model's box,
//! the vertex nearest to the cell centre and its unit normal.

use std::path::PathBuf;

use sccn_core::estimator::MAX_OBJECTS;
use sccn_core::posestage::{PoseStageError, SurfaceTable};

use crate::mesh::{MeshError, PlyMesh};
use crate::package::ModelPackage;

/// Why a package's surface tables could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SurfaceError {
    /// The object's mesh could not be read.
    #[error("object {obj_id}: surface table: {source}")]
    Mesh {
        /// BOP object id.
        obj_id: u32,
        /// The mesh's path.
        path: PathBuf,
        /// What went wrong.
        source: MeshError,
    },
    /// The mesh gives no table (no vertices or normals, or a grid size out of range).
    #[error("object {obj_id}: surface table from {path}: {what}")]
    Grid {
        /// BOP object id.
        obj_id: u32,
        /// The mesh's path.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
}

/// The mesh of object `obj_id` in a package: `DIR/models/obj_XXXXXX.ply` (BOP's names).
pub fn package_mesh_path(package: &ModelPackage, obj_id: u32) -> PathBuf {
    package
        .dir
        .join("models")
        .join(format!("obj_{obj_id:06}.ply"))
}

/// The surface grids of a package's objects, in its object order, when its `pose_stage`
/// block sets `surface_grid` (none otherwise): built from the package's meshes.
pub fn package_surfaces(package: &ModelPackage) -> Result<Vec<SurfaceGrid>, SurfaceError> {
    let side = package.pose_stage.surface_grid;
    if side == 0 {
        return Ok(Vec::new());
    }
    let build = |o: &crate::package::PackageObject| {
        let path = package_mesh_path(package, o.obj_id);
        let mesh = crate::mesh::read_ply(&path).map_err(|source| SurfaceError::Mesh {
            obj_id: o.obj_id,
            path: path.clone(),
            source,
        })?;
        SurfaceGrid::from_mesh(&mesh, side).map_err(|what| SurfaceError::Grid {
            obj_id: o.obj_id,
            path,
            what,
        })
    };
    // One thread per object (the grids are independent; the same grids as one thread).
    std::thread::scope(|scope| {
        let jobs: Vec<_> = package
            .objects
            .iter()
            .map(|o| (o, scope.spawn(move || build(o))))
            .collect();
        jobs.into_iter()
            .map(|(o, job)| {
                job.join().unwrap_or_else(|_| {
                    Err(SurfaceError::Grid {
                        obj_id: o.obj_id,
                        path: package_mesh_path(package, o.obj_id),
                        what: "the table build panicked".into(),
                    })
                })
            })
            .collect()
    })
}

/// The core's views of `grids` (object order), as the estimator's workspace takes them
/// (`&tables[..grids.len()]`); a grid beyond [`MAX_OBJECTS`] or one whose view fails is `None`
/// (the estimator then reports the object's missing table).
pub fn surface_tables(grids: &[SurfaceGrid]) -> [Option<SurfaceTable<'_>>; MAX_OBJECTS] {
    let mut out = [None; MAX_OBJECTS];
    for (slot, g) in out.iter_mut().zip(grids) {
        *slot = g.table().ok();
    }
    out
}

/// The owned data of a [`SurfaceTable`].
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceGrid {
    /// Box minimum, model frame, mm.
    pub box_min: [f32; 3],
    /// Box size, mm.
    pub box_size: [f32; 3],
    /// Cells per axis.
    pub side: usize,
    /// Nearest vertex per cell, index `(z * side + y) * side + x`.
    pub points: Vec<[f32; 3]>,
    /// Its unit normal (zero where the mesh gives none that can be normalised).
    pub normals: Vec<[f32; 3]>,
}

impl SurfaceGrid {
    /// The grid of `mesh` (finite positions needed) with `side` cells per axis (1..=128) over
    /// the vertices' bounding box. Vertex normals are the file's, or where it has none (the
    /// BOP LM-O meshes) the area-weighted normals of the faces around each vertex.
    pub fn from_mesh(mesh: &PlyMesh, side: usize) -> Result<Self, String> {
        if !(1..=128).contains(&side) {
            return Err(format!("surface grid side {side} is outside 1..=128"));
        }
        let computed;
        let normals = match mesh.normals.as_ref() {
            Some(n) => n,
            None => {
                computed = face_normals(mesh)?;
                &computed
            }
        };
        let pos = &mesh.positions;
        if pos.is_empty() || normals.len() != pos.len() {
            return Err("the mesh has no vertices, or not one normal per vertex".into());
        }
        if pos.iter().flatten().any(|v| !v.is_finite()) {
            return Err("the mesh has a non-finite vertex".into());
        }
        let mut lo = pos[0];
        let mut hi = pos[0];
        for p in pos {
            for i in 0..3 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        let size = [0, 1, 2].map(|i| (hi[i] - lo[i]).max(1e-3));
        let unit: Vec<[f32; 3]> = normals
            .iter()
            .map(|n| {
                let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                if l.is_finite() && l > 1e-12 {
                    n.map(|v| v / l)
                } else {
                    [0.0; 3]
                }
            })
            .collect();
        // Vertices bucketed on a coarse grid, searched in growing shells around each cell.
        let bside = 16usize;
        let bcell = size.map(|s| f64::from(s) / bside as f64);
        let bucket_of = |p: [f64; 3]| -> [usize; 3] {
            [0, 1, 2].map(|i| {
                let u = (p[i] - f64::from(lo[i])) / bcell[i];
                (u.max(0.0) as usize).min(bside - 1)
            })
        };
        let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); bside * bside * bside];
        for (k, p) in pos.iter().enumerate() {
            let b = bucket_of(p.map(f64::from));
            buckets[(b[2] * bside + b[1]) * bside + b[0]].push(k as u32);
        }
        let min_cell = bcell.iter().copied().fold(f64::INFINITY, f64::min);
        let cell = size.map(|s| f64::from(s) / side as f64);
        let mut points = Vec::with_capacity(side * side * side);
        let mut out_normals = Vec::with_capacity(side * side * side);
        for z in 0..side {
            for y in 0..side {
                for x in 0..side {
                    let c = [x, y, z];
                    let q = [0, 1, 2].map(|i| f64::from(lo[i]) + (c[i] as f64 + 0.5) * cell[i]);
                    let b = bucket_of(q);
                    let mut best = (f64::INFINITY, 0usize);
                    for shell in 0..bside as isize {
                        // Every vertex outside shell `s` is at least `s * min_cell` away.
                        if best.0.is_finite() && (shell as f64 - 1.0) * min_cell > best.0.sqrt() {
                            break;
                        }
                        for_shell(b, shell, bside, |k| {
                            for &v in &buckets[k] {
                                let p = pos[v as usize];
                                let d: f64 = (0..3).map(|i| (f64::from(p[i]) - q[i]).powi(2)).sum();
                                if d < best.0 || (d == best.0 && (v as usize) < best.1) {
                                    best = (d, v as usize);
                                }
                            }
                        });
                    }
                    points.push(pos[best.1]);
                    out_normals.push(unit[best.1]);
                }
            }
        }
        Ok(Self {
            box_min: lo,
            box_size: size,
            side,
            points,
            normals: out_normals,
        })
    }

    /// The core's view of the grid.
    pub fn table(&self) -> Result<SurfaceTable<'_>, PoseStageError> {
        SurfaceTable::new(
            self.box_min,
            self.box_size,
            self.side,
            &self.points,
            &self.normals,
        )
    }
}

/// Calls `f(bucket index)` for every bucket at Chebyshev distance exactly `shell` from `b`.
fn for_shell(b: [usize; 3], shell: isize, side: usize, mut f: impl FnMut(usize)) {
    let s = side as isize;
    let (bx, by, bz) = (b[0] as isize, b[1] as isize, b[2] as isize);
    for dz in -shell..=shell {
        for dy in -shell..=shell {
            for dx in -shell..=shell {
                if dx.abs().max(dy.abs()).max(dz.abs()) != shell {
                    continue;
                }
                let (x, y, z) = (bx + dx, by + dy, bz + dz);
                if x < 0 || y < 0 || z < 0 || x >= s || y >= s || z >= s {
                    continue;
                }
                f(((z * s + y) * s + x) as usize);
            }
        }
    }
}

/// Per vertex, the sum of the (area-weighted, by the winding's orientation) normals of the
/// faces that hold it; an error when the mesh has no faces or a face index is out of range.
fn face_normals(mesh: &PlyMesh) -> Result<Vec<[f32; 3]>, String> {
    if mesh.faces.is_empty() {
        return Err(
            "the mesh has neither vertex normals (nx ny nz) nor faces to compute them".into(),
        );
    }
    let pos = &mesh.positions;
    let mut acc = vec![[0.0f64; 3]; pos.len()];
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| i as usize);
        let (Some(pa), Some(pb), Some(pc)) = (pos.get(a), pos.get(b), pos.get(c)) else {
            return Err(format!(
                "a face refers to a vertex beyond the {} of the mesh",
                pos.len()
            ));
        };
        let u = [0, 1, 2].map(|i| f64::from(pb[i]) - f64::from(pa[i]));
        let v = [0, 1, 2].map(|i| f64::from(pc[i]) - f64::from(pa[i]));
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        for k in [a, b, c] {
            for i in 0..3 {
                acc[k][i] += n[i];
            }
        }
    }
    Ok(acc.into_iter().map(|n| n.map(|v| v as f32)).collect())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// Vertices on a sphere of radius 50 mm with their normals.
    fn sphere() -> PlyMesh {
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        for i in 0..40 {
            let th = std::f32::consts::PI * (i as f32 + 0.5) / 40.0;
            for j in 0..80 {
                let ph = std::f32::consts::TAU * j as f32 / 80.0;
                let n = [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()];
                positions.push(n.map(|v| 50.0 * v));
                normals.push(n.map(|v| 3.0 * v));
            }
        }
        PlyMesh {
            positions,
            normals: Some(normals),
            colors: None,
            faces: Vec::new(),
        }
    }

    #[test]
    fn nearest_vertex_matches_brute_force() {
        let m = sphere();
        let g = SurfaceGrid::from_mesh(&m, 12).unwrap();
        let cell = g.box_size.map(|s| s / 12.0);
        for (k, got) in g.points.iter().enumerate() {
            let c = [k % 12, (k / 12) % 12, k / 144];
            let q = [0, 1, 2].map(|i| g.box_min[i] + (c[i] as f32 + 0.5) * cell[i]);
            let d = |p: &[f32; 3]| (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f32>();
            let best = m.positions.iter().map(d).fold(f32::INFINITY, f32::min);
            assert!((d(got) - best).abs() < 1e-3, "cell {c:?}");
        }
        // Normals come out unit length.
        assert!(g.normals.iter().all(|n| {
            let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            (l - 1.0).abs() < 1e-5
        }));
    }

    #[test]
    fn snapping_puts_shrunken_and_grown_points_back_on_the_sphere() {
        let g = SurfaceGrid::from_mesh(&sphere(), 32).unwrap();
        let t = g.table().unwrap();
        for (k, dir) in [[1.0f64, 0.2, -0.3], [-0.4, 0.9, 0.1], [0.1, -0.2, -1.0]]
            .iter()
            .enumerate()
        {
            let l = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
            let u = dir.map(|v| v / l);
            for r in [45.0, 47.5, 52.5] {
                let s = t.snap(u.map(|v| v * r));
                let len = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                assert!((len - 50.0).abs() < 1.0, "point {k} at {r}: {len}");
            }
        }
    }

    /// A cube of side 40 mm (12 outward-wound triangles) without stored normals: the normals
    /// come from its faces and point out of the cube.
    #[test]
    fn normals_come_from_the_faces_when_the_mesh_has_none() {
        let positions: Vec<[f32; 3]> = (0..8)
            .map(|k| [0, 1, 2].map(|i| if k >> i & 1 == 1 { 20.0 } else { -20.0 }))
            .collect();
        // two triangles per face, counter-clockwise seen from outside
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let faces = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        let mesh = PlyMesh {
            positions,
            normals: None,
            colors: None,
            faces,
        };
        let g = SurfaceGrid::from_mesh(&mesh, 4).unwrap();
        for (p, n) in g.points.iter().zip(&g.normals) {
            // a corner's normal points out of the cube: along each axis, away from the centre
            assert!((0..3).all(|i| n[i] * p[i] > 0.0), "{p:?} {n:?}");
        }
        let mut bad = mesh.clone();
        bad.faces.push([0, 1, 8]);
        assert!(SurfaceGrid::from_mesh(&bad, 4).is_err());
    }

    #[test]
    fn bad_meshes_and_sides_are_errors() {
        let mut m = sphere();
        assert!(SurfaceGrid::from_mesh(&m, 0).is_err());
        assert!(SurfaceGrid::from_mesh(&m, 129).is_err());
        m.normals = None;
        // no normals and no faces to compute them from
        assert!(SurfaceGrid::from_mesh(&m, 8).is_err());
        let empty = PlyMesh::default();
        assert!(SurfaceGrid::from_mesh(&empty, 8).is_err());
    }

    #[test]
    fn surface_tables_are_built_from_the_package_meshes_with_typed_errors() {
        // The test package's manifest (one object, obj_id 1), in a directory of its own whose
        // `models/` the test fills.
        let fixture =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/test-package");
        let d = std::env::temp_dir().join(format!("sccn-surface-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        for net in ["seg.onnx", "cc.onnx"] {
            std::fs::write(d.join(net), b"x").unwrap();
        }
        let base = std::fs::read_to_string(fixture.join("manifest.json")).unwrap();
        assert!(base.contains("\"point_budget\": 1000,"));
        let text = base.replace(
            "\"point_budget\": 1000,",
            "\"point_budget\": 1000, \"pose_stage\": {\"surface_grid\": 8, \"rescale_codes\": true},",
        );
        let p = ModelPackage::from_json(&d, &d.join("manifest.json"), &text).expect("valid");
        let models = d.join("models");
        std::fs::remove_dir_all(&models).ok();
        // No mesh: the object and the file are named.
        let e = package_surfaces(&p).expect_err("no mesh");
        assert!(matches!(e, SurfaceError::Mesh { obj_id: 1, .. }), "{e}");
        assert!(e.to_string().contains("obj_000001.ply"), "{e}");
        std::fs::create_dir_all(&models).unwrap();
        let ply = |body: &str, n: usize, normals: bool| {
            let props = if normals {
                "property float nx\nproperty float ny\nproperty float nz\n"
            } else {
                ""
            };
            format!(
                "ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n{props}end_header\n{body}"
            )
        };
        // A mesh without points, or without normals: a grid error naming the object.
        for text in [ply("", 0, true), ply("0 0 0\n1 1 1\n", 2, false)] {
            std::fs::write(models.join("obj_000001.ply"), text).unwrap();
            let e = package_surfaces(&p).expect_err("no table");
            assert!(matches!(e, SurfaceError::Grid { obj_id: 1, .. }), "{e}");
        }
        // A mesh with normals: one table of the configured side per object.
        let body = "-1 -1 -1 0 0 -1\n1 -1 -1 0 0 -1\n-1 1 1 0 0 1\n1 1 1 0 0 1\n";
        std::fs::write(models.join("obj_000001.ply"), ply(body, 4, true)).unwrap();
        let g = package_surfaces(&p).expect("table");
        assert_eq!(g.len(), 1);
        assert_eq!(g[0].side, 8);
        assert_eq!(g[0].points.len(), 512);
        // SPEC (no surface_grid): no tables, no mesh needed.
        let spec = ModelPackage::from_json(&d, &d.join("manifest.json"), &base).expect("valid");
        assert!(package_surfaces(&spec).expect("none").is_empty());
    }
}

//! Table scenes (`SceneLayout::Table`): the ground-truth objects rest on a textured support
//! plane in stable poses and the camera looks at them from the upper hemisphere, as in LM /
//! LM-O; textured primitives (boxes, cylinders, spheres, tori) and the household distractor
//! meshes stand around and between them; one to three lights and a varying ambient term shade
//! the scene, and the main light casts soft shadows (a shadow map, percentage-closer filtered).
//!
//! Frames: the world frame has the table plane at z = 0 with +z up. Upright objects stand with
//! their model +z up (LM-O's ground truth: the model z axes of a frame's objects are parallel
//! to within a few degrees, the table normal). Every pose here is model-to-world; the scene
//! composes it with the world-to-camera pose.

mod shadow;

pub use shadow::ShadowMap;

use std::path::PathBuf;

use crate::mesh::{Mesh, Texture};
use crate::raster::Pose;
use crate::rng::Rng;
use crate::scene::{Photo, photo_background, procedural_background};

/// Knobs of the table layout (defaults from the LM / LM-O test statistics of the BOP
/// dataset description: distances 346-1500 mm, elevations up to 89 degrees).
#[derive(Clone, Debug, PartialEq)]
pub struct TableParams {
    /// Camera elevation above the table plane, degrees (uniform).
    pub elevation_deg: (f64, f64),
    /// Distance from the camera centre to the point on the table it looks at, mm (uniform).
    pub view_distance_mm: (f64, f64),
    /// Largest camera roll about the optical axis, degrees (uniform in [-r, r]).
    pub max_roll_deg: f64,
    /// Radius of the disc on the table that the objects stand in, mm (uniform).
    pub spread_mm: (f64, f64),
    /// How far the point the camera looks at lies from the disc's centre, as a fraction of the
    /// disc radius (uniform in a square of that half-size).
    pub look_jitter: f64,
    /// Probability that an object stands upright (model +z up); otherwise it lies on one of
    /// the four sides of its bounding box or upside down.
    pub p_upright: f64,
    /// Standard deviation of the tilt of an upright object, degrees.
    pub tilt_sigma_deg: f64,
    /// Primitives per image (uniform, inclusive).
    pub primitives: (usize, usize),
    /// Household distractor meshes per image (uniform, inclusive).
    pub distractors: (usize, usize),
    /// Distractors and primitives stand in a disc this many times the objects' disc (some in
    /// front of the objects, some behind).
    pub clutter_spread: f64,
    /// Probability of a marker board (a white square framed by black-and-white fiducial
    /// markers, as under every LM / LM-O scene) lying under the objects.
    pub p_marker_board: f64,
    /// Lights per image (uniform, inclusive; at least one).
    pub lights: (usize, usize),
    /// Probability that the main light casts shadows.
    pub p_shadow: f64,
    /// Probability of lateral chromatic aberration (red and blue planes shifted apart).
    pub p_chromatic: f64,
    /// Its shift of the red plane (the blue one moves the other way), px (uniform).
    pub chromatic_px: (f32, f32),
    /// Colour saturation of the camera (1: unchanged; uniform).
    pub saturation: (f32, f32),
}

impl Default for TableParams {
    fn default() -> Self {
        Self {
            elevation_deg: (8.0, 88.0),
            view_distance_mm: (450.0, 1400.0),
            max_roll_deg: 35.0,
            spread_mm: (80.0, 220.0),
            look_jitter: 0.6,
            p_upright: 0.8,
            tilt_sigma_deg: 6.0,
            primitives: (4, 12),
            distractors: (0, 3),
            clutter_spread: 2.2,
            p_marker_board: 0.5,
            lights: (1, 3),
            p_shadow: 0.85,
            p_chromatic: 0.6,
            chromatic_px: (0.2, 1.0),
            saturation: (0.6, 1.15),
        }
    }
}

/// Meshes the table layout draws from, made once when the inputs are loaded (from a fixed
/// seed and the background photos, so a dataset's images depend only on their own seeds).
#[derive(Clone, Debug, Default)]
pub struct TableAssets {
    /// Support planes: square grids in z = 0 centred on the origin, each with its own size,
    /// texture and texture scale.
    pub tables: Vec<Mesh>,
    /// Textured or plain primitives (boxes, cylinders, spheres, tori), mm.
    pub primitives: Vec<Mesh>,
    /// Marker boards: squares in z = 0 centred on the origin, each with its own random markers.
    pub boards: Vec<Mesh>,
}

/// Side of the square textures made for tables and primitives, px.
const TEXTURE_PX: usize = 256;
/// Tables and primitives made by [`TableAssets::build`].
const TABLES: usize = 24;
const PRIMITIVES: usize = 48;
const BOARDS: usize = 8;

impl TableAssets {
    /// Tables and primitives with textures cut from `photos` (or procedural ones), all drawn
    /// from `seed`.
    pub fn build(photos: &[Photo], seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let tables = (0..TABLES)
            .map(|_| {
                let half = rng.range(500.0, 1200.0);
                let tile = rng.range(120.0, 700.0);
                let texture = random_texture(&mut rng, photos);
                plane_mesh(half, tile, texture)
            })
            .collect();
        let primitives = (0..PRIMITIVES)
            .map(|_| {
                let texture = (!rng.chance(0.25)).then(|| random_texture(&mut rng, photos));
                // mostly boxes and cylinders, as on a desk
                let kind = [0, 0, 0, 0, 1, 1, 1, 2, 3][rng.below(9)];
                let mut mesh = match kind {
                    0 => box_mesh([
                        rng.range(25.0, 220.0),
                        rng.range(25.0, 220.0),
                        rng.range(15.0, 200.0),
                    ]),
                    1 => cylinder_mesh(rng.range(15.0, 90.0), rng.range(20.0, 220.0), 24),
                    2 => sphere_mesh(rng.range(15.0, 80.0), 20, 12),
                    _ => {
                        let minor = rng.range(8.0, 30.0);
                        torus_mesh(minor + rng.range(15.0, 70.0), minor, 24, 12)
                    }
                };
                mesh.uvs = if texture.is_some() {
                    mesh.uvs
                } else {
                    Vec::new()
                };
                mesh.texture = texture;
                mesh
            })
            .collect();
        let boards = (0..BOARDS)
            .map(|_| {
                let half = rng.range(150.0, 260.0);
                let mut m = plane_mesh(half, 2.0 * half, marker_board_texture(&mut rng));
                // the texture spans the board once, from its corner
                for uv in &mut m.uvs {
                    *uv = [uv[0] + 0.5, uv[1] + 0.5];
                }
                m.path = PathBuf::from("<marker board>");
                m
            })
            .collect();
        Self {
            tables,
            primitives,
            boards,
        }
    }
}

/// Side of a marker board texture, px.
const BOARD_PX: usize = 512;

/// A marker board: white, with a frame of square fiducial markers (a black border of one cell
/// around 4 x 4 random cells, 6 x 6 in all) along its four sides and an empty centre.
fn marker_board_texture(rng: &mut Rng) -> Texture {
    let per_side = 5 + rng.below(3); // markers along one side
    let pitch = BOARD_PX / per_side; // px per marker slot
    let size = pitch * 5 / 6; // marker side, px (a white gap between markers)
    let cell = (size / 6).max(1);
    let mut data = vec![235u8; 3 * BOARD_PX * BOARD_PX];
    for slot_y in 0..per_side {
        for slot_x in 0..per_side {
            let edge =
                slot_y == 0 || slot_x == 0 || slot_y + 1 == per_side || slot_x + 1 == per_side;
            if !edge {
                continue;
            }
            let bits: Vec<bool> = (0..16).map(|_| rng.chance(0.5)).collect();
            let (x0, y0) = (
                slot_x * pitch + (pitch - size) / 2,
                slot_y * pitch + (pitch - size) / 2,
            );
            for cy in 0..6 {
                for cx in 0..6 {
                    let black =
                        cx == 0 || cy == 0 || cx == 5 || cy == 5 || !bits[(cy - 1) * 4 + (cx - 1)];
                    if !black {
                        continue;
                    }
                    for y in y0 + cy * cell..(y0 + (cy + 1) * cell).min(BOARD_PX) {
                        for x in x0 + cx * cell..(x0 + (cx + 1) * cell).min(BOARD_PX) {
                            data[3 * (y * BOARD_PX + x)..3 * (y * BOARD_PX + x) + 3].fill(20);
                        }
                    }
                }
            }
        }
    }
    Texture {
        width: BOARD_PX,
        height: BOARD_PX,
        data,
    }
}

/// A texture: a random crop of a photo (60 %, when there are photos) or a procedural pattern.
fn random_texture(rng: &mut Rng, photos: &[Photo]) -> Texture {
    let n = TEXTURE_PX * TEXTURE_PX;
    let mut px: Vec<f32> = Vec::with_capacity(3 * n);
    if !photos.is_empty() && rng.chance(0.6) {
        let p = &photos[rng.below(photos.len())];
        photo_background(rng, p, TEXTURE_PX, TEXTURE_PX, &mut px);
    }
    if px.len() != 3 * n {
        px.clear();
        px.resize(3 * n, 0.0);
        procedural_background(rng, TEXTURE_PX, TEXTURE_PX, &mut px);
    }
    Texture {
        width: TEXTURE_PX,
        height: TEXTURE_PX,
        data: px
            .iter()
            .map(|&x| (x.clamp(0.0, 255.0) + 0.5) as u8)
            .collect(),
    }
}

fn new_mesh(name: &str) -> Mesh {
    Mesh {
        path: PathBuf::from(format!("<{name}>")),
        positions: Vec::new(),
        normals: Vec::new(),
        colors: Vec::new(),
        uvs: Vec::new(),
        faces: Vec::new(),
        texture: None,
        // made here, so closed, but drawn from both sides: the shading flips normals that face
        // away, and a winding slip cannot punch holes
        cull_back_faces: false,
    }
}

fn push_vertex(m: &mut Mesh, p: [f64; 3], n: [f64; 3], uv: [f64; 2]) -> u32 {
    m.positions.push(p.map(|x| x as f32));
    m.normals.push(normalized(n).map(|x| x as f32));
    m.colors.push([1.0; 3]);
    m.uvs.push(uv.map(|x| x as f32));
    (m.positions.len() - 1) as u32
}

/// A (rows + 1) x (cols + 1) vertex grid from `at(i, j) -> (position, normal, uv)`, two
/// triangles per cell.
fn grid(
    m: &mut Mesh,
    rows: usize,
    cols: usize,
    at: impl Fn(f64, f64) -> ([f64; 3], [f64; 3], [f64; 2]),
) {
    let base = m.positions.len() as u32;
    for i in 0..=rows {
        for j in 0..=cols {
            let (p, n, uv) = at(i as f64 / rows as f64, j as f64 / cols as f64);
            push_vertex(m, p, n, uv);
        }
    }
    let c = cols as u32 + 1;
    for i in 0..rows as u32 {
        for j in 0..cols as u32 {
            let a = base + i * c + j;
            m.faces.push([a, a + 1, a + c + 1]);
            m.faces.push([a, a + c + 1, a + c]);
        }
    }
}

/// The table: a square of half-size `half` mm in z = 0 (a 16 x 16 grid, so that the parts
/// behind or too near the camera are dropped face by face), the texture repeating every
/// `tile` mm.
pub fn plane_mesh(half: f64, tile: f64, texture: Texture) -> Mesh {
    let mut m = new_mesh("table");
    grid(&mut m, 16, 16, |s, t| {
        let (x, y) = (half * (2.0 * t - 1.0), half * (2.0 * s - 1.0));
        ([x, y, 0.0], [0.0, 0.0, 1.0], [x / tile, y / tile])
    });
    m.texture = Some(texture);
    m
}

/// A box of the given sides (mm), centred on the origin, flat-shaded faces.
pub fn box_mesh(size: [f64; 3]) -> Mesh {
    let mut m = new_mesh("box");
    let h = size.map(|s| 0.5 * s);
    // per face: normal axis, sign, the two in-plane axes
    for (axis, u_axis, v_axis) in [(0usize, 1usize, 2usize), (1, 2, 0), (2, 0, 1)] {
        for sign in [1.0, -1.0] {
            grid(&mut m, 1, 1, |s, t| {
                let mut p = [0.0; 3];
                p[axis] = sign * h[axis];
                p[u_axis] = h[u_axis] * (2.0 * t - 1.0);
                p[v_axis] = h[v_axis] * (2.0 * s - 1.0);
                let mut n = [0.0; 3];
                n[axis] = sign;
                (p, n, [t, s])
            });
        }
    }
    m
}

/// A closed cylinder of radius `r` and height `h` (mm) about z, centred on the origin.
pub fn cylinder_mesh(r: f64, h: f64, segments: usize) -> Mesh {
    let mut m = new_mesh("cylinder");
    let tau = core::f64::consts::TAU;
    grid(&mut m, 1, segments, |s, t| {
        let (c, sn) = (libm::cos(tau * t), libm::sin(tau * t));
        ([r * c, r * sn, h * (s - 0.5)], [c, sn, 0.0], [t, s])
    });
    for top in [true, false] {
        let z = if top { 0.5 * h } else { -0.5 * h };
        let nz = if top { 1.0 } else { -1.0 };
        let centre = push_vertex(&mut m, [0.0, 0.0, z], [0.0, 0.0, nz], [0.5, 0.5]);
        let first = m.positions.len() as u32;
        for k in 0..segments {
            let a = tau * k as f64 / segments as f64;
            let (c, sn) = (libm::cos(a), libm::sin(a));
            push_vertex(
                &mut m,
                [r * c, r * sn, z],
                [0.0, 0.0, nz],
                [0.5 + 0.5 * c, 0.5 + 0.5 * sn],
            );
        }
        for k in 0..segments as u32 {
            let next = (k + 1) % segments as u32;
            m.faces.push([centre, first + k, first + next]);
        }
    }
    m
}

/// A sphere of radius `r` (mm) about the origin.
pub fn sphere_mesh(r: f64, lon: usize, lat: usize) -> Mesh {
    let mut m = new_mesh("sphere");
    let (tau, pi) = (core::f64::consts::TAU, core::f64::consts::PI);
    grid(&mut m, lat, lon, |s, t| {
        let (th, ph) = (pi * s, tau * t);
        let n = [
            libm::sin(th) * libm::cos(ph),
            libm::sin(th) * libm::sin(ph),
            -libm::cos(th),
        ];
        (n.map(|x| r * x), n, [t, s])
    });
    m
}

/// A torus about z: ring radius `major`, tube radius `minor` (mm), centred on the origin.
pub fn torus_mesh(major: f64, minor: f64, ring: usize, tube: usize) -> Mesh {
    let mut m = new_mesh("torus");
    let tau = core::f64::consts::TAU;
    grid(&mut m, tube, ring, |s, t| {
        let (u, v) = (tau * t, tau * s);
        let (cu, su, cv, sv) = (libm::cos(u), libm::sin(u), libm::cos(v), libm::sin(v));
        let p = [
            (major + minor * cv) * cu,
            (major + minor * cv) * su,
            minor * sv,
        ];
        (p, [cv * cu, cv * su, sv], [2.0 * t, s])
    });
    m
}

// ---------------------------------------------------------------------------------------------
// Poses.

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalized(a: [f64; 3]) -> [f64; 3] {
    let n = libm::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    if n > 0.0 {
        a.map(|x| x / n)
    } else {
        [0.0, 0.0, 1.0]
    }
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    core::array::from_fn(|i| core::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

fn mat_vec(a: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    core::array::from_fn(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

fn transpose(a: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    core::array::from_fn(|i| core::array::from_fn(|j| a[j][i]))
}

/// Rotation by `angle` (radians) about the unit `axis` (Rodrigues).
fn axis_angle(axis: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let [x, y, z] = normalized(axis);
    let (c, s) = (libm::cos(angle), libm::sin(angle));
    let t = 1.0 - c;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

/// `a` after `b`: x -> a(b(x)).
pub fn compose(a: &Pose, b: &Pose) -> Pose {
    let t = mat_vec(&a.rotation, b.translation_mm);
    Pose {
        rotation: mat_mul(&a.rotation, &b.rotation),
        translation_mm: [
            t[0] + a.translation_mm[0],
            t[1] + a.translation_mm[1],
            t[2] + a.translation_mm[2],
        ],
    }
}

/// The inverse of a rigid pose.
pub fn invert(p: &Pose) -> Pose {
    let rt = transpose(&p.rotation);
    let t = mat_vec(&rt, p.translation_mm);
    Pose {
        rotation: rt,
        translation_mm: [-t[0], -t[1], -t[2]],
    }
}

/// The world-to-camera pose of a camera at `eye` looking at `target` with world +z up (image
/// y down), rolled by `roll` radians about its optical axis.
pub fn look_at(eye: [f64; 3], target: [f64; 3], roll: f64) -> Pose {
    let f = normalized([target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]]);
    let up = if f[2].abs() > 0.999 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    let r0 = normalized(cross(f, up));
    let d0 = cross(f, r0);
    let (c, s) = (libm::cos(roll), libm::sin(roll));
    let right = core::array::from_fn(|i| c * r0[i] + s * d0[i]);
    let down = core::array::from_fn(|i| -s * r0[i] + c * d0[i]);
    let r = [right, down, f];
    let t = mat_vec(&r, eye);
    Pose {
        rotation: r,
        translation_mm: [-t[0], -t[1], -t[2]],
    }
}

/// A resting orientation (model to world): upright with a small tilt (probability
/// `p_upright`), else on a side of the bounding box or upside down; any turn about the
/// vertical.
pub fn rest_rotation(rng: &mut Rng, params: &TableParams) -> [[f64; 3]; 3] {
    let half_pi = core::f64::consts::FRAC_PI_2;
    let base = if rng.chance(params.p_upright) {
        let tilt = params.tilt_sigma_deg.to_radians() * rng.gaussian();
        let dir = rng.range(0.0, core::f64::consts::TAU);
        axis_angle([libm::cos(dir), libm::sin(dir), 0.0], tilt)
    } else {
        match rng.below(5) {
            0 => axis_angle([1.0, 0.0, 0.0], half_pi),
            1 => axis_angle([1.0, 0.0, 0.0], -half_pi),
            2 => axis_angle([0.0, 1.0, 0.0], half_pi),
            3 => axis_angle([0.0, 1.0, 0.0], -half_pi),
            _ => axis_angle([1.0, 0.0, 0.0], core::f64::consts::PI),
        }
    };
    let yaw = axis_angle([0.0, 0.0, 1.0], rng.range(0.0, core::f64::consts::TAU));
    mat_mul(&yaw, &base)
}

/// The lowest z of the rotated mesh and the radius of the vertical cylinder about the model
/// origin that holds it (its footprint), mm.
pub fn rest_extent(mesh: &Mesh, r: &[[f64; 3]; 3]) -> (f64, f64) {
    let mut min_z = f64::INFINITY;
    let mut foot2 = 0.0f64;
    for p in &mesh.positions {
        let q = mat_vec(r, p.map(f64::from));
        min_z = min_z.min(q[2]);
        foot2 = foot2.max(q[0] * q[0] + q[1] * q[1]);
    }
    (
        if min_z.is_finite() { min_z } else { 0.0 },
        libm::sqrt(foot2),
    )
}

/// One light, world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Unit direction towards the light.
    pub dir: [f64; 3],
    /// Colour times intensity.
    pub color: [f32; 3],
}

/// Where things stand in a table scene (every pose model-to-world).
#[derive(Clone, Debug)]
pub struct TableLayout {
    /// World to camera.
    pub camera: Pose,
    /// Index into [`TableAssets::tables`] and its pose.
    pub table: (usize, Pose),
    /// Index into [`TableAssets::boards`] and its pose, when a marker board lies under the
    /// objects.
    pub board: Option<(usize, Pose)>,
    /// Ground-truth objects (index into the scene's objects) and their poses.
    pub objects: Vec<(usize, Pose)>,
    /// Household distractors (index) and their poses.
    pub distractors: Vec<(usize, Pose)>,
    /// Primitives (index into [`TableAssets::primitives`]) and their poses.
    pub primitives: Vec<(usize, Pose)>,
    /// Lights; the first is the main one.
    pub lights: Vec<Light>,
    /// Ambient colour times intensity.
    pub ambient: [f32; 3],
    /// Whether the main light casts shadows, and the filter step of its shadow map, px.
    pub shadow_step: Option<i64>,
    /// Centre and radius of the part of the table that holds everything (for the shadow map).
    pub extent: ([f64; 3], f64),
}

/// Footprints placed on the table so far (centre, radius).
struct Footprints(Vec<([f64; 2], f64)>);

impl Footprints {
    /// A free spot for a footprint of radius `r` in the disc (centre, radius), or None. The
    /// disc grows by 15 % after every 10 failed tries (up to 2.3 times), so that a crowd of
    /// large objects still finds room, as close together as it fits.
    fn place(&mut self, rng: &mut Rng, centre: [f64; 2], disc: f64, r: f64) -> Option<[f64; 2]> {
        let mut disc = disc;
        for attempt in 0..60 {
            if attempt > 0 && attempt % 10 == 0 {
                disc *= 1.15;
            }
            let rad = disc * libm::sqrt(rng.f64());
            let a = rng.range(0.0, core::f64::consts::TAU);
            let p = [
                centre[0] + rad * libm::cos(a),
                centre[1] + rad * libm::sin(a),
            ];
            let free = self.0.iter().all(|(q, rq)| {
                let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
                libm::sqrt(dx * dx + dy * dy) >= r + rq
            });
            if free {
                self.0.push((p, r));
                return Some(p);
            }
        }
        None
    }
}

/// A pose resting at a free spot, or None when the disc is full.
fn rest_on_table(
    rng: &mut Rng,
    params: &TableParams,
    mesh: &Mesh,
    feet: &mut Footprints,
    centre: [f64; 2],
    disc: f64,
) -> Option<Pose> {
    let r = rest_rotation(rng, params);
    let (min_z, foot) = rest_extent(mesh, &r);
    let p = feet.place(rng, centre, disc, foot)?;
    Some(Pose {
        rotation: r,
        translation_mm: [p[0], p[1], -min_z],
    })
}

/// Samples a table scene: which objects (each with probability `p_object`, at least one),
/// their resting poses, the clutter, the camera, the lights.
pub fn sample_layout(
    rng: &mut Rng,
    params: &TableParams,
    p_object: f64,
    objects: &[&Mesh],
    distractors: &[&Mesh],
    assets: &TableAssets,
) -> TableLayout {
    let mut chosen: Vec<usize> = (0..objects.len())
        .filter(|_| rng.chance(p_object))
        .collect();
    if chosen.is_empty() && !objects.is_empty() {
        chosen.push(rng.below(objects.len()));
    }
    let spread = rng.range(params.spread_mm.0, params.spread_mm.1);
    let mut feet = Footprints(Vec::new());
    let mut placed_objects = Vec::new();
    for &oi in &chosen {
        if let Some(pose) = rest_on_table(rng, params, objects[oi], &mut feet, [0.0; 2], spread) {
            placed_objects.push((oi, pose));
        }
    }
    let clutter = spread * params.clutter_spread;
    let mut placed_distractors = Vec::new();
    if !distractors.is_empty() {
        let (lo, hi) = params.distractors;
        let n = lo + rng.below(hi.saturating_sub(lo) + 1);
        for _ in 0..n {
            let di = rng.below(distractors.len());
            if let Some(pose) =
                rest_on_table(rng, params, distractors[di], &mut feet, [0.0; 2], clutter)
            {
                placed_distractors.push((di, pose));
            }
        }
    }
    let mut placed_primitives = Vec::new();
    if !assets.primitives.is_empty() {
        let (lo, hi) = params.primitives;
        let n = lo + rng.below(hi.saturating_sub(lo) + 1);
        for _ in 0..n {
            let pi = rng.below(assets.primitives.len());
            let mesh = &assets.primitives[pi];
            if let Some(pose) = rest_on_table(rng, params, mesh, &mut feet, [0.0; 2], clutter) {
                placed_primitives.push((pi, pose));
            }
        }
    }
    // the camera
    let j = params.look_jitter * spread;
    let target = [rng.range(-j, j), rng.range(-j, j), 0.0];
    let el = rng
        .range(params.elevation_deg.0, params.elevation_deg.1)
        .to_radians();
    let az = rng.range(0.0, core::f64::consts::TAU);
    let d = rng.range(params.view_distance_mm.0, params.view_distance_mm.1);
    let eye = [
        target[0] + d * libm::cos(el) * libm::cos(az),
        target[1] + d * libm::cos(el) * libm::sin(az),
        target[2] + d * libm::sin(el),
    ];
    let roll = rng
        .range(-params.max_roll_deg, params.max_roll_deg)
        .to_radians();
    let camera = look_at(eye, target, roll);
    // the table, turned about the vertical and shifted a little
    let table = if assets.tables.is_empty() {
        (usize::MAX, Pose::IDENTITY)
    } else {
        let ti = rng.below(assets.tables.len());
        let r = axis_angle([0.0, 0.0, 1.0], rng.range(0.0, core::f64::consts::TAU));
        (
            ti,
            Pose {
                rotation: r,
                translation_mm: [rng.range(-100.0, 100.0), rng.range(-100.0, 100.0), 0.0],
            },
        )
    };
    // a marker board under the objects, just above the table (it wins the depth test there;
    // the objects' bottoms, 0.5 mm under its surface, are not seen from above)
    let board = (!assets.boards.is_empty() && rng.chance(params.p_marker_board)).then(|| {
        let bi = rng.below(assets.boards.len());
        let r = axis_angle([0.0, 0.0, 1.0], rng.range(0.0, core::f64::consts::TAU));
        (
            bi,
            Pose {
                rotation: r,
                translation_mm: [rng.range(-40.0, 40.0), rng.range(-40.0, 40.0), 0.5],
            },
        )
    });
    // lights: the main one 20-80 degrees above the table, the others weaker and anywhere above
    let (lo, hi) = params.lights;
    let n_lights = (lo + rng.below(hi.saturating_sub(lo) + 1)).max(1);
    let lights = (0..n_lights)
        .map(|k| {
            let (el_lo, el_hi, i_lo, i_hi) = if k == 0 {
                (20.0f64, 80.0f64, 0.6f32, 1.1f32)
            } else {
                (10.0, 89.0, 0.1, 0.45)
            };
            let el = rng.range(el_lo, el_hi).to_radians();
            let az = rng.range(0.0, core::f64::consts::TAU);
            let intensity = rng.range_f32(i_lo, i_hi);
            Light {
                dir: [
                    libm::cos(el) * libm::cos(az),
                    libm::cos(el) * libm::sin(az),
                    libm::sin(el),
                ],
                color: [
                    intensity * rng.range_f32(0.85, 1.15),
                    intensity * rng.range_f32(0.85, 1.15),
                    intensity * rng.range_f32(0.85, 1.15),
                ],
            }
        })
        .collect();
    let amb = rng.range_f32(0.35, 1.1);
    let ambient = [
        amb * rng.range_f32(0.9, 1.1),
        amb * rng.range_f32(0.9, 1.1),
        amb * rng.range_f32(0.9, 1.1),
    ];
    let shadow_step = rng.chance(params.p_shadow).then(|| 1 + rng.below(3) as i64);
    let reach = feet.0.iter().fold(spread, |m, (p, r)| {
        m.max(libm::sqrt(p[0] * p[0] + p[1] * p[1]) + r)
    });
    TableLayout {
        camera,
        table,
        board,
        objects: placed_objects,
        distractors: placed_distractors,
        primitives: placed_primitives,
        lights,
        ambient,
        shadow_step,
        extent: ([0.0; 3], reach + 50.0),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn det(r: &[[f64; 3]; 3]) -> f64 {
        r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0])
    }

    fn assert_rotation(r: &[[f64; 3]; 3]) {
        let rrt = mat_mul(r, &transpose(r));
        for (i, row) in rrt.iter().enumerate() {
            for (j, &x) in row.iter().enumerate() {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((x - want).abs() < 1e-12, "R R^T [{i}][{j}] = {x}");
            }
        }
        assert!((det(r) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn look_at_points_the_optical_axis_at_the_target_with_up_up() {
        let eye = [300.0, -400.0, 500.0];
        let target = [20.0, 10.0, 0.0];
        let cam = look_at(eye, target, 0.0);
        assert_rotation(&cam.rotation);
        let e = cam.transform(eye);
        assert!(
            e.iter().all(|x| x.abs() < 1e-9),
            "eye at the camera centre: {e:?}"
        );
        let t = cam.transform(target);
        assert!(
            t[0].abs() < 1e-9 && t[1].abs() < 1e-9 && t[2] > 0.0,
            "{t:?}"
        );
        // a point above the target appears above it in the image (smaller y)
        let above = cam.transform([20.0, 10.0, 100.0]);
        assert!(above[1] / above[2] < 0.0, "{above:?}");
        // roll turns the image about the axis, the target stays on it
        let rolled = look_at(eye, target, 0.5);
        assert_rotation(&rolled.rotation);
        let t2 = rolled.transform(target);
        assert!(t2[0].abs() < 1e-9 && t2[1].abs() < 1e-9);
        let a2 = rolled.transform([20.0, 10.0, 100.0]);
        let ang = libm::atan2(a2[0], -a2[1]);
        assert!(
            (ang.abs() - 0.5).abs() < 0.05,
            "roll seen in the image: {ang}"
        );
    }

    #[test]
    fn compose_and_invert_are_consistent() {
        let a = look_at([100.0, 200.0, 300.0], [0.0; 3], 0.3);
        let b = Pose {
            rotation: axis_angle([1.0, 2.0, 3.0], 0.7),
            translation_mm: [5.0, -6.0, 7.0],
        };
        let p = [11.0, -3.0, 8.0];
        let ab = compose(&a, &b).transform(p);
        let want = a.transform(b.transform(p));
        for k in 0..3 {
            assert!((ab[k] - want[k]).abs() < 1e-9);
        }
        let back = invert(&a).transform(a.transform(p));
        for k in 0..3 {
            assert!((back[k] - p[k]).abs() < 1e-9);
        }
    }

    #[test]
    fn resting_meshes_touch_the_table_and_do_not_overlap() {
        let params = TableParams::default();
        let meshes = [
            box_mesh([80.0, 40.0, 120.0]),
            cylinder_mesh(30.0, 90.0, 24),
            sphere_mesh(40.0, 20, 12),
            torus_mesh(50.0, 15.0, 24, 12),
        ];
        let mut rng = Rng::new(3);
        let mut upright = 0;
        for round in 0..50 {
            let mut feet = Footprints(Vec::new());
            let mut poses = Vec::new();
            for m in &meshes {
                if let Some(p) = rest_on_table(&mut rng, &params, m, &mut feet, [0.0; 2], 250.0) {
                    assert_rotation(&p.rotation);
                    let min_z = m
                        .positions
                        .iter()
                        .map(|q| p.transform(q.map(f64::from))[2])
                        .fold(f64::INFINITY, f64::min);
                    assert!(
                        min_z.abs() < 1e-6,
                        "round {round}: lowest point at z {min_z}"
                    );
                    if p.rotation[2][2] > 0.9 {
                        upright += 1;
                    }
                    poses.push((p, m));
                }
            }
            assert!(
                poses.len() >= 2,
                "round {round}: only {} placed",
                poses.len()
            );
            // footprints are apart: no two meshes share a vertical column
            for (i, (pi, mi)) in poses.iter().enumerate() {
                for (pj, mj) in poses.iter().skip(i + 1) {
                    let (_, ri) = rest_extent(mi, &pi.rotation);
                    let (_, rj) = rest_extent(mj, &pj.rotation);
                    let d = libm::hypot(
                        pi.translation_mm[0] - pj.translation_mm[0],
                        pi.translation_mm[1] - pj.translation_mm[1],
                    );
                    assert!(d >= ri + rj - 1e-9, "footprints overlap: {d} < {ri} + {rj}");
                }
            }
        }
        // p_upright = 0.8 of 200 draws
        assert!((120..=190).contains(&upright), "upright {upright} of 200");
    }

    #[test]
    fn primitives_are_closed_and_finite() {
        for m in [
            box_mesh([10.0, 20.0, 30.0]),
            cylinder_mesh(5.0, 10.0, 12),
            sphere_mesh(5.0, 12, 8),
            torus_mesh(10.0, 3.0, 12, 8),
        ] {
            assert!(!m.faces.is_empty());
            assert_eq!(m.positions.len(), m.normals.len());
            assert_eq!(m.positions.len(), m.colors.len());
            assert_eq!(m.positions.len(), m.uvs.len());
            let n = m.positions.len() as u32;
            assert!(m.faces.iter().flatten().all(|&i| i < n));
            assert!(m.positions.iter().flatten().all(|x| x.is_finite()));
            // every vertex normal is a unit vector
            for nm in &m.normals {
                let l = (nm[0] * nm[0] + nm[1] * nm[1] + nm[2] * nm[2]).sqrt();
                assert!((l - 1.0).abs() < 1e-5, "{:?}: |n| = {l}", m.path);
            }
        }
        let (lo, hi) = box_mesh([10.0, 20.0, 30.0]).bounds();
        assert_eq!(lo, [-5.0, -10.0, -15.0]);
        assert_eq!(hi, [5.0, 10.0, 15.0]);
    }

    #[test]
    fn layout_samples_the_configured_ranges() {
        let params = TableParams::default();
        let obj = [box_mesh([60.0, 60.0, 80.0]), cylinder_mesh(30.0, 100.0, 16)];
        let objects: Vec<&Mesh> = obj.iter().collect();
        let assets = TableAssets::build(&[], 9);
        assert_eq!(assets.tables.len(), TABLES);
        assert_eq!(assets.primitives.len(), PRIMITIVES);
        assert_eq!(assets.boards.len(), BOARDS);
        // a board is white with black markers: both shades, mostly white
        let tex = assets.boards[0].texture.as_ref().unwrap();
        let dark = tex.data.iter().filter(|&&b| b == 20).count();
        assert!(
            dark > tex.data.len() / 20 && dark < tex.data.len() / 2,
            "{dark}"
        );
        let mut rng = Rng::new(11);
        for _ in 0..100 {
            let l = sample_layout(&mut rng, &params, 0.85, &objects, &[], &assets);
            assert!(!l.objects.is_empty());
            assert!((1..=3).contains(&l.lights.len()));
            assert!(
                l.lights.iter().all(|li| li.dir[2] > 0.0),
                "lights above the table"
            );
            // the camera is above the table at the configured elevation and distance
            let eye = invert(&l.camera).translation_mm;
            assert!(eye[2] > 0.0);
            let axis = l.camera.rotation[2]; // optical axis in the world frame
            let el = libm::asin(-axis[2]).to_degrees();
            assert!(
                (params.elevation_deg.0 - 1e-9..=params.elevation_deg.1 + 1e-9).contains(&el),
                "elevation {el}"
            );
            for (_, p) in &l.objects {
                let c = l.camera.transform(p.translation_mm);
                assert!(c[2] > 0.0, "object in front of the camera");
            }
        }
    }

    #[test]
    fn a_caster_between_light_and_point_shadows_it_and_nothing_else_does() {
        let light = Light {
            dir: [0.0, 0.0, 1.0],
            color: [1.0; 3],
        };
        let caster = box_mesh([100.0, 100.0, 20.0]);
        let above = Pose {
            rotation: axis_angle([0.0, 0.0, 1.0], 0.0),
            translation_mm: [0.0, 0.0, 150.0],
        };
        let cam = look_at([0.0, -800.0, 600.0], [0.0; 3], 0.0);
        let map = ShadowMap::build(
            &light,
            ([0.0; 3], 300.0),
            &cam,
            &[(&caster, above, 1)],
            (320, 240),
            1,
        );
        let under = cam.transform([0.0, 0.0, 0.0]);
        let beside = cam.transform([200.0, 0.0, 0.0]);
        assert_eq!(map.visibility(under, 0), 0.0, "under the box: in shadow");
        assert_eq!(map.visibility(beside, 0), 1.0, "beside it: lit");
        assert_eq!(
            map.visibility(under, 1),
            1.0,
            "an item does not shadow itself"
        );
        // the edge of the shadow is soft: partly lit somewhere between
        let edge = (0..200)
            .map(|x| map.visibility(cam.transform([f64::from(x), 0.0, 0.0]), 0))
            .any(|v| v > 0.0 && v < 1.0);
        assert!(edge, "a penumbra between shadow and light");
    }
}

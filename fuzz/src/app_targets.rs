//! The fuzz targets on the readers of `sccn-app` and the maths of `sccn-core`: each takes the
//! fuzzer's bytes and asserts what must hold for any input (a typed error or a result, and of a
//! result what is known: sizes within the limits, indices in range, finite numbers, orthonormal
//! rotations). A panic is a finding. Shared by the libFuzzer binaries (`fuzz_targets/`) and the
//! corpus replay test that `cargo test` runs (`app/tests/fuzz_corpus.rs`).

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::Path;

use sccn_app::{bop, camera::Camera, imageio, limits, mesh, package::ModelPackage};
use sccn_core::pnp::{self, CameraIntrinsics, MinimalSolver, PoseEstimate, RansacParams};

/// A target: the fuzzer's bytes in, a panic when something that must hold does not.
pub type Target = fn(&[u8]);

/// The app-side targets by name (the names of `fuzz_targets/` and `corpus/`).
pub const TARGETS: [(&str, Target); 8] = [
    ("pnm_stream", pnm_stream),
    ("image", image),
    ("ply", ply),
    ("manifest", manifest),
    ("camera", camera),
    ("bop", bop_files),
    ("pnp", pnp),
    ("estimator", estimator),
];

/// Structured values from the fuzzer's bytes; past the end every byte reads as 0.
pub struct Input<'a> {
    data: &'a [u8],
    pos: usize,
    last: f64,
}

impl<'a> Input<'a> {
    /// Reads `data` from its start.
    pub fn new(data: &'a [u8]) -> Self {
        Self {
            data,
            pos: 0,
            last: 0.0,
        }
    }

    /// The next byte.
    pub fn byte(&mut self) -> u8 {
        let b = self.data.get(self.pos).copied().unwrap_or(0);
        self.pos += 1;
        b
    }

    /// A number: a tag byte picks NaN, an infinity, a huge or tiny value, zero, the previous
    /// number again (duplicate and coincident points), a raw f64, or (most tags) a value on a
    /// 1/8 grid, so that collinear and coplanar points are easy to reach.
    pub fn f64(&mut self) -> f64 {
        let v = match self.byte() {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => 1e300,
            4 => -1e300,
            5 => 1e-300,
            6 => 0.0,
            7 => self.last,
            8 => f64::from_le_bytes(std::array::from_fn(|_| self.byte())),
            t => f64::from(i16::from_le_bytes([t, self.byte()])) / 8.0,
        };
        self.last = v;
        v
    }
}

/// `stream --ppm-stdin`'s reader on a whole stream: frames until the end or an error, each
/// frame within the image limits and of the size its header gives.
pub fn pnm_stream(data: &[u8]) {
    let mut r = std::io::Cursor::new(data);
    for _ in 0..=data.len() {
        match imageio::read_pnm_frame(&mut r) {
            Ok(Some(img)) => {
                assert!(img.width >= 1 && img.height >= 1);
                assert_eq!(img.data.len(), img.width * img.height * 3);
                imageio::check_size(img.width as u64, img.height as u64).unwrap();
            }
            Ok(None) | Err(_) => return,
        }
    }
    panic!("the PNM stream reader did not advance");
}

/// The app's image loader (PNG, JPEG, PPM / PGM told apart by content, its size checks).
pub fn image(data: &[u8]) {
    if let Ok(img) = imageio::decode_rgb(Path::new("fuzz-image"), data) {
        assert!(img.width >= 1 && img.height >= 1);
        assert_eq!(img.data.len(), img.width * img.height * 3);
        imageio::check_size(img.width as u64, img.height as u64).unwrap();
    }
}

/// The PLY reader: indices in range, per-vertex arrays as long as the vertices, the limits
/// held; the points reader's vertices finite.
pub fn ply(data: &[u8]) {
    let path = Path::new("fuzz.ply");
    if let Ok(m) = mesh::parse_ply(path, data) {
        let n = m.positions.len();
        limits::PLY_ELEMENT_COUNT.check_usize(n).unwrap();
        limits::PLY_TRIANGLES.check_usize(m.faces.len()).unwrap();
        assert!(m.faces.iter().flatten().all(|&i| (i as usize) < n));
        assert!(m.normals.as_ref().is_none_or(|v| v.len() == n));
        assert!(m.colors.as_ref().is_none_or(|v| v.len() == n));
    }
    if let Ok(p) = mesh::parse_ply_points(path, data) {
        assert!(p.points.iter().flatten().all(|c| c.is_finite()));
    }
}

/// A package directory with the net files a manifest names (the manifest's checks look for
/// them), made once per process.
fn package_dir() -> &'static Path {
    static DIR: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("sccn-fuzz-package-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        for f in ["seg.onnx", "cc.onnx", "seg_int8.onnx", "cc_int8.onnx"] {
            std::fs::write(d.join(f), b"x").unwrap();
        }
        d
    })
}

/// The package manifest: on success the objects are in class order 1..=K and the sizes are
/// usable.
pub fn manifest(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let dir = package_dir();
    if let Ok(p) = ModelPackage::from_json(dir, &dir.join("manifest.json"), text) {
        assert!(!p.objects.is_empty());
        for (k, o) in p.objects.iter().enumerate() {
            assert_eq!(o.class_index, k + 1);
            assert_eq!(p.object(o.obj_id).map(|x| x.class_index), Some(k + 1));
        }
        assert!(p.crop_size >= 1 && p.point_budget >= 1);
    }
}

/// The camera file: on success finite intrinsics with positive focal lengths.
pub fn camera(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(cam) = Camera::from_json(Path::new("fuzz-camera.json"), text) {
        let c = cam.intrinsics;
        assert!(c.fx > 0.0 && c.fy > 0.0 && c.fx.is_finite() && c.fy.is_finite());
        assert!(c.cx.is_finite() && c.cy.is_finite());
    }
}

/// The BOP files (the first byte picks which): `scene_gt`, `scene_camera` (each camera then
/// through [`Camera::from_k`]), `scene_gt_info`, targets, `models_info`, and the results CSV,
/// whose rows must read back bit for bit once written.
pub fn bop_files(data: &[u8]) {
    let Some((&kind, rest)) = data.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    let path = Path::new("fuzz-bop.json");
    match kind % 6 {
        0 => {
            let _ = bop::parse_scene_gt(path, text);
        }
        1 => {
            if let Ok(cams) = bop::parse_scene_camera(path, text) {
                for c in cams.values() {
                    if let Ok(cam) = Camera::from_k(&c.cam_k) {
                        assert!(cam.intrinsics.fx > 0.0 && cam.intrinsics.fy > 0.0);
                    }
                }
            }
        }
        2 => {
            let _ = bop::parse_scene_gt_info(path, text);
        }
        3 => {
            let _ = bop::parse_targets(path, text);
        }
        4 => {
            if let Ok(infos) = bop::parse_models_info(path, text) {
                for i in infos.values() {
                    let _ = i.is_symmetric();
                }
            }
        }
        _ => {
            for line in text.lines() {
                if let Ok(row) = bop::parse_result_row(line) {
                    let back = bop::parse_result_row(&bop::format_result_row(&row)).unwrap();
                    let same =
                        |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
                    let nums = |r: &bop::ResultRow| {
                        let mut v = vec![r.score, r.time_s];
                        v.extend(r.r.iter().chain(&r.t));
                        v
                    };
                    assert!(
                        nums(&row)
                            .into_iter()
                            .zip(nums(&back))
                            .all(|(a, b)| same(a, b))
                    );
                    assert_eq!(
                        (row.scene_id, row.im_id, row.obj_id),
                        (back.scene_id, back.im_id, back.obj_id)
                    );
                }
            }
        }
    }
}

/// A rotation: finite, orthonormal, determinant +1 (to 1e-6).
fn assert_rotation(r: &[[f64; 3]; 3]) {
    assert!(r.iter().flatten().all(|v| v.is_finite()), "{r:?}");
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((dot - want).abs() < 1e-6, "not orthonormal: {r:?}");
        }
    }
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    assert!((det - 1.0).abs() < 1e-6, "det {det}: {r:?}");
}

/// A solver's result for `n` points: a rotation, a finite translation, inliers <= n, a
/// non-negative RMS error (finite when there are inliers).
fn assert_estimate(e: &PoseEstimate, n: usize) {
    assert_rotation(&e.rotation);
    assert!(e.translation_mm.iter().all(|v| v.is_finite()), "{e:?}");
    assert!(e.inliers <= n, "{e:?}");
    assert!(e.rms_px >= 0.0 || e.rms_px.is_nan(), "{e:?}");
    if e.inliers > 0 {
        assert!(e.rms_px.is_finite(), "{e:?}");
    }
}

/// The core's PnP entries on arbitrary correspondences and intrinsics (NaN, infinities,
/// duplicates, collinear or coincident points: see [`Input::f64`]): RANSAC (P3P or EPnP
/// samples, a few iterations), EPnP on all points, P3P on three, LM refinement from a given
/// pose.
pub fn pnp(data: &[u8]) {
    let mut inp = Input::new(data);
    let mode = inp.byte();
    let n = 3 + usize::from(inp.byte() % 62);
    let camera = CameraIntrinsics::new(inp.f64(), inp.f64(), inp.f64(), inp.f64());
    let model: Vec<[f64; 3]> = (0..n).map(|_| [inp.f64(), inp.f64(), inp.f64()]).collect();
    let image: Vec<[f64; 2]> = (0..n).map(|_| [inp.f64(), inp.f64()]).collect();
    match mode % 4 {
        0 => {
            let params = RansacParams {
                threshold_px: 0.5 + f64::from(inp.byte()) / 16.0,
                max_iterations: 1 + u32::from(inp.byte() % 64),
                seed: u64::from(inp.byte()),
                solver: if mode & 4 == 0 {
                    MinimalSolver::P3p
                } else {
                    MinimalSolver::Epnp
                },
                epnp_sample_size: 4 + usize::from(inp.byte() % 5),
                ..RansacParams::default()
            };
            let mut mask = vec![false; n];
            if let Ok(e) = pnp::solve_pnp_ransac(&model, &image, &camera, &params, Some(&mut mask))
            {
                assert_estimate(&e, n);
            }
        }
        1 => {
            if let Ok(e) = pnp::solve_epnp(&model, &image, &camera) {
                assert_estimate(&e, n);
                assert_eq!(e.inliers, n);
            }
        }
        2 => {
            let m = [model[0], model[1], model[2]];
            let i = [image[0], image[1], image[2]];
            if let Ok(poses) = pnp::solve_p3p(&m, &i, &camera) {
                for p in &poses {
                    assert_rotation(&p.rotation);
                    assert!(p.translation_mm.iter().all(|v| v.is_finite()), "{p:?}");
                }
            }
        }
        _ => {
            // The start: a rotation about a decoded axis by a decoded angle.
            let (axis, angle) = ([inp.f64(), inp.f64(), inp.f64()], inp.f64());
            let norm = axis.iter().map(|a| a * a).sum::<f64>().sqrt();
            let k = axis.map(|a| a / norm);
            let (s, c) = angle.sin_cos();
            let rotation = std::array::from_fn(|i| {
                std::array::from_fn(|j| {
                    let skew = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
                    let kk = k[i] * k[j];
                    let eye = if i == j { 1.0 } else { 0.0 };
                    c * eye + s * skew[i][j] + (1.0 - c) * kk
                })
            });
            let start = pnp::Pose {
                rotation,
                translation_mm: [inp.f64(), inp.f64(), inp.f64()],
            };
            let threshold = 0.5 + f64::from(inp.byte()) / 16.0;
            let steps = u32::from(inp.byte() % 16);
            if let Ok(e) = pnp::refine_pose(&model, &image, &camera, &start, threshold, steps) {
                assert_estimate(&e, n);
            }
        }
    }
}

/// A net output value for a byte: 0 to 7 NaN, the infinities, the largest floats, huge and
/// tiny values, zero; 8 to 127 logits and signs on a 1/4 grid in [-15, 14.75] (68 is 0, 72 is
/// +1, 108 is +10); 128 to 255 colour codes in [0, 1] in steps of 1/127.
fn net_value(b: u8) -> f32 {
    match b {
        0 => f32::NAN,
        1 => f32::INFINITY,
        2 => f32::NEG_INFINITY,
        3 => f32::MAX,
        4 => -f32::MAX,
        5 => 1e30,
        6 => 1e-30,
        7 => 0.0,
        8..=127 => (f32::from(b) - 68.0) / 4.0,
        _ => (f32::from(b) - 128.0) / 127.0,
    }
}

mod fake {
    use sccn_core::network::{Network, NetworkError, NetworkErrorKind, TensorShape};

    /// The fake nets never fail.
    #[derive(Debug)]
    pub struct Never;
    impl std::fmt::Display for Never {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("never")
        }
    }
    impl NetworkError for Never {
        fn kind(&self) -> NetworkErrorKind {
            NetworkErrorKind::Other
        }
    }

    /// A net whose output is a fixed buffer, whatever its input.
    pub struct Fixed {
        pub input: TensorShape,
        pub output: TensorShape,
        pub values: Vec<f32>,
    }
    impl Network for Fixed {
        type Error = Never;
        fn input_shape(&self) -> TensorShape {
            self.input
        }
        fn output_shape(&self) -> TensorShape {
            self.output
        }
        fn run(&mut self, _input: &[f32], output: &mut [f32]) -> Result<(), Never> {
            output.copy_from_slice(&self.values);
            Ok(())
        }
    }
}

/// The core's `Estimator` on a fixed 128 x 96 checkerboard frame with fake nets whose outputs
/// come from the bytes (NaN, infinities, huge values, all equal: see [`net_value`]). Byte 0
/// picks the colour-code mode and symmetric axes, bytes 1-2 (u16 LE) how many of the bytes
/// after them are the segmentation output (2 x 48 x 64 values, repeated when shorter); the rest
/// are the colour-code output (6 x 64 x 64, repeated). The frame is an error, or a result
/// whose boxes lie in the frame, whose point counts fit the budget, and whose poses are
/// rotations with finite translations and scores in [0, 1].
pub fn estimator(data: &[u8]) {
    use sccn_core::colorcode::{ColorCodeMode, ColorCodeSpec, IDENTITY};
    use sccn_core::contour::ContourParams;
    use sccn_core::estimator::{
        Estimator, EstimatorConfig, NullClock, ObjectConfig, PointBuffers, Workspace,
    };
    use sccn_core::image::Rgb8View;
    use sccn_core::mask::MaskParams;
    use sccn_core::network::TensorShape;
    const W: usize = 128;
    const H: usize = 96;
    const S: usize = 64;
    const N: usize = 256;
    let [flags, l0, l1, rest @ ..] = data else {
        return;
    };
    if rest.len() < 2 {
        return;
    }
    let seg_len = usize::from(u16::from_le_bytes([*l0, *l1])).clamp(1, rest.len() - 1);
    let (seg_bytes, cc_bytes) = rest.split_at(seg_len);
    let fill = |bytes: &[u8], len: usize| -> Vec<f32> {
        (0..len)
            .map(|i| net_value(bytes[i % bytes.len()]))
            .collect()
    };
    let seg = fake::Fixed {
        input: TensorShape::nchw(1, 4, H / 2, W / 2),
        output: TensorShape::nchw(1, 2, H / 2, W / 2),
        values: fill(seg_bytes, 2 * (H / 2) * (W / 2)),
    };
    let cc = fake::Fixed {
        input: TensorShape::nchw(1, 5, S, S),
        output: TensorShape::nchw(1, 6, S, S),
        values: fill(cc_bytes, 6 * S * S),
    };
    let mut objects = heapless::Vec::new();
    objects
        .push(ObjectConfig {
            obj_id: 1,
            class_index: 1,
            colorcode: ColorCodeSpec {
                mode: match flags % 3 {
                    0 => ColorCodeMode::Standard,
                    1 => ColorCodeMode::Anisotropic,
                    _ => ColorCodeMode::SymmetricAnisotropic,
                },
                r_sym: IDENTITY,
                box_min: [-50.0; 3],
                box_size: [100.0; 3],
                sym_axes: [flags & 4 != 0, flags & 8 != 0, flags & 16 != 0],
            },
        })
        .unwrap();
    let config = EstimatorConfig {
        image_width: W,
        image_height: H,
        seg_downscale: 2,
        crop_size: S,
        point_budget: N,
        contour: ContourParams::default(),
        mask: MaskParams::default(),
        ransac: RansacParams {
            max_iterations: 50,
            ..RansacParams::default()
        },
        pose: sccn_core::posestage::PoseStageParams::default(),
        max_instances_per_object: 0,
        objects,
    };
    // Some modes want a symmetric axis: a configuration the estimator refuses is no finding.
    let Ok(mut est) = Estimator::new(seg, cc, config) else {
        return;
    };
    let l = est.layout();
    let (mut contour, mut seg_in, mut seg_out, mut probs) = (
        vec![0u8; l.contour],
        vec![0f32; l.seg_input],
        vec![0f32; l.seg_output],
        vec![0f32; l.probabilities],
    );
    let (mut scratch, mut cc_in, mut crop_contour, mut cc_out) = (
        vec![0u8; l.mask_scratch],
        vec![0f32; l.cc_input],
        vec![0u8; l.crop_contour],
        vec![0f32; l.cc_output],
    );
    let mut points: Box<PointBuffers<N>> = Box::new(PointBuffers::new());
    let mut rgb = vec![0u8; W * H * 3];
    for y in 0..H {
        for x in 0..W {
            let on = (x / 8 + y / 8) % 2 == 0;
            rgb[(y * W + x) * 3 + 2] = if on { 0 } else { 255 };
        }
    }
    let view = Rgb8View::packed(&rgb, W, H).unwrap();
    let camera = CameraIntrinsics::new(200.0, 200.0, 64.0, 48.0);
    let mut ws = Workspace {
        contour: &mut contour,
        seg_input: &mut seg_in,
        seg_output: &mut seg_out,
        probabilities: &mut probs,
        mask_scratch: &mut scratch,
        cc_input: &mut cc_in,
        crop_contour: &mut crop_contour,
        cc_output: &mut cc_out,
        points: &mut points,
        surfaces: &[],
    };
    let Ok(r) = est.frame(&view, &camera, None, &mut ws, &mut NullClock) else {
        return;
    };
    for d in &r.detections {
        let b = d.bbox;
        assert!(b.x0 < b.x1 && b.y0 < b.y1, "{d:?}");
        assert!(b.x1 as usize <= W && b.y1 as usize <= H, "{d:?}");
        assert!(d.points <= N, "{d:?}");
        let score = d.score();
        assert!((0.0..=1.0).contains(&score), "{d:?}");
        if let Ok(p) = &d.pose {
            assert_estimate(p, d.points);
        }
    }
}

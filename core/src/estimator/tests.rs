//! The estimator on a synthetic scene with stand-in nets: poses, errors, instance limits.

// Tests may panic on setup failures: that is how a test fails.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use core::fmt;

use super::*;
use crate::colorcode::{ColorCodeMode, ColorCodeSpec, IDENTITY};
use crate::contour::ContourParams;
use crate::image::{PlanarF32View, Rgb8View};
use crate::mask::MaskParams;
use crate::network::{Network, NetworkError, NetworkErrorKind, TensorShape};
use crate::pnp::{CameraIntrinsics, RansacParams};
use crate::posestage::PoseStageParams;
use std::boxed::Box;
use std::vec;
use std::vec::Vec;

/// Test scene: 128 x 96 image whose R and G encode the pixel's column and row (so a fake
/// net can tell, from its input alone, where a pixel came from), B a checkerboard of 8 px
/// squares (contours), and a textured plane (model z = 0, |x|, |y| <= 60 mm) at a known pose.
const W: usize = 128;
const H: usize = 96;
const CAM: CameraIntrinsics = CameraIntrinsics::new(200.0, 200.0, 64.0, 48.0);

fn pose_truth() -> ([[f64; 3]; 3], [f64; 3]) {
    // Rotation about x by 20 degrees, then about y by -15 degrees.
    let (a, b) = (20f64.to_radians(), (-15f64).to_radians());
    let rx = [
        [1.0, 0.0, 0.0],
        [0.0, a.cos(), -a.sin()],
        [0.0, a.sin(), a.cos()],
    ];
    let ry = [
        [b.cos(), 0.0, b.sin()],
        [0.0, 1.0, 0.0],
        [-b.sin(), 0.0, b.cos()],
    ];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = (0..3).map(|k| ry[i][k] * rx[k][j]).sum();
        }
    }
    (r, [5.0, -3.0, 500.0])
}

/// Model point (x, y, 0) of the plane seen at image point (u, v), if the ray hits it inside
/// the plane's extent.
fn plane_point(u: f64, v: f64) -> Option<[f64; 3]> {
    let (r, t) = pose_truth();
    // Ray d = K^-1 (u, v, 1); plane: n . X = n . t with n = R e_z (camera frame).
    let d = [(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, 1.0];
    let n = [r[0][2], r[1][2], r[2][2]];
    let nd: f64 = (0..3).map(|i| n[i] * d[i]).sum();
    let nt: f64 = (0..3).map(|i| n[i] * t[i]).sum();
    let s = nt / nd;
    let x = [d[0] * s - t[0], d[1] * s - t[1], d[2] * s - t[2]];
    // Model = R^T (X - t).
    let m = [0, 1, 2].map(|j| (0..3).map(|i| r[i][j] * x[i]).sum::<f64>());
    (m[0].abs() <= 60.0 && m[1].abs() <= 60.0).then_some(m)
}

fn image() -> Vec<u8> {
    let mut img = vec![0u8; W * H * 3];
    for y in 0..H {
        for x in 0..W {
            let i = (y * W + x) * 3;
            img[i] = x as u8;
            img[i + 1] = y as u8;
            img[i + 2] = if (x / 8 + y / 8) % 2 == 0 { 0 } else { 255 };
        }
    }
    img
}

fn spec() -> ColorCodeSpec {
    ColorCodeSpec {
        mode: ColorCodeMode::Anisotropic,
        r_sym: IDENTITY,
        box_min: [-60.0, -60.0, -1.0],
        box_size: [120.0, 120.0, 2.0],
        sym_axes: [false; 3],
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct FakeError(NetworkErrorKind);
impl fmt::Display for FakeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "fake net failed: {:?}", self.0)
    }
}
impl NetworkError for FakeError {
    fn kind(&self) -> NetworkErrorKind {
        self.0
    }
}

/// Segmentation stand-in: object logit +10 where the pixel (read back from R, G) sees the
/// plane, -10 elsewhere; extra classes always -10. `fail` makes it report an error.
struct FakeSeg {
    k: usize,
    fail: Option<NetworkErrorKind>,
    calls: usize,
    /// Also answer class 1 on a small square away from the plane (a false second region).
    blob: bool,
}
impl Network for FakeSeg {
    type Error = FakeError;
    fn input_shape(&self) -> TensorShape {
        TensorShape::nchw(1, 4, H / 2, W / 2)
    }
    fn output_shape(&self) -> TensorShape {
        TensorShape::nchw(1, self.k + 1, H / 2, W / 2)
    }
    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), FakeError> {
        self.calls += 1;
        if let Some(k) = self.fail {
            return Err(FakeError(k));
        }
        let n = (W / 2) * (H / 2);
        for i in 0..n {
            // The 2 x 2 mean of R (= column index) is the block centre's pixel index;
            // + 0.5 gives its continuous coordinate (pixel centres at +0.5).
            let u = (f64::from(input[i]) + 1.0) * 127.5 + 0.5;
            let v = (f64::from(input[n + i]) + 1.0) * 127.5 + 0.5;
            let blob = self.blob && u < 12.0 && v < 12.0;
            let on = plane_point(u, v).is_some() || blob;
            output[i] = 0.0;
            for c in 1..=self.k {
                output[c * n + i] = if c == 1 && on { 10.0 } else { -10.0 };
            }
        }
        Ok(())
    }
}

/// Colour-code stand-in: reads each crop pixel's image position from the cropped R, G and
/// answers the exact colour code of the plane point seen there (symmetry code 1 on the
/// plane, 0 off it).
struct FakeCc {
    s: usize,
    channels: usize,
}
impl Network for FakeCc {
    type Error = FakeError;
    fn input_shape(&self) -> TensorShape {
        TensorShape::nchw(1, self.channels, self.s, self.s)
    }
    fn output_shape(&self) -> TensorShape {
        TensorShape::nchw(1, 6, self.s, self.s)
    }
    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<(), FakeError> {
        let n = self.s * self.s;
        let sp = spec();
        for i in 0..n {
            let r = f64::from(input[i]);
            let g = f64::from(input[n + i]);
            // Padding is 0 in every channel (RGB 0 = mid grey): treat exact zeros as off.
            let hit = if r == 0.0 && g == 0.0 {
                None
            } else {
                plane_point((r + 1.0) * 127.5 + 0.5, (g + 1.0) * 127.5 + 0.5)
            };
            match hit {
                Some(m) => {
                    let c = sp.encode([m[0] as f32, m[1] as f32, m[2] as f32]);
                    for a in 0..3 {
                        output[a * n + i] = c.code[a];
                        output[(3 + a) * n + i] = 1.0;
                    }
                }
                None => {
                    for a in 0..6 {
                        output[a * n + i] = 0.0;
                    }
                }
            }
        }
        Ok(())
    }
}

fn config(k: usize) -> EstimatorConfig {
    let mut objects = heapless::Vec::new();
    for c in 1..=k {
        objects
            .push(ObjectConfig {
                obj_id: 10 + c as u32,
                class_index: c,
                colorcode: spec(),
            })
            .unwrap();
    }
    EstimatorConfig {
        image_width: W,
        image_height: H,
        seg_downscale: 2,
        crop_size: 64,
        point_budget: 512,
        contour: ContourParams::default(),
        mask: MaskParams::default(),
        ransac: RansacParams::default(),
        pose: crate::posestage::PoseStageParams::default(),
        max_instances_per_object: 0,
        objects,
    }
}

struct Bufs {
    contour: Vec<u8>,
    seg_input: Vec<f32>,
    seg_output: Vec<f32>,
    probabilities: Vec<f32>,
    mask_scratch: Vec<u8>,
    cc_input: Vec<f32>,
    crop_contour: Vec<u8>,
    cc_output: Vec<f32>,
    points: Box<PointBuffers<512>>,
}

impl Bufs {
    fn new(l: &WorkspaceLayout) -> Self {
        Self {
            contour: vec![0; l.contour],
            seg_input: vec![0.0; l.seg_input],
            seg_output: vec![0.0; l.seg_output],
            probabilities: vec![0.0; l.probabilities],
            mask_scratch: vec![0; l.mask_scratch],
            cc_input: vec![0.0; l.cc_input],
            crop_contour: vec![0; l.crop_contour],
            cc_output: vec![0.0; l.cc_output],
            points: Box::new(PointBuffers::new()),
        }
    }
    fn ws(&mut self) -> Workspace<'_, 512> {
        Workspace {
            contour: &mut self.contour,
            seg_input: &mut self.seg_input,
            seg_output: &mut self.seg_output,
            probabilities: &mut self.probabilities,
            mask_scratch: &mut self.mask_scratch,
            cc_input: &mut self.cc_input,
            crop_contour: &mut self.crop_contour,
            cc_output: &mut self.cc_output,
            points: &mut self.points,
            surfaces: &[],
        }
    }
}

/// A clock that advances 1000 ns per reading.
struct TickClock(u64);
impl Clock for TickClock {
    fn now_ns(&mut self) -> u64 {
        self.0 += 1000;
        self.0
    }
}

fn estimator(k: usize) -> Estimator<FakeSeg, FakeCc> {
    let cfg = config(k);
    Estimator::new(
        FakeSeg {
            k,
            fail: None,
            calls: 0,
            blob: false,
        },
        FakeCc {
            s: 64,
            channels: cfg.cc_input_channels(),
        },
        cfg,
    )
    .expect("valid configuration")
}

fn rot_err_deg(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
    // angle of A B^T
    let mut tr = 0.0;
    for i in 0..3 {
        for k in 0..3 {
            tr += a[i][k] * b[i][k];
        }
    }
    (((tr - 1.0) / 2.0).clamp(-1.0, 1.0)).acos().to_degrees()
}

/// A surface table of the test plane (z = 0, |x|, |y| <= 60 mm) over `spec()`'s box.
fn plane_table(g: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let mut pts = Vec::new();
    for z in 0..g {
        for y in 0..g {
            for x in 0..g {
                let _ = z;
                let c = |v: usize| (-60.0 + (v as f32 + 0.5) * 120.0 / g as f32).clamp(-60.0, 60.0);
                pts.push([c(x), c(y), 0.0]);
            }
        }
    }
    let normals = vec![[0.0, 0.0, 1.0]; pts.len()];
    (pts, normals)
}

#[test]
fn surface_table_setting_gives_the_pose_stage_functions_pose_and_checks_the_table() {
    use crate::posestage::{PointSelection, SurfaceTable, sample_codes, solve_pose};
    let img = image();
    let rgb = Rgb8View::packed(&img, W, H).unwrap();
    let mut cfg = config(2);
    cfg.pose = PoseStageParams {
        points: PointSelection::ContourAndInterior,
        interior_margin: 2,
        code_window_radius: 2,
        threshold_crop_px: 2.0,
        rescale_codes: true,
        surface_grid: 16,
    };
    let seg = FakeSeg {
        k: 2,
        fail: None,
        calls: 0,
        blob: false,
    };
    let cc = FakeCc {
        s: 64,
        channels: cfg.cc_input_channels(),
    };
    let mut est = Estimator::new(seg, cc, cfg.clone()).expect("valid");
    let (p16, n16) = plane_table(16);
    let t16 = SurfaceTable::new([-60.0, -60.0, -1.0], [120.0, 120.0, 2.0], 16, &p16, &n16)
        .expect("table");
    let tables = [Some(t16), Some(t16)];
    let mut bufs = Bufs::new(&est.layout());
    let mut ws = bufs.ws();
    ws.surfaces = &tables;
    let whole = est
        .frame(&rgb, &CAM, None, &mut ws, &mut NullClock)
        .expect("frame runs");
    assert_eq!(whole.detections.len(), 1, "{:?}", whole.detections);
    let d = whole.detections[0];
    let p = d.pose.expect("a pose");
    let (_, tt) = pose_truth();
    let te = (0..3)
        .map(|i| (p.translation_mm[i] - tt[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(te < 2.0, "translation error {te} mm");

    // The same crop through the pose stage's functions (what pose-bench calls): same bits.
    let found = est
        .find_instances(&rgb, None, &mut ws, &mut NullClock, &mut NoObserver)
        .expect("stages 1-4");
    let (frame, mut iws) = ws.split();
    let mut t = StageTimings::default();
    let inst = found.instances[0];
    let transform = est
        .crop_instance(&rgb, &frame, &inst, &mut iws, &mut NullClock, &mut t)
        .expect("crop");
    let again = estimate_instance::<(), _, 512, _, _>(
        &mut FakeCc {
            s: 64,
            channels: cfg.cc_input_channels(),
        },
        &cfg,
        &inst,
        &transform,
        &mut iws,
        &CAM,
        &mut NullClock,
        &mut NoObserver,
        &mut t,
    )
    .expect("stages 6-8");
    assert_eq!(again, d);
    let s = cfg.crop_size;
    let out = PlanarF32View::packed(iws.cc_output, 6, s, s).unwrap();
    let contour = crate::image::GrayView::packed(iws.crop_contour, s, s).unwrap();
    let mut pts = Box::new(PointBuffers::<512>::new());
    let spec = cfg.objects[0].colorcode;
    let n = sample_codes(&out, &contour, &transform, &spec, &cfg.pose, &mut pts).unwrap();
    assert_eq!(n, d.points);
    let (bench, flips) = solve_pose(
        &spec,
        &cfg.pose,
        &mut pts,
        n,
        &CAM,
        &cfg.ransac,
        &transform,
        Some(&t16),
    );
    let bench = bench.expect("a pose");
    assert_eq!(flips, d.sign_flips);
    for i in 0..3 {
        assert_eq!(
            bench.translation_mm[i].to_bits(),
            p.translation_mm[i].to_bits()
        );
        for j in 0..3 {
            assert_eq!(bench.rotation[i][j].to_bits(), p.rotation[i][j].to_bits());
        }
    }
    // A table of the plane moved by 0.5 mm gives another pose: the table is used.
    let shifted: Vec<[f32; 3]> = p16.iter().map(|q| [q[0], q[1], 0.5]).collect();
    let t_shifted = SurfaceTable::new(
        [-60.0, -60.0, -1.0],
        [120.0, 120.0, 2.0],
        16,
        &shifted,
        &n16,
    )
    .expect("table");
    let n = sample_codes(&out, &contour, &transform, &spec, &cfg.pose, &mut pts).unwrap();
    let (moved, _) = solve_pose(
        &spec,
        &cfg.pose,
        &mut pts,
        n,
        &CAM,
        &cfg.ransac,
        &transform,
        Some(&t_shifted),
    );
    assert_ne!(moved.expect("a pose").translation_mm, p.translation_mm);

    // No table, or one of another size: typed errors before the net runs.
    let (p8, n8) = plane_table(8);
    let t8 =
        SurfaceTable::new([-60.0, -60.0, -1.0], [120.0, 120.0, 2.0], 8, &p8, &n8).expect("table");
    for (surfaces, side) in [(&[][..], None), (&[Some(t8), Some(t8)][..], Some(8))] {
        iws.surfaces = surfaces;
        let e = estimate_instance::<(), _, 512, _, _>(
            &mut FakeCc {
                s: 64,
                channels: cfg.cc_input_channels(),
            },
            &cfg,
            &inst,
            &transform,
            &mut iws,
            &CAM,
            &mut NullClock,
            &mut NoObserver,
            &mut t,
        );
        assert!(
            matches!(
                e,
                Err(EstimatorError::SurfaceTable {
                    obj_id: 11,
                    expected_side: 16,
                    side: s
                }) if s == side
            ),
            "{e:?}"
        );
    }
}

#[test]
fn synthetic_plane_pose_is_recovered() {
    let img = image();
    let rgb = Rgb8View::packed(&img, W, H).unwrap();
    let mut est = estimator(2);
    let mut bufs = Bufs::new(&est.layout());
    let mut clock = TickClock(0);
    let r = est
        .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut clock)
        .expect("frame runs");
    // Object 11 is the plane; object 12 (class 2) never reaches 0.9: absent.
    assert_eq!(r.absent.as_slice(), &[12]);
    assert_eq!(r.detections.len(), 1, "{:?}", r.detections);
    let d = &r.detections[0];
    assert_eq!(d.obj_id, 11);
    assert!(d.points >= 50, "only {} points", d.points);
    let p = d.pose.expect("a pose");
    let (rt, tt) = pose_truth();
    let re = rot_err_deg(&p.rotation, &rt);
    let te = (0..3)
        .map(|i| (p.translation_mm[i] - tt[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(re < 0.2, "rotation error {re} deg");
    assert!(te < 1.0, "translation error {te} mm");
    assert!(p.rms_px < 0.1, "rms {}", p.rms_px);
    assert!(d.score() > 0.9);
    // Every stage was timed by the caller's clock.
    for s in Stage::ALL {
        assert!(r.timings.get(s) > 0, "{:?} not timed", s);
    }
    // Same input, same bits.
    let again = est
        .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut NullClock)
        .expect("frame runs");
    assert_eq!(again.detections[0].pose, d.pose);
    assert_eq!(again.timings, StageTimings::default());
}

#[test]
fn selecting_objects_and_unknown_ids() {
    let img = image();
    let rgb = Rgb8View::packed(&img, W, H).unwrap();
    let mut est = estimator(2);
    let mut bufs = Bufs::new(&est.layout());
    let r = est
        .frame(&rgb, &CAM, Some(&[12]), &mut bufs.ws(), &mut NullClock)
        .expect("runs");
    assert!(r.detections.is_empty());
    assert_eq!(r.absent.as_slice(), &[12]);
    let e = est
        .frame(&rgb, &CAM, Some(&[99]), &mut bufs.ws(), &mut NullClock)
        .expect_err("unknown id");
    assert!(matches!(e, EstimatorError::UnknownObject(99)));
}

#[test]
fn bad_inputs_are_typed_errors() {
    let img = image();
    let mut est = estimator(1);
    let mut bufs = Bufs::new(&est.layout());
    // Image of another size.
    let small = Rgb8View::packed(&img[..64 * 48 * 3], 64, 48).unwrap();
    let e = est
        .frame(&small, &CAM, None, &mut bufs.ws(), &mut NullClock)
        .expect_err("size");
    assert!(matches!(
        e,
        EstimatorError::ImageSize {
            expected: (128, 96),
            actual: (64, 48)
        }
    ));
    // Workspace buffer too short.
    bufs.cc_output.pop();
    let rgb = Rgb8View::packed(&img, W, H).unwrap();
    let e = est
        .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut NullClock)
        .expect_err("workspace");
    assert!(matches!(
        e,
        EstimatorError::Workspace(WorkspaceError {
            buffer: "cc_output",
            ..
        })
    ));
    // A net of the wrong shape is refused at construction.
    let cfg = config(1);
    let e = Estimator::new(
        FakeSeg {
            k: 2,
            fail: None,
            calls: 0,
            blob: false,
        },
        FakeCc { s: 64, channels: 5 },
        cfg,
    )
    .err()
    .expect("seg output has 3 channels, config needs 2");
    assert!(matches!(
        e,
        EstimatorError::NetShape {
            net: NetKind::Segmentation,
            which: "output",
            ..
        }
    ));
}

#[test]
fn net_errors_keep_their_kind() {
    let img = image();
    let rgb = Rgb8View::packed(&img, W, H).unwrap();
    let cfg = config(1);
    let mut est = Estimator::new(
        FakeSeg {
            k: 1,
            fail: Some(NetworkErrorKind::NonFinite),
            calls: 0,
            blob: false,
        },
        FakeCc { s: 64, channels: 5 },
        cfg,
    )
    .expect("valid");
    let mut bufs = Bufs::new(&est.layout());
    let e = est
        .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut NullClock)
        .expect_err("seg fails");
    assert_eq!(e.network_kind(), Some(NetworkErrorKind::NonFinite));
    assert!(matches!(e, EstimatorError::Segmentation(_)));
}

#[test]
fn instance_limit_drops_the_smaller_region() {
    let img = image();
    let rgb = Rgb8View::packed(&img, W, H).unwrap();
    for (limit, want) in [(0usize, 2usize), (1, 1)] {
        let mut cfg = config(2);
        cfg.max_instances_per_object = limit;
        let cc = FakeCc {
            s: 64,
            channels: cfg.cc_input_channels(),
        };
        let seg = FakeSeg {
            k: 2,
            fail: None,
            calls: 0,
            blob: true,
        };
        let mut est = Estimator::new(seg, cc, cfg).expect("valid");
        let mut bufs = Bufs::new(&est.layout());
        let r = est
            .frame(&rgb, &CAM, Some(&[11]), &mut bufs.ws(), &mut NullClock)
            .expect("runs");
        assert_eq!(
            r.detections.len(),
            want,
            "limit {limit}: {:?}",
            r.detections
        );
        assert_eq!(r.dropped_instances, 2 - want);
        // the plane (the larger region) is always kept, and keeps its pose
        let plane = r
            .detections
            .iter()
            .find(|d| d.bbox.x1 > 40)
            .expect("plane kept");
        assert!(plane.pose.is_ok());
    }
}

/// One instance's own buffers (cc input, crop contour, cc output, points).
type Owned = (Vec<f32>, Vec<u8>, Vec<f32>, Box<PointBuffers<512>>);

/// Buffers of `l`'s lengths for one instance.
fn owned(l: &WorkspaceLayout) -> Owned {
    (
        vec![0.0; l.cc_input],
        vec![0; l.crop_contour],
        vec![0.0; l.cc_output],
        Box::new(PointBuffers::new()),
    )
}

/// The core's view of an instance's own buffers (no surface tables).
fn owned_workspace(b: &mut Owned) -> InstanceWorkspace<'_, 512> {
    InstanceWorkspace {
        cc_input: &mut b.0,
        crop_contour: &mut b.1,
        cc_output: &mut b.2,
        points: &mut b.3,
        surfaces: &[],
    }
}

/// A colour-code stand-in for `cfg`'s crops.
fn fake_cc(cfg: &EstimatorConfig) -> FakeCc {
    FakeCc {
        s: 64,
        channels: cfg.cc_input_channels(),
    }
}

/// Two objects (`config(2)`): the plane and a false second region of object 1 (two instances).
fn plane_and_blob_estimator(cfg: &EstimatorConfig) -> Estimator<FakeSeg, FakeCc> {
    let seg = FakeSeg {
        k: 2,
        fail: None,
        calls: 0,
        blob: true,
    };
    Estimator::new(seg, fake_cc(cfg), cfg.clone()).expect("valid")
}

/// The split API (what a caller with several threads runs): stages 1-4 once, every crop into
/// its own buffers, then the instances in reverse order on a second net: the same
/// detections, bit for bit and in the same order, as `frame`.
#[test]
fn instances_run_apart_and_out_of_order_match_the_frame() {
    let img = image();
    let rgb = Rgb8View::packed(&img, W, H).unwrap();
    let cfg = config(2);
    let mut other_cc = fake_cc(&cfg);
    let mut est = plane_and_blob_estimator(&cfg);
    let mut bufs = Bufs::new(&est.layout());
    let whole = est
        .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut NullClock)
        .expect("runs");
    assert_eq!(whole.detections.len(), 2, "{:?}", whole.detections);

    let mut ws = bufs.ws();
    let found = est
        .find_instances(&rgb, None, &mut ws, &mut NullClock, &mut NoObserver)
        .expect("stages 1-4 run");
    assert_eq!(found.instances.len(), 2);
    assert!(found.result.detections.is_empty());
    assert_eq!(found.result.absent, whole.absent);
    let l = est.layout();
    let mut own: Vec<Owned> = (0..2).map(|_| owned(&l)).collect();
    let (frame, _) = ws.split();
    let mut transforms = Vec::new();
    let mut t = StageTimings::default();
    for (inst, b) in found.instances.iter().zip(own.iter_mut()) {
        let mut iws = owned_workspace(b);
        transforms.push(
            est.crop_instance(&rgb, &frame, inst, &mut iws, &mut NullClock, &mut t)
                .expect("crop"),
        );
    }
    let mut dets = [None, None];
    for i in [1, 0] {
        let b = &mut own[i];
        let mut iws = owned_workspace(b);
        dets[i] = Some(
            estimate_instance::<(), _, 512, _, _>(
                &mut other_cc,
                &cfg,
                &found.instances[i],
                &transforms[i],
                &mut iws,
                &CAM,
                &mut NullClock,
                &mut NoObserver,
                &mut t,
            )
            .expect("stages 6-8 run"),
        );
    }
    for (a, b) in whole.detections.iter().zip(dets.iter()) {
        assert_eq!(Some(*a), *b);
        // (the blob has too few points for a pose; the plane has one)
        if let (Ok(pa), Some(Ok(pb))) = (a.pose, b.map(|d| d.pose)) {
            for i in 0..3 {
                assert_eq!(
                    pa.translation_mm[i].to_bits(),
                    pb.translation_mm[i].to_bits()
                );
            }
        }
    }
    assert_eq!(
        whole.detections.iter().filter(|d| d.pose.is_ok()).count(),
        1,
        "the plane has a pose"
    );

    // An instance of an object the configuration lacks, or buffers of the wrong size: typed
    // errors, no panic.
    let b = &mut own[0];
    let mut iws = owned_workspace(b);
    let mut bad = found.instances[0];
    bad.object = 7;
    let e = estimate_instance::<(), _, 512, _, _>(
        &mut other_cc,
        &cfg,
        &bad,
        &transforms[0],
        &mut iws,
        &CAM,
        &mut NullClock,
        &mut NoObserver,
        &mut t,
    );
    assert!(matches!(e, Err(EstimatorError::InstanceObject(7))), "{e:?}");
    let e = est.crop_instance(&rgb, &frame, &bad, &mut iws, &mut NullClock, &mut t);
    assert!(matches!(e, Err(EstimatorError::InstanceObject(7))), "{e:?}");
    let mut short = vec![0.0f32; l.cc_output - 1];
    let mut iws = InstanceWorkspace {
        cc_input: &mut b.0,
        crop_contour: &mut b.1,
        cc_output: &mut short,
        points: &mut b.3,
        surfaces: &[],
    };
    let e = estimate_instance::<(), _, 512, _, _>(
        &mut other_cc,
        &cfg,
        &found.instances[0],
        &transforms[0],
        &mut iws,
        &CAM,
        &mut NullClock,
        &mut NoObserver,
        &mut t,
    );
    assert!(
        matches!(
            e,
            Err(EstimatorError::Workspace(WorkspaceError {
                buffer: "cc_output",
                ..
            }))
        ),
        "{e:?}"
    );
}

/// An [`InstanceRunner`] as a thread pool behaves: buffers of its own per slot, every instance
/// run at `collect` (in reverse order, with a net of its own), outcomes reported in slot order;
/// `lose` reports that slot as lost by its thread.
struct DeferredRunner {
    bufs: Vec<Owned>,
    jobs: Vec<CroppedInstance>,
    cc: FakeCc,
    lose: Option<usize>,
    began: Vec<usize>,
}

impl DeferredRunner {
    fn new(l: &WorkspaceLayout, cfg: &EstimatorConfig, lose: Option<usize>) -> Self {
        Self {
            bufs: (0..MAX_DETECTIONS).map(|_| owned(l)).collect(),
            jobs: Vec::new(),
            cc: fake_cc(cfg),
            lose,
            began: Vec::new(),
        }
    }
}

impl InstanceRunner<FakeCc, 512> for DeferredRunner {
    fn begin(&mut self, count: usize) {
        self.began.push(count);
        self.jobs.clear();
    }

    fn workspace(&mut self, slot: usize) -> InstanceWorkspace<'_, 512> {
        owned_workspace(&mut self.bufs[slot])
    }

    fn submit<C: Clock, O: StageObserver>(
        &mut self,
        _cc: &mut FakeCc,
        _config: &EstimatorConfig,
        _clock: &mut C,
        _observer: &mut O,
        job: CroppedInstance,
    ) -> bool {
        self.jobs.push(job);
        true
    }

    fn collect<C: Clock, F: FnMut(InstanceOutcome<FakeError>)>(
        &mut self,
        _cc: &mut FakeCc,
        config: &EstimatorConfig,
        clock: &mut C,
        mut out: F,
    ) {
        let mut outcomes: Vec<InstanceOutcome<FakeError>> = Vec::new();
        for job in self.jobs.iter().rev() {
            let b = &mut self.bufs[job.slot];
            let mut iws = owned_workspace(b);
            let mut timings = job.timings;
            let result = if self.lose == Some(job.slot) {
                Err(EstimatorError::InstanceThread(
                    InstanceThreadFault::Panicked,
                ))
            } else {
                estimate_instance::<core::convert::Infallible, _, 512, _, _>(
                    &mut self.cc,
                    config,
                    &job.instance,
                    &job.transform,
                    &mut iws,
                    &job.camera,
                    clock,
                    &mut NoObserver,
                    &mut timings,
                )
            };
            outcomes.push(InstanceOutcome {
                slot: job.slot,
                result,
                timings,
            });
        }
        outcomes.sort_by_key(|o| o.slot);
        for o in outcomes {
            out(o);
        }
    }
}

#[test]
fn a_frame_through_a_deferring_runner_is_the_serial_frame() {
    let img = image();
    let rgb = Rgb8View::packed(&img, W, H).unwrap();
    let cfg = config(2);
    let mut est = plane_and_blob_estimator(&cfg);
    let mut bufs = Bufs::new(&est.layout());
    let serial = est
        .frame(&rgb, &CAM, None, &mut bufs.ws(), &mut TickClock(0))
        .expect("runs");
    assert_eq!(serial.detections.len(), 2);
    let mut runner = DeferredRunner::new(&est.layout(), &cfg, None);
    let deferred = est
        .frame_with(
            &rgb,
            &CAM,
            None,
            &mut bufs.ws(),
            &mut TickClock(0),
            &mut NoObserver,
            &mut runner,
        )
        .expect("runs");
    assert_eq!(runner.began, [2]);
    // the same detections, bit for bit (PartialEq on f64 fields; the plane's pose compared by bits)
    assert_eq!(deferred.detections, serial.detections);
    assert_eq!(deferred.absent, serial.absent);
    let bits = |r: &FrameResult| -> Vec<u64> {
        r.detections
            .iter()
            .filter_map(|d| d.pose.ok())
            .flat_map(|p| p.translation_mm.map(f64::to_bits))
            .collect()
    };
    assert_eq!(bits(&deferred), bits(&serial));
    assert_eq!(bits(&serial).len(), 3, "the plane has a pose");
    // every instance stage timed once per detection, whichever runner ran it
    for stage in [Stage::Crop, Stage::ColorCode, Stage::Sampling, Stage::Pose] {
        assert!(deferred.timings.get(stage) > 0, "{stage:?}");
    }

    // An instance its thread lost is the frame's error, typed, with the runner's fault.
    let mut losing = DeferredRunner::new(&est.layout(), &cfg, Some(1));
    let e = est.frame_with(
        &rgb,
        &CAM,
        None,
        &mut bufs.ws(),
        &mut NullClock,
        &mut NoObserver,
        &mut losing,
    );
    assert!(
        matches!(
            e,
            Err(EstimatorError::InstanceThread(
                InstanceThreadFault::Panicked
            ))
        ),
        "{e:?}"
    );
}

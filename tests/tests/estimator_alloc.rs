//! The core's part of a frame allocates nothing: a counting global allocator sees zero
//! allocations (on this thread) while `Estimator::frame` runs every stage (contours, seg input,
//! mask, crop, sampling, decode, RANSAC-EPnP) with two allocation-free stand-in nets.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use sccn_core::colorcode::{ColorCodeMode, ColorCodeSpec, IDENTITY};
use sccn_core::contour::ContourParams;
use sccn_core::estimator::{
    Estimator, EstimatorConfig, NullClock, ObjectConfig, PointBuffers, Workspace,
};
use sccn_core::image::Rgb8View;
use sccn_core::mask::MaskParams;
use sccn_core::network::{Network, NetworkError, NetworkErrorKind, TensorShape};
use sccn_core::pnp::{CameraIntrinsics, RansacParams};
use sccn_tests::counting_alloc::{CountingAllocator, count};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const W: usize = 128;
const H: usize = 96;
const S: usize = 64;
const N: usize = 256;

#[derive(Debug)]
struct NoError;
impl std::fmt::Display for NoError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("never")
    }
}
impl NetworkError for NoError {
    fn kind(&self) -> NetworkErrorKind {
        NetworkErrorKind::Other
    }
}

/// Object logit +10 in net px 10..50 x 8..40 (image px 20..100 x 16..80), -10 elsewhere.
struct Seg;
impl Network for Seg {
    type Error = NoError;
    fn input_shape(&self) -> TensorShape {
        TensorShape::nchw(1, 4, H / 2, W / 2)
    }
    fn output_shape(&self) -> TensorShape {
        TensorShape::nchw(1, 2, H / 2, W / 2)
    }
    fn run(&mut self, _input: &[f32], output: &mut [f32]) -> Result<(), NoError> {
        let (w, h) = (W / 2, H / 2);
        for y in 0..h {
            for x in 0..w {
                output[y * w + x] = 0.0;
                let on = (10..50).contains(&x) && (8..40).contains(&y);
                output[w * h + y * w + x] = if on { 10.0 } else { -10.0 };
            }
        }
        Ok(())
    }
}

/// Colour code = a smooth function of the crop pixel (a tilted plane), symmetry 1 everywhere.
struct Cc;
impl Network for Cc {
    type Error = NoError;
    fn input_shape(&self) -> TensorShape {
        TensorShape::nchw(1, 5, S, S)
    }
    fn output_shape(&self) -> TensorShape {
        TensorShape::nchw(1, 6, S, S)
    }
    fn run(&mut self, _input: &[f32], output: &mut [f32]) -> Result<(), NoError> {
        let n = S * S;
        for y in 0..S {
            for x in 0..S {
                let i = y * S + x;
                output[i] = x as f32 / S as f32;
                output[n + i] = y as f32 / S as f32;
                output[2 * n + i] = 0.5 + 0.2 * (x as f32 - y as f32) / S as f32;
                for c in 3..6 {
                    output[c * n + i] = 1.0;
                }
            }
        }
        Ok(())
    }
}

#[test]
fn a_frame_allocates_nothing() {
    frame_allocations(sccn_core::posestage::PoseStageParams::default(), &[]);
}

/// A surface table of the sphere of radius 40 mm about the box centre, `g` cells per axis.
fn sphere_table(g: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let (mut pts, mut nrm) = (Vec::new(), Vec::new());
    for z in 0..g {
        for y in 0..g {
            for x in 0..g {
                let c = [x, y, z].map(|v| -50.0 + (v as f32 + 0.5) * 100.0 / g as f32);
                let l = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
                let u = c.map(|v| v / l);
                pts.push(u.map(|v| 40.0 * v));
                nrm.push(u);
            }
        }
    }
    (pts, nrm)
}

#[test]
fn a_frame_with_the_surface_table_and_the_code_rescale_allocates_nothing() {
    use sccn_core::posestage::{PointSelection, PoseStageParams, SurfaceTable};
    let (p, n) = sphere_table(16);
    let t = SurfaceTable::new([-50.0; 3], [100.0; 3], 16, &p, &n).expect("table");
    let params = PoseStageParams {
        points: PointSelection::ContourAndInterior,
        interior_margin: 2,
        code_window_radius: 2,
        threshold_crop_px: 2.0,
        rescale_codes: true,
        surface_grid: 16,
    };
    frame_allocations(params, &[Some(t)]);
}

fn frame_allocations(
    pose: sccn_core::posestage::PoseStageParams,
    surfaces: &[Option<sccn_core::posestage::SurfaceTable<'_>>],
) {
    let mut rgb = vec![0u8; W * H * 3];
    for y in 0..H {
        for x in 0..W {
            rgb[(y * W + x) * 3 + 2] = if (x / 8 + y / 8) % 2 == 0 { 0 } else { 255 };
        }
    }
    let mut objects = heapless::Vec::new();
    objects
        .push(ObjectConfig {
            obj_id: 1,
            class_index: 1,
            colorcode: ColorCodeSpec {
                mode: ColorCodeMode::Anisotropic,
                r_sym: IDENTITY,
                box_min: [-50.0; 3],
                box_size: [100.0; 3],
                sym_axes: [false; 3],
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
        ransac: RansacParams::default(),
        pose,
        max_instances_per_object: 0,
        objects,
    };
    let mut est = Estimator::new(Seg, Cc, config).expect("valid");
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
        surfaces,
    };
    // The counter works: a Vec allocation is seen.
    let (_v, n) = count(|| vec![1u8; 10]);
    assert!(n >= 1, "counting allocator not active");
    let (r, allocations) = count(|| est.frame(&view, &camera, None, &mut ws, &mut NullClock));
    let r = r.expect("frame runs");
    // The stages really ran: one detection with sampled points went to the pose stage.
    assert_eq!(r.detections.len(), 1, "{r:?}");
    assert!(r.detections[0].points > 20, "{:?}", r.detections[0]);
    assert!(r.contour_pixels > 0);
    assert_eq!(allocations, 0, "the core allocated {allocations} times");
}

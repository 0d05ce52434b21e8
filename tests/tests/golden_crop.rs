//! The crop stage (core::crop, SPEC 4) on a synthetic image, contour map and probability planes
//! (full and half resolution): known features land where expected, bad inputs are errors, and
//! golden hashes after checking every output value against a slow reference written from the
//! formulas of the module doc. Hashes cover the f32 tensor bits (little-endian), the contour crop
//! and the RGB8 crop.
#![allow(clippy::expect_used)]

use sccn_core::crop::{CropError, CropParams, CropSources, CropTransform, crop_for_colorcode};
use sccn_core::image::{GrayView, GrayViewMut, PlanarF32View, PlanarF32ViewMut, Rgb8View};
use sccn_core::mask::ObjectBox;
use sha2::{Digest, Sha256};

struct Scene {
    w: usize,
    h: usize,
    rgb: Vec<u8>,
    contour: Vec<u8>,
    prob: Vec<f32>,
    d: usize,
}

fn scene(w: usize, h: usize, d: usize) -> Scene {
    let mut rgb = vec![0u8; w * h * 3];
    let mut contour = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) * 3;
            rgb[i] = (x % 256) as u8;
            rgb[i + 1] = (y % 256) as u8;
            rgb[i + 2] = ((x * 7 + y * 13) % 251) as u8;
            contour[y * w + x] = u8::from((x + 2 * y) % 11 == 0);
        }
    }
    let (pw, ph) = (w.div_ceil(d), h.div_ceil(d));
    let mut prob = vec![0f32; 3 * pw * ph];
    for y in 0..ph {
        for x in 0..pw {
            let a = libm::sinf(x as f32 * 0.05) * 0.5 + 0.5;
            let b = libm::cosf(y as f32 * 0.07) * 0.5 + 0.5;
            prob[y * pw + x] = 1.0 - a * b;
            prob[pw * ph + y * pw + x] = a * b;
            prob[2 * pw * ph + y * pw + x] = 0.25;
        }
    }
    Scene {
        w,
        h,
        rgb,
        contour,
        prob,
        d,
    }
}

struct Out {
    tensor: Vec<f32>,
    contour: Vec<u8>,
    rgb: Vec<u8>,
    t: CropTransform,
}

fn do_crop(sc: &Scene, bbox: ObjectBox, size: usize, objects: &[usize]) -> Out {
    let ch = 5 + objects.len();
    let mut tensor = vec![f32::NAN; ch * size * size];
    let mut contour = vec![9u8; size * size];
    let mut rgb = vec![9u8; size * size * 3];
    let src = CropSources {
        rgb: Rgb8View::packed(&sc.rgb, sc.w, sc.h).expect("rgb"),
        contour: GrayView::packed(&sc.contour, sc.w, sc.h).expect("contour"),
        probabilities: PlanarF32View::packed(&sc.prob, 3, sc.w.div_ceil(sc.d), sc.h.div_ceil(sc.d))
            .expect("prob"),
        prob_downscale: sc.d,
        target: 1,
        objects,
    };
    let mut tv = PlanarF32ViewMut::packed(&mut tensor, ch, size, size).expect("tensor");
    let mut cv = GrayViewMut::packed(&mut contour, size, size).expect("c");
    let t = crop_for_colorcode(
        &src,
        &bbox,
        &CropParams { size },
        &mut tv,
        Some(&mut cv),
        Some(&mut rgb),
    )
    .expect("crop");
    Out {
        tensor,
        contour,
        rgb,
        t,
    }
}

/// Slow reference: written from the module doc's formulas, per pixel, no shared helpers.
fn reference(sc: &Scene, bbox: ObjectBox, size: usize, objects: &[usize]) -> (Vec<f64>, Vec<u8>) {
    let (w, h) = ((bbox.x1 - bbox.x0) as f64, (bbox.y1 - bbox.y0) as f64);
    let s = size as f64 / w.max(h);
    let pw = ((w * s).round() as usize).clamp(1, size);
    let ph = ((h * s).round() as usize).clamp(1, size);
    let (ox, oy) = ((size - pw) / 2, (size - ph) / 2);
    let ch = 5 + objects.len();
    let mut t = vec![0f64; ch * size * size];
    let mut c = vec![0u8; size * size];
    let sample = |get: &dyn Fn(usize, usize) -> f64, px: f64, py: f64, ww: usize, hh: usize| {
        let (u, v) = (px - 0.5, py - 0.5);
        let (fu, fv) = (u.floor(), v.floor());
        let cl = |a: f64, n: usize| a.max(0.0).min((n - 1) as f64) as usize;
        let (a, b) = (u - fu, v - fv);
        let g = |dx: f64, dy: f64| get(cl(fu + dx, ww), cl(fv + dy, hh));
        (1.0 - b) * ((1.0 - a) * g(0.0, 0.0) + a * g(1.0, 0.0))
            + b * ((1.0 - a) * g(0.0, 1.0) + a * g(1.0, 1.0))
    };
    let (qw, qh) = (sc.w.div_ceil(sc.d), sc.h.div_ceil(sc.d));
    for j in 0..size {
        for i in 0..size {
            if i < ox || i >= ox + pw || j < oy || j >= oy + ph {
                continue;
            }
            let px = (i as f64 + 0.5 - ox as f64) / s + bbox.x0 as f64;
            let py = (j as f64 + 0.5 - oy as f64) / s + bbox.y0 as f64;
            for k in 0..3 {
                let get = |x: usize, y: usize| sc.rgb[(y * sc.w + x) * 3 + k] as f64;
                t[(k * size + j) * size + i] = sample(&get, px, py, sc.w, sc.h) / 127.5 - 1.0;
            }
            let nx = (px.floor() as usize).min(sc.w - 1);
            let ny = (py.floor() as usize).min(sc.h - 1);
            let e = u8::from(sc.contour[ny * sc.w + nx] != 0);
            c[j * size + i] = e;
            t[(3 * size + j) * size + i] = e as f64;
            for (n, &pl) in std::iter::once(&1usize).chain(objects).enumerate() {
                let get = |x: usize, y: usize| sc.prob[pl * qw * qh + y * qw + x] as f64;
                let d = sc.d as f64;
                t[((4 + n) * size + j) * size + i] = sample(&get, px / d, py / d, qw, qh);
            }
        }
    }
    (t, c)
}

fn hash(o: &Out) -> String {
    let mut h = Sha256::new();
    for v in &o.tensor {
        h.update(v.to_bits().to_le_bytes());
    }
    h.update(&o.contour);
    h.update(&o.rgb);
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn check(sc: &Scene, bbox: ObjectBox, size: usize, objects: &[usize]) -> String {
    let o = do_crop(sc, bbox, size, objects);
    let (rt, rc) = reference(sc, bbox, size, objects);
    assert_eq!(o.contour, rc);
    for (a, b) in o.tensor.iter().zip(&rt) {
        assert!((f64::from(*a) - b).abs() < 1e-6, "{a} vs {b}");
    }
    for (k, px) in o.rgb.iter().enumerate() {
        let want = ((rt[(k % 3 * size * size) + k / 3] + 1.0) * 127.5).round();
        let j = k / 3;
        if o.t.is_pasted(j % size, j / size) {
            assert!((f64::from(*px) - want).abs() <= 1.0);
        } else {
            assert_eq!(*px, 0);
        }
    }
    hash(&o)
}

#[test]
fn matches_reference_and_golden() {
    let full = scene(160, 120, 1);
    let half = scene(160, 120, 2);
    // Wide box, tall box at the image border (clamping), a tiny box, and the half-res planes.
    let a = check(
        &full,
        ObjectBox {
            x0: 17,
            y0: 30,
            x1: 97,
            y1: 70,
        },
        64,
        &[],
    );
    let b = check(
        &full,
        ObjectBox {
            x0: 150,
            y0: 0,
            x1: 160,
            y1: 120,
        },
        48,
        &[0, 1, 2],
    );
    let c = check(
        &full,
        ObjectBox {
            x0: 5,
            y0: 6,
            x1: 8,
            y1: 8,
        },
        32,
        &[],
    );
    let e = check(
        &half,
        ObjectBox {
            x0: 40,
            y0: 16,
            x1: 104,
            y1: 88,
        },
        64,
        &[1, 2],
    );
    assert_eq!(a, GOLDEN_WIDE);
    assert_eq!(b, GOLDEN_TALL);
    assert_eq!(c, GOLDEN_TINY);
    assert_eq!(e, GOLDEN_HALF);
}

const GOLDEN_WIDE: &str = "4c54083c8b73ea53db5c58bace1f74b1c129057472a1cc123fba56b231e2d55a";
const GOLDEN_TALL: &str = "2e99d7244ac0b4f795d553331cd4a7ecd44cebf739961c6e0291672387f6c017";
const GOLDEN_TINY: &str = "1f618d495156f306ab81f7105d6061d202722f5ffb1df3a2fc493e281afe0edb";
const GOLDEN_HALF: &str = "01bdcf375598e11c3a7ac8a01225b5556b2dfc71a5d8c8ad06662fb957d5eeb4";

#[test]
fn known_features_land_where_expected() {
    // R = x, G = y: bilinear reproduces a linear ramp exactly away from the clamp, so the
    // crop's R at pixel (i, j) is the image x of its centre minus 0.5.
    let sc = scene(200, 150, 1);
    let bbox = ObjectBox {
        x0: 40,
        y0: 20,
        x1: 140,
        y1: 70,
    };
    let o = do_crop(&sc, bbox, 100, &[]);
    assert_eq!(o.t.pasted, [100, 50]);
    assert_eq!(o.t.offset, [0.0, 25.0]);
    for j in 25..75 {
        for i in 0..100 {
            let p = o.t.pixel_centre_to_image(i, j);
            let r = (f64::from(o.tensor[j * 100 + i]) + 1.0) * 127.5;
            let g = (f64::from(o.tensor[10_000 + j * 100 + i]) + 1.0) * 127.5;
            assert!((r - (p[0] - 0.5)).abs() < 1e-4, "{r} {p:?}");
            assert!((g - (p[1] - 0.5)).abs() < 1e-4);
            // The RGB8 picture crop holds the same sample, rounded.
            let r8 = f64::from(o.rgb[(j * 100 + i) * 3]);
            assert!((r8 - (p[0] - 0.5)).abs() <= 0.5 + 1e-9, "{r8} {p:?}");
        }
    }
    // Padding rows are zero in every channel.
    for c in 0..5 {
        assert!(
            o.tensor[c * 10_000..c * 10_000 + 2500]
                .iter()
                .all(|&v| v == 0.0)
        );
    }
    // A single contour pixel at image (90, 45) lands at crop pixel image_to_crop(90.5, 45.5)
    // = (50.5, 50.5): crop pixel (50, 50) only.
    let mut one = sc;
    one.contour.fill(0);
    one.contour[45 * 200 + 90] = 1;
    let o = do_crop(&one, bbox, 100, &[]);
    let on: Vec<usize> = (0..10_000).filter(|&k| o.contour[k] != 0).collect();
    assert_eq!(on, vec![50 * 100 + 50]);
    assert_eq!(o.tensor[3 * 10_000 + 50 * 100 + 50], 1.0);
}

#[test]
fn bad_input_is_an_error() {
    let sc = scene(32, 24, 2);
    let src = CropSources {
        rgb: Rgb8View::packed(&sc.rgb, 32, 24).expect("rgb"),
        contour: GrayView::packed(&sc.contour, 32, 24).expect("c"),
        probabilities: PlanarF32View::packed(&sc.prob, 3, 16, 12).expect("p"),
        prob_downscale: 2,
        target: 1,
        objects: &[],
    };
    let mut buf = vec![0f32; 5 * 16 * 16];
    let mut tv = PlanarF32ViewMut::packed(&mut buf, 5, 16, 16).expect("t");
    let good = ObjectBox {
        x0: 0,
        y0: 0,
        x1: 8,
        y1: 8,
    };
    let p = CropParams { size: 16 };
    assert!(crop_for_colorcode(&src, &good, &p, &mut tv, None, None).is_ok());
    let e = |b: ObjectBox, p: CropParams, s: &CropSources<'_>, tv: &mut PlanarF32ViewMut<'_>| {
        crop_for_colorcode(s, &b, &p, tv, None, None).err()
    };
    assert!(matches!(
        e(
            ObjectBox {
                x0: 4,
                y0: 0,
                x1: 4,
                y1: 8
            },
            p,
            &src,
            &mut tv
        ),
        Some(CropError::EmptyBox(_))
    ));
    assert!(matches!(
        e(
            ObjectBox {
                x0: 30,
                y0: 0,
                x1: 33,
                y1: 8
            },
            p,
            &src,
            &mut tv
        ),
        Some(CropError::BoxOutsideImage { .. })
    ));
    assert!(matches!(
        e(good, CropParams { size: 0 }, &src, &mut tv),
        Some(CropError::ZeroCropSize)
    ));
    assert!(matches!(
        e(good, CropParams { size: 8 }, &src, &mut tv),
        Some(CropError::Image(_))
    ));
    let wrong_planes = CropSources {
        prob_downscale: 1,
        ..src
    };
    assert!(matches!(
        e(good, p, &wrong_planes, &mut tv),
        Some(CropError::Image(_))
    ));
    let zero = CropSources {
        prob_downscale: 0,
        ..src
    };
    assert!(matches!(
        e(good, p, &zero, &mut tv),
        Some(CropError::ZeroDownscale)
    ));
    let extra = CropSources {
        objects: &[0],
        ..src
    };
    assert!(matches!(
        e(good, p, &extra, &mut tv),
        Some(CropError::ChannelCount { .. })
    ));
    let bad = CropSources { target: 3, ..src };
    assert!(matches!(
        e(good, p, &bad, &mut tv),
        Some(CropError::ChannelOutOfRange { .. })
    ));
    let mut small = vec![0u8; 10];
    assert!(matches!(
        crop_for_colorcode(&src, &good, &p, &mut tv, None, Some(&mut small)),
        Err(CropError::OutputTooSmall {
            len: 10,
            needed: 768
        })
    ));
    let wrong_contour = vec![0u8; 10 * 10];
    let bad_c = CropSources {
        contour: GrayView::packed(&wrong_contour, 10, 10).expect("c"),
        ..src
    };
    assert!(matches!(
        e(good, p, &bad_c, &mut tv),
        Some(CropError::Image(_))
    ));
}

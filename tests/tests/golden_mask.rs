//! Golden hashes of the mask stage (core::mask, SPEC 3) on synthetic probability planes, after
//! checking every cell layer, box and instance against a slow reference written from SPEC 3.
#![allow(clippy::expect_used)]

use sccn_core::image::PlanarF32View;
use sccn_core::mask::{
    CELL_BOXED, CELL_GROWN_MID, CELL_HIGH, CELL_LOW, CELL_MASK, CELL_MID, CellGeometry,
    ClassScores, MaskParams, ObjectBox, ObjectInstance, ObjectMask, mask_scratch_len, object_mask,
};
use sha2::{Digest, Sha256};

/// Slow reference: cells as bool arrays, set algebra written out, components by repeated
/// relabelling to the minimum raster index of an 8-neighbour (no stack, no shared code).
#[allow(clippy::type_complexity)]
fn reference(
    prob: &[f32],
    w: usize,
    h: usize,
    cell: usize,
    ds: usize,
    iw: usize,
    ih: usize,
) -> (Option<ObjectBox>, Vec<ObjectBox>, Vec<[bool; 6]>) {
    let cols = w.div_ceil(cell);
    let rows = h.div_ceil(cell);
    let mut maxp = vec![f32::NEG_INFINITY; cols * rows];
    for y in 0..h {
        for x in 0..w {
            let i = (y / cell) * cols + x / cell;
            let p = prob[y * w + x];
            if p > maxp[i] {
                maxp[i] = p;
            }
        }
    }
    let g = |t: f32| -> Vec<bool> { maxp.iter().map(|&m| m >= t).collect() };
    let (g9, g7, g5) = (g(0.9), g(0.7), g(0.5));
    let dil = |a: &Vec<bool>| -> Vec<bool> {
        let mut o = vec![false; cols * rows];
        for r in 0..rows as isize {
            for c in 0..cols as isize {
                for dr in -1..=1 {
                    for dc in -1..=1 {
                        let (rr, cc) = (r + dr, c + dc);
                        if rr >= 0
                            && cc >= 0
                            && (rr as usize) < rows
                            && (cc as usize) < cols
                            && a[rr as usize * cols + cc as usize]
                        {
                            o[r as usize * cols + c as usize] = true;
                        }
                    }
                }
            }
        }
        o
    };
    let and = |a: &Vec<bool>, b: &Vec<bool>| -> Vec<bool> {
        a.iter().zip(b).map(|(x, y)| *x && *y).collect()
    };
    let m1 = and(&dil(&g9), &g7);
    let m = and(&dil(&m1), &g5);
    let boxed = dil(&m);
    let s = cell * ds;
    let to_box = |c0: usize, r0: usize, c1: usize, r1: usize| ObjectBox {
        x0: (c0 * s).min(iw) as u32,
        y0: (r0 * s).min(ih) as u32,
        x1: ((c1 + 1) * s).min(iw) as u32,
        y1: ((r1 + 1) * s).min(ih) as u32,
    };
    let bbox_of = |a: &Vec<bool>| -> Option<ObjectBox> {
        let idx: Vec<usize> = (0..cols * rows).filter(|&i| a[i]).collect();
        if idx.is_empty() {
            return None;
        }
        let c0 = idx.iter().map(|i| i % cols).min()?;
        let c1 = idx.iter().map(|i| i % cols).max()?;
        let r0 = idx.iter().map(|i| i / cols).min()?;
        let r1 = idx.iter().map(|i| i / cols).max()?;
        Some(to_box(c0, r0, c1, r1))
    };
    let object = if g9.iter().any(|&b| b) {
        bbox_of(&boxed)
    } else {
        None
    };
    // Labels: each M cell starts with its own index, relabel to the min over 8-neighbours.
    let mut label: Vec<usize> = (0..cols * rows).collect();
    loop {
        let mut changed = false;
        for r in 0..rows {
            for c in 0..cols {
                let i = r * cols + c;
                if !m[i] {
                    continue;
                }
                for rr in r.saturating_sub(1)..(r + 2).min(rows) {
                    for cc in c.saturating_sub(1)..(c + 2).min(cols) {
                        let j = rr * cols + cc;
                        if m[j] && label[j] < label[i] {
                            label[i] = label[j];
                            changed = true;
                        }
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
    let mut roots: Vec<usize> = (0..cols * rows)
        .filter(|&i| m[i] && label[i] == i)
        .collect();
    roots.sort();
    let mut inst = Vec::new();
    for root in roots {
        let comp: Vec<bool> = (0..cols * rows).map(|i| m[i] && label[i] == root).collect();
        assert!(
            (0..cols * rows).any(|i| comp[i] && g9[i]),
            "every component holds a 0.9 cell"
        );
        inst.extend(bbox_of(&dil(&comp)));
    }
    let layers = (0..cols * rows)
        .map(|i| [g9[i], g7[i], g5[i], m1[i], m[i], boxed[i]])
        .collect();
    (object, inst, layers)
}

/// Synthetic probability plane: two blobs of different peak and one isolated 0.6 speck
/// (a false positive that region growing must not reach), plus a ramp.
fn synthetic(w: usize, h: usize) -> Vec<f32> {
    let sq = |v: f32| v * v;
    let mut p = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (x as f32, y as f32);
            let b1 = 0.97
                * libm::expf(-(sq(fx - 0.3 * w as f32) + sq(fy - 0.4 * h as f32)) / (2.0 * 900.0));
            let b2 = 0.93
                * libm::expf(-(sq(fx - 0.75 * w as f32) + sq(fy - 0.7 * h as f32)) / (2.0 * 300.0));
            let speck = if (x / 8 == 2) && (y / 8 == (h / 8) - 2) {
                0.6
            } else {
                0.0
            };
            let ramp = 0.55 * fx / w as f32 * (fy / h as f32);
            p[y * w + x] = b1.max(b2).max(speck).max(ramp);
        }
    }
    p
}

fn hash_result(object: &ObjectMask, inst: &[ObjectInstance], grid: &[u8]) -> String {
    let mut h = Sha256::new();
    h.update(grid);
    if let Some(b) = object.bbox() {
        for v in [b.x0, b.y0, b.x1, b.y1] {
            h.update(v.to_le_bytes());
        }
    }
    for i in inst {
        for v in [
            i.bbox.x0,
            i.bbox.y0,
            i.bbox.x1,
            i.bbox.y1,
            i.cells,
            i.high_cells,
        ] {
            h.update(v.to_le_bytes());
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn check_against_reference(w: usize, h: usize, ds: usize, iw: usize, ih: usize) -> String {
    let prob = synthetic(w, h);
    let planes = PlanarF32View::packed(&prob, 1, w, h).expect("plane");
    let geo = CellGeometry::new(iw, ih, ds).expect("geometry");
    let mut scratch = vec![0xAA; mask_scratch_len(geo.grid_size().0, geo.grid_size().1)];
    let scores = ClassScores::Probability { planes, channel: 0 };
    let res = object_mask::<8>(&scores, &geo, &MaskParams::default(), &mut scratch).expect("valid");
    let (object, dropped, grid) = (res.object, res.dropped_instances, res.grid.as_bytes());
    let inst: Vec<ObjectInstance> = res.instances.iter().copied().collect();
    let (robj, rinst, rlayers) = reference(&prob, w, h, geo.cell_px, ds, iw, ih);
    assert_eq!(object.bbox(), robj);
    assert_eq!(dropped, 0);
    assert_eq!(inst.iter().map(|i| i.bbox).collect::<Vec<_>>(), rinst);
    for (f, l) in grid.iter().zip(&rlayers) {
        let bits = [
            CELL_HIGH,
            CELL_MID,
            CELL_LOW,
            CELL_GROWN_MID,
            CELL_MASK,
            CELL_BOXED,
        ];
        for (b, want) in bits.iter().zip(l) {
            assert_eq!(f & b != 0, *want);
        }
        assert_eq!(f & 0x80, 0, "labelling bit cleared");
    }
    if w == 640 {
        // Plausibility: the two blobs are two instances; the 0.6 speck at cell (2, 58) is at
        // t_low but out of reach of the growth, so it is in no box.
        assert_eq!(inst.len(), 2);
        let speck = grid[58 * 80 + 2];
        assert_eq!(speck & (CELL_LOW | CELL_MID), CELL_LOW);
        assert_eq!(speck & (CELL_MASK | CELL_BOXED), 0);
    }
    hash_result(&object, &inst, grid)
}

#[test]
fn matches_reference_full_and_half_resolution() {
    // 640 x 480 at full resolution: 80 x 60 cells of 8 px.
    let full = check_against_reference(640, 480, 1, 640, 480);
    // Half resolution: 320 x 240 net px, cells of 4 net px = 8 image px.
    let half = check_against_reference(320, 240, 2, 640, 480);
    // Ragged size: partial cells at the border, boxes clipped to 101 x 77.
    let ragged = check_against_reference(101, 77, 1, 101, 77);
    // Golden hashes (computed by this code after it matched the reference above).
    assert_eq!(full, GOLDEN_FULL, "full");
    assert_eq!(half, GOLDEN_HALF, "half");
    assert_eq!(ragged, GOLDEN_RAGGED, "ragged");
}

const GOLDEN_FULL: &str = "c3440b8b357245fafe7e326b104d3350782eeb9ae8e18d718633756711185233";
const GOLDEN_HALF: &str = "4343a6bd90f159b194ed24e42b8378a057267f56f1a8b1cda2a536c85e6096bb";
const GOLDEN_RAGGED: &str = "51439bea523153836d2f6731d04a7a1ac2c8747fe9da89f89cb1073257b6735e";

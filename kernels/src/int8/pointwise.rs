//! The int8 1x1 convolution: `out[co][p] = clamp(requant(bias[co] + sum_ci w[co][ci] *
//! x[ci][p]))` on NCHW planes (see [`crate::int8`] for the arithmetic).
//!
//! How: the input channels of an image are first interleaved per pixel, so that one 32-bit lane
//! holds the pixel's values of 2 channels as i16 (AVX2, for `vpmaddwd`) or of 4 channels as
//! `x + 128` in u8 (the VNNI paths, for `vpdpbusd`); then blocks of 4 output channels x 16
//! (AVX2, AVX-VNNI) or 32 (AVX-512) pixels accumulate over the channel pairs / quads, with the
//! weights repacked at construction as `[block of 4 outputs][pair or quad][4]`. The last pixel
//! block of a plane overlaps the one before (the same sums, written twice) instead of a scalar
//! tail; planes under one block go through the reference loop.

use super::{Clamp, MAX_BIAS, MAX_PRODUCTS, Path, Requant, finish};

/// Output channels per register block.
pub(crate) const CO: usize = 4;

/// A 1x1 convolution on int8 data (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
// the packed weights are read by the x86_64 kernels only
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub struct PointwiseI8 {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// `[cout][cin]` weights.
    weights: Vec<i8>,
    /// `cout` biases (in accumulator units: input scale x weight scale).
    bias: Vec<i32>,
    /// `cout` requantisations.
    requant: Vec<Requant>,
    /// The fused activation.
    pub clamp: Clamp,
    /// `[cout / 4][cin.div_ceil(2)][4]`: two weights as i16 in one i32 (low: even channel).
    pub(crate) w_pairs: Vec<[i32; CO]>,
    /// `[cout / 4][cin.div_ceil(4)][4]`: four weights as bytes in one i32 (low: first channel).
    pub(crate) w_quads: Vec<[i32; CO]>,
    /// `bias - 128 * sum(w)` per output channel: the bias for inputs offset to u8.
    pub(crate) bias_u8: Vec<i32>,
}

/// The interleaved input of one image, kept between calls.
#[derive(Debug, Default, Clone)]
pub struct PointwiseScratch {
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    buf: Vec<u32>,
}

impl PointwiseI8 {
    /// The op for `[cout][cin]` weights, `cout` biases and requantisations; `None` when the
    /// sizes do not match, a size is zero, `cin` exceeds [`MAX_PRODUCTS`] or a |bias| exceeds
    /// [`MAX_BIAS`].
    pub fn new(
        cin: usize,
        cout: usize,
        weights: &[i8],
        bias: &[i32],
        requant: &[Requant],
        clamp: Clamp,
    ) -> Option<Self> {
        if cin == 0
            || cout == 0
            || cin > MAX_PRODUCTS
            || weights.len() != cin * cout
            || bias.len() != cout
            || requant.len() != cout
            || bias.iter().any(|b| b.unsigned_abs() > MAX_BIAS as u32)
        {
            return None;
        }
        let blocks = cout.div_ceil(CO);
        let (np, nq) = (cin.div_ceil(2), cin.div_ceil(4));
        let mut w_pairs = vec![[0i32; CO]; blocks * np];
        let mut w_quads = vec![[0i32; CO]; blocks * nq];
        let mut bias_u8 = bias.to_vec();
        for co in 0..cout {
            let (blk, j) = (co / CO, co % CO);
            let row = &weights[co * cin..(co + 1) * cin];
            for (ci, &w) in row.iter().enumerate() {
                let pair = &mut w_pairs[blk * np + ci / 2][j];
                *pair |= (i32::from(w as i16 as u16)) << (16 * (ci % 2));
                let quad = &mut w_quads[blk * nq + ci / 4][j];
                *quad |= i32::from(w as u8) << (8 * (ci % 4));
                bias_u8[co] -= 128 * i32::from(w);
            }
        }
        Some(Self {
            cin,
            cout,
            weights: weights.to_vec(),
            bias: bias.to_vec(),
            requant: requant.to_vec(),
            clamp,
            w_pairs,
            w_quads,
            bias_u8,
        })
    }

    /// Runs on `images` images with [`Path::best`]: `x` is `[images][cin][hw]`, `out`
    /// `[images][cout][hw]`. Returns false (leaving `out` as it is) when the lengths do not
    /// match.
    pub fn run(
        &self,
        x: &[i8],
        images: usize,
        hw: usize,
        out: &mut [i8],
        scratch: &mut PointwiseScratch,
    ) -> bool {
        self.run_on(Path::best(), x, images, hw, out, scratch)
    }

    /// [`Self::run`] on the given path (the reference where the CPU lacks it).
    pub fn run_on(
        &self,
        path: Path,
        x: &[i8],
        images: usize,
        hw: usize,
        out: &mut [i8],
        scratch: &mut PointwiseScratch,
    ) -> bool {
        self.run_counted(path, x, images, hw, out, scratch)
            .is_some()
    }

    /// [`Self::run_on`], giving how many images ran on the SIMD path (`None` for sizes that do
    /// not match).
    pub(crate) fn run_counted(
        &self,
        path: Path,
        x: &[i8],
        images: usize,
        hw: usize,
        out: &mut [i8],
        scratch: &mut PointwiseScratch,
    ) -> Option<usize> {
        if x.len() != images * self.cin * hw || out.len() != images * self.cout * hw {
            return None;
        }
        let path = if path.available() {
            path
        } else {
            Path::Reference
        };
        let (isz, osz) = (self.cin * hw, self.cout * hw);
        let mut simd = 0;
        for (xi, yi) in x.chunks_exact(isz).zip(out.chunks_exact_mut(osz)) {
            if self.image_simd(path, xi, hw, yi, scratch) {
                simd += 1;
            } else {
                self.image_reference(xi, hw, yi);
            }
        }
        Some(simd)
    }

    /// One image on a SIMD path; false when the path or the plane size has none (nothing
    /// written).
    #[allow(unused_variables)]
    fn image_simd(
        &self,
        path: Path,
        x: &[i8],
        hw: usize,
        out: &mut [i8],
        scratch: &mut PointwiseScratch,
    ) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            use super::x86;
            let cin = self.cin;
            match path {
                Path::Avx2 if hw >= 16 => {
                    let np = cin.div_ceil(2);
                    scratch.buf.resize(np * hw, 0);
                    x86::interleave_pairs(x, cin, hw, &mut scratch.buf);
                    return x86::pointwise_avx2(
                        &scratch.buf,
                        np,
                        hw,
                        &self.w_pairs,
                        &self.bias,
                        &self.requant,
                        self.clamp,
                        out,
                    );
                }
                Path::AvxVnni | Path::Avx512Vnni if hw >= 16 => {
                    let nq = cin.div_ceil(4);
                    scratch.buf.resize(nq * hw, 0);
                    x86::interleave_quads(x, cin, hw, &mut scratch.buf);
                    let run = if path == Path::AvxVnni {
                        x86::pointwise_avxvnni
                    } else {
                        x86::pointwise_avx512
                    };
                    return run(
                        &scratch.buf,
                        nq,
                        hw,
                        &self.w_quads,
                        &self.bias_u8,
                        &self.requant,
                        self.clamp,
                        out,
                    );
                }
                _ => {}
            }
        }
        false
    }

    /// One image, plain Rust.
    fn image_reference(&self, x: &[i8], hw: usize, out: &mut [i8]) {
        let mut acc = vec![0i32; hw];
        for co in 0..self.cout {
            acc.fill(self.bias[co]);
            let w = &self.weights[co * self.cin..(co + 1) * self.cin];
            for (&wv, xc) in w.iter().zip(x.chunks_exact(hw)) {
                for (a, &v) in acc.iter_mut().zip(xc) {
                    *a += i32::from(wv) * i32::from(v);
                }
            }
            let r = self.requant[co];
            for (y, &a) in out[co * hw..(co + 1) * hw].iter_mut().zip(&acc) {
                *y = finish(a, r, self.clamp);
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::int8::test_util::{int8s, int32s, path_tests, paths, requants};

    /// The definition, one output at a time in i64.
    #[allow(clippy::too_many_arguments)]
    fn naive(
        cin: usize,
        cout: usize,
        w: &[i8],
        b: &[i32],
        r: &[Requant],
        c: Clamp,
        x: &[i8],
        images: usize,
        hw: usize,
    ) -> Vec<i8> {
        let mut y = vec![0i8; images * cout * hw];
        for n in 0..images {
            for co in 0..cout {
                for p in 0..hw {
                    let mut s = i64::from(b[co]);
                    for ci in 0..cin {
                        s += i64::from(w[co * cin + ci]) * i64::from(x[(n * cin + ci) * hw + p]);
                    }
                    let q = r[co].apply(i32::try_from(s).unwrap());
                    y[(n * cout + co) * hw + p] = q.clamp(i64::from(c.lo), i64::from(c.hi)) as i8;
                }
            }
        }
        y
    }

    /// Every shape on `path`, against the definition; the SIMD paths must run every image of
    /// 16 pixels or more.
    fn check_path(path: Path) {
        assert!(path.available(), "the CPU lacks {path:?}");
        let clamps = [Clamp::NONE, Clamp::RELU, Clamp::new(0, 37).unwrap()];
        let mut scratch = PointwiseScratch::default();
        for &(cin, cout) in &[(1, 1), (3, 5), (4, 4), (13, 7), (16, 32), (48, 9), (97, 3)] {
            for &hw in &[1usize, 3, 15, 16, 17, 31, 32, 33, 47, 80, 301] {
                for images in [1usize, 2] {
                    let seed = (cin * 131 + cout * 7 + hw) as u32;
                    let w = int8s(cin * cout, seed);
                    let b = int32s(cout, seed + 1, 1 << 16);
                    let r = requants(cout, seed + 2);
                    let c = clamps[(cin + hw) % 3];
                    let x = int8s(images * cin * hw, seed + 3);
                    let op = PointwiseI8::new(cin, cout, &w, &b, &r, c).unwrap();
                    let want = naive(cin, cout, &w, &b, &r, c, &x, images, hw);
                    let mut y = vec![0x55u8 as i8; images * cout * hw];
                    let simd = op.run_counted(path, &x, images, hw, &mut y, &mut scratch);
                    assert_eq!(y, want, "{path:?} cin {cin} cout {cout} hw {hw} n {images}");
                    let expect = if path == Path::Reference || hw < 16 {
                        0
                    } else {
                        images
                    };
                    assert_eq!(simd, Some(expect), "{path:?} hw {hw}");
                }
            }
        }
    }

    path_tests!(check_path);

    #[test]
    fn extreme_values_do_not_saturate() {
        // every product at its largest (-128 * -128) and smallest (-128 * 127): a path that
        // saturated an i16 sum on the way would differ from the definition
        let (cin, cout, hw) = (384, 8, 64);
        let r = vec![Requant::new(1 << 30, 17).unwrap(); cout];
        for (wv, xv) in [(-128i8, -128i8), (127, -128), (-128, 127), (127, 127)] {
            let w = vec![wv; cin * cout];
            let b = vec![0; cout];
            let x = vec![xv; cin * hw];
            let op = PointwiseI8::new(cin, cout, &w, &b, &r, Clamp::NONE).unwrap();
            let want = naive(cin, cout, &w, &b, &r, Clamp::NONE, &x, 1, hw);
            // scale 2^-18: the largest sums (384 x 2^14) land near +-24, inside the int8 range
            assert!(want.iter().all(|&v| v != 127 && v != -128), "{want:?}");
            for path in paths() {
                let mut y = vec![0i8; cout * hw];
                assert!(op.run_on(path, &x, 1, hw, &mut y, &mut PointwiseScratch::default()));
                assert_eq!(y, want, "{path:?} w {wv} x {xv}");
            }
        }
    }

    #[test]
    fn wrong_sizes_are_refused() {
        let r = [Requant::new(1 << 30, 0).unwrap(); 3];
        assert!(PointwiseI8::new(0, 3, &[], &[0; 3], &r, Clamp::NONE).is_none());
        assert!(PointwiseI8::new(2, 3, &[0; 5], &[0; 3], &r, Clamp::NONE).is_none());
        assert!(PointwiseI8::new(2, 3, &[0; 6], &[0; 2], &r, Clamp::NONE).is_none());
        assert!(PointwiseI8::new(2, 3, &[0; 6], &[0; 3], &r[..2], Clamp::NONE).is_none());
        assert!(PointwiseI8::new(2, 3, &[0; 6], &[0, 1 << 30, 0], &r, Clamp::NONE).is_none());
        let op = PointwiseI8::new(2, 3, &[1; 6], &[0; 3], &r, Clamp::NONE).unwrap();
        let mut y = vec![0; 3 * 4];
        let mut s = PointwiseScratch::default();
        assert!(!op.run(&[0; 7], 1, 4, &mut y, &mut s));
        assert!(op.run(&[1; 8], 1, 4, &mut y, &mut s));
        // (1 + 1) / 2 = 1 (m = 2^30, shift 0 halves)
        assert!(y.iter().all(|&v| v == 1));
    }
}

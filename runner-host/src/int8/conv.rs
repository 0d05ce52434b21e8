//! int8 depthwise convolution ([`DepthwiseI8`], any kernel up to 64 taps and any stride; the
//! nets' 3x3 / 5x5 at stride 1 and 2) and dense convolution of few input channels
//! ([`DenseI8`], the stem), on NCHW planes (see [`crate::int8`] for the arithmetic).
//!
//! How: as sccn's f32 depthwise op, each input plane is copied once into zero-padded phase
//! planes (one per stride phase), here widened to i16, so that for a run of outputs every tap is
//! one contiguous run of memory at a fixed offset whatever the stride. Output `(oy, ox)` at flat
//! index `i = oy * pwq + ox` (`pwq` the phase row length) is `bias + sum_t w[t] * ph[offs[t] +
//! i]`. The SIMD paths take the taps two at a time, interleave their runs into i16 pairs and
//! multiply-add them with the pair of weights (`vpmaddwd` / `vpdpwssd`: exact in i32), 16 or 32
//! outputs per block; a row's last block overlaps the one before. Planes narrower than a block
//! go over the flat index instead (the outputs that fall in the padding columns are computed
//! and dropped), so the deep 8x8 and 4x4 levels still run in blocks. A dense convolution is
//! the same sum over a virtual kernel of `cin x taps` taps reading `cin` phase-plane sets.

use super::{Clamp, MAX_BIAS, Path, Requant, finish};
use crate::depthwise::DepthwiseConv2d;

/// Most taps (kernel size x input channels for a dense conv) an output sums.
pub const MAX_TAPS: usize = 64;

/// One output plane's sums (what the kernels of every path take).
pub(crate) struct Plane<'a> {
    /// The zero-padded phase planes (i16).
    pub ph: &'a [i16],
    /// Each tap's offset into `ph` (an even number: an odd kernel gets a tap of weight 0).
    pub offs: &'a [usize],
    /// The weights of taps `2j` (low i16) and `2j + 1` (high i16).
    pub wp: &'a [i32],
    /// Phase row length (px).
    pub pwq: usize,
    /// Output height and width (px).
    pub ho: usize,
    pub wo: usize,
    pub bias: i32,
    pub rq: Requant,
    pub clamp: Clamp,
}

impl Plane<'_> {
    /// One past the last flat index of an output.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub fn flat_len(&self) -> usize {
        (self.ho - 1) * self.pwq + self.wo
    }

    /// Whether every read and write of the plane lies in the slices.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub fn fits(&self, out: &[i8]) -> bool {
        self.ho >= 1
            && self.wo >= 1
            && self.wo <= self.pwq
            && self.offs.len() == 2 * self.wp.len()
            && out.len() >= self.ho * self.wo
            && self
                .offs
                .iter()
                .all(|&o| o + self.flat_len() <= self.ph.len())
    }

    /// The plane in plain Rust.
    fn reference(&self, out: &mut [i8]) {
        for oy in 0..self.ho {
            for ox in 0..self.wo {
                let i = oy * self.pwq + ox;
                let mut acc = self.bias;
                for (o, &w) in self.offs.chunks_exact(2).zip(self.wp) {
                    acc += i32::from(w as i16) * i32::from(self.ph[o[0] + i])
                        + i32::from((w >> 16) as i16) * i32::from(self.ph[o[1] + i]);
                }
                out[oy * self.wo + ox] = finish(acc, self.rq, self.clamp);
            }
        }
    }

    /// The plane on `path` where it runs it, else in plain Rust; whether it ran on `path`'s
    /// SIMD code.
    fn run(&self, path: Path, out: &mut [i8]) -> bool {
        #[cfg(target_arch = "x86_64")]
        if super::x86::conv_plane(path, self, out) {
            return true;
        }
        let _ = path;
        self.reference(out);
        false
    }
}

/// The phase-plane layout of one input plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Layout {
    h: usize,
    w: usize,
    ho: usize,
    wo: usize,
    pwq: usize,
    /// One phase plane (elements).
    plane: usize,
    /// All `sy x sx` phase planes of one input plane (elements).
    size: usize,
}

fn layout(g: &DepthwiseConv2d, h: usize, w: usize) -> Option<Layout> {
    let [ho, wo] = g.output_hw(h, w)?;
    if h * w == 0 {
        return None;
    }
    let [sy, sx] = g.stride;
    let ph = h + g.pad[0] + g.pad[2];
    let pw = w + g.pad[1] + g.pad[3];
    let (phq, pwq) = (ph.div_ceil(sy), pw.div_ceil(sx));
    Some(Layout {
        h,
        w,
        ho,
        wo,
        pwq,
        plane: phq * pwq,
        size: sy * sx * phq * pwq,
    })
}

/// The offsets of a `kh x kw` kernel's taps into one input plane's phases, row-major, then a
/// zero-weight tap at offset 0 when the count is odd.
fn tap_offsets(g: &DepthwiseConv2d, l: &Layout, base: usize, offs: &mut Vec<usize>) {
    let [sy, sx] = g.stride;
    for ky in 0..g.kernel[0] {
        for kx in 0..g.kernel[1] {
            offs.push(base + ((ky % sy) * sx + kx % sx) * l.plane + (ky / sy) * l.pwq + kx / sx);
        }
    }
}

/// Weights as i16 pairs (see [`Plane::wp`]), a trailing odd one paired with 0.
fn pairs(w: &[i8]) -> Vec<i32> {
    w.chunks(2)
        .map(|p| {
            let lo = i32::from(p[0] as i16 as u16);
            let hi = p.get(1).map_or(0, |&v| i32::from(v as i16 as u16) << 16);
            lo | hi
        })
        .collect()
}

/// The padded phase planes between calls: zeroed when the geometry changes (every plane of one
/// geometry writes the same positions, so the padding stays zero).
#[derive(Debug, Default, Clone)]
pub struct ConvScratch {
    buf: Vec<i16>,
    key: Option<(DepthwiseConv2d, usize, usize, usize)>,
}

impl ConvScratch {
    fn prepare(&mut self, g: &DepthwiseConv2d, l: &Layout, planes: usize) -> &mut [i16] {
        let key = (g.clone(), l.h, l.w, planes);
        if self.key.as_ref() != Some(&key) {
            self.buf.clear();
            self.buf.resize(planes * l.size, 0);
            self.key = Some(key);
        }
        &mut self.buf
    }
}

/// Copies the `h x w` plane `x` into its zero-padded phase planes `ph`, widened to i16.
fn scatter(g: &DepthwiseConv2d, l: &Layout, x: &[i8], ph: &mut [i16]) {
    let [sy, sx] = g.stride;
    let (pt, pl) = (g.pad[0], g.pad[1]);
    for (y, src) in x.chunks_exact(l.w).take(l.h).enumerate() {
        let py = y + pt;
        let row = (py % sy) * sx * l.plane + (py / sy) * l.pwq;
        match sx {
            1 => {
                for (d, &v) in ph[row + pl..row + pl + l.w].iter_mut().zip(src) {
                    *d = i16::from(v);
                }
            }
            2 => {
                for (x, &v) in src.iter().enumerate() {
                    let px = x + pl;
                    ph[row + (px & 1) * l.plane + (px >> 1)] = i16::from(v);
                }
            }
            _ => {
                for (x, &v) in src.iter().enumerate() {
                    let px = x + pl;
                    ph[row + (px % sx) * l.plane + px / sx] = i16::from(v);
                }
            }
        }
    }
}

/// Checks the per-channel parameters shared by both ops.
fn params_ok(n: usize, bias: &[i32], requant: &[Requant]) -> bool {
    bias.len() == n
        && requant.len() == n
        && bias.iter().all(|b| b.unsigned_abs() <= MAX_BIAS as u32)
}

/// A depthwise convolution on int8 data (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DepthwiseI8 {
    /// Kernel size, stride and padding.
    pub geometry: DepthwiseConv2d,
    /// Channels.
    pub channels: usize,
    /// `[channels][taps]` weights as pairs (see [`Plane::wp`]).
    wp: Vec<i32>,
    bias: Vec<i32>,
    requant: Vec<Requant>,
    /// The fused activation.
    pub clamp: Clamp,
}

impl DepthwiseI8 {
    /// The op for `[channels][kh][kw]` weights and `channels` biases and requantisations;
    /// `None` when the sizes do not match, the kernel has more than [`MAX_TAPS`] taps, a stride
    /// is 0 or a |bias| exceeds [`MAX_BIAS`].
    pub fn new(
        geometry: DepthwiseConv2d,
        channels: usize,
        weights: &[i8],
        bias: &[i32],
        requant: &[Requant],
        clamp: Clamp,
    ) -> Option<Self> {
        let taps = geometry.kernel[0] * geometry.kernel[1];
        if channels == 0
            || taps == 0
            || taps > MAX_TAPS
            || geometry.stride.contains(&0)
            || weights.len() != channels * taps
            || !params_ok(channels, bias, requant)
        {
            return None;
        }
        let wp = weights.chunks_exact(taps).flat_map(pairs).collect();
        Some(Self {
            geometry,
            channels,
            wp,
            bias: bias.to_vec(),
            requant: requant.to_vec(),
            clamp,
        })
    }

    /// Runs on consecutive `h x w` planes (any number of images; plane p is channel p %
    /// channels) with [`Path::best`]; false (nothing written) when the sizes do not fit.
    pub fn run(
        &self,
        x: &[i8],
        h: usize,
        w: usize,
        out: &mut [i8],
        scratch: &mut ConvScratch,
    ) -> bool {
        self.run_on(Path::best(), x, h, w, out, scratch)
    }

    /// [`Self::run`] on the given path (the reference where the CPU lacks it).
    pub fn run_on(
        &self,
        path: Path,
        x: &[i8],
        h: usize,
        w: usize,
        out: &mut [i8],
        scratch: &mut ConvScratch,
    ) -> bool {
        self.run_counted(path, x, h, w, out, scratch).is_some()
    }

    /// [`Self::run_on`], giving how many output planes ran on the SIMD path (`None` for sizes
    /// that do not fit).
    pub(crate) fn run_counted(
        &self,
        path: Path,
        x: &[i8],
        h: usize,
        w: usize,
        out: &mut [i8],
        scratch: &mut ConvScratch,
    ) -> Option<usize> {
        let g = &self.geometry;
        let l = layout(g, h, w)?;
        let (isz, osz) = (h * w, l.ho * l.wo);
        let planes = x.len() / isz;
        if x.len() != planes * isz
            || out.len() != planes * osz
            || !planes.is_multiple_of(self.channels)
        {
            return None;
        }
        let mut offs = Vec::with_capacity(MAX_TAPS + 1);
        tap_offsets(g, &l, 0, &mut offs);
        if !offs.len().is_multiple_of(2) {
            offs.push(0);
        }
        let np = offs.len() / 2;
        let ph = scratch.prepare(g, &l, 1);
        let mut simd = 0;
        for (p, (xp, yp)) in x
            .chunks_exact(isz)
            .zip(out.chunks_exact_mut(osz))
            .enumerate()
        {
            let c = p % self.channels;
            scatter(g, &l, xp, ph);
            let ran = Plane {
                ph,
                offs: &offs,
                wp: &self.wp[c * np..(c + 1) * np],
                pwq: l.pwq,
                ho: l.ho,
                wo: l.wo,
                bias: self.bias[c],
                rq: self.requant[c],
                clamp: self.clamp,
            }
            .run(path, yp);
            simd += usize::from(ran);
        }
        Some(simd)
    }
}

/// A dense (group 1) convolution of few input channels on int8 data (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DenseI8 {
    /// Kernel size, stride and padding.
    pub geometry: DepthwiseConv2d,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// `[cout][cin x taps]` weights as pairs (see [`Plane::wp`]).
    wp: Vec<i32>,
    bias: Vec<i32>,
    requant: Vec<Requant>,
    /// The fused activation.
    pub clamp: Clamp,
}

impl DenseI8 {
    /// The op for `[cout][cin][kh][kw]` weights and `cout` biases and requantisations; `None`
    /// when the sizes do not match, `cin x taps` exceeds [`MAX_TAPS`], a stride is 0 or a
    /// |bias| exceeds [`MAX_BIAS`].
    pub fn new(
        geometry: DepthwiseConv2d,
        cin: usize,
        cout: usize,
        weights: &[i8],
        bias: &[i32],
        requant: &[Requant],
        clamp: Clamp,
    ) -> Option<Self> {
        let taps = cin * geometry.kernel[0] * geometry.kernel[1];
        if cin == 0
            || cout == 0
            || taps == 0
            || taps > MAX_TAPS
            || geometry.stride.contains(&0)
            || weights.len() != cout * taps
            || !params_ok(cout, bias, requant)
        {
            return None;
        }
        let wp = weights.chunks_exact(taps).flat_map(pairs).collect();
        Some(Self {
            geometry,
            cin,
            cout,
            wp,
            bias: bias.to_vec(),
            requant: requant.to_vec(),
            clamp,
        })
    }

    /// Runs on `images` images (`x`: `[images][cin][h][w]`, `out`: `[images][cout][ho][wo]`)
    /// with [`Path::best`]; false (nothing written) when the sizes do not fit.
    pub fn run(
        &self,
        x: &[i8],
        h: usize,
        w: usize,
        out: &mut [i8],
        scratch: &mut ConvScratch,
    ) -> bool {
        self.run_on(Path::best(), x, h, w, out, scratch)
    }

    /// [`Self::run`] on the given path (the reference where the CPU lacks it).
    pub fn run_on(
        &self,
        path: Path,
        x: &[i8],
        h: usize,
        w: usize,
        out: &mut [i8],
        scratch: &mut ConvScratch,
    ) -> bool {
        self.run_counted(path, x, h, w, out, scratch).is_some()
    }

    /// [`Self::run_on`], giving how many output planes ran on the SIMD path (`None` for sizes
    /// that do not fit).
    pub(crate) fn run_counted(
        &self,
        path: Path,
        x: &[i8],
        h: usize,
        w: usize,
        out: &mut [i8],
        scratch: &mut ConvScratch,
    ) -> Option<usize> {
        let g = &self.geometry;
        let l = layout(g, h, w)?;
        let (isz, osz) = (self.cin * h * w, self.cout * l.ho * l.wo);
        let images = x.len() / isz;
        if x.len() != images * isz || out.len() != images * osz {
            return None;
        }
        let mut offs = Vec::with_capacity(MAX_TAPS + 1);
        for c in 0..self.cin {
            tap_offsets(g, &l, c * l.size, &mut offs);
        }
        if !offs.len().is_multiple_of(2) {
            offs.push(0);
        }
        let np = offs.len() / 2;
        let ph = scratch.prepare(g, &l, self.cin);
        let mut simd = 0;
        for (xi, yi) in x.chunks_exact(isz).zip(out.chunks_exact_mut(osz)) {
            for (xc, pc) in xi.chunks_exact(h * w).zip(ph.chunks_exact_mut(l.size)) {
                scatter(g, &l, xc, pc);
            }
            for (o, yo) in yi.chunks_exact_mut(l.ho * l.wo).enumerate() {
                let ran = Plane {
                    ph,
                    offs: &offs,
                    wp: &self.wp[o * np..(o + 1) * np],
                    pwq: l.pwq,
                    ho: l.ho,
                    wo: l.wo,
                    bias: self.bias[o],
                    rq: self.requant[o],
                    clamp: self.clamp,
                }
                .run(path, yo);
                simd += usize::from(ran);
            }
        }
        Some(simd)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::int8::test_util::{int8s, int32s, paths, requants};

    /// The definition from the unpadded input: `[cout][ho][wo]` of one image, output channel o
    /// summing the taps of input channels `ins(o)` with weights `k[o][c][ky][kx]`.
    #[allow(clippy::too_many_arguments)]
    fn naive(
        g: &DepthwiseConv2d,
        x: &[i8],
        (cin, h, w): (usize, usize, usize),
        k: &[i8],
        depthwise: bool,
        b: &[i32],
        r: &[Requant],
        cl: Clamp,
    ) -> Vec<i8> {
        let [ho, wo] = g.output_hw(h, w).unwrap();
        let [kh, kw] = g.kernel;
        let mut out = Vec::new();
        for (o, (&bo, &ro)) in b.iter().zip(r).enumerate() {
            let ins = if depthwise { o..o + 1 } else { 0..cin };
            let kin = if depthwise { 1 } else { cin };
            for oy in 0..ho {
                for ox in 0..wo {
                    let mut acc = i64::from(bo);
                    for (ci, c) in ins.clone().enumerate() {
                        for ky in 0..kh {
                            for kx in 0..kw {
                                let iy = (oy * g.stride[0] + ky) as isize - g.pad[0] as isize;
                                let ix = (ox * g.stride[1] + kx) as isize - g.pad[1] as isize;
                                if iy < 0 || ix < 0 || iy as usize >= h || ix as usize >= w {
                                    continue;
                                }
                                let v = x[(c * h + iy as usize) * w + ix as usize];
                                let wv = k[((o * kin + ci) * kh + ky) * kw + kx];
                                acc += i64::from(v) * i64::from(wv);
                            }
                        }
                    }
                    let q = ro.apply(i32::try_from(acc).unwrap());
                    out.push(q.clamp(i64::from(cl.lo), i64::from(cl.hi)) as i8);
                }
            }
        }
        out
    }

    const GEOMETRIES: [([usize; 2], [usize; 2], [usize; 4]); 9] = [
        ([3, 3], [1, 1], [1, 1, 1, 1]),
        ([3, 3], [2, 2], [1, 1, 1, 1]),
        ([5, 5], [1, 1], [2, 2, 2, 2]),
        ([5, 5], [2, 2], [2, 2, 2, 2]),
        ([5, 5], [2, 2], [1, 3, 2, 0]),
        ([3, 3], [2, 2], [0, 1, 1, 0]),
        ([3, 3], [1, 1], [0, 0, 0, 0]),
        ([3, 5], [2, 1], [0, 2, 1, 1]),
        ([4, 4], [3, 3], [1, 2, 0, 1]),
    ];

    const SIZES: [(usize, usize); 12] = [
        (1, 1),
        (2, 3),
        (4, 4),
        (5, 7),
        (8, 8),
        (7, 13),
        (16, 16),
        (9, 31),
        (6, 37),
        (11, 64),
        (5, 70),
        (3, 131),
    ];

    /// How many of `planes` output planes a SIMD path must run: those whose flat range holds
    /// a 16-output block.
    fn simd_planes(path: Path, g: &DepthwiseConv2d, h: usize, w: usize, planes: usize) -> usize {
        let [ho, wo] = g.output_hw(h, w).unwrap();
        let pwq = (w + g.pad[1] + g.pad[3]).div_ceil(g.stride[1]);
        if path == Path::Reference || (ho - 1) * pwq + wo < 16 {
            0
        } else {
            planes
        }
    }

    /// Every geometry and size, depthwise, on `path`, against the definition.
    fn check_depthwise(path: Path) {
        assert!(path.available(), "the CPU lacks {path:?}");
        // one scratch for every geometry and size: a change must re-zero it
        let mut scratch = ConvScratch::default();
        let clamps = [Clamp::NONE, Clamp::RELU, Clamp::new(0, 41).unwrap()];
        let mut simd_total = 0;
        for (gi, (kernel, stride, pad)) in GEOMETRIES.into_iter().enumerate() {
            let g = DepthwiseConv2d {
                kernel,
                stride,
                pad,
            };
            for (si, (h, w)) in SIZES.into_iter().enumerate() {
                let Some([ho, wo]) = g.output_hw(h, w) else {
                    continue;
                };
                // channels not a multiple of any vector width, two images
                let (c, n) = (5, 2);
                let taps = kernel[0] * kernel[1];
                let seed = (gi * 100 + si) as u32;
                let x = int8s(n * c * h * w, seed);
                let k = int8s(c * taps, seed + 1);
                let b = int32s(c, seed + 2, 1 << 15);
                let r = requants(c, seed + 3);
                let cl = clamps[(gi + si) % 3];
                let op = DepthwiseI8::new(g.clone(), c, &k, &b, &r, cl).unwrap();
                let mut want = Vec::new();
                for i in 0..n {
                    let xi = &x[i * c * h * w..(i + 1) * c * h * w];
                    want.extend(naive(&g, xi, (c, h, w), &k, true, &b, &r, cl));
                }
                let mut y = vec![0x5a; n * c * ho * wo];
                let simd = op.run_counted(path, &x, h, w, &mut y, &mut scratch);
                assert_eq!(y, want, "{path:?} {g:?} {h}x{w}");
                let expect = simd_planes(path, &g, h, w, n * c);
                assert_eq!(simd, Some(expect), "{path:?} {g:?} {h}x{w}");
                simd_total += expect;
            }
        }
        assert!(path == Path::Reference || simd_total > 0);
    }

    /// Dense convolutions of 1-5 input channels on `path`, against the definition.
    fn check_dense(path: Path) {
        assert!(path.available(), "the CPU lacks {path:?}");
        let mut scratch = ConvScratch::default();
        for (cin, gi) in [
            (3, 0),
            (4, 0),
            (4, 1),
            (2, 2),
            (2, 3),
            (1, 5),
            (4, 6),
            (2, 7),
            (5, 0),
        ] {
            let (kernel, stride, pad) = GEOMETRIES[gi];
            let g = DepthwiseConv2d {
                kernel,
                stride,
                pad,
            };
            for (si, (h, w)) in SIZES.into_iter().enumerate() {
                let Some([ho, wo]) = g.output_hw(h, w) else {
                    continue;
                };
                let (cout, n) = (6, 2);
                let taps = cin * kernel[0] * kernel[1];
                assert!(taps <= MAX_TAPS);
                let seed = (cin * 1000 + gi * 100 + si) as u32;
                let x = int8s(n * cin * h * w, seed);
                let k = int8s(cout * taps, seed + 1);
                let b = int32s(cout, seed + 2, 1 << 15);
                let r = requants(cout, seed + 3);
                let op = DenseI8::new(g.clone(), cin, cout, &k, &b, &r, Clamp::RELU).unwrap();
                let mut want = Vec::new();
                for i in 0..n {
                    let xi = &x[i * cin * h * w..(i + 1) * cin * h * w];
                    want.extend(naive(&g, xi, (cin, h, w), &k, false, &b, &r, Clamp::RELU));
                }
                let mut y = vec![0x5a; n * cout * ho * wo];
                let simd = op.run_counted(path, &x, h, w, &mut y, &mut scratch);
                assert_eq!(y, want, "{path:?} cin {cin} {g:?} {h}x{w}");
                let expect = simd_planes(path, &g, h, w, n * cout);
                assert_eq!(simd, Some(expect), "{path:?} cin {cin} {g:?} {h}x{w}");
            }
        }
    }

    #[test]
    fn reference_gives_the_bits_of_the_definition() {
        check_depthwise(Path::Reference);
        check_dense(Path::Reference);
    }

    #[test]
    #[cfg_attr(
        not(sccn_cpu_avx2),
        ignore = "the CPU that built the tests has no AVX2"
    )]
    fn avx2_gives_the_bits_of_the_definition() {
        check_depthwise(Path::Avx2);
        check_dense(Path::Avx2);
    }

    #[test]
    #[cfg_attr(
        not(sccn_cpu_avxvnni),
        ignore = "the CPU that built the tests has no AVX-VNNI"
    )]
    fn avx_vnni_gives_the_bits_of_the_definition() {
        check_depthwise(Path::AvxVnni);
        check_dense(Path::AvxVnni);
    }

    #[test]
    #[cfg_attr(
        not(sccn_cpu_avx512vnni),
        ignore = "the CPU that built the tests has no AVX-512 VNNI"
    )]
    fn avx512_vnni_gives_the_bits_of_the_definition() {
        check_depthwise(Path::Avx512Vnni);
        check_dense(Path::Avx512Vnni);
    }

    #[test]
    fn extreme_values_do_not_saturate() {
        // 25 products of -128 * -128 (2^14 each): an i16 sum of two would overflow
        let g = DepthwiseConv2d {
            kernel: [5, 5],
            stride: [1, 1],
            pad: [0; 4],
        };
        let (c, h, w) = (2, 8, 40);
        let r = vec![Requant::new(1 << 30, 12).unwrap(); c];
        for (kv, xv) in [(-128i8, -128i8), (127, -128), (-128, 127)] {
            let k = vec![kv; c * 25];
            let x = vec![xv; c * h * w];
            let op = DepthwiseI8::new(g.clone(), c, &k, &[0; 2], &r, Clamp::NONE).unwrap();
            let want = naive(&g, &x, (c, h, w), &k, true, &[0; 2], &r, Clamp::NONE);
            // scale 2^-13: +-25 x 2^14 lands near +-50, inside the int8 range
            assert!(
                want.iter().all(|&v| v.unsigned_abs() < 64 && v != 0),
                "{want:?}"
            );
            for path in paths() {
                let mut y = vec![0; want.len()];
                assert!(op.run_on(path, &x, h, w, &mut y, &mut ConvScratch::default()));
                assert_eq!(y, want, "{path:?} {kv} {xv}");
            }
        }
    }

    #[test]
    fn sizes_that_do_not_fit_are_refused() {
        let g = DepthwiseConv2d {
            kernel: [3, 3],
            stride: [1, 1],
            pad: [1; 4],
        };
        let r = [Requant::new(1 << 30, 0).unwrap(); 2];
        assert!(DepthwiseI8::new(g.clone(), 2, &[0; 17], &[0; 2], &r, Clamp::NONE).is_none());
        assert!(DepthwiseI8::new(g.clone(), 2, &[0; 18], &[0; 1], &r, Clamp::NONE).is_none());
        let big = [1 << 30, 0];
        assert!(DepthwiseI8::new(g.clone(), 2, &[0; 18], &big, &r, Clamp::NONE).is_none());
        assert!(DenseI8::new(g.clone(), 8, 2, &[0; 144], &[0; 2], &r, Clamp::NONE).is_none());
        let op = DepthwiseI8::new(g.clone(), 2, &[0; 18], &[2; 2], &r, Clamp::NONE).unwrap();
        let mut s = ConvScratch::default();
        let mut y = vec![0; 2 * 16];
        // one plane for two channels, a short output, a plane that is not whole
        assert!(!op.run(&[0; 16], 4, 4, &mut y[..16], &mut s));
        assert!(!op.run(&[0; 32], 4, 4, &mut y[..31], &mut s));
        assert!(!op.run(&[0; 33], 4, 4, &mut y, &mut s));
        assert!(op.run(&[0; 32], 4, 4, &mut y, &mut s));
        assert!(y.iter().all(|&v| v == 1));
        let dense = DenseI8::new(g, 2, 2, &[0; 36], &[0; 2], &r, Clamp::NONE).unwrap();
        assert!(!dense.run(&[0; 31], 4, 4, &mut y, &mut s));
        assert!(dense.run(&[0; 32], 4, 4, &mut y, &mut s));
    }
}

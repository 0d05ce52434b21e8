//! int8 depthwise convolution ([`DepthwiseI8`], any kernel up to 64 taps and any stride; the
//! nets' 3x3 / 5x5 at stride 1 and 2) and dense convolution of few input channels
//! ([`DenseI8`], the stem), on NCHW planes (see [`crate::int8`] for the arithmetic).
//!
//! How: each input plane is first copied into "grouped" sheets in which one u32 holds the
//! consecutive row values that a group of horizontal taps reads: two as i16 (AVX2 and the
//! reference, for `vpmaddwd`) or four as `x + 128` in u8 (the VNNI paths, for `vpdpbusd`).
//! Sheet `j` holds, for every padded input row and every output column `ox`, the values from
//! padded column `sx * ox + 2j` (or `4j`), one per stride phase of the rows, each row `wo`
//! values long. So for output `i = oy * wo + ox` of a plane, the group of kernel row `ky` and
//! columns `2j..2j + 2` (or `4j..4j + 4`) is the u32 at a fixed offset plus `i`, whatever the
//! stride: a plane's outputs are one flat run, and a run of 8 or 16 outputs is one load and one
//! multiply-add per group (a 5x5 kernel: 10 groups of four, a 3x3 one: 3), with the group
//! count fixed at compile time for the nets' kernels. Padding is in the sheets (written once
//! per geometry), not in the inner loop; the last run of a plane overlaps the one before. A
//! dense convolution sums the groups of `cin` input planes' sheets.

use super::{Clamp, MAX_BIAS, Path, Requant, finish};
use crate::depthwise::DepthwiseConv2d;

/// Most taps (kernel size x input channels for a dense conv) an output sums.
pub const MAX_TAPS: usize = 64;

/// How a sheet packs consecutive row values into one u32.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) enum Pack {
    /// Two values as i16, the first in the low half.
    Pairs,
    /// Four values as `x + 128` in u8, the first in the low byte.
    Quads,
}

impl Pack {
    /// Values per u32.
    pub(crate) const fn width(self) -> usize {
        match self {
            Pack::Pairs => 2,
            Pack::Quads => 4,
        }
    }

    /// A zero input value as a row byte.
    const fn zero_byte(self) -> u8 {
        match self {
            Pack::Pairs => 0,
            Pack::Quads => 0x80,
        }
    }

    /// The pack a path's kernels read.
    pub(crate) fn of(path: Path) -> Self {
        match path {
            Path::AvxVnni | Path::Avx512Vnni => Pack::Quads,
            Path::Reference | Path::Avx2 => Pack::Pairs,
        }
    }

    /// `sum(x * w)` over one group (`x` a sheet value, `w` the group's weights).
    fn dot(self, x: u32, w: u32) -> i32 {
        match self {
            Pack::Pairs => {
                let p = |v: u32, k: u32| i32::from((v >> (16 * k)) as u16 as i16);
                p(x, 0) * p(w, 0) + p(x, 1) * p(w, 1)
            }
            Pack::Quads => (0..4)
                .map(|k| i32::from((x >> (8 * k)) as u8) * i32::from((w >> (8 * k)) as u8 as i8))
                .sum(),
        }
    }

    /// One kernel row's weights `w` (`kw` values) as this pack's groups, zeros past the end.
    fn groups(self, w: &[i8]) -> impl Iterator<Item = u32> + '_ {
        w.chunks(self.width()).map(move |g| {
            g.iter().enumerate().fold(0u32, |acc, (k, &v)| match self {
                Pack::Pairs => acc | (u32::from(v as i16 as u16) << (16 * k)),
                Pack::Quads => acc | (u32::from(v as u8) << (8 * k)),
            })
        })
    }
}

/// One output plane's sums (what the kernels of every path take).
pub(crate) struct Plane<'a> {
    /// The grouped sheets of the input planes.
    pub x: &'a [u32],
    /// Each group's offset into `x` (output `i` reads `x[offs[t] + i]`).
    pub offs: &'a [usize],
    /// Each group's weights.
    pub w: &'a [u32],
    /// Outputs (ho x wo).
    pub hw: usize,
    /// The bias (for quads less 128 x the weight sum).
    pub bias: i32,
    pub rq: Requant,
    pub clamp: Clamp,
    pub pack: Pack,
}

impl Plane<'_> {
    /// Whether every read and write of the plane lies in the slices.
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub fn fits(&self, out: &[i8]) -> bool {
        self.hw >= 1
            && out.len() >= self.hw
            && self.offs.len() == self.w.len()
            && self.offs.iter().all(|&o| o + self.hw <= self.x.len())
    }

    /// The plane in plain Rust.
    fn reference(&self, out: &mut [i8]) {
        for (i, y) in out.iter_mut().take(self.hw).enumerate() {
            let acc = self
                .offs
                .iter()
                .zip(self.w)
                .fold(self.bias, |acc, (&o, &w)| {
                    acc + self.pack.dot(self.x[o + i], w)
                });
            *y = finish(acc, self.rq, self.clamp);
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

/// The sheet layout of one input plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Layout {
    h: usize,
    w: usize,
    ho: usize,
    pub wo: usize,
    /// Rows of one row phase (the padded height / sy, rounded up).
    hq: usize,
    /// Groups per kernel row (= sheets).
    pub nq: usize,
    /// One sheet: sy row phases x hq rows x wo (u32).
    sheet: usize,
    /// All sheets of one input plane (u32).
    size: usize,
    /// The padded row the sheets are packed from: the left padding, the input row, then the
    /// padding value as far as the last sheet reads, plus 32 bytes for the SIMD loads.
    row_len: usize,
    pub pack: Pack,
}

fn layout(g: &DepthwiseConv2d, h: usize, w: usize, pack: Pack) -> Option<Layout> {
    let [ho, wo] = g.output_hw(h, w)?;
    if h * w == 0 {
        return None;
    }
    let [sy, sx] = g.stride;
    let hq = (h + g.pad[0] + g.pad[2]).div_ceil(sy);
    let gw = pack.width();
    let nq = g.kernel[1].div_ceil(gw);
    let sheet = sy * hq * wo;
    // one past the last value the last sheet packs
    let reach = gw * nq + sx * (wo - 1);
    Some(Layout {
        h,
        w,
        ho,
        wo,
        hq,
        nq,
        sheet,
        size: nq * sheet,
        row_len: (g.pad[1] + w).max(reach) + 32,
        pack,
    })
}

/// The offsets of one input plane's groups (kernel rows, then the groups of a row), the plane's
/// sheets starting at `base`.
fn group_offsets(g: &DepthwiseConv2d, l: &Layout, base: usize, offs: &mut Vec<usize>) {
    let sy = g.stride[0];
    for ky in 0..g.kernel[0] {
        let row = ((ky % sy) * l.hq + ky / sy) * l.wo;
        offs.extend((0..l.nq).map(|j| base + j * l.sheet + row));
    }
}

/// The sheets and the padded row between calls: filled with the padding value when the
/// geometry changes (every plane of one geometry writes the same positions, so the padding
/// stays in place).
#[derive(Debug, Default, Clone)]
pub struct ConvScratch {
    buf: Vec<u32>,
    row: Vec<u8>,
    key: Option<(DepthwiseConv2d, usize, usize, usize, Pack)>,
}

impl ConvScratch {
    fn prepare(
        &mut self,
        g: &DepthwiseConv2d,
        l: &Layout,
        planes: usize,
    ) -> (&mut [u32], &mut [u8]) {
        let key = (g.clone(), l.h, l.w, planes, l.pack);
        if self.key.as_ref() != Some(&key) {
            let z = l.pack.zero_byte();
            self.buf.clear();
            self.buf.resize(planes * l.size, u32::from_ne_bytes([z; 4]));
            self.row.clear();
            self.row.resize(l.row_len, z);
            self.key = Some(key);
        }
        (&mut self.buf, &mut self.row)
    }
}

/// Value `u` of `dst`: the `pack.width()` values of `row` from `sx * u` (the plain Rust form
/// of the SIMD packing).
pub(crate) fn pack_row(row: &[u8], sx: usize, pack: Pack, dst: &mut [u32]) {
    for (u, d) in dst.iter_mut().enumerate() {
        let s = &row[sx * u..];
        *d = match pack {
            Pack::Pairs => {
                u32::from(s[0] as i8 as i16 as u16) | (u32::from(s[1] as i8 as i16 as u16) << 16)
            }
            Pack::Quads => u32::from_le_bytes([s[0], s[1], s[2], s[3]]),
        };
    }
}

/// Packs the `h x w` plane `x` into its sheets `sheets` (`row`: the padded row buffer) with
/// `pack(row from the sheet's first column, dst)` for each sheet row; the loop every path
/// shares (the x86_64 one inlines it into its SIMD code).
#[inline(always)]
pub(crate) fn pack_rows(
    g: &DepthwiseConv2d,
    l: &Layout,
    x: &[i8],
    sheets: &mut [u32],
    row: &mut [u8],
    mut pack: impl FnMut(&[u8], &mut [u32]),
) {
    let sy = g.stride[0];
    let (pt, pl) = (g.pad[0], g.pad[1]);
    let (gw, flip) = (l.pack.width(), l.pack.zero_byte());
    for (y, src) in x.chunks_exact(l.w).take(l.h).enumerate() {
        for (d, &v) in row[pl..pl + l.w].iter_mut().zip(src) {
            *d = v as u8 ^ flip;
        }
        let py = y + pt;
        let at = ((py % sy) * l.hq + py / sy) * l.wo;
        for j in 0..l.nq {
            let s = j * l.sheet + at;
            pack(&row[gw * j..], &mut sheets[s..s + l.wo]);
        }
    }
}

/// [`pack_rows`] on `path`: plain Rust on the reference path, else SIMD where the stride and
/// size have it.
fn pack_plane(
    g: &DepthwiseConv2d,
    l: &Layout,
    path: Path,
    x: &[i8],
    sheets: &mut [u32],
    row: &mut [u8],
) {
    #[cfg(target_arch = "x86_64")]
    if path != Path::Reference && super::x86::pack_plane(g, l, x, sheets, row) {
        return;
    }
    let _ = path;
    let sx = g.stride[1];
    pack_rows(g, l, x, sheets, row, |src, dst| {
        pack_row(src, sx, l.pack, dst)
    });
}

/// What both ops hold: the weights as groups of both packs, the biases, the requantisations and
/// the activation, for outputs that each sum `cin` input planes.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Kernel {
    geometry: DepthwiseConv2d,
    cin: usize,
    /// `[outputs][cin][kh][groups]` pairs.
    pairs: Vec<u32>,
    /// The same as quads.
    quads: Vec<u32>,
    bias: Vec<i32>,
    /// `bias - 128 * sum(w)`: the bias for inputs offset to u8.
    bias_u8: Vec<i32>,
    requant: Vec<Requant>,
    clamp: Clamp,
}

impl Kernel {
    /// `None` when the sizes do not match, an output sums more than [`MAX_TAPS`] taps, a
    /// stride is 0 or a |bias| exceeds [`MAX_BIAS`].
    fn new(
        geometry: DepthwiseConv2d,
        cin: usize,
        weights: &[i8],
        bias: &[i32],
        requant: &[Requant],
        clamp: Clamp,
    ) -> Option<Self> {
        let n = bias.len();
        let [kh, kw] = geometry.kernel;
        let taps = cin * kh * kw;
        if n == 0
            || taps == 0
            || taps > MAX_TAPS
            || geometry.stride.contains(&0)
            || weights.len() != n * taps
            || requant.len() != n
            || bias.iter().any(|b| b.unsigned_abs() > MAX_BIAS as u32)
        {
            return None;
        }
        let grouped = |p: Pack| weights.chunks_exact(kw).flat_map(|r| p.groups(r)).collect();
        let bias_u8 = bias
            .iter()
            .zip(weights.chunks_exact(taps))
            .map(|(&b, w)| b - 128 * w.iter().map(|&v| i32::from(v)).sum::<i32>())
            .collect();
        Some(Self {
            pairs: grouped(Pack::Pairs),
            quads: grouped(Pack::Quads),
            geometry,
            cin,
            bias: bias.to_vec(),
            bias_u8,
            requant: requant.to_vec(),
            clamp,
        })
    }

    /// Runs on `units` of `cin` input planes each (`x`), giving `per_unit` output planes each
    /// (`out`), output plane k of unit u computed with the parameters of output
    /// `channel(u, k)`; how many output planes ran on SIMD code, or `None` when the sizes do
    /// not fit.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &self,
        path: Path,
        x: &[i8],
        (h, w): (usize, usize),
        out: &mut [i8],
        scratch: &mut ConvScratch,
        per_unit: usize,
        channel: impl Fn(usize, usize) -> usize,
    ) -> Option<usize> {
        let g = &self.geometry;
        let pack = Pack::of(path);
        let l = layout(g, h, w, pack)?;
        let (isz, osz) = (self.cin * h * w, per_unit * l.ho * l.wo);
        let units = x.len() / isz;
        if x.len() != units * isz || out.len() != units * osz {
            return None;
        }
        let mut offs = Vec::with_capacity(MAX_TAPS);
        for c in 0..self.cin {
            group_offsets(g, &l, c * l.size, &mut offs);
        }
        let ng = offs.len();
        let (w_all, b_all) = match pack {
            Pack::Pairs => (&self.pairs, &self.bias),
            Pack::Quads => (&self.quads, &self.bias_u8),
        };
        let (sheets, row) = scratch.prepare(g, &l, self.cin);
        let mut simd = 0;
        for (u, (xu, yu)) in x
            .chunks_exact(isz)
            .zip(out.chunks_exact_mut(osz))
            .enumerate()
        {
            for (xc, sc) in xu.chunks_exact(h * w).zip(sheets.chunks_exact_mut(l.size)) {
                pack_plane(g, &l, path, xc, sc, row);
            }
            for (k, yo) in yu.chunks_exact_mut(l.ho * l.wo).enumerate() {
                let c = channel(u, k);
                let ran = Plane {
                    x: sheets,
                    offs: &offs,
                    w: &w_all[c * ng..(c + 1) * ng],
                    hw: l.ho * l.wo,
                    bias: b_all[c],
                    rq: self.requant[c],
                    clamp: self.clamp,
                    pack,
                }
                .run(path, yo);
                simd += usize::from(ran);
            }
        }
        Some(simd)
    }
}

/// The int8 convolutions of this module: input and output planes as the op says, each output
/// plane run on one path.
pub trait ConvI8 {
    /// Runs on `path` (the reference where the CPU lacks it), giving how many output planes
    /// ran on its SIMD code; `None` (nothing written) when the sizes do not fit.
    fn run_counted(
        &self,
        path: Path,
        x: &[i8],
        h: usize,
        w: usize,
        out: &mut [i8],
        scratch: &mut ConvScratch,
    ) -> Option<usize>;

    /// Runs with [`Path::best`]; false (nothing written) when the sizes do not fit.
    fn run(&self, x: &[i8], h: usize, w: usize, out: &mut [i8], scratch: &mut ConvScratch) -> bool {
        self.run_on(Path::best(), x, h, w, out, scratch)
    }

    /// [`Self::run`] on the given path (the reference where the CPU lacks it).
    fn run_on(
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
}

/// A depthwise convolution on int8 data (see the module docs): runs on consecutive `h x w`
/// planes (any number of images; plane p is channel p % channels).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DepthwiseI8 {
    /// Channels.
    pub channels: usize,
    kernel: Kernel,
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
        if bias.len() != channels {
            return None;
        }
        Some(Self {
            channels,
            kernel: Kernel::new(geometry, 1, weights, bias, requant, clamp)?,
        })
    }

    /// Kernel size, stride and padding.
    pub fn geometry(&self) -> &DepthwiseConv2d {
        &self.kernel.geometry
    }
}

impl ConvI8 for DepthwiseI8 {
    fn run_counted(
        &self,
        path: Path,
        x: &[i8],
        h: usize,
        w: usize,
        out: &mut [i8],
        scratch: &mut ConvScratch,
    ) -> Option<usize> {
        let planes = x.len() / (h * w).max(1);
        if !planes.is_multiple_of(self.channels) {
            return None;
        }
        let c = self.channels;
        self.kernel
            .run(path, x, (h, w), out, scratch, 1, |p, _| p % c)
    }
}

/// A dense (group 1) convolution of few input channels on int8 data (see the module docs):
/// `x` is `[images][cin][h][w]`, `out` `[images][cout][ho][wo]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DenseI8 {
    /// Output channels.
    pub cout: usize,
    kernel: Kernel,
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
        if cin == 0 || bias.len() != cout {
            return None;
        }
        Some(Self {
            cout,
            kernel: Kernel::new(geometry, cin, weights, bias, requant, clamp)?,
        })
    }

    /// Kernel size, stride and padding.
    pub fn geometry(&self) -> &DepthwiseConv2d {
        &self.kernel.geometry
    }

    /// Input channels.
    pub fn cin(&self) -> usize {
        self.kernel.cin
    }
}

impl ConvI8 for DenseI8 {
    fn run_counted(
        &self,
        path: Path,
        x: &[i8],
        h: usize,
        w: usize,
        out: &mut [i8],
        scratch: &mut ConvScratch,
    ) -> Option<usize> {
        self.kernel
            .run(path, x, (h, w), out, scratch, self.cout, |_, k| k)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::int8::test_util::{int8s, int32s, path_tests, paths, requants};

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

    /// How many of `planes` output planes a SIMD path must run: those of 8 outputs or more.
    fn simd_planes(path: Path, g: &DepthwiseConv2d, h: usize, w: usize, planes: usize) -> usize {
        let [ho, wo] = g.output_hw(h, w).unwrap();
        if path == Path::Reference || ho * wo < 8 {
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

    fn check(path: Path) {
        check_depthwise(path);
        check_dense(path);
    }

    path_tests!(check);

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

//! A PNG writer for images that are mostly zero outside a box: masks and coord images.
//!
//! Why not the png crate here: a full-size 640 x 480 16-bit RGB coord image is 1.8 MB of which
//! an object covers a few per cent, and the png crate filters, checksums and deflates every
//! zero byte (about 0.5 ms per file, 7 coord and 14 mask files per image). Here a run of zero
//! bytes, however long and across however many rows, costs O(run / 258) bits of output and O(1)
//! work for its checksum, and a zero row costs O(1).
//!
//! The stream is standard PNG (any decoder reads it): every row has filter type None, the
//! IDAT holds one zlib stream of one fixed-Huffman deflate block in which runs of a byte value
//! (zeros, the 255s inside a mask) are length-distance matches at distance 1 and all other
//! bytes are literals. Files are a little
//! larger than the png crate's for dense content and smaller for the zero areas. (Contour
//! maps stay with the png crate: its Up filter turns their thin edges into zeros, which this
//! writer would send as literals: measured 0.59 ms and 42 kB against 0.32 ms and 22 kB.)

use simd_adler32::Adler32;

/// PNG signature (8 bytes).
const SIGNATURE: [u8; 8] = [137, 80, 78, 71, 13, 10, 26, 10];
/// Adler-32 modulus.
const ADLER_MOD: u64 = 65521;
/// Longest deflate match (bytes).
const MAX_MATCH: usize = 258;

/// Pixel layout of a sparse PNG.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SparseKind {
    /// 8-bit grey, one byte per pixel.
    Gray8,
    /// 16-bit RGB, six big-endian sample bytes per pixel.
    Rgb16,
}

impl SparseKind {
    /// Bytes per pixel.
    pub fn bytes_per_px(self) -> usize {
        match self {
            SparseKind::Gray8 => 1,
            SparseKind::Rgb16 => 6,
        }
    }

    /// (bit depth, PNG colour type).
    fn ihdr(self) -> (u8, u8) {
        match self {
            SparseKind::Gray8 => (8, 0),
            SparseKind::Rgb16 => (16, 2),
        }
    }
}

/// LSB-first bit writer (deflate's bit order).
struct Bits {
    out: Vec<u8>,
    acc: u64,
    n: u32,
}

impl Bits {
    #[inline]
    fn put(&mut self, value: u32, len: u32) {
        self.acc |= u64::from(value) << self.n;
        self.n += len;
        if self.n >= 32 {
            self.out.extend_from_slice(&(self.acc as u32).to_le_bytes());
            self.acc >>= 32;
            self.n -= 32;
        }
    }

    fn finish(mut self) -> Vec<u8> {
        while self.n > 0 {
            self.out.push(self.acc as u8);
            self.acc >>= 8;
            self.n = self.n.saturating_sub(8);
        }
        self.out
    }
}

/// Reverses the low `len` bits (Huffman codes are sent most significant bit first).
const fn reverse(code: u32, len: u32) -> u32 {
    code.reverse_bits() >> (32 - len)
}

/// Fixed-Huffman literal/length code of symbol `s` (0..=287) as (bits to send, length).
const fn fixed_code(s: u32) -> (u32, u32) {
    let (code, len) = if s < 144 {
        (0x30 + s, 8)
    } else if s < 256 {
        (0x190 + s - 144, 9)
    } else if s < 280 {
        (s - 256, 7)
    } else {
        (0xc0 + s - 280, 8)
    };
    (reverse(code, len), len)
}

/// Literal codes of the 256 byte values.
const LITERALS: [(u32, u32); 256] = {
    let mut t = [(0u32, 0u32); 256];
    let mut i = 0;
    while i < 256 {
        t[i] = fixed_code(i as u32);
        i += 1;
    }
    t
};

/// Length symbols 257..=285: (base length, extra bits), RFC 1951 3.2.5.
const LENGTHS: [(u16, u8); 29] = [
    (3, 0),
    (4, 0),
    (5, 0),
    (6, 0),
    (7, 0),
    (8, 0),
    (9, 0),
    (10, 0),
    (11, 1),
    (13, 1),
    (15, 1),
    (17, 1),
    (19, 2),
    (23, 2),
    (27, 2),
    (31, 2),
    (35, 3),
    (43, 3),
    (51, 3),
    (59, 3),
    (67, 4),
    (83, 4),
    (99, 4),
    (115, 4),
    (131, 5),
    (163, 5),
    (195, 5),
    (227, 5),
    (258, 0),
];

/// Code bits of two length-258 matches at distance 1 (symbol 285, distance code 0), 26 bits.
const TWO_LONGEST: u32 = {
    let (code, len) = fixed_code(285);
    let one = code; // followed by five zero bits of the distance code
    one | (one << (len + 5))
};

/// The zlib stream under construction: deflate bits plus the running Adler-32 (a, b).
struct Deflater {
    bits: Bits,
    a: u64,
    b: u64,
    /// Bytes seen but not yet emitted: `pending` copies of `run_byte`.
    pending: usize,
    run_byte: u8,
    /// The last emitted byte (a distance-1 match repeats it); `None` at the start.
    last: Option<u8>,
}

impl Deflater {
    fn new(capacity: usize) -> Self {
        let mut bits = Bits {
            out: Vec::with_capacity(capacity),
            acc: 0,
            n: 0,
        };
        // zlib header: deflate, 32 KiB window, no dictionary, check bits.
        bits.out.extend_from_slice(&[0x78, 0x01]);
        // One final block with the fixed Huffman codes.
        bits.put(0b1, 1);
        bits.put(0b01, 2);
        Self {
            bits,
            a: 1,
            b: 0,
            pending: 0,
            run_byte: 0,
            last: None,
        }
    }

    #[inline]
    fn literal(&mut self, byte: u8) {
        let (code, len) = LITERALS[usize::from(byte)];
        self.bits.put(code, len);
    }

    /// A match of `len` (3..=258) bytes at distance 1.
    fn repeat(&mut self, len: usize) {
        let k = LENGTHS
            .partition_point(|&(base, _)| usize::from(base) <= len)
            .saturating_sub(1);
        let (base, extra) = LENGTHS[k];
        let (code, clen) = fixed_code(257 + k as u32);
        self.bits.put(code, clen);
        if extra > 0 {
            self.bits
                .put((len - usize::from(base)) as u32, u32::from(extra));
        }
        // Distance code 0 (distance 1), five bits, no extra bits.
        self.bits.put(0, 5);
    }

    /// Emits the pending run: a literal unless the last byte already has its value, then
    /// distance-1 matches.
    fn flush(&mut self) {
        let mut n = std::mem::take(&mut self.pending);
        if n == 0 {
            return;
        }
        let x = self.run_byte;
        if self.last != Some(x) {
            self.literal(x);
            n -= 1;
            self.last = Some(x);
        }
        while n >= 2 * MAX_MATCH {
            self.bits.put(TWO_LONGEST, 26);
            n -= 2 * MAX_MATCH;
        }
        if n >= MAX_MATCH {
            self.repeat(MAX_MATCH);
            n -= MAX_MATCH;
        }
        if n >= 3 {
            self.repeat(n);
        } else {
            for _ in 0..n {
                self.literal(x);
            }
        }
    }

    /// Appends `n` zero bytes (O(1): emitted lazily, so runs join across rows).
    #[inline]
    fn zeros(&mut self, n: usize) {
        if n == 0 {
            return;
        }
        // Adler-32: a is unchanged by zeros, b grows by a per byte.
        self.b = (self.b + (n as u64 % ADLER_MOD) * self.a) % ADLER_MOD;
        if self.pending > 0 && self.run_byte != 0 {
            self.flush();
        }
        self.run_byte = 0;
        self.pending += n;
    }

    /// Appends bytes of any value.
    fn bytes(&mut self, data: &[u8]) {
        let mut adler = Adler32::from_checksum(((self.b as u32) << 16) | self.a as u32);
        adler.write(data);
        let sum = adler.finish();
        self.a = u64::from(sum & 0xffff);
        self.b = u64::from(sum >> 16);
        let n = data.len();
        let mut i = 0;
        // Continue the pending run, then emit it.
        while i < n && self.pending > 0 && data[i] == self.run_byte {
            self.pending += 1;
            i += 1;
        }
        if i == n {
            return;
        }
        self.flush();
        // The last group of equal bytes stays pending (it may go on in the next bytes or zero
        // rows); the complete groups before it are emitted: runs of three or more as matches,
        // shorter ones as literals.
        let x_last = data[n - 1];
        let mut tail = n - 1;
        while tail > i && data[tail - 1] == x_last {
            tail -= 1;
        }
        let body = &data[i..tail];
        // The bit state in locals while literals go out (reserve once: a literal is at most
        // 9 bits, so no push below reallocates).
        self.bits.out.reserve(body.len() + body.len() / 8 + 8);
        let (mut acc, mut nb) = (self.bits.acc, self.bits.n);
        let mut k = 0;
        while k < body.len() {
            let x = body[k];
            if body.get(k + 1) == Some(&x) {
                let mut j = k + 2;
                while j < body.len() && body[j] == x {
                    j += 1;
                }
                if j - k >= 3 {
                    // a run: the matches go through `flush`, with the bit state written back
                    (self.bits.acc, self.bits.n) = (acc, nb);
                    if k > 0 {
                        self.last = Some(body[k - 1]);
                    }
                    self.run_byte = x;
                    self.pending = j - k;
                    self.flush();
                    (acc, nb) = (self.bits.acc, self.bits.n);
                    k = j;
                    continue;
                }
            }
            let (code, len) = LITERALS[usize::from(x)];
            acc |= u64::from(code) << nb;
            nb += len;
            if nb >= 32 {
                self.bits.out.extend_from_slice(&(acc as u32).to_le_bytes());
                acc >>= 32;
                nb -= 32;
            }
            k += 1;
        }
        (self.bits.acc, self.bits.n) = (acc, nb);
        if let Some(&b) = body.last() {
            self.last = Some(b);
        }
        self.run_byte = x_last;
        self.pending = n - tail;
    }

    fn finish(mut self) -> Vec<u8> {
        self.flush();
        // End of block.
        let (code, len) = fixed_code(256);
        self.bits.put(code, len);
        let (a, b) = (self.a as u32, self.b as u32);
        let mut out = self.bits.finish();
        out.extend_from_slice(&((b << 16) | a).to_be_bytes());
        out
    }
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    let mut crc = crc32fast::Hasher::new();
    crc.update(kind);
    crc.update(data);
    out.extend_from_slice(&crc.finalize().to_be_bytes());
}

/// Errors of [`encode_sparse_png`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SparsePngError {
    /// Width or height is zero or does not fit PNG's 31-bit sizes.
    #[error("image size {0} x {1} cannot be written as PNG")]
    Size(usize, usize),
    /// A row's content does not fit in the row.
    #[error("row {row}: {len} content bytes at byte {offset} overrun the row of {row_bytes} bytes")]
    Row {
        /// Row (px).
        row: usize,
        /// Byte offset of the content in the row.
        offset: usize,
        /// Content bytes.
        len: usize,
        /// Bytes per row.
        row_bytes: usize,
    },
}

/// Encodes a `w` x `h` px image whose rows are zero except for one span each. `row(v, buf)`
/// writes the non-zero span of row `v` into the empty `buf` (raw PNG sample bytes: 16-bit
/// samples big-endian) and returns its byte offset in the row; leaving `buf` empty means an
/// all-zero row. The span itself may contain zeros.
pub fn encode_sparse_png(
    w: usize,
    h: usize,
    kind: SparseKind,
    mut row: impl FnMut(usize, &mut Vec<u8>) -> usize,
) -> Result<Vec<u8>, SparsePngError> {
    let max = i32::MAX as usize;
    if w == 0 || h == 0 || w > max || h > max {
        return Err(SparsePngError::Size(w, h));
    }
    let row_bytes = w
        .checked_mul(kind.bytes_per_px())
        .filter(|&r| r < max)
        .ok_or(SparsePngError::Size(w, h))?;
    let mut z = Deflater::new(4096);
    let mut span = Vec::with_capacity(row_bytes);
    for v in 0..h {
        span.clear();
        let offset = row(v, &mut span);
        if span.is_empty() {
            // Filter byte and row, all zero.
            z.zeros(1 + row_bytes);
            continue;
        }
        let end = offset.checked_add(span.len()).filter(|&e| e <= row_bytes);
        let Some(end) = end else {
            return Err(SparsePngError::Row {
                row: v,
                offset,
                len: span.len(),
                row_bytes,
            });
        };
        z.zeros(1 + offset);
        z.bytes(&span);
        z.zeros(row_bytes - end);
    }
    let idat = z.finish();
    let (depth, color) = kind.ihdr();
    let mut ihdr = Vec::with_capacity(13);
    ihdr.extend_from_slice(&(w as u32).to_be_bytes());
    ihdr.extend_from_slice(&(h as u32).to_be_bytes());
    ihdr.extend_from_slice(&[depth, color, 0, 0, 0]);
    let mut out = Vec::with_capacity(idat.len() + 64);
    out.extend_from_slice(&SIGNATURE);
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &idat);
    chunk(&mut out, b"IEND", &[]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn decode(bytes: &[u8]) -> (png::OutputInfo, Vec<u8>) {
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = dec.read_info().expect("header");
        let mut buf = vec![0u8; reader.output_buffer_size().expect("size")];
        let info = reader.next_frame(&mut buf).expect("frame");
        buf.truncate(info.buffer_size());
        (info, buf)
    }

    /// A random image of `w` x `h` px, zero outside a box, with runs of zeros, of 255 and of
    /// random bytes inside it.
    fn random_boxed(rng: &mut Rng, w: usize, h: usize, bpp: usize) -> Vec<u8> {
        let mut img = vec![0u8; w * h * bpp];
        let (x0, y0) = (rng.below(w), rng.below(h));
        let (x1, y1) = (x0 + rng.below(w - x0) + 1, y0 + rng.below(h - y0) + 1);
        for v in y0..y1 {
            let mut u = x0 * bpp;
            while u < x1 * bpp {
                let run = 1 + rng.below(300);
                let kind = rng.below(3);
                for x in img[v * w * bpp + u..v * w * bpp + (x1 * bpp).min(u + run)].iter_mut() {
                    *x = match kind {
                        0 => 0,
                        1 => 255,
                        _ => 1 + rng.below(255) as u8,
                    };
                }
                u += run;
            }
        }
        img
    }

    fn encode_full(img: &[u8], w: usize, h: usize, kind: SparseKind) -> Vec<u8> {
        let rb = w * kind.bytes_per_px();
        encode_sparse_png(w, h, kind, |v, buf| {
            buf.extend_from_slice(&img[v * rb..(v + 1) * rb]);
            0
        })
        .expect("encode")
    }

    #[test]
    fn decodes_to_the_same_pixels_for_random_sparse_and_dense_images() {
        let mut rng = Rng::new(7);
        for case in 0..60 {
            let (w, h) = (1 + rng.below(700), 1 + rng.below(90));
            let kind = if case % 2 == 0 {
                SparseKind::Gray8
            } else {
                SparseKind::Rgb16
            };
            let bpp = kind.bytes_per_px();
            let img = if case % 5 == 4 {
                (0..w * h * bpp).map(|_| rng.below(256) as u8).collect()
            } else {
                random_boxed(&mut rng, w, h, bpp)
            };
            let (info, px) = decode(&encode_full(&img, w, h, kind));
            assert_eq!((info.width as usize, info.height as usize), (w, h));
            assert_eq!(px, img, "case {case}: {w} x {h} {kind:?}");
        }
    }

    #[test]
    fn all_zero_rows_and_spans_at_the_row_ends_round_trip() {
        let (w, h) = (640, 480);
        let zeros = vec![0u8; w * h];
        let bytes = encode_sparse_png(w, h, SparseKind::Gray8, |_, _| 0).expect("encode");
        assert_eq!(decode(&bytes).1, zeros);
        // A zero image costs about 13 bits per 258 bytes.
        assert!(bytes.len() < 2500, "{} bytes", bytes.len());
        let mut img = zeros.clone();
        img[0] = 255;
        img[w * h - 1] = 9;
        img[w - 1] = 3;
        img[w * 7] = 1;
        let (_, px) = decode(&encode_full(&img, w, h, SparseKind::Gray8));
        assert_eq!(px, img);
    }

    #[test]
    fn every_match_length_is_coded_right() {
        // Runs of 1 ..= 800 zeros and of 255 between other bytes, in one row.
        let mut row = Vec::new();
        for n in 1..=800 {
            row.push(7u8);
            row.extend(std::iter::repeat_n(0u8, n));
            row.extend(std::iter::repeat_n(255u8, n));
        }
        let w = row.len();
        let (_, px) = decode(&encode_full(&row, w, 1, SparseKind::Gray8));
        assert_eq!(px, row);
    }

    #[test]
    fn bad_sizes_and_overlong_rows_are_errors() {
        assert_eq!(
            encode_sparse_png(0, 5, SparseKind::Gray8, |_, _| 0),
            Err(SparsePngError::Size(0, 5))
        );
        let r = encode_sparse_png(4, 2, SparseKind::Rgb16, |v, buf| {
            buf.extend_from_slice(&[1; 6]);
            if v == 1 { 20 } else { 0 }
        });
        assert!(matches!(r, Err(SparsePngError::Row { row: 1, .. })));
    }
}

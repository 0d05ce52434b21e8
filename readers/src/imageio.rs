//! Image files through the `image` crate: PNG, JPEG and binary PPM / PGM (P6 / P5: a camera's raw
//! frame, decoded with a copy) in as packed RGB8, PNG out.

use std::path::{Path, PathBuf};

/// Why an image could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ImageIoError {
    /// The file could not be opened or read.
    #[error("cannot read image {path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// The file is not a decodable PNG / JPEG / PPM (unknown format, truncated, corrupt).
    #[error("cannot decode image {path}: {source}")]
    Decode {
        /// File.
        path: PathBuf,
        /// Decoder error.
        source: image::ImageError,
    },
    /// The image has a zero side.
    #[error("image {path} is empty ({width}x{height})")]
    Empty {
        /// File.
        path: PathBuf,
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// The file, or the image its header describes, is over a limit of [`crate::limits`]
    /// ([`IMAGE_FILE_BYTES`](crate::limits::IMAGE_FILE_BYTES),
    /// [`IMAGE_SIDE`](crate::limits::IMAGE_SIDE), [`IMAGE_PIXELS`](crate::limits::IMAGE_PIXELS)).
    #[error("image {path}: {source}")]
    TooLarge {
        /// File.
        path: PathBuf,
        /// The limit.
        source: crate::limits::LimitError,
    },
    /// Writing failed.
    #[error("cannot write image {path}: {source}")]
    Write {
        /// File.
        path: PathBuf,
        /// Encoder / OS error.
        source: image::ImageError,
    },
    /// The buffer does not hold width x height x channels bytes.
    #[error("cannot write image {path}: buffer of {len} bytes for {width}x{height}x{channels}")]
    BadBuffer {
        /// File.
        path: PathBuf,
        /// Buffer length, bytes.
        len: usize,
        /// Width, px.
        width: usize,
        /// Height, px.
        height: usize,
        /// Channels (1 or 3).
        channels: usize,
    },
}

/// An owned, packed 8-bit RGB image (R, G, B per pixel, row-major, stride 3 x width).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    /// Width, px (>= 1).
    pub width: usize,
    /// Height, px (>= 1).
    pub height: usize,
    /// 3 x width x height bytes.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// A black image.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0; width * height * 3],
        }
    }

    /// A core view of the pixels.
    pub fn view(&self) -> Result<sccn_core::image::Rgb8View<'_>, sccn_core::image::ImageError> {
        sccn_core::image::Rgb8View::packed(&self.data, self.width, self.height)
    }

    /// Sets pixel (x, y) when inside; ignores points outside (drawing clips).
    #[inline]
    pub fn put(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.data[i..i + 3].copy_from_slice(&rgb);
        }
    }

    /// Pixel (x, y), or `None` outside.
    pub fn get(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        if x < self.width && y < self.height {
            let i = (y * self.width + x) * 3;
            Some([self.data[i], self.data[i + 1], self.data[i + 2]])
        } else {
            None
        }
    }

    /// Writes the image as an 8-bit RGB PNG.
    pub fn save_png(&self, path: &Path) -> Result<(), ImageIoError> {
        save_png(path, &self.data, self.width, self.height, 3)
    }
}

/// Reads a PNG, JPEG or PPM / PGM (format from the content) as packed RGB8; grey, alpha and
/// 16-bit images are converted. A file over [`IMAGE_FILE_BYTES`](crate::limits::IMAGE_FILE_BYTES)
/// is refused unread, an image over [`IMAGE_SIDE`](crate::limits::IMAGE_SIDE) or
/// [`IMAGE_PIXELS`](crate::limits::IMAGE_PIXELS) before its pixels are decoded.
pub fn load_rgb(path: &Path) -> Result<RgbImage, ImageIoError> {
    let bytes =
        crate::limits::read_file(path, crate::limits::IMAGE_FILE_BYTES).map_err(|e| match e {
            crate::limits::ReadError::Io(source) => ImageIoError::Io {
                path: path.to_path_buf(),
                source,
            },
            crate::limits::ReadError::TooLarge(source) => ImageIoError::TooLarge {
                path: path.to_path_buf(),
                source,
            },
        })?;
    decode_rgb(path, &bytes)
}

/// Checks an image size against [`IMAGE_SIDE`](crate::limits::IMAGE_SIDE) and
/// [`IMAGE_PIXELS`](crate::limits::IMAGE_PIXELS).
pub fn check_size(width: u64, height: u64) -> Result<(), crate::limits::LimitError> {
    use crate::limits::{IMAGE_PIXELS, IMAGE_SIDE};
    IMAGE_SIDE.check(width.max(height))?;
    IMAGE_PIXELS.check(width.saturating_mul(height))
}

/// Decodes image bytes (PNG, JPEG or PPM / PGM, told apart by their first bytes); `path` names
/// the source in errors. The size in the header is checked ([`check_size`]) before any pixel
/// buffer is made.
pub fn decode_rgb(path: &Path, bytes: &[u8]) -> Result<RgbImage, ImageIoError> {
    let decode = |source| ImageIoError::Decode {
        path: path.to_path_buf(),
        source,
    };
    let reader = || {
        image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| decode(image::ImageError::IoError(e)))
    };
    let (w, h) = reader()?.into_dimensions().map_err(decode)?;
    check_size(u64::from(w), u64::from(h)).map_err(|source| ImageIoError::TooLarge {
        path: path.to_path_buf(),
        source,
    })?;
    let mut reader = reader()?;
    // The decoder's own bounds too (its default allocation cap stays), in case a format's
    // header and data disagree.
    let mut limits = image::Limits::default();
    let side = u32::try_from(crate::limits::IMAGE_SIDE.value).unwrap_or(u32::MAX);
    limits.max_image_width = Some(side);
    limits.max_image_height = Some(side);
    reader.limits(limits);
    let img = reader.decode().map_err(decode)?;
    // An RGB8 image (PNG, JPEG, PPM) is moved out, not copied.
    let rgb = img.into_rgb8();
    let (w, h) = rgb.dimensions();
    if w == 0 || h == 0 {
        return Err(ImageIoError::Empty {
            path: path.to_path_buf(),
            width: w,
            height: h,
        });
    }
    Ok(RgbImage {
        width: w as usize,
        height: h as usize,
        data: rgb.into_raw(),
    })
}

/// Largest side of a frame in a PNM stream, px ([`crate::limits::IMAGE_SIDE`]; a frame is also
/// held to [`crate::limits::IMAGE_PIXELS`]).
pub const PNM_STREAM_MAX_SIDE: usize = crate::limits::IMAGE_SIDE.value as usize;

/// Why a frame of a PNM stream ([`read_pnm_frame`]) could not be read. The stream cannot be
/// resynchronised after any of these (the next frame's start is unknown).
#[derive(Debug, thiserror::Error)]
pub enum PnmStreamError {
    /// Reading the stream failed.
    #[error("cannot read the frame stream: {0}")]
    Io(#[from] std::io::Error),
    /// The header is not a binary PPM / PGM one that sccn reads.
    #[error("bad PNM frame header: {0}")]
    Header(String),
    /// The stream ended inside a frame.
    #[error("the frame stream ended inside a frame ({got} of {expected} bytes)")]
    Truncated {
        /// Bytes of pixel data the header announced.
        expected: usize,
        /// Bytes there were.
        got: usize,
    },
}

/// Reads the next frame of a stream of binary PNM images written one after another (P6 RGB or
/// P5 grey, maxval 255, as `ffmpeg -f image2pipe -vcodec ppm -` writes them) as packed RGB8.
/// `Ok(None)` at the end of the stream before a frame starts (whitespace before it is skipped).
pub fn read_pnm_frame<R: std::io::BufRead>(r: &mut R) -> Result<Option<RgbImage>, PnmStreamError> {
    // Skip whitespace between frames; end of input here is the stream's end.
    let first = loop {
        let buf = r.fill_buf()?;
        let Some(&b) = buf.first() else {
            return Ok(None);
        };
        r.consume(1);
        if !b.is_ascii_whitespace() {
            break b;
        }
    };
    let mut second = [0u8; 1];
    r.read_exact(&mut second).map_err(|_| {
        PnmStreamError::Header(String::from("the stream ended in the magic number"))
    })?;
    let channels = match &[first, second[0]] {
        b"P6" => 3,
        b"P5" => 1,
        m => {
            return Err(PnmStreamError::Header(format!(
                "magic {:?} (binary PPM P6 or PGM P5 expected)",
                String::from_utf8_lossy(m)
            )));
        }
    };
    let width = pnm_header_number(r, "width")?;
    let height = pnm_header_number(r, "height")?;
    let maxval = pnm_header_number(r, "maxval")?;
    if maxval != 255 {
        return Err(PnmStreamError::Header(format!(
            "maxval {maxval} (only 255, 8-bit)"
        )));
    }
    if width == 0 || height == 0 {
        return Err(PnmStreamError::Header(format!(
            "size {width}x{height} (at least 1 px a side)"
        )));
    }
    check_size(width, height)
        .map_err(|e| PnmStreamError::Header(format!("size {width}x{height}: {e}")))?;
    // Within the limits checked above: no overflow, and a few hundred MB at most.
    let (width, height) = (width as usize, height as usize);
    let expected = width * height * channels;
    // Grown as the bytes come (up to a 640 x 480 RGB frame reserved at once), so that a
    // corrupt header announcing a huge frame costs no more memory than the bytes really sent.
    let mut pixels = Vec::with_capacity(expected.min(640 * 480 * 3));
    let mut limited = std::io::Read::take(&mut *r, expected as u64);
    std::io::Read::read_to_end(&mut limited, &mut pixels)?;
    if pixels.len() < expected {
        return Err(PnmStreamError::Truncated {
            expected,
            got: pixels.len(),
        });
    }
    let data = if channels == 3 {
        pixels
    } else {
        pixels.iter().flat_map(|&g| [g, g, g]).collect()
    };
    Ok(Some(RgbImage {
        width,
        height,
        data,
    }))
}

/// One decimal header field of a PNM header: whitespace and `#` comments before it, one
/// whitespace byte after it (after maxval that byte is the last of the header). A value past
/// `u64` saturates (the caller's limits refuse it).
fn pnm_header_number<R: std::io::BufRead>(r: &mut R, what: &str) -> Result<u64, PnmStreamError> {
    let ended = || PnmStreamError::Header(format!("the stream ended before the {what}"));
    let mut byte = [0u8; 1];
    let mut next = |r: &mut R| -> Result<u8, PnmStreamError> {
        r.read_exact(&mut byte).map_err(|_| ended())?;
        Ok(byte[0])
    };
    let mut b = next(r)?;
    loop {
        if b == b'#' {
            while b != b'\n' {
                b = next(r)?;
            }
        } else if !b.is_ascii_whitespace() {
            break;
        }
        b = next(r)?;
    }
    let mut value: u64 = 0;
    let mut digits = 0;
    while b.is_ascii_digit() {
        value = value.saturating_mul(10).saturating_add(u64::from(b - b'0'));
        digits += 1;
        b = next(r)?;
    }
    if digits == 0 || !b.is_ascii_whitespace() {
        return Err(PnmStreamError::Header(format!(
            "{what}: byte {:?} where a number was expected",
            char::from(b)
        )));
    }
    Ok(value)
}

/// Writes a packed 8-bit PNG with 1 (grey) or 3 (RGB) channels.
pub fn save_png(
    path: &Path,
    data: &[u8],
    width: usize,
    height: usize,
    channels: usize,
) -> Result<(), ImageIoError> {
    let bad = || ImageIoError::BadBuffer {
        path: path.to_path_buf(),
        len: data.len(),
        width,
        height,
        channels,
    };
    let color = match channels {
        1 => image::ExtendedColorType::L8,
        3 => image::ExtendedColorType::Rgb8,
        _ => return Err(bad()),
    };
    if width
        .checked_mul(height)
        .and_then(|v| v.checked_mul(channels))
        != Some(data.len())
        || width == 0
        || height == 0
    {
        return Err(bad());
    }
    let (w, h) = (
        u32::try_from(width).map_err(|_| bad())?,
        u32::try_from(height).map_err(|_| bad())?,
    );
    image::save_buffer_with_format(path, data, w, h, color, image::ImageFormat::Png).map_err(
        |source| ImageIoError::Write {
            path: path.to_path_buf(),
            source,
        },
    )
}

#[cfg(test)]
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;

    fn png_bytes(w: u32, h: u32) -> Vec<u8> {
        let mut img = image::RgbImage::new(w, h);
        for (x, y, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb([x as u8, y as u8, 7]);
        }
        let mut out = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
            .expect("encode");
        out
    }

    #[test]
    fn png_roundtrip_pixels() {
        let img = decode_rgb(Path::new("a.png"), &png_bytes(5, 4)).expect("decodes");
        assert_eq!((img.width, img.height), (5, 4));
        assert_eq!(img.get(3, 2), Some([3, 2, 7]));
    }

    #[test]
    fn jpeg_decodes_to_rgb() {
        let mut img = image::RgbImage::new(16, 8);
        for p in img.pixels_mut() {
            *p = image::Rgb([200, 100, 50]);
        }
        let mut out = Vec::new();
        img.write_to(
            &mut std::io::Cursor::new(&mut out),
            image::ImageFormat::Jpeg,
        )
        .expect("encode jpeg");
        let d = decode_rgb(Path::new("a.jpg"), &out).expect("decodes");
        assert_eq!((d.width, d.height), (16, 8));
        let p = d.get(8, 4).expect("inside");
        assert!(
            (p[0] as i32 - 200).abs() < 8 && (p[2] as i32 - 50).abs() < 8,
            "{p:?}"
        );
    }

    /// A binary PPM (P6) as a camera writes it: header, then the RGB bytes.
    fn ppm_bytes(w: usize, h: usize) -> Vec<u8> {
        let mut out = format!("P6\n{w} {h}\n255\n").into_bytes();
        for y in 0..h {
            for x in 0..w {
                out.extend_from_slice(&[x as u8, y as u8, 9]);
            }
        }
        out
    }

    #[test]
    fn ppm_and_pgm_decode_exactly_and_a_cut_one_is_an_error() {
        let bytes = ppm_bytes(6, 5);
        let img = decode_rgb(Path::new("a.ppm"), &bytes).expect("decodes");
        assert_eq!((img.width, img.height), (6, 5));
        assert_eq!(img.get(4, 3), Some([4, 3, 9]));
        assert_eq!(&img.data[..], &bytes[bytes.len() - 6 * 5 * 3..]);
        // Grey (P5) becomes R = G = B.
        let mut pgm = b"P5\n2 1\n255\n".to_vec();
        pgm.extend_from_slice(&[17, 200]);
        let g = decode_rgb(Path::new("a.pgm"), &pgm).expect("decodes");
        assert_eq!(g.get(1, 0), Some([200, 200, 200]));
        let e = decode_rgb(Path::new("cut.ppm"), &bytes[..bytes.len() - 7]).expect_err("cut");
        assert!(matches!(e, ImageIoError::Decode { .. }), "{e}");
        assert!(e.to_string().contains("cut.ppm"));
    }

    #[test]
    fn a_pnm_stream_gives_its_frames_then_ends() {
        let mut bytes = ppm_bytes(3, 2);
        // A second frame: grey, with a comment, after a newline.
        bytes.extend_from_slice(b"\nP5 # the camera's comment\n2\n1 255\n");
        bytes.extend_from_slice(&[10, 250]);
        let mut r = std::io::Cursor::new(bytes);
        let a = read_pnm_frame(&mut r).expect("reads").expect("frame 1");
        assert_eq!((a.width, a.height), (3, 2));
        assert_eq!(a.get(2, 1), Some([2, 1, 9]));
        let b = read_pnm_frame(&mut r).expect("reads").expect("frame 2");
        assert_eq!(b.data, vec![10, 10, 10, 250, 250, 250]);
        assert!(read_pnm_frame(&mut r).expect("clean end").is_none());
        assert!(
            read_pnm_frame(&mut std::io::Cursor::new(b" \n"))
                .expect("clean end")
                .is_none()
        );
    }

    #[test]
    fn a_bad_or_cut_pnm_stream_is_a_typed_error() {
        let full = ppm_bytes(4, 4);
        let cut = &full[..full.len() - 5];
        match read_pnm_frame(&mut std::io::Cursor::new(cut)) {
            Err(PnmStreamError::Truncated { expected, got }) => {
                assert_eq!((expected, got), (48, 43));
            }
            other => panic!("{other:?}"),
        }
        for (bytes, says) in [
            (&b"P3\n1 1\n255\n"[..], "magic"),
            (&b"P6\n1 1\n65535\n"[..], "maxval 65535"),
            (&b"P6\n0 4\n255\n"[..], "size 0x4"),
            (&b"P6\n99999 99999\n255\n"[..], "size 99999x99999"),
            (
                &b"P6\n99999 99999\n255\n"[..],
                "sccn_app::limits::IMAGE_SIDE",
            ),
            (
                &b"P6\n16384 16384\n255\n"[..],
                "sccn_app::limits::IMAGE_PIXELS",
            ),
            (
                &b"P5\n99999999999999999999999 1\n255\n"[..],
                "sccn_app::limits::IMAGE_SIDE",
            ),
            (&b"P6\n12x 4\n255\n"[..], "width: byte 'x'"),
            (&b"P6\n12 "[..], "ended before the height"),
            (&b"P"[..], "magic number"),
        ] {
            let e = read_pnm_frame(&mut std::io::Cursor::new(bytes)).expect_err("bad");
            assert!(matches!(e, PnmStreamError::Header(_)), "{e}");
            assert!(e.to_string().contains(says), "{says}: {e}");
        }
    }

    #[test]
    fn no_byte_string_makes_the_pnm_stream_reader_panic() {
        // Every cut of a valid stream, and 2000 random mutations of it: each read ends in a
        // frame, the stream's end or a typed error (a panic fails the test).
        let mut base = ppm_bytes(5, 3);
        base.extend_from_slice(b"P5\n# c\n4 2\n255\n");
        base.extend_from_slice(&[1; 8]);
        let drain = |bytes: &[u8]| {
            let mut r = std::io::Cursor::new(bytes);
            for _ in 0..bytes.len() + 1 {
                match read_pnm_frame(&mut r) {
                    Ok(Some(img)) => assert_eq!(img.data.len(), img.width * img.height * 3),
                    Ok(None) | Err(_) => return,
                }
            }
            panic!("the reader did not advance");
        };
        for cut in 0..=base.len() {
            drain(&base[..cut]);
        }
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        for _ in 0..2000 {
            let mut bytes = base.clone();
            for _ in 0..3 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let at = (x % bytes.len() as u64) as usize;
                bytes[at] = (x >> 32) as u8;
            }
            drain(&bytes);
        }
    }

    #[test]
    fn truncated_png_is_decode_error() {
        let bytes = png_bytes(64, 64);
        let e = decode_rgb(Path::new("cut.png"), &bytes[..bytes.len() / 2]).expect_err("truncated");
        assert!(matches!(e, ImageIoError::Decode { .. }), "{e}");
        assert!(e.to_string().contains("cut.png"));
        let e = decode_rgb(Path::new("junk.png"), b"not an image at all").expect_err("junk");
        assert!(matches!(e, ImageIoError::Decode { .. }));
    }

    #[test]
    fn an_image_over_the_limits_is_refused_before_its_pixels_are_decoded() {
        // A PNG header claiming 100000 x 100000 px (and nothing else): refused by its size.
        let mut png = b"\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR".to_vec();
        let ihdr = [
            &100_000u32.to_be_bytes()[..],
            &100_000u32.to_be_bytes(),
            &[8, 2, 0, 0, 0],
        ]
        .concat();
        png.extend_from_slice(&ihdr);
        let crc = crc_png(&[b"IHDR".as_slice(), &ihdr].concat());
        png.extend_from_slice(&crc.to_be_bytes());
        // The start of a compressed stream, then the end: the decoder reads the header up to
        // the first IDAT chunk.
        for (kind, data) in [(&b"IDAT"[..], &[0x78u8, 0x9c][..]), (b"IEND", &[])] {
            png.extend_from_slice(&(data.len() as u32).to_be_bytes());
            png.extend_from_slice(kind);
            png.extend_from_slice(data);
            png.extend_from_slice(&crc_png(&[kind, data].concat()).to_be_bytes());
        }
        let e = decode_rgb(Path::new("huge.png"), &png).expect_err("too large");
        assert!(matches!(e, ImageIoError::TooLarge { .. }), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("huge.png") && msg.contains("IMAGE_SIDE"),
            "{msg}"
        );
        // 8192 x 8192: each side within the limit, the pixel count not.
        let e = decode_rgb(Path::new("p.ppm"), b"P6\n8192 8192\n255\n").expect_err("too many");
        assert!(e.to_string().contains("IMAGE_PIXELS"), "{e}");
        // A file over the byte limit is not read (sparse: no disk used).
        let p = std::env::temp_dir().join(format!("sccn-io-{}-big.png", std::process::id()));
        std::fs::File::create(&p)
            .unwrap()
            .set_len(crate::limits::IMAGE_FILE_BYTES.value + 1)
            .unwrap();
        let e = load_rgb(&p).expect_err("file too large");
        assert!(e.to_string().contains("IMAGE_FILE_BYTES"), "{e}");
        std::fs::remove_file(&p).unwrap();
    }

    /// CRC-32 of a PNG chunk (type and data).
    fn crc_png(bytes: &[u8]) -> u32 {
        let mut c = 0xffff_ffffu32;
        for &b in bytes {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }

    #[test]
    fn missing_file_is_io_error() {
        let e = load_rgb(Path::new("/nonexistent/x.png")).expect_err("missing");
        assert!(matches!(e, ImageIoError::Io { .. }));
    }

    #[test]
    fn save_png_checks_buffer() {
        let p = std::env::temp_dir().join(format!("sccn-io-{}.png", std::process::id()));
        assert!(matches!(
            save_png(&p, &[0; 5], 2, 2, 1),
            Err(ImageIoError::BadBuffer { .. })
        ));
        save_png(&p, &[0, 255, 255, 0], 2, 2, 1).expect("writes");
        let back = load_rgb(&p).expect("reads");
        assert_eq!(back.get(1, 0), Some([255, 255, 255]));
        std::fs::remove_file(&p).ok();
    }
}

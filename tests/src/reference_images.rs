//! The Sobel reference test images of `shared/reference/sobel/bench_sobel.py` (integer formulas,
//! any size), shared by the golden tests and the contour bench. (The core's own unit tests keep a
//! copy: a dev-dependency of `sccn-core` on this crate would build a second `sccn-core`.)

/// `test_image_gray(w, h)` of `bench_sobel.py`: 8-bit gray, row-major, `w x h` bytes.
pub fn sobel_test_gray(w: usize, h: usize) -> Vec<u8> {
    let mut img = Vec::with_capacity(w * h);
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let mut v = (x * 77) / 640 + (y * 51) / 480 + 40;
            if (200..420).contains(&x) && (120..330).contains(&y) {
                v += 80;
            }
            if (x - 480) * (x - 480) + (y - 300) * (y - 300) < 70 * 70 {
                v += 60;
            }
            if (x - 150).abs() + (y - 350).abs() < 60 {
                v = 230;
            }
            v += ((x * x * 31 + y * y * 17 + x * y * 7) % 23) - 11;
            img.push(v.clamp(0, 255) as u8);
        }
    }
    img
}

/// `test_image_rgb(w, h)` of `bench_sobel.py`: 8-bit RGB interleaved, `3 x w x h` bytes.
pub fn sobel_test_rgb(w: usize, h: usize) -> Vec<u8> {
    let gray = sobel_test_gray(w, h);
    let mut img = Vec::with_capacity(w * h * 3);
    for (i, &v) in gray.iter().enumerate() {
        let x = (i % w.max(1)) as i64;
        let v = i64::from(v);
        img.push(v as u8);
        img.push(((v * 3 + x % 64) / 4).clamp(0, 255) as u8);
        img.push((255 - v) as u8);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use sha2::{Digest, Sha256};

    fn hex(b: &[u8]) -> String {
        Sha256::digest(b)
            .iter()
            .map(|v| format!("{v:02x}"))
            .collect()
    }

    #[test]
    fn images_match_the_reference_hashes() {
        // image_gray_sha256 / image_rgb_sha256 of shared/reference/sobel/sobel_reference.json.
        assert_eq!(
            hex(&sobel_test_gray(640, 480)),
            "582d98aa3d4972f9cb726b6f1c7b893eb24eb190e0545c0dbc613671866b0928"
        );
        assert_eq!(
            hex(&sobel_test_rgb(640, 480)),
            "6b1a82fb892291fc205263269e18dc6ad358881b7133e801407d2868828ac750"
        );
    }
}

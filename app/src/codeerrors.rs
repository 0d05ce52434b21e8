//! Named error models for colour codes: what `sccn pose-bench` does to exact (ground-truth)
//! codes to see how the pose stage copes with codes as a net predicts them.
//!
//! Every model acts on one crop's colour-code output (the six planes of SPEC 5: three colour
//! codes in [0, 1], three symmetry codes, +-1 on the object and 0 off it) and changes only
//! on-object pixels (`max |s_i| > 0.7`); the symmetry planes stay as they are except for
//! [`CodeError::FlipRegion`]. Deterministic: the same seed gives the same codes.

use std::fmt;
use std::str::FromStr;

use sccn_core::pnp::SplitMix64;
use sccn_core::sampling::{ON_OBJECT_SYMMETRY_THRESHOLD, is_on_object};

/// One error model, with its parameter (code units are the [0, 1] range of a code).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CodeError {
    /// The codes as they are.
    Exact,
    /// Zero-mean Gaussian noise of this std per pixel and channel, not clipped.
    Noise(f32),
    /// The same noise, then clipped to [0, 1] as a sigmoid output is.
    ClippedNoise(f32),
    /// One Gaussian offset of this std per crop and channel (not clipped).
    Offset(f32),
    /// Shrinkage towards the crop's mean code by this factor: `c' = m + (1 - f) (c - m)`, `m`
    /// the mean over the crop's on-object pixels.
    Shrink(f32),
    /// A box blur of this radius (px) across the silhouette: each on-object code becomes the
    /// mean over its square window in which off-object pixels count as code 0 (what a net
    /// outputs on the background).
    Blur(usize),
    /// This fraction of the on-object pixels gets uniform random codes in [0, 1]^3.
    RandomCodes(f32),
    /// The symmetry signs of the symmetric axes negated on this fraction of the on-object
    /// pixels: those on one side of a line of random direction.
    FlipRegion(f32),
}

impl fmt::Display for CodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Exact => write!(f, "exact"),
            Self::Noise(s) => write!(f, "noise:{s}"),
            Self::ClippedNoise(s) => write!(f, "clipped-noise:{s}"),
            Self::Offset(s) => write!(f, "offset:{s}"),
            Self::Shrink(s) => write!(f, "shrink:{s}"),
            Self::Blur(r) => write!(f, "blur:{r}"),
            Self::RandomCodes(s) => write!(f, "random:{s}"),
            Self::FlipRegion(s) => write!(f, "flip-region:{s}"),
        }
    }
}

/// Why an error-model name does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "bad code error model {0:?}: expected exact, noise:STD, clipped-noise:STD, offset:STD, \
     shrink:F, blur:RADIUS, random:FRACTION or flip-region:FRACTION"
)]
pub struct CodeErrorParseError(pub String);

impl FromStr for CodeError {
    type Err = CodeErrorParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || CodeErrorParseError(s.to_string());
        if s == "exact" {
            return Ok(Self::Exact);
        }
        let (name, value) = s.split_once(':').ok_or_else(bad)?;
        if name == "blur" {
            let r: usize = value.parse().map_err(|_| bad())?;
            return Ok(Self::Blur(r));
        }
        let v: f32 = value.parse().map_err(|_| bad())?;
        let unit = (0.0..=1.0).contains(&v);
        match name {
            "noise" if v >= 0.0 && v.is_finite() => Ok(Self::Noise(v)),
            "clipped-noise" if v >= 0.0 && v.is_finite() => Ok(Self::ClippedNoise(v)),
            "offset" if v >= 0.0 && v.is_finite() => Ok(Self::Offset(v)),
            "shrink" if unit => Ok(Self::Shrink(v)),
            "random" if unit => Ok(Self::RandomCodes(v)),
            "flip-region" if unit => Ok(Self::FlipRegion(v)),
            _ => Err(bad()),
        }
    }
}

/// A uniform f64 in [0, 1) from the generator.
fn uniform(rng: &mut SplitMix64) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// A standard normal sample (Box-Muller, one value per call).
fn normal(rng: &mut SplitMix64) -> f64 {
    let u1 = uniform(rng).max(f64::MIN_POSITIVE);
    let u2 = uniform(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The on-object pixels of a planar six-channel `size x size` output, as a mask.
pub fn on_object_pixels(planes: &[f32], size: usize) -> Vec<bool> {
    let n = size * size;
    (0..n)
        .map(|i| {
            let s = [planes[3 * n + i], planes[4 * n + i], planes[5 * n + i]];
            is_on_object(s, ON_OBJECT_SYMMETRY_THRESHOLD)
        })
        .collect()
}

impl CodeError {
    /// Applies the model to `planes` (6 x `size` x `size`, planar), in place. `sym_axes` are the
    /// object's symmetric axes (for [`CodeError::FlipRegion`]). Errors: `planes` of the wrong
    /// length.
    pub fn apply(
        &self,
        planes: &mut [f32],
        size: usize,
        sym_axes: [bool; 3],
        rng: &mut SplitMix64,
    ) -> Result<(), String> {
        let n = size * size;
        if planes.len() != 6 * n {
            return Err(format!(
                "code planes hold {} values, 6 x {size} x {size} = {} expected",
                planes.len(),
                6 * n
            ));
        }
        let on = on_object_pixels(planes, size);
        let on_idx: Vec<usize> = (0..n).filter(|&i| on[i]).collect();
        match *self {
            Self::Exact => {}
            Self::Noise(s) | Self::ClippedNoise(s) => {
                let clip = matches!(self, Self::ClippedNoise(_));
                for c in 0..3 {
                    for &i in &on_idx {
                        let v = planes[c * n + i] + (f64::from(s) * normal(rng)) as f32;
                        planes[c * n + i] = if clip { v.clamp(0.0, 1.0) } else { v };
                    }
                }
            }
            Self::Offset(s) => {
                for c in 0..3 {
                    let o = (f64::from(s) * normal(rng)) as f32;
                    for &i in &on_idx {
                        planes[c * n + i] += o;
                    }
                }
            }
            Self::Shrink(f) => {
                if on_idx.is_empty() {
                    return Ok(());
                }
                for c in 0..3 {
                    let m = on_idx
                        .iter()
                        .map(|&i| f64::from(planes[c * n + i]))
                        .sum::<f64>()
                        / on_idx.len() as f64;
                    for &i in &on_idx {
                        let v = f64::from(planes[c * n + i]);
                        planes[c * n + i] = (m + (1.0 - f64::from(f)) * (v - m)) as f32;
                    }
                }
            }
            Self::Blur(r) => {
                let r = r as isize;
                let side = size as isize;
                let count = ((2 * r + 1) * (2 * r + 1)) as f64;
                for c in 0..3 {
                    let src: Vec<f32> = planes[c * n..(c + 1) * n].to_vec();
                    for &i in &on_idx {
                        let (x, y) = ((i % size) as isize, (i / size) as isize);
                        let mut sum = 0f64;
                        for dy in -r..=r {
                            for dx in -r..=r {
                                let (u, v) = (x + dx, y + dy);
                                if u >= 0 && v >= 0 && u < side && v < side {
                                    let j = (v * side + u) as usize;
                                    if on[j] {
                                        sum += f64::from(src[j]);
                                    }
                                }
                            }
                        }
                        planes[c * n + i] = (sum / count) as f32;
                    }
                }
            }
            Self::RandomCodes(f) => {
                for &i in &on_idx {
                    if uniform(rng) < f64::from(f) {
                        for c in 0..3 {
                            planes[c * n + i] = uniform(rng) as f32;
                        }
                    }
                }
            }
            Self::FlipRegion(f) => {
                if on_idx.is_empty() {
                    return Ok(());
                }
                let a = std::f64::consts::TAU * uniform(rng);
                let (dx, dy) = (a.cos(), a.sin());
                let mut by_side: Vec<(f64, usize)> = on_idx
                    .iter()
                    .map(|&i| ((i % size) as f64 * dx + (i / size) as f64 * dy, i))
                    .collect();
                by_side.sort_by(|p, q| p.0.total_cmp(&q.0).then(p.1.cmp(&q.1)));
                let k = (f64::from(f) * on_idx.len() as f64).round() as usize;
                for &(_, i) in by_side.iter().take(k) {
                    for (c, &s) in sym_axes.iter().enumerate() {
                        if s {
                            planes[(3 + c) * n + i] = -planes[(3 + c) * n + i];
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    const S: usize = 16;

    /// A crop whose object is the square [4, 12)^2: codes vary linearly with x (channel 0),
    /// y (channel 1) and are 0.5 on channel 2; signs -1 left of x = 8 on axis 0, else +1.
    fn crop() -> Vec<f32> {
        let n = S * S;
        let mut p = vec![0f32; 6 * n];
        for y in 4..12 {
            for x in 4..12 {
                let i = y * S + x;
                p[i] = (x as f32 - 3.5) / 8.0;
                p[n + i] = (y as f32 - 3.5) / 8.0;
                p[2 * n + i] = 0.5;
                p[3 * n + i] = if x < 8 { -1.0 } else { 1.0 };
                p[4 * n + i] = 1.0;
                p[5 * n + i] = 1.0;
            }
        }
        p
    }

    fn on_values(p: &[f32], c: usize) -> Vec<f32> {
        let n = S * S;
        let on = on_object_pixels(p, S);
        (0..n).filter(|&i| on[i]).map(|i| p[c * n + i]).collect()
    }

    fn mean_std(v: &[f32]) -> (f64, f64) {
        let m = v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|&x| (f64::from(x) - m).powi(2)).sum::<f64>() / v.len() as f64;
        (m, var.sqrt())
    }

    #[test]
    fn names_parse_and_print_back() {
        for s in [
            "exact",
            "noise:0.1",
            "clipped-noise:0.1",
            "offset:0.05",
            "shrink:0.05",
            "blur:2",
            "random:0.2",
            "flip-region:0.3",
        ] {
            let e: CodeError = s.parse().unwrap();
            assert_eq!(e.to_string(), s);
        }
        for s in [
            "noise",
            "noise:-1",
            "shrink:2",
            "blur:x",
            "wobble:1",
            "noise:NaN",
        ] {
            assert!(s.parse::<CodeError>().is_err(), "{s}");
        }
    }

    #[test]
    fn exact_leaves_codes_and_off_object_pixels_alone() {
        let truth = crop();
        for e in [
            CodeError::Exact,
            CodeError::Noise(0.2),
            CodeError::ClippedNoise(0.2),
            CodeError::Offset(0.2),
            CodeError::Shrink(0.3),
            CodeError::Blur(2),
            CodeError::RandomCodes(0.5),
        ] {
            let mut p = truth.clone();
            e.apply(&mut p, S, [true, false, false], &mut SplitMix64::new(3))
                .unwrap();
            let on = on_object_pixels(&truth, S);
            let n = S * S;
            for i in 0..n {
                if !on[i] {
                    for c in 0..6 {
                        assert_eq!(p[c * n + i], truth[c * n + i], "{e} off-object");
                    }
                }
                for c in 3..6 {
                    assert_eq!(p[c * n + i], truth[c * n + i], "{e} symmetry plane");
                }
            }
            if e == CodeError::Exact {
                assert_eq!(p, truth);
            } else {
                assert_ne!(p, truth, "{e} changed nothing");
            }
        }
    }

    #[test]
    fn noise_has_the_asked_std_and_zero_mean_unclipped() {
        // Channel 2 is 0.5 everywhere: the noise alone is its deviation.
        let mut p = crop();
        CodeError::Noise(0.1)
            .apply(&mut p, S, [false; 3], &mut SplitMix64::new(1))
            .unwrap();
        let (m, s) = mean_std(&on_values(&p, 2));
        assert!((m - 0.5).abs() < 0.03, "mean {m}");
        assert!((s - 0.1).abs() < 0.02, "std {s}");
        // Same seed, same codes; another seed, others.
        let mut q = crop();
        CodeError::Noise(0.1)
            .apply(&mut q, S, [false; 3], &mut SplitMix64::new(1))
            .unwrap();
        assert_eq!(p, q);
        let mut r = crop();
        CodeError::Noise(0.1)
            .apply(&mut r, S, [false; 3], &mut SplitMix64::new(2))
            .unwrap();
        assert_ne!(p, r);
    }

    #[test]
    fn clipped_noise_stays_in_range_and_pulls_the_ends_inwards() {
        let mut p = crop();
        CodeError::ClippedNoise(0.3)
            .apply(&mut p, S, [false; 3], &mut SplitMix64::new(5))
            .unwrap();
        let v = on_values(&p, 0);
        assert!(v.iter().all(|x| (0.0..=1.0).contains(x)));
        // The codes nearest 1 (x = 11: 0.9375) come out lower on average.
        let edge: Vec<f32> = (4..12).map(|y| p[y * S + 11]).collect();
        assert!(mean_std(&edge).0 < 0.9375, "{edge:?}");
    }

    #[test]
    fn offset_is_one_value_per_channel() {
        let truth = crop();
        let mut p = truth.clone();
        CodeError::Offset(0.1)
            .apply(&mut p, S, [false; 3], &mut SplitMix64::new(9))
            .unwrap();
        let n = S * S;
        let on = on_object_pixels(&truth, S);
        for c in 0..3 {
            let d: Vec<f32> = (0..n)
                .filter(|&i| on[i])
                .map(|i| p[c * n + i] - truth[c * n + i])
                .collect();
            assert!(d.iter().all(|&x| (x - d[0]).abs() < 1e-6), "channel {c}");
            assert!(d[0] != 0.0);
        }
    }

    #[test]
    fn shrink_keeps_the_mean_and_scales_the_spread() {
        let truth = crop();
        let mut p = truth.clone();
        CodeError::Shrink(0.25)
            .apply(&mut p, S, [false; 3], &mut SplitMix64::new(0))
            .unwrap();
        let (m0, s0) = mean_std(&on_values(&truth, 0));
        let (m1, s1) = mean_std(&on_values(&p, 0));
        assert!((m0 - m1).abs() < 1e-6);
        assert!((s1 / s0 - 0.75).abs() < 1e-5, "{s1} / {s0}");
    }

    #[test]
    fn blur_keeps_the_inside_and_darkens_the_silhouette() {
        let truth = crop();
        let mut p = truth.clone();
        CodeError::Blur(1)
            .apply(&mut p, S, [false; 3], &mut SplitMix64::new(0))
            .unwrap();
        let n = S * S;
        // Inside (a full window on the object, linear codes): unchanged.
        let i = 7 * S + 7;
        assert!((p[i] - truth[i]).abs() < 1e-6);
        assert!((p[2 * n + i] - 0.5).abs() < 1e-6);
        // A corner pixel sees 4 of its 9 window pixels on the object.
        let c = 4 * S + 4;
        assert!(
            (p[2 * n + c] - 0.5 * 4.0 / 9.0).abs() < 1e-6,
            "{}",
            p[2 * n + c]
        );
    }

    #[test]
    fn random_codes_replace_about_the_fraction() {
        let truth = crop();
        let mut p = truth.clone();
        CodeError::RandomCodes(0.5)
            .apply(&mut p, S, [false; 3], &mut SplitMix64::new(4))
            .unwrap();
        let n = S * S;
        let changed = (0..n).filter(|&i| p[2 * n + i] != truth[2 * n + i]).count();
        // 64 on-object pixels, half expected.
        assert!((20..=44).contains(&changed), "{changed}");
    }

    #[test]
    fn flip_region_negates_the_symmetric_signs_of_the_fraction() {
        let truth = crop();
        let mut p = truth.clone();
        CodeError::FlipRegion(0.25)
            .apply(&mut p, S, [true, false, true], &mut SplitMix64::new(6))
            .unwrap();
        let n = S * S;
        let flipped = (0..n).filter(|&i| p[3 * n + i] != truth[3 * n + i]).count();
        assert_eq!(flipped, 16);
        let flipped_z = (0..n).filter(|&i| p[5 * n + i] != truth[5 * n + i]).count();
        assert_eq!(flipped_z, 16);
        assert!((0..n).all(|i| p[4 * n + i] == truth[4 * n + i]));
        assert_eq!(p[..3 * n], truth[..3 * n]);
    }

    #[test]
    fn wrong_plane_length_is_an_error() {
        let mut p = vec![0f32; 10];
        assert!(
            CodeError::Exact
                .apply(&mut p, S, [false; 3], &mut SplitMix64::new(0))
                .is_err()
        );
    }
}

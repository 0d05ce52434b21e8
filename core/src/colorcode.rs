//! Colour codes and symmetry (SPEC 6): the map between model points (mm) and the colour code
//! `c in [0, 1]^3` plus the symmetry sign `s in {-1, +1}^3` that the colour-code net predicts.
//!
//! Per object a [`ColorCodeSpec`]: a symmetry frame `R_sym` (rows = frame axes in model
//! coordinates, `p = R_sym x`), the box of the model in that frame (`box_min`, `box_size`, mm),
//! and the set `A` of mirror-symmetric axes of that frame. With `mid = box_min + box_size / 2`:
//! - [`ColorCodeMode::Standard`]: `c_i = (p_i - mid_i) / L + 0.5`, `L = max_i box_size_i`;
//! - [`ColorCodeMode::Anisotropic`]: `c_i = (p_i - box_min_i) / box_size_i`;
//! - [`ColorCodeMode::SymmetricAnisotropic`]: for `i in A`, `c_i = |p_i - mid_i| / (size_i / 2)`
//!   and `s_i = sign(p_i - mid_i)` (`+1` at `p_i = mid_i`); other axes as anisotropic.
//!   Decoding puts `p_i = mid_i + s_i c_i size_i / 2` (the paper's "negation").
//! - `s_i = +1` on every axis that is not symmetric (and in the other modes).
//!
//! Arithmetic is f64 from the f32 inputs, rounded to f32 once at the end, in a fixed order.
//! `sym_axes` are ignored outside [`ColorCodeMode::SymmetricAnisotropic`] (a dataset may record
//! the fitted axis while the package trains an anisotropic code).
//!
//! Sign conventions: the paper's symmetry loss cannot tell a crop's signs from their negation, so
//! [`best_pose`] decodes with each of the `2^|A|` sign-flip variants ([`SignFlips`],
//! [`ColorCodeSpec::sign_variants`]) and keeps the best pose.

use core::fmt;

mod decode;
pub mod symmetry;

pub use decode::{best_pose, best_pose_with};

/// A pixel is on the object when `max_i |s_i|` exceeds this (SPEC 5).
pub const ON_OBJECT_THRESHOLD: f32 = 0.7;

/// Which colour code an object uses (paper section "Sparse Color Code Estimation").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ColorCodeMode {
    /// One scale for all axes: the largest side spans [0, 1], the box is centred.
    Standard,
    /// Each axis spans [0, 1] over its own extent.
    Anisotropic,
    /// Anisotropic, with the symmetric axes folded about the box mid and a sign.
    SymmetricAnisotropic,
}

impl ColorCodeMode {
    /// Name as written in manifests and `sccn_objects.json`: `"standard"`, `"anisotropic"`,
    /// `"symmetric_anisotropic"`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Standard => "standard",
            Self::Anisotropic => "anisotropic",
            Self::SymmetricAnisotropic => "symmetric_anisotropic",
        }
    }

    /// The mode of a [`Self::name`], or `None`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "standard" => Some(Self::Standard),
            "anisotropic" => Some(Self::Anisotropic),
            "symmetric_anisotropic" => Some(Self::SymmetricAnisotropic),
            _ => None,
        }
    }
}

/// Why a colour-code spec is invalid.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ColorCodeError {
    /// No model points were given.
    NoPoints,
    /// A point, the box or `R_sym` holds NaN or infinity.
    NonFinite,
    /// The box has zero (or negative) size along an axis of the symmetry frame.
    ZeroSize {
        /// Axis (0 = x, 1 = y, 2 = z).
        axis: usize,
    },
    /// `R_sym` is not a proper rotation (orthonormal within 1e-4, determinant +1).
    NotARotation,
}

impl fmt::Display for ColorCodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoPoints => write!(f, "no model points"),
            Self::NonFinite => write!(f, "non-finite value in the colour-code spec or points"),
            Self::ZeroSize { axis } => write!(f, "model box has zero size along axis {axis}"),
            Self::NotARotation => write!(f, "R_sym is not a rotation"),
        }
    }
}

impl core::error::Error for ColorCodeError {}

/// Colour code of one model point.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ColorCode {
    /// Code per axis, in [0, 1] for points inside the box.
    pub code: [f32; 3],
    /// Symmetry sign per axis, +1 or -1 (always +1 on axes that are not symmetric).
    pub sign: [f32; 3],
}

/// Which symmetric axes' sign convention to flip when decoding: bit `i` flips axis `i`
/// (only bits of symmetric axes are ever set by [`ColorCodeSpec::sign_variant`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SignFlips(pub u8);

impl SignFlips {
    /// No flip: the net's signs as they are.
    pub const NONE: Self = Self(0);

    /// True when axis `i` is flipped.
    pub fn flips(&self, axis: usize) -> bool {
        axis < 3 && self.0 & (1 << axis) != 0
    }
}

/// Colour-code definition of one object (SPEC 6; `INTERFACES.md`, package `colorcode`).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct ColorCodeSpec {
    /// Which code.
    pub mode: ColorCodeMode,
    /// Model -> symmetry frame rotation, row-major (`p = R_sym x`; rows are the frame's axes in
    /// model coordinates). Identity when the object has no symmetry frame.
    pub r_sym: [[f32; 3]; 3],
    /// Box minimum in the symmetry frame, mm.
    pub box_min: [f32; 3],
    /// Box size in the symmetry frame, mm (> 0).
    pub box_size: [f32; 3],
    /// Mirror-symmetric axes of the symmetry frame (used by `SymmetricAnisotropic` only).
    pub sym_axes: [bool; 3],
}

/// The identity rotation.
pub const IDENTITY: [[f32; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

fn check_rotation(r: &[[f32; 3]; 3]) -> Result<(), ColorCodeError> {
    if r.iter().flatten().any(|v| !v.is_finite()) {
        return Err(ColorCodeError::NonFinite);
    }
    let r = r.map(|row| row.map(f64::from));
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            if libm::fabs(dot - want) > 1e-4 {
                return Err(ColorCodeError::NotARotation);
            }
        }
    }
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    if det <= 0.0 {
        return Err(ColorCodeError::NotARotation);
    }
    Ok(())
}

/// `R x` in f64.
fn rotate(r: &[[f32; 3]; 3], x: [f32; 3]) -> [f64; 3] {
    let mut p = [0f64; 3];
    for (i, row) in r.iter().enumerate() {
        p[i] = f64::from(row[0]) * f64::from(x[0])
            + f64::from(row[1]) * f64::from(x[1])
            + f64::from(row[2]) * f64::from(x[2]);
    }
    p
}

impl ColorCodeSpec {
    /// The spec whose box is the bounding box of `points` (model frame, mm) in the symmetry
    /// frame `r_sym`.
    pub fn from_model_points(
        mode: ColorCodeMode,
        r_sym: [[f32; 3]; 3],
        sym_axes: [bool; 3],
        points: &[[f32; 3]],
    ) -> Result<Self, ColorCodeError> {
        check_rotation(&r_sym)?;
        if points.is_empty() {
            return Err(ColorCodeError::NoPoints);
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for x in points {
            if x.iter().any(|v| !v.is_finite()) {
                return Err(ColorCodeError::NonFinite);
            }
            let p = rotate(&r_sym, *x);
            for i in 0..3 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        let spec = Self {
            mode,
            r_sym,
            box_min: lo.map(|v| v as f32),
            box_size: [0, 1, 2].map(|i| (hi[i] - lo[i]) as f32),
            sym_axes,
        };
        spec.validate()?;
        Ok(spec)
    }

    /// Checks a spec read from a file: finite values, sizes > 0, `r_sym` a rotation.
    pub fn validate(&self) -> Result<(), ColorCodeError> {
        check_rotation(&self.r_sym)?;
        if self
            .box_min
            .iter()
            .chain(&self.box_size)
            .any(|v| !v.is_finite())
        {
            return Err(ColorCodeError::NonFinite);
        }
        for (axis, &s) in self.box_size.iter().enumerate() {
            if s <= 0.0 {
                return Err(ColorCodeError::ZeroSize { axis });
            }
        }
        Ok(())
    }

    /// The spec with the box along `axis` widened to be symmetric about `p_axis = plane_mm`
    /// (symmetry frame, mm), so that a symmetric code folds at a fitted mirror plane
    /// ([`symmetry::MirrorFit::plane_mm`]) instead of the box mid; codes of points inside the
    /// old box stay in [0, 1]. Other axes and a non-finite plane or `axis >= 3` leave the spec
    /// as it is.
    pub fn with_mirror_plane(mut self, axis: usize, plane_mm: f32) -> Self {
        if axis < 3 && plane_mm.is_finite() {
            let lo = f64::from(self.box_min[axis]);
            let hi = lo + f64::from(self.box_size[axis]);
            let p = f64::from(plane_mm);
            let half = (p - lo).max(hi - p);
            if half > 0.0 {
                self.box_min[axis] = (p - half) as f32;
                self.box_size[axis] = (2.0 * half) as f32;
            }
        }
        self
    }

    /// Axes that carry a symmetry sign under this spec's mode (none outside
    /// `SymmetricAnisotropic`).
    pub fn effective_sym_axes(&self) -> [bool; 3] {
        match self.mode {
            ColorCodeMode::SymmetricAnisotropic => self.sym_axes,
            _ => [false; 3],
        }
    }

    /// Colour code and sign of a model point `x_model` (mm). Codes are in [0, 1] for points in
    /// the box and extrapolate linearly outside it.
    pub fn encode(&self, x_model: [f32; 3]) -> ColorCode {
        let p = rotate(&self.r_sym, x_model);
        let sym = self.effective_sym_axes();
        let l = f64::from(self.box_size[0].max(self.box_size[1]).max(self.box_size[2]));
        let mut code = [0f32; 3];
        let mut sign = [1f32; 3];
        for i in 0..3 {
            let min = f64::from(self.box_min[i]);
            let size = f64::from(self.box_size[i]);
            let mid = min + size / 2.0;
            let c = match self.mode {
                ColorCodeMode::Standard => (p[i] - mid) / l + 0.5,
                _ if sym[i] => {
                    let d = p[i] - mid;
                    if d < 0.0 {
                        sign[i] = -1.0;
                    }
                    libm::fabs(d) / (size / 2.0)
                }
                _ => (p[i] - min) / size,
            };
            code[i] = c as f32;
        }
        ColorCode { code, sign }
    }

    /// Model point (mm) of a colour code and sign; a sign below 0 means -1 on symmetric axes
    /// and is ignored on the others.
    pub fn decode(&self, code: [f32; 3], sign: [f32; 3]) -> [f32; 3] {
        let sym = self.effective_sym_axes();
        let l = f64::from(self.box_size[0].max(self.box_size[1]).max(self.box_size[2]));
        let mut p = [0f64; 3];
        for i in 0..3 {
            let c = f64::from(code[i]);
            let min = f64::from(self.box_min[i]);
            let size = f64::from(self.box_size[i]);
            let mid = min + size / 2.0;
            p[i] = match self.mode {
                ColorCodeMode::Standard => (c - 0.5) * l + mid,
                _ if sym[i] => {
                    let s = if sign[i] < 0.0 { -1.0 } else { 1.0 };
                    mid + s * c * (size / 2.0)
                }
                _ => c * size + min,
            };
        }
        // x = R^T p.
        let r = &self.r_sym;
        [0, 1, 2].map(|j| {
            (f64::from(r[0][j]) * p[0] + f64::from(r[1][j]) * p[1] + f64::from(r[2][j]) * p[2])
                as f32
        })
    }

    /// Model point (mm) of one pixel of the colour-code net's output: `code` (sigmoid channels,
    /// clamped to [0, 1]) and `sym` (tanh channels). `None` off the object
    /// (`max_i |sym_i| <= ON_OBJECT_THRESHOLD`, or NaN). The sign of a symmetric axis is the sign
    /// of `sym_i` (`>= 0` is +1), negated where `flips` says.
    pub fn decode_prediction(
        &self,
        code: [f32; 3],
        sym: [f32; 3],
        flips: SignFlips,
    ) -> Option<[f32; 3]> {
        let m = libm::fabsf(sym[0])
            .max(libm::fabsf(sym[1]))
            .max(libm::fabsf(sym[2]));
        // f32::max ignores a NaN operand, so test the inputs, not only the maximum.
        if sym.iter().chain(&code).any(|v| v.is_nan()) || m <= ON_OBJECT_THRESHOLD {
            return None;
        }
        let mut sign = [1f32; 3];
        for i in 0..3 {
            let s = if sym[i] < 0.0 { -1.0 } else { 1.0 };
            sign[i] = if flips.flips(i) { -s } else { s };
        }
        Some(self.decode(code.map(|c| c.clamp(0.0, 1.0)), sign))
    }

    /// Number of sign-convention variants the pose stage tries: `2^|A|` (1 to 8).
    pub fn sign_variant_count(&self) -> usize {
        1 << self.effective_sym_axes().iter().filter(|&&b| b).count()
    }

    /// Variant `index` (`< sign_variant_count()`): bit `k` of `index` flips the `k`-th symmetric
    /// axis (in x, y, z order). Index 0 flips nothing. `None` past the count.
    pub fn sign_variant(&self, index: usize) -> Option<SignFlips> {
        if index >= self.sign_variant_count() {
            return None;
        }
        let mut mask = 0u8;
        let mut k = 0;
        for (axis, &s) in self.effective_sym_axes().iter().enumerate() {
            if s {
                if index & (1 << k) != 0 {
                    mask |= 1 << axis;
                }
                k += 1;
            }
        }
        Some(SignFlips(mask))
    }

    /// All sign-convention variants, index 0 (no flip) first.
    pub fn sign_variants(&self) -> impl Iterator<Item = SignFlips> + '_ {
        (0..self.sign_variant_count()).filter_map(|i| self.sign_variant(i))
    }
}

#[cfg(test)]
// Tests may panic on setup failures: that is how a test fails.
#[allow(clippy::expect_used, clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Rotation from a unit quaternion (f64, then f32): proper and orthonormal.
    fn quat_rot(q: [f64; 4]) -> [[f32; 3]; 3] {
        let n = libm::sqrt(q.iter().map(|v| v * v).sum::<f64>()).max(1e-9);
        let [w, x, y, z] = q.map(|v| v / n);
        [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ]
        .map(|r| r.map(|v| v as f32))
    }

    fn spec(
        mode: ColorCodeMode,
        q: [f64; 4],
        min: [f32; 3],
        size: [f32; 3],
        sym: [bool; 3],
    ) -> ColorCodeSpec {
        ColorCodeSpec {
            mode,
            r_sym: quat_rot(q),
            box_min: min,
            box_size: size,
            sym_axes: sym,
        }
    }

    fn modes() -> impl Strategy<Value = ColorCodeMode> {
        prop_oneof![
            Just(ColorCodeMode::Standard),
            Just(ColorCodeMode::Anisotropic),
            Just(ColorCodeMode::SymmetricAnisotropic)
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

        /// Encode then decode returns the point (within f32 rounding: 1e-5 relative to the
        /// object's scale), for every mode, random R_sym and boxes; codes inside the box are in
        /// [0, 1] and signs are +-1.
        #[test]
        fn encode_decode_round_trip(
            mode in modes(),
            q in prop::array::uniform4(-1.0f64..1.0),
            min in prop::array::uniform3(-300.0f32..100.0),
            size in prop::array::uniform3(1.0f32..400.0),
            sym in prop::array::uniform3(any::<bool>()),
            t in prop::array::uniform3(0.0f32..=1.0),
        ) {
            prop_assume!(q.iter().map(|v| v * v).sum::<f64>() > 1e-3);
            let s = spec(mode, q, min, size, sym);
            prop_assert!(s.validate().is_ok());
            // A point inside the box (in the symmetry frame), taken back to the model frame.
            let p = [0, 1, 2].map(|i| min[i] + t[i] * size[i]);
            let r = s.r_sym;
            let x = [0, 1, 2].map(|j| r[0][j] * p[0] + r[1][j] * p[1] + r[2][j] * p[2]);
            let cc = s.encode(x);
            let back = s.decode(cc.code, cc.sign);
            let scale = 1.0 + x.iter().chain(&min).chain(&size).fold(0f32, |a, v| a.max(v.abs()));
            for i in 0..3 {
                prop_assert!((back[i] - x[i]).abs() <= 1e-5 * scale, "{back:?} vs {x:?}");
                // The box corners may round a hair outside.
                prop_assert!(cc.code[i] >= -1e-5 && cc.code[i] <= 1.0 + 1e-5, "{:?}", cc.code);
                prop_assert!(cc.sign[i] == 1.0 || cc.sign[i] == -1.0);
                if !s.effective_sym_axes()[i] {
                    prop_assert_eq!(cc.sign[i], 1.0);
                }
            }
            // The net-output path decodes the same point with a confident symmetry output.
            let sym_out = cc.sign.map(|v| 0.95 * v);
            let via = s.decode_prediction(cc.code.map(|c| c.clamp(0.0, 1.0)), sym_out, SignFlips::NONE);
            let via = via.ok_or_else(|| TestCaseError::fail("on object"))?;
            for i in 0..3 {
                prop_assert!((via[i] - x[i]).abs() <= 2e-5 * scale);
            }
        }

        /// Mirror images across a symmetric axis's mid plane share the code and differ in sign.
        #[test]
        fn mirror_points_share_code(
            q in prop::array::uniform4(-1.0f64..1.0),
            min in prop::array::uniform3(-300.0f32..100.0),
            size in prop::array::uniform3(1.0f32..400.0),
            axis in 0usize..3,
            t in prop::array::uniform3(0.0f32..=1.0),
        ) {
            prop_assume!(q.iter().map(|v| v * v).sum::<f64>() > 1e-3);
            let mut sym = [false; 3];
            sym[axis] = true;
            let s = spec(ColorCodeMode::SymmetricAnisotropic, q, min, size, sym);
            let mid = [0, 1, 2].map(|i| f64::from(min[i]) + f64::from(size[i]) / 2.0);
            let p = [0, 1, 2].map(|i| f64::from(min[i]) + f64::from(t[i]) * f64::from(size[i]));
            prop_assume!((p[axis] - mid[axis]).abs() > 1e-3 * f64::from(size[axis]));
            let mut m = p;
            m[axis] = 2.0 * mid[axis] - p[axis];
            let r = s.r_sym;
            let to_model = |p: [f64; 3]| [0, 1, 2].map(|j| (f64::from(r[0][j]) * p[0] + f64::from(r[1][j]) * p[1] + f64::from(r[2][j]) * p[2]) as f32);
            let (a, b) = (s.encode(to_model(p)), s.encode(to_model(m)));
            let scale = 1e-5 * (1.0 + 400.0 / size.iter().fold(f32::MAX, |a, v| a.min(*v)));
            for i in 0..3 {
                prop_assert!((a.code[i] - b.code[i]).abs() <= scale, "{a:?} {b:?}");
            }
            prop_assert_eq!(a.sign[axis], -b.sign[axis]);
        }
    }

    #[test]
    fn targeted_codes() {
        let s = ColorCodeSpec {
            mode: ColorCodeMode::SymmetricAnisotropic,
            r_sym: IDENTITY,
            box_min: [-10.0, -20.0, 0.0],
            box_size: [20.0, 40.0, 10.0],
            sym_axes: [true, false, false],
        };
        // x = +5 and -5 mirror about mid 0: same code 0.5, signs +1 / -1.
        let a = s.encode([5.0, 0.0, 5.0]);
        let b = s.encode([-5.0, 0.0, 5.0]);
        assert_eq!(a.code, [0.5, 0.5, 0.5]);
        assert_eq!(b.code, [0.5, 0.5, 0.5]);
        assert_eq!((a.sign, b.sign), ([1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]));
        assert_eq!(s.decode(b.code, b.sign), [-5.0, 0.0, 5.0]);
        // Standard: L = 40, centred: x = 10 -> (10 - 0) / 40 + 0.5.
        let st = ColorCodeSpec {
            mode: ColorCodeMode::Standard,
            ..s
        };
        assert_eq!(st.encode([10.0, -20.0, 0.0]).code, [0.75, 0.0, 0.375]);
        let an = ColorCodeSpec {
            mode: ColorCodeMode::Anisotropic,
            ..s
        };
        assert_eq!(an.encode([10.0, -20.0, 0.0]).code, [1.0, 0.0, 0.0]);
        assert_eq!(an.encode([-5.0, 0.0, 5.0]).sign, [1.0; 3]);
        assert_eq!(an.sign_variant_count(), 1);
    }

    #[test]
    fn mirror_plane_recentres_the_box() {
        let s = ColorCodeSpec {
            mode: ColorCodeMode::SymmetricAnisotropic,
            r_sym: IDENTITY,
            box_min: [-10.0, -20.0, 0.0],
            box_size: [20.0, 40.0, 10.0],
            sym_axes: [true, false, false],
        }
        .with_mirror_plane(0, 2.0);
        // Plane at x = 2: half width max(12, 8) = 12, box -10..14.
        assert_eq!((s.box_min[0], s.box_size[0]), (-10.0, 24.0));
        let (a, b) = (s.encode([5.0, 0.0, 5.0]), s.encode([-1.0, 0.0, 5.0]));
        assert_eq!(a.code[0], b.code[0]);
        assert_eq!((a.sign[0], b.sign[0]), (1.0, -1.0));
        assert_eq!(s.encode([-10.0, 0.0, 0.0]).code[0], 1.0);
        assert_eq!(s.with_mirror_plane(3, 0.0), s);
    }

    #[test]
    fn prediction_decoding_and_sign_variants() {
        let s = ColorCodeSpec {
            mode: ColorCodeMode::SymmetricAnisotropic,
            r_sym: IDENTITY,
            box_min: [-10.0, -20.0, 0.0],
            box_size: [20.0, 40.0, 10.0],
            sym_axes: [true, false, true],
        };
        assert_eq!(s.sign_variant_count(), 4);
        let v: heapless::Vec<SignFlips, 8> = s.sign_variants().collect();
        assert_eq!(
            &v[..],
            &[SignFlips(0), SignFlips(1), SignFlips(4), SignFlips(5)]
        );
        assert_eq!(s.sign_variant(4), None);
        // Off object below the threshold, on object above.
        assert_eq!(
            s.decode_prediction([0.5; 3], [0.7, 0.2, -0.7], SignFlips::NONE),
            None
        );
        assert_eq!(
            s.decode_prediction([0.5; 3], [f32::NAN, 0.9, 0.9], SignFlips::NONE),
            None
        );
        let p = s.decode_prediction([0.5, 0.25, 1.0], [-0.8, 0.9, 0.71], SignFlips::NONE);
        assert_eq!(p, Some([-5.0, -10.0, 10.0]));
        // Flipping axis x mirrors the point across x = 0; y (not symmetric) ignores its sign.
        let f = s.decode_prediction([0.5, 0.25, 1.0], [-0.8, -0.9, 0.71], SignFlips(1));
        assert_eq!(f, Some([5.0, -10.0, 10.0]));
        // Codes outside [0, 1] are clamped.
        let c = s.decode_prediction([1.5, -0.5, 0.0], [0.9, 0.9, 0.9], SignFlips::NONE);
        assert_eq!(c, Some([10.0, -20.0, 5.0]));
        let all = ColorCodeSpec {
            sym_axes: [true; 3],
            ..s
        };
        assert_eq!(all.sign_variants().count(), 8);
    }

    #[test]
    fn from_points_and_bad_specs() {
        let pts = [[1.0f32, 2.0, 3.0], [-1.0, 5.0, 4.0], [0.0, 0.0, -1.0]];
        let s = ColorCodeSpec::from_model_points(
            ColorCodeMode::Anisotropic,
            IDENTITY,
            [false; 3],
            &pts,
        )
        .expect("spec");
        assert_eq!(s.box_min, [-1.0, 0.0, -1.0]);
        assert_eq!(s.box_size, [2.0, 5.0, 5.0]);
        // A 90 degree rotation about z: p = (-y, x, z)... rows of R are the frame axes.
        let rz = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let s = ColorCodeSpec::from_model_points(ColorCodeMode::Anisotropic, rz, [false; 3], &pts)
            .expect("spec");
        assert_eq!(s.box_min, [-5.0, -1.0, -1.0]);
        assert_eq!(s.box_size, [5.0, 2.0, 5.0]);
        let e = |r, p: &[[f32; 3]]| {
            ColorCodeSpec::from_model_points(ColorCodeMode::Standard, r, [false; 3], p).err()
        };
        assert_eq!(e(IDENTITY, &[]), Some(ColorCodeError::NoPoints));
        assert_eq!(
            e(IDENTITY, &[[0.0, 0.0, f32::NAN]]),
            Some(ColorCodeError::NonFinite)
        );
        assert_eq!(
            e(IDENTITY, &[[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]]),
            Some(ColorCodeError::ZeroSize { axis: 2 })
        );
        let mirror = [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert_eq!(e(mirror, &pts), Some(ColorCodeError::NotARotation));
        let skew = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert_eq!(e(skew, &pts), Some(ColorCodeError::NotARotation));
        assert_eq!(
            ColorCodeMode::from_name("symmetric_anisotropic"),
            Some(ColorCodeMode::SymmetricAnisotropic)
        );
        assert_eq!(
            ColorCodeMode::from_name(ColorCodeMode::Standard.name()),
            Some(ColorCodeMode::Standard)
        );
        assert_eq!(ColorCodeMode::from_name("iso"), None);
    }
}

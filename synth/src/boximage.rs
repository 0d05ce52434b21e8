//! Full-size images that are zero outside a box: only the box is stored.
//!
//! Masks and coord images of one object instance are zero outside the object's silhouette, so
//! the renderer keeps only the silhouette's box (a few percent of the image for a typical LM-O
//! object) and the PNG writer streams full-size rows, zeros outside the box.

/// A `width x height` image whose pixels are `T::default()` (zero) outside the box
/// `[x0, x0 + box_w) x [y0, y0 + box_h)` (px); the box is stored row-major in `data`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BoxImage<T> {
    /// Full image width, px.
    pub width: usize,
    /// Full image height, px.
    pub height: usize,
    /// Left column of the box, px.
    pub x0: usize,
    /// Top row of the box, px.
    pub y0: usize,
    /// Box width, px (`x0 + box_w <= width`).
    pub box_w: usize,
    /// Box height, px (`y0 + box_h <= height`).
    pub box_h: usize,
    /// `box_w * box_h` pixels, row-major.
    pub data: Vec<T>,
}

impl<T: Copy + Default + PartialEq> BoxImage<T> {
    /// An all-zero image with storage for the box `[x0, x1] x [y0, y1]` (inclusive pixel
    /// indices, clipped to the image; an empty box when `x0 > x1` or `y0 > y1` after clipping).
    pub fn zeros(width: usize, height: usize, x0: i64, y0: i64, x1: i64, y1: i64) -> Self {
        let cx0 = x0.max(0);
        let cy0 = y0.max(0);
        let cx1 = x1.min(width as i64 - 1);
        let cy1 = y1.min(height as i64 - 1);
        if cx0 > cx1 || cy0 > cy1 {
            return Self::empty(width, height);
        }
        let (box_w, box_h) = ((cx1 - cx0 + 1) as usize, (cy1 - cy0 + 1) as usize);
        Self {
            width,
            height,
            x0: cx0 as usize,
            y0: cy0 as usize,
            box_w,
            box_h,
            data: vec![T::default(); box_w * box_h],
        }
    }

    /// An all-zero image of the same size and box as `other`.
    pub fn zeros_like<U>(other: &BoxImage<U>) -> Self {
        Self {
            width: other.width,
            height: other.height,
            x0: other.x0,
            y0: other.y0,
            box_w: other.box_w,
            box_h: other.box_h,
            data: vec![T::default(); other.box_w * other.box_h],
        }
    }

    /// An all-zero image with an empty box.
    pub fn empty(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            x0: 0,
            y0: 0,
            box_w: 0,
            box_h: 0,
            data: Vec::new(),
        }
    }

    /// Index into `data` of pixel (u, v), or `None` outside the box.
    #[inline]
    pub fn index(&self, u: usize, v: usize) -> Option<usize> {
        let (du, dv) = (u.wrapping_sub(self.x0), v.wrapping_sub(self.y0));
        // Lazily: outside the box `dv` may be huge (wrapped) and the product would overflow.
        (du < self.box_w && dv < self.box_h).then(|| dv * self.box_w + du)
    }

    /// Pixel (u, v) (zero outside the box and outside the image).
    #[inline]
    pub fn pixel(&self, u: usize, v: usize) -> T {
        self.index(u, v)
            .and_then(|i| self.data.get(i).copied())
            .unwrap_or_default()
    }

    /// Pixel `i = v * width + u`.
    #[inline]
    pub fn at(&self, i: usize) -> T {
        if self.width == 0 {
            return T::default();
        }
        self.pixel(i % self.width, i / self.width)
    }

    /// The stored part of row `v`: (first column, pixels), or `None` when the row is outside
    /// the box.
    #[inline]
    pub fn row(&self, v: usize) -> Option<(usize, &[T])> {
        let dv = v.wrapping_sub(self.y0);
        if dv >= self.box_h {
            return None;
        }
        self.data
            .get(dv * self.box_w..(dv + 1) * self.box_w)
            .map(|r| (self.x0, r))
    }

    /// The whole image, row-major, `width * height` pixels.
    pub fn to_full(&self) -> Vec<T> {
        let mut out = vec![T::default(); self.width * self.height];
        for v in self.y0..self.y0 + self.box_h {
            if let Some((x0, r)) = self.row(v) {
                let o = v * self.width + x0;
                out[o..o + r.len()].copy_from_slice(r);
            }
        }
        out
    }

    /// Number of non-zero pixels.
    pub fn count_nonzero(&self) -> usize {
        self.data.iter().filter(|p| **p != T::default()).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_is_clipped_and_pixels_outside_are_zero() {
        let mut b = BoxImage::<u8>::zeros(6, 4, -2, 1, 2, 9);
        assert_eq!((b.x0, b.y0, b.box_w, b.box_h), (0, 1, 3, 3));
        let i = b.index(2, 3);
        assert_eq!(i, Some(8));
        if let Some(i) = i {
            b.data[i] = 7;
        }
        assert_eq!(b.pixel(2, 3), 7);
        assert_eq!(b.at(3 * 6 + 2), 7);
        assert_eq!(b.pixel(3, 3), 0);
        assert_eq!(b.pixel(2, 0), 0);
        assert_eq!(b.row(0), None);
        let full = b.to_full();
        assert_eq!(full.len(), 24);
        assert_eq!(full.iter().filter(|&&x| x == 7).count(), 1);
        assert_eq!(full[3 * 6 + 2], 7);
        assert_eq!(b.count_nonzero(), 1);
        let e = BoxImage::<u8>::zeros(6, 4, 5, 0, 4, 3);
        assert_eq!(e.box_w * e.box_h, 0);
        assert_eq!(e.to_full(), vec![0; 24]);
    }
}

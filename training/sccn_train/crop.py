"""SPEC 4 crop, the same formulas as sccn-core's `crop.rs` (read from it; f64 arithmetic).

Box [x0, x1) x [y0, y1) of w x h image px:
  scale s = S / max(w, h);  pasted size pw = round(w s), ph = round(h s) (half away from zero, clamped
  to 1..S);  integer offsets off_x = (S - pw) // 2, off_y = (S - ph) // 2.
  Crop point q (continuous crop px) <-> image point p = (q - off) / s + (x0, y0); crop pixel (i, j) is the
  point (i + 0.5, j + 0.5). Pixels off_x <= i < off_x + pw, off_y <= j < off_y + ph are sampled; all
  others are 0 in every tensor channel (so RGB padding is 0 in the net's [-1, 1] scale, mid grey).
Sampling at image point p:
  bilinear (RGB, probabilities): at pixel index p - 0.5, neighbours clamped to the image; probability
      planes at the segmentation resolution (downscale d) are sampled at p / d - 0.5;
  nearest (contour, and in training labels / coordinates): pixel floor(p), clamped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CropMap:
    x0: int
    y0: int
    x1: int
    y1: int
    size: int
    scale: float
    off_x: int
    off_y: int
    pw: int
    ph: int

    def crop_to_image(self, xc, yc):
        """Continuous crop coordinates -> continuous image coordinates (px)."""
        return ((np.asarray(xc, np.float64) - self.off_x) / self.scale + self.x0,
                (np.asarray(yc, np.float64) - self.off_y) / self.scale + self.y0)

    def image_to_crop(self, x, y):
        return ((np.asarray(x, np.float64) - self.x0) * self.scale + self.off_x,
                (np.asarray(y, np.float64) - self.y0) * self.scale + self.off_y)

    def pasted(self) -> np.ndarray:
        """(S, S) bool: the sampled (non-padding) crop pixels."""
        m = np.zeros((self.size, self.size), bool)
        m[self.off_y:self.off_y + self.ph, self.off_x:self.off_x + self.pw] = True
        return m


def _round_half_away(v: float) -> int:
    return int(math.floor(v + 0.5)) if v >= 0 else -int(math.floor(-v + 0.5))


def crop_map(box, size: int = 128) -> CropMap:
    x0, y0, x1, y1 = (int(v) for v in box)
    w, h = x1 - x0, y1 - y0
    if w <= 0 or h <= 0:
        raise ValueError(f"crop: empty box {box}")
    if size <= 0:
        raise ValueError(f"crop: size must be > 0, got {size}")
    s = float(size) / float(max(w, h))
    pw = min(max(_round_half_away(w * s), 1), size)
    ph = min(max(_round_half_away(h * s), 1), size)
    return CropMap(x0, y0, x1, y1, size, s, (size - pw) // 2, (size - ph) // 2, pw, ph)


def _points(cm: CropMap):
    """Image coordinates of the pasted pixel centres: X (pw,), Y (ph,)."""
    i = np.arange(cm.off_x, cm.off_x + cm.pw, dtype=np.float64) + 0.5
    j = np.arange(cm.off_y, cm.off_y + cm.ph, dtype=np.float64) + 0.5
    return (i - cm.off_x) / cm.scale + cm.x0, (j - cm.off_y) / cm.scale + cm.y0


def _tap(u: np.ndarray, n: int):
    f = np.floor(u)
    a = u - f
    i0 = np.clip(f, 0, n - 1).astype(np.int64)
    i1 = np.clip(f + 1, 0, n - 1).astype(np.int64)
    return i0, i1, a


def _nearest(p: np.ndarray, n: int):
    return np.clip(np.floor(p), 0, n - 1).astype(np.int64)


def crop_bilinear(img: np.ndarray, cm: CropMap, downscale: int = 1) -> np.ndarray:
    """img (H, W) or (H, W, C) (at image / downscale resolution) -> (S, S[, C]) float64, zero padding."""
    h, w = img.shape[:2]
    X, Y = _points(cm)
    d = float(downscale)
    x0, x1, ax = _tap(X / d - 0.5, w)
    y0, y1, ay = _tap(Y / d - 0.5, h)
    f = img.astype(np.float64)
    if f.ndim == 2:
        f = f[..., None]
    ax = ax[None, :, None]
    r0, r1 = f[y0], f[y1]
    top = r0[:, x0] * (1.0 - ax) + r0[:, x1] * ax
    bot = r1[:, x0] * (1.0 - ax) + r1[:, x1] * ax
    v = top * (1.0 - ay[:, None, None]) + bot * ay[:, None, None]
    out = np.zeros((cm.size, cm.size, f.shape[2]), np.float64)
    out[cm.off_y:cm.off_y + cm.ph, cm.off_x:cm.off_x + cm.pw] = v
    return out[..., 0] if img.ndim == 2 else out


def crop_nearest(img: np.ndarray, cm: CropMap) -> np.ndarray:
    """img (H, W) or (H, W, C) -> (S, S[, C]) same dtype, nearest (floor of the mapped point), zero padding."""
    h, w = img.shape[:2]
    X, Y = _points(cm)
    v = img[_nearest(Y, h)][:, _nearest(X, w)]
    out = np.zeros((cm.size, cm.size) + img.shape[2:], img.dtype)
    out[cm.off_y:cm.off_y + cm.ph, cm.off_x:cm.off_x + cm.pw] = v
    return out


def crop_rgb_tensor(rgb: np.ndarray, cm: CropMap) -> np.ndarray:
    """(H, W, 3) uint8 -> (3, S, S) float32 net input: bilinear v, then (v / 127.5 - 1) in f64, rounded to
    f32 once; padding 0 (as the core writes the tensor)."""
    v = crop_bilinear(rgb, cm)
    t = (v / 127.5 - 1.0)
    t[~cm.pasted()] = 0.0
    return np.ascontiguousarray(t.astype(np.float32).transpose(2, 0, 1))

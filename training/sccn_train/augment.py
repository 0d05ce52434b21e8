"""Augmentation. Photometric (RGB only): colour jitter (brightness, contrast, saturation, hue),
sharpness, posterize, noise. Geometric (every map alike): homographies (crop, scale, rotation,
perspective) applied with the same matrix to RGB (bilinear) and label / mask / coordinate maps
(nearest). Occluders: random shapes with foreign texture pasted over the target.
All randomness comes from a numpy Generator passed in (seeded per sample)."""

from __future__ import annotations

import numpy as np


def color_jitter(rgb: np.ndarray, rng: np.random.Generator, brightness=0.35, contrast=0.35, saturation=0.4,
                 hue=0.04) -> np.ndarray:
    """Brightness, contrast (about the image's mean grey), saturation (about each pixel's grey), hue
    (rotation about the grey axis, YIQ) and per-channel gains. Every step is affine in the pixel, so
    they are composed into one 3x4 matrix and applied in one pass (cv2.transform, rounding to
    nearest, saturating): the same result as applying them one after the other up to float rounding
    (tested); 13-25 ms -> 1-3 ms on a 384x512 window (two timings each, noisy VM)."""
    import cv2

    w = np.array([0.299, 0.587, 0.114], np.float64)
    b = rng.uniform(1 - brightness, 1 + brightness)
    c = rng.uniform(1 - contrast, 1 + contrast)
    s = rng.uniform(1 - saturation, 1 + saturation)
    a = rng.uniform(-hue, hue) * 2 * np.pi
    gains = rng.uniform(0.9, 1.1, size=3)
    mean_grey = b * float(w @ np.asarray(cv2.mean(np.ascontiguousarray(rgb))[:3]))
    sat = s * np.eye(3) + (1 - s) * np.outer(np.ones(3), w)
    yiq = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    post = np.diag(gains) @ np.linalg.inv(yiq) @ rot @ yiq @ sat
    m = np.concatenate([post * (c * b), (post @ np.full(3, (1 - c) * mean_grey))[:, None]], 1)
    return cv2.transform(np.ascontiguousarray(rgb), m.astype(np.float32))


def sharpness(rgb: np.ndarray, factor: float) -> np.ndarray:
    """PIL ImageEnhance.Sharpness: blend with the 3x3 smooth kernel [[1,1,1],[1,5,1],[1,1,1]]/13."""
    import cv2

    k = np.array([[1, 1, 1], [1, 5, 1], [1, 1, 1]], np.float32) / 13.0
    blur = cv2.filter2D(rgb.astype(np.float32), -1, k, borderType=cv2.BORDER_REFLECT_101)
    out = blur + factor * (rgb.astype(np.float32) - blur)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def posterize(rgb: np.ndarray, bits: int) -> np.ndarray:
    mask = np.uint8((0xFF << (8 - bits)) & 0xFF)
    return rgb & mask


def photometric(rgb: np.ndarray, rng: np.random.Generator, strength: float = 1.0) -> np.ndarray:
    """The photometric group of the paper, RGB only."""
    if strength <= 0:
        return rgb
    out = color_jitter(rgb, rng, 0.35 * strength, 0.35 * strength, 0.4 * strength, 0.04 * strength)
    if rng.random() < 0.5:
        out = sharpness(out, rng.uniform(0.0, 2.0))
    if rng.random() < 0.25:
        out = posterize(out, int(rng.integers(4, 8)))
    if rng.random() < 0.5:
        sd = np.float32(rng.uniform(1, 6))
        noise = rng.standard_normal(out.shape, dtype=np.float32) * sd
        out = np.clip(out.astype(np.float32) + noise, 0, 255).astype(np.uint8)
    return out


def random_homography(src_w: int, src_h: int, dst_w: int, dst_h: int, rng: np.random.Generator,
                      scale=(0.8, 1.25), rot_deg=15.0, persp=0.06, centre=None) -> np.ndarray:
    """Homography dst <- src (3x3, maps source pixel coordinates to destination ones): a random crop of
    size dst at a random scale / in-plane rotation / perspective, centred on `centre` (src px) or anywhere."""
    s = rng.uniform(*scale)
    a = np.deg2rad(rng.uniform(-rot_deg, rot_deg))
    if centre is None:
        cx = rng.uniform(dst_w / (2 * s), max(dst_w / (2 * s), src_w - dst_w / (2 * s)))
        cy = rng.uniform(dst_h / (2 * s), max(dst_h / (2 * s), src_h - dst_h / (2 * s)))
    else:
        cx, cy = centre
    # src -> dst: translate centre to origin, rotate+scale, translate to dst centre
    T1 = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1]], np.float64)
    R = np.array([[s * np.cos(a), -s * np.sin(a), 0], [s * np.sin(a), s * np.cos(a), 0], [0, 0, 1]], np.float64)
    T2 = np.array([[1, 0, dst_w / 2], [0, 1, dst_h / 2], [0, 0, 1]], np.float64)
    H = T2 @ R @ T1
    if persp > 0:
        import cv2

        corners = np.array([[0, 0], [dst_w, 0], [dst_w, dst_h], [0, dst_h]], np.float32)
        jitter = corners + rng.uniform(-persp, persp, (4, 2)).astype(np.float32) * np.array([dst_w, dst_h], np.float32)
        P = cv2.getPerspectiveTransform(corners, jitter).astype(np.float64)
        H = P @ H
    return H


def warp(img: np.ndarray, H: np.ndarray, dst_w: int, dst_h: int, nearest: bool) -> np.ndarray:
    """Apply the homography (src -> dst) to one map. Bilinear or nearest, BORDER_REFLECT_101 for all maps,
    so that every map sees the same source pixel for each destination pixel."""
    import cv2

    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    a = img
    if a.dtype == bool:
        a = a.astype(np.uint8)
    if a.ndim == 3 and a.shape[2] > 4:
        chans = [warp(a[:, :, i], H, dst_w, dst_h, nearest) for i in range(a.shape[2])]
        return np.stack(chans, axis=2).astype(img.dtype)
    out = cv2.warpPerspective(a, H, (dst_w, dst_h), flags=flags, borderMode=cv2.BORDER_REFLECT_101)
    if img.dtype == bool:
        out = out.astype(bool)
    return out


def random_occluder(h: int, w: int, rng: np.random.Generator, max_frac: float = 0.5) -> np.ndarray:
    """A random occluder mask (bool HxW): ellipse or polygon covering up to ~max_frac of the area."""
    import cv2

    m = np.zeros((h, w), np.uint8)
    cx, cy = rng.uniform(0, w), rng.uniform(0, h)
    r = np.sqrt(max_frac * h * w / np.pi) * rng.uniform(0.3, 1.0)
    if rng.random() < 0.5:
        axes = (max(1, int(r * rng.uniform(0.5, 1.5))), max(1, int(r * rng.uniform(0.3, 1.0))))
        cv2.ellipse(m, (int(cx), int(cy)), axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    else:
        n = int(rng.integers(3, 8))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = r * rng.uniform(0.4, 1.3, n)
        pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1).astype(np.int32)
        cv2.fillPoly(m, [pts], 1)
    return m.astype(bool)


def paste_occluder(rgb: np.ndarray, occ: np.ndarray, texture: np.ndarray) -> np.ndarray:
    out = rgb.copy()
    out[occ] = texture[occ]
    return out

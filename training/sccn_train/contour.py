"""SPEC 1 contour map, bit-exact with sccn-core's `contour_map`.

Per colour channel four Sobel responses (OpenCV kernels, correlation, BORDER_REFLECT_101):
g3x, g3y (3x3) and g5x, g5y (5x5). Integer score per pixel

    score = sum over R, G, B of 12 * (|g3x| + |g3y|) + (|g5x| + |g5y|)

and contour = score > T (T = 5760 by default, stored with the model).

Implementations: `sobel_responses_np` / `contour_score_reference` (numpy int32, the reference),
`contour_score_np` / `contour_map_np` (OpenCV's Sobel, the fast path of the data loop) and
`contour_map_torch` (float32 convolutions: every partial sum is an integer below 2**24, so float32
is exact and the result is bit-identical; tests check both against the reference hashes).
"""

from __future__ import annotations

import numpy as np

DEFAULT_CONTOUR_THRESHOLD = 5760

# OpenCV getDerivKernels: (kx, ky) for each response; response = sum ky[i] kx[j] src(y+i-r, x+j-r).
K3_SMOOTH = (1, 2, 1)
K3_DERIV = (-1, 0, 1)
K5_SMOOTH = (1, 4, 6, 4, 1)
K5_DERIV = (-1, -2, 0, 2, 1)


def _check_image(rgb: np.ndarray) -> None:
    if rgb.dtype != np.uint8:
        raise ValueError(f"contour: expected uint8 image, got {rgb.dtype}")
    if rgb.ndim not in (2, 3):
        raise ValueError(f"contour: expected HxW or HxWxC image, got shape {rgb.shape}")
    if rgb.shape[0] < 3 or rgb.shape[1] < 3:
        raise ValueError(f"contour: image must be at least 3x3 px for BORDER_REFLECT_101, got {rgb.shape}")


def _sep_corr(p: np.ndarray, kx, ky, r: int, h: int, w: int) -> np.ndarray:
    """Separable correlation on a 2-px reflect-padded int32 plane, kernel radius r."""
    off = 2 - r
    n = len(kx)
    rows = np.zeros((p.shape[0], w), np.int32)
    for j in range(n):
        if kx[j]:
            rows += kx[j] * p[:, off + j: off + j + w]
    out = np.zeros((h, w), np.int32)
    for i in range(n):
        if ky[i]:
            out += ky[i] * rows[off + i: off + i + h, :]
    return out


def sobel_responses_np(img: np.ndarray) -> dict[str, np.ndarray]:
    """The four responses (int32, same shape as `img`) keyed like sobel_reference.json:
    k3_dx1_dy0, k3_dx0_dy1, k5_dx1_dy0, k5_dx0_dy1. Works on HxW or HxWxC uint8."""
    _check_image(img)
    planes = img[..., None] if img.ndim == 2 else img
    h, w, c = planes.shape
    outs = {k: np.zeros((h, w, c), np.int32) for k in ("k3_dx1_dy0", "k3_dx0_dy1", "k5_dx1_dy0", "k5_dx0_dy1")}
    for ch in range(c):
        p = np.pad(planes[:, :, ch].astype(np.int32), 2, mode="reflect")  # numpy 'reflect' == REFLECT_101
        outs["k3_dx1_dy0"][:, :, ch] = _sep_corr(p, K3_DERIV, K3_SMOOTH, 1, h, w)
        outs["k3_dx0_dy1"][:, :, ch] = _sep_corr(p, K3_SMOOTH, K3_DERIV, 1, h, w)
        outs["k5_dx1_dy0"][:, :, ch] = _sep_corr(p, K5_DERIV, K5_SMOOTH, 2, h, w)
        outs["k5_dx0_dy1"][:, :, ch] = _sep_corr(p, K5_SMOOTH, K5_DERIV, 2, h, w)
    if img.ndim == 2:
        outs = {k: v[:, :, 0] for k, v in outs.items()}
    return outs


def contour_score_reference(rgb: np.ndarray) -> np.ndarray:
    """SPEC 1 integer score (int32, HxW) of an HxWx3 uint8 RGB image, from the numpy responses above
    (the reference the fast path is tested against)."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"contour: expected HxWx3 RGB, got shape {rgb.shape}")
    r = sobel_responses_np(rgb)
    s = 12 * (np.abs(r["k3_dx1_dy0"]) + np.abs(r["k3_dx0_dy1"])) + np.abs(r["k5_dx1_dy0"]) + np.abs(r["k5_dx0_dy1"])
    return s[:, :, 0] + s[:, :, 1] + s[:, :, 2]


def contour_score_np(rgb: np.ndarray) -> np.ndarray:
    """SPEC 1 integer score (int32, HxW) of an HxWx3 uint8 RGB image: OpenCV's Sobel (the kernels and
    BORDER_REFLECT_101 of SPEC 1, int16 output: |g3| <= 1020, |g5| <= 12240, exact), per-channel
    score in uint16 (<= 12 x 2040 + 24480 = 48960, exact), channel sum in int32. Bit-identical to
    `contour_score_reference` (tested) and 4x faster (32 -> 8 ms on a 384x512 window): the training
    data loop runs it per sample."""
    import cv2

    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"contour: expected HxWx3 RGB, got shape {rgb.shape}")
    _check_image(rgb)
    src = np.ascontiguousarray(rgb)
    g = [np.abs(cv2.Sobel(src, cv2.CV_16S, dx, dy, ksize=k, borderType=cv2.BORDER_REFLECT_101)).view(np.uint16)
         for k, dx, dy in ((3, 1, 0), (3, 0, 1), (5, 1, 0), (5, 0, 1))]
    s = (g[0] + g[1]) * np.uint16(12) + g[2] + g[3]
    # three adds rather than .sum(axis=2): numpy reduces a short trailing axis slowly
    return s[:, :, 0].astype(np.int32) + s[:, :, 1] + s[:, :, 2]


def contour_map_np(rgb: np.ndarray, threshold: int = DEFAULT_CONTOUR_THRESHOLD) -> np.ndarray:
    """SPEC 1 contour map: uint8 HxW, 1 = contour (score > threshold)."""
    return (contour_score_np(rgb) > int(threshold)).astype(np.uint8)


_TORCH_KERNELS = None


def _torch_kernels():
    """(4, 1, 5, 5) float32 weights: g3x, g3y (3x3 centred in 5x5), g5x, g5y."""
    global _TORCH_KERNELS
    if _TORCH_KERNELS is None:
        import torch

        k = np.zeros((4, 1, 5, 5), np.float32)
        k[0, 0, 1:4, 1:4] = np.outer(K3_SMOOTH, K3_DERIV)
        k[1, 0, 1:4, 1:4] = np.outer(K3_DERIV, K3_SMOOTH)
        k[2, 0] = np.outer(K5_SMOOTH, K5_DERIV)
        k[3, 0] = np.outer(K5_DERIV, K5_SMOOTH)
        _TORCH_KERNELS = torch.from_numpy(k)
    return _TORCH_KERNELS


def contour_score_torch(rgb):
    """SPEC 1 score with torch: `rgb` is a (B, 3, H, W) tensor of integer values 0..255 (any float or
    integer dtype). Returns (B, H, W) float32 holding exact integers. Bit-identical to the numpy
    reference because every product and partial sum is an integer < 2**24."""
    import torch
    import torch.nn.functional as F

    x = rgb.to(torch.float32)
    b, c, h, w = x.shape
    if h < 3 or w < 3:
        raise ValueError(f"contour: image must be at least 3x3 px, got {h}x{w}")
    x = x.reshape(b * c, 1, h, w)
    x = F.pad(x, (2, 2, 2, 2), mode="reflect")  # torch 'reflect' == REFLECT_101
    g = F.conv2d(x, _torch_kernels().to(x.device)).abs()  # (B*C, 4, H, W)
    s = 12.0 * (g[:, 0] + g[:, 1]) + (g[:, 2] + g[:, 3])
    return s.reshape(b, c, h, w).sum(dim=1)


def contour_map_torch(rgb, threshold: int = DEFAULT_CONTOUR_THRESHOLD):
    """(B, 3, H, W) integer-valued tensor -> (B, 1, H, W) float32 contour map in {0, 1}."""
    import torch

    return (contour_score_torch(rgb) > float(threshold)).to(torch.float32).unsqueeze(1)

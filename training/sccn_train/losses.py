"""Losses of the paper (section III), with the normalisations of its released code.

seg:  CE + Tversky (weights 1, 1); Tversky per sample and object class (background left out),
      alpha (false positives) = 0.3, beta (false negatives) = 0.7.
codes: L1 + 5 x contour-weighted L1, mean over pixels and the 3 channels: over the crop's pixels (the
      released code's, background code 0) or, with code_region="object", over the object's pixels only
      (the pose stage reads codes where the symmetry mask says "object", never off it: the background
      term only teaches codes that nothing reads and pulls the silhouette's codes towards 0).
symmetry: per crop and channel, sum|I| - |sum I * Î| on the object (sign invariant: flipping every
      sign of a channel in a crop leaves it unchanged) plus L1 of Î towards 0 off the object (the
      released code's "out mask" term; without it the background of Î is unconstrained, and SPEC 5
      uses |s| > 0.7 as the foreground mask). Normalised by 3 x pixels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def tversky_loss(logits, labels, alpha: float = 0.3, beta: float = 0.7, eps: float = 1e-6, skip_absent: bool = True):
    """logits (B, K+1, H, W), labels (B, H, W) int64 (0 = background).

    skip_absent: average only over (sample, class) pairs whose class is in the sample's ground truth.
    With K > 1 most classes are absent from a training window; their Tversky index is ~0 whatever the
    net does (TP = FN = 0), so they add a constant ~1 with no gradient and dilute the present classes
    (the released code averages over all pairs; it had K = 1). False positives of absent classes are
    still penalised by the cross-entropy term."""
    p = F.softmax(logits, dim=1)[:, 1:]
    k = logits.shape[1]
    t = F.one_hot(labels, k).permute(0, 3, 1, 2).to(p.dtype)[:, 1:]
    tp = (p * t).sum(dim=(2, 3))
    fp = (p * (1 - t)).sum(dim=(2, 3))
    fn = ((1 - p) * t).sum(dim=(2, 3))
    tv = (tp + eps) / (tp + alpha * fp + beta * fn + eps)
    if not skip_absent:
        return (1 - tv).mean()
    present = t.sum(dim=(2, 3)) > 0
    if not bool(present.any()):
        return (1 - tv).sum() * 0.0
    return (1 - tv)[present].mean()


def seg_loss(logits, labels, w_ce: float = 1.0, w_tversky: float = 1.0):
    ce = F.cross_entropy(logits, labels)
    tv = tversky_loss(logits, labels)
    return w_ce * ce + w_tversky * tv, {"ce": float(ce.detach()), "tversky": float(tv.detach())}


CODE_REGIONS = ("crop", "object")


def code_loss(pred_cc, gt_cc, contour, w_contour: float = 5.0, on=None):
    """pred_cc, gt_cc (B, 3, H, W); contour (B, 1, H, W) in {0, 1}, restricted to the object by the caller.
    on: None = mean over every pixel, else (B, 1, H, W) in {0, 1}: mean over those pixels only."""
    d = (pred_cc - gt_cc).abs()
    d = d + w_contour * contour * d
    if on is None:
        return d.mean()
    return (d * on).sum() / (on.sum() * d.shape[1]).clamp(min=1.0)


def symmetry_loss(pred_sym, gt_sym):
    """pred_sym (B, 3, H, W) in [-1, 1], gt_sym (B, 3, H, W) in {-1, 0, +1} (0 off the object)."""
    b, c, h, w = gt_sym.shape
    on = (gt_sym != 0).to(pred_sym.dtype)
    inside = gt_sym.abs().sum(dim=(2, 3)) - (gt_sym * pred_sym).sum(dim=(2, 3)).abs()  # (B, C)
    outside = ((1 - on) * pred_sym.abs()).sum(dim=(2, 3))
    return (inside + outside).sum() / (b * c * h * w)


def cc_loss(pred, gt_cc, gt_sym, contour, w_contour: float = 5.0, code_region: str = "crop"):
    """pred (B, 6, H, W) = [sigmoid code, tanh symmetry]; code_region: CODE_REGIONS."""
    if code_region not in CODE_REGIONS:
        raise ValueError(f"code region {code_region!r}: expected one of {', '.join(CODE_REGIONS)}")
    on = (gt_sym[:, :1] != 0).to(pred.dtype)
    lc = code_loss(pred[:, :3], gt_cc, contour * on, w_contour, on if code_region == "object" else None)
    ls = symmetry_loss(pred[:, 3:], gt_sym)
    return lc + ls, {"code": float(lc.detach()), "sym": float(ls.detach())}

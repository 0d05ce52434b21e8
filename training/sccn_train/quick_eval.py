"""Net-level proxy metrics from the latest checkpoints (NOT pose accuracy; that is `sccn eval`):

  python -m sccn_train.quick_eval --bop DATA --objects IDS --runs RUNS [--split test_synth] [--frames 20] [--crops 64]

seg: per-class IoU at full net resolution on unaugmented frames (argmax of the logits).
cc:  on unaugmented GT crops: mean |code - target| on object pixels, split into the error of each
     crop's mean code (`mean_code_offset`) and the error of the codes around that mean
     (`code_l1_centred`, against `per_crop_mean_baseline_l1`, what a flat code scores: below it, the
     codes carry surface structure even where their mean is off), the Pearson correlation of code
     and target per channel; the foreground mask of SPEC 5 (max_i |s_i| > 0.7) against the GT mask
     (IoU), and the fraction of object pixels whose symmetry signs match the target up to one global
     flip per crop and channel.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch


def code_error_parts(pred, target):
    """pred, target (3, P): codes of one crop's P object pixels. Returns a dict of
    l1 (mean |pred - target|), baseline (mean |target - mean(target)|: a flat code at the crop's
    true mean), centred (mean |(pred - mean(pred)) - (target - mean(target))|: the structure error,
    blind to a constant offset), offset (mean over channels of |mean(pred) - mean(target)|) and corr
    (mean over channels of the Pearson correlation; 0 for a channel that is constant in either)."""
    pred, target = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    pm, tm = pred.mean(1, keepdims=True), target.mean(1, keepdims=True)
    corr = []
    for c in range(pred.shape[0]):
        dp, dt = pred[c] - pm[c], target[c] - tm[c]
        den = np.sqrt((dp * dp).sum() * (dt * dt).sum())
        corr.append(float((dp * dt).sum() / den) if den > 1e-12 else 0.0)
    return {"l1": float(np.abs(pred - target).mean()), "baseline": float(np.abs(target - tm).mean()),
            "centred": float(np.abs((pred - pm) - (target - tm)).mean()),
            "offset": float(np.abs(pm - tm).mean()), "corr": float(np.mean(corr))}


def main(argv=None):
    from .bop import BopDataset, read_rgb
    from .data import CCSamples, SegSamples
    from .train import load_checkpoint, model_from_checkpoint

    ap = argparse.ArgumentParser()
    ap.add_argument("--bop", required=True)
    ap.add_argument("--objects", required=True)
    ap.add_argument("--runs", required=True)
    ap.add_argument("--split", default="test_synth")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--crops", type=int, default=64)
    ap.add_argument("--downscale", type=int, default=None,
                    help="seg net downscale (default: the checkpoint's; 2 for checkpoints that do not record it)")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    objs = [int(v) for v in a.objects.split(",")]
    ds = BopDataset(a.bop, a.split, objs)
    out = {"split": a.split}
    ck = load_checkpoint(a.runs, "seg")
    if ck is not None:
        m = model_from_checkpoint(ck)
        h, w = read_rgb(ds.frames[0].rgb_path).shape[:2]
        d = a.downscale or int(ck.get("extra", {}).get("downscale", 2))
        s = SegSamples(ds, objs, (h // d, w // d), d, augment=False)
        k = len(objs) + 1
        inter, union = np.zeros(k), np.zeros(k)
        rng = np.random.default_rng(0)
        for i in np.linspace(0, len(s) - 1, min(a.frames, len(s))).astype(int):
            x, y = s.sample(int(i), rng)
            with torch.no_grad():
                p = m(torch.from_numpy(x)[None])[0].argmax(0).numpy()
            for c in range(k):
                inter[c] += np.sum((p == c) & (y == c))
                union[c] += np.sum((p == c) | (y == c))
        iou = inter / np.maximum(union, 1)
        out["seg"] = {"epoch": ck["epoch"], "iou_background": round(float(iou[0]), 3),
                      "iou_per_object": {str(o): round(float(iou[j + 1]), 3) for j, o in enumerate(objs)},
                      "mean_object_iou": round(float(iou[1:].mean()), 3)}
    ck = load_checkpoint(a.runs, "cc")
    if ck is not None:
        m = model_from_checkpoint(ck)
        s = CCSamples(ds, objs, m_crop(ck), augment=False,
                      prob_downscale=int(ck.get("extra", {}).get("prob_downscale", 2)))
        trained = ck.get("extra", {}).get("colorcode")
        if trained:
            from .colorcode import ColorCodeSpec

            s.specs = {o: ColorCodeSpec.from_json(trained[str(o)]) for o in objs}
        rng = np.random.default_rng(0)
        parts, ious, signs = [], [], []
        for i in np.linspace(0, len(s) - 1, min(a.crops, len(s))).astype(int):
            x, cc, sym, _ = s.sample(int(i), rng)
            with torch.no_grad():
                o = m(torch.from_numpy(x)[None])[0].numpy()
            on = sym[0] != 0
            fg = np.abs(o[3:]).max(0) > 0.7
            ious.append((fg & on).sum() / max(1, (fg | on).sum()))
            if on.sum():
                parts.append(code_error_parts(o[:3][:, on], cc[:, on]))
                agree = []
                for c in range(3):
                    v = np.sign(o[3 + c][on]) == sym[c][on]
                    agree.append(max(v.mean(), 1 - v.mean()))
                signs.append(np.mean(agree))
        def avg(k):
            return round(float(np.mean([p[k] for p in parts])), 4)

        out["cc"] = {"epoch": ck["epoch"], "code_l1_on_object": avg("l1"),
                     "per_crop_mean_baseline_l1": avg("baseline"), "code_l1_centred": avg("centred"),
                     "mean_code_offset": avg("offset"), "code_correlation": avg("corr"),
                     "foreground_iou": round(float(np.mean(ious)), 3),
                     "sign_agreement_up_to_flip": round(float(np.mean(signs)), 3), "crops": len(ious)}
    print(json.dumps(out, indent=1))
    return out


def m_crop(ck):
    return int(ck.get("extra", {}).get("train_size", [128])[0])


if __name__ == "__main__":
    main()

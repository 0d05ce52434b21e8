"""Decoder upsampling study: accuracy after a short training, and ONNX Runtime speed, per variant;
also writes the whole-net ONNX files of each variant so that tract can be timed on them (Rust side).

  python -m sccn_train.upsample_study [--bop DATA --objects 1,5,...] [--steps 150] [--out DIR]

Accuracy: the colour-code net (the one that regresses fine detail) trained --steps steps from the same
seed on the same samples for each variant, then the mean cc loss and the mean colour-code L1 on the
object over a fixed held-out set (no augmentation). Without --bop a tiny generated dataset is used.
Speed: onnxruntime CPU, 1 thread, batch 1, median of --runs runs, at the package's shapes.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np
import torch

from .nets import UPSAMPLE_MODES, cc_net, seg_net


def ort_time(path, shape, runs):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    s = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(0).standard_normal(shape).astype(np.float32)
    name = s.get_inputs()[0].name
    for _ in range(3):
        s.run(None, {name: x})
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        s.run(None, {name: x})
        ts.append(time.perf_counter() - t)
    return 1000 * float(np.median(ts)), 1000 * float(np.min(ts))


def main(argv=None):
    from .bop import BopDataset
    from .data import CCSamples
    from .export import export_onnx
    from .losses import cc_loss
    from .tinybop import make_tiny_bop
    from .train import SampleDataset

    ap = argparse.ArgumentParser()
    ap.add_argument("--bop", default=None)
    ap.add_argument("--objects", default=None)
    ap.add_argument("--modes", default=",".join(UPSAMPLE_MODES))
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--crop", type=int, default=64)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seg-shape", default="1,4,240,320")
    ap.add_argument("--cc-shape", default="1,13,128,128")
    ap.add_argument("--n-objects", type=int, default=8)
    ap.add_argument("--out", default="upsample_study")
    ap.add_argument("--skip-train", action="store_true")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    os.makedirs(a.out, exist_ok=True)
    modes = a.modes.split(",")
    res = {m: {} for m in modes}
    seg_shape = tuple(int(v) for v in a.seg_shape.split(","))
    cc_shape = tuple(int(v) for v in a.cc_shape.split(","))
    # speed + ONNX files
    for m in modes:
        torch.manual_seed(0)
        for net, model, shape in (("seg", seg_net(a.n_objects, 16, 4, m), seg_shape),
                                  ("cc", cc_net(a.n_objects, None, 4, m), cc_shape)):
            p = os.path.join(a.out, f"{net}_{m}.onnx")
            export_onnx(model.eval(), shape, p)
            med, mn = ort_time(p, shape, a.runs)
            res[m][f"{net}_ort_ms"] = round(med, 2)
            res[m][f"{net}_ort_min_ms"] = round(mn, 2)
            print(f"{m:12s} {net}: ORT {med:.1f} ms (min {mn:.1f})", flush=True)
    # single-op upsampler files for tract (the largest seg decoder shape)
    c, h, w = 32, seg_shape[2] // 2, seg_shape[3] // 2
    from .nets import Upsample2x

    for m in modes:
        up = Upsample2x(c, m).eval()
        p = os.path.join(a.out, f"op_up_{m}_{c}x{h}x{w}.onnx")
        with torch.no_grad():
            torch.onnx.export(up, (torch.zeros(1, c, h, w),), p, opset_version=17, input_names=["input"],
                              output_names=["output"], dynamo=False)
        med, mn = ort_time(p, (1, c, h, w), a.runs)
        res[m]["op_ort_ms"] = round(med, 2)
        print(f"{m:12s} op {c}x{h}x{w} -> x2: ORT {med:.2f} ms", flush=True)
    if not a.skip_train:
        if a.bop:
            objs = [int(v) for v in a.objects.split(",")]
            tr = BopDataset(a.bop, "train_synth", objs)
            te = BopDataset(a.bop, "test_synth" if os.path.isdir(os.path.join(a.bop, "test_synth")) else "train_synth", objs)
        else:
            tmp = tempfile.mkdtemp(prefix="sccn_upstudy_")
            make_tiny_bop(tmp, scenes=4, per_scene=16, h=128, w=160, seed=0)
            objs = [1, 2]
            tr, te = BopDataset(tmp, "train_synth", objs), BopDataset(tmp, "test_synth", objs)
        trs = CCSamples(tr, objs, a.crop, augment=True)
        tes = CCSamples(te, objs, a.crop, augment=False)
        ds = SampleDataset(trs, seed=7, length=a.steps * a.batch)
        rng = np.random.default_rng(99)
        held = [tes.sample(int(i), rng) for i in np.linspace(0, len(tes) - 1, min(64, len(tes))).astype(int)]
        hx = torch.from_numpy(np.stack([h_[0] for h_ in held]))
        hcc, hsym, hct = (torch.from_numpy(np.stack([h_[k] for h_ in held])) for k in (1, 2, 3))
        for m in modes:
            torch.manual_seed(0)
            net = cc_net(len(objs), None, 4, m).to(memory_format=torch.channels_last)
            opt = torch.optim.Adam(net.parameters(), 1e-3)
            loader = torch.utils.data.DataLoader(ds, batch_size=a.batch, shuffle=False)
            t0 = time.time()
            for x, cc, sym, ct in loader:
                out = net(x.contiguous(memory_format=torch.channels_last))
                loss, _ = cc_loss(out, cc, sym, ct)
                opt.zero_grad()
                loss.backward()
                opt.step()
            net.eval()
            with torch.no_grad():
                out = net(hx)
                l, parts = cc_loss(out, hcc, hsym, hct)
                on = hsym[:, :1] != 0
                l1 = float(((out[:, :3] - hcc).abs() * on).sum() / (3 * on.sum()))
            res[m].update(heldout_loss=round(float(l), 4), heldout_code_l1_on_object=round(l1, 4),
                          train_s=round(time.time() - t0, 1))
            print(f"{m:12s} held-out loss {float(l):.4f}, code L1 on object {l1:.4f} ({time.time() - t0:.0f} s)", flush=True)
    with open(os.path.join(a.out, "upsample_study.json"), "w") as f:
        json.dump(res, f, indent=1)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

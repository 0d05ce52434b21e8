"""A package for timing only: the manifest (objects, thresholds, sizes) of an existing package with one
or both nets replaced by untrained nets of another architecture (pretrained lite0 encoder, random
decoder), exported as training would (fp32 + int8 QDQ). `sccn bench` on it gives the runner's speed
with that architecture before any training; its poses mean nothing (the manifest says so).

  $VENV/bin/python -m sccn_train.speed_package --like ../models/lmo --out /work/data/speed/lite_cc --cc lite0
  $VENV/bin/python -m sccn_train.speed_package --like ../models/lmo --out /work/data/speed/lite_seg2 --seg lite0 --downscale 2
"""

from __future__ import annotations

import argparse
import json
import os
import shutil

import numpy as np
import torch


def untrained_net(arch: str, kind: str, in_channels: int, out_channels: int, stages: int = 5):
    """A lite0 net with the ImageNet encoder and BN statistics moved off their init."""
    from .lite_nets import LiteUNet

    if arch != "lite0":
        raise ValueError(f"arch {arch!r}: only lite0 nets are built here (the UNet comes from --like)")
    m = LiteUNet(in_channels, out_channels, kind, stages)
    m.load_pretrained()
    return m.eval()


def main(argv=None):
    """The command line (module doc)."""
    from .export import export_onnx, quantize_int8
    from .tract_check import net_input

    p = argparse.ArgumentParser(prog="python -m sccn_train.speed_package", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--like", required=True, help="package whose manifest and other net are kept")
    p.add_argument("--out", required=True)
    p.add_argument("--seg", choices=["lite0"], default=None, help="replace the segmentation net")
    p.add_argument("--cc", choices=["lite0"], default=None, help="replace the colour-code net")
    p.add_argument("--seg-stages", type=int, default=5)
    p.add_argument("--cc-stages", type=int, default=5)
    p.add_argument("--downscale", type=int, default=None, help="seg net resolution = image / downscale (default: --like's)")
    a = p.parse_args(argv)
    torch.manual_seed(0)
    with open(os.path.join(a.like, "manifest.json")) as f:
        m = json.load(f)
    os.makedirs(a.out, exist_ok=True)
    for sec in ("segmentation", "colorcode"):
        for key in ("onnx", "onnx_int8"):
            if key in m[sec]:
                shutil.copyfile(os.path.join(a.like, m[sec][key]), os.path.join(a.out, m[sec][key]))
    rng = np.random.default_rng(0)
    if a.seg:
        seg = m["segmentation"]
        d = a.downscale or seg["downscale"]
        h, w = m["image"]["height"] // d, m["image"]["width"] // d
        seg.update(input=[1, 4, h, w], output=[1, seg["output"][1], h, w], downscale=d, arch=a.seg)
        net = untrained_net(a.seg, "seg", 4, seg["output"][1], a.seg_stages)
        seg["net_config"] = net.config
        path = export_onnx(net, seg["input"], os.path.join(a.out, seg["onnx"]))
        if "onnx_int8" in seg:
            quantize_int8(path, os.path.join(a.out, seg["onnx_int8"]), [net_input(seg["input"], rng) for _ in range(8)])
    if a.cc:
        cc = m["colorcode"]
        net = untrained_net(a.cc, "cc", cc["input"][1], 6, a.cc_stages)
        cc["arch"], cc["net_config"] = a.cc, net.config
        path = export_onnx(net, cc["input"], os.path.join(a.out, cc["onnx"]))
        if "onnx_int8" in cc:
            quantize_int8(path, os.path.join(a.out, cc["onnx_int8"]), [net_input(cc["input"], rng) for _ in range(8)])
    m["name"] = os.path.basename(os.path.normpath(a.out))
    m["comment"] = (f"TIMING ONLY: {a.like} with untrained nets (seg {a.seg or 'kept'}, cc {a.cc or 'kept'}); "
                    "made by python -m sccn_train.speed_package; its poses mean nothing")
    with open(os.path.join(a.out, "manifest.json"), "w") as f:
        json.dump(m, f, indent=1)
        f.write("\n")
    print(f"wrote {a.out}: seg {m['segmentation']['input']} ({a.seg or 'kept'}), cc {m['colorcode']['input']} ({a.cc or 'kept'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

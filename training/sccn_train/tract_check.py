"""Do tract (the host runner's backend) and ONNX Runtime compute the same nets? Runs every net of a
package (fp32 and int8) on the same inputs through both, tract via the `net_io` example of
runner-host (TractBackend as the runner loads it, sccn's own ops), and prints the max abs difference.

  cargo build --release -p sccn-host --example net_io
  $VENV/bin/python -m sccn_train.tract_check --model models/mine [--net-io target/release/examples/net_io]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import tempfile

import numpy as np

DEFAULT_NET_IO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "target", "release",
                              "examples", "net_io")


def net_input(shape, rng) -> np.ndarray:
    """A net input of the runner's value ranges: RGB in [-1, 1], a 0/1 contour plane, probabilities."""
    x = np.empty(shape, np.float32)
    x[:, :3] = rng.uniform(-1, 1, (shape[0], 3, *shape[2:]))
    x[:, 3] = rng.random((shape[0], *shape[2:])) < 0.2
    if shape[1] > 4:
        x[:, 4:] = rng.random((shape[0], shape[1] - 4, *shape[2:]))
    return x


def run_tract(net_io: str, onnx_path: str, x: np.ndarray, out_shape, ops: str = "sccn") -> tuple[np.ndarray, dict]:
    """The output of `onnx_path` on `x` as TractBackend computes it, and how many nodes ran on sccn's
    ops ({'depthwise': n, 'dense': n, '1x1': n, 'QuantizeLinear': n})."""
    with tempfile.TemporaryDirectory() as d:
        src, dst = os.path.join(d, "in.f32"), os.path.join(d, "out.f32")
        x.astype("<f4").tofile(src)
        shape = lambda s: "x".join(str(int(v)) for v in s)  # noqa: E731
        r = subprocess.run([net_io, onnx_path, shape(x.shape), shape(out_shape), src, dst, ops],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"net_io failed on {onnx_path}: {r.stderr.strip()}")
        counts = {k: int(v) for v, k in re.findall(r"(\d+) (depthwise|dense|1x1|QuantizeLinear)", r.stdout)}
        return np.fromfile(dst, "<f4").reshape(out_shape), counts


def depthwise_convs(onnx_path: str) -> int:
    """Depthwise (group = channels > 1) Conv nodes of an ONNX file."""
    import onnx

    g = onnx.load(onnx_path)
    shapes = {i.name: i.dims for i in g.graph.initializer}
    n = 0
    for node in g.graph.node:
        if node.op_type != "Conv":
            continue
        group = next((a.i for a in node.attribute if a.name == "group"), 1)
        w = shapes.get(node.input[1])
        n += int(group > 1 and w is not None and w[1] == 1)
    return n


def check_package(model_dir: str, net_io: str = DEFAULT_NET_IO, samples: int = 2, seed: int = 0) -> list[dict]:
    """One record per net file of the package: max abs difference tract - ORT over `samples` inputs,
    and for the int8 files also tract int8 - ORT fp32."""
    from .export import ort_run

    with open(os.path.join(model_dir, "manifest.json")) as f:
        m = json.load(f)
    rng = np.random.default_rng(seed)
    rows = []
    for sec in ("segmentation", "colorcode"):
        s = m[sec]
        xs = [net_input(s["input"], rng) for _ in range(samples)]
        fp32 = os.path.join(model_dir, s["onnx"])
        ort_fp32 = [ort_run(fp32, x) for x in xs]
        for key in ("onnx", "onnx_int8"):
            if key not in s:
                continue
            path = os.path.join(model_dir, s[key])
            runs = [run_tract(net_io, path, x, s["output"]) for x in xs]
            tr = [t for t, _ in runs]
            ort = ort_fp32 if key == "onnx" else [ort_run(path, x) for x in xs]
            row = {"net": s[key], "arch": s.get("arch", "unet"),
                   "tract_vs_ort": max(float(np.abs(a - b).max()) for a, b in zip(tr, ort)),
                   "output_scale": max(float(np.abs(b).max()) for b in ort),
                   "sccn_ops": runs[0][1], "depthwise_convs": depthwise_convs(path)}
            if key == "onnx_int8":
                row["tract_int8_vs_ort_fp32_mean"] = float(np.mean([np.abs(a - b).mean() for a, b in zip(tr, ort_fp32)]))
            rows.append(row)
    return rows


def main(argv=None):
    """The command line (module doc)."""
    p = argparse.ArgumentParser(prog="python -m sccn_train.tract_check", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, help="package directory")
    p.add_argument("--net-io", default=DEFAULT_NET_IO, help="the built net_io example")
    p.add_argument("--samples", type=int, default=2)
    a = p.parse_args(argv)
    if not os.path.exists(a.net_io):
        raise SystemExit(f"{a.net_io} is missing: cargo build --release -p sccn-host --example net_io")
    for r in check_package(a.model, a.net_io, a.samples):
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

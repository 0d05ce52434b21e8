"""Whole-net medians of tract (`runner-host/examples/tract_profile`, the runner's loading and sccn's
ops) and ONNX Runtime (1 intra-op thread) on the same nets, alternating, per round:

    cargo build --release -p sccn-host --example tract_profile
    $VENV/bin/python benches/tract_vs_ort.py ROUNDS NET.onnx:1x13x64x64 [NET.onnx:SHAPE ...]
"""
import os
import re
import subprocess
import sys
import time

import numpy as np
import onnxruntime as ort

PROFILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "target", "release", "examples",
                       "tract_profile")


def ort_median_ms(path, shape, runs=30):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    s = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(0).uniform(-1, 1, shape).astype(np.float32)
    name = s.get_inputs()[0].name
    for _ in range(3):
        s.run(None, {name: x})
    t = []
    for _ in range(runs):
        t0 = time.perf_counter()
        s.run(None, {name: x})
        t.append((time.perf_counter() - t0) * 1e3)
    return sorted(t)[len(t) // 2]


def main(argv):
    if len(argv) < 2:
        print(__doc__)
        return 2
    rounds = int(argv[0])
    nets = [(a.rsplit(":", 1)[0], tuple(int(v) for v in a.rsplit(":", 1)[1].split("x"))) for a in argv[1:]]
    for r in range(1, rounds + 1):
        for path, shape in nets:
            out = subprocess.run([PROFILE, path, "x".join(map(str, shape)), "30"], capture_output=True, text=True)
            m = re.search(r"whole-net median ([0-9.]+) ms", out.stdout)
            if not m:
                print(f"round {r} {path}: tract_profile failed: {out.stderr.strip()[-300:]}")
                continue
            tr, o = float(m.group(1)), ort_median_ms(path, shape)
            print(f"round {r} {path} {shape}: tract {tr:6.2f} ms  ORT {o:6.2f} ms  tract/ORT {tr / o:4.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Per-frame overhead of the Python module over the Rust call, one process, frames alternating.

    python bindings/python/bench.py [--frames 1000] [--model models/lmo]   (a --release build)

The Rust call is `Engine::estimate` (the CLI's `Session::estimate` with its report), timed in
Rust (`Estimator._time_rust_frame`, which leaves the frame copy and the result objects out);
the Python call is `Estimator.estimate(rgb)` timed around the call: argument checks, the copy
of the array, the GIL released and taken back, the lock, the report turned into `sccn.Result`
objects. Frames alternate R P P R R P ... so that a slower stretch of the machine hits both
alike. Prints a markdown table: wall times per frame, and per frame the time outside the
pipeline (wall time minus the report's `total_ms`), which is what each call adds around it.
"""
import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np
from PIL import Image

import sccn

ROOT = Path(__file__).resolve().parents[2]


def stats(v):
    s = sorted(v)
    return statistics.median(s), statistics.fmean(s), s[round(0.9 * (len(s) - 1))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=ROOT / "models/lmo")
    ap.add_argument("--image", default=ROOT / "fixtures/lmo-sample/rgb/000038.png")
    ap.add_argument("--camera", default=ROOT / "fixtures/lmo-sample/camera.json")
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--warmup", type=int, default=10)
    a = ap.parse_args()
    est = sccn.Estimator(a.model, camera=a.camera)
    rgb = np.asarray(Image.open(a.image).convert("RGB"))
    for _ in range(a.warmup):
        est._time_rust_frame(rgb)
        est.estimate(rgb)
    rust, py, rust_out, py_out = [], [], [], []

    def r():
        ns, total_ms = est._time_rust_frame(rgb)
        rust.append(ns / 1e6)
        rust_out.append(ns / 1e6 - total_ms)

    def p():
        t0 = time.perf_counter_ns()
        res = est.estimate(rgb)
        ms = (time.perf_counter_ns() - t0) / 1e6
        py.append(ms)
        py_out.append(ms - res[0].timings["total"])

    for i in range(a.frames):
        for f in ((r, p) if i % 2 == 0 else (p, r)):
            f()
    load = os.getloadavg()
    (rm, ra, r9), (pm, pa, p9) = stats(rust), stats(py)
    (rom, roa, _), (pom, poa, _) = stats(rust_out), stats(py_out)
    print(f"Python vs Rust call: {a.frames} frames each, alternating; {est.backend}; "
          f"package {a.model}; load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} "
          f"on {os.cpu_count()} CPUs")
    print()
    print("| call | median ms | mean ms | p90 ms | outside the pipeline, median / mean ms |")
    print("|---|---|---|---|---|")
    print(f"| Rust `Engine::estimate` | {rm:.3f} | {ra:.3f} | {r9:.3f} | {rom:.4f} / {roa:.4f} |")
    print(f"| Python `Estimator.estimate` | {pm:.3f} | {pa:.3f} | {p9:.3f} | {pom:.4f} / {poa:.4f} |")
    print()
    print(f"Python - Rust: median {pm - rm:+.3f} ms ({100 * (pm - rm) / rm:+.2f} %), "
          f"mean {pa - ra:+.3f} ms ({100 * (pa - ra) / ra:+.2f} %); outside the pipeline: "
          f"{pom - rom:+.4f} ms median ({100 * (pom - rom) / rm:+.3f} % of the Rust median)")


if __name__ == "__main__":
    main()

"""Poses of the LM-O sample frame with the shipped package, from Python.

    python bindings/python/examples/estimate.py      (from the repository root, sccn installed)
"""
import sys
from pathlib import Path

import numpy as np
from PIL import Image

import sccn

root = Path(__file__).resolve().parents[3]
model = sys.argv[1] if len(sys.argv) > 1 else root / "models/lmo"
frame = root / "fixtures/lmo-sample/rgb/000038.png"
est = sccn.Estimator(model, camera=root / "fixtures/lmo-sample/camera.json")
rgb = np.asarray(Image.open(frame).convert("RGB"))  # HxWx3 uint8
results = est.estimate(rgb)
for r in results:
    if not r.present:
        print(f"obj {r.obj_id:3} {r.name:12} absent")
    elif r.R is None:
        print(f"obj {r.obj_id:3} {r.name:12} detected at {r.box}, no pose: {r.reason}")
    else:
        print(f"obj {r.obj_id:3} {r.name:12} score {r.score:.3f}  t {np.round(r.t, 1)} mm  R {np.round(r.R, 3).tolist()}")
print(f"{results[0].timings['total']:.1f} ms, {est.backend}")

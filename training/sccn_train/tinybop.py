"""Writes a tiny BOP dataset (tests, the upsampling study) in the layout of INTERFACES.md, with numpy only (plus OpenCV for PNG).

Two objects: 1 = an ellipse "blob", 2 = a rectangle "box". Each object's model coordinates vary
linearly over its image region, and its colour follows its coordinates, so a net can learn the map.
"""
import json
import os

import numpy as np

from .bop import write_png
from .contour import contour_map_np

INFO = {
    "1": {"diameter": 100.0, "min_x": -40.0, "min_y": -30.0, "min_z": -20.0, "size_x": 80.0, "size_y": 60.0, "size_z": 40.0},
    "2": {"diameter": 120.0, "min_x": -50.0, "min_y": -25.0, "min_z": -30.0, "size_x": 100.0, "size_y": 50.0, "size_z": 60.0},
}
OBJECTS = {
    "contour_threshold": 5760,
    "objects": {
        "1": {"name": "blob", "diameter": 100.0, "mode": "anisotropic", "r_sym": [1, 0, 0, 0, 1, 0, 0, 0, 1],
              "sym_axes": [], "box_min": [-40.0, -30.0, -20.0], "box_size": [80.0, 60.0, 40.0],
              "mirror_rms_mm": 9.0, "mirror_max_mm": 20.0},
        "2": {"name": "box", "diameter": 120.0, "mode": "symmetric_anisotropic", "r_sym": [1, 0, 0, 0, 1, 0, 0, 0, 1],
              "sym_axes": ["x"], "box_min": [-50.0, -25.0, -30.0], "box_size": [100.0, 50.0, 60.0],
              "mirror_rms_mm": 0.5, "mirror_max_mm": 1.0},
    },
}


def make_tiny_bop(root, scenes=2, per_scene=4, h=64, w=96, seed=0, splits=("train_synth", "test_synth")):
    rng = np.random.default_rng(seed)
    os.makedirs(os.path.join(root, "models"), exist_ok=True)
    with open(os.path.join(root, "models", "models_info.json"), "w") as f:
        json.dump(INFO, f)
    with open(os.path.join(root, "sccn_objects.json"), "w") as f:
        json.dump(OBJECTS, f)
    with open(os.path.join(root, "camera.json"), "w") as f:
        json.dump({"cx": w / 2, "cy": h / 2, "fx": 100.0, "fy": 100.0, "width": w, "height": h, "depth_scale": 1.0}, f)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    for split in splits:
        for s in range(scenes):
            sdir = os.path.join(root, split, f"{s:06d}")
            for sub in ("rgb", "mask", "mask_visib", "coord", "contour"):
                os.makedirs(os.path.join(sdir, sub), exist_ok=True)
            sgt, sinfo, scam = {}, {}, {}
            for im in range(per_scene):
                bg = rng.integers(30, 90, 3)
                rgb = np.clip(bg + rng.normal(0, 6, (h, w, 3)), 0, 255)
                gts, infos = [], []
                for gi, oid in enumerate((1, 2)):
                    mi = INFO[str(oid)]
                    cx, cy = rng.uniform(20, w - 20), rng.uniform(16, h - 16)
                    rx, ry = rng.uniform(9, 16), rng.uniform(7, 12)
                    if oid == 1:
                        m = ((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 < 1
                    else:
                        m = (np.abs(xx - cx) < rx) & (np.abs(yy - cy) < ry)
                    # object 2 is drawn after object 1, so it is on top (visibility below)
                    u = np.clip((xx - (cx - rx)) / (2 * rx), 0, 1)
                    v = np.clip((yy - (cy - ry)) / (2 * ry), 0, 1)
                    zc = np.clip(0.5 + 0.5 * np.sin(3 * u + 2 * v), 0, 1)
                    coord = np.stack([u, v, zc], -1)
                    col = np.stack([60 + 180 * u, 60 + 180 * v, 60 + 150 * zc], -1) if oid == 1 else \
                        np.stack([200 - 150 * u, 80 + 100 * zc, 200 - 120 * v], -1)
                    rgb[m] = col[m]
                    gts.append({"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0.0, 0.0, 500.0], "obj_id": oid})
                    infos.append((m, coord))
                rgb = rgb.astype(np.uint8)
                # visibility: object 2 occludes object 1
                m1, c1 = infos[0]
                m2, c2 = infos[1]
                vis = [m1 & ~m2, m2]
                full = [m1, m2]
                coords = [c1, c2]
                info_json = []
                for gi in range(2):
                    vm = vis[gi]
                    ys, xs = np.nonzero(vm)
                    fys, fxs = np.nonzero(full[gi])
                    bb = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)] \
                        if len(xs) else [-1, -1, -1, -1]
                    bo = [int(fxs.min()), int(fys.min()), int(fxs.max() - fxs.min() + 1), int(fys.max() - fys.min() + 1)]
                    info_json.append({"bbox_obj": bo, "bbox_visib": bb, "px_count_all": int(full[gi].sum()),
                                      "px_count_valid": int(full[gi].sum()), "px_count_visib": int(vm.sum()),
                                      "visib_fract": float(vm.sum() / max(1, full[gi].sum()))})
                    q = np.round(coords[gi] * 65535).astype(np.uint16)
                    q[~vm] = 0
                    write_png(os.path.join(sdir, "coord", f"{im:06d}_{gi:06d}.png"), q)
                    write_png(os.path.join(sdir, "mask", f"{im:06d}_{gi:06d}.png"), full[gi].astype(np.uint8) * 255)
                    write_png(os.path.join(sdir, "mask_visib", f"{im:06d}_{gi:06d}.png"), vm.astype(np.uint8) * 255)
                write_png(os.path.join(sdir, "rgb", f"{im:06d}.png"), rgb)
                write_png(os.path.join(sdir, "contour", f"{im:06d}.png"), contour_map_np(rgb) * 255)
                sgt[str(im)] = gts
                sinfo[str(im)] = info_json
                scam[str(im)] = {"cam_K": [100.0, 0, w / 2, 0, 100.0, h / 2, 0, 0, 1], "depth_scale": 1.0}
            for name, d in (("scene_gt.json", sgt), ("scene_gt_info.json", sinfo), ("scene_camera.json", scam)):
                with open(os.path.join(sdir, name), "w") as f:
                    json.dump(d, f)
    return root

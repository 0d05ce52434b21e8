"""Pose accuracy of the colour-code stage alone, from a training checkpoint (no export, no seg net):

  python -m sccn_train.pose_eval --bop DATA --objects IDS --runs RUNS [--split test_synth] [--crops 200]

For unaugmented ground-truth crops of the split (the crop the runner would make from a perfect
segmentation: visible box, one-cell margin, 8-px grid), the cc net's codes are decoded (SPEC 6) at
the on-object contour pixels (SPEC 5 and 7), mapped back to image pixels and given to OpenCV's
EPnP RANSAC + LM refinement (every sign convention of the symmetric axes tried, the one with most
inliers kept; the core does the same). ADD(-S) < 0.1 d is counted per object (ADD-S for eggbox and
glue, as the LM-O tables). This is an upper bound of what the full pipeline can reach with this cc
net, and a way to see pose accuracy while a net trains; the product's number is `sccn eval`.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os

import numpy as np
import torch

SYMMETRIC_IDS = (10, 11)  # eggbox, glue: ADD-S in the LM-O tables


def read_ply_vertices(path: str) -> np.ndarray:
    """Vertex positions (N, 3) float64 of an ASCII or binary little-endian PLY (x, y, z first)."""
    with open(path, "rb") as f:
        header, props, n, fmt, in_vertex = [], [], 0, "ascii", False
        while True:
            line = f.readline()
            if not line:
                raise ValueError(f"{path}: no end_header")
            t = line.decode("ascii", "replace").strip()
            header.append(t)
            if t.startswith("format"):
                fmt = t.split()[1]
            elif t.startswith("element"):
                in_vertex = t.split()[1] == "vertex"
                if in_vertex:
                    n = int(t.split()[2])
            elif t.startswith("property") and in_vertex:
                props.append(t.split())
            elif t == "end_header":
                break
        names = [p[-1] for p in props]
        if names[:3] != ["x", "y", "z"]:
            raise ValueError(f"{path}: vertex properties start {names[:3]}, expected x y z")
        if fmt == "ascii":
            rows = [f.readline().split() for _ in range(n)]
            return np.array([[float(v) for v in r[:3]] for r in rows], np.float64)
        if fmt != "binary_little_endian":
            raise ValueError(f"{path}: PLY format {fmt} not supported")
        types = {"float": "<f4", "float32": "<f4", "double": "<f8", "uchar": "u1", "uint8": "u1",
                 "char": "i1", "int8": "i1", "short": "<i2", "ushort": "<u2", "int": "<i4", "uint": "<u4",
                 "int32": "<i4", "uint32": "<u4"}
        dt = np.dtype([(p[-1], types[p[1]]) for p in props])
        v = np.frombuffer(f.read(dt.itemsize * n), dt, count=n)
        return np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)


def add_error(R, t, R_gt, t_gt, pts, symmetric: bool) -> float:
    """ADD (or ADD-S: nearest transformed model point) in mm."""
    a = pts @ R.T + t
    b = pts @ R_gt.T + t_gt
    if not symmetric:
        return float(np.linalg.norm(a - b, axis=1).mean())
    d = ((b[:, None, :] - a[None, :, :]) ** 2).sum(-1)
    return float(np.sqrt(d.min(1)).mean())


def rotation_error_deg(R, R_gt, sym_rotations=()) -> float:
    """Angle of R_gt^T R (deg), the smallest over the object's discrete symmetries (BOP
    `symmetries_discrete`, their rotation parts), so a symmetric view does not count as an error."""
    best = 180.0
    for c in [np.eye(3), *sym_rotations]:
        m = R_gt.T @ R @ c
        cosang = np.clip((np.trace(m) - 1.0) / 2.0, -1.0, 1.0)
        best = min(best, float(np.degrees(np.arccos(cosang))))
    return best


def crop_correspondences(out: np.ndarray, x: np.ndarray, meta: dict, spec, budget: int = 500,
                         contour_only: bool = True):
    """(2D image points (M, 2), code (M, 3), signs (M, 3)) at the on-object (contour) pixels of one crop."""
    cm = meta["crop"]
    code, sym = out[:3], out[3:]
    fg = np.abs(sym).max(0) > 0.7
    sel = fg
    if contour_only:
        sel = sel & (x[3] > 0.5)
    pasted = np.zeros_like(sel)
    pasted[cm.off_y:cm.off_y + cm.ph, cm.off_x:cm.off_x + cm.pw] = True
    sel = sel & pasted
    jj, ii = np.nonzero(sel)
    if len(ii) > budget:  # every k-th in raster order (SPEC 7's last step)
        k = int(np.ceil(len(ii) / budget))
        jj, ii = jj[::k], ii[::k]
    xi, yi = cm.crop_to_image(ii + 0.5, jj + 0.5)
    wx0, wy0 = meta["window_origin"]
    pts2 = np.stack([xi + wx0, yi + wy0], 1)
    return pts2, code[:, jj, ii].T, np.sign(sym[:, jj, ii].T)


def solve(pts2, code, signs, spec, K, reproj_px: float = 3.0):
    """Best pose over the sign conventions of the symmetric axes: (R, t, inliers) or None."""
    import cv2

    best = None
    axes = spec.active_sym_axes
    for flips in itertools.product([1.0, -1.0], repeat=len(axes)):
        s = signs.copy()
        for a, fl in zip(axes, flips):
            s[:, a] *= fl
        pts3 = spec.decode(code, s).astype(np.float64)
        if len(pts3) < 6:
            continue
        ok, rvec, tvec, inl = cv2.solvePnPRansac(pts3, pts2.astype(np.float64), K, None, iterationsCount=200,
                                                 reprojectionError=reproj_px, confidence=0.999,
                                                 flags=cv2.SOLVEPNP_EPNP)
        if not ok or inl is None or len(inl) < 6:
            continue
        i = inl[:, 0]
        rvec, tvec = cv2.solvePnPRefineLM(pts3[i], pts2[i].astype(np.float64), K, None, rvec, tvec)
        proj, _ = cv2.projectPoints(pts3[i], rvec, tvec, K, None)
        err = float(np.linalg.norm(proj.reshape(-1, 2) - pts2[i], axis=1).mean())
        # most inliers, then the smaller reprojection error (a mirrored solution can keep every
        # inlier of a shallow object within the threshold)
        if best is None or (len(i), -err) > (best[2], -best[3]):
            best = (cv2.Rodrigues(rvec)[0], tvec.reshape(3), len(i), err)
    return None if best is None else best[:3]


def main(argv=None):
    from .bop import BopDataset
    from .colorcode import ColorCodeSpec
    from .data import CCSamples
    from .quick_eval import m_crop
    from .train import load_checkpoint, model_from_checkpoint

    ap = argparse.ArgumentParser()
    ap.add_argument("--bop", required=True)
    ap.add_argument("--objects", required=True)
    ap.add_argument("--runs", default=None, help="checkpoint directory (the cc net's last checkpoint)")
    ap.add_argument("--onnx", default=None, help="or a package's cc.onnx (fp32 or int8; run by onnxruntime)")
    ap.add_argument("--split", default="test_synth")
    ap.add_argument("--crops", type=int, default=200, help="GT crops, spread over the split (default 200)")
    ap.add_argument("--budget", type=int, default=500, help="point budget per crop (default 500)")
    ap.add_argument("--all-pixels", action="store_true", help="use every on-object pixel, not only contours")
    ap.add_argument("--reproj-px", type=float, default=3.0,
                    help="RANSAC inlier threshold in px (default 3; the package's runner uses its manifest's)")
    ap.add_argument("--json", default=None, help="also write the result here")
    ap.add_argument("--oracle", action="store_true",
                    help="use the ground-truth codes instead of the net's (checks this tool: expect ~100%%)")
    ap.add_argument("--oracle-noise", type=float, default=0.0,
                    help="with --oracle: Gaussian noise of this std added to each code value (code units, 0-1)")
    ap.add_argument("--oracle-offset", type=float, default=0.0,
                    help="with --oracle: a per-crop constant code offset of this std (code units, 0-1)")
    ap.add_argument("--crop", type=int, default=64, help="crop size for --oracle without a net (default 64)")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    objs = [int(v) for v in a.objects.split(",")]
    ds = BopDataset(a.bop, a.split, objs)
    if a.oracle and not (a.onnx or a.runs):
        crop, epoch, prob_d, trained, net = a.crop, None, 4, None, None
    elif a.onnx:
        import onnxruntime as ort

        sess = ort.InferenceSession(a.onnx, providers=["CPUExecutionProvider"])
        inp = sess.get_inputs()[0]
        crop, epoch, prob_d, trained = int(inp.shape[-1]), None, 2, None
        man = os.path.join(os.path.dirname(os.path.abspath(a.onnx)), "manifest.json")
        if os.path.exists(man):
            with open(man) as f:
                mf = json.load(f)
            prob_d = int(mf.get("segmentation", {}).get("downscale", 2))
            trained = {str(ob["obj_id"]): ob["colorcode"] for ob in mf.get("objects", []) if "colorcode" in ob}

        def net(x):
            return sess.run(None, {inp.name: x[None]})[0][0]
    else:
        if a.runs is None:
            raise SystemExit("pose_eval: give --runs or --onnx")
        ck = load_checkpoint(a.runs, "cc")
        if ck is None:
            raise SystemExit(f"pose_eval: no cc checkpoint in {a.runs}")
        m = model_from_checkpoint(ck).eval()
        crop, epoch = m_crop(ck), ck["epoch"]
        prob_d = int(ck.get("extra", {}).get("prob_downscale", 2))
        trained = ck.get("extra", {}).get("colorcode")

        def net(x):
            with torch.no_grad():
                return m(torch.from_numpy(x)[None])[0].numpy()
    s = CCSamples(ds, objs, crop, augment=False, prob_downscale=prob_d)
    if trained:
        s.specs = {o: ColorCodeSpec.from_json(trained[str(o)]) for o in objs}
    models = {o: read_ply_vertices(os.path.join(a.bop, "models", f"obj_{o:06d}.ply")) for o in objs}
    diam = {o: float(ds.object_entry(o)["diameter"]) for o in objs}
    sym_rot = {o: [np.asarray(m, np.float64).reshape(4, 4)[:3, :3]
                   for m in ds.object_entry(o).get("symmetries_discrete", [])] for o in objs}
    rng = np.random.default_rng(0)
    sub = {o: models[o][rng.permutation(len(models[o]))[:1000]] for o in objs}
    hits = {o: [0, 0] for o in objs}
    rel_err = []  # ADD(-S) / diameter per crop (inf: no pose), for the distribution
    depth_ratio = []  # estimated / true depth of the object centre, per crop with a pose
    rot_err = []  # rotation error (deg), up to the object's discrete symmetries
    rot_by_obj = {}
    for i in np.linspace(0, len(s) - 1, min(a.crops, len(s))).astype(int):
        x, cc, sym, _ = s.sample(int(i), rng)
        meta = s.last_meta
        g = meta["gt"]
        if a.oracle:
            o = np.concatenate([cc, sym], 0).astype(np.float32)
            if a.oracle_noise > 0 or a.oracle_offset > 0:
                o[:3] += (rng.normal(0, a.oracle_noise, o[:3].shape)
                          + rng.normal(0, a.oracle_offset, (3, 1, 1))).astype(np.float32)
                o[:3] = np.clip(o[:3], 0, 1)
        else:
            o = net(x)
        spec = s.specs[g.obj_id]
        pts2, code, signs = crop_correspondences(o, x, meta, spec, a.budget, not a.all_pixels)
        K = ds.frames[meta["frame"]].cam_K
        res = solve(pts2, code, signs, spec, K, a.reproj_px) if len(pts2) >= 6 else None
        hits[g.obj_id][1] += 1
        if res is not None:
            err = add_error(res[0], res[1], g.cam_R, g.cam_t, sub[g.obj_id], g.obj_id in SYMMETRIC_IDS)
            hits[g.obj_id][0] += int(err < 0.1 * diam[g.obj_id])
            rel_err.append(err / diam[g.obj_id])
            depth_ratio.append(float(res[1][2] / g.cam_t[2]))
            rot_err.append(rotation_error_deg(res[0], g.cam_R, sym_rot[g.obj_id]))
            rot_by_obj.setdefault(g.obj_id, []).append(rot_err[-1])
        else:
            rel_err.append(float("inf"))
    per = {str(o): round(100.0 * h / max(1, n), 1) for o, (h, n) in hits.items()}
    out = {"split": a.split, "epoch": epoch, "crops": int(sum(n for _, n in hits.values())),
           "add_s_0.1d_percent": per,
           "reproj_px": a.reproj_px,
           "add_over_diameter_quartiles": [round(float(q), 3) for q in np.quantile(np.array(rel_err), [0.25, 0.5, 0.75])]
           if rel_err else [],
           "rotation_error_deg_quartiles": [round(float(q), 1) for q in np.quantile(np.array(rot_err), [0.25, 0.5, 0.75])]
           if rot_err else [],
           "median_rotation_error_deg": {str(o): round(float(np.median(v)), 1) for o, v in sorted(rot_by_obj.items())},
           "depth_ratio_quartiles": [round(float(q), 3) for q in np.quantile(np.array(depth_ratio), [0.25, 0.5, 0.75])]
           if depth_ratio else [], "mean": round(float(np.mean([float(v) for v in per.values()])), 1)}
    print(json.dumps(out, indent=1))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()

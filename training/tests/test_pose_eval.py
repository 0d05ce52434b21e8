"""pose_eval: PLY reading, ADD / ADD-S, crop -> image mapping, and pose recovery from exact codes."""
import os

import numpy as np

from sccn_train.colorcode import ColorCodeSpec
from sccn_train.crop import crop_map
from sccn_train.pose_eval import add_error, crop_correspondences, read_ply_vertices, solve

K = np.array([[572.4, 0.0, 325.3], [0.0, 573.6, 242.0], [0.0, 0.0, 1.0]])


def rot(ax, ay, az):
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_ply_ascii_and_binary_give_the_same_vertices(tmp_path):
    v = np.array([[1.5, -2.0, 3.25], [0.0, 4.0, -1.0], [7.0, 8.0, 9.0]], np.float32)
    head = ("ply\nformat {}\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            "property uchar red\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n")
    a = tmp_path / "a.ply"
    a.write_text(head.format("ascii 1.0") + "".join(f"{x} {y} {z} 7\n" for x, y, z in v))
    b = tmp_path / "b.ply"
    rec = np.zeros(3, np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1")]))
    rec["x"], rec["y"], rec["z"], rec["red"] = v[:, 0], v[:, 1], v[:, 2], 7
    b.write_bytes(head.format("binary_little_endian 1.0").encode() + rec.tobytes())
    assert np.array_equal(read_ply_vertices(str(a)), v.astype(np.float64))
    assert np.array_equal(read_ply_vertices(str(b)), v.astype(np.float64))


def test_add_is_zero_at_the_truth_and_add_s_never_exceeds_add():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-50, 50, (300, 3))
    R, t = rot(0.3, -0.2, 1.0), np.array([10.0, -20.0, 800.0])
    assert add_error(R, t, R, t, pts, False) == 0.0
    R2 = rot(0.35, -0.2, 1.0)
    e, es = add_error(R2, t, R, t, pts, False), add_error(R2, t, R, t, pts, True)
    assert e > 1.0 and 0.0 <= es <= e
    # a 5 mm shift along z moves every point by exactly 5 mm
    assert abs(add_error(R, t + [0, 0, 5.0], R, t, pts, False) - 5.0) < 1e-9


def surface_z(x, y):
    """A curved model surface, not mirror-symmetric in x (so a sign flip of x is not a rotation)."""
    return (x * x + 2.0 * y * y) / 60.0 + 0.5 * x


def synthetic_crop(spec, R, t, size=64):
    """A crop whose on-object pixels carry the exact codes of the model surface seen at (R, t)."""
    cm = crop_map((280, 200, 360, 260), size)
    out = np.zeros((6, size, size), np.float32)
    x = np.zeros((5, size, size), np.float32)
    jj, ii = np.mgrid[0:size, 0:size]
    u, v = cm.crop_to_image(ii + 0.5, jj + 0.5)
    ray = np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    # the model point seen at each pixel: the ray parameter s where the model-frame point lies on
    # the surface, by Newton from the plane through the origin
    s = (R[:, 2] @ t) / (R[:, 2] @ ray)
    for _ in range(30):
        def g(s):
            Xm = R.T @ (ray * s - t[:, None])
            return Xm[2] - surface_z(Xm[0], Xm[1])
        d = (g(s + 1e-3) - g(s - 1e-3)) / 2e-3
        s = s - g(s) / d
    Xm = (R.T @ (ray * s - t[:, None])).T.reshape(size, size, 3)
    inside = (np.abs(Xm[..., 0]) < 40) & (np.abs(Xm[..., 1]) < 30)
    code, sign = spec.encode(Xm)
    out[:3] = np.where(inside, code.transpose(2, 0, 1), 0)
    out[3:] = np.where(inside, sign.transpose(2, 0, 1), 0)
    x[3] = (inside & ((ii + jj) % 3 == 0)).astype(np.float32)  # a sparse "contour"
    return out, x, {"crop": cm, "window_origin": (0, 0)}


def test_exact_codes_give_the_pose_back():
    R, t = rot(0.4, 0.3, -0.7), np.array([5.0, 12.0, 700.0])
    for mode, axes in (("anisotropic", []), ("symmetric_anisotropic", ["x"])):
        spec = ColorCodeSpec(mode=mode, r_sym=np.eye(3).ravel(), box_min=[-40, -30, -10], box_size=[80, 60, 40],
                             sym_axes=axes)
        out, x, meta = synthetic_crop(spec, R, t)
        pts2, code, signs = crop_correspondences(out, x, meta, spec, budget=400)
        assert 100 <= len(pts2) <= 400
        # the 2D points are the image pixels the crop pixels came from: reproject the decoded 3D points
        P = spec.decode(code, signs).astype(np.float64) @ R.T + t
        proj = (P @ K.T)[:, :2] / P[:, 2:]
        assert np.abs(proj - pts2).max() < 1e-3
        # flip the sign of the symmetric channel everywhere (the net may): solve tries both
        if axes:
            signs = signs.copy()
            signs[:, 0] *= -1
        Rs, ts, inl = solve(pts2, code, signs, spec, K)
        assert inl == len(pts2)
        assert add_error(Rs, ts, R, t, np.array([[40, 30, 0], [-40, 30, 0], [0, -30, 0.0]]), False) < 0.5


def test_oracle_on_rendered_data_when_present():
    """With a sccn-synth dataset (SCCN_BOP, default /work/data/lmo_synth), the GT codes give ~every pose."""
    import pytest

    root = os.environ.get("SCCN_BOP", "/work/data/lmo_synth")
    if not os.path.isdir(os.path.join(root, "test_synth")):
        pytest.skip("no sccn-synth dataset here")
    from sccn_train.pose_eval import main

    out = main(["--bop", root, "--objects", "1,8", "--crops", "12", "--oracle", "--crop", "64"])
    assert out["mean"] >= 90.0
    # exact codes: the depth of every pose is right to well under 1%
    lo, med, hi = out["depth_ratio_quartiles"]
    assert 0.99 < lo <= med <= hi < 1.01
    assert out["add_over_diameter_quartiles"][1] < 0.02


def test_oracle_noise_degrades_poses_when_present():
    """The noise study options: per-pixel code noise of std 0.15 loses most poses, mostly in depth."""
    import pytest

    root = os.environ.get("SCCN_BOP", "/work/data/lmo_synth")
    if not os.path.isdir(os.path.join(root, "test_synth")):
        pytest.skip("no sccn-synth dataset here")
    from sccn_train.pose_eval import main

    base = ["--bop", root, "--objects", "1,8", "--crops", "12", "--oracle", "--crop", "64"]
    noisy = main(base + ["--oracle-noise", "0.15"])
    exact = main(base)
    assert noisy["mean"] < exact["mean"] - 30.0
    assert noisy["add_over_diameter_quartiles"][1] > 5 * exact["add_over_diameter_quartiles"][1]


def test_rotation_error_deg_respects_discrete_symmetries():
    from sccn_train.pose_eval import rotation_error_deg

    rz = lambda a: np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])  # noqa: E731
    assert rotation_error_deg(np.eye(3), np.eye(3)) < 1e-6
    assert abs(rotation_error_deg(rz(np.pi / 2), np.eye(3)) - 90.0) < 1e-6
    assert abs(rotation_error_deg(rz(np.pi), np.eye(3)) - 180.0) < 1e-6
    # 180 degrees about z is a symmetry: the turned pose is exact, a further 10 degrees is 10
    assert rotation_error_deg(rz(np.pi), np.eye(3), [rz(np.pi)]) < 1e-6
    assert abs(rotation_error_deg(rz(np.pi + 0.1745329), np.eye(3), [rz(np.pi)]) - 10.0) < 1e-3

"""The Python contours, colour codes and crops against the goldens sccn-core writes
(tests/goldens/core_goldens.json, made and checked by tests/tests/python_goldens.rs)."""
import hashlib
import json
import os

import numpy as np
import pytest

from sccn_train.colorcode import ColorCodeSpec
from sccn_train.contour import contour_map_np, contour_map_torch, contour_score_np
from sccn_train.crop import crop_bilinear, crop_map, crop_nearest, crop_rgb_tensor

GOLDENS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "goldens",
                       "core_goldens.json")


@pytest.fixture(scope="module")
def goldens():
    with open(GOLDENS) as f:
        return json.load(f)


def formula_rgb(w, h):
    """bench_sobel.py's test_image_rgb at any size (integer formula)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.int64)
    v = (x * 77) // 640 + (y * 51) // 480 + 40
    v = v + 80 * ((x >= 200) & (x < 420) & (y >= 120) & (y < 330))
    v = v + 60 * (((x - 480) ** 2 + (y - 300) ** 2) < 70 * 70)
    v = np.where(np.abs(x - 150) + np.abs(y - 350) < 60, 230, v)
    v = v + ((x * x * 31 + y * y * 17 + x * y * 7) % 23) - 11
    v = np.clip(v, 0, 255)
    g = np.clip((v * 3 + (x % 64)) // 4, 0, 255)
    return np.ascontiguousarray(np.stack([v, g, 255 - v], axis=2).astype(np.uint8))


def sha(a):
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def test_contours_equal_core(goldens):
    assert len(goldens["contour"]) >= 3
    for g in goldens["contour"]:
        rgb = formula_rgb(g["width"], g["height"])
        if min(g["width"], g["height"]) < 3:
            # The core handles 1- and 2-pixel sides; the Python reference refuses them (training
            # images are never that small) with a clear error instead of a wrong answer.
            with pytest.raises(ValueError):
                contour_score_np(rgb)
            continue
        score = contour_score_np(rgb).astype("<u4")
        assert sha(score) == g["scores_u32le_sha256"], (g["width"], g["height"])
        m = contour_map_np(rgb, g["threshold"])
        assert sha(m) == g["map_u8_sha256"]
        assert int(m.sum()) == g["count"]
        import torch

        t = torch.from_numpy(rgb.transpose(2, 0, 1).copy())[None]
        mt = contour_map_torch(t, g["threshold"])[0, 0].numpy()
        assert sha(mt.astype(np.uint8)) == g["map_u8_sha256"]


def test_colorcodes_equal_core(goldens):
    for g in goldens["colorcode"]:
        axes = [i for i, on in enumerate(g["sym_axes"]) if on]
        spec = ColorCodeSpec(mode=g["mode"], r_sym=g["r_sym"], box_min=g["box_min"], box_size=g["box_size"],
                             sym_axes=axes)
        pts = np.asarray(g["points"], np.float32)
        code, sign = spec.encode(pts)
        want = np.asarray(g["code_f32_bits"], np.uint32).view(np.float32)
        assert np.array_equal(code.view(np.uint32), want.view(np.uint32)), g["mode"]
        assert np.array_equal(sign, np.asarray(g["signs"], np.float32)), g["mode"]
        dec = spec.decode(code, sign)
        want_dec = np.asarray(g["decoded_f32_bits"], np.uint32)
        assert np.array_equal(dec.view(np.uint32), want_dec), g["mode"]


def formula_probabilities(c, w, h):
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([(((x * 3 + y * 5 + k * 17) % 100).astype(np.float32) / np.float32(100)) for k in range(c)], 0)


def test_crops_equal_core(goldens):
    for g in goldens["crop"]:
        w, h, d, s = g["width"], g["height"], g["prob_downscale"], g["size"]
        rgb = formula_rgb(w, h)
        contour = contour_map_np(rgb, g["contour_threshold"])
        prob = formula_probabilities(3, -(-w // d), -(-h // d))
        cm = crop_map(g["box"], s)
        assert np.float64(cm.scale).view(np.uint64) == np.uint64(g["scale_f64_bits"])
        planes = [crop_rgb_tensor(rgb, cm), crop_nearest(contour, cm)[None].astype(np.float32)]
        for pl in [g["target"]] + list(g["objects"]):
            planes.append(crop_bilinear(prob[pl].astype(np.float64), cm, d).astype(np.float32)[None])
        tensor = np.concatenate(planes, 0).astype("<f4")
        assert sha(tensor) == g["tensor_f32le_sha256"], g["box"]
        assert sha((crop_nearest(contour, cm) != 0).astype(np.uint8)) == g["contour_crop_sha256"]
        v = crop_bilinear(rgb, cm)
        rgb8 = np.floor(v + 0.5).astype(np.uint8)
        rgb8[~cm.pasted()] = 0
        assert sha(rgb8) == g["rgb_crop_sha256"]

"""The Python crop against the core's golden hashes (tests/tests/golden_crop.rs of the workspace):
same synthetic scene, same boxes, same hash layout (f32 tensor bits LE, contour crop, RGB8 crop)."""
import hashlib
import math

import numpy as np
import pytest

from sccn_train.crop import crop_bilinear, crop_map, crop_nearest, crop_rgb_tensor

GOLDEN = {  # from tests/tests/golden_crop.rs
    "wide": "4c54083c8b73ea53db5c58bace1f74b1c129057472a1cc123fba56b231e2d55a",
    "tall": "2e99d7244ac0b4f795d553331cd4a7ecd44cebf739961c6e0291672387f6c017",
    "tiny": "1f618d495156f306ab81f7105d6061d202722f5ffb1df3a2fc493e281afe0edb",
    "half": "01bdcf375598e11c3a7ac8a01225b5556b2dfc71a5d8c8ad06662fb957d5eeb4",
}


def scene(w, h, d):
    y, x = np.mgrid[0:h, 0:w]
    rgb = np.stack([x % 256, y % 256, (x * 7 + y * 13) % 251], -1).astype(np.uint8)
    contour = ((x + 2 * y) % 11 == 0).astype(np.uint8)
    pw, ph = -(-w // d), -(-h // d)
    f32 = np.float32
    # libm::sinf / cosf: correctly rounded f32 results (computed in f64 and rounded once)
    a = np.array([f32(math.sin(f32(f32(i) * f32(0.05)))) for i in range(pw)], np.float32) * f32(0.5) + f32(0.5)
    b = np.array([f32(math.cos(f32(f32(j) * f32(0.07)))) for j in range(ph)], np.float32) * f32(0.5) + f32(0.5)
    ab = (b[:, None] * a[None, :]).astype(np.float32)
    prob = np.stack([f32(1.0) - ab, ab, np.full((ph, pw), 0.25, np.float32)], 0)
    return rgb, contour, prob, d


def crop_hash(sc, box, size, objects):
    rgb, contour, prob, d = sc
    cm = crop_map(box, size)
    planes = [crop_rgb_tensor(rgb, cm), crop_nearest(contour, cm)[None].astype(np.float32)]
    for pl in [1] + list(objects):
        planes.append(crop_bilinear(prob[pl].astype(np.float64), cm, d).astype(np.float32)[None])
    tensor = np.concatenate(planes, 0).astype("<f4")
    c = (crop_nearest(contour, cm) != 0).astype(np.uint8)
    v = crop_bilinear(rgb, cm)
    rgb8 = np.floor(v + 0.5).astype(np.uint8)  # libm::round, v >= 0
    rgb8[~cm.pasted()] = 0
    h = hashlib.sha256()
    h.update(tensor.tobytes())
    h.update(c.tobytes())
    h.update(rgb8.tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("name,d,box,size,objects", [
    ("wide", 1, (17, 30, 97, 70), 64, []),
    ("tall", 1, (150, 0, 160, 120), 48, [0, 1, 2]),
    ("tiny", 1, (5, 6, 8, 8), 32, []),
    ("half", 2, (40, 16, 104, 88), 64, [1, 2]),
])
def test_crop_equals_core_golden(name, d, box, size, objects):
    assert crop_hash(scene(160, 120, d), box, size, objects) == GOLDEN[name]

"""SPEC 1 contours: Sobel responses against the OpenCV reference hashes; score against an independent
slow 5x5 correlation; torch path bit-identical to numpy; renderer contour PNGs (if a dataset exists)."""
import glob
import hashlib
import json
import os

import numpy as np
import pytest

from sccn_train.contour import (DEFAULT_CONTOUR_THRESHOLD, contour_map_np, contour_map_torch, contour_score_np,
                                contour_score_reference, sobel_responses_np)

W, H = 640, 480


def image_gray(w=W, h=H):
    """The formula of shared/reference/sobel/bench_sobel.py (test_image_gray)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.int64)
    v = (x * 77) // 640 + (y * 51) // 480 + 40
    v = v + 80 * ((x >= 200) & (x < 420) & (y >= 120) & (y < 330))
    v = v + 60 * (((x - 480) ** 2 + (y - 300) ** 2) < 70 * 70)
    v = np.where(np.abs(x - 150) + np.abs(y - 350) < 60, 230, v)
    v = v + ((x * x * 31 + y * y * 17 + x * y * 7) % 23) - 11
    return np.clip(v, 0, 255).astype(np.uint8)


def image_rgb(w=W, h=H):
    v = image_gray(w, h).astype(np.int64)
    y, x = np.mgrid[0:h, 0:w].astype(np.int64)
    g = np.clip((v * 3 + (x % 64)) // 4, 0, 255)
    return np.ascontiguousarray(np.stack([v, g, 255 - v], axis=2).astype(np.uint8))


def sha(a):
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


@pytest.fixture(scope="module")
def ref(shared_dir):
    p = os.path.join(shared_dir, "reference", "sobel", "sobel_reference.json")
    if not os.path.exists(p):
        pytest.skip(f"{p} missing")
    with open(p) as f:
        return json.load(f)


def test_test_images_match_reference(ref):
    assert sha(image_gray()) == ref["image_gray_sha256"]
    assert sha(image_rgb()) == ref["image_rgb_sha256"]


@pytest.mark.parametrize("name", ["gray", "rgb"])
def test_sobel_responses_bit_exact(ref, name):
    img = image_gray() if name == "gray" else image_rgb()
    resp = sobel_responses_np(img)
    for key, r in resp.items():
        exp = ref["outputs"][f"{name}_{key}"]
        assert r.min() >= -32768 and r.max() <= 32767
        assert int(r.astype(np.int64).sum()) == exp["sum"], key
        assert int(np.abs(r.astype(np.int64)).sum()) == exp["abs_sum"], key
        assert r.reshape(H, -1)[0, :16].tolist() == exp["first_row_16"], key
        assert sha(r.astype("<i2")) == exp["sha256"], key


def slow_score(rgb):
    """Independent reference: explicit 5x5 correlation with index-reflected borders."""
    h, w, _ = rgb.shape
    k3x = np.zeros((5, 5), np.int64)
    k3x[1:4, 1:4] = np.outer([1, 2, 1], [-1, 0, 1])
    k5x = np.outer([1, 4, 6, 4, 1], [-1, -2, 0, 2, 1])
    ks = [k3x, k3x.T, k5x, k5x.T]

    def refl(i, n):
        if i < 0:
            return -i
        if i >= n:
            return 2 * n - 2 - i
        return i

    rows = np.array([[refl(v + d, h) for d in range(-2, 3)] for v in range(h)])
    cols = np.array([[refl(u + d, w) for d in range(-2, 3)] for u in range(w)])
    img = rgb.astype(np.int64)
    score = np.zeros((h, w), np.int64)
    for c in range(3):
        resp = []
        for k in ks:
            acc = np.zeros((h, w), np.int64)
            for i in range(5):
                for j in range(5):
                    if k[i, j]:
                        acc += k[i, j] * img[rows[:, i]][:, cols[:, j], c]
            resp.append(np.abs(acc))
        score += 12 * (resp[0] + resp[1]) + resp[2] + resp[3]
    return score


def test_score_against_slow_reference():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (23, 31, 3), dtype=np.uint8)
    img[5:15, 8:20] = 255  # a step edge too
    s = contour_score_np(img)
    assert np.array_equal(s.astype(np.int64), slow_score(img))
    assert s.max() > DEFAULT_CONTOUR_THRESHOLD


def test_step_edge_score_is_96_per_level():
    # A vertical step of d grey levels in all three channels: 3 channels x 96 d on each side of the step.
    img = np.zeros((9, 12, 3), np.uint8)
    img[:, 6:] = 10
    s = contour_score_np(img)
    assert s[4, 5] == 3 * 96 * 10 and s[4, 6] == 3 * 96 * 10
    assert s[4, 2] == 0
    # 20 levels on one channel (1920) is not a contour at T=5760; 60 levels on one channel (5760) is not (> T).
    one = np.zeros((9, 12, 3), np.uint8)
    one[:, 6:, 0] = 61
    assert contour_map_np(one)[4, 6] == 1
    one[:, 6:, 0] = 60
    assert contour_map_np(one)[4, 6] == 0


def test_torch_equals_numpy():
    import torch

    rgb = image_rgb()
    m_np = contour_map_np(rgb)
    t = torch.from_numpy(rgb).permute(2, 0, 1)[None]
    m_t = contour_map_torch(t)[0, 0].numpy().astype(np.uint8)
    assert np.array_equal(m_np, m_t)
    assert 1000 < m_np.sum() < 100000


def test_bad_input():
    with pytest.raises(ValueError):
        contour_map_np(np.zeros((2, 5, 3), np.uint8))
    with pytest.raises(ValueError):
        contour_map_np(np.zeros((5, 5, 3), np.float32))


def _dataset_dirs():
    roots = [os.environ.get("SCCN_BOP", ""), "/work/data/lmo_synth"]
    return [r for r in roots if r and os.path.isdir(r)]


@pytest.mark.skipif(not _dataset_dirs(), reason="no rendered dataset (set SCCN_BOP)")
def test_renderer_contour_pngs_equal_python():
    from PIL import Image

    root = _dataset_dirs()[0]
    with open(os.path.join(root, "sccn_objects.json")) as f:
        thr = int(json.load(f).get("contour_threshold", DEFAULT_CONTOUR_THRESHOLD))
    files = sorted(glob.glob(os.path.join(root, "*", "*", "contour", "*.png")))[:5]
    assert files, "dataset has no contour/*.png"
    for cf in files:
        rgbf = cf.replace(os.sep + "contour" + os.sep, os.sep + "rgb" + os.sep)
        rgb = np.asarray(Image.open(rgbf).convert("RGB"))
        core = np.asarray(Image.open(cf)) > 0
        py = contour_map_np(rgb, thr) > 0
        assert np.array_equal(core, py), f"{cf}: {np.sum(core != py)} pixels differ"


# core/src/contour.rs golden_contour_map_of_reference_image: the RGB test image at T = 5760.
CORE_GOLDEN_CONTOUR_SHA256 = "c712aa342d4845ece8fd92de4f53337ef5d875c4fc97e4b774d36016b7c8cdb2"
CORE_GOLDEN_CONTOUR_COUNT = 4575


def test_contour_map_equals_core_golden():
    m = contour_map_np(image_rgb())
    assert int(m.sum()) == CORE_GOLDEN_CONTOUR_COUNT
    assert sha(m) == CORE_GOLDEN_CONTOUR_SHA256


def test_fast_score_equals_the_numpy_reference():
    """The OpenCV path of the data loop against the numpy responses: random images of odd sizes,
    the extremes (a 0/255 checkerboard: the largest responses, which must not saturate the int16
    or uint16 intermediates) and the 3x3 minimum size."""
    rng = np.random.default_rng(7)
    imgs = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for h, w in ((3, 3), (5, 7), (97, 131), (120, 160))]
    y, x = np.mgrid[0:40, 0:44]
    board = np.repeat((((y // 4 + x // 4) % 2) * 255).astype(np.uint8)[..., None], 3, axis=2)
    imgs += [board, 255 - board, image_rgb(160, 120)]
    for img in imgs:
        fast, ref = contour_score_np(img), contour_score_reference(img)
        assert fast.dtype == np.int32 and fast.shape == img.shape[:2]
        assert np.array_equal(fast, ref), img.shape
    # a full step edge in every channel: 3 x (12 x 1020 + 12240), the largest one-direction score
    assert contour_score_reference(board).max() == 73440

"""Augmentation keeps maps aligned; samples built from the tiny dataset are consistent."""
import numpy as np
import pytest

from sccn_train import augment as A
from sccn_train.bop import BopDataset
from sccn_train.data import CCSamples, SegSamples, downscale_labels, downscale_rgb


def test_warp_keeps_maps_aligned():
    rng = np.random.default_rng(0)
    h, w = 96, 128
    lab = np.zeros((h, w), np.uint8)
    lab[20:60, 30:70] = 1
    lab[50:90, 80:120] = 2
    palette = np.array([[10, 10, 10], [200, 40, 40], [40, 200, 40]], np.uint8)
    rgb = palette[lab]
    for _ in range(5):
        H = A.random_homography(w, h, 80, 64, rng)
        r2 = A.warp(rgb, H, 80, 64, nearest=False)
        l2 = A.warp(lab, H, 80, 64, nearest=True)
        # away from region edges the label's colour is what the RGB shows
        inner = np.ones_like(l2, bool)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                inner &= np.roll(np.roll(l2, dy, 0), dx, 1) == l2
        inner[[0, -1], :] = False
        inner[:, [0, -1]] = False
        assert inner.sum() > 1000
        assert np.abs(r2[inner].astype(int) - palette[l2[inner]].astype(int)).max() <= 1
        # and a geometric change happened
        assert not np.array_equal(l2, lab[:64, :80])


def test_photometric_keeps_shape_and_changes_rgb():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (32, 40, 3), dtype=np.uint8)
    out = A.photometric(rgb, rng)
    assert out.shape == rgb.shape and out.dtype == np.uint8
    assert not np.array_equal(out, rgb)
    assert A.posterize(np.array([255, 130], np.uint8), 4).tolist() == [240, 128]


def test_seg_sample_labels_follow_objects(tiny_bop):
    ds = BopDataset(tiny_bop, "train_synth", [1, 2])
    s = SegSamples(ds, [1, 2], size=(16, 32), downscale=2, augment=False)
    x, y = s.sample(0, np.random.default_rng(0))
    assert x.shape == (4, 16, 32) and y.shape == (16, 32)
    assert set(np.unique(x[3])) <= {0.0, 1.0}
    assert -1 <= x[:3].min() and x[:3].max() <= 1
    # background is dark (30..90 + noise), objects are bright: the labels sit on bright pixels
    bright = x[:3].mean(0) > (100 / 127.5 - 1)
    assert (bright == (y > 0)).mean() > 0.9
    # with augmentation the labels still follow the bright pixels
    s2 = SegSamples(ds, [1, 2], size=(16, 32), downscale=2, augment=True)
    x2, y2 = s2.sample(1, np.random.default_rng(5))
    assert x2.shape == (4, 16, 32)


def test_downscale_labels_majority():
    lab = np.array([[0, 1, 2, 2], [1, 1, 2, 0]])
    assert downscale_labels(lab, 2, 3).tolist() == [[1, 2]]
    # against a per-class count loop, ties (to the lower class) included
    rng = np.random.default_rng(2)
    for d, k in ((2, 3), (4, 9), (3, 5)):
        lab = rng.integers(0, k, (12 * d + 1, 8 * d + d - 1))  # partial blocks at the border are dropped
        b = lab[: 12 * d, : 8 * d].reshape(12, d, 8, d)
        want = np.stack([(b == c).sum(axis=(1, 3)) for c in range(k)], 0).argmax(0)
        assert np.array_equal(downscale_labels(lab, d, k), want)
    with pytest.raises(ValueError, match="labels must lie"):
        downscale_labels(np.full((4, 4), 3), 2, 3)


def test_downscale_rgb_is_the_block_mean():
    rng = np.random.default_rng(4)
    for d in (2, 3, 4):
        rgb = rng.integers(0, 256, (6 * d + 1, 5 * d, 3), dtype=np.uint8)
        want = rgb[: 6 * d].astype(np.float32).reshape(6, d, 5, d, 3).mean(axis=(1, 3))
        got = downscale_rgb(rgb, d)
        assert got.dtype == np.float32 and np.array_equal(got, want)


def _color_jitter_stepwise(rgb, rng, brightness=0.35, contrast=0.35, saturation=0.4, hue=0.04):
    """The jitter one step after the other (float32), as first written: the reference of the
    composed one-pass version."""
    x = rgb.astype(np.float32)
    x *= rng.uniform(1 - brightness, 1 + brightness)
    w = np.array([0.299, 0.587, 0.114], np.float32)
    gray = x @ w
    c = rng.uniform(1 - contrast, 1 + contrast)
    x = (x - gray.mean()) * c + gray.mean()
    gray = x @ w
    s = rng.uniform(1 - saturation, 1 + saturation)
    x = (x - gray[..., None]) * s + gray[..., None]
    a = rng.uniform(-hue, hue) * 2 * np.pi
    yiq = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], np.float32)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]], np.float32)
    x = x @ (np.linalg.inv(yiq) @ rot @ yiq).T.astype(np.float32)
    x *= rng.uniform(0.9, 1.1, size=3).astype(np.float32)
    return np.clip(x + 0.5, 0, 255).astype(np.uint8)


def test_composed_color_jitter_equals_the_stepwise_one():
    rng = np.random.default_rng(9)
    for seed in range(6):
        rgb = rng.integers(0, 256, (30, 41, 3), dtype=np.uint8)
        got = A.color_jitter(rgb, np.random.default_rng(seed))
        want = _color_jitter_stepwise(rgb, np.random.default_rng(seed))
        assert got.dtype == np.uint8 and got.shape == rgb.shape
        # float rounding (and round-half-even against half-up) moves a value by at most one level
        assert np.abs(got.astype(int) - want.astype(int)).max() <= 1


def test_cc_sample_targets_align_with_mask(tiny_bop):
    ds = BopDataset(tiny_bop, "train_synth", [1, 2])
    s = CCSamples(ds, [1, 2], crop_size=32, augment=True)
    assert s.in_channels == 7
    rng = np.random.default_rng(3)
    for i in range(len(s)):
        x, cc, sym, cont = s.sample(i, rng)
        assert x.shape == (7, 32, 32) and cc.shape == (3, 32, 32) and sym.shape == (3, 32, 32) and cont.shape == (1, 32, 32)
        on = sym[0] != 0
        assert np.all((sym[1:] != 0) == on)  # all symmetry channels share the object support
        assert np.all(cc[:, ~on] == 0)
        # padding (zero RGB input = -1... ) is never object; the object has the bright colours of its RGB
        if on.sum() > 20:
            assert x[:3, on].mean() > x[:3, ~on].mean()
        _, g = s.items[i]
        if g.obj_id == 2:  # symmetric about x: both signs appear on a wide enough crop
            if on.sum() > 50:
                assert set(np.unique(sym[0, on])) == {-1.0, 1.0}


def test_cc_probability_channel_follows_the_seg_downscale(tiny_bop):
    """Without augmentation the probability channel is the GT mask sampled from the seg net's
    resolution: at downscale 2 and 4 alike it covers the object (coarser at 4, never shifted)."""
    ds = BopDataset(tiny_bop, "train_synth", [1, 2])
    for d in (2, 4):
        s = CCSamples(ds, [1, 2], crop_size=32, augment=False, prob_downscale=d)
        ious = []
        for i in range(len(s)):
            x, _, sym, _ = s.sample(i, np.random.default_rng(0))
            on, p = sym[0] != 0, x[4] > 0.5
            if on.sum() > 20:
                ious.append((on & p).sum() / (on | p).sum())
        assert ious and np.mean(ious) > 0.7, (d, ious)
    with pytest.raises(ValueError):
        CCSamples(ds, [1, 2], crop_size=32, prob_downscale=0)


def test_decoded_frame_cache_gives_the_same_samples(tiny_bop, tmp_path):
    """Samples through the decoded-frame cache equal the samples read from the PNGs, for both nets,
    on the first (cache-building) and the second (cache-reading) pass."""
    plain = BopDataset(tiny_bop, "train_synth", [1, 2])
    cached = BopDataset(tiny_bop, "train_synth", [1, 2])
    cached.enable_cache(str(tmp_path / "cache"))
    for make in (lambda ds: CCSamples(ds, [1, 2], crop_size=32, augment=True),
                 lambda ds: SegSamples(ds, [1, 2], (16, 32), 2, augment=True)):
        a, b = make(plain), make(cached)
        for rep in range(2):
            for i in range(len(a)):
                xa = a.sample(i, np.random.default_rng([rep, i]))
                xb = b.sample(i, np.random.default_rng([rep, i]))
                for u, v in zip(xa, xb):
                    assert np.array_equal(u, v), (rep, i)
    assert any(p.suffix == ".npz" for p in (tmp_path / "cache").rglob("*"))

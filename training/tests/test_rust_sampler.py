"""The Rust sampler (training/sampler, module sccn_sampler): unaugmented samples bit-identical to
data.py's (inputs: RGB, contour and probability planes of the core's crop; targets: codes and
signs of code_targets), shapes and dtypes, determinism per seed, and a training through
`--sampler rust`."""
import numpy as np
import pytest

from sccn_train.bop import BopDataset
from sccn_train.data import CCSamples, SegSamples

sccn_sampler = pytest.importorskip("sccn_sampler", reason="Rust sampler not built into this venv (training/setup_venv.sh)")


def _same(a, b, what):
    assert a.dtype == b.dtype, f"{what}: dtype {a.dtype} vs {b.dtype}"
    assert a.shape == b.shape, f"{what}: shape {a.shape} vs {b.shape}"
    assert np.array_equal(a, b), f"{what}: {int((a != b).sum())} values differ, max {np.abs(a - b).max()}"


@pytest.mark.parametrize("objs,crop,d,mode", [([1, 2], 32, 2, None), ([2], 24, 1, None), ([1], 40, 4, "standard")])
def test_unaugmented_colorcode_crops_equal_data_py(tiny_bop, objs, crop, d, mode):
    ds = BopDataset(tiny_bop, "train_synth", objs)
    py = CCSamples(ds, objs, crop, augment=False, mode=mode, prob_downscale=d)
    rs = sccn_sampler.Sampler(tiny_bop, objs, "cc", crop=crop, downscale=d, cc_mode=mode, augment=False)
    assert len(rs) == len(py) and rs.in_channels == py.in_channels
    on_object = 0
    for i in range(len(py)):
        x, cc, sym, cont = py.sample(i, np.random.default_rng(i))
        rx, rcc, rsym, rcont = (a[0] for a in rs.sample(i, seed=i))
        _same(rx, x, f"input of crop {i}")  # RGB, contour, probability planes
        _same(rcc, cc, f"codes of crop {i}")
        _same(rsym, sym, f"signs of crop {i}")
        _same(rcont, cont, f"contour of crop {i}")
        on_object += int((sym != 0).any(0).sum())
    assert on_object > 100 * len(py)


@pytest.mark.parametrize("size,d", [((32, 48), 2), ((24, 40), 2), ((16, 24), 4)])
def test_unaugmented_segmentation_frames_equal_data_py(tiny_bop, size, d):
    ds = BopDataset(tiny_bop, "train_synth", [1, 2])
    py = SegSamples(ds, [1, 2], size, d, augment=False)
    rs = sccn_sampler.Sampler(tiny_bop, [1, 2], "seg", seg_size=size, downscale=d, augment=False)
    assert len(rs) == len(py)
    for i in range(len(py)):
        x, y = py.sample(i, np.random.default_rng(0))
        rx, ry = (a[0] for a in rs.sample(i))
        _same(rx, x, f"input of frame {i}")
        _same(ry, y, f"labels of frame {i}")
    assert set(np.unique(ry)) <= {0, 1, 2} and (ry > 0).any()


def _epoch(root, net, seed, threads, n=3, **kw):
    s = sccn_sampler.Sampler(root, [1, 2], net, seed=seed, batch=4, threads=threads, **kw)
    return [tuple(a.copy() for a in b) for b in s.epoch(1, n)]


def test_augmented_batches_shapes_dtypes_and_determinism(tiny_bop):
    a = _epoch(tiny_bop, "cc", 5, 1, crop=32, downscale=2)
    b = _epoch(tiny_bop, "cc", 5, 2, crop=32, downscale=2)
    c = _epoch(tiny_bop, "cc", 6, 1, crop=32, downscale=2)
    assert len(a) == 3
    for x, cc, sym, cont in a:
        assert x.shape == (4, 7, 32, 32) and x.dtype == np.float32
        assert cc.shape == sym.shape == (4, 3, 32, 32) and cc.dtype == sym.dtype == np.float32
        assert cont.shape == (4, 1, 32, 32) and np.array_equal(cont[:, 0], x[:, 3])
        assert x[:, :3].min() >= -1 and x[:, :3].max() <= 1 and set(np.unique(x[:, 3])) <= {0.0, 1.0}
        assert x[:, 4:].min() >= 0 and x[:, 4:].max() <= 1
        assert cc.min() >= 0 and cc.max() <= 1 and set(np.unique(sym)) <= {-1.0, 0.0, 1.0}
    for u, v in zip(a, b):
        for p, q in zip(u, v):
            assert np.array_equal(p, q), "the thread count changed a batch"
    assert not all(np.array_equal(u[0], v[0]) for u, v in zip(a, c)), "another seed gave the same batches"
    assert not np.array_equal(a[0][0], a[1][0])
    s1 = _epoch(tiny_bop, "seg", 5, 1, seg_size=(16, 24), downscale=2)
    s2 = _epoch(tiny_bop, "seg", 5, 2, seg_size=(16, 24), downscale=2)
    for (x, y), (x2, y2) in zip(s1, s2):
        assert x.shape == (4, 4, 16, 24) and x.dtype == np.float32
        assert y.shape == (4, 16, 24) and y.dtype == np.int64 and set(np.unique(y)) <= {0, 1, 2}
        assert np.array_equal(x, x2) and np.array_equal(y, y2)


def test_next_into_gives_the_iterated_batches(tiny_bop):
    import torch

    from sccn_train.rust_sampler import RustSamples

    ds = BopDataset(tiny_bop, "train_synth", [1, 2])
    rs = RustSamples(ds, [1, 2], "cc", crop=32, downscale=2, threads=1, frames_in_memory=0)
    got = [tuple(t.clone() for t in b) for b in rs.epoch_batches(2, 3, 4, seed=9)]
    ref = sccn_sampler.Sampler(tiny_bop, [1, 2], "cc", crop=32, downscale=2, seed=9, batch=4)
    want = list(ref.epoch(2, 3))
    assert len(got) == 3
    for g, w in zip(got, want):
        for t, a in zip(g, w):
            assert isinstance(t, torch.Tensor) and np.array_equal(t.numpy(), a)
    x0 = rs.sample(0, np.random.default_rng(0))[0]
    assert x0.shape == (7, 32, 32)


def test_training_with_the_rust_sampler(tiny_bop, tmp_path):
    from sccn_train.cli import main
    from sccn_train.train import load_checkpoint

    runs = str(tmp_path / "runs")
    for net in ("cc", "seg"):
        rc = main(["--bop", tiny_bop, "--objects", "1,2", "--out", str(tmp_path / "pkg"), "--runs", runs,
                   "--epochs", "2", "--batch", "4", "--crop", "32", "--downscale", "2", "--seg-size", "16x24",
                   "--seg-depth", "3", "--cc-depth", "3", "--cc-base", "8", "--seg-base", "8",
                   "--cc-epoch-samples", "16", "--seg-epoch-samples", "16", "--sampler", "rust", "--only", net])
        assert rc == 0
        ck = load_checkpoint(runs, net)
        assert ck["epoch"] == 2 and all(r["samples"] == 16 for r in ck["history"])
        assert all(np.isfinite(r["loss"]) for r in ck["history"])


def test_background_saturation_greys_the_background_only(tiny_bop):
    """(1, 1) draws nothing (the default's batches keep their bits); (0, 0) makes the background grey
    before the photometric group, whose per-channel gains then tint it only slightly."""
    def sat(x):
        return x[:, :3].max(axis=1) - x[:, :3].min(axis=1)

    default = sccn_sampler.Sampler(tiny_bop, [1, 2], "seg", seg_size=(16, 24), downscale=2, seed=4, batch=4)
    ones = sccn_sampler.Sampler(tiny_bop, [1, 2], "seg", seg_size=(16, 24), downscale=2, seed=4, batch=4,
                                background_saturation=(1.0, 1.0))
    grey = sccn_sampler.Sampler(tiny_bop, [1, 2], "seg", seg_size=(16, 24), downscale=2, seed=4, batch=4,
                                background_saturation=(0.0, 0.0))
    for (x, y), (x1, y1), (xg, yg) in zip(default.epoch(1, 2), ones.epoch(1, 2), grey.epoch(1, 2)):
        assert np.array_equal(x, x1) and np.array_equal(y, y1)
        bg, bgg = y == 0, yg == 0
        assert sat(xg)[bgg].mean() < 0.5 * sat(x)[bg].mean()
    with pytest.raises(ValueError, match="background_saturation"):
        sccn_sampler.Sampler(tiny_bop, [1, 2], "cc", crop=32, downscale=2, background_saturation=(0.8, 0.2))


def test_background_noise_adds_contours_to_the_background_only(tiny_bop):
    """Grey noise of sd 12 outside the objects: more contour pixels on the background, (0, 0) the
    default's bits, and a bad range is refused."""
    kw = dict(seg_size=(16, 24), downscale=2, seed=4, batch=4)
    default = sccn_sampler.Sampler(tiny_bop, [1, 2], "seg", **kw)
    zero = sccn_sampler.Sampler(tiny_bop, [1, 2], "seg", background_noise=(0.0, 0.0), **kw)
    noisy = sccn_sampler.Sampler(tiny_bop, [1, 2], "seg", background_noise=(12.0, 12.0), **kw)
    dens, dens_noisy = [], []
    for (x, y), (x0, y0), (xn, yn) in zip(default.epoch(1, 2), zero.epoch(1, 2), noisy.epoch(1, 2)):
        assert np.array_equal(x, x0) and np.array_equal(y, y0)
        dens.append(x[:, 3][y == 0].mean())
        dens_noisy.append(xn[:, 3][yn == 0].mean())
    assert np.mean(dens_noisy) > np.mean(dens) + 0.05, (dens, dens_noisy)
    with pytest.raises(ValueError, match="background_noise"):
        sccn_sampler.Sampler(tiny_bop, [1, 2], "seg", background_noise=(-1.0, 2.0), **kw)


def test_background_saturation_flag(tiny_bop, tmp_path):
    from sccn_train.cli import main
    from sccn_train.train import load_checkpoint

    runs = str(tmp_path / "runs")
    args = ["--bop", tiny_bop, "--objects", "1,2", "--out", str(tmp_path / "pkg"), "--runs", runs, "--epochs", "1",
            "--batch", "4", "--crop", "32", "--downscale", "2", "--cc-depth", "3", "--cc-base", "8",
            "--cc-epoch-samples", "8", "--only", "cc"]
    with pytest.raises(ValueError, match="needs --sampler rust"):
        main(args + ["--background-saturation", "0.2,1"])
    with pytest.raises(ValueError, match="LO,HI"):
        main(args + ["--sampler", "rust", "--background-saturation", "grey"])
    with pytest.raises(ValueError, match="needs --sampler rust"):
        main(args + ["--background-noise", "0,8"])
    assert main(args + ["--sampler", "rust", "--background-saturation", "0.2,1", "--background-noise", "0,8"]) == 0
    extra = load_checkpoint(runs, "cc")["extra"]
    assert extra["background_saturation"] == [0.2, 1.0] and extra["background_noise"] == [0.0, 8.0]

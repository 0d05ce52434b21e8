"""2-step smoke training on the tiny generated dataset lowers the loss; resume; the one-command package."""
import json
import math
import os

import onnx

from sccn_train.bop import BopDataset
from sccn_train.data import CCSamples, SegSamples
from sccn_train.nets import cc_net, seg_net
from sccn_train.train import adapt_lr, load_checkpoint, lr_from_history, train_net


def test_adaptive_lr_rule():
    assert adapt_lr(1.0, 0.99, 1.0) == 0.98  # > 98% of the last epoch's loss
    assert adapt_lr(1.0, 0.97, 1.0) == 1.0
    assert adapt_lr(1.0, 5.0, None) == 1.0


def _log(losses, samples=100):
    return [{"loss": v, "samples": samples} for v in losses]


def test_per_epoch_replay_is_the_rule_applied_epoch_by_epoch():
    losses = [1.0, 0.99, 0.9, 0.95, 0.5, 0.495]
    lr, prev = 1.0, None
    for v in losses:
        lr, prev = adapt_lr(lr, v, prev), v
    assert lr_from_history(1.0, _log(losses), None) == lr
    assert math.isclose(lr, 0.98 ** 3, rel_tol=1e-12)


def test_windowed_rule_pools_epochs_into_data_passes():
    # windows of 300 samples = 3 epochs: means 1.0, 0.99 (decay), 0.5 (no decay), then an
    # incomplete window that does not count yet
    losses = [1.1, 1.0, 0.9, 0.98, 0.99, 1.0, 0.5, 0.5, 0.5, 9.0, 9.0]
    assert lr_from_history(1.0, _log(losses), 300) == 0.98
    # the same losses per epoch decay at 7 of the 10 comparisons
    assert math.isclose(lr_from_history(1.0, _log(losses), None), 0.98 ** 7, rel_tol=1e-12)
    # an epoch that alone fills a window is one window; the empty log keeps the base rate
    assert lr_from_history(0.5, _log([1.0, 1.0], samples=400), 300) == 0.49
    assert lr_from_history(0.5, [], 300) == 0.5


def test_cc_two_steps_lower_the_loss_and_resume(tiny_bop, tmp_path):
    ds = BopDataset(tiny_bop, "train_synth", [1, 2])
    s = CCSamples(ds, [1, 2], crop_size=32, augment=False)
    cfg = cc_net(2, base=8, depth=3).config
    run = str(tmp_path / "run")
    # fixed 8 samples, batch 8: one step per epoch, same batch each epoch
    h = train_net("cc", s, cfg, run, epochs=1, batch=8, lr=3e-3, epoch_samples=None, seed=0, resume=True, log=lambda m: None)
    h = train_net("cc", s, cfg, run, epochs=3, batch=16, lr=3e-3, seed=0, resume=True, log=lambda m: None)
    assert [r["epoch"] for r in h] == [1, 2, 3]
    assert h[-1]["loss"] < h[0]["loss"]
    ck = load_checkpoint(run, "cc")
    assert ck["epoch"] == 3 and ck["config"] == cfg
    # killed after epoch 3's checkpoint, before its log line: the resumed log still holds every epoch once
    log_path = os.path.join(run, "cc_log.jsonl")
    lines = open(log_path).read().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [1, 2, 3]
    open(log_path, "w").write("\n".join(lines[:2]) + "\n")
    train_net("cc", s, cfg, run, epochs=4, batch=16, lr=3e-3, seed=0, resume=True, log=lambda m: None)
    assert [json.loads(x)["epoch"] for x in open(log_path).read().splitlines()] == [1, 2, 3, 4]


def test_seg_two_steps_lower_the_loss(tiny_bop, tmp_path):
    ds = BopDataset(tiny_bop, "train_synth", [1, 2])
    s = SegSamples(ds, [1, 2], size=(16, 32), augment=False)
    cfg = seg_net(2, base=8, depth=3).config
    h = train_net("seg", s, cfg, str(tmp_path / "r"), epochs=2, batch=8, lr=1e-2, seed=0, log=lambda m: None)
    assert len(h) == 2 and h[1]["loss"] < h[0]["loss"]


def test_one_command_package(tiny_bop, tmp_path):
    from sccn_train.cli import main

    out = str(tmp_path / "pkg")
    rc = main(["--bop", tiny_bop, "--objects", "1,2", "--out", out, "--runs", str(tmp_path / "runs"), "--epochs", "1",
               "--seg-size", "16x32", "--crop", "32", "--seg-base", "4", "--seg-depth", "3", "--cc-base", "4",
               "--cc-depth", "3", "--batch", "4", "--calib", "2", "--sequential"])
    assert rc == 0
    m = json.load(open(os.path.join(out, "manifest.json")))
    assert m["format"] == "sccn-package/1" and m["name"] == "pkg"
    # the default downscale 4: the 96x64 tiny frames give a 24x16 seg input
    assert m["segmentation"]["downscale"] == 4
    assert m["segmentation"]["input"] == [1, 4, 16, 24] and m["segmentation"]["output"] == [1, 3, 16, 24]
    assert m["colorcode"]["input"] == [1, 7, 32, 32] and m["colorcode"]["output"] == [1, 6, 32, 32]
    assert [o["obj_id"] for o in m["objects"]] == [1, 2] and [o["class_index"] for o in m["objects"]] == [1, 2]
    assert m["objects"][1]["colorcode"]["sym_axes"] == ["x"] and m["contour_threshold"] == 5760
    assert m["max_instances_per_object"] == 1  # the tiny data has each object at most once per frame
    for key in ("segmentation", "colorcode"):
        for f in ("onnx", "onnx_int8"):
            g = onnx.load(os.path.join(out, m[key][f]))
            dims = [d.dim_value for d in g.graph.input[0].type.tensor_type.shape.dim]
            assert dims == m[key]["input"]
    card = open(os.path.join(out, "MODEL_CARD.md")).read()
    assert "Not measured yet" in card and "python -m sccn_train" in card


def test_seg_geometry_is_checked_before_training(tmp_path):
    """480 / 4 = 120 px is not a multiple of 2**4: a clear error, not a crash mid-epoch."""
    import argparse

    import pytest

    from sccn_train.cli import check_seg_geometry

    class Ds:  # a one-frame stand-in: only the image size matters
        class F:
            rgb_path = str(tmp_path / "f.png")

        frames = [F()]

    import numpy as np

    from sccn_train.bop import write_png

    write_png(Ds.F.rgb_path, np.zeros((480, 640, 3), np.uint8))
    ok = argparse.Namespace(seg_depth=4, downscale=2)
    check_seg_geometry(ok, Ds, 128, 160)
    with pytest.raises(ValueError, match="multiple of 2"):
        check_seg_geometry(argparse.Namespace(seg_depth=4, downscale=4), Ds, 128, 160)
    with pytest.raises(ValueError, match="--seg-size"):
        check_seg_geometry(ok, Ds, 120, 160)


def test_max_instances_comes_from_the_data():
    from types import SimpleNamespace as NS

    from sccn_train.package import max_instances_in

    g = lambda o: NS(obj_id=o)  # noqa: E731
    ds = NS(frames=[NS(gts=[g(1), g(2)]), NS(gts=[g(1), g(1), g(5), g(1)])])
    assert max_instances_in(ds, [1, 2]) == 3
    assert max_instances_in(ds, [2, 5]) == 1
    assert max_instances_in(NS(frames=[]), [1]) == 1


def test_overfit_check_fits_a_few_crops(tiny_bop):
    """The sanity check's fresh net gets well under the per-crop-mean error on its own crops."""
    import torch

    from sccn_train.overfit_check import run

    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny net: threads only add overhead (and contention on a busy machine)
    try:
        r = run(tiny_bop, [1, 2], crops=4, steps=40, crop=32, base=8, lr=3e-3, batch=4, every=13, max_frames=None,
                log=lambda *_: None)
    finally:
        torch.set_num_threads(threads)
    first, last = r["history"][0][2], r["final_l1"]
    assert last < first * 0.6, r["history"]
    assert last < r["mean_predictor_l1"], (last, r["mean_predictor_l1"])


def test_torchrun_ddp_two_processes(tiny_bop, tmp_path):
    """The multi-GPU path, run on the CPU: torchrun with 2 processes (DDP over gloo,
    DistributedSampler) trains one epoch of each net; rank 0 writes the checkpoint, whose epoch
    counts the samples of both ranks."""
    import subprocess
    import sys

    runs = tmp_path / "runs"
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    for net in ("seg", "cc"):
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
               "-m", "sccn_train", "--bop", tiny_bop, "--objects", "1,2", "--out", str(tmp_path / "pkg"),
               "--runs", str(runs), "--epochs", "1", "--only", net, "--seg-size", "16x16", "--crop", "32",
               "--seg-base", "4", "--seg-depth", "2", "--cc-base", "4", "--cc-depth", "3", "--batch", "2",
               "--seg-epoch-samples", "8", "--cc-epoch-samples", "8"]
        r = subprocess.run(cmd, cwd=os.path.join(os.path.dirname(__file__), ".."), env=env, capture_output=True,
                           text=True, timeout=300)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
        ck = load_checkpoint(str(runs), net)
        assert ck is not None and ck["epoch"] == 1
        rec = ck["history"][-1]
        # 8 samples per epoch split over 2 ranks (4 each), summed by the all-reduce
        assert rec["samples"] == 8 and rec["loss"] == rec["loss"] and rec["loss"] > 0
        assert not any(k.startswith("module.") for k in ck["model"])  # the bare net, not the DDP wrapper


def test_data_workers_do_not_change_the_training(tiny_bop, tmp_path):
    """--workers: samples built in worker processes are the samples the training process would
    build (each (epoch, index) has its own seeded generator), so the losses are the same."""
    ds = BopDataset(tiny_bop, "train_synth", [1, 2])
    s = CCSamples(ds, [1, 2], crop_size=32, augment=True)
    cfg = cc_net(2, base=8, depth=3).config
    runs = []
    for workers in (0, 2):
        h = train_net("cc", s, cfg, str(tmp_path / f"w{workers}"), epochs=2, batch=4, lr=3e-3, epoch_samples=8,
                      seed=3, num_workers=workers, log=lambda m: None)
        runs.append([r["loss"] for r in h])
    assert runs[0] == runs[1]


def test_bn_recalibration_is_the_mean_over_every_batch(tiny_bop):
    import numpy as np
    import torch

    from sccn_train.train import recalibrate_bn

    torch.manual_seed(0)
    m = cc_net(2, base=8, depth=3)
    bn = next(x for x in m.modules() if isinstance(x, torch.nn.modules.batchnorm._BatchNorm))
    seen = []
    hook = bn.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].detach().mean(dim=(0, 2, 3))))
    m.eval()
    gen = torch.Generator().manual_seed(1)
    batches = [torch.rand((4, 7, 32, 32), generator=gen) * (1 + i) for i in range(5)]
    weights = [p.detach().clone() for p in m.parameters()]
    assert recalibrate_bn(m, iter(batches)) == 5
    hook.remove()
    # the running mean is the plain mean over the five batches (not an exponential average of the last)
    want = torch.stack(seen).mean(dim=0)
    assert np.allclose(bn.running_mean.numpy(), want.numpy(), rtol=1e-5, atol=1e-6)
    assert bn.momentum == 0.1 and not m.training
    assert all(torch.equal(a, b) for a, b in zip(weights, m.parameters()))


def test_export_with_bn_batches_folds_recomputed_statistics(tiny_bop, tmp_path):
    from sccn_train.cli import main

    base = ["--bop", tiny_bop, "--objects", "1,2", "--runs", str(tmp_path / "runs"), "--epochs", "1",
            "--seg-size", "16x32", "--crop", "32", "--seg-base", "4", "--seg-depth", "3", "--cc-base", "4",
            "--cc-depth", "3", "--batch", "4", "--calib", "2", "--sequential", "--no-int8"]
    assert main(base + ["--out", str(tmp_path / "a")]) == 0
    assert main(base + ["--out", str(tmp_path / "b"), "--export-only", "--bn-batches", "3"]) == 0
    card = open(os.path.join(tmp_path / "b", "MODEL_CARD.md")).read()
    assert card.count("BatchNorm statistics recomputed at export over 3 batches of 4 training samples") == 2
    assert "BatchNorm statistics recomputed" not in open(os.path.join(tmp_path / "a", "MODEL_CARD.md")).read()
    # the same weights, other folded statistics: other bytes
    for net in ("seg", "cc"):
        a = open(os.path.join(tmp_path / "a", f"{net}.onnx"), "rb").read()
        b = open(os.path.join(tmp_path / "b", f"{net}.onnx"), "rb").read()
        assert a != b, net

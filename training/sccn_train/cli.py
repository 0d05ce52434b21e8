"""`python -m sccn_train`: train both nets from a BOP dataset and write a complete model package.

  python -m sccn_train --bop DATA --objects 1,5,6,8,9,10,11,12 --out models/lmo [--epochs N] [--resume]

Runs the two trainings side by side (two processes, one thread each, on CPU; one process per net
under torchrun on GPUs is also fine: `torchrun --nproc_per_node G -m sccn_train ... --only seg`),
checkpoints every epoch under --runs, then exports seg.onnx, cc.onnx, their int8 QDQ twins,
manifest.json and MODEL_CARD.md into --out. `--export-only` re-exports from the latest checkpoints.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import time

import numpy as np

from .schedule import OPTIMIZERS, SCHEDULES, OptimSettings

ARCHS = ("unet", "lite0")  # nets.SccnUNet, lite_nets.LiteUNet


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m sccn_train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bop", required=True, help="BOP dataset root (INTERFACES.md layout)")
    p.add_argument("--split", default="train_synth", help="training split (default train_synth)")
    p.add_argument("--calib-split", default=None, help="split for int8 calibration / export checks (default: test_synth if present)")
    p.add_argument("--objects", required=True, help="comma-separated BOP object ids, in class order")
    p.add_argument("--out", required=True, help="package directory to write (e.g. models/lmo)")
    p.add_argument("--name", default=None, help="package name (default: basename of --out)")
    p.add_argument("--runs", default=None, help="checkpoint directory (default: runs/<name>)")
    p.add_argument("--epochs", type=int, default=30, help="epochs for both nets (default 30)")
    p.add_argument("--seg-epochs", type=int, default=None)
    p.add_argument("--cc-epochs", type=int, default=None)
    p.add_argument("--seg-epoch-samples", type=int, default=None, help="samples per seg epoch (default: all frames)")
    p.add_argument("--cc-epoch-samples", type=int, default=None, help="samples per cc epoch (default: all instances)")
    p.add_argument("--max-frames", type=int, default=None, help="use only the first N frames of the split")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--lr-window", type=int, default=None,
                   help="samples per window of the paper's adaptive rate (lr x 0.98 when a window's mean loss is "
                        "over 98%% of the previous window's); default: one pass over the data (the split's frames "
                        "for seg, its object instances for cc), the paper's epoch; 0: every --*-epoch-samples epoch")
    p.add_argument("--seg-lr", type=float, default=0.005, help="seg Adam lr (paper: 0.05; default 0.005)")
    p.add_argument("--cc-lr", type=float, default=0.001, help="cc Adam lr (paper: 0.001)")
    p.add_argument("--seg-size", default="96x128", help="seg training window HxW at net resolution (default 96x128)")
    p.add_argument("--downscale", type=int, default=4,
                   help="seg net resolution = image / downscale (default 4: 160x120 for 640x480; see the model card)")
    p.add_argument("--crop", type=int, default=64, help="colour-code crop size S (default 64; the paper: 128)")
    p.add_argument("--seg-base", type=int, default=16)
    p.add_argument("--seg-depth", type=int, default=3, help="seg UNet levels (default 3)")
    p.add_argument("--cc-base", type=int, default=None, help="default 32 (one object) / 48 (several)")
    p.add_argument("--cc-depth", type=int, default=4)
    p.add_argument("--upsample", default="nearest", help="bilinear_ac|bilinear|nearest|nearest_dw|convt (default nearest)")
    p.add_argument("--seg-arch", choices=ARCHS, default="unet",
                   help="segmentation net: unet (the paper's, from scratch; default) or lite0 (ImageNet-pretrained "
                        "EfficientNet-Lite0 encoder, light decoder: lite_nets.py)")
    p.add_argument("--cc-arch", choices=ARCHS, default="unet", help="colour-code net: unet (default) or lite0")
    p.add_argument("--seg-encoder-stages", type=int, default=5,
                   help="lite0 seg encoder: stages 1..N (5: stride 16, default; 6: stride 32)")
    p.add_argument("--cc-encoder-stages", type=int, default=5, help="lite0 cc encoder: stages 1..N (default 5: stride 16)")
    p.add_argument("--freeze-stages", type=int, default=0,
                   help="lite0 nets: freeze encoder stages 0..N-1 (stage 0 = the stem; default 0: nothing frozen)")
    p.add_argument("--no-pretrained", action="store_true", help="lite0 nets: random encoder weights (ablation)")
    p.add_argument("--optimizer", choices=OPTIMIZERS, default="adam", help="adam (default, the paper's) or adamw")
    p.add_argument("--weight-decay", type=float, default=None, help="default 0 for adam, 1e-4 for adamw")
    p.add_argument("--schedule", choices=SCHEDULES, default="paper",
                   help="paper: the adaptive rate per data pass (default); cosine: cosine decay over the planned "
                        "epochs x epoch samples")
    p.add_argument("--warmup-steps", type=int, default=0, help="linear warm-up over the first N batches (default 0)")
    p.add_argument("--encoder-lr-scale", type=float, default=1.0,
                   help="lite0 nets: the pretrained encoder trains at this x the net's rate (default 1)")
    # losses.CODE_REGIONS, spelled out: importing losses would load torch for every parse
    p.add_argument("--cc-code-loss", choices=("crop", "object"), default="crop",
                   help="the code L1 over the crop's pixels (default, the paper's) or the object's only")
    p.add_argument("--cc-mode", default=None, help="override every object's colour-code mode (ablation): standard|anisotropic|symmetric_anisotropic")
    p.add_argument("--only", choices=["seg", "cc"], default=None, help="train one net only (no export)")
    p.add_argument("--export-only", action="store_true", help="export the package from the latest checkpoints")
    p.add_argument("--max-instances-per-object", type=int, default=None,
                   help="most instances per object and frame the runner estimates (0 = all); default: the most "
                        "instances of one object in any training frame (1 for LM-O-like data)")
    p.add_argument("--cache", default=None,
                   help="decoded-frame cache dir (bop.py): each frame's PNGs decoded once, ~2x faster samples; "
                        "shared by the parallel trainings; about 2 MB per frame")
    p.add_argument("--sampler", choices=["python", "rust"], default="python",
                   help="who builds the training samples: data.py (default) or the Rust sampler (training/sampler, "
                        "built into the venv by setup_venv.sh; worker threads SCCN_SAMPLER_THREADS, default 1, "
                        "frames in memory SCCN_SAMPLER_FRAMES, default 1000; sccn_train/rust_sampler.py)")
    p.add_argument("--background-saturation", default="1,1", metavar="LO,HI",
                   help="Rust sampler only: scale the saturation of the pixels outside every object by a factor "
                        "drawn in [LO, HI] per augmented sample (default 1,1: unchanged). Rendered backgrounds are "
                        "2-3x as saturated as real LM-O desks, whose objects match the renders (training/README)")
    p.add_argument("--background-noise", default="0,0", metavar="LO,HI",
                   help="Rust sampler only: add grey noise of a standard deviation drawn in [LO, HI] grey levels per "
                        "augmented sample to the pixels outside every object (default 0,0: none). Real LM-O desks have "
                        "as many contour pixels as their objects, rendered backgrounds about half (training/README)")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoints in --runs")
    p.add_argument("--init-from", default=None, help="package dir whose fp32 seg.onnx / cc.onnx start the nets "
                   "(when there is no checkpoint to resume): go on from a shipped package, or fine-tune it")
    p.add_argument("--threads", type=int, default=1, help="torch threads per process on CPU (default 1)")
    p.add_argument("--workers", type=int, default=0,
                   help="data-loading worker processes per net (default 0: samples are built in the training "
                        "process, right for a 2-core CPU; on a GPU machine give the spare cores)")
    p.add_argument("--max-minutes", type=float, default=None, help="per-net time budget: stop after the epoch that would overrun it")
    p.add_argument("--sequential", action="store_true", help="train seg then cc in this process (default: two processes)")
    p.add_argument("--no-int8", action="store_true")
    p.add_argument("--calib", type=int, default=32, help="calibration samples per net (default 32)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--card-command", default=None, help="command text for the model card (default: this command)")
    p.add_argument("--bn-batches", type=int, default=0,
                   help="at export: recompute each net's BatchNorm statistics as the mean over this many batches of "
                        "training samples (the training's augmentation, --batch, seed --seed) before folding them "
                        "(0: the checkpoint's running statistics)")
    return p.parse_args(argv)


def obj_list(a):
    return [int(v) for v in a.objects.split(",") if v.strip()]


def model_cfgs(a, n_obj):
    """The (seg, cc) net configs the arguments ask for; with --init-from, a package whose manifest records a
    net's config (`net_config`) gives that net's config (a different --*-arch is an error)."""
    from .nets import cc_net, seg_net

    if a.seg_arch == "lite0":
        seg = {"arch": "lite0", "in_channels": 4, "out_channels": n_obj + 1, "kind": "seg", "stages": a.seg_encoder_stages}
    else:
        seg = seg_net(n_obj, a.seg_base, a.seg_depth, a.upsample).config
    if a.cc_arch == "lite0":
        cc = {"arch": "lite0", "in_channels": 5 + (n_obj if n_obj > 1 else 0), "out_channels": 6, "kind": "cc",
              "stages": a.cc_encoder_stages}
    else:
        cc = cc_net(n_obj, a.cc_base, a.cc_depth, a.upsample).config
    if a.init_from:
        seg, cc = (package_net_config(a, net, cfg) for net, cfg in (("seg", seg), ("cc", cc)))
    return seg, cc


def package_net_config(a, net: str, asked: dict) -> dict:
    """The config of `net` recorded in the --init-from package's manifest, else `asked`."""
    p = os.path.join(a.init_from, "manifest.json")
    if not os.path.exists(p):
        return asked
    with open(p) as f:
        section = json.load(f).get("segmentation" if net == "seg" else "colorcode", {})
    cfg = section.get("net_config")
    arch, want = section.get("arch", "unet"), asked.get("arch", "unet")
    if cfg is None:  # a package written before the manifest recorded its nets: UNets
        if want != "unet":
            raise ValueError(f"--init-from {a.init_from}: its {net} net is a UNet (its manifest records no "
                             f"net_config), asked --{net}-arch {want}")
        return asked
    if arch != want:
        raise ValueError(f"--init-from {a.init_from}: its {net} net is arch {arch!r}, asked --{net}-arch {want}")
    return cfg


def optim_settings(a, batch: int) -> OptimSettings:
    """The optimizer / schedule arguments (schedule.py); warm-up steps count batches of all ranks."""
    wd = a.weight_decay if a.weight_decay is not None else (1e-4 if a.optimizer == "adamw" else 0.0)
    ws = int(os.environ.get("WORLD_SIZE", "1"))
    return OptimSettings(optimizer=a.optimizer, weight_decay=wd, schedule=a.schedule,
                         warmup_samples=a.warmup_steps * batch * ws, encoder_lr_scale=a.encoder_lr_scale)


def runs_dir(a):
    name = a.name or os.path.basename(os.path.normpath(a.out))
    return a.runs or os.path.join("runs", name)


def init_path(a, net: str):
    if not a.init_from:
        return None
    p = os.path.join(a.init_from, f"{net}.onnx")
    if not os.path.exists(p):
        raise FileNotFoundError(f"--init-from {a.init_from}: no {net}.onnx there")
    return p


def check_seg_geometry(a, ds, hs: int, ws: int):
    """The UNet needs every side a multiple of 2**depth: the training window and the full frame at
    the downscale (the exported input). Fails before any training instead of mid-epoch."""
    from .bop import read_rgb

    m = 2 ** a.seg_depth
    H, W = read_rgb(ds.frames[0].rgb_path).shape[:2]
    full = (H // a.downscale, W // a.downscale)
    if H % a.downscale or W % a.downscale:
        raise ValueError(f"--downscale {a.downscale} does not divide the {W}x{H} images")
    if getattr(a, "seg_arch", "unet") == "lite0":
        return  # TF SAME padding: any size (an odd side is cut after each upsampling)
    for name, (h, w) in (("--seg-size", (hs, ws)), (f"the {W}x{H} frame at --downscale {a.downscale}", full)):
        if h % m or w % m:
            raise ValueError(f"{name}: {h}x{w} net px is not a multiple of 2**seg_depth = {m} "
                             f"(change --downscale, --seg-size or --seg-depth)")


def _range_flag(a, name: str, identity: float) -> tuple:
    """--NAME LO,HI as (lo, hi); 0 <= lo <= hi, and other than (identity, identity) only with the Rust sampler."""
    text = getattr(a, name.replace("-", "_"))
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--{name} {text!r}: expected LO,HI (e.g. 0.2,1)") from None
    if not (0.0 <= lo <= hi):
        raise ValueError(f"--{name} {text!r}: expected 0 <= LO <= HI")
    if (lo, hi) != (identity, identity) and a.sampler != "rust":
        raise ValueError(f"--{name} needs --sampler rust")
    return lo, hi


def background_kw(a) -> dict:
    """The Rust sampler's background augmentation from --background-saturation / --background-noise."""
    return {"background_saturation": _range_flag(a, "background-saturation", 1.0),
            "background_noise": _range_flag(a, "background-noise", 0.0)}


def training_samples(a, ds, objs, net: str):
    """The augmented training samples of `net` ('seg' or 'cc'): data.py's or the Rust sampler's
    (--sampler), with the training's sizes and background augmentation."""
    from .data import CCSamples, SegSamples
    from .rust_sampler import RustSamples

    if net == "seg":
        hs, ws = (int(v) for v in a.seg_size.lower().split("x"))
        if a.sampler == "python":
            return SegSamples(ds, objs, (hs, ws), a.downscale, augment=True)
        return RustSamples(ds, objs, "seg", downscale=a.downscale, seg_size=(hs, ws), **background_kw(a))
    if a.sampler == "python":
        return CCSamples(ds, objs, a.crop, augment=True, mode=a.cc_mode, prob_downscale=a.downscale)
    return RustSamples(ds, objs, "cc", crop=a.crop, downscale=a.downscale, mode=a.cc_mode, **background_kw(a))


def train_one(a, net: str):
    from .bop import BopDataset
    from .train import train_net

    objs = obj_list(a)
    ds = BopDataset(a.bop, a.split, objs, a.max_frames)
    ds.enable_cache(a.cache)
    seg_cfg, cc_cfg = model_cfgs(a, len(objs))
    hs, ws = (int(v) for v in a.seg_size.lower().split("x"))
    optim = optim_settings(a, a.batch)
    extra = {"dataset": os.path.abspath(a.bop), "split": a.split, "objects": objs, "n_frames": len(ds.frames),
             **{k: list(v) for k, v in background_kw(a).items()}}
    if net == "seg":
        check_seg_geometry(a, ds, hs, ws)
        samples = training_samples(a, ds, objs, "seg")
        window = lr_window(a, len(samples))
        extra.update(train_size=[hs, ws], batch=a.batch, lr=a.seg_lr, downscale=a.downscale, lr_window=window,
                     optim=optim.to_json(), freeze_stages=a.freeze_stages)
        return train_net("seg", samples, seg_cfg, runs_dir(a), epochs_of(a, "seg"), a.batch, a.seg_lr,
                         a.seg_epoch_samples, a.seed, a.resume, a.threads, a.max_minutes, num_workers=a.workers,
                         extra=extra, init_onnx=init_path(a, "seg"), lr_window_samples=window, optim=optim,
                         freeze_stages=a.freeze_stages if seg_cfg.get("arch") == "lite0" else 0,
                         pretrained=not a.no_pretrained)
    samples = training_samples(a, ds, objs, "cc")
    window = lr_window(a, len(samples))
    extra.update(train_size=[a.crop, a.crop], batch=a.batch, lr=a.cc_lr, n_instances=len(samples),
                 prob_downscale=a.downscale, lr_window=window,
                 colorcode={str(o): sp.to_json() for o, sp in samples.specs.items()},
                 optim=optim.to_json(), freeze_stages=a.freeze_stages, code_region=a.cc_code_loss)
    return train_net("cc", samples, cc_cfg, runs_dir(a), epochs_of(a, "cc"), a.batch, a.cc_lr,
                     a.cc_epoch_samples, a.seed + 1, a.resume, a.threads, a.max_minutes, num_workers=a.workers,
                     extra=extra, init_onnx=init_path(a, "cc"), lr_window_samples=window, optim=optim,
                     freeze_stages=a.freeze_stages if cc_cfg.get("arch") == "lite0" else 0,
                     pretrained=not a.no_pretrained, code_region=a.cc_code_loss)


def bn_batches(a, ds, objs, net: str, model):
    """The input batches of `--bn-batches`: training samples of `net` as the training draws them
    (`training_samples`), seed --seed."""
    import torch

    samples = training_samples(a, ds, objs, net)
    channels_last = next(model.parameters()).device.type == "cpu"
    if hasattr(samples, "epoch_batches"):
        for b in samples.epoch_batches(0, a.bn_batches, a.batch, a.seed * 1000003 + 17):
            x = b[0]
            yield x.contiguous(memory_format=torch.channels_last) if channels_last else x
        return
    rng = np.random.default_rng([a.seed, 17])
    for _ in range(a.bn_batches):
        xs = [samples.sample(int(rng.integers(len(samples))), rng)[0] for _ in range(a.batch)]
        yield torch.from_numpy(np.ascontiguousarray(np.stack(xs)))


def epochs_of(a, net: str) -> int:
    """--seg-epochs / --cc-epochs, else --epochs (0 is a value: with --init-from, the init net unchanged)."""
    v = getattr(a, f"{net}_epochs")
    return a.epochs if v is None else v


def lr_window(a, data_pass: int) -> int | None:
    """Samples per adaptive-rate window: --lr-window, 0 -> per epoch (None), default one data pass."""
    if a.lr_window is None:
        return data_pass
    if a.lr_window < 0:
        raise ValueError(f"--lr-window {a.lr_window}: must be >= 0")
    return a.lr_window or None


def hardware_note(a, torch) -> str:
    """What the export ran on, for the model card (the training machine, as a rule)."""
    if torch.cuda.is_available():
        return (f"{torch.cuda.get_device_name(0)} GPU, {os.cpu_count()} CPU cores, {a.workers} data workers per net, "
                f"torch {torch.__version__}")
    return (f"{platform.machine()} CPU ({os.cpu_count()} cores shared with other jobs), {a.threads} torch thread(s) per "
            f"net, torch {torch.__version__}")


def export_package(a, command: str | None = None):
    import torch

    from .bop import BopDataset, read_rgb
    from .data import CCSamples, SegSamples
    from .export import export_onnx, ort_run, quantize_int8
    from .nets import count_params
    from .package import manifest, model_card, write_manifest
    from .train import load_checkpoint, model_from_checkpoint, recalibrate_bn

    objs = obj_list(a)
    rd = runs_dir(a)
    cks = {n: load_checkpoint(rd, n) for n in ("seg", "cc")}
    for n, ck in cks.items():
        if ck is None:
            raise FileNotFoundError(f"no checkpoint {n}_last.pt in {rd}: train first")
    ds = BopDataset(a.bop, a.split, objs, a.max_frames)
    csplit = a.calib_split or ("test_synth" if os.path.isdir(os.path.join(a.bop, "test_synth")) else a.split)
    cds = BopDataset(a.bop, csplit, objs)
    img = read_rgb(ds.frames[0].rgb_path)
    H, W = img.shape[:2]
    d = a.downscale
    seg_in = (1, 4, H // d, W // d)
    n_cls = len(objs) + 1
    seg_out = (1, n_cls, H // d, W // d)
    cc_m = model_from_checkpoint(cks["cc"])
    cc_in = (1, cc_m.config["in_channels"], a.crop, a.crop)
    cc_out = (1, 6, a.crop, a.crop)
    os.makedirs(a.out, exist_ok=True)
    info = {"dataset": os.path.abspath(a.bop), "split": a.split, "n_frames": len(ds.frames),
            "command": command or "", "hardware": hardware_note(a, torch)}
    # calibration / check inputs from the calibration split, no augmentation
    seg_s = SegSamples(cds, objs, seg_in[2:], d, augment=False)
    cc_s = CCSamples(cds, objs, a.crop, augment=False, mode=a.cc_mode, prob_downscale=a.downscale)
    cc_extra = cks["cc"].get("extra", {})
    info["n_frames"] = cc_extra.get("n_frames", len(ds.frames))
    info["n_instances"] = cc_extra.get("n_instances") or len(CCSamples(ds, objs, a.crop, augment=False, mode=a.cc_mode,
                                                                        prob_downscale=a.downscale))
    rng = np.random.default_rng(123)
    n = min(a.calib, len(seg_s))
    seg_x = [seg_s.sample(int(i), rng)[0][None] for i in np.linspace(0, len(seg_s) - 1, n).astype(int)]
    n = min(a.calib, len(cc_s))
    cc_x = [cc_s.sample(int(i), rng)[0][None] for i in np.linspace(0, len(cc_s) - 1, n).astype(int)]
    info["calib"] = f"{len(seg_x)} full frames / {len(cc_x)} GT crops of split `{csplit}`, no augmentation, MinMax"
    total_s = 0.0
    for net, shape, xs in (("seg", seg_in, seg_x), ("cc", cc_in, cc_x)):
        ck = cks[net]
        m = model_from_checkpoint(ck)
        bn_note = None
        if a.bn_batches > 0:
            nb = recalibrate_bn(m, bn_batches(a, ds, objs, net, m))
            bn_note = f"BatchNorm statistics recomputed at export over {nb} batches of {a.batch} training samples"
        path = os.path.join(a.out, f"{net}.onnx")
        export_onnx(m, shape, path)
        with torch.no_grad():
            ref = m(torch.from_numpy(xs[0])).numpy()
        diff = float(np.abs(ort_run(path, xs[0]) - ref).max())
        ex = ck.get("extra", {})
        t = {"config": ck["config"], "input": list(shape), "params": count_params(m), "history": ck["history"],
             "train_size": ex.get("train_size"), "batch": ex.get("batch"), "lr": ex.get("lr"),
             "ort_diff": f"{diff:.2e}", "init_from": ex.get("init_from"), "arch": ck["config"].get("arch", "unet"),
             "pretrained": ex.get("pretrained", False), "optim": ex.get("optim"), "freeze_stages": ex.get("freeze_stages"),
             "code_region": ex.get("code_region"), "bn_recalibration": bn_note}
        total_s += ck.get("train_seconds", 0.0)
        if not a.no_int8:
            qpath = os.path.join(a.out, f"{net}.int8.onnx")
            quantize_int8(path, qpath, xs)
            diffs = [np.abs(ort_run(qpath, x) - ort_run(path, x)) for x in xs[:4]]
            desc = f"max {max(float(v.max()) for v in diffs):.3f}, mean {np.mean([v.mean() for v in diffs]):.4f}"
            if net == "seg":
                agree = np.mean([(ort_run(qpath, x).argmax(1) == ort_run(path, x).argmax(1)).mean() for x in xs[:4]])
                desc += f", argmax agreement {100 * agree:.2f}%"
            t["int8_diff"] = desc + " (onnxruntime CPU; ORT int8 on AVX2 without VNNI has extra error, see reference/inference.md)"
        info[net] = t
    info["train_minutes"] = f"{total_s / 60:.0f} (seg and cc in parallel)" if not a.sequential else f"{total_s / 60:.0f}"
    seg_up = cks["seg"]["config"].get("upsample")
    info["upsampling"] = UPSAMPLING_NOTE.format(mode=seg_up) if seg_up else LITE_UPSAMPLING_NOTE
    if any(cks[n]["config"].get("arch") == "lite0" for n in cks):
        from .lite_nets import WEIGHTS_NOTE

        info["pretrained_weights"] = WEIGHTS_NOTE
    info["limits"] = LIMITS
    # the colour-code settings the cc net was trained with (the dataset's file may have changed since)
    trained_cc = cks["cc"].get("extra", {}).get("colorcode")
    m = manifest(a.name or os.path.basename(os.path.normpath(a.out)), ds, objs, seg_in, seg_out, cc_in, cc_out,
                 a.crop, d, (W, H), a.cc_mode, int8=not a.no_int8, trained_colorcode=trained_cc,
                 max_instances=a.max_instances_per_object,
                 net_configs={n: cks[n]["config"] for n in cks})
    write_manifest(a.out, m)
    model_card(a.out, m, info)
    return m


UPSAMPLING_NOTE = """Decoder upsampling: **{mode}**. `nearest_dw` = nearest x2, then a learnable 3x3 depthwise conv
(initialised to the bilinear taps), then the skip concat. Why (study: `python -m sccn_train.upsample_study`,
numbers in training/README.md):
- tract runs linear Resize ~7x slower than ONNX Runtime (reference/inference.md: 141 ms vs 21 ms for the
  largest seg Resize; nearest 16 ms; a depthwise ConvTranspose 84 ms), so bilinear and ConvTranspose cost
  the host runner the most; nearest plus a depthwise conv uses only ops that tract runs near ORT speed.
- Accuracy after the same short colour-code training (same seed, same samples): nearest_dw had the lowest
  held-out loss on both the LM-O synthetic data (code L1 on the object 0.256 vs 0.271 nearest, 0.271 bilinear
  align_corners) and a toy dataset (0.050 vs 0.058 nearest, 0.057 bilinear). One seed each: indicative only.
- ORT whole-net latency (1 thread, this CPU): within ~10% of bilinear for every variant except ConvTranspose
  (slowest). tract whole-net timings of the variants are still to be measured (ONNX files written by the
  study for that)."""

LITE_UPSAMPLING_NOTE = """Decoder upsampling of the lite0 nets: nearest x2 (cut to the skip's size when a side is odd),
concat the skip, then a 3x3 depthwise and a 1x1 conv: only ops that tract runs near ORT speed (see the
UNet's upsampling study in training/README.md)."""

LIMITS = """- Trained only on synthetic renders, for a short time on CPU (see the epochs above); the paper trains
  150 epochs on a GPU. Expect lower accuracy than the paper's, in particular on real frames.
- The probability input of the colour-code net is trained from noised ground-truth masks, not from the
  segmentation net's output.
- int8 files are for int8-capable targets (TensorRT, ARM dot-product); on x86 without VNNI, fp32 is faster."""


def main(argv=None):
    a = parse_args(argv)
    command = a.card_command or ("python -m sccn_train " + " ".join(shlex.quote(v) for v in (argv if argv is not None else sys.argv[1:])))
    if a.only:
        train_one(a, a.only)
        return 0
    if not a.export_only:
        if a.sequential or int(os.environ.get("WORLD_SIZE", "1")) > 1:
            train_one(a, "seg")
            train_one(a, "cc")
        else:
            base = [sys.executable, "-m", "sccn_train"] + (argv if argv is not None else sys.argv[1:])
            procs = []
            for net in ("seg", "cc"):
                env = dict(os.environ, OMP_NUM_THREADS=str(a.threads), MKL_NUM_THREADS=str(a.threads))
                procs.append((net, subprocess.Popen(base + ["--only", net], env=env)))
            failed = [net for net, p in procs if p.wait() != 0]
            if failed:
                print(f"training failed for: {', '.join(failed)}", file=sys.stderr)
                return 1
    if int(os.environ.get("RANK", "0")) != 0:
        return 0  # under torchrun only rank 0 exports
    t0 = time.time()
    m = export_package(a, command)
    print(f"wrote package {a.out} ({len(m['objects'])} objects) in {time.time() - t0:.0f} s")
    print(json.dumps({k: m[k] for k in ("segmentation", "colorcode", "crop_size")}, indent=1))
    return 0

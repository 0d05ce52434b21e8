"""Training loops for the two nets: Adam, the paper's adaptive rate (an epoch whose mean loss is over
98% of the previous epoch's multiplies the rate by 0.98; the paper's epoch is a pass over the data,
ours a checkpointing unit of --*-epoch-samples, so the rule runs over windows of one data pass,
`lr_from_history`), checkpoint every epoch and resume,
channels_last on CPU, DDP when WORLD_SIZE > 1 (torchrun: DistributedSampler, rank 0 writes)."""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from .losses import cc_loss, seg_loss
from .nets import build_from_config
from .schedule import OptimSettings, lr_at, make_optimizer, set_lr


class SampleDataset(Dataset):
    """Wraps SegSamples / CCSamples; each (epoch, index) gets its own seeded generator, so a resumed
    run sees the same samples it would have seen."""

    def __init__(self, samples, seed: int = 0, length: int | None = None):
        self.samples, self.seed, self.epoch = samples, seed, 0
        self.length = length or len(samples)

    def set_epoch(self, e: int):
        self.epoch = e

    def __len__(self):
        return self.length

    def __getitem__(self, i):
        rng = np.random.default_rng([self.seed, self.epoch, i])
        j = i % len(self.samples) if self.length == len(self.samples) else int(rng.integers(len(self.samples)))
        out = self.samples.sample(j, rng)
        return tuple(torch.from_numpy(np.ascontiguousarray(a)) for a in out)


def dist_info():
    ws = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    return ws, rank, local


def setup_device(threads: int = 1):
    ws, rank, local = dist_info()
    if torch.cuda.is_available():
        torch.cuda.set_device(local)
        dev = torch.device("cuda", local)
    else:
        dev = torch.device("cpu")
        torch.set_num_threads(max(1, threads))
    if ws > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return dev, ws, rank


def adapt_lr(lr: float, loss: float, prev_loss: float | None, ratio: float = 0.98, decay: float = 0.98) -> float:
    """The paper's rule: if this epoch's mean loss > ratio x the previous one's, lr *= decay."""
    if prev_loss is not None and loss > ratio * prev_loss:
        return lr * decay
    return lr


def lr_from_history(base_lr: float, history: list, window_samples: int | None = None) -> float:
    """The rate for the next epoch: the paper's rule replayed over the logged epochs (`loss`,
    `samples` per record). window_samples None: every epoch is a window (the rule as written).
    Otherwise consecutive epochs are pooled until they hold >= window_samples samples, and the rule
    compares each full window's mean loss with the previous window's. With our short epochs (1,600
    samples against ~49,000 crops in a data pass) the per-epoch rule fired on noise nearly every
    epoch: 0.001 -> 0.00056 in 35 epochs, a third of one pass. Replaying the log keeps a resumed run
    on the rate an uninterrupted one would have."""
    lr, prev = base_lr, None
    tot, n = 0.0, 0
    for rec in history:
        k = int(rec.get("samples", 1))
        tot, n = tot + float(rec["loss"]) * k, n + k
        if window_samples is None or n >= window_samples:
            mean = tot / max(1, n)
            lr = adapt_lr(lr, mean, prev)
            prev, tot, n = mean, 0.0, 0
    return lr


def ckpt_path(run_dir: str, net: str) -> str:
    return os.path.join(run_dir, f"{net}_last.pt")


def recalibrate_bn(model: torch.nn.Module, batches) -> int:
    """Recomputes every BatchNorm layer's running statistics as the plain average over `batches`
    (input tensors), no gradient, weights unchanged; returns the number of batches. Why: the
    running statistics of training are an exponential average over the last few batches
    (momentum 0.1, batch 16), so two checkpoints a few steps apart can fold different statistics
    into the exported net; an average over many batches is the net's own, steadier ones."""
    bns = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    saved = [m.momentum for m in bns]
    was_training = model.training
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # cumulative moving average: the mean over all batches seen
    model.train()
    n = 0
    with torch.no_grad():
        for x in batches:
            model(x)
            n += 1
    for m, mom in zip(bns, saved):
        m.momentum = mom
    model.train(was_training)
    return n


def write_log(run_dir: str, net: str, history: list):
    """Rewrites `{net}_log.jsonl` from a checkpoint's history. The checkpoint is saved before its epoch's
    log line, so a run killed between the two would otherwise resume with that epoch missing from the log."""
    p = os.path.join(run_dir, f"{net}_log.jsonl")
    with open(p + ".tmp", "w") as f:
        for rec in history:
            f.write(json.dumps(rec) + "\n")
    os.replace(p + ".tmp", p)


def load_checkpoint(run_dir: str, net: str):
    p = ckpt_path(run_dir, net)
    return torch.load(p, map_location="cpu", weights_only=False) if os.path.exists(p) else None


def model_from_checkpoint(ck) -> torch.nn.Module:
    m = build_from_config(ck["config"])
    m.load_state_dict(ck["model"])
    m.eval()
    return m


def train_net(net_name: str, samples, model_cfg: dict, run_dir: str, epochs: int, batch: int, lr: float,
              epoch_samples: int | None = None, seed: int = 0, resume: bool = True, threads: int = 1,
              max_minutes: float | None = None, num_workers: int = 0, log=print, extra: dict | None = None,
              init_onnx: str | None = None, lr_window_samples: int | None = None,
              optim: OptimSettings | None = None, freeze_stages: int = 0, pretrained: bool = True,
              code_region: str = "crop"):
    """Trains one net ('seg' or 'cc'); returns the history (list of per-epoch dicts).
    epoch_samples: samples per epoch (default: the dataset size), drawn at random when given.
    init_onnx: a folded fp32 ONNX export of this net config to start from (warmstart.py) when there is
    no checkpoint to resume.
    lr_window_samples: samples per window of the adaptive rate (`lr_from_history`); None = per epoch.
    optim: optimizer, schedule, warm-up, encoder rate (schedule.py; default: the paper's Adam and rule).
    freeze_stages / pretrained: for a net with a pretrained encoder (lite_nets.py): stages 0..N-1 frozen;
    a fresh start (no checkpoint, no init_onnx) loads the ImageNet weights unless pretrained is False.
    code_region: the cc net's code loss over the crop or the object only (losses.cc_loss).
    epochs 0 with init_onnx and no checkpoint: the warm-started net is saved as the checkpoint untrained
    (its history empty), so a package can carry one net of the init package on while the other trains."""
    optim = optim or OptimSettings()
    dev, ws, rank = setup_device(threads)
    os.makedirs(run_dir, exist_ok=True)
    torch.manual_seed(seed)
    model = build_from_config(model_cfg).to(dev)
    if dev.type == "cpu":
        model = model.to(memory_format=torch.channels_last)
    if hasattr(model, "set_freeze_stages"):
        model.set_freeze_stages(freeze_stages)
    elif freeze_stages:
        raise ValueError(f"[{net_name}] freeze stages {freeze_stages}: the net has no pretrained encoder")
    opt = make_optimizer(model, lr, optim)
    start_epoch, history, cur_lr, elapsed0 = 0, [], lr, 0.0
    ck = load_checkpoint(run_dir, net_name) if resume else None
    if ck is not None:
        if ck["config"] != model_cfg:
            raise ValueError(f"checkpoint {ckpt_path(run_dir, net_name)} has config {ck['config']}, asked {model_cfg}")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        start_epoch, history = ck["epoch"], ck["history"]
        cur_lr = lr_from_history(lr, history, lr_window_samples)
        elapsed0 = ck.get("train_seconds", 0.0)
        if rank == 0:
            write_log(run_dir, net_name, history)
        lineage = {k: v for k, v in ck.get("extra", {}).items() if k in ("init_from", "pretrained")}
        extra = dict(extra or {}, **lineage)
        if rank == 0:
            log(f"[{net_name}] resumed at epoch {start_epoch} (lr {cur_lr:.3g} from the log"
                + (f"; the checkpoint's {ck['lr']:.3g})" if abs(cur_lr - ck["lr"]) > 1e-12 * lr else ")"))
    elif init_onnx is None and pretrained and hasattr(model, "load_pretrained"):
        n_loaded = model.load_pretrained()
        extra = dict(extra or {}, pretrained=True)
        if rank == 0:
            log(f"[{net_name}] encoder from the ImageNet weights ({n_loaded} tensors)")
    elif init_onnx is not None:
        from .warmstart import warm_start_from_onnx

        wrng = np.random.default_rng([seed, 7919])
        xs = [torch.from_numpy(np.ascontiguousarray(samples.sample(int(wrng.integers(len(samples))), wrng)[0]))
              for _ in range(batch)]
        xb = torch.stack(xs).to(dev)
        if dev.type == "cpu":
            xb = xb.contiguous(memory_format=torch.channels_last)
        diff = warm_start_from_onnx(model, init_onnx, xb)
        if diff > 1e-3:
            raise ValueError(f"[{net_name}] warm start from {init_onnx} does not reproduce it (max abs diff {diff:.3g})")
        extra = dict(extra or {}, init_from=os.path.abspath(init_onnx))
        if rank == 0:
            log(f"[{net_name}] warm start from {init_onnx} (max abs diff {diff:.2e} to the ONNX net)")
    train_model = model
    if ws > 1:
        train_model = torch.nn.parallel.DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda" else None)
    dset = SampleDataset(samples, seed=seed, length=epoch_samples)
    sampler = torch.utils.data.distributed.DistributedSampler(dset, shuffle=True, seed=seed) if ws > 1 else None
    t_start = time.time()

    def save(epochs_done: int):
        state = {"config": model_cfg, "model": model.state_dict(), "optimizer": opt.state_dict(),
                 "epoch": epochs_done, "epochs": epochs, "lr": cur_lr, "history": history, "net": net_name,
                 "train_seconds": elapsed0 + time.time() - t_start, "extra": extra or {}}
        tmp = ckpt_path(run_dir, net_name) + ".tmp"
        torch.save(state, tmp)
        os.replace(tmp, ckpt_path(run_dir, net_name))

    if epochs == 0 and ck is None and init_onnx is not None:
        if rank == 0:
            save(0)
            log(f"[{net_name}] 0 epochs: the warm-started net saved untrained")
        return history
    planned = epochs * len(dset)
    seen = sum(int(r.get("samples", 0)) for r in history)
    for epoch in range(start_epoch, epochs):
        lr_epoch = lr_at(optim, lr, cur_lr, seen, planned)
        set_lr(opt, lr_epoch)
        dset.set_epoch(epoch)
        if sampler is not None:
            sampler.set_epoch(epoch)
        if hasattr(samples, "epoch_batches"):  # the Rust sampler (rust_sampler.py): ready batches, no DataLoader
            loader = samples.epoch_batches(epoch, max(1, len(dset) // ws // batch), batch, seed * 1000003 + rank)
        else:
            gen = torch.Generator().manual_seed(seed * 1000003 + epoch)
            loader = DataLoader(dset, batch_size=batch, shuffle=sampler is None, sampler=sampler,
                                drop_last=len(dset) >= batch, num_workers=num_workers, generator=gen)
        train_model.train()
        t0 = time.time()
        tot, n, parts = 0.0, 0, {}
        for batch_data in loader:
            if optim.schedule != "paper" or seen + n * ws < optim.warmup_samples:
                set_lr(opt, lr_at(optim, lr, cur_lr, seen + n * ws, planned))
            batch_data = [b.to(dev, non_blocking=True) for b in batch_data]
            x = batch_data[0]
            if dev.type == "cpu":
                x = x.contiguous(memory_format=torch.channels_last)
            out = train_model(x)
            if net_name == "seg":
                loss, info = seg_loss(out, batch_data[1])
            else:
                loss, info = cc_loss(out, batch_data[1], batch_data[2], batch_data[3], code_region=code_region)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            bs = x.shape[0]
            tot += float(loss.detach()) * bs
            n += bs
            for k, v in info.items():
                parts[k] = parts.get(k, 0.0) + v * bs
        stats = torch.tensor([tot, float(n)], dtype=torch.float64, device=dev)
        if ws > 1:
            torch.distributed.all_reduce(stats)
        mean = float(stats[0] / max(1.0, float(stats[1])))
        dt = time.time() - t0
        seen += int(stats[1])
        rec = {"epoch": epoch + 1, "loss": mean, "lr": lr_epoch, "seconds": dt, "samples": int(stats[1]),
               **{k: v / max(1, n) for k, v in parts.items()}}
        history.append(rec)
        cur_lr = lr_from_history(lr, history, lr_window_samples)
        if rank == 0:
            log(f"[{net_name}] epoch {epoch + 1}/{epochs} loss {mean:.5f} lr {rec['lr']:.3g} "
                + " ".join(f"{k} {v / max(1, n):.4f}" for k, v in parts.items()) + f" ({dt:.0f} s)")
            save(epoch + 1)
            with open(os.path.join(run_dir, f"{net_name}_log.jsonl"), "a") as f:
                f.write(json.dumps(rec) + "\n")
        if max_minutes is not None:
            used = (time.time() - t_start) / 60
            if used + dt / 60 > max_minutes:
                if rank == 0:
                    log(f"[{net_name}] stopping after epoch {epoch + 1}: time budget {max_minutes} min")
                break
        if not math.isfinite(mean):
            raise FloatingPointError(f"[{net_name}] loss is {mean}")
    if ws > 1:
        torch.distributed.barrier()
    return history

"""Sample building measured: data.py against the Rust sampler, in one run, alternating.

    python -m sccn_train.sampler_bench --bop DATA --objects 1,5,6,8,9,10,11,12 [--rounds 2]

Part 1, samples alone: batches of augmented colour-code crops and segmentation frames built by
data.py (in this process, as the training loop does with --workers 0) and by the Rust sampler
(1 and 2 worker threads); samples/s (wall) and CPU time per sample (getrusage of the whole
process, so the Rust workers count), and the cores that 100 samples/s cost.
Part 2, the training step split (--train-steps N): the shipped colour-code net (UNet base 48,
depth 4, nearest_dw, 13 input channels, batch 16, one torch thread) trained N steps on each
sampler: time per step spent waiting for the batch (data.py: building it) and in compute
(forward, backward, Adam), and the CPU the sampling threads burn beside it.
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def python_batches(samples, batch, n, seed):
    """n batches from data.py's sampler, collated as the DataLoader does (np.stack)."""
    for b in range(n):
        outs = []
        for j in range(batch):
            rng = np.random.default_rng([seed, b, j])
            outs.append(samples.sample(int(rng.integers(len(samples))), rng))
        yield tuple(np.stack(v) for v in zip(*outs))


def rust_batches(root, objs, net, kw, threads, batch, n, seed):
    import sccn_sampler

    s = sccn_sampler.Sampler(root, objs, net, seed=seed, batch=batch, threads=threads, **kw)
    s.batch(0)  # decodes the split once, outside the timing (reported on its own)
    return s.epoch(1, n)


def timed(gen):
    c0, t0 = cpu_seconds(), time.perf_counter()
    n = 0
    for b in gen:
        n += b[0].shape[0]
    return n, time.perf_counter() - t0, cpu_seconds() - c0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bop", required=True)
    p.add_argument("--split", default="train_synth")
    p.add_argument("--objects", required=True)
    p.add_argument("--crop", type=int, default=64)
    p.add_argument("--downscale", type=int, default=4)
    p.add_argument("--seg-size", default="96x128")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--cc-batches", type=int, default=20)
    p.add_argument("--seg-batches", type=int, default=8)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--train-steps", type=int, default=0, help="steps per sampler in part 2 (0: skip it)")
    p.add_argument("--cache", default=None, help="data.py's decoded-frame cache (bop.py) for the Python rows")
    p.add_argument("--stats", type=int, default=0,
                   help="only compare the statistics of N augmented colour-code crops of each sampler")
    p.add_argument("--stats-seed", type=int, default=0, help="added to both samplers' seeds of --stats")
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from .bop import BopDataset
    from .data import CCSamples, SegSamples

    objs = [int(v) for v in a.objects.split(",")]
    hs, ws = (int(v) for v in a.seg_size.split("x"))
    ds = BopDataset(a.bop, a.split, objs)
    ds.enable_cache(a.cache)
    if a.cache:  # fill it before timing: data.py's best case, every frame decoded once already
        for fi in range(len(ds.frames)):
            ds.frame_rgb(fi)
    cc_py = CCSamples(ds, objs, a.crop, augment=True, prob_downscale=a.downscale)
    seg_py = SegSamples(ds, objs, (hs, ws), a.downscale, augment=True)
    cc_kw = dict(split=a.split, crop=a.crop, downscale=a.downscale)
    seg_kw = dict(split=a.split, seg_size=(hs, ws), downscale=a.downscale)
    if a.stats:
        return crop_stats(a, objs, cc_py, cc_kw)
    print(f"{len(ds.frames)} frames, {len(cc_py)} instances of {a.bop}/{a.split}; batch {a.batch}; "
          f"load average {os.getloadavg()[0]:.1f} at the start")
    print("| round | net | builder | samples | wall s | samples/s | CPU s | CPU ms / sample | cores per 100 samples/s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in range(a.rounds):
        for net, nb in (("cc", a.cc_batches), ("seg", a.seg_batches)):
            for who in ("data.py", "rust 1 thread", "rust 2 threads"):
                if who == "data.py":
                    gen = python_batches(cc_py if net == "cc" else seg_py, a.batch, nb, 100 + r)
                else:
                    gen = rust_batches(a.bop, objs, net, cc_kw if net == "cc" else seg_kw, int(who.split()[1]),
                                       a.batch, nb * 4, 100 + r)
                n, wall, cpu = timed(gen)
                print(f"| {r + 1} | {net} | {who} | {n} | {wall:.2f} | {n / wall:.0f} | {cpu:.2f} | "
                      f"{1e3 * cpu / n:.2f} | {100 * cpu / n:.3f} |", flush=True)
    if a.train_steps:
        train_split(a, objs, cc_py, cc_kw)


def crop_stats(a, objs, cc_py, cc_kw):
    """Means over N augmented crops of each sampler: the two recipes should agree."""
    import sccn_sampler

    rs = sccn_sampler.Sampler(a.bop, objs, "cc", seed=11 + a.stats_seed, batch=a.batch, **cc_kw)
    n_b = max(1, a.stats // a.batch)
    rust = [tuple(v[j] for v in b) for b in rs.epoch(0, n_b) for j in range(a.batch)]
    rng = np.random.default_rng(5 + a.stats_seed)
    py = [cc_py.sample(int(rng.integers(len(cc_py))), rng) for _ in range(len(rust))]
    print(f"{len(rust)} augmented crops per sampler; means over the pasted pixels (RGB, contour), the object "
          "(sign targets non-zero) and the rest (probability)")
    print("| sampler | RGB mean | RGB std | contour | on object | pasted | probability on / off the object |")
    print("|---|---|---|---|---|---|---|")
    for name, S in (("data.py", py), ("rust", rust)):
        x, sym = np.stack([s[0] for s in S]), np.stack([s[2] for s in S])
        on, pasted = (sym != 0).any(1), np.abs(x[:, :3]).sum(1) > 0
        rgb = x[:, :3].transpose(1, 0, 2, 3)[:, pasted]
        print(f"| {name} | {rgb.mean():.3f} | {rgb.std():.3f} | {x[:, 3][pasted].mean():.3f} | {on.mean():.3f} | "
              f"{pasted.mean():.3f} | {x[:, 4][on].mean():.3f} / {x[:, 4][~on & pasted].mean():.3f} |")


def train_split(a, objs, cc_py, cc_kw):
    import torch

    from .losses import cc_loss
    from .nets import cc_net

    print(f"\ntraining step split, shipped cc net (base 48, depth 4, nearest_dw), batch {a.batch}, 1 torch thread, "
          f"{a.train_steps} steps per row; load average {os.getloadavg()[0]:.1f}")
    print("| round | sampler | samples/s | s / step | waiting for the batch | compute | process CPU s / step | "
          "main thread CPU s / step |")
    print("|---|---|---|---|---|---|---|---|")
    for r in range(a.rounds):
        for who in ("data.py", "rust 1 thread"):
            torch.manual_seed(0)
            model = cc_net(len(objs), 48, 4, "nearest_dw").to(memory_format=torch.channels_last)
            opt = torch.optim.Adam(model.parameters(), lr=1e-3)
            if who == "data.py":
                gen = (tuple(torch.from_numpy(v) for v in b)
                       for b in python_batches(cc_py, a.batch, a.train_steps + 1, 200 + r))
            else:
                from .bop import BopDataset
                from .rust_sampler import RustSamples

                rs = RustSamples(BopDataset(a.bop, a.split, objs), objs, "cc", crop=a.crop, downscale=a.downscale,
                                 threads=1, frames_in_memory=0)
                rs._sampler(200 + r, a.batch).batch(0)  # decode outside the timing
                gen = rs.epoch_batches(1, a.train_steps + 1, a.batch, 200 + r)
            it = iter(gen)
            next(it)  # first batch outside the timing
            wait = comp = 0.0
            c0, th0, t0 = cpu_seconds(), time.thread_time(), time.perf_counter()
            for _ in range(a.train_steps):
                s0 = time.perf_counter()
                x, cc, sym, cont = next(it)
                s1 = time.perf_counter()
                out = model(x.contiguous(memory_format=torch.channels_last))
                loss, _ = cc_loss(out, cc, sym, cont)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                s2 = time.perf_counter()
                wait, comp = wait + s1 - s0, comp + s2 - s1
            wall, cpu, th = time.perf_counter() - t0, cpu_seconds() - c0, time.thread_time() - th0
            n = a.train_steps
            print(f"| {r + 1} | {who} | {n * a.batch / wall:.1f} | {wall / n:.3f} | {100 * wait / wall:.0f}% "
                  f"({wait / n:.3f} s) | {100 * comp / wall:.0f}% ({comp / n:.3f} s) | {cpu / n:.3f} | {th / n:.3f} |",
                  flush=True)
            del it, gen


if __name__ == "__main__":
    main()

"""Can the colour-code net fit its targets at all? Train a fresh net on a few fixed, unaugmented crops
and watch the code error on the object fall (a sanity check for a new object's colour-code settings,
or for a suspected target bug, before spending hours of training):

  python -m sccn_train.overfit_check --bop DATA --objects IDS [--crops 16] [--steps 400] [--crop 128]

Prints, every `--every` steps, the code L1 on object pixels of those same crops next to the L1 of the
per-crop mean code (what a net that learnt nothing about the geometry scores). Measured on the LM-O
synthetic data (2026-12-17, 16 crops, 128 px, base 48, 2 CPU threads, 5 min): 0.356 at the start,
0.103 after 50 steps, 0.035 after 400, against 0.183 for the per-crop mean: the targets are
learnable, so a colour-code net stuck near the mean is short of training, not fed wrong targets.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch


def run(bop: str, objects, crops: int = 16, steps: int = 400, crop: int = 128, base: int | None = None,
        lr: float = 1e-3, batch: int = 8, split: str = "train_synth", every: int = 50, seed: int = 0,
        max_frames: int | None = 200, log=print) -> dict:
    """Returns {"mean_predictor_l1", "history": [(step, loss, on-object L1)], "final_l1"}."""
    from .bop import BopDataset
    from .data import CCSamples
    from .losses import cc_loss
    from .nets import cc_net

    torch.manual_seed(seed)
    objs = [int(o) for o in objects]
    ds = BopDataset(bop, split, objs, max_frames=max_frames)
    s = CCSamples(ds, objs, crop, augment=False)
    rng = np.random.default_rng(seed)
    idx = np.linspace(0, len(s) - 1, min(crops, len(s))).astype(int)
    data = [s.sample(int(i), rng) for i in idx]
    x = torch.from_numpy(np.stack([d[0] for d in data]))
    cc = torch.from_numpy(np.stack([d[1] for d in data]))
    sym = torch.from_numpy(np.stack([d[2] for d in data]))
    cont = torch.from_numpy(np.stack([d[3] for d in data]))
    on = sym[:, 0] != 0
    mean_l1 = float(np.mean([(cc[i][:, on[i]] - cc[i][:, on[i]].mean(1, keepdim=True)).abs().mean().item()
                             for i in range(len(data)) if on[i].any()]))
    net = cc_net(len(objs), base=base, upsample="nearest_dw")
    opt = torch.optim.Adam(net.parameters(), lr=lr)

    def on_object_l1() -> float:
        net.eval()
        with torch.no_grad():
            out = torch.cat([net(x[i:i + batch]) for i in range(0, len(data), batch)])
        net.train()
        return float((out[:, :3] - cc).abs().permute(1, 0, 2, 3)[:, on].mean())

    history = []
    t0 = time.time()
    log(f"{len(data)} crops of {crop} px; L1 of the per-crop mean code: {mean_l1:.4f}")
    gen = torch.Generator().manual_seed(seed)
    for step in range(steps):
        b = torch.randperm(len(data), generator=gen)[:batch]
        loss, _ = cc_loss(net(x[b]), cc[b], sym[b], cont[b])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % every == 0 or step == steps - 1:
            l1 = on_object_l1()
            history.append((step, float(loss.detach()), l1))
            log(f"step {step}: loss {float(loss.detach()):.4f}, code L1 on the object {l1:.4f} ({time.time() - t0:.0f} s)")
    return {"mean_predictor_l1": mean_l1, "history": history, "final_l1": history[-1][2] if history else None}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m sccn_train.overfit_check", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bop", required=True)
    ap.add_argument("--objects", required=True, help="comma-separated BOP object ids")
    ap.add_argument("--split", default="train_synth")
    ap.add_argument("--crops", type=int, default=16)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--crop", type=int, default=128)
    ap.add_argument("--base", type=int, default=None, help="cc net base filters (default as training: 32 / 48)")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    torch.set_num_threads(max(1, a.threads))
    r = run(a.bop, a.objects.split(","), a.crops, a.steps, a.crop, a.base, a.lr, split=a.split, every=a.every)
    print(json.dumps({k: r[k] for k in ("mean_predictor_l1", "final_l1")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

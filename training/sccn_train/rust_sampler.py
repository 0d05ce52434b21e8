"""Training samples from the Rust sampler (`training/sampler`, module `sccn_sampler`), for
`python -m sccn_train --sampler rust`.

The Rust crate builds what data.py builds (segmentation frames, colour-code crops, every channel,
target and augmentation) with sccn-core's own contour, crop and colour-code code, in worker threads
that run while the net trains; batches arrive ready, copied into torch tensors that are allocated
once. Unaugmented samples are bit-identical to data.py's (tested); augmented ones follow the same
distributions from another random stream. Frames are decoded from the split's PNGs into memory
once (in chunks of SCCN_SAMPLER_FRAMES frames when the split is larger, default 1000: ~1.3 GB of
LM-O frames per chunk, two chunks held).

Environment: SCCN_SAMPLER_THREADS (worker threads per net, default 1), SCCN_SAMPLER_FRAMES
(frames in memory per chunk, 0 = the whole split; default 1000).
"""

from __future__ import annotations

import os

import numpy as np
import torch

from .bop import BopDataset
from .colorcode import ColorCodeSpec


def available() -> bool:
    try:
        import sccn_sampler  # noqa: F401
    except ImportError:
        return False
    return True


def _module():
    try:
        import sccn_sampler
    except ImportError as e:  # pragma: no cover - depends on the venv
        raise ImportError("the Rust sampler is not installed in this venv: run training/setup_venv.sh "
                          "(it builds training/sampler/py with maturin)") from e
    return sccn_sampler


class RustSamples:
    """Stands where SegSamples / CCSamples stand in train.py (len, sample, specs, in_channels) and
    adds `epoch_batches`, which train.py uses instead of a DataLoader."""

    def __init__(self, ds: BopDataset, obj_ids, net: str, *, crop=64, downscale=4, seg_size=(96, 128),
                 mode=None, augment=True, min_visib_fract=0.1, threads=None, frames_in_memory=None,
                 background_saturation=(1.0, 1.0), background_noise=(0.0, 0.0)):
        if net not in ("seg", "cc"):
            raise ValueError(f"net must be 'seg' or 'cc', got {net!r}")
        self.ds, self.obj_ids, self.net = ds, list(obj_ids), net
        self.kw = dict(split=ds.split, crop=int(crop), downscale=int(downscale),
                       seg_size=tuple(int(v) for v in seg_size), cc_mode=mode, augment=bool(augment),
                       min_visib_fract=float(min_visib_fract),
                       background_saturation=tuple(float(v) for v in background_saturation),
                       background_noise=tuple(float(v) for v in background_noise),
                       threads=int(threads if threads is not None else os.environ.get("SCCN_SAMPLER_THREADS", "1")),
                       frames_in_memory=int(frames_in_memory if frames_in_memory is not None
                                            else os.environ.get("SCCN_SAMPLER_FRAMES", "1000")))
        self._by_seed = {}
        probe = self._sampler(0, 1)
        self.n = len(probe)
        self.in_channels = probe.in_channels
        self.specs = {o: ColorCodeSpec.from_json(ds.object_entry(o), mode) for o in self.obj_ids} if net == "cc" else {}

    def _sampler(self, seed: int, batch: int):
        key = (int(seed), int(batch))
        if key not in self._by_seed:
            m = _module()
            self._by_seed[key] = m.Sampler(self.ds.root, self.obj_ids, self.net, seed=int(seed), batch=int(batch),
                                           max_frames=len(self.ds.frames), **self.kw)
        return self._by_seed[key]

    def __len__(self):
        return self.n

    def sample(self, i: int, rng: np.random.Generator):
        """Source i (data.py's order) without the batch axis; the generator gives the Rust seed."""
        seed = int(rng.integers(2 ** 63))
        return tuple(a[0] for a in self._sampler(0, 1).sample(int(i), seed))

    def epoch_batches(self, epoch: int, n_batches: int, batch: int, seed: int):
        """Yields the epoch's n_batches batches as torch tensors (seg: x, labels; cc: x, cc, sym, contour).
        The tensors are reused from batch to batch: a step must be done with them before the next."""
        s = self._sampler(seed, batch)
        it = s.epoch(int(epoch), int(n_batches))
        if self.net == "seg":
            h, w = self.kw["seg_size"]
            bufs = (torch.empty((batch, 4, h, w)), torch.empty((batch, h, w), dtype=torch.int64))
            step = it.next_into_seg
        else:
            c, sz = self.in_channels, self.kw["crop"]
            bufs = (torch.empty((batch, c, sz, sz)), torch.empty((batch, 3, sz, sz)),
                    torch.empty((batch, 3, sz, sz)), torch.empty((batch, 1, sz, sz)))
            step = it.next_into_cc
        views = [b.numpy() for b in bufs]
        while step(*views):
            yield bufs

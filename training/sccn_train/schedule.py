"""Optimizer and learning-rate schedule options of a training run.

  optimizer  adam (the paper's) | adamw (decoupled weight decay)
  schedule   paper: the paper's adaptive rate per data pass (train.lr_from_history), constant within
             an epoch; cosine: base rate x 0.5 (1 + cos(pi t)), t = samples seen / samples planned
             (epochs x epoch samples), replayed from the samples of the log on resume
  warm-up    the first `warmup_samples` samples ramp the rate linearly from 0 (either schedule)
  encoder    the pretrained encoder of a lite0 net trains at `encoder_lr_scale` x the rate
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

OPTIMIZERS = ("adam", "adamw")
SCHEDULES = ("paper", "cosine")


@dataclass
class OptimSettings:
    """How a net is optimised (see the module doc)."""

    optimizer: str = "adam"
    weight_decay: float = 0.0
    schedule: str = "paper"
    warmup_samples: int = 0
    encoder_lr_scale: float = 1.0

    def __post_init__(self):
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer {self.optimizer!r} not in {OPTIMIZERS}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule {self.schedule!r} not in {SCHEDULES}")
        if self.weight_decay < 0 or self.warmup_samples < 0 or self.encoder_lr_scale <= 0:
            raise ValueError(f"weight decay and warm-up must be >= 0 and the encoder rate scale > 0: {self}")

    def to_json(self) -> dict:
        """The settings as a dict (checkpoint `extra`, model card)."""
        return asdict(self)


def param_groups(model, settings: OptimSettings) -> list[dict]:
    """One group for a net without a pretrained encoder; encoder and the rest for a lite0 net. Every
    parameter is in a group (frozen ones get no gradient), so the optimizer state keeps its layout
    when the frozen stages change."""
    if hasattr(model, "encoder_parameters"):
        return [{"params": model.encoder_parameters(), "lr_scale": settings.encoder_lr_scale, "name": "encoder"},
                {"params": model.decoder_parameters(), "lr_scale": 1.0, "name": "decoder"}]
    return [{"params": list(model.parameters()), "lr_scale": 1.0, "name": "all"}]


def make_optimizer(model, lr: float, settings: OptimSettings):
    """Adam (betas 0.9 / 0.999, eps 1e-8, as the paper) or AdamW over `param_groups`."""
    import torch

    groups = param_groups(model, settings)
    if settings.optimizer == "adamw":
        return torch.optim.AdamW(groups, lr=lr, betas=(0.9, 0.999), eps=1e-8, weight_decay=settings.weight_decay)
    return torch.optim.Adam(groups, lr=lr, betas=(0.9, 0.999), eps=1e-8, weight_decay=settings.weight_decay)


def lr_at(settings: OptimSettings, base_lr: float, paper_lr: float, samples_done: int, samples_planned: int) -> float:
    """The rate after `samples_done` samples: `paper_lr` (the adaptive rule's current rate) or the cosine
    of `base_lr` over `samples_planned`, times the linear warm-up."""
    if settings.schedule == "cosine":
        t = min(1.0, samples_done / max(1, samples_planned))
        lr = base_lr * 0.5 * (1.0 + math.cos(math.pi * t))
    else:
        lr = paper_lr
    if settings.warmup_samples > 0 and samples_done < settings.warmup_samples:
        lr *= (samples_done + 1) / settings.warmup_samples
    return lr


def set_lr(opt, lr: float):
    """Sets every group's rate to lr x its scale."""
    for g in opt.param_groups:
        g["lr"] = lr * g.get("lr_scale", 1.0)

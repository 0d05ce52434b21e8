"""Depthwise-separable UNet of the paper (section III) and SPEC 2 / 5.

  stem:    3x3 conv (in -> base) + BN + LeakyReLU(0.2), full resolution (the "first skip")
  down i:  1x1 pointwise (base 2^i -> base 2^(i+1)), 5x5 depthwise stride 2, BN, LeakyReLU(0.2)
  up i:    2x upsample, concat skip, 3x3 depthwise, 1x1 pointwise, BN, LeakyReLU(0.2)
  head:    2x upsample, concat [upsampled, stem output, raw input], 1x1 conv
The colour-code net ends in sigmoid (3 colour channels) and tanh (3 symmetry channels), concatenated
in the graph into one output tensor. Every BN follows a conv directly, so export folds it.

Upsampling variants (`upsample=`), compared in upsample_study.py:
  bilinear_ac  bilinear, align_corners=True (the paper's code)
  bilinear     bilinear, half_pixel (ONNX default)
  nearest      nearest x2; the 3x3 depthwise conv right after the concat learns the smoothing
  nearest_dw   nearest x2 then a learnable 3x3 depthwise conv (initialised to the bilinear taps)
  convt        fixed (not learned) depthwise ConvTranspose 4x4 stride 2 with the bilinear kernel
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

UPSAMPLE_MODES = ("bilinear_ac", "bilinear", "nearest", "nearest_dw", "convt")


class Upsample2x(nn.Module):
    def __init__(self, channels: int, mode: str):
        super().__init__()
        if mode not in UPSAMPLE_MODES:
            raise ValueError(f"upsample mode {mode!r} not in {UPSAMPLE_MODES}")
        self.mode = mode
        self.channels = channels
        if mode == "nearest_dw":
            self.dw = nn.Conv2d(channels, channels, 3, padding=1, groups=channels, bias=False)
            k1 = torch.tensor([0.25, 0.5, 0.25])
            with torch.no_grad():
                self.dw.weight.copy_(torch.outer(k1, k1).expand(channels, 1, 3, 3))
        elif mode == "convt":
            k1 = torch.tensor([0.25, 0.75, 0.75, 0.25])
            self.register_buffer("kernel", torch.outer(k1, k1).expand(channels, 1, 4, 4).clone())

    def forward(self, x):
        if self.mode == "bilinear_ac":
            return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=True)
        if self.mode == "bilinear":
            return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False)
        if self.mode == "nearest":
            return F.interpolate(x, scale_factor=2.0, mode="nearest")
        if self.mode == "nearest_dw":
            return self.dw(F.interpolate(x, scale_factor=2.0, mode="nearest"))
        return F.conv_transpose2d(x, self.kernel, stride=2, padding=1, groups=self.channels)


class DownBlock(nn.Module):
    def __init__(self, cin: int, cout: int, k: int = 5):
        super().__init__()
        self.pw = nn.Conv2d(cin, cout, 1, bias=False)
        self.dw = nn.Conv2d(cout, cout, k, stride=2, padding=k // 2, groups=cout, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.act = nn.LeakyReLU(0.2, inplace=True)

    def forward(self, x):
        return self.act(self.bn(self.dw(self.pw(x))))


class UpBlock(nn.Module):
    def __init__(self, cin_up: int, cskip: int, cout: int, upsample: str, k: int = 3):
        super().__init__()
        self.up = Upsample2x(cin_up, upsample)
        c = cin_up + cskip
        self.dw = nn.Conv2d(c, c, k, padding=k // 2, groups=c, bias=False)
        self.pw = nn.Conv2d(c, cout, 1, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.act = nn.LeakyReLU(0.2, inplace=True)

    def forward(self, x, skip):
        x = torch.cat((self.up(x), skip), dim=1)
        return self.act(self.bn(self.pw(self.dw(x))))


class SccnUNet(nn.Module):
    """UNet with `depth` stride-2 levels; input H, W must be multiples of 2**depth.
    kind: 'seg' (raw logits out) or 'cc' (sigmoid(3) + tanh(3), one tensor)."""

    def __init__(self, in_channels: int, out_channels: int, base: int = 32, depth: int = 4,
                 upsample: str = "nearest", kind: str = "seg"):
        super().__init__()
        if kind not in ("seg", "cc"):
            raise ValueError("kind must be 'seg' or 'cc'")
        if kind == "cc" and out_channels != 6:
            raise ValueError("the colour-code net has 6 outputs")
        self.config = dict(in_channels=in_channels, out_channels=out_channels, base=base, depth=depth,
                           upsample=upsample, kind=kind)
        self.kind, self.depth = kind, depth
        self.stem = nn.Sequential(nn.Conv2d(in_channels, base, 3, padding=1, bias=False), nn.BatchNorm2d(base),
                                  nn.LeakyReLU(0.2, inplace=True))
        ch = [base * 2 ** i for i in range(depth + 1)]
        self.downs = nn.ModuleList([DownBlock(ch[i], ch[i + 1]) for i in range(depth)])
        self.ups = nn.ModuleList([UpBlock(ch[i + 1], ch[i], ch[i], upsample) for i in range(depth - 1, 0, -1)])
        self.head_up = Upsample2x(ch[1], upsample)
        self.head = nn.Conv2d(ch[1] + base + in_channels, out_channels, 1)
        self._init()

    def _init(self):
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="leaky_relu", a=0.2)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        for up in [u.up for u in self.ups] + [self.head_up]:  # keep the bilinear start of nearest_dw
            if up.mode == "nearest_dw":
                k1 = torch.tensor([0.25, 0.5, 0.25])
                with torch.no_grad():
                    up.dw.weight.copy_(torch.outer(k1, k1).expand(up.channels, 1, 3, 3))

    def forward(self, x):
        inp = x
        s0 = self.stem(x)
        skips = [s0]
        y = s0
        for d in self.downs:
            y = d(y)
            skips.append(y)
        # skips: [s0 (H), d1 (H/2), ..., dD (H/2^D)]
        for j, u in enumerate(self.ups):
            y = u(y, skips[self.depth - 1 - j])
        y = torch.cat((self.head_up(y), s0, inp), dim=1)
        y = self.head(y)
        if self.kind == "cc":
            y = torch.cat((torch.sigmoid(y[:, :3]), torch.tanh(y[:, 3:])), dim=1)
        return y


def seg_net(n_objects: int, base: int = 16, depth: int = 4, upsample: str = "nearest") -> SccnUNet:
    return SccnUNet(4, n_objects + 1, base, depth, upsample, "seg")


def cc_net(n_objects: int, base: int | None = None, depth: int = 4, upsample: str = "nearest") -> SccnUNet:
    cin = 5 + (n_objects if n_objects > 1 else 0)
    if base is None:
        base = 48 if n_objects > 1 else 32
    return SccnUNet(cin, 6, base, depth, upsample, "cc")


def build_from_config(cfg: dict) -> nn.Module:
    """The net a checkpoint's or manifest's config describes: SccnUNet, or with `arch` 'lite0' the
    EfficientNet-Lite0 net of lite_nets.py (random weights: the caller loads them)."""
    if cfg.get("arch", "unet") == "unet":
        return SccnUNet(**{k: v for k, v in cfg.items() if k != "arch"})
    from .lite_nets import LiteUNet

    return LiteUNet(**cfg)


def count_params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())

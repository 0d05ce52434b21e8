"""SPEC 6 colour codes and symmetry codes, float32, written to match sccn-core's encoder.

With p = R_sym x (x a model-frame point in mm, R_sym row-major, p in the symmetry frame), box
min_i / size_i taken in the symmetry frame:
  standard:              c_i = (p_i - centre_i) / L + 0.5,   L = max_i size_i, centre_i = min_i + size_i / 2
  anisotropic:           c_i = (p_i - min_i) / size_i
  symmetric anisotropic: for i in A: c_i = |p_i - mid_i| / (size_i / 2), s_i = sign(p_i - mid_i) (+1 at 0);
                         for i not in A: anisotropic, s_i = +1.
For standard and anisotropic, s = (+1, +1, +1) on the object. Off the object s = 0 (training target).

Arithmetic as core/src/colorcode.rs: f32 inputs widened to f64, p_i = (r_i0 x0 + r_i1 x1) + r_i2 x2,
mid_i = min_i + size_i / 2, separate multiplies and adds (no FMA), one rounding to f32 at the end.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

MODES = ("standard", "anisotropic", "symmetric_anisotropic")
AXES = {"x": 0, "y": 1, "z": 2}


def parse_mode(s: str) -> str:
    """Accepts 'standard', 'anisotropic', 'symmetric_anisotropic' (also CamelCase / hyphens)."""
    k = "".join(ch for ch in s.lower() if ch.isalpha())
    table = {"standard": "standard", "anisotropic": "anisotropic", "symmetricanisotropic": "symmetric_anisotropic",
             "symmetric": "symmetric_anisotropic"}
    if k not in table:
        raise ValueError(f"unknown colour-code mode {s!r}; expected one of {MODES}")
    return table[k]


@dataclass
class ColorCodeSpec:
    """Colour-code settings of one object (sccn_objects.json / manifest 'colorcode')."""

    mode: str
    r_sym: np.ndarray  # (3, 3) float32, model -> symmetry frame
    box_min: np.ndarray  # (3,) float32, mm, symmetry frame
    box_size: np.ndarray  # (3,) float32, mm, symmetry frame
    sym_axes: list = field(default_factory=list)  # subset of [0, 1, 2]

    def __post_init__(self):
        self.mode = parse_mode(self.mode)
        self.r_sym = np.asarray(self.r_sym, np.float32).reshape(3, 3)
        self.box_min = np.asarray(self.box_min, np.float32).reshape(3)
        self.box_size = np.asarray(self.box_size, np.float32).reshape(3)
        self.sym_axes = sorted(AXES[a] if isinstance(a, str) else int(a) for a in self.sym_axes)
        if not np.all(np.isfinite(self.box_size)) or np.any(self.box_size <= 0):
            raise ValueError(f"colour code: box sizes must be finite and > 0, got {self.box_size}")

    @property
    def active_sym_axes(self) -> list:
        return self.sym_axes if self.mode == "symmetric_anisotropic" else []

    @classmethod
    def from_json(cls, d: dict, mode: str | None = None) -> "ColorCodeSpec":
        """From an sccn_objects.json object entry; `mode` overrides the stored mode (the ablation).
        A non-symmetric mode applied to a symmetric object keeps R_sym and the symmetry-frame box."""
        return cls(mode=mode or d["mode"], r_sym=d.get("r_sym", np.eye(3).ravel().tolist()),
                   box_min=d["box_min"], box_size=d["box_size"], sym_axes=d.get("sym_axes", []))

    def to_json(self) -> dict:
        inv = {v: k for k, v in AXES.items()}
        return {"mode": self.mode, "r_sym": [float(v) for v in self.r_sym.ravel()],
                "sym_axes": [inv[a] for a in self.active_sym_axes],
                "box_min": [float(v) for v in self.box_min], "box_size": [float(v) for v in self.box_size]}

    def to_sym_frame(self, x: np.ndarray) -> np.ndarray:
        """(..., 3) model points (mm, read as f32) -> symmetry frame, f64, p_i = (r_i0 x0 + r_i1 x1) + r_i2 x2
        (the core's `rotate`: f32 inputs widened to f64, separate multiplies and adds)."""
        x = np.asarray(x, np.float32).astype(np.float64)
        r = self.r_sym.astype(np.float64)
        return np.stack([(r[i, 0] * x[..., 0] + r[i, 1] * x[..., 1]) + r[i, 2] * x[..., 2] for i in range(3)], axis=-1)

    def encode(self, x: np.ndarray):
        """(..., 3) model points (mm) -> (code (..., 3) float32, sign (..., 3) float32 +-1).
        As core::colorcode::ColorCodeSpec::encode: f64 arithmetic, one rounding to f32 at the end."""
        p = self.to_sym_frame(x)
        mn = self.box_min.astype(np.float64)
        sz = self.box_size.astype(np.float64)
        mid = mn + sz / 2.0
        sign = np.ones(p.shape, np.float32)
        if self.mode == "standard":
            big = float(self.box_size.max())
            code = (p - mid) / big + 0.5
        else:
            code = (p - mn) / sz
            for i in self.active_sym_axes:
                d = p[..., i] - mid[i]
                code[..., i] = np.abs(d) / (sz[i] / 2.0)
                sign[..., i] = np.where(d < 0.0, np.float32(-1), np.float32(1))
        return code.astype(np.float32), sign

    def decode(self, code: np.ndarray, sign: np.ndarray) -> np.ndarray:
        """Inverse of encode: (code, sign) -> model points (mm), float32 (f64 inside, x = R_sym^T p)."""
        c = np.asarray(code, np.float32).astype(np.float64)
        sign = np.asarray(sign, np.float32)
        mn = self.box_min.astype(np.float64)
        sz = self.box_size.astype(np.float64)
        mid = mn + sz / 2.0
        if self.mode == "standard":
            p = (c - 0.5) * float(self.box_size.max()) + mid
        else:
            p = c * sz + mn
            for i in self.active_sym_axes:
                sg = np.where(sign[..., i] < 0, -1.0, 1.0)
                p[..., i] = mid[i] + sg * c[..., i] * (sz[i] / 2.0)
        rt = self.r_sym.astype(np.float64).T
        return np.stack([(rt[i, 0] * p[..., 0] + rt[i, 1] * p[..., 1]) + rt[i, 2] * p[..., 2] for i in range(3)],
                        axis=-1).astype(np.float32)


def code_targets(spec: ColorCodeSpec, xyz: np.ndarray, mask: np.ndarray):
    """Per-pixel training targets from a model-coordinate image.

    xyz: (H, W, 3) model points (mm); mask: (H, W) bool (visible object pixels).
    Returns cc (3, H, W) float32 in [0, 1] (0 off the object) and sym (3, H, W) float32 (+-1 on the
    object, 0 off it)."""
    code, sign = spec.encode(xyz)
    m = mask.astype(bool)[..., None]
    cc = np.where(m, np.clip(code, 0.0, 1.0), 0.0).astype(np.float32)
    sym = np.where(m, sign, 0.0).astype(np.float32)
    return np.ascontiguousarray(cc.transpose(2, 0, 1)), np.ascontiguousarray(sym.transpose(2, 0, 1))


def load_objects_json(path: str) -> dict:
    with open(path) as f:
        return json.load(f)

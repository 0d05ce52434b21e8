"""Warm start from a shipped package: load the BN-folded fp32 ONNX net of `models/<name>/` back into
the trainable (unfolded) net, so that training can go on from a package when its checkpoints are gone
(a fresh machine) or fine-tune a package on a user's own data.

Export folds every BatchNorm into the conv before it (W' = W g / s, b' = beta - mu g / s). The
unfolded net gets W' as its conv weight; each BN is then set from the statistics of one batch so that
BN(z) = z + b' on that batch in training mode (gamma = batch std, beta = batch mean + b') and in eval
mode (running stats = batch stats): the warm-started net computes what the ONNX file computes, and
training moves on from there instead of from a fresh init.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn

from .nets import DownBlock, SccnUNet, UpBlock


def folded_pairs(model: SccnUNet):
    """(conv name, BN module) for every conv that export folds a BN into."""
    if hasattr(model, "folded_pairs"):  # lite_nets.LiteUNet names its pairs
        return [(conv, model.get_submodule(bn)) for conv, bn in model.folded_pairs()]
    pairs = [("stem.0", model.stem[1])]
    for name, mod in model.named_modules():
        if isinstance(mod, DownBlock):
            pairs.append((f"{name}.dw", mod.bn))
        elif isinstance(mod, UpBlock):
            pairs.append((f"{name}.pw", mod.bn))
    return pairs


def onnx_weights(path: str) -> dict:
    import onnx
    from onnx import numpy_helper

    g = onnx.load(path)
    return {i.name: numpy_helper.to_array(i) for i in g.graph.initializer}


def warm_start_from_onnx(model: SccnUNet, onnx_path: str, batch: torch.Tensor) -> float:
    """Loads the folded fp32 ONNX file `onnx_path` into `model` (same config) and sets its BNs from
    `batch` (N, C, H, W net inputs). Returns the max abs difference between the warm-started net (eval
    mode) and the folded weights run in torch on `batch`: ~1e-5 when the load is right.
    Raises ValueError when the file does not fit the net."""
    w = onnx_weights(onnx_path)
    pairs = folded_pairs(model)
    folded_bias = {f"{c}.bias": bn for c, bn in pairs}
    bn_names = set()
    for name, mod in model.named_modules():
        if isinstance(mod, nn.BatchNorm2d):
            bn_names.update(f"{name}.{k}" for k in ("weight", "bias", "running_mean", "running_var", "num_batches_tracked"))
    sd = model.state_dict()
    new = {}
    for k, v in sd.items():
        if k in bn_names:
            continue
        if k not in w:
            raise ValueError(f"{onnx_path}: no initializer {k!r} (not an export of this net config)")
        if tuple(w[k].shape) != tuple(v.shape):
            raise ValueError(f"{onnx_path}: {k} has shape {tuple(w[k].shape)}, the net wants {tuple(v.shape)}")
        new[k] = torch.from_numpy(np.array(w[k], dtype=np.float32))
    used = set(new) | set(folded_bias)
    # constants of the graph (Clip bounds, Resize scales) are not parameters
    extra = sorted(k for k in set(w) - used if k.endswith((".weight", ".bias")))
    if extra:
        raise ValueError(f"{onnx_path}: initializers the net does not have: {extra[:5]}")
    for b in folded_bias:
        if b not in w:
            raise ValueError(f"{onnx_path}: no folded bias {b!r}")
    sd.update(new)
    model.load_state_dict(sd)

    # BN from one batch: a pre-hook sets each BN from its own input, in forward order, so every
    # layer sees the already-matched layers before it
    handles = []
    for conv, bn in pairs:
        b = torch.from_numpy(np.array(w[f"{conv}.bias"], dtype=np.float32))

        def hook(mod, args, b=b):
            z = args[0]
            mu = z.mean(dim=(0, 2, 3))
            var = z.var(dim=(0, 2, 3), unbiased=False)
            mod.weight.copy_(torch.sqrt(var + mod.eps))
            mod.bias.copy_(mu + b)
            mod.running_mean.copy_(mu)
            mod.running_var.copy_(var)

        handles.append(bn.register_forward_pre_hook(hook))
    was_training = model.training
    saved_momentum = [(bn, bn.momentum) for _, bn in pairs]
    for bn, _ in saved_momentum:
        bn.momentum = 0.0  # keep the running stats the hook set
    try:
        with torch.no_grad():
            model.train()
            model(batch)
    finally:
        for h in handles:
            h.remove()
        for bn, m in saved_momentum:
            bn.momentum = m
    model.train(was_training)

    # check: the folded reference computed in torch from the ONNX weights
    from .export import fold_bn

    ref = fold_bn(model)
    ref_sd = ref.state_dict()
    for k in ref_sd:
        if k in w:
            ref_sd[k] = torch.from_numpy(np.array(w[k], dtype=np.float32))
    ref.load_state_dict(ref_sd)
    m_eval = model.training
    model.eval()
    with torch.no_grad():
        diff = float((model(batch) - ref(batch.contiguous())).abs().max())
    model.train(m_eval)
    return diff

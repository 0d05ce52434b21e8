"""Optimizer and schedule options: cosine with warm-up, the paper's rate with warm-up, encoder / decoder
parameter groups."""
import math

import pytest
import torch

from sccn_train.nets import cc_net
from sccn_train.schedule import OptimSettings, lr_at, make_optimizer, param_groups, set_lr


def test_cosine_and_warmup():
    s = OptimSettings(schedule="cosine", warmup_samples=100)
    assert lr_at(s, 1.0, 0.3, 0, 1000) == pytest.approx(0.01)  # first batch of the ramp
    assert lr_at(s, 1.0, 0.3, 49, 1000) == pytest.approx(0.5 * 0.5 * (1 + math.cos(math.pi * 0.049)))
    assert lr_at(s, 1.0, 0.3, 500, 1000) == pytest.approx(0.5)
    assert lr_at(s, 1.0, 0.3, 1000, 1000) == pytest.approx(0.0, abs=1e-12)
    assert lr_at(s, 1.0, 0.3, 5000, 1000) == pytest.approx(0.0, abs=1e-12)  # past the plan: stays at the end
    p = OptimSettings(schedule="paper", warmup_samples=10)
    assert lr_at(p, 1.0, 0.3, 4, 1000) == pytest.approx(0.15)
    assert lr_at(p, 1.0, 0.3, 400, 1000) == 0.3  # the adaptive rule's rate, whatever the sample count
    with pytest.raises(ValueError):
        OptimSettings(optimizer="sgd")
    with pytest.raises(ValueError):
        OptimSettings(encoder_lr_scale=0.0)


def test_param_groups_and_optimizers():
    unet = cc_net(2, base=8, depth=3)
    g = param_groups(unet, OptimSettings())
    assert len(g) == 1 and len(g[0]["params"]) == len(list(unet.parameters()))
    pytest.importorskip("efficientnet_lite_pytorch")
    from sccn_train.lite_nets import lite_cc_net

    lite = lite_cc_net(2)
    s = OptimSettings(optimizer="adamw", weight_decay=1e-4, encoder_lr_scale=0.5)
    opt = make_optimizer(lite, 2e-3, s)
    assert isinstance(opt, torch.optim.AdamW)
    enc, dec = opt.param_groups
    assert len(enc["params"]) + len(dec["params"]) == len(list(lite.parameters()))
    assert {id(p) for p in enc["params"]} == {id(p) for p in lite.stem_conv.parameters()} | \
        {id(p) for p in lite.stem_bn.parameters()} | {id(p) for p in lite.blocks.parameters()}
    set_lr(opt, 2e-3)
    assert enc["lr"] == pytest.approx(1e-3) and dec["lr"] == pytest.approx(2e-3)
    assert enc["weight_decay"] == 1e-4

"""Warm start from a shipped (BN-folded) ONNX net: the unfolded net computes what the file computes,
in eval mode and, on the calibration batch, in training mode; a wrong file is a clear error."""
import os

import numpy as np
import pytest
import torch

from sccn_train.export import export_onnx, fold_bn, ort_run
from sccn_train.nets import cc_net, seg_net
from sccn_train.warmstart import warm_start_from_onnx


def trained_like(m, x, steps=3):
    """Moves weights and BN statistics away from their init, as training would."""
    opt = torch.optim.SGD(m.parameters(), lr=0.05)
    m.train()
    for _ in range(steps):
        loss = m(x).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.weight.uniform_(0.5, 2.0)
                mod.bias.uniform_(-0.5, 0.5)
    m.eval()
    return m


@pytest.mark.parametrize("kind", ["seg", "cc"])
def test_warm_start_reproduces_the_onnx_net(tmp_path, kind):
    torch.manual_seed(0)
    src = seg_net(3, base=8, depth=3, upsample="nearest_dw") if kind == "seg" else cc_net(3, base=8, depth=3, upsample="nearest_dw")
    cin = src.config["in_channels"]
    x = torch.randn(4, cin, 32, 32)
    trained_like(src, x)
    path = export_onnx(src, (1, cin, 32, 32), str(tmp_path / f"{kind}.onnx"))

    torch.manual_seed(1)  # a different init: everything must come from the file
    dst = type(src)(**src.config)
    batch = torch.randn(8, cin, 32, 32)
    diff = warm_start_from_onnx(dst, path, batch)
    assert diff < 1e-4
    dst.eval()
    with torch.no_grad():
        got = dst(batch[:1]).numpy()
    want = ort_run(path, batch[:1].numpy())
    assert np.abs(got - want).max() < 1e-4
    # folding the warm-started net gives back the file's weights
    folded = fold_bn(dst).state_dict()
    src_folded = fold_bn(src).state_dict()
    for k, v in src_folded.items():
        assert torch.allclose(folded[k], v, rtol=1e-4, atol=1e-5), k
    # training mode on the calibration batch gives the same function (BN from that batch's statistics)
    dst.train()
    with torch.no_grad():
        got_train = dst(batch).numpy()
    want_all = np.concatenate([ort_run(path, batch[i:i + 1].numpy()) for i in range(batch.shape[0])])
    assert np.abs(got_train - want_all).max() < 1e-3


def test_warm_start_rejects_another_config(tmp_path):
    src = seg_net(3, base=8, depth=3)
    path = export_onnx(src.eval(), (1, 4, 32, 32), str(tmp_path / "seg.onnx"))
    other = seg_net(3, base=16, depth=3)
    with pytest.raises(ValueError, match="shape"):
        warm_start_from_onnx(other, path, torch.randn(2, 4, 32, 32))
    deeper = seg_net(3, base=8, depth=4)
    with pytest.raises(ValueError):
        warm_start_from_onnx(deeper, path, torch.randn(2, 4, 32, 32))
    assert os.path.exists(path)

"""Net shapes, BN folding, ONNX export round trip (torch vs onnxruntime) and int8 QDQ checks."""
import numpy as np
import onnx
import pytest
import torch

from sccn_train.export import check_qdq_symmetric, export_onnx, fold_bn, ort_run, quantize_int8
from sccn_train.nets import UPSAMPLE_MODES, cc_net, seg_net


def _trained_bn(m, x):
    m.train()
    with torch.no_grad():
        for _ in range(3):
            m(x * (1 + torch.rand(1)))
    return m.eval()


@pytest.mark.parametrize("up", UPSAMPLE_MODES)
def test_shapes_and_ranges(up):
    s = seg_net(3, base=8, depth=3, upsample=up)
    assert s(torch.randn(2, 4, 24, 40)).shape == (2, 4, 24, 40)
    c = cc_net(3, base=8, depth=3, upsample=up)
    out = c(torch.randn(2, 8, 32, 32))
    assert out.shape == (2, 6, 32, 32)
    assert out[:, :3].min() >= 0 and out[:, :3].max() <= 1 and out[:, 3:].abs().max() <= 1
    assert cc_net(1, depth=3).config["in_channels"] == 5 and cc_net(1, depth=3).config["base"] == 32
    assert cc_net(8, depth=3).config["in_channels"] == 13 and cc_net(8, depth=3).config["base"] == 48


def test_bn_fold_is_exact():
    torch.manual_seed(0)
    m = _trained_bn(cc_net(2, base=8, depth=3), torch.randn(4, 7, 32, 32))
    f = fold_bn(m)
    x = torch.randn(1, 7, 32, 32)
    with torch.no_grad():
        assert (m(x) - f(x)).abs().max() < 1e-5
    assert not any(isinstance(x, torch.nn.BatchNorm2d) for x in f.modules())


@pytest.mark.parametrize("up", ["nearest", "bilinear_ac", "convt"])
def test_export_round_trip(tmp_path, up):
    torch.manual_seed(1)
    shape = (1, 7, 32, 32)
    m = _trained_bn(cc_net(2, base=8, depth=3, upsample=up), torch.randn(4, 7, 32, 32))
    p = export_onnx(m, shape, str(tmp_path / "cc.onnx"))
    g = onnx.load(p)
    assert g.opset_import[0].version == 17
    assert [d.dim_value for d in g.graph.input[0].type.tensor_type.shape.dim] == list(shape)
    assert [d.dim_value for d in g.graph.output[0].type.tensor_type.shape.dim] == [1, 6, 32, 32]
    assert "BatchNormalization" not in {n.op_type for n in g.graph.node}
    x = np.random.default_rng(0).standard_normal(shape).astype(np.float32)
    with torch.no_grad():
        ref = m(torch.from_numpy(x)).numpy()
    assert np.abs(ort_run(p, x) - ref).max() < 1e-4


def test_seg_export_and_int8_qdq(tmp_path):
    torch.manual_seed(2)
    shape = (1, 4, 32, 48)
    m = _trained_bn(seg_net(2, base=8, depth=3), torch.randn(4, 4, 32, 48))
    p = export_onnx(m, shape, str(tmp_path / "seg.onnx"))
    rng = np.random.default_rng(0)
    xs = [rng.standard_normal(shape).astype(np.float32) for _ in range(4)]
    q = quantize_int8(p, str(tmp_path / "seg.int8.onnx"), xs)
    g = onnx.load(q)
    ops = {n.op_type for n in g.graph.node}
    assert {"QuantizeLinear", "DequantizeLinear", "Conv"} <= ops
    assert not any(o.startswith("QLinear") for o in ops)
    assert all(n.domain in ("", "ai.onnx") for n in g.graph.node)
    assert check_qdq_symmetric(g) > 10
    # per-channel weights: some DequantizeLinear has a vector scale
    from onnx import numpy_helper
    inits = {i.name: numpy_helper.to_array(i) for i in g.graph.initializer}
    assert any(n.op_type == "DequantizeLinear" and inits.get(n.input[1], np.zeros(1)).size > 1 for n in g.graph.node)
    ref = ort_run(p, xs[0])
    out = ort_run(q, xs[0])
    assert out.shape == ref.shape
    assert np.abs(out - ref).mean() < 0.25 * np.abs(ref).mean() + 0.05

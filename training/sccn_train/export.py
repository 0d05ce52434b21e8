"""Export: BatchNorm folded into the preceding conv, ONNX opset 17, static shapes, batch 1, one input
('input') and one output ('output'), NCHW float32; int8 QDQ (signed int8 activations and weights,
symmetric, zero point 0, per-channel weights) with onnxruntime.quantization. Never QOperator."""

from __future__ import annotations

import copy
import os

import numpy as np
import torch
import torch.nn as nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from .nets import DownBlock, SccnUNet, UpBlock


def fold_bn(model: SccnUNet) -> SccnUNet:
    """Copy of the model in eval mode with every BN folded into the conv before it."""
    m = copy.deepcopy(model).eval().to("cpu").to(memory_format=torch.contiguous_format)
    if hasattr(m, "folded_pairs"):  # lite_nets.LiteUNet: the net names its (conv, BN) pairs
        for conv, bn in m.folded_pairs():
            m.set_submodule(conv, fuse_conv_bn_eval(m.get_submodule(conv), m.get_submodule(bn)))
            m.set_submodule(bn, nn.Identity())
        assert not any(isinstance(x, nn.BatchNorm2d) for x in m.modules())
        return m
    m.stem[0] = fuse_conv_bn_eval(m.stem[0], m.stem[1])
    m.stem[1] = nn.Identity()
    for mod in m.modules():
        if isinstance(mod, DownBlock):
            mod.dw = fuse_conv_bn_eval(mod.dw, mod.bn)
            mod.bn = nn.Identity()
        elif isinstance(mod, UpBlock):
            mod.pw = fuse_conv_bn_eval(mod.pw, mod.bn)
            mod.bn = nn.Identity()
    assert not any(isinstance(x, nn.BatchNorm2d) for x in m.modules())
    return m


def export_onnx(model: SccnUNet, input_shape, path: str) -> str:
    """Folds BN and writes an opset-17 ONNX file with static shapes. Returns the path."""
    import onnx

    m = fold_bn(model)
    x = torch.zeros(*input_shape, dtype=torch.float32)
    if hasattr(m, "plan_padding"):  # TF SAME pads for the export size, fixed before tracing
        m.plan_padding(int(input_shape[2]), int(input_shape[3]))
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with torch.no_grad():
        torch.onnx.export(m, (x,), path, opset_version=17, input_names=["input"], output_names=["output"],
                          do_constant_folding=True, dynamo=False)
    g = onnx.load(path)
    if fold_pads_into_convs(g):
        onnx.save(g, path)
    onnx.checker.check_model(g)
    check_graph(g, input_shape)
    return path


def fold_pads_into_convs(g) -> int:
    """Removes every constant zero Pad over the spatial axes whose only consumer is a Conv by adding
    its pads to the Conv's own (the TF SAME pads of the lite0 encoder): one op fewer per conv for the
    runners. Returns how many were folded."""
    from onnx import helper, numpy_helper

    inits = {i.name: i for i in g.graph.initializer}
    consts = {n.output[0]: n for n in g.graph.node if n.op_type == "Constant"}

    def const_value(name):
        if name in inits:
            return numpy_helper.to_array(inits[name])
        if name in consts:
            return numpy_helper.to_array(consts[name].attribute[0].t)
        return None

    consumers = {}
    for n in g.graph.node:
        for i in n.input:
            consumers.setdefault(i, []).append(n)
    removed, folded = set(), 0
    for pad in list(g.graph.node):
        if pad.op_type != "Pad" or len(consumers.get(pad.output[0], [])) != 1:
            continue
        conv = consumers[pad.output[0]][0]
        if conv.op_type != "Conv" or conv.input[0] != pad.output[0]:
            continue
        mode = next((a.s for a in pad.attribute if a.name == "mode"), b"constant")
        pads = const_value(pad.input[1]) if len(pad.input) > 1 else None
        value = const_value(pad.input[2]) if len(pad.input) > 2 and pad.input[2] else np.zeros(1)
        if mode != b"constant" or pads is None or value is None or np.any(value != 0) or len(pad.input) > 3:
            continue
        pads = [int(v) for v in pads.ravel()]
        if len(pads) != 8 or pads[0] or pads[1] or pads[4] or pads[5] or min(pads) < 0:
            continue
        attrs = {a.name: a for a in conv.attribute}
        if "auto_pad" in attrs and attrs["auto_pad"].s not in (b"NOTSET", b""):
            continue
        old = list(attrs["pads"].ints) if "pads" in attrs else [0, 0, 0, 0]
        new = [old[0] + pads[2], old[1] + pads[3], old[2] + pads[6], old[3] + pads[7]]
        keep = [a for a in conv.attribute if a.name != "pads"]
        del conv.attribute[:]
        conv.attribute.extend(keep + [helper.make_attribute("pads", new)])
        conv.input[0] = pad.input[0]
        removed.add(pad.output[0])
        folded += 1
    if folded:
        nodes = [n for n in g.graph.node if not (n.op_type == "Pad" and n.output[0] in removed)]
        del g.graph.node[:]
        g.graph.node.extend(nodes)
        used = {i for n in g.graph.node for i in n.input}
        for c in [n for n in g.graph.node if n.op_type == "Constant" and n.output[0] not in used]:
            g.graph.node.remove(c)
        for i in [i for i in g.graph.initializer if i.name not in used]:
            g.graph.initializer.remove(i)
    return folded


def check_graph(g, input_shape=None):
    """One input, one output, static shapes, no BatchNormalization, no contrib (com.microsoft) ops."""
    if len(g.graph.input) != 1 or len(g.graph.output) != 1:
        raise ValueError(f"expected 1 input and 1 output, got {len(g.graph.input)} / {len(g.graph.output)}")
    dims = [d.dim_value if d.HasField("dim_value") else None for d in g.graph.input[0].type.tensor_type.shape.dim]
    if None in dims or (input_shape is not None and tuple(dims) != tuple(input_shape)):
        raise ValueError(f"input shape {dims} is not static / not {input_shape}")
    for n in g.graph.node:
        if n.op_type == "BatchNormalization":
            raise ValueError("BatchNormalization left in the graph")
        if n.domain not in ("", "ai.onnx"):
            raise ValueError(f"contrib op {n.domain}:{n.op_type} in the graph")
        if n.op_type.startswith("QLinear") or n.op_type in ("ConvInteger", "MatMulInteger"):
            raise ValueError(f"QOperator op {n.op_type} in the graph")
    return True


def ort_run(path: str, x: np.ndarray) -> np.ndarray:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    s = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    return s.run(None, {s.get_inputs()[0].name: x.astype(np.float32)})[0]


class _Reader:
    def __init__(self, name, inputs):
        self.name, self.inputs, self.i = name, list(inputs), 0

    def get_next(self):
        if self.i >= len(self.inputs):
            return None
        x = self.inputs[self.i]
        self.i += 1
        return {self.name: x.astype(np.float32)}

    def rewind(self):
        self.i = 0


def quantize_int8(fp32_path: str, out_path: str, calib_inputs) -> str:
    """int8 QDQ: QInt8 activations and weights, ActivationSymmetric / WeightSymmetric (zero point 0),
    per-channel weights, MinMax calibration on `calib_inputs` (list of (1, C, H, W) arrays)."""
    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    quantize_static(fp32_path, out_path, _Reader("input", calib_inputs), quant_format=QuantFormat.QDQ,
                    activation_type=QuantType.QInt8, weight_type=QuantType.QInt8, per_channel=True,
                    calibrate_method=CalibrationMethod.MinMax,
                    extra_options={"ActivationSymmetric": True, "WeightSymmetric": True,
                                   # float biases: TensorRT does not take int32 bias DQ nodes
                                   "QuantizeBias": False})
    g = onnx.load(out_path)
    check_graph(g)
    check_qdq_symmetric(g)
    return out_path


def check_qdq_symmetric(g) -> int:
    """Every QuantizeLinear / DequantizeLinear has an int8 zero point equal to 0. Returns how many."""
    from onnx import numpy_helper

    inits = {i.name: i for i in g.graph.initializer}
    n = 0
    for node in g.graph.node:
        if node.op_type in ("QuantizeLinear", "DequantizeLinear"):
            if len(node.input) < 3 or node.input[2] not in inits:
                raise ValueError(f"{node.name}: zero point missing")
            zp = numpy_helper.to_array(inits[node.input[2]])
            if zp.dtype != np.int8 or np.any(zp != 0):
                raise ValueError(f"{node.name}: zero point {zp.dtype} {zp.ravel()[:4]} is not int8 0")
            n += 1
    if n == 0:
        raise ValueError("no QDQ nodes: not quantized")
    return n

"""ONNX Runtime's side of the per-op comparison with `runner-host/examples/tract_profile.rs`:
runs a net with ORT's profiler (1 intra-op thread, all graph optimisations, like the runner) and
prints the time per op type and the slowest nodes.

    $VENV/bin/python benches/ort_profile.py models/lmo/cc.onnx 1x13x128x128 [runs]
"""
import json
import os
import sys
import tempfile
import time
from collections import defaultdict

import numpy as np
import onnxruntime as ort


def main(argv):
    if len(argv) < 2:
        print(__doc__)
        return 2
    path, shape = argv[0], [int(v) for v in argv[1].split("x")]
    runs = int(argv[2]) if len(argv) > 2 else 20
    n = int(np.prod(shape))
    x = (((np.arange(n) * 7919) % 255) / 127.5 - 1.0).astype(np.float32).reshape(shape)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    plain = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    name = plain.get_inputs()[0].name
    for _ in range(3):
        plain.run(None, {name: x})
    whole = []
    for _ in range(runs):
        t = time.perf_counter()
        plain.run(None, {name: x})
        whole.append((time.perf_counter() - t) * 1e3)
    whole.sort()
    with tempfile.TemporaryDirectory() as d:
        so.enable_profiling = True
        so.profile_file_prefix = os.path.join(d, "ort")
        s = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
        for _ in range(3 + runs):
            s.run(None, {name: x})
        prof = s.end_profiling()
        events = json.load(open(prof))
    import onnx

    g = onnx.load(path).graph
    producer = {o: nd for nd in g.node for o in nd.output}

    def conv_kind(node_name, op):
        # ORT names fused / NCHWc nodes after their output; walk back to the ONNX Conv
        out = node_name.replace("_nchwc", "")
        nd = producer.get(out)
        while nd is not None and nd.op_type != "Conv" and nd.input:
            nd = producer.get(nd.input[0])
        if nd is None or nd.op_type != "Conv":
            return op
        group = next((a.i for a in nd.attribute if a.name == "group"), 1)
        return f"{op} ({'depthwise' if group > 1 else 'dense'})"

    per_op, per_node = defaultdict(float), defaultdict(float)
    kinds = {}
    count = defaultdict(set)
    for ev in events:
        if ev.get("cat") != "Node" or not ev.get("name", "").endswith("_kernel_time"):
            continue
        node = ev["name"][: -len("_kernel_time")]
        op = ev.get("args", {}).get("op_name", "?")
        if op in ("Conv", "FusedConv"):
            op = conv_kind(node, op)
        per_node[node] += ev["dur"] / 1e3
        kinds[node] = op
        count[op].add(node)
    # the first 3 profiled runs are warm-up: scale the totals to one run
    total_runs = 3 + runs
    for node, ms in per_node.items():
        per_op[kinds[node]] += ms / total_runs
    total = sum(per_op.values())
    print(f"{path}: input {shape}, ORT {ort.__version__}, 1 thread, whole-net median {whole[len(whole) // 2]:.2f} ms "
          f"(sum of kernels {total:.2f} ms)\n")
    print("| op (ORT, optimised graph) | nodes | ms per run | share |\n|---|---|---|---|")
    for op, ms in sorted(per_op.items(), key=lambda kv: -kv[1]):
        print(f"| {op} | {len(count[op])} | {ms:.3f} | {100 * ms / max(total, 1e-12):.1f}% |")
    print("\n| slowest nodes | op | ms per run |\n|---|---|---|")
    for node, ms in sorted(per_node.items(), key=lambda kv: -kv[1])[:12]:
        print(f"| {node} | {kinds[node]} | {ms / total_runs:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

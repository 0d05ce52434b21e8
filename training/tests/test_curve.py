"""Learning curves (sccn_train/curve.py): CPU budget, rows, resume, plot; the runner's outputs parsed.

The mechanics tests use a stub runner (a script that answers pose-bench / diagnose / eval in the
real binary's output formats with fixed numbers: they test the curve's bookkeeping, not accuracy);
the test with target/release/sccn is skipped when the binary is not built.
"""

import json
import os
import stat
import sys

import pytest

from sccn_train import curve

TINY_NET = ["--crop", "32", "--cc-base", "4", "--cc-depth", "3", "--batch", "4", "--cc-epoch-samples", "8",
            "--seg-size", "16x32", "--seg-base", "4", "--seg-depth", "3", "--seg-epoch-samples", "8"]

STUB = r'''#!{python}
import json, os, sys
args = sys.argv[1:]
while args and args[0] == "--threads":
    args = args[2:]
cmd, opts = args[0], args[1:]
def opt(k):
    return opts[opts.index(k) + 1]
model = opt("--model")
for f in ("manifest.json", "seg.onnx", "cc.onnx"):
    if not os.path.isfile(os.path.join(model, f)):
        sys.exit(f"stub: no {{f}} in {{model}}")
if cmd == "pose-bench":
    row = {{"codes": "net", "stage": "spec", "crops": {{"1": 3, "2": 2}}, "add_percent": {{"1": 33.3, "2": 50.0}},
           "mean_percent": 41.65, "poses": 4, "rotation_deg": [1.0, 12.5, 40.0], "translation_mm": [1, 2, 3],
           "depth_ratio": [1, 1, 1], "time_us": [10, 20]}}
    json.dump([row], open(opt("--json"), "w"))
elif cmd == "diagnose":
    open(opt("--out"), "w").write("| obj | name | [1] targets |\n|---|---|---:|\n"
        "| all | (pooled) | 8 | 75.0 | 100.0 | 60.0 | 1.00 | - | 0.0 |\n")
elif cmd == "eval":
    print("obj    name          targets  detected  ADD(-S) %  ADD-S' %")
    print("mean                                          12.5      12.5")
else:
    sys.exit("stub: unknown command " + cmd)
'''


@pytest.fixture()
def stub_sccn(tmp_path):
    p = tmp_path / "sccn_stub"
    p.write_text(STUB.format(python=sys.executable))
    p.chmod(p.stat().st_mode | stat.S_IXUSR)
    return str(p)


def curve_args(tiny_bop, out, sccn, budget, every, extra=()):
    return curve.parse_args(["--name", "tiny", "--cpu-minutes", str(budget), "--eval-every-cpu-minutes", str(every),
                             "--bop", tiny_bop, "--objects", "1,2", "--out", out, "--sccn", sccn, "--crops", "5",
                             "--eval-frames", "2", "--"] + TINY_NET + list(extra))


def test_budget_rows_and_resume(tiny_bop, tmp_path, stub_sccn):
    out = str(tmp_path / "c")
    rows = curve.run_curve(curve_args(tiny_bop, out, stub_sccn, 0.1, 0.04, ["--only", "cc"]), log=lambda m: None)
    assert len(rows) >= 2
    cpu = [r["cpu_minutes"] for r in rows]
    assert cpu == sorted(cpu) and len(set(cpu)) == len(cpu), cpu
    assert [r["samples"] for r in rows] == sorted(r["samples"] for r in rows)
    # the stub's pose-bench row reaches the CSV; no seg net trained: its columns stay empty
    assert all(r["cc_gt_add_mean"] == pytest.approx(41.65) and r["cc_gt_crops"] == 5 for r in rows)
    assert all(r["cc_gt_rot_median_deg"] == pytest.approx(12.5) for r in rows)
    assert all(r["seg_recall"] is None and r["eval_add_mean"] is None for r in rows)
    # the budget holds within one epoch: every checkpoint before the last is under it, the last at or over
    events = curve.read_events(os.path.join(out, "checkpoints.jsonl"))
    assert all(e["cpu_s"] < 0.1 * 60 for e in events[:-1]) and events[-1]["cpu_s"] >= 0.1 * 60
    assert rows[-1]["cpu_minutes"] == pytest.approx(events[-1]["cpu_s"] / 60, abs=1e-3)
    # an evaluation at the first checkpoint past each multiple of the interval (and the last one)
    for r in rows[:-1]:
        prior = [e["cpu_s"] / 60 for e in events if e["cpu_s"] / 60 < r["cpu_minutes"] - 1e-3]
        assert not prior or int(r["cpu_minutes"] / 0.04) > int(max(prior) / 0.04)
    md = open(os.path.join(out, "curve.md")).read()
    assert md.count("\n| tiny |") == len(rows)
    assert open(os.path.join(out, "curve.png"), "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    # re-running with a larger budget resumes: the same CSV grows, the training goes on from its checkpoint
    n_epochs = len(curve.read_log(os.path.join(out, "runs"), "cc"))
    rows2 = curve.run_curve(curve_args(tiny_bop, out, stub_sccn, 0.16, 0.04, ["--only", "cc"]), log=lambda m: None)
    assert rows2[:len(rows)] == rows and len(rows2) > len(rows)
    assert rows2[len(rows)]["cpu_minutes"] > rows[-1]["cpu_minutes"]
    assert rows2[len(rows)]["cc_epoch"] > rows[-1]["cc_epoch"]
    log = curve.read_log(os.path.join(out, "runs"), "cc")
    assert [r["epoch"] for r in log] == list(range(1, len(log) + 1)) and len(log) > n_epochs
    # a spent budget: no training, the same rows
    assert curve.run_curve(curve_args(tiny_bop, out, stub_sccn, 0.16, 0.04, ["--only", "cc"]),
                           log=lambda m: None) == rows2


def test_cpu_of_a_session_counts_its_threads_and_children():
    import subprocess
    import time

    code = ("import threading, subprocess, sys, time\n"
            "def spin():\n    t = time.thread_time()\n    while time.thread_time() - t < 1.0: pass\n"
            "th = [threading.Thread(target=spin) for _ in range(2)]\n[t.start() for t in th]\n[t.join() for t in th]\n"
            "subprocess.run([sys.executable, '-c', 'import time\\nt = time.process_time()\\n"
            "while time.process_time() - t < 0.5: pass'])\n"
            "time.sleep(30)\n")
    p = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    try:
        deadline = time.time() + 60
        cpu = 0.0
        while time.time() < deadline and cpu < 2.4:
            time.sleep(0.2)
            cpu = curve.session_cpu_seconds(p.pid)
        # two threads of 1 s and a reaped child of 0.5 s (Python start-up on top)
        assert cpu >= 2.4, cpu
    finally:
        p.kill()
        p.wait()


def test_plot_and_compare_write_pngs(tmp_path):
    from PIL import Image

    a = [{"config": "a", "cpu_minutes": m, "samples": 100 * m, "cc_gt_add_mean": 5 * m, "seg_recall": None}
         for m in (1.0, 2.0, 3.0)]
    b = [{"config": "b", "cpu_minutes": m, "samples": 50 * m, "cc_gt_add_mean": 2 * m, "seg_recall": 10 * m}
         for m in (1.5, 3.0)]
    for name, rows in (("a", a), ("b", b)):
        os.makedirs(tmp_path / name)
        for r in rows:
            curve.append_row(str(tmp_path / name / "curve.csv"), r)
    assert curve.read_rows(str(tmp_path / "a" / "curve.csv"))[1]["cc_gt_add_mean"] == 10.0
    png = str(tmp_path / "cmp.png")
    assert curve.main(["compare", "--out", png, "--markdown", str(tmp_path / "cmp.md"),
                       str(tmp_path / "a"), str(tmp_path / "b" / "curve.csv")]) == 0
    im = Image.open(png)
    im.load()
    assert im.format == "PNG" and im.size == (1500, 520)
    # something was drawn in each series' colour
    colours = {c for _, c in im.getcolors(1 << 20)}
    assert curve.PALETTE[0] in colours and curve.PALETTE[1] in colours
    assert open(tmp_path / "cmp.md").read().count("\n| ") == 5


def test_runner_output_parsers(tmp_path):
    md = tmp_path / "d.md"
    md.write_text("| obj | name | [1] targets |\n|---|---|---:|\n| 1 | ape | 4 | 75.0 | 100.0 | 60.0 | 1.00 | 25.0 | 0.0 |\n"
                  "| all | (pooled) | 9 | 66.7 | - | 50.0 | 0.50 | 25.0 | 0.0 |\n")
    assert curve.diagnose_metrics(str(md)) == {"seg_recall": 66.7, "seg_recall_visib": None, "seg_precision": 50.0,
                                               "seg_false_per_frame": 0.5}
    t = tmp_path / "e.txt"
    t.write_text("obj    name  targets\n1      ape   4   4   25.0   -\nmean                 17.5   20.0\n")
    assert curve.eval_metrics(str(t)) == {"eval_add_mean": 17.5}
    t.write_text("nothing\n")
    with pytest.raises(curve.CurveError):
        curve.eval_metrics(str(t))


def test_missing_runner_is_a_clear_error(tiny_bop, tmp_path):
    c = curve_args(tiny_bop, str(tmp_path / "c"), str(tmp_path / "no_such_binary"), 0.1, 0.05)
    with pytest.raises(curve.CurveError, match="no runner binary"):
        curve.run_curve(c)


def write_box_meshes(root):
    """ASCII PLY boxes of the tiny dataset's model extents (the runner reads model points from them)."""
    from sccn_train.tinybop import INFO

    for oid, mi in INFO.items():
        lo = [mi["min_x"], mi["min_y"], mi["min_z"]]
        hi = [lo[0] + mi["size_x"], lo[1] + mi["size_y"], lo[2] + mi["size_z"]]
        vs = [(hi[0] if i & 1 else lo[0], hi[1] if i & 2 else lo[1], hi[2] if i & 4 else lo[2]) for i in range(8)]
        faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6),
                 (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
        with open(os.path.join(root, "models", f"obj_{int(oid):06d}.ply"), "w") as f:
            f.write(f"ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\n"
                    f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
            f.writelines(f"{x} {y} {z}\n" for x, y, z in vs)
            f.writelines(f"3 {a} {b} {c}\n" for a, b, c in faces)


@pytest.mark.skipif(not os.access(curve.DEFAULT_SCCN, os.X_OK),
                    reason="target/release/sccn is not built (cargo build --release -p sccn-host)")
def test_both_nets_with_the_real_runner(tmp_path):
    """Both nets train in parallel; pose-bench, diagnose and eval of the real binary run on every
    checkpoint evaluated (the tiny data's poses are not real geometry: the numbers are only ranges)."""
    from sccn_train.tinybop import make_tiny_bop

    bop = str(tmp_path / "bop")
    make_tiny_bop(bop)
    write_box_meshes(bop)
    out = str(tmp_path / "c")
    rows = curve.run_curve(curve_args(bop, out, curve.DEFAULT_SCCN, 0.5, 0.25), log=lambda m: None)
    assert rows
    for r in rows:
        assert 0 <= r["cc_gt_add_mean"] <= 100 and r["cc_gt_crops"] > 0
        assert 0 <= r["seg_recall"] <= 100 and r["eval_add_mean"] is not None
        assert r["seg_epoch"] >= 1 and r["cc_epoch"] >= 1
        assert r["samples"] == r["seg_samples"] + r["cc_samples"]
        assert r["cpu_minutes"] >= r["seg_cpu_minutes"] and r["cpu_minutes"] >= r["cc_cpu_minutes"]
    ev = json.load(open(os.path.join(out, "eval", os.listdir(os.path.join(out, "eval"))[0], "pose_bench.json")))
    assert ev[0]["codes"] == "net"


def processes_naming(text: str) -> list:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/cmdline", "rb") as f:
                    if text.encode() in f.read():
                        out.append(int(d))
            except OSError:
                pass
    return out


def test_a_killed_curve_leaves_no_training_and_resumes(tiny_bop, tmp_path, stub_sccn):
    import subprocess
    import time

    out = str(tmp_path / "killed")
    argv = ["--name", "tiny", "--cpu-minutes", "0.12", "--eval-every-cpu-minutes", "0.04", "--bop", tiny_bop,
            "--objects", "1,2", "--out", out, "--sccn", stub_sccn, "--crops", "5", "--"] + TINY_NET + ["--only", "cc"]
    env = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(os.path.abspath(curve.__file__))))
    p = subprocess.Popen([sys.executable, "-m", "sccn_train.curve"] + argv, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ev_path = os.path.join(out, "checkpoints.jsonl")
    deadline = time.time() + 120
    while time.time() < deadline and len(curve.read_events(ev_path)) < 2:
        time.sleep(0.1)
    p.kill()  # SIGKILL: no clean-up in the curve process
    p.wait()
    before = curve.read_events(ev_path)
    assert len(before) >= 2
    deadline = time.time() + 10
    while time.time() < deadline and processes_naming(os.path.join(out, "runs")):
        time.sleep(0.1)
    assert processes_naming(os.path.join(out, "runs")) == []  # the training died with its curve
    rows = curve.run_curve(curve.parse_args(argv), log=lambda m: None)
    after = curve.read_events(ev_path)
    assert after[:len(before)] == before and len(after) > len(before)
    assert after[len(before)]["cpu_s"] > before[-1]["cpu_s"]
    assert after[-1]["cpu_s"] >= 0.12 * 60 and all(e["cpu_s"] < 0.12 * 60 for e in after[:-1])
    assert rows and rows[-1]["cpu_minutes"] == pytest.approx(after[-1]["cpu_s"] / 60, abs=1e-3)


def test_axis_ends():
    assert [curve.nice_max(v) for v in (0.0, 1.0, 10.19, 56000, 7.9)] == pytest.approx([1.0, 1.0, 12.0, 60000, 8.0])
    assert curve.nice_max(0.15) == pytest.approx(0.15)

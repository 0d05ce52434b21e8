"""Learning curves: train one configuration for a fixed CPU budget and evaluate its checkpoints
along the way with the product's own path (target/release/sccn).

  python -m sccn_train.curve --name NAME --cpu-minutes M --eval-every-cpu-minutes K \\
      --bop DATA --objects IDS --out DIR -- <sccn_train training args>
  python -m sccn_train.curve compare --out cmp.png DIR_OR_CSV [DIR_OR_CSV ...]

The training runs as child processes (`python -m sccn_train --only seg|cc`, one per net, both in
parallel when the training args name no `--only`), each in its own session. CPU time is that of
the children's process trees (utime + stime of every process and thread in the session, read from
/proc, plus what exited children left in cutime / cstime; a child that exits is reaped with
wait4 and its rusage counted), never the evaluation's. At every checkpoint (a new line in a net's
`RUNS/{net}_log.jsonl`, written after its `*_last.pt`) the children are stopped with SIGSTOP and
their CPU time read; when it has passed the next multiple of K CPU-minutes the checkpoints are
exported to fp32 ONNX in a package and evaluated while the training stays stopped (the cores are not
shared), then the children go on with SIGCONT. At the first checkpoint at or over M CPU-minutes the
children are killed (the budget holds to within one epoch) and the last checkpoint is evaluated.

Evaluations (each a column group of DIR/curve.csv):
- cc net: `sccn pose-bench --codes net --stage spec` (ADD(-S) of the colour-code stage on
  ground-truth crops of --eval-split), mean over objects, median rotation error, poses found;
- seg net: `sccn diagnose` on one scene of --eval-split (pooled detection recall / precision
  against the visible boxes, false detections per frame);
- both nets trained: `sccn eval` end to end on one scene (mean ADD(-S)).
A single-net run still needs both files in its package: the other net is exported untrained
(seed 0, the training args' config), and the columns that depend on it are left empty.

Re-running the same command resumes: the children get `--resume`, the CPU count goes on from the
last recorded checkpoint (DIR/checkpoints.jsonl) and rows are appended to the same CSV. Work
after the last checkpoint of a stopped run is lost and not counted.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
DEFAULT_SCCN = os.path.join(REPO, "target", "release", "sccn")
NETS = ("seg", "cc")

#: The CSV's columns, in order (empty cells where a value does not apply).
COLUMNS = ("config", "cpu_minutes", "samples", "wall_minutes", "eval_seconds",
           "seg_epoch", "seg_samples", "seg_cpu_minutes", "cc_epoch", "cc_samples", "cc_cpu_minutes",
           "cc_gt_add_mean", "cc_gt_rot_median_deg", "cc_gt_poses", "cc_gt_crops",
           "seg_recall", "seg_recall_visib", "seg_precision", "seg_false_per_frame",
           "eval_add_mean")
#: Accuracy columns a plot draws (percent), with their legend names.
METRICS = {"cc_gt_add_mean": "cc ADD(-S) GT crops %", "seg_recall": "seg recall %",
           "seg_precision": "seg precision %", "eval_add_mean": "eval ADD(-S) %"}


class CurveError(RuntimeError):
    """A curve run that cannot go on (missing binary, failed training or evaluation, bad output)."""


# ---------------------------------------------------------------------------------------------
# CPU time of a process tree


def session_cpu_seconds(sid: int) -> float:
    """utime + stime + cutime + cstime of every live process of session `sid` (all its threads)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                s = f.read()
        except OSError:  # the process exited meanwhile
            continue
        fields = s[s.rfind(")") + 2:].split()
        if int(fields[3]) == sid:
            total += sum(int(v) for v in fields[11:15])
    return total / tick


def die_with_parent():
    """In the child before exec: SIGKILL when the curve process dies (Linux PR_SET_PDEATHSIG), so a
    killed curve leaves no training behind that would race a resumed one on the same checkpoints."""
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))


class Child:
    """One training child in its own session; its CPU time is the session's."""

    def __init__(self, net: str, cmd: list, env: dict, log_path: str):
        self.net = net
        self.log = open(log_path, "a")
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.log, stderr=subprocess.STDOUT,
                                     start_new_session=True, preexec_fn=die_with_parent)
        self.pid = self.proc.pid
        self.alive = True
        self.status = None
        self.last_cpu = 0.0
        self.exit_cpu = 0.0

    def cpu_seconds(self) -> float:
        """CPU seconds of the child's tree so far (the live session, or the exited child's rusage)."""
        if self.alive:
            self.last_cpu = max(self.last_cpu, session_cpu_seconds(self.pid))
            return self.last_cpu
        return max(self.last_cpu, self.exit_cpu)

    def poll(self) -> bool:
        """Reaps the child when it has exited (its rusage counts); True while it runs."""
        if not self.alive:
            return False
        self.last_cpu = max(self.last_cpu, session_cpu_seconds(self.pid))
        pid, status, ru = os.wait4(self.pid, os.WNOHANG)
        if pid == 0:
            return True
        self.alive, self.status = False, status
        self.exit_cpu = ru.ru_utime + ru.ru_stime
        self.proc.returncode = os.waitstatus_to_exitcode(status)
        self.log.close()
        return False

    def signal(self, sig):
        """Sends `sig` to the child's process group (SIGSTOP / SIGCONT around an evaluation)."""
        if self.alive:
            try:
                os.killpg(self.pid, sig)
            except ProcessLookupError:
                pass

    def kill(self):
        """Kills the child's session (it may be stopped) and reaps it."""
        if not self.alive:
            return
        self.signal(signal.SIGKILL)
        self.signal(signal.SIGCONT)
        while self.poll():
            time.sleep(0.05)


# ---------------------------------------------------------------------------------------------
# files of a run


def read_log(run_dir: str, net: str) -> list:
    """The epochs a net's training log holds (one JSON object per line)."""
    p = os.path.join(run_dir, f"{net}_log.jsonl")
    if not os.path.exists(p):
        return []
    out = []
    with open(p) as f:
        for line in f:
            line = line.strip()
            if line:
                out.append(json.loads(line))
    return out


def read_rows(csv_path: str) -> list:
    """The rows of a curve CSV, numbers as float (None for empty cells)."""
    if not os.path.exists(csv_path):
        return []
    rows = []
    with open(csv_path, newline="") as f:
        for r in csv.DictReader(f):
            rows.append({k: (None if v == "" else (v if k == "config" else float(v))) for k, v in r.items()})
    return rows


def append_row(csv_path: str, row: dict):
    """Appends one row (COLUMNS; a missing key is an empty cell), with the header when the file is new."""
    new = not os.path.exists(csv_path)
    with open(csv_path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        if new:
            w.writeheader()
        w.writerow({k: fmt_cell(row.get(k)) for k in COLUMNS})


def fmt_cell(v) -> str:
    """A CSV cell: empty for None or a non-finite float, floats to 4 decimals."""
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4f}".rstrip("0").rstrip(".") if math.isfinite(v) else ""
    return str(v)


def read_events(path: str) -> list:
    """The checkpoints a curve has seen (checkpoints.jsonl: CPU seconds, epochs, samples per net)."""
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


# ---------------------------------------------------------------------------------------------
# export of the checkpoints into a package the runner loads


class Exporter:
    """Exports a run's latest checkpoints (fp32 ONNX, no int8) with a manifest into a directory.
    The net without a checkpoint is exported untrained (seed 0) so the package loads."""

    def __init__(self, train_args):
        from .bop import BopDataset, read_rgb
        from .cli import model_cfgs, obj_list

        self.a = train_args
        self.objs = obj_list(train_args)
        self.ds = BopDataset(train_args.bop, train_args.split, self.objs, train_args.max_frames)
        H, W = read_rgb(self.ds.frames[0].rgb_path).shape[:2]
        self.size = (W, H)
        self.cfgs = dict(zip(NETS, model_cfgs(train_args, len(self.objs))))

    def export(self, run_dir: str, out: str) -> dict:
        """Writes OUT/{seg,cc}.onnx and manifest.json; returns {net: trained (bool)}."""
        import torch

        from .export import export_onnx
        from .nets import build_from_config
        from .package import manifest, write_manifest
        from .train import load_checkpoint, model_from_checkpoint

        a, d = self.a, self.a.downscale
        W, H = self.size
        n_cls = len(self.objs) + 1
        cks = {n: load_checkpoint(run_dir, n) for n in NETS}
        cfgs = {n: (cks[n]["config"] if cks[n] is not None else self.cfgs[n]) for n in NETS}
        shapes = {"seg": ((1, 4, H // d, W // d), (1, n_cls, H // d, W // d)),
                  "cc": ((1, cfgs["cc"]["in_channels"], a.crop, a.crop), (1, 6, a.crop, a.crop))}
        os.makedirs(out, exist_ok=True)
        for n in NETS:
            if cks[n] is not None:
                m = model_from_checkpoint(cks[n])
            else:
                torch.manual_seed(0)
                m = build_from_config(cfgs[n]).eval()
            export_onnx(m, shapes[n][0], os.path.join(out, f"{n}.onnx"))
        trained_cc = cks["cc"].get("extra", {}).get("colorcode") if cks["cc"] is not None else None
        m = manifest(os.path.basename(os.path.normpath(out)), self.ds, self.objs, shapes["seg"][0], shapes["seg"][1],
                     shapes["cc"][0], shapes["cc"][1], a.crop, d, self.size, a.cc_mode, int8=False,
                     trained_colorcode=trained_cc, max_instances=a.max_instances_per_object, net_configs=cfgs)
        write_manifest(out, m)
        return {n: cks[n] is not None for n in NETS}


# ---------------------------------------------------------------------------------------------
# evaluation with the runner


def run_tool(cmd: list, log_path: str):
    """Runs a runner command with its output in `log_path`; a failure is a CurveError with the log's tail."""
    with open(log_path, "w") as f:
        f.write(" ".join(cmd) + "\n")
        f.flush()
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        with open(log_path) as f:
            tail = f.read()[-2000:]
        raise CurveError(f"{' '.join(cmd[:2])} failed (rc {r.returncode}), log {log_path}:\n{tail}")


def pose_bench_metrics(json_path: str) -> dict:
    """The colour-code columns from `sccn pose-bench --json` (its one row: codes net, stage spec)."""
    with open(json_path) as f:
        rows = json.load(f)
    if not rows:
        raise CurveError(f"{json_path}: no rows")
    r = rows[0]
    rot = r["rotation_deg"][1]
    return {"cc_gt_add_mean": float(r["mean_percent"]),
            "cc_gt_rot_median_deg": float(rot) if rot is not None else None,
            "cc_gt_poses": int(r["poses"]), "cc_gt_crops": int(sum(r["crops"].values()))}


def diagnose_metrics(md_path: str) -> dict:
    """The pooled detection columns of the first scene from `sccn diagnose --out` (its `all` row:
    targets, recall, recall visib>=V, precision, false / frame, GT-box ADD(-S), ADD(-S))."""
    with open(md_path) as f:
        text = f.read()
    for line in text.splitlines():
        if line.startswith("| all |"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")][2:]
            num = [None if c == "-" else float(c) for c in cells[:7]]
            return {"seg_recall": num[1], "seg_recall_visib": num[2], "seg_precision": num[3],
                    "seg_false_per_frame": num[4]}
    raise CurveError(f"{md_path}: no `| all |` row")


MEAN_LINE = re.compile(r"^mean\s+(-?[0-9.]+)", re.M)


def eval_metrics(txt_path: str) -> dict:
    """Mean ADD(-S) from `sccn eval`'s table (its `mean` line)."""
    with open(txt_path) as f:
        m = MEAN_LINE.search(f.read())
    if m is None:
        raise CurveError(f"{txt_path}: no `mean` line")
    return {"eval_add_mean": float(m.group(1))}


def first_scene(bop: str, split: str) -> str:
    """The first scene directory name of a split."""
    d = os.path.join(bop, split)
    scenes = sorted(s for s in os.listdir(d) if os.path.isdir(os.path.join(d, s))) if os.path.isdir(d) else []
    if not scenes:
        raise CurveError(f"no scenes in {d}")
    return scenes[0]


def evaluate(c, exporter: Exporter, run_dir: str, out: str) -> dict:
    """Exports the checkpoints into OUT and runs the evaluations that apply; returns the metrics."""
    trained = exporter.export(run_dir, out)
    bop, split, sccn = c.eval_bop or c.bop, c.eval_split, c.sccn
    base = [sccn, "--threads", str(c.eval_threads)]
    metrics = {}
    if trained["cc"]:
        j = os.path.join(out, "pose_bench.json")
        run_tool(base + ["pose-bench", "--model", out, "--precision", "fp32", "--bop", bop, "--split", split,
                         "--crops", str(c.crops), "--codes", "net", "--stage", "spec", "--json", j],
                 os.path.join(out, "pose_bench.log"))
        metrics.update(pose_bench_metrics(j))
    scene = c.eval_scene or first_scene(bop, split)
    if trained["seg"]:
        md = os.path.join(out, "diagnose.md")
        run_tool(base + ["diagnose", "--model", out, "--precision", "fp32", "--scene",
                         os.path.join(bop, split, scene), "--limit", str(c.eval_frames), "--out", md],
                 os.path.join(out, "diagnose.log"))
        metrics.update(diagnose_metrics(md))
    if trained["seg"] and trained["cc"] and not c.no_eval_e2e:
        txt = os.path.join(out, "eval.txt")
        run_tool(base + ["eval", "--model", out, "--precision", "fp32", "--bop", bop, "--split", split,
                         "--scene", str(int(scene)), "--limit", str(c.eval_frames)], txt)
        metrics.update(eval_metrics(txt))
    if not c.keep_onnx:
        for n in NETS:
            p = os.path.join(out, f"{n}.onnx")
            if os.path.exists(p):
                os.remove(p)
    return metrics


# ---------------------------------------------------------------------------------------------
# the run


def parse_args(argv):
    """The curve's own options (before `--`) and the training's arguments (after it, in `train_args`)."""
    if "--" in argv:
        k = argv.index("--")
        own, train = argv[:k], argv[k + 1:]
    else:
        own, train = argv, []
    p = argparse.ArgumentParser(prog="python -m sccn_train.curve", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--name", required=True, help="configuration name (the CSV's `config` column, the legend)")
    p.add_argument("--cpu-minutes", type=float, required=True, help="training budget in CPU-minutes (all nets)")
    p.add_argument("--eval-every-cpu-minutes", type=float, required=True,
                   help="evaluate at the first checkpoint past every multiple of this")
    p.add_argument("--bop", required=True, help="training dataset (passed to the training as --bop)")
    p.add_argument("--objects", required=True, help="object ids (passed to the training as --objects)")
    p.add_argument("--out", required=True, help="the configuration's directory: runs/, eval/, curve.csv/.png/.md")
    p.add_argument("--eval-bop", default=None, help="dataset of the evaluation split (default --bop)")
    p.add_argument("--eval-split", default="test_synth", help="evaluation split (default test_synth)")
    p.add_argument("--eval-scene", default=None, help="scene of diagnose / eval (default: the split's first)")
    p.add_argument("--crops", type=int, default=200, help="pose-bench ground-truth crops (default 200)")
    p.add_argument("--eval-frames", type=int, default=50, help="frames of diagnose / eval (default 50; 0 = all)")
    p.add_argument("--eval-threads", type=int, default=1, help="the runner's --threads (default 1)")
    p.add_argument("--no-eval-e2e", action="store_true", help="no `sccn eval` when both nets are trained")
    p.add_argument("--keep-onnx", action="store_true", help="keep each evaluation's ONNX files")
    p.add_argument("--sccn", default=DEFAULT_SCCN, help="the runner binary (default target/release/sccn)")
    p.add_argument("--threads", type=int, default=1, help="torch threads per training process (default 1)")
    p.add_argument("--poll", type=float, default=0.25, help="seconds between checks of the logs (default 0.25)")
    c = p.parse_args(own)
    if c.cpu_minutes <= 0 or c.eval_every_cpu_minutes <= 0:
        p.error("--cpu-minutes and --eval-every-cpu-minutes must be > 0")
    c.train_args = train
    return c


def training_namespace(c, run_dir: str, pkg_dir: str):
    """The training's arguments as sccn_train parses them (the curve's data first; the args after `--` win)."""
    from .cli import parse_args as train_parse

    return train_parse(training_argv(c, run_dir, pkg_dir))


def training_argv(c, run_dir: str, pkg_dir: str) -> list:
    """`python -m sccn_train` arguments of the children (the run's directories, `--resume` always)."""
    return ["--bop", c.bop, "--objects", c.objects, "--out", pkg_dir, "--runs", run_dir,
            "--epochs", "1000000", "--threads", str(c.threads)] + c.train_args + ["--resume"]


def run_curve(c, log=print) -> list:
    """Runs (or resumes) a curve; returns its rows."""
    if not os.path.isfile(c.sccn) or not os.access(c.sccn, os.X_OK):
        raise CurveError(f"no runner binary at {c.sccn} (cargo build --release -p sccn-host, or --sccn PATH)")
    os.makedirs(c.out, exist_ok=True)
    run_dir, pkg_dir = os.path.join(c.out, "runs"), os.path.join(c.out, "pkg")
    csv_path, ev_path = os.path.join(c.out, "curve.csv"), os.path.join(c.out, "checkpoints.jsonl")
    ta = training_namespace(c, run_dir, pkg_dir)
    nets = [ta.only] if ta.only else list(NETS)
    if ta.export_only:
        raise CurveError("--export-only is not a training")
    rows, events = read_rows(csv_path), read_events(ev_path)
    budget, every = 60.0 * c.cpu_minutes, 60.0 * c.eval_every_cpu_minutes
    last = events[-1] if events else {"cpu_s": 0.0, "net_cpu_s": {}, "wall_s": 0.0}
    offset, net_offset, wall0 = last["cpu_s"], dict(last["net_cpu_s"]), last["wall_s"]
    exporter = Exporter(ta)

    def eval_row(ev: dict) -> dict:
        t0 = time.time()
        tag = f"cpu{ev['cpu_s'] / 60:08.3f}"
        metrics = evaluate(c, exporter, run_dir, os.path.join(c.out, "eval", tag))
        row = {"config": c.name, "cpu_minutes": ev["cpu_s"] / 60, "wall_minutes": ev["wall_s"] / 60,
               "eval_seconds": time.time() - t0,
               "samples": sum(ev["samples"].get(n, 0) for n in NETS), **metrics}
        for n in NETS:
            if n in ev["epochs"]:
                row[f"{n}_epoch"] = ev["epochs"][n]
                row[f"{n}_samples"] = ev["samples"][n]
                row[f"{n}_cpu_minutes"] = ev["net_cpu_s"].get(n, 0.0) / 60
        append_row(csv_path, row)
        rows.append(read_rows(csv_path)[-1])
        log(f"[curve {c.name}] {row['cpu_minutes']:.2f} CPU-min, {row['samples']} samples: "
            + ", ".join(f"{k} {fmt_cell(v)}" for k, v in metrics.items()) + f" (eval {row['eval_seconds']:.0f} s)")
        return row

    def evaluated(ev) -> bool:
        return bool(rows) and abs(rows[-1]["cpu_minutes"] - ev["cpu_s"] / 60) < 1e-3

    if last["cpu_s"] >= budget:
        log(f"[curve {c.name}] budget of {c.cpu_minutes} CPU-min already spent ({last['cpu_s'] / 60:.2f})")
        if events and not evaluated(last):
            eval_row(last)
        write_outputs(c.out, rows)
        return rows
    next_eval = every * (math.floor((rows[-1]["cpu_minutes"] * 60 if rows else 0.0) / every + 1e-9) + 1)
    seen = {n: len(read_log(run_dir, n)) for n in nets}
    env = dict(os.environ, OMP_NUM_THREADS=str(c.threads), MKL_NUM_THREADS=str(c.threads))
    # the children run `-m sccn_train` from any working directory: the package's parent on their path
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)
    base = [sys.executable, "-m", "sccn_train"] + training_argv(c, run_dir, pkg_dir)
    os.makedirs(run_dir, exist_ok=True)
    children = {n: Child(n, base + ["--only", n], env, os.path.join(c.out, f"train_{n}.log")) for n in nets}
    t_start = time.time()
    last_event = None
    try:
        while True:
            time.sleep(c.poll)
            running = [n for n, ch in children.items() if ch.poll()]
            for n, ch in children.items():
                if not ch.alive and ch.proc.returncode != 0:
                    raise CurveError(f"training of {n} failed (rc {ch.proc.returncode}): "
                                     f"{os.path.join(c.out, f'train_{n}.log')}")
            logs = {n: read_log(run_dir, n) for n in nets}
            new = [n for n in nets if len(logs[n]) > seen[n]]
            if not new and running:
                continue
            for ch in children.values():
                ch.signal(signal.SIGSTOP)
            logs = {n: read_log(run_dir, n) for n in nets}
            if new or (not running and any(len(logs[n]) > seen[n] for n in nets)):
                net_cpu = {n: net_offset.get(n, 0.0) + children[n].cpu_seconds() for n in nets}
                ev = {"cpu_s": offset + sum(ch.cpu_seconds() for ch in children.values()), "net_cpu_s": net_cpu,
                      "wall_s": wall0 + time.time() - t_start,
                      "epochs": {n: len(logs[n]) for n in nets},
                      "samples": {n: int(sum(r.get("samples", 0) for r in logs[n])) for n in nets},
                      "new": [n for n in nets if len(logs[n]) > seen[n]]}
                seen = {n: len(logs[n]) for n in nets}
                with open(ev_path, "a") as f:
                    f.write(json.dumps(ev) + "\n")
                last_event = ev
                if ev["cpu_s"] >= budget:
                    log(f"[curve {c.name}] budget reached at {ev['cpu_s'] / 60:.2f} CPU-min: stopping the training")
                    for ch in children.values():
                        ch.kill()
                    eval_row(ev)
                    break
                if ev["cpu_s"] >= next_eval:
                    eval_row(ev)
                    next_eval = every * (math.floor(ev["cpu_s"] / every + 1e-9) + 1)
            if not running:
                log(f"[curve {c.name}] the training ended before the budget (its --*epochs)")
                if last_event is not None and not evaluated(last_event):
                    eval_row(last_event)
                break
            for ch in children.values():
                ch.signal(signal.SIGCONT)
    finally:
        for ch in children.values():
            ch.kill()
    write_outputs(c.out, rows)
    return rows


# ---------------------------------------------------------------------------------------------
# outputs: markdown rows and the plot


def markdown(rows: list) -> str:
    """A table block (header + one row per evaluation) for training/README.md."""
    head = ("| config | CPU-min | samples | cc GT-crop ADD(-S) % | cc rot median deg | seg recall % | "
            "seg precision % | eval ADD(-S) % | eval s |")
    lines = [head, "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        def f(k, p=1):
            v = r.get(k)
            return "" if v is None else f"{v:.{p}f}"
        lines.append(f"| {r['config']} | {f('cpu_minutes', 2)} | {f('samples', 0)} | {f('cc_gt_add_mean')} | "
                     f"{f('cc_gt_rot_median_deg')} | {f('seg_recall')} | {f('seg_precision')} | "
                     f"{f('eval_add_mean')} | {f('eval_seconds', 0)} |")
    return "\n".join(lines) + "\n"


def write_outputs(out_dir: str, rows: list):
    """curve.md and curve.png of a configuration's rows."""
    with open(os.path.join(out_dir, "curve.md"), "w") as f:
        f.write(markdown(rows))
    if rows:
        plot([(rows[0]["config"], rows)], os.path.join(out_dir, "curve.png"))


PALETTE = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (255, 127, 14), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
MARKERS = ("circle", "square", "triangle", "diamond")


def nice_max(v: float) -> float:
    """The axis end: the smallest 1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8 x 10^k at or above v."""
    if v <= 0:
        return 1.0
    e = 10 ** math.floor(math.log10(v))
    for m in (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10):
        if v <= m * e:
            return m * e
    return 10 * e


def plot(series: list, png: str, width: int = 1500, height: int = 520):
    """Accuracy (the percent columns of METRICS) against CPU-minutes and against samples, and the cc
    net's median rotation error on the ground-truth crops against CPU-minutes (it moves long before
    ADD(-S) does); one colour per configuration, one marker per metric; Pillow only."""
    from PIL import Image, ImageDraw, ImageFont

    img = Image.new("RGB", (width, height), "white")
    dr = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    metrics = [m for m in METRICS if any(r.get(m) is not None for _, rows in series for r in rows)]
    legend_h = 16 * max(1, len(series) * max(1, len(metrics)))
    top, bottom = 30, height - 50 - min(legend_h, height // 3)
    panels = (("cpu_minutes", "CPU-minutes (training)", metrics, 100.0, "accuracy %"),
              ("samples", "training samples", metrics, 100.0, "accuracy %"),
              ("cpu_minutes", "CPU-minutes (training)", ["cc_gt_rot_median_deg"], 180.0, "cc rotation error median deg"))
    pw = (width - 80) // len(panels)
    for pi, (xk, xlabel, ys, ymax, ylabel) in enumerate(panels):
        left = 60 + pi * (pw + 20)
        right = left + pw - 40
        xmax = nice_max(max([r.get(xk) or 0.0 for _, rows in series for r in rows] + [0.0]))
        dr.rectangle([left, top, right, bottom], outline="black")
        ny = 6 if ymax == 180.0 else 5
        for k in range(ny + 1):
            y = bottom - (bottom - top) * k / ny
            dr.line([left, y, right, y], fill=(225, 225, 225))
            dr.text((left - 28, y - 6), f"{ymax * k / ny:g}", fill="black", font=font)
        for k in range(6):
            x = left + (right - left) * k / 5
            dr.text((x - 12, bottom + 4), f"{xmax * k / 5:g}", fill="black", font=font)
        dr.text(((left + right) // 2 - 50, bottom + 20), xlabel, fill="black", font=font)
        dr.text((left, top - 18), f"{ylabel} vs {xlabel}", fill="black", font=font)
        for si, (_, rows) in enumerate(series):
            col = PALETTE[si % len(PALETTE)]
            for m in ys:
                mk = MARKERS[metrics.index(m) % len(MARKERS)] if m in metrics else "circle"
                pts = [(left + (right - left) * (r.get(xk) or 0.0) / xmax,
                        bottom - (bottom - top) * min(r[m], ymax) / ymax) for r in rows if r.get(m) is not None]
                if len(pts) > 1:
                    dr.line(pts, fill=col, width=2)
                for x, y in pts:
                    marker(dr, mk, x, y, col)
    y = height - 20 - min(legend_h, height // 3)
    for si, (name, _) in enumerate(series):
        for mi, m in enumerate(metrics):
            col = PALETTE[si % len(PALETTE)]
            marker(dr, MARKERS[mi % len(MARKERS)], 70, y + 6, col)
            dr.text((82, y), f"{name}: {METRICS[m]}", fill=col, font=font)
            y += 16
    img.save(png, format="PNG")
    return png


def marker(dr, kind: str, x: float, y: float, col, r: float = 4):
    """A filled circle, square, triangle or diamond at (x, y)."""
    if kind == "circle":
        dr.ellipse([x - r, y - r, x + r, y + r], fill=col)
    elif kind == "square":
        dr.rectangle([x - r, y - r, x + r, y + r], fill=col)
    elif kind == "triangle":
        dr.polygon([(x, y - r), (x - r, y + r), (x + r, y + r)], fill=col)
    else:
        dr.polygon([(x, y - r), (x + r, y), (x, y + r), (x - r, y)], fill=col)


def compare_main(argv) -> int:
    """`compare`: several configurations' CSVs in one plot (and optionally one markdown table)."""
    p = argparse.ArgumentParser(prog="python -m sccn_train.curve compare",
                                description="Plot several configurations' curves into one PNG")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--markdown", default=None, help="also write all rows as one markdown table here")
    p.add_argument("curves", nargs="+", help="curve directories (their curve.csv) or CSV files")
    a = p.parse_args(argv)
    series = []
    for s in a.curves:
        path = os.path.join(s, "curve.csv") if os.path.isdir(s) else s
        rows = read_rows(path)
        if not rows:
            raise CurveError(f"{path}: no rows")
        series.append((rows[0]["config"], rows))
    plot(series, a.out)
    if a.markdown:
        with open(a.markdown, "w") as f:
            f.write(markdown([r for _, rows in series for r in rows]))
    print(f"wrote {a.out} ({len(series)} configurations)")
    return 0


def main(argv=None) -> int:
    """`python -m sccn_train.curve` (or `... curve compare`)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "compare":
        return compare_main(argv[1:])
    c = parse_args(argv)
    # SIGTERM ends the run as Ctrl-C does: the children are killed, the checkpoints stay
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    rows = run_curve(c)
    print(markdown(rows), end="")
    print(f"wrote {os.path.join(c.out, 'curve.csv')}, curve.png, curve.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())

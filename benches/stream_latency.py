#!/usr/bin/env python3
"""Latency of `sccn stream --dir --follow` as a camera writer sees it.

A writer thread plays a camera: every 1/RATE s it writes the image into a staging directory and
renames it into the watched directory (what stream mode tells writers to do). A reader thread
timestamps each JSON line the stream prints. Latency = line time - the time the writer began to
hand the frame on: the file's write and rename, the stream's wait for the directory (inotify or
polling), the frame's load and pipeline, and the write of the line. Prints one table row per run; run it with `--watch notify` and `--watch poll` to compare.
With `--pipe` (a .ppm image) the frames go to the stream's stdin instead (`--ppm-stdin`, no
files): the frame's trip through the pipe replaces the file's write, rename and wait.

    python3 benches/stream_latency.py --sccn target/release/sccn --model models/lmo \
        --image fixtures/lmo-sample/rgb/000038.png --camera fixtures/lmo-sample/camera.json \
        --frames 300 --rate 30 --watch notify -- --objects 1

Arguments after `--` go to `sccn stream` (e.g. `--objects 1`, `--latest`, `--pin-cpus 1`).
Standard library only.
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time


def percentile(sorted_values, q):
    if not sorted_values:
        return float("nan")
    i = min(len(sorted_values) - 1, max(0, round(q * (len(sorted_values) - 1))))
    return sorted_values[i]


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sccn", default="target/release/sccn")
    p.add_argument("--model", required=True)
    p.add_argument("--image", required=True)
    p.add_argument("--camera")
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--rate", type=float, default=30.0, help="frames per second written")
    p.add_argument("--watch", choices=["notify", "poll"], default="notify")
    p.add_argument("--poll-ms", type=int, default=20)
    p.add_argument("--ready-timeout", type=float, default=120.0, help="s to wait for `ready`")
    p.add_argument("--pipe", action="store_true",
                   help="write the frames to the stream's stdin (--ppm-stdin; a .ppm --image)")
    p.add_argument("extra", nargs="*", help="more `sccn stream` arguments (after --)")
    a = p.parse_args()
    if a.frames < 1 or not a.rate > 0:
        sys.exit("--frames must be >= 1 and --rate > 0")

    with open(a.image, "rb") as f:
        data = f.read()
    ext = os.path.splitext(a.image)[1] or ".png"
    root = tempfile.mkdtemp(prefix="sccn-stream-latency-")
    watched = os.path.join(root, "frames")
    staging = os.path.join(root, "staging")
    os.makedirs(watched)
    os.makedirs(staging)
    if a.pipe and ext.lower() != ".ppm":
        sys.exit("--pipe writes PPM frames: give a .ppm --image")
    if a.pipe:
        cmd = [a.sccn, "--threads", "1", "stream", "--model", a.model, "--ppm-stdin",
               "--warm-up", "5"]
    else:
        cmd = [a.sccn, "--threads", "1", "stream", "--model", a.model, "--dir", watched,
               "--follow", "--watch", a.watch, "--poll-ms", str(a.poll_ms), "--warm-up", "5"]
    if a.camera:
        cmd += ["--camera", a.camera]
    cmd += a.extra
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE if a.pipe else subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
    ready = threading.Event()
    errors = []

    def read_stderr():
        for line in proc.stderr:
            if "stream: ready" in line:
                ready.set()
            errors.append(line.rstrip())

    seen = {}
    done = threading.Event()

    def read_stdout():
        for line in proc.stdout:
            t = time.monotonic()
            try:
                v = json.loads(line)
            except json.JSONDecodeError:
                continue
            name = os.path.basename(v.get("image", ""))
            seen[name] = (t, v)
            if len(seen) >= a.frames:
                done.set()

    threading.Thread(target=read_stderr, daemon=True).start()
    threading.Thread(target=read_stdout, daemon=True).start()
    try:
        if not ready.wait(a.ready_timeout):
            sys.exit("the stream did not get ready:\n" + "\n".join(errors))
        renamed = {}
        t0 = time.monotonic() + 0.1
        for i in range(a.frames):
            release = t0 + i / a.rate
            now = time.monotonic()
            if release > now:
                time.sleep(release - now)
            # The frame is in the camera's memory now: the clock starts before it is handed on.
            t_in = time.monotonic()
            if a.pipe:
                proc.stdin.buffer.write(data)
                proc.stdin.buffer.flush()
                renamed[f"stdin:{i}"] = t_in
                continue
            name = f"{i:06d}{ext}"
            tmp = os.path.join(staging, name)
            with open(tmp, "wb") as f:
                f.write(data)
            os.rename(tmp, os.path.join(watched, name))
            renamed[name] = t_in
        done.wait(10.0)
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(root, ignore_errors=True)

    lat, service, skipped, failed = [], [], 0, 0
    for name, t_in in renamed.items():
        if name not in seen:
            continue
        t_out, v = seen[name]
        if "skipped" in v:
            skipped += 1
            continue
        if "error" in v:
            failed += 1
            continue
        lat.append((t_out - t_in) * 1e3)
        if isinstance(v.get("total_ms"), (int, float)):
            service.append(v["total_ms"])
    missing = len(renamed) - len(seen.keys() & renamed.keys())
    lat.sort()
    service.sort()
    extra = " ".join(a.extra)
    print(f"| frame file | watch | extra | frames run / skipped / failed / missing |"
          f" latency p50 / p99 / max ms | max / p50 | pipeline p50 ms | latency - pipeline p50 ms |")
    print("|---|---|---|---|---|---|---|---|")
    p50 = percentile(lat, 0.5)
    s50 = statistics.median(service) if service else float("nan")
    print(f"| {ext.lstrip('.')} | {'stdin pipe' if a.pipe else a.watch} | {extra} | {len(lat)} / {skipped} / {failed} / {missing} | "
          f"{p50:.2f} / {percentile(lat, 0.99):.2f} / {lat[-1] if lat else float('nan'):.2f} | "
          f"{(lat[-1] / p50) if lat else float('nan'):.2f} | {s50:.2f} | {p50 - s50:.2f} |")
    if missing or failed:
        sys.exit(f"{missing} frames got no line, {failed} failed")


if __name__ == "__main__":
    main()

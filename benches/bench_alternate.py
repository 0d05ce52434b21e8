"""Alternating `sccn bench` rounds over several (binary, package) entries, so that the machine's slow
and fast phases fall on every entry alike: per entry and round, the p50 and the minimum over the
frames of the segmentation net, the colour-code net (all detections of a frame) and the whole frame.

    python3 benches/bench_alternate.py ROUNDS FRAMES fp32|int8 LABEL=BINARY:PACKAGE[@OBJECTS] ...
    python3 benches/bench_alternate.py 3 100 fp32 shipped=target/release/sccn:models/lmo \\
        lite_cc=target/release/sccn:/work/data/speed/lite_cc
"""
import csv
import os
import re
import subprocess
import sys
import tempfile

IMAGE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures", "lmo-sample", "rgb", "000038.png")


def stage(rows, key):
    v = sorted(float(r[key]) for r in rows if r.get(key))
    return f"{v[len(v) // 2]:6.2f} / {v[0]:6.2f}" if v else "     - /      -"


def main(argv):
    if len(argv) < 4:
        print(__doc__)
        return 2
    rounds, frames, precision = int(argv[0]), int(argv[1]), argv[2]
    entries = [e.split("=", 1) for e in argv[3:]]
    with tempfile.TemporaryDirectory() as d:
        csv_path = os.path.join(d, "frames.csv")
        for r in range(1, rounds + 1):
            for label, spec in entries:
                binary, pkg = spec.split(":", 1)
                extra = []
                if "@" in pkg:
                    pkg, objs = pkg.split("@", 1)
                    extra = ["--objects", objs]
                out = subprocess.run([binary, "--threads", "1", "bench", "--model", pkg, "--image", IMAGE, "--frames",
                                      str(frames), "--precision", precision, "--frames-csv", csv_path] + extra,
                                     capture_output=True, text=True)
                if out.returncode != 0:
                    print(f"round {r} {label}: failed: {out.stderr.strip()[-300:]}", flush=True)
                    continue
                det = re.search(r"(\d+) detections per frame", out.stdout + out.stderr)
                with open(csv_path) as f:
                    rows = list(csv.DictReader(f))
                print(f"round {r} {precision} {label:22s} det {det.group(1) if det else '?'}: "
                      f"seg_net {stage(rows, 'seg_net_ms')}  cc_net {stage(rows, 'cc_net_ms')}  "
                      f"total {stage(rows, 'total_ms')} (p50 / min ms)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

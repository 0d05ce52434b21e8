"""The Python module `sccn` against the `sccn` CLI: the sample frame's poses bit for bit, the
error cases as `sccn.Error` subclasses with the CLI's messages, the GIL released while a frame
runs. Needs the module installed (bindings/python/build.sh) and the CLI binary: $SCCN_BIN, else
target/debug/sccn or target/release/sccn (the newer)."""

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import sccn

ROOT = Path(__file__).resolve().parents[3]
MODEL = ROOT / "models/lmo"
FRAME = ROOT / "fixtures/lmo-sample/rgb/000038.png"
CAMERA = ROOT / "fixtures/lmo-sample/camera.json"


def sccn_bin() -> Path:
    env = os.environ.get("SCCN_BIN")
    if env:
        assert Path(env).is_file(), f"SCCN_BIN={env} does not exist"
        return Path(env)
    found = [p for p in (ROOT / "target/debug/sccn", ROOT / "target/release/sccn") if p.is_file()]
    if not found:
        pytest.skip("no sccn binary: cargo build -p sccn-host, or set SCCN_BIN")
    return max(found, key=lambda p: p.stat().st_mtime)


def cli(*args, check=True):
    return subprocess.run([str(sccn_bin()), *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, check=check)


def cli_report(tmp_path, *flags):
    out = tmp_path / "cli.json"
    cli("estimate", "--model", MODEL, "--image", FRAME, "--camera", CAMERA, "--json", out, *flags)
    return json.loads(out.read_text())[0]


def rgb_frame():
    return np.asarray(Image.open(FRAME).convert("RGB"))


@pytest.fixture(scope="module")
def est():
    return sccn.Estimator(MODEL, camera=CAMERA)


def flat(report):
    """The CLI's report as the module's entries (tuples of plain values)."""
    out = []
    for o in report["objects"]:
        head = (o["obj_id"], o["name"], o["present"])
        if not o["present"]:
            out.append(head + (None,) * 8)
        for p in o["poses"]:
            out.append(head + (p["R"], p["t"], p["score"], p["inliers"], p["points"],
                               p["rms_px"], tuple(p["box_xywh"]), None))
        for f in o["failed"]:
            out.append(head + (None, None, None, None, f["points"], None, tuple(f["box_xywh"]),
                               f["reason"]))
    return out


def entries(results):
    return [(r.obj_id, r.name, r.present,
             None if r.R is None else r.R.ravel().tolist(),
             None if r.t is None else r.t.tolist(),
             r.score, r.inliers, r.points, r.rms_px, r.box, r.reason) for r in results]


def test_sample_frame_poses_are_the_clis_bits(est, tmp_path):
    want = flat(cli_report(tmp_path))
    got = entries(est.estimate(rgb_frame()))
    assert any(e[3] is not None for e in want), "the sample frame gives poses"
    # json floats are the shortest exact decimal: == on the parsed floats is == on the bits.
    assert got == want
    r = [r for r in est.estimate(rgb_frame()) if r.R is not None][0]
    assert r.R.shape == (3, 3) and r.R.dtype == np.float64
    assert r.t.shape == (3,) and r.t.dtype == np.float64
    assert set(r.timings) >= {"total"} and all(v >= 0 for v in r.timings.values())


def test_objects_subset_is_the_clis(tmp_path):
    want = flat(cli_report(tmp_path, "--objects", "1,5"))
    got = entries(sccn.Estimator(MODEL, camera=CAMERA, objects=[1, 5]).estimate(rgb_frame()))
    assert [e[0] for e in want] == [1, 5]
    assert got == want


def test_non_contiguous_frames_give_the_same_poses(est):
    rgb = rgb_frame()
    want = entries(est.estimate(rgb))
    bgr = np.ascontiguousarray(rgb[..., ::-1])
    assert not bgr[..., ::-1].flags["C_CONTIGUOUS"]
    assert entries(est.estimate(bgr[..., ::-1])) == want
    wide = np.zeros((rgb.shape[0], 2 * rgb.shape[1], 3), np.uint8)
    wide[:, ::2] = rgb
    assert entries(est.estimate(wide[:, ::2])) == want
    frozen = rgb.copy()
    frozen.flags.writeable = False
    assert entries(est.estimate(frozen)) == want


def test_camera_as_k_is_the_camera_file(est):
    k = json.loads(CAMERA.read_text())
    K = [[k["fx"], 0, k["cx"]], [0, k["fy"], k["cy"]], [0, 0, 1]]
    by_k = sccn.Estimator(MODEL, camera=np.array(K))
    assert np.array_equal(by_k.camera, est.camera)
    assert entries(by_k.estimate(rgb_frame())) == entries(est.estimate(rgb_frame()))


def cli_error(*args):
    o = cli(*args, check=False)
    assert o.returncode == 1, o
    return o.stderr


def test_image_errors(est, tmp_path):
    rgb = rgb_frame()
    with pytest.raises(sccn.ImageError, match="dtype is float32"):
        est.estimate(rgb.astype(np.float32))
    with pytest.raises(sccn.ImageError, match=r"shape is \[480, 640\]"):
        est.estimate(rgb[..., 0])
    with pytest.raises(sccn.ImageError, match=r"shape is \[480, 640, 4\]"):
        est.estimate(np.zeros((480, 640, 4), np.uint8))
    with pytest.raises(sccn.ImageError, match="numpy array"):
        est.estimate(rgb.tolist())
    small = np.ascontiguousarray(rgb[:240, :320])
    with pytest.raises(sccn.ImageError) as e:
        est.estimate(small)
    assert issubclass(sccn.ImageError, sccn.Error)
    png = tmp_path / "small.png"
    Image.fromarray(small).save(png)
    err = cli_error("estimate", "--model", MODEL, "--image", png)
    assert str(e.value) == "image is 320x240, package lmo expects 640x480"
    assert str(e.value) in err
    # The estimator still works after the errors.
    assert entries(est.estimate(rgb)) == entries(est.estimate(rgb))


def test_package_errors_are_the_clis(tmp_path):
    missing = tmp_path / "no-package"
    with pytest.raises(sccn.PackageError) as e:
        sccn.Estimator(missing)
    assert str(missing / "manifest.json") in str(e.value)
    assert f"error: {e.value}" in cli_error("estimate", "--model", missing, "--image", FRAME)
    with pytest.raises(sccn.PackageError):
        sccn.Package(missing)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "manifest.json").write_text("{}")
    with pytest.raises(sccn.PackageError) as e:
        sccn.Estimator(broken)
    err = cli_error("estimate", "--model", broken, "--image", FRAME)
    assert err.startswith("error: ") and str(e.value).startswith(err[len("error: "):].split("\n")[0])


def test_camera_errors(tmp_path):
    with pytest.raises(sccn.CameraError) as e:
        sccn.Estimator(MODEL, camera=tmp_path / "missing.json")
    assert f"error: {e.value}" in cli_error("estimate", "--model", MODEL, "--image", FRAME,
                                           "--camera", tmp_path / "missing.json")
    with pytest.raises(sccn.CameraError, match="is not"):
        sccn.Estimator(MODEL, camera=[[500, 1, 320], [0, 500, 240], [0, 0, 1]])
    with pytest.raises(sccn.CameraError, match="shape"):
        sccn.Estimator(MODEL, camera=np.eye(2))
    with pytest.raises(sccn.CameraError):
        sccn.Estimator(MODEL, camera=[["a", "b", "c"]] * 3)


def test_argument_and_object_errors():
    with pytest.raises(sccn.ObjectsError) as e:
        sccn.Estimator(MODEL, camera=CAMERA, objects=[1, 99])
    assert str(e.value).startswith("unknown object id 99: package lmo has 1 (ape)")
    assert f"error: {e.value}" in cli_error("estimate", "--model", MODEL, "--image", FRAME,
                                           "--objects", "1,99")
    with pytest.raises(sccn.ObjectsError):
        sccn.Estimator(MODEL, objects=[-1])
    with pytest.raises(sccn.ArgumentError, match="precision"):
        sccn.Estimator(MODEL, precision="fp16")
    with pytest.raises(sccn.ArgumentError, match="threads"):
        sccn.Estimator(MODEL, threads=0)
    with pytest.raises(sccn.ArgumentError, match="kernels"):
        sccn.Estimator(MODEL, kernels="generic")  # the process's first estimator took native


def test_gil_is_released_while_a_frame_runs(est):
    rgb = rgb_frame()
    ticks, stop = [], threading.Event()

    def capture():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    t = threading.Thread(target=capture)
    t.start()
    time.sleep(0.02)
    t0 = time.perf_counter()
    for _ in range(3):
        est.estimate(rgb)
    t1 = time.perf_counter()
    stop.set()
    t.join()
    # With the GIL held for the whole call no tick could fall inside it (margins for the
    # switches at its ends).
    inside = [x for x in ticks if t0 + 0.005 < x < t1 - 0.005]
    assert t1 - t0 > 0.03, "frames too fast to tell"
    assert len(inside) >= 5, (len(inside), t1 - t0)


def test_two_threads_share_an_estimator(est):
    rgb = rgb_frame()
    want = entries(est.estimate(rgb))
    got = [None, None]

    def run(i):
        got[i] = entries(est.estimate(rgb))

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert got == [want, want]


def test_contours_are_the_clis(tmp_path):
    out = tmp_path / "c.png"
    cli("contours", "--image", FRAME, "--threshold", "5760", "--out", out)
    want = np.asarray(Image.open(out)) == 255
    got = sccn.contours(rgb_frame(), 5760)
    assert got.dtype == np.uint8 and got.shape == (480, 640)
    assert np.array_equal(got == 1, want) and want.any()
    assert np.array_equal(sccn.contours(rgb_frame()), got)
    with pytest.raises(sccn.ImageError):
        sccn.contours(np.zeros((4, 4), np.uint8))


def test_package_reads_the_manifest():
    p = sccn.Package(MODEL)
    m = json.loads((MODEL / "manifest.json").read_text())
    assert p.name == m["name"]
    assert p.image_size == (m["image"]["width"], m["image"]["height"])
    assert p.crop_size == m["crop_size"]
    assert p.seg_input == tuple(m["segmentation"]["input"])
    assert p.cc_output == tuple(m["colorcode"]["output"])
    assert [o["obj_id"] for o in p.objects] == [o["obj_id"] for o in m["objects"]]
    assert [o["name"] for o in p.objects] == [o["name"] for o in m["objects"]]


def test_example_prints_the_poses():
    o = subprocess.run([sys.executable, str(ROOT / "bindings/python/examples/estimate.py")],
                       cwd=ROOT, capture_output=True, text=True, check=True)
    assert "score" in o.stdout and "ms, tract" in o.stdout, o.stdout

"""Reader for the BOP datasets of INTERFACES.md (what sccn-synth writes; any BOP data laid out alike).

DATASET/camera.json, models/models_info.json, sccn_objects.json,
DATASET/SPLIT/SCENE/{rgb,mask,mask_visib,coord,contour}/..., scene_gt.json, scene_camera.json, scene_gt_info.json.
16-bit coordinate PNGs are read with OpenCV (Pillow truncates 16-bit RGB to 8 bits).

Decoded-frame cache (`BopDataset.enable_cache(DIR)`, `python -m sccn_train --cache DIR`): decoding PNGs
was over half of a training sample's time (a colour-code sample read ~9 PNGs: the frame, the target's
mask and coord image, every other instance's mask, an occluder frame). With a cache, each frame is
decoded once into DIR/SPLIT/SCENE/IMAGE.npz: the RGB, one visible-instance map (visible masks of one
frame are disjoint, so a map of gt index + 1 holds them all) and each instance's coordinates over its
visible box (they only matter on the visible mask). Frames whose visible masks overlap are not cached
(read from the PNGs as without a cache). Files are written atomically, so parallel trainings can share
a cache; samples are the same with and without it (tested).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np


def _imread(path: str, flags=None):
    import cv2

    if flags is None:
        flags = cv2.IMREAD_UNCHANGED
    im = cv2.imread(path, flags)
    if im is None:
        raise FileNotFoundError(f"cannot read image {path}")
    if im.ndim == 3 and im.shape[2] >= 3:
        im = np.ascontiguousarray(im[:, :, 2::-1])  # BGR -> RGB
    return im


def read_rgb(path: str) -> np.ndarray:
    """(H, W, 3) uint8 RGB."""
    import cv2

    im = _imread(path, cv2.IMREAD_COLOR)
    return im


def read_mask(path: str) -> np.ndarray:
    """(H, W) bool."""
    import cv2

    return _imread(path, cv2.IMREAD_GRAYSCALE) > 127


def read_coord(path: str) -> np.ndarray:
    """(H, W, 3) uint16 coordinate PNG (channel i = round((x_i - min_i) / size_i * 65535))."""
    im = _imread(path)
    if im.dtype != np.uint16 or im.ndim != 3 or im.shape[2] != 3:
        raise ValueError(f"{path}: expected a 16-bit RGB PNG, got {im.dtype} {im.shape}")
    return im


def write_png(path: str, a: np.ndarray) -> None:
    """Writes uint8 gray/RGB or uint16 RGB PNG (RGB order in `a`)."""
    import cv2

    if a.ndim == 3:
        a = a[:, :, ::-1]
    if not cv2.imwrite(path, np.ascontiguousarray(a)):
        raise OSError(f"cannot write {path}")


@dataclass
class GtInstance:
    obj_id: int
    gt_index: int
    cam_R: np.ndarray
    cam_t: np.ndarray
    bbox_visib: tuple  # (x, y, w, h) px
    px_count_visib: int
    visib_fract: float


@dataclass
class Frame:
    split: str
    scene_id: int
    im_id: int
    scene_dir: str
    cam_K: np.ndarray
    gts: list = field(default_factory=list)

    @property
    def rgb_path(self) -> str:
        for ext in ("png", "jpg"):
            p = os.path.join(self.scene_dir, "rgb", f"{self.im_id:06d}.{ext}")
            if os.path.exists(p):
                return p
        return os.path.join(self.scene_dir, "rgb", f"{self.im_id:06d}.png")

    def path(self, kind: str, gt_index: int | None = None) -> str:
        name = f"{self.im_id:06d}" if gt_index is None else f"{self.im_id:06d}_{gt_index:06d}"
        return os.path.join(self.scene_dir, kind, name + ".png")


class BopDataset:
    """Index of one split of a BOP dataset (frames and GT instances; images are read on demand)."""

    def __init__(self, root: str, split: str = "train_synth", obj_ids=None, max_frames: int | None = None):
        self.root = root
        self.split = split
        split_dir = os.path.join(root, split)
        if not os.path.isdir(split_dir):
            raise FileNotFoundError(f"BOP split not found: {split_dir}")
        with open(os.path.join(root, "models", "models_info.json")) as f:
            self.models_info = {int(k): v for k, v in json.load(f).items()}
        objs_path = os.path.join(root, "sccn_objects.json")
        if os.path.exists(objs_path):
            with open(objs_path) as f:
                self.sccn_objects = json.load(f)
        else:
            self.sccn_objects = {"contour_threshold": 5760, "objects": {}}
        cam_path = os.path.join(root, "camera.json")
        self.camera = json.load(open(cam_path)) if os.path.exists(cam_path) else None
        self.obj_ids = sorted(int(o) for o in obj_ids) if obj_ids else sorted(self.models_info)
        for o in self.obj_ids:
            if o not in self.models_info:
                raise ValueError(f"object {o} not in models_info.json of {root}")
        self.frames: list[Frame] = []
        self.skipped_scenes: list[str] = []
        for scene in sorted(os.listdir(split_dir)):
            sdir = os.path.join(split_dir, scene)
            if not (scene.isdigit() and os.path.isdir(sdir)):
                continue
            if not (os.path.exists(os.path.join(sdir, "scene_gt.json"))
                    and os.path.exists(os.path.join(sdir, "scene_gt_info.json"))):
                self.skipped_scenes.append(scene)  # still being written, or incomplete
                continue
            with open(os.path.join(sdir, "scene_gt.json")) as f:
                sgt = json.load(f)
            with open(os.path.join(sdir, "scene_gt_info.json")) as f:
                sinfo = json.load(f)
            scam = {}
            if os.path.exists(os.path.join(sdir, "scene_camera.json")):
                with open(os.path.join(sdir, "scene_camera.json")) as f:
                    scam = json.load(f)
            for im_key in sorted(sgt, key=int):
                cam = scam.get(im_key, {})
                K = np.asarray(cam.get("cam_K", (self.camera or {}).get("K", np.eye(3).ravel())), np.float64).reshape(3, 3)
                fr = Frame(split, int(scene), int(im_key), sdir, K)
                for gi, (g, info) in enumerate(zip(sgt[im_key], sinfo.get(im_key, []))):
                    fr.gts.append(GtInstance(
                        obj_id=int(g["obj_id"]), gt_index=gi,
                        cam_R=np.asarray(g["cam_R_m2c"], np.float64).reshape(3, 3),
                        cam_t=np.asarray(g["cam_t_m2c"], np.float64).reshape(3),
                        bbox_visib=tuple(int(v) for v in info.get("bbox_visib", [-1, -1, -1, -1])),
                        px_count_visib=int(info.get("px_count_visib", 0)),
                        visib_fract=float(info.get("visib_fract", 0.0))))
                self.frames.append(fr)
                if max_frames and len(self.frames) >= max_frames:
                    break
            if max_frames and len(self.frames) >= max_frames:
                break
        if not self.frames:
            raise ValueError(f"no frames in {split_dir}")

    @property
    def contour_threshold(self) -> int:
        return int(self.sccn_objects.get("contour_threshold", 5760))

    def object_entry(self, obj_id: int) -> dict:
        """sccn_objects.json entry; an anisotropic identity-frame entry from models_info if missing."""
        e = self.sccn_objects.get("objects", {}).get(str(obj_id))
        if e is not None:
            return e
        mi = self.models_info[obj_id]
        return {"name": f"obj_{obj_id:06d}", "diameter": mi["diameter"], "mode": "anisotropic",
                "r_sym": [1, 0, 0, 0, 1, 0, 0, 0, 1], "sym_axes": [],
                "box_min": [mi["min_x"], mi["min_y"], mi["min_z"]],
                "box_size": [mi["size_x"], mi["size_y"], mi["size_z"]]}

    def model_box(self, obj_id: int):
        mi = self.models_info[obj_id]
        return (np.array([mi["min_x"], mi["min_y"], mi["min_z"]], np.float64),
                np.array([mi["size_x"], mi["size_y"], mi["size_z"]], np.float64))

    def coord_to_xyz(self, obj_id: int, coord: np.ndarray) -> np.ndarray:
        """16-bit coord image -> model points (mm), float32."""
        mn, sz = self.model_box(obj_id)
        return (mn + coord.astype(np.float64) / 65535.0 * sz).astype(np.float32)

    # --- frame access, through the decoded-frame cache when enabled -------------------------------

    def enable_cache(self, cache_dir: str | None):
        self.cache_dir = cache_dir

    def _cached(self, fi: int):
        """The cache entry of frame `fi` (dict of arrays) or None (no cache, or not cacheable)."""
        cache_dir = getattr(self, "cache_dir", None)
        if not cache_dir:
            return None
        recent = self.__dict__.setdefault("_recent", [])  # the last two frames (sample, occluder)
        for k, v in recent:
            if k == fi:
                return v
        v = self._load_cached(fi, cache_dir)
        recent.insert(0, (fi, v))
        del recent[2:]
        return v

    def _load_cached(self, fi: int, cache_dir: str):
        fr = self.frames[fi]
        path = os.path.join(cache_dir, self.split, f"{fr.scene_id:06d}", f"{fr.im_id:06d}.npz")
        if not os.path.exists(path):
            entry = self._build_cache_entry(fr)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            tmp = f"{path}.{os.getpid()}.tmp.npz"
            np.savez(tmp, **entry)
            os.replace(tmp, path)
        with np.load(path) as z:
            if int(z["ok"]) == 0:
                return None
            return {k: z[k] for k in z.files}

    def _build_cache_entry(self, fr) -> dict:
        rgb = read_rgb(fr.rgb_path)
        visib = np.zeros(rgb.shape[:2], np.uint16)
        entry = {"rgb": rgb}
        for g in fr.gts:
            m = read_mask(fr.path("mask_visib", g.gt_index))
            if np.any(visib[m] != 0):
                return {"ok": np.array(0)}  # overlapping visible masks: not representable
            visib[m] = g.gt_index + 1
            ys, xs = np.nonzero(m)
            if len(ys):
                y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
                entry[f"c{g.gt_index}"] = read_coord(fr.path("coord", g.gt_index))[y0:y1, x0:x1]
                entry[f"b{g.gt_index}"] = np.array([y0, x0], np.int64)
        entry["visib"] = visib
        entry["ok"] = np.array(1)
        return entry

    def frame_rgb(self, fi: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of frame `fi`."""
        c = self._cached(fi)
        return c["rgb"] if c is not None else read_rgb(self.frames[fi].rgb_path)

    def instance_mask(self, fi: int, gt_index: int) -> np.ndarray:
        """(H, W) bool visible mask of GT instance `gt_index` of frame `fi`."""
        c = self._cached(fi)
        if c is None:
            return read_mask(self.frames[fi].path("mask_visib", gt_index))
        return c["visib"] == gt_index + 1

    def instance_coord(self, fi: int, gt_index: int) -> np.ndarray:
        """(H, W, 3) uint16 coordinate image of an instance; with the cache, zero off its visible mask's box."""
        c = self._cached(fi)
        if c is None:
            return read_coord(self.frames[fi].path("coord", gt_index))
        out = np.zeros(c["visib"].shape + (3,), np.uint16)
        if f"c{gt_index}" in c:
            y0, x0 = (int(v) for v in c[f"b{gt_index}"])
            crop = c[f"c{gt_index}"]
            out[y0:y0 + crop.shape[0], x0:x0 + crop.shape[1]] = crop
        return out

    def instances(self, min_visib_fract: float = 0.1, min_px: int = 64):
        """(frame index, gt) pairs usable as colour-code crops."""
        out = []
        for fi, fr in enumerate(self.frames):
            for g in fr.gts:
                if g.obj_id in self.obj_ids and g.visib_fract >= min_visib_fract and g.px_count_visib >= min_px \
                        and g.bbox_visib[2] > 0 and g.bbox_visib[3] > 0:
                    out.append((fi, g))
        return out

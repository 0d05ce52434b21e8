"""Training samples from a BOP dataset, built as inference sees them.

Segmentation sample (net input at 1/downscale of the camera image):
  full-res window (random homography: crop, scale, rotation, perspective; RGB bilinear, labels nearest)
  -> photometric augmentation (RGB) -> SPEC 1 contour of the augmented RGB (as the core computes it)
  -> downscale d: RGB averaged over d x d blocks, contour max-pooled, labels by block majority
  -> input (4, h, w) = [RGB / 127.5 - 1, contour], labels (h, w) int64 (0 background, k = obj_ids[k-1]).
Colour-code sample:
  window around the GT visible box -> optional homography (all maps alike) -> random occluder pasted
  over the target (targets and mask cleared there) -> photometric -> contour -> box = visible box of
  the target with jitter, snapped outward to the 8-px cell grid (as SPEC 3 boxes are) -> SPEC 4 crop
  (RGB, probability bilinear; contour, mask, coordinates nearest) -> targets by SPEC 6.
  The probability channel(s) come from GT masks, blurred / scaled / noised with false-positive and
  missing blobs, so that the net does not over-trust them.
"""

from __future__ import annotations

import numpy as np

from . import augment as A
from .bop import BopDataset
from .colorcode import ColorCodeSpec, code_targets
from .contour import contour_map_np
from .crop import crop_bilinear, crop_map, crop_nearest, crop_rgb_tensor


def rgb_to_input(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 or float -> (3, H, W) float32 in [-1, 1] (x / 127.5 - 1)."""
    return np.ascontiguousarray((rgb.astype(np.float32) / np.float32(127.5) - np.float32(1.0)).transpose(2, 0, 1))


def downscale_rgb(rgb: np.ndarray, d: int) -> np.ndarray:
    """Average over d x d blocks (float32 result, still 0..255)."""
    h, w = rgb.shape[0] // d, rgb.shape[1] // d
    if rgb.dtype == np.uint8 and d * d <= 257:
        # exact integer block sums (<= 255 d^2 < 2^16) as d^2 strided adds, then one division: the
        # same float32 mean as summing in float32 (exact for these integers) and dividing; 2-3x
        # faster than a reduction over the block axes (384x512, d = 4: 6.7-8.3 -> 2.1-3.9 ms)
        acc = np.zeros((h, w) + rgb.shape[2:], np.uint16)
        for i in range(d):
            for j in range(d):
                acc += rgb[i: h * d: d, j: w * d: d]
        return acc.astype(np.float32) / np.float32(d * d)
    x = rgb[: h * d, : w * d].reshape(h, d, w, d, -1)
    return x.astype(np.float32).mean(axis=(1, 3))


def downscale_max(m: np.ndarray, d: int) -> np.ndarray:
    h, w = m.shape[0] // d, m.shape[1] // d
    return m[: h * d, : w * d].reshape(h, d, w, d).max(axis=(1, 3))


def downscale_labels(lab: np.ndarray, d: int, n_classes: int) -> np.ndarray:
    """Block majority; ties go to the lower class index (background first)."""
    h, w = lab.shape[0] // d, lab.shape[1] // d
    b = lab[: h * d, : w * d].reshape(h, d, w, d).transpose(0, 2, 1, 3).reshape(h * w, d * d)
    if b.size and (int(b.min()) < 0 or int(b.max()) >= n_classes):
        raise ValueError(f"labels must lie in [0, {n_classes}), got {int(b.min())}..{int(b.max())}")
    # one histogram for all blocks: bin = block * n_classes + class
    bins = (np.arange(h * w, dtype=np.int64)[:, None] * n_classes + b.astype(np.int64)).ravel()
    counts = np.bincount(bins, minlength=h * w * n_classes).reshape(h * w, n_classes)
    return counts.argmax(1).reshape(h, w).astype(np.int64)


def frame_labels(ds: BopDataset, fi: int, obj_ids) -> np.ndarray:
    """(H, W) int64 class map from mask_visib (class k = index in obj_ids + 1)."""
    lab = None
    for g in ds.frames[fi].gts:
        if g.obj_id not in obj_ids:
            continue
        m = ds.instance_mask(fi, g.gt_index)
        if lab is None:
            lab = np.zeros(m.shape, np.int64)
        lab[m] = obj_ids.index(g.obj_id) + 1
    return lab


class SegSamples:
    """Indexable source of segmentation samples; sample(i, rng) is deterministic in (i, rng state)."""

    def __init__(self, ds: BopDataset, obj_ids, size=(120, 160), downscale=2, augment=True):
        self.ds, self.obj_ids, self.size, self.d, self.augment = ds, list(obj_ids), tuple(size), downscale, augment
        self.threshold = ds.contour_threshold

    def __len__(self):
        return len(self.ds.frames)

    def sample(self, i: int, rng: np.random.Generator):
        rgb = self.ds.frame_rgb(i)
        lab = frame_labels(self.ds, i, self.obj_ids)
        if lab is None:
            lab = np.zeros(rgb.shape[:2], np.int64)
        hh, ww = self.size[0] * self.d, self.size[1] * self.d
        if self.augment:
            H = A.random_homography(rgb.shape[1], rgb.shape[0], ww, hh, rng)
            rgb = A.warp(rgb, H, ww, hh, nearest=False)
            lab = A.warp(lab.astype(np.uint8), H, ww, hh, nearest=True).astype(np.int64)
            rgb = A.photometric(rgb, rng)
        else:  # centre crop (or the whole image when the size matches)
            y0 = max(0, (rgb.shape[0] - hh) // 2)
            x0 = max(0, (rgb.shape[1] - ww) // 2)
            rgb, lab = rgb[y0:y0 + hh, x0:x0 + ww], lab[y0:y0 + hh, x0:x0 + ww]
        contour = contour_map_np(np.ascontiguousarray(rgb), self.threshold)
        x = np.concatenate([rgb_to_input(downscale_rgb(rgb, self.d)),
                            downscale_max(contour, self.d)[None].astype(np.float32)], 0)
        y = downscale_labels(lab, self.d, len(self.obj_ids) + 1)
        return x, y


def snap_box(x0, y0, x1, y1, w, h, cell=8):
    """Outward to the cell grid, clipped to the image: boxes at inference are cell boxes times 8."""
    x0 = max(0, int(np.floor(x0 / cell)) * cell)
    y0 = max(0, int(np.floor(y0 / cell)) * cell)
    x1 = min(w, int(np.ceil(x1 / cell)) * cell)
    y1 = min(h, int(np.ceil(y1 / cell)) * cell)
    return x0, y0, x1, y1


def noisy_probability(mask: np.ndarray, rng: np.random.Generator, strength: float = 1.0) -> np.ndarray:
    """GT mask -> a plausible seg-net probability map (float32 in [0, 1])."""
    import cv2

    p = mask.astype(np.float32)
    if strength <= 0:
        return p
    h, w = p.shape
    if rng.random() < 0.5:  # missing parts (false negatives)
        p[A.random_occluder(h, w, rng, 0.15)] *= rng.uniform(0.0, 0.6)
    if rng.random() < 0.4:  # false-positive blob
        p = np.maximum(p, A.random_occluder(h, w, rng, 0.08).astype(np.float32) * rng.uniform(0.3, 0.9))
    sigma = rng.uniform(0.3, 1.5) * strength  # px of the half-resolution plane
    p = cv2.GaussianBlur(p, (0, 0), sigma)
    p = p * rng.uniform(0.75, 1.0) + rng.normal(0, 0.03 * strength, p.shape).astype(np.float32)
    return np.clip(p, 0, 1).astype(np.float32)


class CCSamples:
    """Colour-code crops around GT instances of the chosen objects."""

    def __init__(self, ds: BopDataset, obj_ids, crop_size=128, augment=True, mode=None, occluder_p=0.5,
                 min_visib_fract=0.1, prob_downscale=2):
        """prob_downscale: the segmentation net's downscale; the probability channels are built at that
        resolution and sampled from it, as the core does at inference."""
        self.ds, self.obj_ids, self.S, self.augment = ds, list(obj_ids), crop_size, augment
        if prob_downscale < 1:
            raise ValueError(f"prob_downscale must be >= 1, got {prob_downscale}")
        self.d = int(prob_downscale)
        self.threshold = ds.contour_threshold
        self.items = ds.instances(min_visib_fract=min_visib_fract)
        if not self.items:
            raise ValueError("no usable GT instances for the colour-code net")
        self.specs = {o: ColorCodeSpec.from_json(ds.object_entry(o), mode) for o in self.obj_ids}
        self.occluder_p = occluder_p
        self.last_meta = None
        self.multi = len(self.obj_ids) > 1

    @property
    def in_channels(self) -> int:
        return 5 + (len(self.obj_ids) if self.multi else 0)

    def __len__(self):
        return len(self.items)

    def sample(self, i: int, rng: np.random.Generator):
        fi, g = self.items[i]
        fr = self.ds.frames[fi]
        rgb_full = self.ds.frame_rgb(fi)
        H_img, W_img = rgb_full.shape[:2]
        bx, by, bw, bh = g.bbox_visib
        m = int(0.3 * max(bw, bh)) + 16
        d = self.d
        wx0, wy0 = max(0, bx - m) // d * d, max(0, by - m) // d * d
        wx1, wy1 = min(W_img, bx + bw + m), min(H_img, by + bh + m)
        rgb = rgb_full[wy0:wy1, wx0:wx1]
        mask = self.ds.instance_mask(fi, g.gt_index)[wy0:wy1, wx0:wx1]
        coord = self.ds.instance_coord(fi, g.gt_index)[wy0:wy1, wx0:wx1]
        others = []
        if self.multi:
            for o in fr.gts:
                if o.obj_id in self.obj_ids and o.gt_index != g.gt_index:
                    others.append((o.obj_id, self.ds.instance_mask(fi, o.gt_index)[wy0:wy1, wx0:wx1]))
        h, w = rgb.shape[:2]
        if self.augment and rng.random() < 0.5 and min(h, w) >= 16:
            Hm = A.random_homography(w, h, w, h, rng, scale=(0.9, 1.1), rot_deg=10.0, persp=0.04,
                                     centre=(w / 2, h / 2))
            rgb = A.warp(rgb, Hm, w, h, nearest=False)
            mask = A.warp(mask, Hm, w, h, nearest=True)
            coord = A.warp(coord, Hm, w, h, nearest=True)
            others = [(o, A.warp(om, Hm, w, h, nearest=True)) for o, om in others]
        if self.augment and rng.random() < self.occluder_p:
            occ = A.random_occluder(h, w, rng, 0.35)
            ys, xs = np.nonzero(mask)
            if len(ys):  # centre it on the object
                import cv2

                k = int(rng.integers(len(ys)))
                M = np.float32([[1, 0, xs[k] - w / 2], [0, 1, ys[k] - h / 2]])
                occ = cv2.warpAffine(occ.astype(np.uint8), M, (w, h), flags=cv2.INTER_NEAREST) > 0
            # texture: a random window of another frame, or a flat colour with noise
            if rng.random() < 0.7:
                other = self.ds.frame_rgb(int(rng.integers(len(self.ds.frames))))
                oy = int(rng.integers(0, max(1, other.shape[0] - h)))
                ox = int(rng.integers(0, max(1, other.shape[1] - w)))
                tex = other[oy:oy + h, ox:ox + w]
                if tex.shape[:2] != (h, w):
                    tex = np.resize(tex, (h, w, 3))
            else:
                tex = np.clip(rng.uniform(0, 255, 3) + rng.normal(0, 10, (h, w, 3)), 0, 255).astype(np.uint8)
            rgb = A.paste_occluder(rgb, occ, tex)
            mask = mask & ~occ
            others = [(o, om & ~occ) for o, om in others]
        if self.augment:
            rgb = A.photometric(rgb, rng)
        rgb = np.ascontiguousarray(rgb)
        contour = contour_map_np(rgb, self.threshold) if min(h, w) >= 3 else np.zeros((h, w), np.uint8)
        ys, xs = np.nonzero(mask)
        if len(ys) == 0:  # fully occluded by the augmentation: fall back to the GT box
            x0, y0, x1, y1 = bx - wx0, by - wy0, bx - wx0 + bw, by - wy0 + bh
        else:
            x0, y0, x1, y1 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
        if self.augment:
            bwid, bhei = x1 - x0, y1 - y0
            j = lambda s: rng.uniform(-0.05, 0.15) * s + rng.uniform(0, 8)  # noqa: E731
            x0, x1 = x0 - j(bwid), x1 + j(bwid)
            y0, y1 = y0 - j(bhei), y1 + j(bhei)
        else:
            x0, y0, x1, y1 = x0 - 8, y0 - 8, x1 + 8, y1 + 8  # the one-cell margin of SPEC 3
        # snap in image coordinates, then back to window coordinates
        X0, Y0, X1, Y1 = snap_box(x0 + wx0, y0 + wy0, x1 + wx0, y1 + wy0, W_img, H_img)
        X0, Y0 = max(X0, wx0), max(Y0, wy0)
        X1, Y1 = min(X1, wx1), min(Y1, wy1)
        cm = crop_map((X0 - wx0, Y0 - wy0, X1 - wx0, Y1 - wy0), self.S)
        # where this crop came from (read by pose_eval to map crop pixels back to the image)
        self.last_meta = {"frame": fi, "gt": g, "crop": cm, "window_origin": (wx0, wy0)}
        pstr = 1.0 if self.augment else 0.0
        # probabilities live at the seg net's resolution (1 / d) and are sampled at p / d, as in the
        # core; the window origin is aligned to d so that the low-res cells match the image's
        c_rgb = crop_rgb_tensor(rgb, cm)
        c_cont = crop_nearest(contour, cm).astype(np.float32)
        c_mask = crop_nearest(mask, cm)
        c_coord = crop_nearest(coord, cm)
        xyz = self.ds.coord_to_xyz(g.obj_id, c_coord)
        cc, sym = code_targets(self.specs[g.obj_id], xyz, c_mask)

        def prob_crop(m):
            half = downscale_rgb(m.astype(np.float32)[..., None], d)[..., 0] if min(h, w) >= d else m.astype(np.float32)
            return crop_bilinear(noisy_probability(half > 0.5, rng, pstr) if pstr > 0 else half, cm, d).astype(np.float32)

        c_prob = prob_crop(mask)
        chans = [c_rgb, c_cont[None], c_prob[None]]
        if self.multi:
            for o in self.obj_ids:
                if o == g.obj_id:
                    chans.append(c_prob[None])
                else:
                    om = np.zeros((h, w), bool)
                    for oid, omask in others:
                        if oid == o:
                            om |= omask
                    chans.append(prob_crop(om)[None])
        x = np.concatenate(chans, 0).astype(np.float32)
        return x, cc, sym, c_cont[None].copy()

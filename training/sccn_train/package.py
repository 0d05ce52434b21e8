"""The model package of INTERFACES.md: manifest.json (format sccn-package/1) and MODEL_CARD.md."""

from __future__ import annotations

import json
import os


def manifest(name: str, ds, obj_ids, seg_in, seg_out, cc_in, cc_out, crop_size: int, downscale: int,
             image_wh, cc_mode: str | None, point_budget: int = 1000, int8: bool = True,
             trained_colorcode: dict | None = None, max_instances: int | None = None,
             net_configs: dict | None = None) -> dict:
    """max_instances: most instances per object and frame the runner estimates (0 = all); default:
    the most instances of one object in any frame of `ds` (1 for LM-O-like data, where every object
    appears at most once, so further regions are false detections).
    net_configs: {'seg': cfg, 'cc': cfg}, the training configs of the nets: each net's section then says
    its `arch` ('unet' or 'lite0') and `net_config`, which `--init-from` builds the net from. The
    runners ignore both keys (the ONNX files are self-contained)."""
    from .colorcode import ColorCodeSpec

    if max_instances is None:
        max_instances = max_instances_in(ds, obj_ids)

    objs = []
    for k, o in enumerate(obj_ids):
        e = ds.object_entry(o)
        mn, sz = ds.model_box(o)
        if trained_colorcode and str(o) in trained_colorcode:
            spec = ColorCodeSpec.from_json(trained_colorcode[str(o)])
        else:
            spec = ColorCodeSpec.from_json(e, cc_mode)
        objs.append({"obj_id": int(o), "name": e.get("name", f"obj_{o:06d}"), "class_index": k + 1,
                     "diameter": float(ds.models_info[o]["diameter"]),
                     "model_box_min": [float(v) for v in mn], "model_box_size": [float(v) for v in sz],
                     "colorcode": spec.to_json()})
    seg = {"onnx": "seg.onnx", "input": list(seg_in), "output": list(seg_out), "downscale": int(downscale)}
    cc = {"onnx": "cc.onnx", "input": list(cc_in), "output": list(cc_out)}
    if int8:
        seg["onnx_int8"] = "seg.int8.onnx"
        cc["onnx_int8"] = "cc.int8.onnx"
    for sec, key in ((seg, "seg"), (cc, "cc")):
        cfg = (net_configs or {}).get(key)
        if cfg is not None:
            sec["arch"] = cfg.get("arch", "unet")
            sec["net_config"] = dict(cfg)
    return {"format": "sccn-package/1", "name": name,
            "image": {"width": int(image_wh[0]), "height": int(image_wh[1])},
            "contour_threshold": int(ds.contour_threshold),
            "segmentation": seg, "colorcode": cc, "crop_size": int(crop_size), "point_budget": int(point_budget),
            "max_instances_per_object": int(max_instances),
            "ransac": {"threshold_px": 5.0, "max_iterations": 1000, "confidence": 0.99, "seed": 0},
            "objects": objs}


def max_instances_in(ds, obj_ids) -> int:
    """The most GT instances of one of `obj_ids` in any frame of `ds` (at least 1)."""
    most = 1
    for fr in ds.frames:
        counts = {}
        for g in fr.gts:
            if g.obj_id in obj_ids:
                counts[g.obj_id] = counts.get(g.obj_id, 0) + 1
        most = max([most, *counts.values()])
    return most


def write_manifest(out_dir: str, m: dict) -> str:
    os.makedirs(out_dir, exist_ok=True)
    p = os.path.join(out_dir, "manifest.json")
    with open(p, "w") as f:
        json.dump(m, f, indent=2)
        f.write("\n")
    return p


def _hist_lines(h):
    if not h:
        return "(no epochs)"
    first, last = h[0], h[-1]
    secs = sum(r["seconds"] for r in h)
    return (f"{len(h)} epochs, {sum(r['samples'] for r in h)} samples, {secs / 60:.1f} min of training; "
            f"loss {first['loss']:.4f} (epoch 1) -> {last['loss']:.4f} (epoch {last['epoch']}), final lr {last['lr']:.3g}")


def model_card(out_dir: str, m: dict, info: dict) -> str:
    """info: command, dataset, seg/cc training settings and histories, export checks, upsampling study."""
    objs = ", ".join(f"{o['obj_id']} {o['name']} ({o['colorcode']['mode']}"
                     + (f", sym {''.join(o['colorcode']['sym_axes'])}" if o['colorcode']['sym_axes'] else "") + ")"
                     for o in m["objects"])
    L = []
    L.append(f"# Model card: {m['name']}\n")
    archs = {n: m[sec].get("arch", "unet") for n, sec in (("seg", "segmentation"), ("cc", "colorcode"))}
    desc = {"unet": "UNet (depthwise-separable, paper section III)",
            "lite0": "net with an EfficientNet-Lite0 encoder and a light depthwise-separable decoder"}
    L.append("SCCN (Sparse Color-Code Net) model package for sccn (format sccn-package/1). Two nets: a "
             f"segmentation {desc[archs['seg']]} and a colour-code {desc[archs['cc']]}, exported to ONNX "
             "opset 17 (fp32, BN folded) and int8 QDQ (signed, symmetric, zero point 0, per-channel weights).\n")
    L.append("## Objects\n")
    L.append(objs + "\n")
    L.append("## Data\n")
    L.append(f"- Training data: `{info.get('dataset')}` split `{info.get('split', 'train_synth')}` "
             f"({info.get('n_frames', '?')} frames, {info.get('n_instances', '?')} object instances). Synthetic "
             "renders by sccn-synth (no real images used for training).\n")
    L.append(f"- Int8 calibration: {info.get('calib', '?')}.\n")
    L.append("## Command\n")
    L.append("```\n" + info.get("command", "") + "\n```\n")
    L.append("## Nets\n")
    for net in ("seg", "cc"):
        t = info.get(net, {})
        opt = t.get("optim") or {}
        opt_desc = (f"{ {'adam': 'Adam', 'adamw': 'AdamW'}.get(opt.get('optimizer', 'adam'))} lr {t.get('lr')}"
                    + (f", weight decay {opt['weight_decay']:g}" if opt.get("weight_decay") else "")
                    + (f", {opt['schedule']} schedule" if opt.get("schedule", "paper") != "paper" else "")
                    + (f", warm-up {opt['warmup_samples']} samples" if opt.get("warmup_samples") else "")
                    + (f", encoder at {opt['encoder_lr_scale']:g} x the rate" if t.get("arch") == "lite0"
                       and opt.get("encoder_lr_scale", 1.0) != 1.0 else "")
                    + (f", encoder stages 0..{t['freeze_stages'] - 1} frozen" if t.get("arch") == "lite0"
                       and t.get("freeze_stages") else "")
                    + (", code loss over the object's pixels only" if t.get("code_region") == "object" else ""))
        L.append(f"- **{net}** (arch {t.get('arch', 'unet')}): {t.get('config')}, input {t.get('input')}, "
                 f"{t.get('params', '?')} parameters; "
                 + ("encoder from the pretrained ImageNet weights (below); " if t.get("pretrained") else "")
                 + f"trained at {t.get('train_size')} batch {t.get('batch')}, {opt_desc}; "
                 f"{_hist_lines(t.get('history'))}"
                 + (f" (warm-started from `{t['init_from']}`, whose own training is not counted here)" if t.get("init_from") else "")
                 + (f"; {t['bn_recalibration']}" if t.get("bn_recalibration") else "")
                 + ". Export check: torch vs onnxruntime fp32 max abs diff "
                 f"{t.get('ort_diff', '?')}; int8 vs fp32 on calibration-like inputs: {t.get('int8_diff', '?')}.\n")
    L.append(f"- Training hardware: {info.get('hardware', '?')}; total training time {info.get('train_minutes', '?')} min.\n")
    if info.get("pretrained_weights"):
        L.append("## Pretrained weights\n")
        L.append("The lite0 nets' " + info["pretrained_weights"] + ". Licence: Apache License 2.0 "
                 "(http://www.apache.org/licenses/LICENSE-2.0); pinned with its hash in training/requirements.txt "
                 "and checked at load time.\n")
    L.append("## Upsampling choice\n")
    L.append(info.get("upsampling", "") + "\n")
    L.append("## Accuracy\n")
    L.append("**Not measured yet.** Accuracy is measured with the runner, `sccn eval` (ADD(-S), the paper's table "
             "layout), which is being built in parallel; the numbers below are to be filled in from an eval run and "
             "must not be invented.\n")
    L.append("```\nsccn eval --model models/" + m["name"] + " --bop <synthetic test split> --split test_synth\n"
             "sccn eval --model models/" + m["name"] + " --bop ../shared/data/lmo --split test\n```\n")
    L.append("| split | mean ADD(-S) | per object |\n|---|---|---|\n| synthetic test | (to be filled by sccn eval) | |\n"
             "| 20 real LM-O frames | (to be filled by sccn eval) | |\n")
    L.append("## Limits\n")
    L.append(info.get("limits", "") + "\n")
    p = os.path.join(out_dir, "MODEL_CARD.md")
    with open(p, "w") as f:
        f.write("\n".join(L))
    return p

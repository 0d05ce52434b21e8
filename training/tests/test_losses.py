import pytest
import torch

from sccn_train.losses import cc_loss, code_loss, seg_loss, symmetry_loss, tversky_loss


def _sym_gt(b=3, h=8, w=8):
    g = torch.zeros(b, 3, h, w)
    g[:, :, 2:6, 1:7] = 1.0
    g[:, 0, 2:6, 1:4] = -1.0  # channel 0 symmetric: two halves
    return g


def test_symmetry_loss_sign_invariant_per_crop_and_channel():
    torch.manual_seed(0)
    gt = _sym_gt()
    pred = torch.tanh(torch.randn_like(gt))
    base = symmetry_loss(pred, gt)
    flip = torch.ones(3, 3, 1, 1)
    flip[0, 0] = -1
    flip[2, 1] = -1
    flip[1, 2] = -1
    assert torch.allclose(symmetry_loss(pred * flip, gt), base, atol=1e-6)
    # a flip of only part of a channel is not free
    part = pred.clone()
    part[:, 0, :, :4] *= -1
    assert not torch.allclose(symmetry_loss(part, gt), base)


def test_symmetry_loss_zero_at_truth_and_either_sign():
    gt = _sym_gt()
    assert float(symmetry_loss(gt, gt)) == 0.0
    assert float(symmetry_loss(-gt, gt)) == 0.0
    assert float(symmetry_loss(torch.zeros_like(gt), gt)) > 0
    noisy_bg = gt.clone()
    noisy_bg[:, :, 0, 0] = 0.5  # off the object must go to 0
    assert float(symmetry_loss(noisy_bg, gt)) > 0


def test_code_loss_contour_weight():
    gt = torch.zeros(1, 3, 4, 4)
    pred = torch.full((1, 3, 4, 4), 0.1)
    cont = torch.zeros(1, 1, 4, 4)
    assert abs(float(code_loss(pred, gt, cont)) - 0.1) < 1e-6
    cont[..., :2, :] = 1  # half the pixels on contours: 0.1 + 5 * 0.1 * 0.5
    assert abs(float(code_loss(pred, gt, cont)) - 0.35) < 1e-6


def test_code_loss_object_region_ignores_the_background():
    gt = torch.zeros(1, 3, 4, 4)
    on = torch.zeros(1, 1, 4, 4)
    on[..., 1:3, 1:3] = 1  # 4 object pixels
    pred = torch.full((1, 3, 4, 4), 0.5)  # wrong everywhere off the object
    pred[..., 1:3, 1:3] = 0.1
    cont = torch.zeros(1, 1, 4, 4)
    assert abs(float(code_loss(pred, gt, cont, on=on)) - 0.1) < 1e-6
    assert float(code_loss(pred, gt, cont)) > 0.4  # the crop's mean counts the background
    cont[..., 1, 1:3] = 1  # half the object pixels on the contour: 0.1 + 5 * 0.1 * 0.5
    assert abs(float(code_loss(pred, gt, cont * on, on=on)) - 0.35) < 1e-6
    assert float(code_loss(pred, gt, cont, on=torch.zeros_like(on))) == 0.0  # no object: 0, not NaN


def test_cc_loss_code_region():
    torch.manual_seed(2)
    gt_sym = _sym_gt(2)
    on = (gt_sym[:, :1] != 0).float()
    gt_cc = torch.rand(2, 3, 8, 8) * on
    pred = torch.cat([torch.rand(2, 3, 8, 8), torch.tanh(torch.randn(2, 3, 8, 8))], 1)
    cont = torch.zeros(2, 1, 8, 8)
    _, crop = cc_loss(pred, gt_cc, gt_sym, cont)
    _, obj = cc_loss(pred, gt_cc, gt_sym, cont, code_region="object")
    d = (pred[:, :3] - gt_cc).abs()
    assert abs(crop["code"] - float(d.mean())) < 1e-6
    assert abs(obj["code"] - float((d * on).sum() / (3 * on.sum()))) < 1e-6
    assert obj["sym"] == crop["sym"]
    with pytest.raises(ValueError, match="code region"):
        cc_loss(pred, gt_cc, gt_sym, cont, code_region="mask")


def test_cli_code_loss_choices_are_the_loss_regions_and_parsing_loads_no_torch():
    import os
    import subprocess
    import sys

    from sccn_train.cli import parse_args
    from sccn_train.losses import CODE_REGIONS

    base = ["--bop", "x", "--objects", "1", "--out", "y"]
    assert parse_args(base).cc_code_loss == "crop"
    for r in CODE_REGIONS:
        assert parse_args(base + ["--cc-code-loss", r]).cc_code_loss == r
    with pytest.raises(SystemExit):
        parse_args(base + ["--cc-code-loss", "mask"])
    code = "import sys, sccn_train.cli; print('torch' in sys.modules)"
    training = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=training)
    assert out.stdout.strip() == "False"


def test_seg_loss_prefers_truth():
    lab = torch.zeros(2, 8, 8, dtype=torch.long)
    lab[:, 2:5, 2:5] = 1
    lab[1, 6:, 6:] = 2
    good = torch.nn.functional.one_hot(lab, 3).permute(0, 3, 1, 2).float() * 20
    bad = torch.zeros_like(good)
    lg, parts = seg_loss(good, lab)
    lb, _ = seg_loss(bad, lab)
    assert float(lg) < 0.01 < float(lb)
    assert set(parts) == {"ce", "tversky"}
    assert float(tversky_loss(good, lab)) < 1e-3
    # absent class 2 in sample 0 counts (as ~1) only with skip_absent=False
    soft = good * 0.2  # some probability mass on the absent class
    assert float(tversky_loss(soft, lab, skip_absent=False)) > float(tversky_loss(soft, lab)) + 0.1


def test_cc_loss_runs_and_is_sign_invariant():
    torch.manual_seed(1)
    gt_sym = _sym_gt(2)
    gt_cc = torch.rand(2, 3, 8, 8) * (gt_sym[:, :1] != 0)
    pred = torch.cat([torch.rand(2, 3, 8, 8), torch.tanh(torch.randn(2, 3, 8, 8))], 1)
    cont = (torch.rand(2, 1, 8, 8) > 0.7).float()
    l1, _ = cc_loss(pred, gt_cc, gt_sym, cont)
    p2 = pred.clone()
    p2[0, 3] *= -1
    l2, _ = cc_loss(p2, gt_cc, gt_sym, cont)
    assert torch.allclose(l1, l2, atol=1e-6)

"""SPEC 4 crop (the formulas of core/src/crop.rs): geometry, padding, interpolation."""
import numpy as np
import pytest

from sccn_train.crop import crop_bilinear, crop_map, crop_nearest, crop_rgb_tensor


def test_unit_scale_is_a_window():
    img = np.arange(40 * 50, dtype=np.int32).reshape(40, 50)
    cm = crop_map((10, 5, 26, 21), 16)
    assert cm.scale == 1.0 and (cm.off_x, cm.off_y, cm.pw, cm.ph) == (0, 0, 16, 16)
    assert np.array_equal(crop_nearest(img, cm), img[5:21, 10:26])
    assert np.allclose(crop_bilinear(img, cm), img[5:21, 10:26])


def test_padding_is_centred_integer_and_zero():
    img = np.full((60, 80, 3), 200, np.uint8)
    cm = crop_map((0, 0, 40, 21), 32)  # s = 0.8, ph = round(16.8) = 17, off_y = (32 - 17) // 2 = 7
    assert cm.scale == pytest.approx(0.8) and (cm.pw, cm.ph, cm.off_x, cm.off_y) == (32, 17, 0, 7)
    c = crop_bilinear(img, cm)
    assert np.all(c[:7] == 0) and np.all(c[24:] == 0) and np.allclose(c[7:24], 200)
    n = crop_nearest(img, cm)
    assert np.all(n[:7] == 0) and np.all(n[7:24] == 200) and np.all(n[24:] == 0)
    t = crop_rgb_tensor(img, cm)
    assert t.shape == (3, 32, 32) and t.dtype == np.float32
    assert np.all(t[:, :7] == 0) and np.allclose(t[:, 7:24], 200 / 127.5 - 1)  # padding is 0 in the tensor


def test_round_half_away_from_zero():
    # w = 3, h = 1 into S = 2: s = 2/3, ph = round(0.667) = 1; w = 5, h = 3 into 2: s = 0.4, ph = round(1.2) = 1
    assert crop_map((0, 0, 3, 1), 2).ph == 1
    # w = 4, h = 1 into S = 10: s = 2.5, ph = round(2.5) = 3 (half away from zero, not to even), off_y = 3
    cm = crop_map((0, 0, 4, 1), 10)
    assert cm.ph == 3 and cm.off_y == 3


def test_upscale_bilinear_hand_values():
    # a 2x2 box scaled to 4x4: crop centres map to image points 0.25, 0.75, 1.25, 1.75 -> sample at -0.25..1.25
    img = np.array([[0.0, 4.0], [8.0, 12.0]], np.float32)
    cm = crop_map((0, 0, 2, 2), 4)
    c = crop_bilinear(img, cm)
    # along x: u = -0.25 -> floor -1, a = 0.75, both taps clamp to 0 -> 0; 0.25 -> 1; 0.75 -> 3; 1.25 -> 4
    assert np.allclose(c[0], [0, 1, 3, 4])
    assert np.allclose(c[:, 0], [0, 2, 6, 8])
    assert crop_nearest(img, cm).tolist() == [[0, 0, 4, 4], [0, 0, 4, 4], [8, 8, 12, 12], [8, 8, 12, 12]]


def test_probability_plane_at_half_resolution():
    # a plane at downscale 2 sampled at p / 2 - 0.5: the image point 2 (half-res 1.0) reads between cells
    plane = np.array([[0.0, 1.0, 1.0], [0.0, 1.0, 1.0]], np.float64)
    cm = crop_map((0, 0, 4, 4), 4)  # unit scale; centres at 0.5, 1.5, 2.5, 3.5 -> half-res 0.25 .. 1.75
    row = crop_bilinear(plane, cm, downscale=2)[0]
    assert np.allclose(row, [0.0, 0.25, 0.75, 1.0])


def test_inverse_map():
    cm = crop_map((100, 50, 164, 82), 128)  # scale 2, ph 64, off_y 32
    x, y = cm.crop_to_image(np.array([0.0, 128.0]), np.array([32.0, 96.0]))
    assert np.allclose(x, [100, 164]) and np.allclose(y, [50, 82])
    assert np.allclose(cm.image_to_crop(x, y), ([0.0, 128.0], [32.0, 96.0]))


def test_bad_box():
    with pytest.raises(ValueError):
        crop_map((5, 5, 5, 10), 128)

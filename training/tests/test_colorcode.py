"""SPEC 6 colour codes against hand-computed values, encode/decode round trips, training targets."""
import numpy as np
import pytest

from sccn_train.colorcode import ColorCodeSpec, code_targets, parse_mode

BOX_MIN = [-40.0, -30.0, -20.0]
BOX_SIZE = [80.0, 60.0, 40.0]
EYE = np.eye(3).ravel().tolist()


def spec(mode, axes=(), r=EYE):
    return ColorCodeSpec(mode=mode, r_sym=r, box_min=BOX_MIN, box_size=BOX_SIZE, sym_axes=list(axes))


def test_anisotropic_hand_values():
    c, s = spec("anisotropic").encode(np.array([[0.0, 0.0, 0.0], [-40.0, 30.0, 10.0], [20.0, -15.0, -20.0]]))
    # (x - min) / size per axis
    assert np.allclose(c, [[0.5, 0.5, 0.5], [0.0, 1.0, 0.75], [0.75, 0.25, 0.0]], atol=0, rtol=0)
    assert np.all(s == 1)


def test_standard_hand_values():
    # L = 80, centre = (0, 0, 0): c = p / 80 + 0.5
    c, _ = spec("standard").encode(np.array([[40.0, -30.0, 20.0], [0.0, 0.0, 0.0], [-8.0, 12.0, -20.0]]))
    assert np.allclose(c, [[1.0, 0.125, 0.75], [0.5, 0.5, 0.5], [0.4, 0.65, 0.25]], atol=1e-7)


def test_symmetric_hand_values():
    # axis x symmetric: mid 0, half 40: c_x = |x| / 40, s_x = sign(x); y, z anisotropic, s = +1
    c, s = spec("symmetric_anisotropic", ["x"]).encode(np.array([[-20.0, 0.0, 0.0], [30.0, 15.0, -10.0], [0.0, 0, 0]]))
    assert np.allclose(c, [[0.5, 0.5, 0.5], [0.75, 0.75, 0.25], [0.0, 0.5, 0.5]], atol=0)
    assert s.tolist() == [[-1, 1, 1], [1, 1, 1], [1, 1, 1]]


def test_symmetry_frame_rotation():
    # R_sym swaps x and y (a proper rotation about z by -90 deg: p = (y, -x, z))
    r = [0, 1, 0, -1, 0, 0, 0, 0, 1]
    sp = ColorCodeSpec(mode="anisotropic", r_sym=r, box_min=[-30, -40, -20], box_size=[60, 80, 40], sym_axes=[])
    c, _ = sp.encode(np.array([[40.0, 0.0, 0.0]]))  # p = (0, -40, 0)
    assert np.allclose(c, [[0.5, 0.0, 0.5]])


@pytest.mark.parametrize("mode,axes", [("standard", []), ("anisotropic", []), ("symmetric_anisotropic", ["x"]),
                                       ("symmetric_anisotropic", ["y", "z"])])
def test_round_trip(mode, axes):
    rng = np.random.default_rng(1)
    a = 0.3
    r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    pts = rng.uniform(-25, 25, (500, 3)).astype(np.float32)
    sp = ColorCodeSpec(mode=mode, r_sym=r.ravel(), box_min=BOX_MIN, box_size=BOX_SIZE, sym_axes=axes)
    c, s = sp.encode(pts)
    back = sp.decode(c, s)
    assert np.abs(back - pts).max() < 1e-4
    # flipping the signs of a symmetric channel gives the mirror image (SPEC 6), not the point
    if sp.active_sym_axes:
        s2 = s.copy()
        s2[:, sp.active_sym_axes[0]] *= -1
        assert np.abs(sp.decode(c, s2) - pts).max() > 1.0


def test_bits_are_the_core_formula():
    """The encoder's bits equal the core's formula (core/src/colorcode.rs) evaluated scalar by scalar:
    f32 inputs widened to f64, p = (r0 x0 + r1 x1) + r2 x2, mid = min + size / 2, one rounding to f32."""
    rng = np.random.default_rng(2)
    r = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]], np.float32)
    x = rng.uniform(-30, 30, (64, 3)).astype(np.float32)
    for mode, axes in (("symmetric_anisotropic", ["y"]), ("standard", []), ("anisotropic", [])):
        sp = ColorCodeSpec(mode=mode, r_sym=r.ravel(), box_min=BOX_MIN, box_size=BOX_SIZE, sym_axes=axes)
        c, s = sp.encode(x)
        big = float(max(np.float32(v) for v in BOX_SIZE))
        for k in range(len(x)):
            p = [(float(r[i, 0]) * float(x[k, 0]) + float(r[i, 1]) * float(x[k, 1])) + float(r[i, 2]) * float(x[k, 2])
                 for i in range(3)]
            for i in range(3):
                mn, sz = float(np.float32(BOX_MIN[i])), float(np.float32(BOX_SIZE[i]))
                mid = mn + sz / 2.0
                if mode == "standard":
                    exp = (p[i] - mid) / big + 0.5
                elif i == 1 and mode == "symmetric_anisotropic":
                    d = p[i] - mid
                    exp = abs(d) / (sz / 2.0)
                    assert s[k, i] == (-1 if d < 0 else 1)
                else:
                    exp = (p[i] - mn) / sz
                assert c[k, i] == np.float32(exp), (mode, k, i)


def test_targets_zero_off_object():
    sp = spec("symmetric_anisotropic", ["x"])
    xyz = np.zeros((4, 5, 3), np.float32)
    xyz[..., 0] = np.linspace(-30, 30, 5)
    mask = np.zeros((4, 5), bool)
    mask[1:3] = True
    cc, sym = code_targets(sp, xyz, mask)
    assert cc.shape == (3, 4, 5) and sym.shape == (3, 4, 5)
    assert np.all(cc[:, 0] == 0) and np.all(sym[:, 0] == 0)
    assert sym[0, 1].tolist() == [-1, -1, 1, 1, 1]
    assert np.all(sym[1:, 1:3] == 1)
    assert np.all((cc >= 0) & (cc <= 1))


def test_modes_and_bad_input():
    assert parse_mode("SymmetricAnisotropic") == "symmetric_anisotropic"
    assert parse_mode("anisotropic") == "anisotropic"
    with pytest.raises(ValueError):
        parse_mode("cubic")
    with pytest.raises(ValueError):
        ColorCodeSpec(mode="standard", r_sym=EYE, box_min=BOX_MIN, box_size=[1.0, 0.0, 1.0])


def test_core_targeted_codes():
    """The expectations of core/src/colorcode.rs `targeted_codes`, through the Python encoder."""
    kw = dict(r_sym=EYE, box_min=[-10.0, -20.0, 0.0], box_size=[20.0, 40.0, 10.0], sym_axes=["x"])
    s = ColorCodeSpec(mode="symmetric_anisotropic", **kw)
    (a, b), (sa, sb) = s.encode(np.array([[5.0, 0.0, 5.0], [-5.0, 0.0, 5.0]]))
    assert a.tolist() == [0.5, 0.5, 0.5] and b.tolist() == [0.5, 0.5, 0.5]
    assert sa.tolist() == [1, 1, 1] and sb.tolist() == [-1, 1, 1]
    assert s.decode(b, sb).tolist() == [-5.0, 0.0, 5.0]
    assert ColorCodeSpec(mode="standard", **kw).encode(np.array([10.0, -20.0, 0.0]))[0].tolist() == [0.75, 0.0, 0.375]
    an = ColorCodeSpec(mode="anisotropic", **kw)
    assert an.encode(np.array([10.0, -20.0, 0.0]))[0].tolist() == [1.0, 0.0, 0.0]
    assert an.encode(np.array([-5.0, 0.0, 5.0]))[1].tolist() == [1, 1, 1]

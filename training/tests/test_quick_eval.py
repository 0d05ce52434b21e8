import numpy as np

from sccn_train.quick_eval import code_error_parts


def _target(rng, p=500):
    return rng.uniform(0.0, 1.0, size=(3, p))


def test_a_constant_offset_is_all_offset_and_no_structure_error():
    t = _target(np.random.default_rng(1))
    r = code_error_parts(t + 0.1, t)
    assert abs(r["l1"] - 0.1) < 1e-12
    assert abs(r["offset"] - 0.1) < 1e-12
    assert r["centred"] < 1e-12
    assert abs(r["corr"] - 1.0) < 1e-12


def test_a_flat_code_at_the_true_mean_scores_the_baseline():
    t = _target(np.random.default_rng(2))
    flat = np.repeat(t.mean(1, keepdims=True), t.shape[1], axis=1)
    r = code_error_parts(flat, t)
    assert abs(r["l1"] - r["baseline"]) < 1e-12
    assert abs(r["centred"] - r["baseline"]) < 1e-12
    assert r["offset"] < 1e-12
    assert r["corr"] == 0.0
    assert r["baseline"] > 0.2  # uniform [0, 1]: mean |x - 0.5| = 0.25


def test_an_inverted_code_is_anticorrelated_and_worse_than_flat():
    t = _target(np.random.default_rng(3))
    r = code_error_parts(1.0 - t, t)
    assert r["corr"] < -0.99
    assert r["centred"] > r["baseline"]

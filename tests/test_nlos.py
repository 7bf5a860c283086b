"""NLOS outliers and the robust fix (issue 23, part)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tdoa_env import crlb, draw_nlos_bias, kf_init, kf_update, locate, locate_robust

SIGMA = 10.0


def _scene(seed, n=6, inside=True):
    """n receivers over 10 x 10 km at 1-3 km; the emitter under them (inside) or up to 15 km off."""
    rng = np.random.default_rng(seed)
    s = np.column_stack([rng.uniform(-5e3, 5e3, (n, 2)), rng.uniform(1e3, 3e3, n)])
    x = np.append(rng.uniform(-3e3, 3e3, 2) if inside else rng.uniform(-15e3, 15e3, 2), 0.0)
    ranges = np.linalg.norm(x - s, axis=-1) + SIGMA * rng.standard_normal(n)
    return s, x, ranges


def _dr(ranges):
    return ranges[..., :1] - ranges[..., 1:]


@settings(max_examples=30)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(5, 8), inside=st.booleans())
def test_on_clean_data_the_robust_fix_is_the_ordinary_one(seed, n, inside):
    s, x, ranges = _scene(seed, n, inside)
    sig = np.full(n, SIGMA)
    fix, inliers = locate_robust(s, _dr(ranges), sigma=sig)
    if inliers.all():  # 4 sigma on clean data: a false outlier is a ~1e-4 event per receiver
        np.testing.assert_array_equal(fix, locate(s, _dr(ranges), sigma=sig))


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("biased", range(6))  # the reference (0) included
def test_one_receiver_of_six_with_a_2_km_nlos_bias(seed, biased):
    """The robust fix is the fix of the five clean receivers alone (the best any estimator of
    them can do), within 3 sigma of their CRLB but where their noise itself puts it further (a
    3-D Gaussian leaves the 3-sigma ellipsoid 3% of the time); the ordinary fix is far outside."""
    s, x, ranges = _scene(seed)
    ranges[biased] += 2000.0
    sig = np.full(6, SIGMA)
    fix, inliers = locate_robust(s, _dr(ranges), sigma=sig)
    plain = locate(s, _dr(ranges), sigma=sig)
    p = crlb(np.delete(s, biased, axis=0), x, SIGMA)

    def sigmas(e):
        return float(np.sqrt(e @ np.linalg.solve(p, e)))

    clean = np.delete(np.arange(6), biased)
    oracle = locate(s[clean], _dr(ranges[clean]), sigma=sig[clean])
    assert not inliers[biased] and inliers.sum() == 5
    assert sigmas(fix - oracle) < 1e-6  # the outlier dropped: the clean five's fix, to rounding
    assert sigmas(oracle - x) > 3.0 or sigmas(fix - x) <= 3.0
    assert sigmas(plain - x) > 10.0


@pytest.mark.parametrize("bias", [10e3, 30e3])
def test_a_large_bias_on_the_reference_is_found_too(bias):
    """Every range difference holds the reference's time: the refits take an inlier as theirs.
    Over 20 scenes the reference is always excluded, and at most 2 blame a clean receiver too."""
    exact = 0
    for seed in range(20):
        s, x, ranges = _scene(100 + seed)
        ranges[0] += bias
        fix, inliers = locate_robust(s, _dr(ranges), sigma=np.full(6, SIGMA))
        assert not inliers[0] and inliers.sum() >= 4
        if inliers.sum() == 5:
            exact += 1
            oracle = locate(s[1:], _dr(ranges[1:]), sigma=np.full(5, SIGMA))
            # the clean five's fix (the outlier dropped, the first inlier the reference), to rounding
            e = fix - oracle
            assert np.sqrt(e @ np.linalg.solve(crlb(s[1:], x, SIGMA), e)) < 1e-6
    assert exact >= 18


def test_four_receivers_cannot_tell_an_outlier():
    s, x, ranges = _scene(0, n=4)
    ranges[2] += 2000.0
    fix, inliers = locate_robust(s, _dr(ranges), sigma=np.full(4, SIGMA))
    np.testing.assert_array_equal(fix, locate(s, _dr(ranges), sigma=np.full(4, SIGMA)))
    assert inliers.all()  # documented: 3 range differences fit some position exactly


def test_a_mixed_batch_gives_each_row_what_it_gives_alone():
    scenes = [_scene(k) for k in range(4)]
    s = np.stack([a for a, _, _ in scenes])
    r = np.stack([c for _, _, c in scenes])
    r[1, 3] += 2000.0
    r[2, 0] += 900.0
    fix, inliers = locate_robust(s, _dr(r), sigma=np.full((4, 6), SIGMA))
    for k in range(4):
        f, i = locate_robust(s[k], _dr(r[k]), sigma=np.full(6, SIGMA))
        np.testing.assert_allclose(fix[k], f, rtol=1e-12)
        np.testing.assert_array_equal(inliers[k], i)


def test_the_tracker_gates_a_gross_outlier_fix():
    mean, cov = kf_init(np.zeros(3), np.eye(3) * 100.0**2, 20.0)
    _, _, accepted, nis = kf_update(mean, cov, np.array([2000.0, 0.0, 0.0]), np.eye(3) * 50.0**2, gate=16.27)
    assert not accepted and nis > 16.27
    _, _, accepted, _ = kf_update(mean, cov, np.array([60.0, 0.0, 0.0]), np.eye(3) * 50.0**2, gate=16.27)
    assert accepted


def test_nlos_biases_are_drawn_on_the_given_fraction_of_links():
    rng = np.random.default_rng(3)
    b = draw_nlos_bias((200_000,), 0.15, 500.0, rng)
    assert (b > 0).mean() == pytest.approx(0.15, abs=0.005) and b[b > 0].mean() == pytest.approx(500.0, rel=0.02)
    before = rng.bit_generator.state
    assert not draw_nlos_bias((5, 3), 0.0, 500.0, rng).any() and rng.bit_generator.state == before


@pytest.mark.parametrize("args, message", [
    ((1.5, 100.0), "probability"), ((-0.1, 100.0), "probability"), ((0.1, -1.0), "mean_bias"),
    ((0.1, float("inf")), "mean_bias"),
])
def test_bad_nlos_parameters_name_the_field(args, message):
    with pytest.raises(ValueError, match=message):
        draw_nlos_bias((3,), *args, np.random.default_rng(0))


def test_bad_arguments_are_refused_and_batches_broadcast():
    s, _, ranges = _scene(0)
    with pytest.raises(ValueError, match="threshold"):
        locate_robust(s, _dr(ranges), threshold=0.0)
    with pytest.raises(ValueError, match="sigma"):
        locate_robust(s, _dr(ranges), sigma=np.ones(5))
    with pytest.raises(ValueError, match="sigma"):
        locate_robust(s, _dr(ranges), sigma=True)
    dr = np.stack([_dr(ranges)] * 3)  # one geometry, three rows of data, a prior for all
    fix, inliers = locate_robust(s, dr, prior=np.zeros(3), sigma=np.full((3, 6), SIGMA))
    assert fix.shape == (3, 3) and inliers.shape == (3, 6)
    assert locate_robust(s, _dr(ranges), threshold=np.float32(4.0))[0].shape == (3,)


def test_with_the_ground_constraint_the_fix_is_the_clean_receivers_constrained_one():
    """The paper's geometry (receivers 60-100 km from a ground emitter): the consensus runs on
    altitude-constrained candidates, and a found outlier leaves exactly the clean five's
    constrained fix (down-weighting it instead let its std cap the altitude's weight)."""
    rng = np.random.default_rng(5)
    found, sig = 0, np.full(6, 51.0)
    for _ in range(20):
        s = np.c_[rng.uniform(0, 20e3, 6), rng.uniform(0, 100e3, 6), rng.uniform(3e3, 8e3, 6)]
        x = np.array([80e3, rng.uniform(20e3, 100e3), 0.0])
        r = np.linalg.norm(x - s, axis=-1) + 51.0 * rng.standard_normal(6)
        bad = int(rng.integers(6))
        r[bad] += 2000.0
        fix, inliers = locate_robust(s, _dr(r), None, sig, 4.0, 0.0, 10.0)
        if not inliers[bad] and inliers.sum() == 5:
            found += 1
            keep = np.delete(np.arange(6), bad)
            np.testing.assert_allclose(fix, locate(s[keep], _dr(r[keep]), None, sig[keep], 0.0, 10.0), atol=1e-6)
    assert found >= 15, found


def test_rows_of_different_inlier_patterns_get_what_they_get_alone():
    rng = np.random.default_rng(8)
    rows = []
    for k in range(5):
        s, x, ranges = _scene(300 + k)
        if k % 2:
            ranges[k % 6] += 3000.0  # an outlier on some rows only, a different receiver each
        rows.append((s, _dr(ranges)))
    s = np.stack([a for a, _ in rows])
    dr = np.stack([b for _, b in rows])
    prior = rng.normal(0, 100, (5, 3))
    fix, inliers = locate_robust(s, dr, prior, np.full(6, SIGMA))
    for i, (si, di) in enumerate(rows):
        f, inl = locate_robust(si, di, prior[i], np.full(6, SIGMA))
        np.testing.assert_array_equal(inl, inliers[i])
        np.testing.assert_allclose(f, fix[i], rtol=0, atol=1e-9 * np.abs(f).max())

import math

import numpy as np
import pytest
from helpers import fd_jacobian, paper_form_p, rotation
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tdoa_env import (
    best_subsets,
    combinations_index,
    crlb,
    fisher_information,
    gdop,
    gdop_components,
    range_differences,
    toa_sigma,
)

coord = st.floats(-5e4, 5e4, allow_nan=False, allow_infinity=False)
sensors4 = arrays(np.float64, (4, 3), elements=coord)
sensorsn = st.integers(4, 8).flatmap(lambda n: arrays(np.float64, (n, 3), elements=coord))
point = arrays(np.float64, (3,), elements=coord)
quat = arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 0.1)


def well_conditioned(s, x, limit=1e3):
    d = np.linalg.norm(s - x, axis=-1)
    if d.min() < 100.0:
        return False
    if np.linalg.norm(s[:, None] - s[None], axis=-1)[np.triu_indices(len(s), 1)].min() < 100.0:
        return False
    return bool(gdop(s, x) < limit)


def test_reference_figures():
    tet = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * 1e3
    assert gdop(tet, [0, 0, 0]) == pytest.approx(1.5, rel=1e-12)
    ang = np.deg2rad([0, 120, 240])
    s = np.vstack([[0, 0, 1e4], np.c_[np.cos(ang), np.sin(ang), np.zeros(3)] * 1e4])
    assert gdop(s, [0, 0, 0]) == pytest.approx(math.sqrt(8 / 3), rel=1e-12)


def test_elevation_cap_bounds_vertical_part():
    rng = np.random.default_rng(3)
    e = np.deg2rad(5.0)
    for _ in range(200):
        az = rng.uniform(0, 2 * np.pi, 6)
        el = rng.uniform(0, e, 6)
        rr = rng.uniform(1e4, 1e5, 6)
        s = np.c_[rr * np.cos(el) * np.cos(az), rr * np.cos(el) * np.sin(az), rr * np.sin(el)]
        _, v = gdop_components(s, [0, 0, 0])
        assert v >= 1 / math.sin(e) * (1 - 1e-9)


@settings(deadline=None)
@given(sensors4, point)
def test_gdop_equals_corrected_paper_form(s, x):
    assume(well_conditioned(s, x))
    p = paper_form_p(s, x, 30.0, 5.0)
    assert gdop(s, x, 30.0, 5.0) == pytest.approx(math.sqrt(np.trace(p)), rel=1e-6)
    np.testing.assert_allclose(crlb(s, x, 30.0, 5.0), p, rtol=1e-5, atol=1e-8 * np.abs(p).max())


@settings(deadline=None)
@given(sensors4, point, arrays(np.float64, (4,), elements=st.floats(1.0, 100.0)))
def test_per_sensor_sigma_equals_paper_form(s, x, sig):
    assume(well_conditioned(s, x))
    p = paper_form_p(s, x, sig, 2.0)
    assert gdop(s, x, sig, 2.0) == pytest.approx(math.sqrt(np.trace(p)), rel=1e-6)


@settings(deadline=None)
@given(sensors4, point)
def test_crlb_matches_finite_difference_jacobian(s, x):
    assume(well_conditioned(s, x, limit=100))
    j = fd_jacobian(lambda y: range_differences(s, y), x, h=1e-2)
    r = 4.0 * (np.eye(3) + np.ones((3, 3)))  # sigma = 2 m on every arrival time
    ji = np.linalg.inv(j)
    p = ji @ r @ ji.T
    np.testing.assert_allclose(crlb(s, x, 2.0), p, rtol=1e-4, atol=1e-6 * np.abs(p).max())


@settings(deadline=None)
@given(sensorsn, point, point)
def test_translation_invariance(s, x, t):
    assume(well_conditioned(s, x))
    assert gdop(s + t, x + t) == pytest.approx(gdop(s, x), rel=1e-6)


@settings(deadline=None)
@given(sensorsn, point, quat)
def test_rotation_invariance(s, x, q):
    assume(well_conditioned(s, x))
    r = rotation(q)
    assert gdop(s @ r.T, x @ r.T) == pytest.approx(gdop(s, x), rel=1e-6)
    p = crlb(s, x)
    np.testing.assert_allclose(crlb(s @ r.T, x @ r.T), r @ p @ r.T, rtol=1e-5, atol=1e-7 * np.abs(p).max())


@settings(deadline=None)
@given(sensorsn, point, st.floats(0.0, 1e3), st.floats(0.0, 1e3))
def test_gdop_scales_with_combined_sigma(s, x, sig_t, sig_p):
    assume(well_conditioned(s, x))
    expected = math.hypot(sig_t, sig_p) * gdop(s, x)
    assert gdop(s, x, sig_t, sig_p) == pytest.approx(expected, rel=1e-9, abs=1e-12)


@settings(deadline=None)
@given(sensorsn, point, st.randoms(use_true_random=False))
def test_order_independent(s, x, rnd):
    assume(well_conditioned(s, x))
    perm = list(range(len(s)))
    rnd.shuffle(perm)
    g = gdop(s, x)
    # Summation order changes rounding; the 3x3 inverse amplifies it by the information's
    # condition number, ~GDOP^2 (unitless): the tolerance follows it (GDOP 1e3 -> 1e-7).
    assert gdop(s[perm], x) == pytest.approx(g, rel=1e-13 * max(1.0, g) ** 2 + 1e-12)


@settings(deadline=None)
@given(arrays(np.float64, (4, 2), elements=coord), arrays(np.float64, (2,), elements=coord), st.floats(-1e4, 1e4))
def test_coplanar_with_emitter_is_degenerate(xy, exy, z):
    # Sensors and emitter in one horizontal plane: the unit vectors span only that plane.
    s = np.c_[xy, np.full(4, z)]
    x = np.r_[exy, z]
    assume(np.linalg.norm(s - x, axis=1).min() > 1.0)
    assert gdop(s, x) == np.inf
    p = crlb(s, x)
    assert np.isinf(np.diag(p)).all() and not np.isnan(p).any()
    h, v = gdop_components(s, x)
    assert h == np.inf and v == np.inf


def test_emitter_on_a_sensor_and_collinear_are_inf_not_nan():
    s = np.array([[0, 0, 0], [1e3, 0, 0], [0, 1e3, 0], [0, 0, 1e3]], float)
    assert gdop(s, s[1]) == np.inf
    line = np.array([[0, 0, 0], [1e3, 0, 0], [2e3, 0, 0], [3e3, 0, 0]], float)
    assert gdop(line, [5e3, 0, 0]) == np.inf
    idx, val = best_subsets(s, s[1])
    assert val[0] == np.inf
    assert not np.isnan(fisher_information(s, s[1])).any()


def test_components_and_information():
    rng = np.random.default_rng(0)
    s = rng.uniform(-1e4, 1e4, (6, 3))
    x = rng.uniform(-1e4, 1e4, 3)
    h, v = gdop_components(s, x, 3.0, 1.0)
    assert h**2 + v**2 == pytest.approx(gdop(s, x, 3.0, 1.0) ** 2, rel=1e-12)
    np.testing.assert_allclose(np.linalg.inv(fisher_information(s, x, 3.0, 1.0)), crlb(s, x, 3.0, 1.0), rtol=1e-9)


def test_batched_shapes_and_broadcast():
    rng = np.random.default_rng(1)
    s = rng.uniform(-1e4, 1e4, (2, 3, 5, 3))
    x = rng.uniform(-1e4, 1e4, (2, 3, 3))
    g = gdop(s, x)
    assert g.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            assert g[i, j] == pytest.approx(gdop(s[i, j], x[i, j]), rel=1e-12)
    assert crlb(s, x).shape == (2, 3, 3, 3)
    assert range_differences(s, x).shape == (2, 3, 4)


def test_range_differences_sign():
    s = np.array([[0, 0, 0], [10, 0, 0]], float)
    assert range_differences(s, [3, 0, 0])[0] == pytest.approx(3 - 7)


def test_range_dependent_noise():
    s = np.array([[1e4, 0, 0], [0, 2e4, 0], [0, 0, 5e4], [-1e4, -1e4, 1e4]], float)
    sig = toa_sigma(s, [0, 0, 0], 10.0, 1e4, 1.0)
    np.testing.assert_allclose(sig, 10.0 * np.linalg.norm(s, axis=1) / 1e4)
    # Farther sensors count less: the weighted GDOP differs from the equal-sigma one.
    assert gdop(s, [0, 0, 0], sig) != pytest.approx(gdop(s, [0, 0, 0], 10.0))
    with pytest.raises(ValueError, match="reference_range"):
        toa_sigma(s, [0, 0, 0], 10.0, 0.0)


def test_best_subsets_matches_brute_force():
    rng = np.random.default_rng(2)
    pos = np.c_[rng.uniform(0, 2e4, 12), rng.uniform(0, 1e5, 12), rng.uniform(1e3, 9e3, 12)]
    x = np.array([8e4, 2e4, 0.0])
    table = combinations_index(12, 4)
    brute = gdop(pos[table.indices], x, 50.0, 10.0)
    order = np.argsort(brute, kind="stable")[:5]
    idx, val = best_subsets(pos, x, top=5, sigma_toa=50.0, sigma_pos=10.0, subsets=table)
    np.testing.assert_array_equal(idx, table.indices[order])
    np.testing.assert_allclose(val, brute[order], rtol=1e-9)
    # per-receiver sigma and a batch of two
    sig = toa_sigma(pos, x, 50.0, 5e4)
    brute = gdop(pos[table.indices], x, sig[table.indices], 10.0)
    idx, val = best_subsets(np.stack([pos, pos]), np.stack([x, x]), top=3, sigma_toa=np.stack([sig, sig]),
                            sigma_pos=10.0)
    np.testing.assert_allclose(val[1], np.sort(brute)[:3], rtol=1e-9)
    # a custom list of sets
    idx, val = best_subsets(pos, x, subsets=[[0, 1, 2, 3], [4, 5, 6, 7]], top=2)
    assert {tuple(r) for r in idx} == {(0, 1, 2, 3), (4, 5, 6, 7)}


def test_paper_start_best_set_magnitude():
    # docs/maths.md section 3: at t = 0 the best of the 4845 sets of 20 UAVs at 5 km has GDOP/sigma ~ 69.
    rng = np.random.default_rng(0)
    vals = []
    for _ in range(10):
        pos = np.c_[rng.uniform(0, 2e4, 20), rng.uniform(0, 1e5, 20), np.full(20, 5e3)]
        vals.append(best_subsets(pos, [8e4, 2e4, 0])[1][0])
    assert 40 < np.median(vals) < 110


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: gdop(np.zeros((3, 3)), [0, 0, 0]), "n >= 4"),
        (lambda: gdop(np.zeros((4, 2)), [0, 0, 0]), "shape"),
        (lambda: gdop(np.full((4, 3), np.nan), [0, 0, 0]), "NaN"),
        (lambda: gdop(np.eye(4, 3), [0, 0, np.inf]), "emitter"),
        (lambda: gdop(np.eye(4, 3), [0, 0, 1], sigma_toa=-1.0), "sigma_toa"),
        (lambda: gdop(np.eye(4, 3), [0, 0, 1], sigma_pos=np.nan), "sigma_pos"),
        (lambda: best_subsets(np.eye(5, 3), [0, 0, 1], top=0), "top"),
        (lambda: best_subsets(np.eye(5, 3), [0, 0, 1], k=3), "k must be"),
        (lambda: best_subsets(np.eye(5, 3), [0, 0, 1], subsets=combinations_index(6, 4)), "subsets"),
        (lambda: best_subsets(np.eye(5, 3), [0, 0, 1], subsets=[[0, 0, 1, 2]]), "repeat"),
        (lambda: combinations_index(3, 4), "1 <= k <= m"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_tiny_cluster_far_away_is_degenerate_not_zero():
    # Found by hypothesis: unit vectors almost identical; one-pass sums cancel to noise and a
    # rank-2 matrix looked full rank (GDOP 0, CRLB NaN) before the two-pass form.
    s = np.array([[1.0, 0, 0], [0, 0, 0], [0, 0, 0.0], [0, 1e-4, 0]])
    s[2] = [0, 0, 0]
    x = np.array([1.3473e4, 2.0, 0.0])
    assert gdop(s, x) == np.inf
    p = crlb(s, x)
    assert not np.isnan(p).any() and np.isinf(np.diag(p)).all()
    assert best_subsets(s, x)[1][0] == np.inf


def test_sigma_inputs_are_checked_and_named():
    s = np.array([[0, 0, 0], [1e4, 0, 0], [0, 1e4, 0], [0, 0, 1e4], [1e4, 1e4, 1e4]], float)
    x = np.array([3e3, 4e3, -2e3])
    with pytest.raises(ValueError, match="per-sensor sigma_toa"):
        gdop(s, x, sigma_toa=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="sigma_toa"):
        gdop(s, x, sigma_toa=1e200)  # used to overflow with a RuntimeWarning
    with pytest.raises(ValueError, match="real"):
        gdop(s.astype(complex), x)
    assert gdop(s, x, sigma_toa=1e100) == pytest.approx(1e100 * gdop(s, x), rel=1e-12)


def test_sigma_altitude_is_checked_as_locate_checks_it():
    """One checker for every std: strings, bytes, booleans, objects and complex numbers are
    refused with the argument's name in gdop, crlb, fisher_information, best_subsets and locate."""
    from tdoa_env.core import best_subsets, crlb, fisher_information, locate

    s = np.array([[0.0, 0, 1000], [5000, 0, 1200], [0, 5000, 900], [-5000, -5000, 1100], [3000, -4000, 1000]])
    x = np.array([1000.0, 2000.0, 0.0])
    calls = [lambda sa: gdop(s, x, 3.0, 0.0, sa), lambda sa: crlb(s, x, 3.0, 0.0, sa),
             lambda sa: fisher_information(s, x, 3.0, 0.0, sa),
             lambda sa: best_subsets(s, x, 4, sigma_toa=3.0, sigma_altitude=sa),
             lambda sa: locate(s[:4], np.zeros(3), altitude=0.0, sigma_altitude=sa)]
    for bad in ("10", b"10", True, np.bool_(True), np.array([1.0], dtype=object), "abc", 10 + 0j, 0.0, -1.0,
                float("nan"), float("inf"), 1e101):
        for call in calls:
            with pytest.raises(ValueError, match="sigma_altitude"):
                call(bad)
    for call in calls:
        call(np.float32(5.0))  # numpy's numbers are numbers


def test_sigma_altitude_floor_is_a_tenth_of_the_least_precise_range_std():
    s = np.array([[0.0, 0, 1000], [5000, 0, 1200], [0, 5000, 900], [-5000, -5000, 1100]])
    x = np.array([1000.0, 2000.0, 0.0])
    at_floor = gdop(s, x, 3.0, 0.0, 0.3)
    assert gdop(s, x, 3.0, 0.0, 0.01) == at_floor  # below the floor: the floor
    assert gdop(s, x, 3.0, 0.0, 1.0) > at_floor  # a 1 m terrain model is used as given
    sig = np.array([1.0, 1.0, 1.0, 4.0])  # the least precise receiver sets the floor: 0.4 m
    assert gdop(s, x, sig, 0.0, 0.1) == pytest.approx(gdop(s, x, sig, 0.0, 0.4), rel=1e-12)
    assert gdop(s, x, sig, 0.0, 0.4) < gdop(s, x, sig, 0.0, 0.5)

"""Receiver clocks (issue 23, part): the CRLB with the clock offsets as nuisance parameters, its
limits, and the offset models' statistics."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tdoa_env import (
    SPEED_OF_LIGHT,
    ClockModel,
    beacon_correction,
    clock_crlb,
    clock_gdop,
    crlb,
    draw_clock_offsets,
    gdop,
    locate,
    offset_std,
)

SEEDS = st.integers(0, 2**32 - 1)


def _geometry(seed, n=6, far=False):
    """n receivers over a 10 x 10 km box at 1-3 km altitude; the emitter near (within 20 km) or
    far (80 km: nearly parallel lines of sight, the paper's conditioning)."""
    rng = np.random.default_rng(seed)
    s = np.column_stack([rng.uniform(-5e3, 5e3, (n, 2)), rng.uniform(1e3, 3e3, n)])
    x = np.array([80e3, 20e3, 0.0]) if far else np.append(rng.uniform(-20e3, 20e3, 2), 0.0)
    return s, x


@settings(max_examples=40)
@given(seed=SEEDS, far=st.booleans(), sigma=st.floats(1.0, 100.0))
def test_synchronised_or_one_shared_clock_is_the_ordinary_crlb(seed, far, sigma):
    s, x = _geometry(seed, far=far)
    p = crlb(s, x, sigma)
    tol = {"rtol": 1e-8, "atol": 1e-8 * np.abs(p).max()}  # relative to the matrix: small off-diagonals
    np.testing.assert_allclose(clock_crlb(s, x, sigma, 0.0), p, **tol)
    for std in (30.0, np.inf):  # one group: its offset is absorbed by the emission time
        np.testing.assert_allclose(clock_crlb(s, x, sigma, std, groups=np.zeros(6, int)), p, **tol)


@settings(max_examples=40)
@given(seed=SEEDS, sigma=st.floats(0.1, 100.0), ratio=st.floats(1e-3, 1e6))
def test_a_gaussian_offset_per_receiver_is_white_timing_noise(seed, sigma, ratio):
    """At any ratio of clock to timing noise (1e6: a free-running clock hours after its sync)."""
    s, x = _geometry(seed)
    want = crlb(s, x, np.hypot(sigma, sigma * ratio))
    np.testing.assert_allclose(clock_crlb(s, x, sigma, sigma * ratio), want, rtol=1e-8, atol=1e-8 * np.abs(want).max())


@settings(max_examples=30)
@given(seed=SEEDS, far=st.booleans(), stds=st.lists(st.sampled_from([0.0, 1e-200, 1e-3, 1.0, 30.0, 1e3, 1e160, np.inf])
                                                      | st.floats(0.0, 1e3), min_size=3, max_size=3))
def test_the_clock_bound_is_never_below_the_synchronised_one_and_grows_with_the_offsets(seed, far, stds):
    s, x = _geometry(seed, far=far)
    groups = np.array([0, 0, 1, 1, 2, 2])
    sync = crlb(s, x, 20.0)
    p = clock_crlb(s, x, 20.0, np.array(stds), groups)
    scale = np.trace(sync)
    assert np.linalg.eigvalsh(p - sync).min() >= -1e-8 * scale  # P_clock - P_sync is PSD
    bigger = clock_crlb(s, x, 20.0, np.array(stds) * 2 + 1.0, groups)
    assert np.linalg.eigvalsh(bigger - p).min() >= -1e-8 * np.trace(bigger)


def test_extreme_stds_give_the_limits_without_overflow():
    """Known below 1e-8 of the timing std, unknown beyond 1e150 of it; a beacon of 1e-160 m."""
    s, x = _geometry(1, far=True)
    sync = gdop(s, x, 20.0)
    with np.errstate(over="raise", invalid="raise", divide="raise"):  # underflow to 0 is fine
        assert clock_gdop(s, x, 20.0, [0.0, 0.0, 1e-156], groups=[0, 0, 1, 1, 2, 2]) == pytest.approx(sync, rel=1e-9)
        assert clock_gdop(s, x, 20.0, 1e160, groups=np.zeros(6, int)) == pytest.approx(sync, rel=1e-9)
        assert clock_gdop(s, x, 20.0, np.inf, beacon=[0, 0, 0], beacon_sigma=1e-160) == pytest.approx(sync, rel=1e-9)
        assert np.isinf(clock_gdop(s, x, 20.0, 1e160))  # six clocks beyond any prior: unknown


def test_unknown_offsets_need_a_shared_clock_or_a_beacon():
    s, x = _geometry(3)
    assert np.isinf(clock_gdop(s, x, 20.0, np.inf))  # every receiver its own unknown clock: no fix
    two = np.array([0, 0, 0, 1, 1, 1])
    finite = clock_gdop(s, x, 20.0, np.inf, groups=two)  # two groups of 3: within-group differences survive
    assert gdop(s, x, 20.0) < finite < np.inf
    # a beacon heard by the same receivers calibrates the offsets: to the synchronised bound as it sharpens
    with_beacon = [clock_gdop(s, x, 20.0, np.inf, beacon=[0.0, 0.0, 0.0], beacon_sigma=b) for b in (50.0, 5.0, 1e-4)]
    assert with_beacon[0] > with_beacon[1] > with_beacon[2]
    assert with_beacon[2] == pytest.approx(gdop(s, x, 20.0), rel=1e-6)
    far_s, far_x = _geometry(3, far=True)
    assert clock_gdop(far_s, far_x, 20.0, np.inf, beacon=[0, 0, 0], beacon_sigma=1e-3) == pytest.approx(
        gdop(far_s, far_x, 20.0), rel=1e-6)  # the paper's conditioning: no spurious gain from the beacon


def test_a_mixed_batch_gives_each_set_what_it_gives_alone():
    sets = [_geometry(k) for k in range(4)]
    s = np.stack([a for a, _ in sets])
    x = np.stack([b for _, b in sets])
    stds = np.array([[0.0] * 6, [np.inf] * 6, [30.0] * 6, [0.0, 5.0, np.inf, 1.0, 0.0, 2.0]])
    batch = clock_crlb(s, x, 20.0, stds)
    for k in range(4):
        alone = clock_crlb(s[k], x[k], 20.0, stds[k])
        np.testing.assert_array_equal(np.isinf(batch[k]), np.isinf(alone))
        np.testing.assert_allclose(batch[k][np.isfinite(alone)], alone[np.isfinite(alone)], rtol=1e-12)


@pytest.mark.parametrize("kwargs, message", [
    ({"clock_std": -1.0}, "clock_std"),
    ({"groups": [0, 0, 2, 2, 1, -1]}, "groups"),
    ({"groups": [0, 0, 2, 2, 2, 2]}, "without gaps"),
    ({"groups": [0, 1]}, "groups"),
    ({"beacon": [0, 0, 0], "beacon_sigma": 0.0}, "beacon_sigma"),
    ({"sigma_toa": -2.0}, "sigma_toa"),
    ({"sigma_toa": np.ones(5)}, "sigma_toa"),
    ({"clock_std": np.ones(4)}, "clock_std"),
    ({"clock_std": True}, "clock_std"),
    ({"beacon": [0, 0, 0], "beacon_sigma": np.ones(3)}, "beacon_sigma"),
])
def test_bad_clock_arguments_name_the_field(kwargs, message):
    s, x = _geometry(0)
    with pytest.raises(ValueError, match=message):
        clock_crlb(s, x, **({"sigma_toa": 20.0} | kwargs))


def test_the_clock_models_draw_the_offsets_their_statistics_say():
    rng = np.random.default_rng(7)
    n, dt = 20_000, 60.0
    gnss = ClockModel("disciplined", std_s=20e-9)
    off, _ = draw_clock_offsets(gnss, np.zeros((n, 2)), dt, rng)
    assert off.std() == pytest.approx(SPEED_OF_LIGHT * 20e-9, rel=0.03) == offset_std(gnss, 1e3)
    free = ClockModel("free-running", std_s=1e-9, drift_std_s=1e-11)
    state = np.zeros((n, 2))
    for _ in range(5):
        off, state = draw_clock_offsets(free, state, dt, rng)
    assert off.std() == pytest.approx(float(offset_std(free, 5 * dt)), rel=0.03)  # the integrated random walk
    before = rng.bit_generator.state
    off, state = draw_clock_offsets(ClockModel(), np.ones((3, 2)), dt, rng)
    assert rng.bit_generator.state == before and not off.any() and not state.any()  # synchronised: no draw


@pytest.mark.parametrize("kwargs, message", [
    ({"kind": "atomic"}, "kind"),
    ({"kind": "disciplined", "std_s": -1e-9}, "std_s"),
    ({"kind": "disciplined", "std_s": float("nan")}, "std_s"),
    ({"kind": "disciplined", "drift_std_s": 1e-12}, "drift_std_s"),
])
def test_bad_clock_models_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ClockModel(**kwargs)


@settings(max_examples=30)
@given(seed=SEEDS, sigma=st.floats(1.0, 100.0), sb=st.floats(0.1, 100.0))
def test_unknown_offsets_calibrated_by_a_beacon_are_white_noise_of_both(seed, sigma, sb):
    """A beacon of std sb pins every offset to sb: the bound of independent noise hypot(sigma, sb)."""
    s, x = _geometry(seed)
    want = crlb(s, x, np.hypot(sigma, sb))
    np.testing.assert_allclose(clock_crlb(s, x, sigma, np.inf, beacon=[0.0, 0.0, 0.0], beacon_sigma=sb), want,
                               rtol=1e-8, atol=1e-8 * np.abs(want).max())


def _rmse_ratio(fixes, x, p):
    return float(np.sqrt(np.mean(np.sum((fixes - x) ** 2, -1))) / np.sqrt(np.trace(p)))


def test_monte_carlo_rmse_meets_the_clock_bounds():
    """An efficient estimator (the ML fix of locate, told the noise it faces) reaches the new
    bounds: GNSS-disciplined clocks (20 ns), and free-running ones (300 m of offsets, as many
    times the timing noise) calibrated by a beacon, 2000 draws each, the emitter under the swarm."""
    rng = np.random.default_rng(11)
    s, x = _geometry(5)
    x = np.array([2e3, -1e3, 0.0])
    trials, sigma = 2000, 10.0
    true_r = np.linalg.norm(x - s, axis=-1)
    gnss = SPEED_OF_LIGHT * 20e-9
    offsets, _ = draw_clock_offsets(ClockModel("disciplined", std_s=20e-9), np.zeros((trials, 6, 2)), 1.0, rng)
    r = true_r + sigma * rng.standard_normal((trials, 6)) + offsets
    fixes = locate(np.broadcast_to(s, (trials, 6, 3)), r[:, :1] - r[:, 1:], sigma=np.full((trials, 6),
                                                                                          np.hypot(sigma, gnss)))
    assert 0.9 <= _rmse_ratio(fixes, x, clock_crlb(s, x, sigma, gnss)) <= 1.1
    # free-running clocks, 1 us each, corrected by a beacon heard at the same fix with 5 m of noise
    beacon, sb = np.array([0.0, 0.0, 0.0]), 5.0
    offsets = 300.0 * rng.standard_normal((trials, 6))
    r = true_r + sigma * rng.standard_normal((trials, 6)) + offsets
    rb = np.linalg.norm(beacon - s, axis=-1) + sb * rng.standard_normal((trials, 6)) + offsets
    dr = beacon_correction(r[:, :1] - r[:, 1:], rb[:, :1] - rb[:, 1:], s, beacon)
    fixes = locate(np.broadcast_to(s, (trials, 6, 3)), dr, sigma=np.full((trials, 6), np.hypot(sigma, sb)))
    bound = clock_crlb(s, x, sigma, np.inf, beacon=beacon, beacon_sigma=sb)
    assert 0.9 <= _rmse_ratio(fixes, x, bound) <= 1.1
    raw = locate(np.broadcast_to(s, (trials, 6, 3)), r[:, :1] - r[:, 1:], sigma=np.full((trials, 6), sigma))
    assert _rmse_ratio(raw, x, bound) > 5.0  # uncorrected, the offsets dominate


def test_bad_beacon_corrections_name_the_field():
    s, x = _geometry(0)
    with pytest.raises(ValueError, match="beacon_range_differences"):
        beacon_correction(np.zeros(5), np.zeros(4), s, x)
    with pytest.raises(ValueError, match="range_differences"):
        beacon_correction(np.full(5, np.nan), np.zeros(5), s, x)

"""Ground emitters: the altitude-constrained fix and its CRLB / GDOP."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tdoa_env import best_subsets, crlb, fisher_information, gdop, gdop_components, locate, range_differences
from tdoa_env.core import simulate_tdoa


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(4, 8), one_altitude=st.booleans(),
       h=st.floats(-500.0, 3000.0))
def test_noise_free_constrained_fix_is_exact(seed, n, one_altitude, h):
    rng = np.random.default_rng(seed)
    s = np.c_[rng.uniform(-3e4, 3e4, n), rng.uniform(-3e4, 3e4, n),
              np.full(n, 5000.0) if one_altitude else rng.uniform(4000.0, 1e4, n)]
    x = np.array([rng.uniform(-4e4, 4e4), rng.uniform(-4e4, 4e4), h])
    hd, _ = gdop_components(s, x, sigma_altitude=1.0)
    if not hd < 1e3:  # the horizontal geometry itself is degenerate (nearly collinear receivers)
        return
    fix = locate(s, range_differences(s, x), altitude=h, sigma_altitude=10.0)
    # exact data: the constrained optimum is the truth, to the conditioning of the set
    np.testing.assert_allclose(fix, x, atol=1e-6 * max(1.0, hd) * 1e3)


@pytest.mark.parametrize("n, one_altitude", [(4, True), (5, False), (6, True)])
def test_monte_carlo_horizontal_rmse_matches_constrained_crlb(n, one_altitude):
    rng = np.random.default_rng(7 + n)
    s = np.array([[0, 0, 5e3], [2e4, 0, 3e3], [0, 2e4, 8e3], [2e4, 2e4, 1e3], [1e4, -1e4, 6e3],
                  [-1e4, 1e4, 9e3]])[:n].astype(float)
    if one_altitude:
        s[:, 2] = 5e3
    x = np.array([1.2e4, 0.9e4, 0.0])
    trials, sigma_h = 20_000, 10.0
    dr, believed = simulate_tdoa(np.broadcast_to(s, (trials, n, 3)), x, rng, sigma_toa=1.0, sigma_pos=0.5)
    measured_h = x[2] + sigma_h * rng.standard_normal(trials)  # the surface height, known to sigma_h
    est = locate(believed, dr, prior=x, sigma=np.full(n, np.hypot(1.0, 0.5)), altitude=measured_h,
                 sigma_altitude=sigma_h)
    p = crlb(s, x, 1.0, 0.5, sigma_altitude=sigma_h)
    rmse_h = np.sqrt(np.mean(np.sum((est[:, :2] - x[:2]) ** 2, axis=-1)))
    assert 0.9 <= rmse_h / np.sqrt(p[0, 0] + p[1, 1]) <= 1.1
    rmse_z = np.sqrt(np.mean((est[:, 2] - x[2]) ** 2))
    assert 0.9 <= rmse_z / np.sqrt(p[2, 2]) <= 1.1


def test_constraint_adds_altitude_information_and_makes_one_altitude_sets_usable():
    rng = np.random.default_rng(0)
    s = np.c_[rng.uniform(0, 2e4, 6), rng.uniform(0, 1e5, 6), np.full(6, 5000.0)]
    x = np.array([8e4, 2e4, 0.0])
    for sa in (5.1, 10.0, 1e3):
        j = fisher_information(s, x, 50.0, 10.0, sigma_altitude=sa)
        np.testing.assert_allclose(j - fisher_information(s, x, 50.0, 10.0), np.diag([0, 0, sa**-2]), atol=1e-15)
        np.testing.assert_allclose(crlb(s, x, 50.0, 10.0, sa), np.linalg.inv(j), rtol=1e-8)
        assert gdop(s, x, 50.0, 10.0, sa) < gdop(s, x, 50.0, 10.0)
    # exactly one altitude, emitter in that plane: 3-D degenerate, constrained finite
    flat = s.copy()
    x_in_plane = np.array([8e4, 2e4, 5000.0])
    assert np.isinf(gdop(flat, x_in_plane)) and np.isfinite(gdop(flat, x_in_plane, sigma_altitude=10.0))
    # ranking by the constrained GDOP: each returned value is that set's constrained GDOP
    idx, val = best_subsets(s, x, top=5, sigma_toa=50.0, sigma_pos=10.0, sigma_altitude=10.0)
    np.testing.assert_allclose(val, gdop(s[idx], x, 50.0, 10.0, 10.0), rtol=1e-9)


def test_altitude_known_better_than_a_tenth_of_the_timing_std_is_used_at_that_tenth():
    # the review's case: 4 receivers at one altitude, sigma 30 m; at sigma_altitude <= 0.1 m the
    # constraint's information swamped the degeneracy test's scale and every set read as inf
    rng = np.random.default_rng(2)
    s = np.c_[rng.uniform(0, 2e4, 4), rng.uniform(0, 1e5, 4), np.full(4, 5000.0)]
    x = np.array([8e4, 2e4, 0.0])
    at_cap = gdop(s, x, 30.0, 0.0, sigma_altitude=3.0)  # 30 m / 10
    for sa in (1e-2, 1e-6, 1e-300):
        assert gdop(s, x, 30.0, 0.0, sigma_altitude=sa) == pytest.approx(at_cap, rel=1e-12)
        _, v = best_subsets(s, x, sigma_toa=30.0, sigma_altitude=sa)
        assert v[0] == pytest.approx(at_cap, rel=1e-9)
    assert np.isfinite(at_cap) and at_cap < gdop(s, x, 30.0, 0.0, sigma_altitude=30.0)
    fix = locate(s, range_differences(s, x), altitude=0.0, sigma_altitude=1e-6)
    np.testing.assert_allclose(fix, x, atol=1e-3)


def test_degenerate_sets_stay_inf_under_the_constraint():
    x = np.array([1e4, 1e4, 0.0])
    vertical_line = np.array([[0.0, 0.0, 1e3], [0.0, 0.0, 3e3], [0.0, 0.0, 6e3], [0.0, 0.0, 9e3]])
    coincident = np.array([[0.0, 0.0, 5e3]] * 4)
    on_emitter = np.array([[1e4, 1e4, 0.0], [0.0, 0.0, 5e3], [2e4, 0, 6e3], [0, 2e4, 7e3]])
    horizontal_line = np.array([[0.0, 0.0, 5e3], [1e4, 0.0, 5e3], [2e4, 0.0, 5e3], [3e4, 0.0, 5e3]])
    for s in (vertical_line, coincident, on_emitter):
        assert np.isinf(gdop(s, x, sigma_altitude=10.0))
        assert np.isinf(gdop_components(s, x, sigma_altitude=10.0)[0])
    # coincident receivers: the constrained fix says so (+inf), as the 3-D one does
    y = np.array([2e4, 3e4, 0.0])
    assert np.isinf(locate(coincident, range_differences(coincident, y), altitude=0.0, sigma_altitude=10.0)).all()
    # receivers on a horizontal line: no 3-D fix, but the known altitude leaves only the mirror
    # image across the line's vertical plane; the fix used to stall on that plane (4.8 km, 0, -210 m)
    assert np.isfinite(gdop(horizontal_line, y, sigma_altitude=10.0))
    assert np.isinf(locate(horizontal_line, range_differences(horizontal_line, y))).all()
    fix = locate(horizontal_line, range_differences(horizontal_line, y), altitude=0.0, sigma_altitude=10.0)
    mirror = y * [1, -1, 1]
    assert min(np.abs(fix - y).max(), np.abs(fix - mirror).max()) < 1.0
    with_prior = locate(horizontal_line, range_differences(horizontal_line, y), prior=y + 3e3, altitude=0.0,
                        sigma_altitude=10.0)
    np.testing.assert_allclose(with_prior, y, atol=1.0)
    _, val = best_subsets(np.stack([vertical_line, coincident]), np.stack([x, x]), sigma_altitude=10.0)
    assert np.isinf(val).all()


def test_bad_constraint_arguments_are_named():
    s = np.array([[0, 0, 5e3], [2e4, 0, 3e3], [0, 2e4, 8e3], [2e4, 2e4, 1e3]], dtype=float)
    x = np.array([1e4, 1e4, 0.0])
    dr = range_differences(s, x)
    with pytest.raises(ValueError, match="together"):
        locate(s, dr, altitude=0.0)
    with pytest.raises(ValueError, match="sigma_altitude"):
        locate(s, dr, altitude=0.0, sigma_altitude=0.0)
    with pytest.raises(ValueError, match="altitude"):
        locate(s, dr, altitude=np.nan, sigma_altitude=1.0)
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="sigma_altitude"):
            gdop(s, x, sigma_altitude=bad)


def test_constrained_batch_rows_equal_each_alone():
    rng = np.random.default_rng(3)
    s = np.stack([np.c_[rng.uniform(0, 2e4, 5), rng.uniform(0, 1e5, 5),
                        np.full(5, 5e3) if i % 2 else rng.uniform(1e3, 9e3, 5)] for i in range(5)])
    x = np.c_[rng.uniform(5e4, 9e4, 5), rng.uniform(0, 1e5, 5), np.zeros(5)]
    dr = range_differences(s, x) + rng.normal(0, 30.0, (5, 4))
    alt = np.array([0.0, 10.0, -5.0, 0.0, 100.0])
    batch = locate(s, dr, prior=x, sigma=np.full(5, 50.0), altitude=alt, sigma_altitude=np.full(5, 10.0))
    for i in range(5):
        one = locate(s[i], dr[i], prior=x[i], sigma=np.full(5, 50.0), altitude=alt[i], sigma_altitude=10.0)
        np.testing.assert_allclose(batch[i], one, rtol=0, atol=1e-6)  # LM steps round differently in a batch


def test_envs_pass_their_checkers_with_the_constraint_on():
    import warnings

    import gymnasium as gym
    from pettingzoo.test import parallel_api_test

    import tdoa_env
    from tdoa_env import ScenarioConfig, TdoaSwarmEnv

    cfg = ScenarioConfig.from_spec("paper-ground")
    assert cfg.altitude_constraint and cfg.sigma_altitude == 10.0
    with pytest.raises(ValueError, match="emitter_waypoints"):  # an emitter off the known surface
        ScenarioConfig(altitude_constraint=True, ground_altitude=1000.0)
    with pytest.raises(ValueError, match="altitude_constraint"):
        ScenarioConfig(altitude_constraint=1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym.utils.env_checker.check_env(TdoaSwarmEnv(cfg), skip_render_check=True)
    assert not caught, [str(w.message) for w in caught]
    small = ScenarioConfig(n_uavs=8, duration=1200.0, altitude_constraint=True)
    parallel_api_test(tdoa_env.parallel_env(config=small), num_cycles=10)
    # the constrained fix is what the env reports: far below the 3-D error of one-altitude swarms
    a, b = TdoaSwarmEnv(cfg, selection="fixed"), TdoaSwarmEnv(ScenarioConfig(), selection="fixed")
    ea, eb = [], []
    a.reset(seed=10000)
    b.reset(seed=10000)
    for _ in range(20):
        ia, ib = a.step(np.zeros((20, 3)))[4], b.step(np.zeros((20, 3)))[4]
        ea.append(ia["fix_error_m"])
        eb.append(ib["fix_error_m"])
        assert abs(ia["fix"][2]) < 100.0  # on the ground, to a few altitude stds
        assert ia["gdop"] < ib["gdop"]  # the constraint only adds information
    assert np.mean(ea) < 0.5 * np.mean(eb)


def test_far_minimum_along_the_asymptotes_is_not_taken_over_the_prior():
    # paper-ground, seed 10013, greedy-gradient, step 3: the lowest-cost constrained candidate was
    # 1,900 km off (a far minimum fitting the data about as well); the prior now tells them apart
    from baselines.planner import GreedyGradientPlanner
    from tdoa_env import ScenarioConfig, TdoaSwarmEnv

    cfg = ScenarioConfig.from_spec("paper-ground")
    env = TdoaSwarmEnv(cfg)
    env.reset(seed=10013)
    pol = GreedyGradientPlanner()
    pol.reset(cfg, env.subset_table, np.random.default_rng(0))
    errors = [env.step(pol.act(env.swarm_view())[0])[4]["fix_error_m"] for _ in range(6)]
    assert max(errors) < 5_000.0, errors

"""The measurement errors in the simulation (docs/errors.md): clocks, a heterogeneous swarm, NLOS
links and the robust locator, as the scenario fields switch them on.

The library's maths (clock_crlb, locate_robust) is tested in test_clocks.py and test_nlos.py;
here: that the envs' bound is that maths, that the draws are those of the ideal scenario when
the errors are off, and that bad fields are refused by name.
"""

import numpy as np
import pytest

from baselines import harness
from tdoa_env import (
    ReceiverClass,
    ScenarioConfig,
    clock_crlb,
    clock_known_std,
    draw_reset,
    draw_step,
    reset_state,
    scenario_best_subsets,
    scenario_crlb,
    sigma_pos_for,
    sigma_toa_for,
    since_sync,
    stack_draws,
    step_state,
    subset_table,
    uav_timing_std,
)

MIXED = ScenarioConfig.from_spec("mixed-swarm")


def _episode(cfg, seed, method="greedy-gradient"):
    return harness.run_episode(method, cfg, seed=seed)


# ---------------------------------------------------------------- errors off: today's episodes
@pytest.mark.parametrize("changes", [
    {"locator": "robust"},  # sets of 4: the robust fix is the ordinary one
    {"beacon": (10_000.0, 50_000.0, 0.0)},  # synchronised clocks: the beacon is not used
    {"nlos_mean_bias": 2000.0},  # no NLOS link
])
def test_error_fields_that_change_nothing_leave_the_episode_bit_identical(changes):
    cfg = ScenarioConfig.from_spec("paper-ground")
    base, changed = _episode(cfg, 3), _episode(cfg.replace(**changes), 3)
    for key in ("error", "track_error", "gdop"):
        np.testing.assert_array_equal(base[key], changed[key], err_msg=key)


def test_receiver_classes_equal_to_the_scenario_give_the_same_episode():
    """A class declared with the scenario's own sigma_toa: no new draw, the same bound."""
    cfg = ScenarioConfig.from_spec("paper-ground")
    same = cfg.replace(receivers=(ReceiverClass(count=5, sigma_toa=cfg.sigma_toa),))
    a, b = _episode(cfg, 4), _episode(same, 4)
    for key in ("error", "track_error", "gdop"):
        np.testing.assert_allclose(a[key], b[key], rtol=1e-9, err_msg=key)


def test_the_ideal_scenario_draws_nothing_more():
    cfg = ScenarioConfig()
    keys_reset = set(draw_reset(cfg, np.random.default_rng(0)))
    keys_step = set(draw_step(cfg, np.random.default_rng(0)))
    assert not {"clock", "beacon", "nlos_uniform", "nlos_exponential"} & (keys_reset | keys_step)
    for preset, extra in (("clocks", {"clock"}), ("mixed-swarm", {"clock"}), ("nlos", {"nlos_uniform",
                                                                                        "nlos_exponential"})):
        c = ScenarioConfig.from_spec(preset)
        ideal = c.replace(clock="synchronised", clock_std=0.0, clock_drift_std=0.0, receivers=(),
                          nlos_probability=0.0, nlos_elevation_scale=0.0)
        d, d0 = draw_step(c, np.random.default_rng(7)), draw_step(ideal, np.random.default_rng(7))
        assert set(d) - set(d0) == extra
        for key in d0:  # the ideal draws come first, unchanged
            np.testing.assert_array_equal(d[key], d0[key])


# ---------------------------------------------------------------- the bound is clock_crlb's
def _swarm(cfg, seed):
    rng = np.random.default_rng(seed)
    state, _ = reset_state(cfg, stack_draws([draw_reset(cfg, rng)]))
    return state


@pytest.mark.parametrize("step", [0, 1, 7, 10, 33])
def test_the_scenario_bound_is_clock_crlb_with_each_uav_its_own_clock(step):
    cfg = MIXED.replace(altitude_constraint=False)  # clock_crlb is the 3-D bound
    state = _swarm(cfg, 0)
    members = np.array([[0, 3, 7, 12], [1, 4, 5, 19], [8, 9, 10, 11]])
    sensors = state.uav_pos[0][members]
    x = state.emitter_pos[0]
    got = scenario_crlb(cfg, sensors, np.broadcast_to(x, (3, 3)), members, np.full(3, step))
    timing = uav_timing_std(cfg)[members]
    known = clock_known_std(cfg, np.array([step]))[0][members]
    want = clock_crlb(sensors, x, timing, known, None, cfg.sigma_pos)
    np.testing.assert_allclose(got, want, rtol=1e-9)
    # the free-running UAVs' offsets grow between syncs: 10 steps of 60 s is the sync interval
    assert (known[members >= 4] > 0).all() == (step % 10 != 0)


def test_with_a_beacon_the_bound_is_clock_crlb_with_unknown_offsets_and_the_beacon():
    cfg = ScenarioConfig.from_spec("clocks").replace(altitude_constraint=False, beacon=(10_000.0, 50_000.0, 0.0),
                                                     beacon_sigma=20.0)
    state = _swarm(cfg, 1)
    members = np.array([[0, 1, 2, 3, 4]])
    sensors = state.uav_pos[0][members]
    got = scenario_crlb(cfg, sensors, state.emitter_pos, members, np.array([5]))
    projected = sigma_pos_for(cfg, sensors, state.emitter_pos)  # a position error along u_e - u_b
    assert projected.shape == (1, 5) and 0 < projected.max() <= 2 * cfg.sigma_pos
    want = clock_crlb(sensors, state.emitter_pos[0], cfg.sigma_toa, np.inf, None, projected,
                      beacon=np.array(cfg.beacon), beacon_sigma=cfg.beacon_sigma)
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_the_ranking_of_a_mixed_swarm_is_the_exhaustive_argmin_of_its_bound():
    """Each row of a mixed batch of swarms (two steps) ranks by the per-UAV bound alone."""
    cfg = MIXED
    states = [_swarm(cfg, s) for s in (2, 3)]
    pos = np.concatenate([s.uav_pos for s in states])
    x = np.concatenate([s.emitter_pos for s in states])
    steps = np.array([3, 17])
    table = subset_table(cfg)
    best, value = scenario_best_subsets(cfg, pos, x, 1, table, steps)
    for b in range(2):
        sets = table.indices
        g = np.sqrt(np.trace(scenario_crlb(cfg, pos[b][sets], x[b], sets, steps[b]), axis1=-2, axis2=-1))
        assert tuple(best[b, 0]) == tuple(sets[np.argmin(g)])
        assert value[b, 0] == pytest.approx(g.min(), rel=1e-9)
        alone, _ = scenario_best_subsets(cfg, pos[b], x[b], 1, table, steps[b])
        assert tuple(alone[0]) == tuple(best[b, 0])


def test_the_good_receivers_are_chosen_when_they_are_worth_it():
    """On mixed-swarm most first sets hold at least 2 of the 4 good receivers (UAVs 0-3)."""
    held = [np.isin(_swarm(MIXED, s).selected[0], np.arange(4)).sum() for s in range(10)]
    assert np.mean(held) >= 2, held


def test_receivers_that_differ_need_their_indices():
    state = _swarm(MIXED, 0)
    sensors = state.uav_pos[0][:4]
    with pytest.raises(ValueError, match="members"):
        sigma_toa_for(MIXED, sensors, state.emitter_pos[0], None, 3)
    with pytest.raises(ValueError, match="step"):
        sigma_toa_for(ScenarioConfig.from_spec("clocks"), sensors, state.emitter_pos[0])


# ---------------------------------------------------------------- the simulation's errors
@pytest.mark.parametrize("preset, changes", [
    ("clocks", {}),
    ("clocks", {"beacon": (10_000.0, 50_000.0, 0.0), "beacon_sigma": 20.0}),
    # timing far below the position error: the beacon's correction carries it along u_e - u_b
    ("clocks", {"beacon": (-60_000.0, 50_000.0, 0.0), "beacon_sigma": 2.0, "sigma_toa": 2.0, "sigma_pos": 30.0}),
    ("mixed-swarm", {}),
])
def test_the_fix_errors_of_free_running_clocks_match_their_bound(preset, changes):
    """Monte Carlo through the simulation: with the swarm held still, the fixes' RMS error over
    their bound (GDOP at the truth) is ~1 at every phase of the clocks' sync cycle, with and
    without a beacon, in a mixed swarm too (the ground constraint's estimator: the 3-D one is
    not efficient 80 km out, 0.90-0.95 of its bound with synchronised clocks too, docs/errors.md)."""
    cfg = ScenarioConfig.from_spec(preset).replace(emitter_motion="static", duration=600.0, **changes)
    b = 400
    rngs = [np.random.default_rng(s) for s in range(b)]
    state, _ = reset_state(cfg, stack_draws([draw_reset(cfg, r) for r in rngs]))
    same = {name: np.broadcast_to(getattr(state, name)[:1], getattr(state, name).shape).copy()
            for name in ("uav_pos", "emitter_pos", "fixed_set", "selected")}
    state = state.replace(**same)
    ratios = []
    for _ in range(9):
        draws = stack_draws([draw_step(cfg, r) for r in rngs])
        state, out = step_state(cfg, state, np.zeros((b, cfg.n_uavs, 3)), draws, selection="fixed")
        err = np.linalg.norm(state.fix - state.emitter_pos, axis=-1)
        ratios.append(np.sqrt(np.mean(err**2)) / out.gdop[0])
    assert 0.9 <= np.median(ratios) <= 1.1, np.round(ratios, 2)


def test_the_robust_locator_beats_the_ordinary_one_under_nlos():
    cfg = ScenarioConfig.from_spec("nlos").replace(duration=1800.0)  # 30 steps: the suite's time
    robust = np.concatenate([_episode(cfg, s, "greedy-gradient")["error"][1:] for s in range(3)])
    plain = np.concatenate([_episode(cfg.replace(locator="ordinary"), s, "greedy-gradient")["error"][1:]
                            for s in range(3)])
    assert np.median(robust) < 0.7 * np.median(plain), (np.median(robust), np.median(plain))


# ---------------------------------------------------------------- bad fields
@pytest.mark.parametrize("changes, field", [
    ({"clock": "atomic"}, "clock"),
    ({"clock": "disciplined", "clock_std": -1e-9}, "clock_std"),
    ({"clock": "synchronised", "clock_std": 1e-9}, "clock_std"),
    ({"clock": "disciplined", "clock_drift_std": 1e-12}, "clock_drift_std"),
    ({"nlos_probability": 1.5}, "nlos_probability"),
    ({"nlos_probability": -0.1}, "nlos_probability"),
    ({"nlos_mean_bias": 0.0}, "nlos_mean_bias"),
    ({"beacon_sigma": 0.0}, "beacon_sigma"),
    ({"beacon": (1.0, 2.0)}, "beacon"),
    ({"no_fly_zones": ((10_000.0, 50_000.0, 5_000.0),), "beacon": (11_000.0, 50_000.0, 0.0)}, "beacon"),
    ({"n_select": 21}, "n_select"),
    ({"locator": "ransac"}, "locator"),
    ({"receivers": ({"count": 25, "sigma_toa": 10.0},)}, "receivers"),
    ({"receivers": ({"count": 2, "sigma_toa": -1.0},)}, r"receivers\[0\]\.sigma_toa"),
    ({"receivers": ({"count": 2, "sigma_toa": 1.0, "clock": "disciplined", "clock_std": 2.0},)},
     r"receivers\[0\]\.clock_std"),
    ({"receivers": ({"count": 2, "sigma": 1.0},)}, r"receivers\[0\] key"),
    ({"receivers": ({"count": 0, "sigma_toa": 1.0},)}, r"receivers\[0\]\.count"),
    ({"sigma_pos": 0.0, "receivers": ({"count": 2, "sigma_toa": 0.0},)}, r"receivers\[0\]\.sigma_toa and sigma_pos"),
])
def test_bad_error_fields_name_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        ScenarioConfig().replace(**changes)


def test_receiver_classes_survive_toml(tmp_path):
    path = tmp_path / "mixed.toml"
    MIXED.to_toml(path)
    again = ScenarioConfig.from_toml(path)
    assert again == MIXED and again.receivers[0].clock == "disciplined"
    assert [c.sigma_toa for c in again.uav_classes] == [15.0] * 4 + [50.0] * 16


def test_the_quality_observation_shows_who_measures_well():
    from tdoa_env import TdoaSwarmEnv

    env = TdoaSwarmEnv(MIXED, observation="relative-quality")
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample() * 0)
    r = env.observation_space.shape[-1] - 1 - MIXED.n_select - 4  # the relative features' count
    own = obs[:, r]
    assert obs.shape == (MIXED.n_uavs, r + 1 + MIXED.n_select + 4)
    assert (own[:4] < 0).all() and (own[4:] > 0).all()  # 15 m receivers beat sigma_eff = 51 m; the rest do not
    ideal, _ = TdoaSwarmEnv("paper", observation="relative-quality").reset(seed=0)
    assert not ideal[:, r:].any()  # every receiver the scenario's: quality 0


def test_syncs_are_counted_through_rounding():
    """step * dt can land a rounding below a multiple of the interval (0.7 * 3 = 2.0999...)."""
    cfg = ScenarioConfig.from_spec("clocks").replace(dt=0.7, duration=70.0, sync_interval=2.1)
    t = since_sync(cfg, np.arange(10))
    np.testing.assert_allclose(t, [0.0, 0.7, 1.4] * 3 + [0.0], atol=1e-9)
    rng = np.random.default_rng(0)
    state = np.zeros((20_000, cfg.n_uavs, 2))
    from tdoa_env import advance_clocks

    for step in range(7):
        offsets, state = advance_clocks(cfg, state, np.full(20_000, step), rng.standard_normal(state.shape))
        known = clock_known_std(cfg, np.array([step]))[0, 0]
        if known > 0:
            assert offsets.std() == pytest.approx(known, rel=0.03), step
        else:
            assert not offsets.any(), step


def test_nlos_grows_at_grazing_angles_above_and_below():
    from tdoa_env import nlos_bias

    cfg = ScenarioConfig().replace(nlos_probability=0.1, nlos_elevation_scale=0.05)
    sensors = np.array([[0.0, 0.0, 3000.0]])
    u = np.full((200_000, 1), 0.5)  # exactly p(link) decides: bias where 0.5 < p
    for z, blocked in ((0.0, False), (2999.0, True), (3001.0, True), (6000.0, False)):
        b = nlos_bias(cfg, sensors, np.array([60_000.0, 0.0, z]), u[:1], np.ones((1, 1)))
        assert bool(b[0, 0] > 0) == blocked, z  # grazing links (emitter at the UAV's height) are blocked


def test_a_quality_model_checked_on_other_receivers_warns_by_name():
    """A relative-quality model's scales include the receivers and the clock kind (not numbers):
    checking it against another scenario warns with their values (it crashed formatting them)."""
    from types import SimpleNamespace

    from agents.policy import ModelPolicy
    from tdoa_env.envs.interface import observation_space_of

    model = SimpleNamespace(observation_space=observation_space_of(MIXED, "relative-quality", True),
                            action_space=SimpleNamespace(shape=(3,)))
    policy = ModelPolicy.from_model(model, {"env": "parallel", "observation": "relative-quality",
                                            "scenario": MIXED.to_dict()})
    with pytest.warns(UserWarning, match="receivers") as caught:
        policy.check(ScenarioConfig.from_spec("clocks"))
    assert "ReceiverClass(count=4" in str(caught[0].message)
    with pytest.warns(UserWarning, match="clock 'free-running' -> 'disciplined'"):
        policy.check(MIXED.replace(clock="disciplined", clock_std=2e-8, clock_drift_std=0.0))

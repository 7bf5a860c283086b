"""The set size chosen per step (``n_select_max``, ``receiver_cost``; docs/errors.md): the value
of a receiver beyond n_select (tdoa_env.core.redundancy), the greedy support, the simulation
measuring with sets of several sizes in one batch, and the envs' infos, reward and checkers."""

import itertools
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

import tdoa_env
from baselines import harness
from tdoa_env import (
    ScenarioConfig,
    TdoaSwarmEnv,
    augment_sets,
    draw_reset,
    draw_step,
    failure_probability,
    measuring_sets,
    member_mask,
    nlos_link_probability,
    reset_state,
    scenario_gdop,
    set_value,
    stack_draws,
    step_state,
    subset_table,
    tolerated_outliers,
)
from tdoa_env.envs.rewards import gdop_reward

SMALL = ScenarioConfig(n_uavs=8, duration=600.0, n_select_max=6)  # 10 steps
NLOS = ScenarioConfig.from_spec("nlos").replace(n_select=4, n_select_max=8, receiver_cost=0.02)


# ---------------------------------------------------------------- the fields
@pytest.mark.parametrize("changes, field", [
    ({"n_select_max": 4}, "n_select_max"),  # not above n_select
    ({"n_select_max": 3}, "n_select_max"),
    ({"n_select_max": 9}, "n_select_max"),  # above 8
    ({"n_uavs": 6, "n_select_max": 7}, "n_select_max"),  # above n_uavs
    ({"n_select_max": 6.0}, "n_select_max"),
    ({"n_select_max": 6, "receiver_cost": -0.1}, "receiver_cost"),
    ({"n_select_max": 6, "receiver_cost": 11.0}, "receiver_cost"),
    ({"n_select_max": 6, "receiver_cost": float("nan")}, "receiver_cost"),
    ({"receiver_cost": 0.1}, "receiver_cost"),  # a price with nothing to buy
])
def test_bad_set_size_fields_name_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        ScenarioConfig(**changes)


def test_the_fields_round_trip_through_toml(tmp_path):
    path = tmp_path / "s.toml"
    NLOS.to_toml(path)
    assert ScenarioConfig.from_toml(path) == NLOS
    assert (NLOS.set_size_max, NLOS.n_support) == (8, 4)
    assert (ScenarioConfig().set_size_max, ScenarioConfig().n_support) == (4, 0)


# ---------------------------------------------------------------- the value of a receiver
def test_tolerated_outliers():
    assert [tolerated_outliers(n, "robust") for n in range(4, 9)] == [0, 0, 1, 2, 3]
    assert [tolerated_outliers(n, "robust", ground=True) for n in range(4, 9)] == [0, 1, 2, 3, 4]
    assert [tolerated_outliers(n, "ordinary", True) for n in range(4, 9)] == [0] * 5
    with pytest.raises(ValueError, match="ground"):
        tolerated_outliers(6, "robust", 1)
    for bad in (3, 5.0, True):
        with pytest.raises(ValueError, match="n must"):
            tolerated_outliers(bad, "robust")
    with pytest.raises(ValueError, match="locator"):
        tolerated_outliers(6, "lucky")


def _brute_failure(p, tolerated):
    total = 0.0
    for pattern in itertools.product((0, 1), repeat=len(p)):
        if sum(pattern) > tolerated:
            total += np.prod([pi if b else 1 - pi for pi, b in zip(p, pattern, strict=True)])
    return total


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8), st.integers(0, 8))
def test_failure_probability_is_the_poisson_binomial_tail(p, tolerated):
    got = failure_probability(np.array(p), tolerated)
    assert got.shape == ()
    np.testing.assert_allclose(got, _brute_failure(p, tolerated), atol=1e-12)


def test_failure_probability_rows_equal_alone_and_bad_input_is_refused():
    rng = np.random.default_rng(0)
    p = rng.random((5, 3, 6))
    batched = failure_probability(p, 1)
    for i, j in itertools.product(range(5), range(3)):
        assert batched[i, j] == failure_probability(p[i, j], 1)
    for bad in (np.array([0.2, 1.5]), np.array([np.nan, 0.1]), np.array(0.3)):
        with pytest.raises(ValueError, match="p must"):
            failure_probability(bad, 0)
    with pytest.raises(ValueError, match="tolerated"):
        failure_probability(np.array([0.1, 0.2]), -1)


def test_set_value_without_nlos_is_log_gdop_plus_the_price():
    g = np.array([100.0, 30.0, np.inf, 0.0])
    v = set_value(g, 0.0, np.array([0, 2, 1, 0]), 1000.0, 50.0, 0.05)
    np.testing.assert_allclose(v[:2], [2.0, np.log10(30.0) + 0.1], rtol=1e-15)
    assert np.isposinf(v[2:]).all()  # degenerate: never chosen over a set that fixes
    # The failure term grows with the failure probability and vanishes with it.
    q = np.linspace(0, 1, 11)
    vq = set_value(100.0, q, 0, 1000.0, 50.0, 0.0)
    assert vq[0] == 2.0 and np.all(np.diff(vq) > 0)


# ---------------------------------------------------------------- the greedy support
def _swarms(cfg, seeds):
    """Swarms after 3 steps of greedy-gradient flight (not the start line), their tracks."""
    states = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        pos = np.asarray(draw_reset(cfg, rng)["uav_pos"]) + rng.normal(0, 3000, (cfg.n_uavs, 3)) * [1, 1, 0.2]
        states.append(pos)
    pos = np.stack(states)
    em = np.array([[80_000.0, 20_000.0, 0.0]]) + np.random.default_rng(1).normal(0, 5000, (len(seeds), 3)) * [1, 1, 0]
    return pos, em


def _best_core(cfg, pos, em):
    from tdoa_env import scenario_best_subsets
    return scenario_best_subsets(cfg, pos, em, 1, subset_table(cfg), np.zeros(len(pos), dtype=np.int64))[0][:, 0]


def test_without_price_or_nlos_every_support_slot_is_used():
    """More receivers never raise the GDOP: with nothing to pay, the largest set."""
    cfg = ScenarioConfig(n_select_max=7)
    pos, em = _swarms(cfg, range(6))
    core = _best_core(cfg, pos, em)
    support, value = augment_sets(cfg, pos, em, core, 0)
    assert (support >= 0).all() and support.shape == (6, 3)
    full = measuring_sets(core, support)
    assert all(len(set(r)) == 7 for r in full)
    g = scenario_gdop(cfg, pos[np.arange(6)[:, None], full], em)
    np.testing.assert_allclose(value, np.log10(g), rtol=1e-12)
    assert (g < scenario_gdop(cfg, pos[np.arange(6)[:, None], core], em)).all()


def test_a_high_price_buys_no_support():
    cfg = ScenarioConfig(n_select_max=7, receiver_cost=5.0)
    pos, em = _swarms(cfg, range(4))
    support, _ = augment_sets(cfg, pos, em, _best_core(cfg, pos, em), 0)
    assert (support == -1).all()


@pytest.mark.parametrize("cfg", [ScenarioConfig(n_uavs=9, n_select_max=7, receiver_cost=0.03),
                                 ScenarioConfig.from_spec("nlos").replace(n_uavs=9, n_select=4, n_select_max=7,
                                                                          receiver_cost=0.01)],
                         ids=["ideal", "nlos"])
def test_the_support_against_every_superset_of_the_set(cfg):
    """The value the greedy chain keeps: its own set's (recomputed), never below the best of all
    supersets of the core up to set_size_max (the exhaustive optimum), equal to it at one more
    receiver (the first link of the chain is exhaustive), and never above the core's own."""
    pos, em = _swarms(cfg, range(8))
    core = _best_core(cfg, pos, em)
    support, value = augment_sets(cfg, pos, em, core, 0)
    tol = 1e-12
    for b in range(len(pos)):
        outside = [u for u in range(cfg.n_uavs) if u not in core[b]]
        values = {}
        for extra in range(cfg.n_support + 1):
            for add in itertools.combinations(outside, extra):
                s = np.concatenate([core[b], np.array(add, dtype=int)])
                values[add] = _value(cfg, pos[b], em[b], s)
        used = tuple(int(u) for u in support[b] if u >= 0)
        assert value[b] == pytest.approx(values[used], abs=tol)
        assert value[b] >= min(values.values()) - tol
        assert value[b] <= values[()] + tol
        best_one = min(v for add, v in values.items() if len(add) <= 1)
        assert value[b] <= best_one + tol


def _value(cfg, pos, em, members):
    sensors = pos[members]
    g = scenario_gdop(cfg, sensors[None], em[None], members[None], np.zeros(1, dtype=np.int64))[0]
    q = 0.0
    sigma = cfg.sigma_eff
    if cfg.nlos_probability > 0 or cfg.nlos_elevation_scale > 0:
        p = nlos_link_probability(cfg, sensors, em)
        q = failure_probability(p, tolerated_outliers(len(members), cfg.locator, cfg.altitude_constraint))
    return float(set_value(g, q, len(members) - cfg.n_select, cfg.nlos_mean_bias, sigma, cfg.receiver_cost))


def test_augment_rows_equal_alone():
    cfg = NLOS
    pos, em = _swarms(cfg, range(5))
    core = _best_core(cfg, pos, em)
    steps = np.array([0, 3, 7, 1, 2])
    support, value = augment_sets(cfg, pos, em, core, steps)
    for b in range(5):
        s1, v1 = augment_sets(cfg, pos[b:b + 1], em[b:b + 1], core[b:b + 1], steps[b:b + 1])
        np.testing.assert_array_equal(s1[0], support[b])
        assert v1[0] == value[b]


# ---------------------------------------------------------------- the simulation
def _run(cfg, seeds, steps, selection="best", scores=None):
    rngs = [np.random.default_rng(s) for s in seeds]
    table = subset_table(cfg)
    state, _ = reset_state(cfg, stack_draws([draw_reset(cfg, r) for r in rngs]), table)
    outs = []
    for _ in range(steps):
        action = np.zeros((len(seeds), cfg.n_uavs, 3))
        state, out = step_state(cfg, state, action, stack_draws([draw_step(cfg, r) for r in rngs]), selection,
                                scores, table)
        outs.append(out)
    return state, outs


def test_a_batch_of_several_set_sizes_gives_each_episode_what_it_gives_alone():
    cfg = NLOS.replace(duration=600.0, receiver_cost=0.17)  # a price at which these swarms take 7 or 8
    seeds = [0, 1, 2, 3]
    _, batched = _run(cfg, seeds, 4)
    sizes = np.array([o.set_size for o in batched])
    assert len(np.unique(sizes)) > 1, "the batch should hold sets of several sizes"
    for i, seed in enumerate(seeds):
        _, alone = _run(cfg, [seed], 4)
        for a, o in zip(alone, batched, strict=True):
            for key in ("gdop", "gdop_estimate", "fix_error", "track_error", "selected", "support"):
                np.testing.assert_array_equal(getattr(a, key)[0], getattr(o, key)[i], err_msg=key)


def test_the_gdop_reported_is_the_measuring_sets():
    cfg = NLOS.replace(duration=300.0)
    state, outs = _run(cfg, [3, 4], 5)
    full = measuring_sets(state.selected, state.support)
    for b in range(2):
        members = full[b][full[b] >= 0]
        assert len(members) == outs[-1].set_size[b] and len(set(members)) == len(members)
        g = scenario_gdop(cfg, state.uav_pos[b][members][None], state.emitter_pos[b][None], members[None],
                          state.step[b:b + 1])[0]
        assert outs[-1].gdop[b] == pytest.approx(g, rel=1e-12)
        assert member_mask(state.selected, state.support, cfg.n_uavs)[b].sum() == len(members)


def test_the_fix_uses_every_receiver_of_the_set():
    """Sets of 8 at no price, with the ground constraint (an efficient estimator): the fixes'
    RMS error over the 8-receiver bound is 1.00 (360 fixes; 1.24 if the fix used the core's 4
    alone, whose bound is 1.28 times the 8's here, at their own 0.96)."""
    cfg = ScenarioConfig.from_spec("paper-ground").replace(n_select_max=8, duration=600.0)
    _, outs = _run(cfg, list(range(40)), 10)
    ratio = np.concatenate([o.fix_error / o.gdop for o in outs[1:]])
    assert (np.array([o.set_size for o in outs]) == 8).all()
    rms = np.sqrt(np.mean(ratio ** 2))
    assert 0.88 < rms < 1.12, rms


def test_bids_choose_the_support_and_fixed_sets_take_none():
    cfg = SMALL
    scores = np.tile(np.array([0.9, 0.8, 0.7, 0.6, 0.5, -0.2, 0.4, -0.9]), (2, 1))
    _, outs = _run(cfg, [0, 1], 2, "scores", scores)
    np.testing.assert_array_equal(outs[-1].selected, [[0, 1, 2, 3]] * 2)
    np.testing.assert_array_equal(outs[-1].support, [[4, 6]] * 2)  # the next bids above 0, ascending
    _, outs = _run(cfg, [0], 2, "fixed")
    assert (outs[-1].support == -1).all() and outs[-1].set_size[0] == 4


def test_without_the_field_the_support_is_empty_and_the_draws_are_todays():
    cfg = ScenarioConfig(n_uavs=8, duration=300.0)
    state, outs = _run(cfg, [0], 2)
    assert state.support.shape == (1, 0) and outs[-1].set_size[0] == 4
    assert draw_step(cfg, np.random.default_rng(0))["toa"].shape == (4,)
    assert draw_step(SMALL, np.random.default_rng(0))["toa"].shape == (6,)


# ---------------------------------------------------------------- the envs
def test_gymnasium_and_pettingzoo_checkers_with_a_chosen_set_size():
    for selection in ("best", "action", "screened"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            env = TdoaSwarmEnv(SMALL, selection=selection)
            gym.utils.env_checker.check_env(env, skip_render_check=True)
    parallel_api_test(tdoa_env.parallel_env(config=SMALL), num_cycles=10)


def test_the_env_reports_the_set_and_charges_its_price():
    env = TdoaSwarmEnv(NLOS.replace(duration=600.0), reward="accuracy")
    env.reset(seed=2)
    sizes = []
    for _ in range(5):
        _, reward, _, _, info = env.step(np.zeros(env.action_space.shape))
        size = info["set_size"]
        sizes.append(size)
        assert info["selected_mask"].sum() == size == 4 + (info["support"] >= 0).sum()
        expected = gdop_reward(env.config, np.array([info["gdop"]]))[0] - 0.02 * (size - 4)
        assert reward == pytest.approx(expected, rel=1e-12)
    assert max(sizes) > 4


def test_a_planner_flies_a_task_with_the_set_size_chosen():
    res = harness.run_episode("substitute-safe", NLOS.replace(duration=600.0), seed=1)
    assert np.isfinite(res["error"]).all()


def test_plan_names_every_receiver_that_will_measure():
    from baselines.planning import plan
    cfg = ScenarioConfig.from_spec("paper-ground").replace(n_select_max=7)
    pos = np.asarray(draw_reset(cfg, np.random.default_rng(0))["uav_pos"])
    p = plan("greedy-gradient", pos, [80_000.0, 20_000.0, 0.0], scenario=cfg)
    assert len(p.selected) == 7 and len(set(p.selected.tolist())) == 7
    g = scenario_gdop(cfg, p.next_positions[p.selected][None], p.predicted_emitter[None], p.selected[None],
                      np.ones(1, dtype=np.int64))[0]
    assert p.gdop_m == pytest.approx(g, rel=1e-12)


def test_a_price_no_receiver_is_worth_gives_the_episode_without_the_field():
    """The support's draws come after every other: a step without support draws what the
    scenario without n_select_max draws (common random numbers across set-size settings)."""
    for preset in ("nlos", "clocks", "manoeuvring"):
        base = ScenarioConfig.from_spec(preset).replace(n_select=4, duration=480.0, beacon=(), sync_interval=0.0)
        never = base.replace(n_select_max=7, receiver_cost=10.0)
        a, b = harness.run_episode("greedy-gradient", base, seed=5), harness.run_episode("greedy-gradient", never,
                                                                                          seed=5)
        assert (b["set_size"] == 4).all()
        for key in ("error", "track_error", "gdop", "reward"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{preset} {key}")


def test_the_first_draws_of_a_step_are_those_without_the_field():
    base = ScenarioConfig.from_spec("nlos").replace(n_select=4)
    a = draw_step(base, np.random.default_rng(3))
    b = draw_step(base.replace(n_select_max=8), np.random.default_rng(3))
    for key, v in a.items():
        np.testing.assert_array_equal(np.asarray(b[key])[: np.shape(v)[0]] if np.ndim(v) else b[key], v, err_msg=key)
    assert b["toa"].shape == (8,) and b["pos_noise"].shape == (8, 3) and b["nlos_uniform"].shape == (8,)


def test_member_mask_takes_any_leading_axes():
    sel = np.array([[[0, 1, 2, 3], [4, 5, 6, 7]]] * 2)  # (2, 2, 4)
    sup = np.array([[[5, -1], [-1, -1]], [[8, 9], [0, -1]]])
    mask = member_mask(sel, sup, 10)
    assert mask.shape == (2, 2, 10)
    np.testing.assert_array_equal(mask.sum(-1), [[5, 4], [6, 5]])
    assert member_mask(np.array([0, 1, 2, 3]), np.array([5, -1]), 8).sum() == 5


def test_the_paper_planner_bids_for_the_support_and_the_shield_keeps_it():
    from baselines.shield import members_of
    cfg = NLOS.replace(duration=180.0, receiver_cost=0.1)
    res = harness.run_episode("screening+", cfg, seed=1)  # the paper's planner, shielded
    assert (res["set_size"] > 4).all(), res["set_size"]
    view_pos = np.zeros((1, 8, 3))
    from tdoa_env import SwarmView
    view = SwarmView(step=np.zeros(1, dtype=np.int64), uav_pos=view_pos, uav_speed=np.zeros((1, 8)),
                     uav_heading=np.zeros((1, 8)), uav_climb=np.zeros((1, 8)), track_mean=np.zeros((1, 6)),
                     track_cov=np.eye(6)[None], selected=np.arange(4)[None], fixed_set=np.arange(4)[None],
                     fix=np.zeros((1, 3)), gdop_estimate=np.ones(1), support=np.full((1, 2), -1))
    action = np.zeros((1, 8, 4))
    action[0, :, 3] = [1, 1, 1, 1, 0.5, -1, 0.5, -1]
    np.testing.assert_array_equal(members_of("action", action, view, 4, 2)[0], [1, 1, 1, 1, 1, 0, 1, 0])
    np.testing.assert_array_equal(members_of("action", action, view, 4)[0], [1, 1, 1, 1, 0, 0, 0, 0])


def test_the_price_never_takes_the_reward_below_its_floor():
    from tdoa_env.envs.rewards import REWARD_FLOOR, rewards
    cfg = NLOS.replace(receiver_cost=2.0)
    state, outs = _run(cfg.replace(receiver_cost=0.0), [0], 1)
    out = outs[-1]
    import dataclasses
    degenerate = dataclasses.replace(out, gdop=np.array([np.inf]), support=np.array([[3, 5, 6, 7]]))
    assert rewards(cfg, degenerate, "accuracy").team[0] == REWARD_FLOOR

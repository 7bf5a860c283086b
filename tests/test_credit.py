"""The difference reward (``credit="difference"``): each agent's accuracy term minus what it would
have been had the UAV held its course; the counterfactual against a brute-force recomputation."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import tdoa_env
from tdoa_env import (
    ScenarioConfig,
    draw_reset,
    draw_step,
    held_course_gdop,
    measuring_sets,
    reset_state,
    scenario_gdop,
    stack_draws,
    step_state,
    subset_table,
    uav_step,
)
from tdoa_env.envs.rewards import difference_rewards, gdop_reward, rewards

SMALL = ScenarioConfig(n_uavs=8, duration=600.0)


def _step(cfg, seeds, action):
    rngs = [np.random.default_rng(s) for s in seeds]
    table = subset_table(cfg)
    before, _ = reset_state(cfg, stack_draws([draw_reset(cfg, r) for r in rngs]), table)
    for _ in range(2):  # under way, so that a held course differs from a stop
        before, _ = step_state(cfg, before, np.full_like(action, 0.5), stack_draws([draw_step(cfg, r) for r in rngs]),
                               "best", None, table)
    after, out = step_state(cfg, before, action, stack_draws([draw_step(cfg, r) for r in rngs]), "best", None, table)
    return before, after, out


@pytest.mark.parametrize("cfg", [SMALL, SMALL.replace(n_select_max=6, receiver_cost=0.03),
                                 ScenarioConfig.from_spec("mixed-swarm").replace(n_uavs=8, receivers=())],
                         ids=["sets-of-4", "set-size-chosen", "clocks"])
def test_the_held_course_gdop_against_a_brute_force_step(cfg):
    """For each UAV: step the swarm with that UAV's action zeroed (every other as given) and
    take the GDOP of the step's measuring set at the truth from those positions."""
    rng = np.random.default_rng(0)
    action = rng.uniform(-1, 1, (3, cfg.n_uavs, 3))
    before, after, out = _step(cfg, [0, 1, 2], action)
    held = held_course_gdop(cfg, before, after)
    full = measuring_sets(after.selected, after.support)
    for b in range(3):
        members = full[b][full[b] >= 0]
        for i in range(cfg.n_uavs):
            a = action[b:b + 1].copy()
            a[0, i] = 0.0
            pos = uav_step(cfg, before.uav_pos[b:b + 1], before.uav_speed[b:b + 1], before.uav_heading[b:b + 1],
                           before.uav_climb[b:b + 1], a)[0][0]
            want = scenario_gdop(cfg, pos[members][None], after.emitter_pos[b][None], members[None],
                                 after.step[b:b + 1])[0]
            assert held[b, i] == pytest.approx(want, rel=1e-12), (b, i, i in members)
            if i not in members:
                assert held[b, i] == pytest.approx(out.gdop[b], rel=1e-12)


def test_difference_rewards_are_zero_outside_the_set_and_for_a_held_course():
    cfg = SMALL
    action = np.random.default_rng(1).uniform(-1, 1, (2, cfg.n_uavs, 3))
    action[:, 0] = 0.0  # UAV 0 holds its course
    before, after, out = _step(cfg, [3, 4], action)
    d = difference_rewards(cfg, out, held_course_gdop(cfg, before, after))
    inside = np.zeros((2, cfg.n_uavs), dtype=bool)
    np.put_along_axis(inside, after.selected, True, -1)
    assert (d[~inside] == 0).all() and (d[:, 0] == 0).all()
    np.testing.assert_array_equal(d, gdop_reward(cfg, out.gdop)[:, None] - gdop_reward(cfg, held_course_gdop(
        cfg, before, after)))
    shared = rewards(cfg, out, "accuracy")
    credited = rewards(cfg, out, "accuracy", held_course_gdop(cfg, before, after))
    np.testing.assert_array_equal(shared.team, credited.team)  # the team's reward is the task's
    np.testing.assert_array_equal(credited.agents, d)
    penalised = rewards(cfg, out, "penalised", held_course_gdop(cfg, before, after))
    np.testing.assert_array_equal(penalised.agents, d - penalised.agent_costs)


def _beside_shared(credit, width, steps=3, **kw):
    """Steps of the PettingZoo env with ``credit`` beside its shared-credit twin, on the same
    seed and random actions of ``width``: (shared rewards, shared infos, credited rewards,
    credited infos) per step."""
    shared = tdoa_env.parallel_env(config=SMALL, reward="accuracy", **kw)
    other = tdoa_env.parallel_env(config=SMALL, reward="accuracy", credit=credit, **kw)
    shared.reset(seed=5)
    other.reset(seed=5)
    rng = np.random.default_rng(2)
    for _ in range(steps):
        acts = {a: rng.uniform(-1, 1, width).astype(np.float32) for a in shared.agents}
        _, r_s, _, _, i_s = shared.step(acts)
        _, r_o, _, _, i_o = other.step(acts)
        yield r_s, i_s, r_o, i_o


def test_the_pettingzoo_env_with_difference_credit():
    parallel_api_test(tdoa_env.parallel_env(config=SMALL, credit="difference"), num_cycles=10)
    for _, i_s, r_d, i_d in _beside_shared("difference", 3):
        for a in i_s:
            assert i_s[a]["gdop"] == i_d[a]["gdop"] and i_s[a]["cost"] == i_d[a]["cost"]
        members = np.flatnonzero(i_s["uav_0"]["selected_mask"])
        assert all(r_d[f"uav_{i}"] == 0.0 for i in range(SMALL.n_uavs) if i not in members)
    with pytest.raises(ValueError, match="credit"):
        tdoa_env.parallel_env(config=SMALL, credit="personal")


def test_the_sb3_vec_env_and_the_trainer_take_the_credit():
    from agents.config import TrainConfig
    from agents.vec_env import CentralVecEnv, ParallelVecEnv

    venv = ParallelVecEnv(2, SMALL, credit="difference", reward="accuracy")
    venv.seed(0)
    venv.reset()
    _, rewards_, _, _ = venv.step(np.zeros((venv.num_envs, 3)))
    assert (rewards_ == 0).all()  # every UAV held its course: nobody changed the set's accuracy
    with pytest.raises(ValueError, match="credit"):
        CentralVecEnv(2, SMALL, credit="difference")
    cfg = TrainConfig("ppo", env="parallel", credit="difference", scenario="swarm8")
    assert "-difference" in cfg.run_name
    with pytest.raises(ValueError, match="credit"):
        TrainConfig("ppo", env="central", credit="difference")


# ------------------------------------------------------------------ the bid credit (credit="bids")
def _bid_step(cfg, seeds, scores):
    rngs = [np.random.default_rng(s) for s in seeds]
    table = subset_table(cfg)
    before, _ = reset_state(cfg, stack_draws([draw_reset(cfg, r) for r in rngs]), table)
    action = np.random.default_rng(7).uniform(-1, 1, (len(seeds), cfg.n_uavs, 3))
    after, out = step_state(cfg, before, action, stack_draws([draw_step(cfg, r) for r in rngs]), "scores", scores,
                            table)
    return before, after, out


def test_the_flipped_bid_gdop_against_a_brute_force_reselection():
    """For each UAV: move its bid below (a member) or above (a non-member) every other bid, take
    the set those bids choose, and its GDOP at the truth from the step's positions. Ties among
    the bids included."""
    cfg = SMALL
    rng = np.random.default_rng(3)
    scores = rng.standard_normal((3, cfg.n_uavs))
    scores[1, 2:6] = 0.25  # ties
    scores[2] = 1.0  # every bid the same: the lowest indices form the set
    before, after, out = _bid_step(cfg, [5, 6, 7], scores)
    flipped = tdoa_env.flipped_bid_gdop(cfg, after, scores)
    for b in range(3):
        members = after.selected[b]
        for i in range(cfg.n_uavs):
            moved = scores[b].copy()
            moved[i] = scores[b].min() - 1.0 if i in members else scores[b].max() + 1.0
            chosen = np.sort(tdoa_env.bid_set(moved, cfg.n_select))
            assert (i in chosen) != (i in members)
            want = scenario_gdop(cfg, after.uav_pos[b][chosen][None], after.emitter_pos[b][None], chosen[None],
                                 after.step[b:b + 1])[0]
            assert flipped[b, i] == pytest.approx(want, rel=1e-12), (b, i)


def test_bid_rewards_add_to_the_shared_term_and_the_team_reward_is_the_tasks():
    from tdoa_env.envs.rewards import bid_rewards, credited_rewards

    cfg = SMALL
    scores = np.random.default_rng(4).standard_normal((2, cfg.n_uavs))
    before, after, out = _bid_step(cfg, [8, 9], scores)
    flipped = tdoa_env.flipped_bid_gdop(cfg, after, scores)
    credit = bid_rewards(cfg, out, flipped)
    np.testing.assert_array_equal(credit, gdop_reward(cfg, out.gdop)[:, None] - gdop_reward(cfg, flipped))
    shared = rewards(cfg, out, "accuracy")
    got = credited_rewards(cfg, out, "accuracy", "bids", before, after, scores)
    np.testing.assert_array_equal(got.team, shared.team)
    np.testing.assert_array_equal(got.agents, shared.agents + credit)
    np.testing.assert_array_equal(got.agent_costs, shared.agent_costs)
    assert np.isfinite(credit).all() and (credit != 0).any()
    with pytest.raises(ValueError, match="bids"):
        credited_rewards(cfg, out, "accuracy", "bids", before, after, None)


def test_the_bid_credit_refuses_what_it_does_not_cover():
    cfg = SMALL
    scores = np.zeros((1, cfg.n_uavs))
    _, after, _ = _bid_step(cfg, [1], scores)
    with pytest.raises(ValueError, match="scores"):
        tdoa_env.flipped_bid_gdop(cfg, after, scores[:, :3])
    with pytest.raises(ValueError, match="n_select_max"):
        tdoa_env.flipped_bid_gdop(cfg.replace(n_select_max=6), after, scores)
    with pytest.raises(ValueError, match="selection='action'"):
        tdoa_env.parallel_env(config=SMALL, credit="bids")


def test_the_pettingzoo_env_and_the_trainer_with_the_bid_credit():
    from agents.config import TrainConfig
    from agents.vec_env import ParallelVecEnv

    parallel_api_test(tdoa_env.parallel_env(config=SMALL, selection="action", credit="bids"), num_cycles=6)
    for r_s, i_s, r_b, i_b in _beside_shared("bids", 4, selection="action"):
        assert all(i_s[a]["gdop"] == i_b[a]["gdop"] for a in i_s)
        assert any(r_s[a] != r_b[a] for a in i_s)
    venv = ParallelVecEnv(2, SMALL, selection="action", credit="bids", reward="accuracy")
    venv.seed(0)
    venv.reset()
    _, got, _, _ = venv.step(np.random.default_rng(0).uniform(-1, 1, (venv.num_envs, 4)))
    assert np.isfinite(got).all() and len(set(np.round(got, 9))) > 2
    assert "-bids" in TrainConfig("ppo", env="parallel", selection="action", credit="bids", scenario="swarm8").run_name
    with pytest.raises(ValueError, match="selection"):
        TrainConfig("ppo", env="parallel", credit="bids")


def test_the_bid_credit_is_refused_at_construction_for_what_it_does_not_cover():
    from agents.vec_env import ParallelVecEnv
    from tdoa_env.core import scenario_from_dict

    for cfg in (SMALL.replace(n_select_max=6), SMALL.replace(n_uavs=4)):
        with pytest.raises(ValueError, match="bid credit"):
            tdoa_env.parallel_env(config=cfg, selection="action", credit="bids")
    dist = scenario_from_dict({"duration": 600.0, "n_uavs": {"choice": [4, 8]}})
    with pytest.raises(ValueError, match="bid credit"):
        ParallelVecEnv(2, dist, observation="relative", selection="action", credit="bids")
    ok = scenario_from_dict({"duration": 600.0, "n_uavs": {"choice": [5, 8]}})
    ParallelVecEnv(2, ok, observation="relative", selection="action", credit="bids")

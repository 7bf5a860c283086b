"""Constraints as costs (the v1 ids, a constrained MDP): info["cost"] is the weighted count of
violations, the v1 reward is the accuracy term alone, the v0 reward that minus the cost, and the
PettingZoo agents' own costs sum to the team's."""

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import tdoa_env
from tdoa_env import ScenarioConfig, TdoaSwarmEnv, TdoaSwarmParallelEnv, TdoaSwarmVectorEnv
from tdoa_env.envs import interface as api

WEIGHTS = {"penalty_separation": 2.0, "penalty_comm": 3.0, "penalty_no_fly": 5.0}


def _violating_config() -> ScenarioConfig:
    """Every constraint violated now and then under random actions: a short comm range, a wide
    separation, a no-fly zone over the start box; weights 2, 3, 5."""
    return replace(ScenarioConfig.from_spec("relay"), comm_range=8_000.0, min_separation=3_000.0,
                   no_fly_zones=((10_000.0, 50_000.0, 15_000.0),), **WEIGHTS)


def test_episode_cost_is_the_counts_times_their_weights_and_rewards_split_by_mode():
    cfg = _violating_config()
    acc, pen = TdoaSwarmEnv(cfg, reward="accuracy"), TdoaSwarmEnv(cfg, reward="penalised")
    acc.reset(seed=4)
    pen.reset(seed=4)
    rng = np.random.default_rng(0)
    total, counts = 0.0, np.zeros(3)
    for _ in range(30):
        a = rng.uniform(-1, 1, acc.action_space.shape)
        _, ra, _, _, ia = acc.step(a)
        _, rp, _, _, ip = pen.step(a)
        assert ia["cost"] == ip["cost"]
        assert ra == pytest.approx(float(api.gdop_reward(cfg, np.array(ia["gdop"]))), abs=0)
        assert rp == pytest.approx(ra - ia["cost"], rel=1e-12, abs=1e-12)
        total += ia["cost"]
        counts += [ia["violations_separation"], ia["violations_comm"], ia["violations_no_fly"]]
    assert (counts > 0).all(), counts  # the test sees every constraint
    assert total == pytest.approx(counts @ [2.0, 3.0, 5.0])


def test_pettingzoo_agents_costs_are_their_own_and_sum_to_the_team_cost():
    cfg = _violating_config()
    par, single = TdoaSwarmParallelEnv(cfg, reward="accuracy"), TdoaSwarmEnv(cfg, reward="accuracy")
    par.reset(seed=2)
    single.reset(seed=2)
    rng = np.random.default_rng(1)
    seen_unequal = False
    for _ in range(20):
        a = rng.uniform(-1, 1, (cfg.n_uavs, 3)).astype(np.float32)
        _, rew, _, _, infos = par.step({f"uav_{i}": a[i] for i in range(cfg.n_uavs)})
        _, r, _, _, info = single.step(a)
        own = np.array([infos[f"uav_{i}"]["cost"] for i in range(cfg.n_uavs)])
        assert own.sum() == pytest.approx(info["cost"])
        assert all(v == pytest.approx(r) for v in rew.values())  # accuracy: the same team term for all
        seen_unequal |= len(set(own)) > 1
    assert seen_unequal


def test_vector_env_costs_and_rewards_are_the_single_envs():
    cfg = _violating_config()
    vec = TdoaSwarmVectorEnv(3, cfg, reward="accuracy")
    vec.reset(seed=5)
    singles = [TdoaSwarmEnv(cfg, reward="accuracy") for _ in range(3)]
    for i, e in enumerate(singles):
        e.reset(seed=5 + i)
    rng = np.random.default_rng(2)
    for _ in range(5):
        a = rng.uniform(-1, 1, vec.action_space.shape)
        _, r, _, _, info = vec.step(a)
        for i, e in enumerate(singles):
            _, ri, _, _, ii = e.step(a[i])
            assert r[i] == ri and info["cost"][i] == ii["cost"]


def test_reward_mode_is_checked_by_name():
    for cls in (TdoaSwarmEnv, TdoaSwarmParallelEnv):
        with pytest.raises(ValueError, match="reward must be one of"):
            cls(reward="sparse")


def test_a_v1_id_is_the_v0_task_with_the_penalty_moved_into_the_cost():
    v0, v1 = gym.make(tdoa_env.ENV_ID), gym.make("tdoa_env/TdoaSwarm-v1")
    o0, _ = v0.reset(seed=9)
    o1, _ = v1.reset(seed=9)
    np.testing.assert_array_equal(o0, o1)
    rng = np.random.default_rng(3)
    for _ in range(10):
        a = rng.uniform(-1, 1, (20, 3)).astype(np.float32)
        o0, r0, *_, i0 = v0.step(a)
        o1, r1, *_, i1 = v1.step(a.reshape(-1))
        np.testing.assert_array_equal(o0, o1)
        assert r0 == pytest.approx(r1 - i1["cost"], abs=1e-12)

"""The task variants: every versioned id constructs through Gymnasium and PettingZoo and passes
their checkers; every preset loads and runs."""

import gymnasium as gym
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import tdoa_env
from tdoa_env import SCENARIO_PRESETS, ScenarioConfig, TdoaSwarmEnv


@pytest.mark.parametrize("env_id", sorted(tdoa_env.VARIANTS))
def test_every_variant_constructs_and_passes_the_checkers(env_id):
    env = gym.make(env_id)
    spec_kwargs = tdoa_env.VARIANTS[env_id]
    want = ScenarioConfig.from_spec(spec_kwargs.get("config", "paper"))
    assert env.unwrapped.config == want and env.spec.max_episode_steps == want.n_steps
    assert env.unwrapped.selection == spec_kwargs.get("selection", "best")
    check_env(env.unwrapped, skip_render_check=True)
    par = pettingzoo.make("parallel", env_id)
    assert len(par.possible_agents) == want.n_uavs
    parallel_api_test(par, num_cycles=3)
    aec = pettingzoo.make("aec", env_id)
    aec.reset(seed=0)
    assert len(aec.agents) == want.n_uavs


def test_the_paper_id_is_the_paper_task_unchanged():
    a, b = gym.make(tdoa_env.ENV_ID).unwrapped, TdoaSwarmEnv()
    assert a.config == ScenarioConfig() and a.selection == "best" and a.observation == "slots"
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    np.testing.assert_array_equal(oa, ob)


@pytest.mark.parametrize("name", sorted(SCENARIO_PRESETS))
def test_every_preset_loads_and_runs_five_steps(name):
    cfg = ScenarioConfig.from_spec(name)
    env = TdoaSwarmEnv(name, selection="screened" if cfg.n_uavs > 50 else "best")
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        assert np.isfinite(obs).all() and np.isfinite(reward) and not term
    assert env.config == cfg


def test_the_variants_differ_where_their_presets_say():
    assert ScenarioConfig.from_spec("manoeuvring").emitter_motion == "random"
    assert ScenarioConfig.from_spec("range-noise").noise_model == "range"
    zones = ScenarioConfig.from_spec("no-fly").no_fly_zones
    assert len(zones) == 2 and all(r > 0 for *_, r in zones)
    with pytest.raises(ValueError, match="preset"):
        TdoaSwarmEnv("no-such-preset")

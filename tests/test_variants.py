"""The task variants: every versioned id constructs through Gymnasium and PettingZoo and passes
their checkers; every preset loads and runs."""

import json
import warnings
from pathlib import Path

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
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id)
    spec = tdoa_env.TASKS[env_id]
    want = spec.scenario.space_config  # a distribution's before the first reset
    assert env.unwrapped.config == want and env.spec.max_episode_steps == want.n_steps
    assert env.unwrapped.selection == spec.selection and env.unwrapped.reward == spec.reward
    assert env.unwrapped.observation == spec.observation
    width = 4 if spec.selection == "action" else 3
    assert env.action_space.shape == ((want.n_uavs * width,) if spec.version == 1 else (want.n_uavs, width))
    check_env(env.unwrapped, skip_render_check=True)
    with warnings.catch_warnings():  # SB3's advice on 2-D observation boxes (the partial task's set)
        warnings.simplefilter("ignore", UserWarning)
        sb3_check_env(env.unwrapped, warn=False, skip_render_check=True)
    vec = gym.make_vec(env_id, num_envs=2)  # the native vector env, or Gymnasium's sync mode where it has none
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (2, *env.observation_space.shape)
    obs, *_ = vec.step(vec.action_space.sample())
    assert obs.shape == (2, *env.observation_space.shape)
    vec.close()
    par = pettingzoo.make("parallel", env_id)
    assert len(par.possible_agents) == want.n_uavs and par.reward == spec.reward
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
    if cfg.n_emitters > 1:
        env = tdoa_env.TdoaMultiEmitterEnv(name)
    else:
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


def test_every_v0_id_has_its_v1_and_v1_adds_the_binding_tasks():
    v0 = {s.name for s in tdoa_env.TASKS.values() if s.version == 0}
    v1 = {s.name for s in tdoa_env.TASKS.values() if s.version == 1}
    several = {"two-emitters", "two-emitters-multi", "three-emitters", "three-emitters-multi"}
    assert v0 < v1 and v1 - v0 == {"relay", "no-fly-wall", "clocks", "mixed-swarm", "nlos", "randomised"} | several
    assert {tdoa_env.TASKS[i].name for i in tdoa_env.tasks.task_ids(1, several=True)} == several
    for spec in tdoa_env.TASKS.values():
        assert (spec.reward, spec.flat_action) == (("accuracy", True) if spec.version == 1 else ("penalised", False))
    assert ScenarioConfig.from_spec("relay").comm_range == 20_000.0
    # the method rows fly the partial task as the paper's (their own set choice): not aggregated twice
    assert [s.name for s in tdoa_env.TASKS.values() if s.version == 1 and not s.aggregate
            and s.n_emitters == 1] == ["partial"]
    assert tdoa_env.task("paper").id == "tdoa_env/TdoaSwarm-v1" and tdoa_env.task("paper", 0).id == tdoa_env.ENV_ID
    with pytest.raises(ValueError, match="unknown task 'papr'"):
        tdoa_env.task("papr")


def test_a_toml_file_in_the_scenario_folder_is_a_preset():
    from importlib import resources

    files = sorted(f.name[:-5] for f in resources.files("tdoa_env.scenarios").iterdir() if f.name.endswith(".toml"))
    assert sorted(SCENARIO_PRESETS) == files and next(iter(SCENARIO_PRESETS)) == "paper"


ROOT_DIR = Path(__file__).resolve().parents[1]


@pytest.fixture
def new_task():
    """A task registered for one test, unregistered after (Gymnasium and PettingZoo keep
    their registries in module dicts; so does TASKS)."""
    import gymnasium as gym
    import pettingzoo

    spec = tdoa_env.TaskSpec("tiny-test", "TinyTest", 1, "swarm8", reward="accuracy", flat_action=True,
                             summary="a task added by a test")
    yield tdoa_env.register_task(spec)
    for registry in (gym.registry, pettingzoo.parallel_registry, pettingzoo.aec_registry, tdoa_env.TASKS,
                     tdoa_env.VARIANTS):
        registry.pop(spec.id, None)


def test_a_registered_task_appears_in_every_front_end_the_benchmark_and_the_cli(new_task, tmp_path, capsys):
    """Adding a task is one TaskSpec: no other edit makes it appear in gym.make, pettingzoo.make,
    the benchmark's variants and the CLI."""
    import gymnasium as gym
    import pettingzoo

    from agents import cli
    from agents.benchmark import VARIANT_NAMES

    env = gym.make(new_task.id)
    assert env.unwrapped.config.n_uavs == 8 and env.action_space.shape == (24,)
    assert env.spec.max_episode_steps == ScenarioConfig.from_spec("swarm8").n_steps
    par = pettingzoo.make("parallel", new_task.id)
    assert par.metadata["name"] == "tdoa_swarm_tiny_test_v1" and len(par.possible_agents) == 8
    assert VARIANT_NAMES["tiny-test"] == new_task.id and tdoa_env.task("tiny-test") is new_task
    with pytest.raises(SystemExit):
        cli.main(["benchmark", "--help"])
    assert "tiny-test" in capsys.readouterr().out
    out = tmp_path / "bench"
    assert cli.main(["benchmark", "--variants", "tiny-test", "--methods", "random", "--learned", "none",
                     "--runs", "1", "--workers", "1", "--out", str(out)]) == 0
    rows = json.loads((out / "scores.json").read_text())["rows"]
    assert [(r["variant"], r["row"]) for r in rows] == [("tiny-test", "random")]
    # ... and the documentation has its page (generated from the registry by docs/_scripts/gen_pages.py)
    import importlib.util

    loader = importlib.util.spec_from_file_location("gen_pages", ROOT_DIR / "docs" / "_scripts" / "gen_pages.py")
    gen_pages = importlib.util.module_from_spec(loader)
    loader.loader.exec_module(gen_pages)
    page = gen_pages.task_page(new_task)
    assert new_task.id in page and "`Box(-1, 1, (24,), float32)`" in page and "tdoa_swarm_tiny_test_v1" in page
    # taken ids and bad fields are refused by name
    with pytest.raises(ValueError, match="taken"):
        tdoa_env.register_task(tdoa_env.TaskSpec("tiny-test", "Other", 1, "paper"))
    with pytest.raises(ValueError, match="observation"):
        tdoa_env.register_task(tdoa_env.TaskSpec("bad-obs", "BadObs", 1, "paper", observation="nope"))
    assert "tdoa_env/TdoaSwarmBadObs-v1" not in tdoa_env.TASKS

"""Scenario distributions: drawn per episode from its seed, validated, carried by every front-end."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tdoa_env
from tdoa_env import (
    HELDOUT_SCENARIOS,
    SCENARIO_DISTRIBUTIONS,
    FieldDraw,
    ScenarioConfig,
    ScenarioDistribution,
    TdoaSwarmEnv,
    load_scenario_spec,
    scenario_from_dict,
)

SHORT = {"duration": 600.0}  # 10 steps: the property holds at any length


def small(**draws) -> ScenarioDistribution:
    data = dict(SHORT, **draws)
    out = scenario_from_dict(data)
    assert isinstance(out, ScenarioDistribution)
    return out


SIZES = small(n_uavs={"choice": [6, 9]}, v_max={"range": [5.0, 12.0]}, sigma_toa={"range": [20.0, 100.0]},
              emitter_motion={"choice": ["waypoints", "random"]}, start_altitude={"range": [2000.0, 8000.0]})
FIXED_SIZE = small(n_uavs={"choice": [7]}, v_max={"range": [5.0, 12.0]}, emitter_speed={"range": [5.0, 22.0]},
                   emitter_motion={"choice": ["waypoints", "random"]})


def in_support(dist: ScenarioDistribution, cfg: ScenarioConfig) -> bool:
    """Whether ``cfg`` is a draw ``dist`` can give."""
    for f in cfg.__dataclass_fields__:
        value = getattr(cfg, f)
        draw = next((d for d in dist.draws if d.name == f), None)
        if draw is None:
            if value != getattr(dist.base, f):
                return False
        elif draw.kind == "choice":
            if value not in draw.values:
                return False
        elif not draw.values[0] <= value <= draw.values[1]:
            return False
    return True


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), name=st.sampled_from(sorted(SCENARIO_DISTRIBUTIONS)))
def test_every_draw_of_a_shipped_distribution_is_a_valid_scenario_in_its_support_and_reproducible(seed, name):
    dist = SCENARIO_DISTRIBUTIONS[name]()
    cfg = dist.for_seed(seed)
    assert isinstance(cfg, ScenarioConfig)
    assert cfg == dist.for_seed(seed)  # the seed alone decides
    assert in_support(dist, cfg)
    assert ScenarioConfig.from_dict(cfg.to_dict()) == cfg  # valid, field by field


def test_draws_follow_the_generator_and_differ_between_seeds():
    a = [SIZES.for_seed(s) for s in range(20)]
    assert len({(c.n_uavs, c.v_max, c.sigma_toa) for c in a}) == 20
    assert {c.n_uavs for c in a} == {6, 9}
    assert {c.emitter_motion for c in a} == {"waypoints", "random"}
    rng1, rng2 = np.random.default_rng(5), np.random.default_rng(5)
    assert SIZES.draw(rng1) == SIZES.draw(rng2)


def test_an_int_range_draws_every_integer_in_it_and_nothing_else():
    dist = small(n_uavs={"range": [5, 7]})
    drawn = {dist.for_seed(s).n_uavs for s in range(60)}
    assert drawn == {5, 6, 7}


def test_toml_round_trip_of_the_shipped_distributions(tmp_path):
    for name, load in SCENARIO_DISTRIBUTIONS.items():
        dist = load()
        path = tmp_path / f"{name}.toml"
        path.write_text(dist.to_toml_string())
        again = load_scenario_spec(path)
        assert again == dist
        assert load_scenario_spec(name) == dist
        assert scenario_from_dict(dist.to_dict()) == dist


@pytest.mark.parametrize("data, field", [
    ({"n_select": {"choice": [4, 5]}}, "n_select"),
    ({"dt": {"range": [30.0, 60.0]}}, "dt"),
    ({"duration": {"range": [600.0, 6000.0]}}, "duration"),
    ({"emitter_motion": {"range": [0, 1]}}, "emitter_motion"),
    ({"v_max": {"range": [12.0, 5.0]}}, "v_max"),
    ({"v_max": {"range": [5.0]}}, "v_max"),
    ({"v_max": {"range": [5.0, float("inf")]}}, "v_max"),
    ({"n_uavs": {"range": [5.5, 8]}}, "n_uavs"),
    ({"n_uavs": {"choice": []}}, "n_uavs"),
    ({"sigma_toa": {"range": [-10.0, 20.0]}}, "sigma_toa"),
    ({"emitter_motion": {"choice": ["waypoints", "teleport"]}}, "emitter_motion"),
    ({"v_min": {"range": [0.0, 20.0]}}, "v_min"),  # above v_max at its high corner
    ({"v_mxa": {"range": [5.0, 12.0]}}, "v_mxa"),
])
def test_a_bad_distribution_is_a_value_error_naming_the_field(data, field):
    with pytest.raises(ValueError, match=field):
        scenario_from_dict(data)


def test_a_scenario_config_refuses_a_drawn_field_and_says_what_reads_it():
    with pytest.raises(ValueError, match="v_max is a range.*load_scenario_spec"):
        ScenarioConfig.from_dict({"v_max": {"range": [5.0, 12.0]}})
    with pytest.raises(ValueError, match="draws must be a non-empty"):
        ScenarioDistribution(ScenarioConfig(), ())
    with pytest.raises(ValueError, match="each field is drawn once"):
        ScenarioDistribution(ScenarioConfig(), (FieldDraw("v_max", "range", (5.0, 6.0)),
                                                FieldDraw("v_max", "choice", (5.0,))))


def test_the_gymnasium_env_draws_each_episode_from_its_seed_and_keeps_its_spaces():
    from gymnasium.utils.env_checker import check_env

    env = TdoaSwarmEnv(FIXED_SIZE)
    spaces = (env.observation_space, env.action_space)
    for seed in (0, 1, 2):
        obs, _ = env.reset(seed=seed)
        assert env.config == FIXED_SIZE.for_seed(seed)
        assert obs.shape == env.observation_space.shape
    assert (env.observation_space, env.action_space) == spaces
    check_env(TdoaSwarmEnv(FIXED_SIZE), skip_render_check=True)


def test_the_randomised_task_flies_each_episode_on_its_seeds_draw():
    """TdoaSwarmRandomised-v1: the ids' envs draw every episode's scenario from its seed, with
    fixed spaces; its episode is the drawn scenario's v1 episode, step for step."""
    import gymnasium as gym
    import pettingzoo

    spec = tdoa_env.task("randomised")
    dist = tdoa_env.SCENARIO_DISTRIBUTIONS["randomised"]()
    assert spec.scenario == dist and spec.id == "tdoa_env/TdoaSwarmRandomised-v1" and spec.aggregate
    env = gym.make(spec.id)
    assert env.spec.max_episode_steps == dist.n_steps and env.unwrapped.config == dist.space_config
    spaces = (env.observation_space, env.action_space)
    drawn = []
    for seed in (10_000, 10_001, 10_000):
        env.reset(seed=seed)
        drawn.append(env.unwrapped.config)
        assert drawn[-1] == dist.for_seed(seed) and (env.observation_space, env.action_space) == spaces
    assert drawn[0] == drawn[2] != drawn[1]
    one = gym.make("tdoa_env/TdoaSwarm-v1", config=dist.for_seed(10_001))
    oa, _ = env.reset(seed=10_001)
    ob, _ = one.reset(seed=10_001)
    np.testing.assert_array_equal(oa, ob)
    for u in np.random.default_rng(1).uniform(-1, 1, (4, *env.action_space.shape)):
        ra, rb = env.step(u), one.step(u)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1] == rb[1] and ra[4]["cost"] == rb[4]["cost"]
    par = pettingzoo.make("parallel", spec.id)
    par.reset(seed=10_001)
    assert par.config == dist.for_seed(10_001)


def test_a_distribution_episode_is_its_drawn_scenario_episode_draw_for_draw():
    """The draw comes from a child generator (spawn does not advance the episode's stream)."""
    seed = 3
    a, b = TdoaSwarmEnv(FIXED_SIZE), TdoaSwarmEnv(FIXED_SIZE.for_seed(seed))
    oa, _ = a.reset(seed=seed)
    ob, _ = b.reset(seed=seed)
    np.testing.assert_array_equal(oa, ob)
    act = np.random.default_rng(0).uniform(-1, 1, (5, *a.action_space.shape))
    for u in act:
        ra, rb = a.step(u), b.step(u)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1] == rb[1]
        np.testing.assert_array_equal(ra[4]["fix"], rb[4]["fix"])


def test_front_ends_whose_spaces_follow_the_swarm_size_refuse_a_distribution_over_it():
    from agents.vec_env import CentralVecEnv, ParallelVecEnv

    for make in (lambda: TdoaSwarmEnv(SIZES), lambda: tdoa_env.TdoaSwarmParallelEnv(SIZES),
                 lambda: CentralVecEnv(2, SIZES), lambda: ParallelVecEnv(2, SIZES, observation="slots"),
                 lambda: ParallelVecEnv(2, SIZES, observation="relative", central_critic=True)):
        with pytest.raises(ValueError, match="n_uavs"):
            make()
    with pytest.raises(ValueError, match="one scenario"):
        tdoa_env.TdoaSwarmVectorEnv(2, FIXED_SIZE)


def test_the_pettingzoo_env_passes_the_parallel_api_test_on_a_distribution():
    from pettingzoo.test import parallel_api_test

    par = tdoa_env.TdoaSwarmParallelEnv(FIXED_SIZE, observation="relative")
    parallel_api_test(par, num_cycles=12)
    par.reset(seed=4)
    assert par.config == FIXED_SIZE.for_seed(4)


def test_the_parallel_vec_env_pads_smaller_swarms_and_each_copy_draws_from_its_seed():
    from agents.vec_env import ParallelVecEnv

    venv = ParallelVecEnv(3, SIZES, observation="relative")
    assert venv.num_envs == 3 * 9 and venv.n_agents == 9
    venv.seed(10)
    obs = venv.reset()
    sizes = [SIZES.for_seed(10 + c).n_uavs for c in range(3)]
    assert [b.cfg for b, _ in venv._parts] == [SIZES.for_seed(10 + c) for c in range(3)]
    assert sorted(set(sizes)) == [6, 9]  # seeds 10-12 draw both sizes: a padded copy and a full one
    rng = np.random.default_rng(0)
    for t in range(SIZES.n_steps):
        obs, rew, done, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 3)))
        for c, m in enumerate(sizes):
            pad = slice(c * 9 + m, (c + 1) * 9)
            if t < SIZES.n_steps - 1:
                assert not obs[pad].any()
            assert not rew[pad].any()
            assert all(infos[i]["cost"] == 0.0 for i in range(c * 9 + m, (c + 1) * 9))
            assert np.isfinite(rew[c * 9:c * 9 + m]).all() and rew[c * 9:c * 9 + m].any()
    assert done.all() and all("terminal_observation" in i for i in infos)
    # a padded sub-env logs no episode (each copy weighs by its own agents in SB3's ep_info_buffer)
    logged = [i for i in range(venv.num_envs) if "episode" in infos[i]]
    assert logged == [c * 9 + a for c, m in enumerate(sizes) for a in range(m)]
    # the next episodes continue each copy's generator: new draws
    assert [b.cfg for b, _ in venv._parts] != [SIZES.for_seed(10 + c) for c in range(3)]


def test_the_parallel_vec_env_resumes_a_distribution_exactly():
    from agents.vec_env import ParallelVecEnv

    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, (25, 3 * 9, 3))
    a = ParallelVecEnv(3, SIZES, observation="relative")
    a.seed(0)
    a.reset()
    for u in acts[:12]:
        a.step(u)
    saved = a.get_state()
    rest_a = [a.step(u) for u in acts[12:]]
    b = ParallelVecEnv(3, SIZES, observation="relative")
    b.seed(99)
    b.reset()
    b.set_state(saved)
    rest_b = [b.step(u) for u in acts[12:]]
    for (oa, ra, *_), (ob, rb, *_) in zip(rest_a, rest_b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)


def test_a_fixed_scenario_vec_env_is_unchanged_by_the_parts():
    """One scenario runs as one part of every copy: the episodes of copies flown alone."""
    from agents.vec_env import ParallelVecEnv

    cfg = ScenarioConfig(n_uavs=6, duration=600.0)
    acts = np.random.default_rng(2).uniform(-1, 1, (8, 2 * 6, 3))
    both = ParallelVecEnv(2, cfg, observation="relative")
    both.seed(5)
    both.reset()
    alone = [ParallelVecEnv(1, cfg, observation="relative") for _ in range(2)]
    for i, v in enumerate(alone):
        v.seed(5 + i)
        v.reset()
    for u in acts:
        o, r, _, _ = both.step(u)
        for i, v in enumerate(alone):
            oi, ri, _, _ = v.step(u[i * 6:(i + 1) * 6])
            np.testing.assert_allclose(o[i * 6:(i + 1) * 6], oi, rtol=0, atol=1e-6)
            np.testing.assert_allclose(r[i * 6:(i + 1) * 6], ri, rtol=0, atol=1e-6)


def test_the_harness_flies_each_episode_on_its_own_draw():
    from baselines.rollout import fly, run_episode

    eps = fly("greedy-gradient", SIZES, [1, 2])
    for s, ep in zip([1, 2], eps, strict=True):
        alone = run_episode("greedy-gradient", SIZES.for_seed(s), s)
        np.testing.assert_array_equal(ep["error"], alone["error"])
        np.testing.assert_array_equal(ep["gdop"], alone["gdop"])


def test_imitation_collects_every_agent_of_every_drawn_swarm():
    from agents.imitation import collect

    data, steps = collect("greedy-gradient", SIZES, n_copies=3, waves=1, seed=7, observation="relative",
                          per_agent=True, gamma=0.95)
    sizes = [SIZES.for_seed(7 + i).n_uavs for i in range(3)]
    assert steps == 3 * SIZES.n_steps
    assert len(data) == sum(sizes) * SIZES.n_steps
    assert np.isfinite(data.obs).all() and np.isfinite(data.returns).all()


def test_the_held_out_scenarios_are_no_draw_of_any_shipped_distribution():
    assert len(HELDOUT_SCENARIOS) >= 4
    for name, load in HELDOUT_SCENARIOS.items():
        cfg = load()
        assert isinstance(cfg, ScenarioConfig)
        assert load_scenario_spec(name) == cfg
        assert name not in tdoa_env.SCENARIO_PRESETS
        for dist_load in SCENARIO_DISTRIBUTIONS.values():
            assert not in_support(dist_load(), cfg), name


def test_training_on_a_distribution_labels_the_drawn_swarms_and_keeps_the_distribution(tmp_path, capsys):
    """DAgger/BC label the episodes each copy draws (not the spaces' largest swarm), the model
    records the distribution, and the harness flies the model on it."""
    pytest.importorskip("stable_baselines3")
    import json

    import torch

    from agents.policy import ModelPolicy
    from agents.train import TrainConfig, train
    from baselines.rollout import fly

    torch.set_num_threads(1)
    path = tmp_path / "sizes.toml"
    path.write_text(SIZES.to_toml_string())
    cfg = TrainConfig(algo="bc", expert="greedy-gradient", env="parallel", observation="relative", timesteps=20,
                      n_copies=2, out=str(tmp_path), epochs=1, batch_size=100, net_arch=(16,), progress_bar=False,
                      scenario=str(path), eval_runs=1)
    model = train(cfg)
    err = capsys.readouterr().err
    sizes = [SIZES.for_seed(cfg.seed + i).n_uavs for i in range(2)]  # the collector's first wave
    assert f"{sum(sizes) * SIZES.n_steps} rows" in err
    meta = json.loads((model.parent / "model.tdoa.json").read_text())
    assert scenario_from_dict(meta["scenario"]) == SIZES
    policy = ModelPolicy(model)
    assert policy.scenario == SIZES
    eps = fly(policy, SIZES, [30, 31])
    assert all(np.isfinite(e["gdop"]).all() for e in eps)


def test_the_command_line_compares_and_evaluates_on_a_distribution(tmp_path, capsys):
    """compare writes its outputs (the plots on the first episode's draw); evaluate flies a model
    trained on a distribution on its own distribution by default, and a model refuses a
    distribution over a swarm size its layout fixes."""
    pytest.importorskip("stable_baselines3")
    import json

    import torch

    from agents.cli import main
    from agents.policy import ModelPolicy
    from agents.train import TrainConfig, train

    torch.set_num_threads(1)
    path = tmp_path / "sizes.toml"
    path.write_text(SIZES.to_toml_string())
    out = tmp_path / "cmp"
    assert main(["compare", "--scenario", str(path), "--methods", "greedy-gradient,lower-bound", "--runs", "2",
                 "--out", str(out), "--quiet"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert scenario_from_dict(results["scenario"]) == SIZES and (out / "fig6_trajectories.png").is_file()
    cfg = TrainConfig(algo="bc", expert="greedy-gradient", env="parallel", observation="relative", timesteps=10,
                      n_copies=1, out=str(tmp_path), epochs=1, batch_size=100, net_arch=(16,), progress_bar=False,
                      scenario=str(path), eval_runs=1)
    model = train(cfg)
    ev = tmp_path / "ev"
    assert main(["evaluate", "--model", str(model), "--runs", "2", "--with", "greedy-gradient", "--out", str(ev)]) == 0
    assert scenario_from_dict(json.loads((ev / "results.json").read_text())["scenario"]) == SIZES
    shielded = tmp_path / "ev-safe"  # the model through the references' safety shield
    assert main(["evaluate", "--model", str(model), "--runs", "2", "--shield", "--out", str(shielded)]) == 0
    rows = json.loads((shielded / "results.json").read_text())["methods"]
    assert list(rows) == [f"{cfg.run_name}-safe"]
    raw = json.loads((ev / "results.json").read_text())["methods"][cfg.run_name]
    assert rows[f"{cfg.run_name}-safe"]["mean_cost"] <= raw["mean_cost"]
    slots = TrainConfig(algo="bc", expert="greedy-gradient", env="parallel", observation="slots", timesteps=10,
                        n_copies=1, out=str(tmp_path / "slots"), epochs=1, batch_size=100, net_arch=(16,),
                        progress_bar=False, scenario=str(path.with_name("fixed.toml")), eval_runs=1)
    path.with_name("fixed.toml").write_text(FIXED_SIZE.to_toml_string())
    with pytest.raises(ValueError, match="n_uavs"):
        ModelPolicy(train(slots)).check(SIZES)
    capsys.readouterr()


def test_a_distribution_over_a_base_with_receiver_classes_writes_toml_that_reads_back(tmp_path):
    dist = ScenarioDistribution(tdoa_env.SCENARIO_PRESETS["mixed-swarm"](),
                                (FieldDraw("sigma_toa", "range", (20.0, 60.0)),))
    path = tmp_path / "mixed.toml"
    path.write_text(dist.to_toml_string())
    assert load_scenario_spec(path) == dist


def test_the_imitation_of_a_varying_swarm_needs_a_size_agnostic_per_agent_observation():
    from agents.imitation import collect

    for observation, per_agent in (("slots", True), ("relative", False)):
        with pytest.raises(ValueError, match="n_uavs"):
            collect("greedy-gradient", SIZES, 1, 1, 0, observation, per_agent, 0.95)


def test_a_refused_reset_option_keeps_the_last_episodes_scenario():
    env = TdoaSwarmEnv(FIXED_SIZE)
    env.reset(seed=1)
    before = env.config
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"teleport": 1})
    assert env.config == before

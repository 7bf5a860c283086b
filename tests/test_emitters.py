"""Several emitters: the scenario data, the simulation over one swarm, the envs and the references."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test

import tdoa_env
from tdoa_env import (
    EmitterSpec,
    ScenarioConfig,
    TdoaMultiEmitterEnv,
    TdoaMultiEmitterParallelEnv,
    TdoaSwarmEnv,
    draw_multi_reset,
    draw_multi_step,
    multi_reset,
    multi_step,
    stack_multi_draws,
)
from tdoa_env.envs.interface import emitter_rewards

SECOND = EmitterSpec(((-70e3, 120e3, 0.0), (-60e3, 30e3, 0.0)), speed=11.0)
THIRD = EmitterSpec(((10e3, 190e3, 0.0),), speed=8.0, motion="random")


def _cfg(k_e: int = 2, channel: str = "single", **kw) -> ScenarioConfig:
    return ScenarioConfig(extra_emitters=(SECOND, THIRD)[: k_e - 1], channel=channel, **kw)


def test_one_emitter_through_the_several_emitter_env_is_the_v1_env_bit_for_bit():
    """K = 1: the several-emitter env flies the one-emitter simulation draw for draw: the same
    observations, rewards and per-emitter infos as TdoaSwarm-v1 (one slot: no flag)."""
    one = TdoaSwarmEnv(reward="accuracy", flat_action=True)
    many = TdoaMultiEmitterEnv(reward="accuracy", flat_action=True)
    assert many.observation_space == one.observation_space and many.action_space == one.action_space
    o1, i1 = one.reset(seed=11)
    o2, i2 = many.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(0)
    for _ in range(12):
        a = rng.uniform(-1, 1, one.action_space.shape)
        o1, r1, _, t1, i1 = one.step(a)
        o2, r2, _, t2, i2 = many.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and t1 == t2 and i2["team_accuracy"] == r1
        for key in ("gdop", "gdop_estimate", "fix", "track", "fix_error_m", "selected", "emitter_true"):
            np.testing.assert_array_equal(np.asarray(i2[key])[0], i1[key])
        for key in ("cost", "step", "violations_comm"):
            assert i2[key] == i1[key]


def test_the_first_emitter_of_several_flies_the_one_emitter_episode_with_multi_channel_receivers():
    """Multi-channel receivers: emitter 0 of a two-emitter episode draws first at reset, and its
    step draws come from its own generator too, here a second one (emitter 1's from a third), so its
    episode is the paper's with the same draws and actions, step after step (its sets are its
    own best ones)."""
    paper, cfg = ScenarioConfig(), _cfg(2, "multi")
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    s1, _ = tdoa_env.reset_state(paper, tdoa_env.stack_draws([tdoa_env.draw_reset(paper, rng_a)]))
    s2, _ = multi_reset(cfg, stack_multi_draws([draw_multi_reset(cfg, rng_b)]))
    other = np.random.default_rng(6)
    acts = np.random.default_rng(1).uniform(-1, 1, (6, 1, 20, 3))
    for t in range(6):
        for name in ("uav_pos", "track_mean", "track_cov", "selected", "fix", "emitter_pos"):
            np.testing.assert_array_equal(getattr(s1, name), getattr(s2.emitters[0], name))
        d0 = tdoa_env.stack_draws([tdoa_env.draw_step(paper, rng_a)])
        s1, o1 = tdoa_env.step_state(paper, s1, acts[t], d0)
        s2, o2 = multi_step(cfg, s2, acts[t], [d0, tdoa_env.stack_draws([tdoa_env.draw_step(cfg.emitter_configs[1],
                                                                                             other)])])
        np.testing.assert_array_equal(o1.gdop, o2.emitters[0].gdop)


def _episode(cfg: ScenarioConfig, seeds: list[int], steps: int, actions: np.ndarray):
    rngs = [np.random.default_rng(s) for s in seeds]
    state, out = multi_reset(cfg, stack_multi_draws([draw_multi_reset(cfg, r) for r in rngs]))
    history = [(state, out)]
    for t in range(steps):
        draws = stack_multi_draws([draw_multi_step(cfg, r) for r in rngs])
        state, out = multi_step(cfg, state, actions[:, t], draws)
        history.append((state, out))
    return history


@pytest.mark.parametrize("channel", ["single", "multi"])
def test_a_mixed_batch_gives_each_episode_what_it_gives_alone_and_the_swarm_stays_one(channel):
    cfg = _cfg(3, channel)
    seeds = [1, 2, 3]
    actions = np.random.default_rng(9).uniform(-1, 1, (3, 6, cfg.n_uavs, 3))
    batched = _episode(cfg, seeds, 6, actions)
    for i, s in enumerate(seeds):
        alone = _episode(cfg, [s], 6, actions[i:i + 1])
        for (bs, bo), (a_s, a_o) in zip(batched, alone, strict=True):
            for e in range(3):
                for name in ("uav_pos", "track_mean", "track_cov", "selected", "fix", "emitter_pos"):
                    np.testing.assert_array_equal(getattr(bs.emitters[e], name)[i], getattr(a_s.emitters[e], name)[0])
                np.testing.assert_array_equal(bo.emitters[e].gdop[i], a_o.emitters[e].gdop[0])
    for state, _ in batched:  # one swarm: every emitter's copy of the UAVs is the same, bit for bit
        for e in range(1, 3):
            for name in ("uav_pos", "uav_speed", "uav_heading", "uav_climb", "step"):
                np.testing.assert_array_equal(getattr(state.emitters[e], name), getattr(state.swarm, name))


@pytest.mark.parametrize("channel", ["single", "multi"])
def test_each_steps_sets_are_the_allocation_at_the_tracks_predictions(channel):
    """Every step's sets are :func:`allocate_sets`' for the channel mode at the UAVs' new
    positions and the tracks' predictions (disjoint with single-channel receivers)."""
    from tdoa_env import allocate_sets, kf_predict

    cfg = _cfg(3, channel)
    acts = np.random.default_rng(2).uniform(-1, 1, (1, 5, cfg.n_uavs, 3))
    hist = _episode(cfg, [4], 5, acts)
    for (before, _), (after, out) in zip(hist[:-1], hist[1:], strict=True):
        predicted = np.stack([kf_predict(s.track_mean, s.track_cov, cfg.dt, cfg.tracker.accel_std)[0][:, :3]
                              for s in before.emitters], axis=1)
        want = allocate_sets(cfg, after.swarm.uav_pos, predicted, channel, cfg.team_objective).sets
        np.testing.assert_array_equal(np.stack([o.selected for o in out.emitters], axis=1), want)
        if channel == "single":
            assert len(set(want.ravel().tolist())) == want.size


def test_far_apart_emitters_take_their_own_clusters_in_the_env():
    """Two emitters 400 km apart, each ringed by 6 of the 12 UAVs, single-channel receivers with
    range-dependent noise: each emitter's set is its own ring, at reset and while the swarm holds."""
    rng = np.random.default_rng(3)
    ang = np.linspace(0, 2 * np.pi, 6, endpoint=False) + rng.uniform(-0.3, 0.3, 6)
    ring = np.column_stack([30e3 * np.cos(ang), 30e3 * np.sin(ang), rng.uniform(2e3, 6e3, 6)])
    west, east = np.array([-200e3, 200e3, 0.0]), np.array([200e3, 200e3, 0.0])
    cfg = ScenarioConfig(n_uavs=12, noise_model="range", emitter_waypoints=(tuple(west),), emitter_motion="static",
                         extra_emitters=(EmitterSpec((tuple(east),), motion="static"),), channel="single",
                         start_area=(-300e3, 300e3, 100e3, 300e3))
    env = TdoaMultiEmitterEnv(cfg)
    _, info = env.reset(seed=0, options={"uav_positions": np.concatenate([ring + west, ring + east])})
    for _ in range(3):
        assert (info["selected"][0] < 6).all() and (info["selected"][1] >= 6).all()
        *_, info = env.step(np.zeros((12, 3)))


@pytest.mark.parametrize("observation", ["slots", "relative", "local"])
def test_spaces_are_fixed_across_steps_and_padded_to_the_declared_slots(observation):
    cfg = _cfg(2, "single", max_emitters=4)
    env = TdoaMultiEmitterEnv(cfg, observation=observation, reward="accuracy", flat_action=True)
    obs, info = env.reset(seed=3)
    shapes = {k: np.shape(v) for k, v in info.items()}
    assert shapes["gdop"] == (4,) and shapes["selected"] == (4, 4) and shapes["selected_mask"] == (4, 20)
    for _ in range(4):
        assert env.observation_space.contains(obs)
        assert obs[..., -4:].tolist() == np.broadcast_to([1, 1, 0, 0], obs.shape[:-1] + (4,)).tolist()
        assert {k: np.shape(v) for k, v in info.items()} == shapes
        assert np.isnan(info["gdop"][2:]).all() and (info["selected"][2:] == -1).all()
        assert info["emitter_valid"].tolist() == [True, True, False, False]
        obs, _, _, _, info = env.step(env.action_space.sample())
    par = TdoaMultiEmitterParallelEnv(cfg, observation=observation)
    obs_p, _ = par.reset(seed=3)
    assert all(par.observation_space(a).contains(o) for a, o in obs_p.items())
    assert par.state().shape == par.state_space.shape


def test_the_ecosystems_checkers_pass():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = TdoaMultiEmitterEnv(_cfg(3, "single"), reward="accuracy", flat_action=True)
    check_env(env)
    sb3_check_env(TdoaMultiEmitterEnv(_cfg(2, "multi"), reward="accuracy", flat_action=True))
    parallel_api_test(TdoaMultiEmitterParallelEnv(_cfg(2, "single"), observation="relative"), num_cycles=4)
    api_test(tdoa_env.envs.multi_env(config=_cfg(2, "multi")), num_cycles=3)


def test_the_registered_ids_make_the_several_emitter_envs():
    import gymnasium as gym
    import pettingzoo

    for name in ("two-emitters", "two-emitters-multi", "three-emitters", "three-emitters-multi"):
        spec = tdoa_env.task(name)
        assert spec.n_emitters == (2 if name.startswith("two") else 3)
        env = gym.make(spec.id)
        assert isinstance(env.unwrapped, TdoaMultiEmitterEnv) and env.spec.max_episode_steps == 100
        assert env.unwrapped.config.channel == ("multi" if name.endswith("multi") else "single")
        par = pettingzoo.make("parallel", spec.id)
        assert isinstance(par, TdoaMultiEmitterParallelEnv) and par.metadata["name"] == spec.pettingzoo_name
    with pytest.raises(ValueError, match="TdoaMultiEmitterEnv"):
        TdoaSwarmEnv("two-emitters")


def test_same_seed_same_episode_for_many_steps():
    a, b = TdoaMultiEmitterEnv("three-emitters"), TdoaMultiEmitterEnv("three-emitters")
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    rng = np.random.default_rng(1)
    for _ in range(8):
        act = rng.uniform(-1, 1, (20, 3))
        oa, ra, *_, ia = a.step(act)
        ob, rb, *_, ib = b.step(act)
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        np.testing.assert_array_equal(ia["fix"], ib["fix"])


def test_the_team_reward_is_the_mean_or_the_worst_emitters_accuracy_term():
    for objective in ("mean", "worst"):
        cfg = _cfg(3, "multi", team_objective=objective)
        hist = _episode(cfg, [2], 2, np.zeros((1, 2, 20, 3)))
        out = hist[-1][1]
        acc = np.array([-np.log10(o.gdop[0] / cfg.sigma_eff) for o in out.emitters])
        r = emitter_rewards(cfg, out, "accuracy").team[0]
        assert r == pytest.approx(acc.mean() if objective == "mean" else acc.min(), rel=1e-12)
        pen = emitter_rewards(cfg, out, "penalised")
        assert pen.team[0] == pytest.approx(r - pen.cost[0])


def test_bad_several_emitter_input_is_a_value_error_naming_the_field():
    with pytest.raises(ValueError, match=r"extra_emitters\[0\]\.speed"):
        ScenarioConfig(extra_emitters=(EmitterSpec(((0.0, 1e5, 0.0),), speed=-1.0),))
    with pytest.raises(ValueError, match=r"extra_emitters\[1\]\.motion"):
        ScenarioConfig(extra_emitters=({"waypoints": [[0, 1, 0]]}, {"waypoints": [[0, 1, 0]], "motion": "jump"}))
    with pytest.raises(ValueError, match="channel"):
        ScenarioConfig(channel="both")
    with pytest.raises(ValueError, match="team_objective"):
        ScenarioConfig(team_objective="median")
    with pytest.raises(ValueError, match="at most 3"):
        ScenarioConfig(extra_emitters=(SECOND,) * 4)
    with pytest.raises(ValueError, match="max_emitters"):
        _cfg(3, max_emitters=2)
    with pytest.raises(ValueError, match="need 12 UAVs"):
        _cfg(3, "single", n_uavs=8)
    with pytest.raises(ValueError, match="clock"):
        _cfg(2, clock="disciplined", clock_std=1e-8)
    with pytest.raises(ValueError, match="n_select_max"):
        _cfg(2, n_select_max=6)
    with pytest.raises(ValueError, match="selection"):
        cfg = _cfg(2)
        state, _ = multi_reset(cfg, stack_multi_draws([draw_multi_reset(cfg, np.random.default_rng(0))]))
        multi_step(cfg, state, np.zeros((1, 20, 3)),
                   stack_multi_draws([draw_multi_step(cfg, np.random.default_rng(0))]), selection="scores")


def test_the_scenario_round_trips_through_toml(tmp_path):
    cfg = _cfg(3, "single", team_objective="worst", max_emitters=4)
    cfg.to_toml(tmp_path / "s.toml")
    assert ScenarioConfig.from_spec(str(tmp_path / "s.toml")) == cfg
    assert ScenarioConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.emitter_configs[2].emitter_motion == "random" and cfg.emitter_configs[2].n_emitters == 1


def test_the_references_fly_per_emitter_and_a_batch_equals_its_episodes_alone():
    from baselines.emitters import fly_emitters, owners

    cfg = _cfg(2, "single").replace(duration=600.0)
    eps = fly_emitters("substitute", cfg, [3, 4])
    alone = fly_emitters("substitute", cfg, [4])[0]
    np.testing.assert_array_equal(eps[1]["emitter_gdop"], alone["emitter_gdop"])
    assert eps[0]["emitter_error"].shape == (10, 2)
    np.testing.assert_array_equal(eps[0]["error"], eps[0]["emitter_error"].mean(1))
    safe = fly_emitters("substitute-safe", cfg, [3])[0]
    assert safe["cost"].sum() <= eps[0]["cost"].sum()
    env = TdoaMultiEmitterEnv(cfg)
    env.reset(seed=1)
    views = env.swarm_views()
    own = owners(views)[0]
    for e, v in enumerate(views):
        assert (own[v.selected[0]] == e).all()  # a set's members fly for its emitter


def test_compare_reports_each_emitter_and_the_bound():
    from baselines.harness import compare, markdown_table

    cfg = _cfg(2, "single").replace(duration=240.0)
    res = compare(["reselect", "greedy-gradient", "lower-bound"], cfg, runs=2, progress=False)
    for name, row in res["methods"].items():
        assert len(row["per_emitter"]) == 2
        if name == "lower-bound":
            assert all(p["missing_fixes"] is None and p["mean_error_m"] is None for p in row["per_emitter"])
            assert all(p["mean_gdop_m"] > 0 for p in row["per_emitter"])
            continue
        means = [p["mean_error_m"] for p in row["per_emitter"]]
        assert all(m > 0 for m in means)
        if row["missing_fixes"] == 0:  # every step scored on both emitters: the team mean is their mean
            assert row["mean_error_m"] == pytest.approx(np.mean(means), rel=1e-9)
    assert "emitter 1 mean error (km)" in markdown_table(res)
    with pytest.raises(ValueError, match="for 2 emitters"):
        compare(["fixed"], cfg, runs=1, progress=False)
    from baselines.harness import Method
    from baselines.planner import GreedyGradientPlanner

    with pytest.raises(ValueError, match="one-emitter method"):  # refused before any episode
        compare([Method("mine", GreedyGradientPlanner)], cfg, runs=1, progress=False)


def test_a_distribution_of_several_emitter_scenarios_flies_each_episodes_draw(tmp_path):
    from baselines.harness import compare

    spec = tmp_path / "dist.toml"
    spec.write_text('duration = 180.0\nchannel = "single"\nsigma_toa = {range = [30.0, 80.0]}\n\n'
                    '[[extra_emitters]]\nwaypoints = [[-70000.0, 120000.0, 0.0]]\n')
    dist = tdoa_env.load_scenario_spec(str(spec))
    res = compare(["reselect", "lower-bound"], dist, runs=2, progress=False)
    assert len(res["methods"]["reselect"]["per_emitter"]) == 2


def test_privileged_state_fits_its_space_and_one_slot_matches_the_one_emitter_parallel_env():
    for k_e in (1, 2):
        par = TdoaMultiEmitterParallelEnv(_cfg(k_e, "multi") if k_e > 1 else ScenarioConfig(), privileged=True)
        par.reset(seed=0)
        assert par.state_space.contains(par.state())
    one = tdoa_env.TdoaSwarmParallelEnv(privileged=True)
    one.reset(seed=0)
    par = TdoaMultiEmitterParallelEnv(privileged=True)
    par.reset(seed=0)
    assert par.state_space == one.state_space
    np.testing.assert_array_equal(par.state(), one.state())


def test_a_refused_task_is_not_half_registered():
    spec = tdoa_env.TaskSpec("bad-emitters", "BadEmitters", 1, "two-emitters", selection="action")
    with pytest.raises(ValueError, match="selection 'best'"):
        tdoa_env.register_task(spec)
    assert spec.id not in tdoa_env.TASKS and spec.id not in tdoa_env.VARIANTS


def test_unknown_reset_options_warn_once_and_the_start_is_every_emitters():
    par = TdoaMultiEmitterParallelEnv(_cfg(3, "multi"))
    start = par.reset(seed=0)[1]["uav_0"]
    with pytest.warns(UserWarning) as caught:
        par.reset(seed=0, options={"nope": 1})
    assert len([w for w in caught if "nope" in str(w.message)]) == 1
    pos = np.column_stack([np.linspace(0, 19e3, 20), np.linspace(0, 95e3, 20), np.full(20, 5e3)])
    par.reset(seed=0, options={"uav_positions": pos})
    for s in par._batch.state.emitters:
        np.testing.assert_array_equal(s.uav_pos[0], pos)
    assert start["step"] == 0


def test_a_cloned_learner_flies_through_the_harness_on_more_emitters_than_it_was_trained_on(tmp_path):
    pytest.importorskip("stable_baselines3")
    from agents.emitters import EmitterModelPolicy, emitter_model_method, train_emitter_bc
    from baselines.harness import compare

    cfg = _cfg(2, "single").replace(duration=180.0)
    path = tmp_path / "bc.zip"
    info = train_emitter_bc(cfg, "substitute", 2, path, slots=3, epochs=2, batch_size=256)
    assert info["rows"] == 2 * 3 * 20 and np.isfinite(info["action_mse"])
    with pytest.raises(ValueError, match="never overwritten"):
        train_emitter_bc(cfg, "substitute", 2, path, slots=3, epochs=1)
    policy = EmitterModelPolicy(path)
    assert policy._slots(cfg) == 3
    three = _cfg(3, "multi").replace(duration=180.0)
    res = compare([emitter_model_method(path)], three, runs=1, progress=False)  # 3 emitters: all its slots
    assert len(res["methods"]["bc"]["per_emitter"]) == 3
    four = ScenarioConfig(extra_emitters=(SECOND, THIRD, THIRD), duration=180.0)
    with pytest.raises(ValueError, match="3 emitter slot"):  # refused before any episode
        compare([emitter_model_method(path)], four, runs=1, progress=False)
    one = compare([emitter_model_method(path)], ScenarioConfig(duration=180.0), runs=1, progress=False)
    assert one["methods"]["bc"]["mean_gdop_m"] > 0  # one emitter: the one-emitter rollout's lone view


def test_the_shielded_learner_and_references_cost_no_more_than_without():
    pytest.importorskip("stable_baselines3")
    from agents.emitters import emitter_model_method, train_emitter_bc
    from baselines.harness import compare

    cfg = _cfg(2, "single", comm_range=20e3).replace(duration=300.0)  # a binding range: costs to save
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bc.zip"
        train_emitter_bc(cfg, "substitute", 2, path, epochs=1, batch_size=256)
        res = compare([emitter_model_method(path), emitter_model_method(path, "bc-safe", shield=True), "substitute",
                       "substitute-safe"], cfg, runs=1, progress=False)
    rows = res["methods"]
    assert rows["bc-safe"]["mean_cost"] <= rows["bc"]["mean_cost"]
    assert rows["substitute-safe"]["mean_cost"] <= rows["substitute"]["mean_cost"]


def test_ppo_fine_tunes_the_cloned_learner_on_the_several_emitter_vec_env(tmp_path):
    pytest.importorskip("stable_baselines3")
    from agents.emitters import EmitterModelPolicy, EmitterVecEnv, finetune_emitter_ppo, train_emitter_bc

    cfg = _cfg(2, "multi").replace(duration=180.0)
    env = EmitterVecEnv(cfg, n_copies=2, slots=3, seed=5)
    obs = env.reset()
    assert obs.shape == (40, env.observation_space.shape[0]) and env.observation_space.contains(obs[0])
    for _ in range(3):
        env.step_async(np.zeros((40, 3)))
        obs, rew, done, infos = env.step_wait()
        per_copy = rew.reshape(2, 20)
        assert (per_copy == per_copy[:, :1]).all()  # every UAV of a copy gets its team's term
    assert done.all() and "terminal_observation" in infos[0] and "episode" in infos[0]
    bc = tmp_path / "bc.zip"
    train_emitter_bc(cfg, "substitute", 2, bc, slots=3, epochs=1, batch_size=256)
    out = finetune_emitter_ppo(cfg, bc, 640, tmp_path / "ppo.zip", n_copies=2)
    assert out["episodes"] >= 1
    assert EmitterModelPolicy(tmp_path / "ppo.zip")._slots(cfg) == 3
    with pytest.raises(ValueError, match="never overwritten"):
        finetune_emitter_ppo(cfg, bc, 64, tmp_path / "ppo.zip")


@pytest.mark.parametrize("channel", ["single", "multi"])
def test_the_compiled_step_gives_every_emitter_the_same_episode(channel):
    """Each emitter's rows step with the one-emitter step's ``compiled`` (tests/test_compiled_step.py
    checks it: bit for bit, but the Kalman update within its conditioning bound): a several-emitter
    batch flown both ways is the same, step after step: the motion and the sets bit for bit, the
    tracks and what reads them (the fix's root choice by the prediction, the GDOP there) within
    1e-9 of their scale."""
    from tdoa_env.envs.interface import EmitterBatch

    cfg = _cfg(3, channel)
    batches = [EmitterBatch(cfg, 2, compiled=c) for c in (False, True)]
    for b in batches:
        for i in range(2):
            b.seed(i, 40 + i)
        b.reset(np.arange(2))
    acts = np.random.default_rng(3).uniform(-1, 1, (4, 2, cfg.n_uavs, 3))
    for t in range(4):
        for b in batches:
            b.step(np.arange(2), acts[t])
        for e in range(3):
            for name in ("uav_pos", "selected"):
                np.testing.assert_array_equal(getattr(batches[0].state.emitters[e], name),
                                              getattr(batches[1].state.emitters[e], name))
            for name in ("track_mean", "track_cov", "fix", "gdop_estimate"):
                ref, got = (getattr(b.state.emitters[e], name) for b in batches)
                assert np.abs(got - ref).max() <= 1e-9 * np.abs(ref).max(), (name, np.abs(got - ref).max())

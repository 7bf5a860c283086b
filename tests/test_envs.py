import warnings

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, render_test

import tdoa_env
from baselines import AltitudeSpreadHeuristic, HoldPolicy
from tdoa_env import ScenarioConfig, TdoaSwarmEnv, TdoaSwarmVectorEnv

SHORT = ScenarioConfig(duration=600.0)  # 10 steps
SMALL = ScenarioConfig(n_uavs=8, duration=1200.0)  # 70 sets, 20 steps


def test_gymnasium_check_env_without_warnings():
    for selection in ("best", "screened", "action", "fixed"):
        env = gym.make(tdoa_env.ENV_ID, selection=selection)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            gym.utils.env_checker.check_env(env.unwrapped, skip_render_check=True)
        assert not caught, [str(w.message) for w in caught]
    env = gym.make(tdoa_env.ENV_ID, config=SMALL, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym.utils.env_checker.check_env(env)
    assert not caught, [str(w.message) for w in caught]


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(TdoaSwarmEnv(SMALL), warn=True)
    assert not [w for w in caught if "tdoa" in str(w.filename) or "env_checker" in str(w.filename)]


def test_pettingzoo_parallel_api():
    parallel_api_test(tdoa_env.parallel_env(config=SMALL), num_cycles=30)
    parallel_api_test(tdoa_env.parallel_env(config=SMALL, selection="action"), num_cycles=10)
    parallel_api_test(tdoa_env.parallel_env(config=SMALL, selection="screened"), num_cycles=10)


def test_pettingzoo_aec_api_and_render():
    api_test(tdoa_env.env(config=SMALL), num_cycles=10)
    render_test(lambda render_mode=None: tdoa_env.env(config=SMALL, render_mode=render_mode))


def test_registries():
    import pettingzoo

    assert gym.spec(tdoa_env.ENV_ID).max_episode_steps == 100
    env = gym.make(tdoa_env.ENV_ID)
    assert isinstance(env.unwrapped, TdoaSwarmEnv)
    vec = gym.make_vec(tdoa_env.ENV_ID, num_envs=3)
    assert isinstance(vec.unwrapped, TdoaSwarmVectorEnv) and vec.unwrapped.max_episode_steps == 100
    par = pettingzoo.make("parallel", tdoa_env.ENV_ID, config=SMALL)
    assert par.possible_agents[0] == "uav_0"
    assert pettingzoo.make("aec", tdoa_env.ENV_ID, config=SMALL).possible_agents == par.possible_agents


def _rollout_single(env, seed, steps, action_seed=123):
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        out += [obs, np.array([r, info["gdop"], info["fix_error_m"]])]
        if term or trunc:
            obs, info = env.reset()
            out.append(obs)
    return out


def test_single_env_seed_determinism_over_many_steps():
    env = TdoaSwarmEnv(SHORT)
    a = _rollout_single(env, 7, 120)  # 120 steps over 12 episodes, through resets
    b = _rollout_single(TdoaSwarmEnv(SHORT), 7, 120)
    c = _rollout_single(env, 8, 120)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def _rollout_parallel(env, seed, steps):
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=seed)
    out = [np.stack(list(obs.values()))]
    for _ in range(steps):
        if not env.agents:
            obs, _ = env.reset()
            out.append(np.stack(list(obs.values())))
        acts = {a: rng.uniform(-1, 1, 3) for a in env.agents}
        obs, rew, term, trunc, info = env.step(acts)
        out += [np.stack(list(obs.values())), np.array(list(rew.values())), np.array([env.state().sum()])]
    return out


def test_parallel_env_seed_determinism_over_many_steps():
    a = _rollout_parallel(tdoa_env.parallel_env(config=SHORT), 3, 105)
    b = _rollout_parallel(tdoa_env.parallel_env(config=SHORT), 3, 105)
    c = _rollout_parallel(tdoa_env.parallel_env(config=SHORT), 4, 105)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_aec_env_seed_determinism_over_many_steps():
    def run(seed):
        env = tdoa_env.env(config=SHORT)
        env.reset(seed=seed)
        rng = np.random.default_rng(1)
        trace = []
        for _ in range(110 * SHORT.n_uavs // 10):
            for _agent in env.agent_iter(max_iter=SHORT.n_uavs * SHORT.n_steps):
                obs, rew, term, trunc, info = env.last()
                trace.append(np.r_[obs, rew])
                env.step(None if term or trunc else rng.uniform(-1, 1, 3))
            env.reset()
            if len(trace) >= 110 * SHORT.n_uavs:
                break
        return np.array(trace)

    a, b, c = run(5), run(5), run(6)
    assert len(a) >= 100 * SHORT.n_uavs
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_vector_env_equals_single_envs_step_for_step():
    n, steps = 4, 25  # 10-step episodes: crosses two autoresets
    cfg = SHORT
    vec = gym.make_vec(tdoa_env.ENV_ID, num_envs=n, config=cfg, max_episode_steps=cfg.n_steps)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(tdoa_env.ENV_ID, config=cfg, max_episode_steps=cfg.n_steps)
                                     for _ in range(n)])
    ov, iv = vec.reset(seed=11)
    os_, is_ = sync.reset(seed=11)
    np.testing.assert_array_equal(ov, os_)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        act = rng.uniform(-1.2, 1.2, (n,) + vec.single_action_space.shape).astype(np.float32)
        a = vec.step(act)
        b = sync.step(act)
        for x, y in zip(a[:4], b[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(a[4]["gdop"], b[4]["gdop"])
        np.testing.assert_array_equal(a[4]["fix_error_m"], b[4]["fix_error_m"])
    # the same seed twice gives the same batch; another seed another one
    o1, _ = vec.reset(seed=11)
    o2, _ = vec.reset(seed=12)
    np.testing.assert_array_equal(o1, ov)
    assert not np.array_equal(o1, o2)


def test_vector_env_seed_determinism_over_many_steps():
    def run(seed):
        vec = TdoaSwarmVectorEnv(3, SHORT)
        rng = np.random.default_rng(0)
        obs, _ = vec.reset(seed=seed)
        trace = [obs]
        for _ in range(105):
            obs, r, te, tr, _ = vec.step(rng.uniform(-1, 1, (3, SHORT.n_uavs, 3)))
            trace += [obs, r]
        return trace

    a, b, c = run(1), run(1), run(2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_ten_thousand_random_steps_stay_finite():
    vec = TdoaSwarmVectorEnv(25, ScenarioConfig(), selection="action")
    rng = np.random.default_rng(0)
    obs, info = vec.reset(seed=0)
    for _ in range(400):  # 25 x 400 = 10,000 env steps
        obs, r, te, tr, info = vec.step(rng.uniform(-1, 1, vec.action_space.shape))
        assert np.isfinite(obs).all() and np.isfinite(r).all()
        for key in ("gdop", "gdop_estimate", "fix_error_m", "track_error_m", "track", "fix"):
            assert not np.isnan(info[key]).any(), key
        assert np.isfinite(info["track"]).all()
        assert vec.observation_space.contains(obs)


def test_bad_inputs():
    env = TdoaSwarmEnv(SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full((8, 3), np.nan))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full((8, 3), np.inf))
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"bogus": 1})
    with pytest.raises(ValueError, match="uav_positions"):
        env.reset(options={"uav_positions": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="selection"):
        TdoaSwarmEnv(selection="worst")
    with pytest.raises(ValueError, match="config"):
        TdoaSwarmEnv(config={"n_uavs": 4})
    with pytest.raises(ValueError, match="render_mode"):
        TdoaSwarmEnv(render_mode="ascii")
    vec = TdoaSwarmVectorEnv(2, SMALL)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((3, 8, 3)))
    with pytest.raises(ValueError, match="NaN"):
        vec.step(np.full((2, 8, 3), np.nan))
    with pytest.raises(ValueError, match="unknown reset option"):
        vec.reset(options={"bogus": 1})
    par = tdoa_env.parallel_env(config=SMALL)
    par.reset(seed=0)
    with pytest.raises(ValueError, match="missing"):
        par.step({"uav_0": np.zeros(3)})
    with pytest.raises(ValueError, match="NaN"):
        par.step({a: np.full(3, np.nan) for a in par.agents})
    with pytest.warns(UserWarning, match="unknown reset option"):
        par.reset(options={"bogus": 1})
    with pytest.raises(ValueError, match="uav_positions"):
        par.reset(options={"uav_positions": np.full((8, 3), np.nan)})


def test_out_of_range_actions_are_clipped():
    a, b = TdoaSwarmEnv(SMALL), TdoaSwarmEnv(SMALL)
    a.reset(seed=1)
    b.reset(seed=1)
    big = np.random.default_rng(0).uniform(-5, 5, (8, 3))
    oa = a.step(big)
    ob = b.step(np.clip(big, -1, 1))
    np.testing.assert_array_equal(oa[0], ob[0])
    assert oa[1] == ob[1]


def test_selection_modes():
    env = TdoaSwarmEnv(SMALL, selection="fixed")
    _, info = env.reset(seed=0)
    first = info["selected"]
    for _ in range(5):
        _, _, _, _, info = env.step(env.action_space.sample())
        np.testing.assert_array_equal(info["selected"], first)
    env = TdoaSwarmEnv(SMALL, selection="action")
    env.reset(seed=0)
    act = np.zeros((8, 4))
    act[[1, 3, 5, 6], 3] = 1.0
    _, _, _, _, info = env.step(act)
    np.testing.assert_array_equal(info["selected"], [1, 3, 5, 6])
    obs = env.step(act)[0]
    sel_flags = obs[: 8 * 8].reshape(8, 8)[:, 7]
    np.testing.assert_array_equal(np.flatnonzero(sel_flags), [1, 3, 5, 6])


def test_observation_hides_truth_unless_privileged():
    a = TdoaSwarmEnv(SMALL)
    p = TdoaSwarmEnv(SMALL, privileged=True)
    oa, ia = a.reset(seed=2)
    op, ip = p.reset(seed=2)
    assert op.shape[0] == oa.shape[0] + 3
    np.testing.assert_array_equal(op[:-3], oa)
    err = (ip["emitter_true"] - ip["track"][:3]) / (100 * SMALL.sigma_eff)
    np.testing.assert_allclose(op[-3:], np.clip(err, -10, 10), rtol=1e-5)


def test_truncation_at_mission_end_and_time_limit():
    env = gym.make(tdoa_env.ENV_ID, config=SHORT)
    env.reset(seed=0)
    for k in range(SHORT.n_steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        assert not term
        assert trunc == (k == SHORT.n_steps - 1)


def test_parallel_rewards_share_the_team_term_and_own_penalties():
    cfg = ScenarioConfig(n_uavs=8, duration=600.0, min_start_separation=0.0, min_separation=5e4)
    par = tdoa_env.parallel_env(config=cfg)
    par.reset(seed=0)
    _, rew, _, _, info = par.step({a: np.zeros(3) for a in par.agents})
    team = -np.log10(info["uav_0"]["gdop"] / cfg.sigma_eff)
    assert info["uav_0"]["violations_separation"] > 0
    for r in rew.values():
        assert r <= team + 1e-9
    single = TdoaSwarmEnv(cfg)
    single.reset(seed=0)
    r_central = single.step(np.zeros((8, 3)))[1]
    assert r_central == pytest.approx(sum(rew.values()) - 7 * team)


def test_flying_beats_doing_nothing():
    # VMAS-style check that the reward can be improved by flying: a hand-written heuristic.
    cfg = ScenarioConfig(duration=3000.0)
    results = {}
    for pol in (HoldPolicy("best"), AltitudeSpreadHeuristic()):
        env = TdoaSwarmEnv(cfg, selection=pol.selection)
        gd, rw = [], []
        for seed in range(3):
            env.reset(seed=seed)
            pol.reset(cfg, env.subset_table, np.random.default_rng(seed))
            for _ in range(cfg.n_steps):
                _, r, _, _, info = env.step(pol.act(env.swarm_view())[0])
                gd.append(info["gdop"])
                rw.append(r)
        results[pol.name] = (np.mean(gd), np.mean(rw))
    hold, heur = results["reselect"], results["altitude-spread"]
    assert heur[0] < 0.5 * hold[0]
    assert heur[1] > hold[1] + 0.2


def test_render_rgb_array_and_gif(tmp_path):
    from tdoa_env.envs.render import record_episode_gif

    env = TdoaSwarmEnv(SHORT, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.step(env.action_space.sample())
    assert env.render().shape == frame.shape
    path = record_episode_gif(env, lambda o, i: np.zeros((20, 3)), tmp_path / "ep.gif", seed=0, max_steps=3)
    assert path.stat().st_size > 1000
    env.close()
    vec = TdoaSwarmVectorEnv(2, SHORT, render_mode="rgb_array")
    vec.reset(seed=0)
    assert vec.render().ndim == 3


# ---------------------------------------------------------------- regressions (hostile sweep)
def test_vector_env_with_exactly_coplanar_receivers():
    # Break 1: sigma_pos = 0 leaves the 20 receivers exactly coplanar; the batched coplanar
    # branch of locate raised for 3+ copies.
    vec = gym.make_vec(tdoa_env.ENV_ID, num_envs=3, config=ScenarioConfig(sigma_pos=0.0, duration=300.0))
    obs, info = vec.reset(seed=0)
    singles = [TdoaSwarmEnv(ScenarioConfig(sigma_pos=0.0, duration=300.0)).reset(seed=i)[1]["track"]
               for i in range(3)]
    np.testing.assert_allclose(info["track"], np.stack(singles), rtol=1e-9)
    assert np.isfinite(obs).all()


@pytest.mark.parametrize("noise_model", ["constant", "range"])
def test_degenerate_acquisition_fix_starts_no_nan_track(noise_model):
    # Break 2: UAVs and emitter in one plane (z = 0): the acquisition fix's CRLB is infinite; it
    # used to start a NaN track (and, with range noise, a ValueError the step after).
    cfg = ScenarioConfig(z_min=0.0, start_altitude=0.0, sigma_pos=0.0, noise_model=noise_model, duration=300.0)
    env = TdoaSwarmEnv(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        obs, info = env.reset(seed=0)
        for _ in range(5):
            obs, reward, _, _, info = env.step(np.zeros((cfg.n_uavs, 3)))
            assert np.isfinite(info["track"]).all() and np.isfinite(info["track_error_m"])
            assert np.isfinite(obs).all() and np.isfinite(reward)


def test_tiny_and_huge_sigmas_are_refused_or_run():
    with pytest.raises(ValueError, match="sigma_eff"):
        ScenarioConfig(sigma_toa=1e-300, sigma_pos=0.0)
    env = TdoaSwarmEnv(ScenarioConfig(sigma_toa=1e-3, sigma_pos=0.0, duration=300.0))  # the floor itself
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros((20, 3)))
    assert np.isfinite(reward) and np.isfinite(info["fix_error_m"])


def test_non_real_and_ragged_inputs_name_the_argument():
    env = TdoaSwarmEnv(SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action.*real"):
        env.step(np.zeros((20, 3), dtype=complex))
    with pytest.raises(ValueError, match="uav_positions"):
        env.reset(options={"uav_positions": [[1.0, 2.0, 3.0], [1.0, 2.0]]})
    vec = TdoaSwarmVectorEnv(2, SHORT)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="actions.*real"):
        vec.step(np.zeros((2, 20, 3), dtype=complex))


def test_subset_table_is_built_lazily_and_cached():
    from tdoa_env import combinations_index

    assert combinations_index(20, 4) is combinations_index(20, 4)
    env = TdoaSwarmEnv(SMALL, selection="fixed")
    assert env.subset_table is combinations_index(8, 4)


@pytest.mark.parametrize("compiled", [False, True])
def test_an_info_shares_no_memory_with_the_env(compiled):
    """What an env hands out in its infos is the user's to keep and change: the batched infos
    (copy=True, the vector env's), the single env's row and the PettingZoo env's rows share no
    array with the state or the step's output, and writing into them changes nothing."""
    from tdoa_env.envs.interface import infos

    env = TdoaSwarmEnv(SMALL, compiled=compiled)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros((8, 3)))
    batch = env.unwrapped._batch
    held = [a for a in (*vars(batch.state).values(), *vars(batch.last).values(), *batch.last.violations.values())
            if isinstance(a, np.ndarray)]
    for key, value in infos(batch.cfg, batch.state, batch.last).items():
        assert not any(np.shares_memory(value, a) for a in held), key
    before = batch.state.track_mean.copy()
    for key, value in info.items():
        if isinstance(value, np.ndarray):
            assert not any(np.shares_memory(value, a) for a in held), key
            value[...] = 0
    np.testing.assert_array_equal(batch.state.track_mean, before)
    par = tdoa_env.parallel_env(config=SMALL, compiled=compiled)
    par.reset(seed=0)
    *_, pinfos = par.step({a: np.zeros(par.action_space(a).shape, np.float32) for a in par.agents})
    pb = par.unwrapped._batch
    pheld = [a for a in (*vars(pb.state).values(), *vars(pb.last).values()) if isinstance(a, np.ndarray)]
    for row in pinfos.values():
        assert not any(np.shares_memory(v, a) for v in row.values() if isinstance(v, np.ndarray) for a in pheld)
    # the agents share one info's arrays: read-only, so that a write cannot change every agent's
    arrays = [v for v in pinfos["uav_0"].values() if isinstance(v, np.ndarray)]
    assert arrays and not any(v.flags.writeable for v in arrays)
    with pytest.raises(ValueError, match="read-only"):
        pinfos["uav_0"]["track"][0] = 0.0
    own = tdoa_env.envs.interface.costs(par.unwrapped.config, par.unwrapped._batch.last)[0]
    assert [pinfos[a]["cost"] for a in par.possible_agents] == [float(c) for c in own]


def test_infos_are_flat_numeric_and_documented():
    from tdoa_env.envs.interface import INFO_KEYS

    env = TdoaSwarmEnv(SMALL)
    _, info = env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros((8, 3)))
    assert set(info) == set(INFO_KEYS)
    for key, value in info.items():
        assert np.asarray(value).dtype.kind in "biuf", key
    assert info["selected_mask"].shape == (8,) and info["selected_mask"].sum() == 4
    np.testing.assert_array_equal(np.flatnonzero(info["selected_mask"]), np.sort(info["selected"]))
    vec = TdoaSwarmVectorEnv(3, SMALL)
    _, vinfo = vec.reset(seed=0)
    assert set(k for k in vinfo if not k.startswith("_")) == set(INFO_KEYS)
    assert vinfo["selected_mask"].shape == (3, 8) and vinfo["_selected_mask"].all()
    par = tdoa_env.parallel_env(config=SMALL)
    _, pinfo = par.reset(seed=0)
    assert set(pinfo["uav_0"]) == set(INFO_KEYS)

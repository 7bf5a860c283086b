"""Issue "Learning": the size-agnostic relative observation, the flat action, BC/DAgger on SB3's
policy classes, --init-from, models across swarm sizes, and a CleanRL-style loop."""

import json
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import tdoa_env
from tdoa_env import ScenarioConfig, TdoaSwarmEnv, TdoaSwarmParallelEnv, TdoaSwarmVectorEnv
from tdoa_env.envs import interface as api

TINY = ScenarioConfig(duration=300.0)  # 5-step missions


def _view(cfg, seed=0, batch=1, steps=2):
    b = api.EpisodeBatch(cfg, batch, "best")
    for i in range(batch):
        b.seed(i, seed + i)
    b.reset(np.arange(batch))
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        b.step(np.arange(batch), rng.uniform(-1, 1, (batch, cfg.n_uavs, 3)), None)
    return b.view()


def _moved(view, angle, shift):
    """The whole scene rotated by ``angle`` about the vertical and shifted by ``shift`` (x, y)."""
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pos = view.uav_pos @ rot.T + np.array([shift[0], shift[1], 0.0])
    mean = view.track_mean.copy()
    mean[:, :3] = mean[:, :3] @ rot.T + np.array([shift[0], shift[1], 0.0])
    mean[:, 3:] = mean[:, 3:] @ rot.T
    big = np.zeros((6, 6))
    big[:3, :3] = big[3:, 3:] = rot
    cov = big @ view.track_cov @ big.T
    return replace(view, uav_pos=pos, uav_heading=view.uav_heading + angle, track_mean=mean, track_cov=cov)


# ---------------------------------------------------------------------------- the observation
@pytest.mark.parametrize("m", [4, 5, 8, 20, 40])
def test_relative_observation_has_the_same_size_at_every_swarm_size(m):
    cfg = ScenarioConfig(n_uavs=m, duration=300.0, start_area=(0.0, 20_000.0, 0.0, 100_000.0))
    x = api.relative_features(cfg, _view(cfg))
    assert x.shape == (1, m, api.relative_dim(cfg)) == (1, m, 68)
    valid = x[0, :, 16 + 8 * 4 + 4::5]  # the neighbour rows' valid flags
    assert (valid.sum(-1) == min(m - 1, api.RELATIVE_NEIGHBOURS)).all()
    assert np.isfinite(x).all()


@given(angle=st.floats(-np.pi, np.pi), dx=st.floats(-1e5, 1e5), dy=st.floats(-1e5, 1e5),
       seed=st.integers(0, 20))
def test_relative_observation_is_invariant_under_rotation_and_translation(angle, dx, dy, seed):
    cfg = TINY
    view = _view(cfg, seed)
    a = api.relative_features(cfg, view)
    b = api.relative_features(cfg, _moved(view, angle, (dx, dy)))
    # conditioning: positions ~1e5 m, symlog of differences: absolute 1e-6 is ~1e-3 m
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_relative_observation_follows_the_uavs_under_a_permutation():
    cfg = TINY
    view = _view(cfg, 3)
    perm = np.random.default_rng(0).permutation(cfg.n_uavs)
    inv = np.argsort(perm)
    moved = replace(view, uav_pos=view.uav_pos[:, perm], uav_speed=view.uav_speed[:, perm],
                    uav_heading=view.uav_heading[:, perm], uav_climb=view.uav_climb[:, perm],
                    selected=inv[view.selected])
    np.testing.assert_allclose(api.relative_features(cfg, moved), api.relative_features(cfg, view)[:, perm],
                               atol=1e-12)


def test_relative_observation_mixed_batch_gives_each_row_what_it_gives_alone():
    cfg = TINY
    views = [_view(cfg, s) for s in (1, 2, 3)] + [_view(ScenarioConfig(duration=300.0, n_uavs=20), 9, steps=0)]
    assert_rows_as_alone(api.relative_features, cfg, views)


def assert_rows_as_alone(features, cfg, views):
    """``features(cfg, view)`` of the views stacked into one batch gives row i what view i gives alone."""
    batch = type(views[0])(**{f: np.concatenate([getattr(v, f) for v in views])
                              for f in views[0].__dataclass_fields__})
    together = features(cfg, batch)
    for i, v in enumerate(views):
        np.testing.assert_array_equal(together[i], features(cfg, v)[0])


def test_relative_observation_scales_km_geometry_to_order_one():
    x = api.relative_features(ScenarioConfig(), _view(ScenarioConfig()))
    members = x[0, :, 16:48].reshape(20, 4, 8)[..., :3]
    assert 0.05 < np.abs(members).max() < 10.0  # km to tens of km: O(1), not ~0.004
    assert api.symlog(np.array([500.0, 5e3, 2e5]), 5e3).round(2).tolist() == [0.1, 0.69, 3.71]


def test_envs_declare_and_return_the_relative_observation():
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    env = TdoaSwarmEnv(TINY, observation="relative", flat_action=True)
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (20, 68) and env.action_space.shape == (60,)
    par = TdoaSwarmParallelEnv(TINY, observation="relative")
    parallel_api_test(par, num_cycles=10)
    obs, _ = par.reset(seed=4)
    assert obs["uav_3"].shape == (68,) and par.state().shape == (api.observation_dim(TINY),)
    single, _ = env.reset(seed=4)
    np.testing.assert_array_equal(single[3], obs["uav_3"])  # one observation, every front-end
    vec = TdoaSwarmVectorEnv(2, TINY, observation="relative", flat_action=True)
    vobs, _ = vec.reset(seed=4)
    np.testing.assert_array_equal(vobs[0], single)
    assert vec.single_action_space.shape == (60,)
    with pytest.raises(ValueError, match="observation"):
        TdoaSwarmEnv(TINY, observation="graph")
    with pytest.raises(ValueError, match="flat_action"):
        TdoaSwarmEnv(TINY, flat_action="yes")


def test_flat_action_steps_like_the_two_dimensional_one():
    a, b = TdoaSwarmEnv(TINY), TdoaSwarmEnv(TINY, flat_action=True)
    a.reset(seed=5)
    b.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(5):
        act = rng.uniform(-1, 1, (20, 3)).astype(np.float32)
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act.reshape(-1))
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb


def test_a_cleanrl_style_loop_runs_with_gymnasiums_standard_wrappers():
    """CleanRL's ppo_continuous_action.py, its env stack and its buffers, with the flat action."""
    torch = pytest.importorskip("torch")

    def make_env():
        env = gym.make(tdoa_env.ENV_ID, config=TINY, flat_action=True, max_episode_steps=TINY.n_steps)
        env = gym.wrappers.FlattenObservation(env)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = gym.wrappers.ClipAction(env)
        env = gym.wrappers.NormalizeObservation(env)
        env = gym.wrappers.TransformObservation(env, lambda o: np.clip(o, -10, 10), env.observation_space)
        env = gym.wrappers.NormalizeReward(env, gamma=0.99)
        return gym.wrappers.TransformReward(env, lambda r: float(np.clip(r, -10, 10)))

    envs = gym.vector.SyncVectorEnv([make_env for _ in range(2)])
    num_steps = 12
    obs_shape, act_shape = envs.single_observation_space.shape, envs.single_action_space.shape
    obs_buf = torch.zeros((num_steps, 2) + obs_shape)
    actions = torch.zeros((num_steps, 2) + act_shape)
    rewards = torch.zeros((num_steps, 2))
    actor = torch.nn.Sequential(torch.nn.Linear(int(np.prod(obs_shape)), 32), torch.nn.Tanh(),
                                torch.nn.Linear(32, int(np.prod(act_shape))))
    next_obs, _ = envs.reset(seed=1)
    episodes = 0
    for step in range(num_steps):
        obs_buf[step] = torch.as_tensor(next_obs, dtype=torch.float32)
        with torch.no_grad():
            action = actor(obs_buf[step]) + 0.1 * torch.randn((2,) + act_shape)
        actions[step] = action  # crashed with the (M, 3) action: "expanded size 3 ... 60"
        next_obs, reward, term, trunc, infos = envs.step(action.numpy())
        rewards[step] = torch.as_tensor(reward)
        episodes += int(np.sum(infos.get("_episode", [])))
    assert episodes == 4  # two 5-step missions per copy in 12 steps, RecordEpisodeStatistics saw both
    assert torch.isfinite(rewards).all() and torch.isfinite(obs_buf).all()


# ---------------------------------------------------------------------------- imitation
pytest.importorskip("stable_baselines3")


class _LinearExpert:
    """A known expert: a fixed smooth function of each UAV's relative features."""

    name = "linear"
    selection = "best"

    def reset(self, cfg, table, rng):
        self.cfg = cfg

    def act(self, view):
        f = api.relative_features(self.cfg, view)
        return np.clip(np.stack([0.5 * f[..., 4], f[..., 5], -f[..., 0]], -1), -1, 1)


def _imitation_cfg(tmp_path, **kw):
    from agents.train import TrainConfig

    base = dict(algo="bc", expert="greedy-gradient", env="parallel", observation="relative", timesteps=400,
                n_copies=4, out=str(tmp_path), epochs=30, batch_size=100, learning_rate=1e-3, net_arch=(64, 64),
                progress_bar=False, scenario="paper", eval_runs=1)
    base.update(kw)
    return TrainConfig(**base)


def _held_out_mse(policy, expert, seed):
    from agents.imitation import collect

    data, _ = collect(expert, TINY, 2, 1, seed, "relative", True, 0.95)
    pred, _ = policy.predict(data.obs, deterministic=True)
    return float(((pred - data.actions) ** 2).mean()), float(data.actions.var())


@pytest.mark.parametrize("algo, rounds", [("bc", 1), pytest.param("dagger", 3, marks=pytest.mark.slow)])
def test_bc_and_dagger_recover_a_known_expert(tmp_path, algo, rounds):
    from agents.imitation import imitate
    from agents.train import make_model, make_vec_env

    cfg = _imitation_cfg(tmp_path, algo=algo, timesteps=480, **({"rounds": rounds} if algo == "dagger" else {}))
    venv = make_vec_env(cfg, TINY)
    model = make_model(cfg, venv)
    object.__setattr__(cfg.params, "expert", _LinearExpert())  # imitate() takes a Policy too; the CLI a name
    before, var = _held_out_mse(model.policy, _LinearExpert(), 777)
    labelled = imitate(model, cfg, TINY, per_agent=True)
    assert labelled == 480  # 4 copies x 5 steps x 24 waves (bc) / 8 waves x 3 rounds (dagger)
    after, _ = _held_out_mse(model.policy, _LinearExpert(), 777)
    assert after < 0.02 * var < before  # the expert's actions, recovered to 2% of their variance
    assert np.isclose(model.policy.log_std.detach().numpy(), -1.0).all()  # small initial std for RL


def test_dagger_cli_writes_a_model_that_evaluate_flies_at_two_swarm_sizes(tmp_path, capsys, placeholder_figures):
    from agents.cli import main

    tiny = tmp_path / "tiny.toml"
    TINY.to_toml(tiny)
    out = tmp_path / "runs"
    assert main(["train", "--algo", "dagger", "--expert", "greedy-gradient", "--env", "parallel", "--observation",
                 "relative", "--timesteps", "40", "--rounds", "2", "--n-copies", "2", "--eval-runs", "1",
                 "--scenario", str(tiny), "--out", str(out)]) == 0
    run = out / "dagger-greedy-gradient-parallel-relative-seed0"
    meta = json.loads((run / "model.tdoa.json").read_text())
    assert meta["algo"] == "dagger" and meta["observation"] == "relative" and meta["timesteps"] == 40
    rows = (run / "eval.csv").read_text().splitlines()
    assert len(rows) == 3  # header + one row per round
    best = json.loads((run / "best_model.tdoa.json").read_text())  # the validation-best round's policy
    errors = [float(r.split(",")[2]) for r in rows[1:]]
    assert best["timesteps"] == [20, 40][int(np.argmin(errors))] and (run / "best_model.zip").is_file()
    # the shared network consumes the central env's set observation as it is: (M, R) rows in, (M, 3) out
    from stable_baselines3 import PPO

    model = PPO.load(run / "model.zip", device="cpu")
    env = TdoaSwarmEnv(TINY, observation="relative")
    obs, _ = env.reset(seed=3)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == env.action_space.shape == (20, 3)
    env.step(action)
    for m in (8, 12):
        small = tmp_path / f"m{m}.toml"
        replace(TINY, n_uavs=m).to_toml(small)
        res = tmp_path / f"eval{m}"
        assert main(["evaluate", "--model", str(run / "model.zip"), "--scenario", str(small), "--runs", "1",
                     "--out", str(res), "--with", "greedy-gradient", "--quiet"]) == 0
        data = json.loads((res / "results.json").read_text())
        assert data["scenario"]["n_uavs"] == m and data["methods"][meta["name"]]["mean_error_m"] > 0


def test_a_model_of_fixed_slots_refuses_another_swarm_size(tmp_path, capsys):
    from agents.cli import main
    from agents.policy import ModelPolicy
    from agents.train import train

    path = train(_imitation_cfg(tmp_path, observation="slots", timesteps=20, n_copies=1, epochs=1,
                                scenario=str(_toml(tmp_path, TINY))))
    policy = ModelPolicy(path)
    with pytest.raises(ValueError, match="layout fixes the swarm size"):
        policy.check(replace(TINY, n_uavs=8))
    assert main(["evaluate", "--model", str(path), "--scenario", str(_toml(tmp_path, replace(TINY, n_uavs=8))),
                 "--runs", "1", "--out", str(tmp_path / "never")]) == 2
    assert "incompatible model" in capsys.readouterr().err and not (tmp_path / "never").exists()


def _toml(tmp_path, cfg):
    path = tmp_path / f"scenario-{cfg.n_uavs}-{cfg.n_steps}.toml"
    cfg.to_toml(path)
    return path


def test_init_from_loads_the_weights_for_ppo_and_sac(tmp_path):
    import torch

    from agents.policy import ModelPolicy
    from agents.train import TrainConfig, load_source, make_model, make_vec_env, train

    bc = train(_imitation_cfg(tmp_path, timesteps=20, n_copies=1, epochs=2, scenario=str(_toml(tmp_path, TINY))))
    source = ModelPolicy(bc).model
    for algo in ("ppo", "sac"):
        cfg = TrainConfig(algo=algo, env="parallel", observation="relative", init_from=str(bc), n_copies=1,
                          out=str(tmp_path / "ft"), scenario=str(_toml(tmp_path, TINY)), progress_bar=False,
                          net_arch=(64, 64))
        venv = make_vec_env(cfg, TINY)
        model = make_model(cfg, venv, load_source(cfg, venv))
        src = source.policy.state_dict()
        dst = model.policy.state_dict()
        if algo == "ppo":
            for k in src:
                assert torch.equal(src[k], dst[k]), k
        else:
            for a, b in (("mlp_extractor.policy_net.0.weight", "actor.latent_pi.0.weight"),
                         ("mlp_extractor.policy_net.2.bias", "actor.latent_pi.2.bias"),
                         ("action_net.weight", "actor.mu.weight"),
                         ("features_extractor.std", "critic.features_extractor.std")):
                assert torch.equal(src[a], dst[b]), (a, b)
        obs = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (5, 68)), dtype=torch.float32)
        from agents.nets import deterministic_actions

        with torch.no_grad():
            want = deterministic_actions(source.policy, obs)
            got = deterministic_actions(model.policy, obs)
        torch.testing.assert_close(got, want if algo == "ppo" else torch.tanh(want))
    # and a whole fine-tuning run from the command line
    from agents.cli import main

    assert main(["train", "--algo", "ppo", "--env", "parallel", "--observation", "relative", "--init-from", str(bc),
                 "--timesteps", "100", "--n-copies", "1", "--n-steps", "5", "--batch-size", "50",
                 "--scenario", str(_toml(tmp_path, TINY)), "--out", str(tmp_path / "cli")]) == 0
    assert (tmp_path / "cli" / "ppo-init-parallel-relative-seed0" / "model.zip").is_file()


@pytest.mark.parametrize("argv, message", [
    (["--algo", "dagger", "--expert", "nope"], "unknown method"),
    (["--algo", "dagger", "--expert", "fixed"], "keeps its set"),
    (["--algo", "bc", "--expert", "lower-bound"], "a bound"),
    (["--algo", "bc"], "--expert is needed"),
    (["--algo", "ppo", "--expert", "greedy-gradient"], "--expert applies to bc and dagger only, not --algo ppo"),
    (["--algo", "bc", "--expert", "model:/no/such.zip"], "not found"),
    (["--algo", "dagger", "--expert", "greedy-gradient", "--resume"], "not resumable"),
    (["--algo", "ppo", "--init-from", "/no/such.zip"], "not found"),
    (["--algo", "dagger", "--expert", "greedy-gradient", "--init-from", "x.zip"],
     "--init-from applies to ppo and sac only, not --algo dagger"),
])
def test_bad_expert_or_init_from_exits_2_with_nothing_written(tmp_path, capsys, argv, message):
    from agents.cli import main

    out = tmp_path / "runs"
    assert main(["train", *argv, "--out", str(out), "--timesteps", "20"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_an_init_from_of_another_layout_exits_2_with_nothing_written(tmp_path, capsys):
    from agents.cli import main
    from agents.train import train

    slots = train(_imitation_cfg(tmp_path / "a", observation="slots", timesteps=20, n_copies=1, epochs=1,
                                 scenario=str(_toml(tmp_path, TINY))))
    out = tmp_path / "runs"
    assert main(["train", "--algo", "ppo", "--env", "parallel", "--observation", "relative", "--init-from",
                 str(slots), "--scenario", str(_toml(tmp_path, TINY)), "--out", str(out)]) == 2
    assert "incompatible --init-from" in capsys.readouterr().err and not out.exists()


def test_relative_frame_is_x_forward_y_left():
    view = _view(TINY, 0, steps=0)
    pos = view.uav_pos.copy()
    mean = view.track_mean.copy()
    mean[0, :3] = pos[0, 0] + np.array([0.0, 10_000.0, 0.0])  # the estimate 10 km north of UAV 0
    heading = view.uav_heading.copy()
    heading[0, 0] = 0.0  # UAV 0 flies east: the estimate is on its left
    x = api.relative_features(TINY, replace(view, track_mean=mean, uav_heading=heading))
    np.testing.assert_allclose(x[0, 0, 4:7], [0.0, 1.0, 0.0], atol=1e-12)
    heading[0, 0] = np.pi / 2  # flying north: straight ahead
    x = api.relative_features(TINY, replace(view, track_mean=mean, uav_heading=heading))
    np.testing.assert_allclose(x[0, 0, 4:7], [1.0, 0.0, 0.0], atol=1e-12)


def test_dagger_on_the_central_set_observation(tmp_path):
    from agents.train import train

    cfg = _imitation_cfg(tmp_path, algo="dagger", env="central", rounds=2, timesteps=20, n_copies=2, epochs=1,
                         scenario=str(_toml(tmp_path, TINY)))
    path = train(cfg)
    from agents.policy import ModelPolicy

    policy = ModelPolicy(path)
    assert policy.model.observation_space.shape == (20, 68)
    with pytest.raises(ValueError, match="layout fixes the swarm size"):  # flat MLP over the whole set
        policy.check(replace(TINY, n_uavs=8))


def test_sac_init_from_sac_keeps_its_network_and_log_std_settings(tmp_path):
    import torch

    from agents.nets import deterministic_actions
    from agents.train import TrainConfig, load_source, make_model, make_vec_env, train

    scen = str(_toml(tmp_path, TINY))
    base = dict(algo="sac", env="parallel", observation="relative", n_copies=1, scenario=scen, progress_bar=False,
                net_arch=(32, 32), learning_starts=0, batch_size=32)
    sac = train(TrainConfig(timesteps=40, out=str(tmp_path / "a"), log_std_init=-2.0, **base))
    from agents.policy import ModelPolicy

    source = ModelPolicy(sac).model
    cfg = TrainConfig(timesteps=40, out=str(tmp_path / "b"), init_from=str(sac), **base)
    venv = make_vec_env(cfg, TINY)
    model = make_model(cfg, venv, load_source(cfg, venv))
    assert type(model.policy.actor.latent_pi[1]) is type(source.policy.actor.latent_pi[1]) is torch.nn.ReLU
    obs = torch.as_tensor(np.random.default_rng(1).uniform(-1, 1, (4, 68)), dtype=torch.float32)
    with torch.no_grad():
        torch.testing.assert_close(deterministic_actions(model.policy, obs), deterministic_actions(source.policy, obs))
    fresh = make_model(TrainConfig(timesteps=40, out=str(tmp_path / "c"), log_std_init=-1.5, **base), venv)
    assert torch.all(fresh.policy.actor.log_std.bias == -1.5) and torch.all(fresh.policy.actor.log_std.weight == 0)


def test_sac_from_an_imitation_model_starts_with_its_log_std(tmp_path):
    from agents.train import TrainConfig, load_source, make_model, make_vec_env, train

    scen = str(_toml(tmp_path, TINY))
    bc = train(_imitation_cfg(tmp_path, timesteps=20, n_copies=1, epochs=1, scenario=scen))
    cfg = TrainConfig(algo="sac", env="parallel", observation="relative", init_from=str(bc), n_copies=1,
                      out=str(tmp_path / "s"), scenario=scen, progress_bar=False)
    venv = make_vec_env(cfg, TINY)
    model = make_model(cfg, venv, load_source(cfg, venv))
    assert np.allclose(model.policy.actor.log_std.bias.detach().numpy(), -1.0)


def test_eval_log_survives_resume_and_drops_a_killed_runs_rows(tmp_path):
    from agents.train import TrainConfig, train

    kw = dict(algo="ppo", env="central", n_copies=1, n_steps=5, batch_size=5, checkpoint_every=10, eval_every=5,
              eval_runs=1, out=str(tmp_path), scenario=str(_toml(tmp_path, TINY)), progress_bar=False,
              net_arch=(16,))
    train(TrainConfig(timesteps=10, **kw))
    run = tmp_path / "ppo-central-seed0"
    log = run / "eval.csv"
    log.write_text(log.read_text() + "99.00,500,1.000,1.000\n")  # a killed run's row past the checkpoint
    train(TrainConfig(timesteps=20, **kw), resume=True)
    rows = log.read_text().splitlines()
    assert rows[0].startswith("wall_s,") and not any(r.startswith("99.00,500") for r in rows)
    steps = [int(r.split(",")[1]) for r in rows[1:]]
    assert steps == sorted(steps) and steps[-1] == 20


@pytest.mark.parametrize("argv, message", [
    (["--algo", "ppo", "--rounds", "3"], "--rounds applies to dagger only"),
    (["--algo", "sac", "--n-steps", "10"], "--n-steps applies to ppo only"),
    (["--algo", "sac", "--epochs", "3"], "--epochs applies to"),
    (["--algo", "ppo", "--normalize-obs", "--init-from", "m.zip"], "exclude each other"),
])
def test_flags_that_would_be_ignored_are_refused(tmp_path, capsys, argv, message):
    from agents.cli import main

    assert main(["train", *argv, "--out", str(tmp_path / "r")]) == 2
    assert message in capsys.readouterr().err and not (tmp_path / "r").exists()


def test_gdop_after_the_first_step_leaves_out_step_one():
    from baselines.harness import summarise

    ep = {k: np.zeros(3) for k in ("error", "track_error", "decision_s", "h_error", "v_error")}
    ep["gdop"] = np.array([50_000.0, 500.0, 700.0])
    out = summarise({"m": {0: ep}}, TINY, 0, 1)["methods"]["m"]
    assert out["mean_gdop_m"] == pytest.approx(17_066.666, rel=1e-6)
    assert out["mean_gdop_after_first_m"] == 600.0 and out["median_gdop_after_first_m"] == 600.0

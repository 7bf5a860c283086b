import json
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from stable_baselines3.common.vec_env import VecCheckNan, VecNormalize  # noqa: E402

import tdoa_env  # noqa: E402
from agents.cli import main  # noqa: E402
from agents.train import TrainConfig, train  # noqa: E402
from agents.vec_env import CentralVecEnv, ParallelVecEnv  # noqa: E402
from tdoa_env import ScenarioConfig, TdoaSwarmEnv  # noqa: E402

torch.set_num_threads(1)
TINY = ScenarioConfig(duration=300.0)  # 5-step missions


def _cfg(tmp_path, algo, env, **kw):
    base = dict(algo=algo, env=env, timesteps=2000, out=str(tmp_path), n_copies=2, checkpoint_every=500,
                batch_size=100, progress_bar=False, net_arch=(64, 64), **({"n_steps": 50} if algo == "ppo" else {}))
    base.update(kw)  # a parameter of another algorithm is refused, not ignored
    return TrainConfig(**base)


@pytest.mark.parametrize("algo, env", [("ppo", "central"), ("sac", "central"), ("ppo", "parallel"),
                                       ("sac", "parallel")])
def test_training_smoke(tmp_path, algo, env):
    # 600 steps check the outputs (a checkpoint at 500 among them): 6 central PPO rollouts of
    # 50 steps x 2 copies, or one parallel one (50 x 20 UAVs x 2); SAC learning from step 300
    cfg = _cfg(tmp_path, algo, env, timesteps=600, **({"learning_starts": 300} if algo == "sac" else {}))
    path = train(cfg)
    run = tmp_path / f"{algo}-{env}-seed0"
    assert path == run / "model.zip" and path.is_file()
    meta = json.loads((run / "model.tdoa.json").read_text())
    assert meta["algo"] == algo and meta["env"] == env and meta["timesteps"] >= cfg.timesteps
    assert (run / "checkpoints" / "latest.txt").is_file()
    assert any((run / "tb").iterdir())
    assert json.loads((run / "config.json").read_text())["seed"] == 0


@pytest.mark.parametrize("algo, env", [("ppo", "central"), ("ppo", "parallel"), ("sac", "central")])
def test_checkpoint_and_resume_give_the_same_continuation(tmp_path, algo, env):
    # 6 PPO rollouts (3 on each side of the checkpoint); SAC half of them (a gradient step each),
    # still learning on both sides of the checkpoint (learning starts at 100 of 300)
    kw = dict(checkpoint_every=10**9, **({"learning_starts": 100} if algo == "sac" else {}))
    total = 300 if algo == "sac" else 600
    full = train(_cfg(tmp_path / "a", algo, env, timesteps=total, **kw))
    train(_cfg(tmp_path / "b", algo, env, timesteps=total // 2, **kw))  # checkpoint at the end
    resumed = train(_cfg(tmp_path / "b", algo, env, timesteps=total, **kw), resume=True)
    from stable_baselines3 import PPO, SAC

    cls = PPO if algo == "ppo" else SAC
    a = cls.load(full, device="cpu").policy.state_dict()
    b = cls.load(resumed, device="cpu").policy.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_central_vec_env_matches_single_envs_and_sb3_conventions():
    venv = VecCheckNan(CentralVecEnv(3, TINY), raise_exception=True)
    venv.seed(7)
    obs = venv.reset()
    singles = [TdoaSwarmEnv(TINY) for _ in range(3)]
    s_obs = [env.reset(seed=7 + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(s_obs))
    rng = np.random.default_rng(0)
    for t in range(TINY.n_steps):
        act = rng.uniform(-1, 1, (3, 20, 3)).astype(np.float32)
        obs, rew, done, infos = venv.step(act)
        for i, env in enumerate(singles):
            o, r, _, trunc, _ = env.step(act[i])
            assert rew[i] == pytest.approx(r, rel=1e-6)
            if trunc:
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o)
                assert infos[i]["TimeLimit.truncated"] is True and "episode" in infos[i]
            else:
                np.testing.assert_array_equal(obs[i], o)
        assert done.all() == (t == TINY.n_steps - 1)
    # after the end the copies were reset at once (their next episode)
    assert not np.array_equal(obs[0], infos[0]["terminal_observation"])
    wrapped = VecNormalize(CentralVecEnv(2, TINY))
    wrapped.reset()
    o, r, d, i = wrapped.step(np.zeros((2, 20, 3), np.float32))
    assert o.shape == (2, 171) and r.shape == (2,) and d.dtype == bool and len(i) == 2


def test_parallel_vec_env_is_parameter_sharing_over_the_pettingzoo_env():
    venv = VecCheckNan(ParallelVecEnv(2, TINY), raise_exception=True)
    assert venv.num_envs == 40 and venv.action_space.shape == (3,)
    venv.seed(3)
    obs = venv.reset()
    pz = [tdoa_env.parallel_env(config=TINY) for _ in range(2)]
    pz_obs = [p.reset(seed=3 + c)[0] for c, p in enumerate(pz)]
    for c in range(2):
        np.testing.assert_array_equal(obs[c * 20:(c + 1) * 20], np.stack([pz_obs[c][f"uav_{i}"] for i in range(20)]))
    rng = np.random.default_rng(1)
    for t in range(TINY.n_steps):
        act = rng.uniform(-1, 1, (40, 3)).astype(np.float32)
        obs, rew, done, infos = venv.step(act)
        for c, p in enumerate(pz):
            o, r, _, tr, _ = p.step({f"uav_{i}": act[c * 20 + i] for i in range(20)})
            np.testing.assert_allclose(rew[c * 20:(c + 1) * 20], [r[f"uav_{i}"] for i in range(20)], rtol=1e-6)
            if t == TINY.n_steps - 1:
                assert all(tr.values()) and done[c * 20:(c + 1) * 20].all()
                np.testing.assert_array_equal(infos[c * 20]["terminal_observation"], o["uav_0"])
                assert infos[c * 20 + 5]["TimeLimit.truncated"] is True


def test_vec_env_state_round_trip():
    a = CentralVecEnv(2, TINY)
    a.seed(0)
    a.reset()
    a.step(np.zeros((2, 20, 3), np.float32))
    saved = a.get_state()
    x = a.step(np.ones((2, 20, 3), np.float32))[0]
    b = CentralVecEnv(2, TINY)
    b.set_state(saved)
    np.testing.assert_array_equal(b.step(np.ones((2, 20, 3), np.float32))[0], x)


def test_evaluate_rejects_bad_model_files(tmp_path, capsys, placeholder_figures):
    missing = tmp_path / "nope.zip"
    assert main(["evaluate", "--model", str(missing), "--runs", "1", "--out", str(tmp_path / "o1")]) == 2
    assert "not found" in capsys.readouterr().err
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    junk.with_name("junk.tdoa.json").write_text(json.dumps({"algo": "ppo", "env": "central"}))
    assert main(["evaluate", "--model", str(junk), "--runs", "1", "--out", str(tmp_path / "o2")]) == 2
    assert "cannot load model" in capsys.readouterr().err
    bare = tmp_path / "bare.zip"
    with zipfile.ZipFile(bare, "w") as z:
        z.writestr("x", "y")
    assert main(["evaluate", "--model", str(bare), "--runs", "1", "--out", str(tmp_path / "o3")]) == 2
    assert "not a tdoa-swarm model" in capsys.readouterr().err
    # a model trained on 8 UAVs does not fit the paper's 20 (without --scenario it gets its own)
    small = tmp_path / "small.toml"
    ScenarioConfig(n_uavs=8, duration=300.0).to_toml(small)
    path = train(TrainConfig(algo="ppo", env="central", timesteps=200, out=str(tmp_path / "m"), n_copies=2,
                             n_steps=50, batch_size=50, scenario=str(small), progress_bar=False, net_arch=(16,)))
    assert main(["evaluate", "--model", str(path), "--scenario", "paper", "--runs", "1", "--out",
                 str(tmp_path / "o4")]) == 2
    assert "incompatible model" in capsys.readouterr().err
    for o in ("o1", "o2", "o3", "o4"):
        assert not (tmp_path / o).exists()
    # and the right scenario evaluates through the harness, with a baseline beside it
    out = tmp_path / "ok"
    assert main(["evaluate", "--model", str(path), "--scenario", str(small), "--runs", "1", "--out", str(out),
                 "--with", "fixed", "--quiet"]) == 0
    data = json.loads((out / "results.json").read_text())
    assert set(data["methods"]) == {"ppo-central-seed0", "fixed"}

"""The distributed suite (``make test-distributed``, in ``.venv-ray``): the Ray backend of the
harness, RLlib training, TorchRL's env checkers. Skipped where Ray is not installed."""

import json

import numpy as np
import pytest

pytestmark = pytest.mark.distributed
ray = pytest.importorskip("ray")

import tdoa_env  # noqa: E402
from agents.cli import main  # noqa: E402
from baselines import harness  # noqa: E402
from tdoa_env import ScenarioConfig  # noqa: E402

TINY = ScenarioConfig(duration=600.0)  # 10-step missions


@pytest.fixture(scope="module")
def tiny_toml(tmp_path_factory):
    path = tmp_path_factory.mktemp("scen") / "tiny.toml"
    TINY.to_toml(path)
    return path


def test_ray_backend_gives_the_local_backends_per_step_errors():
    methods = ["fixed", "greedy-gradient", "random"]
    local = harness.compare(methods, TINY, 3, seed=5, workers=1, progress=False)
    remote = harness.compare(methods, TINY, 3, seed=5, workers=2, progress=False, backend="ray")
    for m in methods:
        for key in ("per_step_error_m", "per_step_gdop_m", "run_mean_error_m", "per_step_track_error_m"):
            np.testing.assert_array_equal(np.array(remote["methods"][m][key], dtype=float),
                                          np.array(local["methods"][m][key], dtype=float), err_msg=f"{m} {key}")
    assert not ray.is_initialized()  # the local Ray started for the run is shut down


def test_rllib_training_resumes_and_evaluates_through_the_harness(tmp_path, tiny_toml, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # a relative --out, as users give it (RLlib takes relative paths for URIs)
    out = tmp_path / "runs"
    common = ["train", "--backend", "rllib", "--algo", "ppo", "--env", "parallel", "--n-steps", "10", "--n-copies",
              "10", "--batch-size", "50", "--epochs", "2", "--out", "runs"]
    assert main(common + ["--timesteps", "4000", "--scenario", str(tiny_toml)]) == 0
    run = out / "ppo-rllib-parallel-relative-seed0"
    assert (run / "checkpoints" / "latest.txt").read_text() == "step_4000"
    assert main(common + ["--timesteps", "8000", "--resume"]) == 0
    rows = (run / "progress.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == [2000, 4000, 6000, 8000]
    assert any((run / "tb").iterdir())
    meta = json.loads((run / "model.tdoa.json").read_text())
    assert meta["backend"] == "rllib" and meta["timesteps"] == 8000
    assert [p.name for p in run.glob("model-step_*")] == ["model-step_8000"] == [meta["module"]]
    assert main(common + ["--timesteps", "10000", "--resume", "--num-env-runners", "1"]) == 2  # the run's own only
    assert "num_env_runners" in capsys.readouterr().err
    res = tmp_path / "eval"
    assert main(["evaluate", "--model", "runs/ppo-rllib-parallel-relative-seed0", "--runs", "2", "--out", str(res),
                 "--with", "greedy-gradient", "--quiet"]) == 0
    data = json.loads((res / "results.json").read_text())
    assert set(data["methods"]) == {meta["name"], "greedy-gradient"}
    # the relative model flies another swarm size too
    small = tmp_path / "m8.toml"
    ScenarioConfig(duration=600.0, n_uavs=8).to_toml(small)
    assert main(["evaluate", "--model", str(run), "--scenario", str(small), "--runs", "1", "--out",
                 str(tmp_path / "eval8"), "--quiet"]) == 0
    # a broken module is refused before any episode
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(run, broken)
    (broken / meta["module"] / "class_and_ctor_args.pkl").write_bytes(b"garbage")
    capsys.readouterr()
    assert main(["evaluate", "--model", str(broken), "--runs", "1", "--out", str(tmp_path / "never")]) == 2
    assert "cannot load the RLlib module" in capsys.readouterr().err and not (tmp_path / "never").exists()


@pytest.mark.parametrize("argv, message", [
    (["train", "--backend", "rllib", "--algo", "sac", "--env", "parallel"], "ppo only"),
    (["train", "--backend", "rllib", "--algo", "ppo", "--env", "central"], "--env parallel"),
    (["train", "--backend", "rllib", "--algo", "ppo", "--env", "parallel", "--address", "127.0.0.1:1"],
     "cannot reach"),
    (["compare", "--backend", "ray", "--address", "127.0.0.1:1", "--runs", "1", "--methods", "fixed"], "cannot reach"),
    (["compare", "--address", "127.0.0.1:1", "--runs", "1", "--methods", "fixed"], "needs --backend ray"),
    (["train", "--backend", "rllib", "--algo", "ppo", "--env", "parallel", "--eval-every", "10"], "SB3 backend"),
    (["train", "--backend", "rllib", "--algo", "ppo", "--env", "parallel", "--address", "auto"], "cannot start"),
])
def test_bad_distributed_input_exits_2_with_nothing_written(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_silent_listener_is_not_taken_for_a_ray_cluster(tmp_path, capsys):
    import socket

    with socket.socket() as listener:  # accepts connections, never answers
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        address = f"127.0.0.1:{listener.getsockname()[1]}"
        assert main(["compare", "--backend", "ray", "--address", address, "--runs", "1", "--methods", "fixed",
                     "--out", str(tmp_path / "out")]) == 2
    assert "cannot reach" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_torchrl_env_checkers_pass_on_both_envs():
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from torchrl.envs import GymEnv, PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    for observation in ("slots", "relative"):
        check_env_specs(GymEnv(tdoa_env.ENV_ID, config=TINY, max_episode_steps=TINY.n_steps, observation=observation))
        check_env_specs(PettingZooWrapper(env=tdoa_env.parallel_env(config=TINY, observation=observation),
                                          use_mask=False))

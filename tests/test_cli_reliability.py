"""The CLI under hostile input and interruption: usage errors exit 2 before any work with one
line and nothing written; workers die with their parent; outputs are entirely old or new;
runs are never lost or mixed; the training budget is what --timesteps says."""

import contextlib
import importlib
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents.cli import main
from baselines import fileio, harness, plots
from tdoa_env import ScenarioConfig

SMALL = ScenarioConfig(n_uavs=8, duration=300.0)  # 5-step missions, 70 sets: fast to train on
FORK = multiprocessing.get_context("fork")


def _snapshot(root: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}


def _usage_error(capsys, argv, message):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tdoa-swarm: error: "), err
    assert "Traceback" not in err and message in err, err


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if any work starts (an episode, a VecEnv, a model load)."""
    def work(*a, **k):
        raise AssertionError("work started before the arguments were checked")

    monkeypatch.setattr(harness, "compare", work)
    try:
        train_module = importlib.import_module("agents.trainers.sb3")
    except ImportError:  # pragma: no cover - without the rl extra
        return
    monkeypatch.setattr(train_module, "make_vec_env", work)


@pytest.fixture
def small_toml(tmp_path):
    path = tmp_path / "small.toml"
    SMALL.to_toml(path)
    return str(path)


def _fake_model(tmp_path, meta) -> str:
    model = tmp_path / "m" / "model.zip"
    model.parent.mkdir()
    model.write_bytes(b"PK")
    (tmp_path / "m" / "model.tdoa.json").write_text(json.dumps(meta))
    return str(model)


# ------------------------------------------------------------------------------- 1. usage errors
@pytest.mark.parametrize("args, message", [
    (["compare", "--seed", "-1"], "--seed must be an int >= 0"),
    (["compare", "--workers", "0"], "--workers must be an int >= 1"),
    (["compare", "--workers", "-3"], "--workers must be an int >= 1"),
    (["compare", "--runs", "0"], "--runs must be an int >= 1"),
    (["compare", "--methods", ","], "--methods names no method"),
    (["compare", "--methods", " , ,"], "--methods names no method"),
    (["compare", "--seed", "x"], "argument --seed: invalid int value"),
    (["compare", "--bogus"], "unrecognized arguments"),
    (["evaluate", "--model", "m.zip", "--seed", "-1"], "--seed must be an int >= 0"),
    (["evaluate", "--model", "m.zip", "--workers", "0"], "--workers must be an int >= 1"),
    (["evaluate", "--model", "m.zip", "--runs", "0"], "--runs must be an int >= 1"),
    (["evaluate", "--model", "m.zip", "--with", ","], "--with names no method"),
    (["evaluate", "--model", "m.zip"], "model file not found"),
    (["evaluate"], "--model"),
    (["train", "--seed", "-1"], "seed must be an int >= 0"),
    (["train", "--timesteps", "0"], "timesteps must be an int >= 1"),
    (["train", "--log-std-init", "nan"], "log_std_init must be a finite number"),
    (["train", "--log-std-init", "inf"], "log_std_init must be a finite number"),
    (["train", "--algo", "dqn"], "invalid choice"),
    (["train", "--resume", "--overwrite"], "not allowed with"),
    (["train", "--resume"], "no run to resume"),
    (["train", "--scenario", "nowhere.toml"], "scenario file not found"),
])
def test_usage_errors_exit_2_with_one_line_before_any_work(tmp_path, capsys, no_work, args, message):
    out = tmp_path / "out"
    _usage_error(capsys, args + ["--out", str(out)], message)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [["compare"], ["evaluate", "--model", "MODEL"], ["train"]])
@pytest.mark.parametrize("where", ["file", "under-file"])
def test_out_that_is_a_file_is_refused_up_front(tmp_path, capsys, no_work, command, where):
    blocker = tmp_path / "blocker"
    blocker.write_text("mine")
    model = _fake_model(tmp_path, {"algo": "ppo", "env": "central"})
    out = blocker if where == "file" else blocker / "sub"
    before = _snapshot(tmp_path)
    _usage_error(capsys, [model if a == "MODEL" else a for a in command] + ["--out", str(out)],
                 "which is a file" if where == "under-file" or command == ["train"] else "is not a folder")
    assert _snapshot(tmp_path) == before


def test_out_may_not_be_the_current_folder(tmp_path, capsys, no_work, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _usage_error(capsys, ["compare", "--out", "."], "current folder")
    _usage_error(capsys, ["compare", "--out", ".."], "current folder")


def test_scenario_with_a_401_digit_integer(tmp_path, capsys, no_work):
    for key in ("duration", "n_uavs", "sigma_toa"):
        bad = tmp_path / f"{key}.toml"
        bad.write_text(f"{key} = 1{'0' * 400}\n")
        for command in (["compare"], ["train"]):
            _usage_error(capsys, command + ["--scenario", str(bad), "--out", str(tmp_path / "out")], key)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("meta, message", [
    ([1, 2], "expected a JSON object"),
    ("ppo", "expected a JSON object"),
    ({"algo": ["ppo"], "env": "central"}, "unknown algorithm"),
    ({"algo": "ppo", "env": 3}, "unknown env"),
    ({"algo": "ppo", "env": "central", "scenario": [1]}, "unreadable scenario"),
    ({"algo": "ppo", "env": "central", "scenario": {"n_uavs": 10**400}}, "unreadable scenario"),
])
def test_evaluate_rejects_malformed_model_metadata(tmp_path, capsys, no_work, meta, message):
    model = _fake_model(tmp_path, meta)
    _usage_error(capsys, ["evaluate", "--model", model, "--out", str(tmp_path / "out")], message)
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------- 3. workers die with parent
def _dead_pid() -> int:
    p = FORK.Process(target=os._exit, args=(0,))
    p.start()
    p.join()
    return p.pid


def test_worker_initializer_exits_when_the_parent_is_already_gone():
    p = FORK.Process(target=harness._die_with_parent, args=(_dead_pid(),))
    p.start()
    p.join(10)
    assert p.exitcode == 1


def _watchdog_child(parent):
    harness._start_watchdog(parent, 0.05)
    time.sleep(30)


def test_watchdog_fallback_exits_when_the_parent_changes():
    p = FORK.Process(target=_watchdog_child, args=(_dead_pid(),))
    t0 = time.monotonic()
    p.start()
    p.join(10)
    assert p.exitcode == 1 and time.monotonic() - t0 < 5


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == pid and fields[0] not in "ZX":
                out.append(int(entry.name))
    return out


def _compare_with_workers(tmp_path) -> tuple[subprocess.Popen, list[int]]:
    """A compare with 2 workers in a child process, once both workers are inside episodes."""
    code = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "from agents.cli import main; "
            f"sys.exit(main(['compare', '--runs', '4', '--methods', 'screening', '--workers', '2', '--quiet', "
            f"'--out', {str(tmp_path / 'out')!r}]))")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=Path(__file__).parents[1], stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 60
    while len(workers := _children(proc.pid)) < 2:
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"no workers started: {proc.communicate()[1]}")
        time.sleep(0.1)
    time.sleep(1.0)
    return proc, workers


def _assert_gone(workers: list[int], within: float) -> None:
    deadline = time.monotonic() + within
    while alive := [w for w in workers if fileio.pid_alive(w)]:
        if time.monotonic() > deadline:
            for w in alive:  # leave no orphans behind
                with contextlib.suppress(ProcessLookupError):
                    os.kill(w, signal.SIGKILL)
            pytest.fail(f"workers {alive} outlived their parent")
        time.sleep(0.1)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkill_of_compare_kills_its_workers(tmp_path):
    proc, workers = _compare_with_workers(tmp_path)
    proc.kill()
    proc.communicate()
    _assert_gone(workers, 10)
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_of_compare_stops_at_once(tmp_path):
    proc, workers = _compare_with_workers(tmp_path)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err.strip().splitlines()[-1] == "tdoa-swarm: interrupted", err
    assert time.monotonic() - t0 < 10  # not after every queued episode
    _assert_gone(workers, 10)
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------- 3. outputs: old or new
def _results(seed=0):
    cfg = ScenarioConfig(duration=180.0)
    ep = {"error": np.array([1.0, 2.0, 3.0]) + seed, "track_error": np.array([1.0, 2.0, 3.0]),
          "gdop": np.array([2.0, 3.0, 4.0]), "decision_s": np.array([0.1, 0.2, 0.3])}
    return harness.summarise({"x": {0: ep}}, cfg, seed=seed, runs=1)


def _old_out(tmp_path) -> Path:
    out = tmp_path / "out"
    harness.write_outputs(_results(seed=1), out)
    (out / "fig6_trajectories.png").write_bytes(b"old png of a run with trajectories")
    (out / "notes.txt").write_text("the user's own")
    (out / "model").mkdir()
    (out / "model" / "results.json").write_text("another result folder")
    return out


def _siblings(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def test_write_outputs_replaces_every_output_and_keeps_the_users_files(tmp_path, placeholder_figures):
    out = _old_out(tmp_path)
    written = harness.write_outputs(_results(seed=2), out)
    assert json.loads((out / "results.json").read_text())["seed"] == 2
    assert not (out / "fig6_trajectories.png").exists()  # the old run's: not beside the new results
    assert (out / "notes.txt").read_text() == "the user's own"
    assert (out / "model" / "results.json").read_text() == "another result folder"
    assert {p.name for p in written} <= set(harness.OUTPUT_NAMES) and all(p.is_file() for p in written)
    assert _siblings(out) == []


def test_a_failure_while_writing_leaves_the_old_folder(tmp_path, monkeypatch, placeholder_figures):
    out = _old_out(tmp_path)
    before = _snapshot(out)

    def broken(fig):
        raise OSError("disk full")

    monkeypatch.setattr(plots, "png_bytes", broken)
    with pytest.raises(OSError, match="disk full"):
        harness.write_outputs(_results(seed=2), out)
    assert _snapshot(out) == before and _siblings(out) == []


def _killed_while_writing(out: Path) -> None:
    def die(fig):
        os.kill(os.getpid(), signal.SIGKILL)

    plots.png_bytes = die  # in the forked child only
    harness.write_outputs(_results(seed=3), out)


def test_sigkill_while_writing_leaves_the_old_folder_and_the_next_run_cleans_up(tmp_path, placeholder_figures):
    out = _old_out(tmp_path)
    before = _snapshot(out)
    p = FORK.Process(target=_killed_while_writing, args=(out,))
    p.start()
    p.join(60)
    assert p.exitcode == -signal.SIGKILL
    assert _snapshot(out) == before  # entirely old
    assert len(_siblings(out)) == 1  # the killed run's half-written folder
    harness.write_outputs(_results(seed=4), out)
    assert json.loads((out / "results.json").read_text())["seed"] == 4
    assert (out / "notes.txt").is_file() and _siblings(out) == []


def test_stale_sibling_holding_user_files_gives_them_back(tmp_path, placeholder_figures):
    out = _old_out(tmp_path)
    stale = tmp_path / f".out.tmp-{_dead_pid()}-abcd"  # killed after the swap, before cleaning up
    stale.mkdir()
    (stale / "results.json").write_text("older")
    (stale / "mine.txt").write_text("keep me")
    harness.write_outputs(_results(seed=5), out)
    assert (out / "mine.txt").read_text() == "keep me" and _siblings(out) == []


def test_cli_compare_into_an_existing_folder(tmp_path, capsys):
    out = _old_out(tmp_path)
    toml = tmp_path / "short.toml"
    ScenarioConfig(duration=180.0).to_toml(toml)
    assert main(["compare", "--runs", "1", "--methods", "fixed", "--workers", "1", "--quiet", "--scenario", str(toml),
                 "--out", str(out)]) == 0
    data = json.loads((out / "results.json").read_text())
    assert set(data["methods"]) == {"fixed"} and (out / "fig6_trajectories.png").stat().st_size > 1000
    assert (out / "notes.txt").is_file() and _siblings(out) == []


def test_atomic_path_keeps_the_old_file_on_error(tmp_path):
    target = tmp_path / "model.zip"
    target.write_bytes(b"trained")
    with pytest.raises(RuntimeError), fileio.atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError
    assert target.read_bytes() == b"trained" and os.listdir(tmp_path) == ["model.zip"]


# ---------------------------------------------------------------------------- 2, 3, 4. training
try:
    import stable_baselines3  # noqa: F401
    import torch

    torch.set_num_threads(1)
    needs_sb3 = pytest.mark.skipif(False, reason="")
except ImportError:  # pragma: no cover
    needs_sb3 = pytest.mark.skip(reason="needs the rl extra")


def _train_args(out, toml, *extra):
    return ["train", "--algo", "ppo", "--env", "central", "--seed", "0", "--timesteps", "100", "--scenario", toml,
            "--out", str(out), *extra]


def _lib_cfg(tmp_path, toml, **kw):
    from agents.train import TrainConfig

    base = dict(algo="ppo", env="central", timesteps=300, out=str(tmp_path / "runs"), scenario=toml, n_copies=2,
                n_steps=50, batch_size=50, checkpoint_every=10**9, progress_bar=False, net_arch=(16,))
    base.update(kw)
    return TrainConfig(**base)


@needs_sb3
def test_train_into_an_existing_run_is_refused_and_overwrite_replaces_it(tmp_path, capsys, small_toml):
    out = tmp_path / "runs"
    run = out / "ppo-central-seed0"
    assert main(_train_args(out, small_toml)) == 0
    capsys.readouterr()
    model = (run / "model.zip").read_bytes()
    (run / "checkpoints" / "step_999999.zip").write_bytes(b"an old checkpoint")
    before = _snapshot(run)
    _usage_error(capsys, _train_args(out, small_toml), "--resume")
    _usage_error(capsys, _train_args(out, small_toml), "--overwrite")
    _usage_error(capsys, _train_args(out, small_toml, "--overwrite", "--log-std-init", "nan"), "log_std_init")
    _usage_error(capsys, _train_args(out, small_toml, "--resume", "--algo", "sac"), "no run to resume")
    assert _snapshot(run) == before and sorted(p.name for p in out.iterdir()) == ["ppo-central-seed0"]
    assert main(_train_args(out, small_toml, "--overwrite", "--seed", "0")) == 0
    assert not (run / "checkpoints" / "step_999999.zip").exists()
    assert (run / "model.zip").is_file() and (run / "model.zip").read_bytes() != b""
    assert sorted(p.name for p in out.iterdir()) == ["ppo-central-seed0"]  # the old run moved aside is gone
    assert json.loads((run / "model.tdoa.json").read_text())["scenario"]["n_uavs"] == 8 and model


@needs_sb3
def test_resume_against_another_algorithm_names_the_existing_run(tmp_path, capsys, small_toml):
    from agents.train import train

    train(_lib_cfg(tmp_path, small_toml))
    _usage_error(capsys, _train_args(tmp_path / "runs", small_toml, "--resume", "--algo", "sac"),
                 "ppo-central-seed0")
    assert not (tmp_path / "runs" / "sac-central-seed0").exists()


@needs_sb3
def test_resume_drops_progress_rows_of_the_killed_run(tmp_path, small_toml):
    from agents.train import train

    cfg = _lib_cfg(tmp_path, small_toml)
    train(cfg)  # its last checkpoint: 300 timesteps
    progress = cfg.run_dir / "progress.csv"
    with progress.open("a") as fh:  # what a run killed after its checkpoint logged
        fh.write("310,12345.000000\n400,12345.000000\n41")
    train(_lib_cfg(tmp_path, small_toml, timesteps=600), resume=True)
    rows = progress.read_text().splitlines()
    assert rows[0] == "timesteps,episode_return"
    steps = [float(r.split(",")[0]) for r in rows[1:]]
    assert steps == sorted(steps) and steps[-1] <= 600
    assert not any("12345" in r for r in rows)
    assert [p.name for p in cfg.run_dir.rglob(".*")] == []  # no temporary files left


@needs_sb3
def test_resume_refuses_other_settings(tmp_path, small_toml):
    from agents.train import train

    train(_lib_cfg(tmp_path, small_toml))
    with pytest.raises(ValueError, match="learning_rate"):
        train(_lib_cfg(tmp_path, small_toml, timesteps=600, learning_rate=1e-3), resume=True)


@needs_sb3
def test_train_stops_at_the_budget_and_the_progress_bar_agrees(tmp_path, small_toml, monkeypatch):
    from stable_baselines3 import PPO

    from agents.train import train

    totals = []
    learn = PPO.learn

    def spy(self, total_timesteps, *a, **k):
        totals.append(total_timesteps)  # SB3's progress bar total: the same number
        return learn(self, total_timesteps, *a, **k)

    monkeypatch.setattr(PPO, "learn", spy)
    cfg = _lib_cfg(tmp_path, small_toml, env="parallel", timesteps=1000)
    assert cfg.n_envs(8) == 16 and cfg.rollout(8) == 800 and cfg.budget(8) == 1600
    train(cfg)
    meta = json.loads((cfg.run_dir / "model.tdoa.json").read_text())
    assert cfg.timesteps <= meta["timesteps"] < cfg.timesteps + cfg.rollout(8)
    assert totals == [meta["timesteps"]]
    # the paper scenario's parallel env: 8 copies x 20 agents = 160 sub-envs, rollouts of 16000
    from agents.train import TrainConfig

    assert TrainConfig(env="parallel", timesteps=16_000).budget(20) == 16_000
    assert TrainConfig(env="parallel", timesteps=16_001).budget(20) == 32_000
    assert TrainConfig(env="central", timesteps=4000).budget(20) == 4000


@needs_sb3
def test_evaluate_defaults_to_the_models_own_scenario(tmp_path, capsys, small_toml, placeholder_figures):
    from agents.train import train

    path = train(_lib_cfg(tmp_path, small_toml, timesteps=100))
    out = tmp_path / "eval"
    assert main(["evaluate", "--model", str(path), "--runs", "1", "--quiet", "--out", str(out)]) == 0
    assert json.loads((out / "results.json").read_text())["scenario"]["n_uavs"] == 8
    capsys.readouterr()
    _usage_error(capsys, ["evaluate", "--model", str(path), "--runs", "1", "--scenario", "paper", "--out",
                          str(tmp_path / "eval2")], "incompatible model")
    assert not (tmp_path / "eval2").exists()


# ---------------------------------------------------------------- found in review
def test_compare_checks_a_model_before_any_episode(tmp_path, capsys):
    fake = tmp_path / "fake.zip"
    fake.write_bytes(b"not a model")
    out = tmp_path / "o"
    t0 = time.perf_counter()
    assert main(["compare", "--methods", f"random,fixed-optimised,model:{fake}", "--runs", "3", "--workers", "1",
                 "--out", str(out), "--quiet"]) == 2
    assert "not a tdoa-swarm model" in capsys.readouterr().err
    assert time.perf_counter() - t0 < 5.0  # no episode ran (fixed-optimised alone takes ~2 s a run)
    assert not out.exists()


def test_a_policy_prefix_without_a_loader_is_refused():
    with pytest.raises(ValueError, match="no policy loader for 'nosuch:'"):
        harness.check_methods(["nosuch:thing"])


def test_two_trainings_cannot_share_a_run_folder(tmp_path):
    from agents.train import _exclusive

    run = tmp_path / "runs" / "ppo-central-seed0"
    with _exclusive(run):
        with pytest.raises(ValueError, match="in use by another training"):
            with _exclusive(run):
                pass
    # a lock left by a process that is gone is taken over
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (run.parent / f".{run.name}.lock").write_text(str(dead.pid))
    with _exclusive(run):
        pass
    assert not (run.parent / f".{run.name}.lock").exists()


def test_ray_backend_without_ray_exits_2_naming_the_extra(tmp_path, capsys):
    import importlib.util

    if importlib.util.find_spec("ray") is not None:
        pytest.skip("Ray is installed here (the distributed suite covers the backend)")
    from agents.cli import main

    for argv in (["compare", "--backend", "ray", "--runs", "1", "--methods", "fixed"],
                 ["train", "--backend", "rllib", "--algo", "ppo", "--env", "parallel"]):
        assert main(argv + ["--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert "distributed" in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / "out").exists()


def test_compare_help_names_and_describes_every_method(capsys):
    from agents.cli import main
    from baselines import harness

    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    out = capsys.readouterr().out
    assert set(harness.METHOD_DESCRIPTIONS) == set(harness.METHODS)
    for name, text in harness.METHOD_DESCRIPTIONS.items():
        assert f"  {name} " in out and text[:40] in " ".join(out.split())


@needs_sb3
def test_evaluate_keeps_a_model_named_like_a_with_method(tmp_path, capsys, small_toml, placeholder_figures):
    """A model whose metadata name is also a --with method gets a row of its own (model:PATH)
    instead of overwriting, or being overwritten by, the method's."""
    from agents.train import train

    path = train(_lib_cfg(tmp_path, small_toml, timesteps=100))
    meta_path = path.with_name(path.name.removesuffix(".zip") + ".tdoa.json")
    meta = json.loads(meta_path.read_text())
    meta["name"] = "random"
    meta_path.write_text(json.dumps(meta))
    out = tmp_path / "eval"
    assert main(["evaluate", "--model", str(path), "--with", "random", "--runs", "1", "--quiet",
                 "--out", str(out)]) == 0
    rows = json.loads((out / "results.json").read_text())["methods"]
    assert set(rows) == {"random", f"model:{path}"}
    assert rows["random"] != rows[f"model:{path}"]

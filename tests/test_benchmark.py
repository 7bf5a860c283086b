"""The score table: variant names, cells resumed and refused, confidence intervals and the
normalised score."""

import json
import math

import numpy as np
import pytest

import tdoa_env
from agents import cli
from agents.benchmark import (
    LEARNED,
    VARIANT_NAMES,
    BenchmarkConfig,
    run_benchmark,
    score_table,
    t_quantile,
    variant_name,
)
from baselines.checks import UsageError

ROLLOUT = 10
"""PPO's rollout length in these tests (the learned rows' default is TrainConfig's 100)."""


@pytest.fixture(autouse=True)
def short_rollouts(monkeypatch):
    """The learned rows train PPO rollouts of ROLLOUT steps, one pass each: these tests check the
    benchmark's cells (trained, evaluated, reused, refused, recovered), not what PPO learns, and
    a whole default rollout (6,400 agent steps on ``small``, 10 passes) took most of their time."""
    for name, spec in list(LEARNED.items()):
        monkeypatch.setitem(LEARNED, name, {**spec, "n_steps": ROLLOUT, "epochs": 1, "batch_size": 64})


def test_every_variant_has_a_short_name():
    assert variant_name("tdoa_env/TdoaSwarm-v1") == "paper"
    assert variant_name("tdoa_env/TdoaSwarmRangeNoise-v1") == "range-noise"
    assert variant_name("tdoa_env/TdoaSwarmNoFlyWall-v1") == "no-fly-wall"
    assert sorted(VARIANT_NAMES.values()) == sorted(tdoa_env.tasks.task_ids(1, several=False))
    assert BenchmarkConfig(variants=("tdoa_env/TdoaSwarmSmall-v1",), learned=()).variants == ("small",)
    with pytest.raises(UsageError, match="scores the v1 ids"):
        BenchmarkConfig(variants=("tdoa_env/TdoaSwarmSmall-v0",))
    with pytest.raises(UsageError, match="unknown variant"):
        BenchmarkConfig(variants=("tiny",))
    with pytest.raises(ValueError, match="unknown method"):
        BenchmarkConfig(methods=("best-ever",))
    with pytest.raises(UsageError, match="learned"):
        BenchmarkConfig(learned=("a3c",))


REFS = {"tdoa_env/TdoaSwarmSmall-v1": {"random": -140.0, "reference": -100.0, "runs": 50, "seed": 10_000,
                                        "headroom": 1.5, "reference_method": "substitute-safe"}}


def _method(name, ret, cost=0.0):
    return {"variant": "small", "row": name, "kind": "method", "wall_s": 2.0, "run_return": ret,
            "run_mean_error_m": [1e3] * len(ret), "run_cost": [cost] * len(ret), "mean_return": float(np.mean(ret)),
            "mean_error_m": 1e3, "mean_cost": cost}


def test_t_quantiles_intervals_and_the_score_against_fixed_constants():
    assert t_quantile(2) == 4.303 and t_quantile(49) == pytest.approx(2.0096, abs=2e-4)
    assert t_quantile(1000) == pytest.approx(1.9623, abs=1e-4) and t_quantile(31) == pytest.approx(2.0395, abs=2e-4)
    cells = [{"variant": "small", "row": "ppo-shared-local", "kind": "learned", "wall_s": 1.0, "mean_return": r,
              "run_return": [r - 1.0, r + 1.0], "mean_error_m": e, "mean_cost": c, "training_seed": i}
             for i, (r, e, c) in enumerate(((-100.0, 500.0, 0.0), (-110.0, 700.0, 0.0), (-120.0, 600.0, 0.0)))]
    cells += [_method("random", [-130.0, -150.0]), _method("screening", [-90.0, -110.0], cost=3.0)]
    assert score_table(cells, REFS)[-1]["groups"] == [0, 0, 1, 1, 2, 2]  # a learned row's episodes by seed
    rows = {r["row"]: r for r in score_table(cells, REFS)}
    ppo = rows["ppo-shared-local"]
    assert ppo["n"] == 3 and ppo["mean_return"] == pytest.approx(-110.0)
    assert ppo["return_ci95"] == pytest.approx(4.303 * 10.0 / math.sqrt(3))  # sd 10 over 3 seeds
    assert ppo["mean_error_km"] == pytest.approx(0.6)
    assert ppo["normalised_score"] == pytest.approx((-110.0 + 140.0) / 40.0) and ppo["feasible"]
    assert ppo["score_ci95"] == pytest.approx(4.303 * 0.25 / math.sqrt(3))
    # the constants, not this run's random cell, anchor the score
    assert rows["random"]["normalised_score"] == pytest.approx(0.0)
    # an infeasible row's scores are capped at 0, however good its return
    assert not rows["screening"]["feasible"] and rows["screening"]["normalised_score"] == 0.0
    assert rows["random"]["return_ci95"] == pytest.approx(12.706 * math.sqrt(200.0) / math.sqrt(2))
    # without constants for the task there is no normalised score
    assert all(r["normalised_score"] is None for r in score_table(cells, {}))


def test_the_aggregate_takes_the_tasks_with_headroom_and_compares_with_the_reference():
    from agents.benchmark import aggregate_table

    cells = [_method("substitute-safe", [-100.0, -101.0, -99.0]), _method("random", [-140.0, -141.0, -139.0])]
    rows = score_table(cells, REFS)
    variants = [{"variant": "small", "in_aggregate": True}]
    agg = aggregate_table(rows, variants, reps=200)
    by = {e["row"]: e for e in agg["rows"]}
    assert agg["tasks"] == ["small"] and by["substitute-safe"]["iqm"][0] == pytest.approx(1.0)
    assert by["random"]["p_improvement_over_reference"] == 0.0 and by["substitute-safe"]["n"] == 3
    assert aggregate_table(rows, [{"variant": "small", "in_aggregate": False}])["rows"] == []
    from agents.benchmark import common_tasks

    refs = {**REFS, "tdoa_env/TdoaSwarm-v1": REFS["tdoa_env/TdoaSwarmSmall-v1"]}
    both = cells + [{**c, "variant": "paper"} for c in cells if c["row"] == "random"]  # random alone on paper
    rows = score_table(both, refs)
    two = [{"variant": "small", "in_aggregate": True}, {"variant": "paper", "in_aggregate": True}]
    assert common_tasks(rows, two) == ["small"]  # the reference has no paper cell: only small has every row
    assert {e["row"] for e in aggregate_table(rows, two)["rows"]} == {"random"}
    assert {e["row"] for e in aggregate_table(rows, two, tasks=["small"])["rows"]} == {"random", "substitute-safe"}


def test_benchmark_fills_cells_resumes_and_refuses_other_settings(tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["benchmark", "--variants", "small,partial", "--methods", "random,fixed", "--learned", "none",
            "--runs", "2", "--workers", "1", "--out", str(out)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr()
    assert "| small | random | 2 episodes |" in printed.out and "made cells/partial/fixed.json" in printed.err
    table = json.loads((out / "scores.json").read_text())
    assert table["settings"] == {"version": 1, "runs": 2, "seed": 10000, "timesteps": None}  # no learned row
    assert {(r["variant"], r["row"]) for r in table["rows"]} == {(v, m) for v in ("small", "partial")
                                                                 for m in ("random", "fixed")}
    cell = out / "cells" / "small" / "fixed.json"
    before = cell.read_bytes()
    lost = out / "cells" / "partial" / "random.json"
    first = json.loads(lost.read_text())
    lost.unlink()
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "have cells/small/fixed.json" in err and "made cells/partial/random.json" in err
    assert cell.read_bytes() == before  # a finished cell is never redone
    # the same episodes give the same cell
    again = json.loads(lost.read_text())
    assert again["run_return"] == first["run_return"] and again["run_mean_error_m"] == first["run_mean_error_m"]
    assert cli.main(argv[:-2] + ["--runs", "3", "--out", str(out)]) == 2
    assert "other settings (runs 2 -> 3)" in capsys.readouterr().err


def test_benchmark_cells_are_the_harness_results(tmp_path):
    from baselines import harness

    res = run_benchmark(BenchmarkConfig(variants=("small",), methods=("random",), learned=(), runs=2,
                                        out=str(tmp_path / "b")), log=lambda line: None)
    direct = harness.compare(["random"], tdoa_env.ScenarioConfig.from_spec("swarm8"), 2, seed=10_000, progress=False)
    row = res["rows"][0]
    assert row["mean_return"] == pytest.approx(direct["methods"]["random"]["mean_return"])
    assert row["mean_error_km"] == pytest.approx(np.mean(direct["methods"]["random"]["run_mean_error_m"]) / 1e3)


def test_benchmark_trains_evaluates_and_reuses_a_learned_row(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "bench"
    argv = ["benchmark", "--variants", "small", "--methods", "random", "--learned", "ppo", "--seeds", "2",
            "--timesteps", "500", "--runs", "2", "--workers", "1", "--out", str(out)]
    assert cli.main(argv) == 0
    rows = {r["row"]: r for r in json.loads((out / "scores.json").read_text())["rows"]}
    assert rows["ppo-shared-local"]["n"] == 2 and rows["ppo-shared-local"]["return_ci95"] is not None
    meta = json.loads((out / "runs" / "small" / "ppo-parallel-local-seed1" / "model.tdoa.json").read_text())
    assert meta["observation"] == "local" and meta["selection"] == "best"
    # a lost cell whose model is there is evaluated again, not retrained
    (out / "cells" / "small" / "ppo-shared-local-seed1.json").unlink()
    capsys.readouterr()
    assert cli.main(argv) == 0
    printed = capsys.readouterr()
    assert "training to" not in printed.out + printed.err
    assert "made cells/small/ppo-shared-local-seed1.json" in printed.err


def test_a_central_critic_policy_acts_on_its_own_observation_only(tmp_path):
    pytest.importorskip("stable_baselines3")
    import torch

    from agents.policy import ModelPolicy
    from agents.train import TrainConfig, train
    from tdoa_env.envs import interface as api

    tiny = tdoa_env.ScenarioConfig(duration=300.0)
    scen = tmp_path / "tiny.toml"
    tiny.to_toml(scen)
    cfg = TrainConfig(algo="ppo", env="parallel", observation="local", selection="action", central_critic=True,
                      timesteps=2000, n_copies=1, n_steps=20, batch_size=100, scenario=str(scen), out=str(tmp_path),
                      progress_bar=False, checkpoint_every=10_000)
    assert cfg.run_name == "ppo-cc-parallel-local-action-seed0"
    policy = ModelPolicy(train(cfg))
    assert policy.central_critic and type(policy.model.policy).__name__ == "CentralCriticPolicy"
    p, d = api.local_dim(tiny), api.observation_dim(tiny)
    assert policy.model.observation_space.shape == (p + d,)
    net = policy.model.policy
    obs = torch.as_tensor(np.random.default_rng(0).uniform(-2, 2, (16, p + d)), dtype=torch.float32)
    blind = obs.clone()
    blind[:, p:] = torch.as_tensor(np.random.default_rng(1).uniform(-2, 2, (16, d)), dtype=torch.float32)
    with torch.no_grad():
        a, _ = net.predict(obs.numpy(), deterministic=True)
        b, _ = net.predict(blind.numpy(), deterministic=True)
        v1, v2 = net.predict_values(obs), net.predict_values(blind)
    np.testing.assert_array_equal(a, b)  # the actor never reads the state: decentralised execution
    assert not torch.allclose(v1, v2)  # the critic does
    from baselines import harness

    ep = harness.run_episode(policy, tiny, seed=2)
    assert np.isfinite(ep["reward"]).all()
    with pytest.raises(ValueError, match="central-critic"):
        TrainConfig(algo="sac", env="parallel", central_critic=True)
    with pytest.raises(ValueError, match="fixes the swarm size"):
        policy.check(tdoa_env.ScenarioConfig(n_uavs=8))


def _one_training(tmp_path):
    """A benchmark folder of one small-swarm PPO cell (500 timesteps): (out, argv, run, cell)."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "bench"
    argv = ["benchmark", "--variants", "small", "--methods", "random", "--learned", "ppo", "--seeds", "1",
            "--timesteps", "500", "--runs", "1", "--workers", "1", "--out", str(out)]
    assert cli.main(argv) == 0
    return out, argv, out / "runs" / "small" / "ppo-parallel-local-seed0", out / "cells" / "small" / \
        "ppo-shared-local-seed0.json"


def test_benchmark_never_relabels_a_model_and_recovers_a_killed_training(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    import shutil

    out, argv, run, cell = _one_training(tmp_path)
    # what was trained: 500 rounded up to a rollout (ROLLOUT steps x 8 UAVs x 8 copies)
    assert json.loads(cell.read_text())["timesteps"] == ROLLOUT * 8 * 8
    # a folder whose cells went but whose runs stayed is not a fresh benchmark of other settings
    other = tmp_path / "other"
    shutil.copytree(out, other)
    shutil.rmtree(other / "cells")
    (other / "benchmark.json").unlink()
    capsys.readouterr()
    longer = ["benchmark", "--variants", "small", "--methods", "random", "--learned", "ppo", "--seeds", "1",
              "--timesteps", "100000", "--runs", "1", "--workers", "1", "--out", str(other)]
    assert cli.main(longer) == 2
    assert "no benchmark.json" in capsys.readouterr().err
    # killed before its first checkpoint (no latest.txt, no model): trained again from scratch
    cell.unlink()
    for p in (run / "model.zip", run / "model.tdoa.json", run / "checkpoints" / "latest.txt"):
        p.unlink()
    assert cli.main(argv) == 0
    assert cell.is_file() and (run / "model.zip").is_file()
    # a run folder trained with other settings is refused by name, never evaluated under this row
    cell.unlink()
    config = json.loads((run / "config.json").read_text())
    config["gamma"] = 0.5
    (run / "config.json").write_text(json.dumps(config))
    capsys.readouterr()
    assert cli.main(argv) == 2
    assert "gamma" in capsys.readouterr().err and not cell.exists()


def test_benchmark_remakes_damaged_cells_and_keeps_settings_honest(tmp_path, capsys):
    out = tmp_path / "bench"
    base = ["benchmark", "--variants", "small", "--methods", "random", "--runs", "1", "--workers", "1",
            "--out", str(out)]
    assert cli.main([*base, "--learned", "none"]) == 0
    assert json.loads((out / "benchmark.json").read_text())["timesteps"] is None  # no learned row yet
    cell = out / "cells" / "small" / "random.json"
    good = json.loads(cell.read_text())
    for damage in (cell.read_text()[:50], "[]", "{}"):
        cell.write_text(damage)
        capsys.readouterr()
        assert cli.main([*base, "--learned", "none"]) == 0
        assert "damaged cells/small/random.json (moved to random.json.damaged): made again" in capsys.readouterr().err
        assert json.loads(cell.read_text())["run_return"] == good["run_return"]
    # a damaged cell outside this run's rows is named, never read as a result
    other = out / "cells" / "paper" / "random.json"
    other.parent.mkdir()
    other.write_text("{")
    assert cli.main([*base, "--learned", "none"]) == 2
    assert f"damaged cell {other}" in capsys.readouterr().err
    other.unlink()
    (out / "benchmark.json").write_text("[1]")
    assert cli.main([*base, "--learned", "none"]) == 2
    assert "unreadable" in capsys.readouterr().err


def test_benchmark_takes_a_complete_model_without_its_checkpoints(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    import shutil

    out, argv, run, cell = _one_training(tmp_path)
    first = json.loads(cell.read_text())
    shutil.rmtree(run / "checkpoints")  # users prune checkpoints
    cell.unlink()
    capsys.readouterr()
    assert cli.main(argv) == 0
    printed = capsys.readouterr()
    assert "training to" not in printed.out + printed.err and "moved the previous run" not in printed.out + printed.err
    assert json.loads(cell.read_text())["run_return"] == first["run_return"]
    # a model short of the budget, with nothing to continue it from, is refused by name
    cell.unlink()
    (out / "benchmark.json").unlink()  # a fresh benchmark.json of a larger budget
    shutil.rmtree(out / "cells")
    longer = [a if a != "500" else "12800" for a in argv]
    assert cli.main(longer) == 2 and "no benchmark.json" in capsys.readouterr().err
    (out / "benchmark.json").write_text(json.dumps({"version": 1, "runs": 1, "seed": 10000, "timesteps": 12800}))
    assert cli.main(longer) == 2
    assert "no checkpoint to continue it" in capsys.readouterr().err


def test_a_methods_only_benchmark_does_not_fix_the_training_budget(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "bench"
    base = ["benchmark", "--variants", "small", "--methods", "random", "--runs", "1", "--workers", "1",
            "--out", str(out)]
    assert cli.main([*base, "--learned", "none"]) == 0
    assert cli.main([*base, "--learned", "ppo", "--seeds", "1", "--timesteps", "500"]) == 0
    assert json.loads((out / "benchmark.json").read_text())["timesteps"] == 500
    assert cli.main([*base, "--learned", "none", "--timesteps", "900"]) == 0  # no learned row: the budget stays
    assert json.loads((out / "benchmark.json").read_text())["timesteps"] == 500
    assert cli.main([*base, "--learned", "ppo", "--seeds", "1", "--timesteps", "900"]) == 2


ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_a_policy_of_your_own_gets_a_row_and_a_rerun_reproduces_every_cell(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)  # the example is importable from the working directory, as the README runs it
    tables = []
    for name in ("a", "b"):
        out = tmp_path / name
        argv = ["benchmark", "--variants", "small,relay", "--methods", "random", "--learned", "none",
                "--policy", "rule-local=examples.rule_policy:make_policy", "--runs", "2", "--workers", "1",
                "--out", str(out)]
        assert cli.main(argv) == 0
        tables.append(json.loads((out / "scores.json").read_text()))
    printed = capsys.readouterr().out
    assert "| small | rule-local | 2 episodes |" in printed and "Aggregate over" in printed
    cells = [{(c["variant"], c["row"]): {k: v for k, v in c.items() if k != "wall_s"}
              for c in __import__("agents.benchmark", fromlist=["read_cells"]).read_cells(tmp_path / n)}
             for n in ("a", "b")]
    assert cells[0] == cells[1] and ("relay", "rule-local") in cells[0]
    for ra, rb in zip(tables[0]["rows"], tables[1]["rows"], strict=True):
        assert ra["normalised_score"] == rb["normalised_score"] and ra["scores"] == rb["scores"]
    assert tables[0]["aggregate"] == tables[1]["aggregate"]
    rule = {(r["variant"], r["row"]): r for r in tables[0]["rows"]}[("relay", "rule-local")]
    assert rule["kind"] == "policy" and rule["feasible"] == (rule["mean_cost"] <= 1.0)
    assert cli.main(["benchmark", "--policy", "random=examples.rule_policy:make_policy", "--learned", "none",
                     "--out", str(tmp_path / "c")]) == 2
    assert "is a method or learned row already" in capsys.readouterr().err
    assert cli.main(["benchmark", "--policy", "x=examples.no_such:make", "--learned", "none",
                     "--out", str(tmp_path / "c")]) == 2
    assert "cannot load py:examples.no_such:make" in capsys.readouterr().err


def test_the_worked_example_scores_itself_through_the_python_api(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    monkeypatch.syspath_prepend(str(ROOT))
    from examples import rule_policy

    assert rule_policy.main(["--task", "small", "--runs", "1"]) == 0
    assert "small: return" in capsys.readouterr().out


def test_cells_are_typed_keyed_without_collisions_and_temp_files_are_never_read(tmp_path, capsys):
    import os

    from agents.benchmark_cells import cell_path as _cell_path

    out = tmp_path / "bench"
    assert _cell_path(out, "small", "model:mdl/a/b.zip") != _cell_path(out, "small", "model:mdl/a_b.zip")
    base = ["benchmark", "--variants", "small", "--methods", "random", "--learned", "none", "--runs", "1",
            "--workers", "1", "--out", str(out)]
    assert cli.main(base) == 0
    cell = out / "cells" / "small" / "random.json"
    good = json.loads(cell.read_text())
    for key, bad in (("run_return", "abc"), ("run_return", None), ("wall_s", "3"), ("mean_cost", -1.0),
                     ("run_cost", [True])):
        cell.write_text(json.dumps({**good, key: bad}))
        capsys.readouterr()
        assert cli.main(base) == 0, (key, bad)
        assert "damaged cells/small/random.json (moved to random.json.damaged): made again" in capsys.readouterr().err
    # a temporary file a killed write left is never read as a cell, and is swept once old
    stale = out / "cells" / "small" / ".random.json.tmp-99999-k3j2.json"
    stale.write_text("{")
    assert cli.main(base) == 0
    os.utime(stale, (0, 0))
    assert cli.main(base) == 0 and not stale.exists()
    # a cell that names another variant or row than its file is refused by name, never relabelled
    cell.write_text(json.dumps({**json.loads(cell.read_text()), "variant": "paper"}))
    capsys.readouterr()
    assert cli.main(base) == 2
    assert "random.json holds another row (variant 'paper'" in capsys.readouterr().err
    # and the table builder refuses it too, whatever wrote it
    with pytest.raises(UsageError, match="says it is variant 'paper'"):
        __import__("agents.benchmark", fromlist=["read_cells"]).read_cells(out)


def test_a_model_that_cannot_fly_a_variant_is_refused_before_any_cell(tmp_path, capsys):
    out = tmp_path / "bench"
    argv = ["benchmark", "--variants", "small,paper", "--methods", "random,model:" + str(tmp_path / "none.zip"),
            "--learned", "none", "--runs", "1", "--out", str(out)]
    assert cli.main(argv) == 2
    assert "model file not found" in capsys.readouterr().err and not (out / "cells").exists()


def test_one_rerun_remakes_every_damaged_cell_and_refuses_before_any_work(tmp_path, capsys):
    out = tmp_path / "bench"
    base = ["benchmark", "--variants", "small", "--methods", "random,fixed", "--learned", "none", "--runs", "1",
            "--workers", "1", "--out", str(out)]
    assert cli.main(base) == 0
    (out / "cells" / "small" / "random.json").unlink()
    (out / "cells" / "small" / "fixed.json").write_text("{truncated")
    capsys.readouterr()
    assert cli.main(base) == 0  # the damaged cell later in the list does not stop the first one's table
    err = capsys.readouterr().err
    assert "made cells/small/random.json" in err and "made cells/small/fixed.json" in err
    fixed = out / "cells" / "small" / "fixed.json"
    fixed.write_text(json.dumps({**json.loads(fixed.read_text()), "wall_s": 10**400}))  # no float holds it
    assert cli.main(base) == 0 and "damaged cells/small/fixed.json" in capsys.readouterr().err


def test_policy_rows_are_checked_by_the_config_and_their_import_errors_named(tmp_path):
    with pytest.raises(UsageError, match="NAME is letters"):
        BenchmarkConfig(policies=((".hidden", "py:examples.rule_policy:make_policy"),), learned=())
    with pytest.raises(UsageError, match="already"):
        BenchmarkConfig(policies=(("ppo-shared-local", "py:examples.rule_policy:make_policy"),), learned=())
    from baselines import harness

    (tmp_path / "boom.py").write_text("raise RuntimeError('boom at import')\n")
    import sys

    sys.path.insert(0, str(tmp_path))
    try:
        with pytest.raises(ValueError, match="cannot load py:boom:f: RuntimeError: boom at import"):
            harness.make_policy("py:boom:f")
    finally:
        sys.path.remove(str(tmp_path))


def test_a_model_that_fits_one_variant_only_is_refused_by_variant_and_method_before_any_cell(tmp_path, capsys):
    """A model trained on ``small`` (a global observation, sized by the swarm) asked to fly
    ``small`` and ``paper``: refused before the first cell, naming the variant and the method."""
    pytest.importorskip("stable_baselines3")
    from agents.train import TrainConfig, train

    model = train(TrainConfig(algo="ppo", env="central", timesteps=100, out=str(tmp_path / "runs"), scenario="swarm8",
                              n_copies=2, n_steps=50, batch_size=50, checkpoint_every=10**9, progress_bar=False,
                              net_arch=(16,)))
    out = tmp_path / "bench"
    method = f"model:{model}"
    argv = ["benchmark", "--variants", "small,paper", "--methods", f"random,{method}", "--learned", "none",
            "--runs", "1", "--workers", "1", "--out", str(out)]
    capsys.readouterr()
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "variant paper" in err and method in err and "observation space" in err
    assert not (out / "cells").exists()


def _table_rows(out):
    rows = json.loads((out / "scores.json").read_text())["rows"]
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def _mutate(rng, out):
    """One random damage to the cell folder ``out/cells``: what a kill, a disk, an editor or a
    careless copy can do. Returns a description."""
    import os
    import shutil

    folder = out / "cells" / "small"
    cells = sorted(p for p in folder.glob("*.json") if not p.name.startswith("."))
    kind = rng.choice(["delete", "truncate", "type", "stray", "rename", "move"])
    if not cells:
        kind = "stray"
    cell = cells[int(rng.integers(len(cells)))] if cells else None
    if kind == "delete":
        cell.unlink()
    elif kind == "truncate":
        data = cell.read_bytes()
        cell.write_bytes(data[: int(rng.integers(len(data)))])
    elif kind == "type":
        try:
            obj = json.loads(cell.read_text())
        except ValueError:
            return kind + " (skipped: not JSON)"
        if not isinstance(obj, dict) or not obj:
            return kind + " (skipped)"
        key = sorted(obj)[int(rng.integers(len(obj)))]
        bad = [None, "abc", "3", True, [], {}, [1, "x"], {"a": 1}, -1.0, [True], 10**400][int(rng.integers(11))]
        obj[key] = bad
        cell.write_text(json.dumps(obj))
        return f"{kind} {cell.name}:{key}={bad!r}"[:120]
    elif kind == "stray":
        name = ["notes.txt", ".hidden.json", ".random.json.tmp-99999-k3j2.json", "garbage.json", "empty.json",
                "README"][int(rng.integers(6))]
        (folder / name).write_text(["{", "", "hello", "[1, 2]"][int(rng.integers(4))])
        if name.endswith(".tmp-99999-k3j2.json"):
            os.utime(folder / name, (0, 0))
        return f"{kind} {name}"
    elif kind == "rename":
        others = [p for p in cells if p != cell]
        target = others[0] if others and rng.random() < 0.5 else folder / f"copy-{cell.name}"
        os.replace(cell, target)
        return f"{kind} {cell.name} -> {target.name}"
    else:
        (out / "cells" / "paper").mkdir(exist_ok=True)
        shutil.move(str(cell), out / "cells" / "paper" / cell.name)
    return f"{kind} {cell.name}"


@pytest.mark.slow
def test_fuzz_of_the_cell_folder_ends_in_the_right_table_or_one_line_naming_the_file(tmp_path, capsys):
    """Random deletions, truncations, type changes, stray files and renamed or moved cells: every
    rerun ends with the clean run's table (every row, every figure but wall time) or exit 2 with
    one line naming a file of the folder; never a traceback, never a wrong or missing row."""
    import shutil

    clean = tmp_path / "clean"
    base = ["benchmark", "--variants", "small", "--methods", "random,fixed,greedy-gradient", "--learned", "none",
            "--runs", "2", "--workers", "1"]
    assert cli.main(base + ["--out", str(clean)]) == 0
    want = _table_rows(clean)
    assert {r["row"] for r in want} == {"random", "fixed", "greedy-gradient"}
    rng = np.random.default_rng(2026)
    outcomes = {0: 0, 2: 0}
    for trial in range(30):
        out = tmp_path / f"t{trial}"
        shutil.copytree(clean, out)
        done = [_mutate(rng, out) for _ in range(int(rng.integers(1, 4)))]
        capsys.readouterr()
        rc = cli.main(base + ["--out", str(out)])  # a traceback fails the test here
        err = capsys.readouterr().err
        assert rc in (0, 2), (done, rc, err)
        outcomes[rc] += 1
        if rc == 0:
            assert _table_rows(out) == want, done
        else:
            lines = [ln for ln in err.splitlines() if "error" in ln]
            assert len(lines) == 1 and lines[0].startswith("tdoa-swarm: error:"), (done, err)
            assert str(out / "cells") in lines[0], (done, lines)
    assert outcomes[0] and outcomes[2]  # both endings were exercised

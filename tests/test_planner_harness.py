import json

import numpy as np
import pytest

from agents.cli import main
from baselines import harness
from baselines.planner import PRESETS, PlannerConfig, ScreeningPlanner, reachable_lower_bound
from tdoa_env import ScenarioConfig, TdoaSwarmEnv, waypoint_position

SHORT = ScenarioConfig(duration=900.0)  # 15 steps: a global search at 0 and 10, screening between


@pytest.mark.parametrize("method", [m for m in harness.METHODS if m not in ("lower-bound", "screening-paper")])
def test_every_policy_runs_a_short_episode(method):
    ep = harness.run_episode(method, ScenarioConfig(duration=300.0), seed=0, record=True)
    assert ep["error"].shape == (5,) and np.isfinite(ep["gdop"]).all()
    assert (ep["decision_s"] >= 0).all()
    assert ep["uav_pos"].shape == (6, 20, 3) and ep["selected"].shape == (5, 4)


def test_lower_bound_is_below_what_policies_reach():
    cfg = ScenarioConfig(duration=600.0)
    bound = harness.lower_bound_episode(cfg, seed=1)["gdop"]
    for method in ("screening", "greedy-gradient", "random"):
        ep = harness.run_episode(method, cfg, seed=1)
        assert (bound <= ep["gdop"] * 1.02).all(), method
    env = TdoaSwarmEnv(cfg)
    env.reset(seed=1)
    start = env.swarm_view().uav_pos[0]
    e = waypoint_position(cfg.emitter_waypoints, cfg.emitter_speed, 600.0)
    assert reachable_lower_bound(cfg, start, e, 10, np.random.default_rng(0)) < bound[0]


def test_harness_gives_identical_numbers_for_identical_seeds():
    # the planner (its own generator) on one run, the cheap rows on two (the runs' seeds)
    for methods, runs in ((["screening"], 1), (["random", "fixed"], 2)):
        a = harness.compare(methods, SHORT, runs=runs, seed=3, progress=False)
        b = harness.compare(methods, SHORT, runs=runs, seed=3, progress=False)
        for m in methods:
            for key in ("mean_error_m", "mean_gdop_m", "per_step_error_m", "run_mean_error_m"):
                assert a["methods"][m][key] == b["methods"][m][key], (m, key)
    c = harness.compare(["random"], SHORT, runs=2, seed=4, progress=False)
    assert c["methods"]["random"]["mean_error_m"] != a["methods"]["random"]["mean_error_m"]


def test_parallel_workers_match_serial():
    a = harness.compare(["greedy-gradient", "reselect"], SHORT, runs=2, seed=0, workers=1, progress=False)
    b = harness.compare(["greedy-gradient", "reselect"], SHORT, runs=2, seed=0, workers=2, progress=False)
    for m in a["methods"]:
        strip = {k: v for k, v in a["methods"][m].items() if "decision" not in k}
        assert strip == {k: v for k, v in b["methods"][m].items() if "decision" not in k}


def test_planner_beats_random_and_fixed_selection():
    cfg = ScenarioConfig(duration=900.0)  # 90 steps: ratios 0.63 and 0.36 (1800 s: 0.65 and 0.22)
    res = harness.compare(["screening", "random", "fixed"], cfg, runs=2, seed=0, workers=2, progress=False)
    m = res["methods"]
    assert m["screening"]["mean_gdop_m"] < 0.8 * m["random"]["mean_gdop_m"]
    assert m["screening"]["mean_error_m"] < 0.5 * m["fixed"]["mean_error_m"]


def test_planner_sees_no_truth_and_keeps_the_fixed_set():
    pol = ScreeningPlanner(config=PlannerConfig(reselect=False))
    assert pol.selection == "fixed" and pol.name == "fixed-optimised"
    env = TdoaSwarmEnv(SHORT, selection="fixed")
    env.reset(seed=0)
    pol.reset(SHORT, env.subset_table, np.random.default_rng(0))
    view = env.swarm_view()
    assert not hasattr(view, "emitter_pos")
    first = view.fixed_set[0].copy()
    for _ in range(12):
        act = pol.act(env.swarm_view())[0]
        moving = np.flatnonzero(np.abs(act).sum(1) > 0)
        assert set(moving) <= set(first)
        env.step(act)
    with pytest.raises(ValueError, match="preset"):
        ScreeningPlanner("fastest")
    with pytest.raises(ValueError, match="optimizer"):
        PlannerConfig(optimizer="ga")
    assert PRESETS["paper"].max_iter == 10_000 and PRESETS["paper"].particles == 6000


def test_cli_compare_writes_every_output(tmp_path):
    code = main(["compare", "--runs", "1", "--methods", "fixed,reselect,lower-bound", "--out", str(tmp_path),
                 "--workers", "1", "--quiet", "--scenario", _short_toml(tmp_path)])
    assert code == 0
    data = json.loads((tmp_path / "results.json").read_text())
    for key in ("mean_error_m", "mean_track_error_m", "mean_gdop_m", "median_decision_s", "per_step_error_m"):
        assert key in data["methods"]["fixed"]
    assert len(data["methods"]["fixed"]["per_step_error_m"]) == 5
    for name in ("results.csv", "results.md", "fig11_error_per_step.png", "fig6_trajectories.png",
                 "fig14_decision_time.png", "fig2_gdop_maps.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert not list(tmp_path.glob(".*tmp"))


def _short_toml(tmp_path):
    path = tmp_path / "short.toml"
    ScenarioConfig(duration=300.0).to_toml(path)
    return str(path)


@pytest.mark.parametrize(
    "args, message",
    [
        (["compare", "--methods", "fixed,teleport"], "unknown method"),
        (["compare", "--scenario", "nowhere.toml"], "scenario file not found"),
        (["compare", "--runs", "0"], "runs"),
        (["compare", "--methods", "model:/nonexistent.zip"], "model file not found"),
    ],
)
def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    assert main(args + ["--out", str(out), "--quiet"]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_cli_malformed_toml(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("n_uavs = = 3\n")
    out = tmp_path / "out"
    assert main(["compare", "--scenario", str(bad), "--out", str(out), "--quiet"]) == 2
    assert "malformed TOML" in capsys.readouterr().err
    assert not out.exists()


def test_summary_counts_degenerate_steps_and_stays_standard_json(tmp_path, placeholder_figures):
    cfg = ScenarioConfig(duration=180.0, tracker={"gate": float("inf")})
    ep = {"error": np.array([1.0, np.nan, 3.0]), "track_error": np.array([1.0, 2.0, 3.0]),
          "gdop": np.array([2.0, np.inf, 4.0]), "decision_s": np.array([0.1, 0.2, 0.3])}
    res = harness.summarise({"x": {0: ep}}, cfg, seed=0, runs=1)
    e = res["methods"]["x"]
    assert e["mean_gdop_m"] == 3.0 and e["median_gdop_m"] == 3.0 and e["degenerate_steps"] == 1
    assert e["mean_error_m"] == 2.0 and e["missing_fixes"] == 1
    assert e["per_step_gdop_m"] == [2.0, None, 4.0]
    assert e["violations_per_run"] == {"comm": None, "separation": None, "no_fly": None}  # not recorded
    ep2 = dict(ep, h_error=np.array([3.0, np.nan, 4.0]), v_error=np.array([4.0, np.nan, 3.0]))
    two = {"x": {0: ep2, 1: dict(ep2, h_error=np.array([1.0, 2.0, np.nan]))}}
    e2 = harness.summarise(two, cfg, 0, 2)["methods"]["x"]
    assert e2["cep50_m"] == 2.5 and e2["median_h_error_m"] == 2.5 and e2["mean_h_error_m"] == 2.5
    assert e2["cep90_m"] == pytest.approx(np.quantile([3.0, 4.0, 1.0, 2.0], 0.9))
    assert e2["per_step_h_error_m"] == [2.0, 2.0, 4.0]
    real = harness.run_episode("greedy-gradient", ScenarioConfig(duration=300.0), 0)
    np.testing.assert_allclose(np.hypot(real["h_error"], real["v_error"]), real["error"], rtol=1e-12)
    harness.write_outputs(res, tmp_path)
    text = (tmp_path / "results.json").read_text()
    assert "Infinity" not in text and "NaN" not in text
    assert json.loads(text)["scenario"]["tracker"]["gate"] == "inf"


# ---------------------------------------------------------------------------- methods as objects
def _hold_best():
    from baselines import HoldPolicy

    return HoldPolicy("best")


def test_a_method_object_flies_as_its_named_twin_in_worker_processes():
    """A Method (label and picklable factory) is pickled to the workers and flown like a name."""
    import functools

    from baselines import HoldPolicy, Method

    mine = Method("hold-best", functools.partial(HoldPolicy, "best"))
    res = harness.compare([mine, "reselect", Method("hold-too", _hold_best)], SHORT, 2, seed=3, workers=2,
                          progress=False)
    a, b, c = (res["methods"][k] for k in ("hold-best", "reselect", "hold-too"))
    assert a["mean_error_m"] == b["mean_error_m"] == c["mean_error_m"] and len(a["run_return"]) == 2
    assert "hold-best" in res["_trajectories"]


def test_method_objects_are_checked_before_any_episode():
    from baselines import Method

    with pytest.raises(ValueError, match="distinct names"):
        harness.check_compare_args([Method("reselect", _hold_best), "reselect"], 1, 0, 1)
    with pytest.raises(ValueError, match="lam: its factory cannot be sent to worker processes"):
        harness.check_compare_args([Method("lam", lambda: _hold_best())], 1, 0, 2)
    harness.check_compare_args([Method("lam", lambda: _hold_best())], 1, 0, 1)  # one process: no pickling
    with pytest.raises(ValueError, match="bad: its factory returned 3, not a Policy"):
        harness.check_methods([Method("bad", lambda: 3)], SHORT)
    with pytest.raises(ValueError, match="non-empty label"):
        Method(" x", _hold_best)
    with pytest.raises(ValueError, match=r"agents\.model_method"):  # a trained model is the layer above's
        harness.check_methods(["model:/no/such.zip"])


@pytest.mark.parametrize("method", ["greedy-gradient", "substitute-safe", "altitude-spread"])
def test_a_batch_of_episodes_gives_each_what_it_gives_alone(method):
    """fly() over mixed seeds: every episode as run_episode flies it alone, for policies whose
    actions for one episode do not depend on the others (a randomised policy draws for the
    whole batch from one generator, so its batch differs from its lone episodes)."""
    from baselines.rollout import fly, run_episode

    seeds = [4, 9, 4]
    eps = fly(method, SHORT, seeds, record=True)
    alone = [run_episode(method, SHORT, s, record=True) for s in seeds]
    for i in range(len(seeds)):
        for key in alone[i]:
            if key != "decision_s":
                assert np.array_equal(eps[i][key], alone[i][key], equal_nan=True), (method, i, key)
    assert all(np.array_equal(eps[0][k], eps[2][k], equal_nan=True) for k in eps[0] if k != "decision_s")

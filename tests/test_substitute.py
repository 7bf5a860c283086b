"""The whole-swarm reference (issue: move the UAVs outside the localisation set too): the
substitute rule, screening+ and the harness's constraint-violation counts."""

import json

import numpy as np
import pytest

from baselines import harness
from baselines.planner import SubstitutePlanner, substitute_actions
from tdoa_env import ScenarioConfig, TdoaSwarmEnv
from tdoa_env.core import wrap_angle

PAPER = ScenarioConfig()
SEEDS = [10000, 10001, 10002, 10003]


def test_substitute_beats_greedy_gradient_without_more_comm_violations():
    sub = [harness.run_episode("substitute", PAPER, s) for s in SEEDS]
    greedy = [harness.run_episode("greedy-gradient", PAPER, s) for s in SEEDS]

    def stat(eps, f):
        return float(np.mean([f(e) for e in eps]))

    # measured on these seeds: mean fix error 0.433 vs 0.448 km, median GDOP 0.415 vs 0.427 km
    assert stat(sub, lambda e: np.nanmean(e["error"])) < 0.98 * stat(greedy, lambda e: np.nanmean(e["error"]))
    assert stat(sub, lambda e: np.median(e["gdop"])) < 0.98 * stat(greedy, lambda e: np.median(e["gdop"]))
    comm_sub = sum(e["violations_comm"].sum() for e in sub)
    comm_greedy = sum(e["violations_comm"].sum() for e in greedy)
    assert comm_greedy > 0 and comm_sub <= comm_greedy  # greedy-gradient's members do leave the network
    # and no more UAV pairs too close (without the separation guard: ~20 UAV-steps per run)
    for key in ("violations_separation", "violations_no_fly"):
        assert sum(e[key].sum() for e in sub) <= sum(e[key].sum() for e in greedy), key


def test_non_members_keep_every_motion_limit():
    cfg = PAPER
    env = TdoaSwarmEnv(cfg)
    env.reset(seed=10001)
    pol = SubstitutePlanner()
    pol.reset(cfg, env.subset_table, np.random.default_rng(0))
    moved = 0
    for _ in range(40):
        view = env.swarm_view()
        act = pol.act(view)[0]
        assert np.isfinite(act).all() and (np.abs(act) <= 1).all()
        others = np.setdiff1d(np.arange(cfg.n_uavs), view.selected[0])
        env.step(act)
        after = env.swarm_view()
        sp0, sp1 = view.uav_speed[0, others], after.uav_speed[0, others]
        assert (sp1 <= cfg.v_max + 1e-9).all() and (sp1 >= cfg.v_min - 1e-9).all()
        assert (np.abs(sp1 - sp0) <= cfg.dv_max + 1e-9).all()
        assert (np.abs(wrap_angle(after.uav_heading[0, others] - view.uav_heading[0, others]))
                <= cfg.dtheta_max + 1e-9).all()
        assert (np.abs(after.uav_climb[0, others]) <= cfg.vz_max + 1e-9).all()
        z = after.uav_pos[0, others, 2]
        assert (z >= cfg.z_min - 1e-9).all() and (z <= cfg.z_max + 1e-9).all()
        moved += int((np.abs(after.uav_pos[0, others] - view.uav_pos[0, others]).sum(-1) > 1.0).sum())
    assert moved > 0.9 * 40 * 16  # the non-members do fly (greedy-gradient holds them)


def test_comm_guard_sends_a_relay_to_a_member_about_to_leave_the_network():
    cfg = ScenarioConfig(n_uavs=6, comm_range=10_000.0, min_start_separation=100.0)
    env = TdoaSwarmEnv(cfg)
    # five UAVs 2 km apart, one member 9 km from the nearest (beyond 0.8 comm_range of everyone)
    pos = np.array([[0, 0, 5000], [2000, 0, 5000], [0, 2000, 5000], [2000, 2000, 5000], [1000, 1000, 6000],
                    [11000, 0, 5000]], dtype=float)
    env.reset(seed=0, options={"uav_positions": pos})
    view = env.swarm_view()
    members = np.array([0, 1, 2, 5])
    others, with_guard = substitute_actions(cfg, view, members, guards=True, member_actions=np.zeros((4, 3)))
    _, without = substitute_actions(cfg, view, members, guards=False, member_actions=np.zeros((4, 3)))
    np.testing.assert_array_equal(others, [3, 4])
    changed = np.flatnonzero((with_guard != without).any(1))
    assert len(changed) == 1  # one relay: the non-member nearest to UAV 5
    relay = others[changed[0]]
    assert relay == 3
    bearing = np.arctan2(pos[5, 1] - pos[3, 1], pos[5, 0] - pos[3, 0])
    act = np.zeros((6, 3))
    act[others] = with_guard
    env.step(act)
    turned = env.swarm_view().uav_heading[0, relay]
    assert abs(wrap_angle(turned - bearing)) < abs(wrap_angle(view.uav_heading[0, relay] - bearing))
    assert abs(env.swarm_view().uav_climb[0, relay]) < 1e-9  # holds its altitude


def test_separation_guard_turns_a_substitute_away_from_the_member_it_closes_in_on():
    cfg = ScenarioConfig(n_uavs=5, min_start_separation=100.0)
    env = TdoaSwarmEnv(cfg)
    # UAV 4 (a non-member) 500 m east of member 0, everyone else far apart
    pos = np.array([[0, 0, 5000], [20000, 0, 5000], [0, 20000, 5000], [20000, 20000, 7000], [500, 0, 5000]], float)
    env.reset(seed=0, options={"uav_positions": pos})
    view = env.swarm_view()
    members = np.array([0, 1, 2, 3])
    from baselines.planner import _next_positions

    others, act = substitute_actions(cfg, view, members, member_actions=np.zeros((4, 3)))
    nxt = _next_positions(cfg, view, members, others, act, np.zeros((4, 3)), 0)
    assert np.linalg.norm(nxt[4] - nxt[0]) >= np.linalg.norm(pos[4] - pos[0])  # moved away, not closer
    assert act[0, 2] == 1.0  # and climbs away (it is level with the member: climb)


def test_violations_are_reported_per_method_in_every_output(tmp_path, placeholder_figures):
    cfg = ScenarioConfig(duration=300.0, comm_range=4_000.0)  # 30 steps: the lower bound's cost follows them
    res = harness.compare(["greedy-gradient", "substitute", "lower-bound"], cfg, runs=2, seed=10000, progress=False)
    for m in ("greedy-gradient", "substitute"):
        v = res["methods"][m]["violations_per_run"]
        assert set(v) == {"comm", "separation", "no_fly"} and all(x >= 0 for x in v.values())
    assert res["methods"]["greedy-gradient"]["violations_per_run"]["comm"] > 0  # 4 km: measured 69.5 a run
    assert res["methods"]["lower-bound"]["violations_per_run"]["comm"] is None
    harness.write_outputs(res, tmp_path / "out")
    data = json.loads((tmp_path / "out" / "results.json").read_text())
    assert data["methods"]["substitute"]["violations_per_run"]["comm"] == res["methods"]["substitute"][
        "violations_per_run"]["comm"]
    header = (tmp_path / "out" / "results.csv").read_text().splitlines()[0].split(",")
    assert {"comm_violations_per_run", "separation_violations_per_run", "no_fly_violations_per_run"} <= set(header)
    assert "comm viol. / run" in (tmp_path / "out" / "results.md").read_text()


@pytest.mark.slow
def test_screening_plus_beats_screening_without_more_comm_violations():
    eps = {m: [harness.run_episode(m, PAPER, s) for s in SEEDS[:2]] for m in ("screening+", "screening",
                                                                             "greedy-gradient")}
    err = {m: np.mean([np.nanmean(e["error"]) for e in v]) for m, v in eps.items()}
    comm = {m: sum(e["violations_comm"].sum() for e in v) for m, v in eps.items()}
    assert err["screening+"] < err["screening"]
    assert comm["screening+"] <= comm["greedy-gradient"]

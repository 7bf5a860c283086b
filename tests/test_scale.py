"""Large swarms: the screened selection against the exhaustive one, the envs and the planner at
M = 100 without C(M, k) tables."""

import math
from itertools import combinations, permutations

import gymnasium as gym
import numpy as np
import pytest

import tdoa_env
from baselines.planner import GreedyGradientPlanner
from tdoa_env import ScenarioConfig, TdoaSwarmEnv
from tdoa_env.core import (
    best_subsets,
    draw_reset,
    draw_step,
    kf_predict,
    reset_state,
    scenario_gdop,
    sigma_toa_for,
    stack_draws,
    step_state,
    view_of,
)


def run_screened(cfg, seeds, steps):
    """Greedy-gradient episodes under selection "screened": per step, the GDOP of the screened
    set and of the exhaustive best set at the same prediction, and the sets themselves."""
    rows = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        state, _ = reset_state(cfg, stack_draws([draw_reset(cfg, rng)]))
        pol = GreedyGradientPlanner()
        pol.reset(cfg, None, rng)
        for _ in range(steps):
            action = pol.act(view_of(state))
            mean, _ = kf_predict(state.track_mean, state.track_cov, cfg.dt, cfg.tracker.accel_std)
            prev = state
            state, out = step_state(cfg, state, action, stack_draws([draw_step(cfg, rng)]), "screened")
            pred = mean[:, :3]
            best_idx, best = best_subsets(state.uav_pos, pred, sigma_toa=sigma_toa_for(cfg, state.uav_pos, pred),
                                          sigma_pos=cfg.sigma_pos)
            rows.append((int(state.step[0]), out.gdop_estimate[0], best[0, 0], state.selected[0], best_idx[0, 0],
                         prev, state.uav_pos, pred))
    return rows


@pytest.mark.parametrize("m", [20, 40])
def test_screened_selection_gap_to_the_exhaustive_one(m):
    cfg = ScenarioConfig(n_uavs=m, duration=1800.0)
    rows = run_screened(cfg, seeds=[0, 1], steps=30)
    ratio = np.array([g / b for _, g, b, *_ in rows])
    assert (ratio >= 1 - 1e-12).all()  # never better than the optimum
    assert ratio.mean() < 1.01 and np.mean(ratio <= 1 + 1e-9) > 0.9  # measured: 0.1% mean gap at M = 20
    for step, _g, _b, sel, best, prev, *_ in rows:
        if step % cfg.screen_period == 0:  # a full ranking: the exhaustive best itself
            np.testing.assert_array_equal(sel, best)
        else:  # a pool member, the previous set or one of its single swaps: the best of them
            in_pool = (prev.pool[0] == sel).all(1).any()
            assert in_pool or len(np.setdiff1d(sel, prev.selected[0])) <= 1


def test_screened_selection_keeps_its_set_unless_a_candidate_is_better():
    # between full rankings the current set is a candidate too: it is left only for a better one
    # (before it was, 8 of 150 steps switched to a worse set: the review's case, pool of 8)
    cfg = ScenarioConfig(n_uavs=20, duration=1800.0, screen_pool=8)
    rows = run_screened(cfg, seeds=[0, 1], steps=30)
    partial = 0
    for step, g, _b, _sel, _best, prev, pos, pred in rows:
        if step % cfg.screen_period:
            kept = scenario_gdop(cfg, pos[:, prev.selected[0]], pred)[0]
            assert g <= kept * (1 + 1e-12)
            partial += 1
    assert partial > 40


def test_screened_with_period_one_is_the_exhaustive_selection():
    cfg = ScenarioConfig(n_uavs=12, duration=900.0, screen_period=1, screen_pool=3)
    a = TdoaSwarmEnv(cfg, selection="screened")
    b = TdoaSwarmEnv(cfg, selection="best")
    a.reset(seed=4)
    b.reset(seed=4)
    for _ in range(15):
        act = a.action_space.sample()
        _, ra, *_, ia = a.step(act)
        _, rb, *_, ib = b.step(act)
        np.testing.assert_array_equal(ia["selected"], ib["selected"])
        assert ra == rb


def test_vector_env_screened_equals_single_envs_across_autoresets():
    # 10-step episodes, a full ranking every 4 steps: each copy keeps its own pool and period
    cfg = ScenarioConfig(n_uavs=10, duration=600.0, screen_pool=5, screen_period=4)
    n = 3
    vec = gym.make_vec(tdoa_env.ENV_ID, num_envs=n, config=cfg, selection="screened", max_episode_steps=cfg.n_steps)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(tdoa_env.ENV_ID, config=cfg, selection="screened",
                                                      max_episode_steps=cfg.n_steps) for _ in range(n)])
    vec.reset(seed=3)
    sync.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(25):
        act = rng.uniform(-1, 1, (n,) + vec.single_action_space.shape)
        a, b = vec.step(act), sync.step(act)
        np.testing.assert_array_equal(a[4]["selected"], b[4]["selected"])
        np.testing.assert_array_equal(a[1], b[1])


def test_hundred_uavs_step_with_every_selection():
    cfg = ScenarioConfig(n_uavs=100, duration=300.0, start_area=(0.0, 40_000.0, 0.0, 100_000.0))
    for selection in ("best", "screened", "fixed"):
        env = TdoaSwarmEnv(cfg, selection=selection)
        _, info = env.reset(seed=0)
        for _ in range(3):
            _, r, *_, info = env.step(np.zeros((100, 3)))
            assert np.isfinite(r) and np.isfinite(info["gdop"])


def brute_force_screen(pos, planned, k_candidates):
    """eq 36 over every set and every matching: (sets (K, k), scores (K,), (solution, perm) each)."""
    k = planned.shape[1]
    perms = np.array(list(permutations(range(k))))  # (k!, k), in itertools' order
    best = []
    for members in combinations(range(len(pos)), k):
        score, arg = math.inf, None
        for j, pl in enumerate(planned):
            cost = np.linalg.norm(pos[list(members)][:, None] - pl[None], axis=-1)  # (member, planned)
            per_perm = cost[np.arange(k), perms].sum(1)
            i = int(np.argmin(per_perm))  # the first of equal matchings
            if per_perm[i] < score:
                score, arg = per_perm[i], (j, tuple(perms[i]))
        best.append((score, members, arg))
    best.sort(key=lambda t: t[0])
    return best[:k_candidates]


@pytest.mark.parametrize("m, k, seed", [(9, 4, 0), (12, 4, 1), (12, 4, 2), (8, 5, 3), (9, 6, 4)])
def test_planner_screening_is_exact_eq36(m, k, seed):
    """The pruned enumeration (only the assignments that can reach the K-th best set's cost)
    against every set and every matching, at k = 4 and at the larger sets where the L^k grid
    it replaces had 1.8e6 assignments per kept solution (k = 6)."""
    from baselines.planner import ScreeningPlanner, _Solution

    rng = np.random.default_rng(seed)
    cfg = ScenarioConfig(n_uavs=m, n_select=k)
    env = TdoaSwarmEnv(cfg, selection="action")
    env.reset(seed=seed)
    view = env.swarm_view()
    planner = ScreeningPlanner()
    planner.reset(cfg, env.subset_table, rng)
    kept = [_Solution(members=np.arange(k), action=np.zeros((k, 3)),
                      planned=view.uav_pos[0, rng.choice(m, k, replace=False)] + rng.normal(0, 3e3, (k, 3)), value=0.0)
            for _ in range(3)]
    sets, warm = planner._screen(view, 0, kept)
    ref = brute_force_screen(view.uav_pos[0], np.stack([s.planned for s in kept]), planner.config.k_candidates)
    assert [tuple(s) for s in sets] == [r[1] for r in ref]
    for (sol, perm), (_, _, (j, ref_perm)) in zip(warm, ref, strict=True):
        assert sol is kept[j]
        np.testing.assert_array_equal(perm, ref_perm)


@pytest.mark.parametrize("m", [100, 200])
def test_planner_decides_at_large_swarms(m):
    from baselines.planner import ScreeningPlanner

    cfg = ScenarioConfig(n_uavs=m, duration=240.0, start_area=(0.0, 40_000.0, 0.0, 100_000.0))
    env = TdoaSwarmEnv(cfg, selection="action")
    env.reset(seed=0)
    planner = ScreeningPlanner()
    planner.reset(cfg, env.subset_table, np.random.default_rng(0))
    for _ in range(3):  # a global search, then two screened decisions
        act = planner.act(env.swarm_view())[0]
        assert act.shape == (m, 4) and np.isfinite(act).all() and (np.abs(act) <= 1).all()
        assert (act[:, 3] == 1).sum() == 4
        *_, info = env.step(act)
        np.testing.assert_array_equal(np.flatnonzero(act[:, 3] == 1), info["selected"])

"""Issue "Speed": the compiled simulation step (tdoa_env.core._step) against the numpy step, its
reference: every covered variant and selection over 10^4 random steps from the same states,
degenerate geometry, nearly coplanar sets, mixed batches, the recorded v0 episodes, and what it
refuses."""

import dataclasses

import numpy as np
import pytest

import tdoa_env
from tdoa_env.core import sim

# The compiled step does the numpy step's operations in its order (sums in numpy's einsum order;
# the Kalman update is the numpy step's own code), so every field is equal, bit for bit: no
# tolerance. (Any reordering would not stay small: the closed-form fix of four receivers
# amplifies a rounding by its conditioning, a set of small solid angle turning 1e-16 into ~1e-7
# of the fix, and a rounding decides branches such as a discriminant's sign.)

COVERED = {  # every covered preset, and the cases no preset has (receiver classes, a static emitter)
    **{name: tdoa_env.SCENARIO_PRESETS[name]() for name in
       ("paper", "manoeuvring", "range-noise", "no-fly", "no-fly-wall", "partial", "relay", "swarm8", "swarm12")},
    "classes": tdoa_env.SCENARIO_PRESETS["paper"]().replace(
        receivers=({"count": 8, "sigma_toa": 20.0}, {"count": 12, "sigma_toa": 90.0})),
    "static-range": tdoa_env.SCENARIO_PRESETS["range-noise"]().replace(emitter_motion="static"),
}


def _start(cfg, b, seed):
    rngs = [np.random.default_rng([seed, i]) for i in range(b)]
    state, _ = sim.reset_state(cfg, sim.stack_draws([sim.draw_reset(cfg, r) for r in rngs]), sim.subset_table(cfg))
    return state, rngs


def _assert_same(a, b, what):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, dict):
            for key in x:
                np.testing.assert_array_equal(x[key], y[key], err_msg=f"{what}: {f.name}[{key}]")
            continue
        assert x.shape == y.shape and x.dtype.kind == y.dtype.kind, (what, f.name)
        assert not (x.dtype.kind == "f" and np.isnan(y).any()), (what, f.name)
        np.testing.assert_array_equal(y, x, err_msg=f"{what}: {f.name}")  # bit for bit, infs in place


def _both(cfg, state, action, draws, selection, scores):
    table = sim.subset_table(cfg)
    ref = sim.step_state(cfg, state, action, draws, selection, scores, table, compiled=False)
    got = sim.step_state(cfg, state, action, draws, selection, scores, table, compiled=True)
    return ref, got


@pytest.mark.parametrize("name", sorted(COVERED))
def test_the_compiled_step_agrees_with_numpy_on_random_steps(name):
    """11 variants x 3 selections x 8 episodes x 40 steps: 10,560 steps, each from the numpy
    step's own state, with random actions (and random bids for "scores")."""
    cfg = COVERED[name].replace(duration=40 * 60.0)
    assert sim.compiled_covers(cfg, "best") and sim.compiled_covers(cfg, "fixed") and sim.compiled_covers(cfg, "scores")
    for k, selection in enumerate(("best", "fixed", "scores")):
        state, rngs = _start(cfg, 8, k)
        act = np.random.default_rng([k, 7])
        for t in range(cfg.n_steps):
            action = act.uniform(-1, 1, (8, cfg.n_uavs, 3))
            scores = act.standard_normal((8, cfg.n_uavs)) if selection == "scores" else None
            draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
            (s1, o1), (s2, o2) = _both(cfg, state, action, draws, selection, scores)
            _assert_same(s1, s2, f"{name} {selection} step {t}")
            _assert_same(o1, o2, f"{name} {selection} step {t} output")
            state = s1


def test_degenerate_geometry_gives_inf_never_nan_in_both_steps():
    """Every UAV on one line, flying along it: each set is collinear, its GDOP and CRLB infinite,
    its fix none (+inf), in both steps alike."""
    cfg = COVERED["paper"]
    state, rngs = _start(cfg, 3, 0)
    m = cfg.n_uavs
    line = np.zeros((3, m, 3))
    line[:, :, 0] = np.arange(m) * 3_000.0
    line[:, :, 2] = 5_000.0
    state = state.replace(uav_pos=line, uav_heading=np.zeros((3, m)), uav_speed=np.full((3, m), cfg.v_min),
                          uav_climb=np.zeros((3, m)))
    for _ in range(3):
        draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
        (s1, o1), (s2, o2) = _both(cfg, state, np.zeros((3, m, 3)), draws, "best", None)
        _assert_same(s1, s2, "collinear")
        _assert_same(o1, o2, "collinear output")
        assert np.isinf(o2.gdop).all() and np.isinf(o2.gdop_estimate).all()
        state = s1


def test_nearly_coplanar_sets_take_the_numpy_locators_refinement(monkeypatch):
    """UAVs that hold the start altitude (no climb) keep every set coplanar: the compiled step
    hands those fixes to the numpy locator and still agrees with the numpy step."""
    from tdoa_env.core import _step

    flagged = []
    advance = _step.advance

    def spy(*args):
        out = advance(*args)
        flagged.append(int(out[-1].sum()))
        return out

    monkeypatch.setattr(_step, "advance", spy)
    cfg = COVERED["paper"]
    state, rngs = _start(cfg, 4, 1)
    act = np.random.default_rng(3)
    for t in range(6):
        action = act.uniform(-1, 1, (4, cfg.n_uavs, 3))
        action[..., 2] = 0.0
        draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
        (s1, o1), (s2, o2) = _both(cfg, state, action, draws, "best", None)
        _assert_same(s1, s2, f"coplanar step {t}")
        _assert_same(o1, o2, f"coplanar step {t} output")
        state = s1
    assert sum(flagged) > 0  # the refinement's rows were there, and agreed
    flat = np.zeros((1, 4, 3))
    flat[0, 1:, :2] = [[1e4, 0.0], [0.0, 1e4], [1e4, 1e4]]
    fix = np.zeros(3)
    assert _step._locate4(flat[0], np.array([10.0, 20.0, 30.0]), np.zeros(3), fix)  # flagged, not solved


def test_a_mixed_batch_gives_each_row_what_it_gives_alone():
    cfg = COVERED["range-noise"]
    state, rngs = _start(cfg, 5, 2)
    act = np.random.default_rng(4)
    for _ in range(5):
        action = act.uniform(-1, 1, (5, cfg.n_uavs, 3))
        draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
        whole, out = sim.step_state(cfg, state, action, draws, compiled=True)
        for i in range(5):
            row = np.array([i])
            alone, out_i = sim.step_state(cfg, state.take(row), action[row], {k: v[row] for k, v in draws.items()},
                                          compiled=True)
            for f in dataclasses.fields(alone):
                np.testing.assert_array_equal(getattr(alone, f.name), getattr(whole, f.name)[row], err_msg=f.name)
            np.testing.assert_array_equal(out_i.fix_error, out.fix_error[row])
        state = whole


@pytest.mark.parametrize("name", ["clocks", "mixed-swarm", "nlos", "paper-ground"])
def test_what_it_does_not_cover_runs_the_numpy_step(name):
    cfg = tdoa_env.SCENARIO_PRESETS[name]().replace(duration=180.0)
    assert not sim.compiled_covers(cfg)
    state, rngs = _start(cfg, 2, 0)
    draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
    action = np.random.default_rng(0).uniform(-1, 1, (2, cfg.n_uavs, 3))
    (s1, o1), (s2, o2) = _both(cfg, state, action, draws, "best", None)
    for f in dataclasses.fields(s1):
        np.testing.assert_array_equal(getattr(s1, f.name), getattr(s2, f.name))


def test_what_compiled_covers():
    paper = COVERED["paper"]
    assert sim.compiled_covers(paper) and not sim.compiled_covers(paper, "screened")
    assert not sim.compiled_covers(paper.replace(n_select=5))
    assert not sim.compiled_covers(paper.replace(n_select_max=6))
    assert not sim.compiled_covers(paper, "best", sim.SubsetTable.from_indices(np.array([[0, 1, 2, 3]]), 20))


def test_envs_with_the_compiled_step_pass_the_checkers_and_replay_their_seed():
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test

    from tdoa_env import TdoaSwarmEnv, TdoaSwarmParallelEnv

    short = COVERED["paper"].replace(duration=600.0)
    check_env(TdoaSwarmEnv(short, compiled=True), skip_render_check=True)
    parallel_api_test(TdoaSwarmParallelEnv(short, compiled=True), num_cycles=12)
    runs = []
    for _ in range(2):
        env = TdoaSwarmEnv(short, compiled=True)
        obs, _ = env.reset(seed=11)
        rng = np.random.default_rng(0)
        trace = [obs]
        for _ in range(short.n_steps):
            obs, reward, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            trace.append(np.append(obs, reward))
        runs.append(np.concatenate(trace))
    np.testing.assert_array_equal(runs[0], runs[1])
    with pytest.raises(ValueError, match="compiled"):
        TdoaSwarmEnv(short, compiled="yes")


def test_training_can_run_on_the_compiled_step():
    pytest.importorskip("stable_baselines3")
    from agents.train import TrainConfig
    from agents.trainers.sb3 import make_vec_env

    short = COVERED["paper"].replace(duration=300.0)
    cfg = TrainConfig(algo="ppo", env="parallel", observation="relative", n_copies=2, compiled=True,
                      progress_bar=False)
    venv = make_vec_env(cfg, short)
    assert all(batch.compiled for batch, _ in venv._parts)
    venv.reset()
    obs, rewards, dones, infos = venv.step(np.zeros((venv.num_envs, 3), dtype=np.float32))
    assert np.isfinite(obs).all() and np.isfinite(rewards).all()
    plain = TrainConfig(algo="ppo", env="parallel", observation="relative", n_copies=2, progress_bar=False)
    assert not any(batch.compiled for batch, _ in make_vec_env(plain, short)._parts)  # the default: numpy


def test_the_recorded_v0_episodes_replay_on_the_compiled_step():
    """The golden episodes of every v0 id (Gymnasium and PettingZoo; the ones the compiled step
    covers fly it) equal the recorded ones with compiled=True."""
    import json

    from golden_v0 import PATH, episode, v0_ids

    recorded = json.loads(PATH.read_text())
    for env_id in v0_ids():
        assert episode(env_id, compiled=True) == recorded[env_id], env_id


def test_an_empty_batch_and_a_bad_fixed_set():
    cfg = COVERED["paper"]
    state, rngs = _start(cfg, 2, 0)
    draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
    none = np.array([], dtype=np.intp)
    empty, out = sim.step_state(cfg, state.take(none), np.zeros((0, cfg.n_uavs, 3)),
                                {k: v[none] for k, v in draws.items()}, compiled=True)  # the numpy step's
    assert empty.batch_size == 0 and out.gdop.shape == (0,)
    bad = state.replace(fixed_set=np.array([[0, 1, 2, cfg.n_uavs]] * 2))
    with pytest.raises(ValueError, match="fixed_set"):
        sim.step_state(cfg, bad, np.zeros((2, cfg.n_uavs, 3)), draws, "fixed", compiled=True)


@pytest.mark.parametrize("name", ["paper", "range-noise", "classes", "no-fly"])
def test_the_planners_rollout_gives_the_numpy_loops_bits(name):
    """rollout_gdop's kernel (what the screening planners' objective calls) against its numpy
    loop: positions and GDOP of 24 candidate sets over a 10-step horizon, random commands."""
    cfg = COVERED[name]
    state, _ = _start(cfg, 1, 5)
    rng = np.random.default_rng(9)
    members = np.sort(np.stack([rng.choice(cfg.n_uavs, 4, replace=False) for _ in range(24)]), -1)
    pos, spd = state.uav_pos[0, members], state.uav_speed[0, members]
    hdg, clb = state.uav_heading[0, members], state.uav_climb[0, members]
    actions = rng.uniform(-1, 1, (24, 4, 3))
    path = state.track_mean[0, :3] + np.arange(1, 11)[:, None] * cfg.dt * np.array([12.0, 3.0, 0.0])
    want = sim.rollout_gdop(cfg, pos, spd, hdg, clb, actions, path, members, 3, compiled=False)
    got = sim.rollout_gdop(cfg, pos, spd, hdg, clb, actions, path, members, 3, compiled=True)
    for a, b in zip(want, got, strict=True):
        assert a.shape == b.shape
        np.testing.assert_array_equal(a, b)

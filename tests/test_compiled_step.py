"""Issue "Speed": the compiled simulation step (tdoa_env.core._step) against the numpy step, its
reference: every covered variant and selection over 10^4 random steps from the same states,
degenerate geometry, nearly coplanar sets, mixed batches, the recorded v0 episodes, and what it
refuses; and the compiled Kalman update against the numpy one within the bound its conditioning
sets."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tdoa_env
from tdoa_env.core import _step, sim

# The compiled step does the numpy step's operations in its order (sums in numpy's einsum
# order), so every field but the tracker's is equal, bit for bit: no tolerance. (Any reordering
# there would not stay small: the closed-form fix of four receivers amplifies a rounding by its
# conditioning, a set of small solid angle turning 1e-16 into ~1e-7 of the fix, and a rounding
# decides branches such as a discriminant's sign.) The Kalman update's inverse and products are
# LAPACK and BLAS calls in numpy, loops in the kernel: the track's mean and covariance (and the
# track error) agree within TRACK_BOUND eps times the update's conditioning (_track_bounds).

TRACK_BOUND = 8.0
"""The compiled Kalman update's stated tolerance, in units of eps x the conditioning of its
innovation covariance S (:func:`_track_bounds`): 0.58 and 0.87 were the worst seen over 19,200
random updates with cond(S) up to 2e12 (tests below)."""
EPS = np.finfo(np.float64).eps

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


def _assert_same(a, b, what, skip=()):
    """Every field of two states (or outputs) bit for bit, but those named in ``skip``."""
    for f in dataclasses.fields(a):
        if f.name in skip:
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, dict):
            for key in x:
                np.testing.assert_array_equal(x[key], y[key], err_msg=f"{what}: {f.name}[{key}]")
            continue
        assert x.shape == y.shape and x.dtype.kind == y.dtype.kind, (what, f.name)
        assert not (x.dtype.kind == "f" and np.isnan(y).any()), (what, f.name)
        np.testing.assert_array_equal(y, x, err_msg=f"{what}: {f.name}")  # bit for bit, infs in place


def _track_bounds(mean, cov, fix, fix_cov, gain=None):
    """The update's tolerances per row, (B,) each for the mean (m) and the covariance (Frobenius):
    eps (|m| + cond(S) |K| |innov|) and eps (|P| + cond(S) |K| (|P[:3]| + |K| |R|)), times
    TRACK_BOUND, for the predicted mean (B, 6), cov (B, 6, 6), the fix (B, 3) and its covariance
    R (B, 3, 3), S = P[:3, :3] + R and K = P[:, :3] S^-1: a backward-stable inverse errs by eps
    cond(S) of itself, and the gain carries it to the mean through the innovation and to the
    covariance through both of its terms. Rows of a non-finite fix keep the prediction (0)."""
    finite = np.isfinite(fix).all(-1) & np.isfinite(fix_cov).all((-1, -2))
    r = np.where(finite[:, None, None], fix_cov, np.eye(3))
    s = cov[:, :3, :3] + r
    kappa = np.linalg.cond(s)
    k = np.linalg.norm(cov[:, :, :3] @ np.linalg.inv(s), axis=(1, 2))
    innov = np.linalg.norm(np.where(finite[:, None], fix, mean[:, :3]) - mean[:, :3], axis=-1)
    for_mean = np.linalg.norm(mean, axis=-1) + kappa * k * innov
    for_cov = np.linalg.norm(cov, axis=(1, 2)) + kappa * k * (np.linalg.norm(cov[:, :3], axis=(1, 2))
                                                             + k * np.linalg.norm(r, axis=(1, 2)))
    return TRACK_BOUND * EPS * for_mean, TRACK_BOUND * EPS * for_cov


def _assert_track_close(ref, got, bounds, what):
    """The tracker's fields of two states (or outputs): equal flags and misses, the mean and the
    covariance within ``bounds`` (:func:`_track_bounds`), the track error within the mean's."""
    for_mean, for_cov = bounds
    if hasattr(ref, "track_mean"):
        np.testing.assert_array_equal(got.track_misses, ref.track_misses, err_msg=what)
        assert not np.isnan(got.track_mean).any() and not np.isnan(got.track_cov).any(), what
        dm = np.linalg.norm(got.track_mean - ref.track_mean, axis=-1)
        dp = np.linalg.norm(got.track_cov - ref.track_cov, axis=(1, 2))
        assert (dm <= for_mean).all() and (dp <= for_cov).all(), (what, dm / for_mean, dp / for_cov)
    else:
        np.testing.assert_array_equal(got.fix_accepted, ref.fix_accepted, err_msg=what)
        assert (np.abs(got.track_error - ref.track_error) <= for_mean).all(), what


TRACK_FIELDS = {"track_mean", "track_cov", "track_misses", "track_error", "fix_accepted"}


def _assert_same_but_track(a, b, bounds, what):
    """Every field bit for bit, but the tracker's: those within ``bounds``."""
    _assert_same(a, b, what, skip=TRACK_FIELDS)
    _assert_track_close(a, b, bounds, what)


def _both(cfg, state, action, draws, selection, scores, track_bounds=False):
    """The numpy step and the compiled one from ``state``; with ``track_bounds``, also the bounds
    of the numpy step's Kalman update (:func:`_track_bounds` of the inputs it was given)."""
    table = sim.subset_table(cfg)
    seen = []
    update = sim._track_update

    def spy(cfg_, mean, cov, fix, fix_cov, misses):
        seen.append(_track_bounds(mean, cov, fix, fix_cov))
        return update(cfg_, mean, cov, fix, fix_cov, misses)

    with pytest.MonkeyPatch.context() as patch:
        if track_bounds:
            patch.setattr(sim, "_track_update", spy)
        ref = sim.step_state(cfg, state, action, draws, selection, scores, table, compiled=False)
    got = sim.step_state(cfg, state, action, draws, selection, scores, table, compiled=True)
    return (ref, got, seen[0]) if track_bounds else (ref, got)


@pytest.mark.parametrize("name", sorted(COVERED))
def test_the_compiled_step_agrees_with_numpy_on_random_steps(name):
    """11 variants x 3 selections x 8 episodes x 40 steps: 10,560 steps, each from the numpy
    step's own state, with random actions (and random bids for "scores"): bit for bit but the
    tracker, and that within the bound of the step's own update."""
    cfg = COVERED[name].replace(duration=40 * 60.0)
    assert sim.compiled_covers(cfg, "best") and sim.compiled_covers(cfg, "fixed") and sim.compiled_covers(cfg, "scores")
    for k, selection in enumerate(("best", "fixed", "scores")):
        state, rngs = _start(cfg, 8, k)
        act = np.random.default_rng([k, 7])
        for t in range(cfg.n_steps):
            action = act.uniform(-1, 1, (8, cfg.n_uavs, 3))
            scores = act.standard_normal((8, cfg.n_uavs)) if selection == "scores" else None
            draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
            (s1, o1), (s2, o2), bounds = _both(cfg, state, action, draws, selection, scores, track_bounds=True)
            _assert_same_but_track(s1, s2, bounds, f"{name} {selection} step {t}")
            _assert_same_but_track(o1, o2, bounds, f"{name} {selection} step {t} output")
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
        (s1, o1), (s2, o2), bounds = _both(cfg, state, action, draws, "best", None, track_bounds=True)
        _assert_same_but_track(s1, s2, bounds, f"coplanar step {t}")
        _assert_same_but_track(o1, o2, bounds, f"coplanar step {t} output")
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


# ------------------------------------------------------------------ the compiled Kalman update
def _spd(rng, n, decades, b):
    """(b, n, n) random symmetric positive definite matrices, eigenvalues over ``decades``."""
    q, _ = np.linalg.qr(rng.standard_normal((b, n, n)))
    return np.einsum("bij,bj,bkj->bik", q, 10.0 ** rng.uniform(0, decades, (b, n)), q)


def _updates(seed, b=64):
    """b updates of a predicted track by a fix: track covariances over up to 10 decades, fix
    covariances over up to 14 (a CRLB stretched along a badly placed set's weak axis), fixes
    0.5-3 sigma of the innovation away (some beyond the gate), and misses up to the restart."""
    rng = np.random.default_rng(seed)
    cov = _spd(rng, 6, rng.uniform(2, 10), b)
    fix_cov = _spd(rng, 3, rng.uniform(2, 14), b)
    mean = rng.standard_normal((b, 6)) * 1e4
    chol = np.linalg.cholesky(cov[:, :3, :3] + fix_cov)
    fix = mean[:, :3] + np.einsum("bij,bj->bi", chol, rng.standard_normal((b, 3))) * rng.uniform(0.5, 3, (b, 1))
    return mean, cov, fix, fix_cov, rng.integers(0, 3, b)


def _kernel_update(cfg, mean, cov, fix, fix_cov, misses):
    t = cfg.tracker
    tpar = np.array([t.gate, t.max_misses, t.init_speed_std], dtype=np.float64)
    return _step.track_update(mean, cov, fix, fix_cov, misses.astype(np.int64), tpar)


def _compare_updates(cfg, mean, cov, fix, fix_cov, misses):
    m1, p1, a1, n1 = sim._track_update(cfg, mean, cov, fix, fix_cov, misses)
    m2, p2, a2, n2, singular = _kernel_update(cfg, mean, cov, fix, fix_cov, misses)
    assert not singular.any()
    np.testing.assert_array_equal(a2, a1)
    np.testing.assert_array_equal(n2, n1)
    for_mean, for_cov = _track_bounds(mean, cov, fix, fix_cov)
    dm = np.linalg.norm(m2 - m1, axis=-1)
    dp = np.linalg.norm(p2 - p1, axis=(1, 2))
    assert (dm <= for_mean).all(), (dm / for_mean).max()
    assert (dp <= for_cov).all(), (dp / for_cov).max()
    return m2, p2, a2, n2


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_kalman_update_is_within_its_conditioning_bound(seed):
    """384 updates, cond(S) up to ~1e12, against tracker.kf_update and the restart: the same
    gate decisions and restarts, the mean and covariance within TRACK_BOUND eps cond(S) (the
    worst seen in 19,200 such updates: 0.58 and 0.87 of it)."""
    cfg = tdoa_env.ScenarioConfig()
    _, _, accepted, _ = _compare_updates(cfg, *_updates(seed))
    assert 0 < accepted.sum() < len(accepted)  # both branches of the gate ran


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), gate=st.sampled_from([16.27, 1.0, np.inf]), max_misses=st.integers(1, 3),
       broken=st.lists(st.sampled_from(["fix_nan", "fix_inf", "cov_inf", "none"]), min_size=8, max_size=8))
def test_the_compiled_kalman_update_on_any_gate_restart_and_non_finite_fix(seed, gate, max_misses, broken):
    """Any gate (inf: no gating), restart count, and rows whose fix or CRLB is not finite (kept
    at the prediction, never restarted from); then every row alone gives what it gives in the
    batch, bit for bit."""
    cfg = tdoa_env.ScenarioConfig().replace(tracker=dataclasses.replace(tdoa_env.ScenarioConfig().tracker, gate=gate,
                                                                        max_misses=max_misses))
    mean, cov, fix, fix_cov, misses = _updates(seed % 1000, b=8)
    misses = np.minimum(misses, max_misses - 1)
    for row, kind in enumerate(broken):
        if kind == "fix_nan":
            fix[row, 1] = np.nan
        elif kind == "fix_inf":
            fix[row] = np.inf
        elif kind == "cov_inf":
            fix_cov[row] = np.diag([np.inf, np.inf, np.inf])
    m2, p2, a2, n2 = _compare_updates(cfg, mean, cov, fix, fix_cov, misses)
    keep = np.array([k != "none" for k in broken])
    np.testing.assert_array_equal(m2[keep], mean[keep])  # a non-finite fix: the prediction, unchanged
    np.testing.assert_array_equal(p2[keep], cov[keep])
    assert not a2[keep].any()
    for row in range(8):
        one = slice(row, row + 1)
        alone = _kernel_update(cfg, mean[one], cov[one], fix[one], fix_cov[one], misses[one])
        for got, whole in zip(alone, (m2, p2, a2, n2), strict=False):
            np.testing.assert_array_equal(got, whole[one])


def test_a_singular_innovation_covariance_takes_the_numpy_update():
    """S = P[:3, :3] + R without an inverse: the kernel flags the row (for which the step hands the
    batch to the numpy update, which raises as np.linalg.inv does)."""
    cfg = tdoa_env.ScenarioConfig()
    mean, cov, fix, fix_cov, misses = _updates(0, b=2)
    cov[1] = 0.0
    fix_cov[1] = 0.0
    *_, singular = _kernel_update(cfg, mean, cov, fix, fix_cov, misses)
    assert singular.tolist() == [False, True]
    with pytest.raises(np.linalg.LinAlgError):
        sim._track_update(cfg, mean, cov, fix, fix_cov, misses)


@pytest.mark.parametrize("name", sorted(n for n, f in tdoa_env.SCENARIO_PRESETS.items() if f().n_emitters == 1))
def test_the_batched_step_draws_are_the_episodes_own(name):
    """draw_steps (the envs' per-step draws) gives what draw_step gives each episode, stacked: the
    same keys, shapes and values, and leaves every generator where draw_step leaves it (every
    preset: those with clock, NLOS, beacon or support draws take the loop)."""
    cfg = tdoa_env.SCENARIO_PRESETS[name]()
    for b in (1, 3):
        mine = [np.random.default_rng([b, i, 5]) for i in range(b)]
        theirs = [np.random.default_rng([b, i, 5]) for i in range(b)]
        for _ in range(3):
            got = sim.draw_steps(cfg, mine)
            want = sim.stack_draws([sim.draw_step(cfg, r) for r in theirs])
            assert sorted(got) == sorted(want)
            for key in want:
                assert got[key].shape == want[key].shape and got[key].dtype == want[key].dtype, key
                np.testing.assert_array_equal(got[key], want[key], err_msg=key)
        assert [r.bit_generator.state for r in mine] == [r.bit_generator.state for r in theirs]


def test_a_row_the_kernel_finds_singular_takes_the_numpy_update_whole(monkeypatch):
    """Where the kernel's LU meets a zero pivot, the step takes numpy's update for the batch (its
    state bit for bit) and the track error of that state, not of the kernel's."""
    cfg = COVERED["paper"]
    state, rngs = _start(cfg, 3, 4)
    draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
    action = np.random.default_rng(1).uniform(-1, 1, (3, cfg.n_uavs, 3))
    finish = _step.finish

    def flagged(*args):
        out = list(finish(*args))
        out[5] = np.array([False, True, False])  # singular
        out[9] = np.full(3, -1.0)  # the kernel's track error, which must not survive
        return tuple(out)

    ref, out_ref = sim.step_state(cfg, state, action, draws, compiled=False)
    monkeypatch.setattr(_step, "finish", flagged)
    got, out = sim.step_state(cfg, state, action, draws, compiled=True)
    for name in ("track_mean", "track_cov", "track_misses"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(out.fix_accepted, out_ref.fix_accepted)
    np.testing.assert_array_equal(out.track_error, out_ref.track_error)


def test_the_compiled_step_keeps_the_misses_dtype():
    cfg = COVERED["paper"]
    state, rngs = _start(cfg, 2, 0)
    draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
    for dtype in (np.int32, np.int16, np.int64):
        mine = state.replace(track_misses=state.track_misses.astype(dtype))
        (s1, _), (s2, _) = _both(cfg, mine, np.zeros((2, cfg.n_uavs, 3)), draws, "best", None)
        assert s1.track_misses.dtype == s2.track_misses.dtype == dtype


def test_the_gate_decides_alike_but_within_rounding_of_it():
    """With the gate set at numpy's own normalised innovation of each row (a legal tracker), the
    two updates may decide either way; every row where they differ lies within the stated
    rounding (TRACK_BOUND eps cond(S)) of the gate, and rows away from it decide alike."""
    base = tdoa_env.ScenarioConfig()
    mean, cov, fix, fix_cov, misses = _updates(11, b=200)
    s = cov[:, :3, :3] + fix_cov
    innov = fix - mean[:, :3]
    nis = np.einsum("bi,bij,bj->b", innov, np.linalg.inv(s), innov)
    kappa = np.linalg.cond(s)
    flips = 0
    for row in range(0, 200, 10):
        for gate, near in ((nis[row], True), (nis[row] * (1 + 1e-3), False)):
            cfg = base.replace(tracker=dataclasses.replace(base.tracker, gate=float(gate)))
            one = slice(row, row + 1)
            _, _, a1, _ = sim._track_update(cfg, mean[one], cov[one], fix[one], fix_cov[one], misses[one])
            _, _, a2, _, _ = _kernel_update(cfg, mean[one], cov[one], fix[one], fix_cov[one], misses[one])
            if a1[0] != a2[0]:
                flips += 1
                assert near and abs(nis[row] - gate) <= TRACK_BOUND * EPS * kappa[row] * nis[row]
    assert flips < 20  # most rows decide alike even at the gate itself


@pytest.mark.parametrize("name", ["paper", "range-noise", "classes", "manoeuvring"])
def test_threads_on_parts_of_the_batch_give_the_same_bits(name):
    """step_state's executor runs the first kernel on parts of the batch in threads: every field
    of every step equals the one-call step's, bit for bit, for each selection (and a batch too
    small to split takes one call)."""
    from concurrent.futures import ThreadPoolExecutor

    cfg = COVERED[name]
    table = sim.subset_table(cfg)
    with ThreadPoolExecutor(2) as pool:
        for k, (selection, b) in enumerate((("best", 40), ("fixed", 33), ("scores", 24), ("best", 9))):
            state, rngs = _start(cfg, b, 20 + k)
            act = np.random.default_rng(k)
            for t in range(4):
                action = act.uniform(-1, 1, (b, cfg.n_uavs, 3))
                scores = act.standard_normal((b, cfg.n_uavs)) if selection == "scores" else None
                draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
                one = sim.step_state(cfg, state, action, draws, selection, scores, table, compiled=True)
                split = sim.step_state(cfg, state, action, draws, selection, scores, table, compiled=True,
                                       executor=pool)
                _assert_same(one[0], split[0], f"{name} {selection} step {t}")
                _assert_same(one[1], split[1], f"{name} {selection} step {t} output")
                state = one[0]


def test_the_vector_env_on_two_threads_flies_the_same_episodes():
    from tdoa_env import TdoaSwarmVectorEnv

    short = COVERED["paper"].replace(duration=900.0)  # 15 steps: the run crosses the autoreset
    runs = []
    for threads in (1, 2):
        env = TdoaSwarmVectorEnv(32, short, compiled=True, threads=threads)
        obs, _ = env.reset(seed=3)
        rng = np.random.default_rng(0)
        trace = [obs.ravel()]
        for _ in range(20):
            obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            trace += [obs.ravel(), reward, trunc.astype(float), info["fix_error_m"], info["track_error_m"]]
        env.close()
        runs.append(np.concatenate(trace))
    np.testing.assert_array_equal(runs[0], runs[1])
    # a copy (pickle, deepcopy) makes its own pool and flies on as the original does; after close
    # the env steps on one thread
    import copy
    import pickle

    env = TdoaSwarmVectorEnv(32, short, compiled=True, threads=2)
    env.reset(seed=5)
    action = np.random.default_rng(1).uniform(-1, 1, env.action_space.shape).astype(np.float32)
    twins = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    assert all(t._pool is not None and t._pool is not env._pool for t in twins)
    steps = [e.step(action)[0] for e in [env, *twins]]
    for got in steps[1:]:
        np.testing.assert_array_equal(got, steps[0])
    for e in [env, *twins]:
        e.close()
    after = env.step(action)[0]  # on one thread now
    assert after.shape == steps[0].shape and env._batch.executor is None
    for bad in (0, 2.5, True, "2"):
        with pytest.raises(ValueError, match="threads"):
            TdoaSwarmVectorEnv(4, short, compiled=True, threads=bad)
    with pytest.raises(ValueError, match="compiled=True"):
        TdoaSwarmVectorEnv(4, short, threads=2)

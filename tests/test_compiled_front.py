"""Issue "Speed": the compiled observations (tdoa_env.envs._compiled, the envs' ``compiled=True``:
the fixed slots, the relative and the local rows) against the numpy features, their reference:
the same bytes on random steps of every preset (sets with support receivers too), on hand-made
degenerate views (ties, NaN and infinite positions among the neighbours) and on arbitrary ones
(Hypothesis), row by row in mixed batches; float32 views take the numpy path."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import tdoa_env
from tdoa_env.core import sim
from tdoa_env.envs.observations import global_features, observe, uav_features

ONE_EMITTER = sorted(n for n, f in tdoa_env.SCENARIO_PRESETS.items() if f().n_emitters == 1 and f().n_uavs <= 40)
SUPPORT = tdoa_env.SCENARIO_PRESETS["paper"]().replace(n_select_max=6, receiver_cost=0.03)


LAYOUTS = ("central", "agent", "relative", "local")


def _same(view, cfg, what):
    for layout in LAYOUTS:
        for truth in (None, view.track_mean[:, :3] + 25.0):
            ref, got = observe(cfg, view, layout, truth), observe(cfg, view, layout, truth, compiled=True)
            assert ref.dtype == got.dtype == np.float32 and ref.shape == got.shape, (what, layout)
            assert ref.tobytes() == got.tobytes(), (what, layout, truth is None)


def _random_views(cfg, b, steps, seed):
    rngs = [np.random.default_rng([seed, i]) for i in range(b)]
    state, _ = sim.reset_state(cfg, sim.stack_draws([sim.draw_reset(cfg, r) for r in rngs]), sim.subset_table(cfg))
    act = np.random.default_rng([seed, 99])
    yield sim.view_of(state)
    for _ in range(steps):
        draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
        state, _ = sim.step_state(cfg, state, act.uniform(-1, 1, (b, cfg.n_uavs, 3)), draws)
        yield sim.view_of(state)


@pytest.mark.parametrize("name", ONE_EMITTER + ["support"])
def test_the_compiled_features_give_numpys_bytes_on_random_steps(name):
    cfg = SUPPORT if name == "support" else tdoa_env.SCENARIO_PRESETS[name]()
    for t, view in enumerate(_random_views(cfg, 3, 8, len(name))):
        _same(view, cfg, f"{name} step {t}")


def _view(cfg, b, rng):
    m = cfg.n_uavs
    cov = rng.standard_normal((b, 6, 6)) * 1e3
    return sim.SwarmView(
        step=rng.integers(0, cfg.n_steps + 1, b), uav_pos=rng.uniform(-3e5, 3e5, (b, m, 3)),
        uav_speed=rng.uniform(0, 300, (b, m)), uav_heading=rng.uniform(-50, 50, (b, m)),
        uav_climb=rng.uniform(-30, 30, (b, m)), track_mean=rng.uniform(-3e5, 3e5, (b, 6)),
        track_cov=cov @ np.swapaxes(cov, -1, -2), selected=np.sort(rng.permutation(m)[:4])[None].repeat(b, 0),
        fixed_set=np.arange(4)[None].repeat(b, 0), fix=rng.uniform(-1e5, 1e5, (b, 3)),
        gdop_estimate=rng.uniform(1, 1e5, b), support=np.full((b, 0), -1))


def test_degenerate_values_give_the_same_bytes():
    """GDOP 0 and inf, NaN, zero and negative track variances, infinite positions: clipped to
    +-10 (NaN to 0) alike."""
    cfg = tdoa_env.SCENARIO_PRESETS["paper"]()
    view = _view(cfg, 6, np.random.default_rng(0))
    cov = view.track_cov.copy()
    cov[0, 0, 0], cov[1, 1, 1], cov[2, 2, 2], cov[3, 0, 0] = np.nan, 0.0, -5.0, np.inf
    pos = view.uav_pos.copy()
    pos[4, 3] = np.inf
    pos[5, 2, 2] = np.nan
    view = dataclasses.replace(view, track_cov=cov, uav_pos=pos, gdop_estimate=np.array([0.0, np.inf, np.nan, 1e-300,
                                                                                         5.0, 1e300]))
    tied = view.uav_pos.copy()
    tied[:, 5:9] = tied[:, 4:5]  # five UAVs in one place: ties among the neighbours, distance 0
    tied[0, 11] = np.nan
    tied[1, 12:] = np.inf
    with np.errstate(invalid="ignore"):  # the numpy features meet inf - inf
        _same(view, cfg, "degenerate")
        _same(dataclasses.replace(view, uav_pos=tied), cfg, "ties")
    u, g = uav_features(cfg, view), global_features(cfg, view)
    assert np.isinf(g[:2, 10]).all() and np.isnan(g[2, 10]) and np.isnan(g[0, 6])  # what the clip then maps
    assert np.isfinite(observe(cfg, view, compiled=True)).all() and np.isnan(u).any()


def test_support_receivers_and_unused_slots_mark_the_members():
    cfg = SUPPORT
    view = _view(cfg, 3, np.random.default_rng(1))
    view = dataclasses.replace(view, selected=np.array([[0, 1, 2, 3]] * 3),
                               support=np.array([[7, 9], [11, -1], [-1, -1]]))
    _same(view, cfg, "support")
    mark = observe(cfg, view, compiled=True)[:, : 8 * cfg.n_uavs].reshape(3, cfg.n_uavs, 8)[..., 7]
    assert mark.sum(-1).tolist() == [6.0, 5.0, 4.0]


def test_a_mixed_batch_gives_each_row_what_it_gives_alone():
    cfg = tdoa_env.SCENARIO_PRESETS["manoeuvring"]()
    view = _view(cfg, 5, np.random.default_rng(2))
    for layout in LAYOUTS:
        whole = observe(cfg, view, layout, compiled=True)
        for i in range(5):
            alone = sim.SwarmView(**{f.name: getattr(view, f.name)[i: i + 1] for f in dataclasses.fields(view)})
            assert observe(cfg, alone, layout, compiled=True).tobytes() == whole[i: i + 1].tobytes(), layout


def test_a_float32_or_empty_view_takes_the_numpy_path():
    cfg = tdoa_env.SCENARIO_PRESETS["paper"]()
    view = _view(cfg, 2, np.random.default_rng(3))
    small = dataclasses.replace(view, uav_pos=view.uav_pos.astype(np.float32))
    for layout in LAYOUTS:
        assert observe(cfg, small, layout, compiled=True).tobytes() == observe(cfg, small, layout).tobytes()
    empty = sim.SwarmView(**{f.name: getattr(view, f.name)[:0] for f in dataclasses.fields(view)})
    assert observe(cfg, empty, compiled=True).shape == (0, 8 * cfg.n_uavs + 11)


finite = st.floats(-1e7, 1e7, allow_nan=False)
wild = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=40, deadline=None)
@given(pos=arrays(np.float64, (2, 8, 3), elements=wild), heading=arrays(np.float64, (2, 8), elements=finite),
       mean=arrays(np.float64, (2, 6), elements=wild), diag=arrays(np.float64, (2, 6), elements=wild),
       gdop=arrays(np.float64, (2,), elements=wild), seed=st.integers(0, 50))
def test_any_view_gives_the_same_bytes(pos, heading, mean, diag, gdop, seed):
    cfg = tdoa_env.SCENARIO_PRESETS["swarm8"]()
    view = _view(cfg, 2, np.random.default_rng(seed))
    cov = view.track_cov.copy()
    cov[:, range(6), range(6)] = diag
    with np.errstate(all="ignore"):
        _same(dataclasses.replace(view, uav_pos=pos, uav_heading=heading, track_mean=mean, track_cov=cov,
                                  gdop_estimate=gdop), cfg, "hypothesis")


@pytest.mark.parametrize(("observation", "kernels"), [("slots", ("central_observation", "slot_features")),
                                                      ("relative", ("relative_rows", "finish")),
                                                      ("local", ("local_rows", "finish"))])
def test_the_compiled_envs_observe_with_the_kernel(monkeypatch, observation, kernels):
    """compiled=True reaches the kernels from the Gymnasium and PettingZoo envs (the central slots
    in one call, the PettingZoo env's agent slots by the features kernel; the rows by theirs and
    then the finish); the default does not."""
    from tdoa_env.envs import _compiled

    calls = []
    for kernel in kernels:
        fn = getattr(_compiled, kernel)
        monkeypatch.setattr(_compiled, kernel, lambda *a, fn=fn, kernel=kernel: calls.append(kernel) or fn(*a))
    cfg = tdoa_env.SCENARIO_PRESETS["paper"]().replace(duration=120.0)
    for compiled in (False, True):
        calls.clear()
        tdoa_env.TdoaSwarmEnv(cfg, compiled=compiled, observation=observation).reset(seed=0)
        tdoa_env.TdoaSwarmParallelEnv(cfg, compiled=compiled, observation=observation).reset(seed=0)
        want = [] if not compiled else ([kernels[0], kernels[1]] if observation == "slots" else list(kernels) * 2)
        assert calls == want, (compiled, calls)


def test_the_registry_names_a_kernel_that_exists():
    from tdoa_env.envs import _compiled
    from tdoa_env.envs.observations import OBSERVATION_SPECS

    named = {spec.kernel for spec in OBSERVATION_SPECS.values()} - {None}
    assert named == {"relative_rows", "local_rows"} and all(hasattr(_compiled, name) for name in named)


def test_near_ties_and_the_comm_range_boundary_give_the_same_bytes():
    """Neighbour distances that differ in the last bit only by the order their squares are
    summed in (the einsum's (0 + 2) + 1 against index order: a kernel that sums otherwise picks
    another neighbour first), and a neighbour at exactly comm_range (heard: <=)."""
    cfg = tdoa_env.SCENARIO_PRESETS["paper"]()
    rng = np.random.default_rng(5)
    pos, found = np.zeros((1, cfg.n_uavs, 3)), 0
    pos[0, :, 0] = np.arange(cfg.n_uavs) * 4e5  # far apart: UAV 0's nearest are the pairs placed below
    while found < 3:
        a, b, c = rng.uniform(1e3, 3e4, 3)
        if (a * a + c * c) + b * b != (a * a + b * b) + c * c:  # the two orders round apart
            pos[0, 1 + 2 * found] = [a, b, c]
            pos[0, 2 + 2 * found] = [a, c, b]
            found += 1
    view = dataclasses.replace(_view(cfg, 1, rng), uav_pos=pos)
    _same(view, cfg, "near ties")
    edge = np.zeros((1, cfg.n_uavs, 3))
    edge[0, :, 0] = np.arange(cfg.n_uavs) * cfg.comm_range  # exactly comm_range apart, all in a line
    edge[0, :, 2] = 5_000.0
    view = dataclasses.replace(view, uav_pos=edge)
    _same(view, cfg, "comm range")
    heard = observe(cfg, view, "local", compiled=True)[0, 1, 16 + 6: 16 + 7 * 2: 7]  # valid flags of UAV 1's first two
    assert heard.tolist() == [1.0, 1.0]


def test_an_index_out_of_the_swarm_raises_in_both_and_a_fractional_step_takes_numpy():
    cfg = tdoa_env.SCENARIO_PRESETS["paper"]()
    view = _view(cfg, 1, np.random.default_rng(6))
    for bad in (np.array([[0, 1, 2, cfg.n_uavs]]), np.array([[0, 1, 2, 10 ** 7]])):
        for layout in LAYOUTS:
            for compiled in (False, True):
                with pytest.raises(IndexError):
                    observe(cfg, dataclasses.replace(view, selected=bad), layout, compiled=compiled)
    wrapped = dataclasses.replace(view, selected=np.array([[0, 1, 2, -1]]))  # numpy's negative index
    _same(wrapped, cfg, "negative index")
    half = dataclasses.replace(view, step=np.array([10.5]))
    for layout in LAYOUTS:
        assert observe(cfg, half, layout, compiled=True).tobytes() == observe(cfg, half, layout).tobytes()


# ------------------------------------------------------------------ the compiled reward terms
def _same_rewards(cfg, out, what):
    from tdoa_env.envs.rewards import rewards

    for reward in ("penalised", "accuracy"):
        ref, got = rewards(cfg, out, reward), rewards(cfg, out, reward, compiled=True)
        for f in dataclasses.fields(ref):
            x, y = getattr(ref, f.name), getattr(got, f.name)
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), (what, reward, f.name)


def _output(gdop, flags):
    b, m = flags.shape[1:]
    return sim.StepOutput(gdop=gdop, gdop_estimate=gdop, fix_error=gdop, track_error=gdop,
                          fix_accepted=np.ones(b, bool), selected=np.tile(np.arange(4), (b, 1)),
                          violations={"separation": flags[0], "comm": flags[1], "no_fly": flags[2]},
                          support=np.zeros((b, 0), dtype=np.intp))


@pytest.mark.parametrize("name", ["paper", "no-fly-wall", "partial", "relay"])
def test_the_compiled_reward_terms_give_numpys_bytes_on_random_steps(name):
    """The accuracy term and the costs of random steps (violations included: the swarm starts
    close, and no-fly-wall's zones are in the way), both rewards, weighted and not."""
    preset = tdoa_env.SCENARIO_PRESETS[name]()
    cfg = preset.replace(min_separation=1_500.0, comm_range=max(preset.comm_range / 8, 2_000.0))  # violated often
    weighted = cfg.replace(penalty_separation=0.3, penalty_comm=1e-7, penalty_no_fly=123.456)
    rngs = [np.random.default_rng([7, i]) for i in range(4)]
    state, out = sim.reset_state(cfg, sim.stack_draws([sim.draw_reset(cfg, r) for r in rngs]), sim.subset_table(cfg))
    act = np.random.default_rng(8)
    seen = 0
    for t in range(12):
        draws = sim.stack_draws([sim.draw_step(cfg, r) for r in rngs])
        state, out = sim.step_state(cfg, state, act.uniform(-1, 1, (4, cfg.n_uavs, 3)), draws, compiled=True)
        seen += sum(int(v.sum()) for v in out.violations.values())
        _same_rewards(cfg, out, f"{name} step {t}")
        _same_rewards(weighted, out, f"{name} weighted step {t}")
    assert seen > 0


@settings(max_examples=60, deadline=None)
@given(gdop=arrays(np.float64, st.integers(1, 6), elements=st.one_of(
           st.floats(min_value=0.0, allow_infinity=True), st.sampled_from([np.nan, -0.0, 1e-300, 5e-324, 1e308]))),
       m=st.integers(1, 40), seed=st.integers(0, 2**31),
       weights=st.tuples(*[st.sampled_from([0.0, 1.0, 0.1, 3.7, 1e6, 1e-9])] * 3))
def test_any_gdop_and_flags_give_the_same_reward_bytes(gdop, m, seed, weights):
    """Any GDOP (0 and -0, NaN, inf, subnormal: each to its term as numpy gives it; a GDOP is never
    negative) and any flags, any weights; every row alone as in the batch."""
    flags = np.random.default_rng(seed).random((3, len(gdop), m)) < 0.3
    cfg = tdoa_env.ScenarioConfig().replace(penalty_separation=weights[0], penalty_comm=weights[1],
                                            penalty_no_fly=weights[2])
    _same_rewards(cfg, _output(gdop, flags), "arbitrary")
    from tdoa_env.envs.rewards import rewards

    whole = rewards(cfg, _output(gdop, flags), compiled=True)
    for b in range(len(gdop)):
        alone = rewards(cfg, _output(gdop[b:b + 1], flags[:, b:b + 1]), compiled=True)
        assert alone.agents.tobytes() == whole.agents[b:b + 1].tobytes()
        assert alone.team.tobytes() == whole.team[b:b + 1].tobytes()


def test_int_weights_and_float32_gdop_take_numpys_path(monkeypatch):
    """An int weight gives numpy's costs an int dtype, a float32 GDOP a float32 term: both take the
    numpy path with ``compiled=True`` (the kernel computes float64), so the dtypes stay numpy's."""
    from tdoa_env.envs import _compiled
    from tdoa_env.envs.rewards import rewards

    flags = np.random.default_rng(0).random((3, 2, 5)) < 0.5
    cfg = tdoa_env.ScenarioConfig().replace(penalty_comm=2)
    _same_rewards(cfg, _output(np.array([3.0, 70.0]), flags), "int weight")
    _same_rewards(tdoa_env.ScenarioConfig(), _output(np.array([3.0, 70.0], np.float32), flags), "float32")
    calls = []
    monkeypatch.setattr(_compiled, "reward_terms", lambda *a: calls.append(1) or (_ for _ in ()).throw(AssertionError))
    rewards(cfg, _output(np.array([3.0, 70.0]), flags), compiled=True)
    assert calls == []


def test_flags_in_another_layout_take_numpys_path():
    """numpy's costs of Fortran-ordered flags keep that order and sum in another; such flags (never
    the step's) take the numpy path, so the bytes stay numpy's."""
    rng = np.random.default_rng(2)
    flags = np.asfortranarray(rng.random((3, 64, 20)) < 0.4)
    cfg = tdoa_env.ScenarioConfig().replace(penalty_separation=0.1, penalty_comm=0.7, penalty_no_fly=0.3)
    out = _output(rng.uniform(1, 1e3, 64), flags)
    out = dataclasses.replace(out, violations={k: np.asfortranarray(v) for k, v in out.violations.items()})
    assert not out.violations["comm"].flags.c_contiguous
    _same_rewards(cfg, out, "fortran flags")
    strided = _output(rng.uniform(1, 1e3, 32), (rng.random((3, 32, 40)) < 0.4)[:, :, ::2])
    _same_rewards(cfg, strided, "strided flags")

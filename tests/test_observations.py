"""The observation registry: every registered layout passes the invariance and mixed-batch
tests it declares, and its space is what the envs and observe give."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_learning import _moved, _view, assert_rows_as_alone

from tdoa_env import ScenarioConfig, TdoaSwarmEnv, TdoaSwarmParallelEnv
from tdoa_env.envs import interface as api

TINY = ScenarioConfig(duration=300.0)
SPECS = list(api.OBSERVATION_SPECS.values())
IDS = [s.name for s in SPECS]


def _rows(spec):
    """Every agent's observation of a view, (B, M, F): the per-agent layout."""
    return lambda cfg, view: api.observe(cfg, view, spec.layout(per_agent=True))


def test_the_registry_is_the_envs_choices():
    assert api.OBSERVATIONS == tuple(api.OBSERVATION_SPECS) == ("slots", "relative", "relative-quality", "local")
    rows = tuple(s.name for s in SPECS if s.rows is not None)
    assert api.LAYOUTS == ("central", "agent") + rows
    for spec in SPECS:
        assert spec.summary and spec.scales and set(spec.scales) <= set(ScenarioConfig.__dataclass_fields__)
        assert spec.invariances <= {"translation", "rotation", "permutation"}


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
def test_mixed_batch_gives_each_row_what_it_gives_alone(spec):
    views = [_view(TINY, s) for s in (1, 2, 3)] + [_view(TINY, 9, steps=0)]
    assert_rows_as_alone(_rows(spec), TINY, views)
    assert_rows_as_alone(lambda c, v: api.observe(c, v, spec.layout(per_agent=False)), TINY, views)


@pytest.mark.parametrize("spec", [s for s in SPECS if {"translation", "rotation"} & s.invariances],
                         ids=[s.name for s in SPECS if {"translation", "rotation"} & s.invariances])
@settings(max_examples=15, deadline=None)
@given(angle=st.floats(-np.pi, np.pi), dx=st.floats(-1e5, 1e5), dy=st.floats(-1e5, 1e5), seed=st.integers(0, 20))
def test_declared_rigid_motions_leave_every_row_unchanged(spec, angle, dx, dy, seed):
    view = _view(TINY, seed)
    a = _rows(spec)(TINY, view)
    turn = angle if "rotation" in spec.invariances else 0.0
    shift = (dx, dy) if "translation" in spec.invariances else (0.0, 0.0)
    # positions ~1e5 m, symlog of differences: 1e-6 is ~1e-3 m
    np.testing.assert_allclose(a, _rows(spec)(TINY, _moved(view, turn, shift)), atol=1e-6)


@pytest.mark.parametrize("spec", [s for s in SPECS if "permutation" in s.invariances],
                         ids=[s.name for s in SPECS if "permutation" in s.invariances])
def test_declared_permutation_moves_the_rows_with_the_uavs(spec):
    view = _view(TINY, 3)
    perm = np.random.default_rng(0).permutation(TINY.n_uavs)
    moved = replace(view, uav_pos=view.uav_pos[:, perm], uav_speed=view.uav_speed[:, perm],
                    uav_heading=view.uav_heading[:, perm], uav_climb=view.uav_climb[:, perm],
                    selected=np.argsort(perm)[view.selected])
    np.testing.assert_allclose(_rows(spec)(TINY, moved), _rows(spec)(TINY, view)[:, perm], atol=1e-12)


@pytest.mark.parametrize("spec", SPECS, ids=IDS)
@pytest.mark.parametrize("m", [5, 12])
def test_the_space_is_what_the_envs_observe_and_size_agnostic_means_it(spec, m):
    cfg = replace(TINY, n_uavs=m)
    env = TdoaSwarmEnv(cfg, observation=spec.name)
    obs, _ = env.reset(seed=0)
    assert env.observation_space == spec.space(cfg, per_agent=False) and env.observation_space.contains(obs)
    par = TdoaSwarmParallelEnv(config=cfg, observation=spec.name)
    pobs, _ = par.reset(seed=0)
    assert par.observation_space("uav_0") == spec.space(cfg, per_agent=True)
    assert pobs["uav_0"].shape == (spec.dim(cfg, False),)
    assert (spec.dim(cfg, False) == spec.dim(TINY, False)) == spec.size_agnostic

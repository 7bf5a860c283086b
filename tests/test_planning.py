"""The one-call planning API: what it returns is what the env does from the same state."""

import numpy as np
import pytest

from baselines import plan
from tdoa_env import ScenarioConfig, TdoaSwarmEnv

CFG = ScenarioConfig(duration=600.0)


@pytest.mark.parametrize("method", ["greedy-gradient", "substitute-safe", "fixed", "screening", "random"])
def test_plan_is_the_step_the_env_takes_from_the_same_state(method):
    from baselines.harness import make_policy

    env = TdoaSwarmEnv(CFG, selection=make_policy(method).selection)
    env.reset(seed=4)
    view = env.swarm_view()
    mean, cov = view.track_mean[0], view.track_cov[0]
    p = plan(method, view.uav_pos[0], emitter=mean[:3], emitter_cov=cov, emitter_velocity=mean[3:],
             scenario=CFG, uav_headings=view.uav_heading[0], seed=4)
    # the harness seeds the policy with (seed, 1), as plan does
    policy = make_policy(method)
    policy.reset(CFG, env.subset_table, np.random.default_rng([4, 1]))
    np.testing.assert_array_equal(policy.act(view)[0], p.action)
    _, _, _, _, info = env.step(p.action)
    after = env.swarm_view()
    np.testing.assert_array_equal(info["selected"], p.selected)
    np.testing.assert_allclose(after.uav_pos[0], p.next_positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(after.uav_heading[0], p.heading, rtol=0, atol=1e-12)
    assert p.gdop_m == pytest.approx(info["gdop_estimate"], rel=1e-12)
    assert p.selection == policy.selection and p.action.shape == (CFG.n_uavs, 4 if p.selection == "action" else 3)


def test_plan_takes_any_swarm_size_velocities_and_refuses_bad_input_by_name():
    rng = np.random.default_rng(0)
    uavs = np.c_[rng.uniform(0, 20e3, 7), rng.uniform(0, 100e3, 7), rng.uniform(500, 10e3, 7)]
    vel = np.c_[np.full(7, 50.0), np.zeros(7), np.full(7, 2.0)]
    p = plan("greedy-gradient", uavs, emitter=(80e3, 20e3, 0.0), emitter_cov=np.diag([4e6, 4e6, 1e6]),
             uav_velocities=vel)
    assert p.next_positions.shape == (7, 3) and p.selected.shape == (4,) and np.isfinite(p.gdop_m)
    assert (np.diff(p.selected) > 0).all()
    # the velocities are the UAVs' speed (50 m/s), heading (+x) and climb rate (2 m/s) the commands change
    from tdoa_env import uav_step

    want = uav_step(ScenarioConfig(n_uavs=7), uavs, np.full(7, 50.0), np.zeros(7), np.full(7, 2.0), p.action)
    for got, exp in zip((p.next_positions, p.speed, p.heading, p.climb), want, strict=True):
        np.testing.assert_allclose(got, exp, rtol=0, atol=1e-9)
    base = dict(method="greedy-gradient", uav_positions=uavs, emitter=(80e3, 20e3, 0.0))
    for change, name in [({"uav_positions": uavs[:, :2]}, "uav_positions"), ({"uav_positions": uavs[:3]}, "n_select"),
                         ({"emitter": (1.0, 2.0)}, "emitter"), ({"emitter_cov": np.eye(4)}, "emitter_cov"),
                         ({"emitter_cov": -np.eye(3)}, "emitter_cov"), ({"emitter_cov": [[1, 2, 0], [0, 1, 0],
                                                                                         [0, 0, 1]]}, "symmetric"),
                         ({"uav_velocities": np.zeros((3, 3))}, "uav_velocities"),
                         ({"uav_headings": [np.nan] * 7}, "uav_headings"), ({"method": "screning"}, "did you mean"),
                         ({"method": "lower-bound"}, "bound"), ({"scenario": "paperr"}, "preset 'paper'"),
                         ({"seed": -1}, "seed"), ({"emitter_cov": np.diag([1.0, 1.0, 0.0])}, "positive definite")]:
        with pytest.raises(ValueError, match=name):
            plan(**{**base, **change})


def test_a_rotated_covariance_is_taken_though_rounding_leaves_it_a_hair_off_symmetric():
    """Found in review: an element-wise symmetry test refused R diag R^T (asymmetry 6e-13)."""
    c, s_ = np.cos(0.3), np.sin(0.3)
    rot = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    cov = rot @ np.diag([1e6, 1e6, 1e6]) @ rot.T
    rng = np.random.default_rng(0)
    uavs = np.c_[rng.uniform(0, 20e3, 6), rng.uniform(0, 100e3, 6), rng.uniform(500, 10e3, 6)]
    p = plan("greedy-gradient", uavs, emitter=(80e3, 20e3, 0.0), emitter_cov=cov)
    assert np.isfinite(p.gdop_m)

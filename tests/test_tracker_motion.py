import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tdoa_env import (
    ScenarioConfig,
    check_action,
    constraint_violations,
    kf_init,
    kf_predict,
    kf_update,
    sample_start,
    uav_step,
    waypoint_position,
)


def test_tracker_follows_constant_velocity_target():
    rng = np.random.default_rng(0)
    dt, r = 60.0, np.diag([200.0**2, 200.0**2, 800.0**2])
    vel = np.array([10.0, -5.0, 0.0])
    truth = np.array([1e4, 2e4, 0.0])
    mean, cov = kf_init(truth + rng.multivariate_normal(np.zeros(3), r), r, 20.0)
    errs, raw = [], []
    for _ in range(100):
        truth = truth + vel * dt
        mean, cov = kf_predict(mean, cov, dt, 0.02)
        z = truth + rng.multivariate_normal(np.zeros(3), r)
        mean, cov, ok, nis = kf_update(mean, cov, z, r, gate=16.27)
        errs.append(np.linalg.norm(mean[:3] - truth))
        raw.append(np.linalg.norm(z - truth))
    assert np.mean(errs[20:]) < 0.6 * np.mean(raw[20:])
    np.testing.assert_allclose(mean[3:], vel, atol=1.5)
    np.testing.assert_allclose(cov, cov.T)


def test_gate_rejects_outliers_and_non_finite_fixes():
    mean, cov = kf_init(np.zeros(3), np.eye(3) * 100.0, 1.0)
    m2, c2, ok, nis = kf_update(mean, cov, np.array([1e5, 0, 0]), np.eye(3) * 100.0, gate=16.27)
    assert not ok and nis > 16.27
    np.testing.assert_array_equal(m2, mean)
    m3, c3, ok, nis = kf_update(mean, cov, np.array([np.inf, 0, 0]), np.eye(3), gate=16.27)
    assert not ok and nis == np.inf and np.isfinite(m3).all()


def test_batched_tracker_matches_single():
    rng = np.random.default_rng(1)
    z = rng.normal(0, 100, (5, 3))
    r = np.broadcast_to(np.eye(3) * 50.0, (5, 3, 3))
    mb, cb = kf_init(z, r, 5.0)
    mb, cb = kf_predict(mb, cb, 10.0, 0.1)
    mb, cb, _, _ = kf_update(mb, cb, z + 10, r)
    for i in range(5):
        m, c = kf_init(z[i], r[i], 5.0)
        m, c = kf_predict(m, c, 10.0, 0.1)
        m, c, _, _ = kf_update(m, c, z[i] + 10, r[i])
        np.testing.assert_allclose(mb[i], m)
        np.testing.assert_allclose(cb[i], c)


CFG = ScenarioConfig()


@settings(deadline=None)
@given(arrays(np.float64, (20, 3), elements=st.floats(-1, 1)), st.integers(0, 2**31))
def test_every_action_is_feasible(action, seed):
    rng = np.random.default_rng(seed)
    pos = np.c_[rng.uniform(0, 2e4, 20), rng.uniform(0, 1e5, 20), rng.uniform(CFG.z_min, CFG.z_max, 20)]
    speed = rng.uniform(CFG.v_min, CFG.v_max, 20)
    heading = rng.uniform(-np.pi, np.pi, 20)
    climb = rng.uniform(-CFG.vz_max, CFG.vz_max, 20)
    p, s, h, c = uav_step(CFG, pos, speed, heading, climb, action)
    assert (s >= CFG.v_min - 1e-12).all() and (s <= CFG.v_max + 1e-12).all()
    assert (np.abs(s - speed) <= CFG.dv_max + 1e-9).all()
    dh = (h - heading + np.pi) % (2 * np.pi) - np.pi
    assert (np.abs(dh) <= CFG.dtheta_max + 1e-9).all()
    assert (np.abs(c) <= CFG.vz_max + 1e-12).all()
    assert (p[:, 2] >= CFG.z_min).all() and (p[:, 2] <= CFG.z_max).all()
    horiz = np.hypot(*(p[:, :2] - pos[:, :2]).T)
    assert (horiz <= CFG.v_max * CFG.dt + 1e-6).all()


def test_altitude_is_clamped_and_climb_zeroed():
    pos = np.array([[0.0, 0.0, CFG.z_max - 10.0]])
    p, s, h, c = uav_step(CFG, pos, np.zeros(1), np.zeros(1), np.array([CFG.vz_max]), np.array([[0, 0, 1.0]]))
    assert p[0, 2] == CFG.z_max and c[0] == 0.0


def test_check_action():
    np.testing.assert_array_equal(check_action(np.full((2, 3), 5.0), (2, 3)), np.ones((2, 3)))
    assert check_action(np.zeros(6), (2, 3)).shape == (2, 3)
    with pytest.raises(ValueError, match="shape"):
        check_action(np.zeros((3, 3)), (2, 3))
    with pytest.raises(ValueError, match="NaN"):
        check_action(np.full((2, 3), np.nan), (2, 3))
    with pytest.raises(ValueError, match="NaN"):
        check_action(np.full((2, 3), np.inf), (2, 3))


def test_waypoint_path_of_the_paper():
    wps = CFG.emitter_waypoints
    np.testing.assert_allclose(waypoint_position(wps, CFG.emitter_speed, 0.0), wps[0])
    length = math.dist(wps[0], wps[1])
    end = waypoint_position(wps, CFG.emitter_speed, length / CFG.emitter_speed + 100.0)
    np.testing.assert_allclose(end, wps[1])
    mid = waypoint_position(wps, CFG.emitter_speed, 0.5 * length / CFG.emitter_speed)
    np.testing.assert_allclose(mid, 0.5 * (np.array(wps[0]) + np.array(wps[1])))
    # 100 min at 50 km/h covers the 82.5 km leg
    assert CFG.emitter_speed * CFG.duration >= length * 0.999
    assert waypoint_position(wps, CFG.emitter_speed, np.zeros((4, 2))).shape == (4, 2, 3)


def test_constraints():
    cfg = ScenarioConfig(no_fly_zones=((0.0, 0.0, 1000.0),))
    pos = np.array([[0.0, 0.0, 5e3], [100.0, 0.0, 5e3], [4e4, 0, 5e3], [4e4, 2e3, 5e3], [2e5, 0, 5e3]])
    v = constraint_violations(cfg, pos)
    np.testing.assert_array_equal(v["separation"], [True, True, False, False, False])
    np.testing.assert_array_equal(v["comm"], [False, False, False, False, True])
    np.testing.assert_array_equal(v["no_fly"], [True, True, False, False, False])


def test_sample_start_respects_area_and_separation():
    rng = np.random.default_rng(0)
    pos, heading = sample_start(CFG, rng)
    x0, x1, y0, y1 = CFG.start_area
    assert pos.shape == (20, 3) and heading.shape == (20,)
    assert ((pos[:, 0] >= x0) & (pos[:, 0] <= x1) & (pos[:, 1] >= y0) & (pos[:, 1] <= y1)).all()
    d = np.hypot(*(pos[:, None, :2] - pos[None, :, :2]).transpose(2, 0, 1))
    assert d[np.triu_indices(20, 1)].min() >= CFG.min_start_separation
    np.testing.assert_array_equal(sample_start(CFG, np.random.default_rng(0))[0], pos)


def test_a_fix_with_infinite_covariance_cannot_start_a_track():
    from tdoa_env import kf_init

    with pytest.raises(ValueError, match="finite"):
        kf_init(np.zeros(3), np.diag([np.inf, 1.0, 1.0]), 20.0)
    with pytest.raises(ValueError, match="speed_std"):
        kf_init(np.zeros(3), np.eye(3), np.inf)

"""Env fuzzing: random scenarios within the documented ranges, random and extreme actions, reset
options at the limits, through every front-end.

Asserted: no exception but a documented ``ValueError`` (only from building a config outside its
ranges, which is skipped), no RuntimeWarning from ``tdoa_env`` (pyproject turns them into
errors), observations and rewards finite and in their spaces, and the numeric info entries
finite, except those documented to be +inf (``gdop`` and ``gdop_estimate`` of a degenerate set,
``fix`` and ``fix_error_m`` where no fix exists), which are never NaN.

The fast suite runs 500 steps; ``make test-slow`` runs >= 20,000 (8 fixed seeds);
``make test-fuzz`` about 12,500 on new seeds every run.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tdoa_env
from tdoa_env import ScenarioConfig, TdoaSwarmEnv, TdoaSwarmVectorEnv

MAY_BE_INF = {"gdop", "gdop_estimate", "fix", "fix_error_m"}


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def random_config(rng: np.random.Generator) -> ScenarioConfig | None:
    """A scenario drawn across the documented ranges (None if the draw is refused: a
    ``ValueError`` naming a field is the documented answer to a bad combination)."""
    n_uavs = int(rng.integers(4, 11))
    n_select = int(rng.integers(4, min(6, n_uavs) + 1))
    z_min = float(rng.choice([0.0, _log_uniform(rng, 1.0, 1e4)]))
    z_max = z_min + _log_uniform(rng, 1.0, 1e5)
    side = _log_uniform(rng, 1e2, 1e6)
    x0, y0 = rng.uniform(-1e6, 1e6, 2)
    dt = _log_uniform(rng, 0.1, 1e4)
    waypoints = tuple(tuple(float(v) for v in rng.uniform(-2e6, 2e6, 3)) for _ in range(int(rng.integers(1, 4))))
    zones = tuple((float(x0 + rng.uniform(0, side)), float(y0 + rng.uniform(0, side)), _log_uniform(rng, 1.0, side))
                  for _ in range(int(rng.integers(0, 3))))
    tracker = {"accel_std": float(rng.choice([0.0, _log_uniform(rng, 1e-3, 1e2)])),
               "init_speed_std": _log_uniform(rng, 1e-2, 1e4),
               "gate": float(rng.choice([math.inf, _log_uniform(rng, 1e-2, 1e3)])),
               "max_misses": int(rng.integers(1, 6))}
    kwargs = dict(
        n_uavs=n_uavs, n_select=n_select, start_area=(float(x0), float(x0 + side), float(y0), float(y0 + side)),
        start_altitude=float(rng.uniform(z_min, z_max)), min_start_separation=float(rng.choice([0.0, side / 50])),
        dt=dt, duration=dt * int(rng.integers(2, 30)), v_max=_log_uniform(rng, 1e-2, 1e3),
        dv_max=_log_uniform(rng, 1e-2, 1e3), dtheta_max=float(rng.uniform(1e-3, 2 * math.pi)),
        vz_max=_log_uniform(rng, 1e-2, 1e3), dvz_max=_log_uniform(rng, 1e-2, 1e3), z_min=z_min, z_max=z_max,
        emitter_waypoints=waypoints, emitter_speed=_log_uniform(rng, 1e-2, 1e3),
        emitter_motion=str(rng.choice(["waypoints", "static", "random"])),
        emitter_turn_std=float(rng.uniform(0, 2 * math.pi)),
        sigma_toa=float(rng.choice([0.0, _log_uniform(rng, 1e-3, 1e6)])),
        sigma_pos=float(rng.choice([0.0, _log_uniform(rng, 1e-3, 1e6)])),
        noise_model=str(rng.choice(["constant", "range"])), noise_reference_range=_log_uniform(rng, 1.0, 1e7),
        noise_range_exponent=float(rng.uniform(0, 4)), min_separation=float(rng.choice([0.0, side / 20])),
        comm_range=_log_uniform(rng, 1.0, 1e7), no_fly_zones=zones, tracker=tracker,
    )
    try:
        return ScenarioConfig(**kwargs)
    except ValueError:
        return None


def random_action(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    kind = rng.integers(5)
    if kind == 0:
        return rng.uniform(-1, 1, shape)
    if kind == 1:
        return rng.choice([-1.0, 1.0], shape)  # bang-bang
    if kind == 2:
        return np.zeros(shape)
    if kind == 3:
        return rng.uniform(-1e6, 1e6, shape)  # clipped
    return np.where(rng.random(shape) < 0.5, -1.0, 1.0) * rng.choice([1.0, 1e300], shape)


def reset_options(rng: np.random.Generator, cfg: ScenarioConfig) -> dict | None:
    """None, or UAV positions at the limits: at z_min / z_max, coincident, or far away."""
    kind = rng.integers(4)
    m = cfg.n_uavs
    if kind == 0:
        return None
    x0, x1, y0, y1 = cfg.start_area
    pos = np.c_[rng.uniform(x0, x1, m), rng.uniform(y0, y1, m), rng.choice([cfg.z_min, cfg.z_max], m)]
    if kind == 2:
        pos[:] = pos[0]  # every UAV on one point
    if kind == 3:
        pos[:, :2] = rng.uniform(-1e8, 1e8, (m, 2))
    return {"uav_positions": pos}


def _check_info(info: dict, where: str) -> None:
    for key, value in info.items():
        if key.startswith("_") or isinstance(value, dict):
            if isinstance(value, dict):
                _check_info(value, f"{where}[{key}]")
            continue
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf":
            continue
        assert not np.isnan(arr).any(), f"{where}: info[{key!r}] holds NaN"
        if key not in MAY_BE_INF:
            assert np.isfinite(arr).all(), f"{where}: info[{key!r}] = {value!r}"


def _check_obs(space, obs, where: str) -> None:
    obs = np.asarray(obs)
    assert np.isfinite(obs).all(), where
    assert space.contains(obs.astype(space.dtype)), where


def fuzz(seed: int, steps: int) -> int:
    """Run about ``steps`` env steps over random scenarios and front-ends; return the count."""
    rng = np.random.default_rng(seed)
    done = 0
    while done < steps:
        cfg = random_config(rng)
        if cfg is None:
            continue
        front = rng.choice(["single", "vector", "parallel", "aec"])
        selection = str(rng.choice(["best", "action", "fixed"]))
        n_steps = min(cfg.n_steps, steps - done)
        where = f"seed {seed}, {front}, {selection}, {cfg!r}"
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            if front == "single":
                env = TdoaSwarmEnv(cfg, selection=selection)
                obs, info = env.reset(seed=int(rng.integers(2**31)), options=reset_options(rng, cfg))
                _check_obs(env.observation_space, obs, where)
                _check_info(info, where)
                for _ in range(n_steps):
                    obs, reward, term, trunc, info = env.step(random_action(rng, env.action_space.shape))
                    _check_obs(env.observation_space, obs, where)
                    assert math.isfinite(reward), where
                    _check_info(info, where)
            elif front == "vector":
                n = int(rng.integers(1, 5))
                env = TdoaSwarmVectorEnv(n, cfg, selection=selection)
                obs, info = env.reset(seed=int(rng.integers(2**31)), options=reset_options(rng, cfg))
                _check_obs(env.observation_space, obs, where)
                for _ in range(n_steps):
                    obs, reward, term, trunc, info = env.step(random_action(rng, env.action_space.shape))
                    _check_obs(env.observation_space, obs, where)
                    assert np.isfinite(reward).all(), where
                    _check_info(info, where)
                done += n_steps * (n - 1)
            elif front == "parallel":
                env = tdoa_env.parallel_env(config=cfg, selection=selection)
                obs, infos = env.reset(seed=int(rng.integers(2**31)), options=reset_options(rng, cfg))
                for _ in range(n_steps):
                    if not env.agents:
                        break
                    actions = {a: random_action(rng, env.action_space(a).shape) for a in env.agents}
                    obs, rewards, terms, truncs, infos = env.step(actions)
                    for a in obs:
                        _check_obs(env.observation_space(a), obs[a], where)
                        assert math.isfinite(rewards[a]), where
                        _check_info(infos[a], where)
            else:
                env = tdoa_env.env(config=cfg, selection=selection)
                env.reset(seed=int(rng.integers(2**31)), options=reset_options(rng, cfg))
                for _ in range(n_steps * cfg.n_uavs):
                    obs, reward, term, trunc, info = env.last()
                    if term or trunc:
                        break
                    _check_obs(env.observation_space(env.agent_selection), obs, where)
                    assert math.isfinite(reward), where
                    _check_info(info, where)
                    env.step(random_action(rng, env.action_space(env.agent_selection).shape))
        done += n_steps
    return done


# Fast suite: a few seeds (5 under the "ci" profile, derandomized); `make test-fuzz` ("fuzz"
# profile) draws 125 new ones each run.
@settings(max_examples=max(1, settings.default.max_examples // 24))
@given(st.integers(0, 2**32 - 1))
def test_fuzz_envs_short(seed):
    assert fuzz(seed=seed, steps=100) >= 100


@pytest.mark.slow
def test_fuzz_envs_long():
    total = sum(fuzz(seed=s, steps=2_500) for s in range(1, 9))
    assert total >= 20_000

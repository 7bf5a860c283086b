"""The scenario's receivers, UAV by UAV: timing std, clock offsets and NLOS links (docs/errors.md).

The simulation (:mod:`~tdoa_env.core.sim`) and :func:`~tdoa_env.core.sim.sigma_toa_for` read a
scenario's measurement errors only through these functions:

- :func:`uav_timing_std`: each UAV's timing std, m (its :class:`~tdoa_env.core.config.ReceiverClass`).
- :func:`since_sync` and :func:`clock_known_std`: what the fusion centre knows of each UAV's
  clock offset at a step, its std as range, m (:func:`~tdoa_env.core.clocks.offset_std`).
- :func:`advance_clocks`: the clocks' true offsets at a step, from draws made beforehand.
- :func:`nlos_bias`: each link's NLOS bias, m, from draws made beforehand;
  :func:`nlos_link_probability` the probability it draws with.

Every UAV has its own clock (a group of one, in the terms of
:func:`~tdoa_env.core.clocks.clock_crlb`), so an offset of known std ``s_i`` is white timing
noise: the bound with the offsets as nuisance parameters is the synchronised one with timing
std ``hypot(sigma_toa_i, s_i)``, and with a beacon (offsets removed by
:func:`~tdoa_env.core.clocks.beacon_correction`) ``hypot(sigma_toa_i, beacon_sigma)``.
``tests/test_env_errors.py`` checks the scenario's bound against ``clock_crlb``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .clocks import ClockModel, advance_clock, offset_std
from .config import ScenarioConfig

__all__ = ["uav_timing_std", "since_sync", "clock_known_std", "advance_clocks", "nlos_bias", "nlos_link_probability",
           "clocks_on", "beacon_on", "nlos_on"]

FloatArray = NDArray[np.float64]


def _groups(cfg: ScenarioConfig) -> list[tuple[ClockModel, NDArray[np.intp]]]:
    """The distinct clock models of the swarm and the UAVs (indices) that carry each."""
    models: dict[ClockModel, list[int]] = {}
    for i, c in enumerate(cfg.uav_classes):
        models.setdefault(c.clock_model, []).append(i)
    return [(m, np.array(idx, dtype=np.intp)) for m, idx in models.items()]


def clocks_on(cfg: ScenarioConfig) -> bool:
    """True when some UAV's clock is not synchronised (without building the classes: the
    simulation asks at every bound)."""
    return not cfg.clocks_synchronised


def beacon_on(cfg: ScenarioConfig) -> bool:
    """True when the fusion centre calibrates with the beacon: there is one and a clock to
    correct (with synchronised clocks the beacon would only add its noise)."""
    return bool(cfg.beacon) and clocks_on(cfg)


def nlos_on(cfg: ScenarioConfig) -> bool:
    """True when some link may be NLOS (``nlos_probability`` or its growth at grazing angles)."""
    return cfg.nlos_probability > 0 or cfg.nlos_elevation_scale > 0


def uav_timing_std(cfg: ScenarioConfig) -> FloatArray:
    """(M,) each UAV's timing std as range, m (at ``noise_reference_range`` with the range noise
    model)."""
    return np.array([c.sigma_toa for c in cfg.uav_classes], dtype=np.float64)


def _syncs(cfg: ScenarioConfig, step: NDArray[np.int64]) -> tuple[NDArray[np.int64], FloatArray]:
    """The syncs since reset by ``step`` (the reset's not counted) and the time since the last,
    s: a sync at every whole multiple of ``sync_interval``, counted with a relative tolerance
    of 1e-9 (``step * dt`` lands a rounding below a multiple: dt 0.7, interval 2.1)."""
    t = np.asarray(step, dtype=np.float64) * cfg.dt
    if cfg.sync_interval <= 0:
        return np.zeros(t.shape, dtype=np.int64), t
    n = np.floor(t / cfg.sync_interval + 1e-9)
    return n.astype(np.int64), np.maximum(t - n * cfg.sync_interval, 0.0)


def since_sync(cfg: ScenarioConfig, step: NDArray[np.int64]) -> FloatArray:
    """(B,) s since the clocks were last synchronised, at ``step`` (B,): at reset and every
    ``sync_interval`` s (0: at reset only)."""
    return _syncs(cfg, step)[1]


def clock_known_std(cfg: ScenarioConfig, step: NDArray[np.int64]) -> FloatArray:
    """(B, M) the std of each UAV's clock offset at ``step`` (B,) as range, m: what the fusion
    centre knows (0 for a synchronised clock)."""
    t = since_sync(cfg, step)
    out = np.zeros(t.shape + (cfg.n_uavs,))
    for model, idx in _groups(cfg):
        out[..., idx] = offset_std(model, t)[..., None]
    return out


def advance_clocks(cfg: ScenarioConfig, state: FloatArray, step: NDArray[np.int64], noise: FloatArray
                   ) -> tuple[FloatArray, FloatArray]:
    """The clocks at ``step``: their offsets as range (B, M), m, and their new state (B, M, 2)
    (offset s, drift s/s), from the state after the previous fix and (B, M, 2) standard normals.

    A clock synchronised since the previous fix (a sync between the two steps; every clock at
    step 0) restarts from zero and runs for the time since the sync."""
    st = np.asarray(step, dtype=np.int64)
    n, t = _syncs(cfg, st)
    synced = (st == 0) | (n > _syncs(cfg, st - 1)[0])
    tau = np.where(synced, t, cfg.dt)[:, None]
    start = np.where(synced[:, None, None], 0.0, state)
    offsets = np.zeros(state.shape[:-1])
    new = np.zeros_like(state)
    for model, idx in _groups(cfg):
        offsets[:, idx], new[:, idx] = advance_clock(model, start[:, idx], tau, noise[:, idx])
    return offsets, new


def nlos_link_probability(cfg: ScenarioConfig, sensors: FloatArray, emitter: FloatArray) -> FloatArray:
    """(..., n) each link's probability of being NLOS, for receivers (..., n, 3) and an emitter
    (..., 3): ``nlos_probability`` grown at grazing angles (``p + (1 - p) exp(-|elevation| /
    nlos_elevation_scale)``, the link's angle to the horizontal, the UAV seen from the emitter:
    above or below it alike)."""
    p = np.full(sensors.shape[:-1], cfg.nlos_probability)
    if cfg.nlos_elevation_scale > 0:
        d = sensors - emitter[..., None, :]
        elevation = np.arctan2(np.abs(d[..., 2]), np.hypot(d[..., 0], d[..., 1]))
        p = p + (1.0 - p) * np.exp(-elevation / cfg.nlos_elevation_scale)
    return p


def nlos_bias(cfg: ScenarioConfig, sensors: FloatArray, emitter: FloatArray, uniform: FloatArray,
              exponential: FloatArray) -> FloatArray:
    """(..., n) each link's NLOS bias, m, for receivers (..., n, 3) and the true emitter (..., 3):
    a link is NLOS where ``uniform`` (..., n) falls below its probability
    (:func:`nlos_link_probability`), and then late by ``nlos_mean_bias * exponential`` (standard
    exponential draws)."""
    p = nlos_link_probability(cfg, sensors, emitter)
    return np.where(uniform < p, cfg.nlos_mean_bias * exponential, 0.0)

"""Noisy TDOA measurements (docs/maths.md section 2).

Each receiver's time of arrival carries independent Gaussian noise of std sigma_toa_i (in metres,
c * sigma_t), so dr = r_0 - r_i has covariance diag(sigma_1..)^2 + sigma_0^2 11^T (for equal
sigmas, sigma^2 (I + 11^T)). Each receiver knows its own position only to an isotropic std
sigma_pos; the fix is computed from the believed positions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import norm

__all__ = ["simulate_tdoa", "tdoa_from_noise"]

FloatArray = NDArray[np.float64]


def tdoa_from_noise(
    sensors: ArrayLike,
    emitter: ArrayLike,
    toa_noise: ArrayLike,
    pos_noise: ArrayLike,
    sigma_toa: ArrayLike,
    sigma_pos: ArrayLike,
    bias: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Deterministic core of :func:`simulate_tdoa` given standard-normal draws.

    Args:
        sensors: (..., n, 3) true receiver positions, m. emitter: (..., 3) true position, m.
        toa_noise: (..., n) standard normals for the arrival times.
        pos_noise: (..., n, 3) standard normals for the receivers' own position errors.
        sigma_toa: scalar or (..., n) timing std, m. sigma_pos: scalar or (..., n), m.
        bias: optional (..., n) range added to each arrival, m: a clock offset
            (:mod:`~tdoa_env.core.clocks`) or an NLOS delay (:mod:`~tdoa_env.core.nlos`).

    Returns:
        ``(dr, believed)``: (..., n - 1) noisy range differences, m, and (..., n, 3) receiver
        positions as the swarm believes them, m.
    """
    s = np.asarray(sensors, dtype=np.float64)
    x = np.asarray(emitter, dtype=np.float64)
    st = np.asarray(sigma_toa, dtype=np.float64)
    sp = np.asarray(sigma_pos, dtype=np.float64)
    if (st < 0).any() or (sp < 0).any() or not (np.isfinite(st).all() and np.isfinite(sp).all()):
        raise ValueError("sigma_toa and sigma_pos must be finite and >= 0")
    r = norm(x[..., None, :] - s) + st * np.asarray(toa_noise)
    if bias is not None:
        r = r + np.asarray(bias, dtype=np.float64)
    believed = s + sp[..., None] * np.asarray(pos_noise) if sp.ndim else s + float(sp) * np.asarray(pos_noise)
    return r[..., :1] - r[..., 1:], believed


def simulate_tdoa(
    sensors: ArrayLike,
    emitter: ArrayLike,
    rng: np.random.Generator,
    sigma_toa: ArrayLike = 50.0,
    sigma_pos: ArrayLike = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Noisy range differences and the receiver positions as the swarm believes them.

    Args:
        sensors: (..., n, 3) true receiver positions, m (n >= 2; sensor 0 is the reference).
        emitter: (..., 3) true emitter position, m.
        rng: the only source of randomness.
        sigma_toa: timing std as range, m: scalar (constant noise) or (..., n) per receiver, for
            instance ``toa_sigma(...)`` for noise that grows with range.
        sigma_pos: own-position std per axis, m, scalar or (..., n).

    Returns:
        ``(dr, believed)`` with shapes (..., n - 1) and (..., n, 3), m.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator")
    s = np.asarray(sensors, dtype=np.float64)
    if s.ndim < 2 or s.shape[-1] != 3 or s.shape[-2] < 2:
        raise ValueError(f"sensors must have shape (..., n, 3) with n >= 2, got {s.shape}")
    x = np.asarray(emitter, dtype=np.float64)
    if x.shape[-1:] != (3,):
        raise ValueError(f"emitter must have shape (..., 3), got {x.shape}")
    if not (np.isfinite(s).all() and np.isfinite(x).all()):
        raise ValueError("sensors and emitter must be finite")
    batch = np.broadcast_shapes(s.shape[:-2], x.shape[:-1])
    n = s.shape[-2]
    toa = rng.standard_normal(batch + (n,))
    pos = rng.standard_normal(batch + (n, 3))
    return tdoa_from_noise(s, x, toa, pos, sigma_toa, sigma_pos)

"""Constant-velocity Kalman tracker of the emitter, fed by TDOA fixes with their CRLB covariance.

State (..., 6) = (x, y, z, vx, vy, vz) in m and m/s; covariance (..., 6, 6). Process noise is
the discrete white-noise-acceleration model with acceleration std ``accel_std`` (m/s^2).
Fixes are gated on the normalised innovation squared; a track that misses ``max_misses`` fixes in
a row restarts from the next fix (see :class:`~tdoa_env.core.config.TrackerConfig`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["cv_process_noise", "kf_init", "kf_predict", "kf_update"]

FloatArray = NDArray[np.float64]


def cv_process_noise(dt: float, accel_std: float) -> FloatArray:
    """(6, 6) discrete white-noise-acceleration process covariance over dt (m^2, m^2/s, m^2/s^2)."""
    q = np.zeros((6, 6))
    e = np.eye(3)
    q[:3, :3] = 0.25 * dt**4 * e
    q[:3, 3:] = q[3:, :3] = 0.5 * dt**3 * e
    q[3:, 3:] = dt**2 * e
    return q * accel_std**2


def kf_init(fix: ArrayLike, fix_cov: ArrayLike, speed_std: float) -> tuple[FloatArray, FloatArray]:
    """Track start from a fix: position = fix, velocity 0 with std ``speed_std`` per axis.

    Args:
        fix: (..., 3) m. fix_cov: (..., 3, 3) m^2. speed_std: m/s.

    Returns:
        mean (..., 6), cov (..., 6, 6).
    """
    z = np.asarray(fix, dtype=np.float64)
    r = np.asarray(fix_cov, dtype=np.float64)
    if not (np.isfinite(z).all() and np.isfinite(r).all()):
        raise ValueError("kf_init: fix and fix_cov must be finite (a fix with an infinite CRLB cannot start a track)")
    if not (np.isfinite(speed_std) and speed_std > 0):
        raise ValueError(f"kf_init: speed_std must be finite and > 0, got {speed_std!r}")
    mean = np.concatenate([z, np.zeros_like(z)], -1)
    cov = np.zeros(z.shape[:-1] + (6, 6))
    cov[..., :3, :3] = r
    cov[..., 3:, 3:] = speed_std**2 * np.eye(3)
    return mean, cov


def kf_predict(mean: ArrayLike, cov: ArrayLike, dt: float, accel_std: float) -> tuple[FloatArray, FloatArray]:
    """Predict (..., 6), (..., 6, 6) dt seconds ahead."""
    m = np.array(mean, dtype=np.float64)
    m[..., :3] += dt * m[..., 3:]
    # F P F^T for F = [[I, dt I], [0, I]], blockwise.
    p = np.array(cov, dtype=np.float64)
    p[..., :3, :] += dt * p[..., 3:, :]
    p[..., :, :3] += dt * p[..., :, 3:]
    return m, p + cv_process_noise(dt, accel_std)


def kf_update(
    mean: ArrayLike, cov: ArrayLike, fix: ArrayLike, fix_cov: ArrayLike, gate: float = np.inf
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray]:
    """Update with a position fix (Joseph form).

    Args:
        mean: (..., 6), cov: (..., 6, 6) predicted track. fix: (..., 3) m, fix_cov: (..., 3, 3) m^2.
        gate: reject fixes whose normalised innovation squared exceeds it. Non-finite fixes or
            covariances are always rejected.

    Returns:
        ``(mean, cov, accepted, nis)``; rejected rows keep the prediction; nis is +inf for
        non-finite fixes.
    """
    m = np.asarray(mean, dtype=np.float64)
    p = np.asarray(cov, dtype=np.float64)
    z = np.asarray(fix, dtype=np.float64)
    r = np.asarray(fix_cov, dtype=np.float64)
    finite = np.isfinite(z).all(-1) & np.isfinite(r).all((-1, -2))
    every = bool(finite.all())  # the common case: no row to mask (the same values, fewer calls)
    z_safe = z if every else np.where(finite[..., None], z, m[..., :3])
    r_safe = r if every else np.where(finite[..., None, None], r, np.eye(3))
    innov = z_safe - m[..., :3]
    s = p[..., :3, :3] + r_safe
    s_inv = np.linalg.inv(s)
    nis = np.einsum("...i,...ij,...j->...", innov, s_inv, innov)
    accepted = finite & (nis <= gate)
    k = p[..., :, :3] @ s_inv  # (..., 6, 3)
    new_m = m + np.einsum("...ij,...j->...i", k, innov)
    ikh = np.zeros(p.shape)
    ikh.reshape(-1, 36)[:, ::7] = 1.0  # the identity in every row
    ikh[..., :, :3] -= k
    new_p = ikh @ p @ np.swapaxes(ikh, -1, -2) + k @ r_safe @ np.swapaxes(k, -1, -2)
    new_p = 0.5 * (new_p + np.swapaxes(new_p, -1, -2))
    if accepted.all():
        return new_m, new_p, accepted, nis
    out_m = np.where(accepted[..., None], new_m, m)
    out_p = np.where(accepted[..., None, None], new_p, p)
    return out_m, out_p, accepted, np.where(finite, nis, np.inf)

"""The compiled (numba) form of the fixed-slot observation's features: :func:`slot_features`
gives :func:`~tdoa_env.envs.observations.uav_features` and
:func:`~tdoa_env.envs.observations.global_features` of B episodes in one call instead of ~40
numpy calls (the envs' ``compiled=True``; loaded on first use).

The numpy functions are the definition and stay the reference: this is their arithmetic in
loops, operation for operation (the same divisions, the same ``2 (z - z_min) / (z_max - z_min)
- 1``, NaN kept by the maximum as ``np.maximum`` keeps it), so on this numpy and numba the two
give the same bits (``tests/test_compiled_front.py``; ``cos``, ``sin``, ``sqrt`` and ``log10``
are the C library's in both here; a numpy whose SIMD loops round otherwise would move the last
bit, and the test would say so).
"""

from __future__ import annotations

import numpy as np

from ..core._rank import njit

__all__ = ["slot_features"]


@njit(inline="always")
def _maximum(a: float, b: float) -> float:
    """``np.maximum`` of two floats: NaN if ``a`` is NaN (b is a constant here)."""
    return a if (a >= b or a != a) else b


@njit()
def slot_features(pos, speed, heading, climb, step, mean, cov, gdop_est, selected, support, par):
    """(B, M, 8) and (B, 11): :func:`~tdoa_env.envs.observations.uav_features` and
    :func:`~tdoa_env.envs.observations.global_features` of B episodes.

    Args: pos (B, M, 3) m; speed, heading, climb (B, M) m/s, rad, m/s; step (B,) int;
    mean (B, 6) and cov (B, 6, 6) the track; gdop_est (B,) m; selected (B, k) and support
    (B, E; -1 pads) the receivers that measured; par (10,) the scenario's scalars in the order
    of ``observations._slot_params``: length_scale, z_min, z_max, v_max, vz_max, start centre
    x and y, max(emitter_speed, v_max), sigma_eff, n_steps.
    """
    b, m = speed.shape
    scale, z_min, z_max, v_max, vz_max = par[0], par[1], par[2], par[3], par[4]
    cx, cy, vel_scale, sigma, n_steps = par[5], par[6], par[7], par[8], par[9]
    z_range = z_max - z_min
    u = np.empty((b, m, 8))
    g = np.empty((b, 11))
    for i in range(b):
        for j in range(m):
            u[i, j, 0] = (pos[i, j, 0] - mean[i, 0]) / scale
            u[i, j, 1] = (pos[i, j, 1] - mean[i, 1]) / scale
            u[i, j, 2] = (2.0 * (pos[i, j, 2] - z_min) / z_range) - 1.0
            u[i, j, 3] = speed[i, j] / v_max
            u[i, j, 4] = np.cos(heading[i, j])
            u[i, j, 5] = np.sin(heading[i, j])
            u[i, j, 6] = climb[i, j] / vz_max
            u[i, j, 7] = 0.0
        for j in range(selected.shape[1]):
            u[i, selected[i, j], 7] = 1.0
        for j in range(support.shape[1]):  # an unused slot (-1) marks the reference again
            u[i, support[i, j] if support[i, j] >= 0 else selected[i, 0], 7] = 1.0
        g[i, 0] = (mean[i, 0] - cx) / scale
        g[i, 1] = (mean[i, 1] - cy) / scale
        g[i, 2] = mean[i, 2] / scale
        for a in range(3):
            g[i, 3 + a] = mean[i, 3 + a] / vel_scale
            g[i, 6 + a] = np.log10(np.sqrt(_maximum(cov[i, a, a], 1e-12)) / sigma) / 4.0
        g[i, 9] = step[i] / n_steps
        g[i, 10] = np.log10(gdop_est[i] / sigma) / 4.0
    return u, g

"""Non-line-of-sight (NLOS) outliers and a robust fix.

A link whose direct path is blocked delivers the signal late, by a reflection: its time of arrival
carries a positive bias, here exponentially distributed with a given mean on a fraction of the
links (the common model of the NLOS literature, e.g. 15% of links). :func:`draw_nlos_bias` draws
it; the biased range is ``|x - s_i| + bias_i``.

:func:`locate_robust` is a consensus search beside :func:`~tdoa_env.core.locate.locate`: every set
of 4 receivers gives a candidate fix; each candidate scores the receivers whose arrival times it
explains within ``threshold`` sigma (the emission time taken as the median of what the
receivers imply, so a biased reference is found as any other); each candidate's consensus is
refitted and scored again; the refit explaining the most (between equals, the one nearest the
prior, else the ground, as :func:`locate` chooses its roots) names the inliers, and the fix is :func:`locate`'s on them
(an outlier's std raised so that it no longer weighs). Where every receiver is an inlier the fix
is :func:`locate`'s on the data as given, bit for bit.

What 4 receivers cannot do: with n = 4 any data fits some position exactly (3 range differences,
3 unknowns), so an outlier is undetectable and the ordinary fix is returned with every receiver
an inlier. With n = 5 one outlier can be detected; in general a consensus of n - k receivers
needs n - k >= 5 to tell a wrong candidate from a right one.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import norm, real_array
from .locate import locate

__all__ = ["draw_nlos_bias", "locate_robust", "OUTLIER_SIGMA_FACTOR"]

FloatArray = NDArray[np.float64]

OUTLIER_SIGMA_FACTOR = 1e4
"""An outlier's range std is multiplied by this in the final fix: it then weighs 1e-8 of an
inlier, and the fix is the inliers' alone to that precision."""


def draw_nlos_bias(shape: tuple[int, ...], probability: float, mean_bias: float, rng: np.random.Generator
                   ) -> FloatArray:
    """NLOS range biases, m, of ``shape`` links: each link is NLOS with ``probability`` (in [0, 1])
    and then late by an exponential bias of mean ``mean_bias`` (m, >= 0); others are 0. Draws
    ``shape`` uniforms, then ``shape`` exponentials, from ``rng`` (none at probability 0)."""
    if isinstance(probability, bool) or not isinstance(probability, (int, float)) or not 0.0 <= probability <= 1.0:
        raise ValueError(f"probability must be in [0, 1], got {probability!r}")
    if isinstance(mean_bias, bool) or not isinstance(mean_bias, (int, float)) or not 0.0 <= mean_bias < np.inf:
        raise ValueError(f"mean_bias must be a finite number >= 0, m, got {mean_bias!r}")
    if probability == 0.0 or mean_bias == 0.0:
        return np.zeros(shape)
    blocked = rng.random(shape) < probability
    return np.where(blocked, rng.exponential(mean_bias, shape), 0.0)


def locate_robust(
    sensors: ArrayLike,
    range_differences: ArrayLike,
    prior: ArrayLike | None = None,
    sigma: ArrayLike | None = None,
    threshold: float = 4.0,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """A fix that survives NLOS outliers (see the module doc for the method and its limits).

    Args:
        sensors, range_differences, prior, sigma: as :func:`~tdoa_env.core.locate.locate`
            ((..., n, 3) m; (..., n - 1) ``dr_i = r_0 - r_i``, m; (..., 3) m; (..., n) m, 1 m
            when omitted).
        threshold: a receiver is an inlier of a candidate when its arrival time is explained
            within ``threshold`` of its std (> 0).

    Returns:
        ``(fix, inliers)``: (..., 3) m (+inf where no fix exists, as :func:`locate`), and (..., n)
        bool, the receivers the fix rests on.
    """
    s = real_array("sensors", sensors)
    dr = real_array("range_differences", range_differences)
    if s.ndim < 2 or s.shape[-1] != 3 or s.shape[-2] < 4:
        raise ValueError(f"sensors must have shape (..., n, 3) with n >= 4, got {s.shape}")
    if not (isinstance(threshold, (int, float)) and not isinstance(threshold, bool) and 0 < threshold < np.inf):
        raise ValueError(f"threshold must be a finite number > 0, got {threshold!r}")
    n = s.shape[-2]
    if dr.shape[-1:] != (n - 1,):
        raise ValueError(f"range_differences must have shape (..., {n - 1}), got {dr.shape}")
    sig = np.ones(s.shape[:-1]) if sigma is None else np.broadcast_to(real_array("sigma", sigma), s.shape[:-1])
    plain = locate(s, dr, prior, sig)  # also every check of the arguments
    batch = np.broadcast_shapes(s.shape[:-2], dr.shape[:-1], sig.shape[:-1])
    if n == 4:
        return plain, np.ones(batch + (n,), dtype=bool)
    s = np.broadcast_to(s, batch + (n, 3))
    sig = np.broadcast_to(sig, batch + (n,))
    # pseudo arrival times: t_i = r_i - r_0 (plus noise and biases), t_0 = 0
    t = np.concatenate([np.zeros(batch + (1,)), -np.broadcast_to(dr, batch + (n - 1,))], axis=-1)
    subsets = np.array(list(combinations(range(n), 4)))  # (C, 4), its first the subset's reference
    ss = s[..., subsets, :]  # (..., C, 4, 3)
    ts = t[..., subsets]  # (..., C, 4)
    cand = locate(ss, ts[..., :1] - ts[..., 1:], None if prior is None else np.asarray(prior)[..., None, :],
                  sig[..., subsets])  # (..., C, 3)
    inl, _, _ = _score(cand, s, t, sig, threshold)
    # each candidate's consensus refitted (an outlier's std raised) and scored again: a minimal
    # fit through an outlier can explain as many receivers as the right one, its refit cannot
    c = len(subsets)
    refit = locate(np.broadcast_to(s[..., None, :, :], batch + (c, n, 3)),
                   np.broadcast_to(np.broadcast_to(dr, batch + (n - 1,))[..., None, :], batch + (c, n - 1)),
                   None if prior is None else np.asarray(prior)[..., None, :],
                   np.where(inl, sig[..., None, :], sig[..., None, :] * OUTLIER_SIGMA_FACTOR))
    inl, count, _ = _score(refit, s, t, sig, threshold)
    finite = np.isfinite(refit).all(axis=-1)
    # The most inliers first; between consensuses of one size, as locate chooses between roots:
    # the fix nearest the prior, else nearest the ground plane z = 0 (a fit through an outlier
    # and the mirror image of the geometry can explain as many receivers, and fit them better)
    if prior is None:
        near = np.abs(np.where(finite, refit[..., 2], np.inf))
    else:
        near = np.linalg.norm(np.where(finite[..., None], refit - np.asarray(prior)[..., None, :], np.inf), axis=-1)
    near = np.where(finite, near, 0.0)
    key = -count + near / (1.0 + near.max(axis=-1, keepdims=True, initial=0.0))
    best = np.argmin(np.where(finite, key, np.inf), axis=-1)
    inliers = np.take_along_axis(inl, best[..., None, None], axis=-2)[..., 0, :]
    enough = inliers.sum(-1) >= 4
    inliers = np.where(enough[..., None], inliers, True)
    everyone = inliers.all(axis=-1)
    weighted = np.where(inliers, sig, sig * OUTLIER_SIGMA_FACTOR)
    fix = locate(s, np.broadcast_to(dr, batch + (n - 1,)), prior, weighted)
    return np.where(everyone[..., None], plain, fix), inliers


def _score(cand: FloatArray, s: FloatArray, t: FloatArray, sig: FloatArray, threshold: float
           ) -> tuple[NDArray[np.bool_], NDArray[np.int64], FloatArray]:
    """Per candidate fix (..., C, 3): the receivers whose arrival time it explains within
    ``threshold`` std (the emission time the median of what they imply), their count and their
    summed squared normalised residual. A non-finite candidate explains none."""
    finite = np.isfinite(cand).all(axis=-1)
    r = norm(np.where(finite[..., None], cand, 0.0)[..., None, :] - s[..., None, :, :])  # (..., C, n)
    implied = t[..., None, :] - r  # each receiver's emission time under the candidate
    tau = np.median(implied, axis=-1, keepdims=True)
    z = np.abs(implied - tau) / sig[..., None, :]
    inl = (z < threshold) & finite[..., None]
    return inl, inl.sum(-1), np.where(inl, z * z, 0.0).sum(-1)

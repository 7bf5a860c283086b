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
prior, else the ground, as :func:`locate` chooses its roots) names the inliers, and the fix is
:func:`locate`'s on them alone (the outliers dropped, the first inlier the reference; rows are
solved in groups of one inlier pattern, :func:`on_inliers`). Where every receiver is an inlier
the fix is :func:`locate`'s on the data as given, bit for bit. With ``altitude`` (a ground
emitter) every candidate and refit is the altitude-constrained one too.

What it cannot do: with n = 4 any data fits some position exactly (3 range differences, 3
unknowns), so an outlier is undetectable and the ordinary fix is returned with every receiver an
inlier. With n = 5 every set of 4 fits its own receivers exactly, so every consensus has 4 and
the tie-break alone decides: right for a ground emitter without a prior most of the time, for an
aerial one only with a prior. In general k outliers need n - k >= 5 clean receivers to be
outvoted, and a bias that the geometry can absorb is consistent with every receiver.

Cost: C(n, 4) candidates and as many refits per row (70 of each at n = 8: 10-20 ms and about
0.3 MB per row here), so large batches are best passed in chunks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import is_real, norm, real_array, std_array
from .locate import locate, unchecked_locate

__all__ = ["draw_nlos_bias", "locate_robust", "on_inliers"]

FloatArray = NDArray[np.float64]


def draw_nlos_bias(shape: tuple[int, ...], probability: float, mean_bias: float, rng: np.random.Generator
                   ) -> FloatArray:
    """NLOS range biases, m, of ``shape`` links: each link is NLOS with ``probability`` (in [0, 1])
    and then late by an exponential bias of mean ``mean_bias`` (m, >= 0); others are 0. Draws
    ``shape`` uniforms, then ``shape`` exponentials, from ``rng`` (none at probability 0)."""
    if not is_real(probability) or not 0.0 <= float(probability) <= 1.0:
        raise ValueError(f"probability must be in [0, 1], got {probability!r}")
    if not is_real(mean_bias) or not 0.0 <= float(mean_bias) < np.inf:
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
    altitude: ArrayLike | None = None,
    sigma_altitude: ArrayLike | None = None,
    max_subsets: int | None = None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """A fix that survives NLOS outliers (see the module doc for the method and its limits).

    Args:
        sensors, range_differences, prior, sigma: as :func:`~tdoa_env.core.locate.locate`
            ((..., n, 3) m; (..., n - 1) ``dr_i = r_0 - r_i``, m; (..., 3) m; (..., n) m, 1 m
            when omitted).
        threshold: a receiver is an inlier of a candidate when its arrival time is explained
            within ``threshold`` of its std (> 0).
        altitude, sigma_altitude: as :func:`~tdoa_env.core.locate.locate` (a ground emitter):
            every candidate, refit and the final fix are the altitude-constrained ones (a set
            of 4 far from the emitter fits its 3-D position poorly; on the surface, with one
            equation to spare, well).
        max_subsets: at most this many candidate sets of 4 (an int >= 1; None: all C(n, 4)).
            Beyond it a fixed sample of the sets is searched (drawn once by a generator of seed
            0 inside the call, so the fix is a function of its arguments), as RANSAC does: with
            a fraction e of outliers a set is clean with probability (1 - e)^4 (0.52 at 15%).

    Returns:
        ``(fix, inliers)``: (..., 3) m (+inf where no fix exists, as :func:`locate`), and (..., n)
        bool, the receivers the fix rests on.
    """
    s = real_array("sensors", sensors)
    dr = real_array("range_differences", range_differences)
    if s.ndim < 2 or s.shape[-1] != 3 or s.shape[-2] < 4:
        raise ValueError(f"sensors must have shape (..., n, 3) with n >= 4, got {s.shape}")
    if not is_real(threshold) or not 0 < float(threshold) < np.inf:
        raise ValueError(f"threshold must be a finite number > 0, got {threshold!r}")
    n = s.shape[-2]
    if dr.shape[-1:] != (n - 1,):
        raise ValueError(f"range_differences must have shape (..., {n - 1}), got {dr.shape}")
    if max_subsets is not None and (not isinstance(max_subsets, (int, np.integer)) or isinstance(max_subsets, bool)
                                    or max_subsets < 1):
        raise ValueError(f"max_subsets must be an int >= 1 or None, got {max_subsets!r}")
    # every check of the arguments, and the fix on all of them
    plain = locate(s, dr, prior, sigma, altitude, sigma_altitude)
    batch = plain.shape[:-1]
    sig = np.broadcast_to(np.ones(()) if sigma is None else std_array("sigma", sigma, positive=True), batch + (n,))
    if n == 4:
        return plain, np.ones(batch + (n,), dtype=bool)
    pr = None if prior is None else np.broadcast_to(real_array("prior", prior), batch + (3,))
    s = np.broadcast_to(s, batch + (n, 3))
    # pseudo arrival times: t_i = r_i - r_0 (plus noise and biases), t_0 = 0
    t = np.concatenate([np.zeros(batch + (1,)), -np.broadcast_to(dr, batch + (n - 1,))], axis=-1)
    subsets = np.array(list(combinations(range(n), 4)))  # (C, 4), its first the subset's reference
    if max_subsets is not None and len(subsets) > max_subsets:
        subsets = subsets[np.sort(np.random.default_rng(0).choice(len(subsets), int(max_subsets), replace=False))]
    alt = None
    if altitude is not None:
        alt = (np.broadcast_to(real_array("altitude", altitude), batch),
               np.broadcast_to(real_array("sigma_altitude", sigma_altitude), batch))
    c = len(subsets)
    alt_c = None if alt is None else tuple(np.broadcast_to(a[..., None], batch + (c,)) for a in alt)
    cand = locate(s[..., subsets, :], t[..., subsets[:, :1]] - t[..., subsets[:, 1:]],
                  None if pr is None else pr[..., None, :], sig[..., subsets],
                  *(alt_c if alt_c is not None else ()))  # (..., C, 3)
    first, first_count = _score(cand, s, t, sig, threshold)
    # each candidate's consensus refitted on its inliers and scored again: a minimal fit through
    # an outlier can explain as many receivers as the right one, its refit cannot
    refit = _fit(np.broadcast_to(s[..., None, :, :], batch + (c, n, 3)),
                 np.broadcast_to(t[..., None, :], batch + (c, n)), np.broadcast_to(sig[..., None, :], batch + (c, n)),
                 first, None if pr is None else pr[..., None, :], alt_c)
    inl, count = _score(refit, s, t, sig, threshold)
    worse = count < first_count  # a refit that explains fewer keeps its first consensus
    inl = np.where(worse[..., None], first, inl)
    count = np.where(worse, first_count, count)
    fits = np.where(worse[..., None], cand, refit)
    finite = np.isfinite(fits).all(axis=-1)
    # The most inliers first; between consensuses of one size, as locate chooses between roots:
    # the fix nearest the prior, else nearest the ground plane z = 0 (a fit through an outlier
    # and the mirror image of the geometry can explain as many receivers, and fit them better)
    if pr is None:
        near = np.abs(np.where(finite, fits[..., 2], 0.0))
    else:
        near = np.linalg.norm(np.where(finite[..., None], fits - pr[..., None, :], 0.0), axis=-1)
    key = -count + near / (1.0 + near.max(axis=-1, keepdims=True, initial=0.0))
    best = np.argmin(np.where(finite & (count >= 4), key, np.inf), axis=-1)
    inliers = np.take_along_axis(inl, best[..., None, None], axis=-2)[..., 0, :]
    none = ~(finite & (count >= 4)).any(axis=-1)  # no consensus of 4: the plain fix, on everyone
    inliers = np.where(none[..., None], True, inliers)
    everyone = inliers.all(axis=-1)
    fix = _fit(s, t, sig, inliers, pr, alt)
    return np.where(everyone[..., None], plain, fix), inliers


def on_inliers(inliers: NDArray[np.bool_], fn: Callable[..., FloatArray], receivers: Sequence[ArrayLike],
               rows: Sequence[ArrayLike | None] = ()) -> FloatArray:
    """``fn`` evaluated on each row's inlier receivers alone, batched by inlier pattern.

    Args:
        inliers: (..., n) bool. fn: called once per pattern with at least 4 inliers as
            ``fn(*receivers, *rows)``, each argument the pattern's rows (R, ...) and, for
            ``receivers``, their inlier columns in order (the first inlier first).
        receivers: arrays (..., n, ...) per receiver, their leading axes those of ``inliers``.
        rows: arrays (..., ...) per row, their leading axes those of ``inliers``, or None
            (passed as None).

    Returns:
        (...) + the result's trailing shape: the results, +inf for rows with fewer than 4 inliers.
    """
    batch, n = inliers.shape[:-1], inliers.shape[-1]
    flat = inliers.reshape(-1, n)
    per = [np.asarray(a).reshape((-1,) + np.shape(a)[len(batch):]) for a in receivers]
    row_args = [None if a is None else np.asarray(a).reshape((-1,) + np.shape(a)[len(batch):]) for a in rows]
    patterns, inverse = np.unique(flat, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    out: FloatArray | None = None
    for j, pattern in enumerate(patterns):
        if pattern.sum() < 4:
            continue
        idx = np.flatnonzero(inverse == j)
        cols = np.flatnonzero(pattern)
        value = fn(*[a[idx][:, cols] for a in per], *[None if a is None else a[idx] for a in row_args])
        if out is None:
            out = np.full((len(flat),) + value.shape[1:], np.inf)
        out[idx] = value
    if out is None:
        raise ValueError("on_inliers: no row has 4 inliers")
    return out.reshape(batch + out.shape[1:])


def _fit(s: FloatArray, t: FloatArray, sig: FloatArray, inliers: NDArray[np.bool_], prior: FloatArray | None,
         altitude: tuple[FloatArray, ...] | None = None) -> FloatArray:
    """:func:`locate`'s fix on the ``inliers`` (..., n) alone, of pseudo arrival times ``t``
    (..., n) (the first inlier the reference); +inf for rows with fewer than 4 inliers."""
    if not (inliers.sum(-1) >= 4).any():
        return np.full(inliers.shape[:-1] + (3,), np.inf)

    def solve(ss: FloatArray, tt: FloatArray, ww: FloatArray, pr: FloatArray | None, alt: FloatArray | None,
              salt: FloatArray | None) -> FloatArray:
        return unchecked_locate(ss, tt[:, :1] - tt[:, 1:], pr, ww, alt, salt)

    batch, n = inliers.shape[:-1], inliers.shape[-1]
    alt = (None, None) if altitude is None else tuple(np.broadcast_to(a, batch) for a in altitude)
    return on_inliers(inliers, solve, [np.broadcast_to(s, batch + (n, 3)), np.broadcast_to(t, batch + (n,)),
                                       np.broadcast_to(sig, batch + (n,))],
                      [None if prior is None else np.broadcast_to(prior, batch + (3,)), alt[0], alt[1]])


def _score(cand: FloatArray, s: FloatArray, t: FloatArray, sig: FloatArray, threshold: float
           ) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """Per candidate fix (..., C, 3): the receivers whose arrival time it explains within
    ``threshold`` std (the emission time the median of what they imply) and their count. A
    non-finite candidate explains none."""
    finite = np.isfinite(cand).all(axis=-1)
    r = norm(np.where(finite[..., None], cand, 0.0)[..., None, :] - s[..., None, :, :])  # (..., C, n)
    implied = t[..., None, :] - r  # each receiver's emission time under the candidate
    tau = np.median(implied, axis=-1, keepdims=True)
    z = np.abs(implied - tau) / sig[..., None, :]
    inl = (z < threshold) & finite[..., None]
    return inl, inl.sum(-1)

"""What a receiver beyond the first four is worth: the set size chosen per step (docs/errors.md).

More receivers never raise the GDOP, so without a price the largest set always wins. Two things
set the price (``ScenarioConfig.n_select_max``, ``receiver_cost``):

- **the outliers a set can survive.** With the robust locator
  (:func:`~tdoa_env.core.nlos.locate_robust`) ``t`` NLOS links are outvoted when enough clean
  receivers remain that their candidates are checked by one more equation than they have
  unknowns: 5 clean receivers for an aerial emitter, 4 with the ground constraint (the altitude
  is the fourth equation of a set of 4). :func:`tolerated_outliers` is ``n - 5``, or ``n - 4``
  with the constraint, for ``n >= 5``, and 0 at ``n = 4`` (where ``locate_robust`` returns the
  ordinary fix). The ordinary locator tolerates none. A set fails when
  more of its links are NLOS than it tolerates: :func:`failure_probability`, the tail of the
  Poisson-binomial distribution of its links' probabilities (each link's own, so a grazing link
  weighs more).
- **the receiver's cost** (``receiver_cost``, decades of error per receiver beyond ``n_select``):
  bandwidth and energy of one more link to the fusion centre.

The value of a set of ``n`` receivers (lower is better, decades of metres; :func:`set_value`)::

    log10 GDOP + 0.5 log10(1 + 2 q mean_bias^2 / sigma^2) + receiver_cost (n - n_select)

with ``q`` the failure probability and ``sigma`` the receivers' mean effective std: the expected
squared error of a fix that, when it fails, carries one bias of the NLOS model's second moment
(``2 mean_bias^2`` for the exponential) diluted as the noise is. It is a model of the
trade, not the fix's error distribution; with NLOS off it is ``log10 GDOP`` plus the price.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import LOCATORS

__all__ = ["tolerated_outliers", "failure_probability", "set_value"]

FloatArray = NDArray[np.float64]


def tolerated_outliers(n: int, locator: str, ground: bool = False) -> int:
    """The NLOS links a set of ``n`` (>= 4) receivers outvotes: with the ``"robust"`` locator
    ``n - 5`` for an aerial emitter and ``n - 4`` with the ground constraint (``ground``), 0 at
    ``n = 4``; 0 with the ``"ordinary"`` one.

    A model of the consensus, not a guarantee: a hostile review forced ``t`` links 2 km late
    (swarms 10-30 km out, a prior 200 m off) and ``locate_robust`` survived 84% of the fixes at
    ``n = 5, t = 1``, 75% at ``n = 6, t = 2`` and 57% at ``n = 7, t = 3`` with the ground
    constraint; without it 36% at ``n = 6, t = 2`` (more than tolerated) and 65% at ``n = 5,
    t = 1``, where the prior breaks the tie that the count leaves."""
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 4:
        raise ValueError(f"n must be an int >= 4 (receivers of a 3-D TDOA set), got {n!r}")
    if locator not in LOCATORS:
        raise ValueError(f"locator must be one of {LOCATORS}, got {locator!r}")
    if not isinstance(ground, (bool, np.bool_)):
        raise ValueError(f"ground must be true or false, got {ground!r}")
    if locator != "robust" or n == 4:
        return 0
    return int(n) - (4 if ground else 5)


def failure_probability(p: ArrayLike, tolerated: int) -> FloatArray:
    """(...,) the probability that more than ``tolerated`` of the links (..., n) are NLOS, each
    independently with its probability ``p`` (in [0, 1]): the Poisson-binomial tail, by the
    exact recursion over the links (n + 1 counts, O(n^2))."""
    q = np.asarray(p, dtype=np.float64)
    if q.ndim < 1 or not np.all((q >= 0) & (q <= 1)):  # NaN fails too
        raise ValueError("p must be link probabilities (..., n) in [0, 1]")
    if not isinstance(tolerated, (int, np.integer)) or isinstance(tolerated, bool) or tolerated < 0:
        raise ValueError(f"tolerated must be an int >= 0, got {tolerated!r}")
    n = q.shape[-1]
    if tolerated >= n:
        return np.zeros(q.shape[:-1])
    dist = np.zeros(q.shape[:-1] + (n + 1,))
    dist[..., 0] = 1.0
    for i in range(n):  # dist[j]: the probability of j NLOS links among the first i
        pi = q[..., i, None]
        dist[..., 1:] = dist[..., 1:] * (1.0 - pi) + dist[..., :-1] * pi
        dist[..., 0] *= 1.0 - q[..., i]
    return np.clip(1.0 - dist[..., : tolerated + 1].sum(-1), 0.0, 1.0)


def set_value(gdop: ArrayLike, failure: ArrayLike, extra: ArrayLike, mean_bias: float, sigma: ArrayLike,
              receiver_cost: float) -> FloatArray:
    """The value (decades of m, lower is better) of sets of GDOP ``gdop`` (m, inf: degenerate),
    failing with probability ``failure``, holding ``extra`` receivers beyond ``n_select``: see the
    module doc. ``mean_bias``: the NLOS bias's mean, m; ``sigma``: the receivers' mean effective
    std, m (> 0); ``receiver_cost``: decades per receiver (>= 0). Broadcasts; a degenerate set's
    value is +inf."""
    s = np.asarray(sigma, dtype=np.float64)
    if not np.all(s > 0):  # NaN fails too
        raise ValueError("sigma must be > 0, m")
    if not receiver_cost >= 0:
        raise ValueError(f"receiver_cost must be >= 0, got {receiver_cost!r}")
    if not mean_bias >= 0:
        raise ValueError(f"mean_bias must be >= 0, m, got {mean_bias!r}")
    g = np.asarray(gdop, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        base = np.log10(g)
    ratio = 2.0 * np.asarray(failure, dtype=np.float64) * (mean_bias / s) ** 2
    value = base + 0.5 * np.log1p(ratio) / np.log(10.0) + receiver_cost * np.asarray(extra, dtype=np.float64)
    return np.where(np.isfinite(g) & (g > 0), value, np.inf)

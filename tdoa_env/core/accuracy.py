"""What a covariance means to an engineer: error ellipses, CEP and SEP, timing in nanoseconds.

A fix error e ~ N(0, P) (P a CRLB from :func:`~tdoa_env.core.geometry.crlb`, or a tracker's
covariance) is summarised three ways:

- the **error ellipse** (ellipsoid in 3-D) holding probability p: semi-axes
  ``sqrt(lambda_i * q_d(p))`` along P's eigenvectors, with ``q_d(p)`` the chi-square quantile
  of d degrees of freedom (``-2 ln(1 - p)`` for d = 2);
- the **CEP** (circular error probable, horizontal) or **SEP** (spherical, 3-D): the radius r
  with ``P(|e| <= r) = p`` (CEP50, CEP90, ...). With e = L z (z standard normal) in P's
  eigenbasis, ``|e|^2 = sum_i lambda_i z_i^2``. In 2-D, writing z in polar form (radius^2 a
  chi-square of 2 degrees of freedom, the angle t uniform),
  ``P(r) = E_t[1 - exp(-r^2 / (2 (lambda_1 cos^2 t + lambda_2 sin^2 t)))]``, a smooth periodic
  mean that the midpoint rule on 256 angles gives to ~1e-15 for eigenvalue ratios up to 1e8;
  in 3-D the smallest eigenvalue's z is integrated out by 32-point Gauss-Legendre over the
  normal density and the other two by the 2-D rule on 128 angles (~1e-13). The radius is then found by Newton's
  method (the derivative is the density of ``|e|``, from the same rules), kept by bisection
  within the bounds ``sqrt(lambda_min q_d(p))`` and ``sqrt(lambda_max q_d(p))``;
- the **empirical CEP** of sampled errors (a Monte Carlo, the harness's ``cep50_m``): the
  p-quantile of the error norms.

Timing: TDOA noise is given in the project as range std (m); ``ns_to_m`` and ``m_to_ns``
convert with the speed of light, 299,792,458 m/s (10 ns is 2.998 m).

Degenerate geometry (an infinite CRLB) gives inf, never NaN; a NaN, a non-symmetric or an
indefinite covariance is a ``ValueError`` naming the argument.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import real_array

__all__ = ["SPEED_OF_LIGHT", "ns_to_m", "m_to_ns", "chi2_quantile", "error_ellipse", "cep", "empirical_cep"]

FloatArray = NDArray[np.float64]

SPEED_OF_LIGHT = 299_792_458.0
"""m/s (exact, SI)."""

_ANGLES = 256  # midpoint rule over a quarter period of the 2-D mean (see the module doc)
_ANGLES_3D = 128  # the same rule inside the 3-D integral, with 32 Gauss-Legendre nodes: ~1e-13 relative
_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(32)
_Z_MAX = 9.0  # the normal density beyond 9 sigma holds ~1e-19


def ns_to_m(t_ns: ArrayLike) -> FloatArray:
    """Time (ns) as range (m): ``t * 1e-9 * c``. Any shape; 10 ns -> 2.998 m."""
    return real_array("t_ns", t_ns) * (1e-9 * SPEED_OF_LIGHT)


def m_to_ns(r_m: ArrayLike) -> FloatArray:
    """Range (m) as time (ns): the inverse of :func:`ns_to_m`."""
    return real_array("r_m", r_m) / (1e-9 * SPEED_OF_LIGHT)


def _check_p(p: float) -> float:
    if isinstance(p, (bool, np.bool_)) or not isinstance(p, numbers.Real) or not 0.0 < float(p) < 1.0:
        raise ValueError(f"p must be a probability in (0, 1), got {p!r}")
    return float(p)


def _chi2_cdf(x: float, d: int) -> float:
    if d == 1:
        return math.erf(math.sqrt(x / 2))
    if d == 2:
        return -math.expm1(-x / 2)
    return math.erf(math.sqrt(x / 2)) - math.sqrt(2 * x / math.pi) * math.exp(-x / 2)


def chi2_quantile(p: float, d: int) -> float:
    """The chi-square quantile of ``d`` (1, 2 or 3) degrees of freedom at probability ``p``:
    closed form for d = 2 (``-2 ln(1 - p)``), bisection on the closed-form CDF otherwise
    (0.4549, 1.3863 and 2.3660 at p = 0.5)."""
    p = _check_p(p)
    if d not in (1, 2, 3):
        raise ValueError(f"d must be 1, 2 or 3, got {d!r}")
    if d == 2:
        return -2.0 * math.log1p(-p)
    lo, hi = 0.0, 1.0
    while _chi2_cdf(hi, d) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if _chi2_cdf(mid, d) < p else (lo, mid)
    return hi


def _covariance(cov: ArrayLike, name: str = "cov") -> FloatArray:
    """(..., d, d), d in {2, 3}: real, symmetric, positive semi-definite; +inf allowed on the
    diagonal (a degenerate CRLB). NaN is refused."""
    c = real_array(name, cov)
    if c.ndim < 2 or c.shape[-1] != c.shape[-2] or c.shape[-1] not in (2, 3):
        raise ValueError(f"{name} must have shape (..., 2, 2) or (..., 3, 3), got {c.shape}")
    if np.isnan(c).any():
        raise ValueError(f"{name} holds NaN")
    return c


def _eigen(c: FloatArray, name: str) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Eigenvalues (..., d) ascending (clipped at 0), eigenvectors (..., d, d) and the rows
    that are degenerate (a non-finite entry)."""
    bad = ~np.isfinite(c).all((-1, -2))
    safe = np.where(bad[..., None, None], np.eye(c.shape[-1]), c)
    scale = np.abs(safe).max((-1, -2), initial=0.0)
    if (np.abs(safe - np.swapaxes(safe, -1, -2)) > 1e-9 * scale[..., None, None]).any():
        raise ValueError(f"{name} must be symmetric")
    lam, vec = np.linalg.eigh(safe)
    if (lam < -1e-9 * scale[..., None]).any():
        raise ValueError(f"{name} must be positive semi-definite (an eigenvalue is negative)")
    return np.maximum(lam, 0.0), vec, bad


def error_ellipse(cov: ArrayLike, p: float = 0.95) -> tuple[FloatArray, FloatArray]:
    """The ellipse (2-D) or ellipsoid (3-D) that holds an error e ~ N(0, cov) with probability p.

    Args:
        cov: (..., d, d) covariance, m^2, d = 2 or 3 (``cov[..., :2, :2]`` of a 3-D one for the
            horizontal ellipse).
        p: the probability held, in (0, 1) (0.95 by default; 0.3935 gives the 1-sigma 2-D ellipse).

    Returns:
        ``(semi_axes, axes)``: semi_axes (..., d), m, largest first; axes (..., d, d), the unit
        direction of semi-axis i in column i. A degenerate covariance (inf entries) gives inf
        semi-axes and the identity's axes.
    """
    c = _covariance(cov)
    lam, vec, bad = _eigen(c, "cov")
    k = chi2_quantile(p, c.shape[-1])
    semi = np.where(bad[..., None], np.inf, np.sqrt(lam * k))[..., ::-1]
    return np.ascontiguousarray(semi), np.ascontiguousarray(vec[..., ::-1])


def _cdf2(r2: FloatArray, l1: FloatArray, l2: FloatArray, r: FloatArray, angles: int = _ANGLES
          ) -> tuple[FloatArray, FloatArray]:
    """P(l1 z1^2 + l2 z2^2 <= r2) and its derivative in r (r2 = r^2 - c for a constant c), all
    (...) broadcast; r2 <= 0 gives 0 and 0."""
    t = (np.arange(angles) + 0.5) * (np.pi / 2 / angles)
    q = l1[..., None] * np.cos(t) ** 2 + l2[..., None] * np.sin(t) ** 2
    s = np.maximum(r2, 0.0)[..., None]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        e = np.where(q > 0, np.exp(-s / (2.0 * q)), 0.0)  # q = 0: no error that way
        d = np.where(q > 0, e / q, 0.0)
    inside = r2 > 0
    return np.where(inside, 1.0 - e.mean(-1), 0.0), np.where(inside, (r[..., None] * d).mean(-1), 0.0)


def _cdf(r: FloatArray, lam: FloatArray) -> tuple[FloatArray, FloatArray]:
    """P(|e| <= r) and its derivative in r (the density of |e|) for e with covariance eigenvalues
    lam (..., d) ascending, d in {2, 3}."""
    r2 = r * r
    if lam.shape[-1] == 2:
        return _cdf2(r2, lam[..., 1], lam[..., 0], r)
    l3, l2, l1 = lam[..., 0], lam[..., 1], lam[..., 2]
    # z3 (the smallest eigenvalue's) over [0, min(r / sqrt(l3), 9)] by Gauss-Legendre, x2 by
    # symmetry; the inner CDF is 0 at the upper end, so the limit's own motion adds nothing
    with np.errstate(divide="ignore", invalid="ignore"):
        top = np.minimum(np.where(l3 > 0, r / np.sqrt(l3), np.inf), _Z_MAX)
    u = 0.5 * top[..., None] * (_NODES + 1.0)
    w = top[..., None] * _WEIGHTS * np.exp(-0.5 * u * u) / math.sqrt(2 * math.pi)
    inner, dinner = _cdf2(r2[..., None] - l3[..., None] * u * u, l1[..., None], l2[..., None],
                          np.broadcast_to(r[..., None], u.shape), _ANGLES_3D)
    return (w * inner).sum(-1), (w * dinner).sum(-1)


def cep(cov: ArrayLike, p: float = 0.5, horizontal: bool = False) -> FloatArray:
    """The radius holding an error e ~ N(0, cov) with probability p: CEP (2-D) or SEP (3-D).

    Args:
        cov: (..., 2, 2) or (..., 3, 3) covariance, m^2 (a CRLB, a tracker's covariance).
        p: the probability, in (0, 1): 0.5 for CEP50 (default), 0.9 for CEP90.
        horizontal: take the horizontal block ``cov[..., :2, :2]`` of a 3-D covariance: the
            CEP of the horizontal error.

    Returns:
        (...) radius, m (inf for a degenerate covariance). Closed forms it meets: an isotropic
        sigma gives ``sigma sqrt(q_d(p))`` (CEP50 = 1.1774 sigma, SEP50 = 1.5382 sigma); one
        non-zero eigenvalue gives ``sigma Phi^-1((1 + p) / 2)`` (0.6745 sigma at p = 0.5).
        Accurate to ~1e-12 relative (see the module doc for the quadrature).
    """
    c = _covariance(cov)
    if horizontal:
        if c.shape[-1] != 3:
            raise ValueError(f"horizontal=True takes a (..., 3, 3) cov, got {c.shape}")
        c = c[..., :2, :2]
    p = _check_p(p)
    lam, _, bad = _eigen(c, "cov")
    k = chi2_quantile(p, c.shape[-1])
    # Newton's method on P(r) = p inside the bracket [sqrt(lam_min k), sqrt(lam_max k)] (the
    # isotropic bounds), bisecting whenever a step would leave it: ~6 evaluations a radius
    lo = np.sqrt(lam[..., 0] * k)
    hi = np.sqrt(lam[..., -1] * k)
    r = np.sqrt(lam.mean(-1) * k)
    for _ in range(100):
        f, df = _cdf(r, lam)
        below = f < p
        lo, hi = np.where(below, r, lo), np.where(below, hi, r)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = r - (f - p) / df
        step = np.where((df > 0) & (step > lo) & (step < hi), step, 0.5 * (lo + hi))
        done = np.abs(step - r) <= 1e-14 * np.maximum(r, 1e-300)
        r = step
        if done.all():
            break
    return np.where(bad, np.inf, r)


def empirical_cep(errors: ArrayLike, p: float = 0.5, horizontal: bool = False) -> FloatArray:
    """The p-quantile of the error norms of sampled errors (a Monte Carlo): errors (..., N, d),
    m (d = 2 or 3; ``horizontal`` takes the first two components of d = 3). NaN samples (no
    fix) are left out; a batch row without a finite sample is a ``ValueError``. Returns (...)."""
    e = real_array("errors", errors)
    if e.ndim < 2 or e.shape[-1] not in (2, 3):
        raise ValueError(f"errors must have shape (..., N, 2) or (..., N, 3), got {e.shape}")
    if horizontal:
        if e.shape[-1] != 3:
            raise ValueError(f"horizontal=True takes (..., N, 3) errors, got {e.shape}")
        e = e[..., :2]
    p = _check_p(p)
    dist = np.sqrt((e * e).sum(-1))
    if np.isnan(dist).all(-1).any():
        raise ValueError("errors: a batch row has no finite sample")
    return np.nanquantile(dist, p, axis=-1)

"""What a covariance means to an engineer: error ellipses, CEP and SEP, timing in nanoseconds.

A fix error e ~ N(0, P) (P a CRLB from :func:`~tdoa_env.core.geometry.crlb`, or a tracker's
covariance) is summarised three ways:

- the **error ellipse** (ellipsoid in 3-D) holding probability p: semi-axes
  ``sqrt(lambda_i * q_d(p))`` along P's eigenvectors, with ``q_d(p)`` the chi-square quantile
  of d degrees of freedom (``-2 ln(1 - p)`` for d = 2);
- the **CEP** (circular error probable, horizontal) or **SEP** (spherical, 3-D): the radius r
  with ``P(|e| <= r) = p`` (CEP50, CEP90, ...). In P's eigenbasis ``|e|^2 = sum_i lambda_i
  z_i^2`` with z standard normal. The largest eigenvalue's coordinate is integrated in closed
  form (``P(lambda_1 z_1^2 <= s) = erf(sqrt(s / (2 lambda_1)))``), the others by 32-point
  Gauss-Legendre against the normal density (over ``z = z_end sin(theta)`` where the range
  ``|z| <= z_end`` ends inside 9 sigma, which keeps the integrand smooth): ~1e-14 relative in
  2-D and ~2e-13 in 3-D against adaptive quadrature, at every eccentricity and probability
  tried (eigenvalue ratios to 1e12, radii from 1e-4 sigma). The radius is then found by the
  Illinois method within the isotropic bounds ``sqrt(lambda_min q_d(p))`` and
  ``sqrt(lambda_max q_d(p))``; ~0.15 ms a 2-D covariance, ~3 ms a 3-D one;
- the **empirical CEP** of sampled errors (a Monte Carlo, the harness's ``cep50_m``): the
  p-quantile of the error norms.

Timing: TDOA noise is given in the project as range std (m); ``ns_to_m`` and ``m_to_ns``
convert with the speed of light, 299,792,458 m/s (10 ns is 2.998 m).

Degenerate geometry (an infinite CRLB) gives inf, never NaN; a NaN, a non-symmetric or an
indefinite covariance is a ``ValueError`` naming the argument.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import is_real, real_array

__all__ = ["SPEED_OF_LIGHT", "ns_to_m", "m_to_ns", "chi2_quantile", "check_covariance", "error_ellipse", "cep",
           "empirical_cep"]

FloatArray = NDArray[np.float64]

SPEED_OF_LIGHT = 299_792_458.0
"""m/s (exact, SI)."""

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(32)
_Z_MAX = 9.0  # the normal density beyond 9 sigma holds ~1e-19
_SQRT_2PI = math.sqrt(2.0 * math.pi)
_erf_scalar = np.frompyfunc(math.erf, 1, 1)


def _erf(x: FloatArray) -> FloatArray:
    """math.erf elementwise (numpy has none): exact to double precision, ~0.1 us an element."""
    return np.asarray(_erf_scalar(np.asarray(x, dtype=np.float64)), dtype=np.float64)


def ns_to_m(t_ns: ArrayLike) -> FloatArray:
    """Time (ns) as range (m): ``t * 1e-9 * c``. Any shape; 10 ns -> 2.998 m."""
    return real_array("t_ns", t_ns) * (1e-9 * SPEED_OF_LIGHT)


def m_to_ns(r_m: ArrayLike) -> FloatArray:
    """Range (m) as time (ns): the inverse of :func:`ns_to_m`."""
    return real_array("r_m", r_m) / (1e-9 * SPEED_OF_LIGHT)


def _check_p(p: float) -> float:
    if not is_real(p) or not 0.0 < float(p) < 1.0:
        raise ValueError(f"p must be a probability in (0, 1), got {p!r}")
    return float(p)


def _chi2_cdf(x: float, d: int) -> float:
    if d == 1:
        return math.erf(math.sqrt(x / 2))
    if d == 2:
        return -math.expm1(-x / 2)
    return math.erf(math.sqrt(x / 2)) - math.sqrt(2 * x / math.pi) * math.exp(-x / 2)


def _chi2_sf(x: float, d: int) -> float:
    """1 - CDF, without the cancellation near 1."""
    if d == 1:
        return math.erfc(math.sqrt(x / 2))
    if d == 2:
        return math.exp(-x / 2)
    return math.erfc(math.sqrt(x / 2)) + math.sqrt(2 * x / math.pi) * math.exp(-x / 2)


def chi2_quantile(p: float, d: int) -> float:
    """The chi-square quantile of ``d`` (1, 2 or 3) degrees of freedom at probability ``p``:
    closed form for d = 2 (``-2 ln(1 - p)``), bisection on the closed-form CDF otherwise (on
    its complement for p >= 0.5, so that p near 1 keeps its digits): 0.4549, 1.3863 and
    2.3660 at p = 0.5."""
    p = _check_p(p)
    if isinstance(d, (bool, np.bool_)) or d not in (1, 2, 3):
        raise ValueError(f"d must be 1, 2 or 3, got {d!r}")
    if d == 2:
        return -2.0 * math.log1p(-p)
    upper = p >= 0.5
    q = 1.0 - p if upper else p

    def below(x: float) -> bool:  # x is below the quantile
        return _chi2_sf(x, d) > q if upper else _chi2_cdf(x, d) < q

    lo, hi = 0.0, 1.0
    while below(hi):
        hi *= 2.0
    for _ in range(2000):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if below(mid) else (lo, mid)
    return hi


def check_covariance(name: str, cov: ArrayLike, sizes: tuple[int, ...] = (2, 3), definite: bool = False,
                     degenerate: bool = True) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """The one covariance checker: ``cov`` (..., d, d) with d in ``sizes``, real, no NaN,
    symmetric within 1e-9 of its largest entry, positive semi-definite (``definite``: positive
    definite) within the same tolerance; with ``degenerate`` a row holding +inf (an infinite
    CRLB) is taken and flagged, else refused. ``ValueError`` naming ``name`` otherwise.

    Returns ``(cov, eigenvalues (..., d) ascending, clipped at 0, eigenvectors (..., d, d),
    degenerate rows (...))``; a degenerate row's eigenvalues are +inf and its vectors the
    identity's, reversed (largest first once reversed)."""
    c = real_array(name, cov)
    if c.ndim < 2 or c.shape[-1] != c.shape[-2] or c.shape[-1] not in sizes:
        shapes = " or ".join(f"(..., {d}, {d})" for d in sizes)
        raise ValueError(f"{name} must have shape {shapes}, got {c.shape}")
    if np.isnan(c).any():
        raise ValueError(f"{name} holds NaN")
    d = c.shape[-1]
    if (np.diagonal(c, axis1=-2, axis2=-1) < 0).any() or np.isneginf(c).any():
        raise ValueError(f"{name} must be positive semi-definite (a negative variance)")
    bad = ~np.isfinite(c).all((-1, -2))
    if bad.any() and not degenerate:
        raise ValueError(f"{name} must be finite")
    safe = np.where(bad[..., None, None], np.eye(d), c)
    scale = np.abs(safe).max((-1, -2), initial=0.0)
    if (np.abs(safe - np.swapaxes(safe, -1, -2)) > 1e-9 * scale[..., None, None]).any():
        raise ValueError(f"{name} must be symmetric")
    lam, vec = np.linalg.eigh(0.5 * (safe + np.swapaxes(safe, -1, -2)))
    if (lam < -1e-9 * scale[..., None]).any():
        raise ValueError(f"{name} must be positive semi-definite (an eigenvalue is negative)")
    if definite and (lam <= 1e-12 * scale[..., None]).any():
        raise ValueError(f"{name} must be positive definite")
    vec = np.where(bad[..., None, None], np.eye(d)[::-1], vec)
    lam = np.where(bad[..., None], np.inf, np.maximum(lam, 0.0))
    return c, lam, vec, bad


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
    c, lam, vec, bad = check_covariance("cov", cov)
    k = chi2_quantile(p, c.shape[-1])
    semi = np.sqrt(lam * k)[..., ::-1]
    return np.ascontiguousarray(semi), np.ascontiguousarray(vec[..., ::-1])


def _gauss_legendre(top: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Nodes and weights (..., 32) of Gauss-Legendre on [0, top] (...)."""
    return 0.5 * top[..., None] * (_NODES + 1.0), 0.5 * top[..., None] * _WEIGHTS


def _half_normal_rule(zend: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Nodes z and weights w (..., 32) for ``2 int_0^zend phi(z) f(z) dz ~ sum w f(z)``: over
    ``z = zend sin(theta)`` where zend <= 9 (smooth where f vanishes like sqrt at zend), plainly
    over [0, 9] beyond (inf allowed)."""
    far = zend > _Z_MAX
    finite = np.where(far, 0.0, zend)
    theta, wt = _gauss_legendre(np.full(zend.shape, np.pi / 2))
    zn, wn = finite[..., None] * np.sin(theta), finite[..., None] * np.cos(theta) * wt
    zf, wf = _gauss_legendre(np.full(zend.shape, _Z_MAX))
    z = np.where(far[..., None], zf, zn)
    w = np.where(far[..., None], wf, wn)
    return z, 2.0 * w * np.exp(-0.5 * z * z) / _SQRT_2PI


def _cdf2(s: FloatArray, l1: FloatArray, l2: FloatArray) -> FloatArray:
    """P(l1 z1^2 + l2 z2^2 <= s) for l1 >= l2 >= 0, all (...) broadcast; 0 where s <= 0."""
    s, l1, l2 = np.broadcast_arrays(np.asarray(s, dtype=np.float64), l1, l2)
    out = np.zeros(s.shape)
    inside = s > 0
    out[inside & (l1 <= 0)] = 1.0  # no error in any direction
    one = inside & (l1 > 0) & (l2 <= 0)
    out[one] = _erf(np.sqrt(s[one] / (2.0 * l1[one])))
    two = inside & (l1 > 0) & (l2 > 0)
    if two.any():
        ss, a, b = s[two], l1[two], l2[two]
        z, w = _half_normal_rule(np.sqrt(ss / b))
        out[two] = (w * _erf(np.sqrt(np.maximum(ss[:, None] - b[:, None] * z * z, 0.0) / (2.0 * a[:, None])))).sum(-1)
    return out


def _cdf(r: FloatArray, lam: FloatArray) -> FloatArray:
    """P(|e| <= r) for e with covariance eigenvalues lam (..., d) ascending, d in {2, 3}."""
    if lam.shape[-1] == 2:
        return _cdf2(r * r, lam[..., 1], lam[..., 0])
    l3, l2, l1 = lam[..., 0], lam[..., 1], lam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        zend = np.where(l3 > 0, r / np.sqrt(l3), np.inf)
    z, w = _half_normal_rule(zend)
    inner = _cdf2((r * r)[..., None] - l3[..., None] * z * z, l1[..., None], l2[..., None])
    return (w * inner).sum(-1)


def _radius(lam: FloatArray, p: float, k: float) -> FloatArray:
    """The r with P(|e| <= r) = p, by the Illinois method within [sqrt(lam_min k), sqrt(lam_max k)]."""
    a, b = np.sqrt(lam[..., 0] * k), np.sqrt(lam[..., -1] * k)
    fa, fb = _cdf(a, lam) - p, _cdf(b, lam) - p
    kept = np.zeros(a.shape)  # +1: the last step kept a, -1: kept b
    for _ in range(200):
        open_ = b - a > 1e-15 * b
        if not open_.any():
            break
        with np.errstate(divide="ignore", invalid="ignore"):
            c = b - fb * (b - a) / (fb - fa)
        c = np.where(open_ & (c > a) & (c < b), c, 0.5 * (a + b))
        fc = _cdf(c, lam) - p
        up = fc >= 0  # c is above the root: it becomes b
        fa = np.where(up & (kept == 1), 0.5 * fa, fa)  # the Illinois halving of a stale end
        fb = np.where(~up & (kept == -1), 0.5 * fb, fb)
        a, fa = np.where(open_ & ~up, c, a), np.where(open_ & ~up, fc, fa)
        b, fb = np.where(open_ & up, c, b), np.where(open_ & up, fc, fb)
        kept = np.where(up, 1, -1)
        exact = open_ & (fc == 0)
        a, b = np.where(exact, c, a), np.where(exact, c, b)
    return 0.5 * (a + b)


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
        Accurate to ~1e-13 relative (see the module doc for the quadrature).
    """
    c, lam, _, bad = check_covariance("cov", cov)
    if horizontal:
        if c.shape[-1] != 3:
            raise ValueError(f"horizontal=True takes a (..., 3, 3) cov, got {c.shape}")
        _, lam, _, bad = check_covariance("cov", c[..., :2, :2])  # the block's own eigenvalues
    p = _check_p(p)
    lam = np.where(bad[..., None], 1.0, lam)  # a degenerate row's radius is inf, set below
    k = chi2_quantile(p, lam.shape[-1])
    return np.where(bad, np.inf, _radius(lam, p, k))


def empirical_cep(errors: ArrayLike, p: float = 0.5, horizontal: bool = False) -> FloatArray:
    """The p-quantile of the error norms of sampled errors (a Monte Carlo): errors (..., N, d),
    m (d = 2 or 3; ``horizontal`` takes the first two components of d = 3). Non-finite samples
    (no fix: NaN or inf) are left out; a batch row without a finite sample is a ``ValueError``. Returns (...)."""
    e = real_array("errors", errors)
    if e.ndim < 2 or e.shape[-1] not in (2, 3):
        raise ValueError(f"errors must have shape (..., N, 2) or (..., N, 3), got {e.shape}")
    if horizontal:
        if e.shape[-1] != 3:
            raise ValueError(f"horizontal=True takes (..., N, 3) errors, got {e.shape}")
        e = e[..., :2]
    p = _check_p(p)
    dist = np.sqrt((e * e).sum(-1))
    dist = np.where(np.isfinite(dist), dist, np.nan)  # no fix (NaN or inf): left out, as the harness does
    if np.isnan(dist).all(-1).any():
        raise ValueError("errors: a batch row has no finite sample")
    return np.nanquantile(dist, p, axis=-1)

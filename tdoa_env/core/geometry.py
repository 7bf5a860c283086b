"""TDOA geometry: range differences, GDOP, CRLB and exhaustive localisation-set ranking.

All functions are batched over leading axes and take SI units (metres). For a set of n >= 4
receivers at S_i and an emitter at X, with unit vectors u_i = (X - S_i) / r_i and independent
per-receiver range noise of std sigma_i (timing and own-position error combined,
sigma_i^2 = sigma_toa_i^2 + sigma_pos^2), the Fisher information of the TDOA measurements is

    G = sum_i w_i u_i u_i^T - (sum_i w_i u_i)(sum_i w_i u_i)^T / sum_i w_i,   w_i = 1 / sigma_i^2,

the CRLB is G^-1 (m^2) and GDOP = sqrt(trace G^-1) (m). This is the corrected paper form
P = C^-1 R C^-T for four receivers (docs/maths.md section 3) written without a reference receiver, so
it is independent of which receiver is the reference and of the order of the set.
Rank-deficient geometry gives GDOP = +inf, never NaN.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import norm, real_array

__all__ = [
    "range_differences",
    "toa_sigma",
    "fisher_information",
    "crlb",
    "gdop",
    "gdop_components",
    "SubsetTable",
    "combinations_index",
    "best_subsets",
    "unchecked_gdop",
    "unchecked_crlb",
    "unchecked_best_subsets",
]

FloatArray = NDArray[np.float64]

# det(G) below this fraction of (trace(G) / 3)^3 is treated as rank deficient: a condition
# number above ~1e12, where the 3x3 inverse has no correct digits left anyway.
_DEGENERATE_RTOL = 1e-12
_DEGENERATE_ATOL = 1e-14
_CACHE_BYTES = 1 << 20  # working set of best_subsets per chunk of swarms


def _as_points(name: str, x: ArrayLike, min_points: int | None = None) -> FloatArray:
    arr = real_array(name, x)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got {arr.shape}")
    if min_points is not None and (arr.ndim < 2 or arr.shape[-2] < min_points):
        raise ValueError(f"{name} must have shape (..., n, 3) with n >= {min_points}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} holds NaN or inf")
    return arr


# Largest std accepted, m: its square and the CRLB built on it stay far from float overflow.
MAX_SIGMA = 1e100


def _sigma(name: str, x: ArrayLike) -> FloatArray:
    arr = real_array(name, x)
    if not np.isfinite(arr).all() or (arr < 0).any() or (arr > MAX_SIGMA).any():
        raise ValueError(f"{name} must be finite, >= 0 and <= {MAX_SIGMA:g} m")
    return arr



def range_differences(sensors: ArrayLike, emitter: ArrayLike) -> FloatArray:
    """Noise-free range differences against the first sensor of the set.

    Args:
        sensors: (..., n, 3) receiver positions, m; sensor 0 is the reference.
        emitter: (..., 3) emitter position, m.

    Returns:
        (..., n - 1) array, dr_i = r_0 - r_i for i = 1..n-1, m.
    """
    s = _as_points("sensors", sensors, min_points=2)
    x = _as_points("emitter", emitter)
    r = norm(x[..., None, :] - s)
    return r[..., :1] - r[..., 1:]


def toa_sigma(
    sensors: ArrayLike,
    emitter: ArrayLike,
    sigma_toa: float,
    reference_range: float,
    exponent: float = 1.0,
    max_sigma: float = MAX_SIGMA,
) -> FloatArray:
    """Range-dependent timing noise: min(sigma_toa * (r_i / reference_range) ** exponent, max_sigma).

    Models the weaker signal (lower SNR, larger timing jitter) of a farther receiver. The result
    can be passed as ``sigma_toa`` to :func:`gdop`, :func:`crlb`, :func:`best_subsets` and
    ``simulate_tdoa``.

    Args:
        sensors: (..., n, 3) receiver positions, m. emitter: (..., 3), m.
        sigma_toa: timing std at ``reference_range``, expressed in metres.
        reference_range: range at which the std equals ``sigma_toa``, m (> 0).
        exponent: power of the range law (1: std proportional to range).
        max_sigma: ceiling of the std, m (default 1e100, the largest the GDOP functions accept):
            a receiver absurdly far away is useless, not an overflow.

    Returns:
        (..., n) per-receiver timing std, m.
    """
    if not reference_range > 0:
        raise ValueError(f"reference_range must be > 0, got {reference_range}")
    s = _as_points("sensors", sensors, min_points=1)
    x = _as_points("emitter", emitter)
    r = norm(x[..., None, :] - s)
    with np.errstate(over="ignore"):  # an absurd range ratio saturates at the cap below
        sig = float(sigma_toa) * (np.maximum(r, 1e-9) / reference_range) ** exponent
    return np.minimum(sig, max_sigma)


def _unit_vectors(s: FloatArray, x: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    d = x[..., None, :] - s
    r = norm(d)
    coincident = r == 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        u = d / np.where(coincident, 1.0, r)[..., None]
    return u, coincident


def _weights(
    sigma_toa: ArrayLike, sigma_pos: ArrayLike, shape: tuple[int, ...], check: bool = True
) -> tuple[FloatArray, FloatArray]:
    """Relative weights (the least precise receiver of each set weighs 1, the others more) and the
    per-set variance scale, both broadcast to shape."""
    st = _sigma("sigma_toa", sigma_toa) if check else np.asarray(sigma_toa, dtype=np.float64)
    sp = _sigma("sigma_pos", sigma_pos) if check else np.asarray(sigma_pos, dtype=np.float64)
    if st.ndim or sp.ndim:
        try:
            var = np.broadcast_to(st * st + sp * sp, shape)
        except ValueError:
            raise ValueError(f"per-sensor sigma_toa {st.shape} and sigma_pos {sp.shape} must broadcast to the sensors' "
                             f"{shape} (one value per receiver)") from None
    else:
        var = None
    if var is None:
        v = float(st * st + sp * sp)
        return np.ones(shape), np.full(shape[:-1], v)
    scale = var.max(axis=-1)
    if check and ((var == 0) & (scale[..., None] > 0)).any():
        raise ValueError("per-sensor sigma_toa**2 + sigma_pos**2 must be > 0 for every sensor of a set")
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(scale[..., None] > 0, scale[..., None] / np.where(var > 0, var, 1.0), 1.0)
    return w, scale


def _info_elements(u: FloatArray, w: FloatArray) -> tuple[FloatArray, ...]:
    """The six unique elements (xx, yy, zz, xy, xz, yz) of the information with relative weights.

    Two-pass (centre on the weighted mean first): the one-pass difference of sums cancels
    catastrophically when every unit vector is nearly the same."""
    ubar = np.einsum("...n,...nk->...k", w, u) / w.sum(-1)[..., None]
    c = u - ubar[..., None, :]
    g = np.einsum("...n,...ni,...nj->...ij", w, c, c)
    return g[..., 0, 0], g[..., 1, 1], g[..., 2, 2], g[..., 0, 1], g[..., 0, 2], g[..., 1, 2]


def _inverse_parts(g: tuple[FloatArray, ...]) -> tuple[tuple[FloatArray, ...], FloatArray, NDArray[np.bool_]]:
    """Adjugate elements (xx, yy, zz, xy, xz, yz), determinant and degeneracy mask of
    symmetric 3x3 matrices given by their six unique elements."""
    gxx, gyy, gzz, gxy, gxz, gyz = g
    axx = gyy * gzz
    axx -= gyz * gyz
    ayy = gxx * gzz
    ayy -= gxz * gxz
    azz = gxx * gyy
    azz -= gxy * gxy
    axy = gxz * gyz
    axy -= gxy * gzz
    axz = gxy * gyz
    axz -= gxz * gyy
    ayz = gxy * gxz
    ayz -= gxx * gyz
    det = gxx * axx
    det += gxy * axy
    det += gxz * axz
    return (axx, ayy, azz, axy, axz, ayz), det, _degenerate(det, gxx + gyy + gzz)


def _degenerate(det: FloatArray, trace: FloatArray) -> NDArray[np.bool_]:
    """Rank-deficient information: det <= (rtol * t + atol) * t^2 with t = trace / 3, or a NaN or
    infinite det. With relative weights (the least precise receiver at 1) a useful geometry has
    information of at least O(1), so the absolute part (smallest eigenvalue ~ 1e-14, unitless
    GDOP ~ 1e7) marks what roundoff alone can produce. ``trace`` may be overwritten."""
    trace *= 1.0 / 3.0
    cube = trace * _DEGENERATE_RTOL
    cube += _DEGENERATE_ATOL
    cube *= trace
    cube *= trace
    # "not (det > threshold)" also catches NaN.
    return ~(det > cube) | (det == np.inf)


def _symmetric(e: tuple[FloatArray, ...]) -> FloatArray:
    """(..., 3, 3) symmetric matrices from their elements (xx, yy, zz, xy, xz, yz)."""
    out = np.empty(e[0].shape + (3, 3))
    for (i, j), v in zip(((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)), e, strict=True):
        out[..., i, j] = v
        out[..., j, i] = v
    return out


def _prepare(sensors: ArrayLike, emitter: ArrayLike, sigma_toa: ArrayLike, sigma_pos: ArrayLike, check: bool = True):
    """Unit vectors, relative weights, variance scale and coincidence mask; ``check=False`` skips
    input validation (the simulation's internal calls, whose inputs are already valid)."""
    if check:
        s = _as_points("sensors", sensors, min_points=4)
        x = _as_points("emitter", emitter)
    else:
        s, x = np.asarray(sensors), np.asarray(emitter)
    u, coincident = _unit_vectors(s, x)
    w, scale = _weights(sigma_toa, sigma_pos, u.shape[:-1], check)
    return u, w, scale, coincident.any(axis=-1)


def fisher_information(
    sensors: ArrayLike, emitter: ArrayLike, sigma_toa: ArrayLike = 1.0, sigma_pos: ArrayLike = 0.0
) -> FloatArray:
    """Fisher information of the TDOA fix, (..., 3, 3), 1/m^2.

    Args:
        sensors: (..., n, 3) receivers (n >= 4), m. emitter: (..., 3), m.
        sigma_toa: timing std as range, m: scalar or per sensor (..., n).
        sigma_pos: std of each receiver's own position per axis, m: scalar or (..., n).
    """
    u, w, scale, coincident = _prepare(sensors, emitter, sigma_toa, sigma_pos)
    g = _info_elements(u, w)
    out = _symmetric(g)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = out / scale[..., None, None]
    return np.where(coincident[..., None, None], 0.0, out)


def crlb(
    sensors: ArrayLike, emitter: ArrayLike, sigma_toa: ArrayLike = 1.0, sigma_pos: ArrayLike = 0.0
) -> FloatArray:
    """Cramer-Rao lower bound of the emitter position, (..., 3, 3), m^2.

    Same arguments as :func:`fisher_information`. For degenerate geometry (rank-deficient
    information, or the emitter on a receiver) the result has +inf on the diagonal and 0 off it.
    """
    return _crlb(*_prepare(sensors, emitter, sigma_toa, sigma_pos))


def unchecked_crlb(sensors: FloatArray, emitter: FloatArray, sigma_toa: ArrayLike, sigma_pos: ArrayLike) -> FloatArray:
    """:func:`crlb` without input validation, for the simulation's internal calls."""
    return _crlb(*_prepare(sensors, emitter, sigma_toa, sigma_pos, check=False))


def _crlb(u: FloatArray, w: FloatArray, scale: FloatArray, coincident: NDArray[np.bool_]) -> FloatArray:
    adj, det, degenerate = _inverse_parts(_info_elements(u, w))
    degenerate = degenerate | coincident
    p = _symmetric(adj)
    with np.errstate(divide="ignore", invalid="ignore"):
        p *= (scale / np.where(degenerate, 1.0, det))[..., None, None]
    eye = np.eye(3, dtype=bool)
    return np.where(degenerate[..., None, None], np.where(eye, np.inf, 0.0), p)


def gdop(
    sensors: ArrayLike, emitter: ArrayLike, sigma_toa: ArrayLike = 1.0, sigma_pos: ArrayLike = 0.0
) -> FloatArray:
    """Geometric dilution of precision, sqrt(trace CRLB), shape (...).

    With the defaults (sigma_toa = 1, sigma_pos = 0) it is the unitless GDOP per metre of range
    noise; with the scenario's sigmas it is the predicted RMS fix error in metres. Equal scalar
    sigmas give GDOP = sqrt(sigma_toa^2 + sigma_pos^2) * GDOP_unitless.

    Args:
        sensors: (..., n, 3) receivers, n >= 4, m; order (and reference) does not matter.
        emitter: (..., 3) emitter position, m.
        sigma_toa: timing std as range, m, scalar or per sensor (..., n) (see :func:`toa_sigma`).
        sigma_pos: receiver position std per axis, m, scalar or per sensor.

    Returns:
        (...) GDOP; +inf for degenerate geometry.
    """
    return _gdop(*_prepare(sensors, emitter, sigma_toa, sigma_pos))


def unchecked_gdop(sensors: FloatArray, emitter: FloatArray, sigma_toa: ArrayLike, sigma_pos: ArrayLike) -> FloatArray:
    """:func:`gdop` without input validation, for the simulation's internal calls."""
    return _gdop(*_prepare(sensors, emitter, sigma_toa, sigma_pos, check=False))


def _gdop(u: FloatArray, w: FloatArray, scale: FloatArray, coincident: NDArray[np.bool_]) -> FloatArray:
    adj, det, degenerate = _inverse_parts(_info_elements(u, w))
    degenerate = degenerate | coincident
    with np.errstate(divide="ignore", invalid="ignore"):
        tr = (adj[0] + adj[1] + adj[2]) / np.where(degenerate, 1.0, det)
        out = np.sqrt(np.maximum(tr, 0.0) * scale)
    return np.where(degenerate, np.inf, out)


def gdop_components(
    sensors: ArrayLike, emitter: ArrayLike, sigma_toa: ArrayLike = 1.0, sigma_pos: ArrayLike = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Horizontal and vertical parts of GDOP: sqrt(P_xx + P_yy) and sqrt(P_zz), each (...).

    hdop**2 + vdop**2 == gdop**2. For a ground emitter seen from altitude the vertical part
    dominates. Same arguments as :func:`gdop`; +inf for degenerate geometry.
    """
    p = crlb(sensors, emitter, sigma_toa, sigma_pos)
    return np.sqrt(p[..., 0, 0] + p[..., 1, 1]), np.sqrt(p[..., 2, 2])


@dataclass(frozen=True, eq=False)
class SubsetTable:
    """All k-subsets of M receivers, precomputed for :func:`best_subsets`.

    Attributes:
        indices: (C, k) receiver indices of each subset, lexicographic order, read-only.
        indicator: (M, C) 0/1 matrix, ``indicator[i, c] = 1`` when receiver i is in subset c.
    """

    indices: NDArray[np.intp]
    indicator: FloatArray

    @property
    def m(self) -> int:
        return int(self.indicator.shape[0])

    @property
    def k(self) -> int:
        return int(self.indices.shape[1])

    def __len__(self) -> int:
        return int(self.indices.shape[0])

    @classmethod
    def from_indices(cls, indices: ArrayLike, m: int) -> SubsetTable:
        """Any (C, k) index array into m receivers (duplicates within a row are rejected)."""
        idx = np.array(indices, dtype=np.intp)
        if idx.ndim != 2 or idx.shape[0] < 1:
            raise ValueError(f"subsets must be a (C, k) index array, got shape {idx.shape}")
        if idx.min() < 0 or idx.max() >= m:
            raise ValueError(f"subsets index outside [0, {m})")
        if (np.diff(np.sort(idx, axis=1), axis=1) == 0).any():
            raise ValueError("subsets rows must not repeat a receiver")
        ind = np.zeros((m, idx.shape[0]))
        ind[idx, np.arange(idx.shape[0])[:, None]] = 1.0
        idx.setflags(write=False)
        ind.setflags(write=False)
        return cls(idx, ind)


def combinations_index(m: int, k: int) -> SubsetTable:
    """All k-subsets of range(m), lexicographic, as a :class:`SubsetTable` (C(m, k) rows).

    Tables are read-only and cached per (m, k) (the 8 most recent), so repeated calls, and
    :func:`best_subsets` without ``subsets=``, cost a dictionary look-up after the first;
    ``.indices`` is the (C, k) array.
    """
    if not (isinstance(m, (int, np.integer)) and isinstance(k, (int, np.integer))) or k < 1 or m < k:
        raise ValueError(f"need integers 1 <= k <= m, got m={m!r}, k={k!r}")
    return _combinations_cached(int(m), int(k))


@functools.lru_cache(maxsize=8)
def _combinations_cached(m: int, k: int) -> SubsetTable:
    # A memo of a pure function whose result is immutable (read-only arrays): no state that
    # changes any answer, only the time of the second call.
    n = math.comb(m, k)
    flat = np.fromiter((i for c in combinations(range(m), k) for i in c), dtype=np.intp, count=n * k)
    return SubsetTable.from_indices(flat.reshape(n, k), m)


def best_subsets(
    positions: ArrayLike,
    emitter: ArrayLike,
    k: int = 4,
    top: int = 1,
    sigma_toa: ArrayLike = 1.0,
    sigma_pos: ArrayLike = 0.0,
    subsets: SubsetTable | ArrayLike | None = None,
) -> tuple[NDArray[np.intp], FloatArray]:
    """Rank every k-subset of M receivers by GDOP and return the best ``top``.

    The per-receiver terms (w_i, w_i u_i, w_i u_i u_i^T) are summed over each subset with one
    matrix product against the subset indicator matrix; the 3x3 trace-of-inverse is closed form.

    Args:
        positions: (..., M, 3) receiver positions, m.
        emitter: (..., 3) emitter position (in practice the tracker's prediction), m.
        k: set size (>= 4). top: how many of the best sets to return (1 <= top <= C(M, k)).
        sigma_toa, sigma_pos: as in :func:`gdop`; per-receiver arrays have shape (..., M).
        subsets: optional ``combinations_index(M, k)`` (the default, cached per (M, k)), or any
            (C, k) index array (then only those sets are ranked).

    Returns:
        ``(indices, values)``: indices (..., top, k) into the M receivers, best first, each set in
        ascending receiver order (the first is the TDOA reference); values (..., top) GDOP.
        With top = 1, ties go to the lexicographically first set.
    """
    p = _as_points("positions", positions, min_points=k)
    x = _as_points("emitter", emitter)
    m = p.shape[-2]
    if k < 4:
        raise ValueError(f"k must be >= 4, got {k}")
    if subsets is None:
        table = combinations_index(m, k)
    elif isinstance(subsets, SubsetTable):
        table = subsets
    else:
        table = SubsetTable.from_indices(subsets, m)
    if table.m != m or table.k != k:
        raise ValueError(f"subsets is a table of {table.k}-subsets of {table.m}, need {k}-subsets of {m}")
    n_sets = len(table)
    if not isinstance(top, (int, np.integer)) or not 1 <= top <= n_sets:
        raise ValueError(f"top must be an int in [1, {n_sets}], got {top!r}")
    return unchecked_best_subsets(p, x, top, sigma_toa, sigma_pos, table, check_sigma=True)


def unchecked_best_subsets(
    p: FloatArray,
    x: FloatArray,
    top: int,
    sigma_toa: ArrayLike,
    sigma_pos: ArrayLike,
    table: SubsetTable,
    check_sigma: bool = False,
) -> tuple[NDArray[np.intp], FloatArray]:
    """:func:`best_subsets` on validated positions (..., M, 3), emitter (..., 3) and table."""
    n_sets = len(table)
    indicator = table.indicator
    u, coincident = _unit_vectors(p, x)
    w, scale = _weights(sigma_toa, sigma_pos, u.shape[:-1], check_sigma)
    if not coincident.any():
        best, traces = _dense_best(u, w, table, top)
        with np.errstate(invalid="ignore"):
            values = np.sqrt(traces * scale[..., None])
        return table.indices[best], values
    # A receiver on the emitter: its sets are degenerate. The unchunked path marks them.
    vals = _subset_gdop(_features(u, w), indicator) ** 2
    vals[(coincident.astype(np.float64) @ indicator) > 0] = np.inf
    best = _top(vals, top, n_sets)
    with np.errstate(invalid="ignore"):
        values = np.sqrt(np.take_along_axis(vals, best, -1) * scale[..., None])
    return table.indices[best], values


def _top(vals: FloatArray, top: int, n_sets: int) -> NDArray[np.intp]:
    """Indices (..., top) of the smallest ``vals`` (..., C), smallest first (stable: ties to the
    lower index)."""
    if top == 1:
        return np.argmin(vals, axis=-1)[..., None]
    part = np.argpartition(vals, top - 1, axis=-1)[..., :top] if top < n_sets else np.broadcast_to(
        np.arange(n_sets), vals.shape).copy()
    order = np.argsort(np.take_along_axis(vals, part, -1), axis=-1, kind="stable")
    return np.take_along_axis(part, order, -1)


def _features(u: FloatArray, w: FloatArray) -> FloatArray:
    """Per-receiver features (..., 10, M): w, w u (3), w u u^T (xx, yy, zz, xy, xz, yz)."""
    wu = w[..., None] * u
    return np.stack(
        [w, wu[..., 0], wu[..., 1], wu[..., 2],
         wu[..., 0] * u[..., 0], wu[..., 1] * u[..., 1], wu[..., 2] * u[..., 2],
         wu[..., 0] * u[..., 1], wu[..., 0] * u[..., 2], wu[..., 1] * u[..., 2]],
        axis=-2,
    )


def _dense_best(u: FloatArray, w: FloatArray, table: SubsetTable, top: int) -> tuple[NDArray[np.intp], FloatArray]:
    """The ``top`` best subsets by trace(G^-1) (exhaustive): ((..., top) set indices best first,
    (..., top) traces). Swarms go through in chunks whose working set stays in cache, with one
    (chunk * 10, M) x (M, C) product per chunk for the per-set sums."""
    batch = u.shape[:-2]
    m = u.shape[-2]
    n_sets = len(table)
    uf = u.reshape((-1, m, 3))
    wf = w.reshape((-1, m))
    nb = uf.shape[0]
    feats = _features(uf, wf)  # (nb, 10, M)
    chunk = max(1, int(_CACHE_BYTES // (19 * 8 * n_sets)))
    best = np.empty((nb, top), dtype=np.intp)
    traces = np.empty((nb, top))
    for lo in range(0, nb, chunk):
        hi = min(nb, lo + chunk)
        vals = _subset_gdop(feats[lo:hi], table.indicator)  # sqrt of the trace
        pick = _top(vals, top, n_sets)
        best[lo:hi] = pick
        traces[lo:hi] = np.take_along_axis(vals, pick, 1) ** 2
    return best.reshape(batch + (top,)), traces.reshape(batch + (top,))


def _subset_gdop(feats: FloatArray, indicator: FloatArray) -> FloatArray:
    """Unit-variance GDOP, sqrt(trace G^-1), of every subset from per-receiver features
    (..., 10, M) (relative weights) and the indicator (M, C).

    Works in one (19, swarms, C) buffer with in-place operations: with ~20 temporaries of C
    floats each, the plain expression form spends more time in page faults (glibc hands the freed
    memory back to the OS on every call) than in arithmetic. The per-set sums are one 2-D
    (10 * swarms, M) x (M, C) product. Returns a (..., C) view into that buffer.
    """
    n_sets = indicator.shape[1]
    lead = feats.shape[:-2]
    m = feats.shape[-1]
    nb = int(np.prod(lead)) if lead else 1
    ft = np.ascontiguousarray(np.moveaxis(feats.reshape((nb, 10, m)), 1, 0))  # (10, nb, M)
    buf = np.empty((19, nb, n_sets))
    np.matmul(ft.reshape(10 * nb, m), indicator, out=buf[:10].reshape(10 * nb, n_sets))
    r = [buf[i] for i in range(19)]
    sw, sx, sy, sz, gxx, gyy, gzz, gxy, gxz, gyz = r[:10]
    mx, my, mz, tmp, axx, ayy, azz, axy, axz = r[10:]
    np.divide(1.0, sw, out=sw)
    np.multiply(sx, sw, out=mx)
    np.multiply(sy, sw, out=my)
    np.multiply(sz, sw, out=mz)
    for g, a, m in ((gxx, sx, mx), (gyy, sy, my), (gzz, sz, mz), (gxy, sx, my), (gxz, sx, mz), (gyz, sy, mz)):
        np.multiply(a, m, out=tmp)
        g -= tmp  # centred information: sum w u u^T - (sum w u)(sum w u)^T / sum w
    for out, a, b, c, d in ((axx, gyy, gzz, gyz, gyz), (ayy, gxx, gzz, gxz, gxz), (azz, gxx, gyy, gxy, gxy),
                            (axy, gxz, gyz, gxy, gzz), (axz, gxy, gyz, gxz, gyy)):
        np.multiply(a, b, out=out)
        np.multiply(c, d, out=tmp)
        out -= tmp
    det = mx
    np.multiply(gxx, axx, out=det)
    np.multiply(gxy, axy, out=tmp)
    det += tmp
    np.multiply(gxz, axz, out=tmp)
    det += tmp
    trace = my
    np.add(gxx, gyy, out=trace)
    trace += gzz
    degenerate = _degenerate(det, trace)
    vals = tmp
    np.add(axx, ayy, out=vals)
    vals += azz
    with np.errstate(divide="ignore", invalid="ignore"):
        vals /= det
    np.maximum(vals, 0.0, out=vals)
    np.sqrt(vals, out=vals)
    vals[degenerate] = np.inf
    return vals.reshape(lead + (n_sets,))

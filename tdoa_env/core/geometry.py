"""TDOA geometry: range differences, GDOP, CRLB and exhaustive localisation-set ranking.

One module though over 450 lines: every function here shares the information elements, their
weights and one degeneracy test, and splitting them would put one formula in two files.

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
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import DEGENERATE_ATOL, DEGENERATE_RTOL, MAX_SIGMA, norm, real_array, std_array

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

# The degeneracy test's tolerances (_util: shared with the ranking kernels).
_DEGENERATE_RTOL = DEGENERATE_RTOL
_DEGENERATE_ATOL = DEGENERATE_ATOL


def _as_points(name: str, x: ArrayLike, min_points: int | None = None) -> FloatArray:
    arr = real_array(name, x)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got {arr.shape}")
    if min_points is not None and (arr.ndim < 2 or arr.shape[-2] < min_points):
        raise ValueError(f"{name} must have shape (..., n, 3) with n >= {min_points}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} holds NaN or inf")
    return arr




# The altitude pseudo-measurement's information is capped at this many times the least precise
# receiver's weight (sigma_altitude used as at least sigma_max / 10): beyond it the constraint's
# term swamps the trace that the degeneracy test scales with, and well-posed sets would read as
# degenerate. The fix's Levenberg-Marquardt weight uses the same cap (locate.py).
MAX_ALTITUDE_INFO = 100.0


def _altitude_info(sigma_altitude: ArrayLike | None, scale: FloatArray, check: bool = True) -> FloatArray | None:
    """The altitude pseudo-measurement's information on z in the relative units of the set's
    information (scale / sigma_altitude^2 capped at :data:`MAX_ALTITUDE_INFO`, broadcast to the
    sets' shape), or None without one."""
    if sigma_altitude is None:
        return None
    sa = (std_array("sigma_altitude", sigma_altitude, positive=True) if check
          else np.asarray(sigma_altitude, dtype=np.float64))
    try:
        with np.errstate(over="ignore", divide="ignore"):  # sa * sa underflows to 0: capped below
            return np.broadcast_to(np.minimum(scale / (sa * sa), MAX_ALTITUDE_INFO), scale.shape)
    except ValueError:
        raise ValueError(f"sigma_altitude {sa.shape} must broadcast to the sets' batch shape {scale.shape}") from None


def _with_altitude(g: tuple[FloatArray, ...], zinfo: FloatArray | None) -> tuple[FloatArray, ...]:
    """Information elements (xx, yy, zz, xy, xz, yz) plus the altitude pseudo-measurement on zz."""
    return g if zinfo is None else (g[0], g[1], g[2] + zinfo, g[3], g[4], g[5])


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
    st = std_array("sigma_toa", sigma_toa) if check else np.asarray(sigma_toa, dtype=np.float64)
    sp = std_array("sigma_pos", sigma_pos) if check else np.asarray(sigma_pos, dtype=np.float64)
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
    sensors: ArrayLike, emitter: ArrayLike, sigma_toa: ArrayLike = 1.0, sigma_pos: ArrayLike = 0.0,
    sigma_altitude: ArrayLike | None = None,
) -> FloatArray:
    """Fisher information of the TDOA fix, (..., 3, 3), 1/m^2.

    Args:
        sensors: (..., n, 3) receivers (n >= 4), m. emitter: (..., 3), m.
        sigma_toa: timing std as range, m: scalar or per sensor (..., n).
        sigma_pos: std of each receiver's own position per axis, m: scalar or (..., n).
        sigma_altitude: the emitter's altitude known to this std, m (a ground emitter on a known
            surface: a pseudo-measurement of z, which adds 1 / sigma_altitude^2 to the zz
            element); None (default): unconstrained 3-D. Scalar or per set (...), > 0, m.
            **Floor:** a std below a tenth of the set's least precise receiver's range std,
            ``sqrt(max_i(sigma_toa_i^2 + sigma_pos_i^2)) / 10``, is used as that tenth
            (:data:`MAX_ALTITUDE_INFO` = 100 caps the pseudo-measurement's weight): beyond it
            the 3x3 information's degeneracy test loses its meaning. With receivers of 3 m
            (10 ns) a 1 m terrain model is used as given; 0.01 m and 0.3 m give the same GDOP.
    """
    u, w, scale, coincident = _prepare(sensors, emitter, sigma_toa, sigma_pos)
    g = _with_altitude(_info_elements(u, w), _altitude_info(sigma_altitude, scale))
    out = _symmetric(g)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = out / scale[..., None, None]
    return np.where(coincident[..., None, None], 0.0, out)


def crlb(
    sensors: ArrayLike, emitter: ArrayLike, sigma_toa: ArrayLike = 1.0, sigma_pos: ArrayLike = 0.0,
    sigma_altitude: ArrayLike | None = None,
) -> FloatArray:
    """Cramer-Rao lower bound of the emitter position, (..., 3, 3), m^2.

    Same arguments as :func:`fisher_information` (with ``sigma_altitude`` the bound of the
    altitude-constrained fix; a ``sigma_altitude`` below a tenth of the set's least precise
    receiver's range std is used as that tenth, see there). For degenerate geometry (rank-deficient information, or the
    emitter on a receiver) the result has +inf on the diagonal and 0 off it.
    """
    u, w, scale, coincident = _prepare(sensors, emitter, sigma_toa, sigma_pos)
    return _crlb(u, w, scale, coincident, sigma_altitude=sigma_altitude)


def unchecked_crlb(sensors: FloatArray, emitter: FloatArray, sigma_toa: ArrayLike, sigma_pos: ArrayLike,
                   sigma_altitude: ArrayLike | None = None) -> FloatArray:
    """:func:`crlb` without input validation, for the simulation's internal calls."""
    u, w, scale, coincident = _prepare(sensors, emitter, sigma_toa, sigma_pos, check=False)
    return _crlb(u, w, scale, coincident, sigma_altitude=sigma_altitude, check=False)


def _information_inverse(u: FloatArray, w: FloatArray, scale: FloatArray, coincident: NDArray[np.bool_],
                         sigma_altitude: ArrayLike | None, check: bool) -> tuple[tuple[FloatArray, ...], FloatArray,
                                                                                  NDArray[np.bool_]]:
    """Adjugate elements, determinant and degeneracy mask of each set's relative information
    (with the altitude pseudo-measurement when ``sigma_altitude`` is given): what the CRLB and
    GDOP are built from."""
    g = _with_altitude(_info_elements(u, w), _altitude_info(sigma_altitude, scale, check))
    adj, det, degenerate = _inverse_parts(g)
    return adj, det, degenerate | coincident


def _crlb(u: FloatArray, w: FloatArray, scale: FloatArray, coincident: NDArray[np.bool_],
          sigma_altitude: ArrayLike | None = None, check: bool = True) -> FloatArray:
    adj, det, degenerate = _information_inverse(u, w, scale, coincident, sigma_altitude, check)
    p = _symmetric(adj)
    with np.errstate(divide="ignore", invalid="ignore"):
        p *= (scale / np.where(degenerate, 1.0, det))[..., None, None]
    eye = np.eye(3, dtype=bool)
    return np.where(degenerate[..., None, None], np.where(eye, np.inf, 0.0), p)


def gdop(
    sensors: ArrayLike, emitter: ArrayLike, sigma_toa: ArrayLike = 1.0, sigma_pos: ArrayLike = 0.0,
    sigma_altitude: ArrayLike | None = None,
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
        sigma_altitude: None (unconstrained 3-D, default), or the std of the emitter's known
            altitude, m: the GDOP of the altitude-constrained fix. A std below a tenth of the
            set's least precise receiver's range std is used as that tenth (the floor of
            :func:`fisher_information`).

    Returns:
        (...) GDOP; +inf for degenerate geometry.
    """
    u, w, scale, coincident = _prepare(sensors, emitter, sigma_toa, sigma_pos)
    return _gdop(u, w, scale, coincident, sigma_altitude=sigma_altitude)


def unchecked_gdop(sensors: FloatArray, emitter: FloatArray, sigma_toa: ArrayLike, sigma_pos: ArrayLike,
                   sigma_altitude: ArrayLike | None = None) -> FloatArray:
    """:func:`gdop` without input validation, for the simulation's internal calls."""
    u, w, scale, coincident = _prepare(sensors, emitter, sigma_toa, sigma_pos, check=False)
    return _gdop(u, w, scale, coincident, sigma_altitude=sigma_altitude, check=False)


def _gdop(u: FloatArray, w: FloatArray, scale: FloatArray, coincident: NDArray[np.bool_],
          sigma_altitude: ArrayLike | None = None, check: bool = True) -> FloatArray:
    adj, det, degenerate = _information_inverse(u, w, scale, coincident, sigma_altitude, check)
    with np.errstate(divide="ignore", invalid="ignore"):
        tr = (adj[0] + adj[1] + adj[2]) / np.where(degenerate, 1.0, det)
        out = np.sqrt(np.maximum(tr, 0.0) * scale)
    return np.where(degenerate, np.inf, out)


def gdop_components(
    sensors: ArrayLike, emitter: ArrayLike, sigma_toa: ArrayLike = 1.0, sigma_pos: ArrayLike = 0.0,
    sigma_altitude: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Horizontal and vertical parts of GDOP: sqrt(P_xx + P_yy) and sqrt(P_zz), each (...).

    hdop**2 + vdop**2 == gdop**2. For a ground emitter seen from altitude the vertical part
    dominates unless the altitude is constrained (``sigma_altitude``). Same arguments as
    :func:`gdop`; +inf for degenerate geometry.
    """
    p = crlb(sensors, emitter, sigma_toa, sigma_pos, sigma_altitude)
    return np.sqrt(p[..., 0, 0] + p[..., 1, 1]), np.sqrt(p[..., 2, 2])


class SubsetTable:
    """The k-subsets of M receivers that :func:`best_subsets` ranks.

    Two kinds: all C(M, k) subsets (:func:`combinations_index`), which the ranking enumerates on
    the fly without storing them, so a table of any size costs nothing until ``indices`` or
    ``indicator`` is read; or an explicit list (:meth:`from_indices`).

    Attributes:
        m, k: receivers and set size. complete: all C(M, k) subsets (lexicographic order).
        indices: (C, k) receiver indices of each subset, read-only; for a complete table built on
            first access (C * k * 8 bytes: 125 MB at M = 100, k = 4).
        indicator: (M, C) 0/1 matrix, ``indicator[i, c] = 1`` when receiver i is in subset c,
            built on first access (C * M * 8 bytes).
    """

    __slots__ = ("_m", "_k", "_rows", "_complete", "_indicator")

    def __init__(self, m: int, k: int, rows: NDArray[np.intp] | None = None):
        self._m, self._k, self._rows, self._complete = int(m), int(k), rows, rows is None
        self._indicator: FloatArray | None = None

    @property
    def m(self) -> int:
        return self._m

    @property
    def k(self) -> int:
        return self._k

    @property
    def complete(self) -> bool:
        return self._complete

    def __len__(self) -> int:
        if self._complete or self._rows is None:
            return math.comb(self._m, self._k)
        return int(self._rows.shape[0])

    @property
    def indices(self) -> NDArray[np.intp]:
        if self._rows is None:
            n = len(self)
            flat = np.fromiter((i for c in combinations(range(self._m), self._k) for i in c), dtype=np.intp,
                               count=n * self._k)
            rows = flat.reshape(n, self._k)
            rows.setflags(write=False)
            self._rows = rows
        return self._rows

    @property
    def indicator(self) -> FloatArray:
        if self._indicator is None:
            idx = self.indices
            ind = np.zeros((self._m, idx.shape[0]))
            ind[idx, np.arange(idx.shape[0])[:, None]] = 1.0
            ind.setflags(write=False)
            self._indicator = ind
        return self._indicator

    def __repr__(self) -> str:
        kind = "all" if self.complete else "listed"
        return f"SubsetTable({kind} {len(self):,} {self._k}-subsets of {self._m})"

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
        idx.setflags(write=False)
        return cls(m, idx.shape[1], idx)


def combinations_index(m: int, k: int) -> SubsetTable:
    """All k-subsets of range(m), lexicographic, as a :class:`SubsetTable` (C(m, k) rows).

    Nothing is stored until ``.indices`` (the (C, k) array) or ``.indicator`` is read, and then
    once: tables are cached per (m, k) (the 8 most recent). :func:`best_subsets` never reads them.
    """
    if not (isinstance(m, (int, np.integer)) and isinstance(k, (int, np.integer))) or k < 1 or m < k:
        raise ValueError(f"need integers 1 <= k <= m, got m={m!r}, k={k!r}")
    return _combinations_cached(int(m), int(k))


@functools.lru_cache(maxsize=8)
def _combinations_cached(m: int, k: int) -> SubsetTable:
    # A memo of a pure function whose result is immutable (read-only arrays): no state that
    # changes any answer, only the time of the second call.
    return SubsetTable(m, k)


def best_subsets(
    positions: ArrayLike,
    emitter: ArrayLike,
    k: int = 4,
    top: int = 1,
    sigma_toa: ArrayLike = 1.0,
    sigma_pos: ArrayLike = 0.0,
    subsets: SubsetTable | ArrayLike | None = None,
    sigma_altitude: ArrayLike | None = None,
) -> tuple[NDArray[np.intp], FloatArray]:
    """Rank every k-subset of M receivers by GDOP and return the best ``top``: exact, for any M.

    A compiled kernel enumerates the C(M, k) subsets on the fly (no table in memory: the working
    set is O(top * k) per swarm), sums the per-receiver terms (w_i, w_i u_i, w_i u_i u_i^T) level
    by level and evaluates trace(G^-1) in closed form, keeping the ``top`` best in a bounded heap.
    Exact means the set a full ranking by :func:`gdop` finds, to rounding: the kernel sums the
    per-receiver terms about the swarm's mean direction in one pass, which keeps a relative
    precision of ~1e-16 times the square of a set's unitless GDOP (the tests check 1e-9 * GDOP^2),
    so only sets whose GDOP differ by less than that can swap places. Per-receiver sigmas
    spanning more than ~1e40 within a swarm overflow the relative weights: the sets then rank as
    inf (the scenario caps sigmas at 1e6 m, far from that).
    Cost ~10 ns per set on one core: 0.05 ms for M = 20 (4,845 sets), ~40 ms for M = 100
    (3.9 M sets), 0.7-1.1 s for M = 200 (64.7 M); see ``benchmarks/bench_scale.py``.

    Args:
        positions: (..., M, 3) receiver positions, m.
        emitter: (..., 3) emitter position (in practice the tracker's prediction), m.
        k: set size (>= 4). top: how many of the best sets to return (1 <= top <= C(M, k)).
        sigma_toa, sigma_pos: as in :func:`gdop`; per-receiver arrays have shape (..., M).
        subsets: optional ``combinations_index(M, k)`` (the default: every set), or any (C, k)
            index array or :class:`SubsetTable` (then only those sets are ranked).
        sigma_altitude: None, or rank by the altitude-constrained GDOP (see :func:`gdop`);
            scalar or per swarm (...), > 0, m; below a tenth of a set's least precise
            receiver's range std it is used as that tenth (the floor of
            :func:`fisher_information`), so sets are ranked with the floored value.

    Returns:
        ``(indices, values)``: indices (..., top, k) into the M receivers, best first, each set in
        ascending receiver order (the first is the TDOA reference); values (..., top) GDOP
        (+inf for degenerate sets). Equal values rank in table order (lexicographic for the
        full ranking), so with top = 1 ties go to the lexicographically first set.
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
    return unchecked_best_subsets(p, x, top, sigma_toa, sigma_pos, table, check_sigma=True,
                                  sigma_altitude=sigma_altitude)


def unchecked_best_subsets(
    p: FloatArray,
    x: FloatArray,
    top: int,
    sigma_toa: ArrayLike,
    sigma_pos: ArrayLike,
    table: SubsetTable | NDArray[np.intp],
    check_sigma: bool = False,
    sigma_altitude: ArrayLike | None = None,
    prune: bool = True,
) -> tuple[NDArray[np.intp], FloatArray]:
    """:func:`best_subsets` on validated positions (..., M, 3), emitter (..., 3) and table.

    ``table`` may also be a per-swarm index array (..., C, k) (each swarm ranks its own list of
    sets; rows must hold distinct receivers); the result's indices are then receiver indices too.
    ``prune`` (a complete table): skip the sets that provably cannot rank among the ``top``
    (exact bounds; the same result bit for bit); False visits every set, the reference that the
    tests and ``benchmarks/bench_core.py`` compare with.
    """
    from . import _rank  # the compiled kernels (numba), loaded on first use

    shape = np.broadcast_shapes(p.shape, x.shape[:-1] + (1, 3))
    batch, m = shape[:-2], shape[-2]
    w, scale = _weights(sigma_toa, sigma_pos, shape[:-1], check_sigma)

    def flat(a: ArrayLike, full: tuple[int, ...], rows: tuple[int, ...]) -> FloatArray:
        return np.ascontiguousarray(np.broadcast_to(a, full).reshape(rows), dtype=np.float64)

    feats, bad = _rank.features(flat(p, shape, (-1, m, 3)), flat(x, batch + (3,), (-1, 3)),
                                flat(w, shape[:-1], (-1, m)))
    zinfo = _altitude_info(sigma_altitude, scale, check_sigma)
    zi = np.zeros(len(feats)) if zinfo is None else flat(zinfo, batch, (-1,))
    if isinstance(table, SubsetTable) and table.complete:
        sets, traces = _rank.rank_all(feats, bad, zi, table.k, int(top), bool(prune))
    else:
        rows = table.indices if isinstance(table, SubsetTable) else np.asarray(table)
        k = rows.shape[-1]
        rows = np.ascontiguousarray(np.broadcast_to(rows, batch + rows.shape[-2:]).reshape((-1,) + rows.shape[-2:]),
                                    dtype=np.int64)
        picked, traces = _rank.rank_rows(feats, bad, zi, rows, int(top))
        sets = np.sort(np.take_along_axis(rows, picked[..., None], 1), axis=-1)
        sets = sets.reshape((-1, int(top), k))
    with np.errstate(invalid="ignore"):
        values = np.sqrt(traces * scale.reshape((-1, 1)))
    return sets.reshape(batch + sets.shape[-2:]).astype(np.intp, copy=False), values.reshape(batch + (int(top),))

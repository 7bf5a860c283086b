"""Compiled (numba) kernels of the exhaustive localisation-set ranking used by
:func:`tdoa_env.core.geometry.best_subsets`.

Every k-subset of M receivers is visited in lexicographic order, enumerated on the fly (no
C(M, k) table is ever held): the per-receiver terms (w, w v, w v v^T, v the unit vector about the
swarm's mean direction: :func:`features`) are summed level by level
(the sums of the first j members are kept, so one more member costs 10 additions), the 3x3
trace of the inverse information is closed form, and the ``top`` best sets are kept in a bounded
max-heap keyed by (value, enumeration order). Memory is O(B * top * k), whatever C(M, k) is.

Pruning (:func:`rank_all`, exact): adding a member to a set adds a positive semidefinite rank-one
term to its centred information (the parallel-axis identity), so by Cauchy interlacing the
eigenvalues mu of any completion of a prefix G (lambda_1 >= lambda_2 >= lambda_3) satisfy
mu_{i+r} <= lambda_i after r more members. Hence trace(G_set^-1) >= 1/lambda_1 + 1/lambda_2 >=
tr(G) / e_2(G) with one member to go and >= 1/tr(G) with two (:func:`_prefix_pruned`), and for
a set of four whose three-member prefix spans a plane with normal n (no altitude information),
mu_3 <= n^T G_set n = a_j (n . (v_j - v_prefix))^2 per candidate j, so trace >= 1/mu_3 + 1/lambda_1
(the test in the tight loop). These bounds hold in exact arithmetic; the value they are
compared with is computed, and the closed-form cofactor determinant of a badly conditioned set
loses ~eps kappa^2 of it. So a prefix or candidate is skipped only when its bound exceeds the
heap's worst value by the margin 1e-6 + eps (worst c)^2, c = k max(w) max|v|^2 + zinfo (worst c
bounds kappa), while worst c < 1e7 and k <= 5 (:func:`_prune_limit`). A skipped set cannot enter
the heap, and its enumeration orders are counted, so the result is the unpruned enumeration's,
bit for bit (the sets that are evaluated are evaluated alike; tests/test_ranking.py compares the
two, with a hostile review's near-ties among the cases). About 2.3x fewer microseconds on the
paper's swarms at k = 4 (docs/performance.md).

Ties: two sets with the same value rank by enumeration order (lexicographic for the full
ranking, row order for an explicit list), as ``numpy.argsort(kind="stable")`` would.
"""

from __future__ import annotations

import numpy as np
from numba import njit as _numba_njit

from ._util import DEGENERATE_ATOL, DEGENERATE_RTOL


def njit(**options):
    """numba's ``njit`` with the numpy error model (a division by zero gives inf or NaN, never an
    exception) and the on-disk cache where there is one: an install that can write neither next
    to this file nor in the user's cache directory compiles in each process instead (~6 s)."""

    def wrap(fn):
        try:
            return _numba_njit(cache=True, error_model="numpy", **options)(fn)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            return _numba_njit(cache=False, error_model="numpy", **options)(fn)

    return wrap

# The degeneracy test's tolerances, geometry's too (one definition in _util; numba reads them at compile time).
_RTOL = DEGENERATE_RTOL
_ATOL = DEGENERATE_ATOL


@njit(inline="always")
def sym3_adjugate(gxx: float, gyy: float, gzz: float, gxy: float, gxz: float, gyz: float
                  ) -> tuple[float, float, float, float, float, float, float, float]:
    """The adjugate (xx, yy, zz, xy, xz, yz), determinant and rank threshold of a symmetric 3x3
    matrix from its six elements: geometry._inverse_parts and _degenerate for one matrix (rank
    deficient where not det > threshold)."""
    axx = gyy * gzz - gyz * gyz
    ayy = gxx * gzz - gxz * gxz
    azz = gxx * gyy - gxy * gxy
    axy = gxz * gyz - gxy * gzz
    axz = gxy * gyz - gxz * gyy
    ayz = gxy * gxz - gxx * gyz
    det = gxx * axx + gxy * axy + gxz * axz
    t = (gxx + gyy + gzz) * (1.0 / 3.0)
    return axx, ayy, azz, axy, axz, ayz, det, (t * _RTOL + _ATOL) * t * t


@njit(inline="always")
def _set_parts(sw: float, sx: float, sy: float, sz: float, sxx: float, syy: float, szz: float, sxy: float,
               sxz: float, syz: float, zinfo: float) -> tuple[float, float]:
    """trace(G^-1) (unitless, relative weights) of one set as (numerator, det) from its summed
    features (w, w ux, w uy, w uz, w ux ux, w uy uy, w uz uz, w ux uy, w ux uz, w uy uz); (inf, 1)
    when the information is rank deficient (the test of geometry._degenerate). The division is
    left to the caller, which skips it for the sets that cannot enter the heap. ``zinfo`` is added
    to the zz element (an altitude pseudo-measurement; 0 for none)."""
    iw = 1.0 / sw
    mx = sx * iw
    my = sy * iw
    mz = sz * iw
    gxx = sxx - sx * mx
    gyy = syy - sy * my
    gzz = szz - sz * mz + zinfo
    gxy = sxy - sx * my
    gxz = sxz - sx * mz
    gyz = syz - sy * mz
    axx, ayy, azz, axy, axz, _, det, threshold = sym3_adjugate(gxx, gyy, gzz, gxy, gxz, gyz)
    t = (gxx + gyy + gzz) * (1.0 / 3.0)
    # rank deficient, or not positive definite at all (rounding of a degenerate set: a PD matrix
    # has positive diagonal, adjugate diagonal and determinant): no fix, GDOP inf
    if not (det > threshold and det > 0.0 and det < np.inf and t > 0.0 and axx > 0.0 and ayy > 0.0
            and azz > 0.0):
        return np.inf, 1.0
    return axx + ayy + azz, det


@njit(inline="always")
def _heap_push(hv: np.ndarray, ho: np.ndarray, hs: np.ndarray, members: np.ndarray, v: float, order: int) -> None:
    """Offer (v, order) with its members to the max-heap (hv, ho, hs) of fixed size (root = worst).
    Empty slots hold (inf, int64 max), so any set (even an infinite one) fills them first."""
    if v > hv[0] or (v == hv[0] and order > ho[0]):
        return
    n = hv.shape[0]
    k = members.shape[0]
    i = 0
    while True:  # sift the new entry down from the root
        left = 2 * i + 1
        if left >= n:
            break
        c = left
        right = left + 1
        if right < n and (hv[right] > hv[left] or (hv[right] == hv[left] and ho[right] > ho[left])):
            c = right
        if hv[c] > v or (hv[c] == v and ho[c] > order):
            hv[i] = hv[c]
            ho[i] = ho[c]
            for j in range(k):
                hs[i, j] = hs[c, j]
            i = c
        else:
            break
    hv[i] = v
    ho[i] = order
    for j in range(k):
        hs[i, j] = members[j]


@njit(inline="always")
def _before(va: float, oa: int, vb: float, ob: int) -> bool:
    """Entry a sorts before entry b: the smaller value first, NaN last (as numpy sorts), equal
    values (NaN among them) by enumeration order."""
    if va != va:
        return vb != vb and oa < ob
    if vb != vb:
        return True
    return va < vb or (va == vb and oa < ob)


@njit()
def _sorted_heap(hv: np.ndarray, ho: np.ndarray, hs: np.ndarray, out_sets: np.ndarray, out_vals: np.ndarray) -> None:
    """Write the heap's entries best first (value, NaN last, then enumeration order): a bottom-up
    merge sort by :func:`_before`, the order of ``np.argsort`` by order and then a stable sort by
    value (the orders are distinct, so the two orders are one). numba's ``np.argsort`` took ~3 s
    of this module's first compile."""
    n = hv.shape[0]
    idx = np.empty(n, dtype=np.int64)
    tmp = np.empty(n, dtype=np.int64)
    for r in range(n):
        idx[r] = r
    width = 1
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            a, c, t = lo, mid, lo
            while a < mid and c < hi:
                if _before(hv[idx[c]], ho[idx[c]], hv[idx[a]], ho[idx[a]]):
                    tmp[t] = idx[c]
                    c += 1
                else:
                    tmp[t] = idx[a]
                    a += 1
                t += 1
            while a < mid:
                tmp[t] = idx[a]
                a += 1
                t += 1
            while c < hi:
                tmp[t] = idx[c]
                c += 1
                t += 1
        idx, tmp = tmp, idx
        width *= 2
    for r in range(n):
        out_vals[r] = hv[idx[r]]
        for j in range(hs.shape[1]):
            out_sets[r, j] = hs[idx[r], j]


@njit()
def features(p: np.ndarray, x: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-receiver features (B, M, 10): w, w v (3), w v v^T (xx, yy, zz, xy, xz, yz), and (B, M)
    bool "receiver on the emitter" (u undefined: its sets are degenerate), from positions
    p (B, M, 3), emitters x (B, 3), weights w (B, M).

    v = u - c, with u the unit vector from receiver to emitter and c the swarm's weighted mean of
    u: the centred information sum w u u^T - (sum w u)(sum w u)^T / sum w of any set is the same
    for v as for u (a common shift cancels), and summing v, which is small when the emitter is
    far away and every u nearly the same, keeps the digits that summing u would cancel."""
    nb, m, _ = p.shape
    f = np.empty((nb, m, 10))
    bad = np.zeros((nb, m), dtype=np.bool_)
    u = np.empty((m, 3))
    for b in range(nb):
        cx = cy = cz = sw = 0.0
        for i in range(m):
            dx = x[b, 0] - p[b, i, 0]
            dy = x[b, 1] - p[b, i, 1]
            dz = x[b, 2] - p[b, i, 2]
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            if r == 0.0:
                bad[b, i] = True
                r = 1.0
            u[i, 0], u[i, 1], u[i, 2] = dx / r, dy / r, dz / r
            if not bad[b, i]:
                cx += w[b, i] * u[i, 0]
                cy += w[b, i] * u[i, 1]
                cz += w[b, i] * u[i, 2]
                sw += w[b, i]
        if sw > 0.0:
            cx, cy, cz = cx / sw, cy / sw, cz / sw
        for i in range(m):
            ux, uy, uz = u[i, 0] - cx, u[i, 1] - cy, u[i, 2] - cz
            wi = w[b, i]
            fi = f[b, i]
            fi[0] = wi
            fi[1] = wi * ux
            fi[2] = wi * uy
            fi[3] = wi * uz
            fi[4] = fi[1] * ux
            fi[5] = fi[2] * uy
            fi[6] = fi[3] * uz
            fi[7] = fi[1] * uy
            fi[8] = fi[1] * uz
            fi[9] = fi[2] * uz
    return f, bad


# Pruning's margin and gate (module docstring). The scale c = k max(w) max|v|^2 + zinfo bounds
# a set's largest eigenvalue, so worst * c bounds its condition; the computed value of a set
# (the closed-form cofactor determinant) may fall below its exact value by ~eps (worst c)^2
# relative, and a bound must exceed the heap's worst by more than that: by the relative margin
# _PRUNE_MARGIN + _PRUNE_ROUND (worst c)^2 (_PRUNE_ROUND is eps; the rounding measured on
# adversarial near-ties is ~2e-4 of it). Pruning runs while worst * c < _PRUNE_GATE, and for
# k <= _PRUNE_K, where it pays (at k = 6 and 7 the bounds rarely cut: only their cost is left).
_PRUNE_MARGIN = 1e-6
_PRUNE_ROUND = float(np.finfo(np.float64).eps)
_PRUNE_GATE = 1e7
_PRUNE_K = 5


@njit(inline="always")
def _prune_limit(worst: float, scale: float) -> float:
    """The value a bound must exceed to prune: ``worst`` raised by the rounding margin."""
    g = worst * scale
    return worst * (1.0 + _PRUNE_MARGIN + _PRUNE_ROUND * g * g)


@njit(inline="always")
def _prefix_pruned(sw: float, sx: float, sy: float, sz: float, sxx: float, syy: float, szz: float, sxy: float,
                   sxz: float, syz: float, zinfo: float, r: int, limit: float) -> bool:
    """True when no completion of a prefix (its summed features) by ``r`` more members can have
    trace(G^-1) below ``limit``: the bound tr/e_2 (r = 1) or 1/tr (r = 2) of the interlacing
    argument, on sw * G (no division). Never true for r > 2 or a prefix with no information."""
    gxx = sw * sxx - sx * sx
    gyy = sw * syy - sy * sy
    gzz = sw * (szz + zinfo) - sz * sz
    gxy = sw * sxy - sx * sy
    gxz = sw * sxz - sx * sz
    gyz = sw * syz - sy * sz
    tr = gxx + gyy + gzz
    if not tr > 0.0:
        return False
    if r == 1:
        e2 = (gyy * gzz - gyz * gyz) + (gxx * gzz - gxz * gxz) + (gxx * gyy - gxy * gxy)
        if e2 > 1e-6 * tr * tr:  # well conditioned enough for tr / e2; else the weaker 1 / tr
            return tr * sw > limit * e2
    if r <= 2:
        return sw > limit * tr
    return False


@njit()
def rank_all(feats: np.ndarray, bad: np.ndarray, zinfo: np.ndarray, k: int, top: int,
             prune: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The ``top`` best of all k-subsets, per swarm.

    Args:
        feats: (B, M, 10) float64 per-receiver features (:func:`features`).
        bad: (B, M) bool, a receiver on the emitter: every set holding it is degenerate.
        zinfo: (B,) information of an altitude pseudo-measurement added to every set's zz element
            (relative units; 0: unconstrained).
        k: set size. top: how many to keep (<= C(M, k)).
        prune: skip the prefixes and candidates that provably cannot enter the heap (the module
            docstring); the same result as False, which visits every set (the tests' reference).

    Returns:
        ((B, top, k) int64 receiver indices, ascending within a set; (B, top) trace(G^-1)),
        best first.
    """
    nb, m, _ = feats.shape
    out_sets = np.empty((nb, top, k), dtype=np.int64)
    out_vals = np.empty((nb, top))
    idx = np.empty(k, dtype=np.int64)
    acc = np.zeros((k + 1, 10))
    nbad = np.zeros(k + 1, dtype=np.int64)
    hv = np.empty(top)
    ho = np.empty(top, dtype=np.int64)
    hs = np.empty((top, k), dtype=np.int64)
    vv = np.empty((m, 3))  # each receiver's v (the features' w v / w)
    comb = np.zeros((m + 1, k + 1), dtype=np.int64)  # comb[n, c] = C(n, c): the sets a pruned prefix holds
    for n in range(m + 1):
        comb[n, 0] = 1
        for c in range(1, min(n, k) + 1):
            comb[n, c] = comb[n - 1, c - 1] + comb[n - 1, c]
    for b in range(nb):
        f = feats[b]
        zb = zinfo[b]
        hv[:] = np.inf
        ho[:] = np.iinfo(np.int64).max
        scale = 0.0
        if prune and k <= _PRUNE_K:  # the receivers' v and the rounding scale: only where pruning runs
            vmax2 = 0.0
            wmax = 0.0
            for q in range(m):
                iw = 1.0 / f[q, 0]
                vv[q, 0], vv[q, 1], vv[q, 2] = f[q, 1] * iw, f[q, 2] * iw, f[q, 3] * iw
                vmax2 = max(vmax2, vv[q, 0] * vv[q, 0] + vv[q, 1] * vv[q, 1] + vv[q, 2] * vv[q, 2])
                wmax = max(wmax, f[q, 0])
            scale = k * wmax * vmax2 + zb
        gate = _PRUNE_GATE / scale if scale > 0.0 else 0.0  # prune while worst < gate (never: 0)
        order = 0
        level = 0
        idx[0] = 0
        while True:
            # levels 0 .. k-2 walk the combinations' prefixes; the last level is the tight loop
            if idx[level] > m - k + level:  # this level is exhausted: back up one
                level -= 1
                if level < 0:
                    break
                idx[level] += 1
                continue
            i = idx[level]
            for c in range(10):
                acc[level + 1, c] = acc[level, c] + f[i, c]
            nbad[level + 1] = nbad[level] + (1 if bad[b, i] else 0)
            s = level + 1  # the prefix's size; k - s members to go
            if hv[0] < gate and s >= k - 2 and s >= 2 and s < k and nbad[s] == 0:
                a = acc[s]
                if _prefix_pruned(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], zb, k - s,
                                  _prune_limit(hv[0], scale)):
                    order += comb[m - i - 1, k - s]  # every set under this prefix, counted unvisited
                    idx[level] += 1
                    continue
            if level < k - 2:
                idx[level + 1] = i + 1
                level += 1
                continue
            a = acc[k - 1]
            a0, a1, a2, a3, a4, a5, a6, a7, a8, a9 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9]
            prefix_bad = nbad[k - 1] > 0
            worst = hv[0]
            # sets of four, no altitude information: the prefix's plane normal (nx, ny, nz) bounds
            # each candidate's weakest direction (module docstring); limit = worst - 1/tr(G3)
            plane = False
            nx = ny = nz = nn = h = itr = limit = 0.0
            if k == 4 and zb == 0.0 and not prefix_bad and worst < gate:
                i0, i1 = idx[0], idx[1]
                e1x, e1y, e1z = vv[i1, 0] - vv[i0, 0], vv[i1, 1] - vv[i0, 1], vv[i1, 2] - vv[i0, 2]
                e2x, e2y, e2z = vv[i, 0] - vv[i0, 0], vv[i, 1] - vv[i0, 1], vv[i, 2] - vv[i0, 2]
                nx, ny, nz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
                nn = nx * nx + ny * ny + nz * nz
                tr = (a4 - a1 * a1 / a0) + (a5 - a2 * a2 / a0) + (a6 - a3 * a3 / a0)
                # the normal only where the prefix is no line (sine of its angle >= 1e-4)
                if nn > 1e-8 * (e1x * e1x + e1y * e1y + e1z * e1z) * (e2x * e2x + e2y * e2y + e2z * e2z) and tr > 0.0:
                    plane = True
                    h = nx * vv[i0, 0] + ny * vv[i0, 1] + nz * vv[i0, 2]
                    itr = 1.0 / tr
                    limit = _prune_limit(worst, scale) - itr
            for j in range(i + 1, m):
                if plane:  # trace >= 1/mu_3 + 1/lambda_1 > worst: skip (a0 * wj / (a0 + wj) is the update's weight)
                    t = nx * vv[j, 0] + ny * vv[j, 1] + nz * vv[j, 2] - h
                    wj = f[j, 0]
                    if a0 * wj * t * t * limit < (a0 + wj) * nn:
                        order += 1
                        continue
                if prefix_bad or bad[b, j]:
                    v = np.inf
                else:
                    fj = f[j]
                    num, det = _set_parts(a0 + fj[0], a1 + fj[1], a2 + fj[2], a3 + fj[3], a4 + fj[4], a5 + fj[5],
                                          a6 + fj[6], a7 + fj[7], a8 + fj[8], a9 + fj[9], zb)
                    # num / det > worst (with a margin for the rounding of this product): no division
                    if num > worst * det * (1.0 + 1e-9):
                        order += 1
                        continue
                    v = num / det
                if v < worst or (v == worst and ho[0] > order):
                    idx[k - 1] = j
                    _heap_push(hv, ho, hs, idx, v, order)
                    worst = hv[0]
                    if plane:
                        limit = _prune_limit(worst, scale) - itr
                order += 1
            idx[level] += 1
        _sorted_heap(hv, ho, hs, out_sets[b], out_vals[b])
    return out_sets, out_vals


@njit()
def rank_rows(feats: np.ndarray, bad: np.ndarray, zinfo: np.ndarray, rows: np.ndarray,
              top: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rank_all` over explicit sets, each swarm its own list ``rows`` (B, C, k) int64 (ties
    by row order); returns ((B, top) row numbers, (B, top) trace(G^-1)), best first."""
    nb = feats.shape[0]
    n_rows, k = rows.shape[1], rows.shape[2]
    out_rows = np.empty((nb, top, 1), dtype=np.int64)
    out_vals = np.empty((nb, top))
    acc = np.empty(10)
    hv = np.empty(top)
    ho = np.empty(top, dtype=np.int64)
    hs = np.empty((top, 1), dtype=np.int64)
    label = np.empty(1, dtype=np.int64)
    for b in range(nb):
        f = feats[b]
        hv[:] = np.inf
        ho[:] = np.iinfo(np.int64).max
        for r in range(n_rows):
            acc[:] = 0.0
            anybad = False
            for j in range(k):
                i = rows[b, r, j]
                anybad = anybad or bad[b, i]
                for c in range(10):
                    acc[c] += f[i, c]
            num, det = _set_parts(acc[0], acc[1], acc[2], acc[3], acc[4], acc[5], acc[6], acc[7], acc[8], acc[9],
                                  zinfo[b])
            v = np.inf if anybad else num / det
            label[0] = r
            _heap_push(hv, ho, hs, label, v, r)
        _sorted_heap(hv, ho, hs, out_rows[b], out_vals[b])
    return out_rows[..., 0], out_vals

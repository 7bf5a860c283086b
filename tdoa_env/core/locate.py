"""TDOA position fixes: the closed form for 4 receivers and Chan-Ho weighted least squares for more.

One module though over 450 lines: the solvers share the origin shift, the branch selection and
the fallbacks, and every batch row takes exactly one of their paths (a mixed batch is tested).

Notation (docs/maths.md section 2): receivers S_0..S_{n-1}, S_0 the reference, range differences
dr_i = r_0 - r_i. Every solver first moves the origin to S_0 (translation invariance, and better
conditioning with coordinates of 1e5 m), so with s_i = S_i - S_0 and x = X - S_0:

    s_i^T x = D_i + r_0 dr_i,   D_i = (|s_i|^2 - dr_i^2) / 2,   r_0 = |x|.

Four receivers: x = n r_0 + m (n = A^-1 dr, m = A^-1 D, A's rows s_i^T) and
(|n|^2 - 1) r_0^2 + 2 n.m r_0 + |m|^2 = 0. A root is admissible when r_0 >= 0 and every
r_i = r_0 - dr_i >= 0. Two admissible roots are told apart by a prior (the tracker's
prediction); without one the root nearer the ground plane z = 0 is taken. A negative
discriminant (noise) takes the real part of the roots.

Coplanar receivers (all at one altitude: the paper's start) make A rank 2. Then the unknowns are
the in-plane coordinates (a, b) and r_0, a linear system, and the offset from the plane is
c = +-sqrt(r_0^2 - a^2 - b^2), the sign chosen as for the two roots.

Five or more receivers: Chan & Ho (1994) two-step WLS. Step 1 solves for (x, r_0) as independent
unknowns, weighted by Psi = B Q B with B = diag(r_1..r_{n-1}) (recomputed once from the first
pass) and Q the range-difference covariance. Step 2 imposes r_0 = |x|; we solve it as Gauss-Newton
iterations of the step-1 estimate under that constraint, weighted by the step-1 covariance. This
has Chan-Ho's efficiency at small noise without its squared-coordinate sign ambiguity or the
singularity of step 2 when a coordinate is near zero. Receivers at nearly one altitude see the
emitter and its mirror image across their plane almost alike, so step 2 is also run from the
mirror image and the two candidates are chosen between like the two roots of n = 4.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import norm, real_array, std_array
from .geometry import MAX_ALTITUDE_INFO, unchecked_gdop

__all__ = ["locate", "unchecked_locate"]

FloatArray = NDArray[np.float64]

_COPLANAR_RTOL = 1e-8  # smallest / largest singular value of the offsets below this: coplanar
_NEAR_COPLANAR = 1e-5  # n = 4: below this (sine of the solid angle) the closed-form roots are refined
_MAX_COORDINATE = 1e12  # m: beyond it the SVDs of the geometry do not converge
_MIRROR_COST_RATIO = 4.0  # a mirror-image fix is kept when its WLS cost is within this factor
_MIRROR_SIGMAS = 5.0  # ... or when its range differences are within this many sigmas
# Receivers more than 1e3 times more precise than the least precise one of their set are
# weighted as 1e3 times (weights capped at 1e6 times): beyond that the normal equations of the
# weighted solve lose every digit (LAPACK calls them singular). The fix stays consistent; only
# its efficiency in such extreme sets is bounded.
_MIN_RELATIVE_SIGMA = 1e-3
_ML_ITERATIONS = 8  # Levenberg-Marquardt steps on the TDOA residuals (n >= 5)
_NEAR_ITERATIONS = 20  # n = 4, nearly coplanar: slow along the set's normal


def _inverse3(a: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Batched 3x3 adjugate (..., 3, 3) and determinant (...), no exception when singular."""
    a00, a01, a02 = a[..., 0, 0], a[..., 0, 1], a[..., 0, 2]
    a10, a11, a12 = a[..., 1, 0], a[..., 1, 1], a[..., 1, 2]
    a20, a21, a22 = a[..., 2, 0], a[..., 2, 1], a[..., 2, 2]
    adj = np.empty(a.shape)
    adj[..., 0, 0] = a11 * a22 - a12 * a21
    adj[..., 1, 0] = a12 * a20 - a10 * a22
    adj[..., 2, 0] = a10 * a21 - a11 * a20
    adj[..., 0, 1] = a02 * a21 - a01 * a22
    adj[..., 1, 1] = a00 * a22 - a02 * a20
    adj[..., 2, 1] = a01 * a20 - a00 * a21
    adj[..., 0, 2] = a01 * a12 - a02 * a11
    adj[..., 1, 2] = a02 * a10 - a00 * a12
    adj[..., 2, 2] = a00 * a11 - a01 * a10
    det = a00 * adj[..., 0, 0] + a01 * adj[..., 1, 0] + a02 * adj[..., 2, 0]
    return adj, det


def _solve3(a: FloatArray, b: FloatArray) -> FloatArray:
    """Batched 3x3 solve by the adjugate; singular systems give non-finite rows, no exception."""
    adj, det = _inverse3(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.einsum("...ij,...j->...i", adj, b) / det[..., None]


def _covariance_dr(sigma: FloatArray) -> FloatArray:
    """Covariance of dr_i = r_0 - r_i for independent per-receiver range noise (..., n) -> (..., n-1, n-1)."""
    v = sigma * sigma
    q = np.broadcast_to(v[..., :1, None], v.shape[:-1] + (v.shape[-1] - 1, v.shape[-1] - 1)).copy()
    idx = np.arange(v.shape[-1] - 1)
    q[..., idx, idx] += v[..., 1:]
    return q


def _information_dr(sigma: FloatArray) -> FloatArray:
    """Inverse of :func:`_covariance_dr` in closed form (Sherman-Morrison), (..., n-1, n-1).

    Q = D + v_0 11^T with D = diag(v_1..v_{n-1}), so Q^-1 = D^-1 - d d^T / (1 / v_0 + sum d),
    d = 1 / v_i. No matrix is inverted: receivers whose std differ by 1e9 (Q's condition number
    1e18, singular to LAPACK) still give a correct, finite information. ``sigma`` should be
    relative (largest 1) so that nothing underflows."""
    d = 1.0 / (sigma[..., 1:] * sigma[..., 1:])
    denom = 1.0 / (sigma[..., 0] * sigma[..., 0]) + d.sum(-1)
    w = -(d[..., :, None] * d[..., None, :]) / denom[..., None, None]
    idx = np.arange(d.shape[-1])
    w[..., idx, idx] += d
    return w


def _solve_spd(a: FloatArray, b: FloatArray) -> FloatArray:
    try:
        return np.linalg.solve(a, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.einsum("...ij,...j->...i", np.linalg.pinv(a), b)


def _pick(candidates: FloatArray, ok: NDArray[np.bool_], prior: FloatArray | None, s0: FloatArray) -> FloatArray:
    """Choose among candidate fixes (..., r, 3) (origin at S_0): admissible first, then the prior.

    ``ok`` (..., r) marks admissible candidates; where none is, all are considered.
    """
    finite = np.isfinite(candidates).all(-1)
    usable = ok & finite
    usable = np.where(usable.any(-1, keepdims=True), usable, finite)
    absolute = candidates + s0[..., None, :]
    if prior is None:
        score = np.abs(absolute[..., 2])
    else:
        score = norm(absolute - prior[..., None, :])
    score = np.where(usable & np.isfinite(score), score, np.inf)
    best = np.argmin(score, axis=-1)
    out = np.take_along_axis(absolute, best[..., None, None], -2)[..., 0, :]
    none = ~usable.any(-1)
    return np.where(none[..., None], np.inf, out)


def _closed_form4(
    s: FloatArray, dr: FloatArray, tol: FloatArray, adj: FloatArray, det: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Both roots of the 4-receiver solution, (..., 2, 3) relative to S_0, and their admissibility.

    ``adj``, ``det``: adjugate and determinant of the offsets ``s`` (..., 3, 3)."""
    d = 0.5 * (np.einsum("...ij,...ij->...i", s, s) - dr * dr)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.einsum("...ij,...j->...i", adj, dr) / det[..., None]
        m = np.einsum("...ij,...j->...i", adj, d) / det[..., None]
    a0 = np.einsum("...i,...i->...", n, n) - 1.0
    a1 = 2.0 * np.einsum("...i,...i->...", n, m)
    a2 = np.einsum("...i,...i->...", m, m)
    disc = a1 * a1 - 4.0 * a0 * a2
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        quad = np.abs(a0) > 1e-12 * (np.abs(a1) + 1e-300) / (np.sqrt(np.abs(a2)) + 1e-300)
        # Numerically stable roots: q = -(a1 + sign(a1) sq) / 2, roots q / a0 and a2 / q.
        q = -0.5 * (a1 + np.copysign(sq, a1))
        r_a = np.where(quad, q / a0, -a2 / a1)
        r_b = np.where(quad, a2 / q, -a2 / a1)
        # Complex pair (noise): both take the real part -a1 / (2 a0).
        r_a = np.where(quad & (disc < 0), -0.5 * a1 / a0, r_a)
        r_b = np.where(quad & (disc < 0), -0.5 * a1 / a0, r_b)
    roots = np.stack([r_a, r_b], -1)  # (..., 2)
    x = n[..., None, :] * roots[..., None] + m[..., None, :]
    ok = (roots >= -tol[..., None]) & ((roots[..., None] - dr[..., None, :]) >= -tol[..., None, None]).all(-1)
    ok = ok & np.isfinite(roots)
    return x, ok


def _coplanar(
    s: FloatArray, dr: FloatArray, basis: FloatArray, weights: FloatArray | None, tol: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """In-plane solve for (a, b, r_0), then c = +-sqrt(r_0^2 - a^2 - b^2). (..., 2, 3), (..., 2)."""
    e1, e2, e3 = basis[..., 0, :], basis[..., 1, :], basis[..., 2, :]
    pa = np.einsum("...ij,...j->...i", s, e1)
    pb = np.einsum("...ij,...j->...i", s, e2)
    d = 0.5 * (np.einsum("...ij,...ij->...i", s, s) - dr * dr)
    a = np.stack([pa, pb, -dr], -1)  # (..., n-1, 3)
    if a.shape[-2] == 3:
        sol = _solve3(a, d)
    else:
        w = weights if weights is not None else np.broadcast_to(np.eye(a.shape[-2]), a.shape[:-1] + (a.shape[-2],))
        at_w = np.swapaxes(a, -1, -2) @ w
        with np.errstate(invalid="ignore"):
            sol = _solve3(at_w @ a, np.einsum("...ij,...j->...i", at_w, d))
    ca, cb, r0 = sol[..., 0], sol[..., 1], sol[..., 2]
    c = np.sqrt(np.maximum(r0 * r0 - ca * ca - cb * cb, 0.0))
    inplane = ca[..., None] * e1 + cb[..., None] * e2
    x = np.stack([inplane + c[..., None] * e3, inplane - c[..., None] * e3], -2)
    # (...) admissibility, one value for both signs of c: broadcast over the candidate axis.
    ok = ((r0[..., None] - dr) >= -tol[..., None]).all(-1) & (r0 >= -tol)
    ok = np.broadcast_to(ok[..., None], x.shape[:-1])
    return x, ok


def _chan_ho(s: FloatArray, dr: FloatArray, info: FloatArray, centre: FloatArray, normal_vec: FloatArray) -> FloatArray:
    """Chan-Ho two-step WLS relative to S_0: two candidates (..., 2, 3).

    Step 1 is the WLS of (x, r_0); step 2 imposes r_0 = |x| by Gauss-Newton, started once from
    the step-1 position and once from its mirror image across the receivers' best-fit plane:
    near-coplanar receivers (one altitude, plus own-position noise) see an emitter and its mirror
    almost alike, and step 1 alone can land on either side. ``info`` is the
    :func:`_information_dr` of the relative sigmas (largest 1); ``centre`` (..., 3) and
    ``normal_vec`` (..., 3) the receivers' best-fit plane. The caller refines both and chooses.
    """
    d = 0.5 * (np.einsum("...ij,...ij->...i", s, s) - dr * dr)
    ga = np.concatenate([s, -dr[..., None]], -1)  # (..., n-1, 4): s_i^T x - dr_i r_0 = D_i
    ga_t = np.swapaxes(ga, -1, -2)
    b = np.ones_like(dr)
    theta = None
    cov = None
    for _ in range(2):  # first pass B = I, second with ranges from the first estimate
        # Psi = B Q B, so Psi^-1 = B^-1 Q^-1 B^-1 (B diagonal): no inversion.
        psi_inv = info / (b[..., :, None] * b[..., None, :])
        normal = ga_t @ psi_inv @ ga
        theta = _solve_spd(normal, np.einsum("...ij,...jk,...k->...i", ga_t, psi_inv, d))
        cov = np.linalg.pinv(normal)
        r0 = np.maximum(theta[..., 3], 0.0)
        b = np.maximum(r0[..., None] - dr, 1e-6 * (np.abs(r0[..., None]) + 1.0))
    assert theta is not None and cov is not None
    w = np.linalg.pinv(cov)
    x1, _ = _constrained_refine(theta[..., :3], theta, w)
    off = np.einsum("...i,...i->...", x1 - centre, normal_vec)
    x2, _ = _constrained_refine(x1 - 2.0 * off[..., None] * normal_vec, theta, w)
    return np.stack([x1, x2], -2)


def _constrained_refine(
    x: FloatArray, theta: FloatArray, w: FloatArray, iterations: int = 5
) -> tuple[FloatArray, FloatArray]:
    """Gauss-Newton on J(x) = (theta - g(x))^T W (theta - g(x)), g(x) = (x, |x|), from x.

    Returns the point and its cost J."""
    x = x.copy()
    for _ in range(iterations + 1):
        rng = norm(x)[..., None]
        res = theta - np.concatenate([x, rng], -1)
        if _ == iterations:
            break
        jac = np.concatenate([np.broadcast_to(np.eye(3), x.shape[:-1] + (3, 3)),
                              (x / np.maximum(rng, 1e-12))[..., None, :]], -2)  # (..., 4, 3)
        jt_w = np.swapaxes(jac, -1, -2) @ w
        x = x + _solve_spd(jt_w @ jac, np.einsum("...ij,...j->...i", jt_w, res))
    return x, np.einsum("...i,...ij,...j->...", res, w, res)


def _predicted_dr(x: FloatArray, s: FloatArray) -> FloatArray:
    """Noise-free range differences |x| - |x - s_i| of candidates x (..., c, 3) relative to S_0:
    (..., c, n-1)."""
    return norm(x)[..., None] - norm(x[..., None, :] - s[..., None, :, :])


def _admissible(x: FloatArray, dr: FloatArray, tol: FloatArray) -> NDArray[np.bool_]:
    """(..., c): every range r_i = |x| - dr_i of candidates x (..., c, 3) non-negative (to ``tol``)."""
    return ((norm(x)[..., None] - dr[..., None, :]) >= -tol[..., None, None]).all(-1)


def _ml_refine(x: FloatArray, s: FloatArray, dr: FloatArray, info: FloatArray,
               iterations: int = _ML_ITERATIONS, z_target: FloatArray | None = None,
               z_weight: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Levenberg-Marquardt on the weighted TDOA residuals, the maximum-likelihood cost
    C(x) = r(x)^T Q^-1 r(x), from each candidate x (..., c, 3) (origin at S_0); with
    ``z_target`` and ``z_weight`` (...) the altitude pseudo-measurement adds
    z_weight (x_z - z_target)^2 (z_weight = 1 / sigma_altitude^2 in the units of ``info``).

    A step is taken only where it lowers the cost, so every candidate ends at least as good as
    it started; non-finite candidates stay as they are. ``info`` is Q^-1 up to a common scale.
    Returns the candidates and their costs (..., c) (+inf for non-finite candidates)."""
    w = info[..., None, :, :]  # (..., 1, n-1, n-1)
    finite = np.isfinite(x).all(-1)
    x = np.where(finite[..., None], x, 0.0)
    zt = None if z_target is None else z_target[..., None]
    zw = None if z_weight is None else z_weight[..., None]

    def cost(p: FloatArray) -> FloatArray:
        r = dr[..., None, :] - _predicted_dr(p, s)
        c = np.einsum("...i,...ij,...j->...", r, w, r)
        return c if zt is None or zw is None else c + zw * (p[..., 2] - zt) ** 2

    c = cost(x)
    lam = np.full(c.shape, 1e-3)
    eye = np.eye(3)
    for _ in range(iterations):
        offsets = x[..., None, :] - s[..., None, :, :]
        d0 = norm(x)
        di = norm(offsets)
        r = dr[..., None, :] - (d0[..., None] - di)
        u0 = x / np.maximum(d0, 1e-12)[..., None]
        ui = offsets / np.maximum(di, 1e-12)[..., None]
        jac = u0[..., None, :] - ui  # d h_i / d x, (..., c, n-1, 3)
        jt_w = np.swapaxes(jac, -1, -2) @ w
        a = jt_w @ jac
        g = np.einsum("...ij,...j->...i", jt_w, r)
        if zt is not None and zw is not None:
            a[..., 2, 2] += zw
            g[..., 2] += zw * (zt - x[..., 2])
        diag = np.diagonal(a, axis1=-2, axis2=-1)
        damped = a + (lam[..., None] * diag)[..., None] * eye + 1e-300 * eye
        step = _solve3(damped, g)
        trial = x + np.where(np.isfinite(step), step, 0.0)
        ct = cost(trial)
        better = np.isfinite(ct) & (ct < c)
        x = np.where(better[..., None], trial, x)
        c = np.where(better, ct, c)
        lam = np.where(better, lam * 0.1, lam * 10.0)
    return np.where(finite[..., None], x, np.inf), np.where(finite, c, np.inf)


def _plausible(x: FloatArray, cost: FloatArray, s: FloatArray, info: FloatArray, var_scale: FloatArray,
               centre: FloatArray, normal_vec: FloatArray) -> FloatArray:
    """The best-fitting candidate (..., c, 3) and its genuine alternatives; the others become +inf.

    The one ambiguity TDOA geometry leaves is the mirror image across the receivers' best-fit
    plane (``centre``, ``normal_vec``): a candidate on the best one's side is the same fix, less
    well converged, and is dropped. One on the other side is kept when its cost is within
    ``_MIRROR_COST_RATIO`` of the best, or when its noise-free range differences lie within
    ``_MIRROR_SIGMAS`` standard deviations of the best one's (the geometry cannot tell them
    apart). ``info`` is Q^-1 * var_scale (relative sigmas); var_scale (...) restores m^2."""
    best = np.argmin(np.where(np.isfinite(cost), cost, np.inf), axis=-1)
    c_best = np.take_along_axis(cost, best[..., None], -1)
    side = np.einsum("...ci,...i->...c", x - centre[..., None, :], normal_vec)
    side_best = np.take_along_axis(side, best[..., None], -1)
    pred = _predicted_dr(x, s)
    pred_best = np.take_along_axis(pred, best[..., None, None], -2)
    delta = pred - pred_best
    d2 = np.einsum("...i,...ij,...j->...", delta, info[..., None, :, :], delta) / var_scale[..., None]
    mirror = (side * side_best) < 0
    keep = mirror & ((cost <= _MIRROR_COST_RATIO * c_best + 1e-9) | (d2 <= _MIRROR_SIGMAS**2))
    keep = keep | (np.arange(x.shape[-2]) == best[..., None])
    return np.where(keep[..., None] & np.isfinite(x).all(-1, keepdims=True), x, np.inf)


_SURFACE_ITERATIONS = 20  # Levenberg-Marquardt steps of the altitude-constrained fix
_SURFACE_CHI2_MARGIN = 16.0  # candidates this close to the best fit (chi-square) are told apart by the prior


def _on_surface(s_abs: FloatArray, dr: FloatArray, pr: FloatArray | None, sig: FloatArray, fix3d: FloatArray,
                altitude: FloatArray, sigma_altitude: FloatArray) -> FloatArray:
    """The altitude-constrained maximum-likelihood fix (..., 3): TDOA residuals plus the
    pseudo-measurement z = altitude (std sigma_altitude), by Levenberg-Marquardt from the 3-D fix
    and the prior moved onto the surface and from the receivers' centroid and four points one
    receiver spread around it; the start that ends with the lowest cost wins, or, with a prior,
    the one nearest the prior among those within 16 chi-square units of the lowest (+inf where
    no start is finite, or where the constrained geometry is degenerate). Without a prior, a mirror
    ambiguity that the constraint leaves (receivers in a vertical plane) is resolved by cost
    alone: either image may come back."""
    s0 = s_abs[..., 0, :]
    s = s_abs[..., 1:, :] - s0[..., None, :]
    sig_max = sig.max(-1)
    info = _information_dr(np.maximum(sig / sig_max[..., None], _MIN_RELATIVE_SIGMA))
    z_target = altitude - s0[..., 2]
    with np.errstate(over="ignore", divide="ignore"):  # the same cap as the CRLB's (geometry.MAX_ALTITUDE_INFO)
        z_weight = np.minimum((sig_max / sigma_altitude) ** 2, MAX_ALTITUDE_INFO)

    def onto(p: FloatArray) -> FloatArray:
        q = p - s0
        return np.concatenate([q[..., :2], z_target[..., None]], -1)

    centroid = s_abs.mean(-2)
    # the centroid and four points around it one receiver spread away: a set symmetric about a
    # plane through its centroid (collinear receivers) leaves the centroid on a stationary ridge
    spread = np.abs(s).max(axis=(-1, -2))[..., None]
    around = [centroid + spread * np.array(d) for d in ((1.0, 0, 0), (-1.0, 0, 0), (0, 1.0, 0), (0, -1.0, 0))]
    starts = [onto(fix3d), onto(centroid)] + [onto(a) for a in around] + ([onto(pr)] if pr is not None else [])
    with np.errstate(all="ignore"):
        cand, cost = _ml_refine(np.stack(starts, -2), s, dr, info, _SURFACE_ITERATIONS, z_target, z_weight)
        cost = np.where(np.isfinite(cost), cost, np.inf)
        if pr is not None:
            # Far along a hyperbola's asymptotes another minimum can fit the data about as well
            # (a fix 1,900 km off in a paper-ground run): among the candidates within
            # _SURFACE_CHI2_MARGIN (chi-square units; cost = sig_max^2 chi^2) of the best, the
            # one nearest the prior is taken, as the prior tells the two roots of n = 4 apart.
            near = cost <= np.min(cost, -1, keepdims=True) + _SURFACE_CHI2_MARGIN * (sig_max**2)[..., None]
            dist = norm(cand + s0[..., None, :] - pr[..., None, :])
            best = np.argmin(np.where(near & np.isfinite(dist), dist, np.inf), axis=-1)
        else:
            best = np.argmin(cost, axis=-1)
        out = np.take_along_axis(cand, best[..., None, None], -2)[..., 0, :] + s0
        # no fix where even the constrained geometry is degenerate (collinear, coincident receivers)
        finite = np.isfinite(out).all(-1)
        at = np.where(finite[..., None], out, centroid + 1.0)
        ok = finite & np.isfinite(unchecked_gdop(s_abs, at, sig, 0.0, sigma_altitude))
    return np.where(ok[..., None], out, np.inf)


def locate(
    sensors: ArrayLike,
    range_differences: ArrayLike,
    prior: ArrayLike | None = None,
    sigma: ArrayLike | None = None,
    altitude: ArrayLike | None = None,
    sigma_altitude: ArrayLike | None = None,
) -> FloatArray:
    """Emitter position from TDOA range differences.

    Args:
        sensors: (..., n, 3) receiver positions (as the swarm believes them), m; n >= 4, sensor 0
            the reference.
        range_differences: (..., n - 1), dr_i = r_0 - r_i, m.
        prior: optional (..., 3) expected emitter position (tracker prediction), m, used to choose
            between two admissible roots (n = 4) and the side of a coplanar set. Without it the
            candidate nearest the ground plane z = 0 is taken.
        sigma: optional (..., n) per-receiver range std, m (1 m when omitted). For n >= 5 it
            weights the least squares and decides whether the mirror image of the fix across the
            receivers' plane is distinguishable (range differences more than 5 sigma apart) or is
            a second candidate for the prior to choose.
        altitude, sigma_altitude: optional (...) known altitude of the emitter's surface (a
            ground emitter: the terrain height, flat ground z = 0) and its std, m, given together:
            the altitude-constrained maximum-likelihood fix (TDOA residuals plus the
            pseudo-measurement z = altitude), refined by Levenberg-Marquardt from the 3-D fix, the
            prior, the receivers' centroid and four points around it, each moved onto the surface
            (with a prior, the candidate nearest it among those that fit about as well). Receivers at one
            altitude, which leave the 3-D fix's vertical part unobservable, give a good fix here;
            a set degenerate even with the constraint (collinear, coincident) gives +inf.

    Returns:
        (..., 3) fix, m. Where no fix exists (collinear or coincident receivers) the row is +inf:
        never NaN. Where no root is admissible the one violating least is not preferred; the
        finite candidate nearest the prior (or ground) is returned.
    """
    s_abs = real_array("sensors", sensors)
    dr = real_array("range_differences", range_differences)
    if s_abs.ndim < 2 or s_abs.shape[-1] != 3 or s_abs.shape[-2] < 4:
        raise ValueError(f"sensors must have shape (..., n, 3) with n >= 4, got {s_abs.shape}")
    n = s_abs.shape[-2]
    if dr.shape[-1:] != (n - 1,):
        raise ValueError(f"range_differences must have shape (..., {n - 1}), got {dr.shape}")
    if not (np.isfinite(s_abs).all() and np.isfinite(dr).all()):
        raise ValueError("sensors and range_differences must be finite")
    if np.abs(s_abs).max() > _MAX_COORDINATE or np.abs(dr).max(initial=0.0) > _MAX_COORDINATE:
        raise ValueError(f"sensors and range_differences must lie within +-{_MAX_COORDINATE:g} m")
    batch = np.broadcast_shapes(s_abs.shape[:-2], dr.shape[:-1])
    s_abs = np.broadcast_to(s_abs, batch + (n, 3))
    dr = np.broadcast_to(dr, batch + (n - 1,))
    pr = None
    if prior is not None:
        pr = _broadcast("prior", real_array("prior", prior), batch + (3,))
        if not np.isfinite(pr).all():
            raise ValueError("prior must be finite")
    if sigma is None:
        sig = np.ones(batch + (n,))
    else:
        sig = _broadcast("sigma", std_array("sigma", sigma, positive=True), batch + (n,))
    if (altitude is None) != (sigma_altitude is None):
        raise ValueError("altitude and sigma_altitude must be given together (or neither)")
    if altitude is None:
        return unchecked_locate(s_abs, dr, pr, sig)
    alt = _broadcast("altitude", real_array("altitude", altitude), batch)
    sa = _broadcast("sigma_altitude", std_array("sigma_altitude", sigma_altitude, positive=True), batch)
    if not np.isfinite(alt).all() or np.abs(alt).max(initial=0.0) > _MAX_COORDINATE:
        raise ValueError(f"altitude must be finite and within +-{_MAX_COORDINATE:g} m")
    return unchecked_locate(s_abs, dr, pr, sig, alt, sa)


def _broadcast(name: str, a: FloatArray, shape: tuple[int, ...]) -> FloatArray:
    try:
        return np.broadcast_to(a, shape)
    except ValueError:
        raise ValueError(f"{name} of shape {a.shape} must broadcast to {shape}") from None


def unchecked_locate(s_abs: FloatArray, dr: FloatArray, pr: FloatArray | None, sig: FloatArray,
                     altitude: FloatArray | None = None, sigma_altitude: FloatArray | None = None) -> FloatArray:
    """:func:`locate` on validated, broadcast inputs: sensors (..., n, 3), dr (..., n - 1),
    prior (..., 3) or None, sigma (..., n); altitude and sigma_altitude (...) or None."""
    if altitude is not None:
        batch = s_abs.shape[:-2]
        fix3d = unchecked_locate(s_abs, dr, pr, sig)
        return _on_surface(s_abs, dr, pr, sig, fix3d, np.broadcast_to(altitude, batch),
                           np.broadcast_to(sigma_altitude, batch))
    n = s_abs.shape[-2]
    batch = s_abs.shape[:-2]
    s0 = s_abs[..., 0, :]
    s = s_abs[..., 1:, :] - s0[..., None, :]
    scale = np.abs(s).max(axis=(-1, -2))
    tol = 1e-9 * (scale + np.abs(dr).max(-1)) + 1e-9
    if n == 4:  # |det| against the product of the row norms: the sine of the solid angle
        adj, det = _inverse3(s)
        coplanar = np.abs(det) <= _COPLANAR_RTOL * np.prod(norm(s), axis=-1)
    else:
        sv = np.linalg.svd(s, compute_uv=False)
        coplanar = sv[..., 2] <= _COPLANAR_RTOL * sv[..., 0]

    if n == 4:
        with np.errstate(all="ignore"):  # near-singular A overflows; the coplanar path replaces those
            cand, ok = _closed_form4(s, dr, tol, adj, det)
        info = None
    else:
        # Weighted least squares is invariant to a common scale of the weights: work with
        # relative sigmas (largest 1) so that neither tiny nor huge sigmas under- or overflow,
        # floored at _MIN_RELATIVE_SIGMA so that the normal equations keep their digits.
        sig_max = sig.max(-1)
        info = _information_dr(np.maximum(sig / sig_max[..., None], _MIN_RELATIVE_SIGMA))
        # Best-fit plane of all receivers (S_0 = origin plus the offsets s).
        pts = np.concatenate([np.zeros_like(s[..., :1, :]), s], -2)
        centre = pts.mean(-2)
        normal_vec = np.linalg.svd(pts - centre[..., None, :], full_matrices=False)[2][..., 2, :]
        with np.errstate(all="ignore"):
            cand = _chan_ho(s, dr, info, centre, normal_vec) if (~coplanar).any() else np.full(batch + (2, 3), np.inf)
    if n > 4 and coplanar.any():
        _, _, vt = np.linalg.svd(s, full_matrices=False)
        with np.errstate(all="ignore"):
            x_cp, _ = _coplanar(s, dr, vt, info, tol)
        cand = np.where(coplanar[..., None, None], x_cp, cand)
    if n == 4:
        # Nearly coplanar sets (the sine of the solid angle below _NEAR_COPLANAR): the closed
        # form's quadratic carries |A^-1|^2 and the coplanar branch ignores the set's thickness,
        # so both keep few digits (km off at 1e-8 on exact data). Newton on the three TDOA
        # equations, from the closed form's roots and from the coplanar branch's two sides,
        # restores them; starts that stay stuck (on the plane, where the normal direction is
        # stationary) fit far worse than the roots and are dropped.
        # The coplanar sets are among them: the in-plane solve replaces their closed form.
        near = np.abs(det) <= _NEAR_COPLANAR * np.prod(norm(s), axis=-1)
        if near.any():
            _, _, vt = np.linalg.svd(s, full_matrices=False)
            with np.errstate(all="ignore"):
                x_cp, ok_cp = _coplanar(s, dr, vt, None, tol)
            cand = np.where(coplanar[..., None, None], x_cp, cand)
            ok = np.where(coplanar[..., None], ok_cp, ok)
            with np.errstate(all="ignore"):
                starts = np.concatenate([cand, x_cp], -2)  # (..., 4, 3)
                refined, cost = _ml_refine(starts, s, dr, _information_dr(np.ones(batch + (4,))), _NEAR_ITERATIONS)
                # an exact root fits to rounding (cost ~ (1e-12 scale)^2); 1 mm^2 is far above that
                fits = cost <= 4.0 * np.min(cost, axis=-1, keepdims=True) + 1e-6
                ok_ref = fits & _admissible(refined, dr, tol)  # r_0 = |x| >= 0 by construction
            pad = np.full(cand.shape, np.inf)
            cand = np.where(near[..., None, None], refined, np.concatenate([cand, pad], -2))
            ok = np.where(near[..., None], ok_ref, np.concatenate([ok, np.zeros(ok.shape, dtype=bool)], -1))
    if n > 4:
        # Maximum-likelihood refinement of every candidate (and of the prior, a start that lies
        # in the right basin when the closed forms land in a wrong one), then the genuine
        # alternatives among them: the prior (or the ground) chooses below.
        if pr is not None:
            cand = np.concatenate([cand, (pr - s0)[..., None, :]], -2)
        with np.errstate(all="ignore"):
            cand, cost = _ml_refine(cand, s, dr, info)
            cand = _plausible(cand, cost, s, info, sig_max * sig_max, centre, normal_vec)
            ok = _admissible(cand, dr, tol)
    with np.errstate(all="ignore"):
        out = _pick(cand, ok, pr, s0)
    return np.where(np.isfinite(out).all(-1, keepdims=True), out, np.inf)

"""The compiled (numba) simulation step: :func:`tdoa_env.core.sim.step_state` for B swarms in two
kernel calls instead of ~150 numpy calls, for the scenarios it covers
(:func:`tdoa_env.core.sim.compiled_covers`). numba alone: nothing here needs SciPy.

The numpy step in :mod:`~tdoa_env.core.sim` is the definition and stays the reference; this is
the same arithmetic in loops, stage by stage (docs/performance.md, "The compiled step"):

- :func:`advance` (stages 1-5 up to the fix): the UAVs' motion and limits, the tracker's
  prediction, the set ("best": the ranking kernels of :mod:`._rank` at the prediction, the very
  code the numpy path calls; a given set for "fixed" and "scores"), the emitter's motion, the
  TDOA measurement from the pre-drawn noise and the closed-form fix of four receivers with its
  choice of root by the prior. A set within ``_NEAR_COPLANAR`` of coplanar is flagged: the
  caller solves those rows with the numpy locator (its refinement of nearly coplanar sets).
- :func:`finish`, stages 5-6: :func:`fix_covariance`, the fix's CRLB; :func:`track_update`, the
  gated Kalman update with its restart; :func:`outputs`, the GDOP at the truth and at the
  prediction, the errors and the per-UAV constraint flags.

Covered: sets of four (no ``n_select_max``), synchronised clocks without NLOS or beacon, the
ordinary locator, no altitude constraint; constant or range noise, receiver classes, every
emitter motion, selections "best", "fixed" and "scores". Every other scenario (and selection
"screened") runs the numpy step.

The operations are the numpy step's, in its order: sums of three in the order numpy's einsum
takes here, (0 + 2) + 1 (:func:`_dot3`, so :func:`_norm3` is ``_util.norm``), sums over the
receivers in sequence. So the compiled step gives the numpy step's bits in everything but the
tracker: every other field of 10^4 random steps of every covered variant is equal, and so are
the recorded v0 episodes (``tests/test_compiled_step.py``). The orders are this numpy's (2.x, on
x86-64): a numpy that sums otherwise would move both steps' results in the last bit, and the
test would say so. The Kalman update's inverse and products are LAPACK and BLAS calls in numpy,
whose orders a kernel cannot follow (numba reaches BLAS only through SciPy, no core dependency),
so :func:`track_update` is loops, and the track's mean and covariance agree with numpy's within
a bound of eps times the innovation covariance's condition number (the test states it). From
the next step on, what reads the track (the set ranked at the prediction, the fix's root
chosen by it, the GDOP there, the observation) carries that difference (docs/performance.md).
"""

from __future__ import annotations

import math

import numpy as np

from ._rank import features, njit, rank_all, sym3_adjugate
from .config import MAX_SCENARIO_SIGMA as _MAX_SIGMA
from .locate import _NEAR_COPLANAR  # below it the numpy locator refines the roots (the rows flagged here)


@njit(inline="always")
def _wrap(a: float) -> float:
    return (a + np.pi) % (2 * np.pi) - np.pi


@njit(inline="always")
def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@njit(inline="always")
def _dot3(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> float:
    """A dot product of length 3 in the order numpy's einsum sums one here, (0 + 2) + 1, so that
    the compiled step rounds as the numpy step does (tests/test_compiled_step.py)."""
    return (a0 * b0 + a2 * b2) + a1 * b1


@njit(inline="always")
def _norm3(x: float, y: float, z: float) -> float:
    """``_util.norm`` of one vector: sqrt of the einsum-ordered sum of squares."""
    return np.sqrt(_dot3(x, y, z, x, y, z))


@njit(inline="always")
def _timing(base: float, dist: float, range_model: bool, ref: float, exponent: float) -> float:
    """A receiver's timing std (m) at range ``dist``: ``sim._timing_std`` for one receiver."""
    if not range_model:
        return base
    ratio = (max(dist, 1e-9) / ref) ** exponent
    v = base * ratio if base > 0 else 0.0
    return min(v, _MAX_SIGMA)


@njit()
def _set_info(s: np.ndarray, x: np.ndarray, base: np.ndarray, sigma_pos: float, range_model: bool,
              ref: float, exponent: float, out: np.ndarray) -> tuple[float, float, bool]:
    """Adjugate (xx, yy, zz, xy, xz, yz) into ``out``, determinant and degeneracy of the relative
    information of receivers ``s`` (n, 3) seeing ``x`` (3,), with timing bases ``base`` (n,):
    geometry._prepare, _info_elements and _inverse_parts. Returns (det, scale, degenerate)."""
    n = s.shape[0]
    u = np.empty((n, 3))
    var = np.empty(n)
    coincident = False
    for j in range(n):
        dx = x[0] - s[j, 0]
        dy = x[1] - s[j, 1]
        dz = x[2] - s[j, 2]
        r = _norm3(dx, dy, dz)
        if r == 0.0:
            coincident = True
            rr = 1.0
        else:
            rr = r
        u[j, 0], u[j, 1], u[j, 2] = dx / rr, dy / rr, dz / rr
        st = _timing(base[j], r, range_model, ref, exponent)
        var[j] = st * st + sigma_pos * sigma_pos
    scale = var.max()
    w = np.empty(n)
    for j in range(n):
        w[j] = (scale / (var[j] if var[j] > 0 else 1.0)) if scale > 0 else 1.0
    sw = 0.0
    bx = by = bz = 0.0
    for j in range(n):
        sw += w[j]
        bx += w[j] * u[j, 0]
        by += w[j] * u[j, 1]
        bz += w[j] * u[j, 2]
    bx, by, bz = bx / sw, by / sw, bz / sw
    gxx = gyy = gzz = gxy = gxz = gyz = 0.0
    for j in range(n):
        cx, cy, cz = u[j, 0] - bx, u[j, 1] - by, u[j, 2] - bz
        gxx += w[j] * cx * cx
        gyy += w[j] * cy * cy
        gzz += w[j] * cz * cz
        gxy += w[j] * cx * cy
        gxz += w[j] * cx * cz
        gyz += w[j] * cy * cz
    axx, ayy, azz, axy, axz, ayz, det, threshold = sym3_adjugate(gxx, gyy, gzz, gxy, gxz, gyz)
    degenerate = not (det > threshold) or det == np.inf or coincident
    out[0], out[1], out[2], out[3], out[4], out[5] = axx, ayy, azz, axy, axz, ayz
    return det, scale, degenerate


@njit()
def _gdop(s: np.ndarray, x: np.ndarray, base: np.ndarray, sigma_pos: float, range_model: bool, ref: float,
          exponent: float, adj: np.ndarray) -> float:
    det, scale, degenerate = _set_info(s, x, base, sigma_pos, range_model, ref, exponent, adj)
    if degenerate:
        return np.inf
    tr = (adj[0] + adj[1] + adj[2]) / det
    return np.sqrt(max(tr, 0.0) * scale)


@njit()
def _locate4(b: np.ndarray, dr: np.ndarray, prior: np.ndarray, out: np.ndarray) -> bool:
    """The fix of four believed receivers ``b`` (4, 3) from ``dr`` (3,) with the prior (3,) into
    ``out`` (3,) (+inf: none), as locate.unchecked_locate computes it for a set that is not nearly
    coplanar; returns True (``out`` untouched) for a nearly coplanar set, which the caller solves."""
    s = np.empty((3, 3))
    scale = 0.0
    for i in range(3):
        for c in range(3):
            s[i, c] = b[i + 1, c] - b[0, c]
            scale = max(scale, abs(s[i, c]))
    drmax = max(abs(dr[0]), max(abs(dr[1]), abs(dr[2])))
    tol = 1e-9 * (scale + drmax) + 1e-9
    a00, a01, a02 = s[0, 0], s[0, 1], s[0, 2]
    a10, a11, a12 = s[1, 0], s[1, 1], s[1, 2]
    a20, a21, a22 = s[2, 0], s[2, 1], s[2, 2]
    adj = np.empty((3, 3))
    adj[0, 0] = a11 * a22 - a12 * a21
    adj[1, 0] = a12 * a20 - a10 * a22
    adj[2, 0] = a10 * a21 - a11 * a20
    adj[0, 1] = a02 * a21 - a01 * a22
    adj[1, 1] = a00 * a22 - a02 * a20
    adj[2, 1] = a01 * a20 - a00 * a21
    adj[0, 2] = a01 * a12 - a02 * a11
    adj[1, 2] = a02 * a10 - a00 * a12
    adj[2, 2] = a00 * a11 - a01 * a10
    det = a00 * adj[0, 0] + a01 * adj[1, 0] + a02 * adj[2, 0]
    prod = _norm3(a00, a01, a02) * _norm3(a10, a11, a12) * _norm3(a20, a21, a22)
    if abs(det) <= _NEAR_COPLANAR * prod or not (abs(det) <= np.inf):
        return True
    d = np.empty(3)
    for i in range(3):
        d[i] = 0.5 * (_dot3(s[i, 0], s[i, 1], s[i, 2], s[i, 0], s[i, 1], s[i, 2]) - dr[i] * dr[i])
    nv = np.empty(3)
    mv = np.empty(3)
    for i in range(3):
        nv[i] = _dot3(adj[i, 0], adj[i, 1], adj[i, 2], dr[0], dr[1], dr[2]) / det
        mv[i] = _dot3(adj[i, 0], adj[i, 1], adj[i, 2], d[0], d[1], d[2]) / det
    q0 = _dot3(nv[0], nv[1], nv[2], nv[0], nv[1], nv[2]) - 1.0
    q1 = 2.0 * _dot3(nv[0], nv[1], nv[2], mv[0], mv[1], mv[2])
    q2 = _dot3(mv[0], mv[1], mv[2], mv[0], mv[1], mv[2])
    disc = q1 * q1 - 4.0 * q0 * q2
    sq = np.sqrt(max(disc, 0.0))
    quad = abs(q0) > 1e-12 * (abs(q1) + 1e-300) / (np.sqrt(abs(q2)) + 1e-300)
    q = -0.5 * (q1 + math.copysign(sq, q1))
    if quad:
        r_a = q / q0
        r_b = q2 / q
        if disc < 0:
            r_a = -0.5 * q1 / q0
            r_b = r_a
    else:
        r_a = -q2 / q1
        r_b = r_a
    best = -1
    best_score = np.inf
    cand = np.empty((2, 3))
    usable = np.zeros(2, dtype=np.bool_)
    finite = np.zeros(2, dtype=np.bool_)
    for c in range(2):
        root = r_a if c == 0 else r_b
        ok = root >= -tol and np.isfinite(root)
        for i in range(3):
            cand[c, i] = nv[i] * root + mv[i] + b[0, i]
            ok = ok and (root - dr[i]) >= -tol
        finite[c] = np.isfinite(cand[c, 0]) and np.isfinite(cand[c, 1]) and np.isfinite(cand[c, 2])
        usable[c] = ok and finite[c]
    if not (usable[0] or usable[1]):
        usable[0], usable[1] = finite[0], finite[1]
    for c in range(2):
        score = _norm3(cand[c, 0] - prior[0], cand[c, 1] - prior[1], cand[c, 2] - prior[2])
        if usable[c] and np.isfinite(score) and score < best_score:
            best_score = score
            best = c
    if best < 0:  # numpy's argmin of two infinite scores
        best = 0
    if not (usable[0] or usable[1]) or not finite[best]:
        out[:] = np.inf
    else:
        for c in range(3):  # element by element: an array-to-array slice assignment costs numba ~4 s to compile
            out[c] = cand[best, c]
    return False


@njit(inline="always")
def _move(p, s0, h0, c0, a, par, out_p, out_s, out_h, out_c, i):
    """One UAV's step (motion.uav_step): the commands ``a`` (3,) on speed ``s0``, heading ``h0``
    and climb ``c0`` from position ``p`` (3,) into ``out_p`` (3,) and ``out_s[0, i]``,
    ``out_h[0, i]``, ``out_c[0, i]`` (``par``: the motion scalars of :data:`ADVANCE_PARAMS`)."""
    dt, dv_max, v_min, v_max, dtheta_max, dvz_max, vz_max = par[4], par[5], par[6], par[7], par[8], par[9], par[10]
    z_min, z_max = par[11], par[12]
    s = _clip(s0 + a[0] * dv_max, v_min, v_max)
    h = _wrap(h0 + a[1] * dtheta_max)
    c = _clip(c0 + a[2] * dvz_max, -vz_max, vz_max)
    out_p[0] = p[0] + dt * (s * np.cos(h))
    out_p[1] = p[1] + dt * (s * np.sin(h))
    z = p[2] + dt * c
    if z < z_min or z > z_max:
        c = 0.0
    out_p[2] = _clip(z, z_min, z_max)
    out_s[0, i] = s
    out_h[0, i] = h
    out_c[0, i] = c


ADVANCE_PARAMS = ("sigma_pos", "range_model", "noise_reference_range", "noise_range_exponent", "dt", "dv_max",
                  "v_min", "v_max", "dtheta_max", "dvz_max", "vz_max", "z_min", "z_max", "emitter_speed",
                  "emitter_turn_std", "q_pos", "q_cross", "q_vel")
"""The scalars of :func:`advance`, in the order of its ``par`` array (one argument: a numba call
pays per argument); ``q_*``: the process noise's blocks (tracker.cv_process_noise)."""
FINISH_PARAMS = ("sigma_pos", "range_model", "noise_reference_range", "noise_range_exponent", "min_separation",
                 "comm_range")
"""The scalars of :func:`fix_covariance` and :func:`outputs`, in the order of their ``par`` array."""


@njit(nogil=True)  # without the GIL: a step's parts can run on several threads (sim.step_state's executor)
def advance(pos, speed, heading, climb, step, e_pos, e_heading, mean, cov, given, use_given, action, toa,
            pos_noise, turn, base, k, e_model, waypoints, cum, seg, par):
    """Stages 1-5 up to the fix for B swarms (shapes as :class:`~tdoa_env.core.sim.SwarmState`;
    ``given`` (B, k) the set when ``use_given``, else the best at the prediction; ``par`` the
    scalars of :data:`ADVANCE_PARAMS`). Returns the moved UAVs (pos, speed, heading, climb), the
    step, the predicted track (mean, cov), the set, the emitter (pos, heading), the believed
    receivers (B, k, 3), the range differences (B, k - 1), the fix (B, 3) and the rows (B,) bool
    whose set is nearly coplanar (fix unset)."""
    sigma_pos, range_model, ref, exponent = par[0], par[1] > 0, par[2], par[3]
    dt, e_speed, turn_std = par[4], par[13], par[14]
    q = np.zeros((6, 6))
    for j in range(3):
        q[j, j] = par[15]
        q[j, j + 3] = par[16]
        q[j + 3, j] = par[16]
        q[j + 3, j + 3] = par[17]
    nb, m, _ = pos.shape
    n_pos = np.empty_like(pos)
    n_speed = np.empty_like(speed)
    n_heading = np.empty_like(heading)
    n_climb = np.empty_like(climb)
    n_step = step + 1
    n_mean = np.empty_like(mean)
    n_cov = np.empty_like(cov)
    for b in range(nb):
        for i in range(m):
            _move(pos[b, i], speed[b, i], heading[b, i], climb[b, i], action[b, i], par, n_pos[b, i], n_speed[b:b + 1],
                  n_heading[b:b + 1], n_climb[b:b + 1], i)
        for j in range(3):
            n_mean[b, j] = mean[b, j] + dt * mean[b, j + 3]
            n_mean[b, j + 3] = mean[b, j + 3]
        p = cov[b].copy()
        for r in range(3):
            for c in range(6):
                p[r, c] += dt * p[r + 3, c]
        for r in range(6):
            for c in range(3):
                p[r, c] += dt * p[r, c + 3]
        for r in range(6):
            for c in range(6):
                n_cov[b, r, c] = p[r, c] + q[r, c]
    if use_given:
        sel = given.copy()
    else:
        pred = np.ascontiguousarray(n_mean[:, :3])
        w = np.empty((nb, m))
        for b in range(nb):
            vmax = 0.0
            for i in range(m):
                dist = _norm3(pred[b, 0] - n_pos[b, i, 0], pred[b, 1] - n_pos[b, i, 1], pred[b, 2] - n_pos[b, i, 2])
                st = _timing(base[i], dist, range_model, ref, exponent)
                w[b, i] = st * st + sigma_pos * sigma_pos
                vmax = max(vmax, w[b, i])
            for i in range(m):
                w[b, i] = (vmax / (w[b, i] if w[b, i] > 0 else 1.0)) if vmax > 0 else 1.0
        feats, bad = features(n_pos, pred, w)
        sets, _ = rank_all(feats, bad, np.zeros(nb), k, 1)
        sel = sets[:, 0, :].copy()
    n_epos = np.empty_like(e_pos)
    n_ehead = e_heading.copy()
    believed = np.empty((nb, k, 3))
    dr = np.empty((nb, k - 1))
    fix = np.empty((nb, 3))
    near = np.zeros(nb, dtype=np.bool_)
    r = np.empty(k)
    sens = np.empty((k, 3))
    for b in range(nb):
        if e_model == 0:  # waypoints
            wn = waypoints.shape[0]
            if wn == 1:
                for j in range(3):
                    n_epos[b, j] = waypoints[0, j]
            else:
                dist = _clip(e_speed * (n_step[b] * dt), 0.0, cum[wn - 1])
                kk = np.searchsorted(cum, dist, side="right") - 1
                kk = min(max(kk, 0), wn - 2)
                frac = (dist - cum[kk]) / seg[kk] if seg[kk] > 0 else 0.0
                for j in range(3):
                    n_epos[b, j] = waypoints[kk, j] + frac * (waypoints[kk + 1, j] - waypoints[kk, j])
        elif e_model == 1:  # static
            for j in range(3):
                n_epos[b, j] = waypoints[0, j]
        else:  # random
            h = _wrap(e_heading[b] + turn_std * turn[b])
            n_ehead[b] = h
            n_epos[b, 0] = e_pos[b, 0] + e_speed * dt * np.cos(h)
            n_epos[b, 1] = e_pos[b, 1] + e_speed * dt * np.sin(h)
            n_epos[b, 2] = e_pos[b, 2]
        for j in range(k):
            u = sel[b, j]
            for c in range(3):
                sens[j, c] = n_pos[b, u, c]
            dist = _norm3(n_epos[b, 0] - sens[j, 0], n_epos[b, 1] - sens[j, 1], n_epos[b, 2] - sens[j, 2])
            r[j] = dist + _timing(base[u], dist, range_model, ref, exponent) * toa[b, j]
            for c in range(3):
                believed[b, j, c] = sens[j, c] + sigma_pos * pos_noise[b, j, c]
        for j in range(k - 1):
            dr[b, j] = r[0] - r[j + 1]
        near[b] = _locate4(believed[b], dr[b], n_mean[b, :3], fix[b])
    return n_pos, n_speed, n_heading, n_climb, n_step, n_mean, n_cov, sel, n_epos, n_ehead, believed, dr, fix, near


@njit()
def fix_covariance(sel, believed, fix, base, par):
    """The fix covariance (B, 3, 3): the CRLB of the believed receivers at the fix (at their
    centroid 1 m down where there is none, then +inf), as sim._measure builds it (``par`` the
    scalars of :data:`FINISH_PARAMS`)."""
    sigma_pos, range_model, ref, exponent = par[0], par[1] > 0, par[2], par[3]
    nb, k = sel.shape
    fix_cov = np.empty((nb, 3, 3))
    adj = np.empty(6)
    mb = np.empty(k)
    at = np.empty(3)
    for b in range(nb):
        for j in range(k):
            mb[j] = base[sel[b, j]]
        ok = np.isfinite(fix[b, 0]) and np.isfinite(fix[b, 1]) and np.isfinite(fix[b, 2])
        if ok:
            for c in range(3):
                at[c] = fix[b, c]
        else:  # the believed receivers' centroid, 1 m down
            for c in range(3):
                acc = 0.0
                for j in range(k):
                    acc += believed[b, j, c]
                at[c] = acc / k
            at[2] += -1.0
        det, scale, degenerate = _set_info(believed[b], at, mb, sigma_pos, range_model, ref, exponent, adj)
        rc = fix_cov[b]
        if not ok:
            rc[:] = np.inf
        elif degenerate:
            rc[:] = 0.0
            for c in range(3):
                rc[c, c] = np.inf
        else:
            f = scale / det
            rc[0, 0], rc[1, 1], rc[2, 2] = adj[0] * f, adj[1] * f, adj[2] * f
            rc[0, 1] = rc[1, 0] = adj[3] * f
            rc[0, 2] = rc[2, 0] = adj[4] * f
            rc[1, 2] = rc[2, 1] = adj[5] * f
    return fix_cov


@njit()
def outputs(pos, predicted, track, sel, e_pos, fix, base, zones, par):
    """Stage 6: the GDOP (m) of the set's true receivers at the truth and at ``predicted`` (B, 3),
    the fix and track (B, 6) errors, and the per-UAV (separation, comm, no_fly) flags (``par``
    the scalars of :data:`FINISH_PARAMS`)."""
    sigma_pos, range_model, ref, exponent = par[0], par[1] > 0, par[2], par[3]
    min_sep, comm_range = par[4], par[5]
    nb, m, _ = pos.shape
    k = sel.shape[1]
    g_true = np.empty(nb)
    g_est = np.empty(nb)
    fix_err = np.empty(nb)
    track_err = np.empty(nb)
    sep = np.zeros((nb, m), dtype=np.bool_)
    comm = np.zeros((nb, m), dtype=np.bool_)
    nofly = np.zeros((nb, m), dtype=np.bool_)
    adj = np.empty(6)
    mb = np.empty(k)
    sens = np.empty((k, 3))
    for b in range(nb):
        for j in range(k):
            mb[j] = base[sel[b, j]]
            for c in range(3):
                sens[j, c] = pos[b, sel[b, j], c]
        g_true[b] = _gdop(sens, e_pos[b], mb, sigma_pos, range_model, ref, exponent, adj)
        g_est[b] = _gdop(sens, predicted[b], mb, sigma_pos, range_model, ref, exponent, adj)
        fe = _norm3(fix[b, 0] - e_pos[b, 0], fix[b, 1] - e_pos[b, 1], fix[b, 2] - e_pos[b, 2])
        fix_err[b] = fe if np.isfinite(fe) else np.inf
        track_err[b] = _norm3(track[b, 0] - e_pos[b, 0], track[b, 1] - e_pos[b, 1], track[b, 2] - e_pos[b, 2])
        for i in range(m):
            nearest = np.inf
            for j in range(m):
                if j != i:
                    d = _norm3(pos[b, i, 0] - pos[b, j, 0], pos[b, i, 1] - pos[b, j, 1], pos[b, i, 2] - pos[b, j, 2])
                    nearest = min(nearest, d)
            sep[b, i] = nearest < min_sep
            comm[b, i] = nearest > comm_range
            for zi in range(zones.shape[0]):
                if math.hypot(pos[b, i, 0] - zones[zi, 0], pos[b, i, 1] - zones[zi, 1]) < zones[zi, 2]:
                    nofly[b, i] = True
    return g_true, g_est, fix_err, track_err, sep, comm, nofly


TRACK_PARAMS = ("gate", "max_misses", "init_speed_std")
"""The scalars of :func:`track_update`, in its ``tpar``'s order (:class:`~tdoa_env.core.config.TrackerConfig`)."""


@njit()
def _solve3(s: np.ndarray, out: np.ndarray) -> bool:
    """``out`` (3, 3) = s^-1 by LU with partial pivoting (the algorithm of LAPACK's ``gesv`` on the
    identity, which ``np.linalg.inv`` calls: the pivot the first of the largest magnitudes, the
    column below it scaled by the pivot's reciprocal, the substitutions by the diagonal's
    reciprocals; not its rounding, which is OpenBLAS's). False (``out`` unwritten) where a pivot
    is exactly 0. An exactly singular ``s`` can meet a zero pivot in one LU and a tiny one in
    the other, so where ``np.linalg.inv`` raises this may return a huge inverse, and the
    reverse; the innovation covariance of a positive semidefinite track covariance and a
    positive definite CRLB is positive definite and never singular."""
    a = np.empty((3, 3))
    for i in range(3):  # element by element: a slice assignment costs numba seconds to compile
        for j in range(3):
            a[i, j] = s[i, j]
    perm = np.arange(3)
    for j in range(3):
        piv, big = j, abs(a[j, j])
        for i in range(j + 1, 3):
            if abs(a[i, j]) > big:
                piv, big = i, abs(a[i, j])
        if a[piv, j] == 0.0:
            return False
        if piv != j:
            for c in range(3):
                a[j, c], a[piv, c] = a[piv, c], a[j, c]
            perm[j], perm[piv] = perm[piv], perm[j]
        r = 1.0 / a[j, j]
        for i in range(j + 1, 3):
            a[i, j] *= r
            for c in range(j + 1, 3):
                a[i, c] -= a[i, j] * a[j, c]
    for col in range(3):  # the identity's columns, permuted: L y = P e_col, then U x = y
        y = np.zeros(3)
        for i in range(3):
            acc = 1.0 if perm[i] == col else 0.0
            for c in range(i):
                acc -= a[i, c] * y[c]
            y[i] = acc
        for i in range(2, -1, -1):
            acc = y[i]
            for c in range(i + 1, 3):
                acc -= a[i, c] * out[c, col]
            out[i, col] = acc * (1.0 / a[i, i])
    return True


@njit()
def track_update(mean, cov, fix, fix_cov, misses, tpar):
    """The tracker's step (``sim._track_update``: ``tracker.kf_update``'s gated Joseph-form update
    of the predicted track ``mean`` (B, 6), ``cov`` (B, 6, 6) by the fixes (B, 3) with their CRLB
    (B, 3, 3), then a restart from the fix of a track that rejected ``max_misses`` in a row;
    ``tpar``: :data:`TRACK_PARAMS`). Returns the new mean, cov, accepted (B,), misses (B,) and
    singular (B,): rows where :func:`_solve3` met a zero pivot, which the caller hands to the
    numpy update (it raises where ``np.linalg.inv`` does).

    The same operations as the numpy update, but not its bits: its inverse and products are LAPACK
    and BLAS calls, which sum in their own orders. Both are backward stable, so they differ by
    rounding amplified by the innovation covariance's condition number
    (``tests/test_compiled_step.py`` states and checks the bound), and the gate decides alike
    except where the normalised innovation is within that rounding of the gate."""
    gate, max_misses, speed_var = tpar[0], int(tpar[1]), tpar[2] * tpar[2]
    nb = mean.shape[0]
    new_mean = mean.copy()
    new_cov = cov.copy()
    accepted = np.zeros(nb, dtype=np.bool_)
    out_misses = np.empty(nb, dtype=np.int64)
    singular = np.zeros(nb, dtype=np.bool_)
    s = np.empty((3, 3))
    s_inv = np.empty((3, 3))
    innov = np.empty(3)
    gain = np.empty((6, 3))
    ikh = np.empty((6, 6))
    left = np.empty((6, 6))
    joseph = np.empty((6, 6))
    kr = np.empty((6, 3))
    for b in range(nb):
        finite = True
        for i in range(3):
            finite = finite and np.isfinite(fix[b, i])
            for j in range(3):
                finite = finite and np.isfinite(fix_cov[b, i, j])
        ok = False
        if finite:
            for i in range(3):
                innov[i] = fix[b, i] - mean[b, i]
                for j in range(3):
                    s[i, j] = cov[b, i, j] + fix_cov[b, i, j]
            if not _solve3(s, s_inv):
                singular[b] = True
                continue
            nis = 0.0
            for i in range(3):
                for j in range(3):
                    nis += innov[i] * s_inv[i, j] * innov[j]
            ok = nis <= gate
        if ok:
            for i in range(6):
                for j in range(3):
                    acc = 0.0
                    for c in range(3):
                        acc += cov[b, i, c] * s_inv[c, j]
                    gain[i, j] = acc
            for i in range(6):
                acc = 0.0
                for j in range(3):
                    acc += gain[i, j] * innov[j]
                new_mean[b, i] = mean[b, i] + acc
            for i in range(6):
                for j in range(6):
                    ikh[i, j] = (1.0 if i == j else 0.0) - (gain[i, j] if j < 3 else 0.0)
            for i in range(6):
                for j in range(6):
                    acc = 0.0
                    for c in range(6):
                        acc += ikh[i, c] * cov[b, c, j]
                    left[i, j] = acc
                for j in range(3):
                    acc = 0.0
                    for c in range(3):
                        acc += gain[i, c] * fix_cov[b, c, j]
                    kr[i, j] = acc
            for i in range(6):
                for j in range(6):
                    acc = 0.0
                    for c in range(6):
                        acc += left[i, c] * ikh[j, c]
                    noise = 0.0
                    for c in range(3):
                        noise += kr[i, c] * gain[j, c]
                    joseph[i, j] = acc + noise
            for i in range(6):
                for j in range(6):
                    new_cov[b, i, j] = 0.5 * (joseph[i, j] + joseph[j, i])
        accepted[b] = ok
        out_misses[b] = 0 if ok else misses[b] + 1
        if out_misses[b] >= max_misses and finite:  # restart from the (finite) fix
            for i in range(3):
                new_mean[b, i] = fix[b, i]
                new_mean[b, i + 3] = 0.0
            for i in range(6):
                for j in range(6):
                    new_cov[b, i, j] = 0.0
            for i in range(3):
                for j in range(3):
                    new_cov[b, i, j] = fix_cov[b, i, j]
                new_cov[b, i + 3, i + 3] = speed_var
            out_misses[b] = 0
            accepted[b] = True
    return new_mean, new_cov, accepted, out_misses, singular


@njit()
def finish(pos, selected, believed, fix, e_pos, mean, cov, misses, base, zones, fin, tpar):
    """Stages 5-6 in one call: :func:`fix_covariance`, :func:`track_update` and :func:`outputs`
    (the predicted track ``mean`` (B, 6), ``cov`` (B, 6, 6)). Returns fix_cov, the tracker's five
    results and the seven of :func:`outputs`."""
    fix_cov = fix_covariance(selected, believed, fix, base, fin)
    new_mean, new_cov, accepted, new_misses, singular = track_update(mean, cov, fix, fix_cov, misses, tpar)
    predicted = np.ascontiguousarray(mean[:, :3])
    g_true, g_est, fix_err, track_err, sep, comm, nofly = outputs(pos, predicted, new_mean, selected, e_pos, fix,
                                                                  base, zones, fin)
    return (fix_cov, new_mean, new_cov, accepted, new_misses, singular, g_true, g_est, fix_err, track_err, sep,
            comm, nofly)


@njit()
def rollout(pos, speed, heading, climb, actions, path, base, par):
    """The planners' rollout: N sets of k UAVs (pos (N, k, 3), speed, heading, climb (N, k))
    holding their commands ``actions`` (N, k, 3) for H steps against the predicted emitter
    ``path`` (H, 3). Returns the positions after each step (H, N, k, 3) and the sets' GDOP there
    (H, N), m, ``base`` (N, k) the members' timing bases (``par``: :data:`ADVANCE_PARAMS`, as
    :func:`sim.rollout_gdop` builds it)."""
    sigma_pos, range_model, ref, exponent = par[0], par[1] > 0, par[2], par[3]
    n, k, _ = pos.shape
    horizon = path.shape[0]
    out_p = np.empty((horizon, n, k, 3))
    out_g = np.empty((horizon, n))
    p = pos.copy()
    s = speed.copy()
    h = heading.copy()
    c = climb.copy()
    adj = np.empty(6)
    for t in range(horizon):
        for r in range(n):
            for i in range(k):
                _move(p[r, i], s[r, i], h[r, i], c[r, i], actions[r, i], par, out_p[t, r, i], s[r:r + 1], h[r:r + 1],
                      c[r:r + 1], i)
            out_g[t, r] = _gdop(out_p[t, r], path[t], base[r], sigma_pos, range_model, ref, exponent, adj)
        p = out_p[t]
    return out_p, out_g

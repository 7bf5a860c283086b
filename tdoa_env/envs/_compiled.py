"""The compiled (numba) form of the observations' features (the envs' ``compiled=True``; loaded
on first use), each of B episodes in one call instead of ~40-150 numpy calls:
:func:`slot_features` gives :func:`~tdoa_env.envs.observations.uav_features` and
:func:`~tdoa_env.envs.observations.global_features` (the fixed slots), :func:`relative_rows`
:func:`~tdoa_env.envs.observations.relative_features` and :func:`local_rows`
:func:`~tdoa_env.envs.observations.local_features` (the row layouts of the registry's
:attr:`~tdoa_env.envs.observations.ObservationSpec.kernel`).

The numpy functions are the definition and stay the reference: this is their arithmetic in
loops, operation for operation (the same divisions, the same ``2 (z - z_min) / (z_max - z_min)
- 1``, NaN kept by the maximum as ``np.maximum`` keeps it; sums of three in the order of the
numpy call they replace: ``np.linalg.norm`` in index order, ``_util.norm``'s einsum (0 + 2) + 1;
the neighbours in the stable argsort's order, NaN last, ties to the lower index; the range
mask multiplied in, as numpy multiplies by a bool), so on this numpy and numba the two give
the same bits (``tests/test_compiled_front.py``; ``cos``, ``sin``, ``sqrt`` and ``log10``
are the C library's in both here; a numpy whose SIMD loops round otherwise would move the last
bit, and the test would say so).
"""

from __future__ import annotations

import numpy as np

from ..core._rank import njit

__all__ = ["slot_features"]


@njit(inline="always")
def _maximum(a: float, b: float) -> float:
    """``np.maximum`` of two floats: NaN if ``a`` is NaN (b is a constant here)."""
    return a if (a >= b or a != a) else b


@njit(inline="always")
def _index(o, m):
    """UAV index ``o`` of a swarm of ``m`` as numpy's indexing takes it (negative from the end);
    ``IndexError`` out of range, as numpy's, where an unchecked read would go astray."""
    if o < -m or o >= m:
        raise IndexError("a set or support index is out of bounds for the swarm")
    return o + m if o < 0 else o


@njit()
def slot_features(pos, speed, heading, climb, step, mean, cov, gdop_est, selected, support, par):
    """(B, M, 8) and (B, 11): :func:`~tdoa_env.envs.observations.uav_features` and
    :func:`~tdoa_env.envs.observations.global_features` of B episodes.

    Args: pos (B, M, 3) m; speed, heading, climb (B, M) m/s, rad, m/s; step (B,) int;
    mean (B, 6) and cov (B, 6, 6) the track; gdop_est (B,) m; selected (B, k) and support
    (B, E; -1 pads) the receivers that measured; par (11,) the scenario's scalars in the order
    of ``observations._kernel_params``: length_scale, z_min, z_max, v_max, vz_max, start centre
    x and y, max(emitter_speed, v_max), sigma_eff, n_steps, the relative length.
    """
    b, m = speed.shape
    scale, z_min, z_max, v_max, vz_max = par[0], par[1], par[2], par[3], par[4]
    cx, cy, vel_scale, sigma, n_steps = par[5], par[6], par[7], par[8], par[9]
    z_range = z_max - z_min
    u = np.empty((b, m, 8))
    g = np.empty((b, 11))
    for i in range(b):
        for j in range(m):
            u[i, j, 0] = (pos[i, j, 0] - mean[i, 0]) / scale
            u[i, j, 1] = (pos[i, j, 1] - mean[i, 1]) / scale
            u[i, j, 2] = (2.0 * (pos[i, j, 2] - z_min) / z_range) - 1.0
            u[i, j, 3] = speed[i, j] / v_max
            u[i, j, 4] = np.cos(heading[i, j])
            u[i, j, 5] = np.sin(heading[i, j])
            u[i, j, 6] = climb[i, j] / vz_max
            u[i, j, 7] = 0.0
        member = _members(selected, support, i, m)
        for j in range(m):
            u[i, j, 7] = member[j]
        g[i, 0] = (mean[i, 0] - cx) / scale
        g[i, 1] = (mean[i, 1] - cy) / scale
        g[i, 2] = mean[i, 2] / scale
        for a in range(3):
            g[i, 3 + a] = mean[i, 3 + a] / vel_scale
            g[i, 6 + a] = np.log10(np.sqrt(_maximum(cov[i, a, a], 1e-12)) / sigma) / 4.0
        g[i, 9] = step[i] / n_steps
        g[i, 10] = np.log10(gdop_est[i] / sigma) / 4.0
    return u, g


@njit(inline="always")
def _bounded(x: float, bound: float) -> np.float32:
    """``observations._finish`` of one value: clipped to +-``bound`` (+-inf to the bounds), NaN to
    0, rounded to float32 as ``astype`` rounds."""
    if x != x:
        return np.float32(0.0)
    return np.float32(min(max(x, -bound), bound))


@njit()
def finish(x, bound):
    """``observations._finish`` of a flat float64 array: float32, clipped to +-``bound``, NaN to 0."""
    out = np.empty(x.shape[0], dtype=np.float32)
    for i in range(x.shape[0]):
        out[i] = _bounded(x[i], bound)
    return out


@njit()
def central_observation(pos, speed, heading, climb, step, mean, cov, gdop_est, selected, support, par, bound):
    """The ``"central"`` observation (B, M 8 + 11) float32 in one call: :func:`slot_features`
    concatenated as ``observations.observe`` concatenates them (every UAV's 8 features in index
    order, then the 11 global ones), then ``observations._finish`` of every value."""
    u, g = slot_features(pos, speed, heading, climb, step, mean, cov, gdop_est, selected, support, par)
    b, m, f = u.shape
    n_g = g.shape[1]
    out = np.empty((b, m * f + n_g), dtype=np.float32)
    for i in range(b):
        for j in range(m):
            for c in range(f):
                out[i, j * f + c] = _bounded(u[i, j, c], bound)
        for c in range(n_g):
            out[i, m * f + c] = _bounded(g[i, c], bound)
    return out


@njit(inline="always")
def _linalg_norm3(x: float, y: float, z: float) -> float:
    """``np.linalg.norm(v, axis=-1)`` of one 3-vector: sqrt of the squares summed in index order."""
    return np.sqrt((x * x + y * y) + z * z)


@njit(inline="always")
def _symlog(x: float, scale: float) -> float:
    """:func:`~tdoa_env.envs.observations.symlog` of one value (``np.sign``: 0 at 0, NaN at NaN)."""
    if x != x:
        return x
    sign = 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)
    return sign * np.log1p(abs(x) / scale)


@njit(inline="always")
def _put_offset(row, base, pos, i, o, j, c, s, ell, mask):
    """row[base:base + 3] = UAV o minus UAV j (episode i) in j's frame (heading cos c, sin s),
    :func:`_symlog`-scaled, times ``mask`` (``observations._body`` then ``symlog``)."""
    v0, v1, v2 = pos[i, o, 0] - pos[i, j, 0], pos[i, o, 1] - pos[i, j, 1], pos[i, o, 2] - pos[i, j, 2]
    row[base] = _symlog(c * v0 + s * v1, ell) * mask
    row[base + 1] = _symlog(-s * v0 + c * v1, ell) * mask
    row[base + 2] = _symlog(v2, ell) * mask


@njit()
def _ego(out, i, j, pos, speed, heading, climb, step, mean, cov, gdop_est, member, par):
    """Indices 0..15 of the relative and local features of UAV j of episode i (``observations._ego_features``)."""
    z_min, z_max, v_max, vz_max = par[1], par[2], par[3], par[4]
    vel_scale, sigma, n_steps, ell = par[7], par[8], par[9], par[10]
    c, s = np.cos(heading[i, j]), np.sin(heading[i, j])
    out[0] = (2.0 * (pos[i, j, 2] - z_min) / (z_max - z_min)) - 1.0
    out[1] = speed[i, j] / v_max
    out[2] = climb[i, j] / vz_max
    out[3] = member[j]
    v0, v1, v2 = mean[i, 0] - pos[i, j, 0], mean[i, 1] - pos[i, j, 1], mean[i, 2] - pos[i, j, 2]
    t0, t1, t2 = c * v0 + s * v1, -s * v0 + c * v1, v2
    dist = _linalg_norm3(t0, t1, t2)
    if dist > 0:
        out[4], out[5], out[6] = t0 / dist, t1 / dist, t2 / dist
    else:
        out[4], out[5], out[6] = 0.0, 0.0, 0.0
    out[7] = np.log1p(dist / ell)
    w0, w1, w2 = mean[i, 3] / vel_scale, mean[i, 4] / vel_scale, mean[i, 5] / vel_scale
    out[8], out[9], out[10] = c * w0 + s * w1, -s * w0 + c * w1, w2
    a, d, c2 = cov[i, 0, 0], cov[i, 1, 1], cov[i, 0, 1]
    half = 0.5 * (a + d)
    major = half + np.sqrt(0.25 * ((a - d) * (a - d)) + c2 * c2)
    out[11] = np.log10(np.sqrt(_maximum(half, 1e-12)) / sigma) / 4.0
    out[12] = np.log10(np.sqrt(_maximum(major, 1e-12)) / sigma) / 4.0
    out[13] = np.log10(np.sqrt(_maximum(cov[i, 2, 2], 1e-12)) / sigma) / 4.0
    out[14] = step[i] / n_steps
    out[15] = np.log10(gdop_est[i] / sigma) / 4.0


@njit()
def _members(selected, support, i, m):
    """(M,) 1.0 for the UAVs of episode i that measure (``sim.member_mask``)."""
    member = np.zeros(m)
    for j in range(selected.shape[1]):
        member[_index(selected[i, j], m)] = 1.0
    for j in range(support.shape[1]):  # an unused slot (-1) marks the reference again
        member[_index(support[i, j] if support[i, j] >= 0 else selected[i, 0], m)] = 1.0
    return member


@njit()
def _nearest(pos, i, j, have, idx, dist):
    """The ``have`` nearest other UAVs of UAV j (3-D distance, ``motion.pairwise_distances``: its
    own +inf, NaN last, ties to the lower index, as the stable argsort) into idx, dist."""
    m = pos.shape[1]
    filled = 0
    for o in range(m):
        if o == j:
            d = np.inf
        else:
            dx, dy, dz = pos[i, o, 0] - pos[i, j, 0], pos[i, o, 1] - pos[i, j, 1], pos[i, o, 2] - pos[i, j, 2]
            d = np.sqrt((dx * dx + dz * dz) + dy * dy)  # _util.norm: the einsum's order
        # insert (d, o) after every kept entry that sorts before or equal to it (o is the larger index)
        pos_in = filled
        while pos_in > 0 and (dist[pos_in - 1] > d or (dist[pos_in - 1] != dist[pos_in - 1] and d == d)):
            pos_in -= 1
        if pos_in < have:
            last = min(filled, have - 1)
            for q in range(last, pos_in, -1):
                idx[q], dist[q] = idx[q - 1], dist[q - 1]
            idx[pos_in], dist[pos_in] = o, d
            filled = min(filled + 1, have)


@njit()
def _rows(pos, speed, heading, climb, step, mean, cov, gdop_est, selected, support, par, n_near, comm_range, local):
    """The relative rows (``local`` False: the ego block, the set's members, the n_near nearest
    others) or the local ones (True: the ego block, the n_near nearest within ``comm_range``)."""
    b, m = speed.shape
    k = 0 if local else selected.shape[1]
    ell = par[10]
    have = min(n_near, m - 1)
    out = np.zeros((b, m, 16 + 7 * n_near if local else 16 + 8 * k + 5 * n_near))
    idx = np.zeros(max(have, 1), dtype=np.int64)
    dist = np.zeros(max(have, 1))
    for i in range(b):
        member = _members(selected, support, i, m)
        for j in range(m):
            row = out[i, j]
            _ego(row, i, j, pos, speed, heading, climb, step, mean, cov, gdop_est, member, par)
            c, s = np.cos(heading[i, j]), np.sin(heading[i, j])
            for q in range(k):  # the set's members (relative only)
                o = _index(selected[i, q], m)
                base = 16 + 8 * q
                _put_offset(row, base, pos, i, o, j, c, s, ell, 1.0)
                row[base + 3] = 1.0 if selected[i, q] == j else 0.0  # the index as given, as numpy compares
                e0, e1, e2 = pos[i, o, 0] - mean[i, 0], pos[i, o, 1] - mean[i, 1], pos[i, o, 2] - mean[i, 2]
                rng = _linalg_norm3(e0, e1, e2)
                if rng > 0:
                    e0, e1, e2 = e0 / rng, e1 / rng, e2 / rng
                else:
                    e0, e1, e2 = 0.0, 0.0, 0.0
                row[base + 4], row[base + 5], row[base + 6] = c * e0 + s * e1, -s * e0 + c * e1, e2
                row[base + 7] = np.log1p(rng / ell)
            _nearest(pos, i, j, have, idx, dist)
            for q in range(have):
                o = idx[q]
                if not local:
                    base = 16 + 8 * k + 5 * q
                    _put_offset(row, base, pos, i, o, j, c, s, ell, 1.0)
                    row[base + 3] = member[o]
                    row[base + 4] = 1.0
                    continue
                heard = 1.0 if dist[q] <= comm_range else 0.0  # the mask multiplies, as numpy's bool does
                dh = heading[i, o] - heading[i, j]
                base = 16 + 7 * q
                _put_offset(row, base, pos, i, o, j, c, s, ell, heard)
                row[base + 3] = member[o] * heard
                row[base + 4] = np.cos(dh) * heard
                row[base + 5] = np.sin(dh) * heard
                row[base + 6] = heard
    return out


@njit()
def relative_rows(pos, speed, heading, climb, step, mean, cov, gdop_est, selected, support, par, n_near, comm_range):
    """(B, M, 16 + 8 k + 5 n_near): :func:`~tdoa_env.envs.observations.relative_features`
    (arguments as :func:`slot_features`', ``par`` (11,) with the relative length last; every
    neighbour counts, so ``comm_range`` is not read)."""
    return _rows(pos, speed, heading, climb, step, mean, cov, gdop_est, selected, support, par, n_near, comm_range,
                 False)


@njit()
def local_rows(pos, speed, heading, climb, step, mean, cov, gdop_est, selected, support, par, n_near, comm_range):
    """(B, M, 16 + 7 n_near): :func:`~tdoa_env.envs.observations.local_features` (arguments as
    :func:`relative_rows`')."""
    return _rows(pos, speed, heading, climb, step, mean, cov, gdop_est, selected, support, par, n_near, comm_range,
                 True)


@njit()
def reward_terms(gdop, sep, comm, nofly, par):
    """:func:`~tdoa_env.envs.rewards.gdop_reward` of ``gdop`` (B,) and
    :func:`~tdoa_env.envs.rewards.costs` of the per-UAV flags ``sep``, ``comm``, ``nofly`` (B, M)
    in one call: (B,) the accuracy term and (B, M) each UAV's cost. ``par`` = (sigma_eff m,
    REWARD_FLOOR, penalty_separation, penalty_comm, penalty_no_fly). numpy's operations in its
    order: ``-log10(g / sigma_eff)``, a non-finite term to the floor, then the maximum with it;
    each weight times its flag as 1.0 or 0.0, summed left to right."""
    sigma_eff, floor, w_sep, w_comm, w_nofly = par[0], par[1], par[2], par[3], par[4]
    nb, m = sep.shape
    shared = np.empty(nb)
    per_uav = np.empty((nb, m))
    for b in range(nb):
        r = -np.log10(gdop[b] / sigma_eff)
        v = r if np.isfinite(r) else floor
        shared[b] = v if v >= floor else floor
        for i in range(m):
            per_uav[b, i] = ((w_sep * (1.0 if sep[b, i] else 0.0) + w_comm * (1.0 if comm[b, i] else 0.0))
                             + w_nofly * (1.0 if nofly[b, i] else 0.0))
    return shared, per_uav

"""The observations, one function per layout, and the registry of the envs' ``observation``
choices (:data:`OBSERVATION_SPECS`).

Layouts of :func:`observe`: ``"central"`` (B, D) or ``"agent"`` (B, M, D), D =
:func:`observation_dim` (the fixed-slot observation, ``observation="slots"`` of the envs), or
``"relative"`` (B, M, R), R = :func:`relative_dim`: every UAV's size-agnostic ego-centric
features (``observation="relative"``), :func:`relative_features`; ``"local"`` (B, M, L), the
same within ``comm_range`` only, :func:`local_features`. :func:`observation_space_of` gives the
env's space for each choice. An observation choice is one :class:`ObservationSpec`: adding one
is a features function and a registry entry (see docs/contributing.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..core import ScenarioConfig, SwarmView, member_mask, pairwise_distances, sigma_pos_for, sigma_toa_for

__all__ = [
    "OBS_BOUND", "UAV_FEATURES", "GLOBAL_FEATURES", "PRIVILEGED_FEATURES", "LAYOUTS", "OBSERVATIONS",
    "RELATIVE_NEIGHBOURS", "LOCAL_NEIGHBOURS", "ObservationSpec", "OBSERVATION_SPECS", "check_observation",
    "relative_dim", "relative_length", "relative_features", "local_dim", "local_features", "per_agent_dim",
    "observe_with_state", "observation_space_of", "observation_layout", "symlog", "observation_dim", "observe",
    "uav_features", "global_features", "receiver_quality", "quality_dim", "quality_features", "observe_emitters",
    "emitters_space",
]

OBS_BOUND = 10.0
UAV_FEATURES = 8
GLOBAL_FEATURES = 11
PRIVILEGED_FEATURES = 3
RELATIVE_NEIGHBOURS = 4
"""Nearest other UAVs in each UAV's relative observation (rows padded, ``valid`` = 0, where the
swarm has fewer)."""
LOCAL_NEIGHBOURS = 6
"""Nearest other UAVs within ``comm_range`` in each UAV's local observation (``observation="local"``;
rows padded, ``valid`` = 0, where fewer are in range)."""


def observation_dim(cfg: ScenarioConfig, privileged: bool = False) -> int:
    """D = 8 M + 11 (+ 3 with ``privileged``): the same for the central and the agent layout."""
    return cfg.n_uavs * UAV_FEATURES + GLOBAL_FEATURES + (PRIVILEGED_FEATURES if privileged else 0)


def uav_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, M, 8): position relative to the emitter estimate / length_scale (x, y), altitude mapped
    to [-1, 1] over [z_min, z_max], speed / v_max, cos and sin of heading, climb / vz_max, and
    1 for the UAVs that measure (the current localisation set and its support)."""
    est = view.track_mean[:, None, :3]
    out = np.empty(view.uav_pos.shape[:-1] + (UAV_FEATURES,))  # filled column by column: no temporaries to join
    out[..., :2] = (view.uav_pos[..., :2] - est[..., :2]) / cfg.length_scale
    out[..., 2] = (2.0 * (view.uav_pos[..., 2] - cfg.z_min) / (cfg.z_max - cfg.z_min)) - 1.0
    out[..., 3] = view.uav_speed / cfg.v_max
    out[..., 4] = np.cos(view.uav_heading)
    out[..., 5] = np.sin(view.uav_heading)
    out[..., 6] = view.uav_climb / cfg.vz_max
    out[..., 7] = _membership(view)
    return out


def global_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, 11): emitter estimate relative to the start-box centre / length_scale (x, y) and z /
    length_scale; estimated velocity / max(emitter_speed, v_max); log10 of the track's position
    std per axis over sigma_eff, / 4; mission time fraction; log10(GDOP at the estimate /
    sigma_eff) / 4."""
    cx, cy = cfg.start_centre
    est = view.track_mean
    scale, sigma = cfg.length_scale, cfg.sigma_eff
    out = np.empty((est.shape[0], GLOBAL_FEATURES))  # filled column by column: no temporaries to join
    out[:, 0] = (est[:, 0] - cx) / scale
    out[:, 1] = (est[:, 1] - cy) / scale
    out[:, 2] = est[:, 2] / scale
    out[:, 3:6] = est[:, 3:] / max(cfg.emitter_speed, cfg.v_max)
    std = np.sqrt(np.maximum(np.diagonal(view.track_cov, axis1=-2, axis2=-1)[:, :3], 1e-12))
    with np.errstate(divide="ignore"):
        out[:, 6:9] = np.log10(std / sigma) / 4.0
        out[:, 10] = np.log10(np.asarray(view.gdop_estimate) / sigma) / 4.0
    out[:, 9] = view.step / cfg.n_steps
    return out


def relative_dim(cfg: ScenarioConfig, privileged: bool = False) -> int:
    """R = 16 + 8 k + 5 :data:`RELATIVE_NEIGHBOURS` (+ 3 with ``privileged``): 68 for k = 4, at any M."""
    return 16 + 8 * cfg.n_select + 5 * RELATIVE_NEIGHBOURS + (PRIVILEGED_FEATURES if privileged else 0)


def relative_length(cfg: ScenarioConfig) -> float:
    """The length L of the relative observation's :func:`symlog`: what a UAV flies in ten steps
    at full speed, ``10 v_max dt`` (5 km in the paper), m."""
    return 10.0 * cfg.v_max * cfg.dt


def symlog(x: np.ndarray, scale: float) -> np.ndarray:
    """``sign(x) log(1 + |x| / scale)``, elementwise: linear (x / scale) for |x| << scale and
    logarithmic beyond, so that 500 m (0.10), 5 km (0.69) and 200 km (3.7) are all O(1) at
    scale 5 km, where dividing by one length leaves either the near or the far end at ~0."""
    return np.sign(x) * np.log1p(np.abs(x) / scale)


def _body(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Vectors v (..., 3) in the frame of a UAV whose heading has cos c, sin s (...):
    x forward, y to the left, z up."""
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1], v[..., 2]], -1)


def _ego_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, M, 16) indices 0..15 of :func:`relative_features` (and of :func:`local_features`): the
    UAV's own state and the shared emitter estimate with its uncertainty, in the UAV's frame."""
    b, m = view.uav_speed.shape
    pos = view.uav_pos
    c, s = np.cos(view.uav_heading), np.sin(view.uav_heading)  # (B, M)
    ell = relative_length(cfg)
    sel = _membership(view)
    z = (2.0 * (pos[..., 2] - cfg.z_min) / (cfg.z_max - cfg.z_min)) - 1.0
    own = np.stack([z, view.uav_speed / cfg.v_max, view.uav_climb / cfg.vz_max, sel], -1)  # (B, M, 4)

    to_est = _body(view.track_mean[:, None, :3] - pos, c, s)  # (B, M, 3)
    dist = np.linalg.norm(to_est, axis=-1, keepdims=True)
    unit = np.divide(to_est, dist, out=np.zeros_like(to_est), where=dist > 0)
    vel = view.track_mean[:, None, 3:] / max(cfg.emitter_speed, cfg.v_max)
    vel = _body(np.broadcast_to(vel, (b, m, 3)), c, s)
    cov = view.track_cov[:, :3, :3]
    a, d, c2 = cov[:, 0, 0], cov[:, 1, 1], cov[:, 0, 1]
    major = 0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + c2 ** 2)  # the horizontal ellipse's major axis
    var = np.maximum(np.stack([0.5 * (a + d), major, cov[:, 2, 2]], -1), 1e-12)
    with np.errstate(divide="ignore"):
        logstd = np.log10(np.sqrt(var) / cfg.sigma_eff) / 4.0
    glob = np.concatenate([logstd, global_features(cfg, view)[:, 9:]], -1)  # (B, 5): log stds, time, log GDOP
    target = np.concatenate([unit, np.log1p(dist / ell), vel, np.broadcast_to(glob[:, None], (b, m, 5))], -1)
    return np.concatenate([own, target], -1)


def _nearest(view: SwarmView, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every UAV's ``min(n, M - 1)`` nearest other UAVs, nearest first (3-D distance, ties to the
    lower index): their indices and distances, each (B, M, min(n, M - 1))."""
    d = pairwise_distances(view.uav_pos)  # (B, M, M), diagonal +inf
    near = np.argsort(d, axis=-1, kind="stable")[..., : min(n, d.shape[-1] - 1)]
    return near, np.take_along_axis(d, near, -1)


def _membership(view: SwarmView) -> np.ndarray:
    """(B, M) 1.0 for the UAVs that measure: the current set and its support."""
    return member_mask(view.selected, view.support, view.uav_speed.shape[-1], np.float64)


def relative_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, M, R) every UAV's ego-centric, size-agnostic features (R = :func:`relative_dim`).

    Every vector is in the UAV's own frame (x along its heading, y to its left, z up) and every
    scalar is invariant under rotations about the vertical and horizontal translations of the
    whole scene, so that one rule serves every UAV in every orientation and place; lengths go
    through :func:`symlog` with L = :func:`relative_length`, so that km-scale geometry is O(1)
    (divided by ``length_scale``, 228 km in the paper, it would be ~0.004). The count does not
    depend on M: the same network flies a swarm of any size.

    | index | content |
    |---|---|
    | 0 | own altitude mapped to [-1, 1] over [z_min, z_max] |
    | 1 | own speed / v_max |
    | 2 | own climb rate / vz_max |
    | 3 | 1 if the UAV is in the localisation set |
    | 4..6 | unit vector from the UAV to the emitter estimate |
    | 7 | log(1 + distance to the estimate / L) |
    | 8..10 | estimated emitter velocity / max(emitter_speed, v_max) |
    | 11..13 | log10(track position std / sigma_eff) / 4: horizontal RMS, horizontal major axis, vertical |
    | 14 | mission time fraction |
    | 15 | log10(GDOP of the set at the estimate / sigma_eff) / 4 |
    | 16 + 8 j + 0..2 | set member j (in set order, reference first) minus own position, symlog |
    | 16 + 8 j + 3 | 1 if member j is this UAV |
    | 16 + 8 j + 4..6 | unit vector from the emitter estimate to member j |
    | 16 + 8 j + 7 | log(1 + member j's distance to the estimate / L) |
    | 16 + 8 k + 5 n + 0..2 | n-th nearest other UAV minus own position, symlog |
    | 16 + 8 k + 5 n + 3 | 1 if that UAV is in the set |
    | 16 + 8 k + 5 n + 4 | 1 if the row is a UAV (0: padding, the swarm has fewer others) |

    Index 15 (and 11..13 for a degenerate track) is +-inf where the GDOP is infinite (a
    degenerate set); :func:`observe` clips every feature to [-10, 10].

    The members' unit vectors seen from the estimate are what the set's GDOP is made of (the
    TDOA Fisher information is built from their differences, and the gradient with respect to a
    receiver from its unit vector over its range): given directly, a network need not
    reconstruct them from differences of log-scaled positions.
    """
    b, m = view.uav_speed.shape
    k = view.selected.shape[-1]
    pos = view.uav_pos
    c, s = np.cos(view.uav_heading), np.sin(view.uav_heading)  # (B, M)
    ell = relative_length(cfg)
    sel = _membership(view)
    ego = _ego_features(cfg, view)

    rows = np.arange(b)[:, None, None]
    members = pos[rows[..., 0], view.selected]  # (B, k, 3)
    rel_m = _body(members[:, None] - pos[:, :, None], c[..., None], s[..., None])  # (B, M, k, 3)
    is_self = (view.selected[:, None, :] == np.arange(m)[None, :, None]).astype(float)
    from_est = members - view.track_mean[:, None, :3]  # (B, k, 3)
    rng_m = np.linalg.norm(from_est, axis=-1, keepdims=True)
    u_m = np.divide(from_est, rng_m, out=np.zeros_like(from_est), where=rng_m > 0)
    u_m = _body(np.broadcast_to(u_m[:, None], (b, m, k, 3)), c[..., None], s[..., None])
    mem = np.concatenate([symlog(rel_m, ell), is_self[..., None], u_m,
                          np.broadcast_to(np.log1p(rng_m / ell)[:, None], (b, m, k, 1))], -1).reshape(b, m, 8 * k)

    n = RELATIVE_NEIGHBOURS
    near, _ = _nearest(view, n)  # (B, M, have)
    have = near.shape[-1]
    rel_n = _body(pos[rows, near] - pos[:, :, None], c[..., None], s[..., None])
    nb = np.zeros((b, m, n, 5))
    nb[:, :, :have] = np.concatenate([symlog(rel_n, ell), sel[rows, near][..., None], np.ones((b, m, have, 1))],
                                     -1)
    return np.concatenate([ego, mem, nb.reshape(b, m, 5 * n)], -1)


def receiver_quality(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, M) each UAV's receiver quality: log10 of its range std (timing, clock offset or
    beacon, and own position: what the next fix weighs it by, :func:`~tdoa_env.core.sim.sigma_toa_for`
    and :func:`~tdoa_env.core.sim.sigma_pos_for` at the step the action leads to and the
    tracker's one-step prediction of the emitter) over ``sigma_eff``. 0 for every UAV of a
    scenario without measurement errors and with constant noise; larger is worse (1: ten times
    noisier)."""
    b, m = view.uav_speed.shape
    members = np.broadcast_to(np.arange(m), (b, m))
    target = view.track_mean[:, :3] + cfg.dt * view.track_mean[:, 3:]
    sig = sigma_toa_for(cfg, view.uav_pos, target, members, view.step + 1)
    pos = sigma_pos_for(cfg, view.uav_pos, target)
    eff = np.sqrt(np.asarray(sig, dtype=np.float64) ** 2 + np.asarray(pos) ** 2) * np.ones((b, m))
    return np.log10(eff / cfg.sigma_eff)


def quality_dim(cfg: ScenarioConfig, privileged: bool = False) -> int:
    """R + 1 + k + :data:`RELATIVE_NEIGHBOURS` (R = :func:`relative_dim`): 77 for k = 4, at any M."""
    return relative_dim(cfg, privileged) + 1 + cfg.n_select + RELATIVE_NEIGHBOURS


def quality_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, M, R + 1 + k + 4) :func:`relative_features` followed by :func:`receiver_quality`'s:
    the UAV's own, each set member's (set order, reference first) and each of the
    :data:`RELATIVE_NEIGHBOURS` nearest others' (the rows of the relative features; 0 for
    padding). For swarms whose receivers differ (``ScenarioConfig.receivers``, clocks), where
    who measures is a decision: which UAVs are worth flying to the set."""
    rel = relative_features(cfg, view)
    q = receiver_quality(cfg, view)
    b, m = q.shape
    k = view.selected.shape[-1]
    mem = np.broadcast_to(np.take_along_axis(q, view.selected, -1)[:, None, :], (b, m, k))
    near, _ = _nearest(view, RELATIVE_NEIGHBOURS)
    nb = np.zeros((b, m, RELATIVE_NEIGHBOURS))
    nb[..., : near.shape[-1]] = q[np.arange(b)[:, None, None], near]
    return np.concatenate([rel, q[..., None], mem, nb], -1)


def local_dim(cfg: ScenarioConfig, privileged: bool = False) -> int:
    """L = 16 + 7 :data:`LOCAL_NEIGHBOURS` (+ 3 with ``privileged``): 58, at any M and k."""
    return 16 + 7 * LOCAL_NEIGHBOURS + (PRIVILEGED_FEATURES if privileged else 0)


def local_features(cfg: ScenarioConfig, view: SwarmView) -> np.ndarray:
    """(B, M, L) every UAV's partial view (L = :func:`local_dim`): what it knows itself, what the
    fusion centre broadcasts, and its neighbours within ``comm_range``; no state of a UAV beyond
    it enters directly (through the broadcast it does: the estimate, its uncertainty and the
    set's GDOP come from the set's measurements, wherever its members are).

    Indices 0..15 are :func:`relative_features`' (own altitude, speed, climb rate and membership
    flag; the shared emitter estimate, its velocity and uncertainty, the mission time and the
    set's GDOP at the estimate, all in the UAV's frame): the fusion centre's broadcast. Then the
    :data:`LOCAL_NEIGHBOURS` nearest other UAVs within ``comm_range`` (3-D distance <=
    ``comm_range``, the communication constraint's own test), nearest first; rows past the last
    such neighbour are zero with ``valid`` = 0, so the size depends on neither M nor the range:

    | index | content |
    |---|---|
    | 16 + 7 n + 0..2 | n-th nearest neighbour minus own position, own frame, symlog with L = :func:`relative_length` |
    | 16 + 7 n + 3 | 1 if that neighbour is in the localisation set |
    | 16 + 7 n + 4, 5 | cos and sin of its heading relative to own |
    | 16 + 7 n + 6 | valid: 1 for a neighbour, 0 for padding (none within range) |

    Unlike :func:`relative_features` it holds no positions of the set's members: a UAV knows
    where its neighbours are, not where the far side of the swarm is.
    """
    b, m = view.uav_speed.shape
    pos = view.uav_pos
    c, s = np.cos(view.uav_heading), np.sin(view.uav_heading)
    sel = _membership(view)
    n = LOCAL_NEIGHBOURS
    near, dist = _nearest(view, n)  # (B, M, have)
    have = near.shape[-1]
    rows = np.arange(b)[:, None, None]
    heard = dist <= cfg.comm_range  # (B, M, have)
    rel = symlog(_body(pos[rows, near] - pos[:, :, None], c[..., None], s[..., None]), relative_length(cfg))
    dh = view.uav_heading[rows, near] - view.uav_heading[:, :, None]
    block = np.concatenate([rel, sel[rows, near][..., None], np.cos(dh)[..., None], np.sin(dh)[..., None],
                            np.ones((b, m, have, 1))], -1) * heard[..., None]
    nb = np.zeros((b, m, n, 7))
    nb[:, :, :have] = block
    return np.concatenate([_ego_features(cfg, view), nb.reshape(b, m, 7 * n)], -1)


def _kernel_params(cfg: ScenarioConfig) -> np.ndarray:
    """The scalars of the compiled features (:mod:`tdoa_env.envs._compiled`), in their order
    (built once per config, :meth:`~tdoa_env.core.config.ScenarioConfig.derived`)."""
    cx, cy = cfg.start_centre
    return np.array([cfg.length_scale, cfg.z_min, cfg.z_max, cfg.v_max, cfg.vz_max, cx, cy,
                     max(cfg.emitter_speed, cfg.v_max), cfg.sigma_eff, cfg.n_steps, relative_length(cfg)],
                    dtype=np.float64)


_KERNEL_INPUTS = ("uav_pos", "uav_speed", "uav_heading", "uav_climb", "track_mean", "track_cov", "gdop_estimate")


def _kernel_args(cfg: ScenarioConfig, view: SwarmView, compiled: bool) -> tuple | None:
    """The compiled features' arguments, or None where the numpy functions run: without
    ``compiled``, for an empty batch, where a float input is not float64 or the step not an
    integer (numpy's own dtype rules then). An index of the set or support out of the swarm
    raises ``IndexError`` in both."""
    if not (compiled and view.batch_size and view.step.dtype.kind in "iu"
            and all(getattr(view, f).dtype == np.float64 for f in _KERNEL_INPUTS)):
        return None
    c = np.ascontiguousarray
    return (c(view.uav_pos), c(view.uav_speed), c(view.uav_heading), c(view.uav_climb), c(view.step, dtype=np.int64),
            c(view.track_mean), c(view.track_cov), c(view.gdop_estimate), c(view.selected, dtype=np.int64),
            c(view.support, dtype=np.int64), cfg.derived("observation_kernels", _kernel_params))


def _slot_features(cfg: ScenarioConfig, view: SwarmView, compiled: bool) -> tuple[np.ndarray, np.ndarray]:
    """:func:`uav_features` (B, M, 8) and :func:`global_features` (B, 11), by the compiled kernel
    with ``compiled`` (:func:`_kernel_args`)."""
    args = _kernel_args(cfg, view, compiled)
    if args is None:
        return uav_features(cfg, view), global_features(cfg, view)
    from ._compiled import slot_features  # numba, loaded on first use

    return slot_features(*args)


def _compiled_rows(cfg: ScenarioConfig, view: SwarmView, spec: ObservationSpec) -> np.ndarray | None:
    """The rows of ``spec`` by its compiled kernel (:attr:`ObservationSpec.kernel`), or None where
    the numpy function runs (no kernel; :func:`_kernel_args`)."""
    args = None if spec.kernel is None else _kernel_args(cfg, view, True)
    if args is None:
        return None
    from . import _compiled  # numba, loaded on first use

    return getattr(_compiled, spec.kernel)(*args, spec.neighbours, float(cfg.comm_range))


def _finish(x: np.ndarray, compiled: bool = False) -> np.ndarray:
    """float32 in [-OBS_BOUND, OBS_BOUND]: +-inf at the bounds, NaN at 0 (by one compiled call,
    the same bits, with ``compiled`` where ``x`` is float64)."""
    if compiled and x.dtype == np.float64:
        from ._compiled import finish  # numba, loaded on first use

        return finish(np.ascontiguousarray(x).reshape(-1), OBS_BOUND).reshape(x.shape)
    out = np.clip(x, -OBS_BOUND, OBS_BOUND)  # +-inf to the bounds; NaN stays NaN ...
    out[np.isnan(out)] = 0.0  # ... and becomes 0
    return out.astype(np.float32)


def observe(cfg: ScenarioConfig, view: SwarmView, layout: str = "central", truth: np.ndarray | None = None,
            compiled: bool = False) -> np.ndarray:
    """The observation of B episodes, float32 in [-10, 10].

    Args:
        cfg: the scenario. view: what the swarm knows (B episodes).
        layout: ``"central"``: (B, D), every UAV's 8 features in index order, then the 11 global
            ones; ``"agent"``: (B, M, D), for agent i its own features first, then the other UAVs
            in index order, then the global features (one layout for every agent: parameter
            sharing); ``"relative"``: (B, M, R), :func:`relative_features` (any M, one layout for
            every agent and for the central env's set observation); ``"local"``: (B, M, L),
            :func:`local_features` (any M; no UAV beyond ``comm_range`` directly).
        truth: (B, 3) true emitter positions, m, for ``privileged`` observations only: appends
            (truth - estimate) / (100 sigma_eff) (to every row of the per-UAV layouts).
        compiled: the features of the fixed-slot, ``"relative"`` and ``"local"`` layouts by
            the compiled kernels (:mod:`tdoa_env.envs._compiled`, the same bits, tested) where
            the view's float fields are float64; the numpy functions, the reference, otherwise
            and by default (and for every other row layout).
    """
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    b = view.batch_size
    spec = OBSERVATION_SPECS.get(layout)
    if spec is not None and spec.rows is not None:
        rows = _compiled_rows(cfg, view, spec) if compiled else None
        kernel_rows = rows is not None
        rows = spec.rows(cfg, view) if rows is None else rows
        if truth is not None:
            err = (np.asarray(truth) - view.track_mean[:, :3]) / (100.0 * cfg.sigma_eff)
            rows = np.concatenate([rows, np.broadcast_to(err[:, None], (b, cfg.n_uavs, 3))], -1)
        return _finish(rows, kernel_rows)
    if layout == "central" and truth is None and compiled:
        args = _kernel_args(cfg, view, compiled)
        if args is not None:  # the features, concatenated and finished, in one call
            from ._compiled import central_observation  # numba, loaded on first use

            return central_observation(*args, OBS_BOUND)
    u, g = _slot_features(cfg, view, compiled)  # (B, M, F), (B, 11)
    extra = [] if truth is None else [(np.asarray(truth) - view.track_mean[:, :3]) / (100.0 * cfg.sigma_eff)]
    if layout == "central":
        return _finish(np.concatenate([u.reshape(b, u.shape[1] * u.shape[2]), g] + extra, -1))
    m = cfg.n_uavs
    order = np.array([[i] + [j for j in range(m) if j != i] for i in range(m)])  # (M, M)
    parts = [u[:, order, :].reshape(b, m, m * u.shape[2])] + [np.broadcast_to(x[:, None, :], (b, m, x.shape[-1]))
                                                  for x in [g] + extra]
    return _finish(np.concatenate(parts, -1))


def observe_emitters(cfg: ScenarioConfig, views: Sequence[SwarmView], layout: str = "central",
                     truths: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """The observation of B episodes of K emitters (:mod:`~tdoa_env.core.multi`): emitter e's
    :func:`observe` (of its one-emitter scenario ``cfg.emitter_configs[e]`` and its view: every
    feature relative to that emitter's estimate, membership in its set) as block e along the
    last axis, zero blocks for the empty slots up to ``cfg.emitter_slots``, then one flag per
    slot (1: an emitter, 0: empty). With one slot, :func:`observe` itself (no flag): a
    one-emitter task's observation is unchanged. Shapes as :func:`observe`'s with the last axis
    S F + S (S slots, F the one-emitter size)."""
    cfgs = cfg.emitter_configs
    if len(views) != len(cfgs):
        raise ValueError(f"views must hold one view per emitter ({len(cfgs)}), got {len(views)}")
    blocks = [observe(c, v, layout, None if truths is None else truths[e])
              for e, (c, v) in enumerate(zip(cfgs, views, strict=True))]
    slots = cfg.emitter_slots
    if slots == 1:
        return blocks[0]
    flags = np.zeros(blocks[0].shape[:-1] + (slots,), dtype=np.float32)
    flags[..., : len(blocks)] = 1.0
    empty = [np.zeros_like(blocks[0])] * (slots - len(blocks))
    return np.concatenate(blocks + empty + [flags], -1)


def emitters_space(cfg: ScenarioConfig, observation: str, per_agent: bool, privileged: bool = False):
    """The Box of :func:`observe_emitters`: :func:`observation_space_of`'s with the last axis S F + S
    (itself with one slot)."""
    from gymnasium import spaces

    one = observation_space_of(cfg, observation, per_agent, privileged)
    slots = cfg.emitter_slots
    if slots == 1:
        return one
    shape = one.shape[:-1] + (slots * one.shape[-1] + slots,)
    return spaces.Box(-OBS_BOUND, OBS_BOUND, shape, dtype=np.float32)


def per_agent_dim(cfg: ScenarioConfig, observation: str, privileged: bool = False) -> int:
    """One agent's observation size: D (``"slots"``), R (``"relative"``) or L (``"local"``):
    :attr:`ObservationSpec.dim` of the choice."""
    return OBSERVATION_SPECS[check_observation(observation)].dim(cfg, privileged)


def observe_with_state(cfg: ScenarioConfig, view: SwarmView, observation: str, compiled: bool = False) -> np.ndarray:
    """(B, M, P + D): each agent's observation (P = :func:`per_agent_dim`, the layout of
    ``observation``) followed by the centralised state (the central slot observation, D = 8 M +
    11, what the PettingZoo env's ``state()`` returns): the input of a centralised critic that
    shares the network's rows with a decentralised actor, which reads the first P only.
    ``compiled`` as :func:`observe`'s."""
    own = observe(cfg, view, observation_layout(observation, per_agent=True), compiled=compiled)
    state = observe(cfg, view, "central", compiled=compiled)
    return np.concatenate([own, np.broadcast_to(state[:, None], own.shape[:2] + state.shape[-1:])], -1)


def observation_space_of(cfg: ScenarioConfig, observation: str, per_agent: bool, privileged: bool = False,
                         with_state: bool = False):
    """The Box an env declares (:meth:`ObservationSpec.space` of the choice)."""
    return OBSERVATION_SPECS[check_observation(observation)].space(cfg, per_agent, privileged, with_state)


def observation_layout(observation: str, per_agent: bool) -> str:
    """The :func:`observe` layout behind an env's ``observation`` choice (:meth:`ObservationSpec.layout`)."""
    return OBSERVATION_SPECS[check_observation(observation)].layout(per_agent)


# ---------------------------------------------------------------------------- the registry
@dataclass(frozen=True)
class ObservationSpec:
    """One ``observation`` choice of the envs: what it is, its size, what it depends on.

    Attributes:
        name: the envs' ``observation`` argument. summary: one line for the docs.
        dim: ``dim(cfg, privileged) -> int``, one agent's feature count (its row's length).
        rows: ``rows(cfg, view) -> (B, M, F)``, every UAV's row (a row layout: the central env
            observes the (M, F) set, each PettingZoo agent its row), or None for the fixed-slot
            layout (the central (D,) vector; each agent its own slots first).
        size_agnostic: an agent's row has the same length at every swarm size, so one shared
            network flies any M (with the same ``n_select``).
        scales: the :class:`~tdoa_env.core.config.ScenarioConfig` fields the features are
            normalised by: a model trained with other values sees other numbers (a model
            policy warns of those that changed).
        invariances: the transformations of the scene that leave every agent's row unchanged:
            ``"translation"`` and ``"rotation"`` (horizontal, of the whole scene),
            ``"permutation"`` (the rows follow the UAVs). The tests check each one declared.
        kernel: the name of the rows' compiled form in :mod:`tdoa_env.envs._compiled`
            (``kernel(*inputs, n_neighbours, comm_range) -> (B, M, F)``, what :func:`observe`
            runs with ``compiled=True``; the same bytes, tested), or None: numpy only.
        neighbours: the neighbour rows the kernel fills (0 without a kernel).
    """

    name: str
    summary: str
    dim: Callable[[ScenarioConfig, bool], int]
    rows: Callable[[ScenarioConfig, SwarmView], np.ndarray] | None
    size_agnostic: bool
    scales: tuple[str, ...]
    invariances: frozenset[str] = frozenset()
    kernel: str | None = None
    neighbours: int = 0

    def layout(self, per_agent: bool) -> str:
        """The :func:`observe` layout: the name for a row layout; ``"agent"`` / ``"central"``."""
        if self.rows is not None:
            return self.name
        return "agent" if per_agent else "central"

    def space(self, cfg: ScenarioConfig, per_agent: bool, privileged: bool = False, with_state: bool = False):
        """The Box an env declares: ``per_agent`` (the PettingZoo envs, one agent's) gives (F,);
        central gives (D,) for the fixed slots and (M, F) for a row layout (the set of every
        UAV's rows: a shared per-UAV network consumes it row by row). ``with_state`` (per
        agent): one agent's rows of :func:`observe_with_state`, (F + D,)."""
        from gymnasium import spaces

        size = self.dim(cfg, privileged) + (observation_dim(cfg) if with_state else 0)
        shape: tuple[int, ...] = (size,) if per_agent or self.rows is None else (cfg.n_uavs, size)
        return spaces.Box(-OBS_BOUND, OBS_BOUND, shape, dtype=np.float32)


_MOTION_SCALES = ("v_max", "dt", "z_min", "z_max", "vz_max", "sigma_toa", "sigma_pos", "emitter_speed", "duration")

OBSERVATION_SPECS: dict[str, ObservationSpec] = {
    spec.name: spec for spec in (
        ObservationSpec("slots", "8 M + 11 fixed-slot features: every UAV's 8 in index order, then 11 global ones "
                        "(the v0 ids' default)", observation_dim, None, size_agnostic=False,
                        scales=("start_area",) + _MOTION_SCALES),
        ObservationSpec("relative", "R = 16 + 8 k + 20 ego-centric features per UAV, symlog-scaled, independent of "
                        "the swarm size", relative_dim, relative_features, size_agnostic=True, scales=_MOTION_SCALES,
                        invariances=frozenset({"translation", "rotation", "permutation"}),
                        kernel="relative_rows", neighbours=RELATIVE_NEIGHBOURS),
        ObservationSpec("relative-quality", "R + 1 + k + 4 features per UAV: the relative ones and the receiver "
                        "quality of the UAV, the set's members and the 4 nearest others (swarms whose receivers "
                        "differ)", quality_dim, quality_features, size_agnostic=True,
                        scales=_MOTION_SCALES + ("receivers", "clock", "clock_std", "clock_drift_std",
                                                 "sync_interval", "beacon", "beacon_sigma", "noise_model"),
                        # not "permutation": a receiver belongs to its UAV index (the scenario's
                        # classes), so permuting the UAVs' states is another scene
                        invariances=frozenset({"translation", "rotation"})),
        ObservationSpec("local", "L = 58 features per UAV: the relative ego block and the 6 nearest neighbours "
                        "within comm_range only (the partially observed task)", local_dim, local_features,
                        size_agnostic=True, scales=_MOTION_SCALES + ("comm_range",),
                        invariances=frozenset({"translation", "rotation", "permutation"}),
                        kernel="local_rows", neighbours=LOCAL_NEIGHBOURS),
    )
}
"""Every ``observation`` choice of the envs, by name: the one place the envs, the model
policies and the docs read what a layout is."""

OBSERVATIONS = tuple(OBSERVATION_SPECS)
"""The envs' ``observation`` choices: ``"slots"`` (the fixed-slot layout, 8 M + 11 features:
the default of the v0 ids), ``"relative"`` (R features per UAV, independent of M),
``"relative-quality"`` (those and the receivers' quality, for swarms whose receivers differ) and
``"local"`` (L features per UAV, independent of M, no UAV beyond ``comm_range`` observed
directly: the partially observed task)."""
LAYOUTS = ("central", "agent") + tuple(name for name, spec in OBSERVATION_SPECS.items() if spec.rows is not None)
"""The layouts of :func:`observe`: the fixed slots' ``"central"`` and ``"agent"``, then every row
layout of the registry."""


def check_observation(observation: str) -> str:
    """``observation`` if it is one of :data:`OBSERVATIONS`, else ``ValueError``."""
    if observation not in OBSERVATION_SPECS:
        raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
    return observation

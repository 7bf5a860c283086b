"""UAV and emitter motion, and the swarm constraints (docs/maths.md section 4).

UAV state, batched over leading axes: position (..., M, 3) m, horizontal speed (..., M) m/s,
heading (..., M) rad (from +x towards +y), climb rate (..., M) m/s.

An action a in [-1, 1]^3 per UAV maps to, within one step of ``cfg.dt`` seconds:

    speed'   = clip(speed + a_0 dv_max, v_min, v_max)
    heading' = heading + a_1 dtheta_max            (wrapped to [-pi, pi))
    climb'   = clip(climb + a_2 dvz_max, -vz_max, vz_max)
    position' = position + dt (speed' cos heading', speed' sin heading', climb')

with the altitude clamped to [z_min, z_max] (the climb rate is zeroed when it is clamped). The
new velocity moves the UAV in the same step (semi-implicit Euler; the paper's eq 33 moves with
the old one, which delays every decision by a step). So every action in the box is feasible;
actions outside it are clipped by the front-ends and NaN/inf raises ``ValueError``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import norm, real_array
from .config import ScenarioConfig

__all__ = [
    "wrap_angle",
    "action_towards",
    "check_action",
    "uav_step",
    "uav_velocity",
    "pairwise_distances",
    "constraint_violations",
    "waypoint_position",
    "emitter_random_step",
    "sample_start",
]

FloatArray = NDArray[np.float64]


def check_action(action: ArrayLike, shape: tuple[int, ...], name: str = "action") -> FloatArray:
    """Validate and clip an action: a wrong shape, NaN/inf, or a non-real dtype (complex, object,
    strings) raise ``ValueError``; values outside [-1, 1] are clipped. Returns a float64 copy of shape ``shape``."""
    a = real_array(name, action)
    if a.shape != tuple(shape):
        if a.size == int(np.prod(shape)) and a.ndim == 1:
            a = a.reshape(shape)
        else:
            raise ValueError(f"{name} must have shape {tuple(shape)}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} holds NaN or inf")
    return np.clip(a, -1.0, 1.0)


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Angles (...) wrapped to [-pi, pi), rad. The one angle wrap of the project."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


def action_towards(
    cfg: ScenarioConfig,
    speed: ArrayLike,
    heading: ArrayLike,
    climb: ArrayLike,
    want_speed: ArrayLike,
    want_heading: ArrayLike,
    want_climb: ArrayLike,
) -> FloatArray:
    """The inverse of the motion step: the action (..., 3) in [-1, 1] that brings UAVs from their
    present speed, heading and climb rate (...) (m/s, rad, m/s) as close as one step allows to
    the wanted ones (speed clipped to [v_min, v_max], climb rate to +-vz_max; the heading change
    is the shorter way round). :func:`uav_step` applied to it reaches the wanted values exactly
    wherever they lie within one step's limits."""
    a0 = (np.clip(want_speed, cfg.v_min, cfg.v_max) - np.asarray(speed)) / cfg.dv_max
    a1 = wrap_angle(np.asarray(want_heading) - np.asarray(heading)) / cfg.dtheta_max
    a2 = (np.clip(want_climb, -cfg.vz_max, cfg.vz_max) - np.asarray(climb)) / cfg.dvz_max
    return np.clip(np.stack(np.broadcast_arrays(a0, a1, a2), -1), -1.0, 1.0)


def uav_velocity(speed: ArrayLike, heading: ArrayLike, climb: ArrayLike) -> FloatArray:
    """Velocity vectors (..., 3), m/s, from speed, heading and climb rate (...)."""
    s = np.asarray(speed)
    h = np.asarray(heading)
    return np.stack([s * np.cos(h), s * np.sin(h), np.asarray(climb) * np.ones_like(s)], -1)


def uav_step(
    cfg: ScenarioConfig,
    position: ArrayLike,
    speed: ArrayLike,
    heading: ArrayLike,
    climb: ArrayLike,
    action: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Advance UAVs one step under already-validated actions in [-1, 1].

    Args:
        cfg: motion limits and dt. position (..., M, 3) m; speed, heading, climb (..., M);
        action (..., M, 3) in [-1, 1] (speed, heading, climb changes).

    Returns:
        new (position, speed, heading, climb) with the input shapes.
    """
    a = np.asarray(action, dtype=np.float64)
    p = np.asarray(position, dtype=np.float64)
    s = np.clip(np.asarray(speed) + a[..., 0] * cfg.dv_max, cfg.v_min, cfg.v_max)
    h = wrap_angle(np.asarray(heading) + a[..., 1] * cfg.dtheta_max)
    c = np.clip(np.asarray(climb) + a[..., 2] * cfg.dvz_max, -cfg.vz_max, cfg.vz_max)
    new_p = p + cfg.dt * uav_velocity(s, h, c)
    z = new_p[..., 2]
    clamped = (z < cfg.z_min) | (z > cfg.z_max)
    new_p[..., 2] = np.clip(z, cfg.z_min, cfg.z_max)
    c = np.where(clamped, 0.0, c)
    return new_p, s, h, c


def pairwise_distances(position: ArrayLike) -> FloatArray:
    """(..., M, M) distances between UAVs, m (diagonal +inf so it never counts as a neighbour)."""
    p = np.asarray(position, dtype=np.float64)
    d = norm(p[..., :, None, :] - p[..., None, :, :])
    m = p.shape[-2]
    d[..., np.arange(m), np.arange(m)] = np.inf
    return d


def constraint_violations(cfg: ScenarioConfig, position: ArrayLike) -> dict[str, NDArray[np.bool_]]:
    """Per-UAV constraint violations, each (..., M) bool.

    - ``separation``: another UAV closer than ``min_separation`` (3-D);
    - ``comm``: the nearest other UAV is farther than ``comm_range`` (out of the network);
    - ``no_fly``: inside one of the ``no_fly_zones`` cylinders (horizontal distance < radius).
    """
    p = np.asarray(position, dtype=np.float64)
    d = pairwise_distances(p)
    nearest = d.min(-1)
    out = {"separation": nearest < cfg.min_separation, "comm": nearest > cfg.comm_range}
    nf = np.zeros(p.shape[:-1], dtype=bool)
    for zx, zy, zr in cfg.no_fly_zones:
        nf |= np.hypot(p[..., 0] - zx, p[..., 1] - zy) < zr
    out["no_fly"] = nf
    return out


def waypoint_legs(waypoints: NDArray[np.float64]) -> tuple[FloatArray, FloatArray]:
    """The legs of a waypoint polyline (W, 3) m: their lengths (W - 1,) and the distance along
    the path at each waypoint (W,), m (what :func:`waypoint_position` walks; the compiled step
    walks them too)."""
    seg = np.sqrt(((waypoints[1:] - waypoints[:-1]) ** 2).sum(-1))
    return seg, np.concatenate([[0.0], np.cumsum(seg)])


def waypoint_position(waypoints: ArrayLike, speed: float, t: ArrayLike) -> FloatArray:
    """Position along a waypoint polyline at constant speed, stopping at the last point.

    Args:
        waypoints: (W, 3) m, W >= 1. speed: m/s. t: (...) time since the first waypoint, s.

    Returns:
        (..., 3) position, m.
    """
    w = np.asarray(waypoints, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if len(w) == 1:
        return np.broadcast_to(w[0], t.shape + (3,)).copy()
    seg, cum = waypoint_legs(w)
    dist = np.clip(speed * t, 0.0, cum[-1])
    k = np.clip(np.searchsorted(cum, dist, side="right") - 1, 0, len(w) - 2)
    frac = np.where(seg[k] > 0, (dist - cum[k]) / np.where(seg[k] > 0, seg[k], 1.0), 0.0)
    return w[k] + frac[..., None] * (w[k + 1] - w[k])


def emitter_random_step(
    position: ArrayLike, heading: ArrayLike, turn_noise: ArrayLike, speed: float, dt: float, turn_std: float
) -> tuple[FloatArray, FloatArray]:
    """Random manoeuvring emitter: heading += turn_std * turn_noise, then move at ``speed``.

    Args:
        position (..., 3) m; heading (...) rad; turn_noise (...) standard normals.

    Returns:
        new position (..., 3) (z unchanged) and heading (...).
    """
    h = wrap_angle(np.asarray(heading) + turn_std * np.asarray(turn_noise))
    p = np.array(position, dtype=np.float64, copy=True)
    p[..., 0] += speed * dt * np.cos(h)
    p[..., 1] += speed * dt * np.sin(h)
    return p, h


def sample_start(cfg: ScenarioConfig, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """Uniform start positions in ``start_area`` at ``start_altitude``, pairs at least
    ``min_start_separation`` apart horizontally (offending UAVs are redrawn), and uniform headings.

    Returns:
        position (M, 3) m and heading (M,) rad. Draw order is fixed, so a seed fixes the start.
    """
    x0, x1, y0, y1 = cfg.start_area
    m = cfg.n_uavs
    xy = np.stack([rng.uniform(x0, x1, m), rng.uniform(y0, y1, m)], -1)
    for _ in range(1000):
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        close = np.triu(d < cfg.min_start_separation)  # redraw the later UAV of each close pair
        bad = close.any(0)
        if not bad.any():
            break
        k = int(bad.sum())
        xy[bad] = np.stack([rng.uniform(x0, x1, k), rng.uniform(y0, y1, k)], -1)
    else:  # pragma: no cover - the config check on packing density makes this unreachable in practice
        raise ValueError("could not place UAVs at min_start_separation; lower it or enlarge start_area")
    pos = np.concatenate([xy, np.full((m, 1), cfg.start_altitude)], -1)
    heading = rng.uniform(-np.pi, np.pi, m)
    return pos, heading

"""One call for an engineer: the next commands and the localisation set for a swarm you describe.

    from baselines import plan

    p = plan("screening", uav_positions, emitter=(80e3, 20e3, 0.0), emitter_cov=np.diag([4e6, 4e6, 1e6]))
    p.selected, p.gdop_m, p.next_positions

:func:`plan` builds what the swarm knows (:func:`tdoa_env.core.plan_state`: your UAVs, your
emitter estimate and covariance as the tracker's state), lets any harness method decide on it
(:data:`baselines.harness.METHODS`, ``py:module:factory`` or ``model:PATH``), and previews the step
(:func:`tdoa_env.core.preview_step`: the UAVs' motion, the tracker's prediction, the set the
method's selection mode chooses), exactly as the env would run it from that state. No env, no
reset options, no selection mode to match by hand.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tdoa_env import (
    ScenarioConfig,
    check_action,
    check_covariance,
    measuring_sets,
    plan_state,
    preview_step,
    real_array,
    scenario_gdop,
    subset_table,
    view_of,
)
from tdoa_env.envs.interface import CORE_SELECTION, action_width, check_selection, split_action

from .checks import check_int
from .harness import check_methods, make_policy
from .policy import Policy

__all__ = ["Plan", "plan"]

@dataclass(frozen=True)
class Plan:
    """What :func:`plan` returns for a swarm of M UAVs and a set of k.

    Attributes:
        method: the method that decided. selection: its selection mode (the env's ``selection``).
        action: (M, 3) the env's action in [-1, 1] (speed, heading and climb-rate changes as
            fractions of one step's limits), or (M, 4) with the set bids for ``selection="action"``.
        next_positions: (M, 3) the UAVs one step (``cfg.dt``) later, m.
        speed, heading, climb: (M,) their commanded speed (m/s), heading (rad, from +x towards
            +y) and climb rate (m/s) over that step.
        selected: (n,) the receivers that measure at that step: the set, ascending (the first
            is the TDOA reference), then its support where ``n_select_max`` lets the set grow
            (n = k plus the support used).
        predicted_emitter: (3,) the tracker's prediction for that step, m.
        gdop_m: the predicted RMS fix error of ``selected`` at ``predicted_emitter``, m (GDOP with
            the scenario's noise; inf for degenerate geometry).
    """

    method: str
    selection: str
    action: NDArray[np.float64]
    next_positions: NDArray[np.float64]
    speed: NDArray[np.float64]
    heading: NDArray[np.float64]
    climb: NDArray[np.float64]
    selected: NDArray[np.intp]
    predicted_emitter: NDArray[np.float64]
    gdop_m: float


def _vector(name: str, x: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.float64]:
    a = real_array(name, x)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} holds NaN or inf")
    return a


def _track(cfg: ScenarioConfig, emitter: ArrayLike, emitter_cov: ArrayLike | None,
           emitter_velocity: ArrayLike | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The tracker's state (6,) and covariance (6, 6) from the user's estimate."""
    pos = _vector("emitter", emitter, (3,))
    vel = np.zeros(3) if emitter_velocity is None else _vector("emitter_velocity", emitter_velocity, (3,))
    cov = np.eye(3) * 1e6 if emitter_cov is None else real_array("emitter_cov", emitter_cov)  # default 1 km per axis
    if cov.ndim != 2:
        raise ValueError(f"emitter_cov must have shape (3, 3) (position) or (6, 6) (position, velocity), "
                         f"got {cov.shape}")
    cov = check_covariance("emitter_cov", cov, sizes=(3, 6), definite=True, degenerate=False)[0]
    full = np.zeros((6, 6))
    if cov.shape == (6, 6):
        full = cov.copy()
    else:
        full[:3, :3] = cov
        full[3:, 3:] = cfg.tracker.init_speed_std ** 2 * np.eye(3)
    return np.concatenate([pos, vel]), full


def plan(
    method: str | Policy,
    uav_positions: ArrayLike,
    emitter: ArrayLike,
    emitter_cov: ArrayLike | None = None,
    scenario: str | ScenarioConfig = "paper",
    uav_velocities: ArrayLike | None = None,
    uav_headings: ArrayLike | None = None,
    emitter_velocity: ArrayLike | None = None,
    seed: int = 0,
) -> Plan:
    """The next commands and localisation set that ``method`` chooses for your swarm.

    Args:
        method: a harness method name (``"screening"``, ``"substitute-safe"``, ...; not
            ``lower-bound``), ``py:module:factory``, ``model:PATH``, or a
            :class:`~baselines.policy.Policy`.
        uav_positions: (M, 3) UAV positions, m (x east, y north, z up). The scenario's
            ``n_uavs`` becomes M.
        emitter: (3,) your estimate of the emitter's position, m.
        emitter_cov: its covariance, (3, 3) m^2, or (6, 6) with the velocity's (m, m/s);
            default 1 km^2 per axis. A (3, 3) gets the scenario's ``tracker.init_speed_std``
            for the velocity.
        scenario: a preset name, a TOML path or a :class:`~tdoa_env.ScenarioConfig`: the
            motion limits, the noise, the set size, the constraints.
        uav_velocities: (M, 3) m/s; speed and heading are taken from the horizontal part, the
            climb rate from z. Default: at rest, heading ``uav_headings``.
        uav_headings: (M,) rad, the headings of UAVs at rest (default 0, +x); ignored where
            ``uav_velocities`` gives a horizontal speed.
        emitter_velocity: (3,) m/s, the estimate's velocity (default 0).
        seed: the policy's generator seed (stochastic methods: the PSO planners, random).

    Returns:
        a :class:`Plan`. ``ValueError`` naming the argument for bad input.
    """
    check_int("seed", seed, 0)
    if isinstance(method, str):
        check_methods([method])  # an unknown name, a prefix with no loader, a missing model file
    policy = make_policy(method)  # the lower bound: a bound, not a policy
    cfg = ScenarioConfig.from_spec(scenario)
    pos = real_array("uav_positions", uav_positions)
    if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) < cfg.n_select:
        raise ValueError(f"uav_positions must have shape (M, 3) with M >= n_select = {cfg.n_select}, got {pos.shape}")
    if not np.isfinite(pos).all():
        raise ValueError("uav_positions holds NaN or inf")
    m = len(pos)
    if m != cfg.n_uavs:
        cfg = dataclasses.replace(cfg, n_uavs=m)
    heading = np.zeros(m) if uav_headings is None else _vector("uav_headings", uav_headings, (m,))
    speed, climb = np.zeros(m), np.zeros(m)
    if uav_velocities is not None:
        vel = _vector("uav_velocities", uav_velocities, (m, 3))
        speed = np.hypot(vel[:, 0], vel[:, 1])
        heading = np.where(speed > 0, np.arctan2(vel[:, 1], vel[:, 0]), heading)
        climb = vel[:, 2]
    mean, cov = _track(cfg, emitter, emitter_cov, emitter_velocity)
    selection = check_selection(policy.selection)
    check = getattr(policy, "check", None)
    if callable(check):
        check(cfg)  # a model: its observation space must fit
    table = subset_table(cfg)
    state = plan_state(cfg, pos[None], mean[None], cov[None], speed[None], heading[None], climb[None], table)
    policy.reset(cfg, table, np.random.default_rng([seed, 1]))
    raw = np.asarray(policy.act(view_of(state)), dtype=np.float64)
    action = check_action(raw[0] if raw.ndim == 3 else raw, (m, action_width(selection)), "the method's action")
    motion, scores = split_action(action[None], selection)
    ahead = preview_step(cfg, state, motion, CORE_SELECTION[selection], scores, table)
    predicted = ahead.track_mean[0, :3]
    full = measuring_sets(ahead.selected, ahead.support)[0]
    selected = full[full >= 0]
    g = float(scenario_gdop(cfg, ahead.uav_pos[0][selected][None], predicted[None], selected[None], ahead.step[:1])[0])
    return Plan(method=getattr(policy, "name", str(method)), selection=selection, action=action,
                next_positions=ahead.uav_pos[0], speed=ahead.uav_speed[0], heading=ahead.uav_heading[0],
                climb=ahead.uav_climb[0], selected=selected, predicted_emitter=predicted, gdop_m=g)

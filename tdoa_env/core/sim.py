"""The batched swarm simulation that every front-end (Gymnasium, PettingZoo, vector env) runs.

One module though over 450 lines: the state, the draws and the step's stages are one pipeline
whose order is the simulation's definition (and the golden episodes'), read top to bottom.

A :class:`SwarmState` holds B independent episodes. :func:`reset_state` and :func:`step_state`
are pure: all randomness arrives as standard-normal / uniform draws made beforehand by
:func:`draw_reset` and :func:`draw_step` from each episode's own ``np.random.Generator``, so a
batch of B episodes reproduces B single episodes draw for draw.

One step (``cfg.dt`` seconds):
 1. the UAVs apply their actions (:func:`~tdoa_env.core.motion.uav_step`);
 2. the emitter moves (a model of :data:`~tdoa_env.core.emitter.EMITTER_MODELS`);
 3. the tracker predicts to the new time;
 4. the localisation set is chosen: ``"best"`` (exhaustive best GDOP at the tracker's predicted
    emitter position, exact at any swarm size: ~10 ns per set, ~0.7 s per step at M = 200),
    ``"screened"`` (for large swarms: every ``screen_period`` steps a full ranking keeps its
    ``screen_pool`` best sets; in between only those, the current set and its single-member
    swaps are ranked, ``screen_pool + 1 + k (M - k)`` sets, so the step costs O(M) instead
    of O(M^k); its gap to "best" is measured in ``benchmarks/bench_scale.py``), ``"scores"``
    (the n_select UAVs with the highest scores) or ``"fixed"`` (the set chosen at reset);
    with ``n_select_max`` the set then takes its support receivers (:func:`augment_sets` for
    "best" and "screened", the next bids above 0 for "scores", none for "fixed"; none at reset);
 5. the set measures TDOA from the true emitter, the fusion centre solves the fix from the
    receivers' believed positions with the prediction as prior, and the tracker is updated
    with the fix's CRLB (evaluated at the fix, as the swarm cannot know the truth);
 6. outputs: GDOP at the truth (m), fix and track errors (m), per-UAV violations, reward.

At reset the whole swarm takes an acquisition fix (all M receivers, Chan-Ho or the coplanar
fallback) that starts the track, so the first decision already has an estimate to work with.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray

from ._util import gather_rows, norm
from .clocks import beacon_correction
from .config import MAX_SCENARIO_SIGMA, ScenarioConfig
from .emitter import emitter_start, emitter_step
from .geometry import (
    SubsetTable,
    combinations_index,
    toa_sigma,
    unchecked_best_subsets,
    unchecked_crlb,
    unchecked_gdop,
)
from .locate import unchecked_locate
from .measurement import tdoa_from_noise
from .motion import constraint_violations, sample_start, uav_step, waypoint_legs
from .nlos import locate_robust, on_inliers
from .receivers import (
    advance_clocks,
    beacon_on,
    clock_known_std,
    clocks_on,
    nlos_bias,
    nlos_link_probability,
    nlos_on,
    uav_timing_std,
)
from .redundancy import failure_probability, set_value, tolerated_outliers
from .tracker import kf_init, kf_predict, kf_update

__all__ = [
    "SELECTIONS",
    "pool_size",
    "scenario_gdop",
    "scenario_crlb",
    "scenario_best_subsets",
    "SwarmState",
    "StepOutput",
    "draw_reset",
    "draw_acquisition",
    "draw_step",
    "stack_draws",
    "draw_steps",
    "reset_state",
    "step_state",
    "compiled_covers",
    "rollout_gdop",
    "Preview",
    "preview_step",
    "plan_state",
    "sigma_toa_for",
    "sigma_pos_for",
    "subset_table",
    "SwarmView",
    "view_of",
    "bid_set",
    "bid_support",
    "measuring_sets",
    "member_mask",
    "held_course_gdop",
    "flipped_bid_gdop",
    "check_bid_credit",
    "augment_sets",
    "scenario_set_values",
    "RECEIVER_DRAWS",
]

FloatArray = NDArray[np.float64]
SELECTIONS = ("best", "screened", "scores", "fixed")
ROBUST_ACQUISITION_SUBSETS = 70
"""The robust locator's acquisition fix (all M receivers) searches this many sets of 4 (as many
as all C(8, 4) of a set of 8): C(20, 4) = 4,845 would cost ~1 s per reset."""
RECEIVER_DRAWS = ("toa", "pos_noise", "beacon", "nlos_uniform", "nlos_exponential")
"""The keys of a step's draws made per receiver ((B, K, ...), K = ``cfg.set_size_max``): a set of
n receivers uses the first n."""

@dataclass(frozen=True)
class SwarmState:
    """B episodes of the swarm. Shapes: B episodes, M UAVs, k = n_select.

    Attributes:
        step: (B,) int steps taken. uav_pos: (B, M, 3) m. uav_speed, uav_heading, uav_climb:
        (B, M) m/s, rad, m/s. emitter_pos: (B, 3) true emitter, m. emitter_heading: (B,) rad.
        track_mean: (B, 6) tracker state (m, m/s). track_cov: (B, 6, 6). track_misses: (B,) int
        consecutive rejected fixes. selected: (B, k) int current localisation set (reference
        first). fixed_set: (B, k) the set chosen at reset. fix: (B, 3) last fix, m (+inf: none).
        gdop_estimate: (B,) GDOP of ``selected`` at the prediction it was chosen for, m (what
        the swarm can compute of its own accuracy). pool: (B, P, k) int the sets kept by the last
        full ranking for ``selection="screened"``, best first (P = min(screen_pool, C(M, k))).
        clock_state: (B, M, 2) each UAV's clock (offset s, drift s/s; zeros with synchronised
        clocks), :func:`~tdoa_env.core.receivers.advance_clocks`. support: (B, E) int, the
        support receivers measuring beside ``selected`` (E = ``cfg.n_support``, 0 unless
        ``n_select_max`` is set; the used ones first, ascending, the rest -1; see
        :func:`measuring_sets`).
    """

    step: NDArray[np.int64]
    uav_pos: FloatArray
    uav_speed: FloatArray
    uav_heading: FloatArray
    uav_climb: FloatArray
    emitter_pos: FloatArray
    emitter_heading: FloatArray
    track_mean: FloatArray
    track_cov: FloatArray
    track_misses: NDArray[np.int64]
    selected: NDArray[np.intp]
    fixed_set: NDArray[np.intp]
    fix: FloatArray
    gdop_estimate: FloatArray
    pool: NDArray[np.intp]
    clock_state: FloatArray
    support: NDArray[np.intp]

    def replace(self, **changes: object) -> SwarmState:
        return dataclasses.replace(self, **changes)

    def take(self, index: NDArray[np.intp] | slice) -> SwarmState:
        """The episodes at ``index`` (keeps the batch axis)."""
        return SwarmState(**{f.name: getattr(self, f.name)[index] for f in dataclasses.fields(self)})

    def put(self, mask: NDArray[np.bool_], other: SwarmState) -> SwarmState:
        """This state with the episodes where ``mask`` (B,) is true taken from ``other``."""
        out = {}
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            out[f.name] = np.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)
        return SwarmState(**out)

    @property
    def batch_size(self) -> int:
        return int(self.step.shape[0])


@dataclass(frozen=True)
class SwarmView:
    """What the swarm knows of B episodes: a :class:`SwarmState` without the true emitter.

    Planners and heuristics take this, so the truth cannot leak into a decision. Fields as in
    :class:`SwarmState` (``step``, ``uav_*``, ``track_mean``, ``track_cov``, ``selected``,
    ``fixed_set``, ``fix``, ``gdop_estimate``, ``support``).
    """

    step: NDArray[np.int64]
    uav_pos: FloatArray
    uav_speed: FloatArray
    uav_heading: FloatArray
    uav_climb: FloatArray
    track_mean: FloatArray
    track_cov: FloatArray
    selected: NDArray[np.intp]
    fixed_set: NDArray[np.intp]
    fix: FloatArray
    gdop_estimate: FloatArray
    support: NDArray[np.intp]

    @property
    def batch_size(self) -> int:
        return int(self.step.shape[0])

    @property
    def predicted(self) -> FloatArray:
        """(B, 3) the tracker's emitter position estimate, m."""
        return self.track_mean[:, :3]


_VIEW_FIELDS = tuple(f.name for f in dataclasses.fields(SwarmView))


def view_of(state: SwarmState, copy: bool = True) -> SwarmView:
    """The swarm's knowledge in ``state``: copies, so a planner cannot change the episode; with
    ``copy=False`` the state's own arrays, for a reader that writes nothing (the observation)."""
    if copy:
        return SwarmView(**{name: np.array(getattr(state, name)) for name in _VIEW_FIELDS})
    return SwarmView(**{name: getattr(state, name) for name in _VIEW_FIELDS})


@dataclass(frozen=True)
class StepOutput:
    """What a step (or reset) reports, batched over B.

    Attributes:
        gdop: (B,) sqrt(trace CRLB) of the set at the true emitter, m (the predicted RMS fix error).
        gdop_estimate: (B,) the same at the tracker's predicted emitter position (what the swarm
            can compute), m.
        fix_error: (B,) |fix - truth|, m (+inf when no fix). track_error: (B,) |track - truth|, m.
        fix_accepted: (B,) bool, the tracker took the fix.
        selected: (B, k) the set that measured (with ``support``, where ``n_select_max`` is set).
        violations: dict of (B, M) bool: ``separation``, ``comm``, ``no_fly``.
        support: (B, E) the support receivers that measured beside ``selected`` (-1: none).
    """

    gdop: FloatArray
    gdop_estimate: FloatArray
    fix_error: FloatArray
    track_error: FloatArray
    fix_accepted: NDArray[np.bool_]
    selected: NDArray[np.intp]
    violations: dict[str, NDArray[np.bool_]]
    support: NDArray[np.intp]

    @property
    def set_size(self) -> NDArray[np.intp]:
        """(B,) the receivers that measured: k plus the support used."""
        return self.selected.shape[-1] + (self.support >= 0).sum(-1)


def subset_table(cfg: ScenarioConfig) -> SubsetTable:
    """All C(n_uavs, n_select) localisation sets of the scenario."""
    return combinations_index(cfg.n_uavs, cfg.n_select)


def _per_member(values: FloatArray, members: NDArray[np.intp]) -> FloatArray:
    """``values`` (M,) or (..., M) per UAV at ``members`` (..., n) (leading axes broadcast)."""
    if values.ndim == 1:
        return values[members]
    lead = np.broadcast_shapes(values.shape[:-1], members.shape[:-1])
    return np.take_along_axis(np.broadcast_to(values, lead + values.shape[-1:]),
                              np.broadcast_to(members, lead + members.shape[-1:]), -1)


def _own_timing_std(cfg: ScenarioConfig, members: NDArray[np.intp] | None) -> FloatArray | float:
    """Each receiver's timing std at the reference range, m: ``sigma_toa``, or its class's
    (..., n) where the scenario's receivers differ (``members`` then needed)."""
    if not cfg.receivers:
        return cfg.sigma_toa
    if members is None:
        raise ValueError("members (the UAV index of each receiver) are needed: the scenario's receivers differ")
    return uav_timing_std(cfg)[np.asarray(members)]


def _timing_std(cfg: ScenarioConfig, sensors: FloatArray, emitter: FloatArray,
                members: NDArray[np.intp] | None) -> FloatArray | float:
    """The receivers' timing std alone (no clock), m: scalar or (..., n), with the range noise
    model's growth (capped at 1e6 m)."""
    base = _own_timing_std(cfg, members)
    if cfg.noise_model == "constant":
        return base
    ratio = toa_sigma(sensors, emitter, 1.0, cfg.noise_reference_range, cfg.noise_range_exponent, max_sigma=np.inf)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.minimum(np.where(np.asarray(base) > 0, base * ratio, 0.0), MAX_SCENARIO_SIGMA)


def _clock_std(cfg: ScenarioConfig, members: NDArray[np.intp] | None, step: ArrayLike | None
               ) -> FloatArray | float | None:
    """What the receivers' clocks add to their std, m: the offsets' known std at ``step``, or
    ``beacon_sigma`` where a beacon removes them; None with synchronised clocks."""
    if not clocks_on(cfg):
        return None
    if beacon_on(cfg):
        return cfg.beacon_sigma
    if step is None and any(c.clock == "free-running" for c in cfg.uav_classes):
        raise ValueError("step is needed: free-running clock offsets grow between syncs")
    st = np.asarray(0 if step is None else step, dtype=np.int64)
    known = clock_known_std(cfg, st.reshape(-1)).reshape(st.shape + (cfg.n_uavs,))
    if not cfg.receivers:
        return known[..., :1]  # every UAV's clock alike
    if members is None:
        raise ValueError("members (the UAV index of each receiver) are needed: the scenario's receivers differ")
    return _per_member(known, np.asarray(members))


def _with_clocks(timing: FloatArray | float, clock: FloatArray | float | None) -> FloatArray | float:
    return timing if clock is None else np.minimum(np.hypot(timing, clock), MAX_SCENARIO_SIGMA)


def sigma_toa_for(cfg: ScenarioConfig, sensors: FloatArray, emitter: FloatArray,
                  members: NDArray[np.intp] | None = None, step: ArrayLike | None = None) -> FloatArray | float:
    """The std of each receiver's arrival time that the fusion centre weighs and every bound
    uses, for receivers (..., n, 3) seeing an emitter (..., 3), m: the scalar ``sigma_toa`` for
    the constant model, (..., n) per receiver for ``noise_model = "range"`` (capped at the
    ceiling of ``sigma_toa``, 1e6 m: a receiver that far beyond the reference range is useless).

    With the measurement errors of docs/errors.md: each receiver's class's timing std, combined
    with its clock offset's known std at ``step`` (``hypot``), or with ``beacon_sigma`` where a
    beacon removes the offsets; capped at 1e6 m.

    Args:
        members: (..., n) int, the UAV index of each receiver; needed when the scenario's
            ``receivers`` differ (``ValueError`` otherwise).
        step: the step (scalar or broadcasting against ``members``' leading axes); needed with
            free-running clocks (their offsets' std grows between syncs).
    """
    return _with_clocks(_timing_std(cfg, sensors, emitter, members), _clock_std(cfg, members, step))


def sigma_pos_for(cfg: ScenarioConfig, sensors: FloatArray, emitter: FloatArray) -> FloatArray | float:
    """The receivers' own-position error as range noise, m: ``sigma_pos`` (the isotropic error
    projected on the line of sight), or, where a beacon corrects the clocks, ``sigma_pos |u_e -
    u_b|`` per receiver (..., n): the beacon's ranges are predicted from the same believed
    positions, so a position error enters along the difference of the unit vectors to the
    emitter and to the beacon (0 to 2 times ``sigma_pos``)."""
    if not beacon_on(cfg):
        return cfg.sigma_pos
    xb = np.asarray(cfg.beacon)

    def unit(d: FloatArray) -> FloatArray:
        r = norm(d)[..., None]
        return np.divide(d, r, out=np.zeros_like(d), where=r > 0)

    diff = unit(np.asarray(emitter)[..., None, :] - sensors) - unit(xb - sensors)
    return cfg.sigma_pos * norm(diff)


def scenario_gdop(cfg: ScenarioConfig, sensors: FloatArray, emitter: FloatArray,
                  members: NDArray[np.intp] | None = None, step: ArrayLike | None = None) -> FloatArray:
    """GDOP (m) of sets (..., n, 3) seeing emitters (..., 3) under the scenario's noise and
    estimator (the altitude-constrained one with ``altitude_constraint``): the one GDOP that the
    selection, the reward, the infos and the planners use. ``members`` and ``step`` as
    :func:`sigma_toa_for` (needed with receivers that differ)."""
    return unchecked_gdop(sensors, emitter, sigma_toa_for(cfg, sensors, emitter, members, step),
                          sigma_pos_for(cfg, sensors, emitter), cfg.sigma_altitude)


def scenario_crlb(cfg: ScenarioConfig, sensors: FloatArray, emitter: FloatArray,
                  members: NDArray[np.intp] | None = None, step: ArrayLike | None = None) -> FloatArray:
    """CRLB (..., 3, 3), m^2, of the scenario's estimator (see :func:`scenario_gdop`)."""
    return unchecked_crlb(sensors, emitter, sigma_toa_for(cfg, sensors, emitter, members, step),
                          sigma_pos_for(cfg, sensors, emitter), cfg.sigma_altitude)


def scenario_best_subsets(cfg: ScenarioConfig, positions: FloatArray, emitter: FloatArray, top: int,
                          table: SubsetTable | NDArray[np.intp], step: ArrayLike | None = None,
                          among: NDArray[np.intp] | None = None) -> tuple[NDArray[np.intp], FloatArray]:
    """The ``top`` best sets (..., top, k) of the whole swarm's receivers (..., M, 3) at emitters
    (..., 3) by :func:`scenario_gdop`, and their GDOP (m): ``table`` all sets or per-swarm lists
    (..., C, k). ``step`` as :func:`sigma_toa_for`. ``among``: (n,) UAV indices, the sets of
    these UAVs only (``table`` then over n receivers; the result in UAV indices)."""
    uavs = np.arange(positions.shape[-2]) if among is None else np.asarray(among)
    sub = positions if among is None else positions[..., uavs, :]
    members = np.broadcast_to(uavs, np.shape(step) + uavs.shape) if step is not None and np.ndim(step) else uavs
    idx, g = unchecked_best_subsets(sub, emitter, top, sigma_toa_for(cfg, sub, emitter, members, step),
                                    sigma_pos_for(cfg, sub, emitter), table, sigma_altitude=cfg.sigma_altitude)
    return (idx if among is None else uavs[idx]), g


def draw_reset(cfg: ScenarioConfig, rng: np.random.Generator) -> dict[str, FloatArray]:
    """All random draws of one episode's reset, from its generator (fixed order): the swarm's
    start, then :func:`draw_acquisition`'s."""
    pos, heading = sample_start(cfg, rng)
    return {"uav_pos": pos, "uav_heading": heading} | draw_acquisition(cfg, rng)


def draw_acquisition(cfg: ScenarioConfig, rng: np.random.Generator) -> dict[str, FloatArray]:
    """The draws of one emitter's reset after the swarm's start (fixed order): the acquisition
    fix's noise, the emitter's start heading and the error models' draws (each further emitter
    of :mod:`~tdoa_env.core.multi` makes these after the first's)."""
    m = cfg.n_uavs
    out = {
        "toa": rng.standard_normal(m),
        "pos_noise": rng.standard_normal((m, 3)),
        "emitter_heading": rng.uniform(-np.pi, np.pi, ()),
    }
    if cfg.altitude_constraint:  # the terrain-model error of the altitude pseudo-measurement
        out["altitude"] = rng.standard_normal(())
    out.update(_error_draws(cfg, rng, m))
    return out


def _error_draws(cfg: ScenarioConfig, rng: np.random.Generator, n: int) -> dict[str, FloatArray]:
    """The measurement errors' draws of a fix by ``n`` receivers, after every other draw (none
    when the errors are off, so that the other draws are those of a scenario without them)."""
    out = {}
    if clocks_on(cfg):
        out["clock"] = rng.standard_normal((cfg.n_uavs, 2))  # every UAV's clock runs, measuring or not
    out.update(_receiver_error_draws(cfg, rng, n))
    return out


def _receiver_error_draws(cfg: ScenarioConfig, rng: np.random.Generator, n: int) -> dict[str, FloatArray]:
    """The measurement errors' draws made per receiver, for ``n`` receivers (the beacon's timing
    noise, the NLOS links')."""
    out = {}
    if beacon_on(cfg):
        out["beacon"] = rng.standard_normal(n)
    if nlos_on(cfg):
        out["nlos_uniform"] = rng.random(n)
        out["nlos_exponential"] = rng.standard_exponential(n)
    return out


def draw_step(cfg: ScenarioConfig, rng: np.random.Generator) -> dict[str, FloatArray]:
    """All random draws of one episode's step, from its generator (fixed order). With
    ``n_select_max`` the receivers' draws (:data:`RECEIVER_DRAWS`) are made for the largest set,
    ``cfg.set_size_max`` (a smaller set uses the first ones): those of the set of ``n_select``
    from ``rng`` as without the field, the support's from a child generator spawned from it
    (``Generator.spawn``: its seed sequence's next child, which leaves ``rng``'s own stream
    where it was), so that an episode draws from ``rng`` exactly what the scenario without the
    field draws: the emitter's path and the set of ``n_select``'s noise are common random
    numbers across set-size settings."""
    k = cfg.n_select
    z = rng.standard_normal(k * 4 + 1 + int(cfg.altitude_constraint))
    out = {"toa": z[:k], "pos_noise": z[k : 4 * k].reshape(k, 3), "turn": z[4 * k]}
    if cfg.altitude_constraint:  # the terrain-model error of the altitude pseudo-measurement
        out["altitude"] = z[4 * k + 1]
    out.update(_error_draws(cfg, rng, k))
    e = cfg.n_support
    if e:
        child = rng.spawn(1)[0]
        extra = child.standard_normal(4 * e)
        more = {"toa": extra[:e], "pos_noise": extra[e:].reshape(e, 3)} | _receiver_error_draws(cfg, child, e)
        for key, v in more.items():
            out[key] = np.concatenate([out[key], v])
    return out


def draw_steps(cfg: ScenarioConfig, rngs: Sequence[np.random.Generator]) -> dict[str, FloatArray]:
    """The step's draws of B episodes, one generator each: ``stack_draws([draw_step(cfg, r) for r
    in rngs])``, the same values. Where the step draws one block of normals (no clock, beacon,
    NLOS or support draws) each generator fills its row of one (B, n) array in place, with no
    dict per episode; the keys are then views of it."""
    if clocks_on(cfg) or beacon_on(cfg) or nlos_on(cfg) or cfg.n_support:
        return stack_draws([draw_step(cfg, r) for r in rngs])
    k = cfg.n_select
    z = np.empty((len(rngs), k * 4 + 1 + int(cfg.altitude_constraint)))
    for row, rng in zip(z, rngs, strict=True):
        rng.standard_normal(out=row)  # the n normals draw_step draws, in its order
    out = {"toa": z[:, :k], "pos_noise": z[:, k : 4 * k].reshape(-1, k, 3), "turn": z[:, 4 * k]}
    if cfg.altitude_constraint:
        out["altitude"] = z[:, 4 * k + 1]
    return out


def stack_draws(draws: list[dict[str, FloatArray]]) -> dict[str, FloatArray]:
    """Stack per-episode draws into batched arrays (leading axis B)."""
    if len(draws) == 1:  # one episode (the single envs' every step): a leading axis, no stacking
        return {key: np.asarray(v)[None].copy() for key, v in draws[0].items()}
    return {key: np.stack([np.asarray(d[key]) for d in draws]) for key in draws[0]}


def _measure(
    cfg: ScenarioConfig,
    uav_pos: FloatArray,
    selected: NDArray[np.intp],
    emitter: FloatArray,
    prior: FloatArray | None,
    draws: dict[str, FloatArray],
    step: NDArray[np.int64],
    offsets: FloatArray | None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The set measures and is solved: returns (fix (B, 3), fix covariance (B, 3, 3), true-sensor
    positions (B, k, 3)). ``offsets`` (B, M): every UAV's clock offset as range, m (None:
    synchronised)."""
    sensors = gather_rows(uav_pos, selected)
    own = None if offsets is None else np.take_along_axis(offsets, selected, -1)  # the set's clock offsets
    bias = own
    if "nlos_uniform" in draws:
        nlos = nlos_bias(cfg, sensors, emitter, draws["nlos_uniform"], draws["nlos_exponential"])
        bias = nlos if bias is None else bias + nlos
    dr, believed = tdoa_from_noise(sensors, emitter, draws["toa"], draws["pos_noise"],
                                   _timing_std(cfg, sensors, emitter, selected), cfg.sigma_pos, bias)
    if beacon_on(cfg):  # the beacon's signal carries the same offsets: removing its excess removes them
        xb = np.broadcast_to(np.asarray(cfg.beacon), emitter.shape)
        drb, _ = tdoa_from_noise(sensors, xb, draws["beacon"], np.zeros(sensors.shape), cfg.beacon_sigma, 0.0, own)
        dr = beacon_correction(dr, drb, believed, xb)
    # The fusion centre weights the receivers with what it can know: the noise model at the
    # prior (the tracker's prediction) seen from the believed positions; equal weights for the
    # acquisition fix, which has no prior. (The true emitter sets only the measurement noise.)
    pos_est: FloatArray | float = cfg.sigma_pos
    if prior is not None:
        sig_est = sigma_toa_for(cfg, believed, prior, selected, step)
        pos_est = sigma_pos_for(cfg, believed, prior)
    else:  # the acquisition fix: each receiver's own std, range noise aside (no emitter estimate yet)
        sig_est = _with_clocks(_own_timing_std(cfg, selected), _clock_std(cfg, selected, step))
    sig_eff = np.sqrt(np.asarray(sig_est) ** 2 + np.asarray(pos_est) ** 2) * np.ones(sensors.shape[:-1])
    b = sensors.shape[0]
    alt: tuple[FloatArray, FloatArray] | tuple[None, None] = (None, None)
    if cfg.altitude_constraint:  # a ground emitter: the surface height is a pseudo-measurement of z
        noise = np.zeros(b) if "altitude" not in draws else np.asarray(draws["altitude"], dtype=np.float64).reshape(b)
        alt = (cfg.ground_altitude + cfg.altitude_std * noise, np.full(b, cfg.altitude_std))
    inliers = None
    if cfg.locator == "robust":
        fix, inliers = locate_robust(believed, dr, prior, sig_eff, 4.0, alt[0], alt[1],
                                     None if prior is not None else ROBUST_ACQUISITION_SUBSETS)
    elif cfg.altitude_constraint:
        fix = unchecked_locate(believed, dr, prior, sig_eff, alt[0], alt[1])
    else:
        fix = unchecked_locate(believed, dr, prior, sig_eff)
    ok = np.isfinite(fix).all(-1)
    safe_fix = np.where(ok[:, None], fix, believed.mean(1) + np.array([0.0, 0.0, -1.0]))
    if inliers is None:
        cov = scenario_crlb(cfg, believed, safe_fix, selected, step)
    else:  # the bound of the receivers the fix rests on
        sig = np.asarray(sigma_toa_for(cfg, believed, safe_fix, selected, step)) * np.ones(sensors.shape[:-1])
        sp = np.asarray(sigma_pos_for(cfg, believed, safe_fix)) * np.ones(sensors.shape[:-1])
        cov = on_inliers(inliers, lambda ss, sg, p, fx: unchecked_crlb(ss, fx, sg, p, cfg.sigma_altitude),
                         [believed, sig, sp], [safe_fix])
    cov = np.where(ok[:, None, None], cov, np.inf)
    return fix, cov, sensors


def measuring_sets(selected: NDArray[np.intp], support: NDArray[np.intp]) -> NDArray[np.intp]:
    """(B, k + E) the receivers that measure: the set ``selected`` (B, k), reference first, then
    its ``support`` (B, E) (the used ones first; -1 pads the rest, so a row of n receivers is
    its first n entries)."""
    return np.concatenate([selected, support], -1)


def member_mask(selected: NDArray[np.intp], support: NDArray[np.intp], m: int,
                dtype: DTypeLike = bool) -> NDArray[Any]:
    """(..., M) true (1 in ``dtype``) for the UAVs that measure: the sets ``selected`` (..., k)
    and their used ``support`` (..., E; -1 pads), of swarms of ``m`` UAVs."""
    lead = selected.shape[:-1]
    flat = np.zeros((math.prod(lead), m), dtype=dtype)
    rows = np.arange(flat.shape[0])[:, None]
    # fancy indexing (put_along_axis's cost is its index set-up); explicit widths: an empty batch too
    flat[rows, selected.reshape(flat.shape[0], selected.shape[-1])] = True
    if support.shape[-1]:  # an unused slot marks the reference again
        used = np.where(support >= 0, support, selected[..., :1]).reshape(flat.shape[0], support.shape[-1])
        flat[rows, used] = True
    return flat.reshape(lead + (m,))


def _size_groups(full: NDArray[np.intp]) -> list[tuple[int, NDArray[np.intp]]]:
    """The rows of ``full`` (B, K) grouped by their receiver count n: [(n, rows)], n ascending."""
    size = (full >= 0).sum(-1)
    return [(int(n), np.flatnonzero(size == n)) for n in np.unique(size)]


def _measure_sets(cfg: ScenarioConfig, uav_pos: FloatArray, selected: NDArray[np.intp], support: NDArray[np.intp],
                  emitter: FloatArray, prior: FloatArray, draws: dict[str, FloatArray], step: NDArray[np.int64],
                  offsets: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    """:func:`_measure` of the sets with their support (B, k + E): the rows of each size n
    solved together, on the first n of their receiver draws. (fix (B, 3), covariance (B, 3, 3))."""
    if support.shape[-1] == 0:
        fix, cov, _ = _measure(cfg, uav_pos, selected, emitter, prior, draws, step, offsets)
        return fix, cov
    full = measuring_sets(selected, support)
    b = full.shape[0]
    fix, cov = np.empty((b, 3)), np.empty((b, 3, 3))
    for n, rows in _size_groups(full):
        sub = {key: np.asarray(v)[rows, :n] if key in RECEIVER_DRAWS else np.asarray(v)[rows]
               for key, v in draws.items()}
        fix[rows], cov[rows], _ = _measure(cfg, uav_pos[rows], full[rows, :n], emitter[rows], prior[rows], sub,
                                           step[rows], None if offsets is None else offsets[rows])
    return fix, cov


def scenario_set_values(cfg: ScenarioConfig, uav_pos: FloatArray, emitter: FloatArray, sets: NDArray[np.intp],
                        step: NDArray[np.int64]) -> FloatArray:
    """(B, C) the scenario's :func:`~tdoa_env.core.redundancy.set_value` (decades of m) of sets
    (B, C, n) of UAV indices of the swarms (B, M, 3) at emitters (B, 3) at ``step`` (B,): the
    value :func:`augment_sets` compares (the GDOP by :func:`scenario_gdop`, the NLOS failures
    the set survives, ``receiver_cost`` per receiver beyond ``n_select``)."""
    b, c, n = sets.shape
    sensors = uav_pos[np.arange(b)[:, None, None], sets]
    at = np.broadcast_to(emitter[:, None, :], (b, c, 3))
    st = step[:, None]
    g = scenario_gdop(cfg, sensors, at, sets, st)
    failure: FloatArray | float = 0.0
    sigma: FloatArray | float = cfg.sigma_eff
    if nlos_on(cfg):
        tolerated = tolerated_outliers(n, cfg.locator, cfg.altitude_constraint)
        failure = failure_probability(nlos_link_probability(cfg, sensors, at), tolerated)
        sig = np.hypot(sigma_toa_for(cfg, sensors, at, sets, st), sigma_pos_for(cfg, sensors, at))
        sigma = np.mean(np.asarray(sig) * np.ones((b, c, n)), -1)
    return set_value(g, failure, n - cfg.n_select, cfg.nlos_mean_bias, sigma, cfg.receiver_cost)


def augment_sets(cfg: ScenarioConfig, uav_pos: FloatArray, emitter: FloatArray, selected: NDArray[np.intp],
                 step: ArrayLike) -> tuple[NDArray[np.intp], FloatArray]:
    """The support (B, E) that each set ``selected`` (B, k) takes at emitters (B, 3) (the
    tracker's prediction), and the value of the set it makes (B,), decades of m: the set size
    chosen per step (docs/errors.md).

    Greedy, as sensor selection commonly is: the set grows by the receiver whose addition gives
    the lowest :func:`~tdoa_env.core.redundancy.set_value` (GDOP, the NLOS failures it survives,
    the receiver's price), one at a time up to ``cfg.set_size_max``, and the size of lowest value
    along that chain is kept (ties to the smaller set). The value may rise and fall again along
    the chain (with the robust locator a set of 5 survives no more outliers than one of 4, a set
    of 6 one more), so the chain is always built to the end. Each row's support is ascending,
    -1 padded; E = ``cfg.n_support`` (0: nothing to choose, an empty (B, 0) array)."""
    b, m = uav_pos.shape[:2]
    st = np.broadcast_to(np.asarray(step, dtype=np.int64), (b,))
    e_max = cfg.n_support
    members = np.asarray(selected)
    best = scenario_set_values(cfg, uav_pos, emitter, members[:, None, :], st)[:, 0]
    chain = np.full((b, e_max), -1, dtype=np.intp)
    keep = np.zeros(b, dtype=np.intp)
    rows = np.arange(b)
    for e in range(e_max):
        n = members.shape[-1]
        outside = _non_members(m, members)  # (B, M - n)
        cand = np.concatenate([np.broadcast_to(members[:, None, :], (b, m - n, n)), outside[..., None]], -1)
        values = scenario_set_values(cfg, uav_pos, emitter, cand, st)
        j = np.argmin(values, -1)
        members, chain[:, e] = cand[rows, j], outside[rows, j]
        v = values[rows, j]
        better = v < best
        best, keep = np.where(better, v, best), np.where(better, e + 1, keep)
    return _padded(chain, np.arange(e_max) < keep[:, None], m), best


def held_course_gdop(cfg: ScenarioConfig, before: SwarmState, after: SwarmState) -> FloatArray:
    """(B, M) the GDOP (m) at the true emitter of each step's measuring set (``after``'s set and
    support) had UAV i held its course: its position after a zero action from ``before`` (speed,
    heading and climb rate kept, within the limits), the set and every other UAV as they are in
    ``after``. For a UAV outside the set it is the set's own GDOP. One GDOP evaluation per
    member: the counterfactual of the difference reward (:func:`~tdoa_env.envs.rewards.rewards`
    with ``held``)."""
    held = uav_step(cfg, before.uav_pos, before.uav_speed, before.uav_heading, before.uav_climb,
                    np.zeros(before.uav_pos.shape))[0]
    b, m = after.uav_pos.shape[:2]
    own = _set_gdop(cfg, after.uav_pos, after.selected, after.support, after.emitter_pos[None], after.step)[0]
    out = np.repeat(own[:, None], m, 1)
    full = measuring_sets(after.selected, after.support)
    for n, rows in _size_groups(full):
        members = full[rows, :n]  # (R, n)
        sensors = gather_rows(after.uav_pos[rows], members)
        moved = gather_rows(held[rows], members)
        each = np.repeat(sensors[:, None], n, 1)  # (R, n, n, 3): row j has member j held
        diag = np.arange(n)
        each[:, diag, diag] = moved
        r = len(rows)
        g = scenario_gdop(cfg, each, np.broadcast_to(after.emitter_pos[rows][:, None], (r, n, 3)),
                          np.broadcast_to(members[:, None], (r, n, n)), after.step[rows][:, None])
        out[rows[:, None], members] = g
    return out


def check_bid_credit(scenario: Any) -> None:
    """``ValueError`` unless the bid credit (:func:`flipped_bid_gdop`) covers every scenario of
    ``scenario`` (a :class:`~tdoa_env.core.config.ScenarioConfig`, or a distribution's every
    drawn value, each field's alone): sets of ``n_select`` (no ``n_select_max``) from more UAVs
    than a set, so that a UAV can bid itself out and another in."""
    configs = [scenario] if isinstance(scenario, ScenarioConfig) else [scenario.base] + [
        scenario.base.replace(**{d.name: v}) for d in scenario.draws for v in d.corners()]
    for cfg in configs:
        if cfg.n_support or cfg.n_uavs <= cfg.n_select:
            raise ValueError(f"the bid credit needs sets of n_select (no n_select_max) from more UAVs than a set, "
                             f"got n_select={cfg.n_select}, n_select_max={cfg.n_select_max}, n_uavs={cfg.n_uavs}")


def flipped_bid_gdop(cfg: ScenarioConfig, after: SwarmState, scores: FloatArray) -> FloatArray:
    """(B, M) the GDOP (m) at the true emitter of the set the bids ``scores`` (B, M) would have
    chosen had UAV i's bid flipped its membership: moved below every other bid for a member of
    the set (the best bidder outside takes its place), above every other for a UAV outside it
    (it takes the place of the set's lowest bidder); the positions as in ``after``, the state
    the bids' step led to. One GDOP evaluation per UAV: the counterfactual of the bid credit
    (:func:`~tdoa_env.envs.rewards.bid_rewards`). Sets of ``n_select`` (no ``n_select_max``)
    of swarms with more UAVs than a set (``ValueError`` otherwise)."""
    check_bid_credit(cfg)
    k, m = cfg.n_select, cfg.n_uavs
    scores = np.asarray(scores, dtype=np.float64)
    if scores.shape != (after.batch_size, m):
        raise ValueError(f"scores must be (B, M) = {(after.batch_size, m)}, got {scores.shape}")
    order = bid_set(scores, k + 1)  # (B, k + 1): the set by bid, then the best bidder outside it
    b = scores.shape[0]
    flipped = np.broadcast_to(order[:, None, :k], (b, m, k)).copy()  # (B, M, k): row i is UAV i's set
    uav = np.arange(m)
    inside = order[:, None, :k] == uav[None, :, None]  # (B, M, k): where UAV i sits in the set
    member = inside.any(-1)
    flipped[inside] = np.broadcast_to(order[:, None, k:], (b, m, k))[inside]  # a member: the next bidder in
    out_rows = ~member
    flipped[..., k - 1][out_rows] = np.broadcast_to(uav, (b, m))[out_rows]  # outside: it displaces the lowest
    flipped = np.sort(flipped, axis=-1)  # the env's set order (selection "scores")
    sensors = after.uav_pos[np.arange(b)[:, None, None], flipped]  # (B, M, k, 3)
    return scenario_gdop(cfg, sensors, np.broadcast_to(after.emitter_pos[:, None], (b, m, 3)), flipped,
                         np.broadcast_to(after.step[:, None], (b, m)))


def bid_support(scores: FloatArray, k: int, e_max: int) -> NDArray[np.intp]:
    """(..., E) the support that bids (..., M) choose (``selection="scores"``, the envs'
    ``"action"``, with ``n_select_max``): after the k highest (:func:`bid_set`), the next ones
    that bid above 0, at most ``e_max``; ascending, -1 padded."""
    order = bid_set(scores, k + e_max)[..., k:]
    bids = np.take_along_axis(np.asarray(scores), order, -1)
    return _padded(order, bids > 0, np.shape(scores)[-1])


def pool_size(cfg: ScenarioConfig) -> int:
    """P, the sets a full ranking keeps for ``selection="screened"``: min(screen_pool, C(M, k))."""
    return min(cfg.screen_pool, math.comb(cfg.n_uavs, cfg.n_select))


def _rank(cfg: ScenarioConfig, uav_pos: FloatArray, predicted: FloatArray, top: int,
          table: SubsetTable | NDArray[np.intp], step: NDArray[np.int64]) -> NDArray[np.intp]:
    """The ``top`` best sets (B, top, k) at the predicted emitter at ``step`` (B,), from
    ``table`` (all sets) or per-swarm lists (B, C, k)."""
    return scenario_best_subsets(cfg, uav_pos, predicted, top, table, step)[0]


def _non_members(m: int, members: NDArray[np.intp]) -> NDArray[np.intp]:
    """(B, M - k) the UAVs outside each set ``members`` (B, k) of distinct indices, ascending."""
    b, k = members.shape
    inside = np.zeros((b, m), dtype=bool)
    inside[np.arange(b)[:, None], members] = True
    return np.argsort(inside, axis=1, kind="stable")[:, : m - k]


def _padded(indices: NDArray[np.intp], used: NDArray[np.bool_], m: int) -> NDArray[np.intp]:
    """(..., E) the ``used`` entries of ``indices`` (..., E) (UAV indices below ``m``) ascending,
    then -1 for the rest: a support row."""
    ordered = np.sort(np.where(used, indices, m), -1)
    return np.where(ordered < m, ordered, -1)


def _swaps(m: int, current: NDArray[np.intp]) -> NDArray[np.intp]:
    """(B, k (M - k), k) the sets that replace one member of each current set (B, k) by a
    non-member (members then sorted ascending)."""
    b, k = current.shape
    outside = _non_members(m, current)  # (B, M - k) non-members, ascending
    sets = np.broadcast_to(current[:, None, None, :], (b, k, m - k, k)).copy()  # (B, k, M - k, k)
    for i in range(k):
        sets[:, i, :, i] = outside
    return np.sort(sets.reshape(b, k * (m - k), k), axis=-1)


def bid_set(scores: FloatArray, k: int) -> NDArray[np.intp]:
    """(..., k) the set that scores (..., M) choose (``selection="scores"``, the envs' ``"action"``):
    the k highest, ties to the lower index (a stable sort of -score)."""
    return np.argsort(-np.asarray(scores), axis=-1, kind="stable")[..., :k]


def _select(
    cfg: ScenarioConfig,
    selection: str,
    state: SwarmState,
    uav_pos: FloatArray,
    predicted: FloatArray,
    step: NDArray[np.int64],
    scores: FloatArray | None,
    table: SubsetTable,
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The set measuring at ``step`` (B, k) and the screened selection's pool (B, P, k)."""
    if selection == "best":
        return _rank(cfg, uav_pos, predicted, 1, table, step)[:, 0, :], state.pool
    if selection == "screened":
        # Every screen_period steps a full ranking refills the pool; between, the pool, the
        # current set and its single-member swaps are ranked at the new prediction.
        full = step % cfg.screen_period == 0
        selected = np.empty_like(state.selected)
        pool = state.pool.copy()
        if full.any():
            pool[full] = _rank(cfg, uav_pos[full], predicted[full], pool.shape[1], table, step[full])
            selected[full] = pool[full, 0]
        part = ~full
        if part.any():
            current = state.selected[part]
            rows = np.concatenate([state.pool[part], current[:, None, :], _swaps(cfg.n_uavs, current)], axis=1)
            selected[part] = _rank(cfg, uav_pos[part], predicted[part], 1, rows, step[part])[:, 0, :]
        return selected, pool
    if selection == "fixed":
        return state.fixed_set, state.pool
    if selection == "scores":
        if scores is None:
            raise ValueError("selection 'scores' needs scores of shape (B, M)")
        order = bid_set(scores, cfg.n_select)
        return np.sort(order, axis=-1), state.pool
    raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")


def _support(cfg: ScenarioConfig, selection: str, uav_pos: FloatArray, predicted: FloatArray,
             step: NDArray[np.int64], scores: FloatArray | None, selected: NDArray[np.intp]) -> NDArray[np.intp]:
    """The support (B, E) that the set ``selected`` (B, k) takes at ``step``: chosen by
    :func:`augment_sets` for "best" and "screened", by the bids for "scores"
    (:func:`bid_support`), none for "fixed" (nor when E = ``cfg.n_support`` is 0)."""
    e_max = cfg.n_support
    if e_max == 0 or selection == "fixed":
        return np.full((selected.shape[0], e_max), -1, dtype=np.intp)
    if selection == "scores":
        assert scores is not None  # _select has refused "scores" without them
        return bid_support(scores, cfg.n_select, e_max)
    return augment_sets(cfg, uav_pos, predicted, selected, step)[0]


def _set_gdop(cfg: ScenarioConfig, uav_pos: FloatArray, selected: NDArray[np.intp], support: NDArray[np.intp],
              points: FloatArray, step: NDArray[np.int64]) -> FloatArray:
    """(L, B) the GDOP (m) of each measuring set (its ``selected`` and ``support``) at emitters
    ``points`` (L, B, 3): the rows of each set size together."""
    if support.shape[-1] == 0:
        return scenario_gdop(cfg, gather_rows(uav_pos, selected), points, selected, step)
    full = measuring_sets(selected, support)
    out = np.empty(points.shape[:-1])
    for n, rows in _size_groups(full):
        members = full[rows, :n]
        out[:, rows] = scenario_gdop(cfg, gather_rows(uav_pos[rows], members), points[:, rows], members, step[rows])
    return out


def _outputs(cfg: ScenarioConfig, state: SwarmState, predicted: FloatArray, accepted: NDArray[np.bool_]) -> StepOutput:
    truth = state.emitter_pos
    # GDOP at the truth and at the prediction in one batched call: (2, B).
    both = np.stack([truth, predicted])
    g_true, g_est = _set_gdop(cfg, state.uav_pos, state.selected, state.support, both, state.step)
    with np.errstate(invalid="ignore"):
        fix_err = norm(state.fix - truth)
    fix_err = np.where(np.isfinite(fix_err), fix_err, np.inf)
    track_err = norm(state.track_mean[:, :3] - truth)
    return StepOutput(
        gdop=g_true,
        gdop_estimate=g_est,
        fix_error=fix_err,
        track_error=track_err,
        fix_accepted=accepted,
        selected=state.selected,
        violations=constraint_violations(cfg, state.uav_pos),
        support=state.support,
    )


def reset_state(
    cfg: ScenarioConfig, draws: dict[str, FloatArray], table: SubsetTable | None = None
) -> tuple[SwarmState, StepOutput]:
    """Start B episodes from stacked :func:`draw_reset` draws.

    UAVs start at rest (speed 0, climb 0) with the drawn headings; the emitter at its first
    waypoint. The acquisition fix of all M receivers starts the track, and the first set is the
    best one at the track position (it becomes ``fixed_set``).
    """
    table = subset_table(cfg) if table is None else table
    uav_pos = np.asarray(draws["uav_pos"], dtype=np.float64)
    b, m = uav_pos.shape[:2]
    emitter, e_heading = emitter_start(cfg, np.asarray(draws["emitter_heading"], dtype=np.float64).reshape(b))
    everyone = np.broadcast_to(np.arange(m), (b, m))
    start = np.zeros(b, dtype=np.int64)
    clock_state = np.zeros((b, m, 2))
    offsets = None
    if "clock" in draws:  # the clocks are synchronised at reset (a disciplined one is already off)
        offsets, clock_state = advance_clocks(cfg, clock_state, start, np.asarray(draws["clock"]))
    fix, cov, _ = _measure(cfg, uav_pos, everyone, emitter, None, draws, start, offsets)
    # A failed acquisition (no fix, or a fix whose CRLB is infinite: a degenerate swarm, such as
    # receivers in one plane with the emitter) starts the track at the start-box centre, uncertain.
    ok = np.isfinite(fix).all(-1) & np.isfinite(cov).all((-1, -2))
    cx, cy = cfg.start_centre
    fallback = np.array([cx, cy, 0.0])
    big = (cfg.length_scale**2) * np.eye(3)
    mean, pcov = kf_init(np.where(ok[:, None], fix, fallback), np.where(ok[:, None, None], cov, big),
                         cfg.tracker.init_speed_std)
    # One full ranking at the track: its best set is the first (and the fixed) set, its top P the pool.
    heading = np.asarray(draws["uav_heading"], dtype=np.float64).copy()
    state = plan_state(cfg, uav_pos, mean, pcov, uav_heading=heading, table=table).replace(
        emitter_pos=emitter, emitter_heading=e_heading, fix=np.where(ok[:, None], fix, np.inf),
        clock_state=clock_state)
    out = _outputs(cfg, state, mean[:, :3], ok)
    return state.replace(gdop_estimate=out.gdop_estimate), out


@dataclass(frozen=True)
class Preview:
    """What the swarm decides in a step before it measures (:func:`preview_step`), batched over B.

    Attributes:
        step: (B,) the step's index. uav_pos: (B, M, 3) m, uav_speed, uav_heading, uav_climb
        (B, M) m/s, rad, m/s: the UAVs after the action. track_mean (B, 6), track_cov (B, 6, 6):
        the tracker predicted to the step's time (m, m/s). selected: (B, k) the set that
        measures, ascending receiver indices. pool: (B, P, k) the screened selection's pool.
        support: (B, E) the support receivers that measure beside ``selected`` (-1 pads).
    """

    step: NDArray[np.int64]
    uav_pos: FloatArray
    uav_speed: FloatArray
    uav_heading: FloatArray
    uav_climb: FloatArray
    track_mean: FloatArray
    track_cov: FloatArray
    selected: NDArray[np.intp]
    pool: NDArray[np.intp]
    support: NDArray[np.intp]


def preview_step(
    cfg: ScenarioConfig,
    state: SwarmState,
    action: FloatArray,
    selection: str = "best",
    scores: FloatArray | None = None,
    table: SubsetTable | None = None,
) -> Preview:
    """Steps 1, 3 and 4 of :func:`step_state` (the UAVs move, the tracker predicts, the set is
    chosen), which need nothing of the true emitter: what a step will do, before it measures.
    :func:`step_state` runs this and then moves the emitter and measures. Arguments as there."""
    table = subset_table(cfg) if table is None else table
    pos, speed, heading, climb = uav_step(cfg, state.uav_pos, state.uav_speed, state.uav_heading,
                                          state.uav_climb, action)
    step = state.step + 1
    mean, cov = kf_predict(state.track_mean, state.track_cov, cfg.dt, cfg.tracker.accel_std)
    selected, pool = _select(cfg, selection, state, pos, mean[:, :3], step, scores, table)
    support = _support(cfg, selection, pos, mean[:, :3], step, scores, selected)
    return Preview(step=step, uav_pos=pos, uav_speed=speed, uav_heading=heading, uav_climb=climb,
                   track_mean=mean, track_cov=cov, selected=selected, pool=pool, support=support)


def plan_state(
    cfg: ScenarioConfig,
    uav_pos: FloatArray,
    track_mean: FloatArray,
    track_cov: FloatArray,
    uav_speed: FloatArray | None = None,
    uav_heading: FloatArray | None = None,
    uav_climb: FloatArray | None = None,
    table: SubsetTable | None = None,
) -> SwarmState:
    """A state for a swarm you describe (validated arrays): B swarms of M UAVs at ``uav_pos``
    (B, M, 3) m, flying at ``uav_speed``, ``uav_heading``, ``uav_climb`` (B, M) m/s, rad, m/s
    (default: at rest, heading 0), with the tracker's estimate ``track_mean`` (B, 6) (m, m/s)
    and its covariance ``track_cov`` (B, 6, 6). As :func:`reset_state` leaves it, less the
    acquisition fix: the first set (and the fixed set) is the best one at the estimate, the pool
    the full ranking's top P. The true emitter is unknown (NaN): a planner's input
    (:func:`view_of`) and :func:`preview_step`'s, not :func:`step_state`'s."""
    table = subset_table(cfg) if table is None else table
    b, m = uav_pos.shape[:2]
    zeros = np.zeros((b, m))
    start = np.zeros(b, dtype=np.int64)
    pool = _rank(cfg, uav_pos, track_mean[:, :3], pool_size(cfg), table, start)
    first = pool[:, 0].copy()
    g_est = scenario_gdop(cfg, gather_rows(uav_pos, first), track_mean[:, :3], first, start)
    return SwarmState(
        step=start, uav_pos=uav_pos,
        uav_speed=zeros.copy() if uav_speed is None else uav_speed,
        uav_heading=zeros.copy() if uav_heading is None else uav_heading,
        uav_climb=zeros.copy() if uav_climb is None else uav_climb,
        emitter_pos=np.full((b, 3), np.nan), emitter_heading=np.full(b, np.nan),
        track_mean=track_mean, track_cov=track_cov, track_misses=np.zeros(b, dtype=np.int64),
        selected=first, fixed_set=first.copy(), fix=np.full((b, 3), np.inf), gdop_estimate=g_est, pool=pool,
        clock_state=np.zeros((b, m, 2)), support=np.full((b, cfg.n_support), -1, dtype=np.intp))


def compiled_covers(cfg: ScenarioConfig, selection: str = "best", table: SubsetTable | None = None) -> bool:
    """Whether :func:`step_state` has a compiled step for ``cfg`` and ``selection``: sets of four
    (no ``n_select_max``), synchronised clocks without NLOS or beacon, the ordinary locator, no
    altitude constraint, selection "best" (on the complete table), "fixed" or "scores"
    (docs/performance.md, "The compiled step")."""
    return (cfg.n_select == 4 and cfg.n_support == 0 and not clocks_on(cfg) and not nlos_on(cfg)
            and not beacon_on(cfg) and cfg.locator == "ordinary" and not cfg.altitude_constraint
            and cfg.sigma_altitude is None and selection in ("best", "fixed", "scores")
            and (selection != "best" or table is None or table.complete))


def _compiled_step(cfg: ScenarioConfig, state: SwarmState, action: FloatArray, draws: dict[str, FloatArray],
                   selection: str, scores: FloatArray | None, executor: ThreadPoolExecutor | None = None
                   ) -> tuple[SwarmState, StepOutput]:
    """:func:`step_state` by the kernels of :mod:`._step` (for what :func:`compiled_covers`);
    ``advance`` on parts of the batch in ``executor``'s threads where one is given."""
    from . import _step  # the compiled kernels (numba), loaded on first use

    b = state.batch_size
    if selection == "scores":
        if scores is None:
            raise ValueError("selection 'scores' needs scores of shape (B, M)")
        given, use_given = np.sort(bid_set(scores, cfg.n_select), axis=-1), True
    elif selection == "fixed":
        given, use_given = state.fixed_set, True
        if given.size and (given.min() < 0 or given.max() >= cfg.n_uavs):  # the kernel reads them unchecked
            raise ValueError(f"state.fixed_set must hold UAV indices in [0, {cfg.n_uavs}), got {given.tolist()}")
    else:
        given, use_given = state.selected, False
    if action.shape != (b, cfg.n_uavs, 3):  # as numpy broadcasts an (M, 3) action of one episode
        action = np.broadcast_to(action, (b, cfg.n_uavs, 3))
    base, wps, seg, cum, par, fin, zones, tpar = cfg.derived("compiled_step", _kernel_constants)
    f64 = np.ascontiguousarray
    rows = (f64(state.uav_pos, dtype=np.float64), f64(state.uav_speed, dtype=np.float64),
            f64(state.uav_heading, dtype=np.float64), f64(state.uav_climb, dtype=np.float64),
            state.step.astype(np.int64), f64(state.emitter_pos, dtype=np.float64),
            f64(state.emitter_heading, dtype=np.float64), f64(state.track_mean, dtype=np.float64),
            f64(state.track_cov, dtype=np.float64), f64(given, dtype=np.int64))
    per_row = (f64(action, dtype=np.float64), f64(np.reshape(draws["toa"], (b, -1)), dtype=np.float64),
               f64(np.reshape(draws["pos_noise"], (b, -1, 3)), dtype=np.float64),
               f64(np.reshape(draws["turn"], (b,)), dtype=np.float64))
    shared = (base, cfg.n_select, EMITTER_CODES[cfg.emitter_motion], wps, cum, seg, par)

    def part(lo: int, hi: int) -> tuple[Any, ...]:
        return _step.advance(*(a[lo:hi] for a in rows), use_given, *(a[lo:hi] for a in per_row), *shared)

    parts = 1 if executor is None else min(_usable_cpus(), b // _MIN_THREAD_ROWS)
    if parts > 1 and executor is not None:  # each row is computed alone (a mixed batch gives each row its own)
        cuts = [b * i // parts for i in range(parts + 1)]
        done = list(executor.map(part, cuts[:-1], cuts[1:]))
        results = tuple(np.concatenate(pieces) for pieces in zip(*done, strict=True))
    else:
        results = _step.advance(*rows, use_given, *per_row, *shared)
    pos, speed, heading, climb, step, mean, cov, selected, e_pos, e_heading, believed, dr, fix, near = results
    if near.any():  # nearly coplanar sets: the numpy locator's refinement
        fix[near] = unchecked_locate(believed[near], dr[near], mean[near, :3], np.ones(believed[near].shape[:-1]))
    (fix_cov, new_mean, new_cov, accepted, misses, singular, g_true, g_est, fix_err, track_err, sep, comm,
     nofly) = _step.finish(pos, selected, believed, fix, e_pos, mean, cov, state.track_misses.astype(np.int64),
                           base, zones, fin, tpar)
    if singular.any():  # an innovation covariance without an inverse: the numpy update's answer (it raises)
        new_mean, new_cov, accepted, misses = _track_update(cfg, mean, cov, fix, fix_cov, state.track_misses)
        track_err = norm(new_mean[:, :3] - e_pos)  # of the state returned
    misses = misses.astype(state.track_misses.dtype, copy=False)
    selected = selected.astype(np.intp, copy=False)
    new_state = SwarmState(
        step=step, uav_pos=pos, uav_speed=speed, uav_heading=heading, uav_climb=climb, emitter_pos=e_pos,
        emitter_heading=e_heading, track_mean=new_mean, track_cov=new_cov, track_misses=misses, selected=selected,
        fixed_set=state.fixed_set, fix=fix, gdop_estimate=g_est, pool=state.pool, clock_state=state.clock_state,
        support=state.support)
    out = StepOutput(gdop=g_true, gdop_estimate=g_est, fix_error=fix_err, track_error=track_err,
                     fix_accepted=accepted, selected=selected,
                     violations={"separation": sep, "comm": comm, "no_fly": nofly}, support=state.support)
    return new_state, out


def rollout_gdop(cfg: ScenarioConfig, pos: FloatArray, speed: FloatArray, heading: FloatArray, climb: FloatArray,
                 actions: FloatArray, path: FloatArray, members: NDArray[np.intp] | None = None, step: int = 0,
                 compiled: bool = True) -> tuple[FloatArray, FloatArray]:
    """The planners' rollout: N candidate sets of k UAVs (``pos`` (N, k, 3) m, ``speed``,
    ``heading``, ``climb`` (N, k) m/s, rad, m/s) hold their commands ``actions`` (N, k, 3) for H
    steps while the emitter follows ``path`` (H, 3) m. Returns the positions after each step
    (H, N, k, 3) m and each set's :func:`scenario_gdop` there (H, N) m. ``members`` (N, k) the
    sets' UAV indices (needed where the scenario's receivers differ), ``step`` the decision's step
    (the path's steps are ``step + 1 ..``). ``compiled``: the compiled kernel (the same bits,
    tested) where :func:`compiled_covers` covers the scenario, the numpy loop elsewhere."""
    if compiled and compiled_covers(cfg, "fixed") and pos.shape[1] == cfg.n_select and len(pos):
        from . import _step

        n, k = pos.shape[:2]
        timing, _, _, _, par, _, _, _ = cfg.derived("compiled_step", _kernel_constants)
        base = timing[np.broadcast_to(np.arange(k) if members is None else members, (n, k))]
        f64 = np.ascontiguousarray
        return _step.rollout(f64(np.broadcast_to(pos, (n, k, 3)), dtype=np.float64),
                             f64(np.broadcast_to(speed, (n, k)), dtype=np.float64),
                             f64(np.broadcast_to(heading, (n, k)), dtype=np.float64),
                             f64(np.broadcast_to(climb, (n, k)), dtype=np.float64),
                             f64(np.broadcast_to(actions, (n, k, 3)), dtype=np.float64),
                             f64(path, dtype=np.float64).reshape(-1, 3), f64(base, dtype=np.float64), par)
    p, s, h, c = pos, speed, heading, climb
    out_p, out_g = [], []
    for ahead, e in enumerate(np.asarray(path, dtype=np.float64).reshape(-1, 3)):
        p, s, h, c = uav_step(cfg, p, s, h, c, actions)
        out_p.append(p)
        out_g.append(scenario_gdop(cfg, p, e, members, step + ahead + 1))
    n, k = np.shape(pos)[:2]
    return (np.array(out_p).reshape(-1, n, k, 3), np.array(out_g).reshape(-1, n))


def _kernel_constants(cfg: ScenarioConfig) -> tuple[FloatArray, ...]:
    """What the compiled step reads of ``cfg`` at every step, built once per config
    (:meth:`~tdoa_env.core.config.ScenarioConfig.derived`), never written: each UAV's timing std (M,),
    the emitter's waypoints (W, 3) with their legs and cumulative lengths, the kernels' scalars
    (:func:`_kernel_params`), the noise scalars followed by the separation and comm limits, the
    no-fly zones (Z, 3) and the tracker's scalars (``_step.TRACK_PARAMS``)."""
    wps = np.asarray(cfg.emitter_waypoints, dtype=np.float64).reshape(-1, 3)
    seg, cum = waypoint_legs(wps)
    par = _kernel_params(cfg)
    fin = np.append(par[:4], [cfg.min_separation, cfg.comm_range])
    zones = np.asarray(cfg.no_fly_zones, dtype=np.float64).reshape(-1, 3)
    # writable, as numba's signatures for these arguments expect (a read-only array is another
    # type, compiled again): the kernels and the callers only read them
    t = cfg.tracker
    parts = (uav_timing_std(cfg), wps, seg, cum, par, fin, zones, [t.gate, t.max_misses, t.init_speed_std])
    return tuple(np.ascontiguousarray(a, dtype=np.float64) for a in parts)


def _kernel_params(cfg: ScenarioConfig) -> FloatArray:
    """The scalars of the compiled kernels, in the order of ``_step.ADVANCE_PARAMS``: the noise
    model, the motion limits, the emitter's motion and the process noise's blocks as
    :func:`~tdoa_env.core.tracker.cv_process_noise` computes them."""
    dt, acc2 = float(cfg.dt), float(cfg.tracker.accel_std) ** 2
    return np.array([cfg.sigma_pos, float(cfg.noise_model == "range"), cfg.noise_reference_range,
                     cfg.noise_range_exponent, dt, cfg.dv_max, cfg.v_min, cfg.v_max, cfg.dtheta_max, cfg.dvz_max,
                     cfg.vz_max, cfg.z_min, cfg.z_max, cfg.emitter_speed, cfg.emitter_turn_std,
                     0.25 * dt**4 * acc2, 0.5 * dt**3 * acc2, dt**2 * acc2], dtype=np.float64)


def _track_update(cfg: ScenarioConfig, mean: FloatArray, cov: FloatArray, fix: FloatArray, fix_cov: FloatArray,
                  misses: NDArray[np.int64]) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.int64]]:
    """The tracker takes the step's fixes (B, 3) with their covariances (B, 3, 3): the gated
    Kalman update of the predicted track ``mean`` (B, 6), ``cov`` (B, 6, 6), and a restart from
    the fix of a track that rejected ``max_misses`` fixes in a row. Returns the new mean, cov,
    accepted (B,) and consecutive misses (B,)."""
    t = cfg.tracker
    new_mean, new_cov, accepted, _ = kf_update(mean, cov, fix, fix_cov, gate=t.gate)
    misses = np.where(accepted, 0, misses + 1)
    # A track that rejected max_misses fixes in a row restarts from the current (finite) fix.
    restart = misses >= t.max_misses
    if restart.any():
        restart &= np.isfinite(fix).all(-1) & np.isfinite(fix_cov).all((-1, -2))
    if restart.any():
        rm, rc = kf_init(np.where(restart[:, None], fix, 0.0),
                         np.where(restart[:, None, None], fix_cov, np.eye(3)), t.init_speed_std)
        new_mean = np.where(restart[:, None], rm, new_mean)
        new_cov = np.where(restart[:, None, None], rc, new_cov)
        misses = np.where(restart, 0, misses)
        accepted = accepted | restart
    return new_mean, new_cov, accepted, misses


def _float64_state(state: SwarmState) -> bool:
    """Every float field float64 (the simulation's own states): the compiled step computes in
    float64 and would not return another dtype as the numpy step does."""
    for name in _STATE_FIELDS:
        dtype = getattr(state, name).dtype
        if dtype.kind == "f" and dtype != np.float64:
            return False
    return True


_STATE_FIELDS = tuple(f.name for f in dataclasses.fields(SwarmState))


def _usable_cpus() -> int:
    """The CPUs this process may run on (its affinity where the OS says; else all)."""
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity is not None else (os.cpu_count() or 1)


_MIN_THREAD_ROWS = 8
"""The fewest rows a thread of :func:`step_state`'s ``executor`` takes (a smaller part costs more
to hand over than it saves)."""

EMITTER_CODES = {"waypoints": 0, "static": 1, "random": 2}
"""The compiled step's code of each emitter motion model (:data:`~tdoa_env.core.emitter.EMITTER_MODELS`)."""


def step_state(
    cfg: ScenarioConfig,
    state: SwarmState,
    action: FloatArray,
    draws: dict[str, FloatArray],
    selection: str = "best",
    scores: FloatArray | None = None,
    table: SubsetTable | None = None,
    compiled: bool = False,
    executor: ThreadPoolExecutor | None = None,
) -> tuple[SwarmState, StepOutput]:
    """Advance B episodes one step.

    Args:
        cfg: the scenario. state: B episodes.
        action: (B, M, 3) validated actions in [-1, 1].
        draws: stacked :func:`draw_step` draws (B, ...).
        selection: "best", "screened", "scores" or "fixed" (see module doc). scores: (B, M) for
            "scores".
        table: ``subset_table(cfg)``, precomputed (built on the fly when omitted).
        compiled: True: the compiled step (:mod:`._step`) where it covers the scenario and
            selection (:func:`compiled_covers`), this numpy step elsewhere (and for an empty
            batch or a state of other than float64 fields); False (default): this numpy step,
            the reference. The compiled step does the same operations in the same order (its
            sums in numpy's einsum order), so here it gives the same bits but the tracker's:
            the Kalman update's LAPACK inverse and BLAS products are loops in the kernel, and
            the track agrees within eps times its innovation covariance's condition number.
            ``tests/test_compiled_step.py`` checks 10^4 random steps and the recorded episodes
            (docs/performance.md).
        executor: with ``compiled``, a ``concurrent.futures.ThreadPoolExecutor`` whose threads
            run the compiled step's first kernel (the motion, the ranking, the measurement and
            the fix; it releases the GIL) on contiguous parts of the batch, one per CPU this
            process may use and at least ``_MIN_THREAD_ROWS`` rows each (the executor's own size
            sets how many run at once): the same bits as one call (every row is computed alone).
            None (default): one call.

    Returns:
        the new state and its :class:`StepOutput`.
    """
    if compiled and state.batch_size and compiled_covers(cfg, selection, table) and _float64_state(state):
        return _compiled_step(cfg, state, action, draws, selection, scores, executor)
    table = subset_table(cfg) if table is None else table
    ahead = preview_step(cfg, state, action, selection, scores, table)
    pos, speed, heading, climb = ahead.uav_pos, ahead.uav_speed, ahead.uav_heading, ahead.uav_climb
    step, mean, cov, selected, pool = ahead.step, ahead.track_mean, ahead.track_cov, ahead.selected, ahead.pool
    predicted = mean[:, :3]
    e_pos, e_heading = emitter_step(cfg, step, state.emitter_pos, state.emitter_heading, draws["turn"])
    clock_state, offsets = state.clock_state, None
    if "clock" in draws:
        offsets, clock_state = advance_clocks(cfg, state.clock_state, step, np.asarray(draws["clock"]))
    fix, fix_cov = _measure_sets(cfg, pos, selected, ahead.support, e_pos, predicted, draws, step, offsets)
    new_mean, new_cov, accepted, misses = _track_update(cfg, mean, cov, fix, fix_cov, state.track_misses)
    new_state = SwarmState(
        step=step,
        uav_pos=pos,
        uav_speed=speed,
        uav_heading=heading,
        uav_climb=climb,
        emitter_pos=e_pos,
        emitter_heading=e_heading,
        track_mean=new_mean,
        track_cov=new_cov,
        track_misses=misses,
        selected=selected,
        fixed_set=state.fixed_set,
        fix=fix,
        gdop_estimate=state.gdop_estimate,
        pool=pool,
        clock_state=clock_state,
        support=ahead.support,
    )
    out = _outputs(cfg, new_state, predicted, accepted)
    return new_state.replace(gdop_estimate=out.gdop_estimate), out

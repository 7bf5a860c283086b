"""Several emitters over one swarm: K one-emitter simulations that share the UAVs.

A scenario with K = ``cfg.n_emitters`` > 1 emitters (``extra_emitters``, docs/emitters.md) is
simulated as K batches of :mod:`~tdoa_env.core.sim` states, one per emitter, each stepped with
its emitter's one-emitter scenario (``cfg.emitter_configs[e]``: the same swarm, its own motion
model). The emissions are told apart (by frequency or code: association is known), so each
emitter has its own set, TDOA measurements, fix, track and CRLB. The UAVs are one swarm: every
emitter's state holds the same UAV fields, moved by the same action (the UAV motion draws
nothing, so the K copies stay equal bit for bit; a test checks it).

The sets, every step, at the tracks' predictions after the UAVs' move:

- ``channel = "multi"``: every emitter's own best set (selection ``"best"`` of each emitter's
  state: exact, and the sets may share UAVs);
- ``channel = "single"``: the disjoint sets of :func:`~tdoa_env.core.allocation.allocate_sets`
  for the scenario's ``team_objective`` (its exact branch and bound, at most
  ``DEFAULT_MAX_NODES`` visited sets), flown as each emitter's ``"fixed"`` set for the step.

At reset each emitter's track is started by an acquisition fix of the whole swarm (the
receivers scan the emitters' channels in turn before the mission), then the sets are chosen as
at every step. Draws, per episode, in a fixed order: the swarm's start, then each emitter's
acquisition draws (:func:`~tdoa_env.core.sim.draw_acquisition`), emitter by emitter; each step,
every emitter's :func:`~tdoa_env.core.sim.draw_step`, emitter by emitter. With K = 1 every
function here is the one-emitter simulation's, draw for draw and bit for bit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._util import gather_rows
from .allocation import allocate_sets
from .config import ScenarioConfig
from .geometry import SubsetTable
from .motion import uav_step
from .sim import (
    StepOutput,
    SwarmState,
    SwarmView,
    draw_acquisition,
    draw_reset,
    draw_step,
    reset_state,
    scenario_gdop,
    stack_draws,
    step_state,
    subset_table,
    view_of,
)
from .tracker import kf_predict

__all__ = ["MultiState", "MultiOutput", "draw_multi_reset", "draw_multi_step", "stack_multi_draws", "multi_reset",
           "multi_step", "multi_views", "MULTI_SELECTION"]

FloatArray = NDArray[np.float64]
Draws = list[dict[str, FloatArray]]
MULTI_SELECTION = "best"
"""The one set choice with K > 1 emitters: each step's best sets for the channel mode (the
joint allocation of the module doc). With K = 1 every selection of the one-emitter step runs."""


@dataclass(frozen=True)
class MultiState:
    """B episodes of K emitters: ``emitters[e]`` is emitter e's :class:`~tdoa_env.core.sim.SwarmState`
    (B rows; its UAV fields are the swarm's, the same in every emitter's)."""

    emitters: tuple[SwarmState, ...]

    @property
    def batch_size(self) -> int:
        return self.emitters[0].batch_size

    @property
    def n_emitters(self) -> int:
        return len(self.emitters)

    @property
    def swarm(self) -> SwarmState:
        """The state of emitter 0, whose UAV fields (``step``, ``uav_*``) are every emitter's."""
        return self.emitters[0]

    def take(self, index: NDArray[np.intp] | slice) -> MultiState:
        """The episodes at ``index`` (keeps the batch axis)."""
        return MultiState(tuple(s.take(index) for s in self.emitters))


@dataclass(frozen=True)
class MultiOutput:
    """One step's outputs of B episodes: ``emitters[e]`` emitter e's :class:`~tdoa_env.core.sim.StepOutput`
    (its set, GDOP, errors); the violations are the swarm's, the same in every one."""

    emitters: tuple[StepOutput, ...]

    @property
    def violations(self) -> dict[str, NDArray[np.bool_]]:
        """Per constraint, (B, M) the UAVs violating it after the step."""
        return self.emitters[0].violations

    @property
    def gdop(self) -> FloatArray:
        """(B, K) each emitter's set's GDOP at its true position, m (inf: degenerate)."""
        return np.stack([o.gdop for o in self.emitters], axis=-1)


def draw_multi_reset(cfg: ScenarioConfig, rng: np.random.Generator) -> Draws:
    """One episode's reset draws, per emitter (K dicts; their ``uav_pos`` and ``uav_heading``
    are the swarm's, drawn once): ``[draw_reset(cfg, rng)]`` with K = 1."""
    cfgs = cfg.emitter_configs
    first = draw_reset(cfgs[0], rng)
    start = {"uav_pos": first["uav_pos"], "uav_heading": first["uav_heading"]}
    return [first] + [start | draw_acquisition(c, rng) for c in cfgs[1:]]


def draw_multi_step(cfg: ScenarioConfig, rng: np.random.Generator) -> Draws:
    """One episode's step draws, per emitter (K dicts, emitter by emitter)."""
    return [draw_step(c, rng) for c in cfg.emitter_configs]


def stack_multi_draws(draws: list[Draws]) -> Draws:
    """Per emitter, the B episodes' draws stacked (leading axis B): ``draws[b][e]`` -> ``out[e]``."""
    return [stack_draws([d[e] for d in draws]) for e in range(len(draws[0]))]


def _check_k(cfg: ScenarioConfig, draws: Draws) -> None:
    if len(draws) != cfg.n_emitters:
        raise ValueError(f"draws must hold one dict per emitter ({cfg.n_emitters}), got {len(draws)}")


def _allocated(cfg: ScenarioConfig, uav_pos: FloatArray, predicted: FloatArray) -> NDArray[np.intp]:
    """(B, K, k) the single-channel sets at the predictions ``predicted`` (B, K, 3)."""
    return allocate_sets(cfg, uav_pos, predicted, "single", cfg.team_objective).sets


def multi_reset(cfg: ScenarioConfig, draws: Draws, table: SubsetTable | None = None
                ) -> tuple[MultiState, MultiOutput]:
    """Start B episodes from per-emitter stacked draws (:func:`stack_multi_draws` of
    :func:`draw_multi_reset`): each emitter's :func:`~tdoa_env.core.sim.reset_state`; with
    ``channel = "single"`` the first sets (and the fixed sets) are then the allocation at the
    tracks."""
    _check_k(cfg, draws)
    table = subset_table(cfg) if table is None else table
    pairs = [reset_state(c, d, table) for c, d in zip(cfg.emitter_configs, draws, strict=True)]
    states, outs = [p[0] for p in pairs], [p[1] for p in pairs]
    if cfg.n_emitters > 1 and cfg.channel == "single":
        swarm = states[0]
        sets = _allocated(cfg, swarm.uav_pos, np.stack([s.track_mean[:, :3] for s in states], axis=1))
        for e, c in enumerate(cfg.emitter_configs):
            chosen = sets[:, e]
            sensors = gather_rows(swarm.uav_pos, chosen)
            both = scenario_gdop(c, sensors, np.stack([states[e].emitter_pos, states[e].track_mean[:, :3]]), chosen,
                                 swarm.step)
            states[e] = states[e].replace(selected=chosen, fixed_set=chosen.copy(), gdop_estimate=both[1])
            outs[e] = dataclasses.replace(outs[e], gdop=both[0], gdop_estimate=both[1], selected=chosen)
    return MultiState(tuple(states)), MultiOutput(tuple(outs))


def multi_step(cfg: ScenarioConfig, state: MultiState, action: FloatArray, draws: Draws,
               selection: str = MULTI_SELECTION, table: SubsetTable | None = None, compiled: bool = False,
               scores: FloatArray | None = None) -> tuple[MultiState, MultiOutput]:
    """Advance B episodes of K emitters one step: ``action`` (B, M, 3) for the swarm, ``draws``
    per emitter (stacked :func:`draw_multi_step`). With K = 1 this is
    :func:`~tdoa_env.core.sim.step_state` with ``selection`` (and ``scores``); with K > 1 the
    selection must be :data:`MULTI_SELECTION` (the sets of the module doc). ``compiled`` as
    :func:`~tdoa_env.core.sim.step_state`'s, per emitter."""
    _check_k(cfg, draws)
    table = subset_table(cfg) if table is None else table
    if cfg.n_emitters == 1:
        new, out = step_state(cfg, state.emitters[0], action, draws[0], selection, scores, table, compiled)
        return MultiState((new,)), MultiOutput((out,))
    if selection != MULTI_SELECTION:
        raise ValueError(f"selection must be {MULTI_SELECTION!r} with several emitters (the sets are allocated "
                         f"jointly, docs/emitters.md), got {selection!r}")
    states = list(state.emitters)
    mode = "best"
    if cfg.channel == "single":
        s0 = state.swarm
        pos = uav_step(cfg, s0.uav_pos, s0.uav_speed, s0.uav_heading, s0.uav_climb, action)[0]
        predicted = np.stack([kf_predict(s.track_mean, s.track_cov, cfg.dt, cfg.tracker.accel_std)[0][:, :3]
                              for s in states], axis=1)
        sets = _allocated(cfg, pos, predicted)
        states = [s.replace(fixed_set=sets[:, e]) for e, s in enumerate(states)]
        mode = "fixed"
    new_states, outs = [], []
    for e, (c, s) in enumerate(zip(cfg.emitter_configs, states, strict=True)):
        new, out = step_state(c, s, action, draws[e], mode, None, table, compiled)
        new_states.append(new.replace(fixed_set=state.emitters[e].fixed_set))
        outs.append(out)
    return MultiState(tuple(new_states)), MultiOutput(tuple(outs))


def multi_views(state: MultiState) -> tuple[SwarmView, ...]:
    """What the swarm knows of each emitter (:func:`~tdoa_env.core.sim.view_of` of each emitter's
    state): the swarm's UAVs, that emitter's track and set."""
    return tuple(view_of(s) for s in state.emitters)

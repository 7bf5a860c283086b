"""B episodes of one scenario, each with its own generator: the batch every front-end runs."""

from __future__ import annotations

import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from ..core import (
    MULTI_SELECTION,
    MultiOutput,
    MultiState,
    ScenarioConfig,
    ScenarioDistribution,
    StepOutput,
    SubsetTable,
    SwarmState,
    SwarmView,
    draw_multi_reset,
    draw_multi_step,
    draw_reset,
    draw_steps,
    multi_reset,
    multi_step,
    multi_views,
    reset_state,
    stack_draws,
    stack_multi_draws,
    step_state,
    subset_table,
    view_of,
)
from ..core._util import real_array
from .checks import CORE_SELECTION, check_selection
from .observations import observe

__all__ = ["RESET_OPTIONS", "EpisodeBatch", "EmitterBatch", "apply_reset_options", "scatter_rows"]

RESET_OPTIONS = ("uav_positions",)


class EpisodeBatch:
    """B episodes of one scenario, each with its own ``np.random.Generator``.

    ``reset(indices, options)`` and ``step(indices, motion, scores)`` draw each episode's
    randomness from its own generator in a fixed order and run the batched core once, so B
    episodes here equal B single-episode batches draw for draw. ``state`` and ``last`` hold the
    current :class:`~tdoa_env.core.sim.SwarmState` and :class:`~tdoa_env.core.sim.StepOutput`.

    ``cfg`` may be a :class:`~tdoa_env.core.distribution.ScenarioDistribution` for a batch of one
    (``ValueError`` for more: one batch runs one scenario): every reset then draws the episode's
    scenario from a child of its generator, before the episode's own draws
    (:meth:`~tdoa_env.core.distribution.ScenarioDistribution.episode_config`), so an episode's
    scenario follows from its seed; ``cfg`` is the drawn config from then on
    (before the first reset, the distribution's :attr:`space_config`) and ``scenario`` the
    distribution. ``compiled``: step with the compiled step where it covers the scenario
    (:func:`~tdoa_env.core.sim.step_state`'s ``compiled``) and observe with the compiled features
    (:func:`~tdoa_env.envs.observations.observe`'s); the numpy step and features, the reference,
    by default. ``executor``: with ``compiled``, the threads that step parts of the batch
    (:func:`~tdoa_env.core.sim.step_state`'s ``executor``).
    """

    def __init__(self, cfg: ScenarioConfig | ScenarioDistribution, batch: int, selection: str,
                 compiled: bool = False, executor: ThreadPoolExecutor | None = None) -> None:
        if not isinstance(compiled, bool):
            raise ValueError(f"compiled must be a bool, got {compiled!r}")
        self.compiled = compiled
        self.executor = executor
        self.scenario = cfg
        if isinstance(cfg, ScenarioDistribution) and batch != 1:
            raise ValueError(f"a scenario distribution runs in batches of one episode (each draws its own "
                             f"scenario), got batch={batch}")
        self.cfg: ScenarioConfig = cfg.space_config
        self.batch = batch
        self.selection = check_selection(selection)
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(batch)]
        self.state: SwarmState | None = None
        self.last: StepOutput | None = None

    @property
    def table(self) -> SubsetTable:
        """All C(n_uavs, n_select) sets, built on first use and cached per (M, k)."""
        return subset_table(self.cfg)

    def view(self) -> SwarmView:
        """What the swarm knows in every episode (the input of policies)."""
        if self.state is None:
            raise RuntimeError("call reset() first")
        return view_of(self.state)

    def observe(self, layout: str = "central", privileged: bool = False) -> np.ndarray:
        """:func:`observe` of every episode (with the truth only when ``privileged``; by the
        compiled features with ``compiled``)."""
        if self.state is None:
            raise RuntimeError("call reset() first")
        return observe(self.cfg, view_of(self.state, copy=False), layout,
                       self.state.emitter_pos if privileged else None, self.compiled)

    def seed(self, index: int, seed: int | None) -> None:
        """Reseed episode ``index`` (``None``: fresh entropy)."""
        self.rngs[index], _ = seeding.np_random(seed)

    def _reset_draws(
        self, cfg: ScenarioConfig, indices: NDArray[np.intp], options: dict[str, Any] | None, strict: bool
    ) -> dict[str, np.ndarray]:
        draws = stack_draws([draw_reset(cfg, self.rngs[i]) for i in indices])
        return apply_reset_options(cfg, draws, options, strict)

    def reset(
        self, indices: NDArray[np.intp], options: dict[str, Any] | None = None, strict: bool = True
    ) -> StepOutput:
        """Reset the episodes at ``indices`` (all on the first call). Unknown option keys raise
        ``ValueError``, or only warn with ``strict=False`` (the PettingZoo front-ends: its API
        tests reset with arbitrary options)."""
        cfg = self.scenario.episode_config(self.rngs[0])  # a distribution's draw; one scenario itself
        draws = self._reset_draws(cfg, indices, options, strict)
        self.cfg = cfg  # once the options passed: a refused reset leaves the last episode's
        new, out = reset_state(self.cfg, draws, self.table)
        if self.state is None or len(indices) == self.batch:
            self.state = new
            self.last = out
        else:
            self.state = scatter_rows(self.state, new, indices)
            self.last = scatter_rows(self.last, out, indices)
        return out

    def step(self, indices: NDArray[np.intp], motion: np.ndarray, scores: np.ndarray | None) -> StepOutput:
        """Step the episodes at ``indices`` with motion (len, M, 3) and scores (len, M) or None."""
        assert self.state is not None
        draws = draw_steps(self.cfg, [self.rngs[i] for i in indices])
        whole = len(indices) == self.batch
        sub = self.state if whole else self.state.take(indices)
        new, out = step_state(self.cfg, sub, motion, draws, CORE_SELECTION[self.selection], scores, self.table,
                              self.compiled, self.executor)
        if whole:
            self.state, self.last = new, out
        else:
            self.state = scatter_rows(self.state, new, indices)
            self.last = scatter_rows(self.last, out, indices)
        return out


class EmitterBatch:
    """B episodes of a scenario of K emitters (:mod:`tdoa_env.core.multi`), each with its own
    ``np.random.Generator``: :class:`EpisodeBatch`'s contract (every episode draws from its own
    generator in a fixed order, the batched core runs once) for the several-emitter front-ends.
    ``state`` is a :class:`~tdoa_env.core.multi.MultiState`, ``last`` a
    :class:`~tdoa_env.core.multi.MultiOutput`. One scenario (not a distribution); the set
    choice is :data:`~tdoa_env.core.multi.MULTI_SELECTION` (the channel mode's joint sets).
    ``compiled`` as :class:`EpisodeBatch`'s."""

    def __init__(self, cfg: ScenarioConfig, batch: int, compiled: bool = False) -> None:
        if not isinstance(compiled, bool):
            raise ValueError(f"compiled must be a bool, got {compiled!r}")
        if not isinstance(cfg, ScenarioConfig):
            raise ValueError(f"config must be one ScenarioConfig for the several-emitter envs, got "
                             f"{type(cfg).__name__}")
        self.cfg = cfg
        self.batch = batch
        self.compiled = compiled
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(batch)]
        self.state: MultiState | None = None
        self.last: MultiOutput | None = None

    @property
    def table(self) -> SubsetTable:
        """All C(n_uavs, n_select) sets (cached per (M, k))."""
        return subset_table(self.cfg)

    def views(self) -> tuple[SwarmView, ...]:
        """What the swarm knows of each emitter in every episode (the input of policies)."""
        if self.state is None:
            raise RuntimeError("call reset() first")
        return multi_views(self.state)

    def seed(self, index: int, seed: int | None) -> None:
        """Reseed episode ``index`` (``None``: fresh entropy)."""
        self.rngs[index], _ = seeding.np_random(seed)

    def reset(self, indices: NDArray[np.intp], options: dict[str, Any] | None = None,
              strict: bool = True) -> MultiOutput:
        """Reset the episodes at ``indices`` (all on the first call); options as :class:`EpisodeBatch`'s."""
        draws = stack_multi_draws([draw_multi_reset(self.cfg, self.rngs[i]) for i in indices])
        first = apply_reset_options(self.cfg, draws[0], options, strict)  # checked (and warned) once
        draws = [first] + [d | {"uav_pos": first["uav_pos"]} for d in draws[1:]]
        new, out = multi_reset(self.cfg, draws, self.table)
        self._put(indices, new, out)
        return out

    def step(self, indices: NDArray[np.intp], motion: np.ndarray) -> MultiOutput:
        """Step the episodes at ``indices`` with motion (len, M, 3)."""
        assert self.state is not None
        draws = stack_multi_draws([draw_multi_step(self.cfg, self.rngs[i]) for i in indices])
        sub = self.state if len(indices) == self.batch else self.state.take(indices)
        new, out = multi_step(self.cfg, sub, motion, draws, MULTI_SELECTION, self.table, self.compiled)
        self._put(indices, new, out)
        return out

    def _put(self, indices: NDArray[np.intp], new: MultiState, out: MultiOutput) -> None:
        if self.state is None or self.last is None or len(indices) == self.batch:
            self.state, self.last = new, out
            return
        self.state = MultiState(tuple(scatter_rows(a, b, indices) for a, b in zip(self.state.emitters, new.emitters,
                                                                                   strict=True)))
        self.last = MultiOutput(tuple(scatter_rows(a, b, indices) for a, b in zip(self.last.emitters, out.emitters,
                                                                                   strict=True)))


def apply_reset_options(cfg: ScenarioConfig, draws: dict[str, np.ndarray], options: dict[str, Any] | None,
                        strict: bool) -> dict[str, np.ndarray]:
    """The stacked reset ``draws`` with the reset ``options`` applied (:data:`RESET_OPTIONS`:
    ``uav_positions``, an (M, 3) start for the swarm, checked); an unknown key raises
    ``ValueError``, or only warns with ``strict=False``."""
    if options:
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            msg = f"unknown reset option(s) {sorted(unknown)}; known: {list(RESET_OPTIONS)}"
            if strict:
                raise ValueError(msg)
            warnings.warn(msg + " (ignored)", UserWarning, stacklevel=5)
        if "uav_positions" in options:
            pos = real_array("options['uav_positions']", options["uav_positions"])
            m = cfg.n_uavs
            if pos.shape != (m, 3) or not np.isfinite(pos).all():
                raise ValueError(f"options['uav_positions'] must be a finite ({m}, 3) array, got {pos.shape}")
            if (pos[:, 2] < cfg.z_min).any() or (pos[:, 2] > cfg.z_max).any():
                raise ValueError("options['uav_positions'] altitudes must lie in [z_min, z_max]")
            draws["uav_pos"] = np.broadcast_to(pos, draws["uav_pos"].shape).copy()
    return draws


def scatter_rows(whole: Any, part: Any, indices: NDArray[np.intp]) -> Any:
    """A copy of the dataclass ``whole`` (SwarmState or StepOutput) with rows ``indices`` of each
    array field (and of each array in a dict field) replaced by ``part``'s."""
    assert whole is not None
    fields: dict[str, Any] = {}
    for name in whole.__dataclass_fields__:
        a, b = getattr(whole, name), getattr(part, name)
        if isinstance(a, dict):
            fields[name] = {key: _put(a[key], b[key], indices) for key in a}
        else:
            fields[name] = _put(a, b, indices)
    return type(whole)(**fields)


def _put(a: np.ndarray, b: np.ndarray, indices: NDArray[np.intp]) -> np.ndarray:
    out = np.array(a)
    out[indices] = b
    return out

"""Scenario distributions: a scenario whose fields may be ranges or choices, drawn per episode.

A :class:`ScenarioDistribution` is a base :class:`~tdoa_env.core.config.ScenarioConfig` and a
tuple of :class:`FieldDraw`: one field each, drawn uniformly from a range (an int field: an
integer in ``[low, high]``; a float field: a real in ``[low, high)``, numpy's ``uniform``) or from a list of choices
(any field's value: a swarm size, an emitter path, a motion model name). :meth:`draw` gives one
validated config from a generator; every front-end draws an episode's config from a child of
the episode's own generator at reset (:func:`tdoa_env.envs.interface.EpisodeBatch`), so an
episode's scenario follows from its seed alone.

In TOML a field given as a table with one key, ``range`` or ``choice``, is drawn; every other
field is the base's value (docs/scenarios.md, "Scenario distributions")::

    n_uavs = {choice = [8, 12, 16, 20, 24]}
    v_max = {range = [5.0, 12.0]}
    emitter_motion = {choice = ["waypoints", "random"]}

What may not vary (``ValueError`` naming the field): ``n_select`` (the sets' size, which the
observations' widths and the ranking tables follow), ``dt`` and ``duration`` (the episode length,
which the vector envs' autoreset and the imitation's waves count on), ``n_select_max`` (the
support's shape), ``tracker`` and ``receivers`` (tables). The swarm size may vary, but only
where the front-end has a place for every size: the per-agent vector env with a size-agnostic
observation (``agents.vec_env.ParallelVecEnv``, padded to :attr:`ScenarioDistribution.n_uavs`),
the harness and the imitation collector; a front-end whose spaces follow M refuses it.

A distribution is checked when built: every range lies in its field's bounds, its low and high
corners and :data:`CHECK_DRAWS` draws are valid configs (a ``ValueError`` names the fields of
the draw that failed); a draw that still fails at run time raises the same way.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from .config import (
    DRAW_KINDS,
    ScenarioConfig,
    is_distribution_table,
    read_scenario_table,
    shipped_scenarios,
    toml_value,
)
from .names import unknown_name

__all__ = ["FieldDraw", "ScenarioDistribution", "DRAW_KINDS", "FIXED_FIELDS", "CHECK_DRAWS", "load_scenario_spec",
           "scenario_from_dict", "is_distribution_table", "SCENARIO_DISTRIBUTIONS", "HELDOUT_SCENARIOS"]

FIXED_FIELDS = ("n_select", "dt", "duration", "n_select_max", "tracker", "receivers")
"""The fields a distribution may not vary (see the module doc for why)."""

CHECK_DRAWS = 64
"""Draws checked when a distribution is built (from a fixed generator), beside its corners."""

_FIELDS = {f.name: f for f in fields(ScenarioConfig)}


def _is_int_field(name: str) -> bool:
    return _FIELDS[name].type in ("int", int)


def _is_number_field(name: str) -> bool:
    return _FIELDS[name].type in ("int", int, "float", float)


def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


@dataclass(frozen=True)
class FieldDraw:
    """One drawn field of a :class:`ScenarioDistribution`.

    Attributes:
        name: the :class:`~tdoa_env.core.config.ScenarioConfig` field.
        kind: ``"range"`` or ``"choice"`` (:data:`DRAW_KINDS`).
        values: ``(low, high)`` for a range (ints for an int field), the choices otherwise (each
            as the field takes it: tuples for sequences).
    """

    name: str
    kind: str
    values: tuple[Any, ...]

    def __post_init__(self) -> None:
        if self.name not in _FIELDS:
            raise ValueError(unknown_name("scenario key", self.name, _FIELDS, listing=False))
        if self.name in FIXED_FIELDS:
            raise ValueError(f"{self.name} may not vary in a scenario distribution (fixed: {', '.join(FIXED_FIELDS)})")
        if self.kind not in DRAW_KINDS:
            raise ValueError(f"{self.name}: a drawn field is a range or a choice, got {self.kind!r}")
        values = tuple(_freeze(v) for v in self.values)
        object.__setattr__(self, "values", values)
        if self.kind == "range":
            if not _is_number_field(self.name):
                raise ValueError(f"{self.name}: a range needs a number field; give a choice of values instead")
            if len(values) != 2 or not all(_number(v) for v in values):
                raise ValueError(f"{self.name}.range must be [low, high], two numbers, got {list(values)!r}")
            low, high = values
            if _is_int_field(self.name) and not all(isinstance(v, int) for v in values):
                raise ValueError(f"{self.name}.range must be two ints (an int field), got {list(values)!r}")
            if not (math.isfinite(low) and math.isfinite(high)) or low > high:
                raise ValueError(f"{self.name}.range must be finite with low <= high, got {list(values)!r}")
        elif not values:
            raise ValueError(f"{self.name}.choice must give at least one value")

    def draw(self, rng: np.random.Generator) -> Any:
        """One value from ``rng`` (one ``integers`` or ``uniform`` call)."""
        if self.kind == "choice":
            return self.values[int(rng.integers(len(self.values)))]
        low, high = self.values
        if _is_int_field(self.name):
            return int(rng.integers(low, high + 1))
        return float(rng.uniform(low, high))

    def corners(self) -> tuple[Any, ...]:
        """The values a check visits: the range's ends, or every choice."""
        return self.values

    def to_toml_value(self) -> dict[str, Any]:
        return {self.kind: [_thaw(v) for v in self.values]}


def _freeze(v: Any) -> Any:
    """Lists (from TOML) as tuples, so a distribution stays hashable."""
    if isinstance(v, list):
        return tuple(_freeze(x) for x in v)
    return v


def _thaw(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_thaw(x) for x in v]
    return v


@dataclass(frozen=True)
class ScenarioDistribution:
    """A scenario with some fields drawn per episode; see the module doc.

    Attributes:
        base: the fixed fields (and the drawn fields' values where none is drawn).
        draws: the drawn fields (each field once), kept in the order of
            :class:`~tdoa_env.core.config.ScenarioConfig`'s fields, the order they are drawn in.
    """

    base: ScenarioConfig
    draws: tuple[FieldDraw, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.base, ScenarioConfig):
            raise ValueError(f"base must be a ScenarioConfig, got {type(self.base).__name__}")
        draws = tuple(self.draws)
        if not draws or not all(isinstance(d, FieldDraw) for d in draws):
            raise ValueError("draws must be a non-empty sequence of FieldDraw (else the scenario is a ScenarioConfig)")
        names = [d.name for d in draws]
        if len(set(names)) != len(names):
            raise ValueError(f"each field is drawn once, got {names}")
        order = list(_FIELDS)  # drawn in the fields' order, whatever order a file gives them in
        object.__setattr__(self, "draws", tuple(sorted(draws, key=lambda d: order.index(d.name))))
        self._check()

    # ------------------------------------------------------------------ drawing
    def draw(self, rng: np.random.Generator) -> ScenarioConfig:
        """One scenario: every drawn field from ``rng``, in :attr:`draws`' order, the rest the
        base's. ``ValueError`` naming the drawn values if they make no valid scenario."""
        return self._build({d.name: d.draw(rng) for d in self.draws})

    def episode_config(self, rng: np.random.Generator) -> ScenarioConfig:
        """The scenario of the episode whose generator is ``rng``: drawn from its next child
        (``rng.spawn(1)[0]``), which leaves ``rng``'s own stream where it was. Every front-end
        draws an episode's scenario here, at its reset."""
        return self.draw(rng.spawn(1)[0])

    def for_seed(self, seed: int) -> ScenarioConfig:
        """The scenario of the episode of env seed ``seed``: what ``env.reset(seed=seed)`` draws
        (:meth:`episode_config` of ``np.random.default_rng(seed)``, the episode's generator)."""
        return self.episode_config(np.random.default_rng(int(seed)))

    def _build(self, changes: dict[str, Any]) -> ScenarioConfig:
        try:
            return self.base.replace(**changes)
        except ValueError as exc:
            shown = ", ".join(f"{k}={_thaw(v)!r}" for k, v in changes.items())
            raise ValueError(f"scenario distribution: the draw {shown} is no valid scenario: {exc}") from None

    def _check(self) -> None:
        for d in self.draws:  # every field's every corner alone, then the low and high corners together
            for v in d.corners():
                self._build({d.name: v})
        for end in (0, -1):
            self._build({d.name: d.corners()[end] for d in self.draws})
        rng = np.random.default_rng(0x5CE)
        for _ in range(CHECK_DRAWS):
            self.draw(rng)

    # ------------------------------------------------------------------ what front-ends size by
    def varies(self, name: str) -> bool:
        """Whether the field ``name`` can take more than one value (drawn from a range of two
        ends or from two choices or more); ``ValueError`` for a name that is no field."""
        return self.base.varies(name) or any(d.name == name and len(set(d.values)) > 1 for d in self.draws)

    @property
    def n_uavs(self) -> int:
        """The largest swarm a draw can give (what a padded front-end sizes its agents by)."""
        for d in self.draws:
            if d.name == "n_uavs":
                return int(max(d.values))
        return self.base.n_uavs

    @property
    def n_select(self) -> int:
        return self.base.n_select

    @property
    def dt(self) -> float:
        return self.base.dt

    @property
    def n_steps(self) -> int:
        """Every draw's episode length (``dt`` and ``duration`` are fixed)."""
        return self.base.n_steps

    @property
    def space_config(self) -> ScenarioConfig:
        """The config front-ends build their spaces from: the base at the largest swarm."""
        return self._build({"n_uavs": self.n_uavs})

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict[str, Any]:
        """The TOML-friendly form: the base's fields, each drawn one as its ``{range|choice}`` table."""
        out = self.base.to_dict()
        for d in self.draws:
            out[d.name] = d.to_toml_value()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScenarioDistribution:
        """Build from a scenario table in which at least one field is a ``{range|choice}``
        table; ``ValueError`` naming the key otherwise."""
        fixed, draws = _split(data)
        if not draws:
            raise ValueError("no field is a range or a choice: this is a ScenarioConfig (ScenarioConfig.from_dict)")
        return cls(ScenarioConfig.from_dict(fixed), tuple(draws))

    def to_toml_string(self) -> str:
        """TOML that :func:`load_scenario_spec` reads back to an equal distribution."""
        lines = ["# tdoa-swarm scenario distribution (SI units: m, s, m/s, rad)"]
        base = self.base.to_toml_string().splitlines()[1:]
        drawn = {d.name: d for d in self.draws}
        top = True  # the scenario's own keys come before the first table ([tracker], [[receivers]])
        for line in base:
            top = top and not line.startswith("[")
            key = line.split(" = ", 1)[0]
            if top and key in drawn:
                d = drawn[key]
                lines.append(f"{key} = {{{d.kind} = {toml_value(d.to_toml_value()[d.kind])}}}")
            else:
                lines.append(line)
        return "\n".join(lines) + "\n"

    def replace(self, **changes: Any) -> ScenarioDistribution:
        """A copy with fixed base fields changed (validated again)."""
        return dataclasses.replace(self, base=self.base.replace(**changes))


def _split(data: Any) -> tuple[dict[str, Any], list[FieldDraw]]:
    if not isinstance(data, dict):
        raise ValueError(f"scenario must be a table, got {type(data).__name__}")
    fixed: dict[str, Any] = {}
    draws: list[FieldDraw] = []
    for key, value in data.items():
        if is_distribution_table(value) and key != "tracker":
            kind, values = next(iter(value.items()))
            if not isinstance(values, list):
                raise ValueError(f"{key}.{kind} must be a list, got {values!r}")
            if kind == "choice":  # each choice as the field takes it (TOML ints for a float field, say)
                values = [_parsed(key, v) for v in values]
            draws.append(FieldDraw(key, kind, tuple(values)))
        else:
            fixed[key] = value
    return fixed, draws


def _parsed(key: str, value: Any) -> Any:
    if key not in _FIELDS:
        raise ValueError(unknown_name("scenario key", key, _FIELDS, listing=False))
    if _FIELDS[key].type in ("float", float) and _number(value):
        return float(value)
    return value


def scenario_from_dict(data: dict[str, Any]) -> ScenarioConfig | ScenarioDistribution:
    """A scenario table as a config, or as a distribution when a field is a range or a choice."""
    fixed, draws = _split(data)
    if not draws:
        return ScenarioConfig.from_dict(fixed)
    return ScenarioDistribution(ScenarioConfig.from_dict(fixed), tuple(draws))


SCENARIO_DISTRIBUTIONS: dict[str, Any] = shipped_scenarios("distributions", scenario_from_dict)
"""The shipped scenario distributions, by name (``tdoa_env/scenarios/distributions/``), each a
function returning its :class:`ScenarioDistribution`: ``randomised`` (the paper's 20 UAVs;
start box, altitudes, speeds and limits, emitter model, path and speed, timing noise and comm
range drawn) and ``randomised-sizes`` (the same with 8 to 24 UAVs). Names are accepted wherever
a scenario is named (:func:`load_scenario_spec`)."""

HELDOUT_SCENARIOS: dict[str, Any] = shipped_scenarios("heldout", scenario_from_dict, "heldout-")
"""The held-out test scenarios (``tdoa_env/scenarios/heldout/``), by name (``heldout-STEM``),
each a function returning its :class:`~tdoa_env.core.config.ScenarioConfig`: the
generalisation split of docs/learning.md. No training run or model selection of the project
uses them; their values lie inside ``randomised-sizes``' ranges in combinations no draw gives
(two new emitter paths, a new start box, swarms of 14 and 15; a test checks that none is a draw
of either distribution)."""


def load_scenario_spec(spec: Any) -> ScenarioConfig | ScenarioDistribution:
    """:meth:`ScenarioConfig.from_spec` that also reads distributions: a config or a
    distribution is returned as is; a name of :data:`SCENARIO_DISTRIBUTIONS` or
    :data:`HELDOUT_SCENARIOS` is its scenario; a TOML file with a drawn field is a
    distribution; a preset name or any other file is :meth:`ScenarioConfig.from_spec`'s."""
    if isinstance(spec, (ScenarioConfig, ScenarioDistribution)):
        return spec
    if isinstance(spec, str) and spec in SCENARIO_DISTRIBUTIONS:
        return SCENARIO_DISTRIBUTIONS[spec]()
    if isinstance(spec, str) and spec in HELDOUT_SCENARIOS:
        return HELDOUT_SCENARIOS[spec]()
    if isinstance(spec, (str, Path)) and Path(spec).suffix == ".toml" and Path(spec).is_file():
        return scenario_from_dict(read_scenario_table(spec))
    return ScenarioConfig.from_spec(spec)

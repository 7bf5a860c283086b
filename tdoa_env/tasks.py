"""The task registry: every versioned env id as one frozen :class:`TaskSpec`.

Gymnasium and PettingZoo registration (``tdoa_env/__init__.py``), :data:`tdoa_env.VARIANTS`,
the benchmark's variants and its reference constants all read :data:`TASKS`. CHANGELOG.md's
version policy: any change to what an id's task is bumps its version, and the old id keeps its
behaviour.

- **v0** (the first two waves): the reward is the accuracy term minus the constraint
  penalties (``reward="penalised"``), the central env's action ``(M, 3)``.
- **v1**: the reward is the accuracy term alone and the constraints are costs beside it,
  ``info["cost"]`` (a constrained MDP, ``reward="accuracy"``); the central env's action is
  flat, ``(M * 3,)`` (``flat_action=True``), the shape single-agent libraries allocate; each
  task states its cost budget (:attr:`TaskSpec.cost_budget`, 1 UAV-step per episode). The v1 tasks add ``relay`` (a
  20 km communication range) and ``no-fly-wall`` (a row of no-fly cylinders across the way),
  where the constraints bind, and the measurement errors of docs/errors.md: ``clocks``
  (free-running receiver clocks), ``mixed-swarm`` (receivers of two qualities) and ``nlos``
  (NLOS links, the robust locator), and ``randomised``, a task on a scenario distribution
  (docs/scenarios.md): each episode flies the scenario its seed draws. The v1 tasks of several
  emitters, ``two-emitters``, ``two-emitters-multi``, ``three-emitters`` and ``three-emitters-multi`` (single- and
  multi-channel receivers, docs/emitters.md), are flown by the several-emitter envs
  (:attr:`TaskSpec.n_emitters` > 1) and are not in the one-emitter benchmark's aggregate.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .core.names import closest, unknown_name

if TYPE_CHECKING:
    from .core import ScenarioConfig, ScenarioDistribution

__all__ = ["TaskSpec", "TASKS", "task", "task_ids", "TASK_NAMES"]


@dataclass(frozen=True)
class TaskSpec:
    """One versioned task.

    Attributes:
        name: the short name (``paper``, ``no-fly``, ...): the benchmark's ``--variants``.
        stem: the id's CamelCase part (``""`` for the paper's task, ``"NoFly"``).
        version: the id's version (0 or 1).
        preset: the scenario preset (``tdoa_env/scenarios/PRESET.toml``), or a shipped scenario
            distribution's name (``tdoa_env/scenarios/distributions/``): :attr:`scenario`.
        observation, selection: the envs' arguments of the same names.
        reward: ``"penalised"`` (v0) or ``"accuracy"`` (v1).
        flat_action: the central env's flat action (v1).
        cost_budget: the mean cost per episode (``info["cost"]`` summed over an episode,
            averaged over the benchmark's episodes) up to which a method is feasible on the task:
            1.0 on every v1 task, one UAV-step per episode on average, of the 2,000 (20 UAVs x
            100 steps) of the paper's mission. It is not 0 because the sampled start can itself
            break a constraint that no command can mend at once: on ``small`` (8 UAVs in the
            20 x 100 km box) env seed 10042 starts with a UAV 53.7 km from every other, beyond
            the 50 km range, and the shielded reference needs 7 steps to reconnect it (its mean
            cost there is 0.14 per episode over the 50 episodes; 0 on the tasks whose starts keep
            the network).
        aggregate: whether the benchmark's aggregate may count the task (with headroom enough).
            False for ``partial``: every method and policy row flies it with its own set choice
            from the central view, so for them it is the paper's task again, episode for
            episode; only a learned row meets its observation and its bids.
        summary: one line for tables and docs.
    """

    name: str
    stem: str
    version: int
    preset: str = "paper"
    observation: str = "slots"
    selection: str = "best"
    reward: str = "penalised"
    flat_action: bool = False
    cost_budget: float = 1.0
    summary: str = ""
    aggregate: bool = True

    @functools.cached_property
    def scenario(self) -> ScenarioConfig | ScenarioDistribution:
        """The task's preset, read once: a :class:`~tdoa_env.core.config.ScenarioConfig`, or a
        :class:`~tdoa_env.core.distribution.ScenarioDistribution` whose every episode draws its
        scenario from the episode's seed (``randomised``). Its ``space_config`` is the config the
        spaces, the episode length and the registration are read from."""
        from .core import load_scenario_spec

        return load_scenario_spec(self.preset)

    @property
    def n_emitters(self) -> int:
        """K, the emitters of the task's preset: the tasks of K > 1 are flown by the several-emitter
        envs (:class:`~tdoa_env.envs.multi_env.TdoaMultiEmitterEnv`) and stay out of the
        one-emitter benchmark's variants (docs/emitters.md)."""
        return self.scenario.space_config.n_emitters

    @property
    def id(self) -> str:
        """``tdoa_env/TdoaSwarm{stem}-v{version}``."""
        return f"tdoa_env/TdoaSwarm{self.stem}-v{self.version}"

    @property
    def pettingzoo_name(self) -> str:
        """The PettingZoo ``metadata["name"]`` of the id's envs: ``tdoa_swarm_v1``,
        ``tdoa_swarm_no_fly_wall_v1`` (the short name in snake case, then the version)."""
        middle = "" if self.name == "paper" else "_" + self.name.replace("-", "_")
        return f"tdoa_swarm{middle}_v{self.version}"

    def env_kwargs(self, per_agent: bool = False) -> dict[str, Any]:
        """The env arguments behind the id, those that differ from the classes' defaults only
        (``per_agent``: the PettingZoo envs', which have no ``flat_action``)."""
        kw: dict[str, Any] = {}
        if self.preset != "paper":
            kw["config"] = self.preset
        if self.selection != "best":
            kw["selection"] = self.selection
        if self.observation != "slots":
            kw["observation"] = self.observation
        if self.reward != "penalised":
            kw["reward"] = self.reward
        if self.flat_action and not per_agent:
            kw["flat_action"] = True
        return kw


_BASE = (
    # name, stem, preset, observation, selection, summary
    ("paper", "", "paper", "slots", "best", "the paper's scenario: 20 UAVs, a 4-UAV set, an emitter on waypoints"),
    ("small", "Small", "swarm8", "slots", "best", "the paper's mission flown by 8 UAVs"),
    ("large", "Large", "swarm100", "slots", "screened", "100 UAVs, the screened set choice"),
    ("manoeuvring", "Manoeuvring", "manoeuvring", "slots", "best", "the emitter's heading a random walk"),
    ("range-noise", "RangeNoise", "range-noise", "slots", "best", "timing noise growing with range"),
    ("no-fly", "NoFly", "no-fly", "slots", "best", "two no-fly cylinders between the swarm and the emitter"),
    ("partial", "Partial", "partial", "local", "action",
     "partially observed: neighbours within comm_range only, the set chosen by the agents' bids"),
)
_NEW_IN_V1 = (
    ("relay", "Relay", "relay", "slots", "best", "a 20 km communication range: the set's members need relays"),
    ("no-fly-wall", "NoFlyWall", "no-fly-wall", "slots", "best",
     "a row of no-fly cylinders across the whole way, 4 km gaps"),
    ("clocks", "Clocks", "clocks", "slots", "best",
     "free-running receiver clocks synchronised every 10 min, a ground emitter"),
    ("mixed-swarm", "MixedSwarm", "mixed-swarm", "slots", "best",
     "4 good receivers on disciplined clocks among 16 on free-running ones, a ground emitter"),
    ("nlos", "NLOS", "nlos", "slots", "best",
     "NLOS links (5%, more at low elevation, 1 km mean bias), sets of 6, the robust locator"),
    ("randomised", "Randomised", "randomised", "slots", "best",
     "each episode's scenario drawn from its seed: start box and altitude, speeds, noise, comm range, "
     "the emitter's motion, speed and path"),
)


_EMITTERS_V1 = (
    ("two-emitters", "TwoEmitters", "two-emitters",
     "two emitters, single-channel receivers: the swarm splits into two disjoint sets"),
    ("two-emitters-multi", "TwoEmittersMulti", "two-emitters-multi",
     "two emitters, multi-channel receivers: each emitter's best set, shared UAVs allowed"),
    ("three-emitters", "ThreeEmitters", "three-emitters",
     "three emitters (waypoints, waypoints, random walk), single-channel receivers"),
    ("three-emitters-multi", "ThreeEmittersMulti", "three-emitters-multi",
     "three emitters (waypoints, waypoints, random walk), multi-channel receivers"),
)


def _specs() -> list[TaskSpec]:
    out = [TaskSpec(n, s, 0, p, o, sel, summary=d) for n, s, p, o, sel, d in _BASE]
    out += [TaskSpec(n, s, 1, p, o, sel, reward="accuracy", flat_action=True, summary=d, aggregate=n != "partial")
            for n, s, p, o, sel, d in _BASE + _NEW_IN_V1]
    out += [TaskSpec(n, s, 1, p, reward="accuracy", flat_action=True, summary=d, aggregate=False)
            for n, s, p, d in _EMITTERS_V1]
    return out


TASKS: dict[str, TaskSpec] = {spec.id: spec for spec in _specs()}
"""Every registered id -> its :class:`TaskSpec`."""

TASK_NAMES = tuple(dict.fromkeys(spec.name for spec in TASKS.values()))
"""The short names, in the registry's order."""


def task_ids(version: int | None = None, several: bool | None = None) -> list[str]:
    """The registered ids (of one ``version``, or all), in the registry's order; ``several``:
    only the tasks of several emitters (True) or of one (False: the benchmark's), or both (None)."""
    return [i for i, s in TASKS.items() if (version is None or s.version == version)
            and (several is None or (s.n_emitters > 1) == several)]


def task(name: str, version: int = 1) -> TaskSpec:
    """The spec of a short name (``paper``) at ``version``, or of a full id; ``ValueError``
    naming the known ones otherwise."""
    if name in TASKS:
        return TASKS[name]
    for spec in TASKS.values():
        if spec.name == name and spec.version == version:
            return spec
    known = [s.name for s in TASKS.values() if s.version == version]
    near = closest(str(name), list(TASKS)) if "/" in str(name) else None
    if near is not None:
        raise ValueError(f"unknown task id {name!r}; did you mean {near!r}?")
    raise ValueError(unknown_name("task", name, known, " (or a full id)", where=f" at v{version}"))

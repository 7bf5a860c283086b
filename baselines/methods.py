"""The harness's methods: the registry of named policies, the loaders of ``PREFIX:ARGUMENT``
methods, and the checks every comparison runs before any episode."""

from __future__ import annotations

import pickle
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from tdoa_env import ScenarioConfig, unknown_name

from .checks import check_int
from .heuristics import AltitudeSpreadHeuristic, HoldPolicy, RandomPolicy
from .planner import PRESETS, GreedyGradientPlanner, ScreeningPlanner, SubstitutePlanner
from .policy import Policy
from .shield import Shielded

__all__ = ["Method", "MethodLike", "method_name", "LOWER_BOUND", "METHODS", "METHOD_DESCRIPTIONS", "DEFAULT_METHODS",
           "PY_PREFIX", "make_policy",
           "check_methods", "check_compare_args"]

LOWER_BOUND = "lower-bound"
"""The reachable-set lower bound's name among the methods: a bound, not a policy."""


@dataclass(frozen=True)
class Method:
    """A method handed to the harness as an object: its row label and a factory of a fresh
    :class:`~baselines.policy.Policy` (called once per episode, in the worker that flies it, so
    it must pickle: a module-level function, a class, or ``functools.partial`` of one). How a
    layer above hands its policies over without the harness importing it: ``agents`` passes
    ``agents.model_method(PATH)`` for a trained model. ``cost`` orders the episodes (longest
    first; 1: a fast rule). ``emitters``: its policy flies scenarios of several emitters (it acts
    on one view per emitter, :mod:`baselines.emitters`); only such methods are taken there."""

    name: str
    factory: Callable[[], Any]
    cost: float = 1.0
    emitters: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or self.name != self.name.strip():
            raise ValueError(f"a Method's name must be a non-empty label, got {self.name!r}")
        if not callable(self.factory):
            raise ValueError(f"a Method's factory must be callable, got {self.factory!r}")


MethodLike = str | Method
"""What the harness takes as a method: a name (:data:`METHODS`, ``py:module:factory``, a
plugin's ``PREFIX:ARGUMENT``) or a :class:`Method`."""


def method_name(method: MethodLike) -> str:
    """The row label of a method."""
    return method.name if isinstance(method, Method) else method


def _screening() -> ScreeningPlanner:
    return ScreeningPlanner("default")


def _screening_paper() -> ScreeningPlanner:
    return ScreeningPlanner("paper", name="screening-paper")


def _fixed_optimised() -> ScreeningPlanner:
    return ScreeningPlanner(config=replace(PRESETS["default"], reselect=False))


def _fixed_altitude() -> ScreeningPlanner:
    return ScreeningPlanner(config=replace(PRESETS["default"], reselect=False, altitude_only=True))


def _screening_plus() -> ScreeningPlanner:
    return ScreeningPlanner(config=replace(PRESETS["default"], move_non_members=True))


def _classic() -> ScreeningPlanner:
    return ScreeningPlanner(config=replace(PRESETS["default"], optimizer="pso"))


def _safe(factory: Callable[[], Any]) -> Callable[[], Shielded]:
    return lambda: Shielded(factory())


METHODS: dict[str, Callable[[], Any] | None] = {
    "screening": _screening,
    "screening+": _screening_plus,
    "fixed": lambda: HoldPolicy("fixed"),
    "fixed-optimised": _fixed_optimised,
    "reselect": lambda: HoldPolicy("best"),
    "classic-pso": _classic,
    "greedy-gradient": GreedyGradientPlanner,
    "substitute": SubstitutePlanner,
    "random": RandomPolicy,
    LOWER_BOUND: None,
    "altitude-spread": AltitudeSpreadHeuristic,
    "fixed-altitude": _fixed_altitude,
    "screening-paper": _screening_paper,
    "greedy-gradient-safe": _safe(GreedyGradientPlanner),
    "substitute-safe": _safe(SubstitutePlanner),
    "screening+-safe": _safe(_screening_plus),
}
"""Method name -> policy factory (``lower-bound`` is computed, not flown). Policies of the layers
above (trained models) come as :class:`Method` objects."""

METHOD_DESCRIPTIONS: dict[str, str] = {
    "screening": "the paper's planner: screening of the sets + improved PSO of the members' motion (real-time preset)",
    "screening+": "screening, and the non-members fly as ready substitutes (the substitute rule)",
    "fixed": "the best set at the start, kept all mission; nobody moves (the paper's 'selected UAVs')",
    "fixed-optimised": "the start's set kept all mission, its trajectory optimised by the improved PSO",
    "reselect": "the best set at the estimate every step; nobody moves",
    "classic-pso": "screening with the classic PSO instead of the improved one",
    "greedy-gradient": "the set's members step down the GDOP gradient at full speed; non-members hold",
    "substitute": "greedy-gradient, and every non-member steps down the GDOP of the best set it could join",
    "random": "uniform random motion commands, the best set every step",
    LOWER_BOUND: "not a policy: the best GDOP of any 4 UAVs in the sets they can reach (a bound on GDOP)",
    "altitude-spread": "every UAV flies at the estimate; the set's members spread their altitudes over [z_min, z_max]",
    "fixed-altitude": "the start's set kept, only its members' climb commands optimised by the improved PSO",
    "screening-paper": "screening with the paper's own PSO settings (~110 min per decision here)",
    "greedy-gradient-safe": "greedy-gradient through the safety shield: relays keep the network, and no command "
                            "leaves the separation or enters a no-fly zone (baselines.shield)",
    "substitute-safe": "substitute through the safety shield (the benchmark's reference: feasible and the most "
                       "accurate of the fast rules)",
    "screening+-safe": "screening+ through the safety shield",
}
"""One line per method of :data:`METHODS` (``tdoa-swarm compare --help`` lists them)."""

# Relative cost of one episode on the paper scenario (measured: classic-pso 23 s, lower-bound
# 21 s, screening 13 s, fixed-optimised 1.7 s, the rest under 0.3 s): the order tasks start in.
_COST_HINT = {"screening-paper": 1000, "classic-pso": 23, LOWER_BOUND: 21, "screening": 13, "screening+": 13,
              "screening+-safe": 13,
              "fixed-optimised": 2,
              "fixed-altitude": 2}

DEFAULT_METHODS = ("screening", "screening+", "fixed", "fixed-optimised", "reselect", "classic-pso", "greedy-gradient",
                   "substitute", "random", LOWER_BOUND)


def _loaders() -> dict[str, Any]:
    """Policy loaders for names ``PREFIX:ARGUMENT``, from the ``tdoa_swarm.policies`` entry points
    of other packages: a plugin mechanism for names on the command line. This package's own
    layers hand their policies over as :class:`Method` objects instead."""
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group="tdoa_swarm.policies")}


PY_PREFIX = "py"
"""``py:module:factory`` names a policy of the user's own: ``module.factory()`` returns a
:class:`~baselines.policy.Policy` (an :class:`~baselines.policy.ObservationPolicy`, a planner,
anything with name, selection, reset and act); importable in every worker process."""


def _py_policy(target: str) -> Policy:
    """The policy ``module.factory()`` of ``py:module:factory`` (``ValueError`` naming what fails)."""
    import importlib

    module, sep, factory = target.partition(":")
    if not sep or not module or not factory:
        raise ValueError(f"py: policies are named py:module:factory, got py:{target}")
    try:
        fn = getattr(importlib.import_module(module), factory)
    except Exception as exc:  # the user's module: any failure to import it is named, not a traceback
        raise ValueError(f"cannot load py:{target}: {type(exc).__name__}: {exc}") from None
    if not callable(fn):
        raise ValueError(f"py:{target} is not callable")
    try:
        policy = fn()
    except Exception as exc:  # the user's factory: its failure is named, not a traceback
        raise ValueError(f"py:{target}() failed: {type(exc).__name__}: {exc}") from exc
    if not isinstance(policy, Policy):
        raise ValueError(f"py:{target} returned {policy!r}, not a Policy (name, selection, reset, act)")
    return policy


def make_policy(method: MethodLike | Policy) -> Policy:
    """A fresh policy for a method name (see :data:`METHODS`; ``py:module:factory`` a policy of
    the user's own, :data:`PY_PREFIX`; ``PREFIX:ARGUMENT`` goes to the loader registered for
    PREFIX), a :class:`Method`'s factory's, or ``method`` itself if it is a
    :class:`~baselines.policy.Policy`."""
    if isinstance(method, Method):
        policy = method.factory()
        if not isinstance(policy, Policy):
            raise ValueError(f"{method.name}: its factory returned {policy!r}, not a Policy (name, selection, reset, "
                             "act)")
        return policy
    if not isinstance(method, str):
        if not isinstance(method, Policy):
            raise ValueError(f"method must be a name or a Policy (name, selection, reset, act), got {method!r}")
        return method
    prefix, sep, argument = method.partition(":")
    if sep and prefix == PY_PREFIX:
        return _py_policy(argument)
    if sep and prefix == "model":
        raise ValueError(_unknown(method))
    loaders = _loaders() if sep else {}
    if prefix in loaders:
        return loaders[prefix].load()(argument)
    if method == LOWER_BOUND:
        raise ValueError("method 'lower-bound' is a bound, not a policy: compare runs it beside the policies")
    if method not in METHODS or METHODS[method] is None:
        raise ValueError(_unknown(method))
    return METHODS[method]()  # type: ignore[misc]


def _unknown(method: str) -> str:
    if method.startswith("model:"):
        return (f"{method!r}: a trained model is a method of the agents layer (tdoa-swarm compare --methods "
                "model:PATH, or agents.model_method(PATH) from Python)")
    return unknown_name("method", method, METHODS, " or model:PATH")


def check_methods(methods: Sequence[MethodLike], cfg: ScenarioConfig | None = None) -> None:
    """``ValueError`` for an unknown method, a ``PREFIX:ARGUMENT`` with no loader registered,
    and (with ``cfg``) a policy that refuses the scenario (its
    ``check(cfg)``, such as a trained model whose observation space does not fit; a
    :class:`Method`'s policy and a plugin's are built to ask): all before any episode runs."""
    if not methods:
        raise ValueError("methods must name at least one method")
    if cfg is not None and cfg.space_config.n_emitters > 1:  # the several-emitter references
        from .emitters import EMITTER_METHODS

        for m in methods:
            if isinstance(m, Method) and m.emitters:
                _check_policy(m.name, make_policy(m), cfg)
            elif not (isinstance(m, str) and (m in EMITTER_METHODS or m == LOWER_BOUND)):
                what = "a one-emitter method" if isinstance(m, Method) or (isinstance(m, str) and ":" in m) else None
                if what:
                    raise ValueError(f"{method_name(m) if isinstance(m, (str, Method)) else m!r} is {what}: a scenario "
                                     f"of {cfg.space_config.n_emitters} emitters takes "
                                     f"{', '.join(list(EMITTER_METHODS) + [LOWER_BOUND])}, or a several-emitter "
                                     "Method (emitters=True, such as agents.emitters.emitter_model_method)")
                raise ValueError(unknown_name(f"method for {cfg.space_config.n_emitters} emitters", method_name(m)
                                              if isinstance(m, (str, Method)) else repr(m),
                                              list(EMITTER_METHODS) + [LOWER_BOUND]))
        return
    loaders = _loaders()
    for m in methods:
        if isinstance(m, Method):
            if cfg is not None:
                _check_policy(m.name, make_policy(m), cfg)
            continue
        if not isinstance(m, str):
            raise ValueError(f"a method is a name or a baselines.Method, got {m!r}")
        prefix, sep, argument = m.partition(":")
        if sep and prefix == PY_PREFIX:
            _py_policy(argument)  # importable, and a Policy
        elif sep and prefix == "model":  # the agents layer's, even where an older install left an entry point
            raise ValueError(_unknown(m))
        elif sep and m not in METHODS and prefix in loaders:
            if cfg is not None:
                _check_policy(m, loaders[prefix].load()(argument), cfg)
        elif sep and m not in METHODS and prefix != "model":
            raise ValueError(f"no policy loader for {prefix + ':'!r} (entry point group tdoa_swarm.policies)")
        elif m not in METHODS:
            raise ValueError(_unknown(m))


def _check_policy(name: str, policy: Any, cfg: ScenarioConfig) -> None:
    if callable(getattr(policy, "check", None)):
        try:
            policy.check(cfg)
        except ValueError as exc:  # name the method: a benchmark checks several
            raise ValueError(f"{name}: {exc}") from None


def check_compare_args(methods: Sequence[MethodLike], runs: int, seed: int, workers: int, prefix: str = "",
                       cfg: ScenarioConfig | None = None) -> None:
    """Everything :func:`compare` needs of its arguments (``prefix="--"`` names the CLI flags);
    with ``cfg``, loaded policies are checked against the scenario too."""
    check_int(f"{prefix}runs", runs, 1)
    check_int(f"{prefix}seed", seed, 0)  # env seeds are seed .. seed + runs - 1: Gymnasium wants them >= 0
    check_int(f"{prefix}workers", workers, 1)
    names = [method_name(m) if isinstance(m, (str, Method)) else repr(m) for m in methods]
    if len(set(names)) != len(names):  # each names a row of the results
        raise ValueError(f"{prefix}methods must have distinct names, got {names}")
    check_methods(methods, cfg)
    if workers > 1:  # the workers receive each Method pickled
        for m in methods:
            if isinstance(m, Method):
                try:
                    pickle.dumps(m)
                except Exception as exc:  # PicklingError, AttributeError, TypeError: a local function or lambda
                    raise ValueError(f"{m.name}: its factory cannot be sent to worker processes ({exc}); use a "
                                     "module-level function or functools.partial of one, or workers=1") from None

"""The arguments every front-end takes, checked in one place: the scenario, the selection mode,
the action and its space."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core import ScenarioConfig, ScenarioDistribution, check_action, load_scenario_spec

__all__ = ["SELECTION_MODES", "CORE_SELECTION", "check_selection", "check_config", "check_scenario", "check_common",
           "action_width",
           "action_hint", "check_env_action", "split_action", "central_action_space"]

SELECTION_MODES = ("best", "screened", "action", "fixed")
CORE_SELECTION = {"best": "best", "screened": "screened", "action": "scores", "fixed": "fixed"}
"""The envs' selection mode -> the core's (:data:`tdoa_env.core.SELECTIONS`): ``"action"`` is the
core's ``"scores"`` (the bids in the action's last column)."""


def check_selection(selection: str) -> str:
    """``selection`` if it is one of :data:`SELECTION_MODES`, else ``ValueError``."""
    if selection not in SELECTION_MODES:
        raise ValueError(f"selection must be one of {SELECTION_MODES}, got {selection!r}")
    return selection


def check_config(config: ScenarioConfig | str | None, several: bool = False) -> ScenarioConfig:
    """The paper scenario for None, the config itself, a preset name or TOML path
    (:meth:`~tdoa_env.core.config.ScenarioConfig.from_spec`: what the versioned ids pass), or
    ``ValueError`` (a scenario distribution too: this caller runs one scenario)."""
    scenario = check_scenario(config, sizes=True, several=several)
    if isinstance(scenario, ScenarioDistribution):
        raise ValueError("config is a scenario distribution; this takes one scenario (the envs, the "
                         "ParallelVecEnv, the harness and training take a distribution)")
    return scenario


def check_scenario(config: Any, sizes: bool = False, several: bool = False) -> ScenarioConfig | ScenarioDistribution:
    """:func:`check_config` that also takes a :class:`~tdoa_env.core.distribution.ScenarioDistribution`
    (or a TOML file of one, :func:`~tdoa_env.core.distribution.load_scenario_spec`); one whose
    swarm size varies only with ``sizes`` (a front-end with a place for every size), else
    ``ValueError`` naming ``n_uavs``; one of several emitters only with ``several`` (the
    several-emitter front-ends), else ``ValueError`` naming them."""
    if config is None:
        return ScenarioConfig()
    if isinstance(config, (str, ScenarioDistribution)):
        config = load_scenario_spec(config)
    if not isinstance(config, (ScenarioConfig, ScenarioDistribution)):
        raise ValueError(f"config must be a ScenarioConfig, a preset name or a TOML path, got "
                         f"{type(config).__name__}")
    if config.space_config.n_emitters > 1 and not several:
        raise ValueError(f"config has {config.space_config.n_emitters} emitters (extra_emitters): the one-emitter "
                         "front-ends take one; fly it with tdoa_env.TdoaMultiEmitterEnv or "
                         "TdoaMultiEmitterParallelEnv (docs/emitters.md)")
    if isinstance(config, ScenarioDistribution) and config.varies("n_uavs") and not sizes:
        raise ValueError("config: this scenario distribution varies n_uavs, and this env's spaces follow the swarm "
                         "size; draw a fixed n_uavs, or train on it with agents.vec_env.ParallelVecEnv and a "
                         "size-agnostic observation")
    return config


def check_common(
    config: ScenarioConfig | ScenarioDistribution | str | None, selection: str, privileged: bool,
    render_mode: str | None, render_modes: list[str]
) -> tuple[ScenarioConfig | ScenarioDistribution, str, bool, str | None]:
    """The arguments every front-end takes, validated: (scenario, selection, privileged,
    render_mode); the scenario a config or a distribution of a fixed swarm size (:func:`check_scenario`)."""
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"render_mode must be one of {render_modes} or None, got {render_mode!r}")
    return check_scenario(config), check_selection(selection), bool(privileged), render_mode


def action_width(selection: str) -> int:
    """Per-UAV action size: 3 motion commands, plus a selection score for ``selection="action"``."""
    return 4 if selection == "action" else 3


def action_hint(shape: tuple[int, ...], selection: str, n_uavs: int | None = None) -> str:
    """What to say beside a refused action of ``shape``: that a 4-wide action carries set bids
    (``selection="action"``) or that this env's needs them; with ``n_uavs`` the flat forms
    (M * 4,) and (M * 3,) are read the same way; "" when the width is not the matter."""
    width = action_width(selection)
    other = 3 if width == 4 else 4
    last = shape[-1] if shape else None
    if last == other or (n_uavs is not None and last == n_uavs * other and last != n_uavs * width):
        if other == 4:
            return (" (a 4th entry per UAV is a set bid: make the env with selection='action', the selection "
                    "of a policy that bids for the set, such as the screening planner; policy.selection says)")
        return " (this env has selection='action': each UAV's action has a 4th entry, its bid for the set)"
    return ""


def check_env_action(action: Any, shape: tuple[int, ...], selection: str, name: str = "action",
                     n_uavs: int | None = None) -> np.ndarray:
    """:func:`~tdoa_env.core.check_action` with :func:`action_hint` added to a shape error."""
    try:
        return check_action(action, shape, name)
    except ValueError as exc:
        hint = action_hint(tuple(np.shape(action)), selection, n_uavs) if "must have shape" in str(exc) else ""
        if not hint:
            raise
        raise ValueError(f"{exc}{hint}") from None


def split_action(action: np.ndarray, selection: str) -> tuple[np.ndarray, np.ndarray | None]:
    """(..., M, 3 or 4) validated action -> motion (..., M, 3) and scores (..., M) or None."""
    if selection == "action":
        return action[..., :3], action[..., 3]
    return action, None


def central_action_space(cfg: ScenarioConfig, selection: str, flat_action: bool):
    """The central envs' action Box: (M, 3), or (M, 4) with ``selection="action"``; flattened to
    (M * width,) with ``flat_action`` (``ValueError`` unless it is a bool)."""
    from gymnasium import spaces

    if not isinstance(flat_action, bool):
        raise ValueError(f"flat_action must be a bool, got {flat_action!r}")
    shape: tuple[int, ...] = (cfg.n_uavs, action_width(selection))
    if flat_action:
        shape = (shape[0] * shape[1],)
    return spaces.Box(-1.0, 1.0, shape, dtype=np.float32)

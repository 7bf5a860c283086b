"""Argument checks shared by the command line and the library (one place for each rule).

Every check raises ``ValueError`` (:class:`UsageError` for command-line input) with a message
naming the argument, and none of them writes anything: the CLI runs them all before any work.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tdoa_env import ScenarioConfig, ScenarioDistribution, load_scenario_spec

__all__ = ["UsageError", "check_int", "check_real", "parse_names", "load_scenario", "check_out_dir"]


class UsageError(ValueError):
    """A bad command line: message and exit code 2."""


def check_int(name: str, value: Any, minimum: int) -> int:
    """``value`` (any integer type but bool) as an int >= ``minimum``."""
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return int(value)


def check_real(name: str, value: Any, low: float = -math.inf, high: float = math.inf, low_open: bool = False) -> float:
    """``value`` as a finite float in [low, high] (or (low, high] with ``low_open``)."""
    try:
        v = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan
    except OverflowError:
        v = math.nan
    if not math.isfinite(v) or v < low or v > high or (low_open and v == low):
        bounds = "" if low == -math.inf and high == math.inf else f" in {'(' if low_open else '['}{low:g}, {high:g}]"
        raise ValueError(f"{name} must be a finite number{bounds}, got {value!r}")
    return v


def parse_names(spec: str | None, name: str, default: Sequence[str] = ()) -> list[str]:
    """A comma-separated list (``None``: ``default``), stripped, duplicates dropped; a given
    list that names nothing (``","``) is an error."""
    if spec is None:
        return list(default)
    names = list(dict.fromkeys(s.strip() for s in spec.split(",") if s.strip()))
    if not names:
        raise UsageError(f"{name} names no method, got {spec!r}")
    return names


def load_scenario(spec: str) -> ScenarioConfig | ScenarioDistribution:
    """:func:`~tdoa_env.core.distribution.load_scenario_spec` (a preset name such as
    ``"paper"``, a TOML file, or a TOML file of a scenario distribution) for command-line input:
    every failure is a :class:`UsageError` naming the scenario."""
    try:
        return load_scenario_spec(spec)
    except (ValueError, OverflowError, TypeError, RecursionError) as exc:  # a 400-digit number, say
        raise UsageError(str(exc) if str(spec) in str(exc) else f"scenario {spec}: {exc}") from exc


def check_out_dir(path: str | Path, name: str = "--out") -> Path:
    """An output folder that can be created (or replaced) as a whole: not a file, not under a
    file, not the current folder or one above it, with a writable parent (results are written
    into a temporary sibling folder and swapped in). Returns the absolute path; writes nothing."""
    out = Path(os.path.realpath(path))
    if out.exists() and not out.is_dir():
        raise UsageError(f"{name} {path} exists and is not a folder")
    cwd = Path.cwd().resolve()
    if out == cwd or out in cwd.parents or out.parent == out:
        raise UsageError(f"{name} {path} is the current folder or one above it: give results a folder of their own")
    if out.is_dir() and os.path.ismount(out):
        raise UsageError(f"{name} {path} is a mount point: give results a folder of their own inside it")
    existing = out.parent
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"{name} {path} lies under {existing}, which is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"{name} {path}: cannot write in {existing}")
    return out

"""The cells of the score table (benchmark v1): the variants it scores, where a cell lives, and
what a valid cell holds. A cell is one (variant, row) result, ``DIR/cells/VARIANT/ROW.json``
(a learned cell per training seed, ``ROW-seedS.json``), written atomically when complete; a
damaged one is made again, never read as a result (:func:`read_cell`)."""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import tdoa_env
from baselines.checks import UsageError
from tdoa_env.tasks import task_ids

__all__ = ["BENCHMARK_VERSION", "VARIANT_NAMES", "DEFAULT_VARIANTS", "check_variant", "FIGURES", "CELL_KEYS",
           "variant_name", "cell_path", "read_cell", "read_cells", "sweep_temp_files"]

BENCHMARK_VERSION = 1


class _Variants(Mapping[str, str]):
    """Short name -> v1 id, read from the task registry when asked (a task registered after
    import, :func:`tdoa_env.register_task`, is a variant too)."""

    def _names(self) -> dict[str, str]:
        return {tdoa_env.TASKS[i].name: i for i in task_ids(BENCHMARK_VERSION, several=False)}

    def __getitem__(self, name: str) -> str:
        return self._names()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())


VARIANT_NAMES: Mapping[str, str] = _Variants()
"""Short name (``--variants``) -> the v1 id the benchmark scores, for every v1 task of the
registry (read live)."""
DEFAULT_VARIANTS = tuple(VARIANT_NAMES)
"""The built-in v1 tasks (``--variants``' default is every v1 task registered when it runs)."""
def variant_name(env_id: str) -> str:
    """The short name of a registered id: ``tdoa_env/TdoaSwarmRangeNoise-v1`` -> ``range-noise``."""
    if env_id not in tdoa_env.TASKS:
        raise UsageError(tdoa_env.unknown_name("task id", env_id, tdoa_env.TASKS, listing=False))
    return tdoa_env.TASKS[env_id].name


def check_variant(name: str) -> str:
    """The short name of a variant named by short name or v1 id (``UsageError`` otherwise)."""
    if name in VARIANT_NAMES:
        return name
    if name in tdoa_env.TASKS:
        if tdoa_env.TASKS[name].version != BENCHMARK_VERSION:
            raise UsageError(f"benchmark v{BENCHMARK_VERSION} scores the v{BENCHMARK_VERSION} ids, not {name}")
        return tdoa_env.TASKS[name].name
    if "/" in name:
        near = tdoa_env.closest(name, task_ids(BENCHMARK_VERSION, several=False))
        raise UsageError(f"unknown task id {name!r}" + (f"; did you mean {near!r}?" if near else "")
                         + f" (benchmark v{BENCHMARK_VERSION} scores the v{BENCHMARK_VERSION} ids)")
    raise UsageError(tdoa_env.unknown_name("variant", name, VARIANT_NAMES, " (or their ids)"))


def cell_path(out: Path, variant: str, row: str, seed: int | None = None) -> Path:
    """``cells/VARIANT/ROW[-seedS].json``, ROW percent-encoded (``%`` ``:`` ``/`` as ``%25``
    ``%3A`` ``%2F``), so that two rows never share a file."""
    tail = "" if seed is None else f"-seed{seed}"
    name = row.replace("%", "%25").replace(":", "%3A").replace("/", "%2F")
    return out / "cells" / variant / f"{name}{tail}.json"


FIGURES = ("run_return", "run_mean_error_m", "run_cost", "mean_return", "mean_error_m", "mean_cost",
            "mean_gdop_after_first_m", "violations_per_run")
"""What a cell keeps of the harness's summary of its row."""


CELL_KEYS = ("variant", "row", "kind", "wall_s") + FIGURES
"""Every cell holds these (a learned one also its training seed, model and timesteps)."""


def _number(x: Any, optional: bool = False) -> bool:
    if x is None:
        return optional
    try:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
    except OverflowError:  # an integer too large for a float
        return False


def _valid(cell: dict[str, Any]) -> bool:
    """Every figure of the cell of the type and range the table reads (numbers finite, lists of
    numbers or null of one length, costs and times >= 0, each mean the mean of its runs)."""
    lists = [cell[k] for k in ("run_return", "run_mean_error_m", "run_cost")]
    if not all(isinstance(v, list) and v and all(_number(x, optional=True) for x in v) for v in lists):
        return False
    if len({len(v) for v in lists}) != 1 or any(x is not None and x < 0 for x in cell["run_cost"]):
        return False
    if not all(_number(cell[k], optional=True) for k in ("mean_return", "mean_error_m", "mean_cost",
                                                         "mean_gdop_after_first_m")):
        return False
    if cell["mean_cost"] is not None and cell["mean_cost"] < 0:
        return False
    for mean, runs in (("mean_return", "run_return"), ("mean_cost", "run_cost")):  # the mean is its runs'
        finite = [x for x in cell[runs] if x is not None]
        if (cell[mean] is None) != (not finite):
            return False
        try:
            scale = max(abs(x) for x in finite) if finite else 0.0  # a mean that cancels keeps its runs' rounding
            if finite and not math.isclose(cell[mean], math.fsum(finite) / len(finite), rel_tol=1e-9,
                                           abs_tol=1e-12 * max(scale, 1.0)):
                return False
        except OverflowError:  # runs too large for their sum
            return False
    if not (_number(cell["wall_s"]) and cell["wall_s"] >= 0 and isinstance(cell["violations_per_run"], dict)):
        return False
    if cell["kind"] not in ("method", "policy", "learned") or not all(isinstance(cell[k], str) for k in ("variant",
                                                                                                        "row")):
        return False
    return cell["kind"] != "learned" or (isinstance(cell.get("training_seed"), int)
                                         and not isinstance(cell["training_seed"], bool))


def read_cell(path: Path) -> dict[str, Any] | None:
    """The cell at ``path``, or None if it is damaged (not JSON, not an object, a key missing, a
    figure of the wrong type or range): a damaged cell is made again, never read as a result."""
    try:
        cell = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return None
    if not isinstance(cell, dict) or any(k not in cell for k in CELL_KEYS) or not _valid(cell):
        return None
    return cell


def sweep_temp_files(out: Path, older_than_s: float = 600.0) -> None:
    """Remove the temporary files that a killed write left in ``cells/`` (``.NAME.tmp-PID-*``,
    never read as cells) once they are ``older_than_s`` old: a live run's write is younger."""
    now = time.time()
    for tmp in (out / "cells").glob("*/.*.tmp-*"):
        with contextlib.suppress(OSError):
            if now - tmp.stat().st_mtime > older_than_s:
                tmp.unlink()


def read_cells(out: str | Path) -> list[dict[str, Any]]:
    """Every cell of the benchmark folder ``out`` (``UsageError`` naming a damaged one)."""
    cells = []
    for path in sorted((Path(out) / "cells").glob("*/*.json")):
        if path.name.startswith("."):  # a write in flight, or one a kill left (atomic_path's temporary)
            continue
        cell = read_cell(path)
        if cell is None:
            raise UsageError(f"damaged cell {path}: rerun the benchmark with its variant and row to make it again, "
                             "or delete it")
        own = cell_path(Path(out), cell["variant"], cell["row"], cell.get("training_seed")
                         if cell["kind"] == "learned" else None)
        if own.name != path.name or cell["variant"] != path.parent.name:
            raise UsageError(f"cell {path} says it is variant {cell['variant']!r}, row {cell['row']!r}, which is "
                             f"cells/{cell['variant']}/{own.name}: delete it or move it back")
        cells.append(cell)
    return cells


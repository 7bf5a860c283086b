"""A comparison's outputs: results.json, results.csv, results.md and the plots, written into
one folder atomically."""

from __future__ import annotations

import functools
import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tdoa_env import scenario_from_dict
from tdoa_env.envs import PLOTS_INSTALL, has_matplotlib

from .fileio import replaced_folder
from .methods import LOWER_BOUND

__all__ = ["OUTPUT_NAMES", "table_rows", "markdown_table", "plots_notice", "write_outputs"]

OUTPUT_NAMES = ("results.json", "results.csv", "results.md", "fig11_error_per_step.png",
                "fig11h_horizontal_error_per_step.png", "fig14_decision_time.png", "fig2_gdop_maps.png",
                "fig6_trajectories.png")
"""Every file :func:`write_outputs` may write: anything else in an output folder is the user's."""


def _json_safe(obj: Any) -> Any:
    """Non-finite floats (a scenario's disabled gate, say) as the strings "inf", "-inf", "nan"."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def table_rows(results: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per method: errors in km, decision time, ratios to fixed selection and the bound."""
    methods = results["methods"]
    fixed = methods.get("fixed", {}).get("mean_error_m")
    bound = methods.get(LOWER_BOUND, {}).get("mean_gdop_m")
    bound_2n = methods.get(LOWER_BOUND, {}).get("mean_gdop_after_first_m")
    rows = []
    for name, e in methods.items():
        def km(v: float | None) -> float | None:
            return None if v is None else v / 1e3

        rows.append({
            "method": name,
            "mean_error_km": km(e["mean_error_m"]),
            "median_error_km": km(e["median_error_m"]),
            "mean_track_error_km": km(e["mean_track_error_m"]),
            "mean_h_error_km": km(e.get("mean_h_error_m")),
            "cep50_km": km(e.get("cep50_m")),
            "cep90_km": km(e.get("cep90_m")),
            "mean_v_error_km": km(e.get("mean_v_error_m")),
            "mean_gdop_km": km(e["mean_gdop_m"]),
            "median_gdop_km": km(e.get("median_gdop_m")),
            "mean_gdop_2n_km": km(e.get("mean_gdop_after_first_m")),
            "median_gdop_2n_km": km(e.get("median_gdop_after_first_m")),
            "median_decision_s": e["median_decision_s"],
            "mean_return": e.get("mean_return"),
            "mean_set_size": e.get("mean_set_size"),
            "error_vs_fixed": _ratio(e["mean_error_m"], fixed),
            "gdop_vs_lower_bound": _ratio(e["mean_gdop_m"], bound),
            "gdop_2n_vs_lower_bound": _ratio(e.get("mean_gdop_after_first_m"), bound_2n),
            **{f"{key}_violations_per_run": e.get("violations_per_run", {}).get(key)
               for key in ("comm", "separation", "no_fly")},
            "mean_cost": e.get("mean_cost"),
            **{f"emitter{j}_mean_error_km": km(p["mean_error_m"]) for j, p in enumerate(e.get("per_emitter", []))},
            **{f"emitter{j}_mean_gdop_2n_km": km(p["mean_gdop_after_first_m"])
               for j, p in enumerate(e.get("per_emitter", []))},
        })
    return rows


def _ratio(a: float | None, b: float | None) -> float | None:
    """a / b, None where either is missing (or b is 0)."""
    return a / b if (a is not None and b) else None


def markdown_table(results: dict[str, Any]) -> str:
    cols = ["method", "mean_error_km", "median_error_km", "mean_track_error_km", "mean_h_error_km", "cep50_km",
            "cep90_km", "mean_v_error_km", "mean_gdop_km", "median_gdop_km", "mean_gdop_2n_km", "median_gdop_2n_km",
            "median_decision_s", "mean_return", "error_vs_fixed", "gdop_vs_lower_bound", "gdop_2n_vs_lower_bound",
            "comm_violations_per_run", "separation_violations_per_run", "no_fly_violations_per_run"]
    heads = ["method", "mean fix error (km)", "median fix error (km)", "mean track error (km)",
             "mean horizontal error (km)", "CEP50 (km)", "CEP90 (km)", "mean vertical error (km)", "mean GDOP (km)",
             "median GDOP (km)", "mean GDOP 2..N (km)", "median GDOP 2..N (km)", "median decision (s)",
             "mean return", "error / fixed", "GDOP / lower bound", "GDOP 2..N / bound", "comm viol. / run",
             "sep. viol. / run", "no-fly viol. / run"]
    if results.get("scenario", {}).get("n_select_max"):  # the set size is chosen per step
        cols.insert(cols.index("mean_return") + 1, "mean_set_size")
        heads.insert(heads.index("mean return") + 1, "mean receivers")
    k_e = max((len(e.get("per_emitter", [])) for e in results["methods"].values()), default=0)
    if k_e:  # several emitters: each one's error and GDOP, and the cost per run
        at = cols.index("mean_track_error_km")
        for j in reversed(range(k_e)):
            cols[at:at] = [f"emitter{j}_mean_error_km"]
            heads[at:at] = [f"emitter {j} mean error (km)"]
        at = cols.index("median_decision_s")
        for j in reversed(range(k_e)):
            cols[at:at] = [f"emitter{j}_mean_gdop_2n_km"]
            heads[at:at] = [f"emitter {j} GDOP 2..N (km)"]
        cols.insert(cols.index("mean_return") + 1, "mean_cost")
        heads.insert(heads.index("mean return") + 1, "mean cost / run")
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for r in table_rows(results):
        cells = []
        for c in cols:
            v = r.get(c)
            if v is None:
                cells.append("n/a")
            elif isinstance(v, str):
                cells.append(v)
            elif c == "median_decision_s":
                cells.append(f"{v:.2g}")
            elif c.endswith("_per_run") or c in ("mean_return", "mean_cost"):
                cells.append(f"{v:.1f}")
            else:
                cells.append(f"{v:.3f}" if c.endswith("km") else f"{v:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plots_notice() -> str | None:
    """The one line the CLI prints when the plots are left out (no matplotlib), else None."""
    return None if has_matplotlib() else f"plots skipped: matplotlib is not installed ({PLOTS_INSTALL})"


def _drawn_png(build: Callable[[], Any]) -> bytes:
    """The PNG of the figure ``build`` draws (drawn when its file is written)."""
    from . import plots

    return plots.png_bytes(build())


def write_outputs(results: dict[str, Any], out: Path) -> list[Path]:
    """results.json, results.csv, results.md and the PNG plots in ``out``, all written into a
    temporary sibling folder that then replaces ``out`` in one step (:func:`fileio.replaced_folder`):
    whatever happens, ``out`` holds the old outputs or the new ones, never a mix. Files in ``out``
    that are not outputs (see :data:`OUTPUT_NAMES`) are kept. Without matplotlib (the core
    install) the plots are left out and the rest written (the CLI says so in one line)."""
    from . import plots

    trajectories = results.get("_trajectories", {})
    public = _json_safe({k: v for k, v in results.items() if not k.startswith("_")})
    rows = table_rows(results)
    cols = list(rows[0]) if rows else []
    csv = ",".join(cols) + "\n" + "".join(
        ",".join("" if r[c] is None else (f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c])) for c in cols) + "\n"
        for r in rows)
    files: dict[str, Callable[[], bytes]] = {
        "results.json": lambda: json.dumps(public, indent=1, allow_nan=False).encode(),
        "results.csv": csv.encode,
        "results.md": lambda: (markdown_table(results) + "\n").encode(),
    }
    # a distribution's plots show the first episode's drawn scenario (its trajectories' episode)
    cfg = scenario_from_dict(results["scenario"]).for_seed(int(results["seed"]))
    if has_matplotlib():
        for name, build in plots.figure_builders(results, trajectories, cfg).items():
            files[name] = functools.partial(_drawn_png, build)
    assert set(files) <= set(OUTPUT_NAMES), set(files) - set(OUTPUT_NAMES)
    with replaced_folder(out, OUTPUT_NAMES) as tmp:
        for name, data in files.items():
            (tmp / name).write_bytes(data())
            os.chmod(tmp / name, 0o644)
    return [Path(out) / name for name in files]

"""The comparison's figures (matplotlib, Agg, imported lazily by the harness).

- ``fig11_error_per_step.png``: mean fix error per step for every method (paper Fig 11), the
  reachable lower bound of GDOP dashed (it bounds the predicted RMS error, so a realised mean
  error may fall below it);
- ``fig11h_horizontal_error_per_step.png``: the same for the horizontal part of the fix error;
- ``fig6_trajectories.png``: one run's 3-D trajectories with the chosen sets (paper Figs 6-10);
  with several emitters, the top view of the sets coloured by emitter (:func:`emitter_clusters`);
- ``fig14_decision_time.png``: median decision time per method (paper Fig 14);
- ``fig2_gdop_maps.png``: GDOP over the ground for the linear, Y, T and cross formations of
  four UAVs with 40 km spacing at 5 km altitude (paper Fig 2).
"""

from __future__ import annotations

import functools
import io
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from tdoa_env import ScenarioConfig, gdop


def _figure(size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    # The constrained layout fits the labels at the one draw that saving makes; bbox_inches="tight"
    # would draw every figure twice (about 1.8x the time of the whole save).
    fig = Figure(figsize=size, dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def png_bytes(fig: Any) -> bytes:
    buf = io.BytesIO()
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("error", message="constrained_layout not applied")
            fig.savefig(buf, format="png")
    except UserWarning:  # labels larger than the figure (a long model name): the image grows around them
        fig.set_layout_engine("none")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", bbox_inches="tight")
    return buf.getvalue()


def error_per_step(results: dict[str, Any], key: str = "per_step_error_m", what: str = "fix error") -> Any:
    fig = _figure((8, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    minutes = np.arange(1, results["steps"] + 1) * results["dt_s"] / 60
    for name, e in results["methods"].items():
        if name == "lower-bound":
            if key == "per_step_error_m":  # it bounds the predicted RMS error (GDOP), not a realised error
                y = np.array([np.nan if v is None else v for v in e["per_step_gdop_m"]], dtype=float)
                ax.plot(minutes, y / 1e3, "k--", lw=1.2, label="reachable lower bound of GDOP (not of the error)")
            continue
        y = np.array([np.nan if v is None else v for v in e.get(key, [])] or [np.nan] * len(minutes), dtype=float)
        ax.plot(minutes, y / 1e3, lw=1.4 if name == "screening" else 1.0, label=name)
    ax.set_yscale("log")
    ax.set_xlabel("mission time (min)")
    ax.set_ylabel(f"mean {what} (km)")
    ax.set_title(f"Mean {what} per step, {results['runs']} runs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    return fig


def trajectories(traj: dict[str, Any], method: str) -> Any:
    fig = _figure((7.5, 6))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    t = traj[method]
    pos = t["uav_pos"] / 1e3
    for i in range(pos.shape[1]):
        ax.plot(pos[:, i, 0], pos[:, i, 1], pos[:, i, 2], color="0.7", lw=0.6)
    sel = t["selected"]
    steps = np.arange(1, len(sel) + 1)
    chosen = pos[steps[:, None], sel]  # (T, k, 3)
    ax.scatter(chosen[..., 0].ravel(), chosen[..., 1].ravel(), chosen[..., 2].ravel(), s=3, color="tab:red",
               label="localisation set")
    sup = np.asarray(t.get("support", np.zeros((len(sel), 0), dtype=int)))
    if (sup >= 0).any():  # the support receivers of a set size chosen per step
        when, slot = np.nonzero(sup >= 0)
        extra = pos[steps[when], sup[when, slot]]
        ax.scatter(extra[:, 0], extra[:, 1], extra[:, 2], s=3, color="tab:purple", label="support receivers")
    em = t["emitter"] / 1e3
    ax.plot(em[:, 0], em[:, 1], em[:, 2], color="k", lw=2, label="emitter")
    ax.set_xlabel("x (km)")
    ax.set_ylabel("y (km)")
    ax.set_zlabel("z (km)")
    ax.set_title(f"{method}: trajectories and chosen sets (run 0)")
    ax.legend(fontsize=8)
    return fig


def emitter_clusters(traj: dict[str, Any], method: str) -> Any:
    """Several emitters: one run's top view, every UAV's track in grey, each step's sets coloured
    by their emitter (the clusters), each emitter's true path in its colour."""
    fig = _figure((7.5, 6))
    ax = fig.add_subplot(1, 1, 1)
    t = traj[method]
    pos = t["uav_pos"] / 1e3  # (T + 1, M, 3)
    for i in range(pos.shape[1]):
        ax.plot(pos[:, i, 0], pos[:, i, 1], color="0.8", lw=0.6)
    sel = np.asarray(t["selected"])  # (T, K, k)
    em = np.asarray(t["emitter"]) / 1e3  # (T + 1, K, 3)
    steps = np.arange(1, len(sel) + 1)
    colours = ("tab:red", "tab:blue", "tab:green", "tab:purple")
    for e in range(sel.shape[1]):
        chosen = pos[steps[:, None], sel[:, e]]  # (T, k, 3)
        c = colours[e % len(colours)]
        ax.scatter(chosen[..., 0].ravel(), chosen[..., 1].ravel(), s=3, color=c, label=f"set of emitter {e}")
        ax.plot(em[:, e, 0], em[:, e, 1], color=c, lw=2)
        ax.scatter(em[-1, e, 0], em[-1, e, 1], marker="*", s=120, color=c)
    ax.set_xlabel("x (km)")
    ax.set_ylabel("y (km)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{method}: the sets by emitter (run 0; lines: the emitters' paths)")
    ax.legend(fontsize=8)
    return fig


def emitter_episode_gif(traj: dict[str, Any], path: Any, fps: float = 4.0, title: str = "") -> Any:
    """Several emitters: one recorded episode (:func:`baselines.emitters.fly_emitters` with
    ``record``) as an animated GIF, one frame per step: the UAVs' tracks so far in grey, each
    emitter's set coloured as its emitter and joined to its true position, the emitters' paths so
    far. Written by :func:`tdoa_env.envs.save_gif` (atomically). Returns the path."""
    from tdoa_env.envs import save_gif

    pos = np.asarray(traj["uav_pos"]) / 1e3  # (T + 1, M, 3)
    em = np.asarray(traj["emitter"]) / 1e3  # (T + 1, K, 3)
    sel = np.asarray(traj["selected"])  # (T, K, k)
    colours = ("tab:red", "tab:blue", "tab:green", "tab:purple")
    lo = np.minimum(pos[..., :2].min((0, 1)), em[..., :2].min((0, 1))) - 10
    hi = np.maximum(pos[..., :2].max((0, 1)), em[..., :2].max((0, 1))) + 10
    frames = []
    for t in range(1, len(pos)):
        fig = _figure((6.4, 5.2))
        ax = fig.add_subplot(1, 1, 1)
        for i in range(pos.shape[1]):
            ax.plot(pos[: t + 1, i, 0], pos[: t + 1, i, 1], color="0.8", lw=0.6)
        ax.scatter(pos[t, :, 0], pos[t, :, 1], s=8, color="0.5")
        for e in range(sel.shape[1]):
            c = colours[e % len(colours)]
            members = pos[t, sel[t - 1, e]]
            ax.scatter(members[:, 0], members[:, 1], s=30, color=c)
            for p in members:
                ax.plot([p[0], em[t, e, 0]], [p[1], em[t, e, 1]], color=c, lw=0.4, alpha=0.5)
            ax.plot(em[: t + 1, e, 0], em[: t + 1, e, 1], color=c, lw=1.5)
            ax.scatter(em[t, e, 0], em[t, e, 1], marker="*", s=120, color=c, label=f"emitter {e} and its set")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x (km)")
        ax.set_ylabel("y (km)")
        ax.set_title(f"{title} step {t}")
        ax.legend(loc="upper right", fontsize=7)
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    return save_gif(frames, path, fps)


def decision_time(results: dict[str, Any]) -> Any:
    fig = _figure((7, 4))
    ax = fig.add_subplot(1, 1, 1)
    names = [n for n, e in results["methods"].items() if e["median_decision_s"] is not None]
    vals = [max(results["methods"][n]["median_decision_s"], 1e-7) for n in names]
    ax.bar(names, vals, color="tab:blue")
    ax.set_yscale("log")
    ax.set_ylabel("median decision time per step (s)")
    ax.tick_params(axis="x", rotation=30)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    return fig


def formations(spacing: float = 40e3, altitude: float = 5e3) -> dict[str, np.ndarray]:
    """Four-UAV formations whose closest pair is ``spacing`` apart, at ``altitude``, (4, 3) m."""
    s = spacing
    a = s / np.sqrt(2)
    ang = np.deg2rad([90, 210, 330])
    flat = {
        "linear": np.array([[-1.5 * s, 0], [-0.5 * s, 0], [0.5 * s, 0], [1.5 * s, 0]]),
        "Y": np.vstack([[0, 0], s * np.c_[np.cos(ang), np.sin(ang)]]),
        "T": np.array([[-s, 0], [0, 0], [s, 0], [0, -s]]),
        "cross": np.array([[a, 0], [0, a], [-a, 0], [0, -a]]),
    }
    return {k: np.c_[v, np.full(4, altitude)] for k, v in flat.items()}


def gdop_maps(cfg: ScenarioConfig, extent: float = 150e3, n: int = 121) -> Any:
    fig = _figure((11, 9))
    xs = np.linspace(-extent, extent, n)
    gx, gy = np.meshgrid(xs, xs)
    ground = np.stack([gx, gy, np.zeros_like(gx)], -1)
    for i, (name, s) in enumerate(formations().items()):
        ax = fig.add_subplot(2, 2, i + 1)
        g = gdop(np.broadcast_to(s, ground.shape[:2] + (4, 3)), ground, cfg.sigma_toa, cfg.sigma_pos,
                 cfg.sigma_altitude) / 1e3
        im = ax.pcolormesh(xs / 1e3, xs / 1e3, np.log10(np.clip(g, 1e-3, 1e3)), shading="auto", cmap="viridis",
                           vmin=-1, vmax=2)
        ax.scatter(s[:, 0] / 1e3, s[:, 1] / 1e3, color="r", s=20)
        ax.set_title(f"{name} formation")
        ax.set_aspect("equal")
        ax.set_xlabel("x (km)")
        ax.set_ylabel("y (km)")
        fig.colorbar(im, ax=ax, label="log10 GDOP (km)")
    fig.suptitle(f"GDOP on the ground, UAVs at 5 km, 40 km spacing, sigma_toa {cfg.sigma_toa:g} m")
    return fig


def figure_builders(results: dict[str, Any], traj: dict[str, Any], cfg: ScenarioConfig
                    ) -> dict[str, Callable[[], Any]]:
    """The comparison's figures as file name -> a function that draws it (each figure is drawn
    when its file is written, :func:`baselines.report.write_outputs`): the four above, and the
    trajectories' when ``traj`` holds a run."""
    builders: dict[str, Callable[[], Any]] = {
        "fig11_error_per_step.png": lambda: error_per_step(results),
        "fig11h_horizontal_error_per_step.png": lambda: error_per_step(results, "per_step_h_error_m",
                                                                       "horizontal fix error"),
        "fig14_decision_time.png": lambda: decision_time(results), "fig2_gdop_maps.png": lambda: gdop_maps(cfg)}
    if traj:
        method = "screening" if "screening" in traj else next(iter(traj))
        several = np.ndim(traj[method]["selected"]) == 3  # (T, K, k): several emitters
        builders["fig6_trajectories.png"] = functools.partial(emitter_clusters if several else trajectories, traj,
                                                              method)
    return builders

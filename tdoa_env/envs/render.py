"""Matplotlib rendering of the swarm (imported only when rendering) and an episode-to-GIF helper.

Left: top view (km) with every UAV's track, the localisation set highlighted (reference
ringed), the true emitter path, the fixes and the tracker estimate. Right: altitude (km) of each
UAV against its horizontal distance to the emitter estimate. The title gives the step, GDOP and
the fix error.
"""

from __future__ import annotations

import numbers
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core import ScenarioConfig, StepOutput, SwarmState

PLOTS_INSTALL = "pip install 'tdoa-swarm[plots]'"
"""The install line that brings matplotlib (the ``plots`` extra; ``rl`` and ``dev`` have it too)."""


def has_matplotlib() -> bool:
    """Whether matplotlib can be imported: the core install runs without it (no plots, no
    rendering, no GIFs)."""
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def require_matplotlib(what: str) -> None:
    """``ImportError`` naming ``what`` and the extra to install when matplotlib is missing."""
    if not has_matplotlib():
        raise ImportError(f"{what} needs matplotlib, which the core install leaves out: {PLOTS_INSTALL}")


class SwarmRenderer:
    """Draws frames of one episode. ``human=True`` opens a window (interactive backend)."""

    def __init__(
        self, cfg: ScenarioConfig, human: bool = False, size: tuple[float, float] = (10.0, 4.5), dpi: int = 80
    ) -> None:
        require_matplotlib("rendering")
        from matplotlib.figure import Figure

        self.cfg = cfg
        self.human = human
        self._plt: Any = None
        if human:
            import matplotlib.pyplot as plt

            plt.ion()
            self.fig = plt.figure(figsize=size, dpi=dpi)
            self._plt = plt
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            self.fig = Figure(figsize=size, dpi=dpi)
            FigureCanvasAgg(self.fig)
            self._plt = None
        self.ax_top, self.ax_alt = self.fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.4, 1.0]})

    def draw(self, history: Sequence[dict[str, Any]], last: StepOutput | None, index: int = 0) -> np.ndarray:
        """Draw the episode so far and return the frame as an (H, W, 3) uint8 array."""
        ax, az = self.ax_top, self.ax_alt
        ax.clear()
        az.clear()
        if history:
            cur = history[-1]
            path = np.array([h["uav_pos"] for h in history]) / 1e3  # (T, M, 3)
            for i in range(path.shape[1]):
                ax.plot(path[:, i, 0], path[:, i, 1], color="0.75", lw=0.7)
            em = np.array([h["emitter"] for h in history]) / 1e3
            ax.plot(em[:, 0], em[:, 1], color="k", lw=1.0, label="emitter (truth)")
            fixes = np.array([h["fix"] for h in history]) / 1e3
            ok = np.isfinite(fixes).all(-1)
            ax.scatter(fixes[ok, 0], fixes[ok, 1], s=6, color="tab:orange", label="fixes")
            trk = np.array([h["track"] for h in history]) / 1e3
            ax.plot(trk[:, 0], trk[:, 1], color="tab:green", lw=1.2, label="track")
            p = cur["uav_pos"] / 1e3
            sel = cur["selected"]
            ax.scatter(p[:, 0], p[:, 1], s=14, color="tab:blue", label="UAVs")
            ax.scatter(p[sel, 0], p[sel, 1], s=40, color="tab:red", label="localisation set")
            sup = cur.get("support", np.zeros(0, dtype=int))
            if (sup >= 0).any():  # the support receivers of a set size chosen per step
                ax.scatter(p[sup[sup >= 0], 0], p[sup[sup >= 0], 1], s=40, color="tab:purple", label="support")
            ax.scatter(p[sel[:1], 0], p[sel[:1], 1], s=120, facecolors="none", edgecolors="tab:red")
            ax.scatter(*cur["emitter"][:2] / 1e3, marker="*", s=150, color="k")
            ax.set_xlabel("x (km)")
            ax.set_ylabel("y (km)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.legend(loc="upper left", fontsize=7)
            horiz = np.hypot(*(cur["uav_pos"][:, :2] - cur["track"][:2]).T) / 1e3
            az.scatter(horiz, p[:, 2], s=14, color="tab:blue")
            az.scatter(horiz[sel], p[sel, 2], s=40, color="tab:red")
            az.axhline(self.cfg.z_min / 1e3, color="0.6", ls=":")
            az.axhline(self.cfg.z_max / 1e3, color="0.6", ls=":")
            az.set_xlabel("distance to estimate (km)")
            az.set_ylabel("altitude (km)")
            g = float(last.gdop[index]) if last is not None else float("nan")
            e = float(last.fix_error[index]) if last is not None else float("nan")
            self.fig.suptitle(f"step {cur['step']}   GDOP {g / 1e3:.2f} km   fix error {e / 1e3:.2f} km")
        self.fig.tight_layout()
        self.fig.canvas.draw()
        frame = np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()  # type: ignore[attr-defined]
        if self.human and self._plt is not None:
            self._plt.pause(0.001)
        return frame

    def close(self) -> None:
        if self._plt is not None:
            self._plt.close(self.fig)


def check_gif_target(path: str | Path, fps: float) -> tuple[Path, float]:
    """Check a GIF's path and frame rate before any work: ``fps`` a real number (Python's or
    numpy's, not a bool) in [0.1, 50]; ``path``'s folder an existing directory and ``path`` not
    a directory. Returns ``(Path(path), float(fps))``; ``ValueError`` naming the argument
    otherwise (``ImportError`` without matplotlib, whose Pillow writes the GIF)."""
    require_matplotlib("writing a GIF")
    if isinstance(fps, (bool, np.bool_)) or not isinstance(fps, numbers.Real) or not 0.1 <= float(fps) <= 50.0:
        raise ValueError(f"fps must be a number in [0.1, 50] (GIF frame delays are whole 10 ms, viewers slow "
                         f"anything under 20 ms), got {fps!r}")
    if not isinstance(path, (str, os.PathLike)) or not str(path):
        raise ValueError(f"path must be a file path, got {path!r}")
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"path {str(target)!r}: its folder {str(folder)!r} does not exist (make it first)")
    if target.is_dir():
        raise ValueError(f"path {str(target)!r} is a directory, not a GIF file")
    return target, float(fps)


def save_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float = 4.0) -> Path:
    """Write (H, W, 3) uint8 frames to an animated GIF at ``fps`` frames per second (Pillow, a
    matplotlib dependency), looping. The file is written under a temporary name beside ``path``
    and renamed into place: an interrupted call leaves the old file or the new one, never half
    a GIF. Returns ``path``."""
    from PIL import Image

    path, fps = check_gif_target(path, fps)
    if not frames:
        raise ValueError("no frames to write")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    try:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def record_episode_gif(
    env: Any,
    policy: Any,
    path: str | Path,
    seed: int | None = None,
    max_steps: int | None = None,
    fps: float = 4.0,
) -> Path:
    """Fly one episode of an env made with ``render_mode="rgb_array"`` and write it as a GIF.

    Args:
        env: a :class:`~tdoa_env.envs.swarm_env.TdoaSwarmEnv` (or ``gymnasium.make`` of an id:
            its wrappers are kept) with ``render_mode="rgb_array"``.
        policy: ``policy(obs, info) -> action``, or an object with the harness's policy
            interface (``reset(cfg, table, rng)`` and ``act(view) -> (1, M, width)``, as
            ``baselines.harness.make_policy`` gives): it is reset after the env, with a
            generator seeded from ``(seed, 1)`` as the harness does, and acts on what the swarm
            knows (``env.unwrapped.swarm_view()``); its ``selection`` must be the env's
            (``ValueError`` otherwise: a ``fixed`` or ``screening`` policy needs the env made
            with ``selection="fixed"`` or ``"action"``, as the harness makes it).
        path: the GIF file. seed: the episode's env seed. max_steps: stop after this many
            steps (None: at the episode's end). fps: frames per second, in [0.1, 50] (the
            env's ``render_fps``, 4, by default).

    Returns the path. One frame per step plus the start: 101 frames of 800 x 360 pixels for
    the paper's mission.
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("record_episode_gif needs an env made with render_mode='rgb_array'")
    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1):
        raise ValueError(f"max_steps must be an int >= 1 or None, got {max_steps!r}")
    harness_policy = callable(getattr(policy, "act", None)) and callable(getattr(policy, "reset", None))
    if not harness_policy and not callable(policy):
        raise ValueError("policy must be a callable (obs, info) -> action or have reset() and act(view)")
    path, fps = check_gif_target(path, fps)
    base = env.unwrapped
    wanted = getattr(policy, "selection", None) if harness_policy else None
    if wanted is not None and wanted != getattr(base, "selection", wanted):
        raise ValueError(f"the policy chooses its set with selection={wanted!r}, the env with "
                         f"selection={base.selection!r}: make the env with selection={wanted!r} (the harness does)")
    obs, info = env.reset(seed=seed)
    if harness_policy:
        policy.reset(base.config, base.subset_table, np.random.default_rng([0 if seed is None else seed, 1]))
        act: Callable[[Any, Any], Any] = lambda o, i: policy.act(base.swarm_view())[0]  # noqa: E731
    else:
        act = policy
    frames = [env.render()]
    steps = 0
    while max_steps is None or steps < max_steps:
        obs, _, terminated, truncated, info = env.step(act(obs, info))
        frames.append(env.render())
        steps += 1
        if terminated or truncated:
            break
    return save_gif(frames, path, fps)


def snapshot(state: SwarmState, b: int = 0) -> dict[str, Any]:
    """Copies of what the renderer draws of episode b at this step."""
    return {"uav_pos": state.uav_pos[b].copy(), "emitter": state.emitter_pos[b].copy(), "fix": state.fix[b].copy(),
            "track": state.track_mean[b, :3].copy(), "selected": state.selected[b].copy(),
            "support": state.support[b].copy(), "step": int(state.step[b])}


class Recorder:
    """An episode's history for rendering and the lazily built matplotlib renderer (shared by the
    single and PettingZoo envs; nothing is kept without a render mode)."""

    def __init__(self, cfg: ScenarioConfig, render_mode: str | None) -> None:
        self.cfg = cfg
        self.render_mode = render_mode
        self.history: list[dict[str, Any]] = []
        self._renderer: Any = None

    def clear(self, cfg: ScenarioConfig | None = None) -> None:
        """Forget the history; with ``cfg`` (a new episode's scenario, drawn from a distribution)
        the renderer draws that scenario's limits from now on."""
        self.history = []
        if cfg is not None and cfg != self.cfg:
            self.cfg = cfg
            if self._renderer is not None:
                self._renderer.cfg = cfg

    def record(self, state: SwarmState | None) -> None:
        if self.render_mode is not None and state is not None:
            self.history.append(snapshot(state))

    def render(self, last: StepOutput | None) -> np.ndarray | None:
        """The frame for ``rgb_array``; draws the window and returns None for ``human``."""
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = SwarmRenderer(self.cfg, human=self.render_mode == "human")
        frame = self._renderer.draw(self.history, last)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

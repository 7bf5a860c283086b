"""best_subsets (M = 20, all 4845 sets) against a straightforward batched np.linalg.inv GDOP, and
without a table (the cached one) against with one.

Run: ``python benchmarks/bench_core.py``. Both are timed in this process on the same inputs, and
their results are checked to agree before any time is printed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import median_time  # noqa: E402

from tdoa_env import ScenarioConfig, best_subsets, combinations_index  # noqa: E402


def naive_best(positions: np.ndarray, emitter: np.ndarray, subsets: np.ndarray, sigma: float) -> tuple[int, float]:
    """Textbook form: gather each set, build G = sum (u - ubar)(u - ubar)^T, invert, trace."""
    d = emitter - positions[subsets]  # (C, 4, 3)
    u = d / np.linalg.norm(d, axis=-1, keepdims=True)
    c = u - u.mean(axis=1, keepdims=True)
    g = np.einsum("cni,cnj->cij", c, c)
    vals = sigma * np.sqrt(np.trace(np.linalg.inv(g), axis1=-2, axis2=-1))
    i = int(np.argmin(vals))
    return i, float(vals[i])


def main() -> None:
    cfg = ScenarioConfig()
    rng = np.random.default_rng(0)
    x0, x1, y0, y1 = cfg.start_area
    m = cfg.n_uavs
    pos = np.c_[rng.uniform(x0, x1, m), rng.uniform(y0, y1, m), rng.uniform(cfg.z_min, cfg.z_max, m)]
    emitter = np.asarray(cfg.emitter_waypoints[0])
    table = combinations_index(m, cfg.n_select)
    sigma = cfg.sigma_eff

    idx, val = best_subsets(pos, emitter, sigma_toa=cfg.sigma_toa, sigma_pos=cfg.sigma_pos, subsets=table)
    i, v = naive_best(pos, emitter, table.indices, sigma)
    if tuple(idx[0]) != tuple(table.indices[i]) or abs(val[0] - v) > 1e-9 * v:
        raise SystemExit("best_subsets and the naive form disagree")

    t_fast = median_time(lambda: best_subsets(pos, emitter, sigma_toa=cfg.sigma_toa, sigma_pos=cfg.sigma_pos,
                                              subsets=table), repeats=500)
    t_table = median_time(lambda: best_subsets(pos, emitter, sigma_toa=cfg.sigma_toa, sigma_pos=cfg.sigma_pos),
                          repeats=500)
    t_naive = median_time(lambda: naive_best(pos, emitter, table.indices, sigma), repeats=200)
    batch = 64
    pb = np.broadcast_to(pos, (batch, m, 3)).copy()
    eb = np.broadcast_to(emitter, (batch, 3)).copy()
    t_batch = median_time(lambda: best_subsets(pb, eb, sigma_toa=cfg.sigma_toa, sigma_pos=cfg.sigma_pos,
                                               subsets=table), repeats=30)

    print(f"best_subsets, M = {m}, k = {cfg.n_select}: {len(table)} sets (median of repeated calls)")
    print(f"  naive np.linalg.inv           {t_naive * 1e3:8.3f} ms")
    print(f"  best_subsets (table passed)   {t_fast * 1e3:8.3f} ms   {t_naive / t_fast:6.1f}x faster")
    print(f"  best_subsets (no table: cache) {t_table * 1e3:7.3f} ms   {t_naive / t_table:6.1f}x faster;"
          f" {t_table / t_fast:.2f}x the time with the table passed")
    print(f"  best_subsets, batch of {batch}     {t_batch * 1e3:8.3f} ms   {t_batch / batch * 1e3:.3f} ms per swarm")


if __name__ == "__main__":
    main()

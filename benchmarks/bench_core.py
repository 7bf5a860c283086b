"""The exhaustive localisation-set ranking, best_subsets (M = 20, all 4,845 sets of 4), against
two baselines timed in this process on the same inputs:

- the numpy form it replaced (commit 0280721): the per-receiver terms summed over every set by one
  (10 B, M) x (M, C) product with the 0/1 set indicator matrix, closed-form 3x3 trace of the
  inverse, argmin; it needs the C(M, k) table in memory;
- a textbook form: gather each set, build G, ``np.linalg.inv``, trace.

Then the kernel's pruning (``prune=True``, the default: exact bounds skip the sets that cannot
rank among the best) against the full enumeration (``prune=False``) on the swarms that the paper's
env and three tasks it was not tuned on fly through (:data:`PRUNING_TASKS`; random actions, 4
episodes each, the ranking at the track's prediction with each receiver's timing std, as the
step ranks), at k = 4 (top 1 and 8) and k = 5.

Run: ``python benchmarks/bench_core.py``. Results are checked to agree before any time is printed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _timing import median_time  # noqa: E402

from tdoa_env import ScenarioConfig, best_subsets, combinations_index, unchecked_best_subsets  # noqa: E402


def naive_best(positions: np.ndarray, emitter: np.ndarray, subsets: np.ndarray, sigma: float) -> tuple[int, float]:
    """Textbook form: gather each set, build G = sum (u - ubar)(u - ubar)^T, invert, trace."""
    d = emitter - positions[subsets]  # (C, 4, 3)
    u = d / np.linalg.norm(d, axis=-1, keepdims=True)
    c = u - u.mean(axis=1, keepdims=True)
    g = np.einsum("cni,cnj->cij", c, c)
    vals = sigma * np.sqrt(np.trace(np.linalg.inv(g), axis1=-2, axis2=-1))
    i = int(np.argmin(vals))
    return i, float(vals[i])


def numpy_dense_best(positions: np.ndarray, emitter: np.ndarray, indicator: np.ndarray) -> np.ndarray:
    """The numpy ranking of commit 0280721 (its _dense_best and _subset_gdop, equal weights, as they
    were): (B,) index of the best set of each swarm (B, M, 3). Swarms go one by one (its chunk
    size at M = 20 kept the (19, swarms, C) buffer within 1 MiB: one swarm), each with one
    (10, M) x (M, C) product for the per-set sums and in-place closed-form arithmetic."""
    d = emitter[:, None, :] - positions
    u = d / np.sqrt((d * d).sum(-1))[..., None]
    w = np.ones(u.shape[:-1])
    wu = w[..., None] * u
    feats = np.stack([w, wu[..., 0], wu[..., 1], wu[..., 2], wu[..., 0] * u[..., 0], wu[..., 1] * u[..., 1],
                      wu[..., 2] * u[..., 2], wu[..., 0] * u[..., 1], wu[..., 0] * u[..., 2], wu[..., 1] * u[..., 2]],
                     axis=1)  # (B, 10, M)
    n_sets = indicator.shape[1]
    out = np.empty(len(feats), dtype=np.intp)
    for i, ft in enumerate(feats):
        buf = np.empty((19, n_sets))
        np.matmul(ft, indicator, out=buf[:10])
        sw, sx, sy, sz, gxx, gyy, gzz, gxy, gxz, gyz = buf[:10]
        mx, my, mz, tmp, axx, ayy, azz, axy, axz = buf[10:]
        np.divide(1.0, sw, out=sw)
        np.multiply(sx, sw, out=mx)
        np.multiply(sy, sw, out=my)
        np.multiply(sz, sw, out=mz)
        for g, a, mm in ((gxx, sx, mx), (gyy, sy, my), (gzz, sz, mz), (gxy, sx, my), (gxz, sx, mz), (gyz, sy, mz)):
            np.multiply(a, mm, out=tmp)
            g -= tmp
        for o, a, b, c, e in ((axx, gyy, gzz, gyz, gyz), (ayy, gxx, gzz, gxz, gxz), (azz, gxx, gyy, gxy, gxy),
                              (axy, gxz, gyz, gxy, gzz), (axz, gxy, gyz, gxz, gyy)):
            np.multiply(a, b, out=o)
            np.multiply(c, e, out=tmp)
            o -= tmp
        det = mx
        np.multiply(gxx, axx, out=det)
        np.multiply(gxy, axy, out=tmp)
        det += tmp
        np.multiply(gxz, axz, out=tmp)
        det += tmp
        trace = my
        np.add(gxx, gyy, out=trace)
        trace += gzz
        trace *= 1.0 / 3.0
        degenerate = ~(det > (trace * 1e-12 + 1e-14) * trace * trace)
        vals = tmp
        np.add(axx, ayy, out=vals)
        vals += azz
        vals /= det
        np.maximum(vals, 0.0, out=vals)
        vals[degenerate] = np.inf
        out[i] = np.argmin(vals)
    return out


def main() -> None:
    cfg = ScenarioConfig()
    rng = np.random.default_rng(0)
    x0, x1, y0, y1 = cfg.start_area
    m = cfg.n_uavs
    batch = 64
    pb = np.stack([np.c_[rng.uniform(x0, x1, m), rng.uniform(y0, y1, m), rng.uniform(cfg.z_min, cfg.z_max, m)]
                   for _ in range(batch)])
    eb = np.broadcast_to(np.asarray(cfg.emitter_waypoints[0]), (batch, 3)).copy()
    pos, emitter = pb[0], eb[0]
    table = combinations_index(m, cfg.n_select)
    indices, indicator = table.indices, table.indicator
    sigma = cfg.sigma_eff

    idx, val = best_subsets(pos, emitter, sigma_toa=cfg.sigma_toa, sigma_pos=cfg.sigma_pos)
    i, v = naive_best(pos, emitter, indices, sigma)
    if tuple(idx[0]) != tuple(indices[i]) or abs(val[0] - v) > 1e-9 * v:
        raise SystemExit("best_subsets and the textbook form disagree")
    ib, _ = best_subsets(pb, eb)
    if not np.array_equal(ib[:, 0], indices[numpy_dense_best(pb, eb, indicator)]):
        raise SystemExit("best_subsets and the numpy dense form disagree")

    t_new = median_time(lambda: best_subsets(pos, emitter, sigma_toa=cfg.sigma_toa, sigma_pos=cfg.sigma_pos),
                        repeats=500)
    t_dense = median_time(lambda: numpy_dense_best(pb[:1], eb[:1], indicator), repeats=500)
    t_naive = median_time(lambda: naive_best(pos, emitter, indices, sigma), repeats=100)
    t_raw = median_time(lambda: unchecked_best_subsets(pb[:1], eb[:1], 1, cfg.sigma_toa, cfg.sigma_pos, table),
                        repeats=500)
    t_new_b = median_time(lambda: best_subsets(pb, eb, sigma_toa=cfg.sigma_toa, sigma_pos=cfg.sigma_pos), repeats=50)
    t_dense_b = median_time(lambda: numpy_dense_best(pb, eb, indicator), repeats=30)

    print(f"best_subsets, M = {m}, k = {cfg.n_select}: {len(table)} sets (medians of repeated calls, this process)")
    print("                                         one swarm     per swarm in a batch of 64")
    print(f"  textbook np.linalg.inv                {t_naive * 1e3:8.3f} ms")
    print(f"  numpy dense form (0280721)            {t_dense * 1e3:8.3f} ms   {t_dense_b / batch * 1e3:8.4f} ms")
    print(f"  best_subsets (compiled kernel)        {t_new * 1e3:8.3f} ms   {t_new_b / batch * 1e3:8.4f} ms")
    print(f"  unchecked_best_subsets (the env's)    {t_raw * 1e3:8.3f} ms")
    print(f"  speed-up over the numpy dense form    {t_dense / t_new:8.1f}x     {t_dense_b / t_new_b:8.1f}x"
          f"   (unchecked, one swarm: {t_dense / t_raw:.1f}x)")
    print(f"  speed-up over the textbook form       {t_naive / t_new:8.1f}x")
    pruning()


PRUNING_TASKS = ("paper", "manoeuvring", "range-noise", "no-fly-wall")
"""The tasks whose swarms in flight the pruning table ranks: the paper's, and three it was not
tuned on (a turning emitter, range-dependent noise that weights the receivers, a no-fly wall)."""


def swarms_in_flight(name: str, episodes: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Positions (N, M, 3), predictions (N, 3) and per-receiver timing stds (N, M) of the v1 task
    ``name`` flown with random actions (seeds 0 ..), as each step ranks them; and sigma_pos."""
    import gymnasium as gym

    import tdoa_env
    from tdoa_env.core import sigma_toa_for

    env = gym.make(tdoa_env.task(name).id).unwrapped
    cfg = env.config
    pos, pred, sig = [], [], []
    for seed in range(episodes):
        env.reset(seed=seed)
        act = np.random.default_rng(seed)
        for _ in range(cfg.n_steps):
            view = env.swarm_view()
            p, x = np.asarray(view.uav_pos)[0], np.asarray(view.predicted)[0]
            pos.append(p)
            pred.append(x)
            sig.append(np.broadcast_to(sigma_toa_for(cfg, p, x, np.arange(cfg.n_uavs), np.asarray(view.step)[0]),
                                       (cfg.n_uavs,)))
            env.step(act.uniform(-1, 1, env.action_space.shape))
    return np.array(pos), np.array(pred), np.array(sig), float(cfg.sigma_pos)


def pruning() -> None:
    """The pruned kernel against the full enumeration, per swarm, on swarms in flight."""
    print("pruning: the ranking of swarms in flight (4 episodes of random actions per task), per swarm, "
          "medians of repeated calls")
    for name in PRUNING_TASKS:
        p, x, sig, sigma_pos = swarms_in_flight(name)
        for k, top in ((4, 1), (4, 8), (5, 1)):
            table = combinations_index(p.shape[1], k)

            def rank(prune: bool, top: int = top, table=table, p=p, x=x, sig=sig, sigma_pos=sigma_pos
                     ) -> tuple[np.ndarray, np.ndarray]:
                return unchecked_best_subsets(p, x, top, sig, sigma_pos, table, prune=prune)

            full, pruned = rank(False), rank(True)
            if not (np.array_equal(full[0], pruned[0]) and np.array_equal(full[1], pruned[1])):
                raise SystemExit(f"{name}: the pruned and the full enumeration disagree")
            t_full = median_time(lambda: rank(False), repeats=9) / len(p)
            t_pruned = median_time(lambda: rank(True), repeats=9) / len(p)
            print(f"  {name:12s} ({len(p)} swarms) k = {k}, top {top}: every set {t_full * 1e6:6.1f} us, "
                  f"pruned {t_pruned * 1e6:6.1f} us  ({t_full / t_pruned:.2f}x)")


if __name__ == "__main__":
    main()

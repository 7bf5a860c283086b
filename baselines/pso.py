"""Particle swarm optimisers over a box: classic global-best PSO and the paper's improved PSO.

Both minimise a *batched* objective ``fun(X) -> f`` with X of shape (N, D) and f of shape (N,)
(the pyswarms convention); non-finite objective values count as +inf. Particles stay inside the
box by reflection: a coordinate that leaves [low, high] is mirrored back in and that velocity
component changes sign (never wrapped; a particle farther out than one box width is clamped).
Randomness comes only from the ``rng`` passed in (an ``np.random.Generator`` or a seed).

Classic PSO (paper eq 37-38, Kennedy & Eberhart with inertia):
    v <- w v + c1 r1 (pbest - x) + c2 r2 (gbest - x),   x <- x + v
with the Clerc-Kennedy constriction values w = 0.7298, c1 = c2 = 1.49618 by default.

Improved PSO (paper eq 39-41), for a sequence of related problems where the K best solutions of
the previous problem (the candidate set S) are known:
 1. Z particles are drawn around each of the K candidates, uniformly within
    +-(high - low) / (2K) per dimension (eq 39): N = Z K particles;
 2. velocity (eq 40) at iteration p of at most P:
        v <- w v + (p / P) c_l r (pbest - x) + c_g r (gbest - x)
               + ((P - p) / P) sum_k c_k r_k (x_k - x)
    (the pull to the previous optima fades, the particles' own memory grows);
 3. adaptive stop (eq 41): after iteration p >= q, stop when |F(p) - F(p - q)| <= tol, F(p) the
    best value found by iteration p (the paper writes "= 0", which floating point never meets).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "OptimizeResult",
    "minimize_pso",
    "minimize_pso_batch",
    "minimize_ipso",
    "PSO_DEFAULTS",
    "PAPER_PSO",
    "PAPER_IPSO",
]

FloatArray = NDArray[np.float64]
Objective = Callable[[FloatArray], ArrayLike]

PSO_DEFAULTS: dict[str, float] = {"w": 0.7298, "c1": 1.49618, "c2": 1.49618}
"""Clerc-Kennedy constriction coefficients (the classic PSO defaults)."""

PAPER_PSO: dict[str, Any] = {"n_particles": 6000, "max_iter": 10_000, "w": 0.7298, "c1": 0.3, "c2": 0.3}
"""The paper's budget and coefficients for classic PSO (c1 = c2 = 0.3, P = 10000, 6000 particles;
the paper gives no inertia, we keep 0.7298)."""

PAPER_IPSO: dict[str, Any] = {"z_per_candidate": 1000, "max_iter": 10_000, "w": 0.7298, "c_l": 0.3, "c_g": 0.3,
                              "c_k": 0.3, "q": 200, "tol": 1e-9}
"""The paper's improved PSO: K = 6 candidates x Z = 1000 = 6000 particles, P = 10000, q = 200."""


@dataclass
class OptimizeResult:
    """Result of a PSO run (scipy.optimize style).

    Attributes:
        x: (D,) best position. fun: its objective value. nit: iterations run. nfev: objective
        evaluations (particles x (iterations + 1)). success: True when the best value is finite
        (reaching max_iter is no failure; ``message`` says which rule stopped the run).
        history: (nit + 1,) best-so-far value after the initial evaluation and every iteration.
        pbest: (N, D) particles' best positions; pbest_fun: (N,) their values (the material for a
        warm start: :meth:`best_candidates`). wall_time: seconds.
    """

    x: FloatArray
    fun: float
    nit: int
    nfev: int
    success: bool
    message: str
    history: FloatArray
    pbest: FloatArray = field(repr=False)
    pbest_fun: FloatArray = field(repr=False)
    wall_time: float = 0.0

    def best_candidates(self, k: int, min_distance: float = 0.0) -> FloatArray:
        """The k best distinct particle-best positions (k, D), best first: the candidate set S
        for warm-starting :func:`minimize_ipso`. Positions closer than ``min_distance`` to a
        better one are skipped; fewer than k come back when too few are distinct."""
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        order = np.argsort(self.pbest_fun, kind="stable")
        chosen: list[FloatArray] = []
        for i in order:
            if not np.isfinite(self.pbest_fun[i]):
                break
            p = self.pbest[i]
            if all(np.linalg.norm(p - c) > min_distance for c in chosen):
                chosen.append(p)
                if len(chosen) == k:
                    break
        return np.array(chosen) if chosen else self.x[None].copy()


def _check_bounds(bounds: ArrayLike) -> tuple[FloatArray, FloatArray]:
    b = np.asarray(bounds, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ValueError(f"bounds must have shape (D, 2) as [(low, high), ...], got {b.shape}")
    if not np.isfinite(b).all():
        raise ValueError("bounds must be finite")
    low, high = b[:, 0].copy(), b[:, 1].copy()
    if (low > high).any():
        bad = int(np.flatnonzero(low > high)[0])
        raise ValueError(f"bounds[{bad}] has low > high ({low[bad]} > {high[bad]})")
    return low, high


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise ValueError(f"rng must be a numpy Generator, an int seed or None, got {type(rng).__name__}")


def _evaluate(fun: Objective, x: FloatArray) -> FloatArray:
    f = np.asarray(fun(x), dtype=np.float64)
    if f.shape != (x.shape[0],):
        if f.shape == (x.shape[0], 1):
            f = f[:, 0]
        else:
            raise ValueError(f"fun must map (N, D) = {x.shape} to (N,), returned shape {f.shape}")
    return np.where(np.isfinite(f), f, np.inf)


def _reflect(x: FloatArray, v: FloatArray, low: FloatArray, high: FloatArray) -> None:
    """Mirror coordinates that left the box back inside and reverse that velocity component, in
    place. x, v: (N, D) one swarm, or (R, N, D) R swarms (low, high (R, 1, D)); a swarm is clipped
    into its box (a particle more than one box width outside) only when one of its coordinates
    left it, so every swarm of a batch gets what it gets alone (a clip at a bound of -0.0 gives
    -0.0)."""
    below = x < low
    above = x > high
    out = below | above
    left = out.any(axis=(-2, -1))
    if left.any():
        x[below] = 2 * np.broadcast_to(low, x.shape)[below] - x[below]
        x[above] = 2 * np.broadcast_to(high, x.shape)[above] - x[above]
        v[out] *= -1.0
        if left.ndim == 0:
            np.clip(x, low, high, out=x)
        else:
            x[left] = np.clip(x[left], np.broadcast_to(low, x.shape)[left], np.broadcast_to(high, x.shape)[left])


def _check_positive_int(name: str, value: Any, minimum: int = 1) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return int(value)


def _check_coefficients(**coefs: Any) -> None:
    for name, value in coefs.items():
        arr = np.asarray(value, dtype=np.float64)
        if not np.isfinite(arr).all() or (arr < 0).any():
            raise ValueError(f"{name} must be finite and >= 0, got {value!r}")


def _initial_from_x0(x0: ArrayLike | None, n: int, low: FloatArray, high: FloatArray,
                     rng: np.random.Generator) -> FloatArray:
    x = rng.uniform(low, high, (n, low.size))
    if x0 is not None:
        seeds = np.atleast_2d(np.asarray(x0, dtype=np.float64))
        if seeds.shape[1] != low.size or seeds.shape[0] > n:
            raise ValueError(f"x0 must have shape (D,) or (n <= n_particles, D) with D = {low.size}, got {seeds.shape}")
        if not np.isfinite(seeds).all():
            raise ValueError("x0 must be finite")
        x[: len(seeds)] = np.clip(seeds, low, high)
    return x


def _loop(
    fun: Objective,
    x: FloatArray,
    low: FloatArray,
    high: FloatArray,
    rng: np.random.Generator,
    max_iter: int,
    velocity: Callable[[int, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray], FloatArray],
    q: int | None,
    tol: float | None,
    callback: Callable[[OptimizeResult], Any] | None,
    t0: float,
) -> OptimizeResult:
    """The shared PSO iteration: evaluate, keep bests, update velocity and position, stop."""
    n, _ = x.shape
    span = high - low
    v = rng.uniform(-span, span, x.shape) * 0.1
    f = _evaluate(fun, x)
    pbest, pbest_f = x.copy(), f.copy()
    g = int(np.argmin(pbest_f))
    history = [float(pbest_f[g])]
    message = f"reached max_iter = {max_iter}"
    it = 0
    for it in range(1, max_iter + 1):
        v = velocity(it, v, x, pbest, pbest[g], span)
        np.clip(v, -span, span, out=v)  # velocity clamp: one box width per iteration
        x += v
        _reflect(x, v, low, high)
        f = _evaluate(fun, x)
        better = f < pbest_f
        pbest[better] = x[better]
        pbest_f[better] = f[better]
        g = int(np.argmin(pbest_f))
        history.append(float(pbest_f[g]))
        if callback is not None and callback(_result(pbest, pbest_f, g, it, n, True, "callback", history, t0)):
            message = "stopped by callback"
            break
        if q is not None and tol is not None and it >= q and abs(history[it] - history[it - q]) <= tol:
            message = f"converged: |F(p) - F(p - {q})| <= {tol:g} at p = {it}"
            break
    # Unlike scipy's differential_evolution, which reports success=False when it stops at
    # maxiter, a run that hit the iteration limit with a finite best counts as a success here:
    # the planner acts on the best found either way, and ``message`` says whether it converged.
    # Only a best of +inf is a failure.
    success = bool(np.isfinite(pbest_f[g]))
    return _result(pbest, pbest_f, g, it, n, success, message, history, t0)


def _result(pbest: FloatArray, pbest_f: FloatArray, g: int, it: int, n: int, success: bool, message: str,
            history: list[float], t0: float) -> OptimizeResult:
    return OptimizeResult(
        x=pbest[g].copy(), fun=float(pbest_f[g]), nit=it, nfev=n * (it + 1), success=success, message=message,
        history=np.array(history), pbest=pbest.copy(), pbest_fun=pbest_f.copy(), wall_time=time.perf_counter() - t0,
    )


def minimize_pso(
    fun: Objective,
    bounds: ArrayLike,
    *,
    n_particles: int = 40,
    max_iter: int = 1000,
    w: float = PSO_DEFAULTS["w"],
    c1: float = PSO_DEFAULTS["c1"],
    c2: float = PSO_DEFAULTS["c2"],
    rng: np.random.Generator | int | None = None,
    x0: ArrayLike | OptimizeResult | None = None,
    q: int | None = None,
    tol: float | None = None,
    callback: Callable[[OptimizeResult], Any] | None = None,
) -> OptimizeResult:
    """Classic global-best PSO (paper eq 37-38) on a batched objective over a box.

    Args:
        fun: ``fun(X: (N, D)) -> (N,)``; non-finite values count as +inf.
        bounds: (D, 2) ``[(low, high), ...]``; finite, low <= high.
        n_particles: N >= 1. max_iter: iteration limit (>= 1).
        w, c1, c2: inertia, cognitive and social coefficients (Clerc-Kennedy by default).
        rng: generator or seed. x0: starting point(s) (D,) or (n, D) placed among the particles
            (the rest uniform), or an earlier :class:`OptimizeResult` to warm start from (its
            particle bests seed the swarm).
        q, tol: optional stop rule |F(p) - F(p - q)| <= tol (off by default).
        callback: called with the current result each iteration; a true return stops.

    Returns:
        :class:`OptimizeResult`.
    """
    t0 = time.perf_counter()
    low, high = _check_bounds(bounds)
    n = _check_positive_int("n_particles", n_particles)
    p_max = _check_positive_int("max_iter", max_iter)
    _check_coefficients(w=w, c1=c1, c2=c2)
    q_stop = _check_stop(q, tol)
    gen = _rng(rng)
    if isinstance(x0, OptimizeResult):
        x0 = x0.best_candidates(min(n, len(x0.pbest)))
    x = _initial_from_x0(x0, n, low, high, gen)

    def velocity(it, v, x, pbest, gbest, span):
        r1 = gen.random(x.shape)
        r2 = gen.random(x.shape)
        return w * v + c1 * r1 * (pbest - x) + c2 * r2 * (gbest - x)

    return _loop(fun, x, low, high, gen, p_max, velocity, q_stop, tol, callback, t0)


BatchObjective = Callable[[FloatArray], ArrayLike]


def minimize_pso_batch(
    fun: BatchObjective,
    bounds: ArrayLike,
    *,
    n_particles: int = 40,
    max_iter: int = 1000,
    w: float = PSO_DEFAULTS["w"],
    c1: float = PSO_DEFAULTS["c1"],
    c2: float = PSO_DEFAULTS["c2"],
    rng: np.random.Generator | int | None = None,
    x0: list[ArrayLike | None] | None = None,
) -> list[OptimizeResult]:
    """R independent runs of :func:`minimize_pso` (no stop rule, no callback: ``max_iter``
    iterations each) in one loop, with one objective call per iteration for all of them.

    Args:
        fun: ``fun(X: (R, N, D)) -> (R, N)``, each run's particles scored by its own objective;
            non-finite values count as +inf.
        bounds: (R, D, 2), each run's box; or (D, 2), one box for every run (R = len(x0), or 1).
        n_particles, max_iter, w, c1, c2: as :func:`minimize_pso`, the same for every run.
        rng: generator or seed (an int seeds one generator for all R runs). Each run's draws are
            taken from it in the order R calls of :func:`minimize_pso` one after the other, on
            that one generator, would take them (all of run 0's first), so the results are
            theirs, bit for bit, when ``fun`` gives each run's rows what the run's own objective
            gives them and draws from no generator of its own (a test). Holds
            R x max_iter x 2 x N x D draws at once.
        x0: a list of R starting points, each (D,), (n <= N, D) or None (as :func:`minimize_pso`'s).

    Returns:
        The R :class:`OptimizeResult`, in run order (``wall_time``: the whole batch's).
    """
    t0 = time.perf_counter()
    b = np.asarray(bounds, dtype=np.float64)
    one_box = b.ndim == 2
    if one_box:
        b = b[None]
    if b.ndim != 3 or b.shape[0] < 1:
        raise ValueError(f"bounds must have shape (R, D, 2) or (D, 2), got {np.shape(bounds)}")
    if x0 is not None and (not isinstance(x0, (list, tuple)) or not x0):
        raise ValueError("x0 must be a list of one starting point (or None) per run, got "
                         f"{type(x0).__name__ if not isinstance(x0, (list, tuple)) else 'an empty list'}")
    n_runs = (len(x0) if x0 is not None else 1) if one_box else b.shape[0]
    if x0 is not None and len(x0) != n_runs:
        raise ValueError(f"x0 must hold one entry per run (R = {n_runs}), got {len(x0)}")
    b = np.broadcast_to(b, (n_runs,) + b.shape[1:])
    boxes = [_check_bounds(b[r]) for r in range(n_runs)]
    n = _check_positive_int("n_particles", n_particles)
    p_max = _check_positive_int("max_iter", max_iter)
    _check_coefficients(w=w, c1=c1, c2=c2)
    gen = _rng(rng)
    d = boxes[0][0].size
    low = np.stack([lo for lo, _ in boxes])[:, None, :]  # (R, 1, D)
    high = np.stack([hi for _, hi in boxes])[:, None, :]
    span = high - low
    x = np.empty((n_runs, n, d))
    v = np.empty((n_runs, n, d))
    r12 = np.empty((n_runs, p_max, 2, n, d))
    for r, (lo, hi) in enumerate(boxes):  # run r's draws, in minimize_pso's order
        x[r] = _initial_from_x0(None if x0 is None else x0[r], n, lo, hi, gen)
        v[r] = gen.uniform(-(hi - lo), hi - lo, (n, d)) * 0.1
        r12[r] = gen.random((p_max, 2, n, d))
    rows = np.arange(n_runs)

    def evaluate(x: FloatArray) -> FloatArray:
        f = np.asarray(fun(x), dtype=np.float64)
        if f.shape != (n_runs, n):
            raise ValueError(f"fun must map (R, N, D) = {x.shape} to (R, N), returned shape {f.shape}")
        return np.where(np.isfinite(f), f, np.inf)

    f = evaluate(x)
    pbest, pbest_f = x.copy(), f.copy()
    g = np.argmin(pbest_f, axis=1)
    history = [pbest_f[rows, g]]
    for it in range(1, p_max + 1):
        r1, r2 = r12[:, it - 1, 0], r12[:, it - 1, 1]
        v = w * v + c1 * r1 * (pbest - x) + c2 * r2 * (pbest[rows, g][:, None] - x)
        np.clip(v, -span, span, out=v)
        x += v
        _reflect(x, v, low, high)
        f = evaluate(x)
        better = f < pbest_f
        pbest[better] = x[better]
        pbest_f[better] = f[better]
        g = np.argmin(pbest_f, axis=1)
        history.append(pbest_f[rows, g])
    hist = np.array(history)  # (max_iter + 1, R)
    wall = time.perf_counter() - t0
    message = f"reached max_iter = {p_max}"
    return [OptimizeResult(x=pbest[r, g[r]].copy(), fun=float(pbest_f[r, g[r]]), nit=p_max, nfev=n * (p_max + 1),
                           success=bool(np.isfinite(pbest_f[r, g[r]])), message=message, history=hist[:, r].copy(),
                           pbest=pbest[r].copy(), pbest_fun=pbest_f[r].copy(), wall_time=wall)
            for r in range(n_runs)]


def _check_stop(q: int | None, tol: float | None) -> int | None:
    if (q is None) != (tol is None):
        raise ValueError("q and tol go together: give both or neither")
    if q is None:
        return None
    q = _check_positive_int("q", q)
    if tol is None or not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol must be finite and >= 0, got {tol!r}")
    return q


def minimize_ipso(
    fun: Objective,
    bounds: ArrayLike,
    *,
    candidates: ArrayLike | OptimizeResult | None = None,
    n_candidates: int = 6,
    z_per_candidate: int = 10,
    max_iter: int = 1000,
    w: float = PSO_DEFAULTS["w"],
    c_l: float = PSO_DEFAULTS["c1"],
    c_g: float = PSO_DEFAULTS["c2"],
    c_k: float | ArrayLike | None = None,
    q: int = 20,
    tol: float = 1e-9,
    schedule_iter: int | None = None,
    rng: np.random.Generator | int | None = None,
    callback: Callable[[OptimizeResult], Any] | None = None,
) -> OptimizeResult:
    """The paper's improved PSO (eq 39-41) on a batched objective over a box.

    Args:
        fun: ``fun(X: (N, D)) -> (N,)``; non-finite values count as +inf.
        bounds: (D, 2) ``[(low, high), ...]``.
        candidates: the K previous optima (K, D) (the candidate set S), or an earlier
            :class:`OptimizeResult` (warm start: its ``n_candidates`` best distinct particle
            bests). ``None`` is a cold start (the first problem of a sequence): Z K particles
            uniform in the box and no candidate term (random stand-ins for S act as fixed
            springs and stall the swarm); the time-weighted own-best term of eq 40 remains.
        n_candidates: K when ``candidates`` is a result or None.
        z_per_candidate: Z particles around each candidate (N = Z K).
        max_iter: P, the iteration limit that also scales the time weights of eq 40.
        w, c_l, c_g: inertia, own-best and global-best coefficients.
        c_k: pull towards each candidate, scalar or (K,); default 1 / K (a total pull of 1 split
            over the candidates: K near-identical candidates at 0.5 each outweigh the rest of
            eq 40, the swarm settles between the old and the new optimum and eq 41 stops it).
        q, tol: adaptive stop |F(p) - F(p - q)| <= tol (eq 41).
        schedule_iter: the P of eq 40's time weights p / P and (P - p) / P (clipped to [0, 1]);
            default ``max_iter`` as in the paper. The candidates are fixed attractors: while
            their weight is large the swarm collapses between them and gbest, gbest stalls and
            eq 41 stops the run before the pull has faded; a schedule of a few q lets it fade
            in time (``benchmarks/bench_pso.py`` measures both).
        rng: generator or seed. callback: as in :func:`minimize_pso`.

    Returns:
        :class:`OptimizeResult`.
    """
    t0 = time.perf_counter()
    low, high = _check_bounds(bounds)
    z = _check_positive_int("z_per_candidate", z_per_candidate)
    p_max = _check_positive_int("max_iter", max_iter)
    p_sched = p_max if schedule_iter is None else _check_positive_int("schedule_iter", schedule_iter)
    q_stop = _check_stop(q, tol)
    gen = _rng(rng)
    if isinstance(candidates, OptimizeResult):
        cand = candidates.best_candidates(_check_positive_int("n_candidates", n_candidates))
    elif candidates is None:
        cand = None
    else:
        cand = np.atleast_2d(np.asarray(candidates, dtype=np.float64))
        if cand.shape[1] != low.size or cand.shape[0] < 1:
            raise ValueError(f"candidates must have shape (K, D) with D = {low.size}, got {cand.shape}")
        if not np.isfinite(cand).all():
            raise ValueError("candidates must be finite")
        cand = np.clip(cand, low, high)
    if cand is None:  # cold start: uniform particles, no previous optima to pull towards
        k = _check_positive_int("n_candidates", n_candidates)
        _check_coefficients(w=w, c_l=c_l, c_g=c_g, c_k=0.0 if c_k is None else c_k)
        x = gen.uniform(low, high, (k * z, low.size))

        def cold_velocity(it, v, x, pbest, gbest, span):
            frac = min(1.0, it / p_sched)
            r_l = gen.random(x.shape)
            r_g = gen.random(x.shape)
            return w * v + frac * c_l * r_l * (pbest - x) + c_g * r_g * (gbest - x)

        return _loop(fun, x, low, high, gen, p_max, cold_velocity, q_stop, tol, callback, t0)
    k = cand.shape[0]
    if c_k is None:
        c_k = 1.0 / k
    ck = np.broadcast_to(np.asarray(c_k, dtype=np.float64), (k,)).copy() if np.ndim(c_k) == 0 else np.asarray(
        c_k, dtype=np.float64)
    if ck.shape != (k,):
        raise ValueError(f"c_k must be a scalar or have shape ({k},), got {np.shape(c_k)}")
    _check_coefficients(w=w, c_l=c_l, c_g=c_g, c_k=ck)
    # eq 39: Z particles uniformly within +-(high - low) / (2K) of each candidate.
    half = (high - low) / (2 * k)
    x = (cand[:, None, :] + gen.uniform(-1.0, 1.0, (k, z, low.size)) * half).reshape(k * z, low.size)
    np.clip(x, low, high, out=x)

    def velocity(it, v, x, pbest, gbest, span):
        frac = min(1.0, it / p_sched)
        r_l = gen.random(x.shape)
        r_g = gen.random(x.shape)
        r_k = gen.random((k,) + x.shape)
        guide = np.einsum("k,knd->nd", ck, r_k * (cand[:, None, :] - x[None]))
        return w * v + frac * c_l * r_l * (pbest - x) + c_g * r_g * (gbest - x) + (1.0 - frac) * guide

    return _loop(fun, x, low, high, gen, p_max, velocity, q_stop, tol, callback, t0)

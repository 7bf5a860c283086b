import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.pso import PAPER_IPSO, PAPER_PSO, OptimizeResult, minimize_ipso, minimize_pso, minimize_pso_batch


def sphere(x):
    return (x**2).sum(1)


def rosenbrock(x):
    return (100 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1 - x[:, :-1]) ** 2).sum(1)


BOX = [(-5.0, 5.0)] * 10


@pytest.mark.parametrize("seed", [0, 1])
def test_both_reach_the_sphere_optimum(seed):
    r = minimize_pso(sphere, BOX, n_particles=30, max_iter=800, rng=seed)
    assert r.fun < 1e-10 and np.abs(r.x).max() < 1e-4 and r.success
    r = minimize_ipso(sphere, BOX, n_candidates=3, z_per_candidate=10, max_iter=800, q=100, tol=1e-14, rng=seed)
    assert r.fun < 1e-10 and np.abs(r.x).max() < 1e-4


@pytest.mark.parametrize("seed", [0, 2])
def test_both_reach_the_rosenbrock_optimum(seed):
    r = minimize_pso(rosenbrock, BOX, n_particles=40, max_iter=3000, rng=seed)
    assert r.fun < 0.05 and np.abs(r.x - 1).max() < 0.3  # Rosenbrock's flat valley: f small before x
    r = minimize_ipso(rosenbrock, BOX, n_candidates=4, z_per_candidate=10, max_iter=3000, q=200, tol=1e-12, rng=seed)
    assert r.fun < 0.05 and np.abs(r.x - 1).max() < 0.3  # Rosenbrock's flat valley: f small before x


def test_same_seed_same_result_and_other_seed_differs():
    a = minimize_ipso(rosenbrock, BOX, max_iter=200, rng=5)
    b = minimize_ipso(rosenbrock, BOX, max_iter=200, rng=5)
    c = minimize_ipso(rosenbrock, BOX, max_iter=200, rng=6)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.history, b.history)
    assert a.fun != c.fun
    p = minimize_pso(rosenbrock, BOX, max_iter=200, rng=np.random.default_rng(3))
    q = minimize_pso(rosenbrock, BOX, max_iter=200, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(p.history, q.history)


def test_stop_rule_ends_early_on_a_flat_objective():
    r = minimize_ipso(lambda x: np.zeros(len(x)), BOX, max_iter=1000, q=20, tol=1e-12, rng=0)
    assert r.nit == 20 and "converged" in r.message
    r = minimize_pso(lambda x: np.ones(len(x)), BOX, max_iter=1000, q=20, tol=0.0, rng=0)
    assert r.nit == 20


def test_stop_rule_never_ends_a_still_improving_run():
    calls = {"n": 0}

    def improving(x):  # every evaluation is better than all before it
        calls["n"] += 1
        return np.full(len(x), -float(calls["n"]))

    r = minimize_ipso(improving, BOX, max_iter=300, q=10, tol=0.5, rng=0)
    assert r.nit == 300 and "max_iter" in r.message
    assert np.all(np.diff(r.history) < 0)


def test_particles_never_leave_the_box():
    low = np.array([0.0, -1.0, 10.0])
    high = np.array([1.0, 1.0, 10.5])
    seen = []

    def record(x):
        seen.append(x.copy())
        return ((x - np.array([5.0, 5.0, 20.0])) ** 2).sum(1)  # optimum outside: pushes to the walls

    bounds = np.stack([low, high], 1)
    minimize_pso(record, bounds, n_particles=20, max_iter=200, rng=0, w=1.2, c1=2.5, c2=2.5)
    minimize_ipso(record, bounds, candidates=[[1, 1, 10.5]], z_per_candidate=20, max_iter=200, rng=0)
    allx = np.concatenate(seen)
    assert (allx >= low).all() and (allx <= high).all()


def test_non_finite_objective_values_count_as_inf():
    def f(x):
        out = sphere(x)
        out[x[:, 0] > 0] = np.nan
        return out

    r = minimize_pso(f, BOX, max_iter=200, rng=0)
    assert np.isfinite(r.fun) and r.x[0] <= 0


def test_warm_start_from_an_earlier_result():
    first = minimize_pso(sphere, BOX, n_particles=30, max_iter=300, rng=0)
    cands = first.best_candidates(4)
    assert cands.shape == (4, 10) and sphere(cands[:1])[0] == pytest.approx(first.fun)
    kw = dict(n_candidates=4, z_per_candidate=8, max_iter=2000, q=30, tol=1e-10, schedule_iter=120, rng=1)
    warm = minimize_ipso(lambda x: sphere(x - 0.01), BOX, candidates=first, **kw)
    cold = minimize_ipso(lambda x: sphere(x - 0.01), BOX, **kw)
    assert warm.fun < 1e-8 and cold.fun < 1e-8
    assert warm.history[0] < 0.1 * cold.history[0]  # it starts around the old optimum
    again = minimize_pso(sphere, BOX, n_particles=30, max_iter=5, x0=first, rng=2)
    assert again.history[0] <= first.fun + 1e-12


def test_presets_are_the_papers():
    assert PAPER_PSO["n_particles"] == 6000 and PAPER_PSO["max_iter"] == 10_000
    assert PAPER_PSO["c1"] == PAPER_PSO["c2"] == 0.3
    assert PAPER_IPSO["q"] == 200 and PAPER_IPSO["z_per_candidate"] * 6 == 6000
    r = minimize_ipso(sphere, BOX, candidates=np.zeros((6, 10)), **{**PAPER_IPSO, "z_per_candidate": 5,
                                                                     "max_iter": 300})
    assert isinstance(r, OptimizeResult)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: minimize_pso(sphere, [(1.0, 0.0)]), "low > high"),
        (lambda: minimize_pso(sphere, [(0.0, np.inf)]), "finite"),
        (lambda: minimize_pso(sphere, [0.0, 1.0]), "shape"),
        (lambda: minimize_pso(sphere, BOX, n_particles=0), "n_particles"),
        (lambda: minimize_pso(sphere, BOX, max_iter=0), "max_iter"),
        (lambda: minimize_pso(lambda x: np.zeros((len(x), 2)), BOX), "fun must map"),
        (lambda: minimize_pso(lambda x: 1.0, BOX), "fun must map"),
        (lambda: minimize_pso(sphere, BOX, w=-1), "w must"),
        (lambda: minimize_pso(sphere, BOX, q=5), "q and tol"),
        (lambda: minimize_pso(sphere, BOX, x0=np.zeros(3)), "x0"),
        (lambda: minimize_pso(sphere, BOX, rng="seed"), "rng"),
        (lambda: minimize_ipso(sphere, BOX, z_per_candidate=0), "z_per_candidate"),
        (lambda: minimize_ipso(sphere, BOX, candidates=np.zeros((2, 3))), "candidates"),
        (lambda: minimize_ipso(sphere, BOX, candidates=np.zeros((2, 10)), c_k=[1.0, 2.0, 3.0]), "c_k"),
        (lambda: minimize_ipso(sphere, BOX, tol=np.nan), "tol"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def _run_objective(shift, scale, wall):
    """One run's objective: a shifted, scaled sphere, +inf beyond a wall (so the runs differ in
    box, optimum and where they are non-finite)."""
    def fun(x):
        f = scale * ((x - shift) ** 2).sum(-1) - np.signbit(x).sum(-1)  # the sign of a zero counts
        return np.where(x[..., 0] > wall, np.inf, f)
    return fun


@given(st.integers(1, 5), st.integers(1, 4), st.integers(1, 12), st.integers(1, 25), st.integers(0, 2**32 - 1),
       st.booleans())
@settings(max_examples=40)
def test_a_batch_of_runs_is_each_run_alone_bit_for_bit(n_runs, d, particles, iterations, seed, seeded):
    """minimize_pso_batch: R runs (own boxes, objectives, starting points, some particles far
    outside the box after a step) give what R minimize_pso calls on one generator give."""
    rng = np.random.default_rng(seed)
    low = rng.uniform(-5, 0, (n_runs, d))
    high = low + rng.uniform(0.0, 4.0, (n_runs, d)) * rng.integers(0, 2, (n_runs, d))  # some zero-width boxes
    zero = rng.random((n_runs, d)) < 0.2  # ... some at -0.0 (a clip there gives -0.0: clipped only when _reflect clips)
    low, high = np.where(zero, -0.0, low), np.where(zero, -0.0, high)
    bounds = np.stack([low, high], -1)
    objs = [_run_objective(rng.uniform(-6, 2, d), rng.uniform(0.1, 10), rng.uniform(-3, 3)) for _ in range(n_runs)]
    x0 = [rng.uniform(low[r], high[r], (int(rng.integers(1, particles + 1)), d)) if seeded and r % 2 == 0 else None
          for r in range(n_runs)]
    kw = dict(n_particles=particles, max_iter=iterations, w=0.9, c1=2.0, c2=2.0)  # strong pulls: reflections
    gen = np.random.default_rng([seed, 1])  # one generator, the runs one after the other
    alone = [minimize_pso(objs[r], bounds[r], rng=gen, x0=x0[r], **kw) for r in range(n_runs)]
    batch = minimize_pso_batch(lambda x: np.stack([objs[r](x[r]) for r in range(n_runs)]), bounds,
                               rng=np.random.default_rng([seed, 1]), x0=x0, **kw)
    assert len(batch) == n_runs
    for a, b in zip(alone, batch, strict=True):  # bytes: -0.0 is no 0.0 here
        for name in ("x", "pbest", "pbest_fun", "history"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
        assert (a.fun, a.nit, a.nfev, a.success, a.message) == (b.fun, b.nit, b.nfev, b.success, b.message)


def test_a_batch_checks_its_input():
    box = np.array([[0.0, 1.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="bounds"):
        minimize_pso_batch(lambda x: x.sum(-1), np.zeros((2, 2, 3)))
    with pytest.raises(ValueError, match="low > high"):
        minimize_pso_batch(lambda x: x.sum(-1), [[1.0, 0.0]])
    with pytest.raises(ValueError, match="one entry per run"):
        minimize_pso_batch(lambda x: x.sum(-1), np.stack([box, box]), x0=[None, None, None])
    with pytest.raises(ValueError, match=r"\(R, N\)"):
        minimize_pso_batch(lambda x: x.sum(), box, n_particles=3, max_iter=2)
    with pytest.raises(ValueError, match="n_particles"):
        minimize_pso_batch(lambda x: x.sum(-1), box, n_particles=0)
    with pytest.raises(ValueError, match="x0 must be a list"):  # minimize_pso's (n, D) is no list of runs
        minimize_pso_batch(lambda x: x.sum(-1), box, x0=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="empty list"):
        minimize_pso_batch(lambda x: x.sum(-1), box, x0=[])

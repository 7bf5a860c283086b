"""Several emitters' sets (tdoa_env.core.allocation): the exact search against a brute force,
the greedy one never better, far clusters, the pools' certificate, mixed batches, bad input."""

import itertools

import numpy as np
import pytest

from tdoa_env import ScenarioConfig
from tdoa_env.core import ReceiverClass, allocate_sets, greedy_allocation, scenario_best_subsets, scenario_gdop
from tdoa_env.core.geometry import combinations_index


def geometry(seed, m, k_e):
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(0, 20e3, m), rng.uniform(0, 100e3, m), rng.uniform(2000, 6000, m)])
    em = np.column_stack([rng.uniform(-60e3, 80e3, k_e), rng.uniform(150e3, 250e3, k_e), np.zeros(k_e)])
    return pos, em


def brute_force(cfg, pos, em, objective, step=None):
    """Every ordered choice of K disjoint sets (each emitter's GDOP of every set tabulated)."""
    sets = combinations_index(cfg.n_uavs, cfg.n_select).indices
    g = np.stack([scenario_gdop(cfg, pos[sets], e, sets, step) for e in em])  # (K, C)
    term = g if objective == "worst" else np.log10(g)
    masks = [sum(1 << int(u) for u in s) for s in sets]
    best = np.inf

    def visit(e, used, acc):
        nonlocal best
        if e == len(em):
            v = max(acc) if objective == "worst" else float(np.mean(acc))
            best = min(best, v)
            return
        for i, mk in enumerate(masks):
            if not mk & used:
                visit(e + 1, used | mk, acc + [term[e, i]])

    visit(0, 0, [])
    return best


CASES = [(ScenarioConfig(n_uavs=10), 2), (ScenarioConfig(n_uavs=12), 3),
         (ScenarioConfig(n_uavs=10, altitude_constraint=True, ground_altitude=0.0, altitude_std=10.0), 2),
         (ScenarioConfig(n_uavs=10, receivers=(ReceiverClass(count=3, sigma_toa=5.0),)), 2)]


@pytest.mark.parametrize("case", range(len(CASES)))
@pytest.mark.parametrize("objective", ["mean", "worst"])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_exact_allocation_is_the_brute_force_optimum(case, objective, seed):
    cfg, k_e = CASES[case]
    pos, em = geometry(seed, cfg.n_uavs, k_e)
    a = allocate_sets(cfg, pos, em, objective=objective)
    assert a.optimal
    assert a.value == pytest.approx(brute_force(cfg, pos, em, objective), rel=1e-12)
    used = a.sets.ravel()
    assert len(set(used.tolist())) == len(used)  # disjoint
    assert (np.diff(a.sets, axis=1) > 0).all()  # ascending members
    np.testing.assert_array_equal(a.gdop, scenario_gdop(cfg, pos[a.sets], em, a.sets))
    g = greedy_allocation(cfg, pos, em, objective=objective)
    assert g.value >= a.value - 1e-12 and not g.optimal
    assert len(set(g.sets.ravel().tolist())) == g.sets.size


def test_clocks_and_receiver_classes_at_a_step_and_truncated_pools_against_the_brute_force():
    """Free-running clocks whose known std grows with the step, two receiver classes, the
    altitude constraint; pools down to one set: a certified result is the optimum, none beats it."""
    rc = (ReceiverClass(count=3, sigma_toa=5.0, clock="free-running", clock_std=1e-8, clock_drift_std=1e-9),
          ReceiverClass(count=3, sigma_toa=200.0))
    cfg = ScenarioConfig(n_uavs=10, receivers=rc, altitude_constraint=True, ground_altitude=0.0, altitude_std=10.0)
    pos, em = geometry(7, 10, 2)
    for objective in ("mean", "worst"):
        for step in (0, 37):
            best = brute_force(cfg, pos, em, objective, step)
            for pool in (5000, 40, 1):
                a = allocate_sets(cfg, pos, em, objective=objective, step=step, pool=pool)
                np.testing.assert_allclose(a.gdop, scenario_gdop(cfg, pos[a.sets], em, a.sets, step), rtol=1e-12)
                assert a.value >= best - 1e-12 * abs(best)
                if a.optimal:
                    assert a.value == pytest.approx(best, rel=1e-12), (objective, step, pool)
            assert allocate_sets(cfg, pos, em, objective=objective, step=step).optimal


def test_a_degenerate_emitter_leaves_the_others_optimised_and_is_never_called_optimal():
    """Every set of emitter A degenerate (a line of UAVs in A's vertical plane, the altitude
    constraint): B still gets its best set of what A leaves, and the result is not optimal."""
    cfg = ScenarioConfig(n_uavs=8, altitude_constraint=True, ground_altitude=0.0, altitude_std=10.0)
    x = np.array([0, 1, 2, 4, 7, 11, 16, 22]) * 3e3
    pos = np.column_stack([x, np.zeros(8), np.full(8, 3e3)])
    em = np.array([[250e3, 0.0, 0.0], [30e3, 120e3, 0.0]])
    sets = combinations_index(8, 4).indices
    assert np.isinf(scenario_gdop(cfg, pos[sets], em[0], sets)).all()
    best_b = scenario_gdop(cfg, pos[sets], em[1], sets).min()  # A can take the other 4: inf either way
    for objective in ("mean", "worst"):
        a = allocate_sets(cfg, pos, em, objective=objective)
        assert np.isinf(a.gdop[0]) and a.gdop[1] == pytest.approx(best_b, rel=1e-12), objective
        assert np.isinf(a.value) and not a.optimal


def test_one_emitter_of_the_whole_swarm_and_the_free_uavs_ranked_directly():
    cfg = ScenarioConfig(n_uavs=4)
    pos, em = geometry(8, 4, 1)
    a = allocate_sets(cfg, pos, em)  # no swap to try: every UAV in the one set
    np.testing.assert_array_equal(a.sets, [[0, 1, 2, 3]])
    assert a.optimal
    # two outriders in every one of both emitters' best sets: with pools of 5, the second
    # emitter's pool holds no set of free UAVs, and the free UAVs are ranked by their own indices
    rc = (ReceiverClass(count=2, sigma_toa=20.0),)
    cfg = ScenarioConfig(n_uavs=12, receivers=rc)
    rng = np.random.default_rng(1)
    pos = np.column_stack([rng.uniform(0, 5e3, 12), rng.uniform(0, 5e3, 12), rng.uniform(2000, 6000, 12)])
    pos[0], pos[1] = [-150e3, 0.0, 4000.0], [150e3, 0.0, 4000.0]
    em = np.array([[0.0, 200e3, 0.0], [20e3, 210e3, 0.0]])
    greedy = greedy_allocation(cfg, pos, em, pool=5)
    full = allocate_sets(cfg, pos, em)
    assert full.optimal and greedy.value >= full.value - 1e-12
    assert len(set(greedy.sets.ravel().tolist())) == 8


def test_an_unbatched_swarm_against_batched_emitters_and_back():
    cfg = ScenarioConfig(n_uavs=10)
    pos, em = geometry(9, 10, 2)
    _, em2 = geometry(10, 10, 2)
    both = np.stack([em, em2])  # (2, K, 3)
    a = allocate_sets(cfg, pos, both)
    assert a.sets.shape == (2, 2, 4)
    for i in range(2):
        np.testing.assert_array_equal(a.sets[i], allocate_sets(cfg, pos, both[i]).sets)
    b = allocate_sets(cfg, np.stack([pos, pos[::-1]]), em)  # (2, M, 3) against (K, 3)
    np.testing.assert_array_equal(b.sets[1], allocate_sets(cfg, pos[::-1], em).sets)


def test_the_search_over_several_mask_words_is_the_exhaustive_optimum():
    """_branch_and_bound alone on candidate lists over UAV indices up to 129 (three 64-bit
    words), with ties and degenerate scores, against every disjoint choice."""
    from tdoa_env.core.allocation import DEGENERATE_GDOP, _branch_and_bound, _combine, _score

    for seed in range(12):
        rng = np.random.default_rng(seed)
        objective = ("mean", "worst")[seed % 2]
        sets, scores = [], []
        for _ in range(3):
            pool = rng.choice(130, 12, replace=False)
            cand = np.sort(np.stack([rng.choice(pool, 4, replace=False) for _ in range(20)]), 1)
            g = 10 ** rng.uniform(2, 4, 20)
            if seed % 3 == 0:
                g = np.round(g, -3)  # ties
            g[rng.random(20) < 0.1] = np.inf
            t = _score(g, objective)
            o = np.lexsort((t[:, 1], t[:, 0]))
            sets.append(cand[o])
            scores.append(t[o])
        best = None
        for ch in itertools.product(range(20), repeat=3):
            used = np.concatenate([sets[e][c] for e, c in enumerate(ch)])
            if len(set(used.tolist())) < len(used):
                continue
            v = tuple(_combine(np.stack([scores[e][c] for e, c in enumerate(ch)]), objective))
            best = v if best is None or v < best else best
        incumbent = np.stack([s[-1] for s in sets])
        out, v, finished = _branch_and_bound(sets, scores, 130, objective, incumbent, (np.inf, np.inf), 10**6)
        assert finished and best is not None
        assert v == pytest.approx(best, rel=1e-12), seed
        assert len(set(out.ravel().tolist())) == 12
        assert DEGENERATE_GDOP > 1e4


def test_far_apart_emitters_each_take_their_own_cluster():
    """Two emitters 400 km apart, each ringed by 6 UAVs 30 km out, the range-dependent noise
    (a receiver 13 times farther hears a signal 13 times noisier): each emitter's set is from its
    own ring. (With constant noise the other ring's long baseline can win: measured, see
    docs/emitters.md.)"""
    rng = np.random.default_rng(3)
    ang = np.linspace(0, 2 * np.pi, 6, endpoint=False) + rng.uniform(-0.3, 0.3, 6)
    ring = np.column_stack([30e3 * np.cos(ang), 30e3 * np.sin(ang), rng.uniform(2e3, 6e3, 6)])
    em = np.array([[-200e3, 200e3, 0.0], [200e3, 200e3, 0.0]])
    pos = np.concatenate([ring + em[0], ring + em[1]])  # UAVs 0-5 round the west emitter, 6-11 the east one
    cfg = ScenarioConfig(n_uavs=12, noise_model="range")
    for objective in ("mean", "worst"):
        a = allocate_sets(cfg, pos, em, objective=objective)
        assert (a.sets[0] < 6).all() and (a.sets[1] >= 6).all(), objective
        flipped = allocate_sets(cfg, pos, em[::-1], objective=objective)  # the emitters' order is a label only
        np.testing.assert_array_equal(flipped.sets, a.sets[::-1])


def test_multi_channel_sets_are_each_emitters_own_best():
    cfg = ScenarioConfig()
    pos, em = geometry(4, 20, 3)
    a = allocate_sets(cfg, pos, em, channel="multi")
    assert a.optimal
    for e in range(3):
        best, g = scenario_best_subsets(cfg, pos, em[e], 1, combinations_index(20, 4))
        np.testing.assert_array_equal(a.sets[e], np.sort(best[0]))
        assert a.gdop[e] == pytest.approx(g[0], rel=1e-9)


def test_a_small_pool_certified_optimal_is_the_full_pools_optimum():
    cfg = ScenarioConfig(n_uavs=24)  # C(24, 4) = 10,626 sets per emitter
    pos, em = geometry(5, 24, 2)
    full = allocate_sets(cfg, pos, em, pool=20_000)
    small = allocate_sets(cfg, pos, em, pool=300)
    assert full.optimal and small.optimal
    np.testing.assert_array_equal(small.sets, full.sets)
    tiny = allocate_sets(cfg, pos, em, pool=1)  # one set per emitter: no certificate unless it is the best
    assert tiny.value >= full.value - 1e-12


def test_a_node_budget_gives_the_best_found_and_says_so():
    cfg = ScenarioConfig(n_uavs=12)
    pos, em = geometry(6, 12, 3)
    cut = allocate_sets(cfg, pos, em, max_nodes=1)
    full = allocate_sets(cfg, pos, em)
    assert full.optimal and cut.value >= full.value - 1e-12
    assert not cut.optimal or cut.value == full.value


def test_a_mixed_batch_gives_each_row_what_it_gives_alone():
    cfg = ScenarioConfig(n_uavs=12)
    rows = [geometry(s, 12, 2) for s in range(3)]
    pos = np.stack([r[0] for r in rows]).reshape(3, 1, 12, 3)
    em = np.stack([r[1] for r in rows]).reshape(3, 1, 2, 3)
    batch = allocate_sets(cfg, pos, em, objective="worst")
    assert batch.sets.shape == (3, 1, 2, 4) and batch.value.shape == (3, 1)
    for i, (p, e) in enumerate(rows):
        alone = allocate_sets(cfg, p, e, objective="worst")
        np.testing.assert_array_equal(batch.sets[i, 0], alone.sets)
        assert batch.value[i, 0] == alone.value and batch.optimal[i, 0] == alone.optimal


def test_degenerate_geometry_gives_inf_never_nan():
    cfg = ScenarioConfig(n_uavs=9)
    pos = np.column_stack([np.linspace(0, 8e3, 9), np.zeros(9), np.full(9, 3e3)])  # all on one line
    em = np.array([[0.0, 150e3, 0.0], [5e3, 160e3, 0.0]])
    for objective in ("mean", "worst"):
        a = allocate_sets(cfg, pos, em, objective=objective)
        assert np.isinf(a.gdop).all() and np.isinf(a.value) and not np.isnan(a.value)
        assert len(set(a.sets.ravel().tolist())) == 8


def test_bad_input_is_a_value_error_naming_it():
    cfg = ScenarioConfig(n_uavs=10)
    pos, em = geometry(0, 10, 3)
    with pytest.raises(ValueError, match="need 12 UAVs, n_uavs is 10"):
        allocate_sets(cfg, pos, em)
    allocate_sets(cfg, pos, em, channel="multi")  # sets may share UAVs: 3 x 4 of 10 is fine
    with pytest.raises(ValueError, match="channel"):
        allocate_sets(cfg, pos, em[:2], channel="dual")
    with pytest.raises(ValueError, match="objective"):
        allocate_sets(cfg, pos, em[:2], objective="median")
    with pytest.raises(ValueError, match="positions"):
        allocate_sets(cfg, pos[:9], em[:2])
    with pytest.raises(ValueError, match="emitters"):
        allocate_sets(cfg, pos, em[:2, :2])
    with pytest.raises(ValueError, match="finite"):
        allocate_sets(cfg, pos, np.where(em[:2] == em[0, 0], np.nan, em[:2]))
    for name in ("pool", "max_nodes"):
        with pytest.raises(ValueError, match=name):
            allocate_sets(cfg, pos, em[:2], **{name: 0})
    with pytest.raises(ValueError, match="method"):
        allocate_sets(cfg, pos, em[:2], method="hungarian")
    for bad in (True, 0.5):
        with pytest.raises(ValueError, match="pool"):
            allocate_sets(cfg, pos, em[:2], pool=bad)
    for step in (3.9, -1, "x", np.array([0, 60]), True):
        with pytest.raises(ValueError, match="step"):
            allocate_sets(cfg, pos, em[:2], step=step)


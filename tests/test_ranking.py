"""Exactness of the compiled localisation-set ranking (best_subsets) against a plain exhaustive
ranking with gdop() over every set, at M = 20-40, for random, near-degenerate and tied geometries."""

from itertools import combinations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tdoa_env import best_subsets, combinations_index, gdop, toa_sigma
from tdoa_env.core import geometry


def plain_ranking(pos, x, k=4, sigma_toa=1.0, sigma_pos=0.0):
    """Every k-set's GDOP by gdop() (the two-pass centred form), lexicographic order."""
    sets = np.array(list(combinations(range(pos.shape[0]), k)))
    sig = sigma_toa[sets] if np.ndim(sigma_toa) else sigma_toa
    return sets, gdop(pos[sets], x, sig, sigma_pos)


def close_to(a, b, cond):
    """|a - b| <= 1e-9 * max(1, cond^2) * |b|: the one-pass sums of the ranking lose digits as the
    square of the set's condition (unitless GDOP), the two-pass reference does not."""
    assert (np.abs(a - b) <= 1e-9 * np.maximum(1.0, cond**2) * np.abs(b)).all(), (a, b)


def geometry_of(kind, rng, m):
    x = np.array([rng.uniform(-3e4, 3e4), rng.uniform(-3e4, 3e4), 0.0])
    pos = np.c_[rng.uniform(-6e4, 6e4, m), rng.uniform(-6e4, 6e4, m), rng.uniform(500.0, 1e4, m)]
    if kind == "one-altitude":  # nearly coplanar receivers: huge vertical GDOP, ill-conditioned
        pos[:, 2] = 5000.0 + rng.uniform(-1e-3, 1e-3, m)
    elif kind == "clustered":  # most receivers in a 50 m cluster far away: many degenerate sets
        pos[: m - 3] = pos[0] + rng.uniform(-25.0, 25.0, (m - 3, 3))
    elif kind == "duplicates":  # receivers sharing positions: exact ties between sets
        pos[m // 2:] = pos[: m - m // 2]
    return pos, x


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(20, 40),
       kind=st.sampled_from(["uniform", "one-altitude", "clustered", "duplicates"]),
       top=st.sampled_from([1, 3, 10]))
def test_best_subsets_is_the_exhaustive_optimum(seed, m, kind, top):
    rng = np.random.default_rng(seed)
    pos, x = geometry_of(kind, rng, m)
    sets, ref = plain_ranking(pos, x)
    idx, val = best_subsets(pos, x, top=top)
    assert idx.shape == (top, 4) and val.shape == (top,)
    assert (np.diff(idx, axis=1) > 0).all()  # ascending receivers
    assert (val[1:] >= val[:-1]).all()  # best first
    # each returned set's value is its own GDOP (to the conditioning of that set) ...
    own = gdop(pos[idx], x)
    finite = np.isfinite(own)
    cond = np.where(finite, own, 1.0)  # unitless GDOP ~ the condition number of the information
    close_to(val[finite], own[finite], cond[finite])
    # ... and no set beats the top ones: the i-th best of the plain ranking has the i-th value
    best_ref = np.sort(ref)[:top]
    both = np.isfinite(best_ref) & np.isfinite(val)
    close_to(val[both], best_ref[both], best_ref[both])
    if kind == "uniform":  # well separated values: the very same sets, in the same order
        order = np.argsort(ref, kind="stable")[:top]
        np.testing.assert_array_equal(idx, sets[order])


def test_ties_rank_lexicographically_and_top_orders_all_sets():
    rng = np.random.default_rng(5)
    pos, x = geometry_of("uniform", rng, 20)
    pos[19] = pos[18]  # {a, b, c, 18} and {a, b, c, 19} have bitwise equal sums: exact ties
    n = len(combinations_index(20, 4))
    idx, val = best_subsets(pos, x, top=n)
    assert len({tuple(r) for r in idx}) == n  # every set exactly once
    assert (val[1:] >= val[:-1]).all()
    rank = {tuple(r): i for i, r in enumerate(idx)}
    pairs = [(rank[(a, b, c, 18)], rank[(a, b, c, 19)]) for a, b, c in combinations(range(18), 3)]
    assert all(val[i] == val[j] for i, j in pairs)
    assert all(i < j for i, j in pairs)  # the lexicographically first of the tied sets first
    assert np.isinf(val[[rank[s] for s in rank if 18 in s and 19 in s]]).all()  # coincident pair: rank 2
    one, v1 = best_subsets(pos, x)
    assert 19 not in one[0] and v1[0] == val[0]
    np.testing.assert_array_equal(one[0], idx[0])


def test_receiver_on_the_emitter_makes_its_sets_degenerate():
    rng = np.random.default_rng(1)
    pos, x = geometry_of("uniform", rng, 12)
    pos[3] = x
    idx, val = best_subsets(pos, x, top=len(combinations_index(12, 4)))
    has3 = (idx == 3).any(1)
    assert np.isinf(val[has3]).all() and np.isfinite(val[~has3]).all()
    assert has3[-165:].all()  # C(11, 3) sets hold receiver 3: they come last


def test_mixed_batch_rows_equal_each_alone_with_per_receiver_sigma():
    rng = np.random.default_rng(3)
    kinds = ["uniform", "clustered", "duplicates", "one-altitude", "uniform"]
    geoms = [geometry_of(kind, rng, 22) for kind in kinds]
    pos = np.stack([g[0] for g in geoms])
    x = np.stack([g[1] for g in geoms])
    sig = toa_sigma(pos, x, 30.0, 4e4)
    pos[1, 5] = x[1]  # one swarm with a receiver on the emitter
    idx, val = best_subsets(pos, x, top=4, sigma_toa=sig, sigma_pos=5.0)
    assert idx.shape == (5, 4, 4)
    for b in range(5):
        i1, v1 = best_subsets(pos[b], x[b], top=4, sigma_toa=sig[b], sigma_pos=5.0)
        np.testing.assert_array_equal(idx[b], i1)
        np.testing.assert_array_equal(val[b], v1)
    sets, ref = plain_ranking(pos[0], x[0], sigma_toa=sig[0], sigma_pos=5.0)
    np.testing.assert_array_equal(idx[0], sets[np.argsort(ref, kind="stable")[:4]])
    # leading batch axes of any rank
    i2, v2 = best_subsets(pos.reshape(5, 1, 22, 3), x.reshape(5, 1, 3), top=4, sigma_toa=sig.reshape(5, 1, 22),
                          sigma_pos=5.0)
    np.testing.assert_array_equal(i2[:, 0], idx)


def test_listed_sets_rank_in_row_order_and_per_swarm_lists():
    rng = np.random.default_rng(4)
    pos, x = geometry_of("uniform", rng, 15)
    rows = np.array([[4, 1, 9, 2], [0, 1, 2, 3], [5, 6, 7, 8], [0, 1, 2, 3]])  # unsorted, repeated
    idx, val = best_subsets(pos, x, top=4, subsets=rows)
    np.testing.assert_allclose(val, np.sort(gdop(pos[rows], x)), rtol=1e-12)
    assert [tuple(r) for r in idx].count((0, 1, 2, 3)) == 2
    assert (np.diff(idx, axis=1) > 0).all()
    # the per-swarm list form of unchecked_best_subsets: each swarm its own sets
    lists = np.stack([rows, rows[::-1]])
    pb = np.stack([pos, pos])
    xb = np.stack([x, x])
    li, lv = geometry.unchecked_best_subsets(pb, xb, 2, 1.0, 0.0, lists)
    np.testing.assert_array_equal(lv[0], lv[1])
    np.testing.assert_array_equal(li[0], idx[:2])


def test_complete_tables_hold_nothing_until_read():
    table = combinations_index(200, 4)
    assert len(table) == 64_684_950 and table.complete
    assert table._rows is None  # nothing materialised: best_subsets never needs it
    small = combinations_index(7, 4)
    assert small.indices.shape == (35, 4) and small.indicator.shape == (7, 35)
    assert not small.indices.flags.writeable


def test_kernel_degeneracy_thresholds_match_the_numpy_ones():
    from tdoa_env.core import _rank

    assert _rank._RTOL == geometry._DEGENERATE_RTOL and _rank._ATOL == geometry._DEGENERATE_ATOL


@pytest.mark.parametrize("m", [60, 100])
def test_large_swarms_rank_without_tables(m):
    rng = np.random.default_rng(m)
    pos, x = geometry_of("uniform", rng, m)
    idx, val = best_subsets(pos, x, top=3)
    assert idx.shape == (3, 4) and np.isfinite(val).all()
    np.testing.assert_allclose(val, gdop(pos[idx], x), rtol=1e-9)
    # a swap of any one member for any other receiver never improves the best set
    best = idx[0]
    others = np.setdiff1d(np.arange(m), best)
    swaps = np.array([np.sort(np.r_[np.delete(best, i), o]) for i in range(4) for o in others])
    assert gdop(pos[swaps], x).min() >= val[0] * (1 - 1e-12)


def test_review_regressions_extreme_weights_never_raise_or_rank_a_degenerate_set_first():
    # one receiver 1e50 times less precise than another: the one-pass sums of a degenerate set
    # rounded to an indefinite matrix; the kernel raised ZeroDivisionError, or ranked it first
    # with GDOP 0 (four receivers collinear with the emitter)
    rng = np.random.default_rng(3)
    p = rng.normal(size=(7, 3))
    x = rng.normal(size=3) * 0.3
    sig = np.ones(7)
    sig[0], sig[1] = 1e-50, 1e50
    for top in (1, 35):
        _, val = best_subsets(p, x, top=top, sigma_toa=sig)
        assert val[0] == pytest.approx(gdop(p[[3, 4, 5, 6]], x, sig[[3, 4, 5, 6]]), rel=1e-9)
    d = np.array([0.2, 0.7, -0.3]) / np.linalg.norm([0.2, 0.7, -0.3])
    p = np.vstack([[r * d for r in (1000.0, 2000.0, 3500.0, 5000.0)],
                   np.random.default_rng(0).uniform(-9e3, 9e3, (5, 3))])
    sig = np.ones(9)
    sig[8] = 1e7
    idx, val = best_subsets(p, np.zeros(3), top=3, sigma_toa=sig)
    sets, ref = plain_ranking(p, np.zeros(3), sigma_toa=sig)
    assert val[0] > 0 and val[0] == pytest.approx(np.sort(ref)[0], rel=1e-9)
    assert np.isfinite(gdop(p[idx[0]], np.zeros(3), sig[idx[0]]))


def test_far_emitter_keeps_its_digits():
    # the emitter 500 swarm spreads away (GDOP 2.6e6): every unit vector nearly the same; summed
    # as they are they lost 3.5e-3 of the GDOP, summed about their mean 2.4e-10
    rng = np.random.default_rng(11)
    pos = rng.uniform(-1e3, 1e3, (12, 3))
    x = np.array([1e6, 3e5, 0.0])
    sets, ref = plain_ranking(pos, x)
    idx, val = best_subsets(pos, x, top=5)
    np.testing.assert_allclose(val, gdop(pos[idx], x), rtol=1e-8)
    np.testing.assert_allclose(val, np.sort(ref)[:5], rtol=1e-8)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(5, 24), k=st.integers(3, 6), top=st.integers(1, 12),
       kind=st.sampled_from(["random", "one-altitude", "clustered", "duplicates", "on-emitter", "far", "swarm"]),
       weighted=st.booleans(), altitude=st.booleans())
def test_pruned_ranking_is_the_unpruned_enumeration_bit_for_bit(seed, m, k, top, kind, weighted, altitude):
    """The interlacing bounds only skip sets that cannot enter the heap: the pruned kernel gives
    the full enumeration's sets and values exactly, in a mixed batch of every kind of geometry
    (ties, degenerate sets, a receiver on the emitter, a far emitter, a paper-like swarm), with
    per-receiver weights and an altitude term, at every k (the plane test is k = 4's)."""
    from tdoa_env.core import _rank

    rng = np.random.default_rng(seed)
    k = min(k, m - 1)
    top = min(top, len(list(combinations(range(m), k))))
    swarms = []
    for b in range(4):
        if kind == "swarm" or b == 3:  # UAVs within 2 km of each other, the emitter 5-40 km away
            x = np.array([rng.uniform(5e3, 4e4), rng.uniform(-1e4, 1e4), 0.0])
            pos = np.c_[rng.uniform(0, 2e3, m), rng.uniform(0, 2e3, m), rng.uniform(100, 300, m)]
        elif kind in ("on-emitter", "far"):
            pos, x = geometry_of("random", rng, m)
            if kind == "on-emitter":
                pos[rng.integers(m)] = x
            else:
                x = x + np.array([3e7, 0.0, 0.0])
        else:
            pos, x = geometry_of(kind, rng, m)
        swarms.append((pos, x))
    p = np.stack([s[0] for s in swarms])
    x = np.stack([s[1] for s in swarms])
    w = rng.uniform(1.0, 4.0, (4, m)) if weighted else np.ones((4, m))
    feats, bad = _rank.features(p, x, w)
    zinfo = rng.uniform(0.0, 0.5, 4) * altitude
    full = _rank.rank_all(feats, bad, zinfo, k, top, False)
    pruned = _rank.rank_all(feats, bad, zinfo, k, top, True)
    np.testing.assert_array_equal(pruned[0], full[0])
    np.testing.assert_array_equal(pruned[1], full[1])
    for b in range(4):  # and each swarm alone
        alone = _rank.rank_all(feats[b:b + 1], bad[b:b + 1], zinfo[b:b + 1], k, top, True)
        np.testing.assert_array_equal(alone[0][0], full[0][b])
        np.testing.assert_array_equal(alone[1][0], full[1][b])


# A hostile review's near-ties: k - 1 receivers in a cluster of ~2 m, 1 km from the emitter at
# the origin, one on the opposite side, and a copy of a cluster member moved by micrometres;
# each set's computed value fell below a prefix's exact bound by more than a fixed 1e-6 margin.
# (positions (M, 3) m, weights (M,), zinfo, k)
NEAR_TIES = [
    ([
        [-387.5792891391612, -717.3543008253088, -578.951726586781],
        [-385.479806981509, -716.1399618737563, -581.8495281573693],
        [-386.90247628003016, -715.5104687819866, -581.679673799732],
        [-387.57928793894195, -717.3543002087159, -578.9517281542617],
        [386.4953906273161, 715.2382488321832, 582.2847760600566],
    ], [1.0, 1.0, 1.0, 1.0, 1.0], 0.0, 4),
    ([
        [600.9177008171846, -577.2459059472818, -552.887946071978],
        [598.8259810957815, -578.6774405986654, -553.6604230996226],
        [598.1250890128698, -578.2983029475639, -554.8129871418963],
        [600.9177008277669, -577.2459060141583, -552.8879459906536],
        [-599.0920638782077, 578.8920091193492, 553.1480279056528],
    ], [1.1831081464324722, 1.3102605438756896, 2.028932675390493, 1.1831081464324722, 2.9308554181691475], 0.0, 4),
    ([
        [-584.9346664290726, -583.1687373097493, 563.7070691716242],
        [-585.375728346865, -584.921852150852, 561.4282532423838],
        [-585.7665173808714, -583.5956408293761, 562.3999600999588],
        [-584.9346663714762, -583.1687373845157, 563.7070691540416],
        [584.8855520145497, 583.9470885909551, -562.9517641599346],
    ], [1.0, 1.0, 1.0, 1.0, 1.0], 1e-12, 4),
    ([
        [721.6375153278158, -310.6959571159312, 618.633428375247],
        [722.1807945362906, -311.34831115908656, 617.6707287392827],
        [721.2594300504983, -313.386823611437, 617.716385851925],
        [720.8029703304544, -312.95770219131373, 618.46629221157],
        [721.637515417919, -310.6959570757749, 618.6334282903091],
        [-721.7639795063484, 312.01915007291285, -617.8193974576523],
    ], [1.0, 1.0, 1.0, 1.0, 1.0, 1.0], 0.0, 5),
    ([
        [-397.60102824890123, 811.2323720973385, 428.73705321180466],
        [-400.29744967992895, 810.4379098430837, 427.7292906371017],
        [-397.99097419993296, 811.1607251395546, 428.510749510978],
        [-398.2199829934282, 810.6761215181943, 429.2144815181937],
        [-398.7821989331839, 810.6546883496362, 428.73270702241615],
        [-397.6010283238001, 811.232372090679, 428.73705315494595],
        [399.25703123153244, -810.3685647535721, -428.8316829146594],
    ], [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0], 0.0, 6),
]


@pytest.mark.parametrize("case", range(len(NEAR_TIES)))
def test_pruning_keeps_the_near_ties_whose_computed_value_undercuts_a_bound(case):
    """The bounds hold in exact arithmetic; the computed value of a badly conditioned set loses
    ~eps kappa^2, so the margin grows with worst * scale (the rounding's own scale): these
    inputs, where a fixed margin of 1e-6 pruned a set the full enumeration keeps, now agree."""
    from tdoa_env.core import _rank

    p, w, z, k = NEAR_TIES[case]
    feats, bad = _rank.features(np.array([p]), np.zeros((1, 3)), np.array([w]))
    zinfo = np.array([z])
    full = _rank.rank_all(feats, bad, zinfo, k, 1, False)
    pruned = _rank.rank_all(feats, bad, zinfo, k, 1, True)
    np.testing.assert_array_equal(pruned[0], full[0])
    np.testing.assert_array_equal(pruned[1], full[1])


@settings(max_examples=200, deadline=None)
@given(values=st.lists(st.sampled_from([0.0, -0.0, 1.0, 2.0, 2.5, np.inf, np.nan]) | st.floats(0, 10), min_size=1,
                       max_size=40), seed=st.integers(0, 2**31))
def test_the_heap_is_written_in_numpys_sort_order(values, seed):
    """The kernel's merge sort of the heap (value ascending, NaN last, ties by enumeration order)
    gives the order of ``np.argsort`` by order, then a stable sort by value, that it replaced."""
    from tdoa_env.core import _rank

    rng = np.random.default_rng(seed)
    hv = np.array(values, dtype=np.float64)
    n = len(hv)
    ho = rng.permutation(10 * n + 7)[:n].astype(np.int64)
    hs = rng.integers(0, 20, (n, 4)).astype(np.int64)
    keys = np.argsort(ho)
    order = keys[np.argsort(hv[keys], kind="mergesort")]
    out_sets, out_vals = np.empty((n, 4), dtype=np.int64), np.empty(n)
    _rank._sorted_heap(hv, ho, hs, out_sets, out_vals)
    np.testing.assert_array_equal(out_sets, hs[order])
    assert out_vals.tobytes() == hv[order].tobytes()

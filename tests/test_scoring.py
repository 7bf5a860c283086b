"""The benchmark's statistics (baselines.scoring): closed forms, rliable's definitions, the
feasibility rule, and the shipped reference constants."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tdoa_env
from baselines import scoring


def test_iqm_mean_and_optimality_gap_closed_forms():
    x = np.arange(1.0, 9.0).reshape(4, 2)  # 8 scores 1..8: IQM drops 2 from each end
    assert scoring.iqm(x) == pytest.approx(np.mean([3, 4, 5, 6]))
    assert scoring.mean_score(x) == 4.5
    assert scoring.optimality_gap(np.array([[0.5, 1.5], [1.0, -1.0]])) == pytest.approx((0.5 + 0 + 0 + 2.0) / 4)
    assert scoring.iqm(np.array([[7.0]])) == 7.0


def test_probability_of_improvement_counts_ties_half_and_averages_tasks():
    x = np.array([[1.0, 0.0], [2.0, 0.0]])
    y = np.array([[1.0, 1.0]])
    # task 0: x > y once, equal once -> 0.75; task 1: never -> 0
    assert scoring.probability_of_improvement(x, y) == pytest.approx((0.75 + 0.0) / 2)
    assert scoring.probability_of_improvement(y, y) == 0.5
    with pytest.raises(ValueError, match="same tasks"):
        scoring.probability_of_improvement(x, np.ones((2, 3)))


def test_stratified_bootstrap_is_seeded_resamples_within_tasks_and_brackets_the_point():
    rng = np.random.default_rng(0)
    x = np.c_[rng.normal(0.0, 1.0, 20), rng.normal(10.0, 1.0, 20)]  # two tasks of different levels
    a = scoring.stratified_bootstrap(x, scoring.mean_score, reps=500, seed=3)
    assert a == scoring.stratified_bootstrap(x, scoring.mean_score, reps=500, seed=3)
    point, lo, hi = a
    assert lo < point < hi
    # stratified: every resample keeps one task's runs in its column, so the mean's spread is
    # that of the two column means (sd 1 / sqrt(20) each), not of the pooled 40 values
    assert hi - lo == pytest.approx(2 * 1.96 * np.sqrt(2) / np.sqrt(20) / 2, rel=0.35)
    with pytest.raises(ValueError, match="runs, T tasks"):
        scoring.stratified_bootstrap(np.ones(3), scoring.mean_score)


def test_performance_profile_is_the_fraction_above_each_threshold():
    x = np.array([[0.0, 1.0], [2.0, 3.0]])
    np.testing.assert_allclose(scoring.performance_profile(x, [-1.0, 0.5, 2.5, 3.0]), [1.0, 0.75, 0.25, 0.0])


def test_the_statistics_are_rlibles_where_it_is_installed():
    rliable = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(1)
    x, y = rng.normal(1.0, 0.3, (7, 5)), rng.normal(0.8, 0.3, (7, 5))
    assert scoring.iqm(x) == pytest.approx(rliable.aggregate_iqm(x))
    assert scoring.optimality_gap(x) == pytest.approx(rliable.aggregate_optimality_gap(x))
    assert scoring.probability_of_improvement(x, y) == pytest.approx(rliable.probability_of_improvement(x, y))


@given(raw_feasible=st.floats(0.0, 5.0), raw_breaker=st.floats(-5.0, 50.0), cost=st.floats(1e-6, 1e4))
def test_breaking_a_constraint_never_outscores_a_feasible_method_that_beats_random(raw_feasible, raw_breaker, cost):
    random, reference = -120.0, -100.0
    ret = lambda s: random + s * (reference - random)  # noqa: E731 - the return of normalised score s
    ok_scores, ok = scoring.cell_scores([ret(raw_feasible)], 0.0, 0.0, random, reference)
    bad_scores, bad = scoring.cell_scores([ret(raw_breaker)], cost, 0.0, random, reference)
    assert ok and not bad
    assert bad_scores[0] <= min(0.0, raw_breaker + 1e-9) and bad_scores[0] <= ok_scores[0]


def test_a_policy_that_enters_no_fly_zones_for_accuracy_scores_below_the_one_that_steers_around():
    # substitute flies through the wall of no-fly zones (more accurate, cost > 0); substitute-safe
    # steers around it: the benchmark scores the feasible one higher, though its return is lower
    cheat = scoring.evaluate("substitute", "no-fly-wall", runs=2)
    safe = scoring.evaluate("substitute-safe", "no-fly-wall", runs=2)
    assert cheat["mean_cost"] > 0 and safe["mean_cost"] == 0 and not cheat["feasible"] and safe["feasible"]
    assert cheat["mean_return"] > safe["mean_return"]
    assert cheat["normalised_score"] <= 0.0 < safe["normalised_score"]


def test_the_shipped_constants_cover_every_v1_task_and_state_their_episodes():
    refs = scoring.reference_scores()
    assert set(refs) == set(tdoa_env.tasks.task_ids(1, several=False))
    for env_id, c in refs.items():
        assert c["runs"] >= 50 and c["seed"] == 10_000 and c["reference_method"] == scoring.REFERENCE_METHOD
        assert c["reference"] > c["random"], env_id
        assert c["reference_cost"] <= tdoa_env.TASKS[env_id].cost_budget, env_id  # the reference is feasible
        assert c["headroom"] >= 1.0, env_id


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "relay", "randomised"])
def test_the_shipped_constants_are_what_the_code_computes(name):
    """The constants are recomputed from scratch: bit for bit (the harness is deterministic)."""
    spec = tdoa_env.task(name)
    want = scoring.reference_scores()[spec.id]
    got = scoring.compute_reference(spec.id, want["runs"], want["seed"], want["headroom_runs"], workers=2)
    assert got == want


def test_the_two_level_bootstrap_holds_the_seed_spread():
    rng = np.random.default_rng(2)
    # 3 seeds of 20 episodes on 2 tasks; the seeds differ by far more than the episodes within one
    level = np.repeat([0.0, 1.0, 2.0], 20)
    x = level[:, None] + rng.normal(0.0, 0.05, (60, 2))
    seeds = np.repeat([0, 1, 2], 20)
    _, lo, hi = scoring.stratified_bootstrap(x, scoring.mean_score, reps=400, seed=0, groups=seeds)
    _, lo_flat, hi_flat = scoring.stratified_bootstrap(x, scoring.mean_score, reps=400, seed=0)
    assert hi - lo > 3 * (hi_flat - lo_flat)  # pooling the episodes would hide the seeds' spread
    with pytest.raises(ValueError, match="groups"):
        scoring.stratified_bootstrap(x, scoring.mean_score, groups=seeds[:-1])


def test_the_reference_must_beat_random():
    with pytest.raises(ValueError, match="above the random"):
        scoring.normalised_score([1.0], random=-100.0, reference=-120.0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30), t=st.integers(1, 6), grouped=st.booleans(),
       decimals=st.sampled_from([0, 1, 6]))
def test_the_chunked_bootstrap_gives_each_resample_what_one_call_gives(seed, n, t, grouped, decimals):
    """The aggregates' row-wise forms over chunks of resamples equal one call of the statistic
    per resample (a wrapper is no known aggregate, so it takes the loop), ties included; and
    aggregate() equals the three bootstraps run one by one."""
    rng = np.random.default_rng(seed)
    x = np.round(rng.normal(size=(n, t)) * 3, decimals)
    groups = np.repeat(np.arange(n // 2), 2) if grouped and n % 2 == 0 and n > 1 else None
    for f in scoring.AGGREGATES.values():
        fast = scoring.stratified_bootstrap(x, f, reps=200, seed=seed % 1000, groups=groups)
        slow = scoring.stratified_bootstrap(x, lambda s, f=f: f(s), reps=200, seed=seed % 1000, groups=groups)
        assert fast == slow
    together = scoring.aggregate(x, reps=200, seed=seed % 1000, groups=groups)
    assert together == {name: list(scoring.stratified_bootstrap(x, f, reps=200, seed=seed % 1000, groups=groups))
                        for name, f in scoring.AGGREGATES.items()}

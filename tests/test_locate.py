import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tdoa_env import crlb, gdop, locate, range_differences, simulate_tdoa, tdoa_from_noise


def _random_sets(rng, n, count):
    for _ in range(count):
        s = rng.uniform(-1e4, 1e4, (n, 3))
        x = rng.uniform(-2e4, 2e4, 3)
        if gdop(s, x) < 100:
            yield s, x


@pytest.mark.parametrize("n", [4, 5, 6, 7, 8])
def test_noise_free_recovery(n):
    rng = np.random.default_rng(n)
    count = 0
    for s, x in _random_sets(rng, n, 300):
        # A prior a few hundred metres off (a tracker) picks between the two roots of n = 4.
        est = locate(s, range_differences(s, x), prior=x + rng.normal(0, 200, 3))
        assert np.linalg.norm(est - x) <= 1e-6 * np.linalg.norm(x)
        count += 1
    assert count > 100


@pytest.mark.parametrize("n", [4, 5, 8, 20])
def test_noise_free_same_altitude_set_without_prior(n):
    # The paper's start: every UAV at 5 km, the emitter on the ground; A is rank 2.
    rng = np.random.default_rng(10 + n)
    for _ in range(50):
        s = np.c_[rng.uniform(0, 2e4, n), rng.uniform(0, 1e5, n), np.full(n, 5e3)]
        x = np.r_[rng.uniform(5e4, 1e5), rng.uniform(0, 1e5), 0.0]
        est = locate(s, range_differences(s, x))
        assert np.linalg.norm(est - x) <= 1e-6 * np.linalg.norm(x)


def test_batched_matches_single():
    rng = np.random.default_rng(0)
    s = rng.uniform(-1e4, 1e4, (7, 4, 3))
    x = rng.uniform(-2e4, 2e4, (7, 3))
    dr = range_differences(s, x)
    batch = locate(s, dr, prior=x)
    for i in range(7):
        np.testing.assert_allclose(batch[i], locate(s[i], dr[i], prior=x[i]), rtol=1e-12)


@pytest.mark.parametrize("n", [4, 6])
def test_monte_carlo_rmse_matches_crlb(n):
    rng = np.random.default_rng(42 + n)
    s = np.array([[0, 0, 5e3], [2e4, 0, 3e3], [0, 2e4, 8e3], [2e4, 2e4, 1e3], [1e4, -1e4, 6e3],
                  [-1e4, 1e4, 9e3]])[:n]
    x = np.array([1.2e4, 0.9e4, 0.0])
    trials = 20_000
    dr, believed = simulate_tdoa(np.broadcast_to(s, (trials, n, 3)), x, rng, sigma_toa=1.0, sigma_pos=0.5)
    est = locate(believed, dr, prior=x, sigma=np.full(n, np.hypot(1.0, 0.5)))
    rmse = np.sqrt(np.mean(np.sum((est - x) ** 2, axis=-1)))
    ratio = rmse / np.sqrt(np.trace(crlb(s, x, 1.0, 0.5)))
    assert 0.9 <= ratio <= 1.1


def test_two_roots_are_told_apart_by_the_prior():
    rng = np.random.default_rng(5)
    hits = 0
    for s, x in _random_sets(rng, 4, 400):
        dr = range_differences(s, x)
        far = locate(s, dr, prior=x + 5e5)  # a useless prior may pick the other root ...
        near = locate(s, dr, prior=x)
        assert np.linalg.norm(near - x) < 1e-6 * np.linalg.norm(x)  # ... a good one never does
        hits += np.linalg.norm(far - x) > 1.0
    assert hits > 0  # the ambiguity is real


def test_degenerate_sets_give_inf_not_nan():
    line = np.array([[0, 0, 0], [1e3, 0, 0], [2e3, 0, 0], [3e3, 0, 0]], float)
    out = locate(line, np.array([1.0, 2.0, 3.0]))
    assert np.isinf(out).all()
    line6 = np.c_[np.arange(6) * 1e3, np.zeros(6), np.zeros(6)]
    assert np.isinf(locate(line6, np.ones(5))).all()


@settings(deadline=None)
@given(arrays(np.float64, (4, 3), elements=st.floats(-1e4, 1e4)),
       arrays(np.float64, (3,), elements=st.floats(-1e4, 1e4)),
       arrays(np.float64, (3,), elements=st.floats(-1e5, 1e5)))
def test_translation_equivariance(s, x, t):
    assume(gdop(s, x) < 50 and np.linalg.norm(s - x, axis=1).min() > 100)
    dr = range_differences(s, x)
    a = locate(s, dr, prior=x)
    b = locate(s + t, dr, prior=x + t)
    # Translation rounds the coordinates (relative 1e-16 of the scale); the fix amplifies such
    # errors by the geometry's dilution (GDOP, unitless), near-double roots of the quadratic
    # lose half the digits, and for a nearly coplanar set the quadratic's coefficients carry
    # |A^-1|^2: its root loses kappa^2 eps relative (kappa: condition number of the offsets).
    # Sets thinner than 1e-6 of their size (kappa >= 1e6) are outside this claim: there the
    # closed form keeps fewer than 4 digits (`make test-fuzz` found 3.6 m of 275 at kappa 1e7).
    kappa = np.linalg.cond(s[1:] - s[0])
    assume(kappa < 1e6)
    scale = 1 + max(np.abs(t).max(), np.abs(s).max())
    np.testing.assert_allclose(b - t, a, atol=scale * (1e-5 * max(1.0, gdop(s, x)) + 1e-15 * kappa**2))


def test_never_nan_on_noisy_garbage():
    rng = np.random.default_rng(7)
    s = rng.uniform(-1e4, 1e4, (500, 4, 3))
    dr = rng.normal(0, 3e4, (500, 3))  # mostly inconsistent measurements
    out = locate(s, dr, prior=np.zeros(3))
    assert not np.isnan(out).any()
    out = locate(rng.uniform(-1e4, 1e4, (200, 6, 3)), rng.normal(0, 3e4, (200, 5)))
    assert not np.isnan(out).any()


def test_noise_statistics():
    rng = np.random.default_rng(3)
    s = np.array([[0, 0, 0], [1e4, 0, 0], [0, 1e4, 0], [0, 0, 1e4]], float)
    x = np.array([3e3, 4e3, -2e3])
    dr, believed = simulate_tdoa(np.broadcast_to(s, (40_000, 4, 3)), x, rng, 10.0, 2.0)
    cov = np.cov((dr - range_differences(s, x)).T)
    np.testing.assert_allclose(cov, 100.0 * (np.eye(3) + np.ones((3, 3))), rtol=0.05, atol=3.0)
    assert np.std(believed - s) == pytest.approx(2.0, rel=0.02)
    # same seed, same draws
    a = simulate_tdoa(s, x, np.random.default_rng(9), 10.0, 2.0)
    b = simulate_tdoa(s, x, np.random.default_rng(9), 10.0, 2.0)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(tdoa_from_noise(s, x, np.zeros(4), np.zeros((4, 3)), 10.0, 2.0)[0],
                                  range_differences(s, x))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: locate(np.zeros((3, 3)), np.zeros(2)), "n >= 4"),
        (lambda: locate(np.eye(4, 3), np.zeros(2)), "range_differences"),
        (lambda: locate(np.eye(4, 3), np.array([0, np.nan, 0])), "finite"),
        (lambda: locate(np.eye(4, 3), np.zeros(3), prior=[np.nan, 0, 0]), "prior"),
        (lambda: locate(np.eye(5, 3), np.zeros(4), sigma=np.zeros(5)), "sigma"),
        (lambda: simulate_tdoa(np.eye(4, 3), [0, 0, 1], rng=0), "Generator"),
        (lambda: simulate_tdoa(np.eye(4, 3), [0, 0, 1], np.random.default_rng(), sigma_toa=-1), "sigma"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# ---------------------------------------------------------------- regressions (hostile sweep)
def _ml_cost(est, sensors, dr, sigma):
    """The maximum-likelihood TDOA cost r^T Q^-1 r of fixes (..., 3)."""
    r = np.linalg.norm(est[..., None, :] - sensors, axis=-1)
    res = dr - (r[..., :1] - r[..., 1:])
    v = np.broadcast_to(np.asarray(sigma, float) ** 2, sensors.shape[:-1])
    q = v[..., :1, None] + np.zeros(res.shape + res.shape[-1:])
    idx = np.arange(res.shape[-1])
    q[..., idx, idx] += v[..., 1:]
    return np.einsum("...i,...i->...", res, np.linalg.solve(q, res[..., None])[..., 0])


def _branch_cases(rng):
    """One consistent and one inconsistent row for every branch of locate: n = 4 general and
    coplanar, n = 6 general (Chan-Ho) and coplanar."""
    cases = {}
    for n in (4, 6):
        gen = rng.uniform(-1e4, 1e4, (n, 3))
        cop = np.c_[rng.uniform(0, 2e4, n), rng.uniform(0, 2e4, n), np.full(n, 5e3)]
        for name, s in (("general", gen), ("coplanar", cop)):
            x = np.array([3e4, 1e4, 0.0])
            good = range_differences(s, x)
            bad = good + rng.normal(0, 2e4, n - 1)  # inconsistent: no exact solution
            cases[(n, name)] = (s, x, good, bad)
    return cases


@pytest.mark.parametrize("rows", [2, 3, 5])
def test_every_branch_mixed_batch_gives_each_row_what_it_gives_alone(rows):
    # Hostile sweep, break 1: the coplanar branch broadcast its (B,) admissibility against (B, 2)
    # (an error for 3+ rows, the mirror root for 2 rows).
    rng = np.random.default_rng(rows)
    for (_n, _name), (s, x, good, bad) in _branch_cases(rng).items():
        drs = np.stack([good if i % 2 == 0 else bad for i in range(rows)])
        sb = np.broadcast_to(s, (rows,) + s.shape)
        for prior in (None, x):
            batch = locate(sb, drs, prior=prior)
            for i in range(rows):
                alone = locate(s, drs[i], prior=prior)
                np.testing.assert_allclose(batch[i], alone, rtol=1e-9, atol=1e-6)
            if prior is not None:
                assert np.linalg.norm(batch[0] - x) < 1e-3


def test_very_unequal_sigmas_solve_without_linalg_error():
    # Break 3: Chan-Ho inverted a covariance of condition 1e18 (LinAlgError: Singular matrix).
    rng = np.random.default_rng(0)
    s = rng.uniform(-1e4, 1e4, (5, 3))
    x = np.array([3e4, 2e4, 0.0])
    dr = range_differences(s, x)
    for sigma in ([1, 1e-9, 1e-9, 1, 1], [1e-9, 1, 1, 1, 1], [1e-300] * 5, [1e-300, 1, 1, 1, 1], [1e90] * 5):
        est = locate(s, dr, prior=x + 100.0, sigma=sigma)
        assert np.linalg.norm(est - x) < 1e-6 * np.linalg.norm(x), sigma


def test_no_chan_ho_outliers():
    # Break 4: ~1 in 500 noisy five-receiver fixes landed far from the maximum-likelihood fix
    # (26.7 km off, residuals up to 5.9 km, while the truth's are 5 m). The fix now never fits
    # the measurements worse than the truth does (the ML fix fits at least as well).
    rng = np.random.default_rng(1)
    n_cases = 20_000
    s = np.stack([rng.uniform(0, 2e4, (n_cases, 5)), rng.uniform(0, 1e5, (n_cases, 5)),
                  rng.uniform(5e2, 1e4, (n_cases, 5))], -1)
    x = np.c_[rng.uniform(5e4, 1e5, n_cases), rng.uniform(0, 1e5, n_cases), np.zeros(n_cases)]
    dr, believed = simulate_tdoa(s, x, rng, sigma_toa=10.0)
    est = locate(believed, dr, prior=x, sigma=np.full(5, 10.0))
    c_fix = _ml_cost(est, believed, dr, 10.0)
    c_truth = _ml_cost(x, believed, dr, 10.0)
    # Local refinement ends within rounding of a minimum: at most 0.1 (chi-square units) above
    # the truth's cost, never the thousands of the outliers.
    assert (c_fix <= c_truth + 0.1).all(), np.max(c_fix - c_truth)


def test_bad_shapes_and_dtypes_name_the_argument():
    s = np.eye(5, 3)
    with pytest.raises(ValueError, match="sigma"):
        locate(s, np.zeros(4), sigma=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="sensors"):
        locate([[0, 0, 0], [1, 0, 0], [0, 1], [0, 0, 1]], np.zeros(3))
    with pytest.raises(ValueError, match="real"):
        locate(s.astype(complex), np.zeros(4))
    with pytest.raises(ValueError, match="prior"):
        locate(s, np.zeros(4), prior=[0.0, 1.0])


def test_nearly_coplanar_four_receivers_noise_free():
    # Found in review: receivers at one altitude with 1e-4 m of jitter on 20 km baselines (the
    # sine of the solid angle ~1e-8, just above the coplanar branch) gave fixes up to 1.4 km off
    # on exact data: the closed form's quadratic carries |A^-1|^2. Newton on the TDOA equations
    # now refines such sets.
    rng = np.random.default_rng(3)
    x = np.array([3e4, 1e4, 0.0])
    worst = 0.0
    for _ in range(100):
        s = np.c_[rng.uniform(0, 2e4, 4), rng.uniform(0, 2e4, 4), 5e3 + rng.normal(0, 1e-4, 4)]
        dr = range_differences(s, x)
        mirror = x.copy()
        mirror[2] = 2 * s[:, 2].mean() - x[2]
        est = locate(s, dr, prior=x + rng.normal(0, 100, 3))
        worst = max(worst, min(np.linalg.norm(est - x), np.linalg.norm(est - mirror)))
    assert worst < 1.0, worst


def test_absurd_coordinates_are_refused():
    with pytest.raises(ValueError, match="within"):
        locate(np.eye(5, 3) * 1e150, np.zeros(4))

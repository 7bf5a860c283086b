"""Error ellipses, CEP/SEP and ns <-> m: closed forms, a Monte Carlo, mixed batches, bad input."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tdoa_env import SPEED_OF_LIGHT, cep, chi2_quantile, crlb, empirical_cep, error_ellipse, m_to_ns, ns_to_m

# chi-square quantiles at p = 0.5 and 0.9 for 1, 2, 3 degrees of freedom (tables; scipy.stats.chi2.ppf)
CHI2 = {(0.5, 1): 0.454936423119572, (0.5, 2): 1.386294361119891, (0.5, 3): 2.365973884375338,
        (0.9, 1): 2.705543454095404, (0.9, 2): 4.605170185988092, (0.9, 3): 6.251388631170325}
PHI_INV = {0.5: 0.6744897501960817, 0.9: 1.6448536269514722}  # Phi^-1((1 + p) / 2)


def test_nanoseconds_and_range_metres():
    assert SPEED_OF_LIGHT == 299_792_458.0
    assert ns_to_m(10.0) == pytest.approx(2.99792458, rel=1e-15)
    np.testing.assert_allclose(m_to_ns(ns_to_m([1.0, 33.3])), [1.0, 33.3], rtol=1e-15)
    with pytest.raises(ValueError, match="t_ns"):
        ns_to_m("10")


@pytest.mark.parametrize("p", [0.5, 0.9])
@pytest.mark.parametrize("d", [1, 2, 3])
def test_chi2_quantiles(p, d):
    assert chi2_quantile(p, d) == pytest.approx(CHI2[p, d], rel=1e-13)


@pytest.mark.parametrize("p", [0.5, 0.9])
def test_cep_meets_its_closed_forms(p):
    s = 7.0
    assert cep(s * s * np.eye(2), p) == pytest.approx(s * math.sqrt(CHI2[p, 2]), rel=1e-12)  # CEP50 = 1.1774 s
    assert cep(s * s * np.eye(3), p) == pytest.approx(s * math.sqrt(CHI2[p, 3]), rel=1e-12)  # SEP50 = 1.5382 s
    for cov in (np.diag([s * s, 0.0]), np.diag([s * s, 0.0, 0.0]), np.diag([0.0, 0.0, s * s]),
                np.diag([0.0, s * s, 1e-30])):  # one direction of error: |e| is half-normal
        assert cep(cov, p) == pytest.approx(s * PHI_INV[p], rel=1e-12)
    # a 3-D covariance with one zero eigenvalue is the 2-D one of the other two
    c2 = np.array([[9.0, 2.0], [2.0, 4.0]])
    c3 = np.zeros((3, 3))
    c3[:2, :2] = c2
    assert cep(c3, p) == pytest.approx(float(cep(c2, p)), rel=1e-12)
    assert cep(c3 + np.diag([0, 0, 25.0]), p, horizontal=True) == pytest.approx(float(cep(c2, p)), rel=1e-15)


def test_cep_and_the_ellipse_against_a_monte_carlo():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 3)) * np.array([1.0, 10.0, 100.0])
    cov = a @ a.T
    n = 400_000
    e = rng.multivariate_normal(np.zeros(3), cov, size=n)
    for p in (0.5, 0.9):
        # a quantile's standard error: sqrt(p (1 - p) / n) / density; 5 of them, in probability
        for est, horiz in ((cep(cov, p), False), (cep(cov, p, horizontal=True), True)):
            d = np.linalg.norm(e[:, :2] if horiz else e, axis=1)
            frac = float((d <= est).mean())
            assert abs(frac - p) < 5 * math.sqrt(p * (1 - p) / n), (p, horiz, frac)
            assert empirical_cep(e, p, horizontal=horiz) == pytest.approx(np.quantile(d, p), rel=1e-12)
        semi, axes = error_ellipse(cov, p)
        z = e @ axes / semi  # coordinates along the axes, in semi-axis units
        inside = float(((z * z).sum(1) <= 1).mean())
        assert abs(inside - p) < 5 * math.sqrt(p * (1 - p) / n)
        assert (np.diff(semi) <= 0).all()
        np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-12)


def test_the_1_sigma_ellipse_and_degenerate_geometry():
    semi, axes = error_ellipse(np.diag([4.0, 1.0]), 1 - math.exp(-0.5))  # the 1-sigma 2-D ellipse
    np.testing.assert_allclose(semi, [2.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(np.abs(axes), np.eye(2), atol=1e-12)
    # coplanar receivers with the emitter in their plane: an infinite CRLB -> inf, never NaN
    s = np.array([[0.0, 0, 0], [1e3, 0, 0], [0, 1e3, 0], [1e3, 1e3, 0]])
    bad = crlb(s, [500.0, 300.0, 0.0])
    assert np.isinf(cep(bad)) and np.isinf(error_ellipse(bad)[0]).all()
    assert cep(np.zeros((2, 2))) == 0.0


def _cov(draw_vals):
    a = np.array(draw_vals).reshape(3, 3)
    return a @ a.T


@settings(max_examples=25, deadline=None)
@given(st.lists(st.lists(st.floats(-100, 100), min_size=9, max_size=9), min_size=1, max_size=4),
       st.sampled_from([0.5, 0.9]))
def test_a_mixed_batch_gives_each_row_what_it_gives_alone(rows, p):
    covs = np.array([_cov(r) for r in rows] + [np.diag([1.0, 4.0, np.inf])])
    batch = cep(covs, p)
    alone = np.array([float(cep(c, p)) for c in covs])
    np.testing.assert_allclose(batch, alone, rtol=1e-12, atol=0)
    sb, ab = error_ellipse(covs, p)
    for i, c in enumerate(covs):
        si, _ = error_ellipse(c, p)
        np.testing.assert_allclose(sb[i], si, rtol=1e-12)
    # scaling the covariance by s^2 scales every radius by s
    finite = np.isfinite(batch)
    np.testing.assert_allclose(cep(covs[finite] * 9.0, p), 3.0 * batch[finite], rtol=1e-9, atol=1e-12)


def test_bad_input_names_the_argument():
    for cov, msg in ((np.eye(4), "shape"), ([[1.0, 2.0], [0.0, 1.0]], "symmetric"), (-np.eye(2), "semi-definite"),
                     (np.full((2, 2), np.nan), "NaN"), ("abc", "cov"), (np.eye(2) * (1 + 1j), "real")):
        with pytest.raises(ValueError, match=msg):
            cep(cov)
    for p in (0.0, 1.0, -0.1, True, "0.5", float("nan")):
        with pytest.raises(ValueError, match="p must be"):
            cep(np.eye(2), p)
    with pytest.raises(ValueError, match="horizontal"):
        cep(np.eye(2), horizontal=True)
    with pytest.raises(ValueError, match="errors"):
        empirical_cep(np.full((3, 2), np.nan))


@pytest.mark.parametrize("p", [1e-6, 1e-3, 0.01, 0.2])
def test_small_probabilities_of_elongated_covariances_keep_their_closed_forms(p):
    """Found in review: a midpoint rule over the angle missed the narrow peak at small p
    (CEP 65% off at p = 0.001 for a single direction of error)."""
    want = math.sqrt(2.0) * _erfinv(p)  # sigma Phi^-1((1 + p) / 2) for sigma = 1
    for cov in (np.diag([1.0, 0.0]), np.diag([0.0, 0.0, 1.0]), np.diag([1.0, 1e-30]), np.diag([1e-30, 1e-30, 1.0])):
        assert cep(cov, p) == pytest.approx(want, rel=1e-10), cov
    # isotropic at small p: sigma sqrt(q_d(p)), q_2 = -2 ln(1 - p)
    assert cep(np.eye(2), p) == pytest.approx(math.sqrt(-2.0 * math.log1p(-p)), rel=1e-12)
    # eccentric 2-D: P(|e| <= CEP) = p, by the radius's defining integral in the other order
    # (over the largest eigenvalue's coordinate numerically, a fine midpoint rule)
    l1, l2 = 1e8, 1.0
    r = float(cep(np.diag([l1, l2]), p))
    z = (np.arange(400_000) + 0.5) * (r / math.sqrt(l1)) / 400_000  # z1 in [0, r / sqrt(l1)]
    inner = np.array([math.erf(v) for v in np.sqrt(np.maximum(r * r - l1 * z * z, 0.0) / (2.0 * l2))])
    got = 2.0 * float((np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi) * inner).sum()) * (r / math.sqrt(l1)) / 400_000
    assert got == pytest.approx(p, rel=1e-6)


def _erfinv(y):
    lo, hi = 0.0, 10.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if math.erf(mid) < y else (lo, mid)
    return 0.5 * (lo + hi)


def test_chi2_quantiles_near_one_keep_their_digits():
    for q in (1e-6, 1e-10, 1e-14):
        x1 = chi2_quantile(1.0 - q, 1)
        assert math.erfc(math.sqrt(x1 / 2)) == pytest.approx(1.0 - (1.0 - q), rel=1e-9)
        assert chi2_quantile(1.0 - q, 2) == pytest.approx(-2.0 * math.log(1.0 - (1.0 - q)), rel=1e-12)
    with pytest.raises(ValueError, match="d must be"):
        chi2_quantile(0.5, True)


def test_degenerate_and_missing_samples():
    with pytest.raises(ValueError, match="semi-definite"):
        cep(np.diag([-np.inf, 1.0]))
    semi, axes = error_ellipse(np.diag([np.inf, 1.0, 1.0]))
    assert np.isinf(semi).all() and (axes == np.eye(3)).all()
    # no fix is +inf in the project: left out, as the harness's cep50_m leaves it
    assert empirical_cep(np.array([[np.inf, np.inf], [1.0, 0.0], [2.0, 0.0]])) == pytest.approx(1.5)

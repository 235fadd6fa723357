"""§7: Huber line by IRLS, EWMA, gate, confidence: closed forms and an independent optimiser."""
import numpy as np
import pytest
from scipy.optimize import least_squares

from rowpilot.errors import ShapeError
from rowpilot.nodes.edge.line import Line, confidence, ewma, gate, huber_line


def _huber_psi(r, c):
    return np.clip(r, -c, c)


def test_huber_line_ignores_gross_outliers_that_pull_least_squares_away():
    rng = np.random.default_rng(3)
    x = np.linspace(2.0, 14.5, 50)
    y = 0.8 + 0.05 * x + rng.normal(0, 0.01, x.size)
    out = rng.choice(x.size, 14, replace=False)  # 28 %: Fig. 8 kept 36 of 50 CECs
    y[out] -= rng.uniform(0.8, 1.5, out.size)  # flattened crop pulls candidates to one side
    ols_b, ols_m = np.polynomial.polynomial.polyfit(x, y, 1)
    line, w = huber_line(x, y)
    # inliers have noise 0.01 m: the robust line is within a few of its standard errors
    assert line.b == pytest.approx(0.8, abs=0.02)
    assert line.m == pytest.approx(0.05, abs=0.002)
    assert abs(ols_b + ols_m * 8 - (0.8 + 0.05 * 8)) > 0.2  # least squares is far off
    assert np.all(w[out] < 0.1) and np.all(np.delete(w, out) > 0.3)  # Gaussian inliers reach ~3σ: w ≈ 0.45


def test_huber_line_on_exact_points_returns_their_line():
    x = np.array([2.0, 3.0, 5.0, 7.5, 11.0])
    line, w = huber_line(x, -0.3 + 0.1 * x)
    assert (line.b, line.m) == pytest.approx((-0.3, 0.1), abs=1e-9)
    assert np.all(w == 1.0)


def test_huber_line_satisfies_hubers_estimating_equations_and_matches_scipy():
    rng = np.random.default_rng(11)
    x = rng.uniform(2, 14, 60)
    y = 1.0 - 0.02 * x + rng.standard_t(2, x.size) * 0.05
    k = 1.345
    line, _ = huber_line(x, y, k=k, iterations=200, scale_min=1e-9, tol=1e-13)
    r = y - line.y_at(x)
    s = np.median(np.abs(r - np.median(r))) / 0.6745
    # first-order conditions of min Σ ρ_k(r_i / s): Σ ψ(r_i / s)·[1, x_i] = 0
    psi = _huber_psi(r / s, k)
    assert abs(np.sum(psi)) < 1e-6 * x.size
    assert abs(np.sum(psi * x)) < 1e-5 * x.size
    # scipy's 'huber' loss with f_scale = k·s is the same objective at that scale
    ref = least_squares(lambda c: y - c[0] - c[1] * x, [0.0, 0.0], loss="huber", f_scale=k * s,
                        xtol=1e-14, ftol=1e-14, gtol=1e-14)
    assert (line.b, line.m) == pytest.approx(tuple(ref.x), abs=1e-6)


def test_huber_line_refuses_a_vertical_or_empty_set_with_shapes_in_the_message():
    with pytest.raises(ShapeError, match="two distinct x"):
        huber_line(np.array([3.0, 3.0]), np.array([1.0, 2.0]))
    with pytest.raises(ShapeError, match=r"\(3,\) and \(2,\)"):
        huber_line(np.zeros(3), np.zeros(2))


def test_ewma_is_equation_9_on_the_lines_parameters():
    prev, new = Line(1.0, 0.1), Line(2.0, -0.1)
    assert ewma(None, new, 0.3) == new
    out = ewma(prev, new, 0.3)
    assert (out.b, out.m) == pytest.approx((0.3 * 2.0 + 0.7 * 1.0, 0.3 * -0.1 + 0.7 * 0.1))


def test_gate_keeps_candidates_within_gamma_of_the_prediction():
    x = np.array([3.0, 5.0, 7.0, 9.0])
    y = np.array([1.0, 1.49, 0.51, 2.0])
    keep = gate(x, y, Line(1.0, 0.0), 0.5)
    assert keep.tolist() == [True, True, True, False]
    assert gate(x, y, None, 0.5).all()


def test_confidence_is_equations_11_to_14():
    x = np.array([3.0, 4.0, 5.0, 6.0])
    y = np.array([1.0, 1.1, 0.9, 1.2])
    r = np.array([0.9, 0.8, 1.0, 0.7])
    c = confidence(x, y, r, Line(1.0, 0.0), n_lines=50, gamma=0.5, w=(0.4, 0.4, 0.2))
    compliance = 1 - (0 + 0.1 + 0.1 + 0.2) / (0.5 * 4)
    assert c.model_compliance == pytest.approx(compliance)
    assert c.correlation == pytest.approx(0.85)
    assert c.valid == pytest.approx(4 / 50)
    assert c.total == pytest.approx(0.4 * compliance + 0.4 * 0.85 + 0.2 * 4 / 50)


def test_kalman_smoothing_without_process_noise_is_the_covariance_weighted_mean():
    from rowpilot.nodes.edge.line import kalman

    rng = np.random.default_rng(2)
    lines = [Line(4.0 + e, 0.01 + f) for e, f in rng.normal(0, [0.05, 0.002], (6, 2))]
    covs = [np.diag([0.05 ** 2, 0.002 ** 2]) * s for s in (1.0, 4.0, 1.0, 0.25, 2.0, 1.0)]
    est, P = None, None
    for ln, R in zip(lines, covs):
        est, P = kalman(est, P, ln, R, np.zeros((2, 2)))
    info = sum(np.linalg.inv(R) for R in covs)
    mean = np.linalg.solve(info, sum(np.linalg.inv(R) @ [ln.b, ln.m] for ln, R in zip(lines, covs)))
    assert (est.b, est.m) == pytest.approx(tuple(mean), rel=1e-9)
    assert P == pytest.approx(np.linalg.inv(info), rel=1e-9)


def test_fit_covariance_of_an_unweighted_line_is_the_textbook_one():
    from rowpilot.nodes.edge.line import fit_covariance

    rng = np.random.default_rng(4)
    x = np.linspace(6.0, 18.5, 50)
    y = 4.0 + 0.02 * x + rng.normal(0, 0.03, x.size)
    line, _ = huber_line(x, y, k=100.0)  # k large: least squares
    cov = fit_covariance(x, y, line, np.ones_like(x), 1e-9)
    r = y - line.y_at(x)
    s = np.median(np.abs(r - np.median(r))) / 0.6745
    sxx = np.sum((x - x.mean()) ** 2)
    assert cov[1, 1] == pytest.approx(s * s / sxx, rel=1e-9)
    assert cov[0, 0] == pytest.approx(s * s * (1 / x.size + x.mean() ** 2 / sxx), rel=1e-9)

"""The fit of the speed model ``v = A exp(K T) + B``, against scipy's curve_fit (a dev dependency only)."""

import math

import numpy as np
import pytest
from scipy.optimize import curve_fit

from exo_daemon.gait.cycle_detector import SpeedFitRefused, fit_speed_model, speed_from_cycle
from exo_daemon.gait.speed_calibration import CalibrationRefused, fit


def model(t, a, b, k):
    return a * np.exp(k * t) + b


def reference(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """curve_fit from the paper's values, with tolerances far tighter than its defaults."""
    p, _ = curve_fit(model, t, v, p0=(7.2, 0.2, -2.0), ftol=1e-15, xtol=1e-15, gtol=1e-15, maxfev=100000)
    return p


def normal_equations(t: np.ndarray, v: np.ndarray, p) -> np.ndarray:
    """Cosine between the residual and each column of the Jacobian: 0 at a least-squares point."""
    a, _, k = p
    u = np.exp(k * t)
    jac = np.column_stack([u, np.ones_like(u), a * t * u])
    r = model(t, *p) - v
    return np.abs(jac.T @ r) / (np.linalg.norm(jac, axis=0) * np.linalg.norm(r))


def cases(noise: float, n: int = 60):
    rng = np.random.default_rng(int(noise * 1e4) + n)
    for _ in range(6):
        true = (rng.uniform(4.0, 9.0), rng.uniform(0.1, 0.4), rng.uniform(-3.0, -1.0))
        t = rng.uniform(0.85, 1.5, n)
        yield t, model(t, *true) + noise * rng.standard_normal(n), true


def test_exact_pairs_give_the_parameters_back():
    for t, v, true in cases(0.0):
        p = fit_speed_model(t, v)
        np.testing.assert_allclose(p, true, rtol=1e-9)
        np.testing.assert_allclose(p, reference(t, v), rtol=1e-9)
    # three pairs, three parameters: through all three
    t = np.array([0.9, 1.1, 1.4])
    np.testing.assert_allclose(fit_speed_model(t, model(t, 7.2, 0.2, -2.0)), (7.2, 0.2, -2.0), rtol=1e-9)


@pytest.mark.parametrize("noise", [0.002, 0.005, 0.02])
def test_noisy_pairs_match_curve_fit(noise):
    for t, v, _ in cases(noise):
        p, ref = np.array(fit_speed_model(t, v)), reference(t, v)
        np.testing.assert_allclose(p, ref, rtol=1e-6)
        assert np.all(normal_equations(t, v, p) < 1e-11)  # a least-squares point to rounding
        sse, sse_ref = np.sum((model(t, *p) - v) ** 2), np.sum((model(t, *ref) - v) ** 2)
        assert sse <= sse_ref * (1 + 1e-12)
        default, _ = curve_fit(model, t, v, p0=(7.2, 0.2, -2.0), maxfev=20000)  # what the daemon called before
        np.testing.assert_allclose(p, default, rtol=1e-5)


def test_calibration_shaped_pairs_match_curve_fit():
    # a few strides at each of four treadmill speeds, the cycle time varying from stride to stride
    rng = np.random.default_rng(7)
    v = np.repeat([0.6, 0.8, 1.0, 1.4], 12)
    t = np.log((v - 0.2) / 7.2) / -2.0 + 0.01 * rng.standard_normal(v.size)
    p = np.array(fit_speed_model(t, v))
    np.testing.assert_allclose(p, reference(t, v), rtol=1e-6)
    f = fit(list(zip(t, v)))
    np.testing.assert_allclose((f.a, f.b, f.k), p, rtol=0)
    for speed in (0.6, 1.0, 1.4):
        assert f.predict(math.log((speed - 0.2) / 7.2) / -2.0) == pytest.approx(speed, abs=0.02)


def test_the_scan_does_not_need_a_starting_guess():
    # far from the paper's values: a steep curve and a gentle one, over other cycle times
    for true, lo, hi in (((50.0, 0.5, -6.0), 0.6, 1.2), ((1.5, -0.3, -0.4), 1.0, 3.0), ((-2.0, 1.8, 1.5), 0.5, 1.0)):
        t = np.linspace(lo, hi, 25)
        np.testing.assert_allclose(fit_speed_model(t, model(t, *true)), true, rtol=1e-8)


@pytest.mark.parametrize(
    ("t", "v", "why"),
    [
        ([1.0, 1.2], [1.0, 0.8], "at least 3"),
        ([1.0, 1.2, 1.4], [1.0, 0.8], "at least 3"),
        ([1.0, float("nan"), 1.4], [1.0, 0.8, 0.6], "finite"),
        ([1.0, 1.2, 1.4], [1.0, float("inf"), 0.6], "finite"),
        ([1.0, 0.0, 1.4], [1.0, 0.8, 0.6], "positive"),
        ([1.1, 1.1, 1.1, 1.1], [1.0, 0.8, 0.6, 1.2], "every cycle time is 1.1 s"),
        ([1.0, 1.0, 1.4, 1.4], [1.0, 0.9, 0.6, 0.5], "only 2 distinct cycle times"),
        # a step at the shortest cycle time: the residual falls for ever as K -> -infinity
        ([1.0, 2.0, 3.0, 4.0, 5.0], [2.0, 1.0, 1.0, 1.0, 1.0], "did not converge"),
        # a straight line is the model's limit K -> 0, with A and B infinite
        ([1.0, 2.0, 3.0, 4.0], [2.5, 2.0, 1.5, 1.0], "undetermined"),
    ],
)
def test_refusals(t, v, why):
    with pytest.raises(SpeedFitRefused, match=why):
        fit_speed_model(t, v)
    assert issubclass(SpeedFitRefused, ValueError)


def test_calibration_refuses_three_pairs_and_a_rising_curve():
    t = [1.3, 1.1, 0.95]
    with pytest.raises(CalibrationRefused, match="3 pairs for 3 parameters"):
        fit([(x, speed_from_cycle(x, 7.2, 0.2, -2.0)) for x in t])
    # concave: the least squares has K > 0, which the daemon's speed estimate cannot use
    t4 = np.array([0.9, 1.0, 1.2, 1.4, 1.5])
    with pytest.raises(CalibrationRefused, match="undetermined"):
        fit(list(zip(t4, model(t4, -0.1, 2.0, 1.5))))

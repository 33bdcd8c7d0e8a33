"""The Butterworth design and the steady state of the daemon's filters, against scipy (a dev
dependency only) and exact rational arithmetic."""

from fractions import Fraction

import numpy as np
import pytest
import scipy.signal

from exo_daemon.control.filters import LowPass, butterworth_lowpass, steady_state

EPS = np.finfo(float).eps
ORDERS = range(1, 7)
RATES = (250.0, 500.0, 1000.0, 2000.0)


def cutoffs(rate_hz: float) -> np.ndarray:
    return np.geomspace(0.5, 0.45 * rate_hz, 15)


def rel_err(x: np.ndarray, ref: np.ndarray) -> float:
    """Largest difference relative to the largest coefficient (coefficients may be 0)."""
    return float(np.max(np.abs(np.asarray(x) - ref)) / np.max(np.abs(ref)))


@pytest.mark.parametrize("order", ORDERS)
def test_design_matches_scipy(order):
    for rate in RATES:
        for fc in cutoffs(rate):
            b, a = butterworth_lowpass(order, fc, rate)
            b_ref, a_ref = scipy.signal.butter(order, fc, fs=rate)
            assert b.shape == a.shape == (order + 1,) and a[0] == 1.0
            assert rel_err(b, b_ref) < 1e-12 and rel_err(a, a_ref) < 1e-12, (order, rate, fc)


@pytest.mark.parametrize("order", ORDERS)
def test_design_has_unit_dc_gain_and_is_3db_down_at_the_cutoff(order):
    for rate in RATES:
        for fc in cutoffs(rate):
            b, a = butterworth_lowpass(order, fc, rate)
            if fc < rate / 100:
                continue  # the expanded polynomials, evaluated, lose digits as the poles near z = 1
            assert np.all(np.abs(np.roots(a)) < 1)  # stable
            z = np.exp(-1j * 2 * np.pi * fc / rate)  # z^-1 at the cutoff
            h = np.polyval(b[::-1], z) / np.polyval(a[::-1], z)
            assert abs(h) == pytest.approx(1 / np.sqrt(2), rel=1e-7)
            assert np.sum(b) / np.sum(a) == pytest.approx(1.0, rel=1e-7)


def exact_steady_state(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    bf, af = [Fraction(float(v)) for v in b], [Fraction(float(v)) for v in a]
    gain = sum(bf) / sum(af)
    terms = [bj - gain * aj for bj, aj in zip(bf[1:], af[1:])]
    return np.array([float(sum(terms[i:])) for i in range(len(terms))])


@pytest.mark.parametrize("order", ORDERS)
def test_steady_state_is_exact_and_matches_scipy(order):
    for rate in RATES:
        for fc in cutoffs(rate):
            b, a = butterworth_lowpass(order, fc, rate)
            zi = steady_state(b, a)
            assert rel_err(zi, exact_steady_state(b, a)) < 1e-14, (order, rate, fc)
            # scipy solves (I - A^T) zi = b[1:] - b0 a[1:] (A the companion matrix), whose
            # condition grows as the poles approach z = 1: its error, not ours, sets the bound.
            companion = np.zeros((order, order))
            companion[0] = -a[1:]
            companion[1:, :-1] = np.eye(order - 1)
            cond = np.linalg.cond(np.eye(order) - companion.T)
            assert rel_err(zi, scipy.signal.lfilter_zi(b, a)) < 1e-12 + 16 * cond * EPS, (order, rate, fc)


def test_configured_filters_match_scipy_to_1e12():
    # config/exo.yaml: filter_order 2, these cutoffs, 1000 Hz (500 Hz on a slower board)
    for order in (1, 2):
        for rate in (500.0, 1000.0):
            for fc in (8.0, 15.0, 30.0, 40.0, 150.0):
                b, a = butterworth_lowpass(order, fc, rate)
                b_ref, a_ref = scipy.signal.butter(order, fc, fs=rate)
                assert rel_err(b, b_ref) < 1e-12 and rel_err(a, a_ref) < 1e-12
                assert rel_err(steady_state(b, a), scipy.signal.lfilter_zi(b_ref, a_ref)) < 1e-12, (order, rate, fc)


def test_steady_state_holds_the_filter_still():
    b, a = butterworth_lowpass(3, 20.0, 1000.0)
    zi = steady_state(b, a)
    y, zf = scipy.signal.lfilter(b, a, np.full(50, 2.5), zi=2.5 * zi)
    # to the rounding of the coefficients (DC gain 1 +- 1e-13) and of the recursion
    np.testing.assert_allclose(y, 2.5, rtol=1e-11)
    np.testing.assert_allclose(zf, 2.5 * zi, rtol=1e-11)


def test_refusals():
    for args in ((2, 0.0, 1000.0), (2, 500.0, 1000.0), (2, -1.0, 1000.0), (2, float("nan"), 1000.0)):
        with pytest.raises(ValueError, match="cutoff"):
            butterworth_lowpass(*args)
    for order in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match="order"):
            butterworth_lowpass(order, 10.0, 1000.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rate"):
        butterworth_lowpass(2, 10.0, float("inf"))
    with pytest.raises(ValueError, match="pole at DC"):
        steady_state([1.0, 0.0], [1.0, -1.0])
    with pytest.raises(ValueError, match="same length"):
        steady_state([1.0, 0.0, 0.0], [1.0, -0.5])


@pytest.mark.parametrize("order", range(1, 5))
def test_lowpass_step_response(order):
    rate, fc = 1000.0, 10.0
    b, a = butterworth_lowpass(order, fc, rate)
    f = LowPass(fc, rate, order)
    f.reset(0.0)
    x = np.r_[np.zeros(20), np.ones(980)]
    y = np.array([f(v) for v in x])
    np.testing.assert_allclose(y, scipy.signal.lfilter(b, a, x), rtol=0, atol=1e-13)
    assert np.all(y[:20] == 0.0)
    assert y[-1] == pytest.approx(1.0, abs=1e-9)  # settled
    overshoot = y.max() - 1.0
    # a Butterworth step overshoots (order 1 not at all, order 2 by ~4 %, more with the order)
    assert (overshoot < 1e-9) if order == 1 else (0.0 < overshoot < 0.15)
    half = int(np.argmax(y >= 0.5))
    assert 20 < half < 20 + 0.1 * rate  # slower than the step, faster than 0.1 s at 10 Hz


def test_lowpass_starts_at_its_first_sample_without_ringing():
    f = LowPass(40.0, 1000.0, 4)
    out = [f(3.0) for _ in range(200)]
    np.testing.assert_allclose(out, 3.0, rtol=1e-11)

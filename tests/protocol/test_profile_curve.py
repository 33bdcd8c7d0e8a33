import numpy as np
import pytest

from exo_protocol.profile_curve import leg_phase_offset, resample, torque_at_phase, torque_curves

X = [20.0, 6.0, 40.0, 2.0, 70.0, -10.0]


def test_knots_are_hit_exactly():
    phases = [0, 20, 40, 70, 100]
    np.testing.assert_allclose(torque_at_phase(X, phases), [0, 6, 2, -10, 0], atol=1e-12)


def test_hand_computed_points():
    # Segment (0,0)->(20,6): xs=10, ys=3, k0=3/100 -> L0(5)=0.75; k1=(3-6)/100 -> L1(15)=-0.03*25+6=5.25
    np.testing.assert_allclose(torque_at_phase(X, [5, 10, 15]), [0.75, 3.0, 5.25])
    # Segment (40,2)->(70,-10): xs=55, ys=-4, k0=-6/225 -> L0(50)=-6/225*100+2
    np.testing.assert_allclose(torque_at_phase(X, [50]), [2 - 600 / 225])


def test_vectorized_matches_scalar_and_is_continuous():
    ph = np.linspace(0, 99.9, 999)
    xs = np.array([X, [10, 3, 30, 0, 60, -8]])
    np.testing.assert_allclose(torque_curves(xs, ph)[0], torque_at_phase(X, ph))
    assert np.max(np.abs(np.diff(torque_at_phase(X, ph)))) < 0.2


@pytest.mark.parametrize("bad", [[40, 1, 20, 0, 70, -5], [20, 1, 20, 0, 70, -5], [0, 1, 20, 0, 70, -5], [20, 1, 40, 0, 100, -5]])
def test_crossing_knots_raise(bad):
    with pytest.raises(ValueError, match="strictly increasing"):
        torque_at_phase(bad, [10])
    with pytest.raises(ValueError, match="strictly increasing"):
        torque_curves([bad], [10])


def test_bad_shapes_and_nan():
    with pytest.raises(ValueError, match="a list of 6 items"):
        torque_at_phase([1, 2, 3], [0])
    with pytest.raises(ValueError, match="finite"):
        torque_at_phase([20, np.nan, 40, 0, 70, -5], [0])


def test_resample_and_leg_offset():
    c = resample(X, cycle_time_s=1.2, sample_time_s=0.001)
    assert len(c) == 1200
    assert c.max() == pytest.approx(6.0, abs=1e-3)
    assert leg_phase_offset(X) == 50.0
    assert leg_phase_offset(X, fixed_offset_pct=45) == 45.0

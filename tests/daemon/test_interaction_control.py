"""The leg controller's two observers: the control's NDOB, and the learning's own on the motor's velocity."""

import math

import pytest

from exo_daemon.control.filters import LowPass
from exo_daemon.control.interaction_control import LegController
from exo_daemon.control.ndob import NDOB
from exo_daemon.settings import ExoConfig, load_exo_config
from exo_protocol.config_loader import ConfigError, build, to_dict

CFG = load_exo_config()


def _controller(**control) -> LegController:
    d = to_dict(CFG)
    d["control"].update(control)
    cfg = build(ExoConfig, d)
    return LegController(cfg.control, cfg.dynamics, cfg.actuator, 1.0 / cfg.control.rate_hz)


def _swing(k: int) -> tuple[float, float]:
    """A 1 Hz hip swing at tick ``k`` (1 ms): angle (rad), velocity (rad/s)."""
    t = k * 1e-3
    return 0.4 * math.sin(2 * math.pi * t), 0.8 * math.pi * math.cos(2 * math.pi * t)


def test_learning_observer_is_an_ndob_on_the_filtered_motor_velocity():
    """Assisting, with a stride model 20 % off: the learning's estimate is an NDOB of X
    ``learning_ndob_x`` fed the command and ``C qdot + G(q)`` of the step just ended and the
    filtered motor velocity, whatever the control's own estimate does."""
    c, d = CFG.control, CFG.dynamics
    ctl = _controller(ndob_x=0.07, learning_ndob_x=0.03)
    ref = NDOB(d.inertia, 0.03, 1e-3)
    f_q, f_qd = LowPass(c.angle_cutoff_hz, c.rate_hz, c.filter_order), LowPass(c.velocity_cutoff_hz, c.rate_hz, c.filter_order)
    u_prev = q_term_prev = 0.0
    apart = 0.0
    for k in range(1000):
        q_raw, qd_raw = _swing(k)
        q, qd = f_q(q_raw), f_qd(qd_raw)
        expect = ref.update(u_prev, q_term_prev, qd)
        u_prev = ctl.step(q_raw, qd_raw, 2.0 * math.sin(2 * math.pi * k * 1e-3), True, qd_model=1.2 * qd_raw)
        q_term_prev = d.damping * qd + d.gravity * math.sin(q)
        assert ctl.tau_hat_learning == pytest.approx(expect, abs=1e-12)
        apart = max(apart, abs(ctl.tau_hat_learning - ctl.tau_hat))
    assert apart > 1e-3 and u_prev != 0.0  # two observers, and the law acted


def test_learning_from_the_control_or_no_learning_has_one_observer():
    for ctl in (_controller(learning_observer="control"), _controller(learning_gain=0.0)):
        assert ctl.learning_ndob is None
        for k in range(200):
            q, qd = _swing(k)
            ctl.step(q, qd, 1.0, True, qd_model=1.2 * qd)
            assert ctl.tau_hat_learning == ctl.tau_hat


@pytest.mark.parametrize(("key", "value"), [("learning_observer", "measured"), ("learning_ndob_x", 0.3), ("learning_ndob_x", 0.0)])
def test_a_bad_learning_observer_setting_is_refused_by_name(key, value):
    with pytest.raises(ConfigError, match=f"control.{key}"):
        _controller(**{key: value})

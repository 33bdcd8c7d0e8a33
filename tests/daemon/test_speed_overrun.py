"""The cycle's overrun: a slowdown brings the speed down while the slower stride is walked,
steady walking is left to the estimator, a lone leg's excursion does nothing, a bad key is refused."""

import math
from pathlib import Path

import numpy as np
import pytest

from exo_daemon.gait.cycle_detector import GaitDetector, cycle_from_speed, speed_from_cycle
from exo_daemon.gait.overrun import CycleOverrun, OverrunSpeed, overrun_cycle
from exo_daemon.settings import load_exo_config

G = load_exo_config().gait
DT = 0.001
LEGS = ("left", "right")


def _walk(cycles: list[float]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Both thighs (rad) over strides of the given cycle times (s), the right leg half a cycle behind."""
    t_edges = np.concatenate([[0.0], np.cumsum(cycles)])
    t = np.arange(0.0, t_edges[-1], DT)
    i = np.searchsorted(t_edges, t, side="right") - 1
    phase = (t - t_edges[i]) / np.asarray(cycles)[i] + i  # in cycles
    q = {}
    for leg, lag in (("left", 0.0), ("right", 0.5)):
        th = 2 * math.pi * (phase - lag)
        q[leg] = 0.05 + 0.35 * (np.cos(th) + 0.15 * np.sin(2 * th))
    return t, q


def _replay(cycles: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, the detectors' mean cycle time, the overrun's cycle time) per tick."""
    t, q = _walk(cycles)
    det = {leg: GaitDetector(G, DT) for leg in LEGS}
    ov = CycleOverrun(G.hysteresis_rad, G.max_cycle_s)
    base, out = np.full(t.shape, np.nan), np.full(t.shape, np.nan)
    for k, tk in enumerate(t):
        for leg in LEGS:
            det[leg].update(tk, q[leg][k])
            ov.update(leg, tk, q[leg][k], det[leg].reference)
        cts = [d.cycle_time for d in det.values() if d.cycle_time is not None]
        if len(cts) == 2:
            base[k] = sum(cts) / 2
            out[k] = overrun_cycle(base[k], ov.floor(tk), G.speed_overrun_margin_pct)
    return t, base, out


def test_steady_walking_is_the_estimators_own():
    ct = cycle_from_speed(1.2, G.speed_a, G.speed_b, G.speed_k)
    rng = np.random.default_rng(3)
    t, base, out = _replay(list(ct * (1 + 0.01 * rng.standard_normal(14))))
    late = t > 6
    assert np.nanmax(np.abs(out[late] - base[late])) < 1e-9


def test_a_slower_stride_brings_the_speed_down_while_it_is_walked():
    fast = cycle_from_speed(1.2, G.speed_a, G.speed_b, G.speed_k)
    slow = cycle_from_speed(0.84, G.speed_a, G.speed_b, G.speed_k)  # a stop's slowing stride: 70 % of the pace
    cycles = [fast] * 10 + [slow] * 2
    t, base, out = _replay(cycles)
    t0 = sum(cycles[:10])  # the slow stride's heel strike
    during = (t > t0 + 0.5 * slow) & (t < t0 + slow)  # the second half of the first slow stride
    v_base = speed_from_cycle(float(np.nanmean(base[during])), G.speed_a, G.speed_b, G.speed_k)
    v_out = np.array([speed_from_cycle(c, G.speed_a, G.speed_b, G.speed_k) for c in out[during]])
    assert v_base > 1.1  # the estimator still reads the old pace
    assert v_out.min() < 1.0 and v_out[-1] < v_out[0]  # the overrun has brought it down, and goes on
    assert np.all(np.isfinite(out[t > 5]))
    active = during & (out > base)
    both = active[1:] & active[:-1]
    assert both.sum() > 100 and np.max(np.abs(np.diff(out)[both])) <= 1.01 * DT  # while it acts, it grows as time does


def _cross(ov: CycleOverrun, leg: str, t: float, down: bool) -> None:
    """``leg``'s angle crosses a reference of 0 at ``t`` (s): armed beyond the hysteresis just before."""
    ov.update(leg, t - 0.1, 0.3 if down else -0.3, 0.0)
    ov.update(leg, t, -0.3 if down else 0.3, 0.0)


def test_one_legs_long_half_is_not_an_overrun():
    ov = CycleOverrun(0.05, 2.5)
    for leg in LEGS:
        ov.update(leg, 0.0, 0.3, 0.0)
    for k in range(1, 5):  # both legs crossing every 0.5 s
        for leg in LEGS:
            _cross(ov, leg, 0.5 * k, down=k % 2 == 1)
    assert ov.floor(2.4) == pytest.approx(0.9)  # since the crossing before the last (1.5 s)
    _cross(ov, "left", 2.5, down=True)  # the left crosses on time, the right does not
    assert ov.floor(2.9) == pytest.approx(0.9)  # the left's 0.9 s since 2.0 s is the smaller: the right alone is no overrun
    ov.forget()
    assert ov.floor(3.0) is None
    assert overrun_cycle(1.0, None, 3.0) == 1.0 and overrun_cycle(1.0, 1.02, 3.0) == 1.0
    assert overrun_cycle(1.0, 1.3, 3.0) == pytest.approx(1.3 / 1.03)


def test_the_speed_does_not_jump_back_when_the_overrun_lets_go():
    os_ = OverrunSpeed(G, DT)
    ct = 1.0
    v_base = speed_from_cycle(ct, G.speed_a, G.speed_b, G.speed_k)
    assert os_.speed(v_base, ct, 1.0) == (v_base, ct)  # no overrun: the estimator's
    out = [os_.speed(v_base, ct, 1.0 + k * DT)[0] for k in range(300)]  # the cycle runs 0.3 s long
    assert out[-1] < v_base - 0.2 and max(np.diff(out)) <= 1e-12  # it came down, never up
    back = [os_.speed(v_base, ct, 0.5)[0] for _ in range(1000)]  # a crossing: the floor is short again
    rises = np.diff([out[-1], *back])
    assert rises.max() <= G.speed_overrun_recovery_mps2 * DT + 1e-12  # a ramp, not a step
    assert back[-1] == v_base and os_.v is None  # back to the estimator's, and done
    os_.speed(v_base, ct, 1.3)
    os_.forget()
    assert os_.speed(v_base, ct, None) == (v_base, ct)


def test_bad_overrun_margin_is_refused_naming_the_key(tmp_path):
    text = (Path(__file__).resolve().parents[2] / "config" / "exo.yaml").read_text()
    p = tmp_path / "exo.yaml"
    p.write_text(text.replace("speed_overrun_margin_pct: 3.0", "speed_overrun_margin_pct: -2"))
    from exo_protocol.config_loader import ConfigError

    with pytest.raises(ConfigError, match="gait.speed_overrun_margin_pct"):
        load_exo_config(p)

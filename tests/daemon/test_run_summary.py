"""The run's tracking figures: what they count, and NaN for what was not there to count."""

import math

from exo_daemon.control.observers import LegSample, TickSample
from exo_daemon.control.run_summary import RunSummary


def _tick(t: float, tau_true: float | None) -> TickSample:
    leg = LegSample(q=0.0, qd=0.0, tau_d=1.0, tau_hat=0.9, u=1.0, current=0.1, temperature=30.0, tau_true=tau_true)
    return TickSample(t=t, state="assist", phase=10.0, cycle_time=1.0, speed=1.0, legs={"left": leg, "right": leg})


def test_true_torque_figures_count_only_ticks_that_have_one():
    with_truth, without = RunSummary(settle_s=0.0), RunSummary(settle_s=0.0)
    for k in range(100):
        with_truth.offer(_tick(k * 1e-3, 1.2 if k % 2 else None))
        without.offer(_tick(k * 1e-3, None))
    f = with_truth.figures()
    assert math.isclose(f["rmse_estimate_vs_desired_nm"], 0.1)
    assert math.isclose(f["rmse_true_vs_desired_nm"], 0.2) and math.isclose(f["rmse_estimate_vs_true_nm"], 0.3)
    g = without.figures()  # hardware: no true torque, no figure (not 0)
    assert math.isclose(g["rmse_estimate_vs_desired_nm"], 0.1)
    assert math.isnan(g["rmse_true_vs_desired_nm"]) and math.isnan(g["rmse_estimate_vs_true_nm"])

"""The panel's telemetry handling without a browser: wire checks, batches by column name, the window."""

import numpy as np
import pytest

from exo_panel.panel import COL, PanelData, batch_array, thin_rows
from exo_pbbo.session.felt_torque import FeltTorque
from exo_protocol import wire
from exo_protocol.profile_curve import torque_curves
from tests.helpers import wait_for
from tests.panel.scripted import PARAMS, base_status


def _telemetry(columns, rows) -> bytes:
    return wire.encode(wire.Telemetry(columns=columns, rows=rows), validate=False)


def test_a_ragged_or_doubled_telemetry_batch_is_refused_with_why():
    with pytest.raises(wire.ProtocolError, match=r"rows\[1\]: has 1 entries, but columns name 2"):
        wire.decode(_telemetry(["t", "phase"], [[0.0, 1.0], [0.1]]), wire.Telemetry)
    with pytest.raises(wire.ProtocolError, match="twice"):
        wire.decode(_telemetry(["t", "t"], [[0.0, 1.0]]), wire.Telemetry)
    ok = wire.decode(_telemetry(["t", "phase"], [[0.0, None]]), wire.Telemetry)
    assert ok.rows == [[0.0, None]]


def test_batches_are_read_by_column_name_and_none_is_nan():
    b = batch_array(["speed", "extra", "t"], [[1.2, 9.0, 5.0], [None, 9.0, 5.005]])
    assert b.shape == (2, len(COL))
    assert b[:, COL["t"]].tolist() == [5.0, 5.005]
    assert b[0, COL["speed"]] == 1.2 and np.isnan(b[1, COL["speed"]])
    assert np.isnan(b[:, COL["phase"]]).all()  # not sent: not drawn
    with pytest.raises(ValueError, match="'t'"):
        batch_array(["phase"], [[3.0]])
    assert batch_array(["t"], []).shape == (0, len(COL))


def test_the_window_keeps_the_newest_rows_and_drops_whole_old_batches():
    d = PanelData(window_rows=50)
    t = 0
    for n in (30, 30, 30, 7, 0, 40):
        batch = np.full((n, len(COL)), np.nan)
        batch[:, COL["t"]] = np.arange(t, t + n)
        t += n
        with d.lock:
            d.add_rows(batch)
            rows = d.rows()
        assert len(rows) == min(t, 50)
        assert rows[-1, COL["t"]] == t - 1
        assert np.all(np.diff(rows[:, COL["t"]]) == 1.0)
        assert d.n_rows - len(d.batches[0]) < 50  # nothing kept that the window cannot show
    assert d.samples_received == t
    assert PanelData(10).rows().shape == (0, len(COL))


def test_felt_torque_ignores_a_batch_without_its_columns():
    f = FeltTorque()
    f.start()
    f.on_telemetry(wire.Telemetry(columns=["t", "phase"], rows=[[0.0, 10.0]]))
    f.on_telemetry(wire.Telemetry(columns=["phase", "tau_true_l", "tau_hat_l"], rows=[[10.0, None, 2.0]], profile_positive="flexion"))
    curve = f.stop()
    assert np.allclose(curve, 2.0)  # only the second batch, its NDOB estimate for lack of truth


def test_felt_torque_and_the_panel_read_joint_torques_in_the_profiles_convention():
    """The daemon's torques are flexion +; with ``extension`` a profile's +3 Nm arrives as -3 Nm."""
    cols = ["t", "phase", "tau_true_l", "tau_hat_l", "tau_d_l"]
    tel = wire.decode(wire.encode(wire.Telemetry(columns=cols, rows=[[0.0, 10.0, -3.0, -2.9, -3.0]])), wire.Telemetry)
    assert tel.profile_positive == "extension"  # the default, as the shipped exo.yaml
    f = FeltTorque()
    f.start()
    f.on_telemetry(tel)
    assert np.allclose(f.stop(), 3.0)  # the truth, back in the profile's convention
    d = PanelData(window_rows=10)
    with d.lock:
        d.add_rows(batch_array(tel.columns, tel.rows), 1.0, tel.profile_positive)
        assert d.snapshot(2.0).profile_positive == "extension"
        d.add_rows(batch_array(tel.columns, tel.rows), 1.5, "flexion")
        assert d.snapshot(2.0).profile_positive == "flexion"
    with pytest.raises(wire.ProtocolError, match="profile_positive"):
        wire.decode(wire.encode(wire.Telemetry(columns=["t"], rows=[], profile_positive="up"), validate=False), wire.Telemetry)


def test_thin_rows_keeps_the_newest_and_at_most_the_limit():
    rows = np.arange(1601.0)[:, None]
    out = thin_rows(rows, 400)
    assert len(out) <= 400 and out[-1, 0] == 1600.0 and np.all(np.diff(out[:, 0]) == 5.0)
    assert len(thin_rows(rows[:300], 400)) == 300
    assert len(thin_rows(rows[:801], 400)) == 267 and thin_rows(rows[:801], 400)[-1, 0] == 800.0
    with pytest.raises(ValueError, match="max_rows"):
        thin_rows(rows, 0)


def test_panel_data_tells_a_daemon_restart_and_when_each_latest_event_was_first_heard():
    d = PanelData(10)
    with d.lock:
        d.keep("status", base_status(), 1.0)  # no process named: nothing to compare
        d.keep("status", base_status(pid=40, started=5000.0, events=["t=1.00s started"]), 2.0)
        d.keep("status", base_status(pid=40, started=5000.0, events=["t=1.00s started"]), 3.0)
        first = d.snapshot(3.5)
        d.keep("status", base_status(pid=40, started=5100.0, events=["t=0.50s started", "t=2.00s laptop lost"]), 4.0)
        d.keep("status", base_status(pid=40, started=5100.0, events=["t=0.50s started", "t=2.00s laptop lost"]), 5.0)
        later = d.snapshot(5.5)
    assert first.restarted_at is None and first.event_at == 2.0
    assert later.restarted_at == 4.0 and later.event_at == 4.0  # the same pid, another start: a new process


def test_the_live_torque_plots_draw_the_daemons_torques_in_the_profiles_convention(scripted_panel):
    """The scripted daemon sends flexion-positive torques (``tau_d = -profile`` with
    ``extension``): the panel's live "desired" line is the profile's own values again."""
    curve = np.round(torque_curves([PARAMS], [float(p) for p in range(101)])[0], 3)
    view = scripted_panel.views[0]

    def desired() -> np.ndarray:
        with view.lock:
            data = view.torque["l"].data
        return np.round(np.asarray(data[1], dtype=float), 3) if len(data) > 1 and len(data[1]) > 3 else np.zeros(0)

    wait_for(lambda: len(desired()) > 3, what="the live torque plot drawn")
    d = desired()
    assert np.isin(d, curve, assume_unique=False).all(), (d, curve)
    assert np.abs(d).max() > 1.0 and not np.isin(d[np.abs(d) > 1.0], -curve).all()
    title = "Left hip: interaction torque (Nm, + extension)"  # while the telemetry is fresh (a loaded machine can stall it)
    wait_for(lambda: view.torque["l"].title == title, what=f"the title {title!r}")

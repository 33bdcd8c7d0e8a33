"""The GUI of one viser server: the experimenter's panel, or the read-only observer's.

Layout (viser's dockable panels): the live plots in a panel docked left, the state and every
action in the main panel docked right (``PanelSettings.panel_width_px`` wide), the exo in 3D
in the canvas between them. The main panel reads top down: banners (one colour per state),
the big numbers, the e-stop, then tabs: Session (what is walked, vote, pause, try again, progress), Exo
(assistance, profile mode, wearer), Profiles (each speed's curve and numbers, edit or
delete a row), Group (every exo the panel hears of; the experimenter's server opens one).
The observer's server builds the same view without :class:`Actions`: no button, form or
callback that could command anything exists there.

:meth:`View.refresh` sends only what changed: HTML when its text differs, plots when new
telemetry arrived (or their staleness changed), a button's state when it flips.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import viser
from viser import uplot

from exo_panel import render
from exo_panel.data import COL, Snapshot
from exo_panel.scene import ExoScene
from exo_panel.settings import PanelSettings
from exo_panel.situation import Situation, fmt_age, wearer_name
from exo_protocol import wire
from exo_protocol.fleet import FleetRow
from exo_protocol.profile_curve import torque_curves
from exo_protocol.torque_convention import DEFAULT_PROFILE_POSITIVE, joint_sign

PHASE = np.linspace(0.0, 100.0, 201).astype(np.float32)
MAX_PAST = 60  # past proposals drawn (the latest)
OFFSCREEN = -1000.0  # Nm, far below the plots' fixed range (uPlot's scales break on NaN)
TORQUE_RANGE = [-16.0, 12.0]  # Nm: every torque plot on one fixed scale (the safe bounds' span)
GREY = "#ced4da"
ESTOP_NOTE_S = 3.0  # s "E-stop sent" stays at least; then until the daemon is out of its fault
NEW_ROW = "new row"
DEFAULT_WEARER = "(default table)"
PARAM_LABELS = ("a1 (%)", "b1 (Nm)", "a2 (%)", "b2 (Nm)", "a3 (%)", "b3 (Nm)")
# Speeds' curves: a colour and a dash each, so rows stay apart without colour vision.
SPEED_COLOURS = ("#1864ab", "#2b8a3e", "#e8590c", "#862e9c", "#c2255c", "#0b7285", "#5c940d", "#495057")
SPEED_DASHES: tuple[tuple[float, ...] | None, ...] = (None, (12, 6), (3, 4), (16, 4, 3, 4))


def _assign(handle: Any, value: object) -> None:
    """Set an input's value (viser's typing hides the setter of some handles' ``value``)."""
    handle.value = value


def _f32(*arrays: Any) -> tuple[np.ndarray, ...]:
    """Plot data as float32: half the bytes of float64 to every browser."""
    return tuple(np.asarray(a, dtype=np.float32) for a in arrays)


def _axes(x_label: str, y_label: str = "Nm") -> tuple[uplot.Axis, ...]:
    """Axes labelled in units, in a font read across a room."""
    font, bold = "15px sans-serif", "bold 15px sans-serif"
    return (
        uplot.Axis(label=x_label, font=font, labelFont=bold, size=46, labelSize=22),
        uplot.Axis(label=y_label, font=font, labelFont=bold, size=58, labelSize=22),
    )


Line = tuple[str, str, "tuple[float, ...] | None", float]  # label, colour, dash, width
TORQUE_LINES: tuple[Line, ...] = (
    ("desired", "#212529", None, 3.0),
    ("estimated (NDOB)", "#1c7ed6", (12.0, 6.0), 2.5),
    ("motor command", "#e8590c", (2.0, 5.0), 2.0),
)
PAIR_LINES: tuple[Line, ...] = (
    ("A", render.OPTION_COLOUR["A"], None, 3.0),
    ("B", render.OPTION_COLOUR["B"], (12.0, 6.0), 3.0),
)
PROFILE_LINES: tuple[Line, ...] = (("active profile", "#2b8a3e", None, 3.0), ("now", "#c92a2a", None, 0.0))


def series_of(x_label: str, lines: tuple[Line, ...], stale: bool = False) -> tuple[uplot.Series, ...]:
    """uPlot series for ``lines`` (grey while ``stale``); width 0 draws points only."""
    out: list[Any] = [{"label": x_label}]
    for label, colour, dash, width in lines:
        c = GREY if stale else colour
        if width <= 0:
            out.append({"label": label, "stroke": c, "width": 0, "points": {"show": True, "size": 14, "fill": c}})
            continue
        line: dict[str, Any] = {"label": label, "stroke": c, "width": width}
        if dash is not None:
            line["dash"] = dash
        out.append(line)
    return tuple(out)


def torque_series(stale: bool) -> tuple[uplot.Series, ...]:
    """A hip's live lines: desired solid black, estimated dashed blue, motor dotted orange
    (all grey while stale)."""
    return series_of("time", TORQUE_LINES, stale)


def _offscreen(n_lines: int, x: np.ndarray = PHASE) -> tuple[np.ndarray, ...]:
    """uPlot data: ``x`` and ``n_lines`` lines drawn off-screen (no data yet, or none any more)."""
    return _f32(x, *([np.full(len(x), OFFSCREEN)] * n_lines))


def _placeholder_series(label: str) -> tuple[uplot.Series, ...]:
    """Series of a plot with nothing to draw yet: one pale line named ``label`` ('none yet', 'no rows')."""
    return ({"label": "phase"}, {"label": label, "stroke": "#dddddd", "width": 1})


def _torque_plot(
    gui: viser.GuiApi,
    series: tuple[Any, ...],
    title: str,
    aspect: float,
    x: np.ndarray = PHASE,
    x_range: tuple[float, float] = (0.0, 100.0),
    x_label: str = "gait phase (%)",
) -> viser.GuiUplotHandle:
    """A uPlot of torque (Nm, the panel's fixed range) against ``x``, every line off-screen until data come.

    No legend: the HTML legend above each plot says which line is which.
    """
    return gui.add_uplot(
        data=_offscreen(len(series) - 1, x),
        series=series,
        title=title,
        scales={"x": {"time": False, "range": list(x_range)}, "y": {"auto": False, "range": TORQUE_RANGE}},
        axes=_axes(x_label),
        legend={"show": False},
        aspect=aspect,
    )


class Actions(Protocol):
    """What the experimenter's view asks of the panel (:class:`exo_panel.panel.Panel`)."""

    def click(self, area: str, op: str, arg: str) -> Callable[[viser.GuiEvent], None]:
        """A button's callback that carries out ``area``/``op`` (``arg``) and shows its outcome."""
        ...

    def on_estop(self, event: viser.GuiEvent) -> None:
        """The e-stop button's callback."""
        ...

    def latest_table(self) -> wire.Table | None:
        """The daemon's latest table (its rows fill the form)."""
        ...


class View:
    """Every GUI element of one server and how it is refreshed.

    With ``actions`` it is the experimenter's view, its buttons calling them; without, the
    observer's, which holds nothing that could command the exo.
    """

    def __init__(self, server: viser.ViserServer, settings: PanelSettings, actions: Actions | None) -> None:
        self.server = server
        self.s = settings
        self.controls = actions is not None
        self.lock = threading.Lock()  # the refresh thread and click callbacks both write here
        self._sent: dict[str, object] = {}
        s = settings
        gui = server.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_logo=False, show_share_button=False)
        gui.main_panel.dock_right()
        gui.main_panel.set_width(s.panel_width_px)
        self.scene = ExoScene(server)

        # --- live plots, docked left --------------------------------------------------------
        live = gui.add_panel()
        with live.add_tab("Live", viser.Icon.WALK):
            gui.add_html(
                '<div class="exo-head">3D: the thighs at their measured hip angles; arrows: the interaction torque'
                " the wearer feels (NDOB estimate), 2 cm per Nm, <b style='color:#2f9e44'>green forward (flexion)</b>,"
                " <b style='color:#e8590c'>orange back (extension)</b>.</div>"
            )
            gui.add_html(render.legend(list(TORQUE_LINES)))
            self.torque = {}
            for leg, name in (("l", "Left"), ("r", "Right")):
                self.torque[leg] = _torque_plot(
                    gui,
                    torque_series(False),
                    self._torque_title(name, None),
                    1.75,
                    x=np.array([0.0]),
                    x_range=(-s.window_s, 0.0),
                    x_label="seconds before now",
                )
            gui.add_html(render.legend(list(PROFILE_LINES)))
            self.profile_plot = _torque_plot(
                gui, series_of("gait phase", PROFILE_LINES), "Active profile (desired torque) against gait phase", 1.75
            )
        live.dock_left()
        live.set_width(s.plots_width_px)

        # --- the main panel: state first --------------------------------------------------------
        gui.add_html(render.CSS)
        self.icon_css = gui.add_html("")  # the title bar's connection icon, coloured by the exo's link
        self.head = gui.add_html(self._head(s.device_id))
        self.banner = gui.add_html("")
        self.tiles = gui.add_html("")
        self.buttons: dict[str, viser.GuiButtonHandle] = {}
        self.estop: viser.GuiButtonHandle | None = None
        self.reset: viser.GuiButtonHandle | None = None
        self.results: dict[str, viser.GuiHtmlHandle] = {}
        self.why: dict[str, viser.GuiHtmlHandle] = {}
        if actions is not None:
            self.estop = gui.add_button("E-STOP", color="red")
            self.estop.on_click(actions.on_estop)
            self.why["estop"] = gui.add_html("")
            self.results["estop"] = gui.add_html("")
        tabs = gui.add_tab_group()
        with tabs.add_tab("Session", viser.Icon.WALK):
            # The headline, then the vote (the day's most frequent action), then its progress.
            self.session_html = gui.add_html("")
            if actions is not None:
                self._session_controls(gui, actions)
            self.progress_html = gui.add_html("")
            gui.add_html(render.legend(list(PAIR_LINES)))
            self.pair_plot = _torque_plot(gui, series_of("phase", PAIR_LINES), "The pair now: desired torque against gait phase", 1.9)
            self.past_plot = _torque_plot(
                gui,
                _placeholder_series("none yet"),
                "Every proposal of this session (later: darker)",
                1.9,
            )
        with tabs.add_tab("Exo", viser.Icon.BOLT):
            self.exo_html = gui.add_html("")
            if actions is not None:
                self._exo_controls(gui, actions)
        with tabs.add_tab("Profiles", viser.Icon.ADJUSTMENTS_HEART):
            self.table_head = gui.add_html("")
            self.table_legend = gui.add_html("")
            self.table_plot = _torque_plot(
                gui,
                _placeholder_series("no rows"),
                "Each speed's profile: desired torque against gait phase",
                1.9,
            )
            self.table_html = gui.add_html("")
            if actions is not None:
                self._table_controls(gui, actions)
        with tabs.add_tab("Group", viser.Icon.USERS):
            self.fleet_html = gui.add_html("")
            if actions is not None:
                gui.add_html('<div class="exo-h">Open another exo (its e-stop and buttons then act on it)</div>')
                self.exo_pick = gui.add_dropdown("Exo", (s.device_id,), initial_value=s.device_id)
                self._button(gui, "open_exo", "Open this exo", "indigo", viser.Icon.EYE, actions.click("fleet", "open", ""))
                self.results["fleet"] = gui.add_html("")
            else:
                gui.add_html("<div class='exo-why'>This view shows the exo its panel has open; the panel's own port opens another.</div>")
        if self.controls:
            gui.add_html(self._button_css())
        self._session_key: tuple | None = None
        self._past_key: tuple | None = None
        self._table_key: tuple | None = None
        self._stale: bool | None = None
        self._pose_at = -np.inf  # when the 3D pose was last sent (time.monotonic())
        self._result_at: dict[str, float] = {}  # area -> when its result was shown (time.monotonic())
        self._restarted_at: float | None = None  # the daemon restart last seen

    # --- controls (the experimenter's server only) -------------------------------------------
    def _button(self, gui: viser.GuiApi, key: str, label: str, color: Any, icon: Any, on_click: Callable[[viser.GuiEvent], None]) -> None:
        b = gui.add_button(label, color=color, icon=icon, disabled=True)
        b.on_click(on_click)
        self.buttons[key] = b

    def _session_controls(self, gui: viser.GuiApi, p: Actions) -> None:
        gui.add_html('<div class="exo-h">Vote: which felt better?</div>')
        for o in ("A", "B"):
            self._button(gui, f"vote{o}", f"Prefer {o}", render.OPTION_BUTTON[o], viser.Icon.THUMB_UP, p.click("session", "vote", o))
        self._button(gui, "votenone", "No preference", "dark", viser.Icon.EQUAL, p.click("session", "vote", "none"))
        self.why["session"] = gui.add_html("")
        self.results["session"] = gui.add_html("")
        # Pause before try again: both in view with the vote on a 1080 px screen.
        gui.add_html('<div class="exo-h">Pause and breaks</div>')
        self._button(
            gui, "pause_table", "Pause: assist with the table", "teal", viser.Icon.PLAYER_PAUSE, p.click("session", "pause", "table")
        )
        self._button(gui, "pause_off", "Pause: no torque", "teal", viser.Icon.PLAYER_PAUSE, p.click("session", "pause", "off"))
        self._button(gui, "resume", "Resume", "green", viser.Icon.PLAYER_PLAY, p.click("session", "resume", ""))
        self.why["pause"] = gui.add_html("")
        gui.add_html('<div class="exo-h">Walk an option again (no vote)</div>')
        for o in ("A", "B"):
            self._button(gui, f"try{o}", f"Try {o} again", "gray", viser.Icon.REPEAT, p.click("session", "try", o))
        self.why["try"] = gui.add_html("")

    def _exo_controls(self, gui: viser.GuiApi, p: Actions) -> None:
        gui.add_html('<div class="exo-h">Assistance</div>')
        self._button(gui, "assist", "Assist on", "green", viser.Icon.POWER, p.click("exo", "state", "assist"))
        self._button(gui, "off", "Assist off", "gray", viser.Icon.BOLT_OFF, p.click("exo", "state", "off"))
        self._button(gui, "reset", "Reset fault", "orange", viser.Icon.REFRESH, p.click("exo", "state", "reset"))
        gui.add_html('<div class="exo-h">Profile the exo assists with</div>')
        self._button(gui, "mode_table", "Wearer's table", "blue", None, p.click("exo", "apply", "table"))
        self._button(gui, "mode_transparent", "Transparent (zero interaction torque)", "cyan", None, p.click("exo", "apply", "transparent"))
        self._button(gui, "mode_off", "Profile off", "gray", None, p.click("exo", "apply", "off"))
        gui.add_html('<div class="exo-h">Wearer</div>')
        self.wearer_pick = gui.add_dropdown("Wearer", (DEFAULT_WEARER,), disabled=True)
        self._button(gui, "wearer", "Select this wearer", "indigo", viser.Icon.USER_CHECK, p.click("exo", "wearer", ""))
        self.why["exo"] = gui.add_html("")
        self.results["exo"] = gui.add_html("")

    def _table_controls(self, gui: viser.GuiApi, p: Actions) -> None:
        gui.add_html('<div class="exo-h">Edit a row (the daemon checks it by its own rules)</div>')
        self.row_pick = gui.add_dropdown("Row", (NEW_ROW,), disabled=True)
        self.row_pick.on_update(lambda _e: self._fill_row(p.latest_table()))
        # Floats with two decimals (viser keeps an int-valued input an int, and rounds to the step).
        self.row_speed = gui.add_number("speed (m/s)", 1.0, step=0.01, disabled=True)
        start = (15.0, 5.0, 35.0, 1.0, 65.0, -8.0)
        self.row_params = [gui.add_number(label, v, step=0.01, disabled=True) for label, v in zip(PARAM_LABELS, start)]
        self._button(gui, "save_row", "Save row", "green", viser.Icon.DEVICE_FLOPPY, p.click("table", "save", ""))
        self._button(gui, "delete_row", "Delete row", "red", viser.Icon.TRASH, p.click("table", "delete", ""))
        self.why["table"] = gui.add_html("")
        self.results["table"] = gui.add_html("")

    def _button_css(self) -> str:
        """Styles per button (by its element id): a tall e-stop; "try again" outlined in its
        option's colour, "prefer" filled and large: the two never look alike."""

        def sel(b: viser.GuiButtonHandle) -> str:  # an id may start with a digit: no '#id' selector
            return f'[id="{b._impl.uuid}"]'

        rules = []
        tight, compact = [], []  # a 1080 px screen, a laptop's (render.CSS's media queries)
        if self.estop is not None:
            rules.append(f"{sel(self.estop)} {{ height: 64px !important; font-size: 26px !important; font-weight: 800 !important; }}")
            tight.append(f"{sel(self.estop)} {{ height: 58px !important; }}")
            compact.append(f"{sel(self.estop)} {{ height: 52px !important; font-size: 23px !important; }}")
        for o in ("A", "B"):
            c = render.OPTION_COLOUR[o]
            tri, vote = sel(self.buttons[f"try{o}"]), sel(self.buttons[f"vote{o}"])
            rules.append(
                f"{tri}:not(:disabled):not([data-disabled]) {{ background: #ffffff !important; color: {c} !important;"
                f" border: 2px dashed {c} !important; }}"
            )
            rules.append(f"{vote} {{ height: 54px !important; font-size: 21px !important; font-weight: 800 !important; }}")
            tight.append(f"{vote} {{ height: 48px !important; }}")
            compact.append(f"{vote} {{ height: 44px !important; font-size: 19px !important; }}")
        compact.append(f"{sel(self.buttons['votenone'])} {{ height: 38px !important; font-size: 17px !important; }}")
        rules.append(f"{sel(self.buttons['votenone'])} {{ height: 46px !important; font-size: 18px !important; }}")
        tight.append(f"{sel(self.buttons['votenone'])} {{ height: 42px !important; }}")
        rules.append("@media (max-height: 1100px) {\n" + "\n".join(tight) + "\n}")
        rules.append("@media (max-height: 820px) {\n" + "\n".join(compact) + "\n}")
        return "<style>" + "\n".join(rules) + "</style>"

    def _fill_row(self, t: wire.Table | None) -> None:
        """The form shows the chosen row's numbers from ``t`` (a new row keeps what is typed)."""
        if t is None or self.row_pick.value == NEW_ROW:
            return
        for r in t.rows:
            if f"{r.speed_mps:.2f} m/s" == self.row_pick.value:
                _assign(self.row_speed, round(r.speed_mps, 3))
                for h, v in zip(self.row_params, r.params):
                    _assign(h, round(v, 3))

    def form_row(self) -> tuple[float, list[float]]:
        """The speed and parameters typed into the form."""
        return float(self.row_speed.value), [float(h.value) for h in self.row_params]

    def picked_exo(self) -> str:
        """The exo chosen in the Group tab ('' when none)."""
        return str(self.exo_pick.value or "")

    def picked_wearer(self) -> str:
        v = self.wearer_pick.value
        return "" if v == DEFAULT_WEARER else str(v)

    def picked_row_speed(self) -> float | None:
        """The chosen row's speed (None for a new row)."""
        v = self.row_pick.value
        return None if v == NEW_ROW else float(str(v).split()[0])

    def show_result(self, area: str, ok: bool, title: str, text: str) -> None:
        with self.lock:
            if area in self.results:
                self._result_at[area] = time.monotonic()
                self._html(self.results[area], f"result:{area}", render.result(ok, title, text))

    def _expire_results(self, snap: Snapshot, sit: Situation) -> None:
        """Let go of outcomes that no longer hold: those of the exo's actions and the e-stop once
        the daemon restarted (they were the old process's), and "E-stop sent" once the daemon,
        online, is out of the fault it made (reset) a few seconds after it was sent."""
        if snap.restarted_at != self._restarted_at:
            self._restarted_at = snap.restarted_at
            for area in ("estop", "exo"):
                if area in self.results and self._result_at.get(area, np.inf) < (snap.restarted_at or -np.inf):
                    self._clear_result(area)
        at = self._result_at.get("estop")
        st = snap.status
        if at is not None and sit.online and st is not None and st.state != "fault" and snap.now - at > ESTOP_NOTE_S:
            self._clear_result("estop")

    def _clear_result(self, area: str) -> None:
        self._result_at.pop(area, None)
        self._html(self.results[area], f"result:{area}", "")

    # --- another exo ---------------------------------------------------------------------------
    def _head(self, device_id: str) -> str:
        title = "exo-pbbo panel" if self.controls else "exo-pbbo observer (read-only)"
        return f'<div class="exo-head"><b>{title}</b> · exo <b data-exo-open="{render.esc(device_id)}">{render.esc(device_id)}</b></div>'

    def opened(self, device_id: str) -> None:
        """Another exo is shown from now on: its name in the head, and nothing drawn of the last one kept."""
        with self.lock:
            self.s = dataclasses.replace(self.s, device_id=device_id)
            self._html(self.head, "head", self._head(device_id))
            self._session_key = self._past_key = self._table_key = ("another exo",)  # none of them: redrawn at the next refresh
            self._stale = None
            self._restarted_at = None
            for h in self.torque.values():  # the last exo's curves go now; the new one's come with its telemetry
                h.data = _offscreen(len(TORQUE_LINES), np.array([0.0]))
            self.profile_plot.data = _offscreen(len(PROFILE_LINES))
            for area in [a for a in self._result_at if a not in ("fleet", "estop")]:  # an e-stop's outcome names its exo: kept
                self._clear_result(area)
            self._sent.pop("selected_wearer", None)
            if self.controls and self.exo_pick.value != device_id:
                if device_id not in self.exo_pick.options:
                    self.exo_pick.options = (*self.exo_pick.options, device_id)
                _assign(self.exo_pick, device_id)

    def refresh_fleet(self, rows: list[FleetRow]) -> None:
        """The Group tab: every exo heard of, the open one marked; the experimenter's choice of them."""
        with self.lock:
            self._html(self.fleet_html, "fleet", render.fleet(rows, self.s.device_id))
            if not self.controls:
                return
            options = tuple(sorted({r.device_id for r in rows} | {self.s.device_id}))
            if tuple(self.exo_pick.options) != options:
                keep = self.exo_pick.value if self.exo_pick.value in options else self.s.device_id
                self.exo_pick.options = options
                _assign(self.exo_pick, keep)
            alone = len(options) < 2
            if self.buttons["open_exo"].disabled != alone:
                self.buttons["open_exo"].disabled = alone

    # --- refresh ------------------------------------------------------------------------------
    def _html(self, handle: viser.GuiHtmlHandle, key: str, content: str) -> None:
        if self._sent.get(key) != content:
            self._sent[key] = content
            handle.content = content

    @staticmethod
    def _torque_title(name: str, stale_age: float | None, profile_positive: str = DEFAULT_PROFILE_POSITIVE) -> str:
        if stale_age is None:
            return f"{name} hip: interaction torque (Nm, + {profile_positive})"
        return f"{name} hip: NO TELEMETRY for {fmt_age(stale_age)} (grey: the last data)"

    def refresh(self, snap: Snapshot, sit: Situation, rows: np.ndarray, new_rows: bool) -> None:
        """Bring this server's browsers up to ``snap`` as judged by ``sit``."""
        with self.lock, self.server.atomic():
            label = sit.title if self.controls else f"{sit.title} (observer)"
            if self._sent.get("label") != label:
                self._sent["label"] = label
                self.server.gui.set_panel_label(label)
            self._html(self.banner, "banner", render.banners(sit))
            self._html(self.tiles, "tiles", render.tiles(snap, sit, rows))
            self._refresh_live(snap, sit, rows, new_rows)
            self._html(self.session_html, "session", render.session(snap, sit))
            self._html(self.progress_html, "progress", render.session_progress(snap, sit))
            self._html(self.icon_css, "icon", render.connection_icon(sit))
            self._refresh_session_plots(snap.session)
            self._html(self.exo_html, "exo", render.exo_details(snap, sit, rows))
            self._refresh_table(snap, sit)
            if self.controls:
                self._refresh_controls(snap, sit)
                self._expire_results(snap, sit)

    def _refresh_live(self, snap: Snapshot, sit: Situation, rows: np.ndarray, new_rows: bool) -> None:
        stale = sit.telemetry_stale
        if stale != self._stale:
            self._stale = stale
            for h in self.torque.values():
                h.series = torque_series(stale)
        if stale:
            for leg, name in (("l", "Left"), ("r", "Right")):
                self.torque[leg].title = self._torque_title(name, sit.telemetry_age if sit.telemetry_age is not None else 0.0)
        else:
            for leg, name in (("l", "Left"), ("r", "Right")):
                self.torque[leg].title = self._torque_title(name, None, snap.profile_positive)
        st = snap.status
        fault = st is not None and st.state == "fault" and sit.online
        note = ""
        if stale:
            note = "NO DATA" + (f" · {fmt_age(sit.telemetry_age)}" if sit.telemetry_age is not None else "")
        elif fault:
            note = "FAULT: no torque"
        if new_rows and len(rows):
            t = rows[:, COL["t"]]
            x = t - t[-1]
            # The live torques in the profile's convention, so they read against the profile plots;
            # the 3D arrows below stay physical (flexion forward).
            sign = joint_sign(snap.profile_positive)
            for leg in ("l", "r"):
                self.torque[leg].data = _f32(
                    x, sign * rows[:, COL[f"tau_d_{leg}"]], sign * rows[:, COL[f"tau_hat_{leg}"]], sign * rows[:, COL[f"u_{leg}"]]
                )
        last = rows[-1] if len(rows) else None
        q = {"left": float(last[COL["q_l"]]), "right": float(last[COL["q_r"]])} if last is not None else {}
        tau = {"left": float(last[COL["tau_hat_l"]]), "right": float(last[COL["tau_hat_r"]])} if last is not None else {}
        if q and not self._pose_due(snap.now):
            q, tau = {}, {}  # the pose waits for its turn; grey, red and the note never do
        self.scene.update(q, tau, stale, fault, note)
        if st is not None and st.params is not None and new_rows:
            curve = torque_curves([st.params], PHASE)[0]
            marker = np.full_like(PHASE, OFFSCREEN)
            ph = last[COL["phase"]] if last is not None else np.nan
            if ph == ph:
                i = int(round(float(ph) / 100.0 * (len(PHASE) - 1)))
                marker[i] = curve[i]
            self.profile_plot.data = _f32(PHASE, curve, marker)

    def _pose_due(self, now: float) -> bool:
        """Whether the 3D pose is sent at this refresh (``PanelSettings.scene_hz``)."""
        hz = self.s.scene_hz
        if hz is not None and now - self._pose_at < 1.0 / hz:
            return False
        self._pose_at = now
        return True

    def _refresh_session_plots(self, s: wire.SessionState | None) -> None:
        """The pair and every proposal; a new session starts from empty plots."""
        sid = None if s is None else s.session_id
        key = None if s is None else (sid, s.iteration, tuple(s.option_a or ()), tuple(s.option_b or ()))
        if key != self._session_key:
            self._session_key = key
            if s is not None and s.option_a is not None and s.option_b is not None:
                a, b = torque_curves([s.option_a, s.option_b], PHASE)
                self.pair_plot.data = _f32(PHASE, a, b)
            else:
                self.pair_plot.data = _offscreen(2)
        past_key = (sid, len(s.past) if s is not None else 0)
        if past_key != self._past_key:
            self._past_key = past_key
            past = s.past[-MAX_PAST:] if s is not None else []
            if past:
                curves = torque_curves(past, PHASE)
                n = len(curves)
                shades = [f"rgba(28, 126, 214, {0.15 + 0.85 * (i + 1) / n:.2f})" for i in range(n)]
                self.past_plot.series = (uplot.Series(label="phase"), *[uplot.Series(label="", stroke=c, width=1.5) for c in shades])
                self.past_plot.data = _f32(PHASE, *curves)
            else:
                self.past_plot.series = _placeholder_series("none yet")
                self.past_plot.data = _offscreen(1)

    def _refresh_table(self, snap: Snapshot, sit: Situation) -> None:
        t = snap.table
        st = snap.status
        speed = st.speed if st is not None and st.mode == "table" else None
        if t is None:
            head = "<div class='exo-h'>Waiting for the daemon's table ...</div>"
        else:
            selected = st is not None and st.wearer == t.wearer
            head = (
                f"<div class='exo-h' style='font-size:20px'>Profiles of {render.esc(wearer_name(t.wearer))}"
                f"{' (the selected wearer)' if selected else ''}: {len(t.rows)} speed{'' if len(t.rows) == 1 else 's'}</div>"
            )
        self._html(self.table_head, "table_head", head)
        self._html(self.table_html, "table", render.table(t, speed))
        key = None if t is None else (t.wearer, tuple((r.speed_mps, tuple(r.params)) for r in t.rows))
        if key == self._table_key:
            return
        self._table_key = key
        rows = sorted(t.rows, key=lambda r: r.speed_mps) if t is not None else []
        if rows:
            curves = torque_curves([r.params for r in rows], PHASE)
            lines: tuple[Line, ...] = tuple(
                (f"{r.speed_mps:.2f} m/s", SPEED_COLOURS[i % len(SPEED_COLOURS)], SPEED_DASHES[i % len(SPEED_DASHES)], 3.0)
                for i, r in enumerate(rows)
            )
            self.table_plot.series = series_of("phase", lines)
            self.table_plot.data = _f32(PHASE, *curves)
            self._html(self.table_legend, "table_legend", render.legend(list(lines)))
        else:
            self._html(self.table_legend, "table_legend", "")
            self.table_plot.series = _placeholder_series("no rows")
            self.table_plot.data = _offscreen(1)
        if self.controls:
            options = (NEW_ROW, *[f"{r.speed_mps:.2f} m/s" for r in rows])
            keep = self.row_pick.value if self.row_pick.value in options else NEW_ROW
            self.row_pick.options = options
            _assign(self.row_pick, keep)

    def _refresh_controls(self, snap: Snapshot, sit: Situation) -> None:
        why = sit.why_not
        st = snap.status
        wants = {
            "tryA": why["try"],
            "tryB": why["try"],
            "voteA": why["vote"],
            "voteB": why["vote"],
            "votenone": why["vote"],
            "pause_table": why["pause"],
            "pause_off": why["pause"],
            "resume": why["resume"],
            "assist": why["assist"],
            "off": why["off"],
            "reset": why["reset"],
            "mode_table": why["profile"],
            "mode_transparent": why["profile"],
            "mode_off": why["profile_off"],
            "wearer": why["wearer"],
            "save_row": why["table"],
            "delete_row": why["table"] or (None if self.picked_row_speed() is not None else "choose the row to delete"),
        }
        for key, reason in wants.items():
            self.buttons[key].disabled = reason is not None
        self.wearer_pick.disabled = why["wearer"] is not None
        for h in (self.row_pick, self.row_speed, *self.row_params):
            h.disabled = why["table"] is not None
        self._html(self.why["session"], "why:session", render.reasons([("Vote", why["vote"])]))
        self._html(self.why["try"], "why:try", render.reasons([("Try again", why["try"])]))
        self._html(self.why["pause"], "why:pause", render.reasons([("Pause", why["pause"]), ("Resume", why["resume"])]))
        self._html(
            self.why["exo"],
            "why:exo",
            render.reasons(
                [
                    ("Assist on", why["assist"]),
                    ("Assist off", why["off"]),
                    ("Reset fault", why["reset"]),
                    ("Profile", why["profile"]),
                    ("Wearer", why["wearer"]),
                ]
            ),
        )
        self._html(
            self.why["table"],
            "why:table",
            render.reasons([("Edit", why["table"]), ("Delete", wants["delete_row"] if not why["table"] else None)]),
        )
        estop_note = "The exo is offline: an e-stop from here may not reach it. Use the exo's own stop." if not sit.online else ""
        self._html(self.why["estop"], "why:estop", f'<div class="exo-why"><div>{estop_note}</div></div>' if estop_note else "")
        # The wearers the daemon has tables for, and the selected one.
        t = snap.table
        names = set(t.wearers) if t is not None else set()
        if t is not None:
            names.add(t.wearer)
        if st is not None:
            names.add(st.wearer)
        options = tuple([DEFAULT_WEARER] + sorted(n for n in names if n))
        if tuple(self.wearer_pick.options) != options:
            keep = self.wearer_pick.value if self.wearer_pick.value in options else DEFAULT_WEARER
            self.wearer_pick.options = options
            _assign(self.wearer_pick, keep)
        if st is not None and self._sent.get("selected_wearer") != st.wearer:
            self._sent["selected_wearer"] = st.wearer
            _assign(self.wearer_pick, st.wearer if st.wearer in options else DEFAULT_WEARER)

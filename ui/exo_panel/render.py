"""The panel's HTML: banners, big numbers, session progress, the profile table, reasons.

Pure functions from what the panel knows to HTML strings; the view sends a string only when
it changed. Every text that comes from the network (a wearer's name, a fault reason, a
label, a message) is escaped here: viser puts HTML into the page as it is, and a name is
not markup. The style sheet (:data:`CSS`) is sent once per server: it enlarges the plots'
legends, and lists fonts for every script (CJK names render wherever the browser's machine
has a CJK font: Noto CJK on Linux, the system fonts on Windows and macOS).
"""

from __future__ import annotations

import html
import math

import numpy as np

from exo_panel.data import COL, Snapshot
from exo_panel.situation import STATUS_STALE_S, Situation, fmt_age, fmt_clock, wearer_name
from exo_protocol import wire
from exo_protocol.fleet import FleetRow

# One colour per option everywhere: plots, the "now" line, the vote buttons (viser's names).
OPTION_COLOUR = {"A": "#1c7ed6", "B": "#7048e8"}
OPTION_BUTTON = {"A": "blue", "B": "violet"}

#: Banner kind -> (background, text colour, border).
BANNER_STYLE = {
    "estop": ("#ffd43b", "#a51111", "6px solid #c92a2a"),  # red on yellow, as an e-stop button
    "fault": ("#c92a2a", "#ffffff", "6px solid #7d1a1a"),
    "offline": ("#25262b", "#ffffff", "6px solid #000000"),
    "service_gone": ("#5f3dc4", "#ffffff", "6px solid #3b2385"),
    "laptop_lost": ("#e8590c", "#ffffff", "6px solid #a33b04"),
    "warning": ("#fff3bf", "#5c3c00", "6px solid #fab005"),
    "break": ("#1971c2", "#ffffff", "6px solid #0b4a85"),
    "paused": ("#0c8599", "#ffffff", "6px solid #075563"),
    "lease": ("#e7f5ff", "#1864ab", "6px solid #74c0fc"),
    "assist": ("#2b8a3e", "#ffffff", "6px solid #1a5a28"),
    "off": ("#868e96", "#ffffff", "6px solid #495057"),
}

FONTS = (
    '"Noto Sans", "Noto Sans CJK JP", "Noto Sans CJK SC", "Noto Sans CJK TC", "Noto Sans CJK KR", "Source Han Sans",'
    ' "Hiragino Sans", "PingFang SC", "Microsoft YaHei", "Yu Gothic", "Malgun Gothic", system-ui, -apple-system,'
    ' "Segoe UI", Roboto, sans-serif'
)

CSS = f"""<style>
:root {{ --mantine-font-family: {FONTS}; }}
body, .uplot, .uplot .u-title, .uplot .u-legend {{ font-family: {FONTS} !important; }}
.uplot .u-title {{ font-size: 1.15em !important; font-weight: 700 !important; }}
.uplot .u-legend {{ font-size: 1.0em !important; margin: 0.2em 0 0 0 !important; }}
.uplot .u-legend .u-marker {{ width: 1.6em !important; height: 0.9em !important; border-width: 3px !important; }}
.exo-head {{ font-size: 15px; color: #495057; margin: 0 0 6px 2px; }}
.exo-banner {{ padding: 10px 14px; margin: 0 0 8px 0; border-radius: 6px; }}
.exo-banner .t {{ font-size: 28px; font-weight: 800; letter-spacing: 0.5px; line-height: 1.15; }}
.exo-banner ul {{ margin: 4px 0 0 0; padding-left: 22px; font-size: 17px; line-height: 1.35; }}
.exo-banner .c {{ font-size: 14px; font-style: italic; opacity: 0.9; margin: 2px 0 0 2px; }}
.exo-tiles {{ display: grid; grid-template-columns: repeat(auto-fit, minmax(105px, 1fr)); gap: 8px; margin: 0 0 8px 0; }}
.exo-tile {{ background: #f1f3f5; border-radius: 6px; padding: 6px 10px; min-width: 0; }}
.exo-tile .l {{ font-size: 15px; color: #495057; }}
.exo-tile .v {{ font-size: 46px; font-weight: 800; line-height: 1.05; color: #212529; font-variant-numeric: tabular-nums; }}
.exo-tile .u {{ font-size: 15px; color: #495057; font-weight: 700; white-space: nowrap; }}
.exo-tile .a {{ font-size: 14px; color: #868e96; }}
.exo-stale, .exo-stale .v, .exo-stale .u, .exo-stale .l {{ color: #adb5bd !important; }}
.exo-stale .a {{ color: #c92a2a !important; font-weight: 700; }}
.exo-session, .exo-progress {{ font-size: 17px; line-height: 1.35; }}
.exo-session .who {{ font-size: 18px; }}
.exo-session .now {{ font-size: 30px; font-weight: 800; margin: 4px 0; }}
.exo-bar-l {{ margin-top: 8px; font-size: 17px; }}
.exo-bar {{ background: #e9ecef; border-radius: 5px; height: 18px; overflow: hidden; }}
.exo-bar > div {{ height: 100%; background: #495057; }}
.exo-why {{ font-size: 15px; color: #862e9c; margin: -2px 0 8px 6px; border-left: 4px solid #862e9c; padding-left: 8px; }}
.exo-legend {{ font-size: 16px; margin: 2px 0 2px 8px; }}
.exo-leg-i {{ display: inline-block; margin-right: 18px; white-space: nowrap; }}
.exo-leg-i svg {{ vertical-align: middle; margin-right: 6px; }}
.exo-result {{ font-size: 15px; margin: 2px 0 8px 6px; }}
.exo-result.bad {{ color: #c92a2a; font-weight: 700; }}
.exo-result.good {{ color: #2b8a3e; }}
.exo-h {{ font-size: 17px; font-weight: 700; margin: 10px 0 4px 6px; }}
.exo-table {{ border-collapse: collapse; font-size: 17px; width: 100%; font-variant-numeric: tabular-nums; }}
.exo-table th, .exo-table td {{ border-bottom: 1px solid #dee2e6; padding: 3px 6px; text-align: right; }}
.exo-table tr.now td {{ background: #d3f9d8; font-weight: 700; }}
.exo-fleet td, .exo-fleet th {{ text-align: left; }}
.exo-fleet tr.open td {{ background: #e7f5ff; font-weight: 700; }}
.exo-fleet tr.gone td {{ color: #868e96; }}
.exo-fleet td.fault {{ color: #c92a2a; font-weight: 700; }}
.exo-kv {{ font-size: 17px; line-height: 1.45; }}
.exo-kv b {{ display: inline-block; min-width: 8.5em; color: #495057; font-weight: 600; }}
.exo-events {{ font-size: 14px; color: #495057; margin: 4px 0 0 0; padding-left: 18px; }}
/* A 1080 px screen: a little tighter, so the vote and the pause stay in view with a banner. */
@media (max-height: 1100px) {{
.exo-banner {{ padding: 7px 12px; margin: 0 0 6px 0; }}
.exo-banner .t {{ font-size: 25px; }}
.exo-banner ul {{ font-size: 16px; line-height: 1.3; margin-top: 2px; }}
.exo-tile .v {{ font-size: 40px; }}
.exo-h {{ margin: 6px 0 3px 6px; }}
}}
/* A laptop's screen (768 px or less, or 1920 x 1080 at 150 %): the same, smaller, so the
   e-stop, the state and the vote stay in view without scrolling. */
@media (max-height: 820px) {{
.exo-head {{ font-size: 13px; margin: 0 0 3px 2px; }}
.exo-banner {{ padding: 5px 10px; margin: 0 0 5px 0; }}
.exo-banner .t {{ font-size: 21px; }}
.exo-banner ul {{ margin: 2px 0 0 0; font-size: 15px; line-height: 1.25; }}
.exo-banner .c {{ font-size: 13px; margin-top: 1px; }}
.exo-tiles {{ gap: 6px; margin: 0 0 5px 0; }}
.exo-tile {{ padding: 2px 8px; }}
.exo-tile .l {{ font-size: 13px; }}
.exo-tile .v {{ font-size: 30px; }}
.exo-tile .a {{ font-size: 12px; }}
.exo-session, .exo-progress {{ font-size: 15px; line-height: 1.25; }}
.exo-session .who {{ font-size: 15px; }}
.exo-session .now {{ font-size: 22px; margin: 1px 0; }}
.exo-h {{ font-size: 15px; margin: 5px 0 2px 6px; }}
.exo-why {{ font-size: 14px; margin: 0 0 4px 6px; }}
}}
</style>"""


def esc(text: object) -> str:
    """``text`` safe inside HTML (a name or a reason from the network is never markup)."""
    return html.escape(str(text), quote=True)


def legend(items: list[tuple[str, str, tuple[float, ...] | None, float]]) -> str:
    """A plot's legend as drawn lines: (label, colour, dash pattern or None, width) each, so a
    dashed line is shown dashed (uPlot's own legend shows colour only)."""
    out = []
    for label, colour, dash, width in items:
        d = f' stroke-dasharray="{" ".join(f"{v:g}" for v in dash)}"' if dash else ""
        if width <= 0:  # points only
            mark = f'<circle cx="23" cy="8" r="6" fill="{colour}"/>'
        else:
            mark = f'<line x1="0" y1="8" x2="46" y2="8" stroke="{colour}" stroke-width="{width:g}"{d}/>'
        out.append(f'<span class="exo-leg-i"><svg width="46" height="16">{mark}</svg>{esc(label)}</span>')
    return '<div class="exo-legend">' + "".join(out) + "</div>"


def banners(sit: Situation) -> str:
    """Every banner, most severe first, each across the panel in its kind's colour."""
    out = []
    for b in sit.banners:
        bg, fg, border = BANNER_STYLE[b.kind]
        lines = "".join(f"<li>{esc(x)}</li>" for x in b.lines)
        clears = f'<div class="c">{esc(b.clears)}</div>' if b.clears else ""
        out.append(
            f'<div class="exo-banner" data-kind="{b.kind}" style="background:{bg};color:{fg};border-left:{border}">'
            f'<div class="t">{esc(b.title)}</div>' + (f"<ul>{lines}</ul>" if lines else "") + clears + "</div>"
        )
    return "".join(out)


def _tile(name: str, label: str, value: str, unit: str, stale: bool, age: str = "") -> str:
    cls = "exo-tile exo-stale" if stale else "exo-tile"
    a = f'<div class="a">{esc(age)}</div>' if age else ""
    u = f' <span class="u">{esc(unit)}</span>' if unit else ""
    return f'<div class="{cls}" data-tile="{name}"><div class="l">{esc(label)}{u}</div><div class="v">{esc(value)}</div>{a}</div>'


def last_value(rows: np.ndarray, col: str) -> float | None:
    """The newest finite value of telemetry column ``col`` (None if there is none)."""
    if not len(rows):
        return None
    v = rows[:, COL[col]]
    ok = np.flatnonzero(np.isfinite(v))
    return float(v[ok[-1]]) if len(ok) else None


def cadence_spm(cycle_time_s: float | None) -> float | None:
    """Steps per minute from a gait cycle (one stride, two steps) of ``cycle_time_s`` seconds."""
    if cycle_time_s is None or not math.isfinite(cycle_time_s) or cycle_time_s <= 0:
        return None
    return 120.0 / cycle_time_s


def tiles(snap: Snapshot, sit: Situation, rows: np.ndarray) -> str:
    """The big numbers: speed, cadence, heart rate and the protocol's countdown (when published)."""
    stale = sit.telemetry_stale
    age = f"{fmt_age(sit.telemetry_age)} old" if stale and sit.telemetry_age is not None else ""
    speed = last_value(rows, "speed")
    if speed is None and snap.status is not None:
        speed = snap.status.speed
    cad = cadence_spm(last_value(rows, "cycle_time"))
    out = [
        _tile("speed", "walking speed", "–" if speed is None else f"{speed:.2f}", "m/s", stale, age),
        _tile("cadence", "cadence", "–" if cad is None else f"{cad:.0f}", "steps/min", stale, age),
    ]
    if snap.status is not None:
        out.append(_tile("strides", "strides", f"{snap.status.strides}", "", not sit.online, "" if sit.online else age))
    if snap.heart is not None:
        h_age = snap.age(snap.heart_at)
        out.append(
            _tile("heart", "heart rate", f"{snap.heart.bpm}", "bpm", sit.heart_stale, f"{fmt_age(h_age)} old" if sit.heart_stale else "")
        )
    p = snap.protocol
    if p is not None and sit.protocol_left_s is not None:
        label = f"{p.condition} · {min(p.index + 1, p.total)} of {p.total}"
        if p.phase != "running":
            label += f" · {p.phase}"
        p_age = snap.age(snap.protocol_at)
        out.append(
            _tile(
                "protocol",
                label,
                fmt_clock(sit.protocol_left_s),
                "left",
                sit.protocol_stale,
                f"{fmt_age(p_age)} old" if sit.protocol_stale else "",
            )
        )
    return '<div class="exo-tiles">' + "".join(out) + "</div>"


def _bar(label: str, done: float, total: float, colour: str, name: str) -> str:
    pct = 0.0 if total <= 0 else max(0.0, min(100.0, 100.0 * done / total))
    return (
        f'<div class="exo-bar-l">{label}</div>'
        f'<div class="exo-bar" data-bar="{name}"><div style="width:{pct:.1f}%;background:{colour}"></div></div>'
    )


def session(snap: Snapshot, sit: Situation) -> str:
    """The session's headline: who and at what speed, and what is walked now (or how it ended).
    Its progress is :func:`session_progress`, drawn below the vote and its buttons."""
    s = snap.session
    if s is None:
        return '<div class="exo-session" data-phase="none"><div class="now">No session running</div>' \
               "<div>Start one with <code>exo session run --wearer NAME --speed V</code>.</div></div>"  # fmt: skip
    grey = sit.session_stale or sit.session_over is not None
    cls = "exo-session exo-stale" if grey else "exo-session"
    who = f'<div class="who">Session {s.session_id} · <b>{esc(wearer_name(s.wearer))}</b> · {s.speed_mps:.2f} m/s</div>'
    if grey:
        who += f'<div class="a" style="color:#c92a2a;font-weight:700">as last heard {esc(fmt_age(sit.session_age))} ago</div>'
    if s.phase == "done":
        va = "" if s.va is None else f" · validation accuracy {s.va:.2f}"
        why = f'<div class="exo-stopping">{esc(s.stopping)}</div>' if s.stopping else ""
        body = f'<div class="now">Session done{va}</div>{why}<div>{esc(s.message)}</div>'
        return f'<div class="{cls}" data-phase="done">{who}{body}</div>'
    if s.phase == "stopped":
        body = f'<div class="now">Session stopped</div><div>{esc(s.message)}</div>'
        return f'<div class="{cls}" data-phase="stopped">{who}{body}</div>'
    if sit.session_over is not None:
        body = (
            f'<div class="now">Session over</div><div>Its service went away without ending it, and {esc(sit.session_over)}.'
            " Every stored vote is kept: <code>exo session run</code> resumes at the same pair.</div>"
        )
        return f'<div class="{cls}" data-phase="over">{who}{body}</div>'
    opt = s.phase[-1] if s.phase in ("trial_A", "trial_B") else ""
    now = {
        "trial_A": "Walking with A",
        "trial_B": "Walking with B",
        "vote": "Which felt better?",
        "paused": "Paused",
        "break": "On a break" + (f": {fmt_clock(sit.break_left_s)} left" if sit.break_left_s is not None else ""),
        "starting": "Starting ...",
    }.get(s.phase, s.phase)
    colour = "#adb5bd" if grey else OPTION_COLOUR.get(opt, "#212529")
    if grey:
        now = f"Last heard: {now[0].lower()}{now[1:]}"
    return f'<div class="{cls}" data-phase="{esc(s.phase)}">{who}<div class="now" style="color:{colour}">{esc(now)}</div></div>'


def session_progress(snap: Snapshot, sit: Situation) -> str:
    """The session's progress: comparison k of n, strides walked of needed for the option applied
    now, which options were walked, walking time before a break, the service's message ('' when
    no session is under way)."""
    s = snap.session
    if s is None or s.phase in ("done", "stopped") or sit.session_over is not None:
        return ""
    stale = sit.session_stale
    cls = "exo-progress exo-stale" if stale else "exo-progress"
    opt = s.phase[-1] if s.phase in ("trial_A", "trial_B") else ""
    colour = "#adb5bd" if stale else OPTION_COLOUR.get(opt, "#212529")
    k = min(s.iteration + 1, s.total)
    kind = "validation pair (blind: nothing tells which option is the optimized one)" if s.validation else "comparison"
    parts = []
    grey = "#ced4da"
    bar = f"<b>Comparison {k} of {s.total}</b> · {kind} · {s.votes_stored} votes stored"
    parts.append(_bar(bar, k - 1, s.total, grey if stale else "#495057", "comparisons"))
    if s.stopping:
        parts.append(f'<div class="exo-bar-l exo-stopping">{esc(s.stopping)}</div>')
    if opt and s.strides_needed:
        judged, of = max(0, s.strides_walked - s.strides_settle), s.strides_needed - s.strides_settle
        settle = f" · first {s.strides_settle} to settle, not judged" if s.strides_settle else ""
        if s.strides_walked < s.strides_settle:
            words = f"<b>Settling on {opt}: stride {s.strides_walked + 1} of {s.strides_settle}</b> · then {of} judged"
        else:
            words = f"<b>Strides on {opt}: {judged} of {of}</b>{settle}"
        parts.append(_bar(words, judged, of, colour, "strides"))
    walked = set(s.walked)
    marks = " · ".join(
        f'<span style="color:{grey if stale else OPTION_COLOUR[o]};font-weight:700">{o} {"walked" if o in walked else "not yet walked"}'
        f"{' ✓' if o in walked else ''}</span>"
        for o in ("A", "B")
    )
    parts.append(f'<div class="exo-bar-l">{marks}</div>')
    if s.walking_budget_s > 0:
        left = max(0.0, s.walking_budget_s - s.walking_s)
        parts.append(
            _bar(
                f"Walking {fmt_clock(s.walking_s)} of {fmt_clock(s.walking_budget_s)} before a break ({fmt_clock(left)} left)",
                s.walking_s,
                s.walking_budget_s,
                grey if stale else "#1971c2",
                "walking",
            )
        )
    if s.message:
        parts.append(f'<div class="exo-bar-l"><i>{esc(s.message)}</i></div>')
    return f'<div class="{cls}">' + "".join(parts) + "</div>"


def connection_icon(sit: Situation) -> str:
    """A style for viser's connection icon in the title bar: green says the browser reaches this
    panel, which is not the exo; while the exo is offline it is drawn red without its check
    mark, so nothing green says all is well."""
    if sit.online:
        return ""
    return (
        "<style>svg.tabler-icon-cloud-check { stroke: #c92a2a !important; }"
        " svg.tabler-icon-cloud-check path:last-child { stroke-dasharray: 0 100 !important; }</style>"
    )


def reasons(items: list[tuple[str, str | None]]) -> str:
    """Why buttons are off: one line per (what, reason) with a reason; '' when all can act."""
    lines = [f"<div>{esc(what)}: {esc(why)}</div>" for what, why in items if why]
    return f'<div class="exo-why">{"".join(lines)}</div>' if lines else ""


def result(ok: bool | None, title: str, text: str) -> str:
    """The outcome of the last action in an area (kept until the next one)."""
    if ok is None:
        return ""
    cls = "good" if ok else "bad"
    return f'<div class="exo-result {cls}" data-ok="{str(ok).lower()}">{esc(title)}: {esc(text)}</div>'


def table(t: wire.Table | None, speed: float | None) -> str:
    """A wearer's profile table as numbers; the row the daemon assists with now is marked."""
    if t is None:
        return "<div>Waiting for the daemon's table ...</div>"
    rows = sorted(t.rows, key=lambda r: r.speed_mps)
    now = None
    if speed is not None and rows:
        now = min(range(len(rows)), key=lambda i: abs(rows[i].speed_mps - speed))
    head = "".join(f"<th>{h}</th>" for h in ("speed m/s", "a1 %", "b1 Nm", "a2 %", "b2 Nm", "a3 %", "b3 Nm"))
    body = "".join(
        f'<tr class="{"now" if i == now else ""}"><td>{r.speed_mps:.2f}</td>' + "".join(f"<td>{v:.1f}</td>" for v in r.params) + "</tr>"
        for i, r in enumerate(rows)
    )
    if not rows:
        body = '<tr><td colspan="7" style="text-align:left">No rows: assistance with this table gives no torque.</td></tr>'
    return f'<table class="exo-table" data-wearer="{esc(t.wearer)}"><tr>{head}</tr>{body}</table>'


def exo_details(snap: Snapshot, sit: Situation, rows: np.ndarray) -> str:
    """The daemon's state in words: state, profile, wearer, lease, laptop, motors, events."""
    st = snap.status
    if st is None:
        return "<div>No status from the daemon yet.</div>"
    cls = "exo-kv" if sit.online else "exo-kv exo-stale"
    kv = [
        ("state", st.state),
        ("profile", st.mode + (f" ({st.label})" if st.label else "")),
        ("wearer", wearer_name(st.wearer)),
        (
            "session lease",
            f"session {st.lease_session}, {st.lease_holder}, for {wearer_name(st.lease_wearer)}" if st.lease_holder else "nobody",
        ),
        ("laptop", "seen by the exo" if st.laptop_present else "not seen by the exo"),
    ]
    tl, tr = last_value(rows, "temp_l"), last_value(rows, "temp_r")
    if tl is not None and tr is not None:
        kv.append(("motors", f"{tl:.0f} / {tr:.0f} °C (left / right)"))
    if st.faults:
        kv.append(("faults", "; ".join(st.faults)))
    text = "<br>".join(f"<b>{esc(k)}</b>{esc(v)}" for k, v in kv)
    if not sit.online:
        text += f"<br><i>as last heard {esc(fmt_age(sit.status_age))} ago</i>"
    events = "".join(f"<li>{esc(e)}</li>" for e in reversed(st.events[-6:]))
    return f'<div class="{cls}">{text}</div>' + (
        f'<div class="exo-h">Latest events</div><ul class="exo-events">{events}</ul>' if events else ""
    )


def fleet(rows: list[FleetRow], opened: str) -> str:
    """Every exo this panel hears of (a group walk): state, faults, speed (m/s), wearer and
    whether it is live; ``opened`` (the exo the panel shows) is marked. An exo whose token is
    gone, or whose status is older than ``STATUS_STALE_S``, reads OFFLINE with how long ago it
    was last heard."""
    if not rows:
        return "<div>No exo heard yet on this panel's Zenoh network.</div>"
    head = "".join(f"<th>{h}</th>" for h in ("exo", "state", "faults", "speed", "wearer", "heard"))
    body = []
    for r in rows:
        st = r.status
        fresh = r.alive and r.age_s is not None and r.age_s <= STATUS_STALE_S
        cls = " ".join(c for c, on in (("open", r.device_id == opened), ("gone", not fresh)) if on)
        if st is None:
            cells = [esc(r.device_id), "ALIVE, no status" if r.alive else "GONE", "", "", "", "never"]
            fault_cls = ""
        else:
            state = st.state.upper() if fresh else f"OFFLINE (last {st.state})"
            faults = "; ".join(st.faults)
            fault_cls = ' class="fault"' if st.faults else ""
            speed = "-" if st.speed is None else f"{st.speed:.2f} m/s"
            heard = "live" if fresh else f"{esc(fmt_age(r.age_s))} ago"  # a live row's HTML does not change at every tick
            cells = [esc(r.device_id), esc(state), esc(faults) or "none", speed, esc(wearer_name(st.wearer)), heard]
        tds = "".join(f"<td{fault_cls if i == 2 else ''}>{c}</td>" for i, c in enumerate(cells))
        body.append(f'<tr class="{cls}" data-exo="{esc(r.device_id)}">{tds}</tr>')
    return f'<table class="exo-table exo-fleet"><tr>{head}</tr>{"".join(body)}</table>'

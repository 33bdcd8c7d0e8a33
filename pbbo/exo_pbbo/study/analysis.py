"""One wearer's outcomes: each condition's steady-state metabolic rate, heart rate and muscle
activation, from the recording (conditions, gait events, heart rate) and the outside files,
and the reductions against No Exo and Assist Off.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from exo_pbbo.study.conditions import Condition, conditions_from_marks
from exo_pbbo.study.emg import Alignment, Emg, EnvelopeStat, activation, check_alignment, condition_stat, heel_strikes, load_emg
from exo_pbbo.study.manifest import StudyManifest, StudySession, load_manifest, resolve
from exo_pbbo.study.mechanics import LegSamples, Mechanics, condition_mechanics
from exo_pbbo.study.metabolic import Breaths, Stat, load_breaths, metabolic_power, steady_state
from exo_pbbo.study.tables import InputError, parse_wall
from exo_protocol.recording import channels as ch
from exo_protocol.recording.reader import ReadState, RecordingError, read_topics

BASELINES = ("No Exo", "Assist Off")


def exo_worn(name: str) -> bool:
    """Whether a condition is walked with the exo on (every one but "No Exo")."""
    return name.strip().lower() not in ("no exo", "noexo", "no_exo")


@dataclass
class ConditionResult:
    condition: Condition
    metabolic: Stat | None = None  # W/kg over the steady window
    heart_rate: Stat | None = None  # bpm over the steady window
    emg: dict[str, EnvelopeStat] = field(default_factory=dict)  # muscle -> excitation
    mechanics: Mechanics | None = None  # what the exo did over the steady window (None: No Exo, no telemetry)


@dataclass
class SessionAnalysis:
    recording: Path
    read: ReadState
    conditions: list[Condition]
    results: list[ConditionResult]
    power: tuple[np.ndarray, np.ndarray] | None = None  # (t_wall s, W/kg) per breath
    heart_rate: tuple[np.ndarray, np.ndarray] | None = None  # (t_wall s, bpm)
    alignment: Alignment | None = None
    emg_muscles: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    name: str = ""  # the recording as the study file names it (relative to the study folder)


@dataclass
class Reduction:
    speed_mps: float | None
    measure: str  # e.g. "metabolic rate (W/kg)"
    condition: str
    baseline: str
    value: float
    baseline_value: float

    @property
    def pct(self) -> float:
        """%, how much lower than the baseline (positive = a reduction)."""
        return 100.0 * (self.baseline_value - self.value) / self.baseline_value


@dataclass
class WearerAnalysis:
    wearer: str
    body_mass_kg: float
    sessions: list[SessionAnalysis]
    steady_s: float

    @property
    def results(self) -> list[ConditionResult]:
        return [r for s in self.sessions for r in s.results]


def _wall(text: str | None, what: str) -> float | None:
    return None if text is None else parse_wall(text, what)


def analyse_session(folder: Path, session: StudySession, body_mass_kg: float, m: StudyManifest) -> SessionAnalysis:
    """Everything one session's files say about its conditions."""
    rec = resolve(folder, session.recording)
    topics = {
        ch.CONDITIONS.topic,
        ch.GAIT_EVENTS.topic,
        ch.HEART_RATE.topic,
        ch.TELEMETRY_LEFT.topic,
        ch.TELEMETRY_RIGHT.topic,
        ch.GAIT_STATE.topic,
    }
    try:
        data, st = read_topics(rec, topics)
    except RecordingError as err:
        raise InputError(str(err)) from None
    end = st.last_ns / 1e9 if st.last_ns is not None else None
    conds = conditions_from_marks(data[ch.CONDITIONS.topic], end, str(rec))
    conds, dup_warnings = disambiguate(conds)
    out = SessionAnalysis(rec, st, conds, [ConditionResult(c) for c in conds], name=session.recording)
    out.warnings += dup_warnings
    if st.truncated:
        out.warnings.append(f"{rec.name} was cut off ({st.problem}): analysed up to its last complete chunk")
    for c in conds:
        if not c.closed:
            out.warnings.append(f"{c.key}: no end mark; ended at {'the next condition' if c.end != end else 'the end of the recording'}")
        if c.duration_s < m.steady_s:
            out.warnings.append(f"{c.key} lasted {c.duration_s:.0f} s, less than the {m.steady_s:.0f} s steady window: averaged whole")
    _mechanics(data, out, m)
    left = [e for e in data[ch.GAIT_EVENTS.topic] if e["leg"] == "left"]
    events = np.array([e["t_wall"] for e in left])
    phase_pct = float(left[0]["phase_pct"]) if left else 25.0
    hr = [h for h in data[ch.HEART_RATE.topic] if h.get("contact") is not False and h["bpm"] > 0]
    if hr:
        ht, hb = np.array([h["t_wall"] for h in hr]), np.array([float(h["bpm"]) for h in hr], dtype=float)
        out.heart_rate = (ht, hb)
        for r in out.results:
            r.heart_rate = steady_state(ht, hb, r.condition.end, m.steady_s, r.condition.start)
    if session.metabolic is not None:
        ms = session.metabolic
        b: Breaths = load_breaths(resolve(folder, ms.file), dict(ms.columns), _wall(ms.start, "metabolic start"), ms.units)
        p = metabolic_power(b.vo2, b.vco2, body_mass_kg)
        out.power = (b.t_wall, p)
        for r in out.results:
            r.metabolic = steady_state(b.t_wall, p, r.condition.end, m.steady_s, r.condition.start)
            if r.metabolic is None:
                out.warnings.append(f"{r.condition.key}: no breaths in the metabolic file during it (clock or start time?)")
    if session.emg is not None:
        _emg(folder, session, m, out, events, phase_pct)
    return out


def _leg_samples(recs: list[dict[str, object]]) -> LegSamples:
    def col(key: str) -> np.ndarray:
        return np.array([np.nan if r.get(key) is None else r[key] for r in recs], dtype=float)

    return LegSamples(col("t_wall"), col("tau_hat"), col("qd"), col("tau_d"))


def _mechanics(data: dict[str, list[dict[str, object]]], out: SessionAnalysis, m: StudyManifest) -> None:
    """Each condition's exo mechanics over its steady window, from the telemetry and gait events."""
    legs = {leg: _leg_samples(data[topic]) for leg, topic in (("left", ch.TELEMETRY_LEFT.topic), ("right", ch.TELEMETRY_RIGHT.topic))
            if data[topic]}  # fmt: skip
    if not legs:
        return
    events = {leg: np.array([float(e["t_wall"]) for e in data[ch.GAIT_EVENTS.topic] if e["leg"] == leg])  # type: ignore[arg-type]
              for leg in ("left", "right")}  # fmt: skip
    phase = None
    if "left" in legs and data[ch.GAIT_STATE.topic]:  # the gait state of each sample, matched by its time
        gs = data[ch.GAIT_STATE.topic]
        gt = np.array([float(g["t_wall"]) for g in gs])  # type: ignore[arg-type]
        gp = np.array([np.nan if g.get("phase") is None else float(g["phase"]) for g in gs])  # type: ignore[arg-type]
        order = np.argsort(gt)
        gt, gp = gt[order], gp[order]
        t = legs["left"].t
        i = np.clip(np.searchsorted(gt, t), 0, len(gt) - 1)
        phase = np.where(np.abs(gt[i] - t) < 1e-6, gp[i], np.nan)
    for r in out.results:
        if exo_worn(r.condition.name):  # an exo left running beside a No Exo walk says nothing about the walk
            r.mechanics = condition_mechanics(legs, events, r.condition.steady(m.steady_s), m.assist_threshold_nm, phase)


def _emg(folder: Path, session: StudySession, m: StudyManifest, out: SessionAnalysis, events: np.ndarray, phase_pct: float) -> None:
    es = session.emg
    assert es is not None
    emg: Emg = load_emg(resolve(folder, es.file), dict(es.columns) or None, es.footswitch, _wall(es.start, "EMG start"), es.fs_hz,
                        es.time_column, es.scale_to_uv)  # fmt: skip
    band = (float(m.emg_band_hz[0]), float(m.emg_band_hz[1]))
    acts = {mu: activation(x, emg.fs, band, m.emg_window_s) for mu, x in emg.channels.items()}
    out.emg_muscles = list(acts)
    a_sum = np.sum([a / (np.median(a) or 1.0) for a in acts.values()], axis=0)
    windows = [(c.key, c.start, c.end, exo_worn(c.name)) for c in out.conditions]
    al = check_alignment(emg, a_sum, events, phase_pct, windows, es.offset_s)
    out.alignment = al
    out.warnings += [f"EMG: {w}" for w in al.warnings]
    t = emg.times(al.offset_s)
    fs_events = heel_strikes(emg.footswitch, t) if emg.footswitch is not None else None
    for r in out.results:
        c = r.condition
        win = c.steady(m.steady_s)
        ev = events[(events >= c.start) & (events <= c.end)]
        if exo_worn(c.name) and len(ev) > 4:
            src, use, ph = "exo gait events", ev, phase_pct
        elif fs_events is not None and np.count_nonzero((fs_events >= c.start) & (fs_events <= c.end)) > 4:
            src, use, ph = "foot switch", fs_events[(fs_events >= c.start - 5) & (fs_events <= c.end + 5)], 0.0
        else:
            src, use, ph = "", None, 0.0
        for mu, a in acts.items():
            s = condition_stat(t, a, win, use, ph, src)
            if s is not None:
                r.emg[mu] = s


def disambiguate(conds: list[Condition]) -> tuple[list[Condition], list[str]]:
    """Conditions whose keys repeat (two protocol runs in one recording both mark "No Exo @ 1 m/s
    (1 of 3)") get "run k" added to their label, in time order; one warning per repeated key."""
    from collections import Counter
    from dataclasses import replace

    counts = Counter(c.key for c in conds)
    seen: Counter[str] = Counter()
    out, warns = [], []
    for c in conds:
        if counts[c.key] > 1:
            seen[c.key] += 1
            if seen[c.key] == 1:
                warns.append(f"{c.key} appears {counts[c.key]} times (several protocol runs in one recording?):"
                             f" shown as run 1..{counts[c.key]} in time order, and averaged as repeats")  # fmt: skip
            k = seen[c.key]
            c = replace(c, label=f"{c.label}, run {k}" if c.label else f"run {k}")
        out.append(c)
    return out, warns


def analyse_wearer(folder: str | Path, wearer: str) -> WearerAnalysis:
    """Every session of ``wearer`` in the study folder."""
    folder = Path(folder)
    m = load_manifest(folder)
    w = m.wearers.get(wearer)
    if w is None:
        known = ", ".join(sorted(m.wearers)) or "none yet (exo study add)"
        raise InputError(f"study {folder}: no wearer {wearer!r} (wearers: {known})")
    if w.body_mass_kg is None:
        raise InputError(f"wearer {wearer}: body mass is missing: give it with exo study add {wearer} --mass KG")
    if not w.sessions:
        raise InputError(f"wearer {wearer}: no sessions in the study (exo study add {wearer} --recording FILE ...)")
    return WearerAnalysis(wearer, w.body_mass_kg, [analyse_session(folder, s, w.body_mass_kg, m) for s in w.sessions], m.steady_s)


# --- comparisons ---------------------------------------------------------------------------
def grouped(results: list[ConditionResult]) -> dict[tuple[float | None, str], list[ConditionResult]]:
    """Results by (speed, condition name), repeats together."""
    out: dict[tuple[float | None, str], list[ConditionResult]] = {}
    for r in results:
        out.setdefault((r.condition.speed_mps, r.condition.name), []).append(r)
    return out


def measures(r: ConditionResult) -> dict[str, float]:
    """Each measure's value in one condition (name with unit -> value)."""
    d: dict[str, float] = {}
    if r.metabolic is not None:
        d["metabolic rate (W/kg)"] = r.metabolic.mean
    if r.heart_rate is not None:
        d["heart rate (bpm)"] = r.heart_rate.mean
    for mu, e in r.emg.items():
        d[f"{mu} mean A_t (uV)"] = e.mean_at
        if e.peak is not None and e.integral is not None:
            d[f"{mu} peak excitation (uV)"] = e.peak
            d[f"{mu} excitation integral (uV %)"] = e.integral
    return d


def mean_measures(rs: list[ConditionResult]) -> dict[str, float]:
    """Measures averaged over repeats of one condition."""
    acc: dict[str, list[float]] = {}
    for r in rs:
        for k, v in measures(r).items():
            acc.setdefault(k, []).append(v)
    return {k: float(np.mean(v)) for k, v in acc.items()}


def reductions(results: list[ConditionResult]) -> list[Reduction]:
    """Every condition against each baseline (No Exo, Assist Off) at the same speed, every measure
    (No Exo itself is compared with nothing: it is the first baseline)."""
    g = grouped(results)
    out = []
    for (speed, name), rs in sorted(g.items(), key=lambda kv: (kv[0][0] is None, kv[0][0] or 0.0, kv[0][1])):
        vals = mean_measures(rs)
        for base in BASELINES:
            if base == name or name == BASELINES[0] or (speed, base) not in g:
                continue
            bvals = mean_measures(g[(speed, base)])
            for k, v in vals.items():
                if k in bvals and bvals[k] != 0:
                    out.append(Reduction(speed, k, name, base, v, bvals[k]))
    return out


def recording_date(s: SessionAnalysis) -> str:
    """The day of a session's first condition (UTC)."""
    return dt.datetime.fromtimestamp(s.conditions[0].start, dt.UTC).date().isoformat() if s.conditions else ""

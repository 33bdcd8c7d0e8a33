"""Surface EMG: import (CSV or EDF, a column map), band-pass, rectify, windowed RMS, and
per-gait-cycle envelopes aligned by the recording's gait events.

Muscle activation is the paper's ``A_t = sqrt(1/T sum E_t^2)``: the RMS of the band-passed
(20-450 Hz, 4th-order Butterworth, zero phase), rectified signal over a centred window of
``T`` = 100 ms (rectifying first changes no RMS; it is the step the linear envelope shares).
Units are the file's, scaled to microvolts.

A gait cycle runs from heel strike (0 %) to the next (100 %). The exo's gait events mark
``phase_pct`` of the cycle (the hip crossing its mean angle, 25 % by default): between two
events of the left leg the phase advances linearly, as the daemon's own phase does, so
each cycle's envelope is sampled at 0, 1, ..., 100 % of it. A foot switch in the EMG file
(heel contact, rising edge = 0 %) serves the conditions without the exo (No Exo) and
checks the alignment of the two clocks (:func:`check_alignment`).
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.signal import butter, sosfiltfilt

from exo_pbbo.study.edf import MAX_VALUES, EdfError, read_edf
from exo_pbbo.study.tables import MAX_SPAN_S, InputError, Plausible, numbers, read_csv_columns

PHASES = np.arange(101.0)  # %, where each cycle's envelope is sampled
BAND_HZ = (20.0, 450.0)
WINDOW_S = 0.100
#: Hz, the sampling rates of surface EMG: the 20-450 Hz band needs 100 Hz at least, no amplifier exceeds 100 kHz
EMG_RATE_HZ = (100.0, 100_000.0)
#: uV, surface EMG's amplitude: a few mV at the most; beyond 100 mV the file's units (--emg-scale) are wrong
EMG_UV = 100_000.0
#: rows of an EMG CSV read at most (5.5 h at 1 kHz)
MAX_CSV_ROWS = 20_000_000


@dataclass
class Emg:
    """Multi-channel EMG on one uniform clock."""

    t0_wall: float  # s since the Unix epoch of sample 0, by the EMG device's clock
    fs: float  # Hz
    channels: dict[str, np.ndarray]  # muscle -> uV
    footswitch: np.ndarray | None = None  # heel contact signal (any units), same clock
    source: str = ""

    @property
    def n(self) -> int:
        return len(next(iter(self.channels.values())))

    def times(self, offset_s: float = 0.0) -> np.ndarray:
        """Wall-clock time of each sample (s), shifted by ``offset_s``."""
        return self.t0_wall + offset_s + np.arange(self.n) / self.fs


def load_emg(
    path: str | Path,
    columns: dict[str, str] | None = None,
    footswitch: str | None = None,
    start_wall: float | None = None,
    fs_hz: float | None = None,
    time_column: str | None = None,
    scale_to_uv: float = 1.0,
) -> Emg:
    """Read EMG from an EDF (``.edf``) or CSV file.

    ``columns`` maps a muscle name to the file's signal label or column (default: every
    signal but the foot switch and the time column); ``footswitch`` names the heel-contact
    signal, if any. EDF gives its own rate and (local, 1 s) start time; a CSV needs
    ``fs_hz`` or a ``time_column`` of seconds, and ``start_wall``. ``start_wall`` (s since
    the epoch) overrides the file's start.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"EMG file {path}: no such file")
    if not (math.isfinite(scale_to_uv) and scale_to_uv > 0):
        raise InputError(f"EMG file {path}: the scale to microvolts must be a finite number > 0, got {scale_to_uv!r}")
    if path.suffix.lower() == ".edf":
        emg = _load_edf(path, columns, footswitch, start_wall, scale_to_uv)
    else:
        emg = _load_csv(path, columns, footswitch, start_wall, fs_hz, time_column, scale_to_uv)
    return _plausible(emg, path)


def _plausible(emg: Emg, path: Path) -> Emg:
    """``emg`` if a body could have given it (its rate, length and amplitude); :class:`InputError` naming what not."""
    lo, hi = EMG_RATE_HZ
    if not (math.isfinite(emg.fs) and lo <= emg.fs <= hi):
        raise InputError(f"EMG file {path}: sampled at {emg.fs:.6g} Hz; surface EMG is sampled at {lo:g} to {hi:g} Hz")
    if emg.n < emg.fs:
        raise InputError(f"EMG file {path}: {emg.n} samples at {emg.fs:g} Hz is less than a second of EMG")
    if emg.n / emg.fs > MAX_SPAN_S:
        raise InputError(f"EMG file {path}: {emg.n / emg.fs / 3600:.1f} h of EMG, more than a day (a study reads a day at most)")
    for muscle, x in emg.channels.items():
        Plausible(f"EMG {muscle}", -EMG_UV, EMG_UV, "uV").check(x, f"EMG file {path}", "sample", ": is --emg-scale (to uV) right?")
    if emg.footswitch is not None and not np.all(np.isfinite(emg.footswitch)):
        raise InputError(f"EMG file {path}: the foot switch signal holds a value that is not a finite number")
    return emg


def _load_edf(path: Path, columns: dict[str, str] | None, footswitch: str | None, start_wall: float | None, scale: float) -> Emg:
    try:
        head = read_edf(path, labels=(), max_values=0)  # the header: which signals there are
        labels = head.labels
        wanted = dict(columns) if columns else {lab: lab for lab in labels if lab != footswitch}
        missing = [f"{m} ({lab!r})" for m, lab in wanted.items() if lab not in labels]
        if footswitch is not None and footswitch not in labels:
            missing.append(f"footswitch ({footswitch!r})")
        if missing:
            raise InputError(
                f"EMG file {path}: no signal for {', '.join(missing)} (signals: {', '.join(labels)});"
                " map them with --emg-columns MUSCLE=LABEL"
            )
        f = read_edf(path, labels={*wanted.values(), *([footswitch] if footswitch else [])})
    except EdfError as err:
        raise InputError(f"EMG {err}") from None
    sig = {m: f.signal(lab) for m, lab in wanted.items()}
    rates = {s.fs for s in sig.values()}
    if len(rates) != 1:
        raise InputError(f"EMG file {path}: the mapped signals have different rates ({', '.join(f'{r:g}' for r in sorted(rates))} Hz)")
    fs = rates.pop()
    fsw = None
    if footswitch is not None:
        s = f.signal(footswitch)
        if not len(s.data):  # a file of no records: nothing to read a time from
            raise InputError(f"EMG file {path}: the foot switch signal {footswitch!r} holds no samples")
        fsw = np.interp(np.arange(len(next(iter(sig.values())).data)) / fs, np.arange(len(s.data)) / s.fs, s.data)
    t0 = start_wall if start_wall is not None else f.start.timestamp()
    return Emg(t0, fs, {m: s.data * scale for m, s in sig.items()}, fsw, str(path))


def _load_csv(path: Path, columns: dict[str, str] | None, footswitch: str | None, start_wall: float | None,
              fs_hz: float | None, time_column: str | None, scale: float) -> Emg:  # fmt: skip
    hint = "map them with --emg-columns MUSCLE=COLUMN"
    if not columns:
        _, names = read_csv_columns(path, {}, "EMG", hint, header_only=True)
        columns = {n: n for n in names if n and n not in (footswitch, time_column)}
        if not columns:
            raise InputError(f"EMG file {path}: no signal columns")
    wanted = dict(columns)
    if footswitch:
        wanted["__footswitch"] = footswitch
    if time_column:
        wanted["__time"] = time_column
    rows = min(MAX_CSV_ROWS, MAX_VALUES // max(1, len(wanted)))
    cols, _ = read_csv_columns(path, wanted, "EMG", hint, max_rows=rows, numeric=frozenset(wanted))
    data = {m: numbers(cols[m], path, c, "EMG") * scale for m, c in columns.items()}
    if time_column:
        t = numbers(cols["__time"], path, time_column, "EMG")
        d = np.diff(t)
        if len(t) < 2 or np.any(d <= 0):
            raise InputError(f"EMG file {path}: column {time_column!r} must increase from row to row")
        if np.max(np.abs(d - np.median(d))) > 0.01 * np.median(d):
            raise InputError(f"EMG file {path}: column {time_column!r} is not uniformly sampled")
        fs = 1.0 / float(np.median(d))
        t_first = float(t[0])
        if abs(t_first) > MAX_SPAN_S:
            raise InputError(f"EMG file {path}: column {time_column!r} starts at {t_first:.6g} s; seconds from the start are expected")
    elif fs_hz:
        fs, t_first = float(fs_hz), 0.0
    else:
        raise InputError(f"EMG file {path}: give its sampling rate (--emg-fs HZ) or its time column (--emg-time-column NAME)")
    if start_wall is None:
        raise InputError(f"EMG file {path}: a CSV carries no start time; give it (--emg-start ISO-TIME)")
    fsw = numbers(cols["__footswitch"], path, footswitch, "EMG") if footswitch else None
    return Emg(start_wall + t_first, fs, data, fsw, str(path))


# --- processing --------------------------------------------------------------------------
def band_pass(x: np.ndarray, fs: float, band: tuple[float, float] = BAND_HZ, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth band-pass; the upper edge is kept below Nyquist (0.45 fs)."""
    lo, hi = band[0], min(band[1], 0.45 * fs)
    if not 0 < lo < hi:
        raise InputError(f"EMG band {band[0]:g}-{band[1]:g} Hz does not fit a {fs:g} Hz rate")
    sos = butter(order, [lo, hi], btype="bandpass", fs=fs, output="sos")
    return sosfiltfilt(sos, x)


def windowed_rms(x: np.ndarray, fs: float, window_s: float = WINDOW_S) -> np.ndarray:
    """Centred moving RMS over ``window_s`` (the paper's A_t), same length as ``x``."""
    n = max(1, int(round(window_s * fs)))
    return np.sqrt(np.maximum(uniform_filter1d(np.asarray(x, dtype=float) ** 2, size=n, mode="nearest"), 0.0))


def activation(x: np.ndarray, fs: float, band: tuple[float, float] = BAND_HZ, window_s: float = WINDOW_S) -> np.ndarray:
    """A_t (uV): band-pass, rectify, windowed RMS."""
    return windowed_rms(np.abs(band_pass(x, fs, band)), fs, window_s)


def heel_strikes(signal: np.ndarray, t: np.ndarray, min_gap_s: float = 0.3) -> np.ndarray:
    """Times (s) of the rising edges of a foot switch through half its range, at least ``min_gap_s`` apart."""
    lo, hi = np.percentile(signal, [5, 95])
    if hi - lo <= 0:
        return np.zeros(0)
    on = signal > (lo + hi) / 2
    idx = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    out: list[float] = []
    for i in idx:
        if not out or t[i] - out[-1] >= min_gap_s:
            out.append(float(t[i]))
    return np.array(out)


def cycle_times(events_t: np.ndarray, phase_pct: float, min_s: float = 0.4, max_s: float = 2.5,
                tolerance: float = 0.3) -> list[tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """Runs of plausible cycles: ``(event times, unwrapped phase %)`` per run.

    An interval outside ``[min_s, max_s]`` or more than ``tolerance`` from the median of
    its 11 neighbours (a stop, a missed or doubled event; local, so that a change of speed
    is no outlier) ends a run.
    """
    e = np.sort(np.asarray(events_t, dtype=float))
    if len(e) < 2:
        return []
    d = np.diff(e)
    plausible = np.where((d >= min_s) & (d <= max_s), d, np.nan)
    pad = np.pad(plausible, 5, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(pad, 11)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(windows, axis=1)
    good = (d >= min_s) & (d <= max_s) & np.isfinite(med) & (np.abs(d - med) <= tolerance * med)
    runs: list[tuple[np.ndarray, np.ndarray]] = []
    start = None
    for i, g in enumerate(np.append(good, False)):
        if g and start is None:
            start = i
        elif not g and start is not None:
            ts = e[start : i + 1]
            runs.append((ts, phase_pct + 100.0 * np.arange(len(ts))))
            start = None
    return runs


def cycle_envelopes(t: np.ndarray, a: np.ndarray, events_t: np.ndarray, phase_pct: float,
                    window: tuple[float, float] | None = None) -> np.ndarray:  # fmt: skip
    """Each whole cycle's envelope at 0..100 % (cycles x 101), cycles inside ``window`` (s) only."""
    out = []
    for ts, ph in cycle_times(events_t, phase_pct):
        first, last = int(np.ceil(ph[0] / 100.0)), int(np.floor(ph[-1] / 100.0)) - 1
        for k in range(first, last + 1):
            tt = np.interp(100.0 * k + PHASES, ph, ts)
            if window is not None and (tt[0] < window[0] or tt[-1] > window[1]):
                continue
            if tt[0] < t[0] or tt[-1] > t[-1]:
                continue
            out.append(np.interp(tt, t, a))
    return np.array(out) if out else np.zeros((0, len(PHASES)))


@dataclass(frozen=True)
class EnvelopeStat:
    """One muscle's excitation in one condition."""

    mean_at: float  # uV, mean A_t over the steady window
    sd_at: float  # uV, SD of the per-cycle (or per-second) mean A_t
    cycles: int  # whole cycles in the window (0: no gait events there)
    mean_curve: np.ndarray | None  # uV at PHASES, mean over cycles
    sd_curve: np.ndarray | None  # uV at PHASES, SD over cycles
    peak: float | None  # uV, peak of the mean curve
    integral: float | None  # uV x % cycle, integral of the mean curve over the cycle
    events: str = ""  # where the cycles came from: "exo gait events", "foot switch" or ""


def condition_stat(t: np.ndarray, a: np.ndarray, window: tuple[float, float], events_t: np.ndarray | None,
                   phase_pct: float, source: str) -> EnvelopeStat | None:  # fmt: skip
    """A_t over ``window`` and, with events, the per-cycle envelopes there; None without EMG in it."""
    sel = (t >= window[0]) & (t <= window[1])
    if np.count_nonzero(sel) < 10:
        return None
    mean_at = float(np.mean(a[sel]))
    env = cycle_envelopes(t, a, events_t, phase_pct, window) if events_t is not None and len(events_t) else np.zeros((0, 101))
    if len(env) >= 2:
        m, s = env.mean(axis=0), env.std(axis=0, ddof=1)
        per_cycle = env.mean(axis=1)
        return EnvelopeStat(
            mean_at, float(np.std(per_cycle, ddof=1)), len(env), m, s, float(m.max()), float(np.trapezoid(m, PHASES)), source
        )
    fs = 1.0 / float(np.median(np.diff(t[:100]))) if len(t) > 2 else 1.0
    n = max(1, int(fs))
    seconds = a[sel][: (np.count_nonzero(sel) // n) * n].reshape(-1, n).mean(axis=1) if np.count_nonzero(sel) >= 2 * n else a[sel]
    return EnvelopeStat(mean_at, float(np.std(seconds, ddof=1)) if len(seconds) > 1 else 0.0, 0, None, None, None, None, "")


# --- alignment ---------------------------------------------------------------------------
@dataclass
class Alignment:
    """How the EMG clock was put on the recording's, and what checked it."""

    offset_s: float  # s added to the EMG's own times
    method: str  # "clocks", "foot switch", "given"
    footswitch_offset_s: float | None = None  # median (recording heel strike - foot switch heel strike)
    footswitch_iqr_s: float | None = None
    footswitch_matched: tuple[int, int] | None = None  # (matched, foot switch heel strikes)
    period_checks: list[tuple[str, float, float]] = field(default_factory=list)  # (window, EMG period s, gait cycle s)
    coverage: list[tuple[str, float]] = field(default_factory=list)  # (condition, share of it with EMG)
    warnings: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        """The alignment in words, for the report."""
        out = [f"EMG clock offset applied: {1e3 * self.offset_s:+.0f} ms ({self.method})"]
        if self.footswitch_offset_s is not None and self.footswitch_matched is not None:
            m, n = self.footswitch_matched
            out.append(f"foot switch vs exo gait events: heel strikes {1e3 * self.footswitch_offset_s:+.0f} ms apart"
                       f" (IQR {1e3 * (self.footswitch_iqr_s or 0):.0f} ms), {m} of {n} matched")  # fmt: skip
        for name, emg_p, gait_p in self.period_checks:
            out.append(f"{name}: EMG burst period {emg_p:.3f} s vs gait cycle {gait_p:.3f} s ({100 * (emg_p / gait_p - 1):+.1f} %)")
        for name, share in self.coverage:
            out.append(f"{name}: EMG covers {100 * share:.0f} % of it")
        out += [f"WARNING: {w}" for w in self.warnings]
        return out


def predicted_heel_strikes(events_t: np.ndarray, phase_pct: float) -> np.ndarray:
    """Heel strikes (0 %) between gait events, as the daemon's phase places them."""
    hs = []
    for ts, ph in cycle_times(events_t, phase_pct):
        first, last = int(np.ceil(ph[0] / 100.0)), int(np.floor(ph[-1] / 100.0))
        hs += list(np.interp(100.0 * np.arange(first, last + 1), ph, ts))
    return np.array(hs)


def burst_period(t: np.ndarray, a: np.ndarray, window: tuple[float, float]) -> float | None:
    """The EMG envelope's dominant period (s) in ``window``: the autocorrelation's peak in 0.6-2.0 s."""
    sel = (t >= window[0]) & (t <= window[1])
    if np.count_nonzero(sel) < 100:
        return None
    fs = 1.0 / float(np.median(np.diff(t[:100])))
    step = max(1, int(fs / 200))
    x = a[sel][::step] - np.mean(a[sel][::step])
    rate = fs / step
    n = len(x)
    spec = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(spec * np.conj(spec))[:n]
    lo, hi = int(0.6 * rate), min(int(2.0 * rate), n - 2)
    if hi <= lo + 2:
        return None
    k = lo + int(np.argmax(ac[lo:hi]))
    peak = float(k)
    if 0 < k < n - 1:  # parabolic refinement of the peak
        y0, y1, y2 = ac[k - 1], ac[k], ac[k + 1]
        den = y0 - 2 * y1 + y2
        peak += float(0.5 * (y0 - y2) / den) if den != 0 else 0.0
    return peak / rate


def check_alignment(emg: Emg, a_sum: np.ndarray, events_t: np.ndarray, phase_pct: float,
                    windows: list[tuple[str, float, float, bool]], given_offset_s: float | None = None,
                    tolerance_s: float = 0.03) -> Alignment:  # fmt: skip
    """Put the EMG on the recording's clock and check it.

    ``windows``: ``(name, start, end, exo worn)`` of the conditions. With a foot switch, its
    heel strikes are matched to those the exo's gait events predict (within 0.4 s) and the
    median difference becomes the offset (unless ``given_offset_s``); without, the clocks
    are trusted (offset 0). Then, in every condition with gait events, the EMG's burst
    period must match the gait cycle within 3 %, and each condition's share covered by
    the EMG is reported. Problems are warnings in the result, not errors.
    """
    al = Alignment(0.0 if given_offset_s is None else given_offset_s, "clocks" if given_offset_s is None else "given")
    t = emg.times()
    if emg.footswitch is not None and len(events_t) > 4:
        hs_emg = heel_strikes(emg.footswitch, t)
        hs_exo = predicted_heel_strikes(events_t, phase_pct)
        if len(hs_emg) and len(hs_exo):
            j = np.clip(np.searchsorted(hs_exo, hs_emg), 1, len(hs_exo) - 1)
            near = np.where(np.abs(hs_exo[j] - hs_emg) < np.abs(hs_exo[j - 1] - hs_emg), hs_exo[j], hs_exo[j - 1])
            d = near - hs_emg
            ok = np.abs(d - np.median(d)) < 0.4
            matched = d[ok]
            if len(matched) >= 5:
                med = float(np.median(matched))
                iqr = float(np.subtract(*np.percentile(matched, [75, 25])))
                al.footswitch_offset_s, al.footswitch_iqr_s = med, iqr
                in_exo = int(np.count_nonzero([any(s <= h <= e for _, s, e, worn in windows if worn) for h in hs_emg]))
                al.footswitch_matched = (len(matched), max(in_exo, len(matched)))
                if given_offset_s is None:
                    al.offset_s, al.method = med, "foot switch"
                if iqr > 4 * tolerance_s:
                    al.warnings.append(
                        f"foot switch and exo heel strikes scatter by {1e3 * iqr:.0f} ms (IQR): check the foot switch channel"
                    )
            else:
                al.warnings.append("foot switch heel strikes do not match the exo's gait events: alignment unchecked")
    elif emg.footswitch is None and len(events_t):
        al.warnings.append("no foot switch channel: the EMG is placed by the clocks alone (offset unchecked)")
    tt = t + al.offset_s
    for name, s, e, worn in windows:
        share = float(np.clip((min(e, tt[-1]) - max(s, tt[0])) / (e - s), 0.0, 1.0)) if e > s else 0.0
        al.coverage.append((name, share))
        if share < 0.99:
            al.warnings.append(f"{name}: the EMG covers only {100 * share:.0f} % of it")
        if not worn:
            continue
        ev = events_t[(events_t >= s) & (events_t <= e)]
        if len(ev) < 5:
            al.warnings.append(f"{name}: no gait events in the recording, though the exo was worn")
            continue
        gait_p = float(np.median(np.diff(ev)))
        emg_p = burst_period(tt, a_sum, (s, e))
        if emg_p is None:
            continue
        al.period_checks.append((name, emg_p, gait_p))
        if abs(emg_p / gait_p - 1) > 0.03:
            al.warnings.append(
                f"{name}: the EMG's burst period {emg_p:.2f} s is not the gait cycle {gait_p:.2f} s: another walk, or a clock off by much?"
            )
    return al


def wall_of_edf_start(start: dt.datetime) -> float:
    """An EDF start time (naive, the machine's local time) -> s since the epoch."""
    return start.timestamp()

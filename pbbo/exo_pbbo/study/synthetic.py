"""A synthetic but realistic study: what a treadmill day of No Exo / Assist Off / Assist On leaves behind.

For one wearer, per speed, three timed conditions (5 min each, 2 min standing between) are
walked by the simulated walker (``exo_daemon.simulation.walker.Walker``: the daemon's speed
model, stride-to-stride variability); the daemon's own gait detector
(``exo_daemon.gait.cycle_detector.GaitDetector``) finds the gait events while the exo is worn.
Written, each through the code that handles the real thing:

* ``recording.mcap``: through :class:`exo_protocol.recording.recorder.Recorder` and its wire
  messages: telemetry batches and gait events (worn conditions only: No Exo has no exo),
  status, condition marks, heart-rate notifications (encoded Heart Rate Measurement
  payloads, decoded again as the BLE bridge does);
* ``metabolic.csv``: a K5-like breath-by-breath export (a few lines of device information,
  then ``t`` as h:mm:ss.s, Rf, VE, VO2, VCO2 in mL/min, RQ, HR): first-order gas-exchange
  kinetics (tau 35 s) towards each condition's steady state, breath-to-breath noise (8 %),
  rest between conditions;
* ``emg.edf`` (or ``emg.csv``): rectus femoris and biceps femoris at 1 kHz, gait-locked
  bursts (amplitude per condition) in band-limited noise, baseline noise and motion
  artefact, and a heel-contact foot switch ``FS``; its clock ``emg_clock_error_s`` off;
* ``hr-payloads.txt``: the heart-rate notifications as recorded payloads (for replay).

:class:`Effects` holds what is put in; :meth:`Effects.expected_reductions` is what the
analysis must recover.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from exo_daemon.control.table_file import load_profile_table
from exo_daemon.gait.cycle_detector import GaitDetector
from exo_daemon.settings import load_exo_config
from exo_daemon.simulation.walker import Treadmill, Walker
from exo_pbbo.study.edf import EdfSignal, write_edf
from exo_pbbo.study.heart_rate import encode_hrm, parse_hrm, write_payloads
from exo_protocol import wire
from exo_protocol.profile_curve import torque_at_phase
from exo_protocol.recording.recorder import Recorder
from exo_protocol.seeds import check_seed
from exo_protocol.torque_convention import to_joint

T0 = dt.datetime(2026, 12, 16, 9, 0, 0, tzinfo=dt.UTC)
MUSCLES = ("RF", "BF")  # rectus femoris (hip flexor), biceps femoris (hip extensor)


@dataclass(frozen=True)
class Effects:
    """What assistance does in the synthetic data (fractions)."""

    off_vs_noexo: float = 0.07  # Assist Off costs this much more than No Exo (the exo's mass)
    on_vs_off: float = 0.15  # Assist On saves this much of Assist Off (paper: 14.5-15.4 %)
    hr_off_vs_noexo: float = 0.02
    hr_on_vs_off: float = 0.07  # paper: 6.3-7.6 %
    emg_off_vs_noexo: dict[str, float] = field(default_factory=lambda: {"RF": 0.05, "BF": 0.04})
    emg_on_vs_off: dict[str, float] = field(default_factory=lambda: {"RF": 0.25, "BF": 0.15})

    def factor(self, measure: str, condition: str, muscle: str = "") -> float:
        """The multiplier of a condition relative to No Exo."""
        if condition == "No Exo":
            return 1.0
        off = {"met": self.off_vs_noexo, "hr": self.hr_off_vs_noexo, "emg": self.emg_off_vs_noexo.get(muscle, 0.0)}[measure]
        on = {"met": self.on_vs_off, "hr": self.hr_on_vs_off, "emg": self.emg_on_vs_off.get(muscle, 0.0)}[measure]
        return (1 + off) * (1 - on if condition == "Assist On" else 1.0)

    def expected_reductions(self) -> dict[tuple[str, str, str], float]:
        """(measure, condition, baseline) -> % reduction put in; measure: met, hr or the muscle."""
        out = {}
        for measure, muscles in (("met", [""]), ("hr", [""]), ("emg", list(MUSCLES))):
            for mu in muscles:
                name = mu or measure
                for cond, base in (("Assist On", "No Exo"), ("Assist On", "Assist Off"), ("Assist Off", "No Exo")):
                    out[(name, cond, base)] = 100.0 * (1 - self.factor(measure, cond, mu) / self.factor(measure, base, mu))
        return out

    def with_values(self, **fractions: float) -> Effects:
        """These effects with some fractions replaced: ``on_vs_off=0.1``, ``emg_on_vs_off_RF=0`` (one muscle)."""
        from dataclasses import replace

        plain = {k: v for k, v in fractions.items() if not k.startswith(("emg_on_vs_off_", "emg_off_vs_noexo_"))}
        unknown = set(plain) - set(EFFECT_KEYS)
        if unknown:
            raise ValueError(f"effect {sorted(unknown)[0]!r}: not an effect (effects: {', '.join(EFFECT_KEYS)}, emg_on_vs_off_<muscle>)")
        scalars: dict[str, Any] = {k: float(v) for k, v in plain.items() if k not in ("emg_on_vs_off", "emg_off_vs_noexo")}
        fx = replace(self, **scalars)
        emg_on, emg_off = dict(fx.emg_on_vs_off), dict(fx.emg_off_vs_noexo)
        for k, v in fractions.items():
            if k == "emg_on_vs_off":
                emg_on = {m: float(v) for m in emg_on}
            elif k == "emg_off_vs_noexo":
                emg_off = {m: float(v) for m in emg_off}
            elif k.startswith("emg_on_vs_off_") or k.startswith("emg_off_vs_noexo_"):
                target = emg_on if k.startswith("emg_on_vs_off_") else emg_off
                mu = k.rsplit("_", 1)[1]
                if mu not in MUSCLES:
                    raise ValueError(f"effect {k!r}: no muscle {mu!r} (muscles: {', '.join(MUSCLES)})")
                target[mu] = float(v)
        return replace(fx, emg_on_vs_off=emg_on, emg_off_vs_noexo=emg_off)

    def jittered(self, sd: float, rng: np.random.Generator) -> Effects:
        """One subject's effects: each fraction plus a normal deviate of SD ``sd`` (the group's
        mean effect is this one's: :meth:`expected_reductions` holds for the population)."""

        def j(v: float) -> float:
            return float(v + sd * rng.standard_normal())

        return Effects(j(self.off_vs_noexo), j(self.on_vs_off), j(self.hr_off_vs_noexo), j(self.hr_on_vs_off),
                       {m: j(v) for m, v in self.emg_off_vs_noexo.items()}, {m: j(v) for m, v in self.emg_on_vs_off.items()})  # fmt: skip


#: the effects ``Effects.with_values`` takes (fractions; the two emg ones set every muscle)
EFFECT_KEYS = ("off_vs_noexo", "on_vs_off", "hr_off_vs_noexo", "hr_on_vs_off", "emg_off_vs_noexo", "emg_on_vs_off")


@dataclass(frozen=True)
class SyntheticWearer:
    name: str = "SYN01"
    body_mass_kg: float = 72.0
    seed: int = 1
    metabolic_scale: float = 1.0  # this subject's walking cost relative to the typical one
    hr_offset_bpm: float = 0.0  # bpm, this subject's heart rate above the typical one
    emg_scale: float = 1.0  # this subject's EMG amplitude relative to the typical one (electrodes, skin)

    def __post_init__(self) -> None:
        check_seed(self.seed)  # before a folder is made for it

    def metabolic_noexo(self, v: float) -> float:
        """W/kg walking without the exo at ``v`` m/s (the paper's 4.9 / 6.0 / 6.8 at 0.6 / 1.0 / 1.4)."""
        return (3.75 + 2.25 * v) * self.metabolic_scale

    def hr_noexo(self, v: float) -> float:
        """bpm walking without the exo."""
        return 82.0 + 22.0 * v + self.hr_offset_bpm

    def emg_amplitude(self, muscle: str, v: float) -> float:
        """uV, burst amplitude without the exo."""
        return {"RF": 90.0, "BF": 70.0}[muscle] * (0.7 + 0.5 * v) * self.emg_scale


def group_wearers(prefix: str, n: int, seed: int, mass_kg: float = 72.0) -> list[SyntheticWearer]:
    """``n`` subjects ``<prefix>01``.. who differ as healthy adults do: body mass (SD 8 kg around
    ``mass_kg``), walking cost (SD 12 %), heart rate (SD 8 bpm), EMG amplitude (SD 25 %)."""
    rng = np.random.default_rng([check_seed(seed), 30])
    out = []
    for i in range(n):
        out.append(SyntheticWearer(f"{prefix}{i + 1:02d}", float(np.clip(mass_kg + 8.0 * rng.standard_normal(), 40.0, 140.0)),
                                   int(rng.integers(1 << 31)), float(math.exp(0.12 * rng.standard_normal())),
                                   float(8.0 * rng.standard_normal()), float(math.exp(0.25 * rng.standard_normal()))))  # fmt: skip
    return out


REST_W_KG = 1.4
REST_BPM = 72.0


@dataclass
class Segment:
    kind: str  # walk / rest
    condition: str
    speed: float
    start: float  # s from T0
    end: float


@dataclass
class SyntheticStudy:
    folder: Path
    recording: Path
    metabolic: Path
    emg: Path
    hr_payloads: Path
    metabolic_start: str  # ISO, the metabolic file's zero
    emg_clock_error_s: float  # s the EMG's clock is ahead of the true time
    segments: list[Segment]
    effects: Effects
    wearer: SyntheticWearer


def plan(speeds: list[float], condition_s: float, break_s: float, conditions: tuple[str, ...]) -> list[Segment]:
    """The day: rest, then per speed each condition followed by a break."""
    segs, t = [Segment("rest", "", 0.0, 0.0, 60.0)], 60.0
    for v in speeds:
        for c in conditions:
            segs.append(Segment("walk", c, v, t, t + condition_s))
            t += condition_s
            segs.append(Segment("rest", "", v, t, t + break_s))
            t += break_s
    return segs


def generate(
    folder: str | Path,
    wearer: SyntheticWearer | None = None,
    speeds: tuple[float, ...] = (0.6, 1.0, 1.4),
    condition_s: float = 300.0,
    break_s: float = 120.0,
    effects: Effects | None = None,
    emg_format: str = "edf",
    emg_fs: float = 1000.0,
    emg_clock_error_s: float = 0.120,
    sim_hz: float = 500.0,
    tau_s: tuple[float, float] = (35.0, 30.0),
    conditions: tuple[str, ...] = ("No Exo", "Assist Off", "Assist On"),
    progress: Callable[[int, int, str], None] | None = None,
) -> SyntheticStudy:
    """Write one wearer's synthetic session into ``folder`` (see the module's docstring);
    ``progress(done, total, what)`` after each step (each condition walked, then the heart
    rate, the metabolic cart and the EMG). ``tau_s``: s, the first-order kinetics of gas
    exchange and of heart rate."""
    w = wearer or SyntheticWearer()
    fx = effects or Effects()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng([w.seed, 17])
    segs = plan(list(speeds), condition_s, break_s, conditions)
    walks = [seg for seg in segs if seg.kind == "walk"]
    steps, done = len(walks) + 3, 0

    def step(what: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, steps, what)

    t_end = segs[-1].end
    t0 = T0.timestamp()
    cfg = load_exo_config()
    table = load_profile_table()

    # --- the walk: true heel strikes for the EMG, exo streams while worn ------------------
    rec_path = folder / "recording.mcap"
    heel: list[float] = []  # s from T0, true left heel strikes (every walked condition)
    sim_wall = [t0]  # s since the epoch: the recording's wall clock follows the simulated day, never today's time

    def recorder_clock() -> float:
        return sim_wall[0]

    rec = Recorder(rec_path, threaded=False, fsync=False, wall_clock=recorder_clock,
                   metadata={"device_id": "exo1", "synthetic": "true", "wearer": w.name, "wall_s": f"{t0:.6f}"})  # fmt: skip
    with rec:
        for seg in segs:
            if seg.kind != "walk":
                continue
            worn = seg.condition != "No Exo"
            rec.record(wire.ConditionMark(condition=seg.condition, edge="start", t_wall=t0 + seg.start, wearer=w.name,
                                          speed_mps=seg.speed, planned_s=condition_s), t0 + seg.start, seg.start)  # fmt: skip
            heel += _walk(rec, seg, cfg, table, worn, seg.condition == "Assist On", sim_hz, t0, rng)
            rec.record(wire.ConditionMark(condition=seg.condition, edge="end", t_wall=t0 + seg.end, wearer=w.name,
                                          speed_mps=seg.speed), t0 + seg.end, seg.end)  # fmt: skip
            step(f"{seg.condition} at {seg.speed:g} m/s walked")
        payloads = _heart_rate(rec, segs, w, fx, t0, t_end, rng, tau_s[1])
        sim_wall[0] = t0 + t_end  # the recorder's closing health record: at the day's end
        step("heart rate")
    hr_path = folder / "hr-payloads.txt"
    write_payloads(hr_path, payloads)

    # --- metabolic ---------------------------------------------------------------------------
    met_zero = 0.0 - 45.0  # the cart was started 45 s before T0
    met_path = folder / "metabolic.csv"
    _metabolic(met_path, segs, w, fx, met_zero, t_end, rng, tau_s[0])
    step("metabolic cart")
    met_start = (T0 + dt.timedelta(seconds=met_zero)).isoformat()

    # --- EMG ---------------------------------------------------------------------------------
    emg_path = folder / ("emg.edf" if emg_format == "edf" else "emg.csv")
    _emg(emg_path, segs, w, fx, np.array(heel), t_end, emg_fs, emg_clock_error_s, rng)
    step("EMG")
    return SyntheticStudy(folder, rec_path, met_path, emg_path, hr_path, met_start, emg_clock_error_s, segs, fx, w)


def _walk(rec: Recorder, seg: Segment, cfg, table, worn: bool, assist: bool, sim_hz: float, t0: float,  # noqa: ANN001
          rng: np.random.Generator) -> list[float]:  # fmt: skip
    """Walk one condition; returns the true heel strikes (s from T0); records the exo's streams if worn."""
    walker = Walker(Treadmill(seg.speed), cfg.gait, cfg.simulation.stride_cv, int(rng.integers(1 << 30)))
    walker.phase = float(rng.uniform(0, 100))
    dt_ = 1.0 / sim_hz
    every = max(1, int(round(sim_hz / 200.0)))  # telemetry at 200 samples/s, as the daemon sends
    batch_every = max(1, int(round(sim_hz / 30.0)))
    det = {leg: GaitDetector(cfg.gait, dt_) for leg in ("left", "right")}
    params = table.params_at(seg.speed) if assist else None
    rows: list[list[float | None]] = []
    events: list[wire.GaitEvent] = []
    heel: list[float] = []
    n = int(round((seg.end - seg.start) * sim_hz))
    last_status = -1.0
    positive = cfg.control.profile_positive
    for k in range(n):
        t = seg.start + k * dt_  # the daemon's clock runs from T0 here (s)
        before = walker.strides
        walker.advance(dt_)
        if walker.strides != before:
            heel.append(t + dt_)
        if not worn:
            continue
        q_l, qd_l = walker.thigh("left")
        q_r, qd_r = walker.thigh("right")
        for leg, q in (("left", q_l), ("right", q_r)):
            g = det[leg]
            if g.update(t, q + 0.002 * float(rng.standard_normal())):
                events.append(wire.GaitEvent(leg=leg, t=round(t, 4), cycle_time=g.last_cycle_time, phase_pct=cfg.gait.event_phase_pct,
                                             n=g.n_cycles))  # fmt: skip
        if k % every == 0:
            ph = det["left"].phase(t)
            # the daemon's joint convention (flexion +): the profile through control.profile_positive
            tau = 0.0 if params is None or ph is None else to_joint(float(torque_at_phase(params, ph)), positive)
            tau_r = 0.0 if params is None or ph is None else to_joint(float(torque_at_phase(params, (ph - 50.0) % 100.0)), positive)
            u_l, u_r = tau + 0.879 * math.sin(q_l), tau_r + 0.879 * math.sin(q_r)
            rows.append([round(t, 4), None if ph is None else round(ph, 2), det["left"].cycle_time, det["left"].speed(),
                         round(q_l, 4), round(q_r, 4), round(tau, 3), round(tau_r, 3),
                         round(tau + 0.02 * float(rng.standard_normal()), 3), round(tau_r + 0.02 * float(rng.standard_normal()), 3),
                         round(u_l, 3), round(u_r, 3), round(u_l / 8.01, 3), round(u_r / 8.01, 3), 34.0, 34.5, None, None,
                         seg.speed, round(qd_l, 4), round(qd_r, 4)])  # fmt: skip
        if k % batch_every == batch_every - 1 or k == n - 1:
            wall = t0 + t
            if rows:
                rec.record(wire.Telemetry(columns=wire.TELEMETRY_COLUMNS, rows=rows, clock_t=t, clock_wall=wall, profile_positive=positive),
                           wall + 0.004, t + 0.004)  # fmt: skip
                rows = []
            if events:
                rec.record(wire.GaitEvents(events=events, clock_t=t, clock_wall=wall), wall + 0.004, t + 0.004)
                events = []
            if t - last_status >= 1.0:
                last_status = t
                st = wire.Status(device_id="exo1", state="assist" if assist else "off", faults=[], mode="table" if assist else "off",
                                 params=params, label="", strides=det["left"].n_cycles, speed=det["left"].speed(), t=t,
                                 laptop_present=True)  # fmt: skip
                rec.record(st, wall + 0.004, t + 0.004)
    return heel


def _target(segs: list[Segment], t: np.ndarray, value: dict[tuple[str, float], float], rest: float) -> np.ndarray:
    out = np.full(len(t), rest)
    for s in segs:
        if s.kind == "walk":
            out[(t >= s.start) & (t < s.end)] = value[(s.condition, s.speed)]
    return out


def _first_order(target: np.ndarray, dt_: float, tau: float, start: float) -> np.ndarray:
    out = np.empty_like(target)
    y, a = start, 1.0 - math.exp(-dt_ / tau)
    for i, v in enumerate(target):
        y += a * (v - y)
        out[i] = y
    return out


def _heart_rate(rec: Recorder, segs: list[Segment], w: SyntheticWearer, fx: Effects, t0: float, t_end: float,
                rng: np.random.Generator, tau_s: float = 30.0) -> list[tuple[float, bytes]]:  # fmt: skip
    """One notification a second (RR intervals of the beats in it); recorded, and returned as payloads."""
    conds = {(s.condition, s.speed): w.hr_noexo(s.speed) * fx.factor("hr", s.condition) for s in segs if s.kind == "walk"}
    t = np.arange(0.0, t_end, 0.1)
    hr = _first_order(_target(segs, t, conds, REST_BPM + w.hr_offset_bpm), 0.1, tau_s, REST_BPM + w.hr_offset_bpm)
    payloads: list[tuple[float, bytes]] = []
    beat, energy = 0.0, 0.0
    for k, ts in enumerate(np.arange(1.0, t_end, 1.0)):
        rr = []
        while beat < ts:
            now = float(np.interp(beat, t, hr))
            interval = 60.0 / now * (1 + 0.02 * float(rng.standard_normal()))
            beat += interval
            rr.append(interval)
        bpm = int(round(float(np.interp(ts, t, hr)) + 1.5 * float(rng.standard_normal())))
        energy += 0.45 * bpm / 60.0
        payload = encode_hrm(bpm, True, int(energy) if k % 10 == 0 else None, rr)
        m = parse_hrm(payload)  # as the BLE bridge does: the payload, then its decoding
        wall = t0 + float(ts)
        rec.record(wire.HeartRate(bpm=m.bpm, t_wall=wall, contact=m.contact, energy_kj=m.energy_kj, rr_s=[round(r, 6) for r in m.rr_s],
                                  sensor="synthetic strap", raw=payload.hex()), wall + 0.02, float(ts) + 0.02)  # fmt: skip
        payloads.append((float(ts), payload))
    return payloads


def _metabolic(path: Path, segs: list[Segment], w: SyntheticWearer, fx: Effects, zero: float, t_end: float,
               rng: np.random.Generator, tau_s: float = 35.0) -> None:  # fmt: skip
    conds = {(s.condition, s.speed): w.metabolic_noexo(s.speed) * fx.factor("met", s.condition) for s in segs if s.kind == "walk"}
    t = np.arange(zero, t_end, 0.1)
    p = _first_order(_target(segs, t, conds, REST_W_KG), 0.1, tau_s, REST_W_KG)
    lines = ["COSMED K5 (synthetic export),,,,,,", f"Subject,{w.name},,,,,", f"Body mass kg,{w.body_mass_kg},,,,,",
             f"Test start,{(T0 + dt.timedelta(seconds=zero)).isoformat()},,,,,", ",,,,,,", "t,Rf,VE,VO2,VCO2,RQ,HR"]  # fmt: skip
    tb = zero + 2.0
    while tb < t_end:
        pw = float(np.interp(tb, t, p))
        rf = 16.0 + 2.2 * pw  # breaths/min, higher when working
        rer = 0.85 + 0.02 * float(rng.standard_normal())
        vo2 = pw * w.body_mass_kg / (0.278 + 0.075 * rer) * (1 + 0.08 * float(rng.standard_normal()))
        vco2 = vo2 * rer
        rel = tb - zero
        hh, rem = divmod(rel, 3600.0)
        mm, ss = divmod(rem, 60.0)
        lines.append(f"{int(hh)}:{int(mm):02d}:{ss:04.1f},{rf:.1f},{vo2 / 1000 * 28:.1f},{vo2:.0f},{vco2:.0f},{rer:.2f},")
        tb += 60.0 / rf * (1 + 0.15 * float(rng.standard_normal()))
    path.write_text("\n".join(lines) + "\n")


def _bumps(phase: np.ndarray, centres: list[tuple[float, float, float]]) -> np.ndarray:
    out = np.zeros_like(phase)
    for c, width, amp in centres:
        d = (phase - c + 50.0) % 100.0 - 50.0
        out += amp * np.exp(-0.5 * (d / width) ** 2)
    return out


SHAPES = {"RF": [(8.0, 7.0, 0.6), (58.0, 8.0, 1.0)], "BF": [(92.0, 7.0, 1.0), (6.0, 6.0, 0.7)]}


def _emg(path: Path, segs: list[Segment], w: SyntheticWearer, fx: Effects, heel: np.ndarray, t_end: float, fs: float,
         clock_error_s: float, rng: np.random.Generator) -> None:  # fmt: skip
    start_true = -30.0 - clock_error_s  # the EMG's clock reads -30 s from T0 at its first sample
    t = start_true + np.arange(int((t_end - start_true) * fs)) / fs
    walking = np.zeros(len(t), dtype=bool)
    phase = np.zeros(len(t))
    amp = {m: np.zeros(len(t)) for m in MUSCLES}
    hs = np.sort(heel)
    for s in segs:
        if s.kind != "walk":
            continue
        sel = (t >= s.start) & (t < s.end)
        walking |= sel
        h = hs[(hs >= s.start - 3) & (hs <= s.end + 3)]
        if len(h) >= 2:  # the cycles before the first and after the last strike go on at the period of their neighbour
            k = np.arange(1.0, 4.0)
            h = np.concatenate([h[0] - (h[1] - h[0]) * k[::-1], h, h[-1] + (h[-1] - h[-2]) * k])
            phase[sel] = (np.interp(t[sel], h, 100.0 * np.arange(len(h)), left=np.nan, right=np.nan)) % 100.0
        for m in MUSCLES:
            amp[m][sel] = w.emg_amplitude(m, s.speed) * fx.factor("emg", s.condition, m)
    phase = np.nan_to_num(phase)
    from scipy.signal import butter, sosfilt

    sos = butter(4, [30.0, 300.0], btype="bandpass", fs=fs, output="sos")
    signals = []
    for m in MUSCLES:
        env = np.where(walking, amp[m] * (0.08 + _bumps(phase, SHAPES[m])), 2.0)
        carrier = sosfilt(sos, rng.standard_normal(len(t)))
        carrier /= np.std(carrier)
        x = env * carrier + 3.0 * rng.standard_normal(len(t)) + 25.0 * np.sin(2 * np.pi * 1.1 * t) * walking
        signals.append(EdfSignal(m, "uV", fs, x))
    fsw = np.where(walking, (phase < 60.0).astype(float), 1.0) + 0.02 * rng.standard_normal(len(t))
    signals.append(EdfSignal("FS", "V", fs, fsw))
    emg_start = T0 + dt.timedelta(seconds=-30.0)  # what the EMG's clock says (a whole second)
    if path.suffix == ".edf":
        write_edf(path, emg_start.astimezone().replace(tzinfo=None), signals, record_s=1.0)
    else:
        cols = ["time"] + [s.label for s in signals]
        data = np.column_stack([np.arange(len(t)) / fs] + [s.data for s in signals])
        np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.4f")


# --- the paper's group -----------------------------------------------------------------------
#: the paper's participants (Table: subject information): name -> body mass, kg
PAPER_WEARERS = {"AB01": 77.6, "AB02": 76.0, "AB03": 72.0, "AB04": 60.2, "AB05": 74.5}
#: m/s, the treadmill speeds of the paper's metabolic and heart-rate figure
PAPER_SPEEDS = (0.6, 1.0, 1.4)
#: W/kg, mean and SD across subjects at each speed, as the paper reports them
PAPER_METABOLIC = {"No Exo": ((4.9, 0.7), (6.0, 1.2), (6.8, 0.9)), "Assist On": ((4.5, 0.3), (5.5, 0.1), (5.9, 0.0))}
#: %, the paper's reductions of Assist On against Assist Off (metabolic rate, heart rate) and of heart rate against No Exo
PAPER_REDUCTION_VS_OFF = {"metabolic_rate": (14.5, 14.6, 15.4), "heart_rate": (6.3, 6.8, 7.6)}
PAPER_HR_REDUCTION_VS_NOEXO = (4.4, 3.4, 8.8)
#: bpm, No Exo heart rate (mean, SD) per speed: the paper gives only reductions, these are assumed
PAPER_HR_NOEXO_ASSUMED = ((100.0, 8.0), (108.0, 8.0), (118.0, 8.0))


def _exact(mean: float, sd: float, z: np.ndarray) -> np.ndarray:
    """Values whose sample mean and SD (ddof 1) are exactly ``mean`` and ``sd``."""
    return mean + sd * z


def paper_group(seed: int = 1) -> list[Any]:
    """The long table of a group built from the paper's reported means and SDs: five subjects
    (AB01-AB05) at three speeds whose mean +- SD across subjects are the paper's (metabolic
    rate No Exo and Assist On as reported; Assist Off's mean from the reported reduction
    against it, its SD No Exo's; heart rate from the reported reductions on the assumed No Exo
    values :data:`PAPER_HR_NOEXO_ASSUMED`). Each subject keeps one rank in every condition."""
    from exo_pbbo.study.tidy import Row

    rng = np.random.default_rng([check_seed(seed), 32])
    names = list(PAPER_WEARERS)
    rows: list[Row] = []
    for i, v in enumerate(PAPER_SPEEDS):
        z = rng.standard_normal(len(names))
        z = (z - z.mean()) / z.std(ddof=1)
        (m0, s0), (m_on, s_on) = PAPER_METABOLIC["No Exo"][i], PAPER_METABOLIC["Assist On"][i]
        met = {"No Exo": _exact(m0, s0, z), "Assist On": _exact(m_on, s_on, z),
               "Assist Off": _exact(m_on / (1 - PAPER_REDUCTION_VS_OFF["metabolic_rate"][i] / 100), s0, z)}  # fmt: skip
        h0, hs = PAPER_HR_NOEXO_ASSUMED[i]
        h_on = h0 * (1 - PAPER_HR_REDUCTION_VS_NOEXO[i] / 100)
        hr = {"No Exo": _exact(h0, hs, z), "Assist On": _exact(h_on, 0.8 * hs, z),
              "Assist Off": _exact(h_on / (1 - PAPER_REDUCTION_VS_OFF["heart_rate"][i] / 100), hs, z)}  # fmt: skip
        for outcome, unit, vals in (("metabolic_rate", "W/kg", met), ("heart_rate", "bpm", hr)):
            for cond in ("No Exo", "Assist Off", "Assist On"):
                for k, who in enumerate(names):
                    rows.append(Row(who, "paper", cond, v, 1, outcome, float(vals[cond][k]), unit))
    return rows

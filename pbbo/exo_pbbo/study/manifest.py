"""The study folder: ``study.yaml`` says, per wearer, the body mass and each session's files.

::

    steady_s: 180            # the last 3 minutes of each condition
    wearers:
      AB01:
        body_mass_kg: 77.6
        sessions:
          - recording: AB01/treadmill.mcap
            metabolic: {file: AB01/k5.csv, start: "2026-12-16T09:00:00+01:00",
                        columns: {time: t, vo2: VO2, vco2: VCO2}}
            emg: {file: AB01/emg.edf, columns: {RF: RF, BF: BF}, footswitch: FS}

Paths are relative to the folder. ``exo study add`` writes entries (checking each file
first); the file is checked by the one validation engine, so a typo names its key.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import yaml

from exo_pbbo.study.tables import InputError
from exo_protocol.config_loader import ConfigError, build, parse_yaml, read_config_text, setting, to_dict
from exo_protocol.schema import SchemaError

#: kg, the body masses a study takes (open interval): no adult walker weighs outside it.
BODY_MASS_KG = (20.0, 300.0)
#: s, the longest steady-state window (and condition) a study averages.
MAX_STEADY_S = 3600.0
#: bytes, the largest study.yaml read (a study of hundreds of wearers is a few hundred kB).
MAX_MANIFEST_BYTES = 16 << 20
#: characters of a wearer's name; it names their folder in the study (``<study>/<wearer>``).
MAX_WEARER_CHARS = 100


@dataclass(frozen=True)
class MetabolicSource:
    file: str = setting(doc="breath-by-breath CSV")
    start: str | None = setting(None, doc="ISO 8601 wall-clock time of the file's zero, if its times are relative")
    columns: dict[str, str] = setting({}, doc="role (time, vo2, vco2) -> column name")
    units: str = setting("mL/min", choices=("mL/min", "L/min"))


@dataclass(frozen=True)
class EmgSource:
    file: str = setting(doc="EDF or CSV")
    start: str | None = setting(None, doc="ISO 8601 wall-clock time of the first sample (EDF: overrides its header)")
    columns: dict[str, str] = setting({}, doc="muscle -> signal label or column")
    footswitch: str | None = setting(None, doc="heel-contact signal label or column")
    fs_hz: float | None = setting(None, gt=0, le=100000, doc="Hz, for a CSV without a time column")
    time_column: str | None = setting(None, doc="CSV column of seconds")
    scale_to_uv: float = setting(1.0, gt=0, doc="factor from the file's units to uV (1000 for mV)")
    offset_s: float | None = setting(None, ge=-3600, le=3600, doc="s added to the EMG clock; None: found by the alignment check")


@dataclass(frozen=True)
class StudySession:
    recording: str = setting(doc="MCAP recording with condition marks")
    metabolic: MetabolicSource | None = None
    emg: EmgSource | None = None
    label: str = ""


@dataclass(frozen=True)
class WearerEntry:
    body_mass_kg: float | None = setting(None, gt=BODY_MASS_KG[0], lt=BODY_MASS_KG[1], doc="kg")
    sessions: list[StudySession] = setting([])


@dataclass(frozen=True)
class StudyManifest:
    steady_s: float = setting(180.0, gt=0, le=MAX_STEADY_S, doc="s, the end of each condition averaged (paper: last 3 of 5 min)")
    emg_window_s: float = setting(0.1, gt=0, le=2, doc="s, the RMS window of A_t")
    emg_band_hz: list[float] = setting([20.0, 450.0], length=2, gt=0, doc="Hz, the EMG band-pass")
    assist_threshold_nm: float = setting(0.5, ge=0, le=50, doc="Nm, |tau_d| above which a sample counts as assisted (mechanics)")
    ci_level: float = setting(0.95, gt=0.5, lt=1.0, doc="the confidence level of the group report's intervals")
    alpha: float = setting(0.05, gt=0.0, lt=0.5, doc="the group report's significance level (Holm-adjusted p below it)")
    wearers: dict[str, WearerEntry] = setting({})


MANIFEST = "study.yaml"


def load_manifest(folder: str | Path) -> StudyManifest:
    """The folder's ``study.yaml`` (an empty study if there is none yet)."""
    p = Path(folder) / MANIFEST
    if not p.exists():
        return StudyManifest()
    try:
        size = p.stat().st_size
    except OSError as err:
        raise InputError(f"{p}: cannot read ({err.strerror or err})") from None
    if size > MAX_MANIFEST_BYTES:
        raise InputError(f"{p}: {size} bytes, more than a study file holds ({MAX_MANIFEST_BYTES >> 20} MiB at most)")
    try:
        return _from_text(read_config_text(p), p)
    except (ConfigError, SchemaError) as err:
        raise InputError(f"{p}: {err}") from None


def _from_text(text: str, where: Path) -> StudyManifest:
    m = build(StudyManifest, parse_yaml(text, str(where)) or {})
    for name in m.wearers:
        why = wearer_name_problem(name)
        if why:
            raise InputError(f"{where}: wearers: {why}")
    return m


def chosen_wearers(m: StudyManifest, folder: str | Path, wearers: list[str] | None) -> list[str]:
    """``wearers`` (default: every wearer of the study, sorted), each checked to be in it."""
    names = list(wearers) if wearers else sorted(m.wearers)
    if not names:
        raise InputError(f"study {folder}: no wearers yet (exo study add WEARER ... or exo study synth WEARER)")
    unknown = [w for w in names if w not in m.wearers]
    if unknown:
        raise InputError(f"study {folder}: no wearer {unknown[0]!r} (wearers: {', '.join(sorted(m.wearers)) or 'none'})")
    return names


def wearer_name_problem(name: object) -> str | None:
    """Why ``name`` cannot be a wearer of a study (it names a folder inside the study's), or None."""
    if not isinstance(name, str) or not name.strip():
        return f"a wearer needs a name, got {name!r}"
    if len(name) > MAX_WEARER_CHARS:
        return f"a wearer's name has at most {MAX_WEARER_CHARS} characters, got {len(name)}"
    if name != name.strip() or name in (".", "..") or name.startswith(".") or any(c in name for c in "/\\"):
        return f"wearer {name!r}: a name is one folder inside the study (no / or \\, no leading dot, no outer spaces)"
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        return f"wearer {name!r}: a name holds no control characters"
    return None


def check_wearer_name(name: str) -> str:
    """``name`` if it can be a wearer of a study; :class:`InputError` saying why not otherwise."""
    why = wearer_name_problem(name)
    if why:
        raise InputError(why)
    return name


def save_manifest(folder: str | Path, m: StudyManifest) -> Path:
    """Write ``study.yaml`` atomically."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / MANIFEST
    text = "# exo-pbbo study: written by `exo study add`, safe to edit (checked on load)\n"
    text += yaml.safe_dump(_clean(to_dict(m)), sort_keys=False, allow_unicode=True)
    try:  # never a file that the next command could not read back
        _from_text(text, p)
    except (ConfigError, SchemaError) as err:
        raise InputError(f"{p} left as it was: {err}") from None
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".study-", suffix=".yaml")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def _clean(d):  # noqa: ANN001, ANN202 - drop None and empty values to keep the file short
    if isinstance(d, dict):
        return {k: _clean(v) for k, v in d.items() if v is not None and v != {} and v != ""}
    if isinstance(d, list):
        return [_clean(v) for v in d]
    return d


def with_session(m: StudyManifest, wearer: str, session: StudySession, body_mass_kg: float | None) -> StudyManifest:
    """``m`` with ``session`` added to ``wearer`` (and the body mass set, if given)."""
    check_wearer_name(wearer)
    w = m.wearers.get(wearer, WearerEntry())
    sessions = [s for s in w.sessions if s.recording != session.recording] + [session]
    w = replace(w, sessions=sessions, body_mass_kg=body_mass_kg if body_mass_kg is not None else w.body_mass_kg)
    return replace(m, wearers={**m.wearers, wearer: w})


def resolve(folder: str | Path, path: str) -> Path:
    """A manifest path (relative to the study folder, or absolute)."""
    p = Path(path)
    return p if p.is_absolute() else Path(folder) / p


def relative(folder: str | Path, path: str | Path) -> str:
    """``path`` as the manifest stores it: relative to the folder when inside it."""
    p, f = Path(path).resolve(), Path(folder).resolve()
    try:
        return str(p.relative_to(f))
    except ValueError:
        return str(p)

# ruff: noqa: E501, E702, E731 - a one-off probe, kept as run
"""Probe of issue 28's table, config and wearer-name inputs, in process (the daemon's command
handlers on a real profiles.yaml) and as commands (`exo check-config`, `exo daemon run`, `exo
wearer`); one line per input: SILENT-ACCEPT where a bad input was taken (or left a file the
next start cannot read, or a config error that systemd would restart in a loop), TRACEBACK
where one was printed.

    .venv/bin/python docs/measurements/2026-12-23-tables-config-names-probe.py . .venv/bin/exo
"""

import json
import shutil
import stat
import subprocess
import sys
import tempfile
import unicodedata
from pathlib import Path

import yaml

from exo_daemon.assembly import build_daemon
from exo_daemon.control.table_file import load_tables
from exo_daemon.network.commands import Commands
from exo_daemon.network.trials import TrialTracker
from exo_daemon.settings import build_exo_config
from exo_daemon.simulation.backend import SimulatedMotors
from exo_daemon.simulation.walker import Treadmill
from exo_protocol import wire

ROOT = Path(sys.argv[1])
EXO = sys.argv[2]
GOOD = [15.0, 5.0, 37.0, 1.0, 65.0, -9.0]
cfg = build_exo_config(yaml.safe_load((ROOT / "config/exo.yaml").read_text()))
results = []


def note(name, bad_accepted, tb=False, detail=""):
    results.append((name, bad_accepted, tb))
    print(f"{'SILENT-ACCEPT' if bad_accepted else 'ok          '} {'TRACEBACK' if tb else '         '} {name}: {detail[:150]}")


def commands(path):
    loaded = load_tables(path, cfg.safe_bounds, cfg.actuator.peak_torque)
    dm = build_daemon(cfg, loaded.tables.active(), SimulatedMotors(cfg, Treadmill(1.0)))
    return Commands(cfg, dm.loop, dm.profile, TrialTracker(), loaded.tables, path, lambda t: None, lambda: None, lambda: None), loaded


def send(c, handler, body):
    try:
        r = wire.decode(getattr(c, handler)(json.dumps({"v": 2} | body).encode()))
        return r.ok, getattr(r, "error", ""), False
    except wire.Refused as err:
        return False, str(err), False
    except wire.ProtocolError as err:
        return False, str(err), False
    except Exception as err:  # noqa
        return False, f"{type(err).__name__}: {err}", True


tmp = Path(tempfile.mkdtemp())


def fresh(data=None, header=""):
    d = Path(tempfile.mkdtemp(dir=tmp))
    p = d / "profiles.yaml"
    shutil.copy(ROOT / "config/profiles.yaml", p)
    if data is not None:
        p.write_text(header + yaml.safe_dump(data, allow_unicode=True))
    return p


base = yaml.safe_load((ROOT / "config/profiles.yaml").read_text())["profiles"]
one = [{"speed_mps": 1.0, "params": GOOD}]
# W1: 300 selects of new names, then a restart
p = fresh()
c, _ = commands(p)
oks = [send(c, "wearer", {"type": "wearer_select", "wearer": f"n{i}"}) for i in range(300)]
restart = load_tables(p, cfg.safe_bounds, cfg.actuator.peak_torque)
note(
    "W1 300 wearer_select new names + restart",
    restart.problem is not None,
    any(o[2] for o in oks),
    f"accepted {sum(o[0] for o in oks)}; restart: {restart.problem}",
)
# W2/W3: a full file
full = {"profiles": base, "wearers": {f"w{i:03d}": one for i in range(256)}}
for name, handler, body in (
    ("W2 wearer_select new name, file full", "wearer", {"type": "wearer_select", "wearer": "new"}),
    ("W3 table_set new wearer, file full", "table", {"type": "table_set", "wearer": "new", "speed_mps": 1.0, "params": GOOD}),
):
    p = fresh(full)
    c, _ = commands(p)
    ok, err, tb = send(c, handler, body)
    after = load_tables(p, cfg.safe_bounds, cfg.actuator.peak_torque).problem
    note(name, ok or after is not None, tb, (err or "accepted") + (f"; yet the file changed: {after}" if after else ""))
# W4: 33rd row
p = fresh({"profiles": base, "wearers": {"kim": [{"speed_mps": round(0.2 + 0.07 * i, 2), "params": GOOD} for i in range(32)]}})
c, _ = commands(p)
ok, err, tb = send(c, "table", {"type": "table_set", "wearer": "kim", "speed_mps": 2.45, "params": GOOD})
after = load_tables(p, cfg.safe_bounds, cfg.actuator.peak_torque).problem
note("W4 33rd speed row", ok or after is not None, tb, (err or "accepted") + (f"; yet the file changed: {after}" if after else ""))
for name, wearer in (("W5 rows: [] default", ""), ("W6 rows: [] wearer", "kim")):
    p = fresh({"profiles": base, "wearers": {"kim": one}})
    c, _ = commands(p)
    ok, err, tb = send(c, "table", {"type": "table_set", "wearer": wearer, "rows": []})
    note(name, ok, tb, err or "accepted")
p = fresh()
c, _ = commands(p)
r = [send(c, "table", {"type": "table_set", "delete_speed_mps": v}) for v in (0.6, 1.0, 1.4)]
note("W7 delete the default's last row", r[2][0], any(x[2] for x in r), r[2][1] or "accepted")
p = fresh({"profiles": base, "wearers": {"Kim": one, "Zoé": one}})
c, _ = commands(p)
ok, err, tb = send(c, "table", {"type": "table_set", "wearer": "kim", "speed_mps": 0.8, "params": GOOD})
note("W8 table_set kim next to Kim", len(c.tables.wearers) != 2, tb, f"wearers {sorted(c.tables.wearers)}")
ok, err, tb = send(c, "table", {"type": "table_set", "wearer": unicodedata.normalize("NFD", "Zoé"), "speed_mps": 0.8, "params": GOOD})
note("W9 table_set NFD Zoé next to NFC", len(c.tables.wearers) != 2, tb, f"wearers {[ascii(n) for n in sorted(c.tables.wearers)]}")
ok, err, tb = send(c, "wearer", {"type": "wearer_select", "wearer": "KIM"})
note("W10 wearer_select KIM", len(c.tables.active()) != 2, tb, f"selected {c.tables.selected!r}, active rows {len(c.tables.active())}")
r = wire.decode(c.table(json.dumps({"v": 2, "type": "table_get", "wearer": "kIm"}).encode()))
note("W11 table_get kIm", len(r.rows) != 2, False, f"rows {len(r.rows)}")
p = fresh({"profiles": base}, "# clinic note\n")
p.chmod(0o640)
c, _ = commands(p)
send(c, "table", {"type": "table_set", "speed_mps": 0.8, "params": GOOD})
note("W12 a save keeps mode 0640", stat.S_IMODE(p.stat().st_mode) != 0o640, False, oct(stat.S_IMODE(p.stat().st_mode)))
note("W13 a save keeps the leading comment", not p.read_text().startswith("# clinic note"), False, p.read_text().splitlines()[0])


def run(*args, timeout=20):
    try:
        return subprocess.run([EXO, *args], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as e:
        dec = lambda b: b.decode() if isinstance(b, bytes) else (b or "")
        return subprocess.CompletedProcess(e.cmd, "running", dec(e.stdout), dec(e.stderr))


def folder_with(exo_text=None, profiles_text=None, listen=True):
    d = Path(tempfile.mkdtemp(dir=tmp))
    shutil.copytree(ROOT / "config", d, dirs_exist_ok=True)
    exo = yaml.safe_load((d / "exo.yaml").read_text())
    exo["network"]["listen"] = ["tcp/127.0.0.1:0"]
    (d / "exo.yaml").write_text(yaml.safe_dump(exo, sort_keys=False))
    if exo_text is not None:
        (d / "exo.yaml").write_bytes(exo_text if isinstance(exo_text, bytes) else exo_text.encode())
    if profiles_text is not None:
        (d / "profiles.yaml").write_text(profiles_text)
    return d


shipped = (ROOT / "config/exo.yaml").read_text()
cut = shipped[: shipped.index("learning_gain: 0.5") + len("learning_gain: 0")]
nosafety = yaml.safe_load(shipped)
nosafety.pop("safety")
unit = (ROOT / "systemd/exo-daemon.service").read_text()
prevent = [l for l in unit.splitlines() if l.startswith("RestartPreventExitStatus=")]
for name, text in (
    ("C1 exo.yaml cut after 'learning_gain: 0'", cut),
    ("C2 empty exo.yaml", ""),
    ("C3 comment-only exo.yaml", "# x\n"),
    ("C4 exo.yaml without safety", yaml.safe_dump(nosafety)),
    ("C5 binary exo.yaml", b"\x00\x01\x02"),
):
    d = folder_with(text)
    chk = run("check-config", "--config", str(d))
    dr = run("daemon", "run", "--config", str(d), timeout=8)
    restarts = dr.returncode not in (0, "running") and not any(str(dr.returncode) in l.split("=")[1].split() for l in prevent)
    silent = chk.returncode == 0 or dr.returncode == "running" or restarts
    tb = "Traceback" in chk.stderr + dr.stderr
    note(
        name,
        silent,
        tb,
        f"check-config rc {chk.returncode}; daemon run rc {dr.returncode}{' (systemd restarts it)' if restarts else ''}: {(chk.stderr or chk.stdout).strip()[:90]}",
    )
for name, text in (("C6 empty profiles.yaml", ""), ("C7 comment-only profiles.yaml", "# table later\n")):
    d = folder_with(profiles_text=text)
    chk = run("check-config", "--config", str(d))
    silent = chk.returncode == 0 and "warning" not in chk.stderr
    note(name, silent, "Traceback" in chk.stderr, f"check-config rc {chk.returncode}: {(chk.stderr or chk.stdout).strip()[:120]}")
d = folder_with(profiles_text="profiles: []\n")
dr = run("daemon", "run", "--config", str(d), "--mode", "table", timeout=10)
out = (dr.stdout or "") + (dr.stderr or "")
note(
    "C8 daemon run --mode table, no rows",
    "starting table" in out and "no table" not in out.lower(),
    "Traceback" in out,
    out.strip().replace("\n", " | ")[:160],
)
store = tmp / "s.db"
run("wearer", "--store", str(store), "add", "kim")
run("wearer", "--store", str(store), "add", "Zoé")
for name, args in (
    ("C9 exo wearer add Kim next to kim", ["add", "Kim"]),
    ("C10 exo wearer add NFD Zoé", ["add", unicodedata.normalize("NFD", "Zoé")]),
):
    r = run("wearer", "--store", str(store), *args)
    note(name, r.returncode == 0, "Traceback" in r.stderr, (r.stdout + r.stderr).strip())
r = run("wearer", "--store", str(store), "show", "KIM", "--offline")
note("C11 exo wearer show KIM", False, "Traceback" in r.stderr, (r.stdout + r.stderr).strip().splitlines()[0])
print(f"TOTAL inputs {len(results)}, silent acceptances {sum(r[1] for r in results)}, tracebacks {sum(r[2] for r in results)}")

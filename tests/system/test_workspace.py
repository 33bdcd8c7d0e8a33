"""The root workspace (``pip install -e '.[dev]'``) stays the union of the distributions it
stands for: the same third-party dependencies, entry points and package data, one version."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PARTS = ("protocol", "daemon", "ui", "pbbo", "bench")


def project(folder: Path) -> dict:
    return tomllib.loads((folder / "pyproject.toml").read_text())


def name_of(requirement: str) -> str:
    return re.split(r"[<>=!~\[ ;]", requirement, maxsplit=1)[0].lower()


def test_the_workspace_depends_on_what_the_distributions_depend_on():
    root = project(ROOT)["project"]
    parts = {f: project(ROOT / f)["project"] for f in PARTS}
    ours = {p["name"] for p in parts.values()}
    theirs = {r for p in parts.values() for r in p["dependencies"] if name_of(r) not in ours}
    assert set(root["dependencies"]) == theirs


def test_the_workspace_registers_every_entry_point_of_the_distributions():
    root = project(ROOT)["project"]["entry-points"]
    union: dict[str, dict[str, str]] = {}
    for f in PARTS:
        for group, entries in project(ROOT / f)["project"].get("entry-points", {}).items():
            for name, value in entries.items():
                assert union.setdefault(group, {}).setdefault(name, value) == value, f"{group}.{name} differs between parts"
    assert root == union


def test_one_version_and_the_parts_pin_each_other_to_it():
    versions = {project(ROOT / f)["project"]["version"] for f in (*PARTS, ".")}
    assert len(versions) == 1, versions
    (version,) = versions
    for f in PARTS:
        for r in project(ROOT / f)["project"]["dependencies"]:
            if name_of(r).startswith("exo-"):
                assert r.endswith(f"=={version}"), f"{f}: {r}"


def test_package_data_links_point_at_the_cards_folders():
    for link in ROOT.glob("*/exo_*/data/*/*"):
        assert link.is_symlink(), f"{link} is a copy: package data links to config/ or systemd/"
        target = link.resolve()
        assert target.parent in (ROOT / "config", ROOT / "systemd") and target.exists(), f"{link} -> {target}"
    shipped = {p.name for p in ROOT.glob("*/exo_*/data/config/*")}
    assert shipped == {p.name for p in (ROOT / "config").iterdir()}, "a file of config/ is not shipped by any distribution"


def test_the_exo_gets_only_what_the_daemon_needs():
    deps = {name_of(r) for r in project(ROOT / "daemon")["project"]["dependencies"]}
    assert not deps & {"viser", "matplotlib", "bleak", "playwright", "scipy", "threadpoolctl", "exo-pbbo", "exo-panel"}
    protocol = {name_of(r) for r in project(ROOT / "protocol")["project"]["dependencies"]}
    assert not protocol & {"viser", "matplotlib", "bleak", "playwright", "python-can", "scipy"}

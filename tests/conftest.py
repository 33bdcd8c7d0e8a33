import os
import re
import shutil
import tempfile
from pathlib import Path

import pytest

# Commands the tests start read and write a copy of the shipped config, never the repository's
# own: a daemon that saves its table must not leave the checkout modified.
REPO_CONFIG = Path(__file__).resolve().parents[1] / "config"
_config_copy = Path(tempfile.mkdtemp(prefix="exo-tests-config-"))
shutil.copytree(REPO_CONFIG, _config_copy, dirs_exist_ok=True)
os.environ.setdefault("EXO_CONFIG_DIR", str(_config_copy))


def _fingerprint(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


_repo_config_before = _fingerprint(REPO_CONFIG)

from tests import shipped  # noqa: E402
from tests.helpers import MAY_SKIP, TOOLS, RunningDaemon, free_port  # noqa: E402

_skipped_areas: dict[str, int] = {}


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "needs(tool): the test needs a program from the machine (tests.helpers.TOOLS)")


def pytest_runtest_setup(item: pytest.Item) -> None:
    for mark in item.iter_markers("needs"):
        tool = TOOLS[mark.args[0]]
        if not tool.missing():
            continue
        if mark.args[0] in MAY_SKIP:
            pytest.skip(f"{tool.program} is not installed: {tool.area} is NOT tested [{mark.args[0]}]")
        pytest.fail(
            f"{tool.program} is not installed, so {tool.area} cannot be tested: `{tool.install}`"
            f" (or set EXO_TESTS_MAY_SKIP={mark.args[0]} to skip this area knowingly)",
            pytrace=False,
        )


_changed_key = pytest.StashKey[list[str]]()
_NOT_TESTED = re.compile(r"is NOT tested \[([\w-]+)\]")


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Count the tests skipped for a missing program, by area (the reports of every worker
    reach the process that prints the summary)."""
    if report.skipped:
        m = _NOT_TESTED.search(str(report.longrepr))
        if m:
            _skipped_areas[m[1]] = _skipped_areas.get(m[1], 0) + 1


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail the run if a test changed the repository's ``config/`` (and put it back)."""
    shipped.remove()
    shutil.rmtree(_config_copy, ignore_errors=True)
    after = _fingerprint(REPO_CONFIG)
    changed = sorted(set(after) ^ set(_repo_config_before) | {n for n in after if after[n] != _repo_config_before.get(n)})
    if not changed:
        return
    for name in changed:
        if name in _repo_config_before:
            (REPO_CONFIG / name).write_bytes(_repo_config_before[name])
        else:
            (REPO_CONFIG / name).unlink()
    session.config.stash[_changed_key] = changed
    session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:  # noqa: ANN001
    changed = config.stash.get(_changed_key, [])
    if changed:
        terminalreporter.write_sep("!", "A TEST CHANGED THE REPOSITORY'S config/ (restored)", red=True, bold=True)
        terminalreporter.write_line(f"  {', '.join(changed)}: a command ran without a --profiles/--config of its own", red=True)
    if not _skipped_areas:
        return
    tr = terminalreporter
    tr.write_sep("!", "AREAS NOT TESTED IN THIS RUN", red=True, bold=True)
    for name, n in sorted(_skipped_areas.items()):
        tool = TOOLS[name]
        tr.write_line(f"  {tool.area}: {n} tests skipped, {tool.program} is missing ({tool.install})", red=True, bold=True)


@pytest.fixture
def endpoint():
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def daemon(endpoint, tmp_path):
    table = tmp_path / "profiles.yaml"
    with RunningDaemon(endpoint, table) as d:
        yield d

import pytest

from tests.helpers import MAY_SKIP, TOOLS, RunningDaemon, free_port

_skipped_areas: dict[str, int] = {}


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "needs(tool): the test needs a program from the machine (tests.helpers.TOOLS)")


def pytest_runtest_setup(item: pytest.Item) -> None:
    for mark in item.iter_markers("needs"):
        tool = TOOLS[mark.args[0]]
        if not tool.missing():
            continue
        if mark.args[0] in MAY_SKIP:
            _skipped_areas[mark.args[0]] = _skipped_areas.get(mark.args[0], 0) + 1
            pytest.skip(f"{tool.program} is not installed: {tool.area} is NOT tested")
        pytest.fail(
            f"{tool.program} is not installed, so {tool.area} cannot be tested: `{tool.install}`"
            f" (or set EXO_TESTS_MAY_SKIP={mark.args[0]} to skip this area knowingly)",
            pytrace=False,
        )


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:  # noqa: ANN001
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

"""The daemon runs without scipy: exo-daemon does not depend on it, and nothing it imports does.

scipy is a dependency of exo-pbbo (the laptop) and of the development workspace only.
"""

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DAEMON = ROOT / "daemon" / "exo_daemon"

# What `exo daemon run` imports before its loop starts (exo_daemon.commands -> cli -> assembly,
# the loop, gait, network node), and what `exo daemon calibrate` adds.
RUN_IMPORTS = (
    "exo_daemon.commands",
    "exo_daemon.cli",
    "exo_daemon.assembly",
    "exo_daemon.control.interaction_control",
    "exo_daemon.gait.cycle_detector",
    "exo_daemon.gait.speed_calibration",
    "exo_daemon.network.node",
)


def test_the_daemons_start_imports_do_not_import_scipy():
    code = f"import sys\nimport {', '.join(RUN_IMPORTS)}\nprint(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]", res.stdout


def test_no_daemon_module_imports_scipy():
    # also the imports inside functions, which the start does not reach
    found = []
    for path in sorted(DAEMON.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            found += [f"{path.relative_to(ROOT)}:{node.lineno}" for n in names if n.split(".")[0] == "scipy"]
    assert not found, found


def dependencies(pyproject: Path) -> list[str]:
    return tomllib.loads(pyproject.read_text())["project"]["dependencies"]


def test_scipy_is_the_laptops_dependency_not_the_daemons():
    assert not [d for d in dependencies(ROOT / "daemon" / "pyproject.toml") if d.lower().startswith("scipy")]
    for laptop in (ROOT / "pbbo" / "pyproject.toml", ROOT / "pyproject.toml"):
        assert [d for d in dependencies(laptop) if d.lower().startswith("scipy")], laptop

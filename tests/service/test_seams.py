"""The seams between the packages (issue 17 section 4): who may import whom.

- The test harnesses (a real server process, a throwaway PostgreSQL) live in ``harness/``,
  which no distribution installs, and the service imports none of them.
- The client distribution (``client/``) imports nothing of the server (its own test,
  tests/service/test_client_alone.py, runs it where the server cannot be imported).
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _imports(path: Path) -> set[str]:
    """Every module an ``import`` or ``from ... import`` of ``path`` names (absolute)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_the_service_imports_no_harness() -> None:
    for path in sorted((ROOT / "service").rglob("*.py")):
        harnesses = {name for name in _imports(path) if name.split(".")[0] == "harness"}
        assert not harnesses, f"{path.relative_to(ROOT)} imports {sorted(harnesses)}"


def test_no_distribution_installs_the_harness() -> None:
    find = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    included = find["packages"]["find"]["include"]
    assert not [pattern for pattern in included if pattern.startswith("harness")]
    assert (ROOT / "harness" / "process.py").is_file()
    assert not (ROOT / "service" / "process.py").exists()
    assert not (ROOT / "service" / "pgcluster.py").exists()


def test_the_client_imports_nothing_of_the_server() -> None:
    for path in sorted((ROOT / "client").rglob("*.py")):
        server = {name for name in _imports(path) if name.split(".")[0] in ("service", "models")}
        assert not server, f"{path.relative_to(ROOT)} imports {sorted(server)}"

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


def _service_modules() -> dict[str, Path]:
    """``service.x.y`` -> its file, for every module of the service package."""
    modules = {}
    for path in sorted((ROOT / "service").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def _package(module: str, modules: dict[str, Path]) -> str:
    """The package a module belongs to: ``service.images`` for ``service.images.router``."""
    if modules.get(module, Path()).name == "__init__.py":
        return module
    return module.rpartition(".")[0]


def _private_imports(path: Path) -> list[tuple[str, str]]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found += [(node.module, a.name) for a in node.names if a.name.startswith("_")]
    return [(module, name) for module, name in found if module.split(".")[0] == "service"]


def _resource(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 and parts[0] == "service" else None


def test_no_private_name_is_imported_across_packages() -> None:
    modules = _service_modules()
    crossings = [
        f"{importer}: from {module} import {name}"
        for importer, path in modules.items()
        for module, name in _private_imports(path)
        if _package(module, modules) != _package(importer, modules)
    ]
    assert not crossings


def test_the_settings_import_no_resource() -> None:
    imported = _imports(ROOT / "service" / "settings.py")
    assert not [name for name in imported if _resource(name) is not None], imported


def test_resource_packages_do_not_import_each_other_in_a_circle() -> None:
    edges: dict[str, set[str]] = {}
    for importer, path in _service_modules().items():
        source = _resource(importer)
        for name in _imports(path):
            target = _resource(name)
            if source and target and target != source:
                edges.setdefault(source, set()).add(target)

    def reaches(start: str, goal: str, seen: set[str]) -> bool:
        for step in edges.get(start, ()):
            if step == goal or (step not in seen and reaches(step, goal, seen | {step})):
                return True
        return False

    circles = sorted(package for package in edges if reaches(package, package, {package}))
    assert not circles, {package: sorted(edges[package]) for package in circles}

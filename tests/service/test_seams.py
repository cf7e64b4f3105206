"""The seams between the packages (issue 17 section 4): who may import whom, and the
shape of the house (issue 17's "Done when"), checked on the tree so that it cannot regress.

- The test harnesses (a real server process, a throwaway PostgreSQL) live in ``harness/``,
  which no distribution installs, and the service imports none of them.
- The client distribution (``client/``) imports nothing of the server (its own test,
  tests/service/test_client_alone.py, runs it where the server cannot be imported).
- No private name is imported across packages (service, models, client).
- No module of models/, service/ or client/ is over 800 lines, and no function of the
  code (those and harness/, benchmarks/) over 120.
- The service does no linear algebra (no ``@``, no numpy or scipy products or
  factorisations: those are models', e.g. `models.estimators.LinearOperator`).
- The service never asks an estimator its kind: no comparison with a training method's
  or a stored kind's name, no ``isinstance`` against an estimator or result type; what
  differs between kinds is asked of the registries (`models.estimators.kinds`).
"""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MAX_MODULE_LINES = 800
MAX_FUNCTION_LINES = 120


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


def _service_modules(top: str = "service") -> dict[str, Path]:
    """``service.x.y`` -> its file, for every module of a top-level package."""
    modules = {}
    for path in sorted((ROOT / top).rglob("*.py")):
        parts = path.relative_to(ROOT / _source_root(top)).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def _source_root(top: str) -> str:
    """Where a top-level directory's modules are importable from (the client's ``client/``)."""
    return top if top == "client" else "."


def _package(module: str, modules: dict[str, Path]) -> str:
    """The package a module belongs to: ``service.images`` for ``service.images.router``."""
    if modules.get(module, Path()).name == "__init__.py":
        return module
    return module.rpartition(".")[0]


def _private_imports(path: Path, top: str = "service") -> list[tuple[str, str]]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found += [(node.module, a.name) for a in node.names if a.name.startswith("_")]
    return [(module, name) for module, name in found if module.split(".")[0] == top]


def _resource(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 and parts[0] == "service" else None


@pytest.mark.parametrize("top", ["service", "models", "client"])
def test_no_private_name_is_imported_across_packages(top: str) -> None:
    every = {**_service_modules("service"), **_service_modules("models")}
    every |= _service_modules("client")
    crossings = [
        f"{importer}: from {module} import {name}"
        for importer, path in _service_modules(top).items()
        for first in ("service", "models", "brdf_client")
        for module, name in _private_imports(path, first)
        if _package(module, every) != _package(importer, every)
    ]
    assert not crossings


def _private_modules(path: Path) -> list[str]:
    """The private modules (a ``_name`` part) that a file imports."""
    return sorted(
        name for name in _imports(path)
        if any(part.startswith("_") and part != "__init__" for part in name.split("."))
    )  # fmt: skip


def test_a_private_module_is_imported_only_inside_its_package() -> None:
    crossings = [
        f"{importer} imports {name}"
        for top in ("service", "models", "client")
        for importer, path in _service_modules(top).items()
        for name in _private_modules(path)
        if name.split(".")[0] in ("service", "models", "brdf_client")
        and not importer.startswith(name.rpartition(".")[0] + ".")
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


def _code(*tops: str) -> Iterator[Path]:
    for top in tops:
        yield from (p for p in sorted((ROOT / top).rglob("*.py")) if "node_modules" not in p.parts)


def test_no_module_is_over_800_lines() -> None:
    long = {
        str(path.relative_to(ROOT)): lines
        for path in _code("models", "service", "client")
        if (lines := len(path.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES
    }
    assert not long, f"split these modules (at most {MAX_MODULE_LINES} lines): {long}"


def test_no_function_is_over_120_lines() -> None:
    long = {}
    for path in _code("models", "service", "client", "harness", "benchmarks"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                start = min([node.lineno, *(d.lineno for d in node.decorator_list)])
                assert node.end_lineno is not None
                if (lines := node.end_lineno - start + 1) > MAX_FUNCTION_LINES:
                    long[f"{path.relative_to(ROOT)}::{node.name}"] = lines
    assert not long, f"break these functions up (at most {MAX_FUNCTION_LINES} lines): {long}"


_PRODUCTS = frozenset({
    "cholesky", "cross", "dot", "eig", "eigh", "einsum", "inner", "inv", "kron", "linalg",
    "lstsq", "matmul", "outer", "pinv", "qr", "solve", "svd", "tensordot", "vdot",
})  # fmt: skip
"""Attributes that are linear algebra (``np.einsum``, ``x.dot``, ``np.linalg`` ...)."""


def _linear_algebra(tree: ast.AST) -> Iterator[tuple[int, str]]:
    for node in ast.walk(tree):
        if isinstance(node, ast.BinOp | ast.AugAssign) and isinstance(node.op, ast.MatMult):
            yield node.lineno, "@"
        elif isinstance(node, ast.Attribute) and node.attr in _PRODUCTS:
            # numpy's own (np.einsum, np.linalg, x.dot), not a ufunc's np.add.outer
            base = node.value.id if isinstance(node.value, ast.Name) else None
            if node.attr in ("linalg", "dot") or base in ("np", "numpy", "scipy"):
                yield node.lineno, node.attr
        elif isinstance(node, ast.Import | ast.ImportFrom):
            modules = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.module:
                modules += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for module in modules:
                if module.split(".")[0] in ("numpy", "scipy") and "linalg" in module.split("."):
                    yield node.lineno, module


def test_the_service_does_no_linear_algebra() -> None:
    found = [
        f"{path.relative_to(ROOT)}:{line}: {what}"
        for path in _code("service")
        for line, what in _linear_algebra(ast.parse(path.read_text(encoding="utf-8")))
    ]
    assert not found, "the service's products belong in models/ (LinearOperator, ...)"


def test_the_linear_algebra_check_sees_products() -> None:
    source = (
        "import numpy as np\n"
        "from scipy.linalg import solve\n"
        "y = W @ v\n"
        "z = np.einsum('ij,j', W, v) + image.dot(luma)\n"
        "y = v * 2.0 + np.add.outer(a, b)\n"
        "n = np.linalg.norm(v)\n"
    )
    found = sorted(_linear_algebra(ast.parse(source)))
    assert found == [(2, "scipy.linalg"), (2, "scipy.linalg.solve"), (3, "@"), (4, "dot"),
                     (4, "einsum"), (6, "linalg")]  # fmt: skip


def _kind_names() -> frozenset[str]:
    from models.estimators.kinds import KINDS, TRAINING, training_method

    training_method("wiener")  # loads every kind's module, so both registries are full
    return frozenset(KINDS) | frozenset(TRAINING)


def _kind_questions(tree: ast.AST, names: frozenset[str]) -> Iterator[tuple[int, str]]:
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            for part in ast.walk(node):
                if isinstance(part, ast.Constant) and part.value in names:
                    yield node.lineno, f"compares with {part.value!r}"
        elif isinstance(node, ast.Call) and getattr(node.func, "id", None) == "isinstance":
            for part in ast.walk(node.args[-1]):
                name = getattr(part, "id", None) or getattr(part, "attr", None) or ""
                typed = name.endswith(("Estimator", "Estimation", "Result"))
                if typed and not name.startswith("Stored"):  # a storage row is no kind
                    yield node.lineno, f"isinstance(..., {name})"
        elif isinstance(node, ast.MatchValue) and getattr(node.value, "value", None) in names:
            yield node.lineno, "match"


def test_the_service_asks_no_estimator_its_kind() -> None:
    names = _kind_names()
    assert {"linear", "mixture", "model_fit", "wiener", "wiener_mixture"} <= names
    found = [
        f"{path.relative_to(ROOT)}:{line}: {what}"
        for path in _code("service")
        for line, what in _kind_questions(ast.parse(path.read_text(encoding="utf-8")), names)
    ]
    assert not found, "ask the estimator (models.estimators.kinds) or the training registry"


def test_the_kind_check_sees_kind_questions() -> None:
    source = (
        'if job.method == "model_fit": pass\n'
        'if kind in ("mixture", "x"): pass\n'
        "if isinstance(e, MixtureEstimator): pass\n"
        "if isinstance(row, StoredEstimator): pass\n"
    )
    found = [line for line, _ in _kind_questions(ast.parse(source), _kind_names())]
    assert found == [1, 2, 3]

"""Every public function and class of models/ carries a doctested Examples section.

pytest runs the Examples as doctests (``--doctest-modules`` over models/, pyproject.toml);
this test fails when a public name has none, so a new one cannot ship without.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import models

EXEMPT_MODULES = {"errors"}
"""Exception classes: their use is shown where they are raised."""

PENDING = {
    "fitting": {"FitResult"},
    "simulation": {"ConditionResult", "SimulationResult", "gap_sweep", "run_simulation"},
    "simulation_report": {"format_table", "main", "to_json", "write_plots"},
}  # fmt: skip
"""Names still without Examples (the experiment's runs take seconds; the rest is to do).
Shrink this list; never grow it."""


def _public(module: object) -> list[str]:
    return [
        name
        for name in getattr(module, "__all__", [])
        if inspect.isfunction(getattr(module, name)) or inspect.isclass(getattr(module, name))
    ]


def test_public_names_have_examples() -> None:
    missing = {}
    for info in pkgutil.walk_packages(models.__path__, prefix="models."):
        module_name = info.name.removeprefix("models.")
        if any(part.startswith("_") for part in module_name.split(".")):
            continue
        if module_name in EXEMPT_MODULES:
            continue
        module = importlib.import_module(info.name)
        names = [
            name
            for name in _public(module)
            if "Examples" not in (inspect.getdoc(getattr(module, name)) or "")
            and name not in PENDING.get(module_name, set())
        ]
        if names:
            missing[module_name] = names
    assert not missing, f"public names without an Examples section: {missing}"


def test_pending_names_exist() -> None:
    # a pending name that was renamed or removed must leave the list too
    for module_name, names in PENDING.items():
        module = importlib.import_module(f"models.{module_name}")
        assert names <= set(_public(module)), (module_name, names - set(_public(module)))

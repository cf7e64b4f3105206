"""The figures of the last release, printed beside each new figure (a regression guard).

``benchmarks/baseline.json`` records, per benchmark, the figures a release measured, the
settings they were measured with, and where (commit, date, machine, load). The benchmarks
print a "vs baseline" column: the new figure over the recorded one, oriented so that
above 1 is better (a rate that rose, a time that fell), marked ``SLOWER`` when it is worse
by more than `NOISE` (a shared machine's figures move by that much from run to run).
Nothing is asserted: a slowdown is seen when it lands, in the printed table.

Offers:

- `Baseline`, `load_baseline(path)`: the recorded figures of one benchmark.
- `versus(value, base, higher_is_better)`: the text of the "vs baseline" column.
- `higher_is_better(unit)`: whether a figure in ``unit`` is better when larger.
- `record_baseline(benchmark, figures, settings, path)`: write a run's figures as the
  baseline of ``benchmark`` (``--record-baseline`` of the benchmarks), with the commit,
  the machine and its load.
- `guard(benchmark, figures, settings, ...)`: the lines of a benchmark's "vs baseline"
  table (each figure, its unit and the column), or the recording of a new baseline.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "BASELINE_PATH",
    "NOISE",
    "Baseline",
    "guard",
    "higher_is_better",
    "load_baseline",
    "record_baseline",
    "versus",
]

#: The committed baseline file.
BASELINE_PATH = Path(__file__).with_name("baseline.json")
#: A figure worse than the baseline by more than this fraction is marked SLOWER.
NOISE = 0.10
#: Units of figures that are better when smaller (times, errors).
_LOWER_IS_BETTER = frozenset({"s", "ms", "us", "ms/req", "rmse", "rho"})


def higher_is_better(unit: str) -> bool:
    """Whether a figure in ``unit`` is better when larger (rates, ratios: yes; times: no)."""
    return unit not in _LOWER_IS_BETTER


@dataclass(frozen=True)
class Baseline:
    """The recorded figures of one benchmark.

    Attributes
    ----------
    figures : mapping of str to float
        Figure name -> value.
    settings : mapping of str to object
        What the figures were measured with (pixels per request, dtype, ...): a run with
        other settings is not compared.
    where : str
        Commit, date, machine and load, for the table's caption.
    """

    figures: Mapping[str, float]
    settings: Mapping[str, Any] = field(default_factory=dict)
    where: str = ""

    def matches(self, settings: Mapping[str, Any]) -> bool:
        """Whether a run with ``settings`` measures what the baseline measured."""
        return all(settings.get(name) == value for name, value in self.settings.items())

    def column(self, name: str, value: float, unit: str) -> str:
        """The "vs baseline" text of figure ``name`` ("-" when it was not recorded)."""
        base = self.figures.get(name)
        if base is None:
            return "-"
        return versus(value, base, higher_is_better(unit))


def versus(value: float, base: float, higher_is_better: bool = True) -> str:
    """The "vs baseline" text: the improvement factor and the recorded figure.

    Parameters
    ----------
    value, base : float
        The new figure and the recorded one.
    higher_is_better : bool
        False for times and errors: the factor is then ``base / value``.

    Returns
    -------
    str
        ``"1.25x of 80"``: above 1 is better; ``" SLOWER"`` is appended when the factor
        is below ``1 - NOISE``. ``"-"`` when either figure is not positive.

    Examples
    --------
    >>> versus(100.0, 80.0)
    '1.25x of 80'
    >>> versus(60.0, 80.0)
    '0.75x of 80 SLOWER'
    >>> versus(2.0, 4.0, higher_is_better=False)
    '2.00x of 4'
    """
    if not (value > 0.0 and base > 0.0):
        return "-"
    factor = value / base if higher_is_better else base / value
    text = f"{factor:.2f}x of {base:.4g}"
    return f"{text} SLOWER" if factor < 1.0 - NOISE else text


def _read(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return {}


def load_baseline(benchmark: str, path: Path = BASELINE_PATH) -> Baseline | None:
    """The recorded baseline of ``benchmark`` in ``path``, or None if there is none."""
    entry = _read(path).get(benchmark)
    if not entry:
        return None
    where = ", ".join(
        f"{key} {entry[key]}" for key in ("commit", "date", "machine", "load") if entry.get(key)
    )
    return Baseline(
        figures={name: float(value) for name, value in entry["figures"].items()},
        settings=entry.get("settings", {}),
        where=where,
    )


def _commit() -> str:
    try:
        done = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).parent,
        )
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return done.stdout.strip()


def record_baseline(
    benchmark: str,
    figures: Mapping[str, float],
    settings: Mapping[str, Any],
    path: Path = BASELINE_PATH,
) -> None:
    """Write ``figures`` as the baseline of ``benchmark`` (other benchmarks' are kept)."""
    document = _read(path)
    document[benchmark] = {
        "commit": _commit(),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
        "load": " ".join(f"{x:.1f}" for x in os.getloadavg()),
        "settings": dict(settings),
        "figures": {name: round(float(value), 4) for name, value in figures.items()},
    }
    path.write_text(json.dumps(document, indent=2, sort_keys=True) + "\n")


def guard(
    benchmark: str,
    figures: Mapping[str, tuple[float, str]],
    settings: Mapping[str, Any],
    *,
    record: bool = False,
    path: Path = BASELINE_PATH,
) -> list[str]:
    """The "vs baseline" lines of a run's figures, or record them as the new baseline.

    Parameters
    ----------
    benchmark : str
        The benchmark's name in the baseline file.
    figures : mapping of str to (float, str)
        Figure name -> (value, unit); the unit says which way is better.
    settings : mapping
        What the run measured with: a baseline of other settings is not compared.
    record : bool
        Write these figures as the baseline instead (a release's ``--record-baseline``).
    path : Path
        The baseline file.

    Returns
    -------
    list of str
        The table's lines, a line saying why nothing is compared, or the recording's.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> scratch = tempfile.TemporaryDirectory()
    >>> path = pathlib.Path(scratch.name) / "baseline.json"
    >>> guard("b", {"upload": (6.0, "s")}, {"side": 9}, record=True, path=path)[0][:27]
    'recorded as the baseline of'
    >>> guard("b", {"upload": (3.0, "s")}, {"side": 9}, path=path)[2]
    'upload                              3 s  2.00x of 6'
    >>> guard("b", {"upload": (3.0, "s")}, {"side": 5}, path=path)[0][:33]
    'vs baseline: none recorded for b '
    >>> scratch.cleanup()
    """
    if record:
        record_baseline(benchmark, {name: value for name, (value, _) in figures.items()},
                        settings, path)  # fmt: skip
        return [f"recorded as the baseline of {benchmark} in {path}"]
    base = load_baseline(benchmark, path)
    if base is None or not base.matches(settings):
        return [f"vs baseline: none recorded for {benchmark} with these settings ({path.name})"]
    lines = [
        f"vs baseline (above 1 better; recorded at {base.where}; SLOWER past {NOISE:.0%}):",
        f"{'figure':<28} {'value':>10}  vs baseline",
    ]
    for name, (value, unit) in figures.items():
        lines.append(f"{name:<28} {value:>8.4g} {unit}  {base.column(name, value, unit)}")
    return lines

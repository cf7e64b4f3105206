"""The patent's simulation as a report: its table, JSON, plots and command line.

`models.simulation` runs the experiment and returns values; this module turns a
`models.simulation.SimulationResult` into what a reader looks at, and is the command line
``python -m models.simulation`` (also ``python -m models.simulation_report``):

- `format_table`: the Table-6 style table, the sweep and the notes, as text.
- `to_json`: the run as JSON-able values (``--json``).
- `write_plots`: PNG figures like the patent's figures 3-10 (``--plot DIR``, matplotlib,
  the ``plot`` extra).
- `main`: the command line; every `models.simulation.SimulationConfig` value is an option.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from models.errors import BRDFModelError, UnknownNameError
from models.simulation import (
    PATENT_TABLE_6,
    SWEEPABLE,
    ConditionResult,
    SimulationConfig,
    SimulationResult,
    ray_spread_deg,
    run_simulation,
)

__all__ = ["format_table", "main", "to_json", "write_plots"]


def _speedup(condition: ConditionResult, wiener: ConditionResult) -> float:
    """How many times the condition's estimation time is Wiener's."""
    return condition.seconds / wiener.seconds if wiener.seconds > 0.0 else math.inf


def format_table(result: SimulationResult) -> str:
    """The Table-6 style table, then the sweep (if any) and the notes, as text."""
    wiener = result.condition("3")
    lines = [
        f"{len(result.test_parameters['alpha'])} test patterns, "
        f"{result.training.shape[0]} training samples, {result.grid.n} angles, "
        f"{len(result.config.positions_deg)} illuminations, noise {result.config.noise:g}",
        "",
        f"{'condition':<10} {'method':<40} {'RMSE':>8} {'seconds':>11} {'Wiener speed-up':>16}",
    ]
    for c in result.conditions:
        lines.append(
            f"{c.name:<10} {c.method:<40.40} {c.rmse:>8.4f} {c.seconds:>11.3e} "
            f"{_speedup(c, wiener):>15,.0f}x"
        )
    lines.append(
        "(RMSE over all patterns and grid angles; Wiener speed-up = seconds / Wiener's seconds)"
    )
    if result.sweep:
        name = next(iter(result.sweep[0]))
        lines += [
            "",
            f"gap sweep over {name}:",
            f"{name:>12} {'ray spread':>11} {'RMSE 1':>8} {'RMSE 2':>8} {'gap':>7}",
        ]
        for row in result.sweep:
            lines.append(
                f"{row[name]:>12g} {row['ray_spread_deg']:>10.2f}d {row['rmse_1']:>8.4f} "
                f"{row['rmse_2']:>8.4f} {row['gap']:>6.2f}x"
            )
    lines += ["", "notes:"] + [f"- {note}" for note in result.notes]
    return "\n".join(lines)


def _json_number(value: float) -> float | None:
    """A float for JSON: None for inf or NaN, which JSON cannot represent."""
    return float(value) if math.isfinite(value) else None


def to_json(result: SimulationResult) -> dict[str, Any]:
    """The run as JSON-able values: parameters, conditions, notes, sweep."""
    wiener = result.condition("3")
    parameters = result.config.to_dict()
    parameters.update(
        patterns=int(result.truth.shape[0]),
        training_samples=int(result.training.shape[0]),
        angles=int(result.grid.n),
        ray_spread_deg=ray_spread_deg(result.config),
    )
    return {
        "parameters": parameters,
        "conditions": [
            {
                "name": c.name,
                "method": c.method,
                "rmse": c.rmse,
                "seconds": c.seconds,
                "speedup_vs_wiener": _json_number(_speedup(c, wiener)),
                "training_seconds": c.training_seconds,
                "worst_pattern": c.worst_pattern,
                "worst_pattern_rmse": float(c.pattern_rmse[c.worst_pattern]),
                "failures": c.failures,
            }
            for c in result.conditions
        ],
        "patent_table_6": {k: dict(v) for k, v in PATENT_TABLE_6.items()},
        "sweep": [
            {k: _json_number(v) if isinstance(v, float) else v for k, v in row.items()}
            for row in result.sweep
        ],
        "notes": list(result.notes),
    }


def write_plots(result: SimulationResult, directory: str | Path) -> list[Path]:
    """Write PNG figures like the patent's figures 3-10 into `directory`.

    Parameters
    ----------
    result : SimulationResult
    directory : str or Path
        Created if missing.

    Returns
    -------
    paths : list of Path
        The files written: the geometry (fig. 3), the test patterns (fig. 4), each
        condition's estimates (figs. 5, 6, 8 and model_fit), the training samples
        (fig. 7), and Wiener's worst pattern with condition 2's estimate (fig. 9) and
        zoomed on its largest error (fig. 10).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    angles = result.grid.degrees
    paths: list[Path] = []

    def save(fig: Any, name: str) -> None:
        path = out / name
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)

    def brdf_axes(title: str) -> tuple[Any, Any]:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        ax.set_xlabel("incidence angle (deg)")
        ax.set_ylabel("luminance factor rho")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        return fig, ax

    fig, ax = plt.subplots(figsize=(6, 6))
    for illumination in result.config.illuminations():
        xz = illumination.point_sources().sources
        x = np.array([s.x_cm for s in xz])
        z = np.array([s.z_cm for s in xz])
        ax.plot(x, z, "o", ms=3)
        for xi, zi in zip(x, z, strict=True):
            ax.plot([0.0, xi], [0.0, zi], lw=0.4, color="0.6")
    view = math.radians(result.config.view_deg)
    reach = 1.1 * result.config.distance_cm
    ax.plot([0.0, -reach * math.sin(view)], [0.0, reach * math.cos(view)], "k--", lw=1)
    ax.annotate("camera", (-reach * math.sin(view), reach * math.cos(view)))
    ax.axhline(0.0, color="k", lw=1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("z (cm)")
    ax.set_title("Fig. 3: point sources of each illumination")
    save(fig, "fig03_geometry.png")

    fig, ax = brdf_axes(f"Fig. 4: the {result.truth.shape[0]} test patterns")
    ax.plot(angles, result.truth.T, lw=0.6)
    save(fig, "fig04_test_patterns.png")

    figure_of = {"1": "fig05", "2": "fig06", "3": "fig08", "model_fit": "fig08b"}
    for c in result.conditions:
        number = figure_of.get(c.name, "fig").removeprefix("fig").lstrip("0")
        fig, ax = brdf_axes(f"Fig. {number}: condition {c.name}, {c.method} (RMSE {c.rmse:.3f})")
        ax.plot(angles, result.truth.T, lw=1.5, color="0.85")
        ax.plot(angles, c.brdf.T, lw=0.6)
        save(fig, f"{figure_of.get(c.name, 'fig')}_condition_{c.name}.png")

    fig, ax = brdf_axes(f"Fig. 7: the {result.training.shape[0]} training samples")
    step = max(1, result.training.shape[0] // 400)
    ax.plot(angles, result.training[::step].T, lw=0.4)
    save(fig, "fig07_training_samples.png")

    wiener, fit = result.condition("3"), result.condition("2")
    worst = wiener.worst_pattern
    error = np.abs(wiener.brdf[worst] - result.truth[worst])
    centre = angles[int(np.argmax(error))]
    for name, zoom in (("fig09_worst_case.png", False), ("fig10_worst_case_zoom.png", True)):
        fig, ax = brdf_axes(
            f"Fig. {10 if zoom else 9}: Wiener's worst pattern "
            f"(RMSE {wiener.pattern_rmse[worst]:.3f})" + (", zoomed" if zoom else "")
        )
        ax.plot(angles, result.truth[worst], "k-", label="test pattern")
        ax.plot(angles, wiener.brdf[worst], "b--", label="Wiener (condition 3)")
        ax.plot(angles, fit.brdf[worst], "r:", lw=2, label="Ward fit, modelled (condition 2)")
        if zoom:
            window = (angles >= centre - 10.0) & (angles <= centre + 10.0)
            values = np.concatenate(
                [result.truth[worst][window], wiener.brdf[worst][window], fit.brdf[worst][window]]
            )
            ax.set_xlim(centre - 10.0, centre + 10.0)
            pad = 0.05 * (values.max() - values.min() + 1e-12)
            ax.set_ylim(values.min() - pad, values.max() + pad)
        ax.legend()
        save(fig, name)
    return paths


def _value_list(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from exc
    if not values:
        raise argparse.ArgumentTypeError(f"expected at least one number, got {text!r}")
    return values


def _named_list(text: str) -> tuple[str, list[float]]:
    name, sep, values = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=V1,V2,..., got {text!r}")
    return name.strip(), _value_list(values)


def _parser() -> argparse.ArgumentParser:
    defaults = SimulationConfig()
    p = argparse.ArgumentParser(
        prog="python -m models.simulation",
        description=(
            "The patent's BRDF estimation simulation: Ward fits ignoring (1) and modelling "
            "(2) the near-field light distribution against Wiener estimation (3)."
        ),
    )
    p.add_argument("--view-deg", type=float, default=defaults.view_deg, help="camera angle")
    p.add_argument(
        "--angles",
        type=float,
        nargs=3,
        metavar=("START", "STOP", "STEP"),
        default=list(defaults.angles_deg),
        help="incidence-angle grid in degrees (stop inclusive)",
    )
    p.add_argument(
        "--positions-deg",
        type=_value_list,
        default=list(defaults.positions_deg),
        help="comma-separated centre angles of the illuminations",
    )
    p.add_argument("--distance-cm", type=float, default=defaults.distance_cm)
    p.add_argument("--count", type=int, default=defaults.count, help="sources per illumination")
    p.add_argument("--spacing-cm", type=float, default=defaults.spacing_cm)
    p.add_argument("--noise", type=float, default=defaults.noise, help="relative camera noise")
    p.add_argument(
        "--test",
        type=_named_list,
        action="append",
        default=[],
        metavar="NAME=V1,V2,...",
        help="replace one Ward parameter's test values (repeatable)",
    )
    p.add_argument(
        "--train",
        type=_named_list,
        action="append",
        default=[],
        metavar="NAME=V1,V2,...",
        help="replace one Ward parameter's training values (repeatable)",
    )
    p.add_argument("--seed", type=int, default=defaults.seed, help="camera noise seed")
    p.add_argument("--fit-starts", type=int, default=defaults.fit_starts)
    p.add_argument(
        "--sweep",
        type=_named_list,
        metavar="NAME=V1,V2,...",
        help=f"also run conditions 1 and 2 over values of one of {', '.join(SWEEPABLE)}",
    )
    p.add_argument(
        "--no-sweep",
        action="store_true",
        help="skip the automatic spacing sweep run when the 1-vs-2 gap is small",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    return p


def _config_from_args(args: argparse.Namespace) -> SimulationConfig:
    defaults = SimulationConfig()
    test = dict(defaults.test_parameters)
    training = dict(defaults.training_parameters)
    for target, given, what in ((test, args.test, "--test"), (training, args.train, "--train")):
        for name, values in given:
            if name not in target:
                raise UnknownNameError(
                    f"{what}: unknown Ward parameter {name!r}; expected one of {', '.join(target)}"
                )
            target[name] = tuple(values)
    return dataclasses.replace(
        defaults,
        view_deg=args.view_deg,
        angles_deg=tuple(args.angles),
        positions_deg=tuple(args.positions_deg),
        distance_cm=args.distance_cm,
        count=args.count,
        spacing_cm=args.spacing_cm,
        noise=args.noise,
        test_parameters=test,
        training_parameters=training,
        seed=args.seed,
        fit_starts=args.fit_starts,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the simulation from the command line; returns the exit status.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 2 for an invalid configuration (the error is printed).
    """
    args = _parser().parse_args(argv)
    try:
        config = _config_from_args(args)
        result = run_simulation(config, sweep=args.sweep, auto_sweep=not args.no_sweep)
        paths = write_plots(result, args.plot) if args.plot else []
    except BRDFModelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(to_json(result), indent=2))
    else:
        print(format_table(result))
        for path in paths:
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

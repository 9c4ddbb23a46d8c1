"""Run directory contents: manifest.json, timeseries.csv, table4.csv, run.rrd, speed.png
(model.md §12)."""

from __future__ import annotations

import json
import math
from importlib import metadata
from pathlib import Path

from hstrain_cli.atomic import atomic_write

__all__ = [
    "manifest",
    "summary",
    "package_versions",
    "write_json",
    "write_run",
]

PACKAGES = ("hstrain", "numpy", "numba", "scipy", "pandas", "typer", "rerun-sdk", "matplotlib")


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a run depends on."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def jsonable(value):
    """Plain JSON data: NaN and infinities become null, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, data: dict) -> None:
    """Pretty JSON with NaN written as null, replaced atomically."""
    text = json.dumps(jsonable(data), indent=2, default=str, allow_nan=False) + "\n"
    atomic_write(path, lambda part: part.write_text(text))


def manifest(command: str, argv: list[str], scenario, seed: int, **extra) -> dict:
    """The manifest every run directory holds (model.md §12)."""
    from hstrain_cli.scenario import scenario_to_dict

    return {
        "hstrain_version": package_versions()["hstrain"],
        "command": command,
        "argv": argv,
        "scenario_file": scenario.source,
        "params_file": scenario.params_source,
        "scenario_origin": scenario.origin and scenario.origin.record(),
        "params_origin": scenario.params_origin and scenario.params_origin.record(),
        "params_origins": [o.record() for o in scenario.params_origins],
        "scenario": scenario_to_dict(scenario),
        "seed": seed,
        "packages": package_versions(),
        **extra,
    }


def summary(result, scenario) -> list[dict]:
    """One row per loop for the terminal: mean and max speed error (km/h), max position error
    (m), diverged."""
    from hstrain_cli.experiment.metrics import metrics

    values = metrics(result)
    return [
        {
            "method": label,
            "mean_speed_error_kmh": float(values["mean_speed_error_kmh"][b]),
            "max_speed_error_kmh": float(values["max_speed_error_kmh"][b]),
            "max_position_error_m": float(values["max_position_error_km"][b]) * 1000.0,
            "diverged": bool(result.diverged[b]),
        }
        for b, label in enumerate(result.labels)
    ]


def write_run(directory: Path, result, scenario, command: str, argv: list[str]) -> dict[str, Path]:
    """manifest.json, timeseries.csv, table4.csv, run.rrd and speed.png of a simulate/compare
    run."""
    from hstrain_cli.experiment.metrics import table4
    from hstrain_cli.output.figures import run_figure
    from hstrain_cli.output.rerun_log import log_run

    files = {
        "manifest": directory / "manifest.json",
        "timeseries": directory / "timeseries.csv",
        "table4": directory / "table4.csv",
        "rrd": directory / "run.rrd",
        "speed": directory / "speed.png",
    }
    frame = result.to_frame()
    frame.to_csv(files["timeseries"], index=False)
    run_figure(frame, f"{command} {scenario.name}, seed {result.seed}", files["speed"])
    cars = result.cars_frame()
    if cars is not None:
        files["cars"] = directory / "cars.csv"
        cars.to_csv(files["cars"], index=False)
    table4(result).to_csv(files["table4"], index=False)
    log_run(result, scenario, files["rrd"], recording_id=f"{scenario.name}-{command}-{result.seed}")
    data = manifest(
        command,
        argv,
        scenario,
        result.seed,
        labels=result.labels,
        methods=result.methods,
        compensation=bool(result.uses_prediction.any()),
        realised=result.realised,
        notes=result.notes,
        warnings=result.warnings,
        diverged=[lab for lab, d in zip(result.labels, result.diverged) if d],
        files=sorted(path.name for path in files.values()),
    )
    write_json(files["manifest"], data)
    return files

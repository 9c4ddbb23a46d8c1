"""Long-horizon regression as statistics over seeds, not digests (docs/design.md, "Tests").

tests/data/regression.json, written by tools/regression_stats.py, holds each Table 4 metric's
mean over seeds 1-10 with its 95 % interval, for every method on crh3 and crh3_realistic (full
horizon). A 750 s closed loop amplifies a difference in the last bit (another CPU's exp, another
C library) into a different trajectory; the mean over ten seeds moves far less than its
interval. A change of the model moves it out.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
STORED = json.loads((ROOT / "tests" / "data" / "regression.json").read_text())
TOOL_SPEC = importlib.util.spec_from_file_location(
    "regression_stats", ROOT / "tools" / "regression_stats.py"
)
regression_stats = importlib.util.module_from_spec(TOOL_SPEC)
TOOL_SPEC.loader.exec_module(regression_stats)


@pytest.fixture(scope="module", params=sorted(STORED["cases"]))
def case(request):
    """A case's name and its new values over the stored seeds."""
    return request.param, regression_stats.case_metrics(request.param)


def test_the_stored_table_is_what_the_tool_writes_now() -> None:
    assert STORED["seeds"] == list(regression_stats.SEEDS)
    assert STORED["metrics"] == list(regression_stats.METRICS)
    assert sorted(STORED["cases"]) == sorted(regression_stats.CASES)


def test_every_mean_over_seeds_lies_inside_its_stored_interval(case) -> None:
    name, values = case
    outside = []
    for method, by_metric in STORED["cases"][name].items():
        for metric, stored in by_metric.items():
            mean = float(np.mean(values[method][metric]))
            if not stored["ci_low"] <= mean <= stored["ci_high"]:
                outside.append(f"{method} {metric}: {mean:.6g} not in "
                               f"[{stored['ci_low']:.6g}, {stored['ci_high']:.6g}]")  # fmt: skip
    assert not outside, "; ".join(outside)
    widths = [
        s["ci_high"] - s["ci_low"] for m in STORED["cases"][name].values() for s in m.values()
    ]
    assert min(widths) > 0.0  # the seeds differ: an interval of zero width would test nothing

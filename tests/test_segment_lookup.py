"""The compiled RK4 step's hinted segment lookup is searchsorted's, whatever the hint
(plant/kernel.py ``segment_of``, docs/performance.md, model.md §2).

The lookup checks the loop's segment of the last step first and walks a few segments from
there before it falls back to the binary search; a wrong hint may cost time, never a different
segment, so the position resistance and the run stay bit for bit those of the NumPy engine.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hstrain_cli.experiment.build import build_experiment
from hstrain_cli.numpy_loops import LOOPS
from hstrain_cli.plant.kernel import (
    coupler_arrays,
    integrate_span,
    plant_settings,
    segment_of,
    table_arrays,
    table_integral,
)
from hstrain_cli.scenario import load_scenario

BIG = 2**62


def searched(edges: np.ndarray, x: float) -> int:
    """The definition: numpy's searchsorted."""
    return int(np.searchsorted(edges, x, side="right")) - 1


def probes(edges: np.ndarray) -> list[float]:
    """Every edge, its neighbouring floats, between two edges, beyond the ends, inf and NaN."""
    finite = edges[np.isfinite(edges)]
    xs = [np.nan, -np.inf, np.inf, 0.0, -0.0]
    if finite.size:
        xs += [*finite, *np.nextafter(finite, -np.inf), *np.nextafter(finite, np.inf)]
        xs += [*(0.5 * (finite[1:] + finite[:-1])), finite[0] - 1.0, finite[-1] + 1.0]
    return xs


TABLES = {
    "empty": [],
    "one edge": [5.0],
    "repeated": [0.0, 1.0, 1.0, 1.0, 2.0, 5.0, 5.0],
    "all equal": [3.0, 3.0, 3.0],
    "infinite ends": [-np.inf, -1.0, 0.0, np.inf],
    "NaN last": [0.0, 10.0, 20.0, np.nan, np.nan],
    "long": list(np.cumsum(np.arange(1.0, 40.0))),
}


def test_every_hint_gives_searchsorted_on_edge_cases() -> None:
    for name, values in TABLES.items():
        edges = np.array(values, dtype=float)
        n = edges.size
        hints = list(range(-4, n + 4)) + [-BIG, BIG]
        for x in probes(edges):
            want = searched(edges, x)
            for hint in hints:
                assert segment_of(x, edges, hint) == want, (name, x, hint)


@settings(max_examples=400, deadline=None)
@given(
    st.lists(st.floats(-1e4, 1e4), max_size=60),
    st.one_of(st.floats(-2e4, 2e4), st.floats(allow_nan=True, allow_infinity=True)),
    st.integers(-100, 100),
    st.integers(0, 3),
)
def test_any_hint_gives_searchsorted(values, x, hint, repeat) -> None:
    """Random tables (repeated edges included), random x also on an edge, random hints."""
    edges = np.sort(np.repeat(np.array(values, dtype=float), 1 + repeat % 2))
    if edges.size and repeat >= 2:
        x = float(edges[hint % edges.size])
    assert segment_of(x, edges, hint) == searched(edges, x)


def crh3_table():
    exp = build_experiment(load_scenario("crh3"), 42)
    return exp, table_arrays(exp.plant)


def test_the_integral_with_wrong_hints_is_the_table_integral_bit_for_bit() -> None:
    """On crh3's position table: table_integral from a random hint is SegmentTable.integral
    (np.interp) bit for bit, and returns x's segment."""
    exp, (edges, F_edges, ends) = crh3_table()
    rng = np.random.default_rng(1)
    xs = np.concatenate([rng.uniform(edges[0] - 500.0, edges[-1] + 500.0, 2000), edges])
    expected = exp.plant.position_table.integral(xs)
    for x, want in zip(xs, expected, strict=True):
        hint = int(rng.integers(-3, edges.size + 3))
        F, j = table_integral(x, hint, edges, F_edges, ends)
        assert np.float64(F).tobytes() == want.tobytes()
        assert j == searched(edges, x)


def test_a_span_from_wrong_hints_is_bit_for_bit_the_span_from_right_ones() -> None:
    """integrate_span leaves x and v the same whatever the hints, and the same hints."""
    exp, table = crh3_table()
    coupler, p = coupler_arrays(exp.plant), plant_settings(exp.plant, exp.scenario.actuator)
    batch = 40
    rng = np.random.default_rng(2)
    x0 = rng.uniform(0.0, 40_000.0, batch)
    u = rng.uniform(-20.0, 20.0, batch)
    finals = []
    for hints in (np.zeros(batch, np.int64), rng.integers(-BIG, BIG, batch)):
        state = (
            x0.copy(),
            np.full(batch, 60.0),
            u.copy(),
            np.zeros(batch),
            np.zeros(batch),
            np.zeros(batch, bool),
            hints,
        )
        for t_ms in range(0, 6000, 50):
            integrate_span(state, t_ms, t_ms + 50, coupler, p, table, LOOPS)
        finals.append(state)
    (x_a, v_a, *_, seg_a), (x_b, v_b, *_, seg_b) = finals
    assert x_a.tobytes() == x_b.tobytes() and v_a.tobytes() == v_b.tobytes()
    assert np.array_equal(seg_a, seg_b)
    assert (x_a > x0 + 100.0).all()

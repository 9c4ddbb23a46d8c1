"""One measurement of bench_speedup.py, in a fresh process on the hstrain_cli of ``--tree``.

bench_speedup.py runs this file with ``PYTHONPATH=<tree>`` and ``cwd=<tree>``, once per tree
and measurement, and reads the JSON object it prints as its last line of stdout. The tree's
package is checked to be the one imported (never the editable install of another checkout).
Only API present before and after the engine work is used. Measurements (``--what``):

- ``tune``: the Eq. 35 problem of impso-nftsm on crh3 (seed 42, 80 candidates from
  ``default_rng(0)``): a first ``fun(X[:1])`` (numba compilation, if any), then the best of
  ``--repeat`` calls of ``fun(X[:1])`` and of ``fun(X)``;
- ``first-call``: the first ``fun(X[:1])`` only (run after ``tune`` on the same numba cache);
- ``seeds1``, ``seeds3``: the 1- and 3-seed problems on a pool of 2 processes: a ``fun(X)``
  (the pool starts), then the best of ``--repeat`` calls of ``fun(X)`` (a tree that cuts a
  batch into parts for idle workers runs the one seed's batch as two halves);
- ``simulate``: ``hstrain_cli.simulate`` of crh3, first call, then the best of ``--repeat``;
- ``profile``: cProfile self seconds of ``fun(X)`` per room (profile_rooms), after a warm-up.

Run: ``python bench/speedup_child.py --tree ROOT --what tune`` (bench_speedup.py does it).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib
import json
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["main"]

SCENARIO, SEED, CANDIDATES, CANDIDATE_SEED = "crh3", 42, 80, 0
QUICK_HORIZON_S = 60.0
MEASUREMENTS = ("tune", "first-call", "seeds1", "seeds3", "simulate", "profile")


def timed(fn, *args) -> float:
    """Wall time of one call, s."""
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def best_of(repeat: int, fn, *args) -> float:
    """Best wall time of ``repeat`` calls, s."""
    return min(timed(fn, *args) for _ in range(repeat))


def import_tree(tree: Path):
    """Import hstrain_cli (from PYTHONPATH) and fail loudly unless it is the one under ``tree``."""
    package = importlib.import_module("hstrain_cli")
    where = Path(package.__file__).resolve()
    if not where.is_relative_to(tree.resolve()):
        raise SystemExit(f"speedup_child: imported hstrain_cli from {where}, not under {tree}")
    return package


def scenario_of(hs, quick: bool):
    """The bundled crh3 scenario; ``quick``: its horizon cut to QUICK_HORIZON_S (as
    tuning_scenario sets ``[tune] duration_s``)."""
    scenario = hs.load_scenario(SCENARIO)
    if not quick:
        return scenario
    simulation = dataclasses.replace(scenario.simulation, duration_s=QUICK_HORIZON_S)
    return dataclasses.replace(scenario, simulation=simulation)


def problem_and_candidates(scenario, **options):
    """The tuning problem and the 80 candidates, drawn as profile_rooms draws them."""
    from profile_rooms import random_candidates

    from hstrain_cli.experiment.tuning import tuning_problem

    problem = tuning_problem(scenario, SEED, **options)
    return problem, random_candidates(problem, CANDIDATES, np.random.default_rng(CANDIDATE_SEED))


def measure_tune(scenario, repeat: int, first_only: bool) -> dict:
    """First call, then the best batches of 1 and of 80 candidates."""
    problem, X = problem_and_candidates(scenario)
    out = {"first_call_s": timed(problem.fun, X[:1])}
    if not first_only:
        out["batch_1_s"] = best_of(repeat, problem.fun, X[:1])
        out["batch_80_s"] = best_of(repeat, problem.fun, X)
    return out


def measure_pool(scenario, repeat: int, seeds: int) -> dict:
    """The best 80-candidate batch of the ``seeds``-seed problem on two processes, after a
    warm-up on all 80 (which starts the pool and loads the kernels in every worker)."""
    from hstrain_cli.experiment.executor import PoolExecutor

    with PoolExecutor(2) as executor:
        problem, X = problem_and_candidates(scenario, seeds=seeds, executor=executor)
        warm_up_s = timed(problem.fun, X)
        return {
            f"seeds{seeds}_first_call_s": warm_up_s,
            f"seeds{seeds}_batch_80_s": best_of(repeat, problem.fun, X),
        }


def measure_simulate(hs, scenario, repeat: int) -> dict:
    """One impso-nftsm run of the scenario: the process's first call, then the best of more."""
    run = functools.partial(hs.simulate, scenario, "impso-nftsm", seed=SEED)
    return {"simulate_first_s": timed(run), "simulate_s": best_of(repeat, run)}


def measure_profile(scenario) -> dict:
    """Self seconds per room of one 80-candidate batch, after a warm-up (no compilation)."""
    from profile_rooms import room_seconds

    problem, X = problem_and_candidates(scenario)
    problem.fun(X[:1])
    return {"rooms_s": dict(room_seconds(problem, X))}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", type=Path, required=True, help="root of the tree under test")
    parser.add_argument("--what", choices=MEASUREMENTS, required=True)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_HORIZON_S:g} s horizon")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    hs = import_tree(args.tree)
    importlib.import_module("hstrain_cli.experiment.tuning")
    out = {"import_s": time.perf_counter() - start}
    scenario = scenario_of(hs, args.quick)
    if args.what in ("tune", "first-call"):
        out |= measure_tune(scenario, args.repeat, first_only=args.what == "first-call")
    elif args.what in ("seeds1", "seeds3"):
        out |= measure_pool(scenario, args.repeat, int(args.what[-1]))
    elif args.what == "simulate":
        out |= measure_simulate(hs, scenario, args.repeat)
    else:
        out |= measure_profile(scenario)
    print(json.dumps(out | {"numba_loaded": "numba" in sys.modules}))


# The guard matters: the pool of ``seeds3`` is spawned, and a spawned worker imports this file.
if __name__ == "__main__":
    main()

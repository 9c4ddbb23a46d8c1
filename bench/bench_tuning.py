"""The optimisers on the tuning problem of Eq. 35 (impso-nftsm on crh3.toml, model.md §7).

A short horizon (60 s), swarm 20, 10 iterations (220 candidate runs per tune), 3 optimiser
seeds; each tune sees one train and network realisation, and its best particle is then run on
5 held-out seeds, so the table shows both the tuned fitness and how much of it is seed luck.
Two boxes: the search space of the registry (log-scaled gains) and the earlier linear box
(K1 in [0.1, 200], K2 in [0, 100], alpha in [0.01, 10], varpi in [0.01, 2]). Nothing is
asserted. Run: ``python bench/bench_tuning.py`` (``make bench``).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from hstrain_cli.bundled import bundled_file
from hstrain_cli.control.space import Dimension
from hstrain_cli.experiment.tuning import TuningProblem, tuning_problem, validate
from hstrain_cli.optim import minimize
from hstrain_cli.scenario import load_scenario

__all__ = ["LINEAR_BOX", "main"]

OPTIMISERS = ("impso", "pso", "de", "cmaes")
SWARM, ITERATIONS, HORIZON_S = 20, 10, 60.0
SEEDS = (0, 1, 2)
HELD_OUT = tuple(range(100, 105))
LINEAR_BOX = {
    "K1": (0.1, 200.0),
    "K2": (0.0, 100.0),
    "alpha1": (0.01, 10.0),
    "alpha2": (0.01, 10.0),
    "varpi": (0.01, 2.0),
    "learning_rate": (0.001, 0.5),
}


def linear(problem: TuningProblem) -> TuningProblem:
    """The problem on the earlier linear box."""
    dims = tuple(
        Dimension(d.name, *LINEAR_BOX[d.name]) if d.name in LINEAR_BOX else d
        for d in problem.space.dims
    )
    return dataclasses.replace(problem, space=dataclasses.replace(problem.space, dims=dims))


def main() -> None:
    sc = load_scenario(bundled_file("crh3.toml"), overrides={"tune": {"duration_s": HORIZON_S}})
    print(
        f"impso-nftsm on crh3.toml, {HORIZON_S:g} s horizon, swarm {SWARM} x {ITERATIONS} "
        f"iterations, seeds {list(SEEDS)}; held-out: mean over seeds {list(HELD_OUT)}"
    )
    print("| box | optimiser | tuned (median) | tuned per seed | held-out (median) | s/tune |")
    print("|---|---|---:|---|---:|---:|")
    for box in ("log (registry)", "linear (earlier)"):
        for name in OPTIMISERS:
            tuned, held, seconds = [], [], []
            for seed in SEEDS:
                problem = tuning_problem(sc, seed=seed, seeds=1)
                problem = problem if box.startswith("log") else linear(problem)
                start = time.perf_counter()
                result = minimize(
                    name,
                    problem.fun,
                    problem.bounds,
                    swarm=SWARM,
                    iterations=ITERATIONS,
                    seed=seed,
                    binary=problem.binary,
                )
                seconds.append(time.perf_counter() - start)
                tuned.append(float(result.fun))
                held.append(float(np.mean(validate(problem, sc, result.x, HELD_OUT))))
            per_seed = ", ".join(f"{v:.2f}" for v in tuned)
            print(
                f"| {box} | {name} | {np.median(tuned):.2f} | {per_seed} | "
                f"{np.median(held):.2f} | {np.median(seconds):.1f} |"
            )


if __name__ == "__main__":
    main()

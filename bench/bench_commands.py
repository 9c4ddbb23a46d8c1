"""The commands a user runs, timed before and after, against the whole-run issue's targets.

"Before" is ``--base`` (bench_speedup.BASE), extracted with ``git archive``; "after" is this
tree. Each command runs as ``python -m hstrain_cli ...`` in a fresh process with the tree's own
numba cache (wall seconds, the two trees interleaved):

- ``validate crh3`` with a warm cache (best of 3);
- ``simulate -s crh3`` with a cold numba cache (compilation included), then a warm one; then a
  tiny tune and sweep, so that the timed ones below run on a warm cache;
- the paper-budget tune ``tune -s crh3`` (80 x 80, one seed, its validation on 10 held-out
  seeds), default workers;
- ``sweep --seeds 1-32 --methods all`` on the full horizon, default workers: cells per minute;
- after only: 10 000 impso-nftsm loops of one seed on the full horizon through the tune's
  batch (memory-bounded parts, two threads), with the process's peak resident memory.

``--quick`` shortens everything (a check of the script): 8 x 2 tunes, 4 sweep seeds, 500 loops.
Nothing is asserted; the machine may be shared (the load average is printed).

Run: ``python bench/bench_commands.py [--base COMMIT] [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_speedup import BASE, ROOT, extract, git, load, prepare

__all__ = ["main"]

TREES = ("before", "after")
LOOPS = 10_000
PEAK_TARGET_GIB = 4.0


def command_s(env: dict, tree: Path, args: list[str]) -> float:
    """Wall seconds of ``python -m hstrain_cli ARGS`` on ``tree`` (its output discarded)."""
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "hstrain_cli", *args], env=env, cwd=tree, capture_output=True
    )
    if proc.returncode != 0:
        tail = proc.stderr.decode(errors="replace").strip().splitlines()[-1:]
        raise SystemExit(f"bench_commands: {' '.join(args)} on {tree} failed: {tail}")
    return time.perf_counter() - start


def commands(out: Path, quick: bool) -> dict[str, list[str]]:
    """The timed commands, writing under ``out`` (each its own directory)."""
    tune = ["--swarm", "8", "--iterations", "2"] if quick else []
    seeds = "1-4" if quick else "1-32"
    return {
        "tune": ["tune", "-s", "crh3", *tune, "--quiet", "--out", str(out / "tune")],
        "sweep": ["sweep", "--seeds", seeds, "--quiet", "--out", str(out / "sweep")],
    }


def warm_up(out: Path) -> list[list[str]]:
    """A tiny tune and a one-seed sweep, so that the timed ones find every kernel in the cache
    (a pool's workers would otherwise compile the same kernels side by side)."""
    tune = ["tune", "-s", "crh3", "--swarm", "8", "--iterations", "1", "--quiet"]
    sweep = ["sweep", "--seeds", "1", "--quiet"]
    return [[*tune, "--out", str(out / "tune")], [*sweep, "--out", str(out / "sweep")]]


def measure_tree(name: str, tree: Path, env: dict, scratch: Path, quick: bool) -> dict:
    """Every command of one tree: validate, cold and warm simulate, tune, sweep."""
    cold = {**env, "NUMBA_CACHE_DIR": str(scratch / f"cold_{name}")}
    out: dict[str, float] = {}
    simulate = ["simulate", "-s", "crh3", "--quiet"]
    out["simulate_cold_s"] = command_s(cold, tree, [*simulate, "-o", str(scratch / f"s1{name}")])
    out["simulate_warm_s"] = command_s(cold, tree, [*simulate, "-o", str(scratch / f"s2{name}")])
    out["validate_s"] = min(command_s(cold, tree, ["validate", "crh3"]) for _ in range(3))
    for args in warm_up(scratch / f"warm_{name}"):  # every kernel a tune and a sweep call
        command_s(cold, tree, args)
    for key, args in commands(scratch / name, quick).items():
        out[f"{key}_s"] = command_s(cold, tree, args)
        print(f"  {key:8s} {name:6s} {out[f'{key}_s']:7.1f} s", flush=True)
    return out


def many_loops(quick: bool) -> tuple[int, float, float]:
    """(loops, seconds, peak GiB) of LOOPS random impso-nftsm candidates of one seed on the full
    horizon through the tune's batch on two threads (this tree; run in a child process)."""
    from hstrain_cli.experiment.executor import ThreadExecutor
    from hstrain_cli.experiment.tuning import tuning_problem
    from hstrain_cli.scenario import load_scenario

    loops = 500 if quick else LOOPS
    problem = tuning_problem(load_scenario("crh3"), 42, executor=ThreadExecutor(2))
    rng = np.random.default_rng(7)
    low, high = np.array(problem.bounds).T
    X = low + (high - low) * rng.random((loops, problem.dim))
    start = time.perf_counter()
    problem.fun(X)
    seconds = time.perf_counter() - start
    peak_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 2**30
    return loops, seconds, peak_gib


def print_table(figures: dict[str, dict], quick: bool) -> None:
    """Before, after and the targets."""
    cells = 4 if quick else 32  # a cell is one seed, every method
    rows = (
        ("validate_s", "validate crh3, warm (s)", "< 1 s", lambda b, a: a < 1.0),
        ("simulate_cold_s", "first simulate, cold cache (s)", "<= 25 s", lambda b, a: a <= 25),
        ("simulate_warm_s", "simulate, warm cache (s)", "", None),
        ("tune_s", "tune -s crh3, 80 x 80 + validation (s)", "<= 20 s", lambda b, a: a <= 20),
        ("sweep_s", f"sweep --seeds 1-{cells}, all methods (s)", "", None),
    )
    before, after = figures["before"], figures["after"]
    print("| measurement | before | after | speed-up | target |")
    print("|---|---:|---:|---:|---|")
    for key, label, target, check in rows:
        b, a = before[key], after[key]
        verdict = "" if check is None else (": met" if check(b, a) else ": not met")
        print(f"| {label} | {b:.2f} | {a:.2f} | {b / a:.2f}x | {target}{verdict} |")
    b, a = 60.0 * cells / before["sweep_s"], 60.0 * cells / after["sweep_s"]
    verdict = "met" if a >= 4 * b else "not met"
    print(f"| sweep cells per minute | {b:.0f} | {a:.0f} | {a / b:.2f}x | >= 4x: {verdict} |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default=BASE, help=f"the 'before' commit (default {BASE})")
    parser.add_argument("--quick", action="store_true", help="short commands (a script check)")
    parser.add_argument("--many-loops", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.many_loops:
        print(*many_loops(args.quick))
        return
    print(
        f"before: {git('rev-parse', '--short', args.base)}; after: {ROOT} (HEAD "
        f"{git('rev-parse', '--short', 'HEAD')}); {os.cpu_count()} cpus; load average at start: "
        f"{load()}",
        flush=True,
    )
    with tempfile.TemporaryDirectory(prefix="bench_commands_") as tmp:
        scratch = Path(tmp)
        trees = {"before": extract(args.base, scratch / "before"), "after": ROOT}
        envs = {name: prepare(tree, scratch / f"numba_{name}") for name, tree in trees.items()}
        figures = {n: measure_tree(n, trees[n], envs[n], scratch, args.quick) for n in TREES}
        child = [sys.executable, __file__, "--many-loops", *(["--quick"] if args.quick else [])]
        line = subprocess.run(
            child, env=envs["after"], capture_output=True, text=True, check=True
        ).stdout.split()
    print_table(figures, args.quick)
    loops, seconds, peak = int(line[0]), float(line[1]), float(line[2])
    verdict = "met" if peak <= PEAK_TARGET_GIB else "not met"
    print(
        f"\n{loops} impso-nftsm loops of one seed, full horizon, tune batch on 2 threads: "
        f"{seconds:.1f} s, peak resident memory {peak:.2f} GiB (target <= 4 GiB: {verdict}); "
        f"load average at end: {load()}"
    )


if __name__ == "__main__":
    main()

"""``hstrain tune`` as a library call: IMPSO (or PSO) over the Eq. 35 problem, checkpointed.

The tune directory is filled as the run goes: ``history.csv`` gains a row and
``checkpoint.npz`` is rewritten after every iteration, so ``--resume`` continues to the result
an uninterrupted run gives; ``swarm.npz`` keeps every particle's fitness and the best particle
per iteration for the recording. At the end: ``tuned.toml``, ``table3.csv``, ``tune.rrd`` and the
final ``manifest.json``. Every file is replaced atomically, so Ctrl-C at any moment leaves a
directory that resumes (or, before the first iteration, says it cannot).

The manifest records a fingerprint (hashes of the resolved scenario and of the options, and
the hstrain version); ``--resume`` refuses to continue when any of them changed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import tomli_w

from hstrain_cli.atomic import atomic_write
from hstrain_cli.control.registry import TUNABLE, get_method, proposed_method
from hstrain_cli.errors import HstrainError, RunError
from hstrain_cli.estimation.rbfnn import table3
from hstrain_cli.experiment.executor import Executor, InlineExecutor, make_executor
from hstrain_cli.experiment.stats import describe
from hstrain_cli.experiment.tuning import (
    TuningProblem,
    batch_parts,
    tuning_problem,
    validate,
    validation_seeds,
)
from hstrain_cli.interrupts import plain_interrupts, sigint_ignored
from hstrain_cli.optim import IterationState
from hstrain_cli.optim.common import near_bounds
from hstrain_cli.optim.registry import OPTIMIZERS, load_solver, make_solver, parse_options
from hstrain_cli.output.default_out import out_or_default
from hstrain_cli.output.run_dir import claimed, remove_run, reserved, write_error
from hstrain_cli.output.swarm_trace import SwarmTrace
from hstrain_cli.output.tables import jsonable, manifest, package_versions, write_json
from hstrain_cli.scenario import Scenario, load_scenario, overrides_from, scenario_to_dict

__all__ = ["TuneSettings", "new_settings", "resume_settings", "run_tune", "write_tuned_toml"]

CHECKPOINT = "checkpoint.npz"
SWARM = "swarm.npz"


@dataclass(frozen=True)
class TuneSettings:
    """What a tune needs to be run again or resumed; stored in its manifest."""

    scenario_file: str
    params_file: str | tuple[str, ...] | None
    """The ``--params`` file, or several merged in order."""
    optimizer: str
    swarm: int
    iterations: int
    seed: int
    sets: tuple[str, ...] = ()
    """``--set`` assignments (``--duration S`` is stored as ``tune.duration_s=S``)."""
    method: str | None = None
    """The tuned method; None: the proposed one."""
    seeds: int | None = None
    """Seed realisations per candidate; None: the scenario's ``[tune] seeds``."""
    validation_seeds: int | None = None
    """Held-out seeds for the best candidate; None: the scenario's ``[tune]``."""
    options: tuple[str, ...] = ()
    """``--option key=value`` strings of the optimiser."""

    def scenario(self) -> Scenario:
        """The resolved scenario of the tune."""
        return load_scenario(
            self.scenario_file, self.params_file, overrides_from(self.sets), "--set"
        )

    @property
    def method_name(self) -> str:
        """The tuned method."""
        return self.method or proposed_method().name

    def n_seeds(self, scenario: Scenario) -> int:
        """Tuning seeds per candidate."""
        return self.seeds or scenario.tune.seeds

    def n_validation(self, scenario: Scenario) -> int:
        """Held-out validation seeds."""
        tune = scenario.tune
        return tune.validation_seeds if self.validation_seeds is None else self.validation_seeds


def new_settings(
    out: Path | None,
    scenario: Path,
    params,
    optimizer,
    swarm,
    iterations,
    seed,
    sets=(),
    *,
    method: str | None = None,
    seeds: int | None = None,
    options: tuple[str, ...] = (),
) -> tuple[Path, TuneSettings]:
    """The tune directory (``out``, or a new one under ./runs/) and the settings of a new tune:
    the CLI's options (and ``--set`` assignments) over the scenario's ``[tune]`` table."""
    sc = load_scenario(scenario, params, overrides_from(sets), "--set")
    out = out_or_default(out, "tune", sc.name)
    name = optimizer or sc.tune.optimizer
    if name not in OPTIMIZERS:
        raise HstrainError(
            f"--optimizer: unknown optimizer {name!r}; allowed: {', '.join(OPTIMIZERS)}"
        )
    method = method or proposed_method().name
    if method not in TUNABLE:
        raise HstrainError(f"--method: cannot tune {method!r}; allowed: {', '.join(TUNABLE)}")
    parse_options(name, options)  # one-line error now, not after the first iteration
    return out, TuneSettings(
        scenario_file=sc.origin.label,
        params_file=params_files(sc),
        optimizer=name,
        swarm=swarm or sc.tune.swarm,
        iterations=iterations or sc.tune.iterations,
        seed=sc.seed if seed is None else seed,
        sets=tuple(sets),
        method=method,
        seeds=seeds or sc.tune.seeds,
        validation_seeds=sc.tune.validation_seeds,
        options=tuple(options),
    )


def params_files(sc: Scenario) -> str | tuple[str, ...] | None:
    """The scenario's ``--params`` files as TuneSettings records them (one: a string)."""
    paths = tuple(o.label for o in sc.params_origins)
    return paths[0] if len(paths) == 1 else (paths or None)


def solver_for(settings: TuneSettings, problem: TuningProblem, out: Path, resume: bool):
    """A fresh solver of any optimiser, or the one saved in ``out``'s checkpoint."""
    if resume:
        try:
            return load_solver(out / CHECKPOINT, problem.fun)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise HstrainError(f"--resume {out}: cannot read {CHECKPOINT} ({exc})") from None
    try:
        return make_solver(
            settings.optimizer,
            problem.fun,
            problem.bounds,
            swarm=settings.swarm,
            iterations=settings.iterations,
            seed=settings.seed,
            binary=problem.binary,
            options=parse_options(settings.optimizer, settings.options),
        )
    except ValueError as exc:
        raise HstrainError(f"--optimizer {settings.optimizer}: {exc}") from None


def swarm_trace_for(
    problem: TuningProblem, solver, out: Path, resume: bool, swarm: int
) -> SwarmTrace:
    """The swarm trace so far: the saved one up to the checkpoint's iteration, or a new one."""
    path = out / SWARM
    if resume and path.exists():
        try:
            return SwarmTrace.load(path).up_to(solver.nit)
        except (OSError, ValueError, KeyError) as exc:
            raise HstrainError(f"--resume {out}: cannot read {SWARM} ({exc})") from None
    continuous = problem.names[: problem.dim - problem.binary]
    return SwarmTrace.empty(continuous, problem.bounds, swarm)


def git_commit() -> str:
    """The commit of the working tree hstrain runs from, or 'unknown'."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return out.stdout.strip() or "unknown"


def bound_hits(problem: TuningProblem, x: np.ndarray) -> list[dict]:
    """Every coordinate of ``x`` within 1 % of a bound of the optimiser's box (model.md §7),
    with the parameter value it stands for."""
    values = problem.space.decode(x)
    return [
        {
            "name": problem.names[hit.index],
            "value": values[problem.names[hit.index]],
            "side": hit.side,
            "bound": problem.space.dims[hit.index].decode(hit.bound),
        }
        for hit in near_bounds(x, problem.bounds, problem.binary)
    ]


def bound_warnings(hits: list[dict]) -> list[str]:
    """One line per coordinate at a bound."""
    return [
        f"{h['name']} = {h['value']:.6g} is within 1 % of its {h['side']} bound {h['bound']:.6g}"
        for h in hits
    ]


def write_tuned_toml(
    path: Path, problem: TuningProblem, x: np.ndarray, fitness: float, command: str
) -> None:
    """A ``[controllers.<method>]`` fragment for ``--params`` (model.md §11): the tuned keys and
    any the scenario set away from the printed defaults, with its origin and a comment for
    every coordinate at a bound."""
    method = get_method(problem.method)
    flat = method.params_to_flat(problem.params_for(x))
    printed = method.params_to_flat(method.default_params)
    tuned = set(problem.space.decode(x))
    flat = {k: v for k, v in flat.items() if k in tuned or v != printed.get(k)}
    seeds = ", ".join(str(s) for s in problem.seeds)
    header = (
        f"# Tuned by: {command}\n"
        f"# hstrain commit: {git_commit()}\n"
        f"# Eq. 35 fitness (sum of |v_d - v| in km/h over the run, mean over seeds {seeds}): "
        f"{fitness:.6g}\n"
    )
    header += "".join(f"# warning: {line}\n" for line in bound_warnings(bound_hits(problem, x)))
    text = header + tomli_w.dumps({"controllers": {method.name: flat}})
    atomic_write(path, lambda part: part.write_text(text))


VALIDATION_RATIO = 1.2
"""Validation is 'markedly worse' when its mean exceeds the training fitness by more than this
factor and the training fitness lies below the validation 95 % CI."""


def validation_warning(train: float, summary: dict) -> str | None:
    """The warning of VALIDATION_RATIO, or None."""
    if summary["n"] == 0:
        return None
    worse = summary["mean"] > VALIDATION_RATIO * train
    if worse and (not np.isfinite(summary["ci_low"]) or summary["ci_low"] > train):
        return (
            f"validation fitness {summary['mean']:.6g} (95 % CI {summary['ci_low']:.6g} .. "
            f"{summary['ci_high']:.6g}) is markedly worse than the training fitness {train:.6g}:"
            " the tune may have overfitted its seeds; tune on more seeds (--seeds)"
        )
    return None


def command_line(argv: list[str]) -> str:
    """The command as a user types it (``hstrain`` for the program's path)."""
    if not argv:
        return "hstrain tune"
    program = "hstrain" if Path(argv[0]).name in ("__main__.py", "hstrain") else argv[0]
    return " ".join([program, *argv[1:]])


def read_manifest(out: Path) -> dict:
    """The manifest of the tune in ``out``."""
    try:
        data = json.loads((out / "manifest.json").read_text())
        if data.get("command") != "tune":
            raise ValueError
        return data
    except (OSError, ValueError, TypeError, AttributeError, UnicodeDecodeError):
        raise HstrainError(f"--resume {out}: no readable tune manifest.json there") from None


def resume_settings(out: Path) -> TuneSettings:
    """Settings of the tune in ``out`` (from its manifest)."""
    try:
        tune = dict(read_manifest(out)["tune"])
        tune["sets"] = tuple(tune.get("sets", ()))
        tune["options"] = tuple(tune.get("options", ()))
        if isinstance(tune.get("params_file"), list):
            tune["params_file"] = tuple(tune["params_file"])
        return TuneSettings(**tune)
    except (KeyError, TypeError):
        raise HstrainError(f"--resume {out}: no readable tune manifest.json there") from None


def digest(data) -> str:
    """A short SHA-256 of JSON-able data."""
    text = json.dumps(jsonable(data), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def fingerprint(settings: TuneSettings, scenario: Scenario) -> dict[str, str]:
    """What a resumed tune must share with the interrupted one (see check_resumable); the
    options part covers method, optimiser, --option strings and seeds."""
    return {
        "scenario": digest(scenario_to_dict(scenario)),
        "options": digest(dataclasses.asdict(settings)),
        "hstrain": package_versions()["hstrain"],
    }


FINGERPRINT_PARTS = {
    "scenario": "the resolved scenario (its file, --params or --set)",
    "options": "the tune options in manifest.json",
    "hstrain": "the hstrain version",
}


def check_resumable(out: Path, settings: TuneSettings, scenario: Scenario) -> None:
    """Refuse to resume a complete tune, one without a checkpoint, or one whose fingerprint
    differs from today's."""
    data = read_manifest(out)
    if data.get("status") == "complete":
        raise HstrainError(f"--resume {out}: that tune is complete; start a new one with --force")
    if not (out / CHECKPOINT).exists():
        raise HstrainError(
            f"--resume {out}: no {CHECKPOINT}; the tune never finished an iteration and cannot "
            "be resumed; start it again with --force"
        )
    before, now = data.get("fingerprint"), fingerprint(settings, scenario)
    if not isinstance(before, dict):
        raise HstrainError(
            f"--resume {out}: the tune records no fingerprint (an older hstrain started it), so "
            "what it tuned cannot be checked; start a new tune with --force"
        )
    changed = [FINGERPRINT_PARTS[k] for k in now if before.get(k) != now[k]]
    if changed:
        raise HstrainError(
            f"--resume {out}: {' and '.join(changed)} changed since the tune started; "
            "start a new tune with --force (or restore them)"
        )


def tune_manifest(
    settings: TuneSettings, scenario: Scenario, problem: TuningProblem, argv, status: str, **extra
):
    """The manifest of a tune directory."""
    return manifest(
        "tune",
        argv,
        scenario,
        settings.seed,
        optimizer=settings.optimizer,
        method=problem.method,
        seeds=list(problem.seeds),
        options=list(settings.options),
        tune=dataclasses.asdict(settings),
        fingerprint=fingerprint(settings, scenario),
        names=list(problem.names),
        status=status,
        **extra,
    )


Stage = Callable[[str, int, int], None]
"""``on_stage(name, done, total)``: the tune's work after its iterations (Table 3, the
validation seeds, the recording), for a progress bar."""


def run_tune(
    settings: TuneSettings,
    out: Path,
    *,
    resume: bool = False,
    force: bool = False,
    argv: list[str] | None = None,
    on_iteration: Callable[[IterationState, int], None] | None = None,
    on_stage: Stage | None = None,
    workers: int | None = 1,
    warn: Callable[[str], None] | None = None,
) -> dict[str, Path]:
    """Tune into ``out`` (locked while it runs); Ctrl-C at any moment marks the tune
    ``interrupted``, leaves the best-so-far ``tuned.toml`` and re-raises; a failed write (a full
    disk) marks it ``failed`` and is one line (RunError, saying whether it resumes).
    ``workers`` processes run each batch, its seeds or parts of it (1: inline, None: one per
    core; ``tune_executor``); ``warn`` receives warnings (coordinates at a bound, validation
    markedly worse than training)."""
    with claimed(out, "tune", force=force, resume=resume) as target, reserved(target) as release:
        scenario = settings.scenario()
        with tune_executor(settings, scenario, workers) as executor:
            problem = tuning_problem(
                scenario,
                settings.seed,
                method=settings.method_name,
                seeds=settings.n_seeds(scenario),
                executor=executor,
            )
            if resume:
                check_resumable(target, settings, scenario)
            else:
                remove_run(target, "tune")
            solver = solver_for(settings, problem, target, resume)
            job = TuneJob(settings, scenario, problem, target, argv or [], executor, warn, on_stage)
            try:
                return job.run(solver, resume, on_iteration)
            except OSError as exc:
                release()  # room to record the failure on a full disk
                raise write_error(out, exc, job.mark_failed(exc), RunError) from None


def tune_executor(settings: TuneSettings, scenario: Scenario, workers: int | None) -> Executor:
    """``workers`` threads (None: one per core) if a batch of the tune can keep more than one
    busy (several seeds, or a swarm large enough to cut, ``batch_parts``), else inline: a tune
    spends its time in the kernels, which release the GIL (docs/performance.md)."""
    slots = workers or os.cpu_count() or 1
    parts = batch_parts(settings.swarm or scenario.tune.swarm, 1, slots)
    if slots == 1 or (settings.n_seeds(scenario) == 1 and parts == 1):
        return InlineExecutor()
    return make_executor(slots, threads=True)


@dataclass
class TuneJob:
    """One tune writing into its directory."""

    settings: TuneSettings
    scenario: Scenario
    problem: TuningProblem
    out: Path
    argv: list[str]
    executor: Executor
    warn: Callable[[str], None] | None = None
    on_stage: Stage | None = None

    @property
    def files(self) -> dict[str, Path]:
        names = ("manifest.json", "history.csv", "tuned.toml", "tune.rrd", "validation.csv")
        files = {name: self.out / name for name in names}
        if self.settings.n_validation(self.scenario) == 0:
            del files["validation.csv"]
        if self.has_rbf:
            files["table3.csv"] = self.out / "table3.csv"
        return files

    @property
    def has_rbf(self) -> bool:
        """Whether the tuned method has an RBF estimator (its Table 3 is written)."""
        return hasattr(get_method(self.problem.method).default_params, "rbf")

    def warning(self, line: str) -> None:
        """Pass a warning on."""
        if self.warn is not None:
            self.warn(line)

    def write_manifest(self, status: str, **extra) -> None:
        """The manifest with ``status``; it lists every file the tune writes."""
        names = sorted({*(p.name for p in self.files.values()), CHECKPOINT, SWARM})
        data = tune_manifest(
            self.settings, self.scenario, self.problem, self.argv, status, files=names, **extra
        )
        write_json(self.files["manifest.json"], data)

    def mark_failed(self, exc: OSError) -> str:
        """Mark the manifest failed; the second half of the one-line error."""
        try:
            self.write_manifest("failed", error=str(exc))
        except OSError:
            return "could not even mark the tune failed"
        if (self.out / CHECKPOINT).exists():
            return f"the tune is marked failed; free space and continue with --resume {self.out}"
        return "the tune is marked failed; it cannot be resumed"

    def stage(self, name: str, done: int = 0, total: int = 1) -> None:
        """Pass the stage of the work after the iterations on."""
        if self.on_stage is not None:
            self.on_stage(name, done, total)

    def run(self, solver, resume: bool, on_iteration) -> dict[str, Path]:
        """Iterate, checkpointing each step, then write the results; Ctrl-C at any moment
        (inside a compiled kernel too) marks the tune interrupted."""
        try:
            self.write_manifest("running")  # inside: Ctrl-C just after it still marks the tune
            with plain_interrupts():
                return self.finish(solver, self.iterate(solver, resume, on_iteration))
        except KeyboardInterrupt:
            with sigint_ignored():  # a second Ctrl-C does not cut the record short
                if solver.nit > 0:
                    so_far = solver.result()
                    self.write_tuned(so_far)
                self.write_manifest("interrupted")
            raise

    def iterate(self, solver, resume: bool, on_iteration) -> SwarmTrace:
        """Run the solver to its end, writing history, swarm trace and checkpoint each step;
        the whole swarm trace."""
        trace = swarm_trace_for(self.problem, solver, self.out, resume, self.settings.swarm)
        history = self.files["history.csv"]
        while not solver.done:
            state = solver.step()
            trace = trace.add(state.iteration, solver.fitness, state.x)
            trace.save(self.out / SWARM)
            atomic_write(history, lambda p: solver.history.to_csv(p, index=False))
            solver.save_state(self.out / CHECKPOINT)
            if on_iteration is not None:
                on_iteration(state, solver.nit)
        return trace

    def write_tuned(self, result) -> None:
        """tuned.toml of a result (the best so far, or the final one)."""
        command = command_line(self.argv)
        write_tuned_toml(
            self.files["tuned.toml"], self.problem, result.x, float(result.fun), command
        )

    def finish(self, solver, trace: SwarmTrace) -> dict[str, Path]:
        """tuned.toml, Table 3, the validation, tune.rrd and the complete manifest."""
        from hstrain_cli.output.rerun_log import log_tune

        files, problem = self.files, self.problem
        result = solver.result()
        self.write_tuned(result)
        hits = bound_hits(problem, result.x)
        for line in bound_warnings(hits):
            self.warning(line)
        if self.has_rbf:
            self.stage("table 3")
            tuned = problem.params_for(result.x)
            frame = table3(rng=np.random.default_rng(self.settings.seed), params=tuned.rbf)
            atomic_write(files["table3.csv"], lambda p: frame.to_csv(p, index=False))
        validation = self.validation(result)
        self.stage("tune.rrd")
        recording = f"{self.scenario.name}-tune-{self.settings.seed}"
        log_tune(solver.history, trace, files["tune.rrd"], recording_id=recording)
        self.write_manifest(
            "complete",
            best_fitness=float(result.fun),
            best_x=result.x.tolist(),
            best_params=problem.flat_for(result.x),
            near_bounds=hits,
            validation=validation,
        )
        return files

    def validation(self, result) -> dict | None:
        """Evaluate the best particle on the held-out seeds; write validation.csv."""
        n = self.settings.n_validation(self.scenario)
        if n == 0:
            return None
        seeds = validation_seeds(self.settings.seed, len(self.problem.seeds), n)
        self.stage("validate", 0, n)
        values = validate(
            self.problem,
            self.scenario,
            result.x,
            seeds,
            on_done=lambda done: self.stage("validate", done, n),
        )
        summary = describe(values)
        rows = [(key, summary[key]) for key in ("mean", "ci_low", "ci_high")]
        table = pd.DataFrame(list(zip(seeds, values)) + rows, columns=["seed", "fitness"])
        atomic_write(self.files["validation.csv"], lambda p: table.to_csv(p, index=False))
        line = validation_warning(float(result.fun), summary)
        if line is not None:
            self.warning(line)
        return {"seeds": list(seeds), **summary, "warning": line}

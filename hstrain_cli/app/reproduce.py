"""``make reproduce``: the paper's experiment set and our fairness checks in one directory, then
the report.

1. Sweeps over seeds (docs/sweeps.md; 30 seeds, 2 local workers), each method behind the same
   ATO front end (model.md §5):
   - Table 4's ranking of every method on the multi-mode scenario (crh3.toml), on the realistic
     train (crh3_realistic.toml) and on a train of cars (crh3_cars.toml, with the coupler
     forces); Figure 3's compensation effect on the sine scenario (impso-nftsm with and without
     compensation at T_c = 64 and 128 ms). Each with the printed parameters and the tuned ones.
   - With the tuned parameters only: the paper's setting (only impso-nftsm compensates,
     ``network.compensation_scope = "proposed"``); the ablation on the ideal and the realistic
     train (compensation x the proposed method's RBF learning, every method); the robustness
     axes (train mass, head wind, adhesion; model.md §2).
   The tuned parameters of a train are scenarios/tuned/<train>/<method>.toml of every method,
   merged, each made by the same tune command on that train (docs/reproduction.md); the cars and
   the sine scenarios use the ideal train's (crh3). ``compensation-paired.csv`` and
   ``ablation-paired.csv`` pair each seed's full method against its variants
   (experiment/stats.py ``variant_table``).
2. One-seed runs for the paper's figures: every method on the multi-mode, sine and 128 ms
   scenarios (Table 4, Figures 4 and 5; the main run, with its run.rrd, is the multi-mode one with
   the printed parameters) and the compensation study as simulate runs (Figure 3).
3. ``--tune`` only: IMPSO and plain PSO tunes of impso-nftsm on crh3.toml (80 x 80, Eq. 35),
   the IMPSO one's result then merged over the tuned parameters of every train.
4. ``report`` over the whole directory.

``--quick`` (``make demo``) runs a small version: 10 x 5 tunes on a 2-minute horizon, the
one-seed runs of the multi-mode and sine scenarios, and the multi-mode and compensation sweeps
with 3 seeds on a 1-minute horizon.

A step whose directory already holds a finished run is skipped and a sweep reuses its finished
cells, so an interrupted reproduce continues. Command line: ``hstrain reproduce OUT [--tuned
FILE] [--tune] [--quick]``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from hstrain_cli.app.sweep import PARAMS_JOIN, sweep
from hstrain_cli.app.tune_run import TuneSettings, run_tune
from hstrain_cli.atomic import atomic_write
from hstrain_cli.bundled import DEFAULT_SCENARIO, bundled_file, lookup
from hstrain_cli.control.registry import METHODS, proposed_method
from hstrain_cli.errors import HstrainError
from hstrain_cli.experiment.metrics import TABLE4_ROWS
from hstrain_cli.experiment.runs import NO_COMPENSATION, compare, simulate
from hstrain_cli.experiment.stats import variant_table
from hstrain_cli.output.report import report_in
from hstrain_cli.output.run_dir import claimed, read_json, staged_run
from hstrain_cli.output.tables import jsonable, package_versions, write_json, write_run
from hstrain_cli.scenario import load_scenario

__all__ = ["FULL", "MAIN_RUN", "QUICK", "SWEEPS", "Plan", "main_run_files", "reproduce"]

MAIN_RUN = "compare-multimode-printed"
COMPARE_SCENARIOS = {
    "multimode": "crh3.toml",
    "sine": "crh3_sine.toml",
    "multimode-128ms": "crh3_128ms.toml",
}
PERIODS_MS = (64, 128)
COMPENSATION_PAIRED = "compensation-paired.csv"
ABLATION_PAIRED = "ablation-paired.csv"
IDEAL, REALISTIC = "crh3", "crh3_realistic"
TRAINS = (IDEAL, REALISTIC)
"""The trains every method is tuned on (scenarios/tuned/<train>/)."""
ABLATION_GRID = (
    "network.compensation=true,false",
    f"controllers.{proposed_method().name}.rbf_learning=true,false",
)
FULL_METHOD = {
    "network.compensation": True,
    f"controllers.{proposed_method().name}.rbf_learning": True,
}
"""The ablation's reference variant: the front end on, the RBF network learning."""


TUNE_HORIZON = "tune-horizon.toml"
OPTIMIZERS = ("impso", "pso")
"""The tunes of ``--tune``: IMPSO (whose result is the tuned parameters) and plain PSO."""
COMMAND = "reproduce"
VERSION = package_versions()["hstrain"]


@dataclass(frozen=True)
class SweepStep:
    """One claim as a sweep: scenario, methods, grid, the train whose tuned parameters it uses
    and whether it runs with the printed parameters too."""

    name: str
    scenario: str
    methods: str
    grid: tuple[str, ...] = ()
    train: str = IDEAL
    printed: bool = True


SWEEPS = {
    "multimode": SweepStep("multimode", "crh3.toml", "all"),
    "compensation": SweepStep(
        "compensation",
        "crh3_sine.toml",
        proposed_method().name,
        (
            "network.characteristic_period_ms=" + ",".join(str(p) for p in PERIODS_MS),
            "network.compensation=true,false",
        ),
    ),
    "realistic": SweepStep("realistic", "crh3_realistic.toml", "all", train=REALISTIC),
    "cars": SweepStep("cars", "crh3_cars.toml", "all"),
    "paper": SweepStep(
        "paper", "crh3.toml", "all", ("network.compensation_scope=proposed",), printed=False
    ),
    "ablation": SweepStep("ablation", "crh3.toml", "all", ABLATION_GRID, printed=False),
    "ablation-realistic": SweepStep(
        "ablation-realistic",
        "crh3_realistic.toml",
        "all",
        ABLATION_GRID,
        train=REALISTIC,
        printed=False,
    ),
    "mass": SweepStep(
        "mass", "crh3.toml", "all", ("train.mass_factor=0.8,1.0,1.2,1.5",), printed=False
    ),  # fmt: skip
    "wind": SweepStep(
        "wind", "crh3.toml", "all", ("environment.headwind_kmh=-50,0,50,100",), printed=False
    ),  # fmt: skip
    "adhesion": SweepStep(
        "adhesion",
        "crh3.toml",
        "all",
        ("adhesion.condition=none,dry,wet", "adhesion.factor=0.3"),
        printed=False,
    ),
}
"""Table 4's ranking (multi-mode, realistic train, a train of cars), Figure 3's compensation
effect, the paper's setting, the ablations and the robustness axes (model.md §2: a loaded or
light train, head and tail wind, a dry or wet rail at 30 % of its adhesion)."""
ABLATIONS = ("ablation", "ablation-realistic")


def finished(directory: Path) -> bool:
    """A run directory whose manifest says it is complete (tunes) or exists (runs)."""
    manifest = read_json(directory / "manifest.json")
    return manifest is not None and manifest.get("status", "complete") == "complete"


@dataclass
class Steps:
    """The steps of the experiment set: each is announced (a line, and the progress bar's
    description) as it starts; ``on_step(label, done, total)`` moves a bar."""

    total: int
    on_step: Callable[[str, int, int], None] | None = None
    done: int = 0

    def begin(self, label: str, printed: bool = True) -> None:
        """Step ``label`` starts (a finished one is skipped quietly: ``printed=False``)."""
        if printed:
            print(label, flush=True)
        if self.on_step is not None:
            self.on_step(label, self.done, self.total)
        self.done += 1


@dataclass(frozen=True)
class Plan:
    """How much of the experiment set to run."""

    swarm: int
    iterations: int
    tune_horizon_s: float | None
    compare: tuple[str, ...]
    parameter_sets: tuple[str, ...]
    seeds: str
    sweeps: tuple[str, ...]
    sweep_horizon_s: float | None = None
    tune: bool = False
    workers: int = 2


FULL = Plan(80, 80, None, tuple(COMPARE_SCENARIOS), ("printed", "tuned"), "1-30", tuple(SWEEPS))
"""``make reproduce``: 30 seeds per sweep; the tunes only with ``tune=True`` (``--tune``)."""
QUICK = Plan(
    10,
    5,
    120.0,
    ("multimode", "sine"),
    ("printed", "tuned"),
    "1-3",
    ("multimode", "compensation"),
    sweep_horizon_s=60.0,
    tune=True,
)
"""``make demo``: small tunes (2-minute horizon) and sweeps (1 minute), the bundled tuned
parameters."""


def tune_step(out: Path, optimizer: str, plan: Plan, steps: Steps) -> Path:
    """A tune on the default scenario (budget from ``plan``); returns its tuned.toml."""
    directory = out / f"tune-{optimizer}"
    label = f"tune ({optimizer}, {plan.swarm} x {plan.iterations}) -> {directory}"
    steps.begin(label, not finished(directory))
    if not finished(directory):
        params = None
        if plan.tune_horizon_s is not None:
            params = out / TUNE_HORIZON
            text = f"[tune]\nduration_s = {plan.tune_horizon_s}\n"
            atomic_write(params, lambda part: part.write_text(text))
        settings = TuneSettings(
            DEFAULT_SCENARIO, params and str(params), optimizer, plan.swarm, plan.iterations, 42
        )
        resume = (directory / "checkpoint.npz").exists()
        run_tune(
            settings,
            directory,
            resume=resume,
            force=not resume,
            argv=["reproduce"],
            workers=plan.workers,
        )
    return directory / "tuned.toml"


def run_step(directory: Path, scenario, command: str, job, steps: Steps) -> None:
    """One simulate/compare run, written atomically, skipped if already there."""
    steps.begin(f"{command} {scenario.name} -> {directory}", not finished(directory))
    if finished(directory):
        return
    with staged_run(directory, command, force=True) as tmp:
        write_run(tmp, job(), scenario, command, ["reproduce", directory.name])


def tuned_files(train: str) -> tuple[Path, ...] | None:
    """scenarios/tuned/<train>/<method>.toml of every method in ``--methods all``, if all are
    bundled."""
    files = tuple(lookup(f"tuned/{train}/{name}.toml") for name in METHODS)
    return None if any(f is None for f in files) else files


def parameter_sets(plan: Plan, step: SweepStep, tuned: Path | None) -> dict[str, tuple[Path, ...]]:
    """Tag -> parameter files of each set the step runs: "printed" (none) and "tuned" (every
    method's file for the step's train, then ``tuned`` over them), as far as the plan asks and
    the files exist."""
    sets: dict[str, tuple[Path, ...]] = {}
    if "printed" in plan.parameter_sets and step.printed:
        sets["printed"] = ()
    files = tuned_files(step.train)
    if "tuned" in plan.parameter_sets and files is not None:
        sets["tuned"] = files + ((tuned,) if tuned is not None else ())
    return sets


def sweep_step(
    out: Path, step: SweepStep, tag: str, files: tuple[Path, ...], plan: Plan, steps: Steps
) -> Path:
    """One claim's sweep for one parameter set into ``out/sweep-<name>-<tag>``."""
    directory = out / f"sweep-{step.name}-{tag}"
    grid = list(step.grid)
    if plan.sweep_horizon_s is not None:
        grid.append(f"simulation.duration_s={plan.sweep_horizon_s}")
    params = [PARAMS_JOIN.join(str(f) for f in files)] if files else []
    steps.begin(f"sweep {step.scenario} ({tag}, seeds {plan.seeds}) -> {directory}")
    outcome = sweep(
        directory,
        [bundled_file(step.scenario)],
        params=params,
        methods=step.methods,
        seeds=plan.seeds,
        grid=grid,
        workers=plan.workers,
        quiet=True,
        argv=["reproduce", directory.name],
    )
    print(
        f"  cells: {outcome.total} ({outcome.ran} run, {outcome.reused} reused, "
        f"{len(outcome.failed)} failed)",
        flush=True,
    )
    return directory


def variants_paired(directories: dict[str, Path], reference: dict, keys: tuple[str, ...]):
    """Per sweep (tag -> directory): every method's ``reference`` variant against its other
    variants, paired on the seed (the seed alone draws the realisation), within each value of
    ``keys``, for every Table 4 metric. Methods are named without the compensation suffix."""
    frames = []
    for tag, directory in directories.items():
        results = pd.read_csv(directory / "results.csv")
        results["method"] = results["method"].str.removesuffix(NO_COMPENSATION)
        table = variant_table(results, reference, keys, TABLE4_ROWS)
        frames.append(table.assign(sweep=tag)[["sweep", *table.columns]])
    return pd.concat(frames, ignore_index=True)


def compensation_paired(directories: dict[str, Path]) -> pd.DataFrame:
    """Per parameter set and T_c: impso-nftsm with compensation against without."""
    paired = variants_paired(
        directories, {"network.compensation": True}, ("network.characteristic_period_ms",)
    )
    return paired.rename(columns={"sweep": "parameters"}).drop(columns="network.compensation")


def run_sweeps(out: Path, plan: Plan, tuned: Path | None, steps: Steps) -> None:
    """Every claim's sweep for every parameter set, then the compensation and ablation pairs."""
    done: dict[str, dict[str, Path]] = {}
    for name in plan.sweeps:
        step = SWEEPS[name]
        for tag, files in parameter_sets(plan, step, tuned).items():
            done.setdefault(name, {})[tag] = sweep_step(out, step, tag, files, plan, steps)
    if "compensation" in done:
        frame = compensation_paired(done["compensation"])
        atomic_write(out / COMPENSATION_PAIRED, lambda p: frame.to_csv(p, index=False))
    ablations = {f"{n}-{tag}": d for n in ABLATIONS for tag, d in done.get(n, {}).items()}
    if ablations:
        frame = variants_paired(ablations, FULL_METHOD, ())
        atomic_write(out / ABLATION_PAIRED, lambda p: frame.to_csv(p, index=False))


def run_params(scenario_file: str, tag: str, tuned: Path | None) -> list[Path] | None:
    """The parameter files a one-seed run of ``scenario_file`` uses for ``tag``."""
    if tag == "printed":
        return None
    train = REALISTIC if scenario_file.startswith(REALISTIC) else IDEAL
    files = tuned_files(train) or ()
    return [*files, *((tuned,) if tuned is not None else ())]


def single_runs(out: Path, plan: Plan, tuned: Path | None, steps: Steps) -> None:
    """The one-seed compare and simulate runs behind the paper's figures."""
    for tag in plan.parameter_sets:
        for name in plan.compare:
            file = COMPARE_SCENARIOS[name]
            sc = load_scenario(bundled_file(file), run_params(file, tag, tuned))
            directory = out / f"compare-{name}-{tag}"
            run_step(directory, sc, "compare", lambda s=sc: compare(s), steps)
        for period in PERIODS_MS:
            overrides = {"network": {"characteristic_period_ms": period}}
            params = run_params("crh3_sine.toml", tag, tuned)
            sc = load_scenario(bundled_file("crh3_sine.toml"), params, overrides)
            for on in (True, False):
                directory = out / f"compensation-{period}ms-{'on' if on else 'off'}-{tag}"
                run_step(
                    directory,
                    sc,
                    "simulate",
                    lambda s=sc, c=on: simulate(s, proposed_method().name, compensation=c),
                    steps,
                )


def sweep_names(plan: Plan) -> list[str]:
    """The directory of every sweep the plan runs (each step with each of its parameter sets)."""
    return [
        f"sweep-{name}-{tag}"
        for name in plan.sweeps
        for tag in parameter_sets(plan, SWEEPS[name], None)
    ]


def entries(plan: Plan) -> list[str]:
    """Every name the experiment set writes into its directory (its steps, in order)."""
    tunes = [f"tune-{optimizer}" for optimizer in OPTIMIZERS] if plan.tune else []
    runs = [
        name
        for tag in plan.parameter_sets
        for name in [
            *(f"compare-{c}-{tag}" for c in plan.compare),
            *(f"compensation-{p}ms-{s}-{tag}" for p in PERIODS_MS for s in ("on", "off")),
        ]
    ]
    return [*tunes, *runs, *sweep_names(plan)]


def own_files(plan: Plan) -> list[str]:
    """What ``claimed`` may find in the directory of a reproduce: its steps and files."""
    return ["manifest.json", COMPENSATION_PAIRED, ABLATION_PAIRED, TUNE_HORIZON, *entries(plan)]


def step_count(plan: Plan) -> int:
    """The steps of ``reproduce``: tunes, one-seed runs, sweeps and the report."""
    runs = len(plan.parameter_sets) * (len(plan.compare) + 2 * len(PERIODS_MS))
    return (len(OPTIMIZERS) if plan.tune else 0) + runs + len(sweep_names(plan)) + 1


def check_plan(out: Path, plan: Plan) -> None:
    """A directory holding a reproduce of another plan (say --quick) is refused: its
    finished steps would be taken for this plan's."""
    before = read_json(out / "manifest.json")
    if before is not None and before.get("plan") != jsonable(dataclasses.asdict(plan)):
        raise HstrainError(
            f"--out {out}: holds a reproduce of another plan (--quick, --tune); choose another "
            "directory"
        )


def reproduce(
    out: Path,
    tuned: Path | None = None,
    plan: Plan = FULL,
    on_step: Callable[[str, int, int], None] | None = None,
) -> tuple[Path, Path]:
    """Run every step into ``out`` (claimed and locked as a run directory is; a finished step
    is kept) and write the report; returns (report.md, report.html).

    ``tuned`` is a parameter file merged over the bundled tuned parameters of every train
    (checked first). Without it, the plan's IMPSO tune gives it if the plan tunes (the quick
    plan's tunes are too small to use), else the bundled files alone are the tuned set.
    """
    if tuned is not None:  # a bad --tuned file fails now, not after the printed-parameter runs
        load_scenario(bundled_file(DEFAULT_SCENARIO), tuned)
    again = out.is_dir() and any(out.iterdir())
    with claimed(out, COMMAND, resume=again, own=own_files(plan)) as target:
        check_plan(target, plan)
        data = {"command": COMMAND, "plan": dataclasses.asdict(plan), "files": own_files(plan)}
        write_json(target / "manifest.json", {"hstrain_version": VERSION, **data})
        steps = Steps(step_count(plan), on_step)
        if plan.tune:
            tuned_by_tune = [tune_step(out, name, plan, steps) for name in OPTIMIZERS][0]
            if tuned is None and plan is not QUICK:
                tuned = tuned_by_tune
        single_runs(out, plan, tuned, steps)
        run_sweeps(out, plan, tuned, steps)
        steps.begin(f"report -> {out}")
        return report_in(out)


def main_run_files(out: Path) -> dict[str, Path]:
    """The files of the main run (all methods on the default scenario) of a reproduce in ``out``."""
    main_run = out / MAIN_RUN
    names = ("manifest.json", "timeseries.csv", "table4.csv", "run.rrd")
    return {name: main_run / name for name in names}

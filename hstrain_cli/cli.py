"""The ``hstrain`` command line: parse, call the library, print (model.md §12)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

import typer
import typer.core

from hstrain_cli import __version__
from hstrain_cli.errors import HstrainError

try:  # recent Typer vendors Click and exports neither exception
    from typer._click.exceptions import ClickException, NoArgsIsHelpError
except ImportError:  # older Typer runs on the click package
    from click.exceptions import ClickException, NoArgsIsHelpError


class OneLineErrors(typer.core.TyperGroup):
    """Usage errors (a bad ``--seed``, an unknown option) as one line and exit code 2, like
    every other input error, instead of Click's box; Ctrl-C that no command reported on as one
    line and exit code 130."""

    def invoke(self, ctx):
        from hstrain_cli.interrupts import is_interrupt
        from hstrain_cli.output.console import interrupted

        try:
            return super().invoke(ctx)
        except typer.Exit:
            raise
        except Exception as exc:  # KeyboardInterrupt is not one: see below
            if not is_interrupt(exc):
                raise
        except KeyboardInterrupt:
            pass
        interrupted("stopped; nothing more was written")
        raise typer.Exit(code=130)

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except NoArgsIsHelpError as exc:
            exc.show()  # the help text, as Click gives it
            code = exc.exit_code
        except ClickException as exc:
            where = f" (see: {exc.ctx.command_path} --help)" if getattr(exc, "ctx", None) else ""
            message = " ".join(exc.format_message().split())
            typer.echo(f"hstrain: error: {message}{where}", err=True)
            code = 2
        except HstrainError as exc:  # e.g. the engine's import, before a command's own handler
            typer.echo(f"hstrain: error: {exc}", err=True)
            code = 2
        if not standalone_mode:
            return code
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    cls=OneLineErrors,
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
    help="Batch experiments with NFTSM control of a CRH3 train over a delayed MVB network.",
    epilog=(
        "Start with: hstrain compare --methods all  |  hstrain tune --scenario crh3.toml  |  "
        "hstrain scenarios. Runs go to a new directory under ./runs/."
    ),
)

ScenarioOpt = Annotated[
    Path | None,
    typer.Option(
        "--scenario",
        "-s",
        metavar="FILE",
        help="Scenario TOML file, or the name of a bundled one (hstrain scenarios lists them).",
        show_default="crh3.toml, bundled",
    ),
]
ParamsOpt = Annotated[
    list[Path] | None,
    typer.Option(
        "--params",
        metavar="FILE",
        help="TOML fragment merged over the scenario: a file or a bundled name (repeatable: "
        "merged in order).",
    ),
]
SeedOpt = Annotated[
    int | None,
    typer.Option(
        "--seed",
        min=0,
        metavar="N",
        help="Seed of train and network draws; default: the scenario's.",
    ),
]
OutOpt = Annotated[
    Path | None,
    typer.Option(
        "--out",
        "-o",
        metavar="DIR",
        help="Run directory to write (a new or an hstrain one).",
        show_default="a new runs/COMMAND-SCENARIO-UTCTIME",
    ),
]
QuietOpt = Annotated[
    bool, typer.Option("--quiet", "-q", help="No progress bar, only the result lines.")
]
ForceOpt = Annotated[
    bool,
    typer.Option(
        "--force", help="Replace an earlier run of this command in --out (only hstrain's files)."
    ),
]
JsonOpt = Annotated[
    bool, typer.Option("--json", help="Print the summary and the file paths as JSON.")
]
DurationOpt = Annotated[
    float | None,
    typer.Option(
        "--duration",
        metavar="S",
        help="Run horizon in s (simulation.duration_s); default: scenario.",
    ),
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="KEY.PATH=VALUE over the scenario, e.g. network.jitter_ms=4 (a TOML value or a "
        "bare word; docs/scenarios.md); repeatable.",
    ),
]


def version_callback(value: bool) -> None:
    """Print the version and stop."""
    if value:
        typer.echo(f"hstrain {__version__}")
        raise typer.Exit()


@app.callback()
def main_callback(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=version_callback, is_eager=True, help="Show the version."
        ),
    ] = False,
) -> None:
    """hstrain: reproduce, tune and stress Kong & Zhang (Symmetry 2020, 12, 205)."""
    # The Rerun writer logs a failed write (a full disk) in three lines of its own; hstrain
    # reports the write in one (set RUST_LOG to see them)
    os.environ.setdefault("RUST_LOG", "warn,re_log_encoding=off,re_sdk::recording_stream=off")


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Turn HstrainError into one line on stderr and its exit code (2; 1 for a run that
    started and failed)."""
    try:
        yield
    except HstrainError as exc:
        typer.echo(f"hstrain: error: {exc}", err=True)
        raise typer.Exit(code=exc.exit_code) from None


def assignments(duration: float | None, sets: list[str] | None, key: str) -> list[str]:
    """``--duration S`` (as ``KEY=S``) and the ``--set`` assignments, in order."""
    given = list(sets or ())
    if duration is not None:
        if not (math.isfinite(duration) and duration > 0):
            raise HstrainError(f"--duration: must be a number of seconds > 0, got {duration}")
        given.insert(0, f"{key}={duration!r}")
    return given


def overrides(duration: float | None, sets: list[str] | None) -> dict:
    """Scenario overrides of simulate and compare (``--duration`` sets simulation.duration_s)."""
    from hstrain_cli.scenario import overrides_from

    return overrides_from(assignments(duration, sets, "simulation.duration_s"))


SUMMARY_COLUMNS = (
    ("mean |ev| km/h", "mean_speed_error_kmh"),
    ("max |ev| km/h", "max_speed_error_kmh"),
    ("max |ex| m", "max_position_error_m"),
)


def summary_text(rows: list[dict]) -> list[str]:
    """The summary as an aligned table: method, speed and position errors, diverged."""
    width = max(len("method"), *(len(r["method"]) for r in rows))
    head = "  ".join(name for name, _ in SUMMARY_COLUMNS)
    lines = [f"{'method':<{width}}  {head}  diverged"]
    for r in rows:
        cells = "  ".join(f"{r[key]:>{len(name)}.4g}" for name, key in SUMMARY_COLUMNS)
        lines.append(f"{r['method']:<{width}}  {cells}  {'yes' if r['diverged'] else 'no':>8}")
    return lines


def echo_run(out: Path, files: dict[str, Path], result, rows: list[dict], as_json: bool) -> None:
    """The summary table, then where the results are and how to look at the recording."""
    from hstrain_cli.output.console import warn

    for warning in result.warnings:
        warn(warning)
    paths = {name: str(out / path.name) for name, path in files.items()}
    if as_json:
        data = {"summary": rows, "files": paths, "notes": result.notes}
        typer.echo(json.dumps(data, indent=2, allow_nan=False, default=str))
        return
    for line in summary_text(rows):
        typer.echo(line)
    for note in result.notes:
        typer.echo(f"note: {note}")
    for name, path in paths.items():
        typer.echo(f"{name:>10}: {path}")
    typer.echo(f"view the recording with: rerun {out / 'run.rrd'}  (no display: add --web-viewer)")


def scenario_file(scenario: Path | None) -> Path:
    """The ``--scenario`` given, or the bundled default scenario."""
    from hstrain_cli.bundled import DEFAULT_SCENARIO, bundled_file

    return bundled_file(DEFAULT_SCENARIO) if scenario is None else scenario


def run_and_write(command: str, out: Path, scenario, job, opts: dict) -> None:
    """Claim ``out`` (checked and locked before the simulation), run ``job(progress)`` and
    write the run directory atomically."""
    from hstrain_cli.output.console import interrupted, progress_bar
    from hstrain_cli.output.run_dir import staged_run
    from hstrain_cli.output.tables import jsonable, summary, write_run

    quiet = opts["quiet"] or opts["json"]
    try:
        with (
            staged_run(out, command, force=opts["force"]) as tmp,
            progress_bar(quiet, command, 1.0, after_s=1.0, transient=True) as progress,
        ):
            result = job(progress)
            if progress is not None:
                progress(1.0, description=f"{command}: writing the run files")
            files = write_run(tmp, result, scenario, command, sys.argv)
    except KeyboardInterrupt:
        interrupted(f"nothing was written to {out}")
        raise typer.Exit(code=130) from None
    echo_run(out, files, result, jsonable(summary(result, scenario)), opts["json"])


@app.command(short_help="One closed loop: manifest, time series, Table 4 and a recording.")
def simulate(
    scenario: ScenarioOpt = None,
    out: OutOpt = None,
    method: Annotated[
        str,
        typer.Option(
            "--method", "-m", metavar="NAME", help="impso-nftsm, nftsm, rbfnn, smar, pid or coast."
        ),
    ] = "impso-nftsm",
    params: ParamsOpt = None,
    seed: SeedOpt = None,
    no_compensation: Annotated[
        bool, typer.Option("--no-compensation", help="Turn delay compensation off.")
    ] = False,
    duration: DurationOpt = None,
    sets: SetOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Simulate one closed loop and write manifest, timeseries, Table 4 and a .rrd.

    Short form: hstrain simulate  (impso-nftsm on the bundled crh3.toml)

    Long form: hstrain simulate --scenario my.toml --method smar --params p.toml --out runs/sim
    """
    from hstrain_cli.experiment.runs import method_group
    from hstrain_cli.experiment.runs import simulate as run_simulate
    from hstrain_cli.output.default_out import out_or_default
    from hstrain_cli.scenario import load_scenario

    with user_errors():
        sc = load_scenario(scenario_file(scenario), params, overrides(duration, sets), "--set")
        method_group(sc, method)
        check_compensation_flag(method, no_compensation)
        warn_unused_params(sc, [method])
        compensation = False if no_compensation else None
        run_and_write(
            "simulate",
            out_or_default(out, "simulate", sc.name),
            sc,
            lambda p: run_simulate(sc, method, seed=seed, compensation=compensation, progress=p),
            {"force": force, "json": as_json, "quiet": quiet},
        )


def warn_unused_params(sc, methods) -> None:
    """A parameter file that sets nothing for the methods run is a warning."""
    from hstrain_cli.output.console import warn
    from hstrain_cli.scenario import unused_params

    for line in unused_params(sc, methods):
        warn(line)


def check_compensation_flag(method: str, no_compensation: bool) -> None:
    """--no-compensation means nothing for a method that has no delay compensation."""
    from hstrain_cli.control.registry import get_method

    if no_compensation and not get_method(method).compensates:
        raise HstrainError(
            f"--no-compensation: {method} has no delay compensation to turn off; drop the flag"
        )


@app.command(short_help="Several methods on one realisation: Table 4 for all of them.")
def compare(
    scenario: ScenarioOpt = None,
    out: OutOpt = None,
    methods: Annotated[
        str,
        typer.Option(
            "--methods",
            metavar="LIST",
            help="Comma-separated methods; 'all' (Table 4's) combines.",
        ),
    ] = "all",
    params: ParamsOpt = None,
    seed: SeedOpt = None,
    duration: DurationOpt = None,
    sets: SetOpt = None,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Run several methods in one batch on one network realisation; write Table 4 for all.

    Short form: hstrain compare --methods all  (on the bundled crh3.toml)

    Long form: hstrain compare --scenario crh3_sine --params crh3.tuned --out runs/cmp
    """
    from hstrain_cli.experiment.runs import compare as run_compare
    from hstrain_cli.experiment.runs import parse_methods
    from hstrain_cli.output.default_out import out_or_default
    from hstrain_cli.scenario import load_scenario

    with user_errors():
        sc = load_scenario(scenario_file(scenario), params, overrides(duration, sets), "--set")
        names = parse_methods(methods)
        warn_unused_params(sc, names)
        run_and_write(
            "compare",
            out_or_default(out, "compare", sc.name),
            sc,
            lambda p: run_compare(sc, names, seed=seed, progress=p),
            {"force": force, "json": as_json, "quiet": quiet},
        )


@app.command(short_help="Tune a method's parameters (paper's fitness); writes tuned.toml.")
def tune(
    out: OutOpt = None,
    scenario: ScenarioOpt = None,
    params: ParamsOpt = None,
    iterations: Annotated[
        int | None,
        typer.Option(
            "--iterations",
            min=1,
            metavar="N",
            help="Iterations; default: scenario's [tune] (80).",
        ),
    ] = None,
    swarm: Annotated[
        int | None,
        typer.Option(
            "--swarm",
            min=4,
            metavar="N",
            help="Particles; default: the scenario's [tune] (80).",
        ),
    ] = None,
    optimizer: Annotated[
        str | None,
        typer.Option(
            "--optimizer",
            metavar="NAME",
            help="impso, pso, de or cmaes; default: the scenario's [tune] (impso).",
        ),
    ] = None,
    method: Annotated[
        str | None,
        typer.Option(
            "--method",
            metavar="NAME",
            help="impso-nftsm, nftsm, rbfnn, smar or pid; default: the proposed method.",
        ),
    ] = None,
    options: Annotated[
        list[str] | None,
        typer.Option(
            "--option",
            metavar="KEY=VALUE",
            help="Optimiser option (repeatable; docs/impso.md), read as --set reads its values.",
        ),
    ] = None,
    seeds: Annotated[
        int | None,
        typer.Option(
            "--seeds",
            min=1,
            metavar="K",
            help="Seed realisations per candidate (mean); [tune] seeds (1).",
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            min=1,
            metavar="N",
            help="Threads running each batch: its seeds, or parts of a large batch "
            "(default: cores, when a batch can use them; 1: inline).",
        ),
    ] = None,
    seed: SeedOpt = None,
    duration: Annotated[
        float | None,
        typer.Option(
            "--duration",
            metavar="S",
            help="Horizon of each candidate run in s (tune.duration_s).",
        ),
    ] = None,
    sets: SetOpt = None,
    force: ForceOpt = False,
    resume: Annotated[
        Path | None,
        typer.Option(
            "--resume", metavar="DIR", help="Continue the interrupted tune in this directory."
        ),
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """Tune a method's parameters on the paper's fitness (Eq. 35); writes tuned.toml.

    The fitness is the mean over --seeds realisations; the best candidate is then checked on
    held-out seeds ([tune] validation_seeds).

    Short form: hstrain tune --scenario crh3.toml

    Long form: hstrain tune --scenario my.toml --method smar --optimizer de --seeds 3
    --swarm 40 --iterations 20 --out runs/tune

    After Ctrl-C: hstrain tune --resume DIR
    """
    from hstrain_cli.app.tune_run import new_settings, resume_settings, run_tune
    from hstrain_cli.output.console import warn

    with user_errors():
        if resume is not None:
            given = {
                "--out": out if out != resume else None,
                "--scenario": scenario,
                "--params": params or None,
                "--iterations": iterations,
                "--swarm": swarm,
                "--optimizer": optimizer,
                "--method": method,
                "--option": options or None,
                "--seeds": seeds,
                "--seed": seed,
                "--duration": duration,
                "--set": sets or None,
                "--force": force or None,
            }
            check_resume_alone(resume, given)
            out, settings = resume, resume_settings(resume)
        else:
            given = assignments(duration, sets, "tune.duration_s")
            out, settings = new_settings(
                out,
                scenario_file(scenario),
                params,
                optimizer,
                swarm,
                iterations,
                seed,
                given,
                method=method,
                seeds=seeds,
                options=tuple(options or ()),
            )
            warn_unused_params(settings.scenario(), [settings.method_name])
        with tune_progress(quiet, settings.iterations) as update:
            try:
                files = run_tune(
                    settings,
                    out,
                    resume=resume is not None,
                    force=force,
                    argv=sys.argv,
                    on_iteration=None if update is None else iteration_shown(update),
                    on_stage=None if update is None else stage_shown(update),
                    workers=workers,
                    warn=warn,
                )
            except KeyboardInterrupt:
                raise typer.Exit(code=interrupted_tune(out)) from None
    for name, path in files.items():
        typer.echo(f"{name:>13}: {shown(path)}")
    typer.echo(
        f"use the tuned gains with: hstrain compare --scenario {shown(settings.scenario_file)} "
        f"--params {shown(files['tuned.toml'])}"
    )


def shown(path: Path | str) -> str:
    """A path as a user would type it: relative to the current directory when inside it."""
    path = Path(path)
    if path.is_absolute() and path.is_relative_to(Path.cwd()):
        return str(path.relative_to(Path.cwd()))
    return str(path)


def check_resume_alone(resume: Path, given: dict) -> None:
    """--resume takes every setting from the tune directory."""
    named = [name for name, value in given.items() if value is not None]
    if named:
        raise HstrainError(f"--resume takes its settings from {resume}; drop {', '.join(named)}")


def iteration_shown(update):
    """The tune's ``on_iteration(state, nit)`` moving its bar."""
    return lambda state, nit: update(nit, best=state.fun, mean=state.mean_fun)


def steps_shown(update):
    """reproduce's ``on_step(label, done, total)`` on its bar."""
    return lambda label, done, total: update(done, total=total, description=label)


def stage_shown(update):
    """The tune's ``on_stage(name, done, total)`` (after the iterations) on its bar."""
    return lambda name, done, total: update(done, total=total, description=f"tune: {name}")


def interrupted_tune(out: Path) -> int:
    """Say what Ctrl-C left in a tune directory; the exit code 130."""
    from hstrain_cli.output.console import interrupted

    if (out / "checkpoint.npz").exists():
        kept = (out / "tuned.toml").exists()
        saved = f"best so far in {out / 'tuned.toml'}" if kept else "no iteration finished"
        interrupted(f"{saved}; continue with --resume {out}")
    elif out.exists():
        interrupted(
            f"before the first iteration: {out} cannot be resumed; start again with --force"
        )
    else:
        interrupted("before the first iteration; nothing was written")
    return 130


def tune_progress(quiet: bool, iterations: int):
    """A bar of iterations with the best and mean fitness, shown from the first iteration."""
    from hstrain_cli.output.console import COUNT, progress_bar

    return progress_bar(
        quiet,
        "tune",
        iterations,
        counts=COUNT,
        detail="best {task.fields[best]:.6g}  mean {task.fields[mean]:.6g}",
    )


@app.command(short_help="Write report.md and a self-contained report.html with figures.")
def report(
    directory: Annotated[
        Path, typer.Argument(metavar="DIR", help="A run directory, or a directory of runs.")
    ],
) -> None:
    """Write report.md and a self-contained report.html with figures."""
    from hstrain_cli.output.report import write_report

    with user_errors():
        md, html = write_report(directory)
    typer.echo(f"    report: {md}")
    typer.echo(f"      html: {html}")


@app.command(short_help="List the bundled scenarios and parameter files by name.")
def scenarios() -> None:
    """List the bundled scenarios and parameter files: names for --scenario and --params."""
    from hstrain_cli.bundled import DEFAULT_SCENARIO, bundled_files

    files = bundled_files()
    width = max(len(f.name) for f in files)
    titles = {
        "scenario": f"scenarios (--scenario NAME, default {DEFAULT_SCENARIO})",
        "parameter": "parameter files (--params NAME)",
    }
    for kind, title in titles.items():
        typer.echo(f"{title}:")
        for f in files:
            if f.kind == kind:
                typer.echo(f"  {f.name:<{width}}  {f.description}")


@app.command(short_help="Check a scenario and print it with every default filled in.")
def validate(
    file: Annotated[
        Path, typer.Argument(metavar="FILE", help="Scenario file, or the name of a bundled one.")
    ],
    params: ParamsOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of TOML.")] = False,
) -> None:
    """Check a scenario (and --params) and print it resolved, every default filled in."""
    import json

    import tomli_w

    from hstrain_cli.scenario import load_scenario, scenario_document

    with user_errors():
        sc = load_scenario(file, params)
    document = scenario_document(sc)
    if as_json:
        typer.echo(json.dumps(document, indent=2))
        return
    sources = " + ".join(o.label for o in (sc.origin, *sc.params_origins))
    typer.echo(f"# {sources}: valid (hstrain {__version__} validate)\n{tomli_w.dumps(document)}")


@app.command(short_help="The paper's claims over 30 seeds, the figures' runs and a report.")
def reproduce(
    out: Annotated[
        Path, typer.Argument(metavar="[DIR]", help="Directory of the experiment set.")
    ] = Path("runs/reproduce"),
    tuned: Annotated[
        Path | None,
        typer.Option("--tuned", metavar="FILE", help="Use these tuned parameters; skip the tunes."),
    ] = None,
    quick: Annotated[
        bool, typer.Option("--quick", help="The small version that make demo runs.")
    ] = False,
    tune: Annotated[
        bool,
        typer.Option("--tune", help="Also run the IMPSO and PSO tunes (80 x 80, ~1.5 min each)."),
    ] = False,
    quiet: QuietOpt = False,
) -> None:
    """Run the paper's claims as sweeps over 30 seeds, the one-seed runs and the report.

    A second run into the same directory keeps the finished steps (and continues a sweep).
    """
    import dataclasses

    from hstrain_cli.app.reproduce import FULL, MAIN_RUN, QUICK, main_run_files
    from hstrain_cli.app.reproduce import reproduce as run_reproduce
    from hstrain_cli.output.console import COUNT, interrupted, progress_bar

    plan = QUICK if quick else dataclasses.replace(FULL, tune=tune)
    with user_errors(), progress_bar(quiet, "reproduce", 1, counts=COUNT) as update:
        on_step = None if update is None else steps_shown(update)
        try:
            md, html = run_reproduce(out, tuned, plan, on_step)
        except KeyboardInterrupt:
            interrupted(f"the finished steps are kept in {out}; run the same command again")
            raise typer.Exit(code=130) from None
    files = main_run_files(out)
    typer.echo(f"\nmain run (all methods, the default scenario): {out / MAIN_RUN}")
    for name, path in files.items():
        typer.echo(f"  {name:>15}: {path}")
    typer.echo(f"report: {md}\n  html: {html}")
    typer.echo(f"open a recording: rerun {files['run.rrd']}   (no display: add --web-viewer)")


@app.command(short_help="Monte Carlo over seeds and a grid: Table 4 with 95 % intervals.")
def sweep(
    seeds: Annotated[
        str, typer.Option("--seeds", metavar="SEEDS", help="Seeds, e.g. 1-30 or 1,2,5-7.")
    ],
    scenario: Annotated[
        list[Path] | None,
        typer.Option(
            "--scenario",
            "-s",
            metavar="FILE",
            help="Scenario file or bundled name (repeatable).",
            show_default="crh3.toml, bundled",
        ),
    ] = None,
    out: OutOpt = None,
    methods: Annotated[
        str, typer.Option("--methods", metavar="LIST", help="'all' or a comma-separated list.")
    ] = "all",
    params: Annotated[
        list[Path] | None,
        typer.Option(
            "--params",
            metavar="FILE[,FILE]",
            help="TOML fragment over each scenario (repeatable: an axis); a.toml,b.toml: one "
            "parameter set of several files, merged in order.",
        ),
    ] = None,
    grid: Annotated[
        list[str] | None,
        typer.Option(
            "--grid",
            metavar="KEY=V1,V2",
            help="KEY.PATH=V1,V2,... as --set reads values (repeatable: the product).",
        ),
    ] = None,
    duration: DurationOpt = None,
    sets: SetOpt = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            min=1,
            metavar="N",
            help="Local processes (default: inline below 32 cells, else cores; 1: inline).",
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler", metavar="ADDRESS", help="Dask scheduler address, tcp://host:8786."
        ),
    ] = None,
    timeseries: Annotated[
        bool, typer.Option("--timeseries", help="Keep each cell's timeseries.csv.")
    ] = False,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Replace the tables of another sweep in --out (its finished cells are reused).",
        ),
    ] = False,
    quiet: QuietOpt = False,
) -> None:
    """Monte Carlo over seeds and a parameter grid; Table 4 per cell, summary and paired tests.

    Short form: hstrain sweep --seeds 1-30  (all five methods on the bundled crh3.toml)

    Long form: hstrain sweep --scenario crh3_sine --params crh3.tuned --seeds 1-30
    --grid network.packet_loss=0,0.1 --duration 300 --workers 2 --out runs/sw

    The same command again resumes; one with more seeds or grid values extends the sweep.
    """
    from hstrain_cli.app.sweep import sweep as run
    from hstrain_cli.output.console import interrupted
    from hstrain_cli.output.default_out import out_or_default
    from hstrain_cli.scenario import load_scenario

    with user_errors():
        scenario = scenario or [scenario_file(None)]
        out = out or out_or_default(None, "sweep", load_scenario(scenario[0]).name)
        try:
            outcome = run(
                out,
                scenario,
                params=params or (),
                methods=methods,
                seeds=seeds,
                grid=grid or (),
                sets=assignments(duration, sets, "simulation.duration_s"),
                timeseries=timeseries,
                workers=workers,
                scheduler=scheduler,
                force=force,
                quiet=quiet,
                argv=sys.argv,
            )
        except KeyboardInterrupt:
            kept = (
                f"the finished cells are kept in {out / 'cells'}"
                if (out / "cells").is_dir()
                else "no cell was written"
            )
            interrupted(f"{kept}; run the same command again to continue")
            raise typer.Exit(code=130) from None
    if outcome.added:
        typer.echo(f"note: extended the sweep in {out} by {outcome.added} cells")
    typer.echo(
        f"cells: {outcome.total} ({outcome.ran} run, {outcome.reused} reused, "
        f"{len(outcome.failed)} failed)"
    )
    for name, path in outcome.files.items():
        typer.echo(f"{name:>13}: {path}")
    if outcome.with_divergence:
        typer.echo(
            f"note: {outcome.with_divergence} cells have a diverged loop (kept; see results)"
        )
    if outcome.failed:
        first, reason = next(iter(outcome.failed.items()))
        typer.echo(
            f"hstrain: error: {len(outcome.failed)} of {outcome.total} cells failed "
            f"(first: {first}: {reason}); "
            "run the same command again to retry them",
            err=True,
        )
        raise typer.Exit(code=1)


def main() -> None:
    """Entry point of the ``hstrain`` script."""
    app()

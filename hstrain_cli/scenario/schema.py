"""The scenario format (model.md §11): the frozen, validated Scenario and the check of each table.

Every problem is a ScenarioError of one line: the file, the key path and what is allowed.
Validation is done here, once; the objects built from a Scenario trust it.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from hstrain_cli.bundled import FileOrigin
from hstrain_cli.control.registry import REGISTRY, proposed_method
from hstrain_cli.errors import ScenarioError
from hstrain_cli.network.mvb import NetworkParams
from hstrain_cli.optim.registry import OPTIMIZERS
from hstrain_cli.params import RangeError, check_ranges, ranged
from hstrain_cli.plant.actuator import ActuatorParams
from hstrain_cli.plant.environment import AdhesionSpec, EnvironmentSpec
from hstrain_cli.plant.line import LineSpec, Segment
from hstrain_cli.plant.sensors import SensorParams
from hstrain_cli.plant.train import CouplerSpec, TrainSpec
from hstrain_cli.reference import (
    MODES,
    MultiModeSpec,
    Phase,
    PhaseError,
    SineSpec,
    first_speed_limit_exceeded,
    nominal_reference,
)

__all__ = [
    "SEGMENT_KEYS",
    "Context",
    "ObjectiveSpec",
    "Scenario",
    "SimulationSpec",
    "TuneSpec",
    "check_feasible",
    "parse_scenario",
]

SEGMENT_KEYS = {
    "gradients": "permille",
    "curves": "radius_m",
    "tunnels": None,
    "speed_limits": "kmh",
}
REFERENCE_KINDS = ("multi-mode", "sine")
RENAMED_KEYS = {
    "boundary_layer_ms": "boundary_layer_mps",
    "phi_ms": "phi_mps",
    "speed_scale_ms": "speed_scale_mps",
    "accel_scale_ms2": "accel_scale_mps2",
    "brake_decel_low_ms2": "brake_decel_low_mps2",
    "brake_decel_high_ms2": "brake_decel_high_mps2",
}
"""Keys whose old names said ``_ms`` for m/s; an old name gets a one-line hint to the new."""


@dataclass(frozen=True)
class SimulationSpec:
    """``[simulation]``: run horizon and divergence detection."""

    duration_s: float | None = ranged(None, gt=0)
    divergence_speed_error_kmh: float = ranged(150.0, gt=0)

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True)
class ObjectiveSpec:
    """``[tune.objective]``: the weights of the tune's fitness (model.md §7): Eq. 35's sum of
    speed errors (km/h), the sum of position errors (m), the sum of |jerk| (m/s^3) and the
    traction energy (kWh). The default is Eq. 35 alone."""

    speed: float = ranged(1.0, ge=0)
    position: float = ranged(0.0, ge=0)
    jerk: float = ranged(0.0, ge=0)
    energy: float = ranged(0.0, ge=0)

    def __post_init__(self) -> None:
        check_ranges(self)
        if not any(getattr(self, f.name) > 0 for f in dataclasses.fields(self)):
            raise RangeError("speed", "at least one objective weight must be > 0")


@dataclass(frozen=True)
class TuneSpec:
    """``[tune]``: budget, seeds and search-space overrides of a tune (model.md §7).

    ``bounds`` holds (method, parameter, low, high) from ``[tune.bounds.<method>]``.
    ``seeds`` realisations per candidate (their mean is the fitness); ``validation_seeds``
    held-out seeds the best candidate is evaluated on afterwards (0: none).
    """

    swarm: int = ranged(80, ge=4)
    iterations: int = ranged(80, ge=1)
    optimizer: str = ranged("impso", choices=tuple(OPTIMIZERS))
    max_neurons: int = ranged(20, ge=1)
    duration_s: float | None = ranged(None, gt=0)
    seeds: int = ranged(1, ge=1)
    validation_seeds: int = ranged(10, ge=0)
    bounds: tuple[tuple[str, str, float, float], ...] = ()
    objective: ObjectiveSpec = field(default_factory=ObjectiveSpec)

    def bounds_of(self, method: str) -> dict[str, tuple[float, float]]:
        """The ``[tune.bounds.<method>]`` overrides of one method."""
        return {name: (lo, hi) for m, name, lo, hi in self.bounds if m == method}

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True)
class Scenario:
    """One experiment, fully resolved (model.md §11)."""

    name: str
    seed: int
    train: TrainSpec
    line: LineSpec
    reference: MultiModeSpec | SineSpec
    network: NetworkParams
    compensation: bool
    actuator: ActuatorParams
    controllers: dict[str, Any]
    tune: TuneSpec
    simulation: SimulationSpec
    source: str = ""
    params_source: str = ""
    sensors: SensorParams = field(default_factory=SensorParams)
    couplers: CouplerSpec = field(default_factory=CouplerSpec)
    environment: EnvironmentSpec = field(default_factory=EnvironmentSpec)
    adhesion: AdhesionSpec = field(default_factory=AdhesionSpec)
    compensation_scope: str = "all"
    """``[network] compensation_scope``: "all" tracking methods compensate the delay (one ATO
    front end, model.md §5), or only the "proposed" one (the paper's setting)."""
    origin: FileOrigin | None = None
    """The scenario file read: bundled name or path, and hash."""
    params_origin: FileOrigin | None = None
    """The same for the ``--params`` file, if any (the last one when several were merged)."""
    params_origins: tuple[FileOrigin, ...] = ()
    """Every ``--params`` file, in merge order."""

    def controller_params(self, method: str):
        """The (default-filled) parameters of ``method``."""
        return self.controllers[method]

    def compensates(self, method: str) -> bool:
        """Whether ``method``'s ATO compensates the network delay (model.md §5): the front end
        is on (``compensation``), the method tracks a reference, and the scope takes it in."""
        spec = REGISTRY[method]
        in_scope = self.compensation_scope == "all" or spec.proposed
        return self.compensation and spec.compensates and in_scope


@dataclass
class Context:
    """Where values come from, for error messages."""

    file: str
    from_params: list[tuple[str, set[str]]] = field(default_factory=list)
    """(file, key paths it set) of each ``--params`` file, in merge order."""
    from_overrides: set[str] = field(default_factory=set)
    overrides_name: str = ""

    @property
    def params_file(self) -> str:
        """The ``--params`` files, comma-separated."""
        return ", ".join(name for name, _ in self.from_params)

    def fail(self, path: str, problem: str) -> typing.NoReturn:
        """Raise the one-line error for key ``path``, naming the last file that set it."""
        origin = self.file
        for name, touched in self.from_params:
            if set_by(path, touched):
                origin = name
        if self.overrides_name and set_by(path, self.from_overrides):
            origin = self.overrides_name
        raise ScenarioError(f"{origin}: {path}: {problem}")


def set_by(path: str, paths: set[str]) -> bool:
    """Whether key ``path`` lies in one of ``paths`` (a key or a table)."""
    return any(path == p or path.startswith((p + ".", p + "[")) for p in paths)


def type_name(tp) -> str:
    """A readable name of a type hint."""
    return getattr(tp, "__name__", str(tp)).replace("NoneType", "none")


def coerce(value, tp, ctx: Context, path: str):
    """Check ``value`` against the type hint ``tp`` (int, float, bool, str, tuples, optionals)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        return coerce(value, options[0], ctx, path)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list):
            ctx.fail(path, f"expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(v, args[0], ctx, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            ctx.fail(path, f"expected a list of {len(args)} values, got {len(value)}")
        return tuple(coerce(v, a, ctx, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    ok = {
        float: isinstance(value, int | float) and not isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        bool: isinstance(value, bool),
        str: isinstance(value, str),
    }[tp]
    if not ok:
        ctx.fail(path, f"expected {type_name(tp)}, got {type(value).__name__} {value!r}")
    if tp is float:
        try:
            number = float(value)
        except OverflowError:
            ctx.fail(path, f"expected a finite number, got an integer of {len(str(value))} digits")
        if not math.isfinite(number):
            ctx.fail(path, f"expected a finite number, got {value!r}")
        return number
    return value


def check_table(table, allowed: typing.Iterable[str], ctx: Context, path: str) -> dict:
    """``table`` must be a TOML table whose keys are all in ``allowed``."""
    if not isinstance(table, dict):
        ctx.fail(path, f"expected a table, got {type(table).__name__}")
    allowed = list(allowed)
    for key in table:
        where = f"{path}.{key}" if path else key
        if key in RENAMED_KEYS and RENAMED_KEYS[key] in allowed:
            ctx.fail(where, f"renamed to {RENAMED_KEYS[key]} (speeds are _mps, m/s; _ms is ms)")
        if key not in allowed:
            ctx.fail(where, f"unknown key; allowed: {', '.join(allowed)}")
    return table


def build_dataclass(cls, table, ctx: Context, path: str, **given):
    """Instantiate a frozen dataclass from a TOML table, keys and types checked.

    Fields passed in ``given`` were parsed by the caller and are not keys of ``table``.
    """
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.name not in given]
    check_table(table, names, ctx, path)
    values = {k: coerce(v, hints[k], ctx, f"{path}.{k}") for k, v in table.items()}
    try:
        return cls(**values, **given)
    except RangeError as exc:
        ctx.fail(f"{path}.{exc.key}" if path else exc.key, exc.message)


def require(table: dict, key: str, ctx: Context, path: str):
    """The value of a required key."""
    if key not in table:
        ctx.fail(f"{path}.{key}" if path else key, "required key is missing")
    return table[key]


def check_range(ok: bool, ctx: Context, path: str, allowed: str, value) -> None:
    """Fail with the allowed range unless ``ok``."""
    if not ok:
        ctx.fail(path, f"must be {allowed}, got {value!r}")


def parse_train(table: dict, ctx: Context) -> TrainSpec:
    """``[train]``; its ranges (Table 2) are declared on TrainSpec."""
    return build_dataclass(TrainSpec, table, ctx, "train")


def parse_segments(items, kind: str, length_m: float, ctx: Context) -> tuple[Segment, ...]:
    """One kind of line segment: inside the line, non-empty, not overlapping each other."""
    path = f"line.{kind}"
    if not isinstance(items, list):
        ctx.fail(path, "expected a list of tables like { start_m = 0, end_m = 1000, ... }")
    value_key = SEGMENT_KEYS[kind]
    keys = ["start_m", "end_m"] + ([value_key] if value_key else [])
    segments = []
    for i, item in enumerate(items):
        where = f"{path}[{i}]"
        check_table(item, keys, ctx, where)
        start = coerce(require(item, "start_m", ctx, where), float, ctx, f"{where}.start_m")
        end = coerce(require(item, "end_m", ctx, where), float, ctx, f"{where}.end_m")
        value = (
            coerce(require(item, value_key, ctx, where), float, ctx, f"{where}.{value_key}")
            if value_key
            else 0.0
        )
        check_range(start >= 0, ctx, f"{where}.start_m", ">= 0", start)
        check_range(end > start, ctx, f"{where}.end_m", f"> start_m ({start:g})", end)
        check_range(
            end <= length_m,
            ctx,
            f"{where}.end_m",
            f"<= line.length_m ({length_m:g}), inside the line",
            end,
        )
        if kind == "curves":
            check_range(value > 0, ctx, f"{where}.radius_m", "> 0", value)
        if kind == "speed_limits":
            check_range(value > 0, ctx, f"{where}.kmh", "> 0", value)
        if kind == "gradients":
            check_range(abs(value) <= 40, ctx, f"{where}.permille", "within +-40 per mille", value)
        segments.append(Segment(start, end, value))
    order = sorted(range(len(segments)), key=lambda k: segments[k].start_m)
    for a, b in zip(order, order[1:]):
        if segments[b].start_m < segments[a].end_m:
            ctx.fail(f"{path}[{b}]", f"overlaps {path}[{a}]; segments of one kind must not overlap")
    return tuple(segments)


def parse_line(table, ctx: Context) -> LineSpec:
    """``[line]``: length, coefficients and segment lists (model.md §11)."""
    check_table(table, [f.name for f in dataclasses.fields(LineSpec)], ctx, "line")
    length = coerce(require(table, "length_m", ctx, "line"), float, ctx, "line.length_m")
    check_range(length > 0, ctx, "line.length_m", "> 0", length)
    scalars = {
        k: coerce(table[k], float, ctx, f"line.{k}")
        for k in ("curve_coefficient", "tunnel_coefficient")
        if k in table
    }
    for k, v in scalars.items():
        check_range(v >= 0, ctx, f"line.{k}", ">= 0", v)
    segments = {k: parse_segments(table[k], k, length, ctx) for k in SEGMENT_KEYS if k in table}
    return LineSpec(length_m=length, **scalars, **segments)


PHASE_KEYS = {
    "traction": ("to_kmh", "accel"),
    "cruise": ("duration_s",),
    "coast": ("duration_s",),
    "brake": ("to_kmh", "decel"),
}


def parse_phase(item, ctx: Context, where: str) -> Phase:
    """One phase of a multi-mode reference; its mode decides which keys it needs."""
    if not isinstance(item, dict):
        ctx.fail(where, 'expected a table like { mode = "cruise", duration_s = 60 }')
    mode = coerce(require(item, "mode", ctx, where), str, ctx, f"{where}.mode")
    if mode not in MODES:
        ctx.fail(f"{where}.mode", f"unknown mode {mode!r}; allowed: {', '.join(MODES)}")
    needed = PHASE_KEYS[mode]
    check_table(item, ("mode", *needed), ctx, where)
    values = {k: coerce(require(item, k, ctx, where), float, ctx, f"{where}.{k}") for k in needed}
    try:
        return Phase(mode=mode, **values)
    except RangeError as exc:
        ctx.fail(f"{where}.{exc.key}", exc.message)


def parse_reference(table, ctx: Context):
    """``[reference]``: kind ``multi-mode`` or ``sine`` (model.md §11)."""
    if not isinstance(table, dict):
        ctx.fail("reference", "expected a table")
    kind = coerce(require(table, "kind", ctx, "reference"), str, ctx, "reference.kind")
    if kind not in REFERENCE_KINDS:
        ctx.fail(
            "reference.kind",
            f"unknown reference kind {kind!r}; allowed: {', '.join(REFERENCE_KINDS)}",
        )
    body = {k: v for k, v in table.items() if k != "kind"}
    if kind == "sine":
        for key in ("mean_kmh", "amplitude_kmh", "period_s", "duration_s"):
            require(body, key, ctx, "reference")
        return build_dataclass(SineSpec, body, ctx, "reference")
    check_table(body, [f.name for f in dataclasses.fields(MultiModeSpec)], ctx, "reference")
    phases_raw = require(body, "phases", ctx, "reference")
    if not isinstance(phases_raw, list) or not phases_raw:
        ctx.fail("reference.phases", "expected a non-empty list of phase tables")
    phases = tuple(parse_phase(p, ctx, f"reference.phases[{i}]") for i, p in enumerate(phases_raw))
    return build_dataclass(
        MultiModeSpec,
        {k: v for k, v in body.items() if k != "phases"},
        ctx,
        "reference",
        phases=phases,
    )


COMPENSATION_SCOPES = ("all", "proposed")
"""``[network] compensation_scope``: which tracking methods compensate (model.md §5)."""


def parse_network(table, ctx: Context) -> tuple[NetworkParams, bool, str]:
    """``[network]``: MVB timing and loss, whether the ATO compensates and which methods' ATO
    does (model.md §3, §5)."""
    extra = ("compensation", "compensation_scope")
    check_table(table, [f.name for f in dataclasses.fields(NetworkParams)] + list(extra), ctx,
                "network")  # fmt: skip
    compensation = coerce(table.get("compensation", True), bool, ctx, "network.compensation")
    scope = coerce(table.get("compensation_scope", "all"), str, ctx, "network.compensation_scope")
    if scope not in COMPENSATION_SCOPES:
        ctx.fail(
            "network.compensation_scope",
            f"must be one of: {', '.join(COMPENSATION_SCOPES)}, got {scope!r}",
        )
    body = {k: v for k, v in table.items() if k not in extra}
    return build_dataclass(NetworkParams, body, ctx, "network"), compensation, scope


def parse_controllers(table, ctx: Context) -> dict[str, Any]:
    """``[controllers.NAME]`` tables over each method's printed defaults (model.md §8)."""
    methods = {name: m for name, m in REGISTRY.items() if m.has_params}
    check_table(table, methods, ctx, "controllers")
    out = {}
    for name, method in methods.items():
        sub = table.get(name, {})
        path = f"controllers.{name}"
        keys = method.keys()
        check_table(sub, keys, ctx, path)
        values = {k: coerce(v, keys[k], ctx, f"{path}.{k}") for k, v in sub.items()}
        try:
            out[name] = method.params_from_flat(values)
        except RangeError as exc:
            ctx.fail(f"{path}.{exc.key}", exc.message)
    return out


def parse_tune(table, ctx: Context) -> TuneSpec:
    """``[tune]`` and its ``[tune.bounds.<method>]`` tables (model.md §7)."""
    bounds_raw = table.get("bounds", {}) if isinstance(table, dict) else {}
    if not isinstance(table, dict):
        ctx.fail("tune", "expected a table")
    tunable = [name for name, m in REGISTRY.items() if m.search_space is not None]
    flat = {key for m in tunable for key in REGISTRY[m].search_space.names}
    for key in bounds_raw if isinstance(bounds_raw, dict) else ():
        if key in flat and key not in tunable:
            ctx.fail(
                f"tune.bounds.{key}",
                "the flat [tune.bounds] form is gone; write the bounds under "
                f"[tune.bounds.<method>], e.g. [tune.bounds.{proposed_method().name}]",
            )
    check_table(bounds_raw, tunable, ctx, "tune.bounds")
    bounds = []
    for method, pairs in bounds_raw.items():
        space = REGISTRY[method].search_space
        path = f"tune.bounds.{method}"
        check_table(pairs, [d.name for d in space.dims], ctx, path)
        for name, pair in pairs.items():
            lo, hi = coerce(pair, tuple[float, float], ctx, f"{path}.{name}")
            check_range(lo < hi, ctx, f"{path}.{name}", "[low, high] with low < high", [lo, hi])
            if space.dimension(name).scale == "log":
                check_range(lo > 0, ctx, f"{path}.{name}", "low > 0 (a log scale)", [lo, hi])
            bounds.append((method, name, lo, hi))
    objective = build_dataclass(ObjectiveSpec, table.get("objective", {}), ctx, "tune.objective")
    return build_dataclass(
        TuneSpec,
        {k: v for k, v in table.items() if k not in ("bounds", "objective")},
        ctx,
        "tune",
        bounds=tuple(bounds),
        objective=objective,
    )


TOP_KEYS = (
    "name",
    "seed",
    "train",
    "line",
    "reference",
    "network",
    "actuator",
    "sensors",
    "couplers",
    "environment",
    "adhesion",
    "controllers",
    "tune",
    "simulation",
)


NAME_BYTES = 100
"""The longest ``name`` (UTF-8 bytes): run directories are named COMMAND-NAME-UTCTIME, and a
directory name has at most 255 bytes."""


def check_name(name: str, ctx: Context) -> None:
    """``name`` must be able to name a directory: not empty, no slash, no control character,
    at most NAME_BYTES bytes."""
    if not name or any(c in name for c in "/\\"):
        ctx.fail("name", f"must be a non-empty name without a slash, got {name!r}")
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        ctx.fail("name", f"must not hold a control character (a newline, a tab), got {name!r}")
    size = len(name.encode("utf-8"))
    if size > NAME_BYTES:
        ctx.fail(
            "name", f"must be at most {NAME_BYTES} bytes (it names run directories), got {size}"
        )


def parse_scenario(raw: dict, ctx: Context) -> Scenario:
    """Validate a whole scenario table."""
    check_table(raw, TOP_KEYS, ctx, "")
    name = coerce(require(raw, "name", ctx, ""), str, ctx, "name")
    check_name(name, ctx)
    seed = coerce(raw.get("seed", 0), int, ctx, "seed")
    check_range(seed >= 0, ctx, "seed", ">= 0", seed)
    network, compensation, scope = parse_network(raw.get("network", {}), ctx)
    simulation = build_dataclass(SimulationSpec, raw.get("simulation", {}), ctx, "simulation")
    return Scenario(
        name=name,
        seed=seed,
        train=parse_train(raw.get("train", {}), ctx),
        line=parse_line(require(raw, "line", ctx, ""), ctx),
        reference=parse_reference(require(raw, "reference", ctx, ""), ctx),
        network=network,
        compensation=compensation,
        actuator=build_dataclass(ActuatorParams, raw.get("actuator", {}), ctx, "actuator"),
        controllers=parse_controllers(raw.get("controllers", {}), ctx),
        tune=parse_tune(raw.get("tune", {}), ctx),
        simulation=simulation,
        source=ctx.file,
        params_source=ctx.params_file,
        sensors=build_dataclass(SensorParams, raw.get("sensors", {}), ctx, "sensors"),
        couplers=build_dataclass(CouplerSpec, raw.get("couplers", {}), ctx, "couplers"),
        environment=build_dataclass(
            EnvironmentSpec, raw.get("environment", {}), ctx, "environment"
        ),
        adhesion=build_dataclass(AdhesionSpec, raw.get("adhesion", {}), ctx, "adhesion"),
        compensation_scope=scope,
    )


def check_feasible(scenario: Scenario, ctx: Context) -> None:
    """A reference above a speed limit is an error; so is an infeasible one, unless
    ``reference.allow_infeasible`` is set."""
    try:
        reference, bad = nominal_reference(
            scenario.train, scenario.line, scenario.reference, scenario.actuator
        )
    except PhaseError as exc:
        ctx.fail(f"reference.phases[{exc.index}]", str(exc))
    except ValueError as exc:
        ctx.fail("reference.phases", str(exc))
    limit = first_speed_limit_exceeded(reference, scenario.line)
    if limit is not None:
        kmh = scenario.line.speed_limits[limit].value
        ctx.fail(f"line.speed_limits[{limit}]", f"the reference exceeds this {kmh:g} km/h limit")
    if bad is None or scenario.reference.allow_infeasible:
        return
    where = "reference" if isinstance(scenario.reference, SineSpec) else f"reference.phases[{bad}]"
    mode = (
        "sine" if isinstance(scenario.reference, SineSpec) else scenario.reference.phases[bad].mode
    )
    ctx.fail(
        where,
        f"infeasible {mode} phase: it asks for more than the traction/brake envelope gives on "
        "the line's grades; lower the acceleration, or set reference.allow_infeasible = true",
    )

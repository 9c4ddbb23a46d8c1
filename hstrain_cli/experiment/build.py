"""Scenario -> built objects: the drawn train, the plant, the reference and the network, and the
tables every run on them reads (the ATO's view of the delays, what each computation sees).

A run is a pure function of (scenario, parameters, seed, method); every draw comes from
generators spawned from the seed, one stream per room, so that adding a draw in one room never
shifts another's.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from hstrain_cli.control.delays import DelayBook
from hstrain_cli.errors import HstrainError
from hstrain_cli.network.mvb import NetworkRealisation, realise_network
from hstrain_cli.plant.sensors import SensorRealisation, realise_sensors
from hstrain_cli.plant.train import Plant, Train, build_plant, realise_train
from hstrain_cli.reference import initial_state, reference_for
from hstrain_cli.scenario import Scenario

__all__ = [
    "ComputationTable",
    "Derived",
    "Experiment",
    "build_experiment",
    "check_memory",
    "loops_that_fit",
    "computation_table",
    "delay_book",
    "memory_limit_bytes",
    "prepare",
    "seed_streams",
]

MEMORY_LIMIT_GIB = 4.0
"""Default ceiling of a run's estimated memory; the environment variable HSTRAIN_MEMORY_GIB
sets another."""
BYTES_PER_MS = 100
"""Per millisecond of horizon: coupler grid and network event times (measured: about 70)."""
BYTES_PER_SAMPLE_LOOP = 400
"""Per control sample and loop: recorded series and the timeseries table (measured: about 60
in the engine, the rest for timeseries.csv)."""
ENGINE_BYTES_PER_SAMPLE_LOOP = 200
"""Per control sample and loop of a run whose series only feed metrics (a tune's batch): the
engine's twelve recorded float64 series (96 bytes) and the metrics' temporaries
(docs/performance.md)."""


@dataclass(frozen=True)
class ComputationTable:
    """What each ATO computation j sees of the network and the reference, (J,) arrays.

    ``sample`` is the sample it uses and ``previous`` the one the computation before used
    (``sample[0]`` at j = 0); ``sample_dt_s`` the time between the two samples, ``since_last_s``
    the time since the previous computation (0 at j = 0), ``tau_sc_s`` the sample's measured
    age, and (``x_ref_m``, ``v_ref_mps``, ``a_ref_mps2``) the reference at ``t_s``.
    """

    sample: np.ndarray
    previous: np.ndarray
    t_s: np.ndarray
    sample_dt_s: np.ndarray
    since_last_s: np.ndarray
    tau_sc_s: np.ndarray
    x_ref_m: np.ndarray
    v_ref_mps: np.ndarray
    a_ref_mps2: np.ndarray


@dataclass
class Derived:
    """Tables made from an experiment's fields on first use and kept for its next runs (a tune
    runs every batch on the same experiments): the ATO's delay view per predictor and what each
    computation sees. They depend on the network and the reference alone."""

    delay_books: dict[str, DelayBook] = field(default_factory=dict)
    computations: ComputationTable | None = None


@dataclass(frozen=True)
class Experiment:
    """Everything a batch of closed loops shares: one seed's train, line, reference, network."""

    scenario: Scenario
    seed: int
    train: Train
    plant: Plant
    reference: object
    network: NetworkRealisation
    horizon_s: float
    x0_m: float
    v0_mps: float
    sensors: SensorRealisation
    derived: Derived = field(default_factory=Derived, init=False, repr=False, compare=False)

    @property
    def n_samples(self) -> int:
        """Control samples k = 0 .. N-1 at k T."""
        return int(self.network.sample_ms.size)


def seed_streams(seed: int) -> tuple[np.random.Generator, ...]:
    """Independent generators for the train, the network and the sensors.

    Spawned children depend only on their index, so the sensors' stream (added third) leaves
    the train's and the network's draws as they were.
    """
    return tuple(np.random.default_rng(ss) for ss in np.random.SeedSequence(seed).spawn(3))


def horizon_for(scenario: Scenario, reference) -> float:
    """Run length: the reference's duration, or ``simulation.duration_s`` if given."""
    duration = scenario.simulation.duration_s
    return float(reference.duration_s if duration is None else duration)


def memory_limit_bytes() -> float:
    """MEMORY_LIMIT_GIB, or HSTRAIN_MEMORY_GIB if that is set to a positive number."""
    text = os.environ.get("HSTRAIN_MEMORY_GIB", "")
    try:
        gib = float(text) if text else MEMORY_LIMIT_GIB
    except ValueError:
        raise HstrainError(f"HSTRAIN_MEMORY_GIB: expected a number of GiB, got {text!r}") from None
    if not gib > 0:
        raise HstrainError(f"HSTRAIN_MEMORY_GIB: must be > 0, got {text!r}")
    return gib * 2**30


def loops_that_fit(
    horizon_s: float, T_ms: int, bytes_per_sample_loop: float = BYTES_PER_SAMPLE_LOOP
) -> int:
    """How many loops a run of ``horizon_s`` at sampling period T fits in the memory limit."""
    n_samples = horizon_s * 1000.0 / T_ms + 1
    free = memory_limit_bytes() - horizon_s * 1000.0 * BYTES_PER_MS
    return max(0, int(free // (n_samples * bytes_per_sample_loop)))


def check_memory(
    horizon_s: float,
    T_ms: int,
    batch: int,
    bytes_per_sample_loop: float = BYTES_PER_SAMPLE_LOOP,
) -> None:
    """Refuse, before allocating, a horizon x batch whose arrays would exceed the limit."""
    if batch <= loops_that_fit(horizon_s, T_ms, bytes_per_sample_loop):
        return
    n_samples = horizon_s * 1000.0 / T_ms + 1
    need = horizon_s * 1000.0 * BYTES_PER_MS + n_samples * batch * bytes_per_sample_loop
    raise HstrainError(
        f"a {horizon_s:g} s horizon x {batch} loop(s) needs about {need / 2**30:.3g} GiB, "
        f"above the {memory_limit_bytes() / 2**30:g} GiB limit (HSTRAIN_MEMORY_GIB); shorten "
        "the horizon (--duration, simulation.duration_s, tune.duration_s) or run fewer loops "
        "(--swarm)"
    )


def build_experiment(scenario: Scenario, seed: int | None = None, batch: int = 1) -> Experiment:
    """Draw the train, the network and the sensor noise for ``seed`` (default: the
    scenario's), after checking that ``batch`` loops over the horizon fit in memory."""
    seed = scenario.seed if seed is None else seed
    if seed < 0:
        raise HstrainError(f"--seed: must be an integer >= 0, got {seed}")
    train_rng, network_rng, sensor_rng = seed_streams(seed)
    train = realise_train(scenario.train, train_rng)
    sc = scenario
    reference = reference_for(sc.reference, train, sc.train.initial_speed_kmh, sc.actuator)
    horizon = horizon_for(scenario, reference)
    T_ms = scenario.network.sampling_period_ms
    check_memory(horizon, T_ms, batch)
    n_samples = int(np.floor(horizon * 1000.0 / T_ms)) + 1
    x0, v0 = initial_state(train, scenario.train.initial_speed_kmh)
    return Experiment(
        scenario=scenario,
        seed=seed,
        train=train,
        plant=build_plant(
            train,
            scenario.line,
            model=scenario.train.model,
            couplers=scenario.couplers,
            environment=scenario.environment,
            adhesion=scenario.adhesion,
        ),
        reference=reference,
        network=realise_network(scenario.network, n_samples, network_rng),
        horizon_s=horizon,
        x0_m=x0,
        v0_mps=v0,
        sensors=realise_sensors(scenario.sensors, n_samples, x0, sensor_rng),
    )


def delay_book(exp: Experiment, predictor: str | None = None) -> DelayBook:
    """The ATO's delay view with ``predictor`` (default the scenario's) on ``exp``, every command
    predicted (model.md §5); made once per experiment and predictor."""
    name = exp.network.params.predictor if predictor is None else predictor
    books = exp.derived.delay_books
    if name not in books:
        book = DelayBook(exp.network, name)
        book.predict_all(exp.reference)
        books[name] = book
    return books[name]


def computation_table(exp: Experiment) -> ComputationTable:
    """Each ATO computation's sample, timing and reference (``ComputationTable``); made once per
    experiment."""
    if exp.derived.computations is None:
        net = exp.network
        k = net.cmd_sample.astype(np.int64)
        previous = np.concatenate([k[:1], k[:-1]])
        t_s = net.cmd_compute_ms / 1000.0
        x_ref, v_ref, a_ref = (np.broadcast_to(a, t_s.shape) for a in exp.reference.at(t_s))
        exp.derived.computations = ComputationTable(
            sample=k,
            previous=previous,
            t_s=t_s,
            sample_dt_s=(net.sample_ms[k] - net.sample_ms[previous]) / 1000.0,
            since_last_s=np.diff(t_s, prepend=t_s[:1]),
            tau_sc_s=net.cmd_tau_sc_ms / 1000.0,
            x_ref_m=np.array(x_ref, dtype=float),
            v_ref_mps=np.array(v_ref, dtype=float),
            a_ref_mps2=np.array(a_ref, dtype=float),
        )
    return exp.derived.computations


def prepare(exp: Experiment) -> Experiment:
    """``exp`` with the tables every run of the scenario's predictor reads already made, so that
    the worker processes it is sent to (pickled with them) do not each make them again."""
    delay_book(exp)
    computation_table(exp)
    return exp

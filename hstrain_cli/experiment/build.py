"""Scenario -> built objects: the drawn train, the plant, the reference and the network.

A run is a pure function of (scenario, parameters, seed, method); every draw comes from
generators spawned from the seed, one stream per room, so that adding a draw in one room never
shifts another's.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from hstrain_cli.errors import HstrainError
from hstrain_cli.network.mvb import NetworkRealisation, realise_network
from hstrain_cli.plant.sensors import SensorRealisation, realise_sensors
from hstrain_cli.plant.train import Plant, Train, build_plant, realise_train
from hstrain_cli.reference import initial_state, reference_for
from hstrain_cli.scenario import Scenario

__all__ = ["Experiment", "build_experiment", "check_memory", "memory_limit_bytes", "seed_streams"]

MEMORY_LIMIT_GIB = 4.0
"""Default ceiling of a run's estimated memory; the environment variable HSTRAIN_MEMORY_GIB
sets another."""
BYTES_PER_MS = 100
"""Per millisecond of horizon: coupler grid and network event times (measured: about 70)."""
BYTES_PER_SAMPLE_LOOP = 400
"""Per control sample and loop: recorded series and the timeseries table (measured: about 60
in the engine, the rest for timeseries.csv)."""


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
    derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    """Tables computed from the fields above on first use and shared by every run of this
    experiment: the ATO's delay view per predictor (``engine.delay_books``)."""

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


def check_memory(horizon_s: float, T_ms: int, batch: int) -> None:
    """Refuse, before allocating, a horizon x batch whose arrays would exceed the limit."""
    n_samples = horizon_s * 1000.0 / T_ms + 1
    need = horizon_s * 1000.0 * BYTES_PER_MS + n_samples * batch * BYTES_PER_SAMPLE_LOOP
    limit = memory_limit_bytes()
    if need > limit:
        raise HstrainError(
            f"a {horizon_s:g} s horizon x {batch} loop(s) needs about {need / 2**30:.3g} GiB, "
            f"above the {limit / 2**30:g} GiB limit (HSTRAIN_MEMORY_GIB); shorten the horizon "
            "(--duration, simulation.duration_s, tune.duration_s) or run fewer loops (--swarm)"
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
        plant=build_plant(train, scenario.line),
        reference=reference,
        network=realise_network(scenario.network, n_samples, network_rng),
        horizon_s=horizon,
        x0_m=x0,
        v0_mps=v0,
        sensors=realise_sensors(scenario.sensors, n_samples, x0, sensor_rng),
    )

"""The batch closed-loop engine: B loops over one train, line and network realisation.

Events run in true time at 1 ms resolution: the actuator switching to a newly applied command,
the command reaching the traction/brake lag after the dead time (only with actuator dynamics),
the sensor sampling, and the ATO computing a command from its newest sample (model.md §3, §4).
Between events the plant is integrated with RK4 under the held command (or the lag's exact
response to it), so integration splits exactly at the switching instants. Every array has the
batch axis first. Everything between two ATO computations (the plant side) runs in one call of
a numba kernel (``experiment.kernel``); ``run_batch(..., compiled=False)`` runs it, and every
controller with a ``compiled`` switch, with the NumPy references instead (docs/performance.md).
The only Python loops are over computations and over method groups (each group vectorised over
its loops); the ATO's view of the delays depends on the network alone and is tabulated once per
experiment (``DelayBook.predict_all``, ``computation_table``, kept in ``Experiment.derived``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from hstrain_cli.control.base import ActuatorLimit, Observation, ReferenceLike
from hstrain_cli.control.compensation import application_time
from hstrain_cli.control.registry import get_method
from hstrain_cli.experiment import kernel
from hstrain_cli.experiment.build import Experiment
from hstrain_cli.experiment.kernel import APPLY, COMPUTE, ENGAGE, SAMPLE
from hstrain_cli.experiment.result import SimulationResult
from hstrain_cli.network.mvb import NetworkRealisation, applied_command_schedule
from hstrain_cli.network.predictor import PREDICTORS, make_predictor
from hstrain_cli.numpy_loops import LOOPS
from hstrain_cli.plant.actuator import actuate, deliver
from hstrain_cli.plant.kernel import coupler_arrays, plant_settings, table_arrays
from hstrain_cli.plant.train import HALF_MS_S, MAX_STEP_MS, rk4_step
from hstrain_cli.units import KMH_PER_MPS, G

__all__ = ["DelayBook", "LoopGroup", "prepare", "run_batch"]

PENDING_MAX = 6
"""Commands in flight the ATO keeps track of for compensation."""
HALF_AND_FULL = np.array([[0.5], [1.0]])
"""The RK4 stage offsets, as shares of a step, at which the lag's force is read."""


@dataclass(frozen=True)
class LoopGroup:
    """Loops of one method: one parameter set per loop, a label for logs and tables.

    ``predictor`` names the forward-delay predictor its ATO uses (``PREDICTORS``, model.md §5);
    None: the scenario's ``[network] predictor``. Groups of one batch may use different
    predictors on the same realisation (common random numbers).
    """

    method: str
    params: tuple
    label: str
    compensation: bool = False
    predictor: str | None = None

    def __post_init__(self) -> None:
        if self.predictor is not None and self.predictor not in PREDICTORS:
            raise ValueError(
                f"unknown predictor {self.predictor!r}; allowed: {', '.join(PREDICTORS)}"
            )

    @property
    def size(self) -> int:
        """Number of loops."""
        return len(self.params)


@dataclass
class LoopState:
    """Plant state and bookkeeping of the whole batch, (B,) arrays updated in place."""

    x: np.ndarray
    v: np.ndarray
    u_applied: np.ndarray
    frozen: np.ndarray
    u_delivered: np.ndarray
    """Force at the wheels: the lag's state with actuator dynamics, else u_applied."""
    u_engaged: np.ndarray
    """The lag's input: the applied command of dead_time_ms ago (with actuator dynamics)."""
    awaiting: np.ndarray
    """(J, B): the force each command applied, for the lag to take up after the dead time
    (with actuator dynamics; (0, B) without): 5 MB for B = 80 on the full crh3 horizon."""
    segment: np.ndarray
    """Position-table segment of each loop's last RK4 step: where the compiled RK4 step looks
    first (``plant.kernel.segment_of``); any value is correct, the NumPy engine ignores it."""

    @classmethod
    def initial(cls, exp: Experiment, batch: int) -> LoopState:
        """Every loop at the scenario's start, at rest force."""
        commands = exp.network.cmd_compute_ms.size if exp.scenario.actuator.dynamic else 0
        return cls(
            np.full(batch, exp.x0_m),
            np.full(batch, exp.v0_mps),
            np.zeros(batch),
            np.zeros(batch, dtype=bool),
            np.zeros(batch),
            np.zeros(batch),
            np.zeros((commands, batch)),
            np.zeros(batch, dtype=np.int64),
        )

    def freeze(self, rows: np.ndarray) -> None:
        """Stop integrating ``rows`` (diverged, or at the end of the line)."""
        self.frozen |= rows


def coupler_grid(exp: Experiment, horizon_ms: int) -> np.ndarray:
    """f_l on a 0.5 ms grid over the run: RK4 stages fall on half milliseconds (model.md §2)."""
    return exp.plant.coupler(np.arange(2 * horizon_ms + 3) * HALF_MS_S)


def integrate(exp: Experiment, state: LoopState, t0_ms: int, t1_ms: int, fl: np.ndarray) -> None:
    """Advance every non-frozen loop from t0 to t1 with RK4 steps of at most 64 ms.

    With actuator dynamics the force at the wheels follows the lag's closed-form response
    (``deliver``) to the engaged command: RK4 reads it at each stage time, as it reads f_l(t),
    and the lag's state is advanced exactly (model.md §4).
    """
    x, v, u = state.x, state.v, state.u_delivered
    dynamic = exp.scenario.actuator.dynamic
    steps = -(-(t1_ms - t0_ms) // MAX_STEP_MS)
    span = t1_ms - t0_ms
    for n in range(steps):
        lo = t0_ms + span * n / steps
        hi = t0_ms + span * (n + 1) / steps
        f_l = (fl[round(2 * lo)], fl[round(lo + hi)], fl[round(2 * hi)])
        h_s = (hi - lo) / 1000.0
        if dynamic:
            params, target = exp.scenario.actuator, state.u_engaged
            mid, u_end = deliver(np.stack([u, u]), target, HALF_AND_FULL * h_s, params)
            x, v, u = *rk4_step(exp.plant, x, v, (u, mid, u_end), f_l, h_s), u_end
        else:
            x, v = rk4_step(exp.plant, x, v, state.u_applied, f_l, h_s)
    keep = state.frozen
    state.x[:] = np.where(keep, state.x, x)
    state.v[:] = np.where(keep, state.v, v)
    state.u_delivered[:] = np.where(keep, state.u_delivered, u)


def event_order(exp: Experiment) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All events up to the last sample, sorted by time, then APPLY < ENGAGE < SAMPLE < COMPUTE.

    With actuator dynamics, each applied command engages the lag ``dead_time_ms`` later.
    """
    net = exp.network
    switch_ms, switch_cmd = applied_command_schedule(net)
    engage = exp.scenario.actuator.dynamic
    engage_ms = switch_ms + exp.scenario.actuator.dead_time_ms if engage else switch_ms[:0]
    times = np.concatenate([switch_ms, engage_ms, net.sample_ms, net.cmd_compute_ms])
    kinds = np.concatenate(
        [
            np.full(switch_ms.size, APPLY),
            np.full(engage_ms.size, ENGAGE),
            np.full(net.sample_ms.size, SAMPLE),
            np.full(net.cmd_compute_ms.size, COMPUTE),
        ]
    )
    index = np.concatenate(
        [
            switch_cmd,
            switch_cmd[: engage_ms.size],
            np.arange(net.sample_ms.size),
            np.arange(net.cmd_compute_ms.size),
        ]
    )
    order = np.lexsort((kinds, times))
    order = order[times[order] <= net.sample_ms[-1]]
    return times[order], kinds[order], index[order]


class DelayBook:
    """The ATO's view of forward delays: one predictor fed causally (model.md §5).

    The predictor learns each command's clock-corrected delay and send time (ATO clock) at
    the first computation a feedback packet reported it to (``cmd_tau_ca_known_at``), and
    predicts command j's delay at computation j, having learned only what was reported by
    then. Since that depends on the network alone, the engine runs every computation's
    prediction before the run (``predict_all``); ``predict_for`` and ``commands_in_flight``
    are the step-by-step reference. ``predictor`` defaults to the realisation's
    ``params.predictor``.
    """

    def __init__(self, net: NetworkRealisation, predictor: str | None = None):
        self.net = net
        self.predictor = make_predictor(
            net.params.predictor if predictor is None else predictor, net
        )
        known = net.cmd_tau_ca_known_at
        self.feed_order = np.argsort(known, kind="stable")
        self.feed_at = known[self.feed_order]
        self.cursor = 0
        self.pred_s = np.full(net.cmd_compute_ms.size, np.nan)
        self.known = np.zeros(net.cmd_compute_ms.size, dtype=bool)
        self.in_flight: InFlightTable | None = None
        """Set by ``predict_all``."""
        self.reference_ahead: list[tuple[float, float, float]] | None = None
        """(x_d, v_d, a_d) at each command's predicted application time (``predict_all``)."""

    def predict_for(self, j: int) -> float:
        """Feed every delay known by computation j, then predict command j's delay, s."""
        net = self.net
        while self.cursor < self.feed_at.size and self.feed_at[self.cursor] <= j:
            jj = self.feed_order[self.cursor]
            measured = net.cmd_tau_ca_meas_ms[jj]
            if np.isfinite(measured):
                self.predictor.update(net.cmd_ato_clock_ms[jj] / 1000.0, measured / 1000.0)
                self.known[jj] = True
            self.cursor += 1
        self.pred_s[j] = self.predictor.predict(j, net.cmd_ato_clock_ms[j] / 1000.0)
        return self.pred_s[j]

    def predict_all(self, reference: ReferenceLike) -> None:
        """Predict every command in order, then tabulate what is in flight at each
        computation (``in_flight``, an InFlightTable) and where the reference stands at each
        command's predicted application time (``reference_ahead``). The tables are read-only:
        every later run on the experiment shares them."""
        for j in range(self.pred_s.size):
            self.predict_for(j)
        self.in_flight = in_flight_table(self)
        ahead = reference.at(application_time(self.net.cmd_compute_ms / 1000.0, self.pred_s))
        self.reference_ahead = list(
            zip(*(np.broadcast_to(a, self.pred_s.shape).tolist() for a in ahead))
        )
        flight = self.in_flight
        for table in (self.pred_s, self.known, flight.index, flight.at_s, flight.count):
            table.flags.writeable = False

    def expected_apply_s(self, jj: np.ndarray) -> np.ndarray:
        """When the ATO expects commands jj to apply: measured delay if known, else predicted."""
        net = self.net
        delay = np.where(self.known[jj], net.cmd_tau_ca_meas_ms[jj] / 1000.0, self.pred_s[jj])
        return net.cmd_compute_ms[jj] / 1000.0 + delay


def commands_in_flight(delays: DelayBook, j: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Commands sent before computation j that the ATO expects to apply after sample k, and
    when (s after the sample instant), in the order it expects them (model.md §5).

    Without ``ack_applied_command`` every sent command is assumed to arrive. With it, sample
    k's report of the command the actuator holds rules out that command and every earlier one:
    they applied at or before the sample, or never will (the held index only increases).
    """
    net = delays.net
    first = max(0, j - PENDING_MAX)
    if net.params.ack_applied_command:
        first = max(first, int(net.sample_held_cmd[k]) + 1)
    expected = delays.expected_apply_s(np.arange(first, j)) - net.sample_ms[k] / 1000.0
    pending = np.flatnonzero(expected > 0)
    order = pending[np.argsort(expected[pending], kind="stable")]
    return first + order, expected[order]


@dataclass(frozen=True)
class InFlightTable:
    """:func:`commands_in_flight` of every computation j (for its sample ``cmd_sample[j]``):
    row j holds ``count[j]`` commands, padded to PENDING_MAX."""

    index: np.ndarray
    at_s: np.ndarray
    count: np.ndarray

    def row(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Computation j's commands in flight and their times from the sample instant, s."""
        n = self.count[j]
        return self.index[j, :n], self.at_s[j, :n]


def in_flight_table(delays: DelayBook) -> InFlightTable:
    """The InFlightTable of a book that has predicted every command (``predict_all``).

    The same operations as :func:`commands_in_flight`, for all computations at once: what the
    ATO knows at computation j is the delays reported by then (``cmd_tau_ca_known_at <= j``).
    """
    net = delays.net
    j = np.arange(net.cmd_compute_ms.size)[:, None]
    k = net.cmd_sample
    first = np.maximum(0, j - PENDING_MAX)
    if net.params.ack_applied_command:
        first = np.maximum(first, net.sample_held_cmd[k][:, None].astype(int) + 1)
    jj = j - PENDING_MAX + np.arange(PENDING_MAX)
    valid = jj >= first
    jj = np.maximum(jj, 0)
    measured = net.cmd_tau_ca_meas_ms[jj]
    known = (net.cmd_tau_ca_known_at[jj] <= j) & np.isfinite(measured)
    delay = np.where(known, measured / 1000.0, delays.pred_s[jj])
    expected = net.cmd_compute_ms[jj] / 1000.0 + delay - (net.sample_ms[k] / 1000.0)[:, None]
    pending = valid & (expected > 0)
    order = np.lexsort((expected, ~pending), axis=-1)
    return InFlightTable(
        np.take_along_axis(jj, order, axis=-1),
        np.take_along_axis(expected, order, axis=-1),
        pending.sum(axis=-1),
    )


def delay_books(exp: Experiment, groups: Sequence[LoopGroup]) -> list[DelayBook]:
    """Each group's DelayBook (``delay_book``); groups naming the same predictor share one."""
    default = exp.network.params.predictor
    return [delay_book(exp, default if g.predictor is None else g.predictor) for g in groups]


def delay_book(exp: Experiment, predictor: str) -> DelayBook:
    """The DelayBook of ``predictor`` on ``exp``, having predicted every command. The ATO's
    delay view depends on the network alone, so it is fixed before the run starts, and kept
    with the experiment for its next runs (a tune runs every batch on the same experiments)."""
    books = exp.derived.setdefault("delay_books", {})
    if predictor not in books:
        book = DelayBook(exp.network, predictor)
        book.predict_all(exp.reference)
        books[predictor] = book
    return books[predictor]


def prepare(exp: Experiment) -> Experiment:
    """``exp`` with the tables every run of the scenario's predictor uses already made (the
    delay view, ``computation_table``), so that the worker processes it is sent to (pickled
    with them, a few ms) do not each make them again (about 50 ms)."""
    delay_book(exp, exp.network.params.predictor)
    computation_table(exp)
    return exp


def build_groups(exp: Experiment, groups: Sequence[LoopGroup], compiled: bool = True):
    """Controllers and their row slices in the batch; ``compiled = False`` sets the
    ``compiled`` switch of every controller that has one (its NumPy reference step)."""
    built, start = [], 0
    for g in groups:
        controller = get_method(g.method).make_controller(g.params, g.compensation)
        if not compiled and hasattr(controller, "compiled"):
            controller.compiled = False
        built.append((controller, slice(start, start + g.size)))
        start += g.size
    return built, start


def run_batch(
    exp: Experiment,
    groups: Sequence[LoopGroup],
    progress: Callable[[float], None] | None = None,
    *,
    compiled: bool = True,
) -> SimulationResult:
    """Simulate every loop of ``groups`` on ``exp``; returns the per-sample time series.

    A loop whose state turns non-finite or whose speed error exceeds
    ``simulation.divergence_speed_error_kmh`` is frozen and flagged; one that reaches the end
    of the line is frozen and noted; the run stops when every loop is frozen. Floating-point
    overflow in a diverging loop is expected and not warned about. ``compiled = False`` runs
    the NumPy references instead of the numba kernels: the plant side's and every controller's
    that has a ``compiled`` switch (docs/performance.md).
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return run_events(exp, groups, progress, compiled)


class PlantSide:
    """Everything between two ATO computations: integration, APPLY, ENGAGE and SAMPLE events.

    ``advance(e)`` runs events from position ``e`` up to the next COMPUTE and returns its
    position (the number of events once the run is over); ``compiled`` picks the numba kernel
    (``experiment.kernel.advance``) or the NumPy reference it is tested against.
    """

    def __init__(
        self,
        exp: Experiment,
        groups: Sequence[LoopGroup],
        rec: SimulationResult,
        U: np.ndarray,
        compiled: bool,
    ):
        net = exp.network
        self.exp, self.rec, self.U = exp, rec, U
        self.state = st = LoopState.initial(exp, U.shape[1])
        self.events = event_order(exp)
        self.t_samples_s = net.sample_ms / 1000.0
        self.x_ref_m, self.v_ref_mps, _ = exp.reference.at(self.t_samples_s)
        self.bound_mps = divergence_bounds_mps(exp, groups)
        self.t_cur_ms, self.last_k, self.stopped_at = 0, -1, None
        if compiled:
            self.advance = self.advance_compiled
            self.kernel_args = (
                self.events,
                (st.x, st.v, st.u_applied, st.u_delivered, st.u_engaged, st.frozen, st.segment),
                U,
                st.awaiting,
                (
                    self.t_samples_s,
                    self.v_ref_mps,
                    self.bound_mps,
                    float(exp.scenario.line.length_m),
                ),
                (rec.x_m, rec.v_mps, rec.u_applied_nkn, rec.u_delivered_nkn),
                (rec.diverged, rec.diverged_at_s, rec.end_of_line, rec.end_of_line_at_s),
                (
                    coupler_arrays(exp.plant),
                    plant_settings(exp.plant, exp.scenario.actuator),
                    table_arrays(exp.plant),
                    LOOPS,
                ),
            )
        else:
            self.advance = self.advance_reference
            self.fl = coupler_grid(exp, int(net.sample_ms[-1]) + MAX_STEP_MS)

    @property
    def n_events(self) -> int:
        """Number of events of the run."""
        return self.events[0].size

    def advance_compiled(self, e: int) -> int:
        """``advance`` in one call of the numba kernel (which computes f_l itself)."""
        e, self.t_cur_ms, k, stopped = kernel.advance(e, self.t_cur_ms, *self.kernel_args)
        self.last_k = max(self.last_k, k)
        if stopped:
            self.stopped_at = k
        return e

    def advance_reference(self, e: int) -> int:
        """``advance`` with numpy, one event at a time (the reference of the kernel)."""
        exp, state = self.exp, self.state
        times, kinds, index = self.events
        train = exp.train
        weight_kn = train.nominal_mass_kg * G / 1000.0
        for at in range(e, times.size):
            t_ms, kind, i = int(times[at]), kinds[at], int(index[at])
            if kind == COMPUTE:
                return at
            if t_ms > self.t_cur_ms:
                integrate(exp, state, self.t_cur_ms, t_ms, self.fl)
                self.t_cur_ms = t_ms
            if kind == APPLY:
                force = actuate(
                    self.U[i], state.v, exp.scenario.actuator, train.nominal_mass_kg, weight_kn
                )
                state.u_applied[:] = np.where(state.frozen, 0.0, force)
                target = state.awaiting[i] if exp.scenario.actuator.dynamic else state.u_delivered
                target[:] = state.u_applied
            elif kind == ENGAGE:
                state.u_engaged[:] = state.awaiting[i]
            else:
                record_sample(
                    self.rec,
                    state,
                    i,
                    self.t_samples_s[i],
                    self.v_ref_mps[i],
                    self.bound_mps,
                    exp.scenario.line.length_m,
                )
                self.last_k = i
                if state.frozen.all():
                    self.stopped_at = i
                    return times.size
        return times.size


def run_events(
    exp: Experiment, groups: Sequence[LoopGroup], progress, compiled: bool
) -> SimulationResult:
    """The event loop of run_batch: the plant side up to each ATO computation, then the
    computation."""
    net, plant = exp.network, exp.plant
    controllers, B = build_groups(exp, groups, compiled)
    N, J = exp.n_samples, net.cmd_compute_ms.size
    computations = computation_table(exp)
    rec = SimulationResult.empty(groups, exp, B, N)
    U = np.zeros((J, B))
    side = PlantSide(exp, groups, rec, U, compiled)
    books = delay_books(exp, groups)
    limit = nominal_actuator(exp)
    index, n_events = side.events[2], side.n_events
    report_every, next_report = max(1, n_events // 100), 0
    e = side.advance(0)
    while e < n_events:
        i = int(index[e])
        U[i] = compute_command(exp, controllers, books, rec, U, i, computations[i], limit)
        bad = ~np.isfinite(U[i])
        if bad.any():
            rec.mark_diverged(bad & ~side.state.frozen, side.t_samples_s[net.cmd_sample[i]])
            side.state.freeze(bad)
            U[i] = np.where(bad, 0.0, U[i])
        if progress is not None and e >= next_report:
            progress(e / n_events)
            next_report = e + report_every
        e = side.advance(e + 1)
    rec.x_ref_m[:], rec.v_ref_mps[:] = side.x_ref_m, side.v_ref_mps
    f_l = plant.coupler(2 * net.sample_ms * HALF_MS_S)  # the instants as RK4 read them
    rec.f_true_nkn[:] = plant.total_resistance(rec.x_m, rec.v_mps, f_l)
    return rec.finish(side.last_k + 1, side.stopped_at)


def divergence_bounds_mps(exp: Experiment, groups: Sequence[LoopGroup]) -> np.ndarray:
    """Speed-error bound per loop, m/s; none for a loop that tracks no reference (coast)."""
    bound = exp.scenario.simulation.divergence_speed_error_kmh / KMH_PER_MPS
    return np.array(
        [
            bound if get_method(g.method).tracks_reference else np.inf
            for g in groups
            for _ in range(g.size)
        ]
    )


def record_sample(
    rec: SimulationResult, state: LoopState, k: int, t: float, v_ref: float, bound_mps, line_end
):
    """Sensor sample k: store the true state, check divergence and the end of the line."""
    rec.x_m[:, k], rec.v_mps[:, k] = state.x, state.v
    rec.u_applied_nkn[:, k] = state.u_applied
    rec.u_delivered_nkn[:, k] = state.u_delivered
    fresh = ~state.frozen
    diverged = fresh & ~(
        np.isfinite(state.x) & np.isfinite(state.v) & (np.abs(v_ref - state.v) <= bound_mps)
    )
    if diverged.any():
        rec.mark_diverged(diverged, t)
        state.freeze(diverged)
    at_end = ~state.frozen & (state.x >= line_end)
    if at_end.any():
        rec.mark_end_of_line(at_end, t)
        state.freeze(at_end)


def nominal_actuator(exp: Experiment) -> ActuatorLimit:
    """The actuator as the ATO knows it: model.md §4 envelope with the nominal mass (the
    kernel's ``actuate``, which equals ``plant.actuator.actuate`` bit for bit)."""
    return ActuatorLimit(plant_settings(exp.plant, exp.scenario.actuator))


def delay_view(delays: DelayBook, U: np.ndarray, j: int):
    """Command j's predicted delay (s), the commands in flight at computation j
    (:func:`commands_in_flight`): their times from the sample instant (s, increasing) and their
    values (B, m), and the reference at the command's predicted application time."""
    index, expected = delays.in_flight.row(j)
    return delays.pred_s[j], expected, U[index].T, delays.reference_ahead[j]


def computation_table(exp: Experiment) -> list[tuple]:
    """Per ATO computation j, what its Observation needs from the network and the reference:
    (k, k_prev, t_s, sample_dt_s, tau_sc_s, (x_d, v_d, a_d) at t_s), k the sample it uses and
    k_prev the one before (k itself at j = 0). Kept with the experiment for its next runs."""
    if "computations" not in exp.derived:
        net = exp.network
        k = net.cmd_sample.astype(int)
        k_prev = np.concatenate([k[:1], k[:-1]])
        t_s = net.cmd_compute_ms / 1000.0
        ref_now = zip(*(np.broadcast_to(a, t_s.shape).tolist() for a in exp.reference.at(t_s)))
        exp.derived["computations"] = list(
            zip(
                k.tolist(),
                k_prev.tolist(),
                t_s.tolist(),
                ((net.sample_ms[k] - net.sample_ms[k_prev]) / 1000.0).tolist(),
                (net.cmd_tau_sc_ms / 1000.0).tolist(),
                ref_now,
            )
        )
    return exp.derived["computations"]


def compute_command(
    exp,
    controllers,
    books: Sequence[DelayBook],
    rec: SimulationResult,
    U: np.ndarray,
    j: int,
    computation: tuple,
    actuator_limit: ActuatorLimit,
) -> np.ndarray:
    """ATO computation j (``computation_table``): every group's command for the measurement of
    its newest sample (model.md §2, 3, 5)."""
    net = exp.network
    k, k_prev, t_s, sample_dt_s, tau_sc_s, ref_now = computation
    x_meas, v_meas = exp.sensors.measure(rec.x_m[:, k], rec.v_mps[:, k], k)
    rec.x_meas_m[:, k], rec.v_meas_mps[:, k] = x_meas, v_meas
    u = np.empty(U.shape[1])
    views = {}
    for (controller, rows), book in zip(controllers, books):
        if id(book) not in views:
            views[id(book)] = delay_view(book, U, j)
        tau_pred, pending_at, pending_u, ahead = views[id(book)]
        n = rows.stop - rows.start
        obs = Observation(
            t_s=t_s,
            x_m=rec.x_meas_m[rows, k],
            v_mps=rec.v_meas_mps[rows, k],
            sample_dt_s=sample_dt_s,
            prev_v_mps=rec.v_meas_mps[rows, k_prev],
            u_held_nkn=rec.u_applied_nkn[rows, k],
            tau_sc_s=tau_sc_s,
            tau_ca_pred_s=tau_pred,
            pending_u_nkn=pending_u[rows],
            pending_at_s=pending_at,
            x_ref_m=np.full(n, ref_now[0]),
            v_ref_mps=np.full(n, ref_now[1]),
            a_ref_mps2=np.full(n, ref_now[2]),
            reference=exp.reference,
            eta=exp.train.eta,
            actuator_limit=actuator_limit,
            reference_ahead=ahead,
        )
        u[rows] = controller.step(obs)
        rec.f_hat_nkn[rows, k] = controller.resistance_estimate()
        rec.s[rows, k] = controller.signals().get("s", np.nan)
        rec.tau_ca_pred_ms[rows, k] = 1000.0 * tau_pred
    rec.u_nkn[:, k] = u
    rec.tau_sc_ms[k] = net.cmd_tau_sc_ms[j]
    rec.tau_ca_ms[k] = net.cmd_tau_ca_ms[j]
    return u

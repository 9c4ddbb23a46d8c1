"""The result of one batch run: per-sample time series of every loop, with labels and flags."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from hstrain_cli.units import KMH_PER_MPS

__all__ = ["CARS_COLUMNS", "MEASUREMENT_COLUMNS", "SimulationResult", "TIMESERIES_COLUMNS"]

TIMESERIES_COLUMNS = (
    "method",
    "t_s",
    "x_m",
    "x_ref_m",
    "x_meas_m",
    "v_kmh",
    "v_ref_kmh",
    "v_meas_kmh",
    "u_nkn",
    "u_applied_nkn",
    "u_delivered_nkn",
    "tau_sc_ms",
    "tau_ca_ms",
    "tau_ca_pred_ms",
    "f_true_nkn",
    "f_hat_nkn",
    "s",
    "coupler_force_max_kn",
)
"""timeseries.csv columns, model.md §12."""

CARS_COLUMNS = ("method", "t_s", "car", "x_m", "v_kmh", "coupler_force_kn")
"""cars.csv columns (a train of cars, model.md §12): per sample and car, its front position,
speed and the tension of the coupler behind it (empty for the last car)."""

MEASUREMENT_COLUMNS = ("x_meas_m", "v_meas_kmh", "u_delivered_nkn", "coupler_force_max_kn")
"""Columns added with sensors, actuator dynamics and the train of cars; runs written before them
lack them."""

PER_LOOP_SERIES = (
    "x_m",
    "v_mps",
    "x_meas_m",
    "v_meas_mps",
    "u_nkn",
    "u_applied_nkn",
    "u_delivered_nkn",
    "f_true_nkn",
    "f_hat_nkn",
    "s",
    "tau_ca_pred_ms",
    "coupler_force_max_kn",
    "coupler_force_rms_kn",
    "car_x_m",
    "car_v_mps",
    "car_force_kn",
)
"""The (B, N) (and (B, N, n)) arrays of a SimulationResult."""


def undelivered(network: dict) -> str:
    """Why no command of a realisation reached the actuator: its packets (sensor samples to the
    ATO, commands to the actuator) were lost, or came after newer ones (model.md §3)."""
    lost = sum(network.get(f"{kind}_lost", 0) for kind in ("samples", "commands"))
    late = sum(
        network.get(f"{kind}_{fate}", 0)
        for kind in ("samples", "commands")
        for fate in ("overwritten", "superseded")
    )
    if not late:
        return "every packet was lost: network.packet_loss is too high"
    if not lost:
        return "packets came after newer ones: the network's delays (jitter_ms) are too long"
    return (
        f"{lost} packets were lost (network.packet_loss), {late} came after newer ones "
        "(the delays, jitter_ms)"
    )


@dataclass
class SimulationResult:
    """Time series of B loops over N control samples (arrays (B, N) unless noted), SI units.

    ``u_nkn``, ``f_hat_nkn``, ``s``, ``tau_ca_pred_ms`` and the measurements ``x_meas_m``,
    ``v_meas_mps`` are NaN at samples the ATO never used (overwritten or lost);
    ``u_delivered_nkn`` is the force at the wheels after the actuator dynamics (model.md §4),
    ``u_applied_nkn`` when they are off; ``tau_sc_ms`` and ``tau_ca_ms`` are shared by the batch
    (one network realisation) and have shape (N,); ``tau_ca_pred_ms`` is per loop (B, N), since
    groups may use different predictors (model.md §5). ``uses_prediction`` marks loops whose
    controller used the forward-delay prediction. ``coupler_force_max_kn`` and
    ``coupler_force_rms_kn`` are the largest and the RMS coupler tension over the couplers at
    each sample (0 for a rigid train); ``car_x_m``, ``car_v_mps`` and ``car_force_kn`` (B, N, n)
    every car's state and the tension behind it, for a train of cars whose run recorded them
    (else (B, 0, 0)).
    """

    labels: list[str]
    methods: list[str]
    uses_prediction: np.ndarray
    seed: int
    scenario_name: str
    t_s: np.ndarray
    x_m: np.ndarray
    v_mps: np.ndarray
    x_ref_m: np.ndarray
    v_ref_mps: np.ndarray
    x_meas_m: np.ndarray
    v_meas_mps: np.ndarray
    u_nkn: np.ndarray
    u_applied_nkn: np.ndarray
    u_delivered_nkn: np.ndarray
    f_true_nkn: np.ndarray
    f_hat_nkn: np.ndarray
    s: np.ndarray
    tau_sc_ms: np.ndarray
    tau_ca_ms: np.ndarray
    tau_ca_pred_ms: np.ndarray
    coupler_force_max_kn: np.ndarray
    coupler_force_rms_kn: np.ndarray
    car_x_m: np.ndarray
    car_v_mps: np.ndarray
    car_force_kn: np.ndarray
    diverged: np.ndarray
    diverged_at_s: np.ndarray
    end_of_line: np.ndarray
    end_of_line_at_s: np.ndarray
    nominal_mass_kg: float
    """The mass the ATO knows: forces in N/kN are of its weight (model.md §1)."""
    sampling_period_s: float
    eta: float
    """The nominal acceleration coefficient, (m/s^2)/(N/kN) (model.md §1)."""
    notes: list[str] = field(default_factory=list)
    realised: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    """Problems with the run itself people must see (printed on stderr)."""

    @classmethod
    def empty(cls, groups, exp, B: int, N: int, cars: int = 0) -> SimulationResult:
        """NaN-filled arrays for B loops and N samples (and ``cars`` cars recorded one by
        one)."""
        labels = [g.label for g in groups for _ in range(g.size)]
        methods = [g.method for g in groups for _ in range(g.size)]
        uses = np.array([g.compensation for g in groups for _ in range(g.size)], dtype=bool)

        def nan(*shape):
            return np.full(shape, np.nan)

        return cls(
            labels=labels,
            methods=methods,
            uses_prediction=uses,
            seed=exp.seed,
            scenario_name=exp.scenario.name,
            t_s=exp.network.sample_ms / 1000.0,
            x_m=nan(B, N),
            v_mps=nan(B, N),
            x_ref_m=nan(N),
            v_ref_mps=nan(N),
            x_meas_m=nan(B, N),
            v_meas_mps=nan(B, N),
            u_nkn=nan(B, N),
            u_applied_nkn=nan(B, N),
            u_delivered_nkn=nan(B, N),
            f_true_nkn=nan(B, N),
            f_hat_nkn=nan(B, N),
            s=nan(B, N),
            tau_sc_ms=nan(N),
            tau_ca_ms=nan(N),
            tau_ca_pred_ms=nan(B, N),
            coupler_force_max_kn=np.zeros((B, N)),
            coupler_force_rms_kn=np.zeros((B, N)),
            car_x_m=nan(B, N if cars else 0, cars),
            car_v_mps=nan(B, N if cars else 0, cars),
            car_force_kn=nan(B, N if cars else 0, cars),
            diverged=np.zeros(B, dtype=bool),
            diverged_at_s=nan(B),
            end_of_line=np.zeros(B, dtype=bool),
            end_of_line_at_s=nan(B),
            nominal_mass_kg=exp.train.nominal_mass_kg,
            sampling_period_s=exp.scenario.network.sampling_period_ms / 1000.0,
            eta=exp.train.eta,
            realised={"train": exp.train.as_dict(), "network": exp.network.summary()},
        )

    @property
    def batch(self) -> int:
        """Number of loops B."""
        return len(self.labels)

    def finish(self, n_recorded: int, stopped_at: int | None) -> SimulationResult:
        """Cut the arrays to the recorded samples and write the notes people should read."""
        for name in PER_LOOP_SERIES:
            setattr(self, name, getattr(self, name)[:, :n_recorded])  # (B, 0, 0) stays
        self.tau_ca_pred_ms[~self.uses_prediction] = np.nan  # only a compensating loop predicts
        for name in ("t_s", "x_ref_m", "v_ref_mps", "tau_sc_ms", "tau_ca_ms"):
            setattr(self, name, getattr(self, name)[:n_recorded])
        for b in np.flatnonzero(self.diverged):
            self.notes.append(
                f"{self.labels[b]} (loop {b}) diverged at t = {self.diverged_at_s[b]:.2f} s "
                "and was frozen"
            )
        for b in np.flatnonzero(self.end_of_line):
            self.notes.append(
                f"{self.labels[b]} (loop {b}) reached the end of the line "
                f"at t = {self.end_of_line_at_s[b]:.2f} s"
            )
        if stopped_at is not None:
            self.notes.append(f"every loop stopped; the run ended at t = {self.t_s[-1]:.2f} s")
        network = self.realised.get("network", {})
        if network.get("commands_delivered", 1) == 0:
            self.warnings.append(
                f"no command reached the actuator ({undelivered(network)}): every loop ran "
                "uncontrolled; table4.csv shows commands_delivered = 0"
            )
        return self

    def to_frame(self) -> pd.DataFrame:
        """Long table, one row per loop and control sample, model.md §12 columns and units."""
        frames = []
        n = self.t_s.size
        for b, label in enumerate(self.labels):
            pred = self.tau_ca_pred_ms[b] if self.uses_prediction[b] else np.full(n, np.nan)
            frames.append(
                pd.DataFrame(
                    {
                        "method": [label] * n,
                        "t_s": self.t_s,
                        "x_m": self.x_m[b],
                        "x_ref_m": self.x_ref_m,
                        "x_meas_m": self.x_meas_m[b],
                        "v_kmh": self.v_mps[b] * KMH_PER_MPS,
                        "v_ref_kmh": self.v_ref_mps * KMH_PER_MPS,
                        "v_meas_kmh": self.v_meas_mps[b] * KMH_PER_MPS,
                        "u_nkn": self.u_nkn[b],
                        "u_applied_nkn": self.u_applied_nkn[b],
                        "u_delivered_nkn": self.u_delivered_nkn[b],
                        "tau_sc_ms": self.tau_sc_ms,
                        "tau_ca_ms": self.tau_ca_ms,
                        "tau_ca_pred_ms": pred,
                        "f_true_nkn": self.f_true_nkn[b],
                        "f_hat_nkn": self.f_hat_nkn[b],
                        "s": self.s[b],
                        "coupler_force_max_kn": self.coupler_force_max_kn[b],
                    }
                )
            )
        return pd.concat(frames, ignore_index=True)

    def cars_frame(self) -> pd.DataFrame | None:
        """Long table of every car of a train of cars, one row per loop, sample and car
        (CARS_COLUMNS; model.md §12); None if the run recorded no cars."""
        B, N, n = self.car_x_m.shape
        if N == 0:
            return None
        car = np.arange(1, n + 1)
        return pd.DataFrame(
            {
                "method": np.repeat(self.labels, N * n),
                "t_s": np.tile(np.repeat(self.t_s, n), B),
                "car": np.tile(car, B * N),
                "x_m": self.car_x_m.ravel(),
                "v_kmh": self.car_v_mps.ravel() * KMH_PER_MPS,
                "coupler_force_kn": self.car_force_kn.ravel(),
            }
        )

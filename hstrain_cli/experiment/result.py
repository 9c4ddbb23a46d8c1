"""The result of one batch run: per-sample time series of every loop, with labels and flags."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from hstrain_cli.units import KMH_PER_MPS

__all__ = ["MEASUREMENT_COLUMNS", "SimulationResult", "TIMESERIES_COLUMNS"]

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
)
"""timeseries.csv columns, model.md §12."""

MEASUREMENT_COLUMNS = ("x_meas_m", "v_meas_kmh", "u_delivered_nkn")
"""Columns added with sensors and actuator dynamics; runs written before them lack them."""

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
)
"""The (B, N) arrays of a SimulationResult."""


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
    controller used the forward-delay prediction.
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
    diverged: np.ndarray
    diverged_at_s: np.ndarray
    end_of_line: np.ndarray
    end_of_line_at_s: np.ndarray
    notes: list[str] = field(default_factory=list)
    realised: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    """Problems with the run itself people must see (printed on stderr)."""

    @classmethod
    def empty(cls, groups, exp, B: int, N: int) -> SimulationResult:
        """NaN-filled arrays for B loops and N samples."""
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
            diverged=np.zeros(B, dtype=bool),
            diverged_at_s=nan(B),
            end_of_line=np.zeros(B, dtype=bool),
            end_of_line_at_s=nan(B),
            realised={"train": exp.train.as_dict(), "network": exp.network.summary()},
        )

    @property
    def batch(self) -> int:
        """Number of loops B."""
        return len(self.labels)

    def mark_diverged(self, rows: np.ndarray, t_s: float) -> None:
        """Flag newly diverged loops."""
        self.diverged_at_s[rows & ~self.diverged] = t_s
        self.diverged |= rows

    def mark_end_of_line(self, rows: np.ndarray, t_s: float) -> None:
        """Flag loops that reached the end of the line."""
        self.end_of_line_at_s[rows & ~self.end_of_line] = t_s
        self.end_of_line |= rows

    def finish(self, n_recorded: int, stopped_at: int | None) -> SimulationResult:
        """Cut the arrays to the recorded samples and write the notes people should read."""
        for name in PER_LOOP_SERIES:
            setattr(self, name, getattr(self, name)[:, :n_recorded])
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
                    }
                )
            )
        return pd.concat(frames, ignore_index=True)

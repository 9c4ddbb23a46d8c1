"""NumPy oracles of plant/kernel.py and the actuator (model.md §2, §4)."""

from __future__ import annotations

import numpy as np

from hstrain_cli.plant.actuator import ActuatorParams
from hstrain_cli.plant.sensors import SensorRealisation
from hstrain_cli.plant.train import MIN_SWEPT_M, Plant
from hstrain_cli.units import KMH_PER_MPS, G

LAG_PHASES = 6


def davis(v_mps, a, b, c, headwind_kmh=0.0):
    """a + b V + c (V + w)|V + w| with V = 3.6 v in km/h and w the head wind (Eq. 3, Table 1,
    model.md §2), N/kN."""
    V = KMH_PER_MPS * np.asarray(v_mps, dtype=float)
    air = V + headwind_kmh
    return a + b * V + c * air * np.abs(air)


def adhesion_mu(v_mps, condition: str, factor: float):
    """mu(V) of model.md §2: Curtius-Kniffler on a dry rail, the wet curve, or no limit."""
    V = KMH_PER_MPS * np.asarray(v_mps, dtype=float)
    if condition == "dry":
        return factor * (0.161 + 7.5 / (V + 44.0))
    if condition == "wet":
        return factor * (0.0624 + 45.6 / (V + 260.0))
    return np.full_like(V, np.inf)


def car_line_resistance(line, centres_m: np.ndarray) -> np.ndarray:
    """Ramp + curve + tunnel (N/kN) of cars centred at ``centres_m``, straight from the segment
    lists (model.md §2)."""
    w = np.zeros(centres_m.shape)
    for seg in line.gradients:
        w += np.where((centres_m >= seg.start_m) & (centres_m < seg.end_m), seg.value, 0.0)
    for seg in line.curves:
        inside = (centres_m >= seg.start_m) & (centres_m < seg.end_m)
        w += np.where(inside, line.curve_coefficient / seg.value, 0.0)
    for seg in line.tunnels:
        inside = (centres_m >= seg.start_m) & (centres_m < seg.end_m)
        w += np.where(inside, line.tunnel_coefficient * (seg.end_m - seg.start_m), 0.0)
    return w


def adhered(plant: Plant, u, v):
    """The force the rails take, N/kN of the nominal weight: traction up to mu times the weight
    on the motor cars, braking up to mu times the whole weight (model.md §2)."""
    tr = plant.train
    mu = adhesion_mu(v, plant.adhesion.condition, plant.adhesion.factor)
    motored = tr.masses_kg[np.array(tr.motor_cars) - 1].sum() / tr.nominal_mass_kg
    whole = tr.masses_kg.sum() / tr.nominal_mass_kg
    return np.clip(u, -1000.0 * mu * whole, 1000.0 * mu * motored)


def coupler_disturbance(t_s, amplitude_m, period_s, phase, masses_kg):
    """f_l(t) = sum_i (d^2/dt^2 A_i sin(w_i t + phi_i)) (mass behind coupler i) / (W / 1000)."""
    t = np.asarray(t_s, dtype=float)
    behind_kg = np.cumsum(masses_kg[::-1])[::-1][1:]
    weight_kn = masses_kg.sum() * G / 1000.0
    omega = 2.0 * np.pi / period_s
    accel = -amplitude_m * omega**2 * np.sin(omega * t[..., None] + phase)
    return (accel * behind_kg).sum(axis=-1) / weight_kn


def plant_coupler(plant: Plant, t_s):
    """The plant's coupler disturbance at t_s."""
    tr = plant.train
    return coupler_disturbance(
        t_s, tr.coupler_amplitude_m, tr.coupler_period_s, tr.coupler_phase, tr.masses_kg
    )


def table_integral(table, x_m):
    """F(x), the integral of a piecewise-constant table from its first edge (np.interp of F at
    the edges), linear beyond the outer edges."""
    if table.edges.size == 0:
        return table.values[0] * np.asarray(x_m, dtype=float)
    F = np.interp(x_m, table.edges, table.integral_at_edges)
    F = F + table.values[0] * np.minimum(x_m - table.edges[0], 0.0)
    return F + table.values[-1] * np.maximum(x_m - table.edges[-1], 0.0)


def rk4_step(plant: Plant, x, v, u_applied, f_l, h_s: float):
    """One classical Runge-Kutta step (Eq. 2): the position resistance as its exact mean over
    the distance covered h v (at least 1 mm), every stage speed floored at 0. ``u_applied`` is
    the force at the wheels, or its values at the start, middle and end of the step; ``f_l``
    the coupler disturbance there."""
    a0, b0, c0 = plant.davis
    eta, r = plant.train.eta, plant.force_ratio
    swept = np.maximum(h_s * v, MIN_SWEPT_M)
    table = plant.position_table
    position = (table_integral(table, x + swept) - table_integral(table, x)) / swept
    forces = u_applied if isinstance(u_applied, tuple) else (u_applied,) * 3

    wind = plant.environment.headwind_kmh

    def accel(speed, u, fl):
        f0 = davis(speed, a0, b0, c0, wind)
        return eta * (r * adhered(plant, u, speed) - f0 - position - fl)

    k1 = accel(v, forces[0], f_l[0])
    v2 = np.maximum(v + 0.5 * h_s * k1, 0.0)
    k2 = accel(v2, forces[1], f_l[1])
    v3 = np.maximum(v + 0.5 * h_s * k2, 0.0)
    k3 = accel(v3, forces[1], f_l[1])
    v4 = np.maximum(v + h_s * k3, 0.0)
    k4 = accel(v4, forces[2], f_l[2])
    x_new = x + h_s / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_new = v + h_s / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x_new, np.maximum(v_new, 0.0)


def multistage_limit(force_kn):
    """Eq. 36 with the minus signs restored, on arrays."""
    F = np.asarray(force_kn, dtype=float)
    mag = np.abs(F)
    limited = np.where(
        mag > 4000.0, 0.6 * mag + 1000.0, np.where(mag >= 800.0, 0.8 * mag + 200.0, mag)
    )
    return np.sign(F) * limited


def traction_limit_kn(v_mps, params: ActuatorParams):
    """min(F_t,max, P / v), kN."""
    v = np.maximum(np.asarray(v_mps, dtype=float), 1e-6)
    return np.minimum(params.max_traction_kn, params.max_power_kw / v)


def brake_limit_kn(v_mps, params: ActuatorParams, mass_kg: float):
    """decel(V) M / 1000, kN: flat below the knee, linear to the top speed."""
    V = KMH_PER_MPS * np.asarray(v_mps, dtype=float)
    share = np.clip(
        (V - params.brake_knee_kmh) / (params.brake_top_kmh - params.brake_knee_kmh), 0, 1
    )
    decel = params.brake_decel_low_mps2 + share * (
        params.brake_decel_high_mps2 - params.brake_decel_low_mps2
    )
    return decel * mass_kg / 1000.0


def actuate(u_nkn, v_mps, params: ActuatorParams, mass_kg: float):
    """The unit force the actuator applies for command u at speed v (model.md §4 a-d)."""
    weight_kn = mass_kg * G / 1000.0
    F = np.asarray(u_nkn, dtype=float) * weight_kn / 1000.0
    if params.multistage_limit:
        F = multistage_limit(F)
    if params.envelope:
        F = np.clip(F, -brake_limit_kn(v_mps, params, mass_kg), traction_limit_kn(v_mps, params))
    return F * 1000.0 / weight_kn


def lag_piece(u, c, left, params: ActuatorParams, rate: float):
    """Advance u towards c along its piece (a ramp at rate R or an exponential), for ``left``
    s or to the piece's end; returns the new u and the time left (model.md §4)."""
    tractive = (u > 0) | ((u == 0) & (c > 0))
    tau = np.where(tractive, params.traction_lag_s, params.brake_lag_s)
    crosses = np.where(tractive, c < 0, c > 0)
    step = np.sign(c - u)
    gap = np.abs(c - u)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ramp = gap > rate * tau * (1.0 + 1e-12)
        zero_ramp = np.where(crosses, np.abs(u) / rate, np.inf)
        ramp_end = np.minimum((gap - rate * tau) / rate, zero_ramp)
        exp_end = np.where(crosses, tau * np.log((c - u) / np.where(c == 0, 1.0, c)), np.inf)
        end = np.where(ramp, ramp_end, exp_end)
        dt = np.minimum(left, end)
        reached = dt >= end
        ramped = u + step * rate * dt
        decayed = np.where(tau > 0, c + (u - c) * np.exp(-dt / tau), c)
        moved = np.where(ramp, ramped, decayed)
        at_zero = reached & crosses & np.where(ramp, zero_ramp <= ramp_end, True)
        moved = np.where(at_zero, 0.0, moved)
        moved = np.where(reached & ramp & ~at_zero, c - step * rate * tau, moved)
    return moved, np.where(reached, left - end, 0.0)


def deliver(u_nkn, target_nkn, dt_s, params: ActuatorParams):
    """The force at the wheels dt after it was u under a constant lag input (model.md §4)."""
    u = np.array(u_nkn, dtype=float)
    c = np.broadcast_to(np.asarray(target_nkn, dtype=float), u.shape)
    rate = params.force_rate_nkn_per_s
    left = np.array(np.broadcast_to(dt_s, u.shape), dtype=float)
    for _ in range(LAG_PHASES):
        todo = (left > 0) & (u != c)
        if not todo.any():
            break
        u[todo], left[todo] = lag_piece(u[todo], c[todo], left[todo], params, rate)
    return u


def measure(sensors: SensorRealisation, x_m, v_mps, k: int):
    """What the sensors report for true (x, v) at sample k (model.md §2)."""
    p = sensors.params
    if p.ideal:
        return x_m, v_mps
    v_kmh = v_mps * KMH_PER_MPS + p.speed_noise_kmh * sensors.speed_z[k]
    if p.speed_resolution_kmh > 0:
        v_kmh = p.speed_resolution_kmh * np.round(v_kmh / p.speed_resolution_kmh)
    v_meas = np.maximum(v_kmh, 0.0) / KMH_PER_MPS
    origin = np.full_like(x_m, sensors.x0_m)
    if p.balise_spacing_m > 0:
        origin = np.maximum(origin, np.floor(x_m / p.balise_spacing_m) * p.balise_spacing_m)
    x_meas = (
        x_m + p.odometer_scale_error * (x_m - origin) + p.position_noise_m * sensors.position_z[k]
    )
    return x_meas, v_meas

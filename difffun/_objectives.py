"""Comfort and safety metrics: pure functions of a :class:`~difffun.Solution`."""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["metrics", "METRIC_NAMES", "METRIC_UNITS", "residual_amplitude", "power_balance"]

METRIC_UNITS: dict[str, str] = {
    "car1_peak_acceleration": "m/s^2",
    "car2_peak_acceleration": "m/s^2",
    "car1_peak_jerk": "m/s^3",
    "car2_peak_jerk": "m/s^3",
    "wire1_min_tension": "N",
    "wire2_min_tension": "N",
    "wire1_max_tension": "N",
    "wire2_max_tension": "N",
    "motor_peak_torque": "N m",
    "car1_stop_distance": "m",
    "car2_stop_distance": "m",
    "car1_residual_amplitude": "m",
    "car2_residual_amplitude": "m",
}
METRIC_NAMES: tuple[str, ...] = tuple(METRIC_UNITS)


def residual_amplitude(t, x, end_time):
    """Half the peak-to-peak of ``x`` over the samples with t ≥ ``end_time``, m."""
    after = t >= end_time
    hi = jnp.max(jnp.where(after, x, -jnp.inf), axis=-1)
    lo = jnp.min(jnp.where(after, x, jnp.inf), axis=-1)
    return jnp.where(jnp.any(after, axis=-1), 0.5 * (hi - lo), 0.0)


def metrics(sol) -> dict:
    """The core metrics of a run, as JAX scalars (batched under vmap).

    Peaks are maxima of |·| over the samples of the whole run (during and after the
    stop). Jerk is the regular part (see ``Solution.car1_jerk``); the motor torque's
    impulses, if any, are in ``Solution.torque_impulses``, not in ``motor_peak_torque``.
    Stop distance is |x(t_end)|; the residual amplitude is measured after the law ends.
    Names and units: :data:`METRIC_UNITS`.
    """
    end = jnp.asarray(sol.end_time)[..., None]
    return {
        "car1_peak_acceleration": jnp.max(jnp.abs(sol.car1_acceleration), axis=-1),
        "car2_peak_acceleration": jnp.max(jnp.abs(sol.car2_acceleration), axis=-1),
        "car1_peak_jerk": jnp.max(jnp.abs(sol.car1_jerk), axis=-1),
        "car2_peak_jerk": jnp.max(jnp.abs(sol.car2_jerk), axis=-1),
        "wire1_min_tension": jnp.min(sol.wire1_tension, axis=-1),
        "wire2_min_tension": jnp.min(sol.wire2_tension, axis=-1),
        "wire1_max_tension": jnp.max(sol.wire1_tension, axis=-1),
        "wire2_max_tension": jnp.max(sol.wire2_tension, axis=-1),
        "motor_peak_torque": jnp.max(jnp.abs(sol.motor_torque), axis=-1),
        "car1_stop_distance": jnp.abs(sol.car1_position[..., -1]),
        "car2_stop_distance": jnp.abs(sol.car2_position[..., -1]),
        "car1_residual_amplitude": residual_amplitude(sol.t, sol.car1_position, end),
        "car2_residual_amplitude": residual_amplitude(sol.t, sol.car2_position, end),
    }


def power_balance(sol) -> dict:
    """The integrated power balance of a run made with ``audit=True``.

    Returns a dict of arrays over ``sol.t``: ``input`` (J), ``stored`` (change of
    E_k + E_g + E_e since t = 0, J), ``dissipated``, ``stiffness_variation``,
    ``mass_transfer`` (J) and ``residual`` = input − (stored + dissipated −
    stiffness_variation + mass_transfer), plus the scalar ``relative_residual`` =
    max|residual| / max|input|. model.md: M·Θ̇ = d/dt(E_k+E_g+E_e) + P_d − P_k + P_m.

    Raises:
        ValueError: the run was not made with ``audit=True``.
    """
    e = sol.energy
    if e is None:
        raise ValueError("power_balance needs a run made with audit=True")
    total = e["kinetic"] + e["gravitational"] + e["elastic"]
    stored = total - total[..., :1]
    residual = e["input"] - (
        stored + e["dissipated"] - e["stiffness_variation"] + e["mass_transfer"]
    )
    scale = jnp.max(jnp.abs(e["input"]), axis=-1)
    return {
        "input": e["input"],
        "stored": stored,
        "dissipated": e["dissipated"],
        "stiffness_variation": e["stiffness_variation"],
        "mass_transfer": e["mass_transfer"],
        "residual": residual,
        "relative_residual": jnp.max(jnp.abs(residual), axis=-1) / scale,
    }

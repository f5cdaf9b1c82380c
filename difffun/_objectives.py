"""Comfort and safety metrics: pure functions of a :class:`~difffun.Solution`."""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["metrics", "METRIC_NAMES", "METRIC_UNITS", "residual_amplitude"]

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

"""Comfort and safety metrics: pure functions of a :class:`~difffun.Solution`."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = [
    "metrics",
    "METRIC_NAMES",
    "METRIC_UNITS",
    "residual_amplitude",
    "true_max",
    "true_min",
    "power_balance",
    "smooth_max",
    "peak_acceleration",
    "peak_car_acceleration",
    "peak_jerk",
    "rms_jerk",
    "residual_oscillation",
    "stop_distance",
    "stop_time",
    "min_tension",
    "tension_margin",
    "peak_torque",
    "peak_power",
]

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
"""Unit of every scalar metric of :func:`metrics` and :func:`sweep` (m/s², m/s³, N,
m)."""
METRIC_NAMES: tuple[str, ...] = tuple(METRIC_UNITS)
"""The scalar metrics of :func:`metrics` and :func:`sweep`, in table order (units:
:data:`METRIC_UNITS`)."""

#: A car counts as stopped at the end of the run when its law's manoeuvre is over by
#: then and its speed at the last sample is below this, m/s. Stopped runs of the paper
#: cases end below 3e-4 m/s (the cars sit on their friction); a law that never stops
#: within the run leaves the car at m/s speeds.
STOP_SPEED = 0.01
#: The metrics that only mean something for a car that has stopped: NaN otherwise.
STOP_METRICS = (
    "car1_stop_distance",
    "car2_stop_distance",
    "car1_residual_amplitude",
    "car2_residual_amplitude",
)


def has_stopped(t_last, end_time, final_speed):
    """Whether a car has stopped by the last sample ``t_last`` (s): its law's
    manoeuvre ended by then (``end_time``, s) and its speed there (``final_speed``,
    m/s) is at most :data:`STOP_SPEED`."""
    return (jnp.asarray(end_time) <= t_last) & (jnp.abs(final_speed) <= STOP_SPEED)


def mask_unstopped(ms: dict, t_last, end_time, car1_speed, car2_speed) -> dict:
    """``ms`` with the stop distance and residual amplitude of a car that has not
    stopped (:func:`has_stopped`) replaced by NaN, so that a car still moving at the
    end of the run never reports a number that reads as a stop. The one place this
    rule lives: :func:`metrics` and the batch engine of :func:`difffun.sweep` both
    call it."""
    out = dict(ms)
    for car, v in (("car1", car1_speed), ("car2", car2_speed)):
        stopped = has_stopped(t_last, end_time, v)
        for k in (f"{car}_stop_distance", f"{car}_residual_amplitude"):
            if k in out:
                out[k] = jnp.where(stopped, out[k], jnp.nan)
    return out


def true_max(x, axis=-1):
    """max(x) along ``axis``, with its derivative through the arg-max sample only.

    The value is jnp.max's. The derivative differs in how it is built: jnp.max's marks
    the samples equal to the maximum (``x == max(x)``). Under
    ``jax.jit(jax.jacrev(...))`` through the planner that gave the peak torque's
    derivative 0.98 instead of 2.0e-4 on XLA:CPU (experiments/repro_jit_jacrev.py);
    most likely XLA computes ``x`` twice, in fusions that round differently, so that
    the mask marks the wrong samples. Gathering the arg-max sample needs no equality
    test and gives the right value there. At ties the derivative is the first sample's (a
    subgradient, as jnp.max's mean over the ties is). NaN propagates as in jnp.max.
    """
    x = jnp.asarray(x)
    i = jnp.argmax(x, axis=axis, keepdims=True)
    return jnp.squeeze(jnp.take_along_axis(x, i, axis=axis), axis=axis)


def true_min(x, axis=-1):
    """min(x) along ``axis``, with its derivative through the arg-min sample only (see
    :func:`true_max`)."""
    return -true_max(-jnp.asarray(x), axis=axis)


def _half_range(hi, neg_lo):
    """Half the peak-to-peak from max(x) and max(−x) over the samples after the law's
    end: 0 when there is none (both −inf), NaN when x has NaN."""
    return jnp.where(hi == -jnp.inf, 0.0, 0.5 * (hi + neg_lo))


def residual_amplitude(t, x, end_time):
    """Half the peak-to-peak of ``x`` over the samples with t ≥ ``end_time``, m."""
    after = t >= end_time
    return _half_range(true_max(jnp.where(after, x, -jnp.inf), axis=-1),
                       true_max(jnp.where(after, -x, -jnp.inf), axis=-1))


# Every metric is a maximum over the samples of one operand built from one signal (a
# minimum is minus the maximum of minus the signal), except the stop distances (|x| at
# the last sample). The one definition: metrics() reduces the operands with true_max;
# the fast batch engine reduces the same operands in one fused pass (no derivative).
_SIGNS = {"abs": (jnp.abs, lambda r: r), "neg": (jnp.negative, jnp.negative),
          "id": (lambda x: x, lambda r: r)}
_SAMPLED = {  # metric: (signal, operand kind)
    "car1_peak_acceleration": ("car1_acceleration", "abs"),
    "car2_peak_acceleration": ("car2_acceleration", "abs"),
    "car1_peak_jerk": ("car1_jerk", "abs"),
    "car2_peak_jerk": ("car2_jerk", "abs"),
    "wire1_min_tension": ("wire1_tension", "neg"),
    "wire2_min_tension": ("wire2_tension", "neg"),
    "wire1_max_tension": ("wire1_tension", "id"),
    "wire2_max_tension": ("wire2_tension", "id"),
    "motor_peak_torque": ("motor_torque", "abs"),
}


def operand_function(kind: str):
    """The function of an operand kind of :func:`operand_spec`: |s|, −s or s."""
    return _SIGNS[kind][0]


def operand_spec(names=METRIC_NAMES) -> dict:
    """How each operand of :func:`metric_operands` is built: ``key -> (signal, kind,
    after_end)``. The operand is ``kind`` (``"abs"``: |s|, ``"neg"``: −s, ``"id"``: s)
    of the signal ``signal``, over the samples with t ≥ end_time if ``after_end``
    (the residual amplitudes: max x and max −x after the law's end), over all samples
    otherwise. The one definition that :func:`metric_operands` (samples) and the
    batch engine's peaks along the solver steps both read."""
    spec = {}
    for n in names:
        if n in _SAMPLED:
            spec[n] = (*_SAMPLED[n], False)
        elif n.endswith("_residual_amplitude"):
            x = n.replace("_residual_amplitude", "_position")
            spec[n + ":hi"] = (x, "id", True)
            spec[n + ":lo"] = (x, "neg", True)
        elif n not in ("car1_stop_distance", "car2_stop_distance"):
            raise ValueError(f"unknown metric {n!r}; the metrics: {METRIC_NAMES}")
    return spec


def metric_operands(signals, names=METRIC_NAMES) -> dict:
    """The arrays whose maxima over the last axis give the metrics ``names`` of
    ``signals`` (a :class:`~difffun.Solution` or any object with its sampled fields
    ``t``, ``car1_position``, ... and ``end_time``); see :func:`finish_metrics`."""
    ops = {}
    after = signals.t >= jnp.asarray(signals.end_time)[..., None]
    for key, (signal, kind, after_end) in operand_spec(names).items():
        op = operand_function(kind)(getattr(signals, signal))
        ops[key] = jnp.where(after, op, -jnp.inf) if after_end else op
    return ops


def finish_metrics(maxima: dict, signals, names, final_speeds) -> dict:
    """The metrics ``names`` from the maxima of :func:`metric_operands`, the last
    sample of ``signals`` and the cars' final speeds ``(v1, v2)`` (m/s), with the stop
    metrics of a car that has not stopped masked (:func:`mask_unstopped`)."""
    out = {}
    for n in names:
        if n in _SAMPLED:
            out[n] = _SIGNS[_SAMPLED[n][1]][1](maxima[n])
        elif n.endswith("_stop_distance"):
            x = getattr(signals, n.replace("_stop_distance", "_position"))
            out[n] = jnp.abs(x[..., -1])
        else:
            out[n] = _half_range(maxima[n + ":hi"], maxima[n + ":lo"])
    return mask_unstopped(out, signals.t[..., -1], signals.end_time, *final_speeds)


def metrics(sol, names=METRIC_NAMES) -> dict:
    """The core metrics ``names`` of a run (default: all), as JAX scalars (batched
    under vmap).

    Peaks are maxima of |·| over the samples of the whole run (during and after the
    stop). Jerk is the regular part (see ``Solution.car1_jerk``); the motor torque's
    impulses, if any, are in ``Solution.torque_impulses``, not in ``motor_peak_torque``.
    Stop distance is |x| at the last sample; the residual amplitude is measured after
    the law ends. Both are NaN for a car that has not stopped by the end of the run
    (its law ends later, or it still moves faster than :data:`STOP_SPEED`; see
    ``Solution.car1_stopped``): lengthen the run. Names and units:
    :data:`METRIC_UNITS`.
    """
    ops = metric_operands(sol, names)
    maxima = {k: true_max(v, axis=-1) for k, v in ops.items()}
    speeds = (sol.car1_speed[..., -1], sol.car2_speed[..., -1])
    return finish_metrics(maxima, sol, names, speeds)


def power_balance(sol) -> dict:
    """The integrated power balance of a run made with ``audit=True``.

    Returns a dict of arrays over ``sol.t``: ``input`` (J), ``stored`` (change of
    E_k + E_g + E_e since t = 0, J), ``dissipated``, ``stiffness_variation``,
    ``mass_transfer``, ``wire_work`` (J; nonzero for tension-only wires only) and
    ``residual`` = input − (stored + dissipated − stiffness_variation + mass_transfer
    + wire_work), plus the scalar ``relative_residual`` =
    max|residual| / max|input|. model.md: M·Θ̇ = d/dt(E_k+E_g+E_e) + P_d − P_k + P_m.

    Raises:
        ValueError: the run was not made with ``audit=True``.
    """
    e = sol.energy
    if e is None:
        raise ValueError("power_balance needs a run made with audit=True")
    total = e["kinetic"] + e["gravitational"] + e["elastic"]
    stored = total - total[..., :1]
    wire_work = e.get("wire_work", jnp.zeros_like(e["input"]))
    residual = e["input"] - (
        stored + e["dissipated"] - e["stiffness_variation"] + e["mass_transfer"]
        + wire_work
    )
    scale = jnp.max(jnp.abs(e["input"]), axis=-1)
    return {
        "input": e["input"],
        "stored": stored,
        "dissipated": e["dissipated"],
        "stiffness_variation": e["stiffness_variation"],
        "mass_transfer": e["mass_transfer"],
        "wire_work": wire_work,
        "residual": residual,
        "relative_residual": jnp.max(jnp.abs(residual), axis=-1) / scale,
    }


# ----------------------------------------------------------------------------------
# Objectives and constraints for tuning: pure functions of a Solution.


def smooth_max(x, temperature=None, axis=-1):
    """A smooth upper bound of max(x): τ·logsumexp(x/τ), within τ·log(n) of the max.

    ``temperature`` τ defaults to 1e-3 of max|x| (held constant for the gradient), so
    the bias is at most ~1e-3·log(n) relative. Use it for gradients; report the true
    maximum.
    """
    x = jnp.asarray(x)
    if temperature is None:

        temperature = jax.lax.stop_gradient(1e-3 * jnp.max(jnp.abs(x), axis=axis, keepdims=True) + 1e-12)
    return jnp.squeeze(
        temperature * jax_logsumexp(x / temperature, axis=axis, keepdims=True), axis=axis
    )


def jax_logsumexp(x, axis=-1, keepdims=False):

    return jax.scipy.special.logsumexp(x, axis=axis, keepdims=keepdims)


def peak_acceleration(sol, car: int, smooth: bool = False):
    """max |a| of car 1 or 2 over the run, m/s² (smooth upper bound if ``smooth``)."""
    a = jnp.abs(getattr(sol, f"car{car}_acceleration"))
    return smooth_max(a) if smooth else true_max(a, axis=-1)


def peak_car_acceleration(sol, smooth: bool = False):
    """max over both cars of max |a|, m/s²."""
    a = jnp.maximum(jnp.abs(sol.car1_acceleration), jnp.abs(sol.car2_acceleration))
    return smooth_max(a) if smooth else true_max(a, axis=-1)


def peak_jerk(sol, car: int | None = None, smooth: bool = False):
    """max |jerk| (regular part) of one car, or of both if ``car`` is None, m/s³."""
    if car is None:
        j = jnp.maximum(jnp.abs(sol.car1_jerk), jnp.abs(sol.car2_jerk))
    else:
        j = jnp.abs(getattr(sol, f"car{car}_jerk"))
    return smooth_max(j) if smooth else true_max(j, axis=-1)


def rms_jerk(sol, car: int):
    """Root mean square of a car's jerk over the run, m/s³."""
    j = getattr(sol, f"car{car}_jerk")
    return jnp.sqrt(jnp.mean(j**2, axis=-1))


def residual_oscillation(sol, car: int | None = None):
    """Half peak-to-peak of x after the law has stopped, m (max over cars if None)."""
    end = jnp.asarray(sol.end_time)[..., None]
    if car is None:
        return jnp.maximum(
            residual_amplitude(sol.t, sol.car1_position, end),
            residual_amplitude(sol.t, sol.car2_position, end),
        )
    return residual_amplitude(sol.t, getattr(sol, f"car{car}_position"), end)


def stop_distance(sol, car: int | None = None):
    """|x(t_end)|, m (max over both cars if None)."""
    if car is None:
        return jnp.maximum(
            jnp.abs(sol.car1_position[..., -1]), jnp.abs(sol.car2_position[..., -1])
        )
    return jnp.abs(getattr(sol, f"car{car}_position")[..., -1])


def stop_time(sol):
    """When the law's manoeuvre ends, s."""
    return jnp.asarray(sol.end_time)


def min_tension(sol, smooth: bool = False):
    """min over both wires and the run of the tension, N (smooth lower bound if asked)."""
    t = jnp.minimum(sol.wire1_tension, sol.wire2_tension)
    return -smooth_max(-t) if smooth else true_min(t, axis=-1)


def tension_margin(sol, threshold: float = 0.0, smooth: bool = False):
    """min tension minus ``threshold`` (N): negative means the margin is violated."""
    return min_tension(sol, smooth) - threshold


def peak_torque(sol, smooth: bool = False):
    """max |M| (regular part), N m."""
    m = jnp.abs(sol.motor_torque)
    return smooth_max(m) if smooth else true_max(m, axis=-1)


def peak_power(sol, smooth: bool = False):
    """max |M·Θ̇| at the capstan, W."""
    p = jnp.abs(sol.motor_torque * sol.capstan_speed)
    return smooth_max(p) if smooth else true_max(p, axis=-1)

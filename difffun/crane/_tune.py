"""Gradient tuning of the IDA-PBC gains through the simulation (optax).

The gains are tuned for one task over a batch of cranes (for instance several payload
masses, ``vmap``-ed), for the shortest worst-case settling time and little swing, under
the actuators' limits (the smooth saturation of :class:`~difffun.crane.ActuatorLimits`,
the same for every gain set) and with the cable kept taut.

The hard 2 % settling time is piecewise constant in the gains, so the optimiser sees a
smooth surrogate (:func:`soft_settling_time`); :func:`~difffun.crane.metrics` gives the
real one for the result.

Measured (``experiments/crane_study.py``, 150 Adam steps, shared gains against each
mass's own :func:`~difffun.crane.default_gains`, |F_x| < 15 N, |τ| < 1.5 N m): on
:func:`transport_task` the worst settling time over 0.5, 1, 2 kg drops from 16.05 s to
9.37 s (−42 %); from run 2's initial 30° swing instead, from 16.36 s to 10.46 s (−36 %).
The cable tension stays positive (≥ 2.5 N).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array

from .._engine.solve import SolverOptions
from .._errors import DifffunInputError
from .._tune.loop import descend, gradient_mode, value_and_grad
from ._params import (
    SLIDE_TARGET,
    ActuatorLimits,
    CraneGains,
    CraneParams,
    CraneScenario,
)
from ._simulate import simulate
from ._solution import CraneSolution

__all__ = [
    "TUNING_MASSES",
    "TRANSPORT_LIMITS",
    "transport_task",
    "evaluate_gains",
    "TuningWeights",
    "TuneResult",
    "soft_settling_time",
    "tuning_loss",
    "tune",
    "tuning_value_and_grad",
    "gains_to_raw",
    "raw_to_gains",
]

#: Solver settings for the tuning loop: looser than the default, enough for gradients.
TUNING_OPTIONS = SolverOptions(rtol=1e-6, atol=1e-8, max_steps=8192)

#: The payload masses (kg) the tuning task is robust over.
TUNING_MASSES: tuple[float, ...] = (0.5, 1.0, 2.0)

#: The actuator limits of the tuning task: |F_x| < 15 N, |τ| < 1.5 N m (the holding
#: torque of a 2 kg payload on the 0.05 m drum is 0.98 N m).
TRANSPORT_LIMITS = ActuatorLimits(max_force=15.0, max_torque=1.5)


def transport_task(
    masses=TUNING_MASSES,
    *,
    params: CraneParams | None = None,
    initial=(0.0, 1.5, 0.9),
    target=SLIDE_TARGET,
) -> CraneScenario:
    """The tuning task: a batch of transport moves, one per payload mass.

    The payload starts at rest, hanging plumb, at run 2's cart position and cable
    length (x = 1.5 m, l = 0.9 m), and goes to the slides' target (0.5 m, 0.7 m): the
    cart travels 1 m while the winch hoists 0.2 m. The cart is the slides' 6 kg one.

    Args:
        masses: payload masses, kg (the batch axis).
        params: the other parameters (default :class:`CraneParams`, M = 6 kg).
        initial: (θ0 rad, x0 m, l0 m). target: (x* m, l* m).

    Returns:
        A :class:`CraneScenario` whose arrays have a leading axis of ``len(masses)``.
    """
    base = CraneParams() if params is None else params
    masses = jnp.asarray(masses, dtype=float)
    if masses.ndim != 1 or masses.shape[0] < 1:
        raise DifffunInputError("masses must be a non-empty 1-D sequence of kg values")
    initial = jnp.asarray(initial, dtype=float)
    target = jnp.asarray(target, dtype=float)
    return jax.vmap(
        lambda m: CraneScenario(
            params=base.replace(payload_mass=m), initial=initial, target=target
        )
    )(masses).validate()


def evaluate_gains(
    gains: CraneGains,
    scenarios: CraneScenario,
    limits: ActuatorLimits | None,
    *,
    t1: float = 30.0,
    n_samples: int = 3001,
    options: SolverOptions = SolverOptions(),
) -> CraneSolution:
    """Simulate a batch of scenarios with shared gains, or with one gain set per member.

    Args:
        gains: shared gains (scalar K_x) or gains with the batch's leading axis.
        scenarios: a batched :class:`CraneScenario`.
        limits: actuator limits (shared) or None.

    Returns:
        The batched :class:`CraneSolution` (solver failures recorded in ``result``).
    """
    per_member = jnp.ndim(gains.K_x) > 0

    def one(scenario, g):
        return simulate(
            scenario,
            g,
            t1=t1,
            n_samples=n_samples,
            limits=limits,
            options=options,
            throw=False,
        )

    return jax.vmap(one, in_axes=(0, 0 if per_member else None))(scenarios, gains)


class TuningWeights(eqx.Module):
    """Weights and smoothing scales of :func:`tuning_loss`.

    Attributes:
        settling: weight of the smooth worst-case settling time (per s).
        swing: weight of the mean squared swing angle (per rad²).
        tension: weight of the slack-cable penalty (per N²).
        tension_margin: the tension below which the penalty starts, as a fraction of the
            payload's weight m g.
        band_softness: width of the band edge in log-deviation (0.3 ≈ ±30 %).
        time_softness: time resolution of the soft maximum over samples and runs, s.
    """

    settling: float = 1.0
    swing: float = 10.0
    tension: float = 10.0
    tension_margin: float = 0.2
    band_softness: float = 0.3
    time_softness: float = 0.25


class TuneResult(eqx.Module):
    """What :func:`tune` returns.

    Attributes:
        gains: the tuned gains.
        losses: the loss at every step (before that step's update), dimensionless.
        best_step: the step whose gains were kept (the lowest loss seen).
        skipped_steps: steps whose gradient had a NaN or infinite entry: they were not
            applied (a :class:`~difffun.NonFiniteGradientWarning` was given).
    """

    gains: CraneGains
    losses: Array
    best_step: Array
    skipped_steps: int = 0


def soft_settling_time(
    t, deviations, references, *, fraction=0.02, band_softness=0.3, time_softness=0.25
):
    """A smooth stand-in for the 2 % settling time, s.

    Each signal's |deviation| is scaled by its band ``fraction`` × ``reference`` (fixed
    scales, so that the band does not move with the gains) and the largest over signals,
    in log space, goes through a sigmoid of width ``band_softness``: ≈ 1 outside the
    band, ≈ 0 inside. The settling time, the last time outside, is then a soft maximum
    (temperature ``time_softness``) of t·outside(t).

    Args:
        t: sample times, shape (n,).
        deviations: signal − target, shape (k, n).
        references: per-signal scale of the band, shape (k,).
    """
    scaled = jnp.abs(deviations) / (fraction * references[:, None])
    log_dev = jnp.log(scaled + 1e-12)
    worst = band_softness * jax.nn.logsumexp(log_dev / band_softness, axis=0)
    outside = jax.nn.sigmoid(worst / band_softness)
    return time_softness * jax.nn.logsumexp(t * outside / time_softness)


def gains_to_raw(gains: CraneGains):
    """Unconstrained coordinates: log K_x, log K_φ and a log-Cholesky factor of K_v."""
    chol = jnp.linalg.cholesky(gains.K_v)
    return {
        "log_K_x": jnp.log(gains.K_x),
        "log_K_phi": jnp.log(gains.K_phi),
        "log_diag": jnp.log(jnp.diagonal(chol)),
        "off": chol[1, 0],
    }


def raw_to_gains(raw) -> CraneGains:
    """The inverse of :func:`gains_to_raw`: K_x, K_φ > 0 and K_v = L Lᵀ (definite)."""
    d = jnp.exp(raw["log_diag"])
    chol = jnp.array([[d[0], 0.0], [raw["off"], d[1]]])
    return CraneGains(
        K_x=jnp.exp(raw["log_K_x"]), K_phi=jnp.exp(raw["log_K_phi"]), K_v=chol @ chol.T
    )


def tuning_loss(
    gains: CraneGains,
    scenarios: CraneScenario,
    limits: ActuatorLimits,
    weights: TuningWeights = TuningWeights(),
    *,
    t1: float = 20.0,
    n_samples: int = 401,
    options: SolverOptions = TUNING_OPTIONS,
):
    """The tuning objective for one gain set over a batch of scenarios.

    loss = w_s · softmax_runs(soft settling time) + w_θ · mean θ²
           + w_T · mean softplus-squared(margin·m g − T) (+ 1e3 per failed solve).

    Args:
        gains: the gains (shared by every run).
        scenarios: a :class:`CraneScenario` with a leading batch axis on its arrays.
        limits: the actuator limits, applied as the smooth saturation.
        weights: the objective's weights and smoothing scales.

    Returns:
        (loss, aux): the scalar loss and a dict of the per-run soft settling times,
        mean θ² and minimum tensions.
    """

    def one(scenario):
        sol = simulate(
            scenario,
            gains,
            t1=t1,
            n_samples=n_samples,
            limits=limits,
            options=options,
            throw=False,
        )
        target = scenario.target
        dev = jnp.stack([sol.x - target[0], sol.l - target[1], sol.theta])
        # The band of the real metric (2 % of each signal's largest deviation), held
        # fixed for the gradient: no reward for a larger peak and so a wider band.
        ref = jax.lax.stop_gradient(jnp.max(jnp.abs(dev), axis=1))
        ref = jnp.maximum(ref, 1e-6)
        ts = soft_settling_time(
            sol.t,
            dev,
            ref,
            band_softness=weights.band_softness,
            time_softness=weights.time_softness,
        )
        swing = jnp.mean(sol.theta**2)
        weight = scenario.params.payload_mass * scenario.params.gravity
        slack = jax.nn.softplus(
            (weights.tension_margin * weight - sol.tension) / weight
        )
        failed = jnp.where(sol.ok, 0.0, 1.0)
        return ts, swing, jnp.mean(slack**2), jnp.min(sol.tension), failed

    ts, swing, slack, min_t, failed = jax.vmap(one)(scenarios)
    ts = jnp.where(failed > 0, t1, ts)
    worst = weights.time_softness * jax.nn.logsumexp(ts / weights.time_softness)
    loss = (
        weights.settling * worst
        + weights.swing * jnp.mean(swing)
        + weights.tension * jnp.mean(slack)
        + 1e3 * jnp.sum(failed)
    )
    loss = jnp.where(jnp.isfinite(loss), loss, 1e6)
    return loss, {"soft_settling_time": ts, "mean_theta2": swing, "min_tension": min_t}


@eqx.filter_jit
def _value_and_grad(raw, scenarios, limits, weights, t1, n_samples, options):
    # Few gains: forward mode (diffrax.ForwardMode), unless options set an adjoint.
    n_params = sum(int(jnp.size(x)) for x in jax.tree_util.tree_leaves(raw))
    mode, options = gradient_mode(n_params, options)

    def loss_of_raw(r):
        return tuning_loss(
            raw_to_gains(r),
            scenarios,
            limits,
            weights,
            t1=t1,
            n_samples=n_samples,
            options=options,
        )

    (loss, _), grad = value_and_grad(loss_of_raw, mode)(raw)
    return loss, grad


def tuning_value_and_grad(
    raw,
    scenarios: CraneScenario,
    limits: ActuatorLimits,
    weights: TuningWeights = TuningWeights(),
    *,
    t1: float = 20.0,
    n_samples: int = 401,
    options: SolverOptions = TUNING_OPTIONS,
):
    """(loss, gradient) of :func:`tuning_loss` in :func:`gains_to_raw` coordinates.

    Jitted (one compilation per static configuration, shared with :func:`tune`). A
    non-finite entry means a member's solve failed; it is returned as it is (never
    replaced): :func:`tune` skips such a step (the shared loop's guard).
    """
    return _value_and_grad(
        raw, scenarios, limits, weights, float(t1), int(n_samples), options
    )


def _assess(loss, aux, args, finite):
    loss = float(loss)
    return {"loss": loss}, (-loss if loss < math.inf else None), None


def tune(
    gains: CraneGains,
    scenarios: CraneScenario,
    limits: ActuatorLimits,
    *,
    steps: int = 150,
    optimizer: optax.GradientTransformation | None = None,
    weights: TuningWeights = TuningWeights(),
    t1: float = 20.0,
    n_samples: int = 401,
    options: SolverOptions = TUNING_OPTIONS,
    progress: bool | None = False,
    callback: Callable | None = None,
    optimiser: optax.GradientTransformation | None = None,
) -> TuneResult:
    """Tune the gains by gradient descent through the simulation.

    Args:
        gains: the starting gains (K_v must be positive definite).
        scenarios: the batch to be robust over (leading batch axis), e.g. one task with
            several payload masses.
        limits: actuator limits, applied as the smooth saturation to every run.
        steps: optimiser steps.
        optimizer: any optax transformation of the unconstrained gain coordinates
            (:func:`gains_to_raw`); by default Adam with a cosine learning-rate decay
            from 0.1 to 0.01 over ``steps``.
        weights: the objective (:func:`tuning_loss`).
        t1, n_samples, options: the simulation used inside the loss.
        progress: a progress bar on stderr (tqdm): True, False, or None for when
            stderr is a terminal.
        callback: called as ``callback(k, gains, row)`` after every step's evaluation
            (``row`` has ``step``, ``loss`` and ``finite_gradient``).
        optimiser: deprecated spelling of ``optimizer`` (a DeprecationWarning).

    Returns:
        :class:`TuneResult` with the lowest-loss gains seen. A step whose gradient is
        not finite is skipped (counted in ``skipped_steps``; a
        :class:`~difffun.NonFiniteGradientWarning`).

    Raises:
        DifffunInputError: bad inputs (steps < 1, non-positive-definite K_v, ...).
    """
    if optimiser is not None:
        warnings.warn("crane.tune(optimiser=...) is deprecated; use optimizer=",
                      DeprecationWarning, stacklevel=2)
        if optimizer is not None:
            raise DifffunInputError("give optimizer or optimiser (deprecated), not both")
        optimizer = optimiser
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise DifffunInputError("steps must be a positive integer")
    gains = gains.validate()
    limits = limits.validate()
    raw = gains_to_raw(gains)
    if not bool(jnp.all(jnp.isfinite(raw["log_diag"]))):
        raise DifffunInputError(
            "tune needs a positive-definite K_v (both damping channels > 0) to "
            "start from"
        )
    if optimizer is None:
        optimizer = optax.adam(optax.cosine_decay_schedule(0.1, steps, alpha=0.1))

    def value_and_grad(r):
        loss, grad = _value_and_grad(
            r, scenarios, limits, weights, float(t1), int(n_samples), options
        )
        return (loss, None), grad

    run = descend(
        value_and_grad, raw, optimizer, steps, _assess, name="crane gain tuning",
        progress=progress, describe=lambda r: f"loss {r['loss']:.5g}",
        callback=None if callback is None
        else lambda k, r, row: callback(k, raw_to_gains(r), row),
    )
    best_raw, best_step = (raw, 0) if run.best is None else (run.best, run.best_step)
    return TuneResult(
        gains=raw_to_gains(best_raw),
        losses=jnp.asarray(run.history["loss"]),
        best_step=jnp.asarray(best_step),
        skipped_steps=run.skipped_steps,
    )

"""Gain tuning through the closed loop (issue 7): any controller's positive gains,
tuned in log space by the shared optax loop (:func:`~difffun._tune.loop.descend`)
through the vmapped closed-loop simulation."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import optax

from .._engine.drives import AbstractDrive
from .._engine.simulate import simulate
from .._engine.solve import SolverOptions
from .._errors import DifffunInputError, SimulationError
from .loop import descend, gradient_mode, log_split, value_and_grad
from .tune import stack_scenarios

__all__ = ["tune_gains"]


def _assess(value, all_ok, args, finite):
    """A failed solve ends the loop (its loss is NaN in the history); a step ranks by
    its loss when every solve succeeded and the gradient is finite."""
    value, all_ok = float(value), bool(all_ok)
    row = {"loss": value if all_ok else math.nan}
    if not all_ok:
        return row, None, (
            "a closed-loop simulation of the batch failed (Solution.ok is False); the "
            "best gains of the steps before are returned"
        )
    return row, (-value if finite and value < math.inf else None), None


def tune_gains(
    drive_of: Callable[[dict], AbstractDrive],
    gains: dict,
    scenarios: Sequence,
    loss: Callable,
    *,
    steps: int = 60,
    optimizer: optax.GradientTransformation | None = None,
    duration: float = 24.0,
    dt_save: float = 0.02,
    options: SolverOptions | None = None,
    progress: bool | None = False,
    callback: Callable | None = None,
):
    """Tune positive gains by optax through the vmapped closed-loop simulation.

    Args:
        drive_of: ``gains -> drive`` (a :class:`~difffun.ClosedLoop` built from the
            gains).
        gains: starting gains, a dict of positive floats (tuned in log space), in
            the units of the controller's fields.
        scenarios: a sequence of :class:`~difffun.Scenario` (params and initial speed),
            simulated as one vmapped batch at every step.
        loss: ``(batched Solution) -> scalar``, e.g. a worst case over the batch.
        steps: optimiser steps; optimizer: an optax transformation of the log gains
            (Adam 0.05 by default).
        duration, dt_save, options: of each simulation (s, s, solver settings).
            The gradient goes in forward mode (``diffrax.ForwardMode``, one tangent
            per gain) unless ``options`` sets another adjoint.
        progress: a progress bar on stderr (tqdm): True, False, or None for when
            stderr is a terminal.
        callback: called as ``callback(k, gains, row)`` after every step's evaluation
            (``row`` has ``step``, ``loss`` and ``finite_gradient``).

    Returns:
        (best gains, history of losses). The best gains are the ones with the lowest
        loss seen among the steps where every simulation of the batch succeeded
        (``Solution.ok``) and the gradient was finite, not necessarily the last.
        Tuning stops at a step where a simulation failed (its loss is NaN in the
        history; a :class:`~difffun.DifffunWarning`) or whose gradient is not finite
        (a :class:`~difffun.NonFiniteGradientWarning`).

    Raises:
        DifffunInputError: a gain that is not a positive finite number.
        SimulationError: no step had every simulation succeed.
    """
    start = {n: jnp.asarray(float(v)) for n, v in gains.items()}
    bad = [n for n, v in start.items() if not (math.isfinite(float(v)) and float(v) > 0)]
    if bad:
        raise DifffunInputError(f"tune_gains: gains must be positive finite numbers; "
                                f"got {', '.join(f'{n}={gains[n]!r}' for n in bad)}")
    optimizer = optimizer or optax.adam(0.05)
    params, v0 = stack_scenarios(scenarios)
    u0, to_gains = log_split(start)
    n_params = sum(int(jnp.size(x)) for x in u0)
    mode, options = gradient_mode(n_params, options or SolverOptions(rtol=1e-7,
                                                                     atol=1e-7))

    def objective(u):
        drive = drive_of(to_gains(u))

        def one(pp, vv):
            return simulate(
                pp, vv, drive, duration=duration, dt_save=dt_save, options=options,
                throw=False,
            )

        sols = jax.vmap(one)(params, v0)
        return loss(sols), jnp.all(sols.ok)

    run = descend(
        eqx.filter_jit(value_and_grad(objective, mode)), u0, optimizer,
        steps, _assess, on_nonfinite="stop", name="gain tuning", progress=progress,
        describe=lambda r: f"loss {r['loss']:.5g}",
        callback=None if callback is None
        else lambda k, u, r: callback(k, to_gains(u), r),
    )
    if run.best is None:
        raise SimulationError(
            "gain tuning: no step had every closed-loop simulation succeed; check the "
            "starting gains and the scenarios"
        )
    return {n: float(v) for n, v in to_gains(run.best).items()}, run.history["loss"]

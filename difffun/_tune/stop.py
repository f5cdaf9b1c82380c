"""Tune a stop for a set of scenarios, the way ``difffun tune`` does: start from the
best designed stop (or a plain start), tune with Adam, keep whichever is better."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax.numpy as jnp
import optax

from .. import _laws
from .._errors import DifffunInputError, did_you_mean
from .._scenario import LAW_KINDS, Scenario, law_from_table
from .tune import (
    TuneResult,
    design_free_form_stop,
    min_peak_acceleration_problem,
    stack_scenarios,
    tune,
    worst_of_batch,
)
from .tune import run_batch as _run_batch

__all__ = ["StopTuning", "tune_stop", "starting_law"]


def starting_law(kind: str, v0: float, max_distance: float, n_coefficients: int = 8):
    """A plain starting law of ``kind`` (a name of ``LAW_KINDS``) for a stop from
    ``v0`` (m/s) within ``max_distance`` (m): it stops in 99% of that distance."""
    if kind not in LAW_KINDS:
        raise DifffunInputError(
            f"law kind {kind!r} is unknown{did_you_mean(kind, LAW_KINDS)}; use one of "
            f"{', '.join(LAW_KINDS)}")
    d, v = 0.99 * max_distance, abs(v0)
    starts = {
        "free_form_stop": lambda: _laws.FreeFormStop(jnp.zeros(n_coefficients), d),
        "free_form": lambda: _laws.FreeFormDeceleration(jnp.zeros(n_coefficients),
                                                        2 * d / v),
        "cycloidal": lambda: _laws.Cycloidal(2 * d / v),
        "polynomial_345": lambda: _laws.Polynomial345(2 * d / v),
        "polynomial_4567": lambda: _laws.Polynomial4567(2 * d / v),
        "constant_deceleration": lambda: _laws.ConstantDeceleration(v * v / (2 * d)),
        "fourier": lambda: _laws.FourierDeceleration(
            jnp.array([[1.0, 0.0], [0.0, 0.0]]), 2 * d / v),
    }
    if kind in starts:
        return starts[kind]()
    law, _ = law_from_table({"kind": kind, "on": "car1"})
    return law


@dataclasses.dataclass(frozen=True)
class StopTuning:
    """What :func:`tune_stop` chose.

    Attributes:
        law: the chosen law (the tuned one, or the start where tuning did not improve
            on a feasible start).
        chosen: ``"tuned"`` or ``"design"``.
        start: the starting law; ``start_worst``: its worst metrics (as
            ``worst_of_batch``), None for a plain start.
        result: the :class:`~difffun.TuneResult` of the Adam run.
    """

    law: object
    chosen: str
    start: object
    start_worst: list | None
    result: TuneResult


def tune_stop(
    scenarios: Sequence[Scenario],
    *,
    law: str = "free_form_stop",
    max_distance: float = 18.0,
    min_tension: float = 5e3,
    max_residual: float = 5e-3,
    design: bool = True,
    coefficients: int = 30,
    steps: int = 60,
    learning_rate: float = 0.01,
    progress: bool | None = None,
) -> StopTuning:
    """Lowest worst-case peak car acceleration over ``scenarios`` (law on car 1) with
    both cars stopping within ``max_distance`` (m), tensions ≥ ``min_tension`` (N) and
    residual oscillation ≤ ``max_residual`` (m).

    For ``law="free_form_stop"`` with ``design`` the start is the best designed stop
    (:func:`~difffun.design_free_form_stop`, ``coefficients`` B-spline weights),
    otherwise :func:`starting_law`. Then :func:`~difffun.tune` with Adam (``steps``,
    cosine decay from ``learning_rate`` to a tenth). A feasible designed start that
    tuning did not improve on (measured at a 10 ms grid) is kept: ``chosen`` says which.
    ``progress`` as for :func:`~difffun.tune`.
    """
    if not max_distance > 0:
        raise DifffunInputError(f"max_distance must be > 0 m; got {max_distance}")
    if coefficients < 1:
        raise DifffunInputError("coefficients must be >= 1 (B-spline weights)")
    if steps < 0 or not learning_rate > 0:
        raise DifffunInputError("steps must be >= 0 and learning_rate > 0")

    def feasible(m):  # on worst_of_batch's metrics
        return m[1] <= max_distance and m[2] >= min_tension and m[3] <= max_residual

    designed = law == "free_form_stop" and design
    if designed:
        law0, m0, _ = design_free_form_stop(
            scenarios, coefficients, distances=(0.995 * max_distance,),
            feasible=feasible)
    else:
        law0, m0 = starting_law(law, 3.0, max_distance, coefficients), None
    problem = min_peak_acceleration_problem(max_distance, min_tension, max_residual)
    schedule = optax.cosine_decay_schedule(learning_rate, max(steps, 1), 0.1)
    res = tune(law0, scenarios, problem, steps=steps, optimizer=optax.adam(schedule),
               progress=progress)
    if designed:
        params, v0 = stack_scenarios(scenarios)
        mt = [float(x) for x in worst_of_batch(_run_batch(res.law, params, v0,
                                                          dt_save=0.01))]
        ok_t, ok_0 = bool(mt[5]) and feasible(mt), bool(m0[5]) and feasible(m0)
        if ok_0 and (not ok_t or m0[0] < mt[0]):
            return StopTuning(law0, "design", law0, m0,
                              dataclasses.replace(res, law=law0, feasible=True))
    return StopTuning(res.law, "tuned", law0, m0, res)

"""Tune a stop for a set of scenarios, the way ``difffun tune --on car1`` does: start
from the best designed stop (or a plain start), tune with Adam, keep whichever is
better."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import jax.numpy as jnp
import optax

from .. import _laws
from .._errors import DifffunInputError, did_you_mean
from .._scenario import LAW_KINDS, Scenario, law_from_table
from .polish import PolishResult, _common_speed, polish_min_peak
from .tune import (
    TuneResult,
    _design_with,
    _worst_evaluator,
    min_peak_acceleration_problem,
    tune,
)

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
        chosen: ``"tuned"`` or ``"design"``, with ``" + SLP"`` where the minimax
            polish improved it.
        start: the starting law; ``start_worst``: its worst metrics (as
            ``worst_of_batch``), None for a plain start.
        result: the :class:`~difffun.TuneResult` of the Adam run.
        polish: the :class:`~difffun.PolishResult` of the SLP polish (None without).
        before_polish: the law before the polish, and ``before_polish_worst`` its
            worst metrics (as ``worst_of_batch``).
        design_table: the design search's table (None for a plain start).
        times: wall times, s: ``design``, ``tuned`` (design + Adam), ``total``.
        feasible: whether ``law`` meets every limit (as measured for the choice).
    """

    law: object
    chosen: str
    start: object
    start_worst: list | None
    result: TuneResult
    polish: PolishResult | None = None
    before_polish: object = None
    before_polish_worst: list | None = None
    design_table: list | None = None
    times: dict = dataclasses.field(default_factory=dict)
    feasible: bool = False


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
    polish: int = 15,
    dt_save: float = 0.02,
    progress: bool | None = None,
) -> StopTuning:
    """Lowest worst-case peak car acceleration over ``scenarios`` (law on car 1) with
    both cars stopping within ``max_distance`` (m), tensions ≥ ``min_tension`` (N) and
    residual oscillation ≤ ``max_residual`` (m).

    For ``law="free_form_stop"`` with ``design`` the start is the best designed stop
    (:func:`~difffun.design_free_form_stop`, ``coefficients`` B-spline weights, at a
    distance 0.1 m inside the limit), otherwise :func:`starting_law`. Then
    :func:`~difffun.tune` with Adam (``steps``, cosine decay from ``learning_rate`` to
    a tenth, samples every ``dt_save`` s). A feasible designed start that tuning did
    not improve on is kept. Then, for a ``free_form_stop``, ``polish`` iterations of
    the minimax SLP (:func:`~difffun.polish_min_peak`; 0 for none), kept where it is
    measured feasible and lower. Every comparison is measured at a 10 ms grid;
    ``chosen`` says which law won. ``progress`` as for :func:`~difffun.tune`.
    """
    if not max_distance > 0:
        raise DifffunInputError(f"max_distance must be > 0 m; got {max_distance}")
    if coefficients < 1:
        raise DifffunInputError("coefficients must be >= 1 (B-spline weights)")
    if steps < 0 or not learning_rate > 0:
        raise DifffunInputError("steps must be >= 0 and learning_rate > 0")
    if polish < 0:
        raise DifffunInputError(f"polish must be >= 0 SLP iterations; got {polish}")

    def feasible(m):  # on worst_of_batch's metrics
        return m[1] <= max_distance and m[2] >= min_tension and m[3] <= max_residual

    t0 = time.perf_counter()
    if polish > 0 and law == "free_form_stop":
        _common_speed(scenarios)  # refuse mixed speeds before the design and Adam

    # One program for the design search and every later measurement: compiled once,
    # and the same law gives the same numbers.
    evaluate = _worst_evaluator(scenarios, 0.01)

    def worst(lw):
        return [float(x) for x in evaluate(lw)]

    designed = law == "free_form_stop" and design
    table = None
    if designed:
        target = max_distance - 0.1 if max_distance > 1.0 else 0.995 * max_distance
        law0, m0, table = _design_with(evaluate, scenarios, coefficients, (target,),
                                       feasible)
    else:
        law0, m0 = starting_law(law, 3.0, max_distance, coefficients), None
    t_design = time.perf_counter() - t0
    problem = min_peak_acceleration_problem(max_distance, min_tension, max_residual)
    schedule = optax.cosine_decay_schedule(learning_rate, max(steps, 1), 0.1)
    res = tune(law0, scenarios, problem, steps=steps, optimizer=optax.adam(schedule),
               dt_save=dt_save, progress=progress)
    best, chosen = res.law, "tuned"
    if designed:
        mt = worst(res.law)
        ok_t, ok_0 = bool(mt[5]) and feasible(mt), bool(m0[5]) and feasible(m0)
        # Kept unless tuning improved it by more than rounding (a start that tuning
        # returns unchanged comes back through the log-space coordinates, 1 ulp off).
        if ok_0 and (not ok_t or m0[0] <= mt[0] * (1 + 1e-9)):
            best, chosen = law0, "design"
            res = dataclasses.replace(res, law=law0, feasible=True)
    t_tuned = time.perf_counter() - t0
    before, pol = best, None
    if designed:  # already measured above
        m_before = m0 if chosen == "design" else mt
    else:
        m_before = worst(best)
    # feasible as measured at the 10 ms grid (Adam's own grid is coarser)
    ok = bool(m_before[5]) and feasible(m_before)
    if polish > 0 and isinstance(best, _laws.FreeFormStop):
        pol = polish_min_peak(best, scenarios, iterations=polish,
                              max_distance=max_distance, min_tension=min_tension,
                              max_residual=max_residual, progress=progress)
        mp = worst(pol.law)
        if bool(mp[5]) and feasible(mp) and (not ok or mp[0] < m_before[0]):
            best, chosen, ok = pol.law, chosen + " + SLP", True
    times = {"design": t_design, "tuned": t_tuned, "total": time.perf_counter() - t0}
    return StopTuning(best, chosen, law0, m0, res, pol, before, m_before, table, times,
                      ok)

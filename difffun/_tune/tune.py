"""Gradient tuning of motion-law parameters (optax) over batches of scenarios.

The law's parameters are optimised through the diffrax solve, over a batch of scenarios
(vmap), for the worst case or a weighted mean, under constraints handled by an
augmented Lagrangian (Hestenes-Powell-Rockafellar, inequality form, e.g. Nocedal &
Wright, Numerical Optimization, 2nd ed., §17.4).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .. import _objectives as obj
from .._engine.solve import SolverOptions
from .._errors import DifffunInputError
from .._laws import AbstractMotionLaw, FreeFormStop
from .._laws.free_form import _PIECES
from .._plant.params import FunicularParams
from .._scenario import Scenario
from .loop import descend, gradient_mode, log_split, value_and_grad

__all__ = [
    "Constraint",
    "TuneProblem",
    "TuneResult",
    "tune",
    "min_peak_acceleration_problem",
    "shortest_stop_problem",
    "stack_scenarios",
    "run_batch",
    "tuning_objective",
    "TuningObjective",
    "fit_free_form_stop",
    "designed_stop_shape",
    "design_free_form_stop",
    "worst_of_batch",
]


@dataclasses.dataclass(frozen=True)
class Constraint:
    """``lower <= fn(solution) <= upper`` in every scenario.

    Attributes:
        name: for the history and reports.
        fn: a pure function of a :class:`~difffun.Solution` (one scenario) -> scalar.
            Use a smooth version for gradients (``report`` gives the true value).
        upper, lower: bounds (either may be None), in fn's unit.
        scale: typical size of fn's violation, for conditioning (fn's unit).
        report: the true (non-smoothed) value for reporting and feasibility;
            defaults to ``fn``.
    """

    name: str
    fn: Callable
    upper: float | None = None
    lower: float | None = None
    scale: float = 1.0
    report: Callable | None = None

    def violation(self, value):
        """Scaled g(x) <= 0 form: positive where violated."""
        parts = []
        if self.upper is not None:
            parts.append((value - self.upper) / self.scale)
        if self.lower is not None:
            parts.append((self.lower - value) / self.scale)
        return jnp.max(jnp.stack(parts), axis=0)


@dataclasses.dataclass(frozen=True)
class TuneProblem:
    """An objective (minimised) and constraints, all per scenario.

    Attributes:
        objective: smooth per-scenario objective, fn(solution) -> scalar.
        report: the true objective for reporting (defaults to ``objective``).
        constraints: :class:`Constraint` s, each enforced in every scenario.
        scale: typical size of the objective, for conditioning.
    """

    objective: Callable
    constraints: tuple[Constraint, ...] = ()
    report: Callable | None = None
    scale: float = 1.0
    name: str = "custom"


def min_peak_acceleration_problem(
    max_distance: float = 18.0, min_tension: float = 5e3, max_residual: float = 5e-3
) -> TuneProblem:
    """Formulation 1: the lowest peak car acceleration for a given maximum stop distance.

    Constraints in every scenario: both cars stop within ``max_distance`` (m), both wire
    tensions stay above ``min_tension`` (N), and the residual oscillation after the stop
    stays below ``max_residual`` (m).
    """
    return TuneProblem(
        objective=lambda s: obj.peak_car_acceleration(s, smooth=True),
        report=obj.peak_car_acceleration,
        scale=0.1,
        name="min_peak_acceleration",
        constraints=(
            Constraint("stop_distance", obj.stop_distance, upper=max_distance, scale=1.0),
            Constraint("min_tension", lambda s: obj.min_tension(s, smooth=True),
                       lower=min_tension, scale=1e3, report=obj.min_tension),
            Constraint("residual", obj.residual_oscillation, upper=max_residual,
                       scale=1e-3),
        ),
    )


def shortest_stop_problem(
    max_acceleration: float = 0.5, max_jerk: float = 1.0, min_tension: float = 5e3,
    max_residual: float = 5e-3,
) -> TuneProblem:
    """Formulation 2: the shortest stop for a comfort limit on peak acceleration and jerk.

    The objective is the worst stop distance (m); constraints in every scenario: peak
    car acceleration <= ``max_acceleration`` (m/s²), peak jerk <= ``max_jerk`` (m/s³),
    wire tensions >= ``min_tension`` (N), residual oscillation after the stop <=
    ``max_residual`` (m).
    """
    return TuneProblem(
        objective=obj.stop_distance,
        scale=1.0,
        name="shortest_stop",
        constraints=(
            Constraint("peak_acceleration", lambda s: obj.peak_car_acceleration(s, True),
                       upper=max_acceleration, scale=0.05, report=obj.peak_car_acceleration),
            Constraint("peak_jerk", lambda s: obj.peak_jerk(s, None, True),
                       upper=max_jerk, scale=0.1, report=lambda s: obj.peak_jerk(s)),
            Constraint("min_tension", lambda s: obj.min_tension(s, smooth=True),
                       lower=min_tension, scale=1e3, report=obj.min_tension),
            Constraint("residual", obj.residual_oscillation, upper=max_residual,
                       scale=1e-3),
        ),
    )


def fit_free_form_stop(t, deceleration, n_coefficients: int, distance: float, *,
                       floor: float = 1e-2, level: float = 4.0):
    """A :class:`~difffun.FreeFormStop` whose deceleration shape fits samples.

    A warm start for :func:`tune`: the samples ``deceleration`` (≥ 0, any scale) at the
    times ``t`` (s, from 0 to the end of the shape, the end last) are fitted by the
    cubic B-spline of ``n_coefficients`` weights on [0, t[-1]] in the least-squares
    sense, with the weights kept ≥ ``floor`` × the largest (non-negative least squares
    by projected gradient on the normal equations), then scaled so that the largest
    weight is ``level`` (softplus is nearly linear there, so every weight keeps a
    useful gradient). The law stops in exactly ``distance`` metres, so its duration
    matches ``t[-1]`` when ``distance`` is the shape's own stop distance.

    Args:
        t, deceleration: 1-D samples (s, m/s² or any unit).
        n_coefficients: N ≥ 1.
        distance: D > 0, m.

    Raises:
        DifffunInputError: bad shapes, N < 1, or no positive sample.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(deceleration, dtype=float)
    if t.ndim != 1 or t.shape != y.shape or t.size < 2 or not t[-1] > 0:
        raise DifffunInputError(
            "fit_free_form_stop: t and deceleration must be 1-D samples of one length, "
            "from 0 to the end of the shape (> 0 s)"
        )
    if int(n_coefficients) < 1 or not np.any(y > 0):
        raise DifffunInputError(
            "fit_free_form_stop: needs n_coefficients >= 1 and a positive deceleration"
        )
    n = int(n_coefficients)
    m = n + 3
    s = np.clip(t / t[-1], 0.0, 1.0) * m
    j = np.clip(np.floor(s), 0, m - 1).astype(int)
    r = s - j
    rp = np.stack([np.ones_like(r), r, r * r, r**3], axis=-1)
    basis = np.zeros((t.size, n))
    for q in range(4):  # segment j carries piece q of basis function j - q
        i = j - q
        ok = (i >= 0) & (i < n)
        basis[np.nonzero(ok)[0], i[ok]] = rp[ok] @ _PIECES[q]
    gram, rhs = basis.T @ basis, basis.T @ y
    w = np.clip(np.linalg.lstsq(gram, rhs, rcond=None)[0], 0.0, None)
    step = 1.0 / np.linalg.norm(gram, 2)
    for _ in range(2000):
        w = np.maximum(w - step * (gram @ w - rhs), floor * max(w.max(), 1e-300))
    w = level * w / w.max()
    return FreeFormStop(jnp.asarray(np.log(np.expm1(w))), distance)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x * x)


def designed_stop_shape(shaper: str, omega: float, eps: float, tau: float,
                        distance: float, v0: float = 3.0, *, zeta: float = 0.15,
                        n: int = 4001):
    """Samples (t, deceleration) of a designed stop of ``distance`` m from ``v0`` m/s.

    The start is a C2 smooth step over ``eps`` s (``shaper="none"``), or two of them
    π/``omega`` apart with the damped ZV amplitudes (1, K)/(1 + K),
    K = exp(−ζπ/√(1 − ζ²)) (``shaper="ZV"``, ``omega`` in rad/s); a plateau; then a C2
    smooth ramp-down over ``tau`` s, which lets the friction release at the stop happen
    while the car still moves slowly. The length is set by bisection so that the stop
    distance ∫t·a dt (with ∫a dt = v0) is ``distance``. Fit it with
    :func:`fit_free_form_stop`.
    """
    if shaper == "none":
        times, amps = np.array([0.0]), np.array([1.0])
    elif shaper == "ZV":
        k = np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
        times, amps = np.array([0.0, np.pi / omega]), np.array([1.0, k]) / (1 + k)
    else:
        raise DifffunInputError(f"designed_stop_shape: shaper must be 'none' or 'ZV'; "
                                f"got {shaper!r}")
    v0 = abs(float(v0))

    def profile(t_end, t):
        start = sum(a * _smoothstep((t - tk) / eps) for a, tk in zip(amps, times, strict=True))
        return start * (1 - _smoothstep((t - (t_end - tau)) / tau))

    def stop_distance(t_end):
        t = np.linspace(0.0, t_end, n)
        a = profile(t_end, t)
        a = a * v0 / np.trapezoid(a, t)
        return np.trapezoid(t * a, t)

    lo, hi = 1.0, 60.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stop_distance(mid) < distance else (lo, mid)
    t = np.linspace(0.0, lo, n)
    return t, profile(lo, t)


# The design family: (shaper, ω rad/s), start smoothing eps (s), ramp-down tau (s). ω
# spans the paper's wire-span frequencies (car 1 on 1283 m with 0-150 passengers ≈
# 1.5-1.9, car 2 on 1283 m ≈ 1.9, the 661 m spans ≈ 2.2-2.9 rad/s).
DESIGN_SHAPERS = (("none", 0.0), ("ZV", 1.5), ("ZV", 1.9), ("ZV", 2.3), ("ZV", 2.9))
DESIGN_EPS = (0.3, 1.2, 2.0, 3.0)
DESIGN_TAU = (2.5, 4.0, 5.5)


def worst_of_batch(sols):
    """The worst case over a batched Solution, as one array m = (peak car acceleration
    m/s², stop distance m, min tension N, residual amplitude m, peak jerk m/s³, all ok
    as 1.0/0.0): the metrics :func:`design_free_form_stop` ranks designs by."""
    m, ok = obj.metrics(sols), jnp.all(sols.ok)
    return jnp.stack([
        jnp.max(jnp.maximum(m["car1_peak_acceleration"], m["car2_peak_acceleration"])),
        jnp.max(jnp.maximum(m["car1_stop_distance"], m["car2_stop_distance"])),
        jnp.min(jnp.minimum(m["wire1_min_tension"], m["wire2_min_tension"])),
        jnp.max(jnp.maximum(m["car1_residual_amplitude"], m["car2_residual_amplitude"])),
        jnp.max(jnp.maximum(m["car1_peak_jerk"], m["car2_peak_jerk"])),
        ok.astype(float),
    ])


@eqx.filter_jit
def _worst_of(law, params, v0, dt_save):
    return worst_of_batch(run_batch(law, params, v0, dt_save=dt_save))


def _worst_evaluator(scenarios, dt_save):
    """``law -> worst_of_batch`` over ``scenarios``; the scenarios are arguments of one
    module-level program, not constants of a new one, so every design search and
    measurement of the same structure (the study's parts, repeated ``tune_stop``
    calls, the CLI) compiles it once per process."""
    params, v0 = stack_scenarios(scenarios)
    return lambda law: _worst_of(law, params, v0, dt_save)


def design_free_form_stop(scenarios: Sequence[Scenario], n_coefficients: int = 30, *,
                          distances: Sequence[float] = (17.9,),
                          feasible: Callable | None = None,
                          score: Callable | None = None,
                          violation: Callable | None = None,
                          shapers=DESIGN_SHAPERS, eps=DESIGN_EPS, tau=DESIGN_TAU,
                          dt_save: float = 0.01):
    """The best designed :class:`~difffun.FreeFormStop` for a batch of scenarios.

    A forward-only search, a warm start for :func:`tune`: every shape of the family
    (:func:`designed_stop_shape` over ``shapers`` × ``eps`` × ``tau`` × ``distances``)
    is fitted by a FreeFormStop of ``n_coefficients`` (:func:`fit_free_form_stop`) and
    simulated in every scenario (law on car 1, 24 s, ``dt_save`` grid). Each gets the
    worst metrics m = (peak car acceleration m/s², stop distance m, min tension N,
    residual amplitude m, peak jerk m/s³, all ok); the feasible one (``feasible(m)``,
    default m[1] ≤ 18 m, m[2] ≥ 5 kN, m[3] ≤ 5 mm) of the lowest ``score(m)`` (default
    m[0]) wins, else the one of the lowest ``violation(m)`` (default ``score``).

    Returns:
        (law, m, table): the chosen law, its worst metrics, and one row per design.
    """
    return _design_with(_worst_evaluator(scenarios, dt_save), scenarios,
                        n_coefficients, distances, feasible, score, violation, shapers,
                        eps, tau)


def _design_with(evaluate, scenarios, n_coefficients, distances, feasible=None,
                 score=None, violation=None, shapers=DESIGN_SHAPERS, eps=DESIGN_EPS,
                 tau=DESIGN_TAU):
    """:func:`design_free_form_stop` with a given evaluator (``_worst_evaluator``), so
    that a caller that measures more laws afterwards compiles the program once."""
    feasible = feasible or (lambda m: m[1] <= 18.0 and m[2] >= 5e3 and m[3] <= 5e-3)
    score = score or (lambda m: m[0])
    violation = violation or score
    v0 = float(scenarios[0].initial_speed)
    table, best = [], None
    for d, (shaper, omega), e, ta in itertools.product(distances, shapers, eps, tau):
        t, y = designed_stop_shape(shaper, omega, e, ta, d, v0)
        law = fit_free_form_stop(t, y, n_coefficients, d)
        m = [float(x) for x in evaluate(law)]
        ok = bool(m[5]) and bool(feasible(m))
        table.append({"distance": d, "shaper": shaper, "omega": omega, "eps": e,
                      "tau": ta, "metrics": m, "feasible": ok})
        key = (ok, -score(m) if ok else -violation(m))
        if best is None or key > best[0]:
            best = (key, law, m)
    return best[1], best[2], table


def stack_scenarios(scenarios: Sequence[Scenario]) -> tuple[FunicularParams, jnp.ndarray]:
    """Stack the params and initial speeds of scenarios into one batch (leading axis)."""
    if not scenarios:
        raise DifffunInputError("tune needs at least one scenario")
    params = jax.tree_util.tree_map(
        lambda *xs: jnp.stack(xs), *[s.params for s in scenarios]
    )
    v0 = jnp.stack([jnp.asarray(s.initial_speed, dtype=float) for s in scenarios])
    return params, v0


def run_batch(law, params, v0, *, on="car1", duration=24.0, dt_save=0.05,
              options=SolverOptions(rtol=1e-7, atol=1e-7)):
    """Run ``law`` in every scenario of a stacked batch (vmap); returns a batched Solution."""

    def one(p, v):
        return Scenario(p, v, law, on=on, duration=duration, options=options).run(
            dt_save=dt_save, throw=False, algebraic=False)

    return jax.vmap(one)(params, v0)


@dataclasses.dataclass
class TuneResult:
    """What :func:`tune` found.

    Attributes:
        law: the best feasible law found (or the least infeasible, if none was).
        feasible: whether every constraint held in every scenario for ``law``.
        objective: its true (not smoothed) aggregated objective.
        constraints: {name: worst true value over scenarios}.
        history: per step: ``step``, ``objective`` (true, aggregated), ``lagrangian``,
            ``max_violation`` (scaled; ≤ 0 feasible), ``mu``, ``constraints`` (the worst
            true value of each constraint).
        wall_time_s: wall time of the tuning, s.
        steps: the number of optimiser steps asked for.
        skipped_steps: steps whose gradient had a NaN or infinite entry: they were
            not applied (the iterate and the optimiser state stay as they were) and a
            :class:`~difffun.NonFiniteGradientWarning` was given. ``history`` marks
            them in ``finite_gradient``.
    """

    law: AbstractMotionLaw
    feasible: bool
    objective: float
    constraints: dict
    history: dict
    wall_time_s: float
    steps: int
    skipped_steps: int = 0


@dataclasses.dataclass(frozen=True)
class TuningObjective:
    """The augmented Lagrangian of a tuning problem, as pure functions of ``u``.

    ``u`` is the list of the law's parameter leaves, in log space for the leaves that
    were positive at the start. Attributes:

    * ``lagrangian(u, lam, mu) -> (L, aux)``: the value, with ``aux = (true objective
      per scenario, true constraint values, their scaled violations, smooth violations,
      ok)``; ``lam`` is one multiplier array (per scenario) for each constraint.
    * ``value_and_grad(u, lam, mu) -> ((L, aux), dL/du)``: forward mode
      (``jax.jacfwd`` with ``diffrax.ForwardMode``) for up to 32 parameters, else
      reverse mode (:func:`~difffun._tune.loop.gradient_mode`; an adjoint set in
      ``options`` decides instead).
    * ``u0``, ``to_law(u)``, ``n_scenarios``, ``n_params``, ``weights``.
    """

    lagrangian: Callable
    value_and_grad: Callable
    u0: list
    to_law: Callable
    n_scenarios: int
    n_params: int
    weights: jnp.ndarray


def tuning_objective(
    law, scenarios, problem, *, aggregate="worst", weights=None, on="car1",
    duration=24.0, dt_save=0.05, options=None,
) -> TuningObjective:
    """Build the :class:`TuningObjective` that :func:`tune` descends (see there)."""
    if aggregate not in ("worst", "mean"):
        raise DifffunInputError("aggregate must be 'worst' or 'mean'")
    params, v0 = stack_scenarios(list(scenarios))
    n_scen = v0.shape[0]
    w = jnp.ones(n_scen) / n_scen if weights is None else jnp.asarray(weights) / jnp.sum(
        jnp.asarray(weights))
    u0, to_law = log_split(law)
    n_params = sum(int(np.size(x)) for x in u0)
    mode, options = gradient_mode(
        n_params, SolverOptions(rtol=1e-7, atol=1e-7) if options is None else options)
    report_obj = problem.report or problem.objective

    def evaluate(u):
        lw = to_law(u)
        sols = run_batch(lw, params, v0, on=on, duration=duration, dt_save=dt_save,
                         options=options)
        f = jax.vmap(problem.objective)(sols) / problem.scale
        g = [jax.vmap(lambda s, c=c: c.violation(c.fn(s)))(sols) for c in problem.constraints]
        true_f = jax.vmap(report_obj)(sols)
        true_g = [jax.vmap(c.report or c.fn)(sols) for c in problem.constraints]
        true_v = [jax.vmap(lambda s, c=c: c.violation((c.report or c.fn)(s)))(sols)
                  for c in problem.constraints]
        return f, g, true_f, true_g, true_v, sols.ok

    def lagrangian(u, lam, mu_):
        f, g, true_f, true_g, true_v, ok = evaluate(u)
        if aggregate == "worst":
            fa = obj.smooth_max(f, temperature=0.01)
        else:
            fa = jnp.sum(w * f)
        pen = 0.0
        for gi, li in zip(g, lam, strict=True):
            pen = pen + jnp.sum(
                (jnp.maximum(0.0, li + mu_ * gi) ** 2 - li**2) / (2 * mu_)
            )
        return fa + pen, (true_f, true_g, true_v, g, ok)

    return TuningObjective(lagrangian, value_and_grad(lagrangian, mode), u0, to_law,
                           n_scen, n_params, w)


def _law_assessor(problem, aggregate, weights):
    """The ``assess`` of :func:`tune` for the shared loop: the history row (true
    aggregated objective, Lagrangian, worst scaled violation, penalty, worst true
    constraint values) and the ranking (feasible first, then the lower objective;
    else the lower violation; a step with a failed solve is not ranked)."""

    def assess(lagrangian, aux, args, finite):
        true_f, true_g, true_v, _, ok = aux
        if aggregate == "worst":
            f_val = float(jnp.max(true_f))
        else:
            f_val = float(jnp.sum(weights * true_f))
        viol = max([float(jnp.max(v)) for v in true_v], default=-math.inf)
        all_ok = bool(jnp.all(ok))
        feasible = all_ok and viol <= 0.0
        cons = {
            c.name: (float(jnp.max(v)) if c.upper is not None else float(jnp.min(v)))
            for c, v in zip(problem.constraints, true_g, strict=True)
        }
        row = {"objective": f_val, "lagrangian": float(lagrangian),
               "max_violation": viol, "mu": float(args[1]), "constraints": cons}
        key = (feasible, -f_val if feasible else -viol) if all_ok else None
        return row, key, None

    return assess


def _multiplier_update(outer_every):
    """Every ``outer_every`` steps: the multipliers' first-order update, and the
    penalty doubled (up to 1e4) while a constraint is violated."""

    def update(k, args, row, aux):
        if (k + 1) % outer_every:
            return args
        lam, mu_ = args
        lam = [jnp.maximum(0.0, li + mu_ * gi) for li, gi in zip(lam, aux[3], strict=True)]
        if row["max_violation"] > 0:
            mu_ = jnp.minimum(mu_ * 2.0, 1e4)
        return lam, mu_

    return update


def tune(
    law: AbstractMotionLaw,
    scenarios: Sequence[Scenario],
    problem: TuneProblem | None = None,
    *,
    optimizer: optax.GradientTransformation | None = None,
    steps: int = 300,
    aggregate: str = "worst",
    weights=None,
    on: str = "car1",
    duration: float = 24.0,
    dt_save: float = 0.05,
    options: SolverOptions | None = None,
    mu: float = 10.0,
    outer_every: int = 20,
    progress: bool | None = None,
    callback: Callable | None = None,
) -> TuneResult:
    """Tune a law's parameters by gradient descent through the simulation.

    Args:
        law: the starting law; every inexact array leaf is a parameter. Leaves that are
            positive at the start are optimised in log space (they stay positive).
        scenarios: the operating conditions (all must share one structure).
        problem: objective and constraints; default
            :func:`min_peak_acceleration_problem`.
        optimizer: any optax transformation; default ``optax.adam(0.02)`` (steps in log
            space are relative changes).
        steps: optimiser steps.
        aggregate: ``"worst"`` (smooth maximum over scenarios) or ``"mean"``
            (weighted by ``weights``).
        on: where the law is imposed: ``"car1"``/``"car2"`` (the planner) or
            ``"capstan"``.
        duration, dt_save, options: of each simulation.
        mu: initial penalty of the augmented Lagrangian; multipliers are updated every
            ``outer_every`` steps.
        progress: a progress bar on stderr (tqdm): True always, False never, None
            (default) when stderr is a terminal.
        callback: called as ``callback(step, law, record)`` after each step.

    Returns:
        :class:`TuneResult`.
    """
    problem = problem or min_peak_acceleration_problem()
    optimizer = optimizer or optax.adam(0.02)
    objective = tuning_objective(
        law, scenarios, problem, aggregate=aggregate, weights=weights, on=on,
        duration=duration, dt_save=dt_save, options=options,
    )
    multipliers = [jnp.zeros(objective.n_scenarios) for _ in problem.constraints]
    run = descend(
        jax.jit(objective.value_and_grad), objective.u0, optimizer, steps,
        _law_assessor(problem, aggregate, objective.weights),
        args=(multipliers, jnp.asarray(mu)),
        update_args=_multiplier_update(outer_every),
        evaluate_last=True,
        progress=progress,
        describe=lambda r: f"objective {r['objective']:.4g}  violation "
                           f"{r['max_violation']:+.3g}",
        callback=None if callback is None
        else lambda k, u, r: callback(k, objective.to_law(u), r),
    )
    if run.best is None:
        raise DifffunInputError(
            "every tuning step failed to simulate (solver failures in all iterates); "
            "check the scenarios and the starting law"
        )
    k = run.best_step
    return TuneResult(
        law=objective.to_law(run.best),
        feasible=run.best_key[0],
        objective=run.history["objective"][k],
        constraints=run.history["constraints"][k],
        history=run.history,
        wall_time_s=run.wall_time_s,
        steps=steps,
        skipped_steps=run.skipped_steps,
    )

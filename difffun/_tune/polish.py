"""Minimax polish and the shortest comfortable stop, by sequential linear programming.

Gradient descent (:func:`~difffun.tune`) lowers a *smooth* maximum of the peaks; the
figures that count are the *true* maxima over the samples, set by a few samples. The
two routines here work on those samples directly. The law is a B-spline deceleration
whose N weights w = softplus(c) are the variables, with Σw fixed, so the deceleration
is linear in w and so is the stop distance D = v0·Σwᵢtᵢ/Σw (tᵢ the centre of basis
i). Each iteration linearises every sample of every scenario through the solve
(forward mode: ``jax.jacfwd`` with ``diffrax.ForwardMode``, one tangent per weight),
solves a linear programme inside a trust region |Δw| ≤ r·max w (SciPy's HiGHS, with
one heavily penalised elastic slack in case the linearised constraints cannot all
hold; by constraint generation, since only a few of its sample rows bind),
re-simulates, and keeps the step only if it is *measured* better; the trust
radius halves on a rejection and grows by 1.5 on an acceptance.

* :func:`polish_min_peak`: "min the worst peak car acceleration s.t. stop distances,
  tensions and residuals within their limits" for a tuned ``FreeFormStop``.
* :func:`lowest_peak`: the same problem for a law on the capstan (or car 1) from a
  designed start shape, by SLP stages on more and more weights.
* :func:`shortest_stop`: "min the worst stop distance s.t. peak car acceleration, peak
  car jerk, tensions and residuals within their limits", for a law on car 1 or on the
  capstan, from a designed start shape with a slow ramp-in and a long ramp-down
  (:func:`tail_shape`), at each of a few fixed law durations; the shortest feasible
  result is kept.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from .. import _laws
from .._engine.solve import SolverOptions
from .._errors import DifffunInputError
from .._objectives import metrics
from .._progress import progress_bar
from .._scenario import Scenario
from .tune import _smoothstep, fit_free_form_stop, run_batch, stack_scenarios

__all__ = ["PolishResult", "lowest_peak", "polish_min_peak", "shortest_stop",
           "stop_settings", "tail_shape"]


@dataclasses.dataclass(frozen=True)
class PolishResult:
    """What an SLP run reached.

    Attributes:
        law: a :class:`~difffun.FreeFormStop` with the reached weights.
        value: the objective measured at the end: the worst peak car acceleration
            (m/s², :func:`polish_min_peak`) or the worst stop distance of both cars
            over the scenarios (m, :func:`shortest_stop`).
        feasible: whether the measured limits hold (for :func:`shortest_stop`, the
            acceleration, jerk and residual limits tightened by its ``guard``).
        duration: the law's duration T, s (fixed during the run).
        start: the law the run started from.
        history: one dict per iteration (value, feasible / violation, accepted, the
            trust radius).
        on: where the law is imposed: ``"car1"`` or ``"capstan"``.
    """

    law: object
    value: float
    feasible: bool
    duration: float
    start: object
    history: list
    on: str = "car1"


def _common_speed(scenarios) -> tuple:
    """The stacked scenarios and their one initial speed |v0| (m/s; the direction of
    travel may differ: a law is of the speed's magnitude)."""
    params, v0 = stack_scenarios(list(scenarios))
    speeds = np.abs(np.asarray(v0, dtype=float))
    if speeds.max() - speeds.min() > 1e-9 * speeds.max():
        raise DifffunInputError(
            "the SLP polish needs one initial speed |v0| for every scenario (the stop "
            f"distance is linear in the weights only then); got "
            f"{np.unique(speeds).tolist()} m/s")
    return params, v0, float(speeds[0])


def run_length(duration: float) -> float:
    """The run (s) the SLP simulates a law of ``duration`` s in: 24 s as the tuning
    study, or the law plus 6 s of settling for a longer law (so that every car has
    stopped and its residual is measured)."""
    return max(24.0, float(duration) + 6.0)


#: Constraint generation in :func:`_trust_lp`: the rows the first LP gets (those
#: with the smallest bounds) and at most this many rows added per round; the round
#: after which that cap doubles every round; and the round after which every
#: remaining candidate row is added at once. Before 2026-12-24 every candidate was
#: added after round 8: in `difffun tune --one-law`'s min-peak run (a trial of
#: 2026-12-24) the LPs that got there had 3,000 to 4,000 active rows, of which one or
#: two were violated, and then solved 25,000 to 41,000 rows (6 to 33 s a solve);
#: solved on, they converged within two more rounds.
_LP_FIRST_ROWS = 500
_LP_ROUNDS = 8
_LP_MAX_ROUNDS = 32
#: A relaxation's simplex iterations at most this many times its rows and columns;
#: beyond, it is solved again by HiGHS's interior-point method. In the same run one
#: relaxation of 2,505 rows (302 columns) took HiGHS's dual simplex 295,014
#: iterations after presolve (207 s solved alone; in the run, its LP took 226 s of
#: 486 s), where its neighbours took 1,300 to 1,900 (the interior-point method:
#: 2.3 s, the same optimum to 3e-8, relative).
_LP_ITERATIONS_PER_ROW = 5


def _trust_lp(cost, a_ub, b_ub, w, r, n_extra):
    """One trust-region LP in (Δw, extra variables ≥ 0) with ΣΔw = 0: (Δw or None,
    HiGHS's status).

    The LP has a row per sample (tens of thousands) and few of them can be active,
    so it is solved by constraint generation, to the same optimum as the full LP:
    rows that hold everywhere in the trust box (their largest value over the box, the
    extra variables at 0, is within the bound) are dropped, since they cannot cut the
    feasible set; the LP is solved on the ``_LP_FIRST_ROWS`` candidate rows with the
    smallest bounds (each in its row's unit: a heuristic, for speed only); the
    candidates its solution violates are added (the most violated first, at most
    ``_LP_FIRST_ROWS`` a round, a cap that doubles every round after ``_LP_ROUNDS``;
    after ``_LP_MAX_ROUNDS`` rounds, every candidate) and it is solved again, until
    its solution satisfies every row. An optimum of a relaxation
    that is feasible for the full LP is an optimum of the full LP; if a relaxation is
    infeasible, so is the full LP (its status is returned). Any other failure of a
    relaxation (numerical trouble) is answered by solving once on every candidate
    row. A relaxation whose dual simplex runs past ``_LP_ITERATIONS_PER_ROW`` times
    its rows and columns (a stall) is solved again by the interior-point method.
    """
    from scipy.optimize import linprog  # SciPy (with jax); lazily: a slow import

    if not (np.all(np.isfinite(a_ub)) and np.all(np.isfinite(b_ub))):
        raise ValueError("the SLP's LP has non-finite rows (a NaN or inf in the "
                         "linearisation)")
    n = w.size
    if np.any(np.asarray(cost)[n:] < 0):
        raise ValueError("the SLP's extra variables must have costs >= 0")
    lo = np.maximum(-r * w.max(), 1e-3 * w.max() - w)
    hi = np.full(n, r * w.max())
    bounds = [*zip(lo, hi, strict=True)] + [(0.0, None)] * n_extra
    a_eq = np.concatenate([np.ones(n), np.zeros(n_extra)])[None]
    g = a_ub[:, :n]
    reach = np.maximum(g * lo, g * hi).sum(axis=1)
    reach[(a_ub[:, n:] > 0).any(axis=1)] = np.inf  # an extra variable can push it up
    cand = np.flatnonzero(reach > b_ub)
    active = np.zeros(b_ub.size, bool)
    active[cand[np.argsort(b_ub[cand], kind="stable")[:_LP_FIRST_ROWS]]] = True
    # a row counts as violated above HiGHS's own feasibility tolerance (1e-7) or, for
    # rows of small bounds, 1e-9 (1 + |b|)
    tol = np.minimum(1e-7, 1e-9 * (1.0 + np.abs(b_ub[cand])))

    def solve(rows):
        problem = dict(A_ub=a_ub[rows], b_ub=b_ub[rows], A_eq=a_eq, b_eq=[0.0],
                       bounds=bounds)
        out = linprog(cost, **problem, method="highs", options={
            "maxiter": _LP_ITERATIONS_PER_ROW * (rows.size + cost.size)})
        if out.status == 1:  # the simplex stalled: the interior-point method
            out = linprog(cost, **problem, method="highs-ipm")
        return out

    rounds = 0
    while True:  # every pass that does not return makes ``active`` grow
        lp = solve(np.flatnonzero(active))
        if lp.status == 2:  # an infeasible relaxation: the full LP is infeasible
            return None, 2
        if lp.status != 0:
            if active[cand].all():
                return None, int(lp.status)
            active[cand] = True  # solve once on every candidate row
            continue
        excess = a_ub[cand] @ lp.x - b_ub[cand]
        add = (excess > tol) & ~active[cand]
        if not add.any():
            return lp.x[:n], 0
        rounds += 1
        if rounds >= _LP_MAX_ROUNDS:  # slow to converge: every remaining candidate
            active[cand] = True
        else:  # the most violated, at most a cap that doubles after _LP_ROUNDS
            cap = _LP_FIRST_ROWS * 2 ** max(0, rounds - _LP_ROUNDS)
            worst = np.argsort(-np.where(add, excess, -np.inf))[:cap]
            active[cand[worst[add[worst]]]] = True


def _peak_vertices(y, g=None):
    """The peaks of |y| between its samples, for the SLP's rows and its measure.

    At every interior sample i where sign(yᵢ)·y has a local maximum along the last
    axis (a = sign(yᵢ)·yᵢ₋₁ ≤ b = |yᵢ| > c = sign(yᵢ)·yᵢ₊₁, every peak of |y|
    included), the vertex of the parabola through a, b, c: p = b − (a − c)²/(8q) with
    q = a − 2b + c < 0, which lies within half a sample of i and is at least |yᵢ| (by
    at most |q|/8, so a kink cannot blow it up; next to a sign change it can exceed the
    signal, on the safe side). On a smooth peak it is off by O(h³) where the sample is
    off by O(h²): on a capstan law of the shortest stop, the jerk peak at 10 ms samples
    was 0.34% below its 1 ms value, the vertex 0.06% (2026-12-17).

    ``y``: (..., T); ``g``: its Jacobian (..., T, n) or None. Returns the vertex
    values (m,) and, given ``g``, their gradient rows (m, n), else None.
    """
    y = np.asarray(y).reshape(-1, np.shape(y)[-1])
    s = np.sign(y[:, 1:-1])
    a, b, c = s * y[:, :-2], s * y[:, 1:-1], s * y[:, 2:]
    q = a - 2.0 * b + c
    i, j = np.nonzero((b >= a) & (b > c) & (q < 0))
    a, b, c, q, s = a[i, j], b[i, j], c[i, j], q[i, j], s[i, j]
    u = (a - c) / q
    p = b - (a - c) * u / 8.0
    if g is None:
        return p, None
    g = np.asarray(g).reshape(y.shape[0], y.shape[1], -1)
    da, db, dc = -u / 4.0 + u * u / 8.0, 1.0 - u * u / 4.0, u / 4.0 + u * u / 8.0
    rows = s[:, None] * (da[:, None] * g[i, j] + db[:, None] * g[i, j + 1]
                         + dc[:, None] * g[i, j + 2])
    return p, rows


def _trust_region(w, y, cur, *, iterations, radius, jac, step_of, measure, better,
                  grows, record, early_stop, progress=None, name="SLP",
                  describe=None):
    """The sequential-LP loop of :func:`polish_min_peak` and :func:`shortest_stop`.

    ``step_of(y, G, w, r)`` builds and solves the problem's LP at the weights ``w``
    (outputs ``y``, Jacobian ``G = jac(w)``, trust radius ``r``): ``(Δw or None,
    status)``; ``measure(w)`` re-simulates: ``(y, state)``; ``better(cur, new)``
    decides whether a step is kept; after a kept step the radius grows (×1.5, at most
    0.3) if ``grows(new)``, after a rejected step or a failed LP it halves (and the
    next LP reuses the Jacobian: the weights did not move);
    ``early_stop``: stop once it is below 1e-3. ``record(iteration, state or None,
    accepted, r, lp_status or None)`` is one history entry. ``progress``: a progress
    bar on stderr named ``name``, one tick per iteration, its text ``describe(cur)``
    (True always, False never, None when stderr is a terminal). Returns ``(w, y, cur,
    history)``."""
    history = [record(0, cur, True, radius, None)]
    r, G = radius, None
    with progress_bar(iterations, name, "step", progress) as bar:
        for it in range(1, iterations + 1):
            if G is None:  # the weights moved: linearise again (else the same one)
                G = jac(jnp.asarray(w))
            step, status = step_of(y, G, w, r)
            if step is None:
                history.append(record(it, None, False, r, status))
                r *= 0.5
            else:
                y_new, new = measure(w + step)
                keep = better(cur, new)
                history.append(record(it, new, keep, r, None))
                if keep:
                    w, y, cur, G = w + step, y_new, new, None
                    if grows(new):
                        r = min(1.5 * r, 0.3)
                else:
                    r *= 0.5
            bar.update(1)
            if describe is not None:
                bar.set_postfix_str(f"{describe(cur)}, radius {r:.3g}", refresh=False)
            if early_stop and r < 1e-3:  # converged: steps this small change nothing
                break
    return w, y, cur, history


def _weights_law(w):
    return jnp.log(jnp.expm1(jnp.asarray(w)))


def _stop_law(w, duration, speed):
    """The :class:`~difffun.FreeFormStop` of the weights ``w`` at the law duration
    ``duration`` (s): its distance is the shape's own travel from ``speed`` (m/s)."""
    c = _weights_law(w)
    return _laws.FreeFormStop(
        c, float(_laws.FreeFormDeceleration(c, duration).travel(speed)))


def polish_min_peak(
    law, scenarios: Sequence[Scenario], *, on: str = "car1", iterations: int = 15,
    radius: float = 0.05, dt_save: float = 0.01, max_distance: float = 18.0,
    min_tension: float = 5e3, max_residual: float = 5e-3, margins=(0.005, 500.0, 3e-4),
    progress: bool | None = None, name: str = "SLP min-peak",
) -> PolishResult:
    """Lower the worst peak car acceleration of a ``FreeFormStop`` over ``scenarios``
    (the law on car 1 or, ``on="capstan"``, on the capstan's rim) by SLP, keeping its
    duration: every ``dt_save`` sample of both cars' acceleration is a row, the stop
    distances (≤ ``max_distance`` − margins[0], m), tensions (≥ ``min_tension`` +
    margins[1], N) and residual amplitudes (≤ ``max_residual`` − margins[2], m) are
    linearised constraints (a feasible point inside a margin is only asked to get no
    worse there); a step is kept only if measured feasible on the true limits and
    lower. Stops early when the trust radius falls below 1e-3. ``progress``: a
    progress bar on stderr named ``name``, one tick per iteration (True always, False
    never, None when stderr is a terminal)."""
    if not isinstance(law, _laws.FreeFormStop):
        raise DifffunInputError("polish_min_peak polishes a FreeFormStop law; got "
                                f"{type(law).__name__}")
    if on not in ("car1", "capstan"):
        raise DifffunInputError(f"polish_min_peak: on must be 'car1' or 'capstan'; "
                                f"got {on!r}")
    params, v0, speed = _common_speed(scenarios)
    opts = SolverOptions(rtol=1e-7, atol=1e-7, adjoint=diffrax.ForwardMode())
    duration = float(law.end_time(speed))
    n = law.coefficients.shape[0]

    def outputs(w):
        s = run_batch(_laws.FreeFormDeceleration(_weights_law(w), duration), params,
                      v0, on=on, dt_save=dt_save, options=opts,
                      duration=run_length(duration))
        m = metrics(s)
        acc = jnp.stack([s.car1_acceleration, s.car2_acceleration]).reshape(-1)
        ten = jnp.minimum(s.wire1_tension, s.wire2_tension).reshape(-1)
        dist = jnp.stack([m["car1_stop_distance"], m["car2_stop_distance"]]).reshape(-1)
        res = jnp.stack([m["car1_residual_amplitude"],
                         m["car2_residual_amplitude"]]).reshape(-1)
        return (acc, ten, dist, res), jnp.all(s.ok)

    fwd = jax.jit(outputs)
    jac = jax.jit(jax.jacfwd(lambda w: outputs(w)[0]))

    def measure(w):
        (acc, ten, dist, res), ok = fwd(jnp.asarray(w))
        y = tuple(np.asarray(q) for q in (acc, ten, dist, res))
        feas = bool(ok) and (y[1].min() >= min_tension and y[2].max() <= max_distance
                             and y[3].max() <= max_residual)
        # the worst limit's ratio − 1 (≤ 0: met; None where a car has not stopped)
        viol = np.max([min_tension / max(y[1].min(), 1.0), y[2].max() / max_distance,
                       y[3].max() / max_residual]) - 1.0
        return y, (feas, float(np.abs(y[0]).max()),
                   float(viol) if np.isfinite(viol) else None)

    def step_of(y, G, w, r):
        G = [np.asarray(g) for g in G]
        acc, ten, dist, res = y
        sel = np.abs(acc) > 0.6 * np.abs(acc).max()  # the rows that can become the peak
        rows = [np.hstack([G[0][sel], -np.ones((sel.sum(), 1))]),
                np.hstack([-G[0][sel], -np.ones((sel.sum(), 1))])]
        rhs = [-acc[sel], acc[sel]]
        t_ten, t_dist, t_res = _lp_targets(
            (min_tension + margins[1], max_distance - margins[0],
             max_residual - margins[2]), (min_tension, max_distance, max_residual),
            (ten.min(), dist.max(), res.max()), (False, True, True))
        limited = [(-G[1], ten - t_ten, ten < 3 * min_tension),
                   (G[2], t_dist - dist, np.ones(dist.size, bool)),
                   (G[3], t_res - res, np.ones(res.size, bool))]
        elastic = []
        for g, b, keep in limited:
            rows.append(np.hstack([g[keep], np.zeros((keep.sum(), 1))]))
            rhs.append(b[keep])
            elastic.append(np.full(keep.sum(), -1.0))
        e_col = np.concatenate([np.zeros(2 * sel.sum()), *elastic])[:, None]
        a_ub = np.hstack([np.concatenate(rows), e_col])
        return _trust_lp(np.concatenate([np.zeros(n), [1.0, 1e3]]), a_ub,
                         np.concatenate(rhs), w, r, 2)

    def record(it, state, accepted, r, status):
        feas, peak, viol = state if state is not None else (False, None, None)
        entry = {"iteration": it, "peak_acceleration": peak, "feasible": feas,
                 "violation": viol, "accepted": accepted, "radius": r}
        if status is not None:
            entry["lp_status"] = status
        return entry

    w = np.asarray(jax.nn.softplus(law.coefficients))
    y, cur = measure(w)
    w, y, (feas, peak, _), history = _trust_region(
        w, y, cur, iterations=iterations, radius=radius, jac=jac, step_of=step_of,
        measure=measure, grows=lambda new: True, record=record, early_stop=True,
        better=lambda cur, new: new[0] and (not cur[0] or new[1] < cur[1]),
        progress=progress, name=name,
        describe=lambda cur: f"peak {cur[1]:.4f} m/s^2, feasible {cur[0]}")
    return PolishResult(_stop_law(w, duration, speed), peak, feas, duration, law,
                        history, on)


def tail_shape(eps: float, plateau: float, tau: float, k: float, v0: float,
               n: int = 6001):
    """Samples (t s, deceleration m/s²) and the stop distance (m) of the start shape of
    :func:`shortest_stop`: a C2 smooth step over ``eps`` s, a plateau of ``plateau``
    s, and a ramp-down over ``tau`` s as (1 − x)^k (1 + kx), x ∈ [0, 1] (C1 at its
    start, ∝ (T − t)^k at the end), normalised to ∫a dt = v0. The deceleration tapers
    to nearly zero while the car still creeps, so the friction release at the stop is
    slow."""
    t_end = eps + plateau + tau
    t = np.linspace(0.0, t_end, n)
    x = np.clip((t - eps - plateau) / tau, 0.0, 1.0)
    a = np.asarray(_smoothstep(t / eps)) * (1 - x) ** k * (1 + k * x)
    a = a * v0 / np.trapezoid(a, t)
    return t, a, float(np.trapezoid(t * a, t))


def _stretched_tail(shape, duration: float, speed: float):
    """:func:`tail_shape` of ``shape`` from ``speed`` (m/s) stretched in time to
    ``duration`` s: (t, deceleration, stop distance), the deceleration unscaled (any
    scale fits) and the distance grown with the time, as :func:`fit_free_form_stop`
    takes a start."""
    t, a, d = tail_shape(*shape, v0=speed)
    stretch = float(duration) / t[-1]
    return t * stretch, a, d * stretch


_STOPS = ("car1_stop_distance", "car2_stop_distance")
_RESIDUALS = ("car1_residual_amplitude", "car2_residual_amplitude")


def _lp_targets(targets, limits, current, upper):
    """The limits the LP asks for, one per constrained quantity: the tightened
    ``targets`` (limit ∓ margin), except that a point which meets every true limit
    but sits inside a margin is asked there only to get no worse (its current worst
    value), so that it is not forced to trade its objective for the margin.
    ``upper[i]`` says whether quantity i has an upper limit (a peak, a distance, a
    residual) or a lower one (a tension); ``current`` is its worst value now."""
    quantities = list(zip(targets, limits, current, upper, strict=True))
    if not all(c <= lim if up else c >= lim for _, lim, c, up in quantities):
        return tuple(targets)
    return tuple(min(lim, max(t, c)) if up else max(lim, min(t, c))
                 for t, lim, c, up in quantities)


def _stop_slp(params, v0, speed, n, duration, *, on, iterations, limits, margins,
              radius, dt_save, start, seed=None, progress=None):
    """One :func:`shortest_stop` run at a fixed law duration T (``limits`` already
    guarded). ``seed``: the start as samples (t, deceleration, stop distance) on
    [0, duration] (:func:`_resampled`) instead of the :func:`tail_shape` ``start``.

    The residual limit comes in once the comfort limits (acceleration, jerk, tension)
    hold: until then the LP has no residual rows and a step is judged on the comfort
    limits alone; from then on it keeps them and lowers the residual until it is
    within its limit, then the stop. Pursued from the (infeasible) start, the residual
    rows held the capstan law at 1.27x its limits for 90 iterations (the study's part
    4, 2026-12-17)."""
    max_acc, max_jerk, min_tension, max_residual = limits
    opts = SolverOptions(rtol=1e-7, atol=1e-7, adjoint=diffrax.ForwardMode())

    def outputs(w):
        s = run_batch(_laws.FreeFormDeceleration(_weights_law(w), duration), params,
                      v0, on=on, dt_save=dt_save, options=opts,
                      duration=run_length(duration))
        # the stop and residual metrics alone (NaN for a car that has not stopped),
        # not all 13
        m = metrics(s, _STOPS + _RESIDUALS)
        y = jnp.stack([s.car1_acceleration, s.car2_acceleration, s.car1_jerk,
                       s.car2_jerk, jnp.minimum(s.wire1_tension, s.wire2_tension)])
        d = jnp.stack([m[k] for k in _STOPS]).reshape(-1)
        res = jnp.stack([m[k] for k in _RESIDUALS]).reshape(-1)
        return (y, d, res), (jnp.all(s.ok) & jnp.all(jnp.isfinite(d))
                             & jnp.all(jnp.isfinite(res)))

    fwd = jax.jit(outputs)
    jac = jax.jit(jax.jacfwd(lambda w: outputs(w)[0]))

    def worst(y):
        """The worst peak car acceleration and peak jerk of ``y`` (the samples' and
        their peaks' parabolic vertices, :func:`_peak_vertices`) and its least
        tension."""
        return (max(np.abs(y[:2]).max(), _peak_vertices(y[:2])[0].max(initial=0.0)),
                max(np.abs(y[2:4]).max(), _peak_vertices(y[2:4])[0].max(initial=0.0)),
                y[4].min())

    def comfort(acc, jerk, ten):
        """The worst of the acceleration, jerk and tension limits' ratios (≤ 1: met)."""
        return max(acc / max_acc, jerk / max_jerk, min_tension / max(ten, 1.0))

    def measure(w):
        (y, d, res), ok = fwd(jnp.asarray(w))
        y, d, res = np.asarray(y), np.asarray(d), np.asarray(res)
        acc, jerk, ten = worst(y)
        v_comfort, v_res = comfort(acc, jerk, ten), res.max() / max_residual
        viol = max(v_comfort, v_res)
        return (y, d, res), {"ok": bool(ok), "feasible": bool(ok) and viol <= 1.0,
                             "distance": float(d.max()), "violation": viol,
                             "comfort_violation": v_comfort,
                             "residual_violation": v_res,
                             "values": (float(acc), float(jerk), float(ten),
                                        float(res.max()))}

    targets = (max_acc - margins[0], max_jerk - margins[1], min_tension + margins[2],
               max_residual - margins[3])

    def step_of(yd, G, w, r):
        (y, d, res), (G, Gd, Gr) = yd, (np.asarray(g) for g in G)
        cur = (*worst(y), res.max())
        # Once the comfort limits hold, their targets are those of a feasible point
        # (no worse than now inside a margin) whatever the residual; the residual's
        # are its own.
        tg = (*_lp_targets(targets[:3], limits[:3], cur[:3], (True, True, False)),
              *_lp_targets(targets[3:], limits[3:], cur[3:], (True,)))
        comfort_holds = comfort(*cur[:3]) <= 1.0
        residual_phase = comfort_holds and cur[3] > limits[3]
        rows, rhs = [], []
        for q, lim in ((slice(0, 2), tg[0]), (slice(2, 4), tg[1])):
            yy, gg = y[q].reshape(-1), G[q].reshape(-1, n)
            sel = np.abs(yy) > 0.5 * lim  # the rows that can become active
            rows += [gg[sel], -gg[sel]]
            rhs += [lim - yy[sel], lim + yy[sel]]
            p, gp = _peak_vertices(y[q], G[q])  # the peaks between the samples
            sel = p > 0.5 * lim
            rows.append(gp[sel])
            rhs.append(lim - p[sel])
        yy, gg = y[4].reshape(-1), G[4].reshape(-1, n)
        sel = yy < 3 * tg[2]
        rows.append(-gg[sel])
        rhs.append(yy[sel] - tg[2])
        n_comfort = sum(len(x) for x in rhs)
        if comfort_holds:  # every car's residual amplitude in every scenario
            rows.append(Gr)
            rhs.append(tg[3] - res)
        a_ub = np.concatenate(rows)
        # Variables (Δw, z, e): z ≥ every car's linearised stop distance − (max d − 1 m)
        # (the epigraph of the worst stop; z ≥ 0), e the elastic slack of the limits;
        # while only the residual is violated, the comfort rows are hard (they hold at
        # Δw = 0) and the slack is the residual's alone: with a shared slack the LP
        # traded the comfort limits for the residual, and every such step was
        # rejected.
        slack = -np.ones(a_ub.shape[0])
        if residual_phase:
            slack[:n_comfort] = 0.0
        a_ub = np.hstack([a_ub, np.zeros((a_ub.shape[0], 1)), slack[:, None]])
        a_ub = np.vstack([a_ub, np.hstack([Gd, -np.ones((d.size, 1)),
                                           np.zeros((d.size, 1))])])
        b_ub = np.concatenate([*rhs, (d.max() - 1.0) - d])
        return _trust_lp(np.concatenate([np.zeros(n), [1.0, 1e3]]), a_ub, b_ub, w, r, 2)

    def key(state):  # the comfort limits first, then the residual
        return (max(state["comfort_violation"], 1.0), state["residual_violation"])

    def better(cur, new):  # feasible and shorter, or (both infeasible) less violating
        return new["ok"] and (
            (new["feasible"]
             and (not cur["feasible"] or new["distance"] < cur["distance"]))
            or (not cur["feasible"] and not new["feasible"] and key(new) < key(cur)))

    def record(it, state, accepted, r, status):
        if state is None:
            return {"iteration": it, "distance": None, "violation": None,
                    "comfort_violation": None, "residual_violation": None,
                    "peak_acceleration": None, "peak_jerk": None, "min_tension": None,
                    "residual": None, "accepted": accepted, "radius": r,
                    "lp_status": status}
        acc, jerk, ten, res = state["values"]
        return {"iteration": it, "distance": state["distance"],
                "violation": state["violation"],
                "comfort_violation": state["comfort_violation"],
                "residual_violation": state["residual_violation"],
                "peak_acceleration": acc, "peak_jerk": jerk, "min_tension": ten,
                "residual": res, "accepted": accepted, "radius": r}

    if seed is None:
        seed = _stretched_tail(start, duration, speed)
    start_law = fit_free_form_stop(seed[0], seed[1], n, seed[2])
    w = np.asarray(jax.nn.softplus(start_law.coefficients))
    y, state = measure(w)
    w, y, state, history = _trust_region(
        w, y, state, iterations=iterations, radius=radius, jac=jac, step_of=step_of,
        measure=measure, better=better,
        grows=lambda new: new["comfort_violation"] <= 1.0, record=record,
        early_stop=False, progress=progress, name=f"SLP stop at T = {duration:g} s",
        describe=lambda st: f"stop {st['distance']:.3f} m, feasible {st['feasible']}")
    return (PolishResult(_stop_law(w, duration, speed), state["distance"],
                         state["feasible"], duration, start_law, history, on),
            state["violation"])


def _resampled(law, duration: float, speed: float, n: int = 6001):
    """``law``'s deceleration sampled on [0, ``duration``] s (cut there, or zero after
    the law's end), scaled to ∫a dt = ``speed`` (m/s): (t, deceleration, its stop
    distance ∫t·a dt), a start for :func:`_stop_slp` at that duration."""
    t = np.linspace(0.0, float(duration), n)
    a = np.maximum(-np.asarray(law.profile(jnp.asarray(t), speed).acceleration), 0.0)
    a = a * speed / np.trapezoid(a, t)
    return t, a, float(np.trapezoid(t * a, t))


#: :func:`shortest_stop`'s defaults for each place ``on`` (``difffun tune --problem
#: shortest-stop`` uses the same). ``start``: the start shape (ramp-in s, plateau s,
#: ramp-down s, exponent): a law on car 1 starts faster; a law on the capstan ramps
#: in over 3.5 s, since the capstan's start is what sets the cars ringing. On the
#: capstan, 150 weights and warm starts from T = 12 s down to 9.5 s, with the limits
#: tightened by 0.3%: the SLP sees the peaks between its samples (their parabolic
#: vertices), and the law's jerk peak at 1 ms / rtol 1e-9 was 0.06% above its 10 ms
#: one (``bench_slp.json``, 2026-12-17). On car 1, T = 12 and 13 s, each from the
#: start shape, and 1%.
_STOP_DEFAULTS = {
    "car1": {"start": (2.5, 0.5, 8.0, 3), "coefficients": 20,
             "durations": (12.0, 13.0), "iterations": 40, "guard": 0.01,
             "warm_start": False},
    "capstan": {"start": (3.5, 0.0, 8.5, 3), "coefficients": 150,
                "durations": (12.0, 11.0, 10.0, 9.5), "iterations": 30,
                "guard": 0.003, "warm_start": True},
}


def stop_settings(on: str, **given) -> dict:
    """:func:`shortest_stop`'s settings at the place ``on`` (``"car1"`` or
    ``"capstan"``): ``start``, ``coefficients``, ``durations``, ``iterations``,
    ``guard`` and ``warm_start`` as given, the place's defaults where a value is None
    or left out (what :func:`shortest_stop` and ``difffun tune --problem
    shortest-stop`` run)."""
    if not isinstance(on, str) or on not in _STOP_DEFAULTS:
        raise DifffunInputError(f"shortest_stop: on must be one of "
                                f"{sorted(_STOP_DEFAULTS)}; got {on!r}")
    unknown = set(given) - set(_STOP_DEFAULTS[on])
    if unknown:
        raise DifffunInputError(f"stop_settings: unknown settings {sorted(unknown)}; "
                                f"the settings are {list(_STOP_DEFAULTS[on])}")
    chosen = {k: v if given.get(k) is None else given[k]
              for k, v in _STOP_DEFAULTS[on].items()}
    for k in ("start", "durations"):  # sequences as tuples, given or not
        chosen[k] = tuple(chosen[k])
    return chosen


def shortest_stop(
    scenarios: Sequence[Scenario], *, on: str = "car1", coefficients: int | None = None,
    durations: Sequence[float] | None = None, iterations: int | None = None,
    max_acceleration: float = 0.5, max_jerk: float = 1.0, min_tension: float = 5e3,
    max_residual: float = 5e-3, margins=(0.003, 0.01, 200.0, 2e-4),
    guard: float | None = None, radius: float = 0.1,
    dt_save: float = 0.01, start=None, warm_start: bool | None = None,
    progress: bool | None = None,
) -> PolishResult:
    """The shortest comfortable stop over ``scenarios``: the least worst stop distance
    of both cars (m) with every car's peak acceleration ≤ ``max_acceleration``
    (m/s²), peak jerk ≤ ``max_jerk`` (m/s³), both tensions ≥ ``min_tension`` (N)
    and both cars' residual oscillation amplitudes after the law's end ≤
    ``max_residual`` (m), in every scenario.

    The law is imposed where ``on`` says: ``"car1"`` (through the planner: car 1
    follows it exactly, car 2 gets the capstan's motion through its wire) or
    ``"capstan"`` (the capstan's rim follows it, both cars through their wires; with
    enough weights this gives the shorter stops).

    For each law duration T in ``durations`` (s): start from :func:`tail_shape`
    (``start`` = ramp-in s, plateau s, ramp-down s, exponent; default per ``on``)
    stretched to T and fitted by ``coefficients`` B-spline weights, then
    ``iterations`` SLP steps on every ``dt_save`` sample of both cars' acceleration
    and jerk and both tensions, on both cars' residual amplitudes, and on both cars'
    stop distances (the LP minimises the worst of them, linearised), with the limits
    tightened by ``margins`` (m/s², m/s³, N, m) for the LP, except that a point
    which meets the true limits but not a margin is only asked to get no worse
    there. Each step is re-simulated and kept only if measured better (feasible and
    shorter, or less violating: the comfort limits first, then the residual, whose
    rows the LP gets once the comfort limits hold). The shortest feasible result is
    returned (the least violating if none is feasible). With ``warm_start``, each
    duration after the first starts instead from the result of the one before it,
    its deceleration cut at (or extended with zero to) the new duration and refitted:
    a run at a long T becomes feasible in few steps, and its law then starts the
    short T near the limits (on the capstan, T = 12 s then 9.5 s: the 12 s law's
    deceleration after 9.5 s was 0.04% of it, 2026-12-17). The result before is used
    feasible or not.

    The SLP sees the signals every ``dt_save`` s and, for the acceleration and jerk,
    the peaks between the samples by each sampled peak's parabolic vertex
    (:func:`_peak_vertices`: on a capstan law at 10 ms samples the jerk peak was
    0.34% below its 1 ms value, the vertex 0.06%). The optimum pushes many peaks to
    the limit at once, so ``guard`` tightens the acceleration, jerk and residual
    limits by that fraction for the whole run, ``feasible`` included, so that a
    feasible result meets the true limits when it is sampled finer and solved more
    tightly (1 ms, rtol 1e-9).

    ``start``, ``coefficients``, ``durations``, ``iterations``, ``guard`` and
    ``warm_start`` left at None take the defaults of the place ``on``
    (:func:`stop_settings`): on car 1, 20 weights, T = 12 and 13 s each from the
    start shape, 40 iterations at each, a 1% guard; on the capstan, 150 weights, T =
    12, 11, 10 and 9.5 s with warm starts, 30 iterations at each, a 0.3% guard (a few
    minutes on 2 cores for the paper's nine scenarios). ``difffun tune
    --problem shortest-stop`` runs these defaults.

    ``progress``: a progress bar on stderr per duration, one tick per SLP iteration
    (True always, False never, None when stderr is a terminal).
    """
    chosen = stop_settings(on, start=start, coefficients=coefficients,
                           durations=durations, iterations=iterations, guard=guard,
                           warm_start=warm_start)
    start, coefficients, durations, iterations, guard, warm_start = (
        chosen[k] for k in ("start", "coefficients", "durations", "iterations",
                            "guard", "warm_start"))
    if not durations or any(not T > 0 for T in durations):
        raise DifffunInputError("shortest_stop: durations must be > 0 s")
    if coefficients < 4 or iterations < 0:
        raise DifffunInputError("shortest_stop: coefficients >= 4 and iterations >= 0")
    if not max_residual > 0:
        raise DifffunInputError(f"shortest_stop: max_residual must be > 0 m; got "
                                f"{max_residual}")
    if len(margins) != 4:
        raise DifffunInputError("shortest_stop: margins are four numbers (m/s^2, "
                                f"m/s^3, N, m); got {tuple(margins)}")
    if not 0.0 <= guard < 1.0:
        raise DifffunInputError(f"shortest_stop: guard is a fraction in [0, 1); got "
                                f"{guard}")
    params, v0, speed = _common_speed(scenarios)
    limits = (max_acceleration * (1 - guard), max_jerk * (1 - guard), min_tension,
              max_residual * (1 - guard))
    runs = []
    for T in durations:
        seed = (_resampled(runs[-1][0].law, T, speed) if warm_start and runs else None)
        runs.append(_stop_slp(params, v0, speed, coefficients, float(T), on=on,
                              iterations=iterations, limits=limits, margins=margins,
                              radius=radius, dt_save=dt_save, start=start, seed=seed,
                              progress=progress))
    feasible = [r for r, _ in runs if r.feasible]
    if feasible:
        return min(feasible, key=lambda r: r.value)
    return min(runs, key=lambda rv: rv[1])[0]


#: The start shape of :func:`lowest_peak` (ramp-in s, plateau s, ramp-down s,
#: exponent: 14 s, a 19.0 m stop from 3 m/s, beyond the 18 m limit; the first SLP step
#: brings it in). Trial runs of 2026-12-24, not kept as artefacts (nine scenarios, 150
#: weights, 30 iterations): this shape and (3, 4, 7, 2) both 0.3127 m/s²; (3, 4, 6, 2)
#: at 13 s 0.3289; (3, 6, 6, 3) at 15 s (19.5 m) found no feasible step.
_PEAK_START = (3.0, 5.0, 6.0, 2)


def lowest_peak(
    scenarios: Sequence[Scenario], *, on: str = "capstan",
    coefficients: Sequence[int] = (150, 300), iterations: Sequence[int] = (30, 15),
    duration: float | None = None, start=_PEAK_START, max_distance: float = 18.0,
    min_tension: float = 5e3, max_residual: float = 5e-3, residual_guard: float = 0.01,
    radius: float = 0.1, dt_save: float = 0.01, progress: bool | None = None,
) -> PolishResult:
    """The lowest worst peak car acceleration over ``scenarios`` with both cars
    stopping within ``max_distance`` (m), both tensions ≥ ``min_tension`` (N) and
    both residual amplitudes ≤ ``max_residual`` (m), for a law imposed ``on`` the
    capstan's rim (default) or car 1, from a designed start and no gradient descent.

    The start is :func:`tail_shape` (``start``) stretched to ``duration`` s (default:
    14 s for an 18 m limit at 3 m/s, in proportion to ``max_distance`` / speed, so
    that the start stops 5% beyond the limit) and fitted by ``coefficients[0]``
    B-spline weights (the fit ends near that duration, e.g. 13.96 s for 14 s); the SLP
    keeps the fitted law's duration; then one stage per entry of
    ``coefficients`` / ``iterations``: :func:`polish_min_peak` for that many
    iterations, each stage after the first from the result of the one before refitted
    by its number of weights (same duration and stop distance: the finer weights let
    the LP shape the law where the coarser ones could not). The SLP works on the
    residual limit tightened by ``residual_guard`` (a fraction) so that the law meets
    the true limit when sampled finer and solved more tightly; ``feasible`` is of that
    tightened limit. Returns the lowest feasible stage's result (the last stage's if
    none is feasible); ``history`` holds every stage's iterations, each entry with its
    ``stage`` and ``coefficients``. ``progress``: a progress bar on stderr per stage,
    one tick per SLP iteration (True always, False never, None when stderr is a
    terminal).

    On the paper's nine scenarios (cases A, B, C × 0, 75, 150 passengers) the
    README's tuning section has what the defaults reach (`difffun tune --one-law`,
    ``experiments/results/bench_slp.json``) against the law on car 1
    (:func:`~difffun.tune_stop`).
    """
    if on not in ("car1", "capstan"):
        raise DifffunInputError(f"lowest_peak: on must be 'car1' or 'capstan'; got "
                                f"{on!r}")
    coefficients, iterations = list(coefficients), list(iterations)
    if not coefficients or len(coefficients) != len(iterations):
        raise DifffunInputError(
            "lowest_peak: coefficients and iterations are one number per stage, of one "
            f"length; got {coefficients} and {iterations}")
    if any(int(n) < 4 for n in coefficients) or any(int(k) < 0 for k in iterations):
        raise DifffunInputError("lowest_peak: coefficients >= 4 and iterations >= 0 "
                                "per stage")
    if not max_distance > 0 or not max_residual > 0 or not (
            duration is None or duration > 0):
        raise DifffunInputError("lowest_peak: duration (s), max_distance (m) and "
                                "max_residual (m) must be > 0")
    if not 0.0 <= residual_guard < 1.0:
        raise DifffunInputError(f"lowest_peak: residual_guard is a fraction in [0, 1); "
                                f"got {residual_guard}")
    _, _, speed = _common_speed(scenarios)
    if duration is None:
        duration = 14.0 * (max_distance / 18.0) * (3.0 / speed)
    t, a, d = _stretched_tail(start, duration, speed)
    law = first = fit_free_form_stop(t, a, int(coefficients[0]), d)
    best, history = None, []
    for stage, (n, its) in enumerate(zip(coefficients, iterations, strict=True)):
        if stage:  # the stage before's law refitted by this stage's weights
            law = fit_free_form_stop(
                *_resampled(law, float(law.end_time(speed)), speed)[:2], int(n),
                float(law.distance))
        res = polish_min_peak(law, scenarios, on=on, iterations=int(its),
                              radius=radius, dt_save=dt_save, max_distance=max_distance,
                              min_tension=min_tension,
                              max_residual=max_residual * (1.0 - residual_guard),
                              progress=progress,
                              name=f"SLP min-peak stage {stage + 1} ({int(n)} weights)")
        history += [{**h, "stage": stage, "coefficients": int(n)} for h in res.history]
        law = res.law
        if best is None or not best.feasible or (res.feasible
                                                 and res.value < best.value):
            best = res
    return dataclasses.replace(best, start=first, history=history)

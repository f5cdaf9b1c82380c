"""Tuning: the gradient of the full objective, and that tuning improves a law."""

import jax
import jax.numpy as jnp
import pytest

import difffun as df
from difffun._tune import min_peak_acceleration_problem, shortest_stop_problem, tune, tuning_objective


def _scenarios(cases="AC", loads=(0.0, 150.0)):
    return [df.Scenario(*df.paper_case(c, passengers_1=n)) for c in cases for n in loads]


def test_gradient_of_the_full_tuning_objective_matches_finite_differences():
    """Augmented Lagrangian (worst case over 4 scenarios, 3 constraints, nonzero
    multipliers) through the vmapped planner: AD vs a central difference."""
    obj = tuning_objective(df.Cycloidal(13.0), _scenarios(), min_peak_acceleration_problem())
    lam = [jnp.full(obj.n_scenarios, 0.3) for _ in range(3)]
    (L, aux), grad = jax.jit(obj.value_and_grad)(obj.u0, lam, 10.0)
    f = jax.jit(lambda u: obj.lagrangian(u, lam, 10.0)[0])
    u = obj.u0[0]
    h = 1e-5  # a fixed step, in log(duration)
    fd = (f([u + h]) - f([u - h])) / (2 * h)
    assert float(grad[0]) == pytest.approx(float(fd), rel=1e-4)
    assert abs(float(fd)) > 1.0  # the objective really depends on the parameter


def test_tuning_shortens_the_stop_under_comfort_limits():
    """Formulation 2 with a one-parameter law: from a long, comfortable 16 s cycloidal
    stop, tuning shortens it while keeping the limits (peak acceleration 0.5 m/s²)."""
    start = df.Cycloidal(16.0)
    problem = shortest_stop_problem(max_acceleration=0.5, max_jerk=10.0)
    res = tune(start, _scenarios("C", (0.0,)), problem, steps=30, progress=False)
    assert res.feasible
    assert res.objective < 24.0 - 2.0  # 16 s cycloid from 3 m/s stops in 24 m
    assert res.constraints["peak_acceleration"] <= 0.5
    assert len(res.history["objective"]) == 31

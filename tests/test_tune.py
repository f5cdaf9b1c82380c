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


def test_fit_free_form_stop_fits_a_shape_and_keeps_its_distance():
    """The warm-start fit: a smooth plateau shape is reproduced by the B-spline, the
    law stops in exactly the distance asked for, and its duration is the shape's."""
    import numpy as np

    from difffun._tune import fit_free_form_stop

    t = np.linspace(0.0, 12.5, 2501)

    def smoothstep(x):
        x = np.clip(x, 0, 1)
        return x**3 * (10 - 15 * x + 6 * x * x)

    y = smoothstep(t / 2.0) * (1 - smoothstep((t - 9.5) / 3.0))
    y = y * 3.0 / np.trapezoid(y, t)
    distance = float(np.trapezoid(t * y, t))  # the shape's own stop distance from 3 m/s
    law = fit_free_form_stop(t, y, 20, distance)
    assert law.coefficients.shape == (20,)
    assert float(law.travel(3.0)) == pytest.approx(distance, rel=1e-12)
    assert float(law.end_time(3.0)) == pytest.approx(12.5, rel=0.02)  # a fit, not exact
    stretch = float(law.end_time(3.0)) / 12.5
    a = -np.asarray(law.kinematics(jnp.asarray(t * stretch), 3.0).acceleration)
    assert np.max(np.abs(a - y)) < 0.05 * np.max(y)
    with pytest.raises(df.DifffunInputError, match="positive deceleration"):
        fit_free_form_stop(t, np.zeros_like(t), 8, 17.0)
    with pytest.raises(df.DifffunInputError, match="1-D samples"):
        fit_free_form_stop(t, y[:-1], 8, 17.0)

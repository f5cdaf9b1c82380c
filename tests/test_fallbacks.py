"""No silent numerical fallbacks (issue 12, C.7): each is reported and tested.

(The identification part of C.7, a singular information matrix, is in
tests/test_long_logs.py.)
"""

import warnings

import jax.numpy as jnp
import numpy as np
import pytest

import difffun as df


# ---- the tension-only planner's floor


def test_tension_only_planner_reports_a_law_it_cannot_follow():
    """Case A, 3 m/s² on car 2: the law needs wire 2 to push. The wire force is held at
    the floor (25 N) and the car cannot follow the law; the old code said nothing."""
    p, v0 = df.paper_case("A", tension_only=True)
    with pytest.warns(df.LawNotFollowedWarning, match="tension-only floor"):
        sol = df.plan(p, v0, df.ConstantDeceleration(3.0), car=2)
    assert not bool(sol.law_followed)
    floor = 0.25 * float(p.slack_force_scale)
    assert float(np.min(sol.wire2_tension)) == pytest.approx(floor, rel=1e-9)
    # (under jit the flag is the same value of the same compiled program: the eager
    # call above runs _run, a jitted function; no second compile here.)


def test_a_feasible_tension_only_plan_is_followed_without_warning():
    p, v0 = df.paper_case("A", tension_only=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error", df.LawNotFollowedWarning)
        sol = df.plan(p, v0, df.ConstantDeceleration(0.25), car=2)
    assert bool(sol.law_followed)
    assert float(np.min(sol.wire2_tension)) > 1e3


# ---- tune: a NaN gradient is not replaced by zero


def test_tune_skips_and_reports_non_finite_gradients():
    """An objective whose gradient is NaN (sqrt at 0 times a zero derivative): the
    old loop replaced the NaN by 0 and carried on as if nothing happened."""
    p, v0 = df.paper_case("C")
    problem = df.TuneProblem(
        objective=lambda sol: jnp.sqrt(jnp.abs(sol.car1_position[..., 0]))
        + df.objectives.peak_acceleration(sol, 2, smooth=True),
        report=lambda sol: df.objectives.peak_acceleration(sol, 2),
    )
    law = df.Cycloidal(12.0)
    with pytest.warns(df.NonFiniteGradientWarning, match="2 of 2 tuning steps"):
        res = df.tune(law, [df.Scenario(p, v0)], problem, steps=2, on="capstan",
                      duration=14.0, dt_save=0.1, progress=False)
    assert res.skipped_steps == 2
    assert res.history["finite_gradient"][:2] == [False, False]
    # nothing was applied: the law is the starting one
    assert float(res.law.duration) == pytest.approx(12.0, rel=1e-12)


# ---- tune_gains: a failed closed-loop solve is not a loss value


def test_tune_gains_refuses_when_every_closed_loop_solve_fails():
    p, v0 = df.paper_case("C")
    ref = df.plan(p, v0, df.Polynomial4567(12.0)).capstan_law()

    def drive_of(g):
        return df.ClosedLoop(df.SpeedPI(ref, kp=g["kp"], ki=g["ki"]))

    def loss(sols):
        return jnp.max(jnp.abs(sols.capstan_speed))

    starved = df.SolverOptions(max_steps=4)  # every solve stops at max_steps
    with pytest.warns(df.DifffunWarning, match="failed"):
        with pytest.raises(df.SimulationError, match="no step"):
            df.tune_gains(drive_of, {"kp": 2e5, "ki": 4e5}, [df.Scenario(p, v0)],
                          loss, steps=2, duration=2.0, dt_save=0.1, options=starved)

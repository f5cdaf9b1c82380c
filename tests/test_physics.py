"""Round trip, power balance, rest, mirror symmetry, convergence."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import TIGHT

import difffun as df


@pytest.mark.parametrize("case", "ABC")
def test_round_trip_plan_then_forward(case):
    """The planner's capstan law, fed to the forward model, reproduces car 1's law."""
    params, v0 = df.paper_case(case)
    law = df.ConstantDeceleration(0.25)
    planned = df.plan(params, v0, law, dt_save=0.002, options=TIGHT)
    replay = df.simulate(params, v0, planned.capstan_law(), dt_save=0.002, options=TIGHT)
    imposed = law.kinematics(replay.t, v0).position
    err1 = np.max(np.abs(np.asarray(replay.car1_position - imposed)))
    err2 = np.max(np.abs(np.asarray(replay.car2_position - planned.car2_position)))
    assert err1 <= 1e-5
    assert err2 <= 1e-5


@pytest.mark.parametrize(
    "run",
    ["forward", "planner", "torque"],
)
def test_power_balance_closes_with_rho_zero(run):
    # case C: with a torque drive the cars keep moving, and case A's 39 m wire 2
    # would reach the capstan within the 24 s
    params, v0 = df.paper_case("C", wire_mass_per_length=0.0)
    if run == "forward":
        sol = df.simulate(params, v0, df.Cycloidal(12.0), audit=True, options=TIGHT)
    elif run == "planner":
        sol = df.plan(params, v0, df.ConstantDeceleration(0.25), audit=True, options=TIGHT)
    else:
        m0 = df.initial_statics(params, v0).torque

        def torque(t, state, p):
            return m0 * (1.0 + 0.05 * jnp.sin(2.0 * t))

        sol = df.simulate(params, v0, torque, audit=True, options=TIGHT)
    bal = df.power_balance(sol)
    assert float(bal["relative_residual"]) <= 1e-6
    # and the balance is not trivially satisfied: energy did move around
    assert float(jnp.max(jnp.abs(bal["dissipated"]))) > 1e3


def test_power_balance_with_wire_mass_needs_the_mass_transfer_term():
    params, v0 = df.paper_case("B")  # rho = 6 kg/m
    sol = df.simulate(params, v0, df.Cycloidal(12.0), audit=True, options=TIGHT)
    bal = df.power_balance(sol)
    assert float(bal["relative_residual"]) <= 1e-6
    # without the mass-transfer term it would not close
    without = bal["residual"] + bal["mass_transfer"]
    assert float(jnp.max(jnp.abs(without))) / float(jnp.max(jnp.abs(bal["input"]))) > 1e-4


def test_at_rest_with_holding_torque_nothing_moves():
    params, _ = df.paper_case("C")
    hold = df.initial_statics(params, 0.0).torque
    sol = df.simulate(params, 0.0, lambda t, s, p: hold, options=TIGHT)
    for name in ("car1_position", "car2_position", "capstan_angle", "car1_speed"):
        assert float(jnp.max(jnp.abs(getattr(sol, name)))) < 1e-9, name
    np.testing.assert_allclose(
        np.asarray(sol.motor_torque), float(hold), rtol=0, atol=1e-9
    )


def _mirror(params):
    return params.replace(
        wire_length_1=params.wire_length_2,
        wire_length_2=params.wire_length_1,
        passengers_1=params.passengers_2,
        passengers_2=params.passengers_1,
    )


@pytest.mark.parametrize(
    "mode", [pytest.param("planner", marks=pytest.mark.slow), "capstan"]
)
def test_mirrored_scenario_gives_mirrored_results(mode):
    """Swap the cars (and so the direction): x1' = -x2, x2' = -x1, T1' = T2, M' = -M."""
    params, v0 = df.paper_case("C", passengers_1=150.0, passengers_2=20.0)
    params = params.replace(wire_length_1=400.0, wire_length_2=922.0)
    mirrored = _mirror(params)
    if mode == "planner":
        law = df.ConstantDeceleration(0.25)
        a = df.plan(params, v0, law, car=1, options=TIGHT)
        b = df.plan(mirrored, -v0, law, car=2, options=TIGHT)
    else:
        law = df.Cycloidal(10.0)
        a = df.simulate(params, v0, law, options=TIGHT)
        b = df.simulate(mirrored, -v0, law, options=TIGHT)
    close = dict(rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(b.car1_position, -a.car2_position, **close)
    np.testing.assert_allclose(b.car2_position, -a.car1_position, **close)
    np.testing.assert_allclose(b.car1_acceleration, -a.car2_acceleration, **close)
    np.testing.assert_allclose(b.capstan_angle, -a.capstan_angle, **close)
    np.testing.assert_allclose(b.wire1_tension, a.wire2_tension, rtol=1e-7, atol=1e-3)
    np.testing.assert_allclose(b.wire2_tension, a.wire1_tension, rtol=1e-7, atol=1e-3)
    np.testing.assert_allclose(b.motor_torque, -a.motor_torque, rtol=1e-7, atol=1e-2)


@pytest.mark.slow  # 19 s; convergence is also checked by the fixed-step 5th-order test
def test_halving_rtol_converges():
    """Each halving of rtol (= atol) shrinks the error against a tight reference.

    For an adaptive 5th-order method the global error scales roughly like the
    tolerance, so each halving should gain about a factor 2 (here 1.9-3.0 measured).
    """
    params, v0 = df.paper_case("A")
    law = df.Cycloidal(12.0)
    ref = df.simulate(params, v0, law, options=df.SolverOptions(rtol=1e-13, atol=1e-13))
    errors = []
    for rtol in (1e-6, 5e-7, 2.5e-7, 1.25e-7):
        sol = df.simulate(params, v0, law, options=df.SolverOptions(rtol=rtol, atol=rtol))
        errors.append(float(jnp.max(jnp.abs(sol.car2_position - ref.car2_position))))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 1.2) and np.all(ratios < 4.5), (errors, ratios)
    assert errors[0] / errors[-1] > 4.0, errors


def test_fixed_step_tsit5_converges_at_fifth_order():
    params, v0 = df.paper_case("C")
    law = df.Cycloidal(12.0)
    ref = df.simulate(params, v0, law, options=df.SolverOptions(rtol=1e-13, atol=1e-13))
    errs = []
    for dt in (0.04, 0.02):
        sol = df.simulate(params, v0, law, options=df.SolverOptions(fixed_dt=dt))
        errs.append(float(jnp.max(jnp.abs(sol.car2_position - ref.car2_position))))
    order = np.log2(errs[0] / errs[1])
    assert 4.0 < order < 6.5, (errs, order)


@pytest.mark.slow  # 17 s; secondary: the algebraic limit of the planner
def test_algebraic_planner_matches_the_ode_planner_as_wire_damping_vanishes():
    params, v0 = df.paper_case("C")
    law = df.Cycloidal(12.0)
    alg = df.plan(params.replace(wire_damping=0.0), v0, law, options=TIGHT)
    ode = df.plan(
        params.replace(wire_damping=1.0),
        v0,
        law,
        options=df.SolverOptions(rtol=1e-10, atol=1e-10, solver=__import__("diffrax").Kvaerno5()),
    )
    assert float(jnp.max(jnp.abs(alg.car2_position - ode.car2_position))) < 1e-4
    assert float(jnp.max(jnp.abs(alg.capstan_angle - ode.capstan_angle))) < 1e-4
    # σw = 0: the tension is exactly the one car 1 needs, so the law is followed
    req = df.model.required_tension_1(
        params, alg.car1_position, alg.car1_speed, alg.car1_acceleration
    )
    np.testing.assert_allclose(alg.wire1_tension, req, rtol=1e-9)


def test_torque_equals_capstan_equation_from_finite_differences():
    """M = I·Θ̈ + R(T1 − T2), with Θ̈ from differentiating the sampled capstan speed.

    The planner's ``motor_torque`` is checked against model.md's capstan equation with
    Θ̈ from a 6th-order central difference of the sampled ``capstan_speed`` (not the
    solver's ``capstan_acceleration``), and against the torque of the forward replay of
    the planner's capstan law (prescribed kinematics, a different drive).
    """
    params, v0 = df.paper_case("C")
    dt = 0.005
    sol = df.plan(params, v0, df.Cycloidal(12.0), dt_save=dt, options=TIGHT)
    t = np.asarray(sol.t)
    M = np.asarray(sol.motor_torque)
    scale = np.max(np.abs(M))
    R = float(params.capstan_radius)
    inertia = float(params.capstan_inertia) + float(params.wire_mass_per_length) * (
        float(params.wire_length_1) + float(params.wire_length_2)
    ) * R**2 / 2  # model.md: I = I_c + ρ(l01 + l02)R²/2
    w = np.asarray(sol.capstan_speed)
    acc = (
        -w[:-6] + 9 * w[1:-5] - 45 * w[2:-4] + 45 * w[4:-2] - 9 * w[5:-1] + w[6:]
    ) / (60 * dt)
    tension = np.asarray(sol.wire1_tension - sol.wire2_tension)[3:-3]
    m_fd = inertia * acc + R * tension
    # Not across the stop at 12 s, where the cycloid's snap steps (the stencil spans
    # it).
    away = np.abs(t[3:-3] - 12.0) > 4 * dt
    err_fd = np.max(np.abs(M[3:-3] - m_fd)[away]) / scale
    # Achieved 3.0e-7 of the 34 kN m peak, the same at dt 1, 2 and 5 ms (so not the
    # stencil's truncation but the solver's dense interpolation between its steps, which
    # the samples come from; tests/test_reference.py finds the torque itself right to
    # 1e-9); 3e-6 is 10x that. Leaving the wires' share out of I would
    # be 0.1 off, a wrong sign of R(T1 − T2) ~2.
    assert err_fd <= 3e-6, err_fd
    # The solver's Θ̈ column agrees with the same difference to 7.4e-7 rad/s².
    np.testing.assert_allclose(
        np.asarray(sol.capstan_acceleration)[3:-3][away], acc[away], rtol=0, atol=1e-5
    )
    # The forward replay of the planner's capstan motion gives the same torque.
    # Achieved 3.4e-5 at dt 5 ms (9e-5 at 2 ms): the replay's law is a cubic Hermite
    # table, whose acceleration is only piecewise linear; 3e-4 is ~10x that.
    replay = df.simulate(params, v0, sol.capstan_law(), dt_save=dt, options=TIGHT)
    err_replay = np.max(np.abs(np.asarray(replay.motor_torque) - M)) / scale
    assert err_replay <= 3e-4, err_replay


@pytest.mark.parametrize("name", ["capstan", "planner_car1", "planner_car2",
                                  "planner_algebraic", "torque", "closed_loop"])
def test_field_and_motion_equals_the_vector_field_and_the_motion(name):
    """``field_and_motion`` (the fast engine's last stage of a step, whose signals the
    peaks along the steps read) gives ``vector_field`` and ``motion`` to the bit,
    evaluated eagerly, at states off the trajectory. For CapstanKinematics it checks
    the field's derivation from the motion; the other drives' two methods are built
    from ``field_and_motion`` (or the default calls them), so there it checks the
    wiring: the order, the stacking and the Motion's fields."""
    from difffun._plant import model

    p, v0 = df.paper_case("B")
    law = df.Cycloidal(12.0)
    drive = {
        "capstan": df.CapstanKinematics(law),
        "planner_car1": df.Planner(df.ConstantDeceleration(0.25), car=1),
        "planner_car2": df.Planner(df.ConstantDeceleration(0.25), car=2),
        "planner_algebraic": df.Planner(law, algebraic=True),
        "torque": df.MotorTorque(lambda t, s, pp: 2.0e5 - 1.0e4 * t + 3e3 * s.v1),
        "closed_loop": df.ClosedLoop(df.SpeedPI(law)),
    }[name]
    st = model.initial_statics(p, v0)
    y0 = np.asarray(drive.initial_state(p, st, v0))
    rng = np.random.default_rng(7)
    for t in (0.0, 3.7, 11.9, 15.0):
        y = jnp.asarray(y0 + 0.01 * rng.normal(size=y0.shape))
        f, m = drive.field_and_motion(t, y, p, st, v0)
        np.testing.assert_array_equal(f, drive.vector_field(t, y, p, st, v0))
        ref = drive.motion(t, y, p, st, v0)
        for field, got, want in zip(ref._fields, m, ref, strict=True):
            np.testing.assert_array_equal(got, want, err_msg=field)


def test_a_subclass_overriding_the_field_gets_its_own_field_at_the_last_stage():
    """A drive subclass that overrides ``vector_field`` below a combined
    ``field_and_motion`` is not handed the parent's combined evaluation: the engine's
    ``field_and_motion`` falls back to the two methods."""
    from difffun._engine.drives import field_and_motion
    from difffun._plant import model

    class Doubled(df.CapstanKinematics):
        def vector_field(self, t, y, p, st, v0):
            return 2.0 * super().vector_field(t, y, p, st, v0)

    p, v0 = df.paper_case("A")
    st = model.initial_statics(p, v0)
    law = df.Cycloidal(12.0)
    plain, doubled = df.CapstanKinematics(law), Doubled(law)
    y = jnp.asarray(plain.initial_state(p, st, v0)) + 0.01
    f, _ = field_and_motion(doubled, 3.0, y, p, st, v0)
    np.testing.assert_array_equal(f, doubled.vector_field(3.0, y, p, st, v0))
    f_plain, _ = field_and_motion(plain, 3.0, y, p, st, v0)
    np.testing.assert_array_equal(f, 2.0 * f_plain)

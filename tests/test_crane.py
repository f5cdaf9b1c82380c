"""Properties of the gantry crane and its IDA-PBC controller (difffun.crane).

Every check is a property: an independent derivation, an invariant, a convergence
criterion from crane.md or an error message. Random states come from seeded numpy RNGs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import difffun.crane as crane
from difffun import DifffunInputError, SolverOptions

RNG_SEED = 20060724
#: One sample count for the runs with default solver options, so that they share one
#: compiled simulation (the CLI's default is the same).
N_SAMPLES = 2001


# ------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------


def _replace(module, **changes):
    return dataclasses.replace(module, **changes)


def _random_params(rng):
    return crane.CraneParams(
        cart_mass=rng.uniform(2.0, 20.0),
        payload_mass=rng.uniform(0.3, 3.0),
        drum_radius=rng.uniform(0.02, 0.1),
        drum_inertia=rng.uniform(0.001, 0.02),
        reference_length=rng.uniform(0.2, 1.0),
    )


def _random_state(rng, params):
    theta = rng.uniform(-1.2, 1.2)
    length = rng.uniform(0.3, 1.5)
    q = jnp.array([theta, rng.uniform(-2, 2), float(crane.drum_angle(params, length))])
    qdot = jnp.array(rng.normal(size=3) * np.array([1.0, 0.5, 5.0]))
    return q, crane.momenta(params, q, qdot)


def _random_gains(rng):
    a = rng.normal(size=(2, 2))
    return crane.CraneGains(
        K_x=rng.uniform(1, 100),
        K_phi=rng.uniform(0.01, 0.5),
        K_v=a @ a.T * np.array([[5.0, 0.3], [0.3, 0.02]]) + np.diag([1.0, 0.01]),
    )


def _lagrangian(params, q, qdot):
    """L = T − V written independently, from Cartesian positions (not from M(q))."""
    theta, x, phi = q
    theta_d, x_d, phi_d = qdot
    m, mc, r, ip, g = (
        params.payload_mass,
        params.cart_mass,
        params.drum_radius,
        params.drum_inertia,
        params.gravity,
    )
    length = params.reference_length + r * phi
    length_d = r * phi_d
    vx = x_d + length_d * jnp.sin(theta) + length * theta_d * jnp.cos(theta)
    vy = -length_d * jnp.cos(theta) + length * theta_d * jnp.sin(theta)
    kinetic = 0.5 * mc * x_d**2 + 0.5 * m * (vx**2 + vy**2) + 0.5 * ip * phi_d**2
    height = -length * jnp.cos(theta)
    return kinetic - m * g * height


def _euler_lagrange_acceleration(params, q, qdot, u):
    """q̈ from d/dt ∂L/∂q̇ − ∂L/∂q = G u, by jax.hessian / jax.jacobian."""
    mass = jax.hessian(_lagrangian, argnums=2)(params, q, qdot)
    dl_dq = jax.grad(_lagrangian, argnums=1)(params, q, qdot)
    mixed = jax.jacobian(jax.grad(_lagrangian, argnums=2), argnums=1)(params, q, qdot)
    rhs = dl_dq - mixed @ qdot + crane.INPUT_MATRIX @ u
    return jnp.linalg.solve(mass, rhs)


# ------------------------------------------------------------------------------------
# parameters and errors
# ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, unit",
    [
        ("cart_mass", "kg"),
        ("payload_mass", "kg"),
        ("drum_radius", "m"),
        ("drum_inertia", "kg m\\^2"),
        ("gravity", "m/s\\^2"),
    ],
)
def test_params_reject_non_positive_values(field, unit):
    with pytest.raises(DifffunInputError, match=f"{field} must be > 0 {unit}"):
        crane.crane_params(**{field: 0.0})
    with pytest.raises(DifffunInputError, match=f"{field} is NaN"):
        crane.crane_params(**{field: float("nan")})


def test_params_unknown_name_suggests_the_right_one():
    with pytest.raises(DifffunInputError, match="did you mean 'payload_mass'"):
        crane.crane_params(payload_mas=1.0)


def test_bad_values_are_caught_eagerly_under_jit_and_under_vmap():
    run = crane.slide_run(1)
    gains = crane.default_gains(run.params, run.target)
    bad = _replace(run, params=run.params.replace(payload_mass=-1.0))
    msg = "payload_mass must be > 0 kg"
    with pytest.raises(DifffunInputError, match=msg):
        crane.simulate(bad, gains, t1=0.1, n_samples=3)
    with pytest.raises(RuntimeError, match=msg):
        jax.jit(lambda s: s.validate().params.payload_mass)(bad).block_until_ready()
    batch = jax.vmap(lambda m: run.params.replace(payload_mass=m))(
        jnp.array([1.0, -1.0])
    )
    with pytest.raises(RuntimeError, match=msg):
        jax.vmap(lambda p: p.validate().payload_mass)(batch).block_until_ready()
    bad_gains = _replace(gains, K_x=jnp.asarray(-1.0))
    with pytest.raises(RuntimeError, match="K_x must be > 0 N/m"):
        jax.jit(lambda g: g.validate().K_x)(bad_gains).block_until_ready()


def test_scenario_gains_and_limits_errors():
    params = crane.CraneParams()
    with pytest.raises(DifffunInputError, match="radians, not degrees"):
        crane.crane_scenario(params, (30.0, 1.5, 0.9), (0.5, 0.7))
    with pytest.raises(DifffunInputError, match="cable length l0 must be > 0 m"):
        crane.crane_scenario(params, (0.1, 1.5, -0.9), (0.5, 0.7))
    with pytest.raises(DifffunInputError, match="3 entries"):
        crane.crane_scenario(params, (0.1, 1.5), (0.5, 0.7))
    with pytest.raises(DifffunInputError, match="unknown slide run 4"):
        crane.slide_run(4)
    with pytest.raises(DifffunInputError, match="K_x must be > 0 N/m"):
        crane.crane_gains(K_x=-1.0, K_phi=0.1, K_v=np.eye(2))
    with pytest.raises(DifffunInputError, match="positive semi-definite"):
        crane.crane_gains(K_x=1.0, K_phi=0.1, K_v=[[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(DifffunInputError, match="2x2 matrix"):
        crane.CraneGains(K_x=1.0, K_phi=0.1, K_v=[1.0, 1.0])
    with pytest.raises(DifffunInputError, match="max_torque must be > 0 N m"):
        crane.actuator_limits(max_force=10.0, max_torque=0.0)
    run = crane.slide_run(3)  # holding torque m g r = 0.981 N m
    gains = crane.default_gains(run.params, run.target)
    with pytest.raises(DifffunInputError, match="holding torque"):
        crane.simulate(
            run,
            gains,
            t1=0.1,
            n_samples=3,
            limits=crane.actuator_limits(max_force=10.0, max_torque=0.9),
        )
    with pytest.raises(DifffunInputError, match="axial_stiffness must be > 0 N"):
        crane.elastic_cable(axial_stiffness=0.0)


# ------------------------------------------------------------------------------------
# the model
# ------------------------------------------------------------------------------------


@jax.jit
def _hamiltonian_vs_lagrangian(params, q, p, u):
    qdot_h, pdot_h = crane.hamiltonian_dynamics(params, q, p, u)
    p_l = jax.grad(_lagrangian, argnums=2)(params, q, qdot_h)
    pdot_l = (
        jax.grad(_lagrangian, argnums=1)(params, q, qdot_h) + crane.INPUT_MATRIX @ u
    )
    qddot_h = jax.jvp(
        lambda a, b: crane.velocities(params, a, b), (q, p), (qdot_h, pdot_h)
    )[1]
    qddot_l = _euler_lagrange_acceleration(params, q, qdot_h, u)
    return p_l, pdot_h, pdot_l, qddot_h, qddot_l


def test_model_agrees_with_an_independent_lagrangian_derivation():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        params = _random_params(rng)
        q, p = _random_state(rng, params)
        u = jnp.array(rng.normal(size=2) * np.array([10.0, 0.5]))
        p_l, pdot_h, pdot_l, qddot_h, qddot_l = _hamiltonian_vs_lagrangian(
            params, q, p, u
        )
        # the same momenta: p = ∂L/∂q̇ at q̇ = ∂H/∂p
        np.testing.assert_allclose(p_l, p, rtol=1e-12, atol=1e-12)
        # ṗ = ∂L/∂q + G u
        np.testing.assert_allclose(pdot_h, pdot_l, rtol=1e-10, atol=1e-10)
        # q̈ from the Hamiltonian flow against Euler–Lagrange
        np.testing.assert_allclose(qddot_h, qddot_l, rtol=1e-9, atol=1e-9)


def test_tension_from_payload_kinematics_matches_the_drum_equation():
    # The massless cable pulls the drum with r T: I_p φ̈ = τ + r T.
    @jax.jit
    def two_ways(params, q, p, u):
        qdot, pdot = crane.hamiltonian_dynamics(params, q, p, u)
        qddot = jax.jvp(
            lambda a, b: crane.velocities(params, a, b), (q, p), (qdot, pdot)
        )[1]
        tension = crane.cable_tension(params, q, qdot, qddot)
        return tension, (params.drum_inertia * qddot[2] - u[1]) / params.drum_radius

    rng = np.random.default_rng(RNG_SEED + 1)
    for _ in range(20):
        params = _random_params(rng)
        q, p = _random_state(rng, params)
        u = jnp.array(rng.normal(size=2) * np.array([10.0, 0.5]))
        tension, drum = two_ways(params, q, p, u)
        np.testing.assert_allclose(tension, drum, rtol=1e-9, atol=1e-9)


def test_energy_is_conserved_with_no_input_and_no_damping():
    rng = np.random.default_rng(RNG_SEED + 2)
    base = crane.CraneParams()
    inits = np.column_stack(
        [rng.uniform(-0.8, 0.8, 6), rng.uniform(-1, 1, 6), rng.uniform(0.5, 1.0, 6)]
    )
    rates = np.column_stack(
        [rng.normal(size=6), rng.normal(size=6) * 0.5, rng.uniform(-1.0, -0.3, 6)]
    )  # reel in: l stays > 0
    batch = jax.vmap(
        lambda a, b: crane.CraneScenario(
            params=base, initial=a, target=jnp.array([0.0, 0.7]), initial_rates=b
        )
    )(jnp.asarray(inits), jnp.asarray(rates))
    opts = SolverOptions(rtol=1e-12, atol=1e-12)
    sol = jax.vmap(
        lambda s: crane.simulate(
            s, None, t1=2.0, n_samples=201, options=opts, throw=False
        )
    )(batch)
    assert sol.theta.shape == (6, 201)
    assert bool(jnp.all(sol.ok))
    assert bool(jnp.all(sol.l > 0))
    energy = sol.H
    scale = jnp.max(jnp.abs(energy), axis=-1)
    drift = jnp.max(jnp.abs(energy - energy[:, :1]), axis=-1) / scale
    assert float(jnp.max(drift)) <= 1e-8, drift
    assert bool(jnp.all(jnp.isnan(sol.H_d)))  # no controller, no H_d


# ------------------------------------------------------------------------------------
# IDA-PBC
# ------------------------------------------------------------------------------------


@jax.jit
def _matching_residual(params, gains, target, q):
    grad_v = jax.grad(crane.potential, argnums=1)(params, q)
    grad_vd = jax.grad(crane.desired_potential, argnums=3)(params, gains, target, q)
    return crane.annihilator() @ (grad_v - grad_vd), grad_v


def test_matching_condition_holds_at_random_states():
    rng = np.random.default_rng(RNG_SEED + 3)
    for _ in range(30):
        params = _random_params(rng)
        gains = _random_gains(rng)
        target = jnp.array([rng.uniform(-1, 1), rng.uniform(0.3, 1.5)])
        q, _ = _random_state(rng, params)
        residual, grad_v = _matching_residual(params, gains, target, q)
        assert float(jnp.max(jnp.abs(crane.annihilator() @ crane.INPUT_MATRIX))) == 0.0
        np.testing.assert_allclose(
            residual, 0.0, atol=1e-12 * float(jnp.max(jnp.abs(grad_v)))
        )


@jax.jit
def _closed_loop_hd_rate(params, gains, target, q, p):
    u = crane.control(params, gains, target, q, p)
    qdot, pdot = crane.hamiltonian_dynamics(params, q, p, u)
    grad_q, grad_p = jax.grad(crane.desired_hamiltonian, argnums=(3, 4))(
        params, gains, target, q, p
    )
    qa = qdot[1:]
    return grad_q @ qdot + grad_p @ pdot, -qa @ gains.K_v @ qa, jnp.abs(grad_q @ qdot)


def test_dHd_dt_is_minus_the_injected_damping():
    rng = np.random.default_rng(RNG_SEED + 4)
    for _ in range(30):
        params = _random_params(rng)
        gains = _random_gains(rng)
        target = jnp.array([rng.uniform(-1, 1), rng.uniform(0.3, 1.5)])
        q, p = _random_state(rng, params)
        rate, expected, scale = _closed_loop_hd_rate(params, gains, target, q, p)
        assert float(expected) <= 0.0
        np.testing.assert_allclose(
            rate, expected, rtol=1e-9, atol=1e-11 * (1 + float(scale))
        )


def test_hd_is_non_increasing_along_random_closed_loop_trajectories():
    rng = np.random.default_rng(RNG_SEED + 5)
    base = crane.CraneParams()
    target = jnp.array([0.5, 0.7])
    gains = crane.default_gains(base, target)
    for _ in range(8):  # random initial states in a box around the target
        initial = (
            rng.uniform(-0.6, 0.6),
            0.5 + rng.uniform(-1, 1),
            0.7 + rng.uniform(-0.3, 0.3),
        )
        rates = rng.uniform(-0.5, 0.5, size=3)
        run = crane.crane_scenario(base, initial, target, rates)
        sol = crane.simulate(run, gains, t1=10.0, n_samples=N_SAMPLES)
        h0 = float(sol.H_d[0])
        # "up to integrator tolerance" (rtol = atol = 1e-8): increases below 1e-8 H_d(0)
        assert float(crane.metrics(sol).hd_max_increase) <= 1e-8 * h0
        assert float(sol.H_d[-1]) < 1e-3 * h0


# ------------------------------------------------------------------------------------
# the slides' runs
# ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def slide_solutions():
    out = {}
    for n in (1, 2, 3):
        run = crane.slide_run(n)
        out[n] = crane.simulate(
            run,
            crane.default_gains(run.params, run.target),
            t1=25.0,
            n_samples=N_SAMPLES,
        )
    return out


@pytest.mark.parametrize("number", [1, 2, 3])
def test_slide_runs_converge_to_the_target_by_20_s(slide_solutions, number):
    sol = slide_solutions[number]
    x_star, l_star = crane.SLIDE_TARGET
    late = np.asarray(sol.t) >= 20.0
    assert np.max(np.abs(np.asarray(sol.x)[late] - x_star)) < 1e-3
    assert np.max(np.abs(np.asarray(sol.l)[late] - l_star)) < 1e-3
    assert np.max(np.abs(np.degrees(np.asarray(sol.theta)[late]))) < 0.1
    m = crane.metrics(sol)
    assert float(m.min_tension) > 0.0
    crane.check_tension(sol)
    # the closed loop is passive: H_d never rises by more than the integrator's error
    assert float(m.hd_max_increase) <= 1e-6 * float(sol.H_d[0])


def test_slide_runs_with_saturation_stay_within_limits_and_converge():
    run = crane.slide_run(2)
    limits = crane.actuator_limits(max_force=15.0, max_torque=1.5)
    sol = crane.simulate(
        run,
        crane.default_gains(run.params, run.target),
        t1=25.0,
        n_samples=N_SAMPLES,
        limits=limits,
    )
    m = crane.metrics(sol)
    assert float(m.peak_force) < 15.0
    assert float(m.peak_torque) < 1.5
    assert float(m.final_x_error) < 1e-3 and float(m.final_l_error) < 1e-3
    assert float(m.min_tension) > 0.0


def test_settling_time_definition():
    t = jnp.linspace(0.0, 10.0, 11)
    dev = jnp.stack([jnp.where(t < 4.5, 1.0, 0.01), jnp.where(t < 6.5, -2.0, 0.0)])
    assert float(crane.settling_time(t, dev)) == 7.0
    never = jnp.stack([jnp.ones(11)])
    assert float(crane.settling_time(t, never)) == math.inf
    assert float(crane.settling_time(t, jnp.zeros((1, 11)))) == 0.0


def test_slack_cable_is_detected():
    # Paying the cable out faster than free fall: the rigid-cable tension goes negative.
    params = crane.CraneParams()
    run = crane.crane_scenario(params, (0.0, 0.0, 0.5), (0.0, 3.0))
    gains = crane.crane_gains(K_x=10.0, K_phi=5.0, K_v=np.diag([5.0, 0.01]))
    sol = crane.simulate(run, gains, t1=1.0, n_samples=N_SAMPLES)
    assert float(crane.metrics(sol).min_tension) < 0.0
    with pytest.raises(crane.SlackCableError, match="cable would go slack"):
        crane.check_tension(sol)


def test_new_parameter_values_do_not_retrace(monkeypatch):
    from difffun.crane import _simulate as sim_module

    calls = []
    original = sim_module.integrate

    def counting(*args, **kwargs):
        calls.append(1)  # runs only while tracing
        return original(*args, **kwargs)

    monkeypatch.setattr(sim_module, "integrate", counting)
    run = crane.slide_run(1)
    for m, k in ((1.0, 50.0), (1.5, 60.0), (2.5, 70.0)):
        gains = _replace(
            crane.default_gains(run.params, run.target), K_x=jnp.asarray(k)
        )
        crane.simulate(
            _replace(run, params=run.params.replace(payload_mass=m)),
            gains,
            t1=1.0 + m,
            n_samples=N_SAMPLES,
        )
    assert len(calls) <= 1  # at most the first call traces (none if already compiled)


# ------------------------------------------------------------------------------------
# the elastic cable
# ------------------------------------------------------------------------------------


def _random_elastic_state(rng, params):
    q, p = _random_state(rng, params)
    q4 = jnp.array(
        [
            q[0],
            q[1],
            q[2],
            float(crane.cable_length(params, q[2])) + rng.uniform(-1e-3, 3e-3),
        ]
    )
    qdot4 = jnp.array(rng.normal(size=4) * np.array([1.0, 0.5, 5.0, 0.2]))
    return q4, crane.elastic_mass_matrix(params, q4) @ qdot4


@jax.jit
def _elastic_power(params, cable, q, p, u):
    qdot, pdot, _ = crane.elastic_dynamics(params, cable, q, p, u)

    def energy(qq, pp):
        return crane.elastic_hamiltonian(params, qq, pp) + crane.elastic_energy(
            cable, params, qq
        )

    rate = jax.jvp(energy, (q, p), (qdot, pdot))[1]
    e, de = crane.cable_stretch(params, q, qdot)
    k_dot = -cable.axial_stiffness * qdot[3] / q[3] ** 2
    expected = u @ qdot[1:3] - cable.damping * de**2 + 0.5 * k_dot * e**2
    return rate, expected, 1 + jnp.abs(u @ qdot[1:3]) + cable.damping * de**2


def test_elastic_power_balance_at_random_states():
    # d/dt (H + E_e) = u·(ẋ, φ̇) − σ ė² + ½ k̇ e²  (model.md's balance, with P_k)
    rng = np.random.default_rng(RNG_SEED + 6)
    for _ in range(20):
        params = _random_params(rng)
        cable = crane.ElasticCable(
            axial_stiffness=10 ** rng.uniform(3, 6), damping=rng.uniform(0, 50)
        )
        q, p = _random_elastic_state(rng, params)
        u = jnp.array(rng.normal(size=2) * np.array([10.0, 0.5]))
        rate, expected, scale = _elastic_power(params, cable, q, p, u)
        np.testing.assert_allclose(rate, expected, rtol=1e-9, atol=1e-9 * float(scale))


@jax.jit
def _elastic_storage_rate(params, cable, gains, target, q, p):
    qdot4 = crane.elastic_velocities(params, q, p)
    u = crane.control(
        params, gains, target, q[:3], crane.momenta(params, q[:3], qdot4[:3])
    )
    qdot, pdot, _ = crane.elastic_dynamics(params, cable, q, p, u)
    rate = jax.jvp(
        lambda a, b: crane.elastic_desired_energy(params, cable, gains, target, a, b),
        (q, p),
        (qdot, pdot),
    )[1]
    e, de = crane.cable_stretch(params, q, qdot)
    k_dot = -cable.axial_stiffness * qdot[3] / q[3] ** 2
    qa = qdot[1:3]
    expected = -qa @ gains.K_v @ qa - cable.damping * de**2 + 0.5 * k_dot * e**2
    return rate, expected, 1 + qa @ gains.K_v @ qa + cable.damping * de**2


def test_elastic_closed_loop_storage_rate_at_random_states():
    rng = np.random.default_rng(RNG_SEED + 7)
    for _ in range(20):
        params = _random_params(rng)
        gains = _random_gains(rng)
        target = jnp.array([rng.uniform(-1, 1), rng.uniform(0.3, 1.5)])
        cable = crane.ElasticCable(
            axial_stiffness=10 ** rng.uniform(3, 6), damping=rng.uniform(0, 50)
        )
        q, p = _random_elastic_state(rng, params)
        rate, expected, scale = _elastic_storage_rate(
            params, cable, gains, target, q, p
        )
        np.testing.assert_allclose(rate, expected, rtol=1e-9, atol=1e-9 * float(scale))


def test_elastic_cable_tends_to_the_rigid_model_as_EA_grows():
    run = crane.slide_run(2)
    gains = crane.default_gains(run.params, run.target)
    rigid = crane.simulate(run, gains, t1=5.0, n_samples=N_SAMPLES)
    errors = []
    for ea in (1e4, 1e5, 1e6):
        el = crane.simulate(
            run,
            gains,
            t1=5.0,
            n_samples=N_SAMPLES,
            cable=crane.ElasticCable(axial_stiffness=ea, damping=20.0),
        )
        errors.append(
            max(
                float(jnp.max(jnp.abs(el.l - rigid.l))),
                float(jnp.max(jnp.abs(el.x - rigid.x))),
                float(jnp.max(jnp.abs(el.theta - rigid.theta))) * 0.7,
            )
        )
    errors = np.array(errors)
    ratios = errors[:-1] / errors[1:]
    # first order in 1/EA
    assert np.all((ratios > 8) & (ratios < 12.5)), (errors, ratios)
    assert errors[-1] < 1e-4


def test_rigid_gains_on_an_elastic_cable_leave_only_the_static_stretch():
    # The rigid-cable controller regulates the drum angle, so the payload hangs lower
    # by the static stretch l*·mg/(EA − mg); the gains "stop working" (|l − l*| ≥ 1 mm)
    # exactly when that stretch reaches 1 mm. Swing and cart still converge.
    run = crane.slide_run(3)
    gains = crane.default_gains(run.params, run.target)
    weight = float(run.params.payload_mass * run.params.gravity)
    l_star = crane.SLIDE_TARGET[1]
    threshold = weight * (l_star + 1e-3) / 1e-3  # EA where the stretch is 1 mm
    for ea in (0.5 * threshold, 2.0 * threshold):
        sol = crane.simulate(
            run,
            gains,
            t1=25.0,
            n_samples=N_SAMPLES,
            cable=crane.ElasticCable(axial_stiffness=ea, damping=20.0),
        )
        late = np.asarray(sol.t) >= 20.0
        stretch = l_star * weight / (ea - weight)
        l_err = np.abs(np.asarray(sol.l)[late] - l_star)
        np.testing.assert_allclose(l_err, stretch, rtol=2e-3)
        assert np.max(np.abs(np.asarray(sol.x)[late] - 0.5)) < 1e-3
        assert np.max(np.abs(np.degrees(np.asarray(sol.theta)[late]))) < 0.1
        assert float(crane.metrics(sol).min_tension) > 0
        assert (np.max(l_err) < 1e-3) == (ea > threshold)


# ------------------------------------------------------------------------------------
# tuning
# ------------------------------------------------------------------------------------


def test_tuning_smoke_gradient_matches_finite_differences_and_steps_run():
    # A short horizon and two masses; one compiled loss-and-gradient serves the
    # finite-difference check and the optimiser steps.
    task = crane.transport_task((0.5, 2.0))
    limits = crane.TRANSPORT_LIMITS
    nominal = jax.tree_util.tree_map(lambda a: a[0], task)
    start = crane.default_gains(nominal.params, nominal.target)
    kw = dict(t1=3.0, n_samples=61)
    raw = crane.gains_to_raw(start)
    loss, grad = crane.tuning_value_and_grad(raw, task, limits, **kw)
    assert np.isfinite(float(loss))
    for name, scale in (
        ("log_K_x", 1.0),
        ("log_K_phi", 1.0),
        ("off", float(raw["off"]) + 1.0),
    ):
        eps = 1e-5 * scale  # ≈ √eps_tol · scale for the solver's rtol = 1e-6
        up = dict(raw, **{name: raw[name] + eps})
        down = dict(raw, **{name: raw[name] - eps})
        fd = (
            crane.tuning_value_and_grad(up, task, limits, **kw)[0]
            - crane.tuning_value_and_grad(down, task, limits, **kw)[0]
        ) / (2 * eps)
        assert float(jnp.abs(grad[name])) > 0
        # Achieved 1.8e-5 to 5.2e-5 (2026-12-16). The residue does not shrink with the
        # solver tolerance (the same at rtol = 1e-10 and 1e-12) nor with eps (1e-3 to
        # 1e-5): a small systematic difference between the AD gradient and the loss's
        # slope, cause not yet found; the bound is 4x the worst achieved.
        np.testing.assert_allclose(grad[name], fd, rtol=2e-4)

    result = crane.tune(start, task, limits, steps=2, **kw)
    assert result.losses.shape == (2,)
    assert bool(jnp.all(jnp.isfinite(result.losses)))
    np.testing.assert_allclose(result.losses[0], loss, rtol=1e-12)
    result.gains.validate()  # positive gains, K_v positive semi-definite


def test_tune_keyword_is_optimizer_and_optimiser_is_deprecated():
    import optax

    task = crane.transport_task((0.5,))
    nominal = jax.tree_util.tree_map(lambda a: a[0], task)
    start = crane.default_gains(nominal.params, nominal.target)
    opt = optax.adam(0.1)
    # both spellings at once: the deprecation is reported, then refused (no solve)
    with pytest.warns(DeprecationWarning, match="use optimizer="):
        with pytest.raises(DifffunInputError, match="not both"):
            crane.tune(start, task, crane.TRANSPORT_LIMITS, optimizer=opt, optimiser=opt)
    # the old spelling alone is taken (and reported); steps=0 then stops before a solve
    with pytest.warns(DeprecationWarning, match="deprecated"):
        with pytest.raises(DifffunInputError, match="steps must be"):
            crane.tune(start, task, crane.TRANSPORT_LIMITS, steps=0, optimiser=opt)


@pytest.mark.slow
def test_tuned_gains_cut_the_worst_settling_time_by_30_percent():
    task = crane.transport_task()  # payload masses 0.5, 1, 2 kg
    limits = crane.TRANSPORT_LIMITS
    nominal = jax.tree_util.tree_map(lambda a: a[1], task)
    start = crane.default_gains(nominal.params, nominal.target)
    result = crane.tune(start, task, limits)
    defaults = jax.vmap(lambda s: crane.default_gains(s.params, s.target))(task)
    before = crane.metrics(
        crane.evaluate_gains(defaults, task, limits).raise_if_failed()
    )
    after = crane.metrics(
        crane.evaluate_gains(result.gains, task, limits).raise_if_failed()
    )
    worst_before = float(jnp.max(before.settling_time))
    worst_after = float(jnp.max(after.settling_time))
    print(
        f"worst settling time: default {worst_before:.2f} s, tuned {worst_after:.2f} s"
    )
    assert np.isfinite(worst_before)
    assert worst_after <= 0.7 * worst_before
    for m in (before, after):  # the same limits hold for both
        assert bool(jnp.all(m.peak_force < limits.max_force))
        assert bool(jnp.all(m.peak_torque < limits.max_torque))
    assert bool(jnp.all(after.min_tension > 0))


# ------------------------------------------------------------------------------------
# CSV, CLI
# ------------------------------------------------------------------------------------


def _crane_args(argv):
    import argparse

    from difffun.crane import _cli

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    _cli.add_parser(sub)
    return parser.parse_args(["crane", *argv])


def test_cli_writes_summary_csv_and_figures(tmp_path):
    from difffun.crane import _cli

    out = tmp_path / "crane"
    args = _crane_args(["--run", "1,3", "--out", str(out)])
    assert args.func is _cli.main
    assert _cli.main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["runs"]) == {"1", "3"}
    for key in ("1", "3"):
        m = summary["runs"][key]["metrics"]
        assert set(m) == set(crane.METRIC_UNITS)
        assert m["final_x_error"] < 1e-3 and m["final_l_error"] < 1e-3
        assert m["min_tension"] > 0
        header = (out / f"run_{key}.csv").read_text().splitlines()[0].split(",")
        assert tuple(header) == crane.COLUMNS
        assert (out / f"run_{key}.png").stat().st_size > 10_000
    data = np.loadtxt(out / "run_1.csv", delimiter=",", skiprows=1)
    assert data.shape == (2001, len(crane.COLUMNS))
    assert not [p for p in os.listdir(out) if p.startswith(".tmp")]


def test_cli_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    from difffun import _cli as cli  # the CLI entry point, run in-process (on purpose)
    from difffun.crane import _cli

    out = tmp_path / "crane"
    for bad in ("4", "1,x", ""):
        with pytest.raises(DifffunInputError, match="--run"):
            _cli.main(_crane_args(["--run", bad, "--out", str(out)]))
    with pytest.raises(DifffunInputError, match="tune-steps"):
        _cli.main(_crane_args(["--tune", "--tune-steps", "0", "--out", str(out)]))
    assert not out.exists()
    assert cli.main(["crane", "--run", "7", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown slide run '7'" in err[0]
    assert not out.exists()

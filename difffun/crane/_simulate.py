"""Closed-loop (or open-loop) simulation of the gantry crane, rigid or elastic cable."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from .._engine.solve import SolverOptions, integrate
from .._errors import DifffunInputError, check
from ._control import control, desired_hamiltonian, holding_input
from ._elastic import (
    ElasticCable,
    elastic_desired_energy,
    elastic_dynamics,
    elastic_energy,
    elastic_hamiltonian,
    elastic_mass_matrix,
    elastic_velocities,
    static_stretch_state,
)
from ._model import (
    cable_length,
    cable_tension,
    drum_angle,
    hamiltonian,
    hamiltonian_dynamics,
    momenta,
    velocities,
)
from ._params import ActuatorLimits, CraneGains, CraneScenario
from ._solution import CraneSolution

__all__ = ["simulate", "rigid_initial_state"]


def rigid_initial_state(scenario: CraneScenario):
    """(q, p) at t = 0 of the rigid model from (θ0, x0, l0) and (θ̇0, ẋ0, l̇0)."""
    params = scenario.params
    theta, x, length = scenario.initial[0], scenario.initial[1], scenario.initial[2]
    q = jnp.stack([theta, x, drum_angle(params, length)])
    rates = scenario.initial_rates
    qdot = jnp.stack([rates[0], rates[1], rates[2] / params.drum_radius])
    return q, momenta(params, q, qdot)


def _input(scenario, gains, limits, q, p):
    if gains is None:
        return jnp.zeros(2, dtype=q.dtype)
    return control(scenario.params, gains, scenario.target, q, p, limits)


def _signals(q, qdot, length, length_rate, u, tension, h_d, energy):
    return dict(
        theta=q[0],
        x=q[1],
        l=length,
        phi=q[2],
        theta_dot=qdot[0],
        x_dot=qdot[1],
        l_dot=length_rate,
        phi_dot=qdot[2],
        F_x=u[0],
        tau=u[1],
        tension=tension,
        H_d=h_d,
        H=energy,
    )


def _rigid_signals(scenario, gains, limits, q, p):
    params = scenario.params
    u = _input(scenario, gains, limits, q, p)
    qdot, pdot = hamiltonian_dynamics(params, q, p, u)
    qddot = jax.jvp(lambda qq, pp: velocities(params, qq, pp), (q, p), (qdot, pdot))[1]
    if gains is None:
        h_d = jnp.full_like(q[0], jnp.nan)
    else:
        h_d = desired_hamiltonian(params, gains, scenario.target, q, p)
    return _signals(
        q,
        qdot,
        cable_length(params, q[2]),
        params.drum_radius * qdot[2],
        u,
        cable_tension(params, q, qdot, qddot),
        h_d,
        hamiltonian(params, q, p),
    )


def _elastic_controller_input(scenario, gains, limits, q, qdot):
    # The rigid-cable controller sees (θ, x, φ) and (θ̇, ẋ, φ̇) and believes l = l0 + rφ.
    q_c = q[:3]
    p_c = momenta(scenario.params, q_c, qdot[:3])
    return _input(scenario, gains, limits, q_c, p_c)


def _elastic_step(scenario, cable, gains, limits, q, p):
    params = scenario.params
    qdot = elastic_velocities(params, q, p)
    u = _elastic_controller_input(scenario, gains, limits, q, qdot)
    qdot, pdot, tension = elastic_dynamics(params, cable, q, p, u)
    return qdot, pdot, tension, u


def _elastic_signals(scenario, cable, gains, limits, q, p):
    params = scenario.params
    qdot, _, tension, u = _elastic_step(scenario, cable, gains, limits, q, p)
    if gains is None:
        h_d = jnp.full_like(q[0], jnp.nan)
    else:
        h_d = elastic_desired_energy(params, cable, gains, scenario.target, q, p)
    energy = elastic_hamiltonian(params, q, p) + elastic_energy(cable, params, q)
    return _signals(q, qdot, q[3], qdot[3], u, tension, h_d, energy)


def _check_limits(scenario, gains, limits):
    if limits is None or gains is None:
        return limits
    hold = jnp.abs(holding_input(scenario.params, gains, scenario.target))
    max_torque = check(
        limits.max_torque,
        limits.max_torque <= hold[1],
        "max_torque must exceed the holding torque m*g*r (N m) that keeps the payload "
        "up; raise max_torque or use a smaller drum_radius",
    )
    return ActuatorLimits(max_force=limits.max_force, max_torque=max_torque)


@eqx.filter_jit
def _simulate(scenario, gains, limits, cable, t1, n_samples, options):
    ts = t1 * jnp.linspace(0.0, 1.0, n_samples)
    params = scenario.params

    if cable is None:
        y0 = rigid_initial_state(scenario)

        def field(t, y, args):
            q, p = y
            u = _input(scenario, gains, limits, q, p)
            return hamiltonian_dynamics(params, q, p, u)

        def signals(q, p):
            return _rigid_signals(scenario, gains, limits, q, p)
    else:
        q0, qdot0 = static_stretch_state(
            params, cable, scenario.initial, scenario.initial_rates
        )
        y0 = (q0, elastic_mass_matrix(params, q0) @ qdot0)

        def field(t, y, args):
            q, p = y
            qdot, pdot, _, _ = _elastic_step(scenario, cable, gains, limits, q, p)
            return qdot, pdot

        def signals(q, p):
            return _elastic_signals(scenario, cable, gains, limits, q, p)

    sol = integrate(field, y0, 0.0, t1, ts, options=options)
    q, p = sol.ys
    sig = jax.vmap(signals)(q, p)
    return CraneSolution(t=ts, scenario=scenario, result=sol.result, **sig)


def simulate(
    scenario: CraneScenario,
    gains: CraneGains | None,
    *,
    t1: float = 20.0,
    n_samples: int = 2001,
    limits: ActuatorLimits | None = None,
    cable: ElasticCable | None = None,
    options: SolverOptions = SolverOptions(),
    throw: bool = True,
) -> CraneSolution:
    """Simulate the crane under IDA-PBC (or with u = 0 when ``gains`` is None).

    Args:
        scenario: parameters, initial configuration and target.
        gains: the controller gains; ``None`` for the open-loop crane (u = 0).
        t1: duration, s.
        n_samples: number of evenly spaced samples on [0, t1] (static: changing it
            recompiles).
        limits: optional smooth actuator saturation of the controller (see
            :class:`~difffun.crane.ActuatorLimits`); unused in open loop.
        cable: ``None`` for the rigid cable of crane.md; an
            :class:`~difffun.crane.ElasticCable` for the elastic model.
        options: solver tolerances and limits.
        throw: raise :class:`~difffun.SimulationError` if the solver fails (eagerly, or
            as an equinox runtime error under ``jit``); with ``False`` the failure is
            only recorded in ``result``, so one bad member of a ``vmap`` batch does not
            stop the others.

    Returns:
        The :class:`~difffun.crane.CraneSolution`.

    Raises:
        DifffunInputError: bad parameters, gains, limits, cable or scenario values.
        SimulationError: the solver failed (``throw=True``).
    """
    if not isinstance(scenario, CraneScenario):
        raise DifffunInputError(
            "scenario must be a CraneScenario; build one with crane_scenario(...) or "
            "slide_run(n)"
        )
    if gains is not None and not isinstance(gains, CraneGains):
        raise DifffunInputError("gains must be a CraneGains (or None for u = 0)")
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 2:
        raise DifffunInputError("n_samples must be an integer >= 2")
    # Checked here, outside the jit: concrete bad values raise DifffunInputError; under
    # a caller's jit/vmap the checks become equinox runtime errors.
    scenario = scenario.validate()
    if gains is not None:
        gains = gains.validate()
    if limits is not None:
        limits = _check_limits(scenario, gains, limits.validate())
    if cable is not None:
        cable = cable.validate()
    t1 = jnp.asarray(t1, dtype=float)
    t1 = check(t1, ~(t1 > 0), "t1 must be > 0 s")
    sol = _simulate(scenario, gains, limits, cable, t1, n_samples, options)
    if throw:
        sol = sol.raise_if_failed()
    return sol

"""The rigid-cable gantry crane as a port-Hamiltonian system (crane.md, "Model").

Reduced coordinates q = (θ, x, φ): swing angle θ (rad, from the vertical), cart position
x (m) and drum angle φ (rad), with the cable length l = l0 + r φ (the no-slip holonomic
constraint). Momenta p = M(q) q̇. Only M(q) and V(q) are written by hand; the equations
of motion are derived from H(q, p) = ½ pᵀ M(q)⁻¹ p + V(q) by automatic differentiation:

    q̇ = ∂H/∂p,    ṗ = −∂H/∂q + G u,    G = [[0, 0], [1, 0], [0, 1]],   u = (F_x, τ).

Reference: R. Banavar, F. Kazi, R. Ortega, N. S. Manjarekar, "The IDA-PBC methodology
applied to a gantry crane", MTNS 2006.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._params import CraneParams

__all__ = [
    "INPUT_MATRIX",
    "cable_length",
    "drum_angle",
    "mass_matrix",
    "potential",
    "hamiltonian",
    "hamiltonian_dynamics",
    "velocities",
    "momenta",
    "payload_position",
    "cable_tension",
]

#: G: the inputs (F_x N, τ N m) act on x and φ; θ is unactuated.
INPUT_MATRIX = jnp.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])


def cable_length(params: CraneParams, phi):
    """l = l0 + r φ, m."""
    return params.reference_length + params.drum_radius * phi


def drum_angle(params: CraneParams, length):
    """φ = (l − l0)/r, rad: the drum angle that pays out cable length ``length`` (m)."""
    return (length - params.reference_length) / params.drum_radius


def mass_matrix(params: CraneParams, q):
    """M(q), the 3×3 inertia matrix in (θ, x, φ) (kg m², kg m, kg, kg m, kg m²).

    M = [[m l², m l cos θ, 0],
         [m l cos θ, M + m, m r sin θ],
         [0, m r sin θ, m r² + I_p]].
    """
    theta, _, phi = q[0], q[1], q[2]
    m, r = params.payload_mass, params.drum_radius
    length = cable_length(params, phi)
    c, s = jnp.cos(theta), jnp.sin(theta)
    zero = jnp.zeros_like(c)
    return jnp.array(
        [
            [m * length**2, m * length * c, zero],
            [m * length * c, params.cart_mass + m + zero, m * r * s],
            [zero, m * r * s, m * r**2 + params.drum_inertia + zero],
        ]
    )


def potential(params: CraneParams, q):
    """V(q) = −m g l cos θ, J (zero height at the cart's rail)."""
    length = cable_length(params, q[2])
    return -params.payload_mass * params.gravity * length * jnp.cos(q[0])


def hamiltonian(params: CraneParams, q, p):
    """H(q, p) = ½ pᵀ M(q)⁻¹ p + V(q), J."""
    return 0.5 * p @ jnp.linalg.solve(mass_matrix(params, q), p) + potential(params, q)


def hamiltonian_dynamics(params: CraneParams, q, p, u):
    """(q̇, ṗ) = (∂H/∂p, −∂H/∂q + G u), derived from :func:`hamiltonian` by autodiff.

    Args:
        params: crane parameters.
        q: (θ rad, x m, φ rad).
        p: generalised momenta (kg m²/s, kg m/s, kg m²/s).
        u: (F_x N, τ N m).
    """
    dh_dq, dh_dp = jax.grad(hamiltonian, argnums=(1, 2))(params, q, p)
    return dh_dp, -dh_dq + INPUT_MATRIX @ u


def velocities(params: CraneParams, q, p):
    """q̇ = M(q)⁻¹ p = ∂H/∂p: (θ̇ rad/s, ẋ m/s, φ̇ rad/s)."""
    return jnp.linalg.solve(mass_matrix(params, q), p)


def momenta(params: CraneParams, q, qdot):
    """p = M(q) q̇."""
    return mass_matrix(params, q) @ qdot


def payload_position(params: CraneParams, q):
    """Payload position, m (horizontal, vertical up): (x + l sin θ, −l cos θ)."""
    length = cable_length(params, q[2])
    return jnp.array([q[1] + length * jnp.sin(q[0]), -length * jnp.cos(q[0])])


def cable_tension(params: CraneParams, q, qdot, qddot):
    """Cable tension T, N (positive = pulling), from the payload's motion.

    The payload obeys m a = −m g e_y + T n, with n = (−sin θ, cos θ) the unit vector
    from the payload up the cable, so T = m (a·n + g cos θ). The acceleration
    a = J q̈ + J̇ q̇ comes from :func:`payload_position` by forward-mode autodiff.
    """

    def position(qq):
        return payload_position(params, qq)

    def velocity(qq):
        return jax.jvp(position, (qq,), (qdot,))[1]

    _, jdot_qdot = jax.jvp(velocity, (q,), (qdot,))
    accel = jax.jvp(position, (q,), (qddot,))[1] + jdot_qdot
    n = jnp.array([-jnp.sin(q[0]), jnp.cos(q[0])])
    return params.payload_mass * (accel @ n + params.gravity * jnp.cos(q[0]))

"""IDA-PBC for the gantry crane: potential-energy shaping plus damping injection.

crane.md, "IDA-PBC": the kinetic energy is kept (M_d = M, J2 = 0), so the matching PDE
G⊥(∇V − ∇V_d) = 0 only asks V_d to keep V's θ-dependence. With the target
q* = (0, x*, φ*), φ* = (l* − l0)/r,

    V_d = m g l (1 − cos θ) + ½ K_x (x − x*)² + ½ K_φ (φ − φ*)²,   H_d = ½ pᵀ M⁻¹ p + V_d
    u = u_es + u_di,   u_es = (GᵀG)⁻¹ Gᵀ (∇V − ∇V_d),   u_di = −K_v Gᵀ ∇_p H_d

and along closed-loop trajectories dH_d/dt = −q̇_aᵀ K_v q̇_a ≤ 0 with q̇_a = (ẋ, φ̇).
Every gradient is taken by autodiff of V, V_d and H_d.

Worked out, u_es = (−K_x (x − x*), −m g r − K_φ (φ − φ*)): a spring on the cart, and a
spring plus gravity compensation on the drum. u_di = −K_v (ẋ, φ̇).

How the default gains (:class:`~difffun.crane.CraneGains`) were chosen. Linearised about
the target at l = 0.7 m, the length loop decouples: (m r² + I_p) φ̈ + K_vφφ φ̇ + K_φ φ = 0,
about critically damped for m = 1 kg with K_φ = 0.05 N m/rad, K_vφφ = 0.04 N m s/rad
(ω ≈ 2.6 rad/s). The cart–pendulum pair (θ, x) with stiffness K_x and damper K_vxx on the
cart has its slowest mode's decay rate maximised, for both slide carts (6 kg and 15 kg),
near K_x = 10 N/m and K_vxx = 20 N s/m (``experiments/crane_study.py`` prints the
spectral abscissa of the linearisation).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._model import INPUT_MATRIX, cable_length, drum_angle, hamiltonian, potential
from ._params import ActuatorLimits, CraneGains, CraneParams

__all__ = [
    "target_configuration",
    "desired_potential",
    "desired_hamiltonian",
    "energy_shaping_input",
    "damping_input",
    "holding_input",
    "saturate",
    "control",
    "annihilator",
]


def annihilator():
    """G⊥ = (1, 0, 0), the full-rank left annihilator of G (G⊥ G = 0)."""
    return jnp.array([[1.0, 0.0, 0.0]])


def target_configuration(params: CraneParams, target):
    """q* = (0, x*, φ*) for ``target`` = (x* m, l* m)."""
    target = jnp.asarray(target)
    return jnp.stack(
        [jnp.zeros_like(target[0]), target[0], drum_angle(params, target[1])]
    )


def desired_potential(params: CraneParams, gains: CraneGains, target, q):
    """V_d(q) = m g l (1 − cos θ) + ½ K_x (x − x*)² + ½ K_φ (φ − φ*)², J."""
    q_star = target_configuration(params, target)
    length = cable_length(params, q[2])
    return (
        params.payload_mass * params.gravity * length * (1 - jnp.cos(q[0]))
        + 0.5 * gains.K_x * (q[1] - q_star[1]) ** 2
        + 0.5 * gains.K_phi * (q[2] - q_star[2]) ** 2
    )


def desired_hamiltonian(params: CraneParams, gains: CraneGains, target, q, p):
    """H_d(q, p) = ½ pᵀ M(q)⁻¹ p + V_d(q), J (M_d = M)."""
    kinetic = hamiltonian(params, q, p) - potential(params, q)
    return kinetic + desired_potential(params, gains, target, q)


def _left_inverse():
    g = INPUT_MATRIX
    return jnp.linalg.solve(g.T @ g, g.T)


def energy_shaping_input(params: CraneParams, gains: CraneGains, target, q):
    """u_es = (GᵀG)⁻¹ Gᵀ (∇_q V − ∇_q V_d), (N, N m)."""
    grad_v = jax.grad(potential, argnums=1)(params, q)
    grad_vd = jax.grad(desired_potential, argnums=3)(params, gains, target, q)
    return _left_inverse() @ (grad_v - grad_vd)


def damping_input(params: CraneParams, gains: CraneGains, target, q, p):
    """u_di = −K_v Gᵀ ∇_p H_d = −K_v (ẋ, φ̇), (N, N m)."""
    grad_p = jax.grad(desired_hamiltonian, argnums=4)(params, gains, target, q, p)
    return -gains.K_v @ (INPUT_MATRIX.T @ grad_p)


def holding_input(params: CraneParams, gains: CraneGains, target):
    """u* = u_es(q*): the input that holds the target, (0 N, −m g r N m)."""
    return energy_shaping_input(params, gains, target, target_configuration(params, target))


def saturate(u, u_hold, limits: ActuatorLimits):
    """u* + c tanh((u − u*)/c) per channel, c = limit − |u*|: a smooth bound |u| < limit.

    The target equilibrium (where u = u*) is unchanged. If a limit does not exceed the
    holding input (|τ*| = m g r), c ≤ 0 and the result is NaN;
    :func:`~difffun.crane.simulate` rejects that input first.
    """
    bound = jnp.stack([limits.max_force, limits.max_torque])
    c = bound - jnp.abs(u_hold)
    c = jnp.where(c > 0, c, jnp.nan)
    return u_hold + c * jnp.tanh((u - u_hold) / c)


def control(
    params: CraneParams,
    gains: CraneGains,
    target,
    q,
    p,
    limits: ActuatorLimits | None = None,
):
    """The IDA-PBC input u = u_es + u_di = (F_x N, τ N m), optionally saturated.

    Args:
        params: crane parameters (the controller's model).
        gains: K_x, K_φ, K_v.
        target: (x* m, l* m).
        q: (θ, x, φ); p: momenta p = M(q) q̇ of the rigid model.
        limits: if given, the smooth saturation of :func:`saturate`.
    """
    u = energy_shaping_input(params, gains, target, q) + damping_input(
        params, gains, target, q, p
    )
    if limits is not None:
        u = saturate(u, holding_input(params, gains, target), limits)
    return u

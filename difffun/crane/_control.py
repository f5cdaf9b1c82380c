"""IDA-PBC for the gantry crane: potential-energy shaping plus damping injection.

crane.md, "IDA-PBC": the kinetic energy is kept (M_d = M, J2 = 0), so the matching PDE
G⊥(∇V − ∇V_d) = 0 only asks V_d to keep V's θ-dependence. With the target
q* = (0, x*, φ*), φ* = (l* − l0)/r,

    V_d = m g l (1 − cos θ) + ½ K_x (x − x*)² + ½ K_φ (φ − φ*)²
    H_d = ½ pᵀ M⁻¹ p + V_d
    u = u_es + u_di,   u_es = (GᵀG)⁻¹ Gᵀ (∇V − ∇V_d),   u_di = −K_v Gᵀ ∇_p H_d

and along closed-loop trajectories dH_d/dt = −q̇_aᵀ K_v q̇_a ≤ 0 with q̇_a = (ẋ, φ̇).
Every gradient is taken by autodiff of V, V_d and H_d.

Worked out, u_es = (−K_x (x − x*), −m g r − K_φ (φ − φ*)): a spring on the cart, and a
spring plus gravity compensation on the drum. u_di = −K_v (ẋ, φ̇).

The default gains (:func:`default_gains`) come from the linearisation about the target.
The length loop decouples there: (m r² + I_p) φ̈ + K_v[1,1] φ̇ + K_φ (φ − φ*) = 0, made
critically damped at ω_l = 3 rad/s. The cart–pendulum pair (θ, x) is a pendulum of
frequency ω = √(g/l*) on a cart held by the spring K_x = a (M + m) ω² and the damper
K_v[0,0] = b (M + m) ω. On the grid that ``experiments/crane_study.py`` prints, the
slowest mode's decay rate (worst of runs 2 and 3) peaks at 0.59 1/s near a = 0.85,
b = 0.6, a sharp optimum where modes coalesce. The defaults a = 0.8, b = 0.6 sit just
off it, with decay rates 0.62 1/s (runs 1-2) and 0.50 1/s (run 3), and the slides'
runs settle with margin.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._model import INPUT_MATRIX, cable_length, drum_angle, hamiltonian, potential
from ._params import ActuatorLimits, CraneGains, CraneParams

__all__ = [
    "default_gains",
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
    return energy_shaping_input(
        params, gains, target, target_configuration(params, target)
    )


def saturate(u, u_hold, limits: ActuatorLimits):
    """u* + c tanh((u − u*)/c) per channel, c = limit − |u*|: smoothly |u| < limit.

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


#: The dimensionless coefficients of :func:`default_gains`.
DEFAULT_CART_STIFFNESS = 0.8
DEFAULT_CART_DAMPING = 0.6
DEFAULT_WINCH_FREQUENCY = 3.0


def default_gains(params: CraneParams, target) -> CraneGains:
    """The documented default gains for a crane and a target (x*, l*).

    With ω = √(g/l*) the pendulum frequency at the target, J = m r² + I_p the drum-side
    inertia and ω_l = 3 rad/s:

        K_x = 0.8 (M + m) ω²,   K_v[0,0] = 0.6 (M + m) ω,
        K_φ = J ω_l²,           K_v[1,1] = 2 J ω_l,        K_v[0,1] = 0.

    For the slides' runs 1-2 (M = 6 kg, m = 1 kg, r = 0.05 m, I_p = 0.005 kg m²,
    l* = 0.7 m): K_x = 78.5 N/m, K_v[0,0] = 15.7 N s/m, K_φ = 0.0675 N m/rad,
    K_v[1,1] = 0.045 N m s/rad. For run 3 (M = 15 kg, m = 2 kg): K_x = 190.6 N/m,
    K_v[0,0] = 38.2 N s/m, K_φ = 0.09 N m/rad, K_v[1,1] = 0.06 N m s/rad.
    See the module docstring for how they were chosen.
    """
    target = jnp.asarray(target, dtype=float)
    omega2 = params.gravity / target[..., 1]
    mass = params.cart_mass + params.payload_mass
    inertia = params.payload_mass * params.drum_radius**2 + params.drum_inertia
    w_l = DEFAULT_WINCH_FREQUENCY
    k_xx = DEFAULT_CART_DAMPING * mass * jnp.sqrt(omega2)
    k_pp = 2 * inertia * w_l
    zero = jnp.zeros_like(k_xx * k_pp)
    k_v = jnp.stack(
        [jnp.stack([k_xx + zero, zero], -1), jnp.stack([zero, k_pp + zero], -1)], -2
    )
    return CraneGains(
        K_x=DEFAULT_CART_STIFFNESS * mass * omega2,
        K_phi=inertia * w_l**2,
        K_v=k_v,
    )

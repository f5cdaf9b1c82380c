"""The funicular's equations (model.md) as small pure JAX functions.

Conventions: x1, x2 are the car positions along the track from where each car stands at
t = 0 (x1 > 0 is car 1 going up, x2 > 0 is car 2 going down); ``s = R·Θ`` is the capstan
rim position, so the capstan angle is ``s / R``. Speeds and accelerations carry the same
signs. Every function broadcasts over leading batch axes.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from ._params import FunicularParams

__all__ = [
    "Statics",
    "smooth_sign",
    "free_lengths",
    "car_masses",
    "capstan_inertia",
    "stiffnesses",
    "initial_statics",
    "tensions",
    "car_accelerations",
    "required_tension_1",
    "required_tension_2",
    "motor_torque",
    "energies",
    "powers",
]


def smooth_sign(p: FunicularParams, v):
    """s(v) = tanh(v / v_ε): the regularised sign of the Coulomb friction."""
    return jnp.tanh(v / p.friction_velocity_scale)


def free_lengths(p: FunicularParams, x1, x2):
    """Free wire lengths l1 = l01 − x1 and l2 = l02 + x2, m."""
    return p.wire_length_1 - x1, p.wire_length_2 + x2


def car_masses(p: FunicularParams, x1, x2):
    """Car masses, kg, each with half of its own free wire."""
    l1, l2 = free_lengths(p, x1, x2)
    rho = p.wire_mass_per_length
    m1 = p.car_mass + p.passengers_1 * p.passenger_mass + rho * l1 / 2
    m2 = p.car_mass + p.passengers_2 * p.passenger_mass + rho * l2 / 2
    return m1, m2


def capstan_inertia(p: FunicularParams):
    """I = I_c + ρ·(l01 + l02)·R²/2, kg m² (the other halves of both wires)."""
    return (
        p.capstan_inertia
        + p.wire_mass_per_length
        * (p.wire_length_1 + p.wire_length_2)
        * p.capstan_radius**2
        / 2
    )


def stiffnesses(p: FunicularParams, x1, x2):
    """Wire stiffnesses k_i = E·A / l_i, N/m."""
    l1, l2 = free_lengths(p, x1, x2)
    ea = p.wire_modulus * p.wire_area
    return ea / l1, ea / l2


def _resistance_1(p, x1, v1, m1):
    """Gravity, friction and car damping on car 1 (all but the wire), N."""
    g, a = p.gravity, p.slope_angle
    return (
        -m1 * g * jnp.sin(a)
        - p.rolling_friction * m1 * g * jnp.cos(a) * smooth_sign(p, v1)
        - p.car_damping * v1
    )


def _resistance_2(p, x2, v2, m2):
    """Gravity, friction and car damping on car 2 (all but the wire), N."""
    g, a = p.gravity, p.slope_angle
    return (
        m2 * g * jnp.sin(a)
        - p.rolling_friction * m2 * g * jnp.cos(a) * smooth_sign(p, v2)
        - p.car_damping * v2
    )


class Statics(eqx.Module):
    """The steady state at t = 0 (model.md, "Initial state").

    Attributes:
        delta1, delta2: static wire elongations δ1, δ2, m.
        tension1, tension2: wire tensions T1(0), T2(0), N.
        torque: holding/driving motor torque M(0), N m.
    """

    delta1: Array
    delta2: Array
    tension1: Array
    tension2: Array
    torque: Array


def initial_statics(p: FunicularParams, v0) -> Statics:
    """Static elongations, tensions and torque for steady motion at speed ``v0`` (m/s).

    Every body moves at ``v0`` with zero acceleration. A non-positive tension means a
    slack wire before anything happens; :func:`difffun.check_scenario` rejects that.
    """
    zero = jnp.zeros_like(jnp.asarray(v0, dtype=float))
    m1, m2 = car_masses(p, zero, zero)
    k1, k2 = stiffnesses(p, zero, zero)
    t1 = -_resistance_1(p, zero, v0, m1)
    t2 = _resistance_2(p, zero, v0, m2)
    return Statics(
        delta1=t1 / k1,
        delta2=t2 / k2,
        tension1=t1,
        tension2=t2,
        torque=p.capstan_radius * (t1 - t2),
    )


def tensions(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2):
    """Wire tensions T1, T2 (N, positive = pulling); s = RΘ and vs = RΘ̇ in m, m/s."""
    k1, k2 = stiffnesses(p, x1, x2)
    t1 = k1 * (s - x1 + st.delta1) + p.wire_damping * (vs - v1)
    t2 = k2 * (x2 - s + st.delta2) + p.wire_damping * (v2 - vs)
    return t1, t2


def car_accelerations(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2):
    """Car accelerations (m/s²) and wire tensions (N) for a given capstan state."""
    m1, m2 = car_masses(p, x1, x2)
    t1, t2 = tensions(p, st, s, vs, x1, v1, x2, v2)
    a1 = (t1 + _resistance_1(p, x1, v1, m1)) / m1
    a2 = (-t2 + _resistance_2(p, x2, v2, m2)) / m2
    return a1, a2, t1, t2


def required_tension_1(p: FunicularParams, x1, v1, a1):
    """T1 that makes car 1 follow (x1, v1, a1): m1·a1 + m1 g sinα + friction + σc v1."""
    m1, _ = car_masses(p, x1, jnp.zeros_like(x1))
    return m1 * a1 - _resistance_1(p, x1, v1, m1)


def required_tension_2(p: FunicularParams, x2, v2, a2):
    """T2 that makes car 2 follow (x2, v2, a2): −m2·a2 + m2 g sinα − friction − σc v2."""
    _, m2 = car_masses(p, jnp.zeros_like(x2), x2)
    return -m2 * a2 + _resistance_2(p, x2, v2, m2)


def motor_torque(p: FunicularParams, theta_acc, t1, t2):
    """M = I·Θ̈ + R·(T1 − T2), N m, with Θ̈ in rad/s²."""
    return capstan_inertia(p) * theta_acc + p.capstan_radius * (t1 - t2)


def energies(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2):
    """Kinetic, gravitational (from t = 0) and elastic energy, J (model.md)."""
    m1, m2 = car_masses(p, x1, x2)
    k1, k2 = stiffnesses(p, x1, x2)
    omega = vs / p.capstan_radius
    e1 = s - x1 + st.delta1
    e2 = x2 - s + st.delta2
    sin_a = jnp.sin(p.slope_angle)
    kinetic = 0.5 * m1 * v1**2 + 0.5 * m2 * v2**2 + 0.5 * capstan_inertia(p) * omega**2
    gravitational = m1 * p.gravity * x1 * sin_a - m2 * p.gravity * x2 * sin_a
    elastic = 0.5 * k1 * e1**2 + 0.5 * k2 * e2**2
    return kinetic, gravitational, elastic


def powers(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2):
    """Dissipated power P_d, stiffness-variation power P_k and mass-transfer power, W.

    With these, M·Θ̇ = d/dt(E_k + E_g + E_e) + P_d − P_k + P_m (model.md), where
    P_m = −Σ(½ ṁ_i ẋ_i² + ṁ_i g h_i) vanishes for ρ = 0.
    """
    l1, l2 = free_lengths(p, x1, x2)
    m1, m2 = car_masses(p, x1, x2)
    ea = p.wire_modulus * p.wire_area
    e1 = s - x1 + st.delta1
    e2 = x2 - s + st.delta2
    de1 = vs - v1
    de2 = v2 - vs
    g, a = p.gravity, p.slope_angle
    dissipation = (
        p.wire_damping * (de1**2 + de2**2)
        + p.car_damping * (v1**2 + v2**2)
        + p.rolling_friction
        * g
        * jnp.cos(a)
        * (m1 * v1 * smooth_sign(p, v1) + m2 * v2 * smooth_sign(p, v2))
    )
    dk1 = ea * v1 / l1**2
    dk2 = -ea * v2 / l2**2
    stiffness_variation = 0.5 * (dk1 * e1**2 + dk2 * e2**2)
    dm1 = -p.wire_mass_per_length * v1 / 2
    dm2 = p.wire_mass_per_length * v2 / 2
    h1 = x1 * jnp.sin(a)
    h2 = -x2 * jnp.sin(a)
    mass_transfer = -(0.5 * dm1 * v1**2 + dm1 * g * h1 + 0.5 * dm2 * v2**2 + dm2 * g * h2)
    return dissipation, stiffness_variation, mass_transfer

"""Polynomial stops: the 3-4-5 and 4-5-6-7 speed profiles over a given duration."""

from __future__ import annotations

import jax.numpy as jnp

from ._base import AbstractTimedStop, Kinematics


def _polynomial_stop(powers, coeffs, t, v0, duration) -> Kinematics:
    """v = v0·(1 − P(t/T)) with P(τ) = Σ c_p τ^p, P(0) = 0, P(1) = 1, P'(0) = P'(1) = 0.

    Position, speed, acceleration and jerk are the exact antiderivative and derivatives
    of that polynomial; at and after T the body is at rest at v0·T·(1 − ∫₀¹P).
    """
    T = duration
    moving = t < T
    tc = jnp.where(moving, t, T)  # not minimum(): see _base.kinematics
    tau = tc / T
    terms = tuple(zip(powers, coeffs, strict=True))
    p = sum(c * tau**k for k, c in terms)
    q = sum(c * tau ** (k + 1) / (k + 1) for k, c in terms)
    dp = sum(k * c * tau ** (k - 1) for k, c in terms)
    ddp = sum(k * (k - 1) * c * tau ** (k - 2) for k, c in terms)
    position = v0 * T * (tau - q)
    zero = jnp.zeros_like(position)
    return Kinematics(
        position=position,
        speed=jnp.where(moving, v0 * (1 - p), zero),
        acceleration=jnp.where(moving, -(v0 / T) * dp, zero),
        jerk=jnp.where(moving, -(v0 / T**2) * ddp, zero),
    )


class Polynomial345(AbstractTimedStop):
    """Stop in ``duration`` seconds with the 3-4-5 polynomial speed profile.

    With τ = t/T the speed is v = v0·(1 − 10τ³ + 15τ⁴ − 6τ⁵): it falls from v0 to 0
    with zero acceleration and zero jerk at both ends (the acceleration
    a = −30·(v0/T)·τ²(1 − τ)² is continuous and so is the jerk; the snap steps at
    t = 0 and t = T). Stop distance v0·T/2, peak deceleration 15|v0|/(8T) at τ = 1/2.

    Reference: the classical 3-4-5 rest-to-rest polynomial (e.g. Biagiotti &
    Melchiorri, *Trajectory Planning for Automatic Machines and Robots*, 2008, §2.1),
    used here as the speed profile of a stop.

    Attributes:
        duration: T > 0, s.
    """

    def profile(self, t, v0) -> Kinematics:
        return _polynomial_stop((3, 4, 5), (10.0, -15.0, 6.0), t, v0, self.duration)


class Polynomial4567(AbstractTimedStop):
    """Stop in ``duration`` seconds with the 4-5-6-7 polynomial speed profile.

    With τ = t/T the speed is v = v0·(1 − 35τ⁴ + 84τ⁵ − 70τ⁶ + 20τ⁷): acceleration,
    jerk and snap are zero at both ends (a = −140·(v0/T)·τ³(1 − τ)³), so the jerk is
    continuous and smooth at t = 0 and t = T. Stop distance v0·T/2, peak deceleration
    35|v0|/(16T) at τ = 1/2.

    Reference: the classical 4-5-6-7 polynomial (Biagiotti & Melchiorri, 2008, §2.1).

    Attributes:
        duration: T > 0, s.
    """

    def profile(self, t, v0) -> Kinematics:
        return _polynomial_stop(
            (4, 5, 6, 7), (35.0, -84.0, 70.0, -20.0), t, v0, self.duration
        )

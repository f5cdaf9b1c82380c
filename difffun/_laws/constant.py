"""The paper's law: constant deceleration until standstill."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from ._base import AbstractMotionLaw, Kinematics


class ConstantDeceleration(AbstractMotionLaw):
    """Decelerate at a constant rate until the speed is zero, then stay at rest.

    From v0 the stop takes |v0|/d seconds and |v0|²/(2d) metres. The paper uses
    d = 0.25 m/s² from 3 m/s: 12 s and 18 m. The acceleration jumps at t = 0 and at the
    stop, so the planner's capstan speed jumps there and its torque holds impulses.

    Reference: Moscariello, Niola, Rossi, "Capstan law motion planning in funicular
    railways", WSEAS 2006.

    Attributes:
        deceleration: d > 0, m/s².
    """

    _shapes = {"deceleration": (0, "m/s^2")}

    deceleration: Array = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))

    def end_time(self, v0):
        return jnp.abs(v0) / self.deceleration

    def breakpoints(self, v0):
        return jnp.stack([jnp.zeros_like(self.end_time(v0)), self.end_time(v0)])

    def profile(self, t, v0) -> Kinematics:
        t_stop = self.end_time(v0)
        acc = -jnp.sign(v0) * self.deceleration
        moving = t < t_stop
        tc = jnp.where(moving, t, t_stop)  # not minimum(): see _base.kinematics
        position = v0 * tc + 0.5 * acc * tc**2
        speed = jnp.where(moving, v0 + acc * tc, 0.0)
        zero = jnp.zeros_like(position)
        return Kinematics(
            position=position,
            speed=speed,
            acceleration=jnp.where(moving, acc, zero),
            jerk=zero,
        )

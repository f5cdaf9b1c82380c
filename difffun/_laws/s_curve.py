"""The time-optimal jerk-limited stop (S-curve speed profile)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from ._base import AbstractMotionLaw, Kinematics


class SCurve(AbstractMotionLaw):
    """The fastest stop from v0 with |a| ≤ a_max and |j| ≤ j_max, starting at a = 0.

    With V = |v0|, A = a_max and J = j_max the deceleration ramps up at jerk J, holds,
    and ramps down at jerk J, ending at rest with a = 0:

    * if V ≥ A²/J, the ramps last A/J each and the plateau at A lasts V/A − A/J; the
      stop takes V/A + A/J seconds;
    * otherwise A is never reached: the acceleration profile is a triangle with peak
      √(V·J), and the stop takes 2·√(V/J).

    Both cases are one formula: ramp time t_j = min(A/J, √(V/J)), peak a_p = J·t_j,
    plateau V/a_p − t_j. The speed profile is symmetric about the middle of the stop,
    so the stop distance is V·T/2 (times the sign of v0). The jerk steps at the four
    phase boundaries (two coincide in the triangular case); they are the breakpoints.

    This is the profile that Ruckig computes for its velocity interface with a target
    of zero speed and zero acceleration (Berscheid & Kröger, "Jerk-limited real-time
    trajectory generation with arbitrary target states", RSS 2021).

    Attributes:
        max_deceleration: a_max > 0, m/s².
        max_jerk: j_max > 0, m/s³.
    """

    _shapes = {"max_deceleration": (0, "m/s^2"), "max_jerk": (0, "m/s^3")}

    max_deceleration: Array = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))
    max_jerk: Array = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))

    def _phases(self, v0):
        """(|v0| made safe, ramp time t_j, peak a_p, plateau t_a, total T, v0 ≠ 0)."""
        v0 = jnp.asarray(v0, dtype=float)
        A, J = self.max_deceleration, self.max_jerk
        speed = jnp.abs(v0)
        moving = speed > 0
        # v0 = 0 is a law at rest; a safe |v0| keeps sqrt and its gradient finite.
        V = jnp.where(moving, speed, 1.0)
        reaches = V * J >= A * A  # the plateau at a_max is reached
        t_j = jnp.where(reaches, A / J, jnp.sqrt(V / J))
        a_p = J * t_j
        t_a = jnp.where(reaches, V / a_p - t_j, 0.0)
        total = 2 * t_j + t_a
        return V, t_j, a_p, t_a, total, moving

    def end_time(self, v0):
        _, _, _, _, total, moving = self._phases(v0)
        return jnp.where(moving, total, 0.0)

    def breakpoints(self, v0):
        _, t_j, _, t_a, total, moving = self._phases(v0)
        times = jnp.stack([jnp.zeros_like(total), t_j, t_j + t_a, total])
        return jnp.where(moving, times, 0.0)

    def profile(self, t, v0) -> Kinematics:
        v0 = jnp.asarray(v0, dtype=float)
        V, t_j, a_p, t_a, total, moving = self._phases(v0)
        J = self.max_jerk
        sign = jnp.where(moving, jnp.sign(v0), 0.0)
        t1, t2 = t_j, t_j + t_a
        x_end = 0.5 * V * total
        # Phase 1, 0 ≤ t < t1: jerk −J from a = 0.
        x_1 = V * t - J * t**3 / 6
        v_1 = V - J * t**2 / 2
        a_1 = -J * t
        # Phase 2, t1 ≤ t < t2: a = −a_p (the speed at t1 is V − a_p·t_j/2).
        u = t - t1
        v_t1 = V - 0.5 * a_p * t_j
        x_t1 = V * t_j - a_p * t_j**2 / 6
        x_2 = x_t1 + v_t1 * u - 0.5 * a_p * u**2
        v_2 = v_t1 - a_p * u
        # Phase 3, t2 ≤ t < T: jerk +J, the mirror image of phase 1 about the end.
        r = total - t
        x_3 = x_end - J * r**3 / 6
        v_3 = J * r**2 / 2
        a_3 = -J * r
        zero = jnp.zeros_like(t + v0)
        in1 = t < t1
        in2 = t < t2
        in3 = t < total
        position = jnp.where(in1, x_1, jnp.where(in2, x_2, jnp.where(in3, x_3, x_end)))
        speed = jnp.where(in1, v_1, jnp.where(in2, v_2, jnp.where(in3, v_3, zero)))
        acc = jnp.where(in1, a_1, jnp.where(in2, -a_p, jnp.where(in3, a_3, zero)))
        jerk = jnp.where(in1, -J, jnp.where(in2, zero, jnp.where(in3, J, zero)))
        return Kinematics(
            position=sign * position,
            speed=sign * speed,
            acceleration=sign * acc,
            jerk=sign * jerk,
        )

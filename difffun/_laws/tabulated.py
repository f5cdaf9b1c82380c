"""A law built from samples, for logs and for feeding one run into another."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._errors import DifffunInputError
from ._base import AbstractMotionLaw, Kinematics


class TabulatedLaw(AbstractMotionLaw):
    """Piecewise-cubic Hermite interpolation of sampled position and speed.

    Between samples the position is the cubic that matches position and speed at both
    ends, so the speed is continuous within the table and the acceleration is piecewise
    linear. A time may appear twice (left and right limit) to encode a speed jump, as the
    planner's capstan speed has where the imposed acceleration steps; such times are
    declared as breakpoints. Outside the table the law continues at constant speed.

    The ``v0`` argument of the law's methods is ignored: the table carries its own
    initial speed. If only positions are given, speeds come from ``numpy.gradient``.

    Attributes:
        t: sample times, s (non-decreasing, each time at most twice).
        position: samples, m.
        speed: samples, m/s.
        jumps: times listed twice (static count), s.
    """

    _shapes = {
        "t": (1, "s"),
        "position": (1, "m"),
        "speed": (1, "m/s"),
        "jumps": (1, "s"),
    }

    t: Array
    position: Array
    speed: Array
    jumps: Array

    def __init__(self, t, position, speed=None):
        t_np = np.asarray(t, dtype=float)
        s_np = np.asarray(position, dtype=float)
        if t_np.ndim != 1 or t_np.shape != s_np.shape or t_np.size < 2:
            raise DifffunInputError(
                "TabulatedLaw needs 1-D t (s) and position (m) of the same length >= 2"
            )
        dt = np.diff(t_np)
        if np.any(dt < 0) or np.any((dt[1:] == 0) & (dt[:-1] == 0)):
            raise DifffunInputError(
                "TabulatedLaw: t (s) must be non-decreasing, with each time at most twice"
            )
        if speed is None:
            if np.any(dt == 0):
                raise DifffunInputError(
                    "TabulatedLaw: repeated times need explicit speed samples (m/s)"
                )
            v_np = np.gradient(s_np, t_np)
        else:
            v_np = np.asarray(speed, dtype=float)
            if v_np.shape != t_np.shape:
                raise DifffunInputError("TabulatedLaw: speed (m/s) must match t (s)")
        for name, arr in (("t", t_np), ("position", s_np), ("speed", v_np)):
            if not np.all(np.isfinite(arr)):
                row = int(np.argmin(np.isfinite(arr)))
                raise DifffunInputError(
                    f"TabulatedLaw: {name} has NaN or inf at sample {row}"
                )
        self.t = jnp.asarray(t_np)
        self.position = jnp.asarray(s_np)
        self.speed = jnp.asarray(v_np)
        self.jumps = jnp.asarray(t_np[1:][dt == 0])

    def end_time(self, v0):
        return self.t[-1] + 0.0 * jnp.asarray(v0, dtype=float)

    def breakpoints(self, v0):
        return self.jumps + 0.0 * jnp.asarray(v0, dtype=float)

    def profile(self, t, v0) -> Kinematics:
        # The steady motion before t = 0 is handled by kinematics(); a table starting
        # later than 0 is extrapolated backwards at its first speed.
        ts, s, v = self.t, self.position, self.speed
        n = ts.shape[0]
        i = jnp.clip(jnp.searchsorted(ts, t, side="right") - 1, 0, n - 2)
        t0, t1 = ts[i], ts[i + 1]
        h = jnp.where(t1 > t0, t1 - t0, 1.0)
        u = (t - t0) / h
        s0, s1, v0_, v1 = s[i], s[i + 1], v[i], v[i + 1]
        # Cubic Hermite basis.
        h00 = 2 * u**3 - 3 * u**2 + 1
        h10 = u**3 - 2 * u**2 + u
        h01 = -2 * u**3 + 3 * u**2
        h11 = u**3 - u**2
        pos = h00 * s0 + h10 * h * v0_ + h01 * s1 + h11 * h * v1
        d00 = (6 * u**2 - 6 * u) / h
        d10 = 3 * u**2 - 4 * u + 1
        d01 = (-6 * u**2 + 6 * u) / h
        d11 = 3 * u**2 - 2 * u
        spd = d00 * s0 + d10 * v0_ + d01 * s1 + d11 * v1
        e00 = (12 * u - 6) / h**2
        e10 = (6 * u - 4) / h
        e01 = (-12 * u + 6) / h**2
        e11 = (6 * u - 2) / h
        acc = e00 * s0 + e10 * v0_ + e01 * s1 + e11 * v1
        jerk = (12 * s0 / h**3 + 6 * v0_ / h**2 - 12 * s1 / h**3 + 6 * v1 / h**2)
        before = t < ts[0]
        after = t >= ts[-1]
        zero = jnp.zeros_like(pos)
        pos = jnp.where(before, s[0] + v[0] * (t - ts[0]), pos)
        pos = jnp.where(after, s[-1] + v[-1] * (t - ts[-1]), pos)
        spd = jnp.where(before, v[0], jnp.where(after, v[-1], spd))
        outside = before | after
        return Kinematics(
            position=pos,
            speed=spd,
            acceleration=jnp.where(outside, zero, acc),
            jerk=jnp.where(outside, zero, jerk),
        )

"""The abstract motion law every concrete law builds on."""

from __future__ import annotations

import abc
from typing import ClassVar, NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from .._errors import DifffunInputError


def ascending(x):
    """``x`` (a short vector: breakpoints, s) in ascending order, by ranks.

    Not ``jnp.sort``: XLA's sort cannot be serialised on CPU, and the command line
    keeps compiled runs between processes (``_engine/programs.py``). Quadratic in the
    length, which is a law's handful of breakpoints."""
    i = jnp.arange(x.shape[0])
    earlier = x[None, :] < x[:, None]
    tie = (x[None, :] == x[:, None]) & (i[None, :] < i[:, None])
    before = earlier | tie
    return jnp.zeros_like(x).at[jnp.sum(before, axis=1)].set(x)


class Kinematics(NamedTuple):
    """Position (m), speed (m/s), acceleration (m/s²) and jerk (m/s³) at a time."""

    position: Array
    speed: Array
    acceleration: Array
    jerk: Array


class AbstractMotionLaw(eqx.Module):
    """A law of motion that starts from steady motion at speed ``v0``.

    A law is a pytree of its parameters (arrays), so it can be jitted, vmapped and
    differentiated like :class:`~difffun.FunicularParams`. It describes one body: the
    capstan rim (s = RΘ) or a car. Position is measured from where the body is at t = 0
    and the law is steady motion (s = v0·t) for t < 0, the motion every scenario starts
    from. A law does not hold ``v0``: the scenario does, so one law can serve scenarios
    with different initial speeds and directions.

    Subclasses implement :meth:`profile` (for t ≥ 0), :meth:`end_time` and
    :meth:`breakpoints`, and list the shape of each parameter in ``_shapes``. Everything
    else is concrete here and not overridden.
    """

    #: Parameter -> (number of dimensions, unit) of one law (one stop): checked by
    #: :meth:`check_shapes` whenever the law is evaluated.
    _shapes: ClassVar[dict[str, tuple[int, str]]] = {}

    def check_shapes(self) -> None:
        """Raise :class:`~difffun.DifffunInputError` if a parameter has the wrong shape.

        One law is one stop: a duration or a deceleration is a scalar. A batch of laws
        is mapped with ``jax.vmap`` (inside which each batched parameter is a scalar
        again), so this refuses only what a single run cannot take: a list or array
        given for a scalar, or a batched law left out of ``in_axes``. Shapes are static:
        the check costs nothing at run time and works under every transform.
        """
        cls = type(self).__name__
        for name, (ndim, unit) in self._shapes.items():
            shape = jnp.shape(getattr(self, name))
            if len(shape) == ndim:
                continue
            if ndim == 0:
                raise DifffunInputError(
                    f"{cls}: {name} ({unit}) must be a scalar, one value per law; got "
                    f"shape {shape}. For several values, build the law inside a "
                    f"vmapped function: jax.vmap(lambda x: run({cls}(x)))(values) (or "
                    "include the law in vmap's in_axes)"
                )
            raise DifffunInputError(
                f"{cls}: {name} ({unit}) must have {ndim} dimension"
                f"{'s' if ndim != 1 else ''} per law; got shape {shape}"
            )

    @abc.abstractmethod
    def profile(self, t, v0) -> Kinematics:
        """Kinematics for t ≥ 0 (t in s, v0 in m/s)."""

    @abc.abstractmethod
    def end_time(self, v0):
        """Time (s) at which the law's manoeuvre is over (the stop instant)."""

    @abc.abstractmethod
    def breakpoints(self, v0):
        """Times (s, a 1-D array of static length) where the law's formula changes.

        They are declared to the solver as discontinuities, and the planner checks each
        for a jump in acceleration (a torque impulse). t = 0 is included when the
        acceleration jumps at the start.
        """

    def kinematics(self, t, v0) -> Kinematics:
        """Kinematics at any time t (s): steady motion for t < 0, the profile after."""
        self.check_shapes()
        t = jnp.asarray(t, dtype=float)
        v0 = jnp.asarray(v0, dtype=float)
        # where(), not maximum(): maximum splits the derivative 50/50 at t = 0.
        law = self.profile(jnp.where(t < 0, 0.0, t), v0)
        before = t < 0
        zero = jnp.zeros_like(t + v0)
        return Kinematics(
            position=jnp.where(before, v0 * t, law.position),
            speed=jnp.where(before, v0 + zero, law.speed),
            acceleration=jnp.where(before, zero, law.acceleration),
            jerk=jnp.where(before, zero, law.jerk),
        )

    def travel(self, v0):
        """Distance covered (m, signed) by the end of the manoeuvre."""
        return self.kinematics(self.end_time(v0), v0).position


class AbstractTimedStop(AbstractMotionLaw):
    """A stop that lasts ``duration`` seconds whatever the initial speed, with its
    breakpoints at t = 0 and t = T; subclasses give the :meth:`profile`.

    Attributes:
        duration: T > 0, s.
    """

    _shapes = {"duration": (0, "s")}

    duration: Array = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))

    def end_time(self, v0):
        return self.duration + 0.0 * jnp.asarray(v0, dtype=float)

    def breakpoints(self, v0):
        end = self.end_time(v0)
        return jnp.stack([jnp.zeros_like(end), end])

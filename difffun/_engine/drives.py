"""Ways to drive the capstan (model.md): prescribed kinematics, motor torque, planner.

Each drive is a small equinox Module with the same four methods, so the simulation in
``_simulate.py`` is one piece of code for all of them: the paper's planner is the same
machinery with a different state and vector field, built from the same model functions.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from .._laws import AbstractMotionLaw
from .._plant import model
from .._plant.params import FunicularParams

__all__ = [
    "Motion",
    "CapstanState",
    "AbstractDrive",
    "CapstanKinematics",
    "MotorTorque",
    "Planner",
]


class Motion(NamedTuple):
    """Every kinematic and force signal at one instant (SI units).

    ``s``, ``vs``, ``acc_s`` are the capstan rim position RΘ (m), speed RΘ̇ (m/s) and
    acceleration RΘ̈ (m/s²).
    """

    s: Array
    vs: Array
    acc_s: Array
    x1: Array
    v1: Array
    a1: Array
    x2: Array
    v2: Array
    a2: Array
    tension1: Array
    tension2: Array
    torque: Array


class CapstanState(NamedTuple):
    """The full three-body state handed to a motor-torque function.

    ``theta`` in rad, ``omega`` in rad/s, car positions in m and speeds in m/s.
    """

    theta: Array
    omega: Array
    x1: Array
    v1: Array
    x2: Array
    v2: Array


class AbstractDrive(eqx.Module):
    """How the capstan moves. Concrete drives implement every method below."""

    @abc.abstractmethod
    def initial_state(self, p: FunicularParams, st: model.Statics, v0) -> Array:
        """The ODE state at t = 0."""

    @abc.abstractmethod
    def vector_field(self, t, y, p: FunicularParams, st: model.Statics, v0) -> Array:
        """dy/dt."""

    @abc.abstractmethod
    def motion(self, t, y, p: FunicularParams, st: model.Statics, v0) -> Motion:
        """Every signal at (t, y)."""

    @abc.abstractmethod
    def breakpoints(self, v0) -> Array:
        """Known discontinuity times, s (1-D, static length)."""

    @abc.abstractmethod
    def end_time(self, v0):
        """When the manoeuvre is over, s (residual oscillation is measured after)."""

    @abc.abstractmethod
    def imposed_travel(self, v0, duration) -> tuple[Array, Array]:
        """(min, max) position (m) of the body whose law is imposed, for the wire check."""

    @abc.abstractmethod
    def bodies(self, t, y, p: FunicularParams, st: model.Statics, v0) -> tuple:
        """Positions and speeds ``(s, vs, x1, v1, x2, v2)`` at (t, y), m and m/s."""

    @abc.abstractmethod
    def speed_index(self, car: int) -> int | None:
        """Where car ``car``'s speed is in the state (``None``: its motion is
        imposed, not integrated). Stick-slip friction integrates a car's phases
        only where it is in the state."""

    def field_and_motion(self, t, y, p: FunicularParams, st: model.Statics, v0):
        """``(vector_field, motion)`` at (t, y), by the same formulas as the two
        methods. A drive whose motion already computes its vector field returns both
        from one evaluation (the fast engine's last stage of a step, whose signals
        the peaks along the steps read). The engine calls it through
        :func:`field_and_motion`, which falls back to the two methods where a
        subclass overrides either of them below this method's definition."""
        return self.vector_field(t, y, p, st, v0), self.motion(t, y, p, st, v0)

    def law_followed(self, t, y, p: FunicularParams, st: model.Statics, v0) -> Array:
        """Whether the drive can make its body follow the law at (t, y): True unless
        a tension-only planner's law needs a wire force below
        :func:`~difffun.model.tension_floor` (the wire would have to push)."""
        return jnp.ones(jnp.shape(t), dtype=bool)

    def observe(self, t, y, p: FunicularParams, st: model.Statics, v0):
        """Every signal at (t, y): the :class:`Motion` and the two car jerks (m/s³,
        shape (2,)), the exact derivative of the car accelerations along the flow
        (a JVP in the direction (1, ẏ)). The one observer of ``simulate``, ``plan``
        and the fast batch engine."""
        def acc(tt, yy):
            mm = self.motion(tt, yy, p, st, v0)
            return jnp.stack([mm.a1, mm.a2])

        flow = self.vector_field(t, y, p, st, v0)
        _, jerk = jax.jvp(acc, (t, y), (jnp.ones_like(t), flow))
        return self.motion(t, y, p, st, v0), jerk


def _defined_in(cls, name: str) -> type:
    return next(c for c in cls.__mro__ if name in c.__dict__)


def field_and_motion(drive: AbstractDrive, t, y, p, st, v0):
    """``drive.field_and_motion(...)`` where the class that defines it also defines,
    or inherits from the definers of, ``vector_field`` and ``motion``; else the two
    methods (a subclass that overrides one of them gets its own formulas, not the
    parent's combined evaluation)."""
    cls = type(drive)
    fused = _defined_in(cls, "field_and_motion")
    if all(issubclass(fused, _defined_in(cls, n)) for n in ("vector_field", "motion")):
        return drive.field_and_motion(t, y, p, st, v0)
    return AbstractDrive.field_and_motion(drive, t, y, p, st, v0)


#: Where each car's speed is in the state (θ, ω, x1, v1, x2, v2) of the drives that
#: integrate the capstan shaft (MotorTorque, ClosedLoop).
SHAFT_SPEED_INDEX = {1: 3, 2: 5}


def shaft_bodies(y, p: FunicularParams):
    """``(s, vs, x1, v1, x2, v2)`` of a shaft state (θ, ω, x1, v1, x2, v2, ...)."""
    R = p.capstan_radius
    return R * y[0], R * y[1], y[2], y[3], y[4], y[5]


def _law_travel(law: AbstractMotionLaw, v0, duration):
    ts = jnp.linspace(0.0, duration, 129)
    x = law.kinematics(ts, v0).position
    return jnp.min(x), jnp.max(x)


class CapstanKinematics(AbstractDrive):
    """An ideal speed-controlled drive: the capstan rim follows ``law`` (s = RΘ).

    The state is (x1, v1, x2, v2); the motor torque follows from the capstan equation.
    """

    law: AbstractMotionLaw

    def initial_state(self, p, st, v0):
        v0 = jnp.asarray(v0, dtype=float)
        z = jnp.zeros_like(v0)
        return jnp.stack([z, v0, z, v0])

    def _cars(self, t, y, p, st, v0):
        k = self.law.kinematics(t, v0)
        x1, v1, x2, v2 = y[0], y[1], y[2], y[3]
        a1, a2, t1, t2 = model.car_accelerations(p, st, k.position, k.speed, x1, v1, x2, v2)
        return k, a1, a2, t1, t2

    def vector_field(self, t, y, p, st, v0):
        _, a1, a2, _, _ = self._cars(t, y, p, st, v0)
        return jnp.stack([y[1], a1, y[3], a2])

    def bodies(self, t, y, p, st, v0):
        k = self.law.kinematics(t, v0)
        return k.position, k.speed, y[0], y[1], y[2], y[3]

    def speed_index(self, car):
        return 1 if car == 1 else 3

    def motion(self, t, y, p, st, v0):
        k, a1, a2, t1, t2 = self._cars(t, y, p, st, v0)
        torque = model.motor_torque(p, k.acceleration / p.capstan_radius, t1, t2)
        return Motion(
            k.position, k.speed, k.acceleration, y[0], y[1], a1, y[2], y[3], a2,
            t1, t2, torque,
        )

    def field_and_motion(self, t, y, p, st, v0):
        m = self.motion(t, y, p, st, v0)
        return jnp.stack([y[1], m.a1, y[3], m.a2]), m

    def breakpoints(self, v0):
        return self.law.breakpoints(v0)

    def end_time(self, v0):
        return self.law.end_time(v0)

    def imposed_travel(self, v0, duration):
        return _law_travel(self.law, v0, duration)


class MotorTorque(AbstractDrive):
    """The motor torque M(t, state, params) (N m) drives the full three-body system.

    ``torque`` is any callable ``f(t, CapstanState, FunicularParams) -> M``; an equinox
    Module holding arrays (a controller with gains) is differentiable through.
    ``stop_time`` (s) marks when the manoeuvre is over, for the residual metric.
    """

    torque: Callable
    stop_time: Array = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float), default=0.0)

    def initial_state(self, p, st, v0):
        v0 = jnp.asarray(v0, dtype=float)
        z = jnp.zeros_like(v0)
        return jnp.stack([z, v0 / p.capstan_radius, z, v0, z, v0])

    def _eval(self, t, y, p, st):
        R = p.capstan_radius
        state = CapstanState(*(y[i] for i in range(6)))
        s, vs = R * state.theta, R * state.omega
        a1, a2, t1, t2 = model.car_accelerations(
            p, st, s, vs, state.x1, state.v1, state.x2, state.v2
        )
        m = jnp.asarray(self.torque(t, state, p), dtype=float)
        theta_acc = (m - R * (t1 - t2)) / model.capstan_inertia(p)
        return state, s, vs, theta_acc, a1, a2, t1, t2, m

    def vector_field(self, t, y, p, st, v0):
        return self.field_and_motion(t, y, p, st, v0)[0]

    def bodies(self, t, y, p, st, v0):
        return shaft_bodies(y, p)

    def speed_index(self, car):
        return SHAFT_SPEED_INDEX[car]

    def motion(self, t, y, p, st, v0):
        return self.field_and_motion(t, y, p, st, v0)[1]

    def field_and_motion(self, t, y, p, st, v0):
        state, s, vs, theta_acc, a1, a2, t1, t2, m = self._eval(t, y, p, st)
        return (
            jnp.stack([state.omega, theta_acc, state.v1, a1, state.v2, a2]),
            Motion(s, vs, p.capstan_radius * theta_acc, state.x1, state.v1, a1,
                   state.x2, state.v2, a2, t1, t2, m),
        )

    def breakpoints(self, v0):
        return jnp.zeros((0,))

    def end_time(self, v0):
        return self.stop_time

    def imposed_travel(self, v0, duration):
        z = jnp.zeros(())
        return z, z


class Planner(AbstractDrive):
    """The paper's inverse-dynamics planner: car ``car`` follows ``law`` exactly.

    With σw > 0 the state is (s, x_other, v_other) and the tension formula gives the
    first-order capstan ODE of model.md (stiff when σw/k is small). With
    ``algebraic=True`` (for σw = 0) s = RΘ is algebraic and the state is
    (x_other, v_other). The capstan acceleration, hence the torque, comes from the exact
    time derivative of the capstan speed along the solution (forward-mode autodiff), so
    laws need to give position, speed and acceleration; jerk enters through autodiff.

    Where the law's acceleration jumps, the capstan speed jumps: the torque then holds
    an impulse, reported separately by the simulation (``Solution.torque_impulses``);
    the sampled ``motor_torque`` is the regular part.

    Reference: Moscariello, Niola, Rossi, WSEAS 2006, eq. (1)-(3).
    """

    law: AbstractMotionLaw
    car: int = eqx.field(static=True, default=1)
    algebraic: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        if self.car not in (1, 2):
            raise ValueError("Planner.car must be 1 or 2 (the car whose law is imposed)")

    def initial_state(self, p, st, v0):
        v0 = jnp.asarray(v0, dtype=float)
        z = jnp.zeros_like(v0)
        if self.algebraic:
            return jnp.stack([z, v0])
        return jnp.stack([z, z, v0])

    def _capstan_from_state(self, t, y, p, st, v0):
        """(s, vs, imposed kinematics, other car x, v) at (t, y)."""
        k = self.law.kinematics(t, v0)
        if self.algebraic:
            x, v = y[0], y[1]

            def rim(tt):
                kk = self.law.kinematics(tt, v0)
                return self._algebraic_rim(p, st, kk)

            s, vs = jax.jvp(rim, (t,), (jnp.ones_like(t),))
        else:
            s, x, v = y[0], y[1], y[2]
            vs = self._rim_speed(p, st, k, s)
        return s, vs, k, x, v

    def _algebraic_rim(self, p, st, k):
        if self.car == 1:
            k1, _ = model.stiffnesses(p, k.position, jnp.zeros_like(k.position))
            t1 = model.linear_tension_for(
                p, model.required_tension_1(p, k.position, k.speed, k.acceleration)
            )
            return k.position - st.delta1 + t1 / k1
        _, k2 = model.stiffnesses(p, jnp.zeros_like(k.position), k.position)
        t2 = model.linear_tension_for(
            p, model.required_tension_2(p, k.position, k.speed, k.acceleration)
        )
        return k.position + st.delta2 - t2 / k2

    def _rim_speed(self, p, st, k, s):
        if self.car == 1:
            k1, _ = model.stiffnesses(p, k.position, jnp.zeros_like(k.position))
            t1 = model.linear_tension_for(
                p, model.required_tension_1(p, k.position, k.speed, k.acceleration)
            )
            return k.speed + (t1 - k1 * (s - k.position + st.delta1)) / p.wire_damping
        _, k2 = model.stiffnesses(p, jnp.zeros_like(k.position), k.position)
        t2 = model.linear_tension_for(
            p, model.required_tension_2(p, k.position, k.speed, k.acceleration)
        )
        return k.speed + (k2 * (k.position - s + st.delta2) - t2) / p.wire_damping

    def _cars(self, t, y, p, st, v0):
        s, vs, k, x, v = self._capstan_from_state(t, y, p, st, v0)
        if self.car == 1:
            x1, v1, a1, x2, v2 = k.position, k.speed, k.acceleration, x, v
        else:
            x1, v1, x2, v2, a2 = x, v, k.position, k.speed, k.acceleration
        b1, b2, t1, t2 = model.car_accelerations(p, st, s, vs, x1, v1, x2, v2)
        if self.car == 1:
            a2 = b2
        else:
            a1 = b1
        return s, vs, x1, v1, a1, x2, v2, a2, t1, t2

    def bodies(self, t, y, p, st, v0):
        s, vs, k, x, v = self._capstan_from_state(t, y, p, st, v0)
        if self.car == 1:
            return s, vs, k.position, k.speed, x, v
        return s, vs, x, v, k.position, k.speed

    def speed_index(self, car):
        if car == self.car:
            return None
        return 1 if self.algebraic else 2

    def vector_field(self, t, y, p, st, v0):
        s, vs, x1, v1, a1, x2, v2, a2, _, _ = self._cars(t, y, p, st, v0)
        other = (v2, a2) if self.car == 1 else (v1, a1)
        if self.algebraic:
            return jnp.stack(other)
        return jnp.stack([vs, *other])

    def motion(self, t, y, p, st, v0):
        return self.field_and_motion(t, y, p, st, v0)[1]

    def field_and_motion(self, t, y, p, st, v0):
        def rim_speed(tt, yy):
            return self._capstan_from_state(tt, yy, p, st, v0)[1]

        dy = self.vector_field(t, y, p, st, v0)
        vs, acc_s = jax.jvp(rim_speed, (t, y), (jnp.ones_like(t), dy))
        s, _, x1, v1, a1, x2, v2, a2, t1, t2 = self._cars(t, y, p, st, v0)
        torque = model.motor_torque(p, acc_s / p.capstan_radius, t1, t2)
        return dy, Motion(s, vs, acc_s, x1, v1, a1, x2, v2, a2, t1, t2, torque)

    def breakpoints(self, v0):
        return self.law.breakpoints(v0)

    def end_time(self, v0):
        return self.law.end_time(v0)

    def law_followed(self, t, y, p, st, v0):
        k = self.law.kinematics(t, v0)
        if self.car == 1:
            need = model.required_tension_1(p, k.position, k.speed, k.acceleration)
        else:
            need = model.required_tension_2(p, k.position, k.speed, k.acceleration)
        return need >= model.tension_floor(p)

    def imposed_travel(self, v0, duration):
        return _law_travel(self.law, v0, duration)

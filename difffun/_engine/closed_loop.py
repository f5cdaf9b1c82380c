"""Closed-loop capstan drives (issue 7): a PI speed loop and an energy-shaping stop.

Both are controllers inside :class:`ClosedLoop`, an :class:`~difffun.AbstractDrive`
whose state is the three-body state (Θ, Θ̇, x1, ẋ1, x2, ẋ2) followed by the
controller's own states. The controller asks for a capstan-shaft torque M_cmd; the
motor (through the gearbox, if ``params.gearbox`` is set) can give at most its limits:
M_cmd is turned into the motor torque, smoothly saturated by :class:`MotorLimits`, and
turned back. The applied torque drives model.md's capstan equation.

Every gain is an array field, so gains are tuned by gradient descent through the
closed-loop simulation like any other parameter (:func:`~difffun.tune_gains`, in the
tuning subpackage: the engine does not import the tuner).
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from .._laws import AbstractMotionLaw
from .._plant import model
from .._plant.drivetrain import MotorLimits
from .drives import SHAFT_SPEED_INDEX, AbstractDrive, CapstanState, Motion, shaft_bodies

__all__ = [
    "AbstractController",
    "ClosedLoop",
    "SpeedPI",
    "EnergyShapingStop",
    "applied_torque",
]


def _f64(x):
    return jnp.asarray(x, dtype=float)


def applied_torque(p, limits: MotorLimits | None, m_cmd, omega):
    """The capstan-shaft torque the motor really gives for the command ``m_cmd`` (N m)
    at capstan speed ``omega`` (rad/s): through the gearbox, limits, and back."""
    if limits is None:
        return m_cmd
    gb = p.gearbox
    if gb is None:
        return limits.saturate(m_cmd, omega)
    m_motor = gb.motor_torque(m_cmd, omega)
    return gb.capstan_torque(limits.saturate(m_motor, gb.motor_speed(omega)), omega)


class AbstractController(eqx.Module):
    """A capstan controller with its own state (possibly empty)."""

    @abc.abstractmethod
    def initial_state(self, p, st, v0) -> Array:
        """Controller state at t = 0 (1-D, possibly of length 0)."""

    @abc.abstractmethod
    def command(self, t, plant: CapstanState, c, p, st, v0):
        """Torque command M_cmd on the capstan shaft, N m."""

    def derivative(self, t, plant: CapstanState, c, p, st, v0, m_cmd, m_applied):
        """dc/dt (default: no state)."""
        return jnp.zeros_like(c)

    def end_time(self, v0):
        """When the manoeuvre is over, s (for the residual metric)."""
        return jnp.zeros(())

    def breakpoints(self, v0):
        return jnp.zeros((0,))

    def travel(self, v0, duration):
        """(min, max) position (m) the controller aims the rim or car 1 at, for the
        check that both wires are longer than the travel."""
        z = jnp.zeros(())
        return z, z


class ClosedLoop(AbstractDrive):
    """A controller drives the motor; the motor (with ``limits``) drives the capstan.

    Attributes:
        controller: an :class:`AbstractController` (:class:`SpeedPI`,
            :class:`EnergyShapingStop`, or your own).
        limits: motor torque and power limits (at the motor shaft), or ``None``.
    """

    controller: AbstractController
    limits: MotorLimits | None = None

    def initial_state(self, p, st, v0):
        v0 = jnp.asarray(v0, dtype=float)
        z = jnp.zeros_like(v0)
        plant = jnp.stack([z, v0 / p.capstan_radius, z, v0, z, v0])
        return jnp.concatenate([plant, self.controller.initial_state(p, st, v0)])

    def _eval(self, t, y, p, st, v0):
        R = p.capstan_radius
        plant = CapstanState(*(y[i] for i in range(6)))
        c = y[6:]
        s, vs = R * plant.theta, R * plant.omega
        a1, a2, t1, t2 = model.car_accelerations(
            p, st, s, vs, plant.x1, plant.v1, plant.x2, plant.v2
        )
        m_cmd = self.controller.command(t, plant, c, p, st, v0)
        m = applied_torque(p, self.limits, m_cmd, plant.omega)
        theta_acc = (m - R * (t1 - t2)) / model.capstan_inertia(p)
        return plant, c, s, vs, theta_acc, a1, a2, t1, t2, m_cmd, m

    def vector_field(self, t, y, p, st, v0):
        plant, c, _, _, theta_acc, a1, a2, _, _, m_cmd, m = self._eval(t, y, p, st, v0)
        dc = self.controller.derivative(t, plant, c, p, st, v0, m_cmd, m)
        return jnp.concatenate(
            [jnp.stack([plant.omega, theta_acc, plant.v1, a1, plant.v2, a2]), dc]
        )

    def motion(self, t, y, p, st, v0):
        plant, _, s, vs, theta_acc, a1, a2, t1, t2, _, m = self._eval(t, y, p, st, v0)
        return Motion(
            s, vs, p.capstan_radius * theta_acc, plant.x1, plant.v1, a1,
            plant.x2, plant.v2, a2, t1, t2, m,
        )

    def bodies(self, t, y, p, st, v0):
        return shaft_bodies(y, p)

    def speed_index(self, car):
        return SHAFT_SPEED_INDEX[car]

    def command(self, t, y, p, st, v0):
        """The unsaturated command M_cmd at (t, y), N m (for plots and audits)."""
        return self._eval(t, y, p, st, v0)[9]

    def breakpoints(self, v0):
        return self.controller.breakpoints(v0)

    def end_time(self, v0):
        return self.controller.end_time(v0)

    def imposed_travel(self, v0, duration):
        return self.controller.travel(v0, duration)


class SpeedPI(AbstractController):
    """A PI speed loop on the capstan, tracking a motion law of the capstan rim.

    The reference is Θ̇_ref = v_ref/R of ``reference`` (any law, e.g. the capstan law
    the planner found for a tuned car law: ``Solution.capstan_law()``). The command is

        M_cmd = I·Θ̈_ref + kp·(Θ̇_ref − Θ̇) + ki·z,

    with the inertia feedforward I·Θ̈_ref (I the capstan's, gearbox included) and the
    integrator z. The integrator starts at M(0)/ki, the steady torque the drive was
    already giving before the stop (a bumpless start). Anti-windup by back-calculation:
    ż = (Θ̇_ref − Θ̇) + (M − M_cmd)/(ki·T_t), M the torque the saturated motor really
    gives, T_t = ``tracking_time``.

    Attributes:
        reference: the capstan rim's law.
        kp: proportional gain, N m s/rad.
        ki: integral gain, N m/rad.
        tracking_time: T_t of the anti-windup, s.
    """

    reference: AbstractMotionLaw
    kp: Array = eqx.field(converter=_f64, default=2.0e6)
    ki: Array = eqx.field(converter=_f64, default=4.0e6)
    tracking_time: Array = eqx.field(converter=_f64, default=0.5)

    def initial_state(self, p, st, v0):
        return jnp.atleast_1d(st.torque / self.ki)

    def _ref(self, t, p, v0):
        k = self.reference.kinematics(t, v0)
        R = p.capstan_radius
        return k.speed / R, k.acceleration / R

    def command(self, t, plant, c, p, st, v0):
        w_ref, a_ref = self._ref(t, p, v0)
        return (
            model.capstan_inertia(p) * a_ref
            + self.kp * (w_ref - plant.omega)
            + self.ki * c[0]
        )

    def derivative(self, t, plant, c, p, st, v0, m_cmd, m_applied):
        w_ref, _ = self._ref(t, p, v0)
        back = (m_applied - m_cmd) / (self.ki * self.tracking_time)
        return jnp.atleast_1d(w_ref - plant.omega + back)

    def end_time(self, v0):
        return self.reference.end_time(v0)

    def breakpoints(self, v0):
        return self.reference.breakpoints(v0)

    def travel(self, v0, duration):
        ts = jnp.linspace(0.0, duration, 129)
        x = self.reference.kinematics(ts, v0).position
        return jnp.min(x), jnp.max(x)


class EnergyShapingStop(AbstractController):
    """An IDA-PBC stopping controller: car 1 comes to rest at ``target`` (m).

    Only the capstan is actuated, so the matching conditions of IDA-PBC allow shaping
    the potential in the capstan coordinate only (as for the crane's trolley): the
    closed loop's energy is H_d = E_k + E_e + E_g + φ(s), s = RΘ, with

        φ(s) = −(T1* − T2*)·s + m·a_s·√((s − s*)² + e_s²),

    where T_i* are the wire tensions of the cars at rest with car 1 at the target (so
    the equilibrium torque R·(T1* − T2*) holds them there; friction vanishes at rest)
    and s* is the rim position of that rest state; m = I/R² + m1 + m2 is the mass the
    rim sees (:meth:`effective_mass`), so the gains are accelerations and the loop
    behaves alike at every load. The shaped force is a constant m·a_s far from s* and
    a spring of stiffness m·a_s/e_s close to it. Damping is injected on the rim speed (collocated, which keeps dH_d/dt ≤ 0)
    and, optionally, on the measured wire stretch rates (non-collocated: it damps the
    wire modes faster but is not covered by the passivity argument):

        M_s = R·(T1* − T2*) − R·m·a_s·(s − s*)/√((s − s*)² + e_s²)
              − R·(m·b·tanh(ṡ/v_b) + c_d·ṡ) − R·c_w·(ė1 − ė2).

    The collocated damping m·b·tanh(ṡ/v_b) + c_d·ṡ is an odd increasing function of
    the rim speed (ṡ·d(ṡ) ≥ 0 keeps the loop passive): a nearly constant braking
    deceleration b at speed, and a viscous m·b/v_b + c_d near rest, which damps the
    shaped spring.

    The command is M_s through a first-order filter of time constant τ_f that starts
    at the steady torque M(0) of the run before the stop (bumpless transfer: without
    it the torque steps at t = 0 and the short wire of case A goes slack). The filter
    is a lag in the loop, so the passivity argument holds only for τ_f → 0; the
    closed loop is checked by simulation over cases and loads (tests).

    Attributes:
        target: car 1's stop position x1*, m (from where it stood at t = 0, in the
            direction of travel: 18 for a forward stop of 18 m, −18 backwards).
        shaped_acceleration: a_s, m/s² (the far-field shaped force per unit mass).
        length: e_s, m (where the shaped force turns into a spring).
        braking: b, m/s²; braking_speed: v_b, m/s.
        damping: c_d, N s/m of extra viscous damping on the rim speed.
        stretch_damping: c_w, N s/m on the wire stretch rates.
        filter_time: τ_f of the command filter, s.
        stop_time: when the manoeuvre counts as over, s (for the residual metric).
    """

    target: Array = eqx.field(converter=_f64, default=18.0)
    shaped_acceleration: Array = eqx.field(converter=_f64, default=0.15)
    length: Array = eqx.field(converter=_f64, default=0.05)
    braking: Array = eqx.field(converter=_f64, default=0.30)
    braking_speed: Array = eqx.field(converter=_f64, default=0.3)
    damping: Array = eqx.field(converter=_f64, default=0.0)
    stretch_damping: Array = eqx.field(converter=_f64, default=2.0e4)
    filter_time: Array = eqx.field(converter=_f64, default=1.0)
    stop_time: Array = eqx.field(converter=_f64, default=12.0)

    def initial_state(self, p, st, v0):
        # The command filter starts at the steady torque of the run before the stop.
        return jnp.atleast_1d(st.torque)

    def rest_state(self, p, st):
        """(s*, x2*, T1*, T2*): the rest state with car 1 at the target."""
        x1 = self.target
        k1, _ = model.stiffnesses(p, x1, jnp.zeros_like(x1))
        t1 = model.linear_tension_for(p, model.required_tension_1(p, x1, 0.0 * x1, 0.0 * x1))
        s = x1 - st.delta1 + t1 / k1
        x2 = s
        for _ in range(4):  # x2* = s* − δ2 + T2*(x2*)/k2(x2*), a contraction
            _, k2 = model.stiffnesses(p, jnp.zeros_like(x2), x2)
            t2 = model.linear_tension_for(
                p, model.required_tension_2(p, x2, 0.0 * x2, 0.0 * x2)
            )
            x2 = s - st.delta2 + t2 / k2
        return s, x2, model.one_sided(p, t1) if p.tension_only else t1, (
            model.one_sided(p, t2) if p.tension_only else t2
        )

    @staticmethod
    def effective_mass(p):
        """I/R² + m1 + m2 at t = 0, kg: the mass the rim sees when the wires are rigid."""
        z = jnp.zeros(())
        m1, m2 = model.car_masses(p, z, z)
        return model.capstan_inertia(p) / p.capstan_radius**2 + m1 + m2

    def shaped_torque(self, plant, p, st):
        """The energy-shaping law M(state) before the command filter, N m."""
        R = p.capstan_radius
        s_star, _, t1, t2 = self.rest_state(p, st)
        s, vs = R * plant.theta, R * plant.omega
        e = s - s_star
        mass = self.effective_mass(p)
        shaped = mass * self.shaped_acceleration * e / jnp.sqrt(e * e + self.length**2)
        stretch = (vs - plant.v1) - (plant.v2 - vs)
        braking = mass * self.braking * jnp.tanh(vs / self.braking_speed)
        return R * (
            t1 - t2 - shaped - braking - self.damping * vs - self.stretch_damping * stretch
        )

    def command(self, t, plant, c, p, st, v0):
        return c[0]

    def derivative(self, t, plant, c, p, st, v0, m_cmd, m_applied):
        return jnp.atleast_1d((self.shaped_torque(plant, p, st) - c[0]) / self.filter_time)

    def end_time(self, v0):
        return self.stop_time

    def travel(self, v0, duration):
        z = jnp.zeros(())
        return jnp.minimum(z, self.target), jnp.maximum(z, self.target)

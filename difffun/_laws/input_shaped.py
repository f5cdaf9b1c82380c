"""Input shaping whose impulse times follow a wire span's changing natural frequency."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._errors import DifffunInputError, _is_concrete, check
from ._base import AbstractMotionLaw, Kinematics, ascending

#: Phase (rad of the damped oscillation) of each impulse of each shaper.
SHAPER_PHASES: dict[str, tuple[float, ...]] = {
    "ZV": (0.0, np.pi),
    "ZVD": (0.0, np.pi, 2 * np.pi),
    "EI": (0.0, np.pi, 2 * np.pi),
}
_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)
_NEWTON_STEPS = 5


def _f64(x) -> Array:
    return jnp.asarray(x, dtype=float)


class InputShaped(AbstractMotionLaw):
    """A base law convolved with a ZV, ZVD or EI shaper tuned to a wire span.

    The shaped law is a weighted sum of time-shifted copies of the base law,
    s(t) = Σₖ Aₖ·sₖ(t), with Σ Aₖ = 1; each copy makes the same speed change v0 → 0, so
    the shaped law stops exactly, later than the base law by the shaper's length. With
    one fixed frequency the copies are plain shifts, and the acceleration is the base
    acceleration convolved with the shaper's impulses.

    **Varying frequency.** The span (car plus free wire) is modelled as one damped
    oscillator: stiffness k(l) = EA/l, car mass m(l) = m + μ·l (μ = ρ/2, the half of the
    free wire the car carries), damping c on the wire's stretching rate, so
    ωₙ = √(k/m), ζ = c/(2√(k·m)), ω_d = ωₙ√(1 − ζ²). The free length follows the base
    law's position: l(t) = l₀ + direction·x_base(t). The phase φ(t) = ∫₀ᵗ ω_d(l) dt' is
    what the shaper's impulses are placed on: impulse k has phase θₖ (ZV: 0, π; ZVD and
    EI: 0, π, 2π). Copy k of the base law is delayed by

    * cₖ at the start, where the accumulated phase reaches θₖ: ∫₀^cₖ ω_d dt = θₖ
      (Gauss-Legendre quadrature of the base law's l(t), 16 nodes, and Newton steps);
    * dₖ = θₖ/ω_d(l_end) at the base law's stop, where the length is frozen at l_end;

    and in between by a delay that varies linearly with the base law's time, i.e. the
    copy is the base law time-stretched by 1 + (dₖ − cₖ)/T_base and shifted by cₖ. A
    stretched copy is still an exact law: position cₖ·v0 + sₖ·x_base((t − cₖ)/sₖ), speed
    v_base(·), acceleration a_base(·)/sₖ, jerk j_base(·)/sₖ². So the shaper is tuned to
    the span's frequency both where the base law starts and where it stops (the two
    acceleration steps of a constant deceleration, for instance), while every fixed-
    frequency shaper is tuned to one of them only. The amplitudes use ζ at l_end:

    * ZV: (1, K)/(1 + K); ZVD: (1, 2K, K²)/(1 + K)², K = exp(−ζπ/√(1 − ζ²));
    * EI (tolerance V): ((1 + V)/4, (1 − V)/2·K, (1 + V)/4·K²), normalised to sum 1;
      the damped form weights each impulse by the decay over the half-periods before it,
      which maps the damped vector diagram onto the undamped one exactly (Singhose,
      Seering & Singer, ASME J. Mech. Des. 116:654-659, 1994, give the EI shaper).

    ``direction = 0`` freezes the length at l₀: the classical shaper with one fixed
    frequency, tuned at t = 0.

    Approximations: one span alone (the body whose law is imposed is the span's other
    end; exact for a capstan-driven run, where the rim is prescribed), the length
    follows the base law rather than the shaped one (they differ by O(a·τ²), τ the
    shaper's length), Coulomb friction is left out (its stick at the stop excites the
    car by itself, which no shaping of the law cancels), and the delay is linear in
    time between its exact values at the start and at the stop.

    Symmetry: with ``direction = 0`` the profile is odd in v0. Otherwise it is not (the
    span shortens in one direction and lengthens in the other); the symmetry is the
    mirror one: the law at −v0 with the opposite ``direction`` is the negative.

    References: Singer & Seering, "Preshaping command inputs to reduce system
    vibration", ASME J. Dyn. Sys., Meas., Control 112:76-82, 1990 (ZV, ZVD); Singhose,
    Seering & Singer 1994 (EI).

    Attributes:
        base: the law that is shaped (any :class:`AbstractMotionLaw`).
        stiffness_length: EA, N (k = EA/l).
        length: l₀, free length of the span at t = 0, m.
        mass: m, mass of the car on the span without its wire, kg.
        mass_per_length: μ, wire mass the car carries per metre of free length, kg/m.
        damping: c, N s/m.
        tolerance: V, the EI shaper's residual vibration at the nominal frequency (0 to
            1; unused by ZV and ZVD).
        shaper: ``"ZV"``, ``"ZVD"`` or ``"EI"``. Static.
        direction: +1 if the span lengthens as the law's position grows, −1 if it
            shortens, 0 to freeze it (fixed frequency). An array, so that the fixed
            and the varying shaper share one compiled simulation.
    """

    _shapes = {
        "stiffness_length": (0, "N"),
        "length": (0, "m"),
        "mass": (0, "kg"),
        "mass_per_length": (0, "kg/m"),
        "damping": (0, "N s/m"),
        "tolerance": (0, "-"),
        "direction": (0, "-"),
    }

    base: AbstractMotionLaw
    stiffness_length: Array
    length: Array
    mass: Array
    mass_per_length: Array
    damping: Array
    tolerance: Array
    direction: Array
    shaper: str = eqx.field(static=True)

    def __init__(
        self,
        base: AbstractMotionLaw,
        shaper: str = "ZV",
        *,
        stiffness_length,
        length,
        mass,
        mass_per_length=0.0,
        damping=0.0,
        direction=0.0,
        tolerance=0.05,
    ):
        self.base = base
        self.shaper = shaper
        self.stiffness_length = _f64(stiffness_length)
        self.length = _f64(length)
        self.mass = _f64(mass)
        self.mass_per_length = _f64(mass_per_length)
        self.damping = _f64(damping)
        self.tolerance = _f64(tolerance)
        self.direction = _f64(direction)

    def __check_init__(self):
        if not isinstance(self.base, AbstractMotionLaw):
            raise DifffunInputError(
                "InputShaped: base must be a motion law (difffun.AbstractMotionLaw); "
                f"got {type(self.base).__name__}"
            )
        if self.shaper not in SHAPER_PHASES:
            raise DifffunInputError(
                f"InputShaped: shaper={self.shaper!r} is unknown; use one of "
                f"{', '.join(SHAPER_PHASES)}"
            )
        if _is_concrete(self.direction) and not np.all(
            np.isin(np.asarray(self.direction), (-1.0, 0.0, 1.0))
        ):
            raise DifffunInputError(
                "InputShaped: direction must be -1 (span shortens as the position "
                "grows, wire 1), +1 (lengthens, wire 2) or 0 (fixed frequency); got "
                f"{np.asarray(self.direction)}"
            )

    @classmethod
    def for_span(
        cls,
        base: AbstractMotionLaw,
        params,
        span: int = 2,
        shaper: str = "ZV",
        *,
        vary: bool = True,
        tolerance=0.05,
    ) -> InputShaped:
        """A shaper tuned to wire ``span`` (1 or 2) of ``params``.

        The span's car mass is m_car + nᵢ·m_p plus half of its free wire (ρ/2 per
        metre), the stiffness E·A/l, and the damping σw + σc (the car's damping acts
        on the wire's stretching rate too when the other end is prescribed). The law's
        position s (capstan rim or car) lengthens wire 2 (l2 = l02 + x2) and shortens
        wire 1 (l1 = l01 − x1).

        Args:
            base: the law to shape.
            params: a :class:`~difffun.FunicularParams`; the law depends on it
                differentiably.
            span: 1 or 2.
            shaper: ``"ZV"``, ``"ZVD"`` or ``"EI"``.
            vary: follow the length along the stop (default); ``False`` gives the
                fixed-frequency shaper tuned at t = 0.
            tolerance: the EI shaper's V.

        Raises:
            DifffunInputError: span not 1 or 2, or an unknown shaper.
        """
        if span not in (1, 2) or isinstance(span, bool):
            raise DifffunInputError(
                f"InputShaped.for_span: span must be 1 or 2; got {span!r}"
            )
        p = params
        if span == 1:
            length, passengers, sign = p.wire_length_1, p.passengers_1, -1
        else:
            length, passengers, sign = p.wire_length_2, p.passengers_2, 1
        return cls(
            base,
            shaper,
            stiffness_length=p.wire_modulus * p.wire_area,
            length=length,
            mass=p.car_mass + passengers * p.passenger_mass,
            mass_per_length=p.wire_mass_per_length / 2,
            damping=p.wire_damping + p.car_damping,
            direction=float(sign) if vary else 0.0,
            tolerance=tolerance,
        )

    # -- the span's oscillator ---------------------------------------------------

    def _oscillator(self, length):
        """(damped angular frequency ω_d in rad/s, damping ratio ζ) at a length (m)."""
        k = self.stiffness_length / length
        m = self.mass + self.mass_per_length * length
        zeta = self.damping / (2 * jnp.sqrt(k * m))
        return jnp.sqrt(k / m) * jnp.sqrt(1 - zeta**2), zeta

    def _length(self, t, v0):
        """Free length (m) of the span at times t, following the base law."""
        t = jnp.asarray(t, dtype=float)
        x = jax.vmap(lambda tt: self.base.kinematics(tt, v0).position)(t.ravel())
        return self.length + self.direction * x.reshape(t.shape)

    def _amplitudes(self, K):
        if self.shaper == "ZV":
            raw = jnp.stack([jnp.ones_like(K), K])
        elif self.shaper == "ZVD":
            raw = jnp.stack([jnp.ones_like(K), 2 * K, K * K])
        else:
            V = self.tolerance
            raw = jnp.stack([(1 + V) / 4, (1 - V) / 2 * K, (1 + V) / 4 * K * K])
        return raw / jnp.sum(raw)

    def _newton_step(self, delay, theta, v0):
        """One Newton step towards ∫₀^delay ω_d(l(t)) dt = theta (rad), per impulse."""
        nodes = delay[:, None] * (1 + _GL_X[None, :]) / 2
        w_nodes, _ = self._oscillator(self._length(nodes, v0))
        phase = 0.5 * delay * (w_nodes @ _GL_W)
        w_at, _ = self._oscillator(self._length(delay, v0))
        return delay - (phase - theta) / w_at

    def _shaping(self, v0, *, checked: bool = False):
        """Amplitudes Aₖ, start delays cₖ (s), stretches sₖ; the base law's T (s) and
        stop distance (m). ``checked`` adds the value checks (eagerly an error, under
        jit ``eqx.error_if``); :meth:`end_time` makes them, which every simulation
        calls first, and the profile does not (they would double its compile time)."""
        self.check_shapes()
        v0 = jnp.asarray(v0, dtype=float)
        theta = jnp.asarray(SHAPER_PHASES[self.shaper])
        t_base = self.base.end_time(v0)
        x_base_end = self.base.kinematics(t_base, v0).position
        l_end = self.length + self.direction * x_base_end
        if checked:
            l_end = check(
                l_end,
                ~(l_end > 0) | ~(self.length > 0),
                "InputShaped: the span's free length (m) must stay > 0 from the start "
                "to the end of the base law; check length and direction",
            )
        w_end, z_end = self._oscillator(l_end)
        w_0, z_0 = self._oscillator(self.length)
        if checked:
            w_end = check(
                w_end,
                ~(z_end < 1) | ~(z_0 < 1) | ~(w_end > 0) | ~(w_0 > 0),
                "InputShaped: the span must be an underdamped oscillator (damping "
                "ratio < 1) with stiffness_length (N) and mass (kg) > 0",
            )
        K = jnp.exp(-z_end * jnp.pi / jnp.sqrt(1 - z_end**2))
        amps = self._amplitudes(K)
        d_end = theta / w_end
        # Start delays: ∫₀^c ω_d(l(t)) dt = θ by Newton's method on the quadrature (the
        # integrand is the phase's derivative, so each step is exact Newton). The
        # iterations run on constants; one more step from the converged point carries
        # the exact derivative (implicit function theorem), so autodiff does not go
        # through the loop.
        frozen = jax.lax.stop_gradient((self, v0))
        delay = jax.lax.fori_loop(
            0,
            _NEWTON_STEPS,
            lambda _, d: frozen[0]._newton_step(d, theta, frozen[1]),
            theta / jax.lax.stop_gradient(w_0),
        )
        delay = self._newton_step(delay, theta, v0)
        moving = t_base > 0
        t_safe = jnp.where(moving, t_base, 1.0)
        stretch = jnp.where(moving, 1 + (d_end - delay) / t_safe, 1.0)
        if checked:
            stretch = check(
                stretch,
                ~(stretch > 0),
                "InputShaped: the shaper's delay changes by more than the base law "
                "lasts; use a longer base law",
            )
        return amps, delay, stretch, t_base, x_base_end

    # -- the law -----------------------------------------------------------------

    def end_time(self, v0):
        _, start, stretch, t_base, _ = self._shaping(v0, checked=True)
        return jnp.max(start + stretch * t_base)

    def breakpoints(self, v0):
        _, start, stretch, _, _ = self._shaping(v0)
        base = self.base.breakpoints(v0)
        # Sorted: the simulation saves the state at the breakpoints.
        return ascending((start[:, None] + stretch[:, None] * base[None, :]).ravel())

    def profile(self, t, v0) -> Kinematics:
        v0 = jnp.asarray(v0, dtype=float)
        amps, start, stretch, t_base, x_base_end = self._shaping(v0)
        end = jnp.max(start + stretch * t_base)
        position = speed = acc = jerk = position_end = 0.0
        for k in range(amps.shape[0]):
            u = (t - start[k]) / stretch[k]
            kb = self.base.kinematics(u, v0)
            position = position + amps[k] * (v0 * start[k] + stretch[k] * kb.position)
            speed = speed + amps[k] * kb.speed
            acc = acc + amps[k] * kb.acceleration / stretch[k]
            jerk = jerk + amps[k] * kb.jerk / stretch[k] ** 2
            position_end = position_end + amps[k] * (
                v0 * start[k] + stretch[k] * x_base_end
            )
        done = t >= end  # at rest exactly once every copy has stopped
        zero = jnp.zeros_like(position)
        return Kinematics(
            position=jnp.where(done, position_end, position),
            speed=jnp.where(done, zero, speed),
            acceleration=jnp.where(done, zero, acc),
            jerk=jnp.where(done, zero, jerk),
        )
